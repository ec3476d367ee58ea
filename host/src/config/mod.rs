//! Run configuration of `shearjam run`.
//!
//! This module owns everything between the user's words and one validated
//! [`RunConfig`]: the configuration keys, each declared once in the table of
//! `keys.rs` (name, type, default, accepted values, meaning; see
//! [`help_text`]), reading the TOML file, applying the `--set KEY=VALUE`
//! overrides, type and range checks, the cross-key rules (ensemble-specific
//! keys, `init` against `n`/`rho`, `transient` against `strain`), the
//! one-line error messages of [`ConfigError`], and writing the fully
//! resolved configuration back as TOML 1.0 ([`RunConfig::to_toml`]) so that
//! a run directory can be reloaded exactly.
//!
//! The validated [`RunConfig`] holds the keys as the run uses them: the
//! string choices as enums ([`EnsembleKind`], [`ScalarKind`]), `alpha` as the
//! kernel's [`Potential`], `init` as an [`InitFile`], the numbers in their
//! ranges. It does not read the `init` file (it only checks that it exists
//! and has a known extension), choose the automatic time step, or judge
//! stability: those belong to the run.
//!
//! Files: `keys.rs` the table and the key types, `kinds.rs` the machinery
//! the table is expanded with (and the order of the checks), `error.rs`
//! the errors, `text.rs` the TOML literals and one-line renderings.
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
//!   string. For the text keys (the string choices `ensemble`, `scalar`, and
//!   `init`) a value that parses as something other than a TOML string is
//!   also taken verbatim, so `--set init=2024.xyz` or `--set init=inf` name
//!   files.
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

#![deny(missing_docs)]

mod error;
mod keys;
mod kinds;
#[cfg(test)]
mod tests;
mod text;

use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::Path;

pub use error::ConfigError;
pub use keys::{
    EnsembleKind, GsdPrecision, InitFile, IntegratorKind, RunConfig, ScalarKind, DEFAULT_TOLERANCE,
};
pub use shearjam_kernel::Potential;

use keys::Given;
pub(crate) use text::num;
use text::{line_column, toml_string};

/// Total strain run when neither `strain` nor `time` is given.
pub const DEFAULT_STRAIN: f64 = 10.0;

/// The `max_strain` of a run that sets none of `strain`, `time` and
/// `max_strain`: the default run goes on past [`DEFAULT_STRAIN`] until its
/// error bar has converged, so that it passes its own checks (at N = 256,
/// rho = 0.83, sigma = 1e-3 it converged between strain 13.8 and 27.4 for
/// seeds 1-5, where strain 5 and 20 did not; a fixed strain 20 failed for
/// four seeds of five). A run that sets any of the three keeps its own.
pub const DEFAULT_MAX_STRAIN: f64 = 60.0;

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

/// The configuration keys, in the order of [`RunConfig`]'s fields.
pub fn key_names() -> impl Iterator<Item = &'static str> {
    keys::NAMES.into_iter()
}

/// Help for `shearjam run --help` (clap `after_help`): a header, then one line
/// per key with its name, default, accepted range and meaning.
pub fn help_text() -> String {
    let mut out = String::from(
        "Configuration keys (TOML file, then --set KEY=VALUE overrides; KEY  DEFAULT  ACCEPTED  MEANING):\n",
    );
    for (doc, (_, default)) in keys::docs().iter().zip(RunConfig::default().literals()) {
        let default = default.unwrap_or_else(|| doc.unset.to_owned());
        let _ = writeln!(
            out,
            "  {:<16} {:<13} {:<26} {}",
            doc.name, default, doc.accepted, doc.meaning
        );
    }
    out
}

// ---------------------------------------------------------------------------
// The rules between keys, and writing
// ---------------------------------------------------------------------------

impl RunConfig {
    /// Total strain the run aims for: `strain`, or [`DEFAULT_STRAIN`] when
    /// neither `strain` nor `time` is set; `None` when only `time` bounds the run.
    pub fn total_strain_target(&self) -> Option<f64> {
        match (self.strain, self.time) {
            (Some(s), _) => Some(s),
            (None, None) => Some(DEFAULT_STRAIN),
            (None, Some(_)) => None,
        }
    }

