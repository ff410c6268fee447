//! `cplsync plot`, `solve --plot` and `study tightness` as a user runs them: the files they
//! write, what is in them, and their errors (exit 2, nothing written).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_cplsync"))
}

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data").join(name)
}

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cplsync-plot-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn entries(dir: &Path) -> BTreeSet<String> {
    std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A square with a diagonal: ids 0-1-2-3 consecutive (odometry), 3-0 and 0-2 loop closures.
const SQUARE: &str = "\
VERTEX_SE2 0 0 0 0
VERTEX_SE2 1 2.1 0.1 1.6
VERTEX_SE2 2 2 2.2 3.1
VERTEX_SE2 3 -0.1 2 -1.5
EDGE_SE2 0 1 2 0 1.5707963 100 0 0 100 0 1000
EDGE_SE2 1 2 2 0 1.5707963 100 0 0 100 0 1000
EDGE_SE2 2 3 2 0 1.5707963 100 0 0 100 0 1000
EDGE_SE2 3 0 2 0 1.5707963 100 0 0 100 0 1000
EDGE_SE2 0 2 2 2 3.1415926 50 0 0 50 0 500
";

/// Width and height from a PNG's IHDR chunk.
fn png_size(bytes: &[u8]) -> (u32, u32) {
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "not a PNG");
    assert_eq!(&bytes[12..16], b"IHDR");
    let be = |k: usize| u32::from_be_bytes([bytes[k], bytes[k + 1], bytes[k + 2], bytes[k + 3]]);
    (be(16), be(20))
}

#[test]
fn plots_a_solution_as_png_and_svg_with_the_certificate_in_the_title() {
    let dir = tmpdir("solution");
    let opt = dir.join("opt.g2o");
    let res = bin().arg("solve").arg(data("intel.g2o")).arg("-o").arg(&opt).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));

    let png = dir.join("intel.png");
    let res = bin().arg("plot").arg(data("intel.g2o")).arg(&opt).arg("-o").arg(&png).args(["--width", "800"]).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    let text = stderr(&res);
    assert!(text.contains("n = 1728, m = 2512, f = 52.348") && text.contains("certified optimal"), "{text}");
    let (w, h) = png_size(&std::fs::read(&png).unwrap());
    assert_eq!(w, 800);
    assert!(h > 400 && h < 1600, "{h}");

    let svg = dir.join("intel.svg");
    let res = bin()
        .arg("plot")
        .arg(data("intel.g2o"))
        .arg(&opt)
        .arg("--compare")
        .arg(data("intel.g2o"))
        .arg("-o")
        .arg(&svg)
        .output()
        .unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    let svg = std::fs::read_to_string(&svg).unwrap();
    assert!(svg.starts_with("<svg"));
    for needle in ["intel.g2o: n = 1728, m = 2512", "certified optimal", "opt.g2o (f = 52.348", "loop closures (785)", "x (m)", "y (m)"] {
        assert!(svg.contains(needle), "the SVG lacks {needle:?}");
    }
    // The initial guess is the overlay, with its own (larger) objective.
    assert!(svg.contains("intel.g2o estimates (f = 588.6"), "no compare legend");
    // No temporary files left behind.
    assert_eq!(entries(&dir), ["intel.png", "intel.svg", "opt.g2o"].map(String::from).into());
}

#[test]
fn plots_the_graphs_own_estimates_and_says_they_are_not_certified() {
    let dir = tmpdir("own");
    let graph = dir.join("square.g2o");
    std::fs::write(&graph, SQUARE).unwrap();
    let out = dir.join("square.svg");
    let res = bin().arg("plot").arg(&graph).arg("-o").arg(&out).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    let svg = std::fs::read_to_string(&out).unwrap();
    assert!(svg.contains("square.g2o: n = 4, m = 5") && svg.contains("NOT certified"), "{svg:.400}");
    assert!(svg.contains("loop closures (2)"), "the two non-consecutive edges are loop closures");
    let res = bin().arg("plot").arg(&graph).arg("-o").arg(&out).arg("--no-certify").output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    assert!(std::fs::read_to_string(&out).unwrap().contains("certificate not checked"));
}

#[test]
fn solve_plot_draws_the_solution_with_the_reports_verdict() {
    let dir = tmpdir("solve");
    let out = dir.join("m.svg");
    let res = bin().arg("solve").arg(data("manhattan.g2o")).arg("--plot").arg(&out).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    let svg = std::fs::read_to_string(&out).unwrap();
    assert!(svg.contains("manhattan.g2o: n = 3500, m = 5453, f = 6431.") && svg.contains("certified optimal"));
    // A bad picture name fails before solving, and -o is not written.
    let g2o = dir.join("out.g2o");
    let res = bin().arg("solve").arg(data("intel.g2o")).arg("-o").arg(&g2o).arg("--plot").arg(dir.join("x.gif")).output().unwrap();
    assert_eq!(res.status.code(), Some(2), "{}", stderr(&res));
    assert!(stderr(&res).contains(".svg or .png"), "{}", stderr(&res));
    assert!(!g2o.exists());
}

