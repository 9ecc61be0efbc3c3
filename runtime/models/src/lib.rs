//! The laws and tables behaviours, devices and benches share (see the
//! README): a plain library, so that no crate outside `plugins/` needs a
//! plugin crate.

#![warn(missing_docs)]

pub mod oscillator;
pub mod rigidity;

pub use oscillator::Oscillator;

/// Gravity, m/s².
pub const G: f64 = 9.81;

/// A forearm by the anthropometric tables of Sec. II-D of the
/// elbow-assistance paper: (m kg, l m, I kg·m², b N·m·s/rad) for a person of
/// `body_mass_kg` with a forearm of `forearm_length_m`, and the damping ratio
/// `damping_ratio` of its swing (m = 0.022 M, l = 0.682 L, I = m (0.827 L)²,
/// ζ = b / (2 I ω₀) with ω₀ = √(m g l / I)).
pub fn forearm(
    body_mass_kg: f64,
    forearm_length_m: f64,
    damping_ratio: f64,
) -> (f64, f64, f64, f64) {
    let m = 0.022 * body_mass_kg;
    let l = 0.682 * forearm_length_m;
    let i = m * (0.827 * forearm_length_m).powi(2);
    let b = 2.0 * damping_ratio * (i * m * G * l).sqrt();
    (m, l, i, b)
}

#[cfg(test)]
mod tests {
    use super::forearm;

    #[test]
    fn the_anthropometric_forearm_of_sec_ii_d() {
        // A 75 kg person with a 0.27 m forearm, ζ = 0.1, by hand: m = 0.022 ×
        // 75 = 1.65 kg; l = 0.682 × 0.27 = 0.18414 m; I = 1.65 × (0.827 ×
        // 0.27)² = 1.65 × 0.22329² = 0.0822664 kg·m²; ω₀ = √(1.65 × 9.81 ×
        // 0.18414 / 0.0822664) = 6.01921 rad/s; b = 2 × 0.1 × 0.0822664 ×
        // 6.01921 = 0.0990357 N·m·s/rad.
        let (m, l, i, b) = forearm(75.0, 0.27, 0.1);
        assert!((m - 1.65).abs() < 1e-12 && (l - 0.18414).abs() < 1e-9);
        assert!((i - 0.0822664).abs() < 1e-7, "{i}");
        assert!((b - 0.0990357).abs() < 1e-7, "{b}");
    }
}
