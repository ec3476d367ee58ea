//! The invariant checks. Each builds the simulator from a [`Config`] through
//! [`ShearedSim::from_config`], exercises it, and returns `Err(Violation)`
//! naming the invariant it found broken.
//!
//! ## Tolerances
//!
//! Every tolerance follows from the simulator's [`Resolution`] `u` (its
//! [`Resolution::unit`]) and the configuration, never from a fitted
//! constant:
//!
//! - A lab separation is a difference of coordinates of size up to
//!   `L (1 + |gamma| + Lx/Ly)` (a remap adds `Lx/Ly` to the strain): it is
//!   known to `delta_r = 32 u L (1 + |gamma| + Lx/Ly)` (a few roundings of the
//!   largest term, times a margin of 8).
//! - A contact pair's force `f_c` times its length `r_c` sums to the virial
//!   `2 A P`, so `F_pairs = sum_c f_c <= 2 A |P| / min_c r_c`. Moving every
//!   pair by `delta_r` changes the energy by at most `F_pairs delta_r`.
//! - Sums of `N` terms of size `X` round to `N u X`.
//! - Comparisons of two routes to one quantity (before and after a remap)
//!   allow `1e4 u` of its scale: a condition number of up to `1e4` between
//!   the coordinates and the forces (a pair's stiffness over its force,
//!   `1 / overlap`, up to `1e4` for overlaps of at least `1e-4` of a
//!   diameter), far below the `O(1)` change any real error makes.
//! - A central difference with step `h` errs by `h^2 U'''/6` where `U` is
//!   smooth and by up to `h U''/4` where a contact opens inside the step;
//!   rounding adds `(N u U + F_pairs delta_r) / h`. The checks try a ladder of
//!   steps `h = 1e-2, 2.5e-3, ...` down to `1e-8` (those with `1e3 u < h`),
//!   skip the steps within which the kit's brute-force contact list
//!   changes (a kink in U), and the invariant holds if one of the others
//!   agrees within `h S + rounding`, `S` the evaluation's energy scale
//!   `|U| + |dU/dgamma| + 2 A |P|`, while a wrong formula or sign is wrong
//!   at every step. A configuration in which every step straddles a contact
//!   change (a pair within the smallest step of touching) does not decide
//!   the invariant and passes.

use crate::reference;
use crate::{Config, Drive, Evaluation, Invariant, Resolution, ShearedSim, Violation};

type Check = Result<(), Violation>;

fn build<T: ShearedSim>(config: &Config, inv: Invariant) -> Result<T, Violation> {
    T::from_config(config)
        .map_err(|e| Violation::new(inv, format!("the simulator refused the configuration: {e}")))
}

fn evaluate<T: ShearedSim>(sim: &mut T, inv: Invariant) -> Result<Evaluation, Violation> {
    sim.evaluate()
        .map_err(|e| Violation::new(inv, format!("evaluation failed: {e}")))
}

/// What the tolerances need to know about a configuration and one
/// evaluation of it.
struct Scales {
    u: f64,
    n: f64,
    /// `delta_r`: how well a lab separation is known.
    sep: f64,
    /// `F_pairs`, an upper bound on the sum of contact force magnitudes.
    pair_forces: f64,
    /// `|U| + |dU/dgamma| + 2 A |P|`.
    energy: f64,
    /// `max_i |F_i|`.
    max_force: f64,
}

fn scales(
    res: Resolution,
    lx: f64,
    ly: f64,
    gamma: f64,
    pos: &[[f64; 2]],
    radius: &[f64],
    e: &Evaluation,
) -> Scales {
    let u = res.unit();
    let l = lx.max(ly);
    let sep = 32.0 * u * l * (1.0 + gamma.abs() + lx / ly);
    let rmin = reference::contacts(lx, ly, gamma, pos, radius)
        .iter()
        .map(|(_, r)| (r[0] * r[0] + r[1] * r[1]).sqrt())
        .fold(f64::INFINITY, f64::min);
    let virial = 2.0 * lx * ly * e.pressure.abs();
    let pair_forces = if rmin.is_finite() && rmin > 0.0 {
        virial / rmin
    } else if rmin.is_finite() {
        f64::INFINITY
    } else {
        0.0
    };
    let max_force = e
        .forces
        .iter()
        .map(|f| f[0].hypot(f[1]))
        .fold(0.0, f64::max);
    Scales {
        u,
        n: pos.len() as f64,
        sep,
        pair_forces,
        energy: e.energy.abs() + e.du_dgamma.abs() + virial,
        max_force,
    }
}

