//! The state of a sheared packing: the box and strain, the coordinates and
//! radii over caller-owned storage, validated once, and one force
//! evaluation of it ([`System::measure`]).
//!
//! The state is `(x_i, y_i, gamma)`, reduced coordinates in the box and the
//! working strain. The caller owns all storage: the coordinate and radius
//! arrays and a work array of [`WORK_PER_PARTICLE`] scalars per particle,
//! each any `B` that derefs to a slice (a `Vec`, an array, a `&mut [S]`).
//! Construction validates everything once; after that the methods do not
//! panic. The steps ([`System::step`]) and the stiffness estimate
//! ([`System::stiffness`]) are in modules of their own.

use crate::error::{CapacityError, ConfigError};
use crate::forces::{force_norms, max_abs, ForceField, LaneNorms, Measurement};
use crate::geometry::LeesEdwards;
use crate::model::{check_scales, min_radius, strain_rate, Params};
use crate::neighbours::{finish_tiles, Configuration, Finish, Finishing, Forces, Neighbours};
use crate::potential::pair_terms;
use crate::scalar::{zero, Scalar};

/// Scalars of work storage the system needs per particle.
pub const WORK_PER_PARTICLE: usize = 8;

/// A sheared packing of soft disks with caller-owned storage `B`.
#[derive(Clone, Debug)]
pub struct System<S: Scalar, B> {
    pub(crate) geom: LeesEdwards<S>,
    pub(crate) params: Params<S>,
    pub(crate) x: B,
    pub(crate) y: B,
    pub(crate) radius: B,
    pub(crate) work: B,
    pub(crate) n: usize,
    pub(crate) cutoff: S,
}

/// `dU/dgamma` alone at `at` (ROS2's coupling): the same bits as
/// [`evaluate`]'s, with the force arrays as scratch (their contents
/// afterwards unspecified) for a structure that has no cheaper pass.
#[inline(always)]
pub(crate) fn du_dgamma_at<S: Scalar, N: Neighbours<S>>(
    at: Configuration<'_, S>,
    params: &Params<S>,
    cutoff: S,
    nb: &mut N,
    mut forces: Forces<'_, S>,
) -> S {
    for v in forces.fx.iter_mut().chain(forces.fy.iter_mut()) {
        *v = S::zero();
    }
    let field = ForceField {
        potential: params.potential,
        eps: params.eps,
        observables: false,
        forces: false,
    };
    match nb.accumulate_forces(at, &field, forces.reborrow()) {
        Some(m) => m.du_dgamma,
        None => evaluate(at, params, cutoff, nb, forces, false).du_dgamma,
    }
}

/// Evaluates forces (into `forces`) and pair sums at `at`: all of them if
/// `observables`, else at least the forces and `dU/dgamma` (what a stage of
/// the step needs).
#[inline(always)]
pub(crate) fn evaluate<S: Scalar, N: Neighbours<S>>(
    at: Configuration<'_, S>,
    params: &Params<S>,
    cutoff: S,
    nb: &mut N,
    mut forces: Forces<'_, S>,
    observables: bool,
) -> Measurement<S> {
    let (mut m, ()) = evaluate_then(
        at,
        params,
        cutoff,
        nb,
        forces.reborrow(),
        Finishing::none(),
        observables,
    );
    if observables {
        let (sum, max) = force_norms(forces.fx, forces.fy);
        m.sum_f2 = sum;
        m.max_f2 = max;
    }
    m
}

/// [`evaluate`] without the particle norms, then `then` on every
/// particle's force ([`Neighbours::accumulate_then`]: tile by tile, the
/// parts combined in tile order, the same bits on every path).
#[inline(always)]
pub(crate) fn evaluate_then<S: Scalar, N: Neighbours<S>, F: Finish<S>>(
    at: Configuration<'_, S>,
    params: &Params<S>,
    cutoff: S,
    nb: &mut N,
    mut forces: Forces<'_, S>,
    mut then: Finishing<'_, S, F>,
    observables: bool,
) -> (Measurement<S>, F::Part) {
    let (potential, eps) = (params.potential, params.eps);
    let field = ForceField {
        potential,
        eps,
        observables,
        forces: true,
    };
    if let Some(done) = nb.accumulate_then(at, &field, forces.reborrow(), then.reborrow()) {
        return done;
    }
    let Configuration {
        geom,
        gamma,
        x,
        y,
        radius,
    } = at;
    let Forces { fx, fy } = forces;
    zero(fx);
    zero(fy);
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
    let part = finish_tiles(Forces { fx, fy }, then);
    (m, part)
}

