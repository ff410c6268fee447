//! Evaluating an estimate against a reference: trajectory errors (ATE, RPE) and the precision
//! and recall of an outlier detection.
//!
//! # Matching
//! Poses are matched by id ([`match_by_id`]): the two lists may give the ids in any order, but
//! must give the same ids.
//!
//! # Absolute trajectory error ([`ate`])
//! The estimate's positions $p_k$ are first aligned onto the reference's $q_k$ by the rigid
//! motion $(R(\varphi), t)$, without scale, that minimizes the translation error
//! $\sum_k \|R(\varphi)p_k + t - q_k\|^2$ (2D Horn / Umeyama in closed form): with the centroids
//! $\bar p, \bar q$ and the centred points $p_k' = p_k - \bar p$, $q_k' = q_k - \bar q$,
//! $$\varphi = \operatorname{atan2}\Big(\sum_k p_k' \times q_k',\ \sum_k p_k' \cdot q_k'\Big),
//! \qquad t = \bar q - R(\varphi)\bar p,$$
//! ($a \times b = a_x b_y - a_y b_x$; in complex numbers $\varphi = \arg\sum_k \overline{p_k'}\,q_k'$).
//! The alignment minimizes the translation error only: headings do not enter it. (When the
//! positions cannot fix $\varphi$, $\sum_k \overline{p_k'}\,q_k' = 0$ exactly, e.g. one pose, every
//! angle is optimal for them and $\varphi$ is the circular mean of $\theta^{\mathrm{ref}}_k - \theta^{\mathrm{est}}_k$.) Then
//! $$\mathrm{ATE}_t = \sqrt{\tfrac1n\sum_k\|R(\varphi)p_k + t - q_k\|^2}, \qquad
//! \mathrm{ATE}_\theta = \sqrt{\tfrac1n\sum_k \operatorname{wrap}(\theta^{\mathrm{est}}_k + \varphi - \theta^{\mathrm{ref}}_k)^2}$$
//! with $\operatorname{wrap}$ into $(-\pi, \pi]$ and angles in radians.
//!
//! # Relative pose error ([`rpe`])
//! Over the pairs of consecutive ids $(\mathrm{id}, \mathrm{id} + 1)$ both present, with
//! $\Delta_k = X_k^{-1}X_{k+1}$ (translation $R_k^{\mathsf T}(t_{k+1} - t_k)$, angle
//! $\theta_{k+1} - \theta_k$) of the estimate and of the reference:
//! $$\mathrm{RPE}_t = \sqrt{\operatorname{mean}\|t(\Delta^{\mathrm{est}}_k) - t(\Delta^{\mathrm{ref}}_k)\|^2},\qquad
//! \mathrm{RPE}_\theta = \sqrt{\operatorname{mean}\operatorname{wrap}(\theta(\Delta^{\mathrm{est}}_k) - \theta(\Delta^{\mathrm{ref}}_k))^2}.$$
//! It needs no alignment (relative poses do not depend on the gauge).
//!
//! # Outlier detection ([`detection`])
//! *Positive* means *outlier*: a true positive is an outlier the estimate rejects, a false
//! positive an inlier it rejects. Precision $= TP/(TP + FP)$ (the rejected edges that are
//! outliers), recall $= TP/(TP + FN)$ (the outliers that are rejected); precision is 1 when
//! nothing is rejected and recall is 1 when there is no outlier (nothing was wrongly kept).

use crate::base::c64;
use crate::error::{Error, Result};
use crate::model::chi2::wrap_angle;
use crate::model::graph::Pose;

/// Two pose lists matched by id: `estimate[k]` and `reference[k]` are the poses of `ids[k]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Matched {
    /// The ids, in the reference's order.
    pub ids: Vec<u64>,
    /// The estimate's poses, by position in `ids`.
    pub estimate: Vec<Pose>,
    /// The reference's poses, by position in `ids`.
    pub reference: Vec<Pose>,
}

