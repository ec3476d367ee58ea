//! The scaling-collapse analysis: fits `rho_c`, `beta`, `Delta` (and `nu`) of
//!
//! ```text
//! inv_eta = |rho - rho_c|^beta f_±(sigma / |rho - rho_c|^Delta)
//! 1/xi    = |rho - rho_c|^nu   h_±(sigma / |rho - rho_c|^Delta)
//! ```
//!
//! (Olsson & Teitel, PRL 99, 178001, Eqs. 5 and 7) to a sweep table by
//! minimising a measure of collapse quality, never by eye. [`analyze_collapse`]
//! is the pipeline, one step a file:
//!
//! - `select`: which rows the fit can use, and why the others are left out;
//! - `measure`: the data in log variables and the collapse measure S;
//! - `fit`: the minimisation of S, for `(rho_c, beta, Delta)` and for `nu`;
//! - `bootstrap`: the errors, from refits of perturbed data;
//! - `window`: the refits without the densities nearest `rho_c` or the
//!   largest stress;
//! - `judge`: whether the data determine the fit;
//! - [`report`]: the human-readable report;
//! - `command`: `shearjam analyze collapse` over a table file;
//! - [`synthetic`]: tables of known exponents, for tests.

mod bootstrap;
mod command;
mod fit;
mod judge;
mod measure;
mod report;
mod select;
pub mod synthetic;
#[cfg(test)]
mod tests;
mod window;

pub use command::{command, MAX_BOOTSTRAP};
pub use judge::DETERMINED_MAX_ERR;
pub use measure::{scaled, scaled_xi, RHO_C_FADE};
pub use report::report;
pub use select::{average_seeds, main_n_per_rho, select, Selection};

use crate::error::RunError;
use crate::table::{CollapseFit, Estimate, Point};
use anyhow::Result;
use clap::ValueEnum;
use fit::{Problem, Search};
use judge::{judge, Judged};
use measure::evaluate;
use serde::{Deserialize, Serialize};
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

/// How another density's curve is interpolated at a point's scaled stress.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
pub enum LocalFit {
    /// Piecewise linear between the bracketing points.
    Linear,
    /// Monotone piecewise cubic (PCHIP, Fritsch–Carlson) through the curve's
    /// points: smooth, no overshoot; a straight line's interpolation error
    /// across half a decade of sigma is comparable to a 3% noise.
    // Fit files of older versions name it "quadratic": read, but not
    // accepted on the command line, where the name misled.
    #[serde(alias = "quadratic")]
    Cubic,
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
    /// The interpolation of the other densities' curves (default cubic).
    pub local: LocalFit,
    /// Starting values of `rho_c` (default 8), each with two `(beta, Delta)`.
    pub starts: usize,
    /// Refit with the window changed (the densities nearest rho_c, the
    /// largest stress left out) for the window error (default true).
    pub window_refits: bool,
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
            local: LocalFit::Cubic,
            starts: 8,
            window_refits: true,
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
    /// The data do not determine rho_c, beta and Delta (the reasons are in
    /// `notes`, each starting `UNDETERMINED`): see [`judge`].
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

/// The whole analysis: selection, the `inv_eta` fit, the `nu` fit, the
/// bootstrap, the window refits and the judgement (see the module docs).
pub fn analyze_collapse(points: &[Point], opts: &FitOptions) -> Result<CollapseAnalysis> {
    let t0 = Instant::now();
    check(opts)?;
    let sel = select(points, opts);
    select::enough(&sel, points.len())?;
    let search = Search::of(&sel.usable, opts)?;
    let mut notes = Vec::new();
    let data = measure::inv_eta_data(&sel.usable, &mut notes);
    let problem = Problem::new(&data, search.range, opts);
    let (best, cost) = fit::central(&problem, &search, opts, sel.usable.len())?;
    let (rho_c, beta, delta) = (best[0], best[1], best[2]);
    let ev = evaluate(&data, rho_c, beta, delta, opts.rho_window, opts.local, true);
    let (used, excluded) = select::after_fit(&sel, &ev, rho_c, opts.rho_window);
    let xi_data = measure::xi_data(&sel.usable, &used, &mut notes);
    let xi = fit::xi_fits(problem, xi_data, rho_c, delta, &mut notes);
    let reps = bootstrap::replicates(problem, &data, &best, cost, &xi, opts, &mut notes);
    let window = if opts.window_refits {
        window::window_refits(problem, &data, xi.data.as_ref(), &best, &mut notes)
    } else {
        Vec::new()
    };
    let verdict = judge(&Judged {
        overlap: (
            ev.fraction(),
            [ev.branch_fraction(0), ev.branch_fraction(1)],
        ),
        min_overlap: opts.min_overlap,
        window: opts.window_refits.then_some(window.len()),
        best: &best,
        range: search.range,
        starts: (search.start_range, opts.starts.max(1)),
        densities: &search.densities,
        replicates: [&reps.rho_c, &reps.beta, &reps.delta],
        requested: opts.bootstrap,
        stuck: reps.stuck,
    });
    let undetermined = verdict.iter().any(|n| n.starts_with("UNDETERMINED"));
    notes.extend(verdict);
    let est = |v: f64, s: &[f64]| Estimate {
        value: v,
        err: bootstrap::std_dev(s),
    };
    let fit = CollapseFit {
        rho_c: est(rho_c, &reps.rho_c),
        beta: est(beta, &reps.beta),
        delta: est(delta, &reps.delta),
        nu: xi.nu.map(|(nu, _)| est(nu, &reps.nu)),
        quality: cost,
        used,
        excluded,
        n_bootstrap: opts.bootstrap,
        window,
        undetermined,
    };
    Ok(CollapseAnalysis {
        fit,
        rows: points.len(),
        usable: sel.usable.len(),
        rho_c_range: search.range,
        nu_quality: xi.nu.map(|(_, c)| c),
        nu_used: xi.used,
        delta_xi: xi.delta.map(|d| est(d, &reps.delta_xi)),
        bootstrap_failed: reps.failed,
        undetermined,
        notes,
        elapsed: t0.elapsed(),
    })
}

/// The options a fit cannot run with: an input error naming the value.
fn check(opts: &FitOptions) -> Result<()> {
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
    Ok(())
}

/// An input problem ([`RunError::Input`], exit code 2 in the CLI).
fn input_error(msg: String) -> anyhow::Error {
    RunError::Input(msg).into()
}
