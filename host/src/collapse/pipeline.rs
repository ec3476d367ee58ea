//! The pipeline: selection, the central fit, the `1/xi` fits, the bootstrap,
//! the window refits and the judgement, in that order.

use super::fit::{self, Problem, Search};
use super::judge::{judge, Judged};
use super::measure::{self, evaluate};
use super::select::{self, select};
use super::types::{input_error, CollapseAnalysis, FitOptions};
use super::{bootstrap, window};
use crate::table::{CollapseFit, Estimate, Point};
use anyhow::Result;
use std::time::Instant;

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
