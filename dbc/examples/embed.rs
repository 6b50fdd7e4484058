//! `dbc` embedded in another program, without socketcan (builds on any platform):
//! `cargo run -p dbc --no-default-features --example embed`. Claim an address (J1939-81),
//! command the steering (AGSC), read the engine (EEC1). Any bus will do: here the in-process
//! one; `dbc::Frame` is an `embedded_can::Frame` for a microcontroller's CAN driver.
use dbc::address_claim::{AddressClaimer, Name};
use dbc::bus::Bus;
use dbc::embedded_bus::EmbeddedBus;
use dbc::{Agsc, Eec1, Sig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let bus = EmbeddedBus::new();
    let (mut us, mut engine) = (bus.endpoint(), bus.endpoint());
    // NAME: arbitrary-address capable, industry group 2 (agricultural), identity number 42.
    let mut claimer = AddressClaimer::new(Name::from_u64(0xA000_0000_0000_002A), 0x80)?;
    for f in claimer.start(0.0) {
        us.transmit(&f)?;
    }
    claimer.poll(0.3); // nobody contested within 250 ms: the claim stands
    let sa = claimer.address().ok_or("no address")?;
    let (k, status) = (Sig::Value(-12.5), Sig::Value(1.0)); // 1/km, intended to steer
    let steer = Agsc {
        commanded_curvature: k,
        curvature_cmd_status: status,
    };
    us.transmit(&steer.to_frame(sa, 0x13)?)?;
    let eec1 = Eec1::decode(&[0xFF, 0xFF, 0xFF, 0x80, 0x25, 0xFF, 0xFF, 0xFF])?; // 1200 rpm
    engine.transmit(&eec1.to_frame(0x00, 0xFF)?)?;
    while let Some(frame) = us.receive()? {
        for reply in claimer.on_frame(&frame, 0.4) {
            us.transmit(&reply)?;
        }
        if let Ok(e) = Eec1::from_frame(&frame) {
            println!("at 0x{sa:02X}: engine {:?} rpm", e.eng_speed.value());
        }
    }
    Ok(())
}
