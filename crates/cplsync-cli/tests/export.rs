//! `cplsync export` and `solve --trajectory`: TUM / KITTI / CSV from a solution, and bad input
//! (exit 2, no output file).

mod common;

use std::fs;

use common::{data, run, stderr, tmpdir};

fn numbers(line: &str) -> Vec<f64> {
    line.split_whitespace().map(|s| s.parse().unwrap()).collect()
}

#[test]
fn solve_then_export_intel() {
    let dir = tmpdir("export-intel");
    let solution = dir.join("X.g2o");
    let out = run(&[&"solve", &data("intel.g2o"), &"-o", &solution]);
    assert!(out.status.success(), "{}", stderr(&out));

    let tum = dir.join("X.tum");
    let out = run(&[&"export", &solution, &"-o", &tum, &"--format", &"tum"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = fs::read_to_string(&tum).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 1728);
    // Increasing ids as times, z = qx = qy = 0, unit quaternions.
    for (k, line) in lines.iter().enumerate() {
        let f = numbers(line);
        assert_eq!(f.len(), 8, "{line}");
        assert_eq!(f[0], k as f64, "{line}");
        assert_eq!(&f[3..6], &[0.0, 0.0, 0.0], "{line}");
        assert!((f[6] * f[6] + f[7] * f[7] - 1.0).abs() < 1e-15, "{line}");
    }

    // The same poses through solve --trajectory, with timestamps.
    let stamps = dir.join("t.tsv");
    let table: String = (0..1728).map(|id| format!("{id} {}\n", 1000.0 + 0.25 * id as f64)).collect();
    fs::write(&stamps, format!("# id time\n{table}")).unwrap();
    let direct = dir.join("S.tum");
    let out = run(&[&"solve", &data("intel.g2o"), &"--trajectory", &direct, &"--format", &"tum", &"--timestamps", &stamps]);
    assert!(out.status.success(), "{}", stderr(&out));
    let exported = dir.join("E.tum");
    let out = run(&[&"export", &solution, &"-o", &exported, &"--format", &"tum", &"--timestamps", &stamps]);
    assert!(out.status.success(), "{}", stderr(&out));
    let direct = fs::read_to_string(&direct).unwrap();
    assert_eq!(direct, fs::read_to_string(&exported).unwrap());
    assert!(direct.starts_with("1000 0 0 0 0 0 0 1\n1000.25 "), "{}", &direct[..80]);

    for (format, lines, first) in [("kitti", 1728, "1 0 0 0 0 1 0 0 0 0 1 0"), ("csv", 1729, "id,timestamp,x,y,theta")] {
        let path = dir.join(format!("X.{format}"));
        let out = run(&[&"export", &solution, &"-o", &path, &"--format", &format]);
        assert!(out.status.success(), "{format}: {}", stderr(&out));
        let text = fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().count(), lines, "{format}");
        assert_eq!(text.lines().next(), Some(first), "{format}");
    }
    let _ = fs::remove_dir_all(&dir);
}

#[test]
fn bad_input_exits_2_without_output() {
    let dir = tmpdir("export-bad");
    let solution = dir.join("sol.g2o");
    fs::write(&solution, "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0.5\nVERTEX_SE2 2 2 0 1\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n").unwrap();
    let no_vertices = dir.join("edges.g2o");
    fs::write(&no_vertices, "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n").unwrap();
    let missing = dir.join("missing.tsv");
    fs::write(&missing, "0 0.0\n2 0.2\n7 0.7\n").unwrap();
    let malformed = dir.join("malformed.tsv");
    fs::write(&malformed, "0 0.0\n# c\n1 0.1 extra\n2 0.2\n").unwrap();
    let duplicate = dir.join("duplicate.tsv");
    fs::write(&duplicate, "0 0.0\n1 0.1\n2 0.2\n1 0.3\n").unwrap();
    let good = dir.join("good.tsv");
    fs::write(&good, "0 0.0\n1 0.1\n2 0.2\n").unwrap();
    let output = dir.join("out.txt");
    let s = |p: &std::path::Path| p.display().to_string();
    let cases: Vec<(Vec<String>, String)> = vec![
        (vec![s(&solution), "--format".into(), "euroc".into()], "invalid value 'euroc'".into()),
        (vec![s(&solution), "--format".into(), "tum".into(), "--timestamps".into(), s(&missing)], format!("{}: no timestamp for pose 1", s(&missing))),
        (vec![s(&solution), "--format".into(), "csv".into(), "--timestamps".into(), s(&malformed)], format!("{}:3: expected 2 fields", s(&malformed))),
        (vec![s(&solution), "--format".into(), "tum".into(), "--timestamps".into(), s(&duplicate)], format!("{}:4: duplicate timestamp: pose 1", s(&duplicate))),
        (vec![s(&solution), "--format".into(), "kitti".into(), "--timestamps".into(), s(&good)], "KITTI format has no time column".into()),
        (vec![s(&no_vertices), "--format".into(), "tum".into()], "contains no poses".into()),
        (vec![s(&dir.join("absent.g2o")), "--format".into(), "tum".into()], "absent.g2o".into()),
    ];
    for (args, message) in cases {
        let mut all: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![&"export", &"-o", &output];
        all.extend(args.iter().map(|a| a as &dyn AsRef<std::ffi::OsStr>));
        let out = run(&all);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(&message), "{args:?}: {err}");
        assert!(!output.exists(), "{args:?}: the output was written");
    }
    // The leftover-free check: only the inputs remain in the directory.
    let mut names: Vec<String> = fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    assert_eq!(names, ["duplicate.tsv", "edges.g2o", "good.tsv", "malformed.tsv", "missing.tsv", "sol.g2o"]);
    // An existing output is left untouched by a failing export.
    fs::write(&output, "keep").unwrap();
    let out = run(&[&"export", &solution, &"-o", &output, &"--format", &"tum", &"--timestamps", &missing]);
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(fs::read_to_string(&output).unwrap(), "keep");
    // The output cannot replace the solution.
    let out = run(&[&"export", &solution, &"-o", &solution, &"--format", &"tum"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(fs::read_to_string(&solution).unwrap().starts_with("VERTEX_SE2 0"));
    // And the good case works, in increasing id order.
    let out = run(&[&"export", &solution, &"-o", &output, &"--format", &"csv", &"--timestamps", &good]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(fs::read_to_string(&output).unwrap(), "id,timestamp,x,y,theta\n0,0,0,0,0\n1,0.1,1,0,0.5\n2,0.2,2,0,1\n");
    let _ = fs::remove_dir_all(&dir);
}

#[test]
fn solve_trajectory_bad_timestamps_fail_before_solving() {
    let dir = tmpdir("export-solve-bad");
    let stamps = dir.join("t.tsv");
    fs::write(&stamps, "0 1\n").unwrap();
    let trajectory = dir.join("S.tum");
    let g2o = dir.join("S.g2o");
    let out = run(&[&"solve", &data("intel.g2o"), &"-o", &g2o, &"--trajectory", &trajectory, &"--format", &"tum", &"--timestamps", &stamps]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("no timestamp for pose 1"), "{err}");
    assert!(!trajectory.exists() && !g2o.exists());
    // --trajectory needs --format.
    let out = run(&[&"solve", &data("intel.g2o"), &"--trajectory", &trajectory]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(!trajectory.exists());
    let _ = fs::remove_dir_all(&dir);
}
