//! `tonus record --remote ENDPOINT...`: other hosts' trainers into MCAP,
//! from what their bridges publish (the decimated state and command, every
//! event), with the metadata a local recording of the same trainer carries
//! (asked of the bridge) and a `remote` record saying how it was made.

use crate::hosts::ZenohOptions;
use crate::remote;
use crate::wire::{Answer, Key, StateMessage, StatusAnswer, TrainerCard};
use anyhow::Context;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use tonus_recorder::{EventRecord, Mcap, Record};

/// What `tonus record --remote` was asked.
#[derive(Debug, Clone, clap::Args)]
pub struct Options {
    /// The bridges' Zenoh endpoints (`tonus serve --zenoh-listen`; repeatable).
    #[arg(
        id = "remote",
        long = "remote",
        value_name = "ENDPOINT",
        required = true
    )]
    pub connect: Vec<String>,
    /// A Zenoh configuration file (TLS, authentication).
    #[arg(
        id = "zenoh_config",
        long = "zenoh-config",
        value_name = "ZENOH_CONFIG"
    )]
    pub config: Option<PathBuf>,
    /// HOST/TRAINER to record (repeatable; default: every trainer found).
    #[arg(id = "trainer", long = "trainer", value_name = "HOST/TRAINER")]
    pub trainers: Vec<String>,
    /// The MCAP file (`{host}` and `{trainer}` are replaced; with several
    /// trainers and neither, `-HOST-TRAINER` goes before the extension).
    #[arg(short = 'o', long = "out")]
    pub out: PathBuf,
    /// Seconds to record (default: until Ctrl-C).
    #[arg(id = "duration", long = "duration", value_name = "DURATION", value_parser = tonus_config::args::seconds)]
    pub duration_s: Option<f64>,
    /// Replace an existing recording (never a file that is not one).
    #[arg(long)]
    pub overwrite: bool,
}

/// The file trainer `host/id` is recorded into.
pub fn path_for(out: &Path, host: &str, id: &str, several: bool) -> PathBuf {
    let text = out.display().to_string();
    if text.contains("{host}") || text.contains("{trainer}") {
        return PathBuf::from(text.replace("{host}", host).replace("{trainer}", id));
    }
    if !several {
        return out.to_path_buf();
    }
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = match out.extension() {
        Some(e) => format!("{stem}-{host}-{id}.{}", e.to_string_lossy()),
        None => format!("{stem}-{host}-{id}"),
    };
    out.with_file_name(name)
}

struct Target {
    host: String,
    id: String,
    path: PathBuf,
    mcap: Mcap,
    states: u64,
    commands: u64,
    events: u64,
    last_state_seq: Option<u64>,
}

/// Records until the duration ends or a signal; prints one JSON line per
/// file written.
pub fn run(o: &Options) -> anyhow::Result<std::process::ExitCode> {
    if let Some(d) = o.duration_s {
        anyhow::ensure!(
            d.is_finite() && d > 0.0,
            "--duration must be a positive number of seconds (got {d})"
        );
    }
    for t in &o.trainers {
        anyhow::ensure!(
            t.split_once('/')
                .is_some_and(|(h, i)| !h.is_empty() && !i.is_empty()),
            "--trainer takes HOST/TRAINER (got {t:?})"
        );
    }
    tonus_ipc::signals::install();
    let zenoh = ZenohOptions {
        connect: o.connect.clone(),
        config: o.config.clone(),
        ..ZenohOptions::default()
    };
    let reports = remote::with_session(&zenoh, async |session| record(session, o).await)?;
    for r in &reports {
        println!("{r}");
    }
    Ok(std::process::ExitCode::SUCCESS)
}

/// A trainer a bridge answers for: its host, its id, and its status card.
type Found = (String, String, TrainerCard);

