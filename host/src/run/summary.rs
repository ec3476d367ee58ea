//! `summary.json`: the results of a run from its averages, with their error
//! bars and the run's own checks (power balance, stationarity, the blocking
//! plateau).

use super::state::RunState;
use super::Status;
use crate::config::{EnsembleKind, IntegratorKind, ScalarKind};
use crate::stats::{stationarity, DRIFT_BATCHES};
use serde::Serialize;

/// The results of a run: `summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// Particles.
    pub n: usize,
    /// The requested packing fraction (the `rho` key, exactly as given; with
    /// `init`, the realised one): what a sweep groups and fits on.
    pub rho: f64,
    /// The realised packing fraction `sum pi r^2 / (Lx Ly)` of the packing
    /// (equal to `rho` up to rounding for a random start).
    pub phi: f64,
    /// "stress" or "rate".
    pub ensemble: EnsembleKind,
    /// Applied shear stress (stress ensemble), else null.
    pub sigma: Option<f64>,
    /// Strain rate (rate ensemble), else null.
    pub rate: Option<f64>,
    /// Time step at the end of the run.
    pub dt: f64,
    /// True when dt was chosen automatically (and re-chosen as the run went).
    pub dt_auto: bool,
    /// The smallest dt of the averaging window's steps.
    pub dt_min: Option<f64>,
    /// The mean dt of the window, its time over its steps.
    pub dt_mean: Option<f64>,
    /// The largest dt of the window's steps.
    pub dt_max: Option<f64>,
    /// The statistics' clock: the length of the equal-time bins the error
    /// bars are computed from, and the unit of `sample_every` and
    /// `gx_every` (the user's dt, or 0.1 with an automatic dt).
    pub tick: f64,
    /// The last stability estimate `lambda_max` (Heun needs dt < 2 / lambda_max).
    pub lambda_max: f64,
    /// True when a user dt above the stability limit was run (--allow-unstable).
    pub unstable_dt: bool,
    /// Steps taken.
    pub steps: u64,
    /// Time run.
    pub time: f64,
    /// Total strain accumulated in this run.
    pub strain: f64,
    /// Strain discarded before averaging.
    pub transient: f64,
    /// Strain and time of the averaging window.
    pub averaged_strain: f64,
    /// Time of the averaging window.
    pub averaged_time: f64,
    /// Steps in the averaging window: 0 when the run ended before its
    /// transient did (nothing averaged, the averages are null).
    pub averaged_steps: u64,
    /// Inverse viscosity: `<gamma-dot>/sigma` (stress) or `rate/<p_xy>` (rate).
    pub inv_eta: Option<f64>,
    /// Its error (blocking analysis).
    pub inv_eta_err: Option<f64>,
    /// Viscosity, `1/inv_eta`.
    pub eta: Option<f64>,
    /// Mean strain rate over the window.
    pub gamma_dot: Option<f64>,
    /// Its blocking error.
    pub gamma_dot_err: Option<f64>,
    /// Mean interaction shear stress.
    pub p_xy: Option<f64>,
    /// Its blocking error.
    pub p_xy_err: Option<f64>,
    /// Integrated autocorrelation time of the measured series (gamma-dot under
    /// stress control, p_xy under rate control), in time.
    pub tau_int: Option<f64>,
    /// The same in steps of the window's mean dt.
    pub tau_int_steps: Option<f64>,
    /// True when the blocking analysis reached a plateau.
    pub error_converged: bool,
    /// Mean pressure.
    pub pressure: Option<f64>,
    /// Mean energy per particle.
    pub energy: Option<f64>,
    /// Mean contact number per particle, `2 contacts / N`.
    pub contacts: Option<f64>,
    /// Power balance over the window: `A sigma <gamma-dot>` ...
    pub power_in: Option<f64>,
    /// ... against `D <sum |F|^2> + <gamma-dot^2>/D_gamma + dU/dt`.
    pub power_dissipated: Option<f64>,
    /// `(in - dissipated) / in`.
    pub power_balance_rel: Option<f64>,
    /// Linear trend of gamma-dot over the window, in units of its standard
    /// error from 16 batch means (a Student t with 14 degrees of freedom;
    /// `stats::stationarity`).
    pub drift_sigma: Option<f64>,
    /// False when the gamma-dot series drifts (|drift_sigma| >= 3.326, the
    /// two-sided 0.5% point).
    pub stationary: Option<bool>,
    /// The run found a mechanically balanced state.
    pub jammed: bool,
    /// Strain (of this run) where it jammed.
    pub jammed_at_strain: Option<f64>,
    /// Velocity correlation length (minimum of g(x)).
    pub xi: Option<f64>,
    /// Its error (jackknife over blocks).
    pub xi_err: Option<f64>,
    /// g(x) samples taken.
    pub gx_samples: u64,
    /// Box sides.
    pub lx: f64,
    /// Box side along the gradient.
    pub ly: f64,
    /// Potential exponent.
    pub alpha: f64,
    /// Particle mobility.
    pub d: f64,
    /// Strain mobility.
    pub d_gamma: f64,
    /// Seed of the random start.
    pub seed: u64,
    /// "f64" or "f32".
    pub scalar: ScalarKind,
    /// The time integrator: "heun" or "ros2".
    pub integrator: IntegratorKind,
    /// How the run ended.
    pub status: Status,
    /// shearjam version.
    pub version: &'static str,
    /// The git commit the program was built from ("unknown" outside git).
    pub commit: &'static str,
    /// Whether the build's tracked files differed from `commit` (null:
    /// unknown).
    pub dirty: Option<bool>,
    /// The build profile: "release" or "debug".
    pub build_profile: &'static str,
    /// The instruction set the step ran compiled for: "baseline", "avx2",
    /// "avx512".
    pub isa: &'static str,
    /// The force loop: "half" (the half list) or "rows".
    pub forces: &'static str,
    /// Threads of the force evaluations in the session that finished the run.
    pub threads: usize,
}

