//! Synthetic sweep tables made from a known scaling function, for tests and
//! for trying the analysis without a sweep.

use super::bootstrap::gauss;
use super::types::{PAPER_BETA, PAPER_DELTA, PAPER_NU, PAPER_RHO_C};
use crate::table::Point;
use rand_core::SeedableRng;
use rand_pcg::Pcg64;

/// What the synthetic table is made of.
#[derive(Clone, Debug, PartialEq)]
pub struct Truth {
    /// Critical density.
    pub rho_c: f64,
    /// Viscosity exponent.
    pub beta: f64,
    /// Crossover exponent.
    pub delta: f64,
    /// Correlation-length exponent.
    pub nu: f64,
    /// Densities.
    pub rhos: Vec<f64>,
    /// Stresses (each density gets all of them).
    pub sigmas: Vec<f64>,
    /// Relative Gaussian noise of inv_eta (and its stated error).
    pub noise: f64,
    /// Relative Gaussian noise of xi.
    pub xi_noise: f64,
    /// Particles (every point).
    pub n: usize,
}

impl Default for Truth {
    /// The paper's exponents; 9 densities 0.80 ... 0.88 (five below
    /// rho_c, four above), 7 stresses 1e-5 ... 1e-2 (half decades), 3%
    /// noise on inv_eta, 5% on xi.
    fn default() -> Self {
        Truth {
            rho_c: PAPER_RHO_C,
            beta: PAPER_BETA,
            delta: PAPER_DELTA,
            nu: PAPER_NU,
            rhos: vec![
                0.800, 0.810, 0.820, 0.828, 0.834, 0.848, 0.855, 0.865, 0.880,
            ],
            sigmas: (0..7).map(|k| 1e-5 * 10f64.powf(0.5 * k as f64)).collect(),
            noise: 0.03,
            xi_noise: 0.05,
            n: 1024,
        }
    }
}

/// Crossover scale of the scaling functions.
const ZC: f64 = 0.03;

/// `f_-(z) = (1 + (z/zc)^2)^(a/2)` below rho_c (-> 1 at small z) and
/// `f_+(z) = (z/zc)^a / (1 + zc/z)` above (-> 0 at small z), both
/// `~ (z/zc)^a` at large z; `a = beta/Delta` (or `nu/Delta`).
pub fn master(z: f64, a: f64, below: bool) -> f64 {
    let u = z / ZC;
    if below {
        (1.0 + u * u).powf(0.5 * a)
    } else {
        u.powf(a) / (1.0 + 1.0 / u)
    }
}

/// The points: `inv_eta = 100 t^beta f(z) e^(noise g)`,
/// `1/xi = 0.5 t^nu h(z) e^(xi_noise g)` with `g` standard Gaussians from a
/// PCG seeded with `seed`; errors are the noise levels times the values.
pub fn points(truth: &Truth, seed: u64) -> Vec<Point> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut out = Vec::new();
    for &rho in &truth.rhos {
        let t = (rho - truth.rho_c).abs();
        let below = rho < truth.rho_c;
        for &sigma in &truth.sigmas {
            let z = sigma / t.powf(truth.delta);
            let inv_eta = 100.0
                * t.powf(truth.beta)
                * master(z, truth.beta / truth.delta, below)
                * (truth.noise * gauss(&mut rng)).exp();
            let inv_xi = 0.5
                * t.powf(truth.nu)
                * master(z, truth.nu / truth.delta, below)
                * (truth.xi_noise * gauss(&mut rng)).exp();
            let xi = 1.0 / inv_xi;
            out.push(Point {
                index: out.len(),
                dir: None,
                n: truth.n,
                rho,
                sigma,
                inv_eta: Some(inv_eta),
                inv_eta_err: Some(truth.noise * inv_eta),
                xi: Some(xi),
                xi_err: Some(truth.xi_noise * xi),
                jammed: false,
                stationary: Some(true),
                error_converged: Some(true),
                area: None,
            });
        }
    }
    out
}

/// The points as a sweep table (the columns `table::read_table` reads;
/// `lx = ly = sqrt(area)` where the area is known).
pub fn to_csv(points: &[Point]) -> String {
    let opt = |v: Option<f64>| v.map(|x| format!("{x:e}")).unwrap_or_default();
    let mut w = crate::io::table::csv_writer(Vec::new());
    let header = "index,id,dir,n,rho,sigma,inv_eta,inv_eta_err,xi,xi_err,jammed,stationary,lx,ly";
    w.write_record(header.split(','))
        .expect("writing to memory");
    for p in points {
        let l = p.area.map(f64::sqrt);
        let row = [
            p.index.to_string(),
            format!("p{}", p.index),
            p.dir
                .as_ref()
                .map(|d| d.display().to_string())
                .unwrap_or_default(),
            p.n.to_string(),
            format!("{:e}", p.rho),
            format!("{:e}", p.sigma),
            opt(p.inv_eta),
            opt(p.inv_eta_err),
            opt(p.xi),
            opt(p.xi_err),
            p.jammed.to_string(),
            p.stationary.map(|b| b.to_string()).unwrap_or_default(),
            opt(l),
            opt(l),
        ];
        w.write_record(&row).expect("writing to memory");
    }
    String::from_utf8(w.into_inner().expect("writing to memory")).expect("UTF-8 cells")
}
