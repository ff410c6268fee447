//! Issue 5, part 2: a proptest fuzzer of the g2o / TORO reader
//! ([`cplsync::io::parse_graph`] / [`cplsync::io::parse_str`]), and bounded-memory tests of it.
//!
//! Inputs: random bytes; "token soup" lines built from record keywords, numbers (including NaN,
//! infinities, huge, tiny, negative and overflowing ids, malformed numbers) and assorted
//! whitespace; structured records with occasionally corrupted fields; and mutations of valid g2o
//! and TORO files (deleted, duplicated and swapped fields, truncated, duplicated, deleted and
//! swapped lines, CRLF, blank and comment lines, replaced tokens).
//!
//! Properties, for every input:
//! * the reader never panics;
//! * every error is [`Error::Parse`] with `1 <= line <= number of lines of the input`, or
//!   [`Error::InvalidGraph`];
//! * a graph that parses passes [`PoseGraph::validate`], and [`cplsync::solve`] on it (at most 60
//!   poses, so it is fast) returns `Ok` without panicking;
//! * a graph that parses round-trips exactly: parse -> `write_g2o` -> parse gives the same ids,
//!   the same measurements and information matrices bit for bit, the same gauge, and writing it
//!   again gives the same bytes.
//!
//! Every run is deterministic (a fixed ChaCha seed per property, no failure persistence); each
//! property prints how many inputs it executed. Together they execute 34 500 inputs (10 000
//! random byte strings, 10 000 token soups, 6000 structured files, 8000 mutated and 500 intact
//! valid files) in a few seconds (release build). Violations are collected by kind (with the
//! shortest input of each kind) rather than stopping at the first.
//!
//! Memory: a file of 10^6 edge lines (written to a temporary file at run time and deleted
//! afterwards) parses with a peak-RSS growth (`VmHWM`, reset through `/proc/self/clear_refs`)
//! far below 600 MB, and a 1 GiB single line, streamed lazily, is rejected after reading about
//! 1 MiB of it.

mod common;

use std::io::{BufReader, Read, Write};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use cplsync::io::{parse_graph, parse_str, read_graph, write_g2o, Format, MAX_LINE_BYTES};
use cplsync::{Error, Options, Pose, PoseGraph};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};

// ---------------------------------------------------------------------------------------------
// the properties
// ---------------------------------------------------------------------------------------------

/// Number of lines of an input as the reader counts them: LF-terminated segments, plus a last
/// unterminated one.
fn line_count(bytes: &[u8]) -> usize {
    let newlines = bytes.iter().filter(|&&b| b == b'\n').count();
    newlines + usize::from(!bytes.is_empty() && *bytes.last().unwrap() != b'\n')
}

fn bits(g: &PoseGraph) -> (Vec<u64>, Vec<(u64, u64, Vec<u64>)>, Option<u64>) {
    let edges = g
        .edges()
        .iter()
        .map(|e| {
            let mut v: Vec<u64> = [e.dx, e.dy, e.dtheta, e.kappa, e.tau].map(f64::to_bits).to_vec();
            v.extend(e.information.map(f64::to_bits));
            (g.ids()[e.i], g.ids()[e.j], v)
        })
        .collect();
    (g.ids().to_vec(), edges, g.fixed().map(|k| g.ids()[k]))
}

fn initial_bits(g: &PoseGraph) -> Vec<Option<[u64; 3]>> {
    g.initial().iter().map(|p| p.map(|p| [p.x.to_bits(), p.y.to_bits(), p.theta.to_bits()])).collect()
}

/// The round trip parse -> write_g2o -> parse, exactly.
fn check_round_trip(g: &PoseGraph) -> Result<(), TestCaseError> {
    let poses: Vec<Pose> = g.initial().iter().map(|p| p.unwrap_or(Pose::IDENTITY)).collect();
    let mut out = Vec::new();
    write_g2o(g, &poses, &mut out).map_err(|e| TestCaseError::fail(format!("write_g2o failed: {e}")))?;
    let text = String::from_utf8(out).map_err(|_| TestCaseError::fail("write_g2o wrote invalid UTF-8"))?;
    let (h, format) = parse_str(&text, "<written>")
        .map_err(|e| TestCaseError::fail(format!("the written file does not parse: {e}\n{text}")))?;
    prop_assert_eq!(format, Format::G2o);
    prop_assert_eq!(bits(&h), bits(g), "round trip changed the graph:\n{}", text);
    for (a, b) in initial_bits(g).iter().zip(initial_bits(&h)) {
        match a {
            Some(a) => prop_assert_eq!(Some(*a), b, "round trip changed an initial estimate"),
            None => prop_assert_eq!(b, Some([0, 0, 0]), "a pose without estimate is written as the identity"),
        }
    }
    let mut again = Vec::new();
    write_g2o(&h, &poses, &mut again).unwrap();
    prop_assert_eq!(again, text.into_bytes(), "writing the re-read graph gives other bytes");
    Ok(())
}

/// A violated property: its kind (for grouping) and the details.
type Violation = (String, String);

