//! The fast path's promises: the step compiled for AVX-512, AVX2 and the
//! baseline gives the same bits; the host's list grows instead of failing;
//! the caller-owned list storage refuses what it cannot hold with an error;
//! the spatial sort only renumbers; `shearjam bench` measures and compares
//! (with a stand-in for LAMMPS, so CI needs no LAMMPS install).

use shearjam::bench::sheared_state;
use shearjam::dispatch::{self, Isa};
use shearjam::neighbours::{spatial_sort, HostList};
use shearjam_kernel::{
    BruteForce, CapacityError, Integrator, LeesEdwards, Neighbours, Params, Scalar, VerletList,
};
use shearjam_tests::cli;
use shearjam_tests::{random_system, VecSystem};
use std::process::Output;

fn bits<S: Scalar>(sys: &VecSystem<S>) -> Vec<u64> {
    sys.x()
        .iter()
        .chain(sys.y())
        .map(|v| v.to_f64().to_bits())
        .chain([sys.geometry().gamma().to_f64().to_bits()])
        .collect()
}

/// The same steps at every instruction-set level the CPU has give the same
/// bits: the lane sums fix the order, and nothing is fused.
fn same_bits_at_every_isa<S: Scalar>() {
    let (base, list) = sheared_state::<S>(512, 1e-4, 0.1, 200, 7).unwrap();
    let params = Params::stress(S::from_f64(2e-3));
    let mut runs = Vec::new();
    for isa in [Isa::Baseline, Isa::Avx2, Isa::Avx512] {
        let (mut sys, mut list) = (base.clone(), list.clone());
        sys.set_params(params).unwrap();
        let mut reports = Vec::new();
        for _ in 0..300 {
            let r = dispatch::step_at(
                isa,
                &mut sys,
                &mut list,
                S::from_f64(0.05),
                Integrator::Heun,
            )
            .unwrap();
            reports.push((
                r.energy.to_f64().to_bits(),
                r.p_xy.to_f64().to_bits(),
                r.contacts,
            ));
        }
        runs.push((isa, bits(&sys), reports, list.inner().builds()));
    }
    for r in &runs[1..] {
        assert_eq!(
            r.1,
            runs[0].1,
            "{:?} and baseline parted ({})",
            r.0,
            S::NAME
        );
        assert_eq!(r.2, runs[0].2, "{:?} reports differ from baseline", r.0);
        assert_eq!(r.3, runs[0].3);
    }
    eprintln!(
        "{}: compared the baseline with {:?} (what this CPU has)",
        S::NAME,
        dispatch::detected()
    );
}

#[test]
fn same_bits_at_every_isa_f64() {
    same_bits_at_every_isa::<f64>();
}

#[test]
fn same_bits_at_every_isa_f32() {
    same_bits_at_every_isa::<f32>();
}

/// A dense random start needs more pairs than the list first makes room
/// for: the host's list grows and then holds exactly the brute-force pairs.
#[test]
fn host_list_grows_to_a_dense_random_start() {
    let sys = random_system::<f64>(400, 1.2, 0.3, 11, Params::stress(1e-3));
    let g = *sys.geometry();
    let (lx, ly) = (g.lx(), g.ly());
    let mut list = HostList::<f64>::new(400, lx, ly, sys.cutoff());
    let before = list.storage_bytes();
    list.rebuild(&g, sys.x(), sys.y(), sys.radius(), sys.cutoff())
        .unwrap();
    assert!(
        list.inner().pairs() as f64 / 400.0 > 3.0,
        "the start was meant to need more than the 3 pairs per particle allotted"
    );
    assert!(list.storage_bytes() > before, "the storage did not grow");
    // Built with the radii, the list holds each pair within its own contact
    // distance plus the skin.
    let (reach, skin, r) = (
        sys.cutoff() + list.inner().skin(),
        list.inner().skin(),
        sys.radius(),
    );
    let mut brute = 0;
    BruteForce.for_each_pair(&g, g.gamma(), sys.x(), sys.y(), reach, |i, j, _, _, r2| {
        let own = r[i] + r[j] + skin;
        if r2 < own * own {
            brute += 1
        }
    });
    assert_eq!(list.inner().pairs(), brute);
    let (pi, pj) = list.inner().pair_indices();
    assert!(pi.iter().zip(pj).all(|(i, j)| i < j));
    assert!(
        pi.iter()
            .zip(pj)
            .zip(pi.iter().zip(pj).skip(1))
            .all(|(a, b)| a < b),
        "pairs are not sorted by (i, j)"
    );
}

