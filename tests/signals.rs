//! Ctrl-C (SIGINT to the supervisor) in real time stops every role, the
//! driver first: its output goes off while the controller still commands it.

mod common;

use common::{EXAMINER, Sandbox, alive, elbow_session};
use std::time::{Duration, Instant};
use tonus_ipc::Namespace;

#[test]
fn sigint_stops_every_role_the_driver_first() {
    let sb = Sandbox::new("sigint");
    let session = sb.write(
        "session.toml",
        &elbow_session("realtime", "name = \"safe\"", EXAMINER),
    );
    let child = sb.spawn_run(&session, 60, &[]);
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
    let v = common::json(&child.wait_with_output().unwrap());
    assert!(
        v["ended"].as_str().unwrap().contains("stopped by signal"),
        "{v}"
    );
    // Driver first: had the controller gone before it, the command watchdog
    // would have tripped (5 ms without a command) and latched a fault to
    // the end. A trip the driver resumed from is the machine's stall.
    let d = &v["trainers"][0]["driver"];
    assert_eq!(d["ended"], "stop requested", "{d}");
    let off = d["off_intervals"].as_array().unwrap();
    assert!(
        off.iter().all(tonus_roles::OffInterval::machine_stall_json),
        "{d}"
    );
    // (An interval runs to the end of its ramp back; latched is its start.)
    let stalled: u64 = off.iter().map(|x| x["cycles"].as_u64().unwrap()).sum();
    assert!(d["fault_cycles"].as_u64().unwrap() <= stalled, "{d}");
    // And the controller answered every state the driver published, but
    // those it came too late for: each of those is a deadline the driver
    // counted as missed (a loaded machine's, not the stop order's).
    let c = &v["trainers"][0]["controller"];
    assert!(
        c["cycles"].as_u64().unwrap() + d["missed_deadlines"].as_u64().unwrap() + 1
            >= d["cycles"].as_u64().unwrap(),
        "{v}"
    );
    assert!(sb.shm_files().is_empty(), "left: {:?}", sb.shm_files());
}
