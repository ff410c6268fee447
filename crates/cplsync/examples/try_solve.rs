//! Solves graphs and prints one line per graph and level. Options from the environment:
//! SHIFT (preconditioner_shift), PRECOND (auto|tangent|complex), THREADS.
fn main() {
    let mut o = cplsync::Options { threads: Some(std::env::var("THREADS").ok().map_or(1, |t| t.parse().unwrap())), ..Default::default() };
    if let Ok(s) = std::env::var("SHIFT") {
        o.preconditioner_shift = s.parse().unwrap();
    }
    o.coarse_start = std::env::var("COARSE").map_or(true, |c| c != "0");
    o.rank1_preconditioner = match std::env::var("PRECOND").as_deref() {
        Ok("tangent") => cplsync::Rank1Preconditioner::Tangent,
        Ok("complex") => cplsync::Rank1Preconditioner::Complex,
        _ => cplsync::Rank1Preconditioner::Auto,
    };
    for path in std::env::args().skip(1) {
        let _ = std::io::Write::flush(&mut std::io::stdout());
        let t = std::time::Instant::now();
        let (g, _) = cplsync::io::read_graph(std::path::Path::new(&path)).unwrap();
        let read = t.elapsed().as_secs_f64();
        let s = cplsync::solve(&g, &o).unwrap();
        let r = &s.report;
        println!("{path}: n={} m={} f={:.10} dual={:.10} rel={:.2e} lmin={:.3e} cert={} rank={} it={} inner={} read={:.3} build={:.3} init={:.3} opt={:.3} ver={:.3} total={:.3} pruned={} pinned={}",
            r.n, r.m, r.objective, r.dual_bound, r.relative_suboptimality_bound, r.lambda_min, r.certified, r.rank, r.iterations, r.inner_iterations, read, r.timings.build, r.timings.init, r.timings.optimize, r.timings.verify, r.timings.total, r.pruned, r.pinned.is_some());
        for l in &r.levels { println!("   level r={} cost={:.10} gn={:.2e} tol={:.2e} it={} inner={} stop={:?} lmin={:.3e} psd={}", l.rank, l.cost, l.gradient_norm, l.gradient_tolerance, l.iterations, l.inner_iterations, l.stop, l.lambda_min, l.psd); }
    }
}
