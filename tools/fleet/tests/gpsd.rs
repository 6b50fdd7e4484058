//! `master --pose gpsd` against a real gpsd (issue 23, "a gpsd test"): the test writes an
//! NMEA 0183 log (RMC, GGA, VTG, HDT at 5 Hz along a known path: a straight line, a 90° turn,
//! a straight line, then no fix), Debian's `gpsfake` replays it into a real `gpsd`, and the
//! master's `M` datagrams, received on UDP and verified with the gateway's link code, must
//! lie on the path within 0.1 m with the path's heading within 0.1°, and stop within 1.0 s of
//! the last valid fix: at once where the log turns to no fix, after 1 s where it just ends.
//!
//! Needs `gpsd` and `gpsfake` (Debian: gpsd, gpsd-clients), so it is `#[ignore]`d in the
//! workspace's unit step; `tools/gpsd-test` installs them and runs it (`tools/test-all`).
//! Without them it fails, unless SKIP_GPSD=1 asks for the skip.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use dbc::geo::LocalTangentPlane;
use gateway::link::{Key, LinkMessage, Verifier};
use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, TcpStream, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// The field origin (the paper's Hokkaido), deg.
const LAT0: f64 = 43.0712345;
const LON0: f64 = 141.3456789;
/// 5 Hz.
const EPOCH_S: f64 = 0.2;
/// Along the path, m/s.
const SPEED: f64 = 1.0;
/// gpsfake's pause between two sentences: four per epoch make 5 Hz.
const SENTENCE_PAUSE_S: &str = "0.05";
/// The 1 s rule, s.
const MAX_FIX_AGE_S: f64 = 1.0;
/// Time allowed, beyond the 1 s rule, between the test's receipt of gpsd's last valid TPV and
/// the master's last `M` reaching the test: the master receives the same TPV from the same
/// gpsd write (usually within a millisecond), its loop wakes every 20 ms, loopback UDP is
/// immediate; 0.5 s leaves room for either process being descheduled on a loaded 2-core host
/// without admitting a fix broadcast at 1.5 s of age, which the 1 s rule forbids.
const SCHEDULING_SLACK_S: f64 = 0.5;

/// One epoch of the known path.
#[derive(Debug, Clone, Copy)]
struct Epoch {
    x: f64,
    y: f64,
    heading_deg: f64,
}

/// Straight 8 s at 30°, a right turn of 90° on a 5 m radius, straight 3 s at 120°.
fn path() -> Vec<Epoch> {
    let mut out = Vec::new();
    let h0 = 30f64.to_radians();
    let step = SPEED * EPOCH_S;
    let (mut x, mut y) = (0.0, 0.0);
    for _ in 0..40 {
        out.push(Epoch {
            x,
            y,
            heading_deg: 30.0,
        });
        x += step * h0.sin();
        y += step * h0.cos();
    }
    // The turn's centre lies to the right of the heading.
    let r = 5.0;
    let (cx, cy) = (x + r * h0.cos(), y - r * h0.sin());
    let arc_epochs = ((std::f64::consts::FRAC_PI_2 * r) / step).round() as usize;
    for k in 0..arc_epochs {
        let dpsi = k as f64 * step / r;
        let h = h0 + dpsi;
        out.push(Epoch {
            x: cx - r * h.cos(),
            y: cy + r * h.sin(),
            heading_deg: h.to_degrees(),
        });
    }
    let h1 = h0 + arc_epochs as f64 * step / r;
    let (mut x, mut y) = (cx - r * h1.cos(), cy + r * h1.sin());
    for _ in 0..15 {
        out.push(Epoch {
            x,
            y,
            heading_deg: h1.to_degrees(),
        });
        x += step * h1.sin();
        y += step * h1.cos();
    }
    out
}

fn sentence(body: &str) -> String {
    let cs = body.bytes().fold(0u8, |a, b| a ^ b);
    format!("${body}*{cs:02X}\r\n")
}

/// ddmm.mmmmmmm and the hemisphere.
fn nmea_angle(v: f64, deg_digits: usize, pos: char, neg: char) -> (String, char) {
    let minutes_1e7 = (v.abs() * 60.0 * 1e7).round() as u64;
    let deg = minutes_1e7 / (60 * 10_000_000);
    let min = (minutes_1e7 % (60 * 10_000_000)) as f64 / 1e7;
    (
        format!("{deg:0deg_digits$}{min:010.7}"),
        if v >= 0.0 { pos } else { neg },
    )
}

