//! A foreign simulator driving the kernel: what another code must provide to
//! use shearjam's force evaluation and step, and nothing more.
//!
//! The foreign code ("granule") keeps its particles as an array of structs
//! with fields of its own (an id, a colour, the last force, the distance
//! travelled) and has its own neighbour structure, [`StripList`]: horizontal
//! strips of height at least the cut-off plus a skin, searched with the
//! kernel's Lees-Edwards minimum image. It implements the kernel's
//! [`Neighbours`] trait (two methods: `rebuild` and `for_each_pair`).
//!
//! What the kernel needs from it:
//! - reduced coordinates `(x, y)` in `[0, Lx) x [0, Ly)` and radii,
//! - the box and strain as a [`LeesEdwards`] value, kept between steps (it
//!   carries the remap count, so the total strain stays exact),
//! - a [`Neighbours`] implementation,
//! - scratch storage: the kernel's [`System`] works on structure-of-arrays
//!   slices (`x`, `y`, `radius`, and `WORK_PER_PARTICLE` scalars of work per
//!   particle), so an array-of-structs code copies its coordinates in before
//!   and out after each call ([`Adapter`]). That is the one copy the kernel's
//!   API forces: 3N scalars in, 2N out per step, plus the O(N) validation of
//!   `System::new`; the force loops themselves are the kernel's.
//!
//! The run is checked against the kernel's own run of the same start on
//! plain arrays with [`BruteForce`]: the foreign neighbour structure offers
//! the contacts in the same `(i, j)` order, so every coordinate, the strain
//! and every energy agree bit for bit, through a remap of the strain.
//!
//! `cargo run -p shearjam-kernel --example foreign` prints the comparison;
//! `cargo test -p shearjam-kernel --example foreign` runs it as a test (CI).

use rand_core::SeedableRng;
use shearjam_kernel::{
    bidisperse_disk_area, box_for_density, random_positions, BruteForce, CapacityError,
    KernelError, LeesEdwards, Measurement, Neighbours, Params, Species, StepReport, System,
    WORK_PER_PARTICLE,
};

/// The foreign code's particle: its own layout, with fields the kernel never
/// sees.
#[derive(Clone, Debug, PartialEq)]
pub struct Grain {
    /// The foreign code's identifier.
    pub id: u32,
    /// Reduced coordinates (lab position `(x + gamma y, y)`).
    pub pos: [f64; 2],
    /// Radius.
    pub radius: f64,
    /// The lab force of the last force evaluation.
    pub force: [f64; 2],
    /// A display colour.
    pub colour: [u8; 3],
    /// Reduced distance travelled, summed over steps.
    pub travelled: f64,
}

/// The foreign neighbour structure: particles binned into horizontal strips
/// of height at least `cutoff + skin`; candidate pairs come from a strip and
/// the one above it (periodically), along the whole strip, so the strain
/// never matters for the search. Pairs within `cutoff + skin` at the
/// rebuild are kept, sorted by `(i, j)`.
#[derive(Clone, Debug, Default)]
pub struct StripList {
    skin: f64,
    strips: Vec<Vec<usize>>,
    pairs: Vec<(usize, usize)>,
    /// Rebuilds so far.
    pub rebuilds: u64,
}

impl StripList {
    /// An empty list with the given skin.
    pub fn new(skin: f64) -> Self {
        Self {
            skin,
            ..Self::default()
        }
    }
}

impl Neighbours<f64> for StripList {
    fn rebuild(
        &mut self,
        geom: &LeesEdwards<f64>,
        x: &[f64],
        y: &[f64],
        _radius: &[f64],
        cutoff: f64,
    ) -> Result<(), CapacityError> {
        // Rebuilt at every call: the kernel calls this before each force
        // evaluation, and a cheap structure need not track displacements.
        self.rebuilds += 1;
        let reach = cutoff + self.skin;
        let nstrips = ((geom.ly() / reach).floor() as usize).max(1);
        self.strips.clear();
        self.strips.resize(nstrips, Vec::new());
        for (i, &yi) in y.iter().enumerate() {
            let s = ((geom.wrap_y(yi) / geom.ly() * nstrips as f64) as usize).min(nstrips - 1);
            self.strips[s].push(i);
        }
        self.pairs.clear();
        let add = |i: usize, j: usize, pairs: &mut Vec<(usize, usize)>| {
            let (rx, ry) = geom.separation(x[i], y[i], x[j], y[j]);
            if rx * rx + ry * ry < reach * reach {
                pairs.push((i.min(j), i.max(j)));
            }
        };
        for s in 0..nstrips {
            let strip = &self.strips[s];
            for (a, &i) in strip.iter().enumerate() {
                for &j in &strip[a + 1..] {
                    add(i, j, &mut self.pairs);
                }
            }
            // The strip above, once per pair of strips (one or two strips
            // are all neighbours of each other).
            let up = (s + 1) % nstrips;
            if nstrips > 2 || (nstrips == 2 && s == 0) {
                for &i in strip {
                    for &j in &self.strips[up] {
                        add(i, j, &mut self.pairs);
                    }
                }
            }
        }
        // The kernel sums forces in the order the pairs come: (i, j) order
        // makes it the brute-force order, so the bits agree.
        self.pairs.sort_unstable();
        Ok(())
    }

