//! Scenario files: every parameter of a run, with the reason for each choice where the paper
//! leaves it out. The built-in scenarios live in `tools/scenarios/*.toml`.

use serde::{Deserialize, Serialize};
use std::path::Path;

/// What the slave is told to do.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Command {
    /// CF: follow at distance d and angle gamma.
    Follow {
        /// d, m.
        distance_m: f64,
        /// gamma, deg.
        angle_deg: f64,
    },
    /// CG: go to a pose (local plane).
    Goto {
        /// Target x (east), m.
        x: f64,
        /// Target y (north), m.
        y: f64,
        /// Target heading, deg.
        heading_deg: f64,
    },
}

/// A second command to a fleet's slave (issue 13, joining and leaving a formation): a GOTO
/// out of it, or a FOLLOW in another slot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Leave {
    /// When the master sends it, s after the start (after the first command).
    pub at_s: f64,
    /// The command.
    pub command: Command,
}

/// The master's speed schedule.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SpeedSchedule {
    /// Constant speed.
    Constant {
        /// m/s.
        mps: f64,
    },
    /// v(t) = mid - amp cos(2 pi t / period): starts at the minimum.
    Sinusoid {
        /// Lowest speed, m/s.
        min_mps: f64,
        /// Highest speed, m/s.
        max_mps: f64,
        /// Period, s.
        period_s: f64,
    },
}

impl SpeedSchedule {
    /// Speed at scenario time `tau` (0 = the command).
    pub fn at(&self, tau: f64) -> f64 {
        match *self {
            SpeedSchedule::Constant { mps } => mps,
            SpeedSchedule::Sinusoid {
                min_mps,
                max_mps,
                period_s,
            } => {
                let mid = 0.5 * (min_mps + max_mps);
                let amp = 0.5 * (max_mps - min_mps);
                mid - amp * (2.0 * std::f64::consts::PI * tau / period_s).cos()
            }
        }
    }
}

/// The master tractor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MasterSpec {
    /// Start x, m.
    pub x: f64,
    /// Start y, m.
    pub y: f64,
    /// Heading of its straight path, deg.
    pub heading_deg: f64,
    /// Speed schedule.
    pub speed: SpeedSchedule,
}

/// The slave tractor's start.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlaveSpec {
    /// Start x, m.
    pub x: f64,
    /// Start y, m.
    pub y: f64,
    /// Heading, deg.
    pub heading_deg: f64,
    /// Initial speed, m/s.
    pub speed_mps: f64,
}

/// GOTO-specific settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct GotoSpec {
    /// "none", "slow_down" or "change_pathway".
    pub avoidance: Avoid,
    /// Cruise speed, m/s.
    pub cruise_mps: f64,
    /// sigma_x, m.
    pub sigma_x_m: f64,
    /// sigma_y, m.
    pub sigma_y_m: f64,
}

/// Avoidance choice.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Avoid {
    /// No avoidance (Fig. 8).
    #[default]
    None,
    /// Slow down (Eq. 26, Fig. 10).
    SlowDown,
    /// Change pathway (Eqs. 27-28, Fig. 12).
    ChangePathway,
}

/// A whole scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name.
    pub name: String,
    /// Which paper figure it sets beside.
    pub figure: String,
    /// Simulated seconds after the command.
    pub duration_s: f64,
    /// Control / simulation step, s.
    pub dt_s: f64,
    /// Master status period, s (2 Hz in the paper).
    pub status_period_s: f64,
    /// Added link delay, s (0.1 s in the paper).
    pub link_delay_s: f64,
    /// When the master sends the command, s after the start (address claims need 0.5 s).
    pub command_at_s: f64,
    /// Centre distance under which the tractors touch, m.
    pub contact_m: f64,
    /// The master.
    pub master: MasterSpec,
    /// The slave.
    pub slave: SlaveSpec,
    /// The command.
    pub command: Command,
    /// When the master sends the command, s after the start, if not at `command_at_s` (a
    /// fleet's slave joining later, issue 13); the master still starts at `command_at_s`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command_sent_at_s: Option<f64>,
    /// A second command, sent after the first (a fleet's slave leaving or changing slot).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub leave: Option<Leave>,
    /// GOTO settings.
    #[serde(default)]
    pub goto: GotoSpec,
    /// How the gateway commands speed: `j1939-direct` (TSC1 + TC1, the default) or
    /// `isobus-tecu` (Machine Selected Speed Command to the plant's tractor ECU). Every
    /// scenario runs in both (`scenario --command-profile`).
    #[serde(default)]
    pub command_profile: gateway::command::profile::CommandProfile,
}

