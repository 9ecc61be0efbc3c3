//! `assistance`: rhythmic movement assistance with an adaptive oscillator
//! (eqs. 1-9 of the elbow-assistance paper).
//!
//! An adaptive phase oscillator locks onto the joint angle and learns its
//! frequency ω, offset α₀ and amplitude α₁ (eqs. 1-4, ν = 20, η = 5); from it
//! come estimates of the angle, velocity and acceleration (eqs. 3, 5, 6). An
//! inverse model of the forearm, eq. (8), turns them into the total torque the
//! movement needs, and the behaviour gives back the fraction κ of it (eq. 9):
//! the torque on the person, along the angle (it assists, it does not resist).
//!
//! The model's parameters come from the participant's body mass and forearm
//! length by the anthropometric tables of Sec. II-D (m = 0.022 M,
//! l = 0.682 L, I = m (0.827 L)², b from the damping ratio), each with an
//! error in percent (eq. 13): the sensitivity study's conditions are the
//! `condition` choice.
//!
//! The oscillator is integrated in fixed sub-steps within each behaviour step
//! (15 by default: 1 ms steps at the paper's 15 ms rate) with the measured
//! angle held: one Euler step per 15 ms moves the phase by up to ν |F| 15 ms
//! (0.3 rad at F = 1 rad) at once, and at low frequencies it learns a biased
//! frequency (2 % at 0.6 Hz here).

#![warn(missing_docs)]

use tonus_plugin::{
    Activity, Behaviour, Choice, ChoiceOption, Descriptor, Input, Output, Param, ParamValues,
    Setting, export_behaviour,
};

pub use tonus_models::{G, Oscillator, forearm};

/// The behaviour.
pub struct Assistance {
    kappa: f64,
    inertia: f64,
    damping: f64,
    mass_length: f64,
    substeps: u32,
    oscillator: Oscillator,
    omega0: f64,
}

impl Assistance {
    /// The oscillator (for diagnostics and tests).
    pub fn oscillator(&self) -> &Oscillator {
        &self.oscillator
    }
}

const fn condition(name: &'static core::ffi::CStr, settings: &'static [Setting]) -> ChoiceOption {
    ChoiceOption::new(name, settings)
}

const NO_ERROR: &[Setting] = &[
    Setting::new(c"length_error_pct", 0.0),
    Setting::new(c"inertia_error_pct", 0.0),
    Setting::new(c"damping_error_pct", 0.0),
];

/// Sec. II-F's seven conditions.
const CONDITIONS: &[ChoiceOption] = &[
    condition(c"none", NO_ERROR),
    condition(
        c"l-",
        &[
            Setting::new(c"length_error_pct", -50.0),
            Setting::new(c"inertia_error_pct", 0.0),
            Setting::new(c"damping_error_pct", 0.0),
        ],
    ),
    condition(
        c"l+",
        &[
            Setting::new(c"length_error_pct", 50.0),
            Setting::new(c"inertia_error_pct", 0.0),
            Setting::new(c"damping_error_pct", 0.0),
        ],
    ),
    condition(
        c"I-",
        &[
            Setting::new(c"length_error_pct", 0.0),
            Setting::new(c"inertia_error_pct", -20.0),
            Setting::new(c"damping_error_pct", 0.0),
        ],
    ),
    condition(
        c"I+",
        &[
            Setting::new(c"length_error_pct", 0.0),
            Setting::new(c"inertia_error_pct", 20.0),
            Setting::new(c"damping_error_pct", 0.0),
        ],
    ),
    condition(
        c"b-",
        &[
            Setting::new(c"length_error_pct", 0.0),
            Setting::new(c"inertia_error_pct", 0.0),
            Setting::new(c"damping_error_pct", -100.0),
        ],
    ),
    condition(
        c"b+",
        &[
            Setting::new(c"length_error_pct", 0.0),
            Setting::new(c"inertia_error_pct", 0.0),
            Setting::new(c"damping_error_pct", 100.0),
        ],
    ),
];

const PARAMS: &[Param] = &[
    Param::new(
        c"kappa",
        c"1",
        0.0,
        1.0,
        1.0 / 3.0,
        c"level of assistance: the fraction of the estimated torque given back (eq. 9)",
    ),
    Param::new(
        c"body_mass_kg",
        c"kg",
        20.0,
        250.0,
        75.0,
        c"the participant's body mass M (Sec. II-D)",
    ),
    Param::new(
        c"forearm_length_m",
        c"m",
        0.1,
        0.5,
        0.27,
        c"the participant's forearm length L (Sec. II-D)",
    ),
    Param::new(
        c"damping_ratio",
        c"1",
        0.0,
        2.0,
        0.1,
        c"damping ratio of the forearm model (Sec. II-D: 0.1)",
    ),
    Param::new(
        c"length_error_pct",
        c"%",
        -100.0,
        300.0,
        0.0,
        c"error e_l of the equivalent length (eq. 13)",
    ),
    Param::new(
        c"inertia_error_pct",
        c"%",
        -100.0,
        300.0,
        0.0,
        c"error e_I of the inertia (eq. 13)",
    ),
    Param::new(
        c"damping_error_pct",
        c"%",
        -100.0,
        300.0,
        0.0,
        c"error e_b of the damping (eq. 13)",
    ),
    Param::new(
        c"nu",
        c"1/rad",
        0.0,
        1000.0,
        20.0,
        c"learning parameter of the phase (eqs. 1-2)",
    ),
    Param::new(
        c"eta",
        c"1/s",
        0.0,
        1000.0,
        5.0,
        c"integrator gain of offset and amplitude (eq. 4)",
    ),
    Param::new(
        c"initial_frequency_hz",
        c"Hz",
        0.05,
        10.0,
        1.0,
        c"the oscillator's frequency before it learns",
    ),
    Param::new(
        c"substeps",
        c"1",
        1.0,
        1000.0,
        15.0,
        c"oscillator integration steps per behaviour step",
    ),
];

