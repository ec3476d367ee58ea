//! The command line: argument parsing, exit codes, and the one-line error
//! reports a user or a batch script acts on.
//!
//! Exit codes: 0 done (a jammed run is a result too), 1 a failure while
//! running, 2 bad input (with a one-line reason on stderr naming the key, the
//! value and the accepted range), 3 interrupted by a signal after writing a
//! checkpoint (continue with `shearjam run --resume DIR`).
//!
//! `shearjam sweep run` uses the same codes: 0 every selected point is
//! complete, 1 some point failed (recorded in its `failed` file), 3 a signal
//! made the running points checkpoint (run the same command again), and one
//! more, 4: nothing failed, but some selected points were being run by
//! another process and are not complete yet (that process finishes them).

use crate::bench::BenchOptions;
use crate::collapse::{FitOptions, LocalFit};
use crate::config;
use crate::error::{self, RunError};
use crate::reproduce::Reproduction;
use crate::run::{self, RunOptions, Status};
use crate::signals;
use crate::sweep;
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

/// Exit code for bad input.
pub const EXIT_INPUT: u8 = 2;
/// Exit code for a failure while running.
pub const EXIT_FAILURE: u8 = 1;
/// Exit code for a run stopped by a signal after checkpointing.
pub const EXIT_INTERRUPTED: u8 = 3;
/// Exit code of a `sweep run` that left points to another process running
/// them: not a failure, but not "all selected points complete" either.
pub const EXIT_BUSY: u8 = 4;

/// Shear-driven jamming of athermal soft disks (Olsson & Teitel, PRL 2007).
#[derive(Parser, Debug)]
#[command(name = "shearjam", version = crate::provenance::version(), about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run one state point: a sheared packing at fixed stress or strain rate.
    #[command(after_long_help = config::help_text())]
    Run(RunArgs),
    /// Draw the paper's figures (SVG, PNG and their CSVs) from a sweep.
    Plot(PlotArgs),
    /// Analyse a sweep table: `analyze collapse` fits the scaling collapse.
    Analyze(AnalyzeArgs),
    /// Sweeps: plan a grid of state points, run it (locally, as a Slurm array
    /// or with GNU parallel), and collect the results into one table.
    #[command(subcommand)]
    Sweep(SweepCommand),
    /// The paper's result in one command: a built-in sweep, the collapse fit,
    /// the figures and DIR/report.md (--quick: a few minutes on 2 cores).
    Reproduce(ReproduceArgs),
    /// Time the Heun step (particle-steps per second) against LAMMPS on the
    /// same work (--lammps), alternating the two; prints both and the ratio.
    Bench(BenchArgs),
    /// Print a shell completion script: `shearjam completions bash >
    /// ~/.local/share/bash-completion/completions/shearjam` (zsh: a file
    /// `_shearjam` on $fpath; fish: ~/.config/fish/completions/shearjam.fish).
    Completions {
        /// The shell.
        #[arg(value_enum)]
        shell: crate::manual::Shell,
    },
    /// Print the man page (roff): `shearjam man > shearjam.1; man ./shearjam.1`.
    Man,
    /// Jammed packings by O'Hern et al.'s compression protocol (FIRE, a
    /// bisection on phi): phi_J over seeds and sizes, z, p (docs/jamming.md).
    Jam(JamArgs),
    /// Athermal quasistatic shear of a packing at fixed phi (strain steps,
    /// FIRE after each): the stress-strain curve, its drops, the yield
    /// stress (docs/jamming.md).
    Aqs(AqsArgs),
}

/// `shearjam jam` arguments (defaults: `crate::jam::Protocol::default()`).
#[derive(Args, Debug)]
struct JamArgs {
    /// The output folder (new or empty).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Particle counts, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "64")]
    n: Vec<usize>,
    /// Packings (random starts) per size.
    #[arg(long, default_value_t = 10)]
    seeds: u64,
    /// The first seed; the others follow it.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Packing fraction of the random start.
    #[arg(long, default_value_t = 0.80)]
    phi_start: f64,
    /// First compression step of the bisection.
    #[arg(long, default_value_t = 1e-2)]
    dphi: f64,
    /// Jammed means U/N above --u-low; found means U/N in (--u-low, --u-high).
    #[arg(long, default_value_t = 1e-16)]
    u_low: f64,
    /// The energy window's upper end (U/N).
    #[arg(long, default_value_t = 2e-16)]
    u_high: f64,
    /// FIRE converges when max |F_i| <= this and the rms force <= --frms.
    #[arg(long, default_value_t = 1e-13)]
    fmax: f64,
    /// FIRE's rms-force bound.
    #[arg(long, default_value_t = 5e-14)]
    frms: f64,
    /// FIRE iterations per minimisation.
    #[arg(long, default_value_t = 2_000_000)]
    max_steps: u64,
    /// Minimisations per packing before it is given up.
    #[arg(long, default_value_t = 200)]
    max_trials: u32,
    /// phi - phi_J values at which each jammed packing is compressed and
    /// measured (comma separated).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "1e-4,3e-4,1e-3,3e-3,1e-2"
    )]
    above: Vec<f64>,
    /// Worker threads (default: all cores).
    #[arg(long, value_name = "J")]
    jobs: Option<usize>,
    /// No progress lines.
    #[arg(long)]
    quiet: bool,
}

