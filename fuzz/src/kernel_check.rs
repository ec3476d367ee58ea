//! The body of the kernel fuzz target (`fuzz/fuzz_targets/kernel_step.rs`),
//! kept here so that the normal test suite runs it too, on proptest inputs.
//!
//! Arbitrary positions, radii, strains, box sizes and parameters go to
//! validation; whatever validates must step without panicking, give no NaN
//! from finite input, and its cell list must find exactly the brute-force
//! pairs. The same steps on the Verlet list and its vectorised force loop
//! (over storage sized by its own `*_needed` functions) must not panic
//! either, and give the same contact count as the simple path at sane
//! strains wherever no pair sits at an exact half-box tie.

use arbitrary::Arbitrary;
use shearjam_kernel::{
    BruteForce, CellList, Ensemble, Fix, LeesEdwards, Neighbours, Params, Potential, Scalar,
    System, VerletList, WORK_PER_PARTICLE,
};

/// Largest system a fuzz input may describe (bigger ones are cut).
pub const MAX_PARTICLES: usize = 48;

/// One fuzz case.
#[derive(Arbitrary, Debug, Clone)]
pub struct KernelInput {
    /// 0: f64, 1: f32, 2: fixed point.
    pub scalar: u8,
    /// Box sides.
    pub lx: f64,
    /// Box side along the gradient.
    pub ly: f64,
    /// Working strain.
    pub gamma: f64,
    /// sigma or rate.
    pub drive: f64,
    /// Rate ensemble instead of stress.
    pub rate: bool,
    /// Hertzian instead of harmonic.
    pub hertzian: bool,
    /// Time step.
    pub dt: f64,
    /// Wrap positions into the box before validation (else pass them raw).
    pub wrap: bool,
    /// Particles: (x, y, radius).
    pub particles: Vec<(f64, f64, f64)>,
}

/// Runs one case; panics (the fuzzer's signal) if a property fails.
pub fn check(input: &KernelInput) {
    match input.scalar % 3 {
        0 => check_type::<f64>(input),
        1 => check_type::<f32>(input),
        _ => check_type::<Fix>(input),
    }
}

