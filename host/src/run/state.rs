//! What a checkpoint holds: everything that decides the rest of a run,
//! grouped as the packing and its clock ([`Kinematics`]), the running
//! averages ([`Averages`]) and how far the outputs have got ([`Cursor`]),
//! and how a run's first state is made (a random start or a file).

use super::clock::{Grid, TimeBins};
use super::RunError;
use crate::config::{num, RunConfig, ScalarKind};
use crate::io::gsd::{GsdMark, GsdReader, Snapshot};
use crate::io::xyz;
use crate::stats::{Blocking, Gx};
use anyhow::Result;
use rand_core::SeedableRng;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use shearjam_kernel::{
    bidisperse_radii, box_for_density, random_positions, LeesEdwards, Scalar, System,
};
use std::path::Path;

/// The fewest particles a run takes (the `n` key's lower end).
const MIN_PARTICLES: usize = 4;

/// Largest number of coarse gamma-dot blocks kept for the stationarity test.
const MAX_COARSE_BLOCKS: usize = 4096;

/// Most g(x) bins a run keeps (each costs 16 bytes in up to 65 sample
/// blocks, in memory and in every checkpoint).
pub(super) const MAX_GX_BINS: usize = 1 << 16;

/// Everything that determines the rest of a run: what a checkpoint holds.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RunState {
    /// The resolved configuration.
    pub(super) config: RunConfig,
    /// The packing, the strain and the clock.
    pub(super) kin: Kinematics,
    /// The averages and the jamming test.
    pub(super) avg: Averages,
    /// How far each output has been written.
    pub(super) cursor: Cursor,
    /// Which run this is: a resume refuses a folder whose `config.toml`
    /// says otherwise.
    pub(super) identity: Identity,
    /// The error-controlled integrator's state (`integrator =
    /// "ros2-implicit"` only). Last, and read as `None` from a payload that
    /// ends before it: the checkpoints of the other integrators keep format
    /// 5's bytes, and those written before it load.
    #[serde(default, deserialize_with = "absent_is_none")]
    pub(super) implicit: Option<ImplicitRun>,
}

/// What a run with `integrator = "ros2-implicit"` carries beyond the other
/// integrators': the controller (the next step's length, the last accepted
/// step's stages, CG's starting guesses) so that a resume takes the same
/// steps, the counts the summary reports, and the configuration's
/// `tolerance` (which the configuration's checkpointed form skips, so that
/// it keeps format 5's layout).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub(super) struct ImplicitRun {
    /// The configuration's `tolerance` key, as given (`None`: unset).
    pub tolerance_key: Option<f64>,
    /// The next step's first try.
    pub dt_next: f64,
    /// The last accepted step's stages (`2n + 1` each), or empty.
    pub k1: Vec<f64>,
    pub k2: Vec<f64>,
    /// Accepted steps, rejected tries and CG iterations of this run.
    pub accepted: u64,
    pub rejected: u64,
    pub cg_iterations: u64,
    /// The last step's rejected tries and CG iterations (its time-series
    /// row).
    pub last_rejected: u32,
    pub last_cg_iterations: u32,
}

/// `Option<T>` that is `None` when the payload has ended before it (a
/// checkpoint written without the field, which comes last).
fn absent_is_none<'de, D, T>(d: D) -> std::result::Result<Option<T>, D::Error>
where
    D: serde::Deserializer<'de>,
    T: Deserialize<'de>,
{
    Ok(Option::<T>::deserialize(d).unwrap_or(None))
}

impl RunState {
    /// After a checkpoint is read: the configuration's `tolerance`, which
    /// its checkpointed form skips, from the implicit integrator's state.
    pub(super) fn restore_skipped_keys(&mut self) {
        self.config.tolerance = self.implicit.as_ref().and_then(|i| i.tolerance_key);
    }

    /// The time series' header of this run.
    pub(super) fn timeseries_header(&self) -> &'static str {
        super::files::timeseries_header(self.config.integrator.implicit())
    }
}

/// The identity of a run: the SHA-256 of its resolved configuration (as
/// `config.toml` holds it) and the checkpoint format it was written in.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, Eq)]
pub(super) struct Identity {
    /// SHA-256 of [`RunConfig::to_toml`], lowercase hex.
    pub config_sha256: String,
    /// [`crate::checkpoint::FORMAT_VERSION`] when the run started.
    pub format: u32,
}

