//! The configuration keys: one table row a key (its name, type, default,
//! accepted values and meaning), and the types of the keys that are not plain
//! numbers. Everything else per key (the [`RunConfig`] struct, its defaults,
//! the help rows, reading, checking and writing) follows from the table, see
//! [`key_table!`](super::kinds::key_table).
//!
//! To add a key, add its row where it should appear in the help and in the
//! written `config.toml`; a key with string values also declares its enum
//! with [`choice_enum!`](super::kinds::choice_enum) here.

use std::path::Path;

use serde::{Deserialize, Serialize};
use shearjam_kernel::Potential;

use super::error::{wrong_type, ConfigError};
use super::kinds::{choice_enum, key_table, read_number, KeyType};
use super::text::{num, toml_float, toml_string};

key_table! {
    /// number of particles, half small (diameter 1), half big (1.4); not with init
    n: usize = 256, where 4 <= x <= 10000000;
    /// packing fraction; sets the box size; not with init
    rho: f64 = 0.83, where 0 < x <= 1.5;
    /// control the shear stress sigma (the paper) or the strain rate
    ensemble: EnsembleKind = EnsembleKind::Stress;
    /// applied shear stress; stress ensemble only
    sigma: f64 = 1e-3, where 0 < x <= 10;
    /// imposed strain rate; rate ensemble only
    rate: f64 = 1e-4, where 0 < x <= 10;
    /// total strain to run; 10 if neither strain nor time is set (then on until the error bar converges, to max_strain 60)
    strain: Option<f64> = None, unset "10 if no time", where 0 < x <= 1e7;
    /// total time to run; the run stops at strain or time, whichever comes first
    time: Option<f64> = None, unset "not set", where 0 < x <= 1e12;
    /// go on past strain until the result's error bar has converged (blocking), stopping at this strain at the latest; 60 if none of strain, time, max_strain is set
    max_strain: Option<f64> = None, unset "see strain", where 0 < x <= 1e7 as "[strain, 1e7]";
    /// time step, fixed; unset = automatic, re-chosen during the run (dt_safety times the integrator's stability limit, an accuracy rule, a cap)
    dt: Option<f64> = None, unset "automatic", where 0 < x <= 1;
    /// seed of the PCG generator for the random initial positions
    seed: u64 = 1, where 0 <= x <= 9223372036854775807;
    /// start from this existing file (n, rho from it); relative to the working dir
    init: Option<InitFile> = None, unset "not set";
    /// potential exponent: 2 harmonic, 2.5 Hertzian
    #[serde(with = "alpha_number")]
    alpha: Potential = Potential::Harmonic;
    /// particle mobility D
    d: f64 = 1.0, where 0 < x <= 1e3;
    /// strain mobility D_gamma
    d_gamma: f64 = 1.0, where 0 < x <= 1e3;
    /// box aspect ratio Lx/Ly
    aspect: f64 = 1.0, where 0.25 <= x <= 4;
    /// floating-point type of the simulation state
    scalar: ScalarKind = ScalarKind::F64;
    /// time integrator: ros2 (strain implicit; dt set by the particles, not N; Heun's method exactly under rate control), ros2-implicit (all of the state implicit, dt by error control to tolerance; for sigma <= 1e-5) or heun (explicit, the reference)
    integrator: IntegratorKind = IntegratorKind::Ros2;
    /// error tolerance of integrator = ros2-implicit: the largest change of a coordinate (or the strain) between a step's second- and first-order solutions; 1e-5 if unset; only with ros2-implicit
    #[serde(skip)]
    tolerance: Option<f64> = None, unset "1e-5", where 0 < x <= 0.1;
    /// strain discarded before averaging
    transient: f64 = 1.0, where 0 <= x <= 1e7 as "[0, strain)";
    /// time between time-series rows, in ticks (the fixed dt, or 0.1 with an automatic dt; summary.json's tick)
    sample_every: u64 = 100, where 1 <= x <= 1000000000;
    /// strain between trajectory frames; 0 = only the first and last frame
    frame_every: f64 = 0.5, where 0 <= x <= 1e7;
    /// precision of trajectory.gsd positions and velocities: f32 (the HOOMD schema's) or f64
    gsd_precision: GsdPrecision = GsdPrecision::F32;
    /// time between g(x) samples, in ticks (as sample_every)
    gx_every: u64 = 200, where 1 <= x <= 1000000000;
    /// bin width of g(x) along the flow
    gx_bin: f64 = 0.25, where 0 < x <= 10;
    /// height window |dy| of the pairs that enter g(x)
    gx_slab: f64 = 1.0, where 0 < x <= 10;
    /// automatic dt at most dt_safety * 2/lambda_max (the integrator's stability limit)
    dt_safety: f64 = 0.5, where 0 < x <= 0.9;
    /// jammed when max particle speed and |gamma-dot| stay below jam_tol * sigma
    jam_tol: f64 = 1e-6, where 0 < x <= 1e-2;
    /// wall-clock seconds between checkpoints
    checkpoint_every: f64 = 60.0, where 1 <= x <= 1e6;
}

choice_enum! {
    /// Which quantity the run controls.
    pub enum EnsembleKind {
        /// Applied shear stress `sigma`; the strain `gamma` is dynamical (the paper).
        #[default]
        Stress = "stress",
        /// Imposed strain rate `rate`; the shear stress is measured.
        Rate = "rate",
    }
}

