//! Lees-Edwards and force invariants of the kernel, as properties over random
//! configurations, for every scalar type (docs/model.md, section 5).

// `ensure!(a < b)` negates a comparison on purpose: NaN must fail it.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::type_complexity)]

use proptest::prelude::*;
use proptest::test_runner::{Config, FileFailurePersistence, TestCaseError, TestRunner};
use shearjam_kernel::{BruteForce, Ensemble, LeesEdwards, Neighbours, Params, Potential, Scalar};
use shearjam_tests::{
    forces, lattice_system, random_system, row_list, scalar_tests, tol, verlet_list, with_state,
    Cells, VecSystem,
};

fn runner(cases: u32) -> TestRunner {
    TestRunner::new(Config {
        cases,
        failure_persistence: Some(Box::new(FileFailurePersistence::Direct(
            "proptest-regressions/kernel_invariants.txt",
        ))),
        ..Config::default()
    })
}

/// A random configuration: (n, rho, gamma, seed, potential).
fn configs() -> impl Strategy<Value = (usize, f64, f64, u64, Potential)> {
    (
        8usize..160,
        0.55f64..0.95,
        -0.5f64..0.5,
        any::<u64>(),
        prop_oneof![Just(Potential::Harmonic), Just(Potential::Hertzian)],
    )
}

fn params<S: Scalar>(potential: Potential, sigma: f64) -> Params<S> {
    Params {
        potential,
        ..Params::stress(S::from_f64(sigma))
    }
}

/// A xorshift generator of uniform values in [-0.5, 0.5) from `seed`.
fn centred_uniform(seed: u64) -> impl FnMut() -> f64 {
    let mut state = seed | 1;
    move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }
}

fn close(a: f64, b: f64, rel: f64, scale: f64) -> bool {
    (a - b).abs() <= rel * scale.max(a.abs()).max(b.abs())
}

macro_rules! ensure {
    ($cond:expr, $($fmt:tt)*) => {
        if !$cond {
            return Err(TestCaseError::fail(format!($($fmt)*)));
        }
    };
}

/// Energy, shear stress, pressure and forces of two systems agree.
fn same_physics<S: Scalar>(
    a: &mut VecSystem<S>,
    b: &mut VecSystem<S>,
    rel: f64,
) -> Result<(), TestCaseError> {
    let mut cells = Cells::new();
    let (ma, fxa, fya) = forces(a, &mut cells);
    let (mb, fxb, fyb) = forces(b, &mut cells);
    ensure!(
        ma.contacts == mb.contacts,
        "contacts {} vs {}",
        ma.contacts,
        mb.contacts
    );
    let escale = ma.energy.to_f64().abs() + 1e-3;
    ensure!(
        close(ma.energy.to_f64(), mb.energy.to_f64(), rel, escale),
        "energy {:?} vs {:?}",
        ma.energy,
        mb.energy
    );
    let sscale = ma.virial.to_f64().abs() + 1e-3;
    ensure!(
        close(ma.du_dgamma.to_f64(), mb.du_dgamma.to_f64(), rel, sscale),
        "dU/dgamma {:?} vs {:?}",
        ma.du_dgamma,
        mb.du_dgamma
    );
    ensure!(
        close(ma.virial.to_f64(), mb.virial.to_f64(), rel, sscale),
        "virial {:?} vs {:?}",
        ma.virial,
        mb.virial
    );
    let fscale = fxa
        .iter()
        .chain(fya.iter())
        .fold(1e-3f64, |m, v| m.max(v.abs()));
    for i in 0..fxa.len() {
        ensure!(
            close(fxa[i], fxb[i], rel, fscale) && close(fya[i], fyb[i], rel, fscale),
            "force on {i}: ({}, {}) vs ({}, {})",
            fxa[i],
            fya[i],
            fxb[i],
            fyb[i]
        );
    }
    Ok(())
}

