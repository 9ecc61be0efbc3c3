//! `tonus swap`, `tonus plugins`, `tonus plugin check` and `tonus replay`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

pub(crate) fn run_swap(
    namespace: &str,
    trainer: &str,
    behaviour: &str,
    set: &[String],
    timeout: f64,
    json: bool,
) -> anyhow::Result<ExitCode> {
    let entries = tonus_plugin_host::entries_from_args(set).map_err(|e| anyhow::anyhow!(e))?;
    // A path typed here is relative to where it was typed; the host takes it
    // only if it lies on the trainer's plugin search path.
    let behaviour = if (behaviour.contains('/') || behaviour.ends_with(".so"))
        && Path::new(behaviour).is_relative()
    {
        std::env::current_dir()?
            .join(behaviour)
            .display()
            .to_string()
    } else {
        behaviour.to_string()
    };
    let req = tonus_client::swap::request(&behaviour, &entries, false)?;
    let outcome = tonus_client::Session::connect(namespace)?.swap(
        trainer,
        req,
        Duration::from_secs_f64(timeout),
    )?;
    let ok = outcome.status() == Some(tonus_messages::SwapStatus::TookOver);
    if json {
        println!("{}", outcome.json());
    } else {
        println!("{}", outcome.describe(1e-3));
    }
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

pub(crate) fn list_plugins(extra: &[PathBuf]) -> ExitCode {
    let mut search = tonus_plugin_host::SearchPath::standard();
    for d in extra.iter().rev() {
        search.prepend(d.clone());
    }
    let dirs = search.dirs().to_vec();
    // Every library in a directory given explicitly; tonus plugins by name elsewhere.
    let mut found: Vec<(String, PathBuf)> = extra
        .iter()
        .flat_map(|d| tonus_plugin_host::libraries_in(d))
        .map(|p| (p.display().to_string(), p))
        .collect();
    for (name, path) in tonus_plugin_host::installed(&dirs) {
        if !found.iter().any(|(_, p)| p == &path) {
            found.push((name, path));
        }
    }
    if found.is_empty() {
        println!(
            "no plugins found in {}",
            dirs.iter()
                .map(|d| d.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
        println!("build them with: cargo build --workspace");
        return ExitCode::FAILURE;
    }
    for (name, path) in found {
        match tonus_plugin_host::Library::open(&tonus_plugin_host::given(path.clone()), None) {
            Ok(lib) => {
                let i = lib.info();
                println!("{} {} — {}", i.name, i.version, i.description);
                println!("  activity {}", i.activity.map_or("unknown", |a| a.word()));
                println!("  file {}", path.display());
                println!("  sha256 {}", tonus_messages::hex(lib.sha256()));
                for c in &i.choices {
                    let opts: Vec<String> = c
                        .options
                        .iter()
                        .enumerate()
                        .map(|(k, o)| {
                            if k == c.default_option {
                                format!("{}*", o.name)
                            } else {
                                o.name.clone()
                            }
                        })
                        .collect();
                    println!("  {} = {}   {}", c.key, opts.join(" | "), c.help);
                }
                for p in &i.params {
                    println!(
                        "  {} = {} [{} .. {} {}]   {}",
                        p.name, p.default_value, p.min, p.max, p.unit, p.help
                    );
                }
                if i.params.is_empty() && i.choices.is_empty() {
                    println!("  (no parameters)");
                }
            }
            Err(e) => println!("{name}: {e}"),
        }
    }
    ExitCode::SUCCESS
}

/// `tonus replay`: the summary printed, its files written; 1 when the
/// recorded behaviours (no --behaviour, no --set) no longer reproduce it.
pub(crate) fn replay(o: &tonus_replay::replay::Options) -> anyhow::Result<ExitCode> {
    let s = tonus_replay::replay::replay(o)?;
    match o.json {
        true => println!("{}", serde_json::to_string(&s)?),
        false => print!("{}", tonus_replay::replay::text(&s)),
    }
    let own_past = o.behaviour.is_none() && o.set.is_empty();
    Ok(ExitCode::from(u8::from(own_past && s.differing_cycles > 0)))
}

/// `tonus plugin check`: 1 when a behaviour declared passive gave energy or faulted.
pub(crate) fn check(o: &tonus_replay::check::Options) -> anyhow::Result<ExitCode> {
    let given = std::path::Path::new(&o.profile);
    let profile = match given.is_file() {
        true => given.to_path_buf(),
        false => crate::home::profile(&format!("{}.toml", o.profile))?,
    };
    let mut sessions: Vec<PathBuf> = std::fs::read_dir(crate::home::profiles()?.join("sessions"))
        .map(|d| d.flatten().map(|e| e.path()).collect())
        .unwrap_or_default();
    sessions.sort();
    let r = tonus_replay::check::check(o, &profile, &sessions, crate::devices::DEVICES)?;
    match o.json {
        true => println!("{}", serde_json::to_string(&r)?),
        false => print!("{}", tonus_replay::check::text(&r)),
    }
    Ok(ExitCode::from(u8::from(r.failed())))
}
