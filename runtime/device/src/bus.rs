//! The bus budget of a session: what every trainer's backend puts on each
//! bus per period, and what one bus cannot carry. `tonus check` (and every
//! run) refuses
//!
//! - a bus loaded over [`MAX_LOAD`] at its bit rate, each frame counted
//!   at its worst-case length with bit stuffing ([`crate::BusFrame`]) and
//!   every frame a SYNC or other shared frame once;
//! - two trainers' drives that share a frame (the C620's set-point frame
//!   of drives 1-4, CANopen's SYNC): each driver would send its own and
//!   overwrite the other's;
//! - two drives that answer with the same identifier (a C620 id, or a
//!   CANopen node id, used twice).

use crate::Backend;
use std::collections::BTreeMap;

/// The most a bus may be loaded.
pub const MAX_LOAD: f64 = 0.80;

/// One trainer's use of its bus.
#[derive(Debug, Clone)]
pub struct BusUse<'a> {
    /// The trainer's id.
    pub trainer: &'a str,
    /// Its loop rate, Hz.
    pub rate_hz: f64,
    /// Its backend.
    pub backend: &'a Backend,
}

/// Why a session's buses cannot run it: (the index into `uses` of the
/// trainer the message is placed at, the message).
pub fn check(uses: &[BusUse<'_>]) -> Vec<(usize, String)> {
    let mut by_bus: BTreeMap<&str, Vec<usize>> = BTreeMap::new();
    for (i, u) in uses.iter().enumerate() {
        if let Some(bus) = u.backend.bus.as_deref() {
            by_bus.entry(bus).or_default().push(i);
        }
    }
    let mut problems = Vec::new();
    for (bus, on) in by_bus {
        let mut owners: BTreeMap<u32, usize> = BTreeMap::new();
        let mut bits_per_s = 0.0;
        let mut parts = Vec::new();
        let mut shared_counted: BTreeMap<u32, f64> = BTreeMap::new();
        // One message per pair of trainers that collide.
        let mut told = std::collections::BTreeSet::new();
        for &i in &on {
            let u = &uses[i];
            let mut mine = 0.0;
            for f in &u.backend.frames {
                if let Some(&first) = owners.get(&f.id) {
                    if !told.insert((first, i, f.shared)) {
                        continue;
                    }
                    let why = if f.shared {
                        format!(
                            "{} shares {} ({:#05x}) with {} on {bus}: each driver would send \
                             its own and overwrite the other's; put their drives on separate \
                             buses",
                            u.trainer, f.what, f.id, uses[first].trainer
                        )
                    } else {
                        format!(
                            "{} and {} both answer with {:#05x} ({}) on {bus}: each needs \
                             an identifier of its own (another drive or node id)",
                            uses[first].trainer, u.trainer, f.id, f.what
                        )
                    };
                    problems.push((i, why));
                    continue;
                }
                owners.insert(f.id, i);
                let b = f64::from(f.worst_case_bits()) * u.rate_hz;
                if f.shared {
                    let seen = shared_counted.entry(f.id).or_insert(0.0);
                    if *seen >= b {
                        continue;
                    }
                    mine += b - *seen;
                    *seen = b;
                } else {
                    mine += b;
                }
            }
            bits_per_s += mine;
            parts.push(format!(
                "{} {:.0} kbit/s ({} frames a period at {} Hz)",
                u.trainer,
                mine / 1e3,
                u.backend.frames.len(),
                u.rate_hz
            ));
        }
        let bitrate = on
            .iter()
            .map(|&i| uses[i].backend.bitrate_bit_s)
            .fold(f64::INFINITY, f64::min);
        let load = bits_per_s / bitrate;
        if load > MAX_LOAD {
            problems.push((
                *on.last().unwrap_or(&0),
                format!(
                    "bus {bus} would be {:.1} % loaded at {:.0} kbit/s (every frame at its \
                     worst-case length with bit stuffing: {}); at most {:.0} %: a faster bus, \
                     a lower rate, or fewer drives on it",
                    100.0 * load,
                    bitrate / 1e3,
                    parts.join(", "),
                    100.0 * MAX_LOAD
                ),
            ));
        }
    }
    problems
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::BusFrame;

    fn frame(id: u32, bytes: u8, shared: bool) -> BusFrame {
        BusFrame {
            id,
            bytes,
            what: format!("{id:#x}"),
            shared,
        }
    }

    #[test]
    fn worst_case_lengths_by_hand() {
        // 47 + 8n bits and up to (34 + 8n - 1) / 4 stuff bits: 55, 95, 115, 135.
        let bits: Vec<u32> = [0, 4, 6, 8]
            .iter()
            .map(|&n| frame(0x100, n, false).worst_case_bits())
            .collect();
        assert_eq!(bits, [55, 95, 115, 135]);
    }

    /// A four-joint exoskeleton at 1 kHz on one 1 Mbit/s bus: per joint an
    /// RPDO (controlword, target torque: 4 bytes, 95 bits) and a TPDO
    /// (statusword, position, torque: 8 bytes, 135 bits), and one SYNC (55):
    /// 4 x 230 + 55 = 975 bits a period, 97.5 %: refused. Three joints
    /// (745 bits, 74.5 %) fit.
    #[test]
    fn a_four_joint_exoskeleton_does_not_fit_one_bus() {
        let joint = |node: u32| Backend {
            kind: "canopen".into(),
            bus: Some("can0".into()),
            bitrate_bit_s: 1e6,
            drive: format!("node {node}"),
            simulated_drive: None,
            frames: vec![
                frame(0x200 + node, 4, false),
                frame(0x080, 0, true),
                frame(0x180 + node, 8, false),
            ],
        };
        let joints: Vec<Backend> = (1..=4).map(joint).collect();
        let ids = ["j1", "j2", "j3", "j4"];
        let uses = |n: usize| -> Vec<BusUse<'_>> {
            (0..n)
                .map(|i| BusUse {
                    trainer: ids[i],
                    rate_hz: 1000.0,
                    backend: &joints[i],
                })
                .collect()
        };
        let p = check(&uses(4));
        assert!(
            p.iter()
                .any(|(_, m)| m.contains("bus can0 would be 97.5 % loaded at 1000 kbit/s")),
            "{p:?}"
        );
        let p3 = check(&uses(3));
        assert!(!p3.iter().any(|(_, m)| m.contains("loaded")), "{p3:?}");
        // Each a trainer of its own, they would also each send a SYNC.
        assert!(
            p3.iter()
                .any(|(_, m)| m.contains("j2 shares 0x80 (0x080) with j1")),
            "{p3:?}"
        );
    }

    #[test]
    fn two_drives_at_one_id_or_one_shared_frame_are_refused() {
        let c620 = |id: u32| Backend {
            kind: "c620".into(),
            bus: Some("sim:x".into()),
            bitrate_bit_s: 1e6,
            drive: format!("C620 drive {id}"),
            simulated_drive: None,
            frames: vec![frame(0x200, 8, true), frame(0x200 + id, 8, false)],
        };
        let (a, b, c) = (c620(1), c620(2), c620(1));
        let u = |trainer: &'static str, backend| BusUse {
            trainer,
            rate_hz: 1000.0,
            backend,
        };
        let (a, b, c) = (&a, &b, &c);
        let p = check(&[u("e1", a), u("e2", b)]);
        assert_eq!(p.len(), 1, "{p:?}");
        assert!(
            p[0].1
                .starts_with("e2 shares 0x200 (0x200) with e1 on sim:x"),
            "{p:?}"
        );
        let p = check(&[u("e1", a), u("e3", c)]);
        assert!(
            p.iter()
                .any(|(_, m)| m.contains("e1 and e3 both answer with 0x201")),
            "{p:?}"
        );
    }
}
