//! Shared helpers for shearjam's integration and property tests: building
//! systems of any scalar type, per-type tolerances, and the macro that runs
//! one property body for every scalar type (nalgebra's `gen_tests!` habit).

use rand_core::SeedableRng;
use rand_pcg::Pcg64;
use shearjam_kernel::{
    bidisperse_disk_area, bidisperse_radii, box_for_density, random_positions, CellList,
    LeesEdwards, Neighbours, Params, RowList, Rows, Scalar, System, VerletList, WORK_PER_PARTICLE,
};

/// The cell list the tests use: enough cells for N up to about 1000 at rho = 0.84.
pub type Cells = CellList<1024, 24>;

/// A Verlet list on `Vec`s.
pub type List<S> = VerletList<S, Vec<S>, Vec<u32>>;

/// A Verlet list with skin 0.3 and room for `n` particles in up to 1024
/// cells with 8 pairs per particle (plenty for any test box).
pub fn verlet_list<S: Scalar>(n: usize) -> List<S> {
    VerletList::new(
        S::from_f64(0.3),
        vec![S::zero(); List::<S>::reals_needed(n, 8.0)],
        vec![0u32; 1025 + n + 16 * n],
    )
}

/// The two-pass row list on `Vec`s.
pub type Rowed<S> = RowList<S, Vec<S>, Vec<u32>>;

/// A [`RowList`]: [`verlet_list`] and rows with room for 32 slots per
/// particle (plenty for any test box).
pub fn row_list<S: Scalar>(n: usize) -> Rowed<S> {
    let reals = Rows::<S, Vec<S>, Vec<u32>>::reals_needed(n, 8.0);
    let ints = Rows::<S, Vec<S>, Vec<u32>>::ints_needed(n, 32.0);
    RowList::new(
        verlet_list(n),
        Rows::new(vec![S::zero(); reals], vec![0u32; ints]),
    )
}

/// A system whose storage is `Vec`s.
pub type VecSystem<S> = System<S, Vec<S>>;

/// Tolerances of one scalar type, relative unless said otherwise.
#[derive(Clone, Copy, Debug)]
pub struct Tol {
    /// Agreement of two evaluations of the same physics by different routes
    /// (translated, remapped): relative to the scale of the quantity.
    pub same: f64,
    /// Finite-difference checks.
    pub fd: f64,
    /// Finite-difference step for derivatives with respect to gamma or a
    /// dilation.
    pub h: f64,
}

/// The tolerances for scalar type `S`.
pub fn tol<S: Scalar>() -> Tol {
    match S::NAME {
        "f64" => Tol {
            same: 1e-10,
            fd: 1e-5,
            h: 1e-6,
        },
        "f32" => Tol {
            same: 2e-4,
            fd: 2e-2,
            h: 3e-3,
        },
        _ => Tol {
            same: 1e-6,
            fd: 2e-3,
            h: 1e-4,
        },
    }
}

/// A system of `n` paper disks at packing fraction `rho`, uniformly random
/// positions from `seed`, at strain `gamma`.
pub fn random_system<S: Scalar>(
    n: usize,
    rho: f64,
    gamma: f64,
    seed: u64,
    params: Params<S>,
) -> VecSystem<S> {
    let (lx, ly) = box_for_density(bidisperse_disk_area(n), rho, 1.0);
    let geom = LeesEdwards::new(S::from_f64(lx), S::from_f64(ly), S::from_f64(gamma)).unwrap();
    let mut x = vec![S::zero(); n];
    let mut y = vec![S::zero(); n];
    let mut r = vec![S::zero(); n];
    random_positions(&mut Pcg64::seed_from_u64(seed), &geom, &mut x, &mut y);
    bidisperse_radii(&mut r);
    System::new(
        geom,
        params,
        x,
        y,
        r,
        vec![S::zero(); WORK_PER_PARTICLE * n],
    )
    .unwrap()
}

