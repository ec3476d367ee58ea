//! The force loop in two passes that share no writes, so that it can be
//! split over threads with results that do not depend on the split: a pass
//! over the half list's pairs that stores each pair's force, and a pass over
//! the particles, in rows of [`ROW`], that adds each particle's pair forces
//! in a vector lane. No scatter, no conflicts between particles.
//!
//! ## Layout
//!
//! Particles `8 s .. 8 s + 8` form row `s`. A row holds `K_s` slots per
//! particle, `K_s` the most partners any of its particles has: slot `k` of
//! lane `l` names the `k`-th pair of particle `8 s + l` (with a flag when
//! the particle is the pair's second, whose force is the negative), stored
//! slot-major (`[k][l]`), so one slot of a row is one vector of pair
//! numbers. A particle with fewer partners is padded with an extra pair
//! whose force is zero. The rows are made from a [`VerletList`]
//! ([`Rows::build_from`]); each particle's pairs are in increasing order of
//! its partner's index.
//!
//! This is the 2D answer to the cluster-pair layout of 3D MD codes: with
//! 2.7 pairs per particle (half list), clusters of 4 whose pairs are
//! computed 4 x 4 would compute mostly empty pairs, and a full list in rows
//! computes every pair twice; here each pair is computed once, and the rows
//! only gather ([`Rows::pair_efficiency`]: pair forces gathered over slots).
//!
//! ## Why the bits do not depend on the threads or the list
//!
//! A pair's force is a function of the pair alone. Lane `l` adds its
//! particle's pair forces in slot order, which is partner index order; a
//! pair that does not touch gives `+-0`, which changes no sum (a sum that
//! starts at `+0` and adds only zeros and non-zero terms is never `-0`). So
//! each particle's force depends only on its interacting partners: not on
//! when the list was built, nor on the padding, nor on the vector width, nor
//! on which thread ran it. The pair sums (energy, `dU/dgamma`, ...) are made
//! in tiles of [`TILE`] particles (the pairs whose first particle is in the
//! tile, in list order), then tile after tile in order ([`TileSums::add`]):
//! tiles may run on any threads in any order and be combined afterwards.

pub use super::verlet::TileSums;
use super::{tile_of, Configuration, Finish, Finishing, Forces, Neighbours, VerletList};
use crate::error::CapacityError;
use crate::forces::{ForceField, Measurement, TILE};
use crate::geometry::LeesEdwards;
use crate::scalar::{zero, Scalar};

/// Particles per row (one vector lane each).
pub const ROW: usize = 8;

const ROWS_PER_TILE: usize = TILE / ROW;

/// The flag of a slot whose particle is its pair's second.
const SECOND: u32 = 1 << 31;

/// The rows over caller-owned storage: `R` holds scalars (two per pair,
/// the pair forces of the last pass, plus two), `U` holds `u32`s (one count
/// per particle, one start per row, one pair number per slot).
#[derive(Clone, Debug)]
pub struct Rows<S, R, U> {
    reals: R,
    ints: U,
    n: usize,
    nrows: usize,
    slots: usize,
    pairs: usize,
    off_slots: usize,
    valid: bool,
    built_from: u64,
    _s: core::marker::PhantomData<S>,
}

impl<S: Scalar, R: AsRef<[S]> + AsMut<[S]>, U: AsRef<[u32]> + AsMut<[u32]>> Rows<S, R, U> {
    /// Empty rows over the storage `reals` (see [`Self::reals_needed`]) and
    /// `ints` ([`Self::ints_needed`]).
    pub fn new(reals: R, ints: U) -> Self {
        Rows {
            reals,
            ints,
            n: 0,
            nrows: 0,
            slots: 0,
            pairs: 0,
            off_slots: 0,
            valid: false,
            built_from: u64::MAX,
            _s: core::marker::PhantomData,
        }
    }

    /// Scalars of storage for `n` particles with `pairs_per_particle`
    /// pairs each (as the list's [`VerletList::reals_needed`]).
    pub fn reals_needed(n: usize, pairs_per_particle: f64) -> usize {
        let pairs = libm::ceil(n as f64 * pairs_per_particle.max(0.0));
        if pairs < (usize::MAX / 8) as f64 {
            2 * (pairs as usize + 1)
        } else {
            usize::MAX / 4
        }
    }

