//! Closed-loop sanity checks against a tiny kinematic bicycle (test-only; the real 2-DOF plant
//! lives in plant-vcan). FOLLOW: master straight north at 1 m/s, statuses at 2 Hz with 0.1 s
//! latency through the predictor, slave starting 2 m right of its line, 5 deg off, 0.5 m/s.
//! GOTO: reaches its target; avoids a crossing master by slowing down or changing pathway.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

use super::*;
use crate::control::point_follower::target_point;

/// Kinematic bicycle with the COG b ahead of the rear axle, first-order speed and steering lags.
#[derive(Debug, Clone)]
struct Bicycle {
    pose: Pose,
    speed: f64,
    steer: f64,
    geometry: VehicleGeometry,
}

impl Bicycle {
    const SPEED_LAG_S: f64 = 0.5;
    const STEER_LAG_S: f64 = 0.1;

    fn yaw_rate(&self) -> f64 {
        let g = &self.geometry;
        let beta = (g.cog_to_rear_axle_m * self.steer.tan() / g.wheelbase_m).atan();
        self.speed * beta.cos() * self.steer.tan() / g.wheelbase_m
    }

    fn motion(&self) -> VehicleMotion {
        VehicleMotion {
            pose: self.pose,
            speed_mps: self.speed,
            yaw_rate_radps: self.yaw_rate(),
        }
    }

    fn advance(&mut self, steer_cmd: f64, speed_cmd: f64, dt: f64) {
        let g = self.geometry;
        self.steer += (g.clamp_steer(steer_cmd) - self.steer) * (dt / Self::STEER_LAG_S).min(1.0);
        self.speed += (speed_cmd.max(0.0) - self.speed) * (dt / Self::SPEED_LAG_S).min(1.0);
        let beta = (g.cog_to_rear_axle_m * self.steer.tan() / g.wheelbase_m).atan();
        let r = self.yaw_rate();
        // Eqs. 22-24.
        self.pose.x += dt * self.speed * (self.pose.heading + beta).sin();
        self.pose.y += dt * self.speed * (self.pose.heading + beta).cos();
        self.pose.heading = wrap_angle(self.pose.heading + dt * r);
    }
}

fn rms(v: &[f64]) -> f64 {
    #[allow(clippy::cast_precision_loss)]
    let n = v.len() as f64;
    (v.iter().map(|x| x * x).sum::<f64>() / n).sqrt()
}

/// Runs FOLLOW for `duration_s`; returns (|eps_c|, |eta|) at the end and the RMS over the last half.
fn run_follow(controller: &mut dyn FollowController, duration_s: f64) -> (f64, f64, f64, f64) {
    let dt = 0.05;
    let (d, gamma) = (2.0, FRAC_PI_4);
    let geometry = VehicleGeometry::default();
    let mut master = Pose::new(0.0, 0.0, 0.0);
    let v_m = 1.0;
    let t0 = target_point(&master, d, gamma);
    let mut slave = Bicycle {
        pose: Pose::new(t0.x + 2.0, t0.y, 5f64.to_radians()),
        speed: 0.5,
        steer: 0.0,
        geometry,
    };
    let mut predictor = MasterPredictor::default();
    let mut pending: Option<(MasterStatus, f64)> = None;
    let (mut lat, mut spc) = (Vec::new(), Vec::new());
    let mut last = (f64::NAN, f64::NAN);
    let steps = (duration_s / dt).round() as usize;
    for k in 0..steps {
        #[allow(clippy::cast_precision_loss)]
        let t = k as f64 * dt;
        // Master status every 0.5 s, delivered 0.1 s later.
        if k % 10 == 0 {
            pending = Some((
                MasterStatus {
                    stamp_t: t,
                    pose: master,
                    speed: v_m,
                },
                t + 0.1,
            ));
        }
        if let Some((s, t_rx)) = pending
            && t + 1e-9 >= t_rx
        {
            predictor.update(s, t).unwrap();
            pending = None;
        }
        if let Some(est) = predictor.predict(t, 0.1) {
            let input = FollowInput {
                slave: slave.motion(),
                master: VehicleMotion {
                    pose: est.pose,
                    speed_mps: est.speed,
                    yaw_rate_radps: est.yaw_rate,
                },
                d_m: d,
                gamma_rad: gamma,
                geometry,
            };
            let out = controller.try_step(&input, dt).unwrap();
            // Errors against the true master.
            let truth = point_follower::follow_errors(
                &slave.motion(),
                &VehicleMotion {
                    pose: master,
                    speed_mps: v_m,
                    yaw_rate_radps: 0.0,
                },
                d,
                gamma,
                geometry.cog_to_rear_axle_m,
                0.0,
            )
            .unwrap();
            if t > duration_s / 2.0 {
                lat.push(truth.eps_c);
                spc.push(truth.eta);
            }
            last = (truth.eps_c, truth.eta);
            slave.advance(out.steer_rad, out.speed_mps, dt);
        }
        master.y += v_m * dt;
    }
    (last.0.abs(), last.1.abs(), rms(&lat), rms(&spc))
}

