//! A fleet's processes on vcan (issue 13): per slave a plant-vcan and a gateway on its own bus,
//! the gateways' state broadcasts going to fleet-sim's relay address.

use crate::{Proc, bin, can_receivers, free_udp_port, law_arg, udp_bound, wait_until};
use gateway::config::FollowLaw;
use std::path::Path;
use std::time::Duration;
use tools::fleet_runner::LaneSetup;
use tools::processes::plant_args;

/// The lanes' processes, in the scenario's slave order.
#[derive(Debug)]
pub struct FleetLanes {
    /// plant-vcan per slave.
    pub plants: Vec<Proc>,
    /// gateway per slave.
    pub gateways: Vec<Proc>,
    /// fleet-sim's `--lane IFACE=ADDR` arguments.
    pub lane_args: Vec<String>,
    /// fleet-sim's UDP port (`--bind`; the gateways' `--fleet-addr`).
    pub relay: u16,
}

fn wait_receivers(iface: &str, n: usize, what: &str) {
    wait_until(
        &format!("{what} to open {iface}"),
        Duration::from_secs(20),
        || can_receivers(iface) >= n,
    );
}

/// Start every lane of `setups` on `ifaces` with `clock` (lockstep: trace files
/// `<id>-gateway.csv`; both: plant truth `<id>-plant.csv`), each process open on its bus and
/// UDP port before this returns.
#[allow(clippy::too_many_arguments)]
pub fn start_fleet_lanes(
    dir: &Path,
    setups: &[LaneSetup],
    ifaces: &[&str],
    clock: &str,
    key: &Path,
    law: FollowLaw,
    extra_plant: &[String],
    extra_gateway: &[String],
) -> FleetLanes {
    for i in ifaces {
        assert!(
            Path::new("/sys/class/net").join(i).exists(),
            "{i} does not exist: the fleet tests need vcan0..vcan3 (tools/vcan-run creates them)"
        );
    }
    assert_eq!(setups.len(), ifaces.len(), "one bus per slave");
    let relay = free_udp_port();
    let mut lanes = FleetLanes {
        plants: Vec::new(),
        gateways: Vec::new(),
        lane_args: Vec::new(),
        relay,
    };
    for (ls, iface) in setups.iter().zip(ifaces) {
        let id = ls.id.as_str();
        let cfg = dir.join(format!("{id}.toml"));
        std::fs::write(&cfg, toml::to_string(&ls.config).expect("config TOML"))
            .expect("write config");
        let base = can_receivers(iface);
        let mut pargs = plant_args(
            &ls.scenario,
            iface,
            clock,
            &dir.join(format!("{id}-plant.csv")),
        );
        pargs.extend_from_slice(extra_plant);
        lanes.plants.push(Proc::spawn(
            &format!("plant-{id}"),
            dir,
            &bin("plant-vcan"),
            &pargs,
        ));
        wait_receivers(iface, base + 1, &format!("plant-vcan of {id}"));
        let port = free_udp_port();
        let mut gargs: Vec<String> = vec![
            "--iface".into(),
            (*iface).into(),
            format!("--listen=127.0.0.1:{port}"),
            "--key".into(),
            key.display().to_string(),
            "--clock".into(),
            clock.into(),
            "--controller".into(),
            law_arg(law).into(),
            "--config".into(),
            cfg.display().to_string(),
            format!("--period={}", ls.scenario.dt_s),
            format!("--fleet-addr=127.0.0.1:{relay}"),
        ];
        if clock == "lockstep" {
            gargs.push("--trace".into());
            gargs.push(dir.join(format!("{id}-gateway.csv")).display().to_string());
        }
        gargs.extend_from_slice(extra_gateway);
        lanes.gateways.push(Proc::spawn(
            &format!("gateway-{id}"),
            dir,
            &bin("gateway"),
            &gargs,
        ));
        wait_receivers(iface, base + 2, &format!("the gateway of {id}"));
        wait_until(
            &format!("the UDP socket of {id}'s gateway"),
            Duration::from_secs(20),
            || udp_bound(port),
        );
        lanes
            .lane_args
            .push(format!("--lane={iface}=127.0.0.1:{port}"));
    }
    lanes
}
