//! The spasticity model against its equations (eqs. 3-6, Table III).

use super::*;
use tonus_plugin::{Value, instantiate};

fn spasticity(mas: &str, muscle: &str) -> Spasticity {
    instantiate::<Spasticity>(&[
        ("mas", Value::Text(mas.into())),
        ("muscle", Value::Text(muscle.into())),
    ])
    .unwrap()
}

/// One sample of a trajectory: time, angle (deg), speed (deg/s).
type Sample = (f64, f64, f64);

/// Steps `sp` along `traj`; returns (sample, torque on the limb, phase) per step.
fn run(sp: &mut Spasticity, traj: &[Sample]) -> Vec<(Sample, f64, Phase)> {
    traj.iter()
        .map(|&(t, a, v)| {
            let mut input = Input {
                joints: 1,
                dt_s: 1e-3,
                time_s: t,
                ..Input::default()
            };
            input.joint[0].position = a.to_radians();
            input.joint[0].velocity = v.to_radians();
            let mut out = Output::default();
            sp.step(&input, &mut out);
            ((t, a, v), out.torque[0], sp.phase(0))
        })
        .collect()
}

/// Constant speed from `from` to `to` deg at `speed` deg/s (sign from the direction), 1 kHz.
fn ramp(from: f64, to: f64, speed: f64) -> Vec<Sample> {
    let dir = (to - from).signum();
    let n = ((to - from).abs() / speed * 1000.0).round() as usize;
    (0..=n)
        .map(|k| {
            let t = k as f64 * 1e-3;
            (t, from + dir * speed * t, dir * speed)
        })
        .collect()
}

/// Minimum-jerk stretch from `from` to `to` in `duration` s, 1 kHz.
fn min_jerk(from: f64, to: f64, duration: f64) -> Vec<Sample> {
    let n = (duration * 1000.0) as usize;
    (0..=n)
        .map(|k| {
            let t = k as f64 * 1e-3;
            let s = t / duration;
            let p = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
            let v = (30.0 * s.powi(2) - 60.0 * s.powi(3) + 30.0 * s.powi(4)) / duration;
            (t, from + (to - from) * p, (to - from) * v)
        })
        .collect()
}

const TABLE_III: [(&str, f64, f64, f64, f64, f64, f64); 4] = [
    // MAS, θ_catch, H, Q, θ_ROM, D, k_post
    ("1", 110.0, 1.8, 0.075, 150.0, 60.0, 0.0),
    ("1+", 80.0, 1.8, 0.15, 150.0, 50.0, 0.0),
    ("2", 80.0, 3.0, 0.4, 150.0, 30.0, 0.05),
    ("3", 80.0, 3.8, 0.5, 130.0, 25.0, 0.05),
];

#[test]
fn catches_at_the_mas_angle_and_releases_after_d_over_speed() {
    for (mas, catch, h, q, rom, d, k_post) in TABLE_III {
        let mut sp = spasticity(mas, "biceps");
        let speed = 100.0; // deg/s, above v_L = 60
        let trace = run(&mut sp, &ramp(45.0, 185.0, speed));
        let first_catch = trace
            .iter()
            .position(|r| matches!(r.2, Phase::Catch { .. }))
            .unwrap();
        let (t_catch, angle, _) = trace[first_catch].0;
        assert!(
            (angle - catch).abs() < 0.2,
            "MAS {mas}: caught at {angle} deg"
        );
        // Catch torque, eq. (5): τ_pre_end + H θ'_catch_init (felt; the limb gets its negative).
        let v = speed.to_radians();
        let pre = 0.1 * v;
        assert!(
            (trace[first_catch].1 + pre + h * v).abs() < 1e-9,
            "MAS {mas} catch torque"
        );
        assert!(
            (trace[first_catch - 1].1 + pre).abs() < 1e-9,
            "MAS {mas} pre-catch, eq. (3)"
        );
        // Release after ΔT = D / average pre-catch speed.
        let release = trace
            .iter()
            .position(|r| matches!(r.2, Phase::PostCatch { .. }))
            .unwrap();
        let t_release = trace[release].0.0;
        assert!(
            ((t_release - t_catch) - d / speed).abs() <= 1.5e-3,
            "MAS {mas} catch lasted {}",
            t_release - t_catch
        );
        // After the release: Q of the catch remains, plus post-catch damping, eq. (6).
        let catch_end = pre + q * h * v;
        let bumper = |a: f64| {
            if a > rom {
                0.3 * (a - rom) + 0.05 * v
            } else {
                0.0
            }
        };
        let released = catch_end + 0.1 * v + bumper(trace[release].0.1);
        assert!(
            (trace[release].1 + released).abs() < 1e-9,
            "MAS {mas} released level"
        );
        // Post-catch spring: k_post per degree of stretch since the release.
        let later = trace.iter().position(|r| r.0.0 >= t_release + 0.1).unwrap();
        let (_, a_later, _) = trace[later].0;
        if a_later < rom {
            let expected = k_post * (a_later - trace[release].0.1) + 0.1 * v + catch_end;
            assert!(
                (trace[later].1 + expected).abs() < 1e-9,
                "MAS {mas} post-catch spring"
            );
        }
        // The ROM bumper adds k_ROM per degree beyond θ_ROM.
        let beyond = trace.iter().rposition(|r| r.0.1 < rom + 5.0).unwrap();
        let (_, a_b, _) = trace[beyond].0;
        if matches!(trace[beyond].2, Phase::PostCatch { .. }) && a_b > rom {
            let s0 = trace[release].0.1;
            let expected = k_post * (a_b - s0) + 0.1 * v + catch_end + 0.3 * (a_b - rom) + 0.05 * v;
            assert!(
                (trace[beyond].1 + expected).abs() < 1e-9,
                "MAS {mas} bumper"
            );
        }
    }
}

