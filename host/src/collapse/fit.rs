//! The minimisation: the fit's problem (which data, which parameters free),
//! Nelder–Mead over it, and the fits built from it.
//!
//! Nelder–Mead (`argmin`) on `(rho_c, beta, Delta)` from [`FitOptions::starts`](super::FitOptions::starts)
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

use super::measure::{evaluate, Data};
use super::select::distinct_densities;
use super::types::{input_error, FitOptions, LocalFit};
use crate::table::Point;
use anyhow::Result;
use argmin::core::{CostFunction, Executor, State};
use argmin::solver::neldermead::NelderMead;

/// Cost of a rejected parameter set (plus a deficit that points back).
const REJECTED: f64 = 1e6;
/// Cost of falling short of the overlap requirement, per unit of relative
/// shortfall.
const OVERLAP_PENALTY: f64 = 1e3;

/// The fit's problem: which data, which parameters are free.
#[derive(Clone, Copy)]
pub(super) struct Problem<'a> {
    pub(super) data: &'a Data,
    pub(super) range: (f64, f64),
    pub(super) window: Option<f64>,
    pub(super) local: LocalFit,
    pub(super) min_overlap: f64,
    /// `None`: `(rho_c, y_exp, delta)` free; `Some(rho_c)`: `(y_exp, delta)`
    /// free; see `fixed_delta`.
    pub(super) fixed_rho_c: Option<f64>,
    /// With `fixed_rho_c`: `Some(delta)` leaves only `y_exp` free.
    pub(super) fixed_delta: Option<f64>,
}

impl<'a> Problem<'a> {
    /// The full `(rho_c, beta, Delta)` problem on `data`, `rho_c` in `range`.
    pub(super) fn new(data: &'a Data, range: (f64, f64), opts: &FitOptions) -> Self {
        Problem {
            data,
            range,
            window: opts.rho_window,
            local: opts.local,
            min_overlap: opts.min_overlap,
            fixed_rho_c: None,
            fixed_delta: None,
        }
    }

    fn unpack(&self, p: &[f64]) -> (f64, f64, f64) {
        match (self.fixed_rho_c, self.fixed_delta) {
            (None, _) => (p[0], p[1], p[2]),
            (Some(r), None) => (r, p[0], p[1]),
            (Some(r), Some(d)) => (r, p[0], d),
        }
    }

    /// Outside the box of allowed parameters: `REJECTED (2 + distance)`.
    fn out_of_box(&self, rc: f64, ye: f64, d: f64) -> Option<f64> {
        if !(rc.is_finite() && ye.is_finite() && d.is_finite()) {
            return Some(REJECTED * 1e3);
        }
        let span = (self.range.1 - self.range.0).max(1e-6);
        let mut pen = 0.0;
        if self.fixed_rho_c.is_none() {
            pen += (self.range.0 - rc).max(0.0) / span + (rc - self.range.1).max(0.0) / span;
        }
        pen += (0.0 - ye).max(0.0) + (ye - 10.0).max(0.0);
        pen += (0.05 - d).max(0.0) + (d - 10.0).max(0.0);
        (pen > 0.0).then_some(REJECTED * (2.0 + pen))
    }

    /// Cost: `S + OVERLAP_PENALTY * deficit` inside the box (continuous
    /// there), `REJECTED (2 + distance)` outside it.
    pub(super) fn cost_of(&self, p: &[f64]) -> f64 {
        let (rc, ye, d) = self.unpack(p);
        if let Some(c) = self.out_of_box(rc, ye, d) {
            return c;
        }
        let ev = evaluate(self.data, rc, ye, d, self.window, self.local, false);
        ev.s + OVERLAP_PENALTY * ev.deficit(self.min_overlap)
    }

    /// Whether `p` is an accepted parameter set: inside the box, the overlap
    /// requirement met to 1% of itself.
    pub(super) fn accepted(&self, p: &[f64]) -> bool {
        let (rc, ye, d) = self.unpack(p);
        self.out_of_box(rc, ye, d).is_none()
            && evaluate(self.data, rc, ye, d, self.window, self.local, false)
                .deficit(self.min_overlap)
                < ACCEPT_DEFICIT
    }
}

/// The overlap shortfall (relative) up to which a fit is accepted.
const ACCEPT_DEFICIT: f64 = 0.01;

impl CostFunction for Problem<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Self::Param) -> std::result::Result<f64, argmin::core::Error> {
        Ok(self.cost_of(p))
    }
}

