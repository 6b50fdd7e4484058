//! The short, bounded flood test CI runs (the long one is `flood --seconds 60`, docs/link.md): the
//! real gateway binary, FOLLOW engaged over loopback, 3 s of junk at 5000 datagrams/s, every
//! one of them an authentic-looking datagram under a wrong tag. FOLLOW holds, every junk
//! datagram the kernel delivered is counted as rejected, the gateway exits on its own.
//! Speed is not asserted here (5000/s is 2.5 % of the measured figure).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use tools::flood::{FloodConfig, run};

#[test]
fn follow_holds_through_a_short_junk_flood() {
    // target/<profile>/deps/flood-... -> target/<profile>/gateway (built by `cargo test --workspace`).
    let exe = std::env::current_exe().unwrap();
    let gateway = exe.parent().unwrap().parent().unwrap().join("gateway");
    assert!(
        gateway.is_file(),
        "{} not built: run `cargo test --workspace` or `cargo build -p gateway` first",
        gateway.display()
    );
    let cfg = FloodConfig {
        gateway,
        dir: std::env::temp_dir().join(format!("flood-test-{}", std::process::id())),
        seconds: 3.0,
        rate: 5000.0,
        senders: 1,
        // A port free right now (the gateway binds it a moment later).
        port: std::net::UdpSocket::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port(),
    };
    let r = run(&cfg).unwrap();
    println!("{r:?}");
    assert!(r.junk_sent > 1000, "{r:?}");
    assert!(r.held(), "{r:?}");
    assert!(
        r.rejected <= r.junk_sent && r.rejected >= r.junk_sent * 9 / 10,
        "{r:?}"
    );
    assert!(r.summary.contains("bad_tag="), "{}", r.summary);
    assert!(r.accepted >= 5, "{r:?}");
}
