//! The results table: our figures beside the paper's, and the CSV time series.

use crate::metrics::{FollowMetrics, GotoMetrics, Sample};
use std::fmt::Write as _;

/// The paper's FOLLOW figures (section 3.2.2).
pub mod paper {
    /// RMS lateral error, sliding mode, m.
    pub const SMC_LATERAL_M: f64 = 0.134;
    /// RMS lateral error, PD, m.
    pub const PD_LATERAL_M: f64 = 0.184;
    /// RMS spacing error, sliding mode, m.
    pub const SMC_SPACING_M: f64 = 0.106;
    /// RMS spacing error, PD, m.
    pub const PD_SPACING_M: f64 = 0.131;
    /// Fig. 10: closest approach with slow-down, m.
    pub const SLOWDOWN_CLOSEST_M: f64 = 12.5;
    /// Fig. 10: risk at the closest approach.
    pub const SLOWDOWN_RISK: f64 = 0.46;
    /// Fig. 10: slowest speed, m/s.
    pub const SLOWDOWN_MIN_SPEED: f64 = 0.05;
    /// Fig. 12: closest approach with pathway change, m.
    pub const PATHCHANGE_CLOSEST_M: f64 = 12.6;
    /// Fig. 12: risk at the closest approach.
    pub const PATHCHANGE_RISK: f64 = 0.49;
}

/// The physical floor of the FOLLOW run's lateral RMS over 200 s (m): the least any steering
/// reaches from the paper's start (2 m lateral, 5 deg away from the line, 0.5 m/s; section
/// 3.2.2) on the kinematic bicycle with the profile's steering limits (38 deg, 25 deg/s;
/// wheelbase 2.10 m, b = 0.84 m), by a direct optimal-control solution (two solvers agree; its
/// time-optimal S-turn takes 12.1 s). Derivation: the project notes' "FOLLOW lateral error:
/// the physical floor"; held by `fig13_follow_held_to_the_physical_limit`
/// (tools/tests/scenarios.rs). The paper's 0.134 m lies below it: the paper states no steering
/// limits, and even without any the sideways speed never exceeds V, so the RMS is at least
/// [`lateral_floor_without_steering_limits_m`] (0.163 m).
pub const FOLLOW_LATERAL_FLOOR_M: f64 = 0.270;

/// Lateral RMS over `duration_s` no steering can beat from a lateral error `e0_m` at speed
/// `speed_mps`: the error shrinks at most at V, so |e(t)| >= e0 - V t until it reaches zero
/// and the mean square is at least e0^3 / (3 V T) (for e0 <= V T).
pub fn lateral_floor_without_steering_limits_m(e0_m: f64, speed_mps: f64, duration_s: f64) -> f64 {
    (e0_m.powi(3) / (3.0 * speed_mps * duration_s)).sqrt()
}

/// One row of the results table: quantity, the paper's figure, ours, and the physical floor
/// where there is one.
pub type Row = (String, Option<f64>, f64, Option<f64>);

/// A table of (quantity, paper, ours, ratio) rows; where any row has a physical floor, also
/// the floor beside the paper's figure and ours / floor (so that "2.05 x the paper" reads
/// against what any controller can reach).
pub fn table(title: &str, rows: &[(&str, Option<f64>, f64, Option<f64>)]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "{title}");
    let floors = rows.iter().any(|r| r.3.is_some());
    let fixed = |x: Option<f64>, places: usize| x.map_or("-".into(), |v| format!("{v:.places$}"));
    if floors {
        let _ = writeln!(
            s,
            "| {:<40} | {:>10} | {:>10} | {:>10} | {:>7} | {:>10} |",
            "quantity", "paper", "floor", "ours", "ratio", "ours/floor"
        );
        let _ = writeln!(
            s,
            "|{:-<42}|{:->12}|{:->12}|{:->12}|{:->9}|{:->12}|",
            "", "", "", "", "", ""
        );
    } else {
        let _ = writeln!(
            s,
            "| {:<40} | {:>10} | {:>10} | {:>7} |",
            "quantity", "paper", "ours", "ratio"
        );
        let _ = writeln!(s, "|{:-<42}|{:->12}|{:->12}|{:->9}|", "", "", "", "");
    }
    for (name, paper, ours, floor) in rows {
        let p = fixed(*paper, 3);
        let r = fixed(paper.map(|p| ours / p), 2);
        if floors {
            let f = fixed(*floor, 3);
            let rf = fixed(floor.map(|f| ours / f), 2);
            let _ = writeln!(
                s,
                "| {name:<40} | {p:>10} | {f:>10} | {ours:>10.3} | {r:>7} | {rf:>10} |"
            );
        } else {
            let _ = writeln!(s, "| {name:<40} | {p:>10} | {ours:>10.3} | {r:>7} |");
        }
    }
    if floors {
        let _ = writeln!(
            s,
            "floor: the least lateral RMS any steering reaches from the paper's start (2 m, 5 deg, \
             0.5 m/s) with the profile's 38 deg and 25 deg/s steering limits (direct optimal \
             control); without steering limits {:.3} m. The paper states no limits.",
            lateral_floor_without_steering_limits_m(2.0, 0.5, 200.0)
        );
    }
    s
}