impl From<JamArgs> for crate::jam::JamOptions {
    fn from(a: JamArgs) -> Self {
        crate::jam::JamOptions {
            out: a.out,
            n: a.n,
            seeds: a.seeds,
            first_seed: a.seed,
            protocol: crate::jam::Protocol {
                phi_start: a.phi_start,
                dphi: a.dphi,
                u_low: a.u_low,
                u_high: a.u_high,
                max_force: a.fmax,
                rms_force: a.frms,
                max_steps: a.max_steps,
                max_trials: a.max_trials,
                above: a.above,
            },
            jobs: a.jobs,
            quiet: a.quiet,
        }
    }
}

/// `shearjam aqs` arguments (defaults: `crate::aqs::Protocol::default()`).
#[derive(Args, Debug)]
struct AqsArgs {
    /// The output folder (new or empty).
    #[arg(long, value_name = "DIR", required_unless_present = "resume")]
    out: Option<PathBuf>,
    /// Continue the stopped shear in DIR from its checkpoint (with
    /// --strain: extend it to that strain).
    #[arg(long, value_name = "DIR", conflicts_with_all = [
        "out", "n", "phi", "seed", "dgamma", "transient", "fmax", "frms",
        "max_steps", "checkpoint_every",
    ])]
    resume: Option<PathBuf>,
    /// Particles.
    #[arg(long, default_value_t = 256)]
    n: usize,
    /// The packing fraction (fixed).
    #[arg(long, default_value_t = 0.86)]
    phi: f64,
    /// The random start's seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The strain step.
    #[arg(long, default_value_t = 1e-4)]
    dgamma: f64,
    /// The total strain [default: 1].
    #[arg(long)]
    strain: Option<f64>,
    /// The strain after which p_xy is averaged (the yield stress).
    #[arg(long, default_value_t = 0.3)]
    transient: f64,
    /// FIRE converges when max |F_i| <= this and the rms force <= --frms.
    #[arg(long, default_value_t = 1e-13)]
    fmax: f64,
    /// FIRE's rms-force bound.
    #[arg(long, default_value_t = 5e-14)]
    frms: f64,
    /// FIRE iterations per minimisation.
    #[arg(long, default_value_t = 2_000_000)]
    max_steps: u64,
    /// Strain steps between checkpoints.
    #[arg(long, default_value_t = 100)]
    checkpoint_every: u64,
    /// No progress lines.
    #[arg(long)]
    quiet: bool,
}

impl From<AqsArgs> for crate::aqs::AqsOptions {
    fn from(a: AqsArgs) -> Self {
        match a.resume {
            Some(dir) => crate::aqs::AqsOptions::Resume {
                dir,
                strain: a.strain,
                quiet: a.quiet,
            },
            None => crate::aqs::AqsOptions::New {
                out: a.out.expect("clap requires --out without --resume"),
                protocol: crate::aqs::Protocol {
                    n: a.n,
                    phi: a.phi,
                    seed: a.seed,
                    dgamma: a.dgamma,
                    strain: a.strain.unwrap_or(1.0),
                    transient: a.transient,
                    max_force: a.fmax,
                    rms_force: a.frms,
                    max_steps: a.max_steps,
                    checkpoint_every: a.checkpoint_every,
                },
                quiet: a.quiet,
            },
        }
    }
}

#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
struct PlotArgs {
    /// `plot run DIR`: one run's time series and blocking curve.
    #[command(subcommand)]
    what: Option<PlotCommand>,
    /// The sweep directory (point directories with gx.csv; summary.csv).
    #[arg(required = true)]
    sweep_dir: Option<PathBuf>,
    /// The sweep table [default: SWEEP_DIR/summary.csv]; a relative path not
    /// found from here is looked up in SWEEP_DIR.
    #[arg(long, value_name = "CSV")]
    table: Option<PathBuf>,
    /// The collapse fit (JSON) for rho_c and the exponents; without it
    /// fig1b, fig3 and fig4 are skipped.
    #[arg(long, value_name = "FIT.json")]
    fit: Option<PathBuf>,
    /// Where the figures go (created).
    #[arg(long, value_name = "FIGDIR", required = true)]
    out: Option<PathBuf>,
}

