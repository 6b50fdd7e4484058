//! The feedback intake exactly (issue #17, survivors of a mutation run over `feedback.rs`):
//! staleness at 3x the period to the tick, frames applied whole from the right source only,
//! the GNSS jump check against the dead-reckoned position.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use dbc::Sig;
use dbc::geo::LocalTangentPlane;
use dbc::messages::{Eec1, Etc2, PositionRapid, VesselHeading, Wbsd};
use gateway::config::GatewayConfig;
use gateway::feedback::{Feedback, FeedbackKind, Intake};

/// docs/states.md: "older than 3× its period".
const STALE_PERIODS: f64 = 3.0;

fn setup() -> (GatewayConfig, LocalTangentPlane) {
    let cfg = GatewayConfig::default();
    let ltp = LocalTangentPlane::new(cfg.origin.lat_deg, cfg.origin.lon_deg, 0.0).unwrap();
    (cfg, ltp)
}

fn eec1(rpm: f64) -> dbc::Frame {
    Eec1 {
        eng_torque_mode: Sig::NotAvailable,
        drivers_demand_torque: Sig::NotAvailable,
        actual_eng_torque: Sig::NotAvailable,
        eng_speed: Sig::Value(rpm),
        src_addr_ctrl_device: Sig::NotAvailable,
        eng_starter_mode: Sig::NotAvailable,
        eng_demand_torque: Sig::NotAvailable,
    }
    .to_frame(0x00, 0xFF)
    .unwrap()
}

#[test]
fn stale_after_exactly_three_periods() {
    let (cfg, ltp) = setup();
    let mut fb = Feedback::default();
    assert!(fb.is_stale(FeedbackKind::EngineSpeed, 0.0, STALE_PERIODS));
    let r = fb.intake(&eec1(1200.0), 1.0, &cfg.ecus, &ltp, 5.0);
    assert_eq!(r, Intake::Applied(FeedbackKind::EngineSpeed));
    assert_eq!(fb.last_seen(FeedbackKind::EngineSpeed), Some(1.0));
    // EEC1 every 20 ms: fresh at 60 ms, stale just after.
    let limit = STALE_PERIODS * 0.020;
    assert!(!fb.is_stale(FeedbackKind::EngineSpeed, 1.0 + limit, STALE_PERIODS));
    assert!(!fb.is_stale(FeedbackKind::EngineSpeed, 1.0 + limit - 1e-6, STALE_PERIODS));
    assert!(fb.is_stale(FeedbackKind::EngineSpeed, 1.0 + limit + 1e-6, STALE_PERIODS));
    // Seen at 0: exactly 0.06 s later still fresh.
    let mut fb = Feedback::default();
    fb.intake(&eec1(1200.0), 0.0, &cfg.ecus, &ltp, 5.0);
    assert!(!fb.is_stale(FeedbackKind::EngineSpeed, 0.06, STALE_PERIODS));
    assert!(fb.is_stale(FeedbackKind::EngineSpeed, 0.0601, STALE_PERIODS));
    // Everything else never arrived: the first stale kind in table order is the next one.
    assert_eq!(
        fb.first_stale(0.01, STALE_PERIODS),
        Some(FeedbackKind::Gear)
    );
}

