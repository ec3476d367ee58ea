//! The collapse measure: the data in log variables, one curve per density,
//! and the quality S of their collapse at trial parameters.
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
//! (the default [`LocalFit::Cubic`](super::LocalFit::Cubic); a straight line's interpolation error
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
//! simplex walks back) unless at least [`FitOptions::min_overlap`](super::FitOptions::min_overlap) (default
//! 60%) of the points in play take part and each branch has at least two
//! taking part. The same rejection keeps `rho_c` inside the `--rho-c-range`
//! (default: the range of the usable densities), `0 < beta < 10` and
//! `0.05 < Delta < 10`.

use super::types::{Branch, LocalFit, MIN_XI_POINTS};
use crate::table::{CollapseFit, Point};

/// Floor of relative error bars.
const REL_ERR_FLOOR: f64 = 1e-3;
/// Relative error assumed when no point of a table has one.
const REL_ERR_DEFAULT: f64 = 0.05;

/// Whether two densities (or stresses) of a table are the same value.
pub(super) fn same(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs())
}

/// One density: its points sorted by sigma, in its own frame (`ln sigma`,
/// `ln y`), with the slopes of its monotone cubic interpolant.
#[derive(Clone, Debug)]
pub(super) struct Curve {
    pub(super) rho: f64,
    pub(super) index: Vec<usize>,
    pub(super) ln_sigma: Vec<f64>,
    pub(super) ln_y: Vec<f64>,
    pub(super) dy: Vec<f64>,
    /// `d ln y / d ln sigma` at the points (Fritsch–Carlson).
    pub(super) slope: Vec<f64>,
}

impl Curve {
    /// Recomputes the interpolant's slopes after `ln_y` changed.
    pub(super) fn refresh(&mut self) {
        self.slope = pchip_slopes(&self.ln_sigma, &self.ln_y);
    }

    /// The curve at `u = ln sigma` inside its range: the interpolated
    /// `ln y` and the variance of linear interpolation between the two
    /// bracketing points' errors.
    pub(super) fn at(&self, u: f64, local: LocalFit) -> (f64, f64) {
        let x = &self.ln_sigma;
        let m = x.len();
        let k = x.partition_point(|v| *v <= u).clamp(1, m - 1);
        let j = k - 1;
        let h = x[k] - x[j];
        let t = if h > 0.0 {
            ((u - x[j]) / h).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let var = (1.0 - t).powi(2) * self.dy[j].powi(2) + t * t * self.dy[k].powi(2);
        let (y0, y1) = (self.ln_y[j], self.ln_y[k]);
        let v = match local {
            LocalFit::Linear => y0 + t * (y1 - y0),
            LocalFit::Cubic => {
                let (t2, t3) = (t * t, t * t * t);
                (2.0 * t3 - 3.0 * t2 + 1.0) * y0
                    + (t3 - 2.0 * t2 + t) * h * self.slope[j]
                    + (-2.0 * t3 + 3.0 * t2) * y1
                    + (t3 - t2) * h * self.slope[k]
            }
        };
        (v, var)
    }
}

/// Fritsch–Carlson slopes of the monotone piecewise-cubic (PCHIP)
/// interpolant through `(x, y)`, `x` increasing: zero at a local extremum,
/// the weighted harmonic mean of the neighbouring secants elsewhere, and the
/// end secants at the ends. No overshoot between points.
fn pchip_slopes(x: &[f64], y: &[f64]) -> Vec<f64> {
    let m = x.len();
    if m < 2 {
        return vec![0.0; m];
    }
    let h: Vec<f64> = x.windows(2).map(|w| (w[1] - w[0]).max(1e-300)).collect();
    let d: Vec<f64> = (0..m - 1).map(|i| (y[i + 1] - y[i]) / h[i]).collect();
    let mut s = vec![0.0; m];
    s[0] = d[0];
    s[m - 1] = d[m - 2];
    for i in 1..m - 1 {
        if d[i - 1] * d[i] > 0.0 {
            let w1 = 2.0 * h[i] + h[i - 1];
            let w2 = h[i] + 2.0 * h[i - 1];
            s[i] = (w1 + w2) / (w1 / d[i - 1] + w2 / d[i]);
        }
    }
    s
}

/// The density curves of one quantity (`inv_eta` or `1/xi`).
#[derive(Clone, Debug)]
pub(super) struct Data {
    pub(super) curves: Vec<Curve>,
}

/// Groups `(point, value, error)` into density curves; errors are relative.
pub(super) fn build_data(items: &[(&Point, f64, f64)]) -> Data {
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
                    slope: Vec::new(),
                });
                curves.last_mut().expect("just pushed")
            }
        };
        c.index.push(p.index);
        c.ln_sigma.push(p.sigma.ln());
        c.ln_y.push(v.ln());
        c.dy.push(*dy);
    }
    for c in &mut curves {
        c.refresh();
    }
    Data { curves }
}

