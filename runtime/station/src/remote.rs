//! Beyond one host, over Zenoh: the bridge a station runs for its own
//! trainers (`--zenoh-listen`), and the view of other hosts' bridges a
//! station connects to (`--zenoh-connect`).
//!
//! Under `tonus/<host>/`:
//! - `status`: the host's session status as the station's page shows it
//!   (each trainer's state, behaviour and parameters, loop rate, cycles,
//!   missed deadlines, latency, faults), twice a second;
//! - `<trainer>/state`: `{"state": …, "command": …, "joint": j,
//!   "published_mono_ns": …}`, the trainer's newest state and command as a
//!   recording's `/state` and `/command` messages, decimated (default 100 a
//!   second), and when the driver published that state (its host's
//!   CLOCK_MONOTONIC);
//! - `<trainer>/events`: each of the trainer's events as a recording's
//!   `/events` message (the behaviour host's, and the incidents its
//!   heartbeats tell: e-stop, release, driver fault, controller fallback);
//! - queries `status`, `<trainer>/metadata` (what a recording of the
//!   trainer says of where it came from), and `<trainer>/estop|release|
//!   restart|swap|set`, answered through the same code as the local
//!   commands ([`super::act`]); every one but `estop` needs the station's
//!   token in its payload (`{"token": …}`), and the queries of all peers
//!   together are held to [`QUERIES_PER_S`] a second (e-stops apart, in a
//!   bucket of their own).
//!
//! The network never reaches a loop: the bridge reads the snapshot the
//! station's watcher leaves, and control goes through the station's own
//! blocking calls.

use super::App;
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Queries a bridge answers per second, from all peers together; beyond, a
/// refusal that says so. E-stops have a bucket of their own, so that a storm
/// of other queries never keeps an e-stop out.
pub const QUERIES_PER_S: f64 = 50.0;

/// A host not heard from for this long is shown as gone.
pub const GONE_AFTER: Duration = Duration::from_secs(3);

/// A rate from 1 to 1000 Hz, as a command line gives it.
pub fn rate_hz(s: &str) -> Result<f64, String> {
    s.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| (1.0..=1000.0).contains(v))
        .ok_or_else(|| format!("{s:?}: a rate from 1 to 1000 Hz"))
}

/// How the station takes part in Zenoh.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ZenohOptions {
    /// Bridge this host's trainers to other hosts: listen on this Zenoh
    /// endpoint (e.g. tcp/0.0.0.0:7447; repeatable).
    #[arg(id = "zenoh_listen", long = "zenoh-listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Show the trainers of other hosts' bridges: connect to this Zenoh
    /// endpoint (e.g. tcp/bench-3.lab:7447; repeatable).
    #[arg(id = "zenoh_connect", long = "zenoh-connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// A Zenoh configuration file (TLS, authentication), as the lab writes
    /// it; `--zenoh-listen` and `--zenoh-connect` are added to it.
    #[arg(id = "zenoh_config", long = "zenoh-config", value_name = "FILE")]
    pub config: Option<std::path::PathBuf>,
    /// This host's name under tonus/ (default: the machine's host name).
    #[arg(long)]
    pub host: Option<String>,
    /// Trainer states the bridge publishes per second.
    #[arg(id = "zenoh_rate_hz", long = "zenoh-rate-hz", value_name = "HZ", value_parser = rate_hz, default_value_t = 100.0)]
    pub rate_hz: f64,
}

impl ZenohOptions {
    /// Does the station use Zenoh at all?
    pub fn enabled(&self) -> bool {
        !self.listen.is_empty() || !self.connect.is_empty()
    }

