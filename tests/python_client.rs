//! The Python client example (examples/python): the iceoryx2 Python package,
//! the same version as the crate, reads a running trainer's state and command
//! live, through the payload layouts the project publishes
//! (examples/python/tonus_payloads.py), which must match the Rust ones.

mod common;

use common::{Sandbox, elbow_session, python, root};
use std::collections::BTreeMap;
use std::mem::{align_of, offset_of, size_of};
use std::process::Command;
use tonus_messages::{DeviceState, GroupHeader, MotorCommand, Seat};

fn example_dir() -> std::path::PathBuf {
    root().join("examples/python")
}

#[test]
fn the_published_python_layouts_match_the_rust_payloads() {
    let script = "import ctypes, json, tonus_payloads as tp\n\
        print(json.dumps({c.__name__: {'size': ctypes.sizeof(c), 'align': ctypes.alignment(c), \
        'type_name': c.type_name(), 'fields': {f[0]: getattr(c, f[0]).offset for f in c._fields_}} \
        for c in (tp.DeviceState, tp.MotorCommand, tp.GroupHeader, tp.Seat)}))";
    let out = Command::new(python())
        .arg("-c")
        .arg(script)
        .current_dir(example_dir())
        .output()
        .unwrap();
    let v = common::json(&out);

    let state: BTreeMap<&str, usize> = [
        ("seq", offset_of!(DeviceState, seq)),
        ("time_ns", offset_of!(DeviceState, time_ns)),
        ("publish_mono_ns", offset_of!(DeviceState, publish_mono_ns)),
        ("joints", offset_of!(DeviceState, joints)),
        ("driver_state", offset_of!(DeviceState, driver_state)),
        ("position", offset_of!(DeviceState, position)),
        ("velocity", offset_of!(DeviceState, velocity)),
        ("acceleration", offset_of!(DeviceState, acceleration)),
        ("motor_position", offset_of!(DeviceState, motor_position)),
        ("motor_velocity", offset_of!(DeviceState, motor_velocity)),
        ("spring_effort", offset_of!(DeviceState, spring_effort)),
        (
            "interaction_effort",
            offset_of!(DeviceState, interaction_effort),
        ),
        ("applied_effort", offset_of!(DeviceState, applied_effort)),
        ("control_seq", offset_of!(DeviceState, control_seq)),
        ("control_mono_ns", offset_of!(DeviceState, control_mono_ns)),
    ]
    .into();
    let command: BTreeMap<&str, usize> = [
        ("seq", offset_of!(MotorCommand, seq)),
        ("state_seq", offset_of!(MotorCommand, state_seq)),
        ("ref_seq", offset_of!(MotorCommand, ref_seq)),
        ("publish_mono_ns", offset_of!(MotorCommand, publish_mono_ns)),
        ("joints", offset_of!(MotorCommand, joints)),
        ("flags", offset_of!(MotorCommand, flags)),
        ("mode", offset_of!(MotorCommand, mode)),
        ("effort", offset_of!(MotorCommand, effort)),
        ("velocity", offset_of!(MotorCommand, velocity)),
        ("position", offset_of!(MotorCommand, position)),
        ("desired_effort", offset_of!(MotorCommand, desired_effort)),
        (
            "estimated_effort",
            offset_of!(MotorCommand, estimated_effort),
        ),
        (
            "behaviour_energy_j",
            offset_of!(MotorCommand, behaviour_energy_j),
        ),
        ("added_damping", offset_of!(MotorCommand, added_damping)),
    ]
    .into();
    let header: BTreeMap<&str, usize> = [("written", offset_of!(GroupHeader, written))].into();
    let seat: BTreeMap<&str, usize> = [
        ("leader", offset_of!(Seat, leader)),
        ("slot", offset_of!(Seat, slot)),
        ("size", offset_of!(Seat, size)),
    ]
    .into();
    for (name, size, align, fields, type_name) in [
        (
            "GroupHeader",
            size_of::<GroupHeader>(),
            align_of::<GroupHeader>(),
            &header,
            "tonus::GroupHeader",
        ),
        (
            "Seat",
            size_of::<Seat>(),
            align_of::<Seat>(),
            &seat,
            "tonus::Seat",
        ),
        (
            "DeviceState",
            size_of::<DeviceState>(),
            align_of::<DeviceState>(),
            &state,
            "tonus::DeviceState.3",
        ),
        (
            "MotorCommand",
            size_of::<MotorCommand>(),
            align_of::<MotorCommand>(),
            &command,
            "tonus::MotorCommand.2",
        ),
    ] {
        let py = &v[name];
        assert_eq!(py["size"], size, "{name}: {py}");
        assert_eq!(py["align"], align, "{name}");
        assert_eq!(py["type_name"], type_name, "{name}");
        let py_fields: BTreeMap<String, usize> = py["fields"]
            .as_object()
            .unwrap()
            .iter()
            .map(|(k, o)| (k.clone(), o.as_u64().unwrap() as usize))
            .collect();
        let rust_fields: BTreeMap<String, usize> =
            fields.iter().map(|(k, o)| (k.to_string(), *o)).collect();
        assert_eq!(py_fields, rust_fields, "{name}");
    }
}

