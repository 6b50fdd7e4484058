//! Key files every binary that reads a link key must judge alike (issue 27 item 2): the
//! mode (group/others access refused unless allowed), the format (one line, the header, 64
//! hex digits, not all zero) and a CR LF line end (accepted). Shared by the key-file tests of
//! the gateway, tools and fleet packages (included with `#[path]`).
#![allow(dead_code)]

use std::os::unix::fs::PermissionsExt;
use std::path::PathBuf;

/// One key file and what a binary must make of it.
#[derive(Debug, Clone)]
pub struct KeyCase {
    /// What it is, for the failure message.
    pub name: &'static str,
    /// The file.
    pub path: PathBuf,
    /// `None`: loads; `Some(words)`: refused at once, stderr naming these words.
    pub refused: Option<String>,
}

const GOOD: &str =
    "tractor-link-key-v1 5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a";

/// The cases, written under a fresh temporary directory named after `tag`.
pub fn key_cases(tag: &str) -> Vec<KeyCase> {
    let dir = std::env::temp_dir().join(format!("key-cases-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let zero = format!("tractor-link-key-v1 {}\n", "00".repeat(32));
    let table: [(&str, String, u32, Option<String>); 9] = [
        ("good, LF", format!("{GOOD}\n"), 0o600, None),
        ("good, CR LF", format!("{GOOD}\r\n"), 0o600, None),
        ("good, owner read-only", format!("{GOOD}\n"), 0o400, None),
        (
            "readable by others",
            format!("{GOOD}\n"),
            0o644,
            Some("mode 0644 gives group/others access".into()),
        ),
        (
            "readable by the group",
            format!("{GOOD}\n"),
            0o640,
            Some("mode 0640 gives group/others access".into()),
        ),
        (
            "two lines",
            format!("{GOOD}\n{GOOD}\n"),
            0o600,
            Some("a key file holds exactly one line".into()),
        ),
        (
            "a CR inside the line",
            GOOD.replacen(' ', "\r ", 1) + "\n",
            0o600,
            Some("carriage return (CR)".into()),
        ),
        (
            "too short",
            "tractor-link-key-v1 5a5a\n".into(),
            0o600,
            Some("key has 4 hex digits, expected 64".into()),
        ),
        ("all zero", zero, 0o600, Some("all-zero key".into())),
    ];
    table
        .into_iter()
        .enumerate()
        .map(|(i, (name, text, mode, refused))| {
            let path = dir.join(format!("case-{i}.key"));
            std::fs::write(&path, text).unwrap();
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(mode)).unwrap();
            KeyCase {
                name,
                path,
                refused,
            }
        })
        .collect()
}

/// Assert that a binary `what` given `case` as its key did what the case says: refused at
/// once (non-zero exit, stderr naming the file's fault) or loaded (`loaded` holds: the caller
/// judges a started run by its own output).
pub fn assert_key_case(what: &str, case: &KeyCase, code: Option<i32>, stderr: &str, loaded: bool) {
    assert!(
        !stderr.contains("panicked"),
        "{what} {}: {stderr}",
        case.name
    );
    match &case.refused {
        Some(words) => {
            assert!(
                matches!(code, Some(c) if c != 0),
                "{what} {}: exit {code:?}, expected a refusal: {stderr}",
                case.name
            );
            assert!(
                stderr.contains(words.as_str()) && stderr.contains("key file"),
                "{what} {}: stderr does not say {words:?}: {stderr}",
                case.name
            );
        }
        None => {
            assert!(
                loaded && !stderr.contains("key file"),
                "{what} {}: the key should load (exit {code:?}): {stderr}",
                case.name
            );
        }
    }
}
