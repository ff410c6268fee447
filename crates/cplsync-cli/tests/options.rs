//! Issue 12, items 3, 6, 9-13 as a user meets them on the command line: `--threads` beyond the
//! cores, `--time-limit`, errors that name the flag, streamed `-v` lines, FIX lines and
//! isolated poses, tiny information matrices, gzip input, `bench --runs 0` and its CPU digits,
//! oversized simulations.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_cplsync"))
}

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data").join(name)
}

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cplsync-options-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// Three poses in a triangle.
const TRIANGLE: &str = "\
EDGE_SE2 0 1 1 0 1.57 100 0 0 100 0 1000
EDGE_SE2 1 2 1 0 1.57 100 0 0 100 0 1000
EDGE_SE2 2 0 1.41 -1.41 -3.1 100 0 0 100 0 1000
";

#[test]
fn threads_beyond_the_cores_are_clamped_with_a_warning() {
    let dir = tmpdir("threads");
    let graph = write(&dir, "triangle.g2o", TRIANGLE);
    let report = dir.join("report.json");
    let clock = Instant::now();
    let res = bin().arg("solve").arg(&graph).args(["--threads", "100000", "--report"]).arg(&report).output().unwrap();
    let elapsed = clock.elapsed();
    let err = stderr(&res);
    assert_eq!(res.status.code(), Some(0), "{err}");
    let cores = std::thread::available_parallelism().unwrap().get();
    let plural = if cores == 1 { "" } else { "s" };
    let warning = format!("cplsync: warning: --threads 100000: this machine has {cores} core{plural}; using {cores}");
    assert!(err.contains(&warning), "{err}");
    assert!(elapsed < Duration::from_secs(10), "took {elapsed:?}");
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(json["threads"], cores);
    // No warning within the cores.
    let res = bin().arg("solve").arg(&graph).args(["--threads", "1"]).output().unwrap();
    assert!(!stderr(&res).contains("warning"), "{}", stderr(&res));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn out_of_range_options_are_named_by_their_flags() {
    let cases: &[(&[&str], &str)] = &[
        (&["--tolerance", "-1"], "--tolerance must be finite and positive (got -1)"),
        (&["--tolerance=-1"], "--tolerance must be finite and positive (got -1)"),
        (&["--tolerance", "0"], "--tolerance must be finite and positive (got 0)"),
        (&["--tolerance", "inf"], "--tolerance must be finite and positive (got inf)"),
        (&["--gradient-tolerance", "nan"], "--gradient-tolerance must be finite and positive (got NaN)"),
        (&["--gradient-tolerance", "-1e-3"], "--gradient-tolerance must be finite and positive (got -0.001)"),
        (&["--rank", "0"], "--rank must be at least 1 (got 0)"),
        (&["--rank", "3", "--max-rank", "2"], "--max-rank must be at least --rank (got --max-rank 2 with --rank 3)"),
        (&["--threads", "0"], "--threads must be at least 1 (got 0)"),
        (&["--time-limit", "-1"], "--time-limit must be a finite, non-negative number of seconds (got -1)"),
        (&["--time-limit", "nan"], "--time-limit must be a finite, non-negative number of seconds (got NaN)"),
        // Negative numbers reach the range check; for integers clap names the flag.
        (&["--rank", "-1"], "invalid value '-1' for '--rank <RANK>'"),
    ];
    for (args, message) in cases {
        let res = bin().arg("solve").arg(data("MIT.g2o")).args(*args).output().unwrap();
        let err = stderr(&res);
        assert_eq!(res.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(message), "{args:?}: expected {message:?} in {err:?}");
        for field in ["eta_relative", "initial_rank", "gradient_tolerance", "time_limit", "max_rank"] {
            assert!(!err.contains(field), "{args:?}: names the library field {field}: {err}");
        }
    }
}

#[test]
fn time_limit_returns_the_best_poses_so_far_uncertified() {
    let dir = tmpdir("time-limit");
    let (out, report) = (dir.join("out.g2o"), dir.join("report.json"));
    let run = |extra: &[&str]| {
        bin().arg("solve").arg(data("M3500.g2o")).args(["--time-limit", "0", "-o"]).arg(&out).arg("--report").arg(&report).args(extra).output().unwrap()
    };
    let res = run(&[]);
    let err = stderr(&res);
    assert_eq!(res.status.code(), Some(0), "{err}");
    assert!(err.contains("NOT certified: stopped by the time limit"), "{err}");
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(json["halted"], "time_limit");
    assert_eq!(json["certified"], false);
    let (g, _) = cplsync::io::read_graph(&out).unwrap();
    assert_eq!(g.n(), 3500);
    std::fs::remove_file(&out).unwrap();
    // With --require-certificate: the outputs are still written, exit 3.
    let res = run(&["--require-certificate"]);
    assert_eq!(res.status.code(), Some(3), "{}", stderr(&res));
    assert!(out.exists());
    // A generous limit changes nothing.
    let res = bin().arg("solve").arg(data("MIT.g2o")).args(["--time-limit", "600", "--require-certificate"]).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    let _ = std::fs::remove_dir_all(&dir);
}

/// The iteration numbers of the `-v` lines, per level: `(rank of the level line, [k, ...])`,
/// checking that every level's iteration lines come before its level line.
fn verbose_levels(stderr: &str) -> Vec<(usize, Vec<usize>)> {
    let mut levels = Vec::new();
    let mut pending = Vec::new();
    for line in stderr.lines() {
        if let Some(rest) = line.strip_prefix("    it ") {
            pending.push(rest.split(':').next().unwrap().trim().parse::<usize>().unwrap());
        } else if let Some(rest) = line.strip_prefix("rank ") {
            let rank = rest.split(':').next().unwrap().parse().unwrap();
            levels.push((rank, std::mem::take(&mut pending)));
        }
    }
    assert!(pending.is_empty(), "iteration lines after the last level line: {pending:?}");
    levels
}

#[test]
fn verbose_lines_appear_once_in_order_and_match_the_report() {
    // A 30-pose graph with random rotations: several staircase levels.
    let mut text = String::new();
    let mut state: u64 = 0x2545_f491_4f6c_dd1d;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    for i in 0..30 {
        let (dx, dy, dth) = (0.5 + next(), next() - 0.5, (2.0 * next() - 1.0) * std::f64::consts::PI);
        text.push_str(&format!("EDGE_SE2 {i} {} {dx} {dy} {dth} 10 0 0 10 0 10\n", (i + 1) % 30));
    }
    for _ in 0..20 {
        let (i, j) = ((next() * 30.0) as usize, (next() * 30.0) as usize);
        if i != j {
            text.push_str(&format!("EDGE_SE2 {i} {j} {} {} {} 10 0 0 10 0 10\n", 4.0 * next() - 2.0, 4.0 * next() - 2.0, (2.0 * next() - 1.0) * std::f64::consts::PI));
        }
    }
    let dir = tmpdir("verbose");
    let graph = write(&dir, "hard.g2o", &text);
    let report = dir.join("report.json");
    let res = bin().arg("solve").arg(&graph).arg("-v").arg("--report").arg(&report).output().unwrap();
    let err = stderr(&res);
    assert_eq!(res.status.code(), Some(0), "{err}");
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let reported: Vec<(usize, usize)> = json["levels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| (l["rank"].as_u64().unwrap() as usize, l["trace"].as_array().unwrap().len()))
        .collect();
    assert!(reported.len() >= 2, "expected several levels: {reported:?}");
    let levels = verbose_levels(&err);
    assert_eq!(levels.iter().map(|(r, its)| (*r, its.len())).collect::<Vec<_>>(), reported, "{err}");
    for (rank, its) in &levels {
        assert_eq!(*its, (1..=its.len()).collect::<Vec<_>>(), "rank {rank}: iterations out of order");
    }
    // The summary follows the streamed lines, once.
    assert_eq!(err.matches(" (g2o format): n = 30").count(), 1, "{err}");
    assert!(err.rfind("\nrank ").unwrap() < err.find(" (g2o format)").unwrap(), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A simulated City of 60 000 poses (nested dissection; a solve of a few seconds), kept in
/// cargo's test directory and written only if missing (written atomically, it is complete if it
/// exists).
fn city60k() -> &'static Path {
    static PATH: OnceLock<PathBuf> = OnceLock::new();
    PATH.get_or_init(|| {
        let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join("city60k-seed0.g2o");
        if !path.exists() {
            let res = bin().args(["simulate", "city", "--poses", "60000", "--grid", "110", "-o"]).arg(&path).output().unwrap();
            assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
        }
        path
    })
}

#[test]
fn verbose_lines_stream_while_the_solve_runs() {
    let mut child = bin().arg("solve").arg(city60k()).arg("-v").stderr(Stdio::piped()).spawn().unwrap();
    let mut first_iteration = None;
    let mut lines = Vec::new();
    for line in BufReader::new(child.stderr.take().unwrap()).lines() {
        let line = line.unwrap();
        if first_iteration.is_none() && line.starts_with("    it ") {
            // Streamed: the process is still working (verification, rounding, summary).
            first_iteration = Some((Instant::now(), child.try_wait().unwrap()));
        }
        lines.push(line);
    }
    let status = child.wait().unwrap();
    let ended = Instant::now();
    assert!(status.success(), "{status:?}\n{}", lines.join("\n"));
    let (at, exited) = first_iteration.expect("no iteration line");
    assert!(exited.is_none(), "the first iteration line arrived after the process ended");
    // Printed at the end, the lines would arrive within a few milliseconds of the exit; the
    // verification of 60 000 poses alone takes longer than this.
    let lead = ended - at;
    assert!(lead > Duration::from_millis(100), "the first iteration line came only {lead:?} before the end");
    let levels = verbose_levels(&lines.join("\n"));
    assert!(!levels.is_empty() && levels.iter().all(|(_, its)| !its.is_empty()), "{levels:?}");
}

#[test]
fn fix_lines_and_isolated_poses_are_reported_with_their_lines() {
    let dir = tmpdir("fix");
    let edges = "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 1 2 1 0 0 1 0 0 1 0 1\n";
    let cases = [
        ("two-fixes.g2o", format!("FIX 0\n{edges}FIX 2\n"), ":4: only one fixed pose (the gauge anchor) is supported: line 1 fixes pose 0, line 4 fixes pose 2"),
        ("no-such.g2o", format!("{edges}FIX 42\n"), ":3: FIX 42: no such pose"),
        ("isolated.g2o", format!("VERTEX_SE2 7 0 0 0\n{edges}"), ": pose 7 (line 1) has no measurements: it is isolated"),
        ("apart.g2o", format!("{edges}EDGE_SE2 17 18 1 0 0 1 0 0 1 0 1\n"), ": the graph is disconnected: pose 0 and pose 17 are not connected by any chain of measurements"),
    ];
    for (name, text, message) in cases {
        let path = write(&dir, name, &text);
        let out = dir.join(format!("{name}.out"));
        let res = bin().arg("solve").arg(&path).arg("-o").arg(&out).output().unwrap();
        let err = stderr(&res);
        assert_eq!(res.status.code(), Some(2), "{name}: {err}");
        let want = format!("cplsync: error: {}{message}", path.display());
        assert!(err.contains(&want), "{name}: expected {want:?} in {err:?}");
        assert!(!out.exists(), "{name}: output written");
    }
    // The same FIX twice is fine.
    let path = write(&dir, "same-fix.g2o", &format!("FIX 1\n{edges}FIX 1\n"));
    let res = bin().arg("solve").arg(&path).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn information_of_1e_minus_108_is_accepted_and_certified() {
    let dir = tmpdir("tiny");
    let tiny = TRIANGLE.replace("100 0 0 100 0 1000", "1e-108 0 0 1e-108 0 1e-108");
    let path = write(&dir, "tiny.g2o", &tiny);
    let res = bin().arg("solve").arg(&path).arg("--require-certificate").output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    // A not positive definite matrix at that scale is still rejected.
    let bad = TRIANGLE.replacen("100 0 0 100 0 1000", "1e-108 2e-108 0 1e-108 0 1e-108", 1);
    let path = write(&dir, "bad.g2o", &bad);
    let res = bin().arg("solve").arg(&path).output().unwrap();
    assert_eq!(res.status.code(), Some(2), "{}", stderr(&res));
    assert!(stderr(&res).contains(":1: information matrix is not positive definite"), "{}", stderr(&res));
    let _ = std::fs::remove_dir_all(&dir);
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut encoder = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    encoder.write_all(bytes).unwrap();
    encoder.finish().unwrap()
}

#[test]
fn gzip_compressed_input_is_read_from_files_and_standard_input() {
    let dir = tmpdir("gzip");
    let plain = std::fs::read(data("MIT.g2o")).unwrap();
    let compressed = write_bytes(&dir, "MIT.g2o.gz", &gzip(&plain));
    let reference = dir.join("reference.json");
    let res = bin().arg("solve").arg(data("MIT.g2o")).arg("--report").arg(&reference).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    let objective = |path: &Path| -> f64 {
        let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        json["objective"].as_f64().unwrap()
    };
    // A .gz file.
    let report = dir.join("file.json");
    let res = bin().arg("solve").arg(&compressed).arg("--report").arg(&report).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    assert_eq!(objective(&report), objective(&reference));
    // gzip data on standard input.
    let report = dir.join("stdin.json");
    let res = bin()
        .args(["solve", "-", "--report"])
        .arg(&report)
        .stdin(std::fs::File::open(&compressed).unwrap())
        .output()
        .unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    assert_eq!(objective(&report), objective(&reference));
    // Corrupt gzip data: exit 2 naming the file.
    let mut corrupt = gzip(&plain);
    corrupt.truncate(corrupt.len() / 3);
    let path = write_bytes(&dir, "corrupt.g2o.gz", &corrupt);
    let res = bin().arg("solve").arg(&path).output().unwrap();
    assert_eq!(res.status.code(), Some(2), "{}", stderr(&res));
    assert!(stderr(&res).contains(&format!("{}:", path.display())) && stderr(&res).contains("gzip-compressed input is corrupt"), "{}", stderr(&res));
    let _ = std::fs::remove_dir_all(&dir);
}

fn write_bytes(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

#[test]
fn bench_rejects_zero_runs_and_prints_cpu_seconds_to_four_significant_digits() {
    let res = bin().args(["bench", "--runs", "0"]).output().unwrap();
    assert_eq!(res.status.code(), Some(2), "{}", stderr(&res));
    assert!(stderr(&res).contains("invalid value '0' for '--runs <RUNS>': the benchmark needs at least 1 run"), "{}", stderr(&res));
    let dir = tmpdir("bench");
    let graph = write(&dir, "triangle.g2o", TRIANGLE);
    let res = bin().arg("bench").arg(&graph).args(["--runs", "1", "--format", "tsv"]).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    let text = String::from_utf8(res.stdout).unwrap();
    let mut rows = text.lines().map(|l| l.split('\t').collect::<Vec<_>>());
    let header = rows.next().unwrap();
    let row = rows.next().unwrap();
    for column in ["cpu", "wall", "total", "read", "build"] {
        let value = row[header.iter().position(|h| *h == column).unwrap()];
        // Significant digits: the digits after the leading zeros.
        let digits: String = value.chars().filter(char::is_ascii_digit).skip_while(|&c| c == '0').collect();
        assert!(digits.len() >= 4, "{column} = {value}: fewer than 4 significant digits");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn oversized_simulations_are_rejected_up_front_and_huge_grids_are_cheap() {
    let dir = tmpdir("simulate");
    let out = dir.join("c.g2o");
    let res = bin().args(["simulate", "city", "--poses", "1000000000000", "-o"]).arg(&out).output().unwrap();
    let err = stderr(&res);
    assert_eq!(res.status.code(), Some(2), "{err}");
    assert!(err.contains("invalid option: poses must be between 2 and 100000000 (got 1000000000000)"), "{err}");
    assert!(!err.contains("panicked") && !out.exists());
    // The grid of issue 12 (a dense table of its nodes: 240 GB) now takes no memory.
    let clock = Instant::now();
    let res = bin().args(["simulate", "city", "--poses", "100", "--grid", "100000", "-o"]).arg(&out).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    assert!(clock.elapsed() < Duration::from_secs(10));
    let (g, _) = cplsync::io::read_graph(&out).unwrap();
    assert_eq!(g.n(), 100);
    let _ = std::fs::remove_dir_all(&dir);
}
