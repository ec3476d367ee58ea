//! # lekit: Lees-Edwards invariants for any sheared-particle simulator
//!
//! A reusable test kit: proptest strategies that generate sheared
//! configurations ([`strategy`]), a small trait any simulator implements
//! ([`ShearedSim`]), and checks of what Lees-Edwards boundary conditions
//! must satisfy whatever the code ([`checks`]):
//!
//! | invariant | check |
//! | --- | --- |
//! | affine flow with no contacts | [`checks::affine_flow`] |
//! | forces sum to zero | [`checks::force_balance`] |
//! | the remap changes no lab separation, force or energy | [`checks::remap_invariance`] |
//! | the neighbour structure finds exactly the brute-force contacts | [`checks::brute_force_pairs`] |
//! | `p_xy = (1/A) dU/dgamma` and `P = -dU/dA` | [`checks::shear_stress`], [`checks::pressure`] |
//! | the power balance over a run | [`checks::power_balance`] |
//!
//! Each check returns `Err(`[`Violation`]`)` naming the invariant and what
//! broke it, so a failing property says which promise the code broke.
//!
//! ## Conventions
//!
//! - A box `Lx x Ly`, sheared along x with the velocity gradient along y; the
//!   working strain `gamma` is the tilt: the image of a particle one period
//!   up is shifted by `gamma Ly` along x.
//! - A [`Config`] gives *reduced* coordinates `(x, y)` in `[0, Lx) x [0, Ly)`
//!   whose lab positions are `(x + gamma y, y)`; a code that stores lab
//!   positions converts with [`Config::lab_positions`].
//! - Contacts are pairs closer than the sum of their radii; the pair
//!   potential is the simulator's own (the checks compare the simulator
//!   with itself and with geometry, never with a formula for the energy).
//! - The dynamics of [`checks::power_balance`] and [`checks::affine_flow`] is
//!   overdamped: the lab velocity is `gamma-dot y x^ + D F_i` with mobility
//!   [`Config::mobility`].
//!
//! The kit has one dependency, `proptest`; everything is in `f64`, and a
//! simulator in another precision states its [`Resolution`], from which each
//! check's tolerance follows.

// Checks are written `!(err <= tol)` on purpose: NaN must fail them.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod checks;
pub mod reference;
pub mod strategy;

use std::fmt;

/// How the shear is driven in a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Drive {
    /// A fixed strain rate `dgamma/dt`.
    Rate(f64),
    /// A fixed shear stress sigma, the strain dynamical with strain mobility
    /// 1: `dgamma/dt = Lx Ly sigma - dU/dgamma`.
    Stress(f64),
}

/// A sheared configuration, as the strategies generate it.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    /// Side along the flow.
    pub lx: f64,
    /// Side along the gradient.
    pub ly: f64,
    /// Working strain (any value; a code may remap it at construction).
    pub gamma: f64,
    /// Reduced x coordinates in `[0, Lx)`.
    pub x: Vec<f64>,
    /// Reduced y coordinates (= lab y) in `[0, Ly)`.
    pub y: Vec<f64>,
    /// Radii (positive; both sides exceed four times the largest).
    pub radius: Vec<f64>,
    /// The drive of a run.
    pub drive: Drive,
    /// Particle mobility `D` (lab non-affine velocity `D F`).
    pub mobility: f64,
}

impl Config {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.x.len()
    }
    /// True without particles.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
    /// Area `Lx Ly`.
    pub fn area(&self) -> f64 {
        self.lx * self.ly
    }
    /// Lab positions `(x + gamma y, y)` (not wrapped).
    pub fn lab_positions(&self) -> Vec<[f64; 2]> {
        self.x
            .iter()
            .zip(&self.y)
            .map(|(&x, &y)| [x + self.gamma * y, y])
            .collect()
    }
    /// The same particles at another working strain (an affine shear of
    /// the lab positions by `gamma - self.gamma`).
    pub fn at_strain(&self, gamma: f64) -> Config {
        Config {
            gamma,
            ..self.clone()
        }
    }
    /// The same configuration dilated by `scale` (box, coordinates; not the
    /// radii).
    pub fn dilated(&self, scale: f64) -> Config {
        let clamp = |v: f64, l: f64| if v < l { v } else { 0.0 };
        let (lx, ly) = (self.lx * scale, self.ly * scale);
        Config {
            lx,
            ly,
            x: self.x.iter().map(|&v| clamp(v * scale, lx)).collect(),
            y: self.y.iter().map(|&v| clamp(v * scale, ly)).collect(),
            ..self.clone()
        }
    }
    /// The same configuration with another drive.
    pub fn driven(&self, drive: Drive) -> Config {
        Config {
            drive,
            ..self.clone()
        }
    }
}

/// One force evaluation of a simulator's current state.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Evaluation {
    /// Lab-frame force on each particle.
    pub forces: Vec<[f64; 2]>,
    /// Total energy `U`.
    pub energy: f64,
    /// `dU/dgamma` at fixed reduced coordinates (affine shear); the shear
    /// stress is this over the area.
    pub du_dgamma: f64,
    /// The virial pressure `(1/2A) sum_pairs (-V'(r)) r`.
    pub pressure: f64,
    /// The contacts the simulator's neighbour structure found: pairs
    /// `(i, j)`, `i < j`, closer than `radius[i] + radius[j]`, in any order.
    pub contacts: Vec<(usize, usize)>,
}

