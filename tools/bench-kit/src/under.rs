//! What a bench runs beside and under: `--load N` runs N busy processes
//! at normal priority, as a browser, a build or a lab's other programs
//! would, until dropped; `--realtime LIST`: the modes a bench runs its
//! sessions with.

use anyhow::{Context, bail};
use std::process::{Child, Command, Stdio};
use tonus_config::RealtimeMode;

/// What a bench runs beside and under: `--load N` CPU hogs at normal
/// priority, and each `--realtime` mode.
#[derive(Debug, Clone)]
pub struct Under {
    /// CPU hogs.
    pub load: usize,
    /// The modes, in order.
    pub realtime: Vec<RealtimeMode>,
}

/// N busy processes (`sh -c 'while :; do :; done'`), killed when dropped.
pub struct Load(Vec<Child>);

impl Load {
    /// Starts `n` hogs.
    pub fn start(n: usize) -> anyhow::Result<Self> {
        let mut hogs = Load(Vec::with_capacity(n));
        for _ in 0..n {
            let child = Command::new("sh")
                .args(["-c", "while :; do :; done"])
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .context("starting a CPU hog (sh)")?;
            hogs.0.push(child);
        }
        Ok(hogs)
    }
}

impl Drop for Load {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// `off` and `on` where the host allows real time, else `off` alone
/// (with a note why): what `bench loop` compares by default.
pub fn off_and_on() -> Vec<RealtimeMode> {
    match tonus_realtime::permission() {
        Ok(()) => vec![RealtimeMode::Off, RealtimeMode::On],
        Err(d) => {
            eprintln!("bench: real time only off: {d}");
            vec![RealtimeMode::Off]
        }
    }
}

/// `--realtime off,on`: the modes, in order; without the option, `default`.
pub fn modes(
    list: Option<&str>,
    default: impl FnOnce() -> Vec<RealtimeMode>,
) -> anyhow::Result<Vec<RealtimeMode>> {
    let Some(list) = list else {
        return Ok(default());
    };
    let mut modes = Vec::new();
    for word in list.split(',').map(str::trim) {
        match RealtimeMode::from_name(word) {
            Some(m) if !modes.contains(&m) => modes.push(m),
            Some(_) => bail!("--realtime {list:?}: {word} twice"),
            None => bail!("--realtime {list:?}: {word:?} is not auto, on or off"),
        }
    }
    if modes.is_empty() {
        bail!("--realtime: give auto, on or off (or a list, off,on)");
    }
    Ok(modes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_list_of_modes_reads_in_order_and_refuses_the_rest() {
        assert_eq!(
            modes(Some("on,off"), Vec::new).unwrap(),
            [RealtimeMode::On, RealtimeMode::Off]
        );
        for (bad, says) in [("fast", "not auto"), ("on,on", "twice"), ("", "not auto")] {
            let e = modes(Some(bad), Vec::new).unwrap_err().to_string();
            assert!(e.contains(says), "{bad}: {e}");
        }
        assert_eq!(
            modes(None, || vec![RealtimeMode::Auto]).unwrap(),
            [RealtimeMode::Auto]
        );
    }

    #[test]
    fn hogs_run_until_dropped() {
        let load = Load::start(2).unwrap();
        let pids: Vec<u32> = load.0.iter().map(Child::id).collect();
        assert_eq!(pids.len(), 2);
        for p in &pids {
            assert!(std::path::Path::new(&format!("/proc/{p}")).exists());
        }
        drop(load);
        for p in &pids {
            // Reaped: gone from /proc.
            assert!(!std::path::Path::new(&format!("/proc/{p}")).exists());
        }
    }
}
