use std::time::Instant;
use cplsync::{io::read_graph, objective::minorant, Options};
fn main() {
    for path in std::env::args().skip(1) {
        let (graph, _) = read_graph(path.as_ref()).unwrap();
        let w = minorant::weights(&graph, minorant::MinorantRule::Scaled, None);
        let g = minorant::minorant_graph(&graph, &w).unwrap();
        let t = Instant::now();
        let s = cplsync::solver::solve(&g, &Options::default()).unwrap();
        println!("scaled: {:.4}s it {} tcg {} rank {} cert {} lb {:.6e}", t.elapsed().as_secs_f64(), s.report.iterations, s.report.inner_iterations, s.report.rank, s.report.certified, s.report.dual_bound);
        let r = cplsync::objective::refine::levenberg_marquardt(&graph, &s.poses, &Default::default()).unwrap();
        let mut poses = r.poses.clone();
        for round in 0..4 {
            let res = minorant::residuals(&graph, &poses);
            let w = minorant::weights(&graph, minorant::MinorantRule::Adapted, Some(&res));
            let g = minorant::minorant_graph(&graph, &w).unwrap();
            let t = Instant::now();
            let s2 = cplsync::solver::solve_from(&g, &Options::default(), &poses).unwrap();
            let t2 = t.elapsed().as_secs_f64();
            let t = Instant::now();
            let s3 = cplsync::solver::solve(&g, &Options::default()).unwrap();
            let r2 = cplsync::objective::refine::levenberg_marquardt(&graph, &s2.poses, &Default::default()).unwrap();
            println!("adapted {round}: warm {:.4}s it {} tcg {} rank {} cert {} lb {:.6e} | cold {:.4}s it {} | refine from it: {:.6e} (first {:.6e})", t2, s2.report.iterations, s2.report.inner_iterations, s2.report.rank, s2.report.certified, s2.report.dual_bound, t.elapsed().as_secs_f64(), s3.report.iterations, r2.chi2, r.chi2);
            // next round: residuals at the adapted minorant's own optimum
            poses = s2.poses.clone();
        }
    }
}
