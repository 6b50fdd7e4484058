//! `supervisor --record FILE.mcap` (issue #23 item 3): this test publishes states and signals
//! of two vehicles on zenoh (and two samples the supervisor refuses), waits until `/api/fleet`
//! shows them, stops the supervisor with SIGINT while a page's event stream is open, and reads
//! the file back with the mcap crate: the four channels, one message per sample accepted with
//! its bytes and times, the summary and footer. A SIGKILL leaves a file without a footer, whole
//! records up to the last chunk written (at most 1 s old), which a reader from the start reads; a
//! path that exists, or whose directory does not, is refused by name before any socket opens.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use gateway::telemetry::{
    Gate, PlanePose, Role, SignalSample, SignalValue, TELEMETRY_VERSION, TelemetryCounters,
    VehicleState, encode,
};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};
use zenoh::Wait;

const TOKEN: &str = "record-test-token-0123456789";
/// Bound of every wait on a condition.
const BOUND: Duration = Duration::from_secs(20);
const VEHICLES: [&str; 2] = ["slave1", "slave2"];
/// States per vehicle (seq 0, 1, 2), and signals samples (after states 0 and 1).
const STATES: u64 = 3;
const SIGNALS: u64 = 2;
const ACCEPTED: u64 = VEHICLES.len() as u64 * (STATES + SIGNALS);

/// The supervisor's command line, with the key and token files in `dir`.
fn supervisor(dir: &Path, zenoh_listen: &str) -> Command {
    let key = common::secret(
        dir,
        "link.key",
        &format!("tractor-link-key-v1 {}\n", "5a".repeat(32)),
    );
    let token = common::secret(dir, "token", &format!("{TOKEN}\n"));
    let mut c = Command::new(env!("CARGO_BIN_EXE_supervisor"));
    c.args(["--http", "127.0.0.1:0", "--bind", "127.0.0.1:0"])
        .arg("--key")
        .arg(key)
        .arg("--token-file")
        .arg(token)
        .args(["--zenoh-no-multicast", "--zenoh-listen", zenoh_listen])
        .env_remove("RUST_LOG")
        .stdin(Stdio::null());
    c
}

