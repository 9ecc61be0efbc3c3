//! The hard limits no command can exceed.

use tonus_device::JointLimits;
use tonus_messages::{CommandMode, DeviceState, MAX_JOINTS, MotorCommand};

/// Clamps a command to the hard limits; a non-finite value becomes 0.
pub fn limit_command(command: &MotorCommand, limits: &[JointLimits]) -> MotorCommand {
    let mut out = *command;
    for (i, l) in limits.iter().enumerate().take(MAX_JOINTS) {
        out.effort[i] = clamp_finite(out.effort[i], -l.effort_max, l.effort_max);
        out.velocity[i] = clamp_finite(out.velocity[i], -l.velocity_max, l.velocity_max);
        out.position[i] = clamp_finite(out.position[i], l.position_min, l.position_max);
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
        let p = state.position[i];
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
            CommandMode::Velocity if command.velocity[i] * outward > 0.0 => {
                command.velocity[i] = 0.0;
            }
            _ => {}
        }
    }
}

/// How far past its range a joint can physically be, in ranges: the
/// mechanical stops sit well inside one range beyond either end.
const IMPOSSIBLE_RANGES: f64 = 1.0;
/// How many times its speed limit a joint can physically move.
const IMPOSSIBLE_SPEED: f64 = 10.0;
/// How many times its effort limit a spring or a person can load a joint.
const IMPOSSIBLE_EFFORT: f64 = 100.0;

/// A reading no device can give: which joint, which quantity, its value,
/// and the bound it broke (none for a non-finite value). Plain data, so the
/// loop that finds it formats nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Impossible {
    /// The joint's index.
    pub joint: usize,
    /// The quantity (`"position"`, `"spring effort"`, …).
    pub what: &'static str,
    /// Its value, SI.
    pub value: f64,
    /// The physical bound it is past.
    pub bound: Bound,
}

/// The bound an [`Impossible`] reading broke.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Bound {
    /// Not a finite number at all.
    Finite,
    /// Outside the range of motion widened by a whole range either side.
    Range(f64, f64),
    /// Larger in magnitude than `factor` times the joint's `limit`.
    Times {
        /// How many limits.
        factor: f64,
        /// The profile's limit.
        limit: f64,
    },
}

impl Impossible {
    /// For people, with the joint's name.
    pub fn describe(&self, limits: &[JointLimits]) -> String {
        let name = limits.get(self.joint).map_or("?", |l| l.name.as_str());
        let (what, v) = (self.what, tonus_config::sig6(self.value));
        match self.bound {
            Bound::Finite => format!("joint {name}: {what} is {}", self.value),
            Bound::Range(lo, hi) => format!(
                "joint {name}: {what} {v} is more than a whole range past its limits [{}, {}]",
                tonus_config::sig6(lo),
                tonus_config::sig6(hi)
            ),
            Bound::Times { factor, limit } => format!(
                "joint {name}: {what} {v} is more than {factor} times its limit {}",
                tonus_config::sig6(limit)
            ),
        }
    }
}

/// What is physically impossible in `state`, if anything: a non-finite
/// reading, a joint more than a whole range past either end, moving faster
/// than ten times its speed limit, or loaded with more than a hundred times
/// its effort limit. A device that reports such a state (a diverged
/// simulation, a broken sensor) cannot be controlled; the driver turns the
/// output off in that cycle and stops.
pub fn implausible(state: &DeviceState, limits: &[JointLimits]) -> Option<Impossible> {
    for (i, l) in limits.iter().enumerate().take(MAX_JOINTS) {
        let at = |what, value, bound| {
            Some(Impossible {
                joint: i,
                what,
                value,
                bound,
            })
        };
        let fields = [
            ("position", state.position[i]),
            ("velocity", state.velocity[i]),
            ("acceleration", state.acceleration[i]),
            ("motor position", state.motor_position[i]),
            ("motor velocity", state.motor_velocity[i]),
            ("spring effort", state.spring_effort[i]),
            ("interaction effort", state.interaction_effort[i]),
            ("applied effort", state.applied_effort[i]),
        ];
        if let Some(&(what, v)) = fields.iter().find(|(_, v)| !v.is_finite()) {
            return at(what, v, Bound::Finite);
        }
        let span = IMPOSSIBLE_RANGES * (l.position_max - l.position_min);
        let (lo, hi) = (l.position_min - span, l.position_max + span);
        let p = state.position[i];
        if p > hi || p < lo {
            return at("position", p, Bound::Range(l.position_min, l.position_max));
        }
        let v = state.velocity[i];
        if v.abs() > IMPOSSIBLE_SPEED * l.velocity_max {
            let bound = Bound::Times {
                factor: IMPOSSIBLE_SPEED,
                limit: l.velocity_max,
            };
            return at("velocity", v, bound);
        }
        for (what, e) in [
            ("spring effort", state.spring_effort[i]),
            ("interaction effort", state.interaction_effort[i]),
        ] {
            if e.abs() > IMPOSSIBLE_EFFORT * l.effort_max {
                let bound = Bound::Times {
                    factor: IMPOSSIBLE_EFFORT,
                    limit: l.effort_max,
                };
                return at(what, e, bound);
            }
        }
    }
    None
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
        c.velocity[0] = -99.0;
        c.effort[1] = 7.0;
        let out = limit_command(&c, &elbow());
        assert_eq!(out.effort[0], 25.0);
        assert_eq!(out.velocity[0], -12.0);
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
        s.position[0] = 2.6 + 0.5 * 0.05 * 1.8; // half the bumper depth past the end
        bumper(&mut c, &s, &elbow());
        assert!((c.effort[0] + 12.5).abs() < 1e-9, "{}", c.effort[0]);
        // Inside the range nothing changes.
        c.effort[0] = 10.0;
        s.position[0] = 1.5;
        bumper(&mut c, &s, &elbow());
        assert_eq!(c.effort[0], 10.0);
    }

    #[test]
    fn impossible_states_are_named() {
        let mut s = DeviceState::default();
        s.position[0] = 1.5;
        assert_eq!(implausible(&s, &elbow()), None);
        // Past the stop, but by less than a range: a hard push, still physical.
        s.position[0] = 2.6 + 1.7;
        assert_eq!(implausible(&s, &elbow()), None);
        s.position[0] = 2.6 + 1.9;
        let why = implausible(&s, &elbow())
            .expect("a whole range past the end")
            .describe(&elbow());
        assert!(
            why.contains("elbow") && why.contains("position 4.5"),
            "{why}"
        );
        s.position[0] = 1.5;
        s.velocity[0] = 121.0;
        assert!(
            implausible(&s, &elbow())
                .unwrap()
                .describe(&elbow())
                .contains("velocity 121")
        );
        s.velocity[0] = 119.0;
        assert_eq!(implausible(&s, &elbow()), None);
        s.interaction_effort[0] = -2501.0;
        assert!(
            implausible(&s, &elbow())
                .unwrap()
                .describe(&elbow())
                .contains("interaction effort -2501")
        );
        s.interaction_effort[0] = 0.0;
        s.motor_velocity[0] = f64::NAN;
        assert!(
            implausible(&s, &elbow())
                .unwrap()
                .describe(&elbow())
                .contains("motor velocity is NaN")
        );
        s.motor_velocity[0] = 0.0;
        s.spring_effort[0] = f64::INFINITY;
        assert!(
            implausible(&s, &elbow())
                .unwrap()
                .describe(&elbow())
                .contains("spring effort is inf")
        );
    }
}
