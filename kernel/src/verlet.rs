//! A Verlet (neighbour) list with a skin, correct under Lees-Edwards shear.
//!
//! The list holds every pair closer than `cutoff + skin` when it was built
//! (found with a cell list), and stays valid while no pair outside it can have
//! come within the cut-off. A pair's separation changes by the two particles'
//! lab displacements and, because the strain moves images, by
//! `dgamma * dy` with `|dy| < cutoff + skin`; so the list is rebuilt when
//! `2 max_i |d_i| + |gamma - gamma_ref| (cutoff + skin) >= skin`, with `d_i`
//! the lab-frame displacement of particle i since the build (minimum image).
//! A remap shifts reduced coordinates by a lot and so forces a rebuild; it
//! happens about once per unit of strain.
//!
//! Pairs are kept sorted, so the interacting pairs are visited in the same
//! order whenever the list was built: a run's floating-point sums do not
//! depend on its rebuild history.
//!
//! `rebuild` is cheap when nothing needs doing (one pass over the particles),
//! so a step calls it at every force evaluation. Storage is fixed: `MAX_N`
//! reference positions, `MAX_PAIRS` pairs, and the cell list's capacities.

use crate::error::KernelError;
use crate::geometry::LeesEdwards;
use crate::neighbours::{CellList, Neighbours};
use crate::scalar::Scalar;

/// A Verlet list for up to `MAX_N` particles and `MAX_PAIRS` pairs, built
/// with a `CellList<MAX_CELLS, CELL_CAP>`.
///
/// At rho = 0.84 with skin 0.3 a list holds about 2.5 pairs per particle in a
/// sheared state (up to about 4 in a random start): `MAX_PAIRS = 4 * MAX_N`
/// is a safe choice.
#[derive(Clone, Debug)]
pub struct VerletList<
    S,
    const MAX_N: usize,
    const MAX_PAIRS: usize,
    const MAX_CELLS: usize,
    const CELL_CAP: usize,
> {
    cells: CellList<MAX_CELLS, CELL_CAP>,
    pairs: heapless::Vec<(u32, u32), MAX_PAIRS>,
    x_ref: heapless::Vec<S, MAX_N>,
    y_ref: heapless::Vec<S, MAX_N>,
    gamma_ref: S,
    box_ref: (S, S),
    cutoff_ref: S,
    skin: S,
    valid: bool,
    builds: u64,
}

impl<
        S: Scalar,
        const MAX_N: usize,
        const MAX_PAIRS: usize,
        const MAX_CELLS: usize,
        const CELL_CAP: usize,
    > VerletList<S, MAX_N, MAX_PAIRS, MAX_CELLS, CELL_CAP>
{
    /// An empty list with the given skin (0.3 is a good value at rho ~ 0.84;
    /// a non-positive or non-finite skin is taken as 0.3).
    pub fn new(skin: S) -> Self {
        let skin = if skin > S::zero() && skin.is_finite() {
            skin
        } else {
            S::from_f64(0.3)
        };
        Self {
            cells: CellList::new(),
            pairs: heapless::Vec::new(),
            x_ref: heapless::Vec::new(),
            y_ref: heapless::Vec::new(),
            gamma_ref: S::zero(),
            box_ref: (S::zero(), S::zero()),
            cutoff_ref: S::zero(),
            skin,
            valid: false,
            builds: 0,
        }
    }

    /// The skin.
    pub fn skin(&self) -> S {
        self.skin
    }
    /// Pairs in the list.
    pub fn pairs(&self) -> usize {
        self.pairs.len()
    }
    /// How many times the list was built.
    pub fn builds(&self) -> u64 {
        self.builds
    }
    /// Forces a rebuild at the next [`Neighbours::rebuild`].
    pub fn invalidate(&mut self) {
        self.valid = false;
    }

    /// True while the list still holds every pair within `cutoff`.
    fn still_valid(&self, geom: &LeesEdwards<S>, x: &[S], y: &[S], cutoff: S) -> bool {
        if !self.valid
            || x.len() != self.x_ref.len()
            || cutoff != self.cutoff_ref
            || (geom.lx(), geom.ly()) != self.box_ref
        {
            return false;
        }
        let (lx, ly) = (geom.lx(), geom.ly());
        let (ilx, ily) = (S::one() / lx, S::one() / ly);
        let gamma = geom.gamma();
        let reach = self.cutoff_ref + self.skin;
        let dg = (gamma - self.gamma_ref).abs();
        let affine = dg * reach;
        if !(affine < self.skin) {
            return false;
        }
        // 2 max|d| < skin - affine  <=>  max|d|^2 < ((skin - affine)/2)^2
        let room = (self.skin - affine) * S::half();
        let room2 = room * room;
        for i in 0..x.len() {
            let dy = (y[i] - self.y_ref[i]).periodic(ly, ily);
            let dx = (x[i] - self.x_ref[i] + gamma * dy).periodic(lx, ilx);
            if !(dx * dx + dy * dy < room2) {
                return false;
            }
        }
        true
    }
}

impl<
        S: Scalar,
        const MAX_N: usize,
        const MAX_PAIRS: usize,
        const MAX_CELLS: usize,
        const CELL_CAP: usize,
    > Neighbours<S> for VerletList<S, MAX_N, MAX_PAIRS, MAX_CELLS, CELL_CAP>
{
    fn rebuild(
        &mut self,
        geom: &LeesEdwards<S>,
        x: &[S],
        y: &[S],
        cutoff: S,
    ) -> Result<(), KernelError> {
        if self.still_valid(geom, x, y, cutoff) {
            return Ok(());
        }
        self.valid = false;
        let n = x.len().min(y.len());
        if n > MAX_N {
            return Err(KernelError::TooManyParticles { n, capacity: MAX_N });
        }
        let reach = cutoff + self.skin;
        self.cells.rebuild(geom, x, y, reach)?;
        self.pairs.clear();
        let mut overflow = false;
        let pairs = &mut self.pairs;
        self.cells
            .for_each_pair(geom, geom.gamma(), x, y, reach, |i, j, _, _, _| {
                if pairs.push((i as u32, j as u32)).is_err() {
                    overflow = true;
                }
            });
        if overflow {
            return Err(KernelError::TooManyPairs {
                capacity: MAX_PAIRS,
            });
        }
        // A canonical order: the pairs that interact are then visited in the
        // same order whenever the list was built, so a run's arithmetic does
        // not depend on when its list was rebuilt (bit-exact restarts), and
        // memory is walked in index order.
        self.pairs.sort_unstable();
        self.x_ref.clear();
        self.y_ref.clear();
        for i in 0..n {
            // Cannot fail: n <= MAX_N was checked above.
            let _ = self.x_ref.push(x[i]);
            let _ = self.y_ref.push(y[i]);
        }
        self.gamma_ref = geom.gamma();
        self.box_ref = (geom.lx(), geom.ly());
        self.cutoff_ref = cutoff;
        self.valid = true;
        self.builds += 1;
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
        if x.len() < self.x_ref.len() || y.len() < self.x_ref.len() {
            // Not the configuration the list was built for: nothing to offer.
            return;
        }
        for &(i, j) in self.pairs.iter() {
            let (i, j) = (i as usize, j as usize);
            let (rx, ry) = geom.separation_at(gamma, x[i], y[i], x[j], y[j]);
            let r2 = rx * rx + ry * ry;
            if r2 < rc2 {
                f(i, j, rx, ry, r2);
            }
        }
    }
}
