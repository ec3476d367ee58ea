//! One state point, end to end: `shearjam run`.
//!
//! This module owns a run from its configuration to its folder: the start
//! (random or from a file) and the resume from a checkpoint (here), what a
//! checkpoint holds ([`state`]), the time step ([`timestep`]), the loop
//! ([`driver`]), the files it writes ([`outputs`]) and the results
//! ([`summary`]). A killed run resumes bit for bit: everything that decides
//! its future is in the checkpointed [`RunState`].

mod clock;
mod driver;
mod feasible;
mod limits;
mod outputs;
mod own;
pub mod progress_file;
pub mod start_file;
mod state;
pub mod summary;
mod timestep;

pub use outputs::TimeseriesRow;
pub use own::{own_loop, OwnLoop};
pub use state::{text_hash, RunState};
pub use summary::{failed_checks, status_in, Summary};
pub use timestep::RECHECK_STEPS;

use crate::checkpoint;
use crate::config::{EnsembleKind, RunConfig, ScalarKind};
use crate::neighbours::HostList;
use crate::signals::StopFlag;
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use shearjam_kernel::{Ensemble, KernelError, Params, Scalar};
use std::path::Path;

/// The most particles a run accepts.
const MAX_PARTICLES: usize = 1 << 24;

/// How a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Reached its strain or time target.
    Done,
    /// Found a mechanically balanced state and stopped.
    Jammed,
    /// Stopped by a signal after writing a checkpoint; resume it.
    Interrupted,
}

/// Options of a run that are not physics (not in the config).
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Run a user `dt` above the stability limit (and flag it).
    pub allow_unstable: bool,
    /// No progress output.
    pub quiet: bool,
    /// Run a request that needs more than [`feasible::MAX_STEPS`] steps, or
    /// whose jamming test cannot pass (`--allow-long`).
    pub allow_long: bool,
    /// Threads for one run's force evaluations (`--threads`; `None`: the
    /// available cores). Used from [`crate::neighbours::ROWS_FROM`]
    /// particles; the results are the same bits for any count.
    pub threads: Option<usize>,
    /// The caller holds the run folder's lock ([`crate::folder::Lock`]: a
    /// sweep holds its point's); otherwise the run takes it, and refuses a
    /// folder another process is writing. A caller that holds it (a sweep)
    /// also says the run's failed checks itself, naming the point: the run
    /// does not print its own `warning: this run's own checks failed`.
    pub locked: bool,
}

/// The threads a run of `n` particles uses for `requested` (`None`: the
/// available cores): 1 below [`crate::neighbours::ROWS_FROM`], where the
/// half list runs on one thread.
pub fn threads_for(n: usize, requested: Option<usize>) -> usize {
    if crate::neighbours::layout_for(n) != crate::neighbours::Layout::Rows {
        return 1;
    }
    requested
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |c| c.get()))
        .clamp(1, MAX_THREADS)
}

/// The most threads one run takes.
pub const MAX_THREADS: usize = 256;

/// The input-error marker (it lives in [`crate::error`]; named here too for
/// the callers that know it as `run::RunError`).
pub use crate::error::RunError;

/// Names of the files of a run directory.
pub mod files {
    /// Results.
    pub const SUMMARY: &str = "summary.json";
    /// Time series.
    pub const TIMESERIES: &str = "timeseries.csv";
    /// Velocity correlation.
    pub const GX: &str = "gx.csv";
    /// Final configuration.
    pub const FINAL: &str = "final.xyz";
    /// Trajectory.
    pub const TRAJECTORY: &str = "trajectory.gsd";
    /// The resolved configuration.
    pub const CONFIG: &str = "config.toml";
    /// Wall-clock and machine facts (not deterministic, so not in the summary).
    pub const LOG: &str = "run.log";
    /// The first line of `timeseries.csv`.
    pub const TIMESERIES_HEADER: &str =
        "time,strain,gamma_dot,energy_per_particle,pressure,p_xy,contact_number,max_speed,dt,step_error\n";
    /// The time series' header with `integrator = "ros2-implicit"`: two more
    /// columns, the step's CG iterations and the tries it rejected.
    pub const TIMESERIES_HEADER_IMPLICIT: &str =
        "time,strain,gamma_dot,energy_per_particle,pressure,p_xy,contact_number,max_speed,dt,step_error,cg_iterations,rejected_steps\n";

