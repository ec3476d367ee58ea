//! The host's neighbour list: the kernel's [`VerletList`] over `Vec`s that
//! grow when a configuration needs more pairs or cells than they hold, so a
//! run allocates what its particle count needs and no fixed tier.

use shearjam_kernel::{
    CapacityError, ForceField, LeesEdwards, Measurement, Neighbours, Scalar, VerletList,
};

/// Skin of the Verlet list (pairs closer than the contact distance + SKIN).
pub const SKIN: f64 = 0.3;

/// Pairs per particle a new list makes room for: a sheared state at
/// rho = 0.84 holds about 2.5 with skin 0.3, a random start up to about 4.
pub const PAIRS_PER_PARTICLE: f64 = 3.0;

/// A [`VerletList`] on `Vec`s that grows its storage on demand.
#[derive(Clone, Debug)]
pub struct HostList<S: Scalar> {
    list: VerletList<S, Vec<S>, Vec<u32>>,
}

impl<S: Scalar> HostList<S> {
    /// A list with skin [`SKIN`] sized for `n` particles in an `lx` x `ly`
    /// box with interaction range `cutoff`.
    pub fn new(n: usize, lx: f64, ly: f64, cutoff: f64) -> Self {
        let reals =
            vec![S::zero(); VerletList::<S, Vec<S>, Vec<u32>>::reals_needed(n, PAIRS_PER_PARTICLE)];
        let ints = vec![
            0u32;
            VerletList::<S, Vec<S>, Vec<u32>>::ints_needed(
                n,
                lx,
                ly,
                cutoff,
                SKIN,
                PAIRS_PER_PARTICLE
            )
        ];
        Self {
            list: VerletList::new(S::from_f64(SKIN), reals, ints),
        }
    }

    /// The kernel's list.
    pub fn inner(&self) -> &VerletList<S, Vec<S>, Vec<u32>> {
        &self.list
    }

    /// Forces a rebuild at the next use.
    pub fn invalidate(&mut self) {
        self.list.invalidate();
    }

    /// Bytes of storage held.
    pub fn storage_bytes(&self) -> usize {
        self.list.storage_bytes()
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
        })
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
        if self.list.is_current(geom, x, y, cutoff) {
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
        &self,
        geom: &LeesEdwards<S>,
        gamma: S,
        field: &ForceField<S>,
        x: &[S],
        y: &[S],
        radius: &[S],
        fx: &mut [S],
        fy: &mut [S],
    ) -> Option<Measurement<S>> {
        self.list
            .accumulate_forces(geom, gamma, field, x, y, radius, fx, fy)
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
