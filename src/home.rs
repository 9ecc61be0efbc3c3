//! Where the project's own files are, wherever the binary runs from: the
//! profiles and sessions, and (for `new-plugin`) a checkout's plugin ABI.
//!
//! Profiles are looked for in order: `--profiles DIR` (or `TONUS_PROFILES`),
//! the working directory's checkout (`profiles/` here or in a parent), a
//! checkout or an install around the executable (`target/release/tonus` in a
//! checkout, `bin/tonus` beside `share/tonus/profiles`), and last the
//! profiles and sessions shipped inside the binary, written out once to a
//! folder of the temporary directory named by their hash.

use anyhow::Context;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The profiles and sessions this binary ships (the checkout's, at build time).
const SHIPPED: [(&str, &str); 9] = [
    (
        "elbow-trainer.toml",
        include_str!("../profiles/elbow-trainer.toml"),
    ),
    ("mr-sea.toml", include_str!("../profiles/mr-sea.toml")),
    (
        "elbow-pendulum.toml",
        include_str!("../profiles/elbow-pendulum.toml"),
    ),
    (
        "nesm-gamma.toml",
        include_str!("../profiles/nesm-gamma.toml"),
    ),
    (
        "sessions/demo.toml",
        include_str!("../profiles/sessions/demo.toml"),
    ),
    (
        "sessions/elbow-assistance.toml",
        include_str!("../profiles/sessions/elbow-assistance.toml"),
    ),
    (
        "sessions/mr-sea.toml",
        include_str!("../profiles/sessions/mr-sea.toml"),
    ),
    (
        "sessions/mr-sea-wall.toml",
        include_str!("../profiles/sessions/mr-sea-wall.toml"),
    ),
    (
        "sessions/nesm-transparency.toml",
        include_str!("../profiles/sessions/nesm-transparency.toml"),
    ),
];

static OVERRIDE: OnceLock<PathBuf> = OnceLock::new();
static FOUND: OnceLock<PathBuf> = OnceLock::new();

/// `--profiles DIR`: use this folder (set once, before anything is looked up).
pub fn set_profiles(dir: PathBuf) {
    let _ = OVERRIDE.set(dir);
}

/// Is `dir` a profiles folder (it holds the shipped robots' profiles)?
fn is_profiles(dir: &Path) -> bool {
    dir.join("elbow-trainer.toml").is_file() && dir.join("sessions").is_dir()
}

/// The folder of profiles (with `sessions/` in it).
pub fn profiles() -> anyhow::Result<PathBuf> {
    if let Some(dir) = OVERRIDE.get() {
        anyhow::ensure!(dir.is_dir(), "--profiles {}: no such folder", dir.display());
        return Ok(dir.clone());
    }
    if let Some(dir) = FOUND.get() {
        return Ok(dir.clone());
    }
    let dir = find_profiles()?;
    Ok(FOUND.get_or_init(|| dir).clone())
}

fn find_profiles() -> anyhow::Result<PathBuf> {
    if let Ok(cwd) = std::env::current_dir() {
        for d in cwd.ancestors() {
            if is_profiles(&d.join("profiles")) {
                return Ok(d.join("profiles"));
            }
        }
    }
    if let Ok(exe) = std::env::current_exe().and_then(|e| e.canonicalize()) {
        for d in exe.ancestors().skip(1).take(4) {
            for candidate in [d.join("profiles"), d.join("share/tonus/profiles")] {
                if is_profiles(&candidate) {
                    return Ok(candidate);
                }
            }
        }
    }
    shipped()
}

/// The shipped profiles, written out once to `$TMPDIR/tonus-profiles-<hash>`.
fn shipped() -> anyhow::Result<PathBuf> {
    let mut all = String::new();
    for (name, text) in SHIPPED {
        all.push_str(name);
        all.push_str(text);
    }
    let tag = tonus_messages::hex(&tonus_plugin_host::sha256(all.as_bytes()));
    let dir = std::env::temp_dir().join(format!("tonus-profiles-{}", &tag[..16]));
    if is_profiles(&dir) {
        return Ok(dir);
    }
    // Written beside, then renamed into place: a reader never sees half.
    let tmp = std::env::temp_dir().join(format!(
        "tonus-profiles-{}.{}",
        &tag[..16],
        std::process::id()
    ));
    for (name, text) in SHIPPED {
        let path = tmp.join(name);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("creating {}", parent.display()))?;
        }
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    if std::fs::rename(&tmp, &dir).is_err() {
        // Another process wrote it first.
        let _ = std::fs::remove_dir_all(&tmp);
    }
    anyhow::ensure!(
        is_profiles(&dir),
        "could not write the shipped profiles to {}",
        dir.display()
    );
    Ok(dir)
}

/// A shipped profile or session by its name in `profiles/`, absolute.
pub fn profile(name: &str) -> anyhow::Result<PathBuf> {
    let path = profiles()?.join(name);
    std::fs::canonicalize(&path).with_context(|| format!("the profile {}", path.display()))
}

/// Is `dir` a tonus checkout (the workspace with the plugin ABI crate)?
fn is_checkout(dir: &Path) -> bool {
    dir.join("Cargo.toml").is_file() && dir.join("runtime/plugin/Cargo.toml").is_file()
}

/// The checkout around `start` (it or a parent), if any.
pub fn checkout_around(start: &Path) -> Option<PathBuf> {
    start
        .ancestors()
        .find(|d| is_checkout(d))
        .map(Path::to_path_buf)
}

/// The checkout a new plugin goes into: the working directory's, else the
/// one the executable was built in (found from where it is, not baked in).
pub fn checkout() -> anyhow::Result<PathBuf> {
    let from_cwd = std::env::current_dir()
        .ok()
        .and_then(|d| checkout_around(&d));
    let from_exe = || {
        std::env::current_exe()
            .and_then(|e| e.canonicalize())
            .ok()
            .and_then(|e| e.parent().and_then(checkout_around))
    };
    from_cwd.or_else(from_exe).context(
        "no tonus checkout here: a plugin crate builds against the checkout's runtime/plugin; \
         run this inside a checkout (or give --dir inside one)",
    )
}
