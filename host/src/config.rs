//! Run configuration of `shearjam run`.
//!
//! This module owns everything between the user's words and one validated
//! [`RunConfig`]: the list of configuration keys (their names, defaults,
//! accepted ranges and meanings, see [`help_text`]), reading the TOML file,
//! applying the `--set KEY=VALUE` overrides, type and range checks, the
//! cross-key rules (ensemble-specific keys, `init` against `n`/`rho`,
//! `transient` against `strain`), the one-line error messages of
//! [`ConfigError`], and writing the fully resolved configuration back as TOML
//! 1.0 ([`RunConfig::to_toml`]) so that a run directory can be reloaded exactly.
//!
//! It does not read the `init` file (it only checks that it exists and has a
//! known extension), choose the automatic time step, or judge stability: those
//! belong to the run.
//!
//! # Explicit keys
//!
//! [`load`] returns a [`Resolved`]: the config plus the set of keys the user
//! gave explicitly (in the file or with `--set`). A key given explicitly with
//! its default value still counts as explicit.
//!
//! # Semantics worth knowing
//!
//! - `--set` overrides the file; the last `--set` of a key wins.
//! - A `--set` value is parsed as a TOML value; if that fails it is taken as a
//!   string. For the string keys (`ensemble`, `scalar`, `init`) a value that
//!   parses as something other than a TOML string is also taken verbatim, so
//!   `--set init=2024.xyz` or `--set init=inf` name files.
//! - An integer is accepted for a float key; a float is never accepted for an
//!   integer key (`n = 1.5` and `n = 256.0` are type errors).
//! - A relative `init` path is taken relative to the current working directory
//!   (as LAMMPS and GROMACS do), in the file and in `--set` alike, and is kept
//!   verbatim.
//! - Keys that do not apply (`rate` in the stress ensemble, `sigma` in the rate
//!   ensemble, `n` and `rho` when `init` is given) are written by
//!   [`RunConfig::to_toml`] as comments, never as keys, so that the written file
//!   reloads without a conflict error. Such fields therefore round-trip exactly
//!   only when they hold their defaults, which is always the case after [`load`].

use std::borrow::Cow;
use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// Total strain run when neither `strain` nor `time` is given.
pub const DEFAULT_STRAIN: f64 = 5.0;

/// Which quantity the run controls.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EnsembleKind {
    /// Applied shear stress `sigma`; the strain `gamma` is dynamical (the paper).
    #[default]
    Stress,
    /// Imposed strain rate `rate`; the shear stress is measured.
    Rate,
}

impl EnsembleKind {
    /// The TOML spelling, `"stress"` or `"rate"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Stress => "stress",
            Self::Rate => "rate",
        }
    }
}

/// Floating-point type of the simulation state.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ScalarKind {
    /// 64-bit floats (the default).
    #[default]
    F64,
    /// 32-bit floats.
    F32,
}

impl ScalarKind {
    /// The TOML spelling, `"f64"` or `"f32"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::F64 => "f64",
            Self::F32 => "f32",
        }
    }
}

/// One `shearjam run`, fully resolved. The field names are the configuration
/// keys; see [`help_text`] for defaults, accepted ranges and meanings.
///
/// Deserializing with serde (`toml::from_str`) fills absent keys with their
/// defaults and refuses unknown keys, but checks neither ranges nor the
/// cross-key rules: use [`load`] or [`load_str`] for user input, or call
/// [`RunConfig::validate`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    /// Number of particles (half small, half big); taken from `init` when given.
    pub n: usize,
    /// Packing fraction; taken from `init` when given.
    pub rho: f64,
    /// Stress or strain-rate control.
    pub ensemble: EnsembleKind,
    /// Applied shear stress (stress ensemble only).
    pub sigma: f64,
    /// Imposed strain rate (rate ensemble only).
    pub rate: f64,
    /// Total strain to run; see [`RunConfig::total_strain_target`].
    pub strain: Option<f64>,
    /// Total time to run; the run stops at whichever of strain and time comes first.
    pub time: Option<f64>,
    /// Time step; `None` = chosen automatically from `dt_safety`.
    pub dt: Option<f64>,
    /// Seed of the PCG generator for the random initial configuration.
    pub seed: u64,
    /// Path of an extended-XYZ (`.xyz`, `.extxyz`) or GSD (`.gsd`) file to start from.
    pub init: Option<String>,
    /// Potential exponent: 2 (harmonic) or 2.5 (Hertzian).
    pub alpha: f64,
    /// Particle mobility D.
    pub d: f64,
    /// Strain mobility D_gamma.
    pub d_gamma: f64,
    /// Box aspect ratio Lx/Ly.
    pub aspect: f64,
    /// Floating-point type of the state.
    pub scalar: ScalarKind,
    /// Strain discarded before averaging.
    pub transient: f64,
    /// Steps between time-series rows.
    pub sample_every: u64,
    /// Strain between trajectory frames; 0 = only the first and last frame.
    pub frame_every: f64,
    /// Steps between g(x) samples.
    pub gx_every: u64,
    /// Bin width of g(x).
    pub gx_bin: f64,
    /// Height window |dy| of the pairs that enter g(x).
    pub gx_slab: f64,
    /// Automatic dt = dt_safety * 2 / lambda_max (the Heun stability limit).
    pub dt_safety: f64,
    /// Jammed when max particle speed and |gamma-dot| stay below jam_tol * sigma.
    pub jam_tol: f64,
    /// Wall-clock seconds between checkpoints.
    pub checkpoint_every: f64,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            n: 256,
            rho: 0.83,
            ensemble: EnsembleKind::Stress,
            sigma: 1e-3,
            rate: 1e-4,
            strain: None,
            time: None,
            dt: None,
            seed: 1,
            init: None,
            alpha: 2.0,
            d: 1.0,
            d_gamma: 1.0,
            aspect: 1.0,
            scalar: ScalarKind::F64,
            transient: 1.0,
            sample_every: 100,
            frame_every: 0.5,
            gx_every: 200,
            gx_bin: 0.25,
            gx_slab: 1.0,
            dt_safety: 0.5,
            jam_tol: 1e-6,
            checkpoint_every: 60.0,
        }
    }
}

/// A loaded configuration and the keys the user set explicitly.
#[derive(Clone, Debug, PartialEq)]
pub struct Resolved {
    /// The validated configuration, defaults filled in.
    pub config: RunConfig,
    /// Keys given in the file or with `--set` (whatever their value).
    pub explicit: BTreeSet<String>,
}

impl Resolved {
    /// Whether `key` was given in the file or with `--set`.
    pub fn is_explicit(&self, key: &str) -> bool {
        self.explicit.contains(key)
    }
}

/// Why a configuration was refused. `Display` is one line, starting with the
/// key where there is one; the binary prints it and exits with code 2.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// The configuration file could not be read.
    #[error("cannot read {}: {}", one_line(&.path.display().to_string()), one_line(.message))]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error's kind.
        kind: std::io::ErrorKind,
        /// The I/O error's message.
        message: String,
    },
    /// The configuration file is not valid TOML.
    #[error("{}: TOML syntax error{}: {}", one_line(.origin), location(*.line, *.column), one_line(.message))]
    Syntax {
        /// The file (its path as given) or another name of the input.
        origin: String,
        /// 1-based line of the error, where toml reports one.
        line: Option<usize>,
        /// 1-based column (in characters) of the error.
        column: Option<usize>,
        /// The first line of toml's message.
        message: String,
    },
    /// A key that is not a configuration key (in the file or in `--set`).
    #[error("unknown key {} (accepted keys: {})", toml_string(.key), accepted_keys())]
    UnknownKey {
        /// The key as written.
        key: String,
    },
    /// A `--set` argument without `=` or with an empty key.
    #[error("--set {}: expected KEY=VALUE, e.g. --set sigma=1e-4", toml_string(.arg))]
    SetSyntax {
        /// The argument as given.
        arg: String,
    },
    /// A value of the wrong TOML type.
    #[error("{key} = {} has the wrong type: expected {expected}", one_line(.value))]
    WrongType {
        /// The key.
        key: &'static str,
        /// The value, as a TOML literal.
        value: String,
        /// What the key takes.
        expected: &'static str,
    },
    /// A number outside the accepted range.
    #[error("{key} = {} is out of range: accepted {accepted}", one_line(.value))]
    OutOfRange {
        /// The key.
        key: &'static str,
        /// The value as a number.
        value: String,
        /// The accepted range, `(` `)` open and `[` `]` closed ends.
        accepted: &'static str,
    },
    /// A value that is not one of the accepted choices.
    #[error("{key} = {} is not accepted: expected {expected}", one_line(.value))]
    NotAccepted {
        /// The key.
        key: &'static str,
        /// The value, as a TOML literal.
        value: String,
        /// The accepted choices.
        expected: &'static str,
    },
    /// `init` names a file that does not exist.
    #[error("init = {}: file not found", toml_string(.path))]
    InitNotFound {
        /// The path as given.
        path: String,
    },
    /// `init` names something that is not a regular file (a directory, say).
    #[error("init = {}: not a regular file", toml_string(.path))]
    InitNotAFile {
        /// The path as given.
        path: String,
    },
    /// `init` has an extension other than `.xyz`, `.extxyz` or `.gsd`.
    #[error("init = {}: expected an extended XYZ (.xyz, .extxyz) or GSD (.gsd) file", toml_string(.path))]
    InitExtension {
        /// The path as given.
        path: String,
    },
    /// `transient` is not below the strain the run will reach.
    #[error("transient = {} must be below strain = {}{}{}", num(*.transient), num(*.strain),
        if *.strain_defaulted { " (the default when neither strain nor time is set)" } else { "" },
        if *.transient_defaulted { "; transient is at its default: set a smaller one" } else { "" })]
    TransientNotBelowStrain {
        /// The transient strain.
        transient: f64,
        /// The total strain.
        strain: f64,
        /// Whether `strain` is the default of [`DEFAULT_STRAIN`].
        strain_defaulted: bool,
        /// Whether `transient` was left at its default (known to [`load`] only).
        transient_defaulted: bool,
    },
    /// `sigma` set in the rate ensemble, or `rate` in the stress ensemble.
    #[error("{key} = {} is set, but ensemble = {}: {key} applies only to ensemble = {}; remove {key} or set ensemble = {}",
        one_line(.value), toml_string(.ensemble.as_str()), toml_string(.needs.as_str()), toml_string(.needs.as_str()))]
    WrongEnsemble {
        /// `sigma` or `rate`.
        key: &'static str,
        /// Its value.
        value: String,
        /// The ensemble in force.
        ensemble: EnsembleKind,
        /// The ensemble the key belongs to.
        needs: EnsembleKind,
    },
    /// `n` or `rho` set together with `init`, which supplies them.
    #[error("{key} = {} conflicts with init = {}: {key} is taken from init; remove one", one_line(.value), toml_string(.init))]
    TakenFromInit {
        /// `n` or `rho`.
        key: &'static str,
        /// Its value.
        value: String,
        /// The init path.
        init: String,
    },
}

