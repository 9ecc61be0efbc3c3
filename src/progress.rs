//! Progress of long work on stderr: a bar on a terminal, plain lines otherwise.

use std::io::{IsTerminal, Write};
use std::time::Instant;

/// Reports that `done` of `total` steps are finished, the last being `what`.
pub fn report(done: usize, total: usize, started: Instant, what: &str) {
    let left =
        started.elapsed().as_secs_f64() / done.max(1) as f64 * total.saturating_sub(done) as f64;
    let mut err = std::io::stderr();
    if err.is_terminal() {
        let width = 30;
        let filled = (done * width).checked_div(total).unwrap_or(width);
        let _ = write!(
            err,
            "\r[{}{}] {done}/{total} {what}, ~{left:.0} s left\x1b[K",
            "#".repeat(filled),
            "-".repeat(width - filled)
        );
        let _ = err.flush();
    } else if total < 20 || done.is_multiple_of((total / 20).max(1)) || done == total {
        let _ = writeln!(err, "{done}/{total} {what}, ~{left:.0} s left");
    }
}

/// Ends the bar's line on a terminal.
pub fn finish() {
    let mut err = std::io::stderr();
    if err.is_terminal() {
        let _ = writeln!(err);
    }
}
