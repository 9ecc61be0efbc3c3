//! The control actions on this host's trainers, as the page and the Zenoh
//! bridge ask for them: one parser and one code path, the terminal
//! commands' own functions (`tonus estop`, `estop --release`, `restart`,
//! `swap`), so a refusal reads the same wherever it was asked.

use anyhow::Context;
use std::time::Duration;

/// One control action.
#[derive(Debug, Clone, PartialEq)]
pub enum Act {
    /// Turn the output off (latched).
    Estop,
    /// Release the latch; the output ramps back on.
    Release,
    /// Restart one role (`driver`, `controller`, `behaviour-host`).
    Restart { role: String },
    /// Swap to `behaviour` with `set` (`KEY=VALUE`, as `tonus swap --set`).
    Swap { behaviour: String, set: Vec<String> },
    /// New parameters for the running behaviour: a swap to the same
    /// behaviour, its other parameters kept.
    Set { set: Vec<String> },
}

impl Act {
    /// The action `name` with its JSON body (`role`, `behaviour`, `set`).
    pub fn parse(name: &str, body: &serde_json::Value) -> anyhow::Result<Self> {
        let set = || -> anyhow::Result<Vec<String>> {
            match &body["set"] {
                serde_json::Value::Null => Ok(Vec::new()),
                serde_json::Value::Array(a) => a
                    .iter()
                    .map(|s| {
                        s.as_str()
                            .map(String::from)
                            .context("set holds KEY=VALUE strings")
                    })
                    .collect(),
                _ => anyhow::bail!("set is a list of KEY=VALUE strings"),
            }
        };
        Ok(match name {
            "estop" => Self::Estop,
            "release" => Self::Release,
            "restart" => Self::Restart {
                role: body["role"]
                    .as_str()
                    .context("restart needs a role: driver, controller or behaviour-host")?
                    .to_string(),
            },
            "swap" => Self::Swap {
                behaviour: body["behaviour"]
                    .as_str()
                    .context("swap needs a behaviour")?
                    .to_string(),
                set: set()?,
            },
            "set" => {
                let set = set()?;
                anyhow::ensure!(!set.is_empty(), "set needs at least one KEY=VALUE");
                Self::Set { set }
            }
            other => {
                anyhow::bail!("no such action {other:?}: estop, release, restart, swap or set")
            }
        })
    }

    /// Everything but an e-stop needs the station's token.
    pub fn needs_token(&self) -> bool {
        !matches!(self, Self::Estop)
    }

    /// Runs the action on trainer `trainer` through `client` (blocking);
    /// `active` is the running behaviour as the behaviour host reports it
    /// (for [`Act::Set`]). The answer: `ok`, `message`, and for a swap every
    /// field of `tonus swap --json`.
    pub fn run(
        &self,
        client: &mut tonus_client::Session,
        trainer: &str,
        active: Option<&tonus_messages::SwapRequest>,
    ) -> anyhow::Result<serde_json::Value> {
        let done = |ok: bool, message: String| serde_json::json!({ "ok": ok, "message": message });
        let swap = |client: &mut tonus_client::Session,
                    behaviour: &str,
                    entries: &[(String, tonus_plugin::Value)]| {
            let req = tonus_client::swap::request(behaviour, entries, false)?;
            let outcome = client.swap(trainer, req, Duration::from_secs(10))?;
            let mut v = outcome.json();
            v["ok"] = (v["status"] == "took-over").into();
            anyhow::Ok(v)
        };
        match self {
            Self::Estop => {
                let e = client.estop(trainer)?;
                Ok(done(true, e.words(trainer)))
            }
            Self::Release => {
                let r = client.release(trainer)?;
                Ok(done(true, r.words(trainer)))
            }
            Self::Restart { role } => {
                let (ok, m) = client.restart(trainer, role)?;
                Ok(done(ok, m))
            }
            Self::Swap { behaviour, set } => {
                let entries =
                    tonus_plugin_host::entries_from_args(set).map_err(|e| anyhow::anyhow!(e))?;
                swap(client, behaviour, &entries)
            }
            Self::Set { set } => {
                let active = active.with_context(|| {
                    format!("{trainer}'s behaviour host has not said what it runs yet")
                })?;
                let (behaviour, mut entries) = tonus_client::swap::entries(active);
                let new =
                    tonus_plugin_host::entries_from_args(set).map_err(|e| anyhow::anyhow!(e))?;
                for (k, v) in new {
                    match entries.iter_mut().find(|(key, _)| *key == k) {
                        Some(e) => e.1 = v,
                        None => entries.push((k, v)),
                    }
                }
                swap(client, &behaviour, &entries)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Act;
    use serde_json::json;

    #[test]
    fn actions_parse_with_their_bodies_and_say_what_is_missing() {
        assert_eq!(Act::parse("estop", &json!({})).unwrap(), Act::Estop);
        assert!(!Act::Estop.needs_token());
        assert_eq!(
            Act::parse(
                "swap",
                &json!({"behaviour": "lead-pipe", "set": ["updrs=2"]})
            )
            .unwrap(),
            Act::Swap {
                behaviour: "lead-pipe".into(),
                set: vec!["updrs=2".into()]
            }
        );
        assert!(Act::parse("release", &json!({})).unwrap().needs_token());
        let e = |name: &str, body| format!("{:#}", Act::parse(name, &body).unwrap_err());
        assert!(e("swap", json!({})).contains("needs a behaviour"));
        assert!(e("restart", json!({})).contains("needs a role"));
        assert!(e("set", json!({"set": []})).contains("at least one"));
        assert!(e("set", json!({"set": "a=1"})).contains("list of KEY=VALUE"));
        assert!(e("reboot", json!({})).contains("no such action"));
    }
}
