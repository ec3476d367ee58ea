//! One run on several threads: the two-pass force loop (pair forces, then
//! the gather in rows of 8) gives the same bits on any number of threads,
//! at every instruction-set level, whatever the rebuild history, and the
//! same bits as the kernel's own serial `RowList`; `shearjam run
//! --threads` writes the same files for any count and refuses a bad count.

use shearjam::bench::sheared_state;
use shearjam::dispatch::{self, Isa};
use shearjam::neighbours::{pool, HostList, Layout, ROWS_FROM};
use shearjam_kernel::{
    CapacityError, Configuration, ForceField, Forces, Integrator, LeesEdwards, Measurement,
    Neighbours, Params, Scalar,
};
use shearjam_tests::cli;
use shearjam_tests::{row_list, VecSystem};
use std::path::Path;

/// A relaxed sheared state of 2048 disks (four tiles of 512) at a fixed
/// strain rate, and a rows list for it.
fn start<S: Scalar>() -> (VecSystem<S>, HostList<S>) {
    let (sys, _) = sheared_state::<S>(2048, 1e-4, 0.1, 2000, 11).unwrap();
    let g = *sys.geometry();
    let (lx, ly) = (g.lx().to_f64(), g.ly().to_f64());
    let list = HostList::with_layout(2048, lx, ly, sys.cutoff().to_f64(), Layout::Rows);
    (sys, list)
}

/// Every coordinate's bits and every report's energy, stress and contacts
/// over `steps` steps; `invalidate_every` forces list rebuilds.
fn trajectory<S: Scalar>(
    sys: &mut VecSystem<S>,
    list: &mut HostList<S>,
    isa: Isa,
    method: Integrator,
    steps: usize,
    invalidate_every: Option<usize>,
) -> Vec<u64> {
    let mut bits = Vec::new();
    for k in 0..steps {
        if invalidate_every.is_some_and(|e| k % e == e - 1) {
            list.invalidate();
        }
        let r = dispatch::step_at(isa, sys, list, S::from_f64(0.05), method).unwrap();
        bits.extend([
            r.energy.to_f64().to_bits(),
            r.p_xy.to_f64().to_bits(),
            r.pressure.to_f64().to_bits(),
            r.d2u_dgamma2.to_f64().to_bits(),
            u64::from(r.contacts),
        ]);
    }
    bits.extend(sys.x().iter().chain(sys.y()).map(|v| v.to_f64().to_bits()));
    bits.push(sys.geometry().gamma().to_f64().to_bits());
    bits
}

fn same_bits_on_any_thread_count<S: Scalar>() {
    let (base, list) = start::<S>();
    let run = |threads: usize, isa: Isa, invalidate: Option<usize>, stress: bool| {
        let (mut sys, mut list) = (base.clone(), list.clone());
        list.set_pool(pool(threads).unwrap());
        list.set_isa(Some(isa));
        assert_eq!(list.threads(), threads);
        // Under stress control with ROS2, whose coupling takes dU/dgamma
        // alone: the pass without forces too.
        let method = if stress {
            sys.set_params(Params::stress(S::from_f64(2e-4))).unwrap();
            Integrator::Ros2
        } else {
            Integrator::Heun
        };
        let before = list.inner().builds();
        let bits = trajectory(&mut sys, &mut list, isa, method, 120, invalidate);
        (bits, list.inner().builds() - before)
    };
    for stress in [false, true] {
        let (one, builds) = run(1, dispatch::level(), None, stress);
        for threads in [2, 3, 4] {
            let (bits, _) = run(threads, dispatch::level(), None, stress);
            assert!(
                bits == one,
                "{}: {threads} threads parted from one",
                S::NAME
            );
        }
        // The passes compiled for the baseline, on two threads.
        let (bits, _) = run(2, Isa::Baseline, None, stress);
        assert!(
            bits == one,
            "{}: the baseline parted from {:?}",
            S::NAME,
            dispatch::level()
        );
        if !stress {
            // A rebuild every 7 steps: the pairs that interact, and so the
            // bits, are the same.
            let (bits, rebuilt) = run(2, dispatch::level(), Some(7), stress);
            assert!(builds < 10, "{builds} builds in 120 steps at a slow rate");
            assert!(
                rebuilt >= builds + 15,
                "the list was not rebuilt ({rebuilt} builds)"
            );
            assert!(
                bits == one,
                "{}: the rebuild history changed the bits",
                S::NAME
            );
        }
    }
}

