//! Fuzzing the gateway's frame intake (issue 7): sequences of arbitrary frames (random
//! identifiers, our feedback PGNs from the right and from random source addresses, random
//! lengths and data, address claims and requests, spoofed commands) fed to `Slave::on_frame`
//! between control periods of an engaged FOLLOW. Properties: no panic, every command frame on
//! the bus within the gate's limits and from the address the slave claimed, stored state
//! bounded.
//!
//! Case count: `FUZZ_CASES` (default 64); a long run:
//! `FUZZ_CASES=20000 cargo test --release -p gateway --test fuzz_intake`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{Rig, RigOptions, XorShift, check_limits, fuzz_cases};
use dbc::Frame;
use dbc::j1939::{GLOBAL, PGN_ADDRESS_CLAIMED, PGN_REQUEST};
use dbc::messages::{Agsc, Tc1, Tsc1};
use gateway::config::EcuAddresses;
use gateway::feedback::FeedbackKind;
use proptest::prelude::*;

/// One fuzz frame, before it is made concrete.
#[derive(Debug, Clone)]
struct Raw {
    kind: u8,
    sa_sel: u8,
    sa: u8,
    id: u32,
    data: Vec<u8>,
    standard: bool,
}

fn pdu_id(pgn: u32, sa: u8, priority: u32) -> u32 {
    // PDU1 PGNs (PF < 240) carry the destination in PS; use global.
    let pgn = if (pgn >> 8) & 0xFF < 240 {
        (pgn & 0x3FF00) | u32::from(GLOBAL)
    } else {
        pgn
    };
    (priority << 26) | (pgn << 8) | u32::from(sa)
}

fn concrete(r: &Raw, ecus: &EcuAddresses) -> Frame {
    let kinds = FeedbackKind::ALL;
    let feedback = |k: FeedbackKind| {
        let sa = if r.sa_sel < 200 {
            k.expected_source(ecus)
        } else {
            r.sa
        };
        pdu_id(k.def().pgn, sa, 6)
    };
    let id = match r.kind % 12 {
        0..=5 => feedback(kinds[usize::from(r.kind) % kinds.len()]),
        6 => feedback(kinds[usize::from(r.sa) % kinds.len()]),
        7 => pdu_id(PGN_ADDRESS_CLAIMED, r.sa, 6),
        8 => pdu_id(PGN_REQUEST, r.sa, 6),
        9 => {
            let pgn = [Tsc1::PGN, Tc1::PGN, Agsc::PGN][usize::from(r.sa_sel) % 3];
            pdu_id(pgn, r.sa, 3)
        }
        _ => r.id & 0x1FFF_FFFF,
    };
    if r.standard && r.kind % 12 >= 10 {
        Frame::standard(r.id & 0x7FF, &r.data).unwrap()
    } else {
        Frame::extended(id, &r.data).unwrap()
    }
}

fn raw() -> impl Strategy<Value = Raw> {
    (
        any::<u8>(),
        any::<u8>(),
        any::<u8>(),
        any::<u32>(),
        prop::collection::vec(any::<u8>(), 0..=8),
        any::<bool>(),
    )
        .prop_map(|(kind, sa_sel, sa, id, data, standard)| Raw {
            kind,
            sa_sel,
            sa,
            id,
            data,
            standard,
        })
}

fn run_case(frames: &[(u8, Raw)], reengage_at: u8) {
    let opts = RigOptions::default();
    let rate = opts.cfg.safety.curvature_rate_per_m_s;
    let ecus = opts.cfg.ecus;
    let mut rig = Rig::engaged_follow(opts);
    let mut i = 0;
    for step in 0u8..100 {
        while i < frames.len() && frames[i].0 % 100 <= step {
            let f = concrete(&frames[i].1, &ecus);
            rig.inject(f);
            i += 1;
        }
        if step == reengage_at {
            rig.follow();
        }
        rig.run_step();
    }
    check_limits(&rig, rate).unwrap();
    assert!(rig.slave.gate().transitions().len() <= 256);
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: fuzz_cases(64),
        max_shrink_iters: 2000,
        ..ProptestConfig::default()
    })]

    /// Arbitrary frames between the control periods of an engaged FOLLOW.
    #[test]
    fn arbitrary_frames_never_break_the_limits(
        frames in prop::collection::vec((any::<u8>(), raw()), 0..200),
        reengage_at in any::<u8>(),
    ) {
        let mut frames = frames;
        frames.sort_by_key(|(s, _)| s % 100);
        run_case(&frames, reengage_at % 128);
    }
}