    /// The time series' header of a run, implicit or not.
    pub fn timeseries_header(implicit: bool) -> &'static str {
        if implicit {
            TIMESERIES_HEADER_IMPLICIT
        } else {
            TIMESERIES_HEADER
        }
    }
}

/// The checkpoint kind of a run of scalar type `name`: the scalar type is in
/// the checkpoint's header.
fn kind(name: &str) -> String {
    format!("run/{name}")
}

/// Starts a new run of `cfg` in `out`, which must be a new or empty folder
/// (see [`crate::folder`]). Everything the input decides is checked first
/// (the start file, the memory, the box, the time step's stability): bad
/// input writes nothing, not even the folder.
pub fn start(cfg: &RunConfig, out: &Path, opts: &RunOptions, stop: &StopFlag) -> Result<Status> {
    crate::folder::require_new_or_empty(out, "--out")?;
    let state = state::initial_state(cfg)?;
    dispatch(state, out, opts, stop, false)
}

/// The checks a run of `cfg` makes before it writes anything, but the time
/// step's stability (that needs the forces): the start (the start file
/// read and checked, or the random box), the memory it needs, and the step
/// bound of `--allow-long` with `dt` or the automatic dt's cap. `sweep
/// plan` refuses a point that fails them, as `sweep run` would.
pub fn check_request(cfg: &RunConfig) -> Result<()> {
    let st = state::initial_state(cfg)?;
    check_memory(
        cfg.scalar,
        &st.kin.radius,
        st.kin.lx,
        st.kin.ly,
        st.avg.gx.n_bins(),
    )?;
    let step = match cfg.dt {
        None => feasible::Step::Auto(timestep::dt_cap(
            cfg.integrator.kernel(),
            cfg.ensemble == EnsembleKind::Stress,
        )),
        Some(dt) => feasible::Step::Fixed(dt),
    };
    feasible::check_steps(cfg, step, st.kin.lx * st.kin.ly, &RunOptions::default())
}

/// Continues the run in `dir` from its checkpoint; a run without one (killed
/// before its first checkpoint, or a planned sweep point) starts over from
/// its `config.toml`.
pub fn resume(dir: &Path, opts: &RunOptions, stop: &StopFlag) -> Result<Status> {
    if !dir.is_dir() {
        return Err(RunError::Input(format!("--resume {}: no such folder", dir.display())).into());
    }
    // Nothing is read or cut back before the folder is this process's.
    let _lock = if opts.locked {
        None
    } else {
        crate::folder::lock_run(dir)?
    };
    let opts = &RunOptions {
        locked: true,
        ..opts.clone()
    };
    if !checkpoint::exists(dir) {
        // Every run writes its first checkpoint before its first step and
        // keeps its last one: results without one are not a run of ours.
        if dir.join(files::SUMMARY).exists() {
            return Err(RunError::Input(format!(
                "--resume {}: it has a {} but no checkpoint: not a run that shearjam finished here (copied in?); start a new run in another folder",
                dir.display(),
                files::SUMMARY
            ))
            .into());
        }
        let cfg = own_config(dir)?;
        let init_at = match &cfg.init {
            Some(init) => Some(start_file::recorded(dir, init.as_str())?),
            None => None,
        };
        let state = state::initial_state_from(&cfg, init_at.as_deref())?;
        return dispatch(state, dir, opts, stop, false);
    }
    // The scalar type is in the checkpoint's header ("run/f64", "run/f32"),
    // and must agree with the configuration inside it.
    let loaded = checkpoint::load_any::<RunState>(dir, &["run/f64", "run/f32"])
        .map_err(|e| RunError::Input(format!("--resume {}: {e}", dir.display())))?;
    if loaded.kind != kind(loaded.payload.scalar_name()) {
        return Err(RunError::Input(format!(
            "--resume {}: the checkpoint's header says {} but its configuration says scalar = \"{}\"",
            dir.display(),
            loaded.kind,
            loaded.payload.scalar_name()
        ))
        .into());
    }
    if let Some(w) = &loaded.warning {
        eprintln!("warning: {w}");
    }
    let mut state = loaded.payload;
    state.restore_skipped_keys();
    check_identity(dir, &state)?;
    if state.cursor.done {
        return refinish(dir, &state, threads_for(state.kin.x.len(), opts.threads));
    }
    dispatch(state, dir, opts, stop, true)
}

