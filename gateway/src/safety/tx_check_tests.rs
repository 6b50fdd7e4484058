//! The transmit check's rules one by one: at each limit the frame passes, one LSB beyond it
//! fails and the violation names the check and the values; random frames never panic; and
//! the gate's own commands, encoded by both command profiles, always pass.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use super::*;
use crate::command::profile::CommandEmitter;
use crate::safety::gate::{Command, SafetyGate, Wish};
use dbc::profile::TractorProfile;
use proptest::prelude::*;

const SA: u8 = 0x80;
const NAME: [u8; 8] = [0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07, 0xA8];

fn limits() -> Limits {
    Limits {
        min_rpm: 800.0,
        max_rpm: 2600.0,
        rpm_rate: 2000.0,
        max_gear: 8,
        max_curvature: 0.4,
        curvature_rate: 0.5,
        shift_only_stopped: false,
    }
}

fn table() -> DrivetrainTable {
    TractorProfile::default_profile().unwrap().drivetrain
}

fn tx(profile: CommandProfile) -> TxCheck {
    TxCheck::new(limits(), profile, EcuAddresses::default(), NAME, &table())
}

fn direct() -> TxCheck {
    tx(CommandProfile::J1939Direct)
}

fn engaged() -> TxContext {
    TxContext {
        engaged: EngagedState::Engaged { engagement: 1 },
        address: Some(SA),
        speed_mps: Some(0.0),
        current_gear: Some(0),
    }
}

fn released() -> TxContext {
    TxContext {
        engaged: EngagedState::NotEngaged,
        ..engaged()
    }
}

fn tsc1_msg(mode: Sig, rpm: Sig) -> Tsc1 {
    Tsc1 {
        override_ctrl_mode: mode,
        req_speed_ctrl_cond: Sig::Value(0.0),
        override_ctrl_mode_priority: Tsc1::OVERRIDE_CTRL_MODE_PRIORITY_MEDIUM,
        req_speed: rpm,
        req_torque: Sig::NotAvailable,
        transmission_rate: Sig::NotAvailable,
        control_purpose: Tsc1::CONTROL_PURPOSE_TEMPORARY_POWERTRAIN_CONTROL,
        msg_counter: Sig::Value(0.0),
        msg_checksum: Sig::Value(0.0),
    }
}

fn tsc1(rpm: f64, counter: u8) -> Frame {
    let m = tsc1_msg(Tsc1::OVERRIDE_CTRL_MODE_SPEED_CONTROL, Sig::Value(rpm));
    tsc1_checksum::sealed_frame(&m, SA, 0x00, counter).unwrap()
}

fn tsc1_release(counter: u8) -> Frame {
    let m = tsc1_msg(
        Tsc1::OVERRIDE_CTRL_MODE_OVERRIDE_DISABLED,
        Sig::NotAvailable,
    );
    tsc1_checksum::sealed_frame(&m, SA, 0x00, counter).unwrap()
}

fn tc1_msg(gear: f64, driveline: Sig) -> Frame {
    Tc1 {
        gear_shift_inhibit_req: Tc1::GEAR_SHIFT_INHIBIT_REQ_ALLOWED,
        torq_conv_lockup_disable_req: Sig::NotAvailable,
        disengage_driveline_req: driveline,
        reverse_gear_shift_inhibit_req: Sig::Value(1.0),
        req_percent_clutch_slip: Sig::NotAvailable,
        req_gear: Sig::Value(gear),
    }
    .to_frame(SA, 0x03)
    .unwrap()
}

fn tc1(gear: i32) -> Frame {
    tc1_msg(f64::from(gear), Tc1::DISENGAGE_DRIVELINE_REQ_ALLOW_ENGAGE)
}

fn tc1_release() -> Frame {
    tc1_msg(0.0, Tc1::DISENGAGE_DRIVELINE_REQ_DISENGAGE)
}

fn agsc_msg(kappa: f64, status: Sig) -> Frame {
    Agsc {
        commanded_curvature: Sig::Value(kappa * 1000.0),
        curvature_cmd_status: status,
    }
    .to_frame(SA, 0x13)
    .unwrap()
}

