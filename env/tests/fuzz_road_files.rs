//! Fuzzing the road file readers (`road::crg`, `road::profile`): arbitrary bytes and mutations of
//! valid files (cut short, bytes flipped, lines replaced, removed or repeated). Every case must
//! end in a road or a `RoadFileError` that names the file: never a panic, a hang or an unbounded
//! allocation (a header declaring 10^12 points is refused before anything is allocated).
//!
//! The budget is fixed per run (`HALFCAR_FUZZ_CASES`, default 2000 per property; the mutations
//! of the 1.4 MB Belgian block get 1/40 of it), a few seconds in the dev profile.

use halfcar_env::road::crg::Crg;
use halfcar_env::road::file_error::RoadFileError;
use halfcar_env::road::profile::Profile;
use proptest::prelude::*;
use std::sync::OnceLock;

fn cases() -> u32 {
    std::env::var("HALFCAR_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(2000)
}

fn handmade() -> &'static [u8] {
    static B: OnceLock<Vec<u8>> = OnceLock::new();
    B.get_or_init(|| std::fs::read(halfcar_env::testdata::road_file("handmade_straight.crg")).unwrap())
}

fn belgian() -> &'static [u8] {
    static B: OnceLock<Vec<u8>> = OnceLock::new();
    B.get_or_init(|| std::fs::read(halfcar_env::testdata::road_file("belgian_block.crg")).unwrap())
}

/// Small valid files of every format, with slope, banking and heading channels and NaNs.
fn small_files() -> &'static [Vec<u8>] {
    static F: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    F.get_or_init(|| {
        ["KRBI", "KDBI", "LRFI", "LDFI"]
            .iter()
            .map(|fmt| {
                let mut s = String::from(
                    "$CT\nfuzz seed\n$\n$ROAD_CRG\nreference_line_start_u = 1\nreference_line_end_u = 4\n\
                     reference_line_increment = 0.5\nlong_section_v_right = -1\nlong_section_v_left = 1\n\
                     long_section_v_increment = 1\nreference_line_start_z = 0.5\nreference_line_end_z = 0.7\n$\n\
                     $ROAD_CRG_OPTS\nwarn_curv_global = 0\n$\n$KD_DEFINITION\n#:",
                );
                s += fmt;
                s += "\nU:reference line u,m,1,0.5\nD:reference line phi,rad\nD:reference line slope,m/m\n\
                      D:reference line banking,m/m\nD:long section 1,m\nD:long section 2,m\nD:long section 3,m\n$\n";
                s += &"$".repeat(80);
                s += "\n";
                let mut b = s.into_bytes();
                let start = b.len();
                for r in 0..7 {
                    let x = r as f64;
                    let row = [0.1 * x, 0.01 * x, -0.02, if r == 2 { f64::NAN } else { 0.01 * x }, 0.02, -0.01 * x];
                    for (i, v) in row.into_iter().enumerate() {
                        let per_line = if *fmt == "LRFI" { 8 } else { 4 };
                        if fmt.starts_with('L') && i > 0 && i % per_line == 0 {
                            b.push(b'\n');
                        }
                        match *fmt {
                            "KRBI" => b.extend_from_slice(&(v as f32).to_be_bytes()),
                            "KDBI" => b.extend_from_slice(&v.to_be_bytes()),
                            "LRFI" => b.extend_from_slice(
                                if v.is_nan() { "**********".to_string() } else { format!("{v:>10.5}") }.as_bytes(),
                            ),
                            _ => b.extend_from_slice(
                                if v.is_nan() { "*".repeat(20) } else { format!("{v:>20.12e}") }.as_bytes(),
                            ),
                        }
                    }
                    if fmt.starts_with('L') {
                        b.push(b'\n');
                    }
                }
                while fmt.starts_with('K') && (b.len() - start) % 80 != 0 {
                    b.extend_from_slice(&f32::NAN.to_be_bytes());
                }
                Crg::parse(&b, fmt).unwrap_or_else(|e| panic!("the seed file is valid: {e}"));
                b
            })
            .collect()
    })
}

