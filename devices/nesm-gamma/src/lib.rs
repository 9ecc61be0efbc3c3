//! NESM-gamma (SPEC.md section 4).
pub mod kinematics;
pub mod profile;
