//! `virtual-spring`: F = −k (x − x₀) − b x' on every joint it is given, with
//! its stiffness and damping reported as the behaviour's impedance.
//!
//! On linear joints a session writes the parameters in linear units
//! (`stiffness_n_per_m`, `damping_ns_per_m`, `rest_position_m`); the host maps
//! them onto these names, whose SI numbers are the same.

#![warn(missing_docs)]

use tonus_plugin::{
    Activity, Behaviour, Descriptor, Input, Output, Param, ParamValues, export_behaviour,
};

/// A spring-damper to a rest position.
pub struct VirtualSpring {
    k: f64,
    b: f64,
    x0: f64,
}

impl Behaviour for VirtualSpring {
    const DESCRIPTOR: Descriptor = Descriptor {
        name: c"virtual-spring",
        version: c"1.0.0",
        description: c"A virtual spring and damper to a rest position, on any joint",
        params: &[
            Param::new(
                c"stiffness_nm_per_rad",
                c"N·m/rad (N/m)",
                0.0,
                1e6,
                100.0,
                c"k: restoring torque (force) per displacement",
            ),
            Param::new(
                c"damping_nms_per_rad",
                c"N·m·s/rad (N·s/m)",
                0.0,
                1e4,
                0.0,
                c"b: resisting torque (force) per velocity",
            ),
            Param::new(
                c"rest_position_rad",
                c"rad (m)",
                -1e3,
                1e3,
                0.0,
                c"x0: where the spring is relaxed",
            ),
        ],
        choices: &[],
        activity: Activity::Passive,
    };

    fn create(p: &ParamValues) -> Result<Self, String> {
        Ok(Self {
            k: p.get("stiffness_nm_per_rad")?,
            b: p.get("damping_nms_per_rad")?,
            x0: p.get("rest_position_rad")?,
        })
    }

    fn step(&mut self, input: &Input, output: &mut Output) {
        for i in 0..input.joint_count() {
            let j = &input.joint[i];
            output.torque[i] = -self.k * (j.position - self.x0) - self.b * j.velocity;
            output.stiffness[i] = self.k;
            output.damping[i] = self.b;
            output.impedance_mask |= 1 << i;
        }
    }

    fn reset(&mut self) {}
}

export_behaviour!(VirtualSpring);

#[cfg(test)]
mod tests {
    use super::*;
    use tonus_plugin::{Value, instantiate};

    #[test]
    fn a_spring_pulls_back_and_reports_its_impedance() {
        let mut s = instantiate::<VirtualSpring>(&[
            ("stiffness_nm_per_rad", Value::Number(385.0)),
            ("damping_nms_per_rad", Value::Number(2.0)),
            ("rest_position_rad", Value::Number(0.01)),
        ])
        .unwrap();
        let mut input = Input {
            joints: 2,
            dt_s: 1e-3,
            ..Input::default()
        };
        input.joint[0].position = 0.02;
        input.joint[0].velocity = 0.1;
        input.joint[1].position = 0.0;
        let mut out = Output::default();
        s.step(&input, &mut out);
        assert!((out.torque[0] - (-385.0 * 0.01 - 0.2)).abs() < 1e-12);
        assert!((out.torque[1] - 3.85).abs() < 1e-12);
        assert_eq!(out.impedance_mask, 0b11);
        assert_eq!(out.stiffness[0], 385.0);
    }
}
