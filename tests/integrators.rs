//! The ROS2 W-method (strain implicit) against Heun and against exact
//! relations: identical bits where its `W` is the identity (no contacts, or
//! rate control), the dilute limit exactly, second-order convergence to the
//! same trajectory, stability far beyond Heun's limit at the particle
//! modes' limit, and instability above that limit.

use shearjam_kernel::{Ensemble, Integrator, Params, Scalar};
use shearjam_tests::{lattice_system, random_system, scalar_tests, Cells, VecSystem};

/// Relaxes a random start with Heun at half its own limit.
fn relaxed(n: usize, rho: f64, seed: u64, sigma: f64, steps: usize) -> VecSystem<f64> {
    let mut sys = random_system::<f64>(n, rho, 0.0, seed, Params::stress(sigma));
    let mut cells = Cells::new();
    for _ in 0..steps {
        let dt = (0.5 * sys.stiffness(&mut cells, 100).unwrap().stable_dt()).min(0.1);
        sys.step(&mut cells, dt).unwrap();
    }
    sys
}

/// Largest coordinate or strain difference between two systems.
fn distance<S: Scalar>(a: &VecSystem<S>, b: &VecSystem<S>) -> f64 {
    let g = a.geometry();
    let mut d = (g.total_strain() - b.geometry().total_strain()).abs();
    for i in 0..a.len() {
        let dy =
            shearjam_kernel::periodic_difference(a.y()[i] - b.y()[i], g.ly(), S::one() / g.ly());
        let dx =
            shearjam_kernel::periodic_difference(a.x()[i] - b.x()[i], g.lx(), S::one() / g.lx());
        d = d.max(dx.to_f64().abs()).max(dy.to_f64().abs());
    }
    d
}

/// The bits of a system's coordinates and strain.
fn bits<S: Scalar>(sys: &VecSystem<S>) -> Vec<u64> {
    sys.x()
        .iter()
        .chain(sys.y())
        .map(|v| v.to_f64().to_bits())
        .chain([sys.geometry().gamma().to_f64().to_bits()])
        .collect()
}

scalar_tests! {
    fn ros2_is_heun_bit_for_bit_without_contacts<S>() {
        // A lattice whose disks never touch: W = I, so ROS2 is Heun.
        let sys = lattice_system::<S>(8, 1.6, 0.05, 0.1, 3, Params::stress(S::from_f64(2e-3)));
        let (mut heun, mut ros2) = (sys.clone(), sys);
        let mut cells = Cells::new();
        let dt = S::from_f64(0.05);
        for _ in 0..200 {
            let a = heun.step_with(&mut cells, dt, Integrator::Heun).unwrap();
            let b = ros2.step_with(&mut cells, dt, Integrator::Ros2).unwrap();
            assert_eq!(a.contacts, 0);
            assert_eq!(a, b);
        }
        assert_eq!(bits(&heun), bits(&ros2));
    }

    fn ros2_keeps_the_dilute_limit_exactly<S>() {
        // No contacts: dgamma/dt = D_gamma Lx Ly sigma at every step.
        let sigma = 2e-3;
        let mut sys = lattice_system::<S>(8, 1.6, 0.05, 0.0, 5, Params::stress(S::from_f64(sigma)));
        let want = sys.params().strain_mobility * sys.geometry().area() * S::from_f64(sigma);
        let mut cells = Cells::new();
        for _ in 0..50 {
            let r = sys.step_with(&mut cells, S::from_f64(0.1), Integrator::Ros2).unwrap();
            assert_eq!(r.gamma_dot, want);
        }
    }

    fn ros2_is_heun_bit_for_bit_under_rate_control<S>() {
        // No strain mode: W = I even with contacts.
        let sys = random_system::<S>(64, 0.84, 0.05, 7, Params::rate(S::from_f64(1e-3)));
        let (mut heun, mut ros2) = (sys.clone(), sys);
        let mut cells = Cells::new();
        let dt = S::from_f64(0.01);
        for _ in 0..100 {
            let a = heun.step_with(&mut cells, dt, Integrator::Heun).unwrap();
            let b = ros2.step_with(&mut cells, dt, Integrator::Ros2).unwrap();
            assert!(a.contacts > 0);
            assert_eq!(a, b);
        }
        assert_eq!(bits(&heun), bits(&ros2));
    }
}

