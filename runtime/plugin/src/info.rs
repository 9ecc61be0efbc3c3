//! What a plugin declares, read once into owned Rust values, and how a
//! session's or a command line's parameters are resolved against it.

use crate::VTable;
use std::fmt;

/// A numeric parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamInfo {
    /// Name, with the unit as suffix.
    pub name: String,
    /// Unit.
    pub unit: String,
    /// Smallest accepted value.
    pub min: f64,
    /// Largest accepted value.
    pub max: f64,
    /// Default.
    pub default_value: f64,
    /// One line.
    pub help: String,
}

/// One option of a choice.
#[derive(Debug, Clone, PartialEq)]
pub struct OptionInfo {
    /// What a session writes.
    pub name: String,
    /// (parameter, value) pairs it sets.
    pub settings: Vec<(String, f64)>,
}

/// A clinical choice (preset selector).
#[derive(Debug, Clone, PartialEq)]
pub struct ChoiceInfo {
    /// Session key.
    pub key: String,
    /// One line.
    pub help: String,
    /// Options.
    pub options: Vec<OptionInfo>,
    /// Index of the default option.
    pub default_option: usize,
}

/// Everything a plugin declares about itself.
#[derive(Debug, Clone, PartialEq)]
pub struct PluginInfo {
    /// Behaviour name.
    pub name: String,
    /// Version.
    pub version: String,
    /// One line.
    pub description: String,
    /// Parameters in `create` order.
    pub params: Vec<ParamInfo>,
    /// Choices.
    pub choices: Vec<ChoiceInfo>,
    /// Passive or active (`None`: a number the ABI does not define).
    pub activity: Option<crate::Activity>,
}

/// A parameter value as written in a session or on the command line.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// A number.
    Number(f64),
    /// A word (a choice option such as `"1+"`).
    Text(String),
}

/// Why a parameter was refused.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamError {
    /// No parameter or choice of that name.
    Unknown {
        /// The key.
        key: String,
        /// What the plugin accepts.
        known: Vec<String>,
    },
    /// The parameter exists in another unit.
    WrongUnit {
        /// The key as written.
        key: String,
        /// The parameter's real name.
        expected: String,
        /// The value converted, when the conversion is known.
        converted: Option<f64>,
    },
    /// A rotational name on a trainer whose joints are linear.
    RotationalName {
        /// The key as written.
        key: String,
        /// The name to write for linear joints.
        linear: String,
    },
    /// Outside the declared range.
    OutOfRange {
        /// The key.
        key: String,
        /// The value.
        value: f64,
        /// The range and unit.
        min: f64,
        /// Largest.
        max: f64,
        /// Unit.
        unit: String,
    },
    /// Not a number where a number is needed, or not an option of a choice.
    BadValue {
        /// The key.
        key: String,
        /// What was written.
        written: String,
        /// What is valid.
        valid: String,
    },
}

/// A number as messages print it: six significant digits at most, in
/// scientific notation outside 1e-4..1e6 (`1e-300`, not 300 zeros). The
/// same as `tonus_config::sig6`, kept here because the plugin ABI crate
/// depends on nothing.
fn short(v: f64) -> String {
    let rounded: f64 = format!("{v:.5e}").parse().unwrap_or(v);
    let a = rounded.abs();
    if a != 0.0 && a.is_finite() && !(1e-4..1e6).contains(&a) {
        format!("{rounded:e}")
    } else {
        format!("{rounded}")
    }
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParamError::Unknown { key, known } => write!(
                f,
                "unknown parameter `{key}`; this behaviour takes: {}",
                if known.is_empty() {
                    "nothing".into()
                } else {
                    known.join(", ")
                }
            ),
            ParamError::WrongUnit {
                key,
                expected,
                converted,
            } => {
                write!(
                    f,
                    "`{key}` is in the wrong unit: the parameter is `{expected}`"
                )?;
                if let Some(v) = converted {
                    write!(f, " (write {expected} = {})", short(*v))?;
                }
                Ok(())
            }
            ParamError::RotationalName { key, linear } => write!(
                f,
                "`{key}` is for revolute joints; this trainer's joints are linear (m, N): write `{linear}`"
            ),
            ParamError::OutOfRange {
                key,
                value,
                min,
                max,
                unit,
            } => write!(
                f,
                "`{key}` = {} is outside its range {} to {} {unit}",
                short(*value),
                short(*min),
                short(*max)
            ),
            ParamError::BadValue {
                key,
                written,
                valid,
            } => {
                write!(f, "`{key}` = {written} is not valid; use {valid}")
            }
        }
    }
}

