//! The statistics' tests: blocking, the stationarity test, g(x) and xi, and
//! the wrap, each against series or packings whose answer is known.

use super::*;
use shearjam_kernel::periodic_difference;

/// Uniform in [0, 1) from the top 53 bits.
fn unif(rng: &mut Pcg64) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

fn gauss(rng: &mut Pcg64) -> f64 {
    // Box–Muller; 1 - u in (0, 1].
    let u: f64 = 1.0 - unif(rng);
    let v: f64 = unif(rng);
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// AR(1) x_t = a x_{t-1} + e_t, unit innovations, started in equilibrium.
fn ar1(a: f64, n: usize, seed: u64) -> Vec<f64> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut x = gauss(&mut rng) / (1.0 - a * a).sqrt();
    (0..n)
        .map(|_| {
            x = a * x + gauss(&mut rng);
            x
        })
        .collect()
}

#[test]
fn blocking_ar1_error_and_tau() {
    let a = 0.9;
    let n = 1usize << 17;
    let true_err = 1.0 / (1.0 - a) / (n as f64).sqrt();
    let true_tau = (1.0 + a) / (2.0 * (1.0 - a));
    let seeds = 8;
    let (mut sum_err, mut sum_tau) = (0.0, 0.0);
    for seed in 0..seeds {
        let e = blocking_error(&ar1(a, n, 100 + seed)).unwrap();
        println!(
            "AR(1) seed {seed}: error {:.5} (true {true_err:.5}), tau {:.2} (true {true_tau}), \
             level {} ({} blocks), converged {}",
            e.error, e.tau_int, e.level, e.n_blocks, e.converged
        );
        assert!(e.converged);
        assert!((e.error / true_err - 1.0).abs() < 0.3);
        sum_err += e.error;
        sum_tau += e.tau_int;
    }
    let mean_err = sum_err / seeds as f64;
    let mean_tau = sum_tau / seeds as f64;
    println!(
        "AR(1) mean over {seeds} seeds: error {mean_err:.5} vs {true_err:.5}, tau {mean_tau:.3} vs {true_tau}"
    );
    assert!((mean_err / true_err - 1.0).abs() < 0.15);
    assert!((mean_tau / true_tau - 1.0).abs() < 0.15);
}

#[test]
fn blocking_white_noise() {
    let n = 1usize << 16;
    let true_err = 1.0 / (n as f64).sqrt();
    for seed in 0..4 {
        let e = blocking_error(&ar1(0.0, n, 7 + seed)).unwrap();
        println!(
            "white seed {seed}: error {:.6} (true {true_err:.6}), tau {:.3}, level {}, converged {}",
            e.error, e.tau_int, e.level, e.converged
        );
        assert!(e.converged);
        assert!((e.error / true_err - 1.0).abs() < 0.10);
        assert!((e.mean).abs() < 5.0 * true_err);
    }
}

#[test]
fn blocking_streaming_matches_pyblock_levels() {
    // Level k must hold floor(n / 2^k) blocks whose means are those of the
    // consecutive 2^k-sample blocks from the start.
    let data = ar1(0.5, 1000, 3);
    let mut b = Blocking::new();
    for &x in &data {
        b.push(x);
    }
    assert_eq!(b.count(), 1000);
    for l in b.levels() {
        let bs = l.block_size as usize;
        assert_eq!(l.n_blocks as usize, 1000 / bs);
        let means: Vec<f64> = data
            .chunks_exact(bs)
            .map(|c| c.iter().sum::<f64>() / bs as f64)
            .collect();
        let m = means.iter().sum::<f64>() / means.len() as f64;
        let var = means.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (means.len() - 1) as f64;
        let se = (var / means.len() as f64).sqrt();
        assert!((l.error - se).abs() < 1e-12 * se, "level {}", l.level);
    }
    let mean = data.iter().sum::<f64>() / 1000.0;
    assert!((b.mean().unwrap() - mean).abs() < 1e-14);
}

