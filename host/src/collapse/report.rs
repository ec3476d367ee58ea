//! The human-readable report of an analysis: the fit beside the paper's
//! values, the window, the notes and every exclusion with its reason.

use super::select::exclusion_summary;
use super::types::{CollapseAnalysis, PAPER_BETA, PAPER_DELTA, PAPER_NU, PAPER_RHO_C};
use crate::table::{Estimate, Point};
use std::fmt::Write as _;

/// `value ± err` with `digits` decimals.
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
    if let Some(w) = f.window_error() {
        let _ = writeln!(s, "window: the fit without part of the data");
        for v in &f.window {
            let _ = writeln!(
                s,
                "  without {}: rho_c {:.5}, beta {:.3}, Delta {:.3}, nu {}, S = {:.3} ({} points)",
                v.left_out,
                v.rho_c,
                v.beta,
                v.delta,
                v.nu.map_or("-".to_string(), |n| format!("{n:.3}")),
                v.quality,
                v.points
            );
        }
        let _ = writeln!(
            s,
            "  window error (largest shift): rho_c {:.5}, beta {:.3}, Delta {:.3}, nu {}",
            w.rho_c,
            w.beta,
            w.delta,
            w.nu.map_or("-".to_string(), |n| format!("{n:.3}"))
        );
    }
    let _ = writeln!(
        s,
        "determined: {}",
        if a.undetermined {
            "NO (see the UNDETERMINED notes)"
        } else {
            "yes (bootstrap errors below 0.005 in rho_c and 0.5 in beta and Delta, the minimum inside the search range, the replicates spread)"
        }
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
