//! One state point, end to end: `shearjam run`.
//!
//! This module owns the run loop: the start (random or from a file), the time
//! step (chosen from the kernel's stiffness estimate and re-checked as the run
//! goes), the steady-state averages with blocking error bars, g(x) and xi, the
//! jamming test, the outputs, and the checkpoints that make a killed run
//! resumable bit for bit. Everything that decides the future of a run lives in
//! [`RunState`], which is what a checkpoint stores; wall-clock time only
//! decides *when* checkpoints are written, never what is computed.

use crate::checkpoint::{self, CheckpointError};
use crate::config::{EnsembleKind, RunConfig, ScalarKind};
use crate::io::gsd::{GsdReader, GsdWriter, Snapshot};
use crate::io::{self, xyz};
use crate::neighbours::HostList;
use crate::progress::Progress;
use crate::signals::StopFlag;
use crate::stats::{stationarity, Blocking, Gx};
use anyhow::{bail, Context, Result};
use rand_core::SeedableRng;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use shearjam_kernel::{
    bidisperse_radii, box_for_density, random_positions, Ensemble, KernelError, LeesEdwards,
    Neighbours, Params, Potential, Scalar, System, WORK_PER_PARTICLE,
};
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::Path;
use std::time::Instant;

/// Steps between re-checks of the stability limit.
pub const RECHECK_STEPS: u64 = 1000;
/// Power iterations per stiffness estimate.
const STIFFNESS_ITERATIONS: u32 = 60;
/// Largest automatic time step.
const DT_MAX: f64 = 0.1;
/// Largest relative displacement per step the automatic dt allows: particle
/// speed times dt, and the affine shear of a neighbour pair, below this
/// fraction of the small radius.
const MAX_STEP_DISPLACEMENT: f64 = 0.05;
/// The most particles a run accepts.
const MAX_PARTICLES: usize = 1 << 24;
/// Consecutive steps below the jamming tolerance that make a run jammed.
const JAM_STEPS: u64 = 20;
/// Largest number of coarse gamma-dot blocks kept for the stationarity test.
const MAX_COARSE_BLOCKS: usize = 4096;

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
}

/// The input-error marker (it lives in [`crate::error`]; named here too for
/// the callers that know it as `run::RunError`).
pub use crate::error::RunError;

/// Sums over the averaging window (after the transient).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
struct Window {
    steps: u64,
    t0: f64,
    strain0: f64,
    energy0: f64,
    energy: f64,
    pressure: f64,
    contacts: f64,
    /// `sum A sigma gamma-dot` at step starts (power input).
    power_in: f64,
    /// `sum D sum_i |F_i|^2`.
    diss_particles: f64,
    /// `sum gamma-dot^2 / D_gamma`.
    diss_strain: f64,
}

/// Everything that determines the rest of a run: what a checkpoint holds.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RunState {
    config: RunConfig,
    /// Scalar-type tag of the coordinates ("f64" or "f32").
    scalar: String,
    lx: f64,
    ly: f64,
    gamma: f64,
    remaps: i64,
    /// Coordinates and radii as `f64` (exact for both float types).
    x: Vec<f64>,
    y: Vec<f64>,
    radius: Vec<f64>,
    step: u64,
    time: f64,
    dt: f64,
    dt_auto: bool,
    unstable: bool,
    lambda_max: f64,
    strain_start: f64,
    time_start: f64,
    averaging: bool,
    window: Window,
    gamma_dot: Blocking,
    p_xy: Blocking,
    coarse: Vec<f64>,
    coarse_len: u64,
    coarse_sum: f64,
    coarse_count: u64,
    gx: Gx,
    jam_count: u64,
    jammed_at_strain: Option<f64>,
    last_energy: f64,
    timeseries_bytes: u64,
    frames: u64,
    last_frame_step: Option<u64>,
    next_frame_strain: f64,
    done: bool,
}

