//! The command line: every command, its arguments and their parsers, as
//! `--help` prints them (the doc comments are the help, written for people).

use clap::{Args, Parser, Subcommand, ValueEnum};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "tonus",
    version,
    about = "A runtime for series-elastic haptic devices"
)]
pub(crate) struct Cli {
    /// Prefix of every iceoryx2 namespace this invocation uses.
    #[arg(long, global = true, env = "TONUS_NAMESPACE", default_value = "tonus")]
    pub(crate) namespace: String,
    /// The folder of profiles and sessions (default: the working
    /// directory's checkout, else the one around the executable, else the
    /// ones built into this binary).
    #[arg(long, global = true, env = "TONUS_PROFILES", value_name = "DIR")]
    pub(crate) profiles: Option<PathBuf>,
    #[command(subcommand)]
    pub(crate) command: Command,
}

#[derive(Subcommand)]
pub(crate) enum Command {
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
    Record(tonus_station::record::Options),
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
    /// Replay a recording's states through a behaviour (the recorded one,
    /// or --behaviour) and write its reference beside the recorded one.
    Replay(tonus_replay::replay::Options),
    /// A plugin, offline: `tonus plugin check NAME|PATH`.
    Plugin {
        #[command(subcommand)]
        plugin: Plugin,
    },
    /// CAN buses: watch one, list its drives, send a frame, or play the
    /// elbow trainer's drive on a virtual bus.
    Can {
        #[command(subcommand)]
        can: Can,
    },
}

#[derive(Subcommand)]
pub(crate) enum Plugin {
    /// Run a behaviour over slow, fast and the examiner's passive stretches:
    /// its largest step, its energy per stretch, whether it is passive.
    Check(tonus_replay::check::Options),
}

#[derive(Subcommand)]
pub(crate) enum Can {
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
    /// Play a trainer's drive on a virtual bus as the real one answers: the
    /// elbow trainer's C620 (set-points, feedback) or the elbow pendulum's
    /// EPOS2 (CANopen: NMT, SDO, SYNC, PDOs); `sim-motor` is the C620's.
    #[command(alias = "sim-motor")]
    SimDrive(crate::can::SimDriveArgs),
}

#[derive(Args)]
pub(crate) struct RunArgs {
    /// The session file.
    pub(crate) session: Option<PathBuf>,
    /// Run for this many seconds instead of the session's duration.
    #[arg(long, value_parser = seconds)]
    pub(crate) duration: Option<f64>,
    /// Step in lockstep (deterministic, faster than real time).
    #[arg(long)]
    pub(crate) lockstep: bool,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub(crate) json: bool,
    /// Write each controller's per-cycle trace to DIR/<trainer>.csv.
    #[arg(long, value_name = "DIR")]
    pub(crate) trace: Option<PathBuf>,
    /// Record every trainer's topics and events to this MCAP file
    /// (`{trainer}` in the name becomes the trainer's id; with several
    /// trainers the id is added before the extension otherwise).
    #[arg(long, value_name = "FILE")]
    pub(crate) record: Option<PathBuf>,
    /// Real-time scheduling of the loops, over the session's `realtime`:
    /// `auto` (where the host allows it), `on` (or refuse to start), `off`.
    #[arg(long, value_name = "MODE", value_parser = parse_realtime)]
    pub(crate) realtime: Option<tonus_config::RealtimeMode>,
    /// Replace an existing recording (never a session, a profile or a file
    /// that is not an MCAP recording).
    #[arg(long)]
    pub(crate) overwrite: bool,
    /// Serve the station on this address instead of the session's `serve`
    /// (port 0: a free one, printed at the start).
    #[arg(long, value_name = "ADDR:PORT")]
    pub(crate) serve: Option<std::net::SocketAddr>,
}

/// `--load N` and `--realtime MODES` of a bench.
#[derive(Args)]
pub(crate) struct UnderArgs {
    /// Run this many CPU hogs at normal priority beside the loops.
    #[arg(long, default_value_t = 0)]
    pub(crate) load: usize,
    /// Real time of each run, in turn (a list: off,on); default auto, as a
    /// session runs.
    #[arg(long, value_name = "MODES")]
    pub(crate) realtime: Option<String>,
}

impl UnderArgs {
    pub(crate) fn resolve(&self) -> anyhow::Result<tonus_bench_kit::Under> {
        Ok(tonus_bench_kit::Under {
            load: self.load,
            realtime: tonus_bench_kit::under::modes(self.realtime.as_deref(), || {
                vec![tonus_config::RealtimeMode::Auto]
            })?,
        })
    }
}

pub(crate) use tonus_config::args::{MAX_SECONDS, MIN_SECONDS, seconds};

/// A number of minutes on the command line (as [`seconds`]).
pub(crate) fn minutes(s: &str) -> Result<f64, String> {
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

pub(crate) fn parse_realtime(s: &str) -> Result<tonus_config::RealtimeMode, String> {
    tonus_config::RealtimeMode::from_name(s).ok_or_else(|| format!("{s:?}: auto, on or off"))
}

#[derive(Subcommand)]
pub(crate) enum Protocol {
    /// The Classification Test (Fig. 8): the 15 conditions in a seeded random
    /// order, one trial each; the trainee names behaviour and severity; a
    /// confusion matrix and the accuracy per behaviour at the end.
    Classification(tonus_station::classification::Options),
}

#[derive(Subcommand)]
pub(crate) enum Bench {
    /// One trainer in real time: cycles, missed deadlines, state-to-command latency.
    Loop(tonus_benches::loops::LoopArgs),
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
pub(crate) enum IsolationArg {
    Trainer,
    Group,
}

/// The isolations asked on the command line.
pub(crate) fn isolations(asked: &[IsolationArg]) -> Vec<tonus_config::Isolation> {
    asked
        .iter()
        .map(|a| match a {
            IsolationArg::Trainer => tonus_config::Isolation::Trainer,
            IsolationArg::Group => tonus_config::Isolation::Group,
        })
        .collect()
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
            kind: "c620".into(),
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
                can: Can::SimDrive(a),
            } if a.bus.is_none()
                && a.profile.is_none()
                && a.drive_id.is_none()
                && a.kind.as_deref() == Some("c620") =>
            {
                assert_eq!(a.session, Some(PathBuf::from("s.toml")));
                assert_eq!(a.trainer.as_deref(), Some("elbow-1"));
                assert!(a.lockstep);
                assert_eq!(a.realtime, tonus_config::RealtimeMode::Off);
            }
            _ => panic!("not can sim-drive: {:?}", drive.to_args()),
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
