//! What a long command shows a person while it runs and when it ends: a
//! progress line on the terminal ([`progress`]), and its figures as PNG
//! ([`plot`]). The benches, `tonus plot` and the classification protocol
//! share them.

pub mod plot;
pub mod progress;
