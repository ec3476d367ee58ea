//! Bad geometry, bad input and exhausted capacities give their error values,
//! never a panic or a silently dropped particle.

use shearjam_kernel::{
    CapacityError, CellList, ConfigError, LeesEdwards, Neighbours, Params, StepError, System,
    WORK_PER_PARTICLE,
};
use shearjam_tests::{random_system, Cells};

fn sys_with(
    l: f64,
    x: Vec<f64>,
    y: Vec<f64>,
    r: Vec<f64>,
) -> Result<System<f64, Vec<f64>>, ConfigError> {
    let n = x.len();
    let geom = LeesEdwards::new(l, l, 0.0)?;
    System::new(
        geom,
        Params::default(),
        x,
        y,
        r,
        vec![0.0; WORK_PER_PARTICLE * n],
    )
}

#[test]
fn box_too_small_for_the_cutoff_is_rejected_with_the_limit() {
    // Two big disks: contact distance 1.4, so sides must exceed 2.8.
    let err = sys_with(2.7, vec![0.1, 1.0], vec![0.1, 1.0], vec![0.7, 0.7]).unwrap_err();
    match err {
        ConfigError::BoxTooSmall { side, required } => {
            assert_eq!(side, 2.7);
            assert!((required - 2.8).abs() < 1e-12);
        }
        e => panic!("expected BoxTooSmall, got {e:?}"),
    }
    assert!(err.to_string().contains("2.8e0"), "{err}");
    assert!(sys_with(2.81, vec![0.1, 1.0], vec![0.1, 1.0], vec![0.7, 0.7]).is_ok());
}

#[test]
fn bad_particles_and_lengths_are_named() {
    let e = sys_with(10.0, vec![0.1, f64::NAN], vec![0.1, 1.0], vec![0.5, 0.5]).unwrap_err();
    assert!(
        matches!(
            e,
            ConfigError::BadParticle {
                what: "x",
                index: 1,
                ..
            }
        ),
        "{e:?}"
    );
    let e = sys_with(10.0, vec![0.1, 1.0], vec![0.1, 10.0], vec![0.5, 0.5]).unwrap_err();
    assert!(
        matches!(
            e,
            ConfigError::BadParticle {
                what: "y",
                index: 1,
                ..
            }
        ),
        "{e:?}"
    );
    let e = sys_with(10.0, vec![0.1, 1.0], vec![0.1, 1.0], vec![0.5, -0.5]).unwrap_err();
    assert!(
        matches!(
            e,
            ConfigError::BadParticle {
                what: "radius",
                index: 1,
                ..
            }
        ),
        "{e:?}"
    );
    let e = sys_with(10.0, vec![0.1, 1.0], vec![0.1], vec![0.5, 0.5]).unwrap_err();
    assert!(
        matches!(
            e,
            ConfigError::LengthMismatch {
                what: "y",
                expected: 2,
                got: 1
            }
        ),
        "{e:?}"
    );
    let e = sys_with(10.0, vec![], vec![], vec![]).unwrap_err();
    assert_eq!(e, ConfigError::NoParticles);
    let e = LeesEdwards::new(-1.0, 1.0, 0.0).unwrap_err();
    assert!(
        matches!(e, ConfigError::BadParameter { name: "lx", .. }),
        "{e:?}"
    );
    let e = LeesEdwards::new(1.0, 1.0, f64::INFINITY).unwrap_err();
    assert!(
        matches!(e, ConfigError::BadParameter { name: "gamma", .. }),
        "{e:?}"
    );
}

#[test]
fn bad_parameters_and_time_steps_are_refused() {
    let mut sys = random_system::<f64>(32, 0.8, 0.0, 1, Params::default());
    let bad = Params {
        mobility: -1.0,
        ..Params::default()
    };
    let e = sys.set_params(bad).unwrap_err();
    assert!(
        matches!(
            e,
            ConfigError::BadParameter {
                name: "mobility",
                ..
            }
        ),
        "{e:?}"
    );
    let e = sys.set_params(Params::stress(f64::NAN)).unwrap_err();
    assert!(
        matches!(e, ConfigError::BadParameter { name: "sigma", .. }),
        "{e:?}"
    );
    let mut cells = Cells::new();
    for dt in [0.0, -0.1, f64::NAN, f64::INFINITY] {
        let e = sys.step(&mut cells, dt).unwrap_err();
        assert!(matches!(e, StepError::BadTimeStep { .. }), "{e:?}");
    }
    // A huge step is refused and leaves the state as it was.
    let (x0, g0) = (sys.x().to_vec(), sys.geometry().gamma());
    let e = sys.step(&mut cells, 1e6).unwrap_err();
    assert!(matches!(e, StepError::TooLarge { .. }), "{e:?}");
    assert_eq!(sys.x(), &x0[..]);
    assert_eq!(sys.geometry().gamma(), g0);
}

#[test]
fn a_full_cell_is_an_error_that_names_the_capacity() {
    let mut sys = random_system::<f64>(400, 0.84, 0.0, 2, Params::default());
    let mut tiny: CellList<4096, 2> = CellList::new();
    let e = sys.measure(&mut tiny).unwrap_err();
    assert!(
        matches!(e, CapacityError::CellFull { capacity: 2, .. }),
        "{e:?}"
    );
    assert!(e.to_string().contains("capacity of 2"), "{e}");
    let e = sys.step(&mut tiny, 0.01).unwrap_err();
    assert!(matches!(
        e,
        StepError::Capacity(CapacityError::CellFull { .. })
    ));
}

#[test]
fn too_many_cells_is_an_error_that_names_both_numbers() {
    let sys = random_system::<f64>(400, 0.84, 0.0, 2, Params::default());
    let mut few: CellList<16, 64> = CellList::new();
    let g = *sys.geometry();
    let e = few
        .rebuild(&g, sys.x(), sys.y(), sys.radius(), sys.cutoff())
        .unwrap_err();
    let side = (g.lx() / sys.cutoff()).floor() as usize;
    assert_eq!(
        e,
        CapacityError::TooManyCells {
            needed: side * side,
            capacity: 16
        }
    );
}