fn violation(kind: &str, detail: impl Into<String>) -> Violation {
    (kind.to_string(), detail.into())
}

fn panic_message(e: &(dyn std::any::Any + Send)) -> String {
    e.downcast_ref::<String>().cloned().or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string())).unwrap_or_default()
}

/// The properties every input must satisfy (module docs). Returns whether the input parsed.
fn check_input(bytes: &[u8], solved: &AtomicUsize) -> Result<bool, Violation> {
    let parsed = std::panic::catch_unwind(|| parse_graph(bytes, "<fuzz>"))
        .map_err(|e| violation("reader panicked", panic_message(&*e)))?;
    match parsed {
        Ok((g, _format)) => {
            if let Err(e) = g.validate() {
                return Err(violation("parsed graph fails validate()", e.to_string()));
            }
            check_round_trip(&g).map_err(|e| violation("round trip", e.to_string()))?;
            if g.n() <= 60 && g.m() <= 400 {
                let options = Options { threads: Some(1), ..Default::default() };
                let result = std::panic::catch_unwind(|| cplsync::solve(&g, &options))
                    .map_err(|e| violation("solve panicked", panic_message(&*e)))?;
                match result {
                    Ok(sol) => {
                        if sol.poses.len() != g.n()
                            || !sol.poses.iter().all(|p| p.x.is_finite() && p.y.is_finite() && p.theta.is_finite())
                        {
                            return Err(violation("solve returned bad poses", format!("{:?}", sol.poses)));
                        }
                        solved.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(e) => {
                        let kind = format!("solve error on an accepted graph: {}", e.to_string().chars().take(60).collect::<String>());
                        return Err(violation(&kind, e.to_string()));
                    }
                }
            }
            Ok(true)
        }
        Err(Error::Parse { line, source_name, message }) => {
            let lines = line_count(bytes);
            if source_name != "<fuzz>" || message.is_empty() {
                return Err(violation("parse error without source or message", format!("{source_name:?} {message:?}")));
            }
            if !(line >= 1 && line <= lines) {
                return Err(violation("parse error line out of range", format!("line {line} of {lines}: {message}")));
            }
            Ok(false)
        }
        Err(Error::InvalidGraph { source_name, message }) => {
            if source_name != "<fuzz>" {
                return Err(violation("graph error without source", message));
            }
            Ok(false)
        }
        Err(other) => Err(violation("unexpected error kind", format!("{other:?}"))),
    }
}

/// Runs the properties on `cases` inputs from `strategy`, deterministically, collecting every
/// violation (grouped by kind, with the shortest input of each kind) instead of stopping at the
/// first, then fails if there was any. Prints the counts.
fn fuzz<S: Strategy>(name: &str, seed: u8, cases: u32, strategy: S, to_bytes: impl Fn(&S::Value) -> Vec<u8>) {
    let config = Config {
        cases,
        failure_persistence: None,
        rng_algorithm: RngAlgorithm::ChaCha,
        ..Config::default()
    };
    let mut runner = TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &[seed; 32]));
    let executed = AtomicUsize::new(0);
    let parsed = AtomicUsize::new(0);
    let solved = AtomicUsize::new(0);
    // kind -> (count, shortest input, details)
    let found: Mutex<std::collections::BTreeMap<String, (usize, Vec<u8>, String)>> = Mutex::new(Default::default());
    let clock = Instant::now();
    let result = runner.run(&strategy, |value| {
        executed.fetch_add(1, Ordering::Relaxed);
        let bytes = to_bytes(&value);
        match check_input(&bytes, &solved) {
            Ok(true) => {
                parsed.fetch_add(1, Ordering::Relaxed);
            }
            Ok(false) => {}
            Err((kind, detail)) => {
                let mut found = found.lock().unwrap();
                let entry = found.entry(kind).or_insert((0, bytes.clone(), detail.clone()));
                entry.0 += 1;
                if bytes.len() < entry.1.len() {
                    entry.1 = bytes;
                    entry.2 = detail;
                }
            }
        }
        Ok(())
    });
    let found = found.into_inner().unwrap();
    println!(
        "{name}: {} executions, {} parsed, {} solved, {} violations of {} kinds, {:.2} s",
        executed.load(Ordering::Relaxed),
        parsed.load(Ordering::Relaxed),
        solved.load(Ordering::Relaxed),
        found.values().map(|v| v.0).sum::<usize>(),
        found.len(),
        clock.elapsed().as_secs_f64()
    );
    for (kind, (count, bytes, detail)) in &found {
        let text = String::from_utf8_lossy(bytes);
        let shown: String = text.chars().take(2000).collect();
        println!("  VIOLATION x{count}: {kind}\n    details: {}\n    shortest input ({} bytes):\n{shown}", detail.chars().take(400).collect::<String>(), bytes.len());
    }
    result.expect("the runner itself");
    assert!(found.is_empty(), "{name}: {} kinds of violations (see output)", found.len());
}

// ---------------------------------------------------------------------------------------------
// strategies
// ---------------------------------------------------------------------------------------------

