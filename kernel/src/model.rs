//! The model's parameters: the mobilities, the pair potential, and the
//! ensemble with its drive (a fixed shear stress or a fixed strain rate),
//! and the strain's equation of motion that follows from them.
//!
//! Under stress control the strain is dynamical,
//! `dgamma/dt = D_gamma (Lx Ly sigma - dU/dgamma)` ([`strain_rate`]); under
//! rate control it is imposed. See `docs/model.md` for the whole model.

use crate::error::ConfigError;
use crate::geometry::LeesEdwards;
use crate::potential::Potential;
use crate::scalar::Scalar;

/// Which variable the shear controls.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Ensemble<S> {
    /// Fixed applied shear stress sigma; the strain is dynamical (the paper's).
    Stress {
        /// Applied shear stress (energy per area).
        sigma: S,
    },
    /// Fixed strain rate; the shear stress is measured.
    Rate {
        /// `dgamma/dt`.
        rate: S,
    },
}

/// Model parameters. The defaults are the paper's values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params<S> {
    /// Particle mobility `D`. Default 1 (the unit of time).
    pub mobility: S,
    /// Strain mobility `D_gamma`. Default 1.
    pub strain_mobility: S,
    /// Energy scale `eps` of the pair potential. Default 1.
    pub eps: S,
    /// Exponent of the pair potential. Default harmonic (alpha = 2).
    pub potential: Potential,
    /// The ensemble. Default stress control at sigma = 1e-3.
    pub ensemble: Ensemble<S>,
}

impl<S: Scalar> Default for Params<S> {
    fn default() -> Self {
        Self {
            mobility: S::one(),
            strain_mobility: S::one(),
            eps: S::one(),
            potential: Potential::Harmonic,
            ensemble: Ensemble::Stress {
                sigma: S::from_f64(1e-3),
            },
        }
    }
}

impl<S: Scalar> Params<S> {
    /// The paper's parameters under stress control at `sigma`.
    pub fn stress(sigma: S) -> Self {
        Self {
            ensemble: Ensemble::Stress { sigma },
            ..Self::default()
        }
    }
    /// The paper's parameters under rate control at `rate`.
    pub fn rate(rate: S) -> Self {
        Self {
            ensemble: Ensemble::Rate { rate },
            ..Self::default()
        }
    }

    /// Checks that mobilities and `eps` are positive and finite and the
    /// ensemble's parameter is finite.
    ///
    /// # Errors
    /// [`ConfigError::BadParameter`] naming the first bad parameter.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let max = libm::sqrt(S::MAX_MAGNITUDE);
        for (name, v) in [
            ("mobility", self.mobility),
            ("strain_mobility", self.strain_mobility),
            ("eps", self.eps),
        ] {
            let f = v.to_f64();
            if !v.is_finite() || !(f > 0.0) || f > max {
                return Err(ConfigError::BadParameter {
                    name,
                    value: f,
                    min: 0.0,
                    max,
                });
            }
        }
        let (name, v) = match self.ensemble {
            Ensemble::Stress { sigma } => ("sigma", sigma),
            Ensemble::Rate { rate } => ("rate", rate),
        };
        let f = v.to_f64();
        if !v.is_finite() || f.abs() > max {
            return Err(ConfigError::BadParameter {
                name,
                value: f,
                min: -max,
                max,
            });
        }
        Ok(())
    }
}

/// The smallest radius accepted: `1e-6`, or larger for the fixed-point type
/// so that the curvature `eps / d^2` stays far inside its range.
pub fn min_radius<S: Scalar>() -> f64 {
    libm::sqrt(libm::sqrt(1.0 / S::MAX_MAGNITUDE)).max(1e-6)
}

/// Rejects parameter and box combinations whose products would overflow the
/// scalar type: the strain drive `D_gamma A sigma` and `eps N` (energy sums).
pub(crate) fn check_scales<S: Scalar>(
    geom: &LeesEdwards<S>,
    params: &Params<S>,
    n: usize,
) -> Result<(), ConfigError> {
    let max = libm::sqrt(S::MAX_MAGNITUDE);
    let area = geom.area().to_f64();
    let (name, v) = match params.ensemble {
        Ensemble::Stress { sigma } => ("sigma", sigma.to_f64()),
        Ensemble::Rate { rate } => ("rate", rate.to_f64()),
    };
    let drive = match params.ensemble {
        Ensemble::Stress { .. } => v.abs() * area * params.strain_mobility.to_f64(),
        Ensemble::Rate { .. } => v.abs(),
    };
    if drive > max {
        let bound = match params.ensemble {
            Ensemble::Stress { .. } => max / (area * params.strain_mobility.to_f64()),
            Ensemble::Rate { .. } => max,
        };
        return Err(ConfigError::BadParameter {
            name,
            value: v,
            min: -bound,
            max: bound,
        });
    }
    let eps = params.eps.to_f64();
    if eps * n as f64 > max {
        return Err(ConfigError::BadParameter {
            name: "eps",
            value: eps,
            min: 0.0,
            max: max / n as f64,
        });
    }
    Ok(())
}

/// `dgamma/dt` for the given `dU/dgamma` (box area `area`).
#[inline(always)]
pub(crate) fn strain_rate<S: Scalar>(params: &Params<S>, area: S, du_dgamma: S) -> S {
    match params.ensemble {
        Ensemble::Stress { sigma } => params.strain_mobility * (area * sigma - du_dgamma),
        Ensemble::Rate { rate } => rate,
    }
}
