//! A fully linearly implicit step with error control: ROS2 with the whole
//! Jacobian, for small stress, where the step of [`crate::Integrator::Ros2`]
//! is held near 0.2 by the stiffest contacts while the flow would allow far
//! longer ones (`docs/studies/implicit_step.md`: about 4x fewer force
//! evaluations per unit time at sigma = 1e-5, N = 1024, 6-13x at 1e-6).
//!
//! **The method.** In reduced coordinates `q = (x_1 .. x_N, y_1 .. y_N,
//! gamma)` the dynamics is a gradient flow `dq/dt = f(q) = -Mob grad (U - A
//! sigma gamma)` with the block-diagonal mobility `Mob = diag(D M_i,
//! D_gamma)`, `M_i = [[1 + gamma^2, -gamma], [-gamma, 1]]`. The step is ROS2
//! (Verwer et al. 1999, as in [`crate::integrator`]) with `J = -Mob H`, `H`
//! the exact Hessian of `U` in `q` at the step's start, the strain row and
//! column included (the term `dMob/dgamma grad U` is left out, which a
//! W-method allows):
//!
//! ```text
//! W = I - g dt J,  W k1 = f(q),  W k2 = f(q + dt k1) - 2 k1,
//! q' = q + dt (3/2 k1 + 1/2 k2),  g = 1 + 1/sqrt(2).
//! ```
//!
//! `W = Mob (Mob^-1 + g dt H)`, so each stage is the symmetric system
//! `(Mob^-1 + g dt H) k = Mob^-1 rhs`, solved by conjugate gradients with a
//! block-Jacobi preconditioner (the 2x2 block of each particle and the
//! strain entry), started from the last accepted step's stage and stopped
//! when the residual's 2-norm is below `cg_fraction tolerance / dt`. The
//! Hessian-vector product runs over a contact list made once per step (the
//! pairs in contact at its start, from [`Neighbours::for_each_pair`], with
//! their 2x2 blocks `T^T K T` and strain columns), stored in caller-owned
//! buffers. Under rate control the strain is imposed: its row and column
//! are left out and its stages are the rate itself, exactly.
//!
//! **Step control.** The error estimate is the largest coordinate (the
//! strain included) of `dt/2 (k1 + k2)`, the difference from the embedded
//! first-order solution `q + dt k1`. A step is accepted when it is at most
//! the tolerance; the next one is then `dt min(2, max(0.2, 0.9
//! sqrt(tol/err)))`; a rejected one is retried at `dt max(0.1, min(0.9, 0.9
//! sqrt(tol/err)))` (0.3 where CG failed, for example on an indefinite `W`).
//! [`System::step_implicit`] returns after one accepted step and says how
//! many were rejected before it and how many CG iterations all took.
//!
//! **Why it is not faster still** (the study): contacts that form inside a
//! step are missing from its Jacobian and kick the error estimate, so the
//! accepted step settles at a few time units at sigma = 1e-5, not the
//! thousands the particle speeds would allow.
//!
//! The forces are those of the explicit steps (a structure's vectorised
//! loop where it has one); the contact list is made by the generic pair
//! loop ([`Neighbours::for_each_pair`]).

use crate::error::{CapacityError, ConfigError, StepError};
use crate::forces::Measurement;
use crate::geometry::LeesEdwards;
use crate::integrator::{StepReport, ROS2_GAMMA};
use crate::model::{Ensemble, Params};
use crate::neighbours::Neighbours;
use crate::potential::pair_terms;
use crate::scalar::Scalar;
use crate::state::System;

/// Scalars of [`Implicit`]'s vector storage per particle (with
/// [`IMPLICIT_WORK_EXTRA`] more in all): ten vectors of the whole state and
/// the preconditioner's blocks.
pub const IMPLICIT_WORK_PER_PARTICLE: usize = 23;
/// Scalars of [`Implicit`]'s vector storage beyond
/// [`IMPLICIT_WORK_PER_PARTICLE`] per particle.
pub const IMPLICIT_WORK_EXTRA: usize = 11;
/// Scalars per stored contact (its 2x2 Hessian block and strain column).
pub const IMPLICIT_COEFFS_PER_CONTACT: usize = 5;
/// Indices per stored contact (`i`, `j`).
pub const IMPLICIT_INDICES_PER_CONTACT: usize = 2;

/// The parameters of the error-controlled step. The defaults are the
/// study's (`docs/studies/implicit_step.md`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImplicitParams {
    /// Largest accepted error estimate: the largest change of a coordinate
    /// (or the strain) between the step and its embedded first-order
    /// solution. Default `1e-5`, which reproduced ROS2's statistics to 0.1%
    /// in the study.
    pub tolerance: f64,
    /// CG stops when the 2-norm of a stage's residual is below
    /// `cg_fraction * tolerance / dt`. Default `0.1`.
    pub cg_fraction: f64,
    /// The first step's length (before any is accepted). Default `0.1`.
    pub dt_initial: f64,
    /// Longest step. Default `1e4`.
    pub dt_max: f64,
    /// Shortest step: a rejection below it is an error. Default `1e-8`.
    pub dt_min: f64,
    /// CG iterations per stage before the solve counts as failed (and the
    /// step is retried shorter). Default `2000`.
    pub max_cg_iterations: u32,
    /// Rejections in a row before a step is an error. Default `60`.
    pub max_rejections: u32,
}

