//! The elbow-assistance protocol through the real processes, shortened: a
//! participant swings through trials without assistance and with the
//! length-error conditions, the behaviour swapped at each trial without
//! stopping the loop; the oscillator follows the movement, and the movement
//! frequency moves as the model of Sec. II-C predicts.

mod common;

use common::{Sandbox, json};

#[test]
fn length_errors_shift_the_frequency_as_the_model_predicts() {
    let sb = Sandbox::new("assist");
    let out = sb.run(&[
        "bench",
        "assistance",
        "--participants",
        "1",
        "--trial-s",
        "20",
        "--conditions",
        "l-,l+",
        "--json",
    ]);
    let v = json(&out);
    let p = &v["participants"][0];
    let trials = p["trials"].as_array().unwrap();
    assert_eq!(
        trials.len(),
        5,
        "off, then each condition and off again: {p}"
    );
    // Every trial was swapped in at its boundary, one after another.
    for w in trials.windows(2) {
        let (a, b) = (
            w[0]["end_s"].as_f64().unwrap(),
            w[1]["start_s"].as_f64().unwrap(),
        );
        assert!(
            (a - b).abs() < 1e-9 && b > w[0]["start_s"].as_f64().unwrap(),
            "{p}"
        );
    }
    assert!(
        v["worst_oscillator_error_pct"].as_f64().unwrap() < 5.0,
        "{v}"
    );
    let freq = |c: &str| {
        trials.iter().find(|t| t["condition"] == c).map(|t| {
            (
                t["median_frequency_rad_s"].as_f64().unwrap(),
                t["predicted_resonance_rad_s"].as_f64().unwrap(),
            )
        })
    };
    let (minus, minus_model) = freq("l-").unwrap();
    let (plus, plus_model) = freq("l+").unwrap();
    // Overestimating the length lowers the frequency (Sec. II-C), by about
    // what eqs. 10-12 give.
    assert!(minus > plus, "{p}");
    let (ratio, model) = (minus / plus, minus_model / plus_model);
    assert!(
        (ratio / model - 1.0).abs() < 0.05,
        "ω(l-)/ω(l+) {ratio:.3} against the model's {model:.3}"
    );
    assert_eq!(v["agreements"], 1, "{v}");
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

#[test]
fn the_example_session_assists_a_swinging_participant() {
    let sb = Sandbox::new("assistrun");
    let session = common::root().join("profiles/sessions/elbow-assistance.toml");
    let out = sb.run(&[
        "run",
        session.to_str().unwrap(),
        "--lockstep",
        "--duration",
        "20",
        "--json",
    ]);
    let v = json(&out);
    let t = &v["trainers"][0];
    assert_eq!(t["driver"]["cycles"], 20000, "{t}");
    assert_eq!(t["driver"]["overspeed_trips"], 0, "{t}");
    assert_eq!(t["controller"]["fallback_cycles"], 0, "{t}");
    // The participant keeps the 25 deg swing the session asks for.
    let j = &t["driver"]["joints"][0];
    let swing = j["position_max_rad"].as_f64().unwrap().to_degrees();
    assert!((24.0..32.0).contains(&swing), "{swing} deg");
    // Torque by deflection tracks the assistance within a few percent of its peak.
    let (rmse, peak) = (
        t["controller"]["rmse_all_nm"][0].as_f64().unwrap(),
        t["controller"]["peak_desired_nm"][0].as_f64().unwrap(),
    );
    assert!(
        peak > 0.05 && rmse < 0.1 * peak,
        "rmse {rmse} N·m, peak {peak} N·m"
    );
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}
