//! The robots this binary knows: one line per crate under `devices/`.
//!
//! Each robot's crate exports a [`Robot`]: its device kind (what a
//! profile's `device.kind` names) and its paper benches (`tonus bench
//! NAME`). Adding a robot is its folder, its profile and session, its
//! dependency in `Cargo.toml` and its line here (`tonus new-device` writes
//! all of them).

use std::sync::LazyLock;
use tonus_bench_kit::{Bench, Robot};
use tonus_device::DeviceKind;

/// The registration list.
pub const ROBOTS: &[Robot] = &[
    tonus_elbow_trainer::ROBOT,
    tonus_mr_sea::ROBOT,
    tonus_elbow_pendulum::ROBOT,
    tonus_nesm_gamma::ROBOT,
];

/// Every device kind a profile's `device.kind` may name.
pub static DEVICES: LazyLock<Vec<DeviceKind>> =
    LazyLock::new(|| ROBOTS.iter().map(|r| r.kind).collect());

/// Every robot's paper benches.
pub fn benches() -> impl Iterator<Item = &'static dyn Bench> {
    ROBOTS.iter().flat_map(|r| r.benches.iter().copied())
}
