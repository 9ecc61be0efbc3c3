//! Profiles and sessions in TOML.
//!
//! A [`Source`] holds one file's text; [`Source::deserialize`] and
//! [`Source::deserialize_at`] read all or part of it into a serde type and turn
//! every error into a [`ConfigError`] that names the file, line, column and
//! key. Validated number types refuse impossible values where they are read.
//!
//! ```
//! use serde::Deserialize;
//! use tonus_config::{Positive, Source};
//!
//! #[derive(Debug, Deserialize)]
//! #[serde(deny_unknown_fields)]
//! struct Spring { k_s_nm_per_rad: Positive }
//!
//! let ok = Source::from_text("spring.toml", "k_s_nm_per_rad = 55.0\n");
//! assert_eq!(ok.deserialize::<Spring>().unwrap().k_s_nm_per_rad.get(), 55.0);
//!
//! let bad = Source::from_text("spring.toml", "k_s_nm_per_rad = -1\n");
//! let err = bad.deserialize::<Spring>().unwrap_err().to_string();
//! assert!(err.starts_with("spring.toml:1:"), "{err}");
//! assert!(err.contains("k_s_nm_per_rad"), "{err}");
//! assert!(err.contains("must be greater than 0"), "{err}");
//! ```

#![warn(missing_docs)]

mod numbers;
mod schema;

/// Numbers as the command line takes them (every command's and bench's
/// options share these parsers).
pub mod args {
    /// The largest number of seconds any option takes (11.6 days).
    pub const MAX_SECONDS: f64 = 1e6;
    /// The smallest: one loop period (a smaller one would round to nothing).
    pub const MIN_SECONDS: f64 = 0.001;

    /// A number of seconds on the command line: finite, more than 0, at most
    /// [`MAX_SECONDS`] (so that every conversion to a `Duration` or a cycle
    /// count holds).
    pub fn seconds(s: &str) -> Result<f64, String> {
        s.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| (MIN_SECONDS..=MAX_SECONDS).contains(v))
            .ok_or_else(|| {
                format!("{s:?}: a number of seconds, from {MIN_SECONDS} to {MAX_SECONDS}")
            })
    }
}

pub use numbers::{Finite, Fraction, NonNegative, Positive, exactly, sig6};
pub use schema::{
    Clock, DEFAULT_GROUP_SIZE, DeviceSection, ISOLATED_UP_TO, Isolation, MAX_GROUP_SIZE,
    PassivityMode, ProfileHeader, RealtimeMode, SessionFile, SessionSection, TrainerEntry,
    consecutive_groups, table,
};
/// A table of a session built in code (a behaviour's parameters, an
/// operator, a controller's overrides), as [`table`] makes one.
pub use toml::Table;

use core::fmt;
use core::ops::Range;
use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};
use toml::Spanned;
use toml::de::{DeTable, DeValue, ValueDeserializer};

/// One step of a path into a TOML document.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Key {
    /// A table key.
    Name(String),
    /// An array index.
    Index(usize),
}

impl From<&str> for Key {
    fn from(value: &str) -> Self {
        Key::Name(value.to_string())
    }
}

impl From<usize> for Key {
    fn from(value: usize) -> Self {
        Key::Index(value)
    }
}

/// Formats a key path the way a TOML reader writes it: `trainer[0].operator.speed`.
pub fn key_path(path: &[Key]) -> String {
    let mut out = String::new();
    for key in path {
        match key {
            Key::Name(name) => {
                if !out.is_empty() {
                    out.push('.');
                }
                out.push_str(name);
            }
            Key::Index(i) => out.push_str(&format!("[{i}]")),
        }
    }
    out
}

/// An error in a profile or session, located in its file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigError {
    /// The file, as given.
    pub file: PathBuf,
    /// 1-based line, 0 when the error concerns the whole file.
    pub line: usize,
    /// 1-based column.
    pub column: usize,
    /// The key the error concerns, when known.
    pub key: Option<String>,
    /// What is wrong, and what would be valid.
    pub message: String,
    /// The offending line of the file, for display.
    pub snippet: Option<String>,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if self.line > 0 {
            write!(f, ":{}:{}", self.line, self.column)?;
        }
        f.write_str(": ")?;
        if let Some(key) = &self.key
            && !self.message.contains(&format!("`{key}`"))
        {
            write!(f, "key `{key}`: ")?;
        }
        f.write_str(&self.message)?;
        if let Some(snippet) = &self.snippet {
            write!(f, "\n    {:>4} | {}", self.line, snippet)?;
        }
        Ok(())
    }
}

