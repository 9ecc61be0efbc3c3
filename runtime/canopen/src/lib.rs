//! CANopen for the driver.
//!
//! - [`cia402`]: the drive profile's state machine, a pure core;
//! - [`cia301`]: the communication services a master needs (NMT, SYNC,
//!   heartbeat, EMCY with its error codes in words, SDO through
//!   `canopen-rs`'s client), and what `tonus can dump` prints of them;
//! - [`master`]: a CiA 402 drive (EPOS2's position and current modes, CST)
//!   behind `tonus-can`'s drive interface;
//! - [`sim`]: a simulated CiA 402 node (`canopen-rs`'s node: object
//!   dictionary, SDO server, NMT, PDOs), to which a device attaches its
//!   plant.

#![warn(missing_docs)]

pub mod cia301;
pub mod cia402;
pub mod master;
pub mod sim;

/// The value types of SDO transfers (`canopen-rs`'s).
pub use canopen_rs::{DataType, Value};
