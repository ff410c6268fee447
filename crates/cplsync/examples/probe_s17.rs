//! Scratch probe (session 17): what blocks the search on a corrupted graph.
use cplsync::robust::{gnc, innovation, residual};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let (g, _) = cplsync::io::read_graph(std::path::Path::new(&a[1])).unwrap();
    let truth = cplsync::io::labels::read_labels(std::path::Path::new(&a[2]), &g).unwrap();
    let ours = cplsync::io::labels::read_labels(std::path::Path::new(&a[3]), &g).unwrap();
    let m = g.m();
    let known = g.odometry();
    let c2 = residual::default_threshold();
    let o = cplsync::Options::default();
    let solve = |inl: &[bool]| { let s = cplsync::solve(&g.with_edges(inl).unwrap(), &o).unwrap(); let r2 = residual::residuals(&g, &s.poses); (gnc::tls_objective(&r2, &known, c2), s, r2) };
    let t_in: Vec<bool> = truth.iter().map(|l| l.inlier).collect();
    let o_in: Vec<bool> = ours.iter().map(|l| l.inlier).collect();
    let (tt, _, _) = solve(&t_in);
    let (to, _so, r2o) = solve(&o_in);
    println!("TLS truth {tt:.3} ours {to:.3} (c2 {c2:.3})");
    let kept: Vec<usize> = (0..m).filter(|&e| o_in[e] && !t_in[e]).collect();
    let lost: Vec<usize> = (0..m).filter(|&e| !o_in[e] && t_in[e]).collect();
    println!("kept outliers {kept:?} r2 {:?}; lost {lost:?}", kept.iter().map(|&e| r2o[e]).collect::<Vec<_>>());
    let acc: Vec<usize> = (0..m).filter(|&e| o_in[e] && !known[e]).collect();
    let mut acc_r: Vec<(f64, usize)> = acc.iter().map(|&e| (r2o[e], e)).collect(); acc_r.sort_by(|a, b| a.0.total_cmp(&b.0));
    println!("accepted by r2: {:?}", acc_r.iter().map(|x| x.1).take(40).collect::<Vec<_>>());
    let del = innovation::deletion_costs(&g, &g.with_edges(&o_in).unwrap(), &_so.poses, &_so.landmarks, &acc).unwrap();
    let mut dr: Vec<(f64, usize)> = del.iter().copied().zip(acc.iter().copied()).collect();
    dr.sort_by(|a, b| b.0.total_cmp(&a.0));
    println!("accepted by deletion cost: {:?}", dr.iter().take(25).map(|x| (x.1, (x.0 * 10.0).round() / 10.0, !t_in[x.1])).collect::<Vec<_>>());
    for &f in &kept { println!("kept {f}: deletion rank {} cost {:.2}", dr.iter().position(|x| x.1 == f).unwrap(), dr.iter().find(|x| x.1 == f).unwrap().0); }
    for k in [1usize, 2, 3, 5, 6, 8, 12] {
        let mut inl = o_in.clone();
        for x in dr.iter().take(k) { inl[x.1] = false; }
        // settle: re-admit below threshold, up to 5 times
        let mut res = solve(&inl);
        for _ in 0..5 {
            let back: Vec<usize> = (0..m).filter(|&e| !inl[e] && res.2[e] <= c2).collect();
            if back.is_empty() { break; }
            for e in back { inl[e] = true; }
            res = solve(&inl);
        }
        let kept_now = (0..m).filter(|&e| inl[e] && !t_in[e]).count();
        let lost_now = (0..m).filter(|&e| !inl[e] && t_in[e]).count();
        println!("drop top {k} by deletion cost, settled: TLS {:.3} (d {:.3}) kept {kept_now} lost {lost_now}", res.0, res.0 - to);
    }
    if std::env::var("SHORT").is_ok() { return; }
    // Drop every kept outlier at once, then rank the lost inliers.
    let mut inl = o_in.clone(); for &f in &kept { inl[f] = false; }
    let (td, sd, r2d) = solve(&inl);
    println!("drop all kept: TLS {td:.3} cert {}", sd.report.certified);
    let cand: Vec<usize> = (0..m).filter(|&e| !inl[e] && !known[e]).collect();
    let inn = innovation::innovations(&g, &g.with_edges(&inl).unwrap(), &sd.poses, &sd.landmarks, &cand).unwrap();
    let mut order: Vec<(f64, usize)> = inn.iter().copied().zip(cand.iter().copied()).collect();
    order.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (rank, (v, e)) in order.iter().enumerate().take(10) {
        let mut i2 = inl.clone(); i2[*e] = true; let (t, s2, _) = solve(&i2);
        println!("   rank {rank} edge {e} inlier {} innov {v:.3} r2 {:.1} exact dTLS {:.3} cert {}", t_in[*e], r2d[*e], t - td, s2.report.certified);
    }
    for &f in &kept {
        let mut inl = o_in.clone(); inl[f] = false;
        let (td, sd, r2d) = solve(&inl);
        println!("drop {f} alone: dTLS {:.3}", td - to);
        let cand: Vec<usize> = (0..m).filter(|&e| !inl[e] && !known[e] && e != f).collect();
        let inn = innovation::innovations(&g, &g.with_edges(&inl).unwrap(), &sd.poses, &sd.landmarks, &cand).unwrap();
        let mut order: Vec<(f64, usize)> = inn.iter().copied().zip(cand.iter().copied()).collect();
        order.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (rank, (v, e)) in order.iter().enumerate().take(8) {
            let mut i2 = inl.clone(); i2[*e] = true; let (t, _, _) = solve(&i2);
            println!("   rank {rank} edge {e} inlier {} innov {v:.3} r2 {:.1} exact dTLS {:.3}", t_in[*e], r2d[*e], t - td);
        }
    }
}
