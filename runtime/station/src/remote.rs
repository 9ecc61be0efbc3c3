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

use crate::App;
use crate::hosts::{SharedHosts, ZenohOptions, key_chunk};
use crate::wire::{ActionBody, Answer, Key, StateMessage, StatusAnswer};
use std::collections::BTreeMap;
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

/// Queries a bridge answers per second, from all peers together; beyond, a
/// refusal that says so. E-stops have a bucket of their own, so that a storm
/// of other queries never keeps an e-stop out.
pub const QUERIES_PER_S: f64 = 50.0;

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

/// The station's link to other hosts: its Zenoh session, when it takes part.
#[derive(Default)]
pub(crate) struct Link(OnceLock<zenoh::Session>);

impl Link {
    /// Opens the session the options ask for, if any.
    pub(crate) async fn open(&self, o: &ZenohOptions) -> anyhow::Result<()> {
        if o.enabled() {
            let _ = self.0.set(open(o).await?);
        }
        Ok(())
    }

    /// Bridges this host's trainers (`--zenoh-listen`) and watches the other
    /// hosts' bridges, saying so on stdout.
    pub(crate) fn take_part(&self, app: &Arc<App>, o: &ZenohOptions) {
        let Some(session) = self.0.get() else { return };
        let host = o.host.clone().unwrap_or_else(crate::hosts::host_name);
        let own = (!o.listen.is_empty()).then(|| host.clone());
        if own.is_some() {
            println!(
                "bridge: trainers of this host under tonus/{host}/ on {}",
                o.listen.join(", ")
            );
            tokio::spawn(bridge(app.clone(), session.clone(), host, o.rate_hz));
        }
        if !o.connect.is_empty() {
            println!("station: the trainers of {}", o.connect.join(", "));
        }
        tokio::spawn(watch_hosts(session.clone(), app.hosts.clone(), own));
    }

    /// Closes the session (within 2 s), inside its runtime: peers see the
    /// station go at once.
    pub(crate) async fn close(&self) {
        if let Some(z) = self.0.get() {
            let _ = tokio::time::timeout(Duration::from_secs(2), z.close()).await;
        }
    }

    /// A query to another host's bridge; None when the station is
    /// connected to no other host.
    pub(crate) async fn query(
        &self,
        key: &str,
        payload: serde_json::Value,
    ) -> Option<anyhow::Result<serde_json::Value>> {
        Some(query(self.0.get()?, key, payload).await)
    }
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
        .declare_queryable(Key::all_of(&host))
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
                        let m = format!(
                            "refused: this bridge answers at most {QUERIES_PER_S} queries a second"
                        );
                        serde_json::to_string(&Answer::new(false, m)).unwrap_or_default()
                    };
                    let _ = query.reply(format!("tonus/{host}/{rest}"), reply).await;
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
            let events: Vec<(String, Vec<tonus_recorder::EventRecord>)> = v
                .events
                .iter_mut()
                .map(|(id, q)| (id.clone(), q.drain(..).collect()))
                .collect();
            (v.status.clone(), latest, events)
        };
        let joint_of = |id: &str| {
            status
                .trainers
                .iter()
                .find(|t| t.report.id == id)
                .map_or(0, |t| t.joint)
        };
        for (id, l) in latest {
            if sent.get(&id) == Some(&l.state.seq) {
                continue;
            }
            sent.insert(id.clone(), l.state.seq);
            let joints = l.state.joints as usize;
            let m = StateMessage {
                state: tonus_recorder::StateRecord::of(&l.state, joints, l.period_s),
                command: l
                    .command
                    .map(|c| tonus_recorder::CommandRecord::of(&c, joints, l.period_s)),
                joint: joint_of(&id),
                published_mono_ns: l.state.publish_mono_ns,
            };
            let trainer = key_chunk(&id);
            let key = Key::State {
                host: &host,
                trainer: &trainer,
            };
            put(&session, key, &m).await;
        }
        for (id, list) in events {
            let trainer = key_chunk(&id);
            for e in list {
                let key = Key::Events {
                    host: &host,
                    trainer: &trainer,
                };
                put(&session, key, &e).await;
            }
        }
        if last_status.elapsed() >= Duration::from_millis(500) {
            last_status = Instant::now();
            put(&session, Key::Status { host: &host }, &status).await;
        }
    }
    answering.abort();
    Ok(())
}

