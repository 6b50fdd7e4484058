//! Hostile paths for every file option of every binary (issue 25 item 6): `/dev/zero`,
//! `/dev/urandom`, a directory, a FIFO and a 2 MiB regular file. Each binary must exit
//! non-zero at once with a message naming the path and what is wrong, its peak memory flat.
//! Shared by the side-file tests of the gateway, plant-vcan, tools and fleet packages
//! (included with `#[path]`); each of those test files runs its cases one after another in a
//! single test, so the peak RSS of the process's waited children is that of its own cases.
#![allow(dead_code)]

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// A child still running after this long is killed and the case fails: a guard against a
/// hang (a read of /dev/zero never ends), not a speed requirement.
pub const HANG_GUARD: Duration = Duration::from_secs(10);
/// Peak resident memory any child may reach, KiB (the binaries start at a few MiB; reading
/// a 2 MiB file whole, or /dev/zero for even a moment, goes well past what they need).
pub const MAX_RSS_KIB: i64 = 64 * 1024;
/// Size of the large regular file, bytes (the side-file limit is 1 MiB).
pub const BIG_BYTES: usize = 2 << 20;

/// One hostile path and the words its error must carry.
#[derive(Debug, Clone)]
pub struct Hostile {
    /// What it is, for the failure message.
    pub name: &'static str,
    /// The path.
    pub path: PathBuf,
    /// Expected in the error.
    pub expect: &'static str,
}

/// The hostile paths, made under a fresh temporary directory named after `tag`.
pub fn hostile_paths(tag: &str) -> Vec<Hostile> {
    let dir = std::env::temp_dir().join(format!("hostile-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let a_dir = dir.join("a-directory.toml");
    std::fs::create_dir_all(&a_dir).unwrap();
    let fifo = dir.join("a-fifo.toml");
    let made = Command::new("mkfifo").arg(&fifo).status().unwrap();
    assert!(made.success(), "mkfifo");
    let big = dir.join("big.toml");
    std::fs::write(&big, vec![b'#'; BIG_BYTES]).unwrap();
    // A key or token must not be readable by others: the size is judged, not the mode.
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&big, std::fs::Permissions::from_mode(0o600)).unwrap();
    }
    vec![
        Hostile {
            name: "/dev/zero",
            path: "/dev/zero".into(),
            expect: "not a regular file (a character device)",
        },
        Hostile {
            name: "/dev/urandom",
            path: "/dev/urandom".into(),
            expect: "not a regular file (a character device)",
        },
        Hostile {
            name: "a directory",
            path: a_dir,
            expect: "not a regular file (a directory)",
        },
        Hostile {
            name: "a FIFO",
            path: fifo,
            expect: "not a regular file (a FIFO)",
        },
        Hostile {
            name: "a 2 MiB file",
            path: big,
            expect: "too large: 2097152 bytes, the limit is 1048576 bytes",
        },
    ]
}

/// How a run ended.
#[derive(Debug)]
pub struct Outcome {
    /// Exit code (None: killed by a signal).
    pub code: Option<i32>,
    /// Its standard error.
    pub stderr: String,
}

/// Run `bin args` with stdin, stdout closed and RUST_LOG unset, killing it after
/// [`HANG_GUARD`] (a failure).
pub fn run(bin: &str, args: &[&str]) -> Outcome {
    run_env(bin, args, &[])
}

/// [`run`] with environment variables.
pub fn run_env(bin: &str, args: &[&str], env: &[(&str, &str)]) -> Outcome {
    let mut cmd = Command::new(bin);
    cmd.args(args)
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    for (k, v) in env {
        cmd.env(k, v);
    }
    let mut child = cmd.spawn().unwrap();
    // Read stderr beside the wait: a chatty child must not block on a full pipe.
    let mut err = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut s = Vec::new();
        let _ = err.read_to_end(&mut s);
        String::from_utf8_lossy(&s).into_owned()
    });
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > HANG_GUARD {
            let _ = child.kill();
            let _ = child.wait();
            let stderr = reader.join().unwrap_or_default();
            panic!("{bin} {args:?} still ran after {HANG_GUARD:?} (a hang): {stderr}");
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    Outcome {
        code: status.code(),
        stderr: reader.join().unwrap(),
    }
}

/// Peak resident set of this process's largest waited child so far, KiB (getrusage(2),
/// RUSAGE_CHILDREN: the kernel's count, not the child's own report).
pub fn children_max_rss_kib() -> i64 {
    nix::sys::resource::getrusage(nix::sys::resource::UsageWho::RUSAGE_CHILDREN)
        .unwrap()
        .max_rss()
}

/// Assert that `out` is an immediate clear refusal of `h` given as `option`: a non-zero exit
/// (not a signal), stderr naming the path and `h.expect`, and no child's peak memory above
/// [`MAX_RSS_KIB`] so far.
pub fn assert_refused(what: &str, option: &str, h: &Hostile, out: &Outcome) {
    let shown = h.path.display().to_string();
    assert!(
        matches!(out.code, Some(c) if c != 0),
        "{what} {option} {}: exit {:?}, expected a non-zero exit: {}",
        h.name,
        out.code,
        out.stderr
    );
    assert!(
        out.stderr.contains(&shown) && out.stderr.contains(h.expect),
        "{what} {option} {}: stderr does not name {shown:?} and {:?}: {}",
        h.name,
        h.expect,
        out.stderr
    );
    assert!(
        !out.stderr.contains("panicked"),
        "{what} {option} {}: {}",
        h.name,
        out.stderr
    );
    let rss = children_max_rss_kib();
    assert!(
        rss < MAX_RSS_KIB,
        "{what} {option} {}: a child's peak RSS reached {rss} KiB (limit {MAX_RSS_KIB} KiB)",
        h.name
    );
}

/// A key file (mode 0600) with a valid key, for the options beside the one under test.
pub fn good_key(tag: &str) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let dir = std::env::temp_dir().join(format!("hostile-{tag}-key-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("good.key");
    let text = format!("tractor-link-key-v1 {}\n", "5a".repeat(32));
    std::fs::write(&p, text).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
    p
}

/// The path as a &str (the test paths are UTF-8).
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}
