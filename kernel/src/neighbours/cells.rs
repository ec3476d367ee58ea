//! A cell list for sheared boxes with fixed, inline storage, and the cell
//! helpers the Verlet list's build shares.
//!
//! Cells live in reduced coordinates, which are periodic in x and y
//! independently whatever the strain, so the grid never has to be rebuilt for
//! the strain alone. Only the stencil depends on it: a pair closer than the
//! cut-off `rc` in the lab has `|dy| < rc` and a reduced `|dx| < rc (1 + |gamma|)`,
//! so the stencil spans one row up and down and `ceil(rc (1 + |gamma|) / h_x)`
//! columns either side (all columns, once each, when that covers the box).
//!
//! Storage is fixed: `MAX_CELLS` cells of `CELL_CAP` particle indices each, as
//! heapless vectors inside the struct, so the caller decides where it lives (a
//! `static`, the stack, or a `Box` on a host). Overflow is an error value.

use super::Neighbours;
use crate::error::CapacityError;
use crate::geometry::LeesEdwards;
use crate::scalar::Scalar;

/// A cell list with `MAX_CELLS` cells of at most `CELL_CAP` particles.
///
/// At rho = 0.84 a cell of side 1.4 holds about 1.4 particles on average and
/// rarely more than 8 in a random start; `CELL_CAP = 16` is a safe choice.
#[derive(Clone, Debug)]
pub struct CellList<const MAX_CELLS: usize, const CELL_CAP: usize> {
    ncx: usize,
    ncy: usize,
    cells: heapless::Vec<heapless::Vec<u32, CELL_CAP>, MAX_CELLS>,
}

impl<const MAX_CELLS: usize, const CELL_CAP: usize> Default for CellList<MAX_CELLS, CELL_CAP> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const MAX_CELLS: usize, const CELL_CAP: usize> CellList<MAX_CELLS, CELL_CAP> {
    /// An empty cell list (no allocation; the storage is inline).
    pub const fn new() -> Self {
        Self {
            ncx: 0,
            ncy: 0,
            cells: heapless::Vec::new(),
        }
    }

    /// The grid of the last rebuild, `(columns, rows)`.
    pub fn grid(&self) -> (usize, usize) {
        (self.ncx, self.ncy)
    }

    /// The particle indices in cell `(cx, cy)`.
    pub fn cell(&self, cx: usize, cy: usize) -> &[u32] {
        self.cells
            .get(cy * self.ncx + cx)
            .map(|c| c.as_slice())
            .unwrap_or(&[])
    }
}

/// How many cells of side at least `h` fit along a side `l`: at least one,
/// at most `u32::MAX / 2`, with a hair of margin so that rounding never makes
/// a cell thinner than `h`.
pub(crate) fn cells_along(l: f64, h: f64) -> usize {
    let k = libm::floor(l / (h * (1.0 + 1e-9)));
    if k >= 1.0 {
        if k > (u32::MAX / 2) as f64 {
            (u32::MAX / 2) as usize
        } else {
            k as usize
        }
    } else {
        1
    }
}

#[inline(always)]
pub(crate) fn cell_index(v: f64, inv_h: f64, n: usize) -> usize {
    let c = v * inv_h;
    if c >= 0.0 {
        let c = c as usize;
        if c >= n {
            n - 1
        } else {
            c
        }
    } else {
        0
    }
}

/// The cells around a cell that may hold a partner closer than `reach` at
/// strain `gamma`, in an `ncx` x `ncy` grid over a box of width `lx`: one
/// row either side, and as many columns as a reduced x separation of up to
/// `reach (1 + |gamma|)` needs, each cell at most once.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Stencil {
    ncx: usize,
    ncy: usize,
    x0: usize,
    nx: usize,
    y0: usize,
    ny: usize,
}

impl Stencil {
    pub(crate) fn new(lx: f64, ncx: usize, ncy: usize, reach: f64, gamma: f64) -> Self {
        let hx = lx / ncx as f64;
        let widened = reach * (1.0 + libm::fabs(gamma));
        let kx_f = libm::ceil(widened / hx * (1.0 + 1e-9));
        let kx = if kx_f < ncx as f64 {
            kx_f as usize
        } else {
            ncx
        };
        let ((x0, nx), (y0, ny)) = (stencil(kx, ncx), stencil(1, ncy));
        Self {
            ncx,
            ncy,
            x0,
            nx,
            y0,
            ny,
        }
    }

