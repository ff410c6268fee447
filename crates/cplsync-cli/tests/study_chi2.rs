//! `cplsync simulate city --anisotropy A --correlation R` and `cplsync study chi2` as a user
//! runs them.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_cplsync"))
}

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cplsync-chi2study-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn fnv(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

fn city(dir: &Path, name: &str, extra: &[&str]) -> (Output, PathBuf, PathBuf) {
    let (out, truth) = (dir.join(format!("{name}.g2o")), dir.join(format!("{name}-truth.g2o")));
    let res = bin()
        .args(["simulate", "city", "--poses", "300", "--seed", "5"])
        .args(extra)
        .arg("-o")
        .arg(&out)
        .arg("--truth")
        .arg(&truth)
        .output()
        .unwrap();
    (res, out, truth)
}

/// The information matrices (upper triangles) of a g2o file's edges.
fn informations(path: &Path) -> Vec<[f64; 6]> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter(|l| l.starts_with("EDGE_SE2"))
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().skip(6).map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2], v[3], v[4], v[5]]
        })
        .collect()
}

#[test]
fn city_defaults_are_todays_files_and_anisotropy_writes_the_inverse_covariance() {
    let dir = tmpdir("city");
    // FNV-1a of `simulate city --poses 300 --seed 5` before the flags existed (commit 89bbded).
    const FILE: u64 = 0x10da_930f_8a7f_0805;
    const TRUTH: u64 = 0x0ecc_b1ff_e684_e3c6;
    for (name, extra) in [("plain", &[][..]), ("explicit", &["--anisotropy", "1", "--correlation", "0"][..])] {
        let (res, out, truth) = city(&dir, name, extra);
        assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
        assert_eq!(fnv(&std::fs::read(&out).unwrap()), FILE, "{name}: the default city changed");
        assert_eq!(fnv(&std::fs::read(&truth).unwrap()), TRUTH, "{name}: the default truth changed");
        assert!(!stderr(&res).contains("Gaussian"), "{}", stderr(&res));
    }
    let (res, out, _) = city(&dir, "aniso", &["--anisotropy", "10", "--correlation", "-0.5"]);
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    assert!(stderr(&res).contains("Gaussian noise: anisotropy 10, correlation -0.5"), "{}", stderr(&res));
    let info = informations(&out);
    // The path is the default city's; the loop closures differ (the paper's von Mises sampler
    // draws a varying number of uniforms per measurement).
    assert!(info.len() > 299 + 5, "{} edges", info.len());
    let sigma = cplsync::simulate::gaussian_noise_covariance(88.89, cplsync::simulate::kappa_from_angular_rmse(0.05), 10.0, -0.5).unwrap();
    for i in &info {
        let [a, b, c, d, e, f] = *i;
        assert_eq!((b, c), (0.0, 0.0));
        assert!(e > 0.0, "R < 0 gives I23 > 0");
        // I Sigma = identity, from the printed (round-tripping) numbers.
        let m = [[a, b, c], [b, d, e], [c, e, f]];
        for r in 0..3 {
            for k in 0..3 {
                let v: f64 = (0..3).map(|l| m[r][l] * sigma[l][k]).sum();
                assert!((v - if r == k { 1.0 } else { 0.0 }).abs() < 1e-9, "[{r}][{k}] = {v}");
            }
        }
    }
    // The file solves, on either objective.
    let res = bin().arg("solve").arg(&out).args(["--objective", "chi2"]).output().unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
}