const KEYWORDS: &[&str] = &[
    "VERTEX_SE2", "EDGE_SE2", "FIX", "VERTEX2", "EDGE2", "#", "#EDGE_SE2", "vertex_se2", "EDGE_SE3:QUAT",
    "VERTEX_XY", "EDGE_SE2_XY", "LANDMARK2", "EDGE_PRIOR_SE2", "EDGE_PRIOR_SE2_XY", "\u{feff}EDGE_SE2",
    "EDGE_SE2\u{0}", "ÉDGE",
];

const SPECIAL_NUMBERS: &[&str] = &[
    "nan", "NaN", "-nan", "inf", "-inf", "+inf", "infinity", "-Infinity", "1e308", "1.7976931348623157e308",
    "1e309", "-1e309", "1e400", "1e200", "1e150", "1e-150", "1e-320", "5e-324", "2.2250738585072014e-308",
    "-0", "-0.0", "0x10", "1.2.3", "18446744073709551615", "18446744073709551616", "99999999999999999999999999",
    "-1", "+1", "+0", "1_0", "1e", "e5", ".", ".5", "5.", "--1", "0.0", "00000000000000000000001", "١٢", "Ⅻ",
    "1e-5", "0.1e1", "1E3", "9007199254740993",
];

const SEPARATORS: &[&str] = &[" ", " ", " ", "  ", "\t", " \t ", "\r", "\u{a0}", "\u{3000}", "\u{b}", "\u{c}"];

const LINE_ENDS: &[&str] = &["\n", "\n", "\n", "\r\n", "\r\n", "", "\n\n"];

fn number() -> BoxedStrategy<String> {
    prop_oneof![
        4 => (0u64..12).prop_map(|v| v.to_string()),
        3 => (-10.0f64..10.0).prop_map(|v| format!("{v}")),
        1 => any::<f64>().prop_map(|v| format!("{v}")),
        1 => any::<f64>().prop_map(|v| format!("{v:e}")),
        1 => any::<u64>().prop_map(|v| v.to_string()),
        1 => any::<i64>().prop_map(|v| v.to_string()),
        2 => prop::sample::select(SPECIAL_NUMBERS).prop_map(String::from),
    ]
    .boxed()
}

fn join(tokens: &[String], seps: &[&str], end: &str) -> String {
    let mut s = String::new();
    for (k, t) in tokens.iter().enumerate() {
        if k > 0 {
            s.push_str(seps[k % seps.len()]);
        }
        s.push_str(t);
    }
    s.push_str(end);
    s
}

/// A line of random tokens: a keyword (usually) and up to 14 numbers.
fn soup_line() -> BoxedStrategy<String> {
    (
        prop::option::weighted(0.9, prop::sample::select(KEYWORDS)),
        prop::collection::vec(number(), 0..14),
        prop::collection::vec(prop::sample::select(SEPARATORS), 1..4),
        prop::sample::select(LINE_ENDS),
    )
        .prop_map(|(kw, nums, seps, end)| {
            let mut tokens: Vec<String> = kw.into_iter().map(String::from).collect();
            tokens.extend(nums);
            join(&tokens, &seps, end)
        })
        .boxed()
}

/// A record of the right shape whose fields are plausible, each occasionally corrupted.
fn structured_line(toro: bool) -> BoxedStrategy<String> {
    let id = prop_oneof![60 => (0u64..6).prop_map(|v| v.to_string()), 1 => number()];
    let value = prop_oneof![60 => (-3.0f64..3.0).prop_map(|v| format!("{v}")), 1 => number()];
    let diag = prop_oneof![60 => (0.01f64..1e3).prop_map(|v| format!("{v}")), 1 => number()];
    let off = prop_oneof![60 => (-1e-3f64..1e-3).prop_map(|v| format!("{v}")), 1 => number()];
    let (vertex, edge) = if toro { ("VERTEX2", "EDGE2") } else { ("VERTEX_SE2", "EDGE_SE2") };
    prop_oneof![
        2 => (id.clone(), value.clone(), value.clone(), value.clone())
            .prop_map(move |(i, x, y, t)| vec![vertex.to_string(), i, x, y, t]),
        6 => (id.clone(), id.clone(), value.clone(), value.clone(), value.clone(),
              (diag.clone(), off.clone(), off.clone(), diag.clone(), off.clone(), diag.clone()))
            .prop_map(move |(i, j, dx, dy, dt, (a, b, c, d, e, f))| {
                // g2o: I11 I12 I13 I22 I23 I33; TORO: I11 I12 I22 I33 I13 I23
                let info = if toro { vec![a, b, d, f, c, e] } else { vec![a, b, c, d, e, f] };
                let mut v = vec![edge.to_string(), i, j, dx, dy, dt];
                v.extend(info);
                v
            }),
        1 => id.clone().prop_map(|i| vec!["FIX".to_string(), i]),
        1 => Just(vec!["# comment".to_string()]),
        1 => Just(vec![String::new()]),
    ]
    .prop_flat_map(|tokens| {
        (Just(tokens), prop::collection::vec(prop::sample::select(SEPARATORS), 1..3), prop::sample::select(LINE_ENDS))
    })
    .prop_map(|(tokens, seps, end)| {
        // a missing line end only at the end of the file is harmless; elsewhere it merges lines,
        // which is one more mutation.
        join(&tokens, &seps, end)
    })
    .boxed()
}