#[test]
fn the_python_example_reads_a_running_trainer_live() {
    let sb = Sandbox::new("py");
    // Two trainers in one execution group: the script reads the second,
    // slot 1 of the group's samples in the first one's namespace, through
    // the seat its driver publishes. The first one's examiner stays near
    // 45 degrees (to 50), the second's stretches to 150: a script that read
    // the wrong slot would never see the second's stretch.
    let one = elbow_session(
        "realtime",
        "name = \"spasticity\"\nmas = \"2\"",
        &common::examiner(3),
    );
    let at = one.find("[[trainer]]").unwrap();
    let (head, trainer) = one.split_at(at);
    let session = sb.write(
        "s.toml",
        &format!(
            "{}{}end_deg = 50.0\n\n{}",
            head.replace("[session]\n", "[session]\nisolation = \"group\"\n"),
            trainer,
            trainer.replace("id = \"elbow-1\"", "id = \"elbow-2\"")
        ),
    );
    // As the README says: `tonus run &`, then the script at once; it waits
    // for the topics and the first command itself.
    let child = sb.spawn_run(&session, 5, &[]);
    let out = Command::new(python())
        .arg("read_state.py")
        .args(["elbow-2", "--namespace", &sb.namespace, "--count", "150"])
        .current_dir(example_dir())
        .output()
        .unwrap();
    let summary = common::json(&child.wait_with_output().unwrap());
    assert!(
        out.status.success(),
        "read_state.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 150);
    assert_eq!(summary["trainers"][1]["id"], "elbow-2");
    let cycles = summary["trainers"][1]["driver"]["cycles"].as_u64().unwrap();
    let mut last = None;
    for l in &lines {
        let seq = l["seq"].as_u64().unwrap();
        assert!(last.is_none_or(|p| seq > p), "{l}");
        assert!(seq < cycles);
        last = Some(seq);
        assert!((l["time_s"].as_f64().unwrap() - seq as f64 * 1e-3).abs() < 1e-9);
        assert_eq!(l["joints"], 1);
        let deg = l["position"].as_f64().unwrap().to_degrees();
        assert!((44.0..151.0).contains(&deg), "{deg}");
        // Every line carries a command: none is printed before the first.
        assert!(l["desired_effort"].as_f64().is_some(), "{l}");
        assert!(l["command_state_seq"].as_u64().is_some(), "{l}");
    }
    // The second trainer's stretch (the first's examiner never passes 50
    // degrees): 1.5 s of lines from the start hold the stretch from 0.3 s.
    let top = lines
        .iter()
        .map(|l| l["position"].as_f64().unwrap().to_degrees())
        .fold(f64::MIN, f64::max);
    assert!(top > 70.0, "elbow-2 never passed {top} degrees");
    assert_eq!(summary["trainers"][0]["driver"]["group_size"], 2);
    // The newest command is the one computed from (about) the newest state.
    let l = lines.last().unwrap();
    let (seq, cmd) = (
        l["seq"].as_u64().unwrap(),
        l["command_state_seq"].as_u64().unwrap(),
    );
    assert!(cmd + 50 >= seq && cmd <= seq + 50, "{l}");
    assert!(l["desired_effort"].as_f64().unwrap().is_finite());
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}
