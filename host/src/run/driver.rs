//! The run loop: step, record, write, checkpoint, until the target strain
//! or time, a jammed state or a stop request.
//!
//! Everything that decides the future of a run lives in [`RunState`], which
//! is what a checkpoint stores; wall-clock time only decides *when*
//! checkpoints are written, never what is computed.

use super::outputs::{log_session, Outputs};
use super::state::{RunState, Window};
use super::summary::{error_converged, summarize};
use super::timestep::{self, Follow, RECHECK_STEPS};
use super::{create_run_dir, kernel_input, kind, params, RunError, RunOptions, Status};
use crate::checkpoint;
use crate::config::EnsembleKind;
use crate::progress::Progress;
use crate::signals::StopFlag;
use anyhow::{Context, Result};
use shearjam_kernel::{
    Integrator, LeesEdwards, Neighbours, Scalar, StepReport, System, WORK_PER_PARTICLE,
};
use std::path::Path;
use std::time::Instant;

/// Consecutive steps below the jamming tolerance that make a run jammed.
const JAM_STEPS: u64 = 20;

/// Wall seconds between two writes of `progress.json` between checkpoints
/// (a small JSON file renamed into place: cheap at this rate).
const PROGRESS_EVERY: f64 = 2.0;

/// Steps between two looks at the clock for [`PROGRESS_EVERY`].
const PROGRESS_TEST_STEPS: u64 = 64;

/// Steps between the tests of a run past `strain` under `max_strain` (a
/// step count, so a resumed run tests at the same steps).
const CONVERGE_TEST_STEPS: u64 = 256;

