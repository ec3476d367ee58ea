//! Energy minimisation: FIRE 2.0 on the kernel's own forces and
//! Lees-Edwards geometry, with the strain optionally a degree of freedom.
//!
//! Every peer can minimise (LAMMPS `min_style fire`, HOOMD's FIRE, jax-md's
//! `fire_descent`); this is the same algorithm on the same validated force
//! evaluation the dynamics use ([`System::measure`]), so a minimised packing
//! and a sheared one see the same physics. FIRE 2.0 is Algorithm 2 of
//! Guénolé et al., Comput. Mater. Sci. 175, 109584 (2020), with the
//! semi-implicit Euler integrator and the half step back, and LAMMPS's
//! defaults (`min_modify`: dtgrow 1.1, dtshrink 0.5, alpha0 0.25,
//! alphashrink 0.99, delaystep 20, tmax 10, tmin 0.02, vdfmax 2000, dmax
//! 0.1, initialdelay yes). Every particle has unit mass.
//!
//! One iteration, with `P = F . v` over all degrees of freedom:
//!
//! - `P > 0`: after more than `n_delay` such steps in a row, `dt <- min(dt
//!   dt_grow, dt_max)` and `alpha <- alpha alpha_shrink`.
//! - `P <= 0`: `dt <- max(dt dt_shrink, dt_min)` and `alpha <- alpha0`
//!   (not during the first `n_delay` steps: the initial delay), the
//!   positions go back half a step, `x <- x - dt/2 v`, and `v <- 0`. More
//!   than `max_uphill` such steps in a row stop the minimisation.
//! - Semi-implicit Euler: `v <- v + dt F`, `v <- (1 - alpha) v + alpha |v|
//!   F/|F|`, `x <- x + dt' v` with `dt' = min(dt, max_move / max |v_i|)`,
//!   then the forces at the new positions.
//!
//! The particles' velocities are lab-frame (non-affine) velocities, so a
//! particle's reduced coordinates move by `(v_x - gamma v_y, v_y) dt`, as in
//! the overdamped step. With [`FireParams::strain_inertia`] the working
//! strain is one more coordinate, with force `A (sigma - p_xy)` (minus the
//! derivative of the enthalpy `U - A sigma gamma`) and mass
//! `strain_inertia N Ly^2` (`1/12` is the inertia of the affine mode of `N`
//! particles spread over `Ly`); the strain is remapped as in a step.
//!
//! The stopping rules ([`Stop`]) work at jamming energies (about `1e-16`
//! per particle): force norms (max and rms, both), a relative energy change
//! with no absolute floor, a step cap, and, for a protocol that only needs to
//! know that the energy is below a threshold, an energy floor that *decides*
//! (it is not a tolerance of the change).

use crate::error::{CapacityError, ConfigError, KernelError, StepError};
use crate::forces::Measurement;
use crate::model::Ensemble;
use crate::neighbours::Neighbours;
use crate::scalar::Scalar;
use crate::state::System;

/// Scalars of caller-owned velocity storage [`Fire::minimise`] needs per
/// particle (`v_x`, then `v_y`).
pub const FIRE_WORK_PER_PARTICLE: usize = 2;

/// The FIRE 2.0 parameters. The defaults are LAMMPS's (`min_modify`), with
/// `dt = 0.05` (in units where the small disks' diameter, `eps` and the
/// particle mass are 1; the stiffest harmonic contact has `k = 1`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FireParams<S> {
    /// The initial time step. Default 0.05.
    pub dt: S,
    /// The largest time step. Default `10 dt` (LAMMPS's `tmax 10`).
    pub dt_max: S,
    /// The smallest time step. Default `0.02 dt` (`tmin 0.02`).
    pub dt_min: S,
    /// Growth of `dt` after `n_delay` downhill steps. Default 1.1.
    pub dt_grow: S,
    /// Shrink of `dt` on an uphill step. Default 0.5.
    pub dt_shrink: S,
    /// The mixing parameter at a restart. Default 0.25.
    pub alpha0: S,
    /// The factor on alpha after `n_delay` downhill steps. Default 0.99.
    pub alpha_shrink: S,
    /// Downhill steps before `dt` may grow. Default 20.
    pub n_delay: u32,
    /// No `dt` shrink during the first `n_delay` steps. Default true.
    pub initial_delay: bool,
    /// The half step back on an uphill step. Default true.
    pub half_step_back: bool,
    /// Uphill steps in a row that stop the minimisation
    /// ([`StopReason::Stuck`]). Default 2000 (LAMMPS's `vdfmax`).
    pub max_uphill: u32,
    /// The largest move of a particle in one step (LAMMPS's `dmax`), in
    /// units of the small diameter. Default 0.1.
    pub max_move: S,
    /// `Some(c)`: the working strain is a degree of freedom with mass `c N
    /// Ly^2`, relaxed to the applied stress of a stress-controlled system;
    /// `None` (the default): the strain stays fixed.
    pub strain_inertia: Option<S>,
}