impl ConfigError {
    /// The configuration key the error is about, if there is one.
    pub fn key(&self) -> Option<&str> {
        match self {
            Self::Read { .. } | Self::Syntax { .. } | Self::SetSyntax { .. } => None,
            Self::UnknownKey { key } => Some(key),
            Self::WrongType { key, .. }
            | Self::OutOfRange { key, .. }
            | Self::NotAccepted { key, .. }
            | Self::WrongEnsemble { key, .. }
            | Self::TakenFromInit { key, .. } => Some(key),
            Self::InitNotFound { .. } | Self::InitNotAFile { .. } | Self::InitExtension { .. } => {
                Some("init")
            }
            Self::TransientNotBelowStrain { .. } => Some("transient"),
        }
    }
}

// ---------------------------------------------------------------------------
// The key table
// ---------------------------------------------------------------------------

/// Numeric bounds of a key, checked by [`RunConfig::validate`].
#[derive(Clone, Copy, Debug)]
enum Bounds {
    /// A float in the interval from `lo` to `hi`, each end open or closed.
    Float {
        lo: f64,
        lo_closed: bool,
        hi: f64,
        hi_closed: bool,
    },
    /// An integer in `[lo, hi]`.
    Int { lo: u64, hi: u64 },
    /// Checked by hand (choices, paths).
    Other,
}

/// What the help text and the error messages say about one key.
#[derive(Clone, Copy, Debug)]
struct KeySpec {
    /// The key.
    name: &'static str,
    /// The accepted range as printed; must agree with `bounds` (tested).
    accepted: &'static str,
    /// Numeric bounds.
    bounds: Bounds,
    /// Default column of the help text for keys whose default is "not set".
    unset: &'static str,
    /// One-line meaning.
    meaning: &'static str,
}

const fn float(lo: f64, lo_closed: bool, hi: f64, hi_closed: bool) -> Bounds {
    Bounds::Float {
        lo,
        lo_closed,
        hi,
        hi_closed,
    }
}

const fn spec(
    name: &'static str,
    accepted: &'static str,
    bounds: Bounds,
    meaning: &'static str,
) -> KeySpec {
    KeySpec {
        name,
        accepted,
        bounds,
        unset: "",
        meaning,
    }
}

const fn spec_opt(
    name: &'static str,
    accepted: &'static str,
    bounds: Bounds,
    unset: &'static str,
    meaning: &'static str,
) -> KeySpec {
    KeySpec {
        name,
        accepted,
        bounds,
        unset,
        meaning,
    }
}

/// Largest seed: TOML integers are i64.
const SEED_MAX: u64 = i64::MAX as u64;

/// Every configuration key, in the order of the struct (tested).
const KEYS: [KeySpec; 24] = [
    spec(
        "n",
        "[4, 10000000]",
        Bounds::Int {
            lo: 4,
            hi: 10_000_000,
        },
        "number of particles, half small (diameter 1), half big (1.4); not with init",
    ),
    spec(
        "rho",
        "(0, 1.5]",
        float(0.0, false, 1.5, true),
        "packing fraction; sets the box size; not with init",
    ),
    spec(
        "ensemble",
        "\"stress\" | \"rate\"",
        Bounds::Other,
        "control the shear stress sigma (the paper) or the strain rate",
    ),
    spec(
        "sigma",
        "(0, 10]",
        float(0.0, false, 10.0, true),
        "applied shear stress; stress ensemble only",
    ),
    spec(
        "rate",
        "(0, 10]",
        float(0.0, false, 10.0, true),
        "imposed strain rate; rate ensemble only",
    ),
    spec_opt(
        "strain",
        "(0, 1e7]",
        float(0.0, false, 1e7, true),
        "5 if no time",
        "total strain to run; 5 if neither strain nor time is set",
    ),
    spec_opt(
        "time",
        "(0, 1e12]",
        float(0.0, false, 1e12, true),
        "not set",
        "total time to run; the run stops at strain or time, whichever comes first",
    ),
    spec_opt(
        "dt",
        "(0, 1]",
        float(0.0, false, 1.0, true),
        "automatic",
        "time step; unset = dt_safety times the Heun stability limit",
    ),
    spec(
        "seed",
        "[0, 9223372036854775807]",
        Bounds::Int {
            lo: 0,
            hi: SEED_MAX,
        },
        "seed of the PCG generator for the random initial positions",
    ),
    spec_opt(
        "init",
        ".xyz, .extxyz or .gsd",
        Bounds::Other,
        "not set",
        "start from this existing file (n, rho from it); relative to the working dir",
    ),
    spec(
        "alpha",
        "2 | 2.5",
        Bounds::Other,
        "potential exponent: 2 harmonic, 2.5 Hertzian",
    ),
    spec(
        "d",
        "(0, 1e3]",
        float(0.0, false, 1e3, true),
        "particle mobility D",
    ),
    spec(
        "d_gamma",
        "(0, 1e3]",
        float(0.0, false, 1e3, true),
        "strain mobility D_gamma",
    ),
    spec(
        "aspect",
        "[0.25, 4]",
        float(0.25, true, 4.0, true),
        "box aspect ratio Lx/Ly",
    ),
    spec(
        "scalar",
        "\"f64\" | \"f32\"",
        Bounds::Other,
        "floating-point type of the simulation state",
    ),
    spec(
        "transient",
        "[0, strain)",
        float(0.0, true, 1e7, true),
        "strain discarded before averaging",
    ),
    spec(
        "sample_every",
        "[1, 1000000000]",
        Bounds::Int {
            lo: 1,
            hi: 1_000_000_000,
        },
        "steps between time-series rows",
    ),
    spec(
        "frame_every",
        "[0, 1e7]",
        float(0.0, true, 1e7, true),
        "strain between trajectory frames; 0 = only the first and last frame",
    ),
    spec(
        "gx_every",
        "[1, 1000000000]",
        Bounds::Int {
            lo: 1,
            hi: 1_000_000_000,
        },
        "steps between g(x) samples",
    ),
    spec(
        "gx_bin",
        "(0, 10]",
        float(0.0, false, 10.0, true),
        "bin width of g(x) along the flow",
    ),
    spec(
        "gx_slab",
        "(0, 10]",
        float(0.0, false, 10.0, true),
        "height window |dy| of the pairs that enter g(x)",
    ),
    spec(
        "dt_safety",
        "(0, 0.9]",
        float(0.0, false, 0.9, true),
        "automatic dt = dt_safety * 2/lambda_max (the Heun limit)",
    ),
    spec(
        "jam_tol",
        "(0, 1e-2]",
        float(0.0, false, 1e-2, true),
        "jammed when max particle speed and |gamma-dot| stay below jam_tol * sigma",
    ),
    spec(
        "checkpoint_every",
        "[1, 1e6]",
        float(1.0, true, 1e6, true),
        "wall-clock seconds between checkpoints",
    ),
];

/// The specification of `key`, if it is a configuration key.
fn key_spec(key: &str) -> Option<&'static KeySpec> {
    KEYS.iter().find(|k| k.name == key)
}