/// Parses and, when that works, evaluates at awkward points; an error must name the file.
fn check_crg(bytes: &[u8]) {
    match Crg::parse(bytes, "fuzz.crg") {
        Ok(c) => {
            let (v0, v1) = c.v_range();
            assert!(c.u_start() < c.u_end() && v0 < v1);
            for u in [c.u_start(), c.u_end(), 0.5 * (c.u_start() + c.u_end()), -1e300, 1e300, f64::NAN] {
                for v in [v0, v1, 0.0, -1e300, 1e300, f64::INFINITY] {
                    let _ = c.z(u, v);
                }
            }
        }
        Err(e) => check_error(&e, "fuzz.crg"),
    }
}

fn check_error(e: &RoadFileError, name: &str) {
    assert_eq!(e.file(), name);
    assert!(e.to_string().starts_with(&format!("{name}: ")), "{e}");
}

/// Mutations of a valid file.
#[derive(Clone, Debug)]
enum Mutation {
    Truncate(f64),
    Flip(Vec<(f64, u8)>),
    ReplaceLine(f64, String),
    RemoveLine(f64),
    RepeatLine(f64),
    Insert(f64, Vec<u8>),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let line = prop_oneof![
        "[ -~]{0,90}",
        Just("$".to_string()),
        Just("$ROAD_CRG_MODS".to_string()),
        Just("reference_line_end_u = 1e12".to_string()),
        Just("reference_line_increment = 1e-300".to_string()),
        Just("reference_line_increment = -0.0".to_string()),
        Just("long_section_v_increment = nan".to_string()),
        Just("D:long section 99,m".to_string()),
        Just("D:long section at v = 1e308,m".to_string()),
        Just("D:reference line slope,m/m".to_string()),
        Just("#:KDBI".to_string()),
        Just("#:LRFI".to_string()),
        Just("**unused** 1e308     -1e308    ".to_string()),
        Just(" 3.4e38    -3.4e38   ".to_string()),
    ];
    prop_oneof![
        (0.0..1.0f64).prop_map(Mutation::Truncate),
        prop::collection::vec((0.0..1.0f64, any::<u8>()), 1..8).prop_map(Mutation::Flip),
        (0.0..1.0f64, line).prop_map(|(a, l)| Mutation::ReplaceLine(a, l)),
        (0.0..1.0f64).prop_map(Mutation::RemoveLine),
        (0.0..1.0f64).prop_map(Mutation::RepeatLine),
        (0.0..1.0f64, prop::collection::vec(any::<u8>(), 0..40)).prop_map(|(a, b)| Mutation::Insert(a, b)),
    ]
}

