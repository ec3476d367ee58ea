//! FIRE against exact answers: a compressed triangular lattice returns to
//! its energy, the overdamped relaxation finds the same minimum from the
//! same start, the energy never ends above where it began; and the
//! rattler search on hand-built packings.

extern crate std;
use std::vec;
use std::vec::Vec;

use super::*;
use crate::geometry::{box_for_density, LeesEdwards};
use crate::init::{bidisperse_disk_area, bidisperse_radii, random_positions, uniform01};
use crate::integrator::Integrator;
use crate::model::Params;
use crate::neighbours::BruteForce;
use crate::state::WORK_PER_PARTICLE;
use crate::Fix;
use rand_core::SeedableRng;
use rand_pcg::Pcg64;

type VecSystem<S> = System<S, Vec<S>>;

/// The force bound each type can reach, and the relative energy agreement
/// checked.
fn tolerances<S: Scalar>() -> (f64, f64) {
    match S::NAME {
        "f64" => (1e-11, 1e-10),
        "f32" => (2e-5, 2e-4),
        // |F|^2 is resolved to 2.3e-10, so |F| to about 1.5e-5.
        _ => (5e-5, 1e-5),
    }
}

fn stop_for<S: Scalar>() -> Stop<S> {
    let (force, _) = tolerances::<S>();
    Stop {
        max_force: S::from_f64(force),
        rms_force: S::from_f64(force),
        stress: S::from_f64(force),
        max_steps: 200_000,
        ..Stop::default()
    }
}

fn system<S: Scalar>(
    geom: LeesEdwards<S>,
    params: Params<S>,
    x: &[f64],
    y: &[f64],
    r: &[f64],
) -> VecSystem<S> {
    let conv = |v: &[f64]| v.iter().map(|&a| S::from_f64(a)).collect::<Vec<S>>();
    let work = vec![S::zero(); WORK_PER_PARTICLE * x.len()];
    System::new(geom, params, conv(x), conv(y), conv(r), work).unwrap()
}

/// An `nx` x `ny` triangular lattice of spacing `a` (ny even), disks of
/// radius 1/2, and its box.
fn lattice(nx: usize, ny: usize, a: f64) -> (f64, f64, Vec<f64>, Vec<f64>) {
    let h = a * libm::sqrt(3.0) / 2.0;
    let (mut x, mut y) = (Vec::new(), Vec::new());
    for row in 0..ny {
        for col in 0..nx {
            x.push((col as f64 + 0.5 * (row % 2) as f64 + 0.25) * a);
            y.push((row as f64 + 0.5) * h);
        }
    }
    (nx as f64 * a, ny as f64 * h, x, y)
}

/// A compressed triangular lattice, perturbed, goes back to the lattice's
/// energy `3N (1/2) (1 - a/d)^2` and pressure, every disk with six contacts.
fn lattice_returns<S: Scalar>() {
    let (nx, ny, a) = (8, 8, 0.95);
    let (lx, ly, mut x, mut y) = lattice(nx, ny, a);
    let n = x.len();
    let delta = 1.0 - a;
    let exact = 3.0 * n as f64 * 0.5 * delta * delta;
    // Virial sum_pairs f r over 2A: f = delta (eps/d, d = 1), r = a.
    let exact_p = 3.0 * n as f64 * delta * a / (2.0 * lx * ly);
    let mut rng = Pcg64::seed_from_u64(7);
    for (xi, yi) in x.iter_mut().zip(y.iter_mut()) {
        *xi += 0.1 * (uniform01(&mut rng) - 0.5);
        *yi += 0.1 * (uniform01(&mut rng) - 0.5);
    }
    let geom = LeesEdwards::new(S::from_f64(lx), S::from_f64(ly), S::zero()).unwrap();
    let x: Vec<f64> = x.iter().map(|&v| v.rem_euclid(lx)).collect();
    let y: Vec<f64> = y.iter().map(|&v| v.rem_euclid(ly)).collect();
    let mut sys = system::<S>(geom, Params::rate(S::zero()), &x, &y, &vec![0.5; n]);
    let mut v = vec![S::zero(); FIRE_WORK_PER_PARTICLE * n];
    let fire = Fire::new(FireParams::default()).unwrap();
    let start = sys.measure(&mut BruteForce).unwrap().energy.to_f64();
    assert!(
        start > exact * 1.5,
        "the perturbation raises the energy: {start} vs {exact}"
    );
    let rep = fire
        .minimise(&mut sys, &mut BruteForce, &mut v, &stop_for::<S>())
        .unwrap();
    let (_, tol) = tolerances::<S>();
    assert_eq!(rep.reason, StopReason::Forces, "{rep:?}");
    let e = rep.energy.to_f64();
    assert!(
        ((e - exact) / exact).abs() < tol,
        "{} energy {e} vs exact {exact} ({rep:?})",
        S::NAME
    );
    let p = rep.pressure.to_f64();
    assert!(
        ((p - exact_p) / exact_p).abs() < tol * 10.0,
        "pressure {p} vs {exact_p}"
    );
    assert_eq!(rep.contacts as usize, 3 * n);
    let (mut c, mut r) = (vec![0u32; n], vec![false; n]);
    let ratt = sys.rattlers(&mut BruteForce, &mut c, &mut r).unwrap();
    assert_eq!(ratt.rattlers, 0);
    assert!(c.iter().all(|&k| k == 6));
}

