//! `shearjam sweep status DIR [--watch [SECONDS]]`: the counts, then one line
//! per point (its state, the strain done of its target, the running inverse
//! viscosity and an ETA at its own pace) and the sweep's totals with an ETA at
//! the current number of workers.
//!
//! The numbers come from each point's files: `summary.json` for a complete
//! point, `progress.json` (written every few seconds while it runs: strain,
//! target, wall seconds over all sessions, inv_eta) for one that has started,
//! the point's `config.toml` for the target of one that has not. A pending
//! point's cost comes from its own parameters ([`CostModel`]): wall seconds
//! per particle and unit strain, fitted over the points with progress as a
//! power of the stress (or rate), times its N and its strain target.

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
    /// Wall seconds left at its own pace (0 when complete), or by the
    /// [`CostModel`] of the others for a point without progress.
    pub eta_seconds: Option<f64>,
    /// `eta_seconds` is the cost model's, not the point's own.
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
    /// by the [`CostModel`]); `None` when no point has progress to go by.
    pub remaining_seconds: Option<f64>,
}

fn json_f64(v: &serde_json::Value, key: &str) -> Option<f64> {
    v.get(key).and_then(serde_json::Value::as_f64)
}

/// What a point's `config.toml` says about its cost: its strain target
/// ([`crate::config::DEFAULT_STRAIN`] when neither strain nor time is set, as
/// the run does), its N and the stress (or rate) that drives it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PointParams {
    /// The strain target (`None` for a run limited by time only).
    pub target: Option<f64>,
    /// Particles.
    pub n: Option<f64>,
    /// The applied stress, or the strain rate under rate control.
    pub drive: Option<f64>,
}

fn point_params(pdir: &Path) -> PointParams {
    let Some(table) = std::fs::read_to_string(pdir.join("config.toml"))
        .ok()
        .and_then(|t| t.parse::<toml::Table>().ok())
    else {
        return PointParams::default();
    };
    let number = |k: &str| {
        table
            .get(k)
            .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
    };
    let rate = table.get("ensemble").and_then(|v| v.as_str()) == Some("rate");
    PointParams {
        target: match number("strain") {
            Some(s) => Some(s),
            None if table.get("time").is_none() => Some(crate::config::DEFAULT_STRAIN),
            None => None,
        },
        n: number("n"),
        drive: number(if rate { "rate" } else { "sigma" }).or(Some(if rate { 1e-4 } else { 1e-3 })),
    }
}

/// The cost of a point from its own parameters, as
/// `docs/studies/preset_cost.py` estimates a preset: wall seconds = its
/// strain target times its steps per unit strain (`1 / (gamma_dot dt)`,
/// with dt set by the particles, not N) times a step's cost (proportional to
/// N). Steps per unit strain fall as the drive (sigma, or the rate) grows,
/// as a power fitted over the points that have run: the model is
/// `ln(wall / (N strain)) = a + b ln(drive)`, least squares, with `b = -1`
/// (gamma_dot proportional to the drive) when the points with progress have
/// a single drive, and `b` kept in [-3, 0].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CostModel {
    a: f64,
    b: f64,
}

impl CostModel {
    /// Fits the model to `(n, drive, strain done, wall seconds)` of the
    /// points with progress; `None` when none has any.
    pub fn fit(known: &[(f64, f64, f64, f64)]) -> Option<CostModel> {
        let pts: Vec<(f64, f64)> = known
            .iter()
            .filter(|&&(n, d, s, w)| n > 0.0 && d > 0.0 && s > 0.0 && w > 0.0)
            .map(|&(n, d, s, w)| (d.ln(), (w / (n * s)).ln()))
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        if pts.is_empty() {
            return None;
        }
        let m = pts.len() as f64;
        let (mx, my) = pts
            .iter()
            .fold((0.0, 0.0), |(a, b), (x, y)| (a + x / m, b + y / m));
        let sxx: f64 = pts.iter().map(|(x, _)| (x - mx).powi(2)).sum();
        let sxy: f64 = pts.iter().map(|(x, y)| (x - mx) * (y - my)).sum();
        let b = if sxx > 1e-6 {
            (sxy / sxx).clamp(-3.0, 0.0)
        } else {
            -1.0
        };
        Some(CostModel { a: my - b * mx, b })
    }

