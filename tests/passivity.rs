//! The passivity observer and controller at the human port, on the elbow
//! trainer in lockstep: a behaviour with a sign error (the fault plugin's
//! damper of negative damping, declared passive) pushes the limb along its
//! stretch. The observer's energy is checked against the recording by an
//! independent reader (scipy over the recorded velocity); enforced, what is
//! rendered gives the person no more than the profile's allowance.

mod common;

use common::{Sandbox, elbow_session, json, python, root};
use std::process::Command;

/// The damper's damping, N·m·s/rad: negative, it gives energy.
const B: f64 = -1.5;
/// The elbow trainer's allowance (its profile's `passivity_threshold_j`).
const THRESHOLD_J: f64 = 1.5;

/// A run of the sign error under `mode`, recorded: its summary and what
/// the independent reader makes of the recording.
fn run(sb: &Sandbox, mode: &str) -> (serde_json::Value, serde_json::Value) {
    let file = sb.dir.join(format!("{mode}.mcap"));
    let text = elbow_session(
        "lockstep",
        &format!("name = \"faulty\"\nmode = \"none\"\ntorque_nm = 0.0\ndamping_nms_per_rad = {B}"),
        "kind = \"examiner\"\nstart_deg = 45.0\nend_deg = 150.0\nstretch_time_s = 1.0\nhold_s = 0.5\nrest_s = 0.5\nrepetitions = 1\n",
    )
    .replacen(
        "clock = \"lockstep\"",
        &format!(
            "clock = \"lockstep\"\npassivity = \"{mode}\"\nrecord = \"{}\"\nrecord_overwrite = true",
            file.display()
        ),
        1,
    );
    let session = sb.write(&format!("{mode}.toml"), &text);
    let summary = json(&sb.run(&["run", session.to_str().unwrap(), "--json"]));
    let out = Command::new(python())
        .arg(root().join("scripts/oracles/passivity_energy.py"))
        .arg(&file)
        .output()
        .unwrap();
    (summary, json(&out))
}

#[test]
fn the_observer_measures_a_sign_error_and_the_controller_holds_it_at_the_allowance() {
    let sb = Sandbox::new("passive");
    // Observed: the energy it gave the person is -b ∫ω² dt, and nothing
    // was added.
    let (v, oracle) = run(&sb, "observe");
    let p = &v["trainers"][0]["controller"]["passivity"];
    assert_eq!(p["mode"], "observe", "{p}");
    let energy = p["energy_j"][0].as_f64().unwrap();
    let expected = -B * oracle["omega2_integral"].as_f64().unwrap();
    assert!(
        expected > 0.5,
        "the stretch gave too little to measure: {oracle}"
    );
    assert!(
        (energy - expected).abs() <= 0.01 * expected,
        "observer {energy} J, -b ∫ω² dt {expected} J"
    );
    assert_eq!(p["acted_cycles"], 0, "{p}");
    assert_eq!(oracle["max_added_damping"], 0.0, "{oracle}");
    // Enforced: what was rendered gave the person the allowance and no
    // more, the damping added is reported, within the profile's bound.
    let (v, oracle) = run(&sb, "enforce");
    let p = &v["trainers"][0]["controller"]["passivity"];
    assert_eq!(p["mode"], "enforce", "{p}");
    let rendered = oracle["rendered_energy_j"].as_f64().unwrap();
    assert!(
        rendered <= THRESHOLD_J * 1.01,
        "rendered {rendered} J over the {THRESHOLD_J} J allowance: {oracle}"
    );
    assert!(p["acted_cycles"].as_u64().unwrap() > 100, "{p}");
    let events = p["events"].as_array().unwrap();
    assert!(!events.is_empty(), "{p}");
    let damping = oracle["max_added_damping"].as_f64().unwrap();
    assert!(
        (-B * 0.99..=2.0).contains(&damping),
        "added damping {damping}: {p}"
    );
    let reported = events
        .iter()
        .map(|e| e["max_damping"].as_f64().unwrap())
        .fold(0.0, f64::max);
    assert!((reported - damping).abs() < 1e-9, "{reported} vs {damping}");
    // The behaviour itself went on pushing: its own energy is the
    // observed one's size, the controller took it out.
    assert!(p["energy_j"][0].as_f64().unwrap() > 0.5, "{p}");
    // The summary says it, and the run still did what it was asked.
    let text = sb.run(&["run", sb.dir.join("enforce.toml").to_str().unwrap()]);
    let said = String::from_utf8_lossy(&text.stdout).to_string();
    assert!(said.contains("passivity (enforce)"), "{said}");
    // Live: `tonus status --json` shows the energy the behaviour gives and
    // that damping is being added (a long lockstep run, stopped once seen).
    let live = sb.write(
        "live.toml",
        &std::fs::read_to_string(sb.dir.join("enforce.toml"))
            .unwrap()
            .replace("repetitions = 1", "repetitions = 1000")
            .replace("record_overwrite = true", "")
            .replace(
                &format!("record = \"{}\"", sb.dir.join("enforce.mcap").display()),
                "",
            ),
    );
    let run = sb.spawn_run(&live, 600, &[]);
    let t = common::status_when(&sb, "elbow-1", |t| {
        t["passivity"]["damping_cycles"].as_u64().unwrap_or(0) > 0
    });
    let energy = t["passivity"]["behaviour_energy_j"].as_f64().unwrap();
    assert!(energy > THRESHOLD_J, "{t}");
    common::interrupt(run);
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}