/// `plot SWEEP_DIR` with its arguments given.
struct PlotSweep {
    sweep_dir: PathBuf,
    table: Option<PathBuf>,
    fit: Option<PathBuf>,
    out: PathBuf,
}

#[derive(Subcommand, Debug)]
enum PlotCommand {
    /// One run's time series (gamma-dot or p_xy, energy, contact number, the
    /// transient marked) and the blocking curve of its error bar: run.svg/png.
    Run {
        /// The run folder.
        dir: PathBuf,
        /// Where the figure goes [default: DIR].
        #[arg(long, value_name = "FIGDIR")]
        out: Option<PathBuf>,
    },
}

#[derive(Subcommand, Debug)]
enum SweepCommand {
    /// Expand a sweep file into one folder per state point (DIR/points/<id>/).
    Plan {
        /// The sweep file (TOML: [run], [grid], [[rule]]; see docs/sweeps.md).
        file: PathBuf,
        /// The sweep folder (created; re-planning the same file is a no-op).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
    },
    /// Run the points that are not complete, resuming checkpointed ones.
    Run(SweepRunArgs),
    /// Print an sbatch script that runs the sweep as a Slurm job array.
    Slurm {
        /// The sweep folder.
        dir: PathBuf,
        /// Time limit of each array task.
        #[arg(long, default_value = "24:00:00")]
        time: String,
        /// Most array tasks running at once (the %N of --array).
        #[arg(long, default_value_t = 50)]
        throttle: usize,
        /// Points per array task, run side by side on as many cores.
        #[arg(long, default_value_t = 1)]
        points_per_task: usize,
        /// Slurm partition.
        #[arg(long)]
        partition: Option<String>,
        /// A task stopped by its time limit resubmits itself (else it writes
        /// the command that continues it to DIR/continue.sh).
        #[arg(long)]
        resubmit: bool,
    },
    /// Count the points done, jammed, running, checkpointed, failed, not started;
    /// then per point its state, strain done/target, inv_eta and ETA, and the sweep's ETA.
    Status {
        /// The sweep folder.
        dir: PathBuf,
        /// Refresh every SECONDS (default 10) until nothing is left to run
        /// (or Ctrl-C); on a terminal the screen is redrawn.
        #[arg(long, value_name = "SECONDS", num_args = 0..=1, default_missing_value = "10")]
        watch: Option<f64>,
    },
    /// Write DIR/summary.csv: one row per complete point (index, id, dir, summary.json keys).
    Collect {
        /// The sweep folder.
        dir: PathBuf,
    },
}

#[derive(Args, Debug)]
struct SweepRunArgs {
    /// The sweep folder.
    dir: PathBuf,
    /// Run only point I [default: $SLURM_ARRAY_TASK_ID when set, unless
    /// $SLURM_ARRAY_TASK_COUNT is set too: then shard ID/COUNT].
    #[arg(long, value_name = "I", conflicts_with = "shard")]
    index: Option<usize>,
    /// Run shard I of K: the points i with i % K == I.
    #[arg(long, value_name = "I/K", value_parser = sweep::parse_shard)]
    shard: Option<(usize, usize)>,
    /// Points run at once [default: the available cores].
    #[arg(long, short, value_name = "J")]
    jobs: Option<usize>,
    #[arg(long, env = "SLURM_ARRAY_TASK_ID", hide = true)]
    slurm_array_task_id: Option<usize>,
    #[arg(long, env = "SLURM_ARRAY_TASK_COUNT", hide = true)]
    slurm_array_task_count: Option<usize>,
}

impl SweepRunArgs {
    /// Explicit --shard, then explicit --index, then the Slurm array variables.
    fn selection(&self) -> sweep::Selection {
        use sweep::Selection;
        match (
            self.shard,
            self.index,
            self.slurm_array_task_id,
            self.slurm_array_task_count,
        ) {
            (Some((shard, k)), _, _, _) => Selection::Shard { shard, k },
            (None, Some(i), _, _) => Selection::Index(i),
            (None, None, Some(shard), Some(k)) => Selection::Shard { shard, k },
            (None, None, Some(i), None) => Selection::Index(i),
            (None, None, None, _) => Selection::All,
        }
    }

