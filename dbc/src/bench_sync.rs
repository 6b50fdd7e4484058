//! The test-bench lockstep protocol (proprietary B PGN 65520, `BenchSync` in tractor.dbc).
//!
//! Per step N the bench clock (master-sim) sends `Tick(N, datagrams)`; the plant steps its model
//! to N*dt, sends its feedback and `PlantDone(N)`; the gateway, once it has seen `PlantDone(N)`
//! and the master's first `datagrams` datagrams, runs its control period and sends its commands
//! and `GatewayDone(N)`; then the clock sends the next tick. Every frame of step N therefore
//! lands in one order on any bus that keeps each sender's frames in the order sent, so a run
//! repeats bit for bit. vcan keeps that order only for a sender that stays on one CPU: the
//! lockstep nodes pin themselves (`realtime::pin_to_current_cpu`). A real tractor never sees
//! it.

use crate::messages::BenchSync;
use crate::{DbcError, Frame, Sig};

/// Source address of the bench clock.
pub const BENCH_ADDRESS: u8 = 0xF9;

/// One lockstep event.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sync {
    /// Step `step` begins; the master has sent `datagrams` datagrams so far.
    Tick {
        /// Step number.
        step: u32,
        /// Datagrams the master sent before this tick.
        datagrams: u16,
    },
    /// The plant finished step `step`.
    PlantDone(u32),
    /// The gateway finished step `step`, having sent `states` state broadcasts `V` so far
    /// (issue 13: the fleet's bench clock relays them; 0 for a pair).
    GatewayDone {
        /// Step number.
        step: u32,
        /// State broadcasts sent up to and including this step (wrapping).
        states: u16,
    },
    /// The run is over.
    End(u32),
}

impl Sync {
    /// Encode as a frame from `source`.
    pub fn to_frame(self, source: u8) -> Result<Frame, DbcError> {
        let (kind, step, n) = match self {
            Sync::Tick { step, datagrams } => (0.0, step, datagrams),
            Sync::PlantDone(s) => (1.0, s, 0),
            Sync::GatewayDone { step, states } => (2.0, step, states),
            Sync::End(s) => (3.0, s, 0),
        };
        BenchSync {
            sync_kind: Sig::Value(kind),
            step: Sig::Value(f64::from(step)),
            datagrams_sent: Sig::Value(f64::from(n)),
        }
        .to_frame(source, 0xFF)
    }

    /// Decode a frame; `None` if it is not a well-formed bench-sync frame.
    pub fn from_frame(frame: &Frame) -> Option<Self> {
        let m = BenchSync::from_frame(frame).ok()?;
        let step = m.step.value()? as u32;
        let n = m.datagrams_sent.value()? as u16;
        match m.sync_kind.value()? as u8 {
            0 => Some(Sync::Tick { step, datagrams: n }),
            1 => Some(Sync::PlantDone(step)),
            2 => Some(Sync::GatewayDone { step, states: n }),
            3 => Some(Sync::End(step)),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip() {
        for s in [
            Sync::Tick {
                step: 19_999,
                datagrams: 401,
            },
            Sync::PlantDone(7),
            Sync::GatewayDone {
                step: u32::MAX,
                states: 65_535,
            },
            Sync::End(3),
        ] {
            let f = s.to_frame(BENCH_ADDRESS).unwrap();
            assert_eq!(f.id() & 0xFF, u32::from(BENCH_ADDRESS));
            assert_eq!(Sync::from_frame(&f), Some(s));
        }
        let other = Frame::extended(0x0CF0_0400, &[0; 8]).unwrap();
        assert_eq!(Sync::from_frame(&other), None);
    }
}
