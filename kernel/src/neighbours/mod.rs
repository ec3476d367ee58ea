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
//!
//! A force loop's inputs and outputs travel in three small bundles:
//! [`Configuration`] (the box, the strain and the particles, borrowed),
//! [`Forces`] (the two force arrays it writes) and [`Finishing`] (the work
//! on each tile of complete forces, with the two arrays it uses).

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

/// A configuration as a force loop reads it: the box, the strain the
/// separations are taken at, and the particles, all borrowed. It is `Copy`:
/// pass it by value, and cut or replace a field with struct update syntax
/// (`Configuration { x: &at.x[..n], ..at }`).
#[derive(Clone, Copy, Debug)]
pub struct Configuration<'a, S> {
    /// The box: its sides `Lx`, `Ly` (the strain it holds is not read; the
    /// separations are taken at `gamma`).
    pub geom: &'a LeesEdwards<S>,
    /// The strain of the minimum image, `(rx, ry) = r_i - r_j` with the
    /// images shifted by `gamma Ly`: the box's own, or a stage's (a
    /// predicted strain, a perturbed one).
    pub gamma: S,
    /// Reduced x coordinates, one per particle (any real values: positions
    /// of a predictor stage may sit a little outside `[0, Lx)`).
    pub x: &'a [S],
    /// Reduced y coordinates, as `x`.
    pub y: &'a [S],
    /// Radii, one per particle (a pair's contact distance is
    /// `radius[i] + radius[j]`).
    pub radius: &'a [S],
}

/// The two force arrays a force loop writes: the lab-frame components
/// `F_x`, `F_y`, one entry per particle (per pair for
/// [`VerletList::pair_forces`]). Whether the loop adds to them or
/// overwrites them is the method's to say.
#[derive(Debug)]
pub struct Forces<'a, S> {
    /// `F_x`, lab frame.
    pub fx: &'a mut [S],
    /// `F_y`, lab frame.
    pub fy: &'a mut [S],
}

impl<S> Forces<'_, S> {
    /// The same arrays, borrowed again for a call that takes them by value.
    #[inline(always)]
    pub fn reborrow(&mut self) -> Forces<'_, S> {
        Forces {
            fx: &mut *self.fx,
            fy: &mut *self.fy,
        }
    }

    /// Entries both arrays have (the shorter length).
    #[inline(always)]
    pub fn len(&self) -> usize {
        self.fx.len().min(self.fy.len())
    }

    /// True if either array is empty.
    #[inline(always)]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// What to do with each tile of complete forces: a [`Finish`] and the
/// caller's two arrays it works on alongside the forces (tile `t` gets
/// their stretch `t * TILE ..`; empty arrays give empty stretches).
#[derive(Debug)]
pub struct Finishing<'a, S, F> {
    /// The work on each tile.
    pub finish: &'a F,
    /// The first array of the caller's (for the first stage, the predicted
    /// x coordinates; for the second, the first stage's x slopes).
    pub a: &'a mut [S],
    /// The second array, as `a` (the y counterparts).
    pub b: &'a mut [S],
}

impl<S> Finishing<'static, S, NoFinish> {
    /// No work after the forces, and no arrays: a plain evaluation.
    #[inline(always)]
    pub fn none() -> Self {
        Finishing {
            finish: &NoFinish,
            a: &mut [],
            b: &mut [],
        }
    }
}

impl<S, F> Finishing<'_, S, F> {
    /// The same work and arrays, borrowed again for a call that takes them
    /// by value.
    #[inline(always)]
    pub fn reborrow(&mut self) -> Finishing<'_, S, F> {
        Finishing {
            finish: self.finish,
            a: &mut *self.a,
            b: &mut *self.b,
        }
    }
}

/// Runs `then.finish` on the particles of `forces` tile after tile and
/// combines the parts in order: what a structure that makes every force
/// before any is complete (a scatter) does after its loop, and the order
/// every other structure must reproduce.
#[inline(always)]
pub fn finish_tiles<S: Scalar, F: Finish<S>>(
    forces: Forces<'_, S>,
    then: Finishing<'_, S, F>,
) -> F::Part {
    let Forces { fx, fy } = forces;
    let Finishing { finish, a, b } = then;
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
    /// adds every pair's force to `forces` (zeroed by the caller) and
    /// returns the pair sums of [`Measurement`] (all but the particle norms
    /// and the strain rate; only `du_dgamma` unless `field.observables`).
    /// The pairs are those [`Self::for_each_pair`] offers for `at`'s box,
    /// strain and positions, with the contact distance
    /// `radius[i] + radius[j]`.
    ///
    /// The default returns `None`, and the caller then loops over
    /// [`Self::for_each_pair`]. [`VerletList`] has a vectorised loop whose
    /// results agree with that path to rounding.
    #[inline(always)]
    fn accumulate_forces(
        &mut self,
        _at: Configuration<'_, S>,
        _field: &ForceField<S>,
        _forces: Forces<'_, S>,
    ) -> Option<Measurement<S>> {
        None
    }

    /// [`Self::accumulate_forces`] into `forces` (which it overwrites: they
    /// need not be zeroed), then `then` on every particle's force (see
    /// [`Finish`]); `None` (and nothing finished, the forces unspecified)
    /// where there is no fast path. The default zeroes the forces, runs the
    /// loop and finishes after it, in tile order ([`finish_tiles`]); a
    /// structure that completes the forces tile by tile may zero, make and
    /// finish each tile in one go, with the same bits.
    #[inline(always)]
    fn accumulate_then<F: Finish<S>>(
        &mut self,
        at: Configuration<'_, S>,
        field: &ForceField<S>,
        mut forces: Forces<'_, S>,
        then: Finishing<'_, S, F>,
    ) -> Option<(Measurement<S>, F::Part)> {
        crate::scalar::zero(forces.fx);
        crate::scalar::zero(forces.fy);
        let m = self.accumulate_forces(at, field, forces.reborrow())?;
        Some((m, finish_tiles(forces, then)))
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
