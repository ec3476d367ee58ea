//! What a run or sweep folder is trusted with, and what it is not.
//!
//! A resume reads only what the run started with: a folder with no
//! checkpoint starts over from the start file its fingerprint names
//! (`init.sha256`: resolved once, hashed), never from whatever the
//! working directory now holds under the same relative name. A sweep point
//! is complete only when its own checkpoint says so for the `config.toml`
//! the plan wrote (`plan.sha256`): a copied `summary.json`, a point folder
//! replaced by a link, or an edited `config.toml` is refused in one line.
//! Each test makes the fault as a user would (a `cd`, a copied file, a
//! real symlink, an edit) and checks the exit code, the message and what
//! is on disk.

use shearjam::io::gsd::Snapshot;
use shearjam::io::xyz;
use shearjam_tests::{assert_refused, cli, plan_sweep, point_dirs, stderr};
use std::path::{Path, PathBuf};
use std::process::Output;

fn run_in(cwd: &Path, args: &[&str]) -> Output {
    cli!()
        .current_dir(cwd)
        .args(args)
        .output()
        .expect("the binary runs")
}

/// A start file of 16 disks on a grid in a 7 x 7 box, the grid shifted by
/// `shift` (two such files are different systems).
fn start_file(path: &Path, shift: f64) {
    let (n, k, l) = (16usize, 4usize, 7.0f64);
    let a = l / k as f64;
    let snap = Snapshot {
        lx: l,
        ly: l,
        gamma: 0.0,
        strain: 0.0,
        time: 0.0,
        step: 0,
        x: (0..n)
            .map(|i| (i % k) as f64 * a + 0.5 * a + shift)
            .collect(),
        y: (0..n).map(|i| (i / k) as f64 * a + 0.5 * a).collect(),
        radius: (0..n).map(|i| if i % 2 == 0 { 0.5 } else { 0.7 }).collect(),
        log: Vec::new(),
    };
    xyz::save_xyz(path, &snap).unwrap();
}

fn read(dir: &Path, name: &str) -> Vec<u8> {
    std::fs::read(dir.join(name)).unwrap_or_else(|e| panic!("{}: {e}", dir.join(name).display()))
}

