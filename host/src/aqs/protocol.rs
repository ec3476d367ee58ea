//! Athermal quasistatic shear of one packing: a random start minimised at
//! zero strain, then strain steps, each an affine step of the Lees-Edwards
//! box followed by a FIRE minimisation at the new fixed strain.
//!
//! The affine step is the kernel's geometry alone (`docs/model.md`): the
//! reduced coordinates stay, the working strain grows by `dgamma`, so every
//! lab position `(x + gamma y, y)` moves with the imposed shear; when the
//! working strain leaves its window it is remapped, which moves no lab
//! position. Step `k`'s working strain is computed from `k dgamma` and the
//! remap count (not summed step by step), so the strain of a long run does
//! not drift from `k dgamma`.
//!
//! A state between steps is its reduced positions, its working strain and
//! remap count and its rows: FIRE starts every minimisation from zero
//! velocities and each minimisation builds its own neighbour list, so a
//! state read back from a checkpoint continues to the same bits.

use crate::neighbours::HostList;
use anyhow::{anyhow, Result};
use rand_core::SeedableRng;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use shearjam_kernel::{
    bidisperse_disk_area, bidisperse_radii, box_for_density, random_positions, Fire, FireParams,
    LeesEdwards, Params, Stop, System, FIRE_WORK_PER_PARTICLE, WORK_PER_PARTICLE,
};

/// What the shear is asked to do (validated by the command).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Protocol {
    /// Particles.
    pub n: usize,
    /// The packing fraction.
    pub phi: f64,
    /// The random start's seed.
    pub seed: u64,
    /// The strain step.
    pub dgamma: f64,
    /// The total strain.
    pub strain: f64,
    /// The strain after which the stress is averaged (the yield stress).
    pub transient: f64,
    /// FIRE converges when `max |F_i|` is at most this and the rms force
    /// at most [`Self::rms_force`].
    pub max_force: f64,
    /// The rms force bound.
    pub rms_force: f64,
    /// FIRE iterations per minimisation.
    pub max_steps: u64,
    /// Strain steps between checkpoints.
    pub checkpoint_every: u64,
}

impl Protocol {
    /// The strain steps to the total strain: `strain / dgamma`, rounded.
    pub fn steps(&self) -> u64 {
        (self.strain / self.dgamma).round() as u64
    }
}

/// One minimised state along the shear (a row of `aqs.csv`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Strain steps made (0: the start, minimised at zero strain).
    pub step: u64,
    /// The total strain `remaps Lx/Ly + gamma`.
    pub strain: f64,
    /// The shear stress `p_xy = (1/A) dU/dgamma` (the kernel's, as `run`
    /// reports it: positive when it resists positive shear).
    pub p_xy: f64,
    /// The virial pressure.
    pub pressure: f64,
    /// `U/N` after the minimisation.
    pub energy: f64,
    /// `U/N` after the affine step, before the minimisation.
    pub energy_affine: f64,
    /// Overlapping pairs.
    pub contacts: u32,
    /// FIRE iterations of the minimisation.
    pub fire_steps: u64,
    /// Why FIRE stopped (`forces`, `step-cap`, `stuck`).
    pub fire_stop: String,
    /// The largest force left.
    pub max_force: f64,
}

/// A packing under quasistatic shear, between two strain steps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Shear {
    /// The box side along the flow.
    pub lx: f64,
    /// The box side along the gradient.
    pub ly: f64,
    /// Reduced x coordinates, in `[0, Lx)`.
    pub x: Vec<f64>,
    /// Reduced y coordinates, in `[0, Ly)`.
    pub y: Vec<f64>,
    /// Radii (0.5 and 0.7).
    pub radius: Vec<f64>,
    /// The working strain, in the remap window.
    pub gamma: f64,
    /// Remaps so far.
    pub remaps: i64,
    /// Every state so far, the start first.
    pub rows: Vec<Row>,
}