/// FOLLOW rows for one controller.
pub fn follow_rows(law: &str, m: &FollowMetrics) -> Vec<Row> {
    let (pl, ps) = if law == "smc" {
        (paper::SMC_LATERAL_M, paper::SMC_SPACING_M)
    } else {
        (paper::PD_LATERAL_M, paper::PD_SPACING_M)
    };
    vec![
        (
            format!("{law}: RMS lateral error, 200 s (m)"),
            Some(pl),
            m.rms_lateral_m,
            Some(FOLLOW_LATERAL_FLOOR_M),
        ),
        (
            format!("{law}: RMS spacing error, 200 s (m)"),
            Some(ps),
            m.rms_spacing_m,
            None,
        ),
        (
            format!("{law}: RMS lateral error after 60 s (m)"),
            None,
            m.rms_lateral_steady_m,
            None,
        ),
        (
            format!("{law}: RMS spacing error after 60 s (m)"),
            None,
            m.rms_spacing_steady_m,
            None,
        ),
    ]
}

/// GOTO rows.
pub fn goto_rows(name: &str, m: &GotoMetrics) -> Vec<Row> {
    let (pc, pr, ps) = match name {
        "goto-slowdown" => (
            Some(paper::SLOWDOWN_CLOSEST_M),
            Some(paper::SLOWDOWN_RISK),
            Some(paper::SLOWDOWN_MIN_SPEED),
        ),
        "goto-pathchange" => (
            Some(paper::PATHCHANGE_CLOSEST_M),
            Some(paper::PATHCHANGE_RISK),
            None,
        ),
        "goto-static" => (Some(0.0), None, None),
        _ => (None, None, None),
    };
    vec![
        (
            "closest approach (m)".into(),
            pc.filter(|p| *p > 0.0),
            m.closest_m,
            None,
        ),
        (
            "risk index at closest approach".into(),
            pr,
            m.risk_at_closest,
            None,
        ),
        (
            "highest risk index".into(),
            if name == "goto-static" {
                Some(1.0)
            } else {
                None
            },
            m.max_risk,
            None,
        ),
        (
            "slowest speed near the master (m/s)".into(),
            ps,
            m.min_speed_mps,
            None,
        ),
        (
            "largest deviation from the path (m)".into(),
            None,
            m.max_path_deviation_m,
            None,
        ),
        (
            "deviation from the path at the end (m)".into(),
            None,
            m.final_path_deviation_m,
            None,
        ),
        (
            "contact (1 = yes)".into(),
            None,
            if m.contact { 1.0 } else { 0.0 },
            None,
        ),
    ]
}

/// Rows to the borrowed form `table` takes.
pub fn borrow(rows: &[Row]) -> Vec<(&str, Option<f64>, f64, Option<f64>)> {
    rows.iter()
        .map(|(a, b, c, d)| (a.as_str(), *b, *c, *d))
        .collect()
}

/// Two ASCII digits of each of 0..100.
const PAIRS: &[u8; 200] = b"0001020304050607080910111213141516171819\
2021222324252627282930313233343536373839\
4041424344454647484950515253545556575859\
6061626364656667686970717273747576777879\
8081828384858687888990919293949596979899";

/// `v` with exactly 6 decimals (rounded half away from zero), `-` only for a value that
/// rounds to a nonzero negative; Ryu's shortest round-trip text for |v| >= 9e9 or non-finite.
fn push_fixed6(out: &mut Vec<u8>, v: f64, ryu_buf: &mut ryu::Buffer) {
    const SCALE: f64 = 1e6;
    if v.is_nan() || v.abs() >= 9e9 {
        out.extend_from_slice(ryu_buf.format(v).as_bytes());
        return;
    }
    // |v * 1e6| < 9e15 < 2^53: the sum is exact to the rounding of the product, and the
    // conversion truncates towards zero after adding one half.
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let micro = (v.abs() * SCALE + 0.5) as u64;
    let (int, mut frac) = (micro / 1_000_000, micro % 1_000_000);
    let mut digits = [0u8; 24];
    let mut i = digits.len();
    let pair = |d: &mut [u8; 24], at: usize, n: u64| {
        let k = 2 * (n as usize);
        d[at] = PAIRS[k];
        d[at + 1] = PAIRS[k + 1];
    };
    for _ in 0..3 {
        i -= 2;
        pair(&mut digits, i, frac % 100);
        frac /= 100;
    }
    i -= 1;
    digits[i] = b'.';
    let mut n = int;
    while n >= 100 {
        i -= 2;
        pair(&mut digits, i, n % 100);
        n /= 100;
    }
    if n >= 10 {
        i -= 2;
        pair(&mut digits, i, n);
    } else {
        i -= 1;
        digits[i] = b'0' + n as u8;
    }
    if v < 0.0 && micro != 0 {
        i -= 1;
        digits[i] = b'-';
    }
    out.extend_from_slice(&digits[i..]);
}

