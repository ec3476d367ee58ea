//! Standard output that fails: a closed pipe (`| head -1`) ends a command
//! quietly, with no panic and no point lost; a full device (`>/dev/full`)
//! is a one-line error and a non-zero exit. Real pipes whose reader has
//! gone before the command writes (no race: the read end is closed before
//! the command starts), and the real `/dev/full`.
#![cfg(unix)]

use shearjam_tests::cli;
use std::os::fd::{FromRawFd, OwnedFd};
use std::path::Path;
use std::process::{Output, Stdio};

/// The write end of a pipe whose read end is already closed: every write
/// to it fails with EPIPE (SIGPIPE is ignored in Rust programs).
fn closed_pipe() -> Stdio {
    let mut fds = [0; 2];
    // SAFETY: `fds` is two ints, as pipe(2) wants; both ends are owned
    // below, the read end closed at once.
    #[allow(unsafe_code)]
    let (read, write) = unsafe {
        assert_eq!(libc::pipe(fds.as_mut_ptr()), 0);
        (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1]))
    };
    drop(read);
    Stdio::from(write)
}

fn full_device() -> Stdio {
    Stdio::from(
        std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/full")
            .unwrap(),
    )
}

fn with_stdout(args: &[&str], out: Stdio) -> Output {
    cli!()
        .args(args)
        .stdout(out)
        .output()
        .expect("the binary runs")
}

fn ok(args: &[&str]) -> String {
    let o = cli!().args(args).output().unwrap();
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

const TWO: &str = "[run]\nn = 16\nrho = 0.5\nstrain = 0.02\ntransient = 0.0\nframe_every = 0\n\
                   [grid]\nsigma = [1e-3, 2e-3]\nseed = 1\n";

/// A planned sweep of two short points, and a finished run folder.
fn fixtures(tmp: &Path) -> (std::path::PathBuf, std::path::PathBuf, std::path::PathBuf) {
    let file = tmp.join("two.toml");
    std::fs::write(&file, TWO).unwrap();
    let sweep = tmp.join("sweep");
    ok(&["sweep", "plan", s(&file), "--out", s(&sweep)]);
    let run = tmp.join("run");
    ok(&[
        "run",
        "--quiet",
        "--out",
        s(&run),
        "--set",
        "n=16",
        "--set",
        "rho=0.5",
        "--set",
        "strain=0.02",
        "--set",
        "transient=0",
    ]);
    (file, sweep, run)
}

#[test]
fn a_closed_pipe_ends_each_command_quietly_and_loses_no_point() {
    let tmp = tempfile::tempdir().unwrap();
    let (file, sweep, run) = fixtures(tmp.path());
    let figs = tmp.path().join("figs");

    // `sweep run DIR | head -1`: the sweep stops as on SIGTERM (its running
    // points checkpoint), quietly; run again, every point completes.
    let o = with_stdout(&["sweep", "run", s(&sweep), "--jobs", "2"], closed_pipe());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("panicked"), "sweep run: {err}");
    assert!(
        matches!(o.status.code(), Some(0) | Some(3)),
        "sweep run: {:?} {err}",
        o.status
    );
    assert!(err.trim().is_empty(), "sweep run: not quiet: {err}");
    let again = ok(&["sweep", "run", s(&sweep), "--jobs", "2"]);
    assert!(again.contains("[sweep] finished"), "{again}");
    let status = ok(&["sweep", "status", s(&sweep)]);
    assert!(
        status.contains("done         2"),
        "a point was lost: {status}"
    );

    for args in [
        vec!["sweep", "status", s(&sweep)],
        vec!["sweep", "status", s(&sweep), "--watch", "0.1"],
        vec!["sweep", "collect", s(&sweep)],
        vec!["sweep", "plan", s(&file), "--out", s(&sweep)],
        vec!["sweep", "slurm", s(&sweep)],
        vec!["plot", "run", s(&run), "--out", s(&figs)],
    ] {
        let o = with_stdout(&args, closed_pipe());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert_eq!(o.status.code(), Some(0), "{args:?}: {err}");
        assert!(err.trim().is_empty(), "{args:?}: not quiet: {err}");
    }
}

#[test]
fn a_full_device_is_a_one_line_error() {
    let tmp = tempfile::tempdir().unwrap();
    let (_, sweep, run) = fixtures(tmp.path());
    let figs = tmp.path().join("figs");
    for args in [
        vec!["sweep", "status", s(&sweep)],
        vec!["sweep", "slurm", s(&sweep)],
        vec!["plot", "run", s(&run), "--out", s(&figs)],
        vec!["sweep", "run", s(&sweep), "--jobs", "2"],
    ] {
        let o = with_stdout(&args, full_device());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert!(!o.status.success(), "{args:?}: exit 0 on a full device");
        assert_eq!(
            err.trim().lines().count(),
            1,
            "{args:?}: not one line: {err}"
        );
        assert!(err.contains("standard output"), "{args:?}: {err}");
    }
    // The sweep that could not report stopped with its points saved: the
    // same command on a working output finishes them.
    let again = ok(&["sweep", "run", s(&sweep), "--jobs", "2"]);
    assert!(again.contains("[sweep] finished"), "{again}");
    assert!(ok(&["sweep", "status", s(&sweep)]).contains("done         2"));
}
