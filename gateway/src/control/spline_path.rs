//! The GOTO path: a third-order (cubic Hermite) spline from the slave's pose to the commanded
//! target pose (paper section 2.2, after Noguchi et al. 2000b), sampled to a polyline with arc
//! length, and the projection of the vehicle onto it.
//!
//! `P(u) = h00(u) p0 + h10(u) m0 + h01(u) p1 + h11(u) m1`, `u` in [0, 1], with the end tangents
//! along the start and target headings. Tangent magnitude: `tangent_scale * |p1 - p0|`, default
//! 1.0 x the straight-line distance. A magnitude equal to the chord keeps the curve close to a
//! circular arc for moderate heading changes; much larger magnitudes make loops, much smaller
//! ones sharp corners near the ends. A target behind the slave facing the same way produces a
//! cusp (the curve reverses): the master should not command that.

use nalgebra::Vector2;

use super::error::{ControlError, ensure_finite, ensure_positive};
use super::pose::{Pose, forward_unit, heading_of, right_unit, wrap_angle};

/// Default spacing between polyline samples, m.
pub const DEFAULT_SAMPLE_SPACING_M: f64 = 0.1;
/// Default tangent magnitude as a multiple of the straight-line distance.
pub const DEFAULT_TANGENT_SCALE: f64 = 1.0;
/// Default arc length ahead of the last projection searched by [`SplinePath::project`], m.
pub const DEFAULT_SEARCH_WINDOW_M: f64 = 10.0;
/// Shortest start -> target distance accepted, m.
pub const MIN_PATH_LENGTH_M: f64 = 0.05;
const MIN_SAMPLES: usize = 16;
const MAX_SAMPLES: usize = 50_000;

/// Where a point lies relative to the path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathProjection {
    /// Arc length of the closest point from the start, m.
    pub s: f64,
    /// Signed distance to the path, m: positive = the point is to the RIGHT of the path.
    pub lateral_error: f64,
    /// Path heading at the closest point (from north, clockwise), rad.
    pub path_heading: f64,
    /// Arc length left to the end, m.
    pub remaining_m: f64,
    /// The closest point on the path `(east, north)`.
    pub closest_point: Vector2<f64>,
    /// Signed distance past the end along the end heading, m (positive = beyond the target).
    pub beyond_end_m: f64,
}

/// A sampled cubic Hermite path with a monotone projection cursor.
#[derive(Debug, Clone)]
pub struct SplinePath {
    start: Pose,
    target: Pose,
    points: Vec<Vector2<f64>>,
    headings: Vec<f64>,
    arc: Vec<f64>,
    cursor_s: f64,
    search_window_m: f64,
}

fn hermite(
    p0: Vector2<f64>,
    m0: Vector2<f64>,
    p1: Vector2<f64>,
    m1: Vector2<f64>,
    u: f64,
) -> Vector2<f64> {
    let u2 = u * u;
    let u3 = u2 * u;
    p0 * (2.0 * u3 - 3.0 * u2 + 1.0)
        + m0 * (u3 - 2.0 * u2 + u)
        + p1 * (-2.0 * u3 + 3.0 * u2)
        + m1 * (u3 - u2)
}

fn hermite_derivative(
    p0: Vector2<f64>,
    m0: Vector2<f64>,
    p1: Vector2<f64>,
    m1: Vector2<f64>,
    u: f64,
) -> Vector2<f64> {
    let u2 = u * u;
    p0 * (6.0 * u2 - 6.0 * u)
        + m0 * (3.0 * u2 - 4.0 * u + 1.0)
        + p1 * (-6.0 * u2 + 6.0 * u)
        + m1 * (3.0 * u2 - 2.0 * u)
}

impl SplinePath {
    /// The path from `start` to `target` with the default tangent scale and sample spacing.
    pub fn new(start: Pose, target: Pose) -> Result<Self, ControlError> {
        Self::with_options(
            start,
            target,
            DEFAULT_TANGENT_SCALE,
            DEFAULT_SAMPLE_SPACING_M,
        )
    }

