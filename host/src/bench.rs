//! `shearjam bench`: our Heun step against LAMMPS on the same work.
//!
//! The work is the one `benches/lammps/in.shear` gives LAMMPS: N bidisperse
//! harmonic disks at rho = 0.84, a fixed strain rate (1e-4 by default), dt =
//! 0.1, skin 0.3, one thread. Both codes relax a random start untimed (2000
//! steps, as the LAMMPS input does), then time a run of about `--seconds`.
//! The two are alternated `--repeat` times, since the machines are noisy, and
//! the medians and their ratio are printed. LAMMPS's figure is its own "Loop
//! time" of the timed run (one force evaluation per step, overdamped Euler
//! through `fix viscous`); ours is a whole Heun step (two force evaluations,
//! the integration and the observables of [`shearjam_kernel::StepReport`]).

use crate::error::RunError;
use crate::io::table::{self, Plain, Sci};
use crate::neighbours::{HostList, Layout};
use anyhow::{bail, Context, Result};
use rand_core::SeedableRng;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use shearjam_kernel::{
    bidisperse_radii, box_for_density, random_positions, Integrator, LeesEdwards, Params, Scalar,
    System, WORK_PER_PARTICLE,
};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

/// The LAMMPS input (a copy of the peer script's).
const LAMMPS_INPUT: &str = include_str!("../../benches/lammps/in.shear");

/// What `shearjam bench` times: every combination of the lists, each
/// checked by [`command`] before anything runs.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchOptions {
    /// Particle counts (16 to 4194304).
    pub n: Vec<usize>,
    /// Scalar types: `f64`, `f32`.
    pub scalar: Vec<String>,
    /// Force loops: `auto` (what a run of that N uses), `rows`, `half`.
    pub layout: Vec<String>,
    /// Thread counts of one run (rows only; 1 to 256).
    pub threads: Vec<usize>,
    /// Seconds per timed run, each code, each repeat ((0, 600]).
    pub seconds: f64,
    /// Times each measurement is repeated, alternating the codes (1 to 100).
    pub repeat: usize,
    /// Time step, both codes ((0, 0.5]).
    pub dt: f64,
    /// Strain rate, both codes ([-1, 1]).
    pub rate: f64,
    /// Also run LAMMPS, as `lmp`.
    pub lammps: bool,
    /// The LAMMPS executable.
    pub lmp: PathBuf,
    /// Write the measurements as CSV here.
    pub csv: Option<PathBuf>,
    /// Draw particle-steps/s against N (SVG and PNG) into this directory.
    pub plot: Option<PathBuf>,
}

/// One timed run.
#[derive(Clone, Debug)]
pub struct Timing {
    /// Particle-steps per second.
    pub rate: f64,
    /// Steps timed.
    pub steps: u64,
    /// Neighbour-list builds during the timed steps.
    pub builds: u64,
    /// Pairs in the list per particle at the end.
    pub pairs_per_particle: f64,
    /// Bytes of state, work and neighbour storage per particle.
    pub bytes_per_particle: f64,
    /// Useful pair terms over computed ones in the force loop.
    pub pair_efficiency: f64,
}

/// A relaxed system and its neighbour list.
pub type Bench<S> = (System<S, Vec<S>>, HostList<S>);

/// The median of a non-empty list.
fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let k = v.len();
    if k % 2 == 1 {
        v[k / 2]
    } else {
        0.5 * (v[k / 2 - 1] + v[k / 2])
    }
}

