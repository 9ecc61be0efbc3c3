//! Table VI through the real processes (`tonus bench ablation`), all 15
//! conditions, recomputed from the bench's figures against the paper's: the
//! error falls with each part and ends below the family's own bound (2.5 %
//! of the peak desired torque for lead-pipe, 2.8 % for cogwheel), within
//! 40 % of Table VI's final RMSE; spasticity's ideal-step catch ends at the
//! drive's floor (within 15 % either way: the floor is an estimate), below
//! feedback alone once the feedforward comes in.

mod common;

use common::{Sandbox, json};

const SETTINGS: [&str; 4] = [
    "C_FB",
    "C_FB+C_FF",
    "C_FB+C_FF+C_DOB",
    "C_FB+C_FF+C_DOB(HG)",
];

fn rmse(cond: &serde_json::Value, setting: &str) -> f64 {
    cond["settings"][setting]["rmse_nm"].as_f64().unwrap()
}

#[test]
fn each_part_lowers_the_error_down_to_the_papers_level() {
    let sb = Sandbox::new("ablation");
    let v = json(&sb.run(&["bench", "ablation", "--json"]));
    let conditions = v["conditions"].as_array().unwrap();
    assert_eq!(conditions.len(), 15, "{v}");
    // The paper's bounds (Sec. IV), written here, not read from the bench.
    let bound = |label: &str| {
        if label.starts_with("LR") {
            Some(2.5)
        } else if label.starts_with("CR") {
            Some(2.8)
        } else {
            None
        }
    };
    let mut checked = (0, 0);
    for c in conditions {
        let label = c["condition"].as_str().unwrap();
        let ours: Vec<f64> = SETTINGS.iter().map(|s| rmse(c, s)).collect();
        let final_pct = c["settings"][SETTINGS[3]]["error_pct"].as_f64().unwrap();
        if label.contains("SP") {
            // At the drive's floor, from above or below.
            let floor = c["drive_floor_pct"].as_f64().unwrap();
            assert!(floor > 2.3, "{label}: {c}");
            assert!(
                (final_pct / floor - 1.0).abs() <= 0.15,
                "{label}: {final_pct} % vs floor {floor} %"
            );
            assert!(
                ours[1] < ours[0],
                "{label}: the feedforward did not help: {ours:?}"
            );
            checked.1 += 1;
            continue;
        }
        assert!(
            ours.windows(2).all(|w| w[1] < w[0]),
            "{label}: not falling with each part: {ours:?}"
        );
        if let Some(b) = bound(label) {
            assert!(
                final_pct < b,
                "{label}: {final_pct} % of the peak, bound {b} %"
            );
            let paper = c["paper_rmse_nm"][3].as_f64().unwrap();
            assert!(
                (ours[3] / paper - 1.0).abs() < 0.4,
                "{label}: {} N·m, paper {paper}",
                ours[3]
            );
        }
        checked.0 += 1;
    }
    assert_eq!(checked, (7, 8), "healthy, 3 LR, 3 CR; 8 SP");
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
