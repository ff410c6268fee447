use cplsync::linalg::{c64, CMat};
use cplsync::model::problem::{Augmented, DataMatrix};
use std::time::Instant;
fn main() {
    let threads: usize = std::env::var("T").ok().and_then(|s| s.parse().ok()).unwrap_or(2);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| cplsync::linalg::with_parallelism(threads, || {
    for path in std::env::args().skip(1) {
        let (g, _) = cplsync::io::read_graph(std::path::Path::new(&path)).unwrap();
        let n = g.n();
        let q = DataMatrix::new(&g).unwrap();
        let x0 = cplsync::relaxation::chordal::chordal_rotations(&g, &q).unwrap();
        let mut a = Augmented::new(&q).unwrap();
        let t = Instant::now();
        a.factor(&vec![1e-5 * q.mean_scale(); n]).unwrap();
        let t_fac = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let pattern = cplsync::relaxation::tangent::TangentPattern::new(&a).unwrap();
        let mut tp = cplsync::relaxation::tangent::TangentPreconditioner::new(pattern, &a, &x0, 1e-5 * q.mean_scale(), false).unwrap();
        let t_tan = t.elapsed().as_secs_f64();
        let y = CMat::from_column(x0.clone());
        let v = CMat::from_column((0..n).map(|k| x0[k] * c64::new(0.0, (k as f64).sin())).collect());
        let mut out = CMat::zeros(n, 1);
        let reps = 6;
        let mut b = v.clone();
        a.solve(&mut b);
        tp.apply(&y, &v, &mut out);
        let t = Instant::now();
        for _ in 0..reps { let mut b = v.clone(); a.solve(&mut b); }
        let t_solve = t.elapsed().as_secs_f64() / reps as f64;
        let t = Instant::now();
        for _ in 0..reps { tp.apply(&y, &v, &mut out); }
        let t_apply = t.elapsed().as_secs_f64() / reps as f64;
        let t = Instant::now();
        for _ in 0..reps { q.apply(&y, &mut out); }
        let t_q = t.elapsed().as_secs_f64() / reps as f64;
        println!("{path}: n={n} threads {threads} K factor {t_fac:.3}s nnz {} | tangent build {t_tan:.3}s nnz {} | K solve r=1 {:.1} ms, tangent apply {:.1} ms, Q apply {:.1} ms",
            a.factor_nnz(), tp.factor_nnz(), t_solve*1e3, t_apply*1e3, t_q*1e3);
    }
    }));
}
