//! A Verlet (neighbour) list with a skin, correct under Lees-Edwards shear,
//! and the fast force loop that runs over it.
//!
//! The list holds every pair closer than `cutoff + skin` when it was built,
//! and stays valid while no pair outside it can have come within the cut-off.
//! A pair's separation changes by the two particles' lab displacements and,
//! because the strain moves images, by `dgamma * dy` with `|dy| < cutoff +
//! skin`; so the list is rebuilt when `2 max_i |d_i| + |gamma - gamma_ref|
//! (cutoff + skin) >= skin`, with `d_i` the lab-frame displacement of particle
//! i since the build (minimum image). A remap shifts reduced coordinates by a
//! lot and so forces a rebuild; it happens about once per unit of strain.
//!
//! ## Storage
//!
//! The caller owns the storage, as for [`crate::System`]: a buffer of scalars
//! (two per particle: the positions at the build) and a buffer of `u32` that
//! holds, in this order, a compact cell list (one start offset per cell and
//! one entry per particle, filled by a counting sort, so no cell can
//! overflow) and the pairs (two `u32` each). Whatever is left after the cell
//! list is pair capacity; [`VerletList::ints_needed`] sizes it. A host uses
//! `Vec`s and grows them on [`CapacityError::TooManyPairs`]; an embedded target
//! uses arrays.
//!
//! ## Order and the force loop
//!
//! Pairs are stored as two index arrays sorted by `(i, j)` (with their
//! contact distances alongside), so the interacting pairs are visited in the
//! same order whenever the list was built.
//!
//! The force loop ([`Neighbours::accumulate_forces`]) works on blocks of
//! pairs: a first, branch-free pass computes each pair's force and pair-sum
//! terms into small stack buffers (the minimum image by a rounding that needs
//! no library call, the cut-off by a select rather than a branch), a form
//! the compiler vectorises; a second, scalar pass scatters the forces to the
//! particles and adds the pair sums in list order. A pair that does not touch
//! contributes an exact `+0` to every force and sum, so the results depend
//! on the interacting pairs and their order only, not on what else the list
//! holds: a run's bits do not depend on when its list was rebuilt (bit-exact
//! restarts), nor on the vector width (no sum is split into lanes).

use super::{cell_index, cells_along, Configuration, Forces, Neighbours, Stencil};
use crate::error::CapacityError;
use crate::forces::{ForceField, Measurement, LANES};
use crate::geometry::LeesEdwards;
use crate::potential::{overlap_terms, Potential};
use crate::scalar::Scalar;
/// Pairs per block of the force loop (a multiple of [`LANES`]).
const BLOCK: usize = 128;

/// A Verlet list over caller-owned storage: `R` holds scalars (two per
/// particle), `U` holds `u32`s (the cell list and two per pair). Any types
/// that deref to slices work: `Vec`s, arrays, `&mut [T]`.
#[derive(Clone, Debug)]
pub struct VerletList<S, R, U> {
    reals: R,
    ints: U,
    n: usize,
    ncx: usize,
    ncy: usize,
    npairs: usize,
    pair_cap: usize,
    off_pi: usize,
    off_pj: usize,
    gamma_ref: S,
    box_ref: (S, S),
    cutoff_ref: S,
    skin: S,
    valid: bool,
    builds: u64,
}

/// True if the rounding minimum image ([`Scalar::periodic_rint`]) is exact
/// for every separation in this box at strain `gamma`: reduced x
/// separations reach `|gamma| ly` plus a couple of box lengths (positions of
/// a predictor stage may sit a little outside), which must stay far below
/// the rounding's exact range. Past it (a box built at a huge strain, before
/// its first remap) the callers take the simple path.
#[inline(always)]
pub(super) fn rint_is_exact<S: Scalar>(geom: &LeesEdwards<S>, gamma: S) -> bool {
    let (lx, ly) = (geom.lx().to_f64(), geom.ly().to_f64());
    (gamma.to_f64().abs() * ly + 4.0 * lx) / lx < S::RINT_EXACT * 0.25
}

/// `ceil(n * pairs_per_particle)`, saturating.
fn pair_count(n: usize, pairs_per_particle: f64) -> usize {
    let pairs = libm::ceil(n as f64 * pairs_per_particle.max(0.0));
    if pairs < (usize::MAX / 4) as f64 {
        pairs as usize
    } else {
        usize::MAX / 4
    }
}

