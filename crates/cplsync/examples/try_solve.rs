fn main() {
    for path in std::env::args().skip(1) {
        let t = std::time::Instant::now();
        let (g, _) = cplsync::io::read_graph(std::path::Path::new(&path)).unwrap();
        let read = t.elapsed().as_secs_f64();
        let s = cplsync::solve(&g, &cplsync::Options::default()).unwrap();
        let r = &s.report;
        println!("{path}: n={} m={} f={:.10} lb={:.10} dual={:.10} lmin={:.3e} lb_lmin={:.3e} eta={:.2e} cert={} rank={} it={} inner={} gn={:.2e} read={:.3} build={:.3} init={:.3} opt={:.3} ver={:.3} round={:.3} total={:.3} nfac={}",
            r.n, r.m, r.objective, r.lower_bound, r.dual_bound, r.lambda_min, r.lambda_min_lower_bound, r.eta, r.certified, r.rank, r.iterations, r.inner_iterations, r.gradient_norm, read, r.timings.build, r.timings.init, r.timings.optimize, r.timings.verify, r.timings.round, r.timings.total, r.verify_factorizations);
        for l in &r.levels { println!("   level r={} cost={:.10} gn={:.2e} tol={:.2e} it={} inner={} stop={:?} lmin={:.3e} psd={}", l.rank, l.cost, l.gradient_norm, l.gradient_tolerance, l.iterations, l.inner_iterations, l.stop, l.lambda_min, l.psd); }
    }
}
