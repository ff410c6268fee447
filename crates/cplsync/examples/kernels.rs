use cplsync::linalg::{c64, CMat};
use cplsync::model::problem::{Augmented, DataMatrix};
use std::time::Instant;
fn main() {
    for path in std::env::args().skip(1) {
        let (g, _) = cplsync::io::read_graph(std::path::Path::new(&path)).unwrap();
        let n = g.n();
        let t = Instant::now();
        let choice = match std::env::var("ORD").as_deref() { Ok("nd") => cplsync::model::ordering::OrderingChoice::NestedDissection, _ => cplsync::model::ordering::OrderingChoice::Amd };
        let q = DataMatrix::with_ordering(&g, choice).unwrap();
        let t_q = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let mut a = Augmented::new(&q).unwrap();
        let t_sym = t.elapsed().as_secs_f64();
        let t = Instant::now();
        a.factor(&vec![1e-3; n]).unwrap();
        let t_fac = t.elapsed().as_secs_f64();
        let y = CMat::from_rows(n, 2, (0..2 * n).map(|k| c64::new((k as f64).sin(), (k as f64).cos())).collect());
        let mut out = CMat::zeros(n, 2);
        let reps = 20;
        let t = Instant::now();
        for _ in 0..reps { q.apply(&y, &mut out); }
        let t_apply = t.elapsed().as_secs_f64() / reps as f64;
        let t = Instant::now();
        for _ in 0..reps { q.evaluate(&y, &mut out); }
        let t_eval = t.elapsed().as_secs_f64() / reps as f64;
        let t = Instant::now();
        for _ in 0..reps { let mut b = y.clone(); a.solve(&mut b); }
        let t_solve = t.elapsed().as_secs_f64() / reps as f64;
        println!("{path}: n={n} Q build {:.4}s, K symbolic {:.4}s, K factor {:.4}s (nnz L(K) {}), Q apply {:.2}ms, evaluate {:.2}ms, K solve r=2 {:.2}ms",
            t_q, t_sym, t_fac, a.factor_nnz(), t_apply*1e3, t_eval*1e3, t_solve*1e3);
    }
}
