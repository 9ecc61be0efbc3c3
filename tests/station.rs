//! The instructor's station (`tonus serve`), tested in headless Chromium as
//! a person uses it: a three-trainer session started with `[session] serve`,
//! the page loaded, every trainer seen, its trace moving, a swap from the
//! form, a refused parameter, the e-stop button, a control action without the
//! token, and the classification test run to its result with the answers
//! typed in the page. Screenshots are saved where the test prints.

mod common;

use common::Sandbox;
use common::browser::{Browser, http, http_bytes};
use std::io::BufRead;
use std::process::Stdio;
use std::time::{Duration, Instant};

const TRAINERS: [&str; 3] = ["bench-1", "bench-2", "bench-3"];

fn room_session(sb: &Sandbox) -> std::path::PathBuf {
    let mut text =
        "[session]\nname = \"skills-lab\"\nclock = \"realtime\"\nrecord = \"room.mcap\"\n\
         serve = \"127.0.0.1:0\"\nserve_token_file = \"station.token\"\n"
            .to_string();
    for id in TRAINERS {
        text.push_str(&format!(
            "\n[[trainer]]\nid = \"{id}\"\nprofile = \"{}\"\n\n[trainer.behaviour]\nname = \"transparency\"\n\n\
             [trainer.operator]\n{}\n",
            common::elbow_profile().display(),
            common::examiner(200)
        ));
    }
    sb.write("room.toml", &text)
}

/// The station's address and token, from the lines it prints (on the
/// session's stderr, so the run's `--json` stays one object).
fn station_lines(
    child: &mut std::process::Child,
) -> (String, String, std::sync::mpsc::Receiver<String>) {
    let err = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(err).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let (mut addr, mut token) = (None, None);
    let started = Instant::now();
    while addr.is_none() || token.is_none() {
        let line = rx
            .recv_timeout(Duration::from_secs(30).saturating_sub(started.elapsed()))
            .expect("the station printed its address and token within 30 s");
        if let Some(rest) = line.strip_prefix("tonus serve: http://") {
            addr = rest.split('/').next().map(String::from);
        }
        if line.starts_with("token for control actions") {
            token = line.rsplit(": ").next().map(|t| t.trim().to_string());
        }
    }
    (addr.unwrap(), token.unwrap(), rx)
}

fn status(sb: &Sandbox) -> serde_json::Value {
    common::json(&sb.run(&["status", "--json"]))
}

fn trainer<'a>(s: &'a serde_json::Value, id: &str) -> &'a serde_json::Value {
    s["trainers"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["id"] == id)
        .unwrap_or_else(|| panic!("no {id} in {s}"))
}

fn screenshot(b: &mut Browser, name: &str) {
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("station-screenshots");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    b.screenshot(&path);
    println!("screenshot: {}", path.display());
}

/// The answer a trainee gives for a condition label: the right behaviour,
/// with the severity one step off for lead-pipe, so the matrices are not trivial.
fn answer_for(label: &str) -> String {
    let w: Vec<&str> = label.split_whitespace().collect();
    match w.as_slice() {
        ["Healthy"] => "healthy".into(),
        ["LR", _, "1"] => "lead-pipe 2".into(),
        ["LR", _, s] => format!("lead-pipe {s}"),
        ["CR", _, s] => format!("cogwheel {s}"),
        ["Biceps", "SP", _, s] => format!("biceps-spasticity {s}"),
        ["Triceps", "SP", _, s] => format!("triceps-spasticity {s}"),
        _ => panic!("{label}"),
    }
}

