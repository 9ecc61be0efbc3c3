//! `tonus`: a runtime for series-elastic haptic devices.
//!
//! One binary plays every role: the commands people type (`run`, `check`,
//! `bench`) and the hidden `__role` the supervisor spawns per trainer.
// The commands' doc comments are their --help, written for people
// (`DIR/<trainer>.csv`), not HTML.
#![allow(rustdoc::invalid_html_tags)]

mod can;
mod control;
mod devices;
mod home;
mod new_device;
mod new_plugin;
mod top;

use anyhow::Context;

// Every thread counts its allocations (malloc and its kin, a plugin's
// included): a loop reports how many of its cycles allocated
// (`steady.allocations_per_cycle` in each role's report).
tonus_realtime::count_allocations!();
use clap::{Args, CommandFactory, FromArgMatches, Parser, Subcommand, ValueEnum};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;
use tonus_config::{Clock, ConfigErrors, Key};
use tonus_device::{FileKind, Session, load_session, load_session_of};
use tonus_ipc::{Namespace, signals};
use tonus_roles::Role;
use tonus_supervisor::{RunOptions, Summary};

#[derive(Parser)]
#[command(
    name = "tonus",
    version,
    about = "A runtime for series-elastic haptic devices"
)]
struct Cli {
    /// Prefix of every iceoryx2 namespace this invocation uses.
    #[arg(long, global = true, env = "TONUS_NAMESPACE", default_value = "tonus")]
    namespace: String,
    /// The folder of profiles and sessions (default: the working
    /// directory's checkout, else the one around the executable, else the
    /// ones built into this binary).
    #[arg(long, global = true, env = "TONUS_PROFILES", value_name = "DIR")]
    profiles: Option<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a session (default: profiles/sessions/demo.toml) and print a summary.
    Run(RunArgs),
    /// Validate profiles and sessions without starting anything.
    Check {
        /// Profile or session files.
        #[arg(required = true)]
        files: Vec<PathBuf>,
    },
    /// Swap a running trainer's behaviour without stopping its loop.
    Swap {
        /// The trainer id.
        #[arg(long)]
        trainer: String,
        /// A plugin name (see `tonus plugins`) or a library path.
        behaviour: String,
        /// Parameters and choices, e.g. `--set mas=1+ --set muscle=triceps`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// How long to wait for the takeover, s.
        #[arg(long, value_parser = seconds, default_value_t = 10.0)]
        timeout: f64,
        /// Print the final answer as JSON.
        #[arg(long)]
        json: bool,
    },
    /// The trainers of the running session: state, behaviour, loop rate, latency, faults.
    Status {
        /// Print one JSON object on stdout.
        #[arg(long)]
        json: bool,
        /// The trainers of other hosts instead: the bridges at these Zenoh
        /// endpoints (`tonus serve --zenoh-listen`; repeatable).
        #[arg(long)]
        remote: Vec<String>,
        /// A Zenoh configuration file (TLS, authentication) for --remote.
        #[arg(long)]
        zenoh_config: Option<PathBuf>,
    },
    /// Turn a trainer's output off at once (latched until released).
    Estop {
        /// The trainer id.
        #[arg(long)]
        trainer: String,
        /// Send SIGUSR1 to the driver instead of the request topic (a group's
        /// driver stops every device of its group).
        #[arg(long)]
        signal: bool,
        /// Release the trainer's e-stop (or any latched fault): the output
        /// ramps back on over the profile's enable ramp.
        #[arg(long, conflicts_with = "signal")]
        release: bool,
    },
    /// Restart one role of a running trainer (the driver is restarted only this way).
    Restart {
        /// The trainer id.
        #[arg(long)]
        trainer: String,
        /// driver, controller or behaviour-host.
        role: String,
    },
    /// List the installed behaviour plugins with their parameters.
    Plugins {
        /// Also look in this directory.
        #[arg(long)]
        path: Vec<PathBuf>,
    },
    /// Create plugins/NAME from a template that builds, loads and passes its test.
    NewPlugin {
        /// The behaviour's name (lowercase letters, digits, '-').
        name: String,
        /// Where to create it (default: the checkout's plugins/).
        #[arg(long)]
        dir: Option<PathBuf>,
    },
    /// Create a new robot from a template that builds, tests and runs: its
    /// crate under devices/, its profile and session, its registration.
    NewDevice {
        /// The robot's name (lowercase letters, digits, '-'): its device kind,
        /// crate (tonus-NAME), profile and bench.
        name: String,
        /// The checkout to add it to (default: the working directory's).
        #[arg(long, value_name = "DIR")]
        checkout: Option<PathBuf>,
    },
    /// Benchmarks that print their numbers.
    Bench {
        #[command(subcommand)]
        bench: Bench,
    },
    /// The instructor's station: a web page that shows every trainer of the
    /// session and runs it (swap, e-stop, restart, the classification test,
    /// recordings). Outside every loop's path.
    Serve(tonus_station::Options),
    /// Every trainer on this host, live: state, behaviour, loop rate,
    /// latency, missed deadlines, faults, a torque trace. Reads latest values
    /// only; never slows a loop.
    Top {
        /// Print one frame and exit.
        #[arg(long)]
        once: bool,
        /// Seconds between refreshes.
        #[arg(long, default_value_t = 0.25)]
        interval: f64,
        /// Only sessions whose namespace base starts with this.
        #[arg(long, value_name = "PREFIX", conflicts_with = "remote")]
        only: Option<String>,
        /// The trainers of other hosts instead: the bridges at these Zenoh
        /// endpoints (`tonus serve --zenoh-listen`; repeatable).
        #[arg(long, value_name = "ENDPOINT")]
        remote: Vec<String>,
        /// A Zenoh configuration file (TLS, authentication) for --remote.
        #[arg(long, requires = "remote")]
        zenoh_config: Option<PathBuf>,
    },
    /// Record other hosts' trainers into MCAP: the decimated state and
    /// command and every event their bridges publish, with the metadata of
    /// a local recording. (On this host: `tonus run --record`.)
    Record {
        /// The bridges' Zenoh endpoints (`tonus serve --zenoh-listen`; repeatable).
        #[arg(long, value_name = "ENDPOINT", required = true)]
        remote: Vec<String>,
        /// A Zenoh configuration file (TLS, authentication).
        #[arg(long)]
        zenoh_config: Option<PathBuf>,
        /// HOST/TRAINER to record (repeatable; default: every trainer found).
        #[arg(long, value_name = "HOST/TRAINER")]
        trainer: Vec<String>,
        /// The MCAP file (`{host}` and `{trainer}` are replaced; with several
        /// trainers and neither, `-HOST-TRAINER` goes before the extension).
        #[arg(short = 'o', long = "out")]
        out: PathBuf,
        /// Seconds to record (default: until Ctrl-C).
        #[arg(long, value_parser = seconds)]
        duration: Option<f64>,
        /// Replace an existing recording (never a file that is not one).
        #[arg(long)]
        overwrite: bool,
    },
    /// Protocols run on a running trainer.
    Protocol {
        #[command(subcommand)]
        protocol: Protocol,
    },
    /// Plot a recording: desired vs estimated user torque and the position over
    /// time, swaps and faults marked (the paper's Fig. 7).
    Plot {
        /// The MCAP file (`tonus run --record FILE`).
        file: PathBuf,
        /// The PNG to write (default: FILE with .png).
        #[arg(short = 'o', long = "out")]
        out: Option<PathBuf>,
        /// The joint to plot, by its profile name (default: the first).
        #[arg(long)]
        joint: Option<String>,
    },
    /// CAN buses: watch one, list its drives, send a frame, or play the
    /// elbow trainer's drive on a virtual bus.
    Can {
        #[command(subcommand)]
        can: Can,
    },
}

