//! `tonus protocol classification`: the 15 conditions in a seeded order, one
//! trial each, swapped into a running trainer; judgements from an answers
//! file; confusion matrices and accuracies; the result saved beside the
//! recording, whose events show every trial's takeover.

mod common;

use common::{Sandbox, elbow_session, json};
use std::collections::BTreeSet;
use std::process::Command;

fn protocol(sb: &Sandbox, answers: &[String]) -> serde_json::Value {
    let file = sb.write("answers.txt", &(answers.join("\n") + "\n"));
    json(&sb.run(&[
        "protocol",
        "classification",
        "--trainer",
        "elbow-1",
        "--seed",
        "7",
        "--answers",
        file.to_str().unwrap(),
        "--trial-s",
        "0.05",
        "--json",
    ]))
}

fn answer_for(label: &str) -> String {
    // "LR UPDRS 2" → "lead-pipe 2", "Biceps SP MAS 1+" → "biceps-spasticity 1+".
    let w: Vec<&str> = label.split_whitespace().collect();
    match w.as_slice() {
        ["Healthy"] => "healthy".into(),
        ["LR", _, s] => format!("lead-pipe {s}"),
        ["CR", _, s] => format!("CR {s}"),
        ["Biceps", "SP", _, s] => format!("biceps SP {s}"),
        ["Triceps", "SP", _, s] => format!("triceps-spasticity {s}"),
        _ => panic!("{label}"),
    }
}

