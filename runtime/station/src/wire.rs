//! The station's contracts: what its page and WebSocket, the Zenoh bridge,
//! and the commands that read other hosts (`status`, `top` and `record
//! --remote`, `bench remote`) send and read. JSON on the wire, these types
//! on both sides of it.
//!
//! A trainer's state and events inside them are a recording's `/state`,
//! `/command` and `/events` messages (`tonus_recorder`'s schema).

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use tonus_client::report::TrainerReport;
use tonus_recorder::{CommandRecord, EventRecord, StateRecord};

/// A key under `tonus/`: what a host's bridge publishes, and the queries it
/// answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Key<'a> {
    /// `tonus/<host>/status`: the host's [`StationStatus`], published twice
    /// a second; as a query (`*` for every host), a [`StatusAnswer`].
    Status {
        /// The host (`*` in a query to every host).
        host: &'a str,
    },
    /// `tonus/<host>/<trainer>/state`: a [`StateMessage`].
    State {
        /// The host.
        host: &'a str,
        /// The trainer.
        trainer: &'a str,
    },
    /// `tonus/<host>/<trainer>/events`: each an [`EventRecord`].
    Events {
        /// The host.
        host: &'a str,
        /// The trainer.
        trainer: &'a str,
    },
    /// `tonus/<host>/<trainer>/<action>`: a query with an [`ActionBody`]
    /// (`metadata`, `estop`, `release`, `restart`, `swap`, `set`), answered
    /// with an [`Answer`].
    Action {
        /// The host.
        host: &'a str,
        /// The trainer.
        trainer: &'a str,
        /// What is asked.
        action: &'a str,
    },
}

impl<'a> Key<'a> {
    /// The key `text` names; None for anything that is not one of ours.
    pub fn parse(text: &'a str) -> Option<Self> {
        let parts: Vec<&str> = text.split('/').collect();
        Some(match parts.as_slice() {
            ["tonus", host, "status"] => Self::Status { host },
            ["tonus", host, trainer, "state"] => Self::State { host, trainer },
            ["tonus", host, trainer, "events"] => Self::Events { host, trainer },
            ["tonus", host, trainer, action] => Self::Action {
                host,
                trainer,
                action,
            },
            _ => return None,
        })
    }

    /// The host it is under.
    pub fn host(&self) -> &'a str {
        match *self {
            Self::Status { host }
            | Self::State { host, .. }
            | Self::Events { host, .. }
            | Self::Action { host, .. } => host,
        }
    }

    /// Every key of `host` (`tonus/<host>/**`), to subscribe or answer.
    pub fn all_of(host: &str) -> String {
        format!("tonus/{host}/**")
    }
}

impl std::fmt::Display for Key<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Status { host } => write!(f, "tonus/{host}/status"),
            Self::State { host, trainer } => write!(f, "tonus/{host}/{trainer}/state"),
            Self::Events { host, trainer } => write!(f, "tonus/{host}/{trainer}/events"),
            Self::Action {
                host,
                trainer,
                action,
            } => write!(f, "tonus/{host}/{trainer}/{action}"),
        }
    }
}

/// This host's session as the page shows it: the status part of every
/// snapshot, and the bridge's `tonus/<host>/status`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StationStatus {
    /// The iceoryx2 namespace the station watches.
    pub namespace: String,
    /// A session is running there.
    pub running: bool,
    /// Its name (None: no session).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub session: Option<String>,
    /// Its supervisor's process.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub supervisor_pid: Option<u32>,
    /// Its trainers.
    pub trainers: Vec<TrainerCard>,
}

