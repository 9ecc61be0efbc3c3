//! Other hosts as a station knows them, and the options that take a
//! station onto Zenoh. The transport itself (the bridge, the view of other
//! hosts' bridges, queries) is [`crate::remote`], built with the crate's
//! `zenoh` feature (on by default); without it, a station and its commands
//! refuse the Zenoh options and say why.

use crate::wire::{Key, RemoteCard, RemoteHost, StateMessage, StationStatus};
use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tonus_recorder::EventRecord;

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
        #[cfg(not(feature = "zenoh"))]
        anyhow::ensure!(
            !self.enabled(),
            "this tonus was built without Zenoh (tonus-station's `zenoh` feature): \
             --zenoh-listen and --zenoh-connect need it"
        );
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
pub(crate) fn key_chunk(text: &str) -> String {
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

/// Other hosts, as the station sees them.
#[derive(Default)]
pub struct Hosts {
    hosts: BTreeMap<String, Host>,
}

/// Events kept per remote trainer.
const EVENTS_SHOWN: usize = 50;

struct Host {
    seen: Instant,
    /// The host's `status` (None: not heard yet).
    status: Option<StationStatus>,
    /// Per trainer: its newest `state` message, and its last events.
    trainers: BTreeMap<String, (Option<StateMessage>, VecDeque<EventRecord>)>,
}

/// Shared between the subscriber task and the handlers.
pub type SharedHosts = Arc<Mutex<Hosts>>;

impl Hosts {
    /// Every host heard from, with its trainers (each the card of its
    /// host's status, with the newest trace sample and its last events) and
    /// whether it is gone.
    pub fn view(&self) -> Vec<RemoteHost> {
        self.hosts
            .iter()
            .map(|(name, h)| RemoteHost {
                host: name.clone(),
                gone: h.seen.elapsed() > GONE_AFTER,
                seen_s_ago: h.seen.elapsed().as_secs_f64(),
                session: h.status.as_ref().and_then(|s| s.session.clone()),
                trainers: h
                    .status
                    .iter()
                    .flat_map(|s| &s.trainers)
                    .map(|card| {
                        let (state, events) = h
                            .trainers
                            .get(&card.report.id)
                            .map_or((None, Vec::new()), |(s, e)| {
                                (s.as_ref(), e.iter().cloned().collect())
                            });
                        RemoteCard {
                            card: card.clone(),
                            host: name.clone(),
                            sample: state.and_then(StateMessage::sample),
                            events,
                        }
                    })
                    .collect(),
            })
            .collect()
    }

    /// `host`, heard from now.
    fn heard(&mut self, host: &str) -> &mut Host {
        let h = self.hosts.entry(host.to_string()).or_insert_with(|| Host {
            seen: Instant::now(),
            status: None,
            trainers: BTreeMap::new(),
        });
        h.seen = Instant::now();
        h
    }

    /// Takes one message a host's bridge published under `key`; `own` is
    /// this station's own host, whose messages it shows from its own view.
    /// False when the key or the message is not one of ours.
    pub fn take(&mut self, key: &str, text: &str, own: Option<&str>) -> bool {
        let Some(key) = Key::parse(key) else {
            return false;
        };
        let host = key.host();
        if own == Some(host) {
            return true;
        }
        match key {
            Key::Status { .. } => {
                let Ok(status) = serde_json::from_str::<StationStatus>(text) else {
                    return false;
                };
                let h = self.heard(host);
                // Trainers the session no longer has go.
                h.trainers
                    .retain(|id, _| status.trainers.iter().any(|t| t.report.id == *id));
                h.status = Some(status);
            }
            Key::State { trainer: t, .. } => {
                let Ok(m) = serde_json::from_str::<StateMessage>(text) else {
                    return false;
                };
                self.heard(host)
                    .trainers
                    .entry(t.to_string())
                    .or_default()
                    .0 = Some(m);
            }
            Key::Action { .. } => return false,
            Key::Events { trainer: t, .. } => {
                let Ok(v) = serde_json::from_str::<EventRecord>(text) else {
                    return false;
                };
                let q = &mut self
                    .heard(host)
                    .trainers
                    .entry(t.to_string())
                    .or_default()
                    .1;
                if q.len() == EVENTS_SHOWN {
                    q.pop_front();
                }
                q.push_back(v);
            }
        }
        true
    }
}

/// Without the `zenoh` feature: the station's link to other hosts, which
/// there never are.
#[cfg(not(feature = "zenoh"))]
#[derive(Default)]
pub(crate) struct Link(());

#[cfg(not(feature = "zenoh"))]
impl Link {
    /// The options were checked ([`ZenohOptions::check`] refuses Zenoh in
    /// this build): nothing to open.
    pub(crate) async fn open(&self, _: &ZenohOptions) -> anyhow::Result<()> {
        Ok(())
    }

    pub(crate) fn take_part(&self, _: &Arc<crate::App>, _: &ZenohOptions) {}

    pub(crate) async fn close(&self) {}

    /// None: connected to no other host.
    pub(crate) async fn query(
        &self,
        _: &str,
        _: serde_json::Value,
    ) -> Option<anyhow::Result<serde_json::Value>> {
        None
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn host_names_become_key_chunks() {
        assert_eq!(super::key_chunk("bench-3.lab"), "bench-3.lab");
        assert_eq!(super::key_chunk("a b/c*"), "a-b-c-");
        assert_eq!(super::key_chunk(""), "host");
    }
}
