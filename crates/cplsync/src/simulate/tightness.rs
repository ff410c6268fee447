//! One trial of the tightness study (the paper's Fig. 3, Section VII-B): simulate a City graph
//! at a given angular RMSE and solve it with each relaxation, recording whether the relaxation
//! recovered the optimum exactly. `cplsync study tightness` (the CLI) runs the trials on a
//! thread pool and writes the tables and figures; the Python package runs the same trials on any
//! executor (`cplsync.study.tightness`, a cluster through dask). The outcome rules are in the
//! module doc of the CLI's `study.rs` and in the README.
//!
//! A trial depends only on its settings and on (rmse, trial): the seed is
//! [`trial_seed`]`(settings.seed, rmse, trial)` and every solve is single-threaded, so the same
//! trial gives the same numbers (except `seconds`) wherever it runs.

use std::time::Instant;

use crate::simulate::{kappa_from_angular_rmse, simulate_city, CityOptions};
use crate::{Error, Options, Relaxation};

/// Exact recovery: the paper's threshold on the relative suboptimality bound.
pub const EXACT_THRESHOLD: f64 = 1e-6;

/// The settings every trial of a study shares.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct TrialSettings {
    /// Poses per City graph.
    pub poses: usize,
    /// Grid nodes per side.
    pub grid: usize,
    /// Loop-closure probability.
    pub loop_probability: f64,
    /// Translational precision.
    pub tau: f64,
    /// The relaxations each graph is solved with, in this order.
    pub relaxations: Vec<Relaxation>,
    /// Highest staircase rank of each solve.
    pub max_rank: usize,
    /// Base seed; each (rmse, trial) derives its own from it ([`trial_seed`]).
    pub seed: u64,
}

/// One solve of one simulated graph.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Trial {
    pub rmse: f64,
    pub trial: usize,
    pub seed: u64,
    pub relaxation: Relaxation,
    pub kappa: f64,
    pub n: usize,
    pub m: usize,
    /// `exact`, `gap`, `unverified` or `error`.
    pub outcome: String,
    pub exact_recovery: bool,
    pub sdp_optimal: bool,
    #[serde(deserialize_with = "nan_if_null")]
    pub relative_gap: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub relative_gap_upper: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub rounded_objective: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub relaxed_objective: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub objective: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub relative_suboptimality_bound: f64,
    pub certified: bool,
    pub rank: usize,
    pub iterations: usize,
    pub seconds: f64,
    /// The message of a numerical failure (outcome `error`), else empty.
    pub error: String,
}