impl Default for ImplicitParams {
    fn default() -> Self {
        Self {
            tolerance: 1e-5,
            cg_fraction: 0.1,
            dt_initial: 0.1,
            dt_max: 1e4,
            dt_min: 1e-8,
            max_cg_iterations: 2000,
            max_rejections: 60,
        }
    }
}

impl ImplicitParams {
    /// Checks that every field is positive and finite and the step bounds
    /// are ordered.
    ///
    /// # Errors
    /// [`ConfigError::BadParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |name, value: f64, min, max| ConfigError::BadParameter {
            name,
            value,
            min,
            max,
        };
        for (name, v) in [
            ("tolerance", self.tolerance),
            ("cg_fraction", self.cg_fraction),
            ("dt_initial", self.dt_initial),
            ("dt_max", self.dt_max),
            ("dt_min", self.dt_min),
        ] {
            if !(v > 0.0) || !v.is_finite() {
                return Err(bad(name, v, 0.0, f64::INFINITY));
            }
        }
        if !(self.dt_min <= self.dt_max) {
            return Err(bad("dt_min", self.dt_min, 0.0, self.dt_max));
        }
        if self.max_cg_iterations == 0 {
            return Err(bad("max_cg_iterations", 0.0, 1.0, u32::MAX as f64));
        }
        Ok(())
    }
}

/// The controller and the storage of the fully linearly implicit ROS2 step
/// ([`System::step_implicit`]: `W = I - g dt J` with `J = -Mob H` on the
/// whole state, the strain included, each stage solved by block-Jacobi CG
/// over the step's contact list, each step accepted when its embedded error
/// estimate meets [`ImplicitParams::tolerance`]; the method and its
/// measurements: `docs/integrators.md`) for a system of `n` particles: the next step length, the last accepted step's stages (CG's
/// starting guesses) and the work vectors, all in caller-owned buffers:
/// `work` (at least [`Implicit::work_len`] scalars), `coeffs` and `pairs`
/// (the contact list: [`IMPLICIT_COEFFS_PER_CONTACT`] scalars and
/// [`IMPLICIT_INDICES_PER_CONTACT`] indices a contact; a step with more
/// contacts than they hold fails with [`CapacityError::TooManyPairs`],
/// nothing changed).
#[derive(Clone, Debug)]
pub struct Implicit<S, B, P> {
    params: ImplicitParams,
    n: usize,
    dt: f64,
    warm: bool,
    work: B,
    coeffs: B,
    pairs: P,
    _scalar: core::marker::PhantomData<S>,
}

/// What [`System::step_implicit`] did: the accepted step's report (its
/// observables at the start, `heun_error` the accepted error estimate), its
/// length, and the cost of getting there.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImplicitReport<S> {
    /// As [`System::step_with`]'s, for the accepted step.
    pub step: StepReport<S>,
    /// The accepted step's length.
    pub dt: f64,
    /// Tries rejected before it.
    pub rejected: u32,
    /// CG iterations of all tries (both stages).
    pub cg_iterations: u32,
    /// Contacts in the step's Hessian (those at its start).
    pub hessian_contacts: u32,
}

impl<S: Scalar, B: AsRef<[S]> + AsMut<[S]>, P: AsRef<[u32]> + AsMut<[u32]>> Implicit<S, B, P> {
    /// Scalars of vector storage `work` needs for `n` particles.
    pub fn work_len(n: usize) -> usize {
        IMPLICIT_WORK_PER_PARTICLE * n + IMPLICIT_WORK_EXTRA
    }