/// The configuration keys, in the order of [`RunConfig`]'s fields.
pub fn key_names() -> impl Iterator<Item = &'static str> {
    KEYS.iter().map(|k| k.name)
}

/// `n, rho, ensemble, ...`: the list in the unknown-key message.
fn accepted_keys() -> String {
    key_names().collect::<Vec<_>>().join(", ")
}

/// Help for `shearjam run --help` (clap `after_help`): a header, then one line
/// per key with its name, default, accepted range and meaning.
pub fn help_text() -> String {
    let defaults = RunConfig::default();
    let entries = defaults.entries();
    let mut out = String::from(
        "Configuration keys (TOML file, then --set KEY=VALUE overrides; KEY  DEFAULT  ACCEPTED  MEANING):\n",
    );
    for (spec, (name, value)) in KEYS.iter().zip(entries.iter()) {
        debug_assert_eq!(spec.name, *name);
        let default = match value {
            Some(v) => v.to_toml(),
            None => spec.unset.to_owned(),
        };
        let _ = writeln!(
            out,
            "  {:<16} {:<13} {:<26} {}",
            spec.name, default, spec.accepted, spec.meaning
        );
    }
    out
}

// ---------------------------------------------------------------------------
// Formatting
// ---------------------------------------------------------------------------

/// A number in an error message: Rust's `{}` (shortest round-trip, no
/// exponent), `nan`/`inf`/`-inf` as TOML spells them, and `{:e}` only where
/// `{}` would be longer than 24 characters (beyond about 1e24 or below 1e-22).
fn num(x: f64) -> String {
    if x.is_nan() {
        return "nan".to_owned();
    }
    if x.is_infinite() {
        return if x > 0.0 { "inf" } else { "-inf" }.to_owned();
    }
    let s = format!("{x}");
    if s.len() > 24 {
        format!("{x:e}")
    } else {
        s
    }
}

/// A float as a TOML 1.0 literal that parses back to the same bits: plain
/// decimals for magnitudes in [1e-3, 1e15), exponent form otherwise.
fn toml_float(x: f64) -> String {
    if x.is_nan() {
        return "nan".to_owned();
    }
    if x.is_infinite() {
        return if x > 0.0 { "inf" } else { "-inf" }.to_owned();
    }
    let a = x.abs();
    let mut s = if a == 0.0 || (1e-3..1e15).contains(&a) {
        format!("{x}")
    } else {
        format!("{x:e}")
    };
    if !s.contains(['.', 'e']) {
        s.push_str(".0");
    }
    s
}

/// A TOML 1.0 basic string (quoted, escaped; never spans lines).
fn toml_string(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\u{8}' => out.push_str("\\b"),
            '\t' => out.push_str("\\t"),
            '\n' => out.push_str("\\n"),
            '\u{c}' => out.push_str("\\f"),
            '\r' => out.push_str("\\r"),
            c if c <= '\u{1f}' || c == '\u{7f}' => {
                let _ = write!(out, "\\u{:04X}", u32::from(c));
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// A TOML key: bare where TOML allows it, quoted otherwise.
fn toml_key(k: &str) -> String {
    if !k.is_empty()
        && k.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        k.to_owned()
    } else {
        toml_string(k)
    }
}

/// Longest value shown in a message before it is cut with `...`.
const SHOW_MAX: usize = 60;

/// A user's value as an inline TOML literal for a message: one line, cut
/// after [`SHOW_MAX`] characters.
fn show_value(v: &toml::Value) -> String {
    let mut out = String::new();
    show_into(v, &mut out, 0);
    if out.chars().count() > SHOW_MAX {
        let cut: String = out.chars().take(SHOW_MAX - 3).collect();
        format!("{cut}...")
    } else {
        out
    }
}

fn show_into(v: &toml::Value, out: &mut String, depth: usize) {
    if out.len() > SHOW_MAX || depth > 8 {
        out.push_str("...");
        return;
    }
    match v {
        toml::Value::String(s) => out.push_str(&toml_string(s)),
        toml::Value::Integer(i) => {
            let _ = write!(out, "{i}");
        }
        toml::Value::Float(x) => out.push_str(&toml_float(*x)),
        toml::Value::Boolean(b) => {
            let _ = write!(out, "{b}");
        }
        toml::Value::Datetime(d) => {
            let _ = write!(out, "{d}");
        }
        toml::Value::Array(a) => {
            out.push('[');
            for (i, item) in a.iter().enumerate() {
                if i > 0 {
                    out.push_str(", ");
                }
                show_into(item, out, depth + 1);
                if out.len() > SHOW_MAX {
                    break;
                }
            }
            out.push(']');
        }
        toml::Value::Table(t) => {
            out.push('{');
            for (i, (k, item)) in t.iter().enumerate() {
                out.push_str(if i > 0 { ", " } else { " " });
                out.push_str(&toml_key(k));
                out.push_str(" = ");
                show_into(item, out, depth + 1);
                if out.len() > SHOW_MAX {
                    break;
                }
            }
            out.push_str(" }");
        }
    }
}

/// Escapes control characters (line breaks above all) so a message stays on one line.
fn one_line(s: &str) -> Cow<'_, str> {
    if s.chars().any(char::is_control) {
        Cow::Owned(
            s.chars()
                .map(|c| {
                    if c.is_control() {
                        c.escape_default().to_string()
                    } else {
                        c.to_string()
                    }
                })
                .collect(),
        )
    } else {
        Cow::Borrowed(s)
    }
}

/// ` at line L, column C` where the position is known.
fn location(line: Option<usize>, column: Option<usize>) -> String {
    match (line, column) {
        (Some(l), Some(c)) => format!(" at line {l}, column {c}"),
        (Some(l), None) => format!(" at line {l}"),
        _ => String::new(),
    }
}

/// 1-based line and column (in characters) of byte `index` of `text`.
fn line_column(text: &str, index: usize) -> (usize, usize) {
    let bytes = text.as_bytes();
    let index = index.min(bytes.len());
    let before = &bytes[..index];
    let line_start = before
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |p| p + 1);
    let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
    let column = match text.get(line_start..index) {
        Some(s) => s.chars().count() + 1,
        None => index - line_start + 1,
    };
    (line, column)
}

// ---------------------------------------------------------------------------
// Writing
// ---------------------------------------------------------------------------

/// A field's value, for writing and for the help text's defaults.
#[derive(Clone, Copy, Debug)]
enum Scalar<'a> {
    Int(u64),
    Float(f64),
    Str(&'a str),
}

impl Scalar<'_> {
    fn to_toml(self) -> String {
        match self {
            Scalar::Int(i) => i.to_string(),
            Scalar::Float(x) => toml_float(x),
            Scalar::Str(s) => toml_string(s),
        }
    }
}

impl RunConfig {
    /// Every key with its value (`None` for an unset option), in field order.
    fn entries(&self) -> [(&'static str, Option<Scalar<'_>>); 24] {
        use Scalar::{Float, Int, Str};
        let n = u64::try_from(self.n).unwrap_or(u64::MAX);
        [
            ("n", Some(Int(n))),
            ("rho", Some(Float(self.rho))),
            ("ensemble", Some(Str(self.ensemble.as_str()))),
            ("sigma", Some(Float(self.sigma))),
            ("rate", Some(Float(self.rate))),
            ("strain", self.strain.map(Float)),
            ("time", self.time.map(Float)),
            ("dt", self.dt.map(Float)),
            ("seed", Some(Int(self.seed))),
            ("init", self.init.as_deref().map(Str)),
            ("alpha", Some(Float(self.alpha))),
            ("d", Some(Float(self.d))),
            ("d_gamma", Some(Float(self.d_gamma))),
            ("aspect", Some(Float(self.aspect))),
            ("scalar", Some(Str(self.scalar.as_str()))),
            ("transient", Some(Float(self.transient))),
            ("sample_every", Some(Int(self.sample_every))),
            ("frame_every", Some(Float(self.frame_every))),
            ("gx_every", Some(Int(self.gx_every))),
            ("gx_bin", Some(Float(self.gx_bin))),
            ("gx_slab", Some(Float(self.gx_slab))),
            ("dt_safety", Some(Float(self.dt_safety))),
            ("jam_tol", Some(Float(self.jam_tol))),
            ("checkpoint_every", Some(Float(self.checkpoint_every))),
        ]
    }

    /// Total strain the run aims for: `strain`, or [`DEFAULT_STRAIN`] when
    /// neither `strain` nor `time` is set; `None` when only `time` bounds the run.
    pub fn total_strain_target(&self) -> Option<f64> {
        match (self.strain, self.time) {
            (Some(s), _) => Some(s),
            (None, None) => Some(DEFAULT_STRAIN),
            (None, Some(_)) => None,
        }
    }

