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

/// A table of (quantity, paper, ours, ratio) rows.
pub fn table(title: &str, rows: &[(&str, Option<f64>, f64)]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "{title}");
    let _ = writeln!(
        s,
        "| {:<40} | {:>10} | {:>10} | {:>7} |",
        "quantity", "paper", "ours", "ratio"
    );
    let _ = writeln!(s, "|{:-<42}|{:->12}|{:->12}|{:->9}|", "", "", "", "");
    for (name, paper, ours) in rows {
        let (p, r) = match paper {
            Some(p) => (format!("{p:.3}"), format!("{:.2}", ours / p)),
            None => ("-".into(), "-".into()),
        };
        let _ = writeln!(s, "| {name:<40} | {p:>10} | {ours:>10.3} | {r:>7} |");
    }
    s
}

/// FOLLOW rows for one controller.
pub fn follow_rows(law: &str, m: &FollowMetrics) -> Vec<(String, Option<f64>, f64)> {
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
        ),
        (
            format!("{law}: RMS spacing error, 200 s (m)"),
            Some(ps),
            m.rms_spacing_m,
        ),
        (
            format!("{law}: RMS lateral error after 60 s (m)"),
            None,
            m.rms_lateral_steady_m,
        ),
        (
            format!("{law}: RMS spacing error after 60 s (m)"),
            None,
            m.rms_spacing_steady_m,
        ),
    ]
}

/// GOTO rows.
pub fn goto_rows(name: &str, m: &GotoMetrics) -> Vec<(String, Option<f64>, f64)> {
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
        ),
        (
            "risk index at closest approach".into(),
            pr,
            m.risk_at_closest,
        ),
        (
            "highest risk index".into(),
            if name == "goto-static" {
                Some(1.0)
            } else {
                None
            },
            m.max_risk,
        ),
        (
            "slowest speed near the master (m/s)".into(),
            ps,
            m.min_speed_mps,
        ),
        (
            "largest deviation from the path (m)".into(),
            None,
            m.max_path_deviation_m,
        ),
        (
            "deviation from the path at the end (m)".into(),
            None,
            m.final_path_deviation_m,
        ),
        (
            "contact (1 = yes)".into(),
            None,
            if m.contact { 1.0 } else { 0.0 },
        ),
    ]
}

/// Rows to the borrowed form `table` takes.
pub fn borrow(rows: &[(String, Option<f64>, f64)]) -> Vec<(&str, Option<f64>, f64)> {
    rows.iter().map(|(a, b, c)| (a.as_str(), *b, *c)).collect()
}

/// The time series as CSV.
pub fn samples_csv(samples: &[Sample]) -> String {
    let mut s = String::from(
        "t,master_x,master_y,slave_x,slave_y,master_speed,slave_speed,lateral_error,spacing_error,distance,risk,engaged\n",
    );
    // Shortest round-trip floats (Ryu): exact, and 5-10x cheaper than `{:.N}`, which falls back
    // to the exact Dragon algorithm for many values.
    let mut buf = ryu::Buffer::new();
    s.reserve(samples.len() * 160);
    for x in samples {
        for v in [
            x.t, x.mx, x.my, x.sx, x.sy, x.mv, x.sv, x.lateral, x.spacing, x.distance, x.risk,
        ] {
            s.push_str(buf.format(v));
            s.push(',');
        }
        s.push(if x.engaged { '1' } else { '0' });
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_csv_round_trips_every_float_exactly() {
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
            assert!(
                back.to_bits() == w.to_bits() || (back.is_nan() && w.is_nan()),
                "{c} != {w}"
            );
        }
        assert_eq!(cols[11], "1");
        assert!(lines[2].ends_with(",0"));
    }
}
