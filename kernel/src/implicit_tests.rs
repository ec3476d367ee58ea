//! The implicit step against exact answers: its Hessian-vector product
//! against finite differences of the forces, its tiny steps against ROS2's
//! and Heun's (they agree to O(dt^3)), the exact affine flow without
//! contacts, CG's residual, the controller, and a restored controller's
//! bits.

extern crate std;
use std::vec;
use std::vec::Vec;

use super::*;
use crate::geometry::{box_for_density, LeesEdwards};
use crate::init::{bidisperse_disk_area, bidisperse_radii, random_positions};
use crate::integrator::Integrator;
use crate::model::Params;
use crate::neighbours::BruteForce;
use crate::potential::Potential;
use crate::state::WORK_PER_PARTICLE;
use rand_core::SeedableRng;
use rand_pcg::Pcg64;

type VecSystem = System<f64, Vec<f64>>;
type VecImplicit = Implicit<f64, Vec<f64>, Vec<u32>>;

fn packing(n: usize, rho: f64, gamma: f64, params: Params<f64>, seed: u64) -> VecSystem {
    let (lx, ly) = box_for_density(bidisperse_disk_area(n), rho, 1.0);
    let geom = LeesEdwards::new(lx, ly, gamma).unwrap();
    let (mut x, mut y, mut r) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    random_positions(&mut Pcg64::seed_from_u64(seed), &geom, &mut x, &mut y);
    bidisperse_radii(&mut r);
    System::new(geom, params, x, y, r, vec![0.0; WORK_PER_PARTICLE * n]).unwrap()
}

fn controller(n: usize, params: ImplicitParams) -> VecImplicit {
    Implicit::new(
        params,
        n,
        vec![0.0; VecImplicit::work_len(n)],
        vec![0.0; IMPLICIT_COEFFS_PER_CONTACT * 8 * n],
        vec![0; IMPLICIT_INDICES_PER_CONTACT * 8 * n],
    )
    .unwrap()
}

/// A controller that takes exactly `dt` (tolerance far above any error)
/// with CG converged far below the step's differences.
fn fixed(n: usize, dt: f64) -> VecImplicit {
    controller(
        n,
        ImplicitParams {
            tolerance: 1.0,
            cg_fraction: 1e-13,
            dt_initial: dt,
            dt_max: dt,
            ..ImplicitParams::default()
        },
    )
}

/// `b(q) = -grad (U - A sigma gamma)` in reduced coordinates at the
/// system's radii and box, positions `x`, `y`, strain `gamma`.
fn gradient(sys: &VecSystem, x: &[f64], y: &[f64], gamma: f64) -> Vec<f64> {
    let n = sys.len();
    let geom = LeesEdwards::new(sys.geometry().lx(), sys.geometry().ly(), gamma).unwrap();
    let (mut fx, mut fy) = (vec![0.0; n], vec![0.0; n]);
    let du = forces_at(
        &geom,
        sys.params(),
        sys.cutoff(),
        &BruteForce,
        (x, y, sys.radius()),
        &mut fx,
        &mut fy,
    );
    let mut b = vec![0.0; 2 * n + 1];
    for i in 0..n {
        b[i] = fx[i];
        b[n + i] = gamma * fx[i] + fy[i];
    }
    let sigma = match sys.params().ensemble {
        Ensemble::Stress { sigma } => sigma,
        Ensemble::Rate { .. } => 0.0,
    };
    b[2 * n] = geom.area() * sigma - du;
    b
}

/// The contact list of the system's state, and `H v` from it.
fn hessian_times(sys: &VecSystem, v: &[f64]) -> Vec<f64> {
    let n = sys.len();
    let (mut pairs, mut coeffs) = (vec![0u32; 16 * n], vec![0.0; 40 * n]);
    let (count, hgg) = fill_contacts(
        sys.geometry(),
        sys.params(),
        sys.cutoff(),
        &BruteForce,
        (sys.x(), sys.y(), sys.radius()),
        &mut pairs,
        &mut coeffs,
    )
    .unwrap();
    assert!(count > n / 2, "a dense packing: {count} contacts");
    let op = Operator {
        n,
        c: 1.0,
        gamma: sys.geometry().gamma(),
        inv_d: 0.0,
        inv_dg: 0.0,
        contacts: Contacts {
            pairs: &pairs[..2 * count],
            coeffs: &coeffs[..5 * count],
            hgg,
            strain: true,
        },
    };
    let mut out = vec![0.0; 2 * n + 1];
    op.apply(v, &mut out);
    out
}

