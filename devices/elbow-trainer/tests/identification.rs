//! With the output blocked, the simulated trainer's response from geared
//! motor torque to spring torque is the second-order system its physics
//! gives: τ_s/τ = η k / (I s² + c s + k), the form of eq. (13) of the
//! task-trainer paper. The plant is built here from physical parameters
//! (motor inertia, spring stiffness, damping, efficiency), not from eq.
//! (13)'s coefficients, and identified as the paper identified its device:
//! a chirp of motor torque through the drive, the spring torque from the
//! encoders, and a least-squares fit of a second-order model (ARX),
//! converted to continuous time. It must give the hand-computed DC gain,
//! natural frequency and damping ratio, each within 5 %.

#![allow(clippy::needless_range_loop)] // matrix code reads best with indices

use std::path::Path;
use tonus_config::Source;
use tonus_elbow_trainer::examiner::Operator;
use tonus_elbow_trainer::plant::{Plant, Sensors};
use tonus_elbow_trainer::profile::{ElbowProfile, PlantParams};

fn profile() -> ElbowProfile {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../profiles/elbow-trainer.toml");
    ElbowProfile::load(&Source::read(path).unwrap()).unwrap()
}

/// Least squares for a small dense system (normal equations, Gaussian elimination).
fn solve(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Vec<f64> {
    let n = b.len();
    for i in 0..n {
        let p = (i..n)
            .max_by(|&x, &y| a[x][i].abs().total_cmp(&a[y][i].abs()))
            .unwrap();
        a.swap(i, p);
        b.swap(i, p);
        for r in i + 1..n {
            let f = a[r][i] / a[i][i];
            for c in i..n {
                a[r][c] -= f * a[i][c];
            }
            b[r] -= f * b[i];
        }
    }
    let mut x = vec![0.0; n];
    for i in (0..n).rev() {
        let s: f64 = (i + 1..n).map(|c| a[i][c] * x[c]).sum();
        x[i] = (b[i] - s) / a[i][i];
    }
    x
}

#[test]
fn a_blocked_output_identifies_as_its_physics() {
    let profile = profile();
    // I = 0.2 kg·m², k = 50 N·m/rad, c = 0.4 + 0.6 N·m·s/rad, η = 0.9: by hand,
    // DC gain η = 0.9; ω_n = √(k/I) = √250 = 15.811 rad/s, f_n = 2.5165 Hz;
    // ζ = c / (2 √(k I)) = 1 / (2 √10) = 0.15811.
    let params = PlantParams {
        motor_inertia: 0.2,
        spring_stiffness: 50.0,
        motor_damping: 0.4,
        spring_damping: 0.6,
        efficiency: 0.9,
        ..profile.plant_params()
    };
    let dt = 1e-3;
    let mut plant = Plant::new(
        params,
        Operator::Blocked {
            angle_rad: 90f64.to_radians(),
            duration_s: 60.0,
        },
    );
    let mut sensors = Sensors::new(params, 30.0, 150.0, 0.707, dt);
    // Chirp 0.1-10 Hz over 40 s, 2 N·m geared torque (the paper: 1 A through K_t N).
    let n = 40_000;
    let (f0, f1) = (0.1f64, 10.0f64);
    let duration = n as f64 * dt;
    let mut u = Vec::with_capacity(n);
    let mut y = Vec::with_capacity(n);
    for k in 0..n {
        let t = k as f64 * dt;
        let phase = 2.0 * std::f64::consts::PI * (f0 * t + (f1 - f0) * t * t / (2.0 * duration));
        let cmd = 2.0 * phase.sin();
        // Spring torque as the encoders see it, transmitted to the output.
        let reading = sensors.read(plant.mechanics());
        u.push(cmd);
        y.push(-reading.spring_torque);
        plant.step(cmd, dt);
    }
    // ARX(2,2): y_k = -a1 y_{k-1} - a2 y_{k-2} + b1 u_{k-1} + b2 u_{k-2}.
    let mut ata = vec![vec![0.0; 4]; 4];
    let mut atb = vec![0.0; 4];
    for k in 2..n {
        let row = [-y[k - 1], -y[k - 2], u[k - 1], u[k - 2]];
        for i in 0..4 {
            for j in 0..4 {
                ata[i][j] += row[i] * row[j];
            }
            atb[i] += row[i] * y[k];
        }
    }
    let th = solve(ata, atb);
    let (a1, a2, b1, b2) = (th[0], th[1], th[2], th[3]);
    let dc = (b1 + b2) / (1.0 + a1 + a2);
    // Poles of z² + a1 z + a2, complex pair r e^{±jφ}; s = ln(z) / dt.
    let r = a2.sqrt();
    let phi = (-a1 / (2.0 * r)).clamp(-1.0, 1.0).acos();
    let (sr, si) = (r.ln() / dt, phi / dt);
    let wn = (sr * sr + si * si).sqrt();
    let zeta = -sr / wn;
    let fn_hz = wn / (2.0 * std::f64::consts::PI);
    eprintln!("identified: DC gain {dc:.4}, fn {fn_hz:.4} Hz, zeta {zeta:.4}");
    assert!((dc / 0.9 - 1.0).abs() < 0.05, "DC gain {dc} vs 0.9");
    assert!(
        (fn_hz / 2.5165 - 1.0).abs() < 0.05,
        "natural frequency {fn_hz} Hz vs 2.5165 Hz"
    );
    assert!(
        (zeta / 0.15811 - 1.0).abs() < 0.05,
        "damping ratio {zeta} vs 0.15811"
    );
}