    /// A controller for `n` particles with no previous step (the first step
    /// has length `params.dt_initial`, CG starts from zero).
    ///
    /// # Errors
    /// As [`ImplicitParams::validate`]; [`ConfigError::LengthMismatch`] for
    /// a `work` shorter than [`Self::work_len`].
    pub fn new(
        params: ImplicitParams,
        n: usize,
        work: B,
        coeffs: B,
        pairs: P,
    ) -> Result<Self, ConfigError> {
        params.validate()?;
        let need = Self::work_len(n);
        if work.as_ref().len() < need {
            return Err(ConfigError::LengthMismatch {
                what: "implicit work",
                expected: need,
                got: work.as_ref().len(),
            });
        }
        Ok(Self {
            params,
            n,
            dt: params.dt_initial.min(params.dt_max),
            warm: false,
            work,
            coeffs,
            pairs,
            _scalar: core::marker::PhantomData,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &ImplicitParams {
        &self.params
    }
    /// The length of the next step's first try.
    pub fn dt(&self) -> f64 {
        self.dt
    }
    /// Contacts the contact list can hold.
    pub fn contact_capacity(&self) -> usize {
        (self.coeffs.as_ref().len() / IMPLICIT_COEFFS_PER_CONTACT)
            .min(self.pairs.as_ref().len() / IMPLICIT_INDICES_PER_CONTACT)
    }
    /// The last accepted step's stages `k1`, `k2` (each `2n + 1` long: the
    /// `x`, then the `y` components, then the strain's), if there was one:
    /// with [`Self::dt`], what a checkpoint needs to resume the same steps.
    pub fn stages(&self) -> Option<(&[S], &[S])> {
        if !self.warm {
            return None;
        }
        let m = 2 * self.n + 1;
        let w = self.work.as_ref();
        Some((&w[..m], &w[m..2 * m]))
    }
    /// Restores the controller: the next step's length and the last
    /// accepted stages (`None`: as new). Slices shorter than `2n + 1` count
    /// as none.
    pub fn restore(&mut self, dt: f64, stages: Option<(&[S], &[S])>) {
        if dt > 0.0 && dt.is_finite() {
            self.dt = dt.min(self.params.dt_max);
        }
        let m = 2 * self.n + 1;
        self.warm = false;
        if let Some((a, b)) = stages {
            if a.len() >= m && b.len() >= m {
                let w = self.work.as_mut();
                w[..m].copy_from_slice(&a[..m]);
                w[m..2 * m].copy_from_slice(&b[..m]);
                self.warm = true;
            }
        }
    }
    /// The storage, handed back.
    pub fn into_parts(self) -> (B, B, P) {
        (self.work, self.coeffs, self.pairs)
    }
}

/// The contact list's view: indices, coefficients and the strain's own
/// entry `d2U/dgamma2`.
struct Contacts<'a, S> {
    pairs: &'a [u32],
    coeffs: &'a [S],
    hgg: S,
    /// The strain row and column take part (stress control).
    strain: bool,
}

/// The linear operator `Mob^-1 + c H` at strain `gamma`.
struct Operator<'a, S> {
    n: usize,
    c: S,
    gamma: S,
    inv_d: S,
    inv_dg: S,
    contacts: Contacts<'a, S>,
}

impl<S: Scalar> Operator<'_, S> {
    /// `out = (Mob^-1 + c H) v`.
    #[inline(always)]
    fn apply(&self, v: &[S], out: &mut [S]) {
        let n = self.n;
        let (g, inv_d, c) = (self.gamma, self.inv_d, self.c);
        let (vx, rest) = v.split_at(n);
        let (vy, vg) = rest.split_at(n);
        let vg = vg[0];
        let (ox, rest) = out.split_at_mut(n);
        let (oy, og) = rest.split_at_mut(n);
        for i in 0..n {
            let (a, b) = (vx[i], vy[i]);
            ox[i] = inv_d * (a + g * b);
            oy[i] = inv_d * (g * a + (S::one() + g * g) * b);
        }
        let ct = &self.contacts;
        let mut acc_g = S::zero();
        let vgs = if ct.strain { vg } else { S::zero() };
        for (ij, a) in ct
            .pairs
            .chunks_exact(2)
            .zip(ct.coeffs.chunks_exact(IMPLICIT_COEFFS_PER_CONTACT))
        {
            let (i, j) = (ij[0] as usize, ij[1] as usize);
            let dx = vx[i] - vx[j];
            let dy = vy[i] - vy[j];
            let tx = c * (a[0] * dx + a[1] * dy + a[3] * vgs);
            let ty = c * (a[1] * dx + a[2] * dy + a[4] * vgs);
            ox[i] += tx;
            oy[i] += ty;
            ox[j] -= tx;
            oy[j] -= ty;
            acc_g += a[3] * dx + a[4] * dy;
        }
        og[0] = if ct.strain {
            self.inv_dg * vg + c * (acc_g + ct.hgg * vg)
        } else {
            vg
        };
    }

    /// The block-Jacobi preconditioner into `pre` (`3n + 1`: per particle
    /// the inverse 2x2 block `xx`, `xy`, `yy`, then the strain's inverse).
    /// A block that is not positive definite is replaced by `Mob^-1`'s.
    #[inline(always)]
    fn precondition(&self, pre: &mut [S]) {
        let n = self.n;
        let (g, inv_d, c) = (self.gamma, self.inv_d, self.c);
        let (pxx, rest) = pre.split_at_mut(n);
        let (pxy, rest) = rest.split_at_mut(n);
        let (pyy, pg) = rest.split_at_mut(n);
        for i in 0..n {
            pxx[i] = inv_d;
            pxy[i] = inv_d * g;
            pyy[i] = inv_d * (S::one() + g * g);
        }
        let ct = &self.contacts;
        for (ij, a) in ct
            .pairs
            .chunks_exact(2)
            .zip(ct.coeffs.chunks_exact(IMPLICIT_COEFFS_PER_CONTACT))
        {
            for k in [ij[0] as usize, ij[1] as usize] {
                pxx[k] += c * a[0];
                pxy[k] += c * a[1];
                pyy[k] += c * a[2];
            }
        }
        for i in 0..n {
            let (mut a, mut b, mut d) = (pxx[i].to_f64(), pxy[i].to_f64(), pyy[i].to_f64());
            let mut det = a * d - b * b;
            if !(a > 0.0) || !(det > 0.0) || !det.is_finite() {
                let (gf, id) = (g.to_f64(), inv_d.to_f64());
                (a, b, d) = (id, id * gf, id * (1.0 + gf * gf));
                det = a * d - b * b;
            }
            pxx[i] = S::from_f64(d / det);
            pxy[i] = S::from_f64(-b / det);
            pyy[i] = S::from_f64(a / det);
        }
        pg[0] = if ct.strain {
            let w = (self.inv_dg + c * ct.hgg).to_f64();
            let w = if w > 0.0 && w.is_finite() {
                w
            } else {
                self.inv_dg.to_f64()
            };
            S::from_f64(1.0 / w)
        } else {
            S::one()
        };
    }
}

