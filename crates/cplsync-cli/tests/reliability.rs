//! Issue 5, part 4: the `cplsync` binary never loses output and never panics, whatever the
//! input: bad files exit 2 with one line on stderr naming the file (and the line), create no
//! output and leave existing outputs untouched; unwritable `-o` / `--report` destinations fail
//! with exit 2 before any solving; `certify` rejects bad graphs and solutions that do not match
//! the graph; two runs write byte-identical files; a non-certified run with
//! `--require-certificate` still writes its outputs (exit 3).

use std::collections::BTreeSet;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_cplsync"))
}

fn bad_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../cplsync/tests/data/bad")
}

fn good(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../cplsync/tests/data/good").join(name)
}

fn dataset(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data").join(name)
}

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cplsync-reliability-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn entries(dir: &Path) -> BTreeSet<String> {
    std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect()
}

/// Every file of the bad-input catalogue (tests/data/bad), sorted.
fn bad_files() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(bad_dir())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| !p.file_name().unwrap().to_string_lossy().starts_with('.'))
        .collect();
    v.sort();
    assert!(v.len() >= 20, "the catalogue has {} files", v.len());
    v
}

fn stderr_of(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Lines of stderr that say something.
fn message_lines(stderr: &str) -> Vec<&str> {
    stderr.lines().filter(|l| !l.trim().is_empty()).collect()
}

/// The expected location of the error in a bad file, from the library (`path:line:` for parse
/// errors, `path:` for whole-graph errors).
fn expected_location(path: &Path) -> String {
    match cplsync::io::read_graph(path) {
        Err(cplsync::Error::Parse { source_name, line, .. }) => format!("{source_name}:{line}:"),
        Err(cplsync::Error::InvalidGraph { source_name, .. }) => format!("{source_name}:"),
        other => panic!("{}: the library does not reject it as bad input: {:?}", path.display(), other.map(|_| ())),
    }
}

/// One error line, naming `name`, no panic, exit 2.
fn assert_clean_input_error(out: &Output, name: &str, what: &str) {
    let stderr = stderr_of(out);
    assert_eq!(out.status.code(), Some(2), "{what}: exit code; stderr:\n{stderr}");
    let lines = message_lines(&stderr);
    assert_eq!(lines.len(), 1, "{what}: expected one line on stderr, got:\n{stderr}");
    assert!(lines[0].contains(name), "{what}: {name:?} not named in {:?}", lines[0]);
    assert!(!stderr.contains("panicked"), "{what}: {stderr}");
    assert!(!stderr.contains("CERTIFIED") && !stderr.contains("NOT certified"), "{what}: solved anyway: {stderr}");
    assert!(out.stdout.is_empty(), "{what}: stdout not empty");
}

// ---------------------------------------------------------------------------------------------
// bad input
// ---------------------------------------------------------------------------------------------

#[test]
fn every_bad_file_exits_2_naming_file_and_line_and_writes_nothing() {
    let dir = tmpdir("bad");
    let mut checked = 0;
    for input in bad_files() {
        let name = input.file_name().unwrap().to_string_lossy().into_owned();
        let location = expected_location(&input);
        // 1. no output exists: none is created (neither -o nor --report).
        let out = dir.join(format!("{name}.out.g2o"));
        let report = dir.join(format!("{name}.report.json"));
        let res = bin().arg("solve").arg(&input).arg("-o").arg(&out).arg("--report").arg(&report).output().unwrap();
        assert_clean_input_error(&res, &input.display().to_string(), &name);
        let stderr = stderr_of(&res);
        assert!(stderr.contains(&location), "{name}: expected {location:?} in {stderr:?}");
        assert!(!out.exists() && !report.exists(), "{name}: an output was created");
        // 2. outputs exist: they are left untouched.
        std::fs::write(&out, "precious output\n").unwrap();
        std::fs::write(&report, "{\"precious\": true}\n").unwrap();
        let res = bin().arg("solve").arg(&input).arg("-o").arg(&out).arg("--report").arg(&report).output().unwrap();
        assert_clean_input_error(&res, &input.display().to_string(), &name);
        assert_eq!(std::fs::read_to_string(&out).unwrap(), "precious output\n", "{name}: -o overwritten");
        assert_eq!(std::fs::read_to_string(&report).unwrap(), "{\"precious\": true}\n", "{name}: --report overwritten");
        std::fs::remove_file(&out).unwrap();
        std::fs::remove_file(&report).unwrap();
        // 3. standard input: the same, naming <stdin>.
        let res = bin()
            .args(["solve", "-", "-o"])
            .arg(&out)
            .stdin(std::fs::File::open(&input).unwrap())
            .output()
            .unwrap();
        assert_clean_input_error(&res, "<stdin>", &format!("{name} on stdin"));
        assert!(!out.exists(), "{name} on stdin: output created");
        checked += 1;
    }
    assert!(entries(&dir).is_empty(), "temporary files left behind: {:?}", entries(&dir));
    println!("bad inputs: {checked} files x (no output, existing outputs, stdin): exit 2, one line, nothing written");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn certify_on_bad_input_exits_2() {
    let dir = tmpdir("certify-bad");
    let report = dir.join("verdict.json");
    let mut checked = 0;
    for bad in bad_files() {
        let name = bad.file_name().unwrap().to_string_lossy().into_owned();
        // As the graph: rejected whatever the solution.
        let res = bin().arg("certify").arg(&bad).arg(good("small.g2o")).arg("--report").arg(&report).output().unwrap();
        assert_clean_input_error(&res, &bad.display().to_string(), &format!("certify graph {name}"));
        assert!(stderr_of(&res).contains(&expected_location(&bad)), "certify graph {name}: {}", stderr_of(&res));
        // As the solution for a good graph: unreadable, or poses that do not match its ids.
        let res = bin().arg("certify").arg(good("small.g2o")).arg(&bad).arg("--report").arg(&report).output().unwrap();
        assert_clean_input_error(&res, &bad.display().to_string(), &format!("certify solution {name}"));
        assert!(!report.exists(), "{name}: report written");
        checked += 2;
    }
    println!("certify: {checked} runs with a bad graph or solution: exit 2, one line, no report");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn certify_rejects_solutions_with_missing_or_extra_ids() {
    let dir = tmpdir("certify-ids");
    let graph = good("small.g2o");
    let solution = dir.join("solution.g2o");
    let res = bin().arg("solve").arg(&graph).arg("-o").arg(&solution).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr_of(&res));
    let text = std::fs::read_to_string(&solution).unwrap();
    // The full solution is certified.
    let res = bin().arg("certify").arg(&graph).arg(&solution).arg("--require-certificate").output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr_of(&res));
    let vertex_lines: Vec<&str> = text.lines().filter(|l| l.starts_with("VERTEX_SE2")).collect();
    assert_eq!(vertex_lines.len(), 4);
    // Each id missing in turn.
    for skip in 0..vertex_lines.len() {
        let id = vertex_lines[skip].split_whitespace().nth(1).unwrap();
        let partial: String = text.lines().filter(|l| *l != vertex_lines[skip]).map(|l| format!("{l}\n")).collect();
        let path = dir.join(format!("missing-{id}.g2o"));
        std::fs::write(&path, partial).unwrap();
        let res = bin().arg("certify").arg(&graph).arg(&path).output().unwrap();
        let what = format!("solution without id {id}");
        assert_clean_input_error(&res, &path.display().to_string(), &what);
        assert!(stderr_of(&res).contains(&format!("no pose for id {id}")), "{what}: {}", stderr_of(&res));
    }
    // An extra id (one the graph does not have), first or last.
    for (k, extra) in ["VERTEX_SE2 4242 0 0 0\n", "VERTEX_SE2 0 1 2 3\n"].iter().enumerate() {
        let with_extra = if k == 0 { format!("{extra}{text}") } else { format!("{text}{extra}") };
        let path = dir.join(format!("extra-{k}.g2o"));
        std::fs::write(&path, with_extra).unwrap();
        let res = bin().arg("certify").arg(&graph).arg(&path).output().unwrap();
        let id = extra.split_whitespace().nth(1).unwrap();
        let what = format!("solution with extra id {id}");
        assert_clean_input_error(&res, &path.display().to_string(), &what);
        assert!(stderr_of(&res).contains(&format!("pose {id} is not a pose of")), "{what}: {}", stderr_of(&res));
    }
    // A pose given twice: a parse error on the second definition.
    let dup = format!("{text}{}\n", vertex_lines[1]);
    let path = dir.join("duplicate.g2o");
    std::fs::write(&path, &dup).unwrap();
    let res = bin().arg("certify").arg(&graph).arg(&path).output().unwrap();
    assert_clean_input_error(&res, &format!("{}:{}:", path.display(), dup.lines().count()), "duplicate pose");
    // A solution with no poses at all.
    let path = dir.join("no-poses.g2o");
    std::fs::write(&path, "# nothing here\n").unwrap();
    let res = bin().arg("certify").arg(&graph).arg(&path).output().unwrap();
    assert_clean_input_error(&res, &path.display().to_string(), "solution without poses");
    let _ = std::fs::remove_dir_all(&dir);
}

// ---------------------------------------------------------------------------------------------
// unwritable destinations
// ---------------------------------------------------------------------------------------------

/// A read-only directory; `None` (with a note) when permission checks are bypassed (root).
fn read_only_dir(parent: &Path) -> (PathBuf, bool) {
    let ro = parent.join("read-only");
    std::fs::create_dir_all(&ro).unwrap();
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o555)).unwrap();
    let probe = ro.join("probe");
    let enforced = std::fs::write(&probe, "x").is_err();
    if !enforced {
        let _ = std::fs::remove_file(&probe);
        println!(
            "note: running with permission checks bypassed (root?): writing into a 0o555 directory succeeds, \
             so the read-only assertions are skipped"
        );
    }
    (ro, enforced)
}

