//! The simulated pendulum, participant and controller without the runtime,
//! against closed forms: the SEE as a spring when the motor holds, torque by
//! deflection at equilibrium, and the participant's self-sustained swing at
//! the frequency its delayed push implies.

use std::path::Path;
use tonus_config::Source;
use tonus_elbow_pendulum::controller::PendulumController;
use tonus_elbow_pendulum::participant::{G, Participant, ParticipantSpec};
use tonus_elbow_pendulum::plant::{Plant, Sensors};
use tonus_elbow_pendulum::profile::PendulumProfile;

const DT: f64 = 1e-3;

fn profile() -> PendulumProfile {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../profiles/elbow-pendulum.toml");
    PendulumProfile::load(&Source::read(path).expect("profile")).expect("valid profile")
}

fn participant(extra: &str) -> Participant {
    let text = format!("kind = \"participant\"\nduration_s = 60\n{extra}\n");
    let spec: ParticipantSpec = Source::from_text("<test>", &text)
        .deserialize()
        .expect("valid participant");
    Participant::new(&spec, DT)
}

/// Upward zero crossings of `x` sampled at DT: the mean frequency, rad/s.
fn frequency(x: &[f64]) -> f64 {
    let up: Vec<f64> = (1..x.len())
        .filter(|&i| x[i - 1] < 0.0 && x[i] >= 0.0)
        .map(|i| (i - 1) as f64 * DT + DT * x[i - 1] / (x[i - 1] - x[i]))
        .collect();
    assert!(up.len() > 3, "{} crossings", up.len());
    core::f64::consts::TAU * (up.len() - 1) as f64 / (up[up.len() - 1] - up[0])
}

#[test]
fn with_the_motor_holding_the_see_is_a_spring_to_the_forearm() {
    // A passive arm (no drive, no damping) released at 3 deg: it swings at
    // sqrt((g Σ m l + k_SEE) / Σ I) for small angles.
    let p = profile();
    let person = participant(
        "damping_ratio = 0\ndrive_gain_nms_per_rad2 = 0\ndrive_integral_nms_per_rad2_s = 0",
    );
    let (i, ml) = (
        person.inertia + p.pendulum.inertia_kgm2.get(),
        person.mass * person.length + p.pendulum.mass_length_kgm.get(),
    );
    let mut plant = Plant::new(p.clone(), person);
    // The motor holds where it started: at the pendulum's start angle, so
    // the swing is about the point where gravity and the SEE balance at 0...
    let mut x = Vec::new();
    for _ in 0..20000 {
        plant.step(None, DT);
        x.push(plant.mechanics().angle);
    }
    // ...which is θ* = k θ_m0 / (g m l + k) for small angles.
    let k = p.see.stiffness_nm_per_rad.get();
    let start = 3f64.to_radians();
    let rest = k * start / (G * ml + k);
    let centred: Vec<f64> = x.iter().map(|a| a - rest).collect();
    let expected = ((G * ml + k) / i).sqrt();
    let measured = frequency(&centred);
    assert!(
        (measured / expected - 1.0).abs() < 0.005,
        "{measured} rad/s against {expected}"
    );
}

#[test]
fn torque_by_deflection_holds_the_arm_where_gravity_balances_it() {
    // A passive arm and a constant 0.5 N·m: it settles at asin(0.5 / g m l)
    // with the SEE carrying 0.5 N·m.
    let p = profile();
    let person = participant(
        "damping_ratio = 0.3\ndrive_gain_nms_per_rad2 = 0\ndrive_integral_nms_per_rad2_s = 0\nstart_angle_deg = 0",
    );
    let ml = person.mass * person.length + p.pendulum.mass_length_kgm.get();
    // No drive gains: the person stays relaxed (gain 0), the arm passive.
    let mut plant = Plant::new(p.clone(), person);
    let mut sensors = Sensors::new(&p, DT);
    let c = PendulumController::new(&p);
    let tau = c.torque(0.5);
    let mut target = None;
    for _ in 0..30000 {
        plant.step(target, DT);
        let r = sensors.read(plant.mechanics());
        target = Some(c.motor_target(r.angle, tau));
    }
    let m = plant.mechanics();
    let expected = (0.5 / (G * ml)).asin();
    assert!(
        (m.angle - expected).abs() < 2e-3,
        "{} rad against {expected}",
        m.angle
    );
    assert!((m.see_torque - 0.5).abs() < 0.01, "{} N·m", m.see_torque);
    assert!(c.torque(5.0) <= p.see_torque_max_nm() && c.torque(f64::NAN) == 0.0);
}

#[test]
fn the_participant_keeps_the_amplitude_and_swings_where_its_delayed_push_balances() {
    // Small swings (5 deg, linear) with the SEE transparent (zero torque):
    // velocity feedback delayed by τ sustains the swing where the phase of
    // the arm's impedance makes up for the delay: K − I ω² = B ω tan(ω τ).
    let p = profile();
    let person = participant("amplitude_deg = 5\nreflex_delay_s = 0.05");
    let (i, ml, b) = (
        person.inertia + p.pendulum.inertia_kgm2.get(),
        person.mass * person.length + p.pendulum.mass_length_kgm.get(),
        person.damping + p.pendulum.damping_nms_per_rad.get(),
    );
    let mut plant = Plant::new(p.clone(), person);
    let mut sensors = Sensors::new(&p, DT);
    let c = PendulumController::new(&p);
    let mut target = None;
    let mut x = Vec::new();
    for _ in 0..60000 {
        plant.step(target, DT);
        let r = sensors.read(plant.mechanics());
        target = Some(c.motor_target(r.angle, c.torque(0.0)));
        x.push(plant.mechanics().angle);
    }
    let late = &x[40000..];
    let peak = late.iter().cloned().fold(0.0, f64::max);
    assert!(
        (peak / 5f64.to_radians() - 1.0).abs() < 0.03,
        "amplitude {} deg",
        peak.to_degrees()
    );
    // Solve K − I ω² − B ω tan(ω τ) = 0 by bisection below the natural frequency.
    let k = G * ml;
    let f = |w: f64| k - i * w * w - b * w * (w * 0.05).tan();
    let (mut lo, mut hi) = (0.5 * (k / i).sqrt(), (k / i).sqrt());
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if f(mid) > 0.0 { lo = mid } else { hi = mid }
    }
    let measured = frequency(late);
    assert!(
        (measured / lo - 1.0).abs() < 0.01,
        "{measured} rad/s against {lo}"
    );
}