fn check_type<S: Scalar>(input: &KernelInput) {
    let parts = &input.particles[..input.particles.len().min(MAX_PARTICLES)];
    let Ok(geom) = LeesEdwards::new(
        S::from_f64(input.lx),
        S::from_f64(input.ly),
        S::from_f64(input.gamma),
    ) else {
        return;
    };
    let conv = |v: f64, wrap: &dyn Fn(S) -> S| {
        let s = S::from_f64(v);
        if input.wrap && v.is_finite() {
            wrap(s)
        } else {
            s
        }
    };
    let x: Vec<S> = parts
        .iter()
        .map(|p| conv(p.0, &|s| geom.wrap_x(s)))
        .collect();
    let y: Vec<S> = parts
        .iter()
        .map(|p| conv(p.1, &|s| geom.wrap_y(s)))
        .collect();
    let r: Vec<S> = parts.iter().map(|p| S::from_f64(p.2)).collect();
    let params = Params {
        potential: if input.hertzian {
            Potential::Hertzian
        } else {
            Potential::Harmonic
        },
        ensemble: if input.rate {
            Ensemble::Rate {
                rate: S::from_f64(input.drive),
            }
        } else {
            Ensemble::Stress {
                sigma: S::from_f64(input.drive),
            }
        },
        ..Params::default()
    };
    let n = x.len();
    let work = vec![S::zero(); WORK_PER_PARTICLE * n];
    let Ok(mut sys) = System::new(geom, params, x, y, r, work) else {
        return;
    };

    // The cell list finds exactly the brute-force pairs.
    let mut cells: Box<CellList<256, 8>> = Box::default();
    let g = *sys.geometry();
    if cells
        .rebuild(&g, sys.x(), sys.y(), sys.radius(), sys.cutoff())
        .is_ok()
    {
        let mut a = Vec::new();
        let mut b = Vec::new();
        cells.for_each_pair(
            &g,
            g.gamma(),
            sys.x(),
            sys.y(),
            sys.cutoff(),
            |i, j, rx, ry, _| a.push((i, j, rx, ry)),
        );
        BruteForce.for_each_pair(
            &g,
            g.gamma(),
            sys.x(),
            sys.y(),
            sys.cutoff(),
            |i, j, rx, ry, _| b.push((i, j, rx, ry)),
        );
        a.sort_by_key(|p| (p.0, p.1));
        assert!(a == b, "cell list pairs differ from brute force");
    }

    // The Verlet list and its fast loop on the same state: an error value
    // or a measurement, never a panic; the same contacts as brute force.
    let mut fast = sys.clone();
    let storage_ok = g.lx().to_f64().is_finite() && g.ly().to_f64().is_finite();
    let ints = VerletList::<S, Vec<S>, Vec<u32>>::ints_needed(
        n,
        g.lx().to_f64(),
        g.ly().to_f64(),
        sys.cutoff().to_f64(),
        0.3,
        4.0,
    );
    if storage_ok && ints < 1 << 22 {
        let reals = VerletList::<S, Vec<S>, Vec<u32>>::reals_needed(n, 4.0);
        let mut list = VerletList::new(S::from_f64(0.3), vec![S::zero(); reals], vec![0u32; ints]);
        if let (Ok(a), Ok(b)) = (
            fast.measure(&mut list),
            sys.clone().measure(&mut BruteForce),
        ) {
            // At huge strains (before the first remap) both paths' sheared
            // separations lose their precision, each in its own way.
            let comparable = !half_box_ties(&sys) && g.gamma().to_f64().abs() < 4.0;
            assert!(
                !comparable || a.contacts == b.contacts,
                "Verlet list contacts {} vs brute force {}",
                a.contacts,
                b.contacts
            );
            for v in [a.energy, a.du_dgamma, a.virial, a.d2u_dgamma2, a.sum_f2] {
                assert!(v.is_finite(), "non-finite fast-path sum {a:?}");
            }
            let dt = S::from_f64(input.dt);
            for _ in 0..3 {
                if fast.step(&mut list, dt).is_err() {
                    break;
                }
                for (&xi, &yi) in fast.x().iter().zip(fast.y()) {
                    assert!(
                        xi.is_finite() && yi.is_finite(),
                        "non-finite position (Verlet)"
                    );
                }
            }
        }
    }

    // Steps from finite input give finite output, or an error value.
    let dt = S::from_f64(input.dt);
    for _ in 0..3 {
        match sys.step(&mut BruteForce, dt) {
            Ok(rep) => {
                for v in [
                    rep.energy,
                    rep.p_xy,
                    rep.pressure,
                    rep.gamma_dot,
                    rep.sum_f2,
                    rep.heun_error,
                ] {
                    assert!(v.is_finite(), "non-finite observable {rep:?}");
                }
                assert!(sys.geometry().gamma().is_finite());
                for (&xi, &yi) in sys.x().iter().zip(sys.y()) {
                    assert!(xi.is_finite() && yi.is_finite(), "non-finite position");
                    assert!(
                        xi >= S::zero() && xi < g.lx() && yi >= S::zero() && yi < g.ly(),
                        "position left the box"
                    );
                }
            }
            Err(_) => break,
        }
    }
    if let Ok(st) = sys.stiffness(&mut BruteForce, 20) {
        assert!(!st.lambda_max.is_nan(), "NaN stiffness");
    }
}

/// True if some pair's y separation is an exact half box, where the two
/// minimum-image conventions (floor and round-to-even) pick different images
/// and so different sheared x separations.
fn half_box_ties<S: Scalar, B: AsRef<[S]> + AsMut<[S]>>(sys: &System<S, B>) -> bool {
    let ly = sys.geometry().ly().to_f64();
    let y = sys.y();
    (0..y.len()).any(|i| {
        (0..i).any(|j| {
            let d = (y[i].to_f64() - y[j].to_f64()).abs();
            d == 0.5 * ly || d == 1.5 * ly
        })
    })
}