fn restore(ro: &Path) {
    let _ = std::fs::set_permissions(ro, std::fs::Permissions::from_mode(0o755));
}

#[test]
fn unwritable_destinations_fail_with_exit_2_before_solving() {
    let dir = tmpdir("unwritable");
    let input = dataset("intel.g2o");
    let (ro, enforced) = read_only_dir(&dir);
    let missing = dir.join("no").join("such").join("dir");
    for flag in ["-o", "--report"] {
        // A missing directory.
        let target = missing.join("out.file");
        let res = bin().arg("solve").arg(&input).arg(flag).arg(&target).output().unwrap();
        assert_clean_input_error(&res, &target.display().to_string(), &format!("{flag} into a missing directory"));
        assert!(!target.exists());
        // A read-only directory.
        let target = ro.join("out.file");
        let res = bin().arg("solve").arg(&input).arg(flag).arg(&target).output().unwrap();
        if enforced {
            assert_clean_input_error(&res, &target.display().to_string(), &format!("{flag} into a read-only directory"));
            assert!(!target.exists());
        } else {
            println!("note: {flag} into a 0o555 directory as root: exit {:?} (assertion skipped)", res.status.code());
            let _ = std::fs::remove_file(&target);
        }
        // A directory instead of a file.
        let res = bin().arg("solve").arg(&input).arg(flag).arg(&dir).output().unwrap();
        assert_clean_input_error(&res, &dir.display().to_string(), &format!("{flag} naming a directory"));
        // A good -o with a bad --report (and vice versa) writes neither.
        let ok = dir.join("ok.file");
        let other = if flag == "-o" { "--report" } else { "-o" };
        let res = bin().arg("solve").arg(&input).arg(flag).arg(missing.join("x")).arg(other).arg(&ok).output().unwrap();
        assert_eq!(res.status.code(), Some(2), "{}", stderr_of(&res));
        assert!(!ok.exists(), "{other} written although {flag} is unwritable");
    }
    // certify --report likewise.
    let target = missing.join("verdict.json");
    let res = bin().arg("certify").arg(good("small.g2o")).arg(good("small.g2o")).arg("--report").arg(&target).output().unwrap();
    assert_clean_input_error(&res, &target.display().to_string(), "certify --report into a missing directory");
    if enforced {
        let target = ro.join("verdict.json");
        let res = bin().arg("certify").arg(good("small.g2o")).arg(good("small.g2o")).arg("--report").arg(&target).output().unwrap();
        assert_clean_input_error(&res, &target.display().to_string(), "certify --report into a read-only directory");
    }
    restore(&ro);
    // Nothing left behind (no temporary files) besides the read-only directory itself.
    assert_eq!(entries(&dir), BTreeSet::from(["read-only".to_string()]), "leftovers");
    assert!(entries(&ro).is_empty(), "leftovers in the read-only directory: {:?}", entries(&ro));
    let _ = std::fs::remove_dir_all(&dir);
}

