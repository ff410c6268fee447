//! Integration tests of the landmark and prior records of the g2o reader and writer:
//! `VERTEX_XY`, `EDGE_SE2_XY`, CPL-SLAM's `LANDMARK2`, `EDGE_PRIOR_SE2`, `EDGE_PRIOR_SE2_XY`.
//!
//! * exact round trips (parse -> write -> parse, bit for bit) of every new record, with odd ids
//!   (near 2^64, non-contiguous, landmark ids equal to pose ids in the `LANDMARK2` style);
//! * every bad input of the new records is an error on the right line that names the problem;
//! * the id rules of the two landmark styles (shared with the poses in g2o, their own in
//!   CPL-SLAM);
//! * a blank line never repeats a measurement;
//! * the bundled victoriaPark graph (CPL-SLAM's `LANDMARK2` file);
//! * a deterministic mutation fuzzer of landmark files (no panic, errors on a line of the input,
//!   accepted graphs round-trip exactly).

use std::path::PathBuf;

use cplsync::io::{parse_poses, parse_str, read_graph, write_g2o, write_g2o_with_landmarks, Format};
use cplsync::model::graph::{LandmarkIds, Target};
use cplsync::{Error, Pose, PoseGraph, Weights};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};

// ---------------------------------------------------------------------------------------------
// helpers

fn parse_err(text: &str) -> Error {
    match parse_str(text, "<test>") {
        Ok((g, _)) => panic!(
            "expected an error for {text:?}, got a graph with {} poses, {} landmarks",
            g.n(),
            g.landmark_count()
        ),
        Err(e) => e,
    }
}

/// Asserts that `e` is a parse error of `<test>` on `line` whose message contains every needle.
#[track_caller]
fn assert_parse_error(e: &Error, line: usize, needles: &[&str]) {
    match e {
        Error::Parse { source_name, line: l, message } => {
            assert_eq!(source_name, "<test>", "{e}");
            assert_eq!(*l, line, "wrong line in {e}");
            for needle in needles {
                assert!(message.contains(needle), "{e} does not contain {needle:?}");
            }
        }
        other => panic!("expected a parse error on line {line}, got {other:?}"),
    }
}

/// Asserts that `e` is a graph error of `<test>` whose message contains every needle.
#[track_caller]
fn assert_graph_error(e: &Error, needles: &[&str]) {
    match e {
        Error::InvalidGraph { source_name, message } => {
            assert_eq!(source_name, "<test>", "{e}");
            for needle in needles {
                assert!(message.contains(needle), "{e} does not contain {needle:?}");
            }
        }
        other => panic!("expected a graph error, got {other:?}"),
    }
}

fn bits<const N: usize>(v: [f64; N]) -> String {
    v.map(|x| format!("{:016x}", x.to_bits())).join(" ")
}

/// Everything a graph holds, as exact text (numbers as their bits), by part.
#[derive(Debug, PartialEq)]
struct Snapshot {
    style: LandmarkIds,
    poses: Vec<String>,
    initial: Vec<String>,
    fixed: Option<u64>,
    landmarks: Vec<String>,
    landmark_initial: Vec<String>,
    edges: Vec<String>,
    observations: Vec<String>,
    pose_priors: Vec<String>,
    position_priors: Vec<String>,
}

fn snapshot(g: &PoseGraph) -> Snapshot {
    let ids = g.ids();
    let lids = g.landmark_ids();
    Snapshot {
        style: g.landmark_style(),
        poses: ids.iter().map(u64::to_string).collect(),
        initial: g.initial().iter().map(|p| p.map_or("-".into(), |p| bits([p.x, p.y, p.theta]))).collect(),
        fixed: g.fixed().map(|k| ids[k]),
        landmarks: lids.iter().map(u64::to_string).collect(),
        landmark_initial: g.landmark_initial().iter().map(|l| l.map_or("-".into(), |(x, y)| bits([x, y]))).collect(),
        edges: g
            .edges()
            .iter()
            .map(|e| {
                format!(
                    "{} {} {} {} {}",
                    ids[e.i],
                    ids[e.j],
                    bits([e.dx, e.dy, e.dtheta]),
                    bits(e.information),
                    bits([e.kappa, e.tau])
                )
            })
            .collect(),
        observations: g
            .observations()
            .iter()
            .map(|o| {
                let target = match o.target {
                    Target::Landmark(k) => format!("landmark {}", lids[k]),
                    Target::Pose(j) => format!("pose {}", ids[j]),
                };
                format!("{} {target} {} {} {}", ids[o.i], bits([o.dx, o.dy]), bits(o.information), bits([o.nu]))
            })
            .collect(),
        pose_priors: g
            .pose_priors()
            .iter()
            .map(|p| {
                format!("{} {} {} {}", ids[p.pose], bits([p.x, p.y, p.theta]), bits(p.information), bits([p.kappa, p.tau]))
            })
            .collect(),
        position_priors: g
            .position_priors()
            .iter()
            .map(|p| format!("{} {} {} {}", ids[p.pose], bits([p.x, p.y]), bits(p.information), bits([p.nu])))
            .collect(),
    }
}

/// The snapshot of `g` as written by [`write`]: the poses with their initial estimates, the
/// identity where there is none.
fn written_snapshot(g: &PoseGraph) -> Snapshot {
    let mut s = snapshot(g);
    s.initial = poses_of(g).iter().map(|p| bits([p.x, p.y, p.theta])).collect();
    s
}

fn poses_of(g: &PoseGraph) -> Vec<Pose> {
    g.initial().iter().map(|p| p.unwrap_or(Pose::IDENTITY)).collect()
}

fn write(g: &PoseGraph) -> String {
    let mut out = Vec::new();
    write_g2o(g, &poses_of(g), &mut out).unwrap_or_else(|e| panic!("write_g2o: {e}"));
    String::from_utf8(out).unwrap()
}

