//! The state of a sheared packing and what can be done to it: forces and
//! observables, the Heun step in either ensemble, and the stiffness estimate
//! that bounds a stable time step.
//!
//! The state is `(x_i, y_i, gamma)`. Equations of motion (SPEC.md section 1),
//! with `F = -grad U` in the lab frame:
//!
//! - `dx_i/dt = D (F_ix - gamma F_iy)`, `dy_i/dt = D F_iy` (reduced coordinates),
//! - stress control: `dgamma/dt = D_gamma (Lx Ly sigma - dU/dgamma)`,
//! - rate control: `dgamma/dt = rate`.
//!
//! The caller owns all storage: the coordinate and radius arrays and a work
//! array of [`WORK_PER_PARTICLE`] scalars per particle, each any `B` that
//! derefs to a slice (a `Vec`, an array, a `&mut [S]`). Construction validates
//! everything once; after that the methods do not panic.

use crate::error::KernelError;
use crate::geometry::LeesEdwards;
use crate::neighbours::{ForceField, Neighbours};
use crate::potential::{pair_terms, Potential};
use crate::scalar::Scalar;
use crate::verlet::LANES;

/// Scalars of work storage the system needs per particle.
pub const WORK_PER_PARTICLE: usize = 8;

/// Which variable the shear controls.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Ensemble<S> {
    /// Fixed applied shear stress sigma; the strain is dynamical (the paper's).
    Stress {
        /// Applied shear stress (energy per area).
        sigma: S,
    },
    /// Fixed strain rate; the shear stress is measured.
    Rate {
        /// `dgamma/dt`.
        rate: S,
    },
}

/// Model parameters. The defaults are the paper's values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params<S> {
    /// Particle mobility `D`. Default 1 (the unit of time).
    pub mobility: S,
    /// Strain mobility `D_gamma`. Default 1.
    pub strain_mobility: S,
    /// Energy scale `eps` of the pair potential. Default 1.
    pub eps: S,
    /// Exponent of the pair potential. Default harmonic (alpha = 2).
    pub potential: Potential,
    /// The ensemble. Default stress control at sigma = 1e-3.
    pub ensemble: Ensemble<S>,
}

impl<S: Scalar> Default for Params<S> {
    fn default() -> Self {
        Self {
            mobility: S::one(),
            strain_mobility: S::one(),
            eps: S::one(),
            potential: Potential::Harmonic,
            ensemble: Ensemble::Stress {
                sigma: S::from_f64(1e-3),
            },
        }
    }
}

impl<S: Scalar> Params<S> {
    /// The paper's parameters under stress control at `sigma`.
    pub fn stress(sigma: S) -> Self {
        Self {
            ensemble: Ensemble::Stress { sigma },
            ..Self::default()
        }
    }
    /// The paper's parameters under rate control at `rate`.
    pub fn rate(rate: S) -> Self {
        Self {
            ensemble: Ensemble::Rate { rate },
            ..Self::default()
        }
    }

    /// Checks that mobilities and `eps` are positive and finite and the
    /// ensemble's parameter is finite.
    ///
    /// # Errors
    /// [`KernelError::BadParameter`] naming the first bad parameter.
    pub fn validate(&self) -> Result<(), KernelError> {
        let max = libm::sqrt(S::MAX_MAGNITUDE);
        for (name, v) in [
            ("mobility", self.mobility),
            ("strain_mobility", self.strain_mobility),
            ("eps", self.eps),
        ] {
            let f = v.to_f64();
            if !v.is_finite() || !(f > 0.0) || f > max {
                return Err(KernelError::BadParameter {
                    name,
                    value: f,
                    min: 0.0,
                    max,
                });
            }
        }
        let (name, v) = match self.ensemble {
            Ensemble::Stress { sigma } => ("sigma", sigma),
            Ensemble::Rate { rate } => ("rate", rate),
        };
        let f = v.to_f64();
        if !v.is_finite() || f.abs() > max {
            return Err(KernelError::BadParameter {
                name,
                value: f,
                min: -max,
                max,
            });
        }
        Ok(())
    }
}

