//! Progress of `study` and `bench` off a terminal (issue 16, item 5): one count line per finished
//! item on stderr (`3/12 graphs: ...`), nothing of it on stdout; and `study tightness
//! --from-trials`, which writes the tables and panels of trials run elsewhere (a cluster).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_cplsync"))
}

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data").join(name)
}

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cplsync-progress-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The count lines of `text` (`k/total unit...`), as (k, total).
fn counts(text: &str, unit: &str) -> Vec<(usize, usize)> {
    text.lines()
        .filter_map(|l| {
            let (count, rest) = l.split_once(' ')?;
            let (k, total) = count.split_once('/')?;
            if rest != unit && !rest.starts_with(&format!("{unit}: ")) {
                return None;
            }
            Some((k.parse().ok()?, total.parse().ok()?))
        })
        .collect()
}

fn tightness(dir: &Path, extra: &[&str]) -> Output {
    bin()
        .args(["study", "tightness", "--trials", "2", "--rmse", "0.05,0.2", "--poses", "80", "--jobs", "2", "-o"])
        .arg(dir)
        .args(extra)
        .output()
        .unwrap()
}

#[test]
fn tightness_study_counts_graphs_on_stderr_only() {
    let dir = tmpdir("tightness");
    let res = tightness(&dir, &["--relaxations", "complex"]);
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    assert!(res.stdout.is_empty(), "stdout: {}", String::from_utf8_lossy(&res.stdout));
    let err = stderr(&res);
    // Parallel trials finish in any order; the count goes up by one per line.
    assert_eq!(counts(&err, "graphs"), vec![(1, 4), (2, 4), (3, 4), (4, 4)], "{err}");
    assert!(err.lines().any(|l| l.starts_with("4/4 graphs: rmse 0.") && l.contains("complex exact (rank ")), "{err}");
    // Off a terminal: no carriage returns or escape sequences.
    assert!(!err.contains('\r') && !err.contains('\x1b'), "{err:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn chi2_and_robust_studies_count_too() {
    let dir = tmpdir("studies");
    let res = bin()
        .args(["study", "chi2", "--poses", "60", "--anisotropy", "1,5", "--correlation", "0", "--seeds", "1", "-o"])
        .arg(dir.join("chi2"))
        .output()
        .unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    assert!(res.stdout.is_empty());
    assert_eq!(counts(&stderr(&res), "graphs"), vec![(1, 2), (2, 2)], "{}", stderr(&res));

    let res = bin()
        .args(["study", "robust", "--graphs", "", "--cities", "100", "--kinds", "random", "--rates", "0.1,0.2", "--seeds", "1", "-o"])
        .arg(dir.join("robust"))
        .output()
        .unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    assert!(res.stdout.is_empty());
    assert_eq!(counts(&stderr(&res), "trials"), vec![(1, 2), (2, 2)], "{}", stderr(&res));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bench_counts_runs_on_stderr_and_keeps_stdout_a_table() {
    let res = bin().arg("bench").arg(data("MIT.g2o")).arg(data("CSAIL.g2o")).args(["--runs", "2", "--format", "tsv"]).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    let err = stderr(&res);
    assert_eq!(counts(&err, "runs"), vec![(1, 4), (2, 4), (3, 4), (4, 4)], "{err}");
    assert!(err.contains("1/4 runs: MIT run 1 (") && err.contains("4/4 runs: CSAIL run 2 ("), "{err}");
    let out = String::from_utf8(res.stdout).unwrap();
    // stdout: the header and one row per graph, nothing else.
    assert_eq!(out.lines().count(), 3, "{out}");
    assert!(out.lines().all(|l| !l.contains(" runs")), "{out}");
}

#[test]
fn from_trials_rewrites_the_tables_and_panels_of_a_run() {
    let dir = tmpdir("from");
    let run = dir.join("run");
    let res = tightness(&run, &[]);
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    let again = dir.join("again");
    let res = bin().args(["study", "tightness", "--from-trials"]).arg(run.join("trials.json")).arg("-o").arg(&again).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    // The same tables, to the bit (floats read back correctly rounded), and the panels.
    for name in ["trials.tsv", "summary.tsv", "trials.json"] {
        assert_eq!(std::fs::read_to_string(run.join(name)).unwrap(), std::fs::read_to_string(again.join(name)).unwrap(), "{name}");
    }
    assert!(again.join("fig3a_success_rate.svg").exists() && again.join("fig3c_objectives.png").exists());

    // Errors: with run settings, a file that is not a study's, a trial outside the settings.
    let res = bin().args(["study", "tightness", "--from-trials"]).arg(run.join("trials.json")).args(["--trials", "3", "-o"]).arg(&again).output().unwrap();
    assert_eq!(res.status.code(), Some(2));
    assert!(stderr(&res).contains("cannot be used with"), "{}", stderr(&res));
    let bad = dir.join("bad.json");
    std::fs::write(&bad, "{\"trials\": []}").unwrap();
    let res = bin().args(["study", "tightness", "--from-trials"]).arg(&bad).arg("-o").arg(dir.join("x")).output().unwrap();
    assert_eq!(res.status.code(), Some(2));
    assert!(stderr(&res).contains("bad.json: not a tightness study's trials.json"), "{}", stderr(&res));
    let text = std::fs::read_to_string(run.join("trials.json")).unwrap().replacen("\"rmse\": 0.2,", "\"rmse\": 0.3,", 1);
    let other = dir.join("other.json");
    std::fs::write(&other, text).unwrap();
    let res = bin().args(["study", "tightness", "--from-trials"]).arg(&other).arg("-o").arg(dir.join("y")).output().unwrap();
    assert_eq!(res.status.code(), Some(2), "{}", stderr(&res));
    assert!(stderr(&res).contains("is not one of the settings' RMSEs and relaxations"), "{}", stderr(&res));
    let _ = std::fs::remove_dir_all(&dir);
}
