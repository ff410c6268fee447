//! The bundled benchmark graphs (copies of `shared/datasets`, in `data/`; victoriaPark and
//! cityTrees10000 with landmarks): every one certified,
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
    assert_eq!(refs.len(), 9, "REFERENCE.tsv lists the nine bundled graphs (two with landmarks)");
    for (name, n, m, f_star) in refs {
        let path = data_dir().join(format!("{name}.g2o"));
        let (graph, _) = cplsync::io::read_graph(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
        // Landmark graphs: n counts poses and landmarks, m every measurement.
        let counts = (graph.n() + graph.landmark_count(), graph.m() + graph.observations().len());
        assert_eq!(counts, (n, m), "{name}: n, m");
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
        assert_eq!(sol.poses.len(), graph.n());
        assert_eq!(sol.landmarks.len(), graph.landmark_count());
        // The returned poses (and landmarks) evaluate to the reported objective.
        let mut rho: Vec<_> = sol.poses.iter().map(|p| p.translation()).collect();
        rho.extend(sol.landmarks.iter().map(|&(x, y)| cplsync::linalg::c64::new(x, y)));
        let x: Vec<_> = sol.poses.iter().map(|p| p.rotation()).collect();
        let f = cplsync::relaxation::rounding::objective(&graph, &rho, &x);
        assert!((f - r.objective).abs() <= 1e-9 * r.objective, "{name}: {f} vs {}", r.objective);
    }
}

/// Poses chained from the first pose along a breadth-first spanning tree of the measurements:
/// the odometry-style initial guess a front end would hand over.
fn chained_guess(graph: &cplsync::PoseGraph) -> Vec<cplsync::Pose> {
    let n = graph.n();
    let mut adjacency: Vec<Vec<(usize, usize, bool)>> = vec![Vec::new(); n];
    for (k, e) in graph.edges().iter().enumerate() {
        adjacency[e.i].push((e.j, k, true));
        adjacency[e.j].push((e.i, k, false));
    }
    let mut poses: Vec<Option<cplsync::Pose>> = vec![None; n];
    poses[0] = Some(cplsync::Pose::IDENTITY);
    let mut queue = std::collections::VecDeque::from([0usize]);
    while let Some(a) = queue.pop_front() {
        let pa = poses[a].unwrap();
        for &(b, k, forward) in &adjacency[a] {
            if poses[b].is_some() {
                continue;
            }
            let e = &graph.edges()[k];
            let (xa, ra) = (pa.rotation(), pa.translation());
            let (xb, rb) = if forward {
                (xa * e.rotation(), ra + xa * e.translation())
            } else {
                // pose a = pose b * measurement  =>  b = a * measurement^{-1}
                let xb = xa * e.rotation().conj();
                (xb, ra - xb * e.translation())
            };
            poses[b] = Some(cplsync::Pose::from_complex(rb, xb));
            queue.push_back(b);
        }
    }
    poses.into_iter().map(|p| p.expect("connected")).collect()
}

#[test]
fn certify_accepts_every_optimum_and_rejects_guesses_with_a_positive_gap() {
    for (name, _, _, f_star) in reference() {
        let (graph, _) = cplsync::io::read_graph(&data_dir().join(format!("{name}.g2o"))).unwrap();
        let options = cplsync::Options::default();
        let sol = cplsync::solve(&graph, &options).unwrap();
        let c = cplsync::certify(&graph, &sol.poses, &options).unwrap();
        assert!(c.certified, "{name}: solve's poses not certified: {c:?}");
        assert!(c.dual_bound <= f_star * (1.0 + 1e-9), "{name}: dual bound above the optimum");
        // The odometry-chained guess and a perturbed optimum are not optimal, and the gap is a
        // valid bound: objective - gap <= f*.
        let guess = chained_guess(&graph);
        let mut perturbed = sol.poses.clone();
        for (k, p) in perturbed.iter_mut().enumerate() {
            p.theta += 0.05 * ((k as f64) * 1.618).sin();
        }
        for (what, poses) in [("chained guess", guess), ("perturbed optimum", perturbed)] {
            let c = cplsync::certify(&graph, &poses, &options).unwrap();
            assert!(!c.certified, "{name}: {what} certified");
            assert!(c.suboptimality_bound > 0.0, "{name}: {what}: gap {}", c.suboptimality_bound);
            assert!(c.objective - c.suboptimality_bound <= f_star * (1.0 + 1e-9), "{name}: {what}: invalid bound");
            assert!(c.objective > f_star, "{name}: {what}");
        }
    }
}