#[test]
fn blocking_too_short_not_converged() {
    let e = blocking_error(&ar1(0.99, 2000, 11)).unwrap();
    println!("AR(1) a=0.99 n=2000: {e:?}");
    assert!(!e.converged);
    let e = blocking_error(&[1.0, 2.0, 4.0, 3.0, 5.0]).unwrap();
    assert!(!e.converged);
    assert!(blocking_error(&[1.0]).is_none());
    assert!(Blocking::new().mean().is_none());
    let c = blocking_error(&[2.5; 64]).unwrap();
    assert_eq!(c.error, 0.0);
    assert_eq!(c.mean, 2.5);
    assert!(c.converged);
}

#[test]
fn blocking_serde_roundtrip_bit_exact() {
    let data = ar1(0.9, 50_000, 5);
    let mut straight = Blocking::new();
    for &x in &data {
        straight.push(x);
    }
    let mut first = Blocking::new();
    for &x in &data[..12_345] {
        first.push(x);
    }
    let json = serde_json::to_string(&first).unwrap();
    let mut resumed: Blocking = serde_json::from_str(&json).unwrap();
    assert_eq!(resumed, first);
    for &x in &data[12_345..] {
        resumed.push(x);
    }
    assert_eq!(resumed, straight);
    let (a, b) = (resumed.error().unwrap(), straight.error().unwrap());
    assert_eq!(a.error.to_bits(), b.error.to_bits());
    assert_eq!(a.mean.to_bits(), b.mean.to_bits());
    assert_eq!(a, b);
}

/// The drift test is calibrated: over 400 stationary AR(1) series with
/// a long correlation (tau_int = 100 samples, batches of 10 tau) it
/// passes at least 95% of the time (0.5% expected, bound for 400 draws
/// at 95%: 20 failures), at least 93% with batches of only 2.5 tau, and
/// 98% of white-noise series pass.
#[test]
fn stationarity_passes_stationary_series_95_percent_of_the_time() {
    for (a, n, min_pass, label) in [
        (0.0, 1usize << 12, 0.98, "white noise"),
        (0.99, 1 << 14, 0.95, "AR(1), tau_int 100, batches of 10 tau"),
        (
            0.99,
            1 << 12,
            0.93,
            "AR(1), tau_int 100, batches of 2.5 tau",
        ),
    ] {
        let runs = 400;
        let mut pass = 0;
        let mut conv = 0;
        for seed in 0..runs {
            let s = stationarity(&ar1(a, n, 50_000 + seed));
            pass += usize::from(s.stationary);
            conv += usize::from(s.converged);
        }
        let rate = pass as f64 / runs as f64;
        println!("{label}: {pass}/{runs} stationary, {conv} converged");
        assert!(rate >= min_pass, "{label}: {pass}/{runs} pass");
    }
}

/// A drift fails the test every time: half the series' spread with a
/// short correlation (tau_int 10, 65536 samples), three spreads rising
/// or falling with a long one (tau_int 100, 16384 samples: a batch mean
/// is uncertain by half a spread there).
#[test]
fn stationarity_fails_drifting_series() {
    for (a, n, rise) in [(0.9, 1usize << 16, 1.0), (0.99, 1 << 14, -25.0)] {
        for seed in 0..50 {
            let mut s = ar1(a, n, 2000 + seed);
            for (t, v) in s.iter_mut().enumerate() {
                *v += rise * t as f64 / n as f64;
            }
            let r = stationarity(&s);
            assert!(
                !r.stationary,
                "a = {a}, rise {rise}, seed {seed}: drift {:.2}",
                r.drift_sigma
            );
            assert!(r.drift_sigma.signum() == rise.signum());
            assert!((r.drift / rise - 1.0).abs() < 0.6, "{} vs {rise}", r.drift);
        }
    }
    let short = stationarity(&[1.0; 5]);
    assert!(!short.stationary && short.drift_sigma.is_nan());
    assert!(stationarity(&[1.0; 40]).stationary);
}

