//! Stop requests: turns SIGINT, SIGTERM and SIGUSR1 into a flag that the step
//! loop polls, so a run checkpoints and exits with the "needs more time" code
//! instead of dying mid-step.
//!
//! This module owns [`install`] and [`StopFlag`]. Why these signals:
//!
//! - **SIGUSR1**: Slurm's `--signal=B:USR1@N` sends it N seconds before the
//!   time limit (the batch script must `exec` the program so that it, and not
//!   a wrapping shell, receives it);
//! - **SIGTERM**: Slurm sends it at the limit (then SIGKILL after `KillWait`),
//!   and so do `kill` and most process managers;
//! - **SIGINT**: Ctrl-C. A **second** SIGINT while a stop is already
//!   requested exits at once with status 130 (128 + SIGINT), so a user who
//!   presses Ctrl-C twice is never stuck behind a slow checkpoint. That is
//!   safe because checkpoints are written atomically (see `checkpoint.rs`).
//!   A second SIGTERM or SIGUSR1 does *not* exit early: Slurm sends USR1 and
//!   then TERM, and the TERM must not kill the checkpoint the USR1 started.
//!
//! The handlers only store to atomics (async-signal-safe); all work happens
//! in the step loop. Handlers are process-wide: call [`install`] once.

use std::io;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

#[cfg(not(windows))]
use signal_hook::consts::signal::SIGUSR1;
use signal_hook::consts::signal::{SIGINT, SIGTERM};

/// Exit status used when a second SIGINT arrives: 128 + SIGINT, as a shell
/// reports a process killed by Ctrl-C.
pub const DOUBLE_INTERRUPT_EXIT: i32 = 128 + SIGINT;

/// A shared "please stop" flag, set by a signal (see the module docs) or by
/// [`StopFlag::request`]. Cheap to clone and to poll every step.
#[derive(Debug, Clone)]
pub struct StopFlag(Arc<AtomicBool>, Arc<AtomicUsize>);

/// Install handlers for SIGINT, SIGTERM and SIGUSR1 (SIGUSR1 only where it
/// exists, i.e. not on Windows) that set the returned flag and record which
/// signal arrived. A second SIGINT after the flag is set exits the process
/// immediately with [`DOUBLE_INTERRUPT_EXIT`].
///
/// Handlers are process-wide and stay installed; call this once, early in
/// `main`, and pass clones of the flag around.
pub fn install() -> io::Result<StopFlag> {
    let flag = StopFlag::new();
    let which = |sig: i32| usize::try_from(sig).unwrap_or(0);
    // Order matters: handlers of one signal run in registration order, so
    // the conditional shutdown sees the flag as it was *before* this SIGINT.
    signal_hook::flag::register_conditional_shutdown(
        SIGINT,
        DOUBLE_INTERRUPT_EXIT,
        Arc::clone(&flag.0),
    )?;
    let mut signals = vec![SIGINT, SIGTERM];
    #[cfg(not(windows))]
    signals.push(SIGUSR1);
    for sig in signals {
        // Record the signal before raising the flag, so a loop that sees the
        // flag also sees the name.
        signal_hook::flag::register_usize(sig, Arc::clone(&flag.1), which(sig))?;
        signal_hook::flag::register(sig, Arc::clone(&flag.0))?;
    }
    Ok(flag)
}

impl StopFlag {
    /// A flag connected to no signal (for tests and for walltime-only use).
    pub fn new() -> Self {
        StopFlag(
            Arc::new(AtomicBool::new(false)),
            Arc::new(AtomicUsize::new(0)),
        )
    }

    /// Has a stop been requested? One relaxed atomic load: poll it every step.
    #[inline]
    pub fn requested(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }

