//! A recording never destroys a file (issue: hostile input, second round):
//! `record` or `--record` naming an existing file that is not a recording
//! (another session, the run's own session or profile, any file) is
//! refused by `check` and by `run`, and the file is left as it was; an
//! earlier recording is replaced only when asked (`--overwrite`,
//! `record_overwrite`); `{session}`, `{trainer}` and `{time}` name a new file.

mod common;

use common::*;

fn session_recording_to(sb: &Sandbox, name: &str, record: &str, extra: &str) -> std::path::PathBuf {
    let text = elbow_session("lockstep", "name = \"virtual-spring\"", EXAMINER).replace(
        "clock = \"lockstep\"",
        &format!("clock = \"lockstep\"\nrecord = {record:?}\n{extra}"),
    );
    sb.write(name, &text)
}

fn refused(out: &std::process::Output, says: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "accepted: {stderr}");
    assert!(stderr.contains(says), "{says}: {stderr}");
}

#[test]
fn a_file_that_is_not_a_recording_is_never_replaced() {
    let sb = Sandbox::new("rectarget");
    let victim = sb.write("victim.toml", "[important]\nkeep = true\n");
    let passwd = sb.write("passwd", "root:x:0:0:root:/root:/bin/bash\n");
    let cases = [
        ("victim.toml", "not an MCAP recording"),
        (passwd.to_str().unwrap(), "not an MCAP recording"),
        ("self.toml", "a file of this run"),
    ];
    for (record, says) in cases {
        let session = session_recording_to(&sb, "self.toml", record, "");
        let before = std::fs::read(&session).unwrap();
        let path = session.to_str().unwrap();
        refused(&sb.run(&["check", path]), says);
        refused(&sb.run(&["run", path, "--duration", "0.2"]), says);
        // --overwrite replaces recordings only.
        refused(
            &sb.run(&["run", path, "--duration", "0.2", "--overwrite"]),
            says,
        );
        assert_eq!(std::fs::read(&session).unwrap(), before, "{record}");
    }
    assert_eq!(
        std::fs::read_to_string(&victim).unwrap(),
        "[important]\nkeep = true\n"
    );
    assert!(
        std::fs::read_to_string(&passwd)
            .unwrap()
            .starts_with("root:x:0:0")
    );
    // --record naming the session or its profile, or a folder's device file.
    let session = session_recording_to(&sb, "plain.toml", "plain.mcap", "");
    let profile = elbow_profile();
    let profile_before = std::fs::read(&profile).unwrap();
    for target in [session.to_str().unwrap(), profile.to_str().unwrap()] {
        let out = sb.run(&[
            "run",
            session.to_str().unwrap(),
            "--record",
            target,
            "--overwrite",
        ]);
        refused(&out, "a file of this run");
    }
    refused(
        &sb.run(&[
            "run",
            session.to_str().unwrap(),
            "--record",
            "/dev/null",
            "--overwrite",
        ]),
        "not a regular file",
    );
    assert_eq!(std::fs::read(&profile).unwrap(), profile_before);
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

#[test]
fn an_earlier_recording_is_replaced_only_when_asked() {
    let sb = Sandbox::new("recover");
    let session = session_recording_to(&sb, "s.toml", "run.mcap", "");
    let path = session.to_str().unwrap();
    let rec = sb.dir.join("run.mcap");
    json(&sb.run(&["run", path, "--duration", "0.5", "--json"]));
    let first = std::fs::read(&rec).unwrap();
    assert!(first.starts_with(b"\x89MCAP0\r\n"));
    // Again: refused, by check and by run, the recording left whole.
    refused(
        &sb.run(&["check", path]),
        "exists; to replace it give --overwrite",
    );
    refused(&sb.run(&["run", path, "--duration", "0.5"]), "--overwrite");
    assert_eq!(std::fs::read(&rec).unwrap(), first);
    // Asked on the command line: replaced by a new recording (a longer one).
    json(&sb.run(&["run", path, "--duration", "1", "--json", "--overwrite"]));
    let second = std::fs::read(&rec).unwrap();
    assert!(second.starts_with(b"\x89MCAP0\r\n") && second != first);
    // Asked by the session.
    let asked = session_recording_to(&sb, "s2.toml", "run.mcap", "record_overwrite = true");
    let out = sb.run(&["check", asked.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    json(&sb.run(&[
        "run",
        asked.to_str().unwrap(),
        "--duration",
        "0.5",
        "--json",
    ]));
    assert_ne!(std::fs::read(&rec).unwrap(), second);
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

#[test]
fn session_trainer_and_time_name_a_new_file() {
    let sb = Sandbox::new("recname");
    let session = session_recording_to(&sb, "s.toml", "{session}-{trainer}-{time}.mcap", "");
    let s = json(&sb.run(&[
        "run",
        session.to_str().unwrap(),
        "--duration",
        "0.5",
        "--json",
    ]));
    let written = s["trainers"][0]["recorder"]["path"]
        .as_str()
        .unwrap()
        .to_string();
    let name = std::path::Path::new(&written)
        .file_name()
        .unwrap()
        .to_string_lossy()
        .to_string();
    // test-elbow-1-YYYYMMDD-HHMMSS.mcap
    assert!(name.starts_with("test-elbow-1-"), "{name}");
    let stamp = name
        .trim_start_matches("test-elbow-1-")
        .trim_end_matches(".mcap");
    assert_eq!(stamp.len(), 15, "{name}");
    assert!(stamp.chars().enumerate().all(|(i, c)| if i == 8 {
        c == '-'
    } else {
        c.is_ascii_digit()
    }));
    assert!(std::path::Path::new(&written).exists());
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// `tonus plot` reads only regular files: a device that never ends
/// (`/dev/zero`) is refused at once, where it used to hang.
#[test]
fn plot_refuses_a_file_that_is_not_regular() {
    let sb = Sandbox::new("plotdev");
    let out = run_bounded(
        {
            let mut c = sb.tonus();
            c.args(["plot", "/dev/zero", "-o"])
                .arg(sb.dir.join("x.png"));
            c
        },
        std::time::Duration::from_secs(30),
        "tonus plot /dev/zero",
    );
    refused(&out, "/dev/zero is not a regular file");
    assert!(!sb.dir.join("x.png").exists());
}