#[test]
fn a_frame_is_applied_whole_from_its_ecu_or_not_at_all() {
    let (cfg, ltp) = setup();
    let mut fb = Feedback::default();
    fb.intake(&eec1(1200.0), 0.0, &cfg.ecus, &ltp, 5.0);
    assert_eq!(fb.engine_rpm, Some(1200.0));
    // Wrong source: reported with both addresses, not applied.
    let good = eec1(1500.0);
    let forged = dbc::Frame::extended((good.id() & !0xFF) | 0x05, good.data()).unwrap();
    assert_eq!(
        fb.intake(&forged, 0.1, &cfg.ecus, &ltp, 5.0),
        Intake::WrongSource {
            kind: FeedbackKind::EngineSpeed,
            source: 0x05,
            expected: 0x00
        }
    );
    assert_eq!(fb.engine_rpm, Some(1200.0));
    assert_eq!(fb.last_seen(FeedbackKind::EngineSpeed), Some(0.0));
    assert_eq!((fb.wrong_source, fb.applied), (1, 1));
    // Wrong length: malformed, counted, not applied.
    let short = dbc::Frame::extended(good.id(), &good.data()[..7]).unwrap();
    assert!(matches!(
        fb.intake(&short, 0.1, &cfg.ecus, &ltp, 5.0),
        Intake::Malformed(FeedbackKind::EngineSpeed, _)
    ));
    assert_eq!(fb.engine_rpm, Some(1200.0));
    assert_eq!((fb.malformed, fb.applied), (1, 1));
    // A standard (11-bit) frame is never feedback.
    let std = dbc::Frame::standard(0x123, good.data()).unwrap();
    assert_eq!(
        fb.intake(&std, 0.1, &cfg.ecus, &ltp, 5.0),
        Intake::NotFeedback
    );
    // Gears and wheel speed come from the transmission; reverse gives a negative speed.
    let etc2 = Etc2 {
        selected_gear: Sig::Value(4.0),
        actual_gear_ratio: Sig::NotAvailable,
        current_gear: Sig::Value(3.0),
    }
    .to_frame(cfg.ecus.transmission, 0xFF)
    .unwrap();
    fb.intake(&etc2, 0.2, &cfg.ecus, &ltp, 5.0);
    assert_eq!((fb.current_gear, fb.selected_gear), (Some(3), Some(4)));
    let mut wbsd = Wbsd::decode(&[0xD2, 0x04, 0x94, 0x88, 0x01, 0x00, 0xFF, 0xFC]).unwrap();
    let f = wbsd.to_frame(cfg.ecus.transmission, 0xFF).unwrap();
    fb.intake(&f, 0.2, &cfg.ecus, &ltp, 5.0);
    assert_eq!(fb.wheel_speed_mps, Some(-1.234));
    wbsd.machine_direction = Wbsd::MACHINE_DIRECTION_FORWARD;
    let f = wbsd.to_frame(cfg.ecus.transmission, 0xFF).unwrap();
    fb.intake(&f, 0.3, &cfg.ecus, &ltp, 5.0);
    assert_eq!(fb.wheel_speed_mps, Some(1.234));
}

fn fix(ltp: &LocalTangentPlane, gnss: u8, x: f64, y: f64) -> dbc::Frame {
    let (lat, lon) = ltp.to_wgs84(x, y);
    PositionRapid {
        latitude: Sig::Value(lat),
        longitude: Sig::Value(lon),
    }
    .to_frame(gnss, 0xFF)
    .unwrap()
}

fn heading(gnss: u8, rad: f64) -> dbc::Frame {
    VesselHeading {
        sid: Sig::NotAvailable,
        heading: Sig::Value(rad),
        deviation: Sig::NotAvailable,
        variation: Sig::NotAvailable,
        heading_reference: VesselHeading::HEADING_REFERENCE_TRUE,
    }
    .to_frame(gnss, 0xFF)
    .unwrap()
}

fn wheels(tx: u8, mps: f64) -> dbc::Frame {
    let mut m = Wbsd::decode(&[0, 0, 0, 0, 0, 0, 0xFF, 0xFD]).unwrap();
    m.wheel_based_speed = Sig::Value(mps);
    m.to_frame(tx, 0xFF).unwrap()
}