/// A float that JSON may hold as null: serde_json writes NaN and infinities (the bounds of a
/// failed solve) as null; they come back as NaN.
fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(<Option<f64> as serde::Deserialize>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// A well-mixed 64-bit function (SplitMix64's finalizer) for per-trial seeds.
pub fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of trial `trial` at angular RMSE `rmse` (micro-radian resolution, so that 0.1 and
/// 0.05 * 2 give the same graphs).
pub fn trial_seed(base: u64, rmse: f64, trial: usize) -> u64 {
    let micro = (rmse * 1e6).round() as u64;
    mix(mix(base ^ mix(micro)) ^ trial as u64)
}

/// Checks an angular RMSE of the study: in (0, 1.8) rad.
pub fn check_rmse(rmse: f64) -> Result<(), Error> {
    if rmse > 0.0 && rmse < 1.8 {
        Ok(())
    } else {
        Err(Error::InvalidOptions(format!("angular RMSEs must be in (0, 1.8) rad (got {rmse})")))
    }
}

/// Simulates trial `trial` at angular RMSE `rmse` and solves it with each of the settings'
/// relaxations (one row each, in their order; each solve single-threaded). A numerical failure
/// of a solve is recorded in its row (outcome `error`); bad settings (input errors) are
/// returned as errors.
pub fn run_trial(settings: &TrialSettings, rmse: f64, trial: usize) -> Result<Vec<Trial>, Error> {
    check_rmse(rmse)?;
    if settings.relaxations.is_empty() {
        return Err(Error::InvalidOptions("a tightness trial needs at least one relaxation".into()));
    }
    let seed = trial_seed(settings.seed, rmse, trial);
    let kappa = kappa_from_angular_rmse(rmse);
    let sim = simulate_city(&CityOptions {
        grid: settings.grid,
        poses: settings.poses,
        loop_probability: settings.loop_probability,
        tau: settings.tau,
        kappa,
        seed,
    })?;
    let graph = &sim.graph;
    let mut rows = Vec::new();
    for &relaxation in &settings.relaxations {
        let options = Options { relaxation, max_rank: settings.max_rank, threads: Some(1), ..Options::default() };
        let clock = Instant::now();
        let mut row = Trial {
            rmse,
            trial,
            seed,
            relaxation,
            kappa,
            n: graph.n(),
            m: graph.m(),
            outcome: String::new(),
            exact_recovery: false,
            sdp_optimal: false,
            relative_gap: f64::NAN,
            relative_gap_upper: f64::NAN,
            rounded_objective: f64::NAN,
            relaxed_objective: f64::NAN,
            objective: f64::NAN,
            relative_suboptimality_bound: f64::NAN,
            certified: false,
            rank: 0,
            iterations: 0,
            seconds: 0.0,
            error: String::new(),
        };
        match crate::solve(graph, &options) {
            Ok(solution) => {
                let r = &solution.report;
                let sdp_optimal = r.levels.last().is_some_and(|l| l.psd);
                let gap = (r.rounded_objective - r.lower_bound) / r.lower_bound;
                let gap_upper = (r.rounded_objective - r.dual_bound) / r.dual_bound;
                let exact = if sdp_optimal { gap < EXACT_THRESHOLD } else { gap_upper < EXACT_THRESHOLD };
                row.outcome = if exact {
                    "exact"
                } else if gap >= EXACT_THRESHOLD {
                    "gap"
                } else {
                    "unverified"
                }
                .into();
                row.exact_recovery = exact;
                row.sdp_optimal = sdp_optimal;
                row.relative_gap = gap;
                row.relative_gap_upper = gap_upper;
                row.rounded_objective = r.rounded_objective;
                row.relaxed_objective = r.lower_bound;
                row.objective = r.objective;
                row.relative_suboptimality_bound = r.relative_suboptimality_bound;
                row.certified = r.certified;
                row.rank = r.rank;
                row.iterations = r.iterations;
            }
            // Bad settings (e.g. a relaxation that is not available) stop the study.
            Err(e) if e.is_input_error() => return Err(e),
            Err(e) => {
                row.outcome = "error".into();
                row.error = e.to_string();
            }
        }
        row.seconds = clock.elapsed().as_secs_f64();
        rows.push(row);
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_depend_only_on_rmse_and_trial() {
        assert_eq!(trial_seed(0, 0.1, 3), trial_seed(0, 0.05 * 2.0, 3));
        assert_ne!(trial_seed(0, 0.1, 3), trial_seed(0, 0.1, 4));
        assert_ne!(trial_seed(0, 0.1, 3), trial_seed(0, 0.15, 3));
        assert_ne!(trial_seed(0, 0.1, 3), trial_seed(1, 0.1, 3));
    }

    #[test]
    fn a_trial_is_reproducible_and_rejects_bad_settings() {
        let settings = TrialSettings {
            poses: 60,
            grid: 4,
            loop_probability: 0.1,
            tau: 88.89,
            relaxations: vec![Relaxation::Complex, Relaxation::Matrix],
            max_rank: 10,
            seed: 7,
        };
        let a = run_trial(&settings, 0.05, 1).unwrap();
        let b = run_trial(&settings, 0.05, 1).unwrap();
        assert_eq!(a.len(), 2);
        assert_eq!(a[0].relaxation, Relaxation::Complex);
        assert_eq!(a[0].outcome, "exact");
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(Trial { seconds: 0.0, ..x.clone() }, Trial { seconds: 0.0, ..y.clone() });
        }
        assert!(matches!(run_trial(&settings, 2.0, 0), Err(Error::InvalidOptions(_))));
        let none = TrialSettings { relaxations: vec![], ..settings };
        assert!(matches!(run_trial(&none, 0.1, 0), Err(Error::InvalidOptions(_))));
    }
}