/// Runs `st` in `out` with the neighbour structure `cells` until it ends.
pub(super) fn run_loop<S: Scalar, N: Neighbours<S>>(
    mut st: RunState,
    out: &Path,
    opts: &RunOptions,
    stop: &StopFlag,
    resumed: bool,
    cells: &mut N,
    pool: Option<&rayon::ThreadPool>,
) -> Result<Status> {
    let mut sys = build_system::<S>(&st)?;
    // A new run's folder is this process's from its creation on.
    let mut _lock = None;
    let mut outputs = if resumed {
        Outputs::open(out, &st, true)?
    } else {
        // The last check of the input (the time step's stability) comes
        // before the folder is made: bad input writes nothing.
        // The first frame's velocities: the equation of motion's at the start
        // (taken before the time step's checks reuse the work buffers).
        crate::dispatch::measure(&mut sys, cells).map_err(|e| RunError::Input(e.to_string()))?;
        let v0 = force_velocities(&sys, st.config.d);
        let m = timestep::choose(&mut st, &mut sys, cells, opts)?;
        let step = if st.config.integrator.implicit() {
            super::feasible::Step::Auto(IMPLICIT_DT_MAX)
        } else if st.kin.dt_auto {
            let stress = st.config.ensemble == EnsembleKind::Stress;
            super::feasible::Step::Auto(timestep::dt_cap(st.config.integrator.kernel(), stress))
        } else {
            super::feasible::Step::Fixed(st.kin.dt)
        };
        super::feasible::check_steps(&st.config, step, st.kin.lx * st.kin.ly, opts)?;
        create_run_dir(out, &st.config)?;
        if !opts.locked {
            _lock = crate::folder::lock_run(out)?;
        }
        let mut outputs = Outputs::open(out, &st, false)?;
        st.kin.strain_start = sys.geometry().total_strain();
        st.kin.time_start = st.kin.time;
        st.start_clock(st.kin.tick, st.kin.time);
        st.avg.last_energy = m.energy.to_f64();
        // The first frame is the starting configuration.
        outputs.frame(&mut st, &v0)?;
        st.cursor.next_frame_strain = st.kin.strain_start + st.config.frame_every;
        // The first checkpoint comes before the first step: from here on the
        // folder resumes without reading its start file again.
        outputs.flush()?;
        checkpoint::save(out, &kind(st.scalar_name()), &st)?;
        outputs
    };
    let mut progress = (!opts.quiet).then(|| progress_bar(&st));
    let (mut last_checkpoint, started) = (Instant::now(), Instant::now());
    let mut last_progress = Instant::now();
    let wall_before = if resumed {
        super::progress_file::read(out).map_or(0.0, |p| p.wall_seconds)
    } else {
        0.0
    };
    let mut dt = S::from_f64(st.kin.dt);
    let cutoff = sys.cutoff().to_f64();
    // integrator = "ros2-implicit": its controller, as the state left it.
    let mut implicit = implicit_controller::<S>(&mut st)?;

    let status = loop {
        if let Some(end) = ended(&st, &sys, stop) {
            break end;
        }
        if implicit.is_none() && st.kin.step > 0 && st.kin.step % RECHECK_STEPS == 0 {
            dt = timestep::recheck(&mut st, &mut sys, cells, opts, out)?;
        }
        // The step's start: absolute time, strain of this run.
        let (time0, strain0) = (st.kin.time, strain_of_run(&st, &sys));
        let gamma0 = sys.geometry().gamma().to_f64();
        let rep = match implicit.as_mut() {
            // The error control chooses the step's length: it is the run's dt.
            Some(ctl) => implicit_step(&mut st, &mut sys, cells, ctl)?,
            None => crate::dispatch::step_tracking(
                &mut sys,
                cells,
                dt,
                st.config.integrator.kernel(),
                &mut st.kin.image_x,
                &mut st.kin.image_y,
            )
            .with_context(|| format!("{} step", st.config.integrator.kernel().name()))?,
        };
        st.kin.step += 1;
        st.kin.time += st.kin.dt;
        st.avg.last_energy = rep.energy.to_f64();
        if jammed(&mut st, &sys, &rep) {
            break Status::Jammed;
        }
        record(&mut st, &sys, &rep, time0, strain0, pool);
        write(&mut st, &sys, &mut outputs, &rep, time0, strain0, gamma0)?;
        let follow = if implicit.is_some() {
            Follow::Keep
        } else {
            timestep::follow(&mut st, &rep, cutoff)
        };
        match follow {
            Follow::Keep => {}
            Follow::Set(next) => dt = next,
            Follow::Recheck => dt = timestep::recheck(&mut st, &mut sys, cells, opts, out)?,
        }
        if let Some(p) = progress.as_mut() {
            show(p, &st, &sys, &rep);
        }
        if last_checkpoint.elapsed().as_secs_f64() >= st.config.checkpoint_every {
            outputs.flush()?;
            st.sync_from(&sys);
            checkpoint::save(out, &kind(st.scalar_name()), &st)?;
            let wall = wall_before + started.elapsed().as_secs_f64();
            super::progress_file::write(out, &st, strain_of_run(&st, &sys), wall, false);
            last_checkpoint = Instant::now();
            last_progress = last_checkpoint;
        } else if st.kin.step % PROGRESS_TEST_STEPS == 0
            && last_progress.elapsed().as_secs_f64() >= PROGRESS_EVERY
        {
            // Between checkpoints: what `sweep status` shows of a running
            // point, replaced whole (a rename) but not synced.
            let wall = wall_before + started.elapsed().as_secs_f64();
            super::progress_file::write_between(out, &st, strain_of_run(&st, &sys), wall);
            last_progress = Instant::now();
        }
    };
    st.sync_from(&sys);
    outputs.close()?;
    let wall = wall_before + started.elapsed().as_secs_f64();
    let strain_done = strain_of_run(&st, &sys);
    if status == Status::Interrupted {
        checkpoint::save(out, &kind(st.scalar_name()), &st)?;
        super::progress_file::write(out, &st, strain_done, wall, false);
        if let Some(p) = progress.as_mut() {
            p.finish(&format!(
                "interrupted by {}: checkpoint written; continue with `shearjam run --resume {}`",
                stop.signal_name().unwrap_or("a stop request"),
                out.display()
            ));
        }
        return Ok(status);
    }
    super::progress_file::write(out, &st, strain_done, wall, true);
    let threads = super::threads_for(st.kin.x.len(), opts.threads);
    // A sweep (which holds the point's lock) says a point's failed checks
    // on its own line, with the point's id: the run does not say them too.
    let say_checks = !opts.locked;
    finish(
        st,
        &mut sys,
        cells,
        &mut outputs,
        out,
        (status, threads, say_checks),
        started,
        progress,
    )
}

