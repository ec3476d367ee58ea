//! `shearjam aqs` end to end on small packings: no stress below jamming, a
//! linear first loading branch and drops above it, the stress the kernel's
//! `p_xy` of the written packing (the function `run` reports), energies that
//! minimisation never raises, a stopped or shortened shear resumed to the
//! same bytes, and bad input refused with one line and nothing written.

use serde_json::Value;
use shearjam::io::xyz;
use shearjam_kernel::{BruteForce, LeesEdwards, Params, System, WORK_PER_PARTICLE};
use shearjam_tests::{assert_refused, cli, summary};
use std::path::Path;
use std::process::Output;

fn aqs(args: &[&str]) -> Output {
    cli!()
        .arg("aqs")
        .args(args)
        .output()
        .expect("the binary runs")
}

fn ok(o: &Output) {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// `aqs.csv` as (header, rows of numbers; the `fire_stop` column as NaN).
fn table(dir: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(dir.join("aqs.csv")).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|l| {
            l.split(',')
                .map(|c| c.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    (header, rows)
}

fn shear(dir: &Path, phi: &str, strain: &str, extra: &[&str]) -> Output {
    let mut a = vec![
        "--out",
        dir.to_str().unwrap(),
        "--n",
        "64",
        "--phi",
        phi,
        "--dgamma",
        "1e-3",
        "--strain",
        strain,
        "--transient",
        "0.05",
        "--quiet",
    ];
    a.extend(extra);
    aqs(&a)
}

#[test]
fn below_jamming_the_stress_stays_zero() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("below");
    ok(&shear(&dir, "0.80", "0.1", &[]));
    let (h, rows) = table(&dir);
    let col = |name: &str| h.iter().position(|c| c == name).unwrap();
    assert_eq!(rows.len(), 101);
    for r in &rows {
        // An unjammed packing relaxes to no overlap: its stress is at most
        // the force tolerance's scale.
        assert!(r[col("p_xy")].abs() < 1e-12, "{r:?}");
        assert!(r[col("pressure")].abs() < 1e-12, "{r:?}");
    }
    let s = summary(&dir);
    assert!(s["yield_stress"]["mean"].as_f64().unwrap().abs() < 1e-12);
    assert_eq!(s["unconverged"], 0);
}

#[test]
fn above_jamming_it_loads_linearly_then_drops() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("above");
    ok(&shear(&dir, "0.86", "0.2", &[]));
    let (h, rows) = table(&dir);
    let col = |name: &str| h.iter().position(|c| c == name).unwrap();
    assert_eq!(rows.len(), 201);
    let s = summary(&dir);
    // The first loading branch: a positive modulus fitted on several
    // states, with a small relative error.
    let g = &s["shear_modulus"];
    let (modulus, err) = (g["g"].as_f64().unwrap(), g["g_err"].as_f64().unwrap());
    assert!(g["points"].as_u64().unwrap() >= 4, "{g}");
    assert!(modulus > 1e-3 && err < 0.2 * modulus, "{g}");
    // Then drops, and a positive yield stress with an error bar.
    assert!(s["drops"]["steady_stress_drops"].as_u64().unwrap() >= 5);
    let y = s["yield_stress"]["mean"].as_f64().unwrap();
    assert!(y > 1e-5 && y < 1e-2, "yield stress {y}");
    assert!(s["yield_stress"]["error"].as_f64().unwrap() > 0.0);
    let drops = std::fs::read_to_string(dir.join("drops.csv")).unwrap();
    assert!(drops.lines().count() > 5);
    for r in &rows {
        // Minimisation never raises the energy past its tolerance.
        let (u, u0) = (r[col("energy_per_particle")], r[col("energy_affine")]);
        assert!(u <= u0 * (1.0 + 1e-12), "{r:?}");
        assert!(r[col("max_force")] <= 1e-13, "{r:?}");
    }
    // The strain of step k is k dgamma.
    for r in &rows {
        assert!((r[col("strain")] - r[col("step")] * 1e-3).abs() < 1e-12);
    }

    // The final packing, re-measured by the kernel's own p_xy (the function
    // whose value `run` reports): the last row's stress and energy.
    let f = xyz::read_xyz(dir.join("final.xyz")).unwrap();
    let geom = LeesEdwards::new(f.lx, f.ly, f.gamma).unwrap();
    let mut sys = System::new(
        geom,
        Params::rate(0.0),
        f.x.clone(),
        f.y.clone(),
        f.radius.clone(),
        vec![0.0; WORK_PER_PARTICLE * f.x.len()],
    )
    .unwrap();
    let m = sys.measure(&mut BruteForce).unwrap();
    let last = rows.last().unwrap();
    let p_xy = m.p_xy(sys.geometry());
    assert!(
        (p_xy - last[col("p_xy")]).abs() <= 1e-9 * last[col("p_xy")].abs().max(1e-6),
        "{p_xy} vs {}",
        last[col("p_xy")]
    );
    let u = m.energy / 64.0;
    assert!((u - last[col("energy_per_particle")]).abs() <= 1e-9 * u);
    assert!(dir.join("final.gsd").is_file());

    // A second shear into the folder is refused, naming the resume.
    let again = shear(&dir, "0.86", "0.2", &[]);
    assert_refused(&again, "a folder with a shear", &["--out", "--resume"]);
}

/// Files a resumed shear must write byte for byte as one never stopped.
const SAME: [&str; 4] = ["aqs.csv", "drops.csv", "final.xyz", "final.gsd"];

fn same_outputs(a: &Path, b: &Path) {
    for f in SAME {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{f} differs"
        );
    }
    let (mut sa, mut sb) = (summary(a), summary(b));
    sa["wall_s"] = Value::Null;
    sb["wall_s"] = Value::Null;
    assert_eq!(sa, sb, "summary.json differs");
}

