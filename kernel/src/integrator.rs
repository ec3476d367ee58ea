//! The time step: Heun's method on the whole state, and a Rosenbrock
//! W-method (ROS2) that treats the strain mode linearly implicitly, so that
//! its stiffness, which grows with N, does not bound the step.
//!
//! Both are two-stage, second-order methods, the second stage at the
//! predicted state (the strain included). For the
//! state `y = (x_i, y_i, gamma)` with `y' = f(y)`:
//!
//! - **Heun** (explicit trapezoidal): `k1 = f(y)`, `k2 = f(y + dt k1)`,
//!   `y' = y + dt (k1 + k2)/2`. Stable for `dt < 2/lambda_max`, and under
//!   stress control `lambda_max >= D_gamma d2U/dgamma2 ~ N/4` near jamming.
//! - **ROS2** (Verwer, Spee, Blom and Hundsdorfer, SIAM J. Sci. Comput. 20,
//!   1456 (1999); second order for any approximation `J` of the Jacobian):
//!   `W = I - g dt J`, `W k1 = f(y)`, `W k2 = f(y + dt k1) - 2 k1`,
//!   `y' = y + dt (3/2 k1 + 1/2 k2)`, `g = 1 + 1/sqrt(2)`. Here `J` is
//!   zero but for its strain row: the strain's own stiffness `-c`, with
//!   `c = D_gamma d2U/dgamma2 >= 0` at the start of the step (clamped at 0),
//!   and the coupling `a = d(dgamma/dt)/dx`, how the strain rate changes as
//!   the particles move. `W` is then lower triangular: on the particles
//!   `W = 1` and the method *is* Heun's (the same formulas are used, so the
//!   same bits), and the strain's stage is `k_gamma = (f_gamma + g dt a.k_x)
//!   / w` with `w = 1 + g dt c`. With no contacts (`c = 0`) or under rate
//!   control (no strain mode) it is exactly Heun, bit for bit. With `dt c >>
//!   1` the strain relaxes to its quasi-static value (the method is L-stable
//!   for the strain mode: the stability function vanishes at infinity), and
//!   the step is limited by the particle modes alone
//!   ([`crate::System::stiffness_for`]).
//!
//!   The coupling is what keeps the slaved strain from lagging. Without it
//!   (`J = diag(0, ..., -c)`) the strain keeps pace with the particles only
//!   through a residual `D_gamma (A sigma - dU/dgamma)` about `0.7 c dt`
//!   times the rate it applies, a shear-stress deficit of relative size
//!   `~0.7 dt (d2U/dgamma2) gamma_dot / (A sigma)` that the particles feel
//!   and the power balance shows (5e-3 at dt = 0.2 near jamming). `a` is
//!   needed only along the stage velocities: along the first, `a.k1 =
//!   (f_gamma(x + dt k1, gamma) - f_gamma(x, gamma)) / dt`, one more force
//!   pair pass at the predicted positions and the old strain (`dU/dgamma`
//!   alone: the Verlet list skips the force scatter); `J`'s row is
//!   `a` projected on `k1`, so `a.k2 = a.k1 (k1.k2)/|k1|^2`. That `J` is fixed
//!   for the step, as a W-method needs, so the method stays second order.
//!   A ROS2 step with contacts under stress control costs two force
//!   evaluations and that pass, Heun's two evaluations.

use crate::error::{CapacityError, StepError};
use crate::forces::{max_abs, Measurement};
use crate::model::{strain_rate, Ensemble};
use crate::neighbours::{Configuration, Finish, Finishing, Forces, Neighbours};
use crate::scalar::Scalar;
use crate::state::{du_dgamma_at, evaluate_then, stages, System};

/// The time integrator of a step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Integrator {
    /// Heun's explicit trapezoidal method on the whole state: the
    /// reference. Its stable step shrinks as `1/N` under stress control.
    #[default]
    Heun,
    /// The ROS2 W-method, linearly implicit in the strain alone: a stable
    /// step set by the particle modes, independent of N. Identical to
    /// [`Integrator::Heun`] under rate control and without contacts.
    Ros2,
}

