//! Several trainers on one host: each its own namespace and processes, a
//! second session in the same namespace refused, and `tonus status` reporting
//! every trainer.

mod common;

use common::{Sandbox, elbow_profile, examiner};
use std::process::Stdio;
use std::time::{Duration, Instant};

fn three_trainers() -> String {
    let mut s = String::from("[session]\nname = \"lab\"\nclock = \"realtime\"\n\n");
    for (id, behaviour) in [
        ("bench-a", "name = \"lead-pipe\""),
        ("bench-b", "name = \"cogwheel\"\nupdrs = \"3\""),
        ("bench-c", "name = \"transparency\""),
    ] {
        s += &format!(
            "[[trainer]]\nid = \"{id}\"\nprofile = \"{}\"\n\n[trainer.behaviour]\n{behaviour}\n\n[trainer.operator]\n{}\n",
            elbow_profile().display(),
            examiner(10)
        );
    }
    s
}

#[test]
fn status_reports_every_trainer_and_a_second_session_is_refused() {
    let sb = Sandbox::new("lab");
    let path = sb.write("lab.toml", &three_trainers());
    let child = sb
        .tonus()
        .args(["run", path.to_str().unwrap(), "--json", "--duration", "4"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait for a status with all three active.
    let start = Instant::now();
    let status = loop {
        let out = sb.run(&["status", "--json"]);
        if out.status.success() {
            let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
            let trainers = v["trainers"].as_array().unwrap().clone();
            if trainers.len() == 3
                && trainers
                    .iter()
                    .all(|t| t["state"] == "active" && t["rate_hz"].as_f64().unwrap() > 0.0)
            {
                break v;
            }
        }
        assert!(
            start.elapsed() < Duration::from_secs(15),
            "no status with three active trainers"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    let trainers = status["trainers"].as_array().unwrap();
    let ids: Vec<&str> = trainers.iter().map(|t| t["id"].as_str().unwrap()).collect();
    assert_eq!(ids, ["bench-a", "bench-b", "bench-c"]);
    let mut pids: Vec<u64> = trainers
        .iter()
        .flat_map(|t| {
            ["driver", "controller", "behaviour_host"].map(|r| t["processes"][r].as_u64().unwrap())
        })
        .collect();
    pids.sort_unstable();
    pids.dedup();
    assert_eq!(pids.len(), 9, "nine distinct role processes: {pids:?}");
    assert_eq!(trainers[1]["behaviour"], "cogwheel (UPDRS 3)");
    // Each loop runs (its rate is a figure of the machine: `tonus bench loop`).
    assert!(
        trainers
            .iter()
            .all(|t| t["rate_hz"].as_f64().unwrap() > 0.0 && t["cycles"].as_u64().unwrap() > 0),
        "{status}"
    );

    // A second session in the same namespace is refused, clearly.
    let out = sb.run(&["run", path.to_str().unwrap(), "--duration", "1"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("another session is running"), "{err}");

    let out = child.wait_with_output().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for t in v["trainers"].as_array().unwrap() {
        assert_eq!(t["driver"]["cycles"], 4000, "{}", t["id"]);
    }
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}
