//! The tractor profile: geometry, tyres, actuator limits, engine, transmission and the
//! drivetrain look-up table, shared by the gateway and the plant.
//!
//! Stored as TOML (`profiles/tractor.toml` is the default, embedded in the binary). The file
//! gives steering angles in degrees (`max_angle_deg`, `max_rate_deg_s`); they are converted to
//! radians here, at the edge, and every struct below is SI. Everything is validated on load.

use std::path::Path;

use serde::Deserialize;
use thiserror::Error;

use crate::drivetrain::DrivetrainTable;

/// The embedded default profile text.
pub const DEFAULT_PROFILE_TOML: &str = include_str!("../profiles/tractor.toml");

/// Why a profile could not be loaded.
#[derive(Debug, Error)]
pub enum ProfileError {
    /// The file could not be read: missing, not a regular file, too large
    /// ([`crate::side_file`]).
    #[error(transparent)]
    File(#[from] crate::side_file::SideFileError),
    /// The text is not valid TOML for a profile (syntax, missing or unknown key, wrong type).
    #[error("tractor profile is not valid: {0}")]
    Parse(#[from] toml::de::Error),
    /// A value is outside its allowed range.
    #[error("tractor profile: {field} = {value} must be {expected}")]
    OutOfRange {
        /// The TOML key, `section.key`.
        field: &'static str,
        /// The rejected value (in the file's unit).
        value: f64,
        /// What was expected.
        expected: &'static str,
    },
    /// rated <= idle, or (rated - idle) is not a whole number of rpm steps.
    #[error(
        "tractor profile: rpm range idle {idle_rpm} .. rated {rated_rpm} is not a positive whole number of {step_rpm} rpm steps"
    )]
    RpmRangeNotOnGrid {
        /// Idle speed, rpm.
        idle_rpm: f64,
        /// Rated speed, rpm.
        rated_rpm: f64,
        /// Step, rpm.
        step_rpm: f64,
    },
    /// The drivetrain table has no gears.
    #[error("tractor profile: drivetrain table has no gears")]
    NoGears,
    /// The table has a different number of gears than the transmission.
    #[error(
        "tractor profile: transmission has {gears} gears but the drivetrain table has {table_gears}"
    )]
    GearCountMismatch {
        /// `transmission.gears`.
        gears: u32,
        /// Entries in `drivetrain.speed_at_rated_mps`.
        table_gears: usize,
    },
    /// Gear speeds are not strictly increasing.
    #[error(
        "tractor profile: gear {gear} speed {speed_mps} m/s is not above the previous gear's {previous_mps} m/s"
    )]
    TableNotIncreasing {
        /// The offending gear (1-based).
        gear: usize,
        /// Its speed at rated rpm, m/s.
        speed_mps: f64,
        /// The previous gear's, m/s.
        previous_mps: f64,
    },
}

/// Vehicle body and tyres: the parameters of the two-degree-of-freedom model (Eqs. 14-21).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleParams {
    /// m, kg.
    pub mass_kg: f64,
    /// I, yaw moment of inertia, kg m^2.
    pub yaw_inertia_kgm2: f64,
    /// a, COG to front axle, m.
    pub cog_to_front_axle_m: f64,
    /// b, COG to rear axle, m.
    pub cog_to_rear_axle_m: f64,
    /// K_f, cornering power of ONE front tyre, N/rad (the equations use 2 K_f).
    pub cornering_power_front_n_per_rad: f64,
    /// K_r, cornering power of ONE rear tyre, N/rad.
    pub cornering_power_rear_n_per_rad: f64,
    /// Time constant of ground speed following the drivetrain, s (0 = none).
    pub speed_lag_s: f64,
}

impl VehicleParams {
    /// Wheelbase L = a + b, m.
    #[must_use]
    pub fn wheelbase_m(&self) -> f64 {
        self.cog_to_front_axle_m + self.cog_to_rear_axle_m
    }

