//! The executor: `shearjam sweep run` and `shearjam sweep status`.
//!
//! This module owns running the selected points that are not complete (all
//! of them, one `--index`, or one `--shard I/K`) on a rayon pool through the
//! same code as `shearjam run` ([`run::start`] / [`run::resume`]); the
//! per-point advisory lock (`flock` on the folder `points/<id>/`) that keeps two
//! processes off one point; the `failed` record of a point whose attempt
//! failed; a point's state as judged from its files; and the outcome of a
//! sweep run ([`RunReport`], [`SweepOutcome`]), which the command line turns
//! into an exit code.

use super::manifest::{names, point_dir, read_manifest, PlanSums};
use crate::checkpoint::{self, write_atomic};
use crate::error::{self, input};
use crate::run::{self, files, RunOptions, Status};
use crate::signals::StopFlag;
use anyhow::{Context, Result};
use std::fmt::Write as _;
use std::fs;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// Where a point stands, judged from its files.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PointState {
    /// `summary.json` exists with status `done`.
    Done,
    /// `summary.json` exists with status `jammed`.
    Jammed,
    /// Another process holds its lock now.
    Running,
    /// It has a checkpoint and nobody runs it: the next `sweep run` resumes it.
    Checkpointed,
    /// Its last attempt failed (the error is in `failed`).
    Failed(String),
    /// Nothing yet.
    NotStarted,
}

/// Whether the point in `pdir` is complete: its own checkpoint says the
/// run is done for the `config.toml` there, and its `summary.json` reads
/// and agrees ([`run::finished_in`]). A missing, garbage or cut summary is
/// not (the next `sweep run` resumes the point, which writes it again from
/// the checkpoint); nor is a summary with no checkpoint behind it.
pub fn is_complete(pdir: &Path) -> bool {
    run::finished_in(pdir).is_some()
}

/// The state of one point.
pub fn point_state(pdir: &Path) -> PointState {
    match run::finished_in(pdir) {
        Some(Status::Jammed) => return PointState::Jammed,
        Some(_) => return PointState::Done,
        None => {}
    }
    if let Ok(None) = crate::folder::Lock::try_acquire(pdir) {
        return PointState::Running;
    }
    // Otherwise we got it, so nobody runs the point; dropped at once.
    if let Ok(text) = crate::io::bounded::read_regular_text(
        &pdir.join(names::FAILED),
        crate::io::bounded::MAX_TEXT_BYTES,
    ) {
        return PointState::Failed(text.lines().next().unwrap_or("").to_owned());
    }
    if checkpoint::exists(pdir) {
        PointState::Checkpointed
    } else {
        PointState::NotStarted
    }
}

/// Which points a `sweep run` takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Selection {
    /// Every point.
    All,
    /// One point.
    Index(usize),
    /// Points `i` with `i % k == shard` (`--shard SHARD/K`).
    Shard {
        /// This shard, `0 <= shard < k`.
        shard: usize,
        /// Number of shards.
        k: usize,
    },
}

impl Selection {
    /// The indices of a plan of `m` points this selection takes.
    pub fn indices(self, m: usize) -> Result<Vec<usize>> {
        match self {
            Selection::All => Ok((0..m).collect()),
            Selection::Index(i) if i < m => Ok(vec![i]),
            Selection::Index(i) => Err(input(format!(
                "--index {i}: the plan has {m} points (indices 0 to {})",
                m.saturating_sub(1)
            ))),
            Selection::Shard { shard, k } if k > 0 && shard < k => {
                Ok((0..m).filter(|i| i % k == shard).collect())
            }
            Selection::Shard { shard, k } => Err(input(format!(
                "--shard {shard}/{k}: expected I/K with 0 <= I < K"
            ))),
        }
    }
}

/// Parses `I/K`.
pub fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let bad = || format!("{s:?}: expected I/K, e.g. 0/4 (shard I of K, 0 <= I < K)");
    let (i, k) = s.split_once('/').ok_or_else(bad)?;
    let (i, k): (usize, usize) = (
        i.trim().parse().map_err(|_| bad())?,
        k.trim().parse().map_err(|_| bad())?,
    );
    if k == 0 || i >= k {
        return Err(bad());
    }
    Ok((i, k))
}

