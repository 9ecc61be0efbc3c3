//! The kit a robot's paper bench is written with, and the [`Bench`] its
//! crate hands the `tonus` binary.
//!
//! A robot is one folder under `devices/`: its device (plant, controller,
//! profile schema), its paper's analysis and, behind its `bench` feature,
//! its paper bench. The crate exports its device kind (`KIND`) and
//! `bench::BENCH`; the binary lists both in `src/devices.rs`, where
//! `tonus check` and `tonus bench NAME` find them. Without the feature a
//! robot's crate depends on neither this kit nor the supervisor.
//!
//! A bench runs real sessions through the supervisor (in lockstep, so its
//! figures do not depend on the machine), reads what they wrote, and prints
//! its table; [`Context`] gives it the profiles and the session loader of
//! the binary that runs it, [`plot`] its PNGs, [`progress`] its progress
//! line, [`Scratch`] a directory that is removed however it ends.
//!
//! ```
//! use tonus_bench_kit::{Bench, Context, PaperBench};
//!
//! /// `tonus bench my-robot`'s options.
//! #[derive(clap::Args)]
//! struct Options {
//!     /// Print one JSON object on stdout.
//!     #[arg(long)]
//!     json: bool,
//! }
//!
//! fn run(_ctx: &Context, options: &Options) -> anyhow::Result<std::process::ExitCode> {
//!     println!("{}", if options.json { "{}" } else { "nothing measured" });
//!     Ok(std::process::ExitCode::SUCCESS)
//! }
//!
//! const BENCH: PaperBench<Options> = PaperBench {
//!     name: "my-robot",
//!     about: "My robot's paper: its step response",
//!     run,
//! };
//! let command = BENCH.command();
//! assert_eq!(command.get_name(), "my-robot");
//! assert_eq!(command.get_about().unwrap().to_string(), "My robot's paper: its step response");
//! assert!(command.try_get_matches_from(["my-robot", "--json"]).is_ok());
//! ```

#![warn(missing_docs)]

/// The figures and the progress line (`tonus-output`), as every bench uses them.
pub use tonus_output::{plot, progress};
mod scratch;
pub mod under;

pub use scratch::Scratch;
pub use under::{Load, Under};

use anyhow::Context as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use tonus_config::Clock;
use tonus_device::Session;
use tonus_supervisor::RunOptions;

/// A real-time session named `name` of `trainers` elbow trainers (`t1`,
/// `t2`, …) on the profile at `profile`, each with lead-pipe rigidity
/// (UPDRS 2) and an examiner stretching the arm: what the station and
/// scale benches run.
pub fn room(name: &str, profile: &Path, trainers: usize) -> tonus_config::SessionFile {
    use tonus_config::{TrainerEntry, table};
    let trainers = (1..=trainers)
        .map(|t| {
            TrainerEntry::new(
                &format!("t{t}"),
                &profile.display().to_string(),
                "lead-pipe",
            )
            .set("updrs", "2")
            .operator(table([
                ("kind", "examiner".into()),
                ("repetitions", 100.into()),
            ]))
        })
        .collect();
    tonus_config::SessionFile::of(name, Clock::Realtime, trainers)
}

/// A bench as the command line sees it: `tonus bench NAME [options]`.
pub trait Bench: Sync {
    /// The subcommand's name.
    fn name(&self) -> &'static str;
    /// The subcommand, with its help and options.
    fn command(&self) -> clap::Command;
    /// Runs it with the matches of its subcommand.
    fn run(&self, ctx: &Context, matches: &clap::ArgMatches) -> anyhow::Result<ExitCode>;
}

/// One paper bench: its name, its one-line help, and the function that runs
/// it with its options `A` (a `clap::Args` type).
pub struct PaperBench<A> {
    /// The subcommand's name.
    pub name: &'static str,
    /// Its one-line help.
    pub about: &'static str,
    /// Runs it.
    pub run: fn(&Context, &A) -> anyhow::Result<ExitCode>,
}

impl<A: clap::Args + clap::FromArgMatches> Bench for PaperBench<A> {
    fn name(&self) -> &'static str {
        self.name
    }

    fn command(&self) -> clap::Command {
        // After the options: a derived `Args`'s doc comment would replace it.
        A::augment_args(clap::Command::new(self.name)).about(self.about)
    }

    fn run(&self, ctx: &Context, matches: &clap::ArgMatches) -> anyhow::Result<ExitCode> {
        let options = A::from_arg_matches(matches).map_err(|e| anyhow::anyhow!("{e}"))?;
        (self.run)(ctx, &options)
    }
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

    /// A session a bench built: `file` written to `path` and loaded, with the
    /// options to run it in lockstep under `namespace_base` (no trace, no
    /// recording, the session's own duration; a caller changes what it needs).
    pub fn generated_session(
        &self,
        path: &Path,
        file: &tonus_config::SessionFile,
        namespace_base: String,
    ) -> anyhow::Result<(Session, RunOptions)> {
        let text = file.to_toml().map_err(anyhow::Error::msg)?;
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
        let session = self.load(path)?;
        let opts = RunOptions {
            namespace_base,
            ..self.run_options(path)?
        };
        Ok((session, opts))
    }

    /// The options to run the session file `path` under the context's
    /// namespace, in lockstep (no trace, no recording, the session's own
    /// duration, its own real-time mode; a caller changes what it needs).
    pub fn run_options(&self, path: &Path) -> anyhow::Result<RunOptions> {
        Ok(RunOptions {
            session_path: path.to_path_buf(),
            namespace_base: self.namespace.clone(),
            clock: Some(Clock::Lockstep),
            duration_s: None,
            exe: std::env::current_exe()?,
            trace_dir: None,
            record: None,
            hold_at_cycle: 0,
            realtime: None,
            overwrite: false,
        })
    }
}
