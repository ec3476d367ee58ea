//! The kinds of error the command line tells apart.
//!
//! This module owns the marker that says an error is the user's input (a bad
//! key, value, file or argument) and not a failure while running. It is a
//! leaf: it imports nothing of this crate, so any module can name the marker
//! without importing the module that happens to raise it.
//!
//! An error travels as an `anyhow::Error`; one that wraps a
//! [`RunError::Input`] is bad input. Only `cli` turns errors, and the outcomes
//! of runs and sweeps, into exit codes (bad input is 2 there).

/// Error kinds the command line maps to exit codes.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Bad input, the user's to fix: one line that names the key or the
    /// file, the value and what is accepted.
    #[error("{0}")]
    Input(String),
}

/// An input error with this message, as an `anyhow::Error`.
pub fn input(msg: impl Into<String>) -> anyhow::Error {
    RunError::Input(msg.into()).into()
}

/// Whether `e` is bad input (a [`RunError::Input`], with or without context).
pub fn is_input(e: &anyhow::Error) -> bool {
    e.downcast_ref::<RunError>().is_some()
}

/// The error and its causes on one line, joined by `": "`.
pub fn one_line(e: &anyhow::Error) -> String {
    e.chain()
        .map(|c| c.to_string())
        .collect::<Vec<_>>()
        .join(": ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context;

    #[test]
    fn input_errors_are_told_apart() {
        let e = input("n = 0 is out of range");
        assert!(is_input(&e));
        assert_eq!(e.to_string(), "n = 0 is out of range");
        let other: anyhow::Result<()> = Err(std::io::Error::other("disk full").into());
        let other = other.context("cannot write x").unwrap_err();
        assert!(!is_input(&other));
        assert_eq!(one_line(&other), "cannot write x: disk full");
    }
}
