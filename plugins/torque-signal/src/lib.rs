//! `torque-signal`: a test torque on every joint it is given, to characterize
//! a torque loop (the NESM-gamma paper's Sec. III-B): `base_nm` until
//! `step_at_s`, then `step_nm`; plus, when `chirp_amplitude_nm` > 0, a
//! logarithmic chirp from `chirp_start_hz` to `chirp_end_hz` over
//! `chirp_duration_s`, starting at `chirp_at_s` (zero before and after).

use tonus_plugin::{Behaviour, Descriptor, Input, Output, Param, ParamValues, export_behaviour};

/// Step plus chirp.
pub struct TorqueSignal {
    base: f64,
    step: f64,
    step_at: f64,
    amplitude: f64,
    f0: f64,
    f1: f64,
    duration: f64,
    chirp_at: f64,
}

impl TorqueSignal {
    /// The torque at `t` s.
    pub fn at(&self, t: f64) -> f64 {
        let level = if t >= self.step_at {
            self.step
        } else {
            self.base
        };
        let tc = t - self.chirp_at;
        let chirp = if self.amplitude > 0.0 && tc >= 0.0 && tc <= self.duration {
            // φ(t) = 2π f0 T / ln(k) (k^(t/T) − 1), k = f1 / f0: the frequency
            // f0 k^(t/T) rises by the same ratio every second.
            let k = self.f1 / self.f0;
            let phase = core::f64::consts::TAU * self.f0 * self.duration / k.ln()
                * (k.powf(tc / self.duration) - 1.0);
            self.amplitude * phase.sin()
        } else {
            0.0
        };
        level + chirp
    }
}

impl Behaviour for TorqueSignal {
    const DESCRIPTOR: Descriptor = Descriptor {
        name: c"torque-signal",
        version: c"1.0.0",
        description:
            c"Test torques for characterizing a torque loop: a step and a logarithmic chirp",
        params: &[
            Param::new(
                c"base_nm",
                c"N·m",
                -100.0,
                100.0,
                0.0,
                c"torque before the step",
            ),
            Param::new(
                c"step_nm",
                c"N·m",
                -100.0,
                100.0,
                0.0,
                c"torque from the step on",
            ),
            Param::new(c"step_at_s", c"s", 0.0, 1e5, 0.5, c"when the step comes"),
            Param::new(
                c"chirp_amplitude_nm",
                c"N·m",
                0.0,
                100.0,
                0.0,
                c"chirp amplitude; 0: no chirp",
            ),
            Param::new(
                c"chirp_start_hz",
                c"Hz",
                1e-4,
                1e3,
                0.01,
                c"chirp's first frequency",
            ),
            Param::new(
                c"chirp_end_hz",
                c"Hz",
                1e-4,
                1e3,
                10.0,
                c"chirp's last frequency",
            ),
            Param::new(c"chirp_duration_s", c"s", 0.1, 1e5, 60.0, c"chirp's length"),
            Param::new(c"chirp_at_s", c"s", 0.0, 1e5, 1.0, c"when the chirp starts"),
        ],
        choices: &[],
    };

    fn create(p: &ParamValues) -> Result<Self, String> {
        let s = Self {
            base: p.get("base_nm")?,
            step: p.get("step_nm")?,
            step_at: p.get("step_at_s")?,
            amplitude: p.get("chirp_amplitude_nm")?,
            f0: p.get("chirp_start_hz")?,
            f1: p.get("chirp_end_hz")?,
            duration: p.get("chirp_duration_s")?,
            chirp_at: p.get("chirp_at_s")?,
        };
        if s.f1 <= s.f0 {
            return Err("chirp_end_hz must be above chirp_start_hz".into());
        }
        Ok(s)
    }

    fn step(&mut self, input: &Input, output: &mut Output) {
        let tau = self.at(input.time_s);
        for i in 0..input.joint_count() {
            output.torque[i] = tau;
        }
    }

    fn reset(&mut self) {}
}

export_behaviour!(TorqueSignal);

#[cfg(test)]
mod tests {
    use super::*;

    fn signal(amplitude: f64) -> TorqueSignal {
        TorqueSignal {
            base: 2.0,
            step: 5.0,
            step_at: 0.5,
            amplitude,
            f0: 0.01,
            f1: 10.0,
            duration: 60.0,
            chirp_at: 1.0,
        }
    }

    #[test]
    fn a_step_from_base_to_level() {
        let s = signal(0.0);
        assert_eq!(s.at(0.49), 2.0);
        assert_eq!(s.at(0.5), 5.0);
        assert_eq!(s.at(100.0), 5.0);
    }

    #[test]
    fn the_chirp_frequency_rises_geometrically() {
        let s = signal(1.0);
        // Instantaneous frequency by the phase's slope: f0 k^(t/T).
        let k: f64 = 1000.0;
        for t in [0.0, 20.0, 40.0, 59.0] {
            let ph =
                |tc: f64| core::f64::consts::TAU * 0.01 * 60.0 / k.ln() * (k.powf(tc / 60.0) - 1.0);
            let f = (ph(t + 1e-4) - ph(t)) / 1e-4 / core::f64::consts::TAU;
            let want = 0.01 * k.powf(t / 60.0);
            assert!((f / want - 1.0).abs() < 1e-3, "{f} vs {want}");
        }
        assert!(s.at(30.0) - 5.0 <= 1.0 && s.at(30.0) - 5.0 >= -1.0);
        assert_eq!(s.at(62.0), 5.0);
    }
}
