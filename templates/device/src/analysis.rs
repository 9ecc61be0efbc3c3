//! The figures of a torque step: the clamped loop's analytic response and
//! what a trace shows, shared by `tonus bench __name__` and the tests
//! (replace them with your paper's).

use crate::profile::__Type__Profile;

/// What a step response shows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepFigures {
    /// Peak above the final value, % of the step.
    pub overshoot_pct: f64,
    /// From the step to the peak, s.
    pub peak_time_s: f64,
    /// The final value's error, % of the step.
    pub final_error_pct: f64,
}

/// The analytic figures of the loop `profile` describes (underdamped).
pub fn analytic(profile: &__Type__Profile) -> StepFigures {
    let (wn, zeta) = (profile.natural_rad_s(), profile.damping_ratio());
    let root = (1.0 - zeta * zeta).max(0.0).sqrt();
    StepFigures {
        overshoot_pct: 100.0 * (-std::f64::consts::PI * zeta / root).exp(),
        peak_time_s: std::f64::consts::PI / (wn * root),
        final_error_pct: 0.0,
    }
}

/// The figures of `torque` (samples every `dt_s`, the step of `step` at
/// sample `at`), its final value the mean of the last tenth.
pub fn measured(torque: &[f64], dt_s: f64, at: usize, step: f64) -> Result<StepFigures, String> {
    if step == 0.0 {
        return Err("a step of 0 shows nothing".into());
    }
    if at + 10 >= torque.len() {
        return Err("the run ended before the step settled".into());
    }
    let after = &torque[at..];
    let tail = &after[after.len() - after.len() / 10..];
    let final_value = tail.iter().sum::<f64>() / tail.len() as f64;
    let (peak_index, peak) = after
        .iter()
        .copied()
        .enumerate()
        .fold((0, f64::MIN), |m, (i, v)| {
            if v * step.signum() > m.1 * step.signum() {
                (i, v)
            } else {
                m
            }
        });
    Ok(StepFigures {
        overshoot_pct: 100.0 * (peak - final_value) / step,
        peak_time_s: peak_index as f64 * dt_s,
        final_error_pct: 100.0 * (final_value - step) / step,
    })
}
