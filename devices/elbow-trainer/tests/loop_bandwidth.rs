//! The torque loop's closed-loop bandwidth with the forearm grounded must be
//! what the task-trainer paper states for its gains (Sec. II-C-1): about 4 Hz
//! for the normal setting and about 7.5 Hz for the high-gain one. The gains in
//! the profile are SI values tuned on the simulated plant to reach them.

use std::path::Path;
use tonus_config::Source;
use tonus_elbow_trainer::controller::{ElbowController, Measured, Settings};
use tonus_elbow_trainer::examiner::Operator;
use tonus_elbow_trainer::plant::Plant;
use tonus_elbow_trainer::profile::ElbowProfile;

fn profile() -> ElbowProfile {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../profiles/elbow-trainer.toml");
    ElbowProfile::load(&Source::read(path).unwrap()).unwrap()
}

/// Gain of estimated over desired user torque for a sine reference at `f_hz`.
fn closed_loop_gain(high_gain: bool, f_hz: f64) -> f64 {
    let p = profile();
    let params = p.plant_params();
    let dt = 1e-3;
    let mut plant = Plant::new(
        params,
        Operator::Blocked {
            angle_rad: 90f64.to_radians(),
            duration_s: 1.0,
        },
    );
    let mut sensors = p.sensors();
    let settings = Settings {
        feedforward: false,
        disturbance_observer: false,
        high_gain,
    };
    let mut c = ElbowController::new(&p, settings, dt);
    let w = 2.0 * std::f64::consts::PI * f_hz;
    let (mut es, mut ec, mut ds, mut dc) = (0.0, 0.0, 0.0, 0.0);
    for k in 0..8000 {
        let t = k as f64 * dt;
        let r = sensors.read(plant.mechanics());
        // A behaviour torque -sin gives a desired user torque of +sin (cos 90° = 0).
        let mut m = Measured::from_reading(&r);
        m.acceleration = 0.0;
        let (cmd, desired, estimated) = c.step(&m, -(w * t).sin());
        plant.step(cmd, dt);
        if t >= 3.0 {
            es += estimated * (w * t).sin();
            ec += estimated * (w * t).cos();
            ds += desired * (w * t).sin();
            dc += desired * (w * t).cos();
        }
    }
    ((es * es + ec * ec) / (ds * ds + dc * dc)).sqrt()
}

/// The -3 dB frequency, by bisection between 0.5 and 30 Hz.
fn bandwidth_hz(high_gain: bool) -> f64 {
    let target = 10f64.powf(-3.0 / 20.0);
    let (mut lo, mut hi) = (0.5, 30.0);
    assert!(closed_loop_gain(high_gain, lo) > target);
    for _ in 0..14 {
        let mid = 0.5 * (lo + hi);
        if closed_loop_gain(high_gain, mid) > target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[test]
fn torque_loop_bandwidths_are_the_papers() {
    let normal = bandwidth_hz(false);
    let high = bandwidth_hz(true);
    eprintln!("torque loop bandwidth: {normal:.2} Hz, high gain {high:.2} Hz");
    assert!(
        (normal / 4.0 - 1.0).abs() < 0.15,
        "normal {normal} Hz, paper ~4 Hz"
    );
    assert!(
        (high / 7.5 - 1.0).abs() < 0.15,
        "high gain {high} Hz, paper ~7.5 Hz"
    );
    // No resonant peak: the loop is well damped at every frequency below the bandwidth.
    for f in [0.5, 1.0, 2.0, 3.0] {
        assert!(closed_loop_gain(true, f) < 1.12, "peak at {f} Hz");
    }
}
