//! Lees-Edwards geometry in reduced coordinates (`docs/model.md`, section 2).
//!
//! The one periodic convention of shearjam (the host asks these functions,
//! it keeps no wrap of its own): a position is wrapped into the half-open
//! `[0, L)` ([`wrap_into_box`], [`wrap_periodic`]) and a difference into the
//! half-open `[-L/2, L/2)` ([`periodic_difference`]); a value exactly at
//! `L` goes to `0`, a difference exactly at `+L/2` to `-L/2`.
//!
//! A particle is stored at reduced coordinates `(x, y)`, both periodic in
//! `[0, L)`; its lab position is `(x + gamma y, y)`. The separation of a pair is
//! `r = ([x_i - x_j + gamma [y_i - y_j]]_Lx, [y_i - y_j]_Ly)` with `[.]_L` the
//! periodic difference in `[-L/2, L/2)`. This is the minimum image for any
//! gamma as long as the cut-off is below `min(Lx, Ly) / 2`: every non-zero
//! lattice vector `(m Lx + n gamma Ly, n Ly)` is at least `min(Lx, Ly)` long.
//!
//! The working strain is kept in the window `[-Lx/(2Ly), Lx/(2Ly))` by the
//! remap `gamma -> gamma - Lx/Ly`, `x -> x + (Lx/Ly) y (mod Lx)`, which changes
//! no lab position (mod Lx). The number of remaps is counted, so the total
//! strain `remaps * Lx/Ly + gamma` is known without accumulating a sum.

use crate::error::ConfigError;
use crate::scalar::Scalar;

/// A sheared periodic box: its sides, the working strain and the remap count.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LeesEdwards<S> {
    lx: S,
    ly: S,
    inv_lx: S,
    inv_ly: S,
    gamma: S,
    remaps: i64,
}

/// Periodic difference of `d` in `[-L/2, L/2)`, given `L` and `1/L`.
#[inline(always)]
pub fn periodic_difference<S: Scalar>(d: S, l: S, inv_l: S) -> S {
    d.periodic(l, inv_l)
}

/// [`periodic_difference`] in f64 without a branch or a call: `d - L
/// floor(d / L + 1/2)` with the floor done by a conversion to an integer
/// (x86-64's baseline has no rounding instruction, and `floor` is a call
/// into libm there). The same value as [`periodic_difference`] for `|d / L|
/// < 2^61` (beyond, `d` itself), but within an ulp of `±L/2`, where the
/// rounding of `d / L` may put `d` on the other side. For loops over data
/// whose differences need an image shift unpredictably often (g(x)'s pair
/// loop), where the branch of [`periodic_difference`] mispredicts.
#[inline(always)]
pub fn periodic_difference_f64(d: f64, l: f64, inv_l: f64) -> f64 {
    let t = d * inv_l + 0.5;
    if !(t.abs() < 2.3e18) {
        return d;
    }
    let c = t as i64 as f64;
    // Truncation, then one down where it went up (negative t).
    let floor = c - f64::from(u8::from(c > t));
    d - l * floor
}

/// `v` wrapped into `[0, L)`, given `L` and `1/L` (never `L`, never `-0`).
#[inline(always)]
pub fn wrap_into_box<S: Scalar>(v: S, l: S, inv_l: S) -> S {
    v.wrap_period(l, inv_l)
}

/// [`wrap_into_box`] given `L` alone (it computes `1/L`): the form for a
/// caller that wraps a few values (a file's positions) rather than a loop.
#[inline]
pub fn wrap_periodic<S: Scalar>(v: S, l: S) -> S {
    wrap_into_box(v, l, S::one() / l)
}

impl<S: Scalar> LeesEdwards<S> {
    /// A box `lx` x `ly` at strain `gamma` (any value; see [`Self::remap`]).
    ///
    /// # Errors
    /// [`ConfigError::BadParameter`] if a side is not finite, below
    /// [`min_side`] or too large for the scalar type, or gamma is not finite.
    pub fn new(lx: S, ly: S, gamma: S) -> Result<Self, ConfigError> {
        let limit = S::MAX_MAGNITUDE.sqrt_f64();
        let smallest = min_side::<S>();
        for (name, v) in [("lx", lx), ("ly", ly)] {
            let f = v.to_f64();
            if !v.is_finite() || !(f >= smallest) || f > limit {
                return Err(ConfigError::BadParameter {
                    name,
                    value: f,
                    min: smallest,
                    max: limit,
                });
            }
        }
        let g = gamma.to_f64();
        if !gamma.is_finite() || g.abs() > limit {
            return Err(ConfigError::BadParameter {
                name: "gamma",
                value: g,
                min: -limit,
                max: limit,
            });
        }
        Ok(Self {
            lx,
            ly,
            inv_lx: S::one() / lx,
            inv_ly: S::one() / ly,
            gamma,
            remaps: 0,
        })
    }

