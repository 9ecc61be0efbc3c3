//! The elbow-assistance protocol through the real processes, with shorter
//! trials: five participants swing through trials without assistance and
//! with each model-error condition, the behaviour swapped at each trial
//! without stopping the loop; the oscillator follows the movement, and the
//! movement frequency moves as the paper found (Table I, eq. 14).

mod common;

use common::{Sandbox, json};

/// The protocol test's trial length, s (60 in the paper).
const TRIAL_S: u64 = 12;

#[test]
fn the_protocol_confirms_the_papers_predictions() {
    // The whole protocol (five participants, the seven conditions, each
    // between trials without assistance), with 12 s trials instead of 60
    // (45 of 45 directions at 12, 15 and 60 s; 12 s pays for the replay tests).
    let sb = Sandbox::new("assist");
    let plots = sb.dir.join("plots");
    let out = sb.run(&[
        "bench",
        "assistance",
        "--participants",
        "5",
        "--trial-s",
        &TRIAL_S.to_string(),
        "--json",
        "--plots",
        plots.to_str().unwrap(),
    ]);
    common::plotted(&plots);
    let v = json(&out);
    let participants = v["participants"].as_array().unwrap();
    assert_eq!(participants.len(), 5, "{v}");
    for p in participants {
        let trials = p["trials"].as_array().unwrap();
        assert_eq!(
            trials.len(),
            15,
            "off, then each condition and off again: {p}"
        );
        // Every trial was swapped in at its boundary, asked ahead: it took
        // over at the 8th behaviour step (one every 15 cycles) from the
        // boundary on (5 shadow steps, then 3 fade steps: the default 50 ms
        // cross-fade at 15 ms a step), 7 × 15 = 105 cycles after the first
        // step at or after the boundary, whatever the machine's load.
        for (j, t) in trials.iter().enumerate().skip(1) {
            let first_step = (1_000 * TRIAL_S * j as u64).div_ceil(15) * 15;
            let start = t["start_s"].as_f64().unwrap();
            assert!(
                (start - (first_step + 105) as f64 * 1e-3).abs() < 1e-9,
                "trial {j} began at {start} s: {p}"
            );
        }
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
    }
    // The oscillator follows the movement's frequency within 5 %.
    let osc = v["worst_oscillator_error_pct"].as_f64().unwrap();
    assert!(osc < 5.0, "{osc} %");
    // Table I: the predicted direction in at least 39 of the 45 tests.
    let (agree, tests) = (
        v["agreements"].as_u64().unwrap(),
        v["tests"].as_u64().unwrap(),
    );
    assert_eq!(tests, 45, "{v}");
    assert!(agree >= 39, "{agree} of {tests}");
    // Eq. (14): S_l < 0 < S_b, S_I > 0, |S_l| and |S_I| above |S_b|, all
    // below 0.3 in magnitude.
    let s = &v["sensitivity"];
    let (sl, si, sb_) = (
        s["s_l"].as_f64().unwrap(),
        s["s_i"].as_f64().unwrap(),
        s["s_b"].as_f64().unwrap(),
    );
    assert!(sl < 0.0 && si > 0.0 && sb_ > 0.0, "{s}");
    assert!(sl.abs() > sb_.abs() && si.abs() > sb_.abs(), "{s}");
    assert!([sl, si, sb_].iter().all(|x| x.abs() < 0.3), "{s}");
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
    let swing = j["position_max"].as_f64().unwrap().to_degrees();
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
