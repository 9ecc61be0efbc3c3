//! A minimal behaviour plugin: a viscous resistance, τ = −b·ω, on every
//! joint it is given. Built as a shared library with the workspace
//! (`cargo build --examples` writes
//! `target/debug/examples/libtonus_plugin_example_viscosity.so`: a plugin is
//! found by its file name, `libtonus_plugin_<name>.so`);
//! with that folder on the plugin path (`TONUS_PLUGIN_PATH=target/debug/examples`,
//! or `plugin_dirs` in the session) a session names it:
//!
//! ```toml
//! [trainer.behaviour]
//! name = "example-viscosity"
//! damping_nms_per_rad = 0.5
//! ```
//!
//! A pathology of its own is a crate under `plugins/` (`tonus new-plugin
//! NAME` writes one); this is the least such a crate holds.

use tonus_plugin::{
    Activity, Behaviour, Descriptor, Input, Output, Param, ParamValues, export_behaviour,
};

/// τ = −b·ω.
pub struct Viscosity {
    b: f64,
}

impl Behaviour for Viscosity {
    const DESCRIPTOR: Descriptor = Descriptor {
        name: c"example-viscosity",
        version: c"1.0.0",
        description: c"A viscous resistance on every joint (the minimal plugin example)",
        params: &[Param::new(
            c"damping_nms_per_rad",
            c"N·m·s/rad (N·s/m)",
            0.0,
            100.0,
            0.5,
            c"b: resisting torque (force) per velocity",
        )],
        choices: &[],
        activity: Activity::Passive,
    };

    fn create(p: &ParamValues) -> Result<Self, String> {
        Ok(Self {
            b: p.get("damping_nms_per_rad")?,
        })
    }

    fn step(&mut self, input: &Input, output: &mut Output) {
        for i in 0..input.joint_count() {
            output.torque[i] = -self.b * input.joint[i].velocity;
            output.damping[i] = self.b;
            output.impedance_mask |= 1 << i;
        }
    }

    fn reset(&mut self) {}
}

export_behaviour!(Viscosity);