/// How `sweep run` ended.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RunReport {
    /// Points selected.
    pub selected: usize,
    /// Complete before this run started.
    pub already: usize,
    /// Finished by this run.
    pub finished: usize,
    /// Of those, points whose own checks failed (error bar not converged,
    /// not stationary, unstable dt; `run::failed_checks`).
    pub failed_checks: usize,
    /// Failed (recorded in their `failed` files).
    pub failed: usize,
    /// Checkpointed on the stop signal.
    pub interrupted: usize,
    /// Not started because of the stop signal.
    pub not_started: usize,
    /// Run by another process at the time (locked).
    pub busy: usize,
}

/// What a `sweep run` came to, most serious first (the command line maps it
/// to an exit code).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SweepOutcome {
    /// Some point failed (its error is in its `failed` file); the others ran.
    Failed,
    /// The stop signal left points checkpointed or not started: run the same
    /// command again to continue.
    Interrupted,
    /// Nothing failed or stopped, but some points were skipped because
    /// another process was running them (that process finishes them).
    BusyElsewhere,
    /// Every selected point is complete.
    Complete,
}

impl RunReport {
    /// The outcome: failed if a point failed, else interrupted if the stop
    /// signal left points unfinished, else busy elsewhere if another process
    /// held some, else complete.
    pub fn outcome(&self) -> SweepOutcome {
        if self.failed > 0 {
            SweepOutcome::Failed
        } else if self.interrupted + self.not_started > 0 {
            SweepOutcome::Interrupted
        } else if self.busy > 0 {
            SweepOutcome::BusyElsewhere
        } else {
            SweepOutcome::Complete
        }
    }
}

enum Outcome {
    Finished(Status),
    Interrupted,
    Failed(String),
    AlreadyComplete,
    Busy,
}

/// The error on one line, line breaks and all (for `failed` and the log).
fn one_line_error(e: &anyhow::Error) -> String {
    error::one_line(e).replace(['\n', '\r'], " ")
}

fn run_point(pdir: &Path, threads: usize, stop: &StopFlag, resume_line: &dyn Fn(bool)) -> Outcome {
    let _lock = match crate::folder::Lock::try_acquire(pdir) {
        Ok(Some(l)) => Some(l),
        Ok(None) => return Outcome::Busy,
        Err(e) => {
            eprintln!(
                "warning: cannot lock {} ({e}); running it without a lock",
                pdir.join(names::LOCK).display()
            );
            None
        }
    };
    // Another process may have finished it since we looked.
    if is_complete(pdir) {
        return Outcome::AlreadyComplete;
    }
    let _ = fs::remove_file(pdir.join(names::FAILED));
    let opts = RunOptions {
        allow_unstable: false,
        quiet: true,
        allow_long: false,
        threads: Some(threads),
        // This process holds the point's lock (above).
        locked: true,
    };
    let resume = checkpoint::exists(pdir);
    resume_line(resume);
    // Without a checkpoint the resume starts the point from its config.toml.
    let attempt = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        run::resume(pdir, &opts, stop)
    }));
    let result = match attempt {
        Ok(r) => r,
        Err(panic) => {
            let msg = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(anyhow::anyhow!("the run panicked: {msg}"))
        }
    };
    match result {
        Ok(Status::Interrupted) => Outcome::Interrupted,
        Ok(s) => Outcome::Finished(s),
        Err(e) => {
            let msg = one_line_error(&e);
            let _ = write_atomic(&pdir.join(names::FAILED), format!("{msg}\n").as_bytes());
            Outcome::Failed(msg)
        }
    }
}

fn summary_json(pdir: &Path) -> Option<serde_json::Value> {
    let text = crate::io::bounded::read_regular_text(
        &pdir.join(files::SUMMARY),
        crate::io::bounded::MAX_TEXT_BYTES,
    )
    .ok()?;
    serde_json::from_str(&text).ok()
}

