//! Which rows of a sweep table the fit can use, and why each other row is
//! left out.
//!
//! Left out, each with its reason in [`CollapseFit::excluded`](crate::table::CollapseFit::excluded): jammed runs
//! (no flowing state); no or a non-positive `inv_eta`; `sigma <= 0`; runs
//! whose gamma-dot series failed the stationarity test; rows that repeat
//! a state point (same `N`, `rho`, `sigma`: other seeds), which are averaged
//! into its first row with the spread between the seeds in the error
//! ([`average_seeds`]); dilute points,
//! `inv_eta > 0.5 Lx Ly` (half the no-contact value `D_gamma Lx Ly`: not in the
//! critical regime); `sigma` above `--sigma-max`; where a density was run at
//! several `N`, all but its main `N`, the largest `N` with at least half as
//! many points there as the best-covered one ([`main_n_per_rho`]: finite
//! size); during the
//! fit, points with `|rho - rho_c|` above `--rho-window`; and at the end the
//! points that had no neighbours at the fitted parameters. A missing or
//! non-positive `inv_eta_err` is replaced by the median relative error of the
//! other points (5% when none has one), and relative errors are floored at
//! 0.1%, both with a note.

use super::measure::{same, Eval};
use super::types::{input_error, FitOptions, MIN_POINTS};
use crate::table::Point;
use anyhow::Result;

/// The points a fit can use and those it cannot, with reasons.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Selection {
    /// Usable points.
    pub usable: Vec<Point>,
    /// `(table index, reason)` of the others.
    pub excluded: Vec<(usize, String)>,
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
    (
        Some(mean),
        Some(propagated.map_or(between, |p| p.max(between))),
    )
}

/// At each density, the N of its collapse curve: the largest N with at
/// least half as many points there as the N with the most. (A sweep that
/// adds other N at one stress, for Fig. 1a, does not cut a density's curve
/// into pieces; one that runs two N over the same stresses keeps the larger.)
pub fn main_n_per_rho<P: std::ops::Deref<Target = Point>>(points: &[P]) -> Vec<(f64, usize)> {
    let mut counts: Vec<(f64, usize, usize)> = Vec::new();
    for p in points {
        match counts
            .iter_mut()
            .find(|(r, n, _)| same(*r, p.rho) && *n == p.n)
        {
            Some(c) => c.2 += 1,
            None => counts.push((p.rho, p.n, 1)),
        }
    }
    let mut main: Vec<(f64, usize)> = Vec::new();
    for &(rho, _, _) in &counts {
        if main.iter().any(|(r, _)| same(*r, rho)) {
            continue;
        }
        let here: Vec<(usize, usize)> = counts
            .iter()
            .filter(|(r, _, _)| same(*r, rho))
            .map(|&(_, n, k)| (n, k))
            .collect();
        let most = here.iter().map(|&(_, k)| k).max().unwrap_or(0);
        let n = here
            .iter()
            .filter(|&&(_, k)| 2 * k >= most)
            .map(|&(n, _)| n)
            .max()
            .unwrap_or(0);
        main.push((rho, n));
    }
    main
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
    let main = main_n_per_rho(&valid);
    for p in &valid {
        let n = main
            .iter()
            .find(|(r, _)| same(*r, p.rho))
            .map_or(p.n, |(_, n)| *n);
        if n == p.n {
            sel.usable.push((*p).clone());
        } else {
            sel.excluded.push((
                p.index,
                format!(
                    "finite size: one N per density, and at rho = {} it is N = {n} (the largest \
                     N with at least half the most points there), not {}",
                    p.rho, p.n
                ),
            ));
        }
    }
    sel.excluded.sort_by_key(|e| e.0);
    sel
}
/// The densities of `points`, sorted, each once.
pub(super) fn distinct_densities(points: &[Point]) -> Vec<f64> {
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

/// The exclusions counted by reason: `"7 not stationary, 3 jammed"`.
pub(super) fn exclusion_summary(excluded: &[(usize, String)]) -> String {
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

/// Refuses a selection too small for a fit: [`MIN_POINTS`], with the
/// exclusions counted in the message.
pub(super) fn enough(sel: &Selection, rows: usize) -> Result<()> {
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
            "only {} usable point(s) of {rows} (a collapse fit needs at least {MIN_POINTS}){why}",
            sel.usable.len(),
        )));
    }
    Ok(())
}

/// The points the fit used at its parameters (`ev`, recorded), sorted, and
/// every exclusion: the selection's, then those outside the window or at
/// `rho_c`, and those without overlap, sorted by table index.
pub(super) fn after_fit(
    sel: &Selection,
    ev: &Eval,
    rho_c: f64,
    rho_window: Option<f64>,
) -> (Vec<usize>, Vec<(usize, String)>) {
    let mut excluded = sel.excluded.clone();
    for i in &ev.outside {
        let at = sel
            .usable
            .iter()
            .find(|p| p.index == *i)
            .is_some_and(|p| p.rho == rho_c);
        excluded.push((
            *i,
            if at {
                "at rho_c: its density is the fitted rho_c".to_string()
            } else {
                format!(
                    "outside --rho-window: |rho - rho_c| > {} at the fitted rho_c",
                    rho_window.unwrap_or(0.0)
                )
            },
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
    (used, excluded)
}

#[cfg(test)]
mod tests {
    use super::super::synthetic::{self, Truth};
    use super::super::tests::point;
    use super::super::{analyze_collapse, FitOptions};
    use super::*;

    #[test]
    fn each_density_keeps_the_largest_n_with_half_the_most_points() {
        let pts = [
            point(0, 256, 0.82, 1e-4, 0.5),
            point(1, 256, 0.82, 1e-3, 2.0),
            point(2, 1024, 0.82, 1e-4, 0.6),
            point(3, 256, 0.83, 1e-4, 0.4),
            point(4, 1024, 0.83, 1e-4, 0.45),
            point(5, 64, 0.84, 1e-4, 0.1),
        ];
        let refs: Vec<&Point> = pts.iter().collect();
        let main = main_n_per_rho(&refs);
        assert_eq!(main, vec![(0.82, 1024), (0.83, 1024), (0.84, 64)]);
        // A Fig. 1a series (one stress) beside a curve of five: the curve.
        let mut series: Vec<Point> = (0..5)
            .map(|k| point(k, 256, 0.8, 1e-4 * (k + 1) as f64, 0.5))
            .collect();
        series.push(point(5, 1024, 0.8, 1e-4, 0.5));
        series.push(point(6, 512, 0.8, 1e-4, 0.5));
        let refs: Vec<&Point> = series.iter().collect();
        assert_eq!(main_n_per_rho(&refs), vec![(0.8, 256)]);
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
        // At rho = 0.82 N = 256 has two flowing points and N = 1024 one (half
        // of two): the density's curve is N = 1024's; the jammed N = 2048 does
        // not count.
        assert!(reason(0).starts_with("finite size"), "{}", reason(0));
        assert!(reason(1).contains("N = 1024"), "{}", reason(1));
        let kept: Vec<usize> = sel.usable.iter().map(|p| p.index).collect();
        assert_eq!(kept, vec![2, 8]);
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
        assert!(merged[0]
            .1
            .starts_with("averaged with other seeds: into #0"));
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
}
