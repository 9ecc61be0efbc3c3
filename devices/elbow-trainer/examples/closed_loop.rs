//! Offline closed loop: plant, sensors, controller and behaviour in one
//! process, no runtime and no driver (so no enable ramp and no bumper).
//! Prints Table VI (mean RMSE per setting, and the final error as % of the
//! peak desired torque) in under a second; `--trace CONDITION SETTING TRIAL`
//! (indices) writes one trial's signals as CSV on stdout; `PROFILE=FILE` runs
//! another elbow-trainer profile. The plugins are loaded from target/release:
//! build the workspace in release first. This is for trying a change;
//! `tonus bench ablation` is the measurement.

use std::path::{Path, PathBuf};
use tonus_config::Source;
use tonus_elbow_trainer::conditions::{CONDITIONS, Family};
use tonus_elbow_trainer::controller::{ElbowController, Measured, Settings};
use tonus_elbow_trainer::examiner::{Examiner, Operator};
use tonus_elbow_trainer::plant::Plant;
use tonus_elbow_trainer::profile::ElbowProfile;
use tonus_plugin::{Input, Output, Value};

type Error = Box<dyn std::error::Error>;

/// Table VI's settings: feedforward, disturbance observer, high gain.
const SETTINGS: [(bool, bool, bool); 4] = [
    (false, false, false),
    (true, false, false),
    (true, true, false),
    (true, true, true),
];

/// The bench's examiners: stretch time, arm stiffness, arm damping.
const TRIALS: [(f64, f64, f64); 3] = [(0.9, 35.0, 1.8), (1.0, 40.0, 2.0), (1.1, 45.0, 2.2)];

/// The condition's plugin, from the build's own libraries (none for healthy).
fn behaviour(ci: usize) -> Result<Option<tonus_plugin_host::Instance>, Error> {
    let c = &CONDITIONS[ci];
    if c.behaviour == "transparency" {
        return Ok(None);
    }
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/release");
    let found = tonus_plugin_host::SearchPath::with(&[dir], Path::new(".")).find(c.behaviour)?;
    let lib = tonus_plugin_host::Library::open(&found, None)?;
    let entries: Vec<(String, Value)> = c
        .choices
        .iter()
        .map(|(k, v)| (k.to_string(), Value::Text((*v).into())))
        .collect();
    let values = lib
        .info()
        .resolve(&entries)
        .map_err(|e| tonus_plugin_host::explain(&e))?;
    Ok(Some(lib.instantiate(&values)?))
}

/// One trial: (RMSE over the samples the bench counts, peak desired torque there).
fn trial(
    p: &ElbowProfile,
    ci: usize,
    si: usize,
    ti: usize,
    trace: bool,
) -> Result<(f64, f64), Error> {
    let (feedforward, disturbance_observer, high_gain) = SETTINGS[si];
    let (stretch_s, stiffness, damping) = TRIALS[ti];
    let examiner = Examiner {
        start: 45f64.to_radians(),
        end: 150f64.to_radians(),
        stretch_s,
        return_s: stretch_s,
        hold_s: 0.5,
        rest_s: 0.5,
        repetitions: 1,
        stiffness,
        damping,
        hand_inertia: 0.02,
    };
    let dt = p.device.period_s();
    let steps = (examiner.duration_s() / dt).round() as usize;
    let params = p.plant_params();
    let mut plant = Plant::new(params, Operator::Examiner(examiner));
    let mut sensors = p.sensors();
    let settings = Settings {
        feedforward,
        disturbance_observer,
        high_gain,
    };
    let mut controller = ElbowController::new(p, settings, dt);
    let mut plugin = behaviour(ci)?;
    let family = CONDITIONS[ci].family;
    let limits = p.joint_limits();
    let (mut sq, mut n, mut peak) = (0.0, 0usize, 0.0f64);
    if trace {
        println!("t,angle_deg,vel_deg_s,desired,estimated,behaviour,effort,motor_vel");
    }
    for k in 0..steps {
        let t = k as f64 * dt;
        let r = sensors.read(plant.mechanics());
        let mut input = Input {
            joints: 1,
            dt_s: dt,
            time_s: t,
            ..Input::default()
        };
        input.joint[0].position = r.forearm_angle;
        input.joint[0].velocity = r.forearm_velocity;
        input.joint[0].acceleration = r.forearm_acceleration;
        input.joint[0].user_torque = r.user_torque;
        let mut out = Output::default();
        if let Some(b) = plugin.as_mut() {
            b.step(&input, &mut out);
        }
        let behaviour = out.torque[0];
        let (command, desired, estimated) = controller.step(&Measured::from_reading(&r), behaviour);
        plant.step(command, dt);
        let (a, v) = (r.forearm_angle, r.forearm_velocity);
        let direction = match family {
            Family::BicepsSpasticity => v > 0.0,
            Family::TricepsSpasticity => v < 0.0,
            _ => true,
        };
        if direction && limits.in_motion(a, v) {
            sq += (desired - estimated).powi(2);
            n += 1;
            peak = peak.max(desired.abs());
        }
        if trace {
            println!(
                "{t:.3},{:.2},{:.1},{desired:.4},{estimated:.4},{behaviour:.4},{command:.3},{:.3}",
                a.to_degrees(),
                v.to_degrees(),
                r.motor_velocity,
            );
        }
    }
    Ok(((sq / n.max(1) as f64).sqrt(), peak))
}

fn main() -> Result<(), Error> {
    let path = std::env::var("PROFILE")
        .map(PathBuf::from)
        .unwrap_or_else(|_| {
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../profiles/elbow-trainer.toml")
        });
    let p = ElbowProfile::load(&Source::read(path)?)?;
    let args: Vec<String> = std::env::args().skip(1).collect();
    if let [flag, c, s, t] = args.as_slice()
        && flag == "--trace"
    {
        let (ci, si, ti): (usize, usize, usize) = (c.parse()?, s.parse()?, t.parse()?);
        if ci >= CONDITIONS.len() || si >= SETTINGS.len() || ti >= TRIALS.len() {
            return Err(format!(
                "indices out of range: {} conditions, {} settings, {} trials",
                CONDITIONS.len(),
                SETTINGS.len(),
                TRIALS.len()
            )
            .into());
        }
        trial(&p, ci, si, ti, true)?;
        return Ok(());
    }
    if !args.is_empty() {
        return Err("usage: closed_loop [--trace CONDITION SETTING TRIAL]".into());
    }
    println!(
        "{:<18} {:>7} {:>7} {:>7} {:>7}  final % of peak desired",
        "condition", "FB", "+FF", "+DOB", "+HG"
    );
    for (ci, cond) in CONDITIONS.iter().enumerate() {
        let mut line = format!("{:<18}", cond.label);
        let (mut last, mut last_peak) = (0.0, 1.0);
        for si in 0..SETTINGS.len() {
            let (mut rmse, mut peak) = (0.0, 0.0);
            for ti in 0..TRIALS.len() {
                let (r, pk) = trial(&p, ci, si, ti, false)?;
                rmse += r / TRIALS.len() as f64;
                peak += pk / TRIALS.len() as f64;
            }
            line += &format!(" {rmse:7.3}");
            (last, last_peak) = (rmse, peak);
        }
        line += &format!("  {:6.2}", 100.0 * last / last_peak);
        println!("{line}");
    }
    Ok(())
}
