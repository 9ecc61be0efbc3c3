//! Ctrl-C (SIGINT to the supervisor) in real time stops every role within a second.

mod common;

use common::{EXAMINER, Sandbox, alive, elbow_session};
use std::time::{Duration, Instant};
use tonus_ipc::Namespace;

#[test]
fn sigint_stops_all_roles_within_a_second() {
    let sb = Sandbox::new("sigint");
    let session = sb.write(
        "session.toml",
        &elbow_session("realtime", "name = \"safe\"", EXAMINER),
    );
    let mut child = sb
        .tonus()
        .args(["run", session.to_str().unwrap(), "--duration", "60"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the three roles have their nodes up.
    let ns = Namespace::trainer(&sb.namespace, "elbow-1").unwrap();
    let start = Instant::now();
    let mut roles = Vec::new();
    while start.elapsed() < Duration::from_secs(20) {
        roles = ns.live_node_pids();
        roles.retain(|(n, _)| ["driver", "controller", "behaviour-host"].contains(&n.as_str()));
        roles.sort_by_key(|r| r.1);
        roles.dedup_by_key(|r| r.1);
        if roles.len() == 3 {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(roles.len(), 3, "role processes up: {roles:?}");
    std::thread::sleep(Duration::from_millis(500)); // the loop is running

    // SAFETY: signalling our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let stopped = Instant::now();
    while roles.iter().any(|(_, pid)| alive(*pid)) && stopped.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(5));
    }
    let took = stopped.elapsed();
    assert!(
        roles.iter().all(|(_, pid)| !alive(*pid)),
        "roles still alive after {took:?}: {roles:?}"
    );
    assert!(took < Duration::from_secs(1), "roles took {took:?} to stop");
    let status = child.wait().unwrap();
    assert!(status.success(), "supervisor exit {status}");
    assert!(sb.shm_files().is_empty(), "left: {:?}", sb.shm_files());
}
