//! `cplsync`: the command-line front end. A thin layer over the library: parse arguments, read,
//! solve, write safely, print a summary, map errors to exit codes (0 solved, 2 bad input, usage,
//! or a file that cannot be read or written, 3 not certified with `--require-certificate`,
//! 1 internal, 130 / 143 after SIGINT / SIGTERM).

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

mod bench;
mod eval;
mod outliers;
mod plot;
mod progress;
mod replay;
mod study;
mod study_chi2;
mod study_robust;

use clap::{Args, Parser, Subcommand};
use cplsync::model::ordering::OrderingChoice;
use cplsync::relaxation::staircase::Progress;
use cplsync::simulate::outliers::OutlierKind;
use cplsync::{io, summary, Error, Objective, Options, Rank1Preconditioner, Relaxation};

#[derive(Parser)]
#[command(name = "cplsync", version, about = "Certifiably correct planar pose-graph optimization (CPL-Sync)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Solve a pose graph (g2o or TORO 2D, detected from the content) to certified global optimality.
    Solve(SolveArgs),
    /// Decide whether given poses (e.g. from GTSAM, g2o, Ceres) are globally optimal for a graph,
    /// and if not, bound how far from optimal they are.
    Certify(CertifyArgs),
    /// Write the chordal initialization (the solver's starting point: chordal rotations with
    /// their optimal translations) as a g2o file, e.g. to start a local solver from it.
    Init(InitArgs),
    /// Benchmark: the paper's Table I for the given graphs (default: the bundled datasets),
    /// each run a separate process; medians of --runs; each row checked against the reference
    /// optimum of REFERENCE.tsv.
    Bench(BenchArgs),
    /// Generate synthetic pose graphs.
    #[command(subcommand)]
    Simulate(SimulateCommand),
    /// Draw a trajectory (odometry chain and loop closures, landmarks as dots, priors as crosses)
    /// as SVG or PNG, like the paper's Fig. 2; the title gives n, m, the objective of the drawn
    /// poses and whether they are certified globally optimal.
    Plot(PlotArgs),
    /// Studies over simulated graphs.
    #[command(subcommand)]
    Study(StudyCommand),
    /// Compare estimated poses with reference poses (ATE after alignment, RPE), and with labels
    /// the precision and recall of an outlier detection.
    Eval(eval::EvalArgs),
    /// Write the poses of a solution (e.g. `solve -o` output) as a trajectory for evaluation
    /// tools: TUM, KITTI or CSV, in increasing id order.
    Export(ExportArgs),
    /// Feed a graph pose by pose (increasing ids) to the incremental solver, updating and
    /// certifying at every loop closure (online use); one JSON line per update.
    Replay(replay::ReplayArgs),
}

#[derive(Args)]
struct InitArgs {
    /// Input pose graph; `-` reads standard input.
    input: PathBuf,
    /// The poses (VERTEX_SE2, original ids) followed by the input's edges (`-`: standard output).
    #[arg(short = 'o', long = "output", value_name = "OUT.g2o")]
    output: PathBuf,
}

#[derive(Args)]
struct PlotArgs {
    /// The pose graph (g2o or TORO).
    graph: PathBuf,
    /// Poses to draw: a g2o/TORO file with a vertex line for every id of GRAPH (e.g. the output
    /// of `cplsync solve -o`); its VERTEX_XY lines place GRAPH's landmarks (every one, or none:
    /// then each at its best position for the poses, as `certify` takes them). Default: GRAPH's
    /// own vertex estimates (VERTEX_SE2, VERTEX_XY).
    solution: Option<PathBuf>,
    /// The picture; the format follows the extension (.svg or .png). Written atomically.
    #[arg(short = 'o', long = "output", value_name = "FILE.svg|FILE.png")]
    output: PathBuf,
    /// Overlay a second trajectory (poses file like SOLUTION), e.g. the initial guess.
    #[arg(long, value_name = "OTHER")]
    compare: Option<PathBuf>,
    /// Do not run the certificate on the drawn poses (for huge graphs).
    #[arg(long)]
    no_certify: bool,
    /// Also draw every landmark observation as a thin segment from the observing pose to the
    /// landmark (landmarks are always drawn, as dots, and priors as crosses).
    #[arg(long)]
    observations: bool,
    /// Width in pixels (the height follows the trajectory's aspect ratio).
    #[arg(long, default_value_t = 1200, value_parser = clap::value_parser!(u32).range(300..=8000))]
    width: u32,
}

#[derive(Subcommand)]
enum StudyCommand {
    /// The paper's Fig. 3: exact recovery of the optimum from each relaxation on City graphs
    /// of growing angular noise. Writes trials.tsv/json, summary.tsv and the three panels.
    Tightness(TightnessArgs),
    /// The chi-square gap against noise anisotropy: City graphs with anisotropic, correlated
    /// Gaussian noise (information = inverse covariance), each solved with the default
    /// (isotropic) objective and with --objective chi2. Writes results.tsv, summary.md, gap.svg/.png.
    Chi2(Chi2StudyArgs),
    /// Truncated least squares against wrong loop closures: bundled graphs and simulated Cities
    /// x outlier kinds x rates x seeds; precision, recall, the clean objective at the returned
    /// poses, ATE, certificates, time. Writes results.tsv, summary.md, success.svg/.png.
    Robust(RobustStudyArgs),
}

#[derive(Args)]
struct RobustStudyArgs {
    /// A small, fast study for CI: intel and CSAIL and a 500-pose City, random and grouped
    /// outliers at rates 0.2 and 0.5, one seed (unless given explicitly).
    #[arg(long)]
    quick: bool,
    /// Bundled graphs (names of DATA/NAME.g2o), comma-separated [default:
    /// intel,CSAIL,MIT,M3500,city10000; --quick: intel,CSAIL].
    #[arg(long, value_delimiter = ',')]
    graphs: Option<Vec<String>>,
    /// Directory of the bundled graphs.
    #[arg(long, default_value = "data")]
    data: PathBuf,
    /// Simulated Cities (with ground truth) of these pose counts, comma-separated [default:
    /// 2000; --quick: 500]; 0 for none.
    #[arg(long, value_delimiter = ',')]
    cities: Option<Vec<usize>>,
    /// Outlier kinds, comma-separated (random, local, grouped) [default: all; --quick:
    /// random,grouped].
    #[arg(long, value_delimiter = ',')]
    kinds: Option<Vec<String>>,
    /// Outlier rates in [0, 1), comma-separated [default: 0.1,0.2,...,0.9; --quick: 0.2,0.5].
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    rates: Option<Vec<f64>>,
    /// Seeds per (graph, kind, rate) [default: 10; --quick: 1].
    #[arg(long)]
    seeds: Option<usize>,
    /// Base seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The robust solves' --weight-floor [default: the solve's, 1e-9].
    #[arg(long, value_name = "W", allow_hyphen_values = true)]
    weight_floor: Option<f64>,
    /// The robust solves' --latch-climbing.
    #[arg(long)]
    latch_climbing: bool,
    /// Output directory (created if missing).
    #[arg(short = 'o', long = "output", value_name = "DIR")]
    output: PathBuf,
}

