use std::time::Instant;
use cplsync::{io::read_graph, objective::{minorant, refine}, Options};
fn med(mut v: Vec<f64>) -> f64 { v.sort_by(|a, b| a.partial_cmp(b).unwrap()); v[v.len() / 2] }
fn main() {
    let path = std::env::args().nth(1).unwrap();
    let (graph, _) = read_graph(path.as_ref()).unwrap();
    let o = Options { threads: Some(1), ..Default::default() };
    let (mut td, mut tc, mut tl1, mut tw, mut ts, mut tl2) = (vec![], vec![], vec![], vec![], vec![], vec![]);
    for _ in 0..15 {
        let t = Instant::now(); let _ = cplsync::solver::solve(&graph, &o).unwrap(); td.push(t.elapsed().as_secs_f64());
        let t = Instant::now(); let c = cplsync::solver::chordal_initialization(&graph).unwrap(); tc.push(t.elapsed().as_secs_f64());
        let t = Instant::now(); let r1 = refine::levenberg_marquardt(&graph, &c, &Default::default()).unwrap(); tl1.push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        let res = minorant::residuals(&graph, &r1.poses);
        let w = minorant::weights(&graph, minorant::MinorantRule::Adapted, Some(&res));
        let g = minorant::minorant_graph(&graph, &w).unwrap(); tw.push(t.elapsed().as_secs_f64());
        let t = Instant::now(); let s = cplsync::solver::solve_from(&g, &o, &r1.poses).unwrap(); ts.push(t.elapsed().as_secs_f64());
        let t = Instant::now(); let _ = refine::levenberg_marquardt(&graph, &s.poses, &Default::default()).unwrap(); tl2.push(t.elapsed().as_secs_f64());
    }
    {
        let c = cplsync::solver::chordal_initialization(&graph).unwrap();
        let r1 = refine::levenberg_marquardt(&graph, &c, &Default::default()).unwrap();
        let res = minorant::residuals(&graph, &r1.poses);
        let w = minorant::weights(&graph, minorant::MinorantRule::Adapted, Some(&res));
        let g = minorant::minorant_graph(&graph, &w).unwrap();
        let d = cplsync::solver::solve(&graph, &o).unwrap();
        let s = cplsync::solver::solve_from(&g, &o, &r1.poses).unwrap();
        let s2 = cplsync::solver::solve(&g, &o).unwrap();
        let dev = r1.poses.iter().zip(&s.poses).map(|(a, b)| cplsync::model::chi2::wrap_angle(a.theta - b.theta).abs()).fold(0.0, f64::max);
        let dpos = r1.poses.iter().zip(&s.poses).map(|(a, b)| ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt()).fold(0.0, f64::max);
        println!("max rotation deviation {dev:.4} rad, max position deviation {dpos:.4}");
        for (name, r) in [("default", &d.report), ("warm", &s.report), ("cold minorant", &s2.report)] {
            println!("{name}: {} it {} tcg pruned {} {:?}", r.iterations, r.inner_iterations, r.pruned, r.timings);
        }
    }
    println!("default {:.4} | chordal {:.4} lm1 {:.4} weights+graph {:.4} warm solve {:.4} lm2 {:.4}", med(td), med(tc), med(tl1), med(tw), med(ts), med(tl2));
}