/// The log: every epoch as RMC, GGA, VTG, HDT (HDT last, as many receivers send it); then
/// `no_fix` epochs of RMC void and GGA quality 0.
fn nmea_log(epochs: &[Epoch], ltp: &LocalTangentPlane, no_fix: usize) -> String {
    let mut s = String::new();
    let knots = SPEED * 3600.0 / 1852.0;
    // 2025-06-01 10:00:00 UTC on; gpsd takes the receiver's time as it comes.
    let hms = |k: usize| {
        let cs = 36_000 * 100 + k * 20;
        format!(
            "{:02}{:02}{:02}.{:02}",
            cs / 360_000,
            cs / 6000 % 60,
            cs / 100 % 60,
            cs % 100
        )
    };
    for (k, e) in epochs.iter().enumerate() {
        let (lat, lon) = ltp.to_wgs84(e.x, e.y);
        let (la, ns) = nmea_angle(lat, 2, 'N', 'S');
        let (lo, ew) = nmea_angle(lon, 3, 'E', 'W');
        let t = hms(k);
        let h = e.heading_deg;
        s += &sentence(&format!(
            "GPRMC,{t},A,{la},{ns},{lo},{ew},{knots:.3},{h:.2},010625,,,A"
        ));
        s += &sentence(&format!(
            "GPGGA,{t},{la},{ns},{lo},{ew},1,12,0.8,50.0,M,0.0,M,,"
        ));
        s += &sentence(&format!(
            "GPVTG,{h:.2},T,,M,{knots:.3},N,{:.3},K,A",
            SPEED * 3.6
        ));
        s += &sentence(&format!("GPHDT,{h:.2},T"));
    }
    for k in epochs.len()..epochs.len() + no_fix {
        let t = hms(k);
        s += &sentence(&format!("GPRMC,{t},V,,,,,,,010625,,,N"));
        s += &sentence(&format!("GPGGA,{t},,,,,0,00,99.9,,M,,M,,"));
    }
    s
}

fn find_program(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .chain([PathBuf::from("/usr/sbin"), PathBuf::from("/usr/bin")])
        .map(|d| d.join(name))
        .find(|p| p.is_file())
}

fn free_tcp_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// SIGTERM on drop (gpsfake then stops its gpsd; SIGKILL would orphan it).
struct Terminate(Child);

impl Drop for Terminate {
    fn drop(&mut self) {
        terminate(&mut self.0);
    }
}

fn terminate(c: &mut Child) {
    if let Ok(None) = c.try_wait() {
        let pid = nix::unistd::Pid::from_raw(c.id() as i32);
        let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(10) {
            if let Ok(Some(_)) = c.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = c.kill();
        let _ = c.wait();
    }
}

/// What the test's own gpsd client saw: the receipt of every TPV (its mode) and the end of
/// the log (gpsd's DEVICE with `activated` 0).
#[derive(Debug, Default)]
struct Watch {
    tpv: Vec<(Instant, u64)>,
    ended: Option<Instant>,
}

fn watch_gpsd(port: u16, seen: Arc<Mutex<Watch>>) -> std::thread::JoinHandle<()> {
    let start = Instant::now();
    let stream = loop {
        match TcpStream::connect(("127.0.0.1", port)) {
            Ok(s) => break s,
            Err(_) if start.elapsed() < Duration::from_secs(20) => {
                std::thread::sleep(Duration::from_millis(50));
            }
            Err(e) => panic!("gpsd on port {port} did not come up within 20 s: {e}"),
        }
    };
    (&stream)
        .write_all(b"?WATCH={\"enable\":true,\"json\":true}\n")
        .unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stream).lines() {
            let Ok(line) = line else { return };
            let now = Instant::now();
            let Ok(v) = serde_json::from_str::<serde_json::Value>(&line) else {
                continue;
            };
            let mut w = seen.lock().unwrap();
            match v["class"].as_str() {
                Some("TPV") => w.tpv.push((now, v["mode"].as_u64().unwrap_or(0))),
                Some("DEVICE") if v["activated"].as_u64() == Some(0) => {
                    w.ended.get_or_insert(now);
                }
                _ => {}
            }
        }
    })
}

