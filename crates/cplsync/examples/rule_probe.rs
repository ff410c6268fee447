//! Lower bounds of the minorant rules on given graphs (scaled; adapted at the refined poses with
//! several floors; the expected residuals of the noise model).
use cplsync::{io::read_graph, objective::{minorant, refine}, Options};
fn main() {
    for path in std::env::args().skip(1) {
        let (graph, _) = read_graph(path.as_ref()).unwrap();
        let c = cplsync::solver::chordal_initialization(&graph).unwrap();
        let r = refine::levenberg_marquardt(&graph, &c, &Default::default()).unwrap();
        let res = minorant::residuals(&graph, &r.poses);
        let bound = |w: Vec<(f64, f64)>| {
            let g = minorant::minorant_graph(&graph, &w).unwrap();
            cplsync::solver::solve_from(&g, &Options::default(), &r.poses).unwrap().report.dual_bound
        };
        let scaled = minorant::weights(&graph, minorant::MinorantRule::Scaled, None);
        let mut line = format!("{path}: chi2 {:.4} scaled {:.4}", r.chi2, bound(scaled.clone()));
        for floor in [0.01, 0.3, 0.5, 0.8] {
            let w: Vec<(f64, f64)> = graph.edges().iter().zip(&res).map(|(e, &(u, v))| minorant::adapted_weights_with_floor(e, u, v, floor)).collect();
            line += &format!(" adapted({floor}) {:.4}", bound(w));
        }
        // Adapted at the chordal start's residuals (no refinement first), and at the scaled
        // minorant's optimum.
        let res0 = minorant::residuals(&graph, &c);
        let w: Vec<(f64, f64)> = graph.edges().iter().zip(&res0).map(|(e, &(u, v))| minorant::adapted_weights(e, u, v)).collect();
        line += &format!(" | at chordal {:.4}", bound(w));
        let gs = minorant::minorant_graph(&graph, &minorant::weights(&graph, minorant::MinorantRule::Scaled, None)).unwrap();
        let ps = cplsync::solver::solve(&gs, &Options::default()).unwrap().poses;
        let res1 = minorant::residuals(&graph, &ps);
        let w: Vec<(f64, f64)> = graph.edges().iter().zip(&res1).map(|(e, &(u, v))| minorant::adapted_weights(e, u, v)).collect();
        line += &format!(" at scaled optimum {:.4}", bound(w));
        println!("{line}");
    }
}