async fn record(session: &zenoh::Session, o: &Options) -> anyhow::Result<Vec<serde_json::Value>> {
    let chosen = choose(o, remote::host_statuses(session).await?)?;
    let several = chosen.len() > 1;
    let mut targets = Vec::new();
    for found in &chosen {
        targets.push(open(session, o, found, several).await?);
    }
    let mut subs = Vec::new();
    for (i, t) in targets.iter().enumerate() {
        let (host, trainer) = (t.host.as_str(), t.id.as_str());
        for key in [Key::State { host, trainer }, Key::Events { host, trainer }] {
            let sub = session
                .declare_subscriber(key.to_string())
                .await
                .map_err(|e| anyhow::anyhow!("subscribing to {}/{}: {e}", t.host, t.id))?;
            subs.push((i, sub));
        }
    }
    let started = Instant::now();
    let end = o.duration_s.map(Duration::from_secs_f64);
    loop {
        if tonus_ipc::signals::stop_requested() || end.is_some_and(|e| started.elapsed() >= e) {
            break;
        }
        let mut any = false;
        for (i, sub) in &subs {
            while let Ok(Some(sample)) = sub.try_recv() {
                any = true;
                take(&mut targets[*i], &sample)?;
            }
        }
        if !any {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    }
    let seconds = started.elapsed().as_secs_f64();
    targets.into_iter().map(|t| finish(t, seconds)).collect()
}

/// The trainers to record: what the bridges answer for (`statuses`),
/// checked against `--trainer`.
fn choose(o: &Options, statuses: Vec<StatusAnswer>) -> anyhow::Result<Vec<Found>> {
    let found: Vec<Found> = statuses
        .into_iter()
        .flat_map(|a| {
            let host = a.host;
            a.status
                .trainers
                .into_iter()
                .map(move |t| (host.clone(), t.report.id.clone(), t))
        })
        .collect();
    anyhow::ensure!(
        !found.is_empty(),
        "no bridge answered at {} (or its hosts run no trainer)",
        o.connect.join(", ")
    );
    if o.trainers.is_empty() {
        return Ok(found);
    }
    let mut chosen = Vec::new();
    for want in &o.trainers {
        match found.iter().find(|(h, i, _)| format!("{h}/{i}") == *want) {
            Some(t) => chosen.push(t.clone()),
            None => anyhow::bail!(
                "no trainer {want} among {}",
                found
                    .iter()
                    .map(|(h, i, _)| format!("{h}/{i}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        }
    }
    Ok(chosen)
}

/// One trainer's recording, opened with the metadata its bridge answers
/// (a local recording's, and how this one was made).
async fn open(
    session: &zenoh::Session,
    o: &Options,
    (host, id, card): &Found,
    several: bool,
) -> anyhow::Result<Target> {
    let answer: Answer = serde_json::from_value(
        remote::query(
            session,
            &Key::Action {
                host,
                trainer: id,
                action: "metadata",
            }
            .to_string(),
            serde_json::json!({}),
        )
        .await?,
    )?;
    anyhow::ensure!(answer.ok, "{host}/{id}: {}", answer.message);
    let mut metadata: Vec<(String, BTreeMap<String, String>)> = serde_json::from_value(
        answer
            .more
            .get("metadata")
            .cloned()
            .context("the bridge's answer has no metadata")?,
    )?;
    let mut how = BTreeMap::new();
    how.insert("host".to_string(), host.clone());
    how.insert("endpoints".to_string(), o.connect.join(","));
    how.insert(
        "made_by".to_string(),
        "tonus record --remote: the bridge's decimated state and command, every event".to_string(),
    );
    metadata.push(("remote".to_string(), how));
    let path = path_for(&o.out, host, id, several);
    let mut mcap = Mcap::create(&path, &metadata, o.overwrite)?;
    if let Some(b) = &card.plugin {
        mcap.note_plugin(
            b,
            card.behaviour_version.as_deref().unwrap_or(""),
            card.library_sha256.as_deref().unwrap_or(""),
        );
    }
    Ok(Target {
        host: host.clone(),
        id: id.clone(),
        path,
        mcap,
        states: 0,
        commands: 0,
        events: 0,
        last_state_seq: None,
    })
}

/// One message of a bridge into its trainer's recording: an event as it
/// came, a state once (with the command computed from it).
fn take(t: &mut Target, sample: &zenoh::sample::Sample) -> anyhow::Result<()> {
    let Ok(text) = sample.payload().try_to_string() else {
        return Ok(());
    };
    let Some(key) = Key::parse(sample.key_expr().as_str()) else {
        return Ok(());
    };
    let now_ns = tonus_ipc::clock::monotonic_ns();
    if matches!(key, Key::Events { .. }) {
        let Ok(e) = serde_json::from_str::<EventRecord>(&text) else {
            return Ok(());
        };
        t.events += 1;
        let (seq, time_s) = (e.seq, e.time_s);
        return t.mcap.put(seq, time_s, now_ns, &Record::Event(e));
    }
    let Ok(m) = serde_json::from_str::<StateMessage>(&text) else {
        return Ok(());
    };
    // The bridge sends each state once; a state seen again is a repeat,
    // and an older one a restarted driver's (kept).
    if t.last_state_seq == Some(m.state.seq) {
        return Ok(());
    }
    t.last_state_seq = Some(m.state.seq);
    t.states += 1;
    let (seq, time_s) = (m.state.seq, m.state.time_s);
    t.mcap.put(seq, time_s, now_ns, &Record::State(m.state))?;
    if let Some(c) = m.command {
        t.commands += 1;
        let (seq, time_s) = (c.seq, c.time_s);
        t.mcap.put(seq, time_s, now_ns, &Record::Command(c))?;
    }
    Ok(())
}

/// Closes one trainer's recording with its counts; its line of the report.
fn finish(t: Target, seconds: f64) -> anyhow::Result<serde_json::Value> {
    let mut summary = BTreeMap::new();
    summary.insert("/state messages".to_string(), t.states.to_string());
    summary.insert("/command messages".to_string(), t.commands.to_string());
    summary.insert("/events messages".to_string(), t.events.to_string());
    summary.insert("seconds".to_string(), format!("{seconds:.3}"));
    t.mcap.finish(summary)?;
    Ok(serde_json::json!({
        "host": t.host,
        "trainer": t.id,
        "path": t.path.display().to_string(),
        "messages": { "/state": t.states, "/command": t.commands, "/events": t.events },
        "seconds": seconds,
        "bytes": std::fs::metadata(&t.path).map_or(0, |m| m.len()),
    }))
}

#[cfg(test)]
mod tests {
    use super::path_for;
    use std::path::Path;

    #[test]
    fn each_remote_trainer_has_its_own_file() {
        let p = |out: &str, several| path_for(Path::new(out), "bench-1", "elbow", several);
        assert_eq!(p("run.mcap", false), Path::new("run.mcap"));
        assert_eq!(p("d/run.mcap", true), Path::new("d/run-bench-1-elbow.mcap"));
        assert_eq!(
            p("{host}_{trainer}.mcap", true),
            Path::new("bench-1_elbow.mcap")
        );
        assert_eq!(p("run", true), Path::new("run-bench-1-elbow"));
    }
}