/// Nelder–Mead from `start` with initial steps `steps`, restarted once from
/// its end point; returns the best parameters and cost.
pub(super) fn minimise(problem: &Problem, start: &[f64], steps: &[f64]) -> (Vec<f64>, f64) {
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

/// The initial simplex steps of the `(rho_c, beta, Delta)` fit: a tenth of
/// the `rho_c` range (at least 1e-3), 0.3 and 0.2.
pub(super) fn steps(range: (f64, f64)) -> [f64; 3] {
    let mut steps = STEPS3;
    steps[0] = ((range.1 - range.0) / 10.0).max(1e-3);
    steps
}

/// The `(beta, Delta)` starting pairs of every `rho_c` start.
pub(super) const STARTS: [(f64, f64); 2] = [(1.0, 1.0), (2.5, 1.5)];

/// The full `(rho_c, beta, Delta)` fit from the grid of starts.
fn fit_eta(problem: &Problem, start_range: (f64, f64), starts: usize) -> (Vec<f64>, f64) {
    let n = starts.max(1);
    let steps = steps(problem.range);
    let mut best: Option<(Vec<f64>, f64)> = None;
    for k in 0..n {
        let rc = start_range.0 + (k as f64 + 0.5) / n as f64 * (start_range.1 - start_range.0);
        for (b0, d0) in STARTS {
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
pub(super) fn fit_nu(problem: &Problem) -> (f64, f64) {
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

/// The `nu` fit on the 1/xi data `xd` at fixed `rho_c`, `Delta`; `None`
/// when no accepted `nu` exists.
pub(super) fn nu_of(base: Problem, xd: &Data, rho_c: f64, delta: f64) -> Option<(f64, f64)> {
    let p = xi_problem(base, xd, rho_c, delta);
    let (nu, c) = fit_nu(&p);
    p.accepted(&[nu]).then_some((nu, c))
}

/// `base` on the 1/xi data `d` with `rho_c` and `Delta` fixed.
pub(super) fn xi_problem<'a>(
    base: Problem<'a>,
    d: &'a Data,
    rho_c: f64,
    delta: f64,
) -> Problem<'a> {
    Problem {
        data: d,
        fixed_rho_c: Some(rho_c),
        fixed_delta: Some(delta),
        ..base
    }
}

/// Where the fit searches: the usable densities, the allowed `rho_c` range
/// and the part of it from which the starts are spread.
pub(super) struct Search {
    /// The usable densities, sorted, each once.
    pub(super) densities: Vec<f64>,
    /// Allowed `rho_c` (the option, or the range of the densities).
    pub(super) range: (f64, f64),
    /// Where both branches have two densities, inside `range`.
    pub(super) start_range: (f64, f64),
}

impl Search {
    /// The search over `usable`; an input error when the range is not a
    /// range or the densities do not give two branches.
    pub(super) fn of(usable: &[Point], opts: &FitOptions) -> Result<Search> {
        let dens = distinct_densities(usable);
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
        Ok(Search {
            densities: dens,
            range,
            start_range,
        })
    }
}

/// The central `(rho_c, beta, Delta)` fit and its cost S; an input error
/// when no start ends in an accepted parameter set.
pub(super) fn central(
    problem: &Problem,
    search: &Search,
    opts: &FitOptions,
    usable: usize,
) -> Result<(Vec<f64>, f64)> {
    let (best, cost) = fit_eta(problem, search.start_range, opts.starts);
    if !problem.accepted(&best) {
        return Err(input_error(format!(
            "no parameter set makes {:.0}% of the {usable} usable points overlap with another density of their branch: the densities or stresses are too far apart for a collapse",
            100.0 * opts.min_overlap,
        )));
    }
    Ok((best, cost))
}

/// The `1/xi` data and their fits at the central `rho_c` and `Delta`.
#[derive(Clone, Debug, Default)]
pub(super) struct XiFit {
    /// The data (`None`: too few points with `xi`).
    pub(super) data: Option<Data>,
    /// `nu` and the measure S at it.
    pub(super) nu: Option<(f64, f64)>,
    /// Table indices of the points the `nu` fit used, sorted.
    pub(super) used: Vec<usize>,
    /// `Delta` fitted again with `nu` (the check).
    pub(super) delta: Option<f64>,
}

/// `nu` on the `1/xi` data at the central `rho_c` and `Delta`, and `Delta`
/// again from those data alone; a note when `nu` finds no accepted value.
pub(super) fn xi_fits(
    problem: Problem,
    data: Option<Data>,
    rho_c: f64,
    delta: f64,
    notes: &mut Vec<String>,
) -> XiFit {
    let mut out = XiFit::default();
    let Some(xd) = &data else {
        return out;
    };
    match nu_of(problem, xd, rho_c, delta) {
        None => notes.push(
            "the xi points do not overlap enough at the fitted rho_c and Delta: nu not fitted"
                .to_string(),
        ),
        Some((nu, c)) => {
            let e = evaluate(xd, rho_c, nu, delta, problem.window, problem.local, true);
            out.used = e.used.clone();
            out.used.sort_unstable();
            out.nu = Some((nu, c));
            let mut pd = xi_problem(problem, xd, rho_c, delta);
            pd.fixed_delta = None;
            let (p, _) = minimise(&pd, &[nu, delta], &[0.1, 0.2]);
            if pd.accepted(&p) {
                out.delta = Some(p[1]);
            }
        }
    }
    out.data = data;
    out
}

#[cfg(test)]
mod tests {
    use super::super::synthetic::{self, Truth};
    use super::super::tests::data_of;
    use super::super::{PAPER_BETA, PAPER_DELTA, PAPER_RHO_C, RHO_C_FADE};
    use super::*;

    #[test]
    fn spreading_the_curves_apart_cannot_win() {
        let pts = synthetic::points(&Truth::default(), 3);
        let data = data_of(&pts);
        let problem = Problem {
            data: &data,
            range: (0.80, 0.88),
            window: None,
            local: LocalFit::Cubic,
            min_overlap: 0.9,
            fixed_rho_c: None,
            fixed_delta: None,
        };
        // A large Delta separates the densities in X: fewer points overlap.
        let ev = |d| {
            evaluate(
                &data,
                PAPER_RHO_C,
                PAPER_BETA,
                d,
                None,
                LocalFit::Cubic,
                false,
            )
        };
        assert!(
            ev(PAPER_DELTA).fraction() > 0.9,
            "{}",
            ev(PAPER_DELTA).fraction()
        );
        assert!(ev(8.0).fraction() < 0.9, "{}", ev(8.0).fraction());
        assert!(!problem.accepted(&[PAPER_RHO_C, PAPER_BETA, 8.0]));
        assert!(problem.cost_of(&[PAPER_RHO_C, PAPER_BETA, 8.0]) > 100.0);
        assert!(problem.accepted(&[PAPER_RHO_C, PAPER_BETA, PAPER_DELTA]));
        assert!(problem.cost_of(&[PAPER_RHO_C, PAPER_BETA, PAPER_DELTA]) < 10.0);
        // rho_c outside the range, or a branch with a single density.
        assert!(problem.cost_of(&[0.9, PAPER_BETA, PAPER_DELTA]) >= REJECTED);
        assert!(!problem.accepted(&[0.805, PAPER_BETA, PAPER_DELTA]));
        assert!(problem.cost_of(&[0.805, PAPER_BETA, PAPER_DELTA]) > 100.0);
        // The rejection points back: further out costs more.
        assert!(
            problem.cost_of(&[0.95, PAPER_BETA, PAPER_DELTA])
                > problem.cost_of(&[0.9, PAPER_BETA, PAPER_DELTA])
        );
    }

    /// The measure is continuous in rho_c: sampled every 1e-6 across the
    /// whole range (crossing every density, where a curve changes branch),
    /// no step between neighbours exceeds a small bound, while the old
    /// measure (points entering and leaving the overlap) jumped by O(1).
    #[test]
    fn the_cost_is_continuous_in_rho_c() {
        let pts = synthetic::points(&Truth::default(), 5);
        let data = data_of(&pts);
        let problem = Problem {
            data: &data,
            range: (0.80, 0.88),
            window: Some(0.04),
            local: LocalFit::Cubic,
            min_overlap: 0.6,
            fixed_rho_c: None,
            fixed_delta: None,
        };
        for (beta, delta) in [(PAPER_BETA, PAPER_DELTA), (1.0, 1.0), (2.5, 1.5)] {
            let (a, b) = (0.81, 0.87);
            let n = 60_000;
            let mut prev = problem.cost_of(&[a, beta, delta]);
            // Largest relative step away from the densities, and within
            // 2 RHO_C_FADE of one (where ln|rho - rho_c| changes fast).
            let mut worst = [(0.0f64, a); 2];
            for k in 1..=n {
                let rc = a + (b - a) * k as f64 / n as f64;
                let c = problem.cost_of(&[rc, beta, delta]);
                assert!(c.is_finite());
                let jump = (c - prev).abs() / (1.0 + prev.abs().min(c.abs()));
                let near = usize::from(
                    Truth::default()
                        .rhos
                        .iter()
                        .any(|r| (r - rc).abs() < 2.0 * RHO_C_FADE),
                );
                if jump > worst[near].0 {
                    worst[near] = (jump, rc);
                }
                prev = c;
            }
            eprintln!(
                "beta {beta}, Delta {delta}: largest relative step {:.2e} at rho_c = {:.6}, near a density {:.2e} at {:.6}",
                worst[0].0, worst[0].1, worst[1].0, worst[1].1
            );
            // One point of ~60 entering or leaving the old measure moved it
            // by about 1/60 = 1.7e-2.
            assert!(
                worst[0].0 < 2e-3,
                "beta {beta}, Delta {delta}: step {:?}",
                worst[0]
            );
            assert!(
                worst[1].0 < 3e-2,
                "beta {beta}, Delta {delta}: step {:?}",
                worst[1]
            );
        }
    }
}