#[derive(Subcommand)]
enum Can {
    /// Print every frame on the bus, decoded where tonus knows it.
    Dump {
        /// `can0`, `vcan0`, or `sim:NAME` (a virtual bus of the namespace).
        #[arg(long)]
        bus: String,
        /// Stop after this many seconds.
        #[arg(long, value_parser = seconds)]
        seconds: Option<f64>,
        /// Stop after this many frames.
        #[arg(long)]
        count: Option<u64>,
    },
    /// List the C620 drives whose feedback reaches the bus.
    Probe {
        /// `can0`, `vcan0`, or `sim:NAME`.
        #[arg(long)]
        bus: String,
        /// How long to listen, s.
        #[arg(long, value_parser = seconds, default_value_t = 0.5)]
        seconds: f64,
    },
    /// Send one frame, in cansend's notation (`200#0400FC00`; an error
    /// frame on a virtual bus: `20000040#0000000000000000` is bus-off).
    Send {
        /// `can0`, `vcan0`, or `sim:NAME`.
        #[arg(long)]
        bus: String,
        /// The frame.
        frame: String,
    },
    /// Play the C620, its M3508 and the elbow trainer's plant on a virtual
    /// bus, answering set-points with feedback as the real drive does.
    SimMotor {
        /// `sim:NAME` (default: the profile's or the session's bus).
        #[arg(long)]
        bus: Option<String>,
        /// The elbow trainer's profile (its default operator moves the arm).
        #[arg(long, conflicts_with = "session")]
        profile: Option<PathBuf>,
        /// A session: play this trainer's drive, with its operator and backend.
        #[arg(long, requires = "trainer")]
        session: Option<PathBuf>,
        /// See --session.
        #[arg(long, requires = "session")]
        trainer: Option<String>,
        /// The drive's id, 1-8 (default: the profile's or the session's).
        #[arg(long)]
        drive_id: Option<u8>,
        /// Answer each set-point at once, one period per set-point.
        #[arg(long)]
        lockstep: bool,
        /// Real-time scheduling of the drive's loop (it stands for the
        /// drive's own microcontroller): auto, on or off.
        #[arg(long, value_name = "MODE", value_parser = parse_realtime, default_value = "auto")]
        realtime: tonus_config::RealtimeMode,
        /// A fault at a time of the plant: silent@S, bus-off@S, overheat@S.
        #[arg(long, value_name = "KIND@S")]
        inject: Vec<String>,
        /// Stop after this many seconds of the plant.
        #[arg(long, value_parser = seconds)]
        duration: Option<f64>,
    },
}