impl Data {
    /// The data without the points `drop` names (by density and sigma);
    /// curves left with no point go.
    pub(super) fn without(&self, drop: impl Fn(f64, f64) -> bool) -> Data {
        let mut curves = Vec::new();
        for c in &self.curves {
            let keep: Vec<usize> = (0..c.index.len())
                .filter(|&i| !drop(c.rho, c.ln_sigma[i]))
                .collect();
            if keep.is_empty() {
                continue;
            }
            let mut n = Curve {
                rho: c.rho,
                index: keep.iter().map(|&i| c.index[i]).collect(),
                ln_sigma: keep.iter().map(|&i| c.ln_sigma[i]).collect(),
                ln_y: keep.iter().map(|&i| c.ln_y[i]).collect(),
                dy: keep.iter().map(|&i| c.dy[i]).collect(),
                slope: Vec::new(),
            };
            n.refresh();
            curves.push(n);
        }
        Data { curves }
    }

    /// The number of points over all curves.
    pub(super) fn points(&self) -> usize {
        self.curves.iter().map(|c| c.index.len()).sum()
    }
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

/// `0` for `u <= 0`, `1` for `u >= 1`, `3u^2 - 2u^3` between: the smooth
/// ramp of every weight in the measure.
fn ramp(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * (3.0 - 2.0 * u)
}

/// Densities closer than this to `rho_c` fade out of the measure (their
/// scaled stress runs off to infinity there, and at `rho_c` they change
/// branch).
pub const RHO_C_FADE: f64 = 5e-4;
/// Width of the `--rho-window` taper, as a fraction of the window.
const WINDOW_TAPER: f64 = 0.1;

/// The measure at one parameter set.
#[derive(Clone, Debug, Default)]
pub(super) struct Eval {
    /// S (weighted mean normalised squared residual); 0 when nothing
    /// overlaps.
    pub(super) s: f64,
    /// Weight of the points in play per branch (a point counts its
    /// density's weight: 1, tapered at the window's edge and at `rho_c`).
    pub(super) in_play: [f64; 2],
    /// Of that, the weight covered by other densities' ranges (a point's
    /// cover is the sum of its overlap weights, capped at 1).
    pub(super) covered: [f64; 2],
    /// Table indices with some cover (only when asked).
    pub(super) used: Vec<usize>,
    /// Table indices in play without cover (only when asked).
    pub(super) lonely: Vec<usize>,
    /// Table indices outside the window or at rho_c (only when asked).
    pub(super) outside: Vec<usize>,
}

impl Eval {
    /// The covered fraction of the points in play, both branches together.
    pub(super) fn fraction(&self) -> f64 {
        let e = self.in_play[0] + self.in_play[1];
        if e <= 0.0 {
            0.0
        } else {
            (self.covered[0] + self.covered[1]) / e
        }
    }

    /// 0 when the overlap requirement holds, else the relative shortfall:
    /// of the whole (below `min_overlap`) and of each branch (below half of
    /// it). Continuous in the parameters.
    pub(super) fn deficit(&self, min_overlap: f64) -> f64 {
        let mut d = (min_overlap - self.fraction()).max(0.0) / min_overlap;
        let half = 0.5 * min_overlap;
        for b in 0..2 {
            let f = if self.in_play[b] > 0.0 {
                self.covered[b] / self.in_play[b]
            } else {
                0.0
            };
            d += (half - f).max(0.0) / half;
        }
        d
    }

    /// The covered fraction of branch `b`'s points in play (0: below
    /// `rho_c`, 1: above).
    pub(super) fn branch_fraction(&self, b: usize) -> f64 {
        if self.in_play[b] > 0.0 {
            self.covered[b] / self.in_play[b]
        } else {
            0.0
        }
    }
}

/// A density curve scaled at trial parameters.
struct Scaled<'a> {
    curve: &'a Curve,
    /// `ln |rho - rho_c|`.
    lt: f64,
    /// Its weight (window taper, fade at rho_c).
    v: f64,
    branch: usize,
    /// Its X range and the width of the ramp at its ends.
    lo: f64,
    hi: f64,
    h: f64,
}