#[test]
fn a_slow_stretch_never_catches() {
    for (mas, ..) in TABLE_III {
        let mut sp = spasticity(mas, "biceps");
        let trace = run(&mut sp, &ramp(45.0, 125.0, 40.0)); // below v_L = 60 deg/s
        assert!(
            trace
                .iter()
                .all(|r| !matches!(r.2, Phase::Catch { .. } | Phase::PostCatch { .. })),
            "MAS {mas}"
        );
        // Only the pre-catch damping: 0.1 N·m·s/rad x 40 deg/s.
        let felt = 0.1 * 40f64.to_radians();
        assert!(trace[100..].iter().all(|r| (r.1 + felt).abs() < 1e-9));
    }
}

#[test]
fn the_catch_depends_on_the_average_not_the_instant_speed() {
    // Slow (30 deg/s) to 75 deg, then fast (200 deg/s): at 80 deg the average is
    // below 60 deg/s although the instant speed is far above: no catch (eq. 4).
    let mut traj = ramp(45.0, 75.0, 30.0);
    let t_end = traj.last().unwrap().0;
    traj.extend(
        ramp(75.0, 120.0, 200.0)
            .into_iter()
            .skip(1)
            .map(|(t, a, v)| (t + t_end, a, v)),
    );
    let mut sp = spasticity("2", "biceps");
    let trace = run(&mut sp, &traj);
    assert!(trace.iter().all(|r| !matches!(r.2, Phase::Catch { .. })));
}

#[test]
fn a_new_stretch_starts_over() {
    let mut sp = spasticity("1+", "biceps");
    let mut traj = ramp(45.0, 140.0, 100.0);
    let t1 = traj.last().unwrap().0;
    traj.extend(
        ramp(140.0, 45.0, 100.0)
            .into_iter()
            .map(|(t, a, v)| (t + t1 + 1e-3, a, v)),
    );
    let t2 = traj.last().unwrap().0;
    traj.extend(
        ramp(45.0, 100.0, 100.0)
            .into_iter()
            .map(|(t, a, v)| (t + t2 + 1e-3, a, v)),
    );
    let trace = run(&mut sp, &traj);
    let catches = trace
        .windows(2)
        .filter(|w| !matches!(w[0].2, Phase::Catch { .. }) && matches!(w[1].2, Phase::Catch { .. }))
        .count();
    assert_eq!(catches, 2, "one catch per stretch");
}

#[test]
fn triceps_resists_flexion_at_the_mirrored_angle() {
    let mut sp = spasticity("1+", "triceps");
    // Flexion from 150 to 45 deg: the stretch angle is 195 - elbow angle.
    let trace = run(&mut sp, &ramp(150.0, 45.0, 100.0));
    let first = trace
        .iter()
        .position(|r| matches!(r.2, Phase::Catch { .. }))
        .unwrap();
    let angle = trace[first].0.1;
    assert!(
        (angle - (195.0 - 80.0)).abs() < 0.2,
        "triceps caught at {angle} deg"
    );
    // Flexion is negative velocity; the resistance on the limb is positive.
    assert!(trace[first].1 > 0.0);
    // And the biceps model does nothing special in flexion.
    let mut biceps = spasticity("1+", "biceps");
    let trace = run(&mut biceps, &ramp(150.0, 45.0, 100.0));
    assert!(trace.iter().all(|r| !matches!(r.2, Phase::Catch { .. })));
}