    /// The strain up to which the run goes on past its strain target until
    /// its error bar converges: `max_strain`, or [`DEFAULT_MAX_STRAIN`] when
    /// none of `strain`, `time` and `max_strain` is set; `None`: the run
    /// stops at its target.
    pub fn max_strain_target(&self) -> Option<f64> {
        match (self.max_strain, self.strain, self.time) {
            (Some(m), _, _) => Some(m),
            (None, None, None) => Some(DEFAULT_MAX_STRAIN),
            _ => None,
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
        for (key, value) in self.literals() {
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
                    let _ = writeln!(out, "{key} = {v}");
                }
                // Not written when unset: the configurations of every
                // other integrator read (and hash) as they did before the key.
                None if key == "tolerance" && !self.integrator.implicit() => {}
                None => {
                    let why = match key {
                        "strain" if self.time.is_none() => {
                            "not set (runs to strain 10, then on until the error bar converges, at most 60)"
                        }
                        "dt" => "not set (automatic)",
                        "tolerance" => "not set (1e-5)",
                        _ => "not set",
                    };
                    let _ = writeln!(out, "# {key}: {why}");
                }
            }
        }
        out
    }

    /// The keys whose values differ between `self` and `other`, in table
    /// order, with both values as TOML literals (`unset` for an unset option).
    pub fn differences(&self, other: &RunConfig) -> Vec<(&'static str, String, String)> {
        self.literals()
            .into_iter()
            .zip(other.literals())
            .filter(|((_, a), (_, b))| a != b)
            .map(|((key, a), (_, b))| {
                let show = |v: Option<String>| v.unwrap_or_else(|| "unset".to_owned());
                (key, show(a), show(b))
            })
            .collect()
    }

    /// Checks every range, the `init` file (extension, then existence) and
    /// `transient` against the strain target, in field order; returns the
    /// first problem. The rules that need to know which keys were set
    /// explicitly (ensemble-specific keys, `n`/`rho` with `init`) are
    /// checked by [`load`]. (`alpha`, `ensemble` and `scalar` cannot hold a
    /// value that is not accepted.)
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.check_keys()
    }

    /// The rules between keys that are checked right after `key` in the
    /// table-order checks: `transient` below the strain target (so after
    /// `strain`, `time` and `transient` are checked themselves).
    fn rules_after(&self, key: &str) -> Result<(), ConfigError> {
        if key == "max_strain" {
            if let Some(max_strain) = self.max_strain {
                let strain = self.total_strain_target();
                if strain.is_none_or(|s| max_strain < s) {
                    return Err(ConfigError::MaxStrainBelowStrain {
                        max_strain,
                        strain,
                        strain_defaulted: self.strain.is_none() && strain.is_some(),
                    });
                }
            }
        }
        if key == "transient" {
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
        }
        Ok(())
    }
}

/// The rules that depend on which keys were given: `rate` in the stress
/// ensemble or `sigma` in the rate ensemble, `n` or `rho` with `init`.
fn check_given(given: &Given) -> Result<(), ConfigError> {
    let integrator = given.integrator.unwrap_or(RunConfig::default().integrator);
    if !integrator.implicit() {
        if let Some(value) = given.tolerance {
            return Err(ConfigError::WrongIntegrator {
                key: "tolerance",
                value: num(value),
                integrator: integrator.as_str(),
                why: "it applies only to integrator = \"ros2-implicit\"; remove it or set that integrator",
            });
        }
    } else if let Some(value) = given.dt {
        return Err(ConfigError::WrongIntegrator {
            key: "dt",
            value: num(value),
            integrator: integrator.as_str(),
            why: "that integrator chooses every step by its error estimate (set tolerance instead); remove dt",
        });
    }
    let ensemble = given.ensemble.unwrap_or(RunConfig::default().ensemble);
    let (key, value, needs) = match ensemble {
        EnsembleKind::Stress => ("rate", given.rate, EnsembleKind::Rate),
        EnsembleKind::Rate => ("sigma", given.sigma, EnsembleKind::Stress),
    };
    if let Some(value) = value {
        return Err(ConfigError::WrongEnsemble {
            key,
            value: num(value),
            ensemble: ensemble.as_str(),
            needs: needs.as_str(),
        });
    }
    if let Some(init) = &given.init {
        let taken = [
            ("n", given.n.map(|n| n.to_string())),
            ("rho", given.rho.map(num)),
        ];
        for (key, value) in taken {
            if let Some(value) = value {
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
            let text =
                crate::io::bounded::read_regular_text(path, crate::io::bounded::MAX_TEXT_BYTES)
                    .map_err(|e| ConfigError::Read {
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
    if let Some(key) = table.keys().find(|k| !is_key(k)) {
        return Err(ConfigError::UnknownKey { key: key.clone() });
    }
    for arg in sets {
        let (key, value) = parse_set(arg)?;
        table.insert(key, value);
    }
    resolve(&table)
}

fn is_key(key: &str) -> bool {
    keys::NAMES.contains(&key)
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
/// a string; for the text keys a non-string TOML value is taken verbatim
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
    if !is_key(key) {
        return Err(ConfigError::UnknownKey {
            key: key.to_owned(),
        });
    }
    let raw = raw.trim();
    let value = match raw.parse::<toml::Value>() {
        Ok(v) if !keys::is_text(key) || v.is_str() => v,
        _ => toml::Value::String(raw.to_owned()),
    };
    Ok((key.to_owned(), value))
}

/// Builds and validates a configuration from a table of configuration keys
/// (a parsed file with the overrides already merged in): types, conflicts,
/// then [`RunConfig::validate`]. Every key present counts as explicit.
pub fn resolve(table: &toml::Table) -> Result<Resolved, ConfigError> {
    let mut given = Given::default();
    let mut explicit = BTreeSet::new();
    for (key, value) in table {
        explicit.insert(given.read(key, value)?.to_owned());
    }
    check_given(&given)?;
    let config = RunConfig::build(given).map_err(|e| match e {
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
    Ok(Resolved { config, explicit })
}
