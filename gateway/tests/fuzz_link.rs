//! Fuzzing the master link (issue 7): the message parser and the envelope verifier with
//! arbitrary bytes, near-grammar text, and mutated valid datagrams (bit flips, truncations,
//! insertions, deletions, splices of two datagrams). Properties: total (no panic), a mutated
//! datagram is never accepted unless it is byte-identical to the original, a rejection never
//! changes the verifier's sequence state, and accepted messages round-trip.
//!
//! Case count: `FUZZ_CASES` (default 2000); a long run:
//! `FUZZ_CASES=2000000 cargo test --release -p gateway --test fuzz_link`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{fuzz_cases, other_key, test_key};
use gateway::link::{LinkMessage, Signer, Verifier};
use proptest::prelude::*;

fn message() -> impl Strategy<Value = LinkMessage> {
    let t = 0.0..1.0e6f64;
    let lat = -90.0..=90.0f64;
    let lon = -180.0..=180.0f64;
    let h = 0.0..360.0f64;
    let d = 0.001..=100.0f64;
    let g = -180.0..=180.0f64;
    let v = -10.0..=10.0f64;
    prop_oneof![
        (t.clone(), lat.clone(), lon.clone(), h.clone()).prop_map(
            |(t, lat_deg, lon_deg, heading_deg)| {
                LinkMessage::GotoCommand {
                    t,
                    lat_deg,
                    lon_deg,
                    heading_deg,
                }
            }
        ),
        (t.clone(), lat.clone(), lon.clone(), h.clone()).prop_map(
            |(t, lat_deg, lon_deg, heading_deg)| {
                LinkMessage::GotoStatus {
                    t,
                    lat_deg,
                    lon_deg,
                    heading_deg,
                }
            }
        ),
        (t.clone(), d.clone(), g.clone()).prop_map(|(t, distance_m, offset_angle_deg)| {
            LinkMessage::FollowCommand {
                t,
                distance_m,
                offset_angle_deg,
            }
        }),
        (t.clone(), d, g).prop_map(|(t, distance_m, offset_angle_deg)| {
            LinkMessage::FollowStatus {
                t,
                distance_m,
                offset_angle_deg,
            }
        }),
        t.clone().prop_map(|t| LinkMessage::StopCommand { t }),
        t.clone().prop_map(|t| LinkMessage::StopStatus { t }),
        t.clone().prop_map(|t| LinkMessage::SituationRequest { t }),
        (t.clone(), lat.clone(), lon.clone(), h.clone()).prop_map(
            |(t, lat_deg, lon_deg, heading_deg)| {
                LinkMessage::Situation {
                    t,
                    lat_deg,
                    lon_deg,
                    heading_deg,
                }
            }
        ),
        (t, lat, lon, h, v).prop_map(|(t, lat_deg, lon_deg, heading_deg, speed_mps)| {
            LinkMessage::MasterState {
                t,
                lat_deg,
                lon_deg,
                heading_deg,
                speed_mps,
            }
        }),
    ]
}

#[derive(Debug, Clone)]
enum Mutation {
    Flip(usize, u8),
    Truncate(usize),
    Insert(usize, u8),
    Delete(usize),
    Replace(usize, u8),
    Splice(usize, usize),
    Duplicate(usize, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), 0u8..8).prop_map(|(i, b)| Mutation::Flip(i, b)),
        any::<usize>().prop_map(Mutation::Truncate),
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::Insert(i, b)),
        any::<usize>().prop_map(Mutation::Delete),
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::Replace(i, b)),
        (any::<usize>(), any::<usize>()).prop_map(|(a, b)| Mutation::Splice(a, b)),
        (any::<usize>(), any::<usize>()).prop_map(|(a, b)| Mutation::Duplicate(a, b)),
    ]
}

