//! Progress of long work on stderr: a bar on a terminal, plain lines otherwise.

use std::io::{IsTerminal, Write};
use std::time::Instant;

/// Reports that `done` of `total` steps are finished, the last being `what`.
pub fn report(done: usize, total: usize, started: Instant, what: &str) {
    let err = std::io::stderr();
    let tty = err.is_terminal();
    let left =
        started.elapsed().as_secs_f64() / done.max(1) as f64 * total.saturating_sub(done) as f64;
    let _ = write_report(&mut err.lock(), tty, done, total, left, what);
}

/// One report: on a terminal a bar redrawn in place (`\r`), otherwise a
/// plain line, about twenty per run at most.
fn write_report(
    w: &mut impl Write,
    tty: bool,
    done: usize,
    total: usize,
    left_s: f64,
    what: &str,
) -> std::io::Result<()> {
    if tty {
        let width = 30;
        let filled = (done * width)
            .checked_div(total)
            .unwrap_or(width)
            .min(width);
        write!(
            w,
            "\r[{}{}] {done}/{total} {what}, ~{left_s:.0} s left\x1b[K",
            "#".repeat(filled),
            "-".repeat(width - filled)
        )?;
        w.flush()
    } else if total < 20 || done.is_multiple_of((total / 20).max(1)) || done == total {
        writeln!(w, "{done}/{total} {what}, ~{left_s:.0} s left")
    } else {
        Ok(())
    }
}

/// Ends the bar's line on a terminal.
pub fn finish() {
    let mut err = std::io::stderr();
    if err.is_terminal() {
        let _ = writeln!(err);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bar_on_a_terminal_plain_lines_elsewhere() {
        let mut bar = Vec::new();
        write_report(&mut bar, true, 3, 10, 12.4, "trial 4").unwrap();
        let bar = String::from_utf8(bar).unwrap();
        assert_eq!(
            bar,
            format!(
                "\r[{}{}] 3/10 trial 4, ~12 s left\x1b[K",
                "#".repeat(9),
                "-".repeat(21)
            )
        );
        let mut plain = Vec::new();
        write_report(&mut plain, false, 3, 10, 12.4, "trial 4").unwrap();
        assert_eq!(
            String::from_utf8(plain).unwrap(),
            "3/10 trial 4, ~12 s left\n"
        );
        // A long run prints about twenty lines, the last always.
        let mut lines = Vec::new();
        for done in 0..=1000 {
            write_report(&mut lines, false, done, 1000, 0.0, "x").unwrap();
        }
        let n = String::from_utf8(lines).unwrap().lines().count();
        assert_eq!(n, 21);
    }
}