    /// `u32`s of storage for `n` particles with up to `slots_per_particle`
    /// slots each (a sheared state at rho = 0.84 with skin 0.3 pads its 5.4
    /// pairs per particle to about 6.4; a random start needs more).
    pub fn ints_needed(n: usize, slots_per_particle: f64) -> usize {
        let slots = libm::ceil(n as f64 * slots_per_particle.max(0.0));
        let slots = if slots < (usize::MAX / 8) as f64 {
            slots as usize + ROW
        } else {
            usize::MAX / 8
        };
        slots.saturating_add(n).saturating_add(n / ROW + 2)
    }

    /// Particles of the last build.
    pub fn len(&self) -> usize {
        self.n
    }
    /// True when no rows are built.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }
    /// Slots of all rows (pair forces gathered per evaluation, padding
    /// included).
    pub fn slots(&self) -> usize {
        self.slots
    }
    /// Useful gathers over slots: `2 pairs / slots` (each pair is gathered
    /// by both its particles; the rest is padding). Each pair's force is
    /// computed once.
    pub fn pair_efficiency(&self) -> f64 {
        if self.slots == 0 {
            1.0
        } else {
            (2 * self.pairs) as f64 / self.slots as f64
        }
    }
    /// Tiles of [`TILE`] particles (the last may be shorter).
    pub fn tiles(&self) -> usize {
        self.n.div_ceil(TILE)
    }
    /// Bytes of storage held.
    pub fn storage_bytes(&self) -> usize {
        core::mem::size_of_val(self.reals.as_ref()) + core::mem::size_of_val(self.ints.as_ref())
    }
    /// The storage, to look at (the rows keep using it).
    pub fn storage(&self) -> (&R, &U) {
        (&self.reals, &self.ints)
    }
    /// The storage, handed back (for example to grow it).
    pub fn into_storage(self) -> (R, U) {
        (self.reals, self.ints)
    }
    /// True if these rows were made from `list` as it is now.
    pub fn is_from<R2: AsRef<[S]> + AsMut<[S]>, U2: AsRef<[u32]> + AsMut<[u32]>>(
        &self,
        list: &VerletList<S, R2, U2>,
    ) -> bool {
        self.valid
            && list.is_built()
            && self.built_from == list.builds()
            && self.n == list.particles()
    }
    /// Forces a rebuild (nothing is offered until [`Self::build_from`]).
    pub fn invalidate(&mut self) {
        self.valid = false;
    }