impl<S: Scalar, R: AsRef<[S]> + AsMut<[S]>, U: AsRef<[u32]> + AsMut<[u32]>> VerletList<S, R, U> {
    /// An empty list with the given skin (0.3 is a good value at rho ~ 0.84;
    /// a non-positive or non-finite skin is taken as 0.3) over the storage
    /// `reals` (at least [`Self::reals_needed`] scalars) and `ints` (see
    /// [`Self::ints_needed`]). Nothing is checked until the first rebuild.
    pub fn new(skin: S, reals: R, ints: U) -> Self {
        let skin = if skin > S::zero() && skin.is_finite() {
            skin
        } else {
            S::from_f64(0.3)
        };
        Self {
            reals,
            ints,
            n: 0,
            ncx: 0,
            ncy: 0,
            npairs: 0,
            pair_cap: 0,
            off_pi: 0,
            off_pj: 0,
            gamma_ref: S::zero(),
            box_ref: (S::zero(), S::zero()),
            cutoff_ref: S::zero(),
            skin,
            valid: false,
            builds: 0,
        }
    }

    /// Scalars of storage for `n` particles with room for the contact
    /// distances of `pairs_per_particle` pairs per particle (as in
    /// [`Self::ints_needed`]; the pair capacity is the smaller of the two).
    pub fn reals_needed(n: usize, pairs_per_particle: f64) -> usize {
        n.saturating_mul(2)
            .saturating_add(pair_count(n, pairs_per_particle))
    }

    /// `u32`s of storage for `n` particles in an `lx` x `ly` box with
    /// interaction range `cutoff` and this skin, with room for
    /// `pairs_per_particle` pairs per particle. A sheared state at rho = 0.84
    /// with skin 0.3 needs about 2.5; a random start up to about 4.
    pub fn ints_needed(
        n: usize,
        lx: f64,
        ly: f64,
        cutoff: f64,
        skin: f64,
        pairs_per_particle: f64,
    ) -> usize {
        let h = cutoff + skin;
        let cells = cells_along(lx, h).saturating_mul(cells_along(ly, h));
        let pairs = pair_count(n, pairs_per_particle);
        cells
            .saturating_add(1)
            .saturating_add(n)
            .saturating_add(pairs.saturating_mul(2))
    }

    /// The skin.
    pub fn skin(&self) -> S {
        self.skin
    }
    /// Pairs in the list.
    pub fn pairs(&self) -> usize {
        self.npairs
    }
    /// The pair capacity at the last build (what the `u32` storage left for
    /// pairs after the cell list).
    pub fn pair_capacity(&self) -> usize {
        self.pair_cap
    }
    /// How many times the list was built.
    pub fn builds(&self) -> u64 {
        self.builds
    }
    /// Particles of the last build.
    pub fn particles(&self) -> usize {
        self.n
    }
    /// True if the last build succeeded (and no [`Self::invalidate`] came
    /// after it).
    pub fn is_built(&self) -> bool {
        self.valid
    }
    /// The pairs' contact distances, in the order of [`Self::pair_indices`].
    pub fn contact_distances(&self) -> &[S] {
        &self.reals.as_ref()[2 * self.n..2 * self.n + self.npairs]
    }
    /// Forces a rebuild at the next [`Neighbours::rebuild`].
    pub fn invalidate(&mut self) {
        self.valid = false;
    }
    /// The pairs, as the arrays of first and second indices (`i < j`,
    /// sorted by `(i, j)`).
    pub fn pair_indices(&self) -> (&[u32], &[u32]) {
        let ints = self.ints.as_ref();
        (
            &ints[self.off_pi..self.off_pi + self.npairs],
            &ints[self.off_pj..self.off_pj + self.npairs],
        )
    }
    /// The storage, handed back (for example to grow it).
    pub fn into_storage(self) -> (R, U) {
        (self.reals, self.ints)
    }
    /// Bytes of storage this list holds (both buffers, whatever their use).
    pub fn storage_bytes(&self) -> usize {
        core::mem::size_of_val(self.reals.as_ref()) + core::mem::size_of_val(self.ints.as_ref())
    }

    /// True while the list still holds every pair that can interact at these
    /// positions (one vectorised pass over the particles; inlined into the
    /// caller's step).
    #[inline(always)]
    pub fn is_current(&self, geom: &LeesEdwards<S>, x: &[S], y: &[S], cutoff: S) -> bool {
        let n = self.n;
        if !self.valid
            || x.len() != n
            || y.len() != n
            || cutoff != self.cutoff_ref
            || (geom.lx(), geom.ly()) != self.box_ref
        {
            return false;
        }
        let (lx, ly) = (geom.lx(), geom.ly());
        let (ilx, ily) = (S::one() / lx, S::one() / ly);
        let gamma = geom.gamma();
        if !rint_is_exact(geom, gamma) {
            return false;
        }
        let reach = self.cutoff_ref + self.skin;
        let dg = (gamma - self.gamma_ref).abs();
        let affine = dg * reach;
        if !(affine < self.skin) {
            return false;
        }
        // 2 max|d| < skin - affine  <=>  max|d|^2 < ((skin - affine)/2)^2
        let room = (self.skin - affine) * S::half();
        let room2 = room * room;
        let (x_ref, y_ref) = self.reals.as_ref()[..2 * n].split_at(n);
        // No early exit, so the loop vectorises; a NaN displacement counts
        // as too far.
        let mut far = 0u32;
        for i in 0..n {
            let dy = (y[i] - y_ref[i]).periodic_rint(ly, ily);
            let dx = (x[i] - x_ref[i] + gamma * dy).periodic_rint(lx, ilx);
            far |= u32::from(!(dx * dx + dy * dy < room2));
        }
        far == 0
    }