#[derive(Args)]
struct Chi2StudyArgs {
    /// Poses per graph.
    #[arg(long, default_value_t = 2000)]
    poses: usize,
    /// Anisotropies A (forward / lateral translational variance), comma-separated, each
    /// finite and positive.
    #[arg(long, value_delimiter = ',', default_value = "1,2,5,10,30,100", allow_hyphen_values = true)]
    anisotropy: Vec<f64>,
    /// Correlations R of the lateral and angle errors, comma-separated, each in (-1, 1).
    #[arg(long, value_delimiter = ',', default_value = "0,0.5", allow_hyphen_values = true)]
    correlation: Vec<f64>,
    /// Seeds (graphs) per (anisotropy, correlation); seed k is --seed + k for every pair, so
    /// the pairs share paths, loop closures and normal draws.
    #[arg(long, default_value_t = 3)]
    seeds: usize,
    /// Base seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Grid nodes per side [default: ceil(sqrt(poses / 5)): 20 for 2000 poses].
    #[arg(long)]
    grid: Option<usize>,
    /// Loop-closure probability.
    #[arg(long = "loop-prob", default_value_t = 0.1)]
    loop_prob: f64,
    /// Translational precision tau (geometric mean of the two axes' inverse variances).
    #[arg(long, default_value_t = 88.89)]
    tau: f64,
    /// Angular RMSE in radians (the angle's variance is its square).
    #[arg(long, default_value_t = 0.05)]
    angular_rmse: f64,
    /// Output directory (created if missing).
    #[arg(short = 'o', long = "output", value_name = "DIR")]
    output: PathBuf,
}

#[derive(Args)]
struct TightnessArgs {
    /// A small, fast study for CI (3 RMSEs, 3 trials, 500 poses, unless given explicitly).
    #[arg(long)]
    quick: bool,
    /// Simulated graphs per RMSE [default: 50; --quick: 3].
    #[arg(long)]
    trials: Option<usize>,
    /// Angular RMSEs in radians, comma-separated [default: 0.05,0.1,...,0.35; --quick: 0.05,0.2,0.4].
    #[arg(long, value_delimiter = ',')]
    rmse: Option<Vec<f64>>,
    /// Poses per graph [default: 3000; --quick: 500].
    #[arg(long)]
    poses: Option<usize>,
    /// Grid nodes per side [default: ceil(sqrt(poses / 5)): 25 for 3000 poses, 10 for 500].
    #[arg(long)]
    grid: Option<usize>,
    /// Loop-closure probability.
    #[arg(long = "loop-prob", default_value_t = 0.1)]
    loop_prob: f64,
    /// Translational precision tau (88.89 = 0.15 m RMSE).
    #[arg(long, default_value_t = 88.89)]
    tau: f64,
    /// Relaxations to compare, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "complex,matrix", value_parser = ["complex", "matrix"])]
    relaxations: Vec<String>,
    /// Highest staircase rank (raised above solve's default so that noisy graphs reach a proven
    /// SDP optimum; trials that still do not are recorded as `unverified`).
    #[arg(long, default_value_t = 20)]
    max_rank: usize,
    /// Base seed; each (rmse, trial) derives its own from it.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Trials solved in parallel (each solve single-threaded) [default: all cores].
    #[arg(long)]
    jobs: Option<usize>,
    /// Run no trials: write the tables and panels of the trials in FILE (the trials.json of an
    /// earlier run, or of `python -m cplsync.study tightness` on a cluster), with its settings.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["quick", "trials", "rmse", "poses", "grid", "loop_prob", "tau", "relaxations", "max_rank", "seed", "jobs"])]
    from_trials: Option<PathBuf>,
    /// Output directory (created if missing).
    #[arg(short = 'o', long = "output", value_name = "DIR")]
    output: PathBuf,
}

#[derive(Args)]
struct BenchArgs {
    /// Graphs to run (default: every .g2o in the bundled data/ folder).
    files: Vec<PathBuf>,
    /// Runs per graph (medians are reported; at least 1).
    #[arg(long, default_value_t = 3, value_parser = parse_runs)]
    runs: usize,
    /// Output format.
    #[arg(long, default_value = "md", value_parser = ["md", "tsv", "json"])]
    format: String,
    /// Extra arguments passed to each `cplsync solve` run (e.g. `--solve-arg=--max-rank=4`).
    #[arg(long = "solve-arg", allow_hyphen_values = true)]
    solve_args: Vec<String>,
    /// Reference optima (tab-separated dataset, n, m, f_star; n = poses + landmarks, m = every
    /// measurement) to compare each row with, by file name [default: the REFERENCE.tsv beside
    /// each graph, where there is one].
    #[arg(long, value_name = "REFERENCE.tsv")]
    reference: Option<PathBuf>,
}

#[derive(Subcommand)]
enum SimulateCommand {
    /// The City datasets of the paper (Section VII-B): a rectilinear path on a square grid.
    City(CityArgs),
    /// One long loop: poses on a circle 1 m apart, odometry and one loop closure.
    Cycle(ShapeArgs),
    /// A long chain with few loop closures: a tail, then --loop-closures laps around a square.
    Chain(ShapeArgs),
    /// A star: every pose measured from one hub (a tree).
    Star(ShapeArgs),
    /// A grid: poses on a square lattice, each measured to its right and upper neighbours.
    Grid(ShapeArgs),
    /// Add wrong loop closures (random, local or grouped) to a graph, each inconsistent with
    /// its certified clean optimum, with the truth per edge.
    Outliers(outliers::OutliersArgs),
}

#[derive(Args)]
struct ShapeArgs {
    /// Number of poses (a grid takes the largest square at most this).
    #[arg(long, default_value_t = 10_000)]
    poses: usize,
    /// Laps of a chain around its square, each closing one loop.
    #[arg(long = "loop-closures", default_value_t = 1)]
    loop_closures: usize,
    /// Translational precision tau (per-axis variance 1/tau).
    #[arg(long, default_value_t = 100.0)]
    tau: f64,
    /// Rotational concentration kappa (von Mises; information I33 = kappa / 2).
    #[arg(long, default_value_t = 2000.0)]
    kappa: f64,
    #[command(flatten)]
    out: SimulationOutput,
}

/// The seed and outputs every simulator takes.
#[derive(Args)]
struct SimulationOutput {
    /// Random seed (the output is deterministic per seed).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output g2o file (vertices: dead-reckoned estimates).
    #[arg(short = 'o', long = "output", value_name = "FILE.g2o")]
    output: PathBuf,
    /// Also write the ground-truth poses (with the same edges) to this g2o file.
    #[arg(long, value_name = "TRUTH.g2o")]
    truth: Option<PathBuf>,
}

#[derive(Args)]
struct CityArgs {
    /// Grid nodes per side (1 m apart). Large N on a small grid makes many revisits.
    #[arg(long, default_value_t = 25)]
    grid: usize,
    /// Number of poses.
    #[arg(long, default_value_t = 3000)]
    poses: usize,
    /// Probability of a loop closure to each earlier non-consecutive pose at the same node.
    #[arg(long = "loop-prob", default_value_t = 0.1)]
    loop_prob: f64,
    /// Translational precision tau (per-axis variance 1/tau; 88.89 = 0.15 m RMSE).
    #[arg(long, default_value_t = 88.89)]
    tau: f64,
    /// Rotational concentration kappa (von Mises).
    #[arg(long, conflicts_with = "angular_rmse")]
    kappa: Option<f64>,
    /// Angular RMSE in radians instead of kappa [default: 0.05].
    #[arg(long)]
    angular_rmse: Option<f64>,
    /// Noise anisotropy A > 0: the forward (measurement frame x) translational variance over the
    /// lateral (y) one, geometric mean 1/tau. Other than 1, or with --correlation other than 0,
    /// the noise is Gaussian in g2o's error coordinates (angle variance from kappa) and the
    /// information is its inverse covariance; at the defaults it is the paper's noise.
    #[arg(long, default_value_t = 1.0, allow_hyphen_values = true)]
    anisotropy: f64,
    /// Correlation R in (-1, 1) of the lateral and angle errors (with Gaussian noise, see
    /// --anisotropy).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    correlation: f64,
    /// Landmarks ("trees", as CPL-SLAM's cityTrees datasets): K positions uniform on the grid,
    /// each observed (LANDMARK2 records, landmark ids 0..K of their own) from every pose within
    /// --landmark-range, with per-axis noise variance 1/tau (information diag(tau, tau)). A
    /// position no pose sees is re-drawn, so there are exactly K. 0: none (the graph is bitwise
    /// that without the option).
    #[arg(long, default_value_t = 0)]
    landmarks: usize,
    /// Observation range of the landmarks in grid cells (metres) [default: 2].
    #[arg(long, value_name = "R")]
    landmark_range: Option<f64>,
    #[command(flatten)]
    out: SimulationOutput,
}

