//! What a force evaluation produces, and the reductions over particles that
//! every layer above shares.
//!
//! A neighbour structure's pair loop fills a [`Measurement`] (the pair sums)
//! and the force arrays; [`crate::System::measure`] completes it with the
//! particle norms and the strain rate. [`ForceField`] says what an
//! evaluation is asked to compute. The reductions run in [`LANES`] partial
//! sums combined in a fixed order, so they vectorise and give the same bits
//! with or without SIMD.

use crate::geometry::LeesEdwards;
use crate::potential::Potential;
use crate::scalar::Scalar;

/// Partial sums kept by the kernel's vectorised reductions over particles
/// (`sum |F|^2`, maxima) and of the contact count.
pub const LANES: usize = 8;

/// Particles per tile: the unit of work that may go to a thread, and of the
/// fixed-order combination of the pair sums (the forces are finished, and
/// their norms taken, tile by tile).
pub const TILE: usize = 512;

/// What a force evaluation computes, for
/// [`crate::Neighbours::accumulate_forces`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForceField<S> {
    /// The pair potential.
    pub potential: Potential,
    /// Its energy scale.
    pub eps: S,
    /// Whether the pair sums beyond `dU/dgamma` (energy, virial,
    /// `d2U/dgamma2`, contacts) are wanted; `dU/dgamma` always is.
    pub observables: bool,
    /// Whether the forces are wanted. `false` (with `observables` false)
    /// asks for `dU/dgamma` alone: a structure may skip the force arrays
    /// (the Verlet list does) or fill them as usual; their contents are then
    /// unspecified.
    pub forces: bool,
}

/// Sums over the pairs and particles of one force evaluation.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Measurement<S> {
    /// Total energy `U`.
    pub energy: S,
    /// `dU/dgamma = sum V'(r) r_x r_y / r` (affine shear derivative).
    pub du_dgamma: S,
    /// `d2U/dgamma2`, the stiffness of the strain mode.
    pub d2u_dgamma2: S,
    /// `sum_pairs (-V'(r)) r`; the pressure is this over `2 Lx Ly`.
    pub virial: S,
    /// Number of overlapping pairs.
    pub contacts: u32,
    /// `sum_i |F_i|^2`.
    pub sum_f2: S,
    /// `max_i |F_i|^2`.
    pub max_f2: S,
    /// `dgamma/dt` of this state in its ensemble: `D_gamma (Lx Ly sigma -
    /// dU/dgamma)` under stress control, the imposed rate under rate
    /// control. Filled by [`crate::System::measure`] (zero from a bare pair
    /// loop).
    pub gamma_dot: S,
    /// The largest non-affine particle speed `D max_i |F_i|`. Filled by
    /// [`crate::System::measure`].
    pub max_speed: S,
}

impl<S: Scalar> Measurement<S> {
    /// The interaction shear stress `p_xy = (1/A) dU/dgamma`.
    pub fn p_xy(&self, geom: &LeesEdwards<S>) -> S {
        self.du_dgamma / geom.area()
    }
    /// The virial pressure `(1/2A) sum (-V') r`.
    pub fn pressure(&self, geom: &LeesEdwards<S>) -> S {
        self.virial / (geom.area() + geom.area())
    }
}

/// `max_i max(|a_i|, |b_i|)` in [`LANES`] partial maxima (NaN is ignored,
/// as by [`Scalar::max`]).
#[inline(always)]
pub(crate) fn max_abs<S: Scalar>(a: &[S], b: &[S]) -> S {
    let mut max = [S::zero(); LANES];
    for (a, b) in a.chunks(LANES).zip(b.chunks(LANES)) {
        for l in 0..a.len().min(b.len()) {
            max[l] = max[l].max(a[l].abs()).max(b[l].abs());
        }
    }
    max.iter().fold(S::zero(), |m, &v| m.max(v))
}

/// `(sum_i |F_i|^2, max_i |F_i|^2)` in [`LANES`] partial sums and maxima,
/// made tile by tile ([`TILE`] particles, each tile's lanes from
/// zero) and combined tile after tile in order, then lane after lane: the
/// order a force loop that finishes its tiles on several threads also
/// keeps ([`LaneNorms`]), so the bits are the same on every path and with or
/// without SIMD.
#[inline(always)]
pub(crate) fn force_norms<S: Scalar>(fx: &[S], fy: &[S]) -> (S, S) {
    let mut total = LaneNorms::zero();
    for (a, b) in fx.chunks(TILE).zip(fy.chunks(TILE)) {
        total.add(&LaneNorms::of(a, b));
    }
    total.finish()
}

/// The lanes of `sum |F_i|^2` and `max |F_i|^2` over some particles (one
/// tile), to be combined in a fixed order ([`force_norms`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct LaneNorms<S> {
    sum: [S; LANES],
    max: [S; LANES],
}

impl<S: Scalar> LaneNorms<S> {
    #[inline(always)]
    pub(crate) fn zero() -> Self {
        LaneNorms {
            sum: [S::zero(); LANES],
            max: [S::zero(); LANES],
        }
    }

    /// The lanes of the particles `fx`, `fy`, from zero.
    #[inline(always)]
    pub(crate) fn of(fx: &[S], fy: &[S]) -> Self {
        let mut n = Self::zero();
        for (a, b) in fx.chunks(LANES).zip(fy.chunks(LANES)) {
            for l in 0..a.len().min(b.len()) {
                let f2 = a[l] * a[l] + b[l] * b[l];
                n.sum[l] += f2;
                n.max[l] = n.max[l].max(f2);
            }
        }
        n
    }

    /// Adds the next tile's lanes.
    #[inline(always)]
    pub(crate) fn add(&mut self, next: &Self) {
        for l in 0..LANES {
            self.sum[l] += next.sum[l];
            self.max[l] = self.max[l].max(next.max[l]);
        }
    }

    /// `(sum, max)`, the lanes combined in order.
    #[inline(always)]
    pub(crate) fn finish(&self) -> (S, S) {
        let (mut s, mut m) = (S::zero(), S::zero());
        for l in 0..LANES {
            s += self.sum[l];
            m = m.max(self.max[l]);
        }
        (s, m)
    }
}
