//! `shearjam jam` end to end on a few small packings: phi_J in a sane
//! window, isostatic backbones, every file written and readable (the
//! packings keep their 1e-8 overlaps: re-measured from the extended XYZ
//! file their energy is still in the window), and bad input refused with a
//! one-line message.

use serde_json::Value;
use shearjam::io::gsd::GsdReader;
use shearjam::io::xyz;
use shearjam_kernel::{BruteForce, LeesEdwards, Params, System, WORK_PER_PARTICLE};
use shearjam_tests::{assert_refused, cli};
use std::process::Output;

fn jam(args: &[&str]) -> Output {
    cli!()
        .arg("jam")
        .args(args)
        .output()
        .expect("the binary runs")
}

#[test]
fn jams_small_packings_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("jam");
    let o = jam(&[
        "--out",
        out.to_str().unwrap(),
        "--n",
        "32",
        "--seeds",
        "3",
        "--jobs",
        "1",
        "--above",
        "1e-3,1e-2",
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("phi_J mean"), "{stdout}");
    for f in [
        "jam.csv",
        "above.csv",
        "summary.json",
        "packings_n32.gsd",
        "packings_n32.xyz",
    ] {
        assert!(out.join(f).is_file(), "{f} written");
    }

    // The table: every packing found, phi_J sane, the backbone isostatic
    // (at least 2 N' - 1 contacts in a periodic box).
    let table = std::fs::read_to_string(out.join("jam.csv")).unwrap();
    let mut lines = table.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    assert_eq!(rows.len(), 3);
    for r in &rows {
        let f = |name: &str| r[col(name)].parse::<f64>().unwrap();
        assert_eq!(r[col("found")], "true");
        let phi = f("phi_j");
        assert!((0.76..0.88).contains(&phi), "phi_J = {phi}");
        let u = f("energy_per_particle");
        assert!(u > 1e-16 && u < 2e-16, "U/N = {u:e}");
        let backbone = 32.0 - f("rattlers");
        assert!(f("backbone_contacts") >= 2.0 * backbone - 1.0, "{r:?}");
        assert!(f("pressure") > 0.0 && f("pressure") < 1e-6);
    }

    // The summary: the distribution and the fits.
    let s: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let size = &s["sizes"][0];
    assert_eq!(size["n"], 32);
    assert_eq!(size["found"], 3);
    let mean = size["phi_j"]["mean"].as_f64().unwrap();
    assert!((0.76..0.88).contains(&mean));
    assert!(size["phi_j"]["stderr"].as_f64().unwrap() > 0.0);
    let p_exp = size["pressure_fit"]["exponent"].as_f64().unwrap();
    assert!((0.8..1.2).contains(&p_exp), "p ~ dphi^{p_exp}");
    assert_eq!(s["protocol"]["u_low"].as_f64(), Some(1e-16));
    let above = std::fs::read_to_string(out.join("above.csv")).unwrap();
    assert_eq!(above.lines().count(), 1 + 3 * 2);

    // The packings, in both formats: the same frames, and the energy
    // re-measured from the file is still in the window.
    let frames = xyz::read_xyz_frames(out.join("packings_n32.xyz")).unwrap();
    assert_eq!(frames.len(), 3);
    let mut gsd = GsdReader::open(out.join("packings_n32.gsd")).unwrap();
    assert_eq!(gsd.frames(), 3);
    for (k, f) in frames.iter().enumerate() {
        let g = gsd.read_snapshot(k as u64).unwrap();
        // Periodic distance: a coordinate may be wrapped to the other end.
        let apart = |a: &[f64], b: &[f64], l: f64| {
            a.iter()
                .zip(b)
                .map(|(u, v)| (u - v).abs().min(l - (u - v).abs()))
                .fold(0.0, f64::max)
        };
        assert_eq!(g.x.len(), f.x.len());
        // The GSD box is f32 (the HOOMD schema), so its reduced coordinates
        // carry that rounding (about 1e-7); the exact box is in its log.
        let tol = 1e-6;
        let (dx, dy) = (apart(&g.x, &f.x, f.lx), apart(&g.y, &f.y, f.ly));
        assert!(
            dx < tol && dy < tol,
            "frame {k}: GSD and XYZ differ by {dx:e}, {dy:e}"
        );
        let log = |name: &str| g.log.iter().find(|(k, _)| k == name).map(|e| e.1);
        assert_eq!((log("box_lx"), log("box_ly")), (Some(f.lx), Some(f.ly)));
        let geom = LeesEdwards::new(f.lx, f.ly, 0.0).unwrap();
        let work = vec![0.0; WORK_PER_PARTICLE * f.x.len()];
        let mut sys = System::new(
            geom,
            Params::rate(0.0),
            f.x.clone(),
            f.y.clone(),
            f.radius.clone(),
            work,
        )
        .unwrap();
        let u = sys.measure(&mut BruteForce).unwrap().energy / 32.0;
        assert!(
            u > 1e-16 && u < 2e-16,
            "frame {k}: U/N = {u:e} from the file"
        );
    }

    // The folder now holds files: a second run into it is refused.
    let again = jam(&["--out", out.to_str().unwrap(), "--n", "32", "--seeds", "1"]);
    assert_refused(&again, "non-empty --out", &["--out", "new or empty"]);
}

#[test]
fn bad_input_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("never");
    let o = out.to_str().unwrap();
    for (args, words) in [
        (vec!["--n", "8"], vec!["--n 8", "16", "65536"]),
        (vec!["--seeds", "0"], vec!["--seeds 0", "1 to 100000"]),
        (
            vec!["--phi-start", "1.5"],
            vec!["--phi-start 1.5", "accepted"],
        ),
        (vec!["--u-high", "1e-17"], vec!["--u-high", "--u-low"]),
        (vec!["--dphi", "0"], vec!["--dphi 0", "accepted"]),
        (vec!["--fmax", "1"], vec!["--fmax 1", "accepted"]),
        (vec!["--above", "0.5"], vec!["--above 0.5", "accepted"]),
        (vec!["--jobs", "0"], vec!["--jobs 0", "accepted"]),
    ] {
        let mut a = vec!["--out", o];
        a.extend(args.iter());
        let r = jam(&a);
        assert_refused(&r, &format!("{args:?}"), &words);
        assert!(!out.exists(), "{args:?}: bad input writes nothing");
    }
}