    /// The configuration as a TOML 1.0 document (Python's `tomllib` reads it),
    /// one `key = value` line per key in field order, floats bit-exact.
    ///
    /// Unset options are omitted, and keys that do not apply (`rate` in the
    /// stress ensemble, `sigma` in the rate ensemble, `n` and `rho` with
    /// `init`) appear only as comments, so that [`load`] of the written file
    /// gives back this config whenever those fields hold their defaults (as
    /// after [`load`]). A config that fails [`RunConfig::validate`] is written
    /// as it is and may not load back.
    pub fn to_toml(&self) -> String {
        let mut out = String::from(
            "# shearjam run configuration, fully resolved (TOML 1.0).\n\
             # Unset options and keys that do not apply are comments.\n",
        );
        for (key, value) in self.entries() {
            let inapplicable = match key {
                "rate" => self.ensemble != EnsembleKind::Rate,
                "sigma" => self.ensemble != EnsembleKind::Stress,
                "n" | "rho" => self.init.is_some(),
                _ => false,
            };
            match value {
                Some(_) if inapplicable => {
                    let why = match key {
                        "n" | "rho" => "taken from init".to_owned(),
                        _ => format!(
                            "not used when ensemble = {}",
                            toml_string(self.ensemble.as_str())
                        ),
                    };
                    let _ = writeln!(out, "# {key}: {why}");
                }
                Some(v) => {
                    let _ = writeln!(out, "{key} = {}", v.to_toml());
                }
                None => {
                    let why = match key {
                        "strain" if self.time.is_none() => "not set (runs to strain 5)",
                        "dt" => "not set (automatic)",
                        _ => "not set",
                    };
                    let _ = writeln!(out, "# {key}: {why}");
                }
            }
        }
        out
    }

    /// Checks every range, `alpha`, the `init` file (extension, then
    /// existence) and `transient` against the strain target, in field order;
    /// returns the first problem. The rules that need to know which keys were
    /// set explicitly (ensemble-specific keys, `n`/`rho` with `init`) are
    /// checked by [`load`].
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_int("n", u64::try_from(self.n).unwrap_or(u64::MAX))?;
        check_float("rho", self.rho)?;
        check_float("sigma", self.sigma)?;
        check_float("rate", self.rate)?;
        if let Some(s) = self.strain {
            check_float("strain", s)?;
        }
        if let Some(t) = self.time {
            check_float("time", t)?;
        }
        if let Some(dt) = self.dt {
            check_float("dt", dt)?;
        }
        check_int("seed", self.seed)?;
        if let Some(path) = &self.init {
            check_init(path)?;
        }
        if self.alpha != 2.0 && self.alpha != 2.5 {
            return Err(ConfigError::NotAccepted {
                key: "alpha",
                value: num(self.alpha),
                expected: "2 or 2.5",
            });
        }
        check_float("d", self.d)?;
        check_float("d_gamma", self.d_gamma)?;
        check_float("aspect", self.aspect)?;
        check_float("transient", self.transient)?;
        if let Some(strain) = self.total_strain_target() {
            if self.transient >= strain {
                return Err(ConfigError::TransientNotBelowStrain {
                    transient: self.transient,
                    strain,
                    strain_defaulted: self.strain.is_none(),
                    transient_defaulted: false,
                });
            }
        }
        check_int("sample_every", self.sample_every)?;
        check_float("frame_every", self.frame_every)?;
        check_int("gx_every", self.gx_every)?;
        check_float("gx_bin", self.gx_bin)?;
        check_float("gx_slab", self.gx_slab)?;
        check_float("dt_safety", self.dt_safety)?;
        check_float("jam_tol", self.jam_tol)?;
        check_float("checkpoint_every", self.checkpoint_every)?;
        Ok(())
    }
}

/// The out-of-range error of `key` (a static key name) for a printed value.
fn out_of_range(key: &'static str, value: String) -> ConfigError {
    ConfigError::OutOfRange {
        key,
        value,
        accepted: key_spec(key).map_or("", |s| s.accepted),
    }
}

fn check_float(key: &'static str, x: f64) -> Result<(), ConfigError> {
    if let Some(KeySpec {
        bounds:
            Bounds::Float {
                lo,
                lo_closed,
                hi,
                hi_closed,
            },
        ..
    }) = key_spec(key)
    {
        let above = if *lo_closed { x >= *lo } else { x > *lo };
        let below = if *hi_closed { x <= *hi } else { x < *hi };
        if !(above && below) {
            return Err(out_of_range(key, num(x)));
        }
    }
    Ok(())
}

fn check_int(key: &'static str, x: u64) -> Result<(), ConfigError> {
    if let Some(KeySpec {
        bounds: Bounds::Int { lo, hi },
        ..
    }) = key_spec(key)
    {
        if x < *lo || x > *hi {
            return Err(out_of_range(key, x.to_string()));
        }
    }
    Ok(())
}

/// Extension (ASCII case-insensitive), then existence, of the `init` file.
fn check_init(path: &str) -> Result<(), ConfigError> {
    let ext = Path::new(path)
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    if !matches!(ext.as_deref(), Some("xyz" | "extxyz" | "gsd")) {
        return Err(ConfigError::InitExtension {
            path: path.to_owned(),
        });
    }
    match std::fs::metadata(path) {
        Ok(m) if m.is_file() => Ok(()),
        Ok(_) => Err(ConfigError::InitNotAFile {
            path: path.to_owned(),
        }),
        Err(_) => Err(ConfigError::InitNotFound {
            path: path.to_owned(),
        }),
    }
}

// ---------------------------------------------------------------------------
// Reading
// ---------------------------------------------------------------------------

/// Reads the optional TOML file, applies the `--set KEY=VALUE` overrides and
/// returns the validated configuration with its explicit keys.
///
/// Checks, first failure reported: reading and TOML syntax of the file,
/// unknown keys in the file, the `--set` arguments (form, key), value types,
/// the ensemble and `init` conflicts, then [`RunConfig::validate`].
pub fn load(config_path: Option<&Path>, sets: &[String]) -> Result<Resolved, ConfigError> {
    match config_path {
        None => load_str("", "(no file)", sets),
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read {
                path: path.to_owned(),
                kind: e.kind(),
                message: e.to_string(),
            })?;
            load_str(&text, &path.display().to_string(), sets)
        }
    }
}

/// [`load`] on TOML text; `origin` names the text in a syntax error (the path).
pub fn load_str(text: &str, origin: &str, sets: &[String]) -> Result<Resolved, ConfigError> {
    let mut table = text
        .parse::<toml::Table>()
        .map_err(|e| syntax_error(text, origin, &e))?;
    if let Some(key) = table.keys().find(|k| key_spec(k).is_none()) {
        return Err(ConfigError::UnknownKey { key: key.clone() });
    }
    for arg in sets {
        let (key, value) = parse_set(arg)?;
        table.insert(key, value);
    }
    resolve(&table)
}

fn syntax_error(text: &str, origin: &str, e: &toml::de::Error) -> ConfigError {
    let (line, column) = match e.span() {
        Some(span) => {
            let (l, c) = line_column(text, span.start);
            (Some(l), Some(c))
        }
        None => (None, None),
    };
    ConfigError::Syntax {
        origin: origin.to_owned(),
        line,
        column,
        message: e.message().lines().next().unwrap_or("").to_owned(),
    }
}

/// Splits one `--set KEY=VALUE` argument (whitespace around KEY and VALUE is
/// trimmed) and parses VALUE as a TOML value, falling back to the raw text as
/// a string; for the string keys a non-string TOML value is taken verbatim
/// too. Errors: no `=` or an empty key ([`ConfigError::SetSyntax`]), an
/// unknown key ([`ConfigError::UnknownKey`]).
pub fn parse_set(arg: &str) -> Result<(String, toml::Value), ConfigError> {
    let Some((key, raw)) = arg.split_once('=') else {
        return Err(ConfigError::SetSyntax {
            arg: arg.to_owned(),
        });
    };
    let key = key.trim();
    if key.is_empty() {
        return Err(ConfigError::SetSyntax {
            arg: arg.to_owned(),
        });
    }
    if key_spec(key).is_none() {
        return Err(ConfigError::UnknownKey {
            key: key.to_owned(),
        });
    }
    let raw = raw.trim();
    let string_key = matches!(key, "ensemble" | "scalar" | "init");
    let value = match raw.parse::<toml::Value>() {
        Ok(v) if !string_key || v.is_str() => v,
        _ => toml::Value::String(raw.to_owned()),
    };
    Ok((key.to_owned(), value))
}

