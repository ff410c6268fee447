//! The `cplsync` binary as a user runs it: exit codes, messages, outputs.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_cplsync"))
}

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data").join(name)
}

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cplsync-cli-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A small connected graph with non-contiguous, unsorted ids (5, 17, 1000000, 3).
const SMALL: &str = "\
VERTEX_SE2 5 0 0 0
VERTEX_SE2 17 1 0 1.5707963
VERTEX_SE2 1000000 1 1 3.14159
VERTEX_SE2 3 0 1 -1.5707963
EDGE_SE2 5 17 1.0 0.02 1.56 100 0 0 100 0 1000
EDGE_SE2 17 1000000 1.01 -0.01 1.58 100 0 0 100 0 1000
EDGE_SE2 1000000 3 0.98 0.03 1.55 100 0 0 100 0 1000
EDGE_SE2 3 5 1.02 0.0 1.57 100 0 0 100 0 1000
EDGE_SE2 5 1000000 1.41 1.42 1.6 50 0 0 50 0 500
";

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn solves_a_bundled_dataset_and_writes_outputs() {
    let dir = tmpdir("solve");
    let out = dir.join("out.g2o");
    let report = dir.join("report.json");
    let res = bin()
        .args(["solve"])
        .arg(data("intel.g2o"))
        .arg("-o")
        .arg(&out)
        .arg("--report")
        .arg(&report)
        .arg("--require-certificate")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert_eq!(res.status.code(), Some(0), "{stderr}");
    assert!(stderr.contains("CERTIFIED"), "{stderr}");
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    for key in [
        "n", "m", "objective", "lower_bound", "dual_bound", "suboptimality_bound", "lambda_min", "certified",
        "rank", "iterations", "timings",
    ] {
        assert!(json.get(key).is_some(), "report lacks {key}");
    }
    for phase in ["read", "build", "init", "optimize", "verify", "round", "total"] {
        assert!(json["timings"][phase].as_f64().unwrap() >= 0.0, "timing {phase}");
    }
    assert_eq!(json["n"], 1728);
    assert_eq!(json["certified"], true);
    let f = json["objective"].as_f64().unwrap();
    assert!((f - 52.3482275933).abs() / 52.3482275933 < 1e-6, "{f}");
    // The output re-reads as the same graph, and its poses evaluate to the reported objective.
    let (g, _) = cplsync::io::read_graph(&out).unwrap();
    assert_eq!((g.n(), g.m()), (1728, 2512));
    let poses: Vec<_> = g.initial().iter().map(|p| p.expect("every pose written")).collect();
    let rho: Vec<_> = poses.iter().map(|p| p.translation()).collect();
    let x: Vec<_> = poses.iter().map(|p| p.rotation()).collect();
    let f2 = cplsync::relaxation::rounding::objective(&g, &rho, &x);
    assert!((f2 - f).abs() <= 1e-9 * f, "{f2} vs {f}");
}

#[test]
fn reads_standard_input_and_keeps_ids() {
    let dir = tmpdir("stdin");
    let out = dir.join("out.g2o");
    let mut child = bin()
        .args(["solve", "-", "-o"])
        .arg(&out)
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(SMALL.as_bytes()).unwrap();
    let res = child.wait_with_output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", String::from_utf8_lossy(&res.stderr));
    let text = std::fs::read_to_string(&out).unwrap();
    let ids: Vec<&str> = text
        .lines()
        .filter(|l| l.starts_with("VERTEX_SE2"))
        .map(|l| l.split_whitespace().nth(1).unwrap())
        .collect();
    assert_eq!(ids, ["5", "17", "1000000", "3"]);
    // The first pose keeps its input estimate (the gauge).
    let first: Vec<f64> = text.lines().next().unwrap().split_whitespace().skip(2).map(|v| v.parse().unwrap()).collect();
    assert!(first.iter().all(|v| v.abs() < 1e-12), "{first:?}");
}

#[test]
fn bad_input_exits_2_naming_file_and_line_and_writes_nothing() {
    let dir = tmpdir("bad");
    let cases = [
        ("nan.g2o", "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 1 2 nan 0 0 1 0 0 1 0 1\n", ":2:"),
        ("short.g2o", "EDGE_SE2 0 1 1 0 0 1 0 0 1 0\n", ":1:"),
        ("unknown.g2o", "# c\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nVERTEX_XYZ 3 1 2 3\n", ":3:"),
        ("notpd.g2o", "EDGE_SE2 0 1 1 0 0 1 0 0 -1 0 1\n", ":1:"),
        ("loop.g2o", "EDGE_SE2 4 4 1 0 0 1 0 0 1 0 1\n", ":1:"),
        ("disconnected.g2o", "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 2 3 1 0 0 1 0 0 1 0 1\n", "2 connected components"),
    ];
    for (name, text, needle) in cases {
        let input = write(&dir, name, text);
        let out = dir.join(format!("{name}.out"));
        let res = bin().arg("solve").arg(&input).arg("-o").arg(&out).output().unwrap();
        let stderr = String::from_utf8_lossy(&res.stderr);
        assert_eq!(res.status.code(), Some(2), "{name}: {stderr}");
        assert!(stderr.contains(name) && stderr.contains(needle), "{name}: {stderr}");
        assert!(!stderr.contains("panicked"), "{name}: {stderr}");
        assert!(!out.exists(), "{name}: output written");
    }
}

