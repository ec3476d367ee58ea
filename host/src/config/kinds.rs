//! The machinery behind the key table of `keys.rs`: what a key's type must
//! say about itself ([`KeyType`]: how a TOML value is read into it, checked
//! and written back), the accepted intervals of the numeric keys
//! ([`Range`]), the string choices ([`Choice`], declared with
//! [`choice_enum!`]), and [`key_table!`], which turns the one table into the
//! configuration struct, its defaults, the help rows, the reading of a parsed
//! TOML table and the checks.
//!
//! The checks run in three passes, whatever the order of the keys in the
//! input, so that the first error reported does not depend on it:
//!
//! 1. [`KeyType::read`], for every key given: the type errors (a string for
//!    a number, a float for an integer, a negative integer), and a string
//!    that is not one of a [`Choice`]'s spellings;
//! 2. the rules between keys that depend on which keys were given (written
//!    by hand in `mod.rs`, on [`Given`](super::keys::Given));
//! 3. key by key in table order: [`KeyType::from_raw`] (a number that is
//!    not a potential's exponent), [`KeyType::check`] (the ranges, the
//!    `init` file), then the rules between keys that come due after that key.

use super::error::{not_accepted, wrong_type, ConfigError};
use super::text::{num, toml_float, toml_string};

/// A type a configuration key can hold.
///
/// A new key of an existing type is one row of the table in `keys.rs`; a
/// new type implements this trait (a string choice gets it from
/// [`choice_enum!`]).
pub(super) trait KeyType: Sized {
    /// What each key of this type says about its values in the table: a
    /// [`Range`] for numbers, `()` for types that know their values.
    type Rule: Copy;
    /// What [`KeyType::read`] gives: the value before the checks of pass 3.
    type Raw;
    /// Whether the value is text: `--set KEY=VALUE` then takes a VALUE that
    /// parses as a non-string TOML value verbatim, as a string.
    const TEXT: bool = false;