impl Integrator {
    /// Its name, as a configuration spells it (`"heun"`, `"ros2"`).
    pub fn name(self) -> &'static str {
        match self {
            Integrator::Heun => "heun",
            Integrator::Ros2 => "ros2",
        }
    }
}

/// `g = 1 + 1/sqrt(2)`, the ROS2 parameter that makes the method L-stable.
pub const ROS2_GAMMA: f64 = 1.0 + core::f64::consts::FRAC_1_SQRT_2;

/// What one step measured. All observables are those of the state at the
/// start of the step (its first force evaluation); `gamma_dot` is the strain
/// rate the step actually applied.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepReport<S> {
    /// Strain advanced by the step, over `dt` (Heun: the mean of
    /// `dgamma/dt` at the two stages).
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
    /// (or the strain) gets from the second stage, `dt/2 |f(pred) -
    /// f(start)|` for Heun. It scales as `dt^2` and estimates the local
    /// error.
    pub heun_error: S,
    /// Remaps applied at the end of the step (0 almost always).
    pub remaps: i32,
}

impl<S: Scalar, B: AsRef<[S]> + AsMut<[S]>> System<S, B> {
    /// One Heun step of length `dt`: [`Self::step_with`] with
    /// [`Integrator::Heun`].
    ///
    /// # Errors
    /// As [`Self::step_with`].
    #[inline(always)]
    pub fn step<N: Neighbours<S>>(
        &mut self,
        nb: &mut N,
        dt: S,
    ) -> Result<StepReport<S>, StepError> {
        self.step_with(nb, dt, Integrator::Heun)
    }

    /// One step of length `dt` for the whole state `(x_i, y_i, gamma)` with
    /// `method`, forces re-evaluated at the predicted state, the strain
    /// included. Coordinates are wrapped and the strain remapped at the end.
    ///
    /// # Errors
    /// [`StepError::BadTimeStep`] for a `dt` that is not positive and
    /// finite; [`StepError::TooLarge`] (state unchanged) if a stage would
    /// move anything by more than a quarter of the box; a capacity error
    /// from the neighbour structure (state unchanged).
    #[inline(always)]
    pub fn step_with<N: Neighbours<S>>(
        &mut self,
        nb: &mut N,
        dt: S,
        method: Integrator,
    ) -> Result<StepReport<S>, StepError> {
        self.step_inner(nb, dt, method, None)
    }

    /// [`Self::step_with`], also counting each particle's periodic images:
    /// `image_x[i]`, `image_y[i]` are updated so that the unwrapped reduced
    /// coordinates `x_i + image_x[i] Lx`, `y_i + image_y[i] Ly` and the
    /// unwrapped lab position `(x_u + gamma y_u, y_u)` change only by the
    /// motion of the step: a wrap into the box counts one image, and a remap
    /// of the strain by `k` periods adds `k image_y[i]` (and the wrap it
    /// makes) to `image_x[i]`. The coordinates, the strain and the report
    /// are exactly those of [`Self::step_with`] (the counters are only
    /// read off them). Counters wrap around at the `i32` range.
    ///
    /// # Errors
    /// As [`Self::step_with`], and [`CapacityError::TooManyParticles`] (in
    /// [`StepError::Capacity`], nothing changed) when either counter slice
    /// is shorter than the number of particles.
    #[inline(always)]
    pub fn step_tracking<N: Neighbours<S>>(
        &mut self,
        nb: &mut N,
        dt: S,
        method: Integrator,
        image_x: &mut [i32],
        image_y: &mut [i32],
    ) -> Result<StepReport<S>, StepError> {
        let short = image_x.len().min(image_y.len());
        if short < self.n {
            return Err(StepError::Capacity(CapacityError::TooManyParticles {
                n: self.n,
                capacity: short,
            }));
        }
        self.step_inner(nb, dt, method, Some((image_x, image_y)))
    }

