//! The kernel's errors: small, `Copy`, and specific enough to act on.
//!
//! Each operation returns only the errors it can produce: building a box or a
//! system fails with a [`ConfigError`], a neighbour structure that cannot hold
//! a configuration with a [`CapacityError`], a step with a [`StepError`]
//! (which wraps a capacity error, since a step rebuilds its neighbours).
//! [`KernelError`] is the union, for a host that handles them all in one
//! place. Every error names what was wrong and, where there is one, the limit
//! that was exceeded, so a host can print a one-line reason or pick a bigger
//! capacity. All are `#[non_exhaustive]`: match them with a wildcard arm.

use core::fmt;

/// Why a box, a parameter set or a system was refused.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum ConfigError {
    /// A parameter is outside its accepted range `[min, max]`.
    BadParameter {
        /// Parameter name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// Smallest accepted value (exclusive where zero means "positive").
        min: f64,
        /// Largest accepted value.
        max: f64,
    },
    /// Arrays that must have one entry per particle have different lengths.
    LengthMismatch {
        /// Which array.
        what: &'static str,
        /// Its required length.
        expected: usize,
        /// Its actual length.
        got: usize,
    },
    /// A system needs at least one particle.
    NoParticles,
    /// More particles than a system can index (`u32`).
    TooManyParticles {
        /// Particles given.
        n: usize,
        /// The largest supported count.
        capacity: usize,
    },
    /// A particle coordinate or radius is NaN, infinite, or outside the box.
    BadParticle {
        /// Which quantity ("x", "y" or "radius").
        what: &'static str,
        /// Particle index.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// The box is too small for the interaction range: a pair could meet two
    /// periodic images. Both sides must exceed twice the largest cut-off.
    BoxTooSmall {
        /// The shorter side of the box.
        side: f64,
        /// The smallest side that is accepted (`2 x` the cut-off).
        required: f64,
    },
}

/// Why a neighbour structure cannot hold a configuration. The structure is
/// left empty (it offers no pairs) until a rebuild succeeds; a host can grow
/// the storage and try again.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum CapacityError {
    /// A cell of the cell list would hold more particles than its capacity.
    CellFull {
        /// The cell's index.
        cell: usize,
        /// The per-cell capacity (the `CELL_CAP` const generic).
        capacity: usize,
    },
    /// The box needs more cells than the structure can hold.
    TooManyCells {
        /// Cells the box needs at this cut-off.
        needed: usize,
        /// The capacity.
        capacity: usize,
    },
    /// More particles than the neighbour structure can index.
    TooManyParticles {
        /// Particles in the system.
        n: usize,
        /// The largest supported count.
        capacity: usize,
    },
    /// A neighbour list would hold more pairs than its capacity.
    TooManyPairs {
        /// The pair capacity.
        capacity: usize,
    },
}

/// Why a step (or a stiffness estimate) was refused. The state is unchanged.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum StepError {
    /// The time step is not positive and finite.
    BadTimeStep {
        /// The time step given.
        dt: f64,
    },
    /// A stage would move a particle or the strain by more than a quarter
    /// box, or produced a non-finite value: the time step is far too large.
    TooLarge {
        /// The time step tried.
        dt: f64,
        /// The largest displacement (or strain change) it would have made.
        displacement: f64,
    },
    /// The neighbour structure could not hold the configuration.
    Capacity(CapacityError),
    /// An error-controlled step found no step length whose error estimate
    /// met its tolerance (within its smallest step or its number of tries).
    NotConverged {
        /// The last step length tried.
        dt: f64,
        /// Its error estimate (infinite where the linear solver failed).
        error: f64,
        /// The tolerance.
        tolerance: f64,
    },
}

/// Any of the kernel's errors.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum KernelError {
    /// A refused configuration.
    Config(ConfigError),
    /// A neighbour structure that is too small.
    Capacity(CapacityError),
    /// A refused step.
    Step(StepError),
}

impl From<CapacityError> for StepError {
    fn from(e: CapacityError) -> Self {
        StepError::Capacity(e)
    }
}
impl From<ConfigError> for KernelError {
    fn from(e: ConfigError) -> Self {
        KernelError::Config(e)
    }
}
impl From<CapacityError> for KernelError {
    fn from(e: CapacityError) -> Self {
        KernelError::Capacity(e)
    }
}
impl From<StepError> for KernelError {
    fn from(e: StepError) -> Self {
        match e {
            StepError::Capacity(c) => KernelError::Capacity(c),
            other => KernelError::Step(other),
        }
    }
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            ConfigError::BadParameter {
                name,
                value,
                min,
                max,
            } => write!(f, "{name} = {value:e} is outside the accepted range ({min:e}, {max:e})"),
            ConfigError::LengthMismatch {
                what,
                expected,
                got,
            } => write!(f, "{what} has {got} entries, expected {expected}"),
            ConfigError::NoParticles => write!(f, "a system needs at least one particle"),
            ConfigError::TooManyParticles { n, capacity } => {
                write!(f, "{n} particles exceed the system's limit of {capacity}")
            }
            ConfigError::BadParticle {
                what: "radius",
                index,
                value,
            } => write!(
                f,
                "particle {index}: radius = {value:e} must be finite, at least 1e-6 (about 5.6e-3 for fixed point) and below the box side"
            ),
            ConfigError::BadParticle { what, index, value } => write!(
                f,
                "particle {index}: {what} = {value:e} is not finite or not inside the box [0, L)"
            ),
            ConfigError::BoxTooSmall { side, required } => write!(
                f,
                "box side {side:e} is too small for the interaction range: both sides must exceed {required:e} (twice the cut-off)"
            ),
        }
    }
}

impl fmt::Display for CapacityError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            CapacityError::CellFull { cell, capacity } => write!(
                f,
                "cell {cell} holds more than its capacity of {capacity} particles (raise CELL_CAP)"
            ),
            CapacityError::TooManyCells { needed, capacity } => write!(
                f,
                "the box needs {needed} cells but the neighbour structure holds {capacity} (give it more storage)"
            ),
            CapacityError::TooManyParticles { n, capacity } => write!(
                f,
                "{n} particles exceed the neighbour structure's limit of {capacity}"
            ),
            CapacityError::TooManyPairs { capacity } => write!(
                f,
                "the neighbour list needs more than its capacity of {capacity} pairs"
            ),
        }
    }
}

impl fmt::Display for StepError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            StepError::BadTimeStep { dt } => write!(
                f,
                "dt = {dt:e} is outside the accepted range (0e0, inf)"
            ),
            StepError::TooLarge { dt, displacement } => write!(
                f,
                "dt = {dt:e} moves by {displacement:e} in one step (more than a quarter box, or not finite): the step is far too large"
            ),
            StepError::Capacity(e) => e.fmt(f),
            StepError::NotConverged {
                dt,
                error,
                tolerance,
            } => write!(
                f,
                "no step met the tolerance {tolerance:e}: the last try, dt = {dt:e}, had an error estimate of {error:e}"
            ),
        }
    }
}

impl fmt::Display for KernelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            KernelError::Config(e) => e.fmt(f),
            KernelError::Capacity(e) => e.fmt(f),
            KernelError::Step(e) => e.fmt(f),
        }
    }
}

impl core::error::Error for ConfigError {}
impl core::error::Error for CapacityError {}
impl core::error::Error for StepError {}
impl core::error::Error for KernelError {}