#[test]
fn the_station_runs_a_three_trainer_room_in_a_browser() {
    let sb = Sandbox::new("station");
    let session = room_session(&sb);
    let mut child = sb
        .tonus()
        .arg("run")
        .arg(&session)
        .args(["--duration", "240", "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (addr, token, _lines) = station_lines(&mut child);
    // The token file is the owner's only.
    let mode = std::os::unix::fs::PermissionsExt::mode(
        &std::fs::metadata(sb.dir.join("station.token"))
            .unwrap()
            .permissions(),
    );
    assert_eq!(mode & 0o777, 0o600, "token file mode {mode:o}");
    for id in TRAINERS {
        common::wait_for_trainer(&sb, id, 4);
    }
    let url = format!("http://{addr}/");
    let mut b = Browser::launch(&sb.dir);
    b.goto(&url);

    // Every trainer appears, active.
    b.wait_for(
        "[...document.querySelectorAll('.trainer')].filter(c => c.querySelector('.state').textContent.startsWith('active')).length === 3",
        Duration::from_secs(20),
        "three active trainers on the page",
    );
    let ids = b.eval("[...document.querySelectorAll('.trainer')].map(c => c.dataset.id).sort()");
    assert_eq!(ids, serde_json::json!(TRAINERS));
    // Each readout says its unit: the elbow trainer's joint is revolute.
    let units = b.eval(
        "(c => [c.querySelector('.position-unit').textContent, ...[...c.querySelectorAll('.effort-unit')].map(u => u.textContent)])(document.querySelector('.trainer[data-id=\"bench-1\"]'))",
    );
    assert_eq!(units, serde_json::json!(["rad", "N·m", "N·m"]));
    // How each loop is scheduled, as the trainer's card says it (this
    // machine allows real time: tests/realtime.rs).
    let rt =
        b.eval("document.querySelector('.trainer[data-id=\"bench-1\"] .realtime').textContent");
    let rt = rt.as_str().unwrap_or_default();
    assert!(
        rt.starts_with("real time: driver fifo 49")
            && rt.contains("controller fifo 48")
            && rt.contains("host fifo 46")
            && rt.contains("locked"),
        "{rt}"
    );

    // The trace moves: frames keep arriving, the angle the page shows
    // changes, and the trace is drawn. (How fast a browser on a loaded
    // machine draws is `tonus bench station`'s figure, not a bound here.)
    let before =
        b.eval("[window.tonus.frames, window.tonus.trainers.get('bench-1').samples.slice(-1)[0]]");
    let started = Instant::now();
    loop {
        std::thread::sleep(Duration::from_millis(200));
        let now = b.eval(
            "[window.tonus.frames, window.tonus.trainers.get('bench-1').samples.slice(-1)[0], window.tonus.drawn]",
        );
        let frames = now[0].as_f64().unwrap_or(0.0) - before[0].as_f64().unwrap_or(0.0);
        if frames >= 20.0 && now[1][1] != before[1][1] && now[2].as_f64().unwrap_or(0.0) > 15.0 {
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "the page did not move: {before} then {now}"
        );
    }
    screenshot(&mut b, "main.png");

    // Without the token the page is read-only, and the station refuses a
    // control action sent without it.
    assert_eq!(b.text("#mode"), "read-only");
    let (code, body) = http(
        &addr,
        "POST",
        "/api/trainers/bench-2/swap",
        None,
        r#"{"behaviour":"lead-pipe"}"#,
    );
    assert_eq!(code, 401, "{body}");
    assert!(body.contains("needs the station's token"), "{body}");
    let (code, _) = http(
        &addr,
        "POST",
        "/api/trainers/bench-2/swap",
        Some("0123456789abcdef0123"),
        r#"{"behaviour":"lead-pipe"}"#,
    );
    assert_eq!(code, 401);
    assert_eq!(
        trainer(&status(&sb), "bench-2")["behaviour"],
        "transparency"
    );

    // With it: the form, built from the plugin's declared parameters.
    b.fill("#token", &token);
    b.click("#token-use");
    b.wait_for(
        "document.querySelector('#mode').textContent === 'control on'",
        Duration::from_secs(5),
        "control on",
    );
    b.wait_for(
        "document.querySelectorAll('#swap-plugin option').length > 3",
        Duration::from_secs(10),
        "the plugins listed",
    );
    b.fill("#swap-trainer", "bench-2");
    b.fill("#swap-plugin", "lead-pipe");
    b.wait_for(
        "document.querySelector('#swap-fields [name=updrs]')",
        Duration::from_secs(5),
        "lead-pipe's form",
    );
    let label = b.text("#swap-fields");
    assert!(
        label.contains("tau_avg_flexion_nm (N·m)") && label.contains("from 0 to 20 N·m"),
        "{label}"
    );

    // A refused parameter shows the same message `tonus swap` gives.
    b.fill("#swap-fields [name=tau_avg_flexion_nm]", "50");
    b.click("#swap-submit");
    let refused = b
        .wait_for(
            "document.querySelector('#swap-message.refused') && document.querySelector('#swap-message').textContent",
            Duration::from_secs(15),
            "the refusal shown",
        )
        .as_str()
        .unwrap()
        .to_string();
    let cli = sb.run(&[
        "swap",
        "--trainer",
        "bench-2",
        "lead-pipe",
        "--set",
        "tau_avg_flexion_nm=50",
        "--json",
    ]);
    let cli = common::json_any(&cli);
    assert_eq!(
        refused,
        cli["message"].as_str().unwrap(),
        "page and `tonus swap` differ"
    );
    assert!(refused.contains("tau_avg_flexion_nm"), "{refused}");
    screenshot(&mut b, "swap-refused.png");

    // A valid swap changes the trainer's behaviour (as `tonus status` says).
    b.fill("#swap-fields [name=tau_avg_flexion_nm]", "");
    b.fill("#swap-fields [name=updrs]", "2");
    b.click("#swap-submit");
    b.wait_for(
        "document.querySelector('#swap-message.ok')",
        Duration::from_secs(15),
        "the swap taken",
    );
    let s = status(&sb);
    let now = trainer(&s, "bench-2")["behaviour"].as_str().unwrap();
    assert!(now.starts_with("lead-pipe"), "{s}");
    b.wait_for(
        "document.querySelector('.trainer[data-id=\"bench-2\"] .params').textContent.includes('updrs=2')",
        Duration::from_secs(5),
        "the new parameters on bench-2's card",
    );

    // The classification test, from the page, on bench-1.
    b.fill("#proto-trainer", "bench-1");
    b.fill("#proto-seed", "7");
    b.click("#proto-start");
    for trial in 1..=15 {
        b.wait_for(
            &format!("document.querySelector('#proto-phase').dataset.phase === 'confirm' && document.querySelector('#proto-n').textContent === '{trial}' && !document.querySelector('#proto-confirm').disabled"),
            Duration::from_secs(30),
            &format!("trial {trial} ready"),
        );
        let condition = b.text("#proto-condition");
        b.click("#proto-confirm");
        b.wait_for(
            "document.querySelector('#proto-phase').dataset.phase === 'answer' && !document.querySelector('#proto-submit').disabled",
            Duration::from_secs(10),
            &format!("trial {trial} waits for its answer"),
        );
        if trial == 1 {
            // A judgement `tonus protocol` would refuse is refused here alike.
            b.fill("#proto-answer", "lead-pipe 9");
            b.click("#proto-submit");
            b.wait_for(
                "document.querySelector('#proto-message.refused')",
                Duration::from_secs(5),
                "a bad answer refused",
            );
        }
        b.fill("#proto-answer", &answer_for(&condition));
        b.click("#proto-submit");
    }
    b.wait_for(
        "document.querySelector('#proto-phase').dataset.phase === 'done' && !document.querySelector('#proto-result').hidden",
        Duration::from_secs(30),
        "the test's result",
    );
    let result = b.text("#proto-result");
    // Every behaviour named right; lead-pipe 1 answered 2: 14 of 15 right.
    assert!(
        result.contains("93.3 % right") && result.contains("100.0 % behaviour right"),
        "{result}"
    );
    let saved = b.text("#proto-result .saved");
    let saved = saved.trim_start_matches("saved to ").to_string();
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&saved).unwrap()).unwrap();
    assert_eq!(file["seed"], 7);
    assert_eq!(file["trainer"], "bench-1");
    assert!(
        saved.ends_with("room-bench-1.classification.json"),
        "{saved}"
    );
    screenshot(&mut b, "protocol-result.png");

    // Recordings: listed, downloadable, plotted.
    let (code, body) = http(&addr, "GET", "/api/recordings", None, "");
    assert_eq!(code, 200, "{body}");
    let list: serde_json::Value = serde_json::from_str(&body).unwrap();
    let names: Vec<&str> = list["recordings"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|r| r["name"].as_str())
        .collect();
    for id in TRAINERS {
        assert!(
            names.contains(&format!("room-{id}.mcap").as_str()),
            "{names:?}"
        );
    }
    assert!(
        names.contains(&"room-bench-1.classification.json"),
        "{names:?}"
    );
    let first = &list["recordings"][0];
    let (code, body) = http_bytes(&addr, first["file"].as_str().unwrap());
    assert_eq!(code, 200);
    assert!(body.starts_with(b"\x89MCAP0\r\n"), "not an MCAP file");
    let (code, png) = http_bytes(&addr, first["plot"].as_str().unwrap());
    assert_eq!(code, 200, "{}", String::from_utf8_lossy(&png));
    assert!(png.starts_with(b"\x89PNG"), "the plot is no PNG");
    b.wait_for(
        "[...document.querySelectorAll('#recordings a')].some(a => a.textContent === 'room-bench-1.mcap')",
        Duration::from_secs(10),
        "the recordings on the page",
    );

    // Restart, with the controller chosen, brings bench-2's controller back
    // as a new process (the trainer is active again).
    b.eval(
        "document.querySelector('.trainer[data-id=\"bench-2\"] .role').value = 'controller'; true",
    );
    b.click(".trainer[data-id=\"bench-2\"] .restart");
    b.wait_for(
        "[...document.querySelectorAll('#log li.ok')].some(li => li.textContent.includes('restarting the controller of bench-2'))",
        Duration::from_secs(10),
        "the restart answered on the page",
    );
    b.wait_for(
        "document.querySelector('.trainer[data-id=\"bench-2\"] .stats').textContent.includes('restarts 1') && document.querySelector('.trainer[data-id=\"bench-2\"] .state').textContent.includes('active')",
        Duration::from_secs(20),
        "bench-2 shown active again after one restart",
    );

    // The e-stop button turns bench-3's output off (no token needed).
    b.eval("sessionStorage.clear(); window.tonus.token = ''; true");
    b.click(".trainer[data-id=\"bench-3\"] .estop");
    b.wait_for(
        "document.querySelector('.trainer[data-id=\"bench-3\"] .state').textContent.includes('output off')",
        Duration::from_secs(5),
        "bench-3 shown stopped",
    );
    drop(b);

    let summary = common::interrupt(child);
    let driver = |id: &str| &trainer(&summary, id)["driver"];
    assert_eq!(driver("bench-3")["estops"], 1, "{}", driver("bench-3"));
    assert_eq!(driver("bench-1")["estops"], 0);
    assert_eq!(driver("bench-2")["estops"], 0);
    assert_eq!(trainer(&summary, "bench-2")["restarts"], 1, "{summary}");
    assert_eq!(trainer(&summary, "bench-1")["restarts"], 0, "{summary}");
    assert!(
        summary["incidents"]
            .as_array()
            .unwrap()
            .iter()
            .any(|i| i["trainer"] == "bench-2"
                && i["role"] == "controller"
                && i["what"] == "restart requested"),
        "{}",
        summary["incidents"]
    );
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

#[test]
fn the_station_listens_beyond_loopback_only_with_a_token_file() {
    let sb = Sandbox::new("stationbind");
    let out = sb.run(&["serve", "--listen", "0.0.0.0:0"]);
    assert!(!out.status.success());
    let err = common::stderr(&out);
    assert!(err.contains("needs --token-file"), "{err}");
    // A token file others can read is refused.
    let loose = sb.write("loose.token", "0123456789abcdef0123456789abcdef\n");
    let out = sb.run(&[
        "serve",
        "--listen",
        "127.0.0.1:0",
        "--token-file",
        loose.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = common::stderr(&out);
    assert!(err.contains("can be read by others"), "{err}");
    // A token file of another user is refused (making one takes root).
    let foreign = sb.write("foreign.token", "0123456789abcdef0123456789abcdef\n");
    std::fs::set_permissions(
        &foreign,
        std::os::unix::fs::PermissionsExt::from_mode(0o600),
    )
    .unwrap();
    let c = std::ffi::CString::new(foreign.to_str().unwrap()).unwrap();
    // SAFETY: a NUL-terminated path of our own.
    if unsafe { libc::chown(c.as_ptr(), 65534, 65534) } == 0 {
        let out = sb.run(&[
            "serve",
            "--listen",
            "127.0.0.1:0",
            "--token-file",
            foreign.to_str().unwrap(),
        ]);
        assert!(!out.status.success());
        let err = common::stderr(&out);
        assert!(err.contains("belongs to another user"), "{err}");
    } else {
        eprintln!("not root: the check of a token file owned by another user was not run");
    }
    // A session that asks for it is checked before anything starts.
    let bad = sb.write(
        "s.toml",
        &common::elbow_session("lockstep", "name = \"transparency\"", common::EXAMINER)
            .replace("[session]\n", "[session]\nserve = \"0.0.0.0:8080\"\n"),
    );
    let out = sb.run(&["check", bad.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = format!(
        "{}{}",
        common::stderr(&out),
        String::from_utf8_lossy(&out.stdout)
    );
    assert!(
        err.contains("s.toml:") && err.contains("serve_token_file"),
        "{err}"
    );
    // So is `run --serve` beyond loopback, before anything starts.
    let plain = sb.write(
        "plain.toml",
        &common::elbow_session("lockstep", "name = \"transparency\"", common::EXAMINER),
    );
    let out = sb.run(&["run", plain.to_str().unwrap(), "--serve", "0.0.0.0:0"]);
    assert!(!out.status.success());
    let err = common::stderr(&out);
    assert!(
        err.contains("--serve 0.0.0.0:0 is beyond this machine")
            && err.contains("serve_token_file"),
        "{err}"
    );
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// `tonus bench station`: both runs' loop figures, a page's frames, and the
/// e-stop, release and swap costs through the station.
#[test]
fn bench_station_prints_the_loops_with_and_without_the_station() {
    let sb = Sandbox::new("bstation");
    let v = common::json(&sb.run(&[
        "bench",
        "station",
        "--seconds",
        "5",
        "--realtime",
        "on",
        "--load",
        "1",
        "--json",
    ]));
    // The page open in a real headless Chromium, under real time.
    let browser = v["with_browser"].as_array().unwrap();
    assert_eq!(browser.len(), 1, "{v}");
    assert_eq!(browser[0]["realtime"], "on", "{v}");
    assert_eq!(browser[0]["fifo"], true, "{v}");
    assert_eq!(browser[0]["cycles"], 3 * 5000, "{v}");
    assert!(browser[0]["watchdog_trips"].is_u64(), "{v}");
    assert_eq!(v["load"], 1, "{v}");
    for run in ["without_station", "with_station"] {
        let cycles = v[run]["cycles"].as_u64().unwrap();
        // Three trainers at 1 kHz for 5 s, less the start.
        assert!(cycles > 3 * 3500, "{run}: {cycles} cycles: {v}");
        assert!(v[run]["latency_us"]["p50"].as_f64().unwrap() > 0.0, "{v}");
    }
    // The page is live, and never drawn faster than the station sends
    // (its rate is the bench's figure to print, not a bound a loaded
    // machine's browser can be held to).
    let fps = v["page_frames_per_s"].as_f64().unwrap();
    assert!((1.0..=40.0).contains(&fps), "{fps} frames/s");
    for k in [
        "estop_http_to_driver_latched_ms",
        "release_http_to_output_on_ms",
        "swap_http_to_takeover_ms",
    ] {
        assert!(v[k]["n"].as_u64().unwrap() >= 3, "{k}: {v}");
        let p50 = v[k]["p50"].as_f64().unwrap();
        assert!(p50 > 0.0 && p50 < 5000.0, "{k}: {p50} ms");
    }
    // The bench's own namespaces (`<base>-st…`) leave nothing either.
    let left = common::shm_files_with_prefix(&sb.namespace);
    assert!(left.is_empty(), "{left:?}");
}

/// The shipped room session, as a user runs it: three trainers and the
/// station, its token made in the user's runtime folder. The file serves on
/// 127.0.0.1:8080; the test asks `--serve 127.0.0.1:0`, as a user whose
/// 8080 is taken would, so that it never meets another program's port.
#[test]
fn the_shipped_room_session_serves_its_station() {
    let sb = Sandbox::new("room");
    let path = common::root().join("profiles/sessions/room.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains("serve = \"127.0.0.1:8080\""), "{text}");
    let mut child = sb
        .tonus()
        .env("XDG_RUNTIME_DIR", &sb.dir)
        .arg("run")
        .arg(&path)
        .args(["--duration", "6", "--json", "--serve", "127.0.0.1:0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (addr, token, _lines) = station_lines(&mut child);
    assert!(
        addr.starts_with("127.0.0.1:") && addr != "127.0.0.1:0" && addr != "127.0.0.1:8080",
        "{addr}"
    );
    let file = sb.dir.join(format!("tonus-serve-{}.token", sb.namespace));
    assert_eq!(std::fs::read_to_string(&file).unwrap().trim(), token);
    let started = Instant::now();
    let listed = loop {
        let (code, body) = http(&addr, "GET", "/api/state", None, "");
        let v: serde_json::Value = serde_json::from_str(&body).unwrap_or_default();
        let n = v["trainers"].as_array().map_or(0, Vec::len);
        if code == 200 && n == 3 {
            break v;
        }
        assert!(started.elapsed() < Duration::from_secs(10), "{code} {body}");
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_eq!(listed["session"], "skills-lab");
    let out = child.wait_with_output().unwrap();
    let v = common::json(&out);
    assert_eq!(v["ended"], "session complete", "{v}");
    assert_eq!(v["trainers"].as_array().unwrap().len(), 3);
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}