    /// A selection taken from `SLURM_ARRAY_TASK_ID` (and `..._COUNT`)
    /// checked against the plan with the variables' names in the message:
    /// the user typed no `--index`, so "--index 999: ..." named an option
    /// that was never given.
    fn check_slurm_selection(&self) -> anyhow::Result<()> {
        if self.shard.is_some() || self.index.is_some() {
            return Ok(());
        }
        let (id, count) = (self.slurm_array_task_id, self.slurm_array_task_count);
        let Some(id) = id else { return Ok(()) };
        if let Some(k) = count {
            if k == 0 || id >= k {
                return Err(error::input(format!(
                    "SLURM_ARRAY_TASK_ID={id} SLURM_ARRAY_TASK_COUNT={k} (from the environment): \
                     expected 0 <= ID < COUNT (shard ID of COUNT)"
                )));
            }
            return Ok(());
        }
        // The plan's size; an unreadable plan is sweep run's to report.
        if let Ok(entries) = sweep::read_manifest(&self.dir) {
            let m = entries.len();
            if id >= m {
                return Err(error::input(format!(
                    "SLURM_ARRAY_TASK_ID={id} (from the environment): the plan has {m} points \
                     (indices 0 to {}); set SLURM_ARRAY_TASK_COUNT too to run shards",
                    m.saturating_sub(1)
                )));
            }
        }
        Ok(())
    }
}

#[derive(Args, Debug)]
struct RunArgs {
    /// Configuration file (TOML); every key can also be given with --set.
    config: Option<PathBuf>,
    /// Override one key, e.g. --set sigma=1e-4 (repeatable). See the keys below.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Output directory (created; must not hold a run already).
    #[arg(long, value_name = "DIR", required_unless_present = "resume")]
    out: Option<PathBuf>,
    /// Continue the interrupted or killed run in DIR from its checkpoint.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["config", "set", "out"])]
    resume: Option<PathBuf>,
    /// Run a user dt above the stability limit (flagged in summary.json).
    #[arg(long)]
    allow_unstable: bool,
    /// Run a request that needs more than 1e12 steps at least, or whose
    /// jamming test cannot pass (jam_tol below the scalar's rounding).
    #[arg(long)]
    allow_long: bool,
    /// No progress display.
    #[arg(long, short)]
    quiet: bool,
    /// Threads for the force evaluations of this one run (from N = 16384;
    /// the results are the same bits for any count) [default: the
    /// available cores].
    #[arg(long, value_name = "T", value_parser = parse_threads)]
    threads: Option<usize>,
}

/// `--threads`: 1 to [`crate::run::MAX_THREADS`].
fn parse_threads(s: &str) -> Result<usize, String> {
    let max = crate::run::MAX_THREADS;
    match s.parse::<usize>() {
        Ok(t) if (1..=max).contains(&t) => Ok(t),
        _ => Err(format!(
            "--threads {s} is out of range: accepted 1 to {max}"
        )),
    }
}

/// `shearjam analyze ...`
#[derive(Args, Debug)]
struct AnalyzeArgs {
    #[command(subcommand)]
    command: AnalyzeCommand,
}

#[derive(Subcommand, Debug)]
enum AnalyzeCommand {
    /// Fit rho_c, beta, Delta (and nu) to a sweep table by a collapse-quality
    /// measure, with bootstrap errors.
    Collapse(CollapseArgs),
}

/// `--rho-c-range A,B`: two numbers, `A < B`.
fn parse_range(s: &str) -> std::result::Result<(f64, f64), String> {
    let (a, b) = s
        .split_once(',')
        .ok_or_else(|| format!("{s:?}: expected A,B"))?;
    let a: f64 = a
        .trim()
        .parse()
        .map_err(|_| format!("{a:?} is not a number"))?;
    let b: f64 = b
        .trim()
        .parse()
        .map_err(|_| format!("{b:?} is not a number"))?;
    if !(a.is_finite() && b.is_finite() && a < b) {
        return Err(format!("{s:?}: needs A < B"));
    }
    Ok((a, b))
}

#[derive(Args, Debug)]
struct CollapseArgs {
    /// The sweep table (CSV, as `shearjam sweep collect` writes it).
    table: PathBuf,
    /// Write the fit as JSON here.
    #[arg(long, value_name = "FIT.json")]
    out: Option<PathBuf>,
    /// Search rho_c only in [A, B] (default: the range of the usable densities).
    #[arg(long, value_name = "A,B", value_parser = parse_range)]
    rho_c_range: Option<(f64, f64)>,
    /// Bootstrap replicates for the errors.
    #[arg(long, default_value_t = 100, value_name = "K")]
    bootstrap: usize,
    /// Seed of the bootstrap.
    #[arg(long, default_value_t = 1, value_name = "S")]
    seed: u64,
    /// Leave out points with sigma above this.
    #[arg(long, value_name = "SIGMA")]
    sigma_max: Option<f64>,
    /// Use only points with |rho - rho_c| below this.
    #[arg(long, value_name = "W")]
    rho_window: Option<f64>,
    /// Fewest fraction of points that must overlap another density.
    #[arg(long, default_value_t = 0.6, value_name = "F")]
    min_overlap: f64,
    /// Interpolation of the other densities' curves.
    #[arg(long, value_enum, default_value_t = LocalFit::Cubic)]
    local: LocalFit,
}

