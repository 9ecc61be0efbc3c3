//! The Debian package, as a lab PC installs it: built with cargo-deb from
//! what `cargo build --workspace` built, unpacked with `dpkg-deb -x` into a
//! temporary root, and the demo run from there, with no checkout around.

mod common;

use common::*;
use std::process::Command;

#[test]
fn the_package_unpacked_runs_the_demo_with_its_own_plugins_and_profiles() {
    let sb = Sandbox::new("deb");
    let deb = sb.dir.join("tonus.deb");
    // Its faster compression: what is checked is the package's contents (a
    // lab's package, `scripts/package-deb`, compresses as cargo-deb does).
    let out = common::as_from_a_shell(&mut Command::new(root().join("scripts/package-deb")))
        .args(["--profile", "dev", "--no-build", "--fast", "-o"])
        .arg(&deb)
        .output()
        .expect("scripts/package-deb");
    assert!(
        out.status.success(),
        "package-deb failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let installed = sb.dir.join("root");
    let out = Command::new("dpkg-deb")
        .arg("-x")
        .arg(&deb)
        .arg(&installed)
        .output()
        .expect("dpkg-deb (dpkg) is needed for this test");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let exe = installed.join("usr/bin/tonus");
    assert!(exe.exists());
    // The shipped plugins, and not the tests' own.
    let plugins = installed.join("usr/lib/tonus/plugins");
    for p in [
        "spasticity",
        "lead_pipe",
        "cogwheel",
        "assistance",
        "transparency",
    ] {
        assert!(
            plugins.join(format!("libtonus_plugin_{p}.so")).exists(),
            "{p}"
        );
    }
    assert!(!plugins.join("libtonus_plugin_faulty.so").exists());
    assert!(
        installed
            .join("usr/share/tonus/profiles/sessions/demo.toml")
            .exists()
    );
    // The station's unit grants what real time needs.
    let unit =
        std::fs::read_to_string(installed.join("usr/lib/systemd/system/tonus-station.service"))
            .unwrap();
    for line in [
        "LimitRTPRIO=50",
        "LimitMEMLOCK=infinity",
        "ExecStart=/usr/bin/tonus run ${TONUS_SESSION}",
        "User=tonus",
    ] {
        assert!(unit.contains(line), "{line}: {unit}");
    }
    // As an installed user runs it: from a folder that is no checkout, with
    // no plugin path of the tests'.
    let work = sb.dir.join("home");
    std::fs::create_dir_all(&work).unwrap();
    let tonus = |args: &[&str]| {
        Command::new(&exe)
            .args(args)
            .current_dir(&work)
            .env("TONUS_NAMESPACE", &sb.namespace)
            .env_remove("TONUS_PLUGIN_PATH")
            .env_remove("TONUS_PROFILES")
            .output()
            .unwrap()
    };
    let listed = String::from_utf8_lossy(&tonus(&["plugins"]).stdout).to_string();
    assert!(
        listed.contains(&plugins.display().to_string()),
        "plugins from elsewhere: {listed}"
    );
    let s = json(&tonus(&["run", "--duration", "2", "--json"]));
    assert_eq!(s["session"], "demo", "{s}");
    let t = &s["trainers"][0];
    assert_eq!(t["driver"]["cycles"], 2000, "{t}");
    assert_eq!(t["behaviour_host"]["behaviour"], "spasticity", "{t}");
    assert_eq!(t["behaviour_host"]["faults"], 0, "{t}");
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}