/// A fast structure's force loop against the generic per-pair closure over
/// a cell list: forces and every pair sum, both potentials, strains across
/// the whole window, after moves that keep the list and after ones that
/// rebuild it; `n` particles from `sizes` at a density from `densities`
/// (both within the test cell list's 1024 cells).
fn fast_loop_matches_the_simple_path<S: Scalar, L: Neighbours<S>>(
    sizes: core::ops::Range<usize>,
    densities: core::ops::Range<f64>,
    cases: u32,
    make: fn(usize) -> L,
    builds: fn(&L) -> u64,
) {
    let t = tol::<S>();
    let sized = (
        sizes,
        densities,
        -0.5f64..0.5,
        any::<u64>(),
        prop_oneof![Just(Potential::Harmonic), Just(Potential::Hertzian)],
    );
    runner(cases)
        .run(
            &(sized, any::<u64>()),
            |((n, rho, gamma, seed, pot), moves)| {
                let mut simple = random_system::<S>(n, rho, gamma, seed, params(pot, 1e-3));
                let mut fast = simple.clone();
                let mut list = make(n);
                let mut cells = Cells::new();
                let mut rand = centred_uniform(moves);
                for round in 0..4 {
                    let (ms, fxs, fys) = forces(&mut simple, &mut cells);
                    let (mf, fxf, fyf) = forces(&mut fast, &mut list);
                    ensure!(
                        ms.contacts == mf.contacts,
                        "round {round}: contacts {} vs {}",
                        ms.contacts,
                        mf.contacts
                    );
                    let fscale = fxs.iter().chain(&fys).fold(1e-3f64, |m, v| m.max(v.abs()));
                    for i in 0..n {
                        ensure!(
                            close(fxs[i], fxf[i], t.same * 10.0, fscale)
                                && close(fys[i], fyf[i], t.same * 10.0, fscale),
                            "round {round}: force on {i}: ({}, {}) vs ({}, {})",
                            fxs[i],
                            fys[i],
                            fxf[i],
                            fyf[i]
                        );
                    }
                    let scale = ms.virial.to_f64().abs() + 1e-3;
                    for (what, a, b) in [
                        ("energy", ms.energy, mf.energy),
                        ("dU/dgamma", ms.du_dgamma, mf.du_dgamma),
                        ("virial", ms.virial, mf.virial),
                        ("d2U/dgamma2", ms.d2u_dgamma2, mf.d2u_dgamma2),
                        ("sum |F|^2", ms.sum_f2, mf.sum_f2),
                        ("max |F|^2", ms.max_f2, mf.max_f2),
                    ] {
                        let sc = if what.contains("F|") {
                            fscale * fscale * n as f64
                        } else {
                            scale
                        };
                        ensure!(
                            close(a.to_f64(), b.to_f64(), t.same * 10.0, sc),
                            "round {round}: {what} {:?} vs {:?}",
                            a,
                            b
                        );
                    }
                    // Move both the same way: small moves keep the list,
                    // the shear step of the last round rebuilds it.
                    let g = *simple.geometry();
                    let dg = if round == 2 { 0.3 } else { 0.01 * rand() };
                    let step = |v: &[S], wrap: &dyn Fn(S) -> S, r: &mut dyn FnMut() -> f64| {
                        v.iter()
                            .map(|&c| wrap(c + S::from_f64(0.02 * r())))
                            .collect::<Vec<S>>()
                    };
                    let x = step(simple.x(), &|c| g.wrap_x(c), &mut rand);
                    let y = step(simple.y(), &|c| g.wrap_y(c), &mut rand);
                    let gam = g.gamma() + S::from_f64(dg);
                    simple = with_state(&simple, gam, x.clone(), y.clone());
                    fast = with_state(&fast, gam, x, y);
                }
                ensure!(
                    builds(&list) >= 2,
                    "the shear step did not rebuild the list"
                );
                Ok(())
            },
        )
        .unwrap();
}

