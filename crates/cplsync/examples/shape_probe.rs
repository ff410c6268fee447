//! One simulated shape with the level trace: `shape_probe KIND POSES SEED [coarse=0|1]`.
use cplsync::simulate::{simulate_shape, Shape, ShapeOptions};
fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let shape = match a[0].as_str() { "cycle" => Shape::Cycle, "chain" => Shape::Chain, "star" => Shape::Star, _ => Shape::Grid };
    let sim = simulate_shape(&ShapeOptions { shape, poses: a[1].parse().unwrap(), seed: a[2].parse().unwrap(), ..Default::default() }).unwrap();
    if let Some(path) = a.get(4) {
        cplsync::io::write_atomic(path.as_ref(), |w| cplsync::io::write_g2o(&sim.graph, &sim.truth, w)).unwrap();
    }
    let coarse = a.get(3).map_or(true, |c| c == "1");
    let o = cplsync::Options { threads: Some(1), coarse_start: coarse, ..Default::default() };
    let s = cplsync::solve(&sim.graph, &o).unwrap();
    let r = &s.report;
    println!("f={:.10} lb={:.10} dual={:.10} cert={} polished={} rounded={:.10}", r.objective, r.lower_bound, r.dual_bound, r.certified, r.polished, r.rounded_objective);
    for l in &r.levels { println!("  r={} cost={:.10} it={} tcg={} stop={:?} lmin={:.3e} psd={}", l.rank, l.cost, l.iterations, l.inner_iterations, l.stop, l.lambda_min, l.psd); }
    let rho: Vec<_> = sim.truth.iter().map(|p| p.translation()).collect();
    let x: Vec<_> = sim.truth.iter().map(|p| p.rotation()).collect();
    println!("f(truth) = {:.10}", cplsync::relaxation::rounding::objective(&sim.graph, &rho, &x));
}
