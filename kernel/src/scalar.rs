//! The one scalar trait the kernel is generic over.
//!
//! Every piece of arithmetic in the kernel goes through [`Scalar`], so that one
//! code path serves `f64` (the host default), `f32` (faster, see the README for
//! where it is accurate enough) and [`Fix`] (`fixed::types::I32F32`, for targets
//! without a floating-point unit). Transcendental functions go through `libm`
//! for the floating types, so a host and an embedded target compute the same
//! bits; the fixed-point type uses the `fixed` crate's exact integer algorithms.

use core::fmt::Debug;
use core::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// The fixed-point scalar the kernel supports: 64 bits, 32 of them fractional
/// (range about ±2.1e9, resolution 2.3e-10).
pub type Fix = fixed::types::I32F32;

/// A real-number type the kernel can compute with.
///
/// Implemented for `f32`, `f64` and [`Fix`]. Conversions from `f64` saturate
/// (and map NaN to zero) for the fixed-point type, so no conversion panics;
/// validation rejects values outside [`Scalar::MAX_MAGNITUDE`] before they
/// reach the arithmetic.
pub trait Scalar:
    Copy
    + Send
    + Sync
    + PartialOrd
    + PartialEq
    + Debug
    + Default
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + 'static
{
    /// A short name of the type ("f64", "f32", "I32F32"), recorded in outputs.
    const NAME: &'static str;
    /// The largest magnitude that lengths, and products of two lengths, may
    /// reach without overflow. Validation bounds the box by its square root.
    const MAX_MAGNITUDE: f64;

    /// Zero.
    fn zero() -> Self;
    /// One.
    fn one() -> Self;
    /// The nearest representable value (saturating for fixed point, NaN -> 0).
    fn from_f64(v: f64) -> Self;
    /// The value as an `f64` (exact for all three types).
    fn to_f64(self) -> f64;
    /// The relative resolution: machine epsilon, or one unit in the last place.
    fn epsilon() -> Self;
    /// Square root (of a non-negative value).
    fn sqrt(self) -> Self;
    /// Largest integer not above the value.
    fn floor(self) -> Self;
    /// Absolute value.
    fn abs(self) -> Self;
    /// True unless NaN or infinite (always true for fixed point).
    fn is_finite(self) -> bool;

    /// The larger of two values (the first one if they compare unordered).
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        if other > self {
            other
        } else {
            self
        }
    }
    /// The smaller of two values (the first one if they compare unordered).
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        if other < self {
            other
        } else {
            self
        }
    }
    /// An integer as a scalar.
    #[inline(always)]
    fn from_usize(n: usize) -> Self {
        Self::from_f64(n as f64)
    }
    /// One half.
    #[inline(always)]
    fn half() -> Self {
        Self::from_f64(0.5)
    }

    /// The value wrapped into `[0, l)`, given `l > 0` and `inv_l = 1/l`.
    #[inline(always)]
    fn wrap_period(self, l: Self, inv_l: Self) -> Self {
        let mut w = self - l * (self * inv_l).floor();
        // Rounding can leave `w` equal to `l` (self slightly negative) or
        // just below zero.
        if w >= l {
            w -= l;
        }
        if w < Self::zero() {
            w = Self::zero();
        }
        // Far outside the box (|self| >> l/epsilon) the floor has lost all
        // precision; any point of the box is as good an answer as another.
        if !(w < l) {
            w = Self::zero();
        }
        w
    }

    /// Magnitudes below which [`Scalar::rint`] is exact (2^51 for `f64`,
    /// 2^22 for `f32`; unbounded for the fixed-point type).
    const RINT_EXACT: f64;

    /// The nearest integer (ties to even), exact for magnitudes below
    /// 2^51 (`f64`) or 2^22 (`f32`), without a library call or a branch: the
    /// form a vectorised loop needs. Larger magnitudes give some nearby
    /// value; nothing panics.
    fn rint(self) -> Self;

    /// The periodic difference by [`Scalar::rint`]: `self - l rint(self /
    /// l)`, in `[-l/2, l/2]`, branch-free (for vectorised loops). It equals
    /// [`Scalar::periodic`] except at exact ties `self = (k + 1/2) l`.
    #[inline(always)]
    fn periodic_rint(self, l: Self, inv_l: Self) -> Self {
        self - l * (self * inv_l).rint()
    }

    /// The periodic difference: the value shifted by a multiple of `l` into
    /// `[-l/2, l/2)`, given `l > 0` and `inv_l = 1/l`.
    #[inline(always)]
    fn periodic(self, l: Self, inv_l: Self) -> Self {
        // Most separations need no image shift: skip the floor for them (the
        // result is the same, `self - l * 0`).
        let half = l * Self::half();
        if self >= -half && self < half {
            return self;
        }
        self - l * (self * inv_l + Self::half()).floor()
    }
}

