//! The hard limits no command can exceed.

use tonus_device::JointLimits;
use tonus_messages::{CommandMode, DeviceState, MAX_JOINTS, MotorCommand};

/// Clamps a command to the hard limits; a non-finite value becomes 0.
pub fn limit_command(command: &MotorCommand, limits: &[JointLimits]) -> MotorCommand {
    let mut out = *command;
    for (i, l) in limits.iter().enumerate().take(MAX_JOINTS) {
        out.effort[i] = clamp_finite(out.effort[i], -l.effort_max, l.effort_max);
        out.velocity_rad_s[i] =
            clamp_finite(out.velocity_rad_s[i], -l.velocity_max, l.velocity_max);
        out.position_rad[i] = clamp_finite(out.position_rad[i], l.position_min, l.position_max);
    }
    for i in limits.len()..MAX_JOINTS {
        out.mode[i] = CommandMode::Off as u32;
    }
    out
}

fn clamp_finite(x: f64, lo: f64, hi: f64) -> f64 {
    if x.is_finite() { x.clamp(lo, hi) } else { 0.0 }
}

/// Output off on every joint.
pub fn off_command(joints: usize) -> MotorCommand {
    let mut c = MotorCommand {
        joints: joints as u32,
        ..MotorCommand::default()
    };
    for m in c.mode.iter_mut() {
        *m = CommandMode::Off as u32;
    }
    c
}

/// How far past the range of motion the bumper reaches the full effort limit, as
/// a fraction of the range.
const BUMPER_DEPTH: f64 = 0.05;

/// The range-of-motion bumper: past either end of a joint's range no command
/// may push further out, and an effort back into the range grows with the
/// depth (full effort limit at 5 % of the range beyond it).
pub fn bumper(command: &mut MotorCommand, state: &DeviceState, limits: &[JointLimits]) {
    for (i, l) in limits.iter().enumerate().take(MAX_JOINTS) {
        let p = state.position_rad[i];
        let depth = BUMPER_DEPTH * (l.position_max - l.position_min);
        let k = l.effort_max / depth;
        let (outward, push_back) = if p > l.position_max {
            (1.0, -k * (p - l.position_max))
        } else if p < l.position_min {
            (-1.0, k * (l.position_min - p))
        } else {
            continue;
        };
        match CommandMode::from_u32(command.mode[i]) {
            CommandMode::Effort => {
                let e = command.effort[i];
                let inward = if e * outward > 0.0 { 0.0 } else { e };
                command.effort[i] = (inward + push_back).clamp(-l.effort_max, l.effort_max);
            }
            CommandMode::Velocity if command.velocity_rad_s[i] * outward > 0.0 => {
                command.velocity_rad_s[i] = 0.0;
            }
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tonus_device::JointKind;

    fn elbow() -> Vec<JointLimits> {
        vec![JointLimits {
            name: "elbow".into(),
            kind: JointKind::Revolute,
            effort_max: 25.0,
            velocity_max: 12.0,
            position_min: 0.8,
            position_max: 2.6,
        }]
    }

    #[test]
    fn no_command_exceeds_the_limits() {
        let mut c = MotorCommand::default();
        c.mode[0] = CommandMode::Effort as u32;
        c.effort[0] = 250.0;
        c.velocity_rad_s[0] = -99.0;
        c.effort[1] = 7.0;
        let out = limit_command(&c, &elbow());
        assert_eq!(out.effort[0], 25.0);
        assert_eq!(out.velocity_rad_s[0], -12.0);
        assert_eq!(out.mode[1], CommandMode::Off as u32);
        c.effort[0] = f64::NAN;
        assert_eq!(limit_command(&c, &elbow()).effort[0], 0.0);
    }

    #[test]
    fn the_bumper_refuses_outward_effort_and_pushes_back() {
        let mut c = MotorCommand::default();
        c.mode[0] = CommandMode::Effort as u32;
        c.effort[0] = 10.0; // outward, past the upper end
        let mut s = DeviceState::default();
        s.position_rad[0] = 2.6 + 0.5 * 0.05 * 1.8; // half the bumper depth past the end
        bumper(&mut c, &s, &elbow());
        assert!((c.effort[0] + 12.5).abs() < 1e-9, "{}", c.effort[0]);
        // Inside the range nothing changes.
        c.effort[0] = 10.0;
        s.position_rad[0] = 1.5;
        bumper(&mut c, &s, &elbow());
        assert_eq!(c.effort[0], 10.0);
    }
}
