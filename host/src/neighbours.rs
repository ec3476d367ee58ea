//! The host's neighbour list: the kernel's [`VerletList`] and the full
//! list in [`Rows`] made from it, over `Vec`s that grow when a
//! configuration needs more pairs or cells than they hold (a run allocates
//! what its particle count needs and no fixed tier), and optionally a pool
//! of threads that share each force evaluation tile by tile.
//!
//! The rows' force loop gives the same bits on one thread and on many: the
//! tiles' pair sums are combined in tile order after the threads finish
//! (see the kernel's `rows` module), and each particle's force is made by
//! one tile alone.

use crate::dispatch;
use rayon::prelude::*;
use shearjam_kernel::{
    finish_tiles, CapacityError, Configuration, Finish, Finishing, ForceField, Forces, LeesEdwards,
    Measurement, Neighbours, Rows, Scalar, TileSums, VerletList, TILE,
};
use std::sync::Arc;

/// Skin of the Verlet list (pairs closer than the contact distance + SKIN).
pub const SKIN: f64 = 0.3;

/// Pairs per particle a new list makes room for: a sheared state at
/// rho = 0.84 holds about 2.5 with skin 0.3, a random start up to about 4.
pub const PAIRS_PER_PARTICLE: f64 = 3.0;

/// Row slots per particle a new list makes room for (2.5 pairs seen from
/// both sides, padded to the longest of 8 lanes: about 6.4).
pub const SLOTS_PER_PARTICLE: f64 = 8.0;

/// Particle counts from which a run uses [`Layout::Rows`] (and so can
/// share each evaluation among threads): below it the half list's own loop
/// is faster on one core, and an evaluation is too short for threads to
/// pay. The choice depends on N alone, so a run's bits do not depend on
/// the thread count or the machine.
pub const ROWS_FROM: usize = 16384;

/// A pool of `threads` threads, or none for one.
pub fn pool(threads: usize) -> anyhow::Result<Option<Arc<rayon::ThreadPool>>> {
    if threads <= 1 {
        return Ok(None);
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(|i| format!("shearjam-force-{i}"))
        .build()
        .map_err(|e| anyhow::anyhow!("cannot start the force threads: {e}"))?;
    Ok(Some(Arc::new(pool)))
}

/// The force loop a run of `n` particles uses.
pub fn layout_for(n: usize) -> Layout {
    if n >= ROWS_FROM {
        Layout::Rows
    } else {
        Layout::Half
    }
}

/// Which force loop the list runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// The pair pass and the gather in rows of 8 (the default; threads
    /// need it).
    Rows,
    /// The half list's own loop (the layout before the rows, kept for
    /// comparisons: `shearjam bench --layout half`).
    Half,
}

impl Layout {
    /// Its name, as `--layout` takes it.
    pub fn name(self) -> &'static str {
        match self {
            Layout::Rows => "rows",
            Layout::Half => "half",
        }
    }
}

type List<S> = VerletList<S, Vec<S>, Vec<u32>>;
type RowStore<S> = Rows<S, Vec<S>, Vec<u32>>;

/// A [`VerletList`] and its [`Rows`] on `Vec`s that grow on demand.
#[derive(Clone, Debug)]
pub struct HostList<S: Scalar> {
    list: List<S>,
    rows: RowStore<S>,
    layout: Layout,
    pool: Option<Arc<rayon::ThreadPool>>,
    isa: Option<dispatch::Isa>,
}

impl<S: Scalar> HostList<S> {
    /// A list with skin [`SKIN`] sized for `n` particles in an `lx` x `ly`
    /// box with interaction range `cutoff`, with the force loop of
    /// [`layout_for`] `n`, on this thread.
    pub fn new(n: usize, lx: f64, ly: f64, cutoff: f64) -> Self {
        Self::with_layout(n, lx, ly, cutoff, layout_for(n))
    }