/// Sums over the pairs of one force evaluation.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Measurement<S> {
    /// Total energy `U`.
    pub energy: S,
    /// `dU/dgamma = sum V'(r) r_x r_y / r` (affine shear derivative).
    pub du_dgamma: S,
    /// `d2U/dgamma2`, the stiffness of the strain mode.
    pub d2u_dgamma2: S,
    /// `sum_pairs (-V'(r)) r`; the pressure is this over `2 Lx Ly`.
    pub virial: S,
    /// Number of overlapping pairs.
    pub contacts: u32,
    /// `sum_i |F_i|^2`.
    pub sum_f2: S,
    /// `max_i |F_i|^2`.
    pub max_f2: S,
}

impl<S: Scalar> Measurement<S> {
    /// The interaction shear stress `p_xy = (1/A) dU/dgamma`.
    pub fn p_xy(&self, geom: &LeesEdwards<S>) -> S {
        self.du_dgamma / geom.area()
    }
    /// The virial pressure `(1/2A) sum (-V') r`.
    pub fn pressure(&self, geom: &LeesEdwards<S>) -> S {
        self.virial / (geom.area() + geom.area())
    }
}

/// What one Heun step measured. All observables are those of the state at the
/// start of the step (its first force evaluation); `gamma_dot` is the strain
/// rate the step actually applied.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepReport<S> {
    /// Strain advanced by the step, over `dt`: the Heun mean of `dgamma/dt`.
    pub gamma_dot: S,
    /// `dgamma/dt` at the start of the step.
    pub gamma_dot_start: S,
    /// Energy `U` at the start of the step.
    pub energy: S,
    /// Virial pressure at the start of the step.
    pub pressure: S,
    /// Interaction shear stress `p_xy = (1/A) dU/dgamma` at the start.
    pub p_xy: S,
    /// `d2U/dgamma2` at the start (the strain mode's stiffness).
    pub d2u_dgamma2: S,
    /// Overlapping pairs at the start.
    pub contacts: u32,
    /// `sum_i |F_i|^2` at the start.
    pub sum_f2: S,
    /// Largest non-affine particle speed `D |F_i|` at the start.
    pub max_speed: S,
    /// The predictor-corrector difference: the largest change any coordinate
    /// (or the strain) gets from the corrector, `dt/2 |f(pred) - f(start)|`.
    /// It scales as `dt^2` and estimates the local error.
    pub heun_error: S,
    /// Remaps applied at the end of the step (0 almost always).
    pub remaps: i32,
}

/// The largest relaxation rates of the linearised dynamics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stiffness {
    /// Estimate of the largest `|eigenvalue|` of the Jacobian of the whole
    /// state's equations of motion (power iteration; at least `strain_mode`).
    pub lambda_max: f64,
    /// `D_gamma d2U/dgamma2`, the strain mode's rate alone (stress control;
    /// zero under rate control, where the strain is not a degree of freedom).
    pub strain_mode: f64,
    /// Power iterations used.
    pub iterations: u32,
}

impl Stiffness {
    /// The Heun stability limit `2 / lambda_max` (infinite without contacts).
    pub fn stable_dt(&self) -> f64 {
        if self.lambda_max > 0.0 {
            2.0 / self.lambda_max
        } else {
            f64::INFINITY
        }
    }
}

/// A sheared packing of soft disks with caller-owned storage `B`.
#[derive(Clone, Debug)]
pub struct System<S: Scalar, B> {
    geom: LeesEdwards<S>,
    params: Params<S>,
    x: B,
    y: B,
    radius: B,
    work: B,
    n: usize,
    cutoff: S,
}