/// parse -> write -> parse gives `g` back exactly, and writing that again gives the same bytes.
/// Returns the written text.
#[track_caller]
fn assert_round_trip(g: &PoseGraph) -> String {
    let text = write(g);
    let (h, format) = parse_str(&text, "<written>").unwrap_or_else(|e| panic!("{e}\n{text}"));
    assert_eq!(format, Format::G2o);
    assert_eq!(snapshot(&h), written_snapshot(g), "round trip changed the graph:\n{text}");
    assert_eq!(write(&h), text, "writing the re-read graph gives other bytes");
    text
}

const TWO_63: u64 = 1 << 63;

/// Awkward but valid numbers (shortest representations, exponents, negative zero).
const VALUES: [f64; 8] = [0.1, -1.0 / 3.0, std::f64::consts::SQRT_2, -0.0, 1e-7, 12345.678901234567, std::f64::consts::PI, 7e15];

/// A graph of every new record in the g2o (shared) style, with odd ids: poses 2^63+5, 7,
/// u64::MAX, 3; landmarks 2^63+6, 11, 0 (no id is both).
fn shared_graph() -> PoseGraph {
    let [a, b, c, d] = [TWO_63 + 5, 7, u64::MAX, 3];
    let [l1, l2, l3] = [TWO_63 + 6, 11, 0];
    let v = VALUES;
    let mut g = PoseGraph::new("<built>");
    g.add_vertex(a, Pose { x: v[0], y: v[1], theta: v[2] }).unwrap();
    g.add_vertex(c, Pose { x: v[3], y: v[4], theta: -v[6] }).unwrap();
    let info = |k: usize| [10.0 + v[k], 0.1 * v[k + 1], -0.01, 20.0 / 3.0, v[k + 2] * 1e-5, 5.5];
    g.add_edge(a, b, v[0], v[1], v[2], Weights::Information(info(0))).unwrap();
    g.add_edge(b, c, v[3], v[4], 0.5, Weights::Information(info(1))).unwrap();
    g.add_edge(c, d, 1.5, v[1], -v[6], Weights::KappaTau { kappa: 3.0, tau: 1.0 / 7.0 }).unwrap();
    g.add_edge(d, a, v[5] * 1e-3, 2.0, 0.25, Weights::Information(info(3))).unwrap();
    // a parallel edge
    g.add_edge(d, a, -2.0, v[0], 0.125, Weights::Information(info(2))).unwrap();
    g.add_observation(a, l1, v[0], v[1], [2.0, 0.5, 1.0 / 3.0]).unwrap();
    g.add_observation(b, l1, -v[2], v[3], [1.581139, 0.0, 1.581139]).unwrap();
    g.add_observation(c, l2, v[4], v[5] * 1e-3, [v[7] * 1e-15, -0.1, 3.0]).unwrap();
    g.add_observation(d, l3, 1.0, -1.0, [0.3, 0.1, 0.3]).unwrap();
    g.add_observation(a, l3, v[6], v[0], [1.0, -0.999, 1.0]).unwrap();
    // a parallel observation
    g.add_observation(b, l1, -v[2], v[3], [1.0, 0.0, 2.0]).unwrap();
    g.add_landmark_vertex(l2, v[0], -v[1]).unwrap();
    g.add_landmark_vertex(l1, v[5], v[3]).unwrap();
    g.add_landmark_vertex(l3, -v[4], v[6]).unwrap();
    g.add_pose_prior(b, v[0], v[1], v[2], Weights::Information([1.0, 0.1, 0.01, 2.0, 0.02, 3.0])).unwrap();
    g.add_pose_prior(b, 0.0, -0.0, 1.0, Weights::KappaTau { kappa: 0.5, tau: 2.5 }).unwrap();
    g.add_position_prior(d, v[5] * 1e-3, v[1], [4.0, -1.0, 1.0 / 3.0]).unwrap();
    g.add_position_prior(d, 1.0, 2.0, [1.0, 0.0, 1.0]).unwrap();
    g.validate().unwrap();
    g
}

// ---------------------------------------------------------------------------------------------
// round trips

#[test]
fn every_new_record_round_trips_exactly_in_the_shared_style() {
    let g = shared_graph();
    assert_eq!(g.landmark_style(), LandmarkIds::Shared);
    let text = assert_round_trip(&g);
    let count = |record: &str| text.lines().filter(|l| l.split(' ').next() == Some(record)).count();
    assert_eq!(
        [count("VERTEX_SE2"), count("VERTEX_XY"), count("EDGE_SE2"), count("EDGE_SE2_XY")],
        [4, 3, 5, 6],
        "{text}"
    );
    assert_eq!([count("EDGE_PRIOR_SE2"), count("EDGE_PRIOR_SE2_XY"), count("LANDMARK2"), count("FIX")], [2, 2, 0, 0]);
    // The documented order of the sections.
    let order: Vec<&str> = text.lines().map(|l| l.split(' ').next().unwrap()).collect();
    let mut sections = order.clone();
    sections.dedup();
    assert_eq!(
        sections,
        ["VERTEX_SE2", "VERTEX_XY", "EDGE_SE2", "EDGE_SE2_XY", "EDGE_PRIOR_SE2", "EDGE_PRIOR_SE2_XY"],
        "{text}"
    );
    // The ids near 2^64 are written in full.
    assert!(text.contains("VERTEX_SE2 18446744073709551615 "), "{text}");
    assert!(text.contains("EDGE_SE2_XY 9223372036854775813 9223372036854775814 "), "{text}");
    let (h, _) = parse_str(&text, "<written>").unwrap();
    assert_eq!(h.landmark_style(), LandmarkIds::Shared);
    assert_eq!(h.landmark_ids(), [TWO_63 + 6, 11, 0]);
    assert_eq!(h.landmark_initial()[1], Some((VALUES[0], -VALUES[1])));
}