/// The results of a run: `summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// Particles.
    pub n: usize,
    /// Packing fraction.
    pub rho: f64,
    /// "stress" or "rate".
    pub ensemble: EnsembleKind,
    /// Applied shear stress (stress ensemble), else null.
    pub sigma: Option<f64>,
    /// Strain rate (rate ensemble), else null.
    pub rate: Option<f64>,
    /// Time step at the end of the run.
    pub dt: f64,
    /// True when dt was chosen automatically.
    pub dt_auto: bool,
    /// The last stability estimate `lambda_max` (Heun needs dt < 2 / lambda_max).
    pub lambda_max: f64,
    /// True when a user dt above the stability limit was run (--allow-unstable).
    pub unstable_dt: bool,
    /// Steps taken.
    pub steps: u64,
    /// Time run.
    pub time: f64,
    /// Total strain accumulated in this run.
    pub strain: f64,
    /// Strain discarded before averaging.
    pub transient: f64,
    /// Strain and time of the averaging window.
    pub averaged_strain: f64,
    /// Time of the averaging window.
    pub averaged_time: f64,
    /// Inverse viscosity: `<gamma-dot>/sigma` (stress) or `rate/<p_xy>` (rate).
    pub inv_eta: Option<f64>,
    /// Its error (blocking analysis).
    pub inv_eta_err: Option<f64>,
    /// Viscosity, `1/inv_eta`.
    pub eta: Option<f64>,
    /// Mean strain rate over the window.
    pub gamma_dot: Option<f64>,
    /// Its blocking error.
    pub gamma_dot_err: Option<f64>,
    /// Mean interaction shear stress.
    pub p_xy: Option<f64>,
    /// Its blocking error.
    pub p_xy_err: Option<f64>,
    /// Integrated autocorrelation time of the measured series (gamma-dot under
    /// stress control, p_xy under rate control), in steps.
    pub tau_int_steps: Option<f64>,
    /// True when the blocking analysis reached a plateau.
    pub error_converged: bool,
    /// Mean pressure.
    pub pressure: Option<f64>,
    /// Mean energy per particle.
    pub energy: Option<f64>,
    /// Mean contact number per particle, `2 contacts / N`.
    pub contacts: Option<f64>,
    /// Power balance over the window: `A sigma <gamma-dot>` ...
    pub power_in: Option<f64>,
    /// ... against `D <sum |F|^2> + <gamma-dot^2>/D_gamma + dU/dt`.
    pub power_dissipated: Option<f64>,
    /// `(in - dissipated) / in`.
    pub power_balance_rel: Option<f64>,
    /// Drift of gamma-dot between the first and last quarter of the window,
    /// in units of their combined error.
    pub drift_sigma: Option<f64>,
    /// False when the gamma-dot series drifts (|drift| >= 3 sigma).
    pub stationary: Option<bool>,
    /// The run found a mechanically balanced state.
    pub jammed: bool,
    /// Strain (of this run) where it jammed.
    pub jammed_at_strain: Option<f64>,
    /// Velocity correlation length (minimum of g(x)).
    pub xi: Option<f64>,
    /// Its error (jackknife over blocks).
    pub xi_err: Option<f64>,
    /// g(x) samples taken.
    pub gx_samples: u64,
    /// Box sides.
    pub lx: f64,
    /// Box side along the gradient.
    pub ly: f64,
    /// Potential exponent.
    pub alpha: f64,
    /// Particle mobility.
    pub d: f64,
    /// Strain mobility.
    pub d_gamma: f64,
    /// Seed of the random start.
    pub seed: u64,
    /// "f64" or "f32".
    pub scalar: ScalarKind,
    /// How the run ended.
    pub status: Status,
    /// shearjam version.
    pub version: &'static str,
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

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
}

const TIMESERIES_HEADER: &str =
    "time,strain,gamma_dot,energy_per_particle,pressure,p_xy,contact_number,max_speed\n";

/// The checkpoint kind of a run of scalar type `name`.
fn kind(name: &str) -> String {
    format!("run/{name}")
}

/// Starts a new run of `cfg` in `out` (which must not hold a run already).
pub fn start(cfg: &RunConfig, out: &Path, opts: &RunOptions, stop: &StopFlag) -> Result<Status> {
    if out.join(files::SUMMARY).exists() || checkpoint::exists(out) {
        return Err(RunError::Input(format!(
            "--out {}: the directory already holds a run (use `shearjam run --resume {}` to continue it, or another --out)",
            out.display(),
            out.display()
        ))
        .into());
    }
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create the output directory {}", out.display()))?;
    let state = initial_state(cfg)?;
    checkpoint::write_atomic(&out.join(files::CONFIG), cfg.to_toml().as_bytes())?;
    dispatch(state, out, opts, stop, false)
}