fn mutate(d: &[u8], other: &[u8], m: &Mutation) -> Vec<u8> {
    let mut v = d.to_vec();
    let n = v.len().max(1);
    match *m {
        Mutation::Flip(i, b) => {
            let i = i % n;
            if let Some(x) = v.get_mut(i) {
                *x ^= 1 << b;
            }
        }
        Mutation::Truncate(i) => v.truncate(i % n),
        Mutation::Insert(i, b) => v.insert(i % (v.len() + 1), b),
        Mutation::Delete(i) => {
            if !v.is_empty() {
                v.remove(i % v.len());
            }
        }
        Mutation::Replace(i, b) => {
            let i = i % n;
            if let Some(x) = v.get_mut(i) {
                *x = b;
            }
        }
        Mutation::Splice(a, b) => {
            let a = a % (v.len() + 1);
            let b = b % (other.len() + 1);
            v.truncate(a);
            v.extend_from_slice(&other[b..]);
        }
        Mutation::Duplicate(a, b) => {
            let a = a % (v.len() + 1);
            let b = b % (v.len() + 1);
            let (lo, hi) = (a.min(b), a.max(b));
            let chunk = v[lo..hi].to_vec();
            v.splice(hi..hi, chunk);
        }
    }
    v
}

/// Printable text close to the grammar: headers, digits, signs, dots, commas, and a few
/// characters the grammar forbids.
fn near_grammar() -> impl Strategy<Value = String> {
    let header = prop_oneof![
        Just("CG"),
        Just("SG"),
        Just("CF"),
        Just("SF"),
        Just("CS"),
        Just("SS"),
        Just("R"),
        Just("S"),
        Just("M"),
        Just("AUTH1"),
        Just("X"),
        Just(""),
    ];
    let field = "[-+]?[0-9]{0,12}(\\.[0-9]{0,9})?|nan|inf|1e5|0x1F| |\\t|";
    (header, prop::collection::vec(field, 0..8)).prop_map(|(h, fs)| {
        let mut s = h.to_string();
        for f in fs {
            s.push(',');
            s.push_str(&f);
        }
        s
    })
}

fn check_parse_total(bytes: &[u8], random: bool) {
    if let Ok(m) = LinkMessage::parse(bytes) {
        // Whatever parses formats back (to its wire precision) and parses to the same thing.
        let text = m.format().unwrap();
        assert_eq!(LinkMessage::parse_str(&text).unwrap(), m.rounded());
    }
    let mut insecure = Verifier::insecure();
    let r = insecure.verify(bytes);
    assert_eq!(r.is_ok(), LinkMessage::parse(bytes).is_ok());
    let c = insecure.counts();
    assert_eq!(c.accepted + c.rejected(), 1);
    if !random {
        return;
    }
    // Without the key nothing random is authentic.
    let mut keyed = Verifier::new(test_key());
    assert!(keyed.verify(bytes).is_err());
    assert_eq!(keyed.counts().rejected(), 1);
    assert_eq!(keyed.last_seq("master1"), None);
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: fuzz_cases(2000),
        ..ProptestConfig::default()
    })]

    /// Arbitrary bytes (including over-long and non-UTF-8 datagrams).
    #[test]
    fn arbitrary_bytes(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        check_parse_total(&bytes, true);
    }

    /// Text that is almost the grammar.
    #[test]
    fn near_grammar_text(text in near_grammar()) {
        check_parse_total(text.as_bytes(), true);
        // And inside a correctly signed envelope: the verifier's answer is the parser's.
        let mut s = Signer::new("master1", test_key(), 7).unwrap();
        let d = s.sign(&LinkMessage::StopCommand { t: 1.0 }).unwrap();
        let forged = d.replacen("CS,1.000", &text, 1);
        let mut v = Verifier::new(test_key());
        prop_assert!(forged.as_str() == d.as_str() || v.verify(forged.as_bytes()).is_err());
    }

    /// Valid messages round-trip through format/parse and sign/verify.
    #[test]
    fn valid_round_trip(m in message(), seq in 1u64..1_000_000) {
        if let Ok(text) = m.format() {
            prop_assert_eq!(LinkMessage::parse_str(&text).unwrap(), m.rounded());
            let mut s = Signer::new("master1", test_key(), seq).unwrap();
            let d = s.sign(&m).unwrap();
            let mut v = Verifier::new(test_key());
            let ok = v.verify(d.as_bytes()).unwrap();
            prop_assert_eq!(ok.message, m.rounded());
            prop_assert_eq!(ok.seq, seq);
            // The same datagram again is a replay.
            prop_assert!(v.verify(d.as_bytes()).is_err());
            prop_assert_eq!(v.counts().replayed, 1);
            // Under another key it is not authentic.
            let mut w = Verifier::new(other_key());
            prop_assert!(w.verify(d.as_bytes()).is_err());
            prop_assert_eq!(w.counts().bad_tag, 1);
        }
    }

    /// Mutated valid datagrams are accepted only when identical to the original, and a
    /// rejection leaves the sequence state alone.
    #[test]
    fn mutated_datagrams(
        a in message(),
        b in message(),
        muts in prop::collection::vec(mutation(), 1..4),
    ) {
        let mut s = Signer::new("master1", test_key(), 1).unwrap();
        let (Ok(da), Ok(db)) = (s.sign(&a), s.sign(&b)) else { return Ok(()); };
        let mut bytes = da.as_bytes().to_vec();
        for m in &muts {
            bytes = mutate(&bytes, db.as_bytes(), m);
        }
        check_parse_total(&bytes, false);
        // Fresh verifier: only the two genuine datagrams verify.
        let mut v = Verifier::new(test_key());
        let r = v.verify(&bytes);
        prop_assert_eq!(r.is_ok(), bytes == da.as_bytes() || bytes == db.as_bytes());
        // After the genuine `b` (seq 2) nothing derived from `a` (seq 1) is accepted.
        let mut v = Verifier::new(test_key());
        v.verify(db.as_bytes()).unwrap();
        prop_assert!(v.verify(&bytes).is_err());
        prop_assert_eq!(v.last_seq("master1"), Some(2));
    }
}