    /// The indices (`row * ncx + column`) of the cells around cell
    /// `(cx, cy)`, row by row; stepped with a wrap, no `%` per cell.
    #[inline(always)]
    pub(crate) fn around(&self, cx: usize, cy: usize) -> impl Iterator<Item = usize> + '_ {
        let wrap = |v: usize, n: usize| if v >= n { v - n } else { v };
        let (row0, col0) = ((cy + self.y0) % self.ncy, (cx + self.x0) % self.ncx);
        (0..self.ny).flat_map(move |dr| {
            let row = wrap(row0 + dr, self.ncy);
            (0..self.nx).map(move |dc| row * self.ncx + wrap(col0 + dc, self.ncx))
        })
    }
}

/// The offsets of a stencil `-k..=k` over `n` periodic cells, as a start and a
/// count such that each cell is visited at most once.
#[inline(always)]
pub(crate) fn stencil(k: usize, n: usize) -> (usize, usize) {
    if k.saturating_mul(2).saturating_add(1) >= n {
        (0, n)
    } else {
        (n - k, 2 * k + 1)
    }
}

impl<S: Scalar, const MAX_CELLS: usize, const CELL_CAP: usize> Neighbours<S>
    for CellList<MAX_CELLS, CELL_CAP>
{
    fn rebuild(
        &mut self,
        geom: &LeesEdwards<S>,
        x: &[S],
        y: &[S],
        _radius: &[S],
        cutoff: S,
    ) -> Result<(), CapacityError> {
        let n = x.len().min(y.len());
        if n > u32::MAX as usize {
            self.ncx = 0;
            self.ncy = 0;
            return Err(CapacityError::TooManyParticles {
                n,
                capacity: u32::MAX as usize,
            });
        }
        let (lx, ly, rc) = (geom.lx().to_f64(), geom.ly().to_f64(), cutoff.to_f64());
        let ncx = cells_along(lx, rc);
        let ncy = cells_along(ly, rc);
        let needed = ncx.saturating_mul(ncy);
        if needed > MAX_CELLS {
            self.ncx = 0;
            self.ncy = 0;
            return Err(CapacityError::TooManyCells {
                needed,
                capacity: MAX_CELLS,
            });
        }
        self.ncx = ncx;
        self.ncy = ncy;
        self.cells.truncate(needed);
        for c in self.cells.iter_mut() {
            c.clear();
        }
        while self.cells.len() < needed {
            // Cannot fail: needed <= MAX_CELLS was checked above.
            let _ = self.cells.push(heapless::Vec::new());
        }
        let (inv_hx, inv_hy) = (ncx as f64 / lx, ncy as f64 / ly);
        for i in 0..n {
            let cx = cell_index(geom.wrap_x(x[i]).to_f64(), inv_hx, ncx);
            let cy = cell_index(geom.wrap_y(y[i]).to_f64(), inv_hy, ncy);
            let cell = cy * ncx + cx;
            if self.cells[cell].push(i as u32).is_err() {
                self.ncx = 0;
                self.ncy = 0;
                return Err(CapacityError::CellFull {
                    cell,
                    capacity: CELL_CAP,
                });
            }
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
        mut f: F,
    ) {
        let (ncx, ncy) = (self.ncx, self.ncy);
        if ncx == 0 || ncy == 0 {
            return;
        }
        let rc2 = cutoff * cutoff;
        let st = Stencil::new(
            geom.lx().to_f64(),
            ncx,
            ncy,
            cutoff.to_f64(),
            gamma.to_f64(),
        );
        for cy in 0..ncy {
            for cx in 0..ncx {
                for &i in self.cells[cy * ncx + cx].iter() {
                    let i = i as usize;
                    let (xi, yi) = (x[i], y[i]);
                    for c in st.around(cx, cy) {
                        for &j in self.cells[c].iter() {
                            let j = j as usize;
                            if j <= i {
                                continue;
                            }
                            let (rx, ry) = geom.separation_at(gamma, xi, yi, x[j], y[j]);
                            let r2 = rx * rx + ry * ry;
                            if r2 < rc2 {
                                f(i, j, rx, ry, r2);
                            }
                        }
                    }
                }
            }
        }
    }
}
