//! `integrator = "ros2-implicit"` through the command line: its statistics
//! against ROS2's (the default) within the combined error bars at sigma =
//! 1e-3 and 1e-4, the exact dilute limit, a resume after SIGTERM and
//! SIGKILL that is bit for bit the uninterrupted run, and the keys that
//! belong to it refused elsewhere.

use serde_json::Value;
use shearjam_tests::{cli, dilute_rows, num, summary};
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Output};
use std::time::{Duration, Instant};

fn run(args: &[&str]) -> Output {
    cli!().args(args).output().expect("the binary runs")
}

fn run_ok(out: &Path, sets: &[String]) -> Value {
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

fn sets(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

/// The implicit integrator's line of `run.log` (its last session's).
struct SolverLog {
    tolerance: f64,
    accepted: u64,
    rejected: u64,
    cg_iterations: u64,
}

fn solver_log(dir: &Path) -> SolverLog {
    let log = std::fs::read_to_string(dir.join("run.log")).unwrap();
    let line = log
        .lines()
        .rfind(|l| l.starts_with("integrator ros2-implicit "))
        .unwrap_or_else(|| panic!("no solver line in run.log: {log}"));
    let words: Vec<&str> = line.split_whitespace().collect();
    let after = |key: &str| {
        let k = words.iter().position(|w| *w == key).unwrap();
        words[k + 1]
    };
    SolverLog {
        tolerance: after("tolerance").parse().unwrap(),
        accepted: after("accepted_steps").parse().unwrap(),
        rejected: after("rejected_steps").parse().unwrap(),
        cg_iterations: after("cg_iterations").parse().unwrap(),
    }
}

/// Mean and standard error over runs.
fn mean_err(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0);
    (m, (var / n).sqrt())
}

/// Three seeds of each integrator at N = 128, rho = 0.80: inv_eta (each
/// run's blocking error bar and the seeds' spread), energy, pressure and
/// contacts (the seeds' spread) agree within three combined error bars.
/// The implicit runs also report their solver's work, and their steps meet
/// the tolerance.
#[test]
fn its_statistics_agree_with_ros2_within_the_error_bars() {
    let tmp = tempfile::tempdir().unwrap();
    for (sigma, strain, transient) in [("1e-3", "4", "1"), ("1e-4", "2", "0.5")] {
        let mut by = Vec::new();
        for integrator in ["ros2", "ros2-implicit"] {
            let mut runs = Vec::new();
            for seed in 1..=3 {
                let dir = tmp.path().join(format!("{integrator}-{sigma}-{seed}"));
                let s = run_ok(
                    &dir,
                    &sets(&[
                        "n=128",
                        "rho=0.80",
                        &format!("sigma={sigma}"),
                        &format!("strain={strain}"),
                        &format!("transient={transient}"),
                        &format!("seed={seed}"),
                        &format!("integrator=\"{integrator}\""),
                        "frame_every=0",
                    ]),
                );
                assert_eq!(s["jammed"], false, "{s}");
                assert_eq!(s["integrator"], integrator, "{s}");
                if integrator == "ros2-implicit" {
                    let cost = solver_log(&dir);
                    assert_eq!(cost.tolerance, 1e-5);
                    assert_eq!(cost.accepted, s["steps"].as_u64().unwrap(), "{s}");
                    assert!(cost.cg_iterations > cost.accepted, "{s}");
                    let ts = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
                    let mut lines = ts.lines();
                    assert!(lines
                        .next()
                        .unwrap()
                        .ends_with(",cg_iterations,rejected_steps"));
                    for line in lines {
                        let cols: Vec<&str> = line.split(',').collect();
                        assert_eq!(cols.len(), 12, "{line}");
                        let err: f64 = cols[9].parse().unwrap();
                        assert!(err <= 1e-5, "step error {err} above the tolerance: {line}");
                    }
                } else {
                    let log = std::fs::read_to_string(dir.join("run.log")).unwrap();
                    assert!(!log.contains("cg_iterations"), "{log}");
                }
                runs.push(s);
            }
            by.push(runs);
        }
        let (ros2, implicit) = (&by[0], &by[1]);
        for key in ["inv_eta", "energy", "pressure", "contacts"] {
            let a: Vec<f64> = ros2.iter().map(|s| num(s, key)).collect();
            let b: Vec<f64> = implicit.iter().map(|s| num(s, key)).collect();
            let ((ma, ea), (mb, eb)) = (mean_err(&a), mean_err(&b));
            let (mut ea, mut eb) = (ea, eb);
            if key == "inv_eta" {
                // At least the runs' own error bars, averaged over seeds.
                let own = |r: &Vec<Value>| {
                    r.iter().map(|s| num(s, "inv_eta_err")).sum::<f64>()
                        / r.len() as f64
                        / 3f64.sqrt()
                };
                ea = ea.max(own(ros2));
                eb = eb.max(own(implicit));
            }
            let bar = (ea * ea + eb * eb).sqrt();
            eprintln!(
                "sigma {sigma} {key}: ros2 {ma:.5e} ± {ea:.2e}, implicit {mb:.5e} ± {eb:.2e}"
            );
            assert!(
                (ma - mb).abs() <= 3.0 * bar,
                "sigma {sigma}: {key} {ma} ± {ea} (ros2) against {mb} ± {eb} (ros2-implicit)"
            );
        }
    }
}

/// No contacts: inv_eta = D_gamma A exactly, no step rejected, no error.
#[test]
fn the_dilute_limit_is_exact() {
    let tmp = tempfile::tempdir().unwrap();
    let (init, area) = dilute_rows(tmp.path());
    for (sigma, d_gamma) in [(1e-3, 1.0), (1e-5, 0.5)] {
        let out = tmp.path().join(format!("dilute-{sigma}-{d_gamma}"));
        let s = run_ok(
            &out,
            &[
                format!("init={}", init.display()),
                format!("sigma={sigma}"),
                format!("d_gamma={d_gamma}"),
                "strain=2".into(),
                "transient=0.5".into(),
                "integrator=\"ros2-implicit\"".into(),
            ],
        );
        let expected = d_gamma * area;
        let got = num(&s, "inv_eta");
        assert!(
            ((got - expected) / expected).abs() < 1e-10,
            "inv_eta {got}, expected D_gamma A = {expected}"
        );
        assert_eq!(num(&s, "contacts"), 0.0);
        assert_eq!(solver_log(&out).rejected, 0, "{s}");
        assert_eq!(s["jammed"], false);
    }
}

fn size(path: &Path) -> u64 {
    std::fs::metadata(path).map_or(0, |m| m.len())
}

fn spawn(args: &[&str], sets: &[String]) -> Child {
    let mut c = cli!();
    c.args(args);
    for s in sets {
        c.args(["--set", s]);
    }
    c.spawn().unwrap()
}

/// Waits until `ready` holds (a moment seen in the run folder, never a
/// time; five minutes guard against a hang), then sends `signal`.
fn signal_when(mut child: Child, signal: &str, ready: impl Fn() -> bool) -> ExitStatus {
    let start = Instant::now();
    while !ready() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the run ended ({status}) before the signal: make it longer");
        }
        assert!(start.elapsed() < Duration::from_secs(300), "hung");
        std::thread::sleep(Duration::from_millis(5));
    }
    let ok = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
    child.wait().unwrap()
}