impl<S: Scalar> Default for FireParams<S> {
    fn default() -> Self {
        Self::with_dt(S::from_f64(0.05))
    }
}

impl<S: Scalar> FireParams<S> {
    /// The defaults around the initial step `dt` (`dt_max = 10 dt`, `dt_min
    /// = 0.02 dt`).
    pub fn with_dt(dt: S) -> Self {
        Self {
            dt,
            dt_max: dt * S::from_f64(10.0),
            dt_min: dt * S::from_f64(0.02),
            dt_grow: S::from_f64(1.1),
            dt_shrink: S::half(),
            alpha0: S::from_f64(0.25),
            alpha_shrink: S::from_f64(0.99),
            n_delay: 20,
            initial_delay: true,
            half_step_back: true,
            max_uphill: 2000,
            max_move: S::from_f64(0.1),
            strain_inertia: None,
        }
    }

    /// Checks every parameter's range.
    ///
    /// # Errors
    /// [`ConfigError::BadParameter`] naming the first one outside its range:
    /// `dt`, `dt_max`, `dt_min` and `max_move` positive with `dt_min <= dt
    /// <= dt_max`, `dt_grow >= 1`, `dt_shrink`, `alpha_shrink` in `(0, 1]`,
    /// `alpha0` in `[0, 1)`, a strain inertia positive.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let big = libm::sqrt(S::MAX_MAGNITUDE);
        let bad = |name, value: f64, min, max| {
            if value.is_finite() && value >= min && value <= max && value > 0.0 || {
                // alpha0 may be zero.
                name == "alpha0" && value == 0.0
            } {
                Ok(())
            } else {
                Err(ConfigError::BadParameter {
                    name,
                    value,
                    min,
                    max,
                })
            }
        };
        let dt = self.dt.to_f64();
        bad("dt_max", self.dt_max.to_f64(), 0.0, big)?;
        bad("dt_min", self.dt_min.to_f64(), 0.0, big)?;
        bad("dt", dt, self.dt_min.to_f64(), self.dt_max.to_f64())?;
        bad("dt_grow", self.dt_grow.to_f64(), 1.0, 10.0)?;
        bad("dt_shrink", self.dt_shrink.to_f64(), 0.0, 1.0)?;
        bad("alpha0", self.alpha0.to_f64(), 0.0, 1.0 - 1e-9)?;
        bad("alpha_shrink", self.alpha_shrink.to_f64(), 0.0, 1.0)?;
        bad("max_move", self.max_move.to_f64(), 0.0, big)?;
        if let Some(c) = self.strain_inertia {
            bad("strain_inertia", c.to_f64(), 0.0, big)?;
        }
        Ok(())
    }
}

/// When a minimisation stops. Every rule that is set is checked after each
/// force evaluation; the first that holds ends it ([`StopReason`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stop<S> {
    /// Converged when `max_i |F_i|` is at most this *and* the rms force
    /// `sqrt(sum_i |F_i|^2 / N)` is at most [`Self::rms_force`] (and, with
    /// the strain free, `|sigma - p_xy|` at most [`Self::stress`]).
    /// Default 1e-12.
    pub max_force: S,
    /// The rms force bound. Default 1e-13.
    pub rms_force: S,
    /// The stress residual bound with the strain free. Default 1e-12.
    pub stress: S,
    /// `Some(r)`: converged when a downhill step more than `n_delay` steps
    /// after the last restart changes the energy by at most `r |U|`:
    /// relative, with no absolute floor, so it means the same at `U/N =
    /// 1e-16` as at 1 (LAMMPS's `etol` adds a floor of 1e-8, which would
    /// stop every jamming-energy minimisation at once). Default `None`.
    pub energy_rel: Option<S>,
    /// `Some(e)`: stop as soon as the energy per particle is at most `e`
    /// ([`StopReason::EnergyBelow`]): the answer to "is the minimum below
    /// `e`?" for a protocol that needs no more (FIRE's energy does not rise
    /// past its first few steps, so it will not come back up). Default
    /// `None`.
    pub energy_below: Option<S>,
    /// The most iterations ([`StopReason::StepCap`]). Default 1,000,000.
    pub max_steps: u64,
}

