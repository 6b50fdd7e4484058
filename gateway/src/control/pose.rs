//! Planar pose in the world frame and angle wrapping.
//!
//! World frame (paper Eqs. 22-24): X east, Y north; heading phi measured from north, clockwise
//! positive, radians. A vehicle moving at speed V with heading phi has velocity
//! `V * (sin phi, cos phi)`; its right-hand side is `(cos phi, -sin phi)`.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

use super::error::{ControlError, ensure_finite};

/// Wraps an angle to (-pi, pi]. Non-finite input is returned unchanged (NaN stays NaN).
#[must_use]
pub fn wrap_angle(angle: f64) -> f64 {
    if !angle.is_finite() {
        return angle;
    }
    let w = angle.rem_euclid(TAU); // [0, 2 pi)
    if w > PI { w - TAU } else { w }
}

/// Heading (from north, clockwise) of a direction vector `(east, north)`.
#[must_use]
pub fn heading_of(direction: Vector2<f64>) -> f64 {
    direction.x.atan2(direction.y)
}

/// Forward unit vector `(sin phi, cos phi)` for heading `phi`.
#[must_use]
pub fn forward_unit(heading: f64) -> Vector2<f64> {
    Vector2::new(heading.sin(), heading.cos())
}

/// Right-hand unit vector `(cos phi, -sin phi)` for heading `phi`.
#[must_use]
pub fn right_unit(heading: f64) -> Vector2<f64> {
    Vector2::new(heading.cos(), -heading.sin())
}

/// A vehicle's pose: position of its reference point (the COG) and heading.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// East, m.
    pub x: f64,
    /// North, m.
    pub y: f64,
    /// Heading from north, clockwise positive, rad.
    pub heading: f64,
}

impl Pose {
    /// A pose from its parts (no validation; see [`Pose::validate`]).
    #[must_use]
    pub const fn new(x: f64, y: f64, heading: f64) -> Self {
        Self { x, y, heading }
    }

    /// Position as a vector `(east, north)`.
    #[must_use]
    pub fn position(&self) -> Vector2<f64> {
        Vector2::new(self.x, self.y)
    }

    /// Forward unit vector.
    #[must_use]
    pub fn forward(&self) -> Vector2<f64> {
        forward_unit(self.heading)
    }

    /// Right-hand unit vector.
    #[must_use]
    pub fn right(&self) -> Vector2<f64> {
        right_unit(self.heading)
    }

    /// Errors if any component is non-finite; `what` names the pose in the error.
    pub fn validate(&self, what: &'static str) -> Result<(), ControlError> {
        ensure_finite(what, self.x)?;
        ensure_finite(what, self.y)?;
        ensure_finite(what, self.heading)?;
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap (CONVENTIONS.md)
mod tests {
    use super::*;

    #[test]
    fn wrap_angle_maps_into_half_open_interval() {
        assert!((wrap_angle(PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((wrap_angle(-3.0 * PI / 2.0) - PI / 2.0).abs() < 1e-12);
        assert!((wrap_angle(10.0 * TAU + 0.3) - 0.3).abs() < 1e-9);
        assert_eq!(wrap_angle(0.0), 0.0);
        assert!(wrap_angle(f64::NAN).is_nan());
    }

    #[test]
    fn axes_follow_the_paper() {
        // Heading 0 = north, 90 deg = east (Eqs. 22-23).
        let north = Pose::new(0.0, 0.0, 0.0);
        assert!((north.forward() - Vector2::new(0.0, 1.0)).norm() < 1e-12);
        assert!((north.right() - Vector2::new(1.0, 0.0)).norm() < 1e-12);
        let east = Pose::new(0.0, 0.0, PI / 2.0);
        assert!((east.forward() - Vector2::new(1.0, 0.0)).norm() < 1e-12);
        assert!((east.right() - Vector2::new(0.0, -1.0)).norm() < 1e-12);
        assert!((heading_of(Vector2::new(1.0, 0.0)) - PI / 2.0).abs() < 1e-12);
        assert!((heading_of(Vector2::new(-1.0, 0.0)) + PI / 2.0).abs() < 1e-12);
    }

    #[test]
    fn validate_rejects_nan() {
        assert!(Pose::new(0.0, f64::NAN, 0.0).validate("slave").is_err());
        assert!(Pose::new(0.0, 1.0, 0.0).validate("slave").is_ok());
    }
}
