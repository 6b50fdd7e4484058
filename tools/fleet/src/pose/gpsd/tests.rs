use super::*;
use proptest::prelude::*;

/// gpsd 3.22's reports as it wrote them for `gpsfake` (tools/gpsd-test's log).
const TPV: &str = r#"{"class":"TPV","device":"/dev/pts/1","mode":3,"time":"2026-12-22T08:03:42.700Z","ept":0.005,"lat":43.071266839,"lon":141.345708413,"altHAE":50.0000,"track":42.0000,"magtrack":32.4311,"magvar":-9.6,"speed":1.000,"geoidSep":0.000,"eph":15.200}"#;
const ATT: &str = r#"{"class":"ATT","device":"/dev/pts/1","heading":42.500}"#;
const FIRST_TPV: &str = r#"{"class":"TPV","device":"/dev/pts/1","mode":3,"lat":43.071264144,"lon":141.345705954,"altHAE":50.0000,"eph":15.200}"#;
const NO_FIX: &str =
    r#"{"class":"TPV","device":"/dev/pts/1","mode":1,"time":"2026-12-22T08:03:50.100Z"}"#;

fn lines(chunks: &[&[u8]]) -> (Vec<Result<Vec<u8>, GpsdError>>, usize) {
    let mut s = LineSplitter::new();
    let mut out = Vec::new();
    let mut held = 0;
    for c in chunks {
        s.feed(c, |l| out.push(l.map(<[u8]>::to_vec)));
        held = held.max(s.held());
    }
    (out, held)
}