/// Runs the selected points of the plan in `dir` that are not complete, on
/// `jobs` worker threads, printing one line per point started and finished.
/// A stop request makes every running point checkpoint and starts no more.
pub fn run(dir: &Path, selection: Selection, jobs: usize, stop: &StopFlag) -> Result<RunReport> {
    let entries = read_manifest(dir)?;
    let selected = selection.indices(entries.len())?;
    if !(1..=crate::run::MAX_THREADS).contains(&jobs) {
        return Err(input(format!(
            "--jobs {jobs}: accepted 1 to {} (points run at once, each on a thread of its own)",
            crate::run::MAX_THREADS
        )));
    }
    let mut report = RunReport {
        selected: selected.len(),
        ..RunReport::default()
    };
    let mut queue = Vec::new();
    let sums = PlanSums::read(dir)?;
    for &i in &selected {
        let e = &entries[i];
        let pdir = point_dir(dir, e);
        if !pdir.join(files::CONFIG).exists() {
            return Err(input(format!(
                "{}: no {} (the plan is incomplete: plan it again)",
                pdir.display(),
                files::CONFIG
            )));
        }
        sums.check(dir, e)?;
        if is_complete(&pdir) {
            report.already += 1;
        } else {
            queue.push(e.clone());
        }
    }
    let m = entries.len();
    let which = match selection {
        Selection::All => "all".to_owned(),
        Selection::Index(i) => format!("index {i}"),
        Selection::Shard { shard, k } => format!("shard {shard}/{k}"),
    };
    let threads = jobs.min(queue.len());
    // What the points running at once leave free, for each point's own
    // force threads (used from N = 16384; the bits do not depend on it).
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
    let point_threads = (cores / threads.max(1)).max(1);
    crate::outln!(
        "[sweep] {}: {which}: {} of {m} points, {} complete, {} to run{}",
        dir.display(),
        selected.len(),
        report.already,
        queue.len(),
        if threads > 0 {
            format!(" on {threads} thread(s)")
        } else {
            String::new()
        }
    )?;
    if crate::io::stdout::closed() {
        // The reader has gone before the first point: stop as on SIGTERM.
        stop.request();
    }
    if queue.is_empty() {
        return Ok(report);
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(|i| format!("shearjam-sweep-{i}"))
        .build()
        .context("cannot start the worker threads")?;
    let next = AtomicUsize::new(0);
    let shared = Mutex::new(report);
    // One overall bar on a terminal; the lines go above it.
    let bar = crate::progress::count_bar("sweep", queue.len() as u64);
    // Standard output that fails stops the sweep as a stop signal does
    // (every running point checkpoints, no more start): quietly when its
    // reader has gone (`| head`), with one line when it cannot be written.
    let unwritable: Mutex<Option<std::io::Error>> = Mutex::new(None);
    let say = |line: String| {
        let written = match &bar {
            Some(b) => b.suspend(|| crate::io::stdout::line(&line)),
            None => crate::io::stdout::line(&line),
        };
        if let Err(e) = written {
            unwritable
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .get_or_insert(e);
            stop.request();
        }
        if crate::io::stdout::closed() {
            stop.request();
        }
    };
    let tick = |r: &RunReport| {
        if let Some(b) = &bar {
            b.inc(1);
            b.set_message(format!(
                "finished {}, failed {}, stopped {}",
                r.finished, r.failed, r.interrupted
            ));
        }
    };
    pool.scope(|s| {
        for _ in 0..threads {
            s.spawn(|_| loop {
                if stop.requested() {
                    return;
                }
                let k = next.fetch_add(1, Ordering::SeqCst);
                let Some(e) = queue.get(k) else { return };
                let pdir = point_dir(dir, e);
                let t0 = Instant::now();
                let tag = format!("{:>width$} {}", e.index, e.id, width = digits(m));
                let outcome = run_point(&pdir, point_threads, stop, &|resume| {
                    say(format!(
                        "[sweep] start   {tag}{}",
                        if resume {
                            " (resuming its checkpoint)"
                        } else {
                            ""
                        }
                    ));
                });
                let secs = t0.elapsed().as_secs_f64();
                let mut r = shared.lock().unwrap_or_else(|p| p.into_inner());
                match outcome {
                    Outcome::Finished(status) => {
                        r.finished += 1;
                        let summary = summary_json(&pdir);
                        let inv = summary
                            .as_ref()
                            .and_then(|v| v["inv_eta"].as_f64())
                            .map_or("n/a".into(), |v| format!("{v:.4e}"));
                        let checks = summary
                            .as_ref()
                            .map(crate::run::failed_checks)
                            .unwrap_or_default();
                        let word = if status == Status::Jammed {
                            "jammed "
                        } else {
                            "done   "
                        };
                        let warn = if checks.is_empty() {
                            String::new()
                        } else {
                            r.failed_checks += 1;
                            format!("; CHECKS FAILED: {}", checks.join("; "))
                        };
                        say(format!(
                            "[sweep] {word} {tag} inv_eta={inv} ({secs:.1} s){warn}"
                        ));
                    }
                    Outcome::Interrupted => {
                        r.interrupted += 1;
                        say(format!(
                            "[sweep] stopped {tag}: checkpointed by {} ({secs:.1} s)",
                            stop.signal_name().unwrap_or("a stop request")
                        ));
                    }
                    Outcome::Failed(msg) => {
                        r.failed += 1;
                        say(format!("[sweep] failed  {tag}: {msg}"));
                    }
                    Outcome::AlreadyComplete => {
                        r.already += 1;
                        say(format!(
                            "[sweep] skip    {tag}: completed by another process"
                        ));
                    }
                    Outcome::Busy => {
                        r.busy += 1;
                        say(format!(
                            "[sweep] skip    {tag}: another process is running it"
                        ));
                    }
                }
                tick(&r);
            });
        }
    });
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let mut report = shared.into_inner().unwrap_or_else(|p| p.into_inner());
    let taken = next.load(Ordering::SeqCst).min(queue.len());
    report.not_started = queue.len() - taken;
    // Every point is saved by now: a failed standard output is the one
    // error left to report.
    if let Some(e) = unwritable.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(
            anyhow::Error::from(e).context("stopped the sweep (its running points checkpointed)")
        );
    }
    crate::outln!(
        "[sweep] finished {} ({} of them failed their own checks: see the lines above), failed {}, checkpointed on stop {}, not started {}, already complete {}, busy elsewhere {}",
        report.finished,
        report.failed_checks,
        report.failed,
        report.interrupted,
        report.not_started,
        report.already,
        report.busy
    )?;
    Ok(report)
}

