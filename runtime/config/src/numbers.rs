//! Numbers that refuse physically impossible values while they are read.

use core::fmt;
use serde::{Deserialize, Serialize};

fn finite(v: f64) -> Result<f64, String> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("must be a finite number (got {v})"))
    }
}

/// `v` with at most six significant digits, as messages print numbers:
/// plain between 1e-4 and 1e6 (`0.0125`, `250000`), scientific outside
/// (`1e-300`, `2.5e12`), no trailing zeros.
///
/// ```
/// use tonus_config::sig6;
/// assert_eq!(sig6(1e-300), "1e-300");
/// assert_eq!(sig6(2.0 / 3.0), "0.666667");
/// assert_eq!(sig6(1234567.0), "1.23457e6");
/// assert_eq!(sig6(85.0), "85");
/// ```
pub fn sig6(v: f64) -> String {
    // Round to six significant digits, then print plainly or in scientific
    // notation (Rust's plain form would spell out 1e-300 in full).
    let rounded: f64 = format!("{v:.5e}").parse().unwrap_or(v);
    let a = rounded.abs();
    if a != 0.0 && a.is_finite() && !(1e-4..1e6).contains(&a) {
        format!("{rounded:e}")
    } else {
        format!("{rounded}")
    }
}

macro_rules! checked {
    ($(#[$doc:meta])* $name:ident, $check:expr) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, PartialOrd, Deserialize, Serialize)]
        #[serde(try_from = "f64", into = "f64")]
        pub struct $name(f64);

        impl From<$name> for f64 {
            fn from(value: $name) -> f64 {
                value.0
            }
        }

        impl $name {
            /// The value.
            pub fn get(self) -> f64 {
                self.0
            }

            /// A value written in code; panics if it is invalid (a programming error).
            pub fn literal(value: f64) -> Self {
                match Self::new(value) {
                    Ok(v) => v,
                    Err(e) => panic!("invalid literal {value}: {e}"),
                }
            }

            /// Checks `value` as when it is read from a file.
            pub fn new(value: f64) -> Result<Self, String> {
                let check: fn(f64) -> Result<f64, String> = $check;
                check(finite(value)?).map(Self)
            }
        }

        impl TryFrom<f64> for $name {
            type Error = String;
            fn try_from(value: f64) -> Result<Self, Self::Error> {
                Self::new(value)
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(&sig6(self.0))
            }
        }
    };
}

checked!(
    /// A finite number.
    Finite,
    Ok
);
checked!(
    /// A number greater than zero (a stiffness, a mass, a rate).
    Positive,
    |v| if v > 0.0 { Ok(v) } else { Err(format!("must be greater than 0 (got {})", sig6(v))) }
);
checked!(
    /// A number of zero or more (a damping, a friction).
    NonNegative,
    |v| if v >= 0.0 { Ok(v) } else { Err(format!("must be 0 or more (got {})", sig6(v))) }
);
checked!(
    /// A number between 0 and 1 inclusive (an efficiency, a fraction).
    Fraction,
    |v| if (0.0..=1.0).contains(&v) { Ok(v) } else { Err(format!("must be between 0 and 1 (got {})", sig6(v))) }
);

/// `#[serde(deserialize_with = "tonus_config::exactly")]` on a `[T; N]`
/// field: a list of exactly `N` values, refused with both counts otherwise
/// (serde alone takes the first `N` of a longer list).
pub fn exactly<'de, D, T, const N: usize>(d: D) -> Result<[T; N], D::Error>
where
    D: serde::Deserializer<'de>,
    T: serde::Deserialize<'de>,
{
    let list: Vec<T> = serde::Deserialize::deserialize(d)?;
    let given = list.len();
    list.try_into().map_err(|_| {
        serde::de::Error::custom(format!(
            "a list of exactly {N} values; this one has {given}"
        ))
    })
}
