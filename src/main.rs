//! `tonus`: a runtime for series-elastic haptic devices.
//!
//! One binary plays every role: the commands people type (`run`, `check`,
//! `bench`) and the hidden `__role` the supervisor spawns per trainer.
// The commands' doc comments are their --help, written for people
// (`DIR/<trainer>.csv`), not HTML.
#![allow(rustdoc::invalid_html_tags)]

mod can;
mod cli;
mod control;
mod devices;
mod home;
mod new_device;
mod new_plugin;
mod plugins;
mod role;
mod session;

// Every thread counts its allocations (malloc and its kin, a plugin's
// included): a loop reports how many of its cycles allocated
// (`steady.allocations_per_cycle` in each role's report).
tonus_realtime::count_allocations!();
use clap::{CommandFactory, FromArgMatches};
use cli::{Bench, Can, Cli, Command, Protocol, isolations};
use plugins::{list_plugins, run_swap};
use session::{check, default_session, load, run};
use std::path::PathBuf;
use std::process::ExitCode;

fn main() -> ExitCode {
    // A closed stdout (`tonus plugins | head`) ends the program quietly.
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    // A role's process, as the supervisor starts it: not a user's command.
    let mut args = std::env::args_os().skip(1).peekable();
    if args.peek().is_some_and(|a| a == tonus_roles::ROLE_COMMAND) {
        init_tracing();
        return exit_code(
            tonus_roles::RoleCommand::parse(args)
                .map_err(|e| anyhow::anyhow!("{e}"))
                .and_then(|c| role::run(&c)),
        );
    }
    // The paper benches come from the robots' crates (`devices.rs`): their
    // subcommands are added to `bench` here and run before the rest is read.
    let matches = Cli::command()
        .mut_subcommand("bench", |b| {
            devices::BENCHES
                .iter()
                .fold(b, |b, bench| b.subcommand(bench.command()))
        })
        .get_matches();
    init_tracing();
    let outcome = match matches.subcommand() {
        Some(("bench", b)) => match b.subcommand().and_then(|(name, m)| {
            devices::BENCHES
                .iter()
                .find(|bench| bench.name() == name)
                .map(|bench| (*bench, m))
        }) {
            Some((bench, m)) => paper_bench(bench, m),
            None => dispatch(Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit())),
        },
        _ => dispatch(Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit())),
    };
    exit_code(outcome)
}

/// A command's exit code; its error, if any, on stderr.
fn exit_code(outcome: anyhow::Result<ExitCode>) -> ExitCode {
    outcome.unwrap_or_else(|e| {
        eprintln!("tonus: {e:#}");
        ExitCode::FAILURE
    })
}

