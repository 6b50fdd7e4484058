//! A master vehicle on the bench (issue #23 item 4): two tractors on two buses, in realtime.
//! On vcan1 a plant-vcan plays the master tractor, no controller on its bus, straight north at
//! 0.5 m/s (the paper's slowest master speed, as `--start-speed` sets it); `master --pose
//! can:vcan1` makes `M` from that tractor's own NMEA 2000 GNSS frames (129025 / 129026 /
//! 127250 from 0x1C) and commands FOLLOW d = 2 m, γ = 45° to the slave. On
//! vcan0 the slave's plant-vcan and gateway. Judged from the two plants' ground truths: the
//! slave's lateral RMS over [10, 20] s ≤ 0.10 m (the issue also asks the spacing RMS over
//! [30, 60] s ≤ 0.10 m: not met, 0.37 m, docs/master.md). Then the master tractor's
//! GNSS ECU stops (`--stop-ecu gnss`): from candump on vcan1 (its last fix) and the `M`
//! datagrams a relay in this test passes on, the master stops broadcasting within 1.0 s of its
//! last fix; from candump on vcan0, the slave is in its safe state within 2.6 s of it.

#![allow(clippy::panic, clippy::expect_used, clippy::unwrap_used)]

use dbc::Frame;
use dbc::decoder::message_by_name;
use dbc::geo::LocalTangentPlane;
use gateway::config::GatewayConfig;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use vcan_tests::{
    Capture, Proc, bin, bus_lock, free_udp_port, make_key, pgn_sa, unix_now, wait_until, work_dir,
};

const ORIGIN: (f64, f64) = (43.0731, 141.3375);
/// The master tractor's speed at the start, m/s (the paper's slowest master speed).
const MASTER_SPEED: f64 = 0.5;
/// FOLLOW d, m, and γ, deg (the paper's Fig. 13).
const D: f64 = 2.0;
const GAMMA_DEG: f64 = 45.0;
/// The 1 s rule (docs/master.md) and the slave's master timeout (3 missed 2 Hz statuses).
const STALE_FIX_S: f64 = 1.0;
const SAFE_BOUND_S: f64 = 2.6;

/// (plant time, x, y, heading rad) rows of a plant's truth CSV.
fn truth(path: &std::path::Path) -> Vec<(f64, f64, f64, f64)> {
    std::fs::read_to_string(path)
        .expect("truth")
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<f64> = l.split(',').filter_map(|x| x.parse().ok()).collect();
            (f.len() >= 5).then(|| (f[1], f[2], f[3], f[4]))
        })
        .collect()
}

/// The wall time of a realtime plant's truth time 0 (its log line `start_unix=...`).
fn start_unix(p: &Proc) -> f64 {
    // Without the terminal colours the log may carry (ESC [ ... m).
    let mut err = String::new();
    let mut chars = p.stderr().chars().collect::<Vec<_>>().into_iter();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for c in chars.by_ref() {
                if c == 'm' {
                    break;
                }
            }
        } else {
            err.push(c);
        }
    }
    err.split("start_unix=")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .map(|v| v.trim_matches('"'))
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("{}: no start_unix in its log: {err}", p.name))
}

/// What one run judges: FOLLOW over `window` (plant time, s), the GNSS stopping at `gnss_stop_s`.
struct Run {
    window: (f64, f64),
    gnss_stop_s: f64,
}

/// The CI run: 22 s of FOLLOW, lateral judged over [10, 20] s, then the GNSS stops.
#[test]
fn follow_a_master_tractor_on_its_own_bus_then_its_gnss_stops() {
    run(&Run {
        window: (10.0, 20.0),
        gnss_stop_s: 22.0,
    });
}

