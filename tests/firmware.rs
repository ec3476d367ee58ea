//! The firmware's numbers (printed under QEMU by `firmware/run.sh`) against
//! the host's f64 run of the same initial configuration, within a tolerance
//! per scalar type derived from its resolution and the run's own
//! sensitivity.
//!
//! ## The reference
//!
//! For each scalar type S the firmware rounds its inputs to S: the box, the
//! radii, sigma, dt and the f64 start drawn from the seed. Those rounded
//! values are exactly representable in f64, and the reference is the f64 run
//! from them, so the two runs differ only by the rounding of S's arithmetic
//! during the run.
//!
//! ## The tolerance
//!
//! Every step rounds each coordinate and the strain: its two stages each
//! add a velocity to a coordinate (half a unit in the last place each, plus
//! the velocity's own error of a few epsilon times a displacement far below
//! the coordinate), and the wrap rounds once more; we count `c = 4` units of
//! the coordinate's resolution `q` per step: `q = eps_f32 L` for f32 (a unit
//! in the last place of values up to the side L), `q = 2^-32` for the
//! fixed-point type. An error injected at one step reaches the observables
//! at step K multiplied by the flow's sensitivity, which the test measures:
//! four f64 runs from starts perturbed by `delta0 = 1e-9` in every
//! coordinate and the strain (random signs) give
//! `A_O = max_{j <= K} |O_perturbed(j) - O(j)| / delta0` for each observable
//! O (the Lyapunov growth, or decay, of this run). Errors of successive
//! steps add at worst coherently, so after K steps
//!
//! `tol_O = c (K + 1) q A_O + direct_O`
//!
//! (`K + 1`: the start's rounding too), where `direct_O` is the rounding of
//! evaluating O itself from the final state: a sum over the contacts of
//! terms bounded by the energy (U) or by the virial (`dU/dgamma`), each
//! rounded by `eps |term|` (floats) or `2^-32` (fixed point), with a factor
//! of 4 for the products in a term. Nothing in it is fitted to the
//! firmware's output.
//!
//! Without `SHEARJAM_FIRMWARE_OUTPUT` (the folder `firmware/run.sh` writes)
//! the test skips, or fails under CI, which sets it.

// `!(dev <= tol)` on purpose: NaN must fail it.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use rand_core::SeedableRng;
use shearjam_kernel::{
    bidisperse_disk_area, bidisperse_radii, box_for_density, random_positions, CellList, Fix,
    LeesEdwards, Params, Scalar, System, WORK_PER_PARTICLE,
};
use shearjam_tests::skip_or_fail;
use std::collections::HashMap;
use std::path::PathBuf;

/// `key=value` fields of a line.
fn fields(line: &str) -> HashMap<&str, &str> {
    line.split_whitespace()
        .filter_map(|w| w.split_once('='))
        .collect()
}

#[derive(Clone, Copy, Debug)]
struct Setup {
    n: usize,
    rho: f64,
    sigma: f64,
    dt: f64,
    steps: usize,
    seed: u64,
}

fn setup(header: &str) -> Setup {
    let f = fields(header);
    let get = |k: &str| -> f64 { f[k].parse().unwrap_or_else(|_| panic!("{k} in {header}")) };
    Setup {
        n: get("n") as usize,
        rho: get("rho"),
        sigma: get("sigma"),
        dt: get("dt"),
        steps: get("steps") as usize,
        seed: get("seed") as u64,
    }
}

/// The firmware's inputs for scalar type S, rounded to S and back (exact).
struct Inputs {
    lx: f64,
    ly: f64,
    sigma: f64,
    dt: f64,
    x: Vec<f64>,
    y: Vec<f64>,
    r: Vec<f64>,
}

fn inputs<S: Scalar>(s: &Setup) -> Inputs {
    let (lx, ly) = box_for_density(bidisperse_disk_area(s.n), s.rho, 1.0);
    let geom = LeesEdwards::new(lx, ly, 0.0).unwrap();
    let (mut x, mut y) = (vec![0.0; s.n], vec![0.0; s.n]);
    random_positions(
        &mut rand_pcg::Pcg64::seed_from_u64(s.seed),
        &geom,
        &mut x,
        &mut y,
    );
    let round = |v: f64| S::from_f64(v).to_f64();
    let gs = LeesEdwards::new(S::from_f64(lx), S::from_f64(ly), S::zero()).unwrap();
    let mut r = vec![S::zero(); s.n];
    bidisperse_radii(&mut r);
    Inputs {
        lx: round(lx),
        ly: round(ly),
        sigma: round(s.sigma),
        dt: round(s.dt),
        x: x.iter()
            .map(|&v| gs.wrap_x(S::from_f64(v)).to_f64())
            .collect(),
        y: y.iter()
            .map(|&v| gs.wrap_y(S::from_f64(v)).to_f64())
            .collect(),
        r: r.iter().map(|v| v.to_f64()).collect(),
    }
}

