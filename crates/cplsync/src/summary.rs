//! Human-readable summaries of reports, shared by the command line and the Python package.

use std::fmt::Write as _;

use crate::base::Halt;
use crate::certify::CertifyReport;
use crate::model::chi2::{Chi2Gap, MinorantRule};
use crate::relaxation::optimizer::IterationRecord;
use crate::relaxation::staircase::Level;
use crate::solver::Report;

/// The bound part of a summary: absolute and relative bound, honest about objectives at the
/// round-off level (relative bound undefined) and about certificates whose bound is dominated
/// by round-off (relative bound above the usual 1e-4).
fn bound_text(bound: f64, relative: f64, objective: f64, round_off: f64) -> String {
    if objective <= round_off {
        format!(
            "{bound:.3e} absolute (relative bound undefined: the objective {objective:.3e} is at the \
             data's round-off level {round_off:.1e})"
        )
    } else {
        format!("{bound:.3e} ({relative:.2e} relative)")
    }
}

/// The verdict line's first words, with a warning when a certificate's relative bound is
/// large (the round-off term of the test dominated it).
fn verdict(certified: bool, relative: f64, objective: f64, round_off: f64, halted: Option<Halt>) -> String {
    match (certified, halted) {
        (_, Some(Halt::TimeLimit)) => {
            "NOT certified: stopped by the time limit (the best poses so far; nothing beyond the bounds above is proven)".into()
        }
        (_, Some(Halt::Interrupted)) => "NOT certified: interrupted".into(),
        (true, None) if objective > round_off && relative > 1e-2 => format!(
            "CERTIFIED only up to the data's round-off level {round_off:.1e} (WARNING: the bound is {relative:.2e} \
             of the objective: read it as an absolute bound)"
        ),
        (true, None) => "CERTIFIED globally optimal".into(),
        (false, None) => "NOT certified".into(),
    }
}

/// One line saying which objective was certified.
const MODEL_LINE: &str = "  objective model: isotropic (CPL-Sync/SE-Sync papers: kappa = 2 I33, tau = 2/tr(I_xy^-1)), \
     not the file's full-information chi-square";

/// The model line of a chi-square solve.
const CHI2_MODEL_LINE: &str = "  objective: the file's chi-square (g2o, full information); the certificate above is that of \
     its isotropic minorant f_m <= chi2, at the minorant's own optimum";

impl Chi2Gap {
    /// The chi-square lines of a summary: value, certified lower bound, gap and its split.
    pub fn summary(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "  chi-square {:.10}   certified lower bound {:.10}   gap <= {}",
            self.chi2,
            self.lower_bound,
            bound_text(self.gap, self.relative_gap, self.chi2, self.round_off_level)
        );
        let rule = match self.rule {
            Some(MinorantRule::Scaled) => "scaled",
            Some(MinorantRule::Adapted) => "adapted",
            None => "no",
        };
        let _ = writeln!(
            s,
            "    gap = angle term {:.3e} + dropped information {:.3e} + minorant {:.3e}; bound of the {rule} minorant{}",
            self.angle_term,
            self.dropped_information,
            self.minorant_gap,
            if self.minorant_certified { " (certified at its optimum)" } else { " (valid; the minorant was not certified at its optimum)" }
        );
        if self.refine_iterations > 0 {
            let _ = writeln!(
                s,
                "    refined from chi-square {:.6e} in {} Levenberg-Marquardt steps ({:.4} s; minorants {:.4} s)",
                self.start_chi2, self.refine_iterations, self.refine_seconds, self.minorant_seconds
            );
        }
        s
    }
}

/// The `-v` line of a staircase level that has ended (no line ending): rank, final cost and
/// gradient, iterations, why the trust region stopped, and the verification's outcome.
pub fn level_line(level: &Level) -> String {
    format!(
        "rank {}: cost {:.12e}, |grad| {:.2e} (tol {:.2e}), {} iterations / {} tCG, stop {:?}, \
         lambda_min {:.3e}, {}",
        level.rank,
        level.cost,
        level.gradient_norm,
        level.gradient_tolerance,
        level.iterations,
        level.inner_iterations,
        level.stop,
        level.lambda_min,
        if level.psd { "S >= -eta I proven" } else { "not PSD" }
    )
}

/// The `-v` line of trust-region iteration `iteration` (counted from 1 within its level) with
/// record `it` (no line ending).
pub fn iteration_line(iteration: usize, it: &IterationRecord) -> String {
    format!(
        "    it {:3}: f {:.12e} |grad| {:.2e} radius {:.2e} tCG {:3} ({:?}) rho {:+.3} {}",
        iteration,
        it.cost,
        it.gradient_norm,
        it.radius,
        it.inner_iterations,
        it.inner_stop,
        it.rho,
        if it.accepted { "accepted" } else { "rejected" }
    )
}

/// The first line of a summary: `name`, `[n, m, landmarks, observations, priors]`, and whether
/// the poses are in the world frame (priors).
fn counts_line(name: &str, [n, m, landmarks, observations, priors]: [usize; 5], world_frame: bool) -> String {
    let mut line = format!("{name}: n = {n}, m = {m}");
    if landmarks > 0 || observations > 0 {
        let _ = write!(line, ", {landmarks} landmarks ({observations} observations)");
    }
    if world_frame {
        let _ = write!(line, ", {priors} priors (poses in the world frame)");
    }
    line
}