fn agsc(kappa: f64) -> Frame {
    agsc_msg(kappa, Agsc::CURVATURE_CMD_STATUS_INTENDED_TO_STEER)
}

fn agsc_release() -> Frame {
    agsc_msg(0.0, Agsc::CURVATURE_CMD_STATUS_NOT_INTENDED_TO_STEER)
}

fn mssc(v: f64, direction: Sig) -> Frame {
    Mssc {
        speed_setpoint_cmd: Sig::Value(v),
        speed_setpoint_limit: Sig::Value(v),
        direction_cmd: direction,
    }
    .to_frame(SA, GLOBAL)
    .unwrap()
}

fn fwd(v: f64) -> Frame {
    mssc(v, Mssc::DIRECTION_CMD_FORWARD)
}

#[test]
fn rpm_range_at_idle_and_rated_passes_one_lsb_beyond_fails() {
    for (rpm, ok) in [
        (2600.0, true),
        (2600.125, false),
        (800.0, true),
        (799.875, false),
    ] {
        let r = direct().check(&tsc1(rpm, 0), 0.0, &engaged());
        if ok {
            assert_eq!(r, Ok(()), "{rpm}");
        } else {
            assert_eq!(
                r,
                Err(TxViolation::RpmRange {
                    rpm,
                    min: 800.0,
                    max: 2600.0
                })
            );
        }
    }
}

#[test]
fn rpm_rate_at_the_limit_passes_one_lsb_over_fails() {
    // 2000 rpm/s over 10 ms = 20 rpm, plus one LSB (0.125 rpm) for the two roundings.
    let mut c = direct();
    c.check(&tsc1(1000.0, 0), 0.0, &engaged()).unwrap();
    assert_eq!(c.check(&tsc1(1020.125, 1), 0.01, &engaged()), Ok(()));
    assert_eq!(c.check(&tsc1(1000.0, 2), 0.02, &engaged()), Ok(()));
    let mut c = direct();
    c.check(&tsc1(1000.0, 0), 0.0, &engaged()).unwrap();
    assert_eq!(
        c.check(&tsc1(979.75, 1), 0.01, &engaged()),
        Err(TxViolation::RpmRate {
            from: 1000.0,
            to: 979.75,
            dt_s: 0.01,
            limit_per_s: 2000.0
        })
    );
    // Refused: not the last sent; the next step is judged from 1000 rpm still.
    assert_eq!(c.check(&tsc1(1020.0, 1), 0.01, &engaged()), Ok(()));
}

#[test]
fn a_release_restarts_the_rpm_rate_and_a_new_engagement_every_limit() {
    let mut c = direct();
    c.check(&tsc1(2600.0, 0), 0.0, &engaged()).unwrap();
    c.check(&tsc1_release(1), 0.01, &released()).unwrap();
    // After a release the gate starts from the measured engine speed: only the range applies.
    assert_eq!(c.check(&tsc1(800.0, 2), 0.02, &engaged()), Ok(()));
    // A new engagement (the gate's count moved) without a release in between: the same.
    let second = TxContext {
        engaged: EngagedState::Engaged { engagement: 2 },
        ..engaged()
    };
    assert_eq!(c.check(&tsc1(2600.0, 3), 0.03, &second), Ok(()));
    assert!(matches!(
        c.check(&tsc1(800.0, 4), 0.04, &second),
        Err(TxViolation::RpmRate { .. })
    ));
}

#[test]
fn tsc1_checksum_off_by_one_fails() {
    let good = tsc1(1500.0, 3);
    let want = good.data()[7] >> 4;
    assert_eq!(direct().check(&good, 0.0, &engaged()), Ok(()));
    let mut data = [0u8; 8];
    data.copy_from_slice(good.data());
    data[7] = (((want + 1) & 0x0F) << 4) | 3;
    let bad = Frame::extended(good.id(), &data).unwrap();
    assert_eq!(
        direct().check(&bad, 0.0, &engaged()),
        Err(TxViolation::Tsc1Checksum {
            got: (want + 1) & 0x0F,
            want
        })
    );
}

