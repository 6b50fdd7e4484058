//! The field as the manager knows it (issue #23 items 2 and 5): its boundary and its no-go zones
//! (a ditch, a pond, the trucks' staging area), as polygons in WGS 84, read from GeoJSON
//! (RFC 7946: positions are `[longitude, latitude]`, rings closed).
//!
//! A GOTO target must lie inside the boundary and outside every no-go zone; a field without a
//! boundary takes targets within [`UNBOUNDED_RADIUS_M`] of the master. Pure: text in, typed
//! refusals out.

use dbc::geo::LocalTangentPlane;
use serde_json::Value;

/// With no boundary, a GOTO target farther than this from the master is refused, m.
pub const UNBOUNDED_RADIUS_M: f64 = 2000.0;
/// Most polygons in a field map.
pub const MAX_POLYGONS: usize = 64;
/// Most vertices of one polygon.
pub const MAX_VERTICES: usize = 2000;

/// One polygon of the map: its name and its vertices (WGS 84, deg), the ring open (the last
/// vertex is not the first repeated).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Polygon {
    /// The name the page and the refusals show.
    pub name: String,
    /// (latitude, longitude), deg.
    pub vertices: Vec<(f64, f64)>,
}

impl Polygon {
    /// Whether (lat, lon) lies inside (even-odd rule, in a plane tangent at the first vertex:
    /// exact enough for a field of a few km).
    #[must_use]
    pub fn contains(&self, lat_deg: f64, lon_deg: f64) -> bool {
        let Some(&(lat0, lon0)) = self.vertices.first() else {
            return false;
        };
        let Ok(plane) = LocalTangentPlane::new(lat0, lon0, 0.0) else {
            return false;
        };
        let (px, py) = plane.from_wgs84(lat_deg, lon_deg);
        let pts: Vec<(f64, f64)> = self
            .vertices
            .iter()
            .map(|&(la, lo)| plane.from_wgs84(la, lo))
            .collect();
        let mut inside = false;
        let mut j = pts.len() - 1;
        for i in 0..pts.len() {
            let (xi, yi) = pts[i];
            let (xj, yj) = pts[j];
            if (yi > py) != (yj > py) && px < (xj - xi) * (py - yi) / (yj - yi) + xi {
                inside = !inside;
            }
            j = i;
        }
        inside
    }
}

/// The field map.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FieldMap {
    /// The field's boundary; `None`: targets within [`UNBOUNDED_RADIUS_M`] of the master.
    pub boundary: Option<Polygon>,
    /// Areas no slave may be sent into.
    pub no_go: Vec<Polygon>,
}

/// Why a GOTO target is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TargetRefusal {
    /// Outside the field's boundary.
    #[error("target {lat_deg:.7}, {lon_deg:.7} lies outside the field boundary {boundary:?}")]
    OutsideBoundary {
        /// The boundary's name.
        boundary: String,
        /// Target latitude, deg.
        lat_deg: f64,
        /// Target longitude, deg.
        lon_deg: f64,
    },
    /// Inside a no-go zone.
    #[error("target {lat_deg:.7}, {lon_deg:.7} lies inside the no-go zone {zone:?}")]
    InNoGoZone {
        /// The zone's name.
        zone: String,
        /// Target latitude, deg.
        lat_deg: f64,
        /// Target longitude, deg.
        lon_deg: f64,
    },
    /// No boundary, and farther than [`UNBOUNDED_RADIUS_M`] from the master.
    #[error(
        "target is {distance_m:.0} m from the master: without a field boundary a GOTO target must lie within 2000 m"
    )]
    TooFar {
        /// Distance from the master, m.
        distance_m: f64,
    },
    /// No boundary, and no fix of the master to measure from.
    #[error("no field boundary and no fix of the master yet: a GOTO target cannot be judged")]
    NoMasterFix,
}

/// Why a field map file is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FieldMapError {
    /// Not JSON.
    #[error("not JSON: {0}")]
    Json(String),
    /// JSON, but not the GeoJSON this map takes.
    #[error("{at}: {why}")]
    Shape {
        /// Where (e.g. `features[2].geometry`).
        at: String,
        /// What is wrong.
        why: String,
    },
}

