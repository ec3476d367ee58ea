//! `shearjam run` end to end on small systems: exact limits, the power balance,
//! the two ensembles against each other, jamming, bit-for-bit resume after a
//! kill, refused input with its one-line message, and the outputs in the
//! field's own readers.

use serde_json::Value;
use shearjam::io::gsd::{GsdReader, Snapshot};
use shearjam::io::xyz;
use shearjam_tests::{cli, dilute_rows, num, summary};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

fn run(args: &[&str]) -> Output {
    cli!().args(args).output().expect("the binary runs")
}

fn run_ok(out: &Path, sets: &[&str]) -> Value {
    let mut args = vec!["run", "--quiet", "--out", out.to_str().unwrap()];
    for s in sets {
        args.push("--set");
        args.push(s);
    }
    let o = run(&args);
    assert!(
        o.status.success(),
        "shearjam {args:?} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    summary(out)
}

#[test]
fn dilute_limit_is_exact() {
    let tmp = tempfile::tempdir().unwrap();
    let (init, area) = dilute_rows(tmp.path());
    let init_set = format!("init={}", init.display());
    for (sigma, d_gamma) in [(1e-3, 1.0), (2e-3, 0.5)] {
        let out = tmp.path().join(format!("dilute-{sigma}-{d_gamma}"));
        let s = run_ok(
            &out,
            &[
                &init_set,
                &format!("sigma={sigma}"),
                &format!("d_gamma={d_gamma}"),
                "strain=2",
                "transient=0.5",
            ],
        );
        let expected = d_gamma * area;
        let got = num(&s, "inv_eta");
        assert!(
            ((got - expected) / expected).abs() < 1e-10,
            "inv_eta {got}, expected D_gamma A = {expected}"
        );
        assert_eq!(num(&s, "contacts"), 0.0);
        assert!(num(&s, "inv_eta_err") < 1e-10 * expected);
        assert_eq!(s["jammed"], false);
    }
}

#[test]
fn power_balance_holds_on_a_real_run() {
    let tmp = tempfile::tempdir().unwrap();
    let s = run_ok(
        &tmp.path().join("pb"),
        &[
            "n=64",
            "rho=0.80",
            "sigma=1e-3",
            "strain=4",
            "transient=1",
            "seed=3",
        ],
    );
    let rel = num(&s, "power_balance_rel");
    assert!(rel.abs() < 5e-3, "power balance off by {rel}: {s}");
    assert_eq!(s["jammed"], false);
    // The error bar is honest about being an error bar.
    assert!(num(&s, "inv_eta_err") > 0.0 && num(&s, "inv_eta_err") < num(&s, "inv_eta"));
}

/// The automatic dt follows the flow: a random start relaxes fast, so the
/// first dt is set by the speed rule and is far below ROS2's particle limit;
/// with a short transient the window opens while dt is still small, and dt
/// must still grow to the particle limit (it once stayed small for the whole
/// run: 0.0085 against 0.21 at N = 1024). The averages are time integrals,
/// so the window's mean agrees with strain over time exactly.
#[test]
fn a_fast_start_with_a_short_transient_reaches_the_particle_limited_dt() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("fast");
    let s = run_ok(
        &dir,
        &[
            "n=256",
            "rho=0.83",
            "sigma=1e-3",
            "integrator=ros2",
            "transient=0.1",
            "strain=0.5",
            "frame_every=0",
            "seed=2",
        ],
    );
    let limit = (0.5 * 2.0 / num(&s, "lambda_max")).min(0.25);
    let (dt_min, dt_max) = (num(&s, "dt_min"), num(&s, "dt_max"));
    assert!(
        dt_max >= 0.8 * limit,
        "dt_max {dt_max} against the limit {limit}: {s}"
    );
    assert!(
        dt_min < 0.2 * dt_max,
        "the start was not fast: dt {dt_min} .. {dt_max}"
    );
    // The window's mean dt is near the limit, and the time series (which
    // has dt) reaches it within a twentieth of the run's time: as soon as the
    // start's fast relaxation is over (it alone shears the random start by
    // about 0.2, at any dt).
    assert!(
        num(&s, "dt_mean") >= 0.8 * limit,
        "dt_mean {} against {limit}",
        num(&s, "dt_mean")
    );
    let text = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (c_time, c_dt) = (col("time"), col("dt"));
    let reached = lines
        .map(|l| {
            l.split(',')
                .map(|v| v.parse::<f64>().unwrap())
                .collect::<Vec<_>>()
        })
        .find(|r| r[c_dt] >= 0.8 * limit)
        .map(|r| r[c_time])
        .expect("a row at the particle-limited dt");
    let time = num(&s, "time");
    assert!(
        reached < 0.05 * time,
        "dt reached the limit only at time {reached} of {time}"
    );
    // Time-weighted: gamma_dot is the window's strain over its time.
    let gd = num(&s, "averaged_strain") / num(&s, "averaged_time");
    assert!((num(&s, "gamma_dot") / gd - 1.0).abs() < 1e-12);
    assert!(num(&s, "dt_mean") > dt_min && num(&s, "dt_mean") <= dt_max);
}