impl CollapseArgs {
    /// The fit's options: these flags, the rest at their defaults.
    fn options(&self) -> FitOptions {
        FitOptions {
            rho_c_range: self.rho_c_range,
            bootstrap: self.bootstrap,
            seed: self.seed,
            sigma_max: self.sigma_max,
            rho_window: self.rho_window,
            min_overlap: self.min_overlap,
            local: self.local,
            ..FitOptions::default()
        }
    }
}

/// `shearjam reproduce` arguments.
#[derive(Args, Debug)]
struct ReproduceArgs {
    /// Where the sweep, the table, the fit, the figures and report.md go.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// The quick preset: a few minutes on 2 cores (N = 256).
    #[arg(long)]
    quick: bool,
    /// A preset by name: quick, full, or tiny (seconds; for tests).
    #[arg(long, value_name = "NAME", conflicts_with = "quick")]
    preset: Option<String>,
    /// Worker threads (default: all cores).
    #[arg(long, value_name = "J")]
    jobs: Option<usize>,
    /// The seed of every state point's random start (default 1, the
    /// presets'); another seed repeats the reproduction independently.
    #[arg(long, value_name = "SEED")]
    seed: Option<u64>,
}

impl ReproduceArgs {
    /// The request: `--quick` is `--preset quick`.
    fn reproduction(&self) -> Reproduction<'_> {
        Reproduction {
            out: &self.out,
            preset: match (&self.preset, self.quick) {
                (Some(p), _) => Some(p.as_str()),
                (None, true) => Some("quick"),
                (None, false) => None,
            },
            jobs: self.jobs,
            seed: self.seed,
        }
    }
}

/// Arguments of `shearjam bench`.
#[derive(Args, Debug)]
struct BenchArgs {
    /// Particle counts, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "1024,16384")]
    n: Vec<usize>,
    /// Scalar types to time, comma separated (f64, f32).
    #[arg(long, value_delimiter = ',', default_value = "f64")]
    scalar: Vec<String>,
    /// Force loops to time, comma separated: auto (what a run of that N
    /// uses), rows (pair pass and gather in rows of 8, which threads need)
    /// and half (the half list's own loop).
    #[arg(long, value_delimiter = ',', default_value = "auto")]
    layout: Vec<String>,
    /// Thread counts to time one run on, comma separated (rows only).
    #[arg(long, value_delimiter = ',', default_value = "1")]
    threads: Vec<usize>,
    /// Seconds per timed run (each code, each repeat).
    #[arg(long, default_value_t = 1.5)]
    seconds: f64,
    /// Times each measurement is repeated, alternating the codes.
    #[arg(long, default_value_t = 3)]
    repeat: usize,
    /// Time step (both codes).
    #[arg(long, default_value_t = 0.1)]
    dt: f64,
    /// Strain rate (both codes).
    #[arg(long, default_value_t = 1e-4)]
    rate: f64,
    /// Also run LAMMPS (`lmp` on the PATH, or --lmp).
    #[arg(long)]
    lammps: bool,
    /// The LAMMPS executable.
    #[arg(long, value_name = "PATH", default_value = "lmp")]
    lmp: PathBuf,
    /// Write the measurements as CSV here.
    #[arg(long, value_name = "FILE")]
    csv: Option<PathBuf>,
    /// Draw particle-steps/s against N (SVG and PNG) into this directory.
    #[arg(long, value_name = "DIR")]
    plot: Option<PathBuf>,
}

impl From<BenchArgs> for BenchOptions {
    fn from(a: BenchArgs) -> Self {
        BenchOptions {
            n: a.n,
            scalar: a.scalar,
            layout: a.layout,
            threads: a.threads,
            seconds: a.seconds,
            repeat: a.repeat,
            dt: a.dt,
            rate: a.rate,
            lammps: a.lammps,
            lmp: a.lmp,
            csv: a.csv,
            plot: a.plot,
        }
    }
}

/// Parses the arguments, runs, and maps the outcome to an exit code. A
/// panic (a bug) is a failure too: exit code 1 after the panic's message.
pub fn main() -> ExitCode {
    ExitCode::from(main_with_args(std::env::args_os()))
}

