//! The scaling-collapse analysis: fits `rho_c`, `beta`, `Delta` (and `nu`) of
//!
//! ```text
//! inv_eta = |rho - rho_c|^beta f_±(sigma / |rho - rho_c|^Delta)
//! 1/xi    = |rho - rho_c|^nu   h_±(sigma / |rho - rho_c|^Delta)
//! ```
//!
//! (Olsson & Teitel, PRL 99, 178001, Eqs. 5 and 7) to a sweep table by
//! minimising a measure of collapse quality, never by eye. It owns the point
//! selection, the measure, the minimisation, the bootstrap, the report, and
//! the `shearjam analyze collapse` command.
//!
//! # The measure
//!
//! In log variables, for trial parameters `(rho_c, beta, Delta)` and each
//! point with `t = |rho - rho_c| > 0`,
//!
//! ```text
//! X = ln sigma - Delta ln t,      Y = ln inv_eta - beta ln t,      dY = inv_eta_err / inv_eta,
//! ```
//!
//! and the points are split into the two branches `rho < rho_c` and
//! `rho > rho_c`; a density is one curve. For each point `i` the neighbours
//! are, for every *other* density of its branch whose X range contains `X_i`,
//! the two points of that curve that bracket `X_i` (Houdayer & Hartmann,
//! PRB 70, 014418 (2004); Bhattacharjee & Seno, J. Phys. A 34, 6375 (2001)).
//! A weighted (`1/dY^2`) least-squares polynomial in `X - X_i` through the
//! neighbours gives `Y_fit = Y(X_i)` and its variance `dY_fit^2` from the
//! normal equations: a quadratic when two or more other densities overlap
//! (the default [`LocalFit::Quadratic`]; a straight line's interpolation error
//! across a half-decade of sigma is larger than a 3% noise), a straight line
//! when only one does or the quadratic is degenerate. Then
//!
//! ```text
//! S = (1/N_p) sum_i (Y_i - Y_fit,i)^2 / (dY_i^2 + dY_fit,i^2)
//! ```
//!
//! over the `N_p` points that have neighbours. `S ≈ 1` when the data collapse
//! within their error bars, `S >> 1` when they do not.
//!
//! A point without neighbours does not count, so a fit could improve S by
//! spreading the curves apart until few points overlap. That is ruled out:
//! a parameter set is rejected (its cost is `1e6 (1 + deficit)`, larger than
//! any accepted S, and decreasing towards the allowed region so that the
//! simplex walks back) unless at least [`FitOptions::min_overlap`] (default
//! 60%) of the points in play take part and each branch has at least two
//! taking part. The same rejection keeps `rho_c` inside the `--rho-c-range`
//! (default: the range of the usable densities), `0 < beta < 10` and
//! `0.05 < Delta < 10`.
//!
//! # The minimisation
//!
//! Nelder–Mead (`argmin`) on `(rho_c, beta, Delta)` from [`FitOptions::starts`]
//! starting values of `rho_c` spread over the part of the range where both
//! branches have two densities, each with `(beta, Delta) = (1, 1)` and
//! `(2.5, 1.5)`; every run is restarted once from its end point with a fresh
//! simplex, and the best end point wins. `nu` is then a one-parameter fit of
//! the same measure to the `1/xi` data (`Y = ln(1/xi) - nu ln t`,
//! `dY = xi_err/xi`) with `rho_c` and `Delta` fixed at their fitted values: a
//! scan of `nu` over `[0, 3]` in steps of 0.05, then Nelder–Mead from the
//! best; its points are those the `inv_eta` fit used that have a positive
//! `xi`. As a check, `Delta` is fitted a second time from the `1/xi` data
//! alone (`nu` and `Delta` free, `rho_c` fixed); that is reported, not used.
//!
//! # Uncertainties
//!
//! Parametric bootstrap: each replicate adds to every `ln inv_eta` (and
//! `ln(1/xi)`) a Gaussian of standard deviation `dY * max(1, sqrt(S))` (the
//! error bar, widened when the collapse is worse than the error bars say; S
//! of the `1/xi` collapse for `ln(1/xi)`),
//! refits `(rho_c, beta, Delta)` from the central fit, then `nu` with that
//! replicate's `rho_c` and `Delta` (so the error of `nu` includes theirs). The
//! quoted errors are the standard deviations over the replicates; the quoted
//! values are the fit to the data themselves. Seeded PCG: the same table and
//! seed give the same numbers.
//!
//! # Point selection
//!
//! Left out, each with its reason in [`CollapseFit::excluded`]: jammed runs
//! (no flowing state); no or a non-positive `inv_eta`; `sigma <= 0`; runs
//! whose gamma-dot series failed the stationarity test; rows that repeat
//! a state point (same `N`, `rho`, `sigma`: other seeds), which are averaged
//! into its first row with the spread between the seeds in the error
//! ([`average_seeds`]); dilute points,
//! `inv_eta > 0.5 Lx Ly` (half the no-contact value `D_gamma Lx Ly`: not in the
//! critical regime); `sigma` above `--sigma-max`; where the same `(rho, sigma)`
//! was run at several `N`, all but the largest `N` (finite size); during the
//! fit, points with `|rho - rho_c|` above `--rho-window`; and at the end the
//! points that had no neighbours at the fitted parameters. A missing or
//! non-positive `inv_eta_err` is replaced by the median relative error of the
//! other points (5% when none has one), and relative errors are floored at
//! 0.1%, both with a note.

use crate::error::RunError;
use crate::table::{self, CollapseFit, Estimate, Point};
use anyhow::{Context, Result};
use argmin::core::{CostFunction, Executor, State};
use argmin::solver::neldermead::NelderMead;
use clap::{Args, Subcommand, ValueEnum};
use rand_core::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// The paper's critical density.
pub const PAPER_RHO_C: f64 = 0.8415;
/// The paper's viscosity exponent (quoted as 1.7 ± 0.2).
pub const PAPER_BETA: f64 = 1.65;
/// The paper's crossover exponent (1.2 ± 0.2).
pub const PAPER_DELTA: f64 = 1.2;
/// The paper's correlation-length exponent (0.6 ± 0.1).
pub const PAPER_NU: f64 = 0.6;

/// Fewest usable points the `inv_eta` fit accepts.
pub const MIN_POINTS: usize = 8;
/// Fewest points with `xi` for a `nu` fit.
pub const MIN_XI_POINTS: usize = 6;

/// Cost of a rejected parameter set (plus a deficit that points back).
const REJECTED: f64 = 1e6;
/// Floor of relative error bars.
const REL_ERR_FLOOR: f64 = 1e-3;
/// Relative error assumed when no point of a table has one.
const REL_ERR_DEFAULT: f64 = 0.05;

/// How the master curve is approximated around each point.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
pub enum LocalFit {
    /// A straight line through the bracketing neighbours.
    Linear,
    /// A quadratic where two or more other densities overlap, else a line.
    Quadratic,
}

/// The side of `rho_c` a point lies on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Branch {
    /// `rho < rho_c`: the flowing branch, `f_-`.
    Below,
    /// `rho > rho_c`: the jammed-side branch, `f_+`.
    Above,
}

/// What the fit does; `Default` is what `shearjam analyze collapse` does
/// without options.
#[derive(Clone, Debug, PartialEq)]
pub struct FitOptions {
    /// Allowed `rho_c` (inclusive); default: the range of the usable densities.
    pub rho_c_range: Option<(f64, f64)>,
    /// Bootstrap replicates behind the errors (default 100; at least 2).
    pub bootstrap: usize,
    /// Seed of the bootstrap's PCG (default 1).
    pub seed: u64,
    /// Leave out points with `sigma` above this (default: no cut).
    pub sigma_max: Option<f64>,
    /// Use only points with `|rho - rho_c|` below this, at the trial `rho_c`
    /// (default: all).
    pub rho_window: Option<f64>,
    /// Fewest fraction of the points in play that must have neighbours
    /// (default 0.6).
    pub min_overlap: f64,
    /// The local master-curve approximation (default quadratic).
    pub local: LocalFit,
    /// Starting values of `rho_c` (default 5), each with two `(beta, Delta)`.
    pub starts: usize,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            rho_c_range: None,
            bootstrap: 100,
            seed: 1,
            sigma_max: None,
            rho_window: None,
            min_overlap: 0.6,
            local: LocalFit::Quadratic,
            starts: 5,
        }
    }
}