    #[inline(always)]
    fn step_inner<N: Neighbours<S>>(
        &mut self,
        nb: &mut N,
        dt: S,
        method: Integrator,
        mut images: Option<(&mut [i32], &mut [i32])>,
    ) -> Result<StepReport<S>, StepError> {
        let dtf = dt.to_f64();
        if !dt.is_finite() || !(dtf > 0.0) {
            return Err(StepError::BadTimeStep { dt: dtf });
        }
        let n = self.n;
        let mobility = self.params.mobility;
        let limit = self.geom.lx().min(self.geom.ly()) * S::from_f64(0.25);
        let gamma0 = self.geom.gamma();

        // Stage 1: forces at the start, turned tile by tile into the first
        // stage's velocities and the predicted positions.
        let (m0, fastest) = self.first_stage(nb, Some(dt))?;
        let gd0 = m0.gamma_dot;
        // The strain's entry of W (1 for Heun, without a strain mode or
        // without contacts).
        let w = strain_w(
            method,
            &self.params.ensemble,
            self.params.strain_mobility,
            &m0,
            dt,
        );
        let st = stages(self.work.as_mut(), n);
        let (k1x, k1y, xp, yp, fxp, fyp) = (st.k1x, st.k1y, st.xp, st.yp, st.fxp, st.fyp);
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
                Err(StepError::TooLarge {
                    dt: dtf,
                    displacement: worst,
                })
            }
        };
        too_large(fastest, gd0)?;
        // ROS2's coupling: the strain row of `J` also holds how the strain
        // rate changes as the particles move, `a . v` with `a = d(dgamma/dt)
        // / dx` (see the module docs); measured along the first stage's
        // velocities by a difference of `dU/dgamma` over the stage at fixed
        // strain.
        let alpha = if w == S::one() {
            S::zero()
        } else {
            nb.rebuild(&self.geom, xp, yp, self.radius.as_ref(), self.cutoff)?;
            let at = Configuration {
                geom: &self.geom,
                gamma: gamma0,
                x: xp,
                y: yp,
                radius: self.radius.as_ref(),
            };
            let scratch = Forces {
                fx: &mut *fxp,
                fy: &mut *fyp,
            };
            let du = du_dgamma_at(at, &self.params, self.cutoff, nb, scratch);
            let moved = strain_rate(&self.params, self.geom.area(), du);
            (moved - gd0) / dt
        };
        let g_dt = S::from_f64(ROS2_GAMMA) * dt;
        // The strain's first stage, (W k1)_gamma = f_gamma: k1 = (f + g dt
        // a.k1x) / w (= f exactly for w = 1).
        let k1g = if w == S::one() {
            gd0
        } else {
            (gd0 + g_dt * alpha) / w
        };
        let dgamma_pred = dt * k1g;
        let gamma_p = gamma0 + dgamma_pred;

        // Stage 2: forces at the predicted state (the strain included).
        let mut geom_p = self.geom;
        geom_p.advance(dgamma_pred);
        nb.rebuild(&geom_p, xp, yp, self.radius.as_ref(), self.cutoff)?;
        let half_dt = dt * S::half();
        // ROS2's second particle stage is `f(pred) - 2 k1`; its overlap with
        // the first, `k1 . k2 / |k1|^2`, carries the coupling to the second
        // strain stage (`a` is known along `k1` only: J's strain row is `a`
        // projected on `k1`, a fixed matrix for the step, as a W-method
        // needs). Made tile by tile with the forces ([`SecondStage`]).
        let second = SecondStage {
            mobility,
            gamma: gamma_p,
            half_dt,
            coupled: w != S::one(),
        };
        let at = Configuration {
            geom: &geom_p,
            gamma: gamma_p,
            x: xp,
            y: yp,
            radius: self.radius.as_ref(),
        };
        let (mp, part) = evaluate_then(
            at,
            &self.params,
            self.cutoff,
            nb,
            Forces { fx: fxp, fy: fyp },
            Finishing {
                finish: &second,
                a: k1x,
                b: k1y,
            },
            false,
        );
        let gdp = strain_rate(&self.params, self.geom.area(), mp.du_dgamma);
        let (k12, k11, fastest) = (part.k12, part.k11, part.fastest);
        let (gamma_dot, strain_change) = if w == S::one() {
            // Heun, and ROS2 with W = I.
            ((gd0 + gdp) * S::half(), half_dt * (gdp - gd0))
        } else {
            // W k2 = f(pred) - 2 k1; the step applies 3/2 k1 + 1/2 k2, and
            // the second stage changes the predictor's strain by
            // dt (1/2 k1 + 1/2 k2).
            let along = if k11 > S::zero() {
                k12 / k11
            } else {
                S::zero()
            };
            let k2g = (gdp - (k1g + k1g) + g_dt * alpha * along) / w;
            let applied = S::from_f64(1.5) * k1g + S::half() * k2g;
            (applied, half_dt * (k1g + k2g))
        };
        let err = part.err.max(strain_change.abs());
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
            match images.as_mut() {
                None => {
                    for v in xs.iter_mut().filter(|c| !inside(**c, lx)) {
                        *v = self.geom.wrap_x(*v);
                    }
                }
                Some((ix, _)) => {
                    for (v, c) in xs.iter_mut().zip(ix.iter_mut()) {
                        if !inside(*v, lx) {
                            let before = *v;
                            *v = self.geom.wrap_x(before);
                            *c = c.wrapping_add(periods(before, *v, lx));
                        }
                    }
                }
            }
        }
        if outside(ys, ly) {
            match images.as_mut() {
                None => {
                    for v in ys.iter_mut().filter(|c| !inside(**c, ly)) {
                        *v = self.geom.wrap_y(*v);
                    }
                }
                Some((_, iy)) => {
                    for (v, c) in ys.iter_mut().zip(iy.iter_mut()) {
                        if !inside(*v, ly) {
                            let before = *v;
                            *v = self.geom.wrap_y(before);
                            *c = c.wrapping_add(periods(before, *v, ly));
                        }
                    }
                }
            }
        }
        self.geom.advance(dt * gamma_dot);
        let remaps = match images {
            None => self.geom.remap(self.x.as_mut(), self.y.as_ref()),
            Some((ix, iy)) => {
                let half = self.geom.gamma_window();
                let g = self.geom.gamma();
                if g >= -half && g < half {
                    0
                } else {
                    // The coordinates before the remap, in the corrector's
                    // buffer (free once the error is taken).
                    let before = &mut self.work.as_mut()[4 * n..5 * n];
                    before.copy_from_slice(self.x.as_ref());
                    let k = self.geom.remap(self.x.as_mut(), self.y.as_ref());
                    let shift = (lx * S::from_f64(k as f64) / ly).to_f64();
                    let (xs, ys) = (self.x.as_ref(), self.y.as_ref());
                    for i in 0..n {
                        let moved = before[i].to_f64() + shift * ys[i].to_f64();
                        let m = libm::round((moved - xs[i].to_f64()) / lx.to_f64());
                        let m = m.clamp(i32::MIN as f64, i32::MAX as f64) as i32;
                        ix[i] = ix[i].wrapping_add(k.wrapping_mul(iy[i])).wrapping_add(m);
                    }
                    k
                }
            }
        };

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
            max_speed: m0.max_speed,
            heun_error: err,
            remaps,
        })
    }
}