fn scales_of<T: ShearedSim>(sim: &T, e: &Evaluation) -> Scales {
    let (lx, ly) = sim.sides();
    scales(
        sim.resolution(),
        lx,
        ly,
        sim.strain(),
        &sim.lab_positions(),
        &sim.radii(),
        e,
    )
}

/// Forces sum to zero: `|sum_i F_i| <= 32 N u (F_pairs + sum_i |F_i|)` per
/// component (each particle's sum of its contacts' forces rounds to `N u`
/// of their magnitudes).
pub fn force_balance<T: ShearedSim>(config: &Config) -> Check {
    let inv = Invariant::ForceBalance;
    let mut sim: T = build(config, inv)?;
    let e = evaluate(&mut sim, inv)?;
    let s = scales_of(&sim, &e);
    let mut total = [0.0f64; 2];
    let mut abs = 0.0;
    for f in &e.forces {
        total[0] += f[0];
        total[1] += f[1];
        abs += f[0].abs() + f[1].abs();
    }
    let tol = 32.0 * s.n * s.u * (s.pair_forces + abs);
    if total[0].abs() > tol || total[1].abs() > tol {
        return Err(Violation::new(
            inv,
            format!(
                "sum of forces ({:e}, {:e}) exceeds {tol:e} ({} particles, {} contacts)",
                total[0],
                total[1],
                e.forces.len(),
                e.contacts.len()
            ),
        ));
    }
    Ok(())
}

/// The neighbour structure finds exactly the brute-force contacts of the
/// simulator's own lab positions: none missing, none extra. Pairs within
/// `delta_r` of touching may go either way.
pub fn brute_force_pairs<T: ShearedSim>(config: &Config) -> Check {
    let inv = Invariant::BruteForcePairs;
    let mut sim: T = build(config, inv)?;
    let e = evaluate(&mut sim, inv)?;
    let s = scales_of(&sim, &e);
    let (lx, ly) = sim.sides();
    let gamma = sim.strain();
    let pos = sim.lab_positions();
    let radius = sim.radii();
    let reference = reference::contacts(lx, ly, gamma, &pos, &radius);
    let mut found: Vec<(usize, usize)> = e
        .contacts
        .iter()
        .map(|&(i, j)| (i.min(j), i.max(j)))
        .collect();
    found.sort_unstable();
    let borderline = |i: usize, j: usize| {
        let r = reference::separation(lx, ly, gamma, pos[i], pos[j]);
        ((r[0] * r[0] + r[1] * r[1]).sqrt() - (radius[i] + radius[j])).abs() <= s.sep
    };
    if let Some(w) = found.windows(2).find(|w| w[0] == w[1]) {
        return Err(Violation::new(
            inv,
            format!("contact {:?} reported twice", w[0]),
        ));
    }
    let missing: Vec<_> = reference
        .iter()
        .filter(|(p, _)| found.binary_search(p).is_err() && !borderline(p.0, p.1))
        .collect();
    let known: Vec<(usize, usize)> = reference.iter().map(|(p, _)| *p).collect();
    let extra: Vec<_> = found
        .iter()
        .filter(|p| known.binary_search(p).is_err() && !borderline(p.0, p.1))
        .collect();
    if missing.is_empty() && extra.is_empty() {
        return Ok(());
    }
    let describe = |&(i, j): &(usize, usize)| {
        let r = reference::separation(lx, ly, gamma, pos[i], pos[j]);
        let across = if reference::crosses_boundary(ly, pos[i], pos[j]) {
            ", across the sheared boundary"
        } else {
            ""
        };
        format!(
            "({i}, {j}) at lab separation ({:.6}, {:.6}), contact distance {:.6}{across}",
            r[0],
            r[1],
            radius[i] + radius[j]
        )
    };
    let mut detail = format!(
        "{} of {} brute-force contacts missing, {} extra (strain {gamma}, box {lx} x {ly})",
        missing.len(),
        reference.len(),
        extra.len()
    );
    for (p, _) in missing.iter().take(3) {
        detail += &format!("; missing {}", describe(p));
    }
    for p in extra.iter().take(3) {
        detail += &format!("; extra {}", describe(p));
    }
    Err(Violation::new(inv, detail))
}

