//! `spasticity`: Park et al.'s piecewise spasticity model as the task-trainer
//! paper re-tuned it (eqs. 3-6, Table III), for the biceps (resists extension)
//! or the triceps (resists flexion).
//!
//! Phases along one stretch, in the stretch's own angle s (the elbow angle for
//! the biceps; mirrored through the range of motion for the triceps):
//!
//! - pre-catch, eq. (3): τ = b_pre s';
//! - catch, eqs. (4)-(5): when s reaches θ_catch and the average stretch speed
//!   since the stretch began is at least v_L; τ = τ_pre_end + H s'_catch_init
//!   for ΔT_catch = D / s'_pre_avg, then released to the fraction Q;
//! - post-catch, eq. (6): τ = k_post (s − s_post_init) + b_post s' + τ_catch_end,
//!   with τ_catch_end = τ_pre_end + Q H s'_catch_init;
//! - and a bumper k_ROM (s − θ_ROM) + b_ROM s' beyond θ_ROM.
//!
//! A slow stretch (average below v_L when s reaches θ_catch) gives no catch at
//! all; a stretch ends when the arm moves back, and the next one starts over.
//! These are the torques the examiner feels against the stretch; the plugin
//! returns the torque on the limb, their negative in joint coordinates.
//!
//! Units as read (the ambiguity is the paper's): the paper prints the
//! damping-like coefficients (b_pre, b_post, b_ROM, H) in N·m/(deg/s), which at a
//! 100 deg/s stretch gives catch torques of 180-380 N·m; read per rad/s they
//! give 3-7 N·m, the range of the rigidity torques and within the trainer's
//! 25 N·m. The stiffnesses (k_post, k_ROM) are read as printed, per degree:
//! per radian the post-catch rise over 50 deg would be 0.04 N·m, invisible,
//! and the bumper would not stop anything. D is in degrees of travel at the
//! pre-catch average speed (ΔT = D / s'_avg with s' in deg/s): MAS 1 (catch at
//! 110 deg, D = 60 deg) then releases past the end of the ROM, which is what
//! the paper's clinicians reported ("the release was barely felt as it was too
//! late"). The README holds the resulting profile figures.

#![warn(missing_docs)]

use tonus_plugin::{
    Activity, Behaviour, Choice, ChoiceOption, Descriptor, Input, MAX_JOINTS, Output, Param,
    ParamValues, Setting, export_behaviour,
};

const MAS: &[ChoiceOption] = &[
    ChoiceOption::new(
        c"1",
        &[
            Setting::new(c"catch_angle_deg", 110.0),
            Setting::new(c"catch_gain_nms_per_rad", 1.8),
            Setting::new(c"release_fraction", 0.075),
            Setting::new(c"rom_angle_deg", 150.0),
            Setting::new(c"catch_travel_deg", 60.0),
            Setting::new(c"post_stiffness_nm_per_deg", 0.0),
        ],
    ),
    ChoiceOption::new(
        c"1+",
        &[
            Setting::new(c"catch_angle_deg", 80.0),
            Setting::new(c"catch_gain_nms_per_rad", 1.8),
            Setting::new(c"release_fraction", 0.15),
            Setting::new(c"rom_angle_deg", 150.0),
            Setting::new(c"catch_travel_deg", 50.0),
            Setting::new(c"post_stiffness_nm_per_deg", 0.0),
        ],
    ),
    ChoiceOption::new(
        c"2",
        &[
            Setting::new(c"catch_angle_deg", 80.0),
            Setting::new(c"catch_gain_nms_per_rad", 3.0),
            Setting::new(c"release_fraction", 0.4),
            Setting::new(c"rom_angle_deg", 150.0),
            Setting::new(c"catch_travel_deg", 30.0),
            Setting::new(c"post_stiffness_nm_per_deg", 0.05),
        ],
    ),
    ChoiceOption::new(
        c"3",
        &[
            Setting::new(c"catch_angle_deg", 80.0),
            Setting::new(c"catch_gain_nms_per_rad", 3.8),
            Setting::new(c"release_fraction", 0.5),
            Setting::new(c"rom_angle_deg", 130.0),
            Setting::new(c"catch_travel_deg", 25.0),
            Setting::new(c"post_stiffness_nm_per_deg", 0.05),
        ],
    ),
];

const MUSCLE: &[ChoiceOption] = &[
    ChoiceOption::new(c"biceps", &[Setting::new(c"stretch_sign", 1.0)]),
    ChoiceOption::new(c"triceps", &[Setting::new(c"stretch_sign", -1.0)]),
];

