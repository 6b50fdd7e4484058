//! Operator override: the steering controller's Guidance Machine Info (ISO 11783-7, PGN 44032)
//! says when the operator took over or the steering system left guidance. Any such field — and
//! the configured operator-present input — disengages at once, and engaging is refused while it
//! lasts, so re-engagement needs a new master command after the override has cleared (openpilot:
//! disengage on the rising edge of a driver override).
//!
//! | AGMI field (SPN) | override when |
//! |---|---|
//! | mechanical system lockout (5243) | Active (the operator's lockout switch) |
//! | steering system readiness (5242) | anything but Ready (not ready, error, not available) |
//! | steering input position status (5241) | Active (the operator's steering input is used) |
//! | request reset command status (5240) | ResetRequired (the steering asks us to stop steering) |
//! | command exit reason code (5725) | any code but 0 "no reason, all clear" and 63 "not available" |
//! | remote engage switch (9726) | not On, when it is the configured operator-present input |

use dbc::Sig;
use dbc::messages::Agmi;
use serde::{Deserialize, Serialize};
use std::fmt;

/// Which input says the operator is present and agrees to automatic operation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum OperatorPresentInput {
    /// None configured (the robot tractor runs unmanned; the master is the supervisor).
    #[default]
    None,
    /// AGMI's remote engage switch (SPN 9726) must read On while engaged.
    RemoteEngageSwitch,
}

/// Settings (`[operator]` in the configuration file).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct OperatorConfig {
    /// The operator-present input.
    pub operator_present: OperatorPresentInput,
}

/// The operator-related fields of the latest AGMI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SteeringStatus {
    /// SPN 5243.
    pub lockout: Sig,
    /// SPN 5242.
    pub readiness: Sig,
    /// SPN 5241.
    pub input_position: Sig,
    /// SPN 5240.
    pub reset_request: Sig,
    /// SPN 5725.
    pub exit_reason: Sig,
    /// SPN 9726.
    pub remote_engage: Sig,
}

impl SteeringStatus {
    /// The fields of a decoded AGMI.
    pub fn from_agmi(m: &Agmi) -> Self {
        Self {
            lockout: m.mechanical_system_lockout,
            readiness: m.steering_readiness,
            input_position: m.steering_input_position,
            reset_request: m.request_reset_cmd_status,
            exit_reason: m.exit_reason_code,
            remote_engage: m.remote_engage_switch,
        }
    }
}

/// Why the operator override holds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OverrideCause {
    /// Mechanical system lockout active.
    Lockout,
    /// Steering system not ready (the raw state).
    NotReady(Sig),
    /// The operator's steering input is in use.
    SteeringInput,
    /// The steering controller requests a reset to "not intended to steer".
    ResetRequested,
    /// The steering controller reports an exit reason code.
    ExitReason(u8),
    /// The operator-present input is off.
    OperatorAbsent(Sig),
}

fn exit_reason_name(code: u8) -> &'static str {
    Agmi::DEF
        .signals
        .iter()
        .find(|s| s.name == "ExitReasonCode")
        .and_then(|s| s.values.iter().find(|(v, _)| *v == u64::from(code)))
        .map_or("manufacturer specific", |(_, n)| n)
}

/// A 2-bit state as the standard names it: 0 off / not ready, 1 on / ready.
fn state_name(s: Sig) -> &'static str {
    match s {
        Sig::Value(v) if v < 0.5 => "off",
        Sig::Value(_) => "on",
        Sig::Error => "error",
        Sig::NotAvailable => "not available",
        Sig::Special(_) => "undefined",
    }
}

impl fmt::Display for OverrideCause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            OverrideCause::Lockout => write!(f, "mechanical system lockout active (SPN 5243)"),
            OverrideCause::NotReady(s) => {
                write!(
                    f,
                    "steering system not ready ({}, SPN 5242)",
                    state_name(*s)
                )
            }
            OverrideCause::SteeringInput => {
                write!(f, "operator steering input active (SPN 5241)")
            }
            OverrideCause::ResetRequested => {
                write!(f, "steering controller requests reset (SPN 5240)")
            }
            OverrideCause::ExitReason(c) => write!(
                f,
                "steering exit reason code {c} {} (SPN 5725)",
                exit_reason_name(*c)
            ),
            OverrideCause::OperatorAbsent(s) => write!(
                f,
                "operator-present input (remote engage switch, SPN 9726) {}",
                state_name(*s)
            ),
        }
    }
}

