//! Issue 15, "nothing lost, nothing mixed, nothing panics": values the
//! configuration accepts that used to panic or abort, bad input that used to
//! leave files behind, output folders that were not ours, and resumes of a
//! checkpoint that did not belong to its folder. Each test inflicts the
//! fault through the command line and checks the exit code, the one-line
//! message and what is (not) on disk.

use shearjam::io::gsd::Snapshot;
use shearjam::io::xyz;
use shearjam_tests::{assert_refused, cli, copy_dir, plan_sweep, point_dirs, stderr};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn run(args: &[&str]) -> Output {
    cli!().args(args).output().expect("the binary runs")
}

/// `shearjam run --quiet --out OUT --set ...`.
fn run_sets(out: &Path, sets: &[&str]) -> Output {
    let mut args = vec!["run", "--quiet", "--out", out.to_str().unwrap()];
    for s in sets {
        args.extend(["--set", s]);
    }
    run(&args)
}

/// A start file of `n` disks on a grid in an `l` x `l` box.
fn grid_file(dir: &Path, name: &str, n: usize, l: f64) -> PathBuf {
    let k = (n as f64).sqrt().ceil() as usize;
    let a = l / k as f64;
    let (mut x, mut y, mut radius) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..n {
        x.push((i % k) as f64 * a + 0.5 * a);
        y.push((i / k) as f64 * a + 0.5 * a);
        radius.push(if i % 2 == 0 { 0.5 } else { 0.7 });
    }
    let snap = Snapshot {
        lx: l,
        ly: l,
        gamma: 0.0,
        strain: 0.0,
        time: 0.0,
        step: 0,
        x,
        y,
        radius,
        log: Vec::new(),
    };
    let path = dir.join(name);
    xyz::save_xyz(&path, &snap).unwrap();
    path
}

// ---------------------------------------------------------------------------
// Panics and aborts on accepted values
// ---------------------------------------------------------------------------

/// `gx_bin = 5` gave 2 bins, and g(x) needs 3: a panic in stats.rs. Now the
/// accepted range of gx_bin for the box is in the message.
#[test]
fn a_gx_bin_too_wide_for_the_box_is_refused_with_its_range() {
    let tmp = tempfile::tempdir().unwrap();
    let o = run_sets(&tmp.path().join("o"), &["gx_bin=5"]);
    assert_refused(&o, "gx_bin=5", &["gx_bin = 5", "accepted for this box"]);
}

/// `gx_bin = 1e-300` asked for 10^301 bins: `capacity overflow`.
#[test]
fn a_tiny_gx_bin_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let o = run_sets(&tmp.path().join("o"), &["gx_bin=1e-300"]);
    assert_refused(&o, "gx_bin=1e-300", &["gx_bin = 1e-300", "65536 bins"]);
}

/// `gx_slab = 1e-300` asked for 10^301 height strips at the first g(x)
/// sample: `capacity overflow`. It runs now (strips are capped at N).
#[test]
fn a_tiny_gx_slab_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let o = run_sets(
        &tmp.path().join("o"),
        &[
            "n=16",
            "rho=0.5",
            "gx_slab=1e-300",
            "gx_every=1",
            "strain=0.002",
            "transient=0",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
}

/// `rho = 1e-9` needed a 400 GB cell list: the allocation aborted the
/// process. Now it is refused with the figure before anything is allocated.
#[test]
fn a_tiny_density_is_refused_with_the_memory_it_needs() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("o");
    let o = run_sets(&out, &["rho=1e-9", "gx_bin=10"]);
    assert_refused(&o, "rho=1e-9", &["needs about", "GiB", "cell list"]);
}

/// A start file with a box of 10^10: the same abort, from a file.
#[test]
fn a_huge_box_in_an_init_file_is_refused_with_the_memory_it_needs() {
    let tmp = tempfile::tempdir().unwrap();
    let init = grid_file(tmp.path(), "huge.xyz", 16, 1e10);
    let set = format!("init={}", init.display());
    let o = run_sets(&tmp.path().join("o"), &[&set, "gx_bin=10"]);
    assert_refused(&o, "huge box", &["needs about", "cell list"]);
}

