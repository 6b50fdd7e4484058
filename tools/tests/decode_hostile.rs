//! `decode` on hostile logs: invalid UTF-8 and over-long lines are skipped with their line
//! numbers, the rest decodes and the summary prints; the messages are capped; `--strict`
//! fails naming each kind of malformed line.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::process::{Command, Stdio};

const GOOD: &str = "(1700000000.000000) vcan0 0CF00400#FFFF7D2012FFFFFF\n";

fn decode(bytes: &[u8], extra: &[&str]) -> (Option<i32>, String, String) {
    let dir = std::env::temp_dir().join(format!("decode-hostile-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // One file per call: the tests run in parallel.
    static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let p = dir.join(format!("log-{n}.log"));
    std::fs::write(&p, bytes).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_decode"))
        .arg(&p)
        .args(extra)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn hostile() -> Vec<u8> {
    let mut b = Vec::new();
    b.extend(GOOD.as_bytes()); // 1
    b.extend(b"(1700000000.010000) vcan0 0CF00400#\xff\xfe\n"); // 2: not UTF-8
    b.extend(vec![b'A'; 100_000]); // 3: over-long
    b.push(b'\n');
    b.extend(b"garbage\n"); // 4: not a record
    b.extend(GOOD.replace("000000)", "020000)").as_bytes()); // 5
    b
}

#[test]
fn bad_lines_are_skipped_with_numbers_and_the_rest_decodes() {
    let (code, out, err) = decode(&hostile(), &["--summary"]);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("line 2: not UTF-8; skipped"), "{err}");
    assert!(
        err.contains("line 3: 100000 bytes, longer than 1024; skipped"),
        "{err}"
    );
    assert!(err.contains("line 4:"), "{err}");
    assert_eq!(out.matches("EEC1").count(), 3, "{out}"); // 2 frames + the summary row
    assert!(
        out.contains("bad lines               3 (not UTF-8 1, too long 1, not a record 1)"),
        "{out}"
    );
}

#[test]
fn strict_fails_and_names_each_kind() {
    let (code, _, err) = decode(&hostile(), &["--strict"]);
    assert_eq!(code, Some(2), "{err}");
    let last = err.lines().last().unwrap();
    assert_eq!(
        last,
        "decode: --strict: 1 line(s) not UTF-8, 1 line(s) longer than 1024 bytes, \
         1 line(s) not a candump -L record"
    );
    // A clean log passes --strict.
    let (code, _, err) = decode(GOOD.as_bytes(), &["--strict"]);
    assert_eq!(code, Some(0), "{err}");
}

#[test]
fn messages_are_capped() {
    let mut b = Vec::new();
    for _ in 0..500 {
        b.extend(b"junk line\n");
    }
    b.extend(GOOD.as_bytes());
    let (code, out, err) = decode(&b, &["--summary"]);
    assert_eq!(code, Some(0));
    assert_eq!(
        err.lines().filter(|l| l.ends_with("; skipped")).count(),
        20,
        "{err}"
    );
    assert!(
        err.contains("decode: 480 more malformed line(s) not shown"),
        "{err}"
    );
    assert!(out.contains("EEC1"), "{out}");
}
