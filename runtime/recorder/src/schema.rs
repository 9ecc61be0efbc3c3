//! The recording's messages, one type per channel: what the recorder
//! writes, what its readers (the soak, the station's remote recordings)
//! read, and what the Zenoh bridge sends of a trainer. Each channel's MCAP
//! JSON Schema is made from its type's table of fields ([`Field`]), and a
//! test holds each table to its type's serialized fields.

use serde::{Deserialize, Serialize};
use tonus_messages::{
    BehaviourRef, DeviceState, HostEvent, HostEventKind, MotorCommand, hex, read_str,
};

/// One field of a message, as its JSON Schema says it.
#[derive(Debug, Clone, Copy)]
pub struct Field {
    /// Its key.
    pub name: &'static str,
    /// Its JSON type: `integer`, `number`, `boolean`, `string`, or an
    /// array of one of them (`number[]`).
    pub kind: &'static str,
    /// What it is, with its unit.
    pub description: &'static str,
    /// The values a string may take (empty: any).
    pub values: &'static [&'static str],
}

const fn field(name: &'static str, kind: &'static str, description: &'static str) -> Field {
    Field {
        name,
        kind,
        description,
        values: &[],
    }
}

/// A channel's JSON Schema, from its title and fields.
pub fn json_schema(title: &str, fields: &[Field]) -> String {
    let property = |f: &Field| {
        let mut p = match f.kind.strip_suffix("[]") {
            Some(item) => serde_json::json!({ "type": "array", "items": { "type": item } }),
            None => serde_json::json!({ "type": f.kind }),
        };
        if !f.description.is_empty() {
            p["description"] = f.description.into();
        }
        if !f.values.is_empty() {
            p["enum"] = f.values.into();
        }
        p
    };
    let properties: serde_json::Map<String, serde_json::Value> = fields
        .iter()
        .map(|f| (f.name.to_string(), property(f)))
        .collect();
    serde_json::json!({ "title": title, "type": "object", "properties": properties }).to_string()
}

/// A `/state` message: the driver's state in one loop cycle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)] // each field is described in its FIELDS, the schema
pub struct StateRecord {
    pub seq: u64,
    pub time_s: f64,
    pub driver_state: u32,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub acceleration: Vec<f64>,
    pub motor_position: Vec<f64>,
    pub motor_velocity: Vec<f64>,
    pub spring_effort: Vec<f64>,
    pub interaction_effort: Vec<f64>,
    pub applied_effort: Vec<f64>,
}

impl StateRecord {
    /// The fields, as the schema says them.
    pub const FIELDS: &[Field] = &[
        field("seq", "integer", "loop cycle"),
        field("time_s", "number", "device time, s"),
        field(
            "driver_state",
            "integer",
            "0 disabled, 1 enabling, 2 active, 3 fault latched, 4 stopping",
        ),
        field(
            "position",
            "number[]",
            "joint position per joint: rad (revolute) or m (prismatic)",
        ),
        field("velocity", "number[]", "rad/s or m/s"),
        field("acceleration", "number[]", "rad/s^2 or m/s^2"),
        field(
            "motor_position",
            "number[]",
            "at the joint side of the spring: rad or m",
        ),
        field("motor_velocity", "number[]", "rad/s or m/s"),
        field(
            "spring_effort",
            "number[]",
            "torque (N·m) or force (N) in the series spring",
        ),
        field(
            "interaction_effort",
            "number[]",
            "estimated torque (N·m) or force (N) the person applies",
        ),
        field(
            "applied_effort",
            "number[]",
            "actuator effort the driver applied: N·m or N",
        ),
    ];

    /// The message of state `s`, its first `joints` joints, at `period_s`.
    pub fn of(s: &DeviceState, joints: usize, period_s: f64) -> Self {
        let j = joints.min(s.position.len());
        Self {
            seq: s.seq,
            time_s: s.seq as f64 * period_s,
            driver_state: s.driver_state,
            position: s.position[..j].to_vec(),
            velocity: s.velocity[..j].to_vec(),
            acceleration: s.acceleration[..j].to_vec(),
            motor_position: s.motor_position[..j].to_vec(),
            motor_velocity: s.motor_velocity[..j].to_vec(),
            spring_effort: s.spring_effort[..j].to_vec(),
            interaction_effort: s.interaction_effort[..j].to_vec(),
            applied_effort: s.applied_effort[..j].to_vec(),
        }
    }
}