/// A random bidisperse packing: box, coordinates, radii.
fn random_packing(
    n: usize,
    phi: f64,
    seed: u64,
) -> (LeesEdwards<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
    let (lx, ly) = box_for_density(bidisperse_disk_area(n), phi, 1.0);
    let geom = LeesEdwards::new(lx, ly, 0.0).unwrap();
    let (mut x, mut y, mut r) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    random_positions(&mut Pcg64::seed_from_u64(seed), &geom, &mut x, &mut y);
    bidisperse_radii(&mut r);
    (geom, x, y, r)
}

/// From one start inside a basin, FIRE and the overdamped relaxation (Heun
/// at zero strain rate; at zero stress with the strain free) reach the same
/// energy.
#[test]
fn fire_agrees_with_overdamped_relaxation() {
    for free_strain in [false, true] {
        let n = 32;
        let (g, x, y, r) = random_packing(n, 0.90, 3);
        let params = if free_strain {
            Params::stress(0.0)
        } else {
            Params::rate(0.0)
        };
        let mut od = system::<f64>(g, params, &x, &y, &r);
        let dt = 0.5
            * od.stiffness(&mut BruteForce, 100)
                .unwrap()
                .stable_dt()
                .min(0.2);
        // Into a basin: the fast part of the relaxation.
        for _ in 0..200_000 {
            let s = od.step_with(&mut BruteForce, dt, Integrator::Heun).unwrap();
            if s.max_speed < 1e-3 {
                break;
            }
        }
        let mut fi = od.clone();
        let mut last = 0.0;
        for _ in 0..2_000_000 {
            let s = od.step_with(&mut BruteForce, dt, Integrator::Heun).unwrap();
            last = s.max_speed.max(s.gamma_dot_start.abs());
            if last < 1e-11 {
                break;
            }
        }
        assert!(last < 1e-11, "the overdamped relaxation converged ({last})");
        let e_od = od.measure(&mut BruteForce).unwrap().energy;
        let fire = Fire::new(FireParams {
            strain_inertia: free_strain.then_some(1.0 / 12.0),
            ..FireParams::default()
        })
        .unwrap();
        let mut v = vec![0.0; 2 * n];
        let rep = fire
            .minimise(&mut fi, &mut BruteForce, &mut v, &stop_for::<f64>())
            .unwrap();
        assert_eq!(rep.reason, StopReason::Forces, "{rep:?}");
        assert!(
            ((rep.energy - e_od) / e_od).abs() < 1e-9,
            "free strain {free_strain}: FIRE {} vs overdamped {e_od}",
            rep.energy
        );
        if free_strain {
            assert!(
                rep.p_xy.abs() < 1e-11,
                "relaxed to zero stress: {}",
                rep.p_xy
            );
            let (g1, g2) = (fi.geometry().total_strain(), od.geometry().total_strain());
            assert!((g1 - g2).abs() < 1e-6, "the same strain: {g1} vs {g2}");
        }
    }
}

