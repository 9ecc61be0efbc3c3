//! Every kind of bad profile and session is refused by `tonus check` with the
//! file, the line, the key and what would be valid; nothing starts.

mod common;

use common::{EXAMINER, Sandbox, elbow_profile, elbow_session};

/// Runs `tonus check` on `text` written as `name`; returns (ok, stderr).
fn check(sb: &Sandbox, name: &str, text: &str) -> (bool, String) {
    let path = sb.write(name, text);
    let out = sb.run(&["check", path.to_str().unwrap()]);
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

fn profile_text() -> String {
    std::fs::read_to_string(elbow_profile()).unwrap()
}

/// The 1-based line of the first line of `text` that starts with `prefix`.
fn line_of(text: &str, prefix: &str) -> usize {
    text.lines().position(|l| l.starts_with(prefix)).unwrap() + 1
}

/// Replaces the line starting with `prefix` by `with`.
fn replace_line(text: &str, prefix: &str, with: &str) -> String {
    text.lines()
        .map(|l| {
            if l.starts_with(prefix) {
                with.to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[track_caller]
fn assert_refused(sb: &Sandbox, name: &str, text: &str, line: usize, needles: &[&str]) {
    let (ok, err) = check(sb, name, text);
    assert!(!ok, "accepted:\n{text}");
    let location = format!("{name}:{line}:");
    assert!(err.contains(&location), "expected {location} in:\n{err}");
    for n in needles {
        assert!(err.contains(n), "expected {n:?} in:\n{err}");
    }
}

#[test]
fn valid_files_pass() {
    let sb = Sandbox::new("cfgok");
    let root = common::root();
    // Every shipped profile and session.
    let mut files: Vec<String> = Vec::new();
    for dir in ["profiles", "profiles/sessions"] {
        for e in std::fs::read_dir(root.join(dir)).unwrap().flatten() {
            let p = e.path();
            if p.extension().is_some_and(|x| x == "toml") {
                files.push(p.to_string_lossy().into_owned());
            }
        }
    }
    assert!(files.len() >= 5, "{files:?}");
    let mut args = vec!["check"];
    args.extend(files.iter().map(String::as_str));
    let out = sb.run(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("valid profile") && stdout.contains("valid session"),
        "{stdout}"
    );
}

#[test]
fn bad_profiles_are_refused_with_file_line_and_key() {
    let sb = Sandbox::new("cfgp");
    let p = profile_text();

    // Unknown key: named, with the keys that would be valid.
    let text = replace_line(&p, "rom_max_deg", "rom_max_deg = 150.0\nrom_maximum = 3");
    let line = line_of(&text, "rom_maximum");
    assert_refused(&sb, "p1.toml", &text, line, &["rom_maximum", "rom_min_deg"]);

    // Missing key.
    let text = replace_line(&p, "mass_kg = 0.91", "");
    assert_refused(
        &sb,
        "p2.toml",
        &text,
        line_of(&text, "[forearm]"),
        &["missing field `mass_kg`"],
    );

    // Wrong type.
    let text = replace_line(&p, "gearbox_ratio", "gearbox_ratio = \"nineteen\"");
    assert_refused(
        &sb,
        "p3.toml",
        &text,
        line_of(&text, "gearbox_ratio"),
        &["gearbox_ratio", "invalid type"],
    );

    // Negative stiffness.
    let text = replace_line(
        &p,
        "stop_stiffness_nm_per_rad",
        "stop_stiffness_nm_per_rad = -2000.0",
    );
    assert_refused(
        &sb,
        "p4.toml",
        &text,
        line_of(&text, "stop_stiffness_nm_per_rad"),
        &["stop_stiffness_nm_per_rad", "must be greater than 0"],
    );

    // Zero rate.
    let text = replace_line(&p, "rate_hz", "rate_hz = 0");
    assert_refused(
        &sb,
        "p5.toml",
        &text,
        line_of(&text, "rate_hz"),
        &["rate_hz", "must be greater than 0"],
    );

    // ROM min above max.
    let text = replace_line(&p, "rom_min_deg", "rom_min_deg = 160.0");
    assert_refused(
        &sb,
        "p6.toml",
        &text,
        line_of(&text, "rom_min_deg"),
        &["rom_min_deg", "must be below rom_max_deg"],
    );

    // An efficiency above one from the identified plant.
    let text = replace_line(&p, "p_ol_numerator_per_s2", "p_ol_numerator_per_s2 = 400.0");
    assert_refused(
        &sb,
        "p7.toml",
        &text,
        line_of(&text, "p_ol_numerator_per_s2"),
        &["efficiency", "at most 1"],
    );

    // A behaviour rate that does not divide the loop rate.
    let text = replace_line(&p, "behaviour_rate_hz", "behaviour_rate_hz = 300");
    assert_refused(
        &sb,
        "p8.toml",
        &text,
        line_of(&text, "behaviour_rate_hz"),
        &["whole number"],
    );

    // An unknown device crate.
    let text = replace_line(&p, "kind = ", "kind = \"toaster\"");
    assert_refused(
        &sb,
        "p9.toml",
        &text,
        line_of(&text, "kind = "),
        &["toaster", "elbow-trainer"],
    );

    // A resume window the driver's five fresh commands cannot fit in, and
    // a negative one.
    for (n, value) in [(10, "0.004"), (11, "-1")] {
        let text = replace_line(
            &p,
            "watchdog_resume_s",
            &format!("watchdog_resume_s = {value}"),
        );
        assert_refused(
            &sb,
            &format!("p{n}.toml"),
            &text,
            line_of(&text, "watchdog_resume_s"),
            &["watchdog_resume_s"],
        );
    }
    let text = replace_line(&p, "watchdog_resume_s", "watchdog_resume_s = 0.004");
    let (_, err) = check(&sb, "p12.toml", &text);
    assert!(
        err.contains("at least twice command_timeout_s (0.01 s)"),
        "{err}"
    );
}

#[test]
fn bad_sessions_are_refused_with_file_line_and_key() {
    let sb = Sandbox::new("cfgs");
    let good = elbow_session("lockstep", "name = \"safe\"", EXAMINER);
    assert!(check(&sb, "ok.toml", &good).0);

    // Unknown key in [session].
    let text = good.replace("clock = \"lockstep\"", "clock = \"lockstep\"\nspeed = 2");
    assert_refused(
        &sb,
        "s1.toml",
        &text,
        line_of(&text, "speed"),
        &["speed", "clock"],
    );

    // A clock that does not exist.
    let text = good.replace("clock = \"lockstep\"", "clock = \"fast\"");
    assert_refused(
        &sb,
        "s2.toml",
        &text,
        line_of(&text, "clock"),
        &["fast", "lockstep"],
    );

    // An invalid trainer id.
    let text = good.replace("id = \"elbow-1\"", "id = \"Elbow One\"");
    assert_refused(
        &sb,
        "s3.toml",
        &text,
        line_of(&text, "id = "),
        &["Elbow One", "lowercase"],
    );

    // Two trainers with the same id.
    let trainer = &good[good.find("[[trainer]]").unwrap()..];
    let text = format!("{good}\n{trainer}");
    let second = text.match_indices("id = \"elbow-1\"").nth(1).unwrap().0;
    let line = text[..second].matches('\n').count() + 1;
    assert_refused(&sb, "s4.toml", &text, line, &["used twice"]);

    // A profile that does not exist.
    let text = good.replace(
        &elbow_profile().display().to_string(),
        "/nowhere/robot.toml",
    );
    assert_refused(
        &sb,
        "s5.toml",
        &text,
        line_of(&text, "profile"),
        &["/nowhere/robot.toml"],
    );

    // An operator the device does not know.
    let text = good.replace("kind = \"examiner\"", "kind = \"robot\"");
    assert_refused(
        &sb,
        "s6.toml",
        &text,
        line_of(&text, "kind = \"robot\""),
        &["robot", "examiner"],
    );

    // A physically impossible operator value.
    let text = good.replace("stretch_time_s = 1.0", "stretch_time_s = -1.0");
    assert_refused(
        &sb,
        "s7.toml",
        &text,
        line_of(&text, "stretch_time_s"),
        &["must be greater than 0"],
    );

    // An unknown operator key.
    let text = good.replace("hold_s = 0.5", "hold_s = 0.5\nhold_time = 1");
    assert_refused(
        &sb,
        "s8.toml",
        &text,
        line_of(&text, "hold_time"),
        &["hold_time", "hold_s"],
    );

    // A stretch that starts above where it ends.
    let text = good.replace("start_deg = 45.0", "start_deg = 160.0");
    assert_refused(
        &sb,
        "s9.toml",
        &text,
        line_of(&text, "start_deg"),
        &["start_deg", "below end_deg"],
    );

    // A behaviour without a name.
    let text = good.replace("name = \"safe\"", "nom = \"safe\"");
    assert_refused(
        &sb,
        "s10.toml",
        &text,
        line_of(&text, "[trainer.behaviour]"),
        &["name"],
    );

    // An unknown controller override.
    let text = format!("{good}\n[trainer.controller]\nturbo = true\n");
    assert_refused(
        &sb,
        "s11.toml",
        &text,
        line_of(&text, "turbo"),
        &["turbo", "feedforward"],
    );

    // Nothing started: no shared memory of this namespace.
    assert!(sb.shm_files().is_empty());
}