/// A run from a start file, given by a relative name, leaves its
/// fingerprint; the folder it leaves when killed before its first
/// checkpoint (made here by removing the checkpoint) resumes from another
/// working directory, where a different file has the same name, to the
/// uninterrupted run's bits; and once the start file has changed it is
/// refused in one line that names the file and both hashes' state.
#[test]
fn a_resume_without_a_checkpoint_reads_the_start_file_the_run_was_made_from() {
    let tmp = tempfile::tempdir().unwrap();
    let (here, there) = (tmp.path().join("here"), tmp.path().join("there"));
    std::fs::create_dir_all(&here).unwrap();
    std::fs::create_dir_all(&there).unwrap();
    start_file(&here.join("start.xyz"), 0.0);
    start_file(&there.join("start.xyz"), 0.3);
    let sets = ["init=start.xyz", "sigma=1e-3", "strain=0.02", "transient=0"];
    let mut args = vec!["run", "--quiet", "--out"];
    let (whole, killed) = (here.join("whole"), here.join("killed"));
    for out in [&whole, &killed] {
        let mut a = args.clone();
        a.push(out.to_str().unwrap());
        for s in sets {
            a.extend(["--set", s]);
        }
        let o = run_in(&here, &a);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let fp = String::from_utf8(read(&whole, "init.sha256")).unwrap();
    let canon = std::fs::canonicalize(here.join("start.xyz")).unwrap();
    assert!(
        fp.ends_with(&format!("  {}\n", canon.display()))
            && fp.len() == 64 + 2 + canon.as_os_str().len() + 1,
        "{fp:?}"
    );
    // What a kill between config.toml and the first checkpoint leaves.
    for entry in std::fs::read_dir(&killed).unwrap() {
        let name = entry.unwrap().file_name();
        if !matches!(name.to_str(), Some("config.toml" | "init.sha256")) {
            std::fs::remove_file(killed.join(name)).unwrap();
        }
    }
    let o = run_in(
        &there,
        &["run", "--quiet", "--resume", killed.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    for f in ["summary.json", "timeseries.csv", "final.xyz", "gx.csv"] {
        assert!(
            read(&whole, f) == read(&killed, f),
            "{f} differs from the uninterrupted run's"
        );
    }
    // The start file changed under a folder that has to read it again.
    let again = here.join("again");
    args.push(again.to_str().unwrap());
    for s in sets {
        args.extend(["--set", s]);
    }
    let o = run_in(&here, &args);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in ["checkpoint", "checkpoint.prev", "summary.json"] {
        let _ = std::fs::remove_file(again.join(f));
    }
    start_file(&here.join("start.xyz"), 0.1);
    let o = run_in(
        &here,
        &["run", "--quiet", "--resume", again.to_str().unwrap()],
    );
    assert_refused(
        &o,
        "a changed start file",
        &["start.xyz", "has changed since the run was made", "sha256"],
    );
}

fn plan(tmp: &Path, name: &str, text: &str) -> PathBuf {
    let mut command = cli!();
    command.current_dir(tmp);
    plan_sweep(command, tmp, name, text)
}

/// `sweep status`'s count of points in `state` ("done", "not started").
fn count(dir: &Path, state: &str) -> usize {
    let o = run_in(dir, &["sweep", "status", dir.to_str().unwrap()]);
    assert!(!stderr(&o).contains("panicked"), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    text.lines()
        .find_map(|l| {
            let (name, n) = l.trim().rsplit_once(char::is_whitespace)?;
            (name.trim() == state).then(|| n.parse().ok())?
        })
        .unwrap_or(0)
}

const TWO: &str = "[run]\nn = 16\nrho = 0.5\nstrain = 0.02\ntransient = 0\n[grid]\nseed = [1, 2]\n";

/// A finished point's summary.json copied into a point that never ran made
/// the sweep count it done, and `collect` tabled another point's results
/// under its name. Now it is not done, `sweep run` refuses to run into it
/// (the point fails with a line that says why), and the table leaves it out.
#[test]
fn a_copied_summary_does_not_make_a_point_done() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = plan(tmp.path(), "two", TWO);
    let [first, second]: [PathBuf; 2] = point_dirs(&dir).try_into().unwrap();
    let o = run_in(
        tmp.path(),
        &["sweep", "run", dir.to_str().unwrap(), "--index", "0"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::copy(first.join("summary.json"), second.join("summary.json")).unwrap();
    assert_eq!(count(&dir, "done"), 1, "the copy counts as done");
    let o = run_in(
        tmp.path(),
        &["sweep", "run", dir.to_str().unwrap(), "--index", "1"],
    );
    assert_ne!(o.status.code(), Some(0), "{}", stderr(&o));
    let failed = String::from_utf8(read(&second, "failed")).unwrap();
    assert!(
        failed.contains("no checkpoint") && failed.contains("summary.json"),
        "{failed}"
    );
    assert!(!second.join("timeseries.csv").exists());
    let o = run_in(tmp.path(), &["sweep", "collect", dir.to_str().unwrap()]);
    let table = std::fs::read_to_string(dir.join("summary.csv")).unwrap_or_default();
    assert_eq!(
        table.lines().count(),
        2,
        "header and one point: {table}\n{}",
        stderr(&o)
    );
}

/// A point folder replaced by a link to another sweep's finished point (the
/// same id) was counted done and collected. Now `sweep run` refuses the
/// link in one line and writes nothing through it.
#[test]
fn a_point_folder_that_is_a_link_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = plan(tmp.path(), "two", TWO);
    let other = plan(tmp.path(), "other", TWO);
    let o = run_in(tmp.path(), &["sweep", "run", other.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let point = point_dirs(&dir).remove(0);
    let target = point_dirs(&other).remove(0);
    std::fs::remove_dir_all(&point).unwrap();
    std::os::unix::fs::symlink(&target, &point).unwrap();
    let before: Vec<(PathBuf, Vec<u8>)> = point_dirs(&other)
        .into_iter()
        .flat_map(|p| std::fs::read_dir(p).unwrap().map(|e| e.unwrap().path()))
        .map(|p| (p.clone(), std::fs::read(&p).unwrap()))
        .collect();
    assert_eq!(count(&dir, "done"), 0, "the link counts as done");
    let o = run_in(tmp.path(), &["sweep", "run", dir.to_str().unwrap()]);
    assert_refused(&o, "a linked point", &["not a folder of the plan", "link"]);
    for (p, bytes) in before {
        assert!(
            std::fs::read(&p).unwrap() == bytes,
            "{} was written through the link",
            p.display()
        );
    }
}

/// An edited config.toml of a point not yet run (still in the form the
/// program writes) ran unchecked, and its results stood in the table for
/// the planned point. Now `sweep run` refuses it before running anything.
#[test]
fn an_edited_point_configuration_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = plan(tmp.path(), "two", TWO);
    let point = point_dirs(&dir).remove(1);
    let cfg = std::fs::read_to_string(point.join("config.toml")).unwrap();
    assert!(cfg.contains("rho = 0.5\n"), "{cfg}");
    std::fs::write(
        point.join("config.toml"),
        cfg.replace("rho = 0.5\n", "rho = 0.6\n"),
    )
    .unwrap();
    let o = run_in(tmp.path(), &["sweep", "run", dir.to_str().unwrap()]);
    assert_refused(
        &o,
        "an edited point",
        &["config.toml", "is not the plan's", "plan.sha256"],
    );
    assert!(point_dirs(&dir)
        .iter()
        .all(|p| !p.join("timeseries.csv").exists()));
}

/// A sweep point planned from a start file reads that file when it runs,
/// with the content it had at planning: a changed file fails the point with
/// a line that says so.
#[test]
fn a_sweep_point_refuses_a_start_file_changed_since_the_plan() {
    let tmp = tempfile::tempdir().unwrap();
    start_file(&tmp.path().join("start.xyz"), 0.0);
    let dir = plan(
        tmp.path(),
        "from_file",
        "[run]\ninit = \"start.xyz\"\nsigma = 1e-3\nstrain = 0.02\ntransient = 0\n[grid]\nseed = [1]\n",
    );
    let point = point_dirs(&dir).remove(0);
    assert!(point.join("init.sha256").exists());
    start_file(&tmp.path().join("start.xyz"), 0.2);
    let o = run_in(tmp.path(), &["sweep", "run", dir.to_str().unwrap()]);
    assert_ne!(o.status.code(), Some(0), "{}", stderr(&o));
    let failed = String::from_utf8(read(&point, "failed")).unwrap();
    assert!(
        failed.contains("has changed since the run was made"),
        "{failed}"
    );
    assert!(!point.join("timeseries.csv").exists());
}

/// Holds `dir`'s lock as a running shearjam process would (`flock` on the
/// folder itself) until dropped.
fn hold_lock(dir: &Path) -> std::fs::File {
    use std::os::unix::io::AsRawFd;
    let f = std::fs::File::open(dir).unwrap();
    // SAFETY: flock on a descriptor this test owns.
    let r = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    assert_eq!(r, 0, "cannot lock {}", dir.display());
    f
}

/// `sweep plan`, `sweep collect` and `reproduce` wrote into a folder
/// while another process was writing it. Each takes the folder's lock now
/// and, while another process holds it, refuses in one line and writes
/// nothing; once it is free, each goes on.
#[test]
fn plan_collect_and_reproduce_refuse_a_folder_another_process_writes() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = plan(tmp.path(), "two", TWO);
    let file = tmp.path().join("two.toml");
    let o = run_in(tmp.path(), &["sweep", "run", dir.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let held = hold_lock(&dir);
    let o = run_in(tmp.path(), &["sweep", "collect", dir.to_str().unwrap()]);
    assert_refused(&o, "collect", &["another process", "lock"]);
    assert!(!dir.join("summary.csv").exists());
    std::fs::remove_file(dir.join("plan.sha256")).unwrap();
    let o = run_in(
        tmp.path(),
        &[
            "sweep",
            "plan",
            file.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
        ],
    );
    assert_refused(&o, "plan", &["another process", "lock"]);
    assert!(!dir.join("plan.sha256").exists());
    drop(held);
    let o = run_in(
        tmp.path(),
        &[
            "sweep",
            "plan",
            file.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run_in(tmp.path(), &["sweep", "collect", dir.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));

    let out = tmp.path().join("repro");
    std::fs::create_dir(&out).unwrap();
    let held = hold_lock(&out);
    let o = run_in(
        tmp.path(),
        &[
            "reproduce",
            "--preset",
            "tiny",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert_refused(&o, "reproduce", &["another process", "reproducing"]);
    drop(held);
    assert_eq!(
        std::fs::read_dir(&out).unwrap().count(),
        0,
        "the refused reproduction wrote into the folder"
    );
}

/// `analyze collapse --out F` replaced F when it was a FIFO or a user's
/// file (write then rename over it). It takes a new file or a fit it wrote
/// now; a FIFO, a folder or a file of the user's is refused in one line
/// before the fit runs, and left as it was.
#[test]
fn analyze_out_is_a_new_file_or_its_own_fit() {
    let tmp = tempfile::tempdir().unwrap();
    let table = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/tables/quick-determined.csv");
    let analyze = |out: &Path| {
        run_in(
            tmp.path(),
            &[
                "analyze",
                "collapse",
                table.to_str().unwrap(),
                "--bootstrap",
                "10",
                "--out",
                out.to_str().unwrap(),
            ],
        )
    };
    let fifo = tmp.path().join("fifo");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: mkfifo on a NUL-terminated path this test owns.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0);
    let notes = tmp.path().join("notes.txt");
    std::fs::write(&notes, "my notes\n").unwrap();
    let folder = tmp.path().join("folder");
    std::fs::create_dir(&folder).unwrap();
    for (out, words) in [
        (&fifo, ["not a regular file"]),
        (&folder, ["not a regular file"]),
        (&notes, ["not a collapse fit"]),
    ] {
        let o = analyze(out);
        assert_refused(&o, &out.display().to_string(), &[words[0], "--out"]);
    }
    use std::os::unix::fs::FileTypeExt;
    assert!(std::fs::symlink_metadata(&fifo)
        .unwrap()
        .file_type()
        .is_fifo());
    assert_eq!(std::fs::read_to_string(&notes).unwrap(), "my notes\n");
    let fit = tmp.path().join("fit.json");
    for _ in 0..2 {
        let o = analyze(&fit);
        assert!(
            o.status.success(),
            "a new file, then its own fit: {}",
            stderr(&o)
        );
    }
}

/// `sweep plan` syncs its point files once, before the manifest (an fsync
/// each made planning cost milliseconds a point). A crash before that sync
/// can leave a point file empty: with no manifest the plan is the program's
/// unfinished work, and planning again writes such a file anew; with the
/// manifest there, a point file that differs is refused as before.
#[test]
fn planning_again_repairs_an_unfinished_plan_and_refuses_an_edited_one() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = plan(tmp.path(), "two", TWO);
    let file = tmp.path().join("two.toml");
    let point = point_dirs(&dir).remove(0);
    let good = read(&point, "config.toml");
    let replan = || {
        run_in(
            tmp.path(),
            &[
                "sweep",
                "plan",
                file.to_str().unwrap(),
                "--out",
                dir.to_str().unwrap(),
            ],
        )
    };
    std::fs::write(point.join("config.toml"), "").unwrap();
    let o = replan();
    assert_refused(
        &o,
        "an edited finished plan",
        &["config.toml", "differs from what this plan gives"],
    );
    std::fs::remove_file(dir.join("manifest.csv")).unwrap();
    let o = replan();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(read(&point, "config.toml"), good);
    assert!(dir.join("manifest.csv").exists());
}