impl Report {
    /// A short summary: bounds, certificate, timings; with `verbose`, first the lines of every
    /// staircase level in the order they happened (as the CLI's `-v` streams them): each
    /// trust-region iteration ([`iteration_line`]), then the level's own line ([`level_line`]).
    /// `name` names the input.
    pub fn summary(&self, name: &str, verbose: bool) -> String {
        let mut s = String::new();
        if verbose {
            for level in &self.levels {
                for (k, it) in level.trace.iter().enumerate() {
                    let _ = writeln!(s, "{}", iteration_line(k + 1, it));
                }
                let _ = writeln!(s, "{}", level_line(level));
            }
        }
        let _ = writeln!(s, "{}", counts_line(name, [self.n, self.m, self.landmarks, self.observations, self.priors], self.world_frame));
        let _ = writeln!(
            s,
            "  objective {:.10}   lower bound {:.10}   dual bound {:.10}",
            self.objective, self.lower_bound, self.dual_bound
        );
        let _ = writeln!(
            s,
            "  suboptimality <= {}   lambda_min {:.3e} (proven >= {:.3e}, eta {:.2e})",
            bound_text(self.suboptimality_bound, self.relative_suboptimality_bound, self.objective, self.round_off_level),
            self.lambda_min,
            self.lambda_min_lower_bound,
            self.eta
        );
        let _ = writeln!(
            s,
            "  {}   rank {}{}, {} iterations ({} tCG)",
            verdict(self.certified, self.relative_suboptimality_bound, self.objective, self.round_off_level, self.halted),
            self.rank,
            if self.relaxation == crate::Relaxation::Matrix { " (matrix relaxation)" } else { "" },
            self.iterations,
            self.inner_iterations
        );
        match &self.chi2_gap {
            Some(gap) => {
                let _ = writeln!(s, "{CHI2_MODEL_LINE}");
                s.push_str(&gap.summary());
            }
            None => {
                let _ = writeln!(s, "{MODEL_LINE}");
                let _ = writeln!(s, "  chi-square of these poses (g2o, full information): {:.10}", self.chi2);
            }
        }
        if let Some(robust) = &self.robust {
            s.push_str(&robust.summary());
        }
        let t = &self.timings;
        let _ = writeln!(
            s,
            "  seconds: read {:.4} build {:.4} init {:.4} optimize {:.4} verify {:.4} round {:.4} total {:.4}",
            t.read, t.build, t.init, t.optimize, t.verify, t.round, t.total
        );
        s
    }
}

impl crate::robust::RobustReport {
    /// The robust solve's lines of [`Report::summary`]: what was accepted, at which threshold,
    /// and what the certificate above is of.
    pub fn summary(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "  robust (truncated least squares, GNC): {} of {} edges accepted, {} rejected ({} known inliers); \
             the certificate above is of least squares on the accepted edges",
            self.accepted,
            self.accepted + self.rejected,
            self.rejected,
            self.known_inliers
        );
        let calibration = if self.noise_scale != 1.0 {
            format!(", found by the strict start at {:.4e} (noise scale {:.3e})", self.detection_threshold, self.noise_scale)
        } else {
            String::new()
        };
        let _ = writeln!(
            s,
            "  threshold r^2 <= {:.4}{calibration}; {} GNC solves, {} local-search moves, {} swaps, {}; TLS objective {:.10}",
            self.acceptance_threshold,
            self.iterations,
            self.local_moves,
            self.swap_moves,
            if self.steps_certified { "every step certified" } else { "NOT every step certified" },
            self.tls_objective
        );
        if !self.reconnected.is_empty() {
            let _ = writeln!(s, "  {} rejected edges kept to keep the graph connected", self.reconnected.len());
        }
        if !self.converged {
            let _ = writeln!(s, "  GNC did not converge: edges of weight >= 1/2 accepted");
        }
        if self.accepted_above_threshold + self.rejected_below_threshold > 0 {
            let _ = writeln!(
                s,
                "  at these poses {} accepted edges exceed the threshold, {} rejected edges meet it",
                self.accepted_above_threshold, self.rejected_below_threshold
            );
        }
        s
    }
}

impl CertifyReport {
    /// A short summary of the verdict; `name` names the graph and poses.
    pub fn summary(&self, name: &str) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "{}", counts_line(name, [self.n, self.m, self.landmarks, self.observations, self.priors], self.world_frame));
        let _ = writeln!(
            s,
            "  objective {:.10} ({:.10} with optimal translations)   dual bound {:.10}",
            self.objective, self.objective_optimal_translations, self.dual_bound
        );
        let _ = writeln!(
            s,
            "  stationarity |Sx| {:.3e} ({:.2e} relative)   lambda_min {:.3e} (proven >= {:.3e}, eta {:.2e})",
            self.stationarity, self.relative_stationarity, self.lambda_min, self.lambda_min_lower_bound, self.eta
        );
        let _ = writeln!(
            s,
            "  {}   gap <= {}",
            verdict(self.certified, self.relative_suboptimality_bound, self.objective, self.round_off_level, None),
            bound_text(self.suboptimality_bound, self.relative_suboptimality_bound, self.objective, self.round_off_level)
        );
        let _ = writeln!(s, "{MODEL_LINE}");
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn verdicts_never_show_a_large_relative_bound_as_a_plain_certificate() {
        // Certified with a bound of 27.5 times an objective above the round-off level.
        assert!(verdict(true, 27.5, 1.0, 0.5, None).contains("WARNING"));
        assert_eq!(verdict(true, 1e-7, 1.0, 0.5, None), "CERTIFIED globally optimal");
        // At the round-off level the relative bound is not printed as a number.
        let text = bound_text(3e-20, 1e20, 3e-40, 18.0);
        assert!(text.contains("relative bound undefined") && !text.contains("1.00e20"), "{text}");
        assert!(bound_text(1e-3, 1e-5, 100.0, 1e-9).contains("1.00e-5 relative"));
        assert!(verdict(false, 0.0, 1.0, 0.0, Some(Halt::TimeLimit)).contains("time limit"));
    }
}