#[derive(Args)]
struct CertifyArgs {
    /// The pose graph (g2o or TORO).
    graph: PathBuf,
    /// The poses to certify: a g2o/TORO file whose VERTEX_SE2 / VERTEX2 lines give a pose for
    /// every id of GRAPH (edge lines are ignored).
    solution: PathBuf,
    /// Write the verdict as JSON.
    #[arg(long, value_name = "REPORT.json")]
    report: Option<PathBuf>,
    /// Exit with code 3 when the poses are not certified (with `--objective chi2`: when the
    /// minorant giving the lower bound was not certified at its optimum).
    #[arg(long)]
    require_certificate: bool,
    /// isotropic: certify the poses for the papers' model; chi2: the certified gap of the poses
    /// on the file's own chi-square (full information matrices).
    #[arg(long, default_value = "isotropic", value_parser = ["isotropic", "chi2"])]
    objective: String,
}

#[derive(Args)]
struct ExportArgs {
    /// The poses: a g2o or TORO file whose VERTEX_SE2 / VERTEX2 lines give them (e.g. written
    /// by `solve -o`; other lines are ignored); `-` reads standard input.
    solution: PathBuf,
    /// The trajectory file (`-`: standard output; a regular file is replaced atomically).
    #[arg(short = 'o', long = "output", value_name = "FILE")]
    output: PathBuf,
    /// tum: `t x y z qx qy qz qw` (z = 0, quaternion from the yaw); kitti: the 3x4 row-major
    /// [R | t]; csv: `id,timestamp,x,y,theta` with a header.
    #[arg(long, value_parser = cplsync::io::trajectory::TrajectoryFormat::NAMES)]
    format: String,
    /// Times of the poses: `id time` per line (`#` comments allowed); every exported id needs
    /// one. Without it the TUM time is the id and the CSV timestamp is empty. Not with kitti.
    #[arg(long, value_name = "T.tsv")]
    timestamps: Option<PathBuf>,
}

#[derive(Args)]
struct SolveArgs {
    /// Input pose graph; `-` reads standard input.
    input: PathBuf,
    /// Write the optimized poses (VERTEX_SE2, original ids, full precision) followed by the
    /// input's edges to this g2o file (`-`: standard output; a regular file is replaced
    /// atomically, a device or FIFO written in place).
    #[arg(short = 'o', long = "output", value_name = "OUT.g2o")]
    output: Option<PathBuf>,
    /// Write the full report (bounds, certificate, timings, per-iteration traces) as JSON
    /// (`-`: standard output).
    #[arg(long, value_name = "REPORT.json")]
    report: Option<PathBuf>,
    /// Exit with code 3 (after writing the outputs) when the solution is not certified.
    #[arg(long)]
    require_certificate: bool,
    /// Print every trust-region iteration and staircase level to stderr as it ends.
    #[arg(short, long)]
    verbose: bool,
    /// First rank of the Riemannian staircase (at least 1).
    #[arg(long, default_value_t = Options::default().initial_rank, allow_hyphen_values = true)]
    rank: usize,
    /// Highest rank of the staircase (at least --rank; ranks above n + 1, 2n + 1 for the matrix
    /// relaxation, are clamped: at that rank every second-order critical point is optimal).
    #[arg(long, default_value_t = Options::default().max_rank, allow_hyphen_values = true)]
    max_rank: usize,
    /// Relative certificate tolerance (eta = max(TOL * f / n, floor)); finite and positive.
    #[arg(long, default_value_t = Options::default().eta_relative, allow_hyphen_values = true)]
    tolerance: f64,
    /// Threads for the sparse factorizations (default: all cores; more than the cores are
    /// clamped to the cores, with a warning).
    #[arg(long, allow_hyphen_values = true)]
    threads: Option<usize>,
    /// Relative gradient tolerance of each trust-region solve; finite and positive.
    #[arg(long, default_value_t = Options::default().gradient_tolerance, allow_hyphen_values = true)]
    gradient_tolerance: f64,
    /// Stop after this many seconds (wall clock) with the best poses so far: the outputs are
    /// written as usual, with an uncertified report (`halted: "time_limit"`).
    #[arg(long, value_name = "SECONDS", allow_hyphen_values = true)]
    time_limit: Option<f64>,
    /// Fill-reducing ordering: auto (METIS nested dissection from 50 000 poses), amd, nd.
    #[arg(long, default_value = "auto", value_parser = ["auto", "amd", "nd"])]
    ordering: String,
    /// Relaxation: complex (CPL-Sync, the default) or matrix (SE-Sync's real SDP, a baseline).
    #[arg(long, default_value = "complex", value_parser = ["complex", "matrix"])]
    relaxation: String,
    /// Preconditioner of the first level (rank 1): tangent (tangent coordinates, factored at
    /// the chordal rotations), complex ((Q + delta I)^-1, as at higher ranks), or auto (tangent
    /// from 4000 poses).
    #[arg(long, default_value = "auto", value_parser = ["auto", "tangent", "complex"])]
    preconditioner: String,
    /// Also draw the solution (trajectory and loop closures) to this .svg or .png file.
    #[arg(long, value_name = "FILE.svg|FILE.png")]
    plot: Option<PathBuf>,
    /// isotropic: the papers' model (kappa = 2 I33, tau = 2/tr(I_xy^-1)), certified; chi2: the
    /// file's own chi-square with the full information matrices, from a certified isotropic
    /// minorant refined by Levenberg-Marquardt, with a certified lower bound and gap.
    #[arg(long, default_value = "isotropic", value_parser = ["isotropic", "chi2"])]
    objective: String,
    /// none: least squares; tls: truncated least squares against wrong loop closures (GNC,
    /// every weighted step a certified solve; the certificate is of least squares on the
    /// accepted edges).
    #[arg(long, default_value = "none", value_parser = ["none", "tls"])]
    robust: String,
    /// With --robust tls: the threshold on each edge's whitened residual r^2 (chi-square units,
    /// 3 dof) [default: the chi-square(3) quantile of --inlier-probability].
    #[arg(long, value_name = "R2", allow_hyphen_values = true, conflicts_with = "inlier_probability")]
    inlier_threshold: Option<f64>,
    /// With --robust tls: the threshold as the probability that an inlier stays below it.
    #[arg(long, value_name = "P", allow_hyphen_values = true)]
    inlier_probability: Option<f64>,
    /// With --robust tls: edges never rejected: odometry (edges between consecutive ids), none,
    /// or a FILE of edge indices (0-based, one per line, or a labels file).
    #[arg(long, default_value = "odometry", value_name = "odometry|none|FILE")]
    known_inliers: String,
    /// With --robust tls: GNC at the threshold as given only (no strict second start).
    #[arg(long)]
    no_calibrate: bool,
    /// With --robust tls: edges whose GNC weight is at most W leave each weighted step's problem
    /// (and its fill). Larger is faster on graphs with many loop closures and risks losing
    /// long loops' inliers early (README: measured 1e-3 on the robust study) [default: 1e-9].
    #[arg(long, value_name = "W", allow_hyphen_values = true)]
    weight_floor: Option<f64>,
    /// With --robust tls: after a GNC step climbed the staircase and still was not certified,
    /// the rest of its pass stays at rank 1 (about twice as fast on M3500 with many outliers,
    /// and it can end in a wrong map; README: measured).
    #[arg(long)]
    latch_climbing: bool,
    /// With --robust tls: write per-edge labels as TSV (edge, from, to, inlier, weight).
    #[arg(long, value_name = "LABELS.tsv")]
    labels: Option<PathBuf>,
    /// With --robust tls and -o: write only the accepted edges.
    #[arg(long)]
    drop_outliers: bool,
    /// Also write the optimized poses as a trajectory (in the --format given; as `export`).
    #[arg(long, value_name = "FILE", requires = "format")]
    trajectory: Option<PathBuf>,
    /// With --trajectory: tum, kitti or csv.
    #[arg(long, requires = "trajectory", value_parser = cplsync::io::trajectory::TrajectoryFormat::NAMES)]
    format: Option<String>,
    /// With --trajectory: the poses' times (`id time` per line), as for `export --timestamps`.
    #[arg(long, value_name = "T.tsv", requires = "trajectory")]
    timestamps: Option<PathBuf>,
    /// Also write each pose's (and landmark's) marginal covariance at the optimum as TSV
    /// (`kind id xx xy xtheta yy ytheta thetatheta`; poses in their own frame, README
    /// "Covariances"). The model's, so not with --objective chi2; with --robust tls, of the
    /// least-squares problem on the accepted edges.
    #[arg(long, value_name = "FILE")]
    covariances: Option<PathBuf>,
}