    fn for_each_pair<F: FnMut(usize, usize, f64, f64, f64)>(
        &self,
        geom: &LeesEdwards<f64>,
        gamma: f64,
        x: &[f64],
        y: &[f64],
        cutoff: f64,
        mut f: F,
    ) {
        for &(i, j) in &self.pairs {
            let (rx, ry) = geom.separation_at(gamma, x[i], y[i], x[j], y[j]);
            let r2 = rx * rx + ry * ry;
            if r2 < cutoff * cutoff {
                f(i, j, rx, ry, r2);
            }
        }
    }
}

/// The structure-of-arrays scratch the kernel's `System` works on, and the
/// copies in and out of the foreign storage.
#[derive(Clone, Debug, Default)]
pub struct Adapter {
    x: Vec<f64>,
    y: Vec<f64>,
    r: Vec<f64>,
    work: Vec<f64>,
}

impl Adapter {
    fn gather(&mut self, grains: &[Grain]) {
        let n = grains.len();
        self.x.clear();
        self.y.clear();
        self.r.clear();
        self.x.extend(grains.iter().map(|g| g.pos[0]));
        self.y.extend(grains.iter().map(|g| g.pos[1]));
        self.r.extend(grains.iter().map(|g| g.radius));
        self.work.resize(WORK_PER_PARTICLE * n, 0.0);
    }

    fn system(
        &mut self,
        geom: LeesEdwards<f64>,
        params: Params<f64>,
    ) -> Result<System<f64, &mut [f64]>, KernelError> {
        Ok(System::new(
            geom,
            params,
            &mut self.x[..],
            &mut self.y[..],
            &mut self.r[..],
            &mut self.work[..],
        )?)
    }

    /// The kernel's force evaluation on the foreign storage: fills each
    /// grain's `force` and returns the pair sums.
    pub fn measure<N: Neighbours<f64>>(
        &mut self,
        grains: &mut [Grain],
        geom: LeesEdwards<f64>,
        params: Params<f64>,
        nb: &mut N,
    ) -> Result<Measurement<f64>, KernelError> {
        self.gather(grains);
        let mut sys = self.system(geom, params)?;
        let m = sys.measure(nb)?;
        let (fx, fy) = sys.buffers();
        for ((g, &a), &b) in grains.iter_mut().zip(fx).zip(fy) {
            g.force = [a, b];
        }
        Ok(m)
    }

    /// One kernel step on the foreign storage; `geom` (strain and remap
    /// count) is advanced in place.
    pub fn step<N: Neighbours<f64>>(
        &mut self,
        grains: &mut [Grain],
        geom: &mut LeesEdwards<f64>,
        params: Params<f64>,
        nb: &mut N,
        dt: f64,
    ) -> Result<StepReport<f64>, KernelError> {
        self.gather(grains);
        let mut sys = self.system(*geom, params)?;
        let report = sys.step(nb, dt)?;
        *geom = *sys.geometry();
        for (i, g) in grains.iter_mut().enumerate() {
            let (dx, dy) = (self.x[i] - g.pos[0], self.y[i] - g.pos[1]);
            g.travelled += (dx * dx + dy * dy).sqrt();
            g.pos = [self.x[i], self.y[i]];
        }
        Ok(report)
    }
}

/// The start both runs share: `n` paper disks at packing fraction `rho`,
/// strain `gamma`, positions from a seeded generator.
fn start(n: usize, rho: f64, gamma: f64, seed: u64) -> (LeesEdwards<f64>, Vec<f64>, Vec<f64>) {
    let (lx, ly) = box_for_density(bidisperse_disk_area(n), rho, 1.0);
    let geom = LeesEdwards::new(lx, ly, gamma).expect("a valid box");
    let (mut x, mut y) = (vec![0.0; n], vec![0.0; n]);
    random_positions(
        &mut rand_pcg::Pcg64::seed_from_u64(seed),
        &geom,
        &mut x,
        &mut y,
    );
    (geom, x, y)
}