    /// Makes the rows from `list`'s pairs (each pair in both particles'
    /// rows, partners in increasing order).
    ///
    /// # Errors
    /// [`CapacityError::TooManyPairs`] (naming the slot capacity) if the
    /// storage cannot hold the slots or the pair forces,
    /// [`CapacityError::TooManyParticles`] if it cannot hold the counts;
    /// the rows then offer nothing.
    pub fn build_from<R2: AsRef<[S]> + AsMut<[S]>, U2: AsRef<[u32]> + AsMut<[u32]>>(
        &mut self,
        list: &VerletList<S, R2, U2>,
    ) -> Result<(), CapacityError> {
        self.valid = false;
        let n = list.particles();
        let nrows = n.div_ceil(ROW);
        let (pi, pj) = list.pair_indices();
        let npairs = pi.len();
        if self.reals.as_ref().len() < 2 * (npairs + 1) || npairs >= SECOND as usize {
            return Err(CapacityError::TooManyPairs {
                capacity: (self.reals.as_ref().len() / 2).saturating_sub(1),
            });
        }
        let ints = self.ints.as_mut();
        if ints.len() < n + nrows + 1 {
            return Err(CapacityError::TooManyParticles {
                n,
                capacity: ints.len().saturating_sub(1) * ROW / (ROW + 1),
            });
        }
        let (count, rest) = ints.split_at_mut(n);
        let (starts, idx) = rest.split_at_mut(nrows + 1);
        for c in count.iter_mut() {
            *c = 0;
        }
        for (&i, &j) in pi.iter().zip(pj) {
            count[i as usize] += 1;
            count[j as usize] += 1;
        }
        // Row starts, in slots of one lane (a row of K has K * ROW slots).
        let mut total = 0usize;
        for s in 0..nrows {
            starts[s] = total as u32;
            let lanes = &count[s * ROW..((s + 1) * ROW).min(n)];
            total += lanes.iter().copied().max().unwrap_or(0) as usize;
        }
        let slots = total.saturating_mul(ROW);
        if slots > idx.len() || total > u32::MAX as usize {
            return Err(CapacityError::TooManyPairs {
                capacity: idx.len() / 2,
            });
        }
        starts[nrows] = total as u32;
        let idx = &mut idx[..slots];
        // Padding: the extra pair `npairs`, whose force is kept zero.
        for v in idx.iter_mut() {
            *v = npairs as u32;
        }
        // Fill in list order: a particle's lower partners come first (the
        // list is sorted by its first index), then its own pairs, sorted.
        for c in count.iter_mut() {
            *c = 0;
        }
        for (p, (&i, &j)) in pi.iter().zip(pj).enumerate() {
            for (a, tag) in [(i as usize, p as u32), (j as usize, p as u32 | SECOND)] {
                let (s, l) = (a / ROW, a % ROW);
                let k = starts[s] as usize + count[a] as usize;
                idx[k * ROW + l] = tag;
                count[a] += 1;
            }
        }
        self.n = n;
        self.nrows = nrows;
        self.slots = slots;
        self.pairs = npairs;
        self.off_slots = n + nrows + 1;
        self.built_from = list.builds();
        self.valid = true;
        Ok(())
    }

    /// The pair-force buffers (x, then y; `pairs + 1` each, the last the
    /// padding's zero), for [`VerletList::pair_forces`] to fill.
    pub fn pair_force_buffers(&mut self) -> (&mut [S], &mut [S]) {
        let m = self.pairs + 1;
        let (a, b) = self.reals.as_mut()[..2 * m].split_at_mut(m);
        a[m - 1] = S::zero();
        b[m - 1] = S::zero();
        (&mut a[..m - 1], &mut b[..m - 1])
    }

    /// True if the rows are built and their storage holds what they need
    /// (constant time; the gathers check their own tile's rows and pair
    /// numbers, see [`Self::gather_tile`]).
    #[inline(always)]
    pub fn ready(&self) -> bool {
        self.valid
            && self.n > 0
            && self.reals.as_ref().len() >= 2 * (self.pairs + 1)
            && self.ints.as_ref().len() >= self.off_slots + self.slots
    }

    /// True if the two passes may run on `list` and these rows for `at`
    /// into `forces`: the rows made from `list` as it is, the list's pass
    /// ready for `at` ([`VerletList::pass_ready`]), the radii and the force
    /// arrays long enough, the rows' storage whole ([`Self::ready`]). What
    /// [`two_pass`] and a caller that splits the tiles over threads check
    /// first.
    #[inline(always)]
    pub fn can_run<R2: AsRef<[S]> + AsMut<[S]>, U2: AsRef<[u32]> + AsMut<[u32]>>(
        &self,
        list: &VerletList<S, R2, U2>,
        at: Configuration<'_, S>,
        forces: &Forces<'_, S>,
    ) -> bool {
        let n = list.particles();
        self.is_from(list)
            && list.pass_ready(at)
            && at.radius.len() >= n
            && forces.len() >= n
            && self.ready()
    }