fn main() -> ExitCode {
    install_signal_handlers();
    // One process, one job: freed memory is reused by the next phase instead of being
    // returned to the kernel and faulted in again (5-8 % of the CPU of a 10^4-pose solve;
    // peak RSS of a 10^6-pose City +3 %).
    cplsync::linalg::keep_freed_memory();
    let cli = Cli::parse();
    match cli.command {
        Command::Solve(args) => run_solve(&args),
        Command::Certify(args) => run_certify(&args),
        Command::Init(args) => run_init(&args),
        Command::Simulate(SimulateCommand::City(args)) => run_city(&args),
        Command::Simulate(SimulateCommand::Cycle(args)) => run_shape(cplsync::simulate::Shape::Cycle, &args),
        Command::Simulate(SimulateCommand::Chain(args)) => run_shape(cplsync::simulate::Shape::Chain, &args),
        Command::Simulate(SimulateCommand::Star(args)) => run_shape(cplsync::simulate::Shape::Star, &args),
        Command::Simulate(SimulateCommand::Grid(args)) => run_shape(cplsync::simulate::Shape::Grid, &args),
        Command::Simulate(SimulateCommand::Outliers(args)) => outliers::run(&args),
        Command::Bench(args) => run_bench(&args),
        Command::Plot(args) => run_plot(&args),
        Command::Study(StudyCommand::Tightness(args)) => run_tightness(&args),
        Command::Study(StudyCommand::Chi2(args)) => run_chi2_study(&args),
        Command::Study(StudyCommand::Robust(args)) => run_robust_study(&args),
        Command::Eval(args) => eval::run(&args),
        Command::Export(args) => run_export(&args),
        Command::Replay(args) => replay::run(&args),
    }
    .unwrap_or_else(|e| {
        eprintln!("cplsync: error: {e}");
        ExitCode::from(if e.is_input_error() || matches!(e, Error::Io { .. }) { 2 } else { 1 })
    })
}

/// Ends the process on SIGINT and SIGTERM with exit code 128 + the signal number (130, 143),
/// after removing the temporary files of the writes in progress: an interrupted run leaves
/// neither partial outputs nor `.NAME.tmp-*` files (outputs are only ever renamed into place
/// complete).
fn install_signal_handlers() {
    extern "C" fn on_signal(signal: libc::c_int) {
        io::remove_temp_files();
        // SAFETY: _exit is async-signal-safe; no destructor or atexit handler runs.
        unsafe { libc::_exit(128 + signal) }
    }
    for signal in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: a zeroed sigaction with a handler that only calls async-signal-safe functions
        // (`remove_temp_files` is documented so), with every signal blocked while it runs.
        unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            libc::sigfillset(&mut action.sa_mask);
            libc::sigaction(signal, &action, std::ptr::null_mut());
        }
    }
}

/// `--runs`: a positive count.
fn parse_runs(text: &str) -> Result<usize, String> {
    match text.parse::<usize>() {
        Ok(0) => Err("the benchmark needs at least 1 run".into()),
        Ok(runs) => Ok(runs),
        Err(e) => Err(e.to_string()),
    }
}

/// A usage error unless the output paths (by option name; `None` when not given) are pairwise
/// different files ([`io::same_destination`]): one output would replace the other.
fn check_distinct_outputs(outputs: &[(&str, Option<&PathBuf>)]) -> Result<(), Error> {
    let given: Vec<(&str, &PathBuf)> = outputs.iter().filter_map(|&(flag, path)| Some((flag, path?))).collect();
    for (k, &(flag_a, a)) in given.iter().enumerate() {
        for &(flag_b, b) in &given[k + 1..] {
            if io::same_destination(a, b) {
                let what = if a.as_os_str() == b.as_os_str() {
                    format!("{flag_a} and {flag_b} both name {}", a.display())
                } else {
                    format!("{flag_a} {} and {flag_b} {} are the same file", a.display(), b.display())
                };
                return Err(Error::InvalidOptions(format!("{what}: give each output its own file")));
            }
        }
    }
    Ok(())
}

/// `solve`'s options from its arguments, each checked against its range first so that an
/// error names the flag (the library's [`Options::check`] names its fields).
fn solve_options(args: &SolveArgs) -> Result<Options, Error> {
    let bad = |message: String| Err(Error::InvalidOptions(message));
    if args.rank < 1 {
        return bad(format!("--rank must be at least 1 (got {})", args.rank));
    }
    if args.max_rank < args.rank {
        return bad(format!("--max-rank must be at least --rank (got --max-rank {} with --rank {})", args.max_rank, args.rank));
    }
    for (flag, value) in [("--tolerance", args.tolerance), ("--gradient-tolerance", args.gradient_tolerance)] {
        if !(value.is_finite() && value > 0.0) {
            return bad(format!("{flag} must be finite and positive (got {value})"));
        }
    }
    if args.threads == Some(0) {
        return bad("--threads must be at least 1 (got 0)".into());
    }
    if let Some(limit) = args.time_limit {
        if !(limit.is_finite() && limit >= 0.0) {
            return bad(format!("--time-limit must be a finite, non-negative number of seconds (got {limit})"));
        }
    }
    let options = Options {
        objective: if args.objective == "chi2" { Objective::Chi2 } else { Objective::Isotropic },
        relaxation: if args.relaxation == "matrix" { Relaxation::Matrix } else { Relaxation::Complex },
        initial_rank: args.rank,
        max_rank: args.max_rank,
        eta_relative: args.tolerance,
        gradient_tolerance: args.gradient_tolerance,
        threads: args.threads,
        time_limit: args.time_limit,
        rank1_preconditioner: match args.preconditioner.as_str() {
            "tangent" => Rank1Preconditioner::Tangent,
            "complex" => Rank1Preconditioner::Complex,
            _ => Rank1Preconditioner::Auto,
        },
        ordering: match args.ordering.as_str() {
            "amd" => OrderingChoice::Amd,
            "nd" => OrderingChoice::NestedDissection,
            _ => OrderingChoice::Auto,
        },
        robust: robust_options(args)?,
        ..Options::default()
    };
    Ok(if args.verbose { options.with_progress(print_progress) } else { options })
}

