//! What the analysis is asked and what it answers: the options, the result,
//! the paper's values to compare with, and the input error of a table or an
//! option the fit cannot use.

use crate::error::RunError;
use crate::table::{CollapseFit, Estimate};
use clap::ValueEnum;
use serde::{Deserialize, Serialize};
use std::time::Duration;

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

/// An input problem ([`RunError::Input`], exit code 2 in the CLI).
pub(super) fn input_error(msg: String) -> anyhow::Error {
    RunError::Input(msg).into()
}