/// With contacts under stress control the strain is treated implicitly: the
/// step differs from Heun's, and both converge to the same trajectory at
/// second order (global error over a fixed time falls by about 4 per
/// halving of dt).
#[test]
fn ros2_converges_at_second_order_to_heuns_trajectory() {
    let base = relaxed(64, 0.84, 11, 1e-3, 200);
    let limit = base
        .clone()
        .stiffness(&mut Cells::new(), 200)
        .unwrap()
        .stable_dt();
    let time = 2.0;
    let run = |method: Integrator, dt: f64| {
        let mut s = base.clone();
        let mut cells = Cells::new();
        let steps = (time / dt).round() as usize;
        for _ in 0..steps {
            s.step_with(&mut cells, dt, method).unwrap();
        }
        s
    };
    let reference = run(Integrator::Heun, limit / 64.0);
    let dt = 4.0 * limit;
    let errors: Vec<f64> = [dt, dt / 2.0, dt / 4.0]
        .iter()
        .map(|&h| {
            distance(
                &run(Integrator::Ros2, time / (time / h).round()),
                &reference,
            )
        })
        .collect();
    assert!(
        errors[0] > 0.0,
        "ROS2 gave Heun's reference trajectory exactly"
    );
    for w in errors.windows(2) {
        let ratio = w[0] / w[1];
        assert!(
            (2.8..6.0).contains(&ratio),
            "errors {errors:?}: ratio {ratio} is not second order"
        );
    }
    // The first step with contacts is not Heun's.
    let mut a = base.clone();
    let mut b = base.clone();
    let mut cells = Cells::new();
    let ra = a.step_with(&mut cells, 0.01, Integrator::Heun).unwrap();
    let rb = b.step_with(&mut cells, 0.01, Integrator::Ros2).unwrap();
    assert!(ra.contacts > 0 && ra.gamma_dot != rb.gamma_dot);
}

/// The growth of a strain perturbation of 1e-9 over `steps` steps of `dt`.
fn growth(sys: &VecSystem<f64>, method: Integrator, dt: f64, steps: usize) -> f64 {
    let mut a = sys.clone();
    let mut b = sys.clone();
    let g = b.geometry().gamma();
    b.set_strain(g + 1e-9, b.geometry().remaps()).unwrap();
    let d0 = distance(&a, &b);
    let mut cells = Cells::new();
    for _ in 0..steps {
        let stepped = a
            .step_with(&mut cells, dt, method)
            .and_then(|_| b.step_with(&mut cells, dt, method));
        if stepped.is_err() {
            // The step refused to move anything by a quarter box: blown up.
            return f64::INFINITY;
        }
    }
    distance(&a, &b) / d0
}

/// ROS2's stability limit is the particle modes' (`stiffness_for`), far
/// above Heun's: a perturbation does not grow at 0.85x that limit, where
/// Heun (at many times its own limit) blows up, and does grow at 1.3x it.
#[test]
fn ros2_is_stable_up_to_the_particle_modes_limit() {
    let sys = relaxed(1024, 0.84, 2, 1e-3, 400);
    let heun = sys
        .clone()
        .stiffness_for(&mut Cells::new(), 300, Integrator::Heun)
        .unwrap();
    let ros2 = sys
        .clone()
        .stiffness_for(&mut Cells::new(), 300, Integrator::Ros2)
        .unwrap();
    assert_eq!(ros2.integrator, Integrator::Ros2);
    assert!(
        ros2.stable_dt() > 10.0 * heun.stable_dt(),
        "ROS2 limit {} vs Heun's {} at N = 1024",
        ros2.stable_dt(),
        heun.stable_dt()
    );
    assert!(matches!(sys.params().ensemble, Ensemble::Stress { .. }));
    let below = growth(&sys, Integrator::Ros2, 0.85 * ros2.stable_dt(), 60);
    assert!(
        below < 2.0,
        "ROS2 at 0.85x its limit: perturbation grew {below}x"
    );
    let above = growth(&sys, Integrator::Ros2, 1.3 * ros2.stable_dt(), 60);
    assert!(
        above > 100.0,
        "ROS2 at 1.3x its limit: perturbation grew only {above}x"
    );
    let heun_there = growth(&sys, Integrator::Heun, 4.0 * heun.stable_dt(), 60);
    assert!(
        heun_there > 100.0,
        "Heun at 4x its limit: perturbation grew only {heun_there}x"
    );
}
