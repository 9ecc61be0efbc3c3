//! A behaviour run offline, through the same plugin host and engine as the
//! loop's: over a recording's states, beside the reference the loop
//! recorded ([`replay`], `tonus replay`), or over a standard set of passive
//! stretches ([`check`], `tonus plugin check`), before anyone feels it.
//!
//! Both step the behaviour host's [`Engine`] (its clamp to the device's
//! effort, its shadow steps and cross-fade, its fault rules) with no step
//! budget: offline, time is not the behaviour's to lose.

pub mod check;
pub mod replay;

use tonus_behaviour_host::engine::{self, Engine, EngineConfig};
use tonus_behaviour_host::{Plugins, Prepared, Zero, explain, instantiate, prepare};
use tonus_plugin::{Input, MAX_JOINTS, Value};

/// One joint's sample as a behaviour reads it, SI.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Sample {
    /// rad or m.
    pub position: f64,
    /// rad/s or m/s.
    pub velocity: f64,
    /// rad/s² or m/s².
    pub acceleration: f64,
    /// The effort the person applies: N·m or N.
    pub user_effort: f64,
}

/// What one step gave.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Step {
    /// Effort per behaviour joint, after the device's clamp: N·m or N.
    pub effort: [f64; MAX_JOINTS],
    /// Stiffness per behaviour joint (0 where the behaviour gave none).
    pub stiffness: [f64; MAX_JOINTS],
    /// Damping per behaviour joint.
    pub damping: [f64; MAX_JOINTS],
    /// Bit j: joint j's impedance is valid.
    pub impedance_mask: u32,
    /// A cross-fade produced it.
    pub crossfade: bool,
    /// The built-in safe behaviour produced it (no behaviour, or one that faulted).
    pub safe: bool,
}

/// A behaviour's misstep: where, and what.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Misstep {
    /// The cycle (state seq) it happened at.
    pub cycle: u64,
    /// Instance, as the offline run numbers them (from 1).
    pub instance: u64,
    /// What it did.
    pub what: String,
}

/// The engine, stepped offline by the caller's samples.
pub struct Offline {
    engine: Engine,
    joints: usize,
    dt_s: f64,
    next_id: u64,
    torque: [f64; MAX_JOINTS],
    /// Swaps that completed: (instance, cycle).
    pub took_over: Vec<(u64, u64)>,
    /// Faults and rejections, in order.
    pub missteps: Vec<Misstep>,
}

impl Offline {
    /// For `joints` behaviour joints stepped every `dt_s`, clamped to
    /// `effort_max` per behaviour joint; swaps shadow `shadow_steps` and
    /// fade over `fade_steps`.
    pub fn new(
        joints: usize,
        dt_s: f64,
        effort_max: &[f64],
        shadow_steps: u32,
        fade_steps: u32,
    ) -> Self {
        let mut torque_limit = [0.0; MAX_JOINTS];
        for (l, e) in torque_limit.iter_mut().zip(effort_max) {
            *l = *e;
        }
        Self {
            engine: Engine::new(EngineConfig {
                shadow_steps,
                fade_steps,
                budget_ns: u64::MAX,
                torque_limit,
            }),
            joints: joints.min(MAX_JOINTS),
            dt_s,
            next_id: 1,
            torque: [0.0; MAX_JOINTS],
            took_over: Vec::new(),
            missteps: Vec::new(),
        }
    }

    fn slot(&mut self, p: &Prepared) -> anyhow::Result<(u64, Option<engine::Slot>)> {
        let id = self.next_id;
        self.next_id += 1;
        let slot = instantiate(p, id).map_err(|e| anyhow::anyhow!("{}: {e}", p.name))?;
        Ok((id, slot))
    }