/// Everything the fit found: the [`CollapseFit`] and what the report adds.
#[derive(Clone, Debug, PartialEq)]
pub struct CollapseAnalysis {
    /// The fit (what `--out` writes).
    pub fit: CollapseFit,
    /// Rows in the table.
    pub rows: usize,
    /// Points left after the selection, before the fit.
    pub usable: usize,
    /// The rho_c range the fit searched.
    pub rho_c_range: (f64, f64),
    /// The measure S of the `1/xi` collapse at the fitted `nu`.
    pub nu_quality: Option<f64>,
    /// Table indices of the points the `nu` fit used.
    pub nu_used: Vec<usize>,
    /// `Delta` fitted again from the `1/xi` data alone (a check).
    pub delta_xi: Option<Estimate>,
    /// Bootstrap replicates whose fit ended in a rejected region (left out).
    pub bootstrap_failed: usize,
    /// The bootstrap replicates barely moved from the best fit (a spread
    /// below 1e-3 of the searched rho_c range, or of Delta): the measure is
    /// flat around it (the points that overlap change in jumps), so the
    /// spread says nothing and rho_c, beta and Delta are not determined by
    /// these data.
    pub undetermined: bool,
    /// Remarks for the report (assumed errors, why nu is missing, ...).
    pub notes: Vec<String>,
    /// Wall time of the whole analysis.
    pub elapsed: Duration,
}

/// Fits the collapse (see the module docs) and returns the [`CollapseFit`].
///
/// Errors: too few usable points, or densities on one side only
/// ([`RunError::Input`], exit code 2 in the CLI).
pub fn fit_collapse(points: &[Point], opts: &FitOptions) -> Result<CollapseFit> {
    analyze_collapse(points, opts).map(|a| a.fit)
}

/// The scaled points of the `inv_eta` collapse at `fit`'s parameters, for
/// plotting: `(table index, z, y, branch)` with `z = sigma / |rho - rho_c|^Delta`
/// and `y = inv_eta / |rho - rho_c|^beta` (the values, not their logs; the
/// error bar of `y` is `inv_eta_err` times `y / inv_eta`). Every point with
/// positive `sigma` and `inv_eta` and `rho != rho_c` is given; filter on
/// `fit.used` for the points the fit used.
pub fn scaled(points: &[Point], fit: &CollapseFit) -> Vec<(usize, f64, f64, Branch)> {
    scale_with(
        points,
        fit.rho_c.value,
        fit.beta.value,
        fit.delta.value,
        |p| p.inv_eta,
    )
}

/// The same for the `1/xi` collapse, `y = (1/xi) / |rho - rho_c|^nu`; empty
/// when `fit.nu` is `None`.
pub fn scaled_xi(points: &[Point], fit: &CollapseFit) -> Vec<(usize, f64, f64, Branch)> {
    match fit.nu {
        Some(nu) => scale_with(points, fit.rho_c.value, nu.value, fit.delta.value, |p| {
            p.xi.filter(|x| *x > 0.0).map(|x| 1.0 / x)
        }),
        None => Vec::new(),
    }
}

fn scale_with(
    points: &[Point],
    rho_c: f64,
    y_exp: f64,
    delta: f64,
    value: impl Fn(&Point) -> Option<f64>,
) -> Vec<(usize, f64, f64, Branch)> {
    points
        .iter()
        .filter_map(|p| {
            let v = value(p).filter(|v| *v > 0.0 && v.is_finite())?;
            let t = (p.rho - rho_c).abs();
            if t == 0.0 || p.sigma <= 0.0 {
                return None;
            }
            let branch = if p.rho < rho_c {
                Branch::Below
            } else {
                Branch::Above
            };
            Some((p.index, p.sigma / t.powf(delta), v / t.powf(y_exp), branch))
        })
        .collect()
}

// ---------------------------------------------------------------------------
// Point selection

/// The points a fit can use and those it cannot, with reasons.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Selection {
    /// Usable points.
    pub usable: Vec<Point>,
    /// `(table index, reason)` of the others.
    pub excluded: Vec<(usize, String)>,
}

fn same(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs())
}

/// Averages repeated runs of one state point (rows with the same `N`, `rho`
/// and `sigma`: other seeds) into one point, so that a fit or a figure counts
/// a state point once. The averaged point keeps the first row's index; its
/// `inv_eta` and `xi` are the plain means over the runs, each with the error
/// `max(sqrt(sum err_k^2) / k, s / sqrt(k))`: the propagated error bars or the
/// standard error from the spread `s` between the runs, whichever is larger
/// (the runs' own error bars may be too small, the spread of two runs is
/// itself uncertain). A run without `xi` leaves `xi` to the others. Returns
/// the points (state points in the order of their first row) and, for every
/// other row of a group, `(index, reason)` naming the row it went into.
pub fn average_seeds(points: &[&Point]) -> (Vec<Point>, Vec<(usize, String)>) {
    let mut groups: Vec<Vec<&Point>> = Vec::new();
    for p in points {
        match groups
            .iter_mut()
            .find(|g| g[0].n == p.n && same(g[0].rho, p.rho) && same(g[0].sigma, p.sigma))
        {
            Some(g) => g.push(p),
            None => groups.push(vec![p]),
        }
    }
    let mut out = Vec::new();
    let mut merged = Vec::new();
    for g in groups {
        if g.len() == 1 {
            out.push(g[0].clone());
            continue;
        }
        let first = g[0];
        let mut p = first.clone();
        let (inv, inv_err) = mean_with_spread(g.iter().map(|q| (q.inv_eta, q.inv_eta_err)));
        p.inv_eta = inv;
        p.inv_eta_err = inv_err;
        let (xi, xi_err) = mean_with_spread(g.iter().map(|q| (q.xi, q.xi_err)));
        p.xi = xi;
        p.xi_err = xi_err;
        let areas: Vec<f64> = g.iter().filter_map(|q| q.area).collect();
        p.area = (!areas.is_empty()).then(|| areas.iter().sum::<f64>() / areas.len() as f64);
        p.stationary = if g.iter().any(|q| q.stationary == Some(false)) {
            Some(false)
        } else if g.iter().all(|q| q.stationary == Some(true)) {
            Some(true)
        } else {
            None
        };
        for q in &g[1..] {
            merged.push((
                q.index,
                format!(
                    "averaged with other seeds: into #{} ({} runs of N = {}, rho = {}, sigma = {:e})",
                    first.index,
                    g.len(),
                    first.n,
                    first.rho,
                    first.sigma
                ),
            ));
        }
        out.push(p);
    }
    (out, merged)
}

/// The mean of the values present and its error (see [`average_seeds`]).
fn mean_with_spread(
    items: impl Iterator<Item = (Option<f64>, Option<f64>)>,
) -> (Option<f64>, Option<f64>) {
    let vals: Vec<(f64, Option<f64>)> = items
        .filter_map(|(v, e)| v.filter(|v| v.is_finite()).map(|v| (v, e)))
        .collect();
    let k = vals.len();
    if k == 0 {
        return (None, None);
    }
    let kf = k as f64;
    let mean = vals.iter().map(|v| v.0).sum::<f64>() / kf;
    if k == 1 {
        return (Some(mean), vals[0].1);
    }
    let errs: Vec<f64> = vals
        .iter()
        .filter_map(|v| v.1.filter(|e| e.is_finite() && *e >= 0.0))
        .collect();
    let propagated = (errs.len() == k).then(|| errs.iter().map(|e| e * e).sum::<f64>().sqrt() / kf);
    let spread = (vals.iter().map(|v| (v.0 - mean).powi(2)).sum::<f64>() / (kf - 1.0)).sqrt();
    let between = spread / kf.sqrt();
    (Some(mean), Some(propagated.map_or(between, |p| p.max(between))))
}