#[test]
fn same_bits_on_any_thread_count_f64() {
    same_bits_on_any_thread_count::<f64>();
}

#[test]
fn same_bits_on_any_thread_count_f32() {
    same_bits_on_any_thread_count::<f32>();
}

/// The host's tiles (compiled per instruction set, on threads) and the
/// kernel's serial `RowList` give the same bits: one algorithm.
#[test]
fn the_host_tiles_are_the_kernels_row_list() {
    let (base, mut list) = start::<f64>();
    list.set_pool(pool(2).unwrap());
    let mut kernel_list = row_list::<f64>(base.len());
    let (mut a, mut b) = (base.clone(), base);
    for k in 0..40 {
        let ra = dispatch::step_at(dispatch::level(), &mut a, &mut list, 0.05, Integrator::Heun);
        let rb = b.step_with(&mut kernel_list, 0.05, Integrator::Heun);
        let (ra, rb) = (ra.unwrap(), rb.unwrap());
        assert_eq!(ra.energy.to_bits(), rb.energy.to_bits(), "step {k}");
        assert_eq!(ra.p_xy.to_bits(), rb.p_xy.to_bits(), "step {k}");
    }
    assert!(a.x() == b.x() && a.y() == b.y());
}

/// A structure that keeps the trait's default `accumulate_then`: the whole
/// force loop first, then the step's per-particle work tile by tile
/// (`finish_tiles`), where the rows do that work on each tile as soon as
/// its forces are made (on whichever thread made them).
struct FinishAfter<N>(N);

impl<S: Scalar, N: Neighbours<S>> Neighbours<S> for FinishAfter<N> {
    fn rebuild(
        &mut self,
        geom: &LeesEdwards<S>,
        x: &[S],
        y: &[S],
        radius: &[S],
        cutoff: S,
    ) -> Result<(), CapacityError> {
        self.0.rebuild(geom, x, y, radius, cutoff)
    }
    fn for_each_pair<F: FnMut(usize, usize, S, S, S)>(
        &self,
        geom: &LeesEdwards<S>,
        gamma: S,
        x: &[S],
        y: &[S],
        cutoff: S,
        f: F,
    ) {
        self.0.for_each_pair(geom, gamma, x, y, cutoff, f)
    }
    fn accumulate_forces(
        &mut self,
        at: Configuration<'_, S>,
        field: &ForceField<S>,
        forces: Forces<'_, S>,
    ) -> Option<Measurement<S>> {
        self.0.accumulate_forces(at, field, forces)
    }
}

/// The step's work on the forces (velocities, predicted positions, norms,
/// the corrector, ROS2's overlaps) gives the same bits done inside the
/// rows' loop, tile by tile on two threads or on one, as done after the
/// whole loop; under rate control with Heun and stress control with ROS2,
/// 2048 disks (four tiles), 60 steps. With the sums' order broken (a
/// finish that combined tiles out of order, or a tile offset wrong) the
/// energies, `sum |F|^2` or the positions part.
#[test]
fn finishing_each_tile_in_the_loop_is_finishing_after_it() {
    let (base, list) = start::<f64>();
    for stress in [false, true] {
        let mut threaded = list.clone();
        threaded.set_pool(pool(2).unwrap());
        let mut serial = row_list::<f64>(base.len());
        let mut after = FinishAfter(row_list::<f64>(base.len()));
        let (mut a, mut b, mut c) = (base.clone(), base.clone(), base.clone());
        let method = if stress {
            for s in [&mut a, &mut b, &mut c] {
                s.set_params(Params::stress(2e-4)).unwrap();
            }
            Integrator::Ros2
        } else {
            Integrator::Heun
        };
        for k in 0..60 {
            let ra = dispatch::step_at(dispatch::level(), &mut a, &mut threaded, 0.05, method);
            let rb = b.step_with(&mut serial, 0.05, method).unwrap();
            let rc = c.step_with(&mut after, 0.05, method).unwrap();
            let ra = ra.unwrap();
            for (what, x, y, z) in [
                ("energy", ra.energy, rb.energy, rc.energy),
                ("sum |F|^2", ra.sum_f2, rb.sum_f2, rc.sum_f2),
                ("largest speed", ra.max_speed, rb.max_speed, rc.max_speed),
                ("corrector", ra.heun_error, rb.heun_error, rc.heun_error),
                ("strain rate", ra.gamma_dot, rb.gamma_dot, rc.gamma_dot),
            ] {
                assert_eq!(
                    x.to_bits(),
                    z.to_bits(),
                    "{what}, step {k}: threads vs after"
                );
                assert_eq!(
                    y.to_bits(),
                    z.to_bits(),
                    "{what}, step {k}: in the loop vs after"
                );
            }
        }
        assert!(a.x() == c.x() && a.y() == c.y() && b.x() == c.x() && b.y() == c.y());
        assert_eq!(
            a.geometry().gamma().to_bits(),
            c.geometry().gamma().to_bits()
        );
    }
}