    /// Makes `p` the active behaviour at once (a new instance); its id.
    pub fn install(&mut self, p: &Prepared) -> anyhow::Result<u64> {
        let (id, slot) = self.slot(p)?;
        match slot {
            Some(s) => drop(self.engine.install(s)),
            None => drop(self.engine.clear()),
        }
        Ok(id)
    }

    /// Starts a swap to `p` whose shadow steps begin at `start_cycle`; its id.
    pub fn offer(&mut self, p: &Prepared, start_cycle: u64) -> anyhow::Result<u64> {
        let (id, slot) = self.slot(p)?;
        let mut slot = slot.unwrap_or_else(|| engine::Slot::new(id, Box::new(Zero)));
        slot.start_cycle = start_cycle;
        self.engine
            .offer(slot)
            .map_err(|_| anyhow::anyhow!("a swap is already in progress"))?;
        Ok(id)
    }

    /// The safe behaviour from the next step on (a recorded fault).
    pub fn clear(&mut self) {
        drop(self.engine.clear());
    }

    /// One step at device time `time_s`, state `cycle`, on `samples` (one per
    /// behaviour joint).
    pub fn step(&mut self, samples: &[Sample], time_s: f64, cycle: u64) -> Step {
        let mut input = Input {
            joints: self.joints as u32,
            dt_s: self.dt_s,
            ..Input::default()
        };
        for (j, s) in samples.iter().take(self.joints).enumerate() {
            input.joint[j].position = s.position;
            input.joint[j].velocity = s.velocity;
            input.joint[j].acceleration = s.acceleration;
            input.joint[j].user_torque = s.user_effort;
        }
        let mut events = Vec::new();
        let flags = self
            .engine
            .step(&input, time_s, cycle, &mut self.torque, &mut |e| {
                events.push(e)
            });
        for e in events {
            match e {
                engine::Event::TookOver { id, cycle, .. } => self.took_over.push((id, cycle)),
                engine::Event::Faulted { id, fault, cycle } => self.missteps.push(Misstep {
                    cycle,
                    instance: id,
                    what: format!("{}; the safe behaviour ran from there", fault.describe()),
                }),
                engine::Event::Rejected { id, fault, cycle } => self.missteps.push(Misstep {
                    cycle,
                    instance: id,
                    what: format!("{} in shadow; the swap was refused", fault.describe()),
                }),
                _ => {}
            }
        }
        let imp = self.engine.impedance();
        Step {
            effort: self.torque,
            stiffness: imp.stiffness,
            damping: imp.damping,
            impedance_mask: imp.mask,
            crossfade: flags & engine::CROSSFADE != 0,
            safe: flags & engine::SAFE != 0,
        }
    }
}

/// Loads and checks `name` with `entries` as a swap would; the refusal
/// names the parameter at fault.
pub fn load(
    name: &str,
    entries: Vec<(String, Value)>,
    linear: bool,
    plugins: &Plugins,
) -> anyhow::Result<Prepared> {
    prepare(name, entries, linear, plugins)
        .map_err(|errors| anyhow::anyhow!("{}", explain(&errors)))
}

/// `--set KEY=VALUE` arguments as entries, laid over `base` (a key given
/// replaces the same key).
pub fn with_set(
    base: Vec<(String, Value)>,
    set: &[String],
) -> anyhow::Result<Vec<(String, Value)>> {
    let given =
        tonus_plugin_host::entries_from_args(set).map_err(|e| anyhow::anyhow!("--set: {e}"))?;
    let mut out: Vec<(String, Value)> = base
        .into_iter()
        .filter(|(k, _)| !given.iter().any(|(g, _)| g == k))
        .collect();
    out.extend(given);
    Ok(out)
}

/// Writes `bytes` to `path` through a new file beside it, renamed over
/// it: a symbolic link at `path` is replaced, never followed.
pub(crate) fn write_file(path: &std::path::Path, bytes: &[u8]) -> anyhow::Result<()> {
    use anyhow::Context;
    let tmp = path.with_extension("tmp-tonus");
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))
}