/// CPL-SLAM's style: landmark ids of their own, equal to pose ids.
fn own_graph() -> PoseGraph {
    let mut g = PoseGraph::new("<built>");
    g.set_landmark_style(LandmarkIds::Own);
    let info = Weights::Information([100.0, 0.0, 0.0, 500.0, 0.0, 500.0]);
    // poses 5, 1, 2^63+5, 0
    let poses = [5, 1, TWO_63 + 5, 0];
    for w in poses.windows(2) {
        g.add_edge(w[0], w[1], 0.1, -0.2, 0.3, info).unwrap();
    }
    // landmarks 1 (not pose 1), 5 (not pose 5), 2^63+5 (not that pose), 9
    g.add_observation(5, 1, 11.5387, -3.2007, [1.581139, 0.0, 1.581139]).unwrap();
    g.add_observation(1, 5, 0.1, 0.2, [1.0, 0.5, 1.0]).unwrap();
    g.add_observation(TWO_63 + 5, TWO_63 + 5, -0.0, 1e-9, [2.0, 0.0, 3.0]).unwrap();
    g.add_observation(0, 9, 1e12, -4.5, [0.25, -0.125, 1.0]).unwrap();
    g.add_observation(0, 1, 3.0, 4.0, [1.0, 0.0, 1.0]).unwrap();
    g.validate().unwrap();
    g
}

#[test]
fn landmark2_round_trips_exactly_with_landmark_ids_equal_to_pose_ids() {
    let mut g = own_graph();
    // Without VERTEX_XY lines (no initial positions) ...
    let text = assert_round_trip(&g);
    assert_eq!(text.lines().filter(|l| l.starts_with("LANDMARK2 ")).count(), 5, "{text}");
    assert!(!text.contains("EDGE_SE2_XY") && !text.contains("VERTEX_XY"), "{text}");
    assert!(text.contains("LANDMARK2 9223372036854775813 9223372036854775813 -0 1e-9 2 0 3\n"), "{text}");
    let (h, _) = parse_str(&text, "<written>").unwrap();
    assert_eq!(h.landmark_style(), LandmarkIds::Own);
    assert_eq!(h.ids(), [5, 1, TWO_63 + 5, 0]);
    assert_eq!(h.landmark_ids(), [1, 5, TWO_63 + 5, 9]);
    assert_eq!((h.index_of(1), h.landmark_index_of(1)), (Some(1), Some(0)));
    // ... and with them: VERTEX_XY of a LANDMARK2 file names landmarks of their own namespace,
    // even before the first LANDMARK2 line and with the id of a pose.
    for (k, id) in [1, 5, TWO_63 + 5, 9].into_iter().enumerate() {
        g.add_landmark_vertex(id, k as f64 + 0.5, -(k as f64) / 3.0).unwrap();
    }
    let text = assert_round_trip(&g);
    assert!(text.contains("VERTEX_XY 5 1.5 -0.3333333333333333\n"), "{text}");
    assert_eq!(parse_str(&text, "<written>").unwrap().0.landmark_count(), 4);
}

#[test]
fn landmark_positions_given_to_the_writer_are_written_exactly() {
    let g = shared_graph();
    let positions: Vec<(f64, f64)> = (0..g.landmark_count()).map(|k| (VALUES[k] * 3.0, -VALUES[k + 4])).collect();
    let mut out = Vec::new();
    write_g2o_with_landmarks(&g, &poses_of(&g), &positions, &mut out).unwrap();
    let text = String::from_utf8(out).unwrap();
    let (h, _) = parse_str(&text, "<written>").unwrap();
    let got: Vec<Option<(f64, f64)>> = h.landmark_initial().to_vec();
    let want: Vec<Option<(f64, f64)>> = positions.iter().copied().map(Some).collect();
    assert_eq!(format!("{got:?}"), format!("{want:?}"));
    let (mut a, mut b) = (snapshot(&h), written_snapshot(&g));
    (a.landmark_initial, b.landmark_initial) = (vec![], vec![]);
    assert_eq!(a, b);

    // The positions must fit the graph and be finite; nothing is written otherwise.
    let mut out = Vec::new();
    let e = write_g2o_with_landmarks(&g, &poses_of(&g), &positions[1..], &mut out).unwrap_err();
    assert!(e.to_string().contains("2 landmark positions given for a graph with 3 landmarks"), "{e}");
    let mut bad = positions.clone();
    bad[1].1 = f64::NAN;
    let e = write_g2o_with_landmarks(&g, &poses_of(&g), &bad, &mut out).unwrap_err();
    assert!(matches!(e, Error::InvalidGraph { .. }) && e.to_string().contains("landmark 11 is not finite"), "{e}");
    assert!(out.is_empty());
}

