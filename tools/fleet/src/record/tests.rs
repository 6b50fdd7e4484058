#![allow(clippy::unwrap_used, clippy::panic)]

use super::*;
use gateway::telemetry::{
    Gate, PlanePose, RiskEllipse, Role, SignalValue, TELEMETRY_VERSION, TelemetryCounters, encode,
};
use mcap::read::Options;
use std::io::{Cursor, SeekFrom};
use std::sync::{Arc, Mutex};

const T0: f64 = 1_765_000_000.25;
const RX0: u64 = 1_765_000_000_500_000_000;

fn state(vehicle: &str, seq: u64) -> VehicleState {
    VehicleState {
        v: TELEMETRY_VERSION,
        fleet: "fleet1".into(),
        vehicle: vehicle.into(),
        role: Role::Slave,
        seq,
        t_unix: T0 + seq as f64 * 0.125,
        pose: Some(PlanePose {
            x_m: 12.5,
            y_m: -3.25,
            heading_deg: 90.0,
        }),
        lat_deg: Some(43.0625),
        lon_deg: Some(141.25),
        speed_mps: Some(1.5),
        mode: "follow".into(),
        gate: Gate::Engaged,
        disengage_reason: Some("stop command".into()),
        link_age_s: Some(0.25),
        stale_feedback: vec!["ETC2".into()],
        risk: Some(0.5),
        risk_ellipse: Some(RiskEllipse {
            sigma_x_m: 10.0,
            sigma_y_m: 20.0,
        }),
        target: Some(PlanePose {
            x_m: 3.5,
            y_m: -2.0,
            heading_deg: 90.0,
        }),
        path: vec![[0.0, 0.0], [1.5, 0.25]],
        lateral_error_m: Some(0.125),
        spacing_error_m: Some(-0.5),
        link: Some("udp/127.0.0.1:47801".into()),
        counters: TelemetryCounters {
            datagrams_ok: 10,
            wrong_role: 1,
            ..TelemetryCounters::default()
        },
        transitions: vec!["engaged".into()],
    }
}

fn signals(vehicle: &str, i: u32) -> SignalSample {
    SignalSample {
        v: TELEMETRY_VERSION,
        fleet: "fleet1".into(),
        vehicle: vehicle.into(),
        t_unix: T0 + f64::from(i),
        signals: vec![
            SignalValue {
                name: "EEC1.EngSpeed".into(),
                value: Some(1234.5 + f64::from(i)),
                unit: "rpm".into(),
            },
            SignalValue {
                name: "ETC2.CurrentGear".into(),
                value: None,
                unit: String::new(),
            },
        ],
    }
}

fn finished(r: Recorder<Cursor<Vec<u8>>>) -> Vec<u8> {
    r.finish().unwrap().1.into_inner()
}

#[test]
fn every_sample_is_a_message_on_its_channel_with_its_bytes_and_times() {
    let mut r = Recorder::new(Cursor::new(Vec::new())).unwrap();
    let mut sent = Vec::new();
    for (i, v) in ["slave1", "slave2", "slave1", "slave2"].iter().enumerate() {
        let s = state(v, i as u64);
        let bytes = encode(&s);
        r.write(Sample::State(&s), &bytes, RX0 + i as u64 * 1000)
            .unwrap();
        sent.push((format!("/tractor/fleet1/{v}/state"), bytes, s.t_unix));
        let g = signals(v, i as u32);
        let bytes = encode(&g);
        r.write(Sample::Signals(&g), &bytes, RX0 + i as u64 * 1000 + 1)
            .unwrap();
        sent.push((format!("/tractor/fleet1/{v}/signals"), bytes, g.t_unix));
    }
    assert_eq!(
        r.stats(),
        RecordStats {
            messages: 8,
            channels: 4,
            ..RecordStats::default()
        }
    );
    let file = finished(r);
    let summary = mcap::Summary::read(&file).unwrap().unwrap();
    let stats = summary.stats.unwrap();
    assert_eq!((stats.message_count, stats.channel_count), (8, 4));
    assert_eq!(stats.schema_count, 2);
    let msgs: Vec<_> = mcap::MessageStream::new(&file)
        .unwrap()
        .map(Result::unwrap)
        .collect();
    assert_eq!(msgs.len(), sent.len());
    let mut seq_by_topic: HashMap<String, u32> = HashMap::new();
    for (m, (topic, bytes, t)) in msgs.iter().zip(&sent) {
        assert_eq!(&m.channel.topic, topic);
        assert_eq!(m.channel.message_encoding, "json");
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "jsonschema");
        let want = if topic.ends_with("/state") {
            STATE_SCHEMA
        } else {
            SIGNALS_SCHEMA
        };
        assert_eq!(schema.name, want);
        assert_eq!(m.data.as_ref(), bytes.as_slice(), "the bytes as received");
        assert_eq!(m.publish_time, unix_s_to_ns(*t));
        let n = seq_by_topic.entry(topic.clone()).or_default();
        assert_eq!(m.sequence, *n, "{topic}");
        *n += 1;
        assert_eq!(m.channel.metadata["fleet"], "fleet1");
    }
    assert_eq!(msgs[0].log_time, RX0);
    assert_eq!(msgs[0].publish_time, 1_765_000_000_250_000_000);
}

