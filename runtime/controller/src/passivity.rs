//! The time-domain passivity observer and controller (Hannaford and Ryu,
//! 2002) at the human port, per joint, in the controller's loop.
//!
//! The **observer** sums the energy the rendered behaviour gave the person,
//! `E = Σ τ_b ω Δt` (J; N·m·rad on a revolute joint, N·m on a prismatic
//! one): the behaviour's effort on the limb times the joint's velocity,
//! over every period of the loop. A passive behaviour (a resistance) only
//! takes energy: its `E` stays at or below zero, up to what it stored and
//! gives back (a spring let go). `E` counts from the moment the behaviour
//! instance took over, so a swap from an assistance does not start its
//! successor in debt.
//!
//! The **controller**, for a passive behaviour under `enforce`: when the
//! energy rendered (the behaviour's and the controller's own damping
//! together) would rise above `threshold_j`, a damping `α` takes the
//! excess out in that period, `α = (E - threshold) / (ω² Δt)`, at most the
//! profile's bound, and every such stretch of periods is reported (when,
//! the energy then, the largest damping, how long, what it took out). It
//! never acts on an active behaviour (an assistance gives energy by
//! design), nor while the behaviour stays passive.
//!
//! Pure: no ports, no clock, no allocation in [`Passivity::step`].

use tonus_config::PassivityMode;
use tonus_messages::{Joints, MAX_JOINTS};
pub use tonus_roles::{PassivityEvent, PassivityReport};

/// How many acting stretches a report keeps (the first ones; the count
/// goes on).
pub const MAX_EVENTS: usize = 64;

/// One trainer's observer and controller.
pub struct Passivity {
    mode: PassivityMode,
    threshold_j: f64,
    max_damping: Joints,
    dt_s: f64,
    joints: usize,
    /// The behaviour instance the energies count from.
    instance: Option<u64>,
    /// The behaviour's energy to the person, J.
    energy: Joints,
    /// What was rendered: the behaviour's and the added damping's, J.
    rendered: Joints,
    max_passive: Joints,
    /// The open stretch per joint: index into `events` (or past its room).
    open: [Option<usize>; MAX_JOINTS],
    acted_cycles: u64,
    events: Vec<PassivityEvent>,
    event_count: u64,
}

impl Passivity {
    /// For `joints` joints stepped every `dt_s`: the energy allowance
    /// `threshold_j` and, per joint, the largest damping the device renders
    /// stably.
    pub fn new(
        mode: PassivityMode,
        threshold_j: f64,
        max_damping: Joints,
        joints: usize,
        dt_s: f64,
    ) -> Self {
        Self {
            mode,
            threshold_j,
            max_damping,
            dt_s,
            joints: joints.min(MAX_JOINTS),
            instance: None,
            energy: [0.0; MAX_JOINTS],
            rendered: [0.0; MAX_JOINTS],
            max_passive: [0.0; MAX_JOINTS],
            open: [None; MAX_JOINTS],
            acted_cycles: 0,
            events: Vec::with_capacity(MAX_EVENTS),
            event_count: 0,
        }
    }

    /// One period of state `cycle`: the behaviour `instance` renders
    /// `effort` (changed in place by the damping added, if any) at joint
    /// velocities `velocity`; `active` if the behaviour may give energy.
    /// Returns the damping added per joint.
    pub fn step(
        &mut self,
        cycle: u64,
        instance: u64,
        active: bool,
        effort: &mut Joints,
        velocity: &Joints,
    ) -> Joints {
        let mut added = [0.0; MAX_JOINTS];
        if self.mode == PassivityMode::Off {
            return added;
        }
        if self.instance != Some(instance) {
            self.instance = Some(instance);
            self.energy = [0.0; MAX_JOINTS];
            self.rendered = [0.0; MAX_JOINTS];
            self.close_all(cycle);
        }
        let dt = self.dt_s;
        let mut acted = false;
        for j in 0..self.joints {
            let (tau, w) = (effort[j], velocity[j]);
            if !(tau.is_finite() && w.is_finite()) {
                continue;
            }
            self.energy[j] += tau * w * dt;
            if !active {
                self.max_passive[j] = self.max_passive[j].max(self.energy[j]);
            }
            let predicted = self.rendered[j] + tau * w * dt;
            let excess = predicted - self.threshold_j;
            let w2dt = w * w * dt;
            let alpha =
                if self.mode == PassivityMode::Enforce && !active && excess > 0.0 && w2dt > 0.0 {
                    (excess / w2dt).min(self.max_damping[j])
                } else {
                    0.0
                };
            let rendered = tau - alpha * w;
            self.rendered[j] += rendered * w * dt;
            if alpha > 0.0 {
                effort[j] = rendered;
                added[j] = alpha;
                acted = true;
                self.note(j, cycle, alpha, alpha * w2dt);
            } else if let Some(i) = self.open[j].take() {
                self.close(i, cycle);
            }
        }
        if acted {
            self.acted_cycles += 1;
        }
        added
    }

    /// The behaviour's energy to the person now, per joint, J.
    pub fn energy(&self) -> &Joints {
        &self.energy
    }

    /// Periods it has added damping in.
    pub fn acted_cycles(&self) -> u64 {
        self.acted_cycles
    }

