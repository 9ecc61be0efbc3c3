//! Whether a run did what it was asked: the problems that make `tonus run`
//! exit non-zero although every role ended in order.

use tonus_device::JointLimits;
use tonus_roles::DriverReport;

/// A trainer whose output was off (a fault, not an e-stop) for more than
/// this share of its cycles did not give its trainee the session.
pub const MOSTLY_OFF: f64 = 0.5;

/// A joint further outside its range of motion than this share of the
/// range went where the session does not let it: the bumper reaches the full
/// effort limit at 5 % of the range, so this is beyond what it holds.
pub const OUTSIDE_RANGE: f64 = 0.10;

/// What went wrong with trainer `id`'s device, by its driver's report and
/// the profile's limits (its units: rad or m).
pub fn driver_problems(id: &str, d: &DriverReport, limits: &[JointLimits]) -> Vec<String> {
    let mut problems = Vec::new();
    let off = d.fault_cycles.saturating_sub(d.estop_cycles);
    if mostly_off(off, d.cycles) {
        problems.push(format!(
            "{id}: the output was off (a fault, not an e-stop) in {off} of its {} cycles \
             ({} watchdog trips, {} over-speed trips)",
            d.cycles, d.watchdog_trips, d.overspeed_trips
        ));
    }
    for (j, l) in d.joints.iter().zip(limits) {
        if let Some(beyond) = outside_range(j.position_min, j.position_max, l) {
            problems.push(format!(
                "{id}: joint {} left its range of motion {}..{} by {} (it reached {}..{})",
                l.name,
                amount(l.position_min, l),
                amount(l.position_max, l),
                amount(beyond, l),
                amount(j.position_min, l),
                amount(j.position_max, l),
            ));
        }
    }
    problems
}

/// More than [`MOSTLY_OFF`] of `cycles`.
pub fn mostly_off(off_cycles: u64, cycles: u64) -> bool {
    cycles > 0 && off_cycles as f64 > MOSTLY_OFF * cycles as f64
}

/// How far the reached interval `min..max` leaves the range, when that is
/// more than [`OUTSIDE_RANGE`] of it (a reach that is not finite counts,
/// as NaN).
pub fn outside_range(min: f64, max: f64, l: &JointLimits) -> Option<f64> {
    let beyond = if min.is_finite() && max.is_finite() {
        (l.position_min - min).max(max - l.position_max).max(0.0)
    } else {
        f64::NAN
    };
    (beyond.is_nan() || beyond > OUTSIDE_RANGE * (l.position_max - l.position_min))
        .then_some(beyond)
}

/// A position of joint `l` as a person reads it: degrees or millimetres.
fn amount(x: f64, l: &JointLimits) -> String {
    match l.kind {
        tonus_device::JointKind::Revolute => format!("{:.1}°", x.to_degrees()),
        tonus_device::JointKind::Prismatic => format!("{:.1} mm", x * 1e3),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn elbow() -> JointLimits {
        JointLimits {
            name: "elbow".into(),
            kind: tonus_device::JointKind::Revolute,
            effort_max: 6.0,
            velocity_max: 10.0,
            position_min: 45f64.to_radians(),
            position_max: 150f64.to_radians(),
        }
    }

    #[test]
    fn off_most_of_the_run_is_more_than_half_of_its_cycles() {
        assert!(!mostly_off(250, 500));
        assert!(mostly_off(251, 500));
        assert!(mostly_off(497, 500));
        assert!(!mostly_off(0, 0));
    }

    #[test]
    fn outside_the_range_is_more_than_a_tenth_of_it_beyond_either_end() {
        let l = elbow();
        // The range is 105°: 10.5° beyond either end is the edge.
        let deg = |d: f64| d.to_radians();
        let far = |min: f64, max: f64| outside_range(deg(min), deg(max), &l).map(f64::to_degrees);
        assert_eq!(far(45.0, 150.0), None);
        assert_eq!(far(35.0, 150.0), None);
        assert!((far(34.0, 150.0).unwrap() - 11.0).abs() < 1e-9);
        assert!((far(45.0, 161.0).unwrap() - 11.0).abs() < 1e-9);
        assert!((far(0.0, 150.0).unwrap() - 45.0).abs() < 1e-9);
        assert!(far(f64::NAN, 150.0).unwrap().is_nan());
    }
}
