//! `solve --objective chi2`, `certify --objective chi2` and `init`, as a user runs them.

use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_cplsync"))
}

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data").join(name)
}

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cplsync-chi2-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn json(path: &PathBuf) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn a_chi_square_solve_reports_a_certified_gap_and_certify_reproduces_it() {
    let dir = tmpdir("solve");
    let (out, report) = (dir.join("out.g2o"), dir.join("r.json"));
    let o = bin()
        .args(["solve", data("CSAIL.g2o").to_str().unwrap(), "--objective", "chi2", "-o", out.to_str().unwrap(), "--report", report.to_str().unwrap()])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("chi-square") && stderr.contains("certified lower bound") && stderr.contains("dropped information"), "{stderr}");
    let r = json(&report);
    let gap = &r["chi2_gap"];
    let (chi2, lb) = (gap["chi2"].as_f64().unwrap(), gap["lower_bound"].as_f64().unwrap());
    assert!(lb > 0.0 && lb <= chi2 && (r["chi2"].as_f64().unwrap() - chi2).abs() <= 1e-12 * chi2);
    // CSAIL's isotropic optimum has chi-square 2.0e4; refined on the chi-square it drops to ~40.6.
    assert!(chi2 < 41.0, "chi2 {chi2}");
    // certify --objective chi2 of the written poses: the same chi-square, a valid bound.
    let creport = dir.join("c.json");
    let o = bin()
        .args(["certify", "--objective", "chi2", data("CSAIL.g2o").to_str().unwrap(), out.to_str().unwrap(), "--report", creport.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let c = json(&creport);
    assert!((c["chi2"].as_f64().unwrap() - chi2).abs() <= 1e-9 * chi2, "{c}");
    assert!(c["lower_bound"].as_f64().unwrap() <= chi2);
    // A default solve reports the chi-square of its own poses, much higher on CSAIL.
    let dreport = dir.join("d.json");
    let o = bin().args(["solve", data("CSAIL.g2o").to_str().unwrap(), "--report", dreport.to_str().unwrap()]).output().unwrap();
    assert!(o.status.success());
    let d = json(&dreport);
    assert!(d["chi2_gap"].is_null() && d["chi2"].as_f64().unwrap() > 1e4, "{}", d["chi2"]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn init_writes_the_chordal_start_and_bad_objectives_are_usage_errors() {
    let dir = tmpdir("init");
    let out = dir.join("init.g2o");
    let o = bin().args(["init", data("intel.g2o").to_str().unwrap(), "-o", out.to_str().unwrap()]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&out).unwrap();
    assert_eq!(text.lines().filter(|l| l.starts_with("VERTEX_SE2")).count(), 1728);
    assert_eq!(text.lines().filter(|l| l.starts_with("EDGE_SE2")).count(), 2512);
    // The chordal start is not the optimum: certify says so.
    let o = bin().args(["certify", data("intel.g2o").to_str().unwrap(), out.to_str().unwrap(), "--require-certificate"]).output().unwrap();
    assert_eq!(o.status.code(), Some(3));
    let o = bin().args(["solve", data("intel.g2o").to_str().unwrap(), "--objective", "chi3"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let _ = std::fs::remove_dir_all(&dir);
}
