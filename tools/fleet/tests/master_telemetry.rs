//! `master --telemetry` (issue #23 item 1): the master publishes its own state on zenoh —
//! broadcasting (engaged) with its newest fix, then, when its fixes stop, released with the
//! reason the broadcast stopped, so the page and the audit trail show a silent master. A fake
//! gpsd on loopback sends fixes for 3 s, then nothing; a zenoh peer in this test listens.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use gateway::telemetry::{Gate, Role, VehicleState};
use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, UdpSocket};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[test]
fn a_master_publishes_broadcasting_then_silent_with_the_reason() {
    let gpsd = TcpListener::bind("127.0.0.1:0").unwrap();
    let gport = gpsd.local_addr().unwrap().port();
    let udp = UdpSocket::bind("127.0.0.1:0").unwrap();
    let zep = format!("tcp/127.0.0.1:{}", free_port());
    // This test's zenoh peer listens; the master connects to it (no multicast: loopback only).
    let mut cfg = zenoh::Config::default();
    cfg.insert_json5("listen/endpoints", &format!("[\"{zep}\"]"))
        .unwrap();
    cfg.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    let session = zenoh::open(cfg).wait().unwrap();
    let seen: Arc<Mutex<Vec<VehicleState>>> = Arc::default();
    let _sub = {
        let seen = Arc::clone(&seen);
        session
            .declare_subscriber("tractor/fleet1/master1/state")
            .callback(move |s| {
                if let Ok(v) = gateway::telemetry::decode::<VehicleState>(&s.payload().to_bytes()) {
                    seen.lock().unwrap().push(v);
                }
            })
            .wait()
            .unwrap()
    };
    let child = Command::new(env!("CARGO_BIN_EXE_master"))
        .args(["--pose", &format!("gpsd:127.0.0.1:{gport}")])
        .args([
            "--insecure",
            "--target",
            &udp.local_addr().unwrap().to_string(),
        ])
        .args([
            "--telemetry",
            "--zenoh-connect",
            &zep,
            "--zenoh-no-multicast",
        ])
        .args(["--duration", "7"])
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (mut conn, _) = gpsd.accept().unwrap();
    let mut watch = String::new();
    BufReader::new(conn.try_clone().unwrap())
        .read_line(&mut watch)
        .unwrap();
    let start = Instant::now();
    while start.elapsed() < Duration::from_millis(3000) {
        conn.write_all(
            b"{\"class\":\"TPV\",\"mode\":3,\"lat\":43.0731,\"lon\":141.3375,\"track\":90.0,\"speed\":1.0}\r\n",
        )
        .unwrap();
        std::thread::sleep(Duration::from_millis(200));
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let seen = seen.lock().unwrap();
    assert!(!seen.is_empty(), "no state on zenoh: {err}");
    assert!(
        seen.iter()
            .all(|s| s.role == Role::Master && s.vehicle == "master1")
    );
    let engaged: Vec<&VehicleState> = seen.iter().filter(|s| s.gate == Gate::Engaged).collect();
    assert!(!engaged.is_empty(), "never broadcasting: {:?}", seen.last());
    let e = engaged[0];
    assert_eq!(
        (e.lat_deg, e.lon_deg, e.speed_mps),
        (Some(43.0731), Some(141.3375), Some(1.0))
    );
    assert!(
        e.pose.is_some() && e.mode.starts_with("broadcasting M"),
        "{e:?}"
    );
    // After the fixes stop: released, with the 1 s rule's reason, and it stays so.
    let last = seen.last().unwrap();
    assert_eq!(last.gate, Gate::Disengaged, "{last:?}");
    assert_eq!(last.mode, "silent");
    let why = last.disengage_reason.as_deref().unwrap_or("");
    assert!(why.contains("old"), "the reason: {why:?}");
    let first_silent = seen
        .iter()
        .position(|s| s.gate == Gate::Disengaged)
        .unwrap();
    assert!(
        seen[first_silent..]
            .iter()
            .all(|s| s.gate == Gate::Disengaged)
    );
    // In the order published.
    assert!(seen.windows(2).all(|w| w[0].seq < w[1].seq));
}