fn unit_random(len: usize, seed: u64) -> Vec<f64> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let v: Vec<f64> = (0..len)
        .map(|_| crate::init::uniform01(&mut rng) - 0.5)
        .collect();
    let norm = libm::sqrt(v.iter().map(|a| a * a).sum::<f64>());
    v.into_iter().map(|a| a / norm).collect()
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |m, a| m.max(a.abs()))
}

#[test]
fn hessian_vector_product_matches_finite_differences_of_the_forces() {
    for potential in [Potential::Harmonic, Potential::Hertzian] {
        for gamma in [0.0, 0.37] {
            let params = Params {
                potential,
                ..Params::stress(1e-3)
            };
            let sys = packing(48, 0.9, gamma, params, 7);
            let n = sys.len();
            let v = unit_random(2 * n + 1, 3);
            let hv = hessian_times(&sys, &v);
            let h = 1e-7;
            let shifted = |s: f64| {
                let x: Vec<f64> = (0..n).map(|i| sys.x()[i] + s * v[i]).collect();
                let y: Vec<f64> = (0..n).map(|i| sys.y()[i] + s * v[n + i]).collect();
                gradient(&sys, &x, &y, gamma + s * v[2 * n])
            };
            let (bp, bm) = (shifted(h), shifted(-h));
            let fd: Vec<f64> = bp
                .iter()
                .zip(&bm)
                .map(|(p, m)| -(p - m) / (2.0 * h))
                .collect();
            let diff: Vec<f64> = hv.iter().zip(&fd).map(|(a, b)| a - b).collect();
            let scale = max_abs(&hv);
            assert!(scale > 0.1, "{potential:?}: |Hv| = {scale}");
            assert!(
                max_abs(&diff) <= 1e-6 * scale,
                "{potential:?} gamma {gamma}: |Hv - fd| = {:e} of {scale:e} (strain entry {} against {})",
                max_abs(&diff),
                hv[2 * n],
                fd[2 * n]
            );
        }
    }
}

/// Largest difference of the reduced coordinates and the strain.
fn distance(a: &VecSystem, b: &VecSystem) -> f64 {
    let (lx, ly) = (a.geometry().lx(), a.geometry().ly());
    let per = |d: f64, l: f64| d - l * libm::round(d / l);
    let mut m = (a.geometry().total_strain() - b.geometry().total_strain()).abs();
    for i in 0..a.len() {
        m = m.max(per(a.x()[i] - b.x()[i], lx).abs());
        m = m.max(per(a.y()[i] - b.y()[i], ly).abs());
    }
    m
}

#[test]
fn tiny_steps_agree_with_ros2_and_heun_to_third_order() {
    let start = packing(40, 0.86, 0.1, Params::stress(1e-2), 11);
    for method in [Integrator::Ros2, Integrator::Heun] {
        let mut diffs = Vec::new();
        let mut moved = Vec::new();
        for dt in [0.02, 0.01, 0.005] {
            let (mut a, mut b) = (start.clone(), start.clone());
            let mut ctl = fixed(a.len(), dt);
            let rep = a.step_implicit(&mut BruteForce, &mut ctl).unwrap();
            assert_eq!((rep.dt, rep.rejected), (dt, 0));
            b.step_with(&mut BruteForce, dt, method).unwrap();
            diffs.push(distance(&a, &b));
            moved.push(distance(&a, &start));
        }
        // Second order each: the steps differ by O(dt^3), a factor 8 per
        // halving, while each moves by O(dt).
        for k in 0..2 {
            let ratio = diffs[k] / diffs[k + 1];
            assert!(
                ratio > 6.0 && ratio < 10.0,
                "{method:?}: differences {diffs:?} (moved {moved:?})"
            );
        }
        assert!(diffs[0] < 1e-2 * moved[0], "{diffs:?} against {moved:?}");
    }
}