#[test]
fn relaxation_matrix_certifies_the_same_optimum() {
    let dir = tmpdir("matrix");
    let mut objectives = Vec::new();
    for relaxation in ["complex", "matrix"] {
        let report = dir.join(format!("{relaxation}.json"));
        let res = bin()
            .arg("solve")
            .arg(data("MIT.g2o"))
            .args(["--relaxation", relaxation, "--require-certificate", "--report"])
            .arg(&report)
            .output()
            .unwrap();
        assert_eq!(res.status.code(), Some(0), "{relaxation}: {}", String::from_utf8_lossy(&res.stderr));
        let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
        assert_eq!(json["certified"], true);
        objectives.push(json["objective"].as_f64().unwrap());
    }
    assert!((objectives[0] - objectives[1]).abs() <= 1e-8 * objectives[0], "{objectives:?}");
    let res = bin().arg("solve").arg(data("MIT.g2o")).args(["--relaxation", "quaternion"]).output().unwrap();
    assert_eq!(res.status.code(), Some(2));
}

#[test]
fn both_rank1_preconditioners_certify_the_same_optimum() {
    let dir = tmpdir("preconditioner");
    let mut seen = Vec::new();
    for preconditioner in ["tangent", "complex"] {
        let report = dir.join(format!("{preconditioner}.json"));
        let res = bin()
            .arg("solve")
            .arg(data("M3500.g2o"))
            .args(["--preconditioner", preconditioner, "--require-certificate", "--report"])
            .arg(&report)
            .output()
            .unwrap();
        assert_eq!(res.status.code(), Some(0), "{preconditioner}: {}", String::from_utf8_lossy(&res.stderr));
        let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
        assert_eq!(json["tangent_preconditioner"], preconditioner == "tangent");
        seen.push((json["objective"].as_f64().unwrap(), json["inner_iterations"].as_u64().unwrap()));
    }
    assert!((seen[0].0 - seen[1].0).abs() <= 1e-9 * seen[0].0, "{seen:?}");
    assert!(seen[0].1 < seen[1].1, "tCG with the tangent preconditioner vs the complex one: {seen:?}");
    let res = bin().arg("solve").arg(data("MIT.g2o")).args(["--preconditioner", "jacobi"]).output().unwrap();
    assert_eq!(res.status.code(), Some(2));
}

#[test]
fn usage_errors_exit_2() {
    let res = bin().args(["solve"]).output().unwrap();
    assert_eq!(res.status.code(), Some(2));
    let res = bin().args(["frobnicate"]).output().unwrap();
    assert_eq!(res.status.code(), Some(2));
    let res = bin().arg("solve").arg(data("intel.g2o")).args(["--rank", "3", "--max-rank", "2"]).output().unwrap();
    assert_eq!(res.status.code(), Some(2), "{}", String::from_utf8_lossy(&res.stderr));
}

#[test]
fn unwritable_output_fails_before_solving_and_keeps_existing_files() {
    let dir = tmpdir("unwritable");
    let missing = dir.join("no/such/dir/out.g2o");
    let res = bin().arg("solve").arg(data("intel.g2o")).arg("-o").arg(&missing).output().unwrap();
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert_eq!(res.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("no/such/dir"), "{stderr}");
    assert!(!stderr.contains("CERTIFIED"), "solved before failing: {stderr}");
    // A failed run leaves an existing output untouched.
    let existing = write(&dir, "keep.g2o", "precious\n");
    let bad = write(&dir, "bad.g2o", "EDGE_SE2 0 1 1 0 0 1 0 0 1 0\n");
    let res = bin().arg("solve").arg(&bad).arg("-o").arg(&existing).output().unwrap();
    assert_eq!(res.status.code(), Some(2));
    assert_eq!(std::fs::read_to_string(&existing).unwrap(), "precious\n");
    let leftovers: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(leftovers.len(), 2, "temporary files left: {leftovers:?}");
}

