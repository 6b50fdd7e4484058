//! Cost of one model step: the bare 2-DOF vehicle model and the whole tractor at 100 Hz.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use dbc::profile::TractorProfile;
use plant_vcan::tractor::{PlantCommands, Tractor};
use plant_vcan::vehicle::VehicleModel;

fn bench_model(c: &mut Criterion) {
    let Ok(profile) = TractorProfile::default_profile() else {
        return;
    };
    let mut vehicle = VehicleModel::new(profile.vehicle);
    c.bench_function("vehicle_step_1p2mps_10ms", |b| {
        b.iter(|| vehicle.step(black_box(0.1), black_box(1.2), black_box(0.01)))
    });
    let mut tractor = Tractor::new(profile);
    let cmds = PlantCommands {
        engine_rpm: Some(2000.0),
        gear: Some(4),
        curvature_per_m: Some(0.05),
    };
    c.bench_function("tractor_step_10ms", |b| {
        b.iter(|| tractor.step(black_box(&cmds), black_box(0.01)))
    });
}

criterion_group!(benches, bench_model);
criterion_main!(benches);