#[test]
fn follow_sliding_mode_converges_from_2m_5deg() {
    let mut c = SlidingModeFollow::new(SlidingModeGains::default()).unwrap();
    let (lat, spc, lat_rms, spc_rms) = run_follow(&mut c, 60.0);
    println!("sliding mode: end {lat:.4} / {spc:.4} m, RMS(30-60 s) {lat_rms:.4} / {spc_rms:.4} m");
    assert!(
        lat < 0.05 && spc < 0.05,
        "sliding mode end errors {lat} m lateral, {spc} m spacing"
    );
    assert!(
        lat_rms < 0.05 && spc_rms < 0.05,
        "sliding mode RMS {lat_rms} m, {spc_rms} m"
    );
}

#[test]
fn follow_pd_converges_from_2m_5deg() {
    let mut c = PdFollow::new(PdFollowGains::default()).unwrap();
    let (lat, spc, lat_rms, spc_rms) = run_follow(&mut c, 60.0);
    println!("PD: end {lat:.4} / {spc:.4} m, RMS(30-60 s) {lat_rms:.4} / {spc_rms:.4} m");
    assert!(
        lat < 0.05 && spc < 0.05,
        "PD end errors {lat} m lateral, {spc} m spacing"
    );
    assert!(
        lat_rms < 0.05 && spc_rms < 0.05,
        "PD RMS {lat_rms} m, {spc_rms} m"
    );
}

/// Runs GOTO; returns (done, final distance to target, min distance to master, min speed).
fn run_goto(
    config: GotoConfig,
    target: Pose,
    master_start: Option<(Pose, f64)>,
) -> (bool, f64, f64, f64) {
    let dt = 0.05;
    let geometry = VehicleGeometry::default();
    let start = Pose::new(0.0, 0.0, 0.0);
    let mut goto = GotoController::to_target(start, target, config).unwrap();
    let mut slave = Bicycle {
        pose: start,
        speed: 0.0,
        steer: 0.0,
        geometry,
    };
    let mut master = master_start;
    let mut predictor = MasterPredictor::default();
    let (mut min_dist, mut min_speed) = (f64::INFINITY, f64::INFINITY);
    let mut done = false;
    for k in 0..6000 {
        #[allow(clippy::cast_precision_loss)]
        let t = k as f64 * dt;
        if let Some((m, v)) = master {
            if k % 10 == 0 {
                predictor
                    .update(
                        MasterStatus {
                            stamp_t: t,
                            pose: m,
                            speed: v,
                        },
                        t,
                    )
                    .unwrap();
            }
            min_dist = min_dist.min((m.position() - slave.pose.position()).norm());
        }
        let est = predictor.predict(t, 0.1);
        let out = goto
            .step(&slave.pose, slave.speed, est.as_ref(), t)
            .unwrap();
        if k > 40 && !out.done {
            min_speed = min_speed.min(out.speed_mps);
        }
        if out.done {
            done = true;
            break;
        }
        slave.advance(out.steer_rad, out.speed_mps, dt);
        if let Some((m, v)) = master.as_mut() {
            let p = m.position() + m.forward() * (*v * dt);
            m.x = p.x;
            m.y = p.y;
        }
    }
    (
        done,
        (target.position() - slave.pose.position()).norm(),
        min_dist,
        min_speed,
    )
}

#[test]
fn goto_reaches_a_curved_target() {
    let target = Pose::new(20.0, 40.0, FRAC_PI_2);
    let (done, dist, _, _) = run_goto(GotoConfig::default(), target, None);
    assert!(done, "GOTO did not finish");
    assert!(dist < 1.0, "GOTO stopped {dist} m from the target");
}

/// A master crossing from the west at 1 m/s that would meet the slave (1 m/s north) at (0, 40).
fn crossing_master() -> Option<(Pose, f64)> {
    Some((Pose::new(-40.0, 40.0, FRAC_PI_2), 1.0))
}

#[test]
fn goto_collides_without_avoidance() {
    let cfg = GotoConfig {
        avoidance: AvoidanceParams {
            slow_down_slope: 0.0,
            yield_clearance_m: 0.0,
            ..AvoidanceParams::default()
        },
        ..GotoConfig::default()
    };
    let (_, _, min_dist, _) = run_goto(cfg, Pose::new(0.0, 80.0, 0.0), crossing_master());
    println!("no avoidance: closest {min_dist:.2} m");
    assert!(
        min_dist < 3.0,
        "the scenario should collide without avoidance: {min_dist} m"
    );
}

#[test]
fn goto_slow_down_averts_the_crash() {
    let (done, dist, min_dist, min_speed) = run_goto(
        GotoConfig::default(),
        Pose::new(0.0, 80.0, 0.0),
        crossing_master(),
    );
    println!("slow down: closest {min_dist:.2} m, slowest {min_speed:.3} m/s");
    assert!(done && dist < 1.0);
    assert!(min_dist > 8.0, "closest approach {min_dist} m");
    assert!(
        min_speed < 0.5,
        "the slave should have slowed down, min {min_speed} m/s"
    );
}

#[test]
fn goto_change_pathway_averts_the_crash_and_returns() {
    let cfg = GotoConfig {
        operation: Operation::Transport,
        avoidance_mode: AvoidanceMode::ChangePathway,
        ..GotoConfig::default()
    };
    let (done, dist, min_dist, _) = run_goto(cfg, Pose::new(0.0, 80.0, 0.0), crossing_master());
    println!("change pathway: closest {min_dist:.2} m, end {dist:.2} m from target");
    assert!(done && dist < 1.0, "done {done}, {dist} m from the target");
    assert!(min_dist > 8.0, "closest approach {min_dist} m");
}