/// The second stage, done on each tile as its forces at the predicted state
/// are made: with the first stage's velocities `k1` in the arrays `a`, `b`,
/// the corrector's change `dt/2 (k2 - k1)` replaces the forces and the
/// step's mean velocity `(k1 + k2)/2` replaces `k1`; with `coupled` (ROS2's
/// strain stage), the overlaps `k1 . (f(pred) - 2 k1)` and `k1 . k1` too.
struct SecondStage<S> {
    mobility: S,
    gamma: S,
    half_dt: S,
    coupled: bool,
}

/// What [`SecondStage`] gives per tile: the overlaps, the largest mean
/// velocity component and the largest corrector change.
#[derive(Clone, Copy, Debug)]
struct SecondPart<S> {
    k12: S,
    k11: S,
    fastest: S,
    err: S,
}

impl<S: Scalar> Finish<S> for SecondStage<S> {
    type Part = SecondPart<S>;
    #[inline(always)]
    fn empty(&self) -> SecondPart<S> {
        let z = S::zero();
        SecondPart {
            k12: z,
            k11: z,
            fastest: z,
            err: z,
        }
    }
    #[inline(always)]
    fn tile(
        &self,
        _first: usize,
        fxp: &mut [S],
        fyp: &mut [S],
        k1x: &mut [S],
        k1y: &mut [S],
    ) -> SecondPart<S> {
        let n = fxp.len().min(fyp.len()).min(k1x.len()).min(k1y.len());
        let (fxp, fyp, k1x, k1y) = (&mut fxp[..n], &mut fyp[..n], &mut k1x[..n], &mut k1y[..n]);
        let (mobility, gamma_p, half_dt) = (self.mobility, self.gamma, self.half_dt);
        let (mut k12, mut k11) = (S::zero(), S::zero());
        if self.coupled {
            for i in 0..n {
                let k2x = mobility * (fxp[i] - gamma_p * fyp[i]) - (k1x[i] + k1x[i]);
                let k2y = mobility * fyp[i] - (k1y[i] + k1y[i]);
                k12 += k1x[i] * k2x + k1y[i] * k2y;
                k11 += k1x[i] * k1x[i] + k1y[i] * k1y[i];
            }
        }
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
        SecondPart {
            k12,
            k11,
            fastest: max_abs(k1x, k1y),
            err: max_abs(fxp, fyp),
        }
    }
    #[inline(always)]
    fn combine(&self, total: &mut SecondPart<S>, next: &SecondPart<S>) {
        total.k12 += next.k12;
        total.k11 += next.k11;
        total.fastest = total.fastest.max(next.fastest);
        total.err = total.err.max(next.err);
    }
}

