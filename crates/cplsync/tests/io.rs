//! Integration tests of the g2o / TORO readers and the writers.

use std::collections::BTreeSet;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use cplsync::io::{
    check_writable, parse_graph, parse_poses, parse_str, read_graph, read_poses, write_atomic,
    write_g2o, Format, MAX_LINE_BYTES,
};
use cplsync::{Edge, Error, Pose, PoseGraph, Weights};

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/");

fn data(path: &str) -> PathBuf {
    Path::new(DATA).join(path)
}

fn read_text(path: &str) -> String {
    fs::read_to_string(data(path)).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// A fresh, empty scratch directory for one test.
fn scratch_dir(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("cplsync-io-{}-{test}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    dir
}

fn dir_entries(dir: &Path) -> BTreeSet<String> {
    fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect()
}

fn pose_bits(p: &Pose) -> [u64; 3] {
    [p.x.to_bits(), p.y.to_bits(), p.theta.to_bits()]
}

/// An edge as exact bits, with its endpoints as user ids.
fn edge_bits(g: &PoseGraph, e: &Edge) -> (u64, u64, Vec<u64>) {
    let mut v: Vec<u64> = [e.dx, e.dy, e.dtheta, e.kappa, e.tau].map(f64::to_bits).to_vec();
    v.extend(e.information.map(f64::to_bits));
    (g.ids()[e.i], g.ids()[e.j], v)
}

fn all_edge_bits(g: &PoseGraph) -> Vec<(u64, u64, Vec<u64>)> {
    g.edges().iter().map(|e| edge_bits(g, e)).collect()
}

fn initial_bits(g: &PoseGraph) -> Vec<Option<[u64; 3]>> {
    g.initial().iter().map(|p| p.as_ref().map(pose_bits)).collect()
}

fn parse_err(text: &str) -> Error {
    match parse_str(text, "<test>") {
        Ok(_) => panic!("expected an error for {text:?}"),
        Err(e) => e,
    }
}

/// Asserts that `e` is a parse error on `line` whose message contains `needle`.
fn assert_parse_error(e: &Error, line: usize, needle: &str) {
    match e {
        Error::Parse { line: l, message, .. } => {
            assert_eq!(*l, line, "wrong line in {e}");
            assert!(message.contains(needle), "{e:?} does not contain {needle:?}");
        }
        other => panic!("expected a parse error on line {line}, got {other:?}"),
    }
}

// ---------------------------------------------------------------------------------------------
// Benchmark datasets

#[test]
fn benchmark_datasets_read_with_reference_sizes() {
    // (name, n, m, has VERTEX_SE2 lines), n and m from REFERENCE.tsv.
    let table = [
        ("CSAIL", 1045, 1172, false),
        ("MIT", 808, 827, true),
        ("intel", 1728, 2512, true),
        ("manhattan", 3500, 5453, false),
        ("M3500", 3500, 5453, true),
        ("kitti_05", 2761, 2826, false),
        ("city10000", 10000, 20687, true),
        // Landmark graphs (CPL-SLAM's LANDMARK2): n = poses + landmarks, m = all measurements.
        ("victoriaPark", 7120, 10608, false),
        ("cityTrees10000", 10100, 14442, false),
    ];
    for (name, n, m, has_vertices) in table {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../data/{name}.g2o"));
        let (g, format) = read_graph(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(format, Format::G2o, "{name}");
        let counts = (g.n() + g.landmark_count(), g.m() + g.observations().len());
        assert_eq!(counts, (n, m), "{name}: (n, m)");
        assert_eq!(g.name(), path.display().to_string());
        let with_initial = g.initial().iter().filter(|p| p.is_some()).count();
        assert_eq!(with_initial, if has_vertices { n } else { 0 }, "{name}: initial estimates");
        assert_eq!(g.connected_components(), 1, "{name}");
        // Ids are 0..n-1 in the pose graphs, first seen in increasing order (victoriaPark's
        // poses and landmarks share one counter).
        if g.landmark_count() == 0 {
            assert!(g.ids().iter().enumerate().all(|(k, &id)| id == k as u64), "{name}: ids");
        }
    }
    // The table above agrees with the reference file shipped with the datasets.
    let reference = fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/REFERENCE.tsv")).unwrap();
    let rows: Vec<(String, usize, usize)> = reference
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("dataset"))
        .map(|l| {
            let f: Vec<&str> = l.split('\t').collect();
            (f[0].to_string(), f[1].parse().unwrap(), f[2].parse().unwrap())
        })
        .collect();
    assert_eq!(rows.len(), table.len());
    for (name, n, m, _) in table {
        assert!(rows.contains(&(name.to_string(), n, m)), "{name} not in REFERENCE.tsv");
    }
}

// ---------------------------------------------------------------------------------------------
// Weights and formats

#[test]
fn kappa_and_tau_from_a_non_diagonal_information_matrix() {
    // I_xy = [[4 1] [1 3]]: det 11, tr(inv) = 7/11, so tau = 22/7; kappa = 2 * 7.
    let text = "EDGE_SE2 0 1 1 0.1 0.5 4 1 0.5 3 0.25 7\n";
    let (g, _) = parse_str(text, "<test>").unwrap();
    let e = &g.edges()[0];
    assert_eq!(e.information, [4.0, 1.0, 0.5, 3.0, 0.25, 7.0]);
    assert_eq!(e.kappa, 14.0);
    assert!((e.tau - 22.0 / 7.0).abs() < 1e-14, "tau = {}", e.tau);
    assert_eq!((e.dx, e.dy, e.dtheta), (1.0, 0.1, 0.5));
}

#[test]
fn toro_file_gives_the_same_edges_as_the_equivalent_g2o_file() {
    let (g2o, f1) = read_graph(&data("good/small.g2o")).unwrap();
    let (toro, f2) = read_graph(&data("good/small_toro.graph")).unwrap();
    assert_eq!((f1, f2), (Format::G2o, Format::Toro));
    assert_eq!(g2o.ids(), toro.ids());
    assert_eq!(all_edge_bits(&g2o), all_edge_bits(&toro));
    assert_eq!(initial_bits(&g2o), initial_bits(&toro));
    // The conversion really reorders: the first edge is I11 I12 I13 I22 I23 I33 = 4 1 0.5 3 0.25 7.
    assert_eq!(toro.edges()[0].information, [4.0, 1.0, 0.5, 3.0, 0.25, 7.0]);
    assert_eq!(g2o.fixed(), Some(0));
    assert_eq!(toro.fixed(), None);
}

#[test]
fn format_is_detected_from_the_first_record() {
    let toro = "# comment\nEDGE2 0 1 1 0 0 1 0 1 1 0 0\n";
    assert_eq!(parse_str(toro, "<t>").unwrap().1, Format::Toro);
    let g2o = "\nFIX 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n";
    assert_eq!(parse_str(g2o, "<t>").unwrap().1, Format::G2o);
    // FIX is a g2o record: not allowed in a TORO file.
    let e = parse_err("EDGE2 0 1 1 0 0 1 0 1 1 0 0\nFIX 0\n");
    assert_parse_error(&e, 2, "mixed formats");
}

// ---------------------------------------------------------------------------------------------
// Ids, round trip

#[test]
fn ids_poses_and_edges_round_trip_bitwise_through_write_g2o() {
    let (g, _) = read_graph(&data("good/small.g2o")).unwrap();
    assert_eq!(g.ids(), [5, 17, 1_000_000, u64::MAX]);
    assert_eq!((g.n(), g.m()), (4, 5));
    // Awkward values really were read exactly.
    let last = &g.edges()[3];
    assert_eq!(last.dx.to_bits(), 5e-324_f64.to_bits());
    assert_eq!(last.dy, 1e20);
    let p3 = g.initial()[3].unwrap();
    assert_eq!(p3.y.to_bits(), (-0.0_f64).to_bits());

    let poses: Vec<Pose> = g.initial().iter().map(|p| p.unwrap()).collect();
    let mut out = Vec::new();
    write_g2o(&g, &poses, &mut out).unwrap();
    let text = String::from_utf8(out).unwrap();
    let (h, format) = parse_str(&text, "<written>").unwrap();
    assert_eq!(format, Format::G2o);
    assert_eq!(h.ids(), g.ids());
    assert_eq!(initial_bits(&h), initial_bits(&g));
    assert_eq!(all_edge_bits(&h), all_edge_bits(&g));
    assert_eq!(h.fixed(), g.fixed());
    // Writing the re-read graph gives the same text.
    let mut again = Vec::new();
    write_g2o(&h, &poses, &mut again).unwrap();
    assert_eq!(String::from_utf8(again).unwrap(), text);
}

#[test]
fn write_g2o_writes_the_given_poses_and_extreme_values_exactly() {
    let (g, _) = read_graph(&data("good/small.g2o")).unwrap();
    let poses = [
        Pose { x: 0.1 + 0.2, y: -1e300, theta: f64::MIN_POSITIVE },
        Pose { x: 1e-7, y: 123456.789, theta: -std::f64::consts::PI },
        Pose { x: 5e-324, y: f64::MAX, theta: 1e16 },
        Pose { x: -0.0, y: 2.0_f64.sqrt(), theta: f64::from_bits(1e16_f64.to_bits() - 1) },
    ];
    let mut out = Vec::new();
    write_g2o(&g, &poses, &mut out).unwrap();
    let text = String::from_utf8(out).unwrap();
    assert!(text.lines().all(|l| l.len() < 400), "numbers are written compactly:\n{text}");
    assert!(text.starts_with("VERTEX_SE2 5 "));
    assert_eq!(text.lines().nth(4), Some("FIX 5"));
    let read = parse_poses(text.as_bytes(), "<written>").unwrap();
    assert_eq!(read.len(), 4);
    for ((id, p), (&want_id, want)) in read.iter().zip(g.ids().iter().zip(&poses)) {
        assert_eq!(*id, want_id);
        assert_eq!(pose_bits(p), pose_bits(want), "pose {id}");
    }
}

#[test]
fn write_g2o_rejects_wrong_pose_count_and_non_finite_poses() {
    let (g, _) = read_graph(&data("good/small.g2o")).unwrap();
    let mut out = Vec::new();
    let e = write_g2o(&g, &[Pose::IDENTITY; 3], &mut out).unwrap_err();
    assert!(matches!(e, Error::InvalidGraph { .. }), "{e:?}");
    let mut poses = [Pose::IDENTITY; 4];
    poses[2].theta = f64::NAN;
    let e = write_g2o(&g, &poses, &mut out).unwrap_err();
    assert!(matches!(&e, Error::InvalidGraph { message, .. } if message.contains("1000000")));
    assert!(out.is_empty(), "nothing is written on error");
}

#[test]
fn non_contiguous_unsorted_ids_map_to_indices_in_order_of_first_appearance() {
    let text = "\
VERTEX_SE2 42 0 0 0
EDGE_SE2 7 1000 1 0 0 1 0 0 1 0 1
VERTEX_SE2 1000 1 0 0
EDGE_SE2 42 7 1 0 0 1 0 0 1 0 1
EDGE_SE2 1000 3 1 0 0 1 0 0 1 0 1
FIX 3
";
    let (g, _) = parse_str(text, "<test>").unwrap();
    assert_eq!(g.ids(), [42, 7, 1000, 3]);
    assert_eq!(g.index_of(3), Some(3));
    let pairs: Vec<(usize, usize)> = g.edges().iter().map(|e| (e.i, e.j)).collect();
    assert_eq!(pairs, [(1, 2), (0, 1), (2, 3)]);
    assert_eq!(g.fixed(), Some(3));
    assert!(g.initial()[0].is_some() && g.initial()[1].is_none() && g.initial()[2].is_some());
}

// ---------------------------------------------------------------------------------------------
// Lexical details

#[test]
fn blank_lines_do_not_duplicate_edges_and_parallel_edges_are_kept() {
    let text = "\
EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1

EDGE_SE2 1 2 1 0 0 1 0 0 1 0 1
   \t
EDGE_SE2 1 2 1.1 0 0 1 0 0 1 0 1


";
    let (g, _) = parse_str(text, "<test>").unwrap();
    assert_eq!(g.m(), 3);
    assert_eq!(g.n(), 3);
    assert_eq!(g.edges()[1].dx, 1.0);
    assert_eq!(g.edges()[2].dx, 1.1);
}

#[test]
fn crlf_file_parses_identically_to_lf() {
    let lf = read_text("good/small.g2o");
    assert!(!lf.contains('\r'));
    let crlf = lf.replace('\n', "\r\n");
    let (a, _) = parse_str(&lf, "<lf>").unwrap();
    let (b, _) = parse_str(&crlf, "<crlf>").unwrap();
    assert_eq!(a.ids(), b.ids());
    assert_eq!(all_edge_bits(&a), all_edge_bits(&b));
    assert_eq!(initial_bits(&a), initial_bits(&b));
    assert_eq!(a.fixed(), b.fixed());
    // Line numbers are the same too.
    let bad = "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\r\n\r\nEDGE_SE2 1 2 x 0 0 1 0 0 1 0 1\r\n";
    assert_parse_error(&parse_err(bad), 3, "field 'dx'");
}

#[test]
fn whitespace_comments_and_byte_order_mark_are_accepted() {
    let text =
        "\u{feff}# header\n  # indented comment\n\tEDGE_SE2\t0  1\t 1 0 0   1 0 0 1 0 1   \n";
    let (g, _) = parse_str(text, "<test>").unwrap();
    assert_eq!(g.m(), 1);
}

#[test]
fn every_spelling_of_nan_and_infinity_is_rejected_naming_the_field() {
    for spelling in ["nan", "NaN", "-nan", "inf", "-inf", "+inf", "INF", "infinity", "-Infinity"] {
        let text = format!("EDGE_SE2 0 1 1 {spelling} 0 1 0 0 1 0 1\n");
        assert_parse_error(&parse_err(&text), 1, "field 'dy'");
        let text = format!("VERTEX_SE2 0 0 0 {spelling}\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n");
        assert_parse_error(&parse_err(&text), 1, "field 'theta': '");
        let text = format!("EDGE2 0 1 1 0 0 1 0 1 1 {spelling} 0\n");
        let e = parse_err(&text);
        assert_parse_error(&e, 1, "field 'I13'");
        assert_parse_error(&e, 1, "not a finite number");
    }
}

#[test]
fn bad_ids_are_rejected_naming_the_line() {
    for id in ["-1", "1.5", "abc", "1e3", "18446744073709551616", "0x10", ""] {
        let text = format!("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 1 {id} 1 0 0 1 0 0 1 0 1\n");
        let e = parse_err(&text);
        let Error::Parse { line, .. } = e else { panic!("{e:?}") };
        assert_eq!(line, 2, "id {id:?}: {e}");
    }
    let e = parse_err("FIX 18446744073709551616\n");
    assert_parse_error(&e, 1, "too large");
    let (g, _) = parse_str("EDGE_SE2 0 18446744073709551615 1 0 0 1 0 0 1 0 1\n", "<t>").unwrap();
    assert_eq!(g.ids(), [0, u64::MAX]);
}

#[test]
fn error_messages_name_the_source() {
    let e = parse_err("EDGE_SE2 0 1\n");
    assert_eq!(
        e.to_string(),
        "<test>:1: too few fields: EDGE_SE2 expects 11 fields after the record type \
         (i j dx dy dtheta I11 I12 I13 I22 I23 I33), found 2; is the line truncated?"
    );
    let e = read_graph(&data("bad/nan.g2o")).unwrap_err();
    assert!(e.to_string().starts_with(&format!("{}:4: ", data("bad/nan.g2o").display())), "{e}");
}

// ---------------------------------------------------------------------------------------------
// The bad-input catalogue

/// Where an error is expected: a parse error on a line, or a whole-graph error.
#[derive(Debug)]
enum At {
    Line(usize),
    Graph,
}

const BAD_INPUTS: &[(&str, At, &str)] = &[
    ("truncated_line.g2o", At::Line(5), "too few fields: EDGE_SE2 expects 11 fields"),
    ("truncated_toro.graph", At::Line(2), "EDGE2 expects 11 fields after the record type (i j dx dy dtheta I11 I12 I22 I33 I13 I23), found 10"),
    ("extra_field.g2o", At::Line(4), "too many fields"),
    ("trailing_comment.g2o", At::Line(5), "comments are only allowed on lines of their own"),
    ("unknown_token.g2o", At::Line(1), "unknown record type 'VERTEX_SE3:QUAT'"),
    ("nan.g2o", At::Line(4), "field 'dx': 'nan' is not a finite number"),
    ("inf.g2o", At::Line(6), "field 'I33': 'inf' is not a finite number"),
    ("bad_number.g2o", At::Line(2), "field 'x': '1.2.3' is not a number"),
    ("negative_information.g2o", At::Line(5), "not positive definite"),
    ("singular_information.g2o", At::Line(5), "not positive definite"),
    ("id_overflow.g2o", At::Line(4), "field 'j': id '99999999999999999999' is too large"),
    ("negative_id.g2o", At::Line(1), "field 'id': '-1' is not a valid id"),
    ("fractional_id.g2o", At::Line(5), "field 'j': '1.5' is not a valid id"),
    ("self_loop.g2o", At::Line(6), "self-loop on pose 2"),
    ("disconnected.g2o", At::Graph, "disconnected: pose 0 and pose 2 are not connected by any chain of measurements (2 connected components"),
    ("empty.g2o", At::Graph, "contains no pose-graph records"),
    ("only_comments.g2o", At::Graph, "contains no pose-graph records"),
    ("only_vertices.g2o", At::Graph, "the graph has no measurements (3 poses, 0 edges)"),
    ("binary_garbage.g2o", At::Line(1), "the gzip-compressed input is corrupt or truncated"),
    ("mixed_formats.g2o", At::Line(4), "mixed formats: EDGE_SE2 is a g2o record, but the file was detected as TORO from line 1"),
    ("duplicate_vertex.g2o", At::Line(6), "vertex 1 is already defined on line 2"),
];

#[test]
fn bad_input_catalogue() {
    for (file, at, needle) in BAD_INPUTS {
        let path = data(&format!("bad/{file}"));
        let err = match read_graph(&path) {
            Ok((g, _)) => panic!("{file}: accepted ({} poses, {} edges)", g.n(), g.m()),
            Err(e) => e,
        };
        assert!(err.is_input_error(), "{file}: {err:?}");
        let (source, message) = match (&err, at) {
            (Error::Parse { source_name, line, message }, At::Line(want)) => {
                assert_eq!(line, want, "{file}: wrong line in {err}");
                (source_name, message)
            }
            (Error::InvalidGraph { source_name, message }, At::Graph) => (source_name, message),
            _ => panic!("{file}: expected an error at {at:?}, got {err:?}"),
        };
        assert_eq!(*source, path.display().to_string(), "{file}");
        assert!(message.contains(needle), "{file}: {message:?} does not contain {needle:?}");
    }
}

#[test]
fn bad_input_catalogue_is_complete() {
    let listed: BTreeSet<String> = BAD_INPUTS.iter().map(|(f, _, _)| f.to_string()).collect();
    let mut on_disk = dir_entries(&data("bad"));
    on_disk.remove(".gitattributes");
    assert_eq!(listed, on_disk);
}

#[test]
fn overlong_lines_are_rejected_without_reading_them_whole() {
    // A 2 MiB single line.
    let line = "EDGE_SE2 ".to_string() + &"1 ".repeat(1 << 20);
    assert_parse_error(&parse_err(&line), 1, "longer than");
    // An endless line: terminates only because the reader is bounded.
    let endless = std::io::BufReader::new(std::io::repeat(b'7'));
    let e = parse_graph(endless, "<endless>").err().unwrap();
    assert_parse_error(&e, 1, "longer than 1048576 bytes");
    // On a later line.
    let text = format!("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n\n#{}\n", "x".repeat(MAX_LINE_BYTES));
    assert_parse_error(&parse_err(&text), 3, "longer than");
    // Exactly at the limit (with CRLF) is fine.
    let text = format!("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\r\n#{}\r\n", "x".repeat(MAX_LINE_BYTES - 1));
    assert_eq!(parse_str(&text, "<t>").unwrap().0.m(), 1);
}

#[test]
fn garbage_after_valid_lines_is_reported_on_its_line() {
    let mut bytes = b"EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n".to_vec();
    bytes.extend([0xc3, 0x28, b'\n']);
    let e = parse_graph(&bytes[..], "<bytes>").err().unwrap();
    assert_parse_error(&e, 2, "not valid UTF-8");
    // Valid UTF-8 but not a record: the token is escaped and shortened in the message.
    let text = format!("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n\u{0}\u{7}{}\n", "z".repeat(1000));
    let e = parse_err(&text);
    assert_parse_error(&e, 2, "unknown record type '\\0\\u{7}zzz");
    assert!(e.to_string().len() < 300, "{e}");
}

#[test]
fn missing_file_is_an_io_error_naming_the_path() {
    let path = data("good/does-not-exist.g2o");
    match read_graph(&path) {
        Err(Error::Io { path: p, .. }) => assert_eq!(p, path),
        other => panic!("{other:?}"),
    }
    assert!(matches!(read_poses(&path), Err(Error::Io { path: p, .. }) if p == path));
}

// ---------------------------------------------------------------------------------------------
// Poses

#[test]
fn parse_poses_reads_vertices_in_file_order_and_ignores_edges() {
    let poses = read_poses(&data("good/small.g2o")).unwrap();
    let ids: Vec<u64> = poses.iter().map(|(id, _)| *id).collect();
    assert_eq!(ids, [5, 17, 1_000_000, u64::MAX]);
    assert_eq!(poses[1].1, Pose { x: 1.0000000000000002, y: -0.1, theta: 0.5 });
    assert_eq!(read_poses(&data("good/small_toro.graph")).unwrap(), poses);

    let text = "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nVERTEX_SE2 9 1 2 3\nVERTEX_SE2 3 4 5 6\nFIX 9\n";
    let poses = parse_poses(text.as_bytes(), "<t>").unwrap();
    assert_eq!(
        poses,
        [(9, Pose { x: 1.0, y: 2.0, theta: 3.0 }), (3, Pose { x: 4.0, y: 5.0, theta: 6.0 })]
    );

    let e = parse_poses("VERTEX_SE2 1 0 0 0\nVERTEX_SE2 1 0 0 0\n".as_bytes(), "<t>").unwrap_err();
    assert_parse_error(&e, 2, "already defined on line 1");
    let e = parse_poses("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n".as_bytes(), "<t>").unwrap_err();
    assert!(matches!(e, Error::InvalidGraph { .. }), "{e:?}");
    let e = parse_poses("VERTEX_SE2 1 0 nan 0\n".as_bytes(), "<t>").unwrap_err();
    assert_parse_error(&e, 1, "field 'y'");
}

// ---------------------------------------------------------------------------------------------
// Atomic writing

#[test]
fn write_atomic_replaces_the_file_and_leaves_no_temporary() {
    let dir = scratch_dir("replace");
    let path = dir.join("out.g2o");
    fs::write(&path, "old\n").unwrap();
    let (g, _) = read_graph(&data("good/small.g2o")).unwrap();
    let poses: Vec<Pose> = g.initial().iter().map(|p| p.unwrap()).collect();
    write_atomic(&path, |out| write_g2o(&g, &poses, out)).unwrap();
    assert_eq!(dir_entries(&dir), BTreeSet::from(["out.g2o".to_string()]));
    let (h, _) = read_graph(&path).unwrap();
    assert_eq!(all_edge_bits(&h), all_edge_bits(&g));
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn write_atomic_leaves_an_existing_file_untouched_on_error() {
    let dir = scratch_dir("error");
    let path = dir.join("result.g2o");
    fs::write(&path, "precious\n").unwrap();
    let e = write_atomic(&path, |out| {
        out.write_all(b"partial content").unwrap();
        Err(Error::Numerical("solver failed".into()))
    })
    .unwrap_err();
    assert!(matches!(e, Error::Numerical(_)), "{e:?}");
    assert_eq!(fs::read_to_string(&path).unwrap(), "precious\n");
    assert_eq!(dir_entries(&dir), BTreeSet::from(["result.g2o".to_string()]));

    // Also when the closure panics.
    let caught = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let _ = write_atomic(&path, |out| {
            out.write_all(b"partial").unwrap();
            panic!("boom")
        });
    }));
    assert!(caught.is_err());
    assert_eq!(fs::read_to_string(&path).unwrap(), "precious\n");
    assert_eq!(dir_entries(&dir), BTreeSet::from(["result.g2o".to_string()]));
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn write_atomic_reports_write_errors_with_the_real_path() {
    let dir = scratch_dir("io-path");
    let path = dir.join("x.g2o");
    let (g, _) = read_graph(&data("good/small.g2o")).unwrap();
    // The closure's write_g2o fails (wrong pose count is an InvalidGraph, kept as is) ...
    let e = write_atomic(&path, |out| write_g2o(&g, &[], out)).unwrap_err();
    assert!(matches!(e, Error::InvalidGraph { .. }));
    // ... and an I/O error of write_g2o names the destination, not "<output>".
    struct Failing;
    impl std::io::Write for Failing {
        fn write(&mut self, _: &[u8]) -> std::io::Result<usize> {
            Err(std::io::Error::other("disk full"))
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    let poses: Vec<Pose> = g.initial().iter().map(|p| p.unwrap()).collect();
    let e = write_atomic(&path, |_| write_g2o(&g, &poses, Failing)).unwrap_err();
    assert!(matches!(&e, Error::Io { path: p, .. } if *p == path), "{e:?}");
    assert!(dir_entries(&dir).is_empty());
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn write_atomic_into_a_missing_directory_is_an_io_error_naming_the_path() {
    let dir = scratch_dir("missing");
    let path = dir.join("no-such-dir").join("out.g2o");
    let e = write_atomic(&path, |out| {
        out.write_all(b"x").unwrap();
        Ok(())
    })
    .unwrap_err();
    match &e {
        Error::Io { path: p, .. } => assert_eq!(*p, path),
        other => panic!("{other:?}"),
    }
    assert!(e.to_string().contains("out.g2o"), "{e}");
    assert!(!path.exists());
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn check_writable_detects_missing_directories_and_leaves_nothing_behind() {
    let dir = scratch_dir("check");
    let path = dir.join("out.g2o");
    check_writable(&path).unwrap();
    assert!(dir_entries(&dir).is_empty());
    fs::write(&path, "keep").unwrap();
    check_writable(&path).unwrap();
    assert_eq!(fs::read_to_string(&path).unwrap(), "keep");
    assert_eq!(dir_entries(&dir).len(), 1);

    let missing = dir.join("missing").join("out.g2o");
    assert!(matches!(check_writable(&missing), Err(Error::Io { path: p, .. }) if p == missing));
    // A directory cannot be overwritten by a file.
    assert!(matches!(check_writable(&dir), Err(Error::Io { path: p, .. }) if p == dir));
    fs::remove_dir_all(&dir).unwrap();
}

// ---------------------------------------------------------------------------------------------
// FIX lines, poses without edges, connectivity

/// An edge line between `i` and `j` with unit information.
fn edge(i: u64, j: u64) -> String {
    format!("EDGE_SE2 {i} {j} 1 0 0 1 0 0 1 0 1\n")
}

#[test]
fn fix_lines_naming_different_poses_are_rejected_on_the_second_one() {
    let text = format!("{}FIX 0\n{}FIX 0\nFIX 2\n", edge(0, 1), edge(1, 2));
    let e = parse_err(&text);
    assert_eq!(
        e.to_string(),
        "<test>:5: only one fixed pose (the gauge anchor) is supported: line 2 fixes pose 0, line 5 fixes pose 2"
    );
    // Repeating the FIX of one pose is fine, before or after its edges.
    let (g, _) = parse_str(&format!("FIX 2\n{}{}FIX 2\n", edge(0, 1), edge(1, 2)), "<t>").unwrap();
    assert_eq!(g.fixed().map(|k| g.ids()[k]), Some(2));
}

#[test]
fn fix_of_a_pose_without_vertex_or_edge_is_no_such_pose_on_the_fix_line() {
    let e = parse_err(&format!("{}{}FIX 42\n", edge(0, 1), edge(1, 2)));
    assert_eq!(e.to_string(), "<test>:3: FIX 42: no such pose");
}

#[test]
fn a_pose_without_edges_is_named_with_the_line_where_it_first_appears() {
    // Only a vertex line.
    let e = parse_err(&format!("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 7 1 1 0\n{}", edge(0, 1)));
    assert_eq!(
        e.to_string(),
        "<test>: pose 7 (line 2) has no measurements: it is isolated (the graph is disconnected)"
    );
    assert!(matches!(e, Error::InvalidGraph { .. }), "{e:?}");
    // FIX, then a vertex, no edge: the FIX line is where it first appears.
    let e = parse_err(&format!("{}FIX 5\nVERTEX_SE2 5 0 0 0\n", edge(0, 1)));
    assert_eq!(
        e.to_string(),
        "<test>: pose 5 (line 2) has no measurements: it is isolated (the graph is disconnected)"
    );
}

#[test]
fn a_disconnected_graph_names_a_pose_of_each_of_two_components() {
    let e = parse_err(&format!("{}{}{}", edge(0, 1), edge(17, 18), edge(1, 2)));
    assert_eq!(
        e.to_string(),
        "<test>: the graph is disconnected: pose 0 and pose 17 are not connected by any chain of \
         measurements (2 connected components, 5 poses, 3 edges); the relative placement of the \
         components is unobservable"
    );
}

#[test]
fn graphs_built_in_code_get_the_same_checks_without_lines() {
    let weights = Weights::Information([1.0, 0.0, 0.0, 1.0, 0.0, 1.0]);
    let chain = |ids: &[u64]| {
        let mut g = PoseGraph::new("<code>");
        for pair in ids.windows(2) {
            g.add_edge(pair[0], pair[1], 1.0, 0.0, 0.0, weights).unwrap();
        }
        g
    };
    let message = |g: &PoseGraph| match g.validate() {
        Err(Error::InvalidGraph { source_name, message }) => {
            assert_eq!(source_name, "<code>");
            message
        }
        other => panic!("expected an invalid graph, got {other:?}"),
    };
    let mut g = chain(&[0, 1, 2]);
    g.fix(1);
    g.fix(1);
    g.validate().unwrap();
    g.fix(2);
    assert_eq!(message(&g), "only one fixed pose (the gauge anchor) is supported: pose 1 and pose 2 are both fixed");

    let mut g = chain(&[0, 1, 2]);
    g.fix(42);
    assert_eq!(message(&g), "FIX 42: no such pose");

    let mut g = chain(&[0, 1, 2]);
    g.add_vertex(9, Pose::IDENTITY).unwrap();
    assert_eq!(message(&g), "pose 9 has no measurements: it is isolated (the graph is disconnected)");
    let mut g = chain(&[0, 1, 2]);
    g.add_id(9);
    assert_eq!(message(&g), "pose 9 has no measurements: it is isolated (the graph is disconnected)");

    let mut g = chain(&[0, 1]);
    g.add_edge(17, 18, 1.0, 0.0, 0.0, weights).unwrap();
    assert!(message(&g).starts_with("the graph is disconnected: pose 0 and pose 17 are not connected"), "{}", message(&g));
}

// ---------------------------------------------------------------------------------------------
// Positive definiteness of information matrices, scale-free

/// The (kappa, tau) of one edge with information `info`, or the error message.
fn weights_of(info: [f64; 6]) -> Result<(f64, f64), String> {
    let mut g = PoseGraph::new("<t>");
    match g.add_edge(0, 1, 0.5, -0.25, 0.1, Weights::Information(info)) {
        Ok(k) => Ok((g.edges()[k].kappa, g.edges()[k].tau)),
        Err(Error::InvalidEdge { message, .. }) => Err(message),
        Err(other) => panic!("{other:?}"),
    }
}

#[test]
fn information_definiteness_does_not_depend_on_the_scale() {
    let close = |a: f64, b: f64| (a - b).abs() <= 4.0 * f64::EPSILON * b.abs();
    // diag(s, s, s): kappa = 2 s, tau = 2 / tr(diag(1/s, 1/s)) = s. The determinant s^3
    // underflows to 0 at 1e-108.
    for s in [1e-140, 1e-108, 1e-105, 1e-3, 1.0, 1e3, 1e100, 1e140] {
        let (kappa, tau) = weights_of([s, 0.0, 0.0, s, 0.0, s]).unwrap_or_else(|m| panic!("diag({s:e}): {m}"));
        assert!(close(kappa, 2.0 * s) && close(tau, s), "diag({s:e}): kappa {kappa:e}, tau {tau:e}");
    }
    // Badly scaled but positive definite: the correlation matrix [[1 .5 .3] [.5 1 -.2] [.3 -.2 1]]
    // (determinant 0.56) scaled by D = diag(a, d, f) over 200 orders of magnitude, and by s.
    for s in [1e-40, 1.0, 1e40_f64] {
        let (a, d, f) = (1e-100 * s, 1e100 * s, s);
        let info = [a, 0.5 * (a * d).sqrt(), 0.3 * (a * f).sqrt(), d, -0.2 * (d * f).sqrt(), f];
        let (kappa, tau) = weights_of(info).unwrap_or_else(|m| panic!("scale {s:e}: {m}"));
        // tau = 2 (a d - b^2) / (a + d) = 2 * 0.75 a d / (a + d).
        let want = 1.5 * a * (d / (a + d));
        assert!(close(kappa, 2.0 * f) && (tau - want).abs() <= 1e-14 * want, "scale {s:e}: tau {tau:e} vs {want:e}");
    }
    // Not positive definite, at every scale: a correlation of 1 (singular), above 1 (a negative
    // pivot), an indefinite 3x3 whose 2x2 minors are all positive, a zero or negative diagonal.
    for s in [1e-108, 1e-3, 1.0, 1e100] {
        for (what, info) in [
            ("singular", [1.0, 1.0, 0.0, 1.0, 0.0, 1.0]),
            ("negative pivot", [1.0, 2.0, 0.0, 1.0, 0.0, 1.0]),
            ("indefinite 3x3", [1.0, 0.5, 0.5, 1.0, -0.9, 1.0]),
            ("zero I33", [1.0, 0.0, 0.0, 1.0, 0.0, 0.0]),
            ("negative I11", [-1.0, 0.0, 0.0, 1.0, 0.0, 1.0]),
        ] {
            let m = weights_of(info.map(|v| v * s)).expect_err(&format!("{what} x {s:e} accepted"));
            assert!(m.contains("not positive definite"), "{what} x {s:e}: {m}");
        }
    }
    // Positive definite but so small that products of weights underflow: rejected, saying so.
    let m = weights_of([1e-200, 0.0, 0.0, 1e-200, 0.0, 1e-200]).unwrap_err();
    assert!(m.contains("too small for double precision"), "{m}");
}

#[test]
fn information_of_1e_minus_108_reads_and_solves_like_information_1() {
    let text = |s: f64| -> String {
        let mut t = String::new();
        for (i, j, dx, dy, dth) in [(0, 1, 1.0, 0.1, 1.6), (1, 2, 1.1, 0.0, 1.5), (2, 3, 0.9, -0.1, 1.55), (3, 0, 1.0, 0.05, 1.6), (0, 2, 1.4, 1.45, 3.1)] {
            t.push_str(&format!("EDGE_SE2 {i} {j} {dx} {dy} {dth} {s:e} 0 0 {s:e} 0 {s:e}\n"));
        }
        t
    };
    let (tiny, _) = parse_str(&text(1e-108), "<tiny>").unwrap();
    let (unit, _) = parse_str(&text(1.0), "<unit>").unwrap();
    let a = cplsync::solve(&tiny, &cplsync::Options::default()).unwrap();
    let b = cplsync::solve(&unit, &cplsync::Options::default()).unwrap();
    assert!(a.report.certified && b.report.certified);
    let relative = a.report.objective / 1e-108 / b.report.objective - 1.0;
    assert!(relative.abs() < 1e-9, "objectives {:e} and {:e}", a.report.objective, b.report.objective);
}

// ---------------------------------------------------------------------------------------------
// gzip-compressed input

fn gzip(text: &str) -> Vec<u8> {
    use flate2::{write::GzEncoder, Compression};
    let mut encoder = GzEncoder::new(Vec::new(), Compression::default());
    encoder.write_all(text.as_bytes()).unwrap();
    encoder.finish().unwrap()
}

#[test]
fn gzip_compressed_files_are_read_transparently() {
    let dir = scratch_dir("gzip");
    let text = read_text("good/small.g2o");
    let (plain, format) = read_graph(&data("good/small.g2o")).unwrap();
    // Detected from the content, whatever the name.
    for name in ["small.g2o.gz", "small.g2o"] {
        let path = dir.join(name);
        fs::write(&path, gzip(&text)).unwrap();
        let (g, f) = read_graph(&path).unwrap();
        assert_eq!((all_edge_bits(&g), initial_bits(&g), f), (all_edge_bits(&plain), initial_bits(&plain), format));
        let poses = read_poses(&path).unwrap();
        assert_eq!(poses.len(), plain.n());
    }
    // Concatenated gzip members are one stream (as gunzip reads them).
    let split = text.find("EDGE_SE2").unwrap();
    let mut two = gzip(&text[..split]);
    two.extend(gzip(&text[split..]));
    let path = dir.join("two-members.g2o.gz");
    fs::write(&path, two).unwrap();
    assert_eq!(all_edge_bits(&read_graph(&path).unwrap().0), all_edge_bits(&plain));
    // Errors name the file and the line of the decompressed text.
    let path = dir.join("bad.g2o.gz");
    fs::write(&path, gzip(&format!("{}EDGE_SE2 1 2 nan 0 0 1 0 0 1 0 1\n", edge(0, 1)))).unwrap();
    let e = read_graph(&path).unwrap_err();
    assert!(e.to_string().starts_with(&format!("{}:2: field 'dx'", path.display())), "{e}");
    // A truncated stream is a bad line: the one being decompressed when the data ended.
    let path = dir.join("truncated.g2o.gz");
    let whole = gzip(&text);
    fs::write(&path, &whole[..whole.len() / 2]).unwrap();
    let e = read_graph(&path).unwrap_err();
    assert!(matches!(e, Error::Parse { .. }), "{e:?}");
    assert!(e.to_string().contains("the gzip-compressed input is corrupt or truncated"), "{e}");
    fs::remove_dir_all(&dir).unwrap();
}

// ---------------------------------------------------------------------------------------------
// Output destinations

/// A `write_atomic` closure that writes `bytes` (errors name `<output>`, which `write_atomic`
/// replaces by its path).
fn content(bytes: &[u8]) -> impl FnOnce(&mut dyn Write) -> cplsync::Result<()> + '_ {
    move |out| out.write_all(bytes).map_err(|source| Error::Io { path: PathBuf::from("<output>"), source })
}

#[test]
fn write_atomic_keeps_the_permissions_of_the_file_it_replaces() {
    use std::os::unix::fs::PermissionsExt;
    let dir = scratch_dir("mode");
    let path = dir.join("out.txt");
    for mode in [0o640, 0o600, 0o755] {
        fs::write(&path, "old\n").unwrap();
        fs::set_permissions(&path, fs::Permissions::from_mode(mode)).unwrap();
        write_atomic(&path, content(b"new\n")).unwrap();
        assert_eq!(fs::read_to_string(&path).unwrap(), "new\n");
        assert_eq!(fs::metadata(&path).unwrap().permissions().mode() & 0o7777, mode);
    }
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn write_atomic_follows_symbolic_links_and_keeps_them() {
    let dir = scratch_dir("symlink");
    fs::create_dir(dir.join("real")).unwrap();
    let target = dir.join("real").join("target.txt");
    fs::write(&target, "old\n").unwrap();
    // A relative link, and a link to that link.
    std::os::unix::fs::symlink("real/target.txt", dir.join("link")).unwrap();
    std::os::unix::fs::symlink(dir.join("link"), dir.join("link2")).unwrap();
    for (name, text) in [("link", "one\n"), ("link2", "two\n")] {
        write_atomic(&dir.join(name), content(text.as_bytes())).unwrap();
        assert_eq!(fs::read_to_string(&target).unwrap(), text);
        assert!(fs::symlink_metadata(dir.join(name)).unwrap().file_type().is_symlink());
    }
    // A dangling link creates its target.
    std::os::unix::fs::symlink("real/new.txt", dir.join("dangling")).unwrap();
    check_writable(&dir.join("dangling")).unwrap();
    write_atomic(&dir.join("dangling"), content(b"created\n")).unwrap();
    assert_eq!(fs::read_to_string(dir.join("real").join("new.txt")).unwrap(), "created\n");
    assert_eq!(dir_entries(&dir), BTreeSet::from(["dangling", "link", "link2", "real"].map(String::from)));
    assert_eq!(dir_entries(&dir.join("real")), BTreeSet::from(["new.txt", "target.txt"].map(String::from)));
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn write_atomic_writes_devices_in_place() {
    use std::os::unix::fs::FileTypeExt;
    let leftovers = || dir_entries(Path::new("/dev")).into_iter().filter(|n| n.contains(".tmp-") || n.contains(".check-")).count();
    check_writable(Path::new("/dev/null")).unwrap();
    write_atomic(Path::new("/dev/null"), content(b"discarded\n")).unwrap();
    assert!(fs::metadata("/dev/null").unwrap().file_type().is_char_device());
    check_writable(Path::new("/dev/full")).unwrap();
    let e = write_atomic(Path::new("/dev/full"), content(b"x")).unwrap_err();
    match &e {
        Error::Io { path, source } => {
            assert_eq!(path, Path::new("/dev/full"));
            assert_eq!(source.raw_os_error(), Some(28), "{e}"); // ENOSPC
        }
        other => panic!("{other:?}"),
    }
    assert!(fs::metadata("/dev/full").unwrap().file_type().is_char_device());
    assert_eq!(leftovers(), 0);
}

#[test]
fn same_destination_compares_files_not_spellings() {
    use cplsync::io::same_destination;
    let dir = scratch_dir("same");
    let new = dir.join("out.json");
    assert!(same_destination(&new, &dir.join(".").join("out.json")));
    assert!(!same_destination(&new, &dir.join("other.json")));
    let existing = dir.join("existing.g2o");
    fs::write(&existing, "x").unwrap();
    std::os::unix::fs::symlink(&existing, dir.join("link")).unwrap();
    fs::hard_link(&existing, dir.join("hard")).unwrap();
    assert!(same_destination(&existing, &dir.join("link")));
    assert!(same_destination(&existing, &dir.join("hard")));
    assert!(!same_destination(&existing, &new));
    // Character devices take any number of outputs.
    assert!(!same_destination(Path::new("/dev/null"), Path::new("/dev/null")));
    fs::remove_dir_all(&dir).unwrap();
}