/// A `/command` message: the controller's command, at the device time of
/// the state it answers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)] // each field is described in its FIELDS, the schema
pub struct CommandRecord {
    pub seq: u64,
    pub state_seq: u64,
    pub ref_seq: u64,
    pub time_s: f64,
    pub fallback: bool,
    pub mode: Vec<u32>,
    pub effort: Vec<f64>,
    pub desired_effort: Vec<f64>,
    pub estimated_effort: Vec<f64>,
    // Absent from recordings made before the passivity observer.
    #[serde(default)]
    pub behaviour_energy_j: Vec<f64>,
    #[serde(default)]
    pub added_damping: Vec<f64>,
}

impl CommandRecord {
    /// The fields, as the schema says them.
    pub const FIELDS: &[Field] = &[
        field("seq", "integer", "controller cycle"),
        field("state_seq", "integer", "the state it was computed from"),
        field("ref_seq", "integer", "the behaviour reference it used"),
        field("time_s", "number", "device time of that state, s"),
        field("fallback", "boolean", "the safe behaviour was rendered"),
        field(
            "mode",
            "integer[]",
            "0 off, 1 effort, 2 velocity, 3 position",
        ),
        field("effort", "number[]", "actuator effort asked: N·m or N"),
        field(
            "desired_effort",
            "number[]",
            "interaction torque (N·m) or force (N) the person should feel",
        ),
        field(
            "estimated_effort",
            "number[]",
            "interaction torque (N·m) or force (N) the person is estimated to feel",
        ),
        field(
            "behaviour_energy_j",
            "number[]",
            "the passivity observer: energy the behaviour gave the person since it took over, J",
        ),
        field(
            "added_damping",
            "number[]",
            "damping the passivity controller added: N·m·s/rad or N·s/m",
        ),
    ];

    /// The message of command `c`, its first `joints` joints, at `period_s`.
    pub fn of(c: &MotorCommand, joints: usize, period_s: f64) -> Self {
        let j = joints.min(c.effort.len());
        Self {
            seq: c.seq,
            state_seq: c.state_seq,
            ref_seq: c.ref_seq,
            time_s: c.state_seq as f64 * period_s,
            fallback: c.flags & MotorCommand::FLAG_FALLBACK != 0,
            mode: c.mode[..j].to_vec(),
            effort: c.effort[..j].to_vec(),
            desired_effort: c.desired_effort[..j].to_vec(),
            estimated_effort: c.estimated_effort[..j].to_vec(),
            behaviour_energy_j: c.behaviour_energy_j[..j].to_vec(),
            added_damping: c.added_damping[..j].to_vec(),
        }
    }
}

/// A `/reference` message: the behaviour's reference, at the device time
/// of the state it answers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)] // each field is described in its FIELDS, the schema
pub struct ReferenceRecord {
    pub seq: u64,
    pub state_seq: u64,
    pub time_s: f64,
    pub behaviour_instance: u64,
    pub effort: Vec<f64>,
    pub stiffness: Vec<f64>,
    pub damping: Vec<f64>,
    // Absent from recordings made before `tonus replay`.
    #[serde(default)]
    pub crossfade: bool,
}

impl ReferenceRecord {
    /// The fields, as the schema says them.
    pub const FIELDS: &[Field] = &[
        field("seq", "integer", "behaviour step"),
        field("state_seq", "integer", "the state it was computed from"),
        field("time_s", "number", "device time of that state, s"),
        field("behaviour_instance", "integer", ""),
        field(
            "effort",
            "number[]",
            "torque (N·m) or force (N) on the person",
        ),
        field("stiffness", "number[]", "N·m/rad or N/m"),
        field("damping", "number[]", "N·m·s/rad or N·s/m"),
        field(
            "crossfade",
            "boolean",
            "a swap's cross-fade produced it (old and new behaviour blended)",
        ),
    ];

