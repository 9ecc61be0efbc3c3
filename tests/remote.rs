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

/// Long enough for any machine: each session is ended with SIGINT once the
/// test's checks are done.
const SECONDS: u32 = 600;

/// The bridge's rate for queries, as its refusal says ("at most 50 queries
/// a second"), with bursts of as many.
const QUERIES_PER_S: f64 = 50.0;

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
    session_with(sb, name, id, "")
}

/// A one-trainer session whose `[session]` also holds `extra`.
fn session_with(sb: &Sandbox, name: &str, id: &str, extra: &str) -> std::path::PathBuf {
    sb.write(
        &format!("{name}.toml"),
        &format!(
            "[session]\nname = \"{name}\"\nclock = \"realtime\"\n{extra}\n[[trainer]]\nid = \"{id}\"\nprofile = \"{}\"\n\n\
             [trainer.behaviour]\nname = \"transparency\"\n\n[trainer.operator]\n{}\n",
            common::elbow_profile().display(),
            common::examiner(100)
        ),
    )
}

/// `tonus status --json` of the session in `namespace`.
fn status_in(sb: &Sandbox, namespace: &str) -> serde_json::Value {
    common::json(
        &sb.tonus()
            .env("TONUS_NAMESPACE", namespace)
            .args(["status", "--json"])
            .output()
            .unwrap(),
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

/// The TCP addresses process `pid` listens on (`ss`, from iproute2).
fn listening(pid: u32) -> Vec<String> {
    let out = std::process::Command::new("ss")
        .args(["-Hltnp"])
        .output()
        .expect("ss (iproute2, installed by scripts/setup-tools) lists listening sockets");
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter(|l| l.contains(&format!("pid={pid},")))
        .filter_map(|l| l.split_whitespace().nth(3).map(str::to_string))
        .collect()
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
    let (pa, pb) = (free_port(), free_port());
    let (ea, eb) = (format!("tcp/127.0.0.1:{pa}"), format!("tcp/127.0.0.1:{pb}"));
    let run_a = run(&ns_a, &session(&sb, "host-a-room", "a-1"));
    // Host b's session starts its station and bridge itself, with a token
    // of its own: the lab's is not good there.
    let run_b = run(
        &ns_b,
        &session_with(
            &sb,
            "host-b-room",
            "b-1",
            &format!(
                "serve = \"127.0.0.1:0\"\nserve_token_file = \"other.token\"\n\
                 zenoh_listen = [\"{eb}\"]\nzenoh_host = \"host-b\"\nzenoh_rate_hz = 100\n"
            ),
        ),
    );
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
    // Without a lab's configuration the station listens only for its page:
    // no Zenoh port of its own on any interface.
    assert_eq!(
        listening(station.id()),
        vec![st.clone()],
        "the station's listening sockets"
    );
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

    // `tonus top --remote` shows them in the terminal. A loop starved by the
    // shared machine may fault and re-enable meanwhile (its driver's safety
    // doing its job), so a frame is taken again until both are active.
    let started = Instant::now();
    loop {
        let out = sb.run(&["top", "--remote", &ea, "--remote", &eb, "--once"]);
        assert!(out.status.success(), "{}", common::stderr(&out));
        let text = String::from_utf8_lossy(&out.stdout).to_string();
        let shown = |h: &str, t: &str| {
            text.lines().any(|l| {
                l.starts_with(h)
                    && l.contains(t)
                    && l.contains("active")
                    && l.contains("transparency")
            })
        };
        if shown("host-a", "a-1") && shown("host-b", "b-1") {
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "both trainers active in `tonus top --remote` (within 20 s); the last frame:\n{text}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }

    // Recording host b's trainer from here, while it is e-stopped below,
    // until the test ends it (Ctrl-C) once the e-stop has latched.
    let recording = sb.dir.join("remote-{host}-{trainer}.mcap");
    let recorder = sb
        .tonus()
        .env("TONUS_NAMESPACE", &ns_c)
        .args(["record", "--remote", &eb, "--trainer", "host-b/b-1", "-o"])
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
    // The session's status follows the behaviour host's within its period.
    let behaviour_of_a = || status_in(&sb, &ns_a)["trainers"][0]["behaviour"].clone();
    wait(
        Duration::from_secs(5),
        &format!("a-1 on lead-pipe after {body}"),
        || {
            behaviour_of_a()
                .as_str()
                .is_some_and(|b| b.starts_with("lead-pipe"))
        },
    );
    let b = status_in(&sb, &ns_b);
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
    wait(
        Duration::from_secs(5),
        &format!("a-1 on lead-pipe (UPDRS 3) after {body}"),
        || behaviour_of_a() == "lead-pipe (UPDRS 3)",
    );

    // An e-stop at the station reaches host b's driver (no token needed).
    std::thread::sleep(Duration::from_secs(2));
    let (code, body) = http(&st, "POST", "/api/remote/host-b/b-1/estop", None, "{}");
    assert_eq!(code, 200, "{body}");
    wait(Duration::from_secs(10), "b-1 latched by its e-stop", || {
        status_in(&sb, &ns_b)["trainers"][0]["state"] == "fault"
    });
    // The bridge publishes the latch with its next heartbeat (every 100 ms).
    std::thread::sleep(Duration::from_secs(1));
    unsafe { libc::kill(recorder.id() as i32, libc::SIGINT) };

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

    // The station dies.
    unsafe { libc::kill(station.id() as i32, libc::SIGKILL) };
    let mut station = station;
    let _ = station.wait();

    // The loops never noticed, as they report it themselves: never paused,
    // never off but for the e-stop asked, no watchdog trip.
    let (sa, sbm) = (common::interrupt(run_a), common::interrupt(run_b));
    for (s, estops) in [(&sa, 0), (&sbm, 1)] {
        assert_eq!(s["ended"], "stopped by signal 2", "{s}");
        let d = &s["trainers"][0]["driver"];
        assert!(d["cycles"].as_u64().is_some_and(|c| c > 1000), "{d}");
        assert_eq!(d["estops"], estops, "{d}");
        loop_never_noticed(d, estops);
    }
    stop(bridge_a);
    for ns in [&ns_a, &ns_b, &ns_c] {
        let left = common::shm_files_with_prefix(&format!("{ns}."));
        assert!(left.is_empty(), "{left:?}");
    }
}

/// What a driver's report shows of a loop that the network's troubles never
/// reached: its longest pause between states within what a loaded machine
/// stalls a timer by, off only for the `estops` e-stops asked and the
/// machine's own stalls (each resumed by the driver itself).
fn loop_never_noticed(driver: &serde_json::Value, estops: u64) {
    let gap_ms = driver["max_state_gap_us"].as_f64().unwrap_or(f64::INFINITY) * 1e-3;
    assert!(
        gap_ms <= tonus_fault_injection::BYSTANDER_GAP_MS,
        "paused {gap_ms} ms: {driver}"
    );
    let off = driver["off_intervals"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    let asked = off.iter().filter(|x| x["cause"] == "e-stop").count() as u64;
    assert_eq!(asked, estops, "{driver}");
    assert!(
        off.iter()
            .all(|x| x["cause"] == "e-stop" || tonus_roles::OffInterval::machine_stall_json(x)),
        "{driver}"
    );
}

/// A Zenoh peer of the test's own, connected to `endpoint` (`config`: a
/// Zenoh configuration file, as `--zenoh-config` takes it).
fn peer(runtime: &tokio::runtime::Runtime, endpoint: &str) -> zenoh::Session {
    runtime.block_on(async {
        // As a station without a lab's configuration: only this endpoint,
        // no peers learnt from peers (which would reach the bridge around
        // a cut link), listening nowhere.
        let mut c = zenoh::Config::default();
        for (key, value) in [
            ("scouting/multicast/enabled", "false".to_string()),
            (
                "scouting/gossip/autoconnect",
                "{ router: [], peer: [] }".into(),
            ),
            ("listen/endpoints", "[]".into()),
            ("connect/endpoints", format!("[\"{endpoint}\"]")),
        ] {
            c.insert_json5(key, &value).unwrap();
        }
        zenoh::open(c).await.unwrap()
    })
}

/// A TCP relay on loopback to `target`, as a network between a station and
/// a bridge: (its port, a switch that cuts it: every connection it carries
/// is shut, and new ones are refused, as when a network drops).
fn relay(target: String) -> (u16, impl Fn()) {
    use std::sync::{Arc, Mutex, atomic::AtomicBool, atomic::Ordering};
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let carried: Arc<Mutex<Vec<std::net::TcpStream>>> = Arc::default();
    let down = Arc::new(AtomicBool::new(false));
    let (kept, is_down) = (carried.clone(), down.clone());
    std::thread::spawn(move || {
        for client in listener.incoming().flatten() {
            if is_down.load(Ordering::SeqCst) {
                continue;
            }
            let Ok(server) = std::net::TcpStream::connect(&target) else {
                continue;
            };
            for (mut from, mut to) in [
                (client.try_clone().unwrap(), server.try_clone().unwrap()),
                (server.try_clone().unwrap(), client.try_clone().unwrap()),
            ] {
                std::thread::spawn(move || {
                    let _ = std::io::copy(&mut from, &mut to);
                    let _ = to.shutdown(std::net::Shutdown::Both);
                });
            }
            kept.lock().unwrap().extend([client, server]);
        }
    });
    let cut = move || {
        down.store(true, Ordering::SeqCst);
        for c in carried.lock().unwrap().iter() {
            let _ = c.shutdown(std::net::Shutdown::Both);
        }
    };
    (port, cut)
}

/// Every answer to a query of `key` with `payload` (15 s at most).
async fn ask(z: &zenoh::Session, key: &str, payload: &str) -> Vec<serde_json::Value> {
    let replies = z
        .get(key)
        .payload(payload.to_string())
        .timeout(Duration::from_secs(15))
        .await
        .unwrap();
    let mut out = Vec::new();
    while let Ok(r) = replies.recv_async().await {
        if let Ok(s) = r.result() {
            out.push(serde_json::from_str(&s.payload().try_to_string().unwrap()).unwrap());
        }
    }
    out
}

#[test]
fn a_query_storm_is_refused_beyond_the_rate_and_never_reaches_the_loop() {
    let sb = Sandbox::new("zstorm");
    let reap = Reap(
        std::sync::Mutex::new(Vec::new()),
        vec![format!("{}.", sb.namespace)],
    );
    let token = sb.write("t.token", "storm-token-0123456789abcdef\n");
    std::fs::set_permissions(&token, std::os::unix::fs::PermissionsExt::from_mode(0o600)).unwrap();
    let run = sb
        .tonus()
        .arg("run")
        .arg(session_with(
            &sb,
            "storm-room",
            "s-1",
            "crossfade_ms = 3000\n",
        ))
        .args(["--duration", &SECONDS.to_string(), "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    reap.add(&run);
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let (bridge, _) = serve(
        &sb,
        &sb.namespace,
        &[
            "--token-file",
            token.to_str().unwrap(),
            "--zenoh-listen",
            &endpoint,
            "--host",
            "storm",
        ],
    );
    reap.add(&bridge);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let z = peer(&runtime, &endpoint);
    wait(
        Duration::from_secs(20),
        "the bridge answers, the trainer active",
        || {
            runtime
                .block_on(ask(&z, "tonus/storm/status", "{}"))
                .first()
                .is_some_and(|v| v["status"]["trainers"][0]["state"] == "active")
        },
    );
    std::thread::sleep(Duration::from_millis(1500)); // the bucket refills

    // 400 control queries at once, without a token.
    let storm = |n: usize| -> Vec<tokio::task::JoinHandle<Vec<serde_json::Value>>> {
        (0..n)
            .map(|_| {
                let z = z.clone();
                runtime.spawn(async move { ask(&z, "tonus/storm/s-1/release", "{}").await })
            })
            .collect()
    };
    let sent = std::time::Instant::now();
    let answers: Vec<serde_json::Value> = runtime.block_on(async {
        let mut all = Vec::new();
        for t in storm(400) {
            all.extend(t.await.unwrap());
        }
        all
    });
    // Every query reached the bridge within this span (however slowly a
    // loaded machine sent them): what its bucket could let through in it.
    let span_s = sent.elapsed().as_secs_f64();
    assert_eq!(answers.len(), 400, "every query is answered");
    let rate = answers
        .iter()
        .filter(|v| {
            v["message"]
                .as_str()
                .is_some_and(|m| m.contains("at most 50 queries a second"))
        })
        .count();
    let token_refusals = answers
        .iter()
        .filter(|v| {
            v["message"]
                .as_str()
                .is_some_and(|m| m.contains("needs the station's token"))
        })
        .count();
    assert!(answers.iter().all(|v| v["ok"] == false));
    // At most a full bucket and what refilled during the span got through
    // to the token check; the rest were refused for the rate.
    let most = QUERIES_PER_S * (1.0 + span_s);
    assert!(
        token_refusals as f64 <= most.floor() && rate > 0,
        "{rate} refused for the rate, {token_refusals} for the token in {span_s} s"
    );
    assert_eq!(rate + token_refusals, 400);

    // An e-stop during a storm still goes through: it has its own bucket.
    let during = storm(200);
    let estop = runtime.block_on(async {
        let estop = ask(&z, "tonus/storm/s-1/estop", "{}").await;
        for t in during {
            t.await.unwrap();
        }
        estop
    });
    assert_eq!(estop.len(), 1);
    assert_eq!(estop[0]["ok"], true, "{}", estop[0]);
    std::thread::sleep(Duration::from_millis(1500)); // the bucket refills
    let token = r#"{"token":"storm-token-0123456789abcdef"}"#;
    let released = runtime.block_on(ask(&z, "tonus/storm/s-1/release", token));
    assert_eq!(released[0]["ok"], true, "{released:?}");

    // An e-stop is answered while a swap (a 3 s cross-fade) is still under
    // way: queries do not wait for one another.
    let swapping = {
        let z = z.clone();
        runtime.spawn(async move {
            ask(
                &z,
                "tonus/storm/s-1/swap",
                r#"{"token":"storm-token-0123456789abcdef","behaviour":"lead-pipe"}"#,
            )
            .await
        })
    };
    std::thread::sleep(Duration::from_millis(300));
    let estop = runtime.block_on(ask(&z, "tonus/storm/s-1/estop", "{}"));
    assert_eq!(estop[0]["ok"], true, "{estop:?}");
    assert!(
        !swapping.is_finished(),
        "the e-stop was answered only after the swap"
    );
    let swapped = runtime.block_on(swapping).unwrap();
    assert_eq!(swapped.len(), 1, "{swapped:?}");

    // A station whose network drops: its link to the bridge is cut mid-way.
    let (relayed, cut) = relay(endpoint.trim_start_matches("tcp/").to_string());
    let far = peer(&runtime, &format!("tcp/127.0.0.1:{relayed}"));
    wait(
        Duration::from_secs(10),
        "the bridge answers through the relay",
        || {
            !runtime
                .block_on(ask(&far, "tonus/storm/status", "{}"))
                .is_empty()
        },
    );
    cut();
    std::thread::sleep(Duration::from_secs(1));
    assert!(
        runtime
            .block_on(ask(&far, "tonus/storm/status", "{}"))
            .is_empty(),
        "answered over a cut link"
    );
    // The bridge carries on for the others.
    assert_eq!(
        runtime.block_on(ask(&z, "tonus/storm/status", "{}")).len(),
        1
    );

    runtime.block_on(async {
        far.close().await.unwrap();
        z.close().await.unwrap()
    });
    drop(runtime);
    // The loop never saw any of it: both e-stops counted, and by its own
    // account never paused, never off but for them, no watchdog trip.
    let s = common::interrupt(run);
    assert_eq!(s["ended"], "stopped by signal 2", "{s}");
    let d = &s["trainers"][0]["driver"];
    assert!(d["cycles"].as_u64().is_some_and(|c| c > 1000), "{d}");
    assert_eq!(d["estops"], 2, "{d}");
    loop_never_noticed(d, 2);
    stop(bridge);
    let left = common::shm_files_with_prefix(&format!("{}.", sb.namespace));
    assert!(left.is_empty(), "{left:?}");
}

/// `openssl` with `args` in `dir`; fails the test, saying so, when it is
/// missing (scripts/setup-tools installs it).
fn openssl(dir: &std::path::Path, args: &[&str]) {
    let out = std::process::Command::new("openssl")
        .current_dir(dir)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("openssl is needed for this test (scripts/setup-tools): {e}"));
    assert!(
        out.status.success(),
        "openssl {args:?}: {}",
        common::stderr(&out)
    );
}

/// A certificate authority `name` in `dir`, and a certificate for
/// `localhost` it signs: (ca.pem, cert.pem, key.pem).
fn lab_certificates(dir: &std::path::Path, name: &str) -> [std::path::PathBuf; 3] {
    let f = |s: &str| format!("{name}-{s}");
    openssl(
        dir,
        &[
            "req",
            "-x509",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-days",
            "2",
            "-subj",
            &format!("/CN={name} CA"),
            "-keyout",
            &f("ca.key"),
            "-out",
            &f("ca.pem"),
        ],
    );
    openssl(
        dir,
        &[
            "req",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-subj",
            "/CN=localhost",
            "-keyout",
            &f("host.key"),
            "-out",
            &f("host.csr"),
        ],
    );
    std::fs::write(
        dir.join(f("ext.cnf")),
        "subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n\
         keyUsage=digitalSignature,keyEncipherment\nextendedKeyUsage=serverAuth,clientAuth\n",
    )
    .unwrap();
    openssl(
        dir,
        &[
            "x509",
            "-req",
            "-in",
            &f("host.csr"),
            "-CA",
            &f("ca.pem"),
            "-CAkey",
            &f("ca.key"),
            "-CAcreateserial",
            "-days",
            "2",
            "-extfile",
            &f("ext.cnf"),
            "-out",
            &f("host.pem"),
        ],
    );
    ["ca.pem", "host.pem", "host.key"].map(|s| dir.join(f(s)))
}

/// The shipped Zenoh configuration (profiles/zenoh/lab.json5) as a lab fills
/// it in: its CA and host certificate (`ca`, `cert`, `key`), its user and
/// password (`user`) and the peers it accepts (`dictionary`), each left out
/// when not given; the listen endpoint is the bridge's `--zenoh-listen`.
/// Each line replaced must be in the shipped file as written.
fn lab_config(
    ca: &std::path::Path,
    cert: &std::path::Path,
    key: &std::path::Path,
    user: Option<(&str, &str)>,
    dictionary: Option<&std::path::Path>,
) -> String {
    let mut text =
        std::fs::read_to_string(common::root().join("profiles/zenoh/lab.json5")).unwrap();
    let mut replace = |from: &str, to: String| {
        assert!(
            text.contains(from),
            "profiles/zenoh/lab.json5 has no {from:?}"
        );
        text = text.replace(from, &to);
    };
    replace(
        "  listen: { endpoints: [\"tls/0.0.0.0:7447\"] },\n",
        String::new(),
    );
    replace("/etc/tonus/lab-ca.pem", ca.display().to_string());
    replace("/etc/tonus/this-host.pem", cert.display().to_string());
    replace("/etc/tonus/this-host.key", key.display().to_string());
    let (u, p) = user.unwrap_or_default();
    replace(
        "        user: \"bench-1\",\n        password: \"change-me\",\n",
        if user.is_some() {
            format!("        user: \"{u}\",\n        password: \"{p}\",\n")
        } else {
            String::new()
        },
    );
    replace(
        "        dictionary_file: \"/etc/tonus/lab-users.txt\",\n",
        dictionary.map_or(String::new(), |d| {
            format!("        dictionary_file: \"{}\",\n", d.display())
        }),
    );
    text
}

#[test]
fn a_bridge_answers_only_peers_the_labs_configuration_authenticates() {
    let sb = Sandbox::new("zauth");
    let reap = Reap(
        std::sync::Mutex::new(Vec::new()),
        vec![format!("{}.", sb.namespace)],
    );
    let [ca, cert, key] = lab_certificates(&sb.dir, "lab");
    let [_, rogue_cert, rogue_key] = lab_certificates(&sb.dir, "rogue");
    let users = sb.write("lab-users.txt", "station:right-password\n");
    let bridge_config = sb.write(
        "bridge.json5",
        &lab_config(
            &ca,
            &cert,
            &key,
            Some(("bench-1", "bench-password")),
            Some(&users),
        ),
    );
    let run = sb
        .tonus()
        .arg("run")
        .arg(session(&sb, "auth-room", "x-1"))
        .args(["--duration", &SECONDS.to_string(), "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    reap.add(&run);
    let port = free_port();
    let (bridge, _) = serve(
        &sb,
        &sb.namespace,
        &[
            "--zenoh-config",
            bridge_config.to_str().unwrap(),
            "--zenoh-listen",
            &format!("tls/localhost:{port}"),
            "--host",
            "bench-1",
        ],
    );
    reap.add(&bridge);
    let tls = format!("tls/localhost:{port}");
    let status = |endpoint: &str, config: Option<&std::path::Path>| {
        let mut args = vec!["status", "--remote", endpoint, "--json"];
        let c;
        if let Some(p) = config {
            c = p.display().to_string();
            args.extend(["--zenoh-config", &c]);
        }
        let out = sb.run(&args);
        eprintln!(
            "status --remote {endpoint} {config:?}: {}",
            common::stderr(&out)
        );
        (out.status.success(), common::json_any(&out))
    };

    // The station the lab configured: its certificate, its user.
    let good = sb.write(
        "station.json5",
        &lab_config(&ca, &cert, &key, Some(("station", "right-password")), None),
    );
    wait(
        Duration::from_secs(20),
        "the lab's station sees the bridge's trainer",
        || {
            let (ok, v) = status(&tls, Some(&good));
            ok && v["hosts"][0]["status"]["trainers"][0]["state"] == "active"
        },
    );

    // Refused, each: no TLS at all; a wrong password; no user; a
    // certificate another CA signed.
    let wrong = sb.write(
        "wrong.json5",
        &lab_config(&ca, &cert, &key, Some(("station", "wrong-password")), None),
    );
    let nobody = sb.write("nobody.json5", &lab_config(&ca, &cert, &key, None, None));
    let rogue = sb.write(
        "rogue.json5",
        &lab_config(
            &ca,
            &rogue_cert,
            &rogue_key,
            Some(("station", "right-password")),
            None,
        ),
    );
    let plain = format!("tcp/127.0.0.1:{port}");
    for (what, endpoint, config) in [
        ("plain TCP", plain.as_str(), None),
        ("a wrong password", tls.as_str(), Some(wrong.as_path())),
        ("no user", tls.as_str(), Some(nobody.as_path())),
        ("a rogue certificate", tls.as_str(), Some(rogue.as_path())),
    ] {
        let (ok, v) = status(endpoint, config);
        eprintln!("{what}: {v}");
        assert!(!ok, "{what}: the bridge answered: {v}");
        assert_eq!(v["hosts"], serde_json::json!([]), "{what}: {v}");
    }
    stop(bridge);
    unsafe { libc::kill(run.id() as i32, libc::SIGTERM) };
    let _ = run.wait_with_output();
    let left = common::shm_files_with_prefix(&format!("{}.", sb.namespace));
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn the_bridges_settings_are_checked_before_anything_starts() {
    let sb = Sandbox::new("zcheck");
    let base = common::elbow_session("lockstep", "name = \"transparency\"", common::EXAMINER);
    let check = |extra: &str| {
        let f = sb.write(
            "s.toml",
            &base.replace("[session]\n", &format!("[session]\n{extra}\n")),
        );
        let out = sb.run(&["check", f.to_str().unwrap()]);
        let text = format!(
            "{}{}",
            common::stderr(&out),
            String::from_utf8_lossy(&out.stdout)
        );
        (out.status.success(), text)
    };
    let (ok, text) = check(
        "serve = \"127.0.0.1:0\"\nzenoh_listen = [\"tcp/127.0.0.1:7447\"]\nzenoh_rate_hz = 50",
    );
    assert!(ok, "{text}");
    for (extra, says) in [
        ("zenoh_listen = [\"tcp/127.0.0.1:7447\"]", "set `serve` too"),
        (
            "serve = \"127.0.0.1:0\"\nzenoh_listen = [\"udp/127.0.0.1\"]",
            "is no Zenoh endpoint",
        ),
        (
            "serve = \"127.0.0.1:0\"\nzenoh_config = \"nowhere.json5\"",
            "does not exist",
        ),
        (
            "serve = \"127.0.0.1:0\"\nzenoh_host = \"bench 3\"",
            "a host name holds",
        ),
        (
            "serve = \"127.0.0.1:0\"\nzenoh_rate_hz = 5000",
            "from 1 to 1000",
        ),
        (
            "serve = \"127.0.0.1:0\"\nzenoh_rate_hz = 1e-320",
            "from 1 to 1000",
        ),
        (
            "serve = \"127.0.0.1:0\"\nzenoh_rate_hz = 0",
            "zenoh_rate_hz",
        ),
    ] {
        let (ok, text) = check(extra);
        assert!(!ok, "{extra}: accepted");
        assert!(
            text.contains("s.toml:") && text.contains(says),
            "{extra}: {text}"
        );
    }
    // The command line refuses the same, saying which option.
    for (args, says) in [
        (
            &[
                "serve",
                "--zenoh-listen",
                "tcp/127.0.0.1:1",
                "--zenoh-rate-hz",
                "0",
            ][..],
            "a rate from 1 to 1000 Hz",
        ),
        (
            &[
                "serve",
                "--zenoh-connect",
                "tcp/127.0.0.1:1",
                "--zenoh-config",
                "nowhere.json5",
            ],
            "no such file",
        ),
        (
            &[
                "record",
                "--remote",
                "tcp/127.0.0.1:1",
                "--trainer",
                "nohost",
                "-o",
                "x.mcap",
            ],
            "HOST/TRAINER",
        ),
    ] {
        let out = sb.run(args);
        let err = common::stderr(&out);
        assert!(
            !out.status.success() && err.contains(says),
            "{args:?}: {err}"
        );
    }
}

/// `tonus bench remote`: both links' figures, the state's age, the bytes per
/// trainer, and the loops beside the bridge.
#[test]
fn bench_remote_prints_the_bridges_figures() {
    let sb = Sandbox::new("bremote");
    let v = common::json(&sb.run(&["bench", "remote", "--seconds", "5", "--json"]));
    assert!(v["loops"]["cycles"].as_u64().unwrap() > 3 * 3500, "{v}");
    for link in ["loopback", "delayed"] {
        for k in [
            "estop_query_to_driver_latched_ms",
            "release_query_to_output_on_ms",
            "swap_query_to_takeover_ms",
        ] {
            assert_eq!(v[link][k]["n"], 6, "{link} {k}: {v}");
        }
    }
    // The delayed link holds each byte 25 ms each way: an e-stop's query and
    // its answer cross it once each, so it takes at least 50 ms in all.
    let delayed = v["delayed"]["estop_query_to_driver_latched_ms"]["p50"]
        .as_f64()
        .unwrap();
    assert!(delayed >= 50.0, "{v}");
    // About 100 states a second per trainer, as decimated.
    let states = v["network_per_trainer"]["state"]["messages_per_trainer_s"]
        .as_f64()
        .unwrap();
    assert!((50.0..=110.0).contains(&states), "{v}");
    // Whether tc's netem works here, asked of tc itself: the bench says the same.
    let netem = std::process::Command::new("unshare")
        .args([
            "-rn",
            "sh",
            "-c",
            "ip link set lo up && tc qdisc add dev lo root netem delay 1ms",
        ])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    let said = v["netem"].as_str().unwrap_or_default();
    if netem {
        assert_eq!(said, "available", "{v}");
    } else {
        assert!(said.starts_with("not available here: "), "{v}");
    }
    let left = sb.shm_files();
    assert!(left.is_empty(), "{left:?}");
}