// --- valid files and their mutations ---------------------------------------------------------

/// A valid g2o or TORO file of a random connected graph (common::generate), as lines.
fn valid_file(seed: u64, n: usize, toro: bool, vertices: bool, fix: bool) -> Vec<String> {
    let spec = common::Spec::new(n).noise(0.1, 0.1).initial(vertices).extra(n / 2, 1);
    let p = common::generate(seed, &spec);
    let mut g = p.graph;
    if fix {
        let id = g.ids()[g.n() / 2];
        g.fix(id);
    }
    if !toro {
        let poses: Vec<Pose> = g.initial().iter().map(|p| p.unwrap_or(Pose::IDENTITY)).collect();
        let mut out = Vec::new();
        write_g2o(&g, &poses, &mut out).unwrap();
        let text = String::from_utf8(out).unwrap();
        let mut lines: Vec<String> = text.lines().map(String::from).collect();
        if !vertices {
            lines.retain(|l| !l.starts_with("VERTEX_SE2"));
        }
        return lines;
    }
    let mut lines = Vec::new();
    if vertices {
        for (k, p) in g.initial().iter().enumerate() {
            let p = p.unwrap();
            lines.push(format!("VERTEX2 {} {} {} {}", g.ids()[k], p.x, p.y, p.theta));
        }
    }
    for e in g.edges() {
        let [i11, i12, i13, i22, i23, i33] = e.information;
        lines.push(format!(
            "EDGE2 {} {} {} {} {} {i11} {i12} {i22} {i33} {i13} {i23}",
            g.ids()[e.i],
            g.ids()[e.j],
            e.dx,
            e.dy,
            e.dtheta
        ));
    }
    lines
}

/// A position, reduced modulo the size of what it indexes.
type Ix = usize;

fn at(i: Ix, len: usize) -> usize {
    i % len.max(1)
}

#[derive(Clone, Debug)]
enum Mutation {
    DeleteField(Ix, Ix),
    DuplicateField(Ix, Ix),
    SwapFields(Ix, Ix, Ix),
    ReplaceField(Ix, Ix, String),
    TruncateLine(Ix, Ix),
    DeleteLine(Ix),
    DuplicateLine(Ix),
    SwapLines(Ix, Ix),
    InsertLine(Ix, String),
    JoinLines(Ix),
}

fn mutation() -> BoxedStrategy<Mutation> {
    let idx = any::<Ix>;
    prop_oneof![
        (idx(), idx()).prop_map(|(a, b)| Mutation::DeleteField(a, b)),
        (idx(), idx()).prop_map(|(a, b)| Mutation::DuplicateField(a, b)),
        (idx(), idx(), idx()).prop_map(|(a, b, c)| Mutation::SwapFields(a, b, c)),
        (idx(), idx(), number()).prop_map(|(a, b, t)| Mutation::ReplaceField(a, b, t)),
        (idx(), idx()).prop_map(|(a, b)| Mutation::TruncateLine(a, b)),
        idx().prop_map(Mutation::DeleteLine),
        idx().prop_map(Mutation::DuplicateLine),
        (idx(), idx()).prop_map(|(a, b)| Mutation::SwapLines(a, b)),
        (idx(), prop_oneof![Just(String::new()), Just("   \t".to_string()), Just("# note".to_string()), soup_line()])
            .prop_map(|(a, l)| Mutation::InsertLine(a, l.trim_end_matches(['\n', '\r']).to_string())),
        idx().prop_map(Mutation::JoinLines),
    ]
    .boxed()
}

fn apply(lines: &mut Vec<String>, m: &Mutation) {
    if lines.is_empty() {
        return;
    }
    let fields = |l: &str| l.split(' ').map(String::from).collect::<Vec<_>>();
    match m {
        Mutation::DeleteField(l, f) | Mutation::DuplicateField(l, f) | Mutation::ReplaceField(l, f, _) => {
            let k = at(*l, lines.len());
            let mut v = fields(&lines[k]);
            let i = at(*f, v.len());
            match m {
                Mutation::DeleteField(..) => {
                    v.remove(i);
                }
                Mutation::DuplicateField(..) => {
                    let t = v[i].clone();
                    v.insert(i, t);
                }
                Mutation::ReplaceField(_, _, t) => v[i] = t.clone(),
                _ => unreachable!(),
            }
            lines[k] = v.join(" ");
        }
        Mutation::SwapFields(l, a, b) => {
            let k = at(*l, lines.len());
            let mut v = fields(&lines[k]);
            let (i, j) = (at(*a, v.len()), at(*b, v.len()));
            v.swap(i, j);
            lines[k] = v.join(" ");
        }
        Mutation::TruncateLine(l, cut_at) => {
            let k = at(*l, lines.len());
            let cut = at(*cut_at, lines[k].len());
            lines[k].truncate(cut); // ASCII: every byte is a char boundary
        }
        Mutation::DeleteLine(l) => {
            lines.remove(at(*l, lines.len()));
        }
        Mutation::DuplicateLine(l) => {
            let k = at(*l, lines.len());
            let t = lines[k].clone();
            lines.insert(k, t);
        }
        Mutation::SwapLines(a, b) => {
            let (i, j) = (at(*a, lines.len()), at(*b, lines.len()));
            lines.swap(i, j);
        }
        Mutation::InsertLine(l, t) => {
            let k = at(*l, lines.len() + 1);
            lines.insert(k, t.clone());
        }
        Mutation::JoinLines(l) => {
            let k = at(*l, lines.len());
            if k + 1 < lines.len() {
                let next = lines.remove(k + 1);
                lines[k] = format!("{} {next}", lines[k]);
            }
        }
    }
}