/// A relaxed sheared state of `n` disks at rho = 0.84 in the rate ensemble,
/// with its neighbour list: the random start and the untimed relaxation.
pub fn sheared_state<S: Scalar>(
    n: usize,
    rate: f64,
    dt: f64,
    relax_steps: u64,
    seed: u64,
) -> Result<Bench<S>> {
    let mut radius = vec![0.0f64; n];
    bidisperse_radii(&mut radius);
    let area: f64 = radius.iter().map(|r| std::f64::consts::PI * r * r).sum();
    let (lx, ly) = box_for_density(area, 0.84, 1.0);
    let g64 = LeesEdwards::new(lx, ly, 0.0)?;
    let (mut x, mut y) = (vec![0.0; n], vec![0.0; n]);
    random_positions(&mut Pcg64::seed_from_u64(seed), &g64, &mut x, &mut y);
    crate::neighbours::spatial_sort(lx, ly, &mut x, &mut y, &mut radius);
    let conv = |v: &[f64]| v.iter().map(|&a| S::from_f64(a)).collect::<Vec<S>>();
    let geom = LeesEdwards::new(S::from_f64(lx), S::from_f64(ly), S::zero())?;
    let mut sys = System::new(
        geom,
        Params::rate(S::from_f64(rate)),
        conv(&x),
        conv(&y),
        conv(&radius),
        vec![S::zero(); WORK_PER_PARTICLE * n],
    )?;
    let mut list = HostList::new(n, lx, ly, sys.cutoff().to_f64());
    let dt = S::from_f64(dt);
    for _ in 0..relax_steps {
        crate::dispatch::step(&mut sys, &mut list, dt, Integrator::Heun)
            .context("relaxing the random start")?;
    }
    Ok((sys, list))
}

/// One row of `bench --csv`'s table: one code's timings at one N.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BenchRow {
    /// Particles.
    pub n: usize,
    /// `f64` or `f32`.
    pub scalar: String,
    /// The force loop.
    pub layout: String,
    /// Threads of the one run.
    pub threads: usize,
    /// shearjam's median particle-steps per second over the repeats.
    pub shearjam_particle_steps_per_s: Sci,
    /// The slowest repeat's.
    pub shearjam_min: Sci,
    /// The fastest repeat's.
    pub shearjam_max: Sci,
    /// LAMMPS's median (empty without `--lammps`).
    pub lammps_particle_steps_per_s: Option<Sci>,
    /// Its slowest.
    pub lammps_min: Option<Sci>,
    /// Its fastest.
    pub lammps_max: Option<Sci>,
    /// shearjam's median over LAMMPS's.
    pub ratio: Option<Sci>,
    /// Bytes of the state and the neighbour list per particle.
    pub bytes_per_particle: Plain,
    /// Listed pairs per particle.
    pub pairs_per_particle: Plain,
    /// The neighbour list's pair efficiency.
    pub pair_efficiency: Plain,
    /// Neighbour-list builds over the repeats.
    pub builds: u64,
    /// Steps over the repeats.
    pub steps: u64,
}

/// How one code is timed: scalar type, force loop, threads.
#[derive(Clone, Debug, PartialEq)]
pub struct Variant {
    /// `f64` or `f32`.
    pub scalar: String,
    /// The force loop.
    pub layout: Layout,
    /// Threads of the one run.
    pub threads: usize,
}

impl Variant {
    /// Its label in the table and the plot.
    pub fn label(&self) -> String {
        format!("{} {} x{}", self.scalar, self.layout.name(), self.threads)
    }
}

/// Times about `seconds` of Heun steps on a relaxed state.
pub fn time_shearjam<S: Scalar>(
    n: usize,
    rate: f64,
    dt: f64,
    seconds: f64,
    layout: Layout,
    threads: usize,
) -> Result<Timing> {
    let (mut sys, relaxed) = sheared_state::<S>(n, rate, dt, 2000, 4_928_459)?;
    let (lx, ly) = (sys.geometry().lx().to_f64(), sys.geometry().ly().to_f64());
    let mut list = if relaxed.layout() == layout {
        relaxed
    } else {
        HostList::with_layout(n, lx, ly, sys.cutoff().to_f64(), layout)
    };
    list.set_pool(crate::neighbours::pool(threads)?);
    let dt = S::from_f64(dt);
    // A short probe sets the step count.
    let probe = Instant::now();
    let mut probe_steps = 0u64;
    while probe.elapsed().as_secs_f64() < 0.1 * seconds.min(1.0) || probe_steps < 5 {
        crate::dispatch::step(&mut sys, &mut list, dt, Integrator::Heun)?;
        probe_steps += 1;
    }
    let per_step = probe.elapsed().as_secs_f64() / probe_steps as f64;
    let steps = ((seconds / per_step).ceil() as u64).max(10);
    let builds0 = list.inner().builds();
    let t = Instant::now();
    for _ in 0..steps {
        crate::dispatch::step(&mut sys, &mut list, dt, Integrator::Heun)?;
    }
    let elapsed = t.elapsed().as_secs_f64();
    let state = (3 + WORK_PER_PARTICLE) * std::mem::size_of::<S>() * n;
    Ok(Timing {
        rate: n as f64 * steps as f64 / elapsed,
        steps,
        builds: list.inner().builds() - builds0,
        pairs_per_particle: list.inner().pairs() as f64 / n as f64,
        bytes_per_particle: (state + list.storage_bytes()) as f64 / n as f64,
        pair_efficiency: list.pair_efficiency(),
    })
}