/// Sets every entry to zero.
#[inline(always)]
pub(crate) fn zero<S: Scalar>(v: &mut [S]) {
    for c in v.iter_mut() {
        *c = S::zero();
    }
}

impl Scalar for f64 {
    const NAME: &'static str = "f64";
    const MAX_MAGNITUDE: f64 = 1e150;
    const RINT_EXACT: f64 = 2_251_799_813_685_248.0;
    #[inline(always)]
    fn zero() -> Self {
        0.0
    }
    #[inline(always)]
    fn one() -> Self {
        1.0
    }
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
    #[inline(always)]
    fn epsilon() -> Self {
        f64::EPSILON
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        // The same correctly rounded result either way; std's is the
        // compiler intrinsic, which vectorises, libm's is inline assembly.
        #[cfg(feature = "std")]
        {
            std::primitive::f64::sqrt(self)
        }
        #[cfg(not(feature = "std"))]
        {
            libm::sqrt(self)
        }
    }
    #[inline(always)]
    fn rint(self) -> Self {
        // Adding and subtracting 1.5 * 2^52 rounds to an integer in the
        // current (nearest-even) rounding mode.
        const MAGIC: f64 = 6_755_399_441_055_744.0;
        (self + MAGIC) - MAGIC
    }
    #[inline(always)]
    fn floor(self) -> Self {
        libm::floor(self)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        libm::fabs(self)
    }
    #[inline(always)]
    fn is_finite(self) -> bool {
        f64::is_finite(self)
    }
}

impl Scalar for f32 {
    const NAME: &'static str = "f32";
    const MAX_MAGNITUDE: f64 = 1e18;
    const RINT_EXACT: f64 = 4_194_304.0;
    #[inline(always)]
    fn zero() -> Self {
        0.0
    }
    #[inline(always)]
    fn one() -> Self {
        1.0
    }
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v as f32
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn epsilon() -> Self {
        f32::EPSILON
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        #[cfg(feature = "std")]
        {
            std::primitive::f32::sqrt(self)
        }
        #[cfg(not(feature = "std"))]
        {
            libm::sqrtf(self)
        }
    }
    #[inline(always)]
    fn rint(self) -> Self {
        // 1.5 * 2^23, as for f64.
        const MAGIC: f32 = 12_582_912.0;
        (self + MAGIC) - MAGIC
    }
    #[inline(always)]
    fn floor(self) -> Self {
        libm::floorf(self)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        libm::fabsf(self)
    }
    #[inline(always)]
    fn is_finite(self) -> bool {
        f32::is_finite(self)
    }
}

impl Scalar for Fix {
    const NAME: &'static str = "I32F32";
    const RINT_EXACT: f64 = f64::INFINITY;
    // Products of two lengths must stay below 2^31.
    const MAX_MAGNITUDE: f64 = 1.0e9;
    #[inline(always)]
    fn zero() -> Self {
        Fix::ZERO
    }
    #[inline(always)]
    fn one() -> Self {
        Fix::ONE
    }
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        if v.is_nan() {
            Fix::ZERO
        } else {
            Fix::saturating_from_num(v)
        }
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self.to_num::<f64>()
    }
    #[inline(always)]
    fn epsilon() -> Self {
        Fix::DELTA
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        if self <= Fix::ZERO {
            Fix::ZERO
        } else {
            Fix::sqrt(self)
        }
    }
    #[inline(always)]
    fn floor(self) -> Self {
        Fix::saturating_floor(self)
    }
    #[inline(always)]
    fn rint(self) -> Self {
        Fix::saturating_round_ties_even(self)
    }
    #[inline(always)]
    fn periodic_rint(self, l: Self, inv_l: Self) -> Self {
        // Exact integer arithmetic: the branch costs nothing here.
        self.periodic(l, inv_l)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        Fix::saturating_abs(self)
    }
    #[inline(always)]
    fn is_finite(self) -> bool {
        true
    }
    // Exact integer remainders: no overflow for any value, no rounding.
    #[inline(always)]
    fn wrap_period(self, l: Self, _inv_l: Self) -> Self {
        self.checked_rem_euclid(l).unwrap_or(Fix::ZERO)
    }
    #[inline(always)]
    fn periodic(self, l: Self, inv_l: Self) -> Self {
        let w = self.wrap_period(l, inv_l);
        if w >= l / 2 {
            w - l
        } else {
            w
        }
    }
}