impl Shear {
    /// The random start of `p`: `n` disks at random positions in the box of
    /// packing fraction `phi`, minimised at zero strain (row 0).
    ///
    /// # Errors
    /// A failure of the kernel (a box too small for the cut-off, which the
    /// command's ranges rule out).
    pub fn start(p: &Protocol) -> Result<Self> {
        let n = p.n;
        let (lx, ly) = box_for_density(bidisperse_disk_area(n), p.phi, 1.0);
        let geom = LeesEdwards::new(lx, ly, 0.0).map_err(|e| anyhow!("{e}"))?;
        let (mut x, mut y, mut radius) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        random_positions(&mut Pcg64::seed_from_u64(p.seed), &geom, &mut x, &mut y);
        bidisperse_radii(&mut radius);
        let mut s = Self {
            lx,
            ly,
            x,
            y,
            radius,
            gamma: 0.0,
            remaps: 0,
            rows: Vec::new(),
        };
        let row = s.minimise(p, 0)?;
        s.rows.push(row);
        Ok(s)
    }

    /// Strain steps made.
    pub fn step(&self) -> u64 {
        self.rows.last().map_or(0, |r| r.step)
    }

    /// The affine step to step `k`'s strain `k dgamma`: the working strain
    /// set from it (the reduced positions stay), remapped into its window
    /// when it leaves it.
    pub fn strain_to(&mut self, k: u64, dgamma: f64) -> Result<()> {
        let period = self.lx / self.ly;
        let gamma = k as f64 * dgamma - self.remaps as f64 * period;
        let mut geom = LeesEdwards::new(self.lx, self.ly, gamma).map_err(|e| anyhow!("{e}"))?;
        let removed = geom.remap(&mut self.x, &self.y);
        self.remaps += i64::from(removed);
        self.gamma = geom.gamma();
        Ok(())
    }

    /// One strain step: the affine step, then the minimisation at the new
    /// strain; its row is kept and returned.
    ///
    /// # Errors
    /// As [`Self::start`].
    pub fn advance(&mut self, p: &Protocol) -> Result<&Row> {
        let k = self.step() + 1;
        self.strain_to(k, p.dgamma)?;
        let row = self.minimise(p, k)?;
        self.rows.push(row);
        Ok(self.rows.last().expect("a row was just pushed"))
    }

    /// The kernel's system of this state (rate control at zero rate: FIRE
    /// keeps the strain fixed).
    pub fn system(&self) -> Result<System<f64, Vec<f64>>> {
        let geom = LeesEdwards::new(self.lx, self.ly, self.gamma).map_err(|e| anyhow!("{e}"))?;
        let n = self.x.len();
        let mut sys = System::new(
            geom,
            Params::rate(0.0),
            self.x.clone(),
            self.y.clone(),
            self.radius.clone(),
            vec![0.0; WORK_PER_PARTICLE * n],
        )
        .map_err(|e| anyhow!("{e}"))?;
        sys.set_strain(self.gamma, self.remaps)
            .map_err(|e| anyhow!("{e}"))?;
        Ok(sys)
    }

