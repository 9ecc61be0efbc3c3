//! The plant and the clamped loop against their analytic values.

use std::path::Path;
use tonus_config::Source;
use tonus___crate__::analysis::{analytic, measured};
use tonus___crate__::controller::__Type__Controller;
use tonus___crate__::plant::Plant;
use tonus___crate__::profile::__Type__Profile;

fn profile() -> __Type__Profile {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../profiles/__name__.toml");
    __Type__Profile::load(&Source::read(path).unwrap()).unwrap()
}

#[test]
fn the_motor_on_its_spring_rings_at_its_natural_frequency() {
    let mut p = profile();
    p.motor.damping_nms_per_rad = tonus_config::NonNegative::new(0.0).unwrap();
    let mut plant = Plant::new(&p);
    plant.motor_rad = 0.01;
    let dt = 1e-4;
    // Upward zero crossings of the angle: one per period.
    let (mut last, mut crossings) = (plant.motor_rad, Vec::new());
    for k in 0..200_000 {
        plant.step(0.0, dt);
        if last < 0.0 && plant.motor_rad >= 0.0 {
            crossings.push(k as f64 * dt);
        }
        last = plant.motor_rad;
    }
    let period = (crossings[crossings.len() - 1] - crossings[0]) / (crossings.len() - 1) as f64;
    let analytic = std::f64::consts::TAU
        * (p.motor.inertia_kgm2.get() / p.spring.stiffness_nm_per_rad.get()).sqrt();
    assert!(
        (period - analytic).abs() < 1e-3 * analytic,
        "{period} s against {analytic} s"
    );
}

/// The loop at the profile's rate, the command a period late (as through
/// the processes): its step response against the continuous loop's.
#[test]
fn the_clamped_loop_follows_a_torque_step_as_its_second_order_model() {
    let p = profile();
    let dt = p.device.period_s();
    let controller = __Type__Controller::new(&p);
    let mut plant = Plant::new(&p);
    let (step, mut command, mut torque) = (2.0, 0.0, Vec::new());
    for _ in 0..2000 {
        plant.step(command, dt);
        torque.push(plant.spring_torque_nm());
        command = controller.step(step, plant.spring_torque_nm(), plant.motor_rad_s);
    }
    let got = measured(&torque, dt, 0, step).unwrap();
    let want = analytic(&p);
    assert!(
        (got.overshoot_pct - want.overshoot_pct).abs() < 2.0,
        "{got:?} against {want:?}"
    );
    assert!(
        (got.peak_time_s - want.peak_time_s).abs() < 0.1 * want.peak_time_s,
        "{got:?} against {want:?}"
    );
    assert!(got.final_error_pct.abs() < 0.5, "{got:?}");
}

#[test]
fn a_profile_with_its_range_upside_down_is_refused() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../profiles/__name__.toml");
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("rom_min_rad = -1.0", "rom_min_rad = 2.0");
    let err = __Type__Profile::load(&Source::from_text(&path, text)).unwrap_err();
    assert!(err.to_string().contains("rom_min_rad"), "{err}");
}