/// The parameters, in the order `create` receives them.
pub const PARAMS: [Param; 16] = [
    Param::new(
        c"catch_angle_deg",
        c"deg",
        0.0,
        200.0,
        110.0,
        c"theta_catch: stretch angle of the catch (Table III)",
    ),
    Param::new(
        c"catch_gain_nms_per_rad",
        c"N·m·s/rad",
        0.0,
        20.0,
        1.8,
        c"H: catch torque per stretch speed (Table III)",
    ),
    Param::new(
        c"release_fraction",
        c"1",
        0.0,
        1.0,
        0.075,
        c"Q: fraction of the catch left after the release (Table III)",
    ),
    Param::new(
        c"rom_angle_deg",
        c"deg",
        0.0,
        200.0,
        150.0,
        c"theta_ROM: where the bumper starts (Table III)",
    ),
    Param::new(
        c"catch_travel_deg",
        c"deg",
        0.1,
        200.0,
        60.0,
        c"D: catch duration is D / average pre-catch speed (Table III)",
    ),
    Param::new(
        c"post_stiffness_nm_per_deg",
        c"N·m/deg",
        0.0,
        2.0,
        0.0,
        c"k_post: post-catch stiffness (Table III)",
    ),
    Param::new(
        c"pre_damping_nms_per_rad",
        c"N·m·s/rad",
        0.0,
        5.0,
        0.1,
        c"b_pre: pre-catch damping (eq. 3)",
    ),
    Param::new(
        c"post_damping_nms_per_rad",
        c"N·m·s/rad",
        0.0,
        5.0,
        0.1,
        c"b_post: post-catch damping (Table III)",
    ),
    Param::new(
        c"rom_stiffness_nm_per_deg",
        c"N·m/deg",
        0.0,
        10.0,
        0.3,
        c"k_ROM: bumper stiffness (Table III)",
    ),
    Param::new(
        c"rom_damping_nms_per_rad",
        c"N·m·s/rad",
        0.0,
        5.0,
        0.05,
        c"b_ROM: bumper damping (Table III)",
    ),
    Param::new(
        c"catch_speed_deg_s",
        c"deg/s",
        0.0,
        1000.0,
        60.0,
        c"v_L: least average stretch speed for a catch (eq. 4)",
    ),
    Param::new(
        c"stretch_sign",
        c"1",
        -1.0,
        1.0,
        1.0,
        c"+1: the stretch is extension (biceps); -1: flexion (triceps)",
    ),
    Param::new(
        c"mirror_sum_deg",
        c"deg",
        0.0,
        400.0,
        195.0,
        c"Triceps: stretch angle = mirror_sum_deg - elbow angle (ROM 45 + 150)",
    ),
    Param::new(
        c"motion_deg_s",
        c"deg/s",
        0.1,
        100.0,
        5.0,
        c"Speed that starts (forwards) or ends (backwards) a stretch",
    ),
    Param::new(
        c"return_deg_s",
        c"deg/s",
        0.1,
        200.0,
        20.0,
        c"Backward speed that ends a stretch (a recoil against the catch does not)",
    ),
    Param::new(
        c"onset_s",
        c"s",
        0.0,
        0.2,
        0.0,
        c"Time constant of the catch's onset and release (0: an ideal step)",
    ),
];

/// The phase of the current stretch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Phase {
    /// Not stretching: pre-catch damping only.
    Rest,
    /// Stretching since `t0` from stretch angle `s0` (deg), before the catch angle.
    PreCatch {
        /// Stretch start, s.
        t0: f64,
        /// Stretch angle at the start, deg.
        s0: f64,
    },
    /// The catch, since `t0`.
    Catch {
        /// Catch start, s.
        t0: f64,
        /// ΔT_catch, s.
        duration: f64,
        /// τ_pre_end, N·m.
        pre_end: f64,
        /// H s'_catch_init, N·m.
        amplitude: f64,
    },
    /// After the release, from stretch angle `s0` (deg).
    PostCatch {
        /// s_post_init, deg.
        s0: f64,
        /// τ_catch_end, N·m.
        catch_end: f64,
    },
    /// This stretch was too slow at the catch angle: no catch until it ends.
    NoCatch,
}

/// Spasticity of one muscle, on every joint it is given.
pub struct Spasticity {
    catch_angle_deg: f64,
    h: f64,
    q: f64,
    rom_deg: f64,
    travel_deg: f64,
    k_post: f64,
    b_pre: f64,
    b_post: f64,
    k_rom: f64,
    b_rom: f64,
    v_l: f64,
    sign: f64,
    mirror_deg: f64,
    motion_deg_s: f64,
    return_deg_s: f64,
    onset_s: f64,
    phase: [Phase; MAX_JOINTS],
    smoothed: [f64; MAX_JOINTS],
}

impl Spasticity {
    /// The phase of joint `i`.
    pub fn phase(&self, i: usize) -> Phase {
        self.phase[i]
    }