#[test]
fn gnss_jump_is_measured_from_the_dead_reckoned_position() {
    let (cfg, ltp) = setup();
    let (g, tx) = (cfg.ecus.gnss, cfg.ecus.transmission);
    // Heading east (pi/2) at 2 m/s: 0.5 s after a fix at (0, 0) the tractor is at (1, 0).
    for (x, y, accepted) in [
        (1.0, 0.0, true),
        (1.0, 4.9, true),
        (1.0, -5.1, false),
        (-3.8, 0.0, true),
        (-4.2, 0.0, false),
        (5.9, 0.0, true),
        (6.2, 0.0, false),
    ] {
        let mut fb = Feedback::default();
        fb.intake(
            &heading(g, std::f64::consts::FRAC_PI_2),
            0.0,
            &cfg.ecus,
            &ltp,
            5.0,
        );
        fb.intake(&wheels(tx, 2.0), 0.0, &cfg.ecus, &ltp, 5.0);
        assert!(matches!(
            fb.intake(&fix(&ltp, g, 0.0, 0.0), 0.0, &cfg.ecus, &ltp, 5.0),
            Intake::Applied(_)
        ));
        let r = fb.intake(&fix(&ltp, g, x, y), 0.5, &cfg.ecus, &ltp, 5.0);
        assert_eq!(
            matches!(r, Intake::Applied(_)),
            accepted,
            "fix at ({x}, {y}): {r:?}"
        );
        if !accepted {
            assert_eq!(fb.gnss_jumps, 1);
            assert_eq!(fb.position_t, Some(0.0));
            assert_eq!(fb.last_seen(FeedbackKind::Position), Some(0.0));
        }
    }
    // After a gap of a second or more there is nothing to compare with: accepted.
    for gap in [1.0, 2.0] {
        let mut fb = Feedback::default();
        fb.intake(&fix(&ltp, g, 0.0, 0.0), 0.0, &cfg.ecus, &ltp, 5.0);
        let r = fb.intake(&fix(&ltp, g, 0.0, 30.0), gap, &cfg.ecus, &ltp, 5.0);
        assert!(matches!(r, Intake::Applied(_)), "gap {gap}: {r:?}");
    }
    let mut fb = Feedback::default();
    fb.intake(&fix(&ltp, g, 0.0, 0.0), 0.0, &cfg.ecus, &ltp, 5.0);
    let r = fb.intake(&fix(&ltp, g, 0.0, 30.0), 0.99, &cfg.ecus, &ltp, 5.0);
    assert!(matches!(r, Intake::GnssJump { .. }), "{r:?}");
}

#[test]
fn heading_over_pi_is_wrapped_and_position_not_available_clears() {
    let (cfg, ltp) = setup();
    let g = cfg.ecus.gnss;
    let mut fb = Feedback::default();
    fb.intake(&heading(g, 4.0), 0.0, &cfg.ecus, &ltp, 5.0);
    let h = fb.heading.unwrap();
    assert!((h - (4.0 - 2.0 * std::f64::consts::PI)).abs() < 1e-4, "{h}");
    fb.intake(&heading(g, 3.0), 0.0, &cfg.ecus, &ltp, 5.0);
    assert!((fb.heading.unwrap() - 3.0).abs() < 1e-4);
    fb.intake(&fix(&ltp, g, 1.0, 2.0), 0.0, &cfg.ecus, &ltp, 5.0);
    assert!(fb.position.is_some());
    let na = PositionRapid {
        latitude: Sig::NotAvailable,
        longitude: Sig::NotAvailable,
    }
    .to_frame(g, 0xFF)
    .unwrap();
    fb.intake(&na, 0.1, &cfg.ecus, &ltp, 5.0);
    assert_eq!(fb.position, None);
}

#[test]
fn steering_curvature_in_1_per_m_and_readiness() {
    let (cfg, ltp) = setup();
    let mut fb = Feedback::default();
    // -5 km^-1 ready (golden bytes of dbc/tests/golden.rs).
    let agmi = dbc::messages::Agmi::decode(&[0x6C, 0x7D, 0xF4, 0x1F, 0xFF, 0xFF, 0xFF, 0xFF])
        .unwrap()
        .to_frame(cfg.ecus.steering, 0xFF)
        .unwrap();
    fb.intake(&agmi, 0.0, &cfg.ecus, &ltp, 5.0);
    assert_eq!(fb.curvature_per_m, Some(-0.005));
    assert!(fb.steering_ready);
    // Not ready (readiness 00).
    let agmi = dbc::messages::Agmi::decode(&[0x6C, 0x7D, 0xF0, 0x1F, 0xFF, 0xFF, 0xFF, 0xFF])
        .unwrap()
        .to_frame(cfg.ecus.steering, 0xFF)
        .unwrap();
    fb.intake(&agmi, 0.1, &cfg.ecus, &ltp, 5.0);
    assert!(!fb.steering_ready);
}

