//! `shearjam aqs`: athermal quasistatic shear of a packing at fixed packing
//! fraction, the sigma -> 0 end of the stress ensemble's flow curves
//! (`docs/jamming.md`).
//!
//! This module owns the command: its validated options, the folder, the
//! loop over the strain steps with its checkpoints, the resume and the
//! stop on a signal. One strain step is [`protocol`] (the kernel's
//! Lees-Edwards geometry and FIRE); the files and the statistics are
//! [`outputs`].
//!
//! The checkpoint (`checkpoint`, kind `aqs/f64`, written every
//! `checkpoint_every` steps, at a signal and at the end) holds the protocol
//! and the whole state, rows included: `--resume DIR` continues to the same
//! bits as a shear never stopped, and `--resume DIR --strain S` extends a
//! finished one.

pub mod outputs;
pub mod protocol;

pub use protocol::{Protocol, Row, Shear};

use crate::checkpoint;
use crate::error::input;
use crate::run::Status;
use crate::signals::StopFlag;
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The fewest and most particles.
pub const N_RANGE: (usize, usize) = (16, 65536);

/// The most strain steps of one shear.
pub const MAX_STEPS: u64 = 100_000_000;

/// The checkpoint's kind.
pub const KIND: &str = "aqs/f64";

/// What `shearjam aqs` was asked.
#[derive(Clone, Debug)]
pub enum AqsOptions {
    /// A new shear into `out`.
    New {
        /// The output folder (new or empty).
        out: PathBuf,
        /// The protocol.
        protocol: Protocol,
        /// No progress lines.
        quiet: bool,
    },
    /// Continue the shear in `dir`, to `strain` if given.
    Resume {
        /// The folder.
        dir: PathBuf,
        /// A new total strain (at least the strain reached).
        strain: Option<f64>,
        /// No progress lines.
        quiet: bool,
    },
}

impl Default for Protocol {
    fn default() -> Self {
        Self {
            n: 256,
            phi: 0.86,
            seed: 1,
            dgamma: 1e-4,
            strain: 1.0,
            transient: 0.3,
            max_force: 1e-13,
            rms_force: 5e-14,
            max_steps: 2_000_000,
            checkpoint_every: 100,
        }
    }
}

/// Checks `v` is finite and in `[min, max]`.
fn in_range(flag: &str, v: f64, min: f64, max: f64) -> Result<()> {
    if v.is_finite() && v >= min && v <= max {
        Ok(())
    } else {
        Err(input(format!("{flag} {v}: accepted {min:e} to {max:e}")))
    }
}

impl Protocol {
    /// Checks every value; the first bad one is an input error naming its
    /// option, the value and the accepted range.
    pub fn validate(&self) -> Result<()> {
        if !(N_RANGE.0..=N_RANGE.1).contains(&self.n) {
            return Err(input(format!(
                "--n {}: accepted {} to {} particles",
                self.n, N_RANGE.0, N_RANGE.1
            )));
        }
        in_range("--phi", self.phi, 0.3, 0.95)?;
        in_range("--dgamma", self.dgamma, 1e-9, 0.1)?;
        self.validate_strain(0.0)?;
        in_range("--fmax", self.max_force, 1e-16, 1e-3)?;
        in_range("--frms", self.rms_force, 1e-16, 1e-3)?;
        if !(1..=1_000_000_000).contains(&self.max_steps) {
            return Err(input(format!(
                "--max-steps {}: accepted 1 to 1000000000",
                self.max_steps
            )));
        }
        if !(1..=MAX_STEPS).contains(&self.checkpoint_every) {
            return Err(input(format!(
                "--checkpoint-every {}: accepted 1 to {MAX_STEPS} strain steps",
                self.checkpoint_every
            )));
        }
        Ok(())
    }

    /// Checks the strain and the transient, the strain at least `reached`.
    fn validate_strain(&self, reached: f64) -> Result<()> {
        let most = MAX_STEPS as f64 * self.dgamma;
        if !(self.strain.is_finite()
            && self.strain >= self.dgamma
            && self.strain >= reached
            && self.strain <= most)
        {
            return Err(input(format!(
                "--strain {}: accepted {:e} (--dgamma{}) to {most:e} ({MAX_STEPS} steps)",
                self.strain,
                self.dgamma.max(reached),
                if reached > 0.0 {
                    ", and the strain reached"
                } else {
                    ""
                }
            )));
        }
        if !(self.transient.is_finite() && self.transient >= 0.0 && self.transient < self.strain) {
            return Err(input(format!(
                "--transient {}: accepted 0 to below --strain ({})",
                self.transient, self.strain
            )));
        }
        Ok(())
    }
}

/// The checkpoint's payload.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Saved {
    /// The protocol (its strain the target of the run that saved it).
    pub protocol: Protocol,
    /// The state.
    pub shear: Shear,
}