    /// The gather pass of tile `t`: each of its particles' pair forces
    /// (from the last [`VerletList::pair_forces`] into
    /// [`Self::pair_force_buffers`]) added to `fx`, `fy` (the tile's
    /// particles, `t * TILE ..`). Does nothing unless [`Self::ready`]; a
    /// tile whose pair numbers are out of range (storage that changed under
    /// the rows) reads them clamped to the padding.
    ///
    /// The storage is read once (one `as_ref` each), checked, and only the
    /// checked slices are read after that ([`Checked`]): a storage type
    /// whose `as_ref` answers differently from one call to the next (safe
    /// code may) cannot make the unchecked loads read out of bounds.
    #[inline(always)]
    pub fn gather_tile(&self, t: usize, fx: &mut [S], fy: &mut [S]) {
        let (reals, ints) = (self.reals.as_ref(), self.ints.as_ref());
        let m = self.pairs + 1;
        let whole = self.valid
            && self.n > 0
            && reals.len() >= 2 * m
            && ints.len() >= self.off_slots + self.slots;
        if !whole {
            return;
        }
        let starts = &ints[self.n..self.n + self.nrows + 1];
        let idx = &ints[self.off_slots..self.off_slots + self.slots];
        let (pfx, pfy) = reals[..2 * m].split_at(m);
        let first = (t * ROWS_PER_TILE).min(self.nrows);
        let last = ((t + 1) * ROWS_PER_TILE).min(self.nrows);
        // The tile's rows in order and inside the slots (what the rows
        // wrote, unless the storage changed under them), then one
        // vectorised pass over their pair numbers: the loads below rely on
        // both.
        let tile_starts = &starts[first..=last];
        let ordered = tile_starts.windows(2).all(|w| w[0] <= w[1])
            && (tile_starts[tile_starts.len() - 1] as usize) * ROW <= idx.len();
        if !ordered {
            return;
        }
        let span = &idx[starts[first] as usize * ROW..starts[last] as usize * ROW];
        let largest = span.iter().fold(0u32, |m, &i| m.max(i & !SECOND));
        let parts = Parts {
            starts,
            idx,
            pfx,
            pfy,
        };
        if (largest as usize) <= self.pairs {
            let checked = Checked { parts, _proof: () };
            self.gather_rows(&checked, first, last, fx, fy);
        } else {
            self.gather_rows(
                &Clamped {
                    parts,
                    pad: self.pairs,
                },
                first,
                last,
                fx,
                fy,
            );
        }
    }

    #[inline(always)]
    #[allow(clippy::needless_range_loop)]
    fn gather_rows<L: Loads<S>>(
        &self,
        loads: &L,
        first: usize,
        last: usize,
        fx: &mut [S],
        fy: &mut [S],
    ) {
        let zero = S::zero();
        let Parts { starts, idx, .. } = loads.parts();
        for s in first..last {
            let (a, b) = (starts[s] as usize, starts[s + 1] as usize);
            let (mut ax, mut ay) = ([zero; ROW], [zero; ROW]);
            for k in a..b {
                let ps = &idx[k * ROW..k * ROW + ROW];
                for l in 0..ROW {
                    let tag = ps[l];
                    let (vx, vy) = loads.pair((tag & !SECOND) as usize);
                    let second = tag & SECOND != 0;
                    ax[l] += if second { zero - vx } else { vx };
                    ay[l] += if second { zero - vy } else { vy };
                }
            }
            let at = (s - first) * ROW;
            let lanes = (self.n - s * ROW).min(ROW);
            if fx.len() >= at + lanes && fy.len() >= at + lanes {
                for l in 0..lanes {
                    fx[at + l] += ax[l];
                    fy[at + l] += ay[l];
                }
            }
        }
    }
}

/// The rows' storage as one gather read it (one `as_ref` each): the row
/// starts, the slots' pair numbers and the two pair-force halves.
#[derive(Clone, Copy)]
struct Parts<'a, S> {
    starts: &'a [u32],
    idx: &'a [u32],
    pfx: &'a [S],
    pfy: &'a [S],
}

/// [`Parts`] whose pair numbers, over the tile's slots, are checked to be
/// at most `pfx.len() - 1` and `pfy.len() - 1`: made only in
/// [`Rows::gather_tile`], right after the check, from the same slices (the
/// private field keeps it so), and the only way to the unchecked loads.
struct Checked<'a, S> {
    parts: Parts<'a, S>,
    _proof: (),
}

/// [`Parts`] read with every pair number clamped to the padding `pad`
/// (storage that changed under the rows: safe, and the results garbage).
struct Clamped<'a, S> {
    parts: Parts<'a, S>,
    pad: usize,
}