/// A system built from explicit `f64` coordinates.
pub fn system_from<S: Scalar>(
    lx: f64,
    ly: f64,
    gamma: f64,
    x: &[f64],
    y: &[f64],
    r: &[f64],
    params: Params<S>,
) -> VecSystem<S> {
    let geom = LeesEdwards::new(S::from_f64(lx), S::from_f64(ly), S::from_f64(gamma)).unwrap();
    let conv = |v: &[f64]| v.iter().map(|&a| S::from_f64(a)).collect::<Vec<S>>();
    let (mut xs, mut ys) = (conv(x), conv(y));
    for (a, b) in xs.iter_mut().zip(ys.iter_mut()) {
        *a = geom.wrap_x(*a);
        *b = geom.wrap_y(*b);
    }
    let n = x.len();
    System::new(
        geom,
        params,
        xs,
        ys,
        conv(r),
        vec![S::zero(); WORK_PER_PARTICLE * n],
    )
    .unwrap()
}

/// The same system with another strain and coordinates (same radii, params).
pub fn with_state<S: Scalar>(sys: &VecSystem<S>, gamma: S, x: Vec<S>, y: Vec<S>) -> VecSystem<S> {
    let g = LeesEdwards::new(sys.geometry().lx(), sys.geometry().ly(), gamma).unwrap();
    System::new(
        g,
        *sys.params(),
        x,
        y,
        sys.radius().to_vec(),
        vec![S::zero(); WORK_PER_PARTICLE * sys.len()],
    )
    .unwrap()
}

/// Particles on a square lattice of spacing `a` (jittered by up to `jitter`
/// per coordinate), `k x k` sites: with `a - 2 jitter` above 1.4 no pair
/// touches at any strain.
pub fn lattice_system<S: Scalar>(
    k: usize,
    a: f64,
    jitter: f64,
    gamma: f64,
    seed: u64,
    params: Params<S>,
) -> VecSystem<S> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut u = || shearjam_kernel::uniform01(&mut rng) * 2.0 - 1.0;
    let (mut x, mut y) = (Vec::new(), Vec::new());
    for i in 0..k {
        for j in 0..k {
            x.push((i as f64 + 0.5) * a + jitter * u());
            y.push((j as f64 + 0.5) * a + jitter * u());
        }
    }
    let n = k * k;
    let mut r = vec![0.0; n];
    bidisperse_radii(&mut r);
    let l = k as f64 * a;
    system_from(l, l, gamma, &x, &y, &r, params)
}

/// Largest coordinate difference between two systems, minimum image, and the
/// strain difference.
pub fn distance<S: Scalar>(a: &VecSystem<S>, b: &VecSystem<S>) -> f64 {
    let g = a.geometry();
    let mut d = (g.total_strain() - b.geometry().total_strain()).abs();
    for i in 0..a.len() {
        let dy =
            shearjam_kernel::periodic_difference(a.y()[i] - b.y()[i], g.ly(), S::one() / g.ly());
        let dx =
            shearjam_kernel::periodic_difference(a.x()[i] - b.x()[i], g.lx(), S::one() / g.lx());
        d = d.max(dx.to_f64().abs()).max(dy.to_f64().abs());
    }
    d
}

/// Forces at the current state, as `f64`, with the pair sums.
pub fn forces<S: Scalar, N: Neighbours<S>>(
    sys: &mut VecSystem<S>,
    nb: &mut N,
) -> (shearjam_kernel::Measurement<S>, Vec<f64>, Vec<f64>) {
    let m = sys.measure(nb).unwrap();
    let (fx, fy) = sys.buffers();
    (
        m,
        fx.iter().map(|v| v.to_f64()).collect(),
        fy.iter().map(|v| v.to_f64()).collect(),
    )
}