    /// Builds the list from scratch for the positions `x`, `y` and the
    /// radii `radius`.
    #[inline(never)]
    fn build(
        &mut self,
        geom: &LeesEdwards<S>,
        x: &[S],
        y: &[S],
        radius: &[S],
        cutoff: S,
    ) -> Result<(), CapacityError> {
        self.valid = false;
        self.npairs = 0;
        let n = x.len().min(y.len());
        if n > (u32::MAX / 2) as usize || self.reals.as_ref().len() < 2 * n || radius.len() < n {
            let by_storage = (self.reals.as_ref().len() / 2).min((u32::MAX / 2) as usize);
            return Err(CapacityError::TooManyParticles {
                n,
                capacity: by_storage.min(radius.len()),
            });
        }
        let reach = cutoff + self.skin;
        let (lx, ly, rc) = (geom.lx().to_f64(), geom.ly().to_f64(), reach.to_f64());
        let ncx = cells_along(lx, rc);
        let ncy = cells_along(ly, rc);
        let ncells = ncx.saturating_mul(ncy);
        let len = self.ints.as_ref().len();
        let room_for_cells = len.saturating_sub(n + 1);
        if ncells > room_for_cells {
            return Err(CapacityError::TooManyCells {
                needed: ncells,
                capacity: room_for_cells,
            });
        }
        let off_items = ncells + 1;
        let off_pi = off_items + n;
        let cap = ((len - off_pi) / 2).min(self.reals.as_ref().len() - 2 * n);
        let off_pj = off_pi + cap;
        self.ncx = ncx;
        self.ncy = ncy;
        self.pair_cap = cap;
        self.off_pi = off_pi;
        self.off_pj = off_pj;

        let (inv_hx, inv_hy) = (ncx as f64 / lx, ncy as f64 / ly);
        let cell_of = |i: usize| {
            let cx = cell_index(geom.wrap_x(x[i]).to_f64(), inv_hx, ncx);
            let cy = cell_index(geom.wrap_y(y[i]).to_f64(), inv_hy, ncy);
            (cx, cy)
        };
        let ints = self.ints.as_mut();
        let (refs, dist) = self.reals.as_mut().split_at_mut(2 * n);
        let (starts, rest) = ints.split_at_mut(off_items);
        let (items, rest) = rest.split_at_mut(n);
        let (pi, pj) = rest.split_at_mut(cap);
        let pj = &mut pj[..cap];

        // A counting sort of the particles by cell: `starts[c]..starts[c+1]`
        // indexes `items`, each cell's particles in increasing order.
        for s in starts.iter_mut() {
            *s = 0;
        }
        for i in 0..n {
            let (cx, cy) = cell_of(i);
            starts[cy * ncx + cx + 1] += 1;
        }
        for c in 0..ncells {
            starts[c + 1] += starts[c];
        }
        for i in 0..n {
            let (cx, cy) = cell_of(i);
            let c = cy * ncx + cx;
            items[starts[c] as usize] = i as u32;
            starts[c] += 1;
        }
        for c in (1..=ncells).rev() {
            starts[c] = starts[c - 1];
        }
        starts[0] = 0;

        // Pairs, particle by particle in index order, so they come out sorted
        // by i; each particle's few partners are then sorted by j.
        let skin = self.skin;
        let gamma = geom.gamma();
        let st = Stencil::new(lx, ncx, ncy, rc, gamma.to_f64());
        let mut np = 0usize;
        for i in 0..n {
            let (cx, cy) = cell_of(i);
            let (xi, yi) = (x[i], y[i]);
            let first = np;
            for c in st.around(cx, cy) {
                for &j in &items[starts[c] as usize..starts[c + 1] as usize] {
                    if (j as usize) <= i {
                        continue;
                    }
                    let j = j as usize;
                    let (rx, ry) = geom.separation_at(gamma, xi, yi, x[j], y[j]);
                    let r2 = rx * rx + ry * ry;
                    // Each pair's own reach: its contact distance plus the
                    // skin (a pair of small disks needs 1.3, not the
                    // largest 1.7: a fifth fewer pairs).
                    let d = radius[i] + radius[j];
                    let own = d + skin;
                    if r2 < own * own {
                        if np == cap {
                            return Err(CapacityError::TooManyPairs { capacity: cap });
                        }
                        pi[np] = i as u32;
                        pj[np] = j as u32;
                        dist[np] = d;
                        np += 1;
                    }
                }
            }
            // Insertion sort of this particle's partners (a handful), their
            // contact distances alongside.
            for a in (first + 1)..np {
                let (v, dv) = (pj[a], dist[a]);
                let mut b = a;
                while b > first && pj[b - 1] > v {
                    pj[b] = pj[b - 1];
                    dist[b] = dist[b - 1];
                    b -= 1;
                }
                pj[b] = v;
                dist[b] = dv;
            }
        }
        self.npairs = np;
        let (x_ref, y_ref) = refs.split_at_mut(n);
        x_ref.copy_from_slice(&x[..n]);
        y_ref.copy_from_slice(&y[..n]);
        self.n = n;
        self.gamma_ref = geom.gamma();
        self.box_ref = (geom.lx(), geom.ly());
        self.cutoff_ref = cutoff;
        self.valid = true;
        self.builds += 1;
        Ok(())
    }
}