impl std::error::Error for ConfigError {}

/// The text of one TOML file.
#[derive(Debug, Clone)]
pub struct Source {
    path: PathBuf,
    text: String,
}

impl Source {
    /// Reads a file.
    ///
    /// Only a regular file is read (a FIFO or a device would block or never
    /// end); an empty file and one that is not UTF-8 are refused, the latter
    /// with the byte offset of the first bad byte.
    pub fn read(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = path.as_ref();
        let fail = |message: String| ConfigError {
            file: path.to_path_buf(),
            line: 0,
            column: 0,
            key: None,
            message,
            snippet: None,
        };
        let meta =
            std::fs::metadata(path).map_err(|e| fail(format!("cannot read the file: {e}")))?;
        if !meta.is_file() {
            return Err(fail(if meta.is_dir() {
                "is a directory, not a profile or session file".into()
            } else {
                "is not a regular file (a FIFO, socket or device); give a TOML file".into()
            }));
        }
        let bytes = std::fs::read(path).map_err(|e| fail(format!("cannot read the file: {e}")))?;
        if bytes.iter().all(|b| b.is_ascii_whitespace()) {
            return Err(fail(
                "the file is empty: a profile needs a [device] table, a session a [session] table and a [[trainer]]".into(),
            ));
        }
        let text = String::from_utf8(bytes).map_err(|e| {
            let at = e.utf8_error().valid_up_to();
            fail(format!(
                "not UTF-8 text: invalid byte 0x{:02x} at byte offset {at}",
                e.as_bytes()[at]
            ))
        })?;
        Ok(Self::from_text(path, text))
    }

    /// A source from text already in memory (tests, command-line overrides).
    pub fn from_text(path: impl AsRef<Path>, text: impl Into<String>) -> Self {
        Self {
            path: path.as_ref().to_path_buf(),
            text: text.into(),
        }
    }

    /// The file path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The file's text.
    pub fn text(&self) -> &str {
        &self.text
    }

    /// The directory relative paths in this file are resolved against.
    pub fn dir(&self) -> &Path {
        self.path.parent().unwrap_or_else(|| Path::new("."))
    }

