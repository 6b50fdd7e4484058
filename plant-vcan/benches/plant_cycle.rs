//! Cost of one plant cycle at 100 Hz: decode the commands of one 10 ms period (a TSC1 every
//! period, a TC1 every fifth, a guidance command every tenth), step the tractor and encode the
//! feedback due (EEC1 every other period, the 10 Hz and 4 Hz frames in their periods).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use dbc::messages::{Agsc, Tc1, Tsc1};
use dbc::profile::TractorProfile;
use dbc::{Frame, Sig, tsc1_checksum};
use plant_vcan::{PlantConfig, PlantEcus};

const DT: f64 = 0.01;

fn commands(k: u32) -> Vec<Frame> {
    let tsc1 = Tsc1 {
        override_ctrl_mode: Tsc1::OVERRIDE_CTRL_MODE_SPEED_CONTROL,
        req_speed_ctrl_cond: Sig::NotAvailable,
        override_ctrl_mode_priority: Tsc1::OVERRIDE_CTRL_MODE_PRIORITY_HIGH,
        req_speed: Sig::Value(1800.0),
        req_torque: Sig::NotAvailable,
        transmission_rate: Sig::NotAvailable,
        control_purpose: Sig::NotAvailable,
        msg_counter: Sig::Value(0.0),
        msg_checksum: Sig::Value(0.0),
    };
    let mut out = vec![tsc1_checksum::sealed_frame(&tsc1, 0x80, 0x00, (k % 8) as u8).unwrap()];
    if k.is_multiple_of(5) {
        let tc1 = Tc1 {
            gear_shift_inhibit_req: Sig::NotAvailable,
            torq_conv_lockup_disable_req: Sig::NotAvailable,
            disengage_driveline_req: Tc1::DISENGAGE_DRIVELINE_REQ_ALLOW_ENGAGE,
            reverse_gear_shift_inhibit_req: Sig::NotAvailable,
            req_percent_clutch_slip: Sig::NotAvailable,
            req_gear: Sig::Value(4.0),
        };
        out.push(tc1.to_frame(0x80, 0x03).unwrap());
    }
    if k.is_multiple_of(10) {
        let agsc = Agsc {
            commanded_curvature: Sig::Value(20.0),
            curvature_cmd_status: Agsc::CURVATURE_CMD_STATUS_INTENDED_TO_STEER,
        };
        out.push(agsc.to_frame(0x80, 0x13).unwrap());
    }
    out
}

fn bench_cycle(c: &mut Criterion) {
    let profile = TractorProfile::default_profile().unwrap();
    let mut plant = PlantEcus::new(profile, PlantConfig::default()).unwrap();
    plant.start(0.0);
    // A 40-period command pattern (counter, TC1 and guidance periods all repeat), encoded
    // beforehand: that is the gateway's work, not the plant's.
    let pattern: Vec<Vec<Frame>> = (0..40).map(commands).collect();
    let mut k: u32 = 0;
    // Past the address claims so feedback is really encoded.
    for _ in 0..100 {
        k += 1;
        for f in &pattern[(k % 40) as usize] {
            plant.on_frame(f, f64::from(k) * DT);
        }
        plant.step(f64::from(k) * DT, DT).unwrap();
    }
    c.bench_function("plant_cycle_10ms", |b| {
        b.iter(|| {
            k += 1;
            let t = f64::from(k) * DT;
            for f in &pattern[(k % 40) as usize] {
                black_box(plant.on_frame(black_box(f), t));
            }
            black_box(plant.step(t, DT).unwrap())
        })
    });
}

criterion_group!(benches, bench_cycle);
criterion_main!(benches);