/// The resolution of a simulator's arithmetic, from which the checks'
/// tolerances follow: a relative part (machine epsilon of a float type) and
/// an absolute part (the resolution of a fixed-point type, for values of
/// order one).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Resolution {
    /// Relative rounding of one operation (`f64::EPSILON` for `f64`).
    pub relative: f64,
    /// Absolute rounding of one operation (0 for floats).
    pub absolute: f64,
}

impl Resolution {
    /// `f64`.
    pub const F64: Resolution = Resolution {
        relative: f64::EPSILON,
        absolute: 0.0,
    };
    /// `f32`.
    pub const F32: Resolution = Resolution {
        relative: f32::EPSILON as f64,
        absolute: 0.0,
    };
    /// A fixed-point type with absolute resolution `delta`.
    pub const fn fixed(delta: f64) -> Resolution {
        Resolution {
            relative: 0.0,
            absolute: delta,
        }
    }
    /// The larger of the two parts: the step a value of order one can miss.
    pub fn unit(&self) -> f64 {
        self.relative.max(self.absolute)
    }
}

/// What a simulator provides to be checked. Everything is `f64` at this
/// interface; a simulator in another precision converts and states its
/// [`Resolution`].
pub trait ShearedSim: Sized {
    /// Builds the simulator, with its own storage and neighbour structure,
    /// for a configuration (reduced coordinates, strain, radii, drive,
    /// mobility).
    ///
    /// # Errors
    /// A reason, if the simulator cannot take this configuration; the checks
    /// report it as a violation of the invariant they were checking.
    fn from_config(config: &Config) -> Result<Self, String>;
    /// The box sides `(Lx, Ly)`.
    fn sides(&self) -> (f64, f64);
    /// The working strain (the box tilt).
    fn strain(&self) -> f64;
    /// The total strain since construction plus the initial strain
    /// (remaps included).
    fn total_strain(&self) -> f64;
    /// Lab positions of the particles (any periodic image).
    fn lab_positions(&self) -> Vec<[f64; 2]>;
    /// Radii.
    fn radii(&self) -> Vec<f64>;
    /// Evaluates forces, energy, `dU/dgamma`, pressure and contacts of the
    /// current state, through the simulator's own neighbour structure.
    ///
    /// # Errors
    /// A reason, if the evaluation failed.
    fn evaluate(&mut self) -> Result<Evaluation, String>;
    /// Advances the state by `dt` under the configuration's drive.
    ///
    /// # Errors
    /// A reason, if the step failed.
    fn step(&mut self, dt: f64) -> Result<(), String>;
    /// Applies one strain remap, `gamma -> gamma - Lx/Ly` for `gamma >= 0`
    /// and `gamma + Lx/Ly` otherwise, with whatever the simulator does to its
    /// coordinates: the physical state must not change.
    ///
    /// # Errors
    /// A reason, if the simulator cannot remap.
    fn remap(&mut self) -> Result<(), String>;
    /// The resolution of the simulator's arithmetic. Default: `f64`.
    fn resolution(&self) -> Resolution {
        Resolution::F64
    }
}

/// The invariants the kit checks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Invariant {
    /// Without contacts every particle moves with the affine flow and the
    /// strain advances at the imposed rate.
    AffineFlow,
    /// The forces sum to zero (Newton's third law).
    ForceBalance,
    /// A remap changes no lab separation, force or energy.
    RemapInvariance,
    /// The neighbour structure finds exactly the brute-force contacts.
    BruteForcePairs,
    /// `dU/dgamma` equals the finite difference of the energy along an
    /// affine shear.
    ShearStress,
    /// The virial pressure equals `-dU/dA` under a dilation.
    Pressure,
    /// `U(T) - U(0)` equals the work of the drive minus the dissipation.
    PowerBalance,
}

impl Invariant {
    /// Its name in messages.
    pub fn name(self) -> &'static str {
        match self {
            Invariant::AffineFlow => "affine flow without contacts",
            Invariant::ForceBalance => "forces sum to zero",
            Invariant::RemapInvariance => "remap invariance",
            Invariant::BruteForcePairs => "brute-force pairs",
            Invariant::ShearStress => "shear stress = dU/dgamma",
            Invariant::Pressure => "pressure = -dU/dA",
            Invariant::PowerBalance => "power balance",
        }
    }
}

impl fmt::Display for Invariant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A broken invariant: which one, and what broke it.
#[derive(Clone, Debug, PartialEq)]
pub struct Violation {
    /// The invariant.
    pub invariant: Invariant,
    /// What was found.
    pub detail: String,
}

impl Violation {
    pub(crate) fn new(invariant: Invariant, detail: impl Into<String>) -> Self {
        Self {
            invariant,
            detail: detail.into(),
        }
    }
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "Lees-Edwards invariant `{}` violated: {}",
            self.invariant, self.detail
        )
    }
}

impl std::error::Error for Violation {}