/// Factor from unit `from` to unit `to` for the unit suffixes tonus uses.
fn conversion(from: &str, to: &str) -> Option<f64> {
    let deg = core::f64::consts::PI / 180.0;
    let table: &[(&str, &str, f64)] = &[
        ("deg", "rad", deg),
        ("deg_s", "rad_s", deg),
        ("ms", "s", 1e-3),
        ("nm_per_deg", "nm_per_rad", 1.0 / deg),
        ("nms_per_deg", "nms_per_rad", 1.0 / deg),
        ("mm", "m", 1e-3),
        ("rpm", "rad_s", core::f64::consts::TAU / 60.0),
    ];
    table.iter().find_map(|&(a, b, k)| {
        if a == from && b == to {
            Some(k)
        } else if b == from && a == to {
            Some(1.0 / k)
        } else {
            None
        }
    })
}

impl PluginInfo {
    /// Reads a table.
    ///
    /// # Safety
    /// `v` must be a table returned by a plugin's `tonus_plugin_entry`, with
    /// valid strings and arrays of the declared lengths, at least
    /// [`crate::VTABLE_V1_SIZE`] bytes long; nothing past its `size` is read.
    pub unsafe fn from_vtable(v: &VTable) -> Self {
        // SAFETY (whole body): guaranteed by the caller.
        unsafe {
            let params = if v.param_count == 0 || v.params.is_null() {
                &[][..]
            } else {
                core::slice::from_raw_parts(v.params, v.param_count)
            };
            let choices = if v.choice_count == 0 || v.choices.is_null() {
                &[][..]
            } else {
                core::slice::from_raw_parts(v.choices, v.choice_count)
            };
            PluginInfo {
                name: v.name.to_string_lossy(),
                version: v.version.to_string_lossy(),
                description: v.description.to_string_lossy(),
                params: params
                    .iter()
                    .map(|p| ParamInfo {
                        name: p.name.to_string_lossy(),
                        unit: p.unit.to_string_lossy(),
                        min: p.min,
                        max: p.max,
                        default_value: p.default_value,
                        help: p.help.to_string_lossy(),
                    })
                    .collect(),
                choices: choices
                    .iter()
                    .map(|c| {
                        let options = if c.count == 0 || c.options.is_null() {
                            &[][..]
                        } else {
                            core::slice::from_raw_parts(c.options, c.count)
                        };
                        ChoiceInfo {
                            key: c.key.to_string_lossy(),
                            help: c.help.to_string_lossy(),
                            default_option: c.default_option,
                            options: options
                                .iter()
                                .map(|o| OptionInfo {
                                    name: o.name.to_string_lossy(),
                                    settings: if o.count == 0 || o.settings.is_null() {
                                        Vec::new()
                                    } else {
                                        core::slice::from_raw_parts(o.settings, o.count)
                                            .iter()
                                            .map(|s| (s.param.to_string_lossy(), s.value))
                                            .collect()
                                    },
                                })
                                .collect(),
                        }
                    })
                    .collect(),
                activity: if (v.size as usize) < crate::VTABLE_V1_SIZE + 4 {
                    Some(crate::Activity::Passive)
                } else {
                    match core::ptr::addr_of!(v.activity).read() {
                        0 => Some(crate::Activity::Passive),
                        1 => Some(crate::Activity::Active),
                        _ => None,
                    }
                },
            }
        }
    }

