//! The compression protocol of O'Hern, Silbert, Liu and Nagel, PRE 68,
//! 011306 (2003), for one random start: minimise, then grow or shrink the
//! disks by a bisection on the packing fraction until the minimised energy
//! per particle lies in the window `(u_low, u_high)` just above zero; and
//! the same packing compressed past its jamming point.
//!
//! The box is fixed at the starting packing fraction and the disks grow: at
//! packing fraction `phi` every radius is `r_0 sqrt(phi / phi_start)`, and
//! the positions are those of the last minimum. The packing is reported in
//! the simulator's units (small diameter 1): lengths scaled back by the
//! same factor, which leaves the energy unchanged and scales the pressure
//! by `phi / phi_start`.

use crate::neighbours::HostList;
use anyhow::{anyhow, Result};
use rand_core::SeedableRng;
use rand_pcg::Pcg64;
use shearjam_kernel::{
    bidisperse_disk_area, bidisperse_radii, box_for_density, random_positions, Fire, FireParams,
    FireReport, LeesEdwards, Params, Stop, StopReason, System, FIRE_WORK_PER_PARTICLE,
    WORK_PER_PARTICLE,
};

/// What the protocol is asked to do (validated by the command).
#[derive(Clone, Debug)]
pub struct Protocol {
    /// The packing fraction of the random start.
    pub phi_start: f64,
    /// The first compression step.
    pub dphi: f64,
    /// Jammed: `U/N` above this after minimisation.
    pub u_high: f64,
    /// Unjammed: `U/N` at most this.
    pub u_low: f64,
    /// FIRE's force bounds (max, rms) and step cap per minimisation.
    pub max_force: f64,
    /// The rms force bound.
    pub rms_force: f64,
    /// Iterations per minimisation.
    pub max_steps: u64,
    /// Minimisations per packing before it is given up.
    pub max_trials: u32,
    /// `phi - phi_J` values at which the jammed packing is measured.
    pub above: Vec<f64>,
}

/// A minimised packing and what it measured, in the simulator's units.
#[derive(Clone, Debug)]
pub struct State {
    /// The packing fraction.
    pub phi: f64,
    /// `U/N`.
    pub u_per_particle: f64,
    /// The virial pressure.
    pub pressure: f64,
    /// Overlapping pairs.
    pub contacts: u32,
    /// Rattlers (fewer than 3 contacts, recursively).
    pub rattlers: usize,
    /// Pairs between non-rattlers.
    pub backbone_contacts: u32,
    /// `2 N_c / N`.
    pub z: f64,
    /// `2 N_c' / (N - N_r)`.
    pub z_backbone: f64,
    /// The largest force left.
    pub max_force: f64,
    /// Why FIRE stopped.
    pub reason: StopReason,
    /// FIRE iterations.
    pub steps: u64,
}

/// One packing's outcome.
#[derive(Clone, Debug)]
pub struct Packing {
    /// Particles.
    pub n: usize,
    /// The random start's seed.
    pub seed: u64,
    /// Whether the energy window was reached.
    pub found: bool,
    /// The jammed state (at `phi_J`; the last state tried if not `found`).
    pub jammed: State,
    /// Minimisations made.
    pub trials: u32,
    /// FIRE iterations over all of them.
    pub steps: u64,
    /// The states at `phi_J + above[k]`.
    pub above: Vec<State>,
    /// The box side along x (simulator units).
    pub lx: f64,
    /// The box side along y.
    pub ly: f64,
    /// Reduced coordinates, in the simulator's units.
    pub x: Vec<f64>,
    /// Reduced y coordinates.
    pub y: Vec<f64>,
    /// Radii (0.5 and 0.7).
    pub radius: Vec<f64>,
}

/// The random start and the minimiser of one packing.
struct Jammer<'a> {
    p: &'a Protocol,
    n: usize,
    /// The box (fixed) at `phi_start`.
    lx: f64,
    ly: f64,
    base: Vec<f64>,
    x: Vec<f64>,
    y: Vec<f64>,
    velocity: Vec<f64>,
    fire: Fire<f64>,
    steps: u64,
    trials: u32,
}