#[test]
fn landmarks_without_an_initial_position_get_no_vertex_line_and_keep_their_order() {
    let mut g = shared_graph();
    g.add_observation(3, 99, 1.0, 2.0, [1.0, 0.0, 1.0]).unwrap(); // landmark 99, no VERTEX_XY
    let text = assert_round_trip(&g);
    assert!(!text.contains("VERTEX_XY 99 "), "{text}");
    assert!(text.contains("EDGE_SE2_XY 3 99 1 2 1 0 1\n"), "{text}");

    // A landmark with a position after one without: its VERTEX_XY waits for its observation.
    let mut g = PoseGraph::new("<built>");
    g.add_edge(1, 2, 1.0, 0.0, 0.0, Weights::KappaTau { kappa: 1.0, tau: 1.0 }).unwrap();
    g.add_landmark_vertex(40, 0.5, 0.5).unwrap();
    g.add_observation(1, 50, 1.0, 2.0, [1.0, 0.0, 1.0]).unwrap(); // no position
    g.add_landmark_vertex(60, 1.5, 2.5).unwrap();
    g.add_landmark_vertex(70, 3.5, 4.5).unwrap();
    g.add_observation(2, 70, 1.0, 2.0, [1.0, 0.0, 1.0]).unwrap();
    g.add_observation(2, 40, 1.0, 2.0, [1.0, 0.0, 1.0]).unwrap();
    g.add_observation(1, 60, 1.0, 2.0, [1.0, 0.0, 1.0]).unwrap();
    assert_eq!(g.landmark_ids(), [40, 50, 60, 70]);
    let text = assert_round_trip(&g);
    let records: Vec<String> = text.lines().map(|l| l.split(' ').take(3).collect::<Vec<_>>().join(" ")).collect();
    assert_eq!(
        records,
        [
            "VERTEX_SE2 1 0",
            "VERTEX_SE2 2 0",
            "VERTEX_XY 40 0.5",
            "EDGE_SE2 1 2",
            "EDGE_SE2_XY 1 50",
            "VERTEX_XY 60 1.5",
            "VERTEX_XY 70 3.5",
            "EDGE_SE2_XY 2 70",
            "EDGE_SE2_XY 2 40",
            "EDGE_SE2_XY 1 60",
        ],
        "{text}"
    );
    assert_eq!(parse_str(&text, "<written>").unwrap().0.landmark_ids(), [40, 50, 60, 70]);
}

#[test]
fn fix_and_landmarks_round_trip() {
    let mut g = own_graph();
    g.fix(TWO_63 + 5);
    let text = assert_round_trip(&g);
    assert!(text.contains("FIX 9223372036854775813\n"));
}

#[test]
fn the_world_pose_is_never_written() {
    let g = shared_graph();
    let world = g.with_world();
    assert!(world.world().is_some());
    let mut out = Vec::new();
    let e = write_g2o(&world, &poses_of(&world), &mut out).unwrap_err();
    assert!(matches!(e, Error::InvalidGraph { .. }) && e.to_string().contains("world pose"), "{e}");
    let landmarks = vec![(0.0, 0.0); world.landmark_count()];
    let e = write_g2o_with_landmarks(&world, &poses_of(&world), &landmarks, &mut out).unwrap_err();
    assert!(e.to_string().contains("world pose"), "{e}");
    assert!(out.is_empty());
}

#[test]
fn a_shared_style_graph_whose_landmark_id_is_a_pose_id_is_not_written() {
    let mut g = own_graph();
    g.set_landmark_style(LandmarkIds::Shared);
    let mut out = Vec::new();
    let e = write_g2o(&g, &poses_of(&g), &mut out).unwrap_err();
    assert!(e.to_string().contains("landmark 1 has the id of a pose"), "{e}");
    assert!(e.to_string().contains("LandmarkIds::Own"), "{e}");
    assert!(out.is_empty());
}

// ---------------------------------------------------------------------------------------------
// reading the records

/// Two poses with an edge, as lines 1-3 of the test files.
const HEAD: &str = "VERTEX_SE2 1 0 0 0\nVERTEX_SE2 2 1 0 0\nEDGE_SE2 1 2 1 0 0 1 0 0 1 0 1\n";

#[test]
fn the_new_records_are_read_with_their_fields_in_order() {
    let text = format!(
        "{HEAD}VERTEX_XY 10 0.5 -0.25\n\
         EDGE_SE2_XY 1 10 0.1 0.2 3 0.5 4\n\
         EDGE_SE2_XY 2 10 -0.4 0.2e1 1 0 1\n\
         EDGE_PRIOR_SE2 1 0.1 0.2 0.3 11 12 13 22 23 33\n\
         EDGE_PRIOR_SE2_XY 2 1.5 -2.5 5 -1 6\n"
    );
    let (g, format) = parse_str(&text, "<test>").unwrap();
    assert_eq!(format, Format::G2o);
    assert_eq!(g.landmark_style(), LandmarkIds::Shared);
    assert_eq!((g.n(), g.m(), g.landmark_count(), g.observations().len()), (2, 1, 1, 2));
    assert_eq!(g.landmark_ids(), [10]);
    assert_eq!(g.landmark_initial(), [Some((0.5, -0.25))]);
    let o = g.observations()[0];
    assert_eq!((o.i, o.target, o.dx, o.dy, o.information), (0, Target::Landmark(0), 0.1, 0.2, [3.0, 0.5, 4.0]));
    let o = g.observations()[1];
    assert_eq!((o.i, o.dx, o.dy, o.information), (1, -0.4, 2.0, [1.0, 0.0, 1.0]));
    let [p] = g.pose_priors() else { panic!() };
    assert_eq!((p.pose, p.x, p.y, p.theta), (0, 0.1, 0.2, 0.3));
    assert_eq!(p.information, [11.0, 12.0, 13.0, 22.0, 23.0, 33.0]);
    assert_eq!(p.kappa, 66.0);
    let [q] = g.position_priors() else { panic!() };
    assert_eq!((q.pose, q.x, q.y, q.information), (1, 1.5, -2.5, [5.0, -1.0, 6.0]));

    // LANDMARK2 reads the same fields, in its own namespace.
    let text = format!("{HEAD}LANDMARK2 1 2 0.1 0.2 3 0.5 4\nLANDMARK2 2 2 -0.4 2 1 0 1\n");
    let (g, _) = parse_str(&text, "<test>").unwrap();
    assert_eq!(g.landmark_style(), LandmarkIds::Own);
    assert_eq!((g.n(), g.landmark_count()), (2, 1));
    let o = g.observations()[0];
    assert_eq!((o.i, o.target, o.dx, o.dy, o.information), (0, Target::Landmark(0), 0.1, 0.2, [3.0, 0.5, 4.0]));
    // A plain pose graph is in the shared style.
    assert_eq!(parse_str(HEAD, "<test>").unwrap().0.landmark_style(), LandmarkIds::Shared);
}

