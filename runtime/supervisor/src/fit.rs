//! Groups that fit: what a group-cycle costs on this host, and the group
//! size that keeps a margin inside the period.
//!
//! A group-cycle costs its three processes' wake-ups, shared by the group,
//! and each trainer's work and ports: `fixed + trainers × per_trainer` µs of
//! CPU. Before a session whose groups the supervisor sizes starts, it runs
//! two groups of the session's own first trainers side by side for a
//! moment (a trainer alone, and the rest of a default group), reads what
//! each used per cycle from the kernel's accounting ([`crate::load`]), and
//! solves for the two figures. The largest group that keeps
//! [`CPU_SHARE`](crate::load::CPU_SHARE) of the period, at most the default
//! size, is the session's; a session whose groups would not fit the host's
//! CPUs with that margin is told so with the numbers before it starts.

use crate::load::CPU_SHARE;
use serde::{Deserialize, Serialize};

/// What a group-cycle costs on this host, µs of CPU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cost {
    /// Whatever the group's size: its processes' wake-ups and timer.
    pub fixed_us: f64,
    /// Each trainer's work and ports.
    pub per_trainer_us: f64,
}

impl Cost {
    /// The cost from two groups measured side by side: one trainer alone
    /// (`alone_us` per cycle) and a group of `trainers` (`group_us`). With
    /// fewer than two in the group the two cannot be told apart, and the
    /// whole of the dearer is counted per trainer (an upper bound: a group
    /// of n costs at most n times a trainer alone).
    pub fn from_probe(alone_us: f64, group_us: f64, trainers: usize) -> Cost {
        if trainers < 2 {
            return Cost {
                fixed_us: 0.0,
                per_trainer_us: alone_us.max(group_us),
            };
        }
        let per_trainer_us = ((group_us - alone_us) / (trainers - 1) as f64).max(0.0);
        Cost {
            fixed_us: (alone_us - per_trainer_us).max(0.0),
            per_trainer_us,
        }
    }

    /// CPU per cycle of a group of `trainers`, µs.
    pub fn group_us(&self, trainers: usize) -> f64 {
        self.fixed_us + trainers as f64 * self.per_trainer_us
    }

    /// The largest group that keeps [`CPU_SHARE`] of a `period_us` period,
    /// up to `most`: 0 when a trainer alone does not.
    pub fn fitting_size(&self, period_us: f64, most: usize) -> usize {
        let budget_us = CPU_SHARE * period_us;
        if self.group_us(1) > budget_us {
            return 0;
        }
        if self.per_trainer_us <= 0.0 {
            return most;
        }
        (((budget_us - self.fixed_us) / self.per_trainer_us).floor() as usize).min(most)
    }
}

/// How the supervisor sized a session's groups, and what it measured.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Sizing {
    /// The trainers it measured on: one alone, the rest as one group.
    pub measured_on: Vec<String>,
    /// CPU per cycle of the trainer alone, µs.
    pub alone_us_per_cycle: f64,
    /// CPU per cycle of the group of the rest, µs.
    pub group_us_per_cycle: f64,
    /// Of a group-cycle: the part whatever the group's size, µs.
    pub fixed_us_per_cycle: f64,
    /// Of a group-cycle: the part of each trainer, µs.
    pub per_trainer_us_per_cycle: f64,
    /// The groups' period, µs.
    pub period_us: f64,
    /// The group size chosen.
    pub group_size: usize,
    /// CPUs the groups run on.
    pub cpus: usize,
    /// The CPU per period the busiest CPU would give the session's groups,
    /// as a share of the period.
    pub busiest_cpu_share: f64,
    /// Why the session does not fit this host with a margin, with the
    /// numbers (None: it fits).
    pub short: Option<String>,
}

impl Sizing {
    /// Sizes the groups of `trainers` of period `period_us` at `cost`, at
    /// most `most` to a group, on `cpus` CPUs (`pinned`: each group's
    /// processes on one CPU, the groups spread over them in turn).
    pub fn choose(
        cost: Cost,
        period_us: f64,
        trainers: usize,
        most: usize,
        cpus: usize,
        pinned: bool,
    ) -> Sizing {
        let most = most.min(trainers).max(1);
        let fit = cost.fitting_size(period_us, most);
        // A trainer alone over the margin: smaller groups only add
        // wake-ups, so the default stays and the session is told.
        let group_size = if fit == 0 { most } else { fit };
        let cpus = cpus.max(1);
        let groups: Vec<usize> = tonus_config::consecutive_groups(trainers, group_size)
            .iter()
            .map(|g| g.len())
            .collect();
        let mut per_cpu = vec![0.0; cpus];
        for (g, &n) in groups.iter().enumerate() {
            if pinned {
                per_cpu[g % cpus] += cost.group_us(n);
            } else {
                per_cpu
                    .iter_mut()
                    .for_each(|c| *c += cost.group_us(n) / cpus as f64);
            }
        }
        let busiest_us = per_cpu.iter().copied().fold(0.0, f64::max);
        let busiest_cpu_share = busiest_us / period_us;
        let short = if fit == 0 {
            Some(format!(
                "a trainer alone needs {:.0} us of CPU per cycle here ({:.0} us of it its group's wake-ups), more than {:.0} % of its {period_us:.0} us period: run it on a faster host or at a lower rate",
                cost.group_us(1),
                cost.fixed_us,
                100.0 * CPU_SHARE
            ))
        } else if busiest_cpu_share > CPU_SHARE {
            Some(format!(
                "its {} groups of up to {group_size} need about {busiest_us:.0} us of CPU per cycle on the busiest of {cpus} CPUs, {:.0} % of the {period_us:.0} us period, more than {:.0} %: run fewer trainers on this host",
                groups.len(),
                100.0 * busiest_cpu_share,
                100.0 * CPU_SHARE
            ))
        } else {
            None
        };
        Sizing {
            measured_on: Vec::new(),
            alone_us_per_cycle: 0.0,
            group_us_per_cycle: 0.0,
            fixed_us_per_cycle: cost.fixed_us,
            per_trainer_us_per_cycle: cost.per_trainer_us,
            period_us,
            group_size,
            cpus,
            busiest_cpu_share,
            short,
        }
    }

