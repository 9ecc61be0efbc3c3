//! `tonus top`: every trainer of every session on the host, with its state,
//! behaviour, loop rate and a torque trace; it reads latest values only.

mod common;

use common::{Sandbox, elbow_session};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

#[test]
fn top_shows_every_running_trainer() {
    let sb = Sandbox::new("top");
    let session = sb.write(
        "s.toml",
        &elbow_session(
            "realtime",
            "name = \"lead-pipe\"\nupdrs = 2",
            &common::examiner(4),
        ),
    );
    // Ended with SIGINT once the screen is read.
    let child = sb.spawn_run(&session, 600, &[]);
    common::wait_for_trainer(&sb, "elbow-1", 3);
    // Only this test's session: a reader in another test's namespace would
    // keep that test's supervisor from cleaning it.
    // A frame that shows the trainer active with a torque trace (the
    // examiner's first stretch): on a loaded machine a stall can trip the
    // command watchdog for a moment, and top shows that too.
    let mut line = String::new();
    let traced = |l: &str| l.chars().any(|c| ('▁'..='█').contains(&c));
    // The loop rate top shows after the behaviour (0 until it has a second
    // of the loop to reckon it from).
    let rate = |l: &str| -> f64 {
        l.split_once("lead-pipe (UPDRS 2)")
            .and_then(|(_, after)| after.split_whitespace().next())
            .and_then(|r| r.parse().ok())
            .unwrap_or(0.0)
    };
    for _ in 0..100 {
        let out = sb.run(&["top", "--once", "--only", &sb.namespace]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let text = String::from_utf8_lossy(&out.stdout).to_string();
        line = text
            .lines()
            .find(|l| l.starts_with(&sb.namespace))
            .unwrap_or_else(|| panic!("no line for {}:\n{text}", sb.namespace))
            .to_string();
        if line.split_whitespace().nth(2) == Some("active") && traced(&line) && rate(&line) > 0.0 {
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    let words: Vec<&str> = line.split_whitespace().collect();
    assert_eq!(words[1], "elbow-1", "{line}");
    assert_eq!(words[2], "active", "{line}");
    // The behaviour as a person reads it: the plugin and what was chosen.
    assert!(
        line.contains("lead-pipe (UPDRS 2)"),
        "no behaviour in {line}"
    );
    // A rate is shown (its value is the machine's: `tonus bench loop`).
    assert!(rate(&line) > 0.0, "{line}");
    // A torque trace of block characters ends the line.
    assert!(traced(&line), "{line}");
    let summary = common::interrupt(child);
    assert_eq!(summary["ended"], "stopped by signal 2", "{summary}");
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

#[test]
fn top_shows_each_trainers_effort_in_its_joints_unit() {
    // The elbow trainer's joint is revolute (N·m), the MR-SEA's slider
    // prismatic (N): the status says which, and top prints it.
    let sb = Sandbox::new("topunits");
    let mut text = elbow_session("realtime", "name = \"transparency\"", &common::examiner(4));
    text.push_str(&format!(
        "\n[[trainer]]\nid = \"slider\"\nprofile = \"{}\"\n\n[trainer.behaviour]\nname = \"virtual-spring\"\nstiffness_n_per_m = 1925.0\n\n\
         [trainer.operator]\nkind = \"hand\"\npattern = \"mixed\"\nduration_s = 4.0\namplitude_m = 0.01\nstiffness_n_per_m = 1500\n",
        common::mr_sea_profile().display()
    ));
    let session = sb.write("s.toml", &text);
    let child = sb.spawn_run(&session, 600, &[]);
    common::wait_for_trainer(&sb, "elbow-1", 3);
    common::wait_for_trainer(&sb, "slider", 3);
    // A frame in which both show a command (the effort cell is "-" before).
    let mut lines = Vec::new();
    for _ in 0..20 {
        let out = sb.run(&["top", "--once", "--only", &sb.namespace]);
        let text = String::from_utf8_lossy(&out.stdout).to_string();
        lines = ["elbow-1", "slider"]
            .iter()
            .filter_map(|id| {
                text.lines()
                    .find(|l| l.split_whitespace().nth(1) == Some(id))
                    .map(str::to_string)
            })
            .collect();
        if lines.len() == 2 && lines.iter().all(|l| l.contains('/')) {
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    assert_eq!(lines.len(), 2, "{lines:?}");
    let unit = |line: &str| {
        // The effort cell, "+0.12/+0.10 UNIT", comes before the trace.
        let words: Vec<&str> = line.split_whitespace().collect();
        let at = words
            .iter()
            .position(|w| w.contains('/') && w.starts_with(['+', '-']))
            .unwrap_or_else(|| panic!("no effort in {line}"));
        words[at + 1].to_string()
    };
    assert_eq!(unit(&lines[0]), "N·m", "{lines:?}");
    assert_eq!(unit(&lines[1]), "N", "{lines:?}");
    common::interrupt(child);
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

#[test]
fn top_refuses_a_silly_interval() {
    let sb = Sandbox::new("topbad");
    let out = sb.run(&["top", "--interval", "0"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--interval must be at least 0.05 s"));
}

/// `tonus top` in a real 120-column terminal (tmux, as a person would see
/// it): every trainer's row on one line, the torque column on it.
#[test]
fn top_fits_a_120_column_terminal() {
    let tmux = Path::new("/usr/bin/tmux");
    assert!(
        tmux.exists() || which("tmux"),
        "tmux is needed for this test: scripts/setup-tools installs it"
    );
    let sb = Sandbox::new("tmux");
    let session = sb.write(
        "s.toml",
        &elbow_session(
            "realtime",
            "name = \"lead-pipe\"\nupdrs = 2",
            &common::examiner(20),
        ),
    );
    let child = sb.spawn_run(&session, 60, &[]);
    common::wait_for_trainer(&sb, "elbow-1", 3);
    let server = format!("tonus-{}", sb.namespace);
    let tmux = |args: &[&str]| {
        Command::new("tmux")
            .args(["-L", &server, "-f", "/dev/null"])
            .args(args)
            .output()
            .unwrap()
    };
    let command = format!(
        "TONUS_NAMESPACE={} {} top --only {} --interval 0.25",
        sb.namespace,
        env!("CARGO_BIN_EXE_tonus"),
        sb.namespace
    );
    let out = tmux(&["new-session", "-d", "-x", "120", "-y", "20", &command]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The screen as soon as top has drawn the trainer's row (a loaded
    // machine takes longer to start it; nothing here is timed).
    let started = std::time::Instant::now();
    let screen = loop {
        let screen = String::from_utf8_lossy(&tmux(&["capture-pane", "-p"]).stdout).to_string();
        if screen
            .lines()
            .any(|l| l.contains("elbow-1") && l.trim_end().ends_with("N·m"))
            || started.elapsed() > Duration::from_secs(30)
        {
            break screen;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    let _ = tmux(&["kill-server"]);
    common::interrupt(child);
    let header = screen
        .lines()
        .find(|l| l.contains("trainer"))
        .unwrap_or_else(|| panic!("no header:\n{screen}"));
    assert!(
        header.contains("des/est effort"),
        "header wrapped:\n{screen}"
    );
    let row = screen
        .lines()
        .find(|l| l.contains("elbow-1"))
        .unwrap_or_else(|| panic!("no row:\n{screen}"));
    // The row holds the behaviour and, at its end, the torque now in N·m.
    assert!(row.contains("lead-pipe (UPDRS 2)"), "{screen}");
    let mut end = row.trim_end().rsplit(' ');
    assert_eq!(end.next(), Some("N·m"), "row wrapped:\n{screen}");
    assert!(end.next().unwrap().contains('/'), "row wrapped:\n{screen}");
    assert!(screen.lines().all(|l| l.chars().count() <= 120), "{screen}");
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

fn which(tool: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {tool}")])
        .output()
        .is_ok_and(|o| o.status.success())
}
