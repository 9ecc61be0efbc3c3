//! The NESM-gamma profile schema.

use serde::Deserialize;
use tonus_config::{ConfigError, DeviceSection, Finite, Key, NonNegative, Positive, Source};

/// One `[[joint]]`: an RFSEA unit (Fig. 3a) and its range.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointSection {
    /// Name ("eF/E").
    pub name: String,
    /// Lower end of the range of motion (of the person's joint).
    pub rom_min_deg: Finite,
    /// Upper end.
    pub rom_max_deg: Finite,
    /// Peak torque of the unit.
    pub torque_max_nm: Positive,
    /// K_s of the hollow spring.
    pub stiffness_nm_per_rad: Positive,
    /// N of the harmonic drive.
    pub gear_ratio: Positive,
    /// The motor's peak torque, at the motor: with `gear_ratio`, what the
    /// unit can deliver.
    pub motor_peak_torque_nm: Positive,
    /// I_M of eq. (11), at the motor.
    pub motor_inertia_kgm2: Positive,
    /// B_F of eq. (11), at the motor.
    pub motor_damping_nms_per_rad: NonNegative,
    /// Above this speed the driver faults.
    pub velocity_limit_rad_s: Positive,
}

/// `[differential]` of the sI/E unit.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DifferentialSection {
    /// z of eq. (5): SEA output to planet carrier.
    pub z: Positive,
}

/// One `[[link]]`: a modified-DH row and the link's mass.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkSection {
    /// "1", "2", "v", "3" or "4".
    pub frame: String,
    /// α_{i-1}.
    pub alpha_deg: Finite,
    /// a_{i-1}.
    pub a_m: Finite,
    /// d_i.
    pub d_m: Finite,
    /// θ_i = q_i + offset.
    pub offset_deg: Finite,
    /// m_k.
    pub mass_kg: NonNegative,
    /// r_k^k, the centre of mass in the link's own frame.
    #[serde(deserialize_with = "tonus_config::exactly")]
    pub com_m: [f64; 3],
}

/// `[controller]`: where pole placement puts the closed loop's poles.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSection {
    /// Natural frequency of the dominant pair.
    pub pole_pair_hz: Positive,
    /// Its damping ratio (below 1).
    pub pole_pair_damping: Positive,
    /// The two real poles sit at these multiples of the pair's frequency.
    #[serde(deserialize_with = "tonus_config::exactly")]
    pub real_pole_factors: [Positive; 2],
}

/// A whole NESM-gamma profile.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NesmProfile {
    /// `[device]`.
    pub device: DeviceSection,
    /// `[[joint]]`, four: sA/A, sF/E, sI/E, eF/E.
    pub joint: Vec<JointSection>,
    /// `[differential]`.
    pub differential: DifferentialSection,
    /// `[[link]]`, five: 1, 2, v, 3, 4.
    pub link: Vec<LinkSection>,
    /// `[controller]`.
    pub controller: ControllerSection,
}

/// The frames of the DH chain, in order.
pub const FRAMES: [&str; 5] = ["1", "2", "v", "3", "4"];

impl NesmProfile {
    /// Reads and validates a profile.
    pub fn load(src: &Source) -> Result<Self, ConfigError> {
        let p: NesmProfile = src.deserialize()?;
        if p.joint.len() != 4 {
            return Err(src.error_at(
                &[Key::from("joint")],
                format!(
                    "NESM-gamma has four joints (sA/A, sF/E, sI/E, eF/E); this profile lists {}",
                    p.joint.len()
                ),
            ));
        }
        let mut names = std::collections::BTreeSet::new();
        for (i, j) in p.joint.iter().enumerate() {
            let at = |k: &str| [Key::from("joint"), Key::from(i), Key::from(k)];
            if !names.insert(j.name.as_str()) {
                return Err(src.error_at(
                    &at("name"),
                    format!(
                        "joint {:?} is named twice; each joint has its own name",
                        j.name
                    ),
                ));
            }
            if j.rom_min_deg.get() >= j.rom_max_deg.get() {
                return Err(
                    src.error_at(&at("rom_min_deg"), "rom_min_deg must be below rom_max_deg")
                );
            }
            let deliverable = j.motor_peak_torque_nm.get() * j.gear_ratio.get();
            if j.torque_max_nm.get() > deliverable * 1.01 {
                return Err(src.error_at(
                    &at("torque_max_nm"),
                    format!(
                        "{} N·m is more than the unit delivers: motor_peak_torque_nm x gear_ratio \
                         = {} N·m; at most that",
                        tonus_config::sig6(j.torque_max_nm.get()),
                        tonus_config::sig6(deliverable)
                    ),
                ));
            }
        }
        let frames: Vec<&str> = p.link.iter().map(|l| l.frame.as_str()).collect();
        if frames != FRAMES {
            return Err(src.error_at(
                &[Key::from("link")],
                format!("the links are the frames 1, 2, v, 3, 4 in that order (found {frames:?})"),
            ));
        }
        for (i, l) in p.link.iter().enumerate() {
            if !l.com_m.iter().all(|c| c.is_finite()) {
                return Err(src.error_at(
                    &[Key::from("link"), Key::from(i), Key::from("com_m")],
                    "a finite position, m",
                ));
            }
        }
        if p.controller.pole_pair_damping.get() >= 1.0 {
            return Err(src.error_at(
                &[Key::from("controller"), Key::from("pole_pair_damping")],
                "a damping ratio below 1 (a complex pair)",
            ));
        }
        Ok(p)
    }

    /// The moving mass, kg.
    pub fn moving_mass_kg(&self) -> f64 {
        self.link.iter().map(|l| l.mass_kg.get()).sum()
    }
}