/// The blocking error's `converged` is calibrated: on long AR(1) series
/// (n = 3300 tau_int) it is converged at least 95% of the time and then
/// within 25% of the true error and covering the true mean within two
/// error bars about 95% of the time; on series of 40 tau_int it is not
/// converged (the error is a lower bound) at least 95% of the time.
#[test]
fn blocking_convergence_is_calibrated() {
    let a = 0.9;
    let n = 1usize << 16;
    let true_err = 1.0 / (1.0 - a) / (n as f64).sqrt();
    let runs: u64 = 200;
    let (mut conv, mut close, mut cover) = (0u64, 0u64, 0u64);
    for seed in 0..runs {
        let e = blocking_error(&ar1(a, n, 70_000 + seed)).unwrap();
        if e.converged {
            conv += 1;
            close += u64::from((e.error / true_err - 1.0).abs() < 0.25);
            cover += u64::from(e.mean.abs() < 2.0 * e.error);
        }
    }
    println!("long: {conv}/{runs} converged, {close} within 25%, {cover} cover");
    assert!(conv * 100 >= 95 * runs);
    assert!(close * 100 >= 95 * conv);
    assert!(cover * 100 >= 90 * conv);
    let mut not = 0u64;
    for seed in 0..runs {
        let e = blocking_error(&ar1(0.99, 1 << 12, 80_000 + seed)).unwrap();
        not += u64::from(!e.converged);
    }
    println!("short: {not}/{runs} not converged");
    assert!(not * 100 >= 95 * runs);
}

/// Stopping a series at the first converged test (what a run under
/// `max_strain` does: a test every 256 samples past a minimum) does not
/// shrink its error bar: over 300 AR(1) series with tau_int = 49.5,
/// started at 2000 samples (40 tau_int, never converged there), the
/// error bar at the stop is on average within 15% of the true standard
/// error of a series of that length, and covers the true mean within
/// two error bars at least 85% of the time. Measured: the stop comes
/// after 229 tau_int on average, the error bar is 0.90 of the true one
/// and covers 89% (an exact Gaussian error: 95%). Series of a fixed
/// 228 tau_int whose test passes (87 of 300) do worse: 0.78 and 83%;
/// at 331 and 662 tau_int, 0.96 and 0.98, covering 94%.
#[test]
fn stopping_at_the_first_converged_test_keeps_the_error_honest() {
    let a: f64 = 0.98;
    let tau = 0.5 * (1.0 + a) / (1.0 - a);
    let runs = 300u64;
    let (mut ratio, mut cover, mut stopped, mut lengths) = (0.0, 0u64, 0u64, 0.0);
    for seed in 0..runs {
        let series = ar1(a, 1 << 18, 90_000 + seed);
        let mut b = Blocking::new();
        for (i, &x) in series.iter().enumerate() {
            b.push(x);
            let n = i + 1;
            if n >= 2000 && n % 256 == 0 {
                let e = b.error().unwrap();
                if e.converged {
                    // The exact standard error of the mean of n samples
                    // of AR(1), unit innovations.
                    let var = 1.0 / (1.0 - a * a);
                    let sum_rho: f64 = (1..n)
                        .map(|k| 2.0 * (1.0 - k as f64 / n as f64) * a.powi(k as i32))
                        .sum();
                    let true_err = (var * (1.0 + sum_rho) / n as f64).sqrt();
                    ratio += e.error / true_err;
                    cover += u64::from(e.mean.abs() < 2.0 * e.error);
                    stopped += 1;
                    lengths += n as f64 / tau;
                    break;
                }
            }
        }
    }
    let ratio = ratio / stopped as f64;
    println!(
        "first converged test: {stopped}/{runs} stopped, after {:.0} tau_int on average; \
         error / true error {ratio:.3}, {cover} cover",
        lengths / stopped as f64
    );
    assert_eq!(stopped, runs);
    assert!((ratio - 1.0).abs() < 0.15);
    assert!(cover * 100 >= 85 * stopped);
}