    /// Pass 1: a user's TOML value as this type; a type error otherwise.
    fn read(
        key: &'static str,
        value: &toml::Value,
        rule: &Self::Rule,
    ) -> Result<Self::Raw, ConfigError>;
    /// Pass 3, first half: the read value as this type.
    fn from_raw(key: &'static str, raw: Self::Raw) -> Result<Self, ConfigError>;
    /// Pass 3, second half (and [`RunConfig::validate`](super::RunConfig::validate)):
    /// the value against the key's rule.
    fn check(&self, key: &'static str, rule: &Self::Rule) -> Result<(), ConfigError>;
    /// The value as a TOML literal that reads back to the same value; `None`
    /// for an unset option.
    fn to_toml(&self) -> Option<String>;
    /// What the key accepts, as the help and the messages print it.
    fn accepted(rule: &Self::Rule) -> &'static str;
}

// ---------------------------------------------------------------------------
// Numbers
// ---------------------------------------------------------------------------

/// The interval a numeric key accepts, each end open or closed, and how it
/// is printed (`(0, 1e7]`). Written in the table as `where 0 < x <= 1e7`
/// (see [`range!`]); the printed text comes from the same tokens.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Range<T> {
    /// Lower end.
    pub lo: T,
    /// Whether `lo` itself is accepted.
    pub lo_closed: bool,
    /// Upper end.
    pub hi: T,
    /// Whether `hi` itself is accepted.
    pub hi_closed: bool,
    /// The interval as printed, e.g. `(0, 1e7]`.
    pub text: &'static str,
}

impl<T: Copy + PartialOrd> Range<T> {
    /// The interval from the literals of a table row ([`range!`] writes
    /// the calls): an integer literal is read as `T` (or, for a float `T`,
    /// as an `i32`), a float literal as `f64`.
    pub fn new<L, H>(lo: L, lo_closed: bool, hi: H, hi_closed: bool, text: &'static str) -> Self
    where
        T: FromLiteral<L> + FromLiteral<H>,
    {
        Self {
            lo: T::from_literal(lo),
            lo_closed,
            hi: T::from_literal(hi),
            hi_closed,
            text,
        }
    }

    /// The same interval printed as `text` (`transient`: `[0, strain)`).
    pub fn shown(self, text: &'static str) -> Self {
        Self { text, ..self }
    }

    /// Whether `x` lies in the interval (never for NaN).
    pub fn contains(&self, x: T) -> bool {
        let above = if self.lo_closed {
            x >= self.lo
        } else {
            x > self.lo
        };
        let below = if self.hi_closed {
            x <= self.hi
        } else {
            x < self.hi
        };
        above && below
    }

    /// `key = x is out of range: accepted TEXT` unless `x` lies in the interval.
    fn check(&self, key: &'static str, x: T, show: fn(T) -> String) -> Result<(), ConfigError> {
        if self.contains(x) {
            Ok(())
        } else {
            Err(out_of_range(key, show(x), self.text))
        }
    }
}

/// A bound of a [`Range`] from the literal written in the table: gives the
/// literal a type (`4` is a `u64` for a `u64` key, an `i32` for a float key)
/// without a cast that could truncate it.
pub(super) trait FromLiteral<L> {
    /// The bound.
    fn from_literal(literal: L) -> Self;
}

impl FromLiteral<f64> for f64 {
    fn from_literal(literal: f64) -> f64 {
        literal
    }
}

impl FromLiteral<i32> for f64 {
    fn from_literal(literal: i32) -> f64 {
        f64::from(literal)
    }
}

impl FromLiteral<u64> for u64 {
    fn from_literal(literal: u64) -> u64 {
        literal
    }
}

impl FromLiteral<usize> for usize {
    fn from_literal(literal: usize) -> usize {
        literal
    }
}

/// `key = VALUE is out of range: accepted TEXT`.
fn out_of_range(key: &'static str, value: String, accepted: &'static str) -> ConfigError {
    ConfigError::OutOfRange {
        key,
        value,
        accepted,
    }
}

/// A TOML float, or an integer taken as a float (exact up to 2^53, far
/// beyond every accepted range).
pub(super) fn read_number(key: &'static str, value: &toml::Value) -> Result<f64, ConfigError> {
    match value {
        toml::Value::Float(x) => Ok(*x),
        toml::Value::Integer(i) => Ok(*i as f64),
        other => Err(wrong_type(key, other, "a number")),
    }
}

impl KeyType for f64 {
    type Rule = Range<f64>;
    type Raw = f64;
    fn read(key: &'static str, value: &toml::Value, _: &Range<f64>) -> Result<f64, ConfigError> {
        read_number(key, value)
    }
    fn from_raw(_: &'static str, raw: f64) -> Result<Self, ConfigError> {
        Ok(raw)
    }
    fn check(&self, key: &'static str, rule: &Range<f64>) -> Result<(), ConfigError> {
        rule.check(key, *self, num)
    }
    fn to_toml(&self) -> Option<String> {
        Some(toml_float(*self))
    }
    fn accepted(rule: &Range<f64>) -> &'static str {
        rule.text
    }
}

/// [`KeyType`] for an unsigned integer type: a TOML integer (never a float:
/// `n = 256.0` is a type error); a negative one, or one too big for the type,
/// is out of range rather than of the wrong type.
macro_rules! unsigned_key_type {
    ($($t:ty),+) => {$(
        impl KeyType for $t {
            type Rule = Range<$t>;
            type Raw = $t;
            fn read(key: &'static str, value: &toml::Value, rule: &Range<$t>) -> Result<$t, ConfigError> {
                match value {
                    toml::Value::Integer(i) => {
                        <$t>::try_from(*i).map_err(|_| out_of_range(key, i.to_string(), rule.text))
                    }
                    other => Err(wrong_type(
                        key,
                        other,
                        if rule.lo > 0 { "a positive integer" } else { "a non-negative integer" },
                    )),
                }
            }
            fn from_raw(_: &'static str, raw: $t) -> Result<Self, ConfigError> {
                Ok(raw)
            }
            fn check(&self, key: &'static str, rule: &Range<$t>) -> Result<(), ConfigError> {
                rule.check(key, *self, |x| x.to_string())
            }
            fn to_toml(&self) -> Option<String> {
                Some(self.to_string())
            }
            fn accepted(rule: &Range<$t>) -> &'static str {
                rule.text
            }
        }
    )+};
}
unsigned_key_type!(u64, usize);

