//! NESM-gamma through the real processes: the paper's characterization
//! (`tonus bench nesm`) against its published figures, and a 1-DOF behaviour
//! mapped onto the elbow joint of the four-joint robot with no change to it.

mod common;

use common::{Sandbox, json, root};

#[test]
fn the_bench_reproduces_the_papers_figures() {
    let sb = Sandbox::new("nesm");
    let plots = sb.dir.join("plots");
    let v = json(&sb.run(&[
        "bench",
        "nesm",
        "--json",
        "--plots",
        plots.to_str().unwrap(),
    ]));
    common::plotted(&plots);
    let num = |x: &serde_json::Value| x.as_f64().unwrap_or_else(|| panic!("not a number: {x}"));
    // The paper's figures (Sec. III-B, elbow unit), written here.
    // Step with the output locked: overshoot 10.3 %, rise time under 50 ms.
    let overshoot = num(&v["step"]["overshoot_pct"]);
    assert!(
        (5.0..=15.0).contains(&overshoot),
        "overshoot {overshoot} % (paper 10.3)"
    );
    let rise = num(&v["step"]["rise_time_s"]);
    assert!(rise > 0.0 && rise < 0.05, "rise time {rise} s");
    // Chirp: 13.4 % error and 71.5 deg lag at 10 Hz, within 20 %; no 3 dB
    // drop before 10 Hz.
    let err = num(&v["chirp"]["error_at_10hz_pct"]);
    let lag = num(&v["chirp"]["lag_at_10hz_deg"]);
    assert!(
        (err / 13.4 - 1.0).abs() <= 0.2,
        "{err} % at 10 Hz (paper 13.4)"
    );
    assert!(
        (lag / 71.5 - 1.0).abs() <= 0.2,
        "{lag} deg at 10 Hz (paper 71.5)"
    );
    let bw = &v["chirp"]["bandwidth_hz"];
    assert!(bw.is_null() || num(bw) >= 10.0, "a 3 dB drop at {bw} Hz");
    // Transparency: -43.1 dB at 2 Hz, within 3 dB, growing with frequency.
    let z = num(&v["transparency"]["impedance_db_at_2hz"]);
    assert!((z + 43.1).abs() <= 3.0, "{z} dB at 2 Hz (paper -43.1)");
    let p: Vec<f64> = v["transparency"]["parasitic_nm"]
        .as_array()
        .unwrap()
        .iter()
        .map(num)
        .collect();
    assert!(p.windows(2).all(|w| w[1] > w[0]), "{p:?}");
    // The multi-joint tasks: under 0.5 N·m of residual torque on every joint
    // at 22 beats per minute, more at each faster beat.
    for task in ["circle", "pour"] {
        let worst = |bpm: &str| -> f64 {
            v["residual_nm"][task][bpm]
                .as_array()
                .unwrap()
                .iter()
                .map(num)
                .fold(0.0, f64::max)
        };
        let (slow, mid, fast) = (worst("22"), worst("32"), worst("42"));
        assert!(slow < 0.5, "{task}: {slow} N·m at 22 bpm");
        assert!(slow < mid && mid < fast, "{task}: {slow} {mid} {fast}");
    }
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

#[test]
fn spasticity_runs_on_the_elbow_joint_unchanged() {
    let sb = Sandbox::new("nesmsp");
    let session = sb.write(
        "s.toml",
        &format!(
            "[session]\nname = \"nesm-spasticity\"\nclock = \"lockstep\"\n\n[[trainer]]\nid = \"nesm\"\nprofile = \"{}\"\n\n\
             [trainer.behaviour]\nname = \"spasticity\"\nmas = \"2\"\njoints = [\"eF/E\"]\n\n\
             [trainer.operator]\nkind = \"metronome\"\nfrequencies_hz = [1.0]\ncycles_per_frequency = 3\n",
            root().join("profiles/nesm-gamma.toml").display()
        ),
    );
    let rec = sb.dir.join("sp.mcap");
    let v = json(&sb.run(&[
        "run",
        session.to_str().unwrap(),
        "--json",
        "--record",
        rec.to_str().unwrap(),
    ]));
    let t = &v["trainers"][0];
    assert_eq!(t["driver"]["cycles"], 3000, "{t}");
    assert_eq!(t["controller"]["fallback_cycles"], 0, "{t}");
    let peaks: Vec<f64> = t["controller"]["peak_behaviour_nm"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    // The behaviour acts on the elbow only.
    assert_eq!(peaks.len(), 4, "{peaks:?}");
    assert!(peaks[3] > 0.01, "{peaks:?}");
    assert!(peaks[..3].iter().all(|p| *p == 0.0), "{peaks:?}");
    // All four joints are recorded; `tonus plot` draws the one asked for.
    let png = sb.dir.join("sp.png");
    let out = sb.run(&[
        "plot",
        rec.to_str().unwrap(),
        "--joint",
        "eF/E",
        "-o",
        png.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("3000 states"));
    let out = sb.run(&["plot", rec.to_str().unwrap(), "--joint", "wrist"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("its joints are sA/A, sF/E, sI/E, eF/E"),
        "{err}"
    );
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}
