use std::time::Instant;
use cplsync::{io::read_graph, objective::{minorant, refine}, Options};
fn main() {
    let path = std::env::args().nth(1).unwrap();
    let reps: usize = std::env::args().nth(2).map_or(50, |s| s.parse().unwrap());
    let (graph, _) = read_graph(path.as_ref()).unwrap();
    let w = minorant::weights(&graph, minorant::MinorantRule::Scaled, None);
    let g = minorant::minorant_graph(&graph, &w).unwrap();
    let s = cplsync::solver::solve(&g, &Options { threads: Some(1), ..Default::default() }).unwrap();
    let mut times = Vec::new();
    let mut it = 0;
    for _ in 0..reps {
        let t = Instant::now();
        let r = refine::levenberg_marquardt(&graph, &s.poses, &Default::default()).unwrap();
        times.push(t.elapsed().as_secs_f64());
        it = r.iterations;
    }
    times.sort_by(|a, b| a.partial_cmp(b).unwrap());
    println!("{path}: median {:.5} s, {it} steps", times[times.len() / 2]);
}