    /// Refuses what the bridge cannot do, by the rules `tonus check`
    /// applies to a session's `zenoh_*` keys.
    pub fn check(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.rate_hz.is_finite() && self.rate_hz >= 1.0 && self.rate_hz <= 1000.0,
            "--zenoh-rate-hz {}: from 1 to 1000 states a second (the loop's own rate)",
            self.rate_hz
        );
        if let Some(problem) = self
            .host
            .as_deref()
            .and_then(tonus_device::zenoh_host_problem)
        {
            anyhow::bail!("--host {problem}");
        }
        if let Some(c) = &self.config {
            anyhow::ensure!(c.is_file(), "--zenoh-config {}: no such file", c.display());
        }
        for (flag, list) in [
            ("--zenoh-listen", &self.listen),
            ("--zenoh-connect", &self.connect),
        ] {
            if let Some(problem) = list
                .iter()
                .find_map(|e| tonus_device::zenoh_endpoint_problem(e))
            {
                anyhow::bail!("{flag} {problem}");
            }
        }
        Ok(())
    }

    /// Warns (on stderr) of a bridge that listens beyond loopback in clear.
    pub fn warn_clear_text(&self) {
        for e in &self.listen {
            let loopback = e
                .split_once('/')
                .and_then(|(_, a)| a.rsplit_once(':'))
                .is_some_and(|(h, _)| matches!(h, "127.0.0.1" | "localhost" | "[::1]"));
            if e.starts_with("tcp/") && !loopback {
                eprintln!(
                    "warning: the bridge listens on {e} without TLS: the token of every control \
                     query crosses the network in clear (see profiles/zenoh/lab.json5 for TLS)"
                );
            }
        }
    }
}

/// The machine's host name, as a key-expression chunk.
pub fn host_name() -> String {
    let raw =
        std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_else(|_| "localhost".into());
    key_chunk(raw.trim())
}

/// `text` with everything a key expression cannot hold replaced by '-'.
fn key_chunk(text: &str) -> String {
    let s: String = text
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' {
                c
            } else {
                '-'
            }
        })
        .collect();
    if s.is_empty() { "host".into() } else { s }
}

/// Opens the Zenoh session the options describe.
pub async fn open(o: &ZenohOptions) -> anyhow::Result<zenoh::Session> {
    // Zenoh's own refusal of an endpoint is Debug text: ours first.
    for e in o.listen.iter().chain(&o.connect) {
        if let Some(problem) = tonus_device::zenoh_endpoint_problem(e) {
            anyhow::bail!("{problem}");
        }
    }
    let mut config = match &o.config {
        Some(p) => zenoh::Config::from_file(p)
            .map_err(|e| anyhow::anyhow!("the Zenoh configuration {}: {e}", p.display()))?,
        None => zenoh::Config::default(),
    };
    let json = |v: &Vec<String>| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    let set = |config: &mut zenoh::Config, key: &str, value: &str| {
        config
            .insert_json5(key, value)
            .map_err(|e| anyhow::anyhow!("Zenoh configuration {key} = {value}: {e}"))
    };
    if o.config.is_none() {
        // Only the endpoints given: no multicast scouting, and no peers
        // learnt from peers, unless the lab's configuration asks for them.
        set(&mut config, "scouting/multicast/enabled", "false")?;
        set(
            &mut config,
            "scouting/gossip/autoconnect",
            r#"{ router: [], peer: [] }"#,
        )?;
    }
    if !o.listen.is_empty() {
        set(&mut config, "listen/endpoints", &json(&o.listen))?;
    } else if o.config.is_none() {
        // A station, or a command asking once, listens nowhere (Zenoh's
        // default peer would listen on a random port of every interface).
        set(&mut config, "listen/endpoints", "[]")?;
    }
    if !o.connect.is_empty() {
        set(&mut config, "connect/endpoints", &json(&o.connect))?;
    }
    zenoh::open(config)
        .await
        .map_err(|e| anyhow::anyhow!("opening the Zenoh session: {e}"))
}

