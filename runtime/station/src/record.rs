//! `tonus record --remote ENDPOINT...`: other hosts' trainers into MCAP,
//! from what their bridges publish (the decimated state and command, every
//! event), with the metadata a local recording of the same trainer carries
//! (asked of the bridge) and a `remote` record saying how it was made.

use super::remote::{self, ZenohOptions};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use tonus_recorder::{Channel, Mcap};

/// What `tonus record --remote` was asked.
pub struct Options {
    /// Zenoh endpoints of the bridges.
    pub connect: Vec<String>,
    /// A Zenoh configuration file (TLS, authentication).
    pub config: Option<PathBuf>,
    /// `HOST/TRAINER` to record (empty: every trainer the bridges answer for).
    pub trainers: Vec<String>,
    /// The file; `{host}` and `{trainer}` are replaced, and with several
    /// trainers and neither, `-HOST-TRAINER` goes before the extension.
    pub out: PathBuf,
    /// Seconds to record (None: until SIGINT or SIGTERM).
    pub duration_s: Option<f64>,
    /// Replace an existing recording (never a file that is not one).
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
type Found = (String, String, serde_json::Value);

async fn record(session: &zenoh::Session, o: &Options) -> anyhow::Result<Vec<serde_json::Value>> {
    let chosen = choose(o, remote::host_statuses(session).await?)?;
    let several = chosen.len() > 1;
    let mut targets = Vec::new();
    for found in &chosen {
        targets.push(open(session, o, found, several).await?);
    }
    let mut subs = Vec::new();
    for (i, t) in targets.iter().enumerate() {
        for kind in ["state", "events"] {
            let sub = session
                .declare_subscriber(format!("tonus/{}/{}/{kind}", t.host, t.id))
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
fn choose(o: &Options, statuses: Vec<serde_json::Value>) -> anyhow::Result<Vec<Found>> {
    let mut found: Vec<Found> = Vec::new();
    for v in statuses {
        let host = v["host"].as_str().unwrap_or("").to_string();
        for t in v["status"]["trainers"].as_array().into_iter().flatten() {
            if let Some(id) = t["id"].as_str() {
                found.push((host.clone(), id.to_string(), t.clone()));
            }
        }
    }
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
    let answer = remote::query(
        session,
        &format!("tonus/{host}/{id}/metadata"),
        serde_json::json!({}),
    )
    .await?;
    anyhow::ensure!(
        answer["ok"] == true,
        "{host}/{id}: {}",
        answer["message"].as_str().unwrap_or("no metadata")
    );
    let mut metadata: Vec<(String, BTreeMap<String, String>)> =
        serde_json::from_value(answer["metadata"].clone())?;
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
    if let Some(b) = card["plugin"].as_str() {
        mcap.note_plugin(
            b,
            card["behaviour_version"].as_str().unwrap_or(""),
            card["library_sha256"].as_str().unwrap_or(""),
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
    let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
        return Ok(());
    };
    let Some((_, _, kind)) = remote::parse_key(sample.key_expr().as_str()) else {
        return Ok(());
    };
    let now_ns = tonus_ipc::clock::monotonic_ns();
    let time = |m: &serde_json::Value| m["time_s"].as_f64().unwrap_or(0.0);
    let seq = |m: &serde_json::Value| m["seq"].as_u64().unwrap_or(0);
    if kind == "events" {
        t.events += 1;
        return t.mcap.put(Channel::Events, seq(&v), time(&v), now_ns, &v);
    }
    // The bridge sends each state once; a state seen again is a repeat,
    // and an older one a restarted driver's (kept).
    let state = &v["state"];
    if t.last_state_seq == Some(seq(state)) {
        return Ok(());
    }
    t.last_state_seq = Some(seq(state));
    t.states += 1;
    t.mcap
        .put(Channel::State, seq(state), time(state), now_ns, state)?;
    let command = &v["command"];
    if command.is_object() {
        t.commands += 1;
        t.mcap.put(
            Channel::Command,
            seq(command),
            time(command),
            now_ns,
            command,
        )?;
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