/// Caller-owned storage that is too small gives an error naming the
/// capacity, never a panic, and the list works once the storage suffices.
#[test]
fn list_storage_that_is_too_small_is_an_error() {
    let sys = random_system::<f64>(200, 0.84, 0.1, 3, Params::stress(1e-3));
    let g = *sys.geometry();
    let (x, y, r, rc) = (sys.x(), sys.y(), sys.radius(), sys.cutoff());
    type L = VerletList<f64, Vec<f64>, Vec<u32>>;
    let ints = L::ints_needed(200, g.lx(), g.ly(), rc, 0.3, 8.0);
    let reals = L::reals_needed(200, 8.0);

    let mut few_reals = L::new(0.3, vec![0.0; 100], vec![0; ints]);
    assert!(matches!(
        few_reals.rebuild(&g, x, y, r, rc),
        Err(CapacityError::TooManyParticles {
            n: 200,
            capacity: 50
        })
    ));
    let mut few_cells = L::new(0.3, vec![0.0; reals], vec![0; 210]);
    assert!(matches!(
        few_cells.rebuild(&g, x, y, r, rc),
        Err(CapacityError::TooManyCells { .. })
    ));
    let cells_only = L::ints_needed(200, g.lx(), g.ly(), rc, 0.3, 0.0);
    let mut few_pairs = L::new(0.3, vec![0.0; reals], vec![0; cells_only + 20]);
    assert!(matches!(
        few_pairs.rebuild(&g, x, y, r, rc),
        Err(CapacityError::TooManyPairs { capacity: 10 })
    ));
    // Room for pair indices but not for their contact distances.
    let mut few_dists = L::new(0.3, vec![0.0; 400 + 10], vec![0; ints]);
    assert!(matches!(
        few_dists.rebuild(&g, x, y, r, rc),
        Err(CapacityError::TooManyPairs { capacity: 10 })
    ));
    // Enough storage: each pair kept within its own contact distance plus
    // the skin, fewer than within the largest cut-off plus the skin.
    let mut enough = L::new(0.3, vec![0.0; reals], vec![0; ints]);
    enough.rebuild(&g, x, y, r, rc).unwrap();
    let mut within_cutoff = 0;
    BruteForce.for_each_pair(&g, g.gamma(), x, y, rc + 0.3, |_, _, _, _, _| {
        within_cutoff += 1
    });
    let mut within_own = 0;
    BruteForce.for_each_pair(&g, g.gamma(), x, y, rc + 0.3, |i, j, _, _, r2| {
        let own = r[i] + r[j] + 0.3;
        within_own += usize::from(r2 < own * own)
    });
    assert_eq!(enough.pairs(), within_own);
    assert!(enough.pairs() < within_cutoff);
}

/// The spatial sort renumbers particles (the same set of (x, y, r)) into
/// cell order: consecutive particles are close.
#[test]
fn spatial_sort_only_renumbers() {
    let sys = random_system::<f64>(2000, 0.84, 0.0, 5, Params::stress(1e-3));
    let g: LeesEdwards<f64> = *sys.geometry();
    let (mut x, mut y, mut r) = (sys.x().to_vec(), sys.y().to_vec(), sys.radius().to_vec());
    spatial_sort(g.lx(), g.ly(), &mut x, &mut y, &mut r);
    let key = |x: &[f64], y: &[f64], r: &[f64]| {
        let mut v: Vec<(u64, u64, u64)> = (0..x.len())
            .map(|i| (x[i].to_bits(), y[i].to_bits(), r[i].to_bits()))
            .collect();
        v.sort();
        v
    };
    assert_eq!(key(&x, &y, &r), key(sys.x(), sys.y(), sys.radius()));
    let mean_gap = |x: &[f64], y: &[f64]| {
        (1..x.len())
            .map(|i| {
                let (dx, dy) = g.separation(x[i], y[i], x[i - 1], y[i - 1]);
                (dx * dx + dy * dy).sqrt()
            })
            .sum::<f64>()
            / (x.len() - 1) as f64
    };
    let (before, after) = (mean_gap(sys.x(), sys.y()), mean_gap(&x, &y));
    assert!(
        after < 0.2 * before && after < 2.5,
        "mean distance between consecutive particles {before} -> {after}"
    );
}

fn run(args: &[&str], path_prefix: Option<&std::path::Path>) -> Output {
    let mut c = cli!();
    c.args(args);
    if let Some(dir) = path_prefix {
        let path = std::env::var("PATH").unwrap_or_default();
        c.env("PATH", format!("{}:{path}", dir.display()));
    }
    c.output().expect("the binary runs")
}

