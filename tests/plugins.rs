//! Behaviour plugins through the real host: a C plugin, every refusal, every
//! plugin fault, swaps among the 15 conditions, reload of a rebuilt file, and
//! the new-plugin template.

mod common;

use common::{EXAMINER, Sandbox, compile_c, elbow_session, examiner, json, stderr};
use std::time::{Duration, Instant};
use tonus_ipc::{Namespace, topics};
use tonus_messages::read_str;

/// An instance of the C damper fixture with `damping` N·m·s/rad.
fn damper(
    lib: &std::sync::Arc<tonus_plugin_host::Library>,
    damping: f64,
) -> tonus_plugin_host::Instance {
    let values = lib
        .info()
        .resolve(&[(
            "damping_nms_per_rad".into(),
            tonus_plugin::Value::Number(damping),
        )])
        .unwrap();
    lib.instantiate(&values).unwrap()
}

/// One step at joint velocity `velocity`; the torque it returns (the step
/// must succeed).
fn step_at(instance: &mut tonus_plugin_host::Instance, velocity: f64) -> f64 {
    let mut input = tonus_plugin::Input {
        joints: 1,
        dt_s: 1e-3,
        ..Default::default()
    };
    input.joint[0].velocity = velocity;
    let mut out = tonus_plugin::Output::default();
    assert_eq!(instance.step(&input, &mut out), 0);
    out.torque[0]
}