/// The LAMMPS pair table for the three contact distances (as the peer
/// script's make_table.py writes it).
fn lammps_table() -> String {
    const NPTS: usize = 2000;
    const RLO: f64 = 1.0e-4;
    let mut s = String::from("# harmonic soft-disk repulsion V=(eps/2)(1-r/d)^2, eps=1\n\n");
    for (name, d) in [("SS", 1.0f64), ("SL", 1.2), ("LL", 1.4)] {
        let _ = writeln!(s, "{name}\nN {NPTS} R {RLO} {d}\n");
        for i in 0..NPTS {
            let r = RLO + (d - RLO) * i as f64 / (NPTS - 1) as f64;
            let x = 1.0 - r / d;
            let _ = writeln!(
                s,
                "{} {:.12e} {:.12e} {:.12e}",
                i + 1,
                r,
                0.5 * x * x,
                x / d
            );
        }
        s.push('\n');
    }
    s
}

/// Runs LAMMPS on the same work and returns its particle-steps per second
/// over the timed run (its own "Loop time").
pub fn time_lammps(lmp: &Path, n: usize, steps: u64, dt: f64, rate: f64) -> Result<f64> {
    let work = tempfile::tempdir().context("cannot make a scratch directory for LAMMPS")?;
    std::fs::write(work.path().join("disks.table"), lammps_table())?;
    std::fs::write(work.path().join("in.shear"), LAMMPS_INPUT)?;
    let out = Command::new(lmp)
        .current_dir(work.path())
        .args(["-in", "in.shear", "-log", "log.lammps", "-screen", "none"])
        .args(["-var", "N", &n.to_string()])
        .args(["-var", "nrun", &steps.to_string()])
        .args(["-var", "dt", &dt.to_string()])
        .args(["-var", "gdot", &rate.to_string()])
        .env("OMP_NUM_THREADS", "1")
        .output()
        .with_context(|| {
            format!(
                "cannot run LAMMPS as {} (install it, e.g. apt-get install lammps, or pass --lmp PATH)",
                lmp.display()
            )
        })?;
    let log = std::fs::read_to_string(work.path().join("log.lammps")).unwrap_or_default();
    if !out.status.success() {
        bail!(
            "LAMMPS failed ({}): {}",
            out.status,
            log.lines().rev().take(3).collect::<Vec<_>>().join(" / ")
        );
    }
    let line = log
        .lines()
        .rfind(|l| l.starts_with("Loop time of"))
        .context("no \"Loop time\" line in the LAMMPS log")?;
    // "Loop time of 0.859 on 1 procs for 10000 steps with 1024 atoms"
    let words: Vec<&str> = line.split_whitespace().collect();
    let loop_s: f64 = words
        .get(3)
        .and_then(|w| w.parse().ok())
        .context(line.to_string())?;
    let done: f64 = words
        .get(8)
        .and_then(|w| w.parse().ok())
        .context(line.to_string())?;
    Ok(n as f64 * done / loop_s)
}

/// The machine, in a few words (from /proc/cpuinfo where there is one).
pub fn machine() -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|c| {
            c.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string());
    format!("{model}, {}", crate::dispatch::isa())
}

