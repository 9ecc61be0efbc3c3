//! The control actions on this host's trainers, as the page and the Zenoh
//! bridge ask for them: one parser and one code path, the terminal
//! commands' own functions (`tonus estop`, `estop --release`, `restart`,
//! `swap`), so a refusal reads the same wherever it was asked.

use crate::wire::{ActionBody, Answer};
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
    /// The action `name` with its body.
    pub fn parse(name: &str, body: &ActionBody) -> anyhow::Result<Self> {
        Ok(match name {
            "estop" => Self::Estop,
            "release" => Self::Release,
            "restart" => Self::Restart {
                role: body
                    .role
                    .clone()
                    .context("restart needs a role: driver, controller or behaviour-host")?,
            },
            "swap" => Self::Swap {
                behaviour: body.behaviour.clone().context("swap needs a behaviour")?,
                set: body.set.clone(),
            },
            "set" => {
                anyhow::ensure!(!body.set.is_empty(), "set needs at least one KEY=VALUE");
                Self::Set {
                    set: body.set.clone(),
                }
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
    /// (for [`Act::Set`]). A swap's answer carries every field of `tonus
    /// swap --json`.
    pub fn run(
        &self,
        client: &mut tonus_client::Session,
        trainer: &str,
        active: Option<&tonus_messages::SwapRequest>,
    ) -> anyhow::Result<Answer> {
        let swap = |client: &mut tonus_client::Session,
                    behaviour: &str,
                    entries: &[(String, tonus_plugin::Value)]| {
            let req = tonus_client::swap::request(behaviour, entries, false)?;
            let outcome = client.swap(trainer, req, Duration::from_secs(10))?;
            let took_over = outcome.status() == Some(tonus_messages::SwapStatus::TookOver);
            let mut a = Answer::new(took_over, tonus_messages::read_str(&outcome.last.message));
            if let serde_json::Value::Object(more) = outcome.json() {
                a.more = more;
                a.more.remove("message");
            }
            anyhow::Ok(a)
        };
        match self {
            Self::Estop => {
                let e = client.estop(trainer)?;
                Ok(Answer::new(true, e.words(trainer)))
            }
            Self::Release => {
                let r = client.release(trainer)?;
                Ok(Answer::new(true, r.words(trainer)))
            }
            Self::Restart { role } => {
                let (ok, m) = client.restart(trainer, role)?;
                Ok(Answer::new(ok, m))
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
    use crate::wire::ActionBody;

    #[test]
    fn actions_parse_with_their_bodies_and_say_what_is_missing() {
        let none = ActionBody::default();
        assert_eq!(Act::parse("estop", &none).unwrap(), Act::Estop);
        assert!(!Act::Estop.needs_token());
        let body = ActionBody {
            behaviour: Some("lead-pipe".into()),
            set: vec!["updrs=2".into()],
            ..ActionBody::default()
        };
        assert_eq!(
            Act::parse("swap", &body).unwrap(),
            Act::Swap {
                behaviour: "lead-pipe".into(),
                set: vec!["updrs=2".into()]
            }
        );
        assert!(Act::parse("release", &none).unwrap().needs_token());
        let e = |name: &str| format!("{:#}", Act::parse(name, &none).unwrap_err());
        assert!(e("swap").contains("needs a behaviour"));
        assert!(e("restart").contains("needs a role"));
        assert!(e("set").contains("at least one"));
        assert!(e("reboot").contains("no such action"));
    }

    #[test]
    fn a_body_that_is_not_an_action_body_says_what_one_is() {
        let e = |v| format!("{:#}", ActionBody::from_json(&v).unwrap_err());
        assert!(e(serde_json::json!({"set": "a=1"})).contains("KEY=VALUE"));
        assert!(e(serde_json::json!([1])).contains("KEY=VALUE"));
        let b =
            ActionBody::from_json(&serde_json::json!({"role": "driver", "token": "t"})).unwrap();
        assert_eq!(b.role.as_deref(), Some("driver"));
        assert_eq!(b.token.as_deref(), Some("t"));
    }
}