/// Per-block results of the branch-free pair pass.
struct Block<S> {
    fx: [S; BLOCK],
    fy: [S; BLOCK],
    energy: [S; BLOCK],
    du: [S; BLOCK],
    virial: [S; BLOCK],
    d2u: [S; BLOCK],
    contact: [u32; BLOCK],
}

impl<S: Scalar> Block<S> {
    /// A block of zeros (each pass overwrites the entries it reads back).
    #[inline(always)]
    fn zeroed() -> Self {
        let z = S::zero();
        Block {
            fx: [z; BLOCK],
            fy: [z; BLOCK],
            energy: [z; BLOCK],
            du: [z; BLOCK],
            virial: [z; BLOCK],
            d2u: [z; BLOCK],
            contact: [0; BLOCK],
        }
    }
}

/// The branch-free pass over one block of pairs: forces into `b.fx`, `b.fy`,
/// `dU/dgamma` terms into `b.du` and, if `FULL`, the other pair sums'
/// terms. `HERTZ` selects the potential.
///
/// `at.x` and `at.y` have one entry per particle of the build (at least
/// one); the radii are not read (the block's contact distances are `dist`).
#[inline(always)]
#[allow(clippy::needless_range_loop)]
fn pair_block<S: Scalar, I: Indices, const FULL: bool, const HERTZ: bool>(
    at: Configuration<'_, S>,
    eps: S,
    ix: &I,
    dist: &[S],
    b: &mut Block<S>,
) {
    let Configuration {
        geom, gamma, x, y, ..
    } = at;
    let (lx, ly) = (geom.lx(), geom.ly());
    let (ilx, ily) = (S::one() / lx, S::one() / ly);
    let len = ix.len().min(dist.len()).min(BLOCK);
    let (zero, one) = (S::zero(), S::one());
    for k in 0..len {
        let (i, j) = ix.pair(k);
        let (xi, yi) = (ix.load(x, i), ix.load(y, i));
        let (xj, yj) = (ix.load(x, j), ix.load(y, j));
        let dy = (yi - yj).periodic_rint(ly, ily);
        let dx = (xi - xj + gamma * dy).periodic_rint(lx, ilx);
        let r2 = dx * dx + dy * dy;
        let d = dist[k];
        let r = r2.sqrt();
        let touching = r2 < d * d;
        // One division gives both 1/r and 1/d; coincident centres (r = 0)
        // get no direction, hence no force or stress, as on the simple path.
        let has_dir = r > zero;
        let rs = if has_dir { r } else { one };
        let q = one / (rs * d);
        let inv_d = rs * q;
        let inv_r = d * q;
        let delta = one - r * inv_d;
        let delta = if touching { delta } else { zero };
        let t = overlap_terms::<S, HERTZ>(eps, delta, inv_d);
        let fr = if has_dir { t.force * inv_r } else { zero };
        let (fxk, fyk) = (fr * dx, fr * dy);
        b.fx[k] = fxk;
        b.fy[k] = fyk;
        // V'(r) rx ry / r with V' = -force.
        b.du[k] = zero - fxk * dy;
        if FULL {
            let (ux, uy) = (dx * inv_r, dy * inv_r);
            let (uxy_r, uy2) = (ux * dy, uy * uy);
            let curvature = if touching && has_dir {
                t.curvature
            } else {
                zero
            };
            let force_dir = if has_dir { t.force } else { zero };
            b.energy[k] = t.energy;
            b.virial[k] = force_dir * r;
            b.d2u[k] = curvature * uxy_r * uxy_r - force_dir * uy2 * uy2 * r;
            b.contact[k] = u32::from(touching);
        }
    }
}

