//! WGS84 geodetic coordinates <-> the field's local tangent plane (east, north).
//!
//! The field frame is the plane tangent to the WGS84 ellipsoid at the field origin: X east,
//! Y north (paper Eqs. 22-24), metres. Conversions go through Earth-centred Earth-fixed (ECEF)
//! coordinates, so they are exact (to rounding) at any distance, not a flat-earth approximation.
//!
//! A field point `(x, y)` is the plane point `(x, y, up = 0)`. [`LocalTangentPlane::to_wgs84`]
//! returns the latitude/longitude of that point; its geodetic height (which rises about
//! d^2 / 2R, ~2 m at 5 km) is dropped. [`LocalTangentPlane::from_wgs84`] inverts this exactly by
//! intersecting the ellipsoid normal through (lat, lon) with the plane, so a round trip is
//! lossless to well below a millimetre.

use thiserror::Error;

/// WGS84 semi-major axis, m.
pub const WGS84_A_M: f64 = 6_378_137.0;
/// WGS84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;
/// WGS84 first eccentricity squared, e^2 = f (2 - f).
pub const WGS84_E2: f64 = WGS84_F * (2.0 - WGS84_F);

/// A field origin that cannot be used.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum GeoError {
    /// Latitude not finite or outside [-90, 90] degrees.
    #[error("origin latitude {lat_deg} deg is not a finite value in [-90, 90]")]
    LatitudeOutOfRange {
        /// The rejected latitude, degrees.
        lat_deg: f64,
    },
    /// Longitude not finite or outside [-180, 180] degrees.
    #[error("origin longitude {lon_deg} deg is not a finite value in [-180, 180]")]
    LongitudeOutOfRange {
        /// The rejected longitude, degrees.
        lon_deg: f64,
    },
    /// Ellipsoidal height not finite.
    #[error("origin height {height_m} m is not finite")]
    NonFiniteHeight {
        /// The rejected height, metres.
        height_m: f64,
    },
}

type Vec3 = [f64; 3];

fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Unit ellipsoid normal ("up") at geodetic latitude/longitude (radians).
fn up_vector(lat_rad: f64, lon_rad: f64) -> Vec3 {
    let (sl, cl) = lat_rad.sin_cos();
    let (so, co) = lon_rad.sin_cos();
    [cl * co, cl * so, sl]
}

/// Geodetic (latitude, longitude in radians, ellipsoidal height in m) to ECEF metres.
///
/// Non-finite inputs give non-finite outputs.
#[must_use]
pub fn geodetic_to_ecef(lat_rad: f64, lon_rad: f64, height_m: f64) -> [f64; 3] {
    let (sl, cl) = lat_rad.sin_cos();
    let (so, co) = lon_rad.sin_cos();
    // Prime-vertical radius of curvature.
    let n = WGS84_A_M / (1.0 - WGS84_E2 * sl * sl).sqrt();
    [
        (n + height_m) * cl * co,
        (n + height_m) * cl * so,
        (n * (1.0 - WGS84_E2) + height_m) * sl,
    ]
}

/// ECEF metres to geodetic (latitude, longitude in radians, ellipsoidal height in m).
///
/// Fixed-point iteration lat = atan2(z + e^2 N sin(lat), p), which contracts by ~e^2 per step
/// and is well-conditioned at the poles; the height uses the pole-safe form
/// h = p cos(lat) + z sin(lat) - a sqrt(1 - e^2 sin^2(lat)). Non-finite inputs give
/// non-finite outputs.
#[must_use]
pub fn ecef_to_geodetic(p_ecef: [f64; 3]) -> (f64, f64, f64) {
    let [x, y, z] = p_ecef;
    let lon = y.atan2(x);
    let p = x.hypot(y);
    let mut lat = z.atan2(p * (1.0 - WGS84_E2));
    for _ in 0..10 {
        let s = lat.sin();
        let n = WGS84_A_M / (1.0 - WGS84_E2 * s * s).sqrt();
        let next = (z + WGS84_E2 * n * s).atan2(p);
        let done = (next - lat).abs() < 1e-15;
        lat = next;
        if done {
            break;
        }
    }
    let (s, c) = lat.sin_cos();
    let h = p * c + z * s - WGS84_A_M * (1.0 - WGS84_E2 * s * s).sqrt();
    (lat, lon, h)
}

