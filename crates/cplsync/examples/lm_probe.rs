use std::time::Instant;
use cplsync::{io::read_graph, Options};
fn main() {
    for path in std::env::args().skip(1) {
        let (graph, _) = read_graph(path.as_ref()).unwrap();
        let s = cplsync::solve(&graph, &Options::default()).unwrap();
        for _ in 0..3 {
            let t = Instant::now();
            let r = cplsync::objective::refine::levenberg_marquardt(&graph, &s.poses, &Default::default()).unwrap();
            println!("{path}: {:.4} s, {} it {} acc, {:.6e} -> {:.6e} {:?}", t.elapsed().as_secs_f64(), r.iterations, r.accepted, r.start_chi2, r.chi2, r.stop);
        }
    }
}
