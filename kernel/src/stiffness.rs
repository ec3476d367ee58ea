//! The stiffness estimate that bounds a stable time step: the largest
//! relaxation rate of the linearised equations of motion, by power iteration
//! on the same force evaluation the steps use.
//!
//! Under stress control the strain mode's rate `D_gamma d2U/dgamma2` grows
//! with N (about N/4 near jamming), while the particle modes' stays near 4-5
//! at any N: Heun's limit `2/lambda_max` shrinks as `1/N`, ROS2's (the
//! strain implicit) does not.

use crate::error::CapacityError;
use crate::integrator::Integrator;
use crate::model::{strain_rate, Ensemble};
use crate::neighbours::{Configuration, Forces, Neighbours};
use crate::scalar::Scalar;
use crate::state::{evaluate, reduced_velocities, stages, System};

/// The largest relaxation rates of the linearised dynamics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stiffness {
    /// Estimate of the largest `|eigenvalue|` of the Jacobian of the modes
    /// the integrator treats explicitly (power iteration): for Heun the
    /// whole state's (at least `strain_mode`), for ROS2 the particles' at
    /// fixed strain.
    pub lambda_max: f64,
    /// `D_gamma d2U/dgamma2`, the strain mode's rate alone (stress control;
    /// zero under rate control, where the strain is not a degree of freedom).
    pub strain_mode: f64,
    /// Power iterations used.
    pub iterations: u32,
    /// The integrator the estimate is for.
    pub integrator: Integrator,
}

impl Stiffness {
    /// The stability limit `2 / lambda_max` (infinite without contacts): the
    /// explicit modes' Heun limit, for either integrator.
    pub fn stable_dt(&self) -> f64 {
        if self.lambda_max > 0.0 {
            2.0 / self.lambda_max
        } else {
            f64::INFINITY
        }
    }
}

impl<S: Scalar, B: AsRef<[S]> + AsMut<[S]>> System<S, B> {
    /// Heun's stiffness: [`Self::stiffness_for`] with [`Integrator::Heun`].
    ///
    /// # Errors
    /// A capacity error from the neighbour structure.
    #[inline(always)]
    pub fn stiffness<N: Neighbours<S>>(
        &mut self,
        nb: &mut N,
        max_iterations: u32,
    ) -> Result<Stiffness, CapacityError> {
        self.stiffness_for(nb, max_iterations, Integrator::Heun)
    }

    /// Estimates the largest relaxation rate of the modes that `method`
    /// integrates explicitly, by power iteration on finite-difference
    /// Jacobian-vector products of the equations of motion (one force
    /// evaluation each, up to `max_iterations`). Both integrators are stable
    /// for `dt < 2 / lambda_max` ([`Stiffness::stable_dt`]):
    ///
    /// - Heun: the whole state, the strain included; never below the strain
    ///   mode `D_gamma d2U/dgamma2`.
    /// - ROS2: the particles at fixed strain (the strain mode is implicit;
    ///   its rate is still reported as `strain_mode`).
    ///
    /// The state is not changed; the work buffers are.
    ///
    /// # Errors
    /// A capacity error from the neighbour structure.
    #[inline(always)]
    pub fn stiffness_for<N: Neighbours<S>>(
        &mut self,
        nb: &mut N,
        max_iterations: u32,
        method: Integrator,
    ) -> Result<Stiffness, CapacityError> {
        let n = self.n;
        let m0 = self.measure(nb)?;
        let stress = matches!(self.params.ensemble, Ensemble::Stress { .. });
        // Whether the strain takes part in the iteration.
        let strain_explicit = stress && method == Integrator::Heun;
        let gd0 = m0.gamma_dot;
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
        let st = stages(self.work.as_mut(), n);
        let (k1x, k1y, xp, yp, fxp, fyp) = (st.k1x, st.k1y, st.xp, st.yp, st.fxp, st.fyp);
        let (vx, w) = st.rest.split_at_mut(n);
        let vy = &mut w[..n];
        reduced_velocities(mobility, gamma0, k1x, k1y);
        // A deterministic start with components along every direction.
        let mut seed: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let mut vg = if strain_explicit { 1.0 } else { 0.0 };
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
            let at = Configuration {
                geom: &self.geom,
                gamma: gamma_p,
                x: xp,
                y: yp,
                radius,
            };
            let forces = Forces {
                fx: &mut *fxp,
                fy: &mut *fyp,
            };
            let mp = evaluate(at, &self.params, self.cutoff, nb, forces, false);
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
            vg = if strain_explicit {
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
            lambda_max: if strain_explicit {
                lambda.max(strain_mode)
            } else {
                lambda
            },
            strain_mode,
            iterations,
            integrator: method,
        })
    }
}