#[test]
fn log_times_never_go_back() {
    let mut r = Recorder::new(Cursor::new(Vec::new())).unwrap();
    for rx in [RX0, RX0 - 5_000_000, RX0 + 10] {
        let s = state("slave1", 0);
        r.write(Sample::State(&s), &encode(&s), rx).unwrap();
    }
    let file = finished(r);
    let times: Vec<u64> = mcap::MessageStream::new(&file)
        .unwrap()
        .map(|m| m.unwrap().log_time)
        .collect();
    assert_eq!(times, [RX0, RX0, RX0 + 10]);
}

#[test]
fn a_sample_for_a_channel_past_the_table_is_dropped_and_counted() {
    let mut r = Recorder::new(Cursor::new(Vec::new())).unwrap();
    // MAX_CHANNELS / 2 vehicles fill the table with their state and signals.
    for i in 0..MAX_CHANNELS / 2 {
        let v = format!("v{i}");
        let s = state(&v, 0);
        r.write(Sample::State(&s), &encode(&s), RX0).unwrap();
        let g = signals(&v, 0);
        r.write(Sample::Signals(&g), &encode(&g), RX0).unwrap();
    }
    let extra = state("one-more", 0);
    let e = r
        .write(Sample::State(&extra), &encode(&extra), RX0)
        .unwrap_err();
    assert!(
        matches!(&e, RecordError::ChannelsFull { topic } if topic == "/tractor/fleet1/one-more/state"),
        "{e}"
    );
    assert!(e.to_string().contains("256 channels"), "{e}");
    // Known channels still take samples.
    let s = state("v0", 1);
    r.write(Sample::State(&s), &encode(&s), RX0 + 1).unwrap();
    let st = r.stats();
    assert_eq!(
        (st.channels, st.messages, st.dropped, st.stopped),
        (MAX_CHANNELS, MAX_CHANNELS as u64 + 1, 1, false)
    );
    let file = finished(r);
    let summary = mcap::Summary::read(&file).unwrap().unwrap();
    assert_eq!(summary.channels.len(), MAX_CHANNELS);
}

/// A stream shared with the test, that fails every write past `limit` bytes and counts what
/// it was handed.
#[derive(Clone)]
struct Shared {
    inner: Arc<Mutex<Cursor<Vec<u8>>>>,
    limit: usize,
    written: Arc<Mutex<usize>>,
}

impl Shared {
    fn new(limit: usize) -> Self {
        Self {
            inner: Arc::default(),
            limit,
            written: Arc::default(),
        }
    }

    fn bytes(&self) -> Vec<u8> {
        self.inner.lock().unwrap().get_ref().clone()
    }
}

impl Write for Shared {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let mut w = self.written.lock().unwrap();
        if *w + buf.len() > self.limit {
            return Err(std::io::Error::other("disk full (test)"));
        }
        *w += buf.len();
        self.inner.lock().unwrap().write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Seek for Shared {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.inner.lock().unwrap().seek(pos)
    }
}

