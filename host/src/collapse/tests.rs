//! The pipeline's tests, and the points and data the other tests build on.

use super::measure::{build_data, same, Data};
use super::synthetic::{self, Truth};
use super::*;
use crate::table::Point;

/// A flowing point with a 3% error bar and area 1000.
pub(super) fn point(index: usize, n: usize, rho: f64, sigma: f64, inv_eta: f64) -> Point {
    Point {
        index,
        dir: None,
        n,
        rho,
        sigma,
        inv_eta: Some(inv_eta),
        inv_eta_err: Some(0.03 * inv_eta),
        xi: None,
        xi_err: None,
        jammed: false,
        stationary: Some(true),
        error_converged: Some(true),
        area: Some(1000.0),
    }
}

/// The `inv_eta` data of `points`, errors relative.
pub(super) fn data_of(points: &[Point]) -> Data {
    let items: Vec<(&Point, f64, f64)> = points
        .iter()
        .map(|p| {
            (
                p,
                p.inv_eta.unwrap(),
                p.inv_eta_err.unwrap() / p.inv_eta.unwrap(),
            )
        })
        .collect();
    build_data(&items)
}

fn is_input_error(e: &anyhow::Error) -> bool {
    crate::error::is_input(e)
}

#[test]
fn too_few_points_or_one_branch_are_input_errors() {
    let pts = synthetic::points(&Truth::default(), 1);
    let e = fit_collapse(&pts[..5], &FitOptions::default()).unwrap_err();
    assert!(
        is_input_error(&e) && e.to_string().contains("only 5 usable"),
        "{e}"
    );
    // All jammed: zero usable, the reasons counted in the message.
    let jammed: Vec<Point> = pts
        .iter()
        .take(10)
        .cloned()
        .map(|mut p| {
            p.jammed = true;
            p
        })
        .collect();
    let e = fit_collapse(&jammed, &FitOptions::default()).unwrap_err();
    assert!(e.to_string().contains("10 jammed"), "{e}");
    // Densities on one side of the range only.
    let below: Vec<Point> = pts.iter().filter(|p| p.rho < 0.84).cloned().collect();
    let opts = FitOptions {
        rho_c_range: Some((0.835, 0.85)),
        ..FitOptions::default()
    };
    let e = fit_collapse(&below, &opts).unwrap_err();
    assert!(
        is_input_error(&e) && e.to_string().contains("two branches"),
        "{e}"
    );
    // Three densities: cannot give two per branch.
    let three: Vec<Point> = pts
        .iter()
        .filter(|p| [0.80, 0.82, 0.855].iter().any(|r| same(*r, p.rho)))
        .cloned()
        .collect();
    let e = fit_collapse(&three, &FitOptions::default()).unwrap_err();
    assert!(is_input_error(&e), "{e}");
}

#[test]
fn missing_errors_get_the_median_and_nu_needs_xi() {
    let mut pts = synthetic::points(&Truth::default(), 2);
    pts[10].inv_eta_err = None;
    for p in pts.iter_mut().skip(3) {
        p.xi = None;
    }
    let opts = FitOptions {
        bootstrap: 4,
        ..FitOptions::default()
    };
    let a = analyze_collapse(&pts, &opts).unwrap();
    assert!(a.fit.nu.is_none() && a.nu_quality.is_none());
    assert!(
        a.notes.iter().any(|n| n.contains("nu not fitted")),
        "{:?}",
        a.notes
    );
    assert!(a.notes.iter().any(|n| n.contains("median relative error")));
    assert!(scaled_xi(&pts, &a.fit).is_empty());
}

#[test]
fn the_fit_is_deterministic_and_scaled_points_collapse() {
    let pts = synthetic::points(&Truth::default(), 4);
    let opts = FitOptions {
        bootstrap: 5,
        seed: 9,
        ..FitOptions::default()
    };
    let a = fit_collapse(&pts, &opts).unwrap();
    let b = fit_collapse(&pts, &opts).unwrap();
    assert_eq!(a, b);
    let s = scaled(&pts, &a);
    assert_eq!(s.len(), pts.len());
    for &(i, z, y, br) in &s {
        let p = &pts[i];
        let t = (p.rho - a.rho_c.value).abs();
        assert!((z - p.sigma / t.powf(a.delta.value)).abs() <= 1e-12 * z);
        assert!((y - p.inv_eta.unwrap() / t.powf(a.beta.value)).abs() <= 1e-12 * y);
        assert_eq!(br == Branch::Below, p.rho < a.rho_c.value);
        // Near the master curve: within 20% of 100 f(z) at the truth
        // (the fitted exponents are close to it).
        let f = 100.0 * synthetic::master(z, a.beta.value / a.delta.value, br == Branch::Below);
        assert!((y / f).ln().abs() < 0.5, "point {i}: {y} against {f}");
    }
    assert_eq!(scaled_xi(&pts, &a).len(), pts.len());
}

#[test]
fn the_rho_window_leaves_out_far_densities() {
    let pts = synthetic::points(&Truth::default(), 5);
    let opts = FitOptions {
        rho_window: Some(0.03),
        bootstrap: 10,
        ..FitOptions::default()
    };
    let f = fit_collapse(&pts, &opts).unwrap();
    assert!((f.rho_c.value - PAPER_RHO_C).abs() < 0.005, "{:?}", f.rho_c);
    for p in &pts {
        let far = (p.rho - f.rho_c.value).abs() > 0.03;
        let out = f
            .excluded
            .iter()
            .any(|e| e.0 == p.index && e.1.starts_with("outside --rho-window"));
        assert_eq!(far, out, "rho = {}", p.rho);
    }
    assert!(!f
        .used
        .iter()
        .any(|i| (pts[*i].rho - f.rho_c.value).abs() > 0.03));
    let e = fit_collapse(
        &pts,
        &FitOptions {
            bootstrap: 1,
            ..FitOptions::default()
        },
    )
    .unwrap_err();
    assert!(is_input_error(&e), "{e}");
}
