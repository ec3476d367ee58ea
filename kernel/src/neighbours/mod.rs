//! Finding the interacting pairs: the [`Neighbours`] trait that the state
//! and the integrators are generic over, and its three structures: brute
//! force (the reference), a fixed-capacity cell list for sheared boxes
//! ([`CellList`]) and a skin list over caller-owned storage with a
//! vectorised force loop ([`VerletList`]).
//!
//! A structure is asked for one thing, [`Neighbours::rebuild`], before each
//! force evaluation: it sees the positions, the radii and the cut-off, and
//! decides itself whether it has to do any work (a Verlet list rebuilds only
//! when a pair outside it could have come into range).

mod cells;
mod rows;
mod verlet;

pub use cells::CellList;
pub(crate) use cells::{cell_index, cells_along, Stencil};
pub use rows::{two_pass, two_pass_then, RowList, Rows, TileSums, ROW};
pub use verlet::VerletList;

use crate::error::CapacityError;
use crate::forces::{ForceField, Measurement, TILE};
use crate::geometry::LeesEdwards;
use crate::scalar::Scalar;

/// Work on each particle as soon as its force is complete, done by the
/// force loop that made it ([`Neighbours::accumulate_then`]): the
/// integrator's per-particle update and the norms over particles, fused
/// into the force evaluation. A structure that makes the forces tile by tile
/// on several threads runs this there too, on the tile just made, while it
/// is in cache.
///
/// The particles come in tiles of [`TILE`] (tile `t` is `t * TILE ..`,
/// the last one shorter), each with its stretch of two more arrays of the
/// caller's (`a`, `b`; empty stretches where the caller passed empty
/// arrays). The tiles' partial results are combined in tile order starting
/// from [`Finish::empty`], so every structure, serial or threaded, gives the
/// same bits ([`finish_tiles`] is the serial order).
pub trait Finish<S: Scalar>: Sync {
    /// A tile's partial result (sums, maxima).
    type Part: Copy + Send;
    /// The start of the combination.
    fn empty(&self) -> Self::Part;
    /// The work on the particles `first .. first + fx.len()`, whose forces
    /// (lab frame, complete) are `fx`, `fy`.
    fn tile(
        &self,
        first: usize,
        fx: &mut [S],
        fy: &mut [S],
        a: &mut [S],
        b: &mut [S],
    ) -> Self::Part;
    /// Adds the next tile's part to `total`.
    fn combine(&self, total: &mut Self::Part, next: &Self::Part);
}

/// No work after the forces: a plain evaluation.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoFinish;

impl<S: Scalar> Finish<S> for NoFinish {
    type Part = ();
    #[inline(always)]
    fn empty(&self) {}
    #[inline(always)]
    fn tile(&self, _: usize, _: &mut [S], _: &mut [S], _: &mut [S], _: &mut [S]) {}
    #[inline(always)]
    fn combine(&self, _: &mut (), _: &()) {}
}

/// Tile `t` of `v` ([`TILE`] entries from `t * TILE`, fewer at the end,
/// none past it).
#[inline(always)]
pub fn tile_of<T>(v: &mut [T], t: usize) -> &mut [T] {
    let len = v.len();
    let a = t.saturating_mul(TILE).min(len);
    let b = a.saturating_add(TILE).min(len);
    &mut v[a..b]
}

/// Runs `finish` on the particles of `fx`, `fy` tile after tile and
/// combines the parts in order: what a structure that makes every force
/// before any is complete (a scatter) does after its loop, and the order
/// every other structure must reproduce.
#[inline(always)]
pub fn finish_tiles<S: Scalar, F: Finish<S>>(
    finish: &F,
    fx: &mut [S],
    fy: &mut [S],
    a: &mut [S],
    b: &mut [S],
) -> F::Part {
    let n = fx.len().min(fy.len());
    let mut total = finish.empty();
    for t in 0..n.div_ceil(TILE) {
        let part = finish.tile(
            t * TILE,
            tile_of(&mut fx[..n], t),
            tile_of(&mut fy[..n], t),
            tile_of(a, t),
            tile_of(b, t),
        );
        finish.combine(&mut total, &part);
    }
    total
}