/// `z = P r` with the preconditioner's blocks `pre`.
#[inline(always)]
fn apply_pre<S: Scalar>(n: usize, pre: &[S], r: &[S], z: &mut [S]) {
    let (pxx, rest) = pre.split_at(n);
    let (pxy, rest) = rest.split_at(n);
    let (pyy, pg) = rest.split_at(n);
    let (rx, rest) = r.split_at(n);
    let (ry, rg) = rest.split_at(n);
    let (zx, rest) = z.split_at_mut(n);
    let (zy, zg) = rest.split_at_mut(n);
    for i in 0..n {
        zx[i] = pxx[i] * rx[i] + pxy[i] * ry[i];
        zy[i] = pxy[i] * rx[i] + pyy[i] * ry[i];
    }
    zg[0] = pg[0] * rg[0];
}

/// Lanes of the dot products: fixed, so every instruction set sums in the
/// same order and gives the same bits.
const DOT_LANES: usize = 8;

/// `a . b` in `f64`, summed in [`DOT_LANES`] lanes (then the lanes in
/// order).
#[inline(always)]
fn dot<S: Scalar>(a: &[S], b: &[S]) -> f64 {
    let len = a.len().min(b.len());
    let (a, b) = (&a[..len], &b[..len]);
    let mut lanes = [0.0f64; DOT_LANES];
    let mut ca = a.chunks_exact(DOT_LANES);
    let mut cb = b.chunks_exact(DOT_LANES);
    for (x, y) in (&mut ca).zip(&mut cb) {
        for k in 0..DOT_LANES {
            lanes[k] += x[k].to_f64() * y[k].to_f64();
        }
    }
    for (k, (x, y)) in ca.remainder().iter().zip(cb.remainder()).enumerate() {
        lanes[k] += x.to_f64() * y.to_f64();
    }
    lanes.iter().fold(0.0, |s, &l| s + l)
}

/// CG's scratch vectors, each `2n + 1` long.
struct Scratch<'a, S> {
    r: &'a mut [S],
    z: &'a mut [S],
    p: &'a mut [S],
    ap: &'a mut [S],
}

/// Preconditioned CG on `op x = b` from the `x` given, until the residual's
/// 2-norm is at most `atol`. Returns the iterations and whether it got
/// there (false: out of iterations, a non-positive curvature `p.Ap`, or a
/// non-finite value).
#[inline(always)]
fn cg<S: Scalar>(
    op: &Operator<'_, S>,
    pre: &[S],
    b: &[S],
    x: &mut [S],
    s: &mut Scratch<'_, S>,
    atol: f64,
    max_iterations: u32,
) -> (u32, bool) {
    let n = op.n;
    op.apply(x, s.r);
    for (r, &bv) in s.r.iter_mut().zip(b) {
        *r = bv - *r;
    }
    let atol2 = atol * atol;
    let mut rr = dot(s.r, s.r);
    if rr <= atol2 {
        return (0, true);
    }
    apply_pre(n, pre, s.r, s.z);
    s.p.copy_from_slice(s.z);
    let mut rz = dot(s.r, s.z);
    let mut it = 0;
    while it < max_iterations {
        op.apply(s.p, s.ap);
        it += 1;
        let pap = dot(s.p, s.ap);
        if !(pap > 0.0) || !pap.is_finite() {
            return (it, false);
        }
        let alpha = S::from_f64(rz / pap);
        for ((xv, rv), (&pv, &av)) in x
            .iter_mut()
            .zip(s.r.iter_mut())
            .zip(s.p.iter().zip(s.ap.iter()))
        {
            *xv += alpha * pv;
            *rv -= alpha * av;
        }
        rr = dot(s.r, s.r);
        if rr <= atol2 {
            return (it, true);
        }
        if !rr.is_finite() {
            return (it, false);
        }
        apply_pre(n, pre, s.r, s.z);
        let rz2 = dot(s.r, s.z);
        let beta = S::from_f64(rz2 / rz);
        for (pv, &zv) in s.p.iter_mut().zip(s.z.iter()) {
            *pv = zv + beta * *pv;
        }
        rz = rz2;
    }
    (it, false)
}