/// The whole periods a wrap removed from a coordinate: `(before - after) /
/// L`, rounded (the wrap moves a coordinate by whole periods only).
#[inline(always)]
fn periods<S: Scalar>(before: S, after: S, l: S) -> i32 {
    let k = libm::round((before.to_f64() - after.to_f64()) / l.to_f64());
    k.clamp(i32::MIN as f64, i32::MAX as f64) as i32
}

/// The strain's entry `w = 1 + g dt c` of ROS2's `W`, with `c = D_gamma
/// d2U/dgamma2` clamped at 0 (a negative or non-finite curvature makes it
/// 1, as for Heun); exactly 1 for Heun and under rate control.
#[inline(always)]
pub(crate) fn strain_w<S: Scalar>(
    method: Integrator,
    ensemble: &Ensemble<S>,
    strain_mobility: S,
    m0: &Measurement<S>,
    dt: S,
) -> S {
    let stress = matches!(ensemble, Ensemble::Stress { .. });
    if method != Integrator::Ros2 || !stress {
        return S::one();
    }
    // In f64 first: dt c may exceed a fixed-point type's range.
    let c = (strain_mobility.to_f64() * m0.d2u_dgamma2.to_f64()).max(0.0);
    let gdc = ROS2_GAMMA * dt.to_f64() * c;
    if !(gdc > 0.0) || !gdc.is_finite() {
        return S::one();
    }
    if S::from_f64(gdc) == S::zero() {
        return S::one();
    }
    S::from_f64(1.0 + gdc.min(S::MAX_MAGNITUDE * 0.25))
}