/// The largest particle index for `n >= 1` particles, as a `u32` (the list
/// indexes at most `u32::MAX / 2` particles).
#[inline(always)]
fn last_index(n: usize) -> u32 {
    (n.max(1) - 1).min((u32::MAX / 2) as usize) as u32
}

/// [`pair_block`] over the block of pairs `(pi, pj)` (contact distances
/// `dist`), its indices read [`Verified`] when one pass shows them all below
/// the particle count `at.x.len()`, else [`Clamped`]: the passes that do
/// not scatter (`dU/dgamma` alone, and the two-pass loop's pair pass).
#[inline(always)]
fn block<S: Scalar, const FULL: bool, const HERTZ: bool>(
    at: Configuration<'_, S>,
    eps: S,
    (pi, pj): (&[u32], &[u32]),
    dist: &[S],
    b: &mut Block<S>,
) {
    let n = at.x.len().min(at.y.len());
    match Verified::new(pi, pj, n) {
        Some(ix) => pair_block::<S, _, FULL, HERTZ>(at, eps, &ix, dist, b),
        None => {
            let ix = Clamped {
                pi,
                pj,
                last: last_index(n),
            };
            pair_block::<S, _, FULL, HERTZ>(at, eps, &ix, dist, b);
        }
    }
}

/// How the force loop reads a block's pair indices and the particle arrays
/// they index: [`Verified`] when one pass over the block has shown every
/// index in range (the usual case: the list wrote them itself), [`Clamped`]
/// otherwise (a caller's storage that returned other contents than the list
/// wrote). Both give the same pairs for indices in range.
trait Indices {
    /// Pairs in the block.
    fn len(&self) -> usize;
    /// The `k`-th pair's indices, `k < len()`.
    fn pair(&self, k: usize) -> (usize, usize);
    /// `v[i]`, for `i` from [`Indices::pair`] and `v` at least `n` long.
    fn load<S: Copy>(&self, v: &[S], i: usize) -> S;
    /// `&mut v[i]`, as [`Indices::load`].
    fn at<'v, S>(&self, v: &'v mut [S], i: usize) -> &'v mut S;
}

/// A block whose indices were checked, all at once, to be below `n`, with
/// every particle array it is used on at least `n` long: loads need no
/// bounds check. [`Verified::new`] is the only way to make one.
struct Verified<'a> {
    pi: &'a [u32],
    pj: &'a [u32],
}

impl<'a> Verified<'a> {
    /// The block if every index of `pi` and `pj` is below `n` and they have
    /// the same length (one pass the compiler vectorises), else `None`.
    #[inline(always)]
    fn new(pi: &'a [u32], pj: &'a [u32], n: usize) -> Option<Self> {
        let largest = |v: &[u32]| v.iter().fold(0u32, |m, &i| m.max(i));
        let fits =
            pi.len() == pj.len() && (pi.is_empty() || (largest(pi).max(largest(pj)) as usize) < n);
        fits.then_some(Verified { pi, pj })
    }
}

impl Indices for Verified<'_> {
    #[inline(always)]
    fn len(&self) -> usize {
        self.pi.len()
    }
    #[inline(always)]
    fn pair(&self, k: usize) -> (usize, usize) {
        (self.pi[k] as usize, self.pj[k] as usize)
    }
    #[inline(always)]
    #[allow(unsafe_code)]
    fn load<S: Copy>(&self, v: &[S], i: usize) -> S {
        debug_assert!(i < v.len());
        // SAFETY: `i` comes from `pair`, so it is an entry of `pi` or `pj`,
        // which `new` checked to be below `n` (the slices are shared
        // borrows: they cannot change after the check); `run_pairs` passes
        // only positions and force arrays it has cut to exactly `n`
        // entries, and `block` takes `n` as the shorter of the two position
        // arrays it loads from. So `i < v.len()`.
        unsafe { *v.get_unchecked(i) }
    }
    #[inline(always)]
    #[allow(unsafe_code)]
    fn at<'v, S>(&self, v: &'v mut [S], i: usize) -> &'v mut S {
        debug_assert!(i < v.len());
        // SAFETY: as for `load`.
        unsafe { v.get_unchecked_mut(i) }
    }
}

/// A block read with each index clamped to the last particle: safe
/// whatever the indices are (an index out of range reads and writes the last
/// particle instead of memory out of bounds), at the cost of a comparison
/// per load. Only a caller's storage that changed under the list gets here.
struct Clamped<'a> {
    pi: &'a [u32],
    pj: &'a [u32],
    last: u32,
}