/// Fills the contact list with the pairs in contact at the given state
/// (`nb` rebuilt for it): indices into `pairs`, the blocks `[axx, axy, ayy,
/// gx, gy]` of `H` in reduced coordinates into `coeffs`. Returns the number
/// of contacts and `d2U/dgamma2`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn fill_contacts<S: Scalar, N: Neighbours<S>>(
    geom: &LeesEdwards<S>,
    params: &Params<S>,
    cutoff: S,
    nb: &N,
    (x, y, radius): (&[S], &[S], &[S]),
    pairs: &mut [u32],
    coeffs: &mut [S],
) -> Result<(usize, S), CapacityError> {
    let capacity = (coeffs.len() / IMPLICIT_COEFFS_PER_CONTACT)
        .min(pairs.len() / IMPLICIT_INDICES_PER_CONTACT);
    let g = geom.gamma();
    let (potential, eps) = (params.potential, params.eps);
    let mut count = 0usize;
    let mut full = false;
    let mut hgg = S::zero();
    nb.for_each_pair(geom, g, x, y, cutoff, |i, j, rx, ry, r2| {
        let d = radius[i] + radius[j];
        if r2 >= d * d || full {
            return;
        }
        let r = r2.sqrt();
        if r <= S::zero() {
            // Coincident centres: no direction, no force (as the forces).
            return;
        }
        if count >= capacity {
            full = true;
            return;
        }
        let t = pair_terms(potential, eps, r, S::one() / d);
        let inv_r = S::one() / r;
        let (ux, uy) = (rx * inv_r, ry * inv_r);
        // V' = -force, V'' = curvature; K = V'' u u^T + (V'/r)(I - u u^T).
        let vp = -t.force;
        let tr = vp * inv_r;
        let kxx = t.curvature * ux * ux + tr * (S::one() - ux * ux);
        let kxy = (t.curvature - tr) * ux * uy;
        let kyy = t.curvature * uy * uy + tr * (S::one() - uy * uy);
        // T^T K T with T = [[1, gamma], [0, 1]], and the strain column
        // T^T K (ry, 0) + V' ux e_y (dr/dgamma = (ry, 0)).
        let c = &mut coeffs[count * IMPLICIT_COEFFS_PER_CONTACT..][..IMPLICIT_COEFFS_PER_CONTACT];
        c[0] = kxx;
        c[1] = kxx * g + kxy;
        c[2] = g * g * kxx + (g + g) * kxy + kyy;
        c[3] = kxx * ry;
        c[4] = (g * kxx + kxy) * ry + vp * ux;
        hgg += kxx * ry * ry;
        pairs[2 * count] = i as u32;
        pairs[2 * count + 1] = j as u32;
        count += 1;
    });
    if full {
        return Err(CapacityError::TooManyPairs { capacity });
    }
    Ok((count, hgg))
}

/// The lab forces at positions `x`, `y` and strain `gamma` (into `fx`,
/// `fy`; `nb` rebuilt for them) by the generic pair loop; returns
/// `dU/dgamma`.
#[cfg(test)]
#[allow(clippy::too_many_arguments)]
fn forces_at<S: Scalar, N: Neighbours<S>>(
    geom: &LeesEdwards<S>,
    params: &Params<S>,
    cutoff: S,
    nb: &N,
    (x, y, radius): (&[S], &[S], &[S]),
    fx: &mut [S],
    fy: &mut [S],
) -> S {
    for v in fx.iter_mut().chain(fy.iter_mut()) {
        *v = S::zero();
    }
    let (potential, eps) = (params.potential, params.eps);
    let mut du = S::zero();
    nb.for_each_pair(geom, geom.gamma(), x, y, cutoff, |i, j, rx, ry, r2| {
        let d = radius[i] + radius[j];
        if r2 >= d * d {
            return;
        }
        let r = r2.sqrt();
        if r <= S::zero() {
            return;
        }
        let t = pair_terms(potential, eps, r, S::one() / d);
        let inv_r = S::one() / r;
        let (fxij, fyij) = (t.force * rx * inv_r, t.force * ry * inv_r);
        fx[i] += fxij;
        fy[i] += fyij;
        fx[j] -= fxij;
        fy[j] -= fyij;
        du -= fxij * ry;
    });
    du
}

/// The step's vectors in [`Implicit`]'s storage.
struct Vectors<'a, S> {
    k1: &'a mut [S],
    k2: &'a mut [S],
    new1: &'a mut [S],
    new2: &'a mut [S],
    b0: &'a mut [S],
    rhs: &'a mut [S],
    scratch: Scratch<'a, S>,
    pre: &'a mut [S],
}

#[inline(always)]
fn vectors<S>(w: &mut [S], n: usize) -> Vectors<'_, S> {
    let m = 2 * n + 1;
    let (k1, w) = w.split_at_mut(m);
    let (k2, w) = w.split_at_mut(m);
    let (new1, w) = w.split_at_mut(m);
    let (new2, w) = w.split_at_mut(m);
    let (b0, w) = w.split_at_mut(m);
    let (rhs, w) = w.split_at_mut(m);
    let (r, w) = w.split_at_mut(m);
    let (z, w) = w.split_at_mut(m);
    let (p, w) = w.split_at_mut(m);
    let (ap, w) = w.split_at_mut(m);
    let pre = &mut w[..3 * n + 1];
    Vectors {
        k1,
        k2,
        new1,
        new2,
        b0,
        rhs,
        scratch: Scratch { r, z, p, ap },
        pre,
    }
}