/// Log lines on stderr, at `TONUS_LOG`'s level (default: warnings).
fn init_tracing() {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("TONUS_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .init();
}

/// `tonus bench NAME` of a robot's paper (`matches`: its subcommand's, with
/// the global options).
fn paper_bench(
    bench: &dyn tonus_bench_kit::Bench,
    matches: &clap::ArgMatches,
) -> anyhow::Result<ExitCode> {
    if let Some(dir) = matches.get_one::<PathBuf>("profiles") {
        home::set_profiles(dir.clone());
    }
    let namespace = matches
        .get_one::<String>("namespace")
        .cloned()
        .unwrap_or_else(|| "tonus".into());
    tonus_ipc::check_base(&namespace).map_err(|e| anyhow::anyhow!("--namespace: {e}"))?;
    bench.run(&bench_context(&namespace)?, matches)
}

/// The context the binary's own benches run their sessions in.
pub(crate) fn bench_context(namespace: &str) -> anyhow::Result<tonus_bench_kit::Context> {
    Ok(tonus_bench_kit::Context::new(
        namespace.to_string(),
        home::profiles()?,
        load,
    ))
}

fn dispatch(cli: Cli) -> anyhow::Result<ExitCode> {
    if let Some(dir) = &cli.profiles {
        home::set_profiles(dir.clone());
    }
    let uses_namespace = !matches!(
        cli.command,
        Command::Check { .. }
            | Command::Plugins { .. }
            | Command::NewPlugin { .. }
            | Command::NewDevice { .. }
            | Command::Plot { .. }
            | Command::Replay(_)
            | Command::Plugin { .. }
            | Command::Top { .. }
            | Command::Record(_)
    );
    if uses_namespace {
        tonus_ipc::check_base(&cli.namespace).map_err(|e| anyhow::anyhow!("--namespace: {e}"))?;
    }
    match cli.command {
        Command::Run(args) => run(&cli.namespace, args),
        Command::Check { files } => Ok(check(&files)),
        Command::Swap {
            trainer,
            behaviour,
            set,
            timeout,
            json,
        } => run_swap(&cli.namespace, &trainer, &behaviour, &set, timeout, json),
        Command::Plugins { path } => Ok(list_plugins(&path)),
        Command::Serve(o) => tonus_station::run(&cli.namespace, &o, devices::DEVICES),
        Command::Status {
            json,
            remote,
            zenoh_config,
        } => {
            if remote.is_empty() {
                control::status(&cli.namespace, json)
            } else {
                tonus_station::remote::status_remote(&remote, zenoh_config.as_deref(), json)
            }
        }
        Command::Estop {
            trainer,
            signal,
            release: false,
        } => control::estop(&cli.namespace, &trainer, signal),
        Command::Estop {
            trainer,
            release: true,
            ..
        } => control::release(&cli.namespace, &trainer),
        Command::Restart { trainer, role } => control::restart(&cli.namespace, &trainer, &role),
        Command::Can { can } => match can {
            Can::Dump {
                bus,
                seconds,
                count,
            } => can::dump(&cli.namespace, &bus, seconds, count),
            Can::Probe { bus, seconds } => can::probe(&cli.namespace, &bus, seconds),
            Can::Send { bus, frame } => can::send(&cli.namespace, &bus, &frame),
            Can::SimDrive(a) => can::sim_drive(&cli.namespace, &a),
        },
        Command::NewPlugin { name, dir } => new_plugin::create(&name, dir.as_deref()),
        Command::NewDevice { name, checkout } => new_device::create(&name, checkout.as_deref()),
        Command::Plot { file, out, joint } => {
            tonus_station::plot::run(&file, out, joint.as_deref())
        }
        Command::Replay(o) => tonus_replay::replay::run(&o),
        Command::Plugin {
            plugin: cli::Plugin::Check(o),
        } => tonus_replay::check::run(&o, &home::profiles()?, devices::DEVICES),
        Command::Protocol {
            protocol: Protocol::Classification(o),
        } => tonus_station::classification::classification(&cli.namespace, &o),
        Command::Top {
            once,
            interval,
            only,
            remote,
            zenoh_config,
        } => {
            if remote.is_empty() {
                tonus_station::top::run(once, interval, only.as_deref())
            } else {
                tonus_station::top::run_remote(&remote, zenoh_config.as_deref(), once, interval)
            }
        }
        Command::Record(o) => tonus_station::record::run(&o),
        Command::Bench { bench } => match bench {
            Bench::Loop(a) => tonus_benches::loops::run(&bench_context(&cli.namespace)?, a),
            Bench::Swap { swaps, json } => tonus_benches::runs::swap(
                &bench_context(&cli.namespace)?,
                &default_session()?,
                swaps,
                json,
            ),
            Bench::Faults {
                isolation,
                only,
                json,
            } => tonus_benches::runs::faults(
                &bench_context(&cli.namespace)?,
                &isolations(&isolation),
                &only,
                json,
            ),
            Bench::Soak {
                minutes,
                trainers,
                chaos,
                seed,
                json,
                under,
            } => tonus_soak::run(
                &cli.namespace,
                &tonus_soak::Options {
                    minutes,
                    trainers,
                    chaos,
                    seed,
                    json,
                    under: under.resolve()?,
                    profile: home::profile("elbow-trainer.toml")?,
                },
            ),
            Bench::Station {
                seconds,
                json,
                under,
            } => tonus_benches::station::run(
                &bench_context(&cli.namespace)?,
                json,
                seconds,
                &under.resolve()?,
            ),
            Bench::Remote { seconds, json } => {
                tonus_benches::remote::run(&bench_context(&cli.namespace)?, json, seconds)
            }
            Bench::Scale {
                duration,
                counts,
                isolation,
                json,
                under,
            } => tonus_benches::runs::scale(
                &bench_context(&cli.namespace)?,
                duration,
                &counts,
                &isolations(&isolation),
                &under.resolve()?,
                json,
            ),
        },
    }
}
