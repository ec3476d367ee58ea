//! A full disk and a read-only folder, on real file systems: a small tmpfs
//! mounted for the test (so these tests need root; under `CI=true` they fail
//! without it, elsewhere they skip with a note).
//!
//! - A run that fills its disk exits non-zero with one line naming the
//!   error, keeps its last good checkpoint, and once space is freed (or the
//!   folder is copied to a big disk) `--resume` ends byte for byte where the
//!   uninterrupted run ends.
//! - `--out` into a read-only file system, and `--resume` of a run folder on
//!   one, fail in one line with a non-zero exit and no panic.

use shearjam_tests::cli;
use shearjam_tests::{copy_dir, fast_output_sets, skip_or_fail, with_sets};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn run(args: &[&str]) -> Output {
    cli!().args(args).output().expect("the binary runs")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn len(path: &Path) -> u64 {
    std::fs::metadata(path).map_or(0, |m| m.len())
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false)
}

/// A tmpfs mounted on a fresh folder, unmounted when dropped.
struct Tmpfs {
    dir: PathBuf,
    _holder: tempfile::TempDir,
}

impl Tmpfs {
    /// A tmpfs of `size` bytes, or `None` after [`skip_or_fail`] (not root,
    /// or the mount failed).
    fn mount(test: &str, size: u64) -> Option<Self> {
        if !is_root() {
            skip_or_fail(test, "mounting a tmpfs needs root");
            return None;
        }
        let holder = tempfile::tempdir().unwrap();
        let dir = holder.path().join("mnt");
        std::fs::create_dir(&dir).unwrap();
        let o = Command::new("mount")
            .args([
                "-t",
                "tmpfs",
                "-o",
                &format!("size={size}"),
                "tmpfs",
                s(&dir),
            ])
            .output();
        match o {
            Ok(o) if o.status.success() => Some(Tmpfs {
                dir,
                _holder: holder,
            }),
            Ok(o) => {
                skip_or_fail(
                    test,
                    &format!(
                        "mount -t tmpfs failed: {}",
                        String::from_utf8_lossy(&o.stderr).trim()
                    ),
                );
                None
            }
            Err(e) => {
                skip_or_fail(test, &format!("no mount command: {e}"));
                None
            }
        }
    }

    /// `mount -o remount,OPTIONS`; whether it worked.
    fn remount(&self, options: &str) -> bool {
        Command::new("mount")
            .args(["-o", &format!("remount,{options}"), s(&self.dir)])
            .output()
            .is_ok_and(|o| o.status.success())
    }

    /// Bytes in use on it.
    fn used(&self) -> u64 {
        let o = Command::new("stat")
            .args(["-f", "-c", "%b %f %S", s(&self.dir)])
            .output()
            .unwrap();
        let t = String::from_utf8(o.stdout).unwrap();
        let v: Vec<u64> = t.split_whitespace().map(|x| x.parse().unwrap()).collect();
        (v[0] - v[1]) * v[2]
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let ok = Command::new("umount")
            .arg(&self.dir)
            .status()
            .is_ok_and(|s| s.success());
        if !ok {
            let _ = Command::new("umount").arg("-l").arg(&self.dir).status();
        }
    }
}

/// The error line of a failed command: exactly one line on stderr, no
/// panic, a non-zero exit that is not a panic's 101.
fn one_line_failure(o: &Output, what: &str) -> String {
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(!o.status.success(), "{what}: exited 0\n{err}");
    assert_ne!(o.status.code(), Some(101), "{what}: panicked\n{err}");
    assert!(!err.contains("panicked"), "{what}: panicked\n{err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{what}: not one line:\n{err}");
    lines[0].to_owned()
}

/// Every file under `dir` but `run.log` (wall-clock times) and
/// `checkpoint.prev` (which checkpoint came before the last depends on
/// the sessions' timing); `progress.json` without its wall-clock line.
fn outputs(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let n = p.file_name().unwrap().to_str().unwrap();
            n != "run.log" && n != "checkpoint.prev"
        })
        .map(|p| {
            let n = p.file_name().unwrap().to_str().unwrap().to_owned();
            let bytes = shearjam_tests::comparable(&n, std::fs::read(&p).unwrap());
            (n, bytes)
        })
        .collect()
}

fn assert_same_outputs(whole: &Path, other: &Path, what: &str) {
    let (a, b) = (outputs(whole), outputs(other));
    assert_eq!(
        a.keys().collect::<Vec<_>>(),
        b.keys().collect::<Vec<_>>(),
        "{what}: other files than the uninterrupted run's"
    );
    for (name, bytes) in &a {
        assert!(
            *bytes == b[name],
            "{what}: {name} differs from the uninterrupted run's"
        );
    }
}

