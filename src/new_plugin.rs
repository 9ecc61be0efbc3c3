//! `tonus new-plugin NAME`: a new behaviour crate from a template that builds,
//! loads, and passes its own test.

use anyhow::{Context, bail};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// `lead-pipe` → `LeadPipe`.
pub(crate) fn camel(name: &str) -> String {
    name.split('-')
        .map(|w| {
            let mut c = w.chars();
            match c.next() {
                Some(f) => f.to_ascii_uppercase().to_string() + c.as_str(),
                None => String::new(),
            }
        })
        .collect()
}

/// The longest plugin or device name: a trainer id's length.
const MAX_NAME: usize = 32;

/// Refuses a crate name that is not lowercase letters, digits and '-',
/// starting with a letter (`what`: "plugin", "device"; `example` one).
pub(crate) fn check_name(what: &str, name: &str, example: &str) -> anyhow::Result<()> {
    if name.is_empty()
        || !name
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-')
        || name.starts_with('-')
        || name.ends_with('-')
        || name.contains("--")
        || name.starts_with(|c: char| c.is_ascii_digit())
    {
        bail!(
            "{what} name {name:?} must be lowercase letters, digits and '-', starting with a letter (for example {example:?})"
        );
    }
    // Its trainer's id in the session written beside it is the name too.
    if name.len() > MAX_NAME {
        bail!(
            "{what} name of {} characters is too long: at most {MAX_NAME} (for example {example:?})",
            name.len()
        );
    }
    if name == tonus_device::RESERVED_ID {
        bail!("{what} name {name:?} is reserved (the session's own namespace); pick another");
    }
    Ok(())
}

/// `to` relative to `from` (both absolute), for a path dependency.
fn relative(from: &Path, to: &Path) -> PathBuf {
    let f: Vec<_> = from.components().collect();
    let t: Vec<_> = to.components().collect();
    let common = f.iter().zip(&t).take_while(|(a, b)| a == b).count();
    if common == 0 {
        return to.to_path_buf();
    }
    let mut out = PathBuf::new();
    for _ in common..f.len() {
        out.push("..");
    }
    for c in &t[common..] {
        out.push(c);
    }
    out
}

/// Creates the crate; prints what to do next.
pub fn create(name: &str, dir: Option<&Path>) -> anyhow::Result<ExitCode> {
    check_name("plugin", name, "clonus")?;
    let parent = match dir {
        Some(d) => d.to_path_buf(),
        None => crate::home::checkout()?.join("plugins"),
    };
    std::fs::create_dir_all(&parent).with_context(|| format!("creating {}", parent.display()))?;
    let parent = parent.canonicalize()?;
    // The plugin ABI of the checkout the crate lands in (a workspace member
    // must depend on its own workspace's crate), else the working
    // directory's or the executable's checkout.
    let root = match crate::home::checkout_around(&parent) {
        Some(root) => root,
        None => crate::home::checkout()?,
    };
    let crate_dir = parent.join(name);
    if crate_dir.exists() {
        bail!(
            "{} already exists; pick another name or remove it",
            crate_dir.display()
        );
    }
    let abi = root
        .join("runtime/plugin")
        .canonicalize()
        .context("locating runtime/plugin")?;
    let dep = relative(&crate_dir, &abi);
    let lib = name.replace('-', "_");
    let ty = camel(name);
    std::fs::create_dir_all(crate_dir.join("src"))?;
    std::fs::write(
        crate_dir.join("Cargo.toml"),
        format!(
            r#"[package]
name = "tonus-plugin-{name}"
description = "Behaviour plugin: {name} (describe the condition here)."
version = "0.1.0"
edition = "2024"
license = "Apache-2.0"

[lib]
name = "tonus_plugin_{lib}"
crate-type = ["cdylib", "rlib"]

[dependencies]
tonus-plugin = {{ path = "{}" }}
"#,
            dep.display()
        ),
    )?;
    std::fs::write(
        crate_dir.join("src/lib.rs"),
        format!(
            r#"//! `{name}`: a new pathology for tonus.
//!
//! Start from this velocity-dependent tone, τ = −b θ' (the torque the tissue
//! applies to the limb: against the motion), and replace `step` with your model.
//! Cite the paper and equation each term comes from, and put the unit of every
//! parameter in its name.

use tonus_plugin::{{Activity, Behaviour, Descriptor, Input, Output, Param, ParamValues, export_behaviour}};

/// The behaviour's state.
pub struct {ty} {{
    damping_nms_per_rad: f64,
}}

impl Behaviour for {ty} {{
    const DESCRIPTOR: Descriptor = Descriptor {{
        name: c"{name}",
        version: c"0.1.0",
        description: c"{name}: velocity-dependent tone (template)",
        params: &[Param::new(
            c"damping_nms_per_rad",
            c"N·m·s/rad",
            0.0,
            5.0,
            0.5,
            c"Resistance per unit of stretch speed",
        )],
        choices: &[],
        // A resistance only takes energy from the person: passive (the
        // passivity controller keeps it so). One that may push: Active.
        activity: Activity::Passive,
    }};

    fn create(p: &ParamValues) -> Result<Self, String> {{
        Ok(Self {{ damping_nms_per_rad: p.get("damping_nms_per_rad")? }})
    }}

    fn step(&mut self, input: &Input, output: &mut Output) {{
        for i in 0..input.joint_count() {{
            output.torque[i] = -self.damping_nms_per_rad * input.joint[i].velocity;
        }}
    }}

    fn reset(&mut self) {{}}
}}

export_behaviour!({ty});

#[cfg(test)]
mod tests {{
    use super::*;
    use tonus_plugin::{{Value, instantiate}};

    #[test]
    fn resists_the_motion_in_proportion_to_speed() {{
        let mut b = instantiate::<{ty}>(&[("damping_nms_per_rad", Value::Number(0.5))]).unwrap();
        let mut input = Input {{ joints: 1, dt_s: 1e-3, ..Input::default() }};
        input.joint[0].velocity = 2.0;
        let mut out = Output::default();
        b.step(&input, &mut out);
        assert_eq!(out.torque[0], -1.0);
    }}

    #[test]
    fn refuses_a_value_outside_its_range() {{
        assert!(instantiate::<{ty}>(&[("damping_nms_per_rad", Value::Number(-1.0))]).is_err());
    }}
}}
"#
        ),
    )?;
    std::fs::write(
        crate_dir.join("README.md"),
        format!(
            "# tonus-plugin-{name}\n\nBehaviour `{name}`. Describe the condition, the paper and equations it\nfollows, and how you read their units.\n\n    cargo test -p tonus-plugin-{name}\n    cargo build -p tonus-plugin-{name}\n    tonus plugin check {name}    # offline: largest step, energy per stretch, passive?\n    tonus plugins\n"
        ),
    )?;
    println!("created {}", crate_dir.display());
    println!(
        "next: cargo test -p tonus-plugin-{name} && cargo build -p tonus-plugin-{name} && tonus plugin check {name}"
    );
    println!("then: behaviour.name = \"{name}\" in a session, or tonus swap --trainer ID {name}");
    Ok(ExitCode::SUCCESS)
}
