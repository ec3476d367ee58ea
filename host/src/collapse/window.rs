//! The window error: the fit again without the densities nearest `rho_c`
//! or without the largest stress.

use super::fit::{minimise, nu_of, steps, Problem};
use super::measure::{same, Data};
use super::types::{MIN_POINTS, MIN_XI_POINTS};
use crate::table::WindowFit;

/// The refits of the window error: each from the
/// central fit and from `rho_c` moved by a twentieth of the range either
/// way, the best accepted one kept. A refit that is not possible (too few
/// points or densities left) or finds no accepted fit is a note.
pub(super) fn window_refits(
    problem: Problem,
    data: &Data,
    xi: Option<&Data>,
    best: &[f64],
    notes: &mut Vec<String>,
) -> Vec<WindowFit> {
    let rc = best[0];
    let below = data
        .curves
        .iter()
        .filter(|c| c.rho < rc)
        .map(|c| c.rho)
        .fold(f64::NAN, f64::max);
    let above = data
        .curves
        .iter()
        .filter(|c| c.rho > rc)
        .map(|c| c.rho)
        .fold(f64::NAN, f64::min);
    let top = data
        .curves
        .iter()
        .flat_map(|c| c.ln_sigma.iter().copied())
        .fold(f64::NEG_INFINITY, f64::max);
    type Drop = Box<dyn Fn(f64, f64) -> bool>;
    let variants: Vec<(String, Drop)> = vec![
        (
            format!("the density nearest rho_c below it (rho = {below})"),
            Box::new(move |r, _| same(r, below)),
        ),
        (
            format!("the density nearest rho_c above it (rho = {above})"),
            Box::new(move |r, _| same(r, above)),
        ),
        (
            format!("the largest stress (sigma = {:e})", ten_digits(top.exp())),
            Box::new(move |_, ls| (ls - top).abs() < 1e-9),
        ),
    ];
    let span = problem.range.1 - problem.range.0;
    let steps = steps(problem.range);
    let mut out = Vec::new();
    for (label, drop) in variants {
        let d = data.without(&drop);
        let side = |b: bool| d.curves.iter().filter(|c| (c.rho > rc) == b).count();
        if d.points() < MIN_POINTS || side(false) < 2 || side(true) < 2 {
            notes.push(format!(
                "window: no refit without {label} (too few points or densities left)"
            ));
            continue;
        }
        let p = Problem {
            data: &d,
            ..problem
        };
        let mut found: Option<(Vec<f64>, f64)> = None;
        for shift in [0.0, -0.05, 0.05] {
            let mut start = best.to_vec();
            start[0] = (rc + shift * span).clamp(problem.range.0, problem.range.1);
            let r = minimise(&p, &start, &steps);
            if p.accepted(&r.0) && found.as_ref().is_none_or(|f| r.1 < f.1) {
                found = Some(r);
            }
        }
        let Some((q, c)) = found else {
            notes.push(format!(
                "window: the refit without {label} found no accepted parameter set"
            ));
            continue;
        };
        let nu = xi.and_then(|x| {
            let xd = x.without(&drop);
            if xd.points() < MIN_XI_POINTS {
                notes.push(format!(
                    "window: no nu without {label} ({} points with xi left, {MIN_XI_POINTS} needed)",
                    xd.points()
                ));
                return None;
            }
            let nu = nu_of(problem, &xd, q[0], q[2]).map(|v| v.0);
            if nu.is_none() {
                notes.push(format!(
                    "window: no nu without {label} (the 1/xi collapse found no accepted nu: outside its range or \
                     too little overlap between densities)"
                ));
            }
            nu
        });
        out.push(WindowFit {
            left_out: label,
            points: d.points(),
            rho_c: q[0],
            beta: q[1],
            delta: q[2],
            nu,
            quality: c,
        });
    }
    out
}

/// through `ln` and `exp` prints as it was asked for (`8e-3`, not
/// `7.999999999999997e-3`).
fn ten_digits(v: f64) -> f64 {
    format!("{v:.9e}").parse().unwrap_or(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stress_prints_as_asked_for() {
        assert_eq!(format!("{:e}", ten_digits(8e-3f64.ln().exp())), "8e-3");
        assert_eq!(format!("{:e}", ten_digits(7.999999999999997e-3)), "8e-3");
        assert_eq!(format!("{:e}", ten_digits(1.58e-4)), "1.58e-4");
    }
}
