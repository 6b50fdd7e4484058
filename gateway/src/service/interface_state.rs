//! At start: the CAN interface's state and automatic-restart setting, read over netlink
//! (socketcan's `netlink` feature). A real CAN controller with `restart-ms 0` stays bus-off
//! after a bus-off until someone restarts it by hand: the gateway warns. Virtual interfaces
//! (vcan) have no CAN parameters and are only checked for being up.

use socketcan::nl::{CanInterface, CanState};

/// What the gateway found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Finding {
    /// The interface is administratively down.
    Down,
    /// A real CAN controller with automatic restart off.
    RestartOff,
    /// The controller is not error-active (e.g. bus-off, error-passive).
    State(String),
}

/// The interface as netlink shows it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InterfaceNote {
    /// Interface name.
    pub iface: String,
    /// Up.
    pub is_up: bool,
    /// A real controller (it has bit timing); vcan is not.
    pub real: bool,
    /// restart-ms, where the interface has it.
    pub restart_ms: Option<u32>,
    /// Controller state, where the interface has it.
    pub state: Option<String>,
    /// Bit rate, where the interface has it.
    pub bitrate: Option<u32>,
}

/// The findings for an interface's settings (pure, for tests).
pub fn assess(note: &InterfaceNote) -> Vec<Finding> {
    let mut out = Vec::new();
    if !note.is_up {
        out.push(Finding::Down);
    }
    if note.real && note.restart_ms.unwrap_or(0) == 0 {
        out.push(Finding::RestartOff);
    }
    if let Some(s) = &note.state
        && s != "error-active"
    {
        out.push(Finding::State(s.clone()));
    }
    out
}

fn state_name(s: CanState) -> &'static str {
    match s {
        CanState::ErrorActive => "error-active",
        CanState::ErrorWarning => "error-warning",
        CanState::ErrorPassive => "error-passive",
        CanState::BusOff => "bus-off",
        CanState::Stopped => "stopped",
        CanState::Sleeping => "sleeping",
    }
}

/// Read `iface` over netlink; `None` where netlink cannot tell (no such interface, no
/// permission): opening the socket reports that.
pub fn describe(iface: &str) -> Option<InterfaceNote> {
    let ci = CanInterface::open(iface).ok()?;
    let d = ci.details().ok()?;
    let real = d.can.bit_timing.is_some();
    Some(InterfaceNote {
        iface: iface.to_string(),
        is_up: d.is_up,
        real,
        restart_ms: d.can.restart_ms,
        state: d.can.state.map(|s| state_name(s).to_string()),
        bitrate: d.can.bit_timing.map(|b| b.bitrate),
    })
}

impl InterfaceNote {
    /// Log what was found: one info line, and a warning per finding.
    pub fn log(&self) {
        tracing::info!(
            iface = %self.iface,
            up = self.is_up,
            real_controller = self.real,
            restart_ms = ?self.restart_ms,
            state = ?self.state,
            bitrate = ?self.bitrate,
            "CAN interface"
        );
        for f in assess(self) {
            match f {
                Finding::Down => tracing::warn!(
                    "{} is down: the gateway waits for it (ip link set up {})",
                    self.iface,
                    self.iface
                ),
                Finding::RestartOff => tracing::warn!(
                    "{} has restart-ms 0: after a bus-off it stays off until restarted by hand; \
                     set `ip link set {} type can bitrate 250000 restart-ms 100`",
                    self.iface,
                    self.iface
                ),
                Finding::State(s) => tracing::warn!("{} controller state is {s}", self.iface),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn note(real: bool, restart_ms: Option<u32>, up: bool, state: Option<&str>) -> InterfaceNote {
        InterfaceNote {
            iface: "can0".into(),
            is_up: up,
            real,
            restart_ms,
            state: state.map(str::to_string),
            bitrate: real.then_some(250_000),
        }
    }

    #[test]
    fn a_real_controller_without_automatic_restart_is_flagged() {
        assert_eq!(
            assess(&note(true, Some(0), true, Some("error-active"))),
            vec![Finding::RestartOff]
        );
        assert_eq!(
            assess(&note(true, None, true, None)),
            vec![Finding::RestartOff]
        );
        assert!(assess(&note(true, Some(100), true, Some("error-active"))).is_empty());
    }

    #[test]
    fn vcan_is_only_checked_for_being_up() {
        assert!(assess(&note(false, None, true, None)).is_empty());
        assert_eq!(assess(&note(false, None, false, None)), vec![Finding::Down]);
    }

    #[test]
    fn a_controller_not_error_active_is_flagged() {
        assert_eq!(
            assess(&note(true, Some(100), true, Some("bus-off"))),
            vec![Finding::State("bus-off".into())]
        );
    }
}