/// A source of interacting pairs for a configuration.
pub trait Neighbours<S: Scalar> {
    /// Prepares for the positions `x`, `y` (reduced, any real values; they are
    /// wrapped into the box for binning), the radii `radius` and the cut-off
    /// `cutoff` (at least the largest contact distance). A structure that is
    /// still good for these positions may do nothing.
    ///
    /// Afterwards [`Self::for_each_pair`] offers at least every pair closer
    /// than its contact distance `radius[i] + radius[j]` (the pairs that
    /// interact), not necessarily every pair within `cutoff`: a
    /// [`VerletList`] keeps each pair within its own contact distance plus
    /// the skin.
    ///
    /// # Errors
    /// A capacity error if the structure cannot hold the configuration; it
    /// then offers no pairs until a rebuild succeeds.
    fn rebuild(
        &mut self,
        geom: &LeesEdwards<S>,
        x: &[S],
        y: &[S],
        radius: &[S],
        cutoff: S,
    ) -> Result<(), CapacityError>;

    /// Calls `f(i, j, rx, ry, r2)` exactly once for every unordered pair
    /// `i < j` the structure holds whose minimum-image separation at strain
    /// `gamma`, `(rx, ry) = r_i - r_j`, is shorter than `cutoff` (`r2 = rx^2 +
    /// ry^2 < cutoff^2`); see [`Self::rebuild`] for which pairs it holds.
    ///
    /// `x`, `y` must be the positions of the last [`Self::rebuild`], or moved
    /// from them by much less than the cell size (the stiffness estimate
    /// perturbs them by about 1e-7).
    fn for_each_pair<F: FnMut(usize, usize, S, S, S)>(
        &self,
        geom: &LeesEdwards<S>,
        gamma: S,
        x: &[S],
        y: &[S],
        cutoff: S,
        f: F,
    );

    /// A fast path for a whole force evaluation, if the structure has one:
    /// adds every pair's force to `fx`, `fy` (lab frame, zeroed by the
    /// caller) and returns the pair sums of [`Measurement`] (all but the
    /// particle norms and the strain rate; only `du_dgamma` unless
    /// `field.observables`). The pairs are those [`Self::for_each_pair`]
    /// offers, with the contact distance `radius[i] + radius[j]`.
    ///
    /// The default returns `None`, and the caller then loops over
    /// [`Self::for_each_pair`]. [`VerletList`] has a vectorised loop whose
    /// results agree with that path to rounding.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn accumulate_forces(
        &mut self,
        _geom: &LeesEdwards<S>,
        _gamma: S,
        _field: &ForceField<S>,
        _x: &[S],
        _y: &[S],
        _radius: &[S],
        _fx: &mut [S],
        _fy: &mut [S],
    ) -> Option<Measurement<S>> {
        None
    }

    /// [`Self::accumulate_forces`] into `fx`, `fy` (which it overwrites:
    /// they need not be zeroed), then `finish` on every particle's force,
    /// with the caller's arrays `a`, `b` (see [`Finish`]); `None` (and
    /// nothing finished, the forces unspecified) where there is no fast
    /// path. The default zeroes the forces, runs the loop and finishes
    /// after it, in tile order ([`finish_tiles`]); a structure that
    /// completes the forces tile by tile may zero, make and finish each
    /// tile in one go, with the same bits.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn accumulate_then<F: Finish<S>>(
        &mut self,
        geom: &LeesEdwards<S>,
        gamma: S,
        field: &ForceField<S>,
        x: &[S],
        y: &[S],
        radius: &[S],
        fx: &mut [S],
        fy: &mut [S],
        a: &mut [S],
        b: &mut [S],
        finish: &F,
    ) -> Option<(Measurement<S>, F::Part)> {
        crate::scalar::zero(fx);
        crate::scalar::zero(fy);
        let m = self.accumulate_forces(geom, gamma, field, x, y, radius, fx, fy)?;
        Some((m, finish_tiles(finish, fx, fy, a, b)))
    }
}

/// All pairs, `O(N^2)`: the reference the cell list is tested against, and
/// the right choice for a handful of particles.
#[derive(Clone, Copy, Debug, Default)]
pub struct BruteForce;

impl<S: Scalar> Neighbours<S> for BruteForce {
    fn rebuild(
        &mut self,
        _geom: &LeesEdwards<S>,
        _x: &[S],
        _y: &[S],
        _radius: &[S],
        _cutoff: S,
    ) -> Result<(), CapacityError> {
        Ok(())
    }

    fn for_each_pair<F: FnMut(usize, usize, S, S, S)>(
        &self,
        geom: &LeesEdwards<S>,
        gamma: S,
        x: &[S],
        y: &[S],
        cutoff: S,
        mut f: F,
    ) {
        let rc2 = cutoff * cutoff;
        let n = x.len().min(y.len());
        for i in 0..n {
            for j in (i + 1)..n {
                let (rx, ry) = geom.separation_at(gamma, x[i], y[i], x[j], y[j]);
                let r2 = rx * rx + ry * ry;
                if r2 < rc2 {
                    f(i, j, rx, ry, r2);
                }
            }
        }
    }
}
