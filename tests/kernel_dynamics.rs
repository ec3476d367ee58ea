//! Dynamics of the Heun step checked against exact relations: energy descent
//! at sigma = 0, second-order convergence, the power balance, and the
//! stiffness estimate against the instability it predicts.

use shearjam_kernel::{Params, Scalar};
use shearjam_tests::{distance, random_system, scalar_tests, verlet_list, Cells, VecSystem};

/// A stable time step for `sys` (half the Heun limit, at most 0.1).
fn safe_dt<S: Scalar>(sys: &mut VecSystem<S>) -> f64 {
    let st = sys.stiffness(&mut Cells::new(), 200).unwrap();
    (0.5 * st.stable_dt()).min(0.1)
}

/// Relaxes a random start a little so that overlaps are moderate.
fn relaxed<S: Scalar>(n: usize, rho: f64, seed: u64, sigma: f64, steps: usize) -> VecSystem<S> {
    let mut sys = random_system::<S>(n, rho, 0.0, seed, Params::stress(S::from_f64(sigma)));
    let mut cells = Cells::new();
    for _ in 0..steps {
        let dt = S::from_f64(safe_dt(&mut sys));
        sys.step(&mut cells, dt).unwrap();
    }
    sys
}

scalar_tests! {
    fn energy_never_rises_at_zero_stress<S>() {
        for seed in 0..4 {
            let mut sys = random_system::<S>(48, 0.86, 0.0, seed, Params::stress(S::zero()));
            let mut cells = Cells::new();
            let dt = S::from_f64(safe_dt(&mut sys));
            let mut last = f64::INFINITY;
            for step in 0..300 {
                let r = sys.step(&mut cells, dt).unwrap();
                let e = r.energy.to_f64();
                let slack = 8.0 * S::epsilon().to_f64() * e.abs().max(1e-3) * 48.0;
                assert!(e <= last + slack, "seed {seed} step {step}: energy rose from {last} to {e}");
                last = e;
            }
        }
    }

    fn heun_global_error_falls_as_dt_squared<S>() {
        // Integrate over a fixed time with dt, dt/2, dt/4 against dt/64, from
        // a configuration whose contacts do not change on the way. f32 rounds
        // positions at about 1e-6 here, so it needs larger steps to see the
        // dt^2 term above the rounding.
        let (total, steps, n): (f64, &[usize], usize) =
            if S::NAME == "f32" { (0.8, &[4, 8], 16) } else { (0.4, &[4, 8, 16], 32) };
        let run = |base: &VecSystem<S>, steps: usize| {
            let mut s = base.clone();
            let mut cells = Cells::new();
            let dt = S::from_f64(total / steps as f64);
            let c0 = s.measure(&mut cells).unwrap().contacts;
            let mut same = true;
            for _ in 0..steps {
                same &= s.step(&mut cells, dt).unwrap().contacts == c0;
            }
            (s, same)
        };
        let (base, reference) = (0..200)
            .map(|seed| relaxed::<S>(n, 0.88, seed, 1e-2, 40))
            .find_map(|b| match run(&b, 64 * steps[0]) {
                (r, true) => Some((b, r)),
                _ => None,
            })
            .expect("no configuration without contact changes");
        let run = |steps| run(&base, steps).0;
        let errors: Vec<f64> = steps.iter().map(|&k| distance(&run(k), &reference)).collect();
        for w in errors.windows(2) {
            let ratio = w[0] / w[1];
            assert!((3.0..5.5).contains(&ratio), "halving dt divided the error by {ratio} (errors {errors:?})");
        }
    }

    fn predictor_corrector_difference_scales_as_dt_squared<S>() {
        let base = relaxed::<S>(32, 0.88, 3, 1e-2, 40);
        let err = |dt: f64| {
            let mut s = base.clone();
            s.step(&mut Cells::new(), S::from_f64(dt)).unwrap().heun_error.to_f64()
        };
        let (a, b, c) = (err(0.02), err(0.01), err(0.005));
        for ratio in [a / b, b / c] {
            assert!((3.6..4.4).contains(&ratio), "indicator ratio {ratio} ({a}, {b}, {c})");
        }
    }
}

