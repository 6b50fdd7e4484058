//! The risk index against the paper's Eqs. 1-4 written out here by hand (issue #17): a
//! changed exponent, sigma or rotation in the gateway cannot cancel out against itself.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use gateway::control::risk_index::risk_index;
use gateway::control::{Pose, RiskParams};

/// The paper's sigma_x = 10 m (master's lateral), sigma_y = 20 m (longitudinal).
const SIGMA_X: f64 = 10.0;
const SIGMA_Y: f64 = 20.0;

/// Eqs. 1-4: Eq. 2 puts the slave in the master's frame (X right, Y ahead, heading phi from
/// north clockwise): X = dx cos phi - dy sin phi, Y = dx sin phi + dy cos phi; Eqs. 3-4 the
/// bivariate normal normalised by its peak: exp(-1/2 (X^2/sx^2 + Y^2/sy^2)).
fn paper_risk(mx: f64, my: f64, phi: f64, sx: f64, sy: f64) -> f64 {
    let (dx, dy) = (sx - mx, sy - my);
    let x = dx * phi.cos() - dy * phi.sin();
    let y = dx * phi.sin() + dy * phi.cos();
    (-0.5 * ((x / SIGMA_X).powi(2) + (y / SIGMA_Y).powi(2))).exp()
}

#[test]
fn risk_index_is_eqs_1_to_4() {
    let p = RiskParams::default();
    assert_eq!((p.sigma_x_m, p.sigma_y_m), (SIGMA_X, SIGMA_Y));
    let mut n = 0;
    for &phi_deg in &[0.0, 30.0, 90.0, 135.0, 180.0, 270.0, 333.0] {
        let phi = f64::to_radians(phi_deg);
        let master = Pose {
            x: 3.0,
            y: -7.0,
            heading: phi,
        };
        for &(dx, dy) in &[
            (0.0, 0.0),
            (12.5, 0.0),
            (0.0, 12.5),
            (-8.0, 5.0),
            (20.0, -30.0),
            (4.1, 0.0),
        ] {
            let (x, y) = (master.x + dx, master.y + dy);
            let got = risk_index(&p, &master, x, y).unwrap();
            let want = paper_risk(master.x, master.y, phi, x, y);
            assert!(
                (got - want).abs() < 1e-12,
                "phi {phi_deg}, offset ({dx}, {dy}): {got} vs {want}"
            );
            n += 1;
        }
    }
    assert_eq!(n, 42);
}

/// Section 3.2.1 by hand: 12.5 m straight to the master's side gives exp(-0.78125) = 0.458
/// (the paper's 0.46 at the Fig. 10 closest approach); 12.5 m straight ahead 0.823.
#[test]
fn the_paper_numbers_by_hand() {
    let p = RiskParams::default();
    let north = Pose {
        x: 0.0,
        y: 0.0,
        heading: 0.0,
    };
    let side = risk_index(&p, &north, 12.5, 0.0).unwrap();
    assert!((side - 0.457_833).abs() < 1e-6, "{side}");
    let ahead = risk_index(&p, &north, 0.0, 12.5).unwrap();
    assert!((ahead - 0.822_578).abs() < 1e-6, "{ahead}");
    // Facing east, "to the side" is south or north.
    let east = Pose {
        heading: std::f64::consts::FRAC_PI_2,
        ..north
    };
    let r = risk_index(&p, &east, 0.0, -12.5).unwrap();
    assert!((r - 0.457_833).abs() < 1e-6, "{r}");
    assert_eq!(risk_index(&p, &north, 0.0, 0.0).unwrap(), 1.0);
}