/// Wait for the child's exit, at most `BOUND` (killed then, and the test fails).
fn wait_exit(child: &mut Child) -> ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(st) = child.try_wait().unwrap() {
            return st;
        }
        if start.elapsed() > BOUND {
            let _ = child.kill();
            panic!("the supervisor did not exit within {BOUND:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// GET `path`; the body as JSON.
fn get_json(addr: &str, path: &str) -> serde_json::Value {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut reply = String::new();
    s.read_to_string(&mut reply).unwrap();
    let (head, body) = reply.split_once("\r\n\r\n").unwrap();
    assert!(head.starts_with("HTTP/1.1 200"), "{head}");
    serde_json::from_str(body).unwrap()
}

/// Poll `/api/fleet` until `done` holds, at most `BOUND`.
fn wait_fleet(addr: &str, what: &str, done: impl Fn(&serde_json::Value) -> bool) {
    let start = Instant::now();
    loop {
        let v = get_json(addr, "/api/fleet");
        if done(&v) {
            return;
        }
        assert!(start.elapsed() < BOUND, "never {what}: {v}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The `seq` of each vehicle's last state in `/api/fleet`.
fn seqs(fleet: &serde_json::Value) -> BTreeMap<String, u64> {
    fleet["vehicles"]
        .as_array()
        .map(|vs| {
            vs.iter()
                .map(|v| {
                    (
                        v["key"].as_str().unwrap().to_owned(),
                        v["state"]["seq"].as_u64().unwrap(),
                    )
                })
                .collect()
        })
        .unwrap_or_default()
}

fn state(vehicle: &str, seq: u64) -> VehicleState {
    // Dyadic values: exact through JSON whatever the float parser.
    VehicleState {
        v: TELEMETRY_VERSION,
        fleet: "fleet1".into(),
        vehicle: vehicle.into(),
        role: Role::Slave,
        seq,
        t_unix: 1_765_000_000.25 + seq as f64 * 0.125,
        pose: Some(PlanePose {
            x_m: 10.5 + seq as f64,
            y_m: -2.25,
            heading_deg: 90.0,
        }),
        lat_deg: Some(43.0625),
        lon_deg: Some(141.25),
        speed_mps: Some(1.5),
        mode: "follow".into(),
        gate: Gate::Engaged,
        disengage_reason: None,
        link_age_s: Some(0.25),
        stale_feedback: vec![],
        risk: None,
        risk_ellipse: None,
        target: None,
        path: vec![[0.0, 0.0], [1.5, 0.25]],
        lateral_error_m: Some(0.125),
        spacing_error_m: None,
        link: Some("udp/127.0.0.1:9".into()),
        counters: TelemetryCounters {
            datagrams_ok: seq,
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
        t_unix: 1_765_000_000.5 + f64::from(i),
        signals: vec![
            SignalValue {
                name: "EEC1.EngSpeed".into(),
                value: Some(1200.5 + f64::from(i)),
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

/// What was published and should be accepted: (MCAP topic, bytes, t_unix), in order.
type Published = Vec<(String, Vec<u8>, f64)>;

/// A supervisor running with `--record`, and a zenoh peer of this test connected to it.
struct Run {
    child: Child,
    addr: String,
    stderr: std::process::ChildStderr,
    session: zenoh::Session,
    /// Kept open through the shutdown: a page watching.
    _page: TcpStream,
}

fn start(dir: &Path, file: &Path) -> Run {
    let zep = format!("tcp/127.0.0.1:{}", common::free_port());
    let mut child = supervisor(dir, &zep)
        .arg("--record")
        .arg(file)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    let addr = line
        .trim()
        .strip_prefix("supervisor: open http://")
        .and_then(|a| a.strip_suffix('/'))
        .unwrap_or_else(|| panic!("no address in {line:?}"))
        .to_owned();
    // A page's event stream, open until the end.
    let mut page = TcpStream::connect(&addr).unwrap();
    write!(
        page,
        "GET /api/events HTTP/1.1\r\nHost: {addr}\r\nAccept: text/event-stream\r\n\r\n"
    )
    .unwrap();
    let mut head = String::new();
    BufReader::new(page.try_clone().unwrap())
        .read_line(&mut head)
        .unwrap();
    assert!(
        head.starts_with("HTTP/1.1 200"),
        "the page's stream: {head:?}"
    );
    let mut cfg = zenoh::Config::default();
    cfg.insert_json5("connect/endpoints", &format!("[\"{zep}\"]"))
        .unwrap();
    cfg.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    let session = zenoh::open(cfg).wait().unwrap();
    Run {
        child,
        addr,
        stderr,
        session,
        _page: page,
    }
}

/// Publish the samples of both vehicles (and two the supervisor refuses); wait until the
/// supervisor has recorded every one accepted. What was accepted, in order.
fn publish(run: &Run) -> Published {
    let mut pubs = BTreeMap::new();
    for v in VEHICLES {
        for topic in ["state", "signals"] {
            let key = format!("tractor/fleet1/{v}/{topic}");
            let p = run
                .session
                .declare_publisher(key.clone())
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .wait()
                .unwrap();
            // Until the supervisor's subscription is known here, a put goes nowhere.
            let t0 = Instant::now();
            while !p.matching_status().wait().unwrap().matching() {
                assert!(t0.elapsed() < BOUND, "{key}: no subscriber");
                std::thread::sleep(Duration::from_millis(20));
            }
            pubs.insert((v, topic), p);
        }
    }
    let mut sent = Published::new();
    let mut put = |v: &str, topic: &str, bytes: Vec<u8>, t: f64, accepted: bool| {
        pubs[&(v, topic)].put(bytes.clone()).wait().unwrap();
        if accepted {
            sent.push((format!("/tractor/fleet1/{v}/{topic}"), bytes, t));
        }
    };
    for v in VEHICLES {
        let s = state(v, 0);
        put(v, "state", encode(&s), s.t_unix, true);
    }
    // Signals count only for a vehicle known by its state.
    wait_fleet(&run.addr, "both vehicles", |f| seqs(f).len() == 2);
    for i in 0..SIGNALS {
        for v in VEHICLES {
            let g = signals(v, i as u32);
            put(v, "signals", encode(&g), g.t_unix, true);
            let s = state(v, i + 1);
            put(v, "state", encode(&s), s.t_unix, true);
        }
    }
    // Refused, so never recorded: a payload naming another vehicle than its key, and junk.
    put("slave1", "state", encode(&state("slave9", 7)), 0.0, false);
    put("slave2", "signals", b"{\"v\":1,".to_vec(), 0.0, false);
    wait_fleet(&run.addr, "every sample recorded", |f| {
        seqs(f).values().all(|&s| s == STATES - 1)
            && f["recording"]["messages"] == ACCEPTED
            && f["rejected"] == 2
    });
    assert_eq!(sent.len() as u64, ACCEPTED);
    sent
}

/// The messages read back match what was published and accepted, in order.
fn check_messages(msgs: &[mcap::Message<'_>], sent: &Published) {
    assert_eq!(msgs.len(), sent.len());
    for (m, (topic, bytes, t)) in msgs.iter().zip(sent) {
        assert_eq!(&m.channel.topic, topic);
        assert_eq!(
            m.data.as_ref(),
            bytes.as_slice(),
            "{topic}: the bytes as received"
        );
        assert_eq!(
            m.publish_time,
            fleet::record::unix_s_to_ns(*t),
            "{topic}: t_unix"
        );
        if topic.ends_with("/state") {
            let s: VehicleState = gateway::telemetry::decode(&m.data).unwrap();
            assert_eq!(encode(&s), *bytes);
            assert_eq!(s, gateway::telemetry::decode(bytes).unwrap());
        } else {
            let s: SignalSample = gateway::telemetry::decode(&m.data).unwrap();
            assert_eq!(s, gateway::telemetry::decode(bytes).unwrap());
        }
    }
    assert!(
        msgs.windows(2).all(|w| w[0].log_time <= w[1].log_time),
        "log times non-decreasing"
    );
}

#[test]
fn every_sample_accepted_is_recorded_and_the_file_finished_on_sigint() {
    let dir = common::temp("record-mcap", "sigint");
    let file = dir.join("run.mcap");
    let mut run = start(&dir, &file);
    let before = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64;
    let sent = publish(&run);
    // The states carry their own values; the decoded ones are the published ones.
    assert_eq!(
        gateway::telemetry::decode::<VehicleState>(&sent[0].1).unwrap(),
        state("slave1", 0)
    );
    kill(Pid::from_raw(run.child.id() as i32), Signal::SIGINT).unwrap();
    let st = wait_exit(&mut run.child);
    let mut err = String::new();
    run.stderr.read_to_string(&mut err).unwrap();
    assert!(st.success(), "{st:?}: {err}");
    let line = format!(
        "supervisor: recorded {ACCEPTED} messages on 4 channels to {}",
        file.display()
    );
    assert!(err.contains(&line), "{line:?} in {err}");

    let bytes = std::fs::read(&file).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    let stats = summary.stats.as_ref().unwrap();
    assert_eq!(
        (stats.message_count, stats.channel_count, stats.schema_count),
        (ACCEPTED, 4, 2)
    );
    let topics: BTreeSet<&str> = summary
        .channels
        .values()
        .map(|c| c.topic.as_str())
        .collect();
    let want: BTreeSet<String> = VEHICLES
        .iter()
        .flat_map(|v| ["state", "signals"].map(|t| format!("/tractor/fleet1/{v}/{t}")))
        .collect();
    assert_eq!(
        topics,
        want.iter().map(String::as_str).collect::<BTreeSet<_>>()
    );
    for c in summary.channels.values() {
        assert_eq!(c.message_encoding, "json", "{}", c.topic);
        let schema = c.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "jsonschema", "{}", c.topic);
        let (name, title) = if c.topic.ends_with("/state") {
            (fleet::record::STATE_SCHEMA, "VehicleState")
        } else {
            (fleet::record::SIGNALS_SCHEMA, "SignalSample")
        };
        assert_eq!(schema.name, name);
        let js: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
        assert_eq!(
            (js["type"].as_str(), js["title"].as_str()),
            (Some("object"), Some(title))
        );
    }
    let msgs: Vec<mcap::Message<'_>> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .collect();
    check_messages(&msgs, &sent);
    assert!(msgs[0].log_time >= before, "log time: our receive time");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_sigkill_leaves_no_footer_and_whole_records_up_to_the_last_chunk() {
    let dir = common::temp("record-mcap", "sigkill");
    let file = dir.join("run.mcap");
    let mut run = start(&dir, &file);
    let sent = publish(&run);
    // What a reader from the file's start (`mcap recover`) reads without a footer: whole
    // records, never an error; the chunk being built is in memory, not on disk.
    let recovered = |bytes: &[u8]| -> Vec<mcap::Message<'static>> {
        mcap::MessageStream::new_with_options(bytes, mcap::read::Options::IgnoreEndMagic.into())
            .unwrap()
            .map(|m| m.unwrap())
            .collect()
    };
    // The chunk being built is written every second: wait until it has been.
    let t0 = Instant::now();
    while (recovered(&std::fs::read(&file).unwrap()).len() as u64) < ACCEPTED {
        assert!(t0.elapsed() < BOUND, "the chunk never written");
        std::thread::sleep(Duration::from_millis(50));
    }
    run.child.kill().unwrap();
    let st = wait_exit(&mut run.child);
    assert!(!st.success(), "{st:?}");
    let bytes = std::fs::read(&file).unwrap();
    assert!(
        mcap::Summary::read(&bytes).is_err(),
        "no footer after a SIGKILL"
    );
    check_messages(&recovered(&bytes), &sent);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_existing_path_or_a_missing_directory_is_refused_by_name_before_any_socket() {
    let dir = common::temp("record-mcap", "refused");
    let taken = dir.join("taken.mcap");
    std::fs::write(&taken, b"an earlier run").unwrap();
    let missing = dir.join("no-such-dir").join("run.mcap");
    // Held by this test: had the supervisor opened zenoh first, it would fail on this port.
    let held = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let zep = format!("tcp/{}", held.local_addr().unwrap());
    for (p, words) in [
        (
            &taken,
            "already exists (a recording is never overwritten)".to_string(),
        ),
        (
            &missing,
            format!(
                "directory {} does not exist",
                dir.join("no-such-dir").display()
            ),
        ),
    ] {
        let mut child = supervisor(&dir, &zep)
            .arg("--record")
            .arg(p)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let st = wait_exit(&mut child);
        let mut err = String::new();
        child
            .stderr
            .take()
            .unwrap()
            .read_to_string(&mut err)
            .unwrap();
        assert!(!st.success(), "{}: {st:?}", p.display());
        assert!(
            err.contains(&p.display().to_string()) && err.contains(&words),
            "{}: {err}",
            p.display()
        );
        assert!(!err.contains("zenoh") && !err.contains("panicked"), "{err}");
    }
    assert_eq!(std::fs::read(&taken).unwrap(), b"an earlier run");
    assert!(!dir.join("no-such-dir").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
