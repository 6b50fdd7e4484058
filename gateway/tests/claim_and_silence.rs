//! Through the `Slave` on the embedded bus: J1939 address claim won, lost and contested against
//! a simulated ECU, cannot-claim, and "silent until engaged".
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{Rig, RigOptions, is_network_management, source};
use dbc::address_claim::{AddressClaimer, DYNAMIC_FIRST, DYNAMIC_LAST, Name};
use dbc::j1939::{NULL_ADDRESS, PGN_ADDRESS_CLAIMED, pgn_of};
use dbc::messages::{Agsc, Tc1, Tsc1};
use gateway::j1939::claim_log::ClaimEvent;
use gateway::safety::gate::{GateState, Reason};

/// The slave's NAME, read off its claim on the bus.
fn slave_name(opts: &RigOptions) -> Name {
    let mut rig = Rig::new(opts.clone());
    rig.run_step();
    let claim = rig
        .slave_frames()
        .find(|s| pgn_of(s.frame.id()) == PGN_ADDRESS_CLAIMED)
        .unwrap();
    Name::from_claim_frame(&claim.frame).unwrap().0
}

/// Master status and a FOLLOW command every 50 ms from the start: the slave must still say
/// nothing but network management until its claim stands and 250 ms more have passed.
fn run_with_commands(rig: &mut Rig, until: f64) {
    while rig.t() < until {
        if rig.step % 5 == 1 {
            rig.follow();
        }
        rig.run_step();
    }
}

fn assert_only_nm_until_claim_stands(rig: &Rig) -> f64 {
    let last_claim = rig
        .slave_frames()
        .filter(|s| pgn_of(s.frame.id()) == PGN_ADDRESS_CLAIMED)
        .map(|s| s.t)
        .fold(0.0, f64::max);
    let first_other = rig
        .slave_frames()
        .find(|s| !is_network_management(&s.frame))
        .map(|s| s.t);
    if let Some(t) = first_other {
        assert!(
            t >= last_claim + 0.25 - 1e-9,
            "a command at {t} within 250 ms of the claim at {last_claim}"
        );
    }
    last_claim
}

#[test]
fn address_claim_won_against_a_higher_name() {
    let opts = RigOptions::default();
    let ours = slave_name(&opts);
    let mut rig = Rig::new(opts);
    rig.aux_claimer = Some(AddressClaimer::new(Name::from_u64(ours.to_u64() + 1), 0x80).unwrap());
    run_with_commands(&mut rig, 2.0);
    assert_eq!(rig.slave.address(), Some(0x80));
    assert_only_nm_until_claim_stands(&rig);
    // The contender moved away; we command from 0x80.
    let contender = rig.aux_claimer.as_ref().unwrap().address();
    assert_ne!(contender, Some(0x80));
    assert!(rig.slave.gate().is_engaged());
    let cmds: Vec<_> = rig
        .slave_frames()
        .filter(|s| !is_network_management(&s.frame))
        .collect();
    assert!(!cmds.is_empty());
    assert!(cmds.iter().all(|s| source(&s.frame) == 0x80));
    assert_eq!(rig.slave.gate().counts().blocked, 0);
    // Before the claim stood, the FOLLOW commands were refused for want of an address.
    assert!(rig.slave.gate().counts().refused > 0);
    assert!(
        rig.slave.gate().transitions()[0]
            .1
            .contains("J1939 address claim does not stand")
    );
}

#[test]
fn address_claim_lost_to_a_lower_name_moves_to_a_dynamic_address() {
    let opts = RigOptions::default();
    let ours = slave_name(&opts);
    let mut rig = Rig::new(opts);
    rig.aux_claimer = Some(AddressClaimer::new(Name::from_u64(ours.to_u64() - 1), 0x80).unwrap());
    run_with_commands(&mut rig, 2.0);
    let sa = rig.slave.address().unwrap();
    assert!(
        (DYNAMIC_FIRST..=DYNAMIC_LAST).contains(&sa) && sa != 0x80,
        "0x{sa:02X}"
    );
    assert_eq!(rig.aux_claimer.as_ref().unwrap().address(), Some(0x80));
    assert_only_nm_until_claim_stands(&rig);
    // The whitelist followed: every command comes from the new address, none was blocked.
    let cmds: Vec<_> = rig
        .slave_frames()
        .filter(|s| !is_network_management(&s.frame))
        .collect();
    assert!(!cmds.is_empty());
    assert!(cmds.iter().all(|s| source(&s.frame) == sa));
    assert!(rig.slave.gate().is_engaged());
    assert_eq!(rig.slave.gate().counts().blocked, 0);
    // The operator is told (info level): claiming 0x80, lost it to the lower NAME, the new
    // address, and that the claim of it stands.
    let events = rig.slave.claim_events();
    assert_eq!(events[0], ClaimEvent::Claiming { address: 0x80 });
    assert!(
        events.contains(&ClaimEvent::Moved {
            from: 0x80,
            to: sa,
            winner: Some(Name::from_u64(ours.to_u64() - 1))
        }),
        "{events:?}"
    );
    assert_eq!(events.last(), Some(&ClaimEvent::Claimed { address: sa }));
    assert!(events.iter().all(|e| e.level() == tracing::Level::INFO));
}

