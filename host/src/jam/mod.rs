//! `shearjam jam`: jammed packings by the compression protocol of O'Hern et
//! al. (PRE 68, 011306, 2003), many seeds and sizes in one command, with the
//! distribution of phi_J and the scaling above it (`docs/jamming.md`).
//!
//! This module owns the command: its validated options, the folder, the
//! parallel loop over the packings and what it prints. The protocol for one
//! packing is [`protocol`] (the kernel's FIRE does the minimising); the
//! files and the statistics are [`outputs`].

pub mod outputs;
pub mod protocol;

pub use protocol::{jam, Packing, Protocol, State};

use crate::error::input;
use anyhow::{Context, Result};
use rayon::prelude::*;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The fewest and most particles a packing may have.
pub const N_RANGE: (usize, usize) = (16, 65536);

/// Everything `shearjam jam` was asked, before validation.
#[derive(Clone, Debug)]
pub struct JamOptions {
    /// The output folder (new or empty).
    pub out: PathBuf,
    /// The sizes.
    pub n: Vec<usize>,
    /// Packings per size.
    pub seeds: u64,
    /// The first seed (the others follow it).
    pub first_seed: u64,
    /// The protocol.
    pub protocol: Protocol,
    /// Worker threads (`None`: all cores).
    pub jobs: Option<usize>,
    /// No progress lines on stderr.
    pub quiet: bool,
}

/// The default `phi - phi_J` values measured above jamming.
pub const DEFAULT_ABOVE: [f64; 5] = [1e-4, 3e-4, 1e-3, 3e-3, 1e-2];

impl Default for Protocol {
    fn default() -> Self {
        Self {
            phi_start: 0.80,
            dphi: 1e-2,
            u_low: 1e-16,
            u_high: 2e-16,
            max_force: 1e-13,
            rms_force: 5e-14,
            max_steps: 2_000_000,
            max_trials: 200,
            above: DEFAULT_ABOVE.to_vec(),
        }
    }
}

/// Checks `v` is finite and in `[min, max]`; an input error naming `flag`
/// with the value and the range otherwise.
fn in_range(flag: &str, v: f64, min: f64, max: f64) -> Result<()> {
    if v.is_finite() && v >= min && v <= max {
        Ok(())
    } else {
        Err(input(format!("{flag} {v}: accepted {min:e} to {max:e}")))
    }
}

impl JamOptions {
    /// Checks every option; the first bad one is an input error naming it,
    /// its value and the accepted range.
    pub fn validate(&self) -> Result<()> {
        let p = &self.protocol;
        if self.n.is_empty() {
            return Err(input("--n: give at least one particle count"));
        }
        for &n in &self.n {
            if !(N_RANGE.0..=N_RANGE.1).contains(&n) {
                return Err(input(format!(
                    "--n {n}: accepted {} to {} particles",
                    N_RANGE.0, N_RANGE.1
                )));
            }
        }
        if !(1..=100_000).contains(&self.seeds) {
            return Err(input(format!(
                "--seeds {}: accepted 1 to 100000 packings per size",
                self.seeds
            )));
        }
        if self.first_seed.checked_add(self.seeds).is_none() {
            return Err(input(format!(
                "--seed {}: the seeds would pass 2^64",
                self.first_seed
            )));
        }
        in_range("--phi-start", p.phi_start, 0.3, 0.95)?;
        in_range("--dphi", p.dphi, 1e-9, 0.1)?;
        in_range("--u-low", p.u_low, 1e-30, 1e-4)?;
        if !(p.u_high.is_finite() && p.u_high > p.u_low && p.u_high <= 1e-3) {
            return Err(input(format!(
                "--u-high {}: accepted above --u-low ({:e}) up to 1e-3",
                p.u_high, p.u_low
            )));
        }
        in_range("--fmax", p.max_force, 1e-16, 1e-3)?;
        in_range("--frms", p.rms_force, 1e-16, 1e-3)?;
        if !(1..=1_000_000_000).contains(&p.max_steps) {
            return Err(input(format!(
                "--max-steps {}: accepted 1 to 1000000000",
                p.max_steps
            )));
        }
        if !(1..=10_000).contains(&p.max_trials) {
            return Err(input(format!(
                "--max-trials {}: accepted 1 to 10000",
                p.max_trials
            )));
        }
        for &d in &p.above {
            in_range("--above", d, 1e-9, 0.2)?;
        }
        if let Some(j) = self.jobs {
            if !(1..=crate::run::MAX_THREADS).contains(&j) {
                return Err(input(format!(
                    "--jobs {j}: accepted 1 to {}",
                    crate::run::MAX_THREADS
                )));
            }
        }
        Ok(())
    }