choice_enum! {
    /// The time integrator (the kernel's [`shearjam_kernel::Integrator`]).
    pub enum IntegratorKind {
        /// Heun's explicit trapezoidal method: the reference; its stable dt
        /// shrinks as 1/N under stress control.
        Heun = "heun",
        /// The ROS2 W-method with the strain linearly implicit: a stable dt
        /// set by the particle modes, independent of N (the default).
        #[default]
        Ros2 = "ros2",
        /// ROS2 with the whole Jacobian (the kernel's
        /// [`shearjam_kernel::Implicit`]): dt chosen by its embedded error
        /// estimate against `tolerance`, not by the stiffest contact.
        Ros2Implicit = "ros2-implicit",
    }
}

/// The `tolerance` of `integrator = "ros2-implicit"` when it is not set:
/// the study's (`docs/studies/implicit_step.md`), which reproduced ROS2's
/// statistics to 0.1%.
pub const DEFAULT_TOLERANCE: f64 = 1e-5;

impl IntegratorKind {
    /// The kernel's integrator of the explicit steps: for ros2-implicit,
    /// ROS2 (whose stiffness estimate and automatic dt start it).
    pub fn kernel(self) -> shearjam_kernel::Integrator {
        match self {
            IntegratorKind::Heun => shearjam_kernel::Integrator::Heun,
            IntegratorKind::Ros2 | IntegratorKind::Ros2Implicit => {
                shearjam_kernel::Integrator::Ros2
            }
        }
    }

    /// Whether the run steps with the kernel's error-controlled implicit
    /// step ([`shearjam_kernel::System::step_implicit`]).
    pub fn implicit(self) -> bool {
        self == IntegratorKind::Ros2Implicit
    }

    /// Its name, as a configuration spells it.
    pub fn name(self) -> &'static str {
        self.as_str()
    }
}

choice_enum! {
    /// Floating-point type of the simulation state.
    pub enum ScalarKind {
        /// 64-bit floats (the default).
        #[default]
        F64 = "f64",
        /// 32-bit floats.
        F32 = "f32",
    }
}

choice_enum! {
    /// Precision of the positions and velocities in `trajectory.gsd`.
    pub enum GsdPrecision {
        /// 32-bit floats, as the HOOMD schema has them (the default).
        #[default]
        F32 = "f32",
        /// 64-bit floats (gsd, OVITO and freud read them too).
        F64 = "f64",
    }
}

/// `alpha`: a number, 2 or 2.5, that names the kernel's [`Potential`].
impl KeyType for Potential {
    type Rule = ();
    type Raw = f64;
    fn read(key: &'static str, value: &toml::Value, _: &()) -> Result<f64, ConfigError> {
        read_number(key, value)
    }
    fn from_raw(key: &'static str, alpha: f64) -> Result<Self, ConfigError> {
        Potential::from_alpha(alpha).ok_or_else(|| ConfigError::NotAccepted {
            key,
            value: num(alpha),
            expected: "2 or 2.5",
        })
    }
    fn check(&self, _: &'static str, _: &()) -> Result<(), ConfigError> {
        Ok(())
    }
    fn to_toml(&self) -> Option<String> {
        Some(toml_float(self.alpha()))
    }
    fn accepted(_: &()) -> &'static str {
        "2 | 2.5"
    }
}

/// serde for `alpha`: the potential as its exponent, a number, so that a
/// checkpoint and `toml::from_str` see the same `alpha = 2.0` as the file.
mod alpha_number {
    use serde::{de::Error as _, Deserialize, Deserializer, Serializer};
    use shearjam_kernel::Potential;

    pub fn serialize<S: Serializer>(p: &Potential, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(p.alpha())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Potential, D::Error> {
        let alpha = f64::deserialize(d)?;
        Potential::from_alpha(alpha)
            .ok_or_else(|| D::Error::custom(format!("alpha = {alpha} is not 2 or 2.5")))
    }
}

/// The `init` file: its path kept verbatim, as given (a relative path is
/// relative to the working directory). After [`load`](super::load) it has an
/// extended-XYZ (`.xyz`, `.extxyz`) or GSD (`.gsd`) extension and named a
/// regular file. Serialised as the path string.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(transparent)]
pub struct InitFile(pub(super) String);

impl InitFile {
    /// The path as given.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The path as given, as a [`Path`].
    pub fn path(&self) -> &Path {
        Path::new(&self.0)
    }
}

impl KeyType for InitFile {
    type Rule = ();
    type Raw = String;
    const TEXT: bool = true;
    fn read(key: &'static str, value: &toml::Value, _: &()) -> Result<String, ConfigError> {
        match value {
            toml::Value::String(s) => Ok(s.clone()),
            other => Err(wrong_type(key, other, "a file path (a string)")),
        }
    }
    fn from_raw(_: &'static str, raw: String) -> Result<Self, ConfigError> {
        Ok(InitFile(raw))
    }
    /// Extension (ASCII case-insensitive), then existence.
    fn check(&self, _: &'static str, _: &()) -> Result<(), ConfigError> {
        let path = &self.0;
        let ext = self
            .path()
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        if !matches!(ext.as_deref(), Some("xyz" | "extxyz" | "gsd")) {
            return Err(ConfigError::InitExtension { path: path.clone() });
        }
        match std::fs::metadata(path) {
            Ok(m) if m.is_file() => Ok(()),
            Ok(_) => Err(ConfigError::InitNotAFile { path: path.clone() }),
            Err(_) => Err(ConfigError::InitNotFound { path: path.clone() }),
        }
    }
    fn to_toml(&self) -> Option<String> {
        Some(toml_string(&self.0))
    }
    fn accepted(_: &()) -> &'static str {
        ".xyz, .extxyz or .gsd"
    }
}