#[derive(Args)]
struct RunArgs {
    /// The session file.
    session: Option<PathBuf>,
    /// Run for this many seconds instead of the session's duration.
    #[arg(long, value_parser = seconds)]
    duration: Option<f64>,
    /// Step in lockstep (deterministic, faster than real time).
    #[arg(long)]
    lockstep: bool,
    /// Print one JSON object on stdout.
    #[arg(long)]
    json: bool,
    /// Write each controller's per-cycle trace to DIR/<trainer>.csv.
    #[arg(long, value_name = "DIR")]
    trace: Option<PathBuf>,
    /// Record every trainer's topics and events to this MCAP file
    /// (`{trainer}` in the name becomes the trainer's id; with several
    /// trainers the id is added before the extension otherwise).
    #[arg(long, value_name = "FILE")]
    record: Option<PathBuf>,
    /// Real-time scheduling of the loops, over the session's `realtime`:
    /// `auto` (where the host allows it), `on` (or refuse to start), `off`.
    #[arg(long, value_name = "MODE", value_parser = parse_realtime)]
    realtime: Option<tonus_config::RealtimeMode>,
    /// Replace an existing recording (never a session, a profile or a file
    /// that is not an MCAP recording).
    #[arg(long)]
    overwrite: bool,
    /// Serve the station on this address instead of the session's `serve`
    /// (port 0: a free one, printed at the start).
    #[arg(long, value_name = "ADDR:PORT")]
    serve: Option<std::net::SocketAddr>,
}

/// `--load N` and `--realtime MODES` of a bench.
#[derive(Args)]
struct UnderArgs {
    /// Run this many CPU hogs at normal priority beside the loops.
    #[arg(long, default_value_t = 0)]
    load: usize,
    /// Real time of each run, in turn (a list: off,on); default auto, as a
    /// session runs.
    #[arg(long, value_name = "MODES")]
    realtime: Option<String>,
}

impl UnderArgs {
    fn resolve(&self) -> anyhow::Result<tonus_bench_kit::Under> {
        Ok(tonus_bench_kit::Under {
            load: self.load,
            realtime: tonus_bench_kit::under::modes(self.realtime.as_deref(), || {
                vec![tonus_config::RealtimeMode::Auto]
            })?,
        })
    }
}

/// The largest number of seconds any option takes (11.6 days).
const MAX_SECONDS: f64 = 1e6;
/// The smallest: one loop period (a smaller one would round to nothing).
const MIN_SECONDS: f64 = 0.001;

/// A number of seconds on the command line: finite, more than 0, at most
/// [`MAX_SECONDS`] (so that every conversion to a `Duration` or a cycle
/// count holds).
fn seconds(s: &str) -> Result<f64, String> {
    s.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| (MIN_SECONDS..=MAX_SECONDS).contains(v))
        .ok_or_else(|| format!("{s:?}: a number of seconds, from {MIN_SECONDS} to {MAX_SECONDS}"))
}

/// A number of minutes on the command line (as [`seconds`]).
fn minutes(s: &str) -> Result<f64, String> {
    s.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| (MIN_SECONDS..=MAX_SECONDS).contains(&(v * 60.0)))
        .ok_or_else(|| {
            format!(
                "{s:?}: a number of minutes, from {} to {}",
                MIN_SECONDS / 60.0,
                MAX_SECONDS / 60.0
            )
        })
}

fn parse_realtime(s: &str) -> Result<tonus_config::RealtimeMode, String> {
    tonus_config::RealtimeMode::from_name(s).ok_or_else(|| format!("{s:?}: auto, on or off"))
}