/// `out = Mob^-1 v` for a particle's reduced velocity `(a, b)` at strain
/// `g`.
#[inline(always)]
fn mob_inv<S: Scalar>(inv_d: S, g: S, a: S, b: S) -> (S, S) {
    (
        inv_d * (a + g * b),
        inv_d * (g * a + (S::one() + g * g) * b),
    )
}

impl<S: Scalar, B: AsRef<[S]> + AsMut<[S]>> System<S, B> {
    /// One accepted step of the fully linearly implicit ROS2 method with
    /// error control (the method: [`Implicit`]): tries the controller's
    /// step length, shortens it until the error estimate meets the
    /// tolerance, commits that step and sets the next one's length.
    /// Coordinates are wrapped and the strain remapped as by
    /// [`Self::step_with`]; afterwards [`Self::buffers`] holds the
    /// velocities the step applied (`3/2 k1 + 1/2 k2`).
    ///
    /// # Errors
    /// [`StepError::NotConverged`] when no step down to `dt_min` (or within
    /// `max_rejections` tries) met the tolerance; a capacity error from the
    /// neighbour structure or the contact list; [`StepError::TooLarge`]
    /// when even a stage of the shortest try moves by a quarter box. The
    /// state is unchanged on error (the controller's next length is the
    /// last one tried).
    #[inline(always)]
    pub fn step_implicit<N: Neighbours<S>, BI, P>(
        &mut self,
        nb: &mut N,
        ctl: &mut Implicit<S, BI, P>,
    ) -> Result<ImplicitReport<S>, StepError>
    where
        BI: AsRef<[S]> + AsMut<[S]>,
        P: AsRef<[u32]> + AsMut<[u32]>,
    {
        self.implicit_inner(nb, ctl, None)
    }

    /// [`Self::step_implicit`], also counting each particle's periodic
    /// images as [`Self::step_tracking`] does.
    ///
    /// # Errors
    /// As [`Self::step_implicit`], and [`CapacityError::TooManyParticles`]
    /// when either counter slice is shorter than the number of particles.
    #[inline(always)]
    pub fn step_implicit_tracking<N: Neighbours<S>, BI, P>(
        &mut self,
        nb: &mut N,
        ctl: &mut Implicit<S, BI, P>,
        image_x: &mut [i32],
        image_y: &mut [i32],
    ) -> Result<ImplicitReport<S>, StepError>
    where
        BI: AsRef<[S]> + AsMut<[S]>,
        P: AsRef<[u32]> + AsMut<[u32]>,
    {
        let short = image_x.len().min(image_y.len());
        if short < self.n {
            return Err(StepError::Capacity(CapacityError::TooManyParticles {
                n: self.n,
                capacity: short,
            }));
        }
        self.implicit_inner(nb, ctl, Some((image_x, image_y)))
    }

