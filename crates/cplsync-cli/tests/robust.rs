//! `cplsync solve --robust tls` as a user runs it: labels, `--drop-outliers`, the report, the
//! summary, `--known-inliers FILE`, `--weight-floor`, `--latch-climbing`, bad options (exit 2, a message, no
//! output), and `study robust` on a small grid.

mod common;

use std::path::{Path, PathBuf};

use common::{data, run, stderr, tmpdir};

/// CSAIL with random wrong loop closures at rate 0.5, and its truth labels.
fn corrupted(dir: &Path) -> (PathBuf, PathBuf) {
    let (g, l) = (dir.join("csail_out.g2o"), dir.join("truth.tsv"));
    let out = run(&[&"simulate", &"outliers", &data("CSAIL.g2o"), &"-o", &g, &"--rate", &"0.5", &"--kind", &"random", &"--seed", &"4", &"--labels", &l]);
    assert!(out.status.success(), "{}", stderr(&out));
    (g, l)
}

fn inlier_column(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path).unwrap().lines().skip(1).map(|l| l.split('\t').nth(3).unwrap().to_string()).collect()
}

#[test]
fn robust_solve_writes_true_labels_accepted_edges_and_the_report() {
    let dir = tmpdir("robust");
    let (g, truth) = corrupted(&dir);
    let (labels, report, out) = (dir.join("labels.tsv"), dir.join("r.json"), dir.join("out.g2o"));
    let o = run(&[&"solve", &g, &"--robust", &"tls", &"--labels", &labels, &"--report", &report, &"-o", &out, &"--drop-outliers", &"--require-certificate"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stderr(&o);
    assert!(text.contains("robust (truncated least squares, GNC)") && text.contains("CERTIFIED"), "{text}");
    // The labels are the truth (every outlier rejected, no inlier lost).
    assert_eq!(inlier_column(&labels), inlier_column(&truth));
    let header = std::fs::read_to_string(&labels).unwrap();
    assert!(header.starts_with("edge\tfrom\tto\tinlier\tweight\n"));
    // -o --drop-outliers: only the accepted edges, i.e. the clean file's.
    let clean_edges = std::fs::read_to_string(data("CSAIL.g2o")).unwrap().lines().filter(|l| l.starts_with("EDGE_SE2")).count();
    let written = std::fs::read_to_string(&out).unwrap().lines().filter(|l| l.starts_with("EDGE_SE2")).count();
    assert_eq!(written, clean_edges);
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let robust = &r["robust"];
    assert_eq!(robust["kind"], "tls");
    assert_eq!(robust["accepted"].as_u64().unwrap() as usize, clean_edges);
    assert_eq!(robust["inlier"].as_array().unwrap().len(), r["m"].as_u64().unwrap() as usize);
    assert!(robust["steps"].as_array().unwrap().len() > 1 && robust["steps_certified"].is_boolean());
    // The certificate is the final problem's: certify the written poses on the clean graph.
    let c = run(&[&"certify", &data("CSAIL.g2o"), &out]);
    assert!(c.status.success() && stderr(&c).contains("CERTIFIED"), "{}", stderr(&c));
}

/// A larger weight floor (fewer edges in the early GNC steps) finds the same labels on CSAIL.
#[test]
fn a_weight_floor_keeps_the_labels_on_csail() {
    let dir = tmpdir("robust-floor");
    let (g, truth) = corrupted(&dir);
    let labels = dir.join("labels.tsv");
    let o = run(&[&"solve", &g, &"--robust", &"tls", &"--weight-floor", &"1e-3", &"--labels", &labels]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(inlier_column(&labels), inlier_column(&truth));
}

/// Climbing latched after a failed climb (`--latch-climbing`) finds the same labels on CSAIL.
#[test]
fn latched_climbing_keeps_the_labels_on_csail() {
    let dir = tmpdir("robust-climb");
    let (g, truth) = corrupted(&dir);
    let labels = dir.join("labels.tsv");
    let o = run(&[&"solve", &g, &"--robust", &"tls", &"--latch-climbing", &"--labels", &labels]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(inlier_column(&labels), inlier_column(&truth));
}

#[test]
fn known_inliers_from_a_file_are_kept() {
    let dir = tmpdir("robust-known");
    let (g, truth) = corrupted(&dir);
    let wrong = inlier_column(&truth).iter().position(|f| f == "0").unwrap();
    let list = dir.join("known.txt");
    std::fs::write(&list, format!("# the first outlier, declared known\n{wrong}\n")).unwrap();
    let labels = dir.join("labels.tsv");
    let o = run(&[&"solve", &g, &"--robust", &"tls", &"--known-inliers", &list, &"--labels", &labels]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(inlier_column(&labels)[wrong], "1");
    assert!(stderr(&o).contains("(1 known inliers)"), "{}", stderr(&o));
}

#[test]
fn bad_robust_options_exit_2_with_a_message_and_no_output() {
    let dir = tmpdir("robust-bad");
    let (g, _) = corrupted(&dir);
    let out = dir.join("never.json");
    let bad_list = dir.join("bad.txt");
    std::fs::write(&bad_list, "0\nseven\n").unwrap();
    let far = dir.join("far.txt");
    std::fs::write(&far, "0\n999999\n").unwrap();
    let cases: Vec<(Vec<&dyn AsRef<std::ffi::OsStr>>, String)> = vec![
        (vec![&"--robust", &"tls", &"--inlier-threshold", &"-1"], "finite and positive".into()),
        (vec![&"--robust", &"tls", &"--inlier-threshold", &"nan"], "finite and positive".into()),
        (vec![&"--robust", &"tls", &"--inlier-probability", &"1.5"], "strictly between 0 and 1".into()),
        (vec![&"--robust", &"huber"], "invalid value 'huber'".into()),
        (vec![&"--inlier-threshold", &"3"], "needs --robust tls".into()),
        (vec![&"--weight-floor", &"1e-3"], "--weight-floor needs --robust tls".into()),
        (vec![&"--latch-climbing"], "--latch-climbing needs --robust tls".into()),
        (vec![&"--robust", &"tls", &"--weight-floor", &"0"], "--weight-floor must be strictly between 0 and 1".into()),
        (vec![&"--robust", &"tls", &"--weight-floor", &"1"], "--weight-floor must be strictly between 0 and 1".into()),
        (vec![&"--robust", &"tls", &"--weight-floor", &"nan"], "--weight-floor must be strictly between 0 and 1".into()),
        (vec![&"--robust", &"tls", &"--drop-outliers"], "needs -o".into()),
        (vec![&"--robust", &"tls", &"--known-inliers", &bad_list], format!("{}:2: edge index `seven`", bad_list.display())),
        (vec![&"--robust", &"tls", &"--known-inliers", &far], format!("{}:2: edge index 999999 out of range", far.display())),
    ];
    for (extra, message) in cases {
        let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![&"solve", &g, &"--report", &out];
        args.extend(extra);
        let o = run(&args);
        assert_eq!(o.status.code(), Some(2), "{message}: {}", stderr(&o));
        assert!(stderr(&o).contains(&message), "expected {message:?} in {}", stderr(&o));
        assert!(!out.exists(), "no output after a bad option");
    }
}

/// `study robust` on one small grid: the summary has the TLS-against-truth column, every trial's
/// TLS objective is at most the true inliers' (CSAIL at rate 0.2 is recovered exactly), and a
/// bad weight floor is rejected before anything is written.
#[test]
fn the_robust_study_scores_the_search_against_the_truth() {
    let dir = tmpdir("robust-study");
    let data_dir = data("CSAIL.g2o").parent().unwrap().to_path_buf();
    let out = dir.join("study");
    let args: [&dyn AsRef<std::ffi::OsStr>; 16] =
        [&"study", &"robust", &"--data", &data_dir, &"--graphs", &"CSAIL", &"--cities", &"0", &"--kinds", &"random", &"--rates", &"0.2", &"--seeds", &"1", &"-o", &out];
    let o = run(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(summary.contains("TLS <= truth's") && summary.contains("weight floor 1e-9"), "{summary}");
    let tsv = std::fs::read_to_string(out.join("results.tsv")).unwrap();
    let header: Vec<&str> = tsv.lines().next().unwrap().split('\t').collect();
    let column = header.iter().position(|&h| h == "tls_ratio").expect("a tls_ratio column");
    let row: Vec<&str> = tsv.lines().nth(1).unwrap().split('\t').collect();
    let ratio: f64 = row[column].parse().unwrap();
    assert!((ratio - 1.0).abs() <= 1e-9, "TLS over the truth's: {ratio}");
    let bad = dir.join("bad");
    let mut bad_args: Vec<&dyn AsRef<std::ffi::OsStr>> = args[..14].to_vec();
    bad_args.extend([&"--weight-floor" as &dyn AsRef<std::ffi::OsStr>, &"0", &"-o", &bad]);
    let o = run(&bad_args);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--weight-floor must be strictly between 0 and 1"), "{}", stderr(&o));
    assert!(!bad.join("summary.md").exists());
}