/// 100 000 seeded arbitrary frames (50 per control period, re-engaging every 2 s): no panic,
/// limits hold, and everything the slave and the gate store stays bounded.
#[test]
fn hundred_thousand_frames_memory_bounded() {
    let opts = RigOptions::default();
    let rate = opts.cfg.safety.curvature_rate_per_m_s;
    let ecus = opts.cfg.ecus;
    let mut rig = Rig::engaged_follow(opts);
    let mut rng = XorShift(0x9E37_79B9_7F4A_7C15);
    let total = u64::from(fuzz_cases(100_000).max(100_000));
    let mut sent = 0u64;
    let mut step = 0u64;
    let before = rig.slave.counts().frames_in;
    while sent < total {
        for _ in 0..50 {
            let r = Raw {
                kind: rng.below(256) as u8,
                sa_sel: rng.below(256) as u8,
                sa: rng.below(256) as u8,
                id: rng.next_u64() as u32,
                data: (0..rng.below(9)).map(|_| rng.below(256) as u8).collect(),
                standard: rng.below(2) == 0,
            };
            rig.inject(concrete(&r, &ecus));
            sent += 1;
        }
        if step.is_multiple_of(200) {
            rig.follow();
        }
        rig.run_step();
        step += 1;
        if step.is_multiple_of(500) {
            check_limits(&rig, rate).unwrap();
            rig.clear_capture(); // the rig's own capture, not the slave's memory
        }
    }
    check_limits(&rig, rate).unwrap();
    let c = rig.slave.counts();
    assert!(c.frames_in - before >= total);
    assert!(rig.slave.gate().transitions().len() <= 256);
    assert!(rig.plant.log().len() <= 256);
    let fb = rig.slave.feedback();
    assert!(fb.malformed + fb.wrong_source + fb.applied > 0);
    eprintln!(
        "fuzz_intake: {total} frames in {step} control periods; feedback applied {} malformed {} \
         wrong source {} gnss jumps {}; gate {:?}",
        fb.applied,
        fb.malformed,
        fb.wrong_source,
        fb.gnss_jumps,
        rig.slave.gate().counts()
    );
}