/// Publishes `value` as JSON under `key`; a message that cannot go is
/// dropped (the next one replaces it).
async fn put(session: &zenoh::Session, key: Key<'_>, value: &impl serde::Serialize) {
    if let Ok(text) = serde_json::to_string(value) {
        let _ = session.put(key.to_string(), text).await;
    }
}

/// One query to this host's bridge (`rest`: the key after `tonus/<host>/`):
/// its answer's JSON, a [`StatusAnswer`] to `status`, an [`Answer`] to
/// anything else.
async fn answer(app: &Arc<App>, host: &str, rest: &str, payload: &str) -> String {
    let text = |a: &Answer| serde_json::to_string(a).unwrap_or_default();
    let refuse = |m: String| text(&Answer::new(false, m));
    if rest == "status" {
        let status = app
            .view
            .lock()
            .map(|v| v.status.clone())
            .unwrap_or_default();
        let a = StatusAnswer {
            ok: true,
            host: host.to_string(),
            status,
        };
        return serde_json::to_string(&a).unwrap_or_default();
    }
    let body = if payload.trim().is_empty() {
        ActionBody::default()
    } else {
        match serde_json::from_str(payload)
            .map_err(anyhow::Error::from)
            .and_then(|v| ActionBody::from_json(&v))
        {
            Ok(b) => b,
            Err(e) => return refuse(format!("the query's payload: {e:#}")),
        }
    };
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
        let done = tokio::task::spawn_blocking({
            let trainer = trainer.clone();
            move || tonus_recorder::provenance::metadata_of_running(&session, &trainer, devices)
        })
        .await;
        return match done {
            Ok(Ok(list)) => {
                let mut a = Answer::new(true, format!("where {trainer}'s recording comes from"));
                a.more.insert("metadata".into(), serde_json::json!(list));
                text(&a)
            }
            Ok(Err(e)) => refuse(format!("{e:#}")),
            Err(e) => refuse(format!("{e}")),
        };
    }
    let act = match crate::act::Act::parse(action, &body) {
        Ok(a) => a,
        Err(e) => return refuse(format!("{e:#}")),
    };
    let token_ok = body
        .token
        .as_deref()
        .is_some_and(|t| crate::same(t.trim().as_bytes(), app.token.as_bytes()));
    if act.needs_token() && !token_ok {
        return refuse(format!(
            "{action} needs the station's token in the query (this bridge's token file); refused"
        ));
    }
    text(&crate::run_act(app.clone(), trainer, act).await)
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
        let Ok(text) = sample.payload().try_to_string() else {
            continue;
        };
        if let Ok(mut all) = hosts.lock() {
            all.take(sample.key_expr().as_str(), &text, own.as_deref());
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

/// Every bridge's answer to `status` that reaches `session` within 3 s.
pub async fn host_statuses(session: &zenoh::Session) -> anyhow::Result<Vec<StatusAnswer>> {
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
            && let Ok(a) = serde_json::from_str::<StatusAnswer>(&text)
        {
            hosts.push(a);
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
            println!(
                "host {} — session {}",
                h.host,
                h.status.session.as_deref().unwrap_or("(none)")
            );
            for t in &h.status.trainers {
                let r = &t.report;
                println!(
                    "  {:<12} {:<9} {:<26} {:>8.1} Hz  missed {:>5}  faults {:>3}",
                    r.id, r.state, r.behaviour, r.rate_hz, r.missed_deadlines, r.faults,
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
}
