//! `cplsync simulate outliers` and `cplsync eval` as a user runs them: outputs, determinism,
//! exit codes and messages.

mod common;

use std::path::Path;
use std::process::Output;

use common::{bin, data, run, stderr, tmpdir};

fn outliers(input: &Path, output: &Path, labels: &Path, rate: &str, kind: &str, seed: &str) -> Output {
    run(&[&"simulate", &"outliers", &input, &"-o", &output, &"--rate", &rate, &"--kind", &kind, &"--seed", &seed, &"--labels", &labels])
}

#[test]
fn simulate_outliers_writes_the_graph_and_true_labels_deterministically() {
    let dir = tmpdir("outliers");
    let input = data("intel.g2o");
    let (clean, _) = cplsync::io::read_graph(&input).unwrap();
    let l = clean.edges().iter().filter(|e| clean.ids()[e.i].abs_diff(clean.ids()[e.j]) != 1).count();
    let (a, b, c) = (dir.join("a.g2o"), dir.join("b.g2o"), dir.join("c.g2o"));
    let (la, lb, lc) = (dir.join("a.tsv"), dir.join("b.tsv"), dir.join("c.tsv"));
    for (out, labels, seed) in [(&a, &la, "3"), (&b, &lb, "3"), (&c, &lc, "4")] {
        let res = outliers(&input, out, labels, "0.5", "random", seed);
        assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
        let message = stderr(&res);
        assert!(message.contains(&format!("{l} inlier loop closures, {l} outliers added")), "{message}");
        assert!(message.contains("vertices: the input's estimates"), "{message}");
    }
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert_eq!(std::fs::read(&la).unwrap(), std::fs::read(&lb).unwrap());
    assert_ne!(std::fs::read(&a).unwrap(), std::fs::read(&c).unwrap());

    // The output: the input's edges, then L outliers; the input's own vertex estimates.
    let (graph, _) = cplsync::io::read_graph(&a).unwrap();
    assert_eq!(graph.m(), clean.m() + l);
    assert_eq!(&graph.edges()[..clean.m()], clean.edges());
    assert_eq!(graph.initial(), clean.initial());
    // The labels: every original edge an inlier, every added one an outlier, weights 1/0; each
    // outlier wrong at the clean optimum.
    let labels = cplsync::io::labels::read_labels(&la, &graph).unwrap();
    assert_eq!(labels.len(), graph.m());
    for label in &labels {
        assert_eq!(label.inlier, label.edge < clean.m());
        assert_eq!(label.weight, if label.inlier { 1.0 } else { 0.0 });
    }
    let optimum = cplsync::solve(&clean, &cplsync::Options::default()).unwrap().poses;
    let r2 = cplsync::robust::residual::residuals(&graph, &optimum);
    let threshold = cplsync::robust::residual::default_threshold();
    assert!(labels.iter().filter(|l| !l.inlier).all(|l| r2[l.edge] > threshold));

    // A graph without vertex lines (CSAIL) gets the clean optimum as vertices; grouped outliers.
    let res = outliers(&data("CSAIL.g2o"), &a, &la, "0.5", "grouped", "0");
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    assert!(stderr(&res).contains("vertices: the clean optimum"), "{}", stderr(&res));
    let (graph, _) = cplsync::io::read_graph(&a).unwrap();
    assert!(graph.initial().iter().all(|p| p.is_some()));
}

#[test]
fn simulate_outliers_rejects_bad_options_and_input_with_exit_2_and_no_output() {
    let dir = tmpdir("outliers-bad");
    let (out, labels) = (dir.join("out.g2o"), dir.join("out.tsv"));
    let input = data("intel.g2o");
    let cases: [(&[&str], &str); 5] = [
        (&["--rate", "1.5", "--kind", "random"], "--rate must be in [0, 1) (got 1.5)"),
        (&["--rate", "nan", "--kind", "random"], "--rate must be in [0, 1) (got NaN)"),
        (&["--rate", "-0.1", "--kind", "local"], "--rate must be in [0, 1) (got -0.1)"),
        (&["--rate", "0.5", "--kind", "foo"], "invalid value 'foo' for '--kind"),
        (&["--rate", "0.5", "--kind", "grouped", "--group-size", "0"], "--group-size must be at least 1"),
    ];
    for (flags, message) in cases {
        let res = bin().args(["simulate", "outliers"]).arg(&input).arg("-o").arg(&out).arg("--labels").arg(&labels).args(flags).output().unwrap();
        assert_eq!(res.status.code(), Some(2), "{flags:?}: {}", stderr(&res));
        assert!(stderr(&res).contains(message), "{flags:?}: {}", stderr(&res));
        assert!(!out.exists() && !labels.exists(), "{flags:?}: output written");
    }
    // A bad input line: named with file and line, nothing written.
    let bad = dir.join("bad.g2o");
    std::fs::write(&bad, "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 1 2 nan 0 0 1 0 0 1 0 1\n").unwrap();
    let res = outliers(&bad, &out, &labels, "0.5", "random", "0");
    assert_eq!(res.status.code(), Some(2));
    assert!(stderr(&res).contains("bad.g2o:2:"), "{}", stderr(&res));
    assert!(!out.exists() && !labels.exists());
    // A graph too small for the groups.
    let small = dir.join("small.g2o");
    let mut text = String::new();
    for k in 0..9 {
        text += &format!("EDGE_SE2 {k} {} 1 0 0 10 0 0 10 0 10\n", k + 1);
    }
    text += "EDGE_SE2 0 5 1 0 0 10 0 0 10 0 10\n";
    std::fs::write(&small, text).unwrap();
    let res = outliers(&small, &out, &labels, "0.5", "grouped", "0");
    assert_eq!(res.status.code(), Some(2), "{}", stderr(&res));
    assert!(stderr(&res).contains("need at least"), "{}", stderr(&res));
    assert!(!out.exists() && !labels.exists());
}