// ---- g(x) ----

/// O(N^2) reference: every pair once, i < j.
fn brute(gx: &Gx, ly: f64, gamma: f64, x: &[f64], y: &[f64], vy: &[f64]) -> (Vec<f64>, Vec<u64>) {
    let nb = gx.n_bins();
    let mut s = vec![0.0; nb];
    let mut c = vec![0u64; nb];
    let lx = gx.lx();
    let h = gx.bin_width();
    for i in 0..x.len() {
        for j in i + 1..x.len() {
            let dy = periodic_difference(y[j] - y[i], ly, 1.0 / ly);
            if dy.abs() < gx.slab() / 2.0 {
                let dx = periodic_difference(x[j] - x[i] + gamma * dy, lx, 1.0 / lx);
                assert!(dx >= -lx / 2.0 && dx < lx / 2.0);
                let b = ((dx.abs() / h) as usize).min(nb - 1);
                s[b] += vy[i] * vy[j];
                c[b] += 1;
            }
        }
    }
    (s, c)
}

fn random_config(rng: &mut Pcg64, n: usize, lx: f64, ly: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let mut x = Vec::new();
    let mut y = Vec::new();
    let mut v = Vec::new();
    for k in 0..n {
        x.push(unif(rng) * lx);
        // A third of the particles hug y = 0 or y = ly.
        let yy = match k % 6 {
            0 => unif(rng) * 0.3,
            1 => ly - unif(rng) * 0.3,
            _ => unif(rng) * ly,
        };
        y.push(yy.min(ly * (1.0 - f64::EPSILON)));
        v.push(gauss(rng));
    }
    (x, y, v)
}

#[test]
fn gx_matches_brute_force() {
    let mut rng = Pcg64::seed_from_u64(42);
    let cases = [
        (12.0, 10.0, 0.8, 25),
        (9.0, 9.0, 1.0, 10),
        (10.0, 7.0, 3.0, 16),
        (8.0, 11.0, 0.35, 40),
    ];
    for &(lx, ly, slab, nb) in &cases {
        for trial in 0..6 {
            let gamma = if trial < 5 {
                unif(&mut rng) - 0.5
            } else {
                1.7 * (unif(&mut rng) - 0.5) * 2.0
            };
            let (x, y, v) = random_config(&mut rng, 400, lx, ly);
            let mut gx = Gx::new(lx, nb, slab);
            gx.add_sample(lx, ly, gamma, &x, &y, &v);
            let (s, c) = brute(&gx, ly, gamma, &x, &y, &v);
            let blk = &gx.blocks[0];
            assert_eq!(
                blk.pair_count, c,
                "counts, case {lx} {ly} {slab} gamma {gamma}"
            );
            let scale: f64 = v.iter().map(|a| a * a).sum();
            for (got, want) in blk.pair_sum.iter().zip(&s) {
                assert!((got - want).abs() <= 1e-12 * scale);
            }
            assert!(c.iter().sum::<u64>() > 0);
            assert_eq!(blk.self_count, 400);
        }
    }
}

/// Random particles, v_y = f(lab x), several samples at random strains.
fn synthetic(f: impl Fn(f64) -> f64, n_samples: usize, seed: u64) -> Gx {
    let (lx, ly, n) = (40.0, 40.0, 4000);
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut gx = Gx::new(lx, 40, 0.5);
    for _ in 0..n_samples {
        let gamma = unif(&mut rng) - 0.5;
        let x: Vec<f64> = (0..n).map(|_| unif(&mut rng) * lx).collect();
        let y: Vec<f64> = (0..n).map(|_| unif(&mut rng) * ly).collect();
        let v: Vec<f64> = x
            .iter()
            .zip(&y)
            .map(|(&xi, &yi)| f(xi + gamma * yi))
            .collect();
        gx.add_sample(lx, ly, gamma, &x, &y, &v);
    }
    gx
}

