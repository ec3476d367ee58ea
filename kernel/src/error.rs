//! The kernel's one error type: small, `Copy`, and specific enough to act on.
//!
//! Every error names what was wrong and, where there is one, the limit that was
//! exceeded, so a host can print a one-line reason or pick a bigger capacity.

use core::fmt;

/// Why the kernel refused a configuration or a step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum KernelError {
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
    /// A cell of the cell list would hold more particles than its capacity.
    CellFull {
        /// The cell's index.
        cell: usize,
        /// The per-cell capacity (the `CELL_CAP` const generic).
        capacity: usize,
    },
    /// The box needs more cells than the cell list can hold.
    TooManyCells {
        /// Cells the box needs at this cut-off.
        needed: usize,
        /// The capacity (the `MAX_CELLS` const generic).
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
    /// A step would move a particle or the strain by more than a quarter box
    /// or produced a non-finite value: the time step is far too large.
    StepTooLarge {
        /// The time step tried.
        dt: f64,
        /// The largest displacement (or strain change) it would have made.
        displacement: f64,
    },
}

impl fmt::Display for KernelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            KernelError::BadParameter {
                name,
                value,
                min,
                max,
            } => write!(f, "{name} = {value:e} is outside the accepted range ({min:e}, {max:e})"),
            KernelError::LengthMismatch {
                what,
                expected,
                got,
            } => write!(f, "{what} has {got} entries, expected {expected}"),
            KernelError::NoParticles => write!(f, "a system needs at least one particle"),
            KernelError::BadParticle {
                what: "radius",
                index,
                value,
            } => write!(
                f,
                "particle {index}: radius = {value:e} must be finite, at least 1e-6 (about 5.6e-3 for fixed point) and below the box side"
            ),
            KernelError::BadParticle { what, index, value } => write!(
                f,
                "particle {index}: {what} = {value:e} is not finite or not inside the box [0, L)"
            ),
            KernelError::BoxTooSmall { side, required } => write!(
                f,
                "box side {side:e} is too small for the interaction range: both sides must exceed {required:e} (twice the cut-off)"
            ),
            KernelError::CellFull { cell, capacity } => write!(
                f,
                "cell {cell} holds more than its capacity of {capacity} particles (raise CELL_CAP)"
            ),
            KernelError::TooManyCells { needed, capacity } => write!(
                f,
                "the box needs {needed} cells but the cell list holds {capacity} (raise MAX_CELLS)"
            ),
            KernelError::TooManyParticles { n, capacity } => write!(
                f,
                "{n} particles exceed the neighbour structure's limit of {capacity}"
            ),
            KernelError::TooManyPairs { capacity } => write!(
                f,
                "the neighbour list needs more than its capacity of {capacity} pairs"
            ),
            KernelError::StepTooLarge { dt, displacement } => write!(
                f,
                "dt = {dt:e} moves by {displacement:e} in one step (more than a quarter box, or not finite): the step is far too large"
            ),
        }
    }
}

impl core::error::Error for KernelError {}
