//! The plant crate's error type.

use thiserror::Error;

/// What was wrong with a call into the virtual tractor, and with which value.
#[derive(Debug, Error)]
pub enum PlantError {
    /// The plant configuration is invalid.
    #[error("plant configuration: {0}")]
    Config(String),
    /// A time step that is not finite and > 0.
    #[error("time step {dt_s} s must be finite and > 0")]
    InvalidTimeStep {
        /// The rejected step, s.
        dt_s: f64,
    },
    /// A non-finite model input.
    #[error("{what} = {value} is not finite")]
    NonFiniteInput {
        /// Which input.
        what: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// A wheel angle at or beyond +-90 degrees (tan(delta) undefined).
    #[error("steering angle {delta_rad} rad must lie strictly inside (-pi/2, pi/2)")]
    SteeringAngleOutOfRange {
        /// The rejected angle, rad.
        delta_rad: f64,
    },
    /// A gear outside neutral..=top.
    #[error("gear {gear} is outside 0..={gears}")]
    GearOutOfRange {
        /// The rejected gear.
        gear: i32,
        /// Number of forward gears.
        gears: i32,
    },
    /// The tractor profile is invalid.
    #[error(transparent)]
    Profile(#[from] dbc::profile::ProfileError),
    /// A fault setting outside its range.
    #[error("fault {what} = {value} is out of range ({range})")]
    FaultOutOfRange {
        /// Which setting.
        what: &'static str,
        /// The rejected value.
        value: f64,
        /// The allowed range.
        range: &'static str,
    },
    /// The CAN bus failed in a way the plant cannot carry on from.
    #[error("CAN bus: {0}")]
    Bus(#[from] dbc::bus::BusError),
    /// No frame arrived in lockstep for too long (the bench clock is gone).
    #[error("lockstep: no frame received for {waited_s} s")]
    LockstepSilent {
        /// How long the plant waited, s.
        waited_s: f64,
    },
    /// Writing an output file failed.
    #[error("writing {path}: {detail}")]
    Output {
        /// The file.
        path: String,
        /// OS detail.
        detail: String,
    },
}

/// Checks a simulation time step.
///
/// # Errors
/// [`PlantError::InvalidTimeStep`] unless `dt_s` is finite and > 0.
pub fn check_dt(dt_s: f64) -> Result<(), PlantError> {
    if dt_s.is_finite() && dt_s > 0.0 {
        Ok(())
    } else {
        Err(PlantError::InvalidTimeStep { dt_s })
    }
}
