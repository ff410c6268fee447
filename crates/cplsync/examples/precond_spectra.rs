// Dense study behind the numbers in `src/tangent.rs`: the spectrum of the rank-1 Riemannian
// Hessian at the certified optimum, 2 Re(D*^H S D*) in tangent coordinates, preconditioned by
// (a) the complex preconditioner Re(D*^H (Q + d)^{-1} D*), (b) the tangent one at x*, (c) the
// tangent one at the chordal rotations x0 (what the solver uses). O(n^3): graphs up to ~5000 poses.
// cargo run --release --example precond_spectra -- data/M3500.g2o
use cplsync::linalg::c64;
use faer::Mat;

fn gen_eigs(h: &Mat<f64>, p: &Mat<f64>) -> Vec<f64> {
    // eigenvalues of P^{-1} H with P SPD: L^{-1} H L^{-T}
    let llt = p.llt(faer::Side::Lower).unwrap();
    let l = llt.L().to_owned();
    let n = h.nrows();
    let linv = {
        let mut id = Mat::<f64>::identity(n, n);
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(l.as_ref(), id.as_mut(), faer::Par::Seq);
        id
    };
    let a = &linv * h * linv.transpose();
    let a = Mat::<f64>::from_fn(n, n, |i, j| 0.5 * (a[(i, j)] + a[(j, i)]));
    let mut e: Vec<f64> = a.self_adjoint_eigenvalues(faer::Side::Lower).unwrap();
    e.sort_by(|a, b| a.partial_cmp(b).unwrap());
    e
}
fn gen_eigs_mat(h: &Mat<f64>, c: &Mat<f64>) -> Vec<f64> {
    // eigenvalues of C H with C SPD: C^{1/2} H C^{1/2} ~ via cholesky of C: L^T H L
    let llt = c.llt(faer::Side::Lower).unwrap();
    let l = llt.L().to_owned();
    let a = l.transpose() * h * &l;
    let n = h.nrows();
    let a = Mat::<f64>::from_fn(n, n, |i, j| 0.5 * (a[(i, j)] + a[(j, i)]));
    let mut e: Vec<f64> = a.self_adjoint_eigenvalues(faer::Side::Lower).unwrap();
    e.sort_by(|a, b| a.partial_cmp(b).unwrap());
    e
}
fn report(name: &str, e: &[f64]) {
    // skip the gauge zero eigenvalue
    let pos: Vec<f64> = e.iter().cloned().filter(|v| *v > 1e-9 * e[e.len() - 1]).collect();
    let lo = pos[0];
    let hi = pos[pos.len() - 1];
    // count of distinct-ish clusters: eigenvalues outside [0.9,1.1]*median
    println!("  {name}: min {lo:.3e} max {hi:.3e} cond {:.2} (zeros {})", hi / lo, e.len() - pos.len());
}

fn main() {
    let path = std::env::args().nth(1).unwrap();
    let (g, _) = cplsync::io::read_graph(std::path::Path::new(&path)).unwrap();
    let n = g.n();
    let q = cplsync::model::problem::DataMatrix::new(&g).unwrap();
    let x0 = cplsync::relaxation::chordal::chordal_rotations(&g, &q).unwrap();
    let s = cplsync::solve(&g, &cplsync::Options::default()).unwrap();
    let xs: Vec<c64> = s.poses.iter().map(|p| p.rotation()).collect();
    let qd = cplsync::model::problem::DataMatrix::dense_reference(&g);
    let delta = 1e-5 * q.mean_scale();
    // Lambda at x*
    let qx: Vec<c64> = (0..n).map(|i| (0..n).map(|j| qd[(i, j)] * xs[j]).sum()).collect();
    let lam: Vec<f64> = (0..n).map(|i| (xs[i].conj() * qx[i]).re).collect();
    let re_dqd = |x: &[c64], shift: f64, lamv: Option<&[f64]>| {
        Mat::<f64>::from_fn(n, n, |i, j| {
            let mut v = x[i].conj() * qd[(i, j)] * x[j];
            if i == j {
                v += c64::new(shift, 0.0);
                if let Some(l) = lamv { v -= c64::new(l[i], 0.0); }
            }
            v.re
        })
    };
    let hs = re_dqd(&xs, 0.0, Some(&lam));
    let p_star = re_dqd(&xs, delta, None);
    let p_zero = re_dqd(&x0, delta, None);
    // current: Re(D^H (Q+d)^{-1} D)
    let qinv = {
        let qs = Mat::<c64>::from_fn(n, n, |i, j| qd[(i, j)] + if i == j { c64::new(delta, 0.0) } else { c64::new(0.0, 0.0) });
        use faer::linalg::solvers::DenseSolveCore;
        qs.llt(faer::Side::Lower).unwrap().inverse()
    };
    let cur = Mat::<f64>::from_fn(n, n, |i, j| (xs[i].conj() * qinv[(i, j)] * xs[j]).re);
    let cur = Mat::<f64>::from_fn(n, n, |i, j| 0.5 * (cur[(i, j)] + cur[(j, i)]));
    let ang: f64 = x0.iter().zip(&xs).map(|(a, b)| { let d = a.conj() * b * (xs[n-1].conj()*x0[n-1]); d.im.atan2(d.re).abs() }).fold(0.0, f64::max);
    println!("{path}: n {n}, max |angle(x0) - angle(x*)| after gauge {ang:.3e}");
    report("current Re(D*^H (Q+d)^-1 D*)", &gen_eigs_mat(&hs, &cur));
    report("real form at x*", &gen_eigs(&hs, &p_star));
    report("real form at x0", &gen_eigs(&hs, &p_zero));
}