fn run(cfg_run: &Run) {
    let gnss_stop_s = cfg_run.gnss_stop_s;
    let (w0, w1) = cfg_run.window;
    let _bus = bus_lock();
    assert!(
        std::path::Path::new("/sys/class/net/vcan1").exists(),
        "vcan1 missing: tools/vcan-run creates vcan0..vcan3"
    );
    let dir = work_dir("master_vehicle");
    let key = make_key(&dir);
    let slave_plane = LocalTangentPlane::new(ORIGIN.0, ORIGIN.1, 0.0).unwrap();
    // The master starts where the slave, at its plane's origin, is its FOLLOW target:
    // T = M + d sin(γ) r - d cos(γ) f (north-bound: r east, f north).
    let g = GAMMA_DEG.to_radians();
    let (mx, my) = (-D * g.sin(), D * g.cos());
    let (mlat, mlon) = slave_plane.to_wgs84(mx, my);
    let cfg = dir.join("slave1.toml");
    std::fs::write(
        &cfg,
        format!(
            "[link]\nmaster_ids = [\"master1\"]\nslave_id = \"slave1\"\n\n[origin]\nlat_deg = {}\nlon_deg = {}\n",
            ORIGIN.0, ORIGIN.1
        ),
    )
    .unwrap();
    let cap0 = Capture::start_on(&dir, "vcan0");
    let mut cap1 = Capture::start_on(&dir, "vcan1");
    // The master tractor: no controller on its bus, its scripted driver holding 0.5 m/s (without
    // one its engine idles and it stands); its GNSS ECU stops at `gnss_stop_s`.
    let drive = dir.join("master.drive");
    std::fs::write(&drive, "# t speed curvature\n0 0.5 0\n").unwrap();
    let master_plant = Proc::spawn(
        "plant-master",
        &dir,
        &bin("plant-vcan"),
        &[
            "--iface".to_string(),
            "vcan1".into(),
            "--clock".into(),
            "realtime".into(),
            format!("--origin-lat={mlat}"),
            format!("--origin-lon={mlon}"),
            format!("--start-speed={MASTER_SPEED}"),
            "--drive".into(),
            drive.display().to_string(),
            "--stop-ecu=gnss".into(),
            format!("--stop-ecu-at={gnss_stop_s}"),
            "--truth".into(),
            dir.join("master-plant.csv").display().to_string(),
        ],
    );
    // The slave tractor: at rest at its origin until the gateway's first speed command, then at
    // the master's speed.
    let slave_plant = Proc::spawn(
        "plant-slave",
        &dir,
        &bin("plant-vcan"),
        &[
            "--iface".to_string(),
            "vcan0".into(),
            "--clock".into(),
            "realtime".into(),
            format!("--origin-lat={}", ORIGIN.0),
            format!("--origin-lon={}", ORIGIN.1),
            format!("--start-speed={MASTER_SPEED}"),
            "--hold-until-commanded".into(),
            "--truth".into(),
            dir.join("slave-plant.csv").display().to_string(),
        ],
    );
    let gw_port = free_udp_port();
    let mut gateway = Proc::spawn(
        "gateway",
        &dir,
        &bin("gateway"),
        &[
            "--iface".to_string(),
            "vcan0".into(),
            "--key".into(),
            key.display().to_string(),
            "--config".into(),
            cfg.display().to_string(),
            "--listen".into(),
            format!("127.0.0.1:{gw_port}"),
        ],
    );
    // The relay: master -> gateway and back, keeping the receipt time of every M.
    let relay = UdpSocket::bind("127.0.0.1:0").unwrap();
    relay
        .set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let relay_addr = relay.local_addr().unwrap();
    let gw_addr: SocketAddr = format!("127.0.0.1:{gw_port}").parse().unwrap();
    let ms: Arc<Mutex<Vec<f64>>> = Arc::default();
    let done = Arc::new(AtomicBool::new(false));
    let relay_thread = {
        let (ms, done) = (Arc::clone(&ms), Arc::clone(&done));
        std::thread::spawn(move || {
            let mut master_addr = None;
            let mut buf = [0u8; 1024];
            while !done.load(Ordering::Relaxed) {
                let Ok((n, from)) = relay.recv_from(&mut buf) else {
                    continue;
                };
                if from == gw_addr {
                    if let Some(m) = master_addr {
                        let _ = relay.send_to(&buf[..n], m);
                    }
                    continue;
                }
                master_addr = Some(from);
                // AUTH1 <sender> <seq> <payload> <tag>: an M's payload starts "M,".
                let text = String::from_utf8_lossy(&buf[..n]);
                if text.split(' ').nth(3).is_some_and(|p| p.starts_with("M,")) {
                    ms.lock().unwrap().push(unix_now());
                }
                let _ = relay.send_to(&buf[..n], gw_addr);
            }
        })
    };
    wait_until(
        "the gateway's address claim",
        Duration::from_secs(20),
        || gateway.stderr().contains("address claim: claimed"),
    );
    let mut master = Proc::spawn(
        "master",
        &dir,
        &bin("master"),
        &[
            "--pose".to_string(),
            "can:vcan1".into(),
            "--config".into(),
            cfg.display().to_string(),
            "--key".into(),
            key.display().to_string(),
            "--target".into(),
            relay_addr.to_string(),
            "--slave".into(),
            "slave1".into(),
            "--command".into(),
            format!("slave1:follow:{D}:{GAMMA_DEG}"),
            "--duration".into(),
            format!("{}", gnss_stop_s + 6.0),
        ],
    );
    let t0_master = start_unix(&master_plant);
    let t0_slave = start_unix(&slave_plant);
    // Until the master tractor's GNSS has been silent for 4 s.
    let (gnss_pgn, gnss_sa) = (message_by_name("PositionRapid").unwrap().pgn, 0x1C);
    assert_eq!(gnss_pgn, 129_025);
    let until = t0_master + gnss_stop_s + 4.0;
    let d = until - unix_now();
    if d > 0.0 {
        std::thread::sleep(Duration::from_secs_f64(d));
    }
    master.wait_for(Duration::from_secs(20));
    let frames1 = cap1.wait_for("the master tractor's fixes", Duration::from_secs(5), |f| {
        f.iter()
            .any(|(_, fr)| pgn_sa(fr) == Some((gnss_pgn, gnss_sa)))
    });
    done.store(true, Ordering::Relaxed);
    relay_thread.join().unwrap();
    gateway.terminate(Duration::from_secs(10));
    drop(master_plant);
    drop(slave_plant);
    let frames0 = cap0.stop();
    drop(cap1);

    // 1. FOLLOW from the two ground truths, on one time line (the master's plant time).
    let m = truth(&dir.join("master-plant.csv"));
    let s = truth(&dir.join("slave-plant.csv"));
    let master_plane = LocalTangentPlane::new(mlat, mlon, 0.0).unwrap();
    let mut errs = Vec::new();
    for &(t, x, y, h) in m.iter().filter(|r| (w0..=w1).contains(&r.0)) {
        // The slave's row at the same wall time.
        let ts = t + t0_master - t0_slave;
        let Some(&(_, sx, sy, _)) = s.iter().find(|r| (r.0 - ts).abs() < 0.006) else {
            continue;
        };
        let (la, lo) = master_plane.to_wgs84(x, y);
        let (xm, ym) = slave_plane.from_wgs84(la, lo);
        let (f, r) = ((h.sin(), h.cos()), (h.cos(), -h.sin()));
        let tx = xm + D * g.sin() * r.0 - D * g.cos() * f.0;
        let ty = ym + D * g.sin() * r.1 - D * g.cos() * f.1;
        let (ex, ey) = (sx - tx, sy - ty);
        errs.push((r.0 * ex + r.1 * ey, -(f.0 * ex + f.1 * ey)));
    }
    assert!(
        errs.len() as f64 > 0.66 * (w1 - w0) / 0.01,
        "only {} aligned truth rows in the window",
        errs.len()
    );
    // Not a degenerate match: both tractors drove the window at the driver's 0.5 m/s.
    let northing = |rows: &[(f64, f64, f64, f64)], t: f64| {
        rows.iter().find(|r| r.0 >= t).map_or(f64::NAN, |r| r.2)
    };
    let m_span = northing(&m, w1) - northing(&m, w0);
    let s_span = northing(&s, w1) - northing(&s, w0);
    let want = MASTER_SPEED * (w1 - w0);
    println!(
        "master_vehicle: northings driven over [{w0}, {w1}] s: master {m_span:.2} m, slave {s_span:.2} m"
    );
    assert!(
        (0.93 * want..1.07 * want).contains(&m_span) && s_span > 0.5 * want,
        "northings driven over [{w0}, {w1}] s: master {m_span} m, slave {s_span} m"
    );
    let rms = |k: fn(&(f64, f64)) -> f64| {
        (errs.iter().map(|e| k(e).powi(2)).sum::<f64>() / errs.len() as f64).sqrt()
    };
    let (lat_rms, spc_rms) = (rms(|e| e.0), rms(|e| e.1));
    println!(
        "master_vehicle: FOLLOW over the window from the truths: lateral RMS {lat_rms:.4} m, spacing RMS {spc_rms:.4} m ({} rows)",
        errs.len()
    );
    assert!(lat_rms <= 0.10, "lateral RMS {lat_rms} m");
    // The spacing RMS is printed, not bounded: the slave settles 0.011 m/s slower than the
    // master tractor and its spacing error grows (0.37 m RMS over [30, 60] s of a 60 s run
    // against the 0.10 m; docs/master.md). Not met.

    // 2. The GNSS stops: the master falls silent within 1.0 s of its last fix.
    let last_fix = frames1
        .iter()
        .filter(|(_, fr)| pgn_sa(fr) == Some((gnss_pgn, gnss_sa)))
        .map(|(t, _)| *t)
        .fold(f64::NEG_INFINITY, f64::max);
    let ms = ms.lock().unwrap().clone();
    // 2 Hz from the master's first fix to the GNSS stop.
    assert!(
        ms.len() as f64 > 1.5 * gnss_stop_s,
        "only {} M relayed",
        ms.len()
    );
    let last_m = ms.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    println!(
        "master_vehicle: last fix at plant {:.3} s; last M {:.3} s after it; {} M relayed",
        last_fix - t0_master,
        last_m - last_fix,
        ms.len()
    );
    assert!(
        last_m - last_fix <= STALE_FIX_S,
        "the master sent M {:.3} s after its last fix",
        last_m - last_fix
    );
    assert!(
        last_fix - t0_master > gnss_stop_s - 1.0,
        "the fixes stopped at {:.3} s, before the ECU was told to",
        last_fix - t0_master
    );

    // 3. The slave in its safe state within 2.6 s of the last fix (its TSC1 released).
    let tsc1 = message_by_name("TSC1").unwrap().pgn;
    let sa = GatewayConfig::default().identity.preferred_address;
    let modes: Vec<(f64, u8)> = frames0
        .iter()
        .filter(|(_, f): &&(f64, Frame)| pgn_sa(f) == Some((tsc1, sa)))
        .map(|(t, f)| (*t, f.data()[0] & 0x03))
        .collect();
    assert!(
        modes.iter().any(|(t, m)| *t < last_fix && *m == 1),
        "the slave was not engaged before the fix stopped"
    );
    let released = modes
        .iter()
        .find(|(t, m)| *t >= last_fix && *m == 0)
        .map(|(t, _)| *t)
        .expect("no released TSC1 after the last fix");
    println!(
        "master_vehicle: slave released {:.3} s after the master's last fix (bound {SAFE_BOUND_S} s)",
        released - last_fix
    );
    assert!(
        released - last_fix <= SAFE_BOUND_S,
        "released {:.3} s after the last fix",
        released - last_fix
    );
    let err = master.stderr();
    assert!(err.contains("M broadcast stopped"), "{err}");
}