/// One grammar-aware mutation of a valid message text: a digit changed, a character deleted
/// or inserted, a field emptied, made non-finite or out of range, the header swapped.
fn text_mutation(text: &str, rng: &mut common::XorShift) -> String {
    let mut chars: Vec<char> = text.chars().collect();
    let n = chars.len().max(1) as u64;
    let i = rng.below(n) as usize;
    match rng.below(6) {
        0 => {
            if let Some(pos) = (0..chars.len())
                .map(|k| (i + k) % chars.len())
                .find(|&k| chars[k].is_ascii_digit())
            {
                chars[pos] = char::from(b'0' + rng.below(10) as u8);
            }
        }
        1 if !chars.is_empty() => {
            chars.remove(i.min(chars.len() - 1));
        }
        2 => {
            let c = [',', '.', '-', '0', '9', 'a', ' '][rng.below(7) as usize];
            chars.insert(i.min(chars.len()), c);
        }
        3 => {
            let fields: Vec<&str> = text.split(',').collect();
            let k = rng.below(fields.len() as u64) as usize;
            let repl = ["", "nan", "inf", "1e5", "999999", "-0", "+1"][rng.below(7) as usize];
            let mut f: Vec<String> = fields.iter().map(|s| s.to_string()).collect();
            f[k] = repl.to_string();
            return f.join(",");
        }
        4 => {
            let h = ["CG", "SG", "CF", "SF", "CS", "SS", "R", "S", "M"][rng.below(9) as usize];
            let rest = text.split_once(',').map_or("", |(_, r)| r);
            return format!("{h},{rest}");
        }
        _ => {}
    }
    chars.into_iter().collect()
}

/// Inputs built from the grammar (valid messages) and then mutated 0-2 times: a fair share
/// still parses, so the round-trip branch of `check_parse_total` really runs, and a fair
/// share does not, so the rejections do too.
#[test]
fn grammar_then_mutated_inputs_parse_in_a_fair_share() {
    use proptest::strategy::ValueTree;
    use proptest::test_runner::TestRunner;
    let cases = u64::from(fuzz_cases(2000).max(2000));
    let mut runner = TestRunner::deterministic();
    let mut rng = common::XorShift(0xA076_1D64_78BD_642F);
    let strategy = message();
    let (mut parsed, mut rejected) = (0u64, 0u64);
    for _ in 0..cases {
        let m = strategy.new_tree(&mut runner).unwrap().current();
        let Ok(text) = m.format() else { continue };
        let mut text = text.to_string();
        for _ in 0..rng.below(3) {
            text = text_mutation(&text, &mut rng);
        }
        check_parse_total(text.as_bytes(), true);
        if LinkMessage::parse_str(&text).is_ok() {
            parsed += 1;
        } else {
            rejected += 1;
        }
    }
    eprintln!(
        "grammar-then-mutated: {parsed} of {} parse",
        parsed + rejected
    );
    let total = (parsed + rejected) as f64;
    assert!(total >= 0.95 * cases as f64);
    assert!(
        parsed as f64 >= 0.3 * total,
        "only {parsed} of {total} parse"
    );
    assert!(
        rejected as f64 >= 0.2 * total,
        "only {rejected} of {total} rejected"
    );
}