    /// The path with an explicit tangent scale (x straight-line distance) and sample spacing, m.
    pub fn with_options(
        start: Pose,
        target: Pose,
        tangent_scale: f64,
        sample_spacing_m: f64,
    ) -> Result<Self, ControlError> {
        start.validate("path start pose")?;
        target.validate("path target pose")?;
        ensure_positive("tangent_scale", tangent_scale)?;
        ensure_positive("sample_spacing_m", sample_spacing_m)?;
        let p0 = start.position();
        let p1 = target.position();
        let chord = (p1 - p0).norm();
        if chord < MIN_PATH_LENGTH_M {
            return Err(ControlError::DegeneratePath {
                distance_m: chord,
                min_m: MIN_PATH_LENGTH_M,
            });
        }
        let m0 = forward_unit(start.heading) * (tangent_scale * chord);
        let m1 = forward_unit(target.heading) * (tangent_scale * chord);

        // Coarse pass for the length, then sample at the requested spacing.
        let coarse = 64;
        let mut length = 0.0;
        let mut prev = p0;
        for i in 1..=coarse {
            let q = hermite(p0, m0, p1, m1, f64::from(i) / f64::from(coarse));
            length += (q - prev).norm();
            prev = q;
        }
        let wanted = (length / sample_spacing_m).ceil();
        let n = if wanted.is_finite() && wanted > 0.0 {
            // The clamp bounds the value, so the conversion cannot truncate.
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            let w = wanted.min(MAX_SAMPLES as f64) as usize;
            w.clamp(MIN_SAMPLES, MAX_SAMPLES)
        } else {
            MIN_SAMPLES
        };

        let mut points: Vec<Vector2<f64>> = Vec::with_capacity(n + 1);
        let mut headings = Vec::with_capacity(n + 1);
        let mut arc = Vec::with_capacity(n + 1);
        let mut s = 0.0;
        for i in 0..=n {
            #[allow(clippy::cast_precision_loss)]
            let u = i as f64 / n as f64;
            let q = if i == 0 {
                p0
            } else if i == n {
                p1
            } else {
                hermite(p0, m0, p1, m1, u)
            };
            if let Some(last) = points.last() {
                s += (q - *last).norm();
            }
            let d = hermite_derivative(p0, m0, p1, m1, u);
            let h = if d.norm() > 1e-9 {
                heading_of(d)
            } else if let Some(last) = points.last() {
                heading_of(q - *last) // cusp: fall back to the chord of the neighbours
            } else {
                start.heading
            };
            points.push(q);
            headings.push(h);
            arc.push(s);
        }
        Ok(Self {
            start,
            target,
            points,
            headings,
            arc,
            cursor_s: 0.0,
            search_window_m: DEFAULT_SEARCH_WINDOW_M,
        })
    }

    /// Sets the arc length ahead of the cursor searched by [`SplinePath::project`], m.
    pub fn set_search_window(&mut self, window_m: f64) -> Result<(), ControlError> {
        self.search_window_m = ensure_positive("search_window_m", window_m)?;
        Ok(())
    }

    /// The slave's pose when the path was built.
    #[must_use]
    pub fn start(&self) -> Pose {
        self.start
    }

    /// The commanded target pose.
    #[must_use]
    pub fn target(&self) -> Pose {
        self.target
    }

    /// Total arc length, m.
    #[must_use]
    pub fn length(&self) -> f64 {
        self.arc.last().copied().unwrap_or(0.0)
    }

    /// The polyline samples `(east, north)`.
    #[must_use]
    pub fn points(&self) -> &[Vector2<f64>] {
        &self.points
    }

    /// Path heading of each sample (from the spline's derivative), rad.
    #[must_use]
    pub fn headings(&self) -> &[f64] {
        &self.headings
    }

    /// The arc length reached by the projection so far, m.
    #[must_use]
    pub fn cursor_s(&self) -> f64 {
        self.cursor_s
    }

    /// The samples still ahead (arc length from the cursor on), thinned evenly to at most
    /// `max_points` (`max_points >= 2`), always ending with the path's last sample: what a
    /// supervisor draws as the path left to drive.
    #[must_use]
    pub fn remaining_points(&self, max_points: usize) -> Vec<Vector2<f64>> {
        let first = self.arc.partition_point(|&s| s < self.cursor_s);
        let ahead = self.points.get(first..).unwrap_or_default();
        let Some(last) = ahead.last() else {
            return Vec::new();
        };
        let stride = ahead.len().div_ceil(max_points.max(2) - 1).max(1);
        let mut out: Vec<Vector2<f64>> = ahead.iter().step_by(stride).copied().collect();
        if out.last() != Some(last) {
            out.push(*last);
        }
        out
    }