/// Right-source feedback with fuzzed payloads (mostly the right length, some not), fuzzed
/// non-feedback traffic and spoofed commands from other addresses, a rare wrong-source frame,
/// a fresh master and a FOLLOW command every 0.25 s: the gateway stays engaged most of the
/// time, so the limits are checked on commanding frames, not only on release frames.
/// Returns (commanding TSC1, all TSC1, commanding AGSC) over `periods` control periods.
///
/// The read-back checks (#16) are off here and AGMI keeps the plant's own payloads: random
/// actuator feedback is rightly implausible and random AGMI operator fields rightly an
/// override, either of which keeps the gate released (their own tests pin them); this harness
/// is about the limits on commanding frames under hostile feedback.
fn engaged_fuzz(seed: u64, periods: u64) -> (u64, u64, u64) {
    let mut opts = RigOptions::default();
    opts.cfg.plausibility.enabled = false;
    let rate = opts.cfg.safety.curvature_rate_per_m_s;
    let ecus = opts.cfg.ecus;
    let mut rig = Rig::engaged_follow(opts);
    let mut rng = XorShift(seed);
    let (mut tsc1_ctl, mut tsc1_all, mut agsc_ctl) = (0u64, 0u64, 0u64);
    let mut count = |rig: &Rig| {
        for s in rig.slave_frames() {
            match dbc::j1939::pgn_of(s.frame.id()) {
                Tsc1::PGN => {
                    tsc1_all += 1;
                    tsc1_ctl += u64::from(common::tsc1_controls(&s.frame));
                }
                Agsc::PGN => agsc_ctl += u64::from(!common::is_safe(&s.frame)),
                _ => {}
            }
        }
    };
    for step in 0..periods {
        for _ in 0..rng.below(4) {
            let pick = rng.below(1000);
            let frame = if pick < 700 {
                // Right source, right PGN, random payload of the right length (AGMI: see above).
                let k = loop {
                    let k = FeedbackKind::ALL[rng.below(8) as usize];
                    if k != FeedbackKind::Steering {
                        break k;
                    }
                };
                let data: Vec<u8> = (0..k.def().len).map(|_| rng.below(256) as u8).collect();
                Frame::extended(pdu_id(k.def().pgn, k.expected_source(&ecus), 6), &data).unwrap()
            } else if pick < 800 {
                // Right source, wrong length.
                let k = FeedbackKind::ALL[rng.below(8) as usize];
                let len = (k.def().len + 1 + rng.below(7) as usize) % 9;
                let data: Vec<u8> = (0..len).map(|_| rng.below(256) as u8).collect();
                Frame::extended(pdu_id(k.def().pgn, k.expected_source(&ecus), 6), &data).unwrap()
            } else if pick < 900 {
                // Spoofed commands from another address.
                let pgn = [Tsc1::PGN, Tc1::PGN, Agsc::PGN][rng.below(3) as usize];
                let data: Vec<u8> = (0..8).map(|_| rng.below(256) as u8).collect();
                Frame::extended(pdu_id(pgn, 0x20 + rng.below(0x40) as u8, 3), &data).unwrap()
            } else if pick < 998 {
                // Anything else that is not feedback, not a claim.
                let id = loop {
                    let id = (rng.next_u64() as u32) & 0x1FFF_FFFF;
                    let pgn = dbc::j1939::pgn_of(id);
                    if FeedbackKind::of_pgn(pgn).is_none() && pgn != PGN_ADDRESS_CLAIMED {
                        break id;
                    }
                };
                let data: Vec<u8> = (0..rng.below(9)).map(|_| rng.below(256) as u8).collect();
                Frame::extended(id, &data).unwrap()
            } else {
                // Rarely: feedback from a wrong source (disengages until the next command).
                let k = FeedbackKind::ALL[rng.below(8) as usize];
                let data: Vec<u8> = (0..k.def().len).map(|_| rng.below(256) as u8).collect();
                Frame::extended(pdu_id(k.def().pgn, 0x40, 6), &data).unwrap()
            };
            rig.inject(frame);
        }
        if step.is_multiple_of(25) {
            rig.follow();
        }
        rig.run_step();
        if step.is_multiple_of(500) {
            check_limits(&rig, rate).unwrap();
            count(&rig);
            rig.clear_capture();
        }
    }
    check_limits(&rig, rate).unwrap();
    count(&rig);
    (tsc1_ctl, tsc1_all, agsc_ctl)
}

/// Minimum share of the TSC1 frames that command (speed control) in the engaged fuzz run.
const MIN_COMMANDING_SHARE: f64 = 0.5;

#[test]
fn engaged_fuzzing_checks_thousands_of_commanding_frames() {
    let periods = u64::from(fuzz_cases(20_000).max(20_000));
    let (ctl, all, agsc) = engaged_fuzz(0x5DEE_CE66_D1CE_4E5B, periods);
    eprintln!(
        "engaged fuzz: {periods} control periods, {ctl} of {all} TSC1 commanding ({:.1} %), \
         {agsc} AGSC intended to steer, all within the limits",
        100.0 * ctl as f64 / all as f64
    );
    assert!(all >= periods - 1, "{all} TSC1 in {periods} periods");
    assert!(
        ctl as f64 >= MIN_COMMANDING_SHARE * all as f64,
        "only {ctl} of {all} TSC1 frames commanded: the gate was released most of the time"
    );
    assert!(agsc as f64 >= MIN_COMMANDING_SHARE * periods as f64 / 10.0);
}