#[test]
fn tsc1_counter_runs_on_by_one_and_wraps_at_seven() {
    let mut c = direct();
    for (k, counter) in [5u8, 6, 7, 0, 1].into_iter().enumerate() {
        let t = k as f64 * 0.01;
        assert_eq!(
            c.check(&tsc1(1500.0, counter), t, &engaged()),
            Ok(()),
            "{counter}"
        );
    }
    // Release frames count too.
    c.check(&tsc1_release(2), 0.05, &released()).unwrap();
    assert_eq!(
        c.check(&tsc1(1500.0, 4), 0.06, &engaged()),
        Err(TxViolation::Tsc1Counter { got: 4, want: 3 })
    );
    assert_eq!(c.check(&tsc1(1500.0, 3), 0.06, &engaged()), Ok(()));
}

#[test]
fn gear_moves_one_step_from_the_reported_gear_then_from_the_last_request() {
    let at3 = TxContext {
        current_gear: Some(3),
        ..engaged()
    };
    assert_eq!(direct().check(&tc1(4), 0.0, &at3), Ok(()));
    assert_eq!(direct().check(&tc1(2), 0.0, &at3), Ok(()));
    assert_eq!(
        direct().check(&tc1(5), 0.0, &at3),
        Err(TxViolation::GearStep { from: 3, to: 5 })
    );
    let mut c = direct();
    for (k, g) in [4, 5, 6, 6, 5].into_iter().enumerate() {
        assert_eq!(c.check(&tc1(g), k as f64 * 0.05, &at3), Ok(()), "{g}");
    }
    assert_eq!(
        c.check(&tc1(3), 0.3, &at3),
        Err(TxViolation::GearStep { from: 5, to: 3 })
    );
    // A release forgets the request: the next starts from the reported gear again.
    c.check(&tc1_release(), 0.35, &released()).unwrap();
    assert_eq!(c.check(&tc1(2), 0.4, &at3), Ok(()));
}

#[test]
fn gear_range_is_neutral_to_the_highest_gear() {
    let at7 = TxContext {
        current_gear: Some(7),
        ..engaged()
    };
    assert_eq!(direct().check(&tc1(8), 0.0, &at7), Ok(()));
    let at8 = TxContext {
        current_gear: Some(8),
        ..engaged()
    };
    assert_eq!(
        direct().check(&tc1(9), 0.0, &at8),
        Err(TxViolation::GearRange { gear: 9, max: 8 })
    );
    // Neutral with the driveline allowed to engage is a command, within range.
    assert_eq!(direct().check(&tc1(0), 0.0, &engaged()), Ok(()));
}

#[test]
fn direction_changes_only_at_standstill() {
    let moving = |v: Option<f64>| TxContext {
        speed_mps: v,
        ..engaged()
    };
    // TC1: forward gear 1, then reverse (-1) while rolling at 0.3 m/s.
    let mut c = direct();
    c.check(&tc1(1), 0.0, &moving(Some(0.3))).unwrap();
    c.check(&tc1(0), 0.05, &moving(Some(0.3))).unwrap();
    assert_eq!(
        c.check(&tc1(-1), 0.1, &moving(Some(0.3))),
        Err(TxViolation::DirectionChange {
            from: Direction::Forward,
            to: Direction::Reverse,
            speed_mps: Some(0.3)
        })
    );
    // At standstill the direction may change (this tractor has no reverse gear: range).
    assert_eq!(
        c.check(&tc1(-1), 0.1, &moving(Some(0.0))),
        Err(TxViolation::GearRange { gear: -1, max: 8 })
    );
    // MSSC: forward, then reverse at exactly the standstill speed, one LSB of wheel speed
    // (1 mm/s) above it, and with the speed unknown.
    let rev = |v| mssc(v, Mssc::DIRECTION_CMD_REVERSE);
    for (speed, ok) in [
        (Some(STANDSTILL_MPS), true),
        (Some(-STANDSTILL_MPS), true),
        (Some(STANDSTILL_MPS + 0.001), false),
        (None, false),
    ] {
        let mut c = tx(CommandProfile::IsobusTecu);
        c.check(&fwd(0.5), 0.0, &moving(speed)).unwrap();
        let r = c.check(&rev(0.5), 0.1, &moving(speed));
        if ok {
            assert_eq!(r, Ok(()), "{speed:?}");
        } else {
            assert_eq!(
                r,
                Err(TxViolation::DirectionChange {
                    from: Direction::Forward,
                    to: Direction::Reverse,
                    speed_mps: speed
                })
            );
        }
    }
}

