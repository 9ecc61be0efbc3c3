//! `tonus bench station`: the loop's figures with and without the station
//! watching (a page connected to its live view), in one run of the bench,
//! and what a control action costs from the HTTP request to the driver.

use anyhow::{Context, bail};
use std::io::BufRead;
use std::path::Path;
use std::process::{Child, Command, ExitCode, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};
use tonus_config::Clock;
use tonus_supervisor::RunOptions;

const TRAINERS: usize = 3;
/// E-stops, releases and swaps measured through the station.
const ACTIONS: usize = 6;

/// A blocking HTTP request to a station (`http://ADDR/PATH`, with the
/// token in `X-Tonus-Token` where one is given, a JSON body where `body` is
/// not empty): its status and body. A refusal (4xx, 5xx) is an answer, not
/// an error; an error is a station that did not answer.
pub fn http_bytes(
    addr: &str,
    method: &str,
    path: &str,
    token: Option<&str>,
    body: &str,
) -> anyhow::Result<(u16, Vec<u8>)> {
    let agent: ureq::Agent = ureq::Agent::config_builder()
        .http_status_as_error(false)
        .timeout_global(Some(Duration::from_secs(20)))
        .build()
        .into();
    let mut request = ureq::http::Request::builder()
        .method(method)
        .uri(format!("http://{addr}{path}"));
    if let Some(t) = token {
        request = request.header("X-Tonus-Token", t);
    }
    let response = if body.is_empty() {
        agent.run(request.body(())?)
    } else {
        agent.run(
            request
                .header("Content-Type", "application/json")
                .body(body.to_string())?,
        )
    }
    .with_context(|| format!("{method} http://{addr}{path}"))?;
    let status = response.status().as_u16();
    let bytes = response
        .into_body()
        .with_config()
        .limit(u64::MAX)
        .read_to_vec()?;
    Ok((status, bytes))
}

/// [`http_bytes`] for a text answer (JSON, HTML).
pub fn http(
    addr: &str,
    method: &str,
    path: &str,
    token: Option<&str>,
    body: &str,
) -> anyhow::Result<(u16, String)> {
    let (status, bytes) = http_bytes(addr, method, path, token, body)?;
    Ok((status, String::from_utf8_lossy(&bytes).into_owned()))
}

/// Starts `tonus serve` on a free loopback port; (child, address, token).
fn start_station(namespace: &str, dir: &Path) -> anyhow::Result<(Child, String, String)> {
    let token_file = dir.join("station.token");
    let mut child = Command::new(std::env::current_exe()?)
        .args([
            "--namespace",
            namespace,
            "serve",
            "--listen",
            "127.0.0.1:0",
            "--token-file",
        ])
        .arg(&token_file)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .context("starting tonus serve")?;
    let out = child.stdout.take().context("the station's stdout")?;
    let mut addr = None;
    for line in std::io::BufReader::new(out).lines().take(2) {
        let line = line?;
        if let Some(rest) = line.strip_prefix("tonus serve: http://") {
            addr = rest.split('/').next().map(String::from);
        }
    }
    let token = std::fs::read_to_string(&token_file)?.trim().to_string();
    match addr {
        Some(a) => Ok((child, a, token)),
        None => {
            let _ = child.kill();
            bail!("the station printed no address")
        }
    }
}

pub(super) fn cpu_s(pid: u32) -> f64 {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return 0.0;
    };
    let fields: Vec<&str> = stat
        .rsplit_once(')')
        .map_or("", |(_, r)| r)
        .split_whitespace()
        .collect();
    let ticks = |i: usize| {
        fields
            .get(i)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    (ticks(11) + ticks(12)) / hz.max(1.0)
}

/// A real-time session of `trainers` elbow trainers (`t1`, `t2`, …) with
/// lead-pipe rigidity, UPDRS 2, and an examiner stretching each arm: what
/// the station's benches run.
pub(super) fn room(
    ctx: &tonus_bench_kit::Context,
    name: &str,
    trainers: usize,
) -> anyhow::Result<tonus_config::SessionFile> {
    let profile = ctx.profile("elbow-trainer.toml")?;
    Ok(tonus_bench_kit::room(name, &profile, trainers))
}

