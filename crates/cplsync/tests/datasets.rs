//! The bundled benchmark graphs (copies of `shared/datasets`, in `data/`): every one certified,
//! with `objective` and `lower_bound` within 1e-6 relative of the certified optima of
//! `data/REFERENCE.tsv`, and a sound suboptimality bound.

use std::path::PathBuf;

fn data_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data")
}

fn reference() -> Vec<(String, usize, usize, f64)> {
    let text = std::fs::read_to_string(data_dir().join("REFERENCE.tsv")).expect("REFERENCE.tsv is bundled");
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("dataset") && !l.trim().is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split('\t').collect();
            (f[0].to_string(), f[1].parse().unwrap(), f[2].parse().unwrap(), f[3].parse().unwrap())
        })
        .collect()
}

#[test]
fn every_bundled_dataset_is_certified_at_the_reference_optimum() {
    let refs = reference();
    assert_eq!(refs.len(), 7, "REFERENCE.tsv lists the seven bundled graphs");
    for (name, n, m, f_star) in refs {
        let path = data_dir().join(format!("{name}.g2o"));
        let (graph, _) = cplsync::io::read_graph(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!((graph.n(), graph.m()), (n, m), "{name}: n, m");
        let sol = cplsync::solve(&graph, &cplsync::Options::default()).unwrap();
        let r = &sol.report;
        let rel = |v: f64| (v - f_star).abs() / f_star;
        println!(
            "{name}: f = {:.10} (ref {f_star}), lower bound {:.10}, dual {:.10}, lambda_min {:.2e}, certified {}",
            r.objective, r.lower_bound, r.dual_bound, r.lambda_min, r.certified
        );
        assert!(r.certified, "{name}: not certified: {r:?}");
        assert!(rel(r.objective) < 1e-6, "{name}: objective {} vs {f_star}", r.objective);
        assert!(rel(r.lower_bound) < 1e-6, "{name}: lower bound {} vs {f_star}", r.lower_bound);
        // The bounds are ordered and the reported suboptimality is what they imply.
        assert!(r.dual_bound <= r.lower_bound && r.lower_bound <= r.objective * (1.0 + 1e-12));
        assert!(r.dual_bound <= f_star * (1.0 + 1e-9), "{name}: dual bound above the optimum");
        assert!((r.suboptimality_bound - (r.objective - r.dual_bound)).abs() <= 1e-12 * r.objective);
        // eta = max(1e-7 f/n, 1e-13 max diag): on KITTI (kappa ~ 3e6) the floor dominates, 1.2e-5.
        assert!(r.relative_suboptimality_bound < 1e-4, "{name}: weak certificate {}", r.relative_suboptimality_bound);
        assert!(r.lambda_min >= r.lambda_min_lower_bound);
        assert_eq!(sol.poses.len(), n);
        // The returned poses evaluate to the reported objective.
        let rho: Vec<_> = sol.poses.iter().map(|p| p.translation()).collect();
        let x: Vec<_> = sol.poses.iter().map(|p| p.rotation()).collect();
        let f = cplsync::rounding::objective(&graph, &rho, &x);
        assert!((f - r.objective).abs() <= 1e-9 * r.objective, "{name}: {f} vs {}", r.objective);
    }
}
