//! The simulated actuator and its controller, without the runtime, against
//! the paper's equations: the speed map (Fig. 4, eq. 4), the motor holding
//! when off (Sec. III-A.2), the zero-force damper b_eq = 1/k_pf (eq. 7), the
//! rendered spring at low frequency (eq. 9) and the gain schedule.

use std::path::Path;
use tonus_config::Source;
use tonus_mr_sea::controller::MrSeaController;
use tonus_mr_sea::operator::Hand;
use tonus_mr_sea::plant::{Plant, Sensors};
use tonus_mr_sea::profile::MrSeaProfile;

const DT: f64 = 1e-3;

fn profile() -> MrSeaProfile {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../profiles/mr-sea.toml");
    MrSeaProfile::load(&Source::read(path).expect("profile")).expect("valid profile")
}

fn hand(text: &str) -> Hand {
    let src = Source::from_text("<test>", format!("[op]\nkind = \"hand\"\n{text}\n"));
    Hand::load(&src, &["op".into()]).expect("valid hand")
}

/// Runs the loop as the runtime does in lockstep (the command computed from
/// one sample acts over the next period) with the desired force a function of
/// the load position; returns (time, load position, load velocity, spring force).
fn closed_loop(
    p: &MrSeaProfile,
    h: Hand,
    seconds: f64,
    kv: Option<f64>,
) -> Vec<(f64, f64, f64, f64)> {
    let mut plant = Plant::new(p.clone(), h);
    let mut sensors = Sensors::new(p, DT);
    let c = MrSeaController::new(p);
    let mut cmd = None;
    let mut out = Vec::new();
    for i in 0..(seconds / DT) as usize {
        plant.step(cmd, DT);
        let r = sensors.read(plant.mechanics(), plant.hand_force());
        let desired = kv.map_or(0.0, |k| -k * r.load_position);
        cmd = c.step(r.spring_force, desired, kv);
        out.push((
            i as f64 * DT,
            r.load_position,
            r.load_velocity,
            r.spring_force,
        ));
    }
    out
}

#[test]
fn the_speed_map_has_the_papers_dead_band_linear_region_and_ceiling() {
    let p = profile();
    let plant = Plant::new(p.clone(), hand("pattern = \"rest\"\nduration_s = 1"));
    // The paper's points of w = 49.25 v - 6.62 (Fig. 4), by hand: 75 rpm is
    // asked with 81.62 / 49.25 = 1.6573 V; 1 V regulates 42.63 rpm, 2 V
    // 91.88 rpm, 3.33 V 157.38 rpm.
    assert!((plant.volts_for_rpm(75.0) - 1.6573).abs() < 1e-4);
    for (volts, rpm) in [(1.0, 42.63), (2.0, 91.88), (3.33, 157.3825)] {
        assert!((plant.rpm_at_volts(volts) - rpm).abs() < 1e-9, "{volts} V");
    }
    // Below the linear region's 0.15 V nothing lower is asked for; the
    // slowest regulated speed is 14 rpm, the fastest 170 rpm (eq. 4).
    assert_eq!(plant.volts_for_rpm(0.0), 0.15);
    assert_eq!(plant.rpm_at_volts(0.15), 14.0);
    assert_eq!(plant.rpm_at_volts(5.0), 170.0);
    // (In the linear region the regulated speed is the one asked for by
    // construction, volts_for_rpm inverting rpm_at_volts: the hand-computed
    // points above are the map's check, not a round trip through it.) Both
    // directions alike:
    assert_eq!(plant.regulated_rpm(-75.0), -plant.regulated_rpm(75.0));
    // The controller regulates nothing below 14 rpm: smaller commands run at
    // 14 rpm (eq. 4).
    assert_eq!(plant.regulated_rpm(3.0), 14.0);
    assert_eq!(plant.regulated_rpm(-3.0), -14.0);
    // Saturation at 170 rpm.
    assert_eq!(plant.regulated_rpm(400.0), 170.0);
    assert_eq!(plant.regulated_rpm(0.0), 0.0);
}

