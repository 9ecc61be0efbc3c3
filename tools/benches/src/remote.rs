//! `tonus bench remote`: what the Zenoh bridge costs and how fast it
//! answers, over loopback and over a link that delays every byte.
//!
//! One real-time session of [`TRAINERS`] trainers, its bridge (`tonus serve
//! --zenoh-listen`), and two Zenoh sessions in this process standing in for
//! a station: one straight to the bridge, one through a relay that holds
//! every byte [`DELAY_MS`] ms each way (`tc netem` is used instead when the
//! kernel has it… it is asked, and the answer printed). Measured: an e-stop
//! query until its answer (the bridge answers once the driver's state shows
//! the latch), a release, a swap until the new behaviour took over, how old
//! a trainer's state is when it arrives (the driver's publish time against
//! this host's monotonic clock), what crosses the network per trainer per
//! second, the bridge's CPU, and the loops' own figures.

use crate::station::{cpu_s, loop_figures, quantiles};
use anyhow::{Context, bail};
use std::collections::BTreeMap;
use std::collections::BTreeSet;
use std::io::{BufRead, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::process::{Child, Command, ExitCode, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tonus_config::Clock;
use tonus_station::hosts::ZenohOptions;
use tonus_station::remote;
use tonus_station::wire::{Answer, Key, StateMessage, StatusAnswer};
use tonus_supervisor::RunOptions;

const TRAINERS: usize = 3;
/// E-stops, releases and swaps measured on each link.
const ACTIONS: usize = 6;
/// The impaired link's delay, each way, ms.
pub const DELAY_MS: u64 = 25;
const HOST: &str = "bench";

/// A TCP relay on loopback that holds every byte `delay` before passing it
/// on, both ways: a slow network without the kernel's help. Returns its
/// port; it serves until the process ends.
pub fn delay_relay(target: String, delay: Duration) -> anyhow::Result<u16> {
    let listener = TcpListener::bind("127.0.0.1:0")?;
    let port = listener.local_addr()?.port();
    std::thread::spawn(move || {
        for client in listener.incoming().flatten() {
            let Ok(server) = TcpStream::connect(&target) else {
                continue;
            };
            for (from, to) in [(&client, &server), (&server, &client)] {
                let (Ok(from), Ok(to)) = (from.try_clone(), to.try_clone()) else {
                    continue;
                };
                pipe(from, to, delay);
            }
        }
    });
    Ok(port)
}

/// Copies `from` to `to`, each chunk `delay` after it was read.
fn pipe(mut from: TcpStream, mut to: TcpStream, delay: Duration) {
    let (tx, rx) = std::sync::mpsc::channel::<(Instant, Vec<u8>)>();
    std::thread::spawn(move || {
        let mut buf = vec![0u8; 64 * 1024];
        while let Ok(n) = from.read(&mut buf) {
            if n == 0 || tx.send((Instant::now(), buf[..n].to_vec())).is_err() {
                break;
            }
        }
    });
    std::thread::spawn(move || {
        for (at, bytes) in rx {
            let due = at + delay;
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
            if to.write_all(&bytes).is_err() {
                break;
            }
        }
        let _ = to.shutdown(std::net::Shutdown::Both);
    });
}

/// Whether `tc netem` can impair a network namespace's loopback here.
pub fn netem_available() -> Result<(), String> {
    let out = Command::new("unshare")
        .args([
            "-rn",
            "sh",
            "-c",
            "ip link set lo up && tc qdisc add dev lo root netem delay 1ms",
        ])
        .output()
        .map_err(|e| format!("unshare: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(String::from_utf8_lossy(&out.stderr).trim().to_string())
    }
}

fn free_port() -> anyhow::Result<u16> {
    Ok(TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

/// Starts the bridge: `tonus serve --zenoh-listen` in `namespace`.
fn start_bridge(
    namespace: &str,
    token_file: &std::path::Path,
    endpoint: &str,
) -> anyhow::Result<Child> {
    let mut child = Command::new(std::env::current_exe()?)
        .args(["--namespace", namespace, "serve", "--listen", "127.0.0.1:0"])
        .arg("--token-file")
        .arg(token_file)
        .args(["--zenoh-listen", endpoint, "--host", HOST])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .context("starting the bridge (tonus serve --zenoh-listen)")?;
    let out = child.stdout.take().context("the bridge's stdout")?;
    let mut lines = std::io::BufReader::new(out).lines();
    for line in lines.by_ref().take(3) {
        if line?.starts_with("bridge:") {
            std::thread::spawn(move || for _ in lines {});
            return Ok(child);
        }
    }
    let _ = child.kill();
    bail!("the bridge did not start")
}

/// What one link measured.
#[derive(Default)]
struct Link {
    estop_ms: Vec<f64>,
    release_ms: Vec<f64>,
    swap_ms: Vec<f64>,
}

/// `tonus bench remote`.
pub fn run(ctx: &tonus_bench_kit::Context, json: bool, seconds: f64) -> anyhow::Result<ExitCode> {
    let namespace = ctx.namespace.as_str();
    if !(seconds.is_finite() && seconds >= 4.0) {
        bail!("--seconds must be 4 or more");
    }
    let dir = std::env::temp_dir().join(format!("tonus-bench-remote-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    tonus_ipc::signals::install();
    let room = crate::station::room(ctx, "bench-remote", TRAINERS)?;
    let (session, opts) =
        ctx.generated_session(&dir.join("remote.toml"), &room, format!("{namespace}-rm"))?;
    let opts = RunOptions {
        clock: Some(Clock::Realtime),
        duration_s: Some(seconds + 120.0),
        ..opts
    };
    let ns = opts.namespace_base.clone();
    let token_file = dir.join("bridge.token");
    let token = "bench-remote-token-0123456789abcdef";
    std::fs::write(&token_file, format!("{token}\n"))?;
    std::fs::set_permissions(
        &token_file,
        std::os::unix::fs::PermissionsExt::from_mode(0o600),
    )?;
    if !json {
        eprintln!(
            "bench remote: {TRAINERS} trainers in real time, their bridge, a station on loopback and one over a link delayed {DELAY_MS} ms each way…"
        );
    }
    let running = std::thread::spawn(move || tonus_supervisor::run(&session, &opts));
    let port = free_port()?;
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let measured = start_bridge(&ns, &token_file, &endpoint).and_then(|mut bridge| {
        let m = measure(&endpoint, port, bridge.id(), token, seconds);
        // SAFETY: a signal to our own child.
        unsafe { libc::kill(bridge.id() as libc::pid_t, libc::SIGTERM) };
        let _ = bridge.wait();
        m
    });
    tonus_ipc::signals::request_stop();
    let summary = running
        .join()
        .map_err(|_| anyhow::anyhow!("the session thread panicked"))??;
    let _ = std::fs::remove_dir_all(&dir);
    let m = measured?;
    let netem = netem_available();
    let per_trainer_s = (TRAINERS as f64) * m.window_s;
    let bytes: serde_json::Map<String, serde_json::Value> = m
        .bytes
        .iter()
        .map(|(k, (n, b))| {
            (
                k.clone(),
                serde_json::json!({
                    "messages_per_trainer_s": *n as f64 / per_trainer_s,
                    "bytes_per_trainer_s": *b as f64 / per_trainer_s,
                }),
            )
        })
        .collect();
    let total_bytes: u64 = m.bytes.values().map(|(_, b)| b).sum();
    let result = serde_json::json!({
        "bench": "remote",
        "trainers": TRAINERS,
        "seconds": m.window_s,
        "loops": loop_figures(&summary),
        "bridge_cpu_pct": 100.0 * m.cpu_s / m.window_s,
        "bridge_cpu_pct_per_trainer": 100.0 * m.cpu_s / m.window_s / TRAINERS as f64,
        "state_age_on_arrival_ms": quantiles(m.ages_ms),
        "network_per_trainer": bytes,
        "network_bytes_per_trainer_s": total_bytes as f64 / per_trainer_s,
        "loopback": link_json(&m.direct),
        "delayed": link_json(&m.delayed),
        "delay_ms_each_way": DELAY_MS,
        "netem": match &netem { Ok(()) => "available".to_string(), Err(e) => format!("not available here: {e}") },
    });
    if json {
        println!("{result}");
    } else {
        print_report(&result);
    }
    Ok(ExitCode::SUCCESS)
}

fn link_json(l: &Link) -> serde_json::Value {
    serde_json::json!({
        "estop_query_to_driver_latched_ms": quantiles(l.estop_ms.clone()),
        "release_query_to_output_on_ms": quantiles(l.release_ms.clone()),
        "swap_query_to_takeover_ms": quantiles(l.swap_ms.clone()),
    })
}

fn print_report(r: &serde_json::Value) {
    let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    let l = &r["loops"];
    println!(
        "bench remote ({TRAINERS} trainers, {:.1} s measured, realtime)",
        f(&r["seconds"])
    );
    println!(
        "  loops: cycles {}  missed {} ({:.1e})  latency p50 {:.1} µs  p99 {:.1} µs",
        l["cycles"],
        l["missed_deadlines"],
        f(&l["missed_rate"]),
        f(&l["latency_us"]["p50"]),
        f(&l["latency_us"]["p99"])
    );
    println!(
        "  bridge CPU: {:.1} % of one core ({:.2} % per trainer)",
        f(&r["bridge_cpu_pct"]),
        f(&r["bridge_cpu_pct_per_trainer"])
    );
    println!(
        "  a trainer's state at the station: p50 {:.1} ms old, p99 {:.1} ms, max {:.1} ms",
        f(&r["state_age_on_arrival_ms"]["p50"]),
        f(&r["state_age_on_arrival_ms"]["p99"]),
        f(&r["state_age_on_arrival_ms"]["max"])
    );
    for (k, v) in r["network_per_trainer"].as_object().into_iter().flatten() {
        println!(
            "  network per trainer, {k:<7}: {:>6.1} messages/s, {:>8.0} B/s",
            f(&v["messages_per_trainer_s"]),
            f(&v["bytes_per_trainer_s"])
        );
    }
    println!(
        "  network per trainer, all    : {:.0} B/s of payload (Zenoh's framing not counted)",
        f(&r["network_bytes_per_trainer_s"])
    );
    for (name, key) in [
        ("loopback", "loopback"),
        (&*format!("delayed {DELAY_MS} ms each way"), "delayed"),
    ] {
        let q = |k: &str| {
            let v = &r[key][k];
            format!(
                "p50 {:.1} ms, max {:.1} ms over {}",
                f(&v["p50"]),
                f(&v["max"]),
                v["n"]
            )
        };
        println!("  {name}:");
        println!(
            "    e-stop query until the driver latched: {}",
            q("estop_query_to_driver_latched_ms")
        );
        println!(
            "    release query until the output is on:  {}",
            q("release_query_to_output_on_ms")
        );
        println!(
            "    swap query until the takeover:          {}",
            q("swap_query_to_takeover_ms")
        );
    }
    println!("  tc netem: {}", r["netem"].as_str().unwrap_or(""));
}

struct Measured {
    window_s: f64,
    cpu_s: f64,
    ages_ms: Vec<f64>,
    /// Per kind (`state`, `events`, `status`): (messages, payload bytes).
    bytes: BTreeMap<String, (u64, u64)>,
    direct: Link,
    delayed: Link,
}

fn measure(
    endpoint: &str,
    port: u16,
    bridge_pid: u32,
    token: &str,
    seconds: f64,
) -> anyhow::Result<Measured> {
    let relay = delay_relay(format!("127.0.0.1:{port}"), Duration::from_millis(DELAY_MS))?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let result = runtime.block_on(async {
        let direct = remote::open(&ZenohOptions {
            connect: vec![endpoint.to_string()],
            ..ZenohOptions::default()
        })
        .await?;
        let delayed = remote::open(&ZenohOptions {
            connect: vec![format!("tcp/127.0.0.1:{relay}")],
            ..ZenohOptions::default()
        })
        .await?;
        let m = measure_with(&direct, &delayed, bridge_pid, token, seconds).await;
        let _ = tokio::time::timeout(Duration::from_secs(2), direct.close()).await;
        let _ = tokio::time::timeout(Duration::from_secs(2), delayed.close()).await;
        m
    });
    runtime.shutdown_timeout(Duration::from_secs(1));
    result
}

async fn measure_with(
    direct: &zenoh::Session,
    delayed: &zenoh::Session,
    bridge_pid: u32,
    token: &str,
    seconds: f64,
) -> anyhow::Result<Measured> {
    // What arrives on the direct link: sizes per kind, the states' ages.
    type Seen = (BTreeMap<String, (u64, u64)>, Vec<f64>, BTreeSet<String>);
    let seen: Arc<Mutex<Seen>> = Arc::default();
    let counting = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let sub = direct
        .declare_subscriber(Key::all_of(HOST))
        .await
        .map_err(|e| anyhow::anyhow!("subscribing: {e}"))?;
    let watcher = {
        let (seen, counting) = (seen.clone(), counting.clone());
        tokio::spawn(async move {
            while let Ok(sample) = sub.recv_async().await {
                let now = tonus_ipc::clock::monotonic_ns();
                let key = sample.key_expr().as_str().to_string();
                let (kind, state_of) = match Key::parse(&key) {
                    Some(Key::Status { .. }) => ("status", None),
                    Some(Key::State { trainer, .. }) => ("state", Some(trainer)),
                    Some(Key::Events { .. }) => ("events", None),
                    Some(Key::Action { .. }) | None => continue,
                };
                let bytes = sample.payload().len() as u64;
                let Ok(mut s) = seen.lock() else { continue };
                if let Some(t) = state_of {
                    s.2.insert(t.to_string());
                }
                if !counting.load(std::sync::atomic::Ordering::Relaxed) {
                    continue;
                }
                let e = s.0.entry(kind.to_string()).or_default();
                e.0 += 1;
                e.1 += bytes;
                if kind == "state"
                    && let Ok(text) = sample.payload().try_to_string()
                    && let Ok(m) = serde_json::from_str::<StateMessage>(&text)
                {
                    s.1.push(now.saturating_sub(m.published_mono_ns) as f64 * 1e-6);
                }
            }
        })
    };
    // Until every trainer's state arrives, active.
    let started = Instant::now();
    loop {
        let all = seen.lock().map(|s| s.2.len() == TRAINERS).unwrap_or(false);
        if all {
            let a: StatusAnswer = serde_json::from_value(
                remote::query(
                    direct,
                    &Key::Status { host: HOST }.to_string(),
                    serde_json::json!({}),
                )
                .await?,
            )?;
            let t = &a.status.trainers;
            if t.len() == TRAINERS && t.iter().all(|t| t.report.state == "active") {
                break;
            }
        }
        if started.elapsed() > Duration::from_secs(40) {
            bail!("the bridge did not show {TRAINERS} active trainers within 40 s");
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let cpu0 = cpu_s(bridge_pid);
    let window = Instant::now();
    counting.store(true, std::sync::atomic::Ordering::Relaxed);
    let mut links = Vec::new();
    for z in [direct, delayed] {
        let mut l = Link::default();
        for k in 0..ACTIONS {
            let ask = |action: &'static str, body: serde_json::Value| async move {
                let t0 = Instant::now();
                let key = Key::Action {
                    host: HOST,
                    trainer: "t1",
                    action,
                };
                let v = remote::query(z, &key.to_string(), body).await?;
                let a: Answer = serde_json::from_value(v)?;
                if !a.ok {
                    bail!("{action} through the bridge: {}", a.message);
                }
                anyhow::Ok(t0.elapsed().as_secs_f64() * 1e3)
            };
            l.estop_ms.push(ask("estop", serde_json::json!({})).await?);
            tokio::time::sleep(Duration::from_millis(100)).await;
            l.release_ms
                .push(ask("release", serde_json::json!({ "token": token })).await?);
            let updrs = if k % 2 == 0 { "1" } else { "2" };
            l.swap_ms.push(
                ask(
                    "swap",
                    serde_json::json!({ "token": token, "behaviour": "lead-pipe", "set": [format!("updrs={updrs}")] }),
                )
                .await?,
            );
            tokio::time::sleep(Duration::from_millis(150)).await;
        }
        links.push(l);
    }
    while window.elapsed() < Duration::from_secs_f64(seconds) {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    counting.store(false, std::sync::atomic::Ordering::Relaxed);
    let window_s = window.elapsed().as_secs_f64();
    let cpu = cpu_s(bridge_pid) - cpu0;
    watcher.abort();
    let (bytes, ages) = seen
        .lock()
        .map(|s| (s.0.clone(), s.1.clone()))
        .unwrap_or_default();
    let delayed_link = links.pop().unwrap_or_default();
    let direct_link = links.pop().unwrap_or_default();
    Ok(Measured {
        window_s,
        cpu_s: cpu,
        ages_ms: ages,
        bytes,
        direct: direct_link,
        delayed: delayed_link,
    })
}
