//! The junk-flood test of the master link (issue 11, item 4): the real `gateway` binary in
//! demo mode (simulated tractor), a legitimate master speaking 2 Hz statuses and FOLLOW over
//! loopback UDP, and junk senders flooding the same port with authentic-looking datagrams
//! under a wrong tag (each costs the gateway a full HMAC-SHA256) at a paced rate. Bounded and
//! self-stopping: the junk stops after `seconds`, the gateway after `seconds + 2`. FOLLOW
//! holds when the gateway engaged once and never disengaged.

use gateway::link::{Key, LinkMessage, Signer, Verifier, first_seq_now};
use std::io::Read;
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// One flood run.
#[derive(Debug, Clone)]
pub struct FloodConfig {
    /// The gateway binary.
    pub gateway: PathBuf,
    /// Working directory (key file, gateway log).
    pub dir: PathBuf,
    /// Junk duration, s (FOLLOW is engaged before it starts).
    pub seconds: f64,
    /// Junk rate, datagrams per second (all senders together).
    pub rate: f64,
    /// Junk sender threads.
    pub senders: usize,
    /// UDP port of the gateway on 127.0.0.1.
    pub port: u16,
}

/// What a flood run measured.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FloodResult {
    /// Junk datagrams sent.
    pub junk_sent: u64,
    /// Seconds the junk ran.
    pub junk_seconds: f64,
    /// Engagements and disengagements the gateway reported.
    pub engaged: u64,
    /// Disengagements, the release at the end of the run included.
    pub disengaged: u64,
    /// Of those, the release when the gateway stopped (`shutdown=` in the link report).
    pub disengaged_at_shutdown: u64,
    /// Datagrams the gateway rejected (junk it processed).
    pub rejected: u64,
    /// Datagrams it accepted (the master's).
    pub accepted: u64,
    /// Master datagrams sent.
    pub master_sent: u64,
    /// The gateway's counters line.
    pub summary: String,
}

impl FloodResult {
    /// Junk rate achieved, datagrams per second.
    pub fn rate(&self) -> f64 {
        self.junk_sent as f64 / self.junk_seconds.max(1e-9)
    }

    /// FOLLOW held: engaged once, never released before the gateway stopped.
    pub fn held(&self) -> bool {
        self.engaged == 1 && self.disengaged == self.disengaged_at_shutdown
    }
}

/// A flood failure.
#[derive(Debug, thiserror::Error)]
pub enum FloodError {
    /// Setting up or running a process or socket failed.
    #[error("flood: {0}")]
    Io(String),
}

fn io<E: std::fmt::Display>(e: E) -> FloodError {
    FloodError::Io(e.to_string())
}

fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// A fresh key file (mode 0600) from /dev/urandom.
fn write_key(path: &Path) -> Result<Key, FloodError> {
    use std::os::unix::fs::OpenOptionsExt;
    let mut b = [0u8; 32];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut b))
        .map_err(io)?;
    let text = gateway::link::generate_key_file_contents(&b).map_err(io)?;
    let _ = std::fs::remove_file(path);
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
        .map_err(io)?;
    std::io::Write::write_all(&mut f, text.as_bytes()).map_err(io)?;
    Key::load(path).map_err(io)
}

/// The field origin's M status, stamped now.
fn status(t: f64) -> LinkMessage {
    let o = gateway::config::GatewayConfig::default().origin;
    LinkMessage::MasterState {
        t,
        lat_deg: o.lat_deg,
        lon_deg: o.lon_deg,
        heading_deg: 0.0,
        speed_mps: 0.0,
    }
}

/// Junk at `rate` per second for `seconds`, paced in 1 ms slices; returns datagrams sent.
fn junk(to: SocketAddr, rate: f64, seconds: f64, stop: &AtomicBool) -> u64 {
    let Ok(sock) = UdpSocket::bind("127.0.0.1:0") else {
        return 0;
    };
    let tag = "0".repeat(64);
    let base = format!(
        "AUTH1 master1 {{}} M,{:.3},43.0731000,141.3375000,0.00,0.000 {tag}",
        unix_now()
    );
    let mut sent = 0u64;
    let start = Instant::now();
    let mut n = 1u64 << 50;
    loop {
        let el = start.elapsed().as_secs_f64();
        if el >= seconds || stop.load(Ordering::Relaxed) {
            break;
        }
        // At most 1000 per slice, so a sender that cannot keep up still stops on time.
        let due = ((rate * el) as u64).min(sent + 1000);
        while sent < due {
            n += 1;
            let d = base.replacen("{}", &n.to_string(), 1);
            if sock.send_to(d.as_bytes(), to).is_ok() {
                sent += 1;
            } else {
                break;
            }
        }
        std::thread::sleep(Duration::from_micros(500));
    }
    sent
}

fn field(text: &str, after: &str) -> u64 {
    text.split(after)
        .nth(1)
        .and_then(|s| {
            s.split(|c: char| !c.is_ascii_digit())
                .find(|p| !p.is_empty())
        })
        .and_then(|n| n.parse().ok())
        .unwrap_or(0)
}