/// The robust options of `solve` (a `--known-inliers FILE` is read with the graph, by
/// [`known_inliers_file`]).
fn robust_options(args: &SolveArgs) -> Result<cplsync::Robust, Error> {
    let bad = |message: String| Err(Error::InvalidOptions(message));
    let robust_flags = [
        ("--inlier-threshold", args.inlier_threshold.is_some()),
        ("--inlier-probability", args.inlier_probability.is_some()),
        ("--known-inliers", args.known_inliers != "odometry"),
        ("--no-calibrate", args.no_calibrate),
        ("--weight-floor", args.weight_floor.is_some()),
        ("--latch-climbing", args.latch_climbing),
        ("--labels", args.labels.is_some()),
        ("--drop-outliers", args.drop_outliers),
    ];
    if args.robust != "tls" {
        if let Some((flag, _)) = robust_flags.iter().find(|(_, given)| *given) {
            return bad(format!("{flag} needs --robust tls"));
        }
        return Ok(cplsync::Robust::None);
    }
    if args.drop_outliers && args.output.is_none() {
        return bad("--drop-outliers needs -o".into());
    }
    let threshold = match (args.inlier_threshold, args.inlier_probability) {
        (Some(t), _) if !(t.is_finite() && t > 0.0) => return bad(format!("--inlier-threshold must be finite and positive (got {t})")),
        (Some(t), _) => t,
        (None, Some(p)) => match cplsync::robust::residual::chi2_3_quantile(p) {
            Some(t) => t,
            None => return bad(format!("--inlier-probability must be strictly between 0 and 1 (got {p})")),
        },
        (None, None) => cplsync::robust::residual::default_threshold(),
    };
    let known_inliers = match args.known_inliers.as_str() {
        "odometry" => cplsync::KnownInliers::Odometry,
        "none" => cplsync::KnownInliers::None,
        _ => cplsync::KnownInliers::Edges(Vec::new()),
    };
    let weight_floor = weight_floor(args.weight_floor)?;
    Ok(cplsync::Robust::Tls(cplsync::TlsOptions { threshold, known_inliers, calibrate: !args.no_calibrate, weight_floor, latch_climbing: args.latch_climbing, ..Default::default() }))
}

/// `--weight-floor` of `solve` and `study robust`: the given value, checked to be in (0, 1),
/// or the library's default.
fn weight_floor(given: Option<f64>) -> Result<f64, Error> {
    match given {
        None => Ok(cplsync::TlsOptions::default().weight_floor),
        Some(w) if w > 0.0 && w < 1.0 => Ok(w),
        Some(w) => Err(Error::InvalidOptions(format!("--weight-floor must be strictly between 0 and 1 (got {w})"))),
    }
}

/// `--known-inliers FILE`: the edge list, read once the graph (its edge count) is known.
fn known_inliers_file(args: &SolveArgs, options: &mut Options, m: usize) -> Result<(), Error> {
    if let cplsync::Robust::Tls(tls) = &mut options.robust {
        if let cplsync::KnownInliers::Edges(list) = &mut tls.known_inliers {
            *list = io::labels::read_edge_list(Path::new(&args.known_inliers), m)?;
        }
    }
    Ok(())
}

/// `solve -v`: prints each trust-region iteration and each staircase level to stderr as it
/// ends, one flushed line each (the formats of [`cplsync::Report::summary`]'s verbose part).
fn print_progress(event: &Progress) {
    let line = match event {
        Progress::Iteration { iteration, record, .. } => summary::iteration_line(*iteration, record),
        Progress::Level(level) => summary::level_line(level),
    };
    let mut stderr = std::io::stderr().lock();
    let _ = writeln!(stderr, "{line}");
    let _ = stderr.flush();
}

/// Warns when `--threads` asks for more threads than the machine has cores (the library uses
/// the cores: [`cplsync::solver::effective_threads`]).
fn warn_about_threads(requested: Option<usize>) {
    let cores = cplsync::solver::available_cores();
    if let Some(threads) = requested.filter(|&t| t > cores) {
        let plural = if cores == 1 { "" } else { "s" };
        eprintln!("cplsync: warning: --threads {threads}: this machine has {cores} core{plural}; using {cores}");
    }
}

fn write_json(path: &Path, value: &serde_json::Value) -> Result<(), Error> {
    io::write_atomic(path, |w| {
        serde_json::to_writer_pretty(&mut *w, value)
            .map_err(|e| Error::Io { path: path.to_path_buf(), source: e.into() })?;
        writeln!(w).map_err(|e| Error::Io { path: path.to_path_buf(), source: e })
    })
}

fn run_bench(args: &BenchArgs) -> Result<ExitCode, Error> {
    let files = if args.files.is_empty() {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data");
        let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
            .map_err(|e| Error::Io { path: dir.clone(), source: e })?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "g2o"))
            .collect();
        v.sort();
        v
    } else {
        args.files.clone()
    };
    let rows = bench::bench(&files, args.runs, &args.solve_args, args.reference.as_deref(), true)?;
    print!("{}", bench::format(&rows, &args.format));
    Ok(ExitCode::SUCCESS)
}

fn run_city(args: &CityArgs) -> Result<ExitCode, Error> {
    args.out.check()?;
    let kappa = match (args.kappa, args.angular_rmse) {
        (Some(k), _) => k,
        (None, r) => {
            let r = r.unwrap_or(0.05);
            if !(r > 0.0 && r < 1.8) {
                return Err(Error::InvalidOptions(format!("--angular-rmse must be in (0, 1.8) rad (got {r})")));
            }
            cplsync::simulate::kappa_from_angular_rmse(r)
        }
    };
    let opts = cplsync::simulate::CityOptions {
        grid: args.grid,
        poses: args.poses,
        loop_probability: args.loop_prob,
        tau: args.tau,
        kappa,
        seed: args.out.seed,
    };
    if args.landmark_range.is_some() && args.landmarks == 0 {
        return Err(Error::InvalidOptions("--landmark-range needs --landmarks K with K > 0".into()));
    }
    let landmarks = cplsync::simulate::CityLandmarks {
        landmarks: args.landmarks,
        landmark_range: args.landmark_range.unwrap_or(cplsync::simulate::CityLandmarks::default().landmark_range),
    };
    let noise = cplsync::simulate::CityNoise::from_anisotropy(args.anisotropy, args.correlation);
    let sim = cplsync::simulate::simulate_city_with_landmarks(&opts, noise, &landmarks)?;
    if sim.truth_landmarks.is_empty() {
        args.out.write(&sim)?;
    } else {
        // The output's landmarks at their dead-reckoned vertices, the truth's at their true
        // positions.
        let initial: Vec<cplsync::Pose> =
            sim.graph.initial().iter().map(|p| p.unwrap_or(cplsync::Pose::IDENTITY)).collect();
        io::write_atomic(&args.out.output, |w| io::write_g2o(&sim.graph, &initial, w))?;
        if let Some(path) = &args.out.truth {
            io::write_atomic(path, |w| io::write_g2o_with_landmarks(&sim.graph, &sim.truth, &sim.truth_landmarks, w))?;
        }
    }
    let trees = if sim.truth_landmarks.is_empty() {
        String::new()
    } else {
        format!(
            ", {} landmarks ({} observations, range {})",
            sim.graph.landmark_count(),
            sim.graph.observations().len(),
            landmarks.landmark_range
        )
    };
    let noise = match noise {
        cplsync::simulate::CityNoise::Paper => String::new(),
        cplsync::simulate::CityNoise::Gaussian { anisotropy, correlation } => {
            format!(", Gaussian noise: anisotropy {anisotropy}, correlation {correlation}")
        }
    };
    eprintln!(
        "city: n = {}, m = {} ({} loop closures){trees}, grid {}x{}, tau {}, kappa {:.6} ({:.4} rad RMSE){noise}, seed {}",
        sim.graph.n(),
        sim.graph.m(),
        sim.graph.m() + 1 - sim.graph.n(),
        args.grid,
        args.grid,
        args.tau,
        kappa,
        cplsync::simulate::angular_rmse(kappa),
        args.out.seed
    );
    Ok(ExitCode::SUCCESS)
}