/// The field's local tangent plane (east-north-up) about an origin on the WGS84 ellipsoid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalTangentPlane {
    lat0_deg: f64,
    lon0_deg: f64,
    height0_m: f64,
    origin_ecef: Vec3,
    east: Vec3,
    north: Vec3,
    up: Vec3,
}

impl LocalTangentPlane {
    /// A tangent plane at the given origin (degrees, ellipsoidal height in metres).
    ///
    /// # Errors
    /// [`GeoError`] when the latitude is outside [-90, 90], the longitude outside [-180, 180]
    /// or any value is non-finite.
    pub fn new(lat_deg: f64, lon_deg: f64, height_m: f64) -> Result<Self, GeoError> {
        if !(lat_deg.is_finite() && (-90.0..=90.0).contains(&lat_deg)) {
            return Err(GeoError::LatitudeOutOfRange { lat_deg });
        }
        if !(lon_deg.is_finite() && (-180.0..=180.0).contains(&lon_deg)) {
            return Err(GeoError::LongitudeOutOfRange { lon_deg });
        }
        if !height_m.is_finite() {
            return Err(GeoError::NonFiniteHeight { height_m });
        }
        let lat = lat_deg.to_radians();
        let lon = lon_deg.to_radians();
        let (sl, cl) = lat.sin_cos();
        let (so, co) = lon.sin_cos();
        Ok(Self {
            lat0_deg: lat_deg,
            lon0_deg: lon_deg,
            height0_m: height_m,
            origin_ecef: geodetic_to_ecef(lat, lon, height_m),
            east: [-so, co, 0.0],
            north: [-sl * co, -sl * so, cl],
            up: up_vector(lat, lon),
        })
    }

    /// The origin as (latitude deg, longitude deg, height m).
    #[must_use]
    pub fn origin(&self) -> (f64, f64, f64) {
        (self.lat0_deg, self.lon0_deg, self.height0_m)
    }

    /// Field point (x east, y north, metres, on the plane) to (latitude, longitude) in degrees.
    ///
    /// Non-finite inputs give non-finite outputs (validate at the edge).
    #[must_use]
    pub fn to_wgs84(&self, x_east: f64, y_north: f64) -> (f64, f64) {
        let p = [
            self.origin_ecef[0] + x_east * self.east[0] + y_north * self.north[0],
            self.origin_ecef[1] + x_east * self.east[1] + y_north * self.north[1],
            self.origin_ecef[2] + x_east * self.east[2] + y_north * self.north[2],
        ];
        let (lat, lon, _h) = ecef_to_geodetic(p);
        (lat.to_degrees(), lon.to_degrees())
    }