#[test]
fn curvature_range_at_the_limit_passes_one_lsb_over_fails() {
    // 0.4 1/m = 400 km^-1 on the 0.25 km^-1 grid.
    for (k, ok) in [
        (0.4, true),
        (0.40025, false),
        (-0.4, true),
        (-0.40025, false),
    ] {
        let r = direct().check(&agsc(k), 0.0, &engaged());
        if ok {
            assert_eq!(r, Ok(()), "{k}");
        } else {
            let Err(TxViolation::CurvatureRange {
                curvature_per_m,
                max,
            }) = r
            else {
                panic!("{k}: {r:?}");
            };
            assert!((curvature_per_m - k).abs() < 1e-12 && max == 0.4);
        }
    }
}

#[test]
fn curvature_rate_at_the_limit_passes_one_lsb_over_fails() {
    // 0.5 1/m/s over 100 ms = 0.05 1/m, plus one LSB (0.00025 1/m), from the release's 0.
    for (k, ok) in [
        (0.05025, true),
        (-0.05025, true),
        (0.0505, false),
        (-0.0505, false),
    ] {
        let mut c = direct();
        c.check(&agsc_release(), 0.0, &engaged()).unwrap();
        let r = c.check(&agsc(k), 0.1, &engaged());
        if ok {
            assert_eq!(r, Ok(()), "{k}");
            // The next step is judged from this one.
            assert_eq!(
                c.check(&agsc(k * 2.0 - k.signum() * 0.00025), 0.2, &engaged()),
                Ok(())
            );
        } else {
            let Err(TxViolation::CurvatureRate { from, to, dt_s, .. }) = r else {
                panic!("{k}: {r:?}");
            };
            assert!(from == 0.0 && (to - k).abs() < 1e-12 && (dt_s - 0.1).abs() < 1e-12);
        }
    }
    // A new engagement starts from 0 (as the gate does), timed from the last AGSC sent.
    let mut c = direct();
    c.check(&agsc(0.3), 0.0, &engaged()).unwrap();
    let second = TxContext {
        engaged: EngagedState::Engaged { engagement: 2 },
        ..engaged()
    };
    assert_eq!(c.check(&agsc(0.05), 0.1, &second), Ok(()));
    assert!(matches!(
        c.check(&agsc(0.3), 0.2, &second),
        Err(TxViolation::CurvatureRate { .. })
    ));
}

#[test]
fn mssc_speed_range_and_rate() {
    let c = || tx(CommandProfile::IsobusTecu);
    // Top speed: gear 8 at rated, 8.33 m/s (dbc/profiles/tractor.toml).
    assert_eq!(c().check(&fwd(8.33), 0.0, &engaged()), Ok(()));
    assert!(matches!(
        c().check(&fwd(8.331), 0.0, &engaged()),
        Err(TxViolation::SpeedRange { speed_mps, max }) if (speed_mps - 8.331).abs() < 1e-9 && (max - 8.33).abs() < 1e-9
    ));
    // Over 100 ms: one gear step (largest: 4.60 -> 8.33 m/s at rated, 3.73 m/s) plus the rpm
    // rate (2000 rpm/s x 0.1 s = 200 rpm, at most 8.33/2600 m/s per rpm: 0.6408 m/s), plus one
    // LSB: 4.3718 m/s. From 1.000 m/s: 5.371 passes, 5.372 fails.
    let mut a = c();
    a.check(&fwd(1.0), 0.0, &engaged()).unwrap();
    assert_eq!(a.check(&fwd(5.371), 0.1, &engaged()), Ok(()));
    let mut b = c();
    b.check(&fwd(1.0), 0.0, &engaged()).unwrap();
    assert!(matches!(
        b.check(&fwd(5.372), 0.1, &engaged()),
        Err(TxViolation::SpeedRate { .. })
    ));
    // Zero speed is the release: passes when not engaged; a speed does not.
    assert_eq!(c().check(&fwd(0.0), 0.0, &released()), Ok(()));
    assert_eq!(
        c().check(&fwd(0.5), 0.0, &released()),
        Err(TxViolation::NotEngaged {
            message: "MSSC",
            pgn: Mssc::PGN
        })
    );
}

