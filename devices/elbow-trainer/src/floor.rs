//! The least tracking error the trainer's drive allows for a torque step.
//!
//! The spring torque changes only as fast as the motor moves against the
//! forearm: τ_s'' = k_s (θ_F'' − θ_m''), and the motor accelerates by at most
//! η N τ_m,max / I_m. Eq. (13) fixes the product: k_s η / I_m is its numerator
//! (312.5 s⁻²), so the spring torque's acceleration is bounded by
//! R = numerator × peak geared torque (7800 N·m/s² for 25 N·m), whatever the
//! motor inertia is. A step of A is then built at best bang-bang in
//! T = 2 sqrt(A / R), and the error it leaves behind integrates to
//! ∫e² = (23/60) A² T. Spasticity's catch (eqs. 4-5) is such a step, and its
//! release another.

/// R for `profile`: eq. (13)'s numerator times the drive's peak geared torque, N·m/s².
pub fn acceleration_max(profile: &crate::profile::ElbowProfile) -> f64 {
    profile.plant.p_ol_numerator_per_s2.get() * profile.plant_params().effort_max
}

/// ∫e² dt (N²·m²·s) the time-optimal response to a step of `amplitude_nm`
/// leaves when the spring torque's acceleration is at most
/// `acceleration_max_nm_s2`.
pub fn step_cost(amplitude_nm: f64, acceleration_max_nm_s2: f64) -> f64 {
    let a = amplitude_nm.abs();
    let duration = 2.0 * (a / acceleration_max_nm_s2).sqrt();
    23.0 / 60.0 * a * a * duration
}

/// A change from one sample to the next larger than this is a step: an ideal
/// step changes within one period, a smooth torque at 1 kHz by a few mN·m.
pub const STEP_THRESHOLD_NM: f64 = 0.3;

/// The steps among a torque's sample-to-sample `changes_nm`.
pub fn steps(changes_nm: impl IntoIterator<Item = f64>) -> Vec<f64> {
    changes_nm
        .into_iter()
        .filter(|d| d.abs() > STEP_THRESHOLD_NM)
        .collect()
}

/// The least RMSE over a window of `window_s` that contains `steps`.
pub fn floor_rmse(steps: &[f64], acceleration_max_nm_s2: f64, window_s: f64) -> f64 {
    if window_s <= 0.0 {
        return 0.0;
    }
    let cost: f64 = steps
        .iter()
        .map(|a| step_cost(*a, acceleration_max_nm_s2))
        .sum();
    (cost / window_s).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use tonus_control::Shaper;

    /// The closed form against the time-optimal follower (tested on its own
    /// for the bang-bang timing), integrated numerically.
    #[test]
    fn step_cost_is_the_bang_bang_integral() {
        let (dt, r) = (1e-5, 7812.5);
        for a in [1.0, 6.6, 13.7] {
            let mut s = Shaper::new(r, 1e9, 2000.0, dt);
            s.step(0.0);
            let mut integral = 0.0;
            for _ in 0..40_000 {
                let (y, _, _) = s.step(a);
                integral += (a - y) * (a - y) * dt;
            }
            let expected = step_cost(a, r);
            assert!(
                (integral / expected - 1.0).abs() < 0.03,
                "A = {a}: {integral} vs {expected}"
            );
        }
    }

    #[test]
    fn finds_the_steps_of_a_catch() {
        let mut torque: Vec<f64> = (0..100).map(|k| 0.001 * k as f64).collect();
        torque.extend((0..50).map(|_| 6.6));
        torque.extend((0..50).map(|_| 0.5));
        let found = steps(torque.windows(2).map(|w| w[1] - w[0]));
        assert_eq!(found.len(), 2);
        assert!((found[0] - (6.6 - 0.099)).abs() < 1e-9 && (found[1] + 6.1).abs() < 1e-9);
        assert_eq!(floor_rmse(&[], 7812.5, 1.0), 0.0);
    }
}