/// Longest step of `integrator = "ros2-implicit"` in a run (its accepted
/// steps at sigma = 1e-6 were 6-130 in the study): also the step the
/// feasibility check assumes.
pub(super) const IMPLICIT_DT_MAX: f64 = 1000.0;

/// Contacts per particle the implicit step's contact list first holds (it
/// grows when a step needs more).
const IMPLICIT_CONTACTS_PER_PARTICLE: usize = 4;

/// The implicit integrator's controller of a run, restored from its state
/// (`None` for the other integrators). A new run's first step tries the
/// automatic dt that [`timestep::choose`] found for ROS2.
fn implicit_controller<S: Scalar>(
    st: &mut RunState,
) -> Result<Option<crate::dispatch::HostImplicit<S>>> {
    let first_dt = st.kin.dt.min(IMPLICIT_DT_MAX);
    let Some(run) = st.implicit.as_mut() else {
        return Ok(None);
    };
    if run.dt_next.is_nan() || run.dt_next <= 0.0 {
        run.dt_next = first_dt;
    }
    let cap = IMPLICIT_CONTACTS_PER_PARTICLE * st.kin.x.len() + 16;
    build_controller(st, cap).map(Some)
}

/// The controller of the run state's implicit integrator with room for
/// `contacts` contacts: its next step and stages as the state holds them.
fn build_controller<S: Scalar>(
    st: &RunState,
    contacts: usize,
) -> Result<crate::dispatch::HostImplicit<S>> {
    let n = st.kin.x.len();
    let run = st.implicit.clone().unwrap_or_default();
    let params = shearjam_kernel::ImplicitParams {
        tolerance: st
            .config
            .tolerance
            .unwrap_or(crate::config::DEFAULT_TOLERANCE),
        dt_initial: run.dt_next,
        dt_max: IMPLICIT_DT_MAX,
        ..shearjam_kernel::ImplicitParams::default()
    };
    let mut ctl = shearjam_kernel::Implicit::new(
        params,
        n,
        vec![S::zero(); crate::dispatch::HostImplicit::<S>::work_len(n)],
        vec![S::zero(); shearjam_kernel::IMPLICIT_COEFFS_PER_CONTACT * contacts],
        vec![0u32; shearjam_kernel::IMPLICIT_INDICES_PER_CONTACT * contacts],
    )
    .map_err(|e| kernel_input(shearjam_kernel::KernelError::Config(e)))?;
    let conv = |v: &[f64]| v.iter().map(|&a| S::from_f64(a)).collect::<Vec<S>>();
    let (k1, k2) = (conv(&run.k1), conv(&run.k2));
    let stages = (!k1.is_empty()).then_some((&k1[..], &k2[..]));
    ctl.restore(run.dt_next, stages);
    Ok(ctl)
}

/// One accepted step of the implicit integrator (its contact list grown
/// and the step retried when it was too short: the state is unchanged
/// then), its length made the run's dt, its counts and the controller
/// copied into the run state (exact: what a checkpoint resumes from).
fn implicit_step<S: Scalar, N: Neighbours<S>>(
    st: &mut RunState,
    sys: &mut System<S, Vec<S>>,
    cells: &mut N,
    ctl: &mut crate::dispatch::HostImplicit<S>,
) -> Result<StepReport<S>> {
    let rep = loop {
        match crate::dispatch::step_implicit(
            sys,
            cells,
            ctl,
            &mut st.kin.image_x,
            &mut st.kin.image_y,
        ) {
            Err(shearjam_kernel::StepError::Capacity(
                shearjam_kernel::CapacityError::TooManyPairs { capacity },
            )) if capacity == ctl.contact_capacity() => {
                // Refused before any try: the state holds the controller.
                *ctl = build_controller(st, 2 * capacity + 16)?;
            }
            other => break other.context("ros2-implicit step")?,
        }
    };
    st.kin.dt = rep.dt;
    let run = st.implicit.get_or_insert_with(Default::default);
    run.dt_next = ctl.dt();
    run.accepted += 1;
    run.rejected += rep.rejected as u64;
    run.cg_iterations += rep.cg_iterations as u64;
    run.last_rejected = rep.rejected;
    run.last_cg_iterations = rep.cg_iterations;
    if let Some((k1, k2)) = ctl.stages() {
        run.k1.resize(k1.len(), 0.0);
        run.k2.resize(k2.len(), 0.0);
        for (d, s) in run.k1.iter_mut().zip(k1) {
            *d = s.to_f64();
        }
        for (d, s) in run.k2.iter_mut().zip(k2) {
            *d = s.to_f64();
        }
    }
    Ok(rep.step)
}

