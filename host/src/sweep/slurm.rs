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
    /// A task stopped by its time limit resubmits itself (the same script,
    /// its own array index) instead of only saying how to continue.
    pub resubmit: bool,
}

/// The name of the script `sweep slurm` also writes into the sweep folder:
/// the continuation command resubmits it.
pub const SCRIPT: &str = "sweep.sbatch";

/// The file in `DIR` where a task stopped by its time limit writes the
/// command that continues it (one line per stopped task; `DIR/logs` holds
/// Slurm's own logs only).
pub const CONTINUE: &str = "continue.sh";

/// Set in the script's environment by `sweep slurm --resubmit`.
pub const RESUBMIT_ENV: &str = "SHEARJAM_RESUBMIT";

/// The exact command that continues array task `task` of the sweep in `dir`
/// (absolute): the same script, submitted for that index alone (`--array` on
/// the command line overrides the script's own).
pub fn continue_command(dir: &Path, task: &str) -> String {
    format!(
        "sbatch --array={task} '{}'",
        dir.join(SCRIPT).to_string_lossy()
    )
}

/// After a `sweep run` inside Slurm array task `task` stopped on a signal
/// (the time limit's SIGUSR1) with points checkpointed: appends the command
/// that continues the task to `DIR/continue.sh`, and, when the script
/// was made with `--resubmit`, runs it. Returns a line for stderr: the
/// command, and whether it was submitted.
pub fn after_stop(dir: &Path, task: &str, resubmit: bool) -> String {
    let abs = fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf());
    let cmd = continue_command(&abs, task);
    let path = abs.join(CONTINUE);
    let wrote = {
        use std::io::Write;
        crate::io::own_files::open(&path, fs::OpenOptions::new().create(true).append(true))
            .and_then(|mut f| f.write_all(format!("{cmd}\n").as_bytes()))
            .is_ok()
    };
    let wrote = if wrote {
        format!(" (also in {})", path.display())
    } else {
        String::new()
    };
    if !resubmit {
        return format!(
            "[sweep] stopped before the time limit; continue this task with: {cmd}{wrote}"
        );
    }
    let task_ok = task.chars().all(|c| c.is_ascii_digit());
    let status = task_ok.then(|| {
        std::process::Command::new("sbatch")
            .arg(format!("--array={task}"))
            .arg(abs.join(SCRIPT))
            .stdin(std::process::Stdio::null())
            .status()
    });
    match status {
        Some(Ok(st)) if st.success() => {
            format!("[sweep] stopped before the time limit; resubmitted: {cmd}{wrote}")
        }
        Some(Ok(st)) => format!(
            "[sweep] stopped before the time limit; resubmitting failed ({st}): continue with: {cmd}{wrote}"
        ),
        Some(Err(e)) => format!(
            "[sweep] stopped before the time limit; cannot run sbatch ({e}): continue with: {cmd}{wrote}"
        ),
        None => format!("[sweep] SLURM_ARRAY_TASK_ID {task:?} is not an index: continue with: {cmd}{wrote}"),
    }
}

/// Seconds before the time limit at which Slurm sends SIGUSR1.
pub const SIGNAL_LEAD_S: u32 = 300;

/// The most points one array task runs at once (one CPU each: the
/// `--cpus-per-task` of the script; a node has no more).
pub const MAX_POINTS_PER_TASK: usize = 256;

/// Whether `t` is one of sbatch's `--time` forms: `M`, `M:S`, `H:M:S`,
/// `D-H`, `D-H:M` or `D-H:M:S`, each field digits, the minutes and seconds
/// after the first field below 60. Only the characters used to be checked,
/// so `-1`, `::` or `1:2:3:4` went into the script and sbatch refused it.
fn is_slurm_time(t: &str) -> bool {
    let digits = |f: &str| !f.is_empty() && f.len() <= 9 && f.bytes().all(|b| b.is_ascii_digit());
    let below_60 = |f: &str| digits(f) && f.parse::<u32>().is_ok_and(|x| x < 60);
    let (days, rest) = match t.split_once('-') {
        Some((d, r)) => (Some(d), r),
        None => (None, t),
    };
    if days.is_some_and(|d| !digits(d)) {
        return false;
    }
    let f: Vec<&str> = rest.split(':').collect();
    match (days.is_some(), f.as_slice()) {
        // M, M:S, H:M:S
        (false, [m]) => digits(m),
        (false, [m, s]) => digits(m) && below_60(s),
        (_, [h, m, s]) => digits(h) && below_60(m) && below_60(s),
        // D-H, D-H:M
        (true, [h]) => digits(h),
        (true, [h, m]) => digits(h) && below_60(m),
        _ => false,
    }
}

/// The sbatch script that runs the plan in `dir` as a job array. Creates
/// `dir/logs` (Slurm does not create the output folder, and a job whose
/// output folder is missing fails without a word) and writes the script to
/// `dir/sweep.sbatch` too (what a continuation resubmits).
pub fn slurm_script(dir: &Path, opts: &SlurmOptions) -> Result<String> {
    let entries = read_manifest(dir)?;
    let m = entries.len();
    if m == 0 {
        return Err(input(format!("{}: the plan has no points", dir.display())));
    }
    if opts.throttle == 0 {
        return Err(input("--throttle 0: expected at least 1"));
    }
    if !(1..=MAX_POINTS_PER_TASK).contains(&opts.points_per_task) {
        return Err(input(format!(
            "--points-per-task {}: accepted 1 to {MAX_POINTS_PER_TASK} (each point of a task gets a CPU of it: --cpus-per-task)",
            opts.points_per_task
        )));
    }
    if !is_slurm_time(&opts.time) {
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
    let exe = crate::program::program().context("the path of this program")?;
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
    if opts.resubmit {
        let _ = writeln!(
            s,
            "# A task stopped by the time limit resubmits itself: {}",
            continue_command(&abs, "$SLURM_ARRAY_TASK_ID")
        );
        let _ = writeln!(s, "export {RESUBMIT_ENV}=1");
    } else {
        let _ = writeln!(
            s,
            "# A task stopped by the time limit writes the command that continues it to {d}/{CONTINUE}"
        );
    }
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
    fs::write(abs.join(SCRIPT), &s).with_context(|| format!("cannot write {}/{SCRIPT}", d))?;
    Ok(s)
}