#[test]
fn the_classification_protocol_runs_on_a_live_trainer() {
    let sb = Sandbox::new("proto");
    let session = sb.write(
        "s.toml",
        &elbow_session("realtime", "name = \"transparency\"", &common::examiner(60)),
    );
    let recording = sb.dir.join("class.mcap");
    let mut child = sb.spawn_run(&session, 60, &["--record".as_ref(), recording.as_os_str()]);
    common::wait_for_trainer(&sb, "elbow-1", 4);

    // A trainee who always says healthy: the matrix's first column holds the
    // count of each condition family, the accuracies follow from it.
    let r = protocol(&sb, &vec!["healthy".to_string(); 15]);
    let trials = r["trials"].as_array().unwrap();
    let labels: Vec<String> = trials
        .iter()
        .map(|t| t["condition"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(
        labels.iter().collect::<BTreeSet<_>>().len(),
        15,
        "{labels:?}"
    );
    assert_eq!(r["seed"], 7);
    let confusion: Vec<Vec<u64>> = serde_json::from_value(r["confusion"].clone()).unwrap();
    assert_eq!(
        confusion,
        vec![
            vec![1, 0, 0, 0, 0],
            vec![3, 0, 0, 0, 0],
            vec![3, 0, 0, 0, 0],
            vec![4, 0, 0, 0, 0],
            vec![4, 0, 0, 0, 0]
        ]
    );
    assert_eq!(r["accuracy"]["healthy"]["behaviour_pct"], 100.0);
    assert_eq!(r["accuracy"]["cogwheel"]["behaviour_pct"], 0.0);
    assert!((r["accuracy_pct"].as_f64().unwrap() - 100.0 / 15.0).abs() < 1e-9);
    // The result is saved beside the recording.
    let saved = recording.with_extension("classification.json");
    let on_disk: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&saved).unwrap()).unwrap();
    assert_eq!(on_disk, r);

    // The same seed, the same order: a trainee who is always right scores 100 %,
    // with every severity on the diagonal.
    let right: Vec<String> = labels.iter().map(|l| answer_for(l)).collect();
    let r2 = protocol(&sb, &right);
    let labels2: Vec<&str> = r2["trials"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["condition"].as_str().unwrap())
        .collect();
    assert_eq!(labels2, labels);
    assert_eq!(r2["accuracy_pct"], 100.0);
    let lp: Vec<Vec<u64>> =
        serde_json::from_value(r2["severity_confusion"]["lead-pipe"]["matrix"].clone()).unwrap();
    assert_eq!(lp, vec![vec![1, 0, 0], vec![0, 1, 0], vec![0, 0, 1]]);

    // Stop the session; every trial's takeover is an event in the recording.
    // SAFETY: a signal to our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let status = child.wait().unwrap();
    assert!(status.success());
    let out = Command::new(common::python())
        .arg(common::root().join("scripts/oracles/read_mcap.py"))
        .arg(&recording)
        .output()
        .unwrap();
    let v = json(&out);
    let took: Vec<u64> = v["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["kind"] == "took_over")
        .map(|e| e["cycle"].as_u64().unwrap())
        .collect();
    for t in trials {
        assert!(
            took.contains(&t["took_over_cycle"].as_u64().unwrap()),
            "{t}"
        );
    }
    // 15 trials twice, and the restore after each run.
    assert_eq!(took.len(), 32, "{took:?}");
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}

#[test]
fn a_bad_answers_file_is_refused_before_the_first_trial() {
    let sb = Sandbox::new("protobad");
    let file = sb.write("a.txt", "healthy\nlead-pipe 7\n");
    let out = sb.run(&[
        "protocol",
        "classification",
        "--trainer",
        "elbow-1",
        "--answers",
        file.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("holds 2 answers; the test has 15 trials"),
        "{err}"
    );
    let mut lines = vec!["healthy"; 15];
    lines[3] = "lead-pipe 7";
    let file = sb.write("b.txt", &lines.join("\n"));
    let out = sb.run(&[
        "protocol",
        "classification",
        "--trainer",
        "elbow-1",
        "--answers",
        file.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("b.txt:4:") && err.contains("one of 1, 2, 3"),
        "{err}"
    );
}

/// The protocol answered at its prompts, as an investigator types: Enter to
/// start each trial, then the trainee's judgement (one typo, asked again);
/// the result saved where `--out` says, the same as it prints.
#[test]
fn the_protocol_is_answered_at_its_prompts_and_saved_where_asked() {
    use std::io::Write;
    use std::process::Stdio;
    let sb = Sandbox::new("protoprompt");
    let session = sb.write(
        "s.toml",
        &elbow_session(
            "realtime",
            "name = \"transparency\"",
            &common::examiner(600),
        ),
    );
    let child = sb.spawn_run(&session, 600, &[]);
    common::wait_for_trainer(&sb, "elbow-1", 3);
    let out = sb.dir.join("ours.json");
    let mut p = sb
        .tonus()
        .args([
            "protocol",
            "classification",
            "--trainer",
            "elbow-1",
            "--seed",
            "7",
            "--out",
        ])
        .arg(&out)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Typed ahead, line by line, as the prompts read them.
    let mut typed = String::from("\nlead-pipe seven\nhealthy\n");
    for _ in 1..15 {
        typed.push_str("\nhealthy\n");
    }
    p.stdin.take().unwrap().write_all(typed.as_bytes()).unwrap();
    let done = p.wait_with_output().unwrap();
    let (said, err) = (
        String::from_utf8_lossy(&done.stdout).to_string(),
        common::stderr(&done),
    );
    assert!(done.status.success(), "{said}{err}");
    for prompt in [
        "trial 1/15 is ready on the trainer",
        "trial 15: the trainee's judgement",
    ] {
        assert!(err.contains(prompt), "{prompt}: {err}");
    }
    assert_eq!(err.matches("; again").count(), 1, "{err}");
    assert!(
        said.contains(&format!("saved to {}", out.display())),
        "{said}"
    );
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(saved["seed"], 7, "{saved}");
    assert_eq!(saved["trials"].as_array().unwrap().len(), 15, "{saved}");
    // Every answer was healthy: right only for the one healthy condition.
    assert!((saved["accuracy_pct"].as_f64().unwrap() - 100.0 / 15.0).abs() < 1e-9);
    common::interrupt(child);
    assert!(sb.shm_files().is_empty(), "{:?}", sb.shm_files());
}
