//! `lead-pipe`: lead-pipe rigidity, eq. (1) of the task-trainer paper.
//!
//! τ = −τ_avg tanh(θ' / ω_thresh), with τ_avg the flexion or the extension level
//! of Table II depending on the direction of motion (higher in extension, to
//! offset gravity). The sign is the paper's: eq. (1) as printed is the torque
//! the rigid muscle applies to the limb, which is what tonus behaviours return.
//! A uniformly elevated resistance once the arm moves faster than a few deg/s,
//! independent of speed beyond ω_thresh = 66 deg/s.
//!
//! Units as read: τ_avg in N·m, ω_thresh in deg/s (Table II), velocities in rad/s.
//! The law, the UPDRS presets and the parameters are `tonus-models`'
//! (`rigidity`), shared with `cogwheel`.

#![warn(missing_docs)]

use tonus_plugin::{Activity, Behaviour, Descriptor, Input, Output, ParamValues, export_behaviour};

/// Lead-pipe rigidity on every joint it is given.
pub struct LeadPipe {
    flexion_nm: f64,
    extension_nm: f64,
    threshold_rad_s: f64,
}

pub use tonus_models::rigidity::lead_pipe_torque;
use tonus_models::rigidity::{RIGIDITY_PARAMS, UPDRS_CHOICE};

impl LeadPipe {
    /// Reads the three rigidity parameters.
    pub fn from_params(p: &ParamValues) -> Result<Self, String> {
        Ok(Self {
            flexion_nm: p.get("tau_avg_flexion_nm")?,
            extension_nm: p.get("tau_avg_extension_nm")?,
            threshold_rad_s: p.get("w_thresh_deg_s")?.to_radians(),
        })
    }

    /// The torque for velocity `w`.
    pub fn torque(&self, w: f64) -> f64 {
        lead_pipe_torque(self.flexion_nm, self.extension_nm, self.threshold_rad_s, w)
    }
}

impl Behaviour for LeadPipe {
    const DESCRIPTOR: Descriptor = Descriptor {
        name: c"lead-pipe",
        version: c"1.0.0",
        description: c"Lead-pipe rigidity, UPDRS 1-3 (eq. 1, Table II)",
        params: &RIGIDITY_PARAMS,
        choices: &[UPDRS_CHOICE],
        activity: Activity::Passive,
    };

    fn create(p: &ParamValues) -> Result<Self, String> {
        Self::from_params(p)
    }

    fn step(&mut self, input: &Input, output: &mut Output) {
        for i in 0..input.joint_count() {
            output.torque[i] = self.torque(input.joint[i].velocity);
        }
    }

    fn reset(&mut self) {}
}

export_behaviour!(LeadPipe);

#[cfg(test)]
mod tests {
    use super::*;

    fn updrs(level: usize) -> LeadPipe {
        let score = ["1", "2", "3"][level];
        tonus_plugin::instantiate::<LeadPipe>(&[("updrs", tonus_plugin::Value::Text(score.into()))])
            .unwrap()
    }

    #[test]
    fn reaches_the_table_ii_levels_and_resists_motion() {
        for (level, (f, e)) in [(0, (1.2, 2.0)), (1, (2.0, 2.5)), (2, (2.6, 3.2))] {
            let lp = updrs(level);
            // Far above ω_thresh the resistance is τ_avg: tanh(10) = 1 - 4e-9.
            let fast = 10.0 * 66f64.to_radians();
            assert!((lp.torque(fast) + e).abs() < 1e-6, "extension level");
            assert!((lp.torque(-fast) - f).abs() < 1e-6, "flexion level");
            // At ω_thresh it is tanh(1) of the level.
            let w = 66f64.to_radians();
            assert!((lp.torque(w) + e * 1f64.tanh()).abs() < 1e-12);
            assert_eq!(lp.torque(0.0), 0.0);
        }
    }

    #[test]
    fn is_continuous_and_monotone_through_zero_speed() {
        let lp = updrs(2);
        // Continuous: tanh's steepest slope is τ_avg / ω_thresh, at most
        // 3.2 N·m / (66 deg/s = 1.15192 rad/s) = 2.778 N·m per rad/s (UPDRS 3,
        // extension), so 0.01 rad/s apart the torque moves at most 0.0278
        // N·m; a sign switch at zero speed would jump by 5.8 N·m.
        let mut prev = lp.torque(-5.0);
        assert_eq!(lp.torque(0.0), 0.0);
        for k in -500..=500 {
            let t = lp.torque(k as f64 * 0.01);
            assert!(t <= prev + 1e-12, "resistance decreases with velocity");
            assert!(
                (t - prev).abs() <= 0.0278,
                "a step of {} N·m at {k}",
                t - prev
            );
            prev = t;
        }
    }
}