/// [`main`] with the arguments given (the first is the program's name) and
/// the exit code returned, for a program that embeds the command line (the
/// Python package's `shearjam` command). Help, `--version` and argument
/// errors are printed as clap prints them and give clap's codes (0, and 2
/// for an error), without exiting the process. The caller leaves SIGINT,
/// SIGTERM and SIGUSR1 at their defaults: `run`, `sweep run` and
/// `reproduce` install their own handlers (see [`signals`]).
pub fn main_with_args<I, T>(args: I) -> u8
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let parsed = negative_numbers(<Cli as clap::CommandFactory>::command())
        .try_get_matches_from(args)
        .and_then(|m| <Cli as clap::FromArgMatches>::from_arg_matches(&m));
    let cli = match parsed {
        Ok(cli) => cli,
        Err(e) => return clap_outcome(&e),
    };
    // The work runs on the main thread's ordinary stack: the neighbour
    // storage is on the heap (`HostList`) and nothing recurses deeply.
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| execute(cli))) {
        Ok(code) => code,
        Err(_) => {
            eprintln!("error: the run failed with a panic (a bug; its message is above)");
            EXIT_FAILURE
        }
    }
}

/// Every option that takes a value takes a negative one too: `--seed -1`
/// reaches the option's own range check ("accepted 0 to ...") instead of
/// clap's "unexpected argument '-1' found" and a usage block.
fn negative_numbers(cmd: clap::Command) -> clap::Command {
    cmd.mut_args(|a| {
        if a.get_action().takes_values() {
            a.allow_negative_numbers(true)
        } else {
            a
        }
    })
    .mut_subcommands(negative_numbers)
}

/// What a clap error becomes. `--help` and `--version` go to standard
/// output through [`crate::io::stdout`] (clap's own print ignores a write
/// error, so `--help >/dev/full` said nothing and exited 0): a closed pipe
/// is quiet, a failed write one line and exit 1. A missing subcommand
/// shows the help on standard error as clap does. Any other argument error
/// is one line ([`one_line_clap`]) and exit 2.
fn clap_outcome(e: &clap::Error) -> u8 {
    use clap::error::ErrorKind;
    match e.kind() {
        ErrorKind::DisplayHelp | ErrorKind::DisplayVersion => {
            match crate::io::stdout::text(&e.render().to_string()) {
                Ok(()) => 0,
                Err(err) => {
                    eprintln!("error: {err}");
                    EXIT_FAILURE
                }
            }
        }
        ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => {
            let _ = e.print();
            EXIT_INPUT
        }
        _ => {
            eprintln!("{}", one_line_clap(&e.render().to_string()));
            EXIT_INPUT
        }
    }
}

/// clap's error text (`error: ...`, a blank line, `tip: ...` lines, a
/// `Usage: ...` line, "For more information ...") as one line: the error,
/// the possible values (`; accepted: a, b`), each tip after a `;`, the usage in parentheses. The integer parser's
/// own words ("invalid digit found in string") say what is accepted.
fn one_line_clap(text: &str) -> String {
    let mut lines = text.lines().map(str::trim).filter(|l| !l.is_empty());
    let first = lines.next().unwrap_or("error: bad arguments");
    let mut out = [
        (
            "invalid digit found in string",
            "accepted a whole number, 0 or more",
        ),
        (
            "cannot parse integer from empty string",
            "empty: accepted a whole number, 0 or more",
        ),
        (
            "number too large to fit in target type",
            "too large for a whole number here",
        ),
    ]
    .iter()
    .find_map(|(theirs, ours)| {
        first
            .strip_suffix(theirs)
            .map(|head| format!("{head}{ours}"))
    })
    .unwrap_or_else(|| first.to_owned());
    for l in lines {
        if let Some(values) = l.strip_prefix("[possible values:") {
            out.push_str("; accepted:");
            out.push_str(values.trim_end_matches(']'));
        } else if l.starts_with("tip:") {
            out.push_str("; ");
            out.push_str(l);
        } else if let Some(usage) = l.strip_prefix("Usage:") {
            out.push_str(&format!(" (usage:{usage})"));
            break;
        }
    }
    out
}

/// The program a job script runs to get this command line again (kept in
/// [`crate::program`], below the commands that use it).
pub use crate::program::{program, set_program};

