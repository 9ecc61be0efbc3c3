//! Offline closed loop: plant, sensors, controller and behaviour in one
//! process, no runtime. Prints Table VI fast; `--trace COND SETTING TRIAL`
//! writes one trial's signals as CSV on stdout.

use std::path::Path;
use tonus_config::Source;
use tonus_elbow_trainer::conditions::{CONDITIONS, Family};
use tonus_elbow_trainer::controller::{ElbowController, Measured, Settings};
use tonus_elbow_trainer::examiner::{Examiner, Operator};
use tonus_elbow_trainer::plant::{Plant, Sensors};
use tonus_elbow_trainer::profile::ElbowProfile;
use tonus_plugin::{Input, Output, Value};

const SETTINGS: [(bool, bool, bool); 4] = [
    (false, false, false),
    (true, false, false),
    (true, true, false),
    (true, true, true),
];
const TRIALS: [(f64, f64, f64); 3] = [(0.9, 35.0, 1.8), (1.0, 40.0, 2.0), (1.1, 45.0, 2.2)];

struct B(Option<tonus_plugin_host::Instance>);

/// Loads the condition's plugin from the build's own libraries (build them first).
fn behaviour(ci: usize) -> B {
    let c = &CONDITIONS[ci];
    if c.behaviour == "transparency" {
        return B(None);
    }
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/release");
    let file = tonus_plugin_host::find(c.behaviour, &[dir]).unwrap();
    let lib = tonus_plugin_host::Library::open(&file).unwrap();
    let mut e: Vec<(String, Value)> = c
        .choices
        .iter()
        .map(|(k, v)| (k.to_string(), Value::Text((*v).into())))
        .collect();
    if let (Ok(o), "spasticity") = (std::env::var("ONSET"), c.behaviour) {
        e.push(("onset_s".into(), Value::Number(o.parse().unwrap())));
    }
    let values = lib.info().resolve(&e).unwrap();
    B(Some(lib.instantiate(&values).unwrap()))
}

fn step(b: &mut B, i: &Input) -> f64 {
    let mut o = Output::default();
    match b.0.as_mut() {
        None => 0.0,
        Some(x) => {
            x.step(i, &mut o);
            o.torque[0]
        }
    }
}

fn trial(p: &ElbowProfile, ci: usize, si: usize, ti: usize, trace: bool) -> (f64, f64) {
    let (ff, dob, hg) = SETTINGS[si];
    let (st, k, bd) = TRIALS[ti];
    let ex = Examiner {
        start: 45f64.to_radians(),
        end: 150f64.to_radians(),
        stretch_s: st,
        return_s: st,
        hold_s: 0.5,
        rest_s: 0.5,
        repetitions: 1,
        stiffness: k,
        damping: bd,
        hand_inertia: 0.02,
    };
    let dur = ex.duration_s();
    let params = p.plant_params();
    let dt = 1e-3;
    let mut plant = Plant::new(params, Operator::Examiner(ex));
    let s = &p.sensors;
    let mut sensors = Sensors::new(
        params,
        s.joint_filter_hz.get(),
        s.motor_filter_hz.get(),
        s.filter_damping_ratio.get(),
        dt,
    );
    let mut c = ElbowController::new(
        p,
        Settings {
            feedforward: ff,
            disturbance_observer: dob,
            high_gain: hg,
        },
        dt,
    );
    let mut b = behaviour(ci);
    let fam = CONDITIONS[ci].family;
    let (rmin, rmax) = (params.rom_min, params.rom_max);
    let margin = 0.02 * (rmax - rmin);
    let vmax = p.joint.velocity_limit_deg_s.get().to_radians();
    let (mut sq, mut n, mut peak) = (0.0, 0usize, 0.0f64);
    if trace {
        println!(
            "t,angle_deg,vel_deg_s,desired,estimated,behaviour,effort,motor_vel,true_user,true_mv,true_fv"
        );
    }
    let steps = (dur / dt).round() as usize;
    let r = params.spring_stiffness * params.efficiency * params.effort_max / params.motor_inertia;
    let mut bound = tonus_control::Shaper::new(r, 1e9, 500.0, dt);
    let (mut bsq, mut bprev) = (0.0, 0.0);
    for kk in 0..steps {
        let t = kk as f64 * dt;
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
        let bt = step(&mut b, &input);
        let (cmd, desired, est) = c.step(&Measured::from_reading(&r), bt);
        plant.step(cmd, dt);
        let e = desired - est;
        let a = r.forearm_angle;
        let v = r.forearm_velocity;
        let moving = a > rmin + margin && a < rmax - margin && v.abs() > 0.01 * vmax;
        let dir_ok = match fam {
            Family::BicepsSpasticity => v > 0.0,
            Family::TricepsSpasticity => v < 0.0,
            _ => true,
        };
        let smooth = -bt
            + (p.virtual_forearm.mass_kg.get() - params.forearm_mass)
                * 9.81
                * params.com_distance
                * a.cos();
        let (b, _, _) = bound.step(smooth);
        let _ = bprev;
        bprev = b;
        if moving && dir_ok {
            bsq += (smooth - b) * (smooth - b);
            sq += e * e;
            n += 1;
            peak = peak.max(desired.abs());
        }
        if trace {
            println!(
                "{t:.3},{:.2},{:.1},{desired:.4},{est:.4},{bt:.4},{cmd:.3},{:.3},{:.4},{:.4},{:.4}",
                a.to_degrees(),
                v.to_degrees(),
                r.motor_velocity,
                plant.true_interaction_torque(),
                plant.mechanics().motor_velocity,
                plant.mechanics().forearm_velocity
            );
        }
    }
    if !trace && std::env::var("BOUND").is_ok() {
        eprintln!(
            "{} bound {:.3}",
            CONDITIONS[ci].label,
            (bsq / n.max(1) as f64).sqrt()
        );
    }
    ((sq / n.max(1) as f64).sqrt(), peak)
}

fn main() {
    let path = std::env::var("PROFILE")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|_| {
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../profiles/elbow-trainer.toml")
        });
    let p = ElbowProfile::load(&Source::read(path).unwrap()).unwrap();
    let args: Vec<String> = std::env::args().collect();
    if args.len() > 1 && args[1] == "--trace" {
        let ci: usize = args[2].parse().unwrap();
        let si: usize = args[3].parse().unwrap();
        let ti: usize = args[4].parse().unwrap();
        trial(&p, ci, si, ti, true);
        return;
    }
    for (ci, cond) in CONDITIONS.iter().enumerate() {
        let mut line = format!("{:<18}", cond.label);
        let mut last_peak = 1.0;
        let mut last = 0.0;
        for si in 0..4 {
            let mut r = 0.0;
            let mut pk = 0.0;
            for ti in 0..3 {
                let (rm, pp) = trial(&p, ci, si, ti, false);
                r += rm / 3.0;
                pk += pp / 3.0;
            }
            line += &format!(" {r:7.3}");
            last = r;
            last_peak = pk;
        }
        line += &format!(
            "  {:6.2} %  peak {:.2}",
            100.0 * last / last_peak,
            last_peak
        );
        println!("{line}");
    }
}