/// The rigid motion that aligns the estimate onto the reference: a pose $p$ of the estimate
/// becomes $R(\theta)p + (t_x, t_y)$ with heading $\theta_p + \theta$.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Alignment {
    /// $\varphi$, radians.
    pub theta: f64,
    /// $t_x$.
    pub tx: f64,
    /// $t_y$.
    pub ty: f64,
}

impl Alignment {
    /// The pose `p` moved by the alignment.
    pub fn apply(&self, p: Pose) -> Pose {
        let t = c64::from_polar(1.0, self.theta) * p.translation() + c64::new(self.tx, self.ty);
        Pose { x: t.re, y: t.im, theta: wrap_angle(p.theta + self.theta) }
    }
}

/// The absolute trajectory error (module documentation).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Ate {
    /// Poses compared.
    pub poses: usize,
    /// $\mathrm{ATE}_t$, in the unit of the positions.
    pub translation_rmse: f64,
    /// $\mathrm{ATE}_\theta$, radians.
    pub rotation_rmse: f64,
    /// The alignment of the estimate onto the reference.
    pub alignment: Alignment,
}

/// The relative pose error over consecutive ids (module documentation).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Rpe {
    /// Pairs of consecutive ids compared.
    pub pairs: usize,
    /// $\mathrm{RPE}_t$.
    pub translation_rmse: f64,
    /// $\mathrm{RPE}_\theta$, radians.
    pub rotation_rmse: f64,
}

/// The confusion matrix of an outlier detection, positive = outlier (module documentation).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Detection {
    /// Outliers rejected.
    pub true_positives: usize,
    /// Inliers rejected.
    pub false_positives: usize,
    /// Outliers kept.
    pub false_negatives: usize,
    /// Inliers kept.
    pub true_negatives: usize,
    /// $TP/(TP + FP)$, 1 when nothing is rejected.
    pub precision: f64,
    /// $TP/(TP + FN)$, 1 when there is no outlier.
    pub recall: f64,
}

/// Everything `cplsync eval` reports.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Evaluation {
    /// The absolute trajectory error.
    pub ate: Ate,
    /// The relative pose error; `None` when no two consecutive ids are present.
    pub rpe: Option<Rpe>,
    /// The outlier detection, when labels were given.
    pub detection: Option<Detection>,
}

impl Evaluation {
    /// ATE and RPE of matched poses.
    ///
    /// # Errors
    /// Those of [`ate`] and [`rpe`].
    pub fn of(matched: &Matched) -> Result<Evaluation> {
        Ok(Evaluation {
            ate: ate(&matched.estimate, &matched.reference)?,
            rpe: rpe(&matched.estimate, &matched.reference, &matched.ids)?,
            detection: None,
        })
    }

    /// A few readable lines (each ends with a newline).
    pub fn summary(&self) -> String {
        let a = &self.ate;
        let mut s = format!(
            "ATE ({} poses): translation RMSE {:.6}, rotation RMSE {:.6} rad ({:.4} deg); alignment theta {:.6} rad, t ({:.6}, {:.6})\n",
            a.poses,
            a.translation_rmse,
            a.rotation_rmse,
            a.rotation_rmse.to_degrees(),
            a.alignment.theta,
            a.alignment.tx,
            a.alignment.ty
        );
        match &self.rpe {
            Some(r) => s += &format!(
                "RPE ({} consecutive pairs): translation RMSE {:.6}, rotation RMSE {:.6} rad ({:.4} deg)\n",
                r.pairs,
                r.translation_rmse,
                r.rotation_rmse,
                r.rotation_rmse.to_degrees()
            ),
            None => s += "RPE: no two consecutive ids\n",
        }
        if let Some(d) = &self.detection {
            s += &format!(
                "outliers (positive = outlier, {} edges): TP {}, FP {}, FN {}, TN {}; precision {:.4}, recall {:.4}\n",
                d.true_positives + d.false_positives + d.false_negatives + d.true_negatives,
                d.true_positives,
                d.false_positives,
                d.false_negatives,
                d.true_negatives,
                d.precision,
                d.recall
            );
        }
        s
    }
}

