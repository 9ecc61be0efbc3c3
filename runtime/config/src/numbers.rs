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
                self.0.fmt(f)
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
    |v| if v > 0.0 { Ok(v) } else { Err(format!("must be greater than 0 (got {v})")) }
);
checked!(
    /// A number of zero or more (a damping, a friction).
    NonNegative,
    |v| if v >= 0.0 { Ok(v) } else { Err(format!("must be 0 or more (got {v})")) }
);
checked!(
    /// A number between 0 and 1 inclusive (an efficiency, a fraction).
    Fraction,
    |v| if (0.0..=1.0).contains(&v) { Ok(v) } else { Err(format!("must be between 0 and 1 (got {v})")) }
);