/// The kernel system of a run state.
pub(super) fn build_system<S: Scalar>(st: &RunState) -> Result<System<S, Vec<S>>> {
    let k = &st.kin;
    let conv = |v: &[f64]| v.iter().map(|&a| S::from_f64(a)).collect::<Vec<S>>();
    // The box and the radii of a start file: the message names the file.
    let kernel_input = |e: shearjam_kernel::KernelError| match &st.config.init {
        Some(init) => RunError::Input(format!("init = \"{}\": {e}", init.as_str())).into(),
        None => kernel_input(e),
    };
    let geom = LeesEdwards::new(S::from_f64(k.lx), S::from_f64(k.ly), S::from_f64(k.gamma))
        .map_err(|e| kernel_input(e.into()))?;
    let mut sys = System::new(
        geom,
        params::<S>(&st.config),
        conv(&k.x),
        conv(&k.y),
        conv(&k.radius),
        vec![S::zero(); WORK_PER_PARTICLE * k.x.len()],
    )
    .map_err(|e| kernel_input(e.into()))?;
    sys.set_strain(S::from_f64(k.gamma), k.remaps)
        .map_err(|e| kernel_input(e.into()))?;
    Ok(sys)
}

/// Strain accumulated in this run so far.
fn strain_of_run<S: Scalar>(st: &RunState, sys: &System<S, Vec<S>>) -> f64 {
    sys.geometry().total_strain() - st.kin.strain_start
}

/// Whether the run has reached its target strain or time, or was asked to
/// stop. With `max_strain`, the target strain is reached when the error bar
/// has converged (tested every [`CONVERGE_TEST_STEPS`] steps past `strain`:
/// the same steps after a resume) or at `max_strain`.
fn ended<S: Scalar>(st: &RunState, sys: &System<S, Vec<S>>, stop: &StopFlag) -> Option<Status> {
    let strain = strain_of_run(st, sys);
    let time = st.kin.time - st.kin.time_start;
    let cfg = &st.config;
    let by_strain = cfg.total_strain_target().is_some_and(|t| {
        strain >= t
            && cfg.max_strain_target().is_none_or(|m| {
                strain >= m || (st.kin.step % CONVERGE_TEST_STEPS == 0 && error_converged(st))
            })
    });
    let finished = by_strain || cfg.time.is_some_and(|t| time >= t);
    if finished {
        Some(Status::Done)
    } else if stop.requested() {
        Some(Status::Interrupted)
    } else {
        None
    }
}

/// The jamming test (stress control): forces and the strain "force" vanish
/// for [`JAM_STEPS`] steps in a row.
fn jammed<S: Scalar>(st: &mut RunState, sys: &System<S, Vec<S>>, rep: &StepReport<S>) -> bool {
    let cfg = &st.config;
    if cfg.ensemble != EnsembleKind::Stress {
        return false;
    }
    let jam_speed = cfg.jam_tol * cfg.sigma;
    let still = rep.max_speed.to_f64() < jam_speed
        && rep.gamma_dot.to_f64().abs() < jam_speed * cfg.d_gamma;
    st.avg.jam_count = if still { st.avg.jam_count + 1 } else { 0 };
    if st.avg.jam_count >= JAM_STEPS {
        st.avg.jammed_at_strain = Some(strain_of_run(st, sys));
        return true;
    }
    false
}