/// What the comparison found.
#[derive(Debug)]
pub struct Comparison {
    /// Steps run.
    pub steps: usize,
    /// Coordinates, strains or energies that differ in any bit.
    pub differing: usize,
    /// Remaps of the strain during the run.
    pub remaps: i64,
    /// Total strain at the end.
    pub strain: f64,
    /// Energy at the start of the last step.
    pub energy: f64,
    /// Rebuilds of the foreign neighbour structure.
    pub rebuilds: u64,
}

/// Runs the foreign simulator and the kernel's own brute-force run of the
/// same start for `steps` steps and counts the bits that differ.
pub fn compare(steps: usize) -> Result<Comparison, KernelError> {
    const N: usize = 64;
    // Started just below the remap boundary (the window is +-0.5 for a
    // square box), so that the run crosses it.
    let (geom0, x0, y0) = start(N, 0.80, 0.49, 7);
    let params = Params::stress(1e-2);
    let dt = 0.02;

    // The foreign code's storage, with its own fields.
    let mut grains: Vec<Grain> = (0..N)
        .map(|i| Grain {
            id: 1000 + i as u32,
            pos: [x0[i], y0[i]],
            radius: Species::bidisperse(i, N).radius(),
            force: [0.0; 2],
            colour: [(i * 4) as u8, 128, 255],
            travelled: 0.0,
        })
        .collect();
    let mut geom = geom0;
    let mut strips = StripList::new(0.3);
    let mut adapter = Adapter::default();

    // The kernel's own run: plain arrays and brute force.
    let (mut x, mut y) = (x0.clone(), y0.clone());
    let mut r: Vec<f64> = grains.iter().map(|g| g.radius).collect();
    let mut work = vec![0.0; WORK_PER_PARTICLE * N];
    let mut sys = System::new(
        geom0,
        params,
        &mut x[..],
        &mut y[..],
        &mut r[..],
        &mut work[..],
    )?;
    let mut brute = BruteForce;

    let differ = |a: f64, b: f64| usize::from(a.to_bits() != b.to_bits());
    let mut differing = 0;
    let mut energy = 0.0;
    // Forces first, through the foreign storage, against the kernel's.
    let m = adapter.measure(&mut grains, geom, params, &mut strips)?;
    let m_ref = sys.measure(&mut brute)?;
    differing += differ(m.energy, m_ref.energy) + differ(m.du_dgamma, m_ref.du_dgamma);
    let (fx, fy) = sys.buffers();
    for (g, (&a, &b)) in grains.iter().zip(fx.iter().zip(fy)) {
        differing += differ(g.force[0], a) + differ(g.force[1], b);
    }
    for _ in 0..steps {
        let a = adapter.step(&mut grains, &mut geom, params, &mut strips, dt)?;
        let b = sys.step(&mut brute, dt)?;
        differing += differ(a.energy, b.energy) + differ(a.gamma_dot, b.gamma_dot);
        differing += differ(geom.gamma(), sys.geometry().gamma());
        differing += usize::from(geom.remaps() != sys.geometry().remaps());
        for (g, (&xi, &yi)) in grains.iter().zip(sys.x().iter().zip(sys.y())) {
            differing += differ(g.pos[0], xi) + differ(g.pos[1], yi);
        }
        energy = a.energy;
    }
    Ok(Comparison {
        steps,
        differing,
        remaps: geom.remaps(),
        strain: geom.total_strain(),
        energy,
        rebuilds: strips.rebuilds,
    })
}

#[cfg_attr(test, allow(dead_code))]
fn main() {
    let c = compare(400).expect("the runs are valid");
    println!(
        "foreign simulator vs the kernel's brute-force run: {} steps, {} differing values, \
         {} remaps, total strain {:.6}, energy {:.6e}, {} strip-list rebuilds",
        c.steps, c.differing, c.remaps, c.strain, c.energy, c.rebuilds
    );
    assert_eq!(c.differing, 0, "the foreign run must match bit for bit");
    assert!(c.remaps >= 1, "the run must cross the remap boundary");
}

#[cfg(test)]
mod tests {
    #[test]
    fn foreign_storage_and_neighbours_match_the_kernel_bit_for_bit() {
        let c = super::compare(400).unwrap();
        assert_eq!(c.differing, 0, "{c:?}");
        // The comparison must have seen a remap and contacts, or it shows
        // little.
        assert!(c.remaps >= 1, "{c:?}");
        assert!(c.energy > 0.0, "{c:?}");
    }
}