/// Waits for `ready` while `child` runs (a run that ends first fails the
/// test); the only clock guards against a hang.
fn wait_for(child: &mut Child, what: &str, mut ready: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !ready() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the run ended ({status}) before {what}: make it longer");
        }
        assert!(
            t0.elapsed() < Duration::from_secs(300),
            "hung: no {what} in five minutes"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

const STRAIN: f64 = 30.0;

#[test]
fn a_run_that_fills_its_disk_fails_in_one_line_keeps_its_checkpoint_and_resumes_bit_for_bit() {
    let test =
        "a_run_that_fills_its_disk_fails_in_one_line_keeps_its_checkpoint_and_resumes_bit_for_bit";
    let Some(fs) = Tmpfs::mount(test, 64 << 20) else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let sets = fast_output_sets(STRAIN);
    let whole = tmp.path().join("whole");
    let o = run(&with_sets(&["run", "--quiet", "--out", s(&whole)], &sets));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    // The run on the tmpfs; once its first checkpoint is there, the disk
    // shrinks to what is in use plus two pages, and the run's next writes
    // find it full.
    let dir = fs.dir.join("run");
    let mut child = cli!()
        .args(with_sets(&["run", "--quiet", "--out", s(&dir)], &sets))
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for(&mut child, "its first checkpoint", || {
        dir.join("checkpoint").exists()
    });
    let mut shrunk = false;
    for _ in 0..100 {
        if fs.remount(&format!("size={}", fs.used() + 8192)) {
            shrunk = true;
            break;
        }
    }
    assert!(shrunk, "could not shrink the tmpfs to what is in use");
    let o = child.wait_with_output().unwrap();
    let line = one_line_failure(&o, "the run on a full disk");
    assert!(
        line.contains("No space left on device"),
        "the message does not name the error: {line}"
    );
    assert!(!dir.join("summary.json").exists());
    // The last good checkpoint is there and loads.
    shearjam::checkpoint::load_any::<shearjam::run::RunState>(&dir, &["run/f64", "run/f32"])
        .unwrap_or_else(|e| panic!("no good checkpoint after the disk filled: {e}"));
    // A resume while the disk is still full fails the same way, and keeps it.
    let o = run(&["run", "--quiet", "--resume", s(&dir)]);
    let line = one_line_failure(&o, "a resume on the full disk");
    assert!(line.contains("No space left on device"), "{line}");

    // Copied to a big disk, the folder resumes to the uninterrupted run.
    let copy = tmp.path().join("copy");
    copy_dir(&dir, &copy);
    let o = run(&["run", "--quiet", "--resume", s(&copy)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_same_outputs(&whole, &copy, "copied to a big disk and resumed");

    // With the space freed, it resumes in place to the same end.
    assert!(fs.remount("size=64m"), "could not grow the tmpfs again");
    let o = run(&["run", "--quiet", "--resume", s(&dir)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_same_outputs(&whole, &dir, "resumed in place after space was freed");
}

#[test]
fn out_into_and_resume_on_a_read_only_file_system_fail_in_one_line() {
    let test = "out_into_and_resume_on_a_read_only_file_system_fail_in_one_line";
    let Some(fs) = Tmpfs::mount(test, 64 << 20) else {
        return;
    };
    // A run folder with a checkpoint, killed once the checkpoint is there.
    let sets = fast_output_sets(STRAIN);
    let dir = fs.dir.join("run");
    let mut child = cli!()
        .args(with_sets(&["run", "--quiet", "--out", s(&dir)], &sets))
        .spawn()
        .unwrap();
    wait_for(&mut child, "its first checkpoint", || {
        dir.join("checkpoint").exists() && len(&dir.join("timeseries.csv")) > 0
    });
    child.kill().unwrap();
    child.wait().unwrap();
    std::fs::create_dir(fs.dir.join("empty")).unwrap();
    let before = outputs(&dir);
    assert!(fs.remount("ro"), "could not remount the tmpfs read-only");

    let o = run(&["run", "--quiet", "--resume", s(&dir)]);
    let line = one_line_failure(&o, "--resume on a read-only file system");
    assert!(
        line.contains("Read-only file system"),
        "the message does not name the error: {line}"
    );
    for out in [fs.dir.join("new"), fs.dir.join("empty")] {
        let o = run(&with_sets(&["run", "--quiet", "--out", s(&out)], &sets));
        let line = one_line_failure(&o, "--out on a read-only file system");
        assert!(
            line.contains("Read-only file system"),
            "the message does not name the error: {line}"
        );
    }
    assert!(!fs.dir.join("new").exists());
    assert!(outputs(&dir) == before, "the run folder changed");
    // Writable again, the same folder resumes (the refusals broke nothing).
    assert!(fs.remount("rw"));
    let o = run(&["run", "--quiet", "--resume", s(&dir)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}
