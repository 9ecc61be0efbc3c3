//! `tonus run` and `tonus check`: a session loaded and checked as every
//! command loads it, run under the supervisor, and its summary printed.

use crate::cli::RunArgs;
use crate::{devices, home};
use anyhow::Context;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use tonus_config::{Clock, ConfigErrors};
use tonus_device::{FileKind, Session, load_session};
use tonus_ipc::signals;
use tonus_supervisor::{RunOptions, Summary};

/// The demo session (see [`home`] for where profiles are found).
pub(crate) fn default_session() -> anyhow::Result<PathBuf> {
    home::profile("sessions/demo.toml")
}

pub(crate) fn load(path: &Path) -> anyhow::Result<Session> {
    let session = load_session(path, devices::DEVICES).map_err(|e| anyhow::anyhow!("{e}"))?;
    tonus_behaviour_host::check_session(&session).map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(session)
}

/// The session's `record` by the rule a run applies: a recording never
/// replaces a file it did not write.
pub(crate) fn check_recordings(session: &Session) -> Result<(), ConfigErrors> {
    let s = &session.file.session;
    let stamp = tonus_supervisor::time_stamp();
    let errors: Vec<_> = session
        .recording_problems(None, s.record_overwrite, &stamp)
        .into_iter()
        .map(|(id, p)| {
            session.source.error_at(
                &["session".into(), "record".into()],
                format!("the recording of {id}: {p}"),
            )
        })
        .collect();
    if errors.is_empty() {
        Ok(())
    } else {
        Err(ConfigErrors(errors))
    }
}

/// What `tonus run` (and `bench loop`) asks of a run beyond its session.
#[derive(Default)]
pub(crate) struct Asked {
    pub(crate) clock: Option<Clock>,
    pub(crate) duration: Option<f64>,
    pub(crate) trace_dir: Option<PathBuf>,
    pub(crate) record: Option<PathBuf>,
    pub(crate) realtime: Option<tonus_config::RealtimeMode>,
    pub(crate) overwrite: bool,
    pub(crate) serve: Option<std::net::SocketAddr>,
}

pub(crate) fn supervise(
    namespace: &str,
    session_path: PathBuf,
    a: Asked,
) -> anyhow::Result<Summary> {
    let mut session = load(&session_path)?;
    if let Some(addr) = a.serve {
        let s = &mut session.file.session;
        // The rule of the session's own `serve`: beyond loopback only with a token file.
        if !addr.ip().is_loopback() && s.serve_token_file.is_none() {
            anyhow::bail!(
                "--serve {addr} is beyond this machine: set serve_token_file in the session, or listen on 127.0.0.1"
            );
        }
        s.serve = Some(addr.to_string());
    }
    signals::install();
    let opts = RunOptions {
        session_path,
        namespace_base: namespace.to_string(),
        clock: a.clock,
        duration_s: a.duration,
        exe: std::env::current_exe().context("locating the tonus executable")?,
        trace_dir: a.trace_dir,
        record: a.record,
        hold_at_cycle: 0,
        realtime: a.realtime,
        overwrite: a.overwrite,
    };
    tonus_supervisor::run(&session, &opts)
}

pub(crate) fn run(namespace: &str, args: RunArgs) -> anyhow::Result<ExitCode> {
    let path = match args.session {
        Some(p) => p,
        None => default_session()?,
    };
    let clock = args.lockstep.then_some(Clock::Lockstep);
    if let Some(problem) = args
        .record
        .as_deref()
        .and_then(tonus_device::recording_path_problem)
    {
        anyhow::bail!("--record: {problem}");
    }
    if let Some(dir) = &args.trace {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let summary = supervise(
        namespace,
        path,
        Asked {
            clock,
            duration: args.duration,
            trace_dir: args.trace.clone(),
            record: args.record.clone(),
            realtime: args.realtime,
            overwrite: args.overwrite,
            serve: args.serve,
        },
    )?;
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        tonus_supervisor::text::print_summary(&summary);
    }
    // A device that reported an impossible state is not a run that worked.
    let faulted: Vec<String> = summary
        .trainers
        .iter()
        .filter_map(|t| {
            let f = t.driver.as_ref()?.device_fault.as_ref()?;
            Some(format!("{}: {} (cycle {})", t.id, f.what, f.cycle))
        })
        .collect();
    if !faulted.is_empty() {
        eprintln!(
            "tonus: the run stopped on a device fault, output off: {}",
            faulted.join("; ")
        );
        return Ok(ExitCode::FAILURE);
    }
    // Ended in order, but not as asked: say so where the user looks.
    if !summary.problems.is_empty() {
        eprintln!(
            "tonus: the run did not do what it was asked: {}",
            summary.problems.join("; ")
        );
        return Ok(ExitCode::FAILURE);
    }
    Ok(ExitCode::SUCCESS)
}

pub(crate) fn check(files: &[PathBuf]) -> ExitCode {
    let mut ok = true;
    for f in files {
        let checked = tonus_device::check_file(f, devices::DEVICES).and_then(|kind| {
            if kind == FileKind::Session {
                let session = load_session(f, devices::DEVICES)?;
                tonus_behaviour_host::check_session(&session)?;
                check_recordings(&session)?;
            }
            Ok(kind)
        });
        match checked {
            Ok(kind) => println!(
                "{}: valid {}",
                f.display(),
                match kind {
                    FileKind::Profile => "profile",
                    FileKind::Session => "session",
                }
            ),
            Err(e) => {
                eprintln!("{e}");
                ok = false;
            }
        }
    }
    if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