    /// The felt torque against the stretch for stretch angle `s` (deg) and
    /// speed `v` (deg/s) at time `t`, advancing the phase of joint `i`.
    fn felt(&mut self, i: usize, t: f64, s: f64, v: f64) -> f64 {
        let v_rad = v.to_radians();
        // A stretch is continuous forward motion: it begins when the stretch
        // speed rises above `motion_deg_s`, is not begun yet while it falls
        // back below it before the catch (a jiggle at rest, a pause), and
        // ends with backward motion faster than `return_deg_s` (the arm
        // recoiling a little against the catch does not end it).
        match self.phase[i] {
            Phase::Rest if v > self.motion_deg_s => {
                self.phase[i] = Phase::PreCatch { t0: t, s0: s };
            }
            Phase::Rest => {}
            Phase::PreCatch { .. } if v <= self.motion_deg_s => self.phase[i] = Phase::Rest,
            _ if v < -self.return_deg_s => self.phase[i] = Phase::Rest,
            _ => {}
        }
        let pre = self.b_pre * v_rad;
        let torque = match self.phase[i] {
            Phase::Rest | Phase::NoCatch => pre,
            Phase::PreCatch { t0, s0 } => {
                if s >= self.catch_angle_deg {
                    let elapsed = t - t0;
                    let average = if elapsed > 0.0 {
                        (s - s0) / elapsed
                    } else {
                        0.0
                    };
                    if average >= self.v_l && average > 0.0 {
                        let amplitude = self.h * v_rad;
                        self.phase[i] = Phase::Catch {
                            t0: t,
                            duration: self.travel_deg / average,
                            pre_end: pre,
                            amplitude,
                        };
                        pre + amplitude
                    } else {
                        self.phase[i] = Phase::NoCatch;
                        pre
                    }
                } else {
                    pre
                }
            }
            Phase::Catch {
                t0,
                duration,
                pre_end,
                amplitude,
            } => {
                if t - t0 < duration {
                    pre_end + amplitude
                } else {
                    let catch_end = pre_end + self.q * amplitude;
                    self.phase[i] = Phase::PostCatch { s0: s, catch_end };
                    catch_end + self.b_post * v_rad
                }
            }
            Phase::PostCatch { s0, catch_end } => {
                self.k_post * (s - s0) + self.b_post * v_rad + catch_end
            }
        };
        let bumper = if s > self.rom_deg {
            self.k_rom * (s - self.rom_deg) + self.b_rom * v_rad
        } else {
            0.0
        };
        torque + bumper
    }
}

impl Behaviour for Spasticity {
    const DESCRIPTOR: Descriptor = Descriptor {
        name: c"spasticity",
        version: c"1.0.0",
        description: c"Spasticity, biceps or triceps, MAS 1, 1+, 2, 3 (eqs. 3-6, Table III)",
        params: &PARAMS,
        choices: &[
            Choice::new(
                c"mas",
                c"Modified Ashworth Scale 1, 1+, 2, 3 (Table III)",
                MAS,
                0,
            ),
            Choice::new(
                c"muscle",
                c"biceps (resists extension) or triceps (resists flexion)",
                MUSCLE,
                0,
            ),
        ],
        activity: Activity::Passive,
    };

    fn create(p: &ParamValues) -> Result<Self, String> {
        let sign = p.get("stretch_sign")?;
        if sign == 0.0 {
            return Err("stretch_sign must be +1 (biceps) or -1 (triceps)".into());
        }
        Ok(Self {
            catch_angle_deg: p.get("catch_angle_deg")?,
            h: p.get("catch_gain_nms_per_rad")?,
            q: p.get("release_fraction")?,
            rom_deg: p.get("rom_angle_deg")?,
            travel_deg: p.get("catch_travel_deg")?,
            k_post: p.get("post_stiffness_nm_per_deg")?,
            b_pre: p.get("pre_damping_nms_per_rad")?,
            b_post: p.get("post_damping_nms_per_rad")?,
            k_rom: p.get("rom_stiffness_nm_per_deg")?,
            b_rom: p.get("rom_damping_nms_per_rad")?,
            v_l: p.get("catch_speed_deg_s")?,
            sign: sign.signum(),
            mirror_deg: p.get("mirror_sum_deg")?,
            motion_deg_s: p.get("motion_deg_s")?,
            return_deg_s: p.get("return_deg_s")?,
            onset_s: p.get("onset_s")?,
            phase: [Phase::Rest; MAX_JOINTS],
            smoothed: [0.0; MAX_JOINTS],
        })
    }

    fn step(&mut self, input: &Input, output: &mut Output) {
        for i in 0..input.joint_count() {
            let angle = input.joint[i].position.to_degrees();
            let speed = input.joint[i].velocity.to_degrees();
            let (s, v) = if self.sign > 0.0 {
                (angle, speed)
            } else {
                (self.mirror_deg - angle, -speed)
            };
            let felt = self.felt(i, input.time_s, s, v);
            // The catch and the release as first-order transitions when onset_s > 0.
            let alpha = if self.onset_s > 0.0 {
                1.0 - (-input.dt_s / self.onset_s).exp()
            } else {
                1.0
            };
            self.smoothed[i] += alpha * (felt - self.smoothed[i]);
            // Felt against the stretch → torque on the limb in joint coordinates.
            output.torque[i] = -self.sign * self.smoothed[i];
        }
    }

    fn reset(&mut self) {
        self.phase = [Phase::Rest; MAX_JOINTS];
        self.smoothed = [0.0; MAX_JOINTS];
    }
}

export_behaviour!(Spasticity);

#[cfg(test)]
mod tests;
