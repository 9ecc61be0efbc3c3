//! The benches of the runtime itself, each run by `tonus bench NAME` and
//! printing its numbers (the robots' paper benches are in their crates under
//! `devices/`; the soak is `tonus-soak`):
//!
//! - `loops`: `bench loop`, one trainer in real time beside a bare 1 kHz
//!   timer, real time off and on, CPU hogs beside it;
//! - `runs`: `bench swap` (swaps through the 15 conditions), `bench faults`
//!   (the fault catalogue, time to safe and to recovery), `bench scale` (1
//!   to 64 trainers, isolated or in groups);
//! - `station`: `bench station`, e-stop from the page, with and without a
//!   browser on it;
//! - `remote`: `bench remote`, the station over Zenoh, direct and through a
//!   delayed link.
//!
//! Each takes the binary's [`tonus_bench_kit::Context`]: its namespace, its
//! profiles and its session loader.

#![warn(missing_docs)]

pub mod loops;
pub mod remote;
pub mod runs;
pub mod station;
