//! `shearjam sweep status DIR [--watch [SECONDS]]`: the counts, then one line
//! per point (its state, the strain done of its target, the running inverse
//! viscosity and an ETA at its own pace) and the sweep's totals with an ETA at
//! the current number of workers.
//!
//! The numbers come from each point's files: `summary.json` for a complete
//! point, `progress.json` (written with every checkpoint: strain, target, wall
//! seconds over all sessions, inv_eta) for one that has started, the point's
//! `config.toml` for the target of one that has not. A pending point's cost is
//! estimated at the mean pace (wall seconds per unit strain) of the points
//! that have progress.

use super::executor::{point_state, status, PointState, StatusCounts};
use super::manifest::{point_dir, read_manifest};
use crate::progress::fmt_duration;
use crate::run::progress_file;
use anyhow::Result;
use std::fmt::Write as _;
use std::path::Path;
use std::time::Duration;

/// One point as `sweep status` shows it.
#[derive(Clone, Debug, PartialEq)]
pub struct PointStatus {
    /// Its index in the manifest.
    pub index: usize,
    /// Its id.
    pub id: String,
    /// Where it stands.
    pub state: PointState,
    /// Strain done (`None` when unknown).
    pub strain: Option<f64>,
    /// Its strain target (`None` for a run limited by time only).
    pub target: Option<f64>,
    /// The inverse viscosity: the summary's, or the running estimate.
    pub inv_eta: Option<f64>,
    /// Wall seconds spent on it so far.
    pub wall_seconds: Option<f64>,
    /// Wall seconds left at its own pace (0 when complete), or at the mean
    /// pace of the others for a point without progress.
    pub eta_seconds: Option<f64>,
    /// `eta_seconds` is the mean pace's, not the point's own.
    pub eta_estimated: bool,
}

impl PointStatus {
    /// The state in one word: done, running, checkpointed, pending, failed.
    pub fn word(&self) -> &'static str {
        match self.state {
            PointState::Done | PointState::Jammed => "done",
            PointState::Running => "running",
            PointState::Checkpointed => "checkpointed",
            PointState::Failed(_) => "failed",
            PointState::NotStarted => "pending",
        }
    }

    fn complete(&self) -> bool {
        matches!(self.state, PointState::Done | PointState::Jammed)
    }
}

/// The whole report: the counts, the points, the totals.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepStatus {
    /// The counts of the short report.
    pub counts: StatusCounts,
    /// Every point, in index order.
    pub points: Vec<PointStatus>,
    /// Wall seconds of work left, over all points not complete (pending ones
    /// at the mean pace); `None` when no point has progress to go by.
    pub remaining_seconds: Option<f64>,
}

fn json_f64(v: &serde_json::Value, key: &str) -> Option<f64> {
    v.get(key).and_then(serde_json::Value::as_f64)
}

/// The strain target in a point's `config.toml` (5 when neither strain nor
/// time is set, as the run does).
fn config_target(pdir: &Path) -> Option<f64> {
    let text = std::fs::read_to_string(pdir.join("config.toml")).ok()?;
    let table: toml::Table = text.parse().ok()?;
    match table.get("strain") {
        Some(v) => v.as_float().or_else(|| v.as_integer().map(|i| i as f64)),
        None if table.get("time").is_none() => Some(5.0),
        None => None,
    }
}

/// Every point's status in the plan in `dir`.
pub fn sweep_status(dir: &Path) -> Result<SweepStatus> {
    let counts = status(dir)?;
    let entries = read_manifest(dir)?;
    let mut points = Vec::with_capacity(entries.len());
    for e in &entries {
        let pdir = point_dir(dir, e);
        let state = point_state(&pdir);
        let progress = progress_file::read(&pdir);
        let mut p = PointStatus {
            index: e.index,
            id: e.id.clone(),
            state,
            strain: None,
            target: config_target(&pdir),
            inv_eta: None,
            wall_seconds: None,
            eta_seconds: None,
            eta_estimated: false,
        };
        if let Some(pr) = &progress {
            p.strain = Some(pr.strain);
            p.target = pr.strain_target.or(p.target);
            p.inv_eta = pr.inv_eta;
            p.wall_seconds = Some(pr.wall_seconds);
            p.eta_seconds = pr.eta_seconds();
        }
        if p.complete() {
            let summary = std::fs::read_to_string(pdir.join(crate::run::files::SUMMARY))
                .ok()
                .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
            if let Some(v) = summary {
                p.strain = json_f64(&v, "strain").or(p.strain);
                p.inv_eta = json_f64(&v, "inv_eta");
            }
            p.eta_seconds = Some(0.0);
        } else if p.strain.is_none() && p.state == PointState::NotStarted {
            p.strain = Some(0.0);
        }
        points.push(p);
    }
    // The mean pace of the points with progress, for those without.
    let (mut wall, mut strain) = (0.0, 0.0);
    for p in &points {
        if let (Some(w), Some(s)) = (p.wall_seconds, p.strain) {
            if w > 0.0 && s > 0.0 {
                wall += w;
                strain += s;
            }
        }
    }
    let pace = (strain > 0.0).then(|| wall / strain);
    let mut remaining = Some(0.0);
    for p in &mut points {
        if p.complete() || matches!(p.state, PointState::Failed(_)) {
            continue;
        }
        // A point running but not yet checkpointed has done no strain that
        // it has written down: it counts from 0.
        let done = p.strain.or(Some(0.0));
        let left = match (p.eta_seconds, p.target, done, pace) {
            (Some(eta), ..) => Some(eta),
            (None, Some(t), Some(s), Some(pace)) => {
                p.eta_seconds = Some((t - s).max(0.0) * pace);
                p.eta_estimated = true;
                p.eta_seconds
            }
            _ => None,
        };
        remaining = match (remaining, left) {
            (Some(a), Some(b)) => Some(a + b),
            _ => None,
        };
    }
    Ok(SweepStatus {
        counts,
        points,
        remaining_seconds: remaining,
    })
}