    /// The last signal that requested the stop (`"SIGINT"`, `"SIGTERM"` or
    /// `"SIGUSR1"`), or `None` if no signal did (not requested, or requested
    /// through [`StopFlag::request`]).
    pub fn signal_name(&self) -> Option<&'static str> {
        let sig = i32::try_from(self.1.load(Ordering::SeqCst)).ok()?;
        match sig {
            SIGINT => Some("SIGINT"),
            SIGTERM => Some("SIGTERM"),
            #[cfg(not(windows))]
            SIGUSR1 => Some("SIGUSR1"),
            _ => None,
        }
    }

    /// Request a stop without a signal: `--max-walltime` reached, or a test.
    /// After this a single SIGINT also exits at once (the stop is already
    /// under way).
    pub fn request(&self) {
        self.0.store(true, Ordering::SeqCst);
    }
}

impl Default for StopFlag {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    /// Env var that turns `double_sigint_child` into the real child test.
    const CHILD_ENV: &str = "SHEARJAM_SIGNALS_DOUBLE_SIGINT_CHILD";

    fn wait_for(flag: &StopFlag) -> bool {
        let t0 = Instant::now();
        while !flag.requested() && t0.elapsed() < Duration::from_secs(5) {
            std::thread::sleep(Duration::from_millis(1));
        }
        flag.requested()
    }

    #[test]
    fn request_without_signal() {
        let f = StopFlag::new();
        assert!(!f.requested());
        assert_eq!(f.signal_name(), None);
        let g = f.clone();
        g.request();
        assert!(f.requested());
        assert_eq!(f.signal_name(), None);
    }

    /// Installs the process-wide handlers; the only test in this binary that
    /// raises a signal in-process (SIGUSR1, never SIGINT: after this test the
    /// flag is set, and a SIGINT would exit the test binary).
    #[cfg(not(windows))]
    #[test]
    fn sigusr1_sets_flag_and_name() {
        let f = install().expect("install handlers");
        assert!(!f.requested());
        assert_eq!(f.signal_name(), None);
        signal_hook::low_level::raise(SIGUSR1).expect("raise SIGUSR1");
        assert!(wait_for(&f));
        assert_eq!(f.signal_name(), Some("SIGUSR1"));
        // SIGTERM after SIGUSR1 (what Slurm does) does not kill us; it only
        // updates the name.
        signal_hook::low_level::raise(SIGTERM).expect("raise SIGTERM");
        assert!(f.requested());
        assert_eq!(f.signal_name(), Some("SIGTERM"));
    }

    /// Runs this test binary again, filtered to `double_sigint_child`, and
    /// checks that the child survived one SIGINT and was ended by the second.
    #[cfg(unix)]
    #[test]
    fn second_sigint_exits_at_once() {
        let exe = std::env::current_exe().expect("current exe");
        // Test names are module paths without the crate name.
        let here = module_path!();
        let module = here.split_once("::").map_or(here, |(_, rest)| rest);
        let name = format!("{module}::double_sigint_child");
        let out = std::process::Command::new(exe)
            .args([
                "--exact",
                name.as_str(),
                "--ignored",
                "--nocapture",
                "--test-threads=1",
            ])
            .env(CHILD_ENV, "1")
            .output()
            .expect("spawn child");
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert_eq!(
            out.status.code(),
            Some(DOUBLE_INTERRUPT_EXIT),
            "child status {:?}, stdout:\n{stdout}\nstderr:\n{}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(
            stdout.contains("CHILD: first SIGINT set the flag"),
            "{stdout}"
        );
        assert!(!stdout.contains("CHILD: survived"), "{stdout}");
    }

    /// The child half of `second_sigint_exits_at_once`; does nothing unless
    /// started by it.
    #[cfg(unix)]
    #[test]
    #[ignore = "child process of second_sigint_exits_at_once"]
    fn double_sigint_child() {
        if std::env::var_os(CHILD_ENV).is_none() {
            return;
        }
        let f = install().expect("install handlers");
        signal_hook::low_level::raise(SIGINT).expect("raise SIGINT");
        assert!(wait_for(&f));
        assert_eq!(f.signal_name(), Some("SIGINT"));
        println!("CHILD: first SIGINT set the flag");
        signal_hook::low_level::raise(SIGINT).expect("raise SIGINT");
        std::thread::sleep(Duration::from_secs(2));
        println!("CHILD: survived the second SIGINT");
    }
}