#[test]
fn a_write_error_stops_the_recording_and_nothing_is_written_after_it() {
    // The header and the schemas (about 7 kB) fit; the next chunk does not.
    let out = Shared::new(16 * 1024);
    let mut r = Recorder::new(out.clone()).unwrap();
    let s = state("slave1", 0);
    let bytes = encode(&s);
    // In memory until the chunk is written.
    for i in 0..20 {
        r.write(Sample::State(&s), &bytes, RX0 + i).unwrap();
    }
    let e = r.flush().unwrap_err();
    assert!(matches!(e, RecordError::Flush(_)), "{e}");
    assert!(e.to_string().contains("disk full (test)"), "{e}");
    let written = *out.written.lock().unwrap();
    for i in 0..3 {
        assert!(matches!(
            r.write(Sample::State(&s), &bytes, RX0 + 100 + i),
            Err(RecordError::Stopped)
        ));
    }
    r.flush().unwrap();
    let st = r.stats();
    assert_eq!(
        (st.messages, st.write_errors, st.not_written, st.stopped),
        (0, 1, 23, true),
        "the failed chunk's samples and the later ones"
    );
    assert!(matches!(r.finish(), Err(RecordError::Stopped)));
    assert_eq!(
        *out.written.lock().unwrap(),
        written,
        "not a byte after the error, not even at finish"
    );
    // What is on disk is the header and the schemas, whole.
    let bytes = out.bytes();
    assert!(mcap::MessageStream::new_with_options(&bytes, Options::IgnoreEndMagic.into()).is_ok());
}

#[test]
fn a_flushed_recording_without_a_footer_reads_up_to_the_last_flush() {
    let out = Shared::new(usize::MAX);
    let mut r = Recorder::new(out.clone()).unwrap();
    // What a reader from the start sees of a file without a footer (`mcap recover`): whole
    // records at every moment, never an error, however many messages.
    let readable = |out: &Shared| -> usize {
        let bytes = out.bytes();
        let all: Vec<_> =
            mcap::MessageStream::new_with_options(&bytes, Options::IgnoreEndMagic.into())
                .unwrap()
                .collect();
        assert!(all.iter().all(Result::is_ok), "{all:?}");
        all.len()
    };
    for i in 0..5 {
        let s = state("slave1", i);
        r.write(Sample::State(&s), &encode(&s), RX0 + i).unwrap();
    }
    assert_eq!(
        readable(&out),
        0,
        "the open chunk's length is not written yet"
    );
    r.flush().unwrap();
    assert_eq!(readable(&out), 5);
    for i in 5..8 {
        let s = state("slave2", i);
        r.write(Sample::State(&s), &encode(&s), RX0 + i).unwrap();
    }
    assert_eq!(readable(&out), 5, "a kill now loses the open chunk only");
    r.flush().unwrap();
    r.flush().unwrap();
    assert_eq!(readable(&out), 8);
    let bytes = out.bytes();
    // No footer: a reader that wants it refuses the file; the strict stream ends in an error.
    let summary = mcap::Summary::read(&bytes);
    assert!(summary.is_err(), "{summary:?}");
    let strict: Vec<_> = mcap::MessageStream::new(&bytes).unwrap().collect();
    assert_eq!(strict.iter().filter(|m| m.is_ok()).count(), 8);
    assert!(strict.last().unwrap().is_err());
    let (st, _) = r.finish().unwrap();
    assert_eq!(st.messages, 8);
    let bytes = out.bytes();
    assert_eq!(mcap::MessageStream::new(&bytes).unwrap().count(), 8);
}

#[test]
fn unix_seconds_to_ns() {
    for (t, ns) in [
        (0.0, 0),
        (1.5, 1_500_000_000),
        (T0, 1_765_000_000_250_000_000),
        (1_765_000_000.125, 1_765_000_000_125_000_000),
        (-1.0, 0),
        (f64::NAN, 0),
        (f64::INFINITY, 0),
        (1e30, u64::MAX),
    ] {
        assert_eq!(unix_s_to_ns(t), ns, "{t}");
    }
}

/// The property types Foxglove's JSON Schema reader takes (one `type` a property; an array's
/// items neither arrays nor null).
fn check_foxglove_readable(schema: &Value, path: &str) {
    assert_eq!(schema["type"], "object", "{path}");
    let props = schema["properties"].as_object().unwrap();
    for (name, p) in props {
        let at = format!("{path}.{name}");
        let ty = p["type"]
            .as_str()
            .unwrap_or_else(|| panic!("{at}: one type"));
        match ty {
            "boolean" | "string" | "number" | "integer" => {}
            "object" => check_foxglove_readable(p, &at),
            "array" => match p["items"]["type"].as_str() {
                Some("boolean" | "string" | "number" | "integer") => {}
                Some("object") => check_foxglove_readable(&p["items"], &at),
                other => panic!("{at}: items of type {other:?}"),
            },
            other => panic!("{at}: type {other}"),
        }
    }
}