/// Adds a step that started at time `time0` (absolute) and strain
/// `strain0` (of this run) to the averages (the window opens once the
/// transient is over) and samples g(x) when its time grid is due (on
/// `pool`'s threads, if any).
fn record<S: Scalar>(
    st: &mut RunState,
    sys: &System<S, Vec<S>>,
    rep: &StepReport<S>,
    time0: f64,
    strain0: f64,
    pool: Option<&rayon::ThreadPool>,
) {
    let cfg = &st.config;
    let gd = rep.gamma_dot.to_f64();
    // The strain rate of the power balance: Heun's at the step's start
    // (its stage-1 rate, as it always was); with ROS2 the rate the step
    // applied, since at dt c >> 1 the explicit rate D_gamma (A sigma -
    // dU/dgamma) of a state is dominated by the fast strain mode's residual,
    // which the implicit step damps and never applies.
    let gd0 = match cfg.integrator.kernel() {
        Integrator::Heun => rep.gamma_dot_start.to_f64(),
        Integrator::Ros2 => gd,
    };
    let energy = rep.energy.to_f64();
    let avg = &mut st.avg;
    if !avg.averaging && strain0 >= cfg.transient {
        avg.averaging = true;
        avg.window = Window {
            t0: time0,
            strain0,
            energy0: energy,
            dt_min: f64::INFINITY,
            ..Window::default()
        };
    }
    if !avg.averaging {
        return;
    }
    // Every mean is over time: each value (at the step's start, the rates
    // the step applied) weighted by the step's dt.
    let dt = st.kin.dt;
    let area = st.kin.lx * st.kin.ly;
    let w = &mut avg.window;
    w.steps += 1;
    w.dt_min = w.dt_min.min(dt);
    w.dt_max = w.dt_max.max(dt);
    w.energy += energy * dt;
    w.pressure += rep.pressure.to_f64() * dt;
    w.contacts += rep.contacts as f64 * dt;
    w.p_xy += rep.p_xy.to_f64() * dt;
    w.power_in += area * cfg.sigma * gd0 * dt;
    w.diss_particles += cfg.d * rep.sum_f2.to_f64() * dt;
    w.diss_strain += gd0 * gd0 / cfg.d_gamma * dt;
    let (gamma_dot, p_xy, coarse) = (&mut avg.gamma_dot, &mut avg.p_xy, &mut avg.coarse);
    avg.bins.add(dt, [gd, rep.p_xy.to_f64()], |[g, p]| {
        gamma_dot.push(g);
        p_xy.push(p);
        coarse.push(g);
    });
    if st.cursor.gx_samples.due(st.kin.time) {
        st.sync_from(sys);
        let (_, vy) = sys.buffers();
        let vy: Vec<f64> = vy.iter().map(|v| v.to_f64()).collect();
        let k = &st.kin;
        st.avg
            .gx
            .add_sample_on(pool, k.lx, k.ly, k.gamma, &k.x, &k.y, &vy);
    }
}

/// The time-series row (on its time grid, at the step's start) and the
/// trajectory frame (on its strain grid), when they are due.
#[allow(clippy::too_many_arguments)]
fn write<S: Scalar>(
    st: &mut RunState,
    sys: &System<S, Vec<S>>,
    outputs: &mut Outputs,
    rep: &StepReport<S>,
    time0: f64,
    strain0: f64,
    gamma0: f64,
) -> Result<()> {
    if st.cursor.rows.due(time0) {
        let time = time0 - st.kin.time_start;
        outputs.row(st, time, strain0, rep)?;
    }
    let strain = sys.geometry().total_strain();
    if st.config.frame_every > 0.0 && strain >= st.cursor.next_frame_strain {
        st.sync_from(sys);
        outputs.frame(st, &step_velocities(sys, gamma0))?;
        st.cursor.next_frame_strain = strain + st.config.frame_every;
    }
    Ok(())
}

/// The non-affine lab velocities `(dx/dt + gamma0 dy/dt, dy/dt)` the last
/// step applied (the mean over its two stages, the velocities g(x) samples),
/// `gamma0` the working strain at the step's start.
fn step_velocities<S: Scalar>(sys: &System<S, Vec<S>>, gamma0: f64) -> Vec<[f64; 2]> {
    let (vx, vy) = sys.buffers();
    vx.iter()
        .zip(vy)
        .map(|(a, b)| {
            let (a, b) = (a.to_f64(), b.to_f64());
            [a + gamma0 * b, b]
        })
        .collect()
}