    /// Resolves a path written in this file against the file's directory.
    pub fn resolve(&self, written: &str) -> PathBuf {
        let p = Path::new(written);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.dir().join(p)
        }
    }

    fn parse(&self) -> Result<Spanned<DeTable<'_>>, ConfigError> {
        DeTable::parse(&self.text).map_err(|e| self.error_from_toml(e))
    }

    /// Reads the whole file into `T`.
    pub fn deserialize<T: DeserializeOwned>(&self) -> Result<T, ConfigError> {
        let root = self.parse()?;
        let span = root.span();
        let value = Spanned::new(span, DeValue::Table(root.into_inner()));
        T::deserialize(ValueDeserializer::from(value)).map_err(|e| self.error_from_toml(e))
    }

    /// Reads the value at `path` into `T`; `Ok(None)` when it is absent.
    pub fn deserialize_at<T: DeserializeOwned>(
        &self,
        path: &[Key],
    ) -> Result<Option<T>, ConfigError> {
        let root = self.parse()?;
        let span = root.span();
        let mut value = Spanned::new(span, DeValue::Table(root.into_inner()));
        for key in path {
            let next = match (value.get_ref(), key) {
                (DeValue::Table(table), Key::Name(name)) => table.get(name.as_str()).cloned(),
                (DeValue::Array(array), Key::Index(i)) => array.get(*i).cloned(),
                _ => None,
            };
            match next {
                Some(v) => value = v,
                None => return Ok(None),
            }
        }
        T::deserialize(ValueDeserializer::from(value))
            .map(Some)
            .map_err(|e| self.error_from_toml(e))
    }

    /// Whether the file writes a value at `path` (not only its table).
    pub fn has(&self, path: &[Key]) -> bool {
        let Ok(root) = self.parse() else { return false };
        let mut value = DeValue::Table(root.into_inner());
        for key in path {
            let next = match (&value, key) {
                (DeValue::Table(table), Key::Name(name)) => {
                    table.get(name.as_str()).map(|v| v.get_ref().clone())
                }
                (DeValue::Array(array), Key::Index(i)) => {
                    array.get(*i).map(|v| v.get_ref().clone())
                }
                _ => None,
            };
            match next {
                Some(v) => value = v,
                None => return false,
            }
        }
        true
    }

    /// The byte span of the value at `path`, if present.
    pub fn span_of(&self, path: &[Key]) -> Option<Range<usize>> {
        let root = self.parse().ok()?;
        let span = root.span();
        let mut value = Spanned::new(span, DeValue::Table(root.into_inner()));
        let mut key_span = None;
        for (depth, key) in path.iter().enumerate() {
            let next = match (value.get_ref(), key) {
                (DeValue::Table(table), Key::Name(name)) => {
                    let found = table.get_key_value(name.as_str());
                    if found.is_some() {
                        key_span = found.map(|(k, _)| k.span());
                    }
                    found.map(|(_, v)| v.clone())
                }
                (DeValue::Array(array), Key::Index(i)) => {
                    // An element has no key of its own: its own span, not the array's key.
                    key_span = None;
                    array.get(*i).cloned()
                }
                _ => None,
            };
            match next {
                Some(v) => value = v,
                // Absent (a table the file left out): point at where it
                // belongs, the deepest part of the path that is there.
                None if depth > 0 => return key_span.or(Some(value.span())),
                None => return None,
            }
        }
        // Prefer the key's own position: a table value's span may start at its header.
        key_span.or(Some(value.span()))
    }

    /// An error about the value at `path` (falls back to the file when absent).
    pub fn error_at(&self, path: &[Key], message: impl Into<String>) -> ConfigError {
        let span = self.span_of(path);
        let mut err = self.error_span(span, message);
        err.key = (!path.is_empty()).then(|| key_path(path));
        err
    }

    fn error_span(&self, span: Option<Range<usize>>, message: impl Into<String>) -> ConfigError {
        // A file that is no TOML file (`/etc/passwd` named as a profile) is
        // named, never quoted: its lines are not the user's to print.
        let quotable = self.path.extension().is_some_and(|e| e == "toml");
        let (line, column, snippet) = match span {
            Some(span) => {
                let (line, column) = self.line_col(span.start);
                (line, column, self.line_text(line).filter(|_| quotable))
            }
            None => (0, 0, None),
        };
        ConfigError {
            file: self.path.clone(),
            line,
            column,
            key: snippet.as_deref().and_then(key_of_line),
            message: message.into(),
            snippet,
        }
    }

    fn error_from_toml(&self, e: toml::de::Error) -> ConfigError {
        let mut message = e.message().trim().replace('\n', " ");
        let written = e
            .span()
            .and_then(|r| self.text.get(r))
            .map(|t| t.trim().to_string());
        if message == "duplicate key"
            && let Some(key) = &written
        {
            message = format!(
                "duplicate key `{}`: it is written twice here; write each table and key once",
                key.trim_matches(|c| c == '[' || c == ']')
            );
        } else if message.contains(" as i128") {
            // toml's own words name its integer type, not the problem.
            let number = message.split('`').nth(1).unwrap_or("").to_string();
            message = format!(
                "the integer {number} is too large for TOML (at most {}); write a decimal \
                 (for example 1.8e19) if that is what you meant",
                i64::MAX
            );
        }
        self.error_span(e.span(), message)
    }

    fn line_col(&self, offset: usize) -> (usize, usize) {
        let before = &self.text[..offset.min(self.text.len())];
        let line = before.matches('\n').count() + 1;
        let column = before
            .rfind('\n')
            .map_or(before.len(), |i| before.len() - i - 1)
            + 1;
        (line, column)
    }

    fn line_text(&self, line: usize) -> Option<String> {
        self.text
            .lines()
            .nth(line.checked_sub(1)?)
            .map(|l| l.trim_end().to_string())
    }
}