impl Identity {
    /// The identity of a run of `cfg`.
    pub fn of(cfg: &RunConfig) -> Self {
        Self {
            config_sha256: config_hash(cfg),
            format: crate::checkpoint::FORMAT_VERSION,
        }
    }
}

/// SHA-256 of the resolved configuration's TOML, lowercase hex.
pub(super) fn config_hash(cfg: &RunConfig) -> String {
    text_hash(&cfg.to_toml())
}

/// SHA-256 of `text`, lowercase hex: [`config_hash`] of the configuration
/// whose TOML it is.
pub fn text_hash(text: &str) -> String {
    use sha2::{Digest, Sha256};
    Sha256::digest(text.as_bytes())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The packing, the strain and the clock, with the time step.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub(super) struct Kinematics {
    pub lx: f64,
    pub ly: f64,
    pub gamma: f64,
    pub remaps: i64,
    /// Coordinates and radii as `f64` (exact for both float types).
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub radius: Vec<f64>,
    pub step: u64,
    pub time: f64,
    pub dt: f64,
    pub dt_auto: bool,
    /// The unit of the statistics' clock ([`super::clock`]): the user's dt,
    /// or [`super::timestep::AUTO_TICK`].
    pub tick: f64,
    /// A user dt above the stability limit was run (--allow-unstable).
    pub unstable: bool,
    /// The last stability estimate.
    pub lambda_max: f64,
    /// The step of the last stability estimate.
    pub last_recheck: u64,
    /// The accuracy rule, not the stability limit, bound the automatic dt
    /// at the last estimate.
    pub speed_bound: bool,
    /// Total strain and time at the start of this run (an init file may
    /// carry strain and time of its own).
    pub strain_start: f64,
    pub time_start: f64,
    /// Periodic images crossed by each particle (the kernel counts them as
    /// it wraps and remaps): the unwrapped reduced coordinates are
    /// `x + image_x Lx`, `y + image_y Ly`.
    pub image_x: Vec<i32>,
    pub image_y: Vec<i32>,
}

/// Time integrals over the averaging window (after the transient): each
/// step's value (at its start) times its dt. A mean is the integral over
/// the window's time.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub(super) struct Window {
    pub steps: u64,
    pub t0: f64,
    pub strain0: f64,
    pub energy0: f64,
    pub energy: f64,
    pub pressure: f64,
    pub contacts: f64,
    /// `int p_xy dt`.
    pub p_xy: f64,
    /// `int A sigma gamma-dot dt` (power input).
    pub power_in: f64,
    /// `int D sum_i |F_i|^2 dt`.
    pub diss_particles: f64,
    /// `int gamma-dot^2 / D_gamma dt`.
    pub diss_strain: f64,
    /// The smallest and largest dt of the window's steps.
    pub dt_min: f64,
    pub dt_max: f64,
}

/// Block means of gamma-dot for the stationarity test, halved in number
/// (blocks doubled in length) whenever they reach [`MAX_COARSE_BLOCKS`].
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub(super) struct Coarse {
    pub blocks: Vec<f64>,
    pub len: u64,
    pub sum: f64,
    pub count: u64,
}

impl Coarse {
    fn new() -> Self {
        Self {
            blocks: Vec::new(),
            len: 1,
            sum: 0.0,
            count: 0,
        }
    }

    pub fn push(&mut self, v: f64) {
        self.sum += v;
        self.count += 1;
        if self.count == self.len {
            self.blocks.push(self.sum / self.len as f64);
            self.sum = 0.0;
            self.count = 0;
            if self.blocks.len() >= MAX_COARSE_BLOCKS {
                self.blocks = self.blocks.chunks(2).map(|c| 0.5 * (c[0] + c[1])).collect();
                self.len *= 2;
            }
        }
    }
}

/// The running averages, g(x) and the jamming test.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub(super) struct Averages {
    /// The transient is over and the window is open.
    pub averaging: bool,
    pub window: Window,
    pub gamma_dot: Blocking,
    pub p_xy: Blocking,
    pub coarse: Coarse,
    /// Equal-time bins of (gamma-dot, p_xy) feeding `gamma_dot`, `p_xy` and
    /// `coarse`, one tick long.
    pub bins: TimeBins<2>,
    pub gx: Gx,
    /// Consecutive steps below the jamming tolerance.
    pub jam_count: u64,
    pub jammed_at_strain: Option<f64>,
    pub last_energy: f64,
}