#[test]
fn priors_alone_connect_poses() {
    let text = "EDGE_PRIOR_SE2 4 1 2 3 1 0 0 1 0 1\nEDGE_PRIOR_SE2_XY 8 1 2 1 0 1\nEDGE_SE2_XY 8 9 1 0 1 0 1\n";
    let (g, _) = parse_str(text, "<test>").unwrap();
    assert_eq!((g.ids(), g.m(), g.landmark_ids()), (&[4, 8][..], 0, &[9][..]));
}

#[test]
fn a_blank_line_does_not_repeat_a_measurement() {
    // CPL-SLAM's and CPL-Sync's readers repeat the previous measurement on a blank line; ours
    // skips it.
    let text = format!(
        "{HEAD}LANDMARK2 1 7 1 2 1 0 1\n\nLANDMARK2 2 7 1 2 1 0 1\n   \n\t\n\
         EDGE_PRIOR_SE2 1 0 0 0 1 0 0 1 0 1\n\nEDGE_PRIOR_SE2_XY 2 1 0 1 0 1\n\n\n"
    );
    let (g, _) = parse_str(&text, "<test>").unwrap();
    assert_eq!((g.m(), g.observations().len(), g.pose_priors().len(), g.position_priors().len()), (1, 2, 1, 1));
    let text = format!("{HEAD}VERTEX_XY 7 0 0\n\nEDGE_SE2_XY 1 7 1 2 1 0 1\n\r\n\nEDGE_SE2_XY 2 7 1 2 1 0 1\n\n");
    let (g, _) = parse_str(&text, "<test>").unwrap();
    assert_eq!((g.m(), g.observations().len(), g.landmark_count()), (1, 2, 1));
}

#[test]
fn parse_poses_ignores_the_landmark_and_prior_records() {
    let text = format!("{HEAD}VERTEX_XY 7 0 0\nEDGE_SE2_XY 1 7 1 2 1 0 1\nEDGE_PRIOR_SE2_XY 2 1 0 1 0 1\n");
    let poses = parse_poses(text.as_bytes(), "<test>").unwrap();
    assert_eq!(poses.iter().map(|p| p.0).collect::<Vec<_>>(), [1, 2]);
    // but still checks their shape
    let e = parse_poses(format!("{HEAD}VERTEX_XY 7 0\n").as_bytes(), "<test>").unwrap_err();
    assert_parse_error(&e, 4, &["too few fields"]);
}

#[test]
fn messages_list_the_new_records() {
    let e = parse_err("EDGE_SE3:QUAT 1 2\n");
    assert_parse_error(&e, 1, &["unknown record type", "VERTEX_XY", "EDGE_SE2_XY", "LANDMARK2", "EDGE_PRIOR_SE2", "EDGE_PRIOR_SE2_XY"]);
    let e = parse_err("# only a comment\n");
    assert_graph_error(&e, &["no pose-graph records", "VERTEX_XY", "EDGE_SE2_XY", "LANDMARK2", "EDGE_PRIOR_SE2_XY"]);
}

// ---------------------------------------------------------------------------------------------
// bad input

