//! `cogwheel`: cogwheel rigidity, eq. (2) of the task-trainer paper.
//!
//! The lead-pipe resistance of eq. (1) turned on and off by a rectified sine,
//! τ = −τ_avg tanh(θ' / ω_thresh) |sin(ω t)|, then smoothed by an exponential
//! moving average (Sec. II-B-2).
//!
//! Units as read: the paper's ω = 6 Hz is the cogwheel frequency, the number of
//! catches per second clinicians feel (6-9 Hz in the literature). |sin(ω t)|
//! repeats every half period of the sine, so ω = π f gives f catches per
//! second; with ω = 2π f the resistance would pulse at 12 Hz and hold no 6 Hz
//! content at all. τ_avg in N·m and ω_thresh in deg/s as in Table II. The
//! moving average's time constant is not published: 10 ms keeps the 6 Hz pulses
//! (their period is 167 ms) and rounds the rectifier's cusps.

#![warn(missing_docs)]

use tonus_models::rigidity::{RIGIDITY_PARAMS, UPDRS_CHOICE, lead_pipe_torque};
use tonus_plugin::{
    Activity, Behaviour, Descriptor, Input, MAX_JOINTS, Output, Param, ParamValues,
    export_behaviour,
};

/// Cogwheel rigidity on every joint it is given.
pub struct Cogwheel {
    flexion_nm: f64,
    extension_nm: f64,
    threshold_rad_s: f64,
    frequency_hz: f64,
    time_constant_s: f64,
    smoothed: [f64; MAX_JOINTS],
}

const PARAMS: [Param; 5] = [
    RIGIDITY_PARAMS[0],
    RIGIDITY_PARAMS[1],
    RIGIDITY_PARAMS[2],
    Param::new(
        c"cogwheel_hz",
        c"Hz",
        0.5,
        20.0,
        6.0,
        c"Catches per second (Table II: 6 Hz)",
    ),
    Param::new(
        c"smoothing_s",
        c"s",
        0.0,
        0.1,
        0.01,
        c"Time constant of the moving average (assumed)",
    ),
];

impl Behaviour for Cogwheel {
    const DESCRIPTOR: Descriptor = Descriptor {
        name: c"cogwheel",
        version: c"1.0.0",
        description: c"Cogwheel rigidity, UPDRS 1-3, 6 Hz (eq. 2, Table II)",
        params: &PARAMS,
        choices: &[UPDRS_CHOICE],
        activity: Activity::Passive,
    };

    fn create(p: &ParamValues) -> Result<Self, String> {
        Ok(Self {
            flexion_nm: p.get("tau_avg_flexion_nm")?,
            extension_nm: p.get("tau_avg_extension_nm")?,
            threshold_rad_s: p.get("w_thresh_deg_s")?.to_radians(),
            frequency_hz: p.get("cogwheel_hz")?,
            time_constant_s: p.get("smoothing_s")?,
            smoothed: [0.0; MAX_JOINTS],
        })
    }

    fn step(&mut self, input: &Input, output: &mut Output) {
        let gate = (core::f64::consts::PI * self.frequency_hz * input.time_s)
            .sin()
            .abs();
        let alpha = if self.time_constant_s > 0.0 {
            1.0 - (-input.dt_s / self.time_constant_s).exp()
        } else {
            1.0
        };
        for i in 0..input.joint_count() {
            let w = input.joint[i].velocity;
            let raw = lead_pipe_torque(self.flexion_nm, self.extension_nm, self.threshold_rad_s, w)
                * gate;
            self.smoothed[i] += alpha * (raw - self.smoothed[i]);
            output.torque[i] = self.smoothed[i];
        }
    }

    fn reset(&mut self) {
        self.smoothed = [0.0; MAX_JOINTS];
    }
}

export_behaviour!(Cogwheel);

#[cfg(test)]
mod tests {
    use super::*;

    fn cogwheel(level: usize) -> Cogwheel {
        let score = ["1", "2", "3"][level];
        tonus_plugin::instantiate::<Cogwheel>(&[("updrs", tonus_plugin::Value::Text(score.into()))])
            .unwrap()
    }

    /// |DFT| of `x` at `f` Hz for sample period `dt`.
    fn dft(x: &[f64], f: f64, dt: f64) -> f64 {
        let (mut re, mut im) = (0.0, 0.0);
        for (k, v) in x.iter().enumerate() {
            let ph = 2.0 * core::f64::consts::PI * f * k as f64 * dt;
            re += v * ph.cos();
            im -= v * ph.sin();
        }
        (re * re + im * im).sqrt() / x.len() as f64
    }

    #[test]
    fn resistance_pulses_at_six_hertz() {
        // A steady stretch: 100 deg/s for 2 s at 1 kHz.
        let mut c = cogwheel(1);
        let dt = 1e-3;
        let mut torque = Vec::new();
        for k in 0..2000 {
            let mut input = Input {
                joints: 1,
                dt_s: dt,
                time_s: k as f64 * dt,
                ..Input::default()
            };
            input.joint[0].velocity = 100f64.to_radians();
            let mut out = Output::default();
            c.step(&input, &mut out);
            torque.push(out.torque[0]);
        }
        let mean = torque.iter().sum::<f64>() / torque.len() as f64;
        let ac: Vec<f64> = torque.iter().map(|t| t - mean).collect();
        // The strongest component between 1 and 30 Hz is 6 Hz.
        let (best, _) = (10..=300)
            .map(|i| i as f64 * 0.1)
            .map(|f| (f, dft(&ac, f, dt)))
            .fold((0.0, 0.0), |b, x| if x.1 > b.1 { x } else { b });
        assert!(
            (best - 6.0).abs() < 0.15,
            "strongest component at {best} Hz"
        );
        assert!(dft(&ac, 6.0, dt) > 5.0 * dft(&ac, 12.0, dt).max(dft(&ac, 3.0, dt)));
        // Mean of |sin| is 2/π of the lead-pipe level (extension, UPDRS 2: 2.5 N·m).
        let level = 2.5 * (100f64 / 66.0).tanh();
        assert!(
            (mean + level * 2.0 / core::f64::consts::PI).abs() < 0.03 * level,
            "mean {mean}"
        );
    }

    #[test]
    fn smoothing_limits_the_rate_of_change() {
        let mut c = cogwheel(2);
        let dt = 1e-3;
        let mut prev = 0.0;
        let mut worst: f64 = 0.0;
        for k in 0..1000 {
            let mut input = Input {
                joints: 1,
                dt_s: dt,
                time_s: k as f64 * dt,
                ..Input::default()
            };
            input.joint[0].velocity = -2.0;
            let mut out = Output::default();
            c.step(&input, &mut out);
            worst = worst.max((out.torque[0] - prev).abs());
            prev = out.torque[0];
        }
        // The raw gate can jump by its level·sin step; the EMA keeps a step
        // at most alpha of the level: 2.6 N·m x (1 - e^-0.1) = 0.25 N·m.
        assert!(worst <= 2.6 * (1.0 - (-0.1f64).exp()) + 1e-9, "{worst}");
    }
}