// ---------------------------------------------------------------------------
// Bad input writes nothing; never overwrite what is not ours
// ---------------------------------------------------------------------------

/// A `dt` above the stability limit left a config, a time-series header and
/// a GSD frame behind: the check now comes before the folder is made.
#[test]
fn an_unstable_dt_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("u");
    let o = run_sets(&out, &["n=256", "rho=0.84", "dt=0.05"]);
    assert_refused(&o, "dt=0.05", &["dt = 0.05", "stability limit"]);
    assert!(!out.exists(), "the refused run made {}", out.display());
}

/// Every bad start file is refused before the folder is made.
#[test]
fn bad_init_files_write_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let write = |name: &str, bytes: &[u8]| {
        let p = d.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    };
    let cases = [
        (write("garbage.xyz", b"hello world\n"), "init ="),
        (write("empty.xyz", b""), "init ="),
        (write("garbage.gsd", b"not a gsd file at all"), "init ="),
        (
            write(
                "nan.xyz",
                b"2\nLattice=\"10 0 0 0 10 0 0 0 1\" Properties=species:S:1:pos:R:3:radius:R:1\nH nan 1 0 0.5\nHe 2 2 0 0.7\n",
            ),
            "init =",
        ),
        (grid_file(d, "small.xyz", 16, 2.0), "box side"),
    ];
    for (i, (file, word)) in cases.iter().enumerate() {
        let out = d.join(format!("out-{i}"));
        let set = format!("init={}", file.display());
        let o = run_sets(&out, &[&set]);
        assert_refused(&o, &file.display().to_string(), &[word]);
        assert!(
            !out.exists(),
            "{}: the refused run made its folder",
            file.display()
        );
    }
}