#[test]
fn bad_fields_of_each_new_record_are_errors_on_their_line() {
    let cases: &[(&str, &[&str])] = &[
        // VERTEX_XY
        ("VERTEX_XY 7 0", &["too few fields", "VERTEX_XY expects 3 fields", "(id x y)", "found 2"]),
        ("VERTEX_XY 7 0 0 0", &["too many fields", "VERTEX_XY expects 3", "found 4 (1 extra)"]),
        ("VERTEX_XY 7 nan 0", &["field 'x'", "'nan' is not a finite number"]),
        ("VERTEX_XY 7 0 -inf", &["field 'y'", "'-inf' is not a finite number"]),
        ("VERTEX_XY -7 0 0", &["field 'id'", "not a valid id"]),
        ("VERTEX_XY 7 0 0 # the landmark", &["too many fields", "comments are only allowed on lines of their own"]),
        // EDGE_SE2_XY
        ("EDGE_SE2_XY 1 7 1 2 1 0", &["too few fields", "EDGE_SE2_XY expects 7", "(pose landmark dx dy I11 I12 I22)", "found 6"]),
        ("EDGE_SE2_XY 1 7 1 2 1 0 1 0", &["too many fields", "EDGE_SE2_XY expects 7", "found 8"]),
        ("EDGE_SE2_XY 1 7 NaN 2 1 0 1", &["field 'dx'", "not a finite number"]),
        ("EDGE_SE2_XY 1 7 1 2 1 inf 1", &["field 'I12'", "not a finite number"]),
        ("EDGE_SE2_XY 1 7 1 2 1 2 1", &["not positive definite", "[1e0 2e0; 2e0 1e0]"]),
        ("EDGE_SE2_XY 1 7 1 2 0 0 1", &["not positive definite"]),
        ("EDGE_SE2_XY 1 7 1 2 1 0 -1", &["not positive definite"]),
        ("EDGE_SE2_XY 1 x 1 2 1 0 1", &["field 'landmark'", "not a valid id"]),
        ("EDGE_SE2_XY 1.5 7 1 2 1 0 1", &["field 'pose'", "not a valid id"]),
        // LANDMARK2
        ("LANDMARK2 1 7 1 2 1 0", &["too few fields", "LANDMARK2 expects 7", "found 6"]),
        ("LANDMARK2 1 7 1 2 1 0 1 1", &["too many fields", "LANDMARK2 expects 7", "found 8"]),
        ("LANDMARK2 1 7 1 nan 1 0 1", &["field 'dy'", "not a finite number"]),
        ("LANDMARK2 1 7 1 2 1 0 infinity", &["field 'I22'", "not a finite number"]),
        ("LANDMARK2 1 7 1 2 1 2 1", &["not positive definite", "[1e0 2e0; 2e0 1e0]"]),
        ("LANDMARK2 1 18446744073709551616 1 2 1 0 1", &["field 'landmark'", "too large"]),
        // EDGE_PRIOR_SE2
        ("EDGE_PRIOR_SE2 1 0 0 0 1 0 0 1 0", &["too few fields", "EDGE_PRIOR_SE2 expects 10", "(id x y theta I11 I12 I13 I22 I23 I33)", "found 9"]),
        ("EDGE_PRIOR_SE2 1 0 0 0 1 0 0 1 0 1 1", &["too many fields", "EDGE_PRIOR_SE2 expects 10", "found 11"]),
        ("EDGE_PRIOR_SE2 1 0 0 nan 1 0 0 1 0 1", &["field 'theta'", "not a finite number"]),
        ("EDGE_PRIOR_SE2 1 0 0 0 1 0 0 1 0 inf", &["field 'I33'", "not a finite number"]),
        ("EDGE_PRIOR_SE2 1 0 0 0 1 2 0 1 0 1", &["not positive definite"]),
        ("EDGE_PRIOR_SE2 1 0 0 0 1 0 0 1 0 0", &["not positive definite"]),
        // EDGE_PRIOR_SE2_XY
        ("EDGE_PRIOR_SE2_XY 1 0 0 1 0", &["too few fields", "EDGE_PRIOR_SE2_XY expects 6", "(id x y I11 I12 I22)", "found 5"]),
        ("EDGE_PRIOR_SE2_XY 1 0 0 1 0 1 1", &["too many fields", "EDGE_PRIOR_SE2_XY expects 6", "found 7"]),
        ("EDGE_PRIOR_SE2_XY 1 -nan 0 1 0 1", &["field 'x'", "not a finite number"]),
        ("EDGE_PRIOR_SE2_XY 1 0 0 1 0 +inf", &["field 'I22'", "not a finite number"]),
        ("EDGE_PRIOR_SE2_XY 1 0 0 1 2 1", &["not positive definite", "[1e0 2e0; 2e0 1e0]"]),
        ("EDGE_PRIOR_SE2_XY 1 0 0 -1 0 -1", &["not positive definite"]),
        // Beyond double precision: named by the observation's own weight nu (it has no kappa).
        ("LANDMARK2 1 7 1e200 2 1 0 1", &["too large for double precision", "nu*|t|^2 = inf (limit"]),
        ("EDGE_PRIOR_SE2_XY 1 0 0 1e-160 0 1e-160", &["too small for double precision", "nu = 1e-160 (limit"]),
    ];
    for (bad, needles) in cases {
        // as line 4 after a valid head, and as the first line
        let e = parse_err(&format!("{HEAD}{bad}\nEDGE_SE2 2 1 1 0 0 1 0 0 1 0 1\n"));
        assert_parse_error(&e, 4, needles);
        let e = parse_err(&format!("{bad}\n{HEAD}"));
        assert_parse_error(&e, 1, needles);
    }
}

#[test]
fn a_landmark_never_observed_is_rejected_naming_its_line() {
    let e = parse_err(&format!("{HEAD}VERTEX_XY 9 1 1\nVERTEX_XY 8 1 1\nEDGE_SE2_XY 1 8 1 2 1 0 1\n"));
    assert_graph_error(&e, &["landmark 9 (VERTEX_XY on line 4) is never observed"]);
    // also in a LANDMARK2 file, where the id may be a pose's
    let e = parse_err(&format!("{HEAD}VERTEX_XY 1 1 1\nLANDMARK2 1 8 1 2 1 0 1\n"));
    assert_graph_error(&e, &["landmark 1 (VERTEX_XY on line 4) is never observed"]);
}

#[test]
fn a_duplicate_landmark_vertex_is_an_error() {
    let e = parse_err(&format!("{HEAD}VERTEX_XY 9 1 1\nEDGE_SE2_XY 1 9 1 2 1 0 1\nVERTEX_XY 9 1 1\n"));
    assert_parse_error(&e, 6, &["duplicate vertex: landmark 9 is already defined on line 4"]);
}

#[test]
fn an_edge_se2_xy_whose_landmark_id_is_a_pose_is_an_error() {
    let e = parse_err(&format!("{HEAD}EDGE_SE2_XY 1 2 1 2 1 0 1\n"));
    assert_parse_error(&e, 4, &["id 2 is a pose (line 2) and a landmark (line 4)", "share the vertex ids"]);
    let e = parse_err(&format!("{HEAD}EDGE_SE2_XY 1 1 1 2 1 0 1\n"));
    assert_parse_error(&e, 4, &["id 1 is a pose (line 1) and a landmark (line 4)"]);
    let e = parse_err("EDGE_SE2_XY 5 5 1 2 1 0 1\n");
    assert_parse_error(&e, 1, &["id 5 is both a pose and a landmark on this line"]);
    // the other way round: a landmark id used as a pose later, by every record that names poses
    for (later, line) in [
        ("EDGE_SE2 2 9 1 0 0 1 0 0 1 0 1", 6),
        ("EDGE_SE2 9 2 1 0 0 1 0 0 1 0 1", 6),
        ("VERTEX_SE2 9 0 0 0", 6),
        ("EDGE_SE2_XY 9 10 1 2 1 0 1", 6),
        ("EDGE_PRIOR_SE2 9 0 0 0 1 0 0 1 0 1", 6),
        ("EDGE_PRIOR_SE2_XY 9 0 0 1 0 1", 6),
        ("FIX 9", 6),
    ] {
        let text = format!("{HEAD}EDGE_SE2_XY 1 9 1 2 1 0 1\n# comment\n{later}\n");
        let e = parse_err(&text);
        assert_parse_error(&e, line, &["id 9 is a landmark (line 4) and a pose (line 6)"]);
    }
}

