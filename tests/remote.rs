//! Beyond one host, over Zenoh on loopback: two sessions in separate
//! namespaces stand in for two hosts, each with its bridge
//! (`tonus serve --zenoh-listen`), and a station connected to both
//! (`tonus serve --zenoh-connect`).

mod common;

use common::Sandbox;
use common::browser::http;
use std::io::BufRead;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

const SECONDS: u32 = 30;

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

    // An e-stop at the station reaches host b's driver (no token needed).
    let (code, body) = http(&st, "POST", "/api/remote/host-b/b-1/estop", None, "{}");
    assert_eq!(code, 200, "{body}");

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
