//! `tonus swap` and `tonus plugins`.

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