fn opt_num(v: Option<f64>, digits: usize) -> String {
    match v {
        Some(x) => format!("{x:.digits$e}"),
        None => "-".into(),
    }
}

fn short(x: f64) -> String {
    let s = format!("{x:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s.is_empty() || s == "-" {
        "0".into()
    } else {
        s.to_string()
    }
}

fn duration(s: f64) -> String {
    if s.is_finite() && s >= 0.0 {
        fmt_duration(Duration::from_secs_f64(s.min(1e12)))
    } else {
        "-".into()
    }
}

impl SweepStatus {
    /// Points not complete and not failed.
    pub fn remaining_points(&self) -> usize {
        self.points
            .iter()
            .filter(|p| !p.complete() && !matches!(p.state, PointState::Failed(_)))
            .count()
    }

    /// Nothing is left to run: every point is complete or failed.
    pub fn finished(&self) -> bool {
        self.remaining_points() == 0
    }

    /// The report: the counts, a line per point, the totals.
    pub fn render(&self, dir: &Path) -> String {
        let mut s = self.counts.render(dir);
        let w = self
            .points
            .iter()
            .map(|p| p.id.len())
            .max()
            .unwrap_or(2)
            .max(2);
        let _ = writeln!(
            s,
            "\n{:>5}  {:<w$}  {:<12}  {:<18}  {:<10}  eta",
            "index", "id", "state", "strain/target", "inv_eta"
        );
        for p in &self.points {
            let strain = match (p.strain, p.target) {
                (Some(a), Some(t)) => {
                    let pct = if t > 0.0 { 100.0 * a / t } else { 0.0 };
                    format!("{}/{} ({:.0}%)", short(a), short(t), pct.clamp(0.0, 100.0))
                }
                (Some(a), None) => short(a),
                (None, Some(t)) => format!("?/{}", short(t)),
                (None, None) => "-".into(),
            };
            let eta = match (&p.state, p.eta_seconds) {
                (PointState::Done | PointState::Jammed, _) => "-".to_string(),
                (PointState::Failed(_), _) => "-".to_string(),
                (_, Some(e)) if p.eta_estimated => format!("~{} (mean pace)", duration(e)),
                (_, Some(e)) => duration(e),
                (_, None) => "?".to_string(),
            };
            let word = if p.state == PointState::Jammed {
                "done:jammed"
            } else {
                p.word()
            };
            let _ = writeln!(
                s,
                "{:>5}  {:<w$}  {:<12}  {:<18}  {:<10}  {}",
                p.index,
                p.id,
                word,
                strain,
                opt_num(p.inv_eta, 3),
                eta
            );
        }
        let done = self.points.iter().filter(|p| p.complete()).count();
        let failed = self.counts.failed.len();
        let remaining = self.remaining_points();
        let workers = self.counts.running;
        let eta = match self.remaining_seconds {
            _ if remaining == 0 => "nothing left to run".to_string(),
            None => "ETA unknown (no point has progress or a strain target yet)".to_string(),
            Some(r) if workers == 0 => format!(
                "about {} of work left on one core; no point is running",
                duration(r)
            ),
            Some(r) => format!(
                "ETA {} at {workers} worker{} ({} of work left on one core)",
                duration(r / workers as f64),
                if workers == 1 { "" } else { "s" },
                duration(r)
            ),
        };
        let _ = writeln!(
            s,
            "sweep: {done} done, {remaining} remaining, {failed} failed of {}; {eta}",
            self.points.len()
        );
        s
    }
}
