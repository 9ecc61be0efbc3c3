//! `transparency`: no behaviour torque on any joint.
//!
//! On the task trainer this is the healthy condition (τ_muscle = 0: the trainee
//! feels only the virtual human forearm of eq. 11); on the other robots it is
//! their transparent or zero-force mode.

#![warn(missing_docs)]

use tonus_plugin::{Activity, Behaviour, Descriptor, Input, Output, ParamValues, export_behaviour};

/// Zero torque.
pub struct Transparency;

impl Behaviour for Transparency {
    const DESCRIPTOR: Descriptor = Descriptor {
        name: c"transparency",
        version: c"1.0.0",
        description: c"No behaviour torque: healthy on the task trainer, transparent elsewhere",
        params: &[],
        choices: &[],
        activity: Activity::Passive,
    };

    fn create(_: &ParamValues) -> Result<Self, String> {
        Ok(Transparency)
    }

    fn step(&mut self, _: &Input, output: &mut Output) {
        output.torque = [0.0; tonus_plugin::MAX_JOINTS];
    }

    fn reset(&mut self) {}
}

export_behaviour!(Transparency);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_nothing() {
        let mut t = Transparency::create(&ParamValues::new(&[], &[])).unwrap();
        let mut input = Input {
            joints: 1,
            dt_s: 1e-3,
            ..Input::default()
        };
        input.joint[0].velocity = 3.0;
        let mut out = Output {
            torque: [1.0; 8],
            ..Output::default()
        };
        t.step(&input, &mut out);
        assert!(out.torque.iter().all(|&x| x == 0.0));
    }
}