#[test]
fn missing_input_exits_2() {
    let res = bin().args(["solve", "/nonexistent/graph.g2o"]).output().unwrap();
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert_eq!(res.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("/nonexistent/graph.g2o"), "{stderr}");
}

#[test]
fn certify_accepts_the_optimum_and_rejects_the_initial_guess_with_a_gap() {
    let dir = tmpdir("certify");
    let out = dir.join("opt.g2o");
    let res = bin().arg("solve").arg(data("MIT.g2o")).arg("-o").arg(&out).output().unwrap();
    assert_eq!(res.status.code(), Some(0));
    // The optimum written by solve is certified.
    let report = dir.join("c.json");
    let res = bin()
        .arg("certify")
        .arg(data("MIT.g2o"))
        .arg(&out)
        .arg("--report")
        .arg(&report)
        .arg("--require-certificate")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert_eq!(res.status.code(), Some(0), "{stderr}");
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(json["certified"], true);
    assert!(json["relative_stationarity"].as_f64().unwrap() < 1e-6);
    // The odometry-chained initial guess of the file is not, and the gap says by how much.
    let res = bin()
        .arg("certify")
        .arg(data("MIT.g2o"))
        .arg(data("MIT.g2o"))
        .arg("--report")
        .arg(&report)
        .arg("--require-certificate")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert_eq!(res.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("NOT certified"), "{stderr}");
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(json["certified"], false);
    let gap = json["suboptimality_bound"].as_f64().unwrap();
    let f = json["objective"].as_f64().unwrap();
    assert!(gap > 0.0 && f - gap <= 61.1541160919 * (1.0 + 1e-9), "gap {gap}, objective {f}");
    // Without --require-certificate the same run exits 0.
    let res = bin().arg("certify").arg(data("MIT.g2o")).arg(data("MIT.g2o")).output().unwrap();
    assert_eq!(res.status.code(), Some(0));
}

#[test]
fn certify_rejects_a_solution_without_every_pose() {
    let dir = tmpdir("certify-missing");
    let partial = write(&dir, "partial.g2o", "VERTEX_SE2 5 0 0 0\nVERTEX_SE2 17 1 0 1.57\n");
    let graph = write(&dir, "g.g2o", SMALL);
    let res = bin().arg("certify").arg(&graph).arg(&partial).output().unwrap();
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert_eq!(res.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("no pose for id 1000000"), "{stderr}");
}

#[test]
fn simulate_city_is_deterministic_and_solvable() {
    let dir = tmpdir("simulate");
    let a = dir.join("a.g2o");
    let b = dir.join("b.g2o");
    let truth = dir.join("t.g2o");
    for p in [&a, &b] {
        let res = bin()
            .args(["simulate", "city", "--poses", "400", "--seed", "9", "-o"])
            .arg(p)
            .arg("--truth")
            .arg(&truth)
            .output()
            .unwrap();
        assert_eq!(res.status.code(), Some(0), "{}", String::from_utf8_lossy(&res.stderr));
    }
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    let res = bin().arg("solve").arg(&a).arg("--require-certificate").output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", String::from_utf8_lossy(&res.stderr));
    let res = bin().args(["simulate", "city", "--kappa", "10", "--angular-rmse", "0.1", "-o"]).arg(&a).output().unwrap();
    assert_eq!(res.status.code(), Some(2));
}

/// `simulate cycle|chain|star|grid` write graphs that `solve` certifies (one thread), each
/// with its documented number of measurements.
#[test]
fn simulated_graph_kinds_are_written_and_certified() {
    let dir = tmpdir("kinds");
    for (kind, extra, m) in [
        ("cycle", vec![], 2000),
        ("chain", vec!["--loop-closures", "2"], 2001),
        ("star", vec![], 1999),
        ("grid", vec![], 2 * 44 * 43),
    ] {
        let file = dir.join(format!("{kind}.g2o"));
        let out = bin()
            .args(["simulate", kind, "--poses", "2000", "-o"])
            .arg(&file)
            .args(&extra)
            .output()
            .unwrap();
        assert!(out.status.success(), "{kind}: {}", String::from_utf8_lossy(&out.stderr));
        let edges = std::fs::read_to_string(&file).unwrap().lines().filter(|l| l.starts_with("EDGE_SE2")).count();
        assert_eq!(edges, m, "{kind}");
        let out = bin().args(["solve", "--threads", "1", "--require-certificate"]).arg(&file).output().unwrap();
        assert!(out.status.success(), "{kind}: {}", String::from_utf8_lossy(&out.stderr));
    }
    let out = bin().args(["simulate", "cycle", "--poses", "2", "-o"]).arg(dir.join("x.g2o")).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
}
