//! The manager commands the fleet from the page, through the master (issue #23 item 2): real
//! processes — a `gateway` (its embedded simulated tractor), `master --operator` and the
//! `supervisor` with its audit trail — over real UDP and zenoh on loopback. The page's requests
//! (HTTP, as the page sends them) go to the supervisor, which signs them as the operator id and
//! sends them to the master on zenoh; the master judges them and commands the slave; the
//! master's command board (`GET /api/commands`) shows the slave's status coming back.
//! Without the token nothing is sent; a GOTO 2.5 km away, a d out of range, an unknown slave and
//! RE-ENGAGE with nothing to re-engage are refused with their reasons; the audit trail lists
//! every action with its outcome, in order.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

#[path = "../../../gateway/tests/common/hostile_files.rs"]
mod hostile_files;
use hostile_files::s;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpStream, UdpSocket};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const MASTER: &str = env!("CARGO_BIN_EXE_master");
const SUPERVISOR: &str = env!("CARGO_BIN_EXE_supervisor");
const TOKEN: &str = "operator-test-token-0123456789";

fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// One HTTP request; (status, body).
fn http(addr: &str, method: &str, path: &str, token: Option<&str>, body: &str) -> (u16, String) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let auth = token.map_or(String::new(), |t| format!("Authorization: Bearer {t}\r\n"));
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\n{auth}Content-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    let mut reply = String::new();
    s.read_to_string(&mut reply).unwrap();
    let status = reply
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("no status in {reply:?}"));
    let body = reply
        .split_once("\r\n\r\n")
        .map(|(_, b)| b.to_owned())
        .unwrap_or_default();
    (status, body)
}

fn command(addr: &str, token: Option<&str>, target: &str, cmd: &str) -> (u16, serde_json::Value) {
    let (st, body) = http(
        addr,
        "POST",
        "/api/command",
        token,
        &format!("{{\"target\":\"{target}\",\"command\":{cmd}}}"),
    );
    let v = serde_json::from_str(&body).unwrap_or(serde_json::Value::String(body));
    (st, v)
}

/// slave1's entry on the master's board, as the supervisor last heard it.
fn board_entry(addr: &str) -> Option<serde_json::Value> {
    let (st, body) = http(addr, "GET", "/api/commands", None, "");
    assert_eq!(st, 200, "{body}");
    let v: serde_json::Value = serde_json::from_str(&body).unwrap();
    v.as_array()?
        .iter()
        .flat_map(|b| b["commands"].as_array().cloned().unwrap_or_default())
        .find(|e| e["slave"] == "slave1")
}