#[test]
fn eval_reports_trajectory_errors_and_detection() {
    let dir = tmpdir("eval");
    let (graph, truth, solution) = (dir.join("city.g2o"), dir.join("truth.g2o"), dir.join("sol.g2o"));
    let res = run(&[&"simulate", &"city", &"--poses", &"300", &"--grid", &"8", &"-o", &graph, &"--truth", &truth]);
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    let res = run(&[&"solve", &graph, &"-o", &solution]);
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));

    // The reference against itself: zero errors.
    let report = dir.join("self.json");
    let res = run(&[&"eval", &truth, &truth, &"--report", &report]);
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert!(json["ate"]["translation_rmse"].as_f64().unwrap() < 1e-12);
    assert_eq!(json["rpe"]["pairs"], 299);
    assert!(json["detection"].is_null());

    // Labels: the truth of `simulate outliers`, and an estimate that wrongly rejects edge 0.
    let (corrupted, labels, estimated) = (dir.join("corrupted.g2o"), dir.join("truth.tsv"), dir.join("est.tsv"));
    let res = outliers(&graph, &corrupted, &labels, "0.5", "local", "1");
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    let text = std::fs::read_to_string(&labels).unwrap();
    let edited = text.replacen("0\t0\t1\t1\t1.0\n", "0\t0\t1\t0\t0.0\n", 1);
    assert_ne!(edited, text);
    std::fs::write(&estimated, edited).unwrap();
    let report = dir.join("report.json");
    let res = run(&[&"eval", &solution, &truth, &"--labels", &labels, &"--estimated-labels", &estimated, &"--graph", &corrupted, &"--report", &report]);
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    let summary = stderr(&res);
    assert!(summary.contains("ATE (300 poses)") && summary.contains("RPE (299 consecutive pairs)") && summary.contains("FP 1, FN 0"), "{summary}");
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let ate = json["ate"]["translation_rmse"].as_f64().unwrap();
    assert!(ate > 0.0 && ate < 1.0, "{ate}");
    let d = &json["detection"];
    let tp = d["true_positives"].as_u64().unwrap();
    assert!(tp > 0 && d["false_positives"] == 1 && d["false_negatives"] == 0);
    assert_eq!(d["recall"], 1.0);
    assert!((d["precision"].as_f64().unwrap() - tp as f64 / (tp + 1) as f64).abs() < 1e-15);
    assert_eq!(json["graph"], corrupted.display().to_string());

    // Mismatched ids: exit 2 naming the id and the file, no report.
    let partial = dir.join("partial.g2o");
    let text: String = std::fs::read_to_string(&truth).unwrap().lines().filter(|l| !l.starts_with("VERTEX_SE2 7 ")).map(|l| format!("{l}\n")).collect();
    std::fs::write(&partial, text).unwrap();
    let report = dir.join("bad.json");
    for (est, reference, needle) in [(&solution, &partial, "pose 7 is not a pose of"), (&partial, &solution, "no pose for id 7 of")] {
        let res = run(&[&"eval", est, reference, &"--report", &report]);
        assert_eq!(res.status.code(), Some(2), "{}", stderr(&res));
        let message = stderr(&res);
        assert!(message.contains(needle) && message.contains(&est.display().to_string()), "{message}");
        assert!(!report.exists());
    }
    // Labels need the graph, and labels of another graph are rejected naming the line.
    let res = run(&[&"eval", &solution, &truth, &"--labels", &labels, &"--estimated-labels", &estimated]);
    assert_eq!(res.status.code(), Some(2));
    let res = run(&[&"eval", &solution, &truth, &"--labels", &labels, &"--estimated-labels", &estimated, &"--graph", &graph]);
    assert_eq!(res.status.code(), Some(2), "{}", stderr(&res));
    assert!(stderr(&res).contains("truth.tsv:") && stderr(&res).contains("out of range"), "{}", stderr(&res));
}