#[test]
fn a_shortened_shear_extended_gives_the_same_bytes() {
    let tmp = tempfile::tempdir().unwrap();
    let (whole, part) = (tmp.path().join("whole"), tmp.path().join("part"));
    ok(&shear(
        &whole,
        "0.86",
        "0.12",
        &["--checkpoint-every", "25"],
    ));
    ok(&shear(&part, "0.86", "0.07", &["--checkpoint-every", "25"]));
    assert_eq!(table(&part).1.len(), 71);
    let o = aqs(&[
        "--resume",
        part.to_str().unwrap(),
        "--strain",
        "0.12",
        "--quiet",
    ]);
    ok(&o);
    same_outputs(&whole, &part);
    // A finished shear resumed as it is rewrites the same outputs.
    ok(&aqs(&["--resume", part.to_str().unwrap(), "--quiet"]));
    same_outputs(&whole, &part);
    // It cannot be cut back.
    let o = aqs(&["--resume", part.to_str().unwrap(), "--strain", "0.05"]);
    assert_refused(&o, "a shorter strain", &["--strain 0.05", "reached"]);
}

#[test]
fn a_stopped_shear_resumes_to_the_same_bytes() {
    let tmp = tempfile::tempdir().unwrap();
    let (whole, cut) = (tmp.path().join("whole"), tmp.path().join("cut"));
    let args = ["--checkpoint-every", "10"];
    ok(&shear(&whole, "0.86", "0.3", &args));
    // SIGINT once the first checkpoint is there: the shear checkpoints where
    // it is, exits 3, and the resume finishes it.
    let child = cli!()
        .arg("aqs")
        .args([
            "--out",
            cut.to_str().unwrap(),
            "--n",
            "64",
            "--phi",
            "0.86",
            "--dgamma",
            "1e-3",
            "--strain",
            "0.3",
            "--transient",
            "0.05",
            "--quiet",
        ])
        .args(args)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    while !cut.join("checkpoint").exists() && start.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    // SAFETY: a signal to the child this test started.
    unsafe {
        libc::kill(child.id() as i32, libc::SIGINT);
    }
    let o = child.wait_with_output().unwrap();
    let rows = table(&cut).1.len();
    match o.status.code() {
        // Stopped before the end (the usual case).
        Some(3) => assert!(rows < 301, "{rows} rows"),
        // Finished before the signal arrived (a very fast machine).
        Some(0) => assert_eq!(rows, 301),
        c => panic!("exit {c:?}: {}", String::from_utf8_lossy(&o.stderr)),
    }
    ok(&aqs(&["--resume", cut.to_str().unwrap(), "--quiet"]));
    same_outputs(&whole, &cut);
}

#[test]
fn bad_input_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("never");
    let o = out.to_str().unwrap();
    for (args, words) in [
        (vec!["--n", "8"], vec!["--n 8", "16", "65536"]),
        (vec!["--phi", "1.5"], vec!["--phi 1.5", "accepted"]),
        (vec!["--dgamma", "0"], vec!["--dgamma 0", "accepted"]),
        (vec!["--strain", "-1"], vec!["--strain -1", "accepted"]),
        (
            vec!["--strain", "0.1", "--transient", "0.2"],
            vec!["--transient 0.2", "below --strain"],
        ),
        (vec!["--fmax", "1"], vec!["--fmax 1", "accepted"]),
        (vec!["--max-steps", "0"], vec!["--max-steps 0", "accepted"]),
        (
            vec!["--checkpoint-every", "0"],
            vec!["--checkpoint-every 0", "accepted"],
        ),
        (vec!["--phi", "nan"], vec!["--phi NaN", "accepted"]),
    ] {
        let mut a = vec!["--out", o];
        a.extend(args.iter());
        assert_refused(&aqs(&a), &format!("{args:?}"), &words);
        assert!(!out.exists(), "{args:?}: bad input writes nothing");
    }
    let missing = tmp.path().join("missing");
    assert_refused(
        &aqs(&["--resume", missing.to_str().unwrap()]),
        "resume of no folder",
        &["--resume", "no such folder"],
    );
    std::fs::create_dir(&out).unwrap();
    assert_refused(
        &aqs(&["--resume", o]),
        "resume of an empty folder",
        &["--resume", "no checkpoint"],
    );
    assert_refused(
        &aqs(&["--resume", o, "--n", "64"]),
        "resume with --n",
        &["--n"],
    );
}