/// How the run in `dir` ended, as its own checkpoint says: `Some` only
/// when `dir` is a folder (not a link), its checkpoint loads, is this
/// folder's run (its identity is the SHA-256 of the `config.toml` there)
/// and says that the run is done, and `summary.json` says the same. A
/// `summary.json` alone (copied in, or left by another run) proves nothing.
pub fn finished_in(dir: &Path) -> Option<Status> {
    if !std::fs::symlink_metadata(dir).is_ok_and(|m| m.is_dir()) {
        return None;
    }
    let said = summary::status_in(dir)?;
    let loaded = checkpoint::load_any::<RunState>(dir, &["run/f64", "run/f32"]).ok()?;
    let st = loaded.payload;
    if loaded.kind != kind(st.scalar_name()) || !st.cursor.done {
        return None;
    }
    let text = read_text(&dir.join(files::CONFIG)).ok()?;
    if state::text_hash(&text) != st.identity.config_sha256 {
        return None;
    }
    let own = if st.avg.jammed_at_strain.is_some() {
        Status::Jammed
    } else {
        Status::Done
    };
    (own == said).then_some(own)
}

/// What `shearjam plot run` needs of a run beyond its time series: the
/// blocking levels of the series its error bar comes from (the per-step
/// strain rate under stress control, `p_xy` under rate control), the
/// estimate chosen from them, and the configuration's ensemble and transient.
#[derive(Clone, Debug)]
pub struct RunBlocking {
    /// Stress control (else rate control).
    pub stress: bool,
    /// Strain discarded before averaging.
    pub transient: f64,
    /// Particles.
    pub n: usize,
    /// The blocked series' name ("gamma_dot" or "p_xy").
    pub quantity: &'static str,
    /// Every level with at least two blocks.
    pub levels: Vec<crate::stats::BlockLevel>,
    /// The level chosen and whether it is a plateau (`None`: too few samples).
    pub estimate: Option<crate::stats::BlockingEstimate>,
}

/// Reads the blocking state of the run in `dir` from its checkpoint (a
/// finished run keeps its last one); an input error naming the folder when
/// it has none or it does not read.
pub fn run_blocking(dir: &Path) -> Result<RunBlocking> {
    let bad = |why: String| -> anyhow::Error {
        RunError::Input(format!("{}: {why}", dir.display())).into()
    };
    if !dir.is_dir() {
        return Err(bad("no such run folder".into()));
    }
    if !checkpoint::exists(dir) {
        return Err(bad(
            "no checkpoint (not a run folder, or killed before its first checkpoint): the blocking curve needs one".into(),
        ));
    }
    let loaded = checkpoint::load_any::<RunState>(dir, &["run/f64", "run/f32"])
        .map_err(|e| bad(crate::error::one_line(&anyhow::Error::from(e))))?;
    let st = loaded.payload;
    let stress = st.config.ensemble == crate::config::EnsembleKind::Stress;
    let b = if stress {
        &st.avg.gamma_dot
    } else {
        &st.avg.p_xy
    };
    Ok(RunBlocking {
        stress,
        transient: st.config.transient,
        n: st.kin.x.len(),
        quantity: if stress { "gamma_dot" } else { "p_xy" },
        levels: b.levels(),
        estimate: b.error(),
    })
}

/// Refuses a checkpoint that is not the run of `dir`: its configuration
/// (by the SHA-256 recorded at the start, and key by key) must be the one
/// in `dir/config.toml`. A missing `config.toml` is written back from the
/// checkpoint.
fn check_identity(dir: &Path, st: &RunState) -> Result<()> {
    let shown = dir.display();
    let own = state::config_hash(&st.config);
    if own != st.identity.config_sha256 {
        return Err(RunError::Input(format!(
            "--resume {shown}: the checkpoint is inconsistent: its configuration's SHA-256 is {own}, its recorded identity {}",
            st.identity.config_sha256
        ))
        .into());
    }
    let path = dir.join(files::CONFIG);
    let text = match read_text(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            eprintln!(
                "warning: {} was missing: written back from the checkpoint",
                path.display()
            );
            return checkpoint::write_atomic(&path, st.config.to_toml().as_bytes())
                .with_context(|| format!("cannot write {}", path.display()));
        }
        Err(e) => {
            return Err(RunError::Input(format!(
                "--resume {shown}: cannot read {}: {e}",
                path.display()
            ))
            .into())
        }
    };
    let cfg = crate::config::load_str(&text, &path.display().to_string(), &[])
        .map_err(|e| {
            RunError::Input(format!(
                "--resume {shown}: {} no longer loads ({e}); it must be the configuration the run started with",
                path.display()
            ))
        })?
        .config;
    if state::config_hash(&cfg) == st.identity.config_sha256 {
        return Ok(());
    }
    let diffs = cfg.differences(&st.config);
    let listed = diffs
        .iter()
        .take(4)
        .map(|(key, file, ck)| format!("{key} = {file} in config.toml, {ck} in the checkpoint"))
        .collect::<Vec<_>>()
        .join("; ");
    Err(RunError::Input(format!(
        "--resume {shown}: the checkpoint is not this folder's run: {}{}{} (a checkpoint of another run, or config.toml edited since the run started); resume refused",
        if listed.is_empty() { "the configurations differ".to_owned() } else { listed },
        if diffs.len() > 4 { format!("; and {} more", diffs.len() - 4) } else { String::new() },
        ""
    ))
    .into())
}

