//! The simulated actuator under its controller, without the runtime.

use std::path::Path;
use tonus_config::Source;
use tonus_mr_sea::controller::MrSeaController;
use tonus_mr_sea::operator::Hand;
use tonus_mr_sea::plant::{Plant, Sensors};
use tonus_mr_sea::profile::MrSeaProfile;

fn profile() -> MrSeaProfile {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../profiles/mr-sea.toml");
    MrSeaProfile::load(&Source::read(path).expect("profile")).expect("valid profile")
}

fn hand(text: &str) -> Hand {
    let src = Source::from_text("<test>", &format!("[op]\nkind = \"hand\"\n{text}\n"));
    Hand::load(&src, &["op".into()]).expect("valid hand")
}

#[test]
fn debug_cruise() {
    let p = profile();
    let h = hand(
        "pattern = \"constant-speed\"\nduration_s = 3\npeak_speed_m_s = 0.1\namplitude_m = 0.015\nstiffness_n_per_m = 3000",
    );
    let mut plant = Plant::new(p.clone(), h);
    let mut sensors = Sensors::new(&p, 1e-3);
    let c = MrSeaController::new(&p);
    let mut cmd = None;
    for i in 0..1500 {
        plant.step(cmd, 1e-3);
        let r = sensors.read(plant.mechanics(), plant.hand_force());
        cmd = c.step(r.spring_force, 0.0, None);
        if i > 1000 && i % 10 == 0 {
            let m = plant.mechanics();
            println!(
                "{i} vL={:.4} vM={:.4} rpm={:.1} loop={:.1} F={:.3} cmd={:?}",
                m.load_velocity, r.motor_velocity, m.motor_rpm, m.loop_y, r.spring_force, cmd
            );
        }
    }
}

#[test]
fn debug_impulse() {
    let p = profile();
    let h = hand(
        "pattern = \"impulses\"\nduration_s = 3\nimpulse_m = 0.005\nimpulse_width_s = 0.16\nstiffness_n_per_m = 1500",
    );
    let mut plant = Plant::new(p.clone(), h);
    let mut sensors = Sensors::new(&p, 1e-3);
    let c = MrSeaController::new(&p);
    let mut cmd = None;
    let kv = 385.0;
    for i in 0..3000 {
        plant.step(cmd, 1e-3);
        let r = sensors.read(plant.mechanics(), plant.hand_force());
        let fd = -kv * r.load_position;
        cmd = c.step(r.spring_force, fd, Some(kv));
        let m = plant.mechanics();
        if m.load_velocity.abs() > 0.001 && i % 5 == 0 {
            println!(
                "{i} xL={:.2}mm vL={:.4} vM={:.4} loop={:.1} F={:.3} Fd={fd:.3} cmd={:?}",
                m.load_position * 1e3,
                m.load_velocity,
                r.motor_velocity,
                m.loop_y,
                r.spring_force,
                cmd
            );
        }
    }
}

#[test]
fn debug_mixed_csv() {
    let p = profile();
    let kv: f64 = std::env::var("KV")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(385.0);
    let h =
        hand("pattern = \"mixed\"\nduration_s = 24\namplitude_m = 0.01\nstiffness_n_per_m = 1500");
    let mut plant = Plant::new(p.clone(), h);
    let mut sensors = Sensors::new(&p, 1e-3);
    let c = MrSeaController::new(&p);
    let mut cmd = None;
    let mut out = String::from("time_s,position_rad,estimated_torque_nm\n");
    for i in 0..24000 {
        plant.step(cmd, 1e-3);
        let r = sensors.read(plant.mechanics(), plant.hand_force());
        let fd = -kv * r.load_position;
        cmd = c.step(r.spring_force, fd, Some(kv));
        out += &format!(
            "{},{},{}\n",
            i as f64 * 1e-3,
            r.load_position,
            r.spring_force
        );
    }
    std::fs::write("/tmp/mrd/mr-sea.csv", out).unwrap();
}