/// Continues the run in `dir` from its checkpoint.
pub fn resume(dir: &Path, opts: &RunOptions, stop: &StopFlag) -> Result<Status> {
    if !checkpoint::exists(dir) {
        if dir.join(files::SUMMARY).exists() {
            return Ok(Status::Done);
        }
        return Err(RunError::Input(format!(
            "--resume {}: no checkpoint there (a run writes one after its first checkpoint interval)",
            dir.display()
        ))
        .into());
    }
    // The scalar type decides the checkpoint kind: try f64, and f32 only if
    // the f64 attempt found an f32 run's checkpoint (else its error stands).
    let foreign = |e: &CheckpointError| match e {
        CheckpointError::Foreign { .. } => true,
        CheckpointError::Unusable { newest, .. } => {
            matches!(**newest, CheckpointError::Foreign { .. })
        }
        _ => false,
    };
    let loaded = match checkpoint::load::<RunState>(dir, &kind("f64")) {
        Err(e) if foreign(&e) => checkpoint::load::<RunState>(dir, &kind("f32")),
        other => other,
    }
    .map_err(|e| RunError::Input(format!("--resume {}: {e}", dir.display())))?;
    if let Some(w) = &loaded.warning {
        eprintln!("warning: {w}");
    }
    let state = loaded.payload;
    if state.done {
        return Ok(if state.jammed_at_strain.is_some() {
            Status::Jammed
        } else {
            Status::Done
        });
    }
    dispatch(state, dir, opts, stop, true)
}

/// Picks the scalar type and the cell-list capacity and runs.
fn dispatch(
    state: RunState,
    out: &Path,
    opts: &RunOptions,
    stop: &StopFlag,
    resumed: bool,
) -> Result<Status> {
    let n = state.x.len();
    if n > MAX_PARTICLES {
        return Err(RunError::Input(format!(
            "n = {n} is out of range for a run: accepted up to {MAX_PARTICLES} particles"
        ))
        .into());
    }
    let cutoff = 2.0 * state.radius.iter().fold(0.0f64, |m, &r| m.max(r));
    macro_rules! go {
        ($s:ty) => {{
            let mut l = HostList::<$s>::new(n, state.lx, state.ly, cutoff);
            run_loop::<$s, _>(state, out, opts, stop, resumed, &mut l)
        }};
    }
    match state.config.scalar {
        ScalarKind::F64 => go!(f64),
        ScalarKind::F32 => go!(f32),
    }
}

