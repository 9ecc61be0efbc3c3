//! Beyond one host, over Zenoh on loopback: two sessions in separate
//! namespaces stand in for two hosts, each with its bridge
//! (`tonus serve --zenoh-listen`), and a station connected to both
//! (`tonus serve --zenoh-connect`).

mod common;

use common::Sandbox;
use common::browser::{Browser, http};
use std::io::BufRead;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

const SECONDS: u32 = 40;

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// `tonus serve ...` in `namespace`; (child, its HTTP address).
fn serve(sb: &Sandbox, namespace: &str, args: &[&str]) -> (Child, String) {
    let mut child = sb
        .tonus()
        .env("TONUS_NAMESPACE", namespace)
        .args(["serve", "--listen", "127.0.0.1:0"])
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let out = child.stdout.take().unwrap();
    let mut lines = std::io::BufReader::new(out).lines();
    let first = lines.next().unwrap().unwrap();
    let addr = first
        .strip_prefix("tonus serve: http://")
        .and_then(|r| r.split('/').next())
        .unwrap_or_else(|| panic!("{first}"))
        .to_string();
    // Keep reading so the pipe never fills.
    std::thread::spawn(move || for _ in lines {});
    (child, addr)
}

fn session(sb: &Sandbox, name: &str, id: &str) -> std::path::PathBuf {
    sb.write(
        &format!("{name}.toml"),
        &format!(
            "[session]\nname = \"{name}\"\nclock = \"realtime\"\n\n[[trainer]]\nid = \"{id}\"\nprofile = \"{}\"\n\n\
             [trainer.behaviour]\nname = \"transparency\"\n\n[trainer.operator]\n{}\n",
            common::elbow_profile().display(),
            common::examiner(100)
        ),
    )
}

fn remote(addr: &str) -> serde_json::Value {
    let (_, body) = http(addr, "GET", "/api/state", None, "");
    serde_json::from_str::<serde_json::Value>(&body).unwrap_or_default()["remote"].clone()
}

fn host<'a>(r: &'a serde_json::Value, name: &str) -> Option<&'a serde_json::Value> {
    r.as_array()?.iter().find(|h| h["host"] == name)
}