    /// The message of reference `r`, its first `joints` joints, at `period_s`.
    pub fn of(r: &BehaviourRef, joints: usize, period_s: f64) -> Self {
        let j = joints.min(r.effort.len());
        Self {
            seq: r.seq,
            state_seq: r.state_seq,
            time_s: r.state_seq as f64 * period_s,
            behaviour_instance: r.behaviour_instance,
            effort: r.effort[..j].to_vec(),
            stiffness: r.stiffness[..j].to_vec(),
            damping: r.damping[..j].to_vec(),
            crossfade: r.flags & BehaviourRef::FLAG_CROSSFADE != 0,
        }
    }
}

/// An `/events` message: a behaviour host's event (`source`
/// `behaviour-host`, with the behaviour's fields), or what a heartbeat told
/// (`heartbeat`, without them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)] // each field is described in its FIELDS, the schema
pub struct EventRecord {
    /// Its number among the recording's events, from 1.
    pub seq: u64,
    pub time_s: f64,
    pub kind: String,
    pub source: String,
    pub detail: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub behaviour: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub version: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub library_sha256: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instance: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cycle: Option<u64>,
    // Absent from recordings made before `tonus replay`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_cycle: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parameters: Option<serde_json::Map<String, serde_json::Value>>,
}

/// The kinds an event may be: the behaviour host's, then the heartbeats'.
pub const EVENT_KINDS: &[&str] = &[
    "started",
    "swap_asked",
    "took_over",
    "swap_failed",
    "fault",
    "stalled",
    "fallback",
    "fallback_end",
    "estop",
    "estop_released",
];

impl EventRecord {
    /// The fields, as the schema says them.
    pub const FIELDS: &[Field] = &[
        field("seq", "integer", ""),
        field("time_s", "number", "device time"),
        Field {
            name: "kind",
            kind: "string",
            description: "",
            values: EVENT_KINDS,
        },
        field("source", "string", "the role that reported it"),
        field("behaviour", "string", ""),
        field("version", "string", ""),
        field(
            "library_sha256",
            "string",
            "SHA-256 of the plugin file, hex",
        ),
        field("instance", "integer", ""),
        field("cycle", "integer", ""),
        field(
            "first_cycle",
            "integer",
            "took_over: the cycle of the behaviour's first step (in shadow)",
        ),
        field(
            "parameters",
            "object",
            "the behaviour's parameters as written: numbers and words",
        ),
        field("detail", "string", ""),
    ];

    /// The message of a behaviour host's event, number `seq`.
    pub fn of_host(e: &HostEvent, seq: u64, period_s: f64) -> Self {
        Self {
            seq,
            time_s: e.cycle as f64 * period_s,
            kind: HostEventKind::from_u32(e.kind)
                .map_or("unknown", HostEventKind::name)
                .to_string(),
            source: "behaviour-host".into(),
            detail: read_str(&e.detail),
            behaviour: Some(read_str(&e.behaviour)),
            version: Some(read_str(&e.version)),
            library_sha256: Some(hex(&e.library_sha256)),
            instance: Some(e.instance),
            cycle: Some(e.cycle),
            first_cycle: Some(e.first_cycle),
            parameters: Some(parameters_json(&tonus_roles::swap::read_entries(
                &e.parameters,
                e.parameter_count,
            ))),
        }
    }

    /// The message of what a heartbeat told ([`crate::Incidents`]).
    pub fn of_incident(kind: &str, detail: &str, seq: u64, time_s: f64) -> Self {
        Self {
            seq,
            time_s,
            kind: kind.to_string(),
            source: "heartbeat".into(),
            detail: detail.to_string(),
            behaviour: None,
            version: None,
            library_sha256: None,
            instance: None,
            cycle: None,
            first_cycle: None,
            parameters: None,
        }
    }
}

