//! `master --pose can:`'s decoding against the frames plant-vcan's GNSS ECU really sends
//! (PGNs 129025, 129026, 127250 from 0x1C), in simulated time: every fix matches the plant's
//! ground truth within the codec's resolution, and a GNSS ECU at another address is refused.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use dbc::profile::TractorProfile;
use fleet::pose::FixEvent;
use fleet::pose::n2k::{DEFAULT_GNSS_SOURCE, N2kPose};
use plant_vcan::{PlantConfig, PlantEcus};

const DT: f64 = 0.01;

fn plant(gnss: u8) -> PlantEcus {
    let cfg = PlantConfig {
        gnss,
        ..PlantConfig::default()
    };
    let mut p = PlantEcus::new(TractorProfile::default_profile().unwrap(), cfg).unwrap();
    p.set_pose(12.0, -7.0, 2.5).unwrap();
    // Moving, so that the course and speed over ground mean something.
    p.set_drive(1800.0, 3).unwrap();
    p
}

#[test]
fn fixes_from_plant_vcan_match_its_ground_truth() {
    assert_eq!(DEFAULT_GNSS_SOURCE, PlantConfig::default().gnss);
    let mut p = plant(DEFAULT_GNSS_SOURCE);
    let mut pose = N2kPose::new(DEFAULT_GNSS_SOURCE);
    let _ = p.start(0.0);
    let (mut fixes, mut worst_m, mut worst_deg, mut worst_v) = (0, 0.0f64, 0.0f64, 0.0f64);
    for k in 1..=300 {
        let t = f64::from(k) * DT;
        for f in p.step(t, DT).unwrap() {
            if let Ok(Some(FixEvent::Valid(fix))) = pose.on_frame(&f, t) {
                let s = p.state();
                let (x, y) = p.plane().from_wgs84(fix.lat_deg, fix.lon_deg);
                worst_m = worst_m.max((x - s.x).hypot(y - s.y));
                let d = (fix.heading_deg - s.heading.to_degrees()).rem_euclid(360.0);
                worst_deg = worst_deg.max(d.min(360.0 - d));
                // 129026 comes every 250 ms: its speed is up to that old.
                worst_v = worst_v.max((fix.speed_mps - s.speed_mps).abs());
                fixes += 1;
            }
        }
    }
    // 129025 at 10 Hz for 3 s, less the first ones before a heading and a speed came.
    assert!(fixes >= 20, "{fixes} fixes: {:?}", pose.counters());
    // 1e-7° of latitude is 1.1 cm; heading in 1e-4 rad.
    assert!(worst_m <= 0.02, "position {worst_m} m off");
    assert!(worst_deg <= 0.01, "heading {worst_deg}° off");
    assert!(worst_v <= 0.15, "speed {worst_v} m/s off");
    eprintln!(
        "{fixes} fixes; worst {worst_m:.4} m, {worst_deg:.4}°, {worst_v:.3} m/s; speed at the end {:.3} m/s",
        p.state().speed_mps
    );
    let c = pose.counters();
    assert_eq!((c.wrong_source, c.bad_frames, c.out_of_range), (0, 0, 0));
}

#[test]
fn a_gnss_ecu_at_another_address_is_refused() {
    let mut p = plant(0x2A);
    let mut pose = N2kPose::new(DEFAULT_GNSS_SOURCE);
    let _ = p.start(0.0);
    for k in 1..=100 {
        let t = f64::from(k) * DT;
        for f in p.step(t, DT).unwrap() {
            assert!(!matches!(pose.on_frame(&f, t), Ok(Some(_))));
        }
    }
    let c = pose.counters();
    assert_eq!(c.fixes, 0);
    assert!(c.wrong_source >= 10, "{c:?}");
}
