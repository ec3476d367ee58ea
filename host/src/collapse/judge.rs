//! Whether the data determine the fit: the `UNDETERMINED` notes.

use super::bootstrap::std_dev;
use super::fit::STARTS;

/// Largest bootstrap errors with which rho_c, beta and Delta still count as
/// determined: absolute, so that the judgement does not depend on the
/// search range.
pub const DETERMINED_MAX_ERR: [f64; 3] = [0.005, 0.5, 0.5];

/// What [`judge`] looks at.
pub(super) struct Judged<'a> {
    /// The covered fraction of the points in play at the best fit, and per
    /// branch.
    pub(super) overlap: (f64, [f64; 2]),
    pub(super) min_overlap: f64,
    /// Window refits that succeeded (`None`: none tried).
    pub(super) window: Option<usize>,
    pub(super) best: &'a [f64],
    pub(super) range: (f64, f64),
    /// The range of the starting rho_c and their number.
    pub(super) starts: ((f64, f64), usize),
    pub(super) densities: &'a [f64],
    /// The accepted replicates' rho_c, beta, Delta.
    pub(super) replicates: [&'a [f64]; 3],
    pub(super) requested: usize,
    /// Replicates that ended exactly at the best fit.
    pub(super) stuck: usize,
}

/// Whether the data determine `(rho_c, beta, Delta)`; returns notes, those
/// that make the fit undetermined starting `UNDETERMINED`. Undetermined
/// when fewer than half of the bootstrap replicates found an accepted fit;
/// when more than half of them ended exactly on the best fit, or a
/// parameter has no spread (the measure is flat there); when the best fit
/// sits on the overlap requirement (within 2% of it); when no window refit
/// finds an accepted fit; when a bootstrap
/// error exceeds [`DETERMINED_MAX_ERR`]; or when the best fit lies on the
/// edge of the search range or of the allowed exponents. None of these
/// depends on the width of the search range as long as the minimum lies
/// inside it. Said, not judged: a parameter within 1e-6 of its starting
/// value, `rho_c` within 1e-5 of a density of the grid.
pub(super) fn judge(j: &Judged) -> Vec<String> {
    let mut out = Vec::new();
    let names = ["rho_c", "beta", "Delta"];
    let n_ok = j.replicates[0].len();
    if n_ok * 2 < j.requested {
        out.push(format!(
            "UNDETERMINED: only {n_ok} of {} bootstrap replicates found an accepted fit",
            j.requested
        ));
    }
    if n_ok >= 2 && j.stuck * 2 > n_ok {
        out.push(format!(
            "UNDETERMINED: {} of {n_ok} bootstrap replicates ended exactly on the best fit: the measure is flat there, the spread means nothing",
            j.stuck
        ));
    }
    if n_ok >= 2 {
        for k in 0..3 {
            let sd = std_dev(j.replicates[k]);
            let floor = if k == 0 { 1e-6 } else { 1e-5 };
            if sd.is_nan() || sd <= floor {
                out.push(format!(
                    "UNDETERMINED: {} has no bootstrap spread ({sd:.1e}): the measure does not change with it there",
                    names[k]
                ));
            } else if sd > DETERMINED_MAX_ERR[k] {
                out.push(format!(
                    "UNDETERMINED: the bootstrap error of {} is {sd:.3}, above {}: these data do not pin it down",
                    names[k], DETERMINED_MAX_ERR[k]
                ));
            }
        }
    }
    // A minimum held by the overlap requirement: the measure would go on
    // falling if the curves could be pushed further apart.
    let (f, fb) = j.overlap;
    if f < 1.02 * j.min_overlap || fb.iter().any(|x| *x < 1.02 * 0.5 * j.min_overlap) {
        out.push(format!(
            "UNDETERMINED: the best fit sits on the overlap requirement ({:.0}% of the points covered, {:.0}% and {:.0}% per branch, against {:.0}% and {:.0}%): the measure falls as the densities are pushed apart, it is the requirement that stops it",
            100.0 * f,
            100.0 * fb[0],
            100.0 * fb[1],
            100.0 * j.min_overlap,
            50.0 * j.min_overlap
        ));
    }
    if j.window == Some(0) {
        out.push(
            "UNDETERMINED: no window refit (without the density nearest rho_c on either side, or without the largest stress) finds an accepted fit: the fit rests on every one of its points"
                .to_string(),
        );
    }
    let (rc, b, d) = (j.best[0], j.best[1], j.best[2]);
    let edge = 1e-3 * (j.range.1 - j.range.0);
    if rc - j.range.0 < edge || j.range.1 - rc < edge {
        out.push(format!(
            "UNDETERMINED: rho_c = {rc:.5} is on the edge of the search range [{}, {}]: the minimum may lie outside it",
            j.range.0, j.range.1
        ));
    }
    if !(0.01..=9.99).contains(&b) || !(0.06..=9.99).contains(&d) {
        out.push(format!(
            "UNDETERMINED: beta = {b:.3} or Delta = {d:.3} is on the edge of the allowed exponents"
        ));
    }
    let ((s0, s1), n) = j.starts;
    let rc_starts: Vec<f64> = (0..n)
        .map(|k| s0 + (k as f64 + 0.5) / n as f64 * (s1 - s0))
        .collect();
    if rc_starts.iter().any(|s| (s - rc).abs() < 1e-6) {
        out.push(format!("rho_c = {rc} equals one of its starting values"));
    }
    for (k, v) in [(1usize, b), (2, d)] {
        if STARTS
            .iter()
            .any(|s| (if k == 1 { s.0 } else { s.1 } - v).abs() < 1e-6)
        {
            out.push(format!(
                "{} = {v} equals one of its starting values",
                names[k]
            ));
        }
    }
    if let Some(g) = j.densities.iter().find(|g| (**g - rc).abs() < 1e-5) {
        out.push(format!(
            "rho_c = {rc:.6} lies within 1e-5 of the grid density {g} (a coincidence unless the bootstrap spread is tiny)"
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::super::synthetic::{self, Truth};
    use super::super::{analyze_collapse, FitOptions};

    /// Widening or moving the search range around a minimum inside it does
    /// not change the fit or its judgement; a range that cuts the minimum
    /// off says so.
    #[test]
    fn the_judgement_does_not_depend_on_the_search_range() {
        let pts = synthetic::points(&Truth::default(), 8);
        let fit = |range| {
            analyze_collapse(
                &pts,
                &FitOptions {
                    rho_c_range: Some(range),
                    bootstrap: 12,
                    window_refits: false,
                    ..FitOptions::default()
                },
            )
            .unwrap()
        };
        let wide = fit((0.81, 0.87));
        let narrow = fit((0.835, 0.85));
        assert!(!wide.undetermined, "{:?}", wide.notes);
        assert!(!narrow.undetermined, "{:?}", narrow.notes);
        assert!((wide.fit.rho_c.value - narrow.fit.rho_c.value).abs() < 1e-4);
        let cut = fit((0.843, 0.85));
        assert!(cut.undetermined, "{:?} {:?}", cut.fit.rho_c, cut.notes);
        assert!(cut
            .notes
            .iter()
            .any(|n| n.contains("edge of the search range")));
    }
}