    /// Side along the flow.
    #[inline(always)]
    pub fn lx(&self) -> S {
        self.lx
    }
    /// Side along the gradient.
    #[inline(always)]
    pub fn ly(&self) -> S {
        self.ly
    }
    /// Area `Lx Ly`.
    #[inline(always)]
    pub fn area(&self) -> S {
        self.lx * self.ly
    }
    /// Working strain gamma (the tilt of the box).
    #[inline(always)]
    pub fn gamma(&self) -> S {
        self.gamma
    }
    /// Number of remaps so far (positive for forward shear).
    #[inline(always)]
    pub fn remaps(&self) -> i64 {
        self.remaps
    }
    /// The total strain `remaps * Lx/Ly + gamma`, in `f64`.
    pub fn total_strain(&self) -> f64 {
        self.remaps as f64 * (self.lx.to_f64() / self.ly.to_f64()) + self.gamma.to_f64()
    }
    /// Half the remap period, `Lx / (2 Ly)`: the working strain's bound.
    #[inline(always)]
    pub fn gamma_window(&self) -> S {
        self.lx * self.inv_ly * S::half()
    }

    /// Sets the working strain and remap count (used to restore a state);
    /// public through the checked [`crate::System::set_strain`].
    pub(crate) fn set_strain(&mut self, gamma: S, remaps: i64) {
        self.gamma = gamma;
        self.remaps = remaps;
    }

    /// Minimum-image lab separation `r_i - r_j` of two particles.
    #[inline(always)]
    pub fn separation(&self, xi: S, yi: S, xj: S, yj: S) -> (S, S) {
        self.separation_at(self.gamma, xi, yi, xj, yj)
    }

    /// As [`Self::separation`], at another strain `gamma`.
    #[inline(always)]
    pub fn separation_at(&self, gamma: S, xi: S, yi: S, xj: S, yj: S) -> (S, S) {
        let dy = periodic_difference(yi - yj, self.ly, self.inv_ly);
        let dx = periodic_difference(xi - xj + gamma * dy, self.lx, self.inv_lx);
        (dx, dy)
    }

    /// Wraps a reduced `x` into `[0, Lx)`.
    #[inline(always)]
    pub fn wrap_x(&self, x: S) -> S {
        wrap_into_box(x, self.lx, self.inv_lx)
    }
    /// Wraps a reduced `y` into `[0, Ly)`.
    #[inline(always)]
    pub fn wrap_y(&self, y: S) -> S {
        wrap_into_box(y, self.ly, self.inv_ly)
    }

    /// Lab position of a particle, `(x + gamma y, y)`, not wrapped.
    #[inline(always)]
    pub fn lab_position(&self, x: S, y: S) -> (S, S) {
        (x + self.gamma * y, y)
    }

    /// Advances the working strain by `dgamma` (no remap). Crate-private: a
    /// caller builds a box at another strain with [`Self::new`], which checks
    /// it.
    #[inline(always)]
    pub(crate) fn advance(&mut self, dgamma: S) {
        self.gamma += dgamma;
    }

    /// Applies the remap `gamma -> gamma - k Lx/Ly`, `x -> x + k (Lx/Ly) y`
    /// (mod Lx), which leaves every lab position unchanged modulo Lx.
    pub fn shift_image(&mut self, k: i32, x: &mut [S], y: &[S]) {
        if k == 0 {
            return;
        }
        let ratio = self.lx * self.inv_ly;
        let kk = S::from_f64(k as f64);
        let shift = kk * ratio;
        self.gamma -= shift;
        self.remaps += k as i64;
        for (xi, &yi) in x.iter_mut().zip(y.iter()) {
            *xi = self.wrap_x(*xi + shift * yi);
        }
    }

    /// Remaps the working strain back into `[-Lx/(2Ly), Lx/(2Ly))` if it left
    /// it; returns how many periods were removed (0 when nothing changed).
    pub fn remap(&mut self, x: &mut [S], y: &[S]) -> i32 {
        let half = self.gamma_window();
        if self.gamma >= -half && self.gamma < half {
            return 0;
        }
        let period = half + half;
        let periods = ((self.gamma + half) / period).floor().to_f64();
        let k = periods.clamp(i32::MIN as f64, i32::MAX as f64) as i32;
        self.shift_image(k, x, y);
        k
    }
}

/// The shortest box side accepted: `1e-5`, or `MAX_MAGNITUDE^(-1/4)` (5.6e-3)
/// for the fixed-point type, so that `1/L` and `Lx/Ly` stay inside its range.
pub fn min_side<S: Scalar>() -> f64 {
    libm::pow(S::MAX_MAGNITUDE, -0.25).max(1e-5)
}

/// `sqrt` on `f64` without `std`, for limits computed from `MAX_MAGNITUDE`.
trait SqrtF64 {
    fn sqrt_f64(self) -> f64;
}
impl SqrtF64 for f64 {
    fn sqrt_f64(self) -> f64 {
        libm::sqrt(self)
    }
}

/// Box sides `(Lx, Ly)` giving packing fraction `rho` for disks of the given
/// radii, with `aspect = Lx / Ly`: `rho = sum(pi r^2) / (Lx Ly)`.
pub fn box_for_density(radii_area_sum: f64, rho: f64, aspect: f64) -> (f64, f64) {
    let area = radii_area_sum / rho;
    let lx = libm::sqrt(area * aspect);
    (lx, area / lx)
}