scalar_tests! {
    fn no_contacts_flow_is_exactly_affine<S>() {
        runner(64)
            .run(
                &(2usize..9, -0.3f64..0.3, -1e-3f64..1e-3, 0.1f64..2.0, any::<u64>()),
                |(k, gamma, sigma, dgam, seed)| {
                    let p = Params {
                        strain_mobility: S::from_f64(dgam),
                        ..Params::stress(S::from_f64(sigma))
                    };
                    let mut sys = lattice_system::<S>(k.max(4), 1.6, 0.05, gamma, seed, p);
                    let (x0, y0) = (sys.x().to_vec(), sys.y().to_vec());
                    let mut cells = Cells::new();
                    let dt = S::from_f64(0.01);
                    let expected = S::from_f64(dgam) * (sys.geometry().area() * S::from_f64(sigma));
                    for _ in 0..5 {
                        let rep = sys.step(&mut cells, dt).unwrap();
                        ensure!(rep.contacts == 0, "a contact in the dilute lattice");
                        ensure!(rep.remaps == 0, "unexpected remap");
                        ensure!(
                            rep.gamma_dot == expected && rep.gamma_dot_start == expected,
                            "gamma-dot {:?}, expected D_gamma A sigma = {:?}",
                            rep.gamma_dot,
                            expected
                        );
                    }
                    ensure!(sys.x() == &x0[..] && sys.y() == &y0[..], "reduced coordinates moved");
                    Ok(())
                },
            )
            .unwrap();
    }

    fn forces_sum_to_zero<S>() {
        runner(64)
            .run(&configs(), |(n, rho, gamma, seed, pot)| {
                let mut sys = random_system::<S>(n, rho, gamma, seed, params(pot, 1e-3));
                let (_, fx, fy) = forces(&mut sys, &mut Cells::new());
                let scale: f64 = fx.iter().chain(fy.iter()).map(|v| v.abs()).sum::<f64>() + 1e-12;
                let (sx, sy): (f64, f64) = (fx.iter().sum(), fy.iter().sum());
                let t = tol::<S>().same;
                ensure!(sx.abs() <= t * scale && sy.abs() <= t * scale, "sum F = ({sx}, {sy}), scale {scale}");
                Ok(())
            })
            .unwrap();
    }

    fn translation_invariance<S>() {
        runner(64)
            .run(
                &(configs(), 0.0f64..1.0, 0.0f64..1.0),
                |((n, rho, gamma, seed, pot), a, b)| {
                    let mut s1 = random_system::<S>(n, rho, gamma, seed, params(pot, 1e-3));
                    let g = *s1.geometry();
                    let (da, db) = (S::from_f64(a) * g.lx(), S::from_f64(b) * g.ly());
                    let x: Vec<S> = s1.x().iter().map(|&v| g.wrap_x(v + da)).collect();
                    let y: Vec<S> = s1.y().iter().map(|&v| g.wrap_y(v + db)).collect();
                    let mut s2 = with_state(&s1, g.gamma(), x, y);
                    same_physics(&mut s1, &mut s2, tol::<S>().same)
                },
            )
            .unwrap();
    }

    fn strain_remap_changes_nothing<S>() {
        runner(64)
            .run(&(configs(), prop_oneof![Just(1i32), Just(-1i32)], 0.0f64..0.1),
                |((n, rho, _, seed, pot), k, off)| {
                // A strain near the window edge, so that both images are usual.
                let gamma = if k > 0 { 0.5 - off } else { -0.5 + off };
                let mut s1 = random_system::<S>(n, rho, gamma, seed, params(pot, 1e-3));
                let mut g = *s1.geometry();
                let mut x = s1.x().to_vec();
                let y = s1.y().to_vec();
                g.shift_image(k, &mut x, &y);
                ensure!(g.remaps() == k as i64, "remap count");
                ensure!(
                    (g.total_strain() - s1.geometry().total_strain()).abs() < 10.0 * tol::<S>().same,
                    "total strain changed: {} vs {}", g.total_strain(), s1.geometry().total_strain()
                );
                // Lab positions agree modulo Lx.
                let l = g.lx().to_f64();
                for i in 0..n {
                    let (a, _) = s1.geometry().lab_position(s1.x()[i], s1.y()[i]);
                    let (b, _) = g.lab_position(x[i], y[i]);
                    let d = (a.to_f64() - b.to_f64()) / l;
                    ensure!((d - d.round()).abs() * l < 20.0 * tol::<S>().same * l, "lab x of {i}: {a:?} vs {b:?}");
                }
                let mut s2 = with_state(&s1, g.gamma(), x, y);
                same_physics(&mut s1, &mut s2, 20.0 * tol::<S>().same)
            })
            .unwrap();
    }

    fn cell_list_finds_exactly_the_brute_force_pairs<S>() {
        runner(96)
            .run(
                &(configs(), prop_oneof![
                    -0.5f64..0.5,
                    0.49f64..0.5,
                    -0.5f64..-0.49,
                    -3.0f64..3.0
                ]),
                |((n, rho, _, seed, pot), gamma)| {
                    let sys = random_system::<S>(n, rho, gamma, seed, params(pot, 1e-3));
                    let g = *sys.geometry();
                    let rc = sys.cutoff();
                    let collect = |nb: &dyn Fn(&mut dyn FnMut(usize, usize, S, S, S))| {
                        let mut v = Vec::new();
                        nb(&mut |i, j, rx, ry, _| v.push((i, j, rx.to_f64(), ry.to_f64())));
                        v.sort_by_key(|a| (a.0, a.1));
                        v
                    };
                    let mut cells = Cells::new();
                    cells.rebuild(&g, sys.x(), sys.y(), sys.radius(), rc).unwrap();
                    let from_cells = collect(&|f| cells.for_each_pair(&g, g.gamma(), sys.x(), sys.y(), rc, f));
                    let from_brute = collect(&|f| BruteForce.for_each_pair(&g, g.gamma(), sys.x(), sys.y(), rc, f));
                    ensure!(from_cells == from_brute, "cells found {} pairs, brute force {}", from_cells.len(), from_brute.len());
                    Ok(())
                },
            )
            .unwrap();
    }

    fn verlet_list_matches_brute_force_as_particles_move_and_shear<S>() {
        runner(48)
            .run(&(configs(), any::<u64>()), |((n, rho, gamma, seed, pot), moves)| {
                let sys = random_system::<S>(n, rho, gamma, seed, params(pot, 1e-3));
                let mut g = *sys.geometry();
                let rc = sys.cutoff();
                let (mut x, mut y) = (sys.x().to_vec(), sys.y().to_vec());
                let r = sys.radius();
                let mut list = verlet_list::<S>(n);
                let mut rand = centred_uniform(moves);
                for round in 0..12 {
                    // Small random moves and a little shear: some rounds keep
                    // the list, some force a rebuild.
                    for i in 0..n {
                        x[i] = g.wrap_x(x[i] + S::from_f64(0.03 * rand()));
                        y[i] = g.wrap_y(y[i] + S::from_f64(0.03 * rand()));
                    }
                    g = LeesEdwards::new(g.lx(), g.ly(), g.gamma() + S::from_f64(0.02 * rand())).unwrap();
                    list.rebuild(&g, &x, &y, r, rc).unwrap();
                    // The list's contract: every pair closer than its
                    // contact distance (the pairs that interact), once.
                    let touching = |i: usize, j: usize, r2: S| r2 < (r[i] + r[j]) * (r[i] + r[j]);
                    let mut a = Vec::new();
                    list.for_each_pair(&g, g.gamma(), &x, &y, rc, |i, j, rx, ry, r2| {
                        if touching(i, j, r2) {
                            a.push((i, j, rx.to_f64(), ry.to_f64()))
                        }
                    });
                    a.sort_by_key(|p| (p.0, p.1));
                    let mut b = Vec::new();
                    BruteForce.for_each_pair(&g, g.gamma(), &x, &y, rc, |i, j, rx, ry, r2| {
                        if touching(i, j, r2) {
                            b.push((i, j, rx.to_f64(), ry.to_f64()))
                        }
                    });
                    ensure!(a == b, "round {round}: list {} pairs, brute force {} ({} builds)", a.len(), b.len(), list.builds());
                }
                ensure!(list.builds() < 12, "the list was rebuilt every round");
                Ok(())
            })
            .unwrap();
    }

    fn vectorised_force_loop_matches_the_simple_path<S>() {
        // The Verlet list's branch-free loop.
        fast_loop_matches_the_simple_path::<S, _>(8..160, 0.55..0.95, 48, verlet_list::<S>, |l| l.builds());
    }

    fn row_list_matches_the_simple_path<S>() {
        // The two-pass loop (pair forces, then the gather in rows of 8):
        // sizes up to three tiles of 512 and partial last rows, so
        // particles move between rows' partners and tiles' pairs.
        fast_loop_matches_the_simple_path::<S, _>(8..1200, 0.8..0.95, 24, row_list::<S>, |l| l.list().builds());
    }

    fn stresses_are_derivatives_of_the_energy<S>() {
        let t = tol::<S>();
        let (checked, cases) = (std::cell::Cell::new(0), 48);
        runner(cases)
            .run(&configs(), |(n, rho, gamma, seed, pot)| {
                let mut s0 = random_system::<S>(n, rho.max(0.75), gamma, seed, params(pot, 1e-3));
                let (m0, _, _) = forces(&mut s0, &mut Cells::new());
                let h = t.h;
                let g = *s0.geometry();
                let energy_at = |gam: f64| {
                    let mut s = with_state(&s0, S::from_f64(gam), s0.x().to_vec(), s0.y().to_vec());
                    forces(&mut s, &mut Cells::new()).0
                };
                let (up, down) = (energy_at(gamma + h), energy_at(gamma - h));
                // The identities hold away from contact changes: V'' jumps at contact.
                if up.contacts != m0.contacts || down.contacts != m0.contacts {
                    return Ok(());
                }
                checked.set(checked.get() + 1);
                let gam_h = S::from_f64(gamma + h).to_f64() - S::from_f64(gamma - h).to_f64();
                let fd = (up.energy.to_f64() - down.energy.to_f64()) / gam_h;
                let scale = m0.virial.to_f64().abs() + 1e-2;
                ensure!(close(fd, m0.du_dgamma.to_f64(), t.fd, scale), "dU/dgamma {:?} vs FD {fd}", m0.du_dgamma);
                let fd2 = (up.du_dgamma.to_f64() - down.du_dgamma.to_f64()) / gam_h;
                let scale2 = m0.d2u_dgamma2.to_f64().abs() + m0.contacts as f64 * 0.05 + 1e-2;
                ensure!(close(fd2, m0.d2u_dgamma2.to_f64(), t.fd, scale2), "d2U/dgamma2 {:?} vs FD {fd2}", m0.d2u_dgamma2);

                // Affine dilation by (1 + e): P = -dU/dA.
                let dilated = |e: f64| {
                    let f = S::from_f64(1.0 + e);
                    let sys = shearjam_tests::system_from::<S>(
                        (g.lx() * f).to_f64(), (g.ly() * f).to_f64(), gamma,
                        &s0.x().iter().map(|&v| (v * f).to_f64()).collect::<Vec<_>>(),
                        &s0.y().iter().map(|&v| (v * f).to_f64()).collect::<Vec<_>>(),
                        &s0.radius().iter().map(|v| v.to_f64()).collect::<Vec<_>>(),
                        *s0.params(),
                    );
                    let area = sys.geometry().area().to_f64();
                    let mut sys = sys;
                    (forces(&mut sys, &mut Cells::new()).0.energy.to_f64(), area)
                };
                let ((eu, au), (ed, ad)) = (dilated(h), dilated(-h));
                let p_fd = -(eu - ed) / (au - ad);
                let p = m0.pressure(s0.geometry()).to_f64();
                ensure!(close(p_fd, p, t.fd, p.abs() + 1e-3), "pressure {p} vs FD {p_fd}");
                // p_xy, as the kernel normalises it, is the slope of U(gamma)
                // per area at fixed reduced coordinates.
                let area = g.area().to_f64();
                let pxy = m0.p_xy(s0.geometry()).to_f64();
                ensure!(close(pxy, fd / area, t.fd, scale / area), "p_xy {pxy} vs FD (dU/dgamma)/A = {}", fd / area);
                // A step reports the stresses of the state it starts from.
                let mut s1 = s0.clone();
                let rep = s1.step(&mut Cells::new(), S::from_f64(1e-4));
                ensure!(rep.is_ok(), "a step of 1e-4 failed: {rep:?}");
                let rep = rep.unwrap();
                ensure!(close(rep.p_xy.to_f64(), fd / area, t.fd, scale / area), "step's p_xy {:?} vs FD {}", rep.p_xy, fd / area);
                ensure!(close(rep.pressure.to_f64(), p_fd, t.fd, p.abs() + 1e-3), "step's pressure {:?} vs FD {p_fd}", rep.pressure);
                Ok(())
            })
            .unwrap();
        // Shrinking can rerun cases; what matters is that most were checked.
        assert!(checked.get() >= cases / 2, "only {} of {cases} cases were free of contact changes", checked.get());
    }
}

