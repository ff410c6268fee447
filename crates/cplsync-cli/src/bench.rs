//! `cplsync bench`: the paper's Table I for a set of graphs, measured on this machine.
//!
//! Each run is a separate process (`cplsync solve FILE --report ...`), so the figures are whole
//! processes as a user sees them: CPU seconds (user + sys, from `wait4`'s `rusage`, microsecond
//! resolution), peak resident memory, and the phase timings of the solver's own report. Medians
//! over `--runs`. Tables print every time with at least 4 significant digits ([`seconds`]).
//!
//! Graphs with landmarks or priors show their counts beside the poses and edges (markdown:
//! n "6969 + 151 lm", m "6968 + 3640 obs"; tsv/json: the columns `landmarks`, `observations`,
//! `priors`; `n` and `m` stay the poses and the pose-to-pose edges). Each row is compared with
//! the graph's entry in a REFERENCE.tsv (dataset, n, m, f_star; by default the one beside the
//! graph), whose n counts poses and landmarks and m every measurement: the row is "at the
//! reference" when those counts match and the objective is within [`REFERENCE_TOLERANCE`] of f*.

use std::path::{Path, PathBuf};
use std::process::Command;

use cplsync::Error;

/// Largest relative difference |f - f*| / f* of a row "at the reference".
pub const REFERENCE_TOLERANCE: f64 = 1e-6;

/// One graph's row.
#[derive(Debug, serde::Serialize)]
pub struct Row {
    pub dataset: String,
    /// Poses.
    pub n: u64,
    /// Pose-to-pose edges.
    pub m: u64,
    /// Landmarks.
    pub landmarks: u64,
    /// Landmark observations.
    pub observations: u64,
    /// Pose and position priors.
    pub priors: u64,
    pub objective: f64,
    pub certified: bool,
    pub relative_suboptimality_bound: f64,
    pub rank: u64,
    pub iterations: u64,
    pub inner_iterations: u64,
    pub read: f64,
    pub build: f64,
    pub init: f64,
    pub optimize: f64,
    pub verify: f64,
    pub round: f64,
    pub total: f64,
    pub cpu_seconds: f64,
    pub wall_seconds: f64,
    pub total_over_read_build: f64,
    pub peak_rss_mib: f64,
    /// The comparison with the reference optimum (`None`: the dataset has no entry).
    pub reference: Option<ReferenceCheck>,
}

/// A row against its REFERENCE.tsv entry.
#[derive(Debug, serde::Serialize)]
pub struct ReferenceCheck {
    /// The REFERENCE.tsv file.
    pub file: String,
    /// Its n (poses + landmarks) and m (every measurement).
    pub n: u64,
    pub m: u64,
    pub f_star: f64,
    /// |f - f*| / f*.
    pub relative_difference: f64,
    /// The graph's poses + landmarks and measurements are the entry's n and m.
    pub counts_match: bool,
    /// `counts_match` and `relative_difference` at most [`REFERENCE_TOLERANCE`].
    pub agrees: bool,
}

/// One REFERENCE.tsv entry.
#[derive(Clone, Debug)]
struct Reference {
    file: PathBuf,
    n: u64,
    m: u64,
    f_star: f64,
}

/// The entries of a REFERENCE.tsv (tab-separated dataset, n, m, f_star; `#` comments, a
/// `dataset` header and blank lines skipped), by dataset name.
fn read_reference(path: &Path) -> Result<std::collections::HashMap<String, Reference>, Error> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::Io { path: path.to_path_buf(), source: e })?;
    let mut out = std::collections::HashMap::new();
    for (k, line) in text.lines().enumerate() {
        let line = line.trim_end_matches('\r');
        if line.trim().is_empty() || line.starts_with('#') || line.starts_with("dataset\t") {
            continue;
        }
        let bad = |what: &str| Error::InvalidGraph {
            source_name: format!("{}:{}", path.display(), k + 1),
            message: format!("{what} (a reference line is: dataset<TAB>n<TAB>m<TAB>f_star)"),
        };
        let f: Vec<&str> = line.split('\t').collect();
        if f.len() < 4 {
            return Err(bad(&format!("{} fields, expected 4", f.len())));
        }
        let count = |s: &str, name: &str| s.trim().parse::<u64>().map_err(|_| bad(&format!("{name} '{s}' is not a count")));
        let (n, m) = (count(f[1], "n")?, count(f[2], "m")?);
        let f_star = f[3].trim().parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| bad(&format!("f_star '{}' is not a finite number", f[3])))?;
        out.insert(f[0].trim().to_string(), Reference { file: path.to_path_buf(), n, m, f_star });
    }
    Ok(out)
}

