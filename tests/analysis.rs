//! The scaling-collapse fit (`shearjam analyze collapse`): recovery of known
//! exponents from synthetic data made from a known scaling function with
//! noise (`shearjam::collapse::synthetic`: two branches, f_- -> const and
//! f_+ -> 0 at small z, both ~ z^(beta/Delta) at large z, 3% Gaussian noise on
//! inv_eta, 5% on xi), the calibration of its error bars, and the command end
//! to end with its exclusions and its refusals.

use serde_json::Value;
use shearjam::collapse::synthetic::{self, Truth};
use shearjam::collapse::{analyze_collapse, FitOptions};
use shearjam::table::{CollapseFit, Estimate, Point};
use shearjam_tests::cli;
use std::path::Path;
use std::process::Output;

fn run(args: &[&str]) -> Output {
    cli!().args(args).output().expect("the binary runs")
}

/// `|fit - truth|` within `k` of the fit's own errors and below `abs`.
fn check(name: &str, seed: u64, e: &Estimate, truth: f64, k: f64, abs: f64) {
    let off = (e.value - truth).abs();
    assert!(
        e.err.is_finite() && e.err > 0.0,
        "seed {seed}: {name} has no error bar: {e:?}"
    );
    assert!(
        off <= k * e.err,
        "seed {seed}: {name} = {} ± {} is {:.1} error bars from {truth}",
        e.value,
        e.err,
        off / e.err
    );
    assert!(
        off < abs,
        "seed {seed}: {name} = {} ± {} is more than {abs} from {truth}",
        e.value,
        e.err
    );
}

/// Fits synthetic data from `truth` for each seed and checks every parameter
/// within `k` error bars.
fn recover(truth: &Truth, seeds: &[u64], k: f64) {
    for &seed in seeds {
        let points = synthetic::points(truth, seed);
        let opts = FitOptions {
            seed: 100 + seed,
            ..FitOptions::default()
        };
        let a = analyze_collapse(&points, &opts).expect("the fit runs");
        assert!(!a.undetermined, "seed {seed}: {:?}", a.notes);
        let f: &CollapseFit = &a.fit;
        let nu = f.nu.expect("nu is fitted");
        eprintln!(
            "seed {seed}: rho_c {:.5} ± {:.5}, beta {:.4} ± {:.4}, Delta {:.4} ± {:.4}, nu {:.4} ± {:.4}, S {:.3}, used {} of {}, {:.2} s",
            f.rho_c.value,
            f.rho_c.err,
            f.beta.value,
            f.beta.err,
            f.delta.value,
            f.delta.err,
            nu.value,
            nu.err,
            f.quality,
            f.used.len(),
            points.len(),
            a.elapsed.as_secs_f64()
        );
        check("rho_c", seed, &f.rho_c, truth.rho_c, k, 0.005);
        check("beta", seed, &f.beta, truth.beta, k, 0.1);
        check("Delta", seed, &f.delta, truth.delta, k, 0.1);
        check("nu", seed, &nu, truth.nu, k, 0.1);
        assert!(f.quality > 0.3 && f.quality < 2.0, "S = {}", f.quality);
        assert_eq!(f.n_bootstrap, 100);
        assert_eq!(f.used.len() + f.excluded.len(), points.len());
    }
}

/// The paper's exponents, seeds 1 to 4 (the first four tried), every
/// parameter within 2 of its error bars. (With calibrated errors a single
/// parameter lands beyond 2 error bars in 4.6% of data sets, so some seed
/// would fail this somewhere: `error_bars_are_calibrated` is the statistical
/// check; the other recoveries below use 3 error bars for that reason.)
#[test]
fn recovers_the_papers_exponents_from_synthetic_data() {
    recover(&Truth::default(), &[1, 2, 3, 4], 2.0);
}

/// Not the paper's values, and not the fit's starting values.
fn other_truth() -> Truth {
    Truth {
        rho_c: 0.837,
        beta: 2.0,
        delta: 1.0,
        nu: 0.8,
        ..Truth::default()
    }
}

/// The size of a small sweep: 8 densities x 5 stresses, 1e-5 ... 1e-2.
fn forty_points() -> Truth {
    Truth {
        rhos: vec![0.80, 0.815, 0.828, 0.835, 0.848, 0.856, 0.866, 0.88],
        sigmas: (0..5).map(|k| 1e-5 * 10f64.powf(0.75 * k as f64)).collect(),
        ..Truth::default()
    }
}

#[test]
fn recovers_other_exponents_too() {
    recover(&other_truth(), &[5, 6], 3.0);
}

#[test]
fn recovers_from_forty_points() {
    recover(&forty_points(), &[7, 8], 3.0);
}