#[test]
fn a_vertex_xy_id_that_is_a_pose_is_an_error_on_the_later_line() {
    // the pose first, in a file without observations: reported at the end, on the VERTEX_XY line
    let e = parse_err(&format!("{HEAD}VERTEX_XY 2 0 0\n"));
    assert_parse_error(&e, 4, &["id 2 is a pose (line 2) and a landmark (line 4)"]);
    // the landmark first; the file turns out to be g2o style at its first EDGE_SE2_XY, which
    // reports the earlier line
    let text = "VERTEX_XY 5 0 0\nVERTEX_SE2 1 0 0 0\nEDGE_SE2 1 5 1 0 0 1 0 0 1 0 1\n\
                VERTEX_XY 6 0 0\nEDGE_SE2_XY 1 6 1 2 1 0 1\n";
    assert_parse_error(&parse_err(text), 3, &["id 5 is a landmark (line 1) and a pose (line 3)"]);
    // the first clash is the one reported
    let text = format!("VERTEX_XY 2 0 0\nVERTEX_XY 1 0 0\n{HEAD}EDGE_SE2_XY 1 6 1 2 1 0 1\n");
    assert_parse_error(&parse_err(&text), 3, &["id 1 is a landmark (line 2) and a pose (line 3)"]);
    // In a LANDMARK2 file the same lines are fine: its VERTEX_XY ids are its own.
    let text = "VERTEX_XY 5 0 0\nVERTEX_SE2 1 0 0 0\nEDGE_SE2 1 5 1 0 0 1 0 0 1 0 1\n\
                VERTEX_XY 1 0 0\nLANDMARK2 5 5 1 2 1 0 1\nLANDMARK2 1 1 1 2 1 0 1\n";
    let (g, _) = parse_str(text, "<test>").unwrap();
    assert_eq!((g.ids(), g.landmark_ids(), g.landmark_style()), (&[1, 5][..], &[5, 1][..], LandmarkIds::Own));
}

#[test]
fn landmark2_and_edge_se2_xy_cannot_be_mixed() {
    let e = parse_err(&format!("{HEAD}LANDMARK2 1 7 1 2 1 0 1\nEDGE_SE2_XY 2 8 1 2 1 0 1\n"));
    assert_parse_error(&e, 5, &["EDGE_SE2_XY cannot be mixed with LANDMARK2 (line 4)", "ambiguous"]);
    let e = parse_err(&format!("EDGE_SE2_XY 2 8 1 2 1 0 1\n{HEAD}\n# x\nLANDMARK2 1 7 1 2 1 0 1\n"));
    assert_parse_error(&e, 7, &["LANDMARK2 cannot be mixed with EDGE_SE2_XY (line 1)"]);
}

#[test]
fn the_new_records_in_a_toro_file_are_mixed_formats() {
    let toro = "VERTEX2 1 0 0 0\nEDGE2 1 2 1 0 0 1 0 1 1 0 0\n";
    for record in [
        "VERTEX_XY 7 0 0",
        "EDGE_SE2_XY 1 7 1 2 1 0 1",
        "LANDMARK2 1 7 1 2 1 0 1",
        "EDGE_PRIOR_SE2 1 0 0 0 1 0 0 1 0 1",
        "EDGE_PRIOR_SE2_XY 1 0 0 1 0 1",
    ] {
        let token = record.split(' ').next().unwrap();
        let e = parse_err(&format!("{toro}{record}\n"));
        assert_parse_error(&e, 3, &["mixed formats", &format!("{token} is a g2o record"), "detected as TORO from line 1"]);
        // and a TORO record after them
        let e = parse_err(&format!("{record}\n{toro}"));
        assert_parse_error(&e, 2, &["mixed formats", "VERTEX2 is a TORO record"]);
    }
}

#[test]
fn fix_together_with_priors_is_rejected() {
    let e = parse_err(&format!("{HEAD}FIX 1\nEDGE_PRIOR_SE2_XY 2 1 0 1 0 1\n"));
    assert_graph_error(&e, &["FIX 1 and priors"]);
}

#[test]
fn a_disconnected_landmark_graph_is_rejected() {
    let e = parse_err(&format!("{HEAD}VERTEX_SE2 3 0 0 0\nLANDMARK2 3 1 1 2 1 0 1\n"));
    assert_graph_error(&e, &["disconnected"]);
}

// ---------------------------------------------------------------------------------------------
// victoriaPark

#[test]
fn victoria_park_reads_with_its_sizes_and_round_trips() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/victoriaPark.g2o");
    let (g, format) = read_graph(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(format, Format::G2o);
    assert_eq!(
        (g.n(), g.landmark_count(), g.observations().len(), g.m(), g.landmark_style()),
        (6969, 151, 3640, 6968, LandmarkIds::Own)
    );
    assert!(!g.has_priors());
    // LANDMARK2 4 5 11.5387 -3.2007 1.581139 0 1.581139 (line 5). (The file numbers poses and
    // landmarks from one counter, so no id is both, but LANDMARK2 makes the style Own.)
    let o = g.observations()[0];
    assert_eq!((g.ids()[o.i], o.dx, o.dy, o.information), (4, 11.5387, -3.2007, [1.581139, 0.0, 1.581139]));
    assert_eq!(o.target, Target::Landmark(g.landmark_index_of(5).unwrap()));
    assert_eq!((g.ids()[0], g.ids()[5], g.index_of(5)), (0, 6, None));
    // Written back (LANDMARK2, no VERTEX_XY: the file has no landmark positions) and re-read,
    // everything but the poses' initial estimates (none in the file, identities written) is
    // bitwise the same.
    let text = write(&g);
    assert!(!text.contains("EDGE_SE2_XY") && !text.contains("VERTEX_XY"));
    assert!(g.initial().iter().all(Option::is_none));
    assert_round_trip(&g);
}

// ---------------------------------------------------------------------------------------------
// a mutation fuzzer of landmark files