/// The first override cause in `status`, if any.
pub fn override_cause(status: &SteeringStatus, cfg: &OperatorConfig) -> Option<OverrideCause> {
    if status.lockout == Agmi::MECHANICAL_SYSTEM_LOCKOUT_ACTIVE {
        return Some(OverrideCause::Lockout);
    }
    if status.readiness != Agmi::STEERING_READINESS_READY {
        return Some(OverrideCause::NotReady(status.readiness));
    }
    if status.input_position == Agmi::STEERING_INPUT_POSITION_ACTIVE {
        return Some(OverrideCause::SteeringInput);
    }
    if status.reset_request == Agmi::REQUEST_RESET_CMD_STATUS_RESET_REQUIRED {
        return Some(OverrideCause::ResetRequested);
    }
    if let Sig::Value(c) = status.exit_reason
        && status.exit_reason != Agmi::EXIT_REASON_CODE_NO_REASON_ALL_CLEAR
    {
        return Some(OverrideCause::ExitReason(c.round().clamp(0.0, 63.0) as u8));
    }
    if cfg.operator_present == OperatorPresentInput::RemoteEngageSwitch
        && status.remote_engage != Agmi::REMOTE_ENGAGE_SWITCH_ON
    {
        return Some(OverrideCause::OperatorAbsent(status.remote_engage));
    }
    None
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn clear() -> SteeringStatus {
        SteeringStatus {
            lockout: Agmi::MECHANICAL_SYSTEM_LOCKOUT_NOT_ACTIVE,
            readiness: Agmi::STEERING_READINESS_READY,
            input_position: Sig::NotAvailable,
            reset_request: Sig::NotAvailable,
            exit_reason: Sig::NotAvailable,
            remote_engage: Sig::NotAvailable,
        }
    }

    #[test]
    fn every_field_that_says_the_operator_took_over_is_an_override() {
        let cfg = OperatorConfig::default();
        assert_eq!(override_cause(&clear(), &cfg), None);
        let all_clear = SteeringStatus {
            exit_reason: Agmi::EXIT_REASON_CODE_NO_REASON_ALL_CLEAR,
            input_position: Agmi::STEERING_INPUT_POSITION_NOT_ACTIVE,
            reset_request: Agmi::REQUEST_RESET_CMD_STATUS_RESET_NOT_REQUIRED,
            ..clear()
        };
        assert_eq!(override_cause(&all_clear, &cfg), None);
        let cases = [
            (
                SteeringStatus {
                    lockout: Agmi::MECHANICAL_SYSTEM_LOCKOUT_ACTIVE,
                    ..clear()
                },
                OverrideCause::Lockout,
            ),
            (
                SteeringStatus {
                    readiness: Agmi::STEERING_READINESS_NOT_READY,
                    ..clear()
                },
                OverrideCause::NotReady(Agmi::STEERING_READINESS_NOT_READY),
            ),
            (
                SteeringStatus {
                    readiness: Sig::NotAvailable,
                    ..clear()
                },
                OverrideCause::NotReady(Sig::NotAvailable),
            ),
            (
                SteeringStatus {
                    input_position: Agmi::STEERING_INPUT_POSITION_ACTIVE,
                    ..clear()
                },
                OverrideCause::SteeringInput,
            ),
            (
                SteeringStatus {
                    reset_request: Agmi::REQUEST_RESET_CMD_STATUS_RESET_REQUIRED,
                    ..clear()
                },
                OverrideCause::ResetRequested,
            ),
            (
                SteeringStatus {
                    exit_reason: Agmi::EXIT_REASON_CODE_OPERATOR_OVERRIDE,
                    ..clear()
                },
                OverrideCause::ExitReason(3),
            ),
        ];
        for (s, want) in cases {
            assert_eq!(override_cause(&s, &cfg), Some(want), "{s:?}");
        }
        assert_eq!(
            OverrideCause::ExitReason(3).to_string(),
            "steering exit reason code 3 OperatorOverride (SPN 5725)"
        );
    }

    #[test]
    fn the_remote_engage_switch_counts_only_when_configured() {
        let cfg = OperatorConfig {
            operator_present: OperatorPresentInput::RemoteEngageSwitch,
        };
        assert_eq!(override_cause(&clear(), &OperatorConfig::default()), None);
        assert_eq!(
            override_cause(&clear(), &cfg),
            Some(OverrideCause::OperatorAbsent(Sig::NotAvailable))
        );
        let on = SteeringStatus {
            remote_engage: Agmi::REMOTE_ENGAGE_SWITCH_ON,
            ..clear()
        };
        assert_eq!(override_cause(&on, &cfg), None);
    }

    #[test]
    fn decoded_from_a_real_frame() {
        let m = Agmi {
            estimated_curvature: Sig::Value(0.0),
            mechanical_system_lockout: Agmi::MECHANICAL_SYSTEM_LOCKOUT_NOT_ACTIVE,
            steering_readiness: Agmi::STEERING_READINESS_READY,
            steering_input_position: Agmi::STEERING_INPUT_POSITION_ACTIVE,
            request_reset_cmd_status: Sig::NotAvailable,
            guidance_limit_status: Agmi::GUIDANCE_LIMIT_STATUS_NOT_LIMITED,
            exit_reason_code: Agmi::EXIT_REASON_CODE_OPERATOR_OVERRIDE,
            remote_engage_switch: Sig::NotAvailable,
        };
        let f = m.to_frame(0x13, 0xFF).unwrap();
        let s = SteeringStatus::from_agmi(&Agmi::from_frame(&f).unwrap());
        assert_eq!(
            override_cause(&s, &OperatorConfig::default()),
            Some(OverrideCause::SteeringInput)
        );
    }
}
