//! Table VI through the real processes (`tonus bench ablation`), on three of
//! its 15 conditions: the easiest rigidity, the hardest one, and a
//! spasticity, against the paper's figures and the drive's own limit.

mod common;

use common::{Sandbox, json};

fn rmse(cond: &serde_json::Value, setting: &str) -> f64 {
    cond["settings"][setting]["rmse_nm"].as_f64().unwrap()
}

#[test]
fn each_part_lowers_the_error_down_to_the_papers_level() {
    let sb = Sandbox::new("ablation");
    let v = json(&sb.run(&[
        "bench",
        "ablation",
        "--json",
        "--conditions",
        "LR UPDRS 1,CR UPDRS 3,Biceps SP MAS 2",
    ]));
    let conditions = v["conditions"].as_array().unwrap();
    assert_eq!(conditions.len(), 3, "{v}");
    let settings = [
        "C_FB",
        "C_FB+C_FF",
        "C_FB+C_FF+C_DOB",
        "C_FB+C_FF+C_DOB(HG)",
    ];
    for c in &conditions[..2] {
        let label = c["condition"].as_str().unwrap();
        // Table VI's outcomes: each added part lowers the error, and the
        // final error is below 2.8 % of the peak desired torque.
        assert_eq!(c["rmse_falls_with_each_part"], true, "{label}: {c}");
        assert_eq!(c["final_below_2_8_pct"], true, "{label}: {c}");
        let ours: Vec<f64> = settings.iter().map(|s| rmse(c, s)).collect();
        assert!(ours.windows(2).all(|w| w[1] < w[0]), "{label}: {ours:?}");
        // Within 40 % of the paper's final RMSE (LR 1: 0.07, CR 3: 0.13 N·m).
        let paper = c["paper_rmse_nm"][3].as_f64().unwrap();
        assert!(
            (ours[3] / paper - 1.0).abs() < 0.4,
            "{label}: {} N·m, paper {paper}",
            ours[3]
        );
    }
    // Spasticity's catch is an ideal step: no controller on this drive can
    // follow it closer than the bang-bang floor. The final setting must come
    // within 15 % of that floor, and well under feedback alone.
    let sp = &conditions[2];
    let floor_pct = sp["drive_floor_pct"].as_f64().unwrap();
    let final_pct = sp["settings"]["C_FB+C_FF+C_DOB(HG)"]["error_pct"]
        .as_f64()
        .unwrap();
    assert!(floor_pct > 2.8, "{sp}");
    assert!(
        final_pct < 1.15 * floor_pct,
        "{final_pct} % vs floor {floor_pct} %"
    );
    assert!(
        rmse(sp, "C_FB+C_FF+C_DOB(HG)") < 0.9 * rmse(sp, "C_FB"),
        "{sp}"
    );
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

#[test]
fn an_unknown_condition_is_refused_with_the_list() {
    let sb = Sandbox::new("ablationbad");
    let out = sb.run(&["bench", "ablation", "--conditions", "LR UPDRS 9"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("unknown condition") && err.contains("LR UPDRS 1"),
        "{err}"
    );
}