#[test]
fn address_claim_contested_while_engaged() {
    let opts = RigOptions::default();
    let ours = slave_name(&opts);
    // A higher NAME contests: we defend and stay engaged, commands keep flowing from 0x80.
    let mut rig = Rig::engaged_follow(opts.clone());
    rig.run_until(2.0);
    rig.start_aux(AddressClaimer::new(Name::from_u64(ours.to_u64() + 1), 0x80).unwrap());
    rig.run_until(3.0);
    assert_eq!(rig.slave.address(), Some(0x80));
    assert!(rig.slave.gate().is_engaged());
    let defended = rig
        .slave_frames()
        .filter(|s| s.t >= 2.0 && pgn_of(s.frame.id()) == PGN_ADDRESS_CLAIMED)
        .count();
    assert!(defended >= 1);
    assert!(rig.commands_after(Tsc1::PGN, 2.5).len() >= 40);

    // A lower NAME contests: we give 0x80 up at once, send nothing but claims until the new
    // one stands, then only the release, from the new address; a new command re-engages.
    let mut rig = Rig::engaged_follow(opts);
    rig.run_until(2.0);
    rig.start_aux(AddressClaimer::new(Name::from_u64(ours.to_u64() - 1), 0x80).unwrap());
    rig.run_until(3.0);
    let sa = rig.slave.address().unwrap();
    assert!((DYNAMIC_FIRST..=DYNAMIC_LAST).contains(&sa) && sa != 0x80);
    assert_eq!(
        rig.slave.gate_state(),
        &GateState::Disengaged(Reason::NoAddress)
    );
    let after: Vec<_> = rig.slave_frames().filter(|s| s.t >= 2.0).collect();
    let claim_t = after
        .iter()
        .find(|s| pgn_of(s.frame.id()) == PGN_ADDRESS_CLAIMED && source(&s.frame) == sa)
        .unwrap()
        .t;
    for s in &after {
        if !is_network_management(&s.frame) {
            assert!(
                s.t >= claim_t + 0.25 - 1e-9,
                "command at {} during the claim",
                s.t
            );
            assert_eq!(source(&s.frame), sa);
            assert!(common::is_safe(&s.frame));
        }
    }
    rig.follow();
    assert!(rig.slave.gate().is_engaged());
    rig.run_until(3.5);
    let tsc1 = rig.commands_after(Tsc1::PGN, 3.0);
    assert!(tsc1.iter().all(|s| source(&s.frame) == sa));
    assert!(tsc1.iter().any(|s| common::tsc1_controls(&s.frame)));
    assert_eq!(rig.slave.gate().counts().blocked, 0);
}

#[test]
fn not_arbitrary_capable_sends_cannot_claim_and_stays_silent() {
    let mut opts = RigOptions::default();
    opts.cfg.identity.arbitrary_address_capable = false;
    let mut rig = Rig::new(opts);
    rig.aux_claimer = Some(AddressClaimer::new(Name::from_u64(1), 0x80).unwrap());
    run_with_commands(&mut rig, 3.0);
    assert_eq!(rig.slave.address(), None);
    let cannot = rig
        .slave_frames()
        .filter(|s| pgn_of(s.frame.id()) == PGN_ADDRESS_CLAIMED && source(&s.frame) == NULL_ADDRESS)
        .count();
    assert!(cannot >= 1, "no cannot-claim sent");
    // Logged once, as an error.
    let errors: Vec<_> = rig
        .slave
        .claim_events()
        .iter()
        .filter(|e| e.level() == tracing::Level::ERROR)
        .collect();
    assert_eq!(
        errors,
        [&ClaimEvent::CannotClaim {
            lost: Some(0x80),
            winner: Some(Name::from_u64(1))
        }]
    );
    assert!(rig.slave_frames().all(|s| is_network_management(&s.frame)));
    assert_eq!(rig.slave.gate_state(), &GateState::Silent);
    assert!(rig.slave.gate().counts().refused >= 50);
}

#[test]
fn silent_until_engaged_for_five_seconds() {
    let mut rig = Rig::new(RigOptions::default());
    rig.run_until(5.0);
    // The master's status is fresh all along ...
    assert!(rig.master.as_ref().unwrap().last_sent.unwrap() > 4.8);
    assert_eq!(rig.slave.link_counts().accepted, 50);
    // ... yet no command frame: only the address claim.
    for pgn in [Tsc1::PGN, Tc1::PGN, Agsc::PGN] {
        assert_eq!(rig.commands_after(pgn, 0.0).len(), 0);
    }
    assert!(rig.slave_frames().all(|s| is_network_management(&s.frame)));
    assert_eq!(rig.slave.gate_state(), &GateState::Silent);
}
