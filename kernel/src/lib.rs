//! # shearjam-kernel
//!
//! The `no_std`, allocation-free core of shearjam: 2D bidisperse soft disks
//! (Olsson & Teitel, PRL 99, 178001 (2007)) under Lees-Edwards shear at fixed
//! stress or fixed strain rate, integrated by Heun's method.
//!
//! - [`Scalar`]: one code path for `f64`, `f32` and the fixed-point [`Fix`].
//! - [`LeesEdwards`]: reduced-coordinate geometry, the strain remap and the
//!   exact total strain.
//! - [`Neighbours`]: [`CellList`] (fixed capacity, correct at any strain),
//!   [`VerletList`] (a skin list built from cells, rebuilt only when needed),
//!   [`RowList`] (a Verlet list whose force loop is two passes that a caller
//!   may split over threads with the same bits: [`two_pass`]) and
//!   [`BruteForce`].
//! - [`System`]: forces, energy, pressure, shear stress, contacts,
//!   `d2U/dgamma2` ([`System::measure`]), the step ([`System::step_with`]:
//!   Heun, or the ROS2 W-method with the strain implicit, see
//!   [`Integrator`]) and the [`System::stiffness_for`] estimate that bounds
//!   a stable time step.
//! - [`Implicit`]: a fully linearly implicit ROS2 step (the whole Jacobian,
//!   its stages solved by conjugate gradients) with embedded-error step
//!   control, for small stress ([`System::step_implicit`]).
//! - [`Fire`]: FIRE 2.0 energy minimisation on the same forces, the strain
//!   optionally free, with stopping rules that work at jamming energies
//!   ([`Stop`]); [`System::rattlers`] finds the particles that carry no load.
//!
//! The modules read bottom-up: scalar, geometry, potential, forces (what an
//! evaluation produces), neighbour structures, model and state, integrator,
//! stiffness. Errors are per operation: [`ConfigError`], [`CapacityError`],
//! [`StepError`], and their union [`KernelError`].
//!
//! ```
//! use shearjam_kernel::{
//!     bidisperse_disk_area, bidisperse_radii, box_for_density, random_positions,
//!     CellList, LeesEdwards, Params, System, WORK_PER_PARTICLE,
//! };
//! use rand_pcg::Pcg64;
//! use rand_core::SeedableRng;
//!
//! const N: usize = 64;
//! let (lx, ly) = box_for_density(bidisperse_disk_area(N), 0.80, 1.0);
//! let geom = LeesEdwards::new(lx, ly, 0.0).unwrap();
//! let (mut x, mut y, mut r) = ([0.0f64; N], [0.0f64; N], [0.0f64; N]);
//! random_positions(&mut Pcg64::seed_from_u64(1), &geom, &mut x, &mut y);
//! bidisperse_radii(&mut r);
//! let mut work = [0.0f64; WORK_PER_PARTICLE * N];
//! // Any storage that derefs to a slice works: arrays, `Vec`s, `&mut [S]`.
//! let (x, y, r, work) = (&mut x[..], &mut y[..], &mut r[..], &mut work[..]);
//! let mut sys = System::new(geom, Params::stress(1e-3), x, y, r, work).unwrap();
//! let mut cells: CellList<64, 16> = CellList::new();
//! let dt = 0.5 * sys.stiffness(&mut cells, 50).unwrap().stable_dt().min(0.1);
//! for _ in 0..100 {
//!     let report = sys.step(&mut cells, dt).unwrap();
//!     assert!(report.energy.is_finite());
//! }
//! assert!(sys.geometry().total_strain() > 0.0);
//! ```
#![no_std]
#![deny(unsafe_code)]
#![deny(missing_docs)]
// Range checks are written `!(v > 0.0)` on purpose: NaN must fail them.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

#[cfg(feature = "std")]
extern crate std;

mod error;
mod fire;
mod forces;
mod geometry;
mod implicit;
mod init;
mod integrator;
mod model;
mod neighbours;
mod potential;
mod rattlers;
mod scalar;
mod state;
mod stiffness;

pub use error::{CapacityError, ConfigError, KernelError, StepError};
pub use fire::{Fire, FireParams, FireReport, Stop, StopReason, FIRE_WORK_PER_PARTICLE};
pub use forces::{ForceField, Measurement, LANES, TILE};
pub use geometry::{
    box_for_density, min_side, periodic_difference, periodic_difference_f64, wrap_into_box,
    wrap_periodic, LeesEdwards,
};
pub use implicit::{
    Implicit, ImplicitParams, ImplicitReport, IMPLICIT_COEFFS_PER_CONTACT,
    IMPLICIT_INDICES_PER_CONTACT, IMPLICIT_WORK_EXTRA, IMPLICIT_WORK_PER_PARTICLE,
};
pub use init::{bidisperse_disk_area, bidisperse_radii, random_positions, uniform01};
pub use integrator::{Integrator, StepReport, ROS2_GAMMA};
pub use model::{min_radius, Ensemble, Params};
pub use neighbours::{
    finish_tiles, tile_of, two_pass, two_pass_then, BruteForce, CellList, Configuration, Finish,
    Finishing, Forces, Neighbours, NoFinish, RowList, Rows, TileSums, VerletList, ROW,
};
pub use potential::{pair_terms, PairTerms, Potential, Species};
pub use rattlers::{Rattlers, MIN_CONTACTS};
pub use scalar::{Fix, Scalar};
pub use state::{System, WORK_PER_PARTICLE};
pub use stiffness::Stiffness;

/// The README's Rust examples, compiled and run as doc tests.
#[cfg(doctest)]
#[doc = include_str!("../../README.md")]
pub struct ReadmeDoctests;

/// The embedding guide's Rust examples (`docs/embedding.md`), compiled and
/// run as doc tests.
#[cfg(doctest)]
#[doc = include_str!("../../docs/embedding.md")]
pub struct EmbeddingDoctests;