#[test]
fn a_c_plugin_runs_through_the_same_host() {
    let sb = Sandbox::new("cplug");
    let lib = compile_c("damper", &sb.dir, &[]);

    // The host's own loader reads it: declaration and step.
    let loaded =
        tonus_plugin_host::Library::open(&tonus_plugin_host::given(lib.clone()), None).unwrap();
    assert_eq!(loaded.info().name, "c-damper");
    assert_eq!(loaded.info().params[0].name, "damping_nms_per_rad");
    let mut instance = damper(&loaded, 2.0);
    assert_eq!(step_at(&mut instance, 1.5), -3.0);

    // `tonus plugins` lists it with its parameter.
    let listed = sb.run(&["plugins", "--path", sb.dir.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&listed.stdout);
    assert!(
        text.contains("c-damper") && text.contains("damping_nms_per_rad"),
        "{text}"
    );
    // Its activity: what the table says, passive for a table from before
    // the field (whatever lies past its size), refused when undefined.
    assert!(text.contains("activity passive"), "{text}");
    for (define, said) in [
        ("OLD_TABLE", "activity passive"),
        ("ACTIVE", "activity active"),
        (
            "BAD_ACTIVITY",
            "its activity is neither passive (0) nor active (1)",
        ),
    ] {
        let dir = sb.dir.join(define);
        std::fs::create_dir_all(&dir).unwrap();
        let lib = compile_c("damper", &dir, &[define]);
        let listed = sb.run(&["plugins", "--path", dir.to_str().unwrap()]);
        let text = String::from_utf8_lossy(&listed.stdout).to_string() + &stderr(&listed);
        // Its own entry: the activity line just above its file line, or
        // the refusal that names it.
        let lines: Vec<&str> = text.lines().collect();
        let file = format!("file {}", lib.display());
        let entry = match lines.iter().position(|l| l.trim() == file) {
            Some(i) => lines[i - 1].trim().to_string(),
            None => lines
                .iter()
                .find(|l| l.contains(&lib.display().to_string()))
                .map_or(String::new(), |l| l.to_string()),
        };
        assert!(entry.contains(said), "{define}: {entry:?} in {text}");
    }

    // A whole session with it: the examiner feels b θ' on top of the forearm.
    let run = |behaviour: &str| {
        let session = sb.write("s.toml", &elbow_session("lockstep", behaviour, EXAMINER));
        json(&sb.run(&["run", session.to_str().unwrap(), "--json"]))
    };
    let damped = run(&format!(
        "name = \"{}\"\ndamping_nms_per_rad = 2.0",
        lib.display()
    ));
    let host = &damped["trainers"][0]["behaviour_host"];
    assert_eq!(host["faults"], 0);
    assert_eq!(host["behaviour"], lib.display().to_string());
    let plain = run("name = \"transparency\"");
    let mean = |v: &serde_json::Value| {
        v["trainers"][0]["controller"]["mean_behaviour_nm"][0]
            .as_f64()
            .unwrap()
    };
    // The examiner sweeps 4 x 105 deg (7.33 rad) in 7 s: mean |θ'| = 1.05 rad/s,
    // so the damper's mean |τ| = 2 N·m·s/rad x 1.05 rad/s = 2.1 N·m.
    assert!(
        (mean(&damped) - 2.1).abs() < 0.25,
        "damper mean torque {}",
        mean(&damped)
    );
    assert_eq!(mean(&plain), 0.0);
    assert!(sb.shm_files().is_empty());
}

#[test]
fn refusals_name_the_file_and_what_is_wrong() {
    let sb = Sandbox::new("refuse");
    let not_a_library = sb.write("libnotes.so", "just text\n");
    let no_entry = compile_c("no_entry", &sb.dir, &[]);
    let wrong_abi = {
        let p = compile_c("damper", &sb.dir, &["WRONG_ABI"]);
        let renamed = sb.dir.join("libwrongabi.so");
        std::fs::rename(&p, &renamed).unwrap();
        renamed
    };
    let cases: Vec<(String, Vec<String>)> = vec![
        (
            format!("name = \"{}\"", not_a_library.display()),
            vec![
                not_a_library.display().to_string(),
                "not a shared library".into(),
            ],
        ),
        (
            format!("name = \"{}\"", no_entry.display()),
            vec![
                no_entry.display().to_string(),
                "missing symbol `tonus_plugin_entry`".into(),
            ],
        ),
        (
            format!("name = \"{}\"", wrong_abi.display()),
            vec![wrong_abi.display().to_string(), "ABI version 99".into()],
        ),
        (
            "name = \"spasticity\"\nspeed = 3".into(),
            vec![
                "libtonus_plugin_spasticity.so".into(),
                "unknown parameter `speed`".into(),
                "catch_angle_deg".into(),
            ],
        ),
        (
            "name = \"lead-pipe\"\ntau_avg_flexion_nm = 50".into(),
            vec!["`tau_avg_flexion_nm` = 50 is outside its range 0 to 20 N·m".into()],
        ),
        (
            "name = \"spasticity\"\ncatch_angle_rad = 1.4".into(),
            vec!["wrong unit".into(), "catch_angle_deg = 80.2".into()],
        ),
        (
            "name = \"spasticity\"\nmas = \"4\"".into(),
            vec!["`mas` = \"4\" is not valid".into(), "\"1+\"".into()],
        ),
        (
            "name = \"spasticity\"\nmuscle = 3".into(),
            vec!["`muscle`".into(), "\"biceps\"".into()],
        ),
        (
            "name = \"no-such-behaviour\"".into(),
            vec![
                "no plugin named \"no-such-behaviour\"".into(),
                "spasticity".into(),
            ],
        ),
    ];
    for (i, (behaviour, needles)) in cases.iter().enumerate() {
        let text = elbow_session("lockstep", behaviour, EXAMINER);
        let name = format!("s{i}.toml");
        let path = sb.write(&name, &text);
        let out = sb.run(&["check", path.to_str().unwrap()]);
        let err = stderr(&out);
        assert!(!out.status.success(), "case {i} accepted: {behaviour}");
        // The session line of the offending key.
        assert!(
            err.contains(&format!("{name}:")),
            "case {i}: no file:line in {err}"
        );
        for n in needles {
            assert!(
                err.contains(n.as_str()),
                "case {i}: expected {n:?} in:\n{err}"
            );
        }
        // And `run` refuses the same, before starting anything.
        let out = sb.run(&["run", path.to_str().unwrap()]);
        assert!(!out.status.success());
    }
    assert!(sb.shm_files().is_empty());
}

#[test]
fn plugin_faults_give_way_to_the_safe_behaviour_and_the_loop_goes_on() {
    let sb = Sandbox::new("faults");
    for mode in ["panic", "nan", "slow"] {
        let session = sb.write(
            &format!("{mode}.toml"),
            &elbow_session(
                "lockstep",
                &format!(
                    "name = \"faulty\"\nmode = \"{mode}\"\nafter_steps = 1000\ntorque_nm = 0.3"
                ),
                EXAMINER,
            ),
        );
        // As a developer's shell often has it: a panic must still not
        // symbolize a backtrace in the loop's thread (tens of ms, tens of MB).
        let out = sb
            .tonus()
            .env("RUST_BACKTRACE", "1")
            .args([
                "run",
                session.to_str().unwrap(),
                "--json",
                "--duration",
                "3",
            ])
            .output()
            .unwrap();
        let err = stderr(&out);
        if mode == "panic" {
            assert!(
                err.contains("behaviour plugin panicked at") && err.contains("panic on purpose"),
                "{err}"
            );
        }
        assert!(!err.contains("stack backtrace"), "{mode}: {err}");
        let v = json(&out);
        let t = &v["trainers"][0];
        assert_eq!(t["behaviour_host"]["faults"], 1, "{mode}: {t}");
        assert_eq!(t["behaviour_host"]["behaviour"], "safe", "{mode}");
        // The loop never stopped: every state answered.
        assert_eq!(t["driver"]["cycles"], 3000, "{mode}");
        assert_eq!(t["controller"]["cycles"], 3000, "{mode}");
        assert_eq!(t["behaviour_host"]["steps"], 3000, "{mode}");
    }
    assert!(sb.shm_files().is_empty());
}

/// Starts a real-time session; returns the child and waits until the host reports.
fn start_realtime(
    sb: &Sandbox,
    behaviour: &str,
    extra_session: &str,
    seconds: u32,
) -> (std::process::Child, Namespace) {
    start(sb, "realtime", behaviour, extra_session, seconds)
}

/// Starts a session with `clock`; returns the child once the host reports.
fn start(
    sb: &Sandbox,
    clock: &str,
    behaviour: &str,
    extra_session: &str,
    seconds: u32,
) -> (std::process::Child, Namespace) {
    let mut text = elbow_session(clock, behaviour, &examiner(50));
    text = text.replacen("[session]\n", &format!("[session]\n{extra_session}"), 1);
    let session = sb.write("rt.toml", &text);
    let child = sb
        .tonus()
        .args([
            "run",
            session.to_str().unwrap(),
            "--json",
            "--duration",
            &seconds.to_string(),
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    common::wait_for_trainer(sb, "elbow-1", 3);
    (child, Namespace::trainer(&sb.namespace, "elbow-1").unwrap())
}

fn swap(sb: &Sandbox, behaviour: &str, set: &[&str]) -> serde_json::Value {
    let mut args = vec!["swap", "--trainer", "elbow-1", behaviour, "--json"];
    for s in set {
        args.push("--set");
        args.push(s);
    }
    let out = sb.run(&args);
    serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap_or_else(|e| {
        panic!(
            "swap output ({e}): {} / {}",
            String::from_utf8_lossy(&out.stdout),
            stderr(&out)
        )
    })
}

/// Stops a running session as Ctrl-C would and returns its summary.
fn stop(child: std::process::Child) -> serde_json::Value {
    // SAFETY: a signal to our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    finish(child)
}

fn finish(child: std::process::Child) -> serde_json::Value {
    let out = child.wait_with_output().unwrap();
    json(&out)
}

#[test]
fn swaps_among_all_fifteen_conditions_while_the_loop_runs() {
    let sb = Sandbox::new("swap15");
    // Lockstep: the counts below are exact whatever else runs on this machine
    // (the real-time figures are `tonus bench swap`'s).
    // Up to ten minutes of device time (lockstep runs at about 70 times
    // real time, and every `tonus swap` below is a process of its own),
    // ended once the last swap took over.
    let (child, _ns) = start(&sb, "lockstep", "name = \"transparency\"", "", 600);
    let conditions: [(&str, &[&str]); 15] = [
        ("transparency", &[]),
        ("lead-pipe", &["updrs=1"]),
        ("lead-pipe", &["updrs=2"]),
        ("lead-pipe", &["updrs=3"]),
        ("cogwheel", &["updrs=1"]),
        ("cogwheel", &["updrs=2"]),
        ("cogwheel", &["updrs=3"]),
        ("spasticity", &["muscle=biceps", "mas=1"]),
        ("spasticity", &["muscle=biceps", "mas=1+"]),
        ("spasticity", &["muscle=biceps", "mas=2"]),
        ("spasticity", &["muscle=biceps", "mas=3"]),
        ("spasticity", &["muscle=triceps", "mas=1"]),
        ("spasticity", &["muscle=triceps", "mas=1+"]),
        ("spasticity", &["muscle=triceps", "mas=2"]),
        ("spasticity", &["muscle=triceps", "mas=3"]),
    ];
    let mut last_takeover = 0;
    for (behaviour, set) in conditions {
        let r = swap(&sb, behaviour, set);
        assert_eq!(r["status"], "took-over", "{behaviour} {set:?}: {r}");
        let takeover = r["takeover_cycle"].as_u64().unwrap();
        // Shadow (5) plus the 50 ms cross-fade at 1 kHz, counted from the
        // last cycle before the request reached the loop: in lockstep every
        // state is stepped, so exactly 55 (54 for one the loop had before
        // its first state, 0: no cycle comes before it).
        let cycles = r["takeover_cycles"].as_u64().unwrap();
        let exact = if r["requested_cycle"] == 0 { 54 } else { 55 };
        assert_eq!(cycles, exact, "{r}");
        assert!(takeover > last_takeover);
        last_takeover = takeover;
        // The cross-fade never stepped more than its window allows.
        assert!(
            r["max_effort_step"].as_f64().unwrap()
                <= r["effort_step_bound"].as_f64().unwrap() + 1e-9,
            "{r}"
        );
    }
    // Ended once the last swap took over (a person's Ctrl-C).
    let v = common::interrupt(child);
    let t = &v["trainers"][0];
    // No gap: every cycle ran, each state stepped and answered, through 15 swaps.
    let cycles = t["driver"]["cycles"].as_u64().unwrap();
    assert!(cycles > last_takeover, "{t}");
    assert_eq!(t["behaviour_host"]["faults"], 0, "{t}");
    assert_eq!(t["controller"]["cycles"].as_u64().unwrap(), cycles, "{t}");
    assert_eq!(
        t["behaviour_host"]["steps"].as_u64().unwrap(),
        cycles,
        "{t}"
    );
    assert_eq!(t["controller"]["fallback_cycles"], 0, "{t}");
    assert_eq!(t["behaviour_host"]["swaps"], 15);
    assert_eq!(t["behaviour_host"]["behaviour"], "spasticity");
    assert!(sb.shm_files().is_empty());
}

#[test]
fn a_failing_swap_keeps_the_previous_behaviour() {
    let sb = Sandbox::new("swapfail");
    // Long enough for slow swaps on a loaded machine; stopped when done.
    let (child, ns) = start_realtime(&sb, "name = \"lead-pipe\"\nupdrs = \"2\"", "", 120);
    let r = swap(&sb, "faulty", &["mode=panic"]);
    assert_eq!(r["status"], "failed", "{r}");
    assert!(r["message"].as_str().unwrap().contains("panicked"), "{r}");
    let r = swap(&sb, "faulty", &["mode=nan"]);
    assert_eq!(r["status"], "failed", "{r}");
    let r = swap(&sb, "spasticity", &["mas=7"]);
    assert_eq!(r["status"], "refused", "{r}");
    let node = ns.node("test-status").unwrap();
    let status = ns.subscriber(&node, topics::STATUS_BEHAVIOUR_HOST).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let s = status.latest().unwrap().unwrap();
    assert_eq!(read_str(&s.behaviour), "lead-pipe (UPDRS 2)");
    assert_eq!(s.faults, 2);
    drop(status);
    drop(node);
    let v = stop(child);
    assert_eq!(v["trainers"][0]["behaviour_host"]["behaviour"], "lead-pipe");
    assert!(sb.shm_files().is_empty());
}

#[test]
fn a_rebuilt_plugin_file_is_reloaded() {
    let sb = Sandbox::new("reload");
    let lib = compile_c("damper", &sb.dir, &[]);
    let (child, ns) = start_realtime(
        &sb,
        &format!("name = \"{}\"\ndamping_nms_per_rad = 1.0", lib.display()),
        "reload_plugins = true\n",
        120,
    );
    let node = ns.node("test-reload").unwrap();
    let status = ns.subscriber(&node, topics::STATUS_BEHAVIOUR_HOST).unwrap();
    std::thread::sleep(Duration::from_millis(200));
    let before = status.latest().unwrap().unwrap();
    // Rebuild: write a new file beside it and rename it over the old one.
    let fresh = compile_c(
        "damper",
        &sb.dir
            .join("..")
            .join(format!("{}-build", sb.namespace))
            .tap_mkdir(),
        &["DAMPER_REBUILT"],
    );
    std::fs::rename(&fresh, &lib).unwrap();
    let start = Instant::now();
    let after = loop {
        if let Some(s) = status.latest().unwrap()
            && s.library_sha256 != before.library_sha256
        {
            break s;
        }
        assert!(start.elapsed() < Duration::from_secs(4), "not reloaded");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(after.swaps, before.swaps + 1);
    assert_eq!(after.faults, 0);
    drop(status);
    drop(node);
    let v = stop(child);
    assert_eq!(v["trainers"][0]["behaviour_host"]["swaps"], 1);
    let _ = std::fs::remove_dir_all(sb.dir.join("..").join(format!("{}-build", sb.namespace)));
    assert!(sb.shm_files().is_empty());
}

trait TapMkdir {
    fn tap_mkdir(self) -> Self;
}

impl TapMkdir for std::path::PathBuf {
    fn tap_mkdir(self) -> Self {
        std::fs::create_dir_all(&self).unwrap();
        self
    }
}

#[test]
fn the_new_plugin_template_builds_loads_and_passes_its_test() {
    let sb = Sandbox::new("newplug");
    let out = sb.run(&[
        "new-plugin",
        "clonus-test",
        "--dir",
        sb.dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let manifest = sb.dir.join("clonus-test/Cargo.toml");
    let target = sb.dir.join("target");
    for args in [vec!["test", "--quiet"], vec!["build", "--quiet"]] {
        let status = common::cargo()
            .args(&args)
            .arg("--manifest-path")
            .arg(&manifest)
            .env("CARGO_TARGET_DIR", &target)
            .status()
            .unwrap();
        assert!(status.success(), "cargo {args:?} on the template");
    }
    let dir = target.join("debug");
    let listed = sb.run(&["plugins", "--path", dir.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&listed.stdout);
    assert!(
        text.contains("clonus-test 0.1.0") && text.contains("damping_nms_per_rad"),
        "{text}"
    );
    // And a session runs it, from the folder it declares for its plugins.
    let session = sb.write(
        "s.toml",
        &elbow_session("lockstep", "name = \"clonus-test\"", EXAMINER).replace(
            "[session]\n",
            "[session]\nplugin_dirs = [\"target/debug\"]\n",
        ),
    );
    let v = json(&sb.run(&[
        "run",
        session.to_str().unwrap(),
        "--json",
        "--duration",
        "1",
    ]));
    assert_eq!(v["trainers"][0]["behaviour_host"]["faults"], 0);
    // What it wrote says to check it offline; the check passes it (a
    // velocity-dependent tone takes energy in every stretch).
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(said.contains("tonus plugin check clonus-test"), "{said}");
    let readme = std::fs::read_to_string(sb.dir.join("clonus-test/README.md")).unwrap();
    assert!(
        readme.contains("tonus plugin check clonus-test"),
        "{readme}"
    );
    let checked = sb
        .tonus()
        .env("TONUS_PLUGIN_PATH", &dir)
        .args(["plugin", "check", "clonus-test", "--json"])
        .output()
        .unwrap();
    let r = json(&checked);
    assert_eq!(
        (r["declared"].as_str(), r["passive"].as_bool()),
        (Some("passive"), Some(true)),
        "{r}"
    );
    assert!(sb.shm_files().is_empty());
}

/// The host loads a private copy of a plugin file: a build that rewrites the
/// file in place (same inode, truncated) cannot change, or pull out from
/// under it, code that is already loaded. Loaded from the file itself, the
/// truncated mapping would fault on the next step (SIGBUS).
#[test]
fn a_loaded_plugin_survives_its_file_being_rewritten_in_place() {
    let sb = Sandbox::new("inplace");
    let lib = compile_c("damper", &sb.dir, &[]);
    let loaded =
        tonus_plugin_host::Library::open(&tonus_plugin_host::given(lib.clone()), None).unwrap();
    let mut instance = damper(&loaded, 2.0);
    let inode =
        |p: &std::path::Path| std::os::unix::fs::MetadataExt::ino(&std::fs::metadata(p).unwrap());
    let before = inode(&lib);
    std::fs::write(&lib, b"rewritten in place by a build\n").unwrap();
    assert_eq!(inode(&lib), before, "the same file, not a new one");
    assert_eq!(step_at(&mut instance, 1.5), -3.0);
    drop(instance);
    drop(loaded);
}