/// The observables (total strain, strain rate, energy per particle) after
/// each of `steps` f64 steps from `inp` (perturbed by `delta0` with signs
/// from `seed` when given), and the final contacts and virial.
fn run(inp: &Inputs, steps: usize, perturb: Option<(u64, f64)>) -> (Vec<[f64; 3]>, u32, f64) {
    let n = inp.x.len();
    let (mut x, mut y, mut r) = (inp.x.clone(), inp.y.clone(), inp.r.clone());
    let mut gamma = 0.0;
    if let Some((seed, d)) = perturb {
        let mut state = seed | 1;
        let mut sign = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            if state & 1 == 0 {
                d
            } else {
                -d
            }
        };
        let g = LeesEdwards::new(inp.lx, inp.ly, 0.0).unwrap();
        for i in 0..n {
            x[i] = g.wrap_x(x[i] + sign());
            y[i] = g.wrap_y(y[i] + sign());
        }
        gamma = sign();
    }
    let geom = LeesEdwards::new(inp.lx, inp.ly, gamma).unwrap();
    let mut work = vec![0.0; WORK_PER_PARTICLE * n];
    let params = Params::stress(inp.sigma);
    let mut sys = System::new(
        geom,
        params,
        &mut x[..],
        &mut y[..],
        &mut r[..],
        &mut work[..],
    )
    .unwrap();
    let mut cells: CellList<256, 16> = CellList::new();
    let mut out = Vec::with_capacity(steps + 1);
    let mut last = (0, 0.0);
    for k in 0..=steps {
        if k > 0 {
            sys.step(&mut cells, inp.dt).unwrap();
        }
        let m = sys.measure(&mut cells).unwrap();
        out.push([
            sys.geometry().total_strain(),
            m.gamma_dot,
            m.energy / n as f64,
        ]);
        last = (m.contacts, m.virial);
    }
    (out, last.0, last.1)
}

const NAMES: [&str; 3] = ["strain", "gamma_dot", "energy_per_particle"];

/// Compares one firmware result line of type S; returns the table rows.
fn compare<S: Scalar>(s: &Setup, board: &str, line: &str) -> Vec<String> {
    let f = fields(line);
    let inp = inputs::<S>(s);
    let (reference, contacts, virial) = run(&inp, s.steps, None);
    let delta0 = 1e-9;
    let mut sensitivity = [0.0f64; 3];
    for seed in 1..=4u64 {
        let (p, _, _) = run(&inp, s.steps, Some((seed * 0x9E37_79B9, delta0)));
        for (a, b) in p.iter().zip(&reference) {
            for o in 0..3 {
                sensitivity[o] = sensitivity[o].max((a[o] - b[o]).abs() / delta0);
            }
        }
    }
    let fixed = S::NAME == "I32F32";
    let (eps, delta) = if fixed {
        (0.0, Fix::DELTA.to_f64())
    } else {
        (S::epsilon().to_f64(), 0.0)
    };
    let q = if fixed {
        delta
    } else {
        eps * inp.lx.max(inp.ly)
    };
    let end = reference[s.steps];
    let n = s.n as f64;
    let c = f64::from(contacts.max(1));
    let area = inp.lx * inp.ly;
    let direct = [
        0.0,
        4.0 * c * (eps * virial + delta) + eps * area * inp.sigma,
        4.0 * c * (eps * end[2] * n + delta) / n,
    ];
    let mut rows = Vec::new();
    let mut failures = Vec::new();
    for o in 0..3 {
        let printed: f64 = f[NAMES[o]]
            .parse()
            .unwrap_or_else(|_| panic!("{} in {line}", NAMES[o]));
        let tol = 4.0 * (s.steps as f64 + 1.0) * q * sensitivity[o] + direct[o];
        let dev = (printed - end[o]).abs();
        rows.push(format!(
            "{board} {} {}: firmware {printed:.10e}, f64 {:.10e}, deviation {dev:.2e}, \
             tolerance {tol:.2e} (A = {:.3e}, q = {q:.2e}, direct {:.1e})",
            S::NAME,
            NAMES[o],
            end[o],
            sensitivity[o],
            direct[o]
        ));
        if !(dev <= tol) {
            failures.push(rows.last().unwrap().clone());
        }
    }
    assert!(
        failures.is_empty(),
        "outside the derived tolerance:\n{}",
        failures.join("\n")
    );
    rows
}

#[test]
fn firmware_under_qemu_matches_the_host_f64_run() {
    let Some(dir) = std::env::var_os("SHEARJAM_FIRMWARE_OUTPUT").map(PathBuf::from) else {
        skip_or_fail(
            "firmware_under_qemu_matches_the_host_f64_run",
            "SHEARJAM_FIRMWARE_OUTPUT is not set (firmware/run.sh DIR writes the QEMU output)",
        );
        return;
    };
    // The boards and the types each must have run.
    let mut rows = Vec::new();
    for (board, ram, types) in [
        ("lm3s6965evb", 64 * 1024, &["f32", "I32F32"][..]),
        ("microbit", 16 * 1024, &["I32F32"][..]),
    ] {
        let path = dir.join(format!("{board}.txt"));
        let text =
            std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let header = text
            .lines()
            .find(|l| l.starts_with("shearjam-firmware "))
            .unwrap_or_else(|| panic!("no header in {}:\n{text}", path.display()));
        let s = setup(header);
        for ty in types {
            let line = text
                .lines()
                .find(|l| l.starts_with("result ") && fields(l).get("type") == Some(ty))
                .unwrap_or_else(|| panic!("no {ty} result in {}:\n{text}", path.display()));
            // The stack peak the firmware measured fits the board's RAM.
            let used: usize = fields(line)["ram_bytes"].parse().unwrap();
            assert!(
                used <= ram,
                "{board} {ty}: {used} bytes of RAM used, the board has {ram}"
            );
            rows.push(format!("{board} {ty}: RAM {used} of {ram} bytes"));
            rows.extend(match *ty {
                "f32" => compare::<f32>(&s, board, line),
                _ => compare::<Fix>(&s, board, line),
            });
        }
    }
    let report = rows.join("\n");
    println!("{report}");
    let _ = std::fs::write(dir.join("comparison.txt"), report + "\n");
}