    #[inline(always)]
    fn implicit_inner<N: Neighbours<S>, BI, P>(
        &mut self,
        nb: &mut N,
        ctl: &mut Implicit<S, BI, P>,
        images: Option<(&mut [i32], &mut [i32])>,
    ) -> Result<ImplicitReport<S>, StepError>
    where
        BI: AsRef<[S]> + AsMut<[S]>,
        P: AsRef<[u32]> + AsMut<[u32]>,
    {
        let n = self.n;
        if ctl.n != n {
            return Err(StepError::Capacity(CapacityError::TooManyParticles {
                n,
                capacity: ctl.n,
            }));
        }
        let m0: Measurement<S> = self.measure(nb)?;
        let prm = ctl.params;
        let geom0 = self.geom;
        let gamma0 = geom0.gamma();
        let params = self.params;
        let stress = matches!(params.ensemble, Ensemble::Stress { .. });
        let inv_d = S::one() / params.mobility;
        let inv_dg = if stress {
            S::one() / params.strain_mobility
        } else {
            S::one()
        };
        let (lx, ly) = (geom0.lx(), geom0.ly());
        let limit = lx.min(ly).to_f64() * 0.25;
        let (x, y, radius) = (self.x.as_ref(), self.y.as_ref(), self.radius.as_ref());
        let (count, hgg) = fill_contacts(
            &geom0,
            &params,
            self.cutoff,
            nb,
            (x, y, radius),
            ctl.pairs.as_mut(),
            ctl.coeffs.as_mut(),
        )?;
        let warm = ctl.warm;
        let v = vectors(ctl.work.as_mut(), n);
        // b0 = Mob^-1 f(q0) = -grad (U - A sigma gamma): the lab forces
        // (the measurement's, in the system's buffers) in reduced form.
        {
            let w = self.work.as_ref();
            let (fx, fy) = (&w[..n], &w[n..2 * n]);
            for i in 0..n {
                v.b0[i] = fx[i];
                v.b0[n + i] = gamma0 * fx[i] + fy[i];
            }
        }
        let area = geom0.area();
        let (drive, rate) = match params.ensemble {
            Ensemble::Stress { sigma } => (area * sigma, S::zero()),
            Ensemble::Rate { rate } => (S::zero(), rate),
        };
        // Under rate control the strain's stages are set after the solves
        // (`rate`, then `-rate`: the step applies exactly `dt rate`); its
        // component of the systems is zero and stays so in CG.
        v.b0[2 * n] = if stress {
            drive - m0.du_dgamma
        } else {
            S::zero()
        };
        let contacts = Contacts {
            pairs: &ctl.pairs.as_ref()[..2 * count],
            coeffs: &ctl.coeffs.as_ref()[..IMPLICIT_COEFFS_PER_CONTACT * count],
            hgg,
            strain: stress,
        };
        let mut op = Operator {
            n,
            c: S::zero(),
            gamma: gamma0,
            inv_d,
            inv_dg,
            contacts,
        };
        let Vectors {
            k1,
            k2,
            new1,
            new2,
            b0,
            rhs,
            mut scratch,
            pre,
        } = v;
        let mut dt = ctl.dt.min(prm.dt_max);
        let (mut rejected, mut cg_total) = (0u32, 0u32);
        let tol = prm.tolerance;
        loop {
            let dts = S::from_f64(dt);
            op.c = S::from_f64(ROS2_GAMMA * dt);
            op.precondition(pre);
            let atol = prm.cg_fraction * tol / dt;
            // Stage 1.
            if warm {
                new1.copy_from_slice(k1);
            } else {
                new1.iter_mut().for_each(|e| *e = S::zero());
            }
            if !stress {
                new1[2 * n] = S::zero();
            }
            let (it1, ok1) = cg(
                &op,
                pre,
                b0,
                new1,
                &mut scratch,
                atol,
                prm.max_cg_iterations,
            );
            cg_total = cg_total.saturating_add(it1);
            if !stress {
                new1[2 * n] = rate;
            }
            let mut error = f64::INFINITY;
            let mut solved = ok1;
            if ok1 {
                // As the explicit steps: no particle, and no neighbour pair
                // by the shear, moves by a quarter box in the stage.
                let fastest = new1[..2 * n]
                    .iter()
                    .fold(0.0f64, |a, e| a.max(e.to_f64().abs()));
                let shear = new1[2 * n].to_f64().abs() * self.cutoff.to_f64();
                if !(dt * fastest.max(shear) < limit) {
                    solved = false;
                }
            }
            if solved {
                // The stage's state, in CG's scratch (free until stage 2).
                let Scratch { r, z, p, ap } = &mut scratch;
                let (xp, yp, fxp, fyp) = (&mut r[..n], &mut z[..n], &mut p[..n], &mut ap[..n]);
                for i in 0..n {
                    xp[i] = x[i] + dts * new1[i];
                    yp[i] = y[i] + dts * new1[n + i];
                }
                let mut geom1 = geom0;
                geom1.advance(dts * new1[2 * n]);
                let gamma1 = geom1.gamma();
                nb.rebuild(&geom1, xp, yp, radius, self.cutoff)?;
                // The structure's own force loop (its vectorised fast path,
                // where it has one).
                let at = crate::neighbours::Configuration {
                    geom: &geom1,
                    gamma: gamma1,
                    x: xp,
                    y: yp,
                    radius,
                };
                let forces = crate::neighbours::Forces { fx: fxp, fy: fyp };
                let du1 =
                    crate::state::evaluate(at, &params, self.cutoff, nb, forces, false).du_dgamma;
                // rhs = Mob(q0)^-1 (f(q1) - 2 k1).
                let d = params.mobility;
                for i in 0..n {
                    let a = d * (fxp[i] - gamma1 * fyp[i]) - (new1[i] + new1[i]);
                    let b = d * fyp[i] - (new1[n + i] + new1[n + i]);
                    let (u, w) = mob_inv(inv_d, gamma0, a, b);
                    rhs[i] = u;
                    rhs[n + i] = w;
                }
                let k1g = new1[2 * n];
                rhs[2 * n] = if stress {
                    (drive - du1) - inv_dg * (k1g + k1g)
                } else {
                    S::zero()
                };
                // Stage 2.
                if warm {
                    new2.copy_from_slice(k2);
                } else {
                    new2.iter_mut().for_each(|e| *e = S::zero());
                }
                if !stress {
                    new2[2 * n] = S::zero();
                }
                let (it2, ok2) = cg(
                    &op,
                    pre,
                    rhs,
                    new2,
                    &mut scratch,
                    atol,
                    prm.max_cg_iterations,
                );
                cg_total = cg_total.saturating_add(it2);
                if !stress {
                    new2[2 * n] = -rate;
                }
                solved = ok2;
                if ok2 {
                    let half_dt = dts * S::half();
                    error = new1.iter().zip(new2.iter()).fold(0.0f64, |a, (&p, &q)| {
                        a.max((half_dt * (p + q)).to_f64().abs())
                    });
                    if !error.is_finite() {
                        solved = false;
                        error = f64::INFINITY;
                    }
                }
            }
            let fac = 0.9 * libm::sqrt(tol / error.max(1e-300));
            if solved && error <= tol {
                // Accept: q' = q + dt (3/2 k1 + 1/2 k2).
                let (c1, c2) = (S::from_f64(1.5), S::half());
                let mut fastest = 0.0f64;
                {
                    let w = self.work.as_mut();
                    let (vx, rest) = w.split_at_mut(n);
                    let vy = &mut rest[..n];
                    for i in 0..n {
                        vx[i] = c1 * new1[i] + c2 * new2[i];
                        vy[i] = c1 * new1[n + i] + c2 * new2[n + i];
                        fastest = fastest.max(vx[i].to_f64().abs()).max(vy[i].to_f64().abs());
                    }
                }
                let gamma_dot = c1 * new1[2 * n] + c2 * new2[2 * n];
                let worst =
                    (dt * fastest).max(dt * gamma_dot.to_f64().abs() * self.cutoff.to_f64());
                if !(worst < limit) {
                    return Err(StepError::TooLarge {
                        dt,
                        displacement: worst,
                    });
                }
                k1.copy_from_slice(new1);
                k2.copy_from_slice(new2);
                ctl.warm = true;
                ctl.dt = (dt * fac.clamp(0.2, 2.0)).min(prm.dt_max);
                let remaps = self.commit_velocities(dts, gamma_dot, images);
                return Ok(ImplicitReport {
                    step: StepReport {
                        gamma_dot,
                        gamma_dot_start: m0.gamma_dot,
                        energy: m0.energy,
                        pressure: m0.virial / (area + area),
                        p_xy: m0.du_dgamma / area,
                        d2u_dgamma2: m0.d2u_dgamma2,
                        contacts: m0.contacts,
                        sum_f2: m0.sum_f2,
                        max_speed: m0.max_speed,
                        heun_error: S::from_f64(error),
                        remaps,
                    },
                    dt,
                    rejected,
                    cg_iterations: cg_total,
                    hessian_contacts: count as u32,
                });
            }
            rejected += 1;
            let shrink = if solved { fac.clamp(0.1, 0.9) } else { 0.3 };
            let next = dt * shrink;
            if rejected > prm.max_rejections || next < prm.dt_min {
                ctl.dt = dt;
                return Err(StepError::NotConverged {
                    dt,
                    error,
                    tolerance: tol,
                });
            }
            dt = next;
        }
    }