    /// As [`Self::new`], with the given force loop.
    pub fn with_layout(n: usize, lx: f64, ly: f64, cutoff: f64, layout: Layout) -> Self {
        let reals = vec![S::zero(); List::<S>::reals_needed(n, PAIRS_PER_PARTICLE)];
        let ints = vec![0u32; List::<S>::ints_needed(n, lx, ly, cutoff, SKIN, PAIRS_PER_PARTICLE)];
        let (row_reals, row_ints) = match layout {
            Layout::Rows => (
                vec![S::zero(); RowStore::<S>::reals_needed(n, PAIRS_PER_PARTICLE)],
                vec![0u32; RowStore::<S>::ints_needed(n, SLOTS_PER_PARTICLE)],
            ),
            Layout::Half => (Vec::new(), Vec::new()),
        };
        Self {
            list: VerletList::new(S::from_f64(SKIN), reals, ints),
            rows: Rows::new(row_reals, row_ints),
            layout,
            pool: None,
            isa: None,
        }
    }

    /// Shares each force evaluation with `pool`'s threads (rows only; the
    /// results are bit for bit those of one thread). `None`: this thread.
    pub fn set_pool(&mut self, pool: Option<Arc<rayon::ThreadPool>>) {
        self.pool = pool;
    }

    /// Caps the instructions the rows' passes are compiled for (`None`:
    /// [`dispatch::level`]), as `isa` of [`dispatch::step_at`] does for the
    /// rest of the step; for comparisons and tests.
    pub fn set_isa(&mut self, isa: Option<dispatch::Isa>) {
        self.isa = isa;
    }

    /// Threads an evaluation runs on.
    pub fn threads(&self) -> usize {
        match (&self.pool, self.layout) {
            (Some(p), Layout::Rows) => p.current_num_threads(),
            _ => 1,
        }
    }

    /// The force loop.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// The kernel's list.
    pub fn inner(&self) -> &VerletList<S, Vec<S>, Vec<u32>> {
        &self.list
    }

    /// The rows (empty for [`Layout::Half`]).
    pub fn rows(&self) -> &Rows<S, Vec<S>, Vec<u32>> {
        &self.rows
    }

    /// Useful pair terms over computed ones in the force loop (1 for the
    /// half list, which computes each listed pair once).
    pub fn pair_efficiency(&self) -> f64 {
        match self.layout {
            Layout::Rows => self.rows.pair_efficiency(),
            Layout::Half => 1.0,
        }
    }

    /// Forces a rebuild at the next use.
    pub fn invalidate(&mut self) {
        self.list.invalidate();
        self.rows.invalidate();
    }

    /// Bytes of storage held.
    pub fn storage_bytes(&self) -> usize {
        self.list.storage_bytes() + self.rows.storage_bytes()
    }

    #[inline(never)]
    fn rebuild_slow(
        &mut self,
        geom: &LeesEdwards<S>,
        x: &[S],
        y: &[S],
        radius: &[S],
        cutoff: S,
    ) -> Result<(), CapacityError> {
        self.with_growth(x.len().min(y.len()), |l| {
            l.rebuild(geom, x, y, radius, cutoff)
        })?;
        self.rows_from_list()
    }

    /// Makes the rows from the list, growing their storage as needed.
    fn rows_from_list(&mut self) -> Result<(), CapacityError> {
        if self.layout == Layout::Half || self.rows.is_from(&self.list) {
            return Ok(());
        }
        for _ in 0..64 {
            match self.rows.build_from(&self.list) {
                Err(CapacityError::TooManyPairs { .. })
                | Err(CapacityError::TooManyParticles { .. }) => {
                    let placeholder = Rows::new(Vec::new(), Vec::new());
                    let (mut reals, mut ints) =
                        std::mem::replace(&mut self.rows, placeholder).into_storage();
                    let n = self.list.particles();
                    let pairs = self.list.pairs();
                    let reals_len = (2 * pairs + 2).max(reals.len());
                    reals.resize(reals_len, S::zero());
                    let bigger = (ints.len() + ints.len() / 2).max(ints.len() + 2 * n + 64);
                    ints.resize(bigger, 0);
                    self.rows = Rows::new(reals, ints);
                }
                other => return other,
            }
        }
        self.rows.build_from(&self.list)
    }

    fn grow(&mut self, n: usize) {
        let skin = self.list.skin();
        let placeholder = VerletList::new(skin, Vec::new(), Vec::new());
        let (mut reals, mut ints) = std::mem::replace(&mut self.list, placeholder).into_storage();
        let bigger = (ints.len() + ints.len() / 2).max(ints.len() + 2 * n + 64);
        ints.resize(bigger, 0);
        // Room for as many contact distances as pairs.
        let reals_len = (2 * n + bigger / 2).max(reals.len() + reals.len() / 2);
        reals.resize(reals_len, S::zero());
        self.list = VerletList::new(skin, reals, ints);
    }
}

