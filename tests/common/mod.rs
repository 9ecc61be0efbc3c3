//! Helpers for tests that start real `tonus` processes: a unique iceoryx2
//! namespace per test, session files in a temporary directory, and cleanup of
//! whatever the namespace left in /dev/shm.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicU32, Ordering};

pub mod browser;
pub mod bus;

static COUNTER: AtomicU32 = AtomicU32::new(0);

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The elbow trainer's profile, absolute.
pub fn elbow_profile() -> PathBuf {
    root().join("profiles/elbow-trainer.toml")
}

/// A test's own namespace and scratch directory; cleans both on drop.
pub struct Sandbox {
    /// The iceoryx2 prefix base passed as TONUS_NAMESPACE.
    pub namespace: String,
    /// A scratch directory for session files.
    pub dir: PathBuf,
}

impl Sandbox {
    pub fn new(name: &str) -> Self {
        let n = COUNTER.fetch_add(1, Ordering::SeqCst);
        let namespace = format!("tt{}x{}{}_", std::process::id(), n, name);
        let dir = std::env::temp_dir().join(format!("tonus-test-{namespace}"));
        std::fs::create_dir_all(&dir).unwrap();
        Self { namespace, dir }
    }

    /// Writes `text` to `name` in the scratch directory.
    pub fn write(&self, name: &str, text: &str) -> PathBuf {
        let path = self.dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    /// A `tonus` command in this sandbox's namespace, with the sandbox's
    /// folder on the plugin search path (as a lab's own plugin folder
    /// would be), where the tests compile their C plugins.
    pub fn tonus(&self) -> Command {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_tonus"));
        cmd.env("TONUS_NAMESPACE", &self.namespace);
        cmd.env("TONUS_PLUGIN_PATH", &self.dir);
        cmd
    }

    /// Runs `tonus args...` to completion.
    pub fn run(&self, args: &[&str]) -> Output {
        self.tonus().args(args).output().unwrap()
    }

    /// Starts `tonus run SESSION --duration S --json EXTRA...` in the
    /// background, its output piped (read it with `wait_with_output`).
    pub fn spawn_run(
        &self,
        session: &Path,
        duration_s: u32,
        extra: &[&std::ffi::OsStr],
    ) -> std::process::Child {
        self.tonus()
            .arg("run")
            .arg(session)
            .args(["--duration", &duration_s.to_string(), "--json"])
            .args(extra)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    }

    /// Files of this sandbox's namespaces (`<base>.<id>.`) in /dev/shm.
    pub fn shm_files(&self) -> Vec<String> {
        shm_files_with_prefix(&format!("{}.", self.namespace))
    }
}

impl Drop for Sandbox {
    fn drop(&mut self) {
        for f in self.shm_files() {
            let _ = std::fs::remove_file(Path::new("/dev/shm").join(f));
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

pub fn shm_files_with_prefix(prefix: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().to_string())
                .filter(|n| n.starts_with(prefix))
                .collect()
        })
        .unwrap_or_default()
}

/// Is process `pid` still alive (and not a zombie)?
pub fn alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => !stat
            .rsplit_once(')')
            .is_some_and(|(_, rest)| rest.trim_start().starts_with('Z')),
        Err(_) => false,
    }
}

/// The demo session rewritten for a test: absolute profile, given clock and operator.
pub fn elbow_session(clock: &str, behaviour: &str, operator: &str) -> String {
    format!(
        "[session]\nname = \"test\"\nclock = \"{clock}\"\n\n[[trainer]]\nid = \"elbow-1\"\nprofile = \"{}\"\n\n[trainer.behaviour]\n{behaviour}\n\n[trainer.operator]\n{operator}\n",
        elbow_profile().display()
    )
}