/// The options' ranges, in the order of the flags: an input error naming
/// the first bad value and what is accepted. Returns the force loops asked
/// for (`None`: auto).
fn check(args: &BenchOptions) -> Result<Vec<Option<Layout>>> {
    for &n in &args.n {
        if !(16..=1 << 22).contains(&n) {
            return Err(RunError::Input(format!(
                "--n {n} is out of range: accepted 16 to 4194304"
            ))
            .into());
        }
    }
    for s in &args.scalar {
        if s != "f64" && s != "f32" {
            return Err(
                RunError::Input(format!("--scalar {s} is not accepted: f64 or f32")).into(),
            );
        }
    }
    let mut layouts = Vec::new();
    for l in &args.layout {
        layouts.push(match l.as_str() {
            "auto" => None,
            "rows" => Some(Layout::Rows),
            "half" => Some(Layout::Half),
            _ => {
                return Err(RunError::Input(format!(
                    "--layout {l} is not accepted: auto, rows or half"
                ))
                .into())
            }
        });
    }
    for &t in &args.threads {
        if !(1..=256).contains(&t) {
            return Err(RunError::Input(format!(
                "--threads {t} is out of range: accepted 1 to 256"
            ))
            .into());
        }
    }
    if !(args.seconds > 0.0 && args.seconds <= 600.0) {
        return Err(RunError::Input(format!(
            "--seconds {} is out of range: accepted (0, 600]",
            args.seconds
        ))
        .into());
    }
    if !(1..=100).contains(&args.repeat) {
        return Err(RunError::Input(format!(
            "--repeat {} is out of range: accepted 1 to 100",
            args.repeat
        ))
        .into());
    }
    if !(args.dt > 0.0 && args.dt <= 0.5) {
        return Err(RunError::Input(format!(
            "--dt {} is out of range: accepted (0, 0.5]",
            args.dt
        ))
        .into());
    }
    if args.rate.is_nan() || args.rate.abs() > 1.0 {
        return Err(RunError::Input(format!(
            "--rate {} is out of range: accepted [-1, 1]",
            args.rate
        ))
        .into());
    }
    Ok(layouts)
}

