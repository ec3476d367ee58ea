//! The Heun step compiled for the best vector instructions this CPU has,
//! picked at run time, so one binary is fast on a new machine and still runs
//! on an old one.
//!
//! The kernel's step and force loop are `#[inline(always)]`: here they are
//! inlined into functions compiled with AVX-512 or AVX2 enabled, and the
//! compiler vectorises them for that width. The arithmetic is the same on
//! every path (Rust never fuses a multiply and an add on its own, and the
//! kernel's sums run in fixed lanes), so the paths give the same bits; the
//! tests check that.
//!
//! `SHEARJAM_ISA=baseline|avx2|avx512` caps the choice (for comparisons).

use shearjam_kernel::{
    CapacityError, Configuration, Finish, Finishing, ForceField, Forces, Implicit, ImplicitReport,
    Integrator, Measurement, Neighbours, Rows, Scalar, StepError, StepReport, Stiffness, System,
    TileSums, VerletList, TILE,
};

/// The implicit step's controller and storage as the host keeps them.
pub type HostImplicit<S> = Implicit<S, Vec<S>, Vec<u32>>;
use std::sync::OnceLock;

/// An instruction-set level the step is compiled for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Isa {
    /// The target's baseline (SSE2 on x86-64).
    Baseline,
    /// AVX2 and FMA (x86-64-v3).
    Avx2,
    /// AVX-512 F/VL/DQ/BW/CD (x86-64-v4).
    Avx512,
}

impl Isa {
    /// Its name, as `SHEARJAM_ISA` takes it.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Baseline => "baseline",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
        }
    }
}

/// What this CPU supports.
pub fn detected() -> Isa {
    #[cfg(target_arch = "x86_64")]
    {
        if is_x86_feature_detected!("avx512f")
            && is_x86_feature_detected!("avx512vl")
            && is_x86_feature_detected!("avx512dq")
            && is_x86_feature_detected!("avx512bw")
            && is_x86_feature_detected!("avx512cd")
            && is_x86_feature_detected!("avx2")
            && is_x86_feature_detected!("fma")
        {
            return Isa::Avx512;
        }
        if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
            return Isa::Avx2;
        }
    }
    Isa::Baseline
}

/// The level in use: what the CPU supports, capped by `SHEARJAM_ISA`.
pub fn level() -> Isa {
    static LEVEL: OnceLock<Isa> = OnceLock::new();
    *LEVEL.get_or_init(|| {
        let cap = match std::env::var("SHEARJAM_ISA").as_deref() {
            Ok("baseline") => Isa::Baseline,
            Ok("avx2") => Isa::Avx2,
            _ => Isa::Avx512,
        };
        detected().min(cap)
    })
}

/// The level in use, in words.
pub fn isa() -> String {
    format!("step compiled for {}", level().name())
}