#[test]
fn plot_errors_exit_2_and_write_nothing() {
    let dir = tmpdir("errors");
    let graph = dir.join("square.g2o");
    std::fs::write(&graph, SQUARE).unwrap();
    // A solution that lacks id 3, and one with an id the graph does not have.
    let partial = dir.join("partial.g2o");
    std::fs::write(&partial, "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 2 0 1.57\nVERTEX_SE2 2 2 2 3.14\n").unwrap();
    let extra = dir.join("extra.g2o");
    std::fs::write(&extra, "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 2 0 1.57\nVERTEX_SE2 2 2 2 3.14\nVERTEX_SE2 3 0 2 0\nVERTEX_SE2 9 0 0 0\n").unwrap();
    let no_vertices = dir.join("bare.g2o");
    std::fs::write(&no_vertices, SQUARE.lines().filter(|l| l.starts_with("EDGE")).collect::<Vec<_>>().join("\n")).unwrap();
    // An existing picture must survive a failed run untouched.
    let keep = dir.join("keep.png");
    std::fs::write(&keep, b"old").unwrap();
    let before = entries(&dir);

    let cases: Vec<(Vec<PathBuf>, PathBuf, &str)> = vec![
        (vec![graph.clone()], dir.join("out.jpg"), "must end in .svg or .png"),
        (vec![graph.clone()], dir.join("out"), "must end in .svg or .png"),
        (vec![graph.clone(), partial.clone()], keep.clone(), "no pose for id 3"),
        (vec![graph.clone(), extra.clone()], keep.clone(), "pose 9 is not a pose of"),
        (vec![no_vertices.clone()], keep.clone(), "no vertex estimate for id 0"),
        (vec![graph.clone()], dir.join("missing-dir").join("out.png"), "missing-dir"),
        (vec![dir.join("nope.g2o")], dir.join("out.svg"), "nope.g2o"),
    ];
    for (inputs, out, needle) in cases {
        let res = bin().arg("plot").args(&inputs).arg("-o").arg(&out).output().unwrap();
        let text = stderr(&res);
        assert_eq!(res.status.code(), Some(2), "{inputs:?} -> {out:?}: {text}");
        assert!(text.contains(needle), "{inputs:?}: expected {needle:?} in {text}");
        assert_eq!(entries(&dir), before, "{inputs:?} left files behind");
    }
    // --compare is checked like SOLUTION.
    let res = bin().arg("plot").arg(&graph).arg("--compare").arg(&partial).arg("-o").arg(&keep).output().unwrap();
    assert_eq!(res.status.code(), Some(2), "{}", stderr(&res));
    assert_eq!(std::fs::read(&keep).unwrap(), b"old");
}

/// Parses a TSV into its header and rows of fields.
fn tsv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split('\t').map(String::from).collect();
    let rows: Vec<Vec<String>> = lines.map(|l| l.split('\t').map(String::from).collect()).collect();
    for r in &rows {
        assert_eq!(r.len(), header.len(), "ragged row in {}", path.display());
    }
    (header, rows)
}

fn column<'a>(header: &[String], rows: &'a [Vec<String>], name: &str) -> Vec<&'a str> {
    let k = header.iter().position(|h| h == name).unwrap_or_else(|| panic!("no column {name}"));
    rows.iter().map(|r| r[k].as_str()).collect()
}

fn run_quick_study(dir: &Path, jobs: &str) {
    // The matrix relaxation is not built on every branch yet: CI runs the complex one.
    let res = bin()
        .args(["study", "tightness", "--quick", "--relaxations", "complex", "--jobs", jobs, "-o"])
        .arg(dir)
        .output()
        .unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
}