/// An optional key: unset (`None`) unless given; a given value is read and
/// checked as `T`.
impl<T: KeyType> KeyType for Option<T> {
    type Rule = T::Rule;
    type Raw = T::Raw;
    const TEXT: bool = T::TEXT;
    fn read(key: &'static str, value: &toml::Value, rule: &T::Rule) -> Result<T::Raw, ConfigError> {
        T::read(key, value, rule)
    }
    fn from_raw(key: &'static str, raw: T::Raw) -> Result<Self, ConfigError> {
        T::from_raw(key, raw).map(Some)
    }
    fn check(&self, key: &'static str, rule: &T::Rule) -> Result<(), ConfigError> {
        match self {
            Some(v) => v.check(key, rule),
            None => Ok(()),
        }
    }
    fn to_toml(&self) -> Option<String> {
        self.as_ref().and_then(T::to_toml)
    }
    fn accepted(rule: &T::Rule) -> &'static str {
        T::accepted(rule)
    }
}

// ---------------------------------------------------------------------------
// String choices
// ---------------------------------------------------------------------------

/// An enum whose values are spelled as TOML strings. [`choice_enum!`]
/// declares such an enum and implements this.
pub(super) trait Choice: Copy + PartialEq + 'static {
    /// Every value with its spelling, the default first.
    const ALL: &'static [(Self, &'static str)];
    /// The spellings as the help prints them: `"stress" | "rate"`.
    const ACCEPTED: &'static str;
    /// The spellings as a message names them: `"stress" or "rate"`.
    const EXPECTED: &'static str;
}

/// A choice key: a TOML string, one of the spellings (else not accepted); a
/// value of another TOML type is a type error.
impl<T: Choice> KeyType for T {
    type Rule = ();
    type Raw = T;
    const TEXT: bool = true;
    fn read(key: &'static str, value: &toml::Value, _: &()) -> Result<T, ConfigError> {
        let Some(s) = value.as_str() else {
            return Err(wrong_type(key, value, T::EXPECTED));
        };
        T::ALL
            .iter()
            .find(|(_, name)| *name == s)
            .map(|(v, _)| *v)
            .ok_or_else(|| not_accepted(key, value, T::EXPECTED))
    }
    fn from_raw(_: &'static str, raw: T) -> Result<Self, ConfigError> {
        Ok(raw)
    }
    fn check(&self, _: &'static str, _: &()) -> Result<(), ConfigError> {
        Ok(())
    }
    fn to_toml(&self) -> Option<String> {
        T::ALL
            .iter()
            .find(|(v, _)| v == self)
            .map(|(_, name)| toml_string(name))
    }
    fn accepted(_: &()) -> &'static str {
        T::ACCEPTED
    }
}

