//! Seeded storms of SIGKILL on `shearjam run` and `shearjam sweep run`: at
//! least 20 kills each, at moments the test observes (the folder appearing,
//! output reaching the disk, a checkpoint's temporary file appearing or the
//! checkpoint changing, a point starting or finishing), picked by a seeded
//! generator, never after a fixed sleep. Then a resume to the end must give
//! exactly the uninterrupted run's folder, and the sweep the uninterrupted
//! table. Passes in the test and the release profile alike (CI runs both):
//! every moment is an event, and the runs are sized to the measured speed.

use rand_core::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use shearjam_tests::cli;
use shearjam_tests::{fast_output_sets, with_sets};
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus, Output, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The storm's seed (change it to see other storms; every one must pass).
const SEED: u64 = 15;
/// Kills per storm.
const KILLS: usize = 22;
/// Of them, at most this many wait for a checkpoint (each lets the run
/// advance by up to a checkpoint interval, a second of wall time); the
/// runs are sized to outlast that many with room to spare.
const CHECKPOINT_KILLS: usize = 8;

fn run(args: &[&str]) -> Output {
    cli!().args(args).output().expect("the binary runs")
}

fn ok(args: &[&str]) -> String {
    let o = run(args);
    assert!(
        o.status.success(),
        "shearjam {args:?} failed ({:?}):\n{}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn len(path: &Path) -> u64 {
    std::fs::metadata(path).map_or(0, |m| m.len())
}

/// What changes when a file is rewritten or replaced: its inode (a rename
/// over it), length and modification time; `None` when it is absent.
fn signature(path: &Path) -> Option<(u64, u64, i64, i64)> {
    std::fs::metadata(path)
        .ok()
        .map(|m| (m.ino(), m.len(), m.mtime(), m.mtime_nsec()))
}

/// Every file under `dir` but `run.log` (wall-clock times) by its relative
/// path; `progress.json` without its wall-clock line.
fn tree(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.file_name().unwrap() != "run.log" {
                let rel = p.strip_prefix(dir).unwrap().to_string_lossy().into_owned();
                let name = p.file_name().unwrap().to_string_lossy().into_owned();
                let bytes = shearjam_tests::comparable(&name, std::fs::read(&p).unwrap());
                out.insert(rel, bytes);
            }
        }
    }
    out
}

/// The two folders hold the same files with the same bytes (`run.log`
/// aside), `trajectory.gsd` and the checkpoints included.
fn assert_same_tree(whole: &Path, stormed: &Path) {
    let (a, b) = (tree(whole), tree(stormed));
    assert_eq!(
        a.keys().collect::<Vec<_>>(),
        b.keys().collect::<Vec<_>>(),
        "the stormed folder holds other files than the uninterrupted one"
    );
    for (name, bytes) in &a {
        // `checkpoint.prev` is whichever checkpoint came before the last,
        // which depends on when the sessions' wall-clock intervals fell.
        if name.ends_with("checkpoint.prev") {
            continue;
        }
        assert!(
            *bytes == b[name],
            "{name} differs between the uninterrupted and the stormed run"
        );
    }
}

/// The moments a kill is sent at.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Moment {
    /// The process has done something on disk: the run's folder appeared
    /// (a new run) or its `timeseries.csv` changed length (cut back to the
    /// checkpoint, or grown). Before any checkpoint of this session.
    Started,
    /// `k` more blocks of output reached the disk in this session.
    Output(u64),
    /// A checkpoint is being written: its temporary file appeared, or the
    /// checkpoint was replaced (polled every 100 µs).
    CheckpointWrite,
    /// A checkpoint was written and output written after it.
    AfterCheckpoint,
}

fn pick(rng: &mut Pcg64, checkpoint_kills: usize) -> Moment {
    let r = rng.next_u32() % 100;
    let cheap = checkpoint_kills >= CHECKPOINT_KILLS;
    match r {
        0..=29 => Moment::Started,
        30..=59 => Moment::Output(1 + u64::from(rng.next_u32() % 3)),
        60..=84 if !cheap => Moment::CheckpointWrite,
        _ if !cheap => Moment::AfterCheckpoint,
        _ => Moment::Output(1),
    }
}