fn apply(src: &[u8], m: &Mutation, header_only: bool) -> Vec<u8> {
    // lines are mutated within the text part (the whole file, or the header of a binary file)
    let text_len =
        if header_only { src.windows(4).position(|w| w == b"$$$$").map_or(src.len(), |p| p + 81) } else { src.len() };
    let at = |a: f64, n: usize| ((a * n as f64) as usize).min(n.saturating_sub(1));
    let line_spans = || {
        let mut spans = Vec::new();
        let mut s = 0;
        for (i, &c) in src[..text_len].iter().enumerate() {
            if c == b'\n' {
                spans.push((s, i + 1));
                s = i + 1;
            }
        }
        spans
    };
    match m {
        Mutation::Truncate(a) => src[..at(*a, src.len() + 1)].to_vec(),
        Mutation::Flip(flips) => {
            let mut b = src.to_vec();
            if b.is_empty() {
                return b;
            }
            for (a, x) in flips {
                let i = at(*a, b.len());
                b[i] ^= x | 1;
            }
            b
        }
        Mutation::ReplaceLine(a, _) | Mutation::RemoveLine(a) | Mutation::RepeatLine(a) => {
            let spans = line_spans();
            if spans.is_empty() {
                return src.to_vec();
            }
            let (s, e) = spans[at(*a, spans.len())];
            let mid: Vec<u8> = match m {
                Mutation::ReplaceLine(_, l) => format!("{l}\n").into_bytes(),
                Mutation::RemoveLine(_) => Vec::new(),
                _ => [&src[s..e], &src[s..e]].concat(),
            };
            [&src[..s], &mid[..], &src[e..]].concat()
        }
        Mutation::Insert(a, bytes) => {
            let i = at(*a, src.len() + 1);
            [&src[..i], &bytes[..], &src[i..]].concat()
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(), failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_are_a_road_or_an_error(bytes in prop::collection::vec(any::<u8>(), 0..600)) {
        check_crg(&bytes);
        if let Err(e) = Profile::parse(&String::from_utf8_lossy(&bytes), "fuzz.csv") {
            check_error(&e, "fuzz.csv");
        }
    }

    #[test]
    fn arbitrary_text_after_a_valid_header_is_a_road_or_an_error(
        fmt in 0..4usize,
        tail in prop::collection::vec(prop_oneof![Just(b' '), Just(b'\n'), Just(b'*'), Just(b'1'), Just(b'.'), Just(b'e'), Just(b'-'), any::<u8>()], 0..400),
    ) {
        let src = &small_files()[fmt];
        let cut = src.windows(4).position(|w| w == b"$$$$").unwrap() + 81;
        check_crg(&[&src[..cut], &tail[..]].concat());
    }

    #[test]
    fn mutated_small_files_are_a_road_or_an_error(fmt in 0..4usize, m in prop::collection::vec(mutation(), 1..4)) {
        let mut b = small_files()[fmt].clone();
        for m in &m {
            b = apply(&b, m, false);
        }
        check_crg(&b);
    }

    #[test]
    fn mutated_handmade_file_is_a_road_or_an_error(m in prop::collection::vec(mutation(), 1..4)) {
        let mut b = handmade().to_vec();
        for m in &m {
            b = apply(&b, m, false);
        }
        check_crg(&b);
    }

    #[test]
    fn mutated_csv_profiles_are_a_profile_or_an_error(
        rows in prop::collection::vec((any::<f64>(), any::<f64>()), 0..20),
        m in prop::collection::vec(mutation(), 0..3),
    ) {
        let mut b = b"# fuzz\nx,z\n".to_vec();
        for (x, z) in rows {
            b.extend_from_slice(format!("{x},{z}\n").as_bytes());
        }
        for m in &m {
            b = apply(&b, m, false);
        }
        match Profile::parse(&String::from_utf8_lossy(&b), "fuzz.csv") {
            Ok(p) => {
                prop_assert!(p.x_start() < p.x_end());
                for x in [p.x_start(), p.x_end(), 0.5 * (p.x_start() + p.x_end()), -1e300, 1e300] {
                    prop_assert!(p.z(x).is_finite() || p.points().any(|(_, z)| z.abs() > 1e300));
                }
            }
            Err(e) => check_error(&e, "fuzz.csv"),
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: (cases() / 40).max(1), failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn mutated_belgian_block_is_a_road_or_an_error(m in prop::collection::vec(mutation(), 1..3)) {
        let mut b = belgian().to_vec();
        for m in &m {
            b = apply(&b, m, true);
        }
        check_crg(&b);
    }
}

/// A header declaring 10^12 cross sections is refused from the payload size before any of them
/// is allocated (this would need 10^12 · 342 · 4 bytes otherwise).
#[test]
fn a_header_declaring_a_trillion_points_is_refused_before_allocating() {
    let b = belgian();
    let key = b"reference_line_end_u     =  7.4000000000000000e+002";
    let i = b.windows(key.len()).position(|w| w == key).unwrap();
    let huge = [&b[..i], b"reference_line_end_u = 1e13".as_slice(), &b[i + key.len()..]].concat();
    let e = Crg::parse(&huge, "huge.crg").unwrap_err().to_string();
    assert!(e.starts_with("huge.crg: byte "), "{e}");
    assert!(e.contains("a binary payload of 1369440 bytes"), "{e}");
    // and a binary file copied as text (LF -> CRLF in the payload) is a size error too
    let start = b.windows(4).position(|w| w == b"$$$$").unwrap();
    let mut crlf = b[..start].to_vec();
    for &c in &b[start..] {
        if c == b'\n' {
            crlf.push(b'\r');
        }
        crlf.push(c);
    }
    let e = Crg::parse(&crlf, "copied.crg").unwrap_err().to_string();
    assert!(e.starts_with("copied.crg: byte 9881: a binary payload of "), "{e}");
}