/// Defines `$name`, which runs `$call` (a kernel method that is
/// `#[inline(always)]`) compiled for the given level, with one
/// `#[target_feature]` function per level: the kernel code inlines into
/// each. (A closure passed to one such function would not be guaranteed to
/// inline, and then runs at the baseline.)
macro_rules! dispatched {
    ($(#[$doc:meta])* $name:ident<$($g:ident: $b:path),*>($($arg:ident: $ty:ty),*) -> $ret:ty = $call:expr) => {
        $(#[$doc])*
        pub fn $name<$($g: $b),*>(isa: Isa, $($arg: $ty),*) -> $ret {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512vl,avx512dq,avx512bw,avx512cd,avx2,fma,bmi1,bmi2")]
                fn avx512<$($g: $b),*>($($arg: $ty),*) -> $ret {
                    $call
                }
                #[target_feature(enable = "avx2,fma,bmi1,bmi2")]
                fn avx2<$($g: $b),*>($($arg: $ty),*) -> $ret {
                    $call
                }
                let isa = isa.min(detected());
                if isa == Isa::Avx512 {
                    // SAFETY: the CPU has these features (checked by `detected`).
                    return unsafe { avx512($($arg),*) };
                }
                if isa == Isa::Avx2 {
                    // SAFETY: as above.
                    return unsafe { avx2($($arg),*) };
                }
            }
            let _ = isa;
            $call
        }
    };
}

dispatched! {
    /// [`System::step_with`] compiled for `isa` (the baseline where the CPU lacks it).
    ///
    /// # Errors
    /// As [`System::step_with`].
    step_at<S: Scalar, N: Neighbours<S>>(sys: &mut System<S, Vec<S>>, nb: &mut N, dt: S, method: Integrator)
        -> Result<StepReport<S>, StepError> = sys.step_with(nb, dt, method)
}

dispatched! {
    /// [`System::step_tracking`] compiled for `isa`.
    ///
    /// # Errors
    /// As [`System::step_tracking`].
    step_tracking_at<S: Scalar, N: Neighbours<S>>(sys: &mut System<S, Vec<S>>, nb: &mut N, dt: S, method: Integrator, image_x: &mut [i32], image_y: &mut [i32])
        -> Result<StepReport<S>, StepError> = sys.step_tracking(nb, dt, method, image_x, image_y)
}

dispatched! {
    /// [`System::step_implicit_tracking`] compiled for `isa`.
    ///
    /// # Errors
    /// As [`System::step_implicit_tracking`].
    step_implicit_at<S: Scalar, N: Neighbours<S>>(sys: &mut System<S, Vec<S>>, nb: &mut N, ctl: &mut HostImplicit<S>, image_x: &mut [i32], image_y: &mut [i32])
        -> Result<ImplicitReport<S>, StepError> = sys.step_implicit_tracking(nb, ctl, image_x, image_y)
}

/// [`System::step_implicit_tracking`] (one accepted error-controlled
/// implicit step, counting periodic images) at [`level`].
///
/// # Errors
/// As [`System::step_implicit_tracking`].
#[inline]
pub fn step_implicit<S: Scalar, N: Neighbours<S>>(
    sys: &mut System<S, Vec<S>>,
    nb: &mut N,
    ctl: &mut HostImplicit<S>,
    image_x: &mut [i32],
    image_y: &mut [i32],
) -> Result<ImplicitReport<S>, StepError> {
    step_implicit_at(level(), sys, nb, ctl, image_x, image_y)
}

dispatched! {
    /// [`System::measure`] compiled for `isa`.
    ///
    /// # Errors
    /// As [`System::measure`].
    measure_at<S: Scalar, N: Neighbours<S>>(sys: &mut System<S, Vec<S>>, nb: &mut N)
        -> Result<Measurement<S>, CapacityError> = sys.measure(nb)
}

dispatched! {
    /// [`System::stiffness_for`] compiled for `isa`.
    ///
    /// # Errors
    /// As [`System::stiffness_for`].
    stiffness_at<S: Scalar, N: Neighbours<S>>(sys: &mut System<S, Vec<S>>, nb: &mut N, max_iterations: u32, method: Integrator)
        -> Result<Stiffness, CapacityError> = sys.stiffness_for(nb, max_iterations, method)
}

/// [`System::step_with`] at [`level`].
///
/// # Errors
/// As [`System::step_with`].
#[inline]
pub fn step<S: Scalar, N: Neighbours<S>>(
    sys: &mut System<S, Vec<S>>,
    nb: &mut N,
    dt: S,
    method: Integrator,
) -> Result<StepReport<S>, StepError> {
    step_at(level(), sys, nb, dt, method)
}

/// [`System::step_tracking`] (the step, counting periodic images) at
/// [`level`].
///
/// # Errors
/// As [`System::step_tracking`].
#[inline]
pub fn step_tracking<S: Scalar, N: Neighbours<S>>(
    sys: &mut System<S, Vec<S>>,
    nb: &mut N,
    dt: S,
    method: Integrator,
    image_x: &mut [i32],
    image_y: &mut [i32],
) -> Result<StepReport<S>, StepError> {
    step_tracking_at(level(), sys, nb, dt, method, image_x, image_y)
}

/// [`System::measure`] (one force evaluation with every observable) at
/// [`level`].
///
/// # Errors
/// As [`System::measure`].
pub fn measure<S: Scalar, N: Neighbours<S>>(
    sys: &mut System<S, Vec<S>>,
    nb: &mut N,
) -> Result<Measurement<S>, CapacityError> {
    measure_at(level(), sys, nb)
}

/// [`System::stiffness_for`] at [`level`].
///
/// # Errors
/// As [`System::stiffness_for`].
pub fn stiffness<S: Scalar, N: Neighbours<S>>(
    sys: &mut System<S, Vec<S>>,
    nb: &mut N,
    max_iterations: u32,
    method: Integrator,
) -> Result<Stiffness, CapacityError> {
    stiffness_at(level(), sys, nb, max_iterations, method)
}

dispatched! {
    /// [`VerletList::pair_forces`] compiled for `isa`: one tile of the pair
    /// pass shared among threads.
    pair_tile_at<S: Scalar>(list: &VerletList<S, Vec<S>, Vec<u32>>, at: Configuration<'_, S>, field: &ForceField<S>, pairs: std::ops::Range<usize>, pair_forces: Forces<'_, S>)
        -> TileSums<S> = list.pair_forces(at, field, pairs, pair_forces)
}

dispatched! {
    /// [`Rows::gather_tile`] (on the tile's forces, zeroed first) then
    /// [`Finish::tile`] compiled for `isa`: one tile of the gather shared
    /// among threads, and the step's work on the forces it made (`forces`
    /// and `then`'s arrays: the tile's stretches).
    gather_tile_at<S: Scalar, F: Finish<S>>(rows: &Rows<S, Vec<S>, Vec<u32>>, t: usize, forces: Forces<'_, S>, then: Finishing<'_, S, F>)
        -> F::Part = {
            let (Forces { fx, fy }, Finishing { finish, a, b }) = (forces, then);
            fx.fill(S::zero());
            fy.fill(S::zero());
            rows.gather_tile(t, fx, fy);
            finish.tile(t * TILE, fx, fy, a, b)
        }
}
