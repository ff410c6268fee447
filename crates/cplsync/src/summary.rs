//! Human-readable summaries of reports, shared by the command line and the Python package.

use std::fmt::Write as _;

use crate::certify::CertifyReport;
use crate::solver::Report;

impl Report {
    /// A short summary: bounds, certificate, timings; with `verbose`, first one line per
    /// staircase level and one per trust-region iteration. `name` names the input.
    pub fn summary(&self, name: &str, verbose: bool) -> String {
        let mut s = String::new();
        if verbose {
            for level in &self.levels {
                let _ = writeln!(
                    s,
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
                );
                for (k, it) in level.trace.iter().enumerate() {
                    let _ = writeln!(
                        s,
                        "    it {:3}: f {:.12e} |grad| {:.2e} radius {:.2e} tCG {:3} ({:?}) rho {:+.3} {}",
                        k + 1,
                        it.cost,
                        it.gradient_norm,
                        it.radius,
                        it.inner_iterations,
                        it.inner_stop,
                        it.rho,
                        if it.accepted { "accepted" } else { "rejected" }
                    );
                }
            }
        }
        let _ = writeln!(s, "{name}: n = {}, m = {}", self.n, self.m);
        let _ = writeln!(
            s,
            "  objective {:.10}   lower bound {:.10}   dual bound {:.10}",
            self.objective, self.lower_bound, self.dual_bound
        );
        let _ = writeln!(
            s,
            "  suboptimality <= {:.3e} ({:.2e} relative)   lambda_min {:.3e} (proven >= {:.3e}, eta {:.2e})",
            self.suboptimality_bound,
            self.relative_suboptimality_bound,
            self.lambda_min,
            self.lambda_min_lower_bound,
            self.eta
        );
        let _ = writeln!(
            s,
            "  {}   rank {}{}, {} iterations ({} tCG)",
            if self.certified { "CERTIFIED globally optimal" } else { "NOT certified" },
            self.rank,
            if self.relaxation == crate::Relaxation::Matrix { " (matrix relaxation)" } else { "" },
            self.iterations,
            self.inner_iterations
        );
        let t = &self.timings;
        let _ = writeln!(
            s,
            "  seconds: read {:.4} build {:.4} init {:.4} optimize {:.4} verify {:.4} round {:.4} total {:.4}",
            t.read, t.build, t.init, t.optimize, t.verify, t.round, t.total
        );
        s
    }
}

impl CertifyReport {
    /// A short summary of the verdict; `name` names the graph and poses.
    pub fn summary(&self, name: &str) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "{name}: n = {}, m = {}", self.n, self.m);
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
            "  {}   gap <= {:.3e} ({:.2e} relative)",
            if self.certified { "CERTIFIED globally optimal" } else { "NOT certified" },
            self.suboptimality_bound,
            self.relative_suboptimality_bound
        );
        s
    }
}