/// The key written on a `key = value` line, if the line is one.
fn key_of_line(line: &str) -> Option<String> {
    let line = line.trim();
    if line.starts_with('[') || line.starts_with('#') {
        return None;
    }
    let (key, _) = line.split_once('=')?;
    Some(key.trim().trim_matches('"').to_string())
}

/// Several errors found in one pass, printed one per line.
#[derive(Debug, Clone, Default)]
pub struct ConfigErrors(pub Vec<ConfigError>);

impl fmt::Display for ConfigErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, e) in self.0.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{e}")?;
        }
        Ok(())
    }
}

impl std::error::Error for ConfigErrors {}

impl From<ConfigError> for ConfigErrors {
    fn from(value: ConfigError) -> Self {
        Self(vec![value])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        stiffness_nm_per_rad: Positive,
        ratio: Fraction,
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Outer {
        name: String,
        inner: Inner,
    }

    const GOOD: &str = "name = \"x\"\n\n[inner]\nstiffness_nm_per_rad = 3\nratio = 0.5\n";

    #[test]
    fn reads_a_valid_document() {
        let src = Source::from_text("a.toml", GOOD);
        let outer: Outer = src.deserialize().unwrap();
        assert_eq!(outer.inner.stiffness_nm_per_rad.get(), 3.0);
    }

    #[test]
    fn unknown_key_names_line_and_valid_keys() {
        let src = Source::from_text("a.toml", GOOD.replace("ratio", "ratoi"));
        let err = src.deserialize::<Outer>().unwrap_err();
        assert_eq!(err.line, 5, "{err}");
        let text = err.to_string();
        assert!(text.contains("ratoi"), "{text}");
        assert!(text.contains("stiffness_nm_per_rad"), "{text}");
    }

    #[test]
    fn wrong_type_names_line_and_key() {
        let src = Source::from_text("a.toml", GOOD.replace("= 3", "= \"stiff\""));
        let err = src.deserialize::<Outer>().unwrap_err();
        assert_eq!(err.line, 4, "{err}");
        assert_eq!(err.key.as_deref(), Some("stiffness_nm_per_rad"));
    }

    #[test]
    fn missing_key_is_named() {
        let src = Source::from_text("a.toml", GOOD.replace("ratio = 0.5\n", ""));
        let err = src.deserialize::<Outer>().unwrap_err().to_string();
        assert!(err.contains("missing field `ratio`"), "{err}");
    }

    #[test]
    fn impossible_values_are_refused_where_written() {
        let src = Source::from_text("a.toml", GOOD.replace("= 3", "= -3"));
        let err = src.deserialize::<Outer>().unwrap_err();
        assert_eq!(err.line, 4);
        assert!(err.message.contains("greater than 0"), "{err}");
        let src = Source::from_text("a.toml", GOOD.replace("0.5", "1.5"));
        let err = src.deserialize::<Outer>().unwrap_err();
        assert_eq!(err.line, 5);
        assert!(err.message.contains("between 0 and 1"), "{err}");
    }

    #[test]
    fn deserialize_at_keeps_document_lines() {
        let src = Source::from_text("a.toml", GOOD.replace("= 3", "= 0"));
        let err = src.deserialize_at::<Inner>(&["inner".into()]).unwrap_err();
        assert_eq!(err.line, 4, "{err}");
        assert!(
            src.deserialize_at::<Inner>(&["absent".into()])
                .unwrap()
                .is_none()
        );
    }

    #[test]
    fn error_at_points_to_the_key() {
        let src = Source::from_text("a.toml", GOOD);
        let err = src.error_at(&["inner".into(), "ratio".into()], "too small");
        assert_eq!((err.line, err.column), (5, 1), "{err}");
        assert_eq!(err.key.as_deref(), Some("inner.ratio"));
    }

    #[test]
    fn syntax_errors_have_a_line() {
        let src = Source::from_text("a.toml", "name = \n");
        let err = src.deserialize::<Outer>().unwrap_err();
        assert_eq!(err.line, 1, "{err}");
    }
}