/// Evaluates forces (into `fx`, `fy`) and pair sums at strain `gamma`:
/// all of them if `observables`, else at least the forces and `dU/dgamma`
/// (what a stage of the step needs).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn evaluate<S: Scalar, N: Neighbours<S>>(
    geom: &LeesEdwards<S>,
    gamma: S,
    params: &Params<S>,
    cutoff: S,
    nb: &N,
    x: &[S],
    y: &[S],
    radius: &[S],
    fx: &mut [S],
    fy: &mut [S],
    observables: bool,
) -> Measurement<S> {
    for v in fx.iter_mut() {
        *v = S::zero();
    }
    for v in fy.iter_mut() {
        *v = S::zero();
    }
    let (potential, eps) = (params.potential, params.eps);
    let field = ForceField {
        potential,
        eps,
        observables,
    };
    if let Some(mut m) = nb.accumulate_forces(geom, gamma, &field, x, y, radius, fx, fy) {
        if observables {
            let (sum, max) = force_norms(fx, fy);
            m.sum_f2 = sum;
            m.max_f2 = max;
        }
        return m;
    }
    let mut m = Measurement::default();
    nb.for_each_pair(geom, gamma, x, y, cutoff, |i, j, rx, ry, r2| {
        let d = radius[i] + radius[j];
        if r2 >= d * d {
            return;
        }
        m.contacts += 1;
        let r = r2.sqrt();
        let inv_d = S::one() / d;
        let t = pair_terms(potential, eps, r, inv_d);
        m.energy += t.energy;
        if r <= S::zero() {
            // Coincident centres: no direction, so no force or stress.
            return;
        }
        // Unit vector first: every product below stays bounded by the force,
        // the curvature and r, however close the pair is.
        let inv_r = S::one() / r;
        let (ux, uy) = (rx * inv_r, ry * inv_r);
        let (fxij, fyij) = (t.force * ux, t.force * uy);
        fx[i] += fxij;
        fy[i] += fyij;
        fx[j] -= fxij;
        fy[j] -= fyij;
        // V'(r) rx ry / r with V' = -force.
        m.du_dgamma -= fxij * ry;
        m.virial += t.force * r;
        // d2/dgamma2 of V(r(gamma)) with dr_x/dgamma = r_y:
        // V'' (rx ry / r)^2 + V' ry^4 / r^3.
        let (uxy_r, uy2) = (ux * ry, uy * uy);
        m.d2u_dgamma2 += t.curvature * uxy_r * uxy_r - t.force * uy2 * uy2 * r;
    });
    let mut sum = S::zero();
    let mut max = S::zero();
    for (&a, &b) in fx.iter().zip(fy.iter()) {
        let f2 = a * a + b * b;
        sum += f2;
        max = max.max(f2);
    }
    m.sum_f2 = sum;
    m.max_f2 = max;
    m
}

/// `max_i max(|a_i|, |b_i|)` in [`LANES`] partial maxima (NaN is ignored,
/// as by [`Scalar::max`]).
#[inline(always)]
fn max_abs<S: Scalar>(a: &[S], b: &[S]) -> S {
    let mut max = [S::zero(); LANES];
    for (a, b) in a.chunks(LANES).zip(b.chunks(LANES)) {
        for l in 0..a.len().min(b.len()) {
            max[l] = max[l].max(a[l].abs()).max(b[l].abs());
        }
    }
    max.iter().fold(S::zero(), |m, &v| m.max(v))
}

/// `(sum_i |F_i|^2, max_i |F_i|^2)` in [`LANES`] partial sums and maxima
/// combined in a fixed order (vectorisable, and the same bits without SIMD).
#[inline(always)]
fn force_norms<S: Scalar>(fx: &[S], fy: &[S]) -> (S, S) {
    let z = S::zero();
    let (mut sum, mut max) = ([z; LANES], [z; LANES]);
    for (a, b) in fx.chunks(LANES).zip(fy.chunks(LANES)) {
        for l in 0..a.len().min(b.len()) {
            let f2 = a[l] * a[l] + b[l] * b[l];
            sum[l] += f2;
            max[l] = max[l].max(f2);
        }
    }
    let (mut s, mut m) = (z, z);
    for l in 0..LANES {
        s += sum[l];
        m = m.max(max[l]);
    }
    (s, m)
}

/// The smallest radius accepted: `1e-6`, or larger for the fixed-point type
/// so that the curvature `eps / d^2` stays far inside its range.
pub fn min_radius<S: Scalar>() -> f64 {
    libm::sqrt(libm::sqrt(1.0 / S::MAX_MAGNITUDE)).max(1e-6)
}

/// Rejects parameter and box combinations whose products would overflow the
/// scalar type: the strain drive `D_gamma A sigma` and `eps N` (energy sums).
fn check_scales<S: Scalar>(
    geom: &LeesEdwards<S>,
    params: &Params<S>,
    n: usize,
) -> Result<(), KernelError> {
    let max = libm::sqrt(S::MAX_MAGNITUDE);
    let area = geom.area().to_f64();
    let (name, v) = match params.ensemble {
        Ensemble::Stress { sigma } => ("sigma", sigma.to_f64()),
        Ensemble::Rate { rate } => ("rate", rate.to_f64()),
    };
    let drive = match params.ensemble {
        Ensemble::Stress { .. } => v.abs() * area * params.strain_mobility.to_f64(),
        Ensemble::Rate { .. } => v.abs(),
    };
    if drive > max {
        let bound = match params.ensemble {
            Ensemble::Stress { .. } => max / (area * params.strain_mobility.to_f64()),
            Ensemble::Rate { .. } => max,
        };
        return Err(KernelError::BadParameter {
            name,
            value: v,
            min: -bound,
            max: bound,
        });
    }
    let eps = params.eps.to_f64();
    if eps * n as f64 > max {
        return Err(KernelError::BadParameter {
            name: "eps",
            value: eps,
            min: 0.0,
            max: max / n as f64,
        });
    }
    Ok(())
}