/// `A sigma <gamma-dot> = D <sum |F|^2> + <gamma-dot^2>/D_gamma + dU/T`
/// over a run (docs/model.md, section 5), in both float types.
fn power_balance<S: Scalar>(rel: f64) {
    let sigma = 1e-3;
    let mut sys = relaxed::<S>(64, 0.80, 7, sigma, 200);
    let mut cells = Cells::new();
    let dt = S::from_f64(0.5 * safe_dt(&mut sys));
    let area = sys.geometry().area().to_f64();
    let (mut work, mut diss_f, mut diss_g) = (0.0, 0.0, 0.0);
    let steps = 20000;
    let mut e_start = None;
    for _ in 0..steps {
        let r = sys.step(&mut cells, dt).unwrap();
        e_start.get_or_insert(r.energy.to_f64());
        let gd = r.gamma_dot_start.to_f64();
        work += area * sigma * gd;
        diss_f += r.sum_f2.to_f64();
        diss_g += gd * gd;
    }
    let e_end = sys.measure(&mut cells).unwrap().energy.to_f64();
    let t = steps as f64 * dt.to_f64();
    let n = steps as f64;
    let lhs = work / n;
    let rhs = diss_f / n + diss_g / n + (e_end - e_start.unwrap()) / t;
    assert!(
        ((lhs - rhs) / lhs).abs() < rel,
        "{}: power in {lhs}, dissipated {rhs} (rel {})",
        S::NAME,
        (lhs - rhs) / lhs
    );
}

#[test]
fn power_balance_f64() {
    power_balance::<f64>(5e-3);
}

#[test]
fn power_balance_f32() {
    power_balance::<f32>(2e-2);
}

/// The stiffness estimate predicts the linear instability of
/// docs/model.md, section 6: a small strain perturbation grows step after step at a dt a
/// little above the estimated limit `2 / lambda_max`, and does not a little
/// below it. Heun's amplification of a mode with rate lambda is
/// `1 - z + z^2/2` with `z = lambda dt`: 1.35 per step at 1.15x the limit.
#[test]
fn stiffness_limit_separates_stable_from_unstable() {
    let mut sys = relaxed::<f64>(256, 0.84, 1, 1e-3, 300);
    let st = sys.stiffness(&mut Cells::new(), 300).unwrap();
    assert!(
        st.strain_mode > 256.0 / 16.0,
        "strain mode {st:?} should be O(N)"
    );
    let limit = st.stable_dt();
    let growth = |dt: f64| {
        let mut a = sys.clone();
        let mut b = sys.clone();
        let g = b.geometry().gamma();
        b.set_strain(g + 1e-9, b.geometry().remaps()).unwrap();
        let d0 = distance(&a, &b);
        let mut cells = Cells::new();
        for _ in 0..30 {
            a.step(&mut cells, dt).unwrap();
            b.step(&mut cells, dt).unwrap();
        }
        distance(&a, &b) / d0
    };
    let (above, below) = (growth(1.15 * limit), growth(0.85 * limit));
    assert!(
        above > 100.0,
        "1.15x the limit: perturbation grew only {above}x"
    );
    assert!(below < 2.0, "0.85x the limit: perturbation grew {below}x");
}

/// A run with the Verlet list follows the cell-list run: the same pairs, summed
/// in another order, so equal up to rounding (f64), over 300 sheared steps.
#[test]
fn verlet_list_run_follows_cell_list_run() {
    let base = relaxed::<f64>(200, 0.84, 21, 1e-3, 50);
    let dt = 0.5 * safe_dt(&mut base.clone());
    let (mut a, mut b) = (base.clone(), base);
    let mut cells = Cells::new();
    let mut list = verlet_list::<f64>(200);
    for _ in 0..300 {
        let ra = a.step(&mut cells, dt).unwrap();
        let rb = b.step(&mut list, dt).unwrap();
        assert_eq!(ra.contacts, rb.contacts);
    }
    let d = distance(&a, &b);
    assert!(d < 1e-9, "trajectories parted by {d}");
    assert!(
        list.builds() > 1 && list.builds() < 300,
        "{} builds",
        list.builds()
    );
}