impl Behaviour for Assistance {
    const DESCRIPTOR: Descriptor = Descriptor {
        name: c"assistance",
        version: c"1.0.0",
        description: c"Rhythmic assistance: an adaptive oscillator and an inverse forearm model give back kappa of the torque",
        params: PARAMS,
        choices: &[Choice::new(c"condition", c"model error of Sec. II-F: none, l-, l+, I-, I+, b-, b+", CONDITIONS, 0)],
        activity: Activity::Active,
    };

    fn create(p: &ParamValues) -> Result<Self, String> {
        let substeps = p.get("substeps")?;
        if substeps.fract() != 0.0 {
            return Err(format!(
                "substeps must be a whole number of steps (got {substeps})"
            ));
        }
        let (m, l, i, b) = forearm(
            p.get("body_mass_kg")?,
            p.get("forearm_length_m")?,
            p.get("damping_ratio")?,
        );
        let e = |k: &str| p.get(k).map(|v| 1.0 + v / 100.0);
        let omega0 = core::f64::consts::TAU * p.get("initial_frequency_hz")?;
        Ok(Self {
            kappa: p.get("kappa")?,
            // eq. (13): Î = (1 + e_I) I, b̂ = (1 + e_b) b, l̂ = (1 + e_l) l.
            inertia: e("inertia_error_pct")? * i,
            damping: e("damping_error_pct")? * b,
            mass_length: m * e("length_error_pct")? * l,
            substeps: substeps as u32,
            oscillator: Oscillator::new(omega0, p.get("nu")?, p.get("eta")?),
            omega0,
        })
    }

    fn step(&mut self, input: &Input, output: &mut Output) {
        if input.joint_count() == 0 {
            return;
        }
        self.oscillator
            .step(input.joint[0].position, input.dt_s, self.substeps);
        let (th, thd, thdd) = self.oscillator.estimates();
        // eq. (8), then eq. (9).
        let total = self.inertia * thdd + self.damping * thd + self.mass_length * G * th;
        output.torque[0] = self.kappa * total;
    }

    fn reset(&mut self) {
        self.oscillator = Oscillator::new(self.omega0, self.oscillator.nu, self.oscillator.eta);
    }
}

export_behaviour!(Assistance);

#[cfg(test)]
mod tests {
    use super::*;
    use tonus_plugin::{Value, instantiate};

    #[test]
    fn with_a_locked_oscillator_it_gives_back_kappa_of_the_inverse_model() {
        let mut a = instantiate::<Assistance>(&[
            ("kappa", Value::Number(0.5)),
            ("condition", Value::Text("l+".into())),
        ])
        .unwrap();
        let (m, l, i, b) = forearm(75.0, 0.27, 0.1);
        let (freq, amp, dt) = (0.95, 0.4, 0.015);
        let w = core::f64::consts::TAU * freq;
        let mut input = Input {
            joints: 1,
            dt_s: dt,
            ..Input::default()
        };
        let mut out = Output::default();
        for k in 0..(60.0 / dt) as usize {
            input.joint[0].position = amp * (w * k as f64 * dt).sin();
            a.step(&input, &mut out);
        }
        let (th, thd, thdd) = a.oscillator().estimates();
        let expected = 0.5 * (i * thdd + b * thd + m * 1.5 * l * G * th);
        assert!((out.torque[0] - expected).abs() < 1e-12);
        // With the oscillator locked, that is eq. (8) on the true motion.
        let t = 60.0;
        let truth = 0.5
            * (i * -amp * w * w * (w * t).sin()
                + b * amp * w * (w * t).cos()
                + m * 1.5 * l * G * amp * (w * t).sin());
        assert!(
            (out.torque[0] - truth).abs() < 0.1 * 0.5 * m * 1.5 * l * G * amp,
            "{} vs {truth}",
            out.torque[0]
        );
    }

    #[test]
    fn kappa_zero_only_watches() {
        let mut a = instantiate::<Assistance>(&[("kappa", Value::Number(0.0))]).unwrap();
        let mut input = Input {
            joints: 1,
            dt_s: 0.015,
            ..Input::default()
        };
        let mut out = Output::default();
        for k in 0..2000 {
            input.joint[0].position = 0.4 * (6.0 * k as f64 * 0.015).sin();
            a.step(&input, &mut out);
            assert_eq!(out.torque[0], 0.0);
        }
        assert!((a.oscillator().omega - 6.0).abs() < 0.06);
    }
}