/// `dgamma/dt` for the given `dU/dgamma` (box area `area`).
#[inline]
fn strain_rate<S: Scalar>(params: &Params<S>, area: S, du_dgamma: S) -> S {
    match params.ensemble {
        Ensemble::Stress { sigma } => params.strain_mobility * (area * sigma - du_dgamma),
        Ensemble::Rate { rate } => rate,
    }
}

impl<S: Scalar, B: AsRef<[S]> + AsMut<[S]>> System<S, B> {
    /// A validated system.
    ///
    /// `x`, `y`: reduced coordinates in `[0, Lx)` and `[0, Ly)`; `radius`:
    /// positive radii; `work`: at least `WORK_PER_PARTICLE * n` scalars.
    ///
    /// # Errors
    /// A [`KernelError`] naming the first problem: mismatched lengths, a
    /// coordinate outside the box or not finite, a non-positive radius, bad
    /// parameters, or a box too small for the largest contact distance.
    pub fn new(
        geom: LeesEdwards<S>,
        params: Params<S>,
        x: B,
        y: B,
        radius: B,
        work: B,
    ) -> Result<Self, KernelError> {
        params.validate()?;
        let n = x.as_ref().len();
        if n == 0 {
            return Err(KernelError::NoParticles);
        }
        for (what, len) in [("y", y.as_ref().len()), ("radius", radius.as_ref().len())] {
            if len != n {
                return Err(KernelError::LengthMismatch {
                    what,
                    expected: n,
                    got: len,
                });
            }
        }
        let need = n.saturating_mul(WORK_PER_PARTICLE);
        if work.as_ref().len() < need {
            return Err(KernelError::LengthMismatch {
                what: "work",
                expected: need,
                got: work.as_ref().len(),
            });
        }
        if n > u32::MAX as usize {
            return Err(KernelError::TooManyParticles {
                n,
                capacity: u32::MAX as usize,
            });
        }
        let (lx, ly) = (geom.lx(), geom.ly());
        for (what, vals, l) in [("x", x.as_ref(), lx), ("y", y.as_ref(), ly)] {
            for (index, &v) in vals.iter().enumerate() {
                if !v.is_finite() || v < S::zero() || v >= l {
                    return Err(KernelError::BadParticle {
                        what,
                        index,
                        value: v.to_f64(),
                    });
                }
            }
        }
        let side = lx.min(ly);
        let rmin = S::from_f64(min_radius::<S>());
        let mut rmax = S::zero();
        for (index, &r) in radius.as_ref().iter().enumerate() {
            if !r.is_finite() || r < rmin || r >= side {
                return Err(KernelError::BadParticle {
                    what: "radius",
                    index,
                    value: r.to_f64(),
                });
            }
            rmax = rmax.max(r);
        }
        let cutoff = rmax + rmax;
        if !(side > cutoff + cutoff) {
            return Err(KernelError::BoxTooSmall {
                side: side.to_f64(),
                required: (cutoff + cutoff).to_f64(),
            });
        }
        check_scales(&geom, &params, n)?;
        Ok(Self {
            geom,
            params,
            x,
            y,
            radius,
            work,
            n,
            cutoff,
        })
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.n
    }
    /// Always false: a system has at least one particle.
    pub fn is_empty(&self) -> bool {
        false
    }
    /// The box and strain.
    pub fn geometry(&self) -> &LeesEdwards<S> {
        &self.geom
    }
    /// The parameters.
    pub fn params(&self) -> &Params<S> {
        &self.params
    }
    /// Replaces the parameters (for example a new sigma).
    ///
    /// # Errors
    /// As [`Params::validate`]; the old parameters stay on error.
    pub fn set_params(&mut self, params: Params<S>) -> Result<(), KernelError> {
        params.validate()?;
        check_scales(&self.geom, &params, self.n)?;
        self.params = params;
        Ok(())
    }
    /// Restores the working strain and remap count (for example from a
    /// checkpoint). Coordinates are not touched.
    pub fn set_strain(&mut self, gamma: S, remaps: i64) -> Result<(), KernelError> {
        let g = LeesEdwards::new(self.geom.lx(), self.geom.ly(), gamma)?;
        self.geom = g;
        self.geom.set_strain(gamma, remaps);
        Ok(())
    }
    /// Reduced x coordinates, in `[0, Lx)`.
    pub fn x(&self) -> &[S] {
        self.x.as_ref()
    }
    /// Reduced y coordinates, in `[0, Ly)`.
    pub fn y(&self) -> &[S] {
        self.y.as_ref()
    }
    /// Radii.
    pub fn radius(&self) -> &[S] {
        self.radius.as_ref()
    }
    /// The interaction range used for neighbour searches: twice the largest
    /// radius.
    pub fn cutoff(&self) -> S {
        self.cutoff
    }
    /// The storage, handed back.
    pub fn into_parts(self) -> (LeesEdwards<S>, Params<S>, B, B, B, B) {
        (
            self.geom,
            self.params,
            self.x,
            self.y,
            self.radius,
            self.work,
        )
    }