/// SIGTERM once the run has written rows (it checkpoints and exits with
/// 3), resumed, SIGKILLed once it has written more, resumed again: every
/// output is the uninterrupted run's, byte for byte (the controller's step
/// length and CG's starting stages are in the checkpoint).
#[test]
fn a_stopped_and_killed_run_resumes_bit_for_bit() {
    let tmp = tempfile::tempdir().unwrap();
    let sets = sets(&[
        "n=256",
        "rho=0.82",
        "sigma=2e-3",
        "strain=3",
        "transient=0.5",
        "seed=4",
        "sample_every=1",
        "integrator=\"ros2-implicit\"",
        "tolerance=2e-5",
    ]);
    let whole = tmp.path().join("whole");
    run_ok(&whole, &sets);
    let header = "time,strain,gamma_dot,energy_per_particle,pressure,p_xy,contact_number,max_speed,dt,step_error,cg_iterations,rejected_steps\n";
    let text = std::fs::read_to_string(whole.join("timeseries.csv")).unwrap();
    assert!(text.starts_with(header));
    assert!(std::fs::read_to_string(whole.join("config.toml"))
        .unwrap()
        .contains("tolerance = 2e-5"));

    let stopped = tmp.path().join("stopped");
    let ts = stopped.join("timeseries.csv");
    let out = stopped.to_str().unwrap();
    let child = spawn(&["run", "--quiet", "--out", out], &sets);
    let status = signal_when(child, "-TERM", || size(&ts) > header.len() as u64);
    assert_eq!(
        status.code(),
        Some(3),
        "SIGTERM checkpoints and exits with 3"
    );
    assert!(!stopped.join("summary.json").exists());
    let at_checkpoint = size(&ts);
    let child = spawn(&["run", "--quiet", "--resume", out], &[]);
    let status = signal_when(child, "-KILL", || size(&ts) > at_checkpoint);
    assert!(!status.success());
    assert!(!stopped.join("summary.json").exists());
    let o = run(&["run", "--quiet", "--resume", out]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "summary.json",
        "timeseries.csv",
        "gx.csv",
        "final.xyz",
        "trajectory.gsd",
        "config.toml",
    ] {
        let (a, b) = (
            std::fs::read(whole.join(f)).unwrap(),
            std::fs::read(stopped.join(f)).unwrap(),
        );
        assert!(
            a == b,
            "{f} differs between the resumed and the uninterrupted run"
        );
    }
}

/// `tolerance` belongs to ros2-implicit, and ros2-implicit chooses its own
/// dt: either misplaced is refused with a message that says so.
#[test]
fn misplaced_keys_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    for (set, words) in [
        (
            vec!["tolerance=1e-4"],
            "tolerance = 0.0001 is set, but integrator = \"ros2\"",
        ),
        (
            vec!["integrator=\"ros2-implicit\"", "dt=0.01"],
            "dt = 0.01 is set, but integrator = \"ros2-implicit\"",
        ),
    ] {
        let out = tmp.path().join("x");
        let mut args = vec!["run", "--quiet", "--out", out.to_str().unwrap()];
        for s in &set {
            args.push("--set");
            args.push(s);
        }
        let o = run(&args);
        assert!(!o.status.success());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(words), "{err}");
        assert!(!out.exists());
    }
}
