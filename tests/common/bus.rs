//! A virtual CAN bus seen from a test: `tonus can dump` in the background,
//! and helpers that start and stop the background `tonus` processes on it.

use super::Sandbox;
use std::io::{BufRead, BufReader, Read};
use std::process::{Child, Stdio};

/// A background `tonus` that has printed `ready` (on `stream`) before we go on.
pub fn started(mut child: Child, from_stderr: bool, ready: &str) -> (Child, Box<dyn Read + Send>) {
    let out: Box<dyn Read + Send> = if from_stderr {
        Box::new(child.stderr.take().unwrap())
    } else {
        Box::new(child.stdout.take().unwrap())
    };
    let mut reader = BufReader::new(out);
    let mut line = String::new();
    reader.read_line(&mut line).unwrap();
    assert!(line.contains(ready), "expected {ready:?}, got {line:?}");
    (child, Box::new(reader))
}

/// `tonus can sim-drive ARGS` in the background, its stdout piped (where it
/// says `ready`), its stderr as `stderr`; returned once it said so.
pub fn sim_drive(sb: &Sandbox, args: &[&std::ffi::OsStr], stderr: Stdio, ready: &str) -> Child {
    let child = sb
        .tonus()
        .args(["can", "sim-drive"])
        .args(args)
        .stdout(Stdio::piped())
        .stderr(stderr)
        .spawn()
        .unwrap();
    started(child, false, ready).0
}

/// `tonus can dump` on the bus until stopped; its lines.
pub fn dump(sb: &Sandbox, bus: &str) -> Dump {
    let child = sb
        .tonus()
        .args(["can", "dump", "--bus", &format!("sim:{bus}")])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (mut child, stderr) = started(child, true, "listening on");
    let out = child.stdout.take().unwrap();
    let lines =
        std::thread::spawn(move || BufReader::new(out).lines().map_while(Result::ok).collect());
    Dump {
        child,
        lines: Some(lines),
        stderr,
    }
}

/// Stops the dump (SIGTERM): the frames it printed. It must have said
/// nothing on stderr.
pub fn stop_dump(mut dump: Dump) -> Vec<String> {
    unsafe { libc::kill(dump.child.id() as i32, libc::SIGTERM) };
    let mut said = String::new();
    dump.stderr.read_to_string(&mut said).unwrap();
    dump.child.wait().unwrap();
    assert!(said.is_empty(), "tonus can dump: {said}");
    dump.lines.take().unwrap().join().unwrap()
}

/// A background `tonus can dump`, the thread that reads its lines as they
/// come, and its stderr. Dropped without [`stop_dump`] (a test that failed
/// before it), the dump is killed: it never outlives its test.
pub struct Dump {
    child: Child,
    lines: Option<std::thread::JoinHandle<Vec<String>>>,
    stderr: Box<dyn Read + Send>,
}

impl Drop for Dump {
    fn drop(&mut self) {
        // Nothing once waited for: std sends no signal to a reaped child.
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Stops a background `tonus` (SIGTERM) and waits for it.
pub fn stop(mut child: Child) {
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    child.wait().unwrap();
}

/// Stops a background `tonus` (SIGTERM) whose stderr is piped: what it said.
pub fn stop_saying(mut child: Child) -> String {
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let mut said = String::new();
    if let Some(mut err) = child.stderr.take() {
        err.read_to_string(&mut said).unwrap();
    }
    child.wait().unwrap();
    said
}

/// Starts trainer `id`'s simulated drive of `kind` (real time, on its own
/// clock) for `session`, runs the session, kills its driver once it is
/// active, and returns how long the drive says it waited before its own
/// timeout, ms: the number after "for " on its line that says `timeout`.
pub fn drive_timeout_after_a_killed_driver(
    sb: &Sandbox,
    session: &std::path::Path,
    (kind, id): (&str, &str),
    timeout: &str,
) -> f64 {
    let args = ["--kind", kind, "--trainer", id, "--session"].map(std::ffi::OsStr::new);
    let mut args = args.to_vec();
    args.push(session.as_os_str());
    let drive = sim_drive(sb, &args, Stdio::piped(), "ready: ");
    let err = kill_the_driver(sb, session, id, drive);
    let line = err
        .lines()
        .find(|l| l.contains(timeout))
        .unwrap_or_else(|| panic!("no {timeout:?} in: {err}"));
    line.split("for ")
        .nth(1)
        .and_then(|r| r.split(" ms").next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no time in {line:?}"))
}

/// Runs `session` in real time beside its simulated drive `drive` (a
/// `tonus can sim-drive` that has said it is ready, its stderr piped),
/// kills the driver of trainer `id` once it is active, and returns what
/// the drive said on stderr, stopped 300 ms after the session ended.
pub fn kill_the_driver(sb: &Sandbox, session: &std::path::Path, id: &str, drive: Child) -> String {
    let mut run = sb.spawn_run(session, 600, &[]);
    // Until the trainer is active; a session that ends first says why.
    let start = std::time::Instant::now();
    loop {
        if run.try_wait().unwrap().is_some() {
            let out = run.wait_with_output().unwrap();
            let said = stop_saying(drive);
            panic!(
                "the session ended ({}) before {id} was active: {}\nthe drive: {said}",
                out.status,
                super::stderr(&out)
            );
        }
        let out = sb.run(&["status", "--json"]);
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_default();
        let trainers = v["trainers"].as_array().cloned().unwrap_or_default();
        if trainers
            .iter()
            .any(|t| t["id"] == id && t["state"] == "active")
        {
            break;
        }
        if start.elapsed() > std::time::Duration::from_secs(30) {
            let _ = run.kill();
            let out = run.wait_with_output().unwrap();
            let said = stop_saying(drive);
            panic!(
                "{id} not active within 30 s: {v}\nthe session: {}\nthe drive: {said}",
                super::stderr(&out)
            );
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let driver = super::node_pid(sb, id, "driver");
    tonus_fault_injection::kill(driver, libc::SIGKILL);
    // The session ends without its driver; the drive goes on, uncommanded.
    let _ = run.wait_with_output();
    std::thread::sleep(std::time::Duration::from_millis(300));
    stop_saying(drive)
}