fn shape(at: impl Into<String>, why: impl Into<String>) -> FieldMapError {
    FieldMapError::Shape {
        at: at.into(),
        why: why.into(),
    }
}

impl FieldMap {
    /// A GOTO target at (lat, lon), with the master at `master` (lat, lon) when it has a fix.
    pub fn check_target(
        &self,
        lat_deg: f64,
        lon_deg: f64,
        master: Option<(f64, f64)>,
    ) -> Result<(), TargetRefusal> {
        match &self.boundary {
            Some(b) if !b.contains(lat_deg, lon_deg) => {
                return Err(TargetRefusal::OutsideBoundary {
                    boundary: b.name.clone(),
                    lat_deg,
                    lon_deg,
                });
            }
            Some(_) => {}
            None => {
                let (mlat, mlon) = master.ok_or(TargetRefusal::NoMasterFix)?;
                let plane = LocalTangentPlane::new(mlat, mlon, 0.0)
                    .map_err(|_| TargetRefusal::NoMasterFix)?;
                let (x, y) = plane.from_wgs84(lat_deg, lon_deg);
                let distance_m = x.hypot(y);
                if distance_m.is_nan() || distance_m > UNBOUNDED_RADIUS_M {
                    return Err(TargetRefusal::TooFar { distance_m });
                }
            }
        }
        if let Some(z) = self.no_go.iter().find(|z| z.contains(lat_deg, lon_deg)) {
            return Err(TargetRefusal::InNoGoZone {
                zone: z.name.clone(),
                lat_deg,
                lon_deg,
            });
        }
        Ok(())
    }

    /// Parse GeoJSON: a `FeatureCollection` of `Polygon` features whose `properties.kind` is
    /// `"boundary"` (one at most) or `"no-go"` (`properties.name` names it), or a bare
    /// `Polygon` (the boundary). Holes are refused (draw them as no-go zones).
    pub fn from_geojson(text: &str) -> Result<Self, FieldMapError> {
        let v: Value =
            serde_json::from_str(text).map_err(|e| FieldMapError::Json(e.to_string()))?;
        let mut map = Self::default();
        match v.get("type").and_then(Value::as_str) {
            Some("Polygon") => {
                map.boundary = Some(polygon("geometry", &v, "boundary".into())?);
            }
            Some("FeatureCollection") => {
                let features = v
                    .get("features")
                    .and_then(Value::as_array)
                    .ok_or_else(|| shape("features", "missing or not an array"))?;
                if features.len() > MAX_POLYGONS {
                    return Err(shape(
                        "features",
                        format!("{} features: at most {MAX_POLYGONS}", features.len()),
                    ));
                }
                for (i, f) in features.iter().enumerate() {
                    let at = format!("features[{i}]");
                    let props = f.get("properties");
                    let kind = props
                        .and_then(|p| p.get("kind"))
                        .and_then(Value::as_str)
                        .ok_or_else(|| {
                            shape(
                                format!("{at}.properties.kind"),
                                "missing: \"boundary\" or \"no-go\"",
                            )
                        })?;
                    let name = props
                        .and_then(|p| p.get("name"))
                        .and_then(Value::as_str)
                        .map_or_else(|| format!("{kind} {i}"), str::to_owned);
                    if name.len() > 64 || name.chars().any(char::is_control) {
                        return Err(shape(
                            format!("{at}.properties.name"),
                            "at most 64 characters, no control characters",
                        ));
                    }
                    let geometry = f
                        .get("geometry")
                        .ok_or_else(|| shape(format!("{at}.geometry"), "missing"))?;
                    let p = polygon(&format!("{at}.geometry"), geometry, name)?;
                    match kind {
                        "boundary" if map.boundary.is_some() => {
                            return Err(shape(at, "a second boundary: give one"));
                        }
                        "boundary" => map.boundary = Some(p),
                        "no-go" => map.no_go.push(p),
                        other => {
                            return Err(shape(
                                format!("{at}.properties.kind"),
                                format!("{other:?}: expected \"boundary\" or \"no-go\""),
                            ));
                        }
                    }
                }
            }
            other => {
                return Err(shape(
                    "type",
                    format!("{other:?}: expected \"FeatureCollection\" or \"Polygon\""),
                ));
            }
        }
        Ok(map)
    }
}