/// The first evaluation of a step, done on each tile as its forces are
/// made: the particle norms of the lab forces and, with `predict`, the
/// first stage in place of the forces (`k = (D (F_x - gamma F_y), D F_y)`,
/// the reduced velocities), its largest component and the predicted
/// positions `x + dt k` into the arrays `a`, `b`.
pub(crate) struct FirstStage<'a, S> {
    pub mobility: S,
    pub gamma: S,
    pub dt: S,
    pub x: &'a [S],
    pub y: &'a [S],
    pub predict: bool,
}

/// What [`FirstStage`] gives per tile.
#[derive(Clone, Copy, Debug)]
pub(crate) struct FirstPart<S> {
    pub norms: LaneNorms<S>,
    pub fastest: S,
}

impl<S: Scalar> Finish<S> for FirstStage<'_, S> {
    type Part = FirstPart<S>;
    #[inline(always)]
    fn empty(&self) -> FirstPart<S> {
        FirstPart {
            norms: LaneNorms::zero(),
            fastest: S::zero(),
        }
    }
    #[inline(always)]
    fn tile(
        &self,
        first: usize,
        fx: &mut [S],
        fy: &mut [S],
        xp: &mut [S],
        yp: &mut [S],
    ) -> FirstPart<S> {
        let norms = LaneNorms::of(fx, fy);
        if !self.predict {
            return FirstPart {
                norms,
                fastest: S::zero(),
            };
        }
        reduced_velocities(self.mobility, self.gamma, fx, fy);
        let fastest = max_abs(fx, fy);
        let (x, y) = (
            self.x.get(first..).unwrap_or(&[]),
            self.y.get(first..).unwrap_or(&[]),
        );
        let n = fx.len().min(fy.len()).min(xp.len()).min(yp.len());
        let n = n.min(x.len()).min(y.len());
        for i in 0..n {
            xp[i] = x[i] + self.dt * fx[i];
            yp[i] = y[i] + self.dt * fy[i];
        }
        FirstPart { norms, fastest }
    }
    #[inline(always)]
    fn combine(&self, total: &mut FirstPart<S>, next: &FirstPart<S>) {
        total.norms.add(&next.norms);
        total.fastest = total.fastest.max(next.fastest);
    }
}