/// Builds and validates a configuration from a table of configuration keys
/// (a parsed file with the overrides already merged in): types, conflicts,
/// then [`RunConfig::validate`]. Every key present counts as explicit.
pub fn resolve(table: &toml::Table) -> Result<Resolved, ConfigError> {
    let mut c = RunConfig::default();
    let mut explicit = BTreeSet::new();
    for (key, value) in table {
        let Some(spec) = key_spec(key) else {
            return Err(ConfigError::UnknownKey { key: key.clone() });
        };
        let k = spec.name;
        match k {
            "n" => {
                let n = get_uint(k, value, "a positive integer")?;
                c.n = usize::try_from(n).map_err(|_| out_of_range(k, n.to_string()))?;
            }
            "rho" => c.rho = get_float(k, value)?,
            "ensemble" => {
                c.ensemble = match get_str(k, value, "\"stress\" or \"rate\"")? {
                    "stress" => EnsembleKind::Stress,
                    "rate" => EnsembleKind::Rate,
                    _ => return Err(not_accepted(k, value, "\"stress\" or \"rate\"")),
                }
            }
            "sigma" => c.sigma = get_float(k, value)?,
            "rate" => c.rate = get_float(k, value)?,
            "strain" => c.strain = Some(get_float(k, value)?),
            "time" => c.time = Some(get_float(k, value)?),
            "dt" => c.dt = Some(get_float(k, value)?),
            "seed" => c.seed = get_uint(k, value, "a non-negative integer")?,
            "init" => c.init = Some(get_str(k, value, "a file path (a string)")?.to_owned()),
            "alpha" => c.alpha = get_float(k, value)?,
            "d" => c.d = get_float(k, value)?,
            "d_gamma" => c.d_gamma = get_float(k, value)?,
            "aspect" => c.aspect = get_float(k, value)?,
            "scalar" => {
                c.scalar = match get_str(k, value, "\"f64\" or \"f32\"")? {
                    "f64" => ScalarKind::F64,
                    "f32" => ScalarKind::F32,
                    _ => return Err(not_accepted(k, value, "\"f64\" or \"f32\"")),
                }
            }
            "transient" => c.transient = get_float(k, value)?,
            "sample_every" => c.sample_every = get_uint(k, value, "a positive integer")?,
            "frame_every" => c.frame_every = get_float(k, value)?,
            "gx_every" => c.gx_every = get_uint(k, value, "a positive integer")?,
            "gx_bin" => c.gx_bin = get_float(k, value)?,
            "gx_slab" => c.gx_slab = get_float(k, value)?,
            "dt_safety" => c.dt_safety = get_float(k, value)?,
            "jam_tol" => c.jam_tol = get_float(k, value)?,
            "checkpoint_every" => c.checkpoint_every = get_float(k, value)?,
            _ => return Err(ConfigError::UnknownKey { key: key.clone() }),
        }
        explicit.insert(k.to_owned());
    }
    check_conflicts(&c, &explicit)?;
    c.validate().map_err(|e| match e {
        ConfigError::TransientNotBelowStrain {
            transient,
            strain,
            strain_defaulted,
            ..
        } => ConfigError::TransientNotBelowStrain {
            transient,
            strain,
            strain_defaulted,
            transient_defaulted: !explicit.contains("transient"),
        },
        other => other,
    })?;
    Ok(Resolved {
        config: c,
        explicit,
    })
}

/// The rules that depend on which keys were set explicitly.
fn check_conflicts(c: &RunConfig, explicit: &BTreeSet<String>) -> Result<(), ConfigError> {
    let (key, value, needs) = match c.ensemble {
        EnsembleKind::Stress => ("rate", c.rate, EnsembleKind::Rate),
        EnsembleKind::Rate => ("sigma", c.sigma, EnsembleKind::Stress),
    };
    if explicit.contains(key) {
        return Err(ConfigError::WrongEnsemble {
            key,
            value: num(value),
            ensemble: c.ensemble,
            needs,
        });
    }
    if let Some(init) = &c.init {
        for (key, value) in [("n", c.n.to_string()), ("rho", num(c.rho))] {
            if explicit.contains(key) {
                return Err(ConfigError::TakenFromInit {
                    key,
                    value,
                    init: init.clone(),
                });
            }
        }
    }
    Ok(())
}

fn wrong_type(key: &'static str, value: &toml::Value, expected: &'static str) -> ConfigError {
    ConfigError::WrongType {
        key,
        value: show_value(value),
        expected,
    }
}

fn not_accepted(key: &'static str, value: &toml::Value, expected: &'static str) -> ConfigError {
    ConfigError::NotAccepted {
        key,
        value: show_value(value),
        expected,
    }
}

/// A float, or an integer taken as a float.
fn get_float(key: &'static str, value: &toml::Value) -> Result<f64, ConfigError> {
    match value {
        toml::Value::Float(x) => Ok(*x),
        // Exact up to 2^53, far beyond every accepted range.
        toml::Value::Integer(i) => Ok(*i as f64),
        other => Err(wrong_type(key, other, "a number")),
    }
}

/// A non-negative integer (a negative one is out of range, not a type error).
fn get_uint(
    key: &'static str,
    value: &toml::Value,
    expected: &'static str,
) -> Result<u64, ConfigError> {
    match value {
        toml::Value::Integer(i) => u64::try_from(*i).map_err(|_| out_of_range(key, i.to_string())),
        other => Err(wrong_type(key, other, expected)),
    }
}

fn get_str<'v>(
    key: &'static str,
    value: &'v toml::Value,
    expected: &'static str,
) -> Result<&'v str, ConfigError> {
    match value {
        toml::Value::String(s) => Ok(s),
        other => Err(wrong_type(key, other, expected)),
    }
}