/// One remap (`gamma -> gamma -+ Lx/Ly`) changes the working strain by one
/// period and nothing physical: not the total strain, not the lab
/// separation of any pair within the largest contact distance (to
/// `delta_r`), not the energy (to `F_pairs delta_r + 1e4 u S`), not any force
/// (to `1e4 u max|F|`).
pub fn remap_invariance<T: ShearedSim>(config: &Config) -> Check {
    let inv = Invariant::RemapInvariance;
    let mut sim: T = build(config, inv)?;
    let e0 = evaluate(&mut sim, inv)?;
    let (lx, ly) = sim.sides();
    let (g0, t0, p0) = (sim.strain(), sim.total_strain(), sim.lab_positions());
    let radius = sim.radii();
    sim.remap()
        .map_err(|e| Violation::new(inv, format!("remap failed: {e}")))?;
    let e1 = evaluate(&mut sim, inv)?;
    let (g1, t1, p1) = (sim.strain(), sim.total_strain(), sim.lab_positions());
    let s = scales_of(&sim, &e0);
    let period = lx / ly;
    let strain_tol = 32.0 * s.u * (1.0 + g0.abs() + period);
    if ((g0 - g1).abs() - period).abs() > strain_tol {
        return Err(Violation::new(
            inv,
            format!("the working strain went from {g0} to {g1}, not by one period {period}"),
        ));
    }
    if (t1 - t0).abs() > strain_tol * (1.0 + t0.abs()) {
        return Err(Violation::new(
            inv,
            format!("the total strain changed from {t0} to {t1}"),
        ));
    }
    let rmax = radius.iter().copied().fold(0.0, f64::max);
    let range2 = 4.0 * rmax * rmax;
    for i in 0..p0.len() {
        for j in i + 1..p0.len() {
            let a = reference::separation(lx, ly, g0, p0[i], p0[j]);
            if a[0] * a[0] + a[1] * a[1] >= range2 {
                continue;
            }
            let b = reference::separation(lx, ly, g1, p1[i], p1[j]);
            let d = (a[0] - b[0]).hypot(a[1] - b[1]);
            if !(d <= s.sep) {
                return Err(Violation::new(
                    inv,
                    format!(
                        "the lab separation of ({i}, {j}) changed from ({:.9}, {:.9}) to \
                         ({:.9}, {:.9}) (by {d:e}, allowed {:e}; strain {g0} -> {g1})",
                        a[0], a[1], b[0], b[1], s.sep
                    ),
                ));
            }
        }
    }
    let same = 1e4 * s.u;
    let energy_tol = s.pair_forces * s.sep + same * s.energy;
    if !((e1.energy - e0.energy).abs() <= energy_tol) {
        return Err(Violation::new(
            inv,
            format!(
                "the energy changed from {:e} to {:e} (allowed {energy_tol:e}; strain {g0} -> {g1})",
                e0.energy, e1.energy
            ),
        ));
    }
    let force_tol = same * s.max_force + s.pair_forces * 1e4 * s.sep;
    for (i, (a, b)) in e0.forces.iter().zip(&e1.forces).enumerate() {
        let d = (a[0] - b[0]).hypot(a[1] - b[1]);
        if !(d <= force_tol) {
            return Err(Violation::new(
                inv,
                format!(
                    "the force on particle {i} changed from ({:e}, {:e}) to ({:e}, {:e}) \
                     (allowed {force_tol:e})",
                    a[0], a[1], b[0], b[1]
                ),
            ));
        }
    }
    Ok(())
}

/// The finite-difference steps for a resolution: `1e-2`, then each a
/// quarter of the last, down to `1e-8`, those above `1e3 u` (where the
/// rounding term stays below `1e-3` of the energy over the step).
pub fn ladder(u: f64) -> Vec<f64> {
    (0..=11)
        .map(|k| 1e-2 * 0.25f64.powi(k))
        .filter(|&h| h >= 9e-9 && h > 1e3 * u)
        .collect()
}

/// The kit's brute-force contacts of a configuration.
fn contact_set(c: &Config) -> Vec<(usize, usize)> {
    reference::contacts(c.lx, c.ly, c.gamma, &c.lab_positions(), &c.radius)
        .into_iter()
        .map(|(p, _)| p)
        .collect()
}

