//! NESM-gamma through the real processes: the paper's characterization
//! (`tonus bench nesm`) against its published figures, and a 1-DOF behaviour
//! mapped onto the elbow joint of the four-joint robot with no change to it.

mod common;

use common::{Sandbox, json, root};

#[test]
fn the_bench_reproduces_the_papers_figures() {
    let sb = Sandbox::new("nesm");
    let v = json(&sb.run(&["bench", "nesm", "--json"]));
    let o = &v["outcomes"];
    for k in [
        "overshoot_5_to_15_pct",
        "rise_time_below_0_05_s",
        "no_3db_drop_below_10_hz",
        "residual_below_0_5_nm_at_22_bpm",
        "residual_grows_with_speed",
    ] {
        assert_eq!(o[k], true, "{k}: {v}");
    }
    // Beside the paper's numbers: 13.4 % error and 71.5 deg lag at 10 Hz.
    let err = v["chirp"]["error_at_10hz_pct"].as_f64().unwrap();
    let lag = v["chirp"]["lag_at_10hz_deg"].as_f64().unwrap();
    assert!((8.0..20.0).contains(&err), "{err}");
    assert!((55.0..85.0).contains(&lag), "{lag}");
    // Transparency: the parasitic torque grows with the frequency.
    let p: Vec<f64> = v["transparency"]["parasitic_nm"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert!(p.windows(2).all(|w| w[1] > w[0]), "{p:?}");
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
