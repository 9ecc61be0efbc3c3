//! The simulated EPOS2 with the pendulum's motor, gearbox, SEE and person
//! behind it, on a bus: `tonus can sim-drive --kind epos2`. A CANopen node
//! ([`tonus_canopen::sim::SimNode`]: NMT, SDO, the PDOs the master maps, the
//! CiA 402 state machine) whose position mode drives the plant's position
//! loop; it reports the two encoders in counts, as the drive does.
//!
//! - **Real time**: on its own 1 kHz clock, as the drive's; the plant
//!   advances while SYNCs flow (one within the last three periods), each
//!   SYNC is answered at once with the TPDOs; the heartbeat goes out every
//!   producer time (0x1017, as the master set it).
//! - **Lockstep**: one period per SYNC, answered at once (the first, the
//!   master's start, before time passes); the heartbeat every producer time
//!   of plant time.
//!
//! In real time the drive guards itself as a drive does: once enabled, no
//! RPDO and SYNC for [`SimEpos2::RPDO_TIMEOUT_S`] (a driver killed before it
//! could disable it) is an RPDO timeout (EMCY 0x8250): the stage goes to
//! fault and off, whatever the last set-point was.
//!
//! Faults a test can inject at a time of the plant: `emcy@S` (an
//! over-current, 0x2310: the drive faults and says so), `heartbeat-lost@S`
//! (PDOs go on, the heartbeat stops), `bus-off@S` (an error frame, then
//! silence), `silent@S` (nothing more).

use crate::participant::Participant;
use crate::plant::Plant;
use crate::profile::PendulumProfile;
use core::f64::consts::TAU;
use tonus_can::{Bus, BusError, ERR_BUSOFF, Frame};
use tonus_canopen::sim::{Demand, Event, Identity, SimNode};
use tonus_ipc::clock::{Periodic, monotonic_ns};

/// A fault the simulated drive plays at a time of its plant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Injection {
    /// An EMCY: continuous over-current (0x2310), the drive in fault.
    Emcy,
    /// The heartbeat stops; PDOs go on.
    HeartbeatLost,
    /// An error frame reports bus-off, then nothing more is sent.
    BusOff,
    /// Nothing more is sent.
    Silent,
}

impl Injection {
    /// Reads `emcy@2.5`, `heartbeat-lost@1`, `bus-off@1`, `silent@0.5`.
    pub fn parse(text: &str) -> Result<(Self, f64), String> {
        let bad = || {
            format!(
                "{text:?}: write KIND@SECONDS, KIND one of emcy, heartbeat-lost, bus-off, silent"
            )
        };
        let (kind, at) = text.split_once('@').ok_or_else(bad)?;
        let at: f64 = at
            .parse()
            .ok()
            .filter(|t: &f64| t.is_finite() && *t >= 0.0)
            .ok_or_else(bad)?;
        let kind = match kind {
            "emcy" => Injection::Emcy,
            "heartbeat-lost" => Injection::HeartbeatLost,
            "bus-off" => Injection::BusOff,
            "silent" => Injection::Silent,
            _ => return Err(bad()),
        };
        Ok((kind, at))
    }
}

/// The drive, its motor and the plant.
pub struct SimEpos2 {
    plant: Plant,
    node: SimNode,
    counts_per_rev: f64,
    injections: Vec<(Injection, f64, bool)>,
    silent: bool,
    heartbeat: bool,
    /// SYNCs taken, and the plant's periods stepped.
    pub syncs: u64,
    /// Periods the plant advanced.
    pub steps: u64,
}

impl SimEpos2 {
    /// How long an enabled drive waits for its next RPDO and SYNC, once the
    /// loop's have begun, before it faults and turns its stage off (assumed:
    /// an RPDO timeout set to 100 ms in EPOS Studio: a tenth of a second of
    /// a person's arm under a motor nobody commands, and longer than the
    /// stalls a loaded host gives a loop that is not real time).
    pub const RPDO_TIMEOUT_S: f64 = 0.1;

    /// Maxon's CANopen vendor id (0x1018.1).
    pub const MAXON_VENDOR: u32 = 0x0000_00FB;

    /// The simulated EPOS2 of `profile` at `node`, with `person` on the
    /// pendulum, its second encoder at `aux_index`.
    pub fn new(
        profile: &PendulumProfile,
        person: Participant,
        node: u8,
        aux_index: u16,
    ) -> Result<Self, String> {
        Ok(Self {
            plant: Plant::new(profile.clone(), person),
            node: SimNode::new(Identity {
                node,
                // CiA 402, a servo drive (0x0002_0192, as EPOS2 reports it).
                device_type: 0x0002_0192,
                vendor: Self::MAXON_VENDOR,
                product: 0x0000_2000,
                aux: Some((aux_index, 0)),
            })?,
            counts_per_rev: f64::from(profile.sensors.counts_per_rev),
            injections: Vec::new(),
            silent: false,
            heartbeat: true,
            syncs: 0,
            steps: 0,
        })
    }

    /// Plays `what` once the plant's time reaches `at_s`.
    pub fn inject(&mut self, what: Injection, at_s: f64) {
        self.injections.push((what, at_s, false));
    }

    fn counts(&self, rad: f64) -> i32 {
        (rad * self.counts_per_rev / TAU).round() as i32
    }

