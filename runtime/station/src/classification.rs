//! `tonus protocol classification`: the task-trainer paper's Classification
//! Test (Sec. III-C, Fig. 8) on a running elbow trainer. The 15 conditions in
//! a seeded random order, one trial each, swapped in without stopping the
//! loop; the operator confirms each trial's start; the trainee names the
//! behaviour and its severity (at a prompt, or from an answers file); at the
//! end, the confusion matrices and the accuracy per behaviour, printed and
//! saved (beside the trainer's recording when it is recorded).

use anyhow::{Context, bail};
use std::collections::BTreeMap;
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};
use tonus_elbow_trainer::conditions::{CONDITIONS, Condition, Family};
use tonus_ipc::{Namespace, topics};
use tonus_messages::{HostStatus, SwapStatus, read_str};
use tonus_plugin::Value;

/// The families in the order of the matrices, with their short names.
const FAMILIES: [(Family, &str); 5] = [
    (Family::Healthy, "healthy"),
    (Family::LeadPipe, "lead-pipe"),
    (Family::Cogwheel, "cogwheel"),
    (Family::BicepsSpasticity, "biceps-spasticity"),
    (Family::TricepsSpasticity, "triceps-spasticity"),
];

fn family_name(f: Family) -> &'static str {
    FAMILIES.iter().find(|x| x.0 == f).map_or("?", |x| x.1)
}

fn severities(f: Family) -> &'static [&'static str] {
    match f {
        Family::Healthy => &[""],
        Family::LeadPipe | Family::Cogwheel => &["1", "2", "3"],
        Family::BicepsSpasticity | Family::TricepsSpasticity => &["1", "1+", "2", "3"],
    }
}

/// A trainee's judgement.
#[derive(Debug, Clone, PartialEq)]
pub struct Judgement {
    family: Family,
    severity: String,
}

/// Reads "`behaviour [severity]`": `healthy`, `lead-pipe 2` (or `LR 2`),
/// `cogwheel 3` (`CR`), `biceps-spasticity 1+` (`biceps SP 1+`),
/// `triceps-spasticity 2` (`triceps SP 2`).
pub fn parse_judgement(text: &str) -> Result<Judgement, String> {
    let words: Vec<String> = text
        .split_whitespace()
        .map(|w| w.to_ascii_lowercase())
        .collect();
    let (family, rest) = match words
        .iter()
        .map(String::as_str)
        .collect::<Vec<_>>()
        .as_slice()
    {
        ["healthy" | "normal" | "transparency", rest @ ..] => (Family::Healthy, rest.to_vec()),
        ["lead-pipe" | "lr" | "leadpipe", rest @ ..] => (Family::LeadPipe, rest.to_vec()),
        ["cogwheel" | "cr", rest @ ..] => (Family::Cogwheel, rest.to_vec()),
        ["biceps-spasticity", rest @ ..] | ["biceps", "sp" | "spasticity", rest @ ..] => {
            (Family::BicepsSpasticity, rest.to_vec())
        }
        ["triceps-spasticity", rest @ ..] | ["triceps", "sp" | "spasticity", rest @ ..] => {
            (Family::TricepsSpasticity, rest.to_vec())
        }
        _ => {
            return Err(format!(
                "{text:?}: name a behaviour (healthy, lead-pipe, cogwheel, biceps-spasticity, triceps-spasticity) and its severity"
            ));
        }
    };
    let allowed = severities(family);
    let severity = match rest.as_slice() {
        [] if family == Family::Healthy => String::new(),
        [s] if family != Family::Healthy => {
            let s = s.trim_start_matches("updrs").trim_start_matches("mas");
            if !allowed.contains(&s) {
                return Err(format!(
                    "{text:?}: the severity of {} is one of {}",
                    family_name(family),
                    allowed.join(", ")
                ));
            }
            s.to_string()
        }
        _ if family == Family::Healthy => {
            return Err(format!("{text:?}: healthy has no severity"));
        }
        _ => {
            return Err(format!(
                "{text:?}: give one severity for {} ({})",
                family_name(family),
                allowed.join(", ")
            ));
        }
    };
    Ok(Judgement { family, severity })
}

