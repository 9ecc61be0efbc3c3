//! End to end in lockstep: the supervisor starts three real processes, the
//! simulated examiner performs two passive stretches through the range of
//! motion, and everything exits cleanly.

mod common;

use common::{EXAMINER, Sandbox, alive, elbow_session, json};

#[test]
fn lockstep_session_runs_three_processes_through_the_rom() {
    let sb = Sandbox::new("e2e");
    let session = sb.write(
        "session.toml",
        &elbow_session("lockstep", "name = \"safe\"", EXAMINER),
    );
    let out = sb.run(&["run", session.to_str().unwrap(), "--json"]);
    let v = json(&out);

    // Three roles, three distinct live-then-gone processes, all exited with 0.
    let procs = v["processes"].as_array().unwrap();
    assert_eq!(procs.len(), 3, "{procs:?}");
    let mut roles: Vec<&str> = procs.iter().map(|p| p["role"].as_str().unwrap()).collect();
    roles.sort();
    assert_eq!(roles, ["behaviour-host", "controller", "driver"]);
    let mut pids: Vec<u64> = procs.iter().map(|p| p["pid"].as_u64().unwrap()).collect();
    pids.sort_unstable();
    pids.dedup();
    assert_eq!(pids.len(), 3);
    for p in procs {
        assert_eq!(p["exit_code"], 0, "{p}");
        assert!(!alive(p["pid"].as_u64().unwrap() as u32), "{p} still alive");
    }

    // Two stretches: rest 0.5 + 2 x (1 + 0.5 + 1 + 0.5) + rest 0.5 = 7 s at 1 kHz.
    assert_eq!(v["cycles"], 7000);
    // Lockstep: every state answered by a command computed from it, none
    // from the fallback (a missed deadline cannot happen by construction).
    let t = &v["trainers"][0];
    assert_eq!(t["controller"]["cycles"], v["cycles"], "{t}");
    assert_eq!(t["controller"]["fallback_cycles"], 0, "{t}");
    let driver = &v["trainers"][0]["driver"];
    let elbow = &driver["joints"][0];
    let lo = elbow["position_min"].as_f64().unwrap().to_degrees();
    let hi = elbow["position_max"].as_f64().unwrap().to_degrees();
    assert!((43.0..=45.5).contains(&lo), "flexed end {lo} deg");
    assert!((149.5..152.0).contains(&hi), "extended end {hi} deg");
    // Torque tracking (desired vs estimated user torque, eq. 7 vs eq. 17) while
    // the arm moves through the ROM: small against the ~2.4 N·m the virtual
    // forearm's gravity alone asks for.
    let rmse = v["rmse_nm"].as_f64().unwrap();
    assert!(rmse > 0.0 && rmse < RMSE_BOUND_NM, "RMSE {rmse} N·m");
    assert_eq!(v["trainers"][0]["controller"]["fallback_cycles"], 0);

    // Nothing of the test is left in shared memory.
    assert!(
        sb.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        sb.shm_files()
    );
}

/// Bound on the feedback-only tracking error while moving (Table VI, C_FB: up to 0.66 N·m).
const RMSE_BOUND_NM: f64 = 0.7;

#[test]
fn lockstep_is_deterministic() {
    let sb = Sandbox::new("det");
    let session = sb.write(
        "session.toml",
        &elbow_session("lockstep", "name = \"safe\"", EXAMINER),
    );
    let a = json(&sb.run(&[
        "run",
        session.to_str().unwrap(),
        "--json",
        "--duration",
        "2",
    ]));
    let b = json(&sb.run(&[
        "run",
        session.to_str().unwrap(),
        "--json",
        "--duration",
        "2",
    ]));
    assert_eq!(
        a["rmse_nm"], b["rmse_nm"],
        "RMSE differs between identical lockstep runs"
    );
    assert_eq!(
        a["trainers"][0]["driver"]["joints"],
        b["trainers"][0]["driver"]["joints"]
    );
    assert!(sb.shm_files().is_empty());
}