/// A finished run's folder made whole again: `timeseries.csv` and
/// `trajectory.gsd` cut back to their checkpointed state (a later session
/// cannot have added to them, but a copy or an edit can), and the final
/// products (`final.xyz`, `gx.csv`, `summary.json`) rewritten from the
/// checkpoint wherever they are missing or differ, with a warning each.
fn refinish(dir: &Path, st: &RunState, threads: usize) -> Result<Status> {
    let status = if st.avg.jammed_at_strain.is_some() {
        Status::Jammed
    } else {
        Status::Done
    };
    let final_energy = st.cursor.final_energy.ok_or_else(|| {
        RunError::Input(format!(
            "--resume {}: the checkpoint says the run is done but holds no final energy",
            dir.display()
        ))
    })?;
    drop(outputs::Outputs::open(dir, st, true)?);
    let summary = summary::summarize(st, status, final_energy, threads);
    for (name, bytes) in outputs::final_products(st, &summary)? {
        let path = dir.join(name);
        let why = match std::fs::read(&path) {
            Ok(old) if old == bytes => continue,
            // Made by another build or on other threads, the same results.
            Ok(old) if name == files::SUMMARY && same_results(&old, &bytes) => continue,
            Ok(_) => "it differed from the checkpoint's results",
            Err(_) => "it was missing",
        };
        checkpoint::write_atomic(&path, &bytes)
            .with_context(|| format!("cannot write {}", path.display()))?;
        eprintln!("warning: rewrote {} ({why})", path.display());
    }
    Ok(status)
}

/// Whether two `summary.json`s differ at most in their provenance
/// ([`summary::PROVENANCE_KEYS`]).
fn same_results(a: &[u8], b: &[u8]) -> bool {
    let results = |bytes: &[u8]| {
        let mut v: serde_json::Map<String, serde_json::Value> =
            serde_json::from_slice(bytes).ok()?;
        for k in summary::PROVENANCE_KEYS {
            v.remove(k);
        }
        Some(v)
    };
    results(a).is_some_and(|x| Some(x) == results(b))
}

/// The configuration in `dir/config.toml`, which must be as shearjam wrote
/// it (`shearjam run` or `sweep plan`): it loads, and writing it back gives
/// the same bytes. Anything else is not a run of ours to start over.
fn own_config(dir: &Path) -> Result<RunConfig> {
    let path = dir.join(files::CONFIG);
    let shown = dir.display();
    let text = match read_text(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(RunError::Input(format!(
                "--resume {shown}: no checkpoint and no {} there: not a run folder",
                files::CONFIG
            ))
            .into())
        }
        Err(e) => {
            return Err(RunError::Input(format!(
                "--resume {shown}: cannot read {}: {e}",
                path.display()
            ))
            .into())
        }
    };
    let cfg = crate::config::load_str(&text, &path.display().to_string(), &[])
        .map_err(|e| RunError::Input(format!("--resume {shown}: {e}")))?
        .config;
    if cfg.to_toml() != text {
        return Err(RunError::Input(format!(
            "--resume {shown}: {} is not as shearjam wrote it (edited?) and there is no checkpoint: start a new run with it (`shearjam run {} --out NEW`)",
            path.display(),
            path.display()
        ))
        .into());
    }
    Ok(cfg)
}