/// The measure S of the module docs at `(rho_c, y_exp, delta)`.
pub(super) fn evaluate(
    data: &Data,
    rho_c: f64,
    y_exp: f64,
    delta: f64,
    window: Option<f64>,
    local: LocalFit,
    record: bool,
) -> Eval {
    let mut ev = Eval::default();
    let mut scaled: Vec<Scaled> = Vec::new();
    for c in &data.curves {
        let t = (c.rho - rho_c).abs();
        let mut v = ramp(t / RHO_C_FADE);
        if let Some(w) = window {
            v *= ramp((w - t) / (WINDOW_TAPER * w));
        }
        if v <= 0.0 {
            if record {
                ev.outside.extend(&c.index);
            }
            continue;
        }
        let lt = t.ln();
        let m = c.ln_sigma.len();
        let branch = usize::from(c.rho > rho_c);
        ev.in_play[branch] += v * m as f64;
        let (lo, hi) = (c.ln_sigma[0] - delta * lt, c.ln_sigma[m - 1] - delta * lt);
        let h = if m >= 2 {
            0.5 * (hi - lo) / (m - 1) as f64
        } else {
            0.0
        };
        scaled.push(Scaled {
            curve: c,
            lt,
            v,
            branch,
            lo,
            hi,
            h,
        });
    }
    let (mut sum, mut wsum) = (0.0, 0.0);
    for (ai, a) in scaled.iter().enumerate() {
        let c = a.curve;
        for i in 0..c.index.len() {
            let xi = c.ln_sigma[i] - delta * a.lt;
            let yi = c.ln_y[i] - y_exp * a.lt;
            let dyi2 = c.dy[i] * c.dy[i];
            let mut cover = 0.0;
            for (oi, o) in scaled.iter().enumerate() {
                if oi == ai || o.branch != a.branch || o.h <= 0.0 {
                    continue;
                }
                let e = ramp((xi - o.lo) / o.h) * ramp((o.hi - xi) / o.h);
                if e <= 0.0 {
                    continue;
                }
                let (val, var) = o.curve.at(xi + delta * o.lt, local);
                let yo = val - y_exp * o.lt;
                let w = e * a.v * o.v;
                sum += w * (yi - yo).powi(2) / (dyi2 + var);
                wsum += w;
                cover += e * o.v;
            }
            let cover = cover.min(1.0);
            ev.covered[a.branch] += a.v * cover;
            if record {
                if cover > 0.0 {
                    ev.used.push(c.index[i]);
                } else {
                    ev.lonely.push(c.index[i]);
                }
            }
        }
    }
    ev.s = if wsum > 0.0 { sum / wsum } else { 0.0 };
    ev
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

/// The `inv_eta` data of the usable points, with their relative errors
/// (gaps filled, notes pushed to `notes`).
pub(super) fn inv_eta_data(usable: &[Point], notes: &mut Vec<String>) -> Data {
    let vals: Vec<(f64, Option<f64>)> = usable
        .iter()
        .map(|p| (p.inv_eta.unwrap_or(1.0), p.inv_eta_err))
        .collect();
    let (errs, n) = relative_errors(&vals, "inv_eta");
    notes.extend(n);
    let items: Vec<(&Point, f64, f64)> = usable
        .iter()
        .zip(&errs)
        .map(|(p, e)| (p, p.inv_eta.unwrap_or(1.0), *e))
        .collect();
    build_data(&items)
}

/// The `1/xi` data: the `used` points (sorted table indices) that have a
/// positive `xi`; `None`, with a note, when fewer than [`MIN_XI_POINTS`] do.
pub(super) fn xi_data(usable: &[Point], used: &[usize], notes: &mut Vec<String>) -> Option<Data> {
    let xi_points: Vec<&Point> = usable
        .iter()
        .filter(|p| used.binary_search(&p.index).is_ok())
        .filter(|p| p.xi.is_some_and(|x| x > 0.0))
        .collect();
    if xi_points.len() >= MIN_XI_POINTS {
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
    }
}

#[cfg(test)]
mod tests {
    use super::super::synthetic::{self, Truth};
    use super::super::tests::data_of;
    use super::super::{PAPER_BETA, PAPER_DELTA, PAPER_RHO_C};
    use super::*;

    #[test]
    fn the_interpolants_are_exact_where_they_should_be_and_do_not_overshoot() {
        let x: Vec<f64> = vec![-2.0, -1.2, -0.5, 0.3, 1.0];
        let line: Vec<f64> = x.iter().map(|v| 1.0 + 0.7 * v).collect();
        let c = Curve {
            rho: 0.8,
            index: (0..5).collect(),
            ln_sigma: x.clone(),
            ln_y: line.clone(),
            dy: vec![0.03; 5],
            slope: pchip_slopes(&x, &line),
        };
        for u in [-2.0, -1.7, -0.5, 0.0, 0.99] {
            for local in [LocalFit::Linear, LocalFit::Cubic] {
                let (v, var) = c.at(u, local);
                assert!((v - (1.0 + 0.7 * u)).abs() < 1e-12, "{local:?} at {u}");
                assert!(var > 0.0 && var <= 0.03f64.powi(2) + 1e-15);
            }
        }
        // A step: monotone data give a monotone interpolant, within the data.
        let step = vec![0.0, 0.0, 0.1, 1.0, 1.0];
        let s = pchip_slopes(&x, &step);
        let c = Curve {
            ln_y: step,
            slope: s,
            ..c
        };
        let mut last = -1.0;
        for k in 0..=300 {
            let u = -2.0 + 3.0 * k as f64 / 300.0;
            let (v, _) = c.at(u, LocalFit::Cubic);
            assert!((-1e-12..=1.0 + 1e-12).contains(&v), "{u}: {v}");
            assert!(v >= last - 1e-12);
            last = v;
        }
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
        let at = |rc, b, d| evaluate(&data, rc, b, d, None, LocalFit::Cubic, false);
        let good = at(PAPER_RHO_C, PAPER_BETA, PAPER_DELTA);
        assert!(good.s < 0.1, "S at the truth = {}", good.s);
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
}