impl<S: Scalar> HostList<S> {
    /// Runs `build` (a rebuild), growing the storage by half
    /// and retrying on a capacity error: a handful of times at most, and
    /// only when the pair count first exceeds what was allotted.
    fn with_growth(
        &mut self,
        n: usize,
        mut build: impl FnMut(&mut VerletList<S, Vec<S>, Vec<u32>>) -> Result<(), CapacityError>,
    ) -> Result<(), CapacityError> {
        for _ in 0..64 {
            match build(&mut self.list) {
                Err(CapacityError::TooManyPairs { .. })
                | Err(CapacityError::TooManyCells { .. })
                | Err(CapacityError::TooManyParticles { .. })
                    if n <= (u32::MAX / 2) as usize =>
                {
                    self.grow(n)
                }
                other => return other,
            }
        }
        build(&mut self.list)
    }

    /// The two passes shared among the pool's threads: the pair pass tile
    /// by tile, then the gather tile by tile, each tile on whichever thread
    /// takes it (compiled for this CPU's instructions) and finished there
    /// (`then`, with the tile's stretches of its arrays); the tiles' sums
    /// and parts are combined in tile order afterwards, so the bits are
    /// those of [`shearjam_kernel::two_pass_then`] on one thread.
    fn two_pass_tiles<F: Finish<S>>(
        &mut self,
        pool: Option<&rayon::ThreadPool>,
        at: Configuration<'_, S>,
        field: &ForceField<S>,
        forces: Forces<'_, S>,
        then: Finishing<'_, S, F>,
    ) -> Option<(Measurement<S>, F::Part)> {
        let isa = self.isa.unwrap_or_else(dispatch::level);
        let (list, rows) = (&self.list, &mut self.rows);
        let n = list.particles();
        if !rows.can_run(list, at, &forces) {
            return None;
        }
        let Forces { fx, fy } = forces;
        let Finishing { finish, a, b } = then;
        let tiles = list.tiles(TILE);
        let mut sums = vec![TileSums::default(); tiles];
        let mut parts = vec![finish.empty(); tiles];
        let gather = field.forces || field.observables;
        // Both passes in one hand-over to the pool (each hand-over wakes its
        // threads: about 60 us on this project's VM).
        let mut both = |par: bool| {
            {
                let (mut pfx, mut pfy) = rows.pair_force_buffers();
                let mut jobs = Vec::with_capacity(tiles);
                let mut offset = 0;
                for (t, s) in sums.iter_mut().enumerate() {
                    let range = list.tile_pairs(t, TILE);
                    let len = range.end - range.start;
                    debug_assert_eq!(range.start, offset);
                    let (tx, rest_x) = std::mem::take(&mut pfx).split_at_mut(len);
                    let (ty, rest_y) = std::mem::take(&mut pfy).split_at_mut(len);
                    (pfx, pfy) = (rest_x, rest_y);
                    offset += len;
                    jobs.push((range, Forces { fx: tx, fy: ty }, s));
                }
                let job =
                    |(range, out, s): (std::ops::Range<usize>, Forces<S>, &mut TileSums<S>)| {
                        *s = dispatch::pair_tile_at(isa, list, at, field, range, out);
                    };
                if par {
                    jobs.into_par_iter().for_each(job);
                } else {
                    jobs.into_iter().for_each(job);
                }
            }
            if gather {
                let rows = &*rows;
                let mut jobs = Vec::with_capacity(tiles);
                let (mut fx, mut fy) = (&mut fx[..n], &mut fy[..n]);
                let (mut a, mut b) = (&mut a[..], &mut b[..]);
                // Each tile's stretch of the four arrays (an empty stretch
                // past the end of a short one).
                fn cut<'a, T>(v: &mut &'a mut [T]) -> &'a mut [T] {
                    let len = v.len().min(TILE);
                    let (head, rest) = std::mem::take(v).split_at_mut(len);
                    *v = rest;
                    head
                }
                for (t, part) in parts.iter_mut().enumerate() {
                    let stretch = (cut(&mut fx), cut(&mut fy), cut(&mut a), cut(&mut b));
                    jobs.push((t, stretch, part));
                }
                type Stretch<'a, S> = (&'a mut [S], &'a mut [S], &'a mut [S], &'a mut [S]);
                let job = |(t, (fx, fy, a, b), part): (usize, Stretch<S>, &mut F::Part)| {
                    let then = Finishing { finish, a, b };
                    *part = dispatch::gather_tile_at(isa, rows, t, Forces { fx, fy }, then);
                };
                if par {
                    jobs.into_par_iter().for_each(job);
                } else {
                    jobs.into_iter().for_each(job);
                }
            }
        };
        match pool {
            Some(pool) => pool.install(|| both(true)),
            None => both(false),
        }
        let mut total = TileSums::default();
        for s in &sums {
            total.add(s);
        }
        let mut done = finish.empty();
        if gather {
            for p in &parts {
                finish.combine(&mut done, p);
            }
        }
        Some((total.finish(), done))
    }
}