#[derive(Clone, Debug)]
struct MutatedFile {
    seed: u64,
    n: usize,
    toro: bool,
    vertices: bool,
    fix: bool,
    mutations: Vec<Mutation>,
    crlf: bool,
    final_newline: bool,
}

impl MutatedFile {
    fn text(&self) -> String {
        let mut lines = valid_file(self.seed, self.n, self.toro, self.vertices, self.fix);
        for m in &self.mutations {
            apply(&mut lines, m);
        }
        let end = if self.crlf { "\r\n" } else { "\n" };
        let mut text = lines.join(end);
        if self.final_newline {
            text.push_str(end);
        }
        text
    }
}

fn mutated_file(max_mutations: usize) -> BoxedStrategy<MutatedFile> {
    (
        0u64..1_000_000,
        2usize..12,
        any::<bool>(),
        any::<bool>(),
        prop::bool::weighted(0.3),
        prop::collection::vec(mutation(), 0..=max_mutations),
        prop::bool::weighted(0.3),
        prop::bool::weighted(0.8),
    )
        .prop_map(|(seed, n, toro, vertices, fix, mutations, crlf, final_newline)| MutatedFile {
            seed,
            n,
            toro,
            vertices,
            fix: fix && !toro,
            mutations,
            crlf,
            final_newline,
        })
        .boxed()
}

// ---------------------------------------------------------------------------------------------
// the fuzz tests
// ---------------------------------------------------------------------------------------------

#[test]
fn fuzz_random_bytes() {
    // Mostly printable bytes, so that some lines get past the UTF-8 check.
    let byte = prop_oneof![
        3 => prop::sample::select(b" \t\r\n0123456789.-+eE#_".to_vec()),
        2 => 0x20u8..0x7f,
        1 => any::<u8>(),
    ];
    fuzz("random bytes", 1, 10_000, prop::collection::vec(byte, 0..600), |v| v.clone());
}

#[test]
fn fuzz_token_soup() {
    fuzz("token soup", 2, 10_000, prop::collection::vec(soup_line(), 0..30), |lines| lines.concat().into_bytes());
}

#[test]
fn fuzz_structured_records() {
    let file = any::<bool>().prop_flat_map(|toro| {
        prop::collection::vec(
            prop_oneof![40 => structured_line(toro), 1 => structured_line(!toro), 1 => soup_line()],
            0..16,
        )
    });
    fuzz("structured records", 3, 6000, file, |lines| lines.concat().into_bytes());
}

#[test]
fn fuzz_mutated_valid_files() {
    fuzz("mutated valid files", 4, 8000, mutated_file(4), |f| f.text().into_bytes());
}

/// Valid files (no mutation, but CRLF / missing final newline / TORO / vertices / FIX vary):
/// they must parse, and parse -> write_g2o -> parse must round-trip exactly (checked by
/// `check_input` for every parsed input).
#[test]
fn valid_files_parse_and_round_trip() {
    let config = Config { cases: 500, failure_persistence: None, rng_algorithm: RngAlgorithm::ChaCha, ..Config::default() };
    let mut runner = TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &[5; 32]));
    let executed = AtomicUsize::new(0);
    let solved = AtomicUsize::new(0);
    let result = runner.run(&mutated_file(0), |f| {
        executed.fetch_add(1, Ordering::Relaxed);
        let text = f.text();
        let (g, format) = parse_str(&text, "<fuzz>").map_err(|e| TestCaseError::fail(format!("valid file rejected: {e}\n{text}")))?;
        prop_assert_eq!(format, if f.toro { Format::Toro } else { Format::G2o });
        prop_assert!(g.n() == f.n);
        match check_input(text.as_bytes(), &solved) {
            Ok(parsed) => prop_assert!(parsed),
            Err((kind, detail)) => return Err(TestCaseError::fail(format!("{kind}: {detail}\n{text}"))),
        }
        Ok(())
    });
    println!(
        "valid files: {} executions, {} solved",
        executed.load(Ordering::Relaxed),
        solved.load(Ordering::Relaxed)
    );
    if let Err(e) = result {
        panic!("valid files: {e}");
    }
}

