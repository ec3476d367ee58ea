//! `progress.json`: how far a run has got in wall-clock terms, for `shearjam
//! sweep status`.
//!
//! Written atomically with every checkpoint and at the end of a run, and
//! between checkpoints every 2 s of wall time (renamed into place, not
//! synced: a crash may leave the last synced one): the
//! strain this run has done and its target, the simulated time, the wall
//! seconds over all its sessions and the running inverse-viscosity
//! estimate. It holds wall-clock time, so it is not one of the reproducible
//! outputs (like `run.log`), and a failure to write it never stops a run.

use super::state::RunState;
use crate::config::EnsembleKind;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The file's name in a run folder.
pub const PROGRESS: &str = "progress.json";

/// What `progress.json` holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunProgress {
    /// Strain done in this run.
    pub strain: f64,
    /// The strain target (`None` for a run limited by time only).
    pub strain_target: Option<f64>,
    /// Simulated time done in this run.
    pub time: f64,
    /// The time target, if any.
    pub time_target: Option<f64>,
    /// Wall-clock seconds over all sessions of the run.
    pub wall_seconds: f64,
    /// The running inverse viscosity (stress control: the mean strain rate
    /// since the transient over sigma; rate control: rate over the mean
    /// p_xy); `None` during the transient.
    pub inv_eta: Option<f64>,
    /// The run is finished.
    pub done: bool,
}

impl RunProgress {
    /// The fraction of the target done, in the quantity further along
    /// (strain or time), in `[0, 1]`.
    pub fn fraction(&self) -> Option<f64> {
        let s = self.strain_target.map(|t| self.strain / t);
        let t = self.time_target.map(|t| self.time / t);
        let f = match (s, t) {
            (Some(a), Some(b)) => a.max(b),
            (a, b) => a.or(b)?,
        };
        f.is_finite().then_some(f.clamp(0.0, 1.0))
    }

    /// Wall seconds left at the pace so far (`None` before any progress).
    pub fn eta_seconds(&self) -> Option<f64> {
        if self.done {
            return Some(0.0);
        }
        let f = self.fraction()?;
        (f > 0.0 && self.wall_seconds > 0.0).then(|| self.wall_seconds * (1.0 - f) / f)
    }
}

/// Reads `dir/progress.json` (`None` if absent or not one).
pub fn read(dir: &Path) -> Option<RunProgress> {
    let text = crate::io::bounded::read_regular_text(&dir.join(PROGRESS), 1 << 16).ok()?;
    serde_json::from_str(&text).ok()
}

/// Writes `out/progress.json` for `st` after `strain` of this run and `wall`
/// seconds; errors are ignored.
pub(super) fn write(out: &Path, st: &RunState, strain: f64, wall: f64, done: bool) {
    write_to(out, st, strain, wall, done, true);
}

fn write_to(out: &Path, st: &RunState, strain: f64, wall: f64, done: bool, durable: bool) {
    let cfg = &st.config;
    let time = st.kin.time - st.kin.time_start;
    let inv_eta = if !st.avg.averaging {
        None
    } else if cfg.ensemble == EnsembleKind::Stress {
        let w = &st.avg.window;
        let dt = st.kin.time - w.t0;
        (dt > 0.0).then(|| (strain - w.strain0) / dt / cfg.sigma)
    } else {
        st.avg
            .p_xy
            .mean()
            .filter(|p| *p != 0.0)
            .map(|p| cfg.rate / p)
    };
    let p = RunProgress {
        strain,
        strain_target: cfg.total_strain_target(),
        time,
        time_target: cfg.time,
        wall_seconds: wall,
        inv_eta: inv_eta.filter(|v| v.is_finite()),
        done,
    };
    if let Ok(text) = serde_json::to_string_pretty(&p) {
        let bytes = (text + "\n").into_bytes();
        let _ = if durable {
            crate::checkpoint::write_atomic(&out.join(PROGRESS), &bytes)
        } else {
            crate::io::atomic::write_batched(&out.join(PROGRESS), &bytes)
        };
    }
}

/// [`write`] between checkpoints: whole when read (a rename), not synced.
pub(super) fn write_between(out: &Path, st: &RunState, strain: f64, wall: f64) {
    write_to(out, st, strain, wall, false, false);
}