impl<S: Scalar> Neighbours<S> for HostList<S> {
    #[inline(always)]
    fn rebuild(
        &mut self,
        geom: &LeesEdwards<S>,
        x: &[S],
        y: &[S],
        radius: &[S],
        cutoff: S,
    ) -> Result<(), CapacityError> {
        // The common case, inlined into the step: the list is still good.
        if self.list.is_current(geom, x, y, cutoff)
            && (self.layout == Layout::Half || self.rows.is_from(&self.list))
        {
            return Ok(());
        }
        self.rebuild_slow(geom, x, y, radius, cutoff)
    }

    #[inline(always)]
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
        // The caller zeroed the forces: the half list adds into them
        // directly (`accumulate_then` would zero them again).
        if self.layout == Layout::Half {
            return self.list.accumulate_forces(at, field, forces);
        }
        self.accumulate_then(at, field, forces, Finishing::none())
            .map(|(m, ())| m)
    }

    #[inline(always)]
    fn accumulate_then<F: Finish<S>>(
        &mut self,
        at: Configuration<'_, S>,
        field: &ForceField<S>,
        mut forces: Forces<'_, S>,
        then: Finishing<'_, S, F>,
    ) -> Option<(Measurement<S>, F::Part)> {
        match self.layout {
            Layout::Half => {
                forces.fx.fill(S::zero());
                forces.fy.fill(S::zero());
                let m = self.list.accumulate_forces(at, field, forces.reborrow())?;
                Some((m, finish_tiles(forces, then)))
            }
            Layout::Rows => {
                let pool = self.pool.clone();
                let pool = pool
                    .as_deref()
                    .filter(|p| self.list.tiles(TILE) > 1 && p.current_num_threads() > 1);
                self.two_pass_tiles(pool, at, field, forces, then)
            }
        }
    }
}

/// Renumbers particles in cell order (rows of cells of side about 1.7, the
/// list's cut-off plus skin, column by column within a row), so that
/// particles near in space are near in memory: the force loop then reads
/// memory almost in order, and its cost per particle does not grow with N.
/// Reduced coordinates do not move under affine shear, so the order lasts.
pub fn spatial_sort(lx: f64, ly: f64, x: &mut [f64], y: &mut [f64], radius: &mut [f64]) {
    let n = x.len().min(y.len()).min(radius.len());
    let h = 1.7;
    let ncx = ((lx / h).floor() as usize).max(1);
    let ncy = ((ly / h).floor() as usize).max(1);
    let cell =
        |v: f64, l: f64, k: usize| (((v / l).rem_euclid(1.0) * k as f64) as usize).min(k - 1);
    let mut order: Vec<usize> = (0..n).collect();
    // Boustrophedon columns: a row is walked left to right, the next right
    // to left, so consecutive cells always touch.
    let key = |i: usize| {
        let (cx, cy) = (cell(x[i], lx, ncx), cell(y[i], ly, ncy));
        let cx = if cy % 2 == 0 { cx } else { ncx - 1 - cx };
        (cy, cx, i)
    };
    order.sort_by_key(|&i| key(i));
    let permute = |v: &mut [f64]| {
        let old = v[..n].to_vec();
        for (k, &i) in order.iter().enumerate() {
            v[k] = old[i];
        }
    };
    permute(x);
    permute(y);
    permute(radius);
}
