//! `shearjam sweep` end to end: deterministic plans and the paper's N rule,
//! shards that cover every point once, a failing point that stops nothing, a
//! sweep killed (SIGKILL, then SIGTERM) and resumed to the same table as an
//! uninterrupted one, and a real single-node Slurm running the sweep as a job
//! array from the script `shearjam sweep slurm` prints.

use shearjam_tests::cli;
use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufRead, BufReader};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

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

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// Every file under `dir`, by relative path, with its bytes.
fn tree(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().to_string_lossy().into_owned();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

/// `(index, id)` of the manifest.
fn manifest(dir: &Path) -> Vec<(usize, String)> {
    std::fs::read_to_string(dir.join("manifest.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let mut c = l.split(',');
            (c.next().unwrap().parse().unwrap(), c.next().unwrap().into())
        })
        .collect()
}

fn point(dir: &Path, id: &str) -> PathBuf {
    dir.join("points").join(id)
}

/// Indices of the points a `sweep run` output says it started.
fn started(stdout: &str) -> Vec<usize> {
    stdout
        .lines()
        .filter_map(|l| l.strip_prefix("[sweep] start"))
        .map(|rest| rest.split_whitespace().next().unwrap().parse().unwrap())
        .collect()
}

/// Completed sessions in a point's run.log (one block per finished run).
fn sessions(pdir: &Path) -> usize {
    std::fs::read_to_string(pdir.join("run.log"))
        .map(|t| t.lines().filter(|l| l.starts_with("status ")).count())
        .unwrap_or(0)
}

#[test]
fn planning_is_deterministic_and_the_papers_n_rule_works() {
    let tmp = tempfile::tempdir().unwrap();
    let file = write(
        tmp.path(),
        "paper.toml",
        "# The paper's grid, in small.\n\
         [run]\nstrain = 20\ntransient = 2\n\
         [grid]\nrho = [0.83, 0.844, 0.85]\nsigma = { geomspace = [1e-4, 1e-2, 3] }\nseed = [1, 2]\nn = 1024\n\
         [[rule]]\nwhen = \"rho >= 0.844\"\nset = { n = 2048 }\n",
    );
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    ok(&["sweep", "plan", s(&file), "--out", s(&a)]);
    ok(&["sweep", "plan", s(&file), "--out", s(&b)]);
    let ta = tree(&a);
    assert_eq!(ta, tree(&b), "two plans of one file differ");
    assert_eq!(ta["sweep.toml"], std::fs::read(&file).unwrap());
    // Re-planning is a no-op.
    let again = ok(&["sweep", "plan", s(&file), "--out", s(&a)]);
    assert!(again.contains("nothing to do"), "{again}");
    assert_eq!(tree(&a), ta);

    let m = manifest(&a);
    assert_eq!(m.len(), 3 * 3 * 2);
    let text = std::fs::read_to_string(a.join("manifest.csv")).unwrap();
    assert_eq!(text.lines().next().unwrap(), "index,id,n,rho,sigma,seed");
    assert_eq!(
        text.lines().nth(1).unwrap(),
        "0,n1024_rho0.83_sigma1e-4_seed1,1024,8.3e-1,1e-4,1"
    );
    for (i, id) in &m {
        let pdir = point(&a, id);
        let cfg = shearjam::config::load(Some(&pdir.join("config.toml")), &[])
            .unwrap()
            .config;
        let want_n = if cfg.rho >= 0.844 { 2048 } else { 1024 };
        assert_eq!(cfg.n, want_n, "point {i} {id}");
        assert_eq!((cfg.strain, cfg.transient), (Some(20.0), 2.0));
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(pdir.join("value.json")).unwrap())
                .unwrap();
        assert_eq!(v["n"], want_n as u64);
        assert_eq!(v["rho"].as_f64(), Some(cfg.rho));
        assert_eq!(v["sigma"].as_f64(), Some(cfg.sigma));
        assert_eq!(v["seed"].as_u64(), Some(cfg.seed));
    }
    // The middle sigma is 1e-3 exactly, seeds vary fastest.
    assert_eq!(m[2].1, "n1024_rho0.83_sigma1e-3_seed1");
    assert_eq!(m[17].1, "n2048_rho0.85_sigma1e-2_seed2");

    // Another file over the plan is refused, and so is a bad file.
    let other = write(tmp.path(), "other.toml", "[grid]\nrho = [0.8]\n");
    let o = run(&["sweep", "plan", s(&other), "--out", s(&a)]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("another sweep file"), "{err}");
    assert_eq!(tree(&a), ta);
    for (text, want) in [
        ("[grid]\nsigmaa = [1]\n", "grid.sigmaa: unknown key"),
        (
            "[grid]\nsigma = [-1e-3]\n",
            "sigma = -0.001 is out of range",
        ),
        (
            "[grid]\nrho = [0.8]\n[[rule]]\nwhen = \"rho ~ 1\"\nset = { n = 64 }\n",
            "rule 1: when = \"rho ~ 1\"",
        ),
    ] {
        let f = write(tmp.path(), "bad.toml", text);
        let out = tmp.path().join("bad");
        let o = run(&["sweep", "plan", s(&f), "--out", s(&out)]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{text}: {err}");
        assert!(err.contains(want), "{text}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(!out.join("manifest.csv").exists());
    }
}

/// Seven quick points: rho = 0.76, 0.77, ..., 0.82.
const SEVEN: &str = "[run]\nn = 16\nsigma = 1e-3\nstrain = 0.05\ntransient = 0.01\n\
                     [grid]\nrho = { linspace = [0.76, 0.82, 7] }\n";

#[test]
fn shards_cover_every_point_exactly_once() {
    let tmp = tempfile::tempdir().unwrap();
    let file = write(tmp.path(), "seven.toml", SEVEN);
    for k in 1..=5usize {
        let dir = tmp.path().join(format!("k{k}"));
        ok(&["sweep", "plan", s(&file), "--out", s(&dir)]);
        let mut count = [0usize; 7];
        for i in 0..k {
            let shard = format!("{i}/{k}");
            let out = ok(&["sweep", "run", s(&dir), "--shard", &shard, "--jobs", "1"]);
            for p in started(&out) {
                assert_eq!(p % k, i, "shard {shard} ran point {p}");
                count[p] += 1;
            }
        }
        assert_eq!(count, [1; 7], "K = {k}: points started per index");
        for (i, id) in manifest(&dir) {
            assert_eq!(sessions(&point(&dir, &id)), 1, "K = {k}, point {i}");
        }
        let status = ok(&["sweep", "status", s(&dir)]);
        let done: usize = ["done", "jammed"]
            .iter()
            .map(|w| {
                let line = status
                    .lines()
                    .find(|l| l.split_whitespace().next() == Some(w))
                    .unwrap();
                line.split_whitespace()
                    .last()
                    .unwrap()
                    .parse::<usize>()
                    .unwrap()
            })
            .sum();
        assert_eq!(done, 7, "{status}");
    }

    // The Slurm array variables choose the same shares.
    let dir = tmp.path().join("env");
    ok(&["sweep", "plan", s(&file), "--out", s(&dir)]);
    let with_env = |vars: &[(&str, &str)], extra: &[&str]| {
        let mut c = cli!();
        c.args(["sweep", "run", s(&dir), "--jobs", "1"]).args(extra);
        for (k, v) in vars {
            c.env(k, v);
        }
        let o = c.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        started(&String::from_utf8_lossy(&o.stdout))
    };
    assert_eq!(with_env(&[("SLURM_ARRAY_TASK_ID", "2")], &[]), [2]);
    assert_eq!(
        with_env(
            &[
                ("SLURM_ARRAY_TASK_ID", "1"),
                ("SLURM_ARRAY_TASK_COUNT", "3")
            ],
            &[]
        ),
        [1, 4]
    );
    // An explicit --index wins over the variables.
    assert_eq!(
        with_env(
            &[
                ("SLURM_ARRAY_TASK_ID", "0"),
                ("SLURM_ARRAY_TASK_COUNT", "3")
            ],
            &["--index", "6"]
        ),
        [6]
    );
    let o = run(&["sweep", "run", s(&dir), "--index", "7"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--index 7: the plan has 7 points"));
}

#[test]
fn a_failing_point_is_recorded_and_stops_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    // dt = 0.9 is far above the stability limit: the run refuses it.
    let file = write(
        tmp.path(),
        "f.toml",
        "[run]\nn = 16\nrho = 0.8\nstrain = 0.05\ntransient = 0.01\n\
         [grid]\nseed = [1, 2, 3]\n\
         [[rule]]\nwhen = \"seed == 2\"\nset = { dt = 0.9 }\n",
    );
    let dir = tmp.path().join("f");
    ok(&["sweep", "plan", s(&file), "--out", s(&dir)]);
    let o = run(&["sweep", "run", s(&dir), "--jobs", "2"]);
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    let m = manifest(&dir);
    assert_eq!(m[1].1, "seed2_dt0.9");
    let failed = std::fs::read_to_string(point(&dir, &m[1].1).join("failed")).unwrap();
    assert!(failed.contains("stability limit"), "{failed}");
    for i in [0, 2] {
        assert!(point(&dir, &m[i].1).join("summary.json").exists());
    }
    let status = ok(&["sweep", "status", s(&dir)]);
    assert!(status.contains("failed       1"), "{status}");
    assert!(status.contains("failed 1 seed2_dt0.9: "), "{status}");
    let out = ok(&["sweep", "collect", s(&dir)]);
    assert!(
        out.contains("2 rows (1 incomplete point(s) left out)"),
        "{out}"
    );
    let rows = shearjam::table::read_table(&dir.join("summary.csv")).unwrap();
    assert_eq!(rows.iter().map(|r| r.index).collect::<Vec<_>>(), [0, 2]);
}

/// Six points of 140000 to 650000 steps each (1 to 4.5 s in the test
/// profile on a 2-core machine), checkpointing every second; each point's
/// `timeseries.csv` grows on disk in 8 KiB pieces, 30 to 130 of them.
const SIX: &str =
    "[run]\nn = 24\nsigma = 1e-4\nstrain = 3\ntransient = 0.05\ncheckpoint_every = 1\n\
                   [grid]\nrho = [0.76, 0.78]\nseed = [1, 2, 3]\n";

/// A running `sweep run` whose stdout lines are collected as they come.
struct Running {
    child: Child,
    lines: Arc<Mutex<Vec<String>>>,
}

fn spawn_run(dir: &Path) -> Running {
    let mut child = cli!()
        .args(["sweep", "run", s(dir), "--jobs", "2"])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let lines = Arc::new(Mutex::new(Vec::new()));
    let out = child.stdout.take().unwrap();
    let sink = Arc::clone(&lines);
    std::thread::spawn(move || {
        for l in BufReader::new(out).lines() {
            sink.lock().unwrap().push(l.unwrap());
        }
    });
    Running { child, lines }
}

impl Running {
    /// The stdout lines so far.
    fn stdout(&self) -> String {
        self.lines.lock().unwrap().join("\n")
    }

    /// Waits until `ready` (given the stdout so far) holds, then sends
    /// `signal`; returns the exit status and the whole output. The moment is
    /// one the test observes, never a time: a sweep that ends before it
    /// fails and says so. The only clock guards against a hang.
    fn signal_when(
        mut self,
        signal: &str,
        mut ready: impl FnMut(&str) -> bool,
    ) -> (std::process::ExitStatus, String) {
        let t0 = Instant::now();
        while !ready(&self.stdout()) {
            if let Some(status) = self.child.try_wait().unwrap() {
                panic!(
                    "the sweep ended ({status}) before the moment to send {signal}: make the points longer\n{}",
                    self.stdout()
                );
            }
            assert!(
                t0.elapsed() < Duration::from_secs(300),
                "hung: no moment to send {signal} in five minutes"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        let pid = self.child.id().to_string();
        assert!(Command::new("kill")
            .args([signal, &pid])
            .status()
            .unwrap()
            .success());
        let status = self.child.wait().unwrap();
        // The reader thread has seen the end of stdout once the lines stop
        // growing after the exit (the pipe is closed by then).
        let mut seen = usize::MAX;
        while self.lines.lock().unwrap().len() != seen {
            seen = self.lines.lock().unwrap().len();
            std::thread::sleep(Duration::from_millis(50));
        }
        let text = self.stdout();
        (status, text)
    }
}

fn complete(dir: &Path) -> BTreeSet<String> {
    manifest(dir)
        .into_iter()
        .filter(|(_, id)| point(dir, id).join("summary.json").exists())
        .map(|(_, id)| id)
        .collect()
}

fn len(path: &Path) -> u64 {
    std::fs::metadata(path).map_or(0, |m| m.len())
}

/// An incomplete point whose `timeseries.csv` is longer than `than(id)`
/// bytes: it is running, and has taken steps whose output is on disk.
fn progressed(dir: &Path, than: impl Fn(&str) -> u64) -> bool {
    manifest(dir).into_iter().any(|(_, id)| {
        let p = point(dir, &id);
        !p.join("summary.json").exists() && len(&p.join("timeseries.csv")) > than(&id)
    })
}

/// The length of `timeseries.csv`'s header line, from a finished point.
fn header_len(dir: &Path) -> u64 {
    let (_, id) = manifest(dir).swap_remove(0);
    let text = std::fs::read_to_string(point(dir, &id).join("timeseries.csv")).unwrap();
    text.lines().next().unwrap().len() as u64 + 1
}

#[test]
fn a_killed_sweep_resumes_to_the_uninterrupted_table() {
    let tmp = tempfile::tempdir().unwrap();
    let file = write(tmp.path(), "six.toml", SIX);
    let (whole, cut) = (tmp.path().join("whole"), tmp.path().join("cut"));
    let t0 = Instant::now();
    ok(&["sweep", "plan", s(&file), "--out", s(&whole)]);
    ok(&["sweep", "run", s(&whole), "--jobs", "2"]);
    let whole_s = t0.elapsed().as_secs_f64();
    ok(&["sweep", "collect", s(&whole)]);
    let header = header_len(&whole);

    ok(&["sweep", "plan", s(&file), "--out", s(&cut)]);
    // 1. SIGKILL once a point is complete and another is running with
    //    output on disk: at least three points are incomplete then.
    let (status, _) = spawn_run(&cut).signal_when("-KILL", |_| {
        !complete(&cut).is_empty() && progressed(&cut, |_| header)
    });
    assert!(!status.success());
    let before = complete(&cut);
    assert!(before.len() < 6, "everything finished before the kill");
    let st = ok(&["sweep", "status", s(&cut)]);
    assert!(st.contains("running      0"), "{st}");

    // 2. SIGTERM once a point this run started has written output since it
    //    started (a resumed point first cuts its files back to its
    //    checkpoint): the running points checkpoint, exit 3.
    let index_of: BTreeMap<String, usize> =
        manifest(&cut).into_iter().map(|(i, id)| (id, i)).collect();
    let mut at_start: BTreeMap<String, u64> = BTreeMap::new();
    let (status, out) = spawn_run(&cut).signal_when("-TERM", |stdout| {
        for i in started(stdout) {
            let id = manifest(&cut)[i].1.clone();
            at_start
                .entry(id)
                .or_insert_with_key(|id| len(&point(&cut, id).join("timeseries.csv")));
        }
        progressed(&cut, |id| {
            at_start.get(id).map_or(u64::MAX, |&n| n.max(header))
        })
    });
    assert_eq!(status.code(), Some(3), "{out}");
    assert!(out.contains("[sweep] stopped"), "{out}");
    for id in &before {
        assert!(
            !started(&out).contains(&index_of[id]),
            "{id} was complete and started again:\n{out}"
        );
    }
    let st = ok(&["sweep", "status", s(&cut)]);
    assert!(st.contains("running      0"), "{st}");
    assert!(!st.contains("checkpointed 0"), "{st}");
    let before = complete(&cut);

    // 3. Move the folder, as a commit and a clone on another machine move
    //    it: every file copied anew (new inodes, new times) under another
    //    path, the old one gone, and run it to the end from there.
    let moved = tmp.path().join("elsewhere").join("cut");
    shearjam_tests::copy_dir(&cut, &moved);
    std::fs::remove_dir_all(&cut).unwrap();
    let cut = moved;
    let out = ok(&["sweep", "run", s(&cut), "--jobs", "2"]);
    for id in &before {
        assert!(
            !started(&out).contains(&index_of[id]),
            "{id} redone:\n{out}"
        );
    }
    assert!(out.contains("(resuming its checkpoint)"), "{out}");
    ok(&["sweep", "collect", s(&cut)]);

    let a = std::fs::read(whole.join("summary.csv")).unwrap();
    let b = std::fs::read(cut.join("summary.csv")).unwrap();
    assert!(a == b, "the tables differ");
    for (i, id) in manifest(&whole) {
        for f in ["summary.json", "timeseries.csv", "gx.csv", "final.xyz"] {
            let x = std::fs::read(point(&whole, &id).join(f)).unwrap();
            let y = std::fs::read(point(&cut, &id).join(f)).unwrap();
            assert!(x == y, "point {i}: {f} differs");
        }
        assert!(sessions(&point(&cut, &id)) <= 1, "point {i} finished twice");
    }
    // The table is what the analysis reads.
    let rows = shearjam::table::read_table(&cut.join("summary.csv")).unwrap();
    assert_eq!(rows.len(), 6);
    for (r, (i, id)) in rows.iter().zip(manifest(&cut)) {
        assert_eq!(r.index, i);
        assert_eq!(r.dir.as_deref(), Some(Path::new(&format!("points/{id}"))));
        assert_eq!((r.n, r.sigma), (24, 1e-4));
    }
    eprintln!(
        "uninterrupted sweep {whole_s:.1} s; killed + stopped + resumed, whole test {:.1} s",
        t0.elapsed().as_secs_f64()
    );
}

// ---------------------------------------------------------------------------
// A real single-node Slurm
// ---------------------------------------------------------------------------

fn find_program(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .chain(["/usr/sbin", "/sbin", "/usr/bin", "/bin"].map(PathBuf::from))
        .map(|d| d.join(name))
        .find(|p| p.is_file())
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false)
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The daemons this test started, stopped by pid when dropped.
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
    slurmctld: Option<Child>,
    slurmd: Option<Child>,
    /// `runuser -u munge -- munged -F`, when this test started munged.
    munged: Option<Child>,
}

impl Cluster {
    fn command(&self, program: &str) -> Command {
        let mut c = Command::new(program);
        c.env("SLURM_CONF", &self.conf);
        c
    }

    fn logs(&self) -> String {
        let mut s = String::new();
        for f in ["slurmctld.log", "slurmd.log", "munged.err"] {
            let t = std::fs::read_to_string(self.dir.join("log").join(f)).unwrap_or_default();
            let tail: Vec<&str> = t.lines().rev().take(15).collect();
            s += &format!("--- {f} (last lines)\n");
            for l in tail.into_iter().rev() {
                s += l;
                s += "\n";
            }
        }
        s
    }
}

fn stop(child: &mut Option<Child>) {
    if let Some(mut c) = child.take() {
        let _ = Command::new("kill").arg(c.id().to_string()).status();
        let t0 = Instant::now();
        while c.try_wait().ok().flatten().is_none() && t0.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = c.kill();
        let _ = c.wait();
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        stop(&mut self.slurmd);
        stop(&mut self.slurmctld);
        if let Some(mut runuser) = self.munged.take() {
            // munged is the child of runuser.
            if let Ok(o) = Command::new("pgrep")
                .args(["-P", &runuser.id().to_string()])
                .output()
            {
                for pid in String::from_utf8_lossy(&o.stdout).split_whitespace() {
                    let _ = Command::new("kill").arg(pid).status();
                }
            }
            let t0 = Instant::now();
            while runuser.try_wait().ok().flatten().is_none()
                && t0.elapsed() < Duration::from_secs(10)
            {
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = runuser.kill();
            let _ = runuser.wait();
        }
    }
}

fn munge_works() -> bool {
    Command::new("munge")
        .arg("-n")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// munged (unless one already answers), slurmctld and slurmd for this host.
fn start_cluster(root: &Path) -> Cluster {
    let dir = root.to_path_buf();
    for d in ["state", "spool", "log"] {
        std::fs::create_dir_all(dir.join(d)).unwrap();
    }
    let log = |name: &str| std::fs::File::create(dir.join("log").join(name)).unwrap();
    let mut cluster = Cluster {
        dir: dir.clone(),
        conf: dir.join("slurm.conf"),
        slurmctld: None,
        slurmd: None,
        munged: None,
    };
    if !munge_works() {
        std::fs::create_dir_all("/run/munge").unwrap();
        assert!(Command::new("chown")
            .args(["munge:munge", "/run/munge"])
            .status()
            .unwrap()
            .success());
        cluster.munged = Some(
            Command::new("runuser")
                .args(["-u", "munge", "--", "munged", "-F", "--force"])
                .stdout(log("munged.out"))
                .stderr(log("munged.err"))
                .spawn()
                .expect("runuser munged"),
        );
        let t0 = Instant::now();
        while !munge_works() {
            assert!(
                t0.elapsed() < Duration::from_secs(15),
                "munged did not answer:\n{}",
                cluster.logs()
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
    let host = String::from_utf8(Command::new("hostname").arg("-s").output().unwrap().stdout)
        .unwrap()
        .trim()
        .to_owned();
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mem_mb = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("MemTotal:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|kb| kb.parse::<u64>().ok())
        })
        .map_or(500, |kb| kb / 1024);
    let real_memory = mem_mb.min(1000);
    let (ctld_port, d_port) = (free_port(), free_port());
    let d = dir.display();
    // A minimal single-node configuration (munge authentication, daemons
    // as root, no accounting, no cgroups), plus: our own ports (another Slurm on this machine
    // must not collide), and MinJobAge = 10 so that `sbatch --wait` polls
    // every 8 s instead of backing off to 32 s.
    let conf = format!(
        "ClusterName=shearjamtest\n\
         SlurmctldHost={host}(127.0.0.1)\n\
         SlurmctldPort={ctld_port}\n\
         SlurmdPort={d_port}\n\
         SlurmUser=root\nSlurmdUser=root\n\
         AuthType=auth/munge\nCredType=cred/munge\n\
         StateSaveLocation={d}/state\nSlurmdSpoolDir={d}/spool\n\
         SlurmctldPidFile={d}/slurmctld.pid\nSlurmdPidFile={d}/slurmd.pid\n\
         SlurmctldLogFile={d}/log/slurmctld.log\nSlurmdLogFile={d}/log/slurmd.log\n\
         ProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\n\
         JobAcctGatherType=jobacct_gather/none\nAccountingStorageType=accounting_storage/none\n\
         SchedulerType=sched/backfill\nSelectType=select/cons_tres\nSelectTypeParameters=CR_Core\n\
         MpiDefault=none\nReturnToService=2\nMinJobAge=10\n\
         NodeName={host} NodeAddr=127.0.0.1 CPUs={cpus} RealMemory={real_memory} State=UNKNOWN\n\
         PartitionName=debug Nodes={host} Default=YES MaxTime=INFINITE State=UP\n"
    );
    std::fs::write(&cluster.conf, conf).unwrap();
    cluster.slurmctld = Some(
        cluster
            .command("slurmctld")
            .args(["-D", "-i"])
            .stdout(log("slurmctld.out"))
            .stderr(log("slurmctld.err"))
            .spawn()
            .expect("slurmctld"),
    );
    // slurmd registers with a controller that answers.
    let t0 = Instant::now();
    loop {
        let o = cluster.command("scontrol").arg("ping").output();
        if o.is_ok_and(|o| String::from_utf8_lossy(&o.stdout).contains("UP")) {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(40),
            "slurmctld never answered:\n{}",
            cluster.logs()
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    cluster.slurmd = Some(
        cluster
            .command("slurmd")
            .arg("-D")
            .stdout(log("slurmd.out"))
            .stderr(log("slurmd.err"))
            .spawn()
            .expect("slurmd"),
    );
    let t0 = Instant::now();
    loop {
        let o = cluster.command("sinfo").args(["-h", "-o", "%T"]).output();
        if o.is_ok_and(|o| String::from_utf8_lossy(&o.stdout).contains("idle")) {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(40),
            "the node never became idle:\n{}",
            cluster.logs()
        );
        std::thread::sleep(Duration::from_millis(500));
    }
    cluster
}

#[test]
fn a_real_slurm_array_runs_the_sweep_to_the_local_table() {
    let missing: Vec<&str> = [
        "sbatch",
        "sinfo",
        "squeue",
        "scancel",
        "scontrol",
        "slurmctld",
        "slurmd",
        "munged",
        "munge",
        "runuser",
    ]
    .into_iter()
    .filter(|p| find_program(p).is_none())
    .collect();
    const TEST: &str = "a_real_slurm_array_runs_the_sweep_to_the_local_table";
    if !missing.is_empty() {
        shearjam_tests::skip_or_fail(
            TEST,
            &format!(
                "{} not installed (apt-get install slurm-wlm munge; .ci/run does it as root)",
                missing.join(", ")
            ),
        );
        return;
    }
    if !is_root() {
        shearjam_tests::skip_or_fail(TEST, "needs root to start munged, slurmctld and slurmd");
        return;
    }
    let t0 = Instant::now();
    let tmp = tempfile::tempdir().unwrap();
    // Four points of some hundred thousand steps or more each (a third to two
    // thirds of a million at strain 3 in SIX), checkpointing every second.
    let file = write(
        tmp.path(),
        "four.toml",
        "[run]\nn = 24\nsigma = 1e-4\nstrain = 8\ntransient = 0.05\ncheckpoint_every = 1\n\
         [grid]\nrho = [0.76, 0.78]\nseed = [1, 2]\n",
    );
    let (local, slurm) = (tmp.path().join("local"), tmp.path().join("slurm"));
    ok(&["sweep", "plan", s(&file), "--out", s(&local)]);
    ok(&["sweep", "run", s(&local)]);
    ok(&["sweep", "collect", s(&local)]);
    ok(&["sweep", "plan", s(&file), "--out", s(&slurm)]);
    let script = ok(&[
        "sweep",
        "slurm",
        s(&slurm),
        "--throttle",
        "2",
        "--time",
        "00:05:00",
    ]);
    for want in [
        "#SBATCH --array=0-3%2",
        "#SBATCH --signal=B:USR1@300",
        "#SBATCH --time=00:05:00",
        "/logs/%A_%a.out",
        "exec '",
        "--index \"$SLURM_ARRAY_TASK_ID\"",
    ] {
        assert!(script.contains(want), "{want:?} missing from\n{script}");
    }
    let job = write(tmp.path(), "job.sh", &script);

    let cluster = start_cluster(&tmp.path().join("cluster"));
    let up = t0.elapsed().as_secs_f64();
    // Jobs run in the submit directory: submit from a scratch one.
    let submit = tmp.path().join("submit");
    std::fs::create_dir_all(&submit).unwrap();
    // The text of the Slurm logs whose names are not in `skip`.
    let logs_text = |skip: &BTreeSet<PathBuf>| -> String {
        let mut names: Vec<PathBuf> = std::fs::read_dir(slurm.join("logs"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| !skip.contains(p))
            .collect();
        names.sort();
        names
            .iter()
            .map(|l| std::fs::read_to_string(l).unwrap_or_default())
            .collect::<Vec<_>>()
            .join("\n")
    };
    let log_names = || -> BTreeSet<PathBuf> {
        std::fs::read_dir(slurm.join("logs"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect()
    };
    let none = BTreeSet::new();

    // 1. The signal Slurm sends before the time limit (here by hand, as
    //    --signal=B:USR1 would) reaches the program through `exec`: the
    //    running points checkpoint and the tasks exit 3.
    let o = cluster
        .command("sbatch")
        .arg("--parsable")
        .arg(&job)
        .current_dir(&submit)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let job_id = String::from_utf8_lossy(&o.stdout).trim().to_owned();
    // The moment: an array task runs a point and has written output (the
    // point is far from its end then, whatever the speed).
    let header = header_len(&local);
    let t1 = Instant::now();
    while !progressed(&slurm, |_| header) {
        assert!(
            complete(&slurm).len() < 4,
            "the array finished before any point was seen running: make the points longer\n{}",
            logs_text(&none)
        );
        assert!(
            t1.elapsed() < Duration::from_secs(300),
            "hung: no array task ran a point in five minutes:\n{}\n{}",
            logs_text(&none),
            cluster.logs()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let sc = cluster
        .command("scancel")
        .args(["--signal=USR1", "--batch", &job_id])
        .status()
        .unwrap();
    let queued = || {
        cluster
            .command("squeue")
            .args(["-h", "-j", &job_id])
            .output()
            .map(|o| !String::from_utf8_lossy(&o.stdout).trim().is_empty())
            .unwrap_or(false)
    };
    while queued() {
        assert!(
            t1.elapsed() < Duration::from_secs(120),
            "{}",
            cluster.logs()
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let signalled_s = t1.elapsed().as_secs_f64();
    let first = logs_text(&none);
    let first_logs = log_names();
    assert!(
        first.contains("checkpointed by SIGUSR1"),
        "scancel {sc}: no point checkpointed on SIGUSR1:\n{first}"
    );
    let before = complete(&slurm);
    assert!(before.len() < 4, "all points finished despite the signal");

    // 2. The same script again, with `sbatch --wait`: the checkpointed
    //    points resume, the complete ones are skipped.
    let mut sbatch = cluster
        .command("sbatch")
        .arg("--wait")
        .arg(&job)
        .current_dir(&submit)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t2 = Instant::now();
    let status = loop {
        if let Some(st) = sbatch.try_wait().unwrap() {
            break st;
        }
        if t2.elapsed() > Duration::from_secs(150) {
            let _ = sbatch.kill();
            let _ = cluster.command("scancel").arg(&job_id).status();
            panic!("sbatch --wait did not return in 150 s:\n{}", cluster.logs());
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    let o = sbatch.wait_with_output().unwrap();
    let wait_s = t2.elapsed().as_secs_f64();
    assert!(
        status.success(),
        "sbatch --wait: {status}\n{}\n{}\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
        logs_text(&none),
        cluster.logs()
    );
    drop(cluster);

    let all = logs_text(&none);
    assert_eq!(first_logs.len(), 4, "one log per array task:\n{all}");
    assert_eq!(log_names().len(), 8, "one log per array task:\n{all}");
    let second = logs_text(&first_logs);
    assert!(second.contains("(resuming its checkpoint)"), "{all}");
    let index_of: BTreeMap<String, usize> = manifest(&slurm)
        .into_iter()
        .map(|(i, id)| (id, i))
        .collect();
    for id in &before {
        assert!(
            !started(&second).contains(&index_of[id]),
            "{id} redone:\n{all}"
        );
    }
    // Each task the time limit's signal stopped wrote the command that
    // continues it (the script resubmitted for that index alone).
    let script_at = std::fs::canonicalize(&slurm).unwrap().join("sweep.sbatch");
    let cont = std::fs::read_to_string(slurm.join("continue.sh")).unwrap();
    assert!(!cont.is_empty());
    for l in cont.lines() {
        let task = l
            .strip_prefix("sbatch --array=")
            .and_then(|r| r.strip_suffix(&format!(" '{}'", script_at.display())))
            .unwrap_or_else(|| panic!("not a continuation: {l}"));
        assert!(task.parse::<usize>().unwrap() < 4, "{l}");
    }
    ok(&["sweep", "collect", s(&slurm)]);
    let a = std::fs::read(local.join("summary.csv")).unwrap();
    let b = std::fs::read(slurm.join("summary.csv")).unwrap();
    assert!(a == b, "the Slurm table differs from the local one");
    eprintln!(
        "slurm: cluster up in {up:.1} s; array of 4 (throttle 2) signalled and drained in {signalled_s:.1} s; resubmitted with sbatch --wait: {wait_s:.1} s; test {:.1} s",
        t0.elapsed().as_secs_f64()
    );
}

/// `sweep plan` refuses a point that `run` would refuse as endless (the
/// step bound of `--allow-long`), naming the point, before it writes
/// anything; the same grid without it plans.
#[test]
fn sweep_plan_refuses_an_endless_point_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let file = write(
        tmp.path(),
        "endless.toml",
        "[run]\nn = 24\nstrain = 1\ntransient = 0.05\n[grid]\nsigma = [1e-3, 1e-300]\n",
    );
    let out = tmp.path().join("plan");
    let o = run(&["sweep", "plan", s(&file), "--out", s(&out)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(
        err.contains("point 1 (") && err.contains("steps") && err.contains("--allow-long"),
        "{err}"
    );
    assert!(!out.exists(), "a refused plan wrote {}", out.display());
    let file = write(
        tmp.path(),
        "fine.toml",
        "[run]\nn = 24\nstrain = 1\ntransient = 0.05\n[grid]\nsigma = [1e-3, 1e-2]\n",
    );
    ok(&["sweep", "plan", s(&file), "--out", s(&out)]);
}

// ---------------------------------------------------------------------------
// sweep status in detail, and the typed table
// ---------------------------------------------------------------------------

/// Three points: rho 0.76 (strain 3) runs to the end, rho 0.78 (strain
/// 2000: long in any profile, so that its first checkpoint comes well before
/// its end) is killed after its first checkpoint, rho 0.80 never starts.
const THREE: &str =
    "[run]\nn = 24\nsigma = 1e-4\nstrain = 3\ntransient = 0.05\ncheckpoint_every = 1\n\
                     [grid]\nrho = [0.76, 0.78, 0.80]\n\
                     [[rule]]\nwhen = \"rho >= 0.78\"\nset = { strain = 2000 }\n";

/// `sweep status` on a sweep with a done, a checkpointed (killed) and a
/// pending point: each point's state, strain done of its target, inv_eta and
/// ETA, and the sweep's totals; `--watch` on a finished sweep prints once and
/// stops; a bad interval is refused in one line. Then `sweep collect`'s table
/// is typed: its header is the documented column list, in order, and every
/// cell parses as its column's type or is empty (no `null`, no `NaN`).
#[test]
fn status_shows_each_point_and_the_table_is_typed() {
    let tmp = tempfile::tempdir().unwrap();
    let file = write(tmp.path(), "three.toml", THREE);
    let dir = tmp.path().join("three");
    ok(&["sweep", "plan", s(&file), "--out", s(&dir)]);
    let ids: Vec<String> = manifest(&dir).into_iter().map(|(_, id)| id).collect();
    ok(&["sweep", "run", s(&dir), "--index", "0"]);
    // Point 1: killed once its first checkpoint (and progress.json) is written.
    let mut child = cli!()
        .args(["sweep", "run", s(&dir), "--index", "1"])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while !point(&dir, &ids[1]).join("progress.json").exists() {
        assert!(
            child.try_wait().unwrap().is_none(),
            "point 1 ended before its first checkpoint"
        );
        assert!(t0.elapsed() < Duration::from_secs(300), "hung");
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();

    let st = ok(&["sweep", "status", s(&dir)]);
    // The short counts stay as they were.
    assert!(st.contains("  done         1"), "{st}");
    assert!(st.contains("  checkpointed 1"), "{st}");
    assert!(st.contains("  not started  1"), "{st}");
    let line = |i: usize| {
        st.lines()
            .find(|l| {
                l.split_whitespace()
                    .take(2)
                    .eq([i.to_string().as_str(), ids[i].as_str()])
            })
            .unwrap_or_else(|| panic!("no line for point {i}:\n{st}"))
            .to_string()
    };
    let (l0, l1, l2) = (line(0), line(1), line(2));
    let cols = |l: &str| l.split_whitespace().map(str::to_owned).collect::<Vec<_>>();
    let (c0, c1, c2) = (cols(&l0), cols(&l1), cols(&l2));
    assert_eq!(c0[2], "done", "{l0}");
    assert_eq!(c0[3], "3/3", "{l0}");
    assert!(c0[5].parse::<f64>().unwrap() > 0.0, "{l0}");
    assert_eq!(c1[2], "checkpointed", "{l1}");
    let (done1, target1) = c1[3].split_once('/').unwrap();
    let done1: f64 = done1.parse().unwrap();
    assert!(done1 > 0.0 && done1 < 2000.0 && target1 == "2000", "{l1}");
    assert!(
        c1[5].parse::<f64>().unwrap() > 0.0,
        "inv_eta estimate: {l1}"
    );
    assert!(c1[6] != "?" && c1[6] != "-", "an ETA: {l1}");
    assert_eq!(c2[2], "pending", "{l2}");
    assert_eq!(c2[3], "0/2000", "{l2}");
    assert!(
        c2[6].starts_with('~') && l2.contains("(cost model)"),
        "{l2}"
    );
    let total = st
        .lines()
        .find(|l| l.starts_with("sweep: "))
        .expect("totals");
    assert!(
        total.starts_with("sweep: 1 done, 2 remaining, 0 failed of 3;"),
        "{total}"
    );
    assert!(total.contains("no point is running"), "{total}");

    // --watch: a bad interval, and a finished sweep printed once.
    let o = run(&["sweep", "status", s(&dir), "--watch", "0"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--watch 0") && err.contains("0.1 to 86400"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    let one = write(
        tmp.path(),
        "one.toml",
        "[run]\nn = 16\nrho = 0.5\nstrain = 0.05\ntransient = 0\n[grid]\nseed = 1\n",
    );
    let odir = tmp.path().join("one");
    ok(&["sweep", "plan", s(&one), "--out", s(&odir)]);
    ok(&["sweep", "run", s(&odir)]);
    let w = ok(&["sweep", "status", s(&odir), "--watch", "0.2"]);
    assert_eq!(w.matches("sweep: 1 done, 0 remaining").count(), 1, "{w}");

    // The table: documented columns, typed cells.
    ok(&["sweep", "collect", s(&dir)]);
    let text = std::fs::read_to_string(dir.join("summary.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let documented: Vec<&str> = shearjam::sweep::columns().map(|c| c.name).collect();
    assert_eq!(header, documented);
    // summary.json has exactly the documented keys, in the same order.
    let sj: serde_json::Map<String, serde_json::Value> = serde_json::from_str(
        &std::fs::read_to_string(point(&dir, &ids[0]).join("summary.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(
        sj.keys().map(String::as_str).collect::<Vec<_>>(),
        documented[3..]
    );
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 1);
    let mut empty = 0;
    for row in rows {
        assert!(
            !row.contains("null") && !row.contains("NaN") && !row.contains("inf"),
            "{row}"
        );
        let cells: Vec<&str> = row.split(',').collect();
        assert_eq!(cells.len(), header.len(), "{row}");
        for (name, cell) in header.iter().zip(cells) {
            let ty = shearjam::sweep::column_type(name).unwrap();
            assert!(ty.accepts(cell), "{name} = {cell:?} is not a {}", ty.name());
            match ty {
                shearjam::sweep::ColumnType::Bool => assert!(cell == "true" || cell == "false"),
                shearjam::sweep::ColumnType::Float if !cell.is_empty() => {
                    assert!(cell.parse::<f64>().unwrap().is_finite())
                }
                shearjam::sweep::ColumnType::Int if !cell.is_empty() => {
                    cell.parse::<u64>().unwrap();
                }
                _ => {}
            }
            empty += cell.is_empty() as usize;
        }
    }
    // `rate` is missing under stress control: an empty cell.
    assert!(empty >= 1);
}

/// A Slurm task stopped by its time limit (SIGUSR1 under
/// `SLURM_ARRAY_TASK_ID`) says and writes exactly the command that continues
/// it, `sbatch --array=<task> 'DIR/sweep.sbatch'` (the script `sweep slurm`
/// also wrote there); with `--resubmit` the script sets SHEARJAM_RESUBMIT and
/// the task runs that command itself (here a stand-in `sbatch` on PATH that
/// records its arguments).
#[test]
fn a_slurm_task_at_its_time_limit_resubmits_or_says_how_to_continue() {
    let tmp = tempfile::tempdir().unwrap();
    let file = write(
        tmp.path(),
        "long.toml",
        "[run]\nn = 24\nsigma = 1e-4\nstrain = 40\ntransient = 0.05\ncheckpoint_every = 1\n[grid]\nrho = 0.78\n",
    );
    let dir = tmp.path().join("long");
    ok(&["sweep", "plan", s(&file), "--out", s(&dir)]);
    let abs = std::fs::canonicalize(&dir).unwrap();
    let script_path = abs.join("sweep.sbatch");
    let plain = ok(&["sweep", "slurm", s(&dir)]);
    assert!(!plain.contains("SHEARJAM_RESUBMIT"), "{plain}");
    assert!(plain.contains("/continue.sh"), "{plain}");
    assert_eq!(std::fs::read_to_string(&script_path).unwrap(), plain);
    let script = ok(&["sweep", "slurm", s(&dir), "--resubmit"]);
    assert!(script.contains("export SHEARJAM_RESUBMIT=1\n"), "{script}");
    assert!(
        script.contains(&format!(
            "sbatch --array=$SLURM_ARRAY_TASK_ID '{}'",
            script_path.display()
        )),
        "{script}"
    );
    assert_eq!(std::fs::read_to_string(&script_path).unwrap(), script);

    // A stand-in sbatch that records its arguments.
    let bin = tmp.path().join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let record = tmp.path().join("sbatch.args");
    let fake = bin.join("sbatch");
    std::fs::write(
        &fake,
        format!("#!/bin/sh\necho \"$@\" >> '{}'\n", record.display()),
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let path = format!(
        "{}:{}",
        bin.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let id = manifest(&dir).swap_remove(0).1;
    let expected = format!("sbatch --array=0 '{}'", script_path.display());
    let continuation = abs.join("continue.sh");
    for (k, resubmit) in [(1, true), (2, false)] {
        let _ = std::fs::remove_file(point(&dir, &id).join("progress.json"));
        let mut c = cli!();
        c.args(["sweep", "run", s(&dir)])
            .env("SLURM_ARRAY_TASK_ID", "0")
            .env("PATH", &path)
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        if resubmit {
            c.env("SHEARJAM_RESUBMIT", "1");
        } else {
            c.env_remove("SHEARJAM_RESUBMIT");
        }
        let mut child = c.spawn().unwrap();
        let t0 = Instant::now();
        while !point(&dir, &id).join("progress.json").exists() {
            assert!(
                child.try_wait().unwrap().is_none(),
                "the point ended before a checkpoint"
            );
            assert!(t0.elapsed() < Duration::from_secs(300), "hung");
            std::thread::sleep(Duration::from_millis(20));
        }
        assert!(Command::new("kill")
            .args(["-USR1", &child.id().to_string()])
            .status()
            .unwrap()
            .success());
        let o = child.wait_with_output().unwrap();
        assert_eq!(o.status.code(), Some(3));
        let err = String::from_utf8_lossy(&o.stderr);
        let line = err
            .lines()
            .find(|l| l.contains("time limit"))
            .unwrap_or_else(|| panic!("{err}"));
        if resubmit {
            assert!(line.contains(&format!("resubmitted: {expected}")), "{line}");
            let args = std::fs::read_to_string(&record).unwrap();
            assert_eq!(args, format!("--array=0 {}\n", script_path.display()));
        } else {
            assert!(
                line.contains(&format!("continue this task with: {expected}")),
                "{line}"
            );
            // Not resubmitted this time: the stand-in ran once only.
            assert_eq!(std::fs::read_to_string(&record).unwrap().lines().count(), 1);
        }
        let written = std::fs::read_to_string(&continuation).unwrap();
        assert_eq!(written.lines().count(), k);
        assert!(written.lines().all(|l| l == expected), "{written}");
    }
    let st = ok(&["sweep", "status", s(&dir)]);
    assert!(st.contains("  checkpointed 1"), "{st}");
}
