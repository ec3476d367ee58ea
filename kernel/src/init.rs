//! Initial configurations from a caller-supplied random generator.
//!
//! The kernel never owns randomness: the host passes a seeded generator
//! (`rand_pcg::Pcg64`) and records the seed, so the same seed gives the same
//! start on every machine for a given scalar type.

use crate::geometry::LeesEdwards;
use crate::potential::Species;
use crate::scalar::Scalar;
use rand_core::Rng;

/// A uniform number in `[0, 1)` with 53 random bits.
#[inline]
pub fn uniform01<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Fills `x`, `y` with independent uniform reduced coordinates in the box
/// (x first, then y, particle by particle).
pub fn random_positions<S: Scalar, R: Rng + ?Sized>(
    rng: &mut R,
    geom: &LeesEdwards<S>,
    x: &mut [S],
    y: &mut [S],
) {
    let (lx, ly) = (geom.lx().to_f64(), geom.ly().to_f64());
    for (xi, yi) in x.iter_mut().zip(y.iter_mut()) {
        *xi = geom.wrap_x(S::from_f64(uniform01(rng) * lx));
        *yi = geom.wrap_y(S::from_f64(uniform01(rng) * ly));
    }
}

/// Fills `radius` with the paper's 50:50 mixture (first half small).
pub fn bidisperse_radii<S: Scalar>(radius: &mut [S]) {
    let n = radius.len();
    for (i, r) in radius.iter_mut().enumerate() {
        *r = S::from_f64(Species::bidisperse(i, n).radius());
    }
}

/// `sum_i pi r_i^2` of the paper's mixture of `n` disks.
pub fn bidisperse_disk_area(n: usize) -> f64 {
    (0..n)
        .map(|i| {
            let r = Species::bidisperse(i, n).radius();
            core::f64::consts::PI * r * r
        })
        .sum()
}
