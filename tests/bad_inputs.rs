//! Issue 15, "a table of at least 60 bad inputs": values (`--set`), files
//! (configurations, start files, checkpoints: garbage, FIFOs, devices,
//! folders, too large) and paths (`--out`, `--resume`), each with the exit
//! code and a fragment of the one-line message it must give, and the check
//! that nothing was written: the `--out` folder is not made, a `--resume`
//! folder is as it was. Every case runs under a deadline, so an input that
//! blocks (a FIFO read) fails the test instead of hanging it.
//!
//! `BAD_INPUTS_PRINT=1` prints each case's message.

#![cfg(unix)]

use shearjam_tests::cli;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// How long one refusal may take (a debug build, a loaded machine).
const DEADLINE: Duration = Duration::from_secs(60);

/// Runs the command line with `args`; `None` when it ran past [`DEADLINE`]
/// (it is killed).
fn run(args: &[String]) -> Option<Output> {
    let mut child = cli!()
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary runs");
    let start = Instant::now();
    while child.try_wait().expect("wait").is_none() {
        if start.elapsed() > DEADLINE {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Some(child.wait_with_output().expect("output"))
}

fn mkfifo(path: &Path) {
    let ok = Command::new("mkfifo")
        .arg(path)
        .status()
        .expect("mkfifo runs")
        .success();
    assert!(ok, "mkfifo {}", path.display());
}

/// Every file under `dir` with its bytes (a FIFO or a device as a marker).
fn tree(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return out;
    };
    for e in entries.flatten() {
        let p = e.path();
        let m = std::fs::symlink_metadata(&p).unwrap();
        if m.is_dir() {
            out.extend(tree(&p));
        } else if m.is_file() {
            out.insert(p.clone(), std::fs::read(&p).unwrap());
        } else {
            out.insert(p, format!("{:?}", m.file_type()).into_bytes());
        }
    }
    out
}

/// A two-line extended-XYZ header and `n` disks on a grid in a 10 x 10 box,
/// at total strain `strain`.
fn xyz(n: usize, strain: &str) -> String {
    let mut s = format!(
        "{n}\nLattice=\"10 0 0 0 10 0 0 0 1\" Properties=species:S:1:pos:R:3:radius:R:1 strain={strain} gamma=0\n"
    );
    for i in 0..n {
        let (x, y) = (1.0 + 2.0 * (i % 4) as f64, 1.0 + 2.0 * (i / 4) as f64);
        s.push_str(&format!("H {x} {y} 0 0.5\n"));
    }
    s
}

/// One bad input: the arguments after `shearjam`, the exit code, a
/// fragment of the message, and the folder that must stay as it was
/// (`--out`: must not exist afterwards; `--resume`: unchanged).
struct Case {
    name: &'static str,
    args: Vec<String>,
    code: i32,
    fragment: &'static str,
    keep: Keep,
}

enum Keep {
    /// This `--out` folder must not exist afterwards.
    NoOut(PathBuf),
    /// This folder must hold the same files, same bytes.
    Same(PathBuf),
}

#[test]
fn every_bad_input_is_refused_in_one_line_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let p = |name: &str| d.join(name).display().to_string();
    let write = |name: &str, bytes: &[u8]| {
        std::fs::write(d.join(name), bytes).unwrap();
        p(name)
    };

    // Files.
    let fifo_toml = d.join("fifo.toml");
    mkfifo(&fifo_toml);
    let fifo_xyz = d.join("fifo.xyz");
    mkfifo(&fifo_xyz);
    let fifo_gsd = d.join("fifo.gsd");
    mkfifo(&fifo_gsd);
    std::os::unix::fs::symlink("/dev/zero", d.join("zero.xyz")).unwrap();
    std::os::unix::fs::symlink("/dev/zero", d.join("zero.toml")).unwrap();
    std::fs::create_dir(d.join("folder.xyz")).unwrap();
    std::fs::create_dir(d.join("folder.toml")).unwrap();
    let big_toml = write("big.toml", &vec![b'#'; (1 << 20) + 1]);
    let latin1 = write("latin1.toml", b"# caf\xe9\nn = 64\n");
    let syntax = write("syntax.toml", b"n = = 4\n");
    let unknown = write("unknown.toml", b"sigmaa = 1e-3\n");
    let three = write("three.xyz", xyz(3, "0").as_bytes());
    let one = write("one.xyz", xyz(1, "0").as_bytes());
    let far = write("far.xyz", xyz(16, "1e300").as_bytes());
    // Four particles whose box is too small: for the interaction range,
    // and (smaller still) for g(x)'s bins.
    let four_in = |lattice: &str| {
        format!(
            "4\nLattice=\"{lattice} 0 0 0 {lattice} 0 0 0 1\" Properties=species:S:1:pos:R:3:radius:R:1 strain=0\n\
             H 0.1 0.1 0 0.5\nHe 0.3 0.1 0 0.7\nH 0.1 0.3 0 0.5\nHe 0.3 0.3 0 0.7\n"
        )
    };
    let small_box = write("small-box.xyz", four_in("1.5").as_bytes());
    let tiny_box = write("tiny-box.xyz", four_in("0.5").as_bytes());
    let empty_xyz = write("empty.xyz", b"");
    let garbage_gsd = write("garbage.gsd", b"GSD? no, not at all");
    let txt = write("start.txt", xyz(16, "0").as_bytes());
    let sweep_fifo = d.join("sweep.toml");
    mkfifo(&sweep_fifo);

    // Folders for --out and --resume.
    let foreign = d.join("foreign");
    std::fs::create_dir(&foreign).unwrap();
    std::fs::write(foreign.join("notes.txt"), b"mine").unwrap();
    let holds_run = d.join("holds-run");
    std::fs::create_dir(&holds_run).unwrap();
    std::fs::write(holds_run.join("checkpoint"), b"x").unwrap();
    let a_file = write("a-file", b"not a folder");
    let resume_fifo_ck = d.join("resume-fifo-checkpoint");
    std::fs::create_dir(&resume_fifo_ck).unwrap();
    mkfifo(&resume_fifo_ck.join("checkpoint"));
    let resume_zero_ck = d.join("resume-zero-checkpoint");
    std::fs::create_dir(&resume_zero_ck).unwrap();
    std::os::unix::fs::symlink("/dev/zero", resume_zero_ck.join("checkpoint")).unwrap();
    let resume_fifo_cfg = d.join("resume-fifo-config");
    std::fs::create_dir(&resume_fifo_cfg).unwrap();
    mkfifo(&resume_fifo_cfg.join("config.toml"));
    let resume_empty = d.join("resume-empty");
    std::fs::create_dir(&resume_empty).unwrap();
    let resume_garbage = d.join("resume-garbage");
    std::fs::create_dir(&resume_garbage).unwrap();
    std::fs::write(
        resume_garbage.join("checkpoint"),
        b"garbage, not a checkpoint",
    )
    .unwrap();
    let resume_edited = d.join("resume-edited");
    std::fs::create_dir(&resume_edited).unwrap();
    std::fs::write(resume_edited.join("config.toml"), b"n = 64\n").unwrap();

    let mut cases: Vec<Case> = Vec::new();
    let mut counter = 0;
    let mut out = || {
        counter += 1;
        d.join(format!("out-{counter}"))
    };
    // `shearjam run --quiet --out OUT --set ...`.
    let mut sets = |name: &'static str, values: &[&str], code: i32, fragment: &'static str| {
        let o = out();
        let mut args = vec!["run".to_owned(), "--quiet".into(), "--out".into()];
        args.push(o.display().to_string());
        for v in values {
            args.push("--set".into());
            args.push((*v).to_owned());
        }
        Case {
            name,
            args,
            code,
            fragment,
            keep: Keep::NoOut(o),
        }
    };
    let set_cases = [
        ("n = 0", vec!["n=0"], "n = 0 is out of range"),
        ("n = 3", vec!["n=3"], "n = 3 is out of range"),
        ("n = 1.5", vec!["n=1.5"], "wrong type"),
        ("n = -1", vec!["n=-1"], "n = -1"),
        ("n over 1e7", vec!["n=10000001"], "out of range"),
        ("n a string", vec!["n=abc"], "wrong type"),
        ("rho = 0", vec!["rho=0"], "rho = 0 is out of range"),
        ("rho = 2", vec!["rho=2"], "rho = 2 is out of range"),
        ("rho = nan", vec!["rho=nan"], "rho = nan"),
        ("rho = inf", vec!["rho=inf"], "rho = inf"),
        ("sigma = 0", vec!["sigma=0"], "sigma = 0 is out of range"),
        ("sigma < 0", vec!["sigma=-1"], "sigma = -1"),
        ("sigma = 11", vec!["sigma=11"], "sigma = 11"),
        ("ensemble unknown", vec!["ensemble=shear"], "ensemble"),
        ("rate in the stress ensemble", vec!["rate=1e-3"], "rate"),
        (
            "sigma in the rate ensemble",
            vec!["ensemble=rate", "sigma=1e-3"],
            "sigma",
        ),
        ("strain = 0", vec!["strain=0"], "strain = 0 is out of range"),
        (
            "strain = 1e8",
            vec!["strain=1e8"],
            "strain = 100000000 is out of range",
        ),
        ("time = 0", vec!["time=0"], "time = 0 is out of range"),
        ("time < 0", vec!["time=-1"], "time = -1"),
        ("dt = 0", vec!["dt=0"], "dt = 0 is out of range"),
        ("dt = 2", vec!["dt=2"], "dt = 2 is out of range"),
        ("seed < 0", vec!["seed=-1"], "seed = -1"),
        ("alpha = 3", vec!["alpha=3"], "alpha = 3"),
        ("d = 0", vec!["d=0"], "d = 0 is out of range"),
        ("d_gamma = 2000", vec!["d_gamma=2000"], "d_gamma = 2000"),
        ("aspect = 0.1", vec!["aspect=0.1"], "aspect = 0.1"),
        ("aspect = 5", vec!["aspect=5"], "aspect = 5"),
        ("scalar = f16", vec!["scalar=f16"], "scalar"),
        ("integrator = euler", vec!["integrator=euler"], "integrator"),
        (
            "transient not below strain",
            vec!["transient=10"],
            "transient",
        ),
        ("transient < 0", vec!["transient=-1"], "transient = -1"),
        (
            "sample_every = 0",
            vec!["sample_every=0"],
            "sample_every = 0",
        ),
        (
            "frame_every < 0",
            vec!["frame_every=-1"],
            "frame_every = -1",
        ),
        ("gx_every = 0", vec!["gx_every=0"], "gx_every = 0"),
        ("gx_bin = 0", vec!["gx_bin=0"], "gx_bin = 0"),
        (
            "gx_bin too wide for the box",
            vec!["gx_bin=10"],
            "gx_bin = 10",
        ),
        ("gx_slab = 11", vec!["gx_slab=11"], "gx_slab = 11"),
        ("dt_safety = 1", vec!["dt_safety=1"], "dt_safety = 1"),
        ("jam_tol = 0.1", vec!["jam_tol=0.1"], "jam_tol = 0.1"),
        (
            "checkpoint_every = 0.5",
            vec!["checkpoint_every=0.5"],
            "checkpoint_every",
        ),
        ("an unknown key", vec!["bogus=1"], "unknown key"),
        ("--set without =", vec!["noequals"], "expected KEY=VALUE"),
        ("--set with no key", vec!["=3"], "expected KEY=VALUE"),
        (
            "dt above the stability limit",
            vec!["dt=1"],
            "stability limit",
        ),
        // Requests that can never finish.
        ("dt = 1e-12", vec!["dt=1e-12"], "needs at least about"),
        (
            "sigma = 1e-300",
            vec!["sigma=1e-300"],
            "needs at least about",
        ),
        (
            "rate = 1e-300",
            vec!["ensemble=rate", "rate=1e-300"],
            "needs at least about",
        ),
        (
            "time = 1e12",
            vec!["time=1e12"],
            "needs at least about 4.0e12 steps",
        ),
        (
            "jam_tol = 1e-300",
            vec!["jam_tol=1e-300"],
            "jam_tol = 1e-300 is below",
        ),
        (
            "jam_tol = 1e-7 in f32",
            vec!["scalar=f32", "jam_tol=1e-7"],
            "accepted for scalar = \"f32\"",
        ),
        ("a tiny density", vec!["rho=1e-12"], "memory"),
    ];
    let n_sets = set_cases.len();
    for (name, values, fragment) in set_cases {
        cases.push(sets(name, &values, 2, fragment));
    }
    // Start files.
    let init = |f: &str| format!("init={f}");
    let init_cases = [
        ("init a FIFO", init(&fifo_xyz.display().to_string()), "init"),
        (
            "init a GSD FIFO",
            init(&fifo_gsd.display().to_string()),
            "init",
        ),
        ("init /dev/zero", init(&p("zero.xyz")), "init"),
        ("init a folder", init(&p("folder.xyz")), "init"),
        (
            "init 3 particles",
            init(&three),
            "3 particles: accepted 4 to",
        ),
        ("init 1 particle", init(&one), "1 particles: accepted 4 to"),
        (
            "init at strain 1e300",
            init(&far),
            "strain 1e300 is too large",
        ),
        (
            "init 4 particles in a box too small for their range",
            init(&small_box),
            "small-box.xyz\": box side 1.5e0 is too small for the interaction range: both sides must exceed 2.8e0",
        ),
        (
            "init 4 particles in a box too small for g(x)",
            init(&tiny_box),
            "tiny-box.xyz\": its box: gx_bin = 0.25 gives 1 bins",
        ),
        ("init empty", init(&empty_xyz), "init ="),
        ("init garbage GSD", init(&garbage_gsd), "init ="),
        ("init .txt", init(&txt), "init"),
        ("init missing", init(&p("missing.xyz")), "missing.xyz"),
    ];
    for (name, value, fragment) in init_cases {
        let o = out();
        cases.push(Case {
            name,
            args: vec![
                "run".into(),
                "--quiet".into(),
                "--out".into(),
                o.display().to_string(),
                "--set".into(),
                value,
            ],
            code: 2,
            fragment,
            keep: Keep::NoOut(o),
        });
    }
    // Configuration files.
    let config_cases = [
        ("config a FIFO", fifo_toml.display().to_string(), "a FIFO"),
        ("config /dev/zero", p("zero.toml"), "a character device"),
        ("config a folder", p("folder.toml"), "a folder"),
        ("config missing", p("missing.toml"), "cannot read"),
        ("config over 1 MiB", big_toml, "more than the 1 MiB"),
        ("config not UTF-8", latin1, "not UTF-8"),
        ("config TOML syntax", syntax, "TOML syntax error"),
        ("config unknown key", unknown, "unknown key \"sigmaa\""),
    ];
    for (name, file, fragment) in config_cases {
        let o = out();
        cases.push(Case {
            name,
            args: vec![
                "run".into(),
                "--quiet".into(),
                file,
                "--out".into(),
                o.display().to_string(),
            ],
            code: 2,
            fragment,
            keep: Keep::NoOut(o),
        });
    }
    // Paths.
    let s = |v: &Path| v.display().to_string();
    let run_out = |o: &Path| vec!["run".into(), "--quiet".into(), "--out".into(), s(o)];
    cases.push(Case {
        name: "--out /",
        args: run_out(Path::new("/")),
        code: 2,
        fragment: "the root folder is never an output folder",
        keep: Keep::NoOut(d.join("never")),
    });
    cases.push(Case {
        name: "--out a file",
        args: run_out(Path::new(&a_file)),
        code: 2,
        fragment: "exists and is not a folder",
        keep: Keep::Same(d.join("never")),
    });
    cases.push(Case {
        name: "--out someone else's folder",
        args: run_out(&foreign),
        code: 2,
        fragment: "holds files shearjam did not write (notes.txt",
        keep: Keep::Same(foreign.clone()),
    });
    cases.push(Case {
        name: "--out a folder holding a run",
        args: run_out(&holds_run),
        code: 2,
        fragment: "already holds a run",
        keep: Keep::Same(holds_run.clone()),
    });
    let resume = |dir: &Path| vec!["run".into(), "--quiet".into(), "--resume".into(), s(dir)];
    let resume_cases = [
        (
            "--resume a missing folder",
            d.join("nowhere"),
            "no such folder",
        ),
        ("--resume a FIFO checkpoint", resume_fifo_ck, "a FIFO"),
        (
            "--resume a /dev/zero checkpoint",
            resume_zero_ck,
            "a character device",
        ),
        ("--resume a FIFO config.toml", resume_fifo_cfg, "a FIFO"),
        ("--resume an empty folder", resume_empty, "not a run folder"),
        (
            "--resume a garbage checkpoint",
            resume_garbage,
            "checkpoint",
        ),
        (
            "--resume a config.toml not ours",
            resume_edited,
            "not as shearjam wrote it",
        ),
    ];
    for (name, dir, fragment) in resume_cases {
        cases.push(Case {
            name,
            args: resume(&dir),
            code: 2,
            fragment,
            keep: Keep::Same(dir),
        });
    }
    // The command line itself (clap: exit 2).
    cases.push(Case {
        name: "run without --out",
        args: vec![
            "run".into(),
            "--quiet".into(),
            "--set".into(),
            "n=64".into(),
        ],
        code: 2,
        fragment: "--out",
        keep: Keep::Same(d.join("never")),
    });
    let o = out();
    cases.push(Case {
        name: "--resume with --set",
        args: vec![
            "run".into(),
            "--resume".into(),
            s(&holds_run),
            "--set".into(),
            "n=64".into(),
            "--out".into(),
            s(&o),
        ],
        code: 2,
        fragment: "cannot be used with",
        keep: Keep::NoOut(o),
    });
    // Sweep files.
    for (name, file, fragment) in [
        ("sweep plan a FIFO", s(&sweep_fifo), "a FIFO"),
        (
            "sweep plan /dev/zero",
            "/dev/zero".to_owned(),
            "a character device",
        ),
    ] {
        let o = out();
        cases.push(Case {
            name,
            args: vec!["sweep".into(), "plan".into(), file, "--out".into(), s(&o)],
            code: 2,
            fragment,
            keep: Keep::NoOut(o),
        });
    }

    assert!(cases.len() >= 60, "only {} cases", cases.len());
    assert!(n_sets >= 40);
    let print = std::env::var_os("BAD_INPUTS_PRINT").is_some();
    let mut failures = Vec::new();
    for case in &cases {
        let before = match &case.keep {
            Keep::Same(dir) => tree(dir),
            Keep::NoOut(_) => BTreeMap::new(),
        };
        let Some(o) = run(&case.args) else {
            failures.push(format!(
                "{}: still running after {DEADLINE:?} (blocked?)",
                case.name
            ));
            continue;
        };
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        if print {
            eprintln!("{:<40} {:?} {}", case.name, o.status.code(), err.trim());
        }
        let mut why = Vec::new();
        if o.status.code() != Some(case.code) {
            why.push(format!(
                "exit {:?}, expected {}",
                o.status.code(),
                case.code
            ));
        }
        if err.contains("panicked") {
            why.push("panicked".to_owned());
        }
        // clap's usage errors span a few lines; ours are one.
        let clap = err.contains("Usage:");
        if !clap && err.trim().lines().count() != 1 {
            why.push("not one line".to_owned());
        }
        if !err.contains(case.fragment) {
            why.push(format!("no {:?}", case.fragment));
        }
        match &case.keep {
            Keep::NoOut(dir) if dir.exists() => why.push(format!("{} was made", dir.display())),
            Keep::Same(dir) if tree(dir) != before => {
                why.push(format!("{} changed", dir.display()))
            }
            _ => {}
        }
        if !why.is_empty() {
            failures.push(format!(
                "{}: {} ({})",
                case.name,
                why.join(", "),
                err.trim()
            ));
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} bad inputs misbehaved:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
}

/// A run whose time target ends it before its transient does: exit 0, a
/// warning on stderr, and `averaged_steps: 0` with null results in the
/// summary (it was null results and silence).
#[test]
fn a_run_that_ends_in_its_transient_says_so() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("short");
    let args: Vec<String> = [
        "run",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
        "--set",
        "n=16",
        "--set",
        "time=1",
        "--set",
        "transient=0.5",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let o = run(&args).expect("a short run ends");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(
        err.contains("warning:") && err.contains("before its transient"),
        "{err}"
    );
    let text = std::fs::read_to_string(out.join("summary.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["averaged_steps"], 0, "{text}");
    assert!(v["inv_eta"].is_null(), "{text}");
    assert_eq!(v["status"], "done");
}

/// `--allow-long` runs what the step bound and the jam_tol floor refuse:
/// a flowing state finishes whatever its jam_tol.
#[test]
fn allow_long_runs_a_request_the_bounds_refuse() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("long");
    let mut args: Vec<String> = ["run", "--quiet", "--out", out.to_str().unwrap()]
        .iter()
        .map(|s| s.to_string())
        .collect();
    for s in [
        "n=16",
        "rho=0.6",
        "sigma=1e-2",
        "strain=0.05",
        "transient=0",
        "jam_tol=1e-300",
    ] {
        args.extend(["--set".to_owned(), s.to_owned()]);
    }
    let o = run(&args).expect("runs");
    assert_eq!(o.status.code(), Some(2), "without the flag it is refused");
    assert!(!out.exists());
    args.push("--allow-long".into());
    let o = run(&args).expect("a short run ends");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(out.join("summary.json").is_file());
}