    /// (latitude, longitude) in degrees to the field point (x east, y north) in metres: the
    /// point where the ellipsoid normal through (lat, lon) meets the plane.
    ///
    /// Non-finite inputs give non-finite outputs (validate at the edge).
    #[must_use]
    pub fn from_wgs84(&self, lat_deg: f64, lon_deg: f64) -> (f64, f64) {
        let lat = lat_deg.to_radians();
        let lon = lon_deg.to_radians();
        // ECEF(lat, lon, h) = ECEF(lat, lon, 0) + h * normal, exactly linear in h.
        let normal = up_vector(lat, lon);
        let d0 = sub(geodetic_to_ecef(lat, lon, 0.0), self.origin_ecef);
        let h = -dot(self.up, d0) / dot(self.up, normal);
        let d = [
            d0[0] + h * normal[0],
            d0[1] + h * normal[1],
            d0[2] + h * normal[2],
        ];
        (dot(self.east, d), dot(self.north, d))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap (CONVENTIONS.md)
mod tests {
    use super::*;

    // Sapporo, Hokkaido University farm (the paper's group), roughly.
    const LAT0: f64 = 43.07;
    const LON0: f64 = 141.34;

    fn plane() -> LocalTangentPlane {
        LocalTangentPlane::new(LAT0, LON0, 20.0).unwrap()
    }

    #[test]
    fn origin_maps_to_zero() {
        let p = plane();
        let (x, y) = p.from_wgs84(LAT0, LON0);
        assert!(x.abs() < 1e-9 && y.abs() < 1e-9, "{x} {y}");
        let (lat, lon) = p.to_wgs84(0.0, 0.0);
        assert!((lat - LAT0).abs() < 1e-12 && (lon - LON0).abs() < 1e-12);
    }

    #[test]
    fn round_trip_below_one_millimetre_over_5_km() {
        let p = plane();
        let mut worst: f64 = 0.0;
        for i in -10..=10 {
            for j in -10..=10 {
                let x = f64::from(i) * 500.0;
                let y = f64::from(j) * 500.0;
                let (lat, lon) = p.to_wgs84(x, y);
                let (x2, y2) = p.from_wgs84(lat, lon);
                worst = worst.max((x2 - x).hypot(y2 - y));
            }
        }
        assert!(worst < 1e-3, "worst round-trip error {worst} m");
    }

    #[test]
    fn round_trip_from_geodetic_side() {
        let p = plane();
        let (lat, lon) = (LAT0 + 0.03, LON0 - 0.04);
        let (x, y) = p.from_wgs84(lat, lon);
        let (lat2, lon2) = p.to_wgs84(x, y);
        // 1e-9 deg is ~0.1 mm.
        assert!((lat2 - lat).abs() < 1e-9 && (lon2 - lon).abs() < 1e-9);
    }

    #[test]
    fn one_hundred_thousandth_degree_latitude_is_about_1_11_m() {
        let p = plane();
        let (x, y) = p.from_wgs84(LAT0 + 1e-5, LON0);
        assert!(x.abs() < 1e-6, "{x}");
        assert!((y - 1.11).abs() < 0.005, "{y}");
        // East: 1e-5 deg of longitude ~ 1.11 m * cos(lat).
        let (x, y) = p.from_wgs84(LAT0, LON0 + 1e-5);
        assert!((x - 1.113 * LAT0.to_radians().cos()).abs() < 0.005, "{x}");
        assert!(y.abs() < 1e-3, "{y}");
    }

    #[test]
    fn axes_point_east_and_north() {
        let p = plane();
        let (lat, lon) = p.to_wgs84(100.0, 0.0);
        assert!(lon > LON0 && (lat - LAT0).abs() < 1e-5);
        let (lat, lon) = p.to_wgs84(0.0, 100.0);
        assert!(lat > LAT0 && (lon - LON0).abs() < 1e-9);
    }

    #[test]
    fn ecef_geodetic_round_trip_including_poles() {
        for &(lat, lon, h) in &[
            (0.0, 0.0, 0.0),
            (89.999, 10.0, 100.0),
            (-90.0, 0.0, 5.0),
            (43.0, 141.0, -30.0),
        ] {
            let p = geodetic_to_ecef(f64::to_radians(lat), f64::to_radians(lon), h);
            let (lat2, lon2, h2) = ecef_to_geodetic(p);
            assert!((lat2.to_degrees() - lat).abs() < 1e-10, "{lat} {lat2}");
            assert!((h2 - h).abs() < 1e-6, "{h} {h2}");
            if lat.abs() < 90.0 {
                assert!((lon2.to_degrees() - lon).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn rejects_bad_origin() {
        assert!(matches!(
            LocalTangentPlane::new(91.0, 0.0, 0.0),
            Err(GeoError::LatitudeOutOfRange { .. })
        ));
        assert!(matches!(
            LocalTangentPlane::new(0.0, f64::NAN, 0.0),
            Err(GeoError::LongitudeOutOfRange { .. })
        ));
        assert!(matches!(
            LocalTangentPlane::new(0.0, 0.0, f64::INFINITY),
            Err(GeoError::NonFiniteHeight { .. })
        ));
    }
}