#[test]
fn quick_tightness_study_writes_sane_tables_and_panels_independent_of_threads() {
    let root = tmpdir("study");
    let (one, two) = (root.join("one"), root.join("two"));
    run_quick_study(&one, "1");
    run_quick_study(&two, "2");

    let mut expected: BTreeSet<String> = ["trials.tsv", "trials.json", "summary.tsv"].map(String::from).into();
    for stem in ["fig3a_success_rate", "fig3b_suboptimality_bounds", "fig3c_objectives"] {
        expected.insert(format!("{stem}.png"));
        expected.insert(format!("{stem}.svg"));
    }
    assert_eq!(entries(&one), expected);
    for stem in ["fig3a_success_rate", "fig3b_suboptimality_bounds", "fig3c_objectives"] {
        assert_eq!(png_size(&std::fs::read(one.join(format!("{stem}.png"))).unwrap()), (900, 650));
        let svg = std::fs::read_to_string(one.join(format!("{stem}.svg"))).unwrap();
        assert!(svg.contains("angular RMSE (rad)") && svg.contains("CPL-Sync (complex)"), "{stem}");
    }

    // Per trial: 3 RMSEs x 3 trials, each a proven SDP optimum or honestly marked otherwise.
    let (h, rows) = tsv(&one.join("trials.tsv"));
    assert_eq!(rows.len(), 9);
    let num = |name: &str| -> Vec<f64> { column(&h, &rows, name).iter().map(|v| v.parse().unwrap()).collect() };
    let (gap, rounded, relaxed, bound) =
        (num("relative_gap"), num("rounded_objective"), num("relaxed_objective"), num("relative_suboptimality_bound"));
    let upper = num("relative_gap_upper");
    let outcome = column(&h, &rows, "outcome");
    let exact = column(&h, &rows, "exact_recovery");
    let proven = column(&h, &rows, "sdp_optimal");
    for k in 0..rows.len() {
        assert!(["exact", "gap", "unverified", "error"].contains(&outcome[k]), "{}", outcome[k]);
        assert_eq!(exact[k] == "true", outcome[k] == "exact");
        if proven[k] == "true" {
            assert!(gap[k] >= -1e-9, "negative gap {}", gap[k]);
            assert!(relaxed[k] <= rounded[k] * (1.0 + 1e-9), "f_SDP above the rounded value");
            assert!((gap[k] - (rounded[k] - relaxed[k]) / relaxed[k]).abs() <= 1e-12 + 1e-9 * gap[k].abs());
        }
        assert!(bound[k] >= 0.0 && bound[k] <= 1.0, "{}", bound[k]);
        // The paper's bound is bracketed by [relative_gap, relative_gap_upper] (a feasible
        // point's value above the SDP optimum, the dual bound below it).
        assert!(upper[k] >= gap[k], "bracket inverted: {} > {}", gap[k], upper[k]);
        let recovered = if proven[k] == "true" { gap[k] < 1e-6 } else { upper[k] < 1e-6 };
        assert_eq!(exact[k] == "true", recovered);
    }
    // Low noise is recovered exactly (paper: below about 0.15 rad).
    let rmse = num("rmse");
    for k in 0..rows.len() {
        if rmse[k] <= 0.05 {
            assert_eq!(outcome[k], "exact", "trial {k} at {} rad", rmse[k]);
        }
    }

    // The summary agrees with the trials.
    let (sh, srows) = tsv(&one.join("summary.tsv"));
    assert_eq!(srows.len(), 3);
    let rates: Vec<f64> = column(&sh, &srows, "success_rate").iter().map(|v| v.parse().unwrap()).collect();
    let exacts: Vec<usize> = column(&sh, &srows, "exact").iter().map(|v| v.parse().unwrap()).collect();
    for (rate, e) in rates.iter().zip(&exacts) {
        assert!((0.0..=1.0).contains(rate));
        assert!((rate - *e as f64 / 3.0).abs() < 1e-12);
    }
    assert_eq!(exacts.iter().sum::<usize>(), outcome.iter().filter(|o| **o == "exact").count());

    // JSON: the same trials, and the settings.
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(one.join("trials.json")).unwrap()).unwrap();
    assert_eq!(json["trials"].as_array().unwrap().len(), 9);
    assert_eq!(json["config"]["poses"], 500);
    assert_eq!(json["config"]["relaxations"][0], "complex");
    assert_eq!(json["trials"][0]["relaxation"], "complex");
    assert!(json["wall_seconds"].as_f64().unwrap() > 0.0);

    // Everything but the timings is independent of the number of threads.
    let strip = |dir: &Path| {
        let (h, rows) = tsv(&dir.join("trials.tsv"));
        let t = h.iter().position(|c| c == "seconds").unwrap();
        rows.into_iter().map(|mut r| {
            r.remove(t);
            r
        }).collect::<Vec<_>>()
    };
    assert_eq!(strip(&one), strip(&two));
}

#[test]
fn study_usage_errors_exit_2() {
    let dir = tmpdir("study-bad");
    for args in [
        vec!["--rmse", "0"],
        vec!["--rmse", "2.5"],
        vec!["--trials", "0"],
        vec!["--relaxations", "quaternion"],
        vec!["--jobs", "0"],
    ] {
        let res = bin().args(["study", "tightness", "--quick", "-o"]).arg(dir.join("out")).args(&args).output().unwrap();
        assert_eq!(res.status.code(), Some(2), "{args:?}: {}", stderr(&res));
    }
}