impl<S: Scalar, B: AsRef<[S]> + AsMut<[S]>> System<S, B> {
    /// A validated system.
    ///
    /// `x`, `y`: reduced coordinates in `[0, Lx)` and `[0, Ly)`; `radius`:
    /// positive radii; `work`: at least `WORK_PER_PARTICLE * n` scalars.
    ///
    /// # Errors
    /// A [`ConfigError`] naming the first problem: mismatched lengths, a
    /// coordinate outside the box or not finite, a non-positive radius, bad
    /// parameters, or a box too small for the largest contact distance.
    pub fn new(
        geom: LeesEdwards<S>,
        params: Params<S>,
        x: B,
        y: B,
        radius: B,
        work: B,
    ) -> Result<Self, ConfigError> {
        params.validate()?;
        let n = x.as_ref().len();
        if n == 0 {
            return Err(ConfigError::NoParticles);
        }
        for (what, len) in [("y", y.as_ref().len()), ("radius", radius.as_ref().len())] {
            if len != n {
                return Err(ConfigError::LengthMismatch {
                    what,
                    expected: n,
                    got: len,
                });
            }
        }
        let need = n.saturating_mul(WORK_PER_PARTICLE);
        if work.as_ref().len() < need {
            return Err(ConfigError::LengthMismatch {
                what: "work",
                expected: need,
                got: work.as_ref().len(),
            });
        }
        if n > u32::MAX as usize {
            return Err(ConfigError::TooManyParticles {
                n,
                capacity: u32::MAX as usize,
            });
        }
        let (lx, ly) = (geom.lx(), geom.ly());
        for (what, vals, l) in [("x", x.as_ref(), lx), ("y", y.as_ref(), ly)] {
            for (index, &v) in vals.iter().enumerate() {
                if !v.is_finite() || v < S::zero() || v >= l {
                    return Err(ConfigError::BadParticle {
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
                return Err(ConfigError::BadParticle {
                    what: "radius",
                    index,
                    value: r.to_f64(),
                });
            }
            rmax = rmax.max(r);
        }
        let cutoff = rmax + rmax;
        if !(side > cutoff + cutoff) {
            return Err(ConfigError::BoxTooSmall {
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
    pub fn set_params(&mut self, params: Params<S>) -> Result<(), ConfigError> {
        params.validate()?;
        check_scales(&self.geom, &params, self.n)?;
        self.params = params;
        Ok(())
    }
    /// Restores the working strain and remap count (for example from a
    /// checkpoint). Coordinates are not touched.
    ///
    /// # Errors
    /// As [`LeesEdwards::new`] for a strain that is not finite or too large
    /// for the scalar type; the old strain stays on error.
    pub fn set_strain(&mut self, gamma: S, remaps: i64) -> Result<(), ConfigError> {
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

    /// Evaluates forces and pair sums at the current state, with the strain
    /// rate and the largest particle speed. The forces are then in
    /// [`Self::buffers`].
    ///
    /// # Errors
    /// A capacity error from the neighbour structure.
    #[inline(always)]
    pub fn measure<N: Neighbours<S>>(
        &mut self,
        nb: &mut N,
    ) -> Result<Measurement<S>, CapacityError> {
        Ok(self.first_stage(nb, None)?.0)
    }

    /// The first evaluation of a step (with `dt`) or of a measurement
    /// (`None`): the forces at the current state with every observable,
    /// the strain rate and the largest speed, finished tile by tile
    /// ([`FirstStage`]); with `dt`, the work array then holds the first
    /// stage's velocities and the predicted positions ([`stages`]), and the
    /// second value is the largest velocity component.
    #[inline(always)]
    pub(crate) fn first_stage<N: Neighbours<S>>(
        &mut self,
        nb: &mut N,
        dt: Option<S>,
    ) -> Result<(Measurement<S>, S), CapacityError> {
        let n = self.n;
        let (x, y, radius) = (self.x.as_ref(), self.y.as_ref(), self.radius.as_ref());
        nb.rebuild(&self.geom, x, y, radius, self.cutoff)?;
        let gamma = self.geom.gamma();
        let st = stages(self.work.as_mut(), n);
        let finish = FirstStage {
            mobility: self.params.mobility,
            gamma,
            dt: dt.unwrap_or(S::zero()),
            x,
            y,
            predict: dt.is_some(),
        };
        let at = Configuration {
            geom: &self.geom,
            gamma,
            x,
            y,
            radius,
        };
        let (mut m, part) = evaluate_then(
            at,
            &self.params,
            self.cutoff,
            nb,
            Forces {
                fx: st.k1x,
                fy: st.k1y,
            },
            Finishing {
                finish: &finish,
                a: st.xp,
                b: st.yp,
            },
            true,
        );
        let (sum, max) = part.norms.finish();
        m.sum_f2 = sum;
        m.max_f2 = max;
        m.gamma_dot = strain_rate(&self.params, self.geom.area(), m.du_dgamma);
        m.max_speed = self.params.mobility * m.max_f2.sqrt();
        Ok((m, part.fastest))
    }
}

/// The work buffers of one step, each `n` long: the first stage's slopes
/// (forces on entry), the predicted coordinates, and the forces at the
/// predicted state; `rest` is what is left of the work array.
pub(crate) struct Stages<'a, S> {
    pub k1x: &'a mut [S],
    pub k1y: &'a mut [S],
    pub xp: &'a mut [S],
    pub yp: &'a mut [S],
    pub fxp: &'a mut [S],
    pub fyp: &'a mut [S],
    pub rest: &'a mut [S],
}

/// Splits the work array (at least [`WORK_PER_PARTICLE`] `n` scalars, as
/// [`System::new`] checked) into the buffers of a step.
#[inline(always)]
pub(crate) fn stages<S>(w: &mut [S], n: usize) -> Stages<'_, S> {
    let (k1x, w) = w.split_at_mut(n);
    let (k1y, w) = w.split_at_mut(n);
    let (xp, w) = w.split_at_mut(n);
    let (yp, w) = w.split_at_mut(n);
    let (fxp, w) = w.split_at_mut(n);
    let (fyp, rest) = w.split_at_mut(n);
    Stages {
        k1x,
        k1y,
        xp,
        yp,
        fxp,
        fyp,
        rest,
    }
}

/// Turns lab forces `(F_x, F_y)` in place into reduced velocities
/// `(D (F_x - gamma F_y), D F_y)`: the particles' equations of motion.
#[inline(always)]
pub(crate) fn reduced_velocities<S: Scalar>(mobility: S, gamma: S, fx: &mut [S], fy: &mut [S]) {
    for (a, b) in fx.iter_mut().zip(fy.iter_mut()) {
        let (f1, f2) = (*a, *b);
        *a = mobility * (f1 - gamma * f2);
        *b = mobility * f2;
    }
}
