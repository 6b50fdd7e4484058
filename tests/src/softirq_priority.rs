//! Softirq threads at realtime priority for the realtime tests.
//!
//! On a stock (non-PREEMPT_RT) kernel, CAN frame delivery (NET_RX) and timer-wheel timeouts
//! (a socket's receive timeout) run as softirqs; when there are many, the kernel hands them to
//! the per-CPU `ksoftirqd/N` threads, which run at normal priority. Under a CPU hog those threads
//! queue behind the hog, and a SCHED_FIFO program waiting for a frame or a timeout waits with
//! them (seen: plant-vcan's period at 107 and 302 ms while SCHED_FIFO 99 probes on every CPU
//! woke on time). Raising ksoftirqd to SCHED_FIFO, below the programs, is the usual set-up of a
//! realtime CAN node on such a kernel; the tests do it in the guest before the hog starts.

use std::process::Command;

/// Put every `ksoftirqd/N` thread on SCHED_FIFO at `priority` with util-linux `chrt`; returns
/// one line per thread. Panics (the test cannot mean anything otherwise) when there is none or
/// `chrt` fails.
pub fn raise_ksoftirqd(priority: u8) -> Vec<String> {
    let mut done = Vec::new();
    let entries = std::fs::read_dir("/proc").expect("/proc");
    for e in entries.flatten() {
        let pid = e.file_name().to_string_lossy().to_string();
        if !pid.bytes().all(|b| b.is_ascii_digit()) {
            continue;
        }
        let Ok(comm) = std::fs::read_to_string(e.path().join("comm")) else {
            continue;
        };
        let comm = comm.trim();
        if !comm.starts_with("ksoftirqd/") {
            continue;
        }
        let out = Command::new("chrt")
            .args(["-f", "-p", &priority.to_string(), &pid])
            .output()
            .unwrap_or_else(|e| panic!("chrt for {comm} (pid {pid}): {e}"));
        assert!(
            out.status.success(),
            "chrt -f -p {priority} {pid} ({comm}): {}",
            String::from_utf8_lossy(&out.stderr)
        );
        done.push(format!("{comm} (pid {pid}) SCHED_FIFO {priority}"));
    }
    assert!(!done.is_empty(), "no ksoftirqd thread found in /proc");
    done.sort();
    done
}
