//! The code tables of the NAME fields (ISO 11783-1 Annex / SAE J1939 NAME tables): industry
//! group, device class (J1939 "vehicle system") and function, with their names.
//!
//! Values and names follow the tables as the open-source ISOBUS stack AgIsoStack++ lists them
//! (`isobus::NAME::IndustryGroup`, `DeviceClass`, `Function`; isobus.net is the registry).
//! Function codes 0..=127 are common to every industry group and device class; codes
//! 128..=253 mean something only within one industry group and device class, so a name is
//! looked up with all three. Only industry group 2 (agriculture) is tabulated beyond the
//! common codes: the project's ECUs all live there.
//!
//! Every ECU the project plays has its NAME here, in one place: [`ecu_name_fields`].

use crate::address_claim::{Name, NameFields};

/// Industry group 2: agricultural and forestry equipment.
pub const INDUSTRY_GROUP_AGRICULTURE: u8 = 2;
/// Device class 0 (any industry group): non-specific system.
pub const DEVICE_CLASS_NON_SPECIFIC: u8 = 0;
/// Device class 1 in industry groups 1 and 2: tractor.
pub const DEVICE_CLASS_TRACTOR: u8 = 1;

/// Common function 0: Engine.
pub const FUNCTION_ENGINE: u8 = 0;
/// Common function 3: Transmission.
pub const FUNCTION_TRANSMISSION: u8 = 3;
/// Common function 16: Steering Control ("controls steering in steer-by-wire").
pub const FUNCTION_STEERING_CONTROL: u8 = 16;
/// Common function 23: Vehicle Navigation ("system associated with the vehicle's physical
/// location": the GNSS receiver).
pub const FUNCTION_VEHICLE_NAVIGATION: u8 = 23;
/// Common function 28: Off-vehicle Gateway ("connects the vehicle network(s) and an
/// off-vehicle system or network": the gateway between the tractor bus and the master link).
pub const FUNCTION_OFF_VEHICLE_GATEWAY: u8 = 28;
/// Industry group 2, device class 0, function 134: Tractor ECU (TECU, ISO 11783-9).
pub const FUNCTION_TRACTOR_ECU: u8 = 134;

/// ISO 11783 / J1939 industry group names (3 bits).
pub fn industry_group_name(industry_group: u8) -> Option<&'static str> {
    Some(match industry_group {
        0 => "Global",
        1 => "On-Highway Equipment",
        2 => "Agricultural and Forestry Equipment",
        3 => "Construction Equipment",
        4 => "Marine",
        5 => "Industrial or Process Control",
        _ => return None,
    })
}

/// Device class names of industry group 2 (agriculture); device class 0 in any group.
pub fn device_class_name(industry_group: u8, device_class: u8) -> Option<&'static str> {
    if device_class == 0 {
        return Some("Non-specific System");
    }
    if industry_group != INDUSTRY_GROUP_AGRICULTURE {
        return None;
    }
    Some(match device_class {
        1 => "Tractor",
        2 => "Trailer",
        3 => "Secondary Tillage",
        4 => "Planter/Seeder",
        5 => "Fertilizer",
        6 => "Sprayer",
        7 => "Harvester",
        8 => "Root Harvester",
        9 => "Forage",
        10 => "Irrigation",
        11 => "Transport/Trailer",
        12 => "Farm Yard Operations",
        13 => "Powered Auxiliary Devices",
        14 => "Special Crops",
        15 => "Earthwork",
        16 => "Skidder",
        17 => "Sensor Systems",
        _ => return None,
    })
}