/// Runs `shearjam aqs`: a new shear or a resume, to the end or to a stop
/// request (then the state is checkpointed and the status is
/// [`Status::Interrupted`]).
///
/// # Errors
/// An input error for a bad option or folder (nothing written); a failure
/// of the kernel or of writing the files.
pub fn command(o: &AqsOptions, stop: &StopFlag) -> Result<Status> {
    match o {
        AqsOptions::New {
            out,
            protocol,
            quiet,
        } => {
            protocol.validate()?;
            if checkpoint::exists(out) || out.join(outputs::files::TABLE).exists() {
                return Err(input(format!(
                    "--out {}: the folder already holds a shear (continue it with `shearjam aqs --resume {}`, or name a new or empty folder)",
                    out.display(),
                    out.display()
                )));
            }
            crate::folder::require_new_or_empty(out, "--out")?;
            std::fs::create_dir_all(out)
                .with_context(|| format!("cannot create {}", out.display()))?;
            let _lock = crate::folder::lock_folder(out, "shearing a packing in this folder")?;
            let started = Instant::now();
            let shear = Shear::start(protocol)?;
            save(out, protocol, &shear)?;
            shear_to(out, protocol, shear, *quiet, stop, started)
        }
        AqsOptions::Resume { dir, strain, quiet } => {
            let shown = dir.display();
            if !dir.is_dir() {
                return Err(input(format!("--resume {shown}: no such folder")));
            }
            let _lock = crate::folder::lock_folder(dir, "shearing a packing in this folder")?;
            let loaded = checkpoint::load::<Saved>(dir, KIND)
                .map_err(|e| input(format!("--resume {shown}: {e}")))?;
            if let Some(w) = &loaded.warning {
                eprintln!("warning: {w}");
            }
            let Saved {
                mut protocol,
                shear,
            } = loaded.payload;
            protocol
                .validate()
                .map_err(|e| input(format!("--resume {shown}: the checkpoint's protocol: {e}")))?;
            if let Some(s) = strain {
                protocol.strain = *s;
                let reached = shear.step() as f64 * protocol.dgamma;
                protocol.validate_strain(reached)?;
            }
            shear_to(dir, &protocol, shear, *quiet, stop, Instant::now())
        }
    }
}

/// Writes the checkpoint of `shear` (after `aqs.csv`, which it covers).
fn save(dir: &Path, p: &Protocol, shear: &Shear) -> Result<()> {
    outputs::write_table(dir, shear)?;
    checkpoint::save(
        dir,
        KIND,
        &Saved {
            protocol: p.clone(),
            shear: shear.clone(),
        },
    )
    .map_err(anyhow::Error::from)
}

/// Steps `shear` to `p`'s strain, checkpointing every `checkpoint_every`
/// steps, then writes the outputs; a stop request checkpoints and returns
/// [`Status::Interrupted`].
fn shear_to(
    dir: &Path,
    p: &Protocol,
    mut shear: Shear,
    quiet: bool,
    stop: &StopFlag,
    started: Instant,
) -> Result<Status> {
    let total = p.steps();
    while shear.step() < total {
        if stop.requested() {
            save(dir, p, &shear)?;
            eprintln!(
                "stopped by {} at strain step {} of {total}: checkpoint written; continue with `shearjam aqs --resume {}`",
                stop.signal_name().unwrap_or("a stop request"),
                shear.step(),
                dir.display()
            );
            return Ok(Status::Interrupted);
        }
        let row = shear.advance(p)?;
        let k = row.step;
        if k % p.checkpoint_every == 0 && k < total {
            if !quiet {
                eprintln!(
                    "strain {:.4} ({k}/{total} steps): p_xy = {:.4e}, pressure = {:.4e}, {} FIRE steps ({:.1} s)",
                    row.strain,
                    row.p_xy,
                    row.pressure,
                    row.fire_steps,
                    started.elapsed().as_secs_f64()
                );
            }
            save(dir, p, &shear)?;
        }
    }
    save(dir, p, &shear)?;
    let s = outputs::write_all(dir, p, &shear, started.elapsed().as_secs_f64())?;
    let y = s.yield_stress.as_ref();
    crate::outln!(
        "strain {:.4} in {} steps: yield stress (mean p_xy after strain {}) = {} ± {}, pressure = {}, {} stress drops after the transient",
        s.strain,
        s.steps,
        p.transient,
        y.map_or("-".into(), |m| format!("{:.5e}", m.mean)),
        y.and_then(|m| m.error).map_or("-".into(), |e| format!("{e:.2e}")),
        s.pressure.as_ref().map_or("-".into(), |m| format!("{:.5e}", m.mean)),
        s.drops.steady_stress_drops
    )?;
    crate::outln!("wrote {}", dir.display())?;
    Ok(Status::Done)
}