#[test]
fn commands_need_the_gate_engaged_releases_always_pass() {
    let mut c = direct();
    for (f, message, pgn) in [
        (tsc1(1500.0, 0), "TSC1", Tsc1::PGN),
        (tc1(1), "TC1", Tc1::PGN),
        (agsc(0.01), "AGSC", Agsc::PGN),
    ] {
        assert_eq!(
            c.check(&f, 0.0, &released()),
            Err(TxViolation::NotEngaged { message, pgn })
        );
    }
    for f in [tsc1_release(0), tc1_release(), agsc_release()] {
        assert_eq!(c.check(&f, 0.0, &released()), Ok(()));
    }
    // Even right after a command near the limits: the safe state can always be sent.
    let mut c = direct();
    c.check(&agsc(0.4), 0.0, &engaged()).unwrap();
    assert_eq!(c.check(&agsc_release(), 0.0, &engaged()), Ok(()));
    assert_eq!(
        c.counts(),
        TxCounts {
            passed: 2,
            refused: 0
        }
    );
}

#[test]
fn only_the_profile_s_identifiers_from_our_address_pass() {
    let mut c = direct();
    let from_81 = tsc1_checksum::sealed_frame(
        &tsc1_msg(Tsc1::OVERRIDE_CTRL_MODE_SPEED_CONTROL, Sig::Value(1500.0)),
        0x81,
        0x00,
        0,
    )
    .unwrap();
    let to_14 = Agsc {
        commanded_curvature: Sig::Value(0.0),
        curvature_cmd_status: Agsc::CURVATURE_CMD_STATUS_NOT_INTENDED_TO_STEER,
    }
    .to_frame(SA, 0x14)
    .unwrap();
    let std = Frame::standard(0x123, &[0; 8]).unwrap();
    for f in [from_81, to_14, std, fwd(0.0)] {
        assert_eq!(
            c.check(&f, 0.0, &engaged()),
            Err(TxViolation::NotWhitelisted {
                id: f.id(),
                address: Some(SA)
            }),
            "0x{:08X}",
            f.id()
        );
    }
    let no_address = TxContext {
        address: None,
        ..engaged()
    };
    assert!(matches!(
        c.check(&tsc1_release(0), 0.0, &no_address),
        Err(TxViolation::NotWhitelisted { address: None, .. })
    ));
    // isobus-tecu: MSSC and AGSC, no TSC1 / TC1.
    let mut t = tx(CommandProfile::IsobusTecu);
    assert!(t.check(&fwd(0.0), 0.0, &engaged()).is_ok());
    assert!(t.check(&agsc_release(), 0.0, &engaged()).is_ok());
    assert!(matches!(
        t.check(&tc1_release(), 0.0, &engaged()),
        Err(TxViolation::NotWhitelisted { .. })
    ));
}