/// A run folder's small text file (`config.toml`): a regular file of at
/// most [`crate::io::bounded::MAX_TEXT_BYTES`].
fn read_text(path: &Path) -> std::io::Result<String> {
    crate::io::bounded::read_regular_text(path, crate::io::bounded::MAX_TEXT_BYTES)
}

/// Creates the folder of a new run and writes its `config.toml`: called
/// once everything the input decides has been checked.
fn create_run_dir(out: &Path, cfg: &RunConfig) -> Result<()> {
    // The start file's fingerprint before the configuration that names it
    // (a planned point or a restart keeps the one it has: it was checked).
    let fingerprint = match &cfg.init {
        Some(init) if !out.join(start_file::FILE).exists() => {
            Some(start_file::Fingerprint::take(init.path())?)
        }
        _ => None,
    };
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create the output directory {}", out.display()))?;
    if let Some(fp) = fingerprint {
        fp.write(out)?;
    }
    checkpoint::write_atomic(&out.join(files::CONFIG), cfg.to_toml().as_bytes())
        .with_context(|| format!("cannot write {}", out.join(files::CONFIG).display()))?;
    Ok(())
}

/// Picks the scalar type and the cell-list capacity and runs.
fn dispatch(
    state: RunState,
    out: &Path,
    opts: &RunOptions,
    stop: &StopFlag,
    resumed: bool,
) -> Result<Status> {
    let n = state.kin.x.len();
    if n > MAX_PARTICLES {
        return Err(RunError::Input(format!(
            "n = {n} is out of range for a run: accepted up to {MAX_PARTICLES} particles"
        ))
        .into());
    }
    let cutoff = 2.0 * state.kin.radius.iter().fold(0.0f64, |m, &r| m.max(r));
    let (lx, ly) = (state.kin.lx, state.kin.ly);
    check_memory(
        state.config.scalar,
        &state.kin.radius,
        lx,
        ly,
        state.avg.gx.n_bins(),
    )?;
    macro_rules! go {
        ($s:ty) => {{
            let mut l = HostList::<$s>::new(n, lx, ly, cutoff);
            let pool = crate::neighbours::pool(threads_for(n, opts.threads))?;
            l.set_pool(pool.clone());
            driver::run_loop::<$s, _>(state, out, opts, stop, resumed, &mut l, pool.as_deref())
        }};
    }
    match state.config.scalar {
        ScalarKind::F64 => go!(f64),
        ScalarKind::F32 => go!(f32),
    }
}

/// Refuses a run of these particles (`radius`) in an `lx` x `ly` box with
/// `gx_bins` g(x) bins when it needs more memory than the machine has
/// (see [`limits`]), before anything of that size is allocated.
fn check_memory(
    scalar: ScalarKind,
    radius: &[f64],
    lx: f64,
    ly: f64,
    gx_bins: usize,
) -> Result<()> {
    let n = radius.len();
    let cutoff = 2.0 * radius.iter().fold(0.0f64, |m, &r| m.max(r));
    let scalar_bytes = match scalar {
        ScalarKind::F64 => 8,
        ScalarKind::F32 => 4,
    };
    let footprint = limits::Footprint::of(n, lx, ly, cutoff, gx_bins, scalar_bytes);
    let area: f64 = radius.iter().map(|r| std::f64::consts::PI * r * r).sum();
    limits::check(
        &footprint,
        &format!(
            "n = {n} in a {} x {} box (rho = {})",
            crate::config::num(lx),
            crate::config::num(ly),
            crate::config::num(area / (lx * ly))
        ),
    )?;
    Ok(())
}

/// Model parameters of a config.
fn params<S: Scalar>(cfg: &RunConfig) -> Params<S> {
    Params {
        mobility: S::from_f64(cfg.d),
        strain_mobility: S::from_f64(cfg.d_gamma),
        eps: S::one(),
        potential: cfg.alpha,
        ensemble: match cfg.ensemble {
            EnsembleKind::Stress => Ensemble::Stress {
                sigma: S::from_f64(cfg.sigma),
            },
            EnsembleKind::Rate => Ensemble::Rate {
                rate: S::from_f64(cfg.rate),
            },
        },
    }
}

/// A kernel error during setup is the user's input; during the run, a failure.
fn kernel_input(e: impl Into<KernelError>) -> anyhow::Error {
    RunError::Input(e.into().to_string()).into()
}
