//! Lead-pipe rigidity, eq. (1) of the task-trainer paper, and the UPDRS
//! levels of its Table II: the law and presets the `lead-pipe` plugin
//! renders, and the `cogwheel` plugin gates (eq. 2).
//!
//! τ = −τ_avg tanh(θ' / ω_thresh), with τ_avg the flexion or the extension
//! level depending on the direction of motion (higher in extension, to offset
//! gravity). The sign is the paper's: the torque the rigid muscle applies to
//! the limb. Units as read: τ_avg in N·m, ω_thresh in deg/s (Table II),
//! velocities in rad/s.

use tonus_plugin::{Choice, ChoiceOption, Param, Setting};

/// The resisting torque, N·m, for velocity `w` rad/s (eq. 1): the flexion
/// level when the joint flexes (w < 0), the extension level otherwise.
pub fn lead_pipe_torque(flexion_nm: f64, extension_nm: f64, threshold_rad_s: f64, w: f64) -> f64 {
    let level = if w >= 0.0 { extension_nm } else { flexion_nm };
    -level * (w / threshold_rad_s).tanh()
}

/// Table II's levels per UPDRS score: (score, τ_avg flexion N·m, τ_avg
/// extension N·m).
pub const UPDRS_LEVELS: [(&str, f64, f64); 3] = [("1", 1.2, 2.0), ("2", 2.0, 2.5), ("3", 2.6, 3.2)];

/// The UPDRS presets, as a plugin declares them: each sets the two levels.
pub const UPDRS: &[ChoiceOption] = &[
    ChoiceOption::new(
        c"1",
        &[
            Setting::new(c"tau_avg_flexion_nm", UPDRS_LEVELS[0].1),
            Setting::new(c"tau_avg_extension_nm", UPDRS_LEVELS[0].2),
        ],
    ),
    ChoiceOption::new(
        c"2",
        &[
            Setting::new(c"tau_avg_flexion_nm", UPDRS_LEVELS[1].1),
            Setting::new(c"tau_avg_extension_nm", UPDRS_LEVELS[1].2),
        ],
    ),
    ChoiceOption::new(
        c"3",
        &[
            Setting::new(c"tau_avg_flexion_nm", UPDRS_LEVELS[2].1),
            Setting::new(c"tau_avg_extension_nm", UPDRS_LEVELS[2].2),
        ],
    ),
];

/// The UPDRS choice (Table II), defaulting to score 1.
pub const UPDRS_CHOICE: Choice =
    Choice::new(c"updrs", c"UPDRS rigidity score 1-3 (Table II)", UPDRS, 0);

/// The three parameters of eq. (1): the two levels and ω_thresh.
pub const RIGIDITY_PARAMS: [Param; 3] = [
    Param::new(
        c"tau_avg_flexion_nm",
        c"N·m",
        0.0,
        20.0,
        1.2,
        c"Resistance in flexion (Table II)",
    ),
    Param::new(
        c"tau_avg_extension_nm",
        c"N·m",
        0.0,
        20.0,
        2.0,
        c"Resistance in extension (Table II)",
    ),
    Param::new(
        c"w_thresh_deg_s",
        c"deg/s",
        1.0,
        1000.0,
        66.0,
        c"Speed at which the resistance is reached (eq. 1)",
    ),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_law_reaches_each_level_and_resists_motion() {
        let th = 66f64.to_radians();
        for (_, f, e) in UPDRS_LEVELS {
            // Far above ω_thresh the resistance is τ_avg: tanh(10) = 1 - 4e-9.
            assert!((lead_pipe_torque(f, e, th, 10.0 * th) + e).abs() < 1e-6);
            assert!((lead_pipe_torque(f, e, th, -10.0 * th) - f).abs() < 1e-6);
            // At ω_thresh it is tanh(1) of the level.
            assert!((lead_pipe_torque(f, e, th, th) + e * 1f64.tanh()).abs() < 1e-12);
            assert_eq!(lead_pipe_torque(f, e, th, 0.0), 0.0);
        }
    }
}
