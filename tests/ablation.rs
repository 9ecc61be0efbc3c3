//! Table VI through the real processes (`tonus bench ablation`), all 15
//! conditions. The final setting's error is recomputed here from the
//! controller's own per-cycle traces (`--traces`), by the paper's rule (the
//! samples in motion through the ROM; spasticity in its stretching
//! direction), and held against Table VI as written here: it ends below the
//! family's bound (2.5 % of the peak desired torque for lead-pipe, 2.8 % for
//! cogwheel) and within 40 % of the paper's final RMSE; spasticity's catch
//! ends at the drive's floor (within 15 % either way: the floor is an
//! estimate). The bench's own figures must agree with the recomputation, and
//! the error fall with each part of the controller.

mod common;

use common::{Sandbox, json};
use std::path::Path;

const SETTINGS: [&str; 4] = [
    "C_FB",
    "C_FB+C_FF",
    "C_FB+C_FF+C_DOB",
    "C_FB+C_FF+C_DOB(HG)",
];

/// Table VI, the final setting (C_FB+C_FF+C_DOB with the high gain), N·m.
fn table_vi_final_nm(label: &str) -> Option<f64> {
    Some(match label {
        "LR UPDRS 1" => 0.07,
        "LR UPDRS 2" => 0.07,
        "LR UPDRS 3" => 0.09,
        "CR UPDRS 1" => 0.09,
        "CR UPDRS 2" => 0.11,
        "CR UPDRS 3" => 0.13,
        _ => return None,
    })
}

fn rmse(cond: &serde_json::Value, setting: &str) -> f64 {
    cond["settings"][setting]["rmse_nm"].as_f64().unwrap()
}

/// One trace's RMSE of desired minus estimated torque and its peak desired
/// torque, over the cycles in motion inside the ROM (2 % from either end,
/// faster than 1 % of the speed limit, the profile's figures), in direction
/// `sign` (+1 extending, -1 flexing) or both (0).
fn trace_rmse(path: &Path, sign: f64) -> (f64, f64) {
    let profile: toml::Table = std::fs::read_to_string(common::elbow_profile())
        .unwrap()
        .parse()
        .unwrap();
    let joint = profile["joint"].as_table().unwrap();
    let deg = |k: &str| joint[k].as_float().unwrap().to_radians();
    let (lo, hi, vmax) = (
        deg("rom_min_deg"),
        deg("rom_max_deg"),
        deg("velocity_limit_deg_s"),
    );
    let margin = 0.02 * (hi - lo);
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| h.starts_with(name)).unwrap();
    let (p, v, d, e) = (
        col("position"),
        col("velocity"),
        col("desired"),
        col("estimated"),
    );
    let (mut sq, mut n, mut peak) = (0.0, 0u64, 0.0f64);
    for line in lines {
        let x: Vec<f64> = line.split(',').map(|f| f.parse().unwrap()).collect();
        let moving = x[p] > lo + margin && x[p] < hi - margin && x[v].abs() > 0.01 * vmax;
        let direction = sign == 0.0 || (sign > 0.0) == (x[v] >= 0.0);
        if moving && direction {
            sq += (x[d] - x[e]).powi(2);
            n += 1;
            peak = peak.max(x[d].abs());
        }
    }
    assert!(n > 100, "{}: {n} cycles in motion", path.display());
    ((sq / n as f64).sqrt(), peak)
}

#[test]
fn each_part_lowers_the_error_down_to_the_papers_level() {
    let sb = Sandbox::new("ablation");
    let (traces, plots) = (sb.dir.join("traces"), sb.dir.join("plots"));
    let v = json(&sb.run(&[
        "bench",
        "ablation",
        "--json",
        "--traces",
        traces.to_str().unwrap(),
        "--plots",
        plots.to_str().unwrap(),
    ]));
    common::plotted(&plots);
    let conditions = v["conditions"].as_array().unwrap();
    assert_eq!(conditions.len(), 15, "{v}");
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
        // Every condition is a passive resistance that stays passive: the
        // passivity controller (enforced, as in every session) never acted,
        // so it changed none of the figures.
        assert_eq!(c["passivity_acted_cycles"], 0, "{label}: {c}");
        assert!(
            c["passivity_max_energy_j"].as_f64().unwrap() < 1.5,
            "{label}: {c}"
        );
        let ours: Vec<f64> = SETTINGS.iter().map(|s| rmse(c, s)).collect();
        // The final setting, from its traces (every trial of it).
        let sign = if label.starts_with("Biceps") {
            1.0
        } else if label.starts_with("Triceps") {
            -1.0
        } else {
            0.0
        };
        let stem = label.replace(' ', "_").replace('+', "plus");
        let mut trials: Vec<(f64, f64)> = std::fs::read_dir(&traces)
            .unwrap()
            .flatten()
            .filter(|e| {
                let name = e.file_name().to_string_lossy().to_string();
                name.rsplit_once('-').is_some_and(|(s, _)| s == stem)
            })
            .map(|e| trace_rmse(&e.path(), sign))
            .collect();
        trials.sort_by(|a, b| a.0.total_cmp(&b.0));
        assert_eq!(trials.len(), 3, "{label}: {} traces", trials.len());
        let n = trials.len() as f64;
        let final_nm = trials.iter().map(|t| t.0).sum::<f64>() / n;
        let final_pct = 100.0 * final_nm / (trials.iter().map(|t| t.1).sum::<f64>() / n);
        // The bench's figures are these (the traces round to 1 µN·m).
        let said_pct = c["settings"][SETTINGS[3]]["error_pct"].as_f64().unwrap();
        assert!(
            (ours[3] / final_nm - 1.0).abs() < 1e-3,
            "{label}: {} vs {final_nm}",
            ours[3]
        );
        assert!(
            (said_pct / final_pct - 1.0).abs() < 1e-3,
            "{label}: {said_pct} vs {final_pct}"
        );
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
            // The level, not the digits: the paper's examiner and drive
            // noise are its hardware's, ours are modelled from its ranges.
            let paper = table_vi_final_nm(label).unwrap();
            assert!(
                (final_nm / paper - 1.0).abs() < 0.4,
                "{label}: {final_nm} N·m, Table VI {paper}"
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