/// The mutation catalogue really produces errors of each kind on valid files (so the fuzzer is
/// not just re-testing valid input), and the line numbers point at the mutated line.
#[test]
fn single_mutations_are_caught_on_their_line() {
    // positions are reduced modulo the size, so the exact position can be given
    let ix = |k: usize, _len: usize| k;
    let lines = valid_file(7, 6, false, true, false);
    let edge_line = lines.iter().position(|l| l.starts_with("EDGE_SE2")).unwrap();
    let len = lines.len();
    let fields = lines[edge_line].split(' ').count();
    let cases: Vec<(Mutation, &str)> = vec![
        (Mutation::DeleteField(ix(edge_line, len), ix(4, fields)), "too few fields"),
        (Mutation::DuplicateField(ix(edge_line, len), ix(4, fields)), "too many fields"),
        (Mutation::ReplaceField(ix(edge_line, len), ix(3, fields), "nan".into()), "not a finite number"),
        (Mutation::ReplaceField(ix(edge_line, len), ix(1, fields), "-3".into()), "not a valid id"),
        (Mutation::ReplaceField(ix(edge_line, len), ix(6, fields), "-1".into()), "not positive definite"),
        (Mutation::TruncateLine(ix(edge_line, len), ix(20, lines[edge_line].len())), "too few fields"),
        (Mutation::DuplicateLine(ix(0, len)), "already defined on line 1"),
        (Mutation::InsertLine(ix(edge_line, len + 1), "EDGE_SE3:QUAT 1 2".into()), "unknown record type"),
    ];
    for (m, needle) in cases {
        let mut l = lines.clone();
        apply(&mut l, &m);
        let text = l.join("\n") + "\n";
        match parse_str(&text, "<m>") {
            Err(Error::Parse { line, message, .. }) => {
                let want = match m {
                    Mutation::DuplicateLine(_) => 2,
                    _ => edge_line + 1,
                };
                assert_eq!(line, want, "{m:?}: {message}");
                assert!(message.contains(needle), "{m:?}: {message:?} lacks {needle:?}");
            }
            other => panic!("{m:?}: expected a parse error, got {other:?}"),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// memory
// ---------------------------------------------------------------------------------------------

/// Memory tests measure process-wide peaks: run them one at a time.
static MEMORY: Mutex<()> = Mutex::new(());

/// A `/proc/self/status` field in kB.
fn status_kb(key: &str) -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with(key))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// Resets the peak RSS (VmHWM) to the current RSS (Linux >= 4.0); returns whether it worked.
fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// Deletes a file when dropped (also when the test fails).
struct TempFile(std::path::PathBuf);

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

#[test]
fn million_edge_file_parses_with_bounded_memory() {
    let _guard = MEMORY.lock().unwrap_or_else(|e| e.into_inner());
    const EDGES: usize = 1_000_000;
    let path = std::env::temp_dir().join(format!("cplsync-fuzz-million-{}.g2o", std::process::id()));
    let file = TempFile(path.clone());
    let clock = Instant::now();
    {
        let mut w = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
        for k in 0..EDGES {
            // a path 0 - 1 - ... with every 100th edge a loop closure
            let (i, j) = if k % 100 == 99 { (k - 50, k + 1) } else { (k, k + 1) };
            writeln!(w, "EDGE_SE2 {i} {j} 1.0625 -0.03125 0.015625 50 0.25 0.125 60 0.0625 70").unwrap();
        }
        w.flush().unwrap();
    }
    let bytes = std::fs::metadata(&path).unwrap().len();
    let write_seconds = clock.elapsed().as_secs_f64();
    let Some(rss_before) = status_kb("VmRSS:") else {
        println!("note: /proc/self/status not available; memory not measured");
        return;
    };
    let reset = reset_peak_rss();
    let hwm_before = status_kb("VmHWM:").unwrap();
    let clock = Instant::now();
    let (g, format) = read_graph(&path).expect("the file is valid");
    let parse_seconds = clock.elapsed().as_secs_f64();
    let hwm_after = status_kb("VmHWM:").unwrap();
    assert_eq!(format, Format::G2o);
    assert_eq!(g.m(), EDGES);
    assert_eq!(g.n(), EDGES + 1);
    let growth_mb = (hwm_after.saturating_sub(rss_before.max(if reset { hwm_before } else { 0 }))) as f64 / 1024.0;
    let per_edge = growth_mb * 1024.0 * 1024.0 / EDGES as f64;
    println!(
        "10^6 edge lines: file {:.1} MB written in {write_seconds:.2} s, parsed in {parse_seconds:.2} s; peak RSS growth \
         {growth_mb:.1} MB ({per_edge:.0} bytes/edge; VmHWM reset {})",
        bytes as f64 / 1e6,
        if reset { "ok" } else { "unavailable: growth is a lower bound" }
    );
    assert!(bytes > 55_000_000, "the file is about 60 MB");
    assert!(growth_mb < 600.0, "parsing 10^6 edges raised the peak RSS by {growth_mb:.0} MB");
    drop(g);
    drop(file);
    assert!(!path.exists(), "temporary file deleted");
}

/// A reader yielding `len` bytes of `byte` (after `prefix`) lazily, counting what is consumed.
struct LazyLine {
    prefix: Vec<u8>,
    byte: u8,
    remaining: u64,
    consumed: u64,
}

impl Read for LazyLine {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = if !self.prefix.is_empty() {
            let n = self.prefix.len().min(buf.len());
            buf[..n].copy_from_slice(&self.prefix[..n]);
            self.prefix.drain(..n);
            n
        } else {
            let k = (buf.len() as u64).min(self.remaining) as usize;
            buf[..k].fill(self.byte);
            self.remaining -= k as u64;
            k
        };
        self.consumed += n as u64;
        Ok(n)
    }
}

#[test]
fn gigabyte_line_is_rejected_quickly_without_allocating_it() {
    let _guard = MEMORY.lock().unwrap_or_else(|e| e.into_inner());
    const GIB: u64 = 1 << 30;
    for (prefix, want_line) in [
        (b"EDGE_SE2 0 1 ".to_vec(), 1usize),
        (b"EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n# ".to_vec(), 2),
        (Vec::new(), 1),
    ] {
        let reset = reset_peak_rss();
        let rss_before = status_kb("VmRSS:");
        let mut lazy = LazyLine { prefix, byte: b'7', remaining: GIB, consumed: 0 };
        let clock = Instant::now();
        let result = {
                let reader = BufReader::new(&mut lazy);
            parse_graph(reader, "<lazy>").map(|_| ())
        };
        let seconds = clock.elapsed().as_secs_f64();
        match result {
            Err(Error::Parse { line, message, .. }) => {
                assert_eq!(line, want_line, "{message}");
                assert!(message.contains("longer than"), "{message}");
            }
            other => panic!("a 1 GiB line was not rejected as too long: {other:?}"),
        }
        let growth_mb = match (rss_before, status_kb("VmHWM:")) {
            (Some(before), Some(after)) => after.saturating_sub(before) as f64 / 1024.0,
            _ => 0.0,
        };
        println!(
            "1 GiB line (error on line {want_line}): rejected after reading {:.2} MiB in {seconds:.3} s; peak RSS growth \
             {growth_mb:.1} MB (VmHWM reset {})",
            lazy.consumed as f64 / (1 << 20) as f64,
            if reset { "ok" } else { "unavailable" }
        );
        assert!(lazy.consumed <= (MAX_LINE_BYTES as u64 + 2) + (1 << 17), "read {} bytes of the line", lazy.consumed);
        assert!(seconds < 2.0, "took {seconds} s");
        assert!(growth_mb < 64.0, "peak RSS grew by {growth_mb:.1} MB");
    }
}

// ---------------------------------------------------------------------------------------------
// regressions found by the fuzzer (each is the smallest input of its kind)
// ---------------------------------------------------------------------------------------------

/// Either the reader rejects `text` with a parse error naming a line, or `solve` returns `Ok`
/// (certified when `want_certified`) without panicking.
fn assert_rejected_or_solved(text: &str, want_certified: bool) {
    match parse_str(text, "<regression>") {
        Err(Error::Parse { line, .. }) => assert!(line >= 1 && line <= line_count(text.as_bytes())),
        // Whole-graph problems (e.g. weights beyond double precision's range) have no line.
        Err(Error::InvalidGraph { message, .. }) => assert!(!message.is_empty()),
        Err(e) => panic!("unexpected error kind {e:?}"),
        Ok((g, _)) => {
            let options = Options { threads: Some(1), ..Default::default() };
            let result = std::panic::catch_unwind(|| cplsync::solve(&g, &options));
            match result {
                Err(e) => panic!("solve panicked on a graph the reader accepted: {}", panic_message(&*e)),
                Ok(Err(e)) => panic!("the reader accepted the graph but solve fails: {e}"),
                Ok(Ok(sol)) => {
                    if want_certified {
                        assert!(sol.report.certified, "not certified: {:?}", sol.report.lambda_min);
                    }
                }
            }
        }
    }
}

/// **Fails (bug):** `dy = 1e160` is finite, so the reader accepts it, but $\tau|t|^2$ overflows to
/// infinity in the data matrix and `solve` fails with `Numerical("Q + delta I is not positive
/// definite")` (CLI: exit 1, "internal numerical failure") instead of a parse error naming line 1.
#[test]
fn regression_overflowing_translation_is_rejected_on_its_line() {
    assert_rejected_or_solved("EDGE_SE2 0 1 1 1e160 0 1 0 0 1 0 1\nEDGE_SE2 1 2 1 0 0 1 0 0 1 0 1\n", false);
}

/// **Fails (bug, panic):** an overflowing measurement (dy = 1.2e227) in a loopy graph makes the
/// data non-finite; the preconditioner's factorization does not detect it, the verification's
/// bisection never finds a factorizable shift, gives up after 200 factorizations
/// (`verify.rs`, `while !hi_factored`), and then runs Lanczos on an unfactored matrix:
/// `SparseLlt::solve_in_place before a successful factor` (linalg.rs) panics.
#[test]
fn regression_overflowing_translation_does_not_panic() {
    let text = "\
EDGE2 45 52 -2.0334113779140384 -0.05522104227743068 0.3638148878979936 1.4902931841291425 -0.3641008710063297 0.28389740929074003 0.32156408711142537 -0.10123809865371183 0
EDGE2 31 10 -0.825063324157261 1.2242460003618937e227 0.6449483298623162 0.9952581517042962 -0.08842508333969736 0.1557268021033053 1.4551488707840703 -0.8173758399884168 0
EDGE2 38 24 -1.243759912365989 -0.2740288968058174 -0.23927155610781237 7.726732470978328 0 7.726732470978328 0.5857269444976876 0 0
EDGE2 24 31 0.37952222194180013 1.543577976565188 -2.3229329411101345 44.887080847274255 0 44.887080847274255 9.366081314181093 0 0
EDGE2 45 10 0.3347408913192085 0.09365768446894752 -1.5253496446226789 8.368097171134657 -2.0219762239362074 6.197578484238436 23.791526677270245 -7.017388387360286 0
EDGE2 17 52 -1.0695212793076563 -0.5578064553647084 0.8814808600964448 0.7946286952625777 0.23036379692811765 1.0809327440677556 0.05571403127510451 0.10526859723535889 0
EDGE2 17 38 3.2940361700854326 -1.4545608109640205 0.4966097742451256 1.1690479078593552 0 1.1690479078593552 0.869180023759875 0 0
EDGE2 38 3 1.1819054679076424 0.1983949632016952 1.151664722580093 47.02134177825533 0 47.02134177825533 0.31150624019540935 0 0
EDGE2 45 17 -0.696399774341512 0.1860236787554238 -0.5786694845779251 4.772560859157617 0.8341373619279074 3.383824943018972 18.375715050864894 8.705277332311832 0
";
    // Rejecting the overflowing line is the right answer; solving without a panic would do.
    let g = match parse_str(text, "<regression>") {
        Err(cplsync::Error::Parse { line, .. }) => {
            assert_eq!(line, 2, "rejected, but on the wrong line");
            return;
        }
        Err(e) => panic!("unexpected error {e}"),
        Ok((g, _)) => g,
    };
    let result = std::panic::catch_unwind(|| cplsync::solve(&g, &Options { threads: Some(1), ..Default::default() }));
    match result {
        Err(e) => panic!("solve panicked: {}", panic_message(&*e)),
        Ok(r) => println!("solve returned {:?}", r.map(|s| s.report.certified)),
    }
}

/// **Fails (bug):** a three-pose *path* (a tree: f* = 0, solvable by propagation) whose rotation
/// weights are 2e19 and 2 (I33 = 1e19 and 1). The reader accepts it; `solve` fails with
/// `Numerical("the rotational Laplacian of the chordal initialization is not positive
/// definite")`: with the last pose anchored, the weak edge's weight is lost in
/// (2e19 + 2) - 2e19 (init.rs). Anchoring the pose of largest weighted degree (here the middle
/// one) would factor exactly; alternatively reject weight ratios beyond ~1e15 at read time.
#[test]
fn regression_tree_with_extreme_rotation_weight_ratio() {
    assert_rejected_or_solved("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1e19\nEDGE_SE2 1 2 1 0 0.5 1 0 0 1 0 1\n", true);
}

/// **Fails (bug):** the same with translation weights (I11 = I22 = 1e19 on one edge):
/// `Numerical("the reduced translational Laplacian is not positive definite")` (problem.rs).
#[test]
fn regression_tree_with_extreme_translation_weight_ratio() {
    assert_rejected_or_solved(
        "EDGE_SE2 0 1 1 0 0 1e19 0 0 1e19 0 1\nEDGE_SE2 1 2 1 0 0.5 1 0 0 1 0 1\nEDGE_SE2 2 3 1 0 0.5 1 0 0 1 0 1\n",
        true,
    );
}

/// **Fails (minor bug):** the "not positive definite" message prints the information matrix
/// with `{}` (graph.rs, `edge_weights`), so entries like 1e-300 become 300-digit decimals and
/// the one-line error is ~1000 characters long; tokens elsewhere are shortened to 40 characters
/// (`show` in io/read.rs). Printing with `{:e}` (or the writer's `Exact`) fixes it.
#[test]
fn regression_error_messages_stay_short_for_extreme_numbers() {
    for text in [
        "EDGE_SE2 0 1 1 0 0 1e-300 0 0 1e-300 0 1e-300\n",
        "EDGE_SE2 0 1 1 0 0 -1e300 0 0 1e300 0 1\n",
    ] {
        let e = parse_str(text, "<t>").unwrap_err();
        assert!(matches!(e, Error::Parse { line: 1, .. }), "{e:?}");
        let len = e.to_string().len();
        assert!(len < 300, "error message of {len} characters: {e}");
    }
}