    /// Stability factor A of the 2-DOF model, s^2/m^2: steady-state r = V delta / (L (1 + A V^2)),
    /// A = -m (a K_f - b K_r) / (2 L^2 K_f K_r) (from Eqs. 20-21 with d/dt = 0). A > 0 understeers.
    #[must_use]
    pub fn stability_factor_s2_per_m2(&self) -> f64 {
        let l = self.wheelbase_m();
        let kf = self.cornering_power_front_n_per_rad;
        let kr = self.cornering_power_rear_n_per_rad;
        -self.mass_kg * (self.cog_to_front_axle_m * kf - self.cog_to_rear_axle_m * kr)
            / (2.0 * l * l * kf * kr)
    }
}

/// Steering actuator, SI (the TOML gives degrees).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SteeringParams {
    /// Front wheel angle limit, rad (TOML `max_angle_deg`).
    pub max_angle_rad: f64,
    /// Wheel angle rate limit, rad/s (TOML `max_rate_deg_s`).
    pub max_rate_rad_s: f64,
    /// First-order lag time constant, s (0 = none).
    pub lag_s: f64,
}

/// Engine and governor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EngineParams {
    /// Low idle, rpm.
    pub idle_rpm: f64,
    /// Rated speed, rpm.
    pub rated_rpm: f64,
    /// Engine speed command resolution, rpm (100 in the paper).
    pub step_rpm: f64,
    /// Governor slew rate, rpm/s.
    pub slew_rpm_per_s: f64,
}

/// Transmission.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TransmissionParams {
    /// Number of forward gears (8 in the paper).
    pub gears: u32,
    /// Time for one one-gear shift, s.
    pub shift_delay_s: f64,
    /// Whether gear-to-gear shifts are allowed while moving (else only at standstill).
    pub shift_while_moving: bool,
}

/// The whole tractor profile.
#[derive(Debug, Clone, PartialEq)]
pub struct TractorProfile {
    /// Body and tyres.
    pub vehicle: VehicleParams,
    /// Steering actuator.
    pub steering: SteeringParams,
    /// Engine and governor.
    pub engine: EngineParams,
    /// Transmission.
    pub transmission: TransmissionParams,
    /// The speed look-up table (engine speed x gear -> ground speed).
    pub drivetrain: DrivetrainTable,
}

