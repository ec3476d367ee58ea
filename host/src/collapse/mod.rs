//! The scaling-collapse analysis: fits `rho_c`, `beta`, `Delta` (and `nu`) of
//!
//! ```text
//! inv_eta = |rho - rho_c|^beta f_±(sigma / |rho - rho_c|^Delta)
//! 1/xi    = |rho - rho_c|^nu   h_±(sigma / |rho - rho_c|^Delta)
//! ```
//!
//! (Olsson & Teitel, PRL 99, 178001, Eqs. 5 and 7) to a sweep table by
//! minimising a measure of collapse quality, never by eye. [`analyze_collapse`]
//! (`pipeline`) is the pipeline over the options and results of `types`, one
//! step a file:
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
mod pipeline;
mod report;
mod select;
pub mod synthetic;
#[cfg(test)]
mod tests;
mod types;
mod window;

pub use command::{command, MAX_BOOTSTRAP};
pub use judge::DETERMINED_MAX_ERR;
pub use measure::{scaled, scaled_xi, RHO_C_FADE};
pub use pipeline::{analyze_collapse, fit_collapse};
pub use report::report;
pub use select::{average_seeds, main_n_per_rho, select, Selection};
pub use types::{
    Branch, CollapseAnalysis, FitOptions, LocalFit, MIN_POINTS, MIN_XI_POINTS, PAPER_BETA,
    PAPER_DELTA, PAPER_NU, PAPER_RHO_C,
};