/// How far the outputs have been written: a resume cuts them back to this.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub(super) struct Cursor {
    /// Length of `timeseries.csv`.
    pub timeseries_bytes: u64,
    /// CRC32 of those bytes (a resume checks the file is this run's).
    pub timeseries_crc: u32,
    /// `trajectory.gsd` as it was (its length and the parts later frames
    /// rewrite); `None` before its first frame.
    pub gsd: Option<GsdMark>,
    pub frames: u64,
    pub last_frame_step: Option<u64>,
    pub next_frame_strain: f64,
    /// The time series' rows: every `sample_every` ticks from the run's start.
    pub rows: Grid,
    /// The g(x) samples: every `gx_every` ticks (while averaging).
    pub gx_samples: Grid,
    /// Energy of the last state of a finished run (for rewriting its
    /// summary); `None` until it is done.
    pub final_energy: Option<f64>,
    /// The run is finished and its final products are written.
    pub done: bool,
}

impl RunState {
    /// Sets the statistics' clock to `tick` from time `origin`: the bins,
    /// and the grids of the rows and the g(x) samples (a new run, once its
    /// first dt is chosen).
    pub(super) fn start_clock(&mut self, tick: f64, origin: f64) {
        self.kin.tick = tick;
        self.avg.bins = TimeBins::new(tick);
        self.cursor.rows = Grid::new(origin, self.config.sample_every as f64 * tick);
        self.cursor.gx_samples = Grid::new(origin, self.config.gx_every as f64 * tick);
    }

    /// The scalar type's name ("f64" or "f32").
    pub(super) fn scalar_name(&self) -> &'static str {
        match self.config.scalar {
            ScalarKind::F64 => "f64",
            ScalarKind::F32 => "f32",
        }
    }

    /// Total strain `remaps Lx/Ly + gamma` of the saved state.
    pub(super) fn total_strain(&self) -> f64 {
        let k = &self.kin;
        k.remaps as f64 * (k.lx / k.ly) + k.gamma
    }

    /// The packing fraction of the saved packing.
    pub(super) fn rho(&self) -> f64 {
        let k = &self.kin;
        let a: f64 = k.radius.iter().map(|r| std::f64::consts::PI * r * r).sum();
        a / (k.lx * k.ly)
    }

    /// The state's snapshot for output.
    pub(super) fn snapshot(&self) -> Snapshot {
        let k = &self.kin;
        Snapshot {
            lx: k.lx,
            ly: k.ly,
            gamma: k.gamma,
            strain: self.total_strain(),
            time: k.time,
            step: k.step,
            x: k.x.clone(),
            y: k.y.clone(),
            radius: k.radius.clone(),
            log: Vec::new(),
        }
    }

    /// Copies the kernel state in (exact: f32 -> f64 is exact).
    pub(super) fn sync_from<S: Scalar, B: AsRef<[S]> + AsMut<[S]>>(&mut self, sys: &System<S, B>) {
        let k = &mut self.kin;
        for (d, s) in k.x.iter_mut().zip(sys.x()) {
            *d = s.to_f64();
        }
        for (d, s) in k.y.iter_mut().zip(sys.y()) {
            *d = s.to_f64();
        }
        k.gamma = sys.geometry().gamma().to_f64();
        k.remaps = sys.geometry().remaps();
    }
}

/// The starting configuration: read from `init`, or random from `seed`.
pub(super) fn initial_state(cfg: &RunConfig) -> Result<RunState> {
    initial_state_from(cfg, None)
}