#[test]
fn powered_off_the_motor_holds_and_the_springs_alone_meet_the_hand() {
    // A steady 5 N push with the motor off: the cable does not move (the USM
    // is not backdrivable) and the slider settles where the springs carry
    // the push less the bearing's friction: x = (F - f) / k_S for some
    // friction f within the breakaway.
    let p = profile();
    let mut plant = Plant::new(
        p.clone(),
        hand("pattern = \"step-release\"\nforce_n = 5\nrelease_s = 10\nduration_s = 10"),
    );
    for _ in 0..2000 {
        plant.step(None, DT);
    }
    let m = plant.mechanics();
    assert_eq!(m.motor_position, 0.0);
    let ks = p.spring.stiffness_n_per_m.get();
    let friction = 5.0 - ks * m.load_position;
    assert!(
        friction.abs() <= p.slider.static_friction_n.get() + 1e-9,
        "{friction}"
    );
    assert!(m.load_velocity.abs() < 1e-9);
}

#[test]
fn zero_force_mode_renders_the_damper_of_eq_7() {
    // The hand drives the slider back and forth at 3 cm/s (low-speed regime:
    // the loop is fast against the motion). Cruising, the springs resist with
    // v / k_pf + the dead-zone (the motor runs at k_pf (F - dz)).
    let p = profile();
    let kpf = p.controller.zero_force_kpf_m_per_ns.get();
    let dz = p.controller.dead_zone_n.get();
    let v = 0.03;
    let h = hand(&format!(
        "pattern = \"constant-speed\"\nduration_s = 6\npeak_speed_m_s = {v}\namplitude_m = 0.012\nstiffness_n_per_m = 5000"
    ));
    let trace = closed_loop(&p, h, 6.0, None);
    let vel: Vec<f64> = trace.iter().map(|r| r.2).collect();
    let force: Vec<f64> = trace.iter().map(|r| r.3).collect();
    // Mean |F_S| over the cruising samples.
    let cruise: Vec<f64> = (1000..vel.len() - 10)
        .filter(|&i| {
            (vel[i].abs() - v).abs() < 0.05 * v && ((vel[i + 10] - vel[i - 10]) / 0.02).abs() < 0.5
        })
        .map(|i| force[i].abs())
        .collect();
    assert!(cruise.len() > 1000, "{} cruising samples", cruise.len());
    let mean = cruise.iter().sum::<f64>() / cruise.len() as f64;
    let expected = v / kpf + dz;
    assert!(
        (mean / expected - 1.0).abs() < 0.1,
        "mean |F_S| {mean:.3} N, eq. 7 gives {expected:.3} N"
    );
}

#[test]
fn stiffness_mode_renders_the_spring_of_eq_9_at_low_frequency() {
    // A slow push and hold: F_S settles at -k_V x_L to within the dead-zone.
    let p = profile();
    let dz = p.controller.dead_zone_n.get();
    for kv in [385.0, 1925.0, 4812.5] {
        let h = hand(
            "pattern = \"step-release\"\nforce_n = 3\nrelease_s = 10\nduration_s = 3\ndamping_ns_per_m = 6",
        );
        let trace = closed_loop(&p, h, 3.0, Some(kv));
        let (_, x, v, f) = *trace.last().expect("samples");
        assert!(v.abs() < 1e-3, "settled (v = {v})");
        assert!(
            (f + kv * x).abs() <= dz + 1e-6,
            "k_V {kv}: F_S {f:.3} N against -k_V x = {:.3} N",
            -kv * x
        );
    }
}

#[test]
fn the_gain_schedule_is_the_papers_line() {
    let p = profile();
    let ks = p.spring.stiffness_n_per_m.get();
    let at = |r: f64| p.kpf(Some(r * ks));
    assert!((at(0.1) - 0.08).abs() < 1e-12);
    assert!((at(0.9) - 0.04).abs() < 1e-12);
    assert!((at(0.5) - 0.06).abs() < 1e-12);
    // Never above the low-stiffness gain, on along the line above 0.9 k_S.
    assert!((at(0.01) - 0.08).abs() < 1e-12);
    assert!((at(1.25) - 0.0225).abs() < 1e-12);
    assert_eq!(at(5.0), p.controller.kpf_min_m_per_ns.get());
    assert_eq!(p.kpf(None), 0.12);
    let mut fixed = p.clone();
    fixed.controller.gain_scheduling = false;
    assert_eq!(fixed.kpf(Some(0.1 * ks)), 0.04);
}

