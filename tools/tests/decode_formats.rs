//! `decode` on what candump writes besides data frames (`-x` direction marks, error frames,
//! remote and CAN FD frames) and with a foreign DBC (`--dbc`, J1939 messages matched by PGN
//! from any source address), issue #12.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::PathBuf;
use std::process::Command;

fn dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("decode-formats-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn decode(log: &str, extra: &[&str]) -> (Option<i32>, String, String) {
    static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let p = dir().join(format!("log-{n}.log"));
    std::fs::write(&p, log).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_decode"))
        .arg(&p)
        .args(extra)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A `candump -L -x can0` log of a bus with trouble: our TSC1 (T), the engine's EEC1 (R), error
/// frames (controller warnings; no ACK with bus error), a remote frame and an FD frame.
const X_LOG: &str = "\
(1700000000.000000) can0 0C000080#F1FFFFFFFFFFFF10 T
(1700000000.001000) can0 0CF00400#FFFF7D2012FFFFFF R
(1700000000.002000) can0 20000004#000C000000000000 R
(1700000000.003000) can0 200000A0#0000000000000000 R
(1700000000.004000) can0 18EAFF80#R3 R
(1700000000.005000) can0 123##5001122 R
(1700000000.006000) can0 0CF00400#FFFF7D2012FFFFFF R
";

#[test]
fn x_log_with_error_remote_and_fd_frames() {
    let (code, out, err) = decode(X_LOG, &["--summary", "--strict"]);
    assert_eq!(code, Some(0), "{err}\n{out}");
    let lines: Vec<&str> = out.lines().collect();
    assert!(lines[0].contains("0C000080 TSC1 SA=0x80 DA=0x00"), "{out}");
    assert!(lines[1].contains("0CF00400 EEC1 SA=0x00"), "{out}");
    // linux/can/error.h: CAN_ERR_CRTL with RX and TX warning; CAN_ERR_ACK | CAN_ERR_BUSERROR.
    assert!(
        lines[2].ends_with("20000004 ERROR FRAME controller problem: rx warning, tx warning"),
        "{out}"
    );
    assert!(
        lines[3].ends_with("200000A0 ERROR FRAME no ack; bus error"),
        "{out}"
    );
    assert!(lines[4].ends_with("18EAFF80 REMOTE dlc=3"), "{out}");
    assert!(
        lines[5].ends_with("123 CAN FD flags=0x5 len=3 001122"),
        "{out}"
    );
    for (row, n) in [
        ("EEC1 ", "2"),
        ("TSC1 ", "1"),
        ("error frames ", "2"),
        ("remote frames ", "1"),
        ("CAN FD frames ", "1"),
        ("bad lines ", "0"),
    ] {
        let line = lines.iter().find(|l| l.starts_with(row)).unwrap();
        assert_eq!(
            line.split_whitespace().nth(row.split_whitespace().count()),
            Some(n),
            "{line}"
        );
    }
}

/// An OEM's DBC: EEC1 with other signal names (a J1939 message, matched by PGN), a proprietary
/// B message of the implement's (PGN 65280), and an 11-bit message matched exactly.
const OEM_DBC: &str = r#"VERSION ""

NS_ :

BS_:

BU_: Oem Implement

BO_ 2566848766 ImplementStatus: 8 Implement
 SG_ Boom : 0|16@1- (0.1,0) [-3276.8|3276.7] "deg" Oem
 SG_ Mode : 16|2@1+ (1,0) [0|3] "" Oem

BO_ 1280 Dash: 2 Oem
 SG_ Lamp : 15|8@0+ (1,0) [0|255] "" Implement

BA_DEF_ "ProtocolType" STRING ;
BA_DEF_ BO_ "VFrameFormat" ENUM "StandardCAN","ExtendedCAN","reserved","J1939PG";
BA_DEF_DEF_ "ProtocolType" "";
BA_DEF_DEF_ "VFrameFormat" "StandardCAN";
BA_ "ProtocolType" "J1939";
BA_ "VFrameFormat" BO_ 2566848766 3;
VAL_ 2566848766 Mode 0 "Off" 1 "Work" 2 "Transport" 3 "NotAvailable" ;
"#;

#[test]
fn a_foreign_dbc_decodes_by_pgn_from_any_source() {
    let dbc = dir().join("oem.dbc");
    std::fs::write(&dbc, OEM_DBC).unwrap();
    // The implement's status from 0x87 and 0xA3 (the DBC says 0xFE), a dash frame, and a frame
    // in neither DBC.
    let log = "\
(1700000000.000000) can0 18FF0087#F6FF01FFFFFFFFFF
(1700000000.100000) can0 18FF00A3#0A0002FFFFFFFFFF
(1700000000.200000) can0 500#0007
(1700000000.300000) can0 18FEEE00#FFFFFFFFFFFFFFFF
";
    let d = dbc.to_str().unwrap();
    let (code, out, err) = decode(log, &["--dbc", d, "--summary"]);
    assert_eq!(code, Some(0), "{err}");
    let lines: Vec<&str> = out.lines().collect();
    assert!(
        lines[0].ends_with("18FF0087 ImplementStatus SA=0x87 Boom=-1 deg Mode=Work"),
        "{out}"
    );
    assert!(
        lines[1].ends_with("18FF00A3 ImplementStatus SA=0xA3 Boom=1 deg Mode=Transport"),
        "{out}"
    );
    assert!(lines[2].ends_with("500 Dash Lamp=7"), "{out}");
    assert!(lines[3].contains("18FEEE00 ? "), "{out}");
    assert!(out.contains("ImplementStatus         2"), "{out}");
    // Without the DBC: three unknown frames, and --strict fails on them.
    let (code, out, _) = decode(log, &["--strict"]);
    assert_eq!(code, Some(2), "{out}");
    // tractor.dbc first: EEC1 is ours even with --dbc given.
    let (_, out, _) = decode(
        "(1700000000.000000) can0 0CF00401#FFFF7D2012FFFFFF\n",
        &["--dbc", d],
    );
    assert!(out.contains("EEC1 SA=0x01 "), "{out}");
}

#[test]
fn a_bad_dbc_is_refused_before_anything_is_read() {
    let bad = dir().join("bad.dbc");
    std::fs::write(&bad, "BO_ this is not a DBC").unwrap();
    let (code, out, err) = decode(X_LOG, &["--dbc", bad.to_str().unwrap()]);
    assert_eq!(code, Some(1));
    assert!(out.is_empty(), "{out}");
    assert!(err.contains("bad.dbc: not a DBC file"), "{err}");
    // One line naming where and what, not a dump of the parser's error value (issue 26 item 5).
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains(": line 1, column "), "{err}");
    assert!(err.contains("expected "), "{err}");
    for debug in [
        "Pest(",
        "Error {",
        "variant",
        "ParsingError",
        "positives",
        "line_col",
    ] {
        assert!(!err.contains(debug), "{debug:?} in {err}");
    }
    let (code, _, err) = decode(X_LOG, &["--dbc", "/nonexistent.dbc"]);
    assert_eq!(code, Some(1));
    assert!(err.contains("/nonexistent.dbc"), "{err}");
}