/// Runs `f` on a Zenoh session the options describe, on a small runtime of
/// its own, and closes the session after (within 2 s): what a command that
/// asks other hosts once (`status --remote`, `record --remote`) needs.
pub fn with_session<T>(
    o: &ZenohOptions,
    f: impl AsyncFnOnce(&zenoh::Session) -> anyhow::Result<T>,
) -> anyhow::Result<T> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    let done = runtime.block_on(async {
        let session = open(o).await?;
        let done = f(&session).await;
        let _ = tokio::time::timeout(Duration::from_secs(2), session.close()).await;
        done
    });
    runtime.shutdown_timeout(Duration::from_secs(1));
    done
}

/// A token bucket: [`QUERIES_PER_S`] a second, bursts of as many.
struct Bucket {
    tokens: f64,
    at: Instant,
}

impl Bucket {
    fn take(&mut self) -> bool {
        let now = Instant::now();
        self.tokens = (self.tokens + now.duration_since(self.at).as_secs_f64() * QUERIES_PER_S)
            .min(QUERIES_PER_S);
        self.at = now;
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

/// The bridge: publishes this host's trainers and answers queries for them.
pub(super) async fn bridge(
    app: Arc<App>,
    session: zenoh::Session,
    host: String,
    rate_hz: f64,
) -> anyhow::Result<()> {
    let queryable = session
        .declare_queryable(format!("tonus/{host}/**"))
        .await
        .map_err(|e| anyhow::anyhow!("declaring the bridge's queries: {e}"))?;
    let answering = {
        let (app, host) = (app.clone(), host.clone());
        tokio::spawn(async move {
            let full = || Bucket {
                tokens: QUERIES_PER_S,
                at: Instant::now(),
            };
            let (mut queries, mut estops) = (full(), full());
            while let Ok(query) = queryable.recv_async().await {
                let key = query.key_expr().as_str().to_string();
                let allowed = if key.ends_with("/estop") {
                    estops.take()
                } else {
                    queries.take()
                };
                let payload = query
                    .payload()
                    .and_then(|p| p.try_to_string().ok().map(|s| s.into_owned()))
                    .unwrap_or_default();
                // What is asked of this host, whatever the query named it
                // (`tonus/*/status` reaches every bridge).
                let rest = key.splitn(3, '/').nth(2).unwrap_or("").to_string();
                // Each query is answered on its own task: an e-stop never
                // waits behind a swap that is still cross-fading.
                let (app, host) = (app.clone(), host.clone());
                tokio::spawn(async move {
                    let reply = if allowed {
                        answer(&app, &host, &rest, &payload).await
                    } else {
                        serde_json::json!({ "ok": false, "message": format!(
                            "refused: this bridge answers at most {QUERIES_PER_S} queries a second") })
                    };
                    let _ = query
                        .reply(format!("tonus/{host}/{rest}"), reply.to_string())
                        .await;
                });
            }
        })
    };
    let period = Duration::from_secs_f64(1.0 / rate_hz.clamp(1.0, 1000.0));
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut last_status = Instant::now() - Duration::from_secs(1);
    // The state sequence last sent per trainer: a state goes out once.
    let mut sent: BTreeMap<String, u64> = BTreeMap::new();
    loop {
        tick.tick().await;
        if tonus_ipc::signals::stop_requested() {
            break;
        }
        let (status, latest, events) = {
            let Ok(mut v) = app.view.lock() else { continue };
            let latest: Vec<(String, super::watch::Latest)> =
                v.latest.iter().map(|(id, l)| (id.clone(), *l)).collect();
            let events: Vec<(String, Vec<serde_json::Value>)> = v
                .events
                .iter_mut()
                .map(|(id, q)| (id.clone(), q.drain(..).collect()))
                .collect();
            (v.status.clone(), latest, events)
        };
        let joint_of = |id: &str| {
            status["trainers"]
                .as_array()
                .and_then(|a| a.iter().find(|t| t["id"] == id))
                .and_then(|t| t["joint"].as_u64())
                .unwrap_or(0)
        };
        for (id, l) in latest {
            if sent.get(&id) == Some(&l.state.seq) {
                continue;
            }
            sent.insert(id.clone(), l.state.seq);
            let joints = l.state.joints as usize;
            let v = serde_json::json!({
                "state": tonus_recorder::state_json(&l.state, joints, l.period_s),
                "command": l.command.map(|c| tonus_recorder::command_json(&c, joints, l.period_s)),
                "joint": joint_of(&id),
                "published_mono_ns": l.state.publish_mono_ns,
            });
            let _ = session
                .put(
                    format!("tonus/{host}/{}/state", key_chunk(&id)),
                    v.to_string(),
                )
                .await;
        }
        for (id, list) in events {
            for e in list {
                let _ = session
                    .put(
                        format!("tonus/{host}/{}/events", key_chunk(&id)),
                        e.to_string(),
                    )
                    .await;
            }
        }
        if last_status.elapsed() >= Duration::from_millis(500) {
            last_status = Instant::now();
            let _ = session
                .put(format!("tonus/{host}/status"), status.to_string())
                .await;
        }
    }
    answering.abort();
    Ok(())
}

/// One query to this host's bridge (`rest`: the key after `tonus/<host>/`):
/// its answer, as JSON.
async fn answer(app: &Arc<App>, host: &str, rest: &str, payload: &str) -> serde_json::Value {
    let refuse = |m: String| serde_json::json!({ "ok": false, "message": m });
    let body: serde_json::Value = if payload.trim().is_empty() {
        serde_json::json!({})
    } else {
        match serde_json::from_str(payload) {
            Ok(v) => v,
            Err(e) => return refuse(format!("the query's payload is not JSON: {e}")),
        }
    };
    if rest == "status" {
        let status = app
            .view
            .lock()
            .map(|v| v.status.clone())
            .unwrap_or_default();
        return serde_json::json!({ "ok": true, "host": host, "status": status });
    }
    let Some((trainer, action)) = rest.rsplit_once('/') else {
        return refuse(format!("no such query: tonus/{host}/{rest}"));
    };
    let trainer = trainer.to_string();
    if action == "metadata" {
        let session = app.view.lock().ok().and_then(|v| v.session);
        let Some(session) = session else {
            return refuse(format!("no session is running on {host}"));
        };
        let devices = app.devices;
        let done = tokio::task::spawn_blocking(move || {
            tonus_recorder::provenance::metadata_of_running(&session, &trainer, devices)
        })
        .await;
        return match done {
            Ok(Ok(list)) => serde_json::json!({ "ok": true, "metadata": list }),
            Ok(Err(e)) => refuse(format!("{e:#}")),
            Err(e) => refuse(format!("{e}")),
        };
    }
    let act = match super::act::Act::parse(action, &body) {
        Ok(a) => a,
        Err(e) => return refuse(format!("{e:#}")),
    };
    let token_ok = body["token"]
        .as_str()
        .is_some_and(|t| super::same(t.trim().as_bytes(), app.token.as_bytes()));
    if act.needs_token() && !token_ok {
        return refuse(format!(
            "{action} needs the station's token in the query (this bridge's token file); refused"
        ));
    }
    super::run_act(app.clone(), trainer, act).await
}

/// Other hosts, as the station sees them.
#[derive(Default)]
pub struct Hosts {
    hosts: BTreeMap<String, Host>,
}

/// Events kept per remote trainer.
const EVENTS_SHOWN: usize = 50;

struct Host {
    seen: Instant,
    /// The host's `status` (its page's status JSON).
    status: serde_json::Value,
    /// Per trainer: its newest `state` message, and its last events.
    trainers: BTreeMap<
        String,
        (
            serde_json::Value,
            std::collections::VecDeque<serde_json::Value>,
        ),
    >,
}

/// Shared between the subscriber task and the handlers.
pub type SharedHosts = Arc<Mutex<Hosts>>;

/// The trace sample of a trainer's `state` message: (angle, desired torque,
/// measured torque) of its traced joint.
pub fn sample_of(state: &serde_json::Value) -> Option<(f64, f64, f64)> {
    let j = state["joint"].as_u64().unwrap_or(0) as usize;
    Some((
        state["state"]["position"][j].as_f64()?,
        state["command"]["desired_effort"][j].as_f64()?,
        state["command"]["estimated_effort"][j].as_f64()?,
    ))
}

impl Hosts {
    /// Every host heard from, with its trainers (each the card of its
    /// host's status, with `host`, the newest trace `sample` and its last
    /// `events`) and whether it is gone.
    pub fn json(&self) -> serde_json::Value {
        let list: Vec<serde_json::Value> = self
            .hosts
            .iter()
            .map(|(name, h)| {
                let trainers: Vec<serde_json::Value> = h.status["trainers"]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .map(|card| {
                        let mut card = card.clone();
                        card["host"] = name.clone().into();
                        if let Some((state, events)) =
                            card["id"].as_str().and_then(|id| h.trainers.get(id))
                        {
                            card["sample"] = sample_of(state).map_or(
                                serde_json::Value::Null,
                                |(angle, desired, measured)| {
                                    serde_json::json!({ "angle": angle, "desired": desired, "measured": measured })
                                },
                            );
                            card["events"] = events.iter().cloned().collect();
                        }
                        card
                    })
                    .collect();
                serde_json::json!({
                    "host": name,
                    "gone": h.seen.elapsed() > GONE_AFTER,
                    "seen_s_ago": h.seen.elapsed().as_secs_f64(),
                    "session": h.status["session"],
                    "trainers": trainers,
                })
            })
            .collect();
        serde_json::Value::Array(list)
    }
}

/// What a key under `tonus/` is about: (host, trainer, kind) with kind
/// `status`, `state` or `events`; None for anything else.
pub fn parse_key(key: &str) -> Option<(&str, Option<&str>, &str)> {
    let parts: Vec<&str> = key.split('/').collect();
    match parts.as_slice() {
        ["tonus", host, "status"] => Some((host, None, "status")),
        ["tonus", host, trainer, kind @ ("state" | "events")] => Some((host, Some(trainer), kind)),
        _ => None,
    }
}

/// The station's view of other hosts: everything under `tonus/*/`.
pub async fn watch_hosts(
    session: zenoh::Session,
    hosts: SharedHosts,
    own: Option<String>,
) -> anyhow::Result<()> {
    let sub = session
        .declare_subscriber("tonus/**")
        .await
        .map_err(|e| anyhow::anyhow!("subscribing to tonus/**: {e}"))?;
    while let Ok(sample) = sub.recv_async().await {
        let key = sample.key_expr().as_str().to_string();
        let Some((host, trainer, kind)) = parse_key(&key) else {
            continue;
        };
        if own.as_deref() == Some(host) {
            continue;
        }
        let Ok(text) = sample.payload().try_to_string() else {
            continue;
        };
        let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
            continue;
        };
        let Ok(mut all) = hosts.lock() else { continue };
        let h = all.hosts.entry(host.to_string()).or_insert_with(|| Host {
            seen: Instant::now(),
            status: serde_json::Value::Null,
            trainers: BTreeMap::new(),
        });
        h.seen = Instant::now();
        match (trainer, kind) {
            (None, _) => {
                // Trainers the session no longer has go.
                let ids: Vec<String> = v["trainers"]
                    .as_array()
                    .map(|a| {
                        a.iter()
                            .filter_map(|t| t["id"].as_str().map(String::from))
                            .collect()
                    })
                    .unwrap_or_default();
                h.trainers.retain(|id, _| ids.contains(id));
                h.status = v;
            }
            (Some(t), "state") => {
                h.trainers.entry(t.to_string()).or_default().0 = v;
            }
            (Some(t), _) => {
                let q = &mut h.trainers.entry(t.to_string()).or_default().1;
                if q.len() == EVENTS_SHOWN {
                    q.pop_front();
                }
                q.push_back(v);
            }
        }
    }
    Ok(())
}

/// A query to a host's bridge; the first answer's JSON.
pub async fn query(
    session: &zenoh::Session,
    key: &str,
    payload: serde_json::Value,
) -> anyhow::Result<serde_json::Value> {
    let replies = session
        .get(key)
        .payload(payload.to_string())
        .timeout(Duration::from_secs(15))
        .await
        .map_err(|e| anyhow::anyhow!("querying {key}: {e}"))?;
    match replies.recv_async().await {
        Ok(reply) => match reply.result() {
            Ok(sample) => {
                let text = sample
                    .payload()
                    .try_to_string()
                    .map_err(|e| anyhow::anyhow!("{e}"))?;
                Ok(serde_json::from_str(&text)?)
            }
            Err(e) => anyhow::bail!("{key}: {}", e.payload().try_to_string().unwrap_or_default()),
        },
        Err(_) => anyhow::bail!("no bridge answered {key} (the host is gone, or unreachable)"),
    }
}

/// Every bridge's answer to `status` that reaches `session` within 3 s:
/// `{"ok", "host", "status"}` each.
pub async fn host_statuses(session: &zenoh::Session) -> anyhow::Result<Vec<serde_json::Value>> {
    let replies = session
        .get("tonus/*/status")
        .payload("{}")
        .timeout(Duration::from_secs(3))
        .await
        .map_err(|e| anyhow::anyhow!("querying tonus/*/status: {e}"))?;
    let mut hosts = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result()
            && let Ok(text) = sample.payload().try_to_string()
            && let Ok(v) = serde_json::from_str::<serde_json::Value>(&text)
        {
            hosts.push(v);
        }
    }
    Ok(hosts)
}