/// `count` lead-pipe trainers `t0`, `t1`, ... of the elbow profile run at
/// `rate_hz` (its copy written into `sb`), as `[[trainer]]` tables.
pub fn elbow_trainers_at(sb: &Sandbox, rate_hz: u32, count: usize) -> String {
    let rate = format!("rate_hz = {rate_hz} ");
    let profile = std::fs::read_to_string(elbow_profile())
        .unwrap()
        .replace("rate_hz = 1000 ", &rate);
    assert!(profile.contains(&rate), "the profile's rate line");
    let profile = sb.write(&format!("elbow-{rate_hz}.toml"), &profile);
    (0..count)
        .map(|i| {
            format!(
                "[[trainer]]\nid = \"t{i}\"\nprofile = \"{}\"\n[trainer.behaviour]\nname = \"lead-pipe\"\n\n",
                profile.display()
            )
        })
        .collect()
}

/// The demo's examiner: two stretches through the ROM in about 1 s each.
pub const EXAMINER: &str = "kind = \"examiner\"\nstart_deg = 45.0\nend_deg = 150.0\nstretch_time_s = 1.0\nhold_s = 0.5\nrest_s = 0.5\nrepetitions = 2\n";

/// The JSON a successful process printed on stdout (it fails the test otherwise).
pub fn json(output: &Output) -> serde_json::Value {
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "failed: {}\nstdout: {stdout}\nstderr: {}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("not JSON ({e}): {stdout}"))
}

/// The JSON a process printed on stdout, whether it succeeded or not.
pub fn json_any(output: &Output) -> serde_json::Value {
    let stdout = String::from_utf8_lossy(&output.stdout);
    serde_json::from_str(stdout.trim()).unwrap_or_else(|e| {
        panic!(
            "not JSON ({e}): {stdout}\nstderr: {}",
            String::from_utf8_lossy(&output.stderr)
        )
    })
}

/// Compiles a C fixture (tests/fixtures/c/NAME.c) into `dir/libNAME.so` with the
/// machine's C compiler and the repository's header.
pub fn compile_c(name: &str, dir: &Path, defines: &[&str]) -> PathBuf {
    let src = root().join(format!("tests/fixtures/c/{name}.c"));
    let out = dir.join(format!("lib{name}.so"));
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let mut cmd = Command::new(&cc);
    cmd.args(["-shared", "-fPIC", "-O2", "-Wall", "-Werror", "-I"])
        .arg(root().join("runtime/plugin/include"))
        .arg(&src)
        .arg("-o")
        .arg(&out);
    for d in defines {
        cmd.arg(format!("-D{d}"));
    }
    let status = cmd.status().unwrap_or_else(|e| {
        panic!("the C compiler `{cc}` is needed for this test and could not run: {e}")
    });
    assert!(status.success(), "{cc} failed on {}", src.display());
    out
}

/// A realtime or lockstep session whose examiner keeps stretching for `reps` repetitions.
pub fn examiner(reps: u32) -> String {
    format!(
        "kind = \"examiner\"\nstretch_time_s = 1.0\nhold_s = 0.2\nrest_s = 0.3\nrepetitions = {reps}\n"
    )
}

/// The pinned Python with the oracles (scripts/setup-oracles); a test that
/// needs it fails, saying so, when it is missing.
pub fn python() -> PathBuf {
    if let Ok(p) = std::env::var("TONUS_PYTHON") {
        return PathBuf::from(p);
    }
    let venv = root().join(".venv/bin/python");
    assert!(
        venv.exists(),
        "the Python oracle is missing: run scripts/setup-oracles (or scripts/test), or set TONUS_PYTHON"
    );
    venv
}

/// The MR-SEA's profile, absolute.
pub fn mr_sea_profile() -> PathBuf {
    root().join("profiles/mr-sea.toml")
}