/// A behaviour's parameters as an event records them: numbers and words.
pub fn parameters_json(
    entries: &[(String, tonus_plugin::Value)],
) -> serde_json::Map<String, serde_json::Value> {
    entries
        .iter()
        .map(|(k, v)| {
            let v = match v {
                tonus_plugin::Value::Number(n) => serde_json::json!(n),
                tonus_plugin::Value::Text(t) => serde_json::json!(t),
            };
            (k.clone(), v)
        })
        .collect()
}

/// The parameters an event recorded, as entries (what else it holds is not
/// a parameter).
pub fn parameters_of(
    json: &serde_json::Map<String, serde_json::Value>,
) -> Vec<(String, tonus_plugin::Value)> {
    json.iter()
        .filter_map(|(k, v)| {
            let v = match v {
                serde_json::Value::Number(n) => tonus_plugin::Value::Number(n.as_f64()?),
                serde_json::Value::String(s) => tonus_plugin::Value::Text(s.clone()),
                _ => return None,
            };
            Some((k.clone(), v))
        })
        .collect()
}

/// One message of a recording, of its channel.
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    /// `/state`.
    State(StateRecord),
    /// `/command`.
    Command(CommandRecord),
    /// `/reference`.
    Reference(ReferenceRecord),
    /// `/events`.
    Event(EventRecord),
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeSet;

    /// The keys `v` serializes with.
    fn keys(v: impl Serialize) -> BTreeSet<String> {
        match serde_json::to_value(v).unwrap() {
            serde_json::Value::Object(m) => m.keys().cloned().collect(),
            other => panic!("not an object: {other}"),
        }
    }

    fn names(fields: &[Field]) -> BTreeSet<String> {
        fields.iter().map(|f| f.name.to_string()).collect()
    }

    #[test]
    fn each_schema_names_every_field_its_message_has() {
        let state = StateRecord::of(&DeviceState::default(), 2, 1e-3);
        assert_eq!(keys(&state), names(StateRecord::FIELDS));
        let command = CommandRecord::of(&MotorCommand::default(), 2, 1e-3);
        assert_eq!(keys(&command), names(CommandRecord::FIELDS));
        let reference = ReferenceRecord::of(&BehaviourRef::default(), 2, 1e-3);
        assert_eq!(keys(&reference), names(ReferenceRecord::FIELDS));
        let host = EventRecord::of_host(&HostEvent::default(), 1, 1e-3);
        assert_eq!(keys(&host), names(EventRecord::FIELDS));
        // A heartbeat's event has the fields every event has, and no more.
        let incident = EventRecord::of_incident("estop", "", 1, 0.0);
        let common: BTreeSet<String> = ["seq", "time_s", "kind", "source", "detail"]
            .map(String::from)
            .into();
        assert_eq!(keys(&incident), common);
        // A table that lost a field no longer matches (the check can fail).
        assert_ne!(keys(&state), names(&StateRecord::FIELDS[1..]));
    }

    #[test]
    fn a_schema_is_json_schema_with_the_tables_fields() {
        let s: serde_json::Value =
            serde_json::from_str(&json_schema("tonus Event", EventRecord::FIELDS)).unwrap();
        assert_eq!(s["title"], "tonus Event");
        assert_eq!(s["properties"]["kind"]["enum"][2], "took_over");
        assert_eq!(s["properties"]["time_s"]["type"], "number");
        let s: serde_json::Value =
            serde_json::from_str(&json_schema("tonus MotorCommand", CommandRecord::FIELDS))
                .unwrap();
        assert_eq!(s["properties"]["mode"]["items"]["type"], "integer");
        assert!(s["properties"]["seq"].get("enum").is_none());
    }

    #[test]
    fn a_message_reads_back_as_it_was_written() {
        let mut s = DeviceState {
            seq: 7,
            ..DeviceState::default()
        };
        s.position[1] = 0.25;
        let r = StateRecord::of(&s, 2, 1e-3);
        let back: StateRecord = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
        assert_eq!(back, r);
        assert_eq!(back.position, vec![0.0, 0.25]);
        let e = EventRecord::of_incident("fallback", "controller", 3, 1.5);
        let back: EventRecord = serde_json::from_str(&serde_json::to_string(&e).unwrap()).unwrap();
        assert_eq!(back, e);
    }
}
