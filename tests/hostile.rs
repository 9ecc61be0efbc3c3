//! Hostile input and a shared host (each defect found by fuzzing `check`
//! and `run`, with the test that now fails without its fix): no session
//! removes another's shared memory, no check runs code from a library off
//! the plugin search path, no blown-up run reports success, `check` refuses
//! what `run` would, and refusals name the line and the key.

mod common;

use common::{
    EXAMINER, Sandbox, assert_short_numbers, compile_c, elbow_session, examiner, json, sha256sum,
    stderr,
};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// `tonus check FILE` in the sandbox: (accepted, stderr).
fn check(sb: &Sandbox, file: &Path) -> (bool, String) {
    let out = sb.run(&["check", file.to_str().unwrap()]);
    (out.status.success(), stderr(&out))
}

fn sigint(child: &std::process::Child) {
    // SAFETY: a signal to our own child.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGINT);
    }
}

fn files_starting_with(prefix: &str) -> Vec<String> {
    common::shm_files_with_prefix(prefix)
}

/// Defect 1: `tonus --namespace A_elbow-1_ run`, then `tonus --namespace A_
/// run --lockstep`: the second removed all of the first's shared memory
/// (cleanup by name prefix, and `A_` + `elbow-1_` was the first's prefix).
#[test]
fn sessions_whose_namespaces_prefix_each_other_run_side_by_side() {
    let sb = Sandbox::new("pfx");
    let long = format!("{}elbow-1_", sb.namespace);
    let session = sb.write(
        "s.toml",
        &elbow_session("realtime", "name = \"lead-pipe\"", &examiner(50)),
    );
    let first = Command::new(env!("CARGO_BIN_EXE_tonus"))
        .env("TONUS_NAMESPACE", &long)
        .args([
            "run",
            session.to_str().unwrap(),
            "--duration",
            "60",
            "--json",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Up: its status answers.
    let status = |base: &str| {
        Command::new(env!("CARGO_BIN_EXE_tonus"))
            .env("TONUS_NAMESPACE", base)
            .args(["status", "--json"])
            .output()
            .unwrap()
    };
    let started = Instant::now();
    loop {
        let out = status(&long);
        if out.status.success() {
            let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
            if v["trainers"][0]["state"] == "active" {
                break;
            }
        }
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "first session not up"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    // A client's connection files come and go with it (`status` just made
    // and removed one); the services, their data and the nodes stay.
    let lasting = |files: Vec<String>| -> Vec<String> {
        files
            .into_iter()
            .filter(|f| !f.ends_with(".connection"))
            .collect()
    };
    // The long session's files: its trainer's and its host namespace's.
    let of_long = || -> Vec<String> {
        let mut files = Vec::new();
        for ns in [
            tonus_ipc::Namespace::trainer(&long, "elbow-1").unwrap(),
            tonus_ipc::Namespace::host(&long).unwrap(),
        ] {
            files.extend(files_starting_with(ns.prefix()));
        }
        files
    };
    let before = lasting(of_long());
    assert!(!before.is_empty());

    // The short namespace runs a whole session and cleans up after itself.
    let short = json(&sb.run(&[
        "run",
        session.to_str().unwrap(),
        "--lockstep",
        "--duration",
        "0.5",
        "--json",
    ]));
    assert!(short["shm_files_removed"].as_u64().unwrap() > 0, "{short}");
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());

    // The long one's files are all still there and it still answers.
    let after = lasting(of_long());
    let lost: Vec<&String> = before.iter().filter(|f| !after.contains(f)).collect();
    assert!(
        lost.is_empty(),
        "files removed by the other session: {lost:?}"
    );
    let out = status(&long);
    assert!(out.status.success(), "{}", stderr(&out));

    sigint(&first);
    let out = first.wait_with_output().unwrap();
    let v: serde_json::Value =
        serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {}", stderr(&out)));
    assert!(
        v["ended"].as_str().unwrap().contains("stopped by signal"),
        "{v}"
    );
    assert!(v["cycles"].as_u64().unwrap() > 0, "{v}");
    assert!(of_long().is_empty(), "{:?}", of_long());
}

/// A namespace that could be read two ways is refused before anything starts.
#[test]
fn a_namespace_with_a_dot_is_refused() {
    let sb = Sandbox::new("nsdot");
    let out = sb
        .tonus()
        .env("TONUS_NAMESPACE", "lab.2")
        .args(["status"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("letters, digits, '_' or '-'"),
        "{}",
        stderr(&out)
    );
}

/// Defect 2: a session naming any shared library by path had it loaded by
/// `tonus check` (its constructor ran) before it was refused.
#[test]
fn check_loads_no_library_off_the_plugin_search_path() {
    let sb = Sandbox::new("dlopen");
    let outside = sb.dir.join("outside");
    std::fs::create_dir_all(&outside).unwrap();
    let lib = compile_c("constructor", &outside, &[]);
    let marker = sb.dir.join("constructor-ran");
    let session = sb.write(
        "s.toml",
        &elbow_session("lockstep", "name = \"outside/libconstructor.so\"", EXAMINER),
    );
    let out = sb
        .tonus()
        .env("TONUS_TEST_MARKER", &marker)
        .args(["check", session.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(err.contains("not on the plugin search path"), "{err}");
    assert!(err.contains("s.toml:") && err.contains("name"), "{err}");
    assert!(!marker.exists(), "the library's constructor ran");

    // Declared by the session, the folder is trusted: it loads (and is then
    // refused for what it is).
    let declared = sb.write(
        "declared.toml",
        &elbow_session("lockstep", "name = \"outside/libconstructor.so\"", EXAMINER)
            .replace("[session]\n", "[session]\nplugin_dirs = [\"outside\"]\n"),
    );
    let out = sb
        .tonus()
        .env("TONUS_TEST_MARKER", &marker)
        .args(["check", declared.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        stderr(&out).contains("not a tonus plugin"),
        "{}",
        stderr(&out)
    );
    assert!(marker.exists(), "loaded from a declared folder");
    let _ = std::fs::remove_file(&marker);

    // A pin that does not match is refused before anything of it runs.
    let pinned = sb.write(
        "pinned.toml",
        &elbow_session(
            "lockstep",
            &format!(
                "name = \"outside/libconstructor.so\"\nsha256 = \"{}\"",
                "0".repeat(64)
            ),
            EXAMINER,
        )
        .replace("[session]\n", "[session]\nplugin_dirs = [\"outside\"]\n"),
    );
    let out = sb
        .tonus()
        .env("TONUS_TEST_MARKER", &marker)
        .args(["check", pinned.to_str().unwrap()])
        .output()
        .unwrap();
    let err = stderr(&out);
    assert!(!out.status.success());
    assert!(
        err.contains("refused before loading") && err.contains("sha256"),
        "{err}"
    );
    assert!(!marker.exists(), "a mismatched pin ran the library");
    drop(lib);
}

/// Defect 2: plugin paths resolve against the session file (`name =
/// "my.so"` was valid from one directory and missing from another), and a
/// pin by sha256 runs.
#[test]
fn plugin_paths_resolve_against_the_session_file_and_pins_hold() {
    let sb = Sandbox::new("pinrun");
    let plugins = sb.dir.join("plugins");
    std::fs::create_dir_all(&plugins).unwrap();
    let lib = compile_c("damper", &plugins, &[]);
    let digest = sha256sum(&lib);
    let text = elbow_session(
        "lockstep",
        &format!(
            "name = \"plugins/libdamper.so\"\nsha256 = \"{digest}\"\ndamping_nms_per_rad = 1.0"
        ),
        EXAMINER,
    )
    .replace("[session]\n", "[session]\nplugin_dirs = [\"plugins\"]\n");
    let session = sb.write("s.toml", &text);
    // From a working directory where the relative path means nothing.
    let out = sb
        .tonus()
        .env_remove("TONUS_PLUGIN_PATH")
        .current_dir("/")
        .args([
            "run",
            session.to_str().unwrap(),
            "--duration",
            "0.3",
            "--json",
        ])
        .output()
        .unwrap();
    let v = json(&out);
    assert_eq!(v["trainers"][0]["behaviour_host"]["faults"], 0, "{v}");
    // The pin is checked again on every load: a swap to a changed file fails.
    std::fs::write(&lib, b"\x7fELF not the same file").unwrap();
    let (ok, err) = check(&sb, &session);
    assert!(!ok && err.contains("refused before loading"), "{err}");

    // A profile may declare the folder too, relative to the profile file.
    let restored = compile_c("damper", &plugins, &[]);
    let profile = std::fs::read_to_string(common::elbow_profile()).unwrap();
    let own = sb.write(
        "own-profile.toml",
        &profile.replacen("[device]\n", "[device]\nplugin_dirs = [\"plugins\"]\n", 1),
    );
    let text = elbow_session(
        "lockstep",
        "name = \"plugins/libdamper.so\"\ndamping_nms_per_rad = 1.0",
        EXAMINER,
    )
    .replace(
        &common::elbow_profile().display().to_string(),
        &own.display().to_string(),
    );
    let by_profile = sb.write("by-profile.toml", &text);
    let out = sb
        .tonus()
        .env_remove("TONUS_PLUGIN_PATH")
        .args(["check", by_profile.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    drop(restored);
    assert!(sb.shm_files().is_empty());
}

/// Defect 3: with an examiner stiffness of 1e12 the run said "session
/// complete", exit 0, an elbow at 5.8e285 degrees and no RMSE.
#[test]
fn a_diverged_simulation_latches_a_fault_and_fails_the_run() {
    let sb = Sandbox::new("diverge");
    let profile = std::fs::read_to_string(common::elbow_profile()).unwrap();
    let stops = sb.write(
        "stops.toml",
        &profile.replace(
            "stop_stiffness_nm_per_rad = 2000.0",
            "stop_stiffness_nm_per_rad = 1e308",
        ),
    );
    let cases = [
        (
            "examiner",
            elbow_session(
                "lockstep",
                "name = \"spasticity\"",
                &EXAMINER.replace(
                    "repetitions = 2\n",
                    "repetitions = 2\nstiffness_nm_per_rad = 1e12\n",
                ),
            ),
        ),
        (
            "stops",
            elbow_session("lockstep", "name = \"spasticity\"", EXAMINER).replace(
                &common::elbow_profile().display().to_string(),
                &stops.display().to_string(),
            ),
        ),
    ];
    for (what, text) in cases {
        let session = sb.write(&format!("{what}-session.toml"), &text);
        let (ok, err) = check(&sb, &session);
        assert!(ok, "{what}: {err}");
        let out = sb.run(&[
            "run",
            session.to_str().unwrap(),
            "--duration",
            "1",
            "--json",
        ]);
        assert!(
            !out.status.success(),
            "{what}: a diverged run reported success"
        );
        let err = stderr(&out);
        assert!(err.contains("device fault"), "{what}: {err}");
        // The report stays readable, and says what happened.
        let v: serde_json::Value =
            serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{what}: {e}: {err}"));
        let fault = &v["trainers"][0]["driver"]["device_fault"];
        assert!(fault["cycle"].as_u64().is_some(), "{what}: {v}");
        assert!(v["ended"].as_str().unwrap().contains("device fault"), "{v}");
        let incidents = v["incidents"].as_array().unwrap();
        assert!(
            incidents.iter().any(|i| i["role"] == "driver"
                && i["what"]
                    .as_str()
                    .unwrap()
                    .contains("device fault in cycle")),
            "{what}: {v}"
        );
        // The range the joints covered holds only real states (none, when
        // the very first state was impossible).
        for j in v["trainers"][0]["driver"]["joints"].as_array().unwrap() {
            for k in ["position_min", "position_max"] {
                let x = j[k].as_f64();
                assert!(x.is_none_or(|x| x.abs() < 10.0), "{what}: {j}");
                assert!(x.is_some() || fault["cycle"] == 0, "{what}: {j}");
            }
        }
        assert!(sb.shm_files().is_empty(), "{what}: {:?}", sb.shm_files());
    }
}

/// Defect 3 on the exoskeleton: a link offset of 1e308 m made every state
/// impossible from the first; the output never came on.
#[test]
fn an_impossible_exoskeleton_never_turns_its_output_on() {
    let sb = Sandbox::new("nesmdiv");
    let profile = std::fs::read_to_string(common::root().join("profiles/nesm-gamma.toml")).unwrap();
    let broken = sb.write(
        "nesm.toml",
        &profile.replacen("a_m = 0.0", "a_m = 1e308", 1),
    );
    let session = sb.write(
        "s.toml",
        &format!(
            "[session]\nname = \"x\"\n\n[[trainer]]\nid = \"nesm\"\nprofile = \"{}\"\n\n[trainer.behaviour]\nname = \"transparency\"\n\n[trainer.operator]\nkind = \"metronome\"\n",
            broken.display()
        ),
    );
    let out = sb.run(&[
        "run",
        session.to_str().unwrap(),
        "--lockstep",
        "--duration",
        "0.5",
        "--json",
    ]);
    assert!(!out.status.success(), "exit 0");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let d = &v["trainers"][0]["driver"];
    assert!(
        d["device_fault"]["what"]
            .as_str()
            .unwrap()
            .contains("more than"),
        "{d}"
    );
    for j in d["joints"].as_array().unwrap() {
        assert_eq!(j["effort_peak"], 0.0, "{j}");
    }
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// Defect 11: a recorder that cannot write its file fails the start, and
/// the namespaces it and the supervisor opened leave nothing behind.
#[test]
fn a_recorder_that_fails_leaves_nothing_in_shared_memory() {
    let sb = Sandbox::new("recfail");
    let session = sb.write(
        "s.toml",
        &elbow_session("lockstep", "name = \"safe\"", EXAMINER),
    );
    let out = sb.run(&[
        "run",
        session.to_str().unwrap(),
        "--record",
        "/proc/tonus.mcap",
    ]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("recorder"), "{}", stderr(&out));
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// Defects 5, 6 and 9: what `run` would refuse, `check` refuses, with the line.
#[test]
fn check_refuses_what_run_would() {
    let sb = Sandbox::new("chk");
    let base = elbow_session("lockstep", "name = \"safe\"", EXAMINER);
    let trainer = base[base.find("[[trainer]]").unwrap()..].to_string();
    let seventy: String = (0..70)
        .map(|i| trainer.replace("id = \"elbow-1\"", &format!("id = \"t{i}\"")))
        .collect();
    let cases: Vec<(&str, String, &str, &str)> = vec![
        (
            "seventy",
            format!("[session]\nname = \"x\"\nclock = \"lockstep\"\n\n{seventy}"),
            "at most 64 trainers",
            "seventy.toml:",
        ),
        (
            "host",
            base.replace("id = \"elbow-1\"", "id = \"host\""),
            "reserved",
            "host.toml:",
        ),
        (
            "record-empty",
            base.replace("[session]\n", "[session]\nrecord = \"\"\n"),
            "names no file",
            "record-empty.toml:2:",
        ),
        (
            "record-nowhere",
            base.replace("[session]\n", "[session]\nrecord = \"missing/run.mcap\"\n"),
            "does not exist",
            "record-nowhere.toml:2:",
        ),
        (
            "single-brackets",
            base.replace("[[trainer]]", "[trainer]"),
            "write [[trainer]]",
            "single-brackets.toml:",
        ),
        (
            "joints-none",
            base.replace("name = \"safe\"", "name = \"lead-pipe\"\njoints = []"),
            "names no joint",
            "joints-none.toml:",
        ),
        (
            "joints-twice",
            base.replace(
                "name = \"safe\"",
                "name = \"lead-pipe\"\njoints = [\"elbow\", \"elbow\"]",
            ),
            "twice",
            "joints-twice.toml:",
        ),
    ];
    for (name, text, needle, location) in cases {
        let file = sb.write(&format!("{name}.toml"), &text);
        let (ok, err) = check(&sb, &file);
        assert!(!ok, "{name}: accepted");
        assert!(
            err.contains(needle) && err.contains(location),
            "{name}: {err}"
        );
    }
    // A profile that is a session says which line named it.
    let named = sb.write(
        "names-session.toml",
        &base.replace(&common::elbow_profile().display().to_string(), "host.toml"),
    );
    let (ok, err) = check(&sb, &named);
    assert!(
        !ok && err.contains("names-session.toml:") && err.contains("is a session file"),
        "{err}"
    );

    // An empty file, bytes that are not UTF-8, a FIFO (which blocked forever).
    let empty = sb.write("empty.toml", "\n");
    let (ok, err) = check(&sb, &empty);
    assert!(!ok && err.contains("the file is empty"), "{err}");
    let garbage = sb.dir.join("garbage.toml");
    std::fs::write(&garbage, b"[session]\nname = \"\xff\xfe\"\n").unwrap();
    let (ok, err) = check(&sb, &garbage);
    assert!(!ok && err.contains("byte offset 18"), "{err}");
    let fifo = sb.dir.join("fifo.toml");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: a valid C path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let mut cmd = sb.tonus();
    cmd.args(["check", fifo.to_str().unwrap()]);
    let out = common::run_bounded(cmd, Duration::from_secs(20), "check of a FIFO");
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(err.contains("not a regular file"), "{err}");

    // `--record` into a missing folder is refused before anything starts.
    let ok = sb.write("ok.toml", &base);
    let out = sb.run(&[
        "run",
        ok.to_str().unwrap(),
        "--record",
        "/nonexistent-dir/x.mcap",
    ]);
    assert!(
        !out.status.success() && stderr(&out).contains("does not exist"),
        "{}",
        stderr(&out)
    );
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// Defect 4: the NESM operator took NaN, infinite, zero and negative values.
#[test]
fn the_nesm_operator_refuses_impossible_values() {
    let sb = Sandbox::new("nesmop");
    let profile = common::root().join("profiles/nesm-gamma.toml");
    let session = |operator: &str| {
        format!(
            "[session]\nname = \"x\"\nclock = \"lockstep\"\n\n[[trainer]]\nid = \"nesm\"\nprofile = \"{}\"\n\n[trainer.behaviour]\nname = \"transparency\"\n\n[trainer.operator]\n{operator}\n",
            profile.display()
        )
    };
    for (operator, key) in [
        ("kind = \"locked\"\nduration_s = -5.0", "duration_s"),
        ("kind = \"locked\"\nduration_s = inf", "duration_s"),
        (
            "kind = \"locked\"\npose_deg = [nan, 40.0, -20.0, -60.0]",
            "pose_deg[0]",
        ),
        ("kind = \"metronome\"\namplitude_deg = 0.0", "amplitude_deg"),
        ("kind = \"metronome\"\ncentre_deg = nan", "centre_deg"),
        (
            "kind = \"metronome\"\nfrequencies_hz = [1.0, -2.0]",
            "frequencies_hz[1]",
        ),
        (
            "kind = \"metronome\"\nfrequencies_hz = []",
            "frequencies_hz",
        ),
        ("kind = \"circle\"\nradius_m = -0.1", "radius_m"),
    ] {
        let file = sb.write("s.toml", &session(operator));
        let (ok, err) = check(&sb, &file);
        assert!(!ok, "accepted: {operator}");
        assert!(
            err.contains("s.toml:1") && err.contains(key),
            "{operator}: {err}"
        );
    }
}

/// Defects 7, 8 and 10: the key the user wrote, with its line; numbers
/// with at most six significant digits; advice that fits.
#[test]
fn refusals_name_the_key_written_with_short_numbers() {
    let sb = Sandbox::new("msg");
    // A linear joint's parameter written in linear units, out of range.
    let mr = common::mr_sea_profile();
    let text = format!(
        "[session]\nname = \"x\"\nclock = \"lockstep\"\n\n[[trainer]]\nid = \"mr\"\nprofile = \"{}\"\n\n[trainer.behaviour]\nname = \"virtual-spring\"\nstiffness_n_per_m = 1e12\n",
        mr.display()
    );
    let (ok, err) = check(&sb, &sb.write("linear.toml", &text));
    assert!(!ok);
    assert!(
        err.contains("linear.toml:11:") && err.contains("stiffness_n_per_m"),
        "{err}"
    );
    // A value of the wrong type points at its own line, not `name`'s.
    let text = elbow_session("lockstep", "name = \"spasticity\"\nmuscle = true", EXAMINER);
    let line = text.lines().position(|l| l.starts_with("muscle")).unwrap() + 1;
    let (ok, err) = check(&sb, &sb.write("muscle.toml", &text));
    assert!(
        !ok && err.contains(&format!("muscle.toml:{line}:")) && err.contains("muscle"),
        "{err}"
    );
    // A tiny rate: short numbers.
    let profile = std::fs::read_to_string(common::elbow_profile()).unwrap();
    let (ok, err) = check(
        &sb,
        &sb.write(
            "rate.toml",
            &profile.replace("rate_hz = 1000", "rate_hz = 1e-300"),
        ),
    );
    assert!(!ok, "accepted a 1e-300 Hz loop");
    let dir = sb.dir.display().to_string();
    assert_short_numbers(&err.replace(&dir, "DIR"));
    // A huge pole frequency on the NESM: what is out of range, not "too slow".
    let nesm = std::fs::read_to_string(common::root().join("profiles/nesm-gamma.toml")).unwrap();
    let line = nesm
        .lines()
        .find(|l| l.starts_with("pole_pair_hz"))
        .unwrap();
    let (ok, err) = check(
        &sb,
        &sb.write("poles.toml", &nesm.replace(line, "pole_pair_hz = 1e308")),
    );
    assert!(
        !ok && err.contains("out of range") && !err.contains("inf Hz"),
        "{err}"
    );
    assert_short_numbers(&err.replace(&dir, "DIR"));
}

/// Defect 9: `status --json` answers in JSON, also when no session runs.
#[test]
fn status_json_reports_its_error_as_json() {
    let sb = Sandbox::new("stjson");
    let out = sb.run(&["status", "--json"]);
    assert!(!out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)));
    assert!(v["error"].as_str().unwrap().contains(&sb.namespace), "{v}");
}

/// Defect 12: `tonus bench swap` never came up (its own node sat in the
/// trainer's namespace before the supervisor checked it); run as a user would.
#[test]
fn bench_swap_runs_as_a_user_would() {
    let sb = Sandbox::new("bswap");
    let out = sb.run(&["bench", "swap", "--swaps", "20", "--json"]);
    let v = json(&out);
    assert_eq!(v["swaps"], 20, "{v}");
    assert_eq!(v["failed"], 0, "{v}");
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// Defect 14: the binary baked its build-time checkout into the default
/// session, the benches and `new-plugin`. A copy, run from elsewhere, finds
/// its own profiles (shipped inside it) and the plugins beside it.
#[test]
fn a_copied_binary_works_from_any_directory() {
    let sb = Sandbox::new("copy");
    let bin = sb.dir.join("install/bin");
    std::fs::create_dir_all(&bin).unwrap();
    let exe = bin.join("tonus");
    std::fs::copy(env!("CARGO_BIN_EXE_tonus"), &exe).unwrap();
    let built = Path::new(env!("CARGO_BIN_EXE_tonus")).parent().unwrap();
    for name in ["spasticity", "lead-pipe"] {
        let file = tonus_plugin_host::library_file_name(name);
        std::fs::copy(built.join(&file), bin.join(&file)).unwrap();
    }
    let elsewhere = sb.dir.join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    let tonus = || {
        let mut c = Command::new(&exe);
        c.current_dir(&elsewhere)
            .env("TONUS_NAMESPACE", &sb.namespace)
            .env_remove("TONUS_PLUGIN_PATH")
            .env_remove("TONUS_PROFILES");
        c
    };
    let v = json(
        &tonus()
            .args(["run", "--lockstep", "--duration", "0.5", "--json"])
            .output()
            .unwrap(),
    );
    assert_eq!(v["session"], "demo", "{v}");
    assert_eq!(v["trainers"][0]["driver"]["cycles"], 500, "{v}");

    // new-plugin, from a copy of a checkout: into that copy, against its ABI.
    let copy = sb.dir.join("checkout-copy");
    std::fs::create_dir_all(copy.join("runtime/plugin")).unwrap();
    std::fs::write(copy.join("Cargo.toml"), "[workspace]\n").unwrap();
    std::fs::write(copy.join("runtime/plugin/Cargo.toml"), "[package]\n").unwrap();
    let out = tonus()
        .current_dir(&copy)
        .args(["new-plugin", "clonus"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let manifest = std::fs::read_to_string(copy.join("plugins/clonus/Cargo.toml")).unwrap();
    assert!(
        manifest.contains("path = \"../../runtime/plugin\""),
        "{manifest}"
    );
    // Outside any checkout, it says what it needs.
    let out = tonus().args(["new-plugin", "clonus"]).output().unwrap();
    assert!(
        !out.status.success() && stderr(&out).contains("no tonus checkout"),
        "{}",
        stderr(&out)
    );
    assert!(sb.shm_files().is_empty());
}

/// Defect 15: `tonus status` names the behaviour and what was chosen, not
/// the plugin's file.
#[test]
fn status_shows_the_behaviour_as_a_person_reads_it() {
    let sb = Sandbox::new("stname");
    let session = sb.write(
        "s.toml",
        &elbow_session(
            "realtime",
            "name = \"spasticity\"\nmuscle = \"biceps\"\nmas = \"1+\"",
            &examiner(50),
        ),
    );
    let mut child = sb.spawn_run(&session, 30, &[]);
    common::wait_for_trainer(&sb, "elbow-1", 3);
    let started = Instant::now();
    let behaviour = loop {
        let out = sb.run(&["status", "--json"]);
        if out.status.success() {
            let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
            let b = v["trainers"][0]["behaviour"]
                .as_str()
                .unwrap_or("")
                .to_string();
            if !b.is_empty() {
                break b;
            }
        }
        assert!(started.elapsed() < Duration::from_secs(10));
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_eq!(behaviour, "spasticity (biceps, MAS 1+)");
    // A swap to a library off the trainer's plugin search path is refused
    // by its behaviour host, and the loop runs on with what it had.
    let outside = sb.dir.join("outside");
    std::fs::create_dir_all(&outside).unwrap();
    let lib = compile_c("damper", &outside, &[]);
    let out = sb.run(&[
        "swap",
        "--trainer",
        "elbow-1",
        lib.to_str().unwrap(),
        "--json",
    ]);
    assert!(!out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["status"], "refused", "{v}");
    assert!(
        v["message"]
            .as_str()
            .unwrap()
            .contains("not on the plugin search path"),
        "{v}"
    );
    sigint(&child);
    let _ = child.wait();
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// Seconds and rates from the command line are refused when they are not
/// finite or beyond what any option needs (they used to panic in
/// `Duration::from_secs_f64`, exit 101, or end at once with exit 0), and a
/// session's `step_budget_us` beyond the hang bound is refused by `check`
/// and `run` at its line (the behaviour host panicked in a restart loop).
#[test]
fn seconds_and_rates_out_of_range_are_refused_and_never_panic() {
    let sb = Sandbox::new("seconds");
    let cases: &[&[&str]] = &[
        &["swap", "--trainer", "x", "spasticity", "--timeout", "nan"],
        &["bench", "loop", "--duration", "1e308"],
        &["run", "--duration", "inf"],
        &["can", "dump", "--bus", "sim:q", "--seconds", "nan"],
        &["can", "probe", "--bus", "sim:q", "--seconds", "1e308"],
        &[
            "protocol",
            "classification",
            "--trainer",
            "x",
            "--trial-s=-1",
        ],
        &["bench", "soak", "--minutes", "1e308"],
        &["bench", "station", "--seconds", "NaN"],
        &["can", "dump", "--bus", "sim:x", "--seconds", "1e-320"],
        &["serve", "--zenoh-rate-hz", "1e-320"],
    ];
    for args in cases {
        let out = sb.run(args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains("a number of seconds, from 0.001 to 1000000")
                || err.contains("a number of minutes, from")
                || err.contains("from 1 to 1000 Hz"),
            "{args:?}: {err}"
        );
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
    // `top` says its own range (0.05 s and more).
    let out = sb.run(&["top", "--interval", "1e308"]);
    let err = stderr(&out);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("--interval must be at least 0.05 s and at most 1000000 s"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    let session = sb.write(
        "budget.toml",
        &elbow_session("lockstep", "name = \"virtual-spring\"", EXAMINER).replace(
            "clock = \"lockstep\"",
            "clock = \"lockstep\"\nstep_budget_us = 1e308",
        ),
    );
    let (ok, err) = check(&sb, &session);
    assert!(!ok);
    assert!(
        err.contains("budget.toml:4")
            && err.contains("step_budget_us")
            && err.contains("at most 100000"),
        "{err}"
    );
    let out = sb.run(&["run", session.to_str().unwrap()]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("step_budget_us") && !err.contains("panicked"),
        "{err}"
    );
}
