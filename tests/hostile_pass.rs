//! Issue 26's fresh hostile pass (`docs/studies/hostile_pass.sh`, its table
//! `docs/hostile-pass.md`): each failure it found, inflicted here as the
//! pass does it, through the command line, with the exit code, the one-line
//! message and what is (not) on disk checked.

use shearjam_tests::{assert_refused, cli, plan_sweep, stderr};
use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn sj() -> Command {
    cli!()
}

fn run(args: &[&str]) -> Output {
    sj().args(args).output().expect("the binary runs")
}

/// The tiny run of the pass: N = 16, strain 0.05 (a few steps).
const TINY: [&str; 10] = [
    "--set",
    "n=16",
    "--set",
    "rho=0.6",
    "--set",
    "sigma=1e-2",
    "--set",
    "strain=0.05",
    "--set",
    "transient=0",
];

fn tiny_run(out: &Path) -> Output {
    let mut args = vec!["run", "-q", "--out", out.to_str().unwrap()];
    args.extend(TINY);
    run(&args)
}

/// Every file under `dir` with its bytes.
fn tree(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut m = BTreeMap::new();
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let p = e.path();
            if e.file_type().unwrap().is_dir() {
                m.insert(p.clone(), Vec::new());
                m.extend(tree(&p));
            } else {
                m.insert(p.clone(), std::fs::read(&p).unwrap_or_default());
            }
        }
    }
    m
}

fn full() -> Stdio {
    Stdio::from(File::create("/dev/full").expect("/dev/full"))
}

/// A plan of 4 tiny points in `tmp/s`.
fn plan(tmp: &Path) -> PathBuf {
    plan_sweep(
        cli!(),
        tmp,
        "s",
        "[run]\nn = 16\nstrain = 0.05\ntransient = 0\n[grid]\nrho = [0.6, 0.7]\nsigma = [1e-2, 2e-2]\n",
    )
}

/// With standard error on a full device, `eprintln!` panicked (the run's
/// own-checks warning, the error line of a refusal), and the panic's message
/// could not be written either: exit 101 and nothing said, a finished run
/// among them. Now the run's result stands and a refusal is still exit 2.
#[test]
fn standard_error_on_a_full_device_is_no_panic() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("o");
    let mut args = vec!["run", "-q", "--out", out.to_str().unwrap()];
    args.extend(TINY);
    let o = sj().args(&args).stderr(full()).output().unwrap();
    assert_eq!(o.status.code(), Some(0), "a finished run: {:?}", o.status);
    assert!(out.join("summary.json").is_file());

    let bad = tmp.path().join("bad");
    let o = sj()
        .args(["run", "--set", "n=nan", "--out", bad.to_str().unwrap()])
        .stderr(full())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "bad input: {:?}", o.status);
    assert!(!bad.exists());
}

/// `--help` and `--version` into a full device said nothing and exited 0
/// (clap's print ignores the write error): now one line naming standard
/// output and exit 1; into a closed pipe they stay quiet.
#[test]
fn help_and_version_into_a_full_device_fail_in_one_line() {
    for args in [&["--version"][..], &["run", "--help"], &["--help"]] {
        let o = sj().args(args).stdout(full()).output().unwrap();
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains("standard output"), "{args:?}: {err}");
    }
    let o = run(&["--version"]);
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stdout).starts_with("shearjam "));
}

/// clap's argument errors were three to five lines (the error, a tip, the
/// usage, "For more information"), and a negative value was "unexpected
/// argument '-1' found" instead of the option's range. Now one line, and
/// `-1` reaches the option.
#[test]
fn argument_errors_are_one_line_and_negative_values_reach_their_option() {
    let tmp = tempfile::tempdir().unwrap();
    let o = run(&["run", "--resume", "x", "--set", "sigma=1e-3"]);
    assert_refused(&o, "--resume with --set", &["--resume", "--set", "usage:"]);
    let o = run(&["reproduce", "--quick", "--preset", "tiny", "--out", "r"]);
    assert_refused(&o, "--quick with --preset", &["--quick", "--preset"]);
    let o = run(&["bench", "--seconds", "-1"]);
    assert_refused(&o, "bench --seconds -1", &["--seconds -1", "accepted"]);
    let o = run(&["analyze", "collapse", "t.csv", "--seed", "-1"]);
    assert_refused(
        &o,
        "--seed -1",
        &["'-1'", "--seed", "accepted a whole number"],
    );
    let o = run(&["analyze", "collapse", "t.csv", "--rho-c-range", "0.9,0.8"]);
    assert_refused(&o, "--rho-c-range 0.9,0.8", &["0.9,0.8", "A < B"]);
    let dir = plan(tmp.path());
    let before = tree(&dir);
    for shard in ["3/2", "0/0", "a/b"] {
        let o = run(&["sweep", "run", dir.to_str().unwrap(), "--shard", shard]);
        assert_refused(&o, shard, &[shard, "0 <= I < K"]);
    }
    let o = run(&["sweep", "run", dir.to_str().unwrap(), "--index", "-1"]);
    assert_refused(&o, "--index -1", &["'-1'", "--index"]);
    assert_eq!(tree(&dir), before, "a refused sweep run changed the plan");
}

