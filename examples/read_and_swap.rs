//! A client of a running session: it reads a trainer's newest state and
//! swaps its behaviour, as `tonus swap` does, through `tonus-client`.
//!
//! ```text
//! cargo run --example read_and_swap -- NAMESPACE TRAINER BEHAVIOUR [KEY=VALUE...]
//! ```
//!
//! NAMESPACE is the session's `--namespace` (`tonus` unless it was given),
//! BEHAVIOUR a name on the plugin path or a library's path. It prints the
//! state it read and the swap's outcome, and exits 1 unless the behaviour
//! took over.

use std::process::ExitCode;
use std::time::{Duration, Instant};
use tonus_messages::SwapStatus;
use tonus_plugin::Value;

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("read_and_swap: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> anyhow::Result<ExitCode> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [namespace, trainer, behaviour, sets @ ..] = &args[..] else {
        anyhow::bail!("usage: read_and_swap NAMESPACE TRAINER BEHAVIOUR [KEY=VALUE...]");
    };
    let entries = sets
        .iter()
        .map(|s| {
            let (k, v) = s
                .split_once('=')
                .ok_or_else(|| anyhow::anyhow!("{s:?} is not KEY=VALUE"))?;
            let value = match v.parse::<f64>() {
                Ok(n) => Value::Number(n),
                Err(_) => Value::Text(v.to_string()),
            };
            Ok((k.to_string(), value))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;

    let mut session = tonus_client::Session::connect(namespace)?;
    // The newest state: the driver publishes one every cycle.
    let started = Instant::now();
    let state = loop {
        if let Some(s) = session.state(trainer)? {
            break s;
        }
        if started.elapsed() > Duration::from_secs(5) {
            anyhow::bail!("no state from trainer {trainer} within 5 s");
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    println!(
        "{trainer}: cycle {}, joint 0 at {:.4} rad, {:.4} rad/s",
        state.seq, state.position[0], state.velocity[0]
    );

    let request = tonus_client::swap::request(behaviour, &entries, false)?;
    let outcome = session.swap(trainer, request, Duration::from_secs(10))?;
    let period_s = state.time_ns as f64 * 1e-9 / state.seq.max(1) as f64;
    println!("{}", outcome.describe(period_s));
    Ok(if outcome.status() == Some(SwapStatus::TookOver) {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