/// Applies the selection rules of the module docs that do not depend on the
/// fit (everything except `--rho-window` and overlap), after averaging the
/// repeated seeds of a state point ([`average_seeds`]).
pub fn select(points: &[Point], opts: &FitOptions) -> Selection {
    let mut sel = Selection::default();
    let mut valid = Vec::new();
    for p in points {
        let reason = if p.jammed {
            Some("jammed (inv_eta = 0: not a flowing state)".to_string())
        } else if p.inv_eta.is_none() {
            Some("no inv_eta".to_string())
        } else if p.inv_eta.is_some_and(|v| v <= 0.0) {
            Some(format!(
                "inv_eta <= 0 (inv_eta = {:e}: not a flowing state)",
                p.inv_eta.unwrap_or(0.0)
            ))
        } else if !(p.sigma > 0.0 && p.sigma.is_finite()) {
            Some(format!("sigma <= 0 (sigma = {:e})", p.sigma))
        } else if p.stationary == Some(false) {
            Some("not stationary (the gamma-dot series failed the stationarity test)".to_string())
        } else if let Some(a) = p.area.filter(|a| p.inv_eta.unwrap_or(0.0) > 0.5 * a) {
            Some(format!(
                "dilute: inv_eta = {:.4e} > 0.5 Lx Ly = {:.4e} (near free sliding, not the critical regime)",
                p.inv_eta.unwrap_or(0.0),
                0.5 * a
            ))
        } else {
            opts.sigma_max
                .filter(|s| p.sigma > *s)
                .map(|smax| format!("sigma above --sigma-max: sigma = {:e} > {smax:e}", p.sigma))
        };
        match reason {
            Some(r) => sel.excluded.push((p.index, r)),
            None => valid.push(p),
        }
    }
    let (merged, averaged) = average_seeds(&valid);
    sel.excluded.extend(averaged);
    let valid: Vec<&Point> = merged.iter().collect();
    for p in &valid {
        let bigger = valid
            .iter()
            .filter(|q| q.n > p.n && same(q.rho, p.rho) && same(q.sigma, p.sigma))
            .map(|q| q.n)
            .max();
        match bigger {
            Some(n) => sel.excluded.push((
                p.index,
                format!(
                    "finite size: the same (rho, sigma) was run at N = {n} (> {})",
                    p.n
                ),
            )),
            None => sel.usable.push((*p).clone()),
        }
    }
    sel.excluded.sort_by_key(|e| e.0);
    sel
}

// ---------------------------------------------------------------------------
// The data in log variables and the measure

/// One density: its points sorted by sigma.
#[derive(Clone, Debug)]
struct Curve {
    rho: f64,
    index: Vec<usize>,
    ln_sigma: Vec<f64>,
    ln_y: Vec<f64>,
    dy: Vec<f64>,
}

#[derive(Clone, Debug)]
struct Data {
    curves: Vec<Curve>,
}

/// Groups `(point, value, error)` into density curves; errors are relative.
fn build_data(items: &[(&Point, f64, f64)]) -> Data {
    let mut curves: Vec<Curve> = Vec::new();
    let mut sorted: Vec<&(&Point, f64, f64)> = items.iter().collect();
    sorted.sort_by(|a, b| {
        a.0.rho
            .total_cmp(&b.0.rho)
            .then(a.0.sigma.total_cmp(&b.0.sigma))
    });
    for (p, v, dy) in sorted {
        let c = match curves.last_mut() {
            Some(c) if same(c.rho, p.rho) => c,
            _ => {
                curves.push(Curve {
                    rho: p.rho,
                    index: Vec::new(),
                    ln_sigma: Vec::new(),
                    ln_y: Vec::new(),
                    dy: Vec::new(),
                });
                curves.last_mut().expect("just pushed")
            }
        };
        c.index.push(p.index);
        c.ln_sigma.push(p.sigma.ln());
        c.ln_y.push(v.ln());
        c.dy.push(*dy);
    }
    Data { curves }
}

/// Relative errors for `values` (`(value, err)`), filling gaps with the
/// median of the others; returns the errors and a note if any was filled.
fn relative_errors(values: &[(f64, Option<f64>)], what: &str) -> (Vec<f64>, Vec<String>) {
    let rel: Vec<Option<f64>> = values
        .iter()
        .map(|(v, e)| e.filter(|e| *e > 0.0 && e.is_finite()).map(|e| e / v))
        .collect();
    let mut known: Vec<f64> = rel.iter().flatten().copied().collect();
    known.sort_by(f64::total_cmp);
    let mut notes = Vec::new();
    let fill = if known.is_empty() {
        REL_ERR_DEFAULT
    } else {
        known[known.len() / 2]
    };
    let missing = rel.iter().filter(|r| r.is_none()).count();
    if missing > 0 {
        notes.push(if known.is_empty() {
            format!("no point has a {what} error bar: assumed {REL_ERR_DEFAULT} relative (S is then not normalised)")
        } else {
            format!("{missing} point(s) have no {what} error bar: given the median relative error {fill:.3e}")
        });
    }
    let floored = rel.iter().flatten().filter(|r| **r < REL_ERR_FLOOR).count();
    if floored > 0 {
        notes.push(format!(
            "{floored} {what} relative error(s) below {REL_ERR_FLOOR} raised to it"
        ));
    }
    let errs = rel
        .iter()
        .map(|r| r.unwrap_or(fill).max(REL_ERR_FLOOR))
        .collect();
    (errs, notes)
}

/// The measure at one parameter set.
#[derive(Clone, Debug, Default)]
struct Eval {
    /// S (mean normalised squared residual); 0 when nothing takes part.
    s: f64,
    /// Points in play (in the window, `rho != rho_c`) per branch.
    eligible: [usize; 2],
    /// Of those, points with neighbours, per branch.
    taking_part: [usize; 2],
    /// Table indices taking part (only when asked).
    used: Vec<usize>,
    /// Table indices in play without neighbours (only when asked).
    lonely: Vec<usize>,
    /// Table indices outside the window (only when asked).
    outside: Vec<usize>,
}

impl Eval {
    fn fraction(&self) -> f64 {
        let e = self.eligible[0] + self.eligible[1];
        if e == 0 {
            0.0
        } else {
            (self.taking_part[0] + self.taking_part[1]) as f64 / e as f64
        }
    }

    /// 0 when the parameter set is acceptable, else how far it is from that.
    fn deficit(&self, min_overlap: f64) -> f64 {
        let mut d = (min_overlap - self.fraction()).max(0.0);
        for b in 0..2 {
            if self.taking_part[b] < 2 {
                d += 0.5 * (2 - self.taking_part[b]) as f64;
            }
        }
        d
    }
}

/// A scaled curve during an evaluation.
struct Scaled<'a> {
    curve: &'a Curve,
    x: Vec<f64>,
    y: Vec<f64>,
}

/// Weighted least squares of `y` against `dx` (the abscissa relative to the
/// point): the value at `dx = 0` and its variance.
fn local_value(nb: &[(f64, f64, f64)], quadratic: bool) -> (f64, f64) {
    let mut s = [0.0f64; 5];
    let mut t = [0.0f64; 3];
    for &(dx, y, dy) in nb {
        let w = 1.0 / (dy * dy);
        let mut p = w;
        for (k, sk) in s.iter_mut().enumerate() {
            *sk += p;
            if k < 3 {
                t[k] += p * y;
            }
            p *= dx;
        }
    }
    if quadratic {
        let c00 = s[2] * s[4] - s[3] * s[3];
        let c01 = s[2] * s[3] - s[1] * s[4];
        let c02 = s[1] * s[3] - s[2] * s[2];
        let det = s[0] * c00 + s[1] * c01 + s[2] * c02;
        if det > 1e-9 * s[0] * s[2] * s[4] && det > 0.0 {
            let a0 = (c00 * t[0] + c01 * t[1] + c02 * t[2]) / det;
            return (a0, c00 / det);
        }
    }
    let det = s[0] * s[2] - s[1] * s[1];
    if det > 1e-9 * s[0] * s[2] && det > 0.0 {
        ((s[2] * t[0] - s[1] * t[1]) / det, s[2] / det)
    } else {
        // All neighbours at the same X (then at X_i itself: they bracket it).
        (t[0] / s[0], 1.0 / s[0])
    }
}

/// The measure S of the module docs at `(rho_c, y_exp, delta)`.
fn evaluate(
    data: &Data,
    rho_c: f64,
    y_exp: f64,
    delta: f64,
    window: Option<f64>,
    local: LocalFit,
    record: bool,
) -> Eval {
    let mut ev = Eval::default();
    let mut branches: [Vec<Scaled>; 2] = [Vec::new(), Vec::new()];
    for c in &data.curves {
        let t = (c.rho - rho_c).abs();
        if t == 0.0 || window.is_some_and(|w| t > w) {
            if record {
                ev.outside.extend(&c.index);
            }
            continue;
        }
        let lt = t.ln();
        let b = usize::from(c.rho > rho_c);
        ev.eligible[b] += c.index.len();
        branches[b].push(Scaled {
            curve: c,
            x: c.ln_sigma.iter().map(|l| l - delta * lt).collect(),
            y: c.ln_y.iter().map(|l| l - y_exp * lt).collect(),
        });
    }
    let mut sum = 0.0;
    let mut nb: Vec<(f64, f64, f64)> = Vec::new();
    for (b, curves) in branches.iter().enumerate() {
        for (ci, c) in curves.iter().enumerate() {
            for i in 0..c.x.len() {
                let xi = c.x[i];
                nb.clear();
                let mut overlapping = 0;
                for (cj, o) in curves.iter().enumerate() {
                    let m = o.x.len();
                    if cj == ci || m < 2 || xi < o.x[0] || xi > o.x[m - 1] {
                        continue;
                    }
                    let k = o.x.partition_point(|v| *v <= xi).clamp(1, m - 1);
                    for j in [k - 1, k] {
                        nb.push((o.x[j] - xi, o.y[j], o.curve.dy[j]));
                    }
                    overlapping += 1;
                }
                if overlapping == 0 {
                    if record {
                        ev.lonely.push(c.curve.index[i]);
                    }
                    continue;
                }
                let quadratic = local == LocalFit::Quadratic && overlapping >= 2;
                let (yf, var) = local_value(&nb, quadratic);
                let dy = c.curve.dy[i];
                sum += (c.y[i] - yf).powi(2) / (dy * dy + var);
                ev.taking_part[b] += 1;
                if record {
                    ev.used.push(c.curve.index[i]);
                }
            }
        }
    }
    let n = ev.taking_part[0] + ev.taking_part[1];
    ev.s = if n > 0 { sum / n as f64 } else { 0.0 };
    ev
}