fn execute(cli: Cli) -> u8 {
    match cli.command {
        Command::Run(args) => report(run_command(args)),
        Command::Plot(args) => report(plot_command(args).map(|_| Status::Done)),
        Command::Analyze(args) => report(analyze_command(args).map(|()| Status::Done)),
        Command::Sweep(cmd) => report_code(sweep_command(cmd)),
        Command::Bench(args) => {
            report(crate::bench::command(&BenchOptions::from(args)).map(|()| Status::Done))
        }
        Command::Completions { shell } => report(
            crate::manual::print(&crate::manual::completions(
                shell,
                <Cli as clap::CommandFactory>::command(),
            ))
            .map(|()| Status::Done),
        ),
        Command::Man => report(
            crate::manual::man(<Cli as clap::CommandFactory>::command())
                .and_then(|page| crate::manual::print(&page))
                .map(|()| Status::Done),
        ),
        Command::Jam(args) => {
            report(crate::jam::command(&crate::jam::JamOptions::from(args)).map(|()| Status::Done))
        }
        Command::Aqs(args) => report(
            signals::install()
                .map_err(anyhow::Error::from)
                .and_then(|stop| crate::aqs::command(&crate::aqs::AqsOptions::from(args), &stop)),
        ),
        Command::Reproduce(args) => report(
            signals::install()
                .map_err(anyhow::Error::from)
                .and_then(|stop| crate::reproduce::command(&args.reproduction(), &stop)),
        ),
    }
}

fn analyze_command(args: AnalyzeArgs) -> anyhow::Result<()> {
    match args.command {
        AnalyzeCommand::Collapse(a) => {
            crate::collapse::command(&a.table, a.out.as_deref(), &a.options())
        }
    }
}

fn sweep_command(cmd: SweepCommand) -> anyhow::Result<u8> {
    match cmd {
        SweepCommand::Plan { file, out } => {
            let r = sweep::plan(&file, &out)?;
            if r.written == 0 {
                crate::outln!(
                    "{} already holds this plan ({} points): nothing to do",
                    out.display(),
                    r.points
                )?;
            } else {
                crate::outln!(
                    "planned {} points in {} (see {}/{})",
                    r.points,
                    out.display(),
                    out.display(),
                    sweep::names::MANIFEST
                )?;
            }
            Ok(0)
        }
        SweepCommand::Run(args) => {
            let stop = signals::install()?;
            let jobs = match args.jobs {
                Some(j) => j,
                None => std::thread::available_parallelism().map_or(1, |n| n.get()),
            };
            args.check_slurm_selection()?;
            let r = sweep::run(&args.dir, args.selection(), jobs, &stop)?;
            if r.outcome() == sweep::SweepOutcome::Interrupted {
                // In a Slurm array task (the time limit's SIGUSR1): say, and
                // write, exactly how to continue, or resubmit.
                if let Ok(task) = std::env::var("SLURM_ARRAY_TASK_ID") {
                    let resubmit = std::env::var(sweep::slurm::RESUBMIT_ENV).as_deref() == Ok("1");
                    eprintln!("{}", sweep::slurm::after_stop(&args.dir, &task, resubmit));
                }
            }
            Ok(match r.outcome() {
                sweep::SweepOutcome::Failed => EXIT_FAILURE,
                sweep::SweepOutcome::Interrupted => EXIT_INTERRUPTED,
                // The points another process holds are its to finish, but
                // they are not complete: 0 would say they are.
                sweep::SweepOutcome::BusyElsewhere => EXIT_BUSY,
                sweep::SweepOutcome::Complete => 0,
            })
        }
        SweepCommand::Slurm {
            dir,
            time,
            throttle,
            points_per_task,
            partition,
            resubmit,
        } => {
            let opts = sweep::SlurmOptions {
                time,
                throttle,
                points_per_task,
                partition,
                resubmit,
            };
            crate::io::stdout::text(&sweep::slurm_script(&dir, &opts)?)?;
            Ok(0)
        }
        SweepCommand::Status { dir, watch } => {
            let Some(every) = watch else {
                crate::io::stdout::text(&sweep::sweep_status(&dir)?.render(&dir))?;
                return Ok(0);
            };
            if !(every.is_finite() && (0.1..=86400.0).contains(&every)) {
                return Err(RunError::Input(format!(
                    "--watch {every}: accepted 0.1 to 86400 seconds"
                ))
                .into());
            }
            use std::io::IsTerminal;
            let tty = std::io::stdout().is_terminal();
            loop {
                let st = sweep::sweep_status(&dir)?;
                // Clear the screen and home the cursor on a terminal: redraw
                // in place; elsewhere a blank line between the tables.
                let (before, after) = if tty {
                    ("\x1b[2J\x1b[H", "")
                } else {
                    ("", "\n")
                };
                crate::io::stdout::text(&format!("{before}{}{after}", st.render(&dir)))?;
                // The reader has gone (`| head`): nothing more to watch for.
                if st.finished() || crate::io::stdout::closed() {
                    return Ok(0);
                }
                std::thread::sleep(std::time::Duration::from_secs_f64(every));
            }
        }
        SweepCommand::Collect { dir } => {
            let r = sweep::collect(&dir)?;
            crate::outln!(
                "wrote {}: {} rows{}",
                r.path.display(),
                r.rows,
                if r.missing > 0 {
                    format!(" ({} incomplete point(s) left out)", r.missing)
                } else {
                    String::new()
                }
            )?;
            Ok(0)
        }
    }
}

