//! The simulated participant: a forearm hanging from the elbow (Sec. II-D)
//! and the person who swings it.
//!
//! The person keeps the amplitude the markers ask for and leaves the
//! frequency free. They push with the motion: the drive torque is their
//! velocity, as they sensed it a reflex delay ago, times a gain they raise
//! when the swing is too small and lower when it is too big. Pushing with the
//! velocity is the least effort for a swing (all of the torque does work), so
//! the coupled system — forearm, pendulum and whatever the assistance adds —
//! oscillates by itself near its own resonance: no frequency is prescribed.
//! The delay matters: without it the swing settles at the undamped natural
//! frequency of what the person feels, whatever its damping; with it the
//! frequency sits a little lower, the more so the more damping is felt, as the
//! paper's resonance frequency (eq. 11) does.

use serde::Deserialize;
use tonus_config::{ConfigError, Key, NonNegative, Positive, Source};
pub use tonus_models::{G, forearm};

/// `[trainer.operator]` with `kind = "participant"`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParticipantSpec {
    /// `"participant"`.
    pub kind: String,
    /// Body mass M.
    #[serde(default = "d_mass")]
    pub body_mass_kg: Positive,
    /// Forearm length L.
    #[serde(default = "d_length")]
    pub forearm_length_m: Positive,
    /// Damping ratio of the forearm (Sec. II-D: 0.1).
    #[serde(default = "d_zeta")]
    pub damping_ratio: NonNegative,
    /// The amplitude the markers ask for.
    #[serde(default = "d_amp")]
    pub amplitude_deg: Positive,
    /// How late the person senses their velocity.
    #[serde(default = "d_delay")]
    pub reflex_delay_s: NonNegative,
    /// Proportional gain from amplitude error to drive gain.
    #[serde(default = "d_kp")]
    pub drive_gain_nms_per_rad2: NonNegative,
    /// Integral gain from amplitude error to drive gain.
    #[serde(default = "d_ki")]
    pub drive_integral_nms_per_rad2_s: NonNegative,
    /// Where the forearm starts.
    #[serde(default = "d_start")]
    pub start_angle_deg: f64,
    /// How long the person swings.
    pub duration_s: Positive,
}

fn d_mass() -> Positive {
    Positive::literal(75.0)
}
fn d_length() -> Positive {
    Positive::literal(0.27)
}
fn d_zeta() -> NonNegative {
    NonNegative::literal(0.1)
}
fn d_amp() -> Positive {
    // Assumed: the paper's markers are not given; 25 deg is a comfortable swing.
    Positive::literal(25.0)
}
fn d_delay() -> NonNegative {
    // Assumed: a short-latency reflex loop.
    NonNegative::literal(0.05)
}
fn d_kp() -> NonNegative {
    NonNegative::literal(2.5)
}
fn d_ki() -> NonNegative {
    NonNegative::literal(1.0)
}
fn d_start() -> f64 {
    3.0
}

#[derive(Deserialize)]
struct KindOnly {
    kind: String,
}

/// The forearm and the person, SI.
#[derive(Debug, Clone)]
pub struct Participant {
    /// Forearm mass m = 0.022 M, kg.
    pub mass: f64,
    /// Equivalent length l = 0.682 L, m.
    pub length: f64,
    /// Inertia I = m (0.827 L)², kg·m².
    pub inertia: f64,
    /// Damping b from the damping ratio, N·m·s/rad.
    pub damping: f64,
    /// Target amplitude, rad.
    pub amplitude: f64,
    /// Start angle, rad.
    pub start: f64,
    /// Duration, s.
    pub duration_s: f64,
    kp: f64,
    ki: f64,
    gain: f64,
    delay: Vec<f64>,
    head: usize,
    omega: f64,
    prev_angle: f64,
    last_crossing: Option<f64>,
    torque: f64,
}

impl Participant {
    /// Reads `[trainer.operator]` at `at` for a loop period of `dt_s`.
    pub fn load(session: &Source, at: &[Key], dt_s: f64) -> Result<Self, ConfigError> {
        match session.deserialize_at::<KindOnly>(at)? {
            Some(k) if k.kind == "participant" => {}
            Some(k) => {
                let mut p = at.to_vec();
                p.push("kind".into());
                return Err(session.error_at(
                    &p,
                    format!(
                        "unknown operator {:?} for the elbow pendulum; use \"participant\"",
                        k.kind
                    ),
                ));
            }
            None => {
                return Err(session.error_at(
                    at,
                    "the elbow pendulum needs [trainer.operator] kind = \"participant\"",
                ));
            }
        }
        let s: ParticipantSpec = session
            .deserialize_at(at)?
            .ok_or_else(|| session.error_at(at, "missing operator"))?;
        Ok(Self::new(&s, dt_s))
    }

    /// From a spec, for a loop period of `dt_s`.
    pub fn new(s: &ParticipantSpec, dt_s: f64) -> Self {
        let (m, l, i, b) = forearm(
            s.body_mass_kg.get(),
            s.forearm_length_m.get(),
            s.damping_ratio.get(),
        );
        let n = ((s.reflex_delay_s.get() / dt_s).round() as usize).max(1);
        Self {
            mass: m,
            length: l,
            inertia: i,
            damping: b,
            amplitude: s.amplitude_deg.get().to_radians(),
            start: s.start_angle_deg.to_radians(),
            duration_s: s.duration_s.get(),
            kp: s.drive_gain_nms_per_rad2.get(),
            ki: s.drive_integral_nms_per_rad2_s.get(),
            // The person starts relaxed and raises the gain while the swing is too small.
            gain: 0.0,
            delay: vec![0.0; n],
            head: 0,
            omega: (m * G * l / i).sqrt(),
            prev_angle: 0.0,
            last_crossing: None,
            torque: 0.0,
        }
    }

    /// The person's torque on the forearm for the next period, from the
    /// forearm's angle and velocity at time `t_s` (rad, rad/s).
    pub fn step(&mut self, t_s: f64, angle: f64, velocity: f64, dt_s: f64) -> f64 {
        // The person's sense of the rhythm: the period between upward crossings.
        if self.prev_angle < 0.0 && angle >= 0.0 {
            if let Some(t0) = self.last_crossing
                && t_s > t0
            {
                self.omega = core::f64::consts::TAU / (t_s - t0);
            }
            self.last_crossing = Some(t_s);
        }
        self.prev_angle = angle;
        let swing = (angle * angle + (velocity / self.omega).powi(2)).sqrt();
        let error = self.amplitude - swing;
        self.gain += dt_s * self.ki * error;
        // The velocity as sensed a reflex delay ago.
        let sensed = self.delay[self.head];
        self.delay[self.head] = velocity;
        self.head = (self.head + 1) % self.delay.len();
        self.torque = (self.gain + self.kp * error) * sensed;
        self.torque
    }

    /// The last torque, N·m.
    pub fn torque(&self) -> f64 {
        self.torque
    }
}