/// g(x) with its strips shared among threads gives the same bits as on
/// one thread (fixed groups of strips, their sums added in order): 40
/// strips, five groups, three threads.
#[test]
fn gx_on_threads_is_gx_on_one() {
    let mut rng = Pcg64::seed_from_u64(7);
    let (lx, ly) = (30.0, 40.0);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(3)
        .build()
        .unwrap();
    let (mut one, mut many) = (Gx::new(lx, 60, 1.0), Gx::new(lx, 60, 1.0));
    for _ in 0..5 {
        let (x, y, v) = random_config(&mut rng, 2000, lx, ly);
        let gamma = unif(&mut rng) - 0.5;
        one.add_sample(lx, ly, gamma, &x, &y, &v);
        many.add_sample_on(Some(&pool), lx, ly, gamma, &x, &y, &v);
    }
    assert!(one.total().pair_count.iter().sum::<u64>() > 0);
    assert!(one == many);
}

#[test]
fn gx_cosine_field() {
    let lx = 40.0;
    let lambda = lx / 2.0;
    let k = std::f64::consts::TAU / lambda;
    let gx = synthetic(|x| (k * x).cos(), 40, 9);
    let res = gx.result();
    let mut worst: f64 = 0.0;
    for p in &res {
        worst = worst.max((p.g - (k * p.x).cos()).abs());
        assert!(p.err.is_finite());
    }
    let (xi, err) = gx.xi().unwrap();
    println!(
        "cosine field: max |g - cos| = {worst:.4}, xi = {xi:.4} +- {err:.4} (expected {}), bin {}",
        lambda / 2.0,
        gx.bin_width()
    );
    assert!(worst < 0.05);
    assert!((xi - lambda / 2.0).abs() < gx.bin_width());
    assert!(err < gx.bin_width());
    assert_eq!(gx.samples(), 40);
    assert_eq!(gx.blocks.len(), 40);
}

#[test]
fn gx_jackknife_error_is_honest() {
    // Independent Gaussian velocities on uniform random particles: g(x) = 0
    // in every bin, the bins are uncorrelated, and g_b / err_b must be
    // close to standard normal; the error must also match the exact
    // 1 / sqrt(pairs) (unit variance of v_i v_j, g(0) ~ 1).
    let (lx, ly, n) = (20.0, 20.0, 600);
    let (mut zz, mut th, mut count) = (0.0, 0.0, 0.0);
    for seed in 0..4 {
        let mut rng = Pcg64::seed_from_u64(500 + seed);
        let mut gx = Gx::new(lx, 40, 1.0);
        for _ in 0..200 {
            let gamma = unif(&mut rng) - 0.5;
            let x: Vec<f64> = (0..n).map(|_| unif(&mut rng) * lx).collect();
            let y: Vec<f64> = (0..n).map(|_| unif(&mut rng) * ly).collect();
            let v: Vec<f64> = (0..n).map(|_| gauss(&mut rng)).collect();
            gx.add_sample(lx, ly, gamma, &x, &y, &v);
        }
        assert_eq!((gx.blocks.len(), gx.block_len), (50, 4));
        for p in gx.result() {
            zz += (p.g / p.err).powi(2);
            th += p.err * (p.pairs as f64).sqrt();
            count += 1.0;
        }
    }
    let rms_z = (zz / count).sqrt();
    let ratio = th / count;
    println!("white velocities: rms(g/err) = {rms_z:.3}, err*sqrt(pairs) = {ratio:.3}");
    assert!((rms_z - 1.0).abs() < 0.2);
    assert!((ratio - 1.0).abs() < 0.1);
}