/// Matches `estimate` and `reference` (`(id, pose)` lists, e.g. from [`crate::io::read_poses`])
/// by id, in the reference's order. The names (file names) are used in errors.
///
/// # Errors
/// [`Error::InvalidGraph`] naming the file and the id when an id is listed twice in one list,
/// an id of the reference is missing in the estimate, or one of the estimate is missing in the
/// reference.
pub fn match_by_id(estimate: &[(u64, Pose)], estimate_name: &str, reference: &[(u64, Pose)], reference_name: &str) -> Result<Matched> {
    let error = |source_name: &str, message: String| Error::InvalidGraph { source_name: source_name.to_string(), message };
    let mut by_id = std::collections::HashMap::with_capacity(estimate.len());
    for &(id, pose) in estimate {
        if by_id.insert(id, pose).is_some() {
            return Err(error(estimate_name, format!("pose {id} is listed twice")));
        }
    }
    let mut seen = std::collections::HashSet::with_capacity(reference.len());
    let mut matched = Matched { ids: Vec::with_capacity(reference.len()), estimate: Vec::new(), reference: Vec::new() };
    for &(id, pose) in reference {
        if !seen.insert(id) {
            return Err(error(reference_name, format!("pose {id} is listed twice")));
        }
        let Some(&est) = by_id.get(&id) else {
            return Err(error(estimate_name, format!("no pose for id {id} of {reference_name}")));
        };
        matched.ids.push(id);
        matched.estimate.push(est);
        matched.reference.push(pose);
    }
    if let Some(&(id, _)) = estimate.iter().find(|(id, _)| !seen.contains(id)) {
        return Err(error(estimate_name, format!("pose {id} is not a pose of {reference_name}")));
    }
    Ok(matched)
}

/// Reads two poses files ([`crate::io::read_poses`]) and matches them ([`match_by_id`]).
///
/// # Errors
/// Those of [`crate::io::read_poses`] and [`match_by_id`].
pub fn read_matched(estimate: &std::path::Path, reference: &std::path::Path) -> Result<Matched> {
    let est = crate::io::read_poses(estimate)?;
    let reference_poses = crate::io::read_poses(reference)?;
    match_by_id(&est, &estimate.display().to_string(), &reference_poses, &reference.display().to_string())
}

/// Checks that two pose lists have the same, positive length and finite values.
fn check_pair(estimate: &[Pose], reference: &[Pose]) -> Result<()> {
    if estimate.len() != reference.len() {
        return Err(Error::InvalidOptions(format!(
            "{} estimated poses against {} reference poses",
            estimate.len(),
            reference.len()
        )));
    }
    if estimate.is_empty() {
        return Err(Error::InvalidOptions("no poses to compare".into()));
    }
    let finite = |p: &Pose| p.x.is_finite() && p.y.is_finite() && p.theta.is_finite();
    for (what, poses) in [("estimated", estimate), ("reference", reference)] {
        if let Some(k) = poses.iter().position(|p| !finite(p)) {
            return Err(Error::InvalidOptions(format!("{what} pose {k} is not finite")));
        }
    }
    Ok(())
}

/// The absolute trajectory error of `estimate` against `reference` (pose `k` of one against pose
/// `k` of the other) after the best rigid alignment (module documentation).
///
/// # Errors
/// [`Error::InvalidOptions`] for lists of different lengths, empty lists or non-finite poses.
pub fn ate(estimate: &[Pose], reference: &[Pose]) -> Result<Ate> {
    check_pair(estimate, reference)?;
    let n = estimate.len() as f64;
    let mean = |poses: &[Pose]| poses.iter().map(|p| p.translation()).sum::<c64>() / n;
    let (p_bar, q_bar) = (mean(estimate), mean(reference));
    let s: c64 = estimate
        .iter()
        .zip(reference)
        .map(|(p, q)| (p.translation() - p_bar).conj() * (q.translation() - q_bar))
        .sum();
    let theta = if s.re == 0.0 && s.im == 0.0 {
        let h: c64 = estimate.iter().zip(reference).map(|(p, q)| c64::from_polar(1.0, q.theta - p.theta)).sum();
        h.im.atan2(h.re)
    } else {
        s.im.atan2(s.re)
    };
    let t = q_bar - c64::from_polar(1.0, theta) * p_bar;
    let alignment = Alignment { theta, tx: t.re, ty: t.im };
    let (mut sum_t, mut sum_r) = (0.0, 0.0);
    for (p, q) in estimate.iter().zip(reference) {
        let a = alignment.apply(*p);
        sum_t += (a.translation() - q.translation()).norm_sqr();
        sum_r += wrap_angle(p.theta + theta - q.theta).powi(2);
    }
    Ok(Ate { poses: estimate.len(), translation_rmse: (sum_t / n).sqrt(), rotation_rmse: (sum_r / n).sqrt(), alignment })
}