fn plot_command(args: PlotArgs) -> anyhow::Result<()> {
    let input = |msg: String| anyhow::Error::from(RunError::Input(msg));
    if let Some(PlotCommand::Run { dir, out }) = args.what {
        let out = out.unwrap_or_else(|| dir.clone());
        let r = crate::plot::plot_run(&dir, &out)?;
        for f in &r.files {
            crate::outln!("wrote {}", f.display())?;
        }
        crate::outln!(
            "plotted {} time-series rows and {} blocking levels ({})",
            r.rows,
            r.levels,
            match r.converged {
                Some(true) => "the error bar reached a plateau",
                Some(false) => "no plateau: the error bar is a lower bound",
                None => "too few samples for an error bar",
            }
        )?;
        return Ok(());
    }
    let (Some(sweep_dir), Some(out)) = (args.sweep_dir, args.out) else {
        return Err(input(
            "plot: give SWEEP_DIR and --out FIGDIR, or `plot run DIR`".into(),
        ));
    };
    let args = PlotSweep {
        sweep_dir,
        table: args.table,
        fit: args.fit,
        out,
    };
    if !args.sweep_dir.is_dir() {
        return Err(input(format!(
            "{}: no such sweep directory",
            args.sweep_dir.display()
        )));
    }
    let table = match args.table {
        None => args.sweep_dir.join("summary.csv"),
        Some(t) if t.is_relative() && !t.exists() => args.sweep_dir.join(t),
        Some(t) => t,
    };
    let points = crate::table::read_table(&table)
        .map_err(|e| input(format!("--table: {}", error::one_line(&e))))?;
    let fit = match &args.fit {
        None => None,
        Some(f) => {
            let text = crate::io::bounded::read_regular_text(f, crate::io::bounded::MAX_TEXT_BYTES)
                .map_err(|e| input(format!("--fit {}: {e}", f.display())))?;
            let fit: crate::table::CollapseFit = serde_json::from_str(&text)
                .map_err(|e| input(format!("--fit {}: not a collapse fit: {e}", f.display())))?;
            fit.check()
                .map_err(|e| input(format!("--fit {}: {e}", f.display())))?;
            Some(fit)
        }
    };
    if points.is_empty() {
        return Err(input(format!("--table {}: no rows", table.display())));
    }
    let files = crate::plot::plot_all(&args.sweep_dir, &points, fit.as_ref(), &args.out)?;
    if files.is_empty() {
        return Err(input(format!(
            "nothing to plot: every point in {} jammed or has no inv_eta",
            table.display()
        )));
    }
    crate::outln!(
        "plot: wrote {} files to {}",
        files.len(),
        args.out.display()
    )?;
    Ok(())
}

fn run_command(args: RunArgs) -> anyhow::Result<Status> {
    let stop = signals::install()?;
    let opts = RunOptions {
        allow_unstable: args.allow_unstable,
        quiet: args.quiet,
        allow_long: args.allow_long,
        threads: args.threads,
        locked: false,
    };
    if let Some(dir) = &args.resume {
        return run::resume(dir, &opts, &stop);
    }
    let resolved = config::load(args.config.as_deref(), &args.set)
        .map_err(|e| RunError::Input(e.to_string()))?;
    let out = args.out.expect("clap requires --out without --resume");
    run::start(&resolved.config, &out, &opts, &stop)
}

/// Prints an error as one line and chooses the exit code.
fn report(result: anyhow::Result<Status>) -> u8 {
    match result {
        Ok(Status::Done) | Ok(Status::Jammed) => 0,
        Ok(Status::Interrupted) => EXIT_INTERRUPTED,
        Err(e) => report_error(e),
    }
}

/// Like [`report`], for commands that choose their own exit code.
fn report_code(result: anyhow::Result<u8>) -> u8 {
    match result {
        Ok(code) => code,
        Err(e) => report_error(e),
    }
}

fn report_error(e: anyhow::Error) -> u8 {
    if let Some(input) = e.downcast_ref::<RunError>() {
        eprintln!("error: {input}");
        EXIT_INPUT
    } else {
        eprintln!("error: {}", error::one_line(&e));
        EXIT_FAILURE
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_range_accepts_a_comma_pair() {
        assert_eq!(parse_range("0.83,0.85"), Ok((0.83, 0.85)));
        assert!(parse_range("0.85,0.83").is_err());
        assert!(parse_range("0.85").is_err());
        assert!(parse_range("a,b").is_err());
    }
}