/// Common function codes 0..=90, the same in every industry group and device class.
const COMMON_FUNCTIONS: [&str; 91] = [
    "Engine",
    "Auxiliary Power Unit",
    "Electric Propulsion Control",
    "Transmission",
    "Battery Pack Monitor",
    "Shift Control",
    "Power Take-Off (Rear or Primary)",
    "Steering Axle",
    "Driving Axle",
    "System Control - Brakes",
    "Steer Axle Control - Brakes",
    "Drive Axle Control - Brakes",
    "Engine Retarder",
    "Driveline Retarder",
    "Cruise Control",
    "Fuel System",
    "Steering Control",
    "Steer Axle Suspension Control",
    "Drive Axle Suspension Control",
    "Instrument Cluster",
    "Trip Recorder",
    "Cab Climate Control",
    "Aerodynamic Control",
    "Vehicle Navigation",
    "Vehicle Security",
    "Network Interconnect Unit",
    "Body Control",
    "Power Take-Off (Front or Secondary)",
    "Off-vehicle Gateway",
    "Virtual Terminal",
    "Management Computer One",
    "Propulsion Battery Charger",
    "Headway Control",
    "System Monitor",
    "Hydraulic Pump Control",
    "System Control - Suspension",
    "System Control - Pneumatic",
    "Cab Controller",
    "Tire Pressure Control",
    "Ignition Control",
    "Seat Control",
    "Operator Controls - Lighting",
    "Water Pump Control",
    "Transmission Display",
    "Exhaust Emission Control",
    "Vehicle Dynamic Stability Control",
    "Oil System Monitor",
    "Information System Control",
    "Ramp Control",
    "Clutch/Converter Control",
    "Auxiliary Heater",
    "Forward-Looking Collision Warning System",
    "Chassis Control",
    "Alternator/Electrical Charging System",
    "Communications Unit, Cellular",
    "Communications Unit, Satellite",
    "Communications Unit, Radio",
    "Operator Controls - Steering Column",
    "Fan Drive Control",
    "Starter",
    "Cab Display - Cab",
    "File Server / Printer",
    "On-board Diagnostic Unit",
    "Engine Valve Controller",
    "Endurance Braking",
    "Gas Flow Measurement",
    "I/O Controller",
    "Electrical System Controller",
    "Aftertreatment System Gas Measurement",
    "Engine Emission Aftertreatment System",
    "Auxiliary Regeneration Device",
    "Transfer Case Control",
    "Coolant Valve Controller",
    "Rollover Detection Control",
    "Lubrication System",
    "Supplemental Fan",
    "Temperature Sensor",
    "Fuel Properties Sensor",
    "Fire Suppression System",
    "Power Systems Manager",
    "Electric Powertrain",
    "Hydraulic Powertrain",
    "File Server",
    "Printer",
    "Start Aid Device",
    "Engine Injection Control Module",
    "EV Communication Controller",
    "Driver Impairment Device",
    "Electric Power Converter",
    "Supply Equipment Communication Controller",
    "Vehicle Adapter Communication Controller",
];

/// The name of `function` in `industry_group` / `device_class`; `None` for a code the tables
/// here do not hold (reserved, or a group-specific code outside industry group 2).
pub fn function_name(industry_group: u8, device_class: u8, function: u8) -> Option<&'static str> {
    if function < 128 {
        return COMMON_FUNCTIONS.get(usize::from(function)).copied();
    }
    if industry_group != INDUSTRY_GROUP_AGRICULTURE {
        return None;
    }
    Some(match (device_class, function) {
        (0, 128) => "Non-Virtual Terminal Display",
        (0, 129) => "Operator Controls - Machine Specific",
        (0, 130) => "Task Controller",
        (0, 133) => "Foreign Object Detection",
        (0, 134) => "Tractor ECU",
        (0, 135) => "Sequence Control Master",
        (0, 136) => "Product Dosing",
        (0, 137) => "Product Treatment",
        (0, 139) => "Data Logger",
        (0, 140) => "Decision Support",
        (0, 141) => "Lighting Controller",
        (0, 142) => "TIM Server",
        (1, 129) => "Auxiliary Valve Control",
        (1, 130) => "Rear Hitch Control",
        (1, 131) => "Front Hitch Control",
        (1, 134) => "Center Hitch Control",
        _ => return None,
    })
}

/// The table names of a NAME's industry group, device class and function.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NameLabels {
    /// Industry group name.
    pub industry_group: Option<&'static str>,
    /// Device class name.
    pub device_class: Option<&'static str>,
    /// Function name.
    pub function: Option<&'static str>,
}

impl NameLabels {
    /// The labels of `name`'s fields.
    pub fn of(name: &Name) -> Self {
        Self {
            industry_group: industry_group_name(name.industry_group),
            device_class: device_class_name(name.industry_group, name.vehicle_system),
            function: function_name(name.industry_group, name.vehicle_system, name.function),
        }
    }
}

impl std::fmt::Display for NameLabels {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let or = |s: Option<&'static str>| s.unwrap_or("unknown");
        write!(
            f,
            "{} / {} / {}",
            or(self.industry_group),
            or(self.device_class),
            or(self.function)
        )
    }
}

/// The ECUs the project plays on the tractor bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProjectEcu {
    /// This project's guidance gateway.
    Gateway,
    /// The plant's engine ECU.
    Engine,
    /// The plant's transmission ECU.
    Transmission,
    /// The plant's steering controller.
    Steering,
    /// The plant's GNSS receiver.
    Gnss,
    /// The plant's tractor ECU (ISO 11783-9 TECU).
    TractorEcu,
}

impl ProjectEcu {
    /// (device class, function) of this ECU in industry group 2, from the tables above.
    pub fn class_and_function(self) -> (u8, u8) {
        match self {
            Self::Gateway => (DEVICE_CLASS_TRACTOR, FUNCTION_OFF_VEHICLE_GATEWAY),
            Self::Engine => (DEVICE_CLASS_TRACTOR, FUNCTION_ENGINE),
            Self::Transmission => (DEVICE_CLASS_TRACTOR, FUNCTION_TRANSMISSION),
            Self::Steering => (DEVICE_CLASS_TRACTOR, FUNCTION_STEERING_CONTROL),
            Self::Gnss => (DEVICE_CLASS_TRACTOR, FUNCTION_VEHICLE_NAVIGATION),
            Self::TractorEcu => (DEVICE_CLASS_NON_SPECIFIC, FUNCTION_TRACTOR_ECU),
        }
    }
}