/// Runs a test body once per scalar type: `scalar_tests! { fn name<S>() { .. } }`
/// becomes modules `f64`, `f32` and `fix`, each with `#[test] fn name()`.
#[macro_export]
macro_rules! scalar_tests {
    ($(fn $name:ident<$s:ident>() $body:block)*) => {
        $(
            #[allow(non_snake_case)]
            fn $name<$s: shearjam_kernel::Scalar>() $body
        )*
        mod f64 {
            $( #[test] fn $name() { super::$name::<f64>() } )*
        }
        mod f32 {
            $( #[test] fn $name() { super::$name::<f32>() } )*
        }
        mod fix {
            $( #[test] fn $name() { super::$name::<shearjam_kernel::Fix>() } )*
        }
    };
}

/// Whether the tests run under CI: the environment variable `CI` is `true`
/// (or `1`), as CI services set it and `.ci/run` exports it.
pub fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v.eq_ignore_ascii_case("true") || v == "1")
}

/// For a test that cannot run here because a tool is missing: under CI
/// (`CI=true`, where `.ci/run` installs every tool a test needs) this is a
/// failure, and it panics with `reason`; elsewhere it prints
/// `SKIPPED <test>: <reason>` on stderr, visible in `cargo test`'s output
/// without `--nocapture`, and returns, and the caller returns.
///
/// ```should_panic
/// std::env::set_var("CI", "true");
/// shearjam_tests::skip_or_fail("some_test", "no frobnicator installed");
/// ```
#[track_caller]
pub fn skip_or_fail(test: &str, reason: &str) {
    if in_ci() {
        panic!("{test} cannot run, and under CI=true a test may not skip: {reason}");
    }
    // Straight to the process's stderr: the test harness captures what
    // `eprintln!` prints and shows it only for failing tests.
    use std::io::Write as _;
    let _ = writeln!(std::io::stderr(), "SKIPPED {test}: {reason}");
}

/// The fuzz target's checks (the file lives in `fuzz/` and is compiled there
/// too), so the test suite runs them on generated inputs.
#[path = "../../fuzz/src/kernel_check.rs"]
pub mod fuzz;

/// The host fuzz targets' bodies (config, checkpoint, xyz, gsd), compiled
/// here too so that tests/fuzz_corpus.rs replays their regressions on stable.
#[path = "../../fuzz/src/host_check.rs"]
pub mod host_fuzz;

/// A run folder's file as the resume tests compare it: the bytes, except
/// that `progress.json` loses its `wall_seconds` line (wall-clock time over
/// the sessions, like `run.log`; the rest of it, strain done and the running
/// inv_eta, must agree byte for byte), and `summary.json` its `threads` line
/// (the session's thread count, which gives the same bits).
pub fn comparable(name: &str, bytes: Vec<u8>) -> Vec<u8> {
    let drop = match name {
        "progress.json" => "\"wall_seconds\"",
        "summary.json" => "\"threads\"",
        _ => return bytes,
    };
    String::from_utf8_lossy(&bytes)
        .lines()
        .filter(|l| !l.trim_start().starts_with(drop))
        .map(|l| format!("{l}\n"))
        .collect::<String>()
        .into_bytes()
}

/// The `--set` values of the kill and disk tests' state point: `LONG` of
/// tests/run_cli.rs (N = 256, a checkpoint every second) with a
/// `timeseries.csv` row every 10 steps, so that output reaches the disk
/// often, and the given strain target.
pub fn fast_output_sets(strain: f64) -> Vec<String> {
    [
        "n=256",
        "rho=0.82",
        "sigma=2e-3",
        "transient=0.5",
        "seed=4",
        "checkpoint_every=1",
        "sample_every=10",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([format!("strain={strain}")])
    .collect()
}

/// `args` followed by `--set S` for each of `sets`.
pub fn with_sets<'a>(args: &[&'a str], sets: &'a [String]) -> Vec<&'a str> {
    let mut v = args.to_vec();
    for s in sets {
        v.extend(["--set", s.as_str()]);
    }
    v
}

/// Copies the folder `from` to `to` (created), file by file and folder by
/// folder: new files with new inodes and times, as a copy or a clone on
/// another machine makes them.
pub fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), &target).unwrap();
        }
    }
}