    /// After [`Self::measure`]: the forces `(F_x, F_y)` (lab frame).
    /// After [`Self::step`]: the velocities the step applied, `(dx/dt, dy/dt)`
    /// in reduced coordinates (the Heun mean of the two stages; `dy/dt` is the
    /// lab transverse velocity, and the lab non-affine `v_x` is
    /// `dx/dt + gamma dy/dt` with the strain at the step's start).
    pub fn buffers(&self) -> (&[S], &[S]) {
        let w = self.work.as_ref();
        let n = self.n;
        (&w[..n], &w[n..2 * n])
    }

    /// Evaluates forces and pair sums at the current state. The forces are
    /// then in [`Self::buffers`].
    ///
    /// # Errors
    /// A capacity error from the neighbour structure.
    #[inline(always)]
    pub fn measure<N: Neighbours<S>>(&mut self, nb: &mut N) -> Result<Measurement<S>, KernelError> {
        let n = self.n;
        nb.prepare(
            &self.geom,
            self.x.as_ref(),
            self.y.as_ref(),
            self.radius.as_ref(),
            self.cutoff,
        )?;
        let (fx, rest) = self.work.as_mut().split_at_mut(n);
        Ok(evaluate(
            &self.geom,
            self.geom.gamma(),
            &self.params,
            self.cutoff,
            nb,
            self.x.as_ref(),
            self.y.as_ref(),
            self.radius.as_ref(),
            fx,
            &mut rest[..n],
            true,
        ))
    }