    /// Checks the declaration itself: defaults in range, choices that set real
    /// parameters within range, defaults that exist. `Err` names the flaw.
    pub fn validate(&self) -> Result<(), String> {
        if self.name.is_empty() {
            return Err("the plugin has no name".into());
        }
        if self.activity.is_none() {
            return Err("its activity is neither passive (0) nor active (1)".into());
        }
        for p in &self.params {
            if !(p.min <= p.default_value && p.default_value <= p.max) {
                return Err(format!(
                    "parameter {} has default {} outside {}..{}",
                    p.name, p.default_value, p.min, p.max
                ));
            }
        }
        for c in &self.choices {
            if c.default_option >= c.options.len() {
                return Err(format!("choice {} has no default option", c.key));
            }
            for o in &c.options {
                for (name, value) in &o.settings {
                    match self.params.iter().find(|p| &p.name == name) {
                        None => {
                            return Err(format!(
                                "choice {} = {} sets unknown parameter {name}",
                                c.key, o.name
                            ));
                        }
                        Some(p) if !(p.min <= *value && *value <= p.max) => {
                            return Err(format!(
                                "choice {} = {} sets {name} = {value} outside {}..{}",
                                c.key, o.name, p.min, p.max
                            ));
                        }
                        _ => {}
                    }
                }
            }
        }
        Ok(())
    }

    fn known(&self) -> Vec<String> {
        self.choices
            .iter()
            .map(|c| {
                let opts: Vec<&str> = c.options.iter().map(|o| o.name.as_str()).collect();
                format!("{} ({})", c.key, opts.join("|"))
            })
            .chain(
                self.params
                    .iter()
                    .map(|p| format!("{} [{}..{} {}]", p.name, p.min, p.max, p.unit)),
            )
            .collect()
    }

    /// Values for `create`: the defaults, then each choice's option (the one
    /// `entries` names, else its default), then numeric overrides. Every value
    /// is checked against its range.
    pub fn resolve(&self, entries: &[(String, Value)]) -> Result<Vec<f64>, Vec<ParamError>> {
        let mut values: Vec<f64> = self.params.iter().map(|p| p.default_value).collect();
        let mut errors = Vec::new();
        for c in &self.choices {
            let chosen = entries.iter().find(|(k, _)| k == &c.key).map(|(_, v)| v);
            let option = match chosen {
                None => c.options.get(c.default_option),
                Some(Value::Text(t)) => c.options.iter().find(|o| &o.name == t),
                Some(Value::Number(n)) => {
                    let written = format_number(*n);
                    c.options.iter().find(|o| o.name == written)
                }
            };
            match option {
                Some(o) => {
                    for (name, value) in &o.settings {
                        if let Some(i) = self.params.iter().position(|p| &p.name == name) {
                            values[i] = *value;
                        }
                    }
                }
                None => errors.push(ParamError::BadValue {
                    key: c.key.clone(),
                    written: match chosen {
                        Some(Value::Text(t)) => format!("{t:?}"),
                        Some(Value::Number(n)) => format_number(*n),
                        None => String::new(),
                    },
                    valid: c
                        .options
                        .iter()
                        .map(|o| format!("\"{}\"", o.name))
                        .collect::<Vec<_>>()
                        .join(", "),
                }),
            }
        }
        for (key, value) in entries {
            if self.choices.iter().any(|c| &c.key == key) {
                continue;
            }
            let Some(i) = self.params.iter().position(|p| &p.name == key) else {
                errors.push(self.unknown_or_unit(key, value));
                continue;
            };
            let p = &self.params[i];
            match value {
                Value::Number(v) if v.is_finite() && *v >= p.min && *v <= p.max => values[i] = *v,
                Value::Number(v) => errors.push(ParamError::OutOfRange {
                    key: key.clone(),
                    value: *v,
                    min: p.min,
                    max: p.max,
                    unit: p.unit.clone(),
                }),
                Value::Text(t) => errors.push(ParamError::BadValue {
                    key: key.clone(),
                    written: format!("{t:?}"),
                    valid: format!("a number in {} (from {} to {})", p.unit, p.min, p.max),
                }),
            }
        }
        if errors.is_empty() {
            Ok(values)
        } else {
            Err(errors)
        }
    }

