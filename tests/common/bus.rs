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
    let (mut child, _) = started(child, true, "listening on");
    let out = child.stdout.take().unwrap();
    let lines =
        std::thread::spawn(move || BufReader::new(out).lines().map_while(Result::ok).collect());
    (child, lines)
}

pub fn stop_dump((mut child, lines): Dump) -> Vec<String> {
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    child.wait().unwrap();
    lines.join().unwrap()
}

/// A dump and the thread that reads its lines as they come.
pub type Dump = (Child, std::thread::JoinHandle<Vec<String>>);

/// Stops a background `tonus` (SIGTERM) and waits for it.
pub fn stop(mut child: Child) {
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    child.wait().unwrap();
}
