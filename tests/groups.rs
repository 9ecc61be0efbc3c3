//! Execution groups (`[session] isolation = "group"`): one driver, one
//! controller and one behaviour host process serve several trainers. What a
//! trainer feels must not depend on the company it keeps: each trainer of a
//! group, in lockstep, gives exactly the torque trace it gives alone. The
//! faults of a group's processes are in tests/faults.rs (`group_*`).

mod common;

use common::{Sandbox, elbow_profile, json};
use std::path::Path;

/// Eight trainers, each its own behaviour and examiner.
const TRAINERS: [(&str, &str, u32); 8] = [
    ("a", "name = \"lead-pipe\"\nupdrs = \"1\"", 1),
    ("b", "name = \"lead-pipe\"\nupdrs = \"3\"", 2),
    ("c", "name = \"cogwheel\"\nupdrs = \"2\"", 1),
    ("d", "name = \"spasticity\"\nmas = \"1+\"", 2),
    ("e", "name = \"spasticity\"\nmas = \"3\"", 1),
    ("f", "name = \"safe\"", 1),
    ("g", "name = \"cogwheel\"\nupdrs = \"3\"", 2),
    ("h", "name = \"spasticity\"\nmas = \"2\"", 1),
];

fn trainer(id: &str, behaviour: &str, reps: u32) -> String {
    format!(
        "[[trainer]]\nid = \"{id}\"\nprofile = \"{}\"\n\n[trainer.behaviour]\n{behaviour}\n\n\
         [trainer.operator]\nkind = \"examiner\"\nstretch_time_s = 0.8\nhold_s = 0.2\nrest_s = 0.3\nrepetitions = {reps}\n\n",
        elbow_profile().display()
    )
}

fn run_traced(sb: &Sandbox, session: &Path, traces: &Path) -> serde_json::Value {
    std::fs::create_dir_all(traces).unwrap();
    json(&sb.run(&[
        "run",
        session.to_str().unwrap(),
        "--lockstep",
        "--duration",
        "3",
        "--json",
        "--trace",
        traces.to_str().unwrap(),
    ]))
}