/// Property: from random starts, at densities from unjammed to well
/// jammed, the minimised energy never ends above the starting energy
/// (past rounding), and a converged minimum has its forces within the
/// rule.
fn never_raises_energy<S: Scalar>() {
    let (force, _) = tolerances::<S>();
    for seed in 0..12u64 {
        let n = 24 + 2 * (seed as usize % 5);
        let phi = 0.70 + 0.02 * seed as f64;
        let (g, x, y, r) = random_packing(n, phi, 100 + seed);
        let geom = LeesEdwards::new(S::from_f64(g.lx()), S::from_f64(g.ly()), S::zero()).unwrap();
        let mut sys = system::<S>(geom, Params::rate(S::zero()), &x, &y, &r);
        let mut v = vec![S::zero(); 2 * n];
        let fire = Fire::new(FireParams::default()).unwrap();
        let stop = Stop {
            energy_below: Some(S::from_f64(1e-20)),
            max_steps: 20_000,
            ..stop_for::<S>()
        };
        let rep = fire
            .minimise(&mut sys, &mut BruteForce, &mut v, &stop)
            .unwrap();
        let (e0, e1) = (rep.energy_start.to_f64(), rep.energy.to_f64());
        assert!(
            e1 <= e0 * (1.0 + 1e-6),
            "{} seed {seed}: {e0} -> {e1}",
            S::NAME
        );
        if rep.reason == StopReason::Forces {
            assert!(rep.max_force.to_f64() <= force && rep.rms_force.to_f64() <= force);
        }
        // What the report says is the state's.
        let m = sys.measure(&mut BruteForce).unwrap();
        assert_eq!(m.energy, rep.energy);
    }
}

/// The stopping rules: a step cap, an energy floor that decides, and a
/// relative energy change without a floor that works at `U/N ~ 1e-16`.
#[test]
fn stopping_rules() {
    let n = 32;
    let (g, x, y, r) = random_packing(n, 0.86, 5);
    let fire = Fire::new(FireParams::default()).unwrap();
    let mut v = vec![0.0; 2 * n];
    let mut sys = system::<f64>(g, Params::rate(0.0), &x, &y, &r);
    let capped = Stop {
        max_steps: 7,
        ..Stop::default()
    };
    let rep = fire
        .minimise(&mut sys, &mut BruteForce, &mut v, &capped)
        .unwrap();
    assert_eq!((rep.reason, rep.steps), (StopReason::StepCap, 7));
    let floor = Stop {
        energy_below: Some(1e-3),
        ..Stop::default()
    };
    let rep = fire
        .minimise(&mut sys, &mut BruteForce, &mut v, &floor)
        .unwrap();
    assert_eq!(rep.reason, StopReason::EnergyBelow, "{rep:?}");
    assert!(rep.energy <= 1e-3 * n as f64);
    // The velocity buffer is checked.
    let err = fire.minimise(&mut sys, &mut BruteForce, &mut v[..10], &floor);
    assert!(matches!(err, Err(KernelError::Capacity(_))));
    // A free strain needs stress control.
    let free = Fire::new(FireParams {
        strain_inertia: Some(1.0),
        ..FireParams::default()
    })
    .unwrap();
    assert!(matches!(
        free.minimise(&mut sys, &mut BruteForce, &mut v, &floor),
        Err(KernelError::Config(_))
    ));
    // Bad parameters are refused by name.
    let bad = Fire::<f64>::new(FireParams {
        dt_shrink: 1.5,
        ..FireParams::default()
    });
    assert!(matches!(
        bad,
        Err(ConfigError::BadParameter {
            name: "dt_shrink",
            ..
        })
    ));
}