/// The two ensembles agree at the matching point when the strain responds
/// slowly to stress fluctuations (D_gamma A dp_xy << gamma-dot; here
/// D_gamma = 0.01). With the paper's D_gamma = 1 a system this small does not
/// qualify: its strain rate fluctuates by more than its mean, and the rate
/// ensemble at the stress run's mean rate measured a 25-35% higher p_xy (N =
/// 128 to 256, rho = 0.55 to 0.75): a finite-size non-equivalence, not a bug.
#[test]
fn rate_ensemble_agrees_with_stress_ensemble() {
    let tmp = tempfile::tempdir().unwrap();
    let common = [
        "n=64",
        "rho=0.70",
        "d_gamma=0.01",
        "strain=6",
        "transient=2",
        "seed=5",
    ];
    let mut stress = common.to_vec();
    stress.push("sigma=2e-3");
    let s = run_ok(&tmp.path().join("stress"), &stress);
    let gd = num(&s, "gamma_dot");
    let rate = format!("rate={gd}");
    let mut rated = common.to_vec();
    rated.extend(["ensemble=rate", &rate]);
    let r = run_ok(&tmp.path().join("rate"), &rated);
    let (p1, e1) = (num(&s, "p_xy"), num(&s, "p_xy_err"));
    let (p2, e2) = (num(&r, "p_xy"), num(&r, "p_xy_err"));
    let z = (p1 - p2) / (e1 * e1 + e2 * e2).sqrt();
    assert!(
        z.abs() < 3.0,
        "p_xy stress {p1} ± {e1} vs rate {p2} ± {e2} ({z} sigma)"
    );
    // The rate run's viscosity is that of the stress run's particles.
    assert!((num(&r, "eta") - p2 / gd).abs() < 1e-12 * num(&r, "eta"));
    // Under stress control <p_xy> = sigma - <gamma-dot>/(D_gamma A).
    let area = num(&s, "lx") * num(&s, "ly");
    let expect = 2e-3 - gd / (0.01 * area);
    assert!(
        (p1 - expect).abs() < 3.0 * e1,
        "p_xy {p1} vs sigma - gamma_dot/(D_gamma A) = {expect}"
    );
}

#[test]
fn a_dense_system_under_small_stress_jams_and_says_so() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("jam");
    let s = run_ok(
        &out,
        &[
            "n=64",
            "rho=0.90",
            "sigma=1e-5",
            "strain=5",
            "transient=0.5",
        ],
    );
    assert_eq!(s["jammed"], true, "{s}");
    assert_eq!(s["status"], "jammed");
    assert!(num(&s, "jammed_at_strain") < 5.0);
    assert_eq!(num(&s, "inv_eta"), 0.0);
}

#[test]
fn same_seed_gives_identical_output() {
    let tmp = tempfile::tempdir().unwrap();
    let sets = ["n=64", "rho=0.80", "strain=0.5", "transient=0.1", "seed=9"];
    run_ok(&tmp.path().join("a"), &sets);
    run_ok(&tmp.path().join("b"), &sets);
    for f in [
        "summary.json",
        "timeseries.csv",
        "gx.csv",
        "final.xyz",
        "trajectory.gsd",
    ] {
        let a = std::fs::read(tmp.path().join("a").join(f)).unwrap();
        let b = std::fs::read(tmp.path().join("b").join(f)).unwrap();
        assert!(a == b, "{f} differs between two runs with the same seed");
    }
}