    /// The point of the path at arc length `s` (clamped to the path), interpolated between
    /// samples.
    #[must_use]
    pub fn point_at(&self, s: f64) -> Vector2<f64> {
        let len = self.length();
        let s = if s.is_finite() {
            s.clamp(0.0, len)
        } else {
            0.0
        };
        let j = self.arc.partition_point(|&a| a < s);
        match (j.checked_sub(1), self.points.get(j)) {
            (Some(i), Some(&b)) => {
                let (sa, sb) = (self.arc[i], self.arc[j]);
                let a = self.points[i];
                if sb > sa {
                    a + (b - a) * ((s - sa) / (sb - sa))
                } else {
                    b
                }
            }
            (None, Some(&b)) => b,
            _ => self.points.last().copied().unwrap_or_default(),
        }
    }

    /// Into `out` (cleared first): the points of the path every `step_m` from the cursor on,
    /// `count` of them, the first at the cursor, held at the path's end once it is reached
    /// (issue 24: the way ahead a slave tells, and the one it tests against others').
    pub fn ahead_into(&self, step_m: f64, count: usize, out: &mut Vec<Vector2<f64>>) {
        out.clear();
        for k in 0..count {
            out.push(self.point_at(self.cursor_s + k as f64 * step_m));
        }
    }

    /// Moves the projection cursor back to the start.
    pub fn reset_projection(&mut self) {
        self.cursor_s = 0.0;
    }

    /// Projects `(x, y)` onto the path, searching only from the last projection's arc length
    /// forward by the search window, so the projection never jumps back (nor to a far part of
    /// a curved path); then advances the cursor.
    pub fn project(&mut self, x: f64, y: f64) -> Result<PathProjection, ControlError> {
        let p = self.project_window(x, y, self.cursor_s, self.search_window_m)?;
        self.cursor_s = self.cursor_s.max(p.s);
        Ok(p)
    }

    /// The first segment from `next` on that may hold a point closer to `q` than the best so
    /// far (squared distance `best_d2`). A point `c` at arc length `s_c` beyond sample `a` lies
    /// within `s_c - s_a` of it (the arc is the sum of the chords), so every point with
    /// `s_c < s_a + |q - a| - best` is farther than the best and its segment can be skipped
    /// whole; the margin covers rounding. Skipping only what cannot win leaves the result
    /// bit for bit that of a scan of every segment (`project_window_matches_a_full_scan`).
    #[inline]
    fn next_candidate(&self, q: Vector2<f64>, next: usize, best_d2: f64) -> usize {
        const MARGIN_M: f64 = 1e-6;
        let Some(&a) = self.points.get(next) else {
            return next;
        };
        // Cheap test first (no square root while the samples come closer): (sqrt(b) + m)^2 is
        // at most b + m (b + 1) + m^2, as 2 sqrt(b) <= b + 1.
        let da2 = (q - a).norm_squared();
        if da2 <= best_d2 + MARGIN_M * (best_d2 + 1.0) + MARGIN_M * MARGIN_M {
            return next;
        }
        let lead = da2.sqrt() - best_d2.sqrt() - MARGIN_M;
        if !lead.is_finite() || lead <= 0.0 {
            return next;
        }
        let target = self.arc[next] + lead;
        // Segment j spans [arc[j], arc[j + 1]]: skip those that end before `target`.
        let ends = self.arc.get(next + 1..).unwrap_or_default();
        next + ends.partition_point(|&e| e < target)
    }

