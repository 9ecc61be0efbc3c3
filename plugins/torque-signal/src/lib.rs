//! `torque-signal`: a test torque on every joint it is given, to characterize
//! a torque loop (the NESM-gamma paper's Sec. III-B): `base_nm` until
//! `step_at_s`, then `step_nm`; plus, when `chirp_amplitude_nm` > 0, a
//! logarithmic chirp from `chirp_start_hz` to `chirp_end_hz` over
//! `chirp_duration_s`, starting at `chirp_at_s` (zero before and after).

#![warn(missing_docs)]

use tonus_plugin::{
    Activity, Behaviour, Descriptor, Input, Output, Param, ParamValues, export_behaviour,
};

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
        activity: Activity::Active,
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
        // A logarithmic chirp's frequency is f0 (f1/f0)^(t/T). Measured on
        // the output: two successive zero crossings around t are half a
        // period apart, at the frequency of their midpoint.
        let s = signal(1.0);
        let k: f64 = 10.0 / 0.01;
        for t in [45.0, 55.0, 59.0] {
            let x = |tc: f64| s.at(1.0 + tc) - 5.0;
            let h = 1e-6;
            let mut crossings = Vec::new();
            let mut tc = t;
            while crossings.len() < 2 {
                if x(tc) == 0.0 || x(tc).signum() != x(tc + h).signum() {
                    crossings.push(tc);
                    tc += 10.0 * h;
                }
                tc += h;
            }
            let (a, b) = (crossings[0], crossings[1]);
            let measured = 0.5 / (b - a);
            let want = 0.01 * k.powf(0.5 * (a + b) / 60.0);
            assert!(
                (measured / want - 1.0).abs() < 5e-3,
                "at {t} s: {measured} Hz vs {want}"
            );
        }
        // Within its amplitude about the level, and gone after its duration.
        assert!((s.at(30.0) - 5.0).abs() <= 1.0);
        assert_eq!(s.at(62.0), 5.0);
    }
}