/// One trainer's card: its status as `tonus status --json` has it, and what
/// the page shows beyond.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainerCard {
    /// `tonus status --json`'s fields.
    #[serde(flatten)]
    pub report: TrainerReport,
    /// The driver's state: `disabled`, `enabling`, `active`, `latched` or
    /// `stopping` (None: no state seen yet).
    pub driver_state: Option<String>,
    /// The driver's output is on (enabling or active).
    pub output_on: bool,
    /// The running behaviour's parameters, as (name, value as written).
    pub params: Vec<(String, String)>,
    /// The running behaviour, as its host reports it.
    pub plugin: Option<String>,
    /// Its library's SHA-256, hex.
    pub library_sha256: Option<String>,
    /// Its version, as the host's events named it.
    pub behaviour_version: Option<String>,
    /// The joint the card shows (the busiest one).
    pub joint: usize,
    /// That joint's units.
    pub units: Units,
}

/// A joint's units, as the page labels its readouts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Units {
    /// Of its position (`rad` or `m`).
    pub position: String,
    /// Of its effort (`N·m` or `N`).
    pub effort: String,
}

/// One snapshot, as `/api/state` answers and the WebSocket sends.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Frame {
    /// The session's status.
    #[serde(flatten)]
    pub status: StationStatus,
    /// Per trainer: trace samples `[t_s, angle, desired, measured]` (all of
    /// the kept trace, or those since the last frame on the WebSocket).
    pub traces: BTreeMap<String, Vec<[f64; 4]>>,
    /// Snapshot number.
    pub seq: u64,
    /// Other hosts heard over Zenoh.
    pub remote: Vec<RemoteHost>,
}

/// Another host, as the station sees it over Zenoh.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RemoteHost {
    /// Its name under `tonus/`.
    pub host: String,
    /// Not heard from for [`crate::hosts::GONE_AFTER`].
    pub gone: bool,
    /// When it was last heard from, s ago.
    pub seen_s_ago: f64,
    /// Its session's name (None: none running).
    pub session: Option<String>,
    /// Its trainers.
    pub trainers: Vec<RemoteCard>,
}

/// A trainer of another host: its host's card, and what its bridge sent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RemoteCard {
    /// The card its host's station shows.
    #[serde(flatten)]
    pub card: TrainerCard,
    /// The host.
    pub host: String,
    /// Its newest trace sample (None: no state yet).
    pub sample: Option<TraceSample>,
    /// Its last events, as a recording's `/events` messages.
    pub events: Vec<EventRecord>,
}

/// The traced joint's (angle, desired effort, measured effort), SI.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TraceSample {
    /// Angle (or position).
    pub angle: f64,
    /// Desired effort on the person.
    pub desired: f64,
    /// Measured (estimated) effort.
    pub measured: f64,
}

/// `tonus/<host>/<trainer>/state`: a trainer's newest state and command.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateMessage {
    /// The state, as a recording's `/state` message.
    pub state: StateRecord,
    /// The command, as a recording's `/command` message.
    pub command: Option<CommandRecord>,
    /// The joint the trainer's card shows.
    pub joint: usize,
    /// When the driver published the state (its host's CLOCK_MONOTONIC), ns.
    pub published_mono_ns: u64,
}

impl StateMessage {
    /// The trace sample of the card's joint.
    pub fn sample(&self) -> Option<TraceSample> {
        let (j, c) = (self.joint, self.command.as_ref()?);
        Some(TraceSample {
            angle: *self.state.position.get(j)?,
            desired: *c.desired_effort.get(j)?,
            measured: *c.estimated_effort.get(j)?,
        })
    }
}

/// A bridge's answer to the query `tonus/<host>/status`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatusAnswer {
    /// Always true (a refusal is an [`Answer`]).
    pub ok: bool,
    /// The host that answered.
    pub host: String,
    /// Its session.
    pub status: StationStatus,
}

/// The answer to an action (the page's `POST`s, the bridge's queries):
/// whether it was done, in a sentence, and for a swap the fields of `tonus
/// swap --json` besides.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Answer {
    /// Done.
    pub ok: bool,
    /// What was done, or why not.
    pub message: String,
    /// Everything else the action said (a swap's outcome).
    #[serde(flatten)]
    pub more: serde_json::Map<String, serde_json::Value>,
}