/// A random valid graph with landmarks (either style) and sometimes priors or a fixed pose.
fn random_graph(rng: &mut impl Rng) -> PoseGraph {
    let mut g = PoseGraph::new("<random>");
    let own = rng.gen_bool(0.5);
    if own {
        g.set_landmark_style(LandmarkIds::Own);
    }
    let n = rng.gen_range(2..7);
    let big = rng.gen_bool(0.3);
    let mut pool: Vec<u64> = (0..20).map(|k| if big { u64::MAX - k } else { k }).collect();
    pool.shuffle(rng);
    let poses: Vec<u64> = pool[..n].to_vec();
    // Shared: landmark ids from the rest of the pool; own: any.
    let k = rng.gen_range(1..5);
    let landmarks: Vec<u64> = if own { pool.choose_multiple(rng, k).copied().collect() } else { pool[n..n + k].to_vec() };
    let value = |rng: &mut dyn rand::RngCore| -> f64 { (rng.gen_range(-30000i32..30000) as f64) / 1000.0 };
    let info2 = |rng: &mut dyn rand::RngCore| [rng.gen_range(0.5..5.0), rng.gen_range(-0.3..0.3), rng.gen_range(0.5..5.0)];
    for (k, w) in poses.windows(2).enumerate() {
        if rng.gen_bool(0.3) {
            g.add_vertex(poses[k], Pose { x: value(rng), y: value(rng), theta: value(rng) / 10.0 }).ok();
        }
        let info = [rng.gen_range(1.0..100.0), 0.01, 0.0, rng.gen_range(1.0..100.0), 0.0, rng.gen_range(1.0..100.0)];
        g.add_edge(w[0], w[1], value(rng), value(rng), value(rng) / 10.0, Weights::Information(info)).unwrap();
    }
    for &l in &landmarks {
        if rng.gen_bool(0.5) {
            g.add_landmark_vertex(l, value(rng), value(rng)).unwrap();
        }
        for _ in 0..rng.gen_range(1..3) {
            let p = *poses.choose(rng).unwrap();
            g.add_observation(p, l, value(rng), value(rng), info2(rng)).unwrap();
        }
    }
    match rng.gen_range(0..4) {
        0 => {
            g.fix(*poses.choose(rng).unwrap());
        }
        1 => {
            let p = *poses.choose(rng).unwrap();
            g.add_pose_prior(p, value(rng), value(rng), 0.5, Weights::Information([2.0, 0.0, 0.1, 2.0, 0.0, 3.0])).unwrap();
            let p = *poses.choose(rng).unwrap();
            g.add_position_prior(p, value(rng), value(rng), info2(rng)).unwrap();
        }
        _ => {}
    }
    g
}

const TOKENS: &[&str] = &[
    "VERTEX_XY", "EDGE_SE2_XY", "LANDMARK2", "EDGE_PRIOR_SE2", "EDGE_PRIOR_SE2_XY", "VERTEX_SE2", "EDGE_SE2", "FIX",
    "EDGE2", "0", "1", "2", "3", "-1", "nan", "inf", "1e308", "1e-320", "0.5", "18446744073709551615",
    "18446744073709551616", "x", "#",
];

#[test]
fn mutated_landmark_files_are_rejected_on_a_line_or_round_trip() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(20240517);
    let (mut accepted, mut rejected) = (0, 0);
    for case in 0..4000 {
        let g = random_graph(&mut rng);
        let mut lines: Vec<String> = write(&g).lines().map(String::from).collect();
        if case % 10 != 0 {
            for _ in 0..rng.gen_range(1..4) {
                let len = lines.len();
                let l = rng.gen_range(0..len);
                match rng.gen_range(0..8) {
                    0 => {
                        lines.remove(l);
                    }
                    1 => lines.insert(l, lines[l].clone()),
                    2 => lines.swap(l, rng.gen_range(0..len)),
                    3 => lines.insert(l, String::new()),
                    _ => {
                        let mut fields: Vec<String> = lines[l].split(' ').map(String::from).collect();
                        let f = rng.gen_range(0..fields.len());
                        match rng.gen_range(0..3) {
                            0 => {
                                fields.remove(f);
                            }
                            1 => fields.insert(f, TOKENS.choose(&mut rng).unwrap().to_string()),
                            _ => fields[f] = TOKENS.choose(&mut rng).unwrap().to_string(),
                        }
                        lines[l] = fields.join(" ");
                    }
                }
                if lines.is_empty() {
                    lines.push(String::new());
                }
            }
        }
        let text = lines.join("\n") + "\n";
        let parsed = std::panic::catch_unwind(|| parse_str(&text, "<fuzz>"))
            .unwrap_or_else(|_| panic!("the reader panicked on:\n{text}"));
        match parsed {
            Ok((h, _)) => {
                accepted += 1;
                h.validate().unwrap_or_else(|e| panic!("{e} for an accepted graph:\n{text}"));
                assert_round_trip(&h);
                if case % 10 == 0 {
                    // the intact file gives the graph back
                    assert_eq!(snapshot(&h), written_snapshot(&g), "{text}");
                }
            }
            Err(Error::Parse { line, source_name, message }) => {
                rejected += 1;
                assert_eq!(source_name, "<fuzz>");
                assert!(!message.is_empty());
                assert!(line >= 1 && line <= text.lines().count(), "line {line} out of range: {message}\n{text}");
            }
            Err(Error::InvalidGraph { source_name, .. }) => {
                rejected += 1;
                assert_eq!(source_name, "<fuzz>");
            }
            Err(other) => panic!("unexpected error {other:?} for:\n{text}"),
        }
        assert!(case % 10 != 0 || accepted > 0, "an intact written file was rejected:\n{text}");
    }
    println!("mutated landmark files: {accepted} accepted, {rejected} rejected");
    assert!(accepted >= 400 && rejected >= 1000, "{accepted} accepted, {rejected} rejected");
}