/// The error bars are calibrated: over 40 synthetic data sets for each of
/// the three truths above (120 fits with 50 bootstrap replicates each, about
/// 13 s under `cargo test` on a 2-core machine, so it runs in CI), the pulls
/// `(fit - truth)/err` of each of rho_c, beta, Delta and nu have a mean within
/// 0.7 of zero and a root mean square between 0.55 and 1.5.
///
/// What the thresholds give: if the errors were exactly right, a pull would
/// be Student-t distributed with 49 degrees of freedom (a Gaussian divided by
/// an error estimated from 50 replicates). For 40 such pulls a simulation of
/// 4 million draws gives a probability of 8.7e-5 that one parameter of one
/// truth fails either check, so at most about 1e-3 that any of the 12 does:
/// the false-failure rate. Errors wrong by a factor of two fail one
/// parameter's check with probability 0.99 (too small) or 0.77 (too large),
/// and a bias of one error bar with probability 0.97. The seeds are fixed,
/// so the test is deterministic; those rates are what a new draw (new seeds,
/// or a change in the fit's arithmetic) risks.
#[test]
fn error_bars_are_calibrated() {
    for (name, truth) in [
        ("paper", Truth::default()),
        ("other", other_truth()),
        ("forty points", forty_points()),
    ] {
        let n = 40;
        let mut pulls = vec![Vec::new(); 4];
        for seed in 0..n {
            let points = synthetic::points(&truth, 1000 + seed);
            let opts = FitOptions {
                seed: 7 + seed,
                bootstrap: 50,
                ..FitOptions::default()
            };
            let f = analyze_collapse(&points, &opts).unwrap().fit;
            let est = [
                (f.rho_c, truth.rho_c),
                (f.beta, truth.beta),
                (f.delta, truth.delta),
                (f.nu.unwrap(), truth.nu),
            ];
            for (k, (e, t)) in est.iter().enumerate() {
                pulls[k].push((e.value - t) / e.err);
            }
        }
        for (k, p) in ["rho_c", "beta", "Delta", "nu"].iter().enumerate() {
            let mean = pulls[k].iter().sum::<f64>() / n as f64;
            let rms = (pulls[k].iter().map(|x| x * x).sum::<f64>() / n as f64).sqrt();
            let out = pulls[k].iter().filter(|x| x.abs() > 2.0).count();
            eprintln!(
                "{name}, {p}: mean pull {mean:.2}, rms pull {rms:.2}, beyond 2: {out} of {n}"
            );
            assert!(mean.abs() < 0.7, "{name}, {p}: mean pull {mean}");
            assert!(rms > 0.55 && rms < 1.5, "{name}, {p}: rms pull {rms}");
        }
    }
}

/// A synthetic table with the kinds of rows a sweep produces that the fit
/// must leave out: jammed, not stationary, dilute, and a smaller N at the
/// same (rho, sigma).
fn table_with_bad_rows(dir: &Path) -> (std::path::PathBuf, Vec<Point>) {
    let mut points = synthetic::points(&Truth::default(), 11);
    for p in &mut points {
        p.area = Some(1024.0 / 0.84); // about N = 1024 at rho = 0.84
    }
    let extra = |i: usize, f: &dyn Fn(&mut Point)| {
        let mut p = points[0].clone();
        p.index = i;
        f(&mut p);
        p
    };
    let n0 = points.len();
    let rows = vec![
        extra(n0, &|p| {
            p.rho = 0.86;
            p.sigma = 1e-5;
            p.jammed = true;
            p.inv_eta = Some(0.0);
        }),
        extra(n0 + 1, &|p| {
            p.rho = 0.83;
            p.stationary = Some(false);
        }),
        extra(n0 + 2, &|p| {
            p.rho = 0.70;
            p.sigma = 1e-2;
            p.inv_eta = Some(1000.0);
        }),
        extra(n0 + 3, &|p| {
            p.n = 256;
            p.inv_eta = Some(2.0 * p.inv_eta.unwrap());
        }),
    ];
    points.extend(rows);
    let path = dir.join("summary.csv");
    std::fs::write(&path, synthetic::to_csv(&points)).unwrap();
    (path, points)
}