fn digits(m: usize) -> usize {
    m.saturating_sub(1).max(1).to_string().len()
}

/// Counts of `shearjam sweep status`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct StatusCounts {
    /// Points in the plan.
    pub total: usize,
    /// Complete, status done.
    pub done: usize,
    /// Complete, status jammed.
    pub jammed: usize,
    /// Being run now.
    pub running: usize,
    /// Checkpointed, waiting to be resumed.
    pub checkpointed: usize,
    /// Last attempt failed: `(index, id, error)`.
    pub failed: Vec<(usize, String, String)>,
    /// Not started.
    pub not_started: usize,
}

/// The state of every point of the plan in `dir`.
pub fn status(dir: &Path) -> Result<StatusCounts> {
    let entries = read_manifest(dir)?;
    let mut c = StatusCounts {
        total: entries.len(),
        ..StatusCounts::default()
    };
    for e in &entries {
        match point_state(&point_dir(dir, e)) {
            PointState::Done => c.done += 1,
            PointState::Jammed => c.jammed += 1,
            PointState::Running => c.running += 1,
            PointState::Checkpointed => c.checkpointed += 1,
            PointState::Failed(m) => c.failed.push((e.index, e.id.clone(), m)),
            PointState::NotStarted => c.not_started += 1,
        }
    }
    Ok(c)
}

impl StatusCounts {
    /// The report `shearjam sweep status` prints.
    pub fn render(&self, dir: &Path) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "{}: {} points", dir.display(), self.total);
        for (label, n) in [
            ("done", self.done),
            ("jammed", self.jammed),
            ("running", self.running),
            ("checkpointed", self.checkpointed),
            ("failed", self.failed.len()),
            ("not started", self.not_started),
        ] {
            let _ = writeln!(s, "  {label:<13}{n}");
        }
        for (i, id, m) in &self.failed {
            let _ = writeln!(s, "failed {i} {id}: {m}");
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition() {
        for k in 1..=5 {
            let mut seen = vec![0; 7];
            for s in 0..k {
                for i in (Selection::Shard { shard: s, k }).indices(7).unwrap() {
                    seen[i] += 1;
                }
            }
            assert!(seen.iter().all(|&c| c == 1), "k = {k}: {seen:?}");
        }
        assert!(Selection::Index(7).indices(7).is_err());
        assert_eq!(parse_shard("2/5"), Ok((2, 5)));
        assert!(parse_shard("5/5").is_err() && parse_shard("1").is_err());
    }
}
