//! Species and the soft-disk pair potential `V(r) = (eps/alpha)(1 - r/d)^alpha`.
//!
//! `d = r_i + r_j` is the sum of the radii; `V = 0` beyond contact. The
//! harmonic case (alpha = 2, the paper's) needs no power function at all; the
//! Hertzian case (alpha = 5/2) needs one square root per contact. Neither path
//! calls `powf`, and the choice is a match outside the per-pair arithmetic that
//! the optimiser hoists, so the harmonic path does not pay for the Hertzian one.

use crate::scalar::Scalar;

/// The two disk species of the paper: half small (diameter 1), half big (1.4).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Species {
    /// Diameter 1 (the unit of length).
    Small,
    /// Diameter 1.4.
    Big,
}

impl Species {
    /// The radius in units of the small diameter.
    pub fn radius(self) -> f64 {
        match self {
            Species::Small => 0.5,
            Species::Big => 0.7,
        }
    }
    /// The species of particle `i` of `n` in the paper's bidisperse mixture:
    /// the first `n / 2` are small, the rest big.
    pub fn bidisperse(i: usize, n: usize) -> Species {
        if i < n / 2 {
            Species::Small
        } else {
            Species::Big
        }
    }
}

/// The exponent alpha of the pair potential.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Potential {
    /// alpha = 2, harmonic springs (the paper's model). The default.
    #[default]
    Harmonic,
    /// alpha = 5/2, Hertzian contacts.
    Hertzian,
}

impl Potential {
    /// The exponent as a number.
    pub fn alpha(self) -> f64 {
        match self {
            Potential::Harmonic => 2.0,
            Potential::Hertzian => 2.5,
        }
    }
    /// The potential for an exponent, if it is one of the supported two.
    pub fn from_alpha(alpha: f64) -> Option<Self> {
        if alpha == 2.0 {
            Some(Potential::Harmonic)
        } else if alpha == 2.5 {
            Some(Potential::Hertzian)
        } else {
            None
        }
    }
}

/// What one overlapping pair contributes: `V`, `-V'(r)` (the repulsive force
/// magnitude, non-negative) and `V''(r)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairTerms<S> {
    /// Pair energy `V(r)`.
    pub energy: S,
    /// Repulsive force magnitude `-V'(r) >= 0`.
    pub force: S,
    /// Curvature `V''(r)`.
    pub curvature: S,
}

/// The pair terms at distance `r` for contact distance `d` (`r < d` assumed;
/// the caller checks), with `inv_d = 1/d` and energy scale `eps`.
#[inline(always)]
pub fn pair_terms<S: Scalar>(potential: Potential, eps: S, r: S, inv_d: S) -> PairTerms<S> {
    let delta = S::one() - r * inv_d;
    match potential {
        Potential::Harmonic => overlap_terms::<S, false>(eps, delta, inv_d),
        Potential::Hertzian => overlap_terms::<S, true>(eps, delta, inv_d),
    }
}

/// The pair terms for the relative overlap `delta = 1 - r/d >= 0`: the one
/// definition of the pair formulas, which both the simple loop
/// ([`pair_terms`]) and the Verlet list's vectorised loop call. `HERTZ`
/// picks alpha = 5/2 at compile time (alpha = 2 otherwise), so the loops
/// carry no branch on the potential.
#[inline(always)]
pub(crate) fn overlap_terms<S: Scalar, const HERTZ: bool>(
    eps: S,
    delta: S,
    inv_d: S,
) -> PairTerms<S> {
    let e_over_d = eps * inv_d;
    if HERTZ {
        let root = delta.sqrt();
        PairTerms {
            energy: eps * S::from_f64(0.4) * delta * delta * root,
            force: e_over_d * delta * root,
            curvature: S::from_f64(1.5) * e_over_d * inv_d * root,
        }
    } else {
        PairTerms {
            energy: eps * S::half() * delta * delta,
            force: e_over_d * delta,
            curvature: e_over_d * inv_d,
        }
    }
}