fn key_file(dir: &Path) -> (PathBuf, Key) {
    use std::os::unix::fs::PermissionsExt;
    let text = gateway::link::generate_key_file_contents(&[7u8; 32]).unwrap();
    let p = dir.join("link.key");
    std::fs::write(&p, &text).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
    (p, Key::from_file_contents(&text).unwrap())
}

/// One `M` as the test received it.
#[derive(Debug, Clone, Copy)]
struct Received {
    at: Instant,
    at_unix: f64,
    stamp: f64,
    x: f64,
    y: f64,
    heading_deg: f64,
    speed: f64,
}

fn angle_diff_deg(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(360.0);
    d.min(360.0 - d)
}

/// The log ends in 3 s of no fix: the master stops at once, for "no fix".
#[test]
#[ignore = "needs gpsd and gpsfake: run by tools/gpsd-test (tools/test-all)"]
fn master_broadcasts_the_gpsd_fix_on_the_path_and_stops_on_no_fix() {
    run_case("no-fix", 15, ", no fix 1;");
}

/// The log ends on a valid fix (gpsd then reports nothing more): the master goes on with the
/// last fix until it is 1 s old, then stops, for "stale".
#[test]
#[ignore = "needs gpsd and gpsfake: run by tools/gpsd-test (tools/test-all)"]
fn master_broadcasts_the_gpsd_fix_on_the_path_and_stops_within_1_s_of_the_log_end() {
    run_case("end", 0, "stops: stale 1, no fix 0;");
}