    /// What the measurement found, in a sentence.
    pub fn describe(&self) -> String {
        let on = match &self.measured_on[..] {
            [] => String::new(),
            [one] => one.clone(),
            [first, .., last] => format!("{first} to {last}"),
        };
        format!(
            "a group-cycle costs about {:.1} us + {:.2} us per trainer of CPU here (measured at the start on {on}: {:.1} us for one alone, {:.1} us for a group of {})",
            self.fixed_us_per_cycle,
            self.per_trainer_us_per_cycle,
            self.alone_us_per_cycle,
            self.group_us_per_cycle,
            self.measured_on.len().saturating_sub(1),
        )
    }

    /// The size chosen and what a group of it needs.
    pub fn chosen(&self) -> String {
        let need_us =
            self.fixed_us_per_cycle + self.group_size as f64 * self.per_trainer_us_per_cycle;
        format!(
            "groups of {}, sized by the host: one needs about {need_us:.0} us of CPU per cycle, {:.0} % of its {:.0} us period (at most {:.0} % keeps a margin)",
            self.group_size,
            100.0 * need_us / self.period_us,
            self.period_us,
            100.0 * CPU_SHARE
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two groups measured: 40 us alone, 85 us for 16 (3 us a trainer, 37
    /// us of wake-ups): at 1 kHz 700 us hold (700 - 37) / 3 = 221 trainers,
    /// at 10 kHz (70 - 37) / 3 = 11.
    #[test]
    fn the_fixed_and_per_trainer_costs_come_from_two_groups_and_give_the_size() {
        let cost = Cost::from_probe(40.0, 85.0, 16);
        assert!((cost.per_trainer_us - 3.0).abs() < 1e-12, "{cost:?}");
        assert!((cost.fixed_us - 37.0).abs() < 1e-12, "{cost:?}");
        assert!((cost.group_us(11) - 70.0).abs() < 1e-12);
        assert_eq!(cost.fitting_size(1000.0, 64), 64, "capped");
        assert_eq!(cost.fitting_size(1000.0, 500), 221);
        assert_eq!(cost.fitting_size(100.0, 16), 11);
        // A trainer alone over 70 % of 50 us: nothing fits.
        assert_eq!(cost.fitting_size(50.0, 16), 0);
        // One trainer in the group: the dearer, all per trainer.
        let two = Cost::from_probe(40.0, 44.0, 1);
        assert_eq!((two.fixed_us, two.per_trainer_us), (0.0, 44.0));
        assert_eq!(two.fitting_size(100.0, 16), 1);
        // A group that measured cheaper than a trainer alone (noise): no
        // negative cost.
        let odd = Cost::from_probe(40.0, 35.0, 16);
        assert_eq!((odd.fixed_us, odd.per_trainer_us), (40.0, 0.0));
        assert_eq!(odd.fitting_size(100.0, 16), 16);
    }

    #[test]
    fn a_session_is_sized_and_told_when_the_host_cannot_keep_its_margin() {
        let cost = Cost::from_probe(40.0, 85.0, 16);
        // 24 trainers at 10 kHz, two CPUs, pinned: groups of 11, 11 and 2
        // (70, 70 and 43 us): 113 us on the first CPU, 113 % of 100 us.
        let s = Sizing::choose(cost, 100.0, 24, 16, 2, true);
        assert_eq!(s.group_size, 11);
        assert!((s.busiest_cpu_share - 1.13).abs() < 1e-9, "{s:?}");
        let short = s.short.expect("told");
        assert!(
            short.starts_with("its 3 groups of up to 11 need about 113 us of CPU per cycle on the busiest of 2 CPUs, 113 % of the 100 us period"),
            "{short}"
        );
        // Not pinned, the same spread over both: 183 / 2 = 91.5 us.
        let s = Sizing::choose(cost, 100.0, 24, 16, 2, false);
        assert!((s.busiest_cpu_share - 0.915).abs() < 1e-9, "{s:?}");
        // 12 at 10 kHz: 11 and 1 (70 and 40 us) on two CPUs: 70 %, fits.
        let s = Sizing::choose(cost, 100.0, 12, 16, 2, true);
        assert_eq!((s.group_size, s.short.as_deref()), (11, None));
        // At 1 kHz, 6 trainers: one group of 6.
        let s = Sizing::choose(cost, 1000.0, 6, 16, 2, true);
        assert_eq!((s.group_size, s.short.as_deref()), (6, None));
        assert!((s.busiest_cpu_share - 0.055).abs() < 1e-9);
        // At 20 kHz a trainer alone needs 40 of 50 us: the default size
        // stays, told.
        let s = Sizing::choose(cost, 50.0, 32, 16, 2, true);
        assert_eq!(s.group_size, 16);
        assert!(
            s.short.as_deref().is_some_and(|t| t.starts_with(
                "a trainer alone needs 40 us of CPU per cycle here (37 us of it its group's wake-ups), more than 70 % of its 50 us period"
            )),
            "{s:?}"
        );
    }
}