/// `rho` in summary.json is the requested density, exactly as given (what a
/// sweep groups and fits on); the realised packing fraction is `phi`.
#[test]
fn summary_rho_is_the_requested_density_and_phi_the_realised_one() {
    let tmp = tempfile::tempdir().unwrap();
    for rho in ["0.80", "0.84", "0.7"] {
        let s = run_ok(
            &tmp.path().join(rho),
            &["n=32", &format!("rho={rho}"), "strain=0.02", "transient=0"],
        );
        let want: f64 = rho.parse().unwrap();
        assert_eq!(num(&s, "rho"), want, "rho {rho}: {s}");
        assert!((num(&s, "phi") - want).abs() < 1e-12, "phi: {s}");
        let area: f64 = num(&s, "lx") * num(&s, "ly");
        assert!(area > 0.0);
    }
}

/// A run too short for its own checks says so at the end (even with
/// --quiet), instead of printing `inv_eta = ... ± ...` alone.
#[test]
fn a_run_that_fails_its_own_checks_says_so() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("short");
    let o = run(&[
        "run",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
        "--set",
        "n=32",
        "--set",
        "rho=0.80",
        "--set",
        "strain=0.05",
        "--set",
        "transient=0.01",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&out);
    assert_eq!(s["error_converged"], Value::Bool(false), "{s}");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("warning: this run's own checks failed: the error bar did not converge"),
        "{err}"
    );
}

fn frames(path: &Path) -> Vec<Snapshot> {
    let mut r = GsdReader::open(path).unwrap();
    (0..r.frames())
        .map(|i| r.read_snapshot(i).unwrap())
        .collect()
}

fn assert_same_results(a: &Path, b: &Path) {
    // The trajectory too, byte for byte (it was 612 kB against 219 kB:
    // each resume appended a copy of the index and kept the dropped frames).
    for f in [
        "summary.json",
        "timeseries.csv",
        "gx.csv",
        "final.xyz",
        "trajectory.gsd",
        "config.toml",
    ] {
        let x = std::fs::read(a.join(f)).unwrap();
        let y = std::fs::read(b.join(f)).unwrap();
        assert!(
            x == y,
            "{f} differs between the resumed and the uninterrupted run"
        );
    }
    assert_eq!(
        frames(&a.join("trajectory.gsd")),
        frames(&b.join("trajectory.gsd")),
        "trajectory frames differ"
    );
}

fn size(path: &Path) -> u64 {
    std::fs::metadata(path).map_or(0, |m| m.len())
}

/// A `shearjam run` with `args` and `sets`, started in the background.
fn spawn(args: &[&str], sets: &[String]) -> Child {
    let mut c = cli!();
    c.args(args);
    for s in sets {
        c.args(["--set", s]);
    }
    c.spawn().unwrap()
}

/// Waits until `ready` holds, then sends `signal` (`-KILL`, `-TERM`) to
/// `child` and returns its exit status. The moment is one the test observes
/// in the run folder, never a time: a run that ends before it is a failure
/// that says to make the run longer. The only clock is a guard against a
/// hang (five minutes without the moment).
fn signal_when(
    mut child: Child,
    signal: &str,
    moment: &str,
    mut ready: impl FnMut() -> bool,
) -> ExitStatus {
    let start = Instant::now();
    while !ready() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the run ended ({status}) before {moment}: make it longer");
        }
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "hung: no sign of {moment} in five minutes"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let ok = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
    child.wait().unwrap()
}

/// A state point whose runs are killed: N = 256 at rho = 0.82 and sigma =
/// 2e-3, a checkpoint every second of wall time (the shortest interval the
/// configuration allows), a line of `timeseries.csv` every 100 steps (the
/// file grows on disk every 8 KiB, about 7500 steps). The strain target is
/// added by the tests.
const LONG: [&str; 6] = [
    "n=256",
    "rho=0.82",
    "sigma=2e-3",
    "transient=0.5",
    "seed=4",
    "checkpoint_every=1",
];