    /// One Heun (explicit trapezoidal) step of length `dt` for the whole state
    /// `(x_i, y_i, gamma)`, forces re-evaluated at the predicted state, the
    /// strain included. Coordinates are wrapped and the strain remapped at the
    /// end.
    ///
    /// # Errors
    /// [`KernelError::BadParameter`] for a `dt` that is not positive and
    /// finite; [`KernelError::StepTooLarge`] (state unchanged) if a stage
    /// would move anything by more than a quarter of the box; a capacity error
    /// from the neighbour structure (state unchanged).
    #[inline(always)]
    pub fn step<N: Neighbours<S>>(
        &mut self,
        nb: &mut N,
        dt: S,
    ) -> Result<StepReport<S>, KernelError> {
        let dtf = dt.to_f64();
        if !dt.is_finite() || !(dtf > 0.0) {
            return Err(KernelError::BadParameter {
                name: "dt",
                value: dtf,
                min: 0.0,
                max: f64::INFINITY,
            });
        }
        let n = self.n;
        let mobility = self.params.mobility;
        let limit = self.geom.lx().min(self.geom.ly()) * S::from_f64(0.25);
        let gamma0 = self.geom.gamma();

        // Stage 1: forces at the start.
        let m0 = self.measure(nb)?;
        let gd0 = strain_rate(&self.params, self.geom.area(), m0.du_dgamma);
        let (x, y) = (self.x.as_ref(), self.y.as_ref());
        let w = self.work.as_mut();
        let (k1x, w) = w.split_at_mut(n);
        let (k1y, w) = w.split_at_mut(n);
        let (xp, w) = w.split_at_mut(n);
        let (yp, w) = w.split_at_mut(n);
        let (fxp, w) = w.split_at_mut(n);
        let fyp = &mut w[..n];
        for i in 0..n {
            let (fx, fy) = (k1x[i], k1y[i]);
            k1x[i] = mobility * (fx - gamma0 * fy);
            k1y[i] = mobility * fy;
        }
        let fastest = max_abs(k1x, k1y);
        // Checked in f64 before any product with dt, which could overflow a
        // fixed-point type.
        let (limit_f, cutoff_f) = (limit.to_f64(), self.cutoff.to_f64());
        let too_large = |speed: S, strain_rate: S| {
            let moved = dtf * speed.to_f64();
            let affine = dtf * strain_rate.to_f64().abs() * cutoff_f;
            let worst = moved.max(affine);
            if worst < limit_f {
                Ok(())
            } else {
                Err(KernelError::StepTooLarge {
                    dt: dtf,
                    displacement: worst,
                })
            }
        };
        too_large(fastest, gd0)?;
        for i in 0..n {
            xp[i] = x[i] + dt * k1x[i];
            yp[i] = y[i] + dt * k1y[i];
        }
        let dgamma_pred = dt * gd0;
        let gamma_p = gamma0 + dgamma_pred;

        // Stage 2: forces at the predicted state (the strain included).
        let mut geom_p = self.geom;
        geom_p.advance(dgamma_pred);
        nb.prepare(&geom_p, xp, yp, self.radius.as_ref(), self.cutoff)?;
        let mp = evaluate(
            &geom_p,
            gamma_p,
            &self.params,
            self.cutoff,
            nb,
            xp,
            yp,
            self.radius.as_ref(),
            fxp,
            fyp,
            false,
        );
        let gdp = strain_rate(&self.params, self.geom.area(), mp.du_dgamma);
        let half_dt = dt * S::half();
        for i in 0..n {
            let k2x = mobility * (fxp[i] - gamma_p * fyp[i]);
            let k2y = mobility * fyp[i];
            // The corrector's change, then the step's mean velocity, which
            // replaces the first stage's slope.
            fxp[i] = half_dt * (k2x - k1x[i]);
            fyp[i] = half_dt * (k2y - k1y[i]);
            k1x[i] = (k1x[i] + k2x) * S::half();
            k1y[i] = (k1y[i] + k2y) * S::half();
        }
        let fastest = max_abs(k1x, k1y);
        let gamma_dot = (gd0 + gdp) * S::half();
        let err = max_abs(fxp, fyp).max((half_dt * (gdp - gd0)).abs());
        too_large(fastest, gamma_dot)?;

        // Commit.
        let (xs, ys) = (self.x.as_mut(), self.y.as_mut());
        let (lx, ly) = (self.geom.lx(), self.geom.ly());
        for i in 0..n {
            xs[i] += dt * k1x[i];
            ys[i] += dt * k1y[i];
        }
        // Wrapping: almost every particle is still inside, and checking that
        // first vectorises; only the few outside pay for the wrap.
        let inside = |c: S, l: S| c >= S::zero() && c < l;
        let outside = |v: &[S], l: S| v.iter().fold(false, |o, &c| o | !inside(c, l));
        if outside(xs, lx) {
            for v in xs.iter_mut().filter(|c| !inside(**c, lx)) {
                *v = self.geom.wrap_x(*v);
            }
        }
        if outside(ys, ly) {
            for v in ys.iter_mut().filter(|c| !inside(**c, ly)) {
                *v = self.geom.wrap_y(*v);
            }
        }
        self.geom.advance(dt * gamma_dot);
        let remaps = self.geom.remap(self.x.as_mut(), self.y.as_ref());

        let area = self.geom.area();
        Ok(StepReport {
            gamma_dot,
            gamma_dot_start: gd0,
            energy: m0.energy,
            pressure: m0.virial / (area + area),
            p_xy: m0.du_dgamma / area,
            d2u_dgamma2: m0.d2u_dgamma2,
            contacts: m0.contacts,
            sum_f2: m0.sum_f2,
            max_speed: mobility * m0.max_f2.sqrt(),
            heun_error: err,
            remaps,
        })
    }