#[test]
fn network_management_passes_by_its_own_rule() {
    let claim =
        |sa: u8, name: [u8; 8]| Frame::extended(0x18EE_FF00 | u32::from(sa), &name).unwrap();
    let mut c = direct();
    let ctx = released();
    assert_eq!(c.check(&claim(SA, NAME), 0.0, &ctx), Ok(()));
    // Our NAME from another address (a move to a dynamic one) or cannot-claim (254).
    assert_eq!(c.check(&claim(0x81, NAME), 0.0, &ctx), Ok(()));
    assert_eq!(c.check(&claim(NULL_ADDRESS, NAME), 0.0, &ctx), Ok(()));
    let mut other = NAME;
    other[0] ^= 1;
    assert!(matches!(
        c.check(&claim(SA, other), 0.0, &ctx),
        Err(TxViolation::NetworkManagement {
            pgn: PGN_ADDRESS_CLAIMED,
            ..
        })
    ));
    let request = |sa: u8, pgn: u32| {
        Request {
            requested_pgn: Sig::Value(f64::from(pgn)),
        }
        .to_frame(sa, GLOBAL)
        .unwrap()
    };
    assert_eq!(
        c.check(&request(NULL_ADDRESS, PGN_ADDRESS_CLAIMED), 0.0, &ctx),
        Ok(())
    );
    assert!(c.check(&request(NULL_ADDRESS, 0xFEEE), 0.0, &ctx).is_err());
    assert!(
        c.check(&request(0x05, PGN_ADDRESS_CLAIMED), 0.0, &ctx)
            .is_err()
    );
    let ack = |sa: u8, control: f64| {
        Acknowledgment {
            control_byte: Sig::Value(control),
            group_function_value: Sig::Value(255.0),
            address_acknowledged: Sig::Value(0.0),
            acknowledged_pgn: Sig::Value(65262.0),
        }
        .to_frame(sa, GLOBAL)
        .unwrap()
    };
    assert_eq!(c.check(&ack(SA, 1.0), 0.0, &ctx), Ok(()));
    assert!(matches!(
        c.check(&ack(SA, 0.0), 0.0, &ctx),
        Err(TxViolation::NetworkManagement { .. })
    ));
    assert!(c.check(&ack(0x81, 1.0), 0.0, &ctx).is_err());
}

#[test]
fn fields_that_are_neither_command_nor_release_fail() {
    let torque = tsc1_checksum::sealed_frame(
        &tsc1_msg(Tsc1::OVERRIDE_CTRL_MODE_TORQUE_CONTROL, Sig::Value(1500.0)),
        SA,
        0x00,
        0,
    )
    .unwrap();
    let no_speed = tsc1_checksum::sealed_frame(
        &tsc1_msg(Tsc1::OVERRIDE_CTRL_MODE_SPEED_CONTROL, Sig::NotAvailable),
        SA,
        0x00,
        0,
    )
    .unwrap();
    let status_error = agsc_msg(0.0, Agsc::CURVATURE_CMD_STATUS_ERROR);
    for (f, signal) in [
        (torque, "OverrideCtrlMode"),
        (no_speed, "ReqSpeed"),
        (status_error, "CurvatureCmdStatus"),
    ] {
        assert!(
            matches!(direct().check(&f, 0.0, &engaged()), Err(TxViolation::Field { signal: s, .. }) if s == signal),
            "{signal}"
        );
    }
    let short = Frame::extended(tsc1(1500.0, 0).id(), &[0xFF; 7]).unwrap();
    assert!(matches!(
        direct().check(&short, 0.0, &engaged()),
        Err(TxViolation::Undecodable {
            message: "TSC1",
            ..
        })
    ));
}

#[test]
fn each_violation_names_its_check() {
    let v = TxViolation::CurvatureRate {
        from: 0.0,
        to: 0.1,
        dt_s: 0.1,
        limit_per_s: 0.5,
    };
    assert_eq!(v.check(), "curvature_rate");
    let text = crate::safety::gate::Reason::TxCheck(v).to_string();
    assert!(
        text.starts_with("transmit check curvature_rate: curvature 0.00000 -> 0.10000"),
        "{text}"
    );
}

fn any_context() -> impl Strategy<Value = TxContext> {
    (
        prop::option::of(0u64..4),
        prop::option::of(any::<u8>()),
        prop::option::of(-50.0f64..50.0),
        prop::option::of(-130i32..130),
    )
        .prop_map(|(e, address, speed_mps, current_gear)| TxContext {
            engaged: e.map_or(EngagedState::NotEngaged, |engagement| {
                EngagedState::Engaged { engagement }
            }),
            address,
            speed_mps,
            current_gear,
        })
}