pub(super) fn quantiles(mut v: Vec<f64>) -> serde_json::Value {
    v.sort_by(f64::total_cmp);
    let q = |p: f64| tonus_stats::quantile(&v, p);
    serde_json::json!({ "n": v.len(), "p50": q(0.5), "p99": q(0.99), "max": v.last().copied() })
}

pub(super) fn loop_figures(summary: &tonus_supervisor::Summary) -> serde_json::Value {
    let drivers: Vec<_> = summary
        .trainers
        .iter()
        .filter_map(|t| t.driver.clone())
        .collect();
    let cycles: u64 = drivers.iter().map(|d| d.cycles).sum();
    let missed: u64 = drivers.iter().map(|d| d.missed_deadlines).sum();
    serde_json::json!({
        "cycles": cycles,
        "missed_deadlines": missed,
        "missed_rate": if cycles > 0 { missed as f64 / cycles as f64 } else { 0.0 },
        "watchdog_trips": drivers.iter().map(|d| d.watchdog_trips).sum::<u64>(),
        "off_intervals": drivers.iter().map(|d| d.off_intervals_total).sum::<u64>(),
        "fifo": drivers.iter().all(|d| d.realtime.as_ref().is_some_and(|r| r.is_fifo())),
        "latency_us": summary.latency_us,
    })
}