    /// Wall seconds for `strain` of a point of `n` particles at `drive`.
    pub fn seconds(&self, n: f64, drive: f64, strain: f64) -> f64 {
        (self.a + self.b * drive.ln()).exp() * n * strain
    }
}

/// Every point's status in the plan in `dir`.
pub fn sweep_status(dir: &Path) -> Result<SweepStatus> {
    let counts = status(dir)?;
    let entries = read_manifest(dir)?;
    let mut points = Vec::with_capacity(entries.len());
    let mut params = Vec::with_capacity(entries.len());
    for e in &entries {
        let pdir = point_dir(dir, e);
        let state = point_state(&pdir);
        let progress = progress_file::read(&pdir);
        let pp = point_params(&pdir);
        params.push(pp);
        let mut p = PointStatus {
            index: e.index,
            id: e.id.clone(),
            state,
            strain: None,
            target: pp.target,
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
    // The cost model of the points with progress, for those without.
    let known: Vec<(f64, f64, f64, f64)> = points
        .iter()
        .zip(&params)
        .filter_map(|(p, pp)| Some((pp.n?, pp.drive?, p.strain?, p.wall_seconds?)))
        .collect();
    let model = CostModel::fit(&known);
    let mut remaining = Some(0.0);
    for (p, pp) in points.iter_mut().zip(&params) {
        if p.complete() || matches!(p.state, PointState::Failed(_)) {
            continue;
        }
        // A point running that has not yet written its progress has done no
        // strain that it has written down: it counts from 0.
        let done = p.strain.unwrap_or(0.0);
        let left = match (p.eta_seconds, p.target, pp.n, pp.drive, model) {
            (Some(eta), ..) => Some(eta),
            (None, Some(t), Some(n), Some(d), Some(m)) => {
                p.eta_seconds = Some(m.seconds(n, d, (t - done).max(0.0)));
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
                (_, Some(e)) if p.eta_estimated => format!("~{} (cost model)", duration(e)),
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

#[cfg(test)]
mod tests {
    use super::CostModel;

    /// A synthetic sweep of mixed sizes and stresses whose true cost is
    /// `1e-7 N strain sigma^-1.3` (steps per strain growing faster than
    /// 1/sigma, as near jamming): the small, cheap points have run, the large
    /// ones are pending. The model's estimate of the pending work is within
    /// a factor 2 of the truth; the mean pace per unit strain of the points
    /// that ran (the old estimate) is off by more than 5.
    #[test]
    fn the_cost_model_estimates_pending_points_of_other_sizes() {
        let truth = |n: f64, sigma: f64, strain: f64| 1e-7 * n * strain * sigma.powf(-1.3);
        let sigmas = [1e-3, 2e-3, 4e-3];
        let known: Vec<_> = sigmas
            .iter()
            .map(|&s| (64.0, s, 3.0, truth(64.0, s, 3.0)))
            .chain([(256.0, 4e-3, 3.0, truth(256.0, 4e-3, 3.0))])
            .collect();
        let pending: Vec<(f64, f64, f64)> = [1024.0, 2048.0]
            .iter()
            .flat_map(|&n| sigmas.iter().map(move |&s| (n, s, 10.0)))
            .chain([(256.0, 1e-3, 10.0)])
            .collect();
        let model = CostModel::fit(&known).unwrap();
        let true_left: f64 = pending.iter().map(|&(n, s, e)| truth(n, s, e)).sum();
        let est: f64 = pending
            .iter()
            .map(|&(n, s, e)| model.seconds(n, s, e))
            .sum();
        let ratio = est / true_left;
        assert!((0.5..=2.0).contains(&ratio), "model / truth = {ratio}");
        let pace = known.iter().map(|k| k.3).sum::<f64>() / known.iter().map(|k| k.2).sum::<f64>();
        let mean_pace: f64 = pending.iter().map(|&(_, _, e)| e * pace).sum();
        assert!(true_left / mean_pace > 5.0, "{}", true_left / mean_pace);
        // One stress only: gamma_dot proportional to sigma, steps to 1/sigma.
        let one = CostModel::fit(&[(64.0, 1e-3, 2.0, 4.0)]).unwrap();
        assert!((one.seconds(128.0, 2e-3, 2.0) - 4.0).abs() < 1e-9);
        assert!(CostModel::fit(&[]).is_none());
    }
}
