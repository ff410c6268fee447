//! Solves simulated graphs of every kind (and a City of the same size) with one thread:
//! `cargo run --release --example shapes -- POSES [SEEDS]`.
use cplsync::simulate::{simulate_city, simulate_shape, CityOptions, Shape, ShapeOptions};

fn main() {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().map_or(10_000, |a| a.parse().unwrap());
    let seeds: u64 = args.next().map_or(1, |a| a.parse().unwrap());
    let o = cplsync::Options { threads: Some(1), ..Default::default() };
    for seed in 0..seeds {
        let grid = ((n as f64 / 5.0).sqrt().ceil() as usize).max(2);
        let kinds: Vec<(String, cplsync::simulate::Simulation)> = vec![
            ("city".into(), simulate_city(&CityOptions { poses: n, grid, seed, ..Default::default() }).unwrap()),
            ("cycle".into(), simulate_shape(&ShapeOptions { shape: Shape::Cycle, poses: n, seed, ..Default::default() }).unwrap()),
            ("chain1".into(), simulate_shape(&ShapeOptions { shape: Shape::Chain, poses: n, loop_closures: 1, seed, ..Default::default() }).unwrap()),
            ("chain3".into(), simulate_shape(&ShapeOptions { shape: Shape::Chain, poses: n, loop_closures: 3, seed, ..Default::default() }).unwrap()),
            ("star".into(), simulate_shape(&ShapeOptions { shape: Shape::Star, poses: n, seed, ..Default::default() }).unwrap()),
            ("grid".into(), simulate_shape(&ShapeOptions { shape: Shape::Grid, poses: n, seed, ..Default::default() }).unwrap()),
        ];
        for (name, sim) in kinds {
            let t = std::time::Instant::now();
            let s = cplsync::solve(&sim.graph, &o).unwrap();
            let r = &s.report;
            println!(
                "{name:7} n={:7} seed={seed} cert={} rel={:.1e} f={:.6e} rank={} it={} tcg={} pinned={} tangent={}/{} t={:.3}",
                r.n, r.certified, r.relative_suboptimality_bound, r.objective, r.rank, r.iterations, r.inner_iterations,
                r.pinned.as_ref().is_some_and(|p| p.proven), r.tangent_preconditioner, r.tangent_abandoned, t.elapsed().as_secs_f64()
            );
        }
    }
}