/// `LONG` at strain 6: about 145000 steps with Heun, about 12 times fewer with ROS2 (the
/// default), so a run stopped after its first few thousand steps has most of
/// them left at any speed.
/// `max_strain`: past `strain` the run goes on until its error bar has
/// converged, tested every 256 steps, or stops at `max_strain`. A small
/// dilute system whose error bar has not converged at strain 2 converges
/// later under `max_strain = 500`, and stops at `max_strain = 3` when that
/// comes first (with the warning).
#[test]
fn max_strain_goes_on_until_the_error_bar_converges() {
    let tmp = tempfile::tempdir().unwrap();
    let base = ["n=32", "rho=0.80", "transient=0.5", "strain=2"];
    let short = run_ok(&tmp.path().join("short"), &base);
    assert_eq!(short["error_converged"], Value::Bool(false), "{short}");
    assert!(num(&short, "strain") < 2.01);

    let mut sets = base.to_vec();
    sets.push("max_strain=500");
    let long = run_ok(&tmp.path().join("long"), &sets);
    assert_eq!(long["error_converged"], Value::Bool(true), "{long}");
    let strain = num(&long, "strain");
    assert!(strain > 2.5 && strain < 500.0, "{long}");
    assert_eq!(long["steps"].as_u64().unwrap() % 256, 0, "{long}");
    // The first steps are the short run's: the same start, the same bits.
    let head = |d: &str| {
        let t = std::fs::read_to_string(tmp.path().join(d).join("timeseries.csv")).unwrap();
        t.lines().take(40).collect::<Vec<_>>().join("\n")
    };
    assert_eq!(head("short"), head("long"));

    let capped = tmp.path().join("capped");
    let mut sets = base.to_vec();
    sets.push("max_strain=3");
    let o = run(&[
        "run",
        "--quiet",
        "--out",
        capped.to_str().unwrap(),
        "--set",
        sets[0],
        "--set",
        sets[1],
        "--set",
        sets[2],
        "--set",
        sets[3],
        "--set",
        sets[4],
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&capped);
    assert_eq!(s["error_converged"], Value::Bool(false), "{s}");
    let strain = num(&s, "strain");
    assert!((3.0..3.01).contains(&strain), "{s}");
    assert!(String::from_utf8_lossy(&o.stderr).contains("the error bar did not converge"));

    for (set, words) in [
        ("max_strain=1", "max_strain = 1 must be at least strain = 2"),
        ("time=5", "max_strain = 1 needs a strain to extend"),
    ] {
        let out = tmp.path().join("refused");
        let strain_or_time = if set == "time=5" {
            "time=5"
        } else {
            "strain=2"
        };
        let o = run(&[
            "run",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
            "--set",
            strain_or_time,
            "--set",
            "max_strain=1",
        ]);
        assert_eq!(o.status.code(), Some(2));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(words) && err.lines().count() == 1, "{err}");
        assert!(!out.exists());
    }
}

fn long_sets(strain: f64) -> Vec<String> {
    let mut sets: Vec<String> = LONG.iter().map(|s| s.to_string()).collect();
    sets.push(format!("strain={strain}"));
    sets
}

/// Wall time the uninterrupted run of the SIGKILL test must take at least.
const MIN_WALL_S: f64 = 4.0;

/// The uninterrupted run of `LONG`, in `tmp/whole-*`, with a strain target
/// large enough that the run takes at least `MIN_WALL_S` on this machine
/// in this profile: the target starts at 6 and grows by the power of two
/// the measured wall time asks for. A run killed after its first periodic
/// checkpoint (written after one second) is then far from its end however
/// fast the build is. Returns the folder and the settings.
fn sized_reference(tmp: &Path) -> (PathBuf, Vec<String>) {
    let mut strain = 6.0;
    loop {
        let dir = tmp.join(format!("whole-{strain}"));
        let sets = long_sets(strain);
        let t0 = Instant::now();
        let refs: Vec<&str> = sets.iter().map(String::as_str).collect();
        run_ok(&dir, &refs);
        let wall = t0.elapsed().as_secs_f64();
        if wall >= MIN_WALL_S || strain >= 6.0 * 64.0 {
            eprintln!("uninterrupted run: strain {strain} in {wall:.1} s");
            return (dir, sets);
        }
        strain *= (MIN_WALL_S / wall).log2().ceil().max(1.0).exp2();
    }
}