#[test]
fn bad_anisotropy_or_correlation_exit_2_and_write_nothing() {
    let dir = tmpdir("bad");
    for (flags, needle) in [
        (["--anisotropy", "0"], "anisotropy"),
        (["--anisotropy", "-3"], "anisotropy"),
        (["--anisotropy", "inf"], "anisotropy"),
        (["--anisotropy", "NaN"], "anisotropy"),
        (["--correlation", "1"], "correlation"),
        (["--correlation", "-1.5"], "correlation"),
        (["--correlation", "nan"], "correlation"),
    ] {
        let (res, out, truth) = city(&dir, "bad", &flags);
        assert_eq!(res.status.code(), Some(2), "{flags:?}: {}", stderr(&res));
        assert!(stderr(&res).contains(needle), "{flags:?}: {}", stderr(&res));
        assert!(!out.exists() && !truth.exists(), "{flags:?} wrote a file");
    }
    let out = dir.join("study");
    for flags in [
        &["--anisotropy", "0,2"][..],
        &["--correlation", "0,1"][..],
        &["--seeds", "0"][..],
        &["--poses", "1"][..],
        &["--angular-rmse", "0"][..],
    ] {
        let res = bin().args(["study", "chi2"]).args(flags).arg("-o").arg(&out).output().unwrap();
        assert_eq!(res.status.code(), Some(2), "{flags:?}: {}", stderr(&res));
        assert!(!out.join("results.tsv").exists(), "{flags:?} wrote results");
    }
}

#[test]
fn tiny_chi2_study_writes_results_summary_and_plot() {
    let dir = tmpdir("study");
    let res = bin()
        .args(["study", "chi2", "--poses", "300", "--anisotropy", "1,10", "--correlation", "0", "--seeds", "1", "-o"])
        .arg(&dir)
        .output()
        .unwrap();
    assert_eq!(res.status.code(), Some(0), "{}", stderr(&res));
    for name in ["results.tsv", "summary.md", "gap.svg", "gap.png"] {
        assert!(dir.join(name).is_file(), "no {name}");
    }
    let text = std::fs::read_to_string(dir.join("results.tsv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split('\t').collect();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split('\t').collect()).collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name}"));
    // 2 anisotropies x 1 correlation x 1 seed, two solves each.
    assert_eq!(rows.len(), 4, "{text}");
    let key: Vec<(&str, &str)> = rows.iter().map(|r| (r[col("anisotropy")], r[col("objective")])).collect();
    assert_eq!(key, [("1", "isotropic"), ("1", "chi2"), ("10", "isotropic"), ("10", "chi2")]);
    let num = |r: &Vec<&str>, name: &str| -> f64 { r[col(name)].parse().unwrap_or_else(|_| panic!("{name}: {:?}", r[col(name)])) };
    for r in &rows {
        assert_eq!(r.len(), header.len(), "ragged row {r:?}");
        assert_eq!(r[col("error")], "", "{r:?}");
        let (chi2, bound) = (num(r, "chi2"), num(r, "lower_bound"));
        assert!(bound > 0.0 && bound <= chi2, "bound {bound} chi2 {chi2}: {r:?}");
        assert!(num(r, "seconds") >= 0.0);
        assert_eq!(num(r, "n"), 300.0);
    }
    for pair in rows.chunks(2) {
        // One graph, one bound; the refined chi-square is at most the default solve's.
        assert_eq!(pair[0][col("lower_bound")], pair[1][col("lower_bound")]);
        assert!(num(&pair[1], "chi2") <= num(&pair[0], "chi2") * (1.0 + 1e-9));
        // The split of the gap is the chi-square solve's only, and adds up.
        assert_eq!(pair[0][col("angle_term")], "");
        let c = &pair[1];
        let split = num(c, "angle_term") + num(c, "dropped_information") + num(c, "minorant_gap");
        let gap = num(c, "chi2") - num(c, "lower_bound");
        assert!((split - gap).abs() <= 1e-6 * num(c, "chi2"), "split {split} gap {gap}");
    }
    let gap_at = |a: &str| num(rows.iter().find(|r| r[col("anisotropy")] == a && r[col("objective")] == "chi2").unwrap(), "relative_gap");
    assert!(gap_at("1") < 1e-2, "relative gap at A = 1: {}", gap_at("1"));
    assert!(gap_at("10") > gap_at("1"), "anisotropy drops information: {} vs {}", gap_at("10"), gap_at("1"));
    let summary = std::fs::read_to_string(dir.join("summary.md")).unwrap();
    assert!(summary.contains("| A | R | seeds |") && summary.lines().filter(|l| l.starts_with("| 1") ).count() == 2, "{summary}");
    let svg = std::fs::read_to_string(dir.join("gap.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("R = 0: chi2 solve") && svg.contains("anisotropy A"), "{svg:.300}");
}
