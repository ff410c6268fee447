//! Probe: random wrong loop closures added to a graph, TLS solve, timing against the plain solve.
//! `cargo run --release --example tls_probe -- data/intel.g2o 0.5 [seed]`
use rand::{Rng, SeedableRng};
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (g, _) = cplsync::io::read_graph(std::path::Path::new(&args[1])).unwrap();
    let rate: f64 = args[2].parse().unwrap();
    let seed: u64 = args.get(3).map_or(0, |s| s.parse().unwrap());
    let t = Instant::now();
    let clean = cplsync::solve(&g, &cplsync::Options::default()).unwrap();
    let plain = t.elapsed().as_secs_f64();
    let ids = g.ids().to_vec();
    let loops: Vec<_> = g.edges().iter().filter(|e| ids[e.i].abs_diff(ids[e.j]) != 1).cloned().collect();
    let count = (rate * loops.len() as f64 / (1.0 - rate)).round() as usize;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut h = g.clone();
    let c2 = cplsync::robust::residual::default_threshold();
    let mut added = 0;
    while added < count {
        let (a, b) = (rng.gen_range(0..g.n()), rng.gen_range(0..g.n()));
        if a.abs_diff(b) < 2 { continue; }
        let proto = loops[rng.gen_range(0..loops.len())];
        let len = proto.translation().norm() * rng.gen::<f64>().sqrt() * 2.0;
        let dir = rng.gen_range(-3.14159..3.14159f64);
        let th = rng.gen_range(-3.14159..3.14159f64);
        let mut test = cplsync::PoseGraph::new("t");
        for &id in g.ids() { test.add_id(id); }
        test.add_edge(ids[a], ids[b], len * dir.cos(), len * dir.sin(), th, cplsync::Weights::Information(proto.information)).unwrap();
        let r = cplsync::robust::residual::residuals(&test, &clean.poses)[0];
        if r <= c2 { continue; }
        h.add_edge(ids[a], ids[b], len * dir.cos(), len * dir.sin(), th, cplsync::Weights::Information(proto.information)).unwrap();
        added += 1;
    }
    let options = cplsync::Options { robust: cplsync::Robust::Tls(cplsync::TlsOptions { threshold: std::env::var("C2").ok().and_then(|v| v.parse().ok()).unwrap_or(c2), ..Default::default() }), ..Default::default() };
    let t = Instant::now();
    let s = cplsync::solve(&h, &options).unwrap();
    let robust = t.elapsed().as_secs_f64();
    let rr = s.report.robust.as_ref().unwrap();
    let m0 = g.m();
    let tp = (m0..h.m()).filter(|&e| !rr.inlier[e]).count();
    let fp = (0..m0).filter(|&e| !rr.inlier[e]).count();
    let clean_at = cplsync::robust::residual::residuals(&g, &s.poses).iter().sum::<f64>();
    println!("n {} loops {} outliers {} | plain {:.3}s robust {:.3}s ({:.1}x) iters {} conv {} certified {} steps_cert {} | rejected outliers {}/{} false rejections {} | clean obj ratio {:.6} | above {} below {}",
        g.n(), loops.len(), count, plain, robust, robust / plain, rr.iterations, rr.converged, s.report.certified, rr.steps_certified, tp, count, fp, clean_at / clean.report.objective, rr.accepted_above_threshold, rr.rejected_below_threshold);
    let rc = cplsync::robust::residual::residuals(&h, &clean.poses);
    let rf = cplsync::robust::residual::residuals(&h, &s.poses);
    for e in (m0..h.m()).filter(|&e| rr.inlier[e]) { println!("accepted outlier {e}: {:?} r2 clean {:.2} final {:.2}", (h.edges()[e].i, h.edges()[e].j), rc[e], rf[e]); }
    for e in (0..m0).filter(|&e| !rr.inlier[e]) { println!("rejected inlier {e}: {:?} r2 clean {:.4} final {:.2}", (h.edges()[e].i, h.edges()[e].j), rc[e], rf[e]); }
    let mut acc: Vec<f64> = (0..h.m()).filter(|&e| rr.inlier[e]).map(|e| rf[e]).collect(); acc.sort_by(|a,b| b.total_cmp(a));
    println!("largest accepted r2 at final: {:?}", &acc[..8]);
    let mut rej: Vec<f64> = (0..h.m()).filter(|&e| !rr.inlier[e]).map(|e| rf[e]).collect(); rej.sort_by(|a,b| a.total_cmp(b));
    println!("smallest rejected r2 at final: {:?}", &rej[..8]);
    for st in &rr.steps { eprintln!("mu {:.3e} acc {} frac {} rej {} obj {:.4} cert {} tls {:.3} rank {} it {} {:.1}ms", st.mu, st.accepted, st.fractional, st.rejected, st.objective, st.certified, st.tls_objective, st.rank, st.iterations, st.seconds*1e3); }
}
