//! [`ConfigError`]: why a configuration was refused, as one line that names
//! the key, the value and what the key accepts.

use std::path::PathBuf;

use super::text::{location, num, one_line, toml_string};

/// `n, rho, ensemble, ...`: the list in the unknown-key message.
fn accepted_keys() -> String {
    super::key_names().collect::<Vec<_>>().join(", ")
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
    /// `max_strain` below the strain target, or without one.
    #[error("{}", match .strain {
        Some(s) => format!("max_strain = {} must be at least strain = {}{}", num(*.max_strain), num(*s),
            if *.strain_defaulted { " (the default when neither strain nor time is set)" } else { "" }),
        None => format!("max_strain = {} needs a strain to extend: set strain (time alone sets none)", num(*.max_strain)),
    })]
    MaxStrainBelowStrain {
        /// The largest strain.
        max_strain: f64,
        /// The strain target, if there is one.
        strain: Option<f64>,
        /// Whether `strain` is the default of [`DEFAULT_STRAIN`].
        strain_defaulted: bool,
    },
    /// `sigma` set in the rate ensemble, or `rate` in the stress ensemble.
    #[error("{key} = {} is set, but ensemble = {}: {key} applies only to ensemble = {}; remove {key} or set ensemble = {}",
        one_line(.value), toml_string(.ensemble), toml_string(.needs), toml_string(.needs))]
    WrongEnsemble {
        /// `sigma` or `rate`.
        key: &'static str,
        /// Its value.
        value: String,
        /// The ensemble in force (its spelling).
        ensemble: &'static str,
        /// The ensemble the key belongs to (its spelling).
        needs: &'static str,
    },
    /// `tolerance` with an integrator that does not use it, or `dt` with
    /// one that chooses its own.
    #[error("{key} = {} is set, but integrator = {}: {why}", one_line(.value), toml_string(.integrator))]
    WrongIntegrator {
        /// `tolerance` or `dt`.
        key: &'static str,
        /// Its value.
        value: String,
        /// The integrator in force (its spelling).
        integrator: &'static str,
        /// What to do.
        why: &'static str,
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
            | Self::WrongIntegrator { key, .. }
            | Self::TakenFromInit { key, .. } => Some(key),
            Self::InitNotFound { .. } | Self::InitNotAFile { .. } | Self::InitExtension { .. } => {
                Some("init")
            }
            Self::TransientNotBelowStrain { .. } => Some("transient"),
            Self::MaxStrainBelowStrain { .. } => Some("max_strain"),
        }
    }
}

/// `key = VALUE has the wrong type: expected EXPECTED`, the value shown as TOML.
pub(super) fn wrong_type(
    key: &'static str,
    value: &toml::Value,
    expected: &'static str,
) -> ConfigError {
    ConfigError::WrongType {
        key,
        value: super::text::show_value(value),
        expected,
    }
}

/// `key = VALUE is not accepted: expected EXPECTED`, the value shown as TOML.
pub(super) fn not_accepted(
    key: &'static str,
    value: &toml::Value,
    expected: &'static str,
) -> ConfigError {
    ConfigError::NotAccepted {
        key,
        value: super::text::show_value(value),
        expected,
    }
}