/// The keys of `summary.json` that say how it was made, not what the run
/// gave: they may differ between two builds or thread counts that give the
/// same bits. A finished run's summary that differs from its checkpoint's
/// only in these is kept as it is.
pub const PROVENANCE_KEYS: [&str; 6] = [
    "commit",
    "dirty",
    "build_profile",
    "isa",
    "forces",
    "threads",
];

/// The run's own checks that failed, one phrase each, from its summary
/// (`summary.json` as JSON): the error bar not converged, the series not
/// stationary, an unstable time step; a run that ended before its transient
/// did (nothing averaged) says that alone. Empty for a jammed run (no averages)
/// and when every check passed.
pub fn failed_checks(summary: &serde_json::Value) -> Vec<String> {
    let mut out = Vec::new();
    if summary["jammed"].as_bool() == Some(true) {
        return out;
    }
    if summary["averaged_steps"].as_u64() == Some(0) {
        out.push(format!(
            "the run ended (strain {}) before its transient (strain {}) did: nothing was averaged and its results are null; raise strain or time, or lower transient",
            summary["strain"].as_f64().map_or("?".into(), crate::config::num),
            summary["transient"].as_f64().map_or("?".into(), crate::config::num)
        ));
        return out;
    }
    if summary["error_converged"].as_bool() == Some(false) {
        out.push(match summary["tau_int"].as_f64() {
            Some(tau) => format!(
                "the error bar did not converge (blocking found no plateau; tau_int = {tau:.3e} in time): it is a lower bound, run longer"
            ),
            None => "the error bar did not converge (too few samples): run longer".to_string(),
        });
    }
    match (summary["stationary"].as_bool(), summary["drift_sigma"].as_f64()) {
        (Some(false), Some(d)) => out.push(format!(
            "gamma-dot drifts ({d:+.1} standard errors over the window): not stationary, lengthen the transient"
        )),
        (Some(false), None) => out.push("the stationarity test failed".to_string()),
        (None, _) => out.push("too short to test stationarity".to_string()),
        _ => {}
    }
    if summary["unstable_dt"].as_bool() == Some(true) {
        out.push("dt is above the stability limit (--allow-unstable)".to_string());
    }
    out
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// Whether the error bar of the run's result has converged: the window is
/// open, and the blocking analysis of the series whose mean is the result
/// (gamma-dot under stress control, p_xy under rate control) found its
/// plateau ([`crate::stats::Blocking::error`]). The summary's
/// `error_converged`, and what `max_strain` waits for.
pub(super) fn error_converged(st: &RunState) -> bool {
    let blocking = match st.config.ensemble {
        EnsembleKind::Stress => &st.avg.gamma_dot,
        EnsembleKind::Rate => &st.avg.p_xy,
    };
    st.avg.averaging && st.avg.window.steps > 1 && blocking.error().is_some_and(|e| e.converged)
}

/// The summary of `st`, which ended with `status`; `final_energy` is the
/// energy of the last state (for the power balance's energy-change term).
pub(super) fn summarize(
    st: &RunState,
    status: Status,
    final_energy: f64,
    threads: usize,
) -> Summary {
    let cfg = &st.config;
    let stress = cfg.ensemble == EnsembleKind::Stress;
    let strain = st.total_strain() - st.kin.strain_start;
    let time = st.kin.time - st.kin.time_start;
    let w = &st.avg.window;
    let jammed = status == Status::Jammed;
    let avg = st.avg.averaging && w.steps > 1 && !jammed;
    // Means are time integrals over the window's time ([`super::clock`]).
    let window_time = st.kin.time - w.t0;
    let window_strain = strain - w.strain0;
    let gd_est = st.avg.gamma_dot.error();
    let pxy_est = st.avg.p_xy.error();
    let gamma_dot = avg.then(|| window_strain / window_time);
    let gamma_dot_err = if avg { gd_est.map(|e| e.error) } else { None };
    let p_xy = avg.then(|| w.p_xy / window_time);
    let p_xy_err = if avg { pxy_est.map(|e| e.error) } else { None };
    let (inv_eta, inv_eta_err) = if jammed {
        (Some(0.0), Some(0.0))
    } else if stress {
        (
            gamma_dot.map(|g| g / cfg.sigma),
            gamma_dot_err.map(|e| e / cfg.sigma),
        )
    } else {
        match (p_xy, p_xy_err) {
            (Some(p), Some(e)) if p != 0.0 => (Some(cfg.rate / p), Some(cfg.rate * e / (p * p))),
            _ => (None, None),
        }
    };
    let eta = inv_eta.and_then(|v| finite(1.0 / v));
    // The series whose mean is the result: gamma-dot (stress), p_xy (rate).
    let primary = if stress { gd_est } else { pxy_est };
    let (power_in, power_dissipated, power_balance_rel) = if avg && stress {
        let pin = w.power_in / window_time;
        let pout = (w.diss_particles + w.diss_strain) / window_time
            + (final_energy - w.energy0) / window_time;
        (Some(pin), Some(pout), finite((pin - pout) / pin))
    } else {
        (None, None, None)
    };
    let dt_mean = avg.then(|| window_time / w.steps as f64);
    // Blocking counts bins of one tick.
    let tau_int = if avg {
        primary
            .map(|e| e.tau_int * st.avg.bins.tau())
            .and_then(finite)
    } else {
        None
    };
    let stat = (avg && st.avg.coarse.blocks.len() >= 2 * DRIFT_BATCHES)
        .then(|| stationarity(&st.avg.coarse.blocks));
    let xi = st.avg.gx.xi();
    let n = st.kin.x.len();
    Summary {
        n,
        rho: if cfg.init.is_some() {
            st.rho()
        } else {
            cfg.rho
        },
        phi: st.rho(),
        ensemble: cfg.ensemble,
        sigma: stress.then_some(cfg.sigma),
        rate: (!stress).then_some(cfg.rate),
        dt: st.kin.dt,
        dt_auto: st.kin.dt_auto,
        dt_min: avg.then_some(w.dt_min).and_then(finite),
        dt_mean: dt_mean.and_then(finite),
        dt_max: avg.then_some(w.dt_max).and_then(finite),
        tick: st.kin.tick,
        lambda_max: st.kin.lambda_max,
        unstable_dt: st.kin.unstable,
        steps: st.kin.step,
        time,
        strain,
        transient: cfg.transient,
        averaged_strain: if avg { window_strain } else { 0.0 },
        averaged_time: if avg { window_time } else { 0.0 },
        averaged_steps: if st.avg.averaging { w.steps } else { 0 },
        inv_eta: inv_eta.and_then(finite),
        inv_eta_err: inv_eta_err.and_then(finite),
        eta,
        gamma_dot: gamma_dot.and_then(finite),
        gamma_dot_err: gamma_dot_err.and_then(finite),
        p_xy: p_xy.and_then(finite),
        p_xy_err: p_xy_err.and_then(finite),
        tau_int,
        tau_int_steps: tau_int.zip(dt_mean).map(|(t, d)| t / d).and_then(finite),
        error_converged: avg && error_converged(st),
        pressure: avg.then(|| w.pressure / window_time).and_then(finite),
        energy: avg
            .then(|| w.energy / window_time / n as f64)
            .and_then(finite),
        contacts: avg
            .then(|| 2.0 * w.contacts / window_time / n as f64)
            .and_then(finite),
        power_in,
        power_dissipated,
        power_balance_rel,
        drift_sigma: stat.as_ref().and_then(|s| finite(s.drift_sigma)),
        stationary: stat.as_ref().map(|s| s.stationary),
        jammed,
        jammed_at_strain: st.avg.jammed_at_strain,
        xi: xi.map(|v| v.0).and_then(finite),
        xi_err: xi.map(|v| v.1).and_then(finite),
        gx_samples: st.avg.gx.samples(),
        lx: st.kin.lx,
        ly: st.kin.ly,
        alpha: cfg.alpha.alpha(),
        d: cfg.d,
        d_gamma: cfg.d_gamma,
        seed: cfg.seed,
        scalar: cfg.scalar,
        integrator: cfg.integrator,
        status,
        version: env!("CARGO_PKG_VERSION"),
        commit: crate::provenance::COMMIT,
        dirty: crate::provenance::dirty(),
        build_profile: crate::provenance::PROFILE,
        isa: crate::provenance::isa(),
        forces: crate::provenance::forces(st.kin.x.len()),
        threads,
    }
}

/// How the finished run in `dir` ended, from its `summary.json`: `None`
/// when the file is missing or is not a summary (garbage, cut short, no
/// `status`), so that the run is not taken for finished.
pub fn status_in(dir: &std::path::Path) -> Option<Status> {
    let text = crate::io::bounded::read_regular_text(
        &dir.join(super::files::SUMMARY),
        crate::io::bounded::MAX_TEXT_BYTES,
    )
    .ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    let complete = ["n", "inv_eta", "seed", "version"]
        .iter()
        .all(|k| v.get(k).is_some());
    match v.get("status").and_then(|s| s.as_str()) {
        Some("done") if complete => Some(Status::Done),
        Some("jammed") if complete => Some(Status::Jammed),
        _ => None,
    }
}
