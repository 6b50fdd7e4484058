//! The words of a slave's state broadcast (`V`): what it is doing and what its safety gate
//! says, as lowercase tokens on the wire.

use crate::link::LinkError;

/// The operation a slave reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum VehicleMode {
    /// No operation.
    Idle,
    /// GOTO.
    Goto,
    /// FOLLOW.
    Follow,
}

/// The state of a slave's safety gate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GateWord {
    /// Never engaged: nothing sent on its bus.
    Silent,
    /// Commanding its tractor.
    Engaged,
    /// Holding its tractor in the safe state.
    Disengaged,
}

impl VehicleMode {
    /// Every mode, in wire order.
    pub const ALL: [Self; 3] = [Self::Idle, Self::Goto, Self::Follow];

    /// The wire token.
    pub fn token(self) -> &'static str {
        match self {
            Self::Idle => "idle",
            Self::Goto => "goto",
            Self::Follow => "follow",
        }
    }

    /// The mode of a wire token.
    pub fn from_token(text: &str) -> Result<Self, LinkError> {
        Self::ALL
            .into_iter()
            .find(|m| m.token() == text)
            .ok_or_else(|| LinkError::BadWord {
                field: "mode",
                text: text.chars().take(32).collect(),
            })
    }
}

impl GateWord {
    /// Every gate state, in wire order.
    pub const ALL: [Self; 3] = [Self::Silent, Self::Engaged, Self::Disengaged];

    /// The wire token.
    pub fn token(self) -> &'static str {
        match self {
            Self::Silent => "silent",
            Self::Engaged => "engaged",
            Self::Disengaged => "disengaged",
        }
    }

    /// The gate state of a wire token.
    pub fn from_token(text: &str) -> Result<Self, LinkError> {
        Self::ALL
            .into_iter()
            .find(|g| g.token() == text)
            .ok_or_else(|| LinkError::BadWord {
                field: "gate",
                text: text.chars().take(32).collect(),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_round_trip_and_nothing_else_parses() {
        for m in VehicleMode::ALL {
            assert_eq!(VehicleMode::from_token(m.token()), Ok(m));
        }
        for g in GateWord::ALL {
            assert_eq!(GateWord::from_token(g.token()), Ok(g));
        }
        for bad in ["", "Idle", "IDLE", "idle ", "engage", "1", "follow\0"] {
            assert!(VehicleMode::from_token(bad).is_err(), "{bad:?}");
            assert!(GateWord::from_token(bad).is_err(), "{bad:?}");
        }
    }
}