/// Who runs the trials: confirms each one's start and enters the trainee's
/// judgement (at the terminal, from a file, or from the station's page).
pub trait Investigator {
    /// Trial `trial` of `total`, condition `label`, is on the trainer;
    /// returns when the trial may be judged.
    fn start(&mut self, trial: usize, total: usize, label: &str) -> anyhow::Result<()>;
    /// The trainee's judgement of trial `trial`.
    fn judgement(&mut self, trial: usize) -> anyhow::Result<Judgement>;
    /// Reports progress as a bar (nobody types).
    fn automated(&self) -> bool {
        false
    }
}

/// Where the judgements come from.
enum Answers {
    Prompt,
    File {
        path: PathBuf,
        lines: Vec<(usize, String)>,
        next: usize,
        trial_s: f64,
    },
}

impl Answers {
    fn open(path: Option<&Path>, trial_s: f64) -> anyhow::Result<Self> {
        let Some(path) = path else {
            return Ok(Self::Prompt);
        };
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading the answers file {}", path.display()))?;
        let lines: Vec<(usize, String)> = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.split('#').next().unwrap_or("").trim().to_string()))
            .filter(|(_, l)| !l.is_empty())
            .collect();
        if lines.len() != CONDITIONS.len() {
            bail!(
                "{} holds {} answers; the test has {} trials",
                path.display(),
                lines.len(),
                CONDITIONS.len()
            );
        }
        // Every answer is checked before the first trial starts.
        for (n, l) in &lines {
            parse_judgement(l).map_err(|e| anyhow::anyhow!("{}:{n}: {e}", path.display()))?;
        }
        Ok(Self::File {
            path: path.to_path_buf(),
            lines,
            next: 0,
            trial_s,
        })
    }
}

impl Investigator for Answers {
    fn start(&mut self, trial: usize, total: usize, _label: &str) -> anyhow::Result<()> {
        match self {
            Self::Prompt => {
                prompt(&format!(
                    "trial {trial}/{total} is ready on the trainer; press Enter to start it "
                ))?;
                Ok(())
            }
            Self::File { trial_s, .. } => {
                std::thread::sleep(Duration::from_secs_f64(*trial_s));
                Ok(())
            }
        }
    }

    fn automated(&self) -> bool {
        matches!(self, Self::File { .. })
    }

    fn judgement(&mut self, trial: usize) -> anyhow::Result<Judgement> {
        match self {
            Self::Prompt => loop {
                let line = prompt(&format!(
                    "trial {trial}: the trainee's judgement (e.g. `lead-pipe 2`, `biceps-spasticity 1+`, `healthy`): "
                ))?;
                match parse_judgement(&line) {
                    Ok(j) => return Ok(j),
                    Err(e) => eprintln!("  {e}; again"),
                }
            },
            Self::File {
                path, lines, next, ..
            } => {
                let (n, l) = &lines[*next];
                *next += 1;
                parse_judgement(l).map_err(|e| anyhow::anyhow!("{}:{n}: {e}", path.display()))
            }
        }
    }
}

fn prompt(text: &str) -> anyhow::Result<String> {
    let mut err = std::io::stderr();
    write!(err, "{text}")?;
    err.flush()?;
    let mut line = String::new();
    if std::io::stdin().lock().read_line(&mut line)? == 0 {
        bail!("the input ended before the test did");
    }
    Ok(line.trim().to_string())
}

fn swap_to(
    client: &mut tonus_client::Session,
    trainer: &str,
    c: &Condition,
) -> anyhow::Result<u64> {
    let entries: Vec<(String, Value)> = c
        .choices
        .iter()
        .map(|(k, v)| (k.to_string(), Value::Text(v.to_string())))
        .collect();
    let req = tonus_client::swap::request(c.behaviour, &entries, false)?;
    let outcome = client.swap(trainer, req, Duration::from_secs(10))?;
    if outcome.status() != Some(SwapStatus::TookOver) {
        bail!(
            "the swap to {} did not take over: {}",
            c.label,
            read_str(&outcome.last.message)
        );
    }
    Ok(outcome.last.takeover_cycle)
}