impl<S: Scalar> Default for Stop<S> {
    fn default() -> Self {
        Self {
            max_force: S::from_f64(1e-12),
            rms_force: S::from_f64(1e-13),
            stress: S::from_f64(1e-12),
            energy_rel: None,
            energy_below: None,
            max_steps: 1_000_000,
        }
    }
}

/// Why a minimisation stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// The force norms (and stress residual) are within [`Stop`]'s bounds.
    Forces,
    /// The relative energy change of a step fell to [`Stop::energy_rel`].
    EnergyChange,
    /// The energy per particle fell to [`Stop::energy_below`].
    EnergyBelow,
    /// [`Stop::max_steps`] iterations.
    StepCap,
    /// [`FireParams::max_uphill`] uphill steps in a row.
    Stuck,
}

impl StopReason {
    /// Whether the state is a minimum by one of the convergence rules (or,
    /// for [`Self::EnergyBelow`], known to be below the floor).
    pub fn converged(self) -> bool {
        matches!(self, Self::Forces | Self::EnergyChange | Self::EnergyBelow)
    }
    /// A short name (`"forces"`, `"energy-change"`, `"energy-below"`,
    /// `"step-cap"`, `"stuck"`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Forces => "forces",
            Self::EnergyChange => "energy-change",
            Self::EnergyBelow => "energy-below",
            Self::StepCap => "step-cap",
            Self::Stuck => "stuck",
        }
    }
}

/// What a minimisation did and where it ended. The observables are those of
/// the final state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FireReport<S> {
    /// Why it stopped.
    pub reason: StopReason,
    /// Iterations (one force evaluation each, after the first).
    pub steps: u64,
    /// Uphill steps (restarts with `v = 0`).
    pub restarts: u64,
    /// The energy at the start.
    pub energy_start: S,
    /// The final energy `U`.
    pub energy: S,
    /// The final `max_i |F_i|`.
    pub max_force: S,
    /// The final `sqrt(sum_i |F_i|^2 / N)`.
    pub rms_force: S,
    /// The final `|sigma - p_xy|` with the strain free, zero otherwise.
    pub stress_residual: S,
    /// The final virial pressure.
    pub pressure: S,
    /// The final interaction shear stress `p_xy`.
    pub p_xy: S,
    /// Overlapping pairs at the end.
    pub contacts: u32,
    /// The time step FIRE had reached.
    pub dt: S,
}

/// The FIRE 2.0 minimiser: validated parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fire<S> {
    params: FireParams<S>,
}

/// The strain as a mass-weighted coordinate `q = sqrt(m) gamma`.
#[derive(Clone, Copy)]
struct StrainMode<S> {
    sigma: S,
    inv_sqrt_mass: S,
}

impl<S: Scalar> StrainMode<S> {
    /// The force on `q`: `(A sigma - dU/dgamma) / sqrt(m)`.
    fn force(&self, area: S, m: &Measurement<S>) -> S {
        (area * self.sigma - m.du_dgamma) * self.inv_sqrt_mass
    }
}

impl<S: Scalar> Fire<S> {
    /// A minimiser with `params`.
    ///
    /// # Errors
    /// As [`FireParams::validate`].
    pub fn new(params: FireParams<S>) -> Result<Self, ConfigError> {
        params.validate()?;
        Ok(Self { params })
    }

    /// The parameters.
    pub fn params(&self) -> &FireParams<S> {
        &self.params
    }