impl SimulationOutput {
    /// Checks before any work that the outputs are distinct and writable.
    fn check(&self) -> Result<(), Error> {
        check_distinct_outputs(&[("-o", Some(&self.output)), ("--truth", self.truth.as_ref())])?;
        for path in [Some(&self.output), self.truth.as_ref()].into_iter().flatten() {
            io::check_writable(path)?;
        }
        Ok(())
    }

    /// Writes a simulated graph (its vertex estimates), and its ground truth if asked.
    fn write(&self, sim: &cplsync::simulate::Simulation) -> Result<(), Error> {
        let initial: Vec<cplsync::Pose> =
            sim.graph.initial().iter().map(|p| p.unwrap_or(cplsync::Pose::IDENTITY)).collect();
        io::write_atomic(&self.output, |w| io::write_g2o(&sim.graph, &initial, w))?;
        if let Some(path) = &self.truth {
            io::write_atomic(path, |w| io::write_g2o(&sim.graph, &sim.truth, w))?;
        }
        Ok(())
    }
}

fn run_shape(shape: cplsync::simulate::Shape, args: &ShapeArgs) -> Result<ExitCode, Error> {
    args.out.check()?;
    let opts = cplsync::simulate::ShapeOptions {
        shape,
        poses: args.poses,
        loop_closures: args.loop_closures,
        tau: args.tau,
        kappa: args.kappa,
        seed: args.out.seed,
    };
    let sim = cplsync::simulate::simulate_shape(&opts)?;
    args.out.write(&sim)?;
    eprintln!(
        "{}: n = {}, m = {}, tau {}, kappa {}, seed {}",
        format!("{shape:?}").to_lowercase(),
        sim.graph.n(),
        sim.graph.m(),
        args.tau,
        args.kappa,
        args.out.seed
    );
    Ok(ExitCode::SUCCESS)
}

/// The poses of `file` (vertex lines) for every id of `graph`, by internal index: an error
/// names an id of `file` that is not in the graph, or an id of the graph that `file` lacks.
fn poses_from_file(graph: &cplsync::PoseGraph, graph_path: &Path, file: &Path) -> Result<Vec<cplsync::Pose>, Error> {
    let given = io::read_poses(file)?;
    let name = file.display().to_string();
    let mut poses: Vec<Option<cplsync::Pose>> = vec![None; graph.n()];
    for (id, pose) in given {
        match graph.index_of(id) {
            Some(k) => poses[k] = Some(pose),
            None => {
                return Err(Error::InvalidGraph {
                    source_name: name,
                    message: format!("pose {id} is not a pose of {}", graph_path.display()),
                })
            }
        }
    }
    poses
        .iter()
        .zip(graph.ids())
        .map(|(p, id)| {
            p.ok_or_else(|| Error::InvalidGraph {
                source_name: name.clone(),
                message: format!("no pose for id {id} of {}", graph_path.display()),
            })
        })
        .collect()
}

/// The landmark positions of `file` (`VERTEX_XY` lines) for every landmark of `graph`, by
/// internal landmark index; `None` when the file has none (then the best positions for the
/// poses are used). A file that gives some landmarks but not all, or one the graph lacks, is an
/// error naming it.
fn landmarks_from_file(graph: &cplsync::PoseGraph, graph_path: &Path, file: &Path) -> Result<Option<Vec<(f64, f64)>>, Error> {
    let given = io::read_landmark_positions(file)?;
    if given.is_empty() || graph.landmark_count() == 0 {
        return Ok(None);
    }
    let name = file.display().to_string();
    let mut out: Vec<Option<(f64, f64)>> = vec![None; graph.landmark_count()];
    for (id, p) in given {
        match graph.landmark_index_of(id) {
            Some(k) => out[k] = Some(p),
            None => {
                return Err(Error::InvalidGraph {
                    source_name: name,
                    message: format!("landmark {id} is not a landmark of {}", graph_path.display()),
                })
            }
        }
    }
    out.iter()
        .zip(graph.landmark_ids())
        .map(|(p, id)| {
            p.ok_or_else(|| Error::InvalidGraph {
                source_name: name.clone(),
                message: format!(
                    "no position for landmark {id} of {} (give every landmark a VERTEX_XY line, or none)",
                    graph_path.display()
                ),
            })
        })
        .collect::<Result<Vec<_>, Error>>()
        .map(Some)
}

/// The graph's own vertex estimates, which must cover every id.
fn graph_estimates(graph: &cplsync::PoseGraph, graph_path: &Path) -> Result<Vec<cplsync::Pose>, Error> {
    graph
        .initial()
        .iter()
        .zip(graph.ids())
        .map(|(p, id)| {
            p.ok_or_else(|| Error::InvalidGraph {
                source_name: graph_path.display().to_string(),
                message: format!("no vertex estimate for id {id}: give a SOLUTION file to draw"),
            })
        })
        .collect()
}

/// The file name of `path` (for titles and legends).
fn file_name(path: &Path) -> String {
    path.file_name().map_or_else(|| path.display().to_string(), |s| s.to_string_lossy().into_owned())
}

/// A trajectory picture's title: "GRAPH: n = .., m = .., f = .., <verdict>", the verdict from
/// `(certified, relative suboptimality bound)` or "certificate not checked".
/// A plot's title: the file, the counts ([`plot::counts`]), the objective and the verdict.
fn plot_title(path: &Path, graph: &cplsync::PoseGraph, f: f64, certified: Option<(bool, f64)>) -> String {
    let verdict = match certified {
        Some((true, bound)) => format!("certified optimal (rel. bound {})", plot::significant(bound, 2)),
        Some((false, bound)) => format!("NOT certified (rel. bound {})", plot::significant(bound, 2)),
        None => "certificate not checked".into(),
    };
    format!("{}: {}, f = {}, {verdict}", file_name(path), plot::counts(graph), plot::significant(f, 6))
}

fn run_plot(args: &PlotArgs) -> Result<ExitCode, Error> {
    plot::check_output(&args.output)?;
    let (graph, _) = io::read_graph(&args.graph)?;
    // Legend names: the file's name, or "GRAPH estimates" for the graph's own vertices.
    let label = |file: &Path| {
        if file == args.graph {
            format!("{} estimates", file_name(file))
        } else {
            file_name(file)
        }
    };
    // Poses and landmarks of a poses file: its VERTEX_XY lines, else the best positions.
    type Drawn = (Vec<cplsync::Pose>, Vec<(f64, f64)>);
    let from_file = |file: &Path| -> Result<Drawn, Error> {
        let poses = poses_from_file(&graph, &args.graph, file)?;
        let landmarks = match landmarks_from_file(&graph, &args.graph, file)? {
            Some(given) => given,
            None => cplsync::best_landmarks(&graph, &poses),
        };
        Ok((poses, landmarks))
    };
    let ((poses, landmarks), what) = match &args.solution {
        Some(file) => (from_file(file)?, label(file)),
        None => {
            let poses = graph_estimates(&graph, &args.graph)?;
            let landmarks = plot::estimated_landmarks(&graph, &poses);
            ((poses, landmarks), label(&args.graph))
        }
    };
    let compare = match &args.compare {
        Some(file) => Some((from_file(file)?, label(file))),
        None => None,
    };
    let f = cplsync::objective_of(&graph, &poses, Some(&landmarks));
    let certified = if args.no_certify {
        None
    } else {
        let r = cplsync::certify_with_landmarks(&graph, &poses, Some(&landmarks), &Options::default())?;
        Some((r.certified, r.relative_suboptimality_bound))
    };
    let title = plot_title(&args.graph, &graph, f, certified);
    let trajectory = plot::TrajectoryPlot {
        graph: &graph,
        title: title.clone(),
        main: plot::Trajectory { label: format!("{what} (f = {})", plot::significant(f, 6)), poses: &poses },
        compare: compare.as_ref().map(|((p, l), name)| plot::Trajectory {
            label: format!("{name} (f = {})", plot::significant(cplsync::objective_of(&graph, p, Some(l)), 6)),
            poses: p,
        }),
        width: args.width,
    };
    let picture = plot::LandmarkPlot { plot: &trajectory, landmarks: &landmarks, observations: args.observations, priors: true };
    plot::save(&picture, &args.output)?;
    eprintln!("{title}\nwrote {}", args.output.display());
    Ok(ExitCode::SUCCESS)
}