/// The dataset name of a graph file: its name without `.gz` and `.g2o` (or `.graph`, `.txt`).
fn dataset_name(file: &Path) -> String {
    let name = file.file_name().map_or_else(|| file.display().to_string(), |s| s.to_string_lossy().into_owned());
    let name = name.strip_suffix(".gz").unwrap_or(&name);
    match name.rsplit_once('.') {
        Some((stem, _)) if !stem.is_empty() => stem.to_string(),
        _ => name.to_string(),
    }
}

/// The reference entries for `files`: from `reference` when given (every file looked up in it),
/// else from the REFERENCE.tsv beside each file, where there is one.
fn references(files: &[PathBuf], reference: Option<&Path>) -> Result<Vec<Option<Reference>>, Error> {
    let mut tables: std::collections::HashMap<PathBuf, std::collections::HashMap<String, Reference>> = Default::default();
    let mut out = Vec::new();
    for file in files {
        let path = match reference {
            Some(p) => p.to_path_buf(),
            None => {
                let beside = file.parent().unwrap_or(Path::new("")).join("REFERENCE.tsv");
                if !beside.is_file() {
                    out.push(None);
                    continue;
                }
                beside
            }
        };
        if !tables.contains_key(&path) {
            let table = read_reference(&path)?;
            tables.insert(path.clone(), table);
        }
        out.push(tables[&path].get(&dataset_name(file)).cloned());
    }
    Ok(out)
}

struct Run {
    report: serde_json::Value,
    cpu: f64,
    wall: f64,
    rss_kib: f64,
}

fn run_once(exe: &Path, file: &Path, report: &Path, extra: &[String]) -> Result<Run, Error> {
    let io_err = |e: std::io::Error| Error::Io { path: exe.to_path_buf(), source: e };
    let start = std::time::Instant::now();
    let child = Command::new(exe)
        .arg("solve")
        .arg(file)
        .arg("--report")
        .arg(report)
        .args(extra)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .map_err(io_err)?;
    let pid = child.id() as libc::pid_t;
    let mut status: libc::c_int = 0;
    // SAFETY: plain FFI call with valid pointers; the child is ours and not yet reaped.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
    let wall = start.elapsed().as_secs_f64();
    if rc != pid {
        return Err(io_err(std::io::Error::last_os_error()));
    }
    let mut stderr = String::new();
    if let Some(mut e) = child.stderr {
        use std::io::Read;
        let _ = e.read_to_string(&mut stderr);
    }
    if !(libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0) {
        return Err(Error::InvalidGraph {
            source_name: file.display().to_string(),
            message: format!("solve failed: {}", stderr.trim()),
        });
    }
    // rusage times are timevals: whole seconds and microseconds.
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    let text = std::fs::read_to_string(report).map_err(|e| Error::Io { path: report.to_path_buf(), source: e })?;
    let report = serde_json::from_str(&text).map_err(|e| Error::Numerical(format!("bad report: {e}")))?;
    Ok(Run { report, cpu: tv(usage.ru_utime) + tv(usage.ru_stime), wall, rss_kib: usage.ru_maxrss as f64 })
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let k = v.len();
    if k % 2 == 1 {
        v[k / 2]
    } else {
        0.5 * (v[k / 2 - 1] + v[k / 2])
    }
}