/// The velocity loop's bandwidth as the paper measured it (Sec. III-A.1,
/// Fig. 5e): a symmetric Schroeder multisine of desired speed, flat from
/// 0.24 to 20 Hz, at a given peak; ω_des to ω by Welch; the first frequency
/// where the gain falls 3 dB.
fn loop_bandwidth_under_multisine(p: &MrSeaProfile, peak_rpm: f64) -> f64 {
    use tonus_control::spectral::Welch;
    let n = 4096;
    let df = 1.0 / (n as f64 * DT);
    let k_max = (20.0 / df) as usize;
    // Schroeder phases: φ_k = −π k (k − 1) / K.
    let raw: Vec<f64> = (0..n)
        .map(|i| {
            let t = i as f64 * DT;
            (1..=k_max)
                .map(|k| {
                    let ph = -core::f64::consts::PI * (k * (k - 1)) as f64 / k_max as f64;
                    (core::f64::consts::TAU * k as f64 * df * t + ph).cos()
                })
                .sum::<f64>()
        })
        .collect();
    let peak = raw.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let mut plant = Plant::new(p.clone(), hand("pattern = \"rest\"\nduration_s = 40"));
    let r = p.motor.pulley_radius_m.get();
    let rpm_per_m_s = 60.0 / (core::f64::consts::TAU * r);
    let (mut des, mut got) = (Vec::new(), Vec::new());
    for period in 0..8 {
        for v in &raw {
            let rpm = v / peak * peak_rpm;
            plant.step(Some(rpm / rpm_per_m_s), DT);
            if period > 0 {
                des.push(plant.regulated_rpm(rpm));
                got.push(plant.mechanics().motor_rpm);
            }
        }
    }
    let w = Welch::new(&des, &got, 1.0 / DT, n);
    let h = w.transfer();
    let g0 = h[1].norm();
    (1..h.len())
        .find(|&k| h[k].norm() < g0 / 2f64.sqrt())
        .map_or(f64::INFINITY, |k| w.freqs_hz[k])
}

/// Fig. 5e: the compensated loop's bandwidth is 15 Hz for signals peaking
/// from 14 to 75 rpm and 3.5 Hz for signals peaking above 125 rpm. With the
/// regime following the signal's amplitude (its peak, released over 1 s) the
/// model measures so; with the profile's instantaneous weighting (0 s), a
/// 150 rpm multisine, mostly far slower, runs near 12 Hz: the trade the
/// profile documents.
#[test]
fn the_compensated_loop_has_fig_5e_bandwidth_when_the_amplitude_picks_the_regime() {
    let mut p = profile();
    for peak in [40.0, 75.0] {
        let bw = loop_bandwidth_under_multisine(&p, peak);
        assert!((bw / 15.0 - 1.0).abs() < 0.1, "{peak} rpm peak: {bw} Hz");
    }
    let instantaneous = loop_bandwidth_under_multisine(&p, 150.0);
    assert!(
        instantaneous > 9.0,
        "instantaneous weighting: {instantaneous} Hz"
    );
    p.motor.amplitude_release_s = tonus_config::NonNegative::literal(1.0);
    for peak in [40.0, 75.0] {
        let bw = loop_bandwidth_under_multisine(&p, peak);
        assert!((bw / 15.0 - 1.0).abs() < 0.1, "{peak} rpm peak: {bw} Hz");
    }
    for peak in [150.0, 170.0] {
        let bw = loop_bandwidth_under_multisine(&p, peak);
        assert!((bw / 3.5 - 1.0).abs() < 0.15, "{peak} rpm peak: {bw} Hz");
    }
}