    /// For a trainer whose joints are linear: the parameters written in
    /// linear units (`stiffness_n_per_m`) under the plugin's names
    /// (`stiffness_nm_per_rad`). A plugin declares its parameters for revolute
    /// joints; in SI a joint's own units carry the same numbers, so only the
    /// names change: `rad` → `m`, `nm` → `n`, `nms` → `ns`, token by token.
    /// A rotational name that has a linear one is refused.
    pub fn linear_entries(
        &self,
        entries: &[(String, Value)],
    ) -> Result<Vec<(String, Value)>, Vec<ParamError>> {
        let mut out = Vec::with_capacity(entries.len());
        let mut errors = Vec::new();
        for (key, value) in entries {
            let by_linear = self
                .params
                .iter()
                .find(|p| linear_name(&p.name).as_deref() == Some(key.as_str()));
            if let Some(p) = by_linear {
                out.push((p.name.clone(), value.clone()));
            } else if let Some(linear) = self
                .params
                .iter()
                .find(|p| &p.name == key)
                .and_then(|p| linear_name(&p.name))
            {
                errors.push(ParamError::RotationalName {
                    key: key.clone(),
                    linear,
                });
            } else {
                out.push((key.clone(), value.clone()));
            }
        }
        if errors.is_empty() {
            Ok(out)
        } else {
            Err(errors)
        }
    }

    fn unknown_or_unit(&self, key: &str, value: &Value) -> ParamError {
        // Same name up to the last '_'-separated unit, another unit: a unit error.
        for p in &self.params {
            let common = key
                .char_indices()
                .zip(p.name.chars())
                .take_while(|((_, a), b)| a == b)
                .map(|((i, _), _)| i + 1)
                .last()
                .unwrap_or(0);
            let Some(cut) = key[..common].rfind('_') else {
                continue;
            };
            let (base, from) = (&key[..cut], &key[cut + 1..]);
            if base.is_empty() || !p.name.starts_with(&format!("{base}_")) {
                continue;
            }
            let to = &p.name[cut + 1..];
            if let Some(k) = conversion(from, to) {
                return ParamError::WrongUnit {
                    key: key.to_string(),
                    expected: p.name.clone(),
                    converted: match value {
                        Value::Number(v) => Some(v * k),
                        Value::Text(_) => None,
                    },
                };
            }
        }
        ParamError::Unknown {
            key: key.to_string(),
            known: self.known(),
        }
    }
}

/// The linear-joint name of a rotational parameter name, if it has units to change.
pub fn linear_name(name: &str) -> Option<String> {
    let mut changed = false;
    let tokens: Vec<&str> = name
        .split('_')
        .map(|t| {
            let to = match t {
                "rad" => "m",
                "nm" => "n",
                "nms" => "ns",
                other => other,
            };
            changed |= to != t;
            to
        })
        .collect();
    changed.then(|| tokens.join("_"))
}