impl Jammer<'_> {
    /// Minimises at `phi` from the current positions (kept for the next
    /// trial) and measures the minimum, in the simulator's units.
    fn minimise(&mut self, phi: f64, floor: bool) -> Result<State> {
        let s = (phi / self.p.phi_start).sqrt();
        let radius: Vec<f64> = self.base.iter().map(|r| r * s).collect();
        let geom = LeesEdwards::new(self.lx, self.ly, 0.0).map_err(|e| anyhow!("{e}"))?;
        let work = vec![0.0; WORK_PER_PARTICLE * self.n];
        let x = std::mem::take(&mut self.x);
        let y = std::mem::take(&mut self.y);
        let mut sys = System::new(geom, Params::rate(0.0), x, y, radius, work)
            .map_err(|e| anyhow!("phi = {phi}: {e}"))?;
        let mut nb = HostList::<f64>::new(self.n, self.lx, self.ly, sys.cutoff());
        let stop = Stop {
            max_force: self.p.max_force,
            rms_force: self.p.rms_force,
            energy_below: floor.then_some(self.p.u_low),
            max_steps: self.p.max_steps,
            ..Stop::default()
        };
        let rep = self
            .fire
            .minimise(&mut sys, &mut nb, &mut self.velocity, &stop)
            .map_err(|e| anyhow!("minimising at phi = {phi}: {e}"))?;
        self.steps += rep.steps;
        self.trials += 1;
        let mut c = vec![0u32; self.n];
        let mut r = vec![false; self.n];
        let ratt = sys
            .rattlers(&mut nb, &mut c, &mut r)
            .map_err(|e| anyhow!("{e}"))?;
        let state = self.state(phi, s, &rep, &ratt);
        let (_, _, x, y, _, _) = sys.into_parts();
        self.x = x;
        self.y = y;
        Ok(state)
    }

    fn state(
        &self,
        phi: f64,
        s: f64,
        rep: &FireReport<f64>,
        ratt: &shearjam_kernel::Rattlers,
    ) -> State {
        let n = self.n as f64;
        State {
            phi,
            u_per_particle: rep.energy / n,
            // Lengths scaled by 1/s: the virial sum is unchanged, the area
            // shrinks by s^2.
            pressure: rep.pressure * s * s,
            contacts: ratt.contacts,
            rattlers: ratt.rattlers,
            backbone_contacts: ratt.backbone_contacts,
            z: ratt.z(self.n),
            z_backbone: ratt.z_backbone(self.n),
            // Forces are dimensionless overlaps over diameters: scaled by s.
            max_force: rep.max_force * s,
            reason: rep.reason,
            steps: rep.steps,
        }
    }
}

/// Jams one random start of `n` disks from `seed`: the bisection on phi,
/// then the compressions above phi_J (each from the jammed packing).
///
/// # Errors
/// A failure of the kernel (a box too small for `n`, which the command
/// checks first).
pub fn jam(p: &Protocol, n: usize, seed: u64) -> Result<Packing> {
    let (lx, ly) = box_for_density(bidisperse_disk_area(n), p.phi_start, 1.0);
    let geom = LeesEdwards::new(lx, ly, 0.0).map_err(|e| anyhow!("{e}"))?;
    let (mut x, mut y, mut base) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    random_positions(&mut Pcg64::seed_from_u64(seed), &geom, &mut x, &mut y);
    bidisperse_radii(&mut base);
    let mut j = Jammer {
        p,
        n,
        lx,
        ly,
        base,
        x,
        y,
        velocity: vec![0.0; FIRE_WORK_PER_PARTICLE * n],
        fire: Fire::new(FireParams::default()).map_err(|e| anyhow!("{e}"))?,
        steps: 0,
        trials: 0,
    };
    // The bisection: below the window, grow (by dphi until a jammed state
    // is known, then to the middle); above it, shrink likewise.
    let (mut lo, mut hi): (Option<f64>, Option<f64>) = (None, None);
    let mut phi = p.phi_start;
    let mut last;
    let mut found = false;
    loop {
        last = j.minimise(phi, true)?;
        let u = last.u_per_particle;
        if u > p.u_low && u < p.u_high {
            found = true;
            break;
        }
        if u <= p.u_low {
            lo = Some(phi);
        } else {
            hi = Some(phi);
        }
        if j.trials >= p.max_trials {
            break;
        }
        phi = match (lo, hi) {
            (Some(a), Some(b)) => 0.5 * (a + b),
            (Some(a), None) => a + p.dphi,
            (None, Some(b)) => b - p.dphi,
            (None, None) => unreachable!("one side is known after a trial"),
        };
        if let (Some(a), Some(b)) = (lo, hi) {
            // Beyond f64's resolution of phi: the window is too narrow for
            // this packing (it is reported as not found).
            if b - a <= 4.0 * f64::EPSILON * b {
                break;
            }
        }
    }
    let jammed = last;
    let s = (jammed.phi / p.phi_start).sqrt();
    let (jx, jy) = (j.x.clone(), j.y.clone());
    let mut above = Vec::with_capacity(p.above.len());
    if found {
        for &d in &p.above {
            j.x.clone_from(&jx);
            j.y.clone_from(&jy);
            above.push(j.minimise(jammed.phi + d, false)?);
        }
    }
    let radius: Vec<f64> = j.base.clone();
    Ok(Packing {
        n,
        seed,
        found,
        trials: j.trials,
        steps: j.steps,
        above,
        lx: lx / s,
        ly: ly / s,
        x: wrap_all(&jx, s, lx / s),
        y: wrap_all(&jy, s, ly / s),
        radius,
        jammed,
    })
}

/// `v / s`, kept inside `[0, l)` against rounding.
fn wrap_all(v: &[f64], s: f64, l: f64) -> Vec<f64> {
    v.iter()
        .map(|&a| shearjam_kernel::wrap_periodic(a / s, l))
        .collect()
}