// ---------------------------------------------------------------------------------------------
// outputs are never lost, and reproducible
// ---------------------------------------------------------------------------------------------

/// A deterministic 30-pose graph with random-looking rotation measurements: not certified at
/// rank 1 (checked below).
fn hard_graph() -> String {
    let mut s = String::new();
    let mut state: u64 = 0x2545_f491_4f6c_dd1d;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let n = 30;
    for i in 0..n {
        let (dx, dy, dth) = (1.0 + next() - 0.5, next() - 0.5, (2.0 * next() - 1.0) * 3.14);
        s.push_str(&format!("EDGE_SE2 {i} {} {dx} {dy} {dth} 10 0 0 10 0 10\n", (i + 1) % n));
    }
    for _ in 0..20 {
        let (i, j) = ((next() * n as f64) as usize, (next() * n as f64) as usize);
        if i != j {
            let (dx, dy, dth) = (4.0 * next() - 2.0, 4.0 * next() - 2.0, (2.0 * next() - 1.0) * 3.14);
            s.push_str(&format!("EDGE_SE2 {i} {j} {dx} {dy} {dth} 10 0 0 10 0 10\n"));
        }
    }
    s
}

#[test]
fn not_certified_with_require_certificate_still_writes_outputs() {
    let dir = tmpdir("exit3");
    let input = dir.join("hard.g2o");
    std::fs::write(&input, hard_graph()).unwrap();
    let out = dir.join("out.g2o");
    let report = dir.join("report.json");
    std::fs::write(&out, "old\n").unwrap();
    let res = bin()
        .arg("solve")
        .arg(&input)
        .args(["--rank", "1", "--max-rank", "1", "--require-certificate", "-o"])
        .arg(&out)
        .arg("--report")
        .arg(&report)
        .output()
        .unwrap();
    let stderr = stderr_of(&res);
    assert_eq!(res.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("NOT certified") && !stderr.contains("panicked"), "{stderr}");
    let (g, _) = cplsync::io::read_graph(&out).expect("the output was written and is a valid graph");
    assert_eq!(g.n(), 30);
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(json["certified"], false);
    // Without --require-certificate the same run exits 0 and writes the same file.
    let before = std::fs::read(&out).unwrap();
    let res = bin().arg("solve").arg(&input).args(["--rank", "1", "--max-rank", "1", "-o"]).arg(&out).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr_of(&res));
    assert_eq!(std::fs::read(&out).unwrap(), before);
    let _ = std::fs::remove_dir_all(&dir);
}