// ---------------------------------------------------------------------------
// Minimisation

/// The fit's problem: which data, which parameters are free.
#[derive(Clone, Copy)]
struct Problem<'a> {
    data: &'a Data,
    range: (f64, f64),
    window: Option<f64>,
    local: LocalFit,
    min_overlap: f64,
    /// `None`: `(rho_c, y_exp, delta)` free; `Some(rho_c)`: `(y_exp, delta)`
    /// free; see `fixed_delta`.
    fixed_rho_c: Option<f64>,
    /// With `fixed_rho_c`: `Some(delta)` leaves only `y_exp` free.
    fixed_delta: Option<f64>,
}

impl Problem<'_> {
    fn unpack(&self, p: &[f64]) -> (f64, f64, f64) {
        match (self.fixed_rho_c, self.fixed_delta) {
            (None, _) => (p[0], p[1], p[2]),
            (Some(r), None) => (r, p[0], p[1]),
            (Some(r), Some(d)) => (r, p[0], d),
        }
    }

    /// Cost: S, or `REJECTED (1 + deficit)` outside the allowed region.
    fn cost_of(&self, p: &[f64]) -> f64 {
        let (rc, ye, d) = self.unpack(p);
        if !(rc.is_finite() && ye.is_finite() && d.is_finite()) {
            return REJECTED * 1e3;
        }
        let span = (self.range.1 - self.range.0).max(1e-6);
        let mut pen = 0.0;
        if self.fixed_rho_c.is_none() {
            pen += (self.range.0 - rc).max(0.0) / span + (rc - self.range.1).max(0.0) / span;
        }
        pen += (0.0 - ye).max(0.0) + (ye - 10.0).max(0.0);
        pen += (0.05 - d).max(0.0) + (d - 10.0).max(0.0);
        if pen > 0.0 {
            return REJECTED * (2.0 + pen);
        }
        let ev = evaluate(self.data, rc, ye, d, self.window, self.local, false);
        let def = ev.deficit(self.min_overlap);
        if def > 0.0 {
            REJECTED * (1.0 + def)
        } else {
            ev.s
        }
    }
}

impl CostFunction for Problem<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Self::Param) -> std::result::Result<f64, argmin::core::Error> {
        Ok(self.cost_of(p))
    }
}

/// Nelder–Mead from `start` with initial steps `steps`, restarted once from
/// its end point; returns the best parameters and cost.
fn minimise(problem: &Problem, start: &[f64], steps: &[f64]) -> (Vec<f64>, f64) {
    let mut best = (start.to_vec(), problem.cost_of(start));
    for round in 0..2 {
        let scale = if round == 0 { 1.0 } else { 0.3 };
        let mut simplex = vec![best.0.clone()];
        for (k, s) in steps.iter().enumerate() {
            let mut v = best.0.clone();
            v[k] += s * scale;
            simplex.push(v);
        }
        let Ok(solver) = NelderMead::new(simplex).with_sd_tolerance(1e-10) else {
            break;
        };
        let run = Executor::new(*problem, solver)
            .configure(|s| s.max_iters(3000))
            .run();
        if let Ok(res) = run {
            let state = res.state();
            if let Some(p) = state.get_best_param() {
                let c = problem.cost_of(p);
                if c < best.1 {
                    best = (p.clone(), c);
                }
            }
        }
    }
    best
}

const STEPS3: [f64; 3] = [f64::NAN, 0.3, 0.2];

/// The full `(rho_c, beta, Delta)` fit from the grid of starts.
fn fit_eta(problem: &Problem, start_range: (f64, f64), starts: usize) -> (Vec<f64>, f64) {
    let n = starts.max(1);
    let mut steps = STEPS3;
    steps[0] = ((problem.range.1 - problem.range.0) / 10.0).max(1e-3);
    let mut best: Option<(Vec<f64>, f64)> = None;
    for k in 0..n {
        let rc = start_range.0 + (k as f64 + 0.5) / n as f64 * (start_range.1 - start_range.0);
        for (b0, d0) in [(1.0, 1.0), (2.5, 1.5)] {
            let r = minimise(problem, &[rc, b0, d0], &steps);
            if best.as_ref().is_none_or(|b| r.1 < b.1) {
                best = Some(r);
            }
        }
    }
    best.expect("at least one start")
}

/// The one-parameter `nu` fit at fixed `rho_c`, `Delta`: a scan, then
/// Nelder–Mead from the best of it.
fn fit_nu(problem: &Problem) -> (f64, f64) {
    let mut best = (0.0, f64::INFINITY);
    for k in 0..=60 {
        let nu = 0.05 * k as f64;
        let c = problem.cost_of(&[nu]);
        if c < best.1 {
            best = (nu, c);
        }
    }
    let (p, c) = minimise(problem, &[best.0], &[0.05]);
    (p[0], c)
}

// ---------------------------------------------------------------------------
// The analysis

fn input_error(msg: String) -> anyhow::Error {
    RunError::Input(msg).into()
}

