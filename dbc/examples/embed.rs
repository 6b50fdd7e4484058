//! `dbc` embedded in another program, without socketcan (builds on any platform):
//! `cargo run -p dbc --no-default-features --example embed`. Claim an address (J1939-81),
//! then command the steering (AGSC) and read the engine (EEC1). Any bus will do: here the
//! in-process one; `dbc::Frame` is an `embedded_can::Frame` for a microcontroller's driver.
use dbc::address_claim::{AddressClaimer, Name};
use dbc::bus::Bus;
use dbc::embedded_bus::EmbeddedBus;
use dbc::{Agsc, Eec1, Sig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let bus = EmbeddedBus::new();
    let (mut us, mut engine) = (bus.endpoint(), bus.endpoint());
    let name = Name { identity_number: 42, industry_group: 2, arbitrary_address_capable: true, ..Name::default() };
    let mut claimer = AddressClaimer::new(name, 0x80)?;
    for f in claimer.start(0.0) { us.transmit(&f)?; }
    claimer.poll(0.3); // nobody contested within 250 ms: the claim stands
    let sa = claimer.address().ok_or("no address")?;
    let steer = Agsc { commanded_curvature: Sig::Value(-12.5), curvature_cmd_status: Sig::Value(1.0) };
    us.transmit(&steer.to_frame(sa, 0x13)?)?;
    let eec1 = Eec1 { eng_speed: Sig::Value(1200.0), ..Eec1::decode(&[0xFF; 8])? };
    engine.transmit(&eec1.to_frame(0x00, 0xFF)?)?;
    while let Some(frame) = us.receive()? {
        for reply in claimer.on_frame(&frame, 0.4) { us.transmit(&reply)?; }
        if let Ok(e) = Eec1::from_frame(&frame) {
            println!("claimed 0x{sa:02X}; engine at {:?} rpm", e.eng_speed.value());
        }
    }
    Ok(())
}
