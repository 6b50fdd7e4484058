//! The read-back checks' disengagements in a run's transitions: transmit confirmation
//! ("commands not reaching the bus"), actuator plausibility and operator override. A clean run
//! must have none (no false trips).

/// The phrases the gate logs for the read-back reasons (`gateway::safety::gate::Reason`).
pub const READ_BACK_REASONS: [&str; 3] = [
    "commands not reaching the bus",
    "actuator implausible",
    "operator override",
];

/// The transitions (disengagements or refused engagements) caused by a read-back check.
pub fn read_back_trips(transitions: &[(f64, String)]) -> Vec<(f64, String)> {
    transitions
        .iter()
        .filter(|(_, text)| READ_BACK_REASONS.iter().any(|r| text.contains(r)))
        .cloned()
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_read_back_reasons_count() {
        let t = vec![
            (1.0, "engaged".to_string()),
            (2.0, "disengaged: feedback EEC1 stale".to_string()),
            (3.0, "disengaged: operator override: x".to_string()),
            (
                4.0,
                "engage refused: commands not reaching the bus: 10".to_string(),
            ),
        ];
        let got = read_back_trips(&t);
        assert_eq!(got.len(), 2);
        assert_eq!(got[0].0, 3.0);
    }
}