/// Declares an enum whose values a configuration file spells as strings:
/// each variant `= "spelling"`, the default marked `#[default]`. Gives the
/// enum serde (as its spellings), `as_str` and [`Choice`], which makes it a
/// key type: a key of it is then one row of the table.
///
/// ```ignore
/// choice_enum! {
///     /// Time integrator.
///     pub enum Integrator {
///         /// Heun's method (the default).
///         #[default]
///         Heun = "heun",
///         /// Two-stage Rosenbrock.
///         Ros2 = "ros2",
///     }
/// }
/// ```
macro_rules! choice_enum {
    (
        $(#[$meta:meta])*
        pub enum $name:ident {
            $(#[$vmeta0:meta])* $v0:ident = $s0:tt
            $(, $(#[$vmeta:meta])* $v:ident = $s:tt)* $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
        pub enum $name {
            $(#[$vmeta0])*
            #[serde(rename = $s0)]
            $v0,
            $(
                $(#[$vmeta])*
                #[serde(rename = $s)]
                $v,
            )*
        }

        impl $name {
            #[doc = concat!("The TOML spelling: ", $crate::config::kinds::choice_list!(" or " $s0 $($s)*), ".")]
            pub fn as_str(self) -> &'static str {
                match self {
                    Self::$v0 => $s0,
                    $(Self::$v => $s,)*
                }
            }
        }

        impl $crate::config::kinds::Choice for $name {
            const ALL: &'static [(Self, &'static str)] = &[(Self::$v0, $s0), $((Self::$v, $s),)*];
            const ACCEPTED: &'static str = $crate::config::kinds::choice_list!(" | " $s0 $($s)*);
            const EXPECTED: &'static str = $crate::config::kinds::choice_list!(" or " $s0 $($s)*);
        }
    };
}
pub(super) use choice_enum;

/// `"a" SEP "b" SEP "c"` as one string literal.
macro_rules! choice_list {
    ($sep:literal $s0:tt $($s:tt)*) => {
        concat!("\"", $s0, "\"", $($sep, "\"", $s, "\"",)*)
    };
}
pub(super) use choice_list;

// ---------------------------------------------------------------------------
// The table
// ---------------------------------------------------------------------------

/// `where LO < x <= HI` of a table row as a [`Range`], printed from the same
/// tokens: `(LO, HI]`. Each comparison is `<` (open end) or `<=` (closed).
macro_rules! range {
    ($lo:literal < < $hi:literal) => {
        $crate::config::kinds::Range::new(
            $lo,
            false,
            $hi,
            false,
            concat!("(", stringify!($lo), ", ", stringify!($hi), ")"),
        )
    };
    ($lo:literal < <= $hi:literal) => {
        $crate::config::kinds::Range::new(
            $lo,
            false,
            $hi,
            true,
            concat!("(", stringify!($lo), ", ", stringify!($hi), "]"),
        )
    };
    ($lo:literal <= < $hi:literal) => {
        $crate::config::kinds::Range::new(
            $lo,
            true,
            $hi,
            false,
            concat!("[", stringify!($lo), ", ", stringify!($hi), ")"),
        )
    };
    ($lo:literal <= <= $hi:literal) => {
        $crate::config::kinds::Range::new(
            $lo,
            true,
            $hi,
            true,
            concat!("[", stringify!($lo), ", ", stringify!($hi), "]"),
        )
    };
}
pub(super) use range;

/// A row's rule: its range, or `()` for a row without `where`.
macro_rules! rule {
    () => {
        ()
    };
    ($($range:tt)+) => {
        $($range)+
    };
}
pub(super) use rule;

/// What the help prints about one key.
#[derive(Clone, Copy, Debug)]
pub(super) struct KeyDoc {
    /// The key.
    pub name: &'static str,
    /// What it accepts.
    pub accepted: &'static str,
    /// The help's default column for an option whose default is unset.
    pub unset: &'static str,
    /// One-line meaning (the row's doc comment).
    pub meaning: &'static str,
}

/// Turns the key table into the configuration and everything per key.
///
/// A row is
///
/// ```text
/// /// meaning, as the help prints it (also the field's doc)
/// #[serde(...)]                           (optional: attributes of the field)
/// KEY: TYPE = DEFAULT                     (TYPE implements KeyType)
///     , unset "HELP TEXT"                 (optional: the help's default column
///                                          for an option whose default is None)
///     , where LO < x <= HI                (numbers: the accepted interval, each
///                                          comparison < or <=)
///       as "TEXT"                         (optional: print the interval so)
/// ;
/// ```
///
/// and gives, in the row order (the order of the help, of
/// [`RunConfig::to_toml`](super::RunConfig::to_toml) and of the checks):
/// the struct `RunConfig` with one field a key, its `Default`, `NAMES`,
/// `docs()` for the help, `is_text`, `Given` (pass 1: what the user gave,
/// read) and `RunConfig::{build, check_keys, literals}` (pass 3, and the
/// values as TOML literals).
macro_rules! key_table {
    ($(
        #[doc = $meaning:literal]
        $(#[$attr:meta])*
        $key:ident : $ty:ty = $default:expr
        $(, unset $unset:literal)?
        $(, where $lo:literal $lop:tt $x:ident $hop:tt $hi:literal $(as $shown:literal)?)?
        ;
    )+) => {
        /// One `shearjam run`, fully resolved and validated. The field names
        /// are the configuration keys, in the order of the key table; see
        /// [`help_text`](super::help_text) for defaults, accepted ranges and
        /// meanings.
        ///
        /// Deserializing with serde (`toml::from_str`, or a checkpoint)
        /// fills absent keys with their defaults and refuses unknown keys,
        /// but checks neither ranges nor the cross-key rules: use
        /// [`load`](super::load) or [`load_str`](super::load_str) for user
        /// input, or call [`RunConfig::validate`].
        #[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
        #[serde(default, deny_unknown_fields)]
        pub struct RunConfig {
            $(
                #[doc = $meaning]
                $(#[$attr])*
                pub $key: $ty,
            )+
        }

        impl Default for RunConfig {
            fn default() -> Self {
                Self { $($key: $default,)+ }
            }
        }

        /// Every key's rule.
        struct Rules {
            $($key: <$ty as $crate::config::kinds::KeyType>::Rule,)+
        }

        /// Every key's rule, from the table.
        fn rules() -> Rules {
            Rules {
                $($key: $crate::config::kinds::rule!($(
                    $crate::config::kinds::range!($lo $lop $hop $hi) $(.shown($shown))?
                )?),)+
            }
        }

        /// The number of keys.
        pub(super) const COUNT: usize = [$(stringify!($key)),+].len();

        /// The keys, in table order.
        pub(super) const NAMES: [&str; COUNT] = [$(stringify!($key)),+];

        /// What the help says about each key, in table order.
        pub(super) fn docs() -> [$crate::config::kinds::KeyDoc; COUNT] {
            let rules = rules();
            [$($crate::config::kinds::KeyDoc {
                name: stringify!($key),
                accepted: <$ty as $crate::config::kinds::KeyType>::accepted(&rules.$key),
                unset: concat!($($unset)?),
                meaning: $meaning.trim_ascii(),
            },)+]
        }

        /// Whether `key` holds text (see [`KeyType::TEXT`](super::kinds::KeyType::TEXT)).
        pub(super) fn is_text(key: &str) -> bool {
            match key {
                $(stringify!($key) => <$ty as $crate::config::kinds::KeyType>::TEXT,)+
                _ => false,
            }
        }

        /// The keys the user gave, read (pass 1); `None` for a key not given.
        #[derive(Clone, Debug, Default)]
        pub(super) struct Given {
            $(pub $key: Option<<$ty as $crate::config::kinds::KeyType>::Raw>,)+
        }

        impl Given {
            /// Reads the value of `key` (pass 1) and returns the key's name;
            /// [`ConfigError::UnknownKey`] if it is not a key.
            pub fn read(&mut self, key: &str, value: &toml::Value) -> Result<&'static str, $crate::config::ConfigError> {
                let rules = rules();
                match key {
                    $(stringify!($key) => {
                        self.$key = Some(<$ty as $crate::config::kinds::KeyType>::read(
                            stringify!($key), value, &rules.$key)?);
                        Ok(stringify!($key))
                    })+
                    _ => Err($crate::config::ConfigError::UnknownKey { key: key.to_owned() }),
                }
            }
        }

        impl RunConfig {
            /// Pass 3: the given values over the defaults, each converted and
            /// checked in table order, followed by the cross-key rules that
            /// come due after it.
            pub(super) fn build(given: Given) -> Result<Self, $crate::config::ConfigError> {
                let rules = rules();
                let mut c = Self::default();
                $(
                    if let Some(raw) = given.$key {
                        c.$key = <$ty as $crate::config::kinds::KeyType>::from_raw(stringify!($key), raw)?;
                    }
                    $crate::config::kinds::KeyType::check(&c.$key, stringify!($key), &rules.$key)?;
                    c.rules_after(stringify!($key))?;
                )+
                Ok(c)
            }

            /// The checks of [`RunConfig::build`] on this config.
            pub(super) fn check_keys(&self) -> Result<(), $crate::config::ConfigError> {
                let rules = rules();
                $(
                    $crate::config::kinds::KeyType::check(&self.$key, stringify!($key), &rules.$key)?;
                    self.rules_after(stringify!($key))?;
                )+
                Ok(())
            }

            /// Every key with its value as a TOML literal (`None` for an
            /// unset option), in table order.
            pub(super) fn literals(&self) -> [(&'static str, Option<String>); COUNT] {
                [$((stringify!($key), $crate::config::kinds::KeyType::to_toml(&self.$key)),)+]
            }
        }
    };
}
pub(super) use key_table;
