//! `eval`: trajectory errors and detection figures worked out by hand on tiny examples.

use std::f64::consts::PI;

use cplsync::eval::{ate, detection, match_by_id, read_matched, rpe, Evaluation};
use cplsync::{Error, Pose};

fn pose(x: f64, y: f64, theta: f64) -> Pose {
    Pose { x, y, theta }
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

/// An estimate that is the reference moved rigidly, $p_k = R(-\varphi_0)(q_k - t_0)$ and
/// $\theta^{\mathrm{est}}_k = \theta^{\mathrm{ref}}_k - \varphi_0$ with $\varphi_0 = 30°$,
/// $t_0 = (2, -1)$: the alignment $(\varphi_0, t_0)$ is recovered and both errors vanish.
#[test]
fn a_rigidly_moved_estimate_has_zero_ate_and_its_motion_is_recovered() {
    let reference = [pose(0.0, 0.0, 0.0), pose(1.0, 0.0, 0.2), pose(1.5, 1.0, 1.0), pose(0.2, 2.0, -2.5), pose(-1.0, 0.5, 3.0)];
    let (phi, tx, ty) = (PI / 6.0, 2.0, -1.0);
    let (c, s) = (phi.cos(), phi.sin());
    let estimate: Vec<Pose> = reference
        .iter()
        .map(|q| {
            let (dx, dy) = (q.x - tx, q.y - ty);
            pose(c * dx + s * dy, -s * dx + c * dy, q.theta - phi)
        })
        .collect();
    let a = ate(&estimate, &reference).unwrap();
    assert_eq!(a.poses, 5);
    assert!(a.translation_rmse < 1e-12 && a.rotation_rmse < 1e-12, "{a:?}");
    assert!(close(a.alignment.theta, phi, 1e-12) && close(a.alignment.tx, tx, 1e-12) && close(a.alignment.ty, ty, 1e-12), "{a:?}");
    // The alignment maps each estimated pose onto its reference.
    let moved = a.alignment.apply(estimate[3]);
    assert!(close(moved.x, 0.2, 1e-12) && close(moved.y, 2.0, 1e-12) && close(moved.theta, -2.5, 1e-12));
}

/// One pose displaced by (0.3, 0).
///
/// Collinear: reference $(-1, 0), (0, 0), (1, 0)$, estimate $(-1, 0), (0.3, 0), (1, 0)$.
/// Centroids $\bar p = (0.1, 0)$, $\bar q = 0$; centred $p' = (-1.1, 0), (0.2, 0), (0.9, 0)$; all
/// cross products vanish and the dot products sum to $1.1 + 0 + 0.9 = 2 > 0$, so $\varphi = 0$,
/// $t = \bar q - \bar p = (-0.1, 0)$; aligned errors $(-0.1, 0), (0.2, 0), (-0.1, 0)$:
/// $\mathrm{ATE}_t = \sqrt{(0.01 + 0.04 + 0.01)/3} = \sqrt{0.02}$.
///
/// Triangle: reference $(0, 0), (1, 0), (0, 1)$, estimate $(0, 0), (1.3, 0), (0, 1)$. Centred
/// $q' = (-\tfrac13, -\tfrac13), (\tfrac23, -\tfrac13), (-\tfrac13, \tfrac23)$,
/// $p' = (-\tfrac{13}{30}, -\tfrac13), (\tfrac{26}{30}, -\tfrac13), (-\tfrac{13}{30}, \tfrac23)$.
/// Cross products $\tfrac{3}{90}, -\tfrac{6}{90}, -\tfrac{6}{90}$: sum $-0.1$; dot products
/// $\tfrac{23}{90}, \tfrac{62}{90}, \tfrac{53}{90}$: sum $\tfrac{23}{15}$; so
/// $\varphi = \operatorname{atan2}(-0.1, \tfrac{23}{15}) = \operatorname{atan2}(-3, 46)$. At the
/// optimal rotation $\sum\|R p' - q'\|^2 = \sum|p'|^2 + \sum|q'|^2 - 2|S|$ with
/// $|S| = \sqrt{0.01 + 529/225}$, $\sum|q'|^2 = \tfrac43$, $\sum|p'|^2 = \tfrac{1614}{900}$:
/// $\mathrm{ATE}_t = \sqrt{(\tfrac43 + \tfrac{1614}{900} - 2\sqrt{0.01 + 529/225})/3} \approx 0.133523$.
#[test]
fn one_displaced_pose_gives_the_hand_computed_rmse() {
    let reference = [pose(-1.0, 0.0, 0.0), pose(0.0, 0.0, 0.0), pose(1.0, 0.0, 0.0)];
    let estimate = [pose(-1.0, 0.0, 0.0), pose(0.3, 0.0, 0.0), pose(1.0, 0.0, 0.0)];
    let a = ate(&estimate, &reference).unwrap();
    assert!(close(a.translation_rmse, 0.02f64.sqrt(), 1e-15), "{a:?}");
    assert!(close(a.alignment.theta, 0.0, 1e-15) && close(a.alignment.tx, -0.1, 1e-15) && close(a.alignment.ty, 0.0, 1e-15), "{a:?}");
    assert!(a.rotation_rmse < 1e-15);

    let reference = [pose(0.0, 0.0, 0.0), pose(1.0, 0.0, 0.0), pose(0.0, 1.0, 0.0)];
    let estimate = [pose(0.0, 0.0, 0.0), pose(1.3, 0.0, 0.0), pose(0.0, 1.0, 0.0)];
    let a = ate(&estimate, &reference).unwrap();
    let expected = ((4.0 / 3.0 + 1614.0 / 900.0 - 2.0 * (0.01f64 + 529.0 / 225.0).sqrt()) / 3.0).sqrt();
    assert!(close(a.translation_rmse, expected, 1e-12), "{a:?} against {expected}");
    assert!(close(a.translation_rmse, 0.133523, 1e-6));
    assert!(close(a.alignment.theta, (-3.0f64).atan2(46.0), 1e-14), "{a:?}");
    // Headings do not enter the alignment: the rotation error is the alignment's angle.
    assert!(close(a.rotation_rmse, 3.0f64.atan2(46.0), 1e-14));
}

/// Same positions (so $\varphi = 0$, $t = 0$), headings off by $0.1$, $-0.2$ and
/// $\operatorname{wrap}(3.1 - (-3.1)) = 6.2 - 2\pi \approx -0.0832$:
/// $\mathrm{ATE}_\theta = \sqrt{(0.01 + 0.04 + (6.2 - 2\pi)^2)/3}$.
#[test]
fn rotation_rmse_by_hand_wraps_angles() {
    let reference = [pose(-1.0, 0.0, 0.0), pose(0.0, 0.0, 0.0), pose(1.0, 0.0, -3.1)];
    let estimate = [pose(-1.0, 0.0, 0.1), pose(0.0, 0.0, -0.2), pose(1.0, 0.0, 3.1)];
    let a = ate(&estimate, &reference).unwrap();
    assert!(a.translation_rmse < 1e-15 && a.alignment.theta.abs() < 1e-15);
    let wrapped = 6.2 - 2.0 * PI;
    let expected = ((0.01 + 0.04 + wrapped * wrapped) / 3.0f64).sqrt();
    assert!(close(a.rotation_rmse, expected, 1e-14), "{} against {expected}", a.rotation_rmse);
    // Without the wrap it would be about 3.6.
    assert!(a.rotation_rmse < 0.2);
}

/// A 3-pose chain. Reference $X_0 = (0, 0, 0)$, $X_1 = (1, 0, 0)$, $X_2 = (1, 1, \pi/2)$:
/// relative poses $(1, 0, 0)$ and $(0, 1, \pi/2)$. Estimate $X_0 = (0, 0, 0)$,
/// $X_1 = (1, 0, 0.1)$, $X_2 = (1.5, 1, \pi/2 + 0.3)$: relative poses $(1, 0, 0.1)$ and
/// $(R(-0.1)(0.5, 1),\ \pi/2 + 0.2)$. Translation errors $0$ and
/// $e = R(-0.1)(0.5, 1) - (0, 1)$, $\|e\|^2 = 1.25 + 1 - 2(\cos 0.1 - 0.5\sin 0.1)$;
/// rotation errors $0.1$ and $0.2$: $\mathrm{RPE}_t = \sqrt{\|e\|^2/2}$,
/// $\mathrm{RPE}_\theta = \sqrt{(0.01 + 0.04)/2}$.
#[test]
fn rpe_by_hand_on_a_three_pose_chain() {
    let reference = [pose(0.0, 0.0, 0.0), pose(1.0, 0.0, 0.0), pose(1.0, 1.0, PI / 2.0)];
    let estimate = [pose(0.0, 0.0, 0.0), pose(1.0, 0.0, 0.1), pose(1.5, 1.0, PI / 2.0 + 0.3)];
    let e2 = 1.25 + 1.0 - 2.0 * (0.1f64.cos() - 0.5 * 0.1f64.sin());
    let r = rpe(&estimate, &reference, &[0, 1, 2]).unwrap().unwrap();
    assert_eq!(r.pairs, 2);
    assert!(close(r.translation_rmse, (e2 / 2.0).sqrt(), 1e-14), "{r:?}");
    assert!(close(r.rotation_rmse, 0.025f64.sqrt(), 1e-14), "{r:?}");
    // The same poses listed in another order.
    let order = [2, 0, 1];
    let est: Vec<Pose> = order.iter().map(|&k| estimate[k]).collect();
    let reference_shuffled: Vec<Pose> = order.iter().map(|&k| reference[k]).collect();
    let shuffled = rpe(&est, &reference_shuffled, &[2, 0, 1]).unwrap().unwrap();
    assert_eq!(shuffled.pairs, 2);
    assert!(close(shuffled.translation_rmse, r.translation_rmse, 1e-15) && close(shuffled.rotation_rmse, r.rotation_rmse, 1e-15));
    // Only pairs of consecutive ids count: ids 0, 1, 5 have one pair (the first, error 0.1).
    let one = rpe(&estimate, &reference, &[0, 1, 5]).unwrap().unwrap();
    assert_eq!(one.pairs, 1);
    assert!(close(one.translation_rmse, 0.0, 1e-15) && close(one.rotation_rmse, 0.1, 1e-15));
    // No consecutive ids: no RPE.
    assert_eq!(rpe(&estimate, &reference, &[0, 2, 4]).unwrap(), None);
    assert!(matches!(rpe(&estimate, &reference, &[0, 1]), Err(Error::InvalidOptions(_))));
    assert!(matches!(rpe(&estimate, &reference, &[0, 1, 1]), Err(Error::InvalidOptions(_))));
}

/// Eight edges, positive = outlier. Truth: outliers 3, 4, 5, 7. Estimate: rejects 1, 3, 4.
/// TP = {3, 4} = 2, FP = {1} = 1, FN = {5, 7} = 2, TN = {0, 2, 6} = 3: precision 2/3, recall 1/2.
#[test]
fn precision_and_recall_of_a_small_confusion_matrix() {
    let truth = [true, true, true, false, false, false, true, false];
    let estimated = [true, false, true, false, false, true, true, true];
    let d = detection(&truth, &estimated).unwrap();
    assert_eq!((d.true_positives, d.false_positives, d.false_negatives, d.true_negatives), (2, 1, 2, 3));
    assert!(close(d.precision, 2.0 / 3.0, 1e-15) && close(d.recall, 0.5, 1e-15));
    // Nothing rejected: precision 1 (by definition), recall 0.
    let d = detection(&truth, &[true; 8]).unwrap();
    assert_eq!((d.precision, d.recall), (1.0, 0.0));
    // No outliers: recall 1 (by definition); rejecting one inlier gives precision 0.
    let d = detection(&[true; 3], &[true, false, true]).unwrap();
    assert_eq!((d.precision, d.recall, d.false_positives), (0.0, 1.0, 1));
    assert!(matches!(detection(&truth, &[true]), Err(Error::InvalidOptions(_))));
}

#[test]
fn poses_are_matched_by_id_and_mismatches_name_the_id_and_file() {
    let p = |x: f64| pose(x, 0.0, 0.0);
    let reference = [(0, p(0.0)), (1, p(1.0)), (2, p(2.0))];
    let estimate = [(2, p(2.5)), (0, p(0.5)), (1, p(1.5))];
    let m = match_by_id(&estimate, "est.g2o", &reference, "ref.g2o").unwrap();
    assert_eq!(m.ids, [0, 1, 2]);
    assert_eq!(m.estimate, [p(0.5), p(1.5), p(2.5)]);
    // A pure shift: ATE 0.
    let e = Evaluation::of(&m).unwrap();
    assert!(e.ate.translation_rmse < 1e-15 && close(e.ate.alignment.tx, -0.5, 1e-15));
    assert!(e.rpe.unwrap().translation_rmse < 1e-15);
    assert!(e.summary().contains("ATE (3 poses)"));

    let message = |r: cplsync::Result<cplsync::eval::Matched>| r.unwrap_err().to_string();
    let missing = message(match_by_id(&estimate[..2], "est.g2o", &reference, "ref.g2o"));
    assert_eq!(missing, "est.g2o: no pose for id 1 of ref.g2o");
    let extra = [(0, p(0.0)), (1, p(1.0)), (2, p(2.0)), (7, p(7.0))];
    assert_eq!(message(match_by_id(&extra, "est.g2o", &reference, "ref.g2o")), "est.g2o: pose 7 is not a pose of ref.g2o");
    let twice = [(0, p(0.0)), (0, p(1.0))];
    assert_eq!(message(match_by_id(&estimate, "est.g2o", &twice, "ref.g2o")), "ref.g2o: pose 0 is listed twice");
    assert!(ate(&[p(0.0)], &[]).is_err() && ate(&[], &[]).is_err());
}

#[test]
fn poses_files_in_different_orders_are_read_and_matched() {
    let dir = std::env::temp_dir().join(format!("cplsync-eval-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (est, reference) = (dir.join("est.g2o"), dir.join("ref.g2o"));
    std::fs::write(&est, "VERTEX_SE2 9 1 1 0\nVERTEX_SE2 4 0 1 0\nEDGE_SE2 4 9 1 0 0 1 0 0 1 0 1\n").unwrap();
    std::fs::write(&reference, "VERTEX_SE2 4 0 0 0\nVERTEX_SE2 9 1 0 0\n").unwrap();
    let m = read_matched(&est, &reference).unwrap();
    assert_eq!(m.ids, [4, 9]);
    assert_eq!(m.estimate, [pose(0.0, 1.0, 0.0), pose(1.0, 1.0, 0.0)]);
    std::fs::write(&reference, "VERTEX_SE2 4 0 0 0\nVERTEX_SE2 10 1 0 0\n").unwrap();
    match read_matched(&est, &reference) {
        Err(Error::InvalidGraph { source_name, message }) => {
            assert_eq!(source_name, est.display().to_string());
            assert!(message.contains("id 10") && message.contains("ref.g2o"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    let _ = std::fs::remove_dir_all(&dir);
}