/// The relative pose error over the consecutive ids of `ids` (`ids[k]` the id of
/// `estimate[k]` and `reference[k]`, in any order; module documentation); `None` when no id
/// and its successor are both present.
///
/// # Errors
/// [`Error::InvalidOptions`] for lists of different lengths (also `ids`), empty lists,
/// non-finite poses or an id listed twice.
pub fn rpe(estimate: &[Pose], reference: &[Pose], ids: &[u64]) -> Result<Option<Rpe>> {
    check_pair(estimate, reference)?;
    if ids.len() != estimate.len() {
        return Err(Error::InvalidOptions(format!("{} ids for {} poses", ids.len(), estimate.len())));
    }
    let mut position = std::collections::HashMap::with_capacity(ids.len());
    for (k, &id) in ids.iter().enumerate() {
        if position.insert(id, k).is_some() {
            return Err(Error::InvalidOptions(format!("pose {id} is listed twice")));
        }
    }
    let relative = |poses: &[Pose], a: usize, b: usize| {
        let (x, y) = (poses[a], poses[b]);
        (x.rotation().conj() * (y.translation() - x.translation()), y.theta - x.theta)
    };
    let (mut pairs, mut sum_t, mut sum_r) = (0usize, 0.0, 0.0);
    // In the order of `ids`, for reproducible sums.
    for (a, &id) in ids.iter().enumerate() {
        let Some(&b) = id.checked_add(1).and_then(|next| position.get(&next)) else { continue };
        let (te, he) = relative(estimate, a, b);
        let (tr, hr) = relative(reference, a, b);
        sum_t += (te - tr).norm_sqr();
        sum_r += wrap_angle(he - hr).powi(2);
        pairs += 1;
    }
    Ok((pairs > 0).then(|| Rpe {
        pairs,
        translation_rmse: (sum_t / pairs as f64).sqrt(),
        rotation_rmse: (sum_r / pairs as f64).sqrt(),
    }))
}

/// The confusion matrix of `estimated_inlier` against `truth_inlier` (per edge, true =
/// inlier; positive = outlier, module documentation).
///
/// # Errors
/// [`Error::InvalidOptions`] for lists of different lengths.
pub fn detection(truth_inlier: &[bool], estimated_inlier: &[bool]) -> Result<Detection> {
    if truth_inlier.len() != estimated_inlier.len() {
        return Err(Error::InvalidOptions(format!(
            "{} true labels against {} estimated labels",
            truth_inlier.len(),
            estimated_inlier.len()
        )));
    }
    let (mut tp, mut fp, mut fn_, mut tn) = (0, 0, 0, 0);
    for (&truth, &est) in truth_inlier.iter().zip(estimated_inlier) {
        match (truth, est) {
            (false, false) => tp += 1,
            (true, false) => fp += 1,
            (false, true) => fn_ += 1,
            (true, true) => tn += 1,
        }
    }
    let ratio = |a: usize, b: usize| if a + b == 0 { 1.0 } else { a as f64 / (a + b) as f64 };
    Ok(Detection {
        true_positives: tp,
        false_positives: fp,
        false_negatives: fn_,
        true_negatives: tn,
        precision: ratio(tp, fp),
        recall: ratio(tp, fn_),
    })
}