/// g(x) of one run of a noisy cosine field: random phase per sample,
/// `v = cos(k (x + gamma y) + phi) + noise * e`, so that g(x)/g(0) =
/// `cos(k x) / (1 + 2 noise^2)` with its minimum at `lambda / 2`, broad
/// against the bins' noise (as in a sheared packing's 64 samples).
fn noisy_cosine(seed: u64, noise: f64) -> Gx {
    let (lx, ly, n) = (20.0, 20.0, 800);
    let k = std::f64::consts::TAU / (lx / 2.0);
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut gx = Gx::new(lx, 40, 0.5);
    for _ in 0..64 {
        let gamma = unif(&mut rng) - 0.5;
        let phi = std::f64::consts::TAU * unif(&mut rng);
        let x: Vec<f64> = (0..n).map(|_| unif(&mut rng) * lx).collect();
        let y: Vec<f64> = (0..n).map(|_| unif(&mut rng) * ly).collect();
        let v: Vec<f64> = x
            .iter()
            .zip(&y)
            .map(|(&xi, &yi)| (k * (xi + gamma * yi) + phi).cos() + noise * gauss(&mut rng))
            .collect();
        gx.add_sample(lx, ly, gamma, &x, &y, &v);
    }
    gx
}

/// xi's error bar is the scatter of xi between independent runs: over
/// 60 runs of a field whose minimum is broad against the noise (the
/// lowest bin moves from run to run), the rms error bar is within 30% of
/// the standard deviation of xi, and 85% of the runs lie within two of
/// their own error bars of the mean. The delete-one jackknife this
/// replaced fails it: a few of its error bars are several times the
/// scatter and others nothing (rms 2.5 times the scatter, 10 of 60 below
/// a tenth of it, 40 of 60 within two error bars).
#[test]
fn xi_error_is_the_scatter_between_runs() {
    let runs: Vec<(f64, f64)> = (0..60)
        .map(|seed| noisy_cosine(9_000 + seed, 2.5).xi().unwrap())
        .collect();
    let r = runs.len() as f64;
    let mean = runs.iter().map(|p| p.0).sum::<f64>() / r;
    let scatter = (runs.iter().map(|p| (p.0 - mean).powi(2)).sum::<f64>() / (r - 1.0)).sqrt();
    let rms_err = (runs.iter().map(|p| p.1 * p.1).sum::<f64>() / r).sqrt();
    let within = runs
        .iter()
        .filter(|p| (p.0 - mean).abs() < 2.0 * p.1)
        .count();
    let tiny = runs.iter().filter(|p| p.1 < 0.1 * scatter).count();
    println!(
        "noisy cosine: xi = {mean:.3} (lambda/2 = 5), scatter {scatter:.3}, rms error \
         {rms_err:.3}, {within}/60 within two error bars, {tiny} below a tenth of the scatter"
    );
    // The minimum really moves between bins (else the test is easy).
    assert!(scatter > 0.25, "bin width 0.25");
    assert!((mean - 5.0).abs() < 0.5);
    assert!((rms_err / scatter - 1.0).abs() < 0.3);
    assert!(within * 100 >= 85 * runs.len());
    assert!(tiny <= 1);
}

#[test]
fn gx_monotone_has_no_xi() {
    let lx = 40.0;
    // Square wave of period lx: g(x)/g(0) = 1 - 4x/lx, strictly decreasing.
    let gx = synthetic(|x| (std::f64::consts::TAU * x / lx).cos().signum(), 8, 3);
    let res = gx.result();
    for p in &res {
        assert!((p.g - (1.0 - 4.0 * p.x / lx)).abs() < 0.06, "{p:?}");
    }
    assert!(gx.xi().is_none());
    let flat = synthetic(|_| 1.0, 2, 4);
    assert!(flat.xi().is_none());
    assert!(Gx::new(10.0, 5, 1.0).xi().is_none());
    assert!(Gx::new(10.0, 5, 1.0).result().is_empty());
}