/// One Heun step done by hand in f64 from the kernel's own forces: the
/// predictor at the start's rates, the forces again at the predicted
/// positions *and* strain, the mean of the two. Returns the new reduced
/// coordinates (unwrapped), the strain advanced, and the start's `dgamma/dt`.
fn heun_by_hand(sys: &VecSystem<f64>, dt: f64) -> (Vec<f64>, Vec<f64>, f64, f64) {
    let p = *sys.params();
    let g = *sys.geometry();
    let rate_at = |s: &mut VecSystem<f64>| {
        let (m, fx, fy) = forces(s, &mut Cells::new());
        let gam = s.geometry().gamma();
        let gd = match p.ensemble {
            Ensemble::Stress { sigma } => {
                p.strain_mobility * (s.geometry().area() * sigma - m.du_dgamma)
            }
            Ensemble::Rate { rate } => rate,
        };
        let vx: Vec<f64> = (0..fx.len())
            .map(|i| p.mobility * (fx[i] - gam * fy[i]))
            .collect();
        let vy: Vec<f64> = fy.iter().map(|f| p.mobility * f).collect();
        (vx, vy, gd)
    };
    let mut s0 = sys.clone();
    let (vx0, vy0, gd0) = rate_at(&mut s0);
    let xp: Vec<f64> = (0..sys.len())
        .map(|i| g.wrap_x(sys.x()[i] + dt * vx0[i]))
        .collect();
    let yp: Vec<f64> = (0..sys.len())
        .map(|i| g.wrap_y(sys.y()[i] + dt * vy0[i]))
        .collect();
    let mut sp = with_state(sys, g.gamma() + dt * gd0, xp, yp);
    let (vx1, vy1, gd1) = rate_at(&mut sp);
    let x1 = (0..sys.len())
        .map(|i| sys.x()[i] + dt * 0.5 * (vx0[i] + vx1[i]))
        .collect();
    let y1 = (0..sys.len())
        .map(|i| sys.y()[i] + dt * 0.5 * (vy0[i] + vy1[i]))
        .collect();
    (x1, y1, dt * 0.5 * (gd0 + gd1), gd0)
}

