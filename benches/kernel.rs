//! Criterion benchmarks of the kernel: the force loop, the cell-list build and
//! a whole Heun step, for N = 256 ... 65536 at rho = 0.84, in f32 and f64,
//! with a cell list rebuilt at every force evaluation and with the Verlet
//! list (skin 0.3) that `shearjam run` uses.
//!
//! Throughput is reported in particles per iteration, so criterion's
//! "elem/s" for `heun_step` is particle-steps per second. Run with
//! `cargo bench -p shearjam-benches`; `SHEARJAM_BENCH_MAX_N=4096` limits
//! the sizes for a quick look.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use rand_core::SeedableRng;
use rand_pcg::Pcg64;
use shearjam_kernel::{
    bidisperse_disk_area, bidisperse_radii, box_for_density, random_positions, CellList,
    LeesEdwards, Neighbours, Params, Scalar, System, VerletList, WORK_PER_PARTICLE,
};
use std::hint::black_box;
use std::time::Duration;

/// Enough cells for N = 65536 at rho = 0.84 (about 215 x 215 cells).
type BigCells = CellList<65536, 16>;
/// A Verlet list for N = 65536 (its own cells are bigger: cut-off + skin).
type BigVerlet<S> = VerletList<S, 65536, { 8 * 65536 }, 65536, 16>;

const SIZES: [usize; 5] = [256, 1024, 4096, 16384, 65536];

fn sizes() -> Vec<usize> {
    let max = std::env::var("SHEARJAM_BENCH_MAX_N")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(usize::MAX);
    SIZES.iter().copied().filter(|&n| n <= max).collect()
}

/// A sheared state at rho = 0.84: a random start run for 400 steps under
/// stress control at sigma = 1e-3 from a working strain of 0.1, so that the
/// overlaps of the random start have relaxed and the Verlet list is rebuilt
/// only now and then, as in a steady run.
fn sheared_state<S: Scalar>(n: usize, list: &mut BigVerlet<S>) -> (System<S, Vec<S>>, S) {
    let (lx, ly) = box_for_density(bidisperse_disk_area(n), 0.84, 1.0);
    let geom = LeesEdwards::new(S::from_f64(lx), S::from_f64(ly), S::from_f64(0.1)).unwrap();
    let (mut x, mut y, mut r) = (vec![S::zero(); n], vec![S::zero(); n], vec![S::zero(); n]);
    random_positions(&mut Pcg64::seed_from_u64(42), &geom, &mut x, &mut y);
    bidisperse_radii(&mut r);
    let work = vec![S::zero(); WORK_PER_PARTICLE * n];
    let mut sys = System::new(geom, Params::stress(S::from_f64(1e-3)), x, y, r, work).unwrap();
    let mut dt = S::from_f64(0.01);
    for k in 0..400 {
        if k % 100 == 0 {
            let st = sys.stiffness(list, 100).unwrap();
            dt = S::from_f64((0.5 * st.stable_dt()).min(0.1));
        }
        sys.step(list, dt).unwrap();
    }
    (sys, dt)
}

fn bench_type<S: Scalar>(c: &mut Criterion) {
    let mut cells: Box<BigCells> = Box::default();
    for n in sizes() {
        let mut list: Box<BigVerlet<S>> = Box::new(VerletList::new(S::from_f64(0.3)));
        let (mut sys, dt) = sheared_state::<S>(n, &mut list);
        let long = n >= 16384;
        let mut group = c.benchmark_group(format!("kernel/{}", S::NAME));
        group.throughput(Throughput::Elements(n as u64));
        group.sample_size(if long { 10 } else { 30 });
        group.measurement_time(Duration::from_secs(if long { 4 } else { 3 }));
        group.warm_up_time(Duration::from_millis(500));

        group.bench_with_input(BenchmarkId::new("cell_list_build", n), &n, |b, _| {
            let g = *sys.geometry();
            b.iter(|| cells.rebuild(&g, sys.x(), sys.y(), sys.cutoff()).unwrap())
        });
        group.bench_with_input(BenchmarkId::new("force_eval", n), &n, |b, _| {
            // One force evaluation with its pair sums (includes the rebuild).
            b.iter(|| black_box(sys.measure(&mut *cells).unwrap()))
        });
        group.bench_with_input(BenchmarkId::new("heun_step", n), &n, |b, _| {
            b.iter(|| black_box(sys.step(&mut *cells, dt).unwrap()))
        });
        // The host's path: a Verlet list with skin 0.3, rebuilt when needed.
        group.bench_with_input(BenchmarkId::new("force_eval_verlet", n), &n, |b, _| {
            b.iter(|| black_box(sys.measure(&mut *list).unwrap()))
        });
        group.bench_with_input(BenchmarkId::new("heun_step_verlet", n), &n, |b, _| {
            b.iter(|| black_box(sys.step(&mut *list, dt).unwrap()))
        });
        group.finish();
    }
}

fn benches(c: &mut Criterion) {
    bench_type::<f64>(c);
    bench_type::<f32>(c);
}

criterion_group!(kernel, benches);
criterion_main!(kernel);
