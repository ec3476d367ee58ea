//! The Slurm script: `shearjam sweep slurm`.
//!
//! This module owns the sbatch script of a job array over a plan's points
//! (one point, or a shard of several, per array task), with the signal that
//! makes the running points checkpoint before the time limit, and the checks
//! of its options and of the paths that `#SBATCH` lines can carry.

use super::manifest::{names, read_manifest};
use crate::error::input;
use anyhow::{Context, Result};
use std::fmt::Write as _;
use std::fs;
use std::path::Path;

/// Options of `shearjam sweep slurm`.
#[derive(Clone, Debug)]
pub struct SlurmOptions {
    /// `--time` of each array task.
    pub time: String,
    /// Most array tasks running at once.
    pub throttle: usize,
    /// Points per array task (run in parallel on that many cores).
    pub points_per_task: usize,
    /// Partition, if any.
    pub partition: Option<String>,
}

/// Seconds before the time limit at which Slurm sends SIGUSR1.
pub const SIGNAL_LEAD_S: u32 = 300;

/// The sbatch script that runs the plan in `dir` as a job array. Creates
/// `dir/logs` (Slurm does not create the output folder, and a job whose
/// output folder is missing fails without a word).
pub fn slurm_script(dir: &Path, opts: &SlurmOptions) -> Result<String> {
    let entries = read_manifest(dir)?;
    let m = entries.len();
    if m == 0 {
        return Err(input(format!("{}: the plan has no points", dir.display())));
    }
    if opts.throttle == 0 {
        return Err(input("--throttle 0: expected at least 1"));
    }
    if opts.points_per_task == 0 {
        return Err(input("--points-per-task 0: expected at least 1"));
    }
    if opts.time.is_empty()
        || !opts
            .time
            .chars()
            .all(|c| c.is_ascii_digit() || c == ':' || c == '-')
    {
        return Err(input(format!(
            "--time {:?}: expected a Slurm time such as 24:00:00, 1-00:00:00 or 90",
            opts.time
        )));
    }
    if let Some(p) = &opts.partition {
        if p.is_empty()
            || !p
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "_-.,".contains(c))
        {
            return Err(input(format!("--partition {p:?}: not a partition name")));
        }
    }
    let abs = fs::canonicalize(dir).with_context(|| format!("{}", dir.display()))?;
    let d = abs.to_string_lossy().into_owned();
    if d.contains(|c: char| c.is_whitespace() || c == '\'' || c == '"' || c == '%' || c == '\\') {
        return Err(input(format!(
            "{d}: the path has whitespace, quotes, % or backslashes, which #SBATCH lines cannot carry; move the sweep"
        )));
    }
    let exe = std::env::current_exe().context("the path of this program")?;
    let exe = fs::canonicalize(&exe).unwrap_or(exe);
    let exe = exe.to_string_lossy().into_owned();
    fs::create_dir_all(abs.join(names::LOGS))
        .with_context(|| format!("cannot create {}/{}", d, names::LOGS))?;
    let ppt = opts.points_per_task;
    let tasks = m.div_ceil(ppt);
    let name: String = abs
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    let mut s = String::new();
    let _ = writeln!(s, "#!/bin/bash");
    let _ = writeln!(
        s,
        "# shearjam sweep of {m} points in {d}: {tasks} array task(s) of up to {ppt} point(s)."
    );
    let _ = writeln!(
        s,
        "# Submit: sbatch THIS_FILE. Resubmit it to continue: complete points are skipped,"
    );
    let _ = writeln!(
        s,
        "# checkpointed ones resume. SIGUSR1 {SIGNAL_LEAD_S} s before the limit makes the points checkpoint."
    );
    if tasks > 1001 {
        let _ = writeln!(
            s,
            "# NOTE: {tasks} tasks exceed Slurm's default MaxArraySize (1001): raise --points-per-task."
        );
    }
    let _ = writeln!(s, "#SBATCH --job-name=shearjam-{name}");
    let _ = writeln!(s, "#SBATCH --array=0-{}%{}", tasks - 1, opts.throttle);
    let _ = writeln!(s, "#SBATCH --time={}", opts.time);
    let _ = writeln!(s, "#SBATCH --ntasks=1");
    let _ = writeln!(s, "#SBATCH --cpus-per-task={ppt}");
    let _ = writeln!(s, "#SBATCH --signal=B:USR1@{SIGNAL_LEAD_S}");
    let _ = writeln!(s, "#SBATCH --output={d}/{}/%A_%a.out", names::LOGS);
    if let Some(p) = &opts.partition {
        let _ = writeln!(s, "#SBATCH --partition={p}");
    }
    let _ = writeln!(s, "cd '{d}' || exit 1");
    let _ = writeln!(
        s,
        "# exec: the program itself must be the batch step's process to get SIGUSR1."
    );
    if ppt == 1 {
        let _ = writeln!(
            s,
            "exec '{exe}' sweep run '{d}' --index \"$SLURM_ARRAY_TASK_ID\" --jobs 1"
        );
    } else {
        let _ = writeln!(
            s,
            "exec '{exe}' sweep run '{d}' --shard \"$SLURM_ARRAY_TASK_ID/{tasks}\" --jobs {ppt}"
        );
    }
    Ok(s)
}
