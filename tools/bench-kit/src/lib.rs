//! What a robot's crate hands the `tonus` binary, and the kit its paper
//! bench is written with.
//!
//! A robot is one folder under `devices/`: its device (plant, controller,
//! profile schema), its paper's analysis and its paper bench. The crate
//! exports one [`Robot`]; the binary's registration list (`src/devices.rs`)
//! names it, and `tonus bench NAME` and `tonus check` find it there.
//!
//! A bench runs real sessions through the supervisor (in lockstep, so its
//! figures do not depend on the machine), reads what they wrote, and prints
//! its table; [`Context`] gives it the profiles and the session loader of
//! the binary that runs it, [`plot`] its PNGs, [`progress`] its progress
//! line, [`Scratch`] a directory that is removed however it ends.
//!
//! ```
//! use tonus_bench_kit::{PaperBench, Robot, parse};
//!
//! /// `tonus bench my-robot`'s options.
//! #[derive(clap::Args)]
//! struct Options {
//!     /// Print one JSON object on stdout.
//!     #[arg(long)]
//!     json: bool,
//! }
//!
//! const BENCH: PaperBench = PaperBench {
//!     name: "my-robot",
//!     about: "My robot's paper: its step response",
//!     args: <Options as clap::Args>::augment_args,
//!     run: |_ctx, matches| {
//!         let options: Options = parse(matches)?;
//!         println!("{}", if options.json { "{}" } else { "nothing measured" });
//!         Ok(std::process::ExitCode::SUCCESS)
//!     },
//! };
//! let command = BENCH.command();
//! assert_eq!(command.get_name(), "my-robot");
//! let matches = command.try_get_matches_from(["my-robot", "--json"]).unwrap();
//! let options: Options = parse(&matches).unwrap();
//! assert!(options.json);
//! # let _ = Robot { kind: tonus_device::DeviceKind { name: "x", load: |_| unreachable!() }, benches: &[BENCH] };
//! ```

#![warn(missing_docs)]

pub mod plot;
pub mod progress;
mod scratch;

pub use scratch::Scratch;

use anyhow::Context as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use tonus_config::Clock;
use tonus_device::{DeviceKind, Session};
use tonus_supervisor::RunOptions;

/// A robot as its crate exports it: its device kind (what `device.kind` in
/// a profile names) and its paper benches.
pub struct Robot {
    /// The device kind.
    pub kind: DeviceKind,
    /// `tonus bench NAME` for each.
    pub benches: &'static [PaperBench],
}

/// One paper bench: `tonus bench NAME [options]`.
pub struct PaperBench {
    /// The subcommand's name.
    pub name: &'static str,
    /// Its one-line help.
    pub about: &'static str,
    /// Adds its options to the subcommand (`<Options as clap::Args>::augment_args`).
    pub args: fn(clap::Command) -> clap::Command,
    /// Runs it with its parsed options (read them back with [`parse`]).
    pub run: fn(&Context, &clap::ArgMatches) -> anyhow::Result<ExitCode>,
}

impl PaperBench {
    /// The subcommand, with its help and options.
    pub fn command(&self) -> clap::Command {
        // After the options: a derived `Args`'s doc comment would replace it.
        (self.args)(clap::Command::new(self.name)).about(self.about)
    }
}

/// A bench's options from the matches of its subcommand.
pub fn parse<A: clap::FromArgMatches>(matches: &clap::ArgMatches) -> anyhow::Result<A> {
    A::from_arg_matches(matches).map_err(|e| anyhow::anyhow!("{e}"))
}

/// What the binary that runs a bench gives it.
pub struct Context {
    /// Prefix of every iceoryx2 namespace the bench's sessions use.
    pub namespace: String,
    profiles: PathBuf,
    load: fn(&Path) -> anyhow::Result<Session>,
}

impl Context {
    /// `namespace` for the bench's sessions, `profiles` the folder of
    /// profiles and sessions, `load` the binary's session loader (every
    /// device kind it knows, every behaviour checked against its plugin).
    pub fn new(
        namespace: String,
        profiles: PathBuf,
        load: fn(&Path) -> anyhow::Result<Session>,
    ) -> Self {
        Self {
            namespace,
            profiles,
            load,
        }
    }

    /// A shipped profile or session by its name in the profiles folder, absolute.
    pub fn profile(&self, name: &str) -> anyhow::Result<PathBuf> {
        let path = self.profiles.join(name);
        std::fs::canonicalize(&path).with_context(|| format!("the profile {}", path.display()))
    }

    /// Loads and checks a session file.
    pub fn load(&self, path: &Path) -> anyhow::Result<Session> {
        (self.load)(path)
    }

    /// A session a bench wrote: `text` saved to `path` and loaded, with the
    /// options to run it in lockstep under `namespace_base` (no trace, no
    /// recording, the session's own duration; a caller changes what it needs).
    pub fn generated_session(
        &self,
        path: &Path,
        text: &str,
        namespace_base: String,
    ) -> anyhow::Result<(Session, RunOptions)> {
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
        let session = self.load(path)?;
        let opts = RunOptions {
            session_path: path.to_path_buf(),
            namespace_base,
            clock: Some(Clock::Lockstep),
            duration_s: None,
            exe: std::env::current_exe()?,
            trace_dir: None,
            record: None,
        };
        Ok((session, opts))
    }
}