/// How a gather reads the pair forces: one implementation a check's outcome
/// (monomorphised, so each is its own loop).
trait Loads<S> {
    /// The slices of the gather's one read of the storage.
    fn parts(&self) -> Parts<'_, S>;
    /// The pair force of pair number `p`.
    fn pair(&self, p: usize) -> (S, S);
}

impl<S: Copy> Loads<S> for Checked<'_, S> {
    #[inline(always)]
    fn parts(&self) -> Parts<'_, S> {
        self.parts
    }

    #[inline(always)]
    fn pair(&self, p: usize) -> (S, S) {
        (load(self.parts.pfx, p), load(self.parts.pfy, p))
    }
}

impl<S: Copy> Loads<S> for Clamped<'_, S> {
    #[inline(always)]
    fn parts(&self) -> Parts<'_, S> {
        self.parts
    }

    #[inline(always)]
    fn pair(&self, p: usize) -> (S, S) {
        let p = p.min(self.pad);
        (self.parts.pfx[p], self.parts.pfy[p])
    }
}

/// `v[p]` for a pair number checked against `v` (see [`Checked`]).
#[inline(always)]
#[allow(unsafe_code)]
fn load<S: Copy>(v: &[S], p: usize) -> S {
    debug_assert!(p < v.len());
    // SAFETY: `p` is a slot's pair number with the flag cleared, read from
    // the `idx` slice of the same `Checked` value, whose construction in
    // `gather_tile` found every such number over the tile's slots to be at
    // most `pairs` in one pass over that very slice; `v` is one of the two
    // halves `reals[..2 (pairs + 1)].split_at(pairs + 1)` of the same single
    // read of the storage, so `pairs + 1` long. The loop reads only the
    // tile's slots (`starts`, from the same read, checked ordered and in
    // range).
    unsafe { *v.get_unchecked(p) }
}

/// A [`VerletList`] and the [`Rows`] made from it: the list finds the pairs,
/// decides when to rebuild and runs the pair pass; the rows gather. Storage
/// is the caller's, two buffers for each.
#[derive(Clone, Debug)]
pub struct RowList<S, R, U> {
    list: VerletList<S, R, U>,
    rows: Rows<S, R, U>,
}

impl<S: Scalar, R: AsRef<[S]> + AsMut<[S]>, U: AsRef<[u32]> + AsMut<[u32]>> RowList<S, R, U> {
    /// The pair (`list`, `rows`), rows not yet built.
    pub fn new(list: VerletList<S, R, U>, rows: Rows<S, R, U>) -> Self {
        RowList { list, rows }
    }
    /// The list.
    pub fn list(&self) -> &VerletList<S, R, U> {
        &self.list
    }
    /// The rows.
    pub fn rows(&self) -> &Rows<S, R, U> {
        &self.rows
    }
    /// Both, handed back.
    pub fn into_parts(self) -> (VerletList<S, R, U>, Rows<S, R, U>) {
        (self.list, self.rows)
    }
    /// Forces a rebuild of both at the next [`Neighbours::rebuild`].
    pub fn invalidate(&mut self) {
        self.list.invalidate();
        self.rows.invalidate();
    }
}

/// The whole two-pass evaluation on this thread: the pair pass tile by
/// tile, the tiles' sums combined in order, then the gather into `forces`
/// (which it overwrites), the bits of any split of the tiles over threads.
/// `None` if `list` and `rows` cannot run it ([`Rows::can_run`]: not built
/// from each other, short arrays, a strain past the rounding's range): the
/// caller then takes the simple path.
#[inline(always)]
pub fn two_pass<S, R, U, R2, U2>(
    list: &VerletList<S, R, U>,
    rows: &mut Rows<S, R2, U2>,
    at: Configuration<'_, S>,
    field: &ForceField<S>,
    forces: Forces<'_, S>,
) -> Option<Measurement<S>>
where
    S: Scalar,
    R: AsRef<[S]> + AsMut<[S]>,
    U: AsRef<[u32]> + AsMut<[u32]>,
    R2: AsRef<[S]> + AsMut<[S]>,
    U2: AsRef<[u32]> + AsMut<[u32]>,
{
    two_pass_then(list, rows, at, field, forces, Finishing::none()).map(|(m, ())| m)
}