fn gauss(rng: &mut Pcg64) -> f64 {
    let unif = |r: &mut Pcg64| (r.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
    let u = 1.0 - unif(rng);
    let v = unif(rng);
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

fn perturbed(data: &Data, scale: f64, rng: &mut Pcg64) -> Data {
    let mut d = data.clone();
    for c in &mut d.curves {
        for (y, dy) in c.ln_y.iter_mut().zip(&c.dy) {
            *y += scale * dy * gauss(rng);
        }
    }
    d
}

fn std_dev(v: &[f64]) -> f64 {
    if v.len() < 2 {
        return f64::NAN;
    }
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
}

fn distinct_densities(points: &[Point]) -> Vec<f64> {
    let mut d: Vec<f64> = points.iter().map(|p| p.rho).collect();
    d.sort_by(f64::total_cmp);
    d.dedup_by(|a, b| same(*a, *b));
    d
}

/// Groups reasons by their head (the text before the first ':' or '(').
fn reason_head(r: &str) -> &str {
    let end = r.find([':', '(']).unwrap_or(r.len());
    r[..end].trim()
}

fn exclusion_summary(excluded: &[(usize, String)]) -> String {
    let mut heads: Vec<(&str, usize)> = Vec::new();
    for (_, r) in excluded {
        let h = reason_head(r);
        match heads.iter_mut().find(|(k, _)| *k == h) {
            Some(e) => e.1 += 1,
            None => heads.push((h, 1)),
        }
    }
    heads
        .iter()
        .map(|(h, n)| format!("{n} {h}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The whole analysis: selection, the `inv_eta` fit, the `nu` fit, the
/// bootstrap (see the module docs).
pub fn analyze_collapse(points: &[Point], opts: &FitOptions) -> Result<CollapseAnalysis> {
    let t0 = Instant::now();
    if !(opts.min_overlap > 0.0 && opts.min_overlap <= 1.0) {
        return Err(input_error(format!(
            "min_overlap = {} must lie in (0, 1]",
            opts.min_overlap
        )));
    }
    if opts.bootstrap < 2 {
        return Err(input_error(format!(
            "--bootstrap {}: needs at least 2 replicates (the errors are their standard deviation)",
            opts.bootstrap
        )));
    }
    if let Some(w) = opts.rho_window.filter(|w| w.is_nan() || *w <= 0.0) {
        return Err(input_error(format!("--rho-window {w} must be positive")));
    }
    let sel = select(points, opts);
    let mut notes = Vec::new();
    if sel.usable.len() < MIN_POINTS {
        let why = if sel.excluded.is_empty() {
            String::new()
        } else {
            format!(
                " ({} excluded: {})",
                sel.excluded.len(),
                exclusion_summary(&sel.excluded)
            )
        };
        return Err(input_error(format!(
            "only {} usable point(s) of {} (a collapse fit needs at least {MIN_POINTS}){why}",
            sel.usable.len(),
            points.len()
        )));
    }
    let dens = distinct_densities(&sel.usable);
    let range = match opts.rho_c_range {
        Some((a, b)) if a.is_finite() && b.is_finite() && a < b => (a, b),
        Some((a, b)) => {
            return Err(input_error(format!(
                "--rho-c-range {a},{b}: needs two finite values, the first smaller"
            )))
        }
        None => (dens[0], dens[dens.len() - 1]),
    };
    // Where both branches have two densities, inside the range.
    let m = dens.len();
    let start_range = if m >= 4 {
        (range.0.max(dens[1]), range.1.min(dens[m - 2]))
    } else {
        (1.0, 0.0)
    };
    if start_range.0 >= start_range.1 {
        let list: Vec<String> = dens.iter().map(|d| format!("{d}")).collect();
        return Err(input_error(format!(
            "the usable points do not give two branches: a collapse needs two or more densities on each side of rho_c within [{}, {}]; usable densities: {}",
            range.0,
            range.1,
            list.join(", ")
        )));
    }

    let vals: Vec<(f64, Option<f64>)> = sel
        .usable
        .iter()
        .map(|p| (p.inv_eta.unwrap_or(1.0), p.inv_eta_err))
        .collect();
    let (errs, n) = relative_errors(&vals, "inv_eta");
    notes.extend(n);
    let items: Vec<(&Point, f64, f64)> = sel
        .usable
        .iter()
        .zip(&errs)
        .map(|(p, e)| (p, p.inv_eta.unwrap_or(1.0), *e))
        .collect();
    let data = build_data(&items);
    let problem = Problem {
        data: &data,
        range,
        window: opts.rho_window,
        local: opts.local,
        min_overlap: opts.min_overlap,
        fixed_rho_c: None,
        fixed_delta: None,
    };
    let (best, cost) = fit_eta(&problem, start_range, opts.starts);
    if cost >= REJECTED {
        return Err(input_error(format!(
            "no parameter set makes {:.0}% of the {} usable points overlap with another density of their branch: the densities or stresses are too far apart for a collapse",
            100.0 * opts.min_overlap,
            sel.usable.len()
        )));
    }
    let (rho_c, beta, delta) = (best[0], best[1], best[2]);
    let ev = evaluate(&data, rho_c, beta, delta, opts.rho_window, opts.local, true);
    let mut excluded = sel.excluded.clone();
    for i in &ev.outside {
        excluded.push((
            *i,
            format!(
                "outside --rho-window: |rho - rho_c| > {} at the fitted rho_c",
                opts.rho_window.unwrap_or(0.0)
            ),
        ));
    }
    for i in &ev.lonely {
        excluded.push((
            *i,
            "no overlap: no other density of its branch reaches its scaled stress at the fitted parameters"
                .to_string(),
        ));
    }
    excluded.sort_by_key(|e| e.0);
    let mut used = ev.used.clone();
    used.sort_unstable();

    // 1/xi data: the used points that have a positive xi.
    let xi_points: Vec<&Point> = sel
        .usable
        .iter()
        .filter(|p| used.binary_search(&p.index).is_ok())
        .filter(|p| p.xi.is_some_and(|x| x > 0.0))
        .collect();
    let xi_data = if xi_points.len() >= MIN_XI_POINTS {
        let vals: Vec<(f64, Option<f64>)> = xi_points
            .iter()
            .map(|p| {
                let x = p.xi.unwrap_or(1.0);
                (x, p.xi_err)
            })
            .collect();
        let (errs, n) = relative_errors(&vals, "xi");
        notes.extend(n);
        let items: Vec<(&Point, f64, f64)> = xi_points
            .iter()
            .zip(&errs)
            .map(|(p, e)| (*p, 1.0 / p.xi.unwrap_or(1.0), *e))
            .collect();
        Some(build_data(&items))
    } else {
        notes.push(format!(
            "only {} used point(s) have xi (a nu fit needs {MIN_XI_POINTS}): nu not fitted",
            xi_points.len()
        ));
        None
    };
    let mut nu_fit = None;
    let mut nu_used = Vec::new();
    let mut delta_xi_fit = None;
    if let Some(xd) = &xi_data {
        let (nu, c) = fit_nu(&xi_problem(problem, xd, rho_c, delta));
        if c >= REJECTED {
            notes.push(
                "the xi points do not overlap enough at the fitted rho_c and Delta: nu not fitted"
                    .to_string(),
            );
        } else {
            let e = evaluate(xd, rho_c, nu, delta, opts.rho_window, opts.local, true);
            nu_used = e.used.clone();
            nu_used.sort_unstable();
            nu_fit = Some((nu, c));
            let mut pd = xi_problem(problem, xd, rho_c, delta);
            pd.fixed_delta = None;
            let (p, c2) = minimise(&pd, &[nu, delta], &[0.1, 0.2]);
            if c2 < REJECTED {
                delta_xi_fit = Some(p[1]);
            }
        }
    }

    // Bootstrap.
    let mut rng = Pcg64::seed_from_u64(opts.seed);
    let scale = cost.max(1.0).sqrt();
    let nu_scale = nu_fit.map_or(1.0, |(_, c)| c.max(1.0).sqrt());
    let (mut rcs, mut bs, mut ds, mut nus, mut dxs) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut failed = 0;
    let mut steps = STEPS3;
    steps[0] = ((range.1 - range.0) / 10.0).max(1e-3);
    for _ in 0..opts.bootstrap {
        let d = perturbed(&data, scale, &mut rng);
        let pb = Problem {
            data: &d,
            ..problem
        };
        let (p, c) = minimise(&pb, &best, &steps);
        let xd = xi_data.as_ref().map(|x| perturbed(x, nu_scale, &mut rng));
        if c >= REJECTED {
            failed += 1;
            continue;
        }
        rcs.push(p[0]);
        bs.push(p[1]);
        ds.push(p[2]);
        if let (Some(xd), Some((nu, _))) = (&xd, nu_fit) {
            let pn = xi_problem(problem, xd, p[0], p[2]);
            let (q, cn) = minimise(&pn, &[nu], &[0.05]);
            if cn < REJECTED {
                nus.push(q[0]);
            }
            if let Some(dx) = delta_xi_fit {
                let mut pd = xi_problem(problem, xd, p[0], p[2]);
                pd.fixed_delta = None;
                let (q2, c2) = minimise(&pd, &[nu, dx], &[0.1, 0.2]);
                if c2 < REJECTED {
                    dxs.push(q2[1]);
                }
            }
        }
    }
    if failed > 0 {
        notes.push(format!(
            "{failed} of {} bootstrap replicate(s) found no acceptable parameter set and were left out",
            opts.bootstrap
        ));
    }
    if cost > 1.0 {
        notes.push(format!(
            "S = {cost:.2} > 1: the bootstrap noise was widened by sqrt(S) = {scale:.2}"
        ));
    }
    // Replicates that all land on the best fit: a measure flat around it
    // (which points overlap changes in jumps), not a sharp minimum.
    let (sd_rc, sd_d) = (std_dev(&rcs), std_dev(&ds));
    let undetermined =
        rcs.len() >= 2 && (sd_rc < 1e-3 * (range.1 - range.0) || sd_d < 1e-3 * delta.abs());
    if undetermined {
        notes.push(format!(
            "UNDETERMINED: the bootstrap replicates barely move from the best fit (spread {sd_rc:.1e} in rho_c, below 1e-3 of the searched range, or {sd_d:.1e} in Delta, below 1e-3 of it): the measure is flat there (which points overlap changes in jumps), so the quoted errors mean nothing and these data do not determine rho_c, beta and Delta; add stresses or run longer"
        ));
    }
    let est = |v: f64, s: &[f64]| Estimate {
        value: v,
        err: std_dev(s),
    };
    let fit = CollapseFit {
        rho_c: est(rho_c, &rcs),
        beta: est(beta, &bs),
        delta: est(delta, &ds),
        nu: nu_fit.map(|(nu, _)| est(nu, &nus)),
        quality: cost,
        used,
        excluded,
        n_bootstrap: opts.bootstrap,
    };
    Ok(CollapseAnalysis {
        fit,
        rows: points.len(),
        usable: sel.usable.len(),
        rho_c_range: range,
        nu_quality: nu_fit.map(|(_, c)| c),
        nu_used,
        delta_xi: delta_xi_fit.map(|d| est(d, &dxs)),
        bootstrap_failed: failed,
        undetermined,
        notes,
        elapsed: t0.elapsed(),
    })
}

/// `base` on the 1/xi data `d` with `rho_c` and `Delta` fixed.
fn xi_problem<'a>(base: Problem<'a>, d: &'a Data, rho_c: f64, delta: f64) -> Problem<'a> {
    Problem {
        data: d,
        fixed_rho_c: Some(rho_c),
        fixed_delta: Some(delta),
        ..base
    }
}

// ---------------------------------------------------------------------------
// Report and command line

fn pm(e: &Estimate, digits: usize) -> String {
    format!("{:.*} ± {:.*}", digits, e.value, digits, e.err)
}

/// The human-readable report of an analysis.
pub fn report(a: &CollapseAnalysis, points: &[Point]) -> String {
    let f = &a.fit;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "scaling collapse  inv_eta = |rho - rho_c|^beta f(sigma / |rho - rho_c|^Delta)"
    );
    let _ = writeln!(
        s,
        "points: {} rows, {} used, {} excluded{}",
        a.rows,
        f.used.len(),
        f.excluded.len(),
        if f.excluded.is_empty() {
            String::new()
        } else {
            format!(" ({})", exclusion_summary(&f.excluded))
        }
    );
    let _ = writeln!(
        s,
        "measure: S = {:.3} (mean squared residual from the local master curve over the error bars; ~1 for a collapse within errors)",
        f.quality
    );
    let _ = writeln!(s);
    let _ = writeln!(s, "              fitted                 paper");
    let _ = writeln!(s, "  rho_c       {:<22} {PAPER_RHO_C}", pm(&f.rho_c, 5));
    let _ = writeln!(
        s,
        "  beta        {:<22} {PAPER_BETA} (1.7 ± 0.2)",
        pm(&f.beta, 3)
    );
    let _ = writeln!(
        s,
        "  Delta       {:<22} {PAPER_DELTA} ± 0.2",
        pm(&f.delta, 3)
    );
    let _ = writeln!(
        s,
        "  beta/Delta  {:<22.3} {:.3}",
        f.beta.value / f.delta.value,
        PAPER_BETA / PAPER_DELTA
    );
    match (&f.nu, a.nu_quality) {
        (Some(nu), Some(q)) => {
            let _ = writeln!(
                s,
                "  nu          {:<22} {PAPER_NU} ± 0.1   (1/xi collapse at the fitted rho_c, Delta: S = {q:.3}, {} points)",
                pm(nu, 3),
                a.nu_used.len()
            );
        }
        _ => {
            let _ = writeln!(s, "  nu          not fitted             {PAPER_NU} ± 0.1");
        }
    }
    if let Some(d) = &a.delta_xi {
        let _ = writeln!(
            s,
            "  (check) Delta from the 1/xi collapse alone: {}",
            pm(d, 3)
        );
    }
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "errors: standard deviation over {} parametric bootstrap replicates; rho_c searched in [{}, {}]",
        f.n_bootstrap - a.bootstrap_failed,
        a.rho_c_range.0,
        a.rho_c_range.1
    );
    for n in &a.notes {
        let _ = writeln!(s, "note: {n}");
    }
    if !f.excluded.is_empty() {
        let _ = writeln!(s, "excluded:");
        for (i, r) in &f.excluded {
            match points.iter().find(|p| p.index == *i) {
                Some(p) => {
                    let _ = writeln!(
                        s,
                        "  #{i} (N = {}, rho = {}, sigma = {:e}): {r}",
                        p.n, p.rho, p.sigma
                    );
                }
                None => {
                    let _ = writeln!(s, "  #{i}: {r}");
                }
            }
        }
    }
    let _ = writeln!(s, "time: {:.2} s", a.elapsed.as_secs_f64());
    s
}

/// `shearjam analyze ...`
#[derive(Args, Debug)]
pub struct AnalyzeArgs {
    #[command(subcommand)]
    command: AnalyzeCommand,
}

#[derive(Subcommand, Debug)]
enum AnalyzeCommand {
    /// Fit rho_c, beta, Delta (and nu) to a sweep table by a collapse-quality
    /// measure, with bootstrap errors.
    Collapse(CollapseArgs),
}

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
    /// Local approximation of the master curve.
    #[arg(long, value_enum, default_value_t = LocalFit::Quadratic)]
    local: LocalFit,
}

/// Runs `shearjam analyze ...`; input problems are [`RunError::Input`].
pub fn command(args: AnalyzeArgs) -> Result<()> {
    match args.command {
        AnalyzeCommand::Collapse(a) => collapse_command(a),
    }
}

fn collapse_command(a: CollapseArgs) -> Result<()> {
    let points =
        table::read_table(&a.table).map_err(|e| input_error(crate::error::one_line(&e)))?;
    let opts = FitOptions {
        rho_c_range: a.rho_c_range,
        bootstrap: a.bootstrap,
        seed: a.seed,
        sigma_max: a.sigma_max,
        rho_window: a.rho_window,
        min_overlap: a.min_overlap,
        local: a.local,
        ..FitOptions::default()
    };
    let analysis = analyze_collapse(&points, &opts).map_err(|e| {
        if crate::error::is_input(&e) {
            input_error(format!("{}: {e}", a.table.display()))
        } else {
            e
        }
    })?;
    print!("{}", report(&analysis, &points));
    if let Some(out) = &a.out {
        let json = serde_json::to_string_pretty(&analysis.fit)?;
        crate::checkpoint::write_atomic(out, format!("{json}\n").as_bytes())
            .with_context(|| format!("cannot write {}", out.display()))?;
        println!("fit written to {}", out.display());
    }
    Ok(())
}

// ---------------------------------------------------------------------------
// Synthetic data

/// Synthetic sweep tables made from a known scaling function, for tests and
/// for trying the analysis without a sweep.
pub mod synthetic {
    use super::*;

    /// What the synthetic table is made of.
    #[derive(Clone, Debug, PartialEq)]
    pub struct Truth {
        /// Critical density.
        pub rho_c: f64,
        /// Viscosity exponent.
        pub beta: f64,
        /// Crossover exponent.
        pub delta: f64,
        /// Correlation-length exponent.
        pub nu: f64,
        /// Densities.
        pub rhos: Vec<f64>,
        /// Stresses (each density gets all of them).
        pub sigmas: Vec<f64>,
        /// Relative Gaussian noise of inv_eta (and its stated error).
        pub noise: f64,
        /// Relative Gaussian noise of xi.
        pub xi_noise: f64,
        /// Particles (every point).
        pub n: usize,
    }

    impl Default for Truth {
        /// The paper's exponents; 9 densities 0.80 ... 0.88 (five below
        /// rho_c, four above), 7 stresses 1e-5 ... 1e-2 (half decades), 3%
        /// noise on inv_eta, 5% on xi.
        fn default() -> Self {
            Truth {
                rho_c: PAPER_RHO_C,
                beta: PAPER_BETA,
                delta: PAPER_DELTA,
                nu: PAPER_NU,
                rhos: vec![
                    0.800, 0.810, 0.820, 0.828, 0.834, 0.848, 0.855, 0.865, 0.880,
                ],
                sigmas: (0..7).map(|k| 1e-5 * 10f64.powf(0.5 * k as f64)).collect(),
                noise: 0.03,
                xi_noise: 0.05,
                n: 1024,
            }
        }
    }

    /// Crossover scale of the scaling functions.
    const ZC: f64 = 0.03;

    /// `f_-(z) = (1 + (z/zc)^2)^(a/2)` below rho_c (-> 1 at small z) and
    /// `f_+(z) = (z/zc)^a / (1 + zc/z)` above (-> 0 at small z), both
    /// `~ (z/zc)^a` at large z; `a = beta/Delta` (or `nu/Delta`).
    pub fn master(z: f64, a: f64, below: bool) -> f64 {
        let u = z / ZC;
        if below {
            (1.0 + u * u).powf(0.5 * a)
        } else {
            u.powf(a) / (1.0 + 1.0 / u)
        }
    }

    /// The points: `inv_eta = 100 t^beta f(z) e^(noise g)`,
    /// `1/xi = 0.5 t^nu h(z) e^(xi_noise g)` with `g` standard Gaussians from a
    /// PCG seeded with `seed`; errors are the noise levels times the values.
    pub fn points(truth: &Truth, seed: u64) -> Vec<Point> {
        let mut rng = Pcg64::seed_from_u64(seed);
        let mut out = Vec::new();
        for &rho in &truth.rhos {
            let t = (rho - truth.rho_c).abs();
            let below = rho < truth.rho_c;
            for &sigma in &truth.sigmas {
                let z = sigma / t.powf(truth.delta);
                let inv_eta = 100.0
                    * t.powf(truth.beta)
                    * master(z, truth.beta / truth.delta, below)
                    * (truth.noise * gauss(&mut rng)).exp();
                let inv_xi = 0.5
                    * t.powf(truth.nu)
                    * master(z, truth.nu / truth.delta, below)
                    * (truth.xi_noise * gauss(&mut rng)).exp();
                let xi = 1.0 / inv_xi;
                out.push(Point {
                    index: out.len(),
                    dir: None,
                    n: truth.n,
                    rho,
                    sigma,
                    inv_eta: Some(inv_eta),
                    inv_eta_err: Some(truth.noise * inv_eta),
                    xi: Some(xi),
                    xi_err: Some(truth.xi_noise * xi),
                    jammed: false,
                    stationary: Some(true),
                    area: None,
                });
            }
        }
        out
    }

    /// The points as a sweep table (the columns `table::read_table` reads;
    /// `lx = ly = sqrt(area)` where the area is known).
    pub fn to_csv(points: &[Point]) -> String {
        let opt = |v: Option<f64>| v.map(|x| format!("{x:e}")).unwrap_or_default();
        let mut w = table::csv_writer(Vec::new());
        let header =
            "index,id,dir,n,rho,sigma,inv_eta,inv_eta_err,xi,xi_err,jammed,stationary,lx,ly";
        w.write_record(header.split(','))
            .expect("writing to memory");
        for p in points {
            let l = p.area.map(f64::sqrt);
            let row = [
                p.index.to_string(),
                format!("p{}", p.index),
                p.dir
                    .as_ref()
                    .map(|d| d.display().to_string())
                    .unwrap_or_default(),
                p.n.to_string(),
                format!("{:e}", p.rho),
                format!("{:e}", p.sigma),
                opt(p.inv_eta),
                opt(p.inv_eta_err),
                opt(p.xi),
                opt(p.xi_err),
                p.jammed.to_string(),
                p.stationary.map(|b| b.to_string()).unwrap_or_default(),
                opt(l),
                opt(l),
            ];
            w.write_record(&row).expect("writing to memory");
        }
        String::from_utf8(w.into_inner().expect("writing to memory")).expect("UTF-8 cells")
    }
}

#[cfg(test)]
mod tests {
    use super::synthetic::{self, Truth};
    use super::*;

    fn point(index: usize, n: usize, rho: f64, sigma: f64, inv_eta: f64) -> Point {
        Point {
            index,
            dir: None,
            n,
            rho,
            sigma,
            inv_eta: Some(inv_eta),
            inv_eta_err: Some(0.03 * inv_eta),
            xi: None,
            xi_err: None,
            jammed: false,
            stationary: Some(true),
            area: Some(1000.0),
        }
    }

    fn data_of(points: &[Point]) -> Data {
        let items: Vec<(&Point, f64, f64)> = points
            .iter()
            .map(|p| {
                (
                    p,
                    p.inv_eta.unwrap(),
                    p.inv_eta_err.unwrap() / p.inv_eta.unwrap(),
                )
            })
            .collect();
        build_data(&items)
    }

    fn is_input_error(e: &anyhow::Error) -> bool {
        crate::error::is_input(e)
    }

    #[test]
    fn local_fits_are_exact_on_their_own_polynomials() {
        // y = 2 - 0.5 dx + 0.3 dx^2 at dx = -1.2, -0.4, 0.3, 0.9 (two "curves").
        let q = |dx: f64| 2.0 - 0.5 * dx + 0.3 * dx * dx;
        let nb: Vec<(f64, f64, f64)> = [-1.2, -0.4, 0.3, 0.9]
            .iter()
            .map(|&dx| (dx, q(dx), 0.03))
            .collect();
        let (a, var) = local_value(&nb, true);
        assert!((a - 2.0).abs() < 1e-12, "{a}");
        assert!(var > 0.0 && var.is_finite());
        let l = |dx: f64| 1.0 + 0.7 * dx;
        let nb: Vec<(f64, f64, f64)> = [-0.6, 0.5].iter().map(|&dx| (dx, l(dx), 0.1)).collect();
        let (a, var) = local_value(&nb, false);
        assert!((a - 1.0).abs() < 1e-12);
        // Two bracketing points: the interpolation's variance is at most
        // the larger point's.
        assert!(var > 0.0 && var <= 0.01 + 1e-15);
        // Degenerate abscissae fall back to a line, then to the mean.
        let nb = [
            (0.0, 1.0, 0.1),
            (0.0, 1.2, 0.1),
            (0.0, 1.1, 0.1),
            (0.0, 0.9, 0.1),
        ];
        let (a, var) = local_value(&nb, true);
        assert!((a - 1.05).abs() < 1e-12 && (var - 0.0025).abs() < 1e-12);
    }

    #[test]
    fn the_measure_is_small_at_the_truth_and_large_away_from_it() {
        let truth = Truth {
            noise: 1e-9,
            xi_noise: 1e-9,
            ..Truth::default()
        };
        let mut pts = synthetic::points(&truth, 1);
        for p in &mut pts {
            // Noise-free values with a 3% stated error.
            p.inv_eta_err = Some(0.03 * p.inv_eta.unwrap());
        }
        let data = data_of(&pts);
        let at = |rc, b, d| evaluate(&data, rc, b, d, None, LocalFit::Quadratic, false);
        let good = at(PAPER_RHO_C, PAPER_BETA, PAPER_DELTA);
        assert!(good.s < 0.05, "S at the truth = {}", good.s);
        assert!(good.fraction() > 0.9);
        assert!(at(PAPER_RHO_C, 1.4, PAPER_DELTA).s > 10.0);
        assert!(at(PAPER_RHO_C, PAPER_BETA, 1.0).s > 10.0);
        assert!(at(0.838, PAPER_BETA, PAPER_DELTA).s > 10.0);
        // A straight line leaves an interpolation error comparable to 3%.
        let lin = evaluate(
            &data,
            PAPER_RHO_C,
            PAPER_BETA,
            PAPER_DELTA,
            None,
            LocalFit::Linear,
            false,
        );
        assert!(lin.s > good.s);
    }

    #[test]
    fn spreading_the_curves_apart_cannot_win() {
        let pts = synthetic::points(&Truth::default(), 3);
        let data = data_of(&pts);
        let problem = Problem {
            data: &data,
            range: (0.80, 0.88),
            window: None,
            local: LocalFit::Quadratic,
            min_overlap: 0.9,
            fixed_rho_c: None,
            fixed_delta: None,
        };
        // A large Delta separates the densities in X: fewer points overlap.
        let at_truth = evaluate(
            &data,
            PAPER_RHO_C,
            PAPER_BETA,
            PAPER_DELTA,
            None,
            LocalFit::Quadratic,
            false,
        );
        let ev = evaluate(
            &data,
            PAPER_RHO_C,
            PAPER_BETA,
            8.0,
            None,
            LocalFit::Quadratic,
            false,
        );
        assert!(at_truth.fraction() > 0.9, "{}", at_truth.fraction());
        assert!(ev.fraction() < 0.9, "{}", ev.fraction());
        assert!(problem.cost_of(&[PAPER_RHO_C, PAPER_BETA, 8.0]) >= REJECTED);
        assert!(problem.cost_of(&[PAPER_RHO_C, PAPER_BETA, PAPER_DELTA]) < 10.0);
        // rho_c outside the range, or a branch with a single density.
        assert!(problem.cost_of(&[0.9, PAPER_BETA, PAPER_DELTA]) >= REJECTED);
        assert!(problem.cost_of(&[0.805, PAPER_BETA, PAPER_DELTA]) >= REJECTED);
        // The rejection points back: further out costs more.
        assert!(
            problem.cost_of(&[0.95, PAPER_BETA, PAPER_DELTA])
                > problem.cost_of(&[0.9, PAPER_BETA, PAPER_DELTA])
        );
    }

    #[test]
    fn selection_gives_each_exclusion_its_reason() {
        let mut pts = vec![
            point(0, 256, 0.82, 1e-4, 0.5),
            point(1, 256, 0.82, 1e-3, 2.0),
            point(2, 1024, 0.82, 1e-3, 2.1),
            point(3, 256, 0.85, 1e-4, 0.0),
            point(4, 256, 0.85, 1e-3, 0.1),
            point(5, 256, 0.80, 1e-2, 900.0),
            point(6, 256, 0.86, 1e-3, 0.2),
            point(7, 256, 0.81, 5e-2, 3.0),
            point(8, 256, 0.83, 1e-4, 0.4),
            point(9, 2048, 0.82, 1e-3, 0.0),
        ];
        pts[3].jammed = true;
        pts[4].stationary = Some(false);
        pts[6].inv_eta = None;
        pts[9].jammed = true;
        let opts = FitOptions {
            sigma_max: Some(1e-2),
            ..FitOptions::default()
        };
        let sel = select(&pts, &opts);
        let reason = |i: usize| {
            sel.excluded
                .iter()
                .find(|e| e.0 == i)
                .map(|e| e.1.clone())
                .unwrap_or_default()
        };
        assert!(reason(3).starts_with("jammed"), "{}", reason(3));
        assert!(reason(9).starts_with("jammed"));
        assert!(reason(4).starts_with("not stationary"));
        assert!(reason(5).starts_with("dilute"), "{}", reason(5));
        assert!(reason(6).starts_with("no inv_eta"));
        assert!(reason(7).starts_with("sigma above --sigma-max"));
        // N = 256 at (0.82, 1e-3) loses to N = 1024; the jammed N = 2048 does
        // not count (the largest N among the flowing runs is kept).
        assert!(reason(1).starts_with("finite size"), "{}", reason(1));
        assert!(reason(1).contains("N = 1024"));
        let kept: Vec<usize> = sel.usable.iter().map(|p| p.index).collect();
        assert_eq!(kept, vec![0, 2, 8]);
        assert_eq!(sel.excluded.len() + sel.usable.len(), pts.len());
        // A flowing run with inv_eta = 0 is not a flowing state either.
        let mut z = point(0, 64, 0.8, 1e-3, 0.0);
        z.area = None;
        let sel = select(&[z], &FitOptions::default());
        assert!(sel.excluded[0].1.starts_with("inv_eta <= 0"));
    }

    #[test]
    fn repeated_seeds_are_averaged_with_their_spread_in_the_error() {
        let mut a = point(0, 256, 0.82, 1e-3, 1.0);
        let mut b = point(1, 256, 0.82, 1e-3, 1.2);
        let c = point(2, 256, 0.82, 2e-3, 2.0);
        let d = point(3, 1024, 0.82, 1e-3, 1.5);
        a.inv_eta_err = Some(0.01);
        b.inv_eta_err = Some(0.01);
        let (pts, merged) = average_seeds(&[&a, &b, &c, &d]);
        assert_eq!(pts.len(), 3);
        assert_eq!(merged.len(), 1);
        assert_eq!(merged[0].0, 1);
        assert!(merged[0].1.starts_with("averaged with other seeds: into #0"));
        let m = &pts[0];
        assert_eq!(m.index, 0);
        assert!((m.inv_eta.unwrap() - 1.1).abs() < 1e-12);
        // The spread between the seeds (0.1414 / sqrt 2) beats the error
        // bars (0.01 / sqrt 2).
        assert!((m.inv_eta_err.unwrap() - 0.1).abs() < 1e-12, "{m:?}");
        // When the runs agree, the error bars are kept.
        b.inv_eta = Some(1.0);
        let (pts, _) = average_seeds(&[&a, &b]);
        assert!((pts[0].inv_eta_err.unwrap() - 0.01 / 2f64.sqrt()).abs() < 1e-12);
        // In a fit, three seeds of every state point count as one point each.
        let one = synthetic::points(&Truth::default(), 6);
        let mut three = Vec::new();
        for s in 0..3u64 {
            for p in synthetic::points(&Truth::default(), 10 + s) {
                let mut p = p;
                p.index += s as usize * one.len();
                three.push(p);
            }
        }
        let opts = FitOptions {
            bootstrap: 4,
            ..FitOptions::default()
        };
        let sel = select(&three, &opts);
        assert_eq!(sel.usable.len(), one.len());
        assert_eq!(sel.excluded.len(), 2 * one.len());
        let a = analyze_collapse(&three, &opts).unwrap();
        assert!(a.fit.used.iter().all(|i| *i < one.len()));
        assert_eq!(a.usable, one.len());
    }

    #[test]
    fn too_few_points_or_one_branch_are_input_errors() {
        let pts = synthetic::points(&Truth::default(), 1);
        let e = fit_collapse(&pts[..5], &FitOptions::default()).unwrap_err();
        assert!(
            is_input_error(&e) && e.to_string().contains("only 5 usable"),
            "{e}"
        );
        // All jammed: zero usable, the reasons counted in the message.
        let jammed: Vec<Point> = pts
            .iter()
            .take(10)
            .cloned()
            .map(|mut p| {
                p.jammed = true;
                p
            })
            .collect();
        let e = fit_collapse(&jammed, &FitOptions::default()).unwrap_err();
        assert!(e.to_string().contains("10 jammed"), "{e}");
        // Densities on one side of the range only.
        let below: Vec<Point> = pts.iter().filter(|p| p.rho < 0.84).cloned().collect();
        let opts = FitOptions {
            rho_c_range: Some((0.835, 0.85)),
            ..FitOptions::default()
        };
        let e = fit_collapse(&below, &opts).unwrap_err();
        assert!(
            is_input_error(&e) && e.to_string().contains("two branches"),
            "{e}"
        );
        // Three densities: cannot give two per branch.
        let three: Vec<Point> = pts
            .iter()
            .filter(|p| [0.80, 0.82, 0.855].iter().any(|r| same(*r, p.rho)))
            .cloned()
            .collect();
        let e = fit_collapse(&three, &FitOptions::default()).unwrap_err();
        assert!(is_input_error(&e), "{e}");
    }

    #[test]
    fn missing_errors_get_the_median_and_nu_needs_xi() {
        let mut pts = synthetic::points(&Truth::default(), 2);
        pts[10].inv_eta_err = None;
        for p in pts.iter_mut().skip(3) {
            p.xi = None;
        }
        let opts = FitOptions {
            bootstrap: 4,
            ..FitOptions::default()
        };
        let a = analyze_collapse(&pts, &opts).unwrap();
        assert!(a.fit.nu.is_none() && a.nu_quality.is_none());
        assert!(
            a.notes.iter().any(|n| n.contains("nu not fitted")),
            "{:?}",
            a.notes
        );
        assert!(a.notes.iter().any(|n| n.contains("median relative error")));
        assert!(scaled_xi(&pts, &a.fit).is_empty());
    }

    #[test]
    fn the_fit_is_deterministic_and_scaled_points_collapse() {
        let pts = synthetic::points(&Truth::default(), 4);
        let opts = FitOptions {
            bootstrap: 5,
            seed: 9,
            ..FitOptions::default()
        };
        let a = fit_collapse(&pts, &opts).unwrap();
        let b = fit_collapse(&pts, &opts).unwrap();
        assert_eq!(a, b);
        let s = scaled(&pts, &a);
        assert_eq!(s.len(), pts.len());
        for &(i, z, y, br) in &s {
            let p = &pts[i];
            let t = (p.rho - a.rho_c.value).abs();
            assert!((z - p.sigma / t.powf(a.delta.value)).abs() <= 1e-12 * z);
            assert!((y - p.inv_eta.unwrap() / t.powf(a.beta.value)).abs() <= 1e-12 * y);
            assert_eq!(br == Branch::Below, p.rho < a.rho_c.value);
            // Near the master curve: within 20% of 100 f(z) at the truth
            // (the fitted exponents are close to it).
            let f = 100.0 * synthetic::master(z, a.beta.value / a.delta.value, br == Branch::Below);
            assert!((y / f).ln().abs() < 0.5, "point {i}: {y} against {f}");
        }
        assert_eq!(scaled_xi(&pts, &a).len(), pts.len());
    }

    #[test]
    fn the_rho_window_leaves_out_far_densities() {
        let pts = synthetic::points(&Truth::default(), 5);
        let opts = FitOptions {
            rho_window: Some(0.03),
            bootstrap: 10,
            ..FitOptions::default()
        };
        let f = fit_collapse(&pts, &opts).unwrap();
        assert!((f.rho_c.value - PAPER_RHO_C).abs() < 0.005, "{:?}", f.rho_c);
        for p in &pts {
            let far = (p.rho - f.rho_c.value).abs() > 0.03;
            let out = f
                .excluded
                .iter()
                .any(|e| e.0 == p.index && e.1.starts_with("outside --rho-window"));
            assert_eq!(far, out, "rho = {}", p.rho);
        }
        assert!(!f
            .used
            .iter()
            .any(|i| (pts[*i].rho - f.rho_c.value).abs() > 0.03));
        let e = fit_collapse(
            &pts,
            &FitOptions {
                bootstrap: 1,
                ..FitOptions::default()
            },
        )
        .unwrap_err();
        assert!(is_input_error(&e), "{e}");
    }

    #[test]
    fn parse_range_accepts_a_comma_pair() {
        assert_eq!(parse_range("0.83,0.85"), Ok((0.83, 0.85)));
        assert!(parse_range("0.85,0.83").is_err());
        assert!(parse_range("0.85").is_err());
        assert!(parse_range("a,b").is_err());
    }
}
