//! The cost of one preconditioned CG iteration of a fully linearly implicit
//! step, for docs/studies/implicit_step.md: the Hessian-vector product over a
//! stored contact list (the 2x2 blocks `T^T K T` in reduced coordinates and
//! the strain column), the block-Jacobi preconditioner and CG's vector
//! operations on the whole state `(x_1, y_1, ..., gamma)`, for a real contact
//! network written by `docs/studies/implicit_step.py export`.
//!
//! Standard library only, so it builds without the workspace:
//! `rustc -C opt-level=3 -C target-cpu=native host/examples/cg_cost.rs -o /tmp/cg_cost`
//! (or `cargo run --release --example cg_cost -- FILE DT REPS`).
//! Prints microseconds per Hessian-vector product and per CG iteration;
//! a fifth argument `hvp` or `cg` runs only that loop (for instruction
//! counts under `perf stat` or `valgrind`, two run lengths subtracted).

use std::time::Instant;

struct Net {
    n: usize,
    i: Vec<u32>,
    j: Vec<u32>,
    a: Vec<[f64; 5]>, // axx, axy, ayy, gx, gy
    gamma: f64,
    hgg: f64,
}

fn read(path: &str) -> Net {
    let text = std::fs::read_to_string(path).expect("contact file");
    let mut lines = text.lines();
    let head: Vec<f64> = lines
        .next()
        .unwrap()
        .split_whitespace()
        .map(|v| v.parse().unwrap())
        .collect();
    let (n, m) = (head[0] as usize, head[1] as usize);
    let mut net = Net {
        n,
        i: Vec::with_capacity(m),
        j: Vec::with_capacity(m),
        a: Vec::with_capacity(m),
        gamma: head[2],
        hgg: head[3],
    };
    for l in lines.take(m) {
        let v: Vec<f64> = l.split_whitespace().map(|v| v.parse().unwrap()).collect();
        net.i.push(v[0] as u32);
        net.j.push(v[1] as u32);
        net.a.push([v[2], v[3], v[4], v[5], v[6]]);
    }
    net
}

/// out = (Mob^-1 + c H) v, Mob^-1 per particle [[1, g], [g, 1 + g^2]], strain 1.
fn apply(net: &Net, c: f64, v: &[f64], out: &mut [f64]) {
    let n = net.n;
    let g = net.gamma;
    for k in 0..n {
        let (x, y) = (v[2 * k], v[2 * k + 1]);
        out[2 * k] = x + g * y;
        out[2 * k + 1] = g * x + (1.0 + g * g) * y;
    }
    let vg = v[2 * n];
    let mut acc_g = (1.0 + c * net.hgg) * vg;
    for ((&i, &j), a) in net.i.iter().zip(&net.j).zip(&net.a) {
        let (i, j) = (i as usize, j as usize);
        let dx = v[2 * i] - v[2 * j];
        let dy = v[2 * i + 1] - v[2 * j + 1];
        let tx = c * (a[0] * dx + a[1] * dy + a[3] * vg);
        let ty = c * (a[1] * dx + a[2] * dy + a[4] * vg);
        out[2 * i] += tx;
        out[2 * i + 1] += ty;
        out[2 * j] -= tx;
        out[2 * j + 1] -= ty;
        acc_g += c * (a[3] * dx + a[4] * dy);
    }
    out[2 * n] = acc_g;
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let net = read(&args[1]);
    let dt: f64 = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(3.0);
    let reps: usize = args.get(3).map(|s| s.parse().unwrap()).unwrap_or(20000);
    // "hvp" or "cg" times only that loop (for instruction counts); default both
    let mode = args.get(4).map(String::as_str).unwrap_or("both");
    let (reps_hvp, reps_cg) = match mode {
        "hvp" => (reps, 0),
        "cg" => (0, reps),
        _ => (reps, reps),
    };
    let c = (1.0 + std::f64::consts::FRAC_1_SQRT_2) * dt;
    let n = net.n;
    let m = 2 * n + 1;
    // block-Jacobi: inverse 2x2 diagonal blocks of Mob^-1 + c H, and the strain entry
    let g = net.gamma;
    let mut blk = vec![[1.0, g, 1.0 + g * g]; n];
    for ((&i, &j), a) in net.i.iter().zip(&net.j).zip(&net.a) {
        for p in [i as usize, j as usize] {
            blk[p][0] += c * a[0];
            blk[p][1] += c * a[1];
            blk[p][2] += c * a[2];
        }
    }
    let inv: Vec<[f64; 3]> = blk
        .iter()
        .map(|b| {
            let det = b[0] * b[2] - b[1] * b[1];
            [b[2] / det, -b[1] / det, b[0] / det]
        })
        .collect();
    let ig = 1.0 / (1.0 + c * net.hgg);
    let precond = |r: &[f64], z: &mut [f64]| {
        for k in 0..n {
            let (x, y) = (r[2 * k], r[2 * k + 1]);
            z[2 * k] = inv[k][0] * x + inv[k][1] * y;
            z[2 * k + 1] = inv[k][1] * x + inv[k][2] * y;
        }
        z[2 * n] = ig * r[2 * n];
    };
    let mut b = vec![0.0; m];
    let mut s: u64 = 0x9E37_79B9_7F4A_7C15;
    for v in b.iter_mut() {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        *v = (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
    }
    let mut out = vec![0.0; m];
    // Hessian-vector products alone
    let t0 = Instant::now();
    for _ in 0..reps_hvp {
        apply(&net, c, &b, &mut out);
        b[0] += 1e-300 * out[1];
    }
    let hvp = t0.elapsed().as_secs_f64() / reps_hvp.max(1) as f64;
    // CG iterations (restarted every 50)
    let (mut x, mut r, mut z, mut p, mut ap) = (
        vec![0.0; m],
        b.clone(),
        vec![0.0; m],
        vec![0.0; m],
        vec![0.0; m],
    );
    let mut it = 0;
    let t1 = Instant::now();
    while it < reps_cg {
        x.iter_mut().for_each(|v| *v = 0.0);
        r.copy_from_slice(&b);
        precond(&r, &mut z);
        p.copy_from_slice(&z);
        let mut rz = dot(&r, &z);
        for _ in 0..50 {
            apply(&net, c, &p, &mut ap);
            let al = rz / dot(&p, &ap);
            for k in 0..m {
                x[k] += al * p[k];
                r[k] -= al * ap[k];
            }
            precond(&r, &mut z);
            let rz2 = dot(&r, &z);
            let be = rz2 / rz;
            for k in 0..m {
                p[k] = z[k] + be * p[k];
            }
            rz = rz2;
            it += 1;
        }
    }
    let cg = t1.elapsed().as_secs_f64() / it.max(1) as f64;
    println!(
        "{{\"n\": {}, \"contacts\": {}, \"dt\": {}, \"hvp_us\": {:.3}, \"cg_iteration_us\": {:.3}, \"x0\": {:.3e}}}",
        n,
        net.i.len(),
        dt,
        hvp * 1e6,
        cg * 1e6,
        x[0]
    );
}
