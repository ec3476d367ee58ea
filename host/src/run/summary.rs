//! `summary.json`: the results of a run from its averages, with their error
//! bars and the run's own checks (power balance, stationarity, the blocking
//! plateau).

use super::state::RunState;
use super::Status;
use crate::config::{EnsembleKind, IntegratorKind, ScalarKind};
use crate::io::table::{Column, ColumnType};
use crate::stats::{stationarity, DRIFT_BATCHES};
use serde::Serialize;

/// Declares [`Summary`] and [`COLUMNS`] from one list: per field its doc
/// (the column's meaning), its Rust type, its column type and its unit.
macro_rules! summary_columns {
    (
        $(#[$meta:meta])*
        pub struct $name:ident {
            $(
                $(#[doc = $doc:literal])*
                $field:ident : $ty:ty => $col:ident, $unit:literal;
            )*
        }
    ) => {
        $(#[$meta])*
        pub struct $name {
            $(
                $(#[doc = $doc])*
                pub $field: $ty,
            )*
        }

        /// The columns of `summary.json` (its keys) and of `summary.csv`
        /// after `index,id,dir`, in their order, from [`Summary`]'s
        /// declaration.
        pub const COLUMNS: &[Column] = &[
            $(
                Column {
                    name: stringify!($field),
                    ty: ColumnType::$col,
                    unit: $unit,
                    meaning: concat!($($doc),*),
                },
            )*
        ];
    };
}

summary_columns! {
    /// The results of a run: `summary.json`. Each field is a key of the file
    /// and a column of the sweep's `summary.csv`, in this order, declared
    /// once here with its column type, unit and meaning (its doc):
    /// [`COLUMNS`] is this declaration's table, which `sweep collect`
    /// writes by and a test holds the docs' table to.
    #[derive(Clone, Debug, Serialize)]
    pub struct Summary {
        /// Particles.
        n: usize => Int, "";
        /// The requested packing fraction (the `rho` key exactly as given; with `init`, the file's
        /// realised one): what a sweep groups and fits on.
        rho: f64 => Float, "1";
        /// The realised packing fraction `sum pi r^2 / (Lx Ly)`, equal to `rho` up to rounding for
        /// a random start.
        phi: f64 => Float, "1";
        /// `stress` or `rate`: which quantity the run controlled.
        ensemble: EnsembleKind => Text, "";
        /// The applied shear stress (stress ensemble), else null.
        sigma: Option<f64> => Float, "eps/d^2";
        /// The imposed strain rate (rate ensemble), else null.
        rate: Option<f64> => Float, "1/time";
        /// The time step at the end of the run.
        dt: f64 => Float, "time";
        /// True when dt was chosen automatically (and re-chosen as the run went).
        dt_auto: bool => Bool, "";
        /// The smallest dt of the averaging window's steps.
        dt_min: Option<f64> => Float, "time";
        /// The mean dt of the averaging window, its time over its steps.
        dt_mean: Option<f64> => Float, "time";
        /// The largest dt of the averaging window's steps.
        dt_max: Option<f64> => Float, "time";
        /// The statistics' clock: the length of the equal-time bins of the error bars, and the unit
        /// of `sample_every` and `gx_every` (the user's dt, or 0.1 with an automatic dt).
        tick: f64 => Float, "time";
        /// The last stability estimate lambda_max (Heun needs dt < 2/lambda_max).
        lambda_max: f64 => Float, "1/time";
        /// True when a user dt above the stability limit was run (`--allow-unstable`).
        unstable_dt: bool => Bool, "";
        /// Steps taken.
        steps: u64 => Int, "";
        /// Time run.
        time: f64 => Float, "time";
        /// Total strain accumulated in this run.
        strain: f64 => Float, "1";
        /// Strain discarded before averaging.
        transient: f64 => Float, "1";
        /// Strain of the averaging window.
        averaged_strain: f64 => Float, "1";
        /// Time of the averaging window.
        averaged_time: f64 => Float, "time";
        /// Steps in the averaging window: 0 when the run ended before its transient did (nothing
        /// averaged, the averages are null).
        averaged_steps: u64 => Int, "";
        /// The inverse viscosity: `<gamma-dot>/sigma` (stress) or `rate/<p_xy>` (rate); 0 for a
        /// jammed run.
        inv_eta: Option<f64> => Float, "d^2/(eps time)";
        /// Its error (blocking analysis).
        inv_eta_err: Option<f64> => Float, "d^2/(eps time)";
        /// The viscosity, `1/inv_eta` (null for a jammed run).
        eta: Option<f64> => Float, "eps time/d^2";
        /// The mean strain rate over the window.
        gamma_dot: Option<f64> => Float, "1/time";
        /// Its blocking error.
        gamma_dot_err: Option<f64> => Float, "1/time";
        /// The mean interaction shear stress.
        p_xy: Option<f64> => Float, "eps/d^2";
        /// Its blocking error.
        p_xy_err: Option<f64> => Float, "eps/d^2";
        /// The integrated autocorrelation time of the measured series (gamma-dot under stress
        /// control, p_xy under rate control), in time.
        tau_int: Option<f64> => Float, "time";
        /// The same in steps of `dt_mean`.
        tau_int_steps: Option<f64> => Float, "steps";
        /// True when the blocking analysis reached a plateau (pyblock's criterion).
        error_converged: bool => Bool, "";
        /// The mean pressure.
        pressure: Option<f64> => Float, "eps/d^2";
        /// The mean energy per particle.
        energy: Option<f64> => Float, "eps";
        /// The mean contact number per particle, `2 contacts / N`.
        contacts: Option<f64> => Float, "1";
        /// The power put in over the window, `A sigma <gamma-dot>`.
        power_in: Option<f64> => Float, "eps/time";
        /// The power dissipated over the window, `D <sum |F|^2> + <gamma-dot^2>/D_gamma + dU/dt`.
        power_dissipated: Option<f64> => Float, "eps/time";
        /// `(in - dissipated) / in`; a healthy run is at 1e-4 or better.
        power_balance_rel: Option<f64> => Float, "1";
        /// The linear trend of gamma-dot over the window in units of its standard error from 16
        /// batch means (a Student t with 14 degrees of freedom).
        drift_sigma: Option<f64> => Float, "1";
        /// False when the gamma-dot series drifts (`|drift_sigma| >= 3.326`, the two-sided 0.5%
        /// point); null when too short to test.
        stationary: Option<bool> => Bool, "";
        /// The run found a mechanically balanced state.
        jammed: bool => Bool, "";
        /// The strain (of this run) where it jammed.
        jammed_at_strain: Option<f64> => Float, "1";
        /// The velocity correlation length (the minimum of g(x)); null without a minimum.
        xi: Option<f64> => Float, "d";
        /// Its error (bootstrap over time blocks).
        xi_err: Option<f64> => Float, "d";
        /// G(x) samples taken.
        gx_samples: u64 => Int, "";
        /// The box side along the flow.
        lx: f64 => Float, "d";
        /// The box side along the gradient.
        ly: f64 => Float, "d";
        /// The potential exponent.
        alpha: f64 => Float, "1";
        /// The particle mobility.
        d: f64 => Float, "d^2/(eps time)";
        /// The strain mobility.
        d_gamma: f64 => Float, "1/(eps time)";
        /// The seed of the random start.
        seed: u64 => Int, "";
        /// `f64` or `f32`.
        scalar: ScalarKind => Text, "";
        /// The time integrator: `heun` or `ros2`.
        integrator: IntegratorKind => Text, "";
        /// How the run ended: `done` or `jammed`.
        status: Status => Text, "";
        /// The shearjam version.
        version: &'static str => Text, "";
        /// The git commit the program was built from (`unknown` when built outside git, e.g. from a
        /// tarball).
        commit: &'static str => Text, "";
        /// Whether the build's tracked files differed from `commit` (null: unknown).
        dirty: Option<bool> => Bool, "";
        /// The build profile: `release` or `debug`.
        build_profile: &'static str => Text, "";
        /// The instruction set the step ran compiled for on this CPU (the run-time dispatch):
        /// `baseline`, `avx2`, `avx512`; `SHEARJAM_ISA` caps it.
        isa: &'static str => Text, "";
        /// The force loop: `half` (the half list) or `rows` (from N = 16384).
        forces: &'static str => Text, "";
        /// Threads of the force evaluations in the session that finished the run.
        threads: usize => Int, "";
    }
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