/// `tonus status --remote ENDPOINT...`: every host's trainers that the
/// bridges at these endpoints (and what they reach) answer for.
pub fn status_remote(
    connect: &[String],
    config: Option<&std::path::Path>,
    json: bool,
) -> anyhow::Result<std::process::ExitCode> {
    let hosts = with_session(
        &ZenohOptions {
            connect: connect.to_vec(),
            config: config.map(std::path::Path::to_path_buf),
            ..ZenohOptions::default()
        },
        async |session| host_statuses(session).await,
    )?;
    if json {
        println!("{}", serde_json::json!({ "hosts": hosts }));
    } else if hosts.is_empty() {
        println!("no bridge answered at {}", connect.join(", "));
    } else {
        for h in &hosts {
            let s = &h["status"];
            println!(
                "host {} — session {}",
                h["host"].as_str().unwrap_or("?"),
                s["session"].as_str().unwrap_or("(none)")
            );
            for t in s["trainers"].as_array().into_iter().flatten() {
                println!(
                    "  {:<12} {:<9} {:<26} {:>8.1} Hz  missed {:>5}  faults {:>3}",
                    t["id"].as_str().unwrap_or(""),
                    t["state"].as_str().unwrap_or(""),
                    t["behaviour"].as_str().unwrap_or(""),
                    t["rate_hz"].as_f64().unwrap_or(0.0),
                    t["missed_deadlines"],
                    t["faults"],
                );
            }
        }
    }
    Ok(if hosts.is_empty() {
        std::process::ExitCode::FAILURE
    } else {
        std::process::ExitCode::SUCCESS
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_example_lab_configuration_is_a_zenoh_configuration() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../profiles/zenoh/lab.json5");
        let config = zenoh::Config::from_file(&path)
            .expect("the example parses as a Zenoh 1.x configuration");
        let text = format!("{config:?}");
        assert!(text.contains("enable_mtls: Some(true)"), "{text}");
    }

    #[test]
    fn host_names_become_key_chunks() {
        assert_eq!(super::key_chunk("bench-3.lab"), "bench-3.lab");
        assert_eq!(super::key_chunk("a b/c*"), "a-b-c-");
        assert_eq!(super::key_chunk(""), "host");
    }
}
