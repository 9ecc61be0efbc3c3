//! The commands a user types at a running session, exactly as typed:
//! `restart` of the controller and of the behaviour host, `swap --timeout`,
//! `estop --signal` on a group, and the commands that read the installation
//! (`plugins` without `--path`, `--profiles DIR` and `TONUS_PROFILES`).
//! Each session runs in real time until its checks are done and is then
//! ended with SIGINT, as a person ends it: nothing rests on a session being
//! long enough on a quiet machine.

mod common;

use common::{Sandbox, interrupt, json, status_when, stderr};
use std::process::Child;

/// Starts `tonus run SESSION --json`, long enough for any machine: ended by
/// [`interrupt`] once the checks are done.
fn start(sb: &Sandbox, session: &std::path::Path) -> Child {
    sb.spawn_run(session, 600, &[])
}

fn active(t: &serde_json::Value) -> bool {
    t["state"] == "active"
}

/// `tonus restart --trainer ID controller`, five times, then
/// `behaviour-host`: each comes back as a new process, the trainer is
/// active again, and the summary lists every restart as asked for. Six
/// controllers in a row are more than a topic admits publishers (4): what a
/// killed one left in its services must be gone before the next one opens
/// them (a role's node does not clean dead nodes itself).
#[test]
fn restart_brings_back_the_controller_and_the_behaviour_host() {
    let sb = Sandbox::new("restart");
    let session = sb.write(
        "s.toml",
        &common::elbow_session("realtime", "name = \"lead-pipe\"", &common::examiner(1000)),
    );
    let child = start(&sb, &session);
    let mut before = status_when(&sb, "elbow-1", active);
    for (role, key) in std::iter::repeat_n(("controller", "controller"), 5)
        .chain([("behaviour-host", "behaviour_host")])
    {
        let old = before["processes"][key].as_u64().unwrap();
        let out = sb.run(&["restart", "--trainer", "elbow-1", role]);
        assert!(
            out.status.success(),
            "{role}: {}{}",
            stderr(&out),
            String::from_utf8_lossy(&out.stdout)
        );
        let now = status_when(&sb, "elbow-1", |t| {
            active(t)
                && t["processes"][key]
                    .as_u64()
                    .is_some_and(|p| p != 0 && p != old)
        });
        assert!(now["restarts"].as_u64().unwrap() >= 1, "{now}");
        before = now;
    }
    // A role that does not exist is refused with the ones that do.
    let out = sb.run(&["restart", "--trainer", "elbow-1", "recorder"]);
    let said = format!("{}{}", stderr(&out), String::from_utf8_lossy(&out.stdout));
    assert!(
        !out.status.success() && said.contains("controller"),
        "{said}"
    );
    let v = interrupt(child);
    let t = &v["trainers"][0];
    assert_eq!(t["restarts"], 6, "{v}");
    let incidents = v["incidents"].to_string();
    for role in ["controller", "behaviour-host"] {
        assert!(
            v["incidents"]
                .as_array()
                .unwrap()
                .iter()
                .any(|i| i["role"] == role && i["what"].as_str().unwrap_or("").contains("restart")),
            "{role}: {incidents}"
        );
    }
    // The controller's restart took the output off (its commands stopped)
    // and the supervisor brought it back once the new one was ready.
    let off = t["driver"]["off_intervals"].as_array().unwrap();
    assert!(
        off.iter()
            .any(|x| x["controller_restarted"] == true && x["way_back"] == "re-enabled"),
        "{}",
        t["driver"]
    );
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// `tonus swap --timeout S`: a swap that takes over within it succeeds; a
/// timeout too short for any takeover fails and says so.
#[test]
fn swap_waits_as_long_as_its_timeout() {
    let sb = Sandbox::new("swapto");
    let session = sb.write(
        "s.toml",
        &common::elbow_session("realtime", "name = \"lead-pipe\"", &common::examiner(1000)),
    );
    let child = start(&sb, &session);
    status_when(&sb, "elbow-1", active);
    let out = sb.run(&[
        "swap",
        "--trainer",
        "elbow-1",
        "spasticity",
        "--set",
        "mas=2",
        "--timeout",
        "30",
        "--json",
    ]);
    let v = json(&out);
    assert_eq!(v["status"], "took-over", "{v}");
    let t = status_when(&sb, "elbow-1", |t| {
        t["behaviour"].as_str().unwrap_or("").contains("spasticity")
    });
    assert!(active(&t), "{t}");
    // A millisecond is less than one behaviour cycle: no swap takes over in it.
    let out = sb.run(&[
        "swap",
        "--trainer",
        "elbow-1",
        "cogwheel",
        "--timeout",
        "0.001",
    ]);
    let said = format!("{}{}", stderr(&out), String::from_utf8_lossy(&out.stdout));
    assert!(
        !out.status.success() && said.contains("within 1ms"),
        "{said}"
    );
    interrupt(child);
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// `tonus estop --trainer ID --signal` on a group: SIGUSR1 to the group's
/// one driver stops every device of the group, as the help says.
#[test]
fn estop_by_signal_stops_every_trainer_of_the_group() {
    let sb = Sandbox::new("gsignal");
    let one = common::elbow_session("realtime", "name = \"lead-pipe\"", &common::examiner(1000));
    let (head, trainer) = one.split_once("[[trainer]]").unwrap();
    let session = sb.write(
        "s.toml",
        &format!(
            "{}isolation = \"group\"\n\n[[trainer]]{trainer}\n[[trainer]]{}",
            head.trim_end().to_string() + "\n",
            trainer.replace("elbow-1", "elbow-2")
        ),
    );
    let child = start(&sb, &session);
    for id in ["elbow-1", "elbow-2"] {
        status_when(&sb, id, active);
    }
    let out = sb.run(&["estop", "--trainer", "elbow-1", "--signal"]);
    assert!(out.status.success(), "{}", stderr(&out));
    for id in ["elbow-1", "elbow-2"] {
        status_when(&sb, id, |t| t["state"] == "fault");
    }
    let v = interrupt(child);
    for t in v["trainers"].as_array().unwrap() {
        let off = t["driver"]["off_intervals"].as_array().unwrap();
        assert!(off.iter().any(|x| x["cause"] == "e-stop"), "{t}");
    }
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// `tonus plugins`, no `--path`: the shipped behaviours, found beside the
/// binary as an installed one finds them.
#[test]
fn plugins_lists_the_shipped_behaviours() {
    let sb = Sandbox::new("plugins");
    let out = sb.run(&["plugins"]);
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "{}", stderr(&out));
    let names: Vec<String> = std::fs::read_dir(common::root().join("plugins"))
        .unwrap()
        .flatten()
        .filter(|e| e.path().join("Cargo.toml").is_file())
        .map(|e| e.file_name().to_string_lossy().to_string())
        .collect();
    assert_eq!(names.len(), 7, "{names:?}");
    for name in &names {
        assert!(text.contains(name.as_str()), "{name}: {text}");
        // Its activity, on the line after its name: the assistance and the
        // torque signal may give the person energy, every resistance not.
        let lines: Vec<&str> = text.lines().collect();
        let at = lines
            .iter()
            .position(|l| l.starts_with(&format!("{name} ")))
            .unwrap_or_else(|| panic!("{name} not listed: {text}"));
        let expected = if ["assistance", "torque-signal"].contains(&name.as_str()) {
            "activity active"
        } else {
            "activity passive"
        };
        assert_eq!(lines[at + 1].trim(), expected, "{name}");
    }
}

/// `--profiles DIR` and `TONUS_PROFILES=DIR`: a lab's own folder of profiles
/// and sessions is the one used, and a folder that is not one is refused.
#[test]
fn a_folder_of_profiles_is_used_when_given() {
    let sb = Sandbox::new("profiles");
    let lab = sb.dir.join("lab");
    std::fs::create_dir_all(lab.join("sessions")).unwrap();
    let root = common::root().join("profiles");
    std::fs::copy(
        root.join("elbow-trainer.toml"),
        lab.join("elbow-trainer.toml"),
    )
    .unwrap();
    // The lab's demo runs 0.3 s in lockstep, not the shipped one's minute.
    let demo = std::fs::read_to_string(root.join("sessions/demo.toml")).unwrap();
    assert!(demo.contains("name = \"demo\""), "{demo}");
    std::fs::write(
        lab.join("sessions/demo.toml"),
        demo.replace("name = \"demo\"", "name = \"our-demo\"")
            .replace(
                "clock = \"realtime\"",
                "clock = \"lockstep\"\nduration_s = 0.3",
            ),
    )
    .unwrap();
    let by_flag = sb
        .tonus()
        .current_dir(&sb.dir)
        .args(["run", "--json", "--profiles"])
        .arg(&lab)
        .output()
        .unwrap();
    let by_env = sb
        .tonus()
        .current_dir(&sb.dir)
        .env("TONUS_PROFILES", &lab)
        .args(["run", "--json"])
        .output()
        .unwrap();
    for out in [by_flag, by_env] {
        let v = json(&out);
        assert_eq!(v["session"], "our-demo", "{v}");
        assert_eq!(v["trainers"][0]["driver"]["cycles"], 300, "{v}");
    }
    let out = sb
        .tonus()
        .args(["run", "--lockstep", "--profiles"])
        .arg(sb.dir.join("nowhere"))
        .output()
        .unwrap();
    assert!(
        !out.status.success() && stderr(&out).contains("nowhere"),
        "{}",
        stderr(&out)
    );
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// The children of process `pid` (every thread's).
fn children(pid: u32) -> Vec<u32> {
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return Vec::new();
    };
    tasks
        .flatten()
        .filter_map(|t| std::fs::read_to_string(t.path().join("children")).ok())
        .flat_map(|c| {
            c.split_whitespace()
                .filter_map(|p| p.parse().ok())
                .collect::<Vec<u32>>()
        })
        .collect()
}

/// A role the supervisor restarts has the start-up grace (10 s) before its
/// first heartbeat, as at the session's start, not the 500 ms of a running
/// role: the behaviour host is killed, its successor is held (SIGSTOP) from
/// its fork for 1.5 s, and it is not killed as hung.
#[test]
fn a_restarted_role_has_the_start_up_grace_before_its_first_heartbeat() {
    let sb = Sandbox::new("restartgrace");
    let session = sb.write(
        "s.toml",
        &common::elbow_session("realtime", "name = \"lead-pipe\"", &common::examiner(1000)),
    );
    let child = start(&sb, &session);
    let before = status_when(&sb, "elbow-1", active);
    let host = before["processes"]["behaviour_host"].as_u64().unwrap() as u32;
    let supervisor = child.id();
    let old = children(supervisor);
    unsafe { libc::kill(host as i32, libc::SIGKILL) };
    let started = std::time::Instant::now();
    let successor = loop {
        if let Some(p) = children(supervisor).into_iter().find(|p| !old.contains(p)) {
            unsafe { libc::kill(p as i32, libc::SIGSTOP) };
            break p;
        }
        assert!(
            started.elapsed() < std::time::Duration::from_secs(10),
            "no new behaviour host within 10 s"
        );
        std::thread::sleep(std::time::Duration::from_micros(200));
    };
    std::thread::sleep(std::time::Duration::from_millis(1500));
    unsafe { libc::kill(successor as i32, libc::SIGCONT) };
    status_when(&sb, "elbow-1", |t| {
        active(t) && t["processes"]["behaviour_host"] == successor
    });
    let v = interrupt(child);
    let t = &v["trainers"][0];
    assert_eq!(t["restarts"], 1, "{v}");
    assert!(
        !v["incidents"].to_string().contains("hung"),
        "{}",
        v["incidents"]
    );
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}