/// Every field of the JSON (all optional fields present) is in the schema with its type, and
/// every property of the schema is in the JSON; `null` only for fields not required.
fn check_matches(schema: &Value, json: &Value, path: &str, left_out: &[&str]) {
    let props = schema["properties"].as_object().unwrap();
    let obj = json.as_object().unwrap();
    let required: Vec<&str> = schema["required"]
        .as_array()
        .map(|r| r.iter().map(|x| x.as_str().unwrap()).collect())
        .unwrap_or_default();
    for (k, v) in obj {
        let at = format!("{path}.{k}");
        if left_out.contains(&at.as_str()) {
            assert!(!props.contains_key(k), "{at}");
            continue;
        }
        let p = props
            .get(k)
            .unwrap_or_else(|| panic!("{at} not in the schema"));
        let ty = p["type"].as_str().unwrap();
        let ok = match v {
            Value::Null => !required.contains(&k.as_str()),
            Value::Bool(_) => ty == "boolean",
            Value::Number(n) => ty == "number" || (ty == "integer" && n.is_u64()),
            Value::String(s) => {
                ty == "string"
                    && p["enum"]
                        .as_array()
                        .is_none_or(|e| e.iter().any(|x| x == s))
            }
            Value::Array(items) => {
                ty == "array"
                    && items.iter().all(|i| match i {
                        Value::Object(_) => {
                            check_matches(&p["items"], i, &at, left_out);
                            true
                        }
                        Value::String(_) => p["items"]["type"] == "string",
                        Value::Number(_) => p["items"]["type"] == "number",
                        Value::Null => true,
                        _ => false,
                    })
            }
            Value::Object(_) => {
                check_matches(p, v, &at, left_out);
                ty == "object"
            }
        };
        assert!(ok, "{at}: {v} against {p}");
    }
    for k in props.keys() {
        assert!(obj.contains_key(k), "{path}.{k} in the schema only");
    }
    for k in required {
        assert!(obj.contains_key(k), "{path}.{k} required");
    }
}

#[test]
fn the_schemas_describe_the_types_and_foxglove_reads_them() {
    let s: Value = serde_json::from_slice(&encode(&state("slave1", 3))).unwrap();
    check_matches(&state_schema(), &s, "", &[".path"]);
    let mut nulls = state("slave1", 3);
    nulls.pose = None;
    nulls.speed_mps = None;
    nulls.link = None;
    let n: Value = serde_json::from_slice(&encode(&nulls)).unwrap();
    check_matches(&state_schema(), &n, "", &[".path"]);
    let g: Value = serde_json::from_slice(&encode(&signals("slave1", 0))).unwrap();
    check_matches(&signals_schema(), &g, "", &[]);
    check_foxglove_readable(&state_schema(), "VehicleState");
    check_foxglove_readable(&signals_schema(), "SignalSample");
}

#[test]
fn the_file_is_refused_by_name_when_it_exists_or_its_directory_does_not() {
    let dir = std::env::temp_dir().join(format!("record-create-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let taken = dir.join("taken.mcap");
    std::fs::write(&taken, b"an earlier run").unwrap();
    let dangling = dir.join("dangling.mcap");
    std::os::unix::fs::symlink(dir.join("nowhere"), &dangling).unwrap();
    let missing = dir.join("no-such-dir").join("run.mcap");
    let under_file = taken.join("run.mcap");
    for (p, words) in [
        (&taken, "already exists".to_string()),
        (&dangling, "already exists".to_string()),
        (&dir, "already exists".to_string()),
        (
            &missing,
            format!(
                "directory {} does not exist",
                dir.join("no-such-dir").display()
            ),
        ),
        (
            &under_file,
            format!("{} is not a directory", taken.display()),
        ),
    ] {
        let e = create_file(p).unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains(&p.display().to_string()) && text.contains(&words),
            "{}: {text}",
            p.display()
        );
    }
    assert_eq!(std::fs::read(&taken).unwrap(), b"an earlier run");
    assert!(!dir.join("nowhere").exists());
    let new = dir.join("new.mcap");
    let f = create_file(&new).unwrap();
    let mut r = Recorder::new(std::io::BufWriter::new(f)).unwrap();
    let s = state("slave1", 0);
    r.write(Sample::State(&s), &encode(&s), RX0).unwrap();
    r.finish().unwrap();
    let bytes = std::fs::read(&new).unwrap();
    assert_eq!(mcap::MessageStream::new(&bytes).unwrap().count(), 1);
    let _ = std::fs::remove_dir_all(&dir);
}