/// Every number of a command within its range (`leave`: the second command's field names).
fn validate_command(c: &Command, leave: bool) -> Result<(), gateway::error::GatewayError> {
    use gateway::config::within;
    let name = |first: &'static str, second: &'static str| if leave { second } else { first };
    match *c {
        Command::Follow {
            distance_m,
            angle_deg,
        } => {
            within(
                name("command.distance_m", "leave.command.distance_m"),
                distance_m,
                0.1,
                100.0,
            )?;
            within(
                name("command.angle_deg", "leave.command.angle_deg"),
                angle_deg,
                -180.0,
                180.0,
            )?;
        }
        Command::Goto { x, y, heading_deg } => {
            within(name("command.x", "leave.command.x"), x, -1e5, 1e5)?;
            within(name("command.y", "leave.command.y"), y, -1e5, 1e5)?;
            within(
                name("command.heading_deg", "leave.command.heading_deg"),
                heading_deg,
                -360.0,
                360.0,
            )?;
        }
    }
    Ok(())
}

/// The built-in scenarios, by name.
pub const BUILTIN: [(&str, &str); 4] = [
    ("follow", include_str!("../scenarios/follow.toml")),
    ("goto-static", include_str!("../scenarios/goto-static.toml")),
    (
        "goto-slowdown",
        include_str!("../scenarios/goto-slowdown.toml"),
    ),
    (
        "goto-pathchange",
        include_str!("../scenarios/goto-pathchange.toml"),
    ),
];

/// A scenario error.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// Not a built-in name and not a readable file.
    #[error(
        "no scenario {0:?} (built-in: follow, goto-static, goto-slowdown, goto-pathchange, or a TOML file)"
    )]
    Unknown(String),
    /// The file could not be read: not a regular file, too large, unreadable.
    #[error(transparent)]
    File(dbc::side_file::SideFileError),
    /// A file that does not parse.
    #[error("scenario {name}: {detail}")]
    Parse {
        /// Name or path.
        name: String,
        /// Parser message.
        detail: String,
    },
}

impl Scenario {
    /// A built-in scenario by name, or a TOML file by path.
    pub fn load(name_or_path: &str) -> Result<Self, ScenarioError> {
        let text = match BUILTIN.iter().find(|(n, _)| *n == name_or_path) {
            Some((_, t)) => (*t).to_string(),
            None => {
                if Path::new(name_or_path).exists() {
                    // A regular file of at most 1 MiB (dbc::side_file).
                    dbc::side_file::read_to_string(
                        Path::new(name_or_path),
                        dbc::side_file::FileKind::Scenario,
                    )
                    .map_err(ScenarioError::File)?
                } else {
                    return Err(ScenarioError::Unknown(name_or_path.into()));
                }
            }
        };
        let sc: Self = toml::from_str(&text).map_err(|e| ScenarioError::Parse {
            name: name_or_path.into(),
            detail: e.to_string(),
        })?;
        sc.validate().map_err(|e| ScenarioError::Parse {
            name: name_or_path.into(),
            detail: e.to_string(),
        })?;
        Ok(sc)
    }

    /// Every number within its range (a scenario file is input too: no value may panic a run).
    pub fn validate(&self) -> Result<(), gateway::error::GatewayError> {
        use gateway::config::within;
        within("dt_s", self.dt_s, 0.001, 0.1)?;
        within("duration_s", self.duration_s, 0.0, 1e6)?;
        within("status_period_s", self.status_period_s, 0.05, 2.0)?;
        within("link_delay_s", self.link_delay_s, 0.0, 2.0)?;
        within("command_at_s", self.command_at_s, 0.0, 1e4)?;
        within("contact_m", self.contact_m, 0.0, 100.0)?;
        for (name, v) in [
            ("master.x", self.master.x),
            ("master.y", self.master.y),
            ("slave.x", self.slave.x),
            ("slave.y", self.slave.y),
        ] {
            within(name, v, -1e5, 1e5)?;
        }
        within("master.heading_deg", self.master.heading_deg, -360.0, 360.0)?;
        within("slave.heading_deg", self.slave.heading_deg, -360.0, 360.0)?;
        within("slave.speed_mps", self.slave.speed_mps, 0.0, 10.0)?;
        match self.master.speed {
            SpeedSchedule::Constant { mps } => within("master.speed.mps", mps, -10.0, 10.0)?,
            SpeedSchedule::Sinusoid {
                min_mps,
                max_mps,
                period_s,
            } => {
                within("master.speed.min_mps", min_mps, -10.0, 10.0)?;
                within("master.speed.max_mps", max_mps, -10.0, 10.0)?;
                within("master.speed.period_s", period_s, 0.1, 1e4)?;
            }
        }
        validate_command(&self.command, false)?;
        // The commands go out within the run, the second at least a step after the first.
        let end = self.command_at_s + self.duration_s;
        if let Some(at) = self.command_sent_at_s {
            within("command_sent_at_s", at, 0.0, end)?;
        }
        if let Some(l) = &self.leave {
            within("leave.at_s", l.at_s, self.command_time_s() + self.dt_s, end)?;
            validate_command(&l.command, true)?;
        }
        Ok(())
    }