    /// Minimises the energy of `sys` (the enthalpy `U - A sigma gamma` with
    /// the strain free) in place from its current state, until a rule of
    /// `stop` holds. `velocity` is the caller's storage of at least
    /// [`FIRE_WORK_PER_PARTICLE`] `N` scalars (the velocities, zeroed at the
    /// start; afterwards the last ones). Afterwards the forces of the final
    /// state are in [`System::buffers`].
    ///
    /// # Errors
    /// [`KernelError::Config`] for a free strain
    /// ([`FireParams::strain_inertia`]) in a rate-controlled system;
    /// [`KernelError::Capacity`] from the neighbour structure, or
    /// [`CapacityError::TooManyParticles`] when `velocity` is too short
    /// (nothing changed in either case); [`KernelError::Step`] with
    /// [`StepError::TooLarge`] if the velocities stop being finite (the
    /// positions are then those of the last iteration).
    pub fn minimise<B, N>(
        &self,
        sys: &mut System<S, B>,
        nb: &mut N,
        velocity: &mut [S],
        stop: &Stop<S>,
    ) -> Result<FireReport<S>, KernelError>
    where
        B: AsRef<[S]> + AsMut<[S]>,
        N: Neighbours<S>,
    {
        let p = &self.params;
        let n = sys.n;
        if velocity.len() < FIRE_WORK_PER_PARTICLE * n {
            return Err(KernelError::Capacity(CapacityError::TooManyParticles {
                n,
                capacity: velocity.len() / FIRE_WORK_PER_PARTICLE,
            }));
        }
        let strain = match (p.strain_inertia, sys.params.ensemble) {
            (None, _) => None,
            (Some(c), Ensemble::Stress { sigma }) => {
                let ly = sys.geom.ly();
                let mass = c * S::from_usize(n) * ly * ly;
                Some(StrainMode {
                    sigma,
                    inv_sqrt_mass: S::one() / mass.sqrt(),
                })
            }
            (Some(c), Ensemble::Rate { .. }) => {
                return Err(KernelError::Config(ConfigError::BadParameter {
                    name: "strain_inertia (the strain is free only under stress control)",
                    value: c.to_f64(),
                    min: 0.0,
                    max: 0.0,
                }))
            }
        };
        let (vx, rest) = velocity.split_at_mut(n);
        let vy = &mut rest[..n];
        for v in vx.iter_mut().chain(vy.iter_mut()) {
            *v = S::zero();
        }
        let mut vq = S::zero();
        let area = sys.geom.area();
        let half_ly = sys.geom.ly() * S::half();

        let mut m = sys.measure(nb)?;
        let energy_start = m.energy;
        let mut fq = strain.map_or(S::zero(), |s| s.force(area, &m));
        let mut dt = p.dt;
        let mut alpha = p.alpha0;
        let (mut downhill, mut uphill) = (0u64, 0u32);
        let (mut steps, mut since_restart, mut restarts) = (0u64, 0u64, 0u64);
        let mut energy_prev = m.energy;
        let max_force2 = stop.max_force * stop.max_force;
        let rms_force2 = stop.rms_force * stop.rms_force * S::from_usize(n);
        let floor = stop.energy_below.map(|e| e * S::from_usize(n));
        loop {
            // The rules, on the state just evaluated.
            let forces_ok = m.max_f2 <= max_force2
                && m.sum_f2 <= rms_force2
                && strain.is_none_or(|s| fq.abs() <= stop.stress * area * s.inv_sqrt_mass);
            let reason = if forces_ok {
                Some(StopReason::Forces)
            } else if floor.is_some_and(|f| m.energy <= f) {
                Some(StopReason::EnergyBelow)
            } else if stop.energy_rel.is_some_and(|r| {
                steps > 0
                    && since_restart > u64::from(p.n_delay)
                    && (m.energy - energy_prev).abs() <= r * m.energy.abs()
            }) {
                Some(StopReason::EnergyChange)
            } else if steps >= stop.max_steps {
                Some(StopReason::StepCap)
            } else {
                None
            };
            if let Some(reason) = reason {
                return Ok(Self::report(
                    sys,
                    &m,
                    fq,
                    strain,
                    reason,
                    energy_start,
                    (steps, restarts, dt),
                ));
            }

            let (fx, fy) = sys.buffers();
            let power = dot(fx, vx) + dot(fy, vy) + fq * vq;
            if power > S::zero() {
                downhill += 1;
                uphill = 0;
                if downhill > u64::from(p.n_delay) {
                    dt = (dt * p.dt_grow).min(p.dt_max);
                    alpha *= p.alpha_shrink;
                }
            } else {
                downhill = 0;
                uphill += 1;
                restarts += 1;
                if uphill > p.max_uphill {
                    let r = StopReason::Stuck;
                    return Ok(Self::report(
                        sys,
                        &m,
                        fq,
                        strain,
                        r,
                        energy_start,
                        (steps, restarts, dt),
                    ));
                }
                if !(p.initial_delay && steps < u64::from(p.n_delay)) {
                    dt = (dt * p.dt_shrink).max(p.dt_min);
                    alpha = p.alpha0;
                }
                if p.half_step_back {
                    shift(sys, -(dt * S::half()), vx, vy, vq, strain);
                }
                for v in vx.iter_mut().chain(vy.iter_mut()) {
                    *v = S::zero();
                }
                vq = S::zero();
                since_restart = 0;
            }

            // Semi-implicit Euler: the velocities from the forces, mixed
            // towards the force direction, then the positions.
            let (fx, fy) = sys.buffers();
            let mut vv = S::zero();
            for (v, &f) in vx.iter_mut().zip(fx).chain(vy.iter_mut().zip(fy)) {
                *v += dt * f;
                vv += *v * *v;
            }
            vq += dt * fq;
            vv += vq * vq;
            let ff = m.sum_f2 + fq * fq;
            let mut fastest = S::zero();
            if ff > S::zero() {
                let keep = S::one() - alpha;
                let towards = alpha * (vv / ff).sqrt();
                for (v, &f) in vx.iter_mut().zip(fx).chain(vy.iter_mut().zip(fy)) {
                    *v = keep * *v + towards * f;
                }
                vq = keep * vq + towards * fq;
            }
            for (&a, &b) in vx.iter().zip(vy.iter()) {
                fastest = fastest.max(a.abs()).max(b.abs());
            }
            if let Some(s) = strain {
                fastest = fastest.max((vq * s.inv_sqrt_mass).abs() * half_ly);
            }
            let dtx = if fastest * dt > p.max_move {
                p.max_move / fastest
            } else {
                dt
            };
            if !fastest.is_finite() {
                return Err(KernelError::Step(StepError::TooLarge {
                    dt: dt.to_f64(),
                    displacement: fastest.to_f64(),
                }));
            }
            shift(sys, dtx, vx, vy, vq, strain);
            energy_prev = m.energy;
            let next = sys.measure(nb)?;
            m = next;
            fq = strain.map_or(S::zero(), |s| s.force(area, &m));
            steps += 1;
            since_restart += 1;
        }
    }