#[test]
fn gx_block_merging_and_serde_roundtrip() {
    let (lx, ly, n) = (10.0, 10.0, 200);
    let mut rng = Pcg64::seed_from_u64(77);
    let mut configs = Vec::new();
    for _ in 0..150 {
        let gamma = unif(&mut rng) - 0.5;
        let (x, y, v) = random_config(&mut rng, n, lx, ly);
        configs.push((gamma, x, y, v));
    }
    let mut straight = Gx::new(lx, 20, 1.0);
    for (g, x, y, v) in &configs {
        straight.add_sample(lx, ly, *g, x, y, v);
    }
    // 150 samples: 37 blocks of 4 and 2 samples pending.
    assert_eq!(straight.block_len, 4);
    assert_eq!(straight.blocks.len(), 37);
    assert_eq!(straight.current.samples, 2);
    assert_eq!(straight.samples(), 150);

    let mut first = Gx::new(lx, 20, 1.0);
    for (g, x, y, v) in &configs[..67] {
        first.add_sample(lx, ly, *g, x, y, v);
    }
    let json = serde_json::to_string(&first).unwrap();
    let mut resumed: Gx = serde_json::from_str(&json).unwrap();
    assert_eq!(resumed, first);
    for (g, x, y, v) in &configs[67..] {
        resumed.add_sample(lx, ly, *g, x, y, v);
    }
    assert_eq!(resumed, straight);
    let (a, b) = (resumed.result(), straight.result());
    for (p, q) in a.iter().zip(&b) {
        assert_eq!(p.g.to_bits(), q.g.to_bits());
        assert_eq!(p.err.to_bits(), q.err.to_bits());
    }
    assert_eq!(
        resumed.xi().map(|(x, e)| (x.to_bits(), e.to_bits())),
        straight.xi().map(|(x, e)| (x.to_bits(), e.to_bits()))
    );
}

#[test]
fn parabola_vertex() {
    // Samples of (x - 2.3)^2 at bin centres 0.5, 1.5, ...: vertex exact.
    let h = 1.0;
    let g: Vec<Option<f64>> = (0..6)
        .map(|b| Some((b as f64 + 0.5 - 2.3).powi(2)))
        .collect();
    let (p, interior) = min_position(&g, h).unwrap();
    assert!(interior);
    assert!((p - 2.3).abs() < 1e-12);
    let g = vec![None, Some(-1.0), Some(0.0), Some(1.0)];
    assert_eq!(min_position(&g, h), Some((1.5, false)));
}

/// g(x) takes the kernel's periodic difference, in `[-l/2, l/2)`: a pair
/// exactly half a box apart is at `-l/2` (its own old wrap said `+l/2`). Its
/// loop uses the branch-free form, which gives the same bits.
#[test]
fn gx_differences_are_the_kernel_s() {
    for d in [
        |v: f64| periodic_difference(v, 10.0, 0.1),
        |v: f64| periodic_difference_f64(v, 10.0, 0.1),
    ] {
        assert_eq!(d(5.0), -5.0);
        assert_eq!(d(-5.0), -5.0);
        assert_eq!(d(4.0), 4.0);
        assert!((d(14.0) - 4.0).abs() < 1e-12);
        assert!((d(-16.0) - 4.0).abs() < 1e-12);
        assert_eq!(d(0.0), 0.0);
    }
    assert_eq!(periodic_difference_f64(1e300, 10.0, 0.1), 1e300);
    let mut rng = Pcg64::seed_from_u64(3);
    let l = 26.617737379604325;
    for _ in 0..100_000 {
        let v = (rng.next_u64() as f64 / u64::MAX as f64 - 0.5) * 4.0 * l;
        assert_eq!(
            periodic_difference_f64(v, l, 1.0 / l).to_bits(),
            periodic_difference(v, l, 1.0 / l).to_bits(),
            "{v}"
        );
    }
}