    /// Estimates the largest relaxation rate of the linearised equations of
    /// motion of the whole state by power iteration on finite-difference
    /// Jacobian-vector products (one force evaluation each, up to
    /// `max_iterations`), never below the strain mode `D_gamma d2U/dgamma2`.
    /// Heun is stable for `dt < 2 / lambda_max` ([`Stiffness::stable_dt`]).
    ///
    /// The state is not changed; the work buffers are.
    ///
    /// # Errors
    /// A capacity error from the neighbour structure.
    #[inline(always)]
    pub fn stiffness<N: Neighbours<S>>(
        &mut self,
        nb: &mut N,
        max_iterations: u32,
    ) -> Result<Stiffness, KernelError> {
        let n = self.n;
        let m0 = self.measure(nb)?;
        let stress = matches!(self.params.ensemble, Ensemble::Stress { .. });
        let gd0 = strain_rate(&self.params, self.geom.area(), m0.du_dgamma);
        let gamma0 = self.geom.gamma();
        let mobility = self.params.mobility;
        let strain_mode = if stress {
            (self.params.strain_mobility * m0.d2u_dgamma2)
                .to_f64()
                .max(0.0)
        } else {
            0.0
        };
        let (x, y, radius) = (self.x.as_ref(), self.y.as_ref(), self.radius.as_ref());
        let w = self.work.as_mut();
        let (k1x, w) = w.split_at_mut(n);
        let (k1y, w) = w.split_at_mut(n);
        let (xp, w) = w.split_at_mut(n);
        let (yp, w) = w.split_at_mut(n);
        let (fxp, w) = w.split_at_mut(n);
        let (fyp, w) = w.split_at_mut(n);
        let (vx, w) = w.split_at_mut(n);
        let vy = &mut w[..n];
        for i in 0..n {
            let (fx, fy) = (k1x[i], k1y[i]);
            k1x[i] = mobility * (fx - gamma0 * fy);
            k1y[i] = mobility * fy;
        }
        // A deterministic start with components along every direction.
        let mut seed: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let mut vg = if stress { 1.0 } else { 0.0 };
        let mut norm2 = vg * vg;
        for i in 0..n {
            let (a, b) = (next(), next());
            vx[i] = S::from_f64(a);
            vy[i] = S::from_f64(b);
            norm2 += a * a + b * b;
        }
        // Step size for the finite differences, on a unit vector.
        let h = libm::sqrt(S::epsilon().to_f64()) * 4.0;
        let mut lambda = 0.0f64;
        let mut iterations = 0;
        let mut settled = 0;
        while iterations < max_iterations {
            iterations += 1;
            let scale = h / libm::sqrt(norm2).max(f64::MIN_POSITIVE);
            let s = S::from_f64(scale);
            for i in 0..n {
                xp[i] = x[i] + s * vx[i];
                yp[i] = y[i] + s * vy[i];
            }
            let gamma_p = gamma0 + S::from_f64(scale * vg);
            let mp = evaluate(
                &self.geom,
                gamma_p,
                &self.params,
                self.cutoff,
                nb,
                xp,
                yp,
                radius,
                fxp,
                fyp,
                false,
            );
            let gdp = strain_rate(&self.params, self.geom.area(), mp.du_dgamma);
            // J v (for the unit vector v / |v|), into vx, vy, vg.
            let inv_h = 1.0 / h;
            let mut jn2 = 0.0;
            for i in 0..n {
                let k2x = mobility * (fxp[i] - gamma_p * fyp[i]);
                let k2y = mobility * fyp[i];
                let a = (k2x - k1x[i]).to_f64() * inv_h;
                let b = (k2y - k1y[i]).to_f64() * inv_h;
                vx[i] = S::from_f64(a);
                vy[i] = S::from_f64(b);
                jn2 += a * a + b * b;
            }
            vg = if stress {
                (gdp - gd0).to_f64() * inv_h
            } else {
                0.0
            };
            jn2 += vg * vg;
            let estimate = libm::sqrt(jn2);
            if !(estimate > 0.0) || !estimate.is_finite() {
                break;
            }
            let change = (estimate - lambda).abs();
            lambda = estimate;
            norm2 = jn2;
            if change <= 1e-4 * estimate {
                settled += 1;
                if settled >= 3 {
                    break;
                }
            } else {
                settled = 0;
            }
        }
        Ok(Stiffness {
            lambda_max: lambda.max(strain_mode),
            strain_mode,
            iterations,
        })
    }
}