/// The test: a group of 8 in lockstep gives, for each trainer, the
/// same torque trace as that trainer run alone, number for number.
#[test]
fn a_group_of_eight_in_lockstep_gives_each_trainer_its_solo_trace() {
    let sb = Sandbox::new("grp8");
    let all: String = TRAINERS
        .iter()
        .map(|(id, b, reps)| trainer(id, b, *reps))
        .collect();
    let group = sb.write(
        "group.toml",
        &format!("[session]\nname = \"g\"\nisolation = \"group\"\ngroup_size = 8\n\n{all}"),
    );
    let grouped = run_traced(&sb, &group, &sb.dir.join("group"));
    // One process per role served all eight.
    let pids = |role: &str| -> std::collections::BTreeSet<u64> {
        grouped["processes"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|p| p["role"] == role)
            .map(|p| p["pid"].as_u64().unwrap())
            .collect()
    };
    for role in ["driver", "controller", "behaviour-host"] {
        assert_eq!(pids(role).len(), 1, "{role}: {:?}", pids(role));
    }
    for (i, (id, behaviour, reps)) in TRAINERS.iter().enumerate() {
        let solo = sb.write(
            &format!("solo-{id}.toml"),
            &format!(
                "[session]\nname = \"g\"\n\n{}",
                trainer(id, behaviour, *reps)
            ),
        );
        let alone = run_traced(&sb, &solo, &sb.dir.join(format!("solo-{id}")));
        let g = &grouped["trainers"][i];
        let a = &alone["trainers"][0];
        assert_eq!(g["id"], *id);
        assert_eq!(g["driver"]["group_size"], 8);
        assert_eq!(a["driver"]["group_size"], 1);
        assert_eq!(g["driver"]["cycles"], 3000, "{id}");
        // Full-precision figures, and the trace row by row.
        for key in [
            "rmse_nm",
            "rmse_all_nm",
            "peak_desired_nm",
            "mean_behaviour_nm",
        ] {
            assert_eq!(g["controller"][key], a["controller"][key], "{id}: {key}");
        }
        assert_eq!(
            g["driver"]["joints"], a["driver"]["joints"],
            "{id}: range and effort"
        );
        let read = |dir: &str| {
            std::fs::read_to_string(sb.dir.join(dir).join(format!("{id}.csv")))
                .unwrap_or_else(|e| panic!("{id}: trace in {dir}: {e}"))
        };
        let (gt, at) = (read("group"), read(&format!("solo-{id}")));
        assert_eq!(
            gt.lines().count(),
            3001,
            "{id}: a row per cycle and a header"
        );
        if let Some((n, (x, y))) = gt
            .lines()
            .zip(at.lines())
            .enumerate()
            .find(|(_, (x, y))| x != y)
        {
            panic!("{id}: the traces part at row {n}:\n group {x}\n alone {y}");
        }
        // The behaviour acted (every trainer but the safe one feels something).
        let behaviour_nm = a["controller"]["peak_behaviour_nm"][0].as_f64().unwrap();
        assert_eq!(behaviour_nm > 0.1, *id != "f", "{id}: {behaviour_nm}");
    }
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// Grouping is the session's to say, and checked like the rest of it.
#[test]
fn isolation_and_group_size_are_checked_with_the_line() {
    let sb = Sandbox::new("grpchk");
    let one = trainer("a", "name = \"safe\"", 1);
    for (name, head, says) in [
        (
            "zero",
            "isolation = \"group\"\ngroup_size = 0",
            "group_size must be 1 to 64 trainers (got 0)",
        ),
        (
            "solo",
            "isolation = \"trainer\"\ngroup_size = 4",
            "group_size applies only with isolation = \"group\"",
        ),
        ("word", "isolation = \"all\"", "unknown variant `all`"),
    ] {
        let path = sb.write(
            &format!("{name}.toml"),
            &format!("[session]\nname = \"x\"\n{head}\n\n{one}"),
        );
        let out = sb.run(&["check", path.to_str().unwrap()]);
        let err = common::stderr(&out);
        assert!(!out.status.success(), "{name}: accepted");
        assert!(err.contains(says), "{name}: {err}");
        assert!(
            err.contains(&format!("{name}.toml:")),
            "{name}: no line: {err}"
        );
    }
}

/// A trainer of a group is recorded from its slot of the group's samples:
/// each value once (a sample repeats the slots it did not advance), none
/// lost, and its own: the recording of the group's third trainer holds,
/// value for value, what that trainer's recording alone holds (lockstep:
/// the same trace either way).
#[test]
fn each_trainer_of_a_group_is_recorded_whole_from_its_slot() {
    let sb = Sandbox::new("grprec");
    let three: String = TRAINERS[..3]
        .iter()
        .map(|(id, b, reps)| trainer(id, b, *reps))
        .collect();
    let group = sb.write(
        "group.toml",
        &format!("[session]\nname = \"g\"\nisolation = \"group\"\n\n{three}"),
    );
    let (id, behaviour, reps) = TRAINERS[2];
    let solo = sb.write(
        "solo.toml",
        &format!(
            "[session]\nname = \"g\"\n\n{}",
            trainer(id, behaviour, reps)
        ),
    );
    let record = |session: &Path, dir: &str| {
        let file = sb.dir.join(dir).join("{trainer}.mcap");
        std::fs::create_dir_all(sb.dir.join(dir)).unwrap();
        json(&sb.run(&[
            "run",
            session.to_str().unwrap(),
            "--lockstep",
            "--duration",
            "2",
            "--json",
            "--record",
            file.to_str().unwrap(),
        ]))
    };
    let grouped = record(&group, "group");
    let alone = record(&solo, "solo");
    for (i, t) in grouped["trainers"].as_array().unwrap().iter().enumerate() {
        assert_eq!(t["id"], TRAINERS[i].0);
        assert_eq!(t["driver"]["group_size"], 3);
        let rec = &t["recorder"];
        assert_eq!(rec["messages"]["/state"], 2000, "{}: {rec}", t["id"]);
        assert_eq!(rec["messages"]["/command"], 2000, "{}: {rec}", t["id"]);
        for topic in ["/state", "/command", "/reference"] {
            assert_eq!(rec["gaps"][topic], 0, "{}: {rec}", t["id"]);
        }
    }
    // What a recording says of its trainer, without the clocks' stamps and
    // the behaviour's instance id (the host's count, over the group's):
    // each channel in its own order (how the channels interleave in the
    // file is the recorder's reading order, not the trainer's).
    let values = |file: std::path::PathBuf| {
        let rec = tonus_recorder::reader::Recording::open(&file).unwrap();
        let mut out = std::collections::BTreeMap::<String, Vec<String>>::new();
        rec.each(&["/state", "/command", "/reference"], |topic, v, _| {
            let mut v = v.clone();
            if let Some(o) = v.as_object_mut() {
                o.retain(|k, _| !k.contains("mono") && k != "behaviour_instance");
            }
            out.entry(topic.to_string())
                .or_default()
                .push(v.to_string());
        })
        .unwrap();
        out.into_iter()
            .flat_map(|(topic, vs)| vs.into_iter().map(move |v| format!("{topic} {v}")))
            .collect::<Vec<_>>()
    };
    let (g, a) = (
        values(sb.dir.join(format!("group/{id}.mcap"))),
        values(sb.dir.join(format!("solo/{id}.mcap"))),
    );
    assert_eq!(alone["trainers"][0]["recorder"]["messages"]["/state"], 2000);
    assert!(g.len() >= 4000, "{} values", g.len());
    if let Some((n, (x, y))) = g.iter().zip(&a).enumerate().find(|(_, (x, y))| x != y) {
        panic!("{id}: the recordings part at value {n}:\n group {x}\n alone {y}");
    }
    assert_eq!(g.len(), a.len());
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

/// A session of groups without a `group_size` is sized by the host: 20
/// trainers at 10 kHz, where a default group of 16 needs more than 70 % of
/// the 100 us period. The host measures a trainer alone and a group of 16
/// side by side, and the size it chooses is the largest whose group-cycle,
/// at the costs it measured, keeps 70 % of the period; the drivers serve
/// groups of that size, and what the groups then cost is what the
/// measurement foretold (within a factor of two: a busy host's figures
/// move by that much from second to second).
#[test]
fn groups_without_a_size_are_sized_by_the_host_to_keep_a_margin() {
    let sb = Sandbox::new("gfit");
    let trainers = common::elbow_trainers_at(&sb, 10000, 20);
    let session = sb.write(
        "fit.toml",
        &format!(
            "[session]\nname = \"fit\"\nclock = \"realtime\"\nisolation = \"group\"\n\n{trainers}"
        ),
    );
    let out = sb.run(&[
        "run",
        session.to_str().unwrap(),
        "--duration",
        "2",
        "--json",
    ]);
    let err = common::stderr(&out);
    let summary = json(&out);
    assert!(
        err.contains("sizing the groups: 17 trainers measured for 2.5 s"),
        "{err}"
    );
    let sizing = &summary["sizing"];
    let f = |key: &str| {
        sizing[key]
            .as_f64()
            .unwrap_or_else(|| panic!("{key}: {sizing}"))
    };
    let ids =
        |from: usize, to: usize| -> Vec<String> { (from..to).map(|i| format!("t{i}")).collect() };
    let measured_on: Vec<String> = serde_json::from_value(sizing["measured_on"].clone()).unwrap();
    assert_eq!(measured_on, ids(0, 17), "{sizing}");
    // The two figures are what the two groups measured: one alone costs
    // fixed + per trainer, sixteen fixed + 16 per trainer.
    let (fixed, per, alone, group) = (
        f("fixed_us_per_cycle"),
        f("per_trainer_us_per_cycle"),
        f("alone_us_per_cycle"),
        f("group_us_per_cycle"),
    );
    assert!(per > 0.0 && fixed > 0.0, "{sizing}");
    assert!((fixed + per - alone).abs() < 1e-6 * alone, "{sizing}");
    assert!(
        (fixed + 16.0 * per - group).abs() < 1e-6 * group,
        "{sizing}"
    );
    assert_eq!(f("period_us"), 100.0);
    // The largest size inside 70 us, at most the default 16; when a trainer
    // alone needs more, the default stays and the session is told.
    let size = sizing["group_size"].as_u64().unwrap() as usize;
    let need = |n: usize| fixed + n as f64 * per;
    let short = sizing["short"].as_str();
    if need(1) > 70.0 {
        assert_eq!(size, 16, "{sizing}");
        assert!(
            short.is_some_and(|s| s.starts_with("a trainer alone needs")),
            "{sizing}"
        );
    } else {
        assert!((1..=16).contains(&size), "{sizing}");
        assert!(need(size) <= 70.0, "{sizing}");
        assert!(size == 16 || need(size + 1) > 70.0, "{sizing}");
    }
    // Told as an incident from the start, when it is told at all.
    let told: Vec<&serde_json::Value> = summary["incidents"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|i| {
            i["what"]
                .as_str()
                .is_some_and(|w| w.starts_with("the session does not fit this host: "))
        })
        .collect();
    assert_eq!(told.len(), usize::from(short.is_some()), "{summary}");
    for i in told {
        assert_eq!(
            (i["at_s"].as_f64(), i["load"].as_bool()),
            (Some(0.0), Some(true))
        );
    }
    // The drivers serve groups of that size, in order.
    let groups = summary["groups"].as_array().unwrap();
    assert_eq!(groups.len(), 20usize.div_ceil(size), "{summary}");
    for (g, cost) in groups.iter().enumerate() {
        let members: Vec<String> = serde_json::from_value(cost["trainers"].clone()).unwrap();
        assert_eq!(members, ids(g * size, (g * size + size).min(20)));
        // What it cost, against what the measurement foretold.
        let measured = cost["cpu_us_per_cycle"].as_f64().unwrap();
        let foretold = need(members.len());
        assert!(
            cost["windows"].as_u64() > Some(0)
                && measured < 2.0 * foretold
                && measured > 0.5 * foretold,
            "group {g}: {measured} us per cycle, foretold {foretold}: {summary}"
        );
    }
    for (i, t) in summary["trainers"].as_array().unwrap().iter().enumerate() {
        let in_group = (size).min(20 - i / size * size);
        assert_eq!(t["driver"]["group_size"], in_group, "{}", t["id"]);
    }
    assert_eq!(summary["ended"], "session complete");
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}
