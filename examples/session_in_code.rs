//! A session built in code: one simulated elbow trainer in lockstep with
//! lead-pipe rigidity and an examiner who stretches the arm twice, written
//! as the TOML a person would write, then run by `tonus run`.
//!
//! ```text
//! cargo run --example session_in_code -- [SESSION.toml]
//! ```
//!
//! It writes the session to SESSION.toml (default: in the temporary
//! directory), runs it with the `tonus` built beside it (or `$TONUS_BIN`),
//! and prints the file and the run's figures.

use std::path::PathBuf;
use std::process::{Command, ExitCode};
use tonus_config::{Clock, Positive, SessionFile, SessionSection, TrainerEntry};

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("session_in_code: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> anyhow::Result<()> {
    let out = std::env::args()
        .nth(1)
        .map(PathBuf::from)
        .unwrap_or_else(|| std::env::temp_dir().join("tonus-session-in-code.toml"));
    let profile = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("profiles/elbow-trainer.toml");

    let mut examiner = toml::Table::new();
    examiner.insert("kind".into(), "examiner".into());
    examiner.insert("start_deg".into(), 45.0.into());
    examiner.insert("end_deg".into(), 150.0.into());
    examiner.insert("stretch_time_s".into(), 1.0.into());
    examiner.insert("repetitions".into(), 2.into());
    let mut session = SessionSection::named("built-in-code");
    session.clock = Clock::Lockstep;
    session.duration_s = Some(Positive::new(4.0).map_err(anyhow::Error::msg)?);
    let file = SessionFile {
        session,
        trainer: vec![
            TrainerEntry::new("elbow-1", &profile.display().to_string(), "lead-pipe")
                .set("updrs", "2")
                .operator(examiner),
        ],
    };
    let text = file.to_toml().map_err(anyhow::Error::msg)?;
    std::fs::write(&out, &text)?;
    println!("{}:\n{text}", out.display());

    let tonus = match std::env::var_os("TONUS_BIN") {
        Some(t) => PathBuf::from(t),
        None => std::env::current_exe()?
            .parent()
            .and_then(|examples| examples.parent())
            .map(|dir| dir.join("tonus"))
            .ok_or_else(|| anyhow::anyhow!("no tonus beside this example; set TONUS_BIN"))?,
    };
    let run = Command::new(&tonus)
        .arg("run")
        .arg(&out)
        .arg("--json")
        .output()
        .map_err(|e| anyhow::anyhow!("running {}: {e}", tonus.display()))?;
    if !run.status.success() {
        anyhow::bail!(
            "tonus run {} failed: {}",
            out.display(),
            String::from_utf8_lossy(&run.stderr)
        );
    }
    let summary: serde_json::Value = serde_json::from_slice(&run.stdout)?;
    let t = &summary["trainers"][0];
    println!(
        "ran {} cycles with {}; torque RMSE {:.4} N·m",
        summary["cycles"],
        t["behaviour_host"]["behaviour"].as_str().unwrap_or("?"),
        summary["rmse_nm"].as_f64().unwrap_or(f64::NAN)
    );
    Ok(())
}
