//! `tonus new-device NAME`: a new robot from a template (`templates/device/`)
//! that builds, passes its own tests, runs a session and its bench.
//!
//! A robot is its folder (`devices/NAME/`), its profile and session
//! (`profiles/NAME.toml`, `profiles/sessions/NAME.toml`), its dependency in
//! the workspace's `Cargo.toml` and its lines in `src/devices.rs`; this
//! writes all of them, or nothing if any is in the way.

use crate::new_plugin::{camel, check_name};
use anyhow::{Context, bail};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// The template's files: where each goes (`{name}` replaced) and its text.
const FILES: &[(&str, &str)] = &[
    (
        "devices/{name}/Cargo.toml",
        include_str!("../templates/device/Cargo.toml"),
    ),
    (
        "devices/{name}/README.md",
        include_str!("../templates/device/README.md"),
    ),
    (
        "devices/{name}/src/lib.rs",
        include_str!("../templates/device/src/lib.rs"),
    ),
    (
        "devices/{name}/src/profile.rs",
        include_str!("../templates/device/src/profile.rs"),
    ),
    (
        "devices/{name}/src/plant.rs",
        include_str!("../templates/device/src/plant.rs"),
    ),
    (
        "devices/{name}/src/controller.rs",
        include_str!("../templates/device/src/controller.rs"),
    ),
    (
        "devices/{name}/src/analysis.rs",
        include_str!("../templates/device/src/analysis.rs"),
    ),
    (
        "devices/{name}/src/bench.rs",
        include_str!("../templates/device/src/bench.rs"),
    ),
    (
        "devices/{name}/tests/step_response.rs",
        include_str!("../templates/device/tests/step_response.rs"),
    ),
    (
        "profiles/{name}.toml",
        include_str!("../templates/device/profile.toml"),
    ),
    (
        "profiles/sessions/{name}.toml",
        include_str!("../templates/device/session.toml"),
    ),
];

/// The template's text for robot `name`.
fn fill(text: &str, name: &str) -> String {
    text.replace("__name__", name)
        .replace("__crate__", &name.replace('-', "_"))
        .replace("__Type__", &camel(name))
}

/// `text` with `line` inserted after the last line that starts with
/// `after_prefix` inside the TOML table `[table]`.
fn insert_in_table(text: &str, table: &str, after_prefix: &str, line: &str) -> Option<String> {
    let header = format!("[{table}]\n");
    let start = text.find(&header)? + header.len();
    let end = text[start..]
        .find("\n[")
        .map_or(text.len(), |i| start + i + 1);
    let body = &text[start..end];
    let mut at = None;
    let mut offset = 0;
    for l in body.split_inclusive('\n') {
        offset += l.len();
        if l.starts_with(after_prefix) {
            at = Some(start + offset);
        }
    }
    let at = at?;
    Some(format!("{}{line}\n{}", &text[..at], &text[at..]))
}

/// `src/devices.rs` with `tonus_<crate>::KIND` and its `bench::BENCH`
/// added at the end of their lists.
fn register(text: &str, krate: &str) -> Option<String> {
    let text = append_to_list(
        text,
        "pub const DEVICES: &[DeviceKind] = &[\n",
        &format!("    tonus_{krate}::KIND,"),
    )?;
    append_to_list(
        &text,
        "pub const BENCHES: &[&dyn Bench] = &[\n",
        &format!("    &tonus_{krate}::bench::BENCH,"),
    )
}

/// `text` with `line` added as the last item of the list that `head` opens.
fn append_to_list(text: &str, head: &str, line: &str) -> Option<String> {
    let start = text.find(head)?;
    let end = start + text[start..].find("\n];")?;
    Some(format!("{}\n{line}{}", &text[..end], &text[end..]))
}

