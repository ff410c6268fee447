//! Landmarks and priors (CPL-SLAM) through the `cplsync` binary: `solve` and its outputs,
//! `certify` of a solution file with and without its landmark positions, priors in the world
//! frame, line-numbered errors for every new record, the options that do not support landmarks,
//! `simulate city --landmarks`, `plot` and `bench`.

mod common;

use std::path::{Path, PathBuf};

use common::{bin, data, stderr, tmpdir};

/// victoriaPark's certified optimum (data/REFERENCE.tsv).
const VICTORIA_PARK_F: f64 = 466.030492387;

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn lines_of<'a>(text: &'a str, record: &str) -> Vec<&'a str> {
    text.lines().filter(|l| l.split_whitespace().next() == Some(record)).collect()
}

/// Solves `input` with `-o out --report report` and returns the report.
fn solve(input: &Path, out: &Path, report: &Path) -> (serde_json::Value, String) {
    let res = bin().arg("solve").arg(input).arg("-o").arg(out).arg("--report").arg(report).output().unwrap();
    let err = stderr(&res);
    assert_eq!(res.status.code(), Some(0), "{err}");
    (json(report), err)
}

/// victoriaPark solved once per test that needs it: (directory, OUT.g2o, report, summary).
fn victoria_park(tag: &str) -> (PathBuf, PathBuf, serde_json::Value, String) {
    let dir = tmpdir(tag);
    let out = dir.join("vp.g2o");
    let (report, err) = solve(&data("victoriaPark.g2o"), &out, &dir.join("vp.json"));
    (dir, out, report, err)
}