/// [`two_pass`], then `then` on each tile of particles as soon as the
/// gather has made its forces (each tile zeroed first: `forces` need not
/// be) (see [`Finish`]; without a gather, that is when neither forces nor
/// observables are asked for, nothing is finished and the part is
/// [`Finish::empty`]).
#[inline(always)]
pub fn two_pass_then<S, R, U, R2, U2, F>(
    list: &VerletList<S, R, U>,
    rows: &mut Rows<S, R2, U2>,
    at: Configuration<'_, S>,
    field: &ForceField<S>,
    forces: Forces<'_, S>,
    then: Finishing<'_, S, F>,
) -> Option<(Measurement<S>, F::Part)>
where
    S: Scalar,
    R: AsRef<[S]> + AsMut<[S]>,
    U: AsRef<[u32]> + AsMut<[u32]>,
    R2: AsRef<[S]> + AsMut<[S]>,
    U2: AsRef<[u32]> + AsMut<[u32]>,
    F: Finish<S>,
{
    if !rows.can_run(list, at, &forces) {
        return None;
    }
    let Forces { fx, fy } = forces;
    let Finishing { finish, a, b } = then;
    let mut total = TileSums::default();
    {
        let (pfx, pfy) = rows.pair_force_buffers();
        for t in 0..list.tiles(TILE) {
            let range = list.tile_pairs(t, TILE);
            let out = Forces {
                fx: &mut pfx[range.clone()],
                fy: &mut pfy[range.clone()],
            };
            let sums = list.pair_forces(at, field, range, out);
            total.add(&sums);
        }
    }
    let mut done = finish.empty();
    if field.forces || field.observables {
        let n = list.particles();
        let (fx, fy) = (&mut fx[..n], &mut fy[..n]);
        for t in 0..rows.tiles() {
            let (tx, ty) = (tile_of(fx, t), tile_of(fy, t));
            zero(tx);
            zero(ty);
            rows.gather_tile(t, tx, ty);
            let part = finish.tile(t * TILE, tx, ty, tile_of(a, t), tile_of(b, t));
            finish.combine(&mut done, &part);
        }
    }
    Some((total.finish(), done))
}

impl<S: Scalar, R: AsRef<[S]> + AsMut<[S]>, U: AsRef<[u32]> + AsMut<[u32]>> Neighbours<S>
    for RowList<S, R, U>
{
    #[inline(always)]
    fn rebuild(
        &mut self,
        geom: &LeesEdwards<S>,
        x: &[S],
        y: &[S],
        radius: &[S],
        cutoff: S,
    ) -> Result<(), CapacityError> {
        self.list.rebuild(geom, x, y, radius, cutoff)?;
        if !self.rows.is_from(&self.list) {
            self.rows.build_from(&self.list)?;
        }
        Ok(())
    }

    fn for_each_pair<F: FnMut(usize, usize, S, S, S)>(
        &self,
        geom: &LeesEdwards<S>,
        gamma: S,
        x: &[S],
        y: &[S],
        cutoff: S,
        f: F,
    ) {
        self.list.for_each_pair(geom, gamma, x, y, cutoff, f)
    }

    #[inline(always)]
    fn accumulate_forces(
        &mut self,
        at: Configuration<'_, S>,
        field: &ForceField<S>,
        forces: Forces<'_, S>,
    ) -> Option<Measurement<S>> {
        two_pass(&self.list, &mut self.rows, at, field, forces)
    }

    #[inline(always)]
    fn accumulate_then<F: Finish<S>>(
        &mut self,
        at: Configuration<'_, S>,
        field: &ForceField<S>,
        forces: Forces<'_, S>,
        then: Finishing<'_, S, F>,
    ) -> Option<(Measurement<S>, F::Part)> {
        two_pass_then(&self.list, &mut self.rows, at, field, forces, then)
    }
}