/// `shearjam bench` times the step and, with --lammps, runs `lmp` on the
/// same work and divides. A stand-in `lmp` that checks its arguments and
/// writes LAMMPS's log line keeps the test free of a LAMMPS install.
#[test]
#[cfg(unix)]
fn bench_measures_and_compares_with_lammps() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let fake = dir.path().join("lmp");
    std::fs::write(
        &fake,
        r#"#!/bin/sh
# Checks that the input, the table and the variables arrived, then logs
# 2 s for the requested steps.
[ -f in.shear ] && grep -q "^SL" disks.table || exit 7
n=""; steps=""
while [ $# -gt 0 ]; do
  if [ "$1" = "-var" ]; then
    case "$2" in N) n=$3;; nrun) steps=$3;; esac
    shift 3
  else shift; fi
done
echo "Loop time of 2.0 on 1 procs for $steps steps with $n atoms" > log.lammps
"#,
    )
    .unwrap();
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let csv = dir.path().join("bench.csv");
    let plot = dir.path().join("fig");
    let o = run(
        &[
            "bench",
            "--n",
            "64",
            "--scalar",
            "f64,f32",
            "--layout",
            "auto,rows",
            "--threads",
            "1,2",
            "--seconds",
            "0.05",
            "--repeat",
            "1",
            "--lammps",
            "--csv",
            csv.to_str().unwrap(),
            "--plot",
            plot.to_str().unwrap(),
        ],
        Some(dir.path()),
    );
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).expect(name);
    let rows: Vec<Vec<&str>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    // Per scalar: auto (the half list at N = 64), rows on 1 and 2 threads.
    assert_eq!(rows.len(), 6, "{text}");
    let codes: Vec<(&str, &str, &str)> = rows
        .iter()
        .map(|r| (r[col("scalar")], r[col("layout")], r[col("threads")]))
        .collect();
    for code in [
        ("f64", "half", "1"),
        ("f64", "rows", "1"),
        ("f64", "rows", "2"),
        ("f32", "half", "1"),
    ] {
        assert!(codes.contains(&code), "{code:?} missing: {codes:?}");
    }
    for r in &rows {
        let eff: f64 = r[col("pair_efficiency")].parse().unwrap();
        if r[col("layout")] == "half" {
            assert_eq!(eff, 1.0);
        } else {
            assert!(eff > 0.3 && eff < 1.0, "pair efficiency {eff}");
        }
    }
    assert!(out.contains("f64 rows x2") && out.contains("eff"), "{out}");
    // LAMMPS is run once per repeat for a third of the longest of our runs.
    let ours_steps = rows
        .iter()
        .map(|r| r[col("steps")].parse::<f64>().unwrap())
        .fold(0.0, f64::max);
    for row in &rows {
        let ours: f64 = row[col("shearjam_particle_steps_per_s")].parse().unwrap();
        let lammps: f64 = row[col("lammps_particle_steps_per_s")].parse().unwrap();
        let ratio: f64 = row[col("ratio")].parse().unwrap();
        assert!(ours > 1e4, "{ours} particle-steps/s");
        // The stand-in took 2 s for steps/3 steps of 64 particles.
        let expect = 64.0 * (ours_steps / 3.0).floor().max(100.0) / 2.0;
        assert!((lammps / expect - 1.0).abs() < 0.02, "{lammps} vs {expect}");
        assert!((ratio - ours / lammps).abs() < 1e-6 * ratio);
        let bytes: f64 = row[col("bytes_per_particle")].parse().unwrap();
        assert!(bytes > 50.0 && bytes < 400.0, "{bytes} bytes per particle");
    }
    assert!(plot.join("throughput.png").is_file() && plot.join("throughput.svg").is_file());

    // Bad input: one line, exit 2, nothing measured.
    let o = run(&["bench", "--n", "5"], None);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--n 5") && err.contains("16"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    for (flag, bad, accepted) in [
        ("--layout", "fast", "auto, rows or half"),
        ("--threads", "0", "1 to 256"),
    ] {
        let o = run(&["bench", "--n", "64", flag, bad], None);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(
            err.contains(&format!("{flag} {bad}")) && err.contains(accepted),
            "{err}"
        );
        assert_eq!(err.trim().lines().count(), 1, "{err}");
    }
    // A LAMMPS that is not there: a clear failure, not a panic.
    let o = run(
        &[
            "bench",
            "--n",
            "64",
            "--seconds",
            "0.02",
            "--repeat",
            "1",
            "--lammps",
            "--lmp",
            "/nonexistent/lmp",
        ],
        None,
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("cannot run LAMMPS"));
}
