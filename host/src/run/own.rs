//! A new run's starting point for a caller's own loop (the Python package's
//! `System`): the state `shearjam run` would start stepping from, built by
//! the same code (the start, the neighbour list, the time step's choice and
//! check), so that stepping it with [`crate::dispatch::step`] at [`OwnLoop::dt`]
//! gives the run's bits: for the whole run with a fixed `dt`; with an
//! automatic one until the run first changes it (it follows the flow, from
//! the first step on), or at the run's own dt, which its time series records.

use super::{driver, state, timestep, RunError, RunOptions};
use crate::config::{RunConfig, ScalarKind};
use crate::neighbours::HostList;
use anyhow::Result;
use shearjam_kernel::{Integrator, System};

/// The system, its neighbour list and the step of a new run (`f64` only).
pub struct OwnLoop {
    /// The kernel system at the run's start.
    pub system: System<f64, Vec<f64>>,
    /// Its neighbour list, sized as the run sizes it.
    pub cells: HostList<f64>,
    /// The time step the run starts with (chosen when `dt` is unset).
    pub dt: f64,
    /// Whether a user `dt` is above the stability limit (allowed by
    /// [`RunOptions::allow_unstable`]).
    pub unstable: bool,
    /// The integrator of the configuration.
    pub integrator: Integrator,
    /// `lambda_max` of the start's stiffness estimate.
    pub lambda_max: f64,
}

/// The start of a run of `cfg`, for stepping by hand. Refuses what
/// [`super::start`] refuses before its first step (input errors as
/// [`RunError::Input`]) and `scalar = "f32"`.
pub fn own_loop(cfg: &RunConfig, opts: &RunOptions) -> Result<OwnLoop> {
    if cfg.scalar != ScalarKind::F64 {
        return Err(RunError::Input(
            "scalar = \"f32\": a System of your own loop is f64 only (shearjam.run takes f32)"
                .to_owned(),
        )
        .into());
    }
    if cfg.integrator.implicit() {
        return Err(RunError::Input(
            "integrator = \"ros2-implicit\": a System of your own loop steps with heun or ros2 (shearjam.run takes ros2-implicit)"
                .to_owned(),
        )
        .into());
    }
    let mut st = state::initial_state(cfg)?;
    let n = st.kin.x.len();
    let cutoff = 2.0 * st.kin.radius.iter().fold(0.0f64, |m, &r| m.max(r));
    let mut cells = HostList::<f64>::new(n, st.kin.lx, st.kin.ly, cutoff);
    let mut system = driver::build_system::<f64>(&st)?;
    timestep::choose(&mut st, &mut system, &mut cells, opts)?;
    Ok(OwnLoop {
        system,
        cells,
        dt: st.kin.dt,
        unstable: st.kin.unstable,
        integrator: cfg.integrator.kernel(),
        lambda_max: st.kin.lambda_max,
    })
}