/// Model parameters of a config.
fn params<S: Scalar>(cfg: &RunConfig) -> Params<S> {
    Params {
        mobility: S::from_f64(cfg.d),
        strain_mobility: S::from_f64(cfg.d_gamma),
        eps: S::one(),
        potential: Potential::from_alpha(cfg.alpha).unwrap_or(Potential::Harmonic),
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

/// The starting configuration: read from `init`, or random from `seed`.
fn initial_state(cfg: &RunConfig) -> Result<RunState> {
    let snap = match &cfg.init {
        Some(path) => read_init(Path::new(path))?,
        None => {
            let n = cfg.n;
            let mut radius = vec![0.0f64; n];
            bidisperse_radii(&mut radius);
            let area: f64 = radius.iter().map(|r| std::f64::consts::PI * r * r).sum();
            let (lx, ly) = box_for_density(area, cfg.rho, cfg.aspect);
            let geom = LeesEdwards::new(lx, ly, 0.0).map_err(|e| RunError::Input(e.to_string()))?;
            let (mut x, mut y) = (vec![0.0; n], vec![0.0; n]);
            random_positions(&mut Pcg64::seed_from_u64(cfg.seed), &geom, &mut x, &mut y);
            // Numbered in cell order, so the force loop reads memory in order.
            crate::neighbours::spatial_sort(lx, ly, &mut x, &mut y, &mut radius);
            Snapshot {
                lx,
                ly,
                gamma: 0.0,
                strain: 0.0,
                time: 0.0,
                step: 0,
                x,
                y,
                radius,
                log: Vec::new(),
            }
        }
    };
    let ratio = snap.lx / snap.ly;
    let remaps = ((snap.strain - snap.gamma) / ratio).round();
    let remaps = if remaps.is_finite() { remaps as i64 } else { 0 };
    let lx = snap.lx;
    Ok(RunState {
        config: cfg.clone(),
        scalar: match cfg.scalar {
            ScalarKind::F64 => "f64".into(),
            ScalarKind::F32 => "f32".into(),
        },
        lx: snap.lx,
        ly: snap.ly,
        gamma: snap.gamma,
        remaps,
        x: snap.x,
        y: snap.y,
        radius: snap.radius,
        step: 0,
        time: 0.0,
        dt: cfg.dt.unwrap_or(0.0),
        dt_auto: cfg.dt.is_none(),
        unstable: false,
        lambda_max: 0.0,
        strain_start: f64::NAN,
        time_start: 0.0,
        averaging: false,
        window: Window::default(),
        gamma_dot: Blocking::new(),
        p_xy: Blocking::new(),
        coarse: Vec::new(),
        coarse_len: 1,
        coarse_sum: 0.0,
        coarse_count: 0,
        gx: Gx::new(
            lx,
            ((lx / 2.0) / cfg.gx_bin).ceil().max(2.0) as usize,
            cfg.gx_slab,
        ),
        jam_count: 0,
        jammed_at_strain: None,
        last_energy: 0.0,
        timeseries_bytes: TIMESERIES_HEADER.len() as u64,
        frames: 0,
        last_frame_step: None,
        next_frame_strain: 0.0,
        done: false,
    })
}

/// Reads a start configuration from extended XYZ or GSD (the last frame).
fn read_init(path: &Path) -> Result<Snapshot> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let bad = |e: String| RunError::Input(format!("init = \"{}\": {e}", path.display()));
    let snap = match ext.as_str() {
        "gsd" => {
            let mut r = GsdReader::open(path).map_err(|e| bad(e.to_string()))?;
            let frames = r.frames();
            if frames == 0 {
                return Err(bad("the GSD file has no frames".into()).into());
            }
            let mut s = r
                .read_snapshot(frames - 1)
                .map_err(|e| bad(e.to_string()))?;
            // Exact box sides from the log (the box chunk is f32); positions
            // stay at f32 precision: use final.xyz for an exact restart.
            let logged = |key: &str| s.log.iter().find(|(k, _)| k == key).map(|(_, v)| *v);
            if let (Some(lx), Some(ly)) = (logged("box/lx"), logged("box/ly")) {
                if (lx - s.lx).abs() <= 1e-6 * lx && (ly - s.ly).abs() <= 1e-6 * ly {
                    s.lx = lx;
                    s.ly = ly;
                    for v in s.x.iter_mut() {
                        *v = crate::io::gsd::wrap_into(*v, lx);
                    }
                    for v in s.y.iter_mut() {
                        *v = crate::io::gsd::wrap_into(*v, ly);
                    }
                }
            }
            s
        }
        _ => xyz::read_xyz(path).map_err(|e| bad(e.to_string()))?,
    };
    Ok(snap)
}

/// A kernel error during setup is the user's input; during the run, a failure.
fn kernel_input(e: KernelError) -> anyhow::Error {
    RunError::Input(e.to_string()).into()
}

struct Outputs {
    timeseries: BufWriter<File>,
    gsd: GsdWriter,
}

fn open_outputs(out: &Path, st: &RunState, resumed: bool) -> Result<Outputs> {
    let ts_path = out.join(files::TIMESERIES);
    let gsd_path = out.join(files::TRAJECTORY);
    if resumed {
        // Cut both back to the checkpoint, then append.
        let f = OpenOptions::new()
            .write(true)
            .open(&ts_path)
            .with_context(|| format!("cannot open {}", ts_path.display()))?;
        f.set_len(st.timeseries_bytes)?;
        drop(f);
        let mut gsd = GsdWriter::open_append(&gsd_path)
            .with_context(|| format!("cannot reopen {}", gsd_path.display()))?;
        gsd.truncate_frames(st.frames)?;
        let f = OpenOptions::new().append(true).open(&ts_path)?;
        Ok(Outputs {
            timeseries: BufWriter::new(f),
            gsd,
        })
    } else {
        let mut f = File::create(&ts_path)
            .with_context(|| format!("cannot create {}", ts_path.display()))?;
        f.write_all(TIMESERIES_HEADER.as_bytes())?;
        debug_assert_eq!(st.timeseries_bytes, TIMESERIES_HEADER.len() as u64);
        let gsd = GsdWriter::create(&gsd_path, concat!("shearjam ", env!("CARGO_PKG_VERSION")))?;
        Ok(Outputs {
            timeseries: BufWriter::new(f),
            gsd,
        })
    }
}

/// The state's snapshot for output.
fn snapshot(st: &RunState) -> Snapshot {
    Snapshot {
        lx: st.lx,
        ly: st.ly,
        gamma: st.gamma,
        strain: st.remaps as f64 * (st.lx / st.ly) + st.gamma,
        time: st.time,
        step: st.step,
        x: st.x.clone(),
        y: st.y.clone(),
        radius: st.radius.clone(),
        log: Vec::new(),
    }
}

/// Copies the kernel state into the run state (exact: f32 -> f64 is exact).
fn sync_from<S: Scalar, B: AsRef<[S]> + AsMut<[S]>>(st: &mut RunState, sys: &System<S, B>) {
    for (d, s) in st.x.iter_mut().zip(sys.x()) {
        *d = s.to_f64();
    }
    for (d, s) in st.y.iter_mut().zip(sys.y()) {
        *d = s.to_f64();
    }
    st.gamma = sys.geometry().gamma().to_f64();
    st.remaps = sys.geometry().remaps();
}

/// Chooses the automatic dt from a stiffness estimate and the current speeds.
fn auto_dt(safety: f64, lambda_max: f64, max_speed: f64, gamma_dot: f64, cutoff: f64) -> f64 {
    let stable = if lambda_max > 0.0 {
        safety * 2.0 / lambda_max
    } else {
        f64::INFINITY
    };
    let small = 0.5 * MAX_STEP_DISPLACEMENT;
    let by_speed = if max_speed > 0.0 {
        small / max_speed
    } else {
        f64::INFINITY
    };
    let by_shear = if gamma_dot.abs() > 0.0 {
        small / (gamma_dot.abs() * cutoff)
    } else {
        f64::INFINITY
    };
    stable.min(by_speed).min(by_shear).min(DT_MAX)
}

fn run_loop<S: Scalar, N: Neighbours<S>>(
    mut st: RunState,
    out: &Path,
    opts: &RunOptions,
    stop: &StopFlag,
    resumed: bool,
    cells: &mut N,
) -> Result<Status> {
    let cfg = st.config.clone();
    let n = st.x.len();
    let conv = |v: &[f64]| v.iter().map(|&a| S::from_f64(a)).collect::<Vec<S>>();
    let mut geom = LeesEdwards::new(
        S::from_f64(st.lx),
        S::from_f64(st.ly),
        S::from_f64(st.gamma),
    )
    .map_err(kernel_input)?;
    geom.set_strain(S::from_f64(st.gamma), st.remaps);
    let mut sys = System::new(
        geom,
        params::<S>(&cfg),
        conv(&st.x),
        conv(&st.y),
        conv(&st.radius),
        vec![S::zero(); WORK_PER_PARTICLE * n],
    )
    .map_err(kernel_input)?;
    sys.set_strain(S::from_f64(st.gamma), st.remaps)
        .map_err(kernel_input)?;
    let area = st.lx * st.ly;
    let cutoff = sys.cutoff().to_f64();
    let stress = cfg.ensemble == EnsembleKind::Stress;
    let drive = if stress { cfg.sigma } else { cfg.rate };

    let mut outputs = open_outputs(out, &st, resumed)?;
    if !resumed {
        // The first stability estimate decides (or checks) dt.
        let m = crate::dispatch::measure(&mut sys, cells).map_err(kernel_input)?;
        let stiff = crate::dispatch::stiffness(&mut sys, cells, STIFFNESS_ITERATIONS)
            .map_err(kernel_input)?;
        st.lambda_max = stiff.lambda_max;
        let gd0 = if stress {
            cfg.d_gamma * (area * cfg.sigma - m.du_dgamma.to_f64())
        } else {
            cfg.rate
        };
        let speed = cfg.d * m.max_f2.to_f64().sqrt();
        if st.dt_auto {
            st.dt = auto_dt(cfg.dt_safety, stiff.lambda_max, speed, gd0, cutoff);
        } else if st.dt >= stiff.stable_dt() {
            if !opts.allow_unstable {
                return Err(RunError::Input(format!(
                    "dt = {} is above the stability limit {:.4e} of this state (Heun needs dt < 2/lambda_max, lambda_max = {:.4e}): leave dt unset to choose it automatically, or pass --allow-unstable to run it anyway (flagged in summary.json)",
                    st.dt,
                    stiff.stable_dt(),
                    stiff.lambda_max
                ))
                .into());
            }
            st.unstable = true;
        }
        st.strain_start = sys.geometry().total_strain();
        st.time_start = st.time;
        st.last_energy = m.energy.to_f64();
        // The first frame is the starting configuration.
        write_frame(&mut outputs, &mut st)?;
        st.next_frame_strain = st.strain_start + cfg.frame_every;
    }
    let target_strain = cfg.total_strain_target();
    let target_time = cfg.time;
    let label = format!(
        "n={} rho={:.4} {}={:e}",
        n,
        cfg_rho(&st),
        if stress { "sigma" } else { "rate" },
        drive
    );
    let mut progress = if opts.quiet {
        None
    } else {
        Some(Progress::new(&label, target_strain, target_time))
    };
    let mut last_checkpoint = Instant::now();
    let started = Instant::now();
    let mut dt = S::from_f64(st.dt);
    let jam_speed = cfg.jam_tol * cfg.sigma;
    let inv_n = 1.0 / n as f64;

    let status = loop {
        let strain_now = sys.geometry().total_strain() - st.strain_start;
        let time_now = st.time - st.time_start;
        let finished = target_strain.is_some_and(|t| strain_now >= t)
            || target_time.is_some_and(|t| time_now >= t);
        if finished {
            break Status::Done;
        }
        if stop.requested() {
            break Status::Interrupted;
        }

        // Re-check the stability limit now and then.
        if st.step > 0 && st.step % RECHECK_STEPS == 0 {
            let stiff = crate::dispatch::stiffness(&mut sys, cells, STIFFNESS_ITERATIONS)
                .context("stiffness estimate")?;
            st.lambda_max = stiff.lambda_max;
            if st.dt_auto {
                let m = crate::dispatch::measure(&mut sys, cells)?;
                let gd = if stress {
                    cfg.d_gamma * (area * cfg.sigma - m.du_dgamma.to_f64())
                } else {
                    cfg.rate
                };
                let want = auto_dt(
                    cfg.dt_safety,
                    stiff.lambda_max,
                    cfg.d * m.max_f2.to_f64().sqrt(),
                    gd,
                    cutoff,
                );
                // Shrink at once when needed; grow only by a clear margin and
                // not while averaging, so the window's steps stay equal.
                if want < st.dt || (!st.averaging && want > 1.25 * st.dt) {
                    st.dt = want;
                    dt = S::from_f64(st.dt);
                }
            } else if st.dt >= stiff.stable_dt() && !st.unstable {
                if !opts.allow_unstable {
                    sync_from(&mut st, &sys);
                    checkpoint::save(out, &kind(S::NAME), &st)?;
                    bail!(
                        "dt = {} has become unstable at strain {:.4} (limit {:.4e}); the state is checkpointed: rerun with a smaller dt from {}/final.xyz, or --allow-unstable",
                        st.dt,
                        strain_now,
                        stiff.stable_dt(),
                        out.display()
                    );
                }
                st.unstable = true;
            }
        }

        let time_before = st.time;
        let strain_before = sys.geometry().total_strain() - st.strain_start;
        let rep = crate::dispatch::step(&mut sys, cells, dt).context("Heun step")?;
        st.step += 1;
        st.time += st.dt;
        let gd = rep.gamma_dot.to_f64();
        let gd0 = rep.gamma_dot_start.to_f64();
        let energy = rep.energy.to_f64();
        st.last_energy = energy;

        // Jamming: forces and the strain "force" vanish (stress control).
        if stress {
            let still = rep.max_speed.to_f64() < jam_speed && gd.abs() < jam_speed * cfg.d_gamma;
            st.jam_count = if still { st.jam_count + 1 } else { 0 };
            if st.jam_count >= JAM_STEPS {
                st.jammed_at_strain = Some(sys.geometry().total_strain() - st.strain_start);
                break Status::Jammed;
            }
        }

        // The averaging window opens after the transient.
        if !st.averaging && strain_before >= cfg.transient {
            st.averaging = true;
            st.window = Window {
                t0: time_before,
                strain0: strain_before,
                energy0: energy,
                ..Window::default()
            };
        }
        if st.averaging {
            let w = &mut st.window;
            w.steps += 1;
            w.energy += energy;
            w.pressure += rep.pressure.to_f64();
            w.contacts += rep.contacts as f64;
            w.power_in += area * cfg.sigma * gd0;
            w.diss_particles += cfg.d * rep.sum_f2.to_f64();
            w.diss_strain += gd0 * gd0 / cfg.d_gamma;
            st.gamma_dot.push(gd);
            st.p_xy.push(rep.p_xy.to_f64());
            st.coarse_sum += gd;
            st.coarse_count += 1;
            if st.coarse_count == st.coarse_len {
                st.coarse.push(st.coarse_sum / st.coarse_len as f64);
                st.coarse_sum = 0.0;
                st.coarse_count = 0;
                if st.coarse.len() >= MAX_COARSE_BLOCKS {
                    st.coarse = st.coarse.chunks(2).map(|c| 0.5 * (c[0] + c[1])).collect();
                    st.coarse_len *= 2;
                }
            }
            if st.step % cfg.gx_every == 0 {
                sync_from(&mut st, &sys);
                let (_, vy) = sys.buffers();
                let vy: Vec<f64> = vy.iter().map(|v| v.to_f64()).collect();
                st.gx.add_sample(st.lx, st.ly, st.gamma, &st.x, &st.y, &vy);
            }
        }

        if st.step % cfg.sample_every == 0 {
            let line = format!(
                "{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e}\n",
                time_before - st.time_start,
                strain_before,
                gd,
                energy * inv_n,
                rep.pressure.to_f64(),
                rep.p_xy.to_f64(),
                2.0 * rep.contacts as f64 * inv_n,
                rep.max_speed.to_f64()
            );
            outputs.timeseries.write_all(line.as_bytes())?;
            st.timeseries_bytes += line.len() as u64;
        }
        let strain_after = sys.geometry().total_strain();
        if cfg.frame_every > 0.0 && strain_after >= st.next_frame_strain {
            sync_from(&mut st, &sys);
            write_frame(&mut outputs, &mut st)?;
            st.next_frame_strain = strain_after + cfg.frame_every;
        }

        if let Some(p) = progress.as_mut() {
            let (w, strain_start, time_now) =
                (&st.window, st.strain_start, st.time - st.time_start);
            let averaging = st.averaging && stress;
            let contacts = rep.contacts;
            p.update(strain_after - strain_start, time_now, &|| {
                let inv = if averaging {
                    (strain_after - strain_start - w.strain0) / (time_now - w.t0) / cfg.sigma
                } else {
                    f64::NAN
                };
                format!("inv_eta≈{inv:.3e} z={:.2}", 2.0 * contacts as f64 * inv_n)
            });
        }
        if last_checkpoint.elapsed().as_secs_f64() >= cfg.checkpoint_every {
            outputs.timeseries.flush()?;
            sync_from(&mut st, &sys);
            checkpoint::save(out, &kind(S::NAME), &st)?;
            last_checkpoint = Instant::now();
        }
    };

    sync_from(&mut st, &sys);
    outputs.timeseries.flush()?;
    outputs.timeseries.get_ref().sync_data()?;
    if status == Status::Interrupted {
        checkpoint::save(out, &kind(S::NAME), &st)?;
        if let Some(p) = progress.as_mut() {
            p.finish(&format!(
                "interrupted by {}: checkpoint written; continue with `shearjam run --resume {}`",
                stop.signal_name().unwrap_or("a stop request"),
                out.display()
            ));
        }
        return Ok(status);
    }

    // Final products: last frame, final.xyz, gx.csv, summary.json.
    let final_energy = crate::dispatch::measure(&mut sys, cells)?.energy.to_f64();
    if st.last_frame_step != Some(st.step) {
        write_frame(&mut outputs, &mut st)?;
    }
    xyz::save_xyz(out.join(files::FINAL), &snapshot(&st))?;
    io::write_gx(&out.join(files::GX), &st.gx)?;
    let summary = summarize(&st, status, final_energy);
    let json = serde_json::to_string_pretty(&summary)? + "\n";
    checkpoint::write_atomic(&out.join(files::SUMMARY), json.as_bytes())?;
    st.done = true;
    checkpoint::save(out, &kind(S::NAME), &st)?;
    let log = format!(
        "shearjam {}\nwall_seconds {:.3}\nsteps_this_session {}\nscalar {}\nstatus {:?}\n",
        env!("CARGO_PKG_VERSION"),
        started.elapsed().as_secs_f64(),
        st.step,
        S::NAME,
        status
    );
    let _ = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(out.join(files::LOG))
        .and_then(|mut f| f.write_all(log.as_bytes()));
    if let Some(p) = progress.as_mut() {
        p.finish(&match status {
            Status::Jammed => format!(
                "jammed at strain {:.6}: a mechanically balanced state (summary in {})",
                summary.jammed_at_strain.unwrap_or(f64::NAN),
                out.display()
            ),
            _ => format!(
                "done: inv_eta = {} ± {} (summary in {})",
                fmt_opt(summary.inv_eta),
                fmt_opt(summary.inv_eta_err),
                out.display()
            ),
        });
    }
    Ok(status)
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.4e}"))
        .unwrap_or_else(|| "n/a".into())
}