fn run_tightness(args: &TightnessArgs) -> Result<ExitCode, Error> {
    if let Some(path) = &args.from_trials {
        let (config, rows, wall) = study::read_trials(path)?;
        study::prepare_output(&args.output, "summary.tsv")?;
        let out = study::write_outputs(&args.output, &config, &rows, wall)?;
        eprint!("{}", study::summary_markdown(&out.summary));
        eprintln!("{} solves from {}; wrote {} files to {}", rows.len(), path.display(), out.files.len(), args.output.display());
        return Ok(ExitCode::SUCCESS);
    }
    let poses = args.poses.unwrap_or(if args.quick { 500 } else { 3000 });
    let config = study::Config {
        rmse: args.rmse.clone().unwrap_or_else(|| if args.quick { vec![0.05, 0.2, 0.4] } else { study::default_rmse() }),
        trials: args.trials.unwrap_or(if args.quick { 3 } else { 50 }),
        poses,
        grid: args.grid.unwrap_or_else(|| ((poses as f64 / 5.0).sqrt().ceil() as usize).max(2)),
        loop_probability: args.loop_prob,
        tau: args.tau,
        relaxations: args
            .relaxations
            .iter()
            .map(|r| if r == "matrix" { Relaxation::Matrix } else { Relaxation::Complex })
            .collect(),
        max_rank: args.max_rank,
        seed: args.seed,
        jobs: args.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |k| k.get())),
    };
    study::check(&config)?;
    study::prepare_output(&args.output, "summary.tsv")?;
    eprintln!(
        "tightness study: {} RMSEs x {} trials, n = {}, grid {}, relaxations {}, {} parallel trials",
        config.rmse.len(),
        config.trials,
        config.poses,
        config.grid,
        args.relaxations.join(","),
        config.jobs
    );
    let clock = Instant::now();
    let rows = study::run(&config, true)?;
    let wall = clock.elapsed().as_secs_f64();
    let out = study::write_outputs(&args.output, &config, &rows, wall)?;
    eprint!("{}", study::summary_markdown(&out.summary));
    eprintln!("{} solves in {wall:.1} s; wrote {} files to {}", rows.len(), out.files.len(), args.output.display());
    Ok(ExitCode::SUCCESS)
}

fn run_chi2_study(args: &Chi2StudyArgs) -> Result<ExitCode, Error> {
    let config = study_chi2::Config {
        poses: args.poses,
        grid: args.grid.unwrap_or_else(|| ((args.poses as f64 / 5.0).sqrt().ceil() as usize).max(2)),
        loop_probability: args.loop_prob,
        tau: args.tau,
        angular_rmse: args.angular_rmse,
        anisotropy: args.anisotropy.clone(),
        correlation: args.correlation.clone(),
        seeds: args.seeds,
        seed: args.seed,
    };
    study_chi2::check(&config)?;
    study::prepare_output(&args.output, "summary.md")?;
    eprintln!(
        "chi2 study: anisotropies {:?} x correlations {:?} x {} seeds, n = {}, grid {}",
        config.anisotropy, config.correlation, config.seeds, config.poses, config.grid
    );
    let clock = Instant::now();
    let rows = study_chi2::run(&config, true)?;
    let wall = clock.elapsed().as_secs_f64();
    let out = study_chi2::write_outputs(&args.output, &config, &rows, wall)?;
    eprint!("{}", out.table);
    eprintln!("{} solves in {wall:.1} s; wrote {} files to {}", rows.len(), out.files.len(), args.output.display());
    Ok(ExitCode::SUCCESS)
}

fn run_robust_study(args: &RobustStudyArgs) -> Result<ExitCode, Error> {
    let q = args.quick;
    let graphs = args.graphs.clone().unwrap_or_else(|| {
        let names: &[&str] = if q { &["intel", "CSAIL"] } else { &["intel", "CSAIL", "MIT", "M3500", "city10000"] };
        names.iter().map(|s| s.to_string()).collect()
    });
    let mut sources: Vec<study_robust::Source> =
        graphs.iter().filter(|g| !g.is_empty()).map(|g| study_robust::Source::File(g.clone(), args.data.join(format!("{g}.g2o")))).collect();
    for &poses in args.cities.as_deref().unwrap_or(if q { &[500] } else { &[2000] }) {
        if poses > 0 {
            let grid = ((poses as f64 / 5.0).sqrt().ceil() as usize).max(2);
            let options = cplsync::simulate::CityOptions { poses, grid, seed: args.seed, ..Default::default() };
            sources.push(study_robust::Source::City(format!("City{poses}"), options));
        }
    }
    let kinds = match &args.kinds {
        Some(k) => k.iter().map(|k| k.parse()).collect::<Result<Vec<_>, _>>()?,
        None if q => vec![OutlierKind::Random, OutlierKind::Grouped],
        None => vec![OutlierKind::Random, OutlierKind::Local, OutlierKind::Grouped],
    };
    let rates = args.rates.clone().unwrap_or_else(|| if q { vec![0.2, 0.5] } else { (1..=9).map(|k| k as f64 / 10.0).collect() });
    let weight_floor = weight_floor(args.weight_floor)?;
    let config = study_robust::Config { sources, kinds, rates, seeds: args.seeds.unwrap_or(if q { 1 } else { 10 }), seed: args.seed, weight_floor, latch_climbing: args.latch_climbing };
    study_robust::check(&config)?;
    study::prepare_output(&args.output, "summary.md")?;
    let clock = Instant::now();
    let rows = study_robust::run(&config, true)?;
    let wall = clock.elapsed().as_secs_f64();
    let out = study_robust::write_outputs(&args.output, &config, &rows, wall)?;
    eprint!("{}", out.table);
    eprintln!("{} trials in {wall:.1} s; wrote {} files to {}", rows.len(), out.files.len(), args.output.display());
    Ok(ExitCode::SUCCESS)
}

fn run_init(args: &InitArgs) -> Result<ExitCode, Error> {
    io::check_writable(&args.output)?;
    let (graph, _) = io::read_graph(&args.input)?;
    let poses = cplsync::solver::chordal_initialization(&graph)?;
    io::write_atomic(&args.output, |w| io::write_g2o(&graph, &poses, w))?;
    Ok(ExitCode::SUCCESS)
}

fn run_certify(args: &CertifyArgs) -> Result<ExitCode, Error> {
    if let Some(path) = &args.report {
        io::check_writable(path)?;
    }
    let (graph, _) = io::read_graph(&args.graph)?;
    let poses = poses_from_file(&graph, &args.graph, &args.solution)?;
    let name = args.solution.display().to_string();
    if args.objective == "chi2" {
        let gap = cplsync::certify_chi2(&graph, &poses, &Options::default())?;
        if let Some(path) = &args.report {
            let value = serde_json::to_value(&gap).map_err(|e| Error::Numerical(e.to_string()))?;
            write_json(path, &value)?;
        }
        eprint!("{}: n = {}, m = {}, poses from {name}\n{}", args.graph.display(), graph.n(), graph.m(), gap.summary());
        if args.require_certificate && !gap.minorant_certified {
            return Ok(ExitCode::from(3));
        }
        return Ok(ExitCode::SUCCESS);
    }
    let landmarks = landmarks_from_file(&graph, &args.graph, &args.solution)?;
    let r = cplsync::certify_with_landmarks(&graph, &poses, landmarks.as_deref(), &Options::default())?;
    if let Some(path) = &args.report {
        let value = serde_json::to_value(&r).map_err(|e| Error::Numerical(e.to_string()))?;
        write_json(path, &value)?;
    }
    eprint!("{}", r.summary(&format!("{} with poses from {name}", args.graph.display())));
    if args.require_certificate && !r.certified {
        return Ok(ExitCode::from(3));
    }
    Ok(ExitCode::SUCCESS)
}