proptest! {
    /// Random frames (half of them with a command or network-management identifier of ours)
    /// and random contexts never panic; what passes is network management or whitelisted.
    #[test]
    fn random_frames_never_panic(
        frames in prop::collection::vec(
            (any::<u32>(), any::<bool>(), prop::collection::vec(any::<u8>(), 0..=8), 0usize..14, -1.0f64..10.0),
            1..40
        ),
        ctx in any_context(),
        profile in prop::sample::select(CommandProfile::ALL.to_vec()),
    ) {
        let ours = [0x0C00_0080u32, 0x0C01_0380, 0x0CAD_1380, 0x0CFD_4380, 0x18EE_FF80, 0x18EA_FFFE, 0x18E8_FF80];
        let mut c = tx(profile);
        for (id, extended, data, pick, t) in frames {
            let id = ours.get(pick).copied().unwrap_or(id & 0x1FFF_FFFF);
            let f = if extended || pick < ours.len() {
                Frame::extended(id, &data)
            } else {
                Frame::standard(id & 0x7FF, &data)
            };
            let Ok(f) = f else { continue };
            if c.check(&f, t, &ctx).is_ok() {
                let pgn = dbc::j1939::pgn_of(f.id());
                let listed = ctx.address.is_some_and(|sa| {
                    profile.whitelist_ids(sa, &EcuAddresses::default()).as_slice().contains(&f.id())
                });
                prop_assert!(f.is_extended());
                prop_assert!(listed || [PGN_ADDRESS_CLAIMED, PGN_REQUEST, Acknowledgment::PGN].contains(&pgn));
            }
        }
    }

    /// No false alarm: whatever the controller wishes and the transmission reports, the
    /// gate's commands, encoded by either command profile at a jittering period, pass.
    #[test]
    fn the_gate_s_commands_always_pass(
        steps in prop::collection::vec(
            (
                prop::option::of((0.0f64..4000.0, -2i32..11, -1.0f64..1.0)),
                0.004f64..0.031,
                0i32..3,
                prop::option::weighted(0.02, any::<bool>()),
            ),
            1..400
        ),
        profile in prop::sample::select(CommandProfile::ALL.to_vec()),
    ) {
        let tab = table();
        let mut gate = SafetyGate::new(limits(), Vec::new());
        let mut emitter = CommandEmitter::new(profile);
        let mut c = tx(profile);
        let ecus = EcuAddresses::default();
        let (mut t, mut reported, mut last_gear) = (0.0, 0i32, 0i32);
        let mut last_cmd = Command::Silent;
        for (wish, dt, lag, toggle) in steps {
            t += dt;
            match toggle {
                Some(true) => { let _ = gate.request_engage(t, None); }
                Some(false) => gate.disengage(t, crate::safety::gate::Reason::StopCommand),
                None => {}
            }
            // The transmission reports the requested gear, the previous one or a bogus one.
            reported = match lag { 0 => last_gear, 1 => reported, _ => (reported + 3) % 9 };
            let wish = wish.map(|(rpm, gear, curvature_per_m)| Wish { rpm, gear, curvature_per_m });
            let cmd = gate.command(wish, dt, reported, 0.0);
            if let Command::Control { gear, .. } = cmd { last_gear = gear; }
            if std::mem::discriminant(&cmd) != std::mem::discriminant(&last_cmd) {
                emitter.all_due_at(t);
            }
            last_cmd = cmd;
            if cmd == Command::Silent { continue; }
            let ctx = TxContext {
                engaged: if gate.is_engaged() {
                    EngagedState::Engaged { engagement: gate.counts().engaged }
                } else {
                    EngagedState::NotEngaged
                },
                address: Some(SA),
                speed_mps: Some(0.0),
                current_gear: Some(reported),
            };
            for f in emitter.frames(cmd, t, SA, &ecus, &tab) {
                let f = f.unwrap();
                prop_assert_eq!(c.check(&f, t, &ctx), Ok(()), "{:?} at {}", cmd, t);
            }
        }
    }
}