/// One GeoJSON `Polygon` geometry (outer ring only).
fn polygon(at: &str, g: &Value, name: String) -> Result<Polygon, FieldMapError> {
    if g.get("type").and_then(Value::as_str) != Some("Polygon") {
        return Err(shape(at, "not a Polygon"));
    }
    let rings = g
        .get("coordinates")
        .and_then(Value::as_array)
        .ok_or_else(|| shape(format!("{at}.coordinates"), "missing or not an array"))?;
    match rings.len() {
        1 => {}
        0 => return Err(shape(format!("{at}.coordinates"), "no ring")),
        n => {
            return Err(shape(
                format!("{at}.coordinates"),
                format!("{n} rings: holes are not taken; draw a hole as a no-go zone"),
            ));
        }
    }
    let ring = rings[0]
        .as_array()
        .ok_or_else(|| shape(format!("{at}.coordinates[0]"), "not an array"))?;
    if ring.len() < 4 || ring.len() > MAX_VERTICES + 1 {
        return Err(shape(
            format!("{at}.coordinates[0]"),
            format!(
                "{} positions: a closed ring of 4 to {} positions",
                ring.len(),
                MAX_VERTICES + 1
            ),
        ));
    }
    let mut vertices = Vec::with_capacity(ring.len());
    for (i, p) in ring.iter().enumerate() {
        let pos = p.as_array().filter(|a| a.len() == 2 || a.len() == 3);
        let (Some(lon), Some(lat)) = (
            pos.and_then(|a| a[0].as_f64()),
            pos.and_then(|a| a[1].as_f64()),
        ) else {
            return Err(shape(
                format!("{at}.coordinates[0][{i}]"),
                "not a [longitude, latitude] position",
            ));
        };
        if !((-90.0..=90.0).contains(&lat) && (-180.0..=180.0).contains(&lon)) {
            return Err(shape(
                format!("{at}.coordinates[0][{i}]"),
                format!("[{lon}, {lat}]: outside [-180, 180] x [-90, 90]"),
            ));
        }
        vertices.push((lat, lon));
    }
    if vertices.first() != vertices.last() {
        return Err(shape(
            format!("{at}.coordinates[0]"),
            "the ring is not closed (the last position must repeat the first)",
        ));
    }
    vertices.pop();
    Ok(Polygon { name, vertices })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)]
mod tests {
    use super::*;

