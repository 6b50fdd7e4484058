//! SIGTERM (systemd's stop), SIGINT (Ctrl-C) and SIGHUP: the first one asks the control loop to
//! release the tractor and stop cleanly; a second one exits at once (status 128 + signal).

use gateway::safety::gate::StopCause;
use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
use std::sync::Arc;
use std::sync::atomic::{AtomicI32, Ordering};

/// The stop request, set from the signal thread, read by the control loop every wake-up; the
/// signal thread also wakes the loop at once through [`StopSignals::wake`].
#[derive(Debug, Clone)]
pub struct StopSignals {
    signal: Arc<AtomicI32>,
    wake: crossbeam_channel::Receiver<()>,
}

fn name(sig: i32) -> &'static str {
    match sig {
        SIGTERM => "SIGTERM",
        SIGINT => "SIGINT",
        SIGHUP => "SIGHUP",
        _ => "signal",
    }
}

impl StopSignals {
    /// Install the handlers (a thread of signal-hook's iterator).
    pub fn install() -> std::io::Result<Self> {
        let mut signals = signal_hook::iterator::Signals::new([SIGTERM, SIGINT, SIGHUP])?;
        let signal = Arc::new(AtomicI32::new(0));
        let flag = Arc::clone(&signal);
        let (tx, wake) = crossbeam_channel::bounded::<()>(1);
        std::thread::Builder::new()
            .name("stop-signals".into())
            .spawn(move || {
                for sig in signals.forever() {
                    if flag.swap(sig, Ordering::SeqCst) != 0 {
                        eprintln!("gateway: second {}: exiting at once", name(sig));
                        std::process::exit(128 + sig);
                    }
                    let _ = tx.try_send(());
                }
            })?;
        Ok(Self { signal, wake })
    }

    /// Ready once a stop signal came (for the control loop's wait).
    pub fn wake(&self) -> &crossbeam_channel::Receiver<()> {
        &self.wake
    }

    /// The stop asked for, if any.
    pub fn requested(&self) -> Option<StopCause> {
        match self.signal.load(Ordering::SeqCst) {
            0 => None,
            sig => Some(StopCause::Signal(name(sig))),
        }
    }
}
