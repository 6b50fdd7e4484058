//! The `master` binary without a real gpsd: a fake gpsd on loopback sends hostile lines (not
//! JSON, NaN, an out-of-range latitude, a 20 KiB line, a TPV without speed, an unterminated
//! megabyte) between good ones; only the good fixes reach the link, every bad line is counted,
//! and the broadcast stops when the fixes stop. Also `--pose sim` and bad `--pose` values.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use gateway::link::LinkMessage;
use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, UdpSocket};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_master");

/// Plain `M` datagrams on `udp` for `secs`.
fn receive_m(udp: &UdpSocket, secs: f64) -> Vec<(Instant, LinkMessage)> {
    udp.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let mut out = Vec::new();
    let mut buf = [0u8; 512];
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < secs {
        if let Ok((n, _)) = udp.recv_from(&mut buf) {
            out.push((Instant::now(), LinkMessage::parse(&buf[..n]).unwrap()));
        }
    }
    out
}

fn tpv(lat: f64, lon: f64, track: f64) -> String {
    format!(
        "{{\"class\":\"TPV\",\"mode\":3,\"lat\":{lat},\"lon\":{lon},\"track\":{track},\"speed\":0.5}}\r\n"
    )
}

#[test]
fn hostile_gpsd_lines_are_counted_and_only_good_fixes_are_broadcast() {
    let gpsd = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = gpsd.local_addr().unwrap().port();
    let udp = UdpSocket::bind("127.0.0.1:0").unwrap();
    let target = udp.local_addr().unwrap().to_string();
    let child = Command::new(BIN)
        .args(["--pose", &format!("gpsd:127.0.0.1:{port}")])
        .args(["--insecure", "--target", &target, "--duration", "6"])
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
    assert_eq!(watch, "?WATCH={\"enable\":true,\"json\":true}\n");
    let hostile: Vec<Vec<u8>> = vec![
        b"{\"class\":\"VERSION\",\"release\":\"3.22\"}\r\n".to_vec(),
        b"not json at all\r\n".to_vec(),
        b"{\"class\":\"TPV\",\"mode\":3,\"lat\":NaN,\"lon\":1,\"speed\":0,\"track\":1}\r\n"
            .to_vec(),
        tpv(95.0, 141.0, 10.0).into_bytes(),
        [vec![b'x'; 20 * 1024], b"\r\n".to_vec()].concat(),
        b"{\"class\":\"TPV\",\"mode\":3,\"lat\":43.0,\"lon\":141.0,\"track\":10.0}\r\n".to_vec(),
    ];
    for l in &hostile {
        conn.write_all(l).unwrap();
    }
    // Good fixes at 5 Hz for 2 s, each a little further north.
    let start = Instant::now();
    let mut sent = Vec::new();
    for k in 0..10 {
        let lat = 43.0 + f64::from(k) * 1e-6;
        conn.write_all(tpv(lat, 141.0, 10.0).as_bytes()).unwrap();
        sent.push(lat);
        std::thread::sleep(Duration::from_millis(200));
    }
    let last_fix = Instant::now();
    // Then an endless line: a megabyte without a newline, and silence.
    for _ in 0..256 {
        conn.write_all(&[b'y'; 4096]).unwrap();
    }
    let got = receive_m(&udp, 6.5 - start.elapsed().as_secs_f64());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(got.len() >= 3, "{} M: {err}", got.len());
    for (at, m) in &got {
        let LinkMessage::MasterState {
            lat_deg,
            lon_deg,
            heading_deg,
            speed_mps,
            ..
        } = *m
        else {
            panic!("{m:?}")
        };
        assert!(
            sent.iter().any(|s| (s - lat_deg).abs() < 1e-9),
            "M at {lat_deg}, not one of the good fixes"
        );
        assert_eq!((lon_deg, heading_deg, speed_mps), (141.0, 10.0, 0.5));
        // The 1 s rule, with 0.5 s for a loaded host.
        assert!(
            *at <= last_fix + Duration::from_millis(1500),
            "an M after the fixes stopped"
        );
    }
    for counter in [
        "refused 6 (too long 2, malformed 2, incomplete 1, out of range 1)",
        "stops: stale 1, no fix 0",
        "fixes 10,",
    ] {
        assert!(err.contains(counter), "no {counter:?} in: {err}");
    }
}

#[test]
fn pose_sim_broadcasts_the_scenario_master_at_2_hz() {
    let udp = UdpSocket::bind("127.0.0.1:0").unwrap();
    let target = udp.local_addr().unwrap().to_string();
    let child = Command::new(BIN)
        .args(["--pose", "sim", "--insecure", "--target", &target])
        .args(["--duration", "2.2"])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let got = receive_m(&udp, 3.0);
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    // Slots at 0, 0.5, 1.0, 1.5, 2.0 s: 4 or 5 on a loaded host.
    assert!((4..=5).contains(&got.len()), "{} M: {err}", got.len());
    assert!(
        got.iter()
            .all(|(_, m)| matches!(m, LinkMessage::MasterState { .. }))
    );
    assert!(err.contains("stops: stale 0, no fix 0"), "{err}");
}

#[test]
fn bad_pose_values_are_one_line_errors() {
    for (pose, says) in [
        ("serial", "expected sim, gpsd, gpsd:HOST:PORT or can:IFACE"),
        ("gpsd:host", "expected gpsd:HOST:PORT"),
        ("gpsd:host:0", "the port must be 1..=65535"),
        ("can:", "an interface name is 1 to 15 characters"),
    ] {
        let out = Command::new(BIN)
            .args(["--pose", pose, "--insecure"])
            .stdin(Stdio::null())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{pose}: {err}");
        assert!(err.contains(says), "{pose}: {err}");
    }
    let out = Command::new(BIN)
        .args(["--pose", "sim", "--gnss-source", "0xFF", "--insecure"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    // No key and no --insecure: refused before anything is sent.
    let out = Command::new(BIN).args(["--pose", "sim"]).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no link key"));
}