/// Wait (at most `limit`) until slave1's board entry satisfies `ok`.
fn wait_board(
    addr: &str,
    limit: Duration,
    ok: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let start = Instant::now();
    loop {
        let e = board_entry(addr);
        if let Some(e) = &e
            && ok(e)
        {
            return e.clone();
        }
        assert!(start.elapsed() < limit, "board never got there: {e:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// slave1's gate in its own telemetry, as the supervisor last heard it.
fn gate(addr: &str) -> Option<String> {
    let (st, body) = http(addr, "GET", "/api/fleet", None, "");
    assert_eq!(st, 200, "{body}");
    let v: serde_json::Value = serde_json::from_str(&body).unwrap();
    v["vehicles"]
        .as_array()?
        .iter()
        .find(|x| x["key"] == "fleet1/slave1")
        .and_then(|x| x["state"]["gate"].as_str().map(str::to_owned))
}

fn wait_gate(addr: &str, want: &str) {
    let start = Instant::now();
    loop {
        let g = gate(addr);
        if g.as_deref() == Some(want) {
            return;
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "gate {g:?}, never {want}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// One RFC 4180 line (quoted fields, "" inside quotes).
fn csv_fields(line: &str) -> Vec<String> {
    let (mut out, mut cur, mut quoted, mut chars) =
        (Vec::new(), String::new(), false, line.chars().peekable());
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => out.push(std::mem::take(&mut cur)),
            _ => cur.push(c),
        }
    }
    out.push(cur);
    out
}

struct Kill(Child);
impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn the_page_commands_a_real_slave_through_the_master_and_every_action_is_audited() {
    let gw_bin = Path::new(MASTER).with_file_name("gateway");
    assert!(gw_bin.is_file(), "{} missing", gw_bin.display());
    let d = common::temp("operator", "e2e");
    let key = common::secret(
        &d,
        "link.key",
        &format!("tractor-link-key-v1 {}\n", "3c".repeat(32)),
    );
    let token = common::secret(&d, "token", &format!("{TOKEN}\n"));
    let cfg = d.join("gw.toml");
    std::fs::write(
        &cfg,
        "[link]\nmaster_ids = [\"master1\"]\nslave_id = \"slave1\"\nsupervisor_ids = [\"supervisor1\"]\n\n[origin]\nlat_deg = 43.0731\nlon_deg = 141.3375\n",
    )
    .unwrap();
    let db = d.join("audit.db");
    let gw_port = free_udp_port();
    let zenoh_port = common::free_port();
    let mut sup = Kill(
        Command::new(SUPERVISOR)
            .args(["--http", "127.0.0.1:0", "--bind", "127.0.0.1:0"])
            .args([
                "--key",
                s(&key),
                "--token-file",
                s(&token),
                "--audit",
                s(&db),
            ])
            .args(["--operator-id", "operator1", "--zenoh-no-multicast"])
            .args(["--zenoh-listen", &format!("tcp/127.0.0.1:{zenoh_port}")])
            .env_remove("RUST_LOG")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let mut line = String::new();
    BufReader::new(sup.0.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line
        .trim()
        .strip_prefix("supervisor: open http://")
        .and_then(|a| a.strip_suffix('/'))
        .unwrap_or_else(|| panic!("no address in {line:?}"))
        .to_owned();
    let gw = Kill(
        Command::new(&gw_bin)
            .args(["--key", s(&key), "--config", s(&cfg)])
            .args([
                "--listen",
                &format!("127.0.0.1:{gw_port}"),
                "--duration",
                "90",
            ])
            .args(["--telemetry", "--zenoh-no-multicast", "--zenoh-connect"])
            .arg(format!("tcp/127.0.0.1:{zenoh_port}"))
            .env_remove("RUST_LOG")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let mut master = Kill(
        Command::new(MASTER)
            .args(["--pose", "sim", "--scenario", "follow", "--config", s(&cfg)])
            .args([
                "--key",
                s(&key),
                "--target",
                &format!("127.0.0.1:{gw_port}"),
            ])
            .args([
                "--slave",
                "slave1",
                "--operator",
                "operator1",
                "--duration",
                "80",
            ])
            .args(["--zenoh-no-multicast", "--zenoh-connect"])
            .arg(format!("tcp/127.0.0.1:{zenoh_port}"))
            .env_remove("RUST_LOG")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    // The supervisor hears the master's board (zenoh connected): slave1, no command yet.
    let e = wait_board(&addr, Duration::from_secs(30), |_| true);
    assert_eq!(e["life"], "idle", "{e}");
    assert!(e["command"].is_null(), "{e}");

    let follow = r#"{"kind":"follow","distance_m":5,"angle_deg":90}"#;
    // Without the token: refused, nothing sent.
    let (st, _) = command(&addr, None, "fleet1/slave1", follow);
    assert_eq!(st, 401);
    let (st, _) = command(
        &addr,
        Some("wrong-token-0123456789"),
        "fleet1/slave1",
        follow,
    );
    assert_eq!(st, 401);
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(board_entry(&addr).unwrap()["life"], "idle");

    // FOLLOW d = 5 m, gamma = 90 deg: accepted by the master, acknowledged by the slave's SF.
    let (st, r) = command(&addr, Some(TOKEN), "fleet1/slave1", follow);
    assert_eq!(st, 200, "{r}");
    assert_eq!(r["accepted"], true, "{r}");
    assert_eq!(r["master"], "master1", "{r}");
    let e = wait_board(&addr, Duration::from_secs(20), |e| {
        e["life"] == "acknowledged"
    });
    assert_eq!(e["command"]["kind"], "follow", "{e}");
    assert_eq!(e["command"]["distance_m"], 5.0, "{e}");
    eprintln!(
        "FOLLOW acknowledged {} s after the master's first send",
        e["ack_latency_s"]
    );

    // Refusals, each with its reason; none changes the slave's command.
    let far = r#"{"kind":"goto","lat_deg":43.0960,"lon_deg":141.3375,"heading_deg":0}"#;
    let (st, r) = command(&addr, Some(TOKEN), "fleet1/slave1", far);
    assert_eq!(st, 422, "{r}");
    assert!(r["reason"].as_str().unwrap().contains("2000 m"), "{r}");
    let (st, r) = command(
        &addr,
        Some(TOKEN),
        "fleet1/slave1",
        r#"{"kind":"follow","distance_m":150,"angle_deg":90}"#,
    );
    assert_eq!(st, 422, "{r}");
    assert!(r["reason"].as_str().unwrap().contains("distance"), "{r}");
    let (st, r) = command(&addr, Some(TOKEN), "fleet1/slave9", follow);
    assert_eq!(st, 404, "{r}");
    assert!(
        r["reason"].as_str().unwrap().contains("no master lists"),
        "{r}"
    );
    let e = board_entry(&addr).unwrap();
    assert_eq!(e["command"]["distance_m"], 5.0, "{e}");

    // FOLLOW engages the slave (its own telemetry says so).
    wait_gate(&addr, "engaged");
    // STOP through the master: acknowledged by SS. RE-ENGAGE then has nothing to re-engage (the
    // last command is the STOP); a FOLLOW engages again.
    let (st, r) = command(&addr, Some(TOKEN), "fleet1/slave1", r#"{"kind":"stop"}"#);
    assert_eq!(st, 200, "{r}");
    wait_board(&addr, Duration::from_secs(20), |e| {
        e["life"] == "acknowledged" && e["command"]["kind"] == "stop"
    });
    wait_gate(&addr, "disengaged");
    let (st, r) = command(
        &addr,
        Some(TOKEN),
        "fleet1/slave1",
        r#"{"kind":"reengage"}"#,
    );
    assert_eq!(st, 409, "{r}");
    let (st, r) = command(&addr, Some(TOKEN), "fleet1/slave1", follow);
    assert_eq!(st, 200, "{r}");
    wait_board(&addr, Duration::from_secs(20), |e| {
        e["life"] == "acknowledged" && e["command"]["kind"] == "follow"
    });
    wait_gate(&addr, "engaged");

    // The page's own STOP (the safety path: a CS straight to the gateway, signed as the
    // supervisor id). Its SS goes to the supervisor; the master, its FOLLOW acknowledged, sends
    // nothing more: nothing re-engages the slave but the operator.
    let before = board_entry(&addr).unwrap();
    let (st, body) = http(
        &addr,
        "POST",
        "/api/stop",
        Some(TOKEN),
        r#"{"target":"fleet1/slave1"}"#,
    );
    assert_eq!(st, 200, "{body}");
    assert!(body.contains("\"confirmed\":true"), "{body}");
    wait_gate(&addr, "disengaged");
    std::thread::sleep(Duration::from_millis(2000));
    assert_eq!(
        gate(&addr).as_deref(),
        Some("disengaged"),
        "re-engaged on its own"
    );
    let held = board_entry(&addr).unwrap();
    assert_eq!(held["sends"], before["sends"], "re-sent on its own: {held}");
    // RE-ENGAGE: the FOLLOW in force, sent again.
    let (st, r) = command(
        &addr,
        Some(TOKEN),
        "fleet1/slave1",
        r#"{"kind":"reengage"}"#,
    );
    assert_eq!(st, 200, "{r}");
    assert_eq!(r["command"]["kind"], "follow", "{r}");
    let t_held = held["sent_unix"].as_f64().unwrap();
    wait_board(&addr, Duration::from_secs(20), |e| {
        e["life"] == "acknowledged" && e["sent_unix"].as_f64().unwrap() > t_held
    });
    wait_gate(&addr, "engaged");

    // The master ends: its summary counts what it took and refused.
    let pid = nix::unistd::Pid::from_raw(master.0.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM).unwrap();
    let _ = master.0.wait();
    let mut err = String::new();
    master
        .0
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    drop(gw);
    drop(sup);
    // The audit trail: every action and its outcome, in order.
    let ex = Command::new(SUPERVISOR)
        .args(["--audit", s(&db), "--export", "csv"])
        .output()
        .unwrap();
    let text = String::from_utf8(ex.stdout).unwrap();
    let rows: Vec<Vec<String>> = text.lines().skip(1).map(csv_fields).collect();
    // Releases come from the slave's telemetry, interleaved as it happened: judged apart.
    let releases: Vec<&Vec<String>> = rows.iter().filter(|r| r[2] == "release").collect();
    assert!(
        releases.len() == 2
            && releases
                .iter()
                .all(|r| r[5] == "fleet1/slave1" && r[6].starts_with("stop command (CS)")),
        "{text}"
    );
    let summary: Vec<(String, String, String)> = rows
        .iter()
        .filter(|r| r[2] != "release")
        .map(|r| (r[2].clone(), r[4].clone(), r[6].clone()))
        .collect();
    let expect: &[(&str, &str, &str)] = &[
        ("action", "FOLLOW", "sent to fleet1/master1"),
        ("outcome", "FOLLOW", "accepted by master1"),
        ("action", "GOTO", "sent to fleet1/master1"),
        ("outcome", "GOTO", "refused: target is"),
        ("action", "FOLLOW", "refused: "),
        ("action", "FOLLOW", "refused: no master lists"),
        ("action", "STOP (via the master)", "sent to fleet1/master1"),
        ("outcome", "STOP (via the master)", "accepted by master1"),
        ("action", "RE-ENGAGE", "refused: nothing to re-engage"),
        ("action", "FOLLOW", "sent to fleet1/master1"),
        ("outcome", "FOLLOW", "accepted by master1"),
        ("action", "STOP", "sent to 1 vehicle(s)"),
        ("outcome", "STOP", "confirmed in"),
        ("action", "RE-ENGAGE: FOLLOW", "sent to fleet1/master1"),
        ("outcome", "RE-ENGAGE: FOLLOW", "accepted by master1"),
    ];
    assert_eq!(summary.len(), expect.len(), "{text}");
    for ((kind, what, outcome), (k, w, o)) in summary.iter().zip(expect) {
        assert_eq!(kind, k, "{text}");
        assert!(what.starts_with(w), "{what} vs {w}: {text}");
        assert!(outcome.starts_with(o), "{outcome} vs {o}: {text}");
    }
    assert!(!err.contains("panicked"), "{err}");
    // Taken: FOLLOW, STOP, FOLLOW, RE-ENGAGE; refused by the master: the GOTO 2.5 km away (the
    // supervisor refused d = 150 m and slave9 itself: they never reached the master).
    assert!(
        err.contains("operator requests: accepted 4, refused 1 (link 0:")
            && err.contains("target outside the field 1)"),
        "{err}"
    );
}

/// A master asked to take operator requests it could not judge refuses to start, by name.
#[test]
fn master_refuses_an_operator_setup_it_cannot_keep() {
    let d = common::temp("operator", "setup");
    let key = common::secret(
        &d,
        "link.key",
        &format!("tractor-link-key-v1 {}\n", "3c".repeat(32)),
    );
    let field = |name: &str, text: &str| {
        let p = d.join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let not_json = field("not-json.geojson", "{ nope");
    let open_ring = field(
        "open.geojson",
        r#"{"type":"Polygon","coordinates":[[[0,0],[1,0],[1,1],[0,1]]]}"#,
    );
    let k = s(&key);
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["--insecure", "--slave", "slave1", "--operator", "operator1"],
            "--operator needs --key",
        ),
        (
            vec!["--key", k, "--operator", "operator1"],
            "--operator needs the roster",
        ),
        (
            vec!["--key", k, "--slave", "slave1", "--field", s(&open_ring)],
            "--field is the operators' field map: it needs --operator",
        ),
        (
            vec![
                "--key",
                k,
                "--slave",
                "slave1",
                "--operator",
                "operator1",
                "--field",
                s(&not_json),
            ],
            "not JSON",
        ),
        (
            vec![
                "--key",
                k,
                "--slave",
                "slave1",
                "--operator",
                "operator1",
                "--field",
                s(&open_ring),
            ],
            "the ring is not closed",
        ),
        (
            vec!["--key", k, "--slave", "slave1", "--operator", "slave1"],
            "--operator",
        ),
        (
            vec!["--key", k, "--slave", "slave1", "--operator", "master1"],
            "--operator",
        ),
        (
            vec!["--key", k, "--slave", "slave1", "--operator", "bad id!"],
            "--operator",
        ),
    ];
    for (args, want) in cases {
        let mut all = vec!["--pose", "sim", "--duration", "5"];
        all.extend(&args);
        let out = hostile_files::run(MASTER, &all);
        assert_eq!(out.code, Some(1), "{args:?}: {}", out.stderr);
        assert!(out.stderr.contains(want), "{args:?}: {}", out.stderr);
        assert!(!out.stderr.contains("panicked"), "{args:?}: {}", out.stderr);
    }
}
