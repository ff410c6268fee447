//! The chi-square solve on each given g2o file: bound, gap and its split, times against a
//! default solve. `cargo run --release --example chi2_table -- FILE...`
use std::time::Instant;

use cplsync::{io::read_graph, Objective, Options};

fn main() {
    for path in std::env::args().skip(1) {
        let (graph, _) = read_graph(path.as_ref()).expect("graph");
        let t = Instant::now();
        let default = cplsync::solve(&graph, &Options::default()).expect("solve");
        let t_default = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let s = cplsync::solve(&graph, &Options { objective: Objective::Chi2, ..Default::default() }).expect("chi2");
        let t_chi2 = t.elapsed().as_secs_f64();
        let g = s.report.chi2_gap.as_ref().unwrap();
        println!(
            "{path}: default chi2 {:.6e} | chi2 {:.6e} lb {:.6e} rel gap {:.3e} (angle {:.2e} dropped {:.2e} minorant {:.2e}) rule {:?} bounds {:?} start {:.4e} it {} cert {} | time {:.3} vs {:.3} s ({:.2}x) minorant {:.3} refine {:.3}",
            default.report.chi2, g.chi2, g.lower_bound, g.relative_gap, g.angle_term, g.dropped_information, g.minorant_gap,
            g.rule, g.lower_bounds, g.start_chi2, g.refine_iterations, g.minorant_certified, t_chi2, t_default, t_chi2 / t_default,
            g.minorant_seconds, g.refine_seconds
        );
    }
}