#[derive(Subcommand)]
enum Protocol {
    /// The Classification Test (Fig. 8): the 15 conditions in a seeded random
    /// order, one trial each; the trainee names behaviour and severity; a
    /// confusion matrix and the accuracy per behaviour at the end.
    Classification {
        /// The running elbow trainer.
        #[arg(long)]
        trainer: String,
        /// Seed of the order (default: from the clock; printed).
        #[arg(long)]
        seed: Option<u64>,
        /// Read the judgements from this file (one per line, in trial order,
        /// e.g. `lead-pipe 2`) instead of prompting; trials start by themselves.
        #[arg(long, value_name = "FILE")]
        answers: Option<PathBuf>,
        /// With --answers: seconds each trial renders before its answer.
        #[arg(long, value_parser = seconds, default_value_t = 1.0)]
        trial_s: f64,
        /// Save the result here (default: beside the trainer's recording, or
        /// classification-<trainer>-seed<N>.json).
        #[arg(long, value_name = "FILE")]
        out: Option<PathBuf>,
        /// Print the result as one JSON object.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum Bench {
    /// One trainer in real time: cycles, missed deadlines, state-to-command latency.
    Loop {
        /// Seconds to run.
        #[arg(long, value_parser = seconds, default_value_t = 10.0)]
        duration: f64,
        /// The session to run (default: the demo).
        #[arg(long)]
        session: Option<PathBuf>,
        /// Run it a second time with a recorder, and print both side by side.
        #[arg(long)]
        record: bool,
        /// Print one JSON object on stdout.
        #[arg(long)]
        json: bool,
        /// Run this many CPU hogs at normal priority beside the loop.
        #[arg(long, default_value_t = 0)]
        load: usize,
        /// Real time of each run, side by side (default: off,on where the
        /// host allows real time, else off).
        #[arg(long, value_name = "MODES")]
        realtime: Option<String>,
    },
    /// The station: three trainers' loop figures with and without `tonus
    /// serve` and a page watching, and what an e-stop, a release and a swap
    /// cost from the HTTP request to the driver.
    Station {
        /// Seconds each run lasts.
        #[arg(long, value_parser = seconds, default_value_t = 10.0)]
        seconds: f64,
        /// Print one JSON object on stdout.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        under: UnderArgs,
    },
    /// The Zenoh bridge: e-stop, release and swap over loopback and over a
    /// delayed link, a state's age on arrival, what crosses the network per
    /// trainer, the bridge's CPU, and the loops beside it.
    Remote {
        /// Seconds of the measured window (at least 4).
        #[arg(long, value_parser = seconds, default_value_t = 10.0)]
        seconds: f64,
        /// Print one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Every fault scenario on two trainers: time to a safe state and to recovery.
    Faults {
        /// Which process isolation: `trainer`, `group` (the victim shares
        /// its processes with a group-mate), or both.
        #[arg(long, value_delimiter = ',', default_value = "trainer,group")]
        isolation: Vec<IsolationArg>,
        /// Only these scenarios, by name (host-kill, host-stop,
        /// controller-kill, controller-stop, driver-kill, driver-stop,
        /// supervisor-kill, supervisor-stop, plugin-segfault, plugin-hang,
        /// huge-command, estop-during-catch); every one by default.
        #[arg(long, value_delimiter = ',', value_name = "NAME")]
        only: Vec<String>,
        /// Print one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Simulated trainers in real time for minutes, recorded, behaviours
    /// swapped at seeded random times and, with --chaos, faults injected
    /// into the first: every cycle counted, every dropout with its cause,
    /// memory and descriptors, one verdict.
    Soak {
        /// Session length, minutes.
        #[arg(long, value_parser = minutes, default_value_t = 10.0)]
        minutes: f64,
        /// Trainers (each in its own processes; the first is the victim).
        #[arg(long, default_value_t = 2)]
        trainers: usize,
        /// Inject faults into the first trainer at seeded random times.
        #[arg(long)]
        chaos: bool,
        /// Seeds the swap and fault schedules.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Print one JSON object on stdout.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        under: UnderArgs,
    },
    /// 1 to 32 simulated trainers in real time: missed deadlines, latency, CPU.
    Scale {
        /// Seconds per count.
        #[arg(long, value_parser = seconds, default_value_t = 10.0)]
        duration: f64,
        /// The trainer counts.
        #[arg(long, value_delimiter = ',', default_value = "1,4,16,32,64")]
        counts: Vec<usize>,
        /// Which process isolation: `trainer` (a driver, controller and
        /// behaviour host per trainer), `group` (per group of up to 64), or both.
        #[arg(long, value_delimiter = ',', default_value = "trainer,group")]
        isolation: Vec<IsolationArg>,
        /// Print one JSON object on stdout.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        under: UnderArgs,
    },
    /// Behaviour swaps in real time on one trainer: missed deadlines, takeover latency, cross-fade steps.
    Swap {
        /// How many swaps.
        #[arg(long, default_value_t = 100)]
        swaps: usize,
        /// Print one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
}

/// `--isolation` of `bench scale`.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum IsolationArg {
    Trainer,
    Group,
}

/// The isolations asked on the command line.
fn isolations(asked: &[IsolationArg]) -> Vec<tonus_config::Isolation> {
    asked
        .iter()
        .map(|a| match a {
            IsolationArg::Trainer => tonus_config::Isolation::Trainer,
            IsolationArg::Group => tonus_config::Isolation::Group,
        })
        .collect()
}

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
                .and_then(|c| role(&c)),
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
            | Command::Top { .. }
            | Command::Record { .. }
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
            Can::SimMotor {
                bus,
                profile,
                session,
                trainer,
                drive_id,
                lockstep,
                realtime,
                inject,
                duration,
            } => can::sim_motor(
                &cli.namespace,
                can::SimMotorArgs {
                    bus: bus.as_deref(),
                    profile: profile.as_deref(),
                    session: session.as_deref(),
                    trainer: trainer.as_deref(),
                    drive_id,
                    lockstep,
                    realtime,
                    inject: &inject,
                    duration_s: duration,
                },
            ),
        },
        Command::NewPlugin { name, dir } => new_plugin::create(&name, dir.as_deref()),
        Command::NewDevice { name, checkout } => new_device::create(&name, checkout.as_deref()),
        Command::Plot { file, out, joint } => {
            tonus_station::plot::run(&file, out, joint.as_deref())
        }
        Command::Protocol {
            protocol:
                Protocol::Classification {
                    trainer,
                    seed,
                    answers,
                    trial_s,
                    out,
                    json,
                },
        } => tonus_station::classification::classification(
            &cli.namespace,
            &tonus_station::classification::Options {
                trainer: &trainer,
                seed,
                answers: answers.as_deref(),
                trial_s,
                out,
                json,
            },
        ),
        Command::Top {
            once,
            interval,
            only,
            remote,
            zenoh_config,
        } => {
            if remote.is_empty() {
                top::run(once, interval, only.as_deref())
            } else {
                top::run_remote(&remote, zenoh_config.as_deref(), once, interval)
            }
        }
        Command::Record {
            remote,
            zenoh_config,
            trainer,
            out,
            duration,
            overwrite,
        } => tonus_station::record::run(&tonus_station::record::Options {
            connect: remote,
            config: zenoh_config,
            trainers: trainer,
            out,
            duration_s: duration,
            overwrite,
        }),
        Command::Bench { bench } => match bench {
            Bench::Loop {
                duration,
                session,
                record,
                json,
                load,
                realtime,
            } => tonus_benches::loops::run(
                &bench_context(&cli.namespace)?,
                tonus_benches::loops::LoopArgs {
                    session,
                    duration_s: duration,
                    record,
                    json,
                    load,
                    realtime,
                },
            ),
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

/// The demo session (see [`home`] for where profiles are found).
fn default_session() -> anyhow::Result<PathBuf> {
    home::profile("sessions/demo.toml")
}

pub(crate) fn load(path: &Path) -> anyhow::Result<Session> {
    let session = load_session(path, devices::DEVICES).map_err(|e| anyhow::anyhow!("{e}"))?;
    check_behaviours(&session).map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(session)
}

/// The session's `record` by the rule a run applies: a recording never
/// replaces a file it did not write.
fn check_recordings(session: &Session) -> Result<(), ConfigErrors> {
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

/// Checks every trainer's behaviour against its plugin's declaration.
fn check_behaviours(session: &Session) -> Result<(), ConfigErrors> {
    let mut errors = Vec::new();
    for t in &session.trainers {
        let at = |k: &str| -> Vec<Key> {
            vec![
                "trainer".into(),
                t.index.into(),
                "behaviour".into(),
                k.into(),
            ]
        };
        let limits = t.profile.limits();
        let map = match tonus_behaviour_host::joint_map(&t.behaviour, &limits) {
            Ok(m) => m,
            Err(e) => {
                errors.push(session.source.error_at(&at("joints"), e));
                continue;
            }
        };
        let linear = map
            .iter()
            .all(|&d| limits[d].kind == tonus_device::JointKind::Prismatic);
        let entries = match tonus_behaviour_host::spec_entries(&t.behaviour) {
            Ok(e) => e,
            Err((key, e)) => {
                errors.push(session.source.error_at(&at(&key), e));
                continue;
            }
        };
        let plugins = match tonus_behaviour_host::Plugins::of(t, &session.source) {
            Ok(p) => p,
            Err(e) => {
                let key = if t.behaviour.params.contains_key("sha256") {
                    "sha256"
                } else {
                    "name"
                };
                errors.push(session.source.error_at(&at(key), e));
                continue;
            }
        };
        match tonus_behaviour_host::prepare(&t.behaviour.name, entries, linear, &plugins) {
            Err(problems) => {
                for p in problems {
                    let key = p.key.clone().unwrap_or_else(|| "name".into());
                    errors.push(session.source.error_at(&at(&key), p.message));
                }
            }
            // The plugin's own rules, as it applies them at start.
            Ok(prepared) => {
                if let Err(message) = tonus_behaviour_host::try_create(&prepared) {
                    let key = prepared
                        .entries
                        .iter()
                        .map(|(k, _)| k.as_str())
                        .find(|k| message.contains(k))
                        .unwrap_or("name");
                    errors.push(session.source.error_at(&at(key), message));
                }
            }
        }
    }
    if errors.is_empty() {
        Ok(())
    } else {
        Err(ConfigErrors(errors))
    }
}

/// What `tonus run` (and `bench loop`) asks of a run beyond its session.
#[derive(Default)]
pub(crate) struct Asked {
    clock: Option<Clock>,
    duration: Option<f64>,
    trace_dir: Option<PathBuf>,
    record: Option<PathBuf>,
    realtime: Option<tonus_config::RealtimeMode>,
    overwrite: bool,
    serve: Option<std::net::SocketAddr>,
}

fn supervise(namespace: &str, session_path: PathBuf, a: Asked) -> anyhow::Result<Summary> {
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

fn run(namespace: &str, args: RunArgs) -> anyhow::Result<ExitCode> {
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
        print_summary(&summary);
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

/// How a joint's quantities print.
struct Units {
    position: &'static str,
    position_scale: f64,
    effort: &'static str,
    effort_word: &'static str,
}

impl Units {
    fn of(kind: tonus_device::JointKind) -> Self {
        match kind {
            tonus_device::JointKind::Revolute => Units {
                position: "deg",
                position_scale: 180.0 / core::f64::consts::PI,
                effort: "N·m",
                effort_word: "torque",
            },
            tonus_device::JointKind::Prismatic => Units {
                position: "mm",
                position_scale: 1e3,
                effort: "N",
                effort_word: "force",
            },
        }
    }
}

/// Each loop's scheduling and steady state, two lines.
fn print_realtime(t: &tonus_supervisor::TrainerSummary) {
    let roles = [
        (
            "driver",
            t.driver.as_ref().map(|r| (&r.realtime, &r.steady)),
        ),
        (
            "controller",
            t.controller.as_ref().map(|r| (&r.realtime, &r.steady)),
        ),
        (
            "host",
            t.behaviour_host.as_ref().map(|r| (&r.realtime, &r.steady)),
        ),
    ];
    let line: Vec<String> = roles
        .iter()
        .filter_map(|(name, r)| Some(format!("{name} {}", (*r)?.0.as_ref()?.line())))
        .collect();
    if !line.is_empty() {
        println!("  real time: {}", line.join("; "));
    }
    let steady: Vec<String> = roles
        .iter()
        .filter_map(|(name, r)| {
            let s = (*r)?.1.as_ref()?;
            Some(format!(
                "{name} {} allocations/cycle, {} minor and {} major page faults (ports connecting: {} allocations, {} page faults)",
                s.allocations_per_cycle
                    .map_or("uncounted".to_string(), |a| format!("{a:.3}")),
                s.page_faults.minor,
                s.page_faults.major,
                s.port_allocations
                    .map_or("uncounted".to_string(), |a| a.to_string()),
                s.port_page_faults.minor + s.port_page_faults.major
            ))
        })
        .collect();
    if !steady.is_empty() {
        println!("  steady state: {}", steady.join("; "));
    }
}

fn print_summary(s: &Summary) {
    println!(
        "session {} ({}, {:.1} s): {}",
        s.session, s.clock, s.duration_s, s.ended
    );
    println!(
        "real time: {} ({}); RT throttling {}",
        s.realtime.mode,
        match (s.realtime.permitted, &s.realtime.why_not) {
            (Some(true), _) => "the host allows it".to_string(),
            (Some(false), Some(w)) => format!("not allowed: {w}"),
            _ => "not asked".to_string(),
        },
        s.realtime.rt_throttling
    );
    for t in &s.trainers {
        println!("trainer {} (namespace {})", t.id, t.namespace);
        print_realtime(t);
        if let Some(d) = &t.driver {
            println!(
                "  cycles {}  missed deadlines {}  late ticks {}  wall {:.2} s for {:.2} s of device time",
                d.cycles, d.missed_deadlines, d.late_ticks, d.wall_s, d.device_s
            );
            println!(
                "  state-to-command latency: p50 {:.0} us  p99 {:.0} us  p99.9 {:.0} us  max {:.0} us",
                d.latency_us.p50, d.latency_us.p99, d.latency_us.p999, d.latency_us.max
            );
            let faults = [
                ("watchdog trips", d.watchdog_trips),
                ("over-speed trips", d.overspeed_trips),
                ("e-stops", d.estops),
                ("cycles with the output off by a fault", d.fault_cycles),
            ];
            let faults: Vec<String> = faults
                .iter()
                .filter(|(_, n)| *n > 0)
                .map(|(what, n)| format!("{what} {n}"))
                .collect();
            if !faults.is_empty() {
                println!("  faults: {}", faults.join(", "));
            }
            if let Some(f) = &d.device_fault {
                println!(
                    "  DEVICE FAULT in cycle {}: {}; output off, loop stopped",
                    f.cycle, f.what
                );
            }
            for j in &d.joints {
                let u = Units::of(j.kind);
                print!(
                    "  {}: {:.1} to {:.1} {}",
                    j.name,
                    j.position_min * u.position_scale,
                    j.position_max * u.position_scale,
                    u.position
                );
                // A velocity-sourced joint applies no effort.
                if j.effort_peak > 0.0 {
                    print!(", peak effort {:.2} {}", j.effort_peak, u.effort);
                }
                println!();
            }
        }
        if let Some(c) = &t.controller {
            let kinds: Vec<tonus_device::JointKind> = t
                .driver
                .as_ref()
                .map(|d| d.joints.iter().map(|j| j.kind).collect())
                .unwrap_or_default();
            for (i, (rmse, peak)) in c.rmse_nm.iter().zip(&c.peak_desired_nm).enumerate() {
                let u = Units::of(
                    kinds
                        .get(i)
                        .copied()
                        .unwrap_or(tonus_device::JointKind::Revolute),
                );
                println!(
                    "  {} tracking RMSE{} {rmse:.3} {} (peak desired {peak:.2} {})",
                    u.effort_word,
                    if c.rmse_nm.len() > 1 {
                        format!(" joint {i}")
                    } else {
                        String::new()
                    },
                    u.effort,
                    u.effort
                );
            }
            println!("  fallback cycles {}", c.fallback_cycles);
        }
    }
    for t in &s.trainers {
        if let Some(r) = &t.recorder {
            let gaps: u64 = r.gaps.values().sum();
            println!(
                "{}: recorded {} states, {} commands, {} references, {} events to {} ({} kB, {} missing)",
                t.id,
                r.messages.get("/state").unwrap_or(&0),
                r.messages.get("/command").unwrap_or(&0),
                r.messages.get("/reference").unwrap_or(&0),
                r.messages.get("/events").unwrap_or(&0),
                r.path,
                r.bytes / 1000,
                gaps
            );
        }
    }
    let pids: Vec<String> = s
        .processes
        .iter()
        .map(|p| format!("{}/{} {}", p.trainer, p.role, p.pid))
        .collect();
    println!("processes: {}", pids.join(", "));
    for p in &s.problems {
        println!("WENT WRONG: {p}");
    }
}

fn check(files: &[PathBuf]) -> ExitCode {
    let mut ok = true;
    for f in files {
        let checked = tonus_device::check_file(f, devices::DEVICES).and_then(|kind| {
            if kind == FileKind::Session {
                let session = load_session(f, devices::DEVICES)?;
                check_behaviours(&session)?;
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

/// A role's process: `tonus __role ROLE ...` as the supervisor starts it
/// ([`tonus_roles::RoleCommand`]); its reports on stdout, one per trainer.
fn role(args: &tonus_roles::RoleCommand) -> anyhow::Result<ExitCode> {
    signals::install();
    tonus_ipc::check_base(&args.namespace).map_err(|e| anyhow::anyhow!("--namespace: {e}"))?;
    let namespace = args.namespace.as_str();
    // A role loads only the trainers it serves.
    let session = load_session_of(&args.session, devices::DEVICES, |id| {
        args.trainers.iter().any(|t| t == id)
    })
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    let trainers = args
        .trainers
        .iter()
        .map(|id| {
            session
                .trainer(id)
                .with_context(|| format!("no trainer {id:?} in {}", args.session.display()))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let clock = args.clock;
    let mut code = ExitCode::SUCCESS;
    let reports: Vec<String> = match args.role {
        Role::Driver => {
            let reports = tonus_driver::run(
                &session,
                &trainers,
                namespace,
                &tonus_driver::DriverOptions {
                    clock,
                    duration_s: args.duration_s,
                    startup_timeout: tonus_roles::STARTUP_TIMEOUT,
                    lockstep_timeout: tonus_roles::LOCKSTEP_TIMEOUT,
                    recorded: args.recorded.clone(),
                    realtime: args.realtime,
                },
            )?;
            if reports.iter().any(|r| r.device_fault.is_some()) {
                code = ExitCode::from(tonus_driver::EXIT_DEVICE_FAULT);
            }
            reports
                .iter()
                .map(serde_json::to_string)
                .collect::<Result<_, _>>()?
        }
        Role::Controller => tonus_controller::run(
            &session,
            &trainers,
            namespace,
            &tonus_controller::ControllerOptions {
                clock,
                lockstep_reference_wait: tonus_roles::LOCKSTEP_REFERENCE_WAIT,
                trace_dir: args.trace_dir.clone(),
                duration_s: args.duration_s,
                realtime: args.realtime,
            },
        )?
        .iter()
        .map(serde_json::to_string)
        .collect::<Result<_, _>>()?,
        Role::BehaviourHost => {
            let s = &session.file.session;
            let mut behaviour_override = Vec::new();
            for b in &args.behaviours {
                let entries = tonus_plugin_host::entries_from_args(&b.sets)
                    .map_err(|e| anyhow::anyhow!(e))?;
                behaviour_override.push(tonus_behaviour_host::Override {
                    trainer: b.trainer.clone(),
                    behaviour: b.behaviour.clone(),
                    entries,
                });
            }
            tonus_behaviour_host::run(
                &session,
                &trainers,
                namespace,
                &tonus_behaviour_host::HostOptions {
                    clock,
                    crossfade_s: s.crossfade_ms.get() * 1e-3,
                    step_budget: Duration::try_from_secs_f64(s.step_budget_us.get() * 1e-6)
                        .map_err(|_| anyhow::anyhow!("step_budget_us: out of range"))?,
                    reload: s.reload_plugins,
                    shadow_steps: tonus_roles::SHADOW_STEPS,
                    hold_at_cycle: args.hold_at_cycle,
                    behaviour_override,
                    realtime: args.realtime,
                },
            )?
            .iter()
            .map(serde_json::to_string)
            .collect::<Result<_, _>>()?
        }
        Role::Recorder => {
            let [trainer] = trainers[..] else {
                anyhow::bail!("a recorder records one trainer");
            };
            let ns = Namespace::trainer(namespace, &trainer.id)?;
            let out = args.out.clone().context("the recorder needs --out FILE")?;
            let opts = tonus_recorder::Options {
                out,
                overwrite: args.overwrite,
                period_ns: (1e9 / trainer.profile.device().rate_hz.get()).round() as u64,
                joints: trainer.profile.limits().len(),
                metadata: tonus_recorder::provenance::metadata(&session, trainer, clock),
            };
            vec![serde_json::to_string(&tonus_recorder::run(&ns, &opts)?)?]
        }
        Role::Supervisor => anyhow::bail!("the supervisor is not a role to play"),
    };
    for r in reports {
        println!("{r}");
    }
    Ok(code)
}

fn run_swap(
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

fn list_plugins(extra: &[PathBuf]) -> ExitCode {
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

#[cfg(test)]
mod tests {
    use super::*;
    use tonus_roles::helpers::{SimDriveCommand, StationCommand};

    fn parse(args: Vec<std::ffi::OsString>) -> Cli {
        let argv = std::iter::once(std::ffi::OsString::from("tonus")).chain(args);
        Cli::try_parse_from(argv).unwrap_or_else(|e| panic!("{e}"))
    }

    /// The supervisor starts these without naming a subcommand: what
    /// `tonus-roles` writes must be what this binary reads.
    #[test]
    fn the_helpers_a_session_starts_parse_as_the_supervisor_means_them() {
        let drive = SimDriveCommand {
            namespace: "ns-7".into(),
            session: "s.toml".into(),
            trainer: "elbow-1".into(),
            lockstep: true,
            realtime: tonus_config::RealtimeMode::Off,
        };
        let cli = parse(drive.to_args());
        assert_eq!(cli.namespace, "ns-7");
        match cli.command {
            Command::Can {
                can:
                    Can::SimMotor {
                        session,
                        trainer,
                        lockstep,
                        realtime,
                        bus: None,
                        profile: None,
                        drive_id: None,
                        ..
                    },
            } => {
                assert_eq!(session, Some(PathBuf::from("s.toml")));
                assert_eq!(trainer.as_deref(), Some("elbow-1"));
                assert!(lockstep);
                assert_eq!(realtime, tonus_config::RealtimeMode::Off);
            }
            _ => panic!("not can sim-motor: {:?}", drive.to_args()),
        }
        let station = StationCommand {
            namespace: "ns-8".into(),
            listen: "127.0.0.1:0".into(),
            token_file: Some("t.txt".into()),
            zenoh_listen: vec!["tcp/127.0.0.1:0".into()],
            zenoh_connect: vec!["tcp/10.0.0.2:7447".into(), "tcp/10.0.0.3:7447".into()],
            zenoh_config: Some("lab.json5".into()),
            host: Some("bench-3".into()),
            zenoh_rate_hz: Some(50.0),
        };
        let cli = parse(station.to_args());
        assert_eq!(cli.namespace, "ns-8");
        match cli.command {
            Command::Serve(o) => {
                assert_eq!(o.listen, "127.0.0.1:0");
                assert_eq!(o.token_file, Some(PathBuf::from("t.txt")));
                assert_eq!(o.zenoh.listen, ["tcp/127.0.0.1:0"]);
                assert_eq!(o.zenoh.connect, ["tcp/10.0.0.2:7447", "tcp/10.0.0.3:7447"]);
                assert_eq!(o.zenoh.config, Some(PathBuf::from("lab.json5")));
                assert_eq!(o.zenoh.host.as_deref(), Some("bench-3"));
                assert_eq!(o.zenoh.rate_hz, 50.0);
            }
            _ => panic!("not serve: {:?}", station.to_args()),
        }
        // What a station without Zenoh options gets: the binary's defaults.
        let bare = StationCommand {
            namespace: "ns-9".into(),
            listen: "127.0.0.1:8080".into(),
            ..StationCommand::default()
        };
        match parse(bare.to_args()).command {
            Command::Serve(o) if o.token_file.is_none() => assert_eq!(o.zenoh.rate_hz, 100.0),
            _ => panic!("not serve: {:?}", bare.to_args()),
        }
    }
}