/// The rows and the half list are two orders of the same sums: the same
/// physics to rounding (the kernel's property tests check the rows against
/// the simple path in detail).
#[test]
fn rows_and_half_list_agree_to_rounding() {
    let (base, rows) = start::<f64>();
    let g = *base.geometry();
    let mut half = HostList::with_layout(base.len(), g.lx(), g.ly(), base.cutoff(), Layout::Half);
    let (mut a, mut b) = (base.clone(), base);
    let mut rows = rows;
    let ma = dispatch::measure_at(dispatch::level(), &mut a, &mut rows).unwrap();
    let mb = dispatch::measure_at(dispatch::level(), &mut b, &mut half).unwrap();
    assert_eq!(ma.contacts, mb.contacts);
    for (what, x, y) in [
        ("energy", ma.energy, mb.energy),
        ("dU/dgamma", ma.du_dgamma, mb.du_dgamma),
        ("virial", ma.virial, mb.virial),
        ("d2U/dgamma2", ma.d2u_dgamma2, mb.d2u_dgamma2),
        ("sum |F|^2", ma.sum_f2, mb.sum_f2),
    ] {
        assert!(
            (x - y).abs() <= 1e-12 * x.abs().max(y.abs()).max(1e-12),
            "{what}: rows {x:e}, half {y:e}"
        );
    }
    assert!(rows.pair_efficiency() > 0.6 && rows.pair_efficiency() <= 1.0);
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap())
        .filter(|e| e.file_name() != "run.log")
        .map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let bytes = std::fs::read(e.path()).unwrap();
            (name.clone(), shearjam_tests::comparable(&name, bytes))
        })
        .collect();
    v.sort();
    v
}

/// A run of N = ROWS_FROM (the rows' layout) on one and on two threads
/// writes the same files, byte for byte (run.log, which names the threads,
/// aside).
#[test]
fn a_run_on_two_threads_writes_the_same_files() {
    let tmp = tempfile::tempdir().unwrap();
    let n = format!("n={ROWS_FROM}");
    let mut outs = Vec::new();
    for threads in ["1", "2"] {
        let out = tmp.path().join(format!("t{threads}"));
        let o = cli!()
            .args(["run", "--quiet", "--threads", threads, "--out"])
            .arg(&out)
            .args(["--set", &n, "--set", "rho=0.84", "--set", "sigma=2e-3"])
            .args(["--set", "strain=0.004", "--set", "transient=0.002"])
            .args(["--set", "sample_every=20", "--set", "seed=3"])
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "--threads {threads}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let log = std::fs::read_to_string(out.join("run.log")).unwrap();
        assert!(
            log.lines().any(|l| l == format!("threads {threads}")),
            "run.log does not name the threads: {log}"
        );
        outs.push(files(&out));
    }
    assert!(
        outs[0].len() >= 5,
        "too few files: {:?}",
        outs[0].iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    for ((a, x), (b, y)) in outs[0].iter().zip(&outs[1]) {
        assert_eq!(a, b);
        assert!(x == y, "{a} differs between one and two threads");
    }
}

#[test]
fn a_bad_thread_count_is_refused_in_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    for bad in ["0", "257", "two"] {
        let out = tmp.path().join(format!("bad{bad}"));
        let o = cli!()
            .args(["run", "--quiet", "--threads", bad, "--out"])
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "--threads {bad}: {err}");
        assert!(
            err.contains(&format!(
                "--threads {bad} is out of range: accepted 1 to 256"
            )),
            "--threads {bad}: {err}"
        );
        assert!(!out.exists(), "--threads {bad} made the folder");
    }
}