// ---- file format (edge units) ----

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ProfileFile {
    vehicle: VehicleFile,
    steering: SteeringFile,
    engine: EngineFile,
    transmission: TransmissionFile,
    drivetrain: DrivetrainFile,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct VehicleFile {
    mass_kg: f64,
    yaw_inertia_kgm2: f64,
    cog_to_front_axle_m: f64,
    cog_to_rear_axle_m: f64,
    cornering_power_front_n_per_rad: f64,
    cornering_power_rear_n_per_rad: f64,
    speed_lag_s: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SteeringFile {
    max_angle_deg: f64,
    max_rate_deg_s: f64,
    lag_s: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct EngineFile {
    idle_rpm: f64,
    rated_rpm: f64,
    step_rpm: f64,
    slew_rpm_per_s: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TransmissionFile {
    gears: u32,
    shift_delay_s: f64,
    shift_while_moving: bool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct DrivetrainFile {
    speed_at_rated_mps: Vec<f64>,
}

fn check(
    field: &'static str,
    value: f64,
    ok: bool,
    expected: &'static str,
) -> Result<f64, ProfileError> {
    if value.is_finite() && ok {
        Ok(value)
    } else {
        Err(ProfileError::OutOfRange {
            field,
            value,
            expected,
        })
    }
}

fn positive(field: &'static str, v: f64) -> Result<f64, ProfileError> {
    check(field, v, v > 0.0, "a finite value > 0")
}

fn non_negative(field: &'static str, v: f64) -> Result<f64, ProfileError> {
    check(field, v, v >= 0.0, "a finite value >= 0")
}

impl TractorProfile {
    /// The embedded default profile (`dbc/profiles/tractor.toml`).
    ///
    /// # Errors
    /// Only if the embedded file is broken (a test guards against that).
    pub fn default_profile() -> Result<Self, ProfileError> {
        Self::from_toml_str(DEFAULT_PROFILE_TOML)
    }

    /// Parses and validates a profile from TOML text.
    ///
    /// # Errors
    /// [`ProfileError::Parse`] for bad TOML, missing or unknown keys; the other variants for
    /// values out of range (every number finite; masses, lengths, tyre, rates > 0; lags and
    /// delays >= 0; steering limit in (0, 89] deg; gear speeds strictly increasing and one per
    /// gear; rpm span a whole number of steps).
    pub fn from_toml_str(text: &str) -> Result<Self, ProfileError> {
        let f: ProfileFile = toml::from_str(text)?;
        let v = &f.vehicle;
        let vehicle = VehicleParams {
            mass_kg: positive("vehicle.mass_kg", v.mass_kg)?,
            yaw_inertia_kgm2: positive("vehicle.yaw_inertia_kgm2", v.yaw_inertia_kgm2)?,
            cog_to_front_axle_m: positive("vehicle.cog_to_front_axle_m", v.cog_to_front_axle_m)?,
            cog_to_rear_axle_m: positive("vehicle.cog_to_rear_axle_m", v.cog_to_rear_axle_m)?,
            cornering_power_front_n_per_rad: positive(
                "vehicle.cornering_power_front_n_per_rad",
                v.cornering_power_front_n_per_rad,
            )?,
            cornering_power_rear_n_per_rad: positive(
                "vehicle.cornering_power_rear_n_per_rad",
                v.cornering_power_rear_n_per_rad,
            )?,
            speed_lag_s: non_negative("vehicle.speed_lag_s", v.speed_lag_s)?,
        };
        let s = &f.steering;
        let steering = SteeringParams {
            max_angle_rad: check(
                "steering.max_angle_deg",
                s.max_angle_deg,
                s.max_angle_deg > 0.0 && s.max_angle_deg <= 89.0,
                "in (0, 89] degrees",
            )?
            .to_radians(),
            max_rate_rad_s: positive("steering.max_rate_deg_s", s.max_rate_deg_s)?.to_radians(),
            lag_s: non_negative("steering.lag_s", s.lag_s)?,
        };
        let e = &f.engine;
        let engine = EngineParams {
            idle_rpm: e.idle_rpm,
            rated_rpm: e.rated_rpm,
            step_rpm: e.step_rpm,
            slew_rpm_per_s: positive("engine.slew_rpm_per_s", e.slew_rpm_per_s)?,
        };
        let t = &f.transmission;
        let transmission = TransmissionParams {
            gears: t.gears,
            shift_delay_s: non_negative("transmission.shift_delay_s", t.shift_delay_s)?,
            shift_while_moving: t.shift_while_moving,
        };
        // Validates the rpm values too.
        let drivetrain = DrivetrainTable::new(
            e.idle_rpm,
            e.rated_rpm,
            e.step_rpm,
            f.drivetrain.speed_at_rated_mps.clone(),
        )?;
        let table_gears = f.drivetrain.speed_at_rated_mps.len();
        if usize::try_from(t.gears).ok() != Some(table_gears) {
            return Err(ProfileError::GearCountMismatch {
                gears: t.gears,
                table_gears,
            });
        }
        Ok(Self {
            vehicle,
            steering,
            engine,
            transmission,
            drivetrain,
        })
    }

    /// Reads, parses and validates a profile file.
    ///
    /// # Errors
    /// [`ProfileError::File`] if the file cannot be read (a regular file of at most
    /// [`crate::side_file::MAX_SIDE_FILE_BYTES`]), else as [`Self::from_toml_str`].
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ProfileError> {
        let text =
            crate::side_file::read_to_string(path.as_ref(), crate::side_file::FileKind::Profile)?;
        Self::from_toml_str(&text)
    }

    /// Wheelbase L = a + b, m.
    #[must_use]
    pub fn wheelbase_m(&self) -> f64 {
        self.vehicle.wheelbase_m()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap (CONVENTIONS.md)
mod tests {
    use super::*;

    #[test]
    fn default_profile_loads_with_documented_values() {
        let p = TractorProfile::default_profile().unwrap();
        assert!((p.wheelbase_m() - 2.10).abs() < 1e-12);
        assert_eq!(p.vehicle.mass_kg, 3000.0);
        assert!((p.steering.max_angle_rad - 38f64.to_radians()).abs() < 1e-12);
        assert!((p.steering.max_rate_rad_s - 25f64.to_radians()).abs() < 1e-12);
        assert_eq!(p.engine.step_rpm, 100.0);
        assert_eq!(p.transmission.gears, 8);
        assert_eq!(p.drivetrain.gears(), 8);
        let a = p.vehicle.stability_factor_s2_per_m2();
        assert!(a > 0.0 && a < 1e-3, "mild understeer expected, A = {a}");
    }

    fn with(key_line: &str, replacement: &str) -> String {
        assert!(DEFAULT_PROFILE_TOML.contains(key_line), "{key_line}");
        DEFAULT_PROFILE_TOML.replace(key_line, replacement)
    }

    #[test]
    fn rejects_out_of_range_values() {
        let cases = [
            ("mass_kg = 3000.0", "mass_kg = -1.0", "vehicle.mass_kg"),
            (
                "yaw_inertia_kgm2 = 3500.0",
                "yaw_inertia_kgm2 = nan",
                "vehicle.yaw_inertia_kgm2",
            ),
            (
                "max_angle_deg = 38.0",
                "max_angle_deg = 95.0",
                "steering.max_angle_deg",
            ),
            ("lag_s = 0.15", "lag_s = -0.1", "steering.lag_s"),
            (
                "slew_rpm_per_s = 800.0",
                "slew_rpm_per_s = inf",
                "engine.slew_rpm_per_s",
            ),
            (
                "shift_delay_s = 0.5",
                "shift_delay_s = -1.0",
                "transmission.shift_delay_s",
            ),
        ];
        for (from, to, field) in cases {
            match TractorProfile::from_toml_str(&with(from, to)) {
                Err(ProfileError::OutOfRange { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{to}: {other:?}"),
            }
        }
    }

    #[test]
    fn rejects_inconsistent_tables() {
        let t = with("gears = 8", "gears = 7");
        assert!(matches!(
            TractorProfile::from_toml_str(&t),
            Err(ProfileError::GearCountMismatch {
                gears: 7,
                table_gears: 8
            })
        ));
        let t = with("1.19, 1.51", "1.51, 1.19");
        assert!(matches!(
            TractorProfile::from_toml_str(&t),
            Err(ProfileError::TableNotIncreasing { gear: 4, .. })
        ));
        let t = with("rated_rpm = 2600.0", "rated_rpm = 700.0");
        assert!(matches!(
            TractorProfile::from_toml_str(&t),
            Err(ProfileError::RpmRangeNotOnGrid { .. })
        ));
    }

    #[test]
    fn rejects_bad_toml_and_unknown_keys() {
        assert!(matches!(
            TractorProfile::from_toml_str("not toml ["),
            Err(ProfileError::Parse(_))
        ));
        let t = with("mass_kg = 3000.0", "mass_kg = 3000.0\nmass_lb = 6600.0");
        assert!(matches!(
            TractorProfile::from_toml_str(&t),
            Err(ProfileError::Parse(_))
        ));
    }

    #[test]
    fn load_reads_files_and_reports_missing_ones() {
        let path =
            std::env::temp_dir().join(format!("tractor-profile-{}.toml", std::process::id()));
        std::fs::write(&path, DEFAULT_PROFILE_TOML).unwrap();
        let p = TractorProfile::load(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        assert_eq!(p, TractorProfile::default_profile().unwrap());
        assert!(matches!(
            TractorProfile::load("/nonexistent/tractor.toml"),
            Err(ProfileError::File(_))
        ));
    }
}