impl Answer {
    /// An answer with nothing more than its sentence.
    pub fn new(ok: bool, message: impl Into<String>) -> Self {
        Self {
            ok,
            message: message.into(),
            more: serde_json::Map::new(),
        }
    }
}

/// The body of an action request: what the action needs (its name is in
/// the URL or the query's key), and the token where the action needs one.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ActionBody {
    /// For a restart: `driver`, `controller` or `behaviour-host`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub role: Option<String>,
    /// For a swap: the behaviour.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub behaviour: Option<String>,
    /// For a swap or a set: `KEY=VALUE` each.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub set: Vec<String>,
    /// The station's token (over Zenoh; the page sends it as a header).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub token: Option<String>,
}

impl ActionBody {
    /// The body of a request, as JSON; a refusal that says what a body is.
    pub fn from_json(v: &serde_json::Value) -> anyhow::Result<Self> {
        serde_json::from_value(v.clone()).map_err(|e| {
            anyhow::anyhow!(
                "the action's body is {{\"role\": …, \"behaviour\": …, \"set\": [\"KEY=VALUE\", …]}}: {e}"
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_read_back_as_they_are_written() {
        let keys = [
            Key::Status { host: "bench-3" },
            Key::Status { host: "*" },
            Key::State {
                host: "bench-3",
                trainer: "elbow-1",
            },
            Key::Events {
                host: "bench-3",
                trainer: "elbow-1",
            },
            Key::Action {
                host: "bench-3",
                trainer: "elbow-1",
                action: "estop",
            },
        ];
        for k in keys {
            let text = k.to_string();
            assert_eq!(Key::parse(&text), Some(k), "{text}");
            assert_eq!(Key::parse(&text).map(|k| k.host()), Some(k.host()));
        }
        assert_eq!(
            Key::State {
                host: "h",
                trainer: "t"
            }
            .to_string(),
            "tonus/h/t/state"
        );
        for other in ["tonus/h", "other/h/status", "tonus/h/t/a/b", ""] {
            assert_eq!(Key::parse(other), None, "{other}");
        }
        assert_eq!(Key::all_of("h"), "tonus/h/**");
    }

    #[test]
    fn a_station_without_a_session_says_so_without_session_fields() {
        let s = StationStatus {
            namespace: "lab".into(),
            ..StationStatus::default()
        };
        assert_eq!(
            serde_json::to_value(&s).unwrap(),
            serde_json::json!({ "namespace": "lab", "running": false, "trainers": [] })
        );
    }

    #[test]
    fn an_answer_keeps_what_the_action_said_beyond_its_sentence() {
        let text = r#"{"ok":true,"message":"took over","status":"took-over","takeover_cycles":40}"#;
        let a: Answer = serde_json::from_str(text).unwrap();
        assert!(a.ok);
        assert_eq!(a.more["takeover_cycles"], 40);
        assert_eq!(
            serde_json::to_value(&a).unwrap(),
            serde_json::from_str::<serde_json::Value>(text).unwrap()
        );
    }

    #[test]
    fn a_state_message_gives_the_sample_of_its_joint() {
        let mut s = tonus_messages::DeviceState::default();
        s.position[..2].copy_from_slice(&[0.1, 0.2]);
        let mut c = tonus_messages::MotorCommand::default();
        c.desired_effort[..2].copy_from_slice(&[1.0, 2.0]);
        c.estimated_effort[..2].copy_from_slice(&[1.5, 2.5]);
        let m = StateMessage {
            state: StateRecord::of(&s, 2, 1e-3),
            command: Some(CommandRecord::of(&c, 2, 1e-3)),
            joint: 1,
            published_mono_ns: 7,
        };
        let beyond = StateMessage {
            joint: 2,
            ..m.clone()
        };
        assert_eq!(beyond.sample(), None);
        assert_eq!(
            m.sample(),
            Some(TraceSample {
                angle: 0.2,
                desired: 2.0,
                measured: 2.5
            })
        );
        assert_eq!(StateMessage { command: None, ..m }.sample(), None);
    }
}