fn cfg_rho(st: &RunState) -> f64 {
    let a: f64 = st.radius.iter().map(|r| std::f64::consts::PI * r * r).sum();
    a / (st.lx * st.ly)
}

fn write_frame(outputs: &mut Outputs, st: &mut RunState) -> Result<()> {
    let mut s = snapshot(st);
    // GSD stores the box in f32: keep the exact sides for restarts.
    s.log = vec![
        ("shear/remaps".to_string(), st.remaps as f64),
        ("box/lx".to_string(), st.lx),
        ("box/ly".to_string(), st.ly),
    ];
    outputs.gsd.write_frame(&s)?;
    st.frames += 1;
    st.last_frame_step = Some(st.step);
    Ok(())
}

fn summarize(st: &RunState, status: Status, final_energy: f64) -> Summary {
    let cfg = &st.config;
    let stress = cfg.ensemble == EnsembleKind::Stress;
    let strain = st.remaps as f64 * (st.lx / st.ly) + st.gamma - st.strain_start;
    let time = st.time - st.time_start;
    let w = &st.window;
    let jammed = status == Status::Jammed;
    let avg = st.averaging && w.steps > 1 && !jammed;
    let k = w.steps as f64;
    let window_time = time - w.t0;
    let window_strain = strain - w.strain0;
    let gd_est = st.gamma_dot.error();
    let pxy_est = st.p_xy.error();
    let gamma_dot = avg.then(|| window_strain / window_time);
    let gamma_dot_err = if avg { gd_est.map(|e| e.error) } else { None };
    let p_xy = if avg { st.p_xy.mean() } else { None };
    let p_xy_err = if avg { pxy_est.map(|e| e.error) } else { None };
    let (inv_eta, inv_eta_err) = if jammed {
        (Some(0.0), Some(0.0))
    } else if stress {
        (
            gamma_dot.map(|g| g / cfg.sigma),
            gamma_dot_err.map(|e| e / cfg.sigma),
        )
    } else {
        match (p_xy, p_xy_err) {
            (Some(p), Some(e)) if p != 0.0 => (Some(cfg.rate / p), Some(cfg.rate * e / (p * p))),
            _ => (None, None),
        }
    };
    let eta = inv_eta.and_then(|v| finite(1.0 / v));
    // The series whose mean is the result: gamma-dot (stress), p_xy (rate).
    let primary = if stress { gd_est } else { pxy_est };
    let (power_in, power_dissipated, power_balance_rel) = if avg && stress {
        let pin = w.power_in / k;
        let pout =
            (w.diss_particles + w.diss_strain) / k + (final_energy - w.energy0) / window_time;
        (Some(pin), Some(pout), finite((pin - pout) / pin))
    } else {
        (None, None, None)
    };
    let stat = (avg && st.coarse.len() >= 8).then(|| stationarity(&st.coarse));
    let xi = st.gx.xi();
    let n = st.x.len();
    Summary {
        n,
        rho: cfg_rho(st),
        ensemble: cfg.ensemble,
        sigma: stress.then_some(cfg.sigma),
        rate: (!stress).then_some(cfg.rate),
        dt: st.dt,
        dt_auto: st.dt_auto,
        lambda_max: st.lambda_max,
        unstable_dt: st.unstable,
        steps: st.step,
        time,
        strain,
        transient: cfg.transient,
        averaged_strain: if avg { window_strain } else { 0.0 },
        averaged_time: if avg { window_time } else { 0.0 },
        inv_eta: inv_eta.and_then(finite),
        inv_eta_err: inv_eta_err.and_then(finite),
        eta,
        gamma_dot: gamma_dot.and_then(finite),
        gamma_dot_err: gamma_dot_err.and_then(finite),
        p_xy: p_xy.and_then(finite),
        p_xy_err: p_xy_err.and_then(finite),
        tau_int_steps: if avg {
            primary.map(|e| e.tau_int).and_then(finite)
        } else {
            None
        },
        error_converged: avg && primary.is_some_and(|e| e.converged),
        pressure: avg.then(|| w.pressure / k).and_then(finite),
        energy: avg.then(|| w.energy / k / n as f64).and_then(finite),
        contacts: avg
            .then(|| 2.0 * w.contacts / k / n as f64)
            .and_then(finite),
        power_in,
        power_dissipated,
        power_balance_rel,
        drift_sigma: stat.as_ref().and_then(|s| finite(s.drift_sigma)),
        stationary: stat.as_ref().map(|s| s.stationary),
        jammed,
        jammed_at_strain: st.jammed_at_strain,
        xi: xi.map(|v| v.0).and_then(finite),
        xi_err: xi.map(|v| v.1).and_then(finite),
        gx_samples: st.gx.samples(),
        lx: st.lx,
        ly: st.ly,
        alpha: cfg.alpha,
        d: cfg.d,
        d_gamma: cfg.d_gamma,
        seed: cfg.seed,
        scalar: cfg.scalar,
        status,
        version: env!("CARGO_PKG_VERSION"),
    }
}