/// Debian's Chromium, headless, with the station's page open (its live
/// view and traces running) until killed.
fn open_page(addr: &str, dir: &Path) -> anyhow::Result<Child> {
    let profile = dir.join("chromium-profile");
    std::fs::create_dir_all(&profile)?;
    Command::new("/usr/bin/chromium")
        .args([
            "--headless=new",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--disable-quic",
            "--remote-debugging-port=0",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("http://{addr}/"))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .context("starting /usr/bin/chromium (Debian's chromium package) for the station's page")
}

/// The room for `seconds` under `mode`, with the station's page open in
/// headless Chromium throughout: the loops' figures.
fn with_browser(
    ctx: &tonus_bench_kit::Context,
    dir: &Path,
    room: &tonus_config::SessionFile,
    seconds: f64,
    mode: tonus_config::RealtimeMode,
) -> anyhow::Result<serde_json::Value> {
    let namespace = ctx.namespace.as_str();
    let tag = format!("c{}", mode.name());
    let (session, opts) = ctx.generated_session(
        &dir.join(format!("{tag}.toml")),
        room,
        format!("{namespace}-st{tag}"),
    )?;
    let opts = RunOptions {
        clock: Some(Clock::Realtime),
        duration_s: Some(seconds),
        realtime: Some(mode),
        ..opts
    };
    let (mut station, addr, _token) = start_station(&opts.namespace_base, dir)?;
    let mut page = open_page(&addr, dir)?;
    let summary = tonus_supervisor::run(&session, &opts);
    let page_alive = page.try_wait().ok().flatten().is_none();
    let _ = page.kill();
    let _ = page.wait();
    // SAFETY: a signal to our own child.
    unsafe { libc::kill(station.id() as libc::pid_t, libc::SIGTERM) };
    let _ = station.wait();
    if !page_alive {
        bail!("Chromium closed the station's page before the run ended");
    }
    let mut f = loop_figures(&summary?);
    f["realtime"] = serde_json::json!(mode.name());
    Ok(f)
}

/// `tonus bench station`.
pub fn run(
    ctx: &tonus_bench_kit::Context,
    json: bool,
    seconds: f64,
    under: &tonus_bench_kit::Under,
) -> anyhow::Result<ExitCode> {
    let namespace = ctx.namespace.as_str();
    if !(seconds.is_finite() && seconds >= 4.0) {
        bail!("--seconds must be 4 or more");
    }
    let dir = std::env::temp_dir().join(format!("tonus-bench-station-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    tonus_ipc::signals::install();
    let room = room(ctx, "bench-station", TRAINERS)?;
    let session_run = |tag: &str| -> anyhow::Result<(tonus_device::Session, RunOptions)> {
        let (session, opts) = ctx.generated_session(
            &dir.join(format!("{tag}.toml")),
            &room,
            format!("{namespace}-st{tag}"),
        )?;
        Ok((
            session,
            RunOptions {
                clock: Some(Clock::Realtime),
                duration_s: Some(seconds),
                realtime: under.realtime.first().copied(),
                ..opts
            },
        ))
    };
    let hogs = tonus_bench_kit::Load::start(under.load)?;

    // 1. Without the station.
    if !json {
        eprintln!(
            "bench station: {TRAINERS} trainers, {seconds} s without the station, then {seconds} s with it…"
        );
    }
    let (session, opts) = session_run("a")?;
    let bare = tonus_supervisor::run(&session, &opts)?;

    // 2. The page open in a real browser, under each real-time mode (before
    // the run that ends with a stop request).
    let mut browser = Vec::new();
    for &mode in &under.realtime {
        if !json {
            eprintln!(
                "bench station: {seconds} s with the page open in headless Chromium, real time {}…",
                mode.name()
            );
        }
        browser.push(with_browser(ctx, &dir, &room, seconds, mode)?);
    }
    // 3. With it, a page connected, and control actions sent through it.
    // This run lasts until the actions are measured (at least as long as
    // the first); the figures compared are rates and quantiles.
    let (session, opts) = session_run("b")?;
    let opts = RunOptions {
        duration_s: Some(seconds + 120.0),
        ..opts
    };
    let ns = opts.namespace_base.clone();
    let (mut station, addr, token) = start_station(&ns, &dir)?;
    let cpu0 = cpu_s(station.id());
    let running = std::thread::spawn(move || tonus_supervisor::run(&session, &opts));
    let measured = measure(&addr, &token, seconds);
    let cpu = cpu_s(station.id()) - cpu0;
    tonus_ipc::signals::request_stop();
    let watched = running
        .join()
        .map_err(|_| anyhow::anyhow!("the session thread panicked"))??;
    // SAFETY: a signal to our own child.
    unsafe { libc::kill(station.id() as libc::pid_t, libc::SIGTERM) };
    let _ = station.wait();
    drop(hogs);
    let _ = std::fs::remove_dir_all(&dir);
    let m = measured?;

    let result = serde_json::json!({
        "bench": "station",
        "trainers": TRAINERS,
        "seconds": seconds,
        "without_station": loop_figures(&bare),
        "with_station": loop_figures(&watched),
        "load": under.load,
        "with_browser": browser,
        "page_frames_per_s": m.frames as f64 / m.watched_s,
        "station_cpu_pct": 100.0 * cpu / m.watched_s,
        "estop_http_to_driver_latched_ms": quantiles(m.estop_ms),
        "release_http_to_output_on_ms": quantiles(m.release_ms),
        "swap_http_to_takeover_ms": quantiles(m.swap_ms),
    });
    if json {
        println!("{result}");
    } else {
        let row = |name: &str, f: &serde_json::Value| {
            println!(
                "  {name:<16} cycles {:>7}  missed {:>5} ({:.1e})  watchdog trips {:>3}  latency p50 {:>5.1} µs  p99 {:>6.1} µs  max {:>7.1} µs",
                f["cycles"],
                f["missed_deadlines"],
                f["missed_rate"].as_f64().unwrap_or(0.0),
                f["watchdog_trips"],
                f["latency_us"]["p50"].as_f64().unwrap_or(0.0),
                f["latency_us"]["p99"].as_f64().unwrap_or(0.0),
                f["latency_us"]["max"].as_f64().unwrap_or(0.0),
            )
        };
        println!(
            "bench station ({TRAINERS} trainers, {seconds} s each, realtime, {} CPU hog(s)): the loops' figures",
            under.load
        );
        row("without station", &result["without_station"]);
        row("with station", &result["with_station"]);
        for b in &browser {
            row(
                &format!("Chromium, rt {}", b["realtime"].as_str().unwrap_or("")),
                b,
            );
        }
        println!(
            "  the page's live view: {:.1} frames/s; the station's CPU: {:.1} % of one core",
            result["page_frames_per_s"].as_f64().unwrap_or(0.0),
            result["station_cpu_pct"].as_f64().unwrap_or(0.0)
        );
        let q = |k: &str| {
            let v = &result[k];
            format!(
                "p50 {:.1} ms, max {:.1} ms over {}",
                v["p50"].as_f64().unwrap_or(f64::NAN),
                v["max"].as_f64().unwrap_or(f64::NAN),
                v["n"]
            )
        };
        println!(
            "  e-stop, HTTP request to the driver latched: {}",
            q("estop_http_to_driver_latched_ms")
        );
        println!(
            "  release, HTTP request to the output back on: {}",
            q("release_http_to_output_on_ms")
        );
        println!(
            "  swap, HTTP request to the new behaviour's takeover: {}",
            q("swap_http_to_takeover_ms")
        );
    }
    Ok(ExitCode::SUCCESS)
}

struct Measured {
    frames: u64,
    watched_s: f64,
    estop_ms: Vec<f64>,
    release_ms: Vec<f64>,
    swap_ms: Vec<f64>,
}

/// While the session runs: a page's live view, then e-stops, releases and swaps.
fn measure(addr: &str, token: &str, seconds: f64) -> anyhow::Result<Measured> {
    let started = Instant::now();
    // Until every trainer is active.
    loop {
        if let Ok((200, body)) = http(addr, "GET", "/api/state", None, "")
            && let Ok(f) = serde_json::from_str::<tonus_station::wire::Frame>(&body)
            && f.status.trainers.len() == TRAINERS
            && f.status.trainers.iter().all(|t| t.report.state == "active")
        {
            break;
        }
        if started.elapsed() > Duration::from_secs(30) {
            bail!("the trainers were not active through the station within 30 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let frames = Arc::new(AtomicU64::new(0));
    let stop = Arc::new(AtomicBool::new(false));
    let page = {
        let (frames, stop, url) = (
            frames.clone(),
            stop.clone(),
            format!("ws://{addr}/api/live"),
        );
        std::thread::spawn(move || -> anyhow::Result<()> {
            let (mut ws, _) = tungstenite::connect(url.as_str())?;
            while !stop.load(Ordering::Relaxed) {
                if let tungstenite::Message::Text(_) = ws.read()? {
                    frames.fetch_add(1, Ordering::Relaxed);
                }
            }
            Ok(())
        })
    };
    let watch_start = Instant::now();
    let (mut estop_ms, mut release_ms, mut swap_ms) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..ACTIONS {
        let t0 = Instant::now();
        let (code, body) = http(addr, "POST", "/api/trainers/t1/estop", None, "{}")?;
        if code != 200 {
            bail!("the e-stop through the station failed: {body}");
        }
        estop_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        std::thread::sleep(Duration::from_millis(100));
        let t0 = Instant::now();
        let (code, body) = http(addr, "POST", "/api/trainers/t1/release", Some(token), "{}")?;
        if code != 200 {
            bail!("the release through the station failed: {body}");
        }
        release_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        let updrs = if k % 2 == 0 { "1" } else { "2" };
        let t0 = Instant::now();
        let (code, body) = http(
            addr,
            "POST",
            "/api/trainers/t2/swap",
            Some(token),
            &format!(r#"{{"behaviour":"lead-pipe","set":["updrs={updrs}"]}}"#),
        )?;
        if code != 200 {
            bail!("the swap through the station failed: {body}");
        }
        swap_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        std::thread::sleep(Duration::from_millis(150));
    }
    // The page keeps watching at least as long as the first run lasted.
    while watch_start.elapsed() < Duration::from_secs_f64(seconds) {
        std::thread::sleep(Duration::from_millis(50));
    }
    stop.store(true, Ordering::Relaxed);
    let watched_s = watch_start.elapsed().as_secs_f64();
    let n = frames.load(Ordering::Relaxed);
    let _ = page.join();
    Ok(Measured {
        frames: n,
        watched_s,
        estop_ms,
        release_ms,
        swap_ms,
    })
}