    /// Projects `(x, y)` onto the part of the path with arc length in `[s_from, s_from + window_m]`.
    /// Pure: does not move the cursor.
    pub fn project_window(
        &self,
        x: f64,
        y: f64,
        s_from: f64,
        window_m: f64,
    ) -> Result<PathProjection, ControlError> {
        ensure_finite("projected x", x)?;
        ensure_finite("projected y", y)?;
        ensure_finite("s_from", s_from)?;
        ensure_positive("window_m", window_m)?;
        let q = Vector2::new(x, y);
        let len = self.length();
        let s_lo = s_from.clamp(0.0, len);
        let s_hi = (s_lo + window_m).min(len);
        // First segment whose end lies at or after s_lo.
        let first = self.arc.partition_point(|&s| s < s_lo).saturating_sub(1);
        let last_seg = self.points.len().saturating_sub(2);

        let mut best: Option<(f64, usize, f64)> = None; // (distance^2, segment, s)
        let mut i = first.min(last_seg);
        while i <= last_seg {
            let a = self.points[i];
            let b = self.points[i + 1];
            let (sa, sb) = (self.arc[i], self.arc[i + 1]);
            if sa > s_hi {
                break;
            }
            let ab = b - a;
            let seg_len2 = ab.norm_squared();
            let t = if seg_len2 > 0.0 {
                ((q - a).dot(&ab) / seg_len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let s = (sa + t * (sb - sa)).clamp(s_lo, s_hi);
            let t = if sb > sa {
                ((s - sa) / (sb - sa)).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let c = a + ab * t;
            let d2 = (q - c).norm_squared();
            if best.is_none_or(|(bd, _, _)| d2 < bd) {
                // Still coming closer: nothing ahead can be skipped yet.
                best = Some((d2, i, s));
                i += 1;
            } else {
                i = self.next_candidate(q, i + 1, best.map_or(f64::INFINITY, |b| b.0));
            }
        }
        let (_, seg, s) = best.unwrap_or((0.0, 0, s_lo));
        let (a, b) = (
            self.points[seg],
            self.points[(seg + 1).min(self.points.len() - 1)],
        );
        let (sa, sb) = (self.arc[seg], self.arc[(seg + 1).min(self.arc.len() - 1)]);
        let t = if sb > sa {
            ((s - sa) / (sb - sa)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let closest = a + (b - a) * t;
        let (ha, hb) = (
            self.headings[seg],
            self.headings[(seg + 1).min(self.headings.len() - 1)],
        );
        let path_heading = wrap_angle(ha + wrap_angle(hb - ha) * t);
        // The offset measured across the path heading (its along-track part drops out).
        let lateral_error = right_unit(path_heading).dot(&(q - closest));
        let beyond_end_m = forward_unit(self.target.heading).dot(&(q - self.target.position()));
        Ok(PathProjection {
            s,
            lateral_error,
            path_heading,
            remaining_m: (len - s).max(0.0),
            closest_point: closest,
            beyond_end_m,
        })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap (CONVENTIONS.md)
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::FRAC_PI_2;

    /// The projection's segment search as a scan of every segment in the window (the code
    /// before the skip in `next_candidate`): the reference the fast search must equal.
    fn full_scan(path: &SplinePath, x: f64, y: f64, s_from: f64, window_m: f64) -> (usize, f64) {
        let q = Vector2::new(x, y);
        let len = path.length();
        let s_lo = s_from.clamp(0.0, len);
        let s_hi = (s_lo + window_m).min(len);
        let first = path.arc.partition_point(|&s| s < s_lo).saturating_sub(1);
        let last_seg = path.points.len().saturating_sub(2);
        let mut best: Option<(f64, usize, f64)> = None;
        for i in first.min(last_seg)..=last_seg {
            let (a, b) = (path.points[i], path.points[i + 1]);
            let (sa, sb) = (path.arc[i], path.arc[i + 1]);
            if sa > s_hi {
                break;
            }
            let ab = b - a;
            let seg_len2 = ab.norm_squared();
            let t = if seg_len2 > 0.0 {
                ((q - a).dot(&ab) / seg_len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let s = (sa + t * (sb - sa)).clamp(s_lo, s_hi);
            let t = if sb > sa {
                ((s - sa) / (sb - sa)).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let d2 = (q - (a + ab * t)).norm_squared();
            if best.is_none_or(|(bd, _, _)| d2 < bd) {
                best = Some((d2, i, s));
            }
        }
        best.map_or((0, s_lo), |(_, i, s)| (i, s))
    }

    /// Issue 24: points along the path by arc length, and the way ahead from the cursor.
    #[test]
    fn points_by_arc_length_and_the_way_ahead() {
        let mut path =
            SplinePath::new(Pose::new(0.0, 0.0, 0.0), Pose::new(0.0, 50.0, 0.0)).unwrap();
        // A straight path north: the point at s is (0, s), clamped to the ends.
        for (s, y) in [
            (0.0, 0.0),
            (12.3, 12.3),
            (50.0, 50.0),
            (80.0, 50.0),
            (-5.0, 0.0),
        ] {
            let p = path.point_at(s);
            assert!(p.x.abs() < 1e-9 && (p.y - y).abs() < 1e-6, "{s}: {p:?}");
        }
        assert_eq!(path.point_at(f64::NAN), path.point_at(0.0));
        for k in 1..=10 {
            path.project(0.2, 2.0 * f64::from(k)).unwrap();
        }
        let mut way = Vec::new();
        path.ahead_into(8.0, 5, &mut way);
        let ys: Vec<f64> = way.iter().map(|p| (p.y * 1e6).round() / 1e6).collect();
        assert_eq!(
            ys,
            [20.0, 28.0, 36.0, 44.0, 50.0],
            "from the cursor, held at the end"
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(400))]
        /// Skipping segments that cannot hold the closest point changes nothing: the same arc
        /// length, bit for bit, as a scan of every segment, near the path and far from it, for
        /// any window.
        #[test]
        fn project_window_matches_a_full_scan(
            tx in -80.0..80.0f64, ty in 5.0..120.0f64, th in -3.1..3.1f64,
            qx in -150.0..150.0f64, qy in -50.0..200.0f64,
            near in any::<bool>(), u in 0.0..1.0f64, off in -3.0..3.0f64,
            s_from in -5.0..150.0f64, window in 0.05..200.0f64,
        ) {
            let path = SplinePath::new(Pose::new(0.0, 0.0, 0.0), Pose::new(tx, ty, th)).unwrap();
            // Half the queries close to the path (the case in operation), half anywhere.
            let (x, y) = if near {
                let k = ((path.points.len() - 1) as f64 * u) as usize;
                let p = path.points[k];
                (p.x + off, p.y - off)
            } else {
                (qx, qy)
            };
            let (seg, s) = full_scan(&path, x, y, s_from, window);
            let got = path.project_window(x, y, s_from, window).unwrap();
            prop_assert_eq!(got.s.to_bits(), s.to_bits(), "segment {} of the full scan", seg);
        }
    }

    #[test]
    fn remaining_points_start_at_the_cursor_end_at_the_target_and_are_bounded() {
        let mut path =
            SplinePath::new(Pose::new(0.0, 0.0, 0.0), Pose::new(0.0, 60.0, 0.0)).unwrap();
        let all = path.remaining_points(10_000);
        assert_eq!(all.len(), path.points().len());
        let few = path.remaining_points(10);
        assert!(few.len() <= 10, "{} points", few.len());
        assert_eq!(few.first(), path.points().first());
        assert_eq!(few.last(), path.points().last());
        // The cursor moves forward within its search window: drive along to 30 m.
        for y in 0..=30 {
            path.project(0.0, f64::from(y)).unwrap();
        }
        let rest = path.remaining_points(10);
        assert!(rest.len() <= 10);
        assert!(rest.iter().all(|p| p.y >= 29.0), "{rest:?}");
        assert_eq!(rest.last(), path.points().last());
        for y in 31..=60 {
            path.project(0.0, f64::from(y)).unwrap();
        }
        assert_eq!(path.remaining_points(10).last(), path.points().last());
    }

    #[test]
    fn endpoints_and_end_headings_match() {
        let start = Pose::new(0.0, 0.0, 0.0);
        let target = Pose::new(20.0, 30.0, FRAC_PI_2);
        let path = SplinePath::new(start, target).unwrap();
        let pts = path.points();
        assert!((pts[0] - start.position()).norm() < 1e-12);
        assert!((pts[pts.len() - 1] - target.position()).norm() < 1e-12);
        assert!(wrap_angle(path.headings()[0] - start.heading).abs() < 1e-9);
        assert!(wrap_angle(path.headings()[pts.len() - 1] - target.heading).abs() < 1e-9);
        // The polyline's first and last segments point the same way, within the sampling.
        let first = heading_of(pts[1] - pts[0]);
        let last = heading_of(pts[pts.len() - 1] - pts[pts.len() - 2]);
        assert!(wrap_angle(first - start.heading).abs() < 0.02);
        assert!(wrap_angle(last - target.heading).abs() < 0.02);
        assert!(path.length() > (target.position() - start.position()).norm());
    }

    #[test]
    fn straight_case_is_a_line() {
        let path = SplinePath::new(Pose::new(5.0, 0.0, 0.0), Pose::new(5.0, 50.0, 0.0)).unwrap();
        for p in path.points() {
            assert!((p.x - 5.0).abs() < 1e-9);
        }
        assert!((path.length() - 50.0).abs() < 1e-9);
        assert!(path.headings().iter().all(|h| h.abs() < 1e-9));
    }

    #[test]
    fn projection_signs_follow_the_convention() {
        // Path north along x = 0: a point east of it is to the RIGHT (positive).
        let mut path =
            SplinePath::new(Pose::new(0.0, 0.0, 0.0), Pose::new(0.0, 40.0, 0.0)).unwrap();
        let right = path.project(1.5, 10.0).unwrap();
        assert!((right.lateral_error - 1.5).abs() < 1e-9);
        assert!((right.s - 10.0).abs() < 1e-9);
        assert!((right.remaining_m - 30.0).abs() < 1e-9);
        assert!(right.path_heading.abs() < 1e-9);
        assert!((right.closest_point - Vector2::new(0.0, 10.0)).norm() < 1e-9);
        let left = path.project(-2.0, 12.0).unwrap();
        assert!((left.lateral_error + 2.0).abs() < 1e-9);
        // Path heading east: a point south of it is to the right.
        let mut east = SplinePath::new(
            Pose::new(0.0, 0.0, FRAC_PI_2),
            Pose::new(40.0, 0.0, FRAC_PI_2),
        )
        .unwrap();
        let p = east.project(10.0, -1.0).unwrap();
        assert!((p.lateral_error - 1.0).abs() < 1e-9);
        assert!((p.path_heading - FRAC_PI_2).abs() < 1e-9);
    }

    #[test]
    fn projection_never_jumps_back() {
        let mut path =
            SplinePath::new(Pose::new(0.0, 0.0, 0.0), Pose::new(0.0, 40.0, 0.0)).unwrap();
        let a = path.project(0.2, 8.0).unwrap();
        let b = path.project(0.2, 5.0).unwrap();
        assert!(b.s >= a.s);
        assert!((b.s - 8.0).abs() < 1e-9);
        // The search window (10 m by default) bounds how far one step can advance.
        let c = path.project(0.0, 30.0).unwrap();
        assert!((c.s - 18.0).abs() < 1e-9);
        // Lateral error is still measured across the path.
        assert!((b.lateral_error - 0.2).abs() < 1e-9);
        path.reset_projection();
        let d = path.project(0.2, 5.0).unwrap();
        assert!((d.s - 5.0).abs() < 1e-9);
    }

    #[test]
    fn window_keeps_a_hairpin_from_short_cutting() {
        // A U-turn: out north, back south 6 m to the east. From the start, the return leg is
        // closer in the plane for a point between the legs, but beyond the window in arc length.
        let mut path = SplinePath::new(
            Pose::new(0.0, 0.0, 0.0),
            Pose::new(6.0, 0.0, std::f64::consts::PI),
        )
        .unwrap();
        path.set_search_window(3.0).unwrap();
        let p = path.project(4.5, 0.5).unwrap();
        assert!(p.s <= 3.0 + 1e-9);
    }

    #[test]
    fn past_the_end_is_reported() {
        let mut path =
            SplinePath::new(Pose::new(0.0, 0.0, 0.0), Pose::new(0.0, 10.0, 0.0)).unwrap();
        path.set_search_window(100.0).unwrap();
        let p = path.project(0.0, 12.0).unwrap();
        assert!((p.remaining_m).abs() < 1e-9);
        assert!((p.beyond_end_m - 2.0).abs() < 1e-9);
    }

    #[test]
    fn degenerate_and_non_finite_inputs_are_rejected() {
        assert!(matches!(
            SplinePath::new(Pose::new(1.0, 1.0, 0.0), Pose::new(1.0, 1.0, 1.0)),
            Err(ControlError::DegeneratePath { .. })
        ));
        assert!(matches!(
            SplinePath::new(Pose::new(f64::NAN, 1.0, 0.0), Pose::new(1.0, 10.0, 1.0)),
            Err(ControlError::NonFinite { .. })
        ));
        let mut path =
            SplinePath::new(Pose::new(0.0, 0.0, 0.0), Pose::new(0.0, 10.0, 0.0)).unwrap();
        assert!(path.project(f64::INFINITY, 0.0).is_err());
    }
}