    /// Minimises at the current strain from the current positions (kept)
    /// and measures the minimum as step `k`'s row.
    fn minimise(&mut self, p: &Protocol, k: u64) -> Result<Row> {
        let mut sys = self.system()?;
        let n = self.x.len();
        let mut nb = HostList::<f64>::new(n, self.lx, self.ly, sys.cutoff());
        let fire = Fire::new(FireParams::default()).map_err(|e| anyhow!("{e}"))?;
        let stop = Stop {
            max_force: p.max_force,
            rms_force: p.rms_force,
            max_steps: p.max_steps,
            ..Stop::default()
        };
        let mut velocity = vec![0.0; FIRE_WORK_PER_PARTICLE * n];
        let rep = fire
            .minimise(&mut sys, &mut nb, &mut velocity, &stop)
            .map_err(|e| anyhow!("minimising at strain step {k}: {e}"))?;
        let strain = sys.geometry().total_strain();
        let (_, _, x, y, _, _) = sys.into_parts();
        self.x = x;
        self.y = y;
        let per = 1.0 / n as f64;
        Ok(Row {
            step: k,
            strain,
            p_xy: rep.p_xy,
            pressure: rep.pressure,
            energy: rep.energy * per,
            energy_affine: rep.energy_start * per,
            contacts: rep.contacts,
            fire_steps: rep.steps,
            fire_stop: rep.reason.name().to_string(),
            max_force: rep.max_force,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shearjam_kernel::BruteForce;

    fn protocol(phi: f64) -> Protocol {
        Protocol {
            n: 32,
            phi,
            seed: 3,
            dgamma: 0.05,
            strain: 1.0,
            transient: 0.5,
            max_force: 1e-13,
            rms_force: 5e-14,
            max_steps: 1_000_000,
            checkpoint_every: 10,
        }
    }

    /// The lab positions `(x + gamma y, y)` of a state, x modulo `Lx`.
    fn lab(s: &Shear) -> Vec<(f64, f64)> {
        s.x.iter()
            .zip(&s.y)
            .map(|(&x, &y)| (x + s.gamma * y, y))
            .collect()
    }

    /// Periodic distance along x.
    fn apart(a: f64, b: f64, l: f64) -> f64 {
        let d = (a - b).rem_euclid(l);
        d.min(l - d)
    }

    /// Along the shear, past two remaps: an affine step moves every lab
    /// position by `dgamma y` (mod Lx) whether or not it remaps, a remap
    /// changes no energy, the strain is `k dgamma`, and no minimisation ends
    /// above the energy it started from.
    #[test]
    fn lees_edwards_invariants_hold_along_the_shear() {
        let p = protocol(0.86);
        let n = p.n as f64;
        let mut s = Shear::start(&p).unwrap();
        let period = s.lx / s.ly;
        let mut remapped = 0;
        for k in 1..=34u64 {
            let (before, x, y, remaps) = (lab(&s), s.x.clone(), s.y.clone(), s.remaps);
            s.strain_to(k, p.dgamma).unwrap();
            assert_eq!(s.y, y, "the affine step keeps the reduced y");
            assert!(s.gamma >= -0.5 * period && s.gamma < 0.5 * period);
            for ((b, a), &yi) in before.iter().zip(lab(&s)).zip(&y) {
                let want = b.0 + p.dgamma * yi;
                assert!(apart(a.0, want, s.lx) < 1e-10, "step {k}: {a:?} vs {want}");
                assert_eq!(a.1, b.1);
            }
            let affine = s.system().unwrap().measure(&mut BruteForce).unwrap();
            if s.remaps != remaps {
                remapped += 1;
                // The same state before the remap: the same energy.
                let raw = Shear {
                    x,
                    gamma: k as f64 * p.dgamma - remaps as f64 * period,
                    remaps,
                    ..s.clone()
                };
                let e = raw.system().unwrap().measure(&mut BruteForce).unwrap();
                assert!((e.energy - affine.energy).abs() <= 1e-12 * affine.energy);
                assert!(
                    (e.p_xy(raw.system().unwrap().geometry())
                        - affine.p_xy(s.system().unwrap().geometry()))
                    .abs()
                        <= 1e-12
                );
            }
            // The minimisation starts from the affine state and ends no
            // higher.
            let row = s.advance(&p).unwrap().clone();
            assert!((row.energy_affine - affine.energy / n).abs() <= 1e-12 * affine.energy / n);
            assert!(
                row.energy <= row.energy_affine * (1.0 + 1e-12),
                "step {k}: {} above {}",
                row.energy,
                row.energy_affine
            );
            assert!((row.strain - k as f64 * p.dgamma).abs() < 1e-12);
            assert_eq!(row.fire_stop, "forces");
        }
        assert!(remapped >= 2, "the shear crossed {remapped} remaps");
    }

    /// A state rebuilt from its parts (as a checkpoint holds them)
    /// continues to the same bits.
    #[test]
    fn a_copy_continues_to_the_same_bits() {
        let p = protocol(0.86);
        let mut a = Shear::start(&p).unwrap();
        for _ in 0..3 {
            a.advance(&p).unwrap();
        }
        let bytes = postcard::to_stdvec(&a).unwrap();
        let mut b: Shear = postcard::from_bytes(&bytes).unwrap();
        for _ in 0..3 {
            a.advance(&p).unwrap();
            b.advance(&p).unwrap();
        }
        assert_eq!(a, b);
    }
}