/// The time series as CSV.
pub fn samples_csv(samples: &[Sample]) -> String {
    let mut s = Vec::from(
        &b"t,master_x,master_y,slave_x,slave_y,master_speed,slave_speed,lateral_error,spacing_error,distance,risk,engaged\n"[..],
    );
    // Fixed point, 6 decimals (1 µm, 1 µs, 1e-6 of risk), written from integers: several
    // times cheaper than shortest round-trip floats (Ryu) and shorter (issue #15: the series
    // must cost under 10 % of the run). Values beyond 9e9 or not finite go through Ryu.
    let mut buf = ryu::Buffer::new();
    s.reserve(samples.len() * 120);
    for x in samples {
        for v in [
            x.t, x.mx, x.my, x.sx, x.sy, x.mv, x.sv, x.lateral, x.spacing, x.distance, x.risk,
        ] {
            push_fixed6(&mut s, v, &mut buf);
            s.push(b',');
        }
        s.extend_from_slice(if x.engaged { b"1\n" } else { b"0\n" });
    }
    // ASCII only: digits, '.', '-', ',', newlines and Ryu's text.
    String::from_utf8(s).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed6_is_within_half_a_micro_unit_and_agrees_with_format_away_from_ties() {
        let mut buf = ryu::Buffer::new();
        let mut x: u64 = 15;
        for i in 0..200_000 {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let unit = (x >> 11) as f64 / (1u64 << 53) as f64; // [0, 1)
            let mag = 10f64.powi((i % 12) - 2); // 0.01 .. 1e9
            let v = (unit - 0.5) * 2.0 * mag;
            let mut b = Vec::new();
            push_fixed6(&mut b, v, &mut buf);
            let s = String::from_utf8(b).unwrap();
            let back: f64 = s.parse().unwrap();
            let ulp = (v.abs() * 1e6).max(1.0) * f64::EPSILON / 1e6;
            assert!((back - v).abs() <= 5e-7 + 2.0 * ulp, "{v} -> {s}");
            // `{:.6}` (exact decimal, ties to even) gives the same text unless v lies within
            // rounding of a tie.
            let exact = format!("{v:.6}");
            let frac = (v.abs() * 1e6).fract();
            if (frac - 0.5).abs() > 1e-6 && exact != "-0.000000" {
                assert_eq!(s, exact, "{v}");
            }
        }
    }

    #[test]
    fn samples_csv_writes_6_decimals_and_ryu_beyond_9e9() {
        let a = Sample {
            t: 0.1 + 0.2,
            mx: -1.0 / 3.0,
            my: 1e-7,
            sx: 12345.678901234,
            sy: -0.0,
            mv: 1.5,
            sv: f64::NAN,
            lateral: 2.0f64.sqrt(),
            spacing: -7.25,
            distance: 1e16,
            risk: 0.0,
            engaged: true,
        };
        let csv = samples_csv(&[
            a,
            Sample {
                engaged: false,
                ..a
            },
        ]);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 3);
        assert!(lines[0].starts_with("t,master_x,"));
        let cols: Vec<&str> = lines[1].split(',').collect();
        assert_eq!(cols.len(), 12);
        let want = [
            a.t, a.mx, a.my, a.sx, a.sy, a.mv, a.sv, a.lateral, a.spacing, a.distance, a.risk,
        ];
        for (c, w) in cols.iter().zip(want) {
            let back: f64 = c.parse().unwrap();
            if w.abs() < 9e9 {
                // Six decimals, rounded: within half a unit of the sixth.
                let (_, frac) = c.split_once('.').unwrap();
                assert_eq!(frac.len(), 6, "{c}");
                assert!((back - w).abs() <= 5e-7 + 1e-12 * w.abs(), "{c} != {w}");
            } else {
                assert!(
                    back.to_bits() == w.to_bits() || (back.is_nan() && w.is_nan()),
                    "{c} != {w}"
                );
            }
        }
        assert_eq!(
            &cols[..5],
            [
                "0.300000",
                "-0.333333",
                "0.000000",
                "12345.678901",
                "0.000000"
            ]
        );
        assert_eq!(cols[9], "1e16");
        assert_eq!(cols[7], "1.414214");
        assert_eq!(cols[8], "-7.250000");
        assert_eq!(cols[11], "1");
        assert!(lines[2].ends_with(",0"));
    }
}