    /// The report of a minimisation that stops for `reason` at the state
    /// `sys` just evaluated (`m`, and `fq` on the strain when it is free).
    fn report<B: AsRef<[S]> + AsMut<[S]>>(
        sys: &System<S, B>,
        m: &Measurement<S>,
        fq: S,
        strain: Option<StrainMode<S>>,
        reason: StopReason,
        energy_start: S,
        (steps, restarts, dt): (u64, u64, S),
    ) -> FireReport<S> {
        let area = sys.geom.area();
        FireReport {
            reason,
            steps,
            restarts,
            energy_start,
            energy: m.energy,
            max_force: m.max_f2.sqrt(),
            rms_force: (m.sum_f2 / S::from_usize(sys.n)).sqrt(),
            stress_residual: strain.map_or(S::zero(), |s| fq.abs() / (area * s.inv_sqrt_mass)),
            pressure: m.pressure(&sys.geom),
            p_xy: m.p_xy(&sys.geom),
            contacts: m.contacts,
            dt,
        }
    }
}

/// `sum_i a_i b_i`.
#[inline(always)]
fn dot<S: Scalar>(a: &[S], b: &[S]) -> S {
    let mut s = S::zero();
    for (&x, &y) in a.iter().zip(b) {
        s += x * y;
    }
    s
}

/// Moves the state by `h` times the velocities: lab-frame particle
/// velocities turned into reduced ones at the current strain, coordinates
/// wrapped; the strain (when free) advanced and remapped.
fn shift<S: Scalar, B: AsRef<[S]> + AsMut<[S]>>(
    sys: &mut System<S, B>,
    h: S,
    vx: &[S],
    vy: &[S],
    vq: S,
    strain: Option<StrainMode<S>>,
) {
    let gamma = sys.geom.gamma();
    let (lx, ly) = (sys.geom.lx(), sys.geom.ly());
    let (xs, ys) = (sys.x.as_mut(), sys.y.as_mut());
    for i in 0..xs.len().min(ys.len()).min(vx.len()).min(vy.len()) {
        let mut x = xs[i] + h * (vx[i] - gamma * vy[i]);
        let mut y = ys[i] + h * vy[i];
        if !(x >= S::zero() && x < lx) {
            x = sys.geom.wrap_x(x);
        }
        if !(y >= S::zero() && y < ly) {
            y = sys.geom.wrap_y(y);
        }
        xs[i] = x;
        ys[i] = y;
    }
    if let Some(s) = strain {
        sys.geom.advance(h * vq * s.inv_sqrt_mass);
        sys.geom.remap(sys.x.as_mut(), sys.y.as_ref());
    }
}

#[cfg(test)]
#[path = "fire_tests.rs"]
mod tests;