/// `SLURM_ARRAY_TASK_ID=999` on a plan of 4 points was refused as
/// "--index 999: ...", an option the user never typed; `..._COUNT=0` as
/// "--shard 0/0". Now the message names the variables.
#[test]
fn a_bad_slurm_task_from_the_environment_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = plan(tmp.path());
    let before = tree(&dir);
    let d = dir.to_str().unwrap();
    let o = sj()
        .args(["sweep", "run", d])
        .env("SLURM_ARRAY_TASK_ID", "999")
        .output()
        .unwrap();
    assert_refused(&o, "ID 999", &["SLURM_ARRAY_TASK_ID=999", "indices 0 to 3"]);
    let o = sj()
        .args(["sweep", "run", d])
        .env("SLURM_ARRAY_TASK_ID", "0")
        .env("SLURM_ARRAY_TASK_COUNT", "0")
        .output()
        .unwrap();
    assert_refused(&o, "COUNT 0", &["SLURM_ARRAY_TASK_COUNT=0", "ID < COUNT"]);
    let o = sj()
        .args(["sweep", "run", d])
        .env("SLURM_ARRAY_TASK_ID", "abc")
        .output()
        .unwrap();
    assert_refused(&o, "ID abc", &["'abc'", "SLURM_ARRAY_TASK_ID"]);
    assert_eq!(tree(&dir), before);
}

/// `sweep run --jobs 1000000` and `reproduce --jobs 1000000000` ran (as many
/// threads as points); `--threads` and `jam --jobs` stop at 256. Now the
/// same range, nothing written.
#[test]
fn jobs_beyond_the_thread_bound_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = plan(tmp.path());
    let before = tree(&dir);
    let o = run(&["sweep", "run", dir.to_str().unwrap(), "--jobs", "1000000"]);
    assert_refused(&o, "sweep --jobs", &["--jobs 1000000", "accepted 1 to 256"]);
    assert_eq!(tree(&dir), before);
    let r = tmp.path().join("r");
    let o = run(&[
        "reproduce",
        "--preset",
        "tiny",
        "--jobs",
        "1000000000",
        "--out",
        r.to_str().unwrap(),
    ]);
    assert_refused(
        &o,
        "reproduce --jobs",
        &["--jobs 1000000000", "accepted 1 to 256"],
    );
    assert!(!r.exists(), "the refused reproduce made its folder");
}

/// A sweep table with `nan` in a row's inv_eta read it as an empty cell
/// (the fit then failed blaming the densities, or went on without it), a
/// table with inv_eta twice used the first silently, and 1e308 made the
/// fit's powers infinite. Now each is refused in one line naming it.
#[test]
fn a_table_with_a_bad_cell_or_a_column_twice_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let good = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/tables/quick-determined.csv"),
    )
    .unwrap();
    let lines: Vec<&str> = good.lines().collect();
    let col = lines[0].split(',').position(|h| h == "inv_eta").unwrap();
    let with_cell = |v: &str| {
        let mut out = vec![lines[0].to_owned()];
        for (k, l) in lines[1..].iter().enumerate() {
            let mut cells: Vec<String> = l.split(',').map(str::to_owned).collect();
            if k == 0 {
                cells[col] = v.to_owned();
            }
            out.push(cells.join(","));
        }
        out.join("\n") + "\n"
    };
    for (v, words) in [
        ("nan", &["line 2", "inv_eta = \"nan\""][..]),
        ("1e308", &["inv_eta = \"1e308\"", "at most 1e150"]),
        ("fast", &["inv_eta = \"fast\""]),
    ] {
        let t = tmp.path().join(format!("t-{v}.csv"));
        std::fs::write(&t, with_cell(v)).unwrap();
        let o = run(&[
            "analyze",
            "collapse",
            t.to_str().unwrap(),
            "--bootstrap",
            "3",
        ]);
        assert_refused(&o, v, words);
    }
    let twice: String = good
        .lines()
        .enumerate()
        .map(|(k, l)| {
            if k == 0 {
                format!("{l},inv_eta\n")
            } else {
                format!("{l},1\n")
            }
        })
        .collect();
    let t = tmp.path().join("twice.csv");
    std::fs::write(&t, twice).unwrap();
    let o = run(&[
        "analyze",
        "collapse",
        t.to_str().unwrap(),
        "--bootstrap",
        "3",
    ]);
    assert_refused(&o, "inv_eta twice", &["\"inv_eta\" twice"]);
    // The table as collected still fits.
    let t = tmp.path().join("good.csv");
    std::fs::write(&t, &good).unwrap();
    let o = run(&[
        "analyze",
        "collapse",
        t.to_str().unwrap(),
        "--bootstrap",
        "3",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// A `checkpoint` that is a folder (a good `checkpoint.prev` beside it):
/// the resume fell back to `checkpoint.prev`, cut the outputs back to it,
/// and failed at its first save (the rename onto a folder), exit 1 and a
/// changed folder. Now refused before anything, the folder as it was.
#[test]
fn a_checkpoint_that_is_a_folder_is_refused_before_anything() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("o");
    // A finished run: its checkpoint and the first one, checkpoint.prev.
    let o = tiny_run(&out);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.join("checkpoint.prev").is_file());
    let ck = out.join("checkpoint");
    std::fs::remove_file(&ck).unwrap();
    std::fs::create_dir(&ck).unwrap();
    let before = tree(&out);
    let o = run(&["run", "--resume", out.to_str().unwrap()]);
    assert_refused(&o, "checkpoint a folder", &["checkpoint", "a folder"]);
    assert_eq!(tree(&out), before, "the refused resume changed the folder");
}

