//! The robot crates this binary knows: one line per crate under `devices/`.

use tonus_device::DeviceKind;

/// Every device kind a profile's `device.kind` may name.
pub const DEVICES: &[DeviceKind] = &[
    tonus_elbow_trainer::KIND,
    tonus_mr_sea::KIND,
    tonus_elbow_pendulum::KIND,
    tonus_nesm_gamma::KIND,
];