#[test]
fn profiles_of_a_one_second_stretch_have_the_shape_of_fig_4() {
    // Through the ROM (45 to 150 deg) in 1 s, minimum jerk, as the examiner does.
    let traj = min_jerk(45.0, 150.0, 1.0);
    let mut peaks = Vec::new();
    for (mas, _catch, h, _q, rom, ..) in TABLE_III {
        let mut sp = spasticity(mas, "biceps");
        let trace = run(&mut sp, &traj);
        let felt: Vec<f64> = trace.iter().map(|r| -r.1).collect();
        let catch = trace
            .iter()
            .position(|r| matches!(r.2, Phase::Catch { .. }))
            .unwrap();
        // Fig. 4's catch: a step of H θ'_catch_init (eq. 5; H per rad/s) on
        // top of the pre-catch tone, in one sample.
        let speed = trace[catch].0.2.to_radians();
        let jump = felt[catch] - felt[catch - 1];
        assert!(
            (jump / (h * speed) - 1.0).abs() < 0.05,
            "MAS {mas}: catch step {jump} N·m, H θ' = {}",
            h * speed
        );
        // Everywhere but the catch, the release and the entry into the ROM
        // bumper (its damping b_ROM θ' engages there: 0.05 × 3.6 rad/s = 0.18
        // N·m at MAS 3's 130 deg) the profile is smooth: no sample-to-sample
        // step above 0.1 N·m.
        let release = trace
            .iter()
            .position(|r| matches!(r.2, Phase::PostCatch { .. }));
        let bumper = (1..trace.len()).find(|&k| trace[k - 1].0.1 <= rom && trace[k].0.1 > rom);
        for k in 1..felt.len() {
            if k != catch && Some(k) != release && Some(k) != bumper {
                assert!(
                    (felt[k] - felt[k - 1]).abs() < 0.1,
                    "MAS {mas}: a step of {} N·m at sample {k}",
                    felt[k] - felt[k - 1]
                );
            }
        }
        let pre_max = felt[..catch].iter().cloned().fold(0.0, f64::max);
        let peak = felt[catch..].iter().cloned().fold(0.0, f64::max);
        // Pre-catch: mild. Catch: an abrupt rise to a peak within the device's 25 N·m.
        assert!(pre_max < 0.4, "MAS {mas} pre-catch {pre_max}");
        assert!(peak > 2.0 && peak < 25.0, "MAS {mas} catch peak {peak}");
        assert!(
            felt[catch] - felt[catch - 1] > 1.5,
            "MAS {mas} abrupt catch"
        );
        // Within the ROM (at most 10 deg of bumper beyond theta_ROM).
        assert!(trace[catch].0.1 < rom);
        match trace
            .iter()
            .position(|r| matches!(r.2, Phase::PostCatch { .. }))
        {
            Some(release) => {
                // Release: a drop; then post-catch tone rises again (MAS 2, 3: k_post > 0).
                assert!(felt[release] < 0.8 * felt[release - 1], "MAS {mas} release");
                let end = felt[felt.len() - 150];
                if mas == "2" || mas == "3" {
                    assert!(end > felt[release], "MAS {mas} post-catch rise");
                }
                peaks.push((
                    mas,
                    trace[catch].0.1,
                    peak,
                    trace[release].0.1,
                    felt[release],
                ));
            }
            None => {
                // MAS 1: the release comes after the end of the ROM (the paper's
                // clinicians: "barely felt as it was too late").
                assert_eq!(mas, "1");
                peaks.push((mas, trace[catch].0.1, peak, f64::NAN, f64::NAN));
            }
        }
    }
    for (mas, c, p, r, after) in peaks {
        eprintln!(
            "MAS {mas}: catch at {c:.1} deg, peak {p:.2} N·m, release at {r:.1} deg to {after:.2} N·m"
        );
    }
}

#[test]
fn jiggles_at_rest_do_not_start_the_stretch_clock() {
    // At the end of the way back the arm rests against the stop and wobbles
    // (+-10 deg/s) for 0.5 s; then a 100 deg/s stretch must still catch.
    let mut traj: Vec<Sample> = (0..500)
        .map(|k| {
            let t = k as f64 * 1e-3;
            let v = 10.0 * (2.0 * core::f64::consts::PI * 8.0 * t).sin();
            (t, 45.0 + v / 50.0, v)
        })
        .collect();
    traj.extend(
        ramp(45.0, 140.0, 100.0)
            .into_iter()
            .map(|(t, a, v)| (t + 0.5, a, v)),
    );
    let mut sp = spasticity("1+", "biceps");
    let trace = run(&mut sp, &traj);
    assert!(trace.iter().any(|r| matches!(r.2, Phase::Catch { .. })));
}