#[test]
fn a_dilute_system_moves_affinely_exactly() {
    let n = 4;
    let (lx, ly) = (40.0, 40.0);
    let geom = LeesEdwards::new(lx, ly, 0.0).unwrap();
    let x = vec![1.0, 11.0, 21.0, 31.0];
    let y = vec![2.0, 12.0, 22.0, 32.0];
    let r = vec![0.5, 0.5, 0.7, 0.7];
    let sigma = 1e-4;
    let mut params = Params::stress(sigma);
    params.strain_mobility = 2.0;
    let mut sys = System::new(geom, params, x.clone(), y.clone(), r, vec![0.0; 8 * n]).unwrap();
    let mut ctl = controller(
        n,
        ImplicitParams {
            dt_initial: 0.5,
            ..ImplicitParams::default()
        },
    );
    let mut dts = Vec::new();
    for _ in 0..4 {
        let before = sys.geometry().total_strain();
        let rep = sys.step_implicit(&mut BruteForce, &mut ctl).unwrap();
        assert_eq!(rep.rejected, 0);
        assert_eq!(rep.step.heun_error, 0.0);
        let rate = 2.0 * lx * ly * sigma;
        let moved = sys.geometry().total_strain() - before;
        assert!(
            (moved - rate * rep.dt).abs() <= 1e-13 * rate * rep.dt,
            "strain {moved} against {}",
            rate * rep.dt
        );
        assert!((rep.step.gamma_dot - rate).abs() <= 1e-13 * rate);
        dts.push(rep.dt);
    }
    // The flow is affine: y stays, and the lab x (x + gamma y with the
    // total strain: remaps shift the reduced x by whole periods) too.
    assert_eq!(sys.y(), &y[..]);
    let strain = sys.geometry().total_strain();
    for i in 0..n {
        let d = sys.x()[i] + (sys.geometry().gamma() - strain) * y[i] - x[i];
        assert!(
            (d - lx * libm::round(d / lx)).abs() < 1e-12,
            "particle {i}: {d}"
        );
    }
    // No error, so the step doubles every time.
    assert_eq!(dts, vec![0.5, 1.0, 2.0, 4.0]);
}

#[test]
fn the_rate_ensemble_imposes_its_strain_exactly() {
    let rate = 1e-3;
    let mut sys = packing(32, 0.86, 0.0, Params::rate(rate), 5);
    let mut ctl = controller(32, ImplicitParams::default());
    for _ in 0..5 {
        let before = sys.geometry().total_strain();
        let rep = sys.step_implicit(&mut BruteForce, &mut ctl).unwrap();
        let moved = sys.geometry().total_strain() - before;
        assert!((moved - rate * rep.dt).abs() <= 1e-12 * rate * rep.dt);
        assert!(rep.step.heun_error <= 1e-5);
    }
}

#[test]
fn the_cg_solution_satisfies_its_system_to_the_tolerance() {
    // A flowing state (a random start is far from one: its overlaps put
    // negative eigenvalues into H that make W indefinite at these steps).
    let mut sys = packing(64, 0.86, 0.2, Params::stress(1e-3), 9);
    for _ in 0..2000 {
        sys.step_with(&mut BruteForce, 0.2, Integrator::Ros2)
            .unwrap();
    }
    let n = sys.len();
    let m = 2 * n + 1;
    let (mut pairs, mut coeffs) = (vec![0u32; 16 * n], vec![0.0; 40 * n]);
    let (count, hgg) = fill_contacts(
        sys.geometry(),
        sys.params(),
        sys.cutoff(),
        &BruteForce,
        (sys.x(), sys.y(), sys.radius()),
        &mut pairs,
        &mut coeffs,
    )
    .unwrap();
    for dt in [0.5, 3.0, 20.0] {
        let op = Operator {
            n,
            c: ROS2_GAMMA * dt,
            gamma: sys.geometry().gamma(),
            inv_d: 1.0,
            inv_dg: 1.0,
            contacts: Contacts {
                pairs: &pairs[..2 * count],
                coeffs: &coeffs[..5 * count],
                hgg,
                strain: true,
            },
        };
        let mut pre = vec![0.0; 3 * n + 1];
        op.precondition(&mut pre);
        let b = unit_random(m, 21);
        let mut x = vec![0.0; m];
        let (mut r, mut z, mut p, mut ap) =
            (vec![0.0; m], vec![0.0; m], vec![0.0; m], vec![0.0; m]);
        let mut s = Scratch {
            r: &mut r,
            z: &mut z,
            p: &mut p,
            ap: &mut ap,
        };
        let atol = 1e-9;
        let (it, ok) = cg(&op, &pre, &b, &mut x, &mut s, atol, 5000);
        assert!(ok && it > 1, "dt {dt}: {it} iterations, converged {ok}");
        let mut wx = vec![0.0; m];
        op.apply(&x, &mut wx);
        let res = libm::sqrt(
            wx.iter()
                .zip(&b)
                .map(|(a, c)| (a - c) * (a - c))
                .sum::<f64>(),
        );
        assert!(res <= 1.01 * atol, "dt {dt}: residual {res:e}");
        // A warm start at the solution needs no iteration.
        let (again, ok) = cg(&op, &pre, &b, &mut x, &mut s, 1.01 * atol, 5000);
        assert!(ok && again == 0, "{again}");
    }
}