/// The NAME fields of `ecu` with the given identity number and manufacturer code (both
/// masked to their widths), industry group 2, instances 0.
pub fn ecu_name_fields(
    ecu: ProjectEcu,
    identity_number: u32,
    manufacturer_code: u16,
    arbitrary_address_capable: bool,
) -> NameFields {
    let (device_class, function) = ecu.class_and_function();
    NameFields {
        identity_number: identity_number & 0x1F_FFFF,
        manufacturer_code: manufacturer_code & 0x7FF,
        ecu_instance: 0,
        function_instance: 0,
        function,
        vehicle_system: device_class,
        vehicle_system_instance: 0,
        industry_group: INDUSTRY_GROUP_AGRICULTURE,
        arbitrary_address_capable,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labels(ecu: ProjectEcu) -> NameLabels {
        // Through the 64-bit NAME and back, as a receiver of the claim would see it.
        let raw = ecu_name_fields(ecu, 7, 0x7FE, false).to_u64();
        NameLabels::of(&Name::from_u64(raw))
    }

    #[test]
    fn every_project_ecu_decodes_to_its_table_names() {
        let cases = [
            (ProjectEcu::Gateway, "Tractor", "Off-vehicle Gateway"),
            (ProjectEcu::Engine, "Tractor", "Engine"),
            (ProjectEcu::Transmission, "Tractor", "Transmission"),
            (ProjectEcu::Steering, "Tractor", "Steering Control"),
            (ProjectEcu::Gnss, "Tractor", "Vehicle Navigation"),
            (ProjectEcu::TractorEcu, "Non-specific System", "Tractor ECU"),
        ];
        for (ecu, class, function) in cases {
            let l = labels(ecu);
            assert_eq!(
                l.industry_group,
                Some("Agricultural and Forestry Equipment"),
                "{ecu:?}"
            );
            assert_eq!(l.device_class, Some(class), "{ecu:?}");
            assert_eq!(l.function, Some(function), "{ecu:?}");
        }
    }

    #[test]
    fn the_codes_the_issue_found_wrong_decode_to_what_tools_showed() {
        // Before: gateway function 130 in IG 2 / DC 1, steering 9, GNSS 28.
        assert_eq!(function_name(2, 1, 130), Some("Rear Hitch Control"));
        assert_eq!(function_name(2, 1, 9), Some("System Control - Brakes"));
        assert_eq!(function_name(2, 1, 28), Some("Off-vehicle Gateway"));
        // The same group-specific code means something else in another device class.
        assert_eq!(function_name(2, 0, 130), Some("Task Controller"));
        assert_eq!(function_name(2, 1, 134), Some("Center Hitch Control"));
        assert_eq!(function_name(2, 0, 134), Some("Tractor ECU"));
    }

    #[test]
    fn table_edges_and_unknown_codes() {
        assert_eq!(function_name(0, 0, 0), Some("Engine"));
        assert_eq!(
            function_name(5, 9, 90),
            Some("Vehicle Adapter Communication Controller")
        );
        assert_eq!(function_name(2, 0, 91), None);
        assert_eq!(function_name(2, 0, 255), None);
        assert_eq!(function_name(1, 0, 134), None);
        assert_eq!(
            industry_group_name(2),
            Some("Agricultural and Forestry Equipment")
        );
        assert_eq!(industry_group_name(7), None);
        assert_eq!(device_class_name(3, 0), Some("Non-specific System"));
        assert_eq!(device_class_name(3, 1), None);
        assert_eq!(device_class_name(2, 17), Some("Sensor Systems"));
        assert_eq!(device_class_name(2, 18), None);
        let l = NameLabels::of(&Name::from_u64(0));
        assert_eq!(l.to_string(), "Global / Non-specific System / Engine");
        let unknown = NameLabels::of(&Name {
            industry_group: 7,
            vehicle_system: 5,
            function: 255,
            ..Name::default()
        });
        assert_eq!(unknown.to_string(), "unknown / unknown / unknown");
    }

    #[test]
    fn ecu_name_fields_mask_and_fill_the_name() {
        let f = ecu_name_fields(ProjectEcu::Steering, 0x3F_FFFF, 0xFFFF, true);
        assert_eq!(f.identity_number, 0x1F_FFFF);
        assert_eq!(f.manufacturer_code, 0x7FF);
        assert!(Name::from_fields(&f).is_ok());
        assert!(f.arbitrary_address_capable);
        // Byte 6 of the claim is the function, byte 7 bits 2-8 the device class, byte 8
        // bits 5-7 the industry group.
        let bytes = f.to_le_bytes();
        assert_eq!(bytes[5], 16);
        assert_eq!(bytes[6] >> 1, 1);
        assert_eq!((bytes[7] >> 4) & 0x7, 2);
    }
}
