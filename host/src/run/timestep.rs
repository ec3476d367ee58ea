//! The time step: chosen from the kernel's stiffness estimate for the run's
//! integrator, checked against it when the user sets one, and re-checked
//! every [`RECHECK_STEPS`] steps as the state changes.
//!
//! The automatic dt is the smallest of: `dt_safety` times the stability
//! limit `2 / lambda_max` of the modes the integrator treats explicitly (all
//! of them for Heun, the particles' for ROS2), an accuracy rule (no particle
//! moves, and no neighbour pair is sheared, by more than
//! [`MAX_STEP_DISPLACEMENT`] / 2 of the small radius in one step), and a cap
//! ([`DT_MAX`] for Heun, [`DT_MAX_ROS2`] for ROS2).

use super::state::RunState;
use super::{RunError, RunOptions};
use crate::checkpoint;
use crate::config::EnsembleKind;
use anyhow::{bail, Context, Result};
use shearjam_kernel::{Integrator, Measurement, Neighbours, Scalar, Stiffness, System};
use std::path::Path;

/// Steps between re-checks of the stability limit.
pub const RECHECK_STEPS: u64 = 1000;
/// Power iterations per stiffness estimate.
const STIFFNESS_ITERATIONS: u32 = 60;
/// Largest automatic time step with Heun.
const DT_MAX: f64 = 0.1;
/// Largest automatic time step with ROS2, whose limit does not shrink with
/// N: the accuracy rule usually binds first.
const DT_MAX_ROS2: f64 = 0.25;
/// Largest relative displacement per step the automatic dt allows: particle
/// speed times dt, and the affine shear of a neighbour pair, below this
/// fraction of the small radius.
const MAX_STEP_DISPLACEMENT: f64 = 0.05;

/// Chooses the automatic dt from a stiffness estimate and the current speeds.
fn auto_dt(
    method: Integrator,
    stress: bool,
    safety: f64,
    stiff: &Stiffness,
    m: &Measurement<f64>,
    cutoff: f64,
) -> f64 {
    let stable = if stiff.lambda_max > 0.0 {
        safety * stiff.stable_dt()
    } else {
        f64::INFINITY
    };
    let small = 0.5 * MAX_STEP_DISPLACEMENT;
    let by_speed = if m.max_speed > 0.0 {
        small / m.max_speed
    } else {
        f64::INFINITY
    };
    let by_shear = if m.gamma_dot.abs() > 0.0 {
        small / (m.gamma_dot.abs() * cutoff)
    } else {
        f64::INFINITY
    };
    stable
        .min(by_speed)
        .min(by_shear)
        .min(dt_cap(method, stress))
}

/// The largest automatic time step of `method`. Under rate control there is
/// no strain mode and a ROS2 step is Heun's, bit for bit: so is its cap.
pub(super) fn dt_cap(method: Integrator, stress: bool) -> f64 {
    match method {
        Integrator::Ros2 if stress => DT_MAX_ROS2,
        _ => DT_MAX,
    }
}

/// The measurement in `f64` (the time step is chosen in `f64` for every
/// scalar type).
fn in_f64<S: Scalar>(m: &Measurement<S>) -> Measurement<f64> {
    Measurement {
        energy: m.energy.to_f64(),
        du_dgamma: m.du_dgamma.to_f64(),
        d2u_dgamma2: m.d2u_dgamma2.to_f64(),
        virial: m.virial.to_f64(),
        contacts: m.contacts,
        sum_f2: m.sum_f2.to_f64(),
        max_f2: m.max_f2.to_f64(),
        gamma_dot: m.gamma_dot.to_f64(),
        max_speed: m.max_speed.to_f64(),
    }
}

/// The first stability estimate of a new run decides dt (automatic) or
/// checks the user's: above the limit it is refused, unless
/// `--allow-unstable`, and then flagged. Returns the start's measurement.
pub(super) fn choose<S: Scalar, N: Neighbours<S>>(
    st: &mut RunState,
    sys: &mut System<S, Vec<S>>,
    cells: &mut N,
    opts: &RunOptions,
) -> Result<Measurement<S>> {
    let method = st.config.integrator.kernel();
    let input = |e: shearjam_kernel::CapacityError| RunError::Input(e.to_string());
    let m = crate::dispatch::measure(sys, cells).map_err(input)?;
    let stiff =
        crate::dispatch::stiffness(sys, cells, STIFFNESS_ITERATIONS, method).map_err(input)?;
    st.kin.lambda_max = stiff.lambda_max;
    let cutoff = sys.cutoff().to_f64();
    if st.kin.dt_auto {
        st.kin.dt = auto_dt(
            method,
            st.config.ensemble == EnsembleKind::Stress,
            st.config.dt_safety,
            &stiff,
            &in_f64(&m),
            cutoff,
        );
    } else if st.kin.dt >= stiff.stable_dt() {
        if !opts.allow_unstable {
            return Err(RunError::Input(format!(
                "dt = {} is above the stability limit {:.4e} of this state ({} needs dt < 2/lambda_max, lambda_max = {:.4e}): leave dt unset to choose it automatically, or pass --allow-unstable to run it anyway (flagged in summary.json)",
                st.kin.dt,
                stiff.stable_dt(),
                limit_words(method),
                stiff.lambda_max
            ))
            .into());
        }
        st.kin.unstable = true;
    }
    Ok(m)
}

/// What the limit covers, for messages.
fn limit_words(method: Integrator) -> &'static str {
    match method {
        Integrator::Heun => "Heun",
        Integrator::Ros2 => "ROS2 (its particle modes)",
    }
}

/// Re-estimates the stiffness (every [`RECHECK_STEPS`] steps): an automatic
/// dt shrinks at once when needed and grows only by a clear margin and not
/// while averaging, so the window's steps stay equal; a user dt that has
/// become unstable stops the run (checkpointed) unless `--allow-unstable`.
/// Returns the dt to use from now on.
pub(super) fn recheck<S: Scalar, N: Neighbours<S>>(
    st: &mut RunState,
    sys: &mut System<S, Vec<S>>,
    cells: &mut N,
    opts: &RunOptions,
    out: &Path,
) -> Result<S> {
    let method = st.config.integrator.kernel();
    let stiff = crate::dispatch::stiffness(sys, cells, STIFFNESS_ITERATIONS, method)
        .context("stiffness estimate")?;
    st.kin.lambda_max = stiff.lambda_max;
    if st.kin.dt_auto {
        let m = crate::dispatch::measure(sys, cells)?;
        let want = auto_dt(
            method,
            st.config.ensemble == EnsembleKind::Stress,
            st.config.dt_safety,
            &stiff,
            &in_f64(&m),
            sys.cutoff().to_f64(),
        );
        if want < st.kin.dt || (!st.avg.averaging && want > 1.25 * st.kin.dt) {
            st.kin.dt = want;
        }
    } else if st.kin.dt >= stiff.stable_dt() && !st.kin.unstable {
        if !opts.allow_unstable {
            st.sync_from(sys);
            checkpoint::save(out, &super::kind(st.scalar_name()), st)?;
            bail!(
                "dt = {} has become unstable at strain {:.4} (limit {:.4e}); the state is checkpointed: rerun with a smaller dt from {}/final.xyz, or --allow-unstable",
                st.kin.dt,
                sys.geometry().total_strain() - st.kin.strain_start,
                stiff.stable_dt(),
                out.display()
            );
        }
        st.kin.unstable = true;
    }
    Ok(S::from_f64(st.kin.dt))
}
