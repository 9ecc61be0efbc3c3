//! The oracles are the pinned versions, or no test passes on them: every
//! oracle script checks what it imports against scripts/oracles.txt.

mod common;

use std::process::Command;

fn require(pins: Option<&std::path::Path>, names: &[&str]) -> std::process::Output {
    let script = format!(
        "import sys; sys.path.insert(0, {:?}); import pins; pins.require({})",
        common::root().join("scripts/oracles").display().to_string(),
        names
            .iter()
            .map(|n| format!("{n:?}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let mut cmd = Command::new(common::python());
    cmd.arg("-c").arg(script);
    if let Some(p) = pins {
        cmd.env("TONUS_ORACLE_PINS", p);
    }
    cmd.output().unwrap()
}

#[test]
fn the_installed_oracles_are_the_pinned_versions() {
    let out = require(
        None,
        &[
            "numpy",
            "scipy",
            "control",
            "mcap",
            "zstandard",
            "lz4",
            "iceoryx2",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn an_oracle_of_another_version_is_refused() {
    let sb = common::Sandbox::new("pins");
    let pins = sb.write("oracles.txt", "numpy==0.0.1\n");
    let out = require(Some(&pins), &["numpy"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("numpy") && err.contains("pinned 0.0.1"),
        "{err}"
    );
    let out = require(Some(&pins), &["scipy"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("not pinned"));
}