/// The non-affine lab velocities `D F` of the equation of motion at the
/// state, from the forces a measurement left in the buffers.
fn force_velocities<S: Scalar>(sys: &System<S, Vec<S>>, d: f64) -> Vec<[f64; 2]> {
    let (fx, fy) = sys.buffers();
    fx.iter()
        .zip(fy)
        .map(|(a, b)| [d * a.to_f64(), d * b.to_f64()])
        .collect()
}

/// The progress display of a run.
fn progress_bar(st: &RunState) -> Progress {
    let cfg = &st.config;
    let stress = cfg.ensemble == EnsembleKind::Stress;
    let label = format!(
        "n={} rho={:.4} {}={:e}",
        st.kin.x.len(),
        st.rho(),
        if stress { "sigma" } else { "rate" },
        if stress { cfg.sigma } else { cfg.rate }
    );
    Progress::new(&label, cfg.total_strain_target(), cfg.time)
}

/// Updates the progress display with the running inverse viscosity.
fn show<S: Scalar>(p: &mut Progress, st: &RunState, sys: &System<S, Vec<S>>, rep: &StepReport<S>) {
    let strain = strain_of_run(st, sys);
    let time = st.kin.time - st.kin.time_start;
    let w = &st.avg.window;
    let averaging = st.avg.averaging && st.config.ensemble == EnsembleKind::Stress;
    // The contact number per particle (summary.json's `contacts`).
    let z = 2.0 * rep.contacts as f64 / st.kin.x.len() as f64;
    let sigma = st.config.sigma;
    let t0 = w.t0 - st.kin.time_start;
    p.update(strain, time, &|| {
        let inv = if averaging {
            (strain - w.strain0) / (time - t0) / sigma
        } else {
            f64::NAN
        };
        format!("inv_eta≈{inv:.3e} contacts={z:.2}")
    });
}

/// The final products, the last checkpoint (marked done) and the closing
/// line.
#[allow(clippy::too_many_arguments)]
fn finish<S: Scalar, N: Neighbours<S>>(
    mut st: RunState,
    sys: &mut System<S, Vec<S>>,
    cells: &mut N,
    outputs: &mut Outputs,
    out: &Path,
    (status, threads, say_checks): (Status, usize, bool),
    started: Instant,
    mut progress: Option<Progress>,
) -> Result<Status> {
    let final_energy = crate::dispatch::measure(sys, cells)?.energy.to_f64();
    let velocity = force_velocities(sys, st.config.d);
    outputs.last_frame(&mut st, &velocity)?;
    st.cursor.final_energy = Some(final_energy);
    st.cursor.done = true;
    checkpoint::save(out, &kind(st.scalar_name()), &st)?;
    let summary = summarize(&st, status, final_energy, threads);
    super::outputs::write_products(out, &st, &summary)?;
    log_session(out, started.elapsed().as_secs_f64(), &st, status, threads);
    let checks = serde_json::to_value(&summary)
        .map(|v| super::failed_checks(&v))
        .unwrap_or_default();
    if let Some(p) = progress.as_mut() {
        p.finish(&match status {
            Status::Jammed => format!(
                "jammed at strain {:.6}: a mechanically balanced state (summary in {})",
                summary.jammed_at_strain.unwrap_or(f64::NAN),
                out.display()
            ),
            _ => format!(
                "done: inv_eta = {} ± {} (summary in {})",
                fmt_opt(summary.inv_eta),
                fmt_opt(summary.inv_eta_err),
                out.display()
            ),
        });
    }
    // Said even with --quiet: the numbers above are not to be trusted as
    // they stand.
    if say_checks && !checks.is_empty() {
        eprintln!(
            "warning: this run's own checks failed: {}",
            checks.join("; ")
        );
    }
    Ok(status)
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.4e}"))
        .unwrap_or_else(|| "n/a".into())
}