/// Each ensemble drives the strain by its own equation, on a dense packing
/// with contacts: under rate control every step advances the total strain by
/// exactly `rate dt` and reports `dgamma/dt = rate`, whatever the forces;
/// under stress control the start's `dgamma/dt` is `D_gamma (A sigma -
/// dU/dgamma)` of the measured state and the step applies the Heun mean of it
/// and the predicted state's, so it is not the rate. In both, the particles
/// follow the Heun step done by hand from the kernel's forces, the predictor
/// evaluated at the predicted strain (`rate dt` later under rate control).
#[test]
fn each_ensemble_drives_the_strain_by_its_own_equation() {
    let rate = 2e-3;
    let dt = 0.05;
    let stress = Params {
        strain_mobility: 0.5,
        ..Params::stress(1e-3)
    };
    for params in [Params::rate(rate), stress] {
        let mut sys = random_system::<f64>(64, 0.84, 0.1, 5, params);
        let mut cells = Cells::new();
        let l = sys.geometry().lx();
        for k in 0..10 {
            let m = sys.measure(&mut cells).unwrap();
            assert!(m.contacts > 0, "step {k}: the packing has no contacts");
            let (x1, y1, dgamma, gd0) = heun_by_hand(&sys, dt);
            let before = sys.geometry().total_strain();
            let r = sys.step(&mut cells, dt).unwrap();
            let advanced = sys.geometry().total_strain() - before;
            assert_eq!(r.remaps, 0);
            match params.ensemble {
                Ensemble::Rate { .. } => {
                    assert_eq!((r.gamma_dot, r.gamma_dot_start), (rate, rate), "step {k}");
                    assert!(
                        (advanced - rate * dt).abs() < 1e-15,
                        "step {k}: strain advanced {advanced}, not rate dt"
                    );
                }
                Ensemble::Stress { .. } => {
                    assert!(
                        (r.gamma_dot_start - gd0).abs() <= 1e-12 * gd0.abs().max(1e-3),
                        "step {k}: dgamma/dt at the start {} vs D_gamma (A sigma - dU/dgamma) = {gd0}",
                        r.gamma_dot_start
                    );
                    assert!(
                        (r.gamma_dot * dt - dgamma).abs() <= 1e-12 * dgamma.abs().max(1e-6),
                        "step {k}: strain step {} vs Heun's {dgamma}",
                        r.gamma_dot * dt
                    );
                    assert!(
                        (advanced - dgamma).abs() <= 1e-12 * dgamma.abs().max(1e-6),
                        "step {k}: total strain advanced {advanced} vs {dgamma}"
                    );
                    assert!(r.gamma_dot != rate && r.gamma_dot != r.gamma_dot_start);
                }
            }
            for i in 0..sys.len() {
                let dx = x1[i] - sys.x()[i];
                let dy = y1[i] - sys.y()[i];
                let (dx, dy) = (dx - l * (dx / l).round(), dy - l * (dy / l).round());
                assert!(
                    dx.abs() < 1e-12 && dy.abs() < 1e-12,
                    "step {k}: particle {i} off the hand-made Heun step by ({dx}, {dy})"
                );
            }
        }
    }
}