/// Waits until trainer `id` of the sandbox's running session has `nodes` live
/// nodes and its behaviour host has published a status (it runs).
pub fn wait_for_trainer(sb: &Sandbox, id: &str, nodes: usize) {
    use std::time::{Duration, Instant};
    let ns = tonus_ipc::Namespace::trainer(&sb.namespace, id).unwrap();
    let start = Instant::now();
    let node = loop {
        if ns.live_node_pids().len() >= nodes {
            break ns.node("test-watch").unwrap();
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "trainer {id} did not start"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let status = ns
        .subscriber::<tonus_messages::HostStatus>(&node, tonus_ipc::topics::STATUS_BEHAVIOUR_HOST)
        .unwrap();
    while status.latest().unwrap().is_none() {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "trainer {id}: no host status"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The pid of node `node` of trainer `id` once it is up (20 s at most).
pub fn node_pid(sb: &Sandbox, id: &str, node: &str) -> u32 {
    use std::time::{Duration, Instant};
    let ns = tonus_ipc::Namespace::trainer(&sb.namespace, id).unwrap();
    let start = Instant::now();
    loop {
        if let Some((_, pid)) = ns.live_node_pids().into_iter().find(|(n, _)| n == node) {
            return pid;
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "no {node} in {id}"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// What a process printed on stderr.
pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).to_string()
}

/// coreutils' `sha256sum` of `path`: an independent digest, not our own.
pub fn sha256sum(path: &Path) -> String {
    let out = Command::new("sha256sum")
        .arg(path)
        .output()
        .unwrap_or_else(|e| panic!("sha256sum is needed for this test: {e}"));
    assert!(out.status.success(), "sha256sum {}", path.display());
    String::from_utf8_lossy(&out.stdout)
        .split_whitespace()
        .next()
        .unwrap_or_default()
        .to_string()
}

/// Every number in `text` has at most six significant digits.
#[track_caller]
pub fn assert_short_numbers(text: &str) {
    // `45..150` is two numbers: a range's `..` is no part of either.
    let text = &text.replace("..", " ");
    for word in text.split(|c: char| !(c.is_ascii_digit() || c == '.')) {
        let digits: String = word.chars().filter(|c| c.is_ascii_digit()).collect();
        let significant = digits.trim_start_matches('0').trim_end_matches('0');
        assert!(significant.len() <= 6, "a long number {word:?} in: {text}");
    }
}

/// Runs `cmd` to its end (stdout and stderr captured), killing it and
/// failing after `limit`: for a command that must not hang.
pub fn run_bounded(mut cmd: Command, limit: std::time::Duration, what: &str) -> Output {
    use std::process::Stdio;
    use std::time::{Duration, Instant};
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let started = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        if started.elapsed() > limit {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!(
                "{what}: still running after {limit:?}\n{}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// `cmd` as a user would run it from their shell: without the variables
/// cargo sets for this test process (a build script that reads
/// `CARGO_MANIFEST_DIR`, as ring's does, would otherwise see it changed, and
/// every crate above it would be rebuilt). The user's own settings stay:
/// `CARGO_HOME`, and `CARGO_INCREMENTAL` (CI builds without incremental
/// state; a nested build with it would rebuild every workspace crate: the
/// new robot's test took 315-344 s in CI's runs where it took 67 s warm).
pub fn as_from_a_shell(cmd: &mut Command) -> &mut Command {
    for (key, _) in std::env::vars_os() {
        let key = key.to_string_lossy().to_string();
        if key.starts_with("CARGO_") && key != "CARGO_HOME" && key != "CARGO_INCREMENTAL" {
            cmd.env_remove(&key);
        }
    }
    cmd
}

/// `cargo`, as from a shell (see [`as_from_a_shell`]).
pub fn cargo() -> Command {
    let mut cmd = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    as_from_a_shell(&mut cmd);
    cmd
}

/// The PNG files a bench's `--plots DIR` wrote: at least one, each a real
/// PNG (its signature, and an IHDR of at least 400 × 300 pixels) of more
/// than a blank image's bytes.
pub fn plotted(dir: &Path) {
    let mut pngs: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .collect();
    pngs.sort();
    assert!(!pngs.is_empty(), "no PNG in {}", dir.display());
    for p in &pngs {
        let bytes = std::fs::read(p).unwrap();
        assert!(
            bytes.starts_with(b"\x89PNG\r\n\x1a\n"),
            "{}: not a PNG",
            p.display()
        );
        assert_eq!(&bytes[12..16], b"IHDR", "{}", p.display());
        let be =
            |i: usize| u32::from_be_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
        let (w, h) = (be(16), be(20));
        assert!(w >= 400 && h >= 300, "{}: {w} x {h}", p.display());
        assert!(
            bytes.len() > 10_000,
            "{}: {} bytes",
            p.display(),
            bytes.len()
        );
    }
}

/// Ends a session started with [`Sandbox::spawn_run`] as a person ends it
/// (SIGINT) once the test's checks are done, and reads its summary.
pub fn interrupt(child: std::process::Child) -> serde_json::Value {
    // SAFETY: a signal to our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    json(&child.wait_with_output().unwrap())
}

/// `tonus status --json` of trainer `id`, once `f` holds of it (within 20 s).
pub fn status_when(
    sb: &Sandbox,
    id: &str,
    f: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    status_when_else(sb, id, f, String::new)
}

/// [`status_when`], whose failure also says `more()` (what the session said).
pub fn status_when_else(
    sb: &Sandbox,
    id: &str,
    f: impl Fn(&serde_json::Value) -> bool,
    more: impl FnOnce() -> String,
) -> serde_json::Value {
    let mut last = serde_json::Value::Null;
    let found = tonus_fault_injection::wait(std::time::Duration::from_secs(20), || {
        let out = sb.run(&["status", "--json"]);
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_default();
        last = v["trainers"]
            .as_array()
            .and_then(|l| l.iter().find(|t| t["id"] == id))
            .cloned()
            .unwrap_or_default();
        f(&last)
    });
    if found.is_none() {
        panic!("{id} never reached the state asked: {last}\n{}", more());
    }
    last
}

/// Stops process `pid` for `ms` (SIGSTOP, then SIGCONT), timed on a thread
/// at the driver's real-time priority where the host allows it, so that a
/// busy machine neither delays nor lengthens the stall the test meant.
pub fn stall_process(pid: u32, ms: u64) {
    std::thread::spawn(move || {
        let _raised = tonus_realtime::raise_thread(tonus_roles::priority::DRIVER);
        // SAFETY: signals to a process of the session this test started.
        unsafe { libc::kill(pid as i32, libc::SIGSTOP) };
        std::thread::sleep(std::time::Duration::from_millis(ms));
        // SAFETY: as above.
        unsafe { libc::kill(pid as i32, libc::SIGCONT) };
    })
    .join()
    .expect("the stalling thread");
}

/// Waits until trainer `id`'s output has been on (the driver active) for
/// `cycles` states in a row: a moment when no earlier trip is still open,
/// so that one the test causes next is an interval of its own.
pub fn wait_until_on_for(sb: &Sandbox, id: &str, cycles: u64) {
    use std::time::{Duration, Instant};
    let ns = tonus_ipc::Namespace::trainer(&sb.namespace, id).unwrap();
    let node = ns.node("test-quiet").unwrap();
    // The trainer's slot of its group's states.
    let mut slots = tonus_client::Slots::new(&ns, &node, "test-quiet-group").unwrap();
    let start = Instant::now();
    let mut on_since: Option<u64> = None;
    loop {
        if let Some(s) = slots.ports().and_then(|g| g.state().unwrap()) {
            if s.driver_state == tonus_messages::DriverState::Active as u32 {
                let since = *on_since.get_or_insert(s.seq);
                if s.seq >= since + cycles {
                    return;
                }
            } else {
                on_since = None;
            }
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "{id}'s output was never on for {cycles} cycles in a row"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
}