#[test]
fn dead_reckoning_uses_heading_from_north_clockwise() {
    let (cfg, ltp) = setup();
    let (g, tx) = (cfg.ecus.gnss, cfg.ecus.transmission);
    // 2 m/s for 0.5 s: 1 m along the heading. North: (0, 1); 30 deg: (0.5, 0.866).
    let s30 = (0.5, 3f64.sqrt() / 2.0);
    for (h, (ex, ey)) in [(0.0, (0.0, 1.0)), (30f64.to_radians(), s30)] {
        for (dx, dy, accepted) in [
            (0.0, 4.9, true),
            (0.0, -4.9, true),
            (4.9, 0.0, true),
            (-4.9, 0.0, true),
            (0.0, 5.1, false),
            (0.0, -5.1, false),
            (5.1, 0.0, false),
            (-5.1, 0.0, false),
        ] {
            let mut fb = Feedback::default();
            fb.intake(&heading(g, h), 0.0, &cfg.ecus, &ltp, 5.0);
            fb.intake(&wheels(tx, 2.0), 0.0, &cfg.ecus, &ltp, 5.0);
            fb.intake(&fix(&ltp, g, 0.0, 0.0), 0.0, &cfg.ecus, &ltp, 5.0);
            let r = fb.intake(&fix(&ltp, g, ex + dx, ey + dy), 0.5, &cfg.ecus, &ltp, 5.0);
            assert_eq!(
                matches!(r, Intake::Applied(_)),
                accepted,
                "heading {h}, offset ({dx}, {dy}): {r:?}"
            );
        }
    }
}

fn mss(speed: f64, direction: Sig) -> dbc::Frame {
    use dbc::messages::Mss;
    Mss {
        machine_selected_speed: Sig::Value(speed),
        machine_selected_distance: Sig::Value(0.0),
        exit_reason_code: Sig::Value(0.0),
        direction,
        speed_source: Mss::SPEED_SOURCE_WHEEL_BASED,
        limit_status: Mss::LIMIT_STATUS_NOT_LIMITED,
    }
    .to_frame(0xF0, 0xFF)
    .unwrap()
}

/// Machine Selected Speed (PGN 61474, isobus-tecu): SPN 4309 gives the sign, SPN 4305 the
/// magnitude; taken only when the profile uses the tractor ECU (survivors of the mutation run
/// of 2026-12-22 in `Feedback::apply` and `Feedback::intake`).
#[test]
fn machine_selected_speed_is_signed_by_its_direction_and_taken_only_from_a_tecu_profile() {
    use dbc::messages::Mss;
    let (cfg, ltp) = setup();
    let mut fb = Feedback::new(true);
    // (speed, direction, expected signed speed)
    let cases = [
        (1.25, Mss::DIRECTION_FORWARD, 1.25),
        (1.25, Mss::DIRECTION_REVERSE, -1.25),
        (0.5, Mss::DIRECTION_REVERSE, -0.5),
    ];
    for (k, (v, dir, want)) in cases.into_iter().enumerate() {
        let t = k as f64 * 0.1;
        let r = fb.intake(&mss(v, dir), t, &cfg.ecus, &ltp, 5.0);
        assert_eq!(
            r,
            Intake::Applied(FeedbackKind::MachineSpeed),
            "{v} {dir:?}"
        );
        let got = fb.machine_speed_mps.unwrap();
        assert!(
            (got - want).abs() < 1e-9,
            "{v} dir {dir:?}: {got}, want {want}"
        );
    }
    // The direct profile takes no MSS at all: it is other traffic there.
    let mut direct = Feedback::new(false);
    let r = direct.intake(&mss(1.0, Mss::DIRECTION_FORWARD), 0.0, &cfg.ecus, &ltp, 5.0);
    assert_eq!(r, Intake::NotFeedback);
    assert_eq!(direct.machine_speed_mps, None);
}