#[test]
fn a_tpv_parses_to_its_fields() {
    let Report::Tpv(t) = parse_report(TPV.as_bytes()).unwrap() else {
        panic!()
    };
    assert_eq!(
        t,
        Tpv {
            mode: 3,
            lat_deg: 43.071266839,
            lon_deg: 141.345708413,
            track_deg: Some(42.0),
            speed_mps: 1.0,
            time: Some("2026-12-22T08:03:42.700Z".into()),
        }
    );
    assert_eq!(
        parse_report(ATT.as_bytes()).unwrap(),
        Report::Att {
            heading_deg: Some(42.5)
        }
    );
    assert_eq!(
        parse_report(NO_FIX.as_bytes()).unwrap(),
        Report::TpvNoFix { mode: 1 }
    );
    assert_eq!(
        parse_report(br#"{"class":"VERSION","release":"3.22"}"#).unwrap(),
        Report::Other
    );
}

#[test]
fn bad_lines_are_typed_errors() {
    let field = |class, field, problem| GpsdError::Field {
        class,
        field,
        problem,
    };
    let cases: &[(&str, GpsdError)] = &[
        (
            r#"{"class":"TPV","mode":3,"lat":NaN,"lon":1,"speed":0}"#,
            GpsdError::Json { why: String::new() },
        ),
        (r#"{"class":"TPV""#, GpsdError::Json { why: String::new() }),
        ("[1,2]", GpsdError::NoClass),
        (r#"{"mode":3}"#, GpsdError::NoClass),
        (r#"{"class":7}"#, GpsdError::NoClass),
        (
            r#"{"class":"TPV","lat":1}"#,
            field("TPV", "mode", FieldProblem::Missing),
        ),
        (
            r#"{"class":"TPV","mode":-1}"#,
            field("TPV", "mode", FieldProblem::NotASmallInteger),
        ),
        (
            r#"{"class":"TPV","mode":2.5}"#,
            field("TPV", "mode", FieldProblem::NotASmallInteger),
        ),
        (
            r#"{"class":"TPV","mode":3,"lat":"43","lon":1,"speed":0}"#,
            field("TPV", "lat", FieldProblem::NotANumber),
        ),
        (
            r#"{"class":"TPV","mode":3,"lon":1,"speed":0}"#,
            field("TPV", "lat", FieldProblem::Missing),
        ),
        (
            r#"{"class":"TPV","mode":3,"time":5,"lat":1,"lon":1,"speed":0}"#,
            field("TPV", "time", FieldProblem::NotAShortString),
        ),
        (
            r#"{"class":"ATT","heading":null}"#,
            field("ATT", "heading", FieldProblem::NotANumber),
        ),
    ];
    for (line, want) in cases {
        let got = parse_report(line.as_bytes()).unwrap_err();
        match (want, &got) {
            (GpsdError::Json { .. }, GpsdError::Json { why }) => assert!(!why.is_empty()),
            _ => assert_eq!(&got, want, "{line}"),
        }
    }
    for (line, field) in [
        (
            r#"{"class":"TPV","mode":3,"lat":90.5,"lon":1,"speed":0}"#,
            "latitude",
        ),
        (
            r#"{"class":"TPV","mode":2,"lat":1,"lon":-181,"speed":0}"#,
            "longitude",
        ),
        (
            r#"{"class":"TPV","mode":3,"lat":1,"lon":1,"speed":1e400}"#,
            "json",
        ),
        (
            r#"{"class":"TPV","mode":3,"lat":1,"lon":1,"speed":12.0}"#,
            "speed",
        ),
        (
            r#"{"class":"TPV","mode":3,"lat":1,"lon":1,"speed":1,"track":361}"#,
            "track",
        ),
        (r#"{"class":"ATT","heading":-0.5}"#, "heading"),
    ] {
        match parse_report(line.as_bytes()).unwrap_err() {
            GpsdError::Range { source, .. } => assert_eq!(source.field, field, "{line}"),
            GpsdError::Json { .. } => assert_eq!(field, "json", "{line}"),
            e => panic!("{line}: {e}"),
        }
    }
}

#[test]
fn lines_are_split_on_newlines_across_chunks_and_cr_is_dropped() {
    let (out, _) = lines(&[b"ab", b"c\r\nde\n\n", b"f", b"\r\n"]);
    let got: Vec<_> = out.into_iter().map(Result::unwrap).collect();
    assert_eq!(got, [b"abc".to_vec(), b"de".to_vec(), b"f".to_vec()]);
}

#[test]
fn a_long_or_endless_line_is_one_error_and_memory_stays_bounded() {
    let big = vec![b'x'; 4096];
    // An endless line: 1 MiB without a newline, then a good line.
    let mut chunks: Vec<&[u8]> = vec![&big; 256];
    chunks.push(b"\nok\n");
    let (out, held) = lines(&chunks);
    assert!(held <= MAX_LINE_BYTES, "held {held}");
    assert_eq!(out.len(), 2);
    assert_eq!(
        out[0],
        Err(GpsdError::TooLong {
            limit: MAX_LINE_BYTES
        })
    );
    assert_eq!(out[1], Ok(b"ok".to_vec()));
    // Exactly at the bound is taken; one more byte is not.
    let mut at = vec![b'y'; MAX_LINE_BYTES];
    at.push(b'\n');
    let (out, _) = lines(&[&at]);
    assert_eq!(out.len(), 1);
    assert!(out[0].is_ok());
    let mut over = vec![b'y'; MAX_LINE_BYTES + 1];
    over.push(b'\n');
    let (out, _) = lines(&[&over[..10], &over[10..]]);
    assert_eq!(
        out,
        [Err(GpsdError::TooLong {
            limit: MAX_LINE_BYTES
        })]
    );
}

#[test]
fn without_att_the_track_is_the_heading_and_a_tpv_without_track_is_incomplete() {
    let mut g = GpsdPose::new();
    assert_eq!(
        g.on_line(Ok(FIRST_TPV.as_bytes()), 1.0)
            .map_err(|e| e.is_incomplete()),
        Err(true)
    );
    let Some(FixEvent::Valid(f)) = g.on_line(Ok(TPV.as_bytes()), 1.2).unwrap() else {
        panic!()
    };
    assert_eq!(
        (
            f.lat_deg,
            f.lon_deg,
            f.heading_deg,
            f.speed_mps,
            f.received_s
        ),
        (43.071266839, 141.345708413, 42.0, 1.0, 1.2)
    );
    assert_eq!(g.heading_source(), Some(HeadingSource::Track));
    let c = g.counters();
    assert_eq!((c.lines, c.incomplete, c.fixes, c.tpv), (2, 1, 1, 1));
}

#[test]
fn with_att_a_tpv_waits_for_its_att_and_takes_its_heading() {
    let mut g = GpsdPose::new();
    // The first ATT (no TPV waiting) makes ATT present.
    assert_eq!(g.on_line(Ok(ATT.as_bytes()), 1.0).unwrap(), None);
    assert_eq!(g.on_line(Ok(TPV.as_bytes()), 1.2).unwrap(), None);
    let Some(FixEvent::Valid(f)) = g.on_line(Ok(ATT.as_bytes()), 1.3).unwrap() else {
        panic!()
    };
    assert_eq!(
        (f.heading_deg, f.received_s),
        (42.5, 1.2),
        "the TPV's receipt"
    );
    assert_eq!(g.heading_source(), Some(HeadingSource::Att));
    // Two TPVs without an ATT between them: the first is dropped, counted.
    assert_eq!(g.on_line(Ok(TPV.as_bytes()), 1.4).unwrap(), None);
    assert_eq!(g.on_line(Ok(TPV.as_bytes()), 1.6).unwrap(), None);
    assert_eq!(g.counters().unpaired, 1);
    // An ATT too late for the waiting TPV pairs with nothing.
    assert_eq!(g.on_line(Ok(ATT.as_bytes()), 2.7).unwrap(), None);
    assert_eq!(g.counters().unpaired, 2);
    // ATT gone for longer than ATT_PRESENT_S: the track again.
    let Some(FixEvent::Valid(f)) = g
        .on_line(Ok(TPV.as_bytes()), 2.7 + ATT_PRESENT_S + 0.1)
        .unwrap()
    else {
        panic!()
    };
    assert_eq!(f.heading_deg, 42.0);
}

#[test]
fn no_fix_is_reported_and_drops_a_waiting_tpv() {
    let mut g = GpsdPose::new();
    g.on_line(Ok(ATT.as_bytes()), 1.0).unwrap();
    g.on_line(Ok(TPV.as_bytes()), 1.2).unwrap();
    assert_eq!(
        g.on_line(Ok(NO_FIX.as_bytes()), 1.25).unwrap(),
        Some(FixEvent::NoFix {
            received_s: 1.25,
            why: NoFixReason::GpsdMode(1)
        })
    );
    assert_eq!(
        g.on_line(Ok(ATT.as_bytes()), 1.3).unwrap(),
        None,
        "nothing to pair"
    );
}

#[test]
fn a_refused_line_changes_nothing() {
    let mut g = GpsdPose::new();
    g.on_line(Ok(ATT.as_bytes()), 1.0).unwrap();
    g.on_line(Ok(TPV.as_bytes()), 1.2).unwrap();
    // A bad ATT does not pair, nor drop the waiting TPV.
    assert!(
        g.on_line(Ok(br#"{"class":"ATT","heading":400}"#), 1.25)
            .is_err()
    );
    assert!(matches!(
        g.on_line(Ok(ATT.as_bytes()), 1.3).unwrap(),
        Some(FixEvent::Valid(_))
    ));
    let c = g.counters();
    assert_eq!((c.out_of_range, c.refused(), c.fixes), (1, 1, 1));
}

proptest! {
    /// No input line panics: every one is a report or a typed error.
    #[test]
    fn no_line_panics(line in proptest::collection::vec(any::<u8>(), 0..600)) {
        let _ = parse_report(&line);
        let mut g = GpsdPose::new();
        let _ = g.on_line(Ok(&line), 1.0);
    }

    /// Nor does JSON of the right shape with any values.
    #[test]
    fn no_tpv_or_att_panics(
        mode in -2i64..6,
        lat in proptest::num::f64::ANY,
        lon in -400.0f64..400.0,
        speed in proptest::num::f64::ANY,
        track in -10.0f64..400.0,
        heading in proptest::num::f64::ANY,
    ) {
        let mut g = GpsdPose::new();
        let att = format!(r#"{{"class":"ATT","heading":{heading:?}}}"#);
        let tpv = format!(
            r#"{{"class":"TPV","mode":{mode},"lat":{lat:?},"lon":{lon:?},"speed":{speed:?},"track":{track:?}}}"#
        );
        for (i, l) in [&att, &tpv, &att].iter().enumerate() {
            if let Ok(Some(FixEvent::Valid(f))) = g.on_line(Ok(l.as_bytes()), i as f64 * 0.1) {
                prop_assert!((-90.0..=90.0).contains(&f.lat_deg));
                prop_assert!((0.0..360.0).contains(&f.heading_deg));
            }
        }
    }

    /// Any byte stream in any chunks: lines never exceed the bound, nor does what is held.
    #[test]
    fn splitting_is_bounded(
        data in proptest::collection::vec(prop_oneof![Just(b'\n'), any::<u8>()], 0..3000),
        cut in 1usize..700,
    ) {
        let mut s = LineSplitter::new();
        for c in data.chunks(cut) {
            s.feed(c, |l| {
                if let Ok(l) = l {
                    assert!(l.len() <= MAX_LINE_BYTES && !l.contains(&b'\n'));
                }
            });
            prop_assert!(s.held() <= MAX_LINE_BYTES);
        }
    }
}