/// The `shearjam` command line built for the tests
/// (`CARGO_BIN_EXE_shearjam-test-cli`), as a [`std::process::Command`] with
/// stdin closed and the Slurm array variables removed: a test run inside a
/// Slurm array job must not select sweep points by accident (a test that
/// wants them sets them on the command). A macro, because the binary's path
/// is known only to the test targets, where it expands.
#[macro_export]
macro_rules! cli {
    () => {
        $crate::command_at(env!("CARGO_BIN_EXE_shearjam-test-cli"))
    };
}

/// A start file with no possible contact under shear: 64 disks (bidisperse,
/// alternating) in 8 rows 1.6 apart in y (so that rows slide past each
/// other) and 1.6 apart along each row, written as `dir/rows.xyz`; its path
/// and the box area (for the dilute limit `inv_eta = D_gamma A`).
pub fn dilute_rows(dir: &std::path::Path) -> (std::path::PathBuf, f64) {
    let (k, a) = (8usize, 1.6f64);
    let l = k as f64 * a;
    let (mut x, mut y, mut radius) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..k {
        for j in 0..k {
            x.push((i as f64 + 0.5) * a);
            y.push((j as f64 + 0.5) * a);
            radius.push(if (i + j) % 2 == 0 { 0.5 } else { 0.7 });
        }
    }
    let snap = shearjam::io::gsd::Snapshot {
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
    let path = dir.join("rows.xyz");
    shearjam::io::xyz::save_xyz(&path, &snap).unwrap();
    (path, l * l)
}

/// [`cli!`]'s command for the binary at `bin`.
pub fn command_at(bin: &str) -> std::process::Command {
    let mut c = std::process::Command::new(bin);
    c.env_remove("SLURM_ARRAY_TASK_ID")
        .env_remove("SLURM_ARRAY_TASK_COUNT")
        .stdin(std::process::Stdio::null());
    c
}

/// Writes the sweep file `text` to `tmp/NAME.toml`, plans it into
/// `tmp/NAME` with `command` (the test's [`cli!`], with whatever it set:
/// a working folder, an environment) and returns that folder; a failed plan
/// fails the test with its message.
pub fn plan_sweep(
    mut command: std::process::Command,
    tmp: &std::path::Path,
    name: &str,
    text: &str,
) -> std::path::PathBuf {
    let file = tmp.join(format!("{name}.toml"));
    std::fs::write(&file, text).unwrap();
    let dir = tmp.join(name);
    let o = command
        .args(["sweep", "plan"])
        .arg(&file)
        .arg("--out")
        .arg(&dir)
        .output()
        .expect("the binary runs");
    assert!(o.status.success(), "sweep plan {name}: {}", stderr(&o));
    dir
}

/// A run folder's `summary.json`, parsed.
pub fn summary(dir: &std::path::Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    serde_json::from_str(&text).expect("summary.json is JSON")
}

/// The number `key` of a summary; a missing or non-numeric key fails the test.
pub fn num(v: &serde_json::Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("summary has no number {key}: {v}"))
}

/// A finished command's standard error as text.
pub fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Exit code 2 with one line on stderr that contains every one of `words`,
/// and no panic: how the command line refuses bad input.
pub fn assert_refused(o: &std::process::Output, what: &str, words: &[&str]) {
    let err = stderr(o);
    assert!(!err.contains("panicked"), "{what}: panicked: {err}");
    assert_eq!(
        o.status.code(),
        Some(2),
        "{what}: exit {:?}: {err}",
        o.status
    );
    assert_eq!(err.trim().lines().count(), 1, "{what}: not one line: {err}");
    for w in words {
        assert!(err.contains(w), "{what}: expected {w:?} in {err:?}");
    }
}

/// The point folders of the sweep plan in `dir`, in order.
pub fn point_dirs(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut v: Vec<std::path::PathBuf> = std::fs::read_dir(dir.join("points"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    v.sort();
    v
}