// ---------------------------------------------------------------------------
// Tests
// ---------------------------------------------------------------------------

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    /// `tests/fixtures/config` of the workspace (beside this crate).
    fn fixtures() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/config")
    }

    /// The init fixture as the good fixtures name it (relative to the
    /// package directory, where cargo runs tests).
    const INIT_FIXTURE: &str = "../tests/fixtures/config/init/tiny.extxyz";

    fn sets(args: &[&str]) -> Vec<String> {
        args.iter().map(|s| (*s).to_owned()).collect()
    }

    fn err(text: &str, args: &[&str]) -> String {
        match load_str(text, "test.toml", &sets(args)) {
            Ok(r) => panic!("{text:?} {args:?} loaded: {:?}", r.config),
            Err(e) => {
                let m = e.to_string();
                assert!(!m.contains('\n') && !m.contains('\r'), "two lines: {m:?}");
                m
            }
        }
    }

    fn ok(text: &str, args: &[&str]) -> Resolved {
        match load_str(text, "test.toml", &sets(args)) {
            Ok(r) => r,
            Err(e) => panic!("{text:?} {args:?}: {e}"),
        }
    }

    fn write_tmp(dir: &tempfile::TempDir, name: &str, text: &str) -> PathBuf {
        let p = dir.path().join(name);
        std::fs::write(&p, text).expect("write temp file");
        p
    }

    fn assert_bit_identical(a: &RunConfig, b: &RunConfig) {
        assert_eq!(a, b);
        // PartialEq on f64 cannot see -0.0 vs 0.0; the bits can.
        let bits = |c: &RunConfig| -> Vec<(&'static str, Option<u64>)> {
            c.entries()
                .iter()
                .map(|(k, v)| {
                    let b = match v {
                        Some(Scalar::Float(x)) => Some(x.to_bits()),
                        Some(Scalar::Int(i)) => Some(*i),
                        Some(Scalar::Str(_)) => Some(0),
                        None => None,
                    };
                    (*k, b)
                })
                .collect()
        };
        assert_eq!(bits(a), bits(b));
    }

    // -- fixtures ----------------------------------------------------------

    #[test]
    fn every_bad_fixture_gives_its_message_on_one_line() {
        let dir = fixtures().join("bad");
        let table = std::fs::read_to_string(dir.join("expected.tsv")).expect("bad/expected.tsv");
        let mut listed = BTreeSet::new();
        let mut count = 0;
        for (i, row) in table.lines().enumerate() {
            if row.trim().is_empty() || row.starts_with('#') {
                continue;
            }
            let (file, expected) = row
                .split_once('\t')
                .unwrap_or_else(|| panic!("expected.tsv line {}: no tab", i + 1));
            listed.insert(file.to_owned());
            let path = dir.join(file);
            let e = load(Some(&path), &[]).expect_err(file);
            let m = e.to_string();
            assert!(!m.contains('\n'), "{file}: message spans lines: {m:?}");
            assert!(
                m.contains(expected),
                "{file}: message {m:?} lacks {expected:?}"
            );
            count += 1;
        }
        assert!(count >= 15, "only {count} bad cases");
        for entry in std::fs::read_dir(&dir).expect("bad/") {
            let name = entry
                .expect("entry")
                .file_name()
                .to_string_lossy()
                .into_owned();
            if name.ends_with(".toml") {
                assert!(
                    listed.contains(&name),
                    "bad/{name} has no row in expected.tsv"
                );
            }
        }
    }

    #[test]
    fn every_good_fixture_loads_and_round_trips() {
        let dir = fixtures().join("good");
        let tmp = tempfile::tempdir().expect("tempdir");
        let mut count = 0;
        for entry in std::fs::read_dir(&dir).expect("good/") {
            let path = entry.expect("entry").path();
            if path.extension().and_then(|e| e.to_str()) != Some("toml") {
                continue;
            }
            let r = load(Some(&path), &[]).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            let written = write_tmp(&tmp, "config.toml", &r.config.to_toml());
            let back = load(Some(&written), &[]).unwrap_or_else(|e| panic!("reload: {e}"));
            assert_bit_identical(&back.config, &r.config);
            count += 1;
        }
        assert!(count >= 4, "only {count} good fixtures");
    }

    #[test]
    fn good_fixtures_mean_what_they_say() {
        let good = fixtures().join("good");
        let empty = load(Some(&good.join("empty.toml")), &[]).expect("empty");
        assert_eq!(empty.config, RunConfig::default());
        assert!(empty.explicit.is_empty());

        let stress = load(Some(&good.join("stress_full.toml")), &[]).expect("stress_full");
        assert_eq!(stress.config.ensemble, EnsembleKind::Stress);
        assert_eq!(stress.config.n, 1024);
        assert_eq!(stress.config.sigma, 1e-4);
        assert!(stress.is_explicit("sigma") && !stress.is_explicit("rate"));

        let rate = load(Some(&good.join("rate.toml")), &[]).expect("rate");
        assert_eq!(rate.config.ensemble, EnsembleKind::Rate);
        assert_eq!(rate.config.rate, 1e-5);
        assert_eq!(rate.config.strain, Some(20.0));

        let all = load(Some(&good.join("all_keys.toml")), &[]).expect("all_keys");
        assert_eq!(all.config.init.as_deref(), Some(INIT_FIXTURE));
        // every key but those that all_keys.toml cannot set (see the file)
        let missing: Vec<_> = key_names().filter(|k| !all.is_explicit(k)).collect();
        assert_eq!(missing, ["n", "rho", "sigma"]);
        // and stress_full.toml sets those three
        assert!(["n", "rho", "sigma"].iter().all(|k| stress.is_explicit(k)));

        let time = load(Some(&good.join("time_only.toml")), &[]).expect("time_only");
        assert_eq!(time.config.total_strain_target(), None);
        assert_eq!(time.config.time, Some(1000.0));
    }

    // -- messages ------------------------------------------------------------

    #[test]
    fn message_shapes() {
        assert_eq!(
            err("sigma = -0.001", &[]),
            "sigma = -0.001 is out of range: accepted (0, 10]"
        );
        assert_eq!(
            err("n = \"abc\"", &[]),
            "n = \"abc\" has the wrong type: expected a positive integer"
        );
        assert!(err("sigmaa = 1", &[])
            .starts_with("unknown key \"sigmaa\" (accepted keys: n, rho, ensemble, sigma, rate,"));
        assert_eq!(
            err("ensemble = \"foo\"", &[]),
            "ensemble = \"foo\" is not accepted: expected \"stress\" or \"rate\""
        );
        assert_eq!(
            err("alpha = 3", &[]),
            "alpha = 3 is not accepted: expected 2 or 2.5"
        );
        assert_eq!(
            err("strain = 5\ntransient = 6", &[]),
            "transient = 6 must be below strain = 5"
        );
        assert_eq!(
            err("init = \"x.xyz\"", &[]),
            "init = \"x.xyz\": file not found"
        );
        assert_eq!(
            err("init = \"x.txt\"", &[]),
            "init = \"x.txt\": expected an extended XYZ (.xyz, .extxyz) or GSD (.gsd) file"
        );
        assert_eq!(
            err("rho = = 1", &[]),
            "test.toml: TOML syntax error at line 1, column 7: extra `=`, expected nothing"
        );
        let m = err("rate = 1e-3", &[]);
        assert!(
            m.starts_with("rate = 0.001 is set, but ensemble = \"stress\""),
            "{m}"
        );
        assert!(m.contains("rate") && m.contains("ensemble"));
        let m = err("ensemble = \"rate\"\nsigma = 1e-3", &[]);
        assert!(
            m.starts_with("sigma = 0.001 is set, but ensemble = \"rate\""),
            "{m}"
        );
        let m = err(&format!("init = \"{INIT_FIXTURE}\"\nn = 64"), &[]);
        assert!(m.starts_with("n = 64 conflicts with init"), "{m}");
        assert!(m.ends_with("n is taken from init; remove one"), "{m}");
        let m = err(&format!("init = \"{INIT_FIXTURE}\"\nrho = 0.8"), &[]);
        assert!(m.ends_with("rho is taken from init; remove one"), "{m}");
    }

    #[test]
    fn non_finite_and_odd_numbers_are_refused_by_name() {
        assert_eq!(
            err("sigma = nan", &[]),
            "sigma = nan is out of range: accepted (0, 10]"
        );
        assert_eq!(
            err("rho = inf", &[]),
            "rho = inf is out of range: accepted (0, 1.5]"
        );
        assert_eq!(
            err("strain = -inf", &[]),
            "strain = -inf is out of range: accepted (0, 1e7]"
        );
        assert_eq!(
            err("alpha = nan", &[]),
            "alpha = nan is not accepted: expected 2 or 2.5"
        );
        assert_eq!(
            err("dt = 0", &[]),
            "dt = 0 is out of range: accepted (0, 1]"
        );
        assert_eq!(
            err("dt = -0.0", &[]),
            "dt = -0 is out of range: accepted (0, 1]"
        );
        assert_eq!(
            err("dt = 2", &[]),
            "dt = 2 is out of range: accepted (0, 1]"
        );
        assert_eq!(
            err("n = -5", &[]),
            "n = -5 is out of range: accepted [4, 10000000]"
        );
        assert_eq!(
            err("n = 1.5", &[]),
            "n = 1.5 has the wrong type: expected a positive integer"
        );
        assert_eq!(
            err("n = 256.0", &[]),
            "n = 256.0 has the wrong type: expected a positive integer"
        );
        assert_eq!(
            err("seed = -1", &[]),
            "seed = -1 is out of range: accepted [0, 9223372036854775807]"
        );
        assert_eq!(
            err("time = 1e300", &[]),
            "time = 1e300 is out of range: accepted (0, 1e12]"
        );
        assert_eq!(
            err("sigma = [1e-3, 1e-4]", &[]),
            "sigma = [0.001, 1e-4] has the wrong type: expected a number"
        );
        assert_eq!(
            err("sigma = 1979-05-27", &[]),
            "sigma = 1979-05-27 has the wrong type: expected a number"
        );
        assert_eq!(
            err("rho = { a = 1 }", &[]),
            "rho = { a = 1 } has the wrong type: expected a number"
        );
        assert_eq!(
            err("transient = 5", &[]),
            "transient = 5 must be below strain = 5 (the default when neither strain nor time is set)"
        );
        // only time set: transient is bounded by its own range alone
        ok("time = 10\ntransient = 100", &[]);
        // a long value is cut, and a string with a line break stays on one line
        let m = err(&format!("sigma = [{}]", vec!["1"; 200].join(", ")), &[]);
        assert!(
            m.contains("...] has the wrong type") || m.contains("... has the wrong type"),
            "{m}"
        );
        let m = err("init = \"a\\nb.txt\"", &[]);
        assert_eq!(
            m,
            "init = \"a\\nb.txt\": expected an extended XYZ (.xyz, .extxyz) or GSD (.gsd) file"
        );
        let m = err("\"bad\nkey\" = 1", &[]);
        assert!(
            m.starts_with("test.toml: TOML syntax error at line 1"),
            "{m}"
        );
        let m = err("\"odd\\tkey\" = 1", &[]);
        assert!(m.starts_with("unknown key \"odd\\tkey\""), "{m}");
    }

    #[test]
    fn unknown_tables_and_dotted_keys_are_unknown_keys() {
        assert!(err("[run]\nn = 64", &[]).starts_with("unknown key \"run\""));
        assert!(err("run.n = 64", &[]).starts_with("unknown key \"run\""));
        assert!(err("", &["run.n=64"]).starts_with("unknown key \"run.n\""));
    }

    #[test]
    fn read_errors() {
        let tmp = tempfile::tempdir().expect("tempdir");
        let missing = tmp.path().join("nope.toml");
        let e = load(Some(&missing), &[]).expect_err("missing");
        let m = e.to_string();
        assert!(
            m.starts_with(&format!("cannot read {}: ", missing.display())),
            "{m}"
        );
        assert!(matches!(
            e,
            ConfigError::Read {
                kind: std::io::ErrorKind::NotFound,
                ..
            }
        ));
        let dir_as_file = load(Some(tmp.path()), &[]).expect_err("a directory");
        assert!(dir_as_file.to_string().starts_with("cannot read "));
        let p = tmp.path().join("bin.toml");
        std::fs::write(&p, [0xff_u8, 0xfe, b'\n']).expect("write");
        assert!(load(Some(&p), &[])
            .expect_err("binary")
            .to_string()
            .starts_with("cannot read "));
    }

    #[test]
    fn init_checks() {
        let tmp = tempfile::tempdir().expect("tempdir");
        let dir = tmp.path().join("dir.xyz");
        std::fs::create_dir(&dir).expect("mkdir");
        let d = dir.display().to_string();
        let m = err("", &[&format!("init={d}")]);
        assert_eq!(m, format!("init = {}: not a regular file", toml_string(&d)));
        for name in ["a.xyz", "b.EXTXYZ", "c.gsd"] {
            let p = write_tmp(&tmp, name, "");
            let r = ok("", &[&format!("init={}", p.display())]);
            assert_eq!(r.config.init.as_deref(), Some(p.to_str().expect("utf-8")));
        }
        assert!(err("init = \"noext\"", &[]).contains("expected an extended XYZ"));
        assert!(err("init = 3", &[]).starts_with("init = 3 has the wrong type"));
    }

    #[test]
    fn key_of_errors() {
        let e = load_str("sigma = 0", "x", &[]).expect_err("range");
        assert_eq!(e.key(), Some("sigma"));
        let e = load_str("", "x", &sets(&["init=a.txt"])).expect_err("ext");
        assert_eq!(e.key(), Some("init"));
        let e = load_str("x = = 1", "x", &[]).expect_err("syntax");
        assert_eq!(e.key(), None);
    }

    // -- --set -------------------------------------------------------------

    #[test]
    fn set_values_are_toml_or_strings() {
        let r = ok(
            "",
            &[
                "sigma=1e-4",
                "strain=20",
                "dt=0.01",
                "scalar=f32",
                "seed=42",
                "transient = 2.5",
            ],
        );
        let c = &r.config;
        assert_eq!(c.sigma, 1e-4);
        assert_eq!(c.strain, Some(20.0));
        assert_eq!(c.dt, Some(0.01));
        assert_eq!(c.scalar, ScalarKind::F32);
        assert_eq!(c.seed, 42);
        assert_eq!(c.transient, 2.5);
        let expect: BTreeSet<String> = ["sigma", "strain", "dt", "scalar", "seed", "transient"]
            .iter()
            .map(|s| (*s).to_owned())
            .collect();
        assert_eq!(r.explicit, expect);

        let r = ok("", &["ensemble=rate", "rate=1e-3"]);
        assert_eq!(r.config.ensemble, EnsembleKind::Rate);
        assert_eq!(r.config.rate, 1e-3);
        let r = ok("", &["ensemble=\"rate\""]);
        assert_eq!(r.config.ensemble, EnsembleKind::Rate);

        // init: a bare path, then one that would parse as a TOML number
        let tmp = tempfile::tempdir().expect("tempdir");
        let p = write_tmp(&tmp, "final.xyz", "");
        let r = ok("", &[&format!("init={}", p.display())]);
        assert_eq!(r.config.init, Some(p.display().to_string()));
        assert_eq!(
            parse_set("init=inf").expect("set").1,
            toml::Value::String("inf".into())
        );
        assert_eq!(
            parse_set("init=2024").expect("set").1,
            toml::Value::String("2024".into())
        );
        assert_eq!(
            parse_set("scalar=f32").expect("set").1,
            toml::Value::String("f32".into())
        );
        assert_eq!(
            parse_set("n=abc").expect("set").1,
            toml::Value::String("abc".into())
        );
        assert_eq!(
            parse_set("n = 64").expect("set").1,
            toml::Value::Integer(64)
        );
        assert_eq!(
            parse_set("sigma=").expect("set").1,
            toml::Value::String(String::new())
        );
        assert_eq!(
            err("", &["n=abc"]),
            "n = \"abc\" has the wrong type: expected a positive integer"
        );
        assert_eq!(
            err("", &["sigma=-1e-3"]),
            "sigma = -0.001 is out of range: accepted (0, 10]"
        );
        assert_eq!(
            err("", &["ensemble=foo"]),
            "ensemble = \"foo\" is not accepted: expected \"stress\" or \"rate\""
        );
    }

    #[test]
    fn set_overrides_file_and_last_set_wins() {
        let r = ok("sigma = 1e-3\nn = 64", &["sigma=2e-3", "n=128", "n=512"]);
        assert_eq!(r.config.sigma, 2e-3);
        assert_eq!(r.config.n, 512);
        // an override can repair a bad file value
        ok("sigma = -1", &["sigma=1e-3"]);
        // and switch the ensemble of a stress file (sigma then conflicts)
        let m = err("sigma = 1e-3", &["ensemble=rate"]);
        assert!(
            m.starts_with("sigma = 0.001 is set, but ensemble = \"rate\""),
            "{m}"
        );
    }

    #[test]
    fn set_syntax_errors_name_the_argument() {
        assert_eq!(
            err("", &["sigma"]),
            "--set \"sigma\": expected KEY=VALUE, e.g. --set sigma=1e-4"
        );
        assert!(err("", &["=3"]).starts_with("--set \"=3\": expected KEY=VALUE"));
        assert!(err("", &["sigmaa=1"]).starts_with("unknown key \"sigmaa\" (accepted keys: n, "));
        assert!(!err("", &["a\nb"]).contains('\n'));
        assert!(!err("", &["n=\"a\nb\""]).contains('\n'));
    }

    // -- writing -----------------------------------------------------------

    /// A config with every field away from its default, bits chosen to be hard.
    fn unusual(ensemble: EnsembleKind, init: Option<String>) -> RunConfig {
        let d = RunConfig::default();
        RunConfig {
            n: if init.is_some() { d.n } else { 9_999_999 },
            rho: if init.is_some() {
                d.rho
            } else {
                0.841_500_000_000_000_1
            },
            ensemble,
            sigma: if ensemble == EnsembleKind::Stress {
                1.234_567_890_123_456_7e-5
            } else {
                d.sigma
            },
            rate: if ensemble == EnsembleKind::Rate {
                5e-324
            } else {
                d.rate
            },
            strain: Some(1e7),
            time: Some(0.1 + 0.2),
            dt: Some(f64::MIN_POSITIVE),
            seed: SEED_MAX,
            init,
            alpha: 2.5,
            d: 1e3,
            d_gamma: 0.001,
            aspect: 0.25,
            scalar: ScalarKind::F32,
            transient: 9_999_999.999_999_998,
            sample_every: 1_000_000_000,
            frame_every: 0.0,
            gx_every: 1,
            gx_bin: 1.0 / 3.0,
            gx_slab: 9.999_999_999_999_998,
            dt_safety: 0.9,
            jam_tol: 1e-2,
            checkpoint_every: 1e6,
        }
    }

    fn round_trip(c: &RunConfig) -> RunConfig {
        c.validate()
            .unwrap_or_else(|e| panic!("fixture config invalid: {e}"));
        let tmp = tempfile::tempdir().expect("tempdir");
        let p = write_tmp(&tmp, "config.toml", &c.to_toml());
        let back = load(Some(&p), &[]).unwrap_or_else(|e| panic!("{e}\n{}", c.to_toml()));
        // the serde path reads the same file to the same config
        let serde: RunConfig = toml::from_str(&c.to_toml()).expect("serde reads to_toml");
        assert_bit_identical(&serde, c);
        back.config
    }

    #[test]
    fn to_toml_round_trip_is_exact() {
        let defaults = RunConfig::default();
        assert_bit_identical(&round_trip(&defaults), &defaults);
        for c in [
            unusual(EnsembleKind::Stress, None),
            unusual(EnsembleKind::Rate, None),
            unusual(EnsembleKind::Rate, Some(INIT_FIXTURE.to_owned())),
        ] {
            assert_bit_identical(&round_trip(&c), &c);
        }
        // pseudo-random values spread over each range
        let mut state = 0x9E37_79B9_7F4A_7C15_u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut tried = 0;
        for _ in 0..200 {
            let mut c = defaults.clone();
            let mut u = || (next() >> 11) as f64 / (1u64 << 53) as f64; // [0, 1)
            let log = |u: f64, lo: f64, hi: f64| (lo.ln() + u * (hi.ln() - lo.ln())).exp();
            c.n = 4 + (u() * 1e7) as usize % 9_999_996;
            c.rho = log(u(), 1e-9, 1.5);
            c.sigma = log(u(), 1e-300, 10.0);
            c.strain = Some(log(u(), 1e-3, 1e7));
            c.time = if u() < 0.5 {
                None
            } else {
                Some(log(u(), 1e-200, 1e12))
            };
            c.dt = if u() < 0.5 {
                None
            } else {
                Some(log(u(), 1e-300, 1.0))
            };
            c.d = log(u(), 1e-300, 1e3);
            c.aspect = 0.25 + u() * 3.75;
            c.transient = u() * c.strain.unwrap_or(5.0) * 0.99;
            c.gx_bin = log(u(), 1e-12, 10.0);
            c.jam_tol = log(u(), 1e-320, 1e-2);
            c.seed = next() >> 1;
            if c.validate().is_ok() {
                assert_bit_identical(&round_trip(&c), &c);
                tried += 1;
            }
        }
        assert!(tried >= 190, "only {tried} random configs were valid");
    }

    #[test]
    fn to_toml_lists_keys_in_order_and_comments_inapplicable_ones() {
        let text = RunConfig::default().to_toml();
        let keys: Vec<&str> = text
            .lines()
            .filter(|l| !l.starts_with('#'))
            .filter_map(|l| l.split(" = ").next())
            .collect();
        let expected: Vec<&str> = key_names()
            .filter(|k| !["rate", "strain", "time", "dt", "init"].contains(k))
            .collect();
        assert_eq!(keys, expected);
        assert!(text.contains("# rate: not used when ensemble = \"stress\"\n"));
        assert!(text.contains("# strain: not set (runs to strain 5)\n"));
        assert!(text.contains("jam_tol = 1e-6\n") && text.contains("sigma = 0.001\n"));
        assert!(text.contains("d = 1.0\n") && text.contains("checkpoint_every = 60.0\n"));
        let c = unusual(EnsembleKind::Rate, Some("a\"b\\c\td\u{7f}é.xyz".to_owned()));
        let text = c.to_toml();
        assert!(
            text.contains("# n: taken from init\n# rho: taken from init\n"),
            "{text}"
        );
        assert!(text.contains("# sigma: not used when ensemble = \"rate\"\n"));
        assert!(
            text.contains("init = \"a\\\"b\\\\c\\td\\u007Fé.xyz\"\n"),
            "{text}"
        );
        assert!(text.contains("rate = 5e-324\n"));
    }

    #[test]
    fn python_tomllib_reads_to_toml_bit_exactly() {
        let Ok(status) = std::process::Command::new("python3")
            .args(["-c", "import tomllib"])
            .output()
        else {
            eprintln!("SKIPPED: python3 not found; tomllib check not run");
            return;
        };
        if !status.status.success() {
            eprintln!("SKIPPED: python3 has no tomllib (needs 3.11+); check not run");
            return;
        }
        let tmp = tempfile::tempdir().expect("tempdir");
        let init = "tricky \"quote\" \\back\\ tab\tdel\u{7f} ünï.xyz".to_owned();
        for c in [
            RunConfig::default(),
            unusual(EnsembleKind::Stress, None),
            unusual(EnsembleKind::Rate, Some(init.clone())),
        ] {
            let p = write_tmp(&tmp, "config.toml", &c.to_toml());
            // the plain check of the brief
            let plain = std::process::Command::new("python3")
                .args([
                    "-c",
                    "import tomllib,sys; tomllib.load(open(sys.argv[1],\"rb\"))",
                ])
                .arg(&p)
                .output()
                .expect("python3 runs");
            assert!(
                plain.status.success(),
                "{}",
                String::from_utf8_lossy(&plain.stderr)
            );
            // and the values: floats as their bit patterns, strings as code points
            let script = "import tomllib,sys,struct\n\
                d = tomllib.load(open(sys.argv[1], 'rb'))\n\
                for k, v in d.items():\n\
                \x20   if isinstance(v, float): v = 'f%d' % struct.unpack('<Q', struct.pack('<d', v))[0]\n\
                \x20   elif isinstance(v, int): v = 'i%d' % v\n\
                \x20   else: v = 's' + ','.join(str(ord(ch)) for ch in v)\n\
                \x20   print(k, v)\n";
            let out = std::process::Command::new("python3")
                .args(["-c", script])
                .arg(&p)
                .output()
                .expect("python3 runs");
            assert!(
                out.status.success(),
                "{}",
                String::from_utf8_lossy(&out.stderr)
            );
            let got: Vec<String> = String::from_utf8_lossy(&out.stdout)
                .lines()
                .map(str::to_owned)
                .collect();
            let text = c.to_toml();
            let written: BTreeSet<&str> = text
                .lines()
                .filter(|l| !l.starts_with('#'))
                .filter_map(|l| l.split(" = ").next())
                .collect();
            let want: Vec<String> = c
                .entries()
                .iter()
                .filter(|(k, _)| written.contains(k))
                .filter_map(|(k, v)| {
                    let v = match v.as_ref()? {
                        Scalar::Float(x) => format!("f{}", x.to_bits()),
                        Scalar::Int(i) => format!("i{i}"),
                        Scalar::Str(s) => {
                            let codes: Vec<String> =
                                s.chars().map(|ch| u32::from(ch).to_string()).collect();
                            format!("s{}", codes.join(","))
                        }
                    };
                    Some(format!("{k} {v}"))
                })
                .collect();
            assert_eq!(got, want);
        }
    }

    // -- the key table -----------------------------------------------------

    #[test]
    fn key_table_matches_struct_serde_and_ranges() {
        let names: Vec<&str> = key_names().collect();
        let entry_names: Vec<&str> = RunConfig::default().entries().iter().map(|e| e.0).collect();
        assert_eq!(names, entry_names);
        // serde field names (every option set, so none is skipped)
        let mut c = unusual(EnsembleKind::Stress, Some("x.xyz".into()));
        c.init = Some("x.xyz".into());
        let v = toml::Value::try_from(&c).expect("serialize");
        let serde_names: BTreeSet<&str> = v
            .as_table()
            .expect("table")
            .keys()
            .map(String::as_str)
            .collect();
        assert_eq!(serde_names, names.iter().copied().collect::<BTreeSet<_>>());
        // the printed ranges say what the bounds check
        for k in &KEYS {
            match k.bounds {
                Bounds::Float {
                    lo,
                    lo_closed,
                    hi,
                    hi_closed,
                } => {
                    if k.name == "transient" {
                        continue; // printed as [0, strain)
                    }
                    let a = k.accepted;
                    let (open, close) = (a.chars().next(), a.chars().last());
                    assert_eq!(open, Some(if lo_closed { '[' } else { '(' }), "{}", k.name);
                    assert_eq!(close, Some(if hi_closed { ']' } else { ')' }), "{}", k.name);
                    let inner = &a[1..a.len() - 1];
                    let (l, h) = inner.split_once(", ").expect("two bounds");
                    assert_eq!(l.parse::<f64>().ok(), Some(lo), "{}", k.name);
                    assert_eq!(h.parse::<f64>().ok(), Some(hi), "{}", k.name);
                }
                Bounds::Int { lo, hi } => {
                    assert_eq!(k.accepted, format!("[{lo}, {hi}]"), "{}", k.name)
                }
                Bounds::Other => {}
            }
        }
    }

    #[test]
    fn defaults_are_valid_and_strain_target() {
        let d = RunConfig::default();
        d.validate().expect("defaults valid");
        assert_eq!(d.total_strain_target(), Some(DEFAULT_STRAIN));
        let c = RunConfig {
            time: Some(3.0),
            ..d.clone()
        };
        assert_eq!(c.total_strain_target(), None);
        let c = RunConfig {
            time: Some(3.0),
            strain: Some(7.0),
            ..d
        };
        assert_eq!(c.total_strain_target(), Some(7.0));
    }

    #[test]
    fn validate_catches_programmatic_configs() {
        let c = RunConfig {
            n: 3,
            ..RunConfig::default()
        };
        assert_eq!(
            c.validate().expect_err("n").to_string(),
            "n = 3 is out of range: accepted [4, 10000000]"
        );
        let c = RunConfig {
            seed: u64::MAX,
            ..RunConfig::default()
        };
        assert!(c
            .validate()
            .expect_err("seed")
            .to_string()
            .starts_with("seed = 18446744073709551615 is out of range"));
        let c = RunConfig {
            gx_slab: f64::NAN,
            ..RunConfig::default()
        };
        assert_eq!(
            c.validate().expect_err("nan").to_string(),
            "gx_slab = nan is out of range: accepted (0, 10]"
        );
    }

    #[test]
    fn help_text_has_one_line_per_key() {
        let h = help_text();
        let lines: Vec<&str> = h.lines().skip(1).collect();
        assert_eq!(lines.len(), KEYS.len());
        for (line, k) in lines.iter().zip(KEYS.iter()) {
            assert!(line.trim_start().starts_with(k.name), "{line}");
            assert!(
                line.contains(k.accepted) && line.contains(k.meaning),
                "{line}"
            );
        }
        assert!(h.contains("  n                256 "));
        assert!(h.contains("  ensemble         \"stress\" "));
        assert!(h.contains("  dt               automatic "));
    }

    #[test]
    fn no_panic_on_odd_input() {
        let odd = [
            "",
            "\u{feff}",
            "n = 99999999999999999999",
            "n = 0x7fffffffffffffff",
            "n = 10000001",
            "seed = 9223372036854775807",
            "sigma = 1e999",
            "sigma = -0.0",
            "a.b.c = 1",
            "[[n]]",
            "n = [[[[[[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]]]]]",
            "init = \"\"",
            "init = \"/\"",
            "init = \".xyz\"",
            "\"\" = 1",
            "n = 1979-05-27T07:32:00Z",
            "x = \"\\u00e9\"\n\"é\" = 2",
        ];
        for text in odd {
            if let Err(e) = load_str(text, "odd", &[]) {
                assert!(!e.to_string().contains('\n'));
            }
        }
        let deep = format!("n = {}{}", "[".repeat(100_000), "]".repeat(100_000));
        assert!(load_str(&deep, "deep", &[]).is_err());
        for arg in [
            "",
            "=",
            "==",
            "n==",
            "init==",
            "\u{0}=1",
            "n=\u{0}",
            "sigma=[[[[1]]]]",
        ] {
            let _ = load_str("", "odd", &sets(&[arg]));
        }
        let m = err("n = [[[[[[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]]]]]", &[]);
        assert!(m.len() < 200, "{m}");
    }
}