    /// When the master sends the (first) command, s after the start.
    pub fn command_time_s(&self) -> f64 {
        self.command_sent_at_s.unwrap_or(self.command_at_s)
    }

    /// The command in force at the end of the run (the second one, if any).
    pub fn final_command(&self) -> Command {
        self.leave.map_or(self.command, |l| l.command)
    }

    /// Number of lockstep steps in the whole run.
    pub fn steps(&self) -> u32 {
        ((self.command_at_s + self.duration_s) / self.dt_s).round() as u32
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn builtins_validate_and_bad_numbers_are_refused() {
        for (name, _) in BUILTIN {
            Scenario::load(name).unwrap().validate().unwrap();
        }
        let mut sc = Scenario::load("follow").unwrap();
        for (field, v) in [("dt_s", 0.0), ("dt_s", f64::NAN), ("duration_s", 1e30)] {
            let mut bad = sc.clone();
            match field {
                "dt_s" => bad.dt_s = v,
                _ => bad.duration_s = v,
            }
            let e = bad.validate().unwrap_err().to_string();
            assert!(e.starts_with(field), "{e}");
        }
        sc.status_period_s = 0.0;
        assert!(sc.validate().is_err());
    }

    #[test]
    fn the_commands_go_out_within_the_run_the_second_after_the_first() {
        let sc = Scenario::load("follow").unwrap();
        assert_eq!((sc.command_sent_at_s, sc.leave), (None, None));
        assert_eq!(sc.command_time_s(), sc.command_at_s);
        assert_eq!(sc.final_command(), sc.command);
        // Without them a scenario writes exactly what it did before (no new keys).
        let text = toml::to_string(&sc).unwrap();
        assert!(
            !text.contains("command_sent_at_s") && !text.contains("leave"),
            "{text}"
        );
        let end = sc.command_at_s + sc.duration_s;
        let park = Command::Goto {
            x: 20.0,
            y: 0.0,
            heading_deg: 90.0,
        };
        let ok = Scenario {
            command_sent_at_s: Some(10.0),
            leave: Some(Leave {
                at_s: 10.0 + sc.dt_s,
                command: park,
            }),
            ..sc.clone()
        };
        ok.validate().unwrap();
        assert_eq!(ok.command_time_s(), 10.0);
        assert_eq!(ok.final_command(), park);
        let refused = |bad: Scenario, field: &str| {
            let e = bad.validate().unwrap_err().to_string();
            assert!(e.starts_with(field), "{field}: {e}");
        };
        for at in [f64::NAN, f64::INFINITY, -1.0, end + 0.1] {
            let bad = Scenario {
                command_sent_at_s: Some(at),
                leave: None,
                ..ok.clone()
            };
            refused(bad, "command_sent_at_s");
        }
        // Not after the first command, after the run, or not a number.
        for at in [10.0, 5.0, end + 0.1, f64::NAN] {
            let bad = Scenario {
                leave: Some(Leave {
                    at_s: at,
                    command: park,
                }),
                ..ok.clone()
            };
            refused(bad, "leave.at_s");
        }
        // Before the scenario's own command time when none is given.
        let bad = Scenario {
            command_sent_at_s: None,
            leave: Some(Leave {
                at_s: sc.command_at_s,
                command: park,
            }),
            ..ok.clone()
        };
        refused(bad, "leave.at_s");
        let bad = Scenario {
            leave: Some(Leave {
                at_s: 20.0,
                command: Command::Goto {
                    x: f64::NAN,
                    y: 0.0,
                    heading_deg: 0.0,
                },
            }),
            ..ok.clone()
        };
        refused(bad, "leave.command.x");
        let bad = Scenario {
            leave: Some(Leave {
                at_s: 20.0,
                command: Command::Follow {
                    distance_m: 0.0,
                    angle_deg: 0.0,
                },
            }),
            ..ok
        };
        refused(bad, "leave.command.distance_m");
    }
}
