//! Probe: the certificate's factorization at shifts around eta, with and without pinning one
//! rotation, at the solution's rotations. `cargo run --release --example pinned_probe -- FILE`
use cplsync::linalg::{c64, CMat};
use cplsync::model::problem::{Augmented, DataMatrix};

fn main() {
    let path = std::env::args().nth(1).expect("file");
    let (g, _) = cplsync::io::read_graph(path.as_ref()).unwrap();
    let sol = cplsync::solve(&g, &cplsync::Options { threads: Some(1), ..Default::default() }).unwrap();
    println!("solve: f {} certified {} eta {:e} lb {:e}", sol.report.objective, sol.report.certified, sol.report.eta, sol.report.lambda_min_lower_bound);
    let q = DataMatrix::new(&g).unwrap();
    let n = q.n();
    let x: Vec<c64> = sol.poses.iter().map(|p| p.rotation()).collect();
    let y = CMat::from_column(x.clone());
    let mut qy = CMat::zeros(n, 1);
    let f = q.evaluate(&y, &mut qy);
    let lambda: Vec<f64> = (0..n).map(|i| (x[i].conj() * qy.get(i, 0)).re).collect();
    let r: f64 = (0..n).map(|i| (qy.get(i, 0) - x[i] * lambda[i]).norm_sqr()).sum::<f64>().sqrt();
    println!("f_rot {f} |r| {r:e} scale {:e} n {n}", q.scale());
    let mut aug = Augmented::new(&q).unwrap();
    let eta = sol.report.eta;
    for k in [-3i32, -2, -1, 0, 1, 2, 3, 4] {
        let sigma = eta * 10f64.powi(k);
        let shift: Vec<f64> = lambda.iter().map(|l| sigma - l).collect();
        let plain = aug.factor(&shift).is_ok();
        let pinned = aug.factor_pinned(&shift, n - 1).is_ok();
        let pinned0 = aug.factor_pinned(&shift, 0).is_ok();
        let bound = f - 4.0 * (n as f64 - 1.0) * sigma - 4.0 * (n as f64 - 1.0).sqrt() * r;
        println!("sigma {sigma:.2e}: plain {plain} pinned(last) {pinned} pinned(0) {pinned0}  pinned bound {bound:.10} rel {:.2e}", (f - bound) / f);
    }
}