/// `--out` into a folder that holds the user's own files replaced them,
/// exit 0. Refused now, with the rule of `sweep plan`; the files are as
/// they were.
#[test]
fn out_into_a_folder_of_someone_elses_files_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("mine");
    std::fs::create_dir(&dir).unwrap();
    let files = [
        ("config.toml", "my notes, not a shearjam config\n"),
        ("timeseries.csv", "a,b\n1,2\n"),
        ("final.xyz", "my own final.xyz\n"),
    ];
    for (f, text) in files {
        std::fs::write(dir.join(f), text).unwrap();
    }
    let o = run_sets(&dir, &["n=16", "rho=0.5", "strain=0.01", "transient=0"]);
    assert_refused(&o, "--out mine", &["did not write", "new or empty folder"]);
    for (f, text) in files {
        assert_eq!(
            std::fs::read_to_string(dir.join(f)).unwrap(),
            text,
            "{f} changed"
        );
    }
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), files.len());
    // sweep plan says the same of the same folder.
    let sweep = tmp.path().join("sweep.toml");
    std::fs::write(
        &sweep,
        "[run]\nstrain = 0.01\ntransient = 0\n[grid]\nseed = [1, 2]\n",
    )
    .unwrap();
    let o = run(&[
        "sweep",
        "plan",
        sweep.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_refused(
        &o,
        "sweep plan --out mine",
        &["did not write", "new or empty folder"],
    );
}

#[test]
fn out_slash_is_refused() {
    let o = run(&["run", "--quiet", "--out", "/", "--set", "n=16"]);
    assert_refused(&o, "--out /", &["--out /", "root folder"]);
}

/// `--set init=D/final.xyz --out D` overwrote its own start file.
#[test]
fn a_run_never_overwrites_its_own_start_file() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("D");
    let o = run_sets(&d, &["n=16", "rho=0.5", "strain=0.01", "transient=0"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let before = std::fs::read(d.join("final.xyz")).unwrap();
    let set = format!("init={}", d.join("final.xyz").display());
    let o = run_sets(&d, &[&set, "strain=0.01", "transient=0"]);
    assert_refused(
        &o,
        "init=D/final.xyz --out D",
        &["already holds a run", "--resume"],
    );
    assert_eq!(std::fs::read(d.join("final.xyz")).unwrap(), before);
    // D holding only the start file (the rest moved away) was overwritten.
    for e in std::fs::read_dir(&d).unwrap() {
        let p = e.unwrap().path();
        if p.file_name().unwrap() != "final.xyz" {
            std::fs::remove_file(p).unwrap();
        }
    }
    let o = run_sets(&d, &[&set, "strain=0.01", "transient=0"]);
    assert_refused(
        &o,
        "init=D/final.xyz --out D",
        &["did not write", "final.xyz"],
    );
    assert_eq!(std::fs::read(d.join("final.xyz")).unwrap(), before);
    assert_eq!(std::fs::read_dir(&d).unwrap().count(), 1);
}

// ---------------------------------------------------------------------------
// Resume: the checkpoint and the files must belong to the run
// ---------------------------------------------------------------------------

use std::process::Child;
use std::time::{Duration, Instant};

fn size(path: &Path) -> u64 {
    std::fs::metadata(path).map_or(0, |m| m.len())
}

/// A run of N = 256 (seed `seed`, strain `strain`, a checkpoint every
/// `every` seconds) in `out`, started in the background.
fn spawn_run(out: &Path, seed: u64, strain: f64, every: f64) -> Child {
    let mut c = cli!();
    c.args(["run", "--quiet", "--out", out.to_str().unwrap()]);
    for s in [
        "n=256".to_owned(),
        "rho=0.82".to_owned(),
        "sigma=2e-3".to_owned(),
        "transient=0.5".to_owned(),
        format!("seed={seed}"),
        format!("checkpoint_every={every}"),
        format!("strain={strain}"),
    ] {
        c.args(["--set", &s]);
    }
    c.spawn().unwrap()
}

/// SIGKILLs `child` once `ready` holds: a moment the test observes in the
/// folder, never a time (the clock only guards against a hang).
fn kill_when(mut child: Child, moment: &str, mut ready: impl FnMut() -> bool) {
    let start = Instant::now();
    while !ready() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the run ended ({status}) before {moment}: make it longer");
        }
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "hung: no {moment}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
}

/// A run SIGKILLed after its first timed checkpoint (the one before the
/// first step is then `checkpoint.prev`) and more output after it.
/// Strain 200 (millions of steps) is never reached.
fn killed_run(out: &Path, seed: u64) {
    let child = spawn_run(out, seed, 200.0, 1.0);
    let ts = out.join("timeseries.csv");
    let mut at = None;
    kill_when(child, "a checkpoint and output after it", || match at {
        None => {
            if out.join("checkpoint.prev").exists() {
                at = Some(size(&ts));
            }
            false
        }
        Some(s) => size(&ts) > s,
    });
    assert!(!out.join("summary.json").exists());
}

/// Every file of `dir` with its bytes, to see that a refused resume
/// changed nothing.
fn contents(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

/// Replaces `to` with the other run's `from`, made at least as long as `to`
/// was (the runs were killed at different moments), so that the resume
/// meets a file of the right length with the wrong bytes.
fn foreign_copy(from: &Path, to: &Path) {
    let mut bytes = std::fs::read(from).unwrap();
    let len = size(to) as usize;
    if bytes.len() < len {
        bytes.resize(len, b'\n');
    }
    std::fs::write(to, bytes).unwrap();
}

fn resume(dir: &Path) -> Output {
    run(&["run", "--quiet", "--resume", dir.to_str().unwrap()])
}

/// Another run's checkpoint copied in was resumed (exit 0, the other seed in
/// the summary, a torn time-series row); an edited config.toml was ignored;
/// a cut timeseries.csv was padded with NULs; another run's trajectory was
/// appended to. Each is refused now, naming what differs, and the folder is
/// left as it was.
#[test]
fn a_resume_refuses_files_of_another_run_and_changes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    killed_run(&a, 1);
    killed_run(&b, 2);
    let case = |name: &str, change: &dyn Fn(&Path), words: &[&str]| {
        let d = tmp.path().join(name);
        copy_dir(&a, &d);
        change(&d);
        let before = contents(&d);
        let o = resume(&d);
        assert_refused(&o, name, words);
        assert!(
            contents(&d) == before,
            "{name}: the refused resume changed the folder"
        );
    };
    case(
        "foreign-checkpoint",
        &|d| {
            std::fs::copy(b.join("checkpoint"), d.join("checkpoint")).unwrap();
            let _ = std::fs::remove_file(d.join("checkpoint.prev"));
        },
        &[
            "seed = 1 in config.toml, 2 in the checkpoint",
            "not this folder's run",
        ],
    );
    case(
        "edited-config",
        &|d| {
            let p = d.join("config.toml");
            let text = std::fs::read_to_string(&p).unwrap();
            std::fs::write(&p, text.replace("sigma = 0.002", "sigma = 0.003")).unwrap();
        },
        &["sigma = 0.003 in config.toml, 0.002 in the checkpoint"],
    );
    case(
        "cut-timeseries",
        &|d| {
            let f = std::fs::OpenOptions::new()
                .write(true)
                .open(d.join("timeseries.csv"))
                .unwrap();
            f.set_len(1000).unwrap();
        },
        &["timeseries.csv", "shorter than", "never padded"],
    );
    case(
        "foreign-timeseries",
        &|d| foreign_copy(&b.join("timeseries.csv"), &d.join("timeseries.csv")),
        &["timeseries.csv", "belongs to another run"],
    );
    case(
        "foreign-trajectory",
        &|d| foreign_copy(&b.join("trajectory.gsd"), &d.join("trajectory.gsd")),
        &["trajectory.gsd", "belongs to another run"],
    );
    case(
        "cut-trajectory",
        &|d| {
            let f = std::fs::OpenOptions::new()
                .write(true)
                .open(d.join("trajectory.gsd"))
                .unwrap();
            f.set_len(300).unwrap();
        },
        &["trajectory.gsd", "shorter than"],
    );
}

/// A checkpoint of the old format (version 2, before the image counts) gives one clear line, not a
/// decode failure.
#[test]
fn an_old_format_checkpoint_says_so_in_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("old");
    let o = run_sets(&d, &["n=16", "rho=0.5", "strain=0.01", "transient=0"]);
    assert!(o.status.success(), "{}", stderr(&o));
    for name in ["checkpoint", "checkpoint.prev"] {
        let p = d.join(name);
        let Ok(mut b) = std::fs::read(&p) else {
            continue;
        };
        b[20..24].copy_from_slice(&3u32.to_le_bytes());
        let n = b.len();
        // A well-formed old file: its own CRC is right.
        let crc = crc32(&b[..n - 4]);
        b[n - 4..].copy_from_slice(&crc.to_le_bytes());
        std::fs::write(&p, b).unwrap();
    }
    let o = resume(&d);
    assert_refused(
        &o,
        "old format",
        &["format version 3", "older shearjam", "reads version 5"],
    );
}