impl Indices for Clamped<'_> {
    #[inline(always)]
    fn len(&self) -> usize {
        self.pi.len().min(self.pj.len())
    }
    #[inline(always)]
    fn pair(&self, k: usize) -> (usize, usize) {
        (
            self.pi[k].min(self.last) as usize,
            self.pj[k].min(self.last) as usize,
        )
    }
    #[inline(always)]
    fn load<S: Copy>(&self, v: &[S], i: usize) -> S {
        v[i]
    }
    #[inline(always)]
    fn at<'v, S>(&self, v: &'v mut [S], i: usize) -> &'v mut S {
        &mut v[i]
    }
}

/// The pair sums of the force loop, carried from block to block.
struct Sums<S> {
    energy: S,
    du: S,
    virial: S,
    d2u: S,
}

/// The scalar pass over one block: the forces to the particles and the
/// pair sums in list order.
#[inline(always)]
fn scatter<S: Scalar, I: Indices, const FULL: bool>(
    ix: &I,
    b: &Block<S>,
    len: usize,
    fx: &mut [S],
    fy: &mut [S],
    sums: &mut Sums<S>,
) {
    for k in 0..len.min(ix.len()).min(BLOCK) {
        let (i, j) = ix.pair(k);
        let (a, c) = (b.fx[k], b.fy[k]);
        *ix.at(fx, i) += a;
        *ix.at(fy, i) += c;
        *ix.at(fx, j) -= a;
        *ix.at(fy, j) -= c;
        sums.du += b.du[k];
        if FULL {
            sums.energy += b.energy[k];
            sums.virial += b.virial[k];
            sums.d2u += b.d2u[k];
        }
    }
}

impl<S: Scalar, R: AsRef<[S]> + AsMut<[S]>, U: AsRef<[u32]> + AsMut<[u32]>> VerletList<S, R, U> {
    /// The half list's force loop: forces added to `forces`, the pair sums
    /// in list order (see the module docs).
    #[inline(always)]
    fn run_pairs<const FULL: bool, const HERTZ: bool>(
        &self,
        at: Configuration<'_, S>,
        eps: S,
        forces: Forces<'_, S>,
    ) -> Measurement<S> {
        let (pi, pj) = self.pair_indices();
        let dist = &self.reals.as_ref()[2 * self.n..2 * self.n + self.npairs];
        let n = self.n;
        // Cut to exactly `n`: what `Verified`'s unchecked loads rely on.
        let at = Configuration {
            x: &at.x[..n],
            y: &at.y[..n],
            ..at
        };
        let (fx, fy) = (&mut forces.fx[..n], &mut forces.fy[..n]);
        let last = last_index(n);
        let z = S::zero();
        let mut b = Block::zeroed();
        let mut contacts = [0u32; LANES];
        // The sums run in list order, one pair after another: a pair that
        // does not touch adds an exact +0, so the sums see the interacting
        // pairs in (i, j) order whatever else the list holds, and a run's
        // bits do not depend on when its list was built (bit-exact
        // restarts). The scatter loop is scalar anyway; the sums ride along.
        let (mut energy, mut du, mut virial, mut d2u) = (z, z, z, z);
        let mut start = 0;
        while start < pi.len() {
            let end = (start + BLOCK).min(pi.len());
            let (bi, bj) = (&pi[start..end], &pj[start..end]);
            let bd = &dist[start..end];
            let len = end - start;
            let mut sums = Sums {
                energy,
                du,
                virial,
                d2u,
            };
            match Verified::new(bi, bj, n) {
                Some(ix) => {
                    pair_block::<S, _, FULL, HERTZ>(at, eps, &ix, bd, &mut b);
                    scatter::<S, _, FULL>(&ix, &b, len, fx, fy, &mut sums);
                }
                None => {
                    let ix = Clamped {
                        pi: bi,
                        pj: bj,
                        last,
                    };
                    pair_block::<S, _, FULL, HERTZ>(at, eps, &ix, bd, &mut b);
                    scatter::<S, _, FULL>(&ix, &b, len, fx, fy, &mut sums);
                }
            }
            (energy, du, virial, d2u) = (sums.energy, sums.du, sums.virial, sums.d2u);
            if FULL {
                // Integer counts: any order gives the same sum.
                let chunks = b.contact[..len].chunks_exact(LANES);
                let rest = chunks.remainder();
                for ch in chunks {
                    for l in 0..LANES {
                        contacts[l] += ch[l];
                    }
                }
                for (a, &v) in contacts.iter_mut().zip(rest) {
                    *a += v;
                }
            }
            start = end;
        }
        let mut m = Measurement {
            du_dgamma: du,
            ..Measurement::default()
        };
        if FULL {
            m.energy = energy;
            m.virial = virial;
            m.d2u_dgamma2 = d2u;
            m.contacts = contacts.iter().sum();
        }
        m
    }
}

