//! The ROS2 W-method (strain implicit) against Heun and against exact
//! relations: identical bits where its `W` is the identity (no contacts, or
//! rate control), the dilute limit exactly, second-order convergence to the
//! same trajectory, stability far beyond Heun's limit at the particle
//! modes' limit, and instability above that limit.

use shearjam_kernel::{Integrator, Params, Scalar};
use shearjam_tests::{
    distance, lattice_system, random_system, scalar_tests, verlet_list, with_state, Cells,
    VecSystem,
};

/// Relaxes a random start with Heun at half its own limit.
fn relaxed(n: usize, rho: f64, seed: u64, sigma: f64, steps: usize) -> VecSystem<f64> {
    let mut sys = random_system::<f64>(n, rho, 0.0, seed, Params::stress(sigma));
    let mut cells = verlet_list::<f64>(n);
    let mut dt = 0.0;
    for k in 0..steps {
        if k % 50 == 0 {
            dt = (0.5 * sys.stiffness(&mut cells, 100).unwrap().stable_dt()).min(0.1);
        }
        sys.step(&mut cells, dt).unwrap();
    }
    sys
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
        // sigma such that the strain stays below 0.5 over the run.
        let sys = lattice_system::<S>(8, 1.6, 0.05, 0.1, 3, Params::stress(S::from_f64(2e-4)));
        let (mut heun, mut ros2) = (sys.clone(), sys);
        let mut cells = Cells::new();
        let dt = S::from_f64(0.05);
        for _ in 0..200 {
            let a = heun.step_with(&mut cells, dt, Integrator::Heun).unwrap();
            let b = ros2.step_with(&mut cells, dt, Integrator::Ros2).unwrap();
            assert_eq!(a.contacts, 0, "gamma {}", heun.geometry().total_strain());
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
    // Every run covers exactly `time`.
    let fit = |h: f64| time / (time / h).round();
    let reference = run(Integrator::Heun, fit(limit / 128.0));
    // In the asymptotic range, dt c below about 1 (at dt c >> 1 ROS2 is
    // stable but its error there is not yet of order dt^2).
    let dt = limit;
    let errors: Vec<f64> = [dt, dt / 2.0]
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
            (3.0..5.5).contains(&ratio),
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

/// The growth of a perturbation (1e-9 on the strain and on every
/// coordinate, random signs) over `steps` steps of `dt`: every mode, the
/// particles' fastest included, starts with a share of it.
fn growth(sys: &VecSystem<f64>, method: Integrator, dt: f64, steps: usize) -> f64 {
    let mut a = sys.clone();
    let mut seed = 0x2545_F491_4F6C_DD1Du64;
    let mut sign = || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        if seed & 1 == 0 {
            1e-9
        } else {
            -1e-9
        }
    };
    let g = *sys.geometry();
    let x: Vec<f64> = sys.x().iter().map(|&v| g.wrap_x(v + sign())).collect();
    let y: Vec<f64> = sys.y().iter().map(|&v| g.wrap_y(v + sign())).collect();
    let mut b = with_state(sys, g.gamma() + 1e-9, x, y);
    b.set_strain(g.gamma() + 1e-9, g.remaps()).unwrap();
    let d0 = distance(&a, &b);
    let mut cells = verlet_list::<f64>(sys.len());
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

/// ROS2's stability limit is the particle modes' (`stiffness_for`), more
/// than 40 times Heun's at N = 2048. At the automatic dt's fraction of it
/// (0.5, `dt_safety`) a perturbation grows no more than the flow's own
/// sensitivity does over the same time (measured with Heun at half its
/// limit), while Heun at 4x its own limit blows up; at 2x the limit ROS2
/// blows up too.
#[test]
fn ros2_is_stable_up_to_the_particle_modes_limit() {
    let sys = relaxed(2048, 0.84, 2, 1e-3, 300);
    let mut list = verlet_list::<f64>(sys.len());
    let heun = sys
        .clone()
        .stiffness_for(&mut list, 300, Integrator::Heun)
        .unwrap();
    let ros2 = sys
        .clone()
        .stiffness_for(&mut list, 300, Integrator::Ros2)
        .unwrap();
    assert_eq!(ros2.integrator, Integrator::Ros2);
    assert!(
        ros2.stable_dt() > 40.0 * heun.stable_dt(),
        "ROS2 limit {} vs Heun's {} at N = 2048",
        ros2.stable_dt(),
        heun.stable_dt()
    );
    let steps = 20;
    let dt = 0.5 * ros2.stable_dt();
    let below = growth(&sys, Integrator::Ros2, dt, steps);
    let heun_dt = 0.5 * heun.stable_dt();
    let physical = growth(
        &sys,
        Integrator::Heun,
        heun_dt,
        (steps as f64 * dt / heun_dt) as usize,
    );
    eprintln!(
        "growth over {steps} steps: ROS2 at 0.5x its limit {below}, the flow's own {physical}"
    );
    assert!(
        below < 3.0 * physical.max(1.0),
        "ROS2 at 0.5x its limit: perturbation grew {below}x, the flow's own {physical}x"
    );
    let above = growth(&sys, Integrator::Ros2, 2.0 * ros2.stable_dt(), steps);
    assert!(
        above > 1e3,
        "ROS2 at 2x its limit: perturbation grew only {above}x"
    );
    let heun_there = growth(&sys, Integrator::Heun, 4.0 * heun.stable_dt(), steps);
    assert!(
        heun_there > 1e3,
        "Heun at 4x its limit: perturbation grew only {heun_there}x"
    );
}

/// With `dt c >> 1` the strain is slaved to the particles: its rate is what
/// keeps `dU/dgamma` at `A sigma - gamma_dot / D_gamma` while the particles
/// move. A W whose strain row held the strain's own stiffness alone would
/// let the strain lag, and keep it moving only through a residual
/// `D_gamma (A sigma - dU/dgamma)` about `0.7 c dt` times the rate it
/// applies (5 to 10 times here): a stress deficit felt by the particles, a
/// power balance off by `O(dt)`. With the coupling row the residual at a
/// step's start is the rate the step applies, as in the exact dynamics, and
/// the power balance closes.
#[test]
fn ros2_strain_tracks_the_particles_without_lag() {
    let mut sys = relaxed(256, 0.83, 5, 1e-3, 400);
    let mut list = verlet_list::<f64>(sys.len());
    let (dt, sigma, skip, steps) = (0.2, 1e-3, 1500, 1500);
    let p = *sys.params();
    let c = p.strain_mobility * sys.measure(&mut list).unwrap().d2u_dgamma2;
    assert!(c * dt > 5.0, "not the stiff regime: c dt = {}", c * dt);
    let (mut applied, mut residual, mut power_in, mut dissipated) = (0.0, 0.0, 0.0, 0.0);
    let mut u_start = 0.0;
    for k in 0..skip + steps {
        let area = sys.geometry().area();
        let r = sys.step_with(&mut list, dt, Integrator::Ros2).unwrap();
        if k < skip {
            continue;
        }
        if k == skip {
            u_start = r.energy;
        }
        applied += r.gamma_dot;
        residual += r.gamma_dot_start;
        power_in += area * sigma * r.gamma_dot * dt;
        dissipated += (p.mobility * r.sum_f2 + r.gamma_dot * r.gamma_dot / p.strain_mobility) * dt;
    }
    let u_end = sys.measure(&mut list).unwrap().energy;
    let ratio = residual / applied;
    let balance = (power_in - dissipated - (u_end - u_start)) / power_in;
    eprintln!(
        "c dt = {}, residual/applied = {ratio}, power balance {balance}",
        c * dt
    );
    assert!(
        (0.8..1.25).contains(&ratio),
        "mean residual rate / applied rate = {ratio} (1 without lag)"
    );
    assert!(balance.abs() < 1e-3, "power balance off by {balance}");
}