#[test]
fn the_command_fits_a_table_and_writes_the_fit() {
    let dir = tempfile::tempdir().unwrap();
    let (table, points) = table_with_bad_rows(dir.path());
    let out = dir.path().join("fit.json");
    let o = run(&[
        "analyze",
        "collapse",
        table.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--bootstrap",
        "20",
        "--seed",
        "3",
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "exit {:?}: {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stderr)
    );
    for needle in ["rho_c", "beta", "Delta", "nu", "0.8415", "S = ", "excluded"] {
        assert!(
            stdout.contains(needle),
            "no {needle:?} in the report:\n{stdout}"
        );
    }
    let fit: CollapseFit = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert!((fit.rho_c.value - 0.8415).abs() < 0.005);
    assert_eq!(fit.n_bootstrap, 20);
    let n0 = points.len() - 4;
    let reason = |i: usize| {
        fit.excluded
            .iter()
            .find(|e| e.0 == i)
            .map(|e| e.1.as_str())
            .unwrap_or("")
    };
    assert!(reason(n0).starts_with("jammed"), "{:?}", fit.excluded);
    assert!(reason(n0 + 1).starts_with("not stationary"));
    assert!(reason(n0 + 2).starts_with("dilute"));
    assert!(reason(n0 + 3).starts_with("finite size"));
    assert!(!fit.used.iter().any(|i| *i >= n0));
    // The same JSON as generic JSON: the field names the plots read.
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    for k in [
        "rho_c", "beta", "delta", "nu", "quality", "used", "excluded",
    ] {
        assert!(v.get(k).is_some(), "no {k} in {v}");
    }
}

/// Bad input: exit code 2 and a one-line message saying what is wrong.
#[test]
fn the_command_refuses_bad_tables_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.csv");
    let no_sigma = dir.path().join("no_sigma.csv");
    std::fs::write(&no_sigma, "n,rho,inv_eta\n64,0.8,1.0\n").unwrap();
    let few = dir.path().join("few.csv");
    let pts = synthetic::points(&Truth::default(), 1);
    std::fs::write(&few, synthetic::to_csv(&pts[..6])).unwrap();
    let one_side = dir.path().join("one_side.csv");
    let below: Vec<Point> = pts.iter().filter(|p| p.rho < 0.84).cloned().collect();
    std::fs::write(&one_side, synthetic::to_csv(&below)).unwrap();
    let cases = [
        (missing.clone(), vec![], "cannot read"),
        (no_sigma.clone(), vec![], "no column \"sigma\""),
        (few.clone(), vec![], "only 6 usable"),
        (
            one_side.clone(),
            vec!["--rho-c-range", "0.835,0.85"],
            "two branches",
        ),
        (
            few.clone(),
            vec!["--bootstrap", "1"],
            "at least 2 replicates",
        ),
    ];
    for (path, extra, needle) in cases {
        let mut args = vec!["analyze", "collapse", path.to_str().unwrap()];
        args.extend(extra);
        let o = run(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(
            err.trim().lines().count(),
            1,
            "{args:?}: not one line: {err}"
        );
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(err.starts_with("error: "), "{err}");
    }
}

/// Two real tables of the old quick preset (N = 256, strain 3, three
/// stresses a factor of two apart): one whose old fit looked sharp, one
/// (the same points, other trajectories near jamming) whose bootstrap
/// replicates all landed on the best fit, at a grid density and with Delta
/// at its starting value. Neither determines the exponents (sigma spans a
/// factor of four), and neither is called determined, with the default
/// search range or with `--rho-c-range 0.835,0.85` (with which the old fit
/// gave the same artifacts with error bars and no warning): the judgement
/// does not depend on the range. Synthetic data are determined with both.
#[test]
fn a_flat_minimum_is_reported_as_undetermined_whatever_the_range() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/tables");
    for name in ["quick-determined.csv", "quick-undetermined.csv"] {
        let points = shearjam::table::read_table(&dir.join(name)).unwrap();
        for range in [None, Some((0.835, 0.85))] {
            let opts = FitOptions {
                rho_c_range: range,
                ..FitOptions::default()
            };
            match analyze_collapse(&points, &opts) {
                Err(e) => eprintln!("{name}, {range:?}: no fit: {e}"),
                Ok(a) => {
                    eprintln!(
                        "{name}, {range:?}: rho_c {:?} beta {:?} Delta {:?}: {:?}",
                        a.fit.rho_c, a.fit.beta, a.fit.delta, a.notes
                    );
                    assert!(a.undetermined, "{name}, {range:?}");
                    assert!(a.fit.undetermined);
                    assert!(a.notes.iter().any(|n| n.starts_with("UNDETERMINED")));
                }
            }
        }
    }
    let synthetic = synthetic::points(&Truth::default(), 1);
    for range in [None, Some((0.835, 0.85))] {
        let opts = FitOptions {
            rho_c_range: range,
            bootstrap: 20,
            ..FitOptions::default()
        };
        let a = analyze_collapse(&synthetic, &opts).unwrap();
        assert!(!a.undetermined, "{range:?}: {:?}", a.notes);
    }
}