/// `sweep slurm --time` checked only its characters: `-1`, `::` and
/// `1:2:3:4` went into `#SBATCH --time=` (sbatch refuses them at submission).
/// Now sbatch's forms only, nothing written for the others.
#[test]
fn a_slurm_time_limit_must_be_one_of_sbatchs_forms() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = plan(tmp.path());
    let d = dir.to_str().unwrap();
    let before = tree(&dir);
    for t in ["-1", "::", "1:2:3:4", "25:99:99", "1-", "1:2:", "1:60"] {
        let o = run(&["sweep", "slurm", d, "--time", t]);
        assert_refused(&o, t, &["--time", "expected a Slurm time"]);
        assert_eq!(tree(&dir), before, "--time {t} wrote into the plan");
    }
    for t in [
        "90",
        "30:00",
        "24:00:00",
        "1-00",
        "1-12:30",
        "2-00:00:00",
        "0",
    ] {
        let o = run(&["sweep", "slurm", d, "--time", t]);
        assert!(o.status.success(), "--time {t}: {}", stderr(&o));
        let script = String::from_utf8_lossy(&o.stdout).into_owned();
        assert!(script.contains(&format!("--time={t}")), "{t}: {script}");
    }
}

/// A start file whose Lattice tilt is 1e6 in a 6 x 6 box (gamma = 1.7e5,
/// outside the window shearjam and LAMMPS keep it in): the folder was made
/// and the first step failed, exit 1 and a half-written folder. Now refused
/// before the folder, naming gamma and the window.
#[test]
fn a_start_file_tilted_far_outside_its_window_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let mut text = String::from(
        "16\nLattice=\"6 0 0 1e6 6 0 0 0 1\" Properties=species:S:1:pos:R:3:radius:R:1\n",
    );
    for i in 0..16 {
        let (x, y) = ((i % 4) as f64 * 1.5 + 0.75, (i / 4) as f64 * 1.5 + 0.75);
        let r = if i % 2 == 0 { 0.5 } else { 0.7 };
        text.push_str(&format!("A {x} {y} 0 {r}\n"));
    }
    let init = tmp.path().join("tilted.xyz");
    std::fs::write(&init, &text).unwrap();
    let out = tmp.path().join("o");
    let set = format!("init={}", init.display());
    let o = run(&[
        "run",
        "-q",
        "--out",
        out.to_str().unwrap(),
        "--set",
        &set,
        "--set",
        "strain=0.05",
        "--set",
        "transient=0",
    ]);
    assert_refused(&o, "tilt 1e6", &["gamma = 1.667e5", "Lx/(2 Ly) = 0.5"]);
    assert!(!out.exists(), "the refused run made {}", out.display());
    // A tilt inside the window runs.
    std::fs::write(&init, text.replace("0 1e6 6", "0 2.5 6")).unwrap();
    let o = tiny_or_init(&out, &set);
    assert!(o.status.success(), "{}", stderr(&o));
}

fn tiny_or_init(out: &Path, set: &str) -> Output {
    run(&[
        "run",
        "-q",
        "--out",
        out.to_str().unwrap(),
        "--set",
        set,
        "--set",
        "strain=0.05",
        "--set",
        "transient=0",
    ])
}

/// The pass's own first case, kept: a plain tiny run still works (the
/// harness's reference).
#[test]
fn the_tiny_run_of_the_pass_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let o = tiny_run(&tmp.path().join("o"));
    assert!(o.status.success(), "{}", stderr(&o));
}
