//! The bootstrap behind the fit's errors.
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

use super::fit::{fit_nu, minimise, steps, xi_problem, Problem, XiFit};
use super::measure::Data;
use super::types::FitOptions;
use rand_core::{Rng, SeedableRng};
use rand_pcg::Pcg64;

/// A standard Gaussian (Box–Muller) from two uniforms of `rng`.
pub(super) fn gauss(rng: &mut Pcg64) -> f64 {
    let unif = |r: &mut Pcg64| (r.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
    let u = 1.0 - unif(rng);
    let v = unif(rng);
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// `data` with every `ln y` moved by `scale` times its error times a Gaussian.
fn perturbed(data: &Data, scale: f64, rng: &mut Pcg64) -> Data {
    let mut d = data.clone();
    for c in &mut d.curves {
        for (y, dy) in c.ln_y.iter_mut().zip(&c.dy) {
            *y += scale * dy * gauss(rng);
        }
    }
    d
}

/// The sample standard deviation; NaN for fewer than two values.
pub(super) fn std_dev(v: &[f64]) -> f64 {
    if v.len() < 2 {
        return f64::NAN;
    }
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
}

/// The accepted replicates' parameters, and what the others did.
#[derive(Clone, Debug, Default)]
pub(super) struct Replicates {
    /// `rho_c` of each accepted replicate.
    pub(super) rho_c: Vec<f64>,
    /// `beta` of each accepted replicate.
    pub(super) beta: Vec<f64>,
    /// `Delta` of each accepted replicate.
    pub(super) delta: Vec<f64>,
    /// `nu` of the accepted replicates whose `nu` fit was accepted.
    pub(super) nu: Vec<f64>,
    /// `Delta` from the `1/xi` data alone, where that refit was accepted.
    pub(super) delta_xi: Vec<f64>,
    /// Replicates whose fit ended in a rejected region (left out).
    pub(super) failed: usize,
    /// Accepted replicates that ended exactly at the central fit.
    pub(super) stuck: usize,
}

/// `opts.bootstrap` replicates of the fit from the central one (`best`, of
/// cost `cost`; `xi` its `1/xi` data and fits), seeded with `opts.seed`;
/// notes the replicates left out and a widened noise.
pub(super) fn replicates(
    problem: Problem,
    data: &Data,
    best: &[f64],
    cost: f64,
    xi: &XiFit,
    opts: &FitOptions,
    notes: &mut Vec<String>,
) -> Replicates {
    let mut rng = Pcg64::seed_from_u64(opts.seed);
    let scale = cost.max(1.0).sqrt();
    let nu_scale = xi.nu.map_or(1.0, |(_, c)| c.max(1.0).sqrt());
    let mut r = Replicates::default();
    let steps = steps(problem.range);
    for _ in 0..opts.bootstrap {
        let d = perturbed(data, scale, &mut rng);
        let pb = Problem {
            data: &d,
            ..problem
        };
        let (p, _) = minimise(&pb, best, &steps);
        let xd = xi.data.as_ref().map(|x| perturbed(x, nu_scale, &mut rng));
        if !pb.accepted(&p) {
            r.failed += 1;
            continue;
        }
        if p.iter()
            .zip(best)
            .all(|(a, b)| (a - b).abs() <= 1e-9 * b.abs())
        {
            r.stuck += 1;
        }
        r.rho_c.push(p[0]);
        r.beta.push(p[1]);
        r.delta.push(p[2]);
        if let (Some(xd), Some((nu, _))) = (&xd, xi.nu) {
            // The scan and refinement of the central fit, not a descent from
            // its nu: the 1/xi measure can have more than one minimum, and
            // new data (another seed) may pick another one.
            let pn = xi_problem(problem, xd, p[0], p[2]);
            let (q, _) = fit_nu(&pn);
            if pn.accepted(&[q]) {
                r.nu.push(q);
            }
            if let Some(dx) = xi.delta {
                let mut pd = xi_problem(problem, xd, p[0], p[2]);
                pd.fixed_delta = None;
                let (q2, _) = minimise(&pd, &[nu, dx], &[0.1, 0.2]);
                if pd.accepted(&q2) {
                    r.delta_xi.push(q2[1]);
                }
            }
        }
    }
    if r.failed > 0 {
        notes.push(format!(
            "{} of {} bootstrap replicate(s) found no acceptable parameter set and were left out",
            r.failed, opts.bootstrap
        ));
    }
    if cost > 1.0 {
        notes.push(format!(
            "S = {cost:.2} > 1: the bootstrap noise was widened by sqrt(S) = {scale:.2}"
        ));
    }
    r
}