/// Creates the robot in the checkout `root` (default: the working
/// directory's); prints what to do next.
pub fn create(name: &str, root: Option<&Path>) -> anyhow::Result<ExitCode> {
    check_name("device", name, "wrist-sea")?;
    if crate::devices::DEVICES.iter().any(|d| d.name == name)
        || crate::devices::BENCHES.iter().any(|b| b.name() == name)
    {
        bail!("{name:?} is already a robot or a bench of this tonus; pick another name");
    }
    let root: PathBuf = match root {
        Some(r) => crate::home::checkout_around(
            &r.canonicalize()
                .with_context(|| format!("the checkout {}", r.display()))?,
        )
        .with_context(|| format!("{} is not a tonus checkout", r.display()))?,
        // Only the working directory's: never the one the executable was
        // built in, which a lab may not mean to change.
        None => std::env::current_dir()
            .ok()
            .and_then(|d| crate::home::checkout_around(&d))
            .context(
                "no tonus checkout here: a robot is a crate of the checkout's workspace; \
                 run this inside a checkout, or give --checkout DIR",
            )?,
    };
    let krate = name.replace('-', "_");
    let manifest_path = root.join("Cargo.toml");
    let registry_path = root.join("src/devices.rs");
    let manifest = std::fs::read_to_string(&manifest_path)
        .with_context(|| format!("reading {}", manifest_path.display()))?;
    let registry = std::fs::read_to_string(&registry_path)
        .with_context(|| format!("reading {}", registry_path.display()))?;
    // Everything is checked and computed before anything is written.
    let targets: Vec<(PathBuf, String)> = FILES
        .iter()
        .map(|(to, text)| (root.join(to.replace("{name}", name)), fill(text, name)))
        .collect();
    if let Some((taken, _)) = targets.iter().find(|(p, _)| p.exists()) {
        bail!(
            "{} already exists; pick another name or remove it",
            taken.display()
        );
    }
    let dependency = format!("tonus-{name} = {{ path = \"devices/{name}\" }}");
    if manifest.contains(&format!("tonus-{name} ")) {
        bail!(
            "{} already names tonus-{name}; pick another name",
            manifest_path.display()
        );
    }
    let manifest = insert_in_table(&manifest, "workspace.dependencies", "tonus-", &dependency)
        .and_then(|m| {
            insert_in_table(
                &m,
                "dependencies",
                "tonus-",
                &format!("tonus-{name} = {{ workspace = true, features = [\"bench\"] }}"),
            )
        })
        .with_context(|| {
            format!(
                "{} has no [workspace.dependencies] and [dependencies] with tonus crates",
                manifest_path.display()
            )
        })?;
    let registry = register(&registry, &krate).with_context(|| {
        format!(
            "{} has no `pub const DEVICES: &[DeviceKind] = &[` and \
             `pub const BENCHES: &[&dyn Bench] = &[` lists",
            registry_path.display()
        )
    })?;
    for (path, text) in &targets {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    std::fs::write(&manifest_path, manifest)
        .with_context(|| format!("writing {}", manifest_path.display()))?;
    std::fs::write(&registry_path, registry)
        .with_context(|| format!("writing {}", registry_path.display()))?;
    // The template is formatted for its placeholders; a name of another
    // length may move a line break.
    let sources: Vec<&PathBuf> = targets
        .iter()
        .map(|(p, _)| p)
        .filter(|p| p.extension().is_some_and(|e| e == "rs"))
        .collect();
    let formatted = std::process::Command::new("rustfmt")
        .args(["--edition", "2024"])
        .args(&sources)
        .status();
    if !formatted.is_ok_and(|s| s.success()) {
        eprintln!("note: rustfmt did not run; run `cargo fmt -p tonus-{name}`");
    }
    println!("created {}", root.join("devices").join(name).display());
    println!("  its profile: profiles/{name}.toml, its session: profiles/sessions/{name}.toml");
    println!("  registered in Cargo.toml and src/devices.rs");
    println!("next: cargo test -p tonus-{name} && cargo build");
    println!("then: tonus run profiles/sessions/{name}.toml, tonus bench {name}");
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dependency_goes_after_the_tables_last_tonus_line() {
        let text = "[workspace.dependencies]\ntonus-a = { path = \"a\" }\nserde = \"1\"\n\n[package]\nname = \"x\"\n\n[dependencies]\ntonus-a.workspace = true\nserde.workspace = true\n";
        let once =
            insert_in_table(text, "workspace.dependencies", "tonus-", "tonus-b = 1").unwrap();
        let twice =
            insert_in_table(&once, "dependencies", "tonus-", "tonus-b.workspace = true").unwrap();
        assert_eq!(
            twice,
            "[workspace.dependencies]\ntonus-a = { path = \"a\" }\ntonus-b = 1\nserde = \"1\"\n\n[package]\nname = \"x\"\n\n[dependencies]\ntonus-a.workspace = true\ntonus-b.workspace = true\nserde.workspace = true\n"
        );
        assert_eq!(
            insert_in_table(text, "dev-dependencies", "tonus-", "x"),
            None
        );
    }

    #[test]
    fn a_robot_is_added_at_the_end_of_both_lists() {
        let text = "pub const DEVICES: &[DeviceKind] = &[\n    tonus_a::KIND,\n];\n\n\
                    pub const BENCHES: &[&dyn Bench] = &[\n    &tonus_a::bench::BENCH,\n];\n";
        assert_eq!(
            register(text, "wrist_sea").unwrap(),
            "pub const DEVICES: &[DeviceKind] = &[\n    tonus_a::KIND,\n    tonus_wrist_sea::KIND,\n];\n\n\
             pub const BENCHES: &[&dyn Bench] = &[\n    &tonus_a::bench::BENCH,\n    \
             &tonus_wrist_sea::bench::BENCH,\n];\n"
        );
        assert_eq!(register("no list", "x"), None);
        // Both lists, or nothing.
        assert_eq!(
            register("pub const DEVICES: &[DeviceKind] = &[\n];\n", "x"),
            None
        );
    }

    #[test]
    fn the_template_is_filled_everywhere() {
        for (to, text) in FILES {
            let filled = fill(text, "wrist-sea");
            assert!(!filled.contains("__"), "{to} keeps a placeholder");
            assert!(!to.replace("{name}", "wrist-sea").contains('{'));
        }
        assert!(
            fill("tonus___crate__::KIND __Type__Profile", "wrist-sea")
                == "tonus_wrist_sea::KIND WristSeaProfile"
        );
    }
}
