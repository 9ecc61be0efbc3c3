//! The robots this binary knows: two lines per crate under `devices/`.
//!
//! Each robot's crate exports its device kind, `KIND` (what a profile's
//! `device.kind` names), and, behind its `bench` feature, its paper bench,
//! `bench::BENCH` (`tonus bench NAME`). A robot's crate without the
//! feature is the device alone: it depends on neither the supervisor nor
//! the bench kit. Adding a robot is its folder, its profile and session,
//! its dependency in `Cargo.toml` (with `features = ["bench"]`) and its
//! line in each list here (`tonus new-device` writes all of them).

use tonus_bench_kit::Bench;
use tonus_device::DeviceKind;

/// Every device kind a profile's `device.kind` may name.
pub const DEVICES: &[DeviceKind] = &[
    tonus_elbow_trainer::KIND,
    tonus_mr_sea::KIND,
    tonus_elbow_pendulum::KIND,
    tonus_nesm_gamma::KIND,
];

/// Every robot's paper bench.
pub const BENCHES: &[&dyn Bench] = &[
    &tonus_elbow_trainer::bench::BENCH,
    &tonus_mr_sea::bench::BENCH,
    &tonus_elbow_pendulum::bench::BENCH,
    &tonus_nesm_gamma::bench::BENCH,
];