/// CRC-32 (IEEE), bit by bit: the checkpoint's trailer.
fn crc32(bytes: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in bytes {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ 0xedb8_8320
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// A deleted or garbage summary.json of a finished run was neither
/// rewritten nor reported: the resume writes it again, the same bytes, and
/// says so.
#[test]
fn a_resume_of_a_finished_run_rewrites_a_missing_or_broken_summary() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("done");
    let o = run_sets(&d, &["n=16", "rho=0.5", "strain=0.05", "transient=0"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let good = contents(&d);
    std::fs::remove_file(d.join("summary.json")).unwrap();
    std::fs::write(d.join("gx.csv"), "garbage").unwrap();
    let o = resume(&d);
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("rewrote") && err.contains("summary.json"),
        "{err}"
    );
    assert!(contents(&d) == good, "the rewritten folder differs");
    std::fs::write(d.join("summary.json"), "{\"n\": 16, \"sta").unwrap();
    let o = resume(&d);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(contents(&d) == good, "the rewritten folder differs");
}

/// A run killed before its first checkpoint could not be resumed ("no
/// checkpoint there") although its config.toml was in the folder: it starts
/// over from it now, and ends as the uninterrupted run, byte for byte. The
/// first checkpoint is written before the first step, so the folder such a
/// kill leaves is made here by removing it.
#[test]
fn a_run_killed_before_its_first_checkpoint_resumes_from_the_start() {
    let tmp = tempfile::tempdir().unwrap();
    let whole = tmp.path().join("whole");
    let mut c = spawn_run(&whole, 3, 6.0, 1e6);
    assert!(c.wait().unwrap().success());
    let killed = tmp.path().join("killed");
    let ts = killed.join("timeseries.csv");
    let child = spawn_run(&killed, 3, 6.0, 1e6);
    let header = shearjam::run::files::TIMESERIES_HEADER.len() as u64;
    kill_when(child, "rows in timeseries.csv", || size(&ts) > header);
    assert!(
        killed.join("checkpoint").exists(),
        "a run checkpoints before its first step"
    );
    for f in ["checkpoint", "checkpoint.prev"] {
        let _ = std::fs::remove_file(killed.join(f));
    }
    let o = resume(&killed);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in [
        "summary.json",
        "timeseries.csv",
        "gx.csv",
        "final.xyz",
        "trajectory.gsd",
        "config.toml",
    ] {
        let (x, y) = (
            std::fs::read(whole.join(f)).unwrap(),
            std::fs::read(killed.join(f)).unwrap(),
        );
        assert!(x == y, "{f} differs from the uninterrupted run's");
    }
}

// ---------------------------------------------------------------------------
// Sweeps
// ---------------------------------------------------------------------------

/// Deleting a point's lock file while it ran let a second `sweep run` run the
/// same point at once (NUL bytes, an unreadable GSD). The lock is on the
/// point's folder now; the second runner skips the point and, having only
/// skipped busy points, does not exit 0 ("all selected points complete")
/// but 4.
#[test]
fn a_deleted_lock_does_not_let_a_second_runner_in_and_busy_is_not_complete() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = plan_sweep(
        cli!(),
        tmp.path(),
        "long",
        "[run]\nn = 256\nrho = 0.82\nsigma = 2e-3\nstrain = 200\ntransient = 0.5\ncheckpoint_every = 1\n[grid]\nseed = [1]\n",
    );
    let point = point_dirs(&dir).remove(0);
    let first = cli!()
        .args(["sweep", "run", dir.to_str().unwrap()])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !point.join("checkpoint").exists() {
        assert!(start.elapsed() < Duration::from_secs(300), "no checkpoint");
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = std::fs::remove_file(point.join("lock"));
    let mut second = cli!()
        .args(["sweep", "run", dir.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = second.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > Duration::from_secs(60) {
            let _ = second.kill();
            let _ = Command::new("kill")
                .args(["-TERM", &first.id().to_string()])
                .status();
            panic!("the second runner is running the locked point");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let out = second.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let o = run(&["sweep", "status", dir.to_str().unwrap()]);
    let counts = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(Command::new("kill")
        .args(["-TERM", &first.id().to_string()])
        .status()
        .unwrap()
        .success());
    let mut first = first;
    assert_eq!(
        first.wait().unwrap().code(),
        Some(3),
        "the first runner checkpoints on SIGTERM"
    );
    assert!(text.contains("another process is running it"), "{text}");
    assert_eq!(
        status.code(),
        Some(4),
        "only busy points: exit 4, not 0: {text}"
    );
    assert!(
        counts
            .lines()
            .any(|l| l.split_whitespace().collect::<Vec<_>>() == ["running", "1"]),
        "{counts}"
    );
}

/// A truncated manifest.csv was read as a smaller sweep.
#[test]
fn a_cut_manifest_is_detected() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = plan_sweep(
        cli!(),
        tmp.path(),
        "four",
        "[run]\nn = 16\nrho = 0.5\nstrain = 0.01\ntransient = 0\n[grid]\nseed = [1, 2, 3, 4]\n",
    );
    let manifest = dir.join("manifest.csv");
    let text = std::fs::read_to_string(&manifest).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let at_row = lines[..lines.len() - 1].join("\n") + "\n";
    let mid_row = &text[..text.len() - 3];
    for (what, cut) in [("at a row", at_row.as_str()), ("in a row", mid_row)] {
        std::fs::write(&manifest, cut).unwrap();
        for cmd in ["run", "status", "collect"] {
            let o = run(&["sweep", cmd, dir.to_str().unwrap()]);
            assert_refused(
                &o,
                &format!("{what}: sweep {cmd}"),
                &["manifest.csv", "cut short"],
            );
        }
    }
    assert!(point_dirs(&dir)
        .iter()
        .all(|p| !p.join("timeseries.csv").exists()));
}

/// A garbage summary.json made the sweep count a point done. Now the point
/// is not complete until `sweep run` has written it again from the
/// checkpoint.
#[test]
fn a_sweep_point_with_a_broken_summary_is_not_done() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = plan_sweep(
        cli!(),
        tmp.path(),
        "two",
        "[run]\nn = 16\nrho = 0.5\nstrain = 0.02\ntransient = 0\n[grid]\nseed = [1, 2]\n",
    );
    let o = run(&["sweep", "run", dir.to_str().unwrap(), "--jobs", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let point = point_dirs(&dir).remove(0);
    let good = std::fs::read(point.join("summary.json")).unwrap();
    std::fs::write(point.join("summary.json"), "{\"n\": 16,").unwrap();
    let o = run(&["sweep", "status", dir.to_str().unwrap()]);
    let counts = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        counts
            .lines()
            .any(|l| l.split_whitespace().collect::<Vec<_>>() == ["done", "1"]),
        "{counts}"
    );
    let o = run(&["sweep", "run", dir.to_str().unwrap(), "--jobs", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read(point.join("summary.json")).unwrap(), good);
}

/// Values that were accepted and meant nothing: a misleading name of the
/// cubic interpolation, a NaN cut, a bootstrap of hours, a Slurm task of a
/// million CPUs. Each is refused in one line naming the value (clap's own
/// refusal of an unknown `--local` lists the accepted names), and nothing
/// is written.
#[test]
fn accepted_values_that_meant_nothing_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let table = tmp.path().join("none.csv");
    let t = table.to_str().unwrap();
    for (args, words) in [
        (
            vec!["analyze", "collapse", t, "--sigma-max", "nan"],
            vec!["--sigma-max NaN", "finite"],
        ),
        (
            vec!["analyze", "collapse", t, "--sigma-max=-1"],
            vec!["--sigma-max -1"],
        ),
        (
            vec!["analyze", "collapse", t, "--rho-window", "inf"],
            vec!["--rho-window inf"],
        ),
        (
            vec!["analyze", "collapse", t, "--min-overlap", "2"],
            vec!["--min-overlap 2", "[0, 1]"],
        ),
        (
            vec!["analyze", "collapse", t, "--bootstrap", "1000000000"],
            vec!["--bootstrap 1000000000", "100000"],
        ),
    ] {
        assert_refused(&run(&args), &format!("{args:?}"), &words);
    }
    let o = run(&["analyze", "collapse", t, "--local", "quadratic"]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        !err.contains("panicked") && err.contains("quadratic") && err.contains("cubic"),
        "{err}"
    );

    let dir = plan_sweep(
        cli!(),
        tmp.path(),
        "slurm",
        "[run]\nn = 16\nrho = 0.5\nstrain = 0.01\ntransient = 0\n[grid]\nsigma = [1e-3]\n",
    );
    let o = run(&[
        "sweep",
        "slurm",
        dir.to_str().unwrap(),
        "--points-per-task",
        "1000000",
    ]);
    assert_refused(
        &o,
        "points per task",
        &["--points-per-task 1000000", "1 to 256"],
    );
    assert!(
        !dir.join("sweep.sbatch").exists(),
        "a refused script was written"
    );
}

/// A second writer on a run folder: `run --resume DIR` (twice at once, or
/// while the run that made DIR is still going) and `run --out DIR` on it are
/// refused in one line while the first holds the folder's lock (the
/// message does not suggest `--resume` to a live run); once it has stopped
/// the resume runs. Likewise a point that `sweep run` is running.
#[test]
fn a_second_writer_on_a_running_folder_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("live");
    let mut child = spawn_run(&out, 5, 200.0, 1.0);
    let start = Instant::now();
    while !(out.join("checkpoint").exists() && size(&out.join("timeseries.csv")) > 200) {
        assert!(child.try_wait().unwrap().is_none(), "the run ended early");
        assert!(start.elapsed() < Duration::from_secs(300), "hung");
        std::thread::sleep(Duration::from_millis(5));
    }
    let before = size(&out.join("timeseries.csv"));
    let o = resume(&out);
    assert_refused(
        &o,
        "a resume of a live run",
        &["another process is running this run"],
    );
    let o = run_sets(&out, &["n=16"]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("another process is running it now") || err.contains("running now"),
        "{err}"
    );
    assert!(
        !err.contains("--resume"),
        "suggests --resume to a live run: {err}"
    );
    // The first run went on writing, untouched.
    assert!(child.try_wait().unwrap().is_none());
    assert!(size(&out.join("timeseries.csv")) >= before);
    child.kill().unwrap();
    child.wait().unwrap();
    // Stopped (killed: the kernel released the lock), the folder resumes:
    // its time series grows past where the killed run left it.
    let killed_at = size(&out.join("timeseries.csv"));
    let mut again = cli!();
    again.args(["run", "--quiet", "--resume", out.to_str().unwrap()]);
    let mut again = again.spawn().unwrap();
    let start = Instant::now();
    while size(&out.join("timeseries.csv")) <= killed_at {
        assert!(
            again.try_wait().unwrap().is_none(),
            "the resume did not run"
        );
        assert!(start.elapsed() < Duration::from_secs(300), "hung");
        std::thread::sleep(Duration::from_millis(5));
    }
    again.kill().unwrap();
    again.wait().unwrap();

    // A sweep's point while `sweep run` runs it.
    let dir = plan_sweep(
        cli!(),
        tmp.path(),
        "busy",
        "[run]\nn = 256\nrho = 0.82\nsigma = 2e-3\nstrain = 200\ntransient = 0\ncheckpoint_every = 1\n[grid]\nseed = [1]\n",
    );
    let point = point_dirs(&dir).remove(0);
    let mut sweep = cli!()
        .args(["sweep", "run", dir.to_str().unwrap(), "--jobs", "1"])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while size(&point.join("timeseries.csv")) < 200 {
        assert!(sweep.try_wait().unwrap().is_none(), "the sweep ended early");
        assert!(start.elapsed() < Duration::from_secs(300), "hung");
        std::thread::sleep(Duration::from_millis(5));
    }
    let o = resume(&point);
    assert_refused(
        &o,
        "a resume of a sweep's running point",
        &["another process is running this run"],
    );
    sweep.kill().unwrap();
    sweep.wait().unwrap();
}

/// Links planted in a run folder are never written through: the time
/// series and the trajectory as links to files outside (with the same bytes,
/// so every content check passes) make the resume refuse in one line that
/// says so; a `checkpoint.tmp` link to a file outside is replaced, not
/// followed, when the resumed run checkpoints. The files outside stay as
/// they were.
#[cfg(unix)]
#[test]
fn links_planted_in_a_run_folder_are_never_written_through() {
    use std::os::unix::fs::symlink;
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let outside = tmp.path().join("outside");
    std::fs::create_dir(&outside).unwrap();
    killed_run(&out, 11);
    for name in ["timeseries.csv", "trajectory.gsd"] {
        let real = out.join(name);
        let target = outside.join(name);
        std::fs::copy(&real, &target).unwrap();
        let kept = std::fs::read(&target).unwrap();
        std::fs::rename(&real, tmp.path().join(format!("{name}.real"))).unwrap();
        symlink(&target, &real).unwrap();
        let o = resume(&out);
        assert_refused(&o, name, &[name, "symbolic link"]);
        assert_eq!(
            std::fs::read(&target).unwrap(),
            kept,
            "{name}: written through the link"
        );
        std::fs::remove_file(&real).unwrap();
        std::fs::rename(tmp.path().join(format!("{name}.real")), &real).unwrap();
    }
    // The checkpoint's temporary name as a link outside: the resumed run
    // (stopped by SIGTERM once it has written output, so it checkpoints)
    // makes its own file.
    let victim = outside.join("victim");
    std::fs::write(&victim, "do not touch").unwrap();
    symlink(&victim, out.join("checkpoint.tmp")).unwrap();
    let ts = out.join("timeseries.csv");
    let at = size(&ts);
    let mut child = cli!()
        .args(["run", "--quiet", "--resume", out.to_str().unwrap()])
        .spawn()
        .unwrap();
    let start = Instant::now();
    while size(&ts) <= at {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the resume ended early"
        );
        assert!(start.elapsed() < Duration::from_secs(300), "hung");
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap()
        .success());
    assert_eq!(child.wait().unwrap().code(), Some(3));
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "do not touch");
    assert!(!std::fs::symlink_metadata(out.join("checkpoint.tmp"))
        .is_ok_and(|m| m.file_type().is_symlink()));
}

/// A start file with two disks on one spot was accepted: their force has
/// no direction there, the pair never separated, and the step fell to
/// ~5e-8 (a day's run, gigabytes written). Such a pair is refused before
/// anything is written, naming both disks, also when the two are images of
/// each other across the sheared boundary; a heavy but physical overlap
/// runs.
#[test]
fn a_start_file_with_two_disks_on_one_spot_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let grid = grid_file(d, "grid.xyz", 16, 7.0);
    let base = xyz::read_xyz(&grid).unwrap();
    let shifted = |name: &str, edit: &dyn Fn(&mut Snapshot)| {
        let mut s = base.clone();
        edit(&mut s);
        let p = d.join(name);
        xyz::save_xyz(&p, &s).unwrap();
        p
    };
    let same = shifted("same.xyz", &|s| {
        s.x[5] = s.x[2];
        s.y[5] = s.y[2];
    });
    // Disk 3 just below the top edge, disk 9 just above the bottom one at
    // the same reduced x (lab x = x + gamma y): one spot, seen through the
    // Lees-Edwards image, which is offset by gamma * ly.
    let across = shifted("across.xyz", &|s| {
        s.gamma = 0.25;
        s.y[3] = s.ly - 1e-9;
        s.y[9] = 1e-9;
        s.x[9] = s.x[3];
    });
    for (file, words) in [
        (&same, ["particles 2 and 5"]),
        (&across, ["particles 3 and 9"]),
    ] {
        let out = d.join(format!(
            "out-{}",
            file.file_stem().unwrap().to_str().unwrap()
        ));
        let set = format!("init={}", file.display());
        let o = run_sets(&out, &[&set, "strain=0.01", "transient=0"]);
        assert_refused(
            &o,
            &file.display().to_string(),
            &[words[0], "contact distance"],
        );
        assert!(
            !out.exists(),
            "{}: the refused run made its folder",
            file.display()
        );
    }
    let heavy = shifted("heavy.xyz", &|s| {
        s.x[5] = s.x[4] + 0.3;
        s.y[5] = s.y[4];
    });
    let out = d.join("out-heavy");
    let set = format!("init={}", heavy.display());
    let o = run_sets(&out, &[&set, "strain=0.01", "transient=0"]);
    assert!(
        o.status.success(),
        "a physical overlap is refused: {}",
        stderr(&o)
    );
}