    /// Advances the plant one period of `dt_s` under what the stage applies.
    fn advance(&mut self, dt_s: f64) {
        let target = match self.node.demand() {
            Demand::Position(c) => Some(f64::from(c) * TAU / self.counts_per_rev),
            _ => None,
        };
        self.plant.step(target, dt_s);
        self.steps += 1;
    }

    /// Plays the injections due.
    fn play(&mut self, bus: &mut dyn Bus) -> Result<(), BusError> {
        let t = self.plant.time_s();
        for i in 0..self.injections.len() {
            let (what, at, done) = self.injections[i];
            if done || t < at {
                continue;
            }
            self.injections[i].2 = true;
            match what {
                Injection::Emcy if !self.silent => {
                    let f = self.node.emergency(0x2310, 0x02);
                    bus.send(&f)?;
                }
                Injection::HeartbeatLost => self.heartbeat = false,
                Injection::BusOff if !self.silent => {
                    bus.send(&Frame::error(ERR_BUSOFF))?;
                    self.silent = true;
                }
                _ => self.silent = true,
            }
        }
        Ok(())
    }

    /// What the drive sends after a SYNC: its encoders in the TPDOs.
    fn answer_sync(&mut self, bus: &mut dyn Bus) -> Result<(), BusError> {
        let m = *self.plant.mechanics();
        let (motor, pendulum) = (self.counts(m.motor_angle), self.counts(m.angle));
        self.node.report(motor, pendulum);
        if self.silent {
            return Ok(());
        }
        for f in self.node.tpdos() {
            bus.send(&f)?;
        }
        Ok(())
    }

    fn send_heartbeat(&mut self, bus: &mut dyn Bus) -> Result<(), BusError> {
        if self.heartbeat && !self.silent && self.node.heartbeat_ms() > 0 {
            bus.send(&self.node.heartbeat())?;
        }
        Ok(())
    }

    /// Runs on `bus` until `stop()` or `duration_s` of the plant: real time
    /// on its own clock of `period_s`, or lockstep.
    pub fn run(
        &mut self,
        bus: &mut dyn Bus,
        period_s: f64,
        lockstep: bool,
        duration_s: f64,
        stop: impl Fn() -> bool,
    ) -> Result<(), BusError> {
        bus.send(&self.node.boot())?;
        let period_ns = (period_s * 1e9).round() as u64;
        let heartbeat_periods = |ms: u16| ((f64::from(ms) * 1e-3 / period_s).round() as u64).max(1);
        if lockstep {
            while !stop() && self.plant.time_s() < duration_s {
                let Some(frame) = bus.recv(monotonic_ns() + 50_000_000)? else {
                    continue;
                };
                match self.node.on_frame(&frame) {
                    Event::Reply(f) if !self.silent => bus.send(&f)?,
                    Event::Sync => {
                        self.syncs += 1;
                        if self.syncs > 1 {
                            self.advance(period_s);
                        }
                        self.play(bus)?;
                        self.answer_sync(bus)?;
                        let every = heartbeat_periods(self.node.heartbeat_ms());
                        if self.steps.is_multiple_of(every) {
                            self.send_heartbeat(bus)?;
                        }
                    }
                    _ => {}
                }
            }
            return Ok(());
        }
        let mut tick = Periodic::start(period_ns);
        let (mut k, mut last_sync) = (0u64, 0u64);
        while !stop() && self.plant.time_s() < duration_s {
            // Until the tick, each frame answered as it comes: a drive
            // answers a SYNC at once, not at its next period.
            while let Some(frame) = bus.recv(tick.next_deadline_ns())? {
                match self.node.on_frame(&frame) {
                    Event::Reply(f) if !self.silent => bus.send(&f)?,
                    Event::Sync => {
                        self.syncs += 1;
                        last_sync = k + 1;
                        self.answer_sync(bus)?;
                    }
                    _ => {}
                }
            }
            tick.wait_next();
            k += 1;
            // The master's start alone does not start the person.
            if self.syncs > 1 && k - last_sync < 3 {
                self.advance(period_s);
            }
            // Its own guard: enabled, and the commands stopped.
            let quiet_s = (k - last_sync) as f64 * period_s;
            if self.node.state() == tonus_canopen::cia402::State::OperationEnabled
                && self.syncs > 1
                && quiet_s >= Self::RPDO_TIMEOUT_S
                && !self.silent
            {
                bus.send(&self.node.emergency(0x8250, 0x10))?;
                eprintln!(
                    "sim-drive: no RPDO and SYNC for {:.0} ms while enabled: RPDO timeout \
                     (EMCY 0x8250), stage off",
                    quiet_s * 1e3
                );
            }
            self.play(bus)?;
            if k.is_multiple_of(heartbeat_periods(self.node.heartbeat_ms())) {
                self.send_heartbeat(bus)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn injections_parse() {
        assert_eq!(
            Injection::parse("emcy@2.5").unwrap(),
            (Injection::Emcy, 2.5)
        );
        assert_eq!(
            Injection::parse("heartbeat-lost@0").unwrap(),
            (Injection::HeartbeatLost, 0.0)
        );
        for bad in ["emcy", "boom@1", "bus-off@-1", "silent@x"] {
            assert!(Injection::parse(bad).is_err(), "{bad}");
        }
    }
}