    /// A square field of about 200 m x 220 m about (43.07, 141.34), a pond in its middle.
    const FIELD: &str = r#"{"type":"FeatureCollection","features":[
      {"type":"Feature","properties":{"kind":"boundary","name":"north field"},
       "geometry":{"type":"Polygon","coordinates":[[[141.339,43.069],[141.3415,43.069],[141.3415,43.071],[141.339,43.071],[141.339,43.069]]]}},
      {"type":"Feature","properties":{"kind":"no-go","name":"pond"},
       "geometry":{"type":"Polygon","coordinates":[[[141.3400,43.0698],[141.3405,43.0698],[141.3405,43.0702],[141.3400,43.0702],[141.3400,43.0698]]]}}]}"#;

    #[test]
    fn targets_are_judged_against_the_boundary_and_the_zones() {
        let m = FieldMap::from_geojson(FIELD).unwrap();
        assert_eq!(m.boundary.as_ref().unwrap().name, "north field");
        assert_eq!(m.no_go.len(), 1);
        // (lat, lon, expected)
        let cases: &[(f64, f64, Option<&str>)] = &[
            (43.0705, 141.3410, None),
            (43.0700, 141.3402, Some("pond")),
            (43.0720, 141.3400, Some("boundary")),
            (43.0700, 141.3380, Some("boundary")),
            (43.06905, 141.33905, None),
        ];
        for &(lat, lon, want) in cases {
            let got = m.check_target(lat, lon, None);
            match (want, &got) {
                (None, Ok(())) => {}
                (Some("pond"), Err(TargetRefusal::InNoGoZone { zone, .. })) => {
                    assert_eq!(zone, "pond");
                }
                (Some("boundary"), Err(TargetRefusal::OutsideBoundary { boundary, .. })) => {
                    assert_eq!(boundary, "north field");
                }
                _ => panic!("{lat}, {lon}: {got:?}, expected {want:?}"),
            }
        }
    }

    #[test]
    fn without_a_boundary_targets_lie_within_2_km_of_the_master() {
        let m = FieldMap::default();
        let master = (43.07, 141.34);
        // 1 deg of latitude is about 111.1 km: 0.0179 deg ~ 1989 m, 0.0181 deg ~ 2011 m.
        assert_eq!(m.check_target(43.0879, 141.34, Some(master)), Ok(()));
        match m.check_target(43.0881, 141.34, Some(master)) {
            Err(TargetRefusal::TooFar { distance_m }) => {
                assert!((2005.0..2020.0).contains(&distance_m), "{distance_m}");
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(
            m.check_target(43.07, 141.34, None),
            Err(TargetRefusal::NoMasterFix)
        );
        assert!(m.check_target(f64::NAN, 141.34, Some(master)).is_err());
    }

    #[test]
    fn a_bare_polygon_is_the_boundary() {
        let m = FieldMap::from_geojson(
            r#"{"type":"Polygon","coordinates":[[[0,0],[0.001,0],[0.001,0.001],[0,0]]]}"#,
        )
        .unwrap();
        assert_eq!(m.boundary.unwrap().vertices.len(), 3);
    }

    #[test]
    fn malformed_maps_are_refused_by_name() {
        let ring = r#"[[[0,0],[0.001,0],[0.001,0.001],[0,0]]]"#;
        let feature = |kind: &str, coords: &str| {
            format!(
                r#"{{"type":"Feature","properties":{{"kind":"{kind}"}},"geometry":{{"type":"Polygon","coordinates":{coords}}}}}"#
            )
        };
        let fc = |fs: &[String]| {
            format!(
                r#"{{"type":"FeatureCollection","features":[{}]}}"#,
                fs.join(",")
            )
        };
        let cases: Vec<(String, &str)> = vec![
            ("not json".into(), "not JSON"),
            (
                r#"{"type":"Point"}"#.into(),
                "expected \"FeatureCollection\"",
            ),
            (
                fc(&[feature("pond", ring)]),
                "expected \"boundary\" or \"no-go\"",
            ),
            (
                fc(&[feature("boundary", ring), feature("boundary", ring)]),
                "a second boundary",
            ),
            (
                fc(&[feature("no-go", r#"[[[0,0],[1,0],[0,0]]]"#)]),
                "3 positions",
            ),
            (
                fc(&[feature("no-go", r#"[[[0,0],[1,0],[1,1],[0,1]]]"#)]),
                "not closed",
            ),
            (
                fc(&[feature(
                    "no-go",
                    &format!(
                        "[{},{}]",
                        &ring[1..ring.len() - 1],
                        &ring[1..ring.len() - 1]
                    ),
                )]),
                "holes are not taken",
            ),
            (
                fc(&[feature("no-go", r#"[[[0,0],[200,0],[1,1],[0,0]]]"#)]),
                "outside [-180, 180]",
            ),
            (
                fc(&[feature("no-go", r#"[[[0,0],["a",0],[1,1],[0,0]]]"#)]),
                "not a [longitude, latitude] position",
            ),
            (
                fc(&vec![feature("no-go", ring); MAX_POLYGONS + 1]),
                "at most 64",
            ),
        ];
        for (text, want) in cases {
            match FieldMap::from_geojson(&text) {
                Err(e) => assert!(e.to_string().contains(want), "{text}: {e}"),
                Ok(m) => panic!("{text}: accepted {m:?}"),
            }
        }
    }
}