/// [`initial_state`], reading the start file at `init_at` (the path its
/// fingerprint recorded) instead of `init` as given, when it is `Some`.
pub(super) fn initial_state_from(cfg: &RunConfig, init_at: Option<&Path>) -> Result<RunState> {
    let snap = match &cfg.init {
        Some(init) => {
            let snap = read_init(init_at.unwrap_or(init.path()))?;
            super::feasible::check_start_strain(cfg, init.as_str(), snap.strain)?;
            super::feasible::check_start_pairs(init.as_str(), &snap)?;
            snap
        }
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
    // The memory first (a huge box also needs many g(x) bins: the figure
    // says more than the bin range), with the bins the range allows at most.
    let bins_wanted = (0.5 * snap.lx / cfg.gx_bin)
        .ceil()
        .clamp(3.0, MAX_GX_BINS as f64);
    super::check_memory(
        cfg.scalar,
        &snap.radius,
        snap.lx,
        snap.ly,
        bins_wanted as usize,
    )?;
    let gx_bins = gx_bins(cfg.gx_bin, snap.lx).map_err(|e| match &cfg.init {
        // The box is the start file's: say so.
        Some(init) => RunError::Input(format!(
            "init = \"{}\": its box: {}",
            init.as_str(),
            crate::error::one_line(&e)
        ))
        .into(),
        None => e,
    })?;
    let ratio = snap.lx / snap.ly;
    let remaps = ((snap.strain - snap.gamma) / ratio).round();
    let remaps = if remaps.is_finite() { remaps as i64 } else { 0 };
    let lx = snap.lx;
    let n_particles = snap.x.len();
    let header = super::files::timeseries_header(cfg.integrator.implicit());
    Ok(RunState {
        config: cfg.clone(),
        kin: Kinematics {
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
            // Set with the first dt (`timestep::choose`).
            tick: cfg.dt.unwrap_or(0.0),
            unstable: false,
            lambda_max: 0.0,
            last_recheck: 0,
            speed_bound: false,
            strain_start: f64::NAN,
            time_start: 0.0,
            image_x: vec![0; n_particles],
            image_y: vec![0; n_particles],
        },
        avg: Averages {
            averaging: false,
            window: Window::default(),
            gamma_dot: Blocking::new(),
            p_xy: Blocking::new(),
            coarse: Coarse::new(),
            bins: TimeBins::new(1.0),
            gx: Gx::new(lx, gx_bins, cfg.gx_slab),
            jam_count: 0,
            jammed_at_strain: None,
            last_energy: 0.0,
        },
        identity: Identity::of(cfg),
        implicit: cfg.integrator.implicit().then(|| ImplicitRun {
            tolerance_key: cfg.tolerance,
            ..ImplicitRun::default()
        }),
        cursor: Cursor {
            timeseries_bytes: header.len() as u64,
            timeseries_crc: crc32fast::hash(header.as_bytes()),
            gsd: None,
            frames: 0,
            last_frame_step: None,
            next_frame_strain: 0.0,
            rows: Grid::new(0.0, 1.0),
            gx_samples: Grid::new(0.0, 1.0),
            final_energy: None,
            done: false,
        },
    })
}

/// The number of g(x) bins of width `gx_bin` over half the box width
/// `lx / 2`: from 3 (a minimum needs two neighbours) to [`MAX_GX_BINS`];
/// outside that, an input error naming the range of `gx_bin` for this box.
fn gx_bins(gx_bin: f64, lx: f64) -> Result<usize> {
    let bins = (0.5 * lx / gx_bin).ceil();
    if (3.0..=MAX_GX_BINS as f64).contains(&bins) {
        return Ok(bins as usize);
    }
    Err(RunError::Input(format!(
        "gx_bin = {} gives {} bins over half the box width (Lx/2 = {}): accepted for this box [{}, {}) (3 to {MAX_GX_BINS} bins)",
        num(gx_bin),
        num(bins),
        num(0.5 * lx),
        num(0.5 * lx / MAX_GX_BINS as f64),
        num(0.25 * lx)
    ))
    .into())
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
                        *v = shearjam_kernel::wrap_periodic(*v, lx);
                    }
                    for v in s.y.iter_mut() {
                        *v = shearjam_kernel::wrap_periodic(*v, ly);
                    }
                }
            }
            s
        }
        _ => xyz::read_xyz(path).map_err(|e| bad(e.to_string()))?,
    };
    // The same range as the `n` key's lower end (the kernel's random start
    // and the bidisperse halves need 4) and the most a run takes.
    let n = snap.x.len();
    if !(MIN_PARTICLES..=super::MAX_PARTICLES).contains(&n) {
        return Err(bad(format!(
            "{n} particles: accepted {MIN_PARTICLES} to {} (as for n)",
            super::MAX_PARTICLES
        ))
        .into());
    }
    Ok(snap)
}