/// Runs the benchmark: `runs` (at least 1) runs of each file, each row compared with its
/// reference entry (from `reference`, else the REFERENCE.tsv beside the file).
///
/// With `progress`, each finished run is counted on stderr ([`crate::progress::Progress`]: a
/// bar on a terminal, `3/12 runs: ...` lines otherwise).
pub fn bench(files: &[PathBuf], runs: usize, extra: &[String], reference: Option<&Path>, progress: bool) -> Result<Vec<Row>, Error> {
    // A bad reference file fails before any run.
    let refs = references(files, reference)?;
    let exe = std::env::current_exe().map_err(|e| Error::Io { path: "cplsync".into(), source: e })?;
    let dir = std::env::temp_dir().join(format!("cplsync-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| Error::Io { path: dir.clone(), source: e })?;
    let mut rows = Vec::new();
    let bar = progress.then(|| crate::progress::Progress::new(files.len() * runs, "runs"));
    for (file, reference) in files.iter().zip(refs) {
        let report = dir.join("report.json");
        let runs: Vec<Run> = (0..runs)
            .map(|k| {
                let run = run_once(&exe, file, &report, extra)?;
                if let Some(bar) = &bar {
                    bar.finish_one(&format!("{} run {} ({:.2} s)", dataset_name(file), k + 1, run.wall));
                }
                Ok(run)
            })
            .collect::<Result<_, Error>>()?;
        let get = |r: &Run, k: &str| r.report[k].as_f64().unwrap_or(f64::NAN);
        let phase = |k: &str| median(runs.iter().map(|r| r.report["timings"][k].as_f64().unwrap_or(f64::NAN)).collect());
        let last = &runs[runs.len() - 1];
        let (read, build, total) = (phase("read"), phase("build"), phase("total"));
        let count = |k: &str| last.report[k].as_u64().unwrap_or(0);
        let (n, m) = (count("n"), count("m"));
        let (landmarks, observations, priors) = (count("landmarks"), count("observations"), count("priors"));
        let objective = get(last, "objective");
        let reference = reference.map(|r| {
            let relative_difference = (objective - r.f_star).abs() / r.f_star.abs().max(f64::MIN_POSITIVE);
            let counts_match = (n + landmarks, m + observations + priors) == (r.n, r.m);
            ReferenceCheck {
                file: r.file.display().to_string(),
                n: r.n,
                m: r.m,
                f_star: r.f_star,
                relative_difference,
                counts_match,
                agrees: counts_match && relative_difference <= REFERENCE_TOLERANCE,
            }
        });
        rows.push(Row {
            dataset: dataset_name(file),
            n,
            m,
            landmarks,
            observations,
            priors,
            objective,
            certified: runs.iter().all(|r| r.report["certified"].as_bool() == Some(true)),
            relative_suboptimality_bound: get(last, "relative_suboptimality_bound"),
            rank: last.report["rank"].as_u64().unwrap_or(0),
            iterations: last.report["iterations"].as_u64().unwrap_or(0),
            inner_iterations: last.report["inner_iterations"].as_u64().unwrap_or(0),
            read,
            build,
            init: phase("init"),
            optimize: phase("optimize"),
            verify: phase("verify"),
            round: phase("round"),
            total,
            cpu_seconds: median(runs.iter().map(|r| r.cpu).collect()),
            wall_seconds: median(runs.iter().map(|r| r.wall).collect()),
            total_over_read_build: total / (read + build),
            peak_rss_mib: median(runs.iter().map(|r| r.rss_kib / 1024.0).collect()),
            reference,
        });
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(rows)
}

/// `v` seconds with at least 4 significant digits, in plain notation (0.006213, 0.1394, 46.10):
/// whole-process CPU times of small graphs are a few milliseconds, measured to the microsecond.
pub fn seconds(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let decimals = (3 - v.abs().log10().floor() as i32).max(0) as usize;
    format!("{v:.decimals$}")
}

/// The markdown n and m of a row: the poses and edges, with the landmarks ("+ 151 lm"), the
/// observations ("+ 3640 obs") and the priors ("+ 2 priors") where there are any.
fn counts_md(r: &Row) -> (String, String) {
    let mut n = r.n.to_string();
    let mut m = r.m.to_string();
    if r.landmarks > 0 || r.observations > 0 {
        n += &format!(" + {} lm", r.landmarks);
        m += &format!(" + {} obs", r.observations);
    }
    if r.priors > 0 {
        m += &format!(" + {} prior{}", r.priors, if r.priors == 1 { "" } else { "s" });
    }
    (n, m)
}

/// The markdown verdict against the reference: "yes (3.1e-11)" (the relative difference from
/// f*), "NO (2.0e-3)", "NO (n, m = 7120, 10608; ref 7000, 10000)", or "-" without an entry.
fn reference_md(r: &Row) -> String {
    match &r.reference {
        None => "-".into(),
        Some(c) if !c.counts_match => {
            format!("NO (n, m = {}, {}; ref {}, {})", r.n + r.landmarks, r.m + r.observations + r.priors, c.n, c.m)
        }
        Some(c) => format!("{} ({:.1e})", if c.agrees { "yes" } else { "NO" }, c.relative_difference),
    }
}

/// Formats the rows.
pub fn format(rows: &[Row], format: &str) -> String {
    let mut s = String::new();
    match format {
        "json" => s = serde_json::to_string_pretty(rows).unwrap_or_default() + "\n",
        "tsv" => {
            s.push_str("dataset\tn\tm\tlandmarks\tobservations\tpriors\tf\tcertified\tf_ref\trel_diff_ref\tat_reference\trel_bound\trank\titerations\ttcg\tread\tbuild\tinit\toptimize\tverify\tround\ttotal\tcpu\twall\ttotal_over_read_build\tpeak_rss_mib\n");
            for r in rows {
                let times = [r.read, r.build, r.init, r.optimize, r.verify, r.round, r.total, r.cpu_seconds, r.wall_seconds];
                let reference = match &r.reference {
                    Some(c) => format!("{:.10}\t{:.2e}\t{}", c.f_star, c.relative_difference, c.agrees),
                    None => "NA\tNA\tNA".into(),
                };
                s.push_str(&format!(
                    "{}\t{}\t{}\t{}\t{}\t{}\t{:.10}\t{}\t{reference}\t{:.2e}\t{}\t{}\t{}\t{}\t{:.2}\t{:.1}\n",
                    r.dataset, r.n, r.m, r.landmarks, r.observations, r.priors, r.objective, r.certified,
                    r.relative_suboptimality_bound, r.rank, r.iterations, r.inner_iterations, times.map(seconds).join("\t"),
                    r.total_over_read_build, r.peak_rss_mib
                ));
            }
        }
        _ => {
            s.push_str("| dataset | n | m | f* | certified | at reference (rel. diff.) | rel. bound | rank | iter (tCG) | read | build | init | optimize | verify | round | total | CPU s (process) | total/(read+build) | peak MiB |\n");
            s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
            for r in rows {
                let times = [r.read, r.build, r.init, r.optimize, r.verify, r.round, r.total, r.cpu_seconds];
                let (n, m) = counts_md(r);
                s.push_str(&format!(
                    "| {} | {n} | {m} | {:.10} | {} | {} | {:.1e} | {} | {} ({}) | {} | {:.1} | {:.1} |\n",
                    r.dataset, r.objective, if r.certified { "yes" } else { "NO" }, reference_md(r),
                    r.relative_suboptimality_bound, r.rank, r.iterations, r.inner_iterations, times.map(seconds).join(" | "),
                    r.total_over_read_build, r.peak_rss_mib
                ));
            }
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dataset_names_drop_the_extensions() {
        assert_eq!(dataset_name(Path::new("data/victoriaPark.g2o")), "victoriaPark");
        assert_eq!(dataset_name(Path::new("x/city10000.g2o.gz")), "city10000");
        assert_eq!(dataset_name(Path::new("intel")), "intel");
    }

    #[test]
    fn the_bundled_reference_reads_in_its_convention() {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/REFERENCE.tsv");
        let refs = read_reference(&path).unwrap();
        let vp = &refs["victoriaPark"];
        assert_eq!((vp.n, vp.m), (6969 + 151, 6968 + 3640));
        assert_eq!(vp.f_star, 466.030492387);
        assert_eq!((refs["intel"].n, refs["intel"].m), (1728, 2512));
    }

    #[test]
    fn markdown_counts_show_landmarks_observations_and_priors() {
        let row = |landmarks, observations, priors| Row {
            dataset: "g".into(),
            n: 10,
            m: 9,
            landmarks,
            observations,
            priors,
            objective: 1.0,
            certified: true,
            relative_suboptimality_bound: 0.0,
            rank: 1,
            iterations: 1,
            inner_iterations: 1,
            read: 0.0,
            build: 0.0,
            init: 0.0,
            optimize: 0.0,
            verify: 0.0,
            round: 0.0,
            total: 0.0,
            cpu_seconds: 0.0,
            wall_seconds: 0.0,
            total_over_read_build: 0.0,
            peak_rss_mib: 0.0,
            reference: None,
        };
        assert_eq!(counts_md(&row(0, 0, 0)), ("10".into(), "9".into()));
        assert_eq!(counts_md(&row(3, 7, 0)), ("10 + 3 lm".into(), "9 + 7 obs".into()));
        assert_eq!(counts_md(&row(0, 0, 1)), ("10".into(), "9 + 1 prior".into()));
        assert_eq!(reference_md(&row(0, 0, 0)), "-");
        let mut r = row(3, 7, 0);
        let check = |n, m, rel: f64| ReferenceCheck {
            file: "R".into(),
            n,
            m,
            f_star: 1.0,
            relative_difference: rel,
            counts_match: (n, m) == (13, 16),
            agrees: (n, m) == (13, 16) && rel <= REFERENCE_TOLERANCE,
        };
        r.reference = Some(check(13, 16, 2e-12));
        assert_eq!(reference_md(&r), "yes (2.0e-12)");
        r.reference = Some(check(13, 16, 1e-3));
        assert_eq!(reference_md(&r), "NO (1.0e-3)");
        r.reference = Some(check(10, 9, 0.0));
        assert_eq!(reference_md(&r), "NO (n, m = 13, 16; ref 10, 9)");
    }

    #[test]
    fn seconds_have_at_least_four_significant_digits() {
        assert_eq!(seconds(0.0062134), "0.006213");
        assert_eq!(seconds(0.13941), "0.1394");
        assert_eq!(seconds(46.1), "46.10");
        assert_eq!(seconds(12345.6), "12346");
        assert_eq!(seconds(0.0), "0");
    }
}
