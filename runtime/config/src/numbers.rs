//! Numbers that refuse physically impossible values while they are read.

use core::fmt;
use serde::Deserialize;

fn finite(v: f64) -> Result<f64, String> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("must be a finite number (got {v})"))
    }
}

/// `v` with at most six significant digits, as messages print numbers:
/// plain between 1e-4 and 1e6 (`0.0125`, `250000`), scientific outside
/// (`1e-300`, `2.5e+12`), no trailing zeros.
///
/// ```
/// use tonus_config::sig6;
/// assert_eq!(sig6(1e-300), "1e-300");
/// assert_eq!(sig6(2.0 / 3.0), "0.666667");
/// assert_eq!(sig6(1234567.0), "1.23457e6");
/// assert_eq!(sig6(85.0), "85");
/// ```
pub fn sig6(v: f64) -> String {
    if !v.is_finite() || v == 0.0 {
        return format!("{v}");
    }
    let a = v.abs();
    if (1e-4..1e6).contains(&a) {
        let decimals = (5 - a.log10().floor() as i32).max(0) as usize;
        let text = format!("{v:.decimals$}");
        // 999999.5 rounds up to seven digits.
        let text = if text.contains('.') {
            text.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            text
        };
        if text.trim_start_matches('-').len() <= 8 {
            return text;
        }
    }
    let text = format!("{v:.5e}");
    match text.split_once('e') {
        Some((mantissa, exp)) => {
            let mantissa = if mantissa.contains('.') {
                mantissa.trim_end_matches('0').trim_end_matches('.')
            } else {
                mantissa
            };
            format!("{mantissa}e{exp}")
        }
        None => text,
    }
}

macro_rules! checked {
    ($(#[$doc:meta])* $name:ident, $check:expr) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, PartialOrd, Deserialize)]
        #[serde(try_from = "f64")]
        pub struct $name(f64);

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