/// SIGKILL, which the run cannot see coming, after its first periodic
/// checkpoint and after it has written more output since (so the resume
/// must cut `timeseries.csv` and the trajectory back to the checkpoint).
#[test]
fn a_killed_run_resumes_bit_for_bit() {
    let tmp = tempfile::tempdir().unwrap();
    let (whole, sets) = sized_reference(tmp.path());
    let killed = tmp.path().join("killed");
    let ts = killed.join("timeseries.csv");
    let child = spawn(
        &["run", "--quiet", "--out", killed.to_str().unwrap()],
        &sets,
    );
    let mut at_checkpoint = None;
    let status = signal_when(
        child,
        "-KILL",
        "its first timed checkpoint and more output after it",
        || match at_checkpoint {
            // The checkpoint before the first step is `checkpoint.prev`
            // once the first timed one is written.
            None => {
                if killed.join("checkpoint.prev").exists() {
                    at_checkpoint = Some(size(&ts));
                }
                false
            }
            Some(s) => size(&ts) > s,
        },
    );
    assert!(!status.success());
    assert!(
        !killed.join("summary.json").exists(),
        "the run finished before the kill"
    );
    let o = run(&["run", "--quiet", "--resume", killed.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_same_results(&whole, &killed);
}

/// SIGTERM once the run has taken steps (its first output on disk): it
/// checkpoints and exits with 3. The resumed run is then SIGKILLed once it
/// has written output past that checkpoint, and resumed again: the end is
/// the uninterrupted run's, bit for bit. Nothing here waits for a periodic
/// checkpoint, so the run needs only to outlast a few thousand steps.
#[test]
fn sigterm_checkpoints_and_exits_3_then_resumes_bit_for_bit() {
    let tmp = tempfile::tempdir().unwrap();
    // Heun here, the default (ROS2) in the SIGKILL test: both integrators
    // resume bit for bit.
    let mut sets = long_sets(6.0);
    sets.push("integrator=\"heun\"".to_owned());
    let whole = tmp.path().join("whole");
    let refs: Vec<&str> = sets.iter().map(String::as_str).collect();
    run_ok(&whole, &refs);
    let header = std::fs::read_to_string(whole.join("timeseries.csv"))
        .unwrap()
        .lines()
        .next()
        .unwrap()
        .len() as u64
        + 1;

    let stopped = tmp.path().join("stopped");
    let ts = stopped.join("timeseries.csv");
    let out = stopped.to_str().unwrap();
    let child = spawn(&["run", "--quiet", "--out", out], &sets);
    let status = signal_when(child, "-TERM", "output past the header", || {
        size(&ts) > header
    });
    assert_eq!(
        status.code(),
        Some(3),
        "SIGTERM should checkpoint and exit with 3"
    );
    assert!(stopped.join("checkpoint").exists());
    assert!(!stopped.join("summary.json").exists());

    let at_checkpoint = size(&ts);
    let child = spawn(&["run", "--quiet", "--resume", out], &[]);
    let status = signal_when(child, "-KILL", "output past the checkpoint", || {
        size(&ts) > at_checkpoint
    });
    assert!(!status.success());
    assert!(!stopped.join("summary.json").exists());

    let o = run(&["run", "--quiet", "--resume", out]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_same_results(&whole, &stopped);
    // Resuming a finished run does nothing and succeeds.
    let o = run(&["run", "--quiet", "--resume", out]);
    assert!(o.status.success());
    assert_same_results(&whole, &stopped);
}

#[test]
fn a_corrupt_checkpoint_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("c");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("checkpoint"), b"not a checkpoint at all").unwrap();
    let o = run(&["run", "--quiet", "--resume", dir.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("checkpoint"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
}

#[test]
fn an_unstable_user_dt_is_refused() {
    // docs/model.md, section 6: N = 256, rho = 0.84, dt = 0.05 is silently wrong.
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("u");
    let o = run(&[
        "run",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
        "--set",
        "n=256",
        "--set",
        "rho=0.84",
        "--set",
        "dt=0.05",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("dt = 0.05") && err.contains("stability limit"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    assert!(!out.join("summary.json").exists());
}

#[test]
fn an_existing_run_is_never_overwritten() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("r");
    run_ok(&out, &["n=16", "rho=0.5", "strain=0.05", "transient=0"]);
    let before = std::fs::read(out.join("summary.json")).unwrap();
    let o = run(&[
        "run",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
        "--set",
        "n=16",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(std::fs::read(out.join("summary.json")).unwrap(), before);
}

#[test]
fn bad_input_fixtures_give_their_message_and_exit_2() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/config/bad");
    let table = std::fs::read_to_string(dir.join("expected.tsv")).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let mut checked = 0;
    for line in table
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
    {
        let (file, expected) = line.split_once('\t').expect("file<TAB>message");
        let out = tmp.path().join(file);
        let o = cli!()
            .current_dir(&dir)
            .args(["run", "--quiet", file, "--out", out.to_str().unwrap()])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(
            o.status.code(),
            Some(2),
            "{file}: exit {:?}, stderr {err}",
            o.status
        );
        assert!(
            err.contains(expected),
            "{file}: expected {expected:?} in {err:?}"
        );
        assert_eq!(err.trim().lines().count(), 1, "{file}: not one line: {err}");
        assert!(!out.join("summary.json").exists());
        checked += 1;
    }
    assert!(checked >= 15, "only {checked} fixtures");
    // --set errors too.
    let out = tmp.path().join("set");
    let o = run(&[
        "run",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
        "--set",
        "sigma=-1",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("sigma"));
}

/// `final.xyz` and `trajectory.gsd` in ASE and the gsd package
/// (python/check_outputs.py). CI installs them; set SHEARJAM_PYTHON to a
/// python that has them. Without it the test looks for them in `python3`;
/// if they are not there it fails under CI (`CI=true`) and otherwise says
/// `SKIPPED` on stderr.
#[test]
fn outputs_open_in_ase_and_gsd() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("readers");
    run_ok(
        &out,
        &[
            "n=64",
            "rho=0.82",
            "strain=1.2",
            "transient=0.2",
            "frame_every=0.3",
        ],
    );
    let python = std::env::var("SHEARJAM_PYTHON").ok();
    let required = python.is_some();
    let python = python.unwrap_or_else(|| "python3".into());
    let has = Command::new(&python)
        .args(["-c", "import ase, gsd.hoomd, numpy"])
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !has {
        assert!(!required, "SHEARJAM_PYTHON={python} lacks ase/gsd/numpy");
        shearjam_tests::skip_or_fail(
            "outputs_open_in_ase_and_gsd",
            &format!("{python} has no ase/gsd/numpy (set SHEARJAM_PYTHON to a python that has them; .ci/run makes one)"),
        );
        return;
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../python/check_outputs.py");
    let o = Command::new(&python)
        .arg(script)
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "check_outputs.py failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn allow_unstable_runs_the_user_dt_and_flags_it() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("u");
    let o = run(&[
        "run",
        "--quiet",
        "--allow-unstable",
        "--out",
        out.to_str().unwrap(),
        "--set",
        "n=256",
        "--set",
        "rho=0.84",
        "--set",
        "dt=0.05",
        "--set",
        "strain=0.02",
        "--set",
        "transient=0",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&out);
    assert_eq!(s["unstable_dt"], true);
    assert_eq!(s["dt_auto"], false);
    assert!(num(&s, "dt") >= 2.0 / num(&s, "lambda_max"));
}

/// A run can start where another ended, from its final.xyz or its GSD
/// trajectory: same particles and box, and the strain bookkeeping continues.
#[test]
fn a_run_starts_from_another_runs_final_xyz_or_gsd() {
    let tmp = tempfile::tempdir().unwrap();
    let first = tmp.path().join("first");
    let s1 = run_ok(
        &first,
        &[
            "n=48",
            "rho=0.80",
            "strain=1.3",
            "transient=0.2",
            "aspect=1.5",
        ],
    );
    for file in ["final.xyz", "trajectory.gsd"] {
        let out = tmp.path().join(format!("from-{file}"));
        let init = format!("init={}", first.join(file).display());
        let s2 = run_ok(&out, &[&init, "strain=0.4", "transient=0.1"]);
        assert_eq!(s2["n"], s1["n"]);
        assert_eq!(num(&s2, "lx"), num(&s1, "lx"), "{file}");
        assert!(
            (num(&s2, "rho") - 0.80).abs() < 1e-6,
            "{file}: rho {}",
            num(&s2, "rho")
        );
        // The new run's final strain continues the first run's total.
        let snap = xyz::read_xyz(out.join("final.xyz")).unwrap();
        let expect = num(&s1, "strain") + num(&s2, "strain");
        assert!(
            (snap.strain - expect).abs() < 1e-5,
            "{file}: strain {} vs {expect}",
            snap.strain
        );
    }
}

#[test]
fn run_help_lists_every_key_with_its_default_and_range() {
    let o = run(&["run", "--help"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let help = String::from_utf8_lossy(&o.stdout);
    let table = shearjam::config::help_text();
    for line in table.lines() {
        assert!(help.contains(line), "run --help lacks {line:?}");
    }
    let rows: Vec<&str> = table.lines().skip(1).collect();
    let keys: Vec<&str> = shearjam::config::key_names().collect();
    assert_eq!(rows.len(), keys.len());
    for (row, key) in rows.iter().zip(&keys) {
        let cols: Vec<&str> = row.split_whitespace().collect();
        assert_eq!(cols[0], *key, "{row}");
        assert!(cols.len() >= 4, "{row}: no default, range and meaning");
    }
    assert!(help.contains("  sigma            0.001         (0, 10]  "));
    assert!(help.contains("  strain           10 if no time (0, 1e7]  "));
}

/// `trajectory.gsd` carries `particles/image` and `particles/velocity`, and the
/// positions unwrapped with the image counts and each frame's box vectors move
/// between frames by no more than the fastest particle could (`max_speed` of
/// every step, from the time series) plus the affine part (the total strain's
/// change times the particle's height), across the remap of the tilt at
/// strain 0.5 as everywhere else. Read with the project's own GSD reader.
#[test]
fn gsd_unwrapped_positions_are_continuous_across_remaps() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("unwrap");
    run_ok(
        &out,
        &[
            "n=64",
            "rho=0.82",
            "strain=1.3",
            "transient=0.2",
            "frame_every=0.02",
            "sample_every=1",
        ],
    );
    let ts = std::fs::read_to_string(out.join("timeseries.csv")).unwrap();
    let speed = ts
        .lines()
        .next()
        .unwrap()
        .split(',')
        .position(|c| c == "max_speed")
        .unwrap();
    let vmax = ts
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(speed).unwrap().parse::<f64>().unwrap())
        .fold(0.0f64, f64::max);
    assert!(vmax > 0.0);
    let mut r = GsdReader::open(out.join("trajectory.gsd")).unwrap();
    assert!(r.chunk_names().iter().any(|n| n == "particles/image"));
    assert!(r.chunk_names().iter().any(|n| n == "particles/velocity"));
    let (mut prev, mut remaps_seen, mut crossed) = (None, 0, 0usize);
    let mut worst = 0.0f64;
    for f in 0..r.frames() {
        let a = r.read_arrays(f).unwrap();
        let v = a.velocity.as_ref().expect("velocity in every frame");
        assert_eq!(v.len(), 64);
        // Velocities are the equation of motion's: never faster than max_speed
        // allows (with the Heun mean of two stages), never all zero.
        let fastest = v.iter().map(|c| c[0].hypot(c[1])).fold(0.0, f64::max);
        assert!(
            fastest > 0.0 && fastest <= 2.0 * vmax,
            "frame {f}: {fastest} vs {vmax}"
        );
        let img = a.image.as_ref().expect("image in every frame");
        crossed += img.iter().filter(|i| i[0] != 0 || i[1] != 0).count();
        let un = a.unwrapped().unwrap();
        let strain = a.strain_total.unwrap();
        let time = a.time.unwrap();
        if let Some((p_un, p_strain, p_time, p_tilt)) = prev.take() {
            let (p_un, p_tilt): (Vec<[f64; 2]>, f64) = (p_un, p_tilt);
            let (ds, dt): (f64, f64) = (strain - p_strain, time - p_time);
            if (a.box_[3] - p_tilt).abs() > 0.5 {
                remaps_seen += 1;
            }
            // Non-affine motion at most vmax dt (1.5: the speed between
            // samples of a step's start), plus f32 rounding of the positions.
            let bound = 1.5 * vmax * dt + 1e-4;
            for (q, p) in un.iter().zip(&p_un) {
                let dy = q[1] - p[1];
                let dx = q[0] - p[0] - ds * 0.5 * (q[1] + p[1]);
                worst = worst.max(dx.abs().max(dy.abs()) / bound);
                assert!(
                    dx.abs() <= bound && dy.abs() <= bound,
                    "frame {f}: non-affine step ({dx}, {dy}) over {dt} of time exceeds {bound} (strain {p_strain} -> {strain})"
                );
            }
        }
        prev = Some((un, strain, time, a.box_[3]));
    }
    assert_eq!(remaps_seen, 1, "the run crosses the remap at strain 0.5");
    assert!(
        crossed > 0,
        "some particle left the box: image counts are used"
    );
    assert!(worst > 0.0);
}

/// `gsd_precision = "f64"` writes positions and velocities as f64 (values
/// no f32 holds), and the snapshot still reads back; a bad value is refused
/// in one line naming the accepted ones, and nothing is written.
#[test]
fn gsd_precision_f64_and_a_bad_value() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("f64");
    run_ok(
        &out,
        &[
            "n=16",
            "rho=0.6",
            "strain=0.3",
            "transient=0",
            "gsd_precision=\"f64\"",
        ],
    );
    let mut r = GsdReader::open(out.join("trajectory.gsd")).unwrap();
    let last = r.frames() - 1;
    let a = r.read_arrays(last).unwrap();
    let not_f32 = |v: f64| (v as f32) as f64 != v;
    assert!(a.position.iter().flatten().any(|&v| not_f32(v)));
    assert!(a.velocity.unwrap().iter().flatten().any(|&v| not_f32(v)));
    let fin = xyz::read_xyz(out.join("final.xyz")).unwrap();
    let s = r.read_snapshot(last).unwrap();
    // The box chunk stays f32 (the schema's): the read-back is as good as it.
    for (a, b) in s.x.iter().zip(&fin.x) {
        let d = (a - b).abs();
        assert!(d.min(s.lx - d) < 1e-6 * s.lx, "{a} vs {b}");
    }
    let bad = tmp.path().join("bad");
    let o = run(&[
        "run",
        "--quiet",
        "--out",
        bad.to_str().unwrap(),
        "--set",
        "gsd_precision=\"f16\"",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("gsd_precision")
            && err.contains("f16")
            && err.contains("f32")
            && err.contains("f64"),
        "{err}"
    );
    assert!(!bad.exists());
}

/// The Python example of docs/outputs.md (unwrapped positions and the mean squared
/// non-affine displacement, with gsd and numpy) runs on a run's folder and
/// prints finite numbers; the same reader mechanism as
/// `outputs_open_in_ase_and_gsd` (SHEARJAM_PYTHON; SKIPPED without the
/// readers, a failure under CI).
#[test]
fn the_readme_python_example_runs() {
    let readme =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/outputs.md"))
            .unwrap();
    let marker = "# Example: unwrapped positions";
    let start = readme
        .find(marker)
        .expect("the example is in docs/outputs.md");
    let code = &readme[start..];
    let code = &code[..code.find("```").expect("the example's block ends")];
    let python = std::env::var("SHEARJAM_PYTHON").ok();
    let required = python.is_some();
    let python = python.unwrap_or_else(|| "python3".into());
    let has = Command::new(&python)
        .args(["-c", "import gsd.hoomd, numpy"])
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !has {
        assert!(!required, "SHEARJAM_PYTHON={python} lacks gsd/numpy");
        shearjam_tests::skip_or_fail(
            "the_readme_python_example_runs",
            &format!("{python} has no gsd/numpy (set SHEARJAM_PYTHON)"),
        );
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("example");
    run_ok(
        &out,
        &[
            "n=64",
            "rho=0.82",
            "strain=1.2",
            "transient=0.2",
            "frame_every=0.1",
        ],
    );
    let o = Command::new(&python)
        .arg("-c")
        .arg(code)
        .arg(out.join("trajectory.gsd"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let msd: Vec<f64> = stdout
        .lines()
        .filter_map(|l| l.split_whitespace().nth(1)?.parse().ok())
        .collect();
    assert!(msd.len() >= 10, "{stdout}");
    assert!(msd.iter().all(|v| v.is_finite() && *v >= 0.0), "{stdout}");
    assert!(
        msd.last().unwrap() > &0.0 && msd.last().unwrap() < &100.0,
        "{stdout}"
    );
}
