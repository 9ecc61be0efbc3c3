//! `tonus bench __name__`: a torque step through the real processes, in
//! lockstep, against the clamped loop's analytic second-order response
//! (replace it with your paper's figures).

use crate::analysis::{analytic, measured};
use crate::profile::__Type__Profile;
use std::process::ExitCode;
use tonus_bench_kit::plot::read_csv;
use tonus_bench_kit::{Context, PaperBench, Scratch};
use tonus_config::{Clock, SessionFile, TrainerEntry, table};
use tonus_supervisor::RunOptions;

/// `tonus bench __name__`.
pub const BENCH: PaperBench<Options> = PaperBench {
    name: "__name__",
    about: "__name__: a torque step against the clamped loop's analytic response",
    run,
};

/// `tonus bench __name__`'s options.
#[derive(clap::Args)]
pub struct Options {
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// The step, N·m.
    #[arg(long, default_value_t = 2.0)]
    pub step_nm: f64,
}

/// When the step comes (the driver's enable ramp is over by then), s.
const STEP_AT_S: f64 = 1.0;
/// How long the run lasts, s.
const DURATION_S: f64 = 2.0;

/// Runs the bench.
pub fn run(ctx: &Context, options: &Options) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(
        options.step_nm.is_finite() && options.step_nm != 0.0,
        "--step-nm must be a number other than 0"
    );
    let path = ctx.profile("__name__.toml")?;
    let profile = tonus_config::Source::read(&path)
        .and_then(|src| __Type__Profile::load(&src))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let scratch = Scratch::new("__name__-bench", format!("{}-__crate__", ctx.namespace))?;
    let file = SessionFile::of(
        "__name__-bench",
        Clock::Lockstep,
        vec![
            TrainerEntry::new("__name__", &path.display().to_string(), "torque-signal")
                .set("joints", vec![profile.joint.name.as_str()])
                .set("base_nm", 0.0)
                .set("step_nm", options.step_nm)
                .set("step_at_s", STEP_AT_S)
                .operator(table([
                    ("kind", "clamp".into()),
                    ("duration_s", DURATION_S.into()),
                ])),
        ],
    );
    let (session, opts) = ctx.generated_session(
        &scratch.path().join("session.toml"),
        &file,
        format!("{}-__crate__", ctx.namespace),
    )?;
    let trace_dir = scratch.path().to_path_buf();
    let opts = RunOptions {
        trace_dir: Some(trace_dir.clone()),
        ..opts
    };
    tonus_supervisor::run(&session, &opts)?;
    let trace = read_csv(&trace_dir.join("__name__.csv"))?;
    let (time, torque) = match (trace.get("time_s"), trace.get("estimated_torque_nm")) {
        (Some(t), Some(x)) => (t, x),
        _ => anyhow::bail!("the trace has no time_s or estimated_torque_nm column"),
    };
    let dt_s = profile.device.period_s();
    let at = time
        .iter()
        .position(|&t| t >= STEP_AT_S)
        .ok_or_else(|| anyhow::anyhow!("the run ended before the step"))?;
    let got = measured(torque, dt_s, at, options.step_nm).map_err(anyhow::Error::msg)?;
    let want = analytic(&profile);
    // A period of delay through the processes (state, then command) and the
    // hold, and peaks read on the 1 ms grid: within 2 points of overshoot
    // and 10 % of the peak time of the continuous loop's.
    let holds = (got.overshoot_pct - want.overshoot_pct).abs() < 2.0
        && (got.peak_time_s - want.peak_time_s).abs() < 0.1 * want.peak_time_s
        && got.final_error_pct.abs() < 1.0;
    if options.json {
        println!(
            "{}",
            serde_json::json!({
                "bench": "__name__",
                "step_nm": options.step_nm,
                "natural_hz": profile.natural_rad_s() / std::f64::consts::TAU,
                "damping_ratio": profile.damping_ratio(),
                "measured": { "overshoot_pct": got.overshoot_pct, "peak_time_s": got.peak_time_s, "final_error_pct": got.final_error_pct },
                "analytic": { "overshoot_pct": want.overshoot_pct, "peak_time_s": want.peak_time_s },
                "all_outcomes_hold": holds,
            })
        );
    } else {
        println!(
            "bench __name__: a {} N·m torque step, clamped output (ω_n {:.1} Hz, ζ {:.3})",
            options.step_nm,
            profile.natural_rad_s() / std::f64::consts::TAU,
            profile.damping_ratio()
        );
        println!("                  measured   analytic");
        println!(
            "overshoot %     {:>10.2} {:>10.2}",
            got.overshoot_pct, want.overshoot_pct
        );
        println!(
            "peak time ms    {:>10.2} {:>10.2}",
            got.peak_time_s * 1e3,
            want.peak_time_s * 1e3
        );
        println!(
            "final error %   {:>10.3} {:>10.3}",
            got.final_error_pct, 0.0
        );
        println!("outcomes hold: {holds}");
    }
    Ok(ExitCode::SUCCESS)
}