#[test]
fn victoria_park_is_certified_at_the_reference_with_its_landmarks_in_the_outputs() {
    let (dir, out, report, err) = victoria_park("lm-solve");
    let f = report["objective"].as_f64().unwrap();
    assert!((f - VICTORIA_PARK_F).abs() / VICTORIA_PARK_F < 1e-6, "objective {f}");
    assert_eq!(report["certified"], true);
    assert!(err.contains("CERTIFIED"), "{err}");
    // The summary line names the landmarks and observations.
    let first = err.lines().next().unwrap();
    assert!(first.contains("n = 6969, m = 6968, 151 landmarks (3640 observations)"), "{first}");
    // The report's counts.
    assert_eq!(report["n"], 6969);
    assert_eq!(report["m"], 6968);
    assert_eq!(report["landmarks"], 151);
    assert_eq!(report["observations"], 3640);
    assert_eq!(report["priors"], 0);
    assert_eq!(report["world_frame"], false);

    // -o: the poses, the 151 landmark positions and every measurement.
    let text = std::fs::read_to_string(&out).unwrap();
    assert_eq!(lines_of(&text, "VERTEX_SE2").len(), 6969);
    assert_eq!(lines_of(&text, "VERTEX_XY").len(), 151);
    assert_eq!(lines_of(&text, "EDGE_SE2").len(), 6968);
    assert_eq!(lines_of(&text, "LANDMARK2").len(), 3640);
    let positions = cplsync::io::read_landmark_positions(&out).unwrap();
    assert_eq!(positions.len(), 151);
    assert!(positions.iter().all(|(_, (x, y))| x.is_finite() && y.is_finite()));

    // It reads back as the same problem: the same optimum.
    let (again, err) = solve(&out, &dir.join("again.g2o"), &dir.join("again.json"));
    let g = again["objective"].as_f64().unwrap();
    assert!((g - f).abs() <= 1e-9 * f, "{g} vs {f}");
    assert_eq!(again["landmarks"], 151);
    assert_eq!(again["observations"], 3640);
    assert!(err.contains("CERTIFIED"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn certify_reads_the_landmarks_of_the_solution_file_or_takes_the_best_ones() {
    let (dir, out, report, _) = victoria_park("lm-certify");
    let f = report["objective"].as_f64().unwrap();
    let graph = data("victoriaPark.g2o");
    let certify = |solution: &Path, json: Option<&Path>| {
        let mut c = bin();
        c.arg("certify").arg(&graph).arg(solution).arg("--require-certificate");
        if let Some(j) = json {
            c.arg("--report").arg(j);
        }
        c.output().unwrap()
    };
    // The solution as written, landmarks included.
    let verdict = dir.join("verdict.json");
    let res = certify(&out, Some(&verdict));
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    assert!(stderr(&res).contains("CERTIFIED"), "{}", stderr(&res));
    let v = json(&verdict);
    assert_eq!(v["certified"], true);
    assert_eq!(v["landmarks"], 151);
    assert_eq!(v["observations"], 3640);
    assert!((v["objective"].as_f64().unwrap() - f).abs() <= 1e-9 * f);

    // Without VERTEX_XY lines: the best landmark positions for the poses, still certified.
    let text = std::fs::read_to_string(&out).unwrap();
    let keep = |drop: &dyn Fn(&str) -> bool| text.lines().filter(|l| !drop(l)).collect::<Vec<_>>().join("\n") + "\n";
    let bare = write(&dir, "no_landmarks.g2o", &keep(&|l| l.starts_with("VERTEX_XY ")));
    let res = certify(&bare, None);
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    assert!(stderr(&res).contains("CERTIFIED"), "{}", stderr(&res));

    // Some landmarks but not all: an error naming the first missing one.
    let first_id = lines_of(&text, "VERTEX_XY")[0].split_whitespace().nth(1).unwrap().to_string();
    let partial = write(&dir, "partial.g2o", &keep(&|l| l.starts_with(&format!("VERTEX_XY {first_id} "))));
    let res = certify(&partial, None);
    let err = stderr(&res);
    assert_eq!(res.status.code(), Some(2), "{err}");
    assert!(err.contains("partial.g2o") && err.contains(&format!("no position for landmark {first_id} ")), "{err}");

    // A landmark the graph does not have.
    let extra = write(&dir, "extra.g2o", &format!("{text}VERTEX_XY 999999 1 2\n"));
    let res = certify(&extra, None);
    let err = stderr(&res);
    assert_eq!(res.status.code(), Some(2), "{err}");
    assert!(err.contains("landmark 999999 is not a landmark of"), "{err}");

    // A landmark moved by a metre: no longer optimal (exit 3 with --require-certificate).
    let moved: String = text
        .lines()
        .map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            if f.first() == Some(&"VERTEX_XY") && f[1] == first_id {
                let x: f64 = f[2].parse().unwrap();
                format!("VERTEX_XY {} {} {}\n", f[1], x + 1.0, f[3])
            } else {
                format!("{l}\n")
            }
        })
        .collect();
    let moved = write(&dir, "moved.g2o", &moved);
    let res = certify(&moved, None);
    assert_eq!(res.status.code(), Some(3), "{}", stderr(&res));
    assert!(stderr(&res).contains("NOT certified"), "{}", stderr(&res));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Three poses 1 m apart along their x axis, with two position priors that put the chain along
/// the world's y axis from (5, 5): pose 0 at (5, 5), pose 2 at (5, 7).
const PRIORS: &str = "\
VERTEX_SE2 0 0 0 0
VERTEX_SE2 1 1 0 0
VERTEX_SE2 2 2 0 0
EDGE_SE2 0 1 1 0 0 100 0 0 100 0 1000
EDGE_SE2 1 2 1 0 0 100 0 0 100 0 1000
EDGE_PRIOR_SE2_XY 0 5 5 100 0 100
EDGE_PRIOR_SE2_XY 2 5 7 100 0 100
";

#[test]
fn priors_put_the_poses_in_the_world_frame() {
    let dir = tmpdir("lm-priors");
    let input = write(&dir, "priors.g2o", PRIORS);
    let out = dir.join("out.g2o");
    let (report, err) = solve(&input, &out, &dir.join("r.json"));
    assert!(err.contains("2 priors (poses in the world frame)"), "{err}");
    assert!(err.contains("CERTIFIED"), "{err}");
    assert_eq!(report["priors"], 2);
    assert_eq!(report["world_frame"], true);
    let poses = cplsync::io::read_poses(&out).unwrap();
    let expected = [(0u64, 5.0, 5.0), (1, 5.0, 6.0), (2, 5.0, 7.0)];
    for (id, x, y) in expected {
        let p = poses.iter().find(|(i, _)| *i == id).unwrap().1;
        assert!((p.x - x).abs() < 1e-6 && (p.y - y).abs() < 1e-6, "pose {id} at {p:?}, prior ({x}, {y})");
        let heading = (p.theta - std::f64::consts::FRAC_PI_2).rem_euclid(std::f64::consts::TAU);
        assert!(heading.min(std::f64::consts::TAU - heading) < 1e-6, "pose {id} heading {}", p.theta);
    }
    // The priors are kept in the output.
    let text = std::fs::read_to_string(&out).unwrap();
    assert_eq!(lines_of(&text, "EDGE_PRIOR_SE2_XY").len(), 2);

    // A pose prior (EDGE_PRIOR_SE2) fixes the heading too.
    let pose_prior = PRIORS.lines().take(5).collect::<Vec<_>>().join("\n") + "\nEDGE_PRIOR_SE2 0 1 2 0.5 100 0 0 100 0 1000\n";
    let input = write(&dir, "pose_prior.g2o", &pose_prior);
    let (report, err) = solve(&input, &out, &dir.join("r.json"));
    assert!(err.contains("1 prior") && err.contains("(poses in the world frame)"), "{err}");
    assert_eq!(report["world_frame"], true);
    let poses = cplsync::io::read_poses(&out).unwrap();
    let p0 = poses.iter().find(|(i, _)| *i == 0).unwrap().1;
    assert!((p0.x - 1.0).abs() < 1e-6 && (p0.y - 2.0).abs() < 1e-6 && (p0.theta - 0.5).abs() < 1e-6, "{p0:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A valid start for the bad-input cases: three poses and two edges (lines 1-5).
const BASE: &str = "\
VERTEX_SE2 0 0 0 0
VERTEX_SE2 1 1 0 0
VERTEX_SE2 2 2 0 0
EDGE_SE2 0 1 1 0 0 100 0 0 100 0 1000
EDGE_SE2 1 2 1 0 0 100 0 0 100 0 1000
";

#[test]
fn bad_landmark_and_prior_records_exit_2_with_file_and_line_and_write_nothing() {
    let dir = tmpdir("lm-errors");
    let cases: &[(&str, &str, &[&str])] = &[
        (
            "xy_nan.g2o",
            "EDGE_SE2_XY 0 10 1 1 100 0 100\nEDGE_SE2_XY 1 10 0 1 100 0 100\nEDGE_SE2_XY 2 10 nan 1 100 0 100\n",
            &["xy_nan.g2o:8:", "'nan' is not a finite number"],
        ),
        ("short.g2o", "LANDMARK2 0 0 1 1 100 0\n", &["short.g2o:6:", "too few fields", "LANDMARK2 expects 7 fields"]),
        (
            "not_pd.g2o",
            "LANDMARK2 0 0 1 1 100 200 100\nLANDMARK2 1 0 0 1 100 0 100\n",
            &["not_pd.g2o:6:", "not positive definite"],
        ),
        ("is_pose.g2o", "EDGE_SE2_XY 0 2 1 1 100 0 100\n", &["is_pose.g2o:6:", "id 2 is a pose (line 3) and a landmark"]),
        (
            "unobserved.g2o",
            "VERTEX_XY 10 1 1\nVERTEX_XY 11 1 1\nEDGE_SE2_XY 0 10 1 1 100 0 100\nEDGE_SE2_XY 1 10 0 1 100 0 100\n",
            &["unobserved.g2o", "landmark 11 (VERTEX_XY on line 7) is never observed"],
        ),
        ("vertex_inf.g2o", "VERTEX_XY 10 inf 1\nEDGE_SE2_XY 0 10 1 1 100 0 100\n", &["vertex_inf.g2o:6:", "'inf' is not a finite number"]),
        ("prior_not_pd.g2o", "EDGE_PRIOR_SE2_XY 0 5 5 100 0 -100\n", &["prior_not_pd.g2o:6:", "not positive definite"]),
        (
            "prior_nan.g2o",
            "EDGE_PRIOR_SE2 0 5 5 0.5 100 0 0 100 0 1000\nEDGE_PRIOR_SE2_XY 2 5 nan 100 0 100\n",
            &["prior_nan.g2o:7:", "'nan' is not a finite number"],
        ),
        (
            "mixed.g2o",
            "LANDMARK2 0 0 1 1 100 0 100\nEDGE_SE2_XY 1 10 0 1 100 0 100\n",
            &["mixed.g2o:7:", "EDGE_SE2_XY cannot be mixed with LANDMARK2 (line 6)"],
        ),
    ];
    for (name, tail, needles) in cases {
        let input = write(&dir, name, &format!("{BASE}{tail}"));
        let out = dir.join(format!("{name}.out.g2o"));
        let report = dir.join(format!("{name}.json"));
        let res = bin().arg("solve").arg(&input).arg("-o").arg(&out).arg("--report").arg(&report).output().unwrap();
        let err = stderr(&res);
        assert_eq!(res.status.code(), Some(2), "{name}: {err}");
        for needle in *needles {
            assert!(err.contains(needle), "{name}: expected {needle:?} in {err}");
        }
        assert!(!err.contains("panicked"), "{name}: {err}");
        assert!(!out.exists() && !report.exists(), "{name}: an output was written");
    }
    // Nothing but the inputs is left (no temporary files).
    let left = std::fs::read_dir(&dir).unwrap().count();
    assert_eq!(left, cases.len());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn chi2_and_robust_refuse_landmarks_and_priors() {
    let dir = tmpdir("lm-options");
    let priors = write(&dir, "priors.g2o", PRIORS);
    let inputs = [data("victoriaPark.g2o"), priors];
    for input in &inputs {
        for option in [["--objective", "chi2"], ["--robust", "tls"]] {
            let out = dir.join("out.g2o");
            let res = bin().arg("solve").arg(input).args(option).arg("-o").arg(&out).output().unwrap();
            let err = stderr(&res);
            assert_eq!(res.status.code(), Some(2), "{input:?} {option:?}: {err}");
            assert!(err.contains("landmarks or priors"), "{input:?} {option:?}: {err}");
            assert!(!out.exists(), "{input:?} {option:?}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn simulated_city_with_landmarks_is_certified_with_them() {
    let dir = tmpdir("lm-city");
    let city = dir.join("city.g2o");
    let res = bin().args(["simulate", "city", "--poses", "500", "--landmarks", "10", "-o"]).arg(&city).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    assert!(stderr(&res).contains("10 landmarks"), "{}", stderr(&res));
    let text = std::fs::read_to_string(&city).unwrap();
    assert_eq!(lines_of(&text, "VERTEX_XY").len(), 10);
    let res = bin().arg("solve").arg(&city).arg("--require-certificate").arg("--report").arg(dir.join("r.json")).output().unwrap();
    let err = stderr(&res);
    assert_eq!(res.status.code(), Some(0), "{err}");
    assert!(err.contains("CERTIFIED") && err.contains("n = 500,") && err.contains("10 landmarks ("), "{err}");
    let report = json(&dir.join("r.json"));
    assert_eq!(report["landmarks"], 10);
    assert_eq!(report["certified"], true);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn plot_draws_landmarks_observations_and_priors() {
    let (dir, out, _, _) = victoria_park("lm-plot");
    let graph = data("victoriaPark.g2o");
    let svg = dir.join("vp.svg");
    let res = bin().arg("plot").arg(&graph).arg(&out).arg("-o").arg(&svg).arg("--observations").output().unwrap();
    let err = stderr(&res);
    assert_eq!(res.status.code(), Some(0), "{err}");
    assert!(err.contains("n = 6969 + 151 landmarks, m = 6968 + 3640 observations, f = 466.030"), "{err}");
    assert!(err.contains("certified optimal"), "{err}");
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg"));
    for needle in ["landmarks (151)", "observations (3640)", "vp.g2o (f = 466.030", "victoriaPark.g2o: n = 6969 + 151 landmarks"] {
        assert!(text.contains(needle), "the SVG lacks {needle:?}");
    }
    // Without --observations: the landmarks only, and far fewer elements.
    let plain = dir.join("plain.svg");
    let res = bin().arg("plot").arg(&graph).arg(&out).arg("-o").arg(&plain).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    let plain_text = std::fs::read_to_string(&plain).unwrap();
    assert!(plain_text.contains("landmarks (151)") && !plain_text.contains("observations ("));
    assert!(plain_text.len() < text.len());
    // The solution without its VERTEX_XY lines: the best positions, the same objective; as PNG.
    let bare = write(
        &dir,
        "bare.g2o",
        &std::fs::read_to_string(&out).unwrap().lines().filter(|l| !l.starts_with("VERTEX_XY")).map(|l| format!("{l}\n")).collect::<String>(),
    );
    let png = dir.join("vp.png");
    let res = bin().arg("plot").arg(&graph).arg(&bare).arg("-o").arg(&png).arg("--no-certify").output().unwrap();
    let err = stderr(&res);
    assert_eq!(res.status.code(), Some(0), "{err}");
    assert!(err.contains("f = 466.030") && err.contains("certificate not checked"), "{err}");
    assert_eq!(&std::fs::read(&png).unwrap()[..8], b"\x89PNG\r\n\x1a\n");

    // A graph's own estimates (VERTEX_XY of a simulated City) and priors.
    let city = dir.join("city.g2o");
    let res = bin().args(["simulate", "city", "--poses", "300", "--landmarks", "5", "-o"]).arg(&city).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    let res = bin().arg("plot").arg(&city).arg("-o").arg(&svg).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    assert!(std::fs::read_to_string(&svg).unwrap().contains("landmarks (5)"));
    let priors = write(&dir, "priors.g2o", PRIORS);
    let res = bin().arg("plot").arg(&priors).arg("-o").arg(&svg).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.contains("priors (2)") && text.contains("m = 2 + 2 priors"), "{text:.600}");

    // solve --plot draws the landmarks too (at the solution's positions).
    let res = bin().arg("solve").arg(&graph).arg("--plot").arg(&svg).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    assert!(std::fs::read_to_string(&svg).unwrap().contains("landmarks (151)"));

    // A partial VERTEX_XY list is an error, as for certify.
    let text = std::fs::read_to_string(&out).unwrap();
    let first = lines_of(&text, "VERTEX_XY")[0].to_string();
    let partial = write(&dir, "partial.g2o", &text.replace(&format!("{first}\n"), ""));
    let bad = dir.join("bad.svg");
    let res = bin().arg("plot").arg(&graph).arg(&partial).arg("-o").arg(&bad).output().unwrap();
    assert_eq!(res.status.code(), Some(2), "{}", stderr(&res));
    assert!(stderr(&res).contains("no position for landmark"), "{}", stderr(&res));
    assert!(!bad.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bench_rows_show_landmark_counts_and_agree_with_the_reference() {
    let files = [data("victoriaPark.g2o"), data("intel.g2o")];
    let res = bin().arg("bench").args(&files).args(["--runs", "1", "--format", "tsv"]).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    let text = String::from_utf8(res.stdout).unwrap();
    let mut rows = text.lines().map(|l| l.split('\t').collect::<Vec<_>>());
    let header = rows.next().unwrap();
    let col = |row: &[&str], name: &str| row[header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no {name}"))].to_string();
    let rows: Vec<Vec<&str>> = rows.collect();
    let vp = rows.iter().find(|r| r[0] == "victoriaPark").unwrap();
    assert_eq!((col(vp, "n"), col(vp, "m")), ("6969".into(), "6968".into()));
    assert_eq!((col(vp, "landmarks"), col(vp, "observations"), col(vp, "priors")), ("151".into(), "3640".into(), "0".into()));
    let intel = rows.iter().find(|r| r[0] == "intel").unwrap();
    assert_eq!((col(intel, "n"), col(intel, "m"), col(intel, "landmarks")), ("1728".into(), "2512".into(), "0".into()));
    for row in [vp, intel] {
        assert_eq!(col(row, "certified"), "true");
        assert_eq!(col(row, "at_reference"), "true", "{row:?}");
        assert!(col(row, "rel_diff_ref").parse::<f64>().unwrap() < 1e-6);
    }

    // Markdown: the counts beside the poses and edges, and the verdict against f*.
    let res = bin().arg("bench").arg(&files[0]).args(["--runs", "1"]).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    let text = String::from_utf8(res.stdout).unwrap();
    let row = text.lines().find(|l| l.starts_with("| victoriaPark |")).unwrap();
    assert!(row.contains("| 6969 + 151 lm | 6968 + 3640 obs | 466.03049"), "{row}");
    assert!(row.contains("| yes | yes ("), "{row}");

    // A reference in another convention (poses only) does not match.
    let dir = tmpdir("lm-bench");
    let reference = write(&dir, "ref.tsv", "dataset\tn\tm\tf_star\nvictoriaPark\t6969\t6968\t466.030492387\n");
    let res = bin().arg("bench").arg(&files[0]).args(["--runs", "1", "--reference"]).arg(&reference).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    let text = String::from_utf8(res.stdout).unwrap();
    assert!(text.contains("NO (n, m = 7120, 10608; ref 6969, 6968)"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}