/// Waits until `ready` holds, polling every 100 µs (the checkpoint's
/// temporary file lives for milliseconds; a busy loop would take a core
/// from the run it watches), then SIGKILLs `child`. A run that ends first is
/// a failure saying to make it longer; the only clock guards against a
/// hang.
fn kill_when(child: &mut Child, what: &str, mut ready: impl FnMut() -> bool) -> ExitStatus {
    let t0 = Instant::now();
    while !ready() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the process ended ({status}) before {what}: make the run longer");
        }
        assert!(
            t0.elapsed() < Duration::from_secs(300),
            "hung: no sign of {what} in five minutes"
        );
        std::thread::sleep(Duration::from_micros(100));
    }
    child.kill().unwrap();
    let status = child.wait().unwrap();
    assert!(!status.success(), "killed, yet it exited 0");
    status
}

/// The `timeseries.csv` block size: the run's writer reaches the disk in
/// pieces of this many bytes.
const BLOCK: u64 = 8192;

/// The uninterrupted run, its strain target doubled until it takes at
/// least `min_wall_s` here, in this profile.
fn sized_run(tmp: &Path, min_wall_s: f64) -> (PathBuf, Vec<String>) {
    let mut strain = 3.0;
    loop {
        let dir = tmp.join(format!("whole-{strain}"));
        let sets = fast_output_sets(strain);
        let t0 = Instant::now();
        ok(&with_sets(&["run", "--quiet", "--out", s(&dir)], &sets));
        let wall = t0.elapsed().as_secs_f64();
        if wall >= min_wall_s || strain >= 3.0 * 256.0 {
            eprintln!("uninterrupted run: strain {strain} in {wall:.1} s");
            return (dir, sets);
        }
        strain = grown(strain, min_wall_s / wall);
    }
}

/// The strain target `factor` times `strain` and a little more (the wall
/// time is about linear in it), at least 1.5 times `strain`, to one decimal.
fn grown(strain: f64, factor: f64) -> f64 {
    (strain * (1.15 * factor).max(1.5) * 10.0).ceil() / 10.0
}

#[test]
fn a_run_killed_22_times_at_seeded_moments_resumes_bit_for_bit() {
    let tmp = tempfile::tempdir().unwrap();
    let (whole, sets) = sized_run(tmp.path(), 1.25 * CHECKPOINT_KILLS as f64);
    let dir = tmp.path().join("stormed");
    let ts = dir.join("timeseries.csv");
    let ck = dir.join("checkpoint");
    let tmp_ck = dir.join("checkpoint.tmp");
    let mut rng = Pcg64::seed_from_u64(SEED);
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    let mut checkpoint_kills = 0;
    let mut torn_writes = 0;
    let mut before_first_checkpoint = 0;
    let t0 = Instant::now();
    for k in 0..KILLS {
        // The first two kills hit a new run before it has any checkpoint.
        let moment = if k < 2 {
            [Moment::Started, Moment::Output(1)][k]
        } else {
            pick(&mut rng, checkpoint_kills)
        };
        let fresh = !dir.join("config.toml").exists();
        let mut child = if fresh {
            if dir.exists() {
                // A kill before `config.toml` was written leaves an empty
                // folder, which `--out` takes.
                assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0);
            }
            cli!()
                .args(with_sets(&["run", "--quiet", "--out", s(&dir)], &sets))
                .spawn()
                .unwrap()
        } else {
            cli!()
                .args(["run", "--quiet", "--resume", s(&dir)])
                .spawn()
                .unwrap()
        };
        let ts0 = if fresh { None } else { Some(len(&ts)) };
        let ck0 = signature(&ck);
        let mut low = ts0.unwrap_or(0);
        let mut after: Option<u64> = None;
        let mut tmp_seen = false;
        kill_when(&mut child, &format!("{moment:?}"), || match moment {
            Moment::Started => match ts0 {
                None => dir.join("config.toml").exists(),
                Some(n) => len(&ts) != n,
            },
            Moment::Output(b) => {
                let n = len(&ts);
                low = low.min(n);
                n >= low + b * BLOCK
            }
            Moment::CheckpointWrite => {
                tmp_seen = tmp_ck.exists();
                tmp_seen || signature(&ck) != ck0
            }
            Moment::AfterCheckpoint => match after {
                None => {
                    if signature(&ck) != ck0 {
                        after = Some(len(&ts));
                    }
                    false
                }
                Some(n) => len(&ts) > n,
            },
        });
        if matches!(moment, Moment::CheckpointWrite | Moment::AfterCheckpoint) {
            checkpoint_kills += 1;
        }
        torn_writes += usize::from(tmp_seen);
        before_first_checkpoint += usize::from(!ck.exists());
        *seen.entry(format!("{moment:?}")).or_default() += 1;
        assert!(
            !dir.join("summary.json").exists(),
            "the run finished during the storm: make it longer"
        );
    }
    let storm_s = t0.elapsed().as_secs_f64();
    eprintln!(
        "{KILLS} kills in {storm_s:.1} s (seed {SEED}): {seen:?}; {torn_writes} with the checkpoint's temporary file on disk; {before_first_checkpoint} before any checkpoint"
    );
    // The first two kills hit the new run at its start and first output,
    // which now come just after its first checkpoint (written before the
    // first step): a kill before any checkpoint needs the moment between
    // config.toml and that checkpoint, too short to aim at without timing.
    // The folder such a kill leaves is made by hand in hostile.rs and
    // folders_trusted.rs and resumed there.
    assert!(checkpoint_kills >= 1, "no kill at a checkpoint write");
    ok(&["run", "--quiet", "--resume", s(&dir)]);
    assert_same_tree(&whole, &dir);
}