/// Run one flood.
pub fn run(cfg: &FloodConfig) -> Result<FloodResult, FloodError> {
    std::fs::create_dir_all(&cfg.dir).map_err(io)?;
    let key_path = cfg.dir.join("flood.key");
    let key = write_key(&key_path)?;
    let log_path = cfg.dir.join("gateway.err");
    let log = std::fs::File::create(&log_path).map_err(io)?;
    let to: SocketAddr = SocketAddr::from(([127, 0, 0, 1], cfg.port));
    let gw_seconds = cfg.seconds + 3.0;
    let mut child = Command::new(&cfg.gateway)
        .args(["--key"])
        .arg(&key_path)
        .args([
            "--listen",
            &to.to_string(),
            "--duration",
            &gw_seconds.to_string(),
        ])
        .args(["--log", "info"])
        .stdout(Stdio::null())
        .stderr(Stdio::from(log))
        .spawn()
        .map_err(|e| FloodError::Io(format!("{}: {e}", cfg.gateway.display())))?;
    let stop = Arc::new(AtomicBool::new(false));
    let master_sent = Arc::new(AtomicU64::new(0));
    // The master: 2 Hz statuses from t0, FOLLOW at t0 + 1 s, its command again on an SS.
    let master = {
        let stop = stop.clone();
        let master_sent = master_sent.clone();
        let key = key.clone();
        std::thread::spawn(move || -> Result<(), FloodError> {
            let sock = UdpSocket::bind("127.0.0.1:0").map_err(io)?;
            sock.set_nonblocking(true).map_err(io)?;
            let mut signer = Signer::new("master1", key.clone(), first_seq_now()).map_err(io)?;
            let mut replies = Verifier::with_allowed_senders(key, &["slave1"]).map_err(io)?;
            let t0 = Instant::now();
            let mut next_status = 0.0;
            let mut commanded = false;
            let mut buf = [0u8; 512];
            while !stop.load(Ordering::Relaxed) {
                let el = t0.elapsed().as_secs_f64();
                let mut out = Vec::new();
                if el >= next_status {
                    out.push(status(unix_now()));
                    next_status += 0.5;
                }
                let mut again = false;
                while let Ok((n, _)) = sock.recv_from(&mut buf) {
                    if let Ok(v) = replies.verify(&buf[..n]) {
                        again |= matches!(v.message, LinkMessage::StopStatus { .. });
                    }
                }
                if (!commanded && el >= 1.0) || again {
                    commanded = true;
                    out.push(LinkMessage::FollowCommand {
                        t: unix_now(),
                        distance_m: 2.0,
                        offset_angle_deg: 45.0,
                    });
                }
                for m in out {
                    if let Ok(d) = signer.sign(&m) {
                        let _ = sock.send_to(d.as_bytes(), to);
                        master_sent.fetch_add(1, Ordering::Relaxed);
                    }
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            Ok(())
        })
    };
    // Junk from t0 + 1.5 s (engaged by then) for `seconds`.
    std::thread::sleep(Duration::from_millis(1500));
    let started = Instant::now();
    let senders: Vec<_> = (0..cfg.senders.max(1))
        .map(|_| {
            let stop = stop.clone();
            let (rate, secs) = (cfg.rate / cfg.senders.max(1) as f64, cfg.seconds);
            std::thread::spawn(move || junk(to, rate, secs, &stop))
        })
        .collect();
    let junk_sent: u64 = senders.into_iter().map(|h| h.join().unwrap_or(0)).sum();
    let junk_seconds = started.elapsed().as_secs_f64();
    // The gateway ends on its own (its --duration); the master talks until then.
    let deadline = Instant::now() + Duration::from_secs_f64(gw_seconds + 30.0);
    let status = loop {
        if let Some(s) = child.try_wait().map_err(io)? {
            break s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            stop.store(true, Ordering::Relaxed);
            return Err(FloodError::Io("the gateway did not stop".into()));
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    stop.store(true, Ordering::Relaxed);
    let _ = master.join();
    let text = std::fs::read_to_string(&log_path).map_err(io)?;
    if !status.success() {
        return Err(FloodError::Io(format!("gateway failed ({status}): {text}")));
    }
    let summary = text
        .lines()
        .find(|l| l.starts_with("gateway: link rejected"))
        .unwrap_or("")
        .to_string();
    Ok(FloodResult {
        junk_sent,
        junk_seconds,
        engaged: field(&text, "engaged="),
        disengaged: field(&summary, "; disengaged "),
        disengaged_at_shutdown: field(&summary, "shutdown="),
        rejected: field(&summary, "link rejected "),
        accepted: field(&summary, "; accepted "),
        master_sent: master_sent.load(Ordering::Relaxed),
        summary,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(summary: &str, engaged: u64) -> FloodResult {
        FloodResult {
            junk_sent: 1,
            junk_seconds: 1.0,
            engaged,
            disengaged: field(summary, "; disengaged "),
            disengaged_at_shutdown: field(summary, "shutdown="),
            rejected: field(summary, "link rejected "),
            accepted: field(summary, "; accepted "),
            master_sent: 1,
            summary: summary.to_string(),
        }
    }

    /// The release when the gateway stops is not a release during the flood; any other is.
    #[test]
    fn held_excuses_only_the_release_at_the_stop() {
        let at_stop = "gateway: link rejected 9 (bad_tag=9); accepted 3 (master1=3); re-engaged 0; disengaged 1 (shutdown=1)";
        assert!(result(at_stop, 1).held());
        let never = "gateway: link rejected 9 (bad_tag=9); accepted 3 (master1=3); re-engaged 0; disengaged 0";
        assert!(result(never, 1).held());
        let during = "gateway: link rejected 9 (bad_tag=9); accepted 3 (master1=3); re-engaged 0; disengaged 2 (master_timeout=1 shutdown=1)";
        assert!(!result(during, 1).held());
        assert!(!result(at_stop, 0).held(), "never engaged");
    }
}