#[test]
fn the_controller_meets_its_tolerance_and_counts_rejections() {
    let mut sys = packing(48, 0.86, 0.0, Params::stress(1e-3), 13);
    let tolerance = 1e-8;
    let mut ctl = controller(
        48,
        ImplicitParams {
            tolerance,
            dt_initial: 5.0,
            ..ImplicitParams::default()
        },
    );
    let first = sys.step_implicit(&mut BruteForce, &mut ctl).unwrap();
    assert!(first.rejected > 0 && first.dt < 5.0, "{first:?}");
    assert!(first.cg_iterations > 0);
    for _ in 0..20 {
        let rep = sys.step_implicit(&mut BruteForce, &mut ctl).unwrap();
        assert!(rep.step.heun_error <= tolerance, "{rep:?}");
        assert!(rep.dt <= 2.0 * first.dt.max(rep.dt / 2.0));
    }
}

#[test]
fn a_restored_controller_takes_the_same_steps() {
    let mut a = packing(40, 0.86, 0.0, Params::stress(1e-3), 17);
    let mut ca = controller(40, ImplicitParams::default());
    for _ in 0..3 {
        a.step_implicit(&mut BruteForce, &mut ca).unwrap();
    }
    let mut b = a.clone();
    let mut cb = controller(40, ImplicitParams::default());
    let (k1, k2) = ca.stages().unwrap();
    let (k1, k2) = (k1.to_vec(), k2.to_vec());
    cb.restore(ca.dt(), Some((&k1, &k2)));
    for _ in 0..3 {
        let ra = a.step_implicit(&mut BruteForce, &mut ca).unwrap();
        let rb = b.step_implicit(&mut BruteForce, &mut cb).unwrap();
        assert_eq!(ra, rb);
    }
    assert_eq!(a.x(), b.x());
    assert_eq!(a.geometry().gamma(), b.geometry().gamma());
}

#[test]
fn a_full_contact_list_is_a_capacity_error_and_changes_nothing() {
    let mut sys = packing(40, 0.9, 0.0, Params::stress(1e-3), 19);
    let before = sys.clone();
    let mut ctl: VecImplicit = Implicit::new(
        ImplicitParams::default(),
        40,
        vec![0.0; VecImplicit::work_len(40)],
        vec![0.0; 5 * 3],
        vec![0; 2 * 3],
    )
    .unwrap();
    let e = sys.step_implicit(&mut BruteForce, &mut ctl).unwrap_err();
    assert!(matches!(
        e,
        StepError::Capacity(CapacityError::TooManyPairs { capacity: 3 })
    ));
    assert_eq!(sys.x(), before.x());
}

#[test]
fn f32_and_fixed_point_steps_follow_f64() {
    fn run<S: Scalar>() -> f64 {
        let n = 32;
        let (lx, ly) = box_for_density(bidisperse_disk_area(n), 0.86, 1.0);
        let geom = LeesEdwards::new(S::from_f64(lx), S::from_f64(ly), S::zero()).unwrap();
        let g64 = LeesEdwards::new(lx, ly, 0.0).unwrap();
        let (mut x, mut y, mut r) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        random_positions(&mut Pcg64::seed_from_u64(23), &g64, &mut x, &mut y);
        bidisperse_radii(&mut r);
        let c = |v: &[f64]| v.iter().map(|&a| S::from_f64(a)).collect::<Vec<S>>();
        let mut sys = System::new(
            geom,
            Params::stress(S::from_f64(1e-2)),
            c(&x),
            c(&y),
            c(&r),
            vec![S::zero(); 8 * n],
        )
        .unwrap();
        let mut ctl: Implicit<S, Vec<S>, Vec<u32>> = Implicit::new(
            ImplicitParams {
                tolerance: 1e-3,
                ..ImplicitParams::default()
            },
            n,
            vec![S::zero(); Implicit::<S, Vec<S>, Vec<u32>>::work_len(n)],
            vec![S::zero(); 40 * n],
            vec![0; 16 * n],
        )
        .unwrap();
        let mut time = 0.0;
        while time < 20.0 {
            time += sys.step_implicit(&mut BruteForce, &mut ctl).unwrap().dt;
        }
        sys.geometry().total_strain() / time
    }
    let (a, b, c) = (run::<f64>(), run::<f32>(), run::<crate::Fix>());
    assert!(a > 0.0);
    assert!((a - b).abs() < 0.05 * a, "f64 {a}, f32 {b}");
    assert!((a - c).abs() < 0.05 * a, "f64 {a}, fixed {c}");
}