// ---------------------------------------------------------------------------
// The sweep
// ---------------------------------------------------------------------------

fn manifest(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("manifest.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().to_owned())
        .collect()
}

fn points(dir: &Path) -> Vec<PathBuf> {
    manifest(dir)
        .into_iter()
        .map(|id| dir.join("points").join(id))
        .collect()
}

fn complete(dir: &Path) -> usize {
    points(dir)
        .iter()
        .filter(|p| p.join("summary.json").exists())
        .count()
}

fn sweep_text(strain: f64) -> String {
    format!(
        "[run]\nn = 24\nsigma = 1e-4\nstrain = {strain}\ntransient = 0.05\ncheckpoint_every = 1\n\
         [grid]\nrho = [0.76, 0.78]\nseed = [1, 2, 3]\n"
    )
}

/// A `sweep run --jobs 2` whose stdout lines are collected as they come.
fn spawn_sweep(dir: &Path) -> (Child, Arc<Mutex<Vec<String>>>) {
    let mut child = cli!()
        .args(["sweep", "run", s(dir), "--jobs", "2"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let lines = Arc::new(Mutex::new(Vec::new()));
    let out = child.stdout.take().unwrap();
    let sink = Arc::clone(&lines);
    std::thread::spawn(move || {
        for l in BufReader::new(out).lines() {
            match l {
                Ok(l) => sink.lock().unwrap().push(l),
                Err(_) => break,
            }
        }
    });
    (child, lines)
}

/// Kills of the sweep at a checkpoint write (each lets both jobs advance by
/// up to a second).
const SWEEP_CHECKPOINT_KILLS: usize = 5;
/// The uninterrupted sweep (6 points, 2 jobs) takes at least this long: a
/// point then takes a third of it, and the storm's one kill after a point
/// finishes plus its checkpoint kills leave half the work or more to do.
const SWEEP_MIN_WALL_S: f64 = 18.0;

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum SweepMoment {
    /// The runner printed that it started a point.
    PointStarted,
    /// A running point's output reached the disk.
    Output,
    /// A point's checkpoint is being written or was replaced.
    CheckpointWrite,
    /// One more point finished (its `summary.json` appeared).
    PointDone,
}

#[test]
fn a_sweep_killed_22_times_at_seeded_moments_gives_the_uninterrupted_table() {
    let tmp = tempfile::tempdir().unwrap();
    // The uninterrupted sweep, sized to outlast the kills that let it advance.
    let mut strain = 3.0;
    let (whole, text) = loop {
        let text = sweep_text(strain);
        let file = tmp.path().join(format!("sweep-{strain}.toml"));
        std::fs::write(&file, &text).unwrap();
        let whole = tmp.path().join(format!("whole-{strain}"));
        let t0 = Instant::now();
        ok(&["sweep", "plan", s(&file), "--out", s(&whole)]);
        ok(&["sweep", "run", s(&whole), "--jobs", "2"]);
        let wall = t0.elapsed().as_secs_f64();
        let min = SWEEP_MIN_WALL_S;
        if wall >= min || strain >= 3.0 * 256.0 {
            eprintln!("uninterrupted sweep: strain {strain} in {wall:.1} s");
            break (whole, file);
        }
        strain = grown(strain, min / wall);
    };
    ok(&["sweep", "collect", s(&whole)]);

    let dir = tmp.path().join("stormed");
    ok(&["sweep", "plan", s(&text), "--out", s(&dir)]);
    let mut rng = Pcg64::seed_from_u64(SEED + 1);
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    let mut slow_kills = 0;
    let done_at = 2 + (rng.next_u32() % 10) as usize;
    let t0 = Instant::now();
    for k in 0..KILLS {
        // One kill just after a point finishes (each lets the sweep advance
        // by a whole point per job), at a seeded place in the storm.
        let r = rng.next_u32() % 100;
        let moment = match r {
            _ if k == done_at => SweepMoment::PointDone,
            0..=44 => SweepMoment::PointStarted,
            45..=74 => SweepMoment::Output,
            _ if slow_kills >= SWEEP_CHECKPOINT_KILLS => SweepMoment::PointStarted,
            _ => SweepMoment::CheckpointWrite,
        };
        let pts = points(&dir);
        let ts0: Vec<u64> = pts.iter().map(|p| len(&p.join("timeseries.csv"))).collect();
        let ck0: Vec<_> = pts
            .iter()
            .map(|p| signature(&p.join("checkpoint")))
            .collect();
        let done0 = complete(&dir);
        let (mut child, lines) = spawn_sweep(&dir);
        kill_when(&mut child, &format!("{moment:?}"), || match moment {
            SweepMoment::PointStarted => lines
                .lock()
                .unwrap()
                .iter()
                .any(|l| l.starts_with("[sweep] start")),
            SweepMoment::Output => pts.iter().zip(&ts0).any(|(p, &n)| {
                !p.join("summary.json").exists() && len(&p.join("timeseries.csv")) > n.max(1)
            }),
            SweepMoment::CheckpointWrite => pts.iter().zip(&ck0).any(|(p, c)| {
                p.join("checkpoint.tmp").exists() || signature(&p.join("checkpoint")) != *c
            }),
            SweepMoment::PointDone => complete(&dir) > done0,
        });
        if moment == SweepMoment::CheckpointWrite {
            slow_kills += 1;
        }
        *seen.entry(format!("{moment:?}")).or_default() += 1;
        assert!(
            complete(&dir) < pts.len(),
            "the sweep finished during the storm (kill {k}, {seen:?}): make it longer"
        );
    }
    eprintln!(
        "{KILLS} kills of the sweep in {:.1} s (seed {}): {seen:?}",
        t0.elapsed().as_secs_f64(),
        SEED + 1
    );
    let st = ok(&["sweep", "status", s(&dir)]);
    assert!(st.contains("running      0"), "{st}");
    ok(&["sweep", "run", s(&dir), "--jobs", "2"]);
    ok(&["sweep", "collect", s(&dir)]);
    let a = std::fs::read(whole.join("summary.csv")).unwrap();
    let b = std::fs::read(dir.join("summary.csv")).unwrap();
    assert!(a == b, "the tables differ");
    for (p, q) in points(&whole).iter().zip(points(&dir)) {
        for f in [
            "summary.json",
            "timeseries.csv",
            "gx.csv",
            "final.xyz",
            "trajectory.gsd",
            "config.toml",
        ] {
            let x = std::fs::read(p.join(f)).unwrap();
            let y = std::fs::read(q.join(f)).unwrap();
            assert!(x == y, "{}: {f} differs", q.display());
        }
    }
}