    /// Moves every particle by `dt` times the velocities in the first two
    /// work buffers and the strain by `dt gamma_dot`, then wraps, counts
    /// images and remaps as [`Self::step_tracking`] does. Returns the
    /// remaps.
    #[inline(always)]
    fn commit_velocities(
        &mut self,
        dt: S,
        gamma_dot: S,
        images: Option<(&mut [i32], &mut [i32])>,
    ) -> i32 {
        let n = self.n;
        let geom = self.geom;
        let (lx, ly) = (geom.lx(), geom.ly());
        let (xs, ys, w) = (self.x.as_mut(), self.y.as_mut(), self.work.as_mut());
        let (vx, rest) = w.split_at_mut(n);
        let (vy, rest) = rest.split_at_mut(n);
        let before = &mut rest[..n];
        let mut images = images;
        for i in 0..n {
            xs[i] += dt * vx[i];
            ys[i] += dt * vy[i];
            let (ox, oy) = (xs[i], ys[i]);
            if !(ox >= S::zero() && ox < lx) {
                xs[i] = geom.wrap_x(ox);
                if let Some((ix, _)) = images.as_mut() {
                    ix[i] = ix[i].wrapping_add(periods(ox, xs[i], lx));
                }
            }
            if !(oy >= S::zero() && oy < ly) {
                ys[i] = geom.wrap_y(oy);
                if let Some((_, iy)) = images.as_mut() {
                    iy[i] = iy[i].wrapping_add(periods(oy, ys[i], ly));
                }
            }
        }
        self.geom.advance(dt * gamma_dot);
        match images {
            None => self.geom.remap(xs, ys),
            Some((ix, iy)) => {
                before.copy_from_slice(xs);
                let k = self.geom.remap(xs, ys);
                if k != 0 {
                    let shift = (lx * S::from_f64(k as f64) / ly).to_f64();
                    for i in 0..n {
                        let moved = before[i].to_f64() + shift * ys[i].to_f64();
                        let mm = libm::round((moved - xs[i].to_f64()) / lx.to_f64());
                        let mm = mm.clamp(i32::MIN as f64, i32::MAX as f64) as i32;
                        ix[i] = ix[i].wrapping_add(k.wrapping_mul(iy[i])).wrapping_add(mm);
                    }
                }
                k
            }
        }
    }
}

/// The whole periods a wrap removed from a coordinate.
#[inline(always)]
fn periods<S: Scalar>(before: S, after: S, l: S) -> i32 {
    let k = libm::round((before.to_f64() - after.to_f64()) / l.to_f64());
    k.clamp(i32::MIN as f64, i32::MAX as f64) as i32
}

#[cfg(test)]
#[path = "implicit_tests.rs"]
mod tests;