impl<S: Scalar, R: AsRef<[S]> + AsMut<[S]>, U: AsRef<[u32]> + AsMut<[u32]>> VerletList<S, R, U> {
    /// `dU/dgamma` alone: the branch-free pass of [`Self::run_pairs`]
    /// without the force scatter, summed in the same list order (the same
    /// bits as its `dU/dgamma`).
    #[inline(always)]
    fn run_du<const HERTZ: bool>(&self, at: Configuration<'_, S>, eps: S) -> Measurement<S> {
        let (pi, pj) = self.pair_indices();
        let dist = &self.reals.as_ref()[2 * self.n..2 * self.n + self.npairs];
        let n = self.n;
        let at = Configuration {
            x: &at.x[..n],
            y: &at.y[..n],
            ..at
        };
        let z = S::zero();
        let mut b = Block::zeroed();
        let mut du = z;
        let mut start = 0;
        while start < pi.len() {
            let end = (start + BLOCK).min(pi.len());
            block::<S, false, HERTZ>(
                at,
                eps,
                (&pi[start..end], &pj[start..end]),
                &dist[start..end],
                &mut b,
            );
            for &t in &b.du[..end - start] {
                du += t;
            }
            start = end;
        }
        Measurement {
            du_dgamma: du,
            ..Measurement::default()
        }
    }
}

/// The pair sums of one tile of the pair pass ([`VerletList::pair_forces`]),
/// in list order; tiles are combined in tile order by [`TileSums::add`].
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct TileSums<S> {
    energy: S,
    du: S,
    virial: S,
    d2u: S,
    contacts: u32,
}

impl<S: Scalar> TileSums<S> {
    /// Adds the next tile's sums (tiles in increasing order give the bits of
    /// the serial loop whatever ran them).
    #[inline(always)]
    pub fn add(&mut self, next: &Self) {
        self.energy += next.energy;
        self.du += next.du;
        self.virial += next.virial;
        self.d2u += next.d2u;
        self.contacts += next.contacts;
    }

    /// The pair sums as a [`Measurement`] (particle norms and strain rate
    /// zero).
    pub fn finish(&self) -> Measurement<S> {
        Measurement {
            energy: self.energy,
            du_dgamma: self.du,
            virial: self.virial,
            d2u_dgamma2: self.d2u,
            contacts: self.contacts,
            ..Measurement::default()
        }
    }
}

impl<S: Scalar, R: AsRef<[S]> + AsMut<[S]>, U: AsRef<[u32]> + AsMut<[u32]>> VerletList<S, R, U> {
    /// Tiles of `tile` particles (by first index) the pairs fall into.
    pub fn tiles(&self, tile: usize) -> usize {
        self.n.div_ceil(tile.max(1))
    }

    /// The pairs whose first particle is in tile `t` (`t * tile ..`): a
    /// range of [`Self::pair_indices`] (the list is sorted by first index).
    pub fn tile_pairs(&self, t: usize, tile: usize) -> core::ops::Range<usize> {
        let (pi, _) = self.pair_indices();
        let lo = t.saturating_mul(tile).min(u32::MAX as usize) as u32;
        let hi = (t.saturating_add(1))
            .saturating_mul(tile)
            .min(u32::MAX as usize) as u32;
        pi.partition_point(|&i| i < lo)..pi.partition_point(|&i| i < hi)
    }

    /// True if [`Self::pair_forces`] may run on `at` (built, the positions
    /// long enough, and the rounding minimum image exact at its strain; the
    /// radii are not read: the list holds the contact distances).
    #[inline(always)]
    pub fn pass_ready(&self, at: Configuration<'_, S>) -> bool {
        self.valid
            && self.n > 0
            && at.x.len() >= self.n
            && at.y.len() >= self.n
            && rint_is_exact(at.geom, at.gamma)
    }

    /// The pair pass over the pairs `pairs` (a [`Self::tile_pairs`] range)
    /// at `at` (its radii are not read: the list holds the contact
    /// distances): each pair's force on its first particle into
    /// `pair_forces.fx[k]`, `pair_forces.fy[k]` (`k` counted from the
    /// range's start; not written if neither forces nor observables are
    /// asked for), and the range's pair sums in list order. The same
    /// branch-free arithmetic as the half list's loop; a pair that does not
    /// touch gives `+-0` and adds `+0`.
    #[inline(always)]
    pub fn pair_forces(
        &self,
        at: Configuration<'_, S>,
        field: &ForceField<S>,
        pairs: core::ops::Range<usize>,
        pair_forces: Forces<'_, S>,
    ) -> TileSums<S> {
        let eps = field.eps;
        let hertz = field.potential == Potential::Hertzian;
        let forces = field.forces || field.observables;
        let out = pair_forces;
        match (field.observables, forces, hertz) {
            (true, _, false) => self.pass::<true, true, false>(at, eps, pairs, out),
            (true, _, true) => self.pass::<true, true, true>(at, eps, pairs, out),
            (false, true, false) => self.pass::<false, true, false>(at, eps, pairs, out),
            (false, true, true) => self.pass::<false, true, true>(at, eps, pairs, out),
            (false, false, false) => self.pass::<false, false, false>(at, eps, pairs, out),
            (false, false, true) => self.pass::<false, false, true>(at, eps, pairs, out),
        }
    }