/// At jamming energies the relative energy rule still means something: a
/// barely jammed packing scaled to `U/N ~ 1e-16` stops on it, with the
/// energy converged to far better than the `1e-16` window.
#[test]
fn relative_energy_rule_at_jamming_energies() {
    let n = 32;
    let (g, x, y, r) = random_packing(n, 0.86, 11);
    let fire = Fire::new(FireParams::default()).unwrap();
    let mut v = vec![0.0; 2 * n];
    let mut sys = system::<f64>(g, Params::rate(0.0), &x, &y, &r);
    let tight = Stop {
        max_force: 1e-15,
        rms_force: 1e-15,
        ..Stop::default()
    };
    let rep = fire
        .minimise(&mut sys, &mut BruteForce, &mut v, &tight)
        .unwrap();
    let e_ref = rep.energy;
    // Tiny eps: the same landscape at U/N ~ 1e-16 scale.
    let (g, _, x, y, r, w) = sys.into_parts();
    let scale = 1e-16 * n as f64 / e_ref;
    let p = Params {
        eps: scale,
        ..Params::rate(0.0)
    };
    let mut tiny = System::new(g, p, x, y, r, w).unwrap();
    // Perturb it a little and minimise with the relative rule alone.
    let (gx, _, mut x, mut y, r, w) = tiny.clone().into_parts();
    let mut rng = Pcg64::seed_from_u64(1);
    for (a, b) in x.iter_mut().zip(y.iter_mut()) {
        *a = gx.wrap_x(*a + 1e-9 * (uniform01(&mut rng) - 0.5));
        *b = gx.wrap_y(*b + 1e-9 * (uniform01(&mut rng) - 0.5));
    }
    tiny = System::new(gx, p, x, y, r, w).unwrap();
    let rule = Stop {
        max_force: 0.0,
        rms_force: 0.0,
        energy_rel: Some(1e-12),
        ..Stop::default()
    };
    let rep = fire
        .minimise(&mut tiny, &mut BruteForce, &mut v, &rule)
        .unwrap();
    assert_eq!(rep.reason, StopReason::EnergyChange, "{rep:?}");
    let per = rep.energy / n as f64;
    assert!((per - 1e-16).abs() < 1e-22, "U/N = {per:e}");
}

/// The rattler search: a rhombus of four disks is removed in two rounds
/// (the two ends have two contacts, then the middle pair one each), and a
/// shrunk disk in a lattice is the only rattler.
#[test]
fn rattlers_recursively() {
    // A rhombus: A-B, A-C, B-C, B-D, C-D in contact (a = 0.95 < d = 1),
    // A and D 2h = 1.65 apart.
    let a = 0.95;
    let h = a * libm::sqrt(3.0) / 2.0;
    let xs = [5.0, 5.0 + h, 5.0 + h, 5.0 + 2.0 * h];
    let ys = [5.0, 5.0 - a / 2.0, 5.0 + a / 2.0, 5.0];
    let geom = LeesEdwards::new(12.0, 12.0, 0.0).unwrap();
    let sys = system::<f64>(geom, Params::rate(0.0), &xs, &ys, &[0.5; 4]);
    let (mut c, mut r) = ([0u32; 4], [false; 4]);
    let rep = sys.rattlers(&mut BruteForce, &mut c, &mut r).unwrap();
    assert_eq!(rep.contacts, 5);
    assert_eq!((rep.rattlers, rep.backbone_contacts, rep.passes), (4, 0, 3));
    assert_eq!(rep.z_backbone(4), 0.0);

    let (lx, ly, x, y) = lattice(8, 8, 0.95);
    let mut radius = vec![0.5; 64];
    radius[9] = 0.2;
    let sys = system::<f64>(
        LeesEdwards::new(lx, ly, 0.0).unwrap(),
        Params::rate(0.0),
        &x,
        &y,
        &radius,
    );
    let (mut c, mut r) = (vec![0u32; 64], vec![false; 64]);
    let rep = sys.rattlers(&mut BruteForce, &mut c, &mut r).unwrap();
    assert_eq!(
        (rep.rattlers, rep.contacts, rep.backbone_contacts),
        (1, 186, 186)
    );
    assert!(r[9] && r.iter().filter(|&&b| b).count() == 1);
    assert!((rep.z_backbone(64) - 2.0 * 186.0 / 63.0).abs() < 1e-12);
    assert!(sys.rattlers(&mut BruteForce, &mut c[..3], &mut r).is_err());
}

macro_rules! for_each_scalar {
    ($($name:ident),*) => {
        mod f64 { $( #[test] fn $name() { super::$name::<f64>() } )* }
        mod f32 { $( #[test] fn $name() { super::$name::<f32>() } )* }
        mod fix { $( #[test] fn $name() { super::$name::<super::Fix>() } )* }
    };
}
for_each_scalar!(lattice_returns, never_raises_energy);