fn run_solve(args: &SolveArgs) -> Result<ExitCode, Error> {
    let clock = Instant::now();
    // Fail before minutes of work, not after.
    let mut options = solve_options(args)?;
    check_distinct_outputs(&[
        ("-o", args.output.as_ref()),
        ("--report", args.report.as_ref()),
        ("--plot", args.plot.as_ref()),
        ("--labels", args.labels.as_ref()),
        ("--trajectory", args.trajectory.as_ref()),
        ("--covariances", args.covariances.as_ref()),
    ])?;
    if args.covariances.is_some() && options.objective == cplsync::Objective::Chi2 {
        return Err(Error::InvalidOptions(
            "--covariances are those of the papers' model f, whose optimum --objective chi2 does not return".into(),
        ));
    }
    for path in [&args.output, &args.report, &args.labels, &args.trajectory, &args.covariances].into_iter().flatten() {
        io::check_writable(path)?;
    }
    let trajectory_format = args.format.as_deref().map(|name| trajectory_format(name, args.timestamps.is_some())).transpose()?;
    if let Some(path) = &args.plot {
        plot::check_output(path)?;
    }
    warn_about_threads(args.threads);
    if cplsync::solver::effective_threads(args.threads) == 1 {
        // faer's dense decompositions default to rayon's global pool, which would start a
        // thread per core for one small eigendecomposition in the rounding.
        faer::set_global_parallelism(faer::Par::Seq);
    }
    let t = Instant::now();
    let (graph, format) = io::read_graph(&args.input)?;
    known_inliers_file(args, &mut options, graph.m())?;
    let timestamps = match &args.timestamps {
        Some(path) => {
            let times = io::trajectory::read_timestamps(path)?;
            let ids: Vec<(u64, cplsync::Pose)> = graph.ids().iter().map(|&id| (id, cplsync::Pose::IDENTITY)).collect();
            io::trajectory::check_timestamps(&ids, &times, &path.display().to_string())?;
            Some(times)
        }
        None => None,
    };
    let read = t.elapsed().as_secs_f64();
    let mut solution = cplsync::solve(&graph, &options).map_err(|e| match e {
        Error::Numerical(m) => Error::Numerical(format!("{}: {m}", args.input.display())),
        other => other,
    })?;
    let report = &mut solution.report;
    report.timings.read = read;
    report.timings.total = clock.elapsed().as_secs_f64();
    let robust = solution.report.robust.as_ref();
    // Computed before anything is written: a failure leaves no partial output.
    let covariances = match &args.covariances {
        Some(_) => {
            let t = Instant::now();
            let accepted = match robust {
                Some(r) => Some(graph.with_edges(&r.inlier)?),
                None => None,
            };
            let model = accepted.as_ref().unwrap_or(&graph);
            let cov = cplsync::covariances(model, &solution.poses, &solution.landmarks)
                .map_err(|e| Error::Numerical(format!("{}: {e}", args.input.display())))?;
            Some((cov, t.elapsed().as_secs_f64()))
        }
        None => None,
    };
    if let Some(path) = &args.output {
        match robust.filter(|_| args.drop_outliers) {
            Some(r) => io::write_atomic(path, |w| io::write_g2o(&graph.with_edges(&r.inlier)?, &solution.poses, w))?,
            None => io::write_atomic(path, |w| io::write_g2o_with_landmarks(&graph, &solution.poses, &solution.landmarks, w))?,
        }
    }
    if let (Some(path), Some(format)) = (&args.trajectory, trajectory_format) {
        let poses: Vec<(u64, cplsync::Pose)> = graph.ids().iter().copied().zip(solution.poses.iter().copied()).collect();
        io::write_atomic(path, |w| io::trajectory::write_trajectory(&poses, timestamps.as_ref(), format, w))?;
    }
    if let (Some(path), Some((cov, seconds))) = (&args.covariances, &covariances) {
        io::write_atomic(path, |w| cplsync::uncertainty::write_tsv(cov, w))?;
        eprintln!(
            "covariances: {} poses{} in {seconds:.3} s ({} factor nonzeros) -> {}",
            cov.ids.len(),
            if cov.landmark_ids.is_empty() { String::new() } else { format!(", {} landmarks", cov.landmark_ids.len()) },
            cov.factor_nnz,
            path.display()
        );
    }
    if let (Some(path), Some(r)) = (&args.labels, robust) {
        let labels = io::labels::labels_of(&graph, &r.inlier, &r.weights);
        io::write_atomic(path, |w| io::labels::write_labels(&labels, w))?;
    }
    let report = &solution.report;
    if let Some(path) = &args.report {
        // The report's fields at the top level, plus the input's name and format.
        let mut object = serde_json::to_value(report).map_err(|e| Error::Numerical(e.to_string()))?;
        if let Some(map) = object.as_object_mut() {
            map.insert("input".into(), args.input.display().to_string().into());
            map.insert("format".into(), format.to_string().into());
        }
        write_json(path, &object)?;
    }
    if let Some(path) = &args.plot {
        let verdict = Some((report.certified, report.relative_suboptimality_bound));
        let title = plot_title(&args.input, &graph, report.objective, verdict);
        let picture = plot::TrajectoryPlot {
            graph: &graph,
            title,
            main: plot::Trajectory {
                label: format!("solution (f = {})", plot::significant(report.objective, 6)),
                poses: &solution.poses,
            },
            compare: None,
            width: 1200,
        };
        plot::save(&picture, path)?;
    }
    let name = format!("{} ({format} format)", args.input.display());
    // With -v, the levels and iterations were printed as they happened.
    eprint!("{}", report.summary(&name, false));
    if args.require_certificate && !report.certified {
        eprintln!("cplsync: the solution is NOT certified (--require-certificate): exit 3");
        return Ok(ExitCode::from(3));
    }
    Ok(ExitCode::SUCCESS)
}

/// The trajectory format named by `--format` (clap-checked); KITTI has no time column, so it
/// is an error together with `--timestamps` (checked before anything is read).
fn trajectory_format(name: &str, timestamps: bool) -> Result<io::trajectory::TrajectoryFormat, Error> {
    let format = io::trajectory::TrajectoryFormat::parse(name)?;
    if format == io::trajectory::TrajectoryFormat::Kitti && timestamps {
        return Err(Error::InvalidOptions(
            "--timestamps with --format kitti: the KITTI format has no time column (use --format tum or csv to keep the times)"
                .to_string(),
        ));
    }
    Ok(format)
}

fn run_export(args: &ExportArgs) -> Result<ExitCode, Error> {
    let format = trajectory_format(&args.format, args.timestamps.is_some())?;
    for (flag, input) in [("SOLUTION", Some(&args.solution)), ("--timestamps", args.timestamps.as_ref())] {
        if let Some(input) = input.filter(|p| p.as_os_str() != "-" && io::same_destination(p, &args.output)) {
            return Err(Error::InvalidOptions(format!(
                "-o {} would replace the {flag} file {}: give the output its own file",
                args.output.display(),
                input.display()
            )));
        }
    }
    io::check_writable(&args.output)?;
    let poses = io::read_poses(&args.solution)?;
    let timestamps = match &args.timestamps {
        Some(path) => {
            let times = io::trajectory::read_timestamps(path)?;
            io::trajectory::check_timestamps(&poses, &times, &path.display().to_string())?;
            Some(times)
        }
        None => None,
    };
    io::write_atomic(&args.output, |w| io::trajectory::write_trajectory(&poses, timestamps.as_ref(), format, w))?;
    Ok(ExitCode::SUCCESS)
}