/// The trainer's current behaviour (to restore) and its recording, if any.
fn trainer_now(
    client: &mut tonus_client::Session,
    trainer: &str,
) -> anyhow::Result<(HostStatus, String)> {
    let recording = read_str(&client.trainer_status(trainer)?.recording);
    let base = client.base();
    let ns = Namespace::trainer(base, trainer)?;
    let node = ns.node(&format!("protocol-{}", std::process::id()))?;
    let sub = ns.subscriber(&node, topics::STATUS_BEHAVIOUR_HOST)?;
    let started = Instant::now();
    loop {
        if let Some(s) = sub.latest()? {
            return Ok((s, recording));
        }
        if started.elapsed() > Duration::from_secs(3) {
            bail!("trainer {trainer} published no behaviour status");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// What the protocol needs.
#[derive(clap::Args)]
pub struct Options {
    /// The running elbow trainer.
    #[arg(long)]
    pub trainer: String,
    /// Seed of the order (default: from the clock; printed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Read the judgements from this file (one per line, in trial order,
    /// e.g. `lead-pipe 2`) instead of prompting; trials start by themselves.
    #[arg(long, value_name = "FILE")]
    pub answers: Option<PathBuf>,
    /// With --answers: seconds each trial renders before its answer.
    #[arg(long, value_parser = tonus_config::args::seconds, default_value_t = 1.0)]
    pub trial_s: f64,
    /// Save the result here (default: beside the trainer's recording, or
    /// classification-<trainer>-seed<N>.json).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Print the result as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// `tonus protocol classification`.
pub fn classification(base: &str, o: &Options) -> anyhow::Result<ExitCode> {
    if !(o.trial_s.is_finite() && o.trial_s >= 0.0) {
        bail!("--trial-s must be a number of seconds, 0 or more");
    }
    let mut answers = Answers::open(o.answers.as_deref(), o.trial_s)?;
    let (result, out) = run_test(base, &o.trainer, o.seed, o.out.clone(), &mut answers)?;
    if o.json {
        println!("{result}");
    } else {
        print_result(&result);
        println!("saved to {}", out.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// The seed of a test that names none: from the clock.
pub fn clock_seed() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(1, |d| d.as_secs())
}

/// Runs the whole test on trainer `trainer` with `investigator`, restores
/// the trainer's behaviour, and saves the result (to `out`, or beside the
/// trainer's recording, or in the working directory); (result, where saved).
pub fn run_test(
    base: &str,
    trainer: &str,
    seed: Option<u64>,
    out: Option<PathBuf>,
    investigator: &mut dyn Investigator,
) -> anyhow::Result<(serde_json::Value, PathBuf)> {
    let mut client = tonus_client::Session::connect(base)?;
    let (before, recording) = trainer_now(&mut client, trainer)?;
    let seed = seed.unwrap_or_else(clock_seed);
    let order = order(seed);
    let total = order.len();
    let automated = investigator.automated();
    eprintln!(
        "classification test on trainer {trainer}: {total} conditions, seed {seed}{}",
        if recording.is_empty() {
            String::new()
        } else {
            format!(", recorded to {recording}")
        }
    );
    let started = Instant::now();
    let mut trials = Vec::new();
    let mut run = || -> anyhow::Result<()> {
        for (i, &c) in order.iter().enumerate() {
            let condition = &CONDITIONS[c];
            if automated {
                tonus_output::progress::report(
                    i,
                    total,
                    started,
                    &format!("trial {} of {total}", i + 1),
                );
            }
            let cycle = swap_to(&mut client, trainer, condition)?;
            investigator.start(i + 1, total, condition.label)?;
            let j = investigator.judgement(i + 1)?;
            trials.push(serde_json::json!({
                "trial": i + 1,
                "condition": condition.label,
                "behaviour": family_name(condition.family),
                "severity": condition.severity,
                "answer_behaviour": family_name(j.family),
                "answer_severity": j.severity,
                "behaviour_right": j.family == condition.family,
                "right": j.family == condition.family && j.severity == condition.severity,
                "took_over_cycle": cycle,
            }));
        }
        Ok(())
    };
    let ran = run();
    if automated {
        tonus_output::progress::report(total, total, started, "done");
        tonus_output::progress::finish();
    }
    // Back to what the trainer ran before the test, however it ended.
    let back = client.swap(trainer, before.active, Duration::from_secs(10));
    if let Err(e) = &back {
        eprintln!(
            "tonus: could not restore {}: {e:#}",
            read_str(&before.behaviour)
        );
    }
    ran?;
    let result = summarize(seed, trainer, &recording, &trials);
    let out = out.unwrap_or_else(|| {
        if recording.is_empty() {
            PathBuf::from(format!("classification-{trainer}-seed{seed}.json"))
        } else {
            Path::new(&recording).with_extension("classification.json")
        }
    });
    std::fs::write(&out, serde_json::to_string_pretty(&result)? + "\n")
        .with_context(|| format!("saving the result to {}", out.display()))?;
    Ok((result, out))
}

/// The conditions' order for `seed` (indices into [`CONDITIONS`]).
pub fn order(seed: u64) -> Vec<usize> {
    let mut order: Vec<usize> = (0..CONDITIONS.len()).collect();
    tonus_control::seeded::shuffle(&mut order, seed);
    order
}

/// Confusion matrices and accuracies from the trials.
fn summarize(
    seed: u64,
    trainer: &str,
    recording: &str,
    trials: &[serde_json::Value],
) -> serde_json::Value {
    let names: Vec<&str> = FAMILIES.iter().map(|f| f.1).collect();
    let mut matrix = vec![vec![0u32; names.len()]; names.len()];
    let mut severity: BTreeMap<&str, serde_json::Value> = BTreeMap::new();
    let mut accuracy = serde_json::Map::new();
    let index = |n: &str| names.iter().position(|x| *x == n).unwrap_or(0);
    for t in trials {
        let (a, b) = (
            index(t["behaviour"].as_str().unwrap_or("")),
            index(t["answer_behaviour"].as_str().unwrap_or("")),
        );
        matrix[a][b] += 1;
    }
    for (f, name) in FAMILIES {
        let mine: Vec<&serde_json::Value> =
            trials.iter().filter(|t| t["behaviour"] == name).collect();
        let right = mine.iter().filter(|t| t["behaviour_right"] == true).count();
        let both = mine.iter().filter(|t| t["right"] == true).count();
        accuracy.insert(
            name.to_string(),
            serde_json::json!({
                "trials": mine.len(),
                "behaviour_pct": 100.0 * right as f64 / mine.len().max(1) as f64,
                "severity_within_behaviour_pct": if right > 0 { 100.0 * both as f64 / right as f64 } else { 0.0 },
            }),
        );
        let levels = severities(f);
        if levels.len() > 1 {
            // Severity given the behaviour was named right.
            let mut m = vec![vec![0u32; levels.len()]; levels.len()];
            for t in mine.iter().filter(|t| t["behaviour_right"] == true) {
                let pos = |k: &str| {
                    levels
                        .iter()
                        .position(|l| t[k].as_str() == Some(l))
                        .unwrap_or(0)
                };
                m[pos("severity")][pos("answer_severity")] += 1;
            }
            severity.insert(name, serde_json::json!({ "levels": levels, "matrix": m }));
        }
    }
    let right = trials.iter().filter(|t| t["right"] == true).count();
    let behaviour_right = trials
        .iter()
        .filter(|t| t["behaviour_right"] == true)
        .count();
    serde_json::json!({
        "protocol": "classification",
        "trainer": trainer,
        "seed": seed,
        "recording": recording,
        "trials": trials,
        "behaviours": names,
        "confusion": matrix,
        "severity_confusion": severity,
        "accuracy": accuracy,
        "accuracy_pct": 100.0 * right as f64 / trials.len().max(1) as f64,
        "behaviour_accuracy_pct": 100.0 * behaviour_right as f64 / trials.len().max(1) as f64,
        "paper_accuracy_pct": 87.0,
    })
}

fn print_result(r: &serde_json::Value) {
    println!(
        "classification test, seed {}: {} trials",
        r["seed"],
        r["trials"].as_array().map_or(0, Vec::len)
    );
    if let Some(trials) = r["trials"].as_array() {
        for t in trials {
            println!(
                "  {:>2}. {:<18} answered {:<24} {}",
                t["trial"],
                t["condition"].as_str().unwrap_or(""),
                format!(
                    "{} {}",
                    t["answer_behaviour"].as_str().unwrap_or(""),
                    t["answer_severity"].as_str().unwrap_or("")
                ),
                if t["right"] == true {
                    "right"
                } else if t["behaviour_right"] == true {
                    "behaviour right, severity wrong"
                } else {
                    "wrong"
                }
            );
        }
    }
    let names: Vec<&str> = FAMILIES.iter().map(|f| f.1).collect();
    println!("behaviour confusion (rows: rendered, columns: answered):");
    print!("  {:<20}", "");
    for n in &names {
        print!(" {:>9}", &n[..n.len().min(9)]);
    }
    println!();
    if let Some(rows) = r["confusion"].as_array() {
        for (n, row) in names.iter().zip(rows) {
            print!("  {n:<20}");
            for v in row.as_array().into_iter().flatten() {
                print!(" {:>9}", v.as_u64().unwrap_or(0));
            }
            println!();
        }
    }
    if let Some(sev) = r["severity_confusion"].as_object() {
        for (name, s) in names.iter().filter_map(|n| sev.get(*n).map(|s| (n, s))) {
            let levels: Vec<&str> = s["levels"]
                .as_array()
                .into_iter()
                .flatten()
                .filter_map(|l| l.as_str())
                .collect();
            println!("severity within {name} (rows: rendered, columns: answered):");
            print!("  {:<6}", "");
            for l in &levels {
                print!(" {l:>4}");
            }
            println!();
            for (l, row) in levels
                .iter()
                .zip(s["matrix"].as_array().into_iter().flatten())
            {
                print!("  {l:<6}");
                for v in row.as_array().into_iter().flatten() {
                    print!(" {:>4}", v.as_u64().unwrap_or(0));
                }
                println!();
            }
        }
    }
    println!("accuracy per behaviour:");
    if let Some(acc) = r["accuracy"].as_object() {
        for name in names {
            let a = &acc[name];
            println!(
                "  {name:<20} behaviour {:>5.1} %  severity within it {:>5.1} %  ({} trials)",
                a["behaviour_pct"].as_f64().unwrap_or(0.0),
                a["severity_within_behaviour_pct"].as_f64().unwrap_or(0.0),
                a["trials"]
            );
        }
    }
    println!(
        "overall: behaviour and severity right {:.1} % [paper: 87 %], behaviour right {:.1} %",
        r["accuracy_pct"].as_f64().unwrap_or(0.0),
        r["behaviour_accuracy_pct"].as_f64().unwrap_or(0.0)
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn judgements_are_read_in_the_clinic_s_words() {
        let j = parse_judgement("LR 2").unwrap();
        assert_eq!((j.family, j.severity.as_str()), (Family::LeadPipe, "2"));
        let j = parse_judgement("biceps SP MAS1+").unwrap();
        assert_eq!(
            (j.family, j.severity.as_str()),
            (Family::BicepsSpasticity, "1+")
        );
        assert_eq!(parse_judgement("healthy").unwrap().family, Family::Healthy);
        assert!(
            parse_judgement("cogwheel 4")
                .unwrap_err()
                .contains("one of 1, 2, 3")
        );
        assert!(parse_judgement("healthy 2").is_err());
        assert!(parse_judgement("triceps-spasticity").is_err());
        assert!(parse_judgement("clonus 2").is_err());
    }
}
