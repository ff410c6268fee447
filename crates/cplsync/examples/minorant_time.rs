use std::time::Instant;
use cplsync::{io::read_graph, objective::minorant, Options};
fn main() {
    let path = std::env::args().nth(1).unwrap();
    let (graph, _) = read_graph(path.as_ref()).unwrap();
    let o = Options { threads: Some(1), ..Default::default() };
    for _ in 0..3 {
        let t = Instant::now();
        let s = cplsync::solver::solve(&graph, &o).unwrap();
        let td = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let w = minorant::weights(&graph, minorant::MinorantRule::Scaled, None);
        let tw0 = t.elapsed().as_secs_f64();
        let g = minorant::minorant_graph(&graph, &w).unwrap();
        let tw = t.elapsed().as_secs_f64();
        let res = minorant::residuals(&graph, &s.poses);
        let t2 = Instant::now();
        let _ = minorant::weights(&graph, minorant::MinorantRule::Adapted, Some(&res));
        println!("scaled weights {tw0:.4} adapted weights {:.4}", t2.elapsed().as_secs_f64());
        let m = cplsync::solver::solve(&g, &o).unwrap();
        let tm = t.elapsed().as_secs_f64();
        println!("default {td:.4} ({} it {} tcg; {:?}) | weights+graph {tw:.4} minorant {tm:.4} ({} it {} tcg; {:?})", s.report.iterations, s.report.inner_iterations, s.report.timings, m.report.iterations, m.report.inner_iterations, m.report.timings);
    }
}