    fn note(&mut self, j: usize, cycle: u64, alpha: f64, dissipated: f64) {
        match self.open[j] {
            Some(i) => {
                if let Some(e) = self.events.get_mut(i) {
                    e.max_damping = e.max_damping.max(alpha);
                    e.dissipated_j += dissipated;
                }
            }
            None => {
                self.event_count += 1;
                let i = self.events.len();
                if i < MAX_EVENTS {
                    self.events.push(PassivityEvent {
                        joint: j,
                        start_cycle: cycle,
                        cycles: None,
                        energy_j: self.energy[j],
                        max_damping: alpha,
                        dissipated_j: dissipated,
                    });
                }
                self.open[j] = Some(i);
            }
        }
    }

    fn close(&mut self, i: usize, cycle: u64) {
        if let Some(e) = self.events.get_mut(i) {
            e.cycles = Some(cycle - e.start_cycle);
        }
    }

    fn close_all(&mut self, cycle: u64) {
        for j in 0..MAX_JOINTS {
            if let Some(i) = self.open[j].take() {
                self.close(i, cycle);
            }
        }
    }

    /// What it did, for the controller's report.
    pub fn report(&self) -> PassivityReport {
        PassivityReport {
            mode: self.mode.name().into(),
            energy_j: self.energy[..self.joints].to_vec(),
            max_passive_energy_j: self.max_passive[..self.joints].to_vec(),
            acted_cycles: self.acted_cycles,
            events: self.events.clone(),
            event_count: self.event_count,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1e-3;

    fn observer(mode: PassivityMode) -> Passivity {
        Passivity::new(mode, 0.05, [2.0; MAX_JOINTS], 1, DT)
    }

    /// A damper `b` (τ = -b ω) over a second at ω = 2 sin(πt).
    fn damper(p: &mut Passivity, b: f64, active: bool) -> (f64, Vec<f64>) {
        let mut rendered = 0.0;
        let mut effort = Vec::new();
        for k in 0..1000u64 {
            let w = 2.0 * (core::f64::consts::PI * k as f64 * DT).sin();
            let mut tau = [0.0; MAX_JOINTS];
            tau[0] = -b * w;
            let mut v = [0.0; MAX_JOINTS];
            v[0] = w;
            p.step(k, 7, active, &mut tau, &v);
            rendered += tau[0] * w * DT;
            effort.push(tau[0]);
        }
        (rendered, effort)
    }

    #[test]
    fn the_observer_sums_the_power_into_the_person() {
        // ∫ -b ω² dt over a second of ω = 2 sin(πt): -b · 4 · 1/2 = -2b.
        for b in [0.5, -0.5] {
            let mut p = observer(PassivityMode::Observe);
            let (rendered, _) = damper(&mut p, b, false);
            let e = p.energy()[0];
            assert!((e + 2.0 * b).abs() < 1e-3, "b {b}: {e}");
            // Observing changes nothing.
            assert!((rendered - e).abs() < 1e-12);
            assert_eq!(p.report().acted_cycles, 0);
        }
    }

    #[test]
    fn a_passive_behaviour_is_never_touched() {
        let mut p = observer(PassivityMode::Enforce);
        let (_, effort) = damper(&mut p, 0.5, false);
        let w = |k: usize| 2.0 * (core::f64::consts::PI * k as f64 * DT).sin();
        assert!(effort.iter().enumerate().all(|(k, &t)| t == -0.5 * w(k)));
        assert_eq!(
            p.report(),
            PassivityReport {
                mode: "enforce".into(),
                energy_j: vec![p.energy()[0]],
                max_passive_energy_j: vec![0.0],
                acted_cycles: 0,
                events: vec![],
                event_count: 0,
            }
        );
    }

    #[test]
    fn an_active_damper_is_held_at_the_threshold_and_reported() {
        // b = -0.5 would give the person 1 J; enforced, what is rendered
        // stays at the 0.05 J allowance, and the damping added is at most
        // the bound.
        let mut p = observer(PassivityMode::Enforce);
        let (rendered, _) = damper(&mut p, -0.5, false);
        assert!((p.energy()[0] - 1.0).abs() < 1e-3, "{}", p.energy()[0]);
        assert!(rendered <= 0.05 + 1e-9, "{rendered}");
        assert!(rendered > 0.049, "{rendered}");
        // It begins where the behaviour's energy, t - sin(2πt)/(2π) J,
        // passes 0.05 J: t = 0.2016 s, the state of cycle 202; and it acts
        // in every period after.
        let r = p.report();
        assert_eq!((r.event_count, r.acted_cycles), (1, 798), "{r:?}");
        assert_eq!((r.events[0].start_cycle, r.events[0].cycles), (202, None));
        let e = &r.events[0];
        assert!(e.max_damping <= 2.0 && e.max_damping >= 0.5, "{e:?}");
        assert!((e.dissipated_j - (1.0 - rendered)).abs() < 1e-2, "{e:?}");
        assert!(e.energy_j > 0.05 && e.energy_j < 0.06, "{e:?}");
    }

    #[test]
    fn an_active_behaviour_is_only_observed_and_a_new_one_starts_afresh() {
        let mut p = observer(PassivityMode::Enforce);
        let (rendered, _) = damper(&mut p, -0.5, true);
        assert!((rendered - 1.0).abs() < 1e-3);
        assert_eq!(p.report().acted_cycles, 0);
        assert_eq!(p.report().max_passive_energy_j, vec![0.0]);
        // Another instance counts from zero.
        let mut tau = [0.0; MAX_JOINTS];
        p.step(2000, 8, false, &mut tau, &[0.0; MAX_JOINTS]);
        assert_eq!(p.energy()[0], 0.0);
    }

    #[test]
    fn off_observes_nothing() {
        let mut p = observer(PassivityMode::Off);
        damper(&mut p, -0.5, false);
        assert_eq!(p.energy()[0], 0.0);
    }
}