fn wait(limit: Duration, what: &str, mut ok: impl FnMut() -> bool) {
    let started = Instant::now();
    while !ok() {
        assert!(started.elapsed() < limit, "{what} (within {limit:?})");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Kills what is left of the test's processes and removes what their
/// namespaces left in /dev/shm, however the test ends.
struct Reap(std::sync::Mutex<Vec<u32>>, Vec<String>);

impl Reap {
    fn add(&self, c: &Child) {
        if let Ok(mut v) = self.0.lock() {
            v.push(c.id());
        }
    }
}

impl Drop for Reap {
    fn drop(&mut self) {
        for pid in self.0.lock().map(|v| v.clone()).unwrap_or_default() {
            unsafe { libc::kill(pid as i32, libc::SIGKILL) };
        }
        for prefix in &self.1 {
            for f in common::shm_files_with_prefix(prefix) {
                let _ = std::fs::remove_file(std::path::Path::new("/dev/shm").join(f));
            }
        }
    }
}

fn stop(mut c: Child) {
    unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
    let _ = c.wait();
}

#[test]
fn a_station_runs_the_trainers_of_two_hosts_over_zenoh() {
    let sb = Sandbox::new("zen");
    let (ns_a, ns_b, ns_c) = (
        format!("{}a", sb.namespace),
        format!("{}b", sb.namespace),
        format!("{}c", sb.namespace),
    );
    let lab = sb.write("lab.token", "lab-token-0123456789abcdef\n");
    let other = sb.write("other.token", "other-token-0123456789abcdef\n");
    for f in [&lab, &other] {
        std::fs::set_permissions(f, std::os::unix::fs::PermissionsExt::from_mode(0o600)).unwrap();
    }
    let lab_token = "lab-token-0123456789abcdef";
    let run = |ns: &str, path: &std::path::Path| {
        sb.tonus()
            .env("TONUS_NAMESPACE", ns)
            .arg("run")
            .arg(path)
            .args(["--duration", &SECONDS.to_string(), "--json"])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let reap = Reap(
        std::sync::Mutex::new(Vec::new()),
        [&ns_a, &ns_b, &ns_c].map(|n| format!("{n}.")).to_vec(),
    );
    let run_a = run(&ns_a, &session(&sb, "host-a-room", "a-1"));
    let run_b = run(&ns_b, &session(&sb, "host-b-room", "b-1"));
    let (pa, pb) = (free_port(), free_port());
    let (ea, eb) = (format!("tcp/127.0.0.1:{pa}"), format!("tcp/127.0.0.1:{pb}"));
    let bridge_a_args = [
        "--token-file",
        lab.to_str().unwrap(),
        "--zenoh-listen",
        &ea,
        "--host",
        "host-a",
    ];
    reap.add(&run_a);
    reap.add(&run_b);
    let (bridge_a, _) = serve(&sb, &ns_a, &bridge_a_args);
    reap.add(&bridge_a);
    // Host b's bridge has a token of its own: the lab's is not good there.
    let (bridge_b, _) = serve(
        &sb,
        &ns_b,
        &[
            "--token-file",
            other.to_str().unwrap(),
            "--zenoh-listen",
            &eb,
            "--host",
            "host-b",
        ],
    );
    reap.add(&bridge_b);
    let (station, st) = serve(
        &sb,
        &ns_c,
        &[
            "--token-file",
            lab.to_str().unwrap(),
            "--zenoh-connect",
            &ea,
            "--zenoh-connect",
            &eb,
        ],
    );

    reap.add(&station);
    // The station lists every trainer of both hosts, active.
    wait(
        Duration::from_secs(20),
        "both hosts' trainers active at the station",
        || {
            let r = remote(&st);
            ["host-a", "host-b"].iter().all(|h| {
                host(&r, h).is_some_and(|h| {
                    h["trainers"][0]["state"] == "active"
                        && h["gone"] == false
                        && h["session"].is_string()
                })
            })
        },
    );
    let r = remote(&st);
    assert_eq!(
        host(&r, "host-a").unwrap()["trainers"][0]["id"],
        "a-1",
        "{r}"
    );
    assert_eq!(
        host(&r, "host-b").unwrap()["trainers"][0]["id"],
        "b-1",
        "{r}"
    );
    assert_eq!(host(&r, "host-b").unwrap()["session"], "host-b-room", "{r}");

    // `tonus status --remote` sees host a's trainer.
    let v = common::json(&sb.run(&["status", "--remote", &ea, "--json"]));
    let hosts = v["hosts"].as_array().unwrap();
    assert!(
        hosts
            .iter()
            .any(|h| h["host"] == "host-a" && h["status"]["trainers"][0]["id"] == "a-1"),
        "{v}"
    );

    // The station's page shows both hosts' trainers as cards, labelled by
    // host, with their traces moving.
    let mut b = Browser::launch(&sb.dir);
    b.goto(&format!("http://{st}/"));
    b.wait_for(
        "['host-a/a-1', 'host-b/b-1'].every(id => { const c = document.querySelector(`.trainer[data-id='${id}']`); \
         return c && c.querySelector('.state').textContent.startsWith('active'); })",
        Duration::from_secs(20),
        "both remote trainers' cards, active, on the page",
    );
    assert_eq!(
        b.eval("document.querySelector(\".trainer[data-id='host-a/a-1'] .id\").textContent"),
        "host-a · a-1"
    );
    b.wait_for(
        "window.tonus.trainers.get('host-b/b-1').samples.length > 20",
        Duration::from_secs(10),
        "host b's trace on the page",
    );
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("station-screenshots");
    std::fs::create_dir_all(&dir).unwrap();
    b.screenshot(&dir.join("remote.png"));
    println!("screenshot: {}", dir.join("remote.png").display());
    drop(b);

    // `tonus top --remote` shows them in the terminal.
    let out = sb.run(&["top", "--remote", &ea, "--remote", &eb, "--once"]);
    assert!(out.status.success(), "{}", common::stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    for (h, t) in [("host-a", "a-1"), ("host-b", "b-1")] {
        assert!(
            text.lines().any(|l| l.starts_with(h)
                && l.contains(t)
                && l.contains("active")
                && l.contains("transparency")),
            "{h}/{t} in:\n{text}"
        );
    }

    // Recording host b's trainer from here, while it is e-stopped below.
    let recording = sb.dir.join("remote-{host}-{trainer}.mcap");
    let recorder = sb
        .tonus()
        .env("TONUS_NAMESPACE", &ns_c)
        .args([
            "record",
            "--remote",
            &eb,
            "--trainer",
            "host-b/b-1",
            "--duration",
            "6",
            "-o",
        ])
        .arg(&recording)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    reap.add(&recorder);

    // A swap at the station reaches the right trainer.
    let (code, body) = http(
        &st,
        "POST",
        "/api/remote/host-a/a-1/swap",
        Some(lab_token),
        r#"{"behaviour":"lead-pipe","set":["updrs=2"]}"#,
    );
    assert_eq!(code, 200, "{body}");
    let a = common::json(
        &sb.tonus()
            .env("TONUS_NAMESPACE", &ns_a)
            .args(["status", "--json"])
            .output()
            .unwrap(),
    );
    assert!(
        a["trainers"][0]["behaviour"]
            .as_str()
            .unwrap()
            .starts_with("lead-pipe"),
        "{a}"
    );
    let b = common::json(
        &sb.tonus()
            .env("TONUS_NAMESPACE", &ns_b)
            .args(["status", "--json"])
            .output()
            .unwrap(),
    );
    assert_eq!(b["trainers"][0]["behaviour"], "transparency", "{b}");

    // Control without the token is refused at the station, and a token the
    // bridge does not hold is refused at the bridge.
    let (code, body) = http(&st, "POST", "/api/remote/host-a/a-1/release", None, "{}");
    assert_eq!(code, 401, "{body}");
    let (code, body) = http(
        &st,
        "POST",
        "/api/remote/host-b/b-1/swap",
        Some(lab_token),
        r#"{"behaviour":"lead-pipe"}"#,
    );
    assert_eq!(code, 409, "{body}");
    assert!(body.contains("needs the station's token"), "{body}");

    // New parameters for the running behaviour: the others stay.
    let (code, body) = http(
        &st,
        "POST",
        "/api/remote/host-a/a-1/set",
        Some(lab_token),
        r#"{"set":["updrs=3"]}"#,
    );
    assert_eq!(code, 200, "{body}");
    let a = common::json(
        &sb.tonus()
            .env("TONUS_NAMESPACE", &ns_a)
            .args(["status", "--json"])
            .output()
            .unwrap(),
    );
    assert_eq!(a["trainers"][0]["behaviour"], "lead-pipe (UPDRS 3)", "{a}");

    // An e-stop at the station reaches host b's driver (no token needed).
    std::thread::sleep(Duration::from_secs(2));
    let (code, body) = http(&st, "POST", "/api/remote/host-b/b-1/estop", None, "{}");
    assert_eq!(code, 200, "{body}");

    // The recording: the channels and metadata of a local one (read by the
    // official reader), host b's states in order, and the e-stop among its
    // events.
    let out = recorder.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", common::stderr(&out));
    let report = common::json(&out);
    let file = sb.dir.join("remote-host-b-b-1.mcap");
    assert_eq!(report["path"], file.display().to_string(), "{report}");
    let read = std::process::Command::new(common::python())
        .arg(common::root().join("scripts/oracles/read_mcap.py"))
        .arg(&file)
        .output()
        .unwrap();
    let v = common::json(&read);
    for (topic, schema) in [
        ("/state", "tonus.DeviceState"),
        ("/command", "tonus.MotorCommand"),
        ("/events", "tonus.Event"),
    ] {
        let c = &v["channels"][topic];
        assert_eq!(c["schema"], schema, "{topic}: {v}");
        assert_eq!(c["message_encoding"], "json");
        assert_eq!(c["sequence_mismatches"], 0, "{c}");
        assert_eq!(c["log_time_mismatches"], 0, "{c}");
        assert_eq!(c["count"], report["messages"][topic], "{c} {report}");
    }
    // Decimated to about 100 a second: far fewer than the loop's 1000, and
    // a state every 10 cycles or so.
    let st_ch = &v["channels"]["/state"];
    let n = st_ch["count"].as_f64().unwrap();
    let span = st_ch["last_seq"].as_f64().unwrap() - st_ch["first_seq"].as_f64().unwrap();
    assert!(n > 100.0 && span / n > 5.0 && span / n < 40.0, "{st_ch}");
    let m = &v["metadata"];
    assert_eq!(m["session"]["name"], "host-b-room", "{m}");
    assert_eq!(
        m["session"]["file_sha256"],
        common::sha256sum(&sb.dir.join("host-b-room.toml")),
        "{m}"
    );
    assert_eq!(m["trainer"]["id"], "b-1", "{m}");
    assert_eq!(m["profile"]["kind"], "elbow-trainer", "{m}");
    assert_eq!(m["remote"]["host"], "host-b", "{m}");
    assert!(m["plugin:transparency"].is_object(), "{m}");
    let events = v["events"].as_array().unwrap();
    assert!(
        events
            .iter()
            .any(|e| e["kind"] == "estop" && e["source"] == "heartbeat"),
        "{events:?}"
    );

    // Host a's bridge dies: the station shows the host gone; a new bridge
    // brings it back without a restart of the station.
    unsafe { libc::kill(bridge_a.id() as i32, libc::SIGKILL) };
    let mut bridge_a = bridge_a;
    let _ = bridge_a.wait();
    wait(Duration::from_secs(10), "host a shown gone", || {
        host(&remote(&st), "host-a").is_some_and(|h| h["gone"] == true)
    });
    let (bridge_a, _) = serve(&sb, &ns_a, &bridge_a_args);
    reap.add(&bridge_a);
    wait(Duration::from_secs(15), "host a back", || {
        host(&remote(&st), "host-a").is_some_and(|h| h["gone"] == false)
    });

    // The loops never noticed: every cycle of both sessions ran.
    let summary = |c: Child| common::json(&c.wait_with_output().unwrap());
    let (sa, sbm) = (summary(run_a), summary(run_b));
    for (s, estops) in [(&sa, 0), (&sbm, 1)] {
        let d = &s["trainers"][0]["driver"];
        assert_eq!(d["cycles"], u64::from(SECONDS) * 1000, "{d}");
        assert_eq!(d["estops"], estops, "{d}");
    }
    stop(bridge_a);
    stop(bridge_b);
    stop(station);
    for ns in [&ns_a, &ns_b, &ns_c] {
        let left = common::shm_files_with_prefix(&format!("{ns}."));
        assert!(left.is_empty(), "{left:?}");
    }
}