/// `shearjam bench`: checks the options, times every variant at every N
/// (and LAMMPS), prints the table and writes the CSV and the plot asked for.
pub fn command(args: &BenchOptions) -> Result<()> {
    let layouts = check(args)?;
    let variants_for = |n: usize| {
        let mut variants = Vec::new();
        for s in &args.scalar {
            for layout in &layouts {
                let layout = layout.unwrap_or_else(|| crate::neighbours::layout_for(n));
                for &threads in &args.threads {
                    let threads = if layout == Layout::Half { 1 } else { threads };
                    let v = Variant {
                        scalar: s.clone(),
                        layout,
                        threads,
                    };
                    if !variants.contains(&v) {
                        variants.push(v);
                    }
                }
            }
        }
        variants
    };
    crate::outln!(
        "shearjam bench: rho 0.84, harmonic, rate {:e}, dt {}, skin 0.3, {} repeats; {}",
        args.rate,
        args.dt,
        args.repeat,
        machine()
    )?;
    crate::outln!(
        "{:>8} {:>14} {:>14} {:>10} {:>14} {:>8} {:>10} {:>8} {:>6} {:>7}",
        "N",
        "code",
        "shearjam/s",
        "ns/step",
        "lammps/s",
        "ratio",
        "bytes/pt",
        "pairs/pt",
        "eff",
        "builds"
    )?;
    let mut csv: Vec<BenchRow> = Vec::new();
    let mut curves: Vec<crate::plot::Curve> = Vec::new();
    let mut lammps_curve = Vec::new();
    for &n in &args.n {
        let mut lammps_rates = Vec::new();
        let mut ours: Vec<(Variant, Vec<Timing>)> = variants_for(n)
            .into_iter()
            .map(|v| (v, Vec::new()))
            .collect();
        for _ in 0..args.repeat {
            let mut steps = 0;
            for (v, list) in ours.iter_mut() {
                let (layout, threads) = (v.layout, v.threads);
                let t = if v.scalar == "f32" {
                    time_shearjam::<f32>(n, args.rate, args.dt, args.seconds, layout, threads)?
                } else {
                    time_shearjam::<f64>(n, args.rate, args.dt, args.seconds, layout, threads)?
                };
                steps = steps.max(t.steps);
                list.push(t);
            }
            if args.lammps {
                // About as long as ours: LAMMPS is timed on steps / 3.
                let lsteps = (steps / 3).max(100);
                lammps_rates.push(time_lammps(&args.lmp, n, lsteps, args.dt, args.rate)?);
            }
        }
        let lammps = (!lammps_rates.is_empty()).then(|| median(lammps_rates.clone()));
        if let Some(l) = lammps {
            let lo = lammps_rates.iter().cloned().fold(f64::INFINITY, f64::min);
            let hi = lammps_rates.iter().cloned().fold(0.0, f64::max);
            lammps_curve.push((n as f64, l, lo, hi));
        }
        for (v, list) in &ours {
            let name = v.label();
            let rates: Vec<f64> = list.iter().map(|t| t.rate).collect();
            let ours = median(rates.clone());
            let lo = rates.iter().cloned().fold(f64::INFINITY, f64::min);
            let hi = rates.iter().cloned().fold(0.0, f64::max);
            let last = list.last().expect("repeat >= 1");
            let builds = list.iter().map(|t| t.builds).sum::<u64>();
            let steps = list.iter().map(|t| t.steps).sum::<u64>();
            let ratio = lammps.map(|l| ours / l);
            crate::outln!(
                "{:>8} {:>14} {:>14.4e} {:>10.2} {:>14} {:>8} {:>10.1} {:>8.2} {:>6.3} {:>7}",
                n,
                name,
                ours,
                1e9 / ours,
                lammps
                    .map(|l| format!("{l:.4e}"))
                    .unwrap_or_else(|| "-".into()),
                ratio
                    .map(|r| format!("{r:.2}"))
                    .unwrap_or_else(|| "-".into()),
                last.bytes_per_particle,
                last.pairs_per_particle,
                last.pair_efficiency,
                builds
            )?;
            let lrange = |f: fn(f64, f64) -> f64, init: f64| {
                (!lammps_rates.is_empty()).then(|| Sci(lammps_rates.iter().cloned().fold(init, f)))
            };
            csv.push(BenchRow {
                n,
                scalar: v.scalar.clone(),
                layout: v.layout.name().to_string(),
                threads: v.threads,
                shearjam_particle_steps_per_s: Sci(ours),
                shearjam_min: Sci(lo),
                shearjam_max: Sci(hi),
                lammps_particle_steps_per_s: lammps.map(Sci),
                lammps_min: lrange(f64::min, f64::INFINITY),
                lammps_max: lrange(f64::max, 0.0),
                ratio: ratio.map(Sci),
                bytes_per_particle: Plain(last.bytes_per_particle),
                pairs_per_particle: Plain(last.pairs_per_particle),
                pair_efficiency: Plain(last.pair_efficiency),
                builds,
                steps,
            });
            let label = format!("shearjam {name} (Heun)");
            match curves.iter_mut().find(|(l, _)| *l == label) {
                Some((_, c)) => c.push((n as f64, ours, lo, hi)),
                None => curves.push((label, vec![(n as f64, ours, lo, hi)])),
            }
        }
    }
    if !lammps_curve.is_empty() {
        curves.push(("LAMMPS (Euler, one force evaluation)".into(), lammps_curve));
    }
    if let Some(path) = &args.csv {
        std::fs::write(path, table::write_rows(&csv)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
        crate::outln!("wrote {}", path.display())?;
    }
    if let Some(dir) = &args.plot {
        let title = format!(
            "rho 0.84, rate {:e}, dt {}; {}",
            args.rate,
            args.dt,
            machine()
        );
        for f in crate::plot::plot_throughput(&curves, &title, dir)? {
            crate::outln!("wrote {}", f.display())?;
        }
    }
    Ok(())
}