fn strip_timings(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(map) => {
            for key in ["timings", "optimize_seconds", "verify_seconds", "elapsed"] {
                map.remove(key);
            }
            map.values_mut().for_each(strip_timings);
        }
        serde_json::Value::Array(items) => items.iter_mut().for_each(strip_timings),
        _ => {}
    }
}

#[test]
fn two_solve_runs_write_byte_identical_files() {
    let dir = tmpdir("determinism");
    let inputs = [dataset("MIT.g2o"), dataset("intel.g2o"), good("small_toro.graph")];
    let mut checked = 0;
    for input in &inputs {
        for threads in [None, Some("1"), Some("2")] {
            let mut files = Vec::new();
            let mut reports = Vec::new();
            for run in 0..2 {
                let out = dir.join(format!("out-{run}.g2o"));
                let report = dir.join(format!("report-{run}.json"));
                let mut cmd = bin();
                cmd.arg("solve").arg(input).arg("-o").arg(&out).arg("--report").arg(&report);
                if let Some(t) = threads {
                    cmd.args(["--threads", t]);
                }
                let res = cmd.output().unwrap();
                assert_eq!(res.status.code(), Some(0), "{}: {}", input.display(), stderr_of(&res));
                files.push(std::fs::read(&out).unwrap());
                let mut json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
                strip_timings(&mut json);
                reports.push(json);
            }
            assert!(files[0] == files[1], "{} (threads {threads:?}): two runs wrote different files", input.display());
            assert_eq!(reports[0], reports[1], "{} (threads {threads:?}): reports differ beyond timings", input.display());
            checked += 1;
        }
    }
    println!("determinism: {checked} (input, --threads) pairs, two runs each: byte-identical outputs and reports");
    let _ = std::fs::remove_dir_all(&dir);
}

