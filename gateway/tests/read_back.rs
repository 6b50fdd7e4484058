//! Through the `Slave` on the embedded bus (issue 16): an operator override disengages at once,
//! engaging is refused while it lasts, and only a new master command after it cleared engages
//! again (rising edge); the configurable operator-present input; echo confirmation of every
//! command on the bus.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{Rig, RigOptions};
use gateway::config::GatewayConfig;
use gateway::safety::gate::{GateState, Reason};
use gateway::safety::operator_override::{OperatorConfig, OperatorPresentInput};
use plant_vcan::FaultConfig;

fn texts(rig: &Rig) -> Vec<String> {
    rig.slave
        .gate()
        .transitions()
        .iter()
        .map(|(_, t)| t.clone())
        .collect()
}

#[test]
fn override_disengages_at_once_and_only_a_new_command_after_it_cleared_engages() {
    let opts = RigOptions {
        faults: FaultConfig {
            operator_grabs_at_s: Some(3.0),
            operator_releases_at_s: Some(4.0),
            ..FaultConfig::default()
        },
        ..RigOptions::default()
    };
    let mut rig = Rig::engaged_follow(opts);
    rig.run_until(3.0);
    assert!(rig.slave.gate().is_engaged());
    rig.run_until(3.11);
    assert!(
        matches!(
            rig.slave.gate_state(),
            GateState::Disengaged(Reason::OperatorOverride(_))
        ),
        "{:?}",
        rig.slave.gate_state()
    );
    // A command while the operator holds the wheel is refused, and does not latch.
    rig.run_until(3.5);
    rig.follow().unwrap();
    assert!(!rig.slave.gate().is_engaged());
    rig.run_until(4.5);
    assert!(
        !rig.slave.gate().is_engaged(),
        "engaged without a new command"
    );
    // Cleared at 4.0 (AGMI clear from the next frame on): a new command engages.
    rig.follow().unwrap();
    assert!(rig.slave.gate().is_engaged(), "{:?}", texts(&rig));
    rig.run_until(6.0);
    assert!(rig.slave.gate().is_engaged());
    let t = texts(&rig);
    assert!(
        t.iter().any(
            |x| x == "disengaged: operator override: operator steering input active (SPN 5241)"
        ),
        "{t:?}"
    );
    assert!(
        t.iter()
            .any(|x| x.starts_with("engage refused: operator override")),
        "{t:?}"
    );
    assert_eq!(rig.slave.gate().counts().engaged, 2);
}

#[test]
fn the_operator_present_input_when_configured_refuses_to_engage_without_it() {
    // The plant's AGMI reports the remote engage switch as not available.
    let cfg = GatewayConfig {
        operator: OperatorConfig {
            operator_present: OperatorPresentInput::RemoteEngageSwitch,
        },
        ..GatewayConfig::default()
    };
    let mut rig = Rig::new(RigOptions {
        cfg,
        ..RigOptions::default()
    });
    rig.run_until(1.0);
    rig.follow().unwrap();
    assert!(!rig.slave.gate().is_engaged());
    let t = texts(&rig);
    assert!(
        t.iter().any(|x| x
            == "engage refused: operator override: operator-present input (remote engage switch, SPN 9726) not available"),
        "{t:?}"
    );
}

#[test]
fn every_command_on_the_bus_comes_back_as_its_echo() {
    let mut rig = Rig::engaged_follow(RigOptions::default());
    rig.run_until(5.0);
    assert!(rig.slave.gate().is_engaged());
    let c = rig.slave.confirmation().counts();
    assert_eq!(c.lost_commands, 0);
    assert_eq!(c.lost_other, 0);
    // Everything sent up to the last period is confirmed (the rest is in flight).
    assert!(c.confirmed + 10 >= c.sent && c.confirmed > 400, "{c:?}");
    let l = rig.slave.confirmation().latency();
    // Lockstep: the echo arrives within the same simulated step.
    assert_eq!(l.max_s, 0.0);
}