    /// The seeds of every size.
    pub fn seed_list(&self) -> Vec<u64> {
        (self.first_seed..self.first_seed + self.seeds).collect()
    }
}

/// Runs `shearjam jam`: checks the options and the folder (bad input writes
/// nothing), jams every (N, seed) on `jobs` threads, writes the folder and
/// prints the phi_J table.
///
/// # Errors
/// An input error for a bad option or folder; a failure writing the files.
pub fn command(o: &JamOptions) -> Result<()> {
    o.validate()?;
    crate::folder::require_new_or_empty(&o.out, "--out")?;
    std::fs::create_dir_all(&o.out)
        .with_context(|| format!("cannot create {}", o.out.display()))?;
    let _lock = crate::folder::lock_folder(&o.out, "jamming packings into this folder")?;
    let seeds = o.seed_list();
    let mut ns = o.n.clone();
    ns.sort_unstable();
    ns.dedup();
    let tasks: Vec<(usize, u64)> = ns
        .iter()
        .flat_map(|&n| seeds.iter().map(move |&s| (n, s)))
        .collect();
    let jobs = o
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |c| c.get()));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .thread_name(|i| format!("shearjam-jam-{i}"))
        .build()
        .map_err(|e| anyhow::anyhow!("cannot start the worker threads: {e}"))?;
    let done = AtomicUsize::new(0);
    let started = std::time::Instant::now();
    let total = tasks.len();
    let packings: Vec<Packing> = pool.install(|| {
        tasks
            .par_iter()
            .map(|&(n, seed)| {
                let p = jam(&o.protocol, n, seed)
                    .with_context(|| format!("N = {n}, seed {seed}"))?;
                let k = done.fetch_add(1, Ordering::Relaxed) + 1;
                if !o.quiet {
                    eprintln!(
                        "[{k}/{total}] N = {n} seed {seed}: {} phi_J = {:.8} U/N = {:.3e} z' = {:.3} ({} minimisations, {} FIRE steps, {:.1} s)",
                        if p.found { "" } else { "NOT FOUND" },
                        p.jammed.phi,
                        p.jammed.u_per_particle,
                        p.jammed.z_backbone,
                        p.trials,
                        p.steps,
                        started.elapsed().as_secs_f64()
                    );
                }
                Ok(p)
            })
            .collect::<Result<Vec<_>>>()
    })?;
    let record = outputs::ProtocolRecord::of(&o.protocol, &ns, &seeds);
    let summary = outputs::summarise(&packings, &ns, record);
    outputs::write_all(&o.out, &packings, &ns, &summary)?;
    crate::io::stdout::text(&render(&summary))?;
    crate::outln!(
        "wrote {} ({} packings, {:.1} s)",
        o.out.display(),
        packings.len(),
        started.elapsed().as_secs_f64()
    )?;
    Ok(())
}

/// The table printed at the end: phi_J per N, the fits, the literature.
pub fn render(s: &outputs::Summary) -> String {
    let mut t = String::from(
        "     N  found  phi_J mean   std       stderr    z'(phi_J)  rattlers  p exponent      dz exponent\n",
    );
    for z in &s.sizes {
        let m = z.phi_j;
        let fit = |f: Option<outputs::PowerLaw>| {
            f.map_or("-".to_string(), |f| {
                format!("{:.3} ± {:.3}", f.exponent, f.exponent_err)
            })
        };
        t.push_str(&format!(
            "{:>6}  {:>5}  {}  {}  {}  {}  {}\n",
            z.n,
            format!("{}/{}", z.found, z.packings),
            m.map_or("-".into(), |m| format!(
                "{:.5}     {:.2e}  {:.2e}",
                m.mean, m.std, m.stderr
            )),
            z.z_backbone
                .map_or("-".into(), |m| format!("{:.4}    ", m.mean)),
            z.rattler_fraction
                .map_or("-".into(), |m| format!("{:.3}   ", m.mean)),
            fit(z.pressure_fit),
            fit(z.dz_fit),
        ));
    }
    if let Some(l) = s.phi_inf_from_width {
        t.push_str(&format!(
            "large-N phi_J (mean = phi_inf + c std over N): {:.4} ± {:.4}\n",
            l.intercept, l.intercept_err
        ));
    }
    if let Some(w) = s.width_fit {
        t.push_str(&format!(
            "width std(phi_J) ~ N^-Omega: Omega = {:.3} ± {:.3}\n",
            w.exponent, w.exponent_err
        ));
    }
    t.push_str(&format!(
        "literature: phi_J -> {} as N grows ({})\n",
        s.phi_j_literature, s.literature
    ));
    t
}