// ---------------------------------------------------------------------------------------------
// inputs the reader accepts but the solver cannot handle (found by fuzz_reader.rs)
// ---------------------------------------------------------------------------------------------

/// **Fails (bug):** the reader accepts `dy = 1e160` (finite), the solver fails on the overflow
/// of tau |t|^2 with "numerical failure: Q + delta I is not positive definite": exit 1, and the
/// message names neither the file nor the line. Expected: exit 2 with `FILE:1:`. Existing
/// outputs are preserved either way (checked first).
#[test]
fn overflowing_measurement_is_reported_as_bad_input() {
    let dir = tmpdir("overflow");
    let input = dir.join("overflow.g2o");
    std::fs::write(&input, "EDGE_SE2 0 1 1 1e160 0 1 0 0 1 0 1\nEDGE_SE2 1 2 1 0 0 1 0 0 1 0 1\n").unwrap();
    let out = dir.join("out.g2o");
    std::fs::write(&out, "precious\n").unwrap();
    let res = bin().arg("solve").arg(&input).arg("-o").arg(&out).output().unwrap();
    let stderr = stderr_of(&res);
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "precious\n", "output overwritten: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_clean_input_error(&res, &format!("{}:1:", input.display()), "dy = 1e160");
}

/// **Fails (bug, panic):** the input of `fuzz_reader::regression_overflowing_translation_does_not_panic`
/// makes `cplsync solve` panic ("SparseLlt::solve_in_place before a successful factor", exit
/// 101). The existing output is preserved (checked first).
#[test]
fn solver_panic_input_does_not_panic_the_cli() {
    let dir = tmpdir("panic");
    let input = dir.join("panic.graph");
    std::fs::write(
        &input,
        "\
EDGE2 45 52 -2.0334113779140384 -0.05522104227743068 0.3638148878979936 1.4902931841291425 -0.3641008710063297 0.28389740929074003 0.32156408711142537 -0.10123809865371183 0
EDGE2 31 10 -0.825063324157261 1.2242460003618937e227 0.6449483298623162 0.9952581517042962 -0.08842508333969736 0.1557268021033053 1.4551488707840703 -0.8173758399884168 0
EDGE2 38 24 -1.243759912365989 -0.2740288968058174 -0.23927155610781237 7.726732470978328 0 7.726732470978328 0.5857269444976876 0 0
EDGE2 24 31 0.37952222194180013 1.543577976565188 -2.3229329411101345 44.887080847274255 0 44.887080847274255 9.366081314181093 0 0
EDGE2 45 10 0.3347408913192085 0.09365768446894752 -1.5253496446226789 8.368097171134657 -2.0219762239362074 6.197578484238436 23.791526677270245 -7.017388387360286 0
EDGE2 17 52 -1.0695212793076563 -0.5578064553647084 0.8814808600964448 0.7946286952625777 0.23036379692811765 1.0809327440677556 0.05571403127510451 0.10526859723535889 0
EDGE2 17 38 3.2940361700854326 -1.4545608109640205 0.4966097742451256 1.1690479078593552 0 1.1690479078593552 0.869180023759875 0 0
EDGE2 38 3 1.1819054679076424 0.1983949632016952 1.151664722580093 47.02134177825533 0 47.02134177825533 0.31150624019540935 0 0
EDGE2 45 17 -0.696399774341512 0.1860236787554238 -0.5786694845779251 4.772560859157617 0.8341373619279074 3.383824943018972 18.375715050864894 8.705277332311832 0
",
    )
    .unwrap();
    let out = dir.join("out.g2o");
    std::fs::write(&out, "precious\n").unwrap();
    let res = bin().arg("solve").arg(&input).arg("-o").arg(&out).arg("--threads").arg("1").output().unwrap();
    let stderr = stderr_of(&res);
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "precious\n", "output overwritten");
    assert!(!stderr.contains("panicked"), "the CLI panicked (exit {:?}):\n{stderr}", res.status.code());
    assert!(matches!(res.status.code(), Some(1) | Some(2)), "exit {:?}: {stderr}", res.status.code());
    assert_eq!(message_lines(&stderr).len(), 1, "{stderr}");
}