/// How a number reads as a choice option (`2` → "2", `1.5` → "1.5").
fn format_number(n: f64) -> String {
    if n.fract() == 0.0 && n.abs() < 1e15 {
        format!("{}", n as i64)
    } else {
        format!("{n}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info() -> PluginInfo {
        PluginInfo {
            name: "x".into(),
            version: "1".into(),
            description: String::new(),
            params: vec![
                ParamInfo {
                    name: "catch_angle_deg".into(),
                    unit: "deg".into(),
                    min: 0.0,
                    max: 180.0,
                    default_value: 110.0,
                    help: String::new(),
                },
                ParamInfo {
                    name: "gain_nms_per_rad".into(),
                    unit: "N·m·s/rad".into(),
                    min: 0.0,
                    max: 10.0,
                    default_value: 1.0,
                    help: String::new(),
                },
            ],
            choices: vec![ChoiceInfo {
                key: "mas".into(),
                help: String::new(),
                default_option: 0,
                options: vec![
                    OptionInfo {
                        name: "1".into(),
                        settings: vec![("catch_angle_deg".into(), 110.0)],
                    },
                    OptionInfo {
                        name: "1+".into(),
                        settings: vec![("catch_angle_deg".into(), 80.0)],
                    },
                    OptionInfo {
                        name: "2".into(),
                        settings: vec![("gain_nms_per_rad".into(), 3.0)],
                    },
                ],
            }],
            activity: Some(crate::Activity::Passive),
        }
    }

    fn e(k: &str, v: Value) -> (String, Value) {
        (k.into(), v)
    }

    #[test]
    fn defaults_then_choice_then_overrides() {
        let i = info();
        assert!(i.validate().is_ok());
        assert_eq!(i.resolve(&[]).unwrap(), vec![110.0, 1.0]);
        assert_eq!(
            i.resolve(&[e("mas", Value::Text("1+".into()))]).unwrap(),
            vec![80.0, 1.0]
        );
        // A bare number selects the option of that name.
        assert_eq!(
            i.resolve(&[e("mas", Value::Number(2.0))]).unwrap(),
            vec![110.0, 3.0]
        );
        let v = i
            .resolve(&[
                e("mas", Value::Text("1+".into())),
                e("catch_angle_deg", Value::Number(95.0)),
            ])
            .unwrap();
        assert_eq!(v, vec![95.0, 1.0]);
    }

    #[test]
    fn refusals_say_what_is_wrong() {
        let i = info();
        let err = i
            .resolve(&[e("catch_angle_rad", Value::Number(1.0))])
            .unwrap_err();
        match &err[0] {
            ParamError::WrongUnit {
                expected,
                converted,
                ..
            } => {
                assert_eq!(expected, "catch_angle_deg");
                assert!((converted.unwrap() - 57.29578).abs() < 1e-4);
            }
            other => panic!("{other:?}"),
        }
        let err = i
            .resolve(&[e("catch_angle_deg", Value::Number(200.0))])
            .unwrap_err();
        assert!(matches!(err[0], ParamError::OutOfRange { .. }), "{err:?}");
        let err = i.resolve(&[e("speed", Value::Number(1.0))]).unwrap_err();
        let text = err[0].to_string();
        assert!(
            text.contains("unknown parameter `speed`") && text.contains("mas (1|1+|2)"),
            "{text}"
        );
        let err = i.resolve(&[e("mas", Value::Text("4".into()))]).unwrap_err();
        assert!(err[0].to_string().contains("\"1+\""), "{}", err[0]);
        let err = i
            .resolve(&[e("gain_nms_per_rad", Value::Text("high".into()))])
            .unwrap_err();
        assert!(matches!(err[0], ParamError::BadValue { .. }));
    }

    #[test]
    fn flawed_declarations_are_caught() {
        let mut i = info();
        i.choices[0].options[0].settings[0].0 = "nothing".into();
        assert!(
            i.validate()
                .unwrap_err()
                .contains("unknown parameter nothing")
        );
        let mut i = info();
        i.params[0].default_value = 500.0;
        assert!(i.validate().is_err());
    }

    #[test]
    fn linear_joints_take_linear_names_and_refuse_rotational_ones() {
        let i = info();
        let e = |k: &str, v: f64| (k.to_string(), Value::Number(v));
        let mapped = i
            .linear_entries(&[e("gain_ns_per_m", 2.0), e("catch_angle_deg", 90.0)])
            .unwrap();
        assert_eq!(
            mapped,
            vec![e("gain_nms_per_rad", 2.0), e("catch_angle_deg", 90.0)]
        );
        assert_eq!(i.resolve(&mapped).unwrap(), vec![90.0, 2.0]);
        let err = i.linear_entries(&[e("gain_nms_per_rad", 2.0)]).unwrap_err();
        assert_eq!(
            err,
            vec![ParamError::RotationalName {
                key: "gain_nms_per_rad".into(),
                linear: "gain_ns_per_m".into()
            }]
        );
        assert!(
            err[0].to_string().contains("write `gain_ns_per_m`"),
            "{}",
            err[0]
        );
    }

    #[test]
    fn linear_names_swap_the_unit_tokens() {
        assert_eq!(
            linear_name("stiffness_nm_per_rad").as_deref(),
            Some("stiffness_n_per_m")
        );
        assert_eq!(
            linear_name("damping_nms_per_rad").as_deref(),
            Some("damping_ns_per_m")
        );
        assert_eq!(
            linear_name("rest_position_rad").as_deref(),
            Some("rest_position_m")
        );
        assert_eq!(linear_name("radius_ratio"), None);
        assert_eq!(linear_name("catch_angle_deg"), None);
    }
}