/// Replay the path, then `no_fix` epochs of no fix; the master's summary must contain
/// `summary`.
fn run_case(name: &str, no_fix: usize, summary: &str) {
    let (Some(gpsfake), Some(_gpsd)) = (find_program("gpsfake"), find_program("gpsd")) else {
        if std::env::var("SKIP_GPSD").as_deref() == Ok("1") {
            eprintln!("SKIPPED (asked for: SKIP_GPSD=1): gpsd or gpsfake is not installed");
            return;
        }
        panic!(
            "gpsd or gpsfake is not installed (Debian: apt-get install gpsd gpsd-clients; \
             tools/gpsd-test does it); set SKIP_GPSD=1 to skip this test on purpose"
        );
    };
    let dir = std::env::temp_dir().join(format!("master-gpsd-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let ltp = LocalTangentPlane::new(LAT0, LON0, 0.0).unwrap();
    let epochs = path();
    let log = dir.join("path.nmea");
    std::fs::write(&log, nmea_log(&epochs, &ltp, no_fix)).unwrap();
    let (key_path, key) = key_file(&dir);
    let udp = UdpSocket::bind("127.0.0.1:0").unwrap();
    udp.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let target = udp.local_addr().unwrap();
    let port = free_tcp_port();

    // gpsfake (with its own gpsd on `port`) feeds the log once, from its first client on.
    let path_var = format!(
        "{}:/usr/sbin:/usr/bin",
        std::env::var("PATH").unwrap_or_default()
    );
    let fake = Command::new(&gpsfake)
        .args(["-1", "-q", "-c", SENTENCE_PAUSE_S, "-P", &port.to_string()])
        .arg(&log)
        .env("PATH", &path_var)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut fake = Terminate(fake);
    let seen = Arc::new(Mutex::new(Watch::default()));
    let watcher = watch_gpsd(port, Arc::clone(&seen));
    let master = Command::new(env!("CARGO_BIN_EXE_master"))
        .args(["--pose", &format!("gpsd:127.0.0.1:{port}")])
        .args(["--target", &target.to_string()])
        .arg("--key")
        .arg(&key_path)
        .args(["--sender-id", "master1", "--log", "info"])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut master = Terminate(master);

    // Every M until 4 s after gpsd says the log has ended (60 s at most).
    let mut verifier = Verifier::with_allowed_senders(key, &["master1"]).unwrap();
    let mut got: Vec<Received> = Vec::new();
    let mut buf = [0u8; 512];
    let start = Instant::now();
    loop {
        let ended = seen.lock().unwrap().ended;
        if ended.is_some_and(|e| e.elapsed() > Duration::from_secs(4))
            || start.elapsed() > Duration::from_secs(60)
        {
            break;
        }
        let Ok((n, _)) = udp.recv_from(&mut buf) else {
            continue;
        };
        let at = Instant::now();
        let at_unix = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap()
            .as_secs_f64();
        let v = verifier
            .verify(&buf[..n])
            .unwrap_or_else(|e| panic!("an M the gateway would refuse: {e}"));
        let LinkMessage::MasterState {
            t,
            lat_deg,
            lon_deg,
            heading_deg,
            speed_mps,
        } = v.message
        else {
            panic!("not an M: {:?}", v.message);
        };
        let (x, y) = ltp.from_wgs84(lat_deg, lon_deg);
        got.push(Received {
            at,
            at_unix,
            stamp: t,
            x,
            y,
            heading_deg,
            speed: speed_mps,
        });
    }
    terminate(&mut master.0);
    let mut err = String::new();
    std::io::Read::read_to_string(master.0.stderr.as_mut().unwrap(), &mut err).unwrap();
    terminate(&mut fake.0);
    let _ = watcher.join();
    let w = seen.lock().unwrap();
    eprintln!("{err}");
    assert!(w.ended.is_some(), "gpsd never reported the end of the log");
    let last_valid = w
        .tpv
        .iter()
        .rev()
        .find(|(_, m)| *m >= 2)
        .map(|(t, _)| *t)
        .expect("no valid TPV from gpsd");
    assert_eq!(
        w.tpv.iter().any(|(t, m)| *m < 2 && *t > last_valid),
        no_fix > 0,
        "gpsd's no-fix TPVs after the path: {:?}",
        w.tpv.iter().rev().take(5).collect::<Vec<_>>()
    );

    // Content: enough M at 2 Hz over the ~17 s of valid fixes (gpsd takes the first second
    // or two to learn the cycle), each one on the path at one of its epochs, with that
    // epoch's heading and speed.
    assert!(got.len() >= 20, "only {} M datagrams: {err}", got.len());
    let mut worst_pos: f64 = 0.0;
    let mut worst_heading: f64 = 0.0;
    let mut on_turn = 0;
    for m in &got {
        let (k, d) = epochs
            .iter()
            .enumerate()
            .map(|(k, e)| (k, (e.x - m.x).hypot(e.y - m.y)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap();
        let dh = angle_diff_deg(m.heading_deg, epochs[k].heading_deg);
        assert!(
            d <= 0.1,
            "M at ({:.3}, {:.3}) is {d:.3} m from the path",
            m.x,
            m.y
        );
        assert!(
            dh <= 0.1,
            "M heading {:.2}° against the path's {:.2}° at epoch {k}",
            m.heading_deg,
            epochs[k].heading_deg
        );
        assert!((m.speed - SPEED).abs() <= 0.01, "speed {}", m.speed);
        if (40..80).contains(&k) {
            on_turn += 1;
        }
        worst_pos = worst_pos.max(d);
        worst_heading = worst_heading.max(dh);
    }
    assert!(on_turn >= 5, "only {on_turn} M on the turn");
    // Timing, from the 1 s rule: no M carries a fix older than 1 s (its stamp is the fix's
    // receipt on the master's clock, the same host's), and the last one reaches us within
    // 1 s (plus scheduling) of gpsd's last valid TPV.
    let worst_age = got
        .iter()
        .map(|m| m.at_unix - m.stamp)
        .fold(f64::MIN, f64::max);
    assert!(
        worst_age <= MAX_FIX_AGE_S + SCHEDULING_SLACK_S,
        "an M arrived {worst_age:.3} s after its fix"
    );
    let last = got.last().unwrap();
    let after = last.at.saturating_duration_since(last_valid).as_secs_f64();
    assert!(
        last.at <= last_valid + Duration::from_secs_f64(MAX_FIX_AGE_S + SCHEDULING_SLACK_S),
        "the last M arrived {after:.3} s after the last valid fix"
    );
    // The master said why it stopped.
    assert!(
        err.contains(summary),
        "master's summary, without {summary:?}: {err}"
    );
    eprintln!(
        "gpsd test {name}: {} M, {on_turn} on the turn; worst position {worst_pos:.4} m, heading \
         {worst_heading:.4}°; worst fix age on arrival {worst_age:.3} s; last M {after:.3} s \
         after the last valid TPV",
        got.len()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