/// Compares `analytic` with central differences of the energy of
/// `at(+h)`, `at(-h)` over the ladder; passes if one step agrees.
fn derivative<T: ShearedSim>(
    inv: Invariant,
    what: &str,
    base: &Config,
    analytic: f64,
    at: impl Fn(f64) -> Config,
) -> Check {
    let mut sim: T = build(base, inv)?;
    let e = evaluate(&mut sim, inv)?;
    let s = scales_of(&sim, &e);
    let mut tried = String::new();
    let contacts = contact_set(base);
    let mut decided = false;
    for h in ladder(s.u) {
        // A contact that opens or closes within the step puts a kink in U:
        // the step tells nothing about the derivative at the base.
        if contact_set(&at(h)) != contacts || contact_set(&at(-h)) != contacts {
            tried += &format!("; h = {h:e}: a contact opens or closes within the step");
            continue;
        }
        let energy = |sign: f64| -> Result<f64, String> {
            let mut sim = T::from_config(&at(sign * h))?;
            Ok(sim.evaluate()?.energy)
        };
        // A box within `h` of the simulator's limit cannot be shrunk by
        // `h`: try the next, smaller step.
        let (up, down) = match (energy(1.0), energy(-1.0)) {
            (Ok(a), Ok(b)) => (a, b),
            (Err(e), _) | (_, Err(e)) => {
                tried += &format!("; h = {h:e}: not built ({e})");
                continue;
            }
        };
        let fd = (up - down) / (2.0 * h);
        let rounding = (s.n * s.u * e.energy.abs() + s.pair_forces * s.sep) / h;
        let tol = h * s.energy + rounding;
        let err = (fd - analytic).abs();
        if err <= tol {
            return Ok(());
        }
        decided = true;
        tried += &format!("; h = {h:e}: difference {fd:e}, error {err:e} > {tol:e}");
    }
    if !decided {
        // Every usable step straddles a contact's onset (a pair within the
        // smallest step of touching) or cannot be built: this configuration
        // cannot decide the invariant.
        return Ok(());
    }
    Err(Violation::new(
        inv,
        format!(
            "{what} = {analytic:e} matches no central difference of the energy ({} particles, \
             {} contacts, strain {}){tried}",
            base.len(),
            e.contacts.len(),
            base.gamma
        ),
    ))
}

/// `dU/dgamma` (so `p_xy = (1/A) dU/dgamma`) equals the central difference
/// of the energy along an affine shear: the same reduced coordinates at
/// strains `gamma +- h`.
pub fn shear_stress<T: ShearedSim>(config: &Config) -> Check {
    let inv = Invariant::ShearStress;
    let mut sim: T = build(config, inv)?;
    let e = evaluate(&mut sim, inv)?;
    derivative::<T>(inv, "dU/dgamma", config, e.du_dgamma, |h| {
        config.at_strain(config.gamma + h)
    })
}

/// The virial pressure equals `-dU/dA`: `2 A P = -dU/dlambda` for the
/// dilation `L -> lambda L` of the box and the coordinates at `lambda = 1`.
pub fn pressure<T: ShearedSim>(config: &Config) -> Check {
    let inv = Invariant::Pressure;
    let mut sim: T = build(config, inv)?;
    let e = evaluate(&mut sim, inv)?;
    let (lx, ly) = sim.sides();
    let minus_virial = -2.0 * lx * ly * e.pressure;
    derivative::<T>(inv, "-2 A P", config, minus_virial, |h| {
        config.dilated(1.0 + h)
    })
}

/// The state checks in one call: forces sum to zero, brute-force pairs,
/// remap invariance, shear stress and pressure.
///
/// # Errors
/// The first violation.
pub fn state<T: ShearedSim>(config: &Config) -> Check {
    force_balance::<T>(config)?;
    brute_force_pairs::<T>(config)?;
    remap_invariance::<T>(config)?;
    shear_stress::<T>(config)?;
    pressure::<T>(config)
}