    #[inline(always)]
    fn pass<const FULL: bool, const FORCES: bool, const HERTZ: bool>(
        &self,
        at: Configuration<'_, S>,
        eps: S,
        pairs: core::ops::Range<usize>,
        pair_forces: Forces<'_, S>,
    ) -> TileSums<S> {
        let mut sums = TileSums::default();
        let n = self.n;
        if at.x.len() < n || at.y.len() < n {
            return sums;
        }
        let Forces { fx: pfx, fy: pfy } = pair_forces;
        let (pi, pj) = self.pair_indices();
        let dist = &self.reals.as_ref()[2 * n..2 * n + self.npairs];
        let end = pairs.end.min(pi.len());
        let begin = pairs.start.min(end);
        let at = Configuration {
            x: &at.x[..n],
            y: &at.y[..n],
            ..at
        };
        let mut b = Block::zeroed();
        let mut start = begin;
        while start < end {
            let stop = (start + BLOCK).min(end);
            let len = stop - start;
            block::<S, FULL, HERTZ>(
                at,
                eps,
                (&pi[start..stop], &pj[start..stop]),
                &dist[start..stop],
                &mut b,
            );
            let at = start - begin;
            if FORCES && pfx.len() >= at + len && pfy.len() >= at + len {
                pfx[at..at + len].copy_from_slice(&b.fx[..len]);
                pfy[at..at + len].copy_from_slice(&b.fy[..len]);
            }
            for k in 0..len {
                sums.du += b.du[k];
                if FULL {
                    sums.energy += b.energy[k];
                    sums.virial += b.virial[k];
                    sums.d2u += b.d2u[k];
                }
            }
            if FULL {
                let mut c = [0u32; LANES];
                let chunks = b.contact[..len].chunks_exact(LANES);
                let rest = chunks.remainder();
                for ch in chunks {
                    for l in 0..LANES {
                        c[l] += ch[l];
                    }
                }
                sums.contacts += c.iter().sum::<u32>() + rest.iter().sum::<u32>();
            }
            start = stop;
        }
        sums
    }
}

impl<S: Scalar, R: AsRef<[S]> + AsMut<[S]>, U: AsRef<[u32]> + AsMut<[u32]>> Neighbours<S>
    for VerletList<S, R, U>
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
        if self.is_current(geom, x, y, cutoff) {
            return Ok(());
        }
        self.build(geom, x, y, radius, cutoff)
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
        if !self.valid || x.len() < self.n || y.len() < self.n {
            // Not the configuration the list was built for: nothing to offer.
            return;
        }
        let (pi, pj) = self.pair_indices();
        for (&i, &j) in pi.iter().zip(pj) {
            let (i, j) = (i as usize, j as usize);
            let (rx, ry) = geom.separation_at(gamma, x[i], y[i], x[j], y[j]);
            let r2 = rx * rx + ry * ry;
            if r2 < rc2 {
                f(i, j, rx, ry, r2);
            }
        }
    }

    #[inline(always)]
    fn accumulate_forces(
        &mut self,
        at: Configuration<'_, S>,
        field: &ForceField<S>,
        forces: Forces<'_, S>,
    ) -> Option<Measurement<S>> {
        let n = self.n;
        if !self.valid
            || n == 0
            || !rint_is_exact(at.geom, at.gamma)
            || at.x.len() < n
            || at.y.len() < n
            || at.radius.len() < n
            || forces.fx.len() < n
            || forces.fy.len() < n
        {
            return None;
        }
        let eps = field.eps;
        if !field.forces && !field.observables {
            return Some(match field.potential {
                Potential::Harmonic => self.run_du::<false>(at, eps),
                Potential::Hertzian => self.run_du::<true>(at, eps),
            });
        }
        Some(match (field.observables, field.potential) {
            (true, Potential::Harmonic) => self.run_pairs::<true, false>(at, eps, forces),
            (false, Potential::Harmonic) => self.run_pairs::<false, false>(at, eps, forces),
            (true, Potential::Hertzian) => self.run_pairs::<true, true>(at, eps, forces),
            (false, Potential::Hertzian) => self.run_pairs::<false, true>(at, eps, forces),
        })
    }
}
