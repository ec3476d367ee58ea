//! Criterion benchmarks of the step and its parts, over N = 256 ... 65536 at
//! rho = 0.84 (a relaxed sheared state at strain rate 1e-4, dt 0.1: the work
//! `shearjam bench` gives LAMMPS), in f64 and f32 (and the fixed-point type
//! at small N):
//!
//! - `heun_step`: a whole step on the host's path (Verlet list, the force
//!   loop a run of that N uses, compiled for the best instruction set the
//!   CPU has);
//! - `heun_step_half`, `heun_step_rows`, `heun_step_rows_2threads`: the same
//!   step with each force loop named (the half list's own loop; the pair
//!   pass and the gather in rows of 8, on one thread and on two);
//! - `heun_step_baseline`: the same step compiled for the target's baseline
//!   (SSE2 on x86-64), to show what the vector instructions give;
//! - `force_eval`: one force evaluation with all pair sums (the list valid;
//!   compiled for the best instruction set, as `heun_step`);
//! - `force_eval_cells`: the simple path, a cell list rebuilt and searched at
//!   every evaluation with the generic per-pair closure (the reference the
//!   fast path is tested against);
//! - `list_build`: a Verlet-list build from scratch (cells, pairs, contact
//!   distances).
//!
//! Throughput is in particles per iteration, so criterion's "elem/s" for
//! `heun_step` is particle-steps per second. Run with
//! `cargo bench -p shearjam-benches`; `SHEARJAM_BENCH_MAX_N=4096` limits the
//! sizes for a quick look.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use shearjam::bench::sheared_state;
use shearjam::dispatch::{self, Isa};
use shearjam::neighbours::{HostList, Layout};
use shearjam_kernel::{CellList, Fix, Integrator, Neighbours, Scalar};
use std::hint::black_box;
use std::time::Duration;

/// Enough cells for N = 65536 at rho = 0.84 (about 215 x 215 cells).
type BigCells = CellList<65536, 16>;

const SIZES: [usize; 5] = [256, 1024, 4096, 16384, 65536];

fn sizes() -> Vec<usize> {
    let max = std::env::var("SHEARJAM_BENCH_MAX_N")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(usize::MAX);
    SIZES.iter().copied().filter(|&n| n <= max).collect()
}

fn bench_type<S: Scalar>(c: &mut Criterion, sizes: &[usize]) {
    let mut cells: Box<BigCells> = Box::default();
    for &n in sizes {
        let (mut sys, mut list) = sheared_state::<S>(n, 1e-4, 0.1, 2000, 4_928_459).unwrap();
        let dt = S::from_f64(0.1);
        let long = n >= 16384;
        let mut group = c.benchmark_group(format!("kernel/{}", S::NAME));
        group.throughput(Throughput::Elements(n as u64));
        group.sample_size(if long { 10 } else { 20 });
        group.measurement_time(Duration::from_secs(if long { 3 } else { 2 }));
        group.warm_up_time(Duration::from_millis(500));

        group.bench_with_input(BenchmarkId::new("heun_step", n), &n, |b, _| {
            b.iter(|| black_box(dispatch::step(&mut sys, &mut list, dt, Integrator::Heun).unwrap()))
        });
        let g = *sys.geometry();
        let (lx, ly, rc) = (g.lx().to_f64(), g.ly().to_f64(), sys.cutoff().to_f64());
        for (name, layout, threads) in [
            ("heun_step_half", Layout::Half, 1),
            ("heun_step_rows", Layout::Rows, 1),
            ("heun_step_rows_2threads", Layout::Rows, 2),
        ] {
            let mut l = HostList::<S>::with_layout(n, lx, ly, rc, layout);
            l.set_pool(shearjam::neighbours::pool(threads).unwrap());
            group.bench_with_input(BenchmarkId::new(name, n), &n, |b, _| {
                b.iter(|| {
                    black_box(dispatch::step(&mut sys, &mut l, dt, Integrator::Heun).unwrap())
                })
            });
        }
        let mut base_list = list.clone();
        // The rows' passes too (they follow the list's own cap).
        base_list.set_isa(Some(Isa::Baseline));
        group.bench_with_input(BenchmarkId::new("heun_step_baseline", n), &n, |b, _| {
            b.iter(|| {
                black_box(
                    dispatch::step_at(
                        Isa::Baseline,
                        &mut sys,
                        &mut base_list,
                        dt,
                        Integrator::Heun,
                    )
                    .unwrap(),
                )
            })
        });
        group.bench_with_input(BenchmarkId::new("force_eval", n), &n, |b, _| {
            b.iter(|| black_box(dispatch::measure(&mut sys, &mut list).unwrap()))
        });
        group.bench_with_input(BenchmarkId::new("force_eval_cells", n), &n, |b, _| {
            b.iter(|| black_box(sys.measure(&mut *cells).unwrap()))
        });
        group.bench_with_input(BenchmarkId::new("list_build", n), &n, |b, _| {
            let g = *sys.geometry();
            b.iter(|| {
                list.invalidate();
                list.rebuild(&g, sys.x(), sys.y(), sys.radius(), sys.cutoff())
                    .unwrap()
            })
        });
        group.finish();
    }
}

fn benches(c: &mut Criterion) {
    let all = sizes();
    bench_type::<f64>(c, &all);
    bench_type::<f32>(c, &all);
    let small: Vec<usize> = all.iter().copied().filter(|&n| n <= 1024).collect();
    bench_type::<Fix>(c, &small);
}

criterion_group!(kernel, benches);
criterion_main!(kernel);