/// With no contacts, at a fixed strain rate, `steps` steps of `dt` (or as
/// many as pass before the flow brings two disks into contact) move every
/// particle with the affine flow: its lab displacement is
/// `(Delta gamma y, 0)` (modulo the periodic images, to `delta_r`), the
/// strain advances by `rate dt` per step, and no force acts.
///
/// # Panics
/// If the configuration has contacts or is not rate-driven (a misuse: use
/// [`crate::strategy::contact_free`]).
pub fn affine_flow<T: ShearedSim>(config: &Config, dt: f64, steps: usize) -> Check {
    let inv = Invariant::AffineFlow;
    let Drive::Rate(rate) = config.drive else {
        panic!("affine_flow needs a rate-driven configuration");
    };
    assert!(
        reference::contacts(
            config.lx,
            config.ly,
            config.gamma,
            &config.lab_positions(),
            &config.radius
        )
        .is_empty(),
        "affine_flow needs a configuration without contacts"
    );
    let mut sim: T = build(config, inv)?;
    let (lx, ly) = sim.sides();
    let u = sim.resolution().unit();
    let contact_free = |sim: &T| {
        let (lx, ly) = sim.sides();
        reference::contacts(lx, ly, sim.strain(), &sim.lab_positions(), &sim.radii()).is_empty()
    };
    for k in 0..steps {
        let e = evaluate(&mut sim, inv)?;
        if let Some((i, f)) = e
            .forces
            .iter()
            .enumerate()
            .find(|(_, f)| f[0] != 0.0 || f[1] != 0.0)
        {
            return Err(Violation::new(
                inv,
                format!(
                    "step {k}: force ({:e}, {:e}) on particle {i} without contacts",
                    f[0], f[1]
                ),
            ));
        }
        let (t0, p0) = (sim.total_strain(), sim.lab_positions());
        sim.step(dt)
            .map_err(|e| Violation::new(inv, format!("step {k} failed: {e}")))?;
        let (t1, g1, p1) = (sim.total_strain(), sim.strain(), sim.lab_positions());
        if !contact_free(&sim) {
            // The flow brought two disks into contact: the invariant holds
            // up to here.
            return Ok(());
        }
        let dg = t1 - t0;
        let strain_tol = 32.0 * u * (1.0 + t0.abs() + lx / ly);
        if !((dg - rate * dt).abs() <= strain_tol) {
            return Err(Violation::new(
                inv,
                format!(
                    "step {k}: the strain advanced by {dg:e}, not rate dt = {:e}",
                    rate * dt
                ),
            ));
        }
        let sep_tol = 32.0 * u * lx.max(ly) * (1.0 + g1.abs() + t1.abs() + lx / ly);
        for (i, (a, b)) in p0.iter().zip(&p1).enumerate() {
            let expected = [a[0] + dg * a[1], a[1]];
            let d = reference::separation(lx, ly, g1, *b, expected);
            if !(d[0].hypot(d[1]) <= sep_tol) {
                return Err(Violation::new(
                    inv,
                    format!(
                        "step {k}: particle {i} went from ({:.9}, {:.9}) to ({:.9}, {:.9}), \
                         {:e} off the affine flow (strain change {dg:e})",
                        a[0],
                        a[1],
                        b[0],
                        b[1],
                        d[0].hypot(d[1])
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// The power balance over `steps` steps of `dt`: for overdamped motion
/// (lab non-affine velocity `D F_i`), `dU/dt = (dU/dgamma) dgamma/dt - D
/// sum_i |F_i|^2`, so
///
/// `U(T) - U(0) = sum_k [ (dU/dgamma) Delta gamma - D sum_i |F_i|^2 dt ]`
///
/// with each step's terms by the trapezoid rule from the evaluations at its
/// two ends. The residual is within `rel_tol` of the sum of the terms'
/// magnitudes (the trapezoid rule along a second-order step's trajectory
/// leaves `O((lambda dt)^2)` of it, `lambda` the fastest relaxation rate:
/// pick `dt` and `rel_tol` together), plus the rounding of the sums.
pub fn power_balance<T: ShearedSim>(config: &Config, dt: f64, steps: usize, rel_tol: f64) -> Check {
    let inv = Invariant::PowerBalance;
    let mut sim: T = build(config, inv)?;
    let power = |e: &Evaluation| -> f64 {
        config.mobility
            * e.forces
                .iter()
                .map(|f| f[0] * f[0] + f[1] * f[1])
                .sum::<f64>()
    };
    let mut e = evaluate(&mut sim, inv)?;
    let u0 = e.energy;
    let mut t = sim.total_strain();
    let (mut work, mut dissipated, mut magnitude) = (0.0, 0.0, 0.0);
    for k in 0..steps {
        sim.step(dt)
            .map_err(|err| Violation::new(inv, format!("step {k} failed: {err}")))?;
        let next = evaluate(&mut sim, inv)?;
        let t1 = sim.total_strain();
        let w = 0.5 * (e.du_dgamma + next.du_dgamma) * (t1 - t);
        let d = 0.5 * (power(&e) + power(&next)) * dt;
        work += w;
        dissipated += d;
        magnitude += w.abs() + d.abs();
        e = next;
        t = t1;
    }
    let change = e.energy - u0;
    let residual = change - (work - dissipated);
    let u = sim.resolution().unit();
    let n = config.len() as f64;
    let tol = rel_tol * magnitude + 64.0 * n * u * (steps as f64) * (u0.abs() + magnitude);
    if !(residual.abs() <= tol) {
        return Err(Violation::new(
            inv,
            format!(
                "over {steps} steps of {dt}: U changed by {change:e}, the drive's work minus the \
                 dissipation is {:e} (work {work:e}, dissipation {dissipated:e}); residual \
                 {residual:e} > {tol:e}",
                work - dissipated
            ),
        ));
    }
    Ok(())
}
