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
    (child, lines, stderr)
}

/// Stops the dump: every frame it saw (it says if it lost any, and then
/// the test fails: a count of frames would not be the bus's).
pub fn stop_dump((mut child, lines, mut stderr): Dump) -> Vec<String> {
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let mut said = String::new();
    stderr.read_to_string(&mut said).unwrap();
    child.wait().unwrap();
    assert!(said.is_empty(), "tonus can dump: {said}");
    lines.join().unwrap()
}

/// A dump, the thread that reads its lines as they come, and its stderr.
pub type Dump = (
    Child,
    std::thread::JoinHandle<Vec<String>>,
    Box<dyn Read + Send>,
);

/// Stops a background `tonus` (SIGTERM) and waits for it.
pub fn stop(mut child: Child) {
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    child.wait().unwrap();
}
