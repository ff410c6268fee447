//! `cplsync bench`: the paper's Table I for a set of graphs, measured on this machine.
//!
//! Each run is a separate process (`cplsync solve FILE --report ...`), so the figures are whole
//! processes as a user sees them: CPU seconds (user + sys, from `wait4`'s `rusage`, microsecond
//! resolution), peak resident memory, and the phase timings of the solver's own report. Medians
//! over `--runs`. Tables print every time with at least 4 significant digits ([`seconds`]).

use std::path::{Path, PathBuf};
use std::process::Command;

use cplsync::Error;

/// One graph's row.
#[derive(Debug, serde::Serialize)]
pub struct Row {
    pub dataset: String,
    pub n: u64,
    pub m: u64,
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

/// Runs the benchmark: `runs` (at least 1) runs of each file.
pub fn bench(files: &[PathBuf], runs: usize, extra: &[String]) -> Result<Vec<Row>, Error> {
    let exe = std::env::current_exe().map_err(|e| Error::Io { path: "cplsync".into(), source: e })?;
    let dir = std::env::temp_dir().join(format!("cplsync-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| Error::Io { path: dir.clone(), source: e })?;
    let mut rows = Vec::new();
    for file in files {
        let report = dir.join("report.json");
        let runs: Vec<Run> = (0..runs).map(|_| run_once(&exe, file, &report, extra)).collect::<Result<_, _>>()?;
        let get = |r: &Run, k: &str| r.report[k].as_f64().unwrap_or(f64::NAN);
        let phase = |k: &str| median(runs.iter().map(|r| r.report["timings"][k].as_f64().unwrap_or(f64::NAN)).collect());
        let last = &runs[runs.len() - 1];
        let (read, build, total) = (phase("read"), phase("build"), phase("total"));
        rows.push(Row {
            dataset: file.file_stem().map_or_else(|| file.display().to_string(), |s| s.to_string_lossy().into_owned()),
            n: last.report["n"].as_u64().unwrap_or(0),
            m: last.report["m"].as_u64().unwrap_or(0),
            objective: get(last, "objective"),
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

/// Formats the rows.
pub fn format(rows: &[Row], format: &str) -> String {
    let mut s = String::new();
    match format {
        "json" => s = serde_json::to_string_pretty(rows).unwrap_or_default() + "\n",
        "tsv" => {
            s.push_str("dataset\tn\tm\tf\tcertified\trel_bound\trank\titerations\ttcg\tread\tbuild\tinit\toptimize\tverify\tround\ttotal\tcpu\twall\ttotal_over_read_build\tpeak_rss_mib\n");
            for r in rows {
                let times = [r.read, r.build, r.init, r.optimize, r.verify, r.round, r.total, r.cpu_seconds, r.wall_seconds];
                s.push_str(&format!(
                    "{}\t{}\t{}\t{:.10}\t{}\t{:.2e}\t{}\t{}\t{}\t{}\t{:.2}\t{:.1}\n",
                    r.dataset, r.n, r.m, r.objective, r.certified, r.relative_suboptimality_bound, r.rank, r.iterations,
                    r.inner_iterations, times.map(seconds).join("\t"), r.total_over_read_build, r.peak_rss_mib
                ));
            }
        }
        _ => {
            s.push_str("| dataset | n | m | f* | certified | rel. bound | rank | iter (tCG) | read | build | init | optimize | verify | round | total | CPU s (process) | total/(read+build) | peak MiB |\n");
            s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
            for r in rows {
                let times = [r.read, r.build, r.init, r.optimize, r.verify, r.round, r.total, r.cpu_seconds];
                s.push_str(&format!(
                    "| {} | {} | {} | {:.10} | {} | {:.1e} | {} | {} ({}) | {} | {:.1} | {:.1} |\n",
                    r.dataset, r.n, r.m, r.objective, if r.certified { "yes" } else { "NO" }, r.relative_suboptimality_bound,
                    r.rank, r.iterations, r.inner_iterations, times.map(seconds).join(" | "), r.total_over_read_build,
                    r.peak_rss_mib
                ));
            }
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::seconds;

    #[test]
    fn seconds_have_at_least_four_significant_digits() {
        assert_eq!(seconds(0.0062134), "0.006213");
        assert_eq!(seconds(0.13941), "0.1394");
        assert_eq!(seconds(46.1), "46.10");
        assert_eq!(seconds(12345.6), "12346");
        assert_eq!(seconds(0.0), "0");
    }
}
