//! A run's summary as `tonus run` prints it for people (`--json` prints
//! the [`crate::Summary`] itself).

/// How a joint's quantities print.
struct Units {
    position: &'static str,
    position_scale: f64,
    effort: &'static str,
    effort_word: &'static str,
}

impl Units {
    fn of(kind: tonus_device::JointKind) -> Self {
        match kind {
            tonus_device::JointKind::Revolute => Units {
                position: "deg",
                position_scale: 180.0 / core::f64::consts::PI,
                effort: "N·m",
                effort_word: "torque",
            },
            tonus_device::JointKind::Prismatic => Units {
                position: "mm",
                position_scale: 1e3,
                effort: "N",
                effort_word: "force",
            },
        }
    }
}

/// Each loop's scheduling and steady state, two lines.
fn print_realtime(t: &crate::TrainerSummary) {
    let roles = [
        (
            "driver",
            t.driver.as_ref().map(|r| (&r.realtime, &r.steady)),
        ),
        (
            "controller",
            t.controller.as_ref().map(|r| (&r.realtime, &r.steady)),
        ),
        (
            "host",
            t.behaviour_host.as_ref().map(|r| (&r.realtime, &r.steady)),
        ),
    ];
    let line: Vec<String> = roles
        .iter()
        .filter_map(|(name, r)| Some(format!("{name} {}", (*r)?.0.as_ref()?.line())))
        .collect();
    if !line.is_empty() {
        println!("  real time: {}", line.join("; "));
    }
    let steady: Vec<String> = roles
        .iter()
        .filter_map(|(name, r)| {
            let s = (*r)?.1.as_ref()?;
            Some(format!(
                "{name} {} allocations/cycle, {} minor and {} major page faults (ports connecting: {} allocations, {} page faults)",
                s.allocations_per_cycle
                    .map_or("uncounted".to_string(), |a| format!("{a:.3}")),
                s.page_faults.minor,
                s.page_faults.major,
                s.port_allocations
                    .map_or("uncounted".to_string(), |a| a.to_string()),
                s.port_page_faults.minor + s.port_page_faults.major
            ))
        })
        .collect();
    if !steady.is_empty() {
        println!("  steady state: {}", steady.join("; "));
    }
}

/// Prints `s` on stdout: the session, how it was scheduled, each trainer's
/// loops, latencies, faults, recording and what a person should look at.
pub fn print_summary(s: &crate::Summary) {
    println!(
        "session {} ({}, {:.1} s): {}",
        s.session, s.clock, s.duration_s, s.ended
    );
    println!(
        "real time: {} ({}); RT throttling {}",
        s.realtime.mode,
        match (s.realtime.permitted, &s.realtime.why_not) {
            (Some(true), _) => "the host allows it".to_string(),
            (Some(false), Some(w)) => format!("not allowed: {w}"),
            _ => "not asked".to_string(),
        },
        s.realtime.rt_throttling
    );
    if let Some(sizing) = &s.sizing {
        println!("{}; {}", sizing.chosen(), sizing.describe());
        if let Some(short) = &sizing.short {
            println!("  the session does not fit this host: {short}");
        }
    }
    for t in &s.trainers {
        println!("trainer {} (namespace {})", t.id, t.namespace);
        print_realtime(t);
        if let Some(d) = &t.driver {
            println!(
                "  cycles {}  missed deadlines {}  late ticks {}  wall {:.2} s for {:.2} s of device time",
                d.cycles, d.missed_deadlines, d.late_ticks, d.wall_s, d.device_s
            );
            println!(
                "  state-to-command latency: p50 {:.0} us  p99 {:.0} us  p99.9 {:.0} us  max {:.0} us",
                d.latency_us.p50, d.latency_us.p99, d.latency_us.p999, d.latency_us.max
            );
            let faults = [
                ("watchdog trips", d.watchdog_trips),
                ("over-speed trips", d.overspeed_trips),
                ("e-stops", d.estops),
                ("cycles with the output off by a fault", d.fault_cycles),
            ];
            let faults: Vec<String> = faults
                .iter()
                .filter(|(_, n)| *n > 0)
                .map(|(what, n)| format!("{what} {n}"))
                .collect();
            if !faults.is_empty() {
                println!("  faults: {}", faults.join(", "));
            }
            if let Some(f) = &d.device_fault {
                println!(
                    "  DEVICE FAULT in cycle {}: {}; output off, loop stopped",
                    f.cycle, f.what
                );
            }
            for j in &d.joints {
                let u = Units::of(j.kind);
                print!(
                    "  {}: {:.1} to {:.1} {}",
                    j.name,
                    j.position_min * u.position_scale,
                    j.position_max * u.position_scale,
                    u.position
                );
                // A velocity-sourced joint applies no effort.
                if j.effort_peak > 0.0 {
                    print!(", peak effort {:.2} {}", j.effort_peak, u.effort);
                }
                println!();
            }
        }
        if let Some(c) = &t.controller {
            let kinds: Vec<tonus_device::JointKind> = t
                .driver
                .as_ref()
                .map(|d| d.joints.iter().map(|j| j.kind).collect())
                .unwrap_or_default();
            for (i, (rmse, peak)) in c.rmse_nm.iter().zip(&c.peak_desired_nm).enumerate() {
                let u = Units::of(
                    kinds
                        .get(i)
                        .copied()
                        .unwrap_or(tonus_device::JointKind::Revolute),
                );
                println!(
                    "  {} tracking RMSE{} {rmse:.3} {} (peak desired {peak:.2} {})",
                    u.effort_word,
                    if c.rmse_nm.len() > 1 {
                        format!(" joint {i}")
                    } else {
                        String::new()
                    },
                    u.effort,
                    u.effort
                );
            }
            println!("  fallback cycles {}", c.fallback_cycles);
            let p = &c.passivity;
            if p.mode != "off" && !p.mode.is_empty() {
                let joules = |v: &[f64]| {
                    v.iter()
                        .map(|e| format!("{e:+.3}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                };
                println!(
                    "  passivity ({}): energy to the person {} J (largest by a passive behaviour {} J); damping added in {} cycles, {} times",
                    p.mode,
                    joules(&p.energy_j),
                    joules(&p.max_passive_energy_j),
                    p.acted_cycles,
                    p.event_count
                );
            }
        }
    }
    for t in &s.trainers {
        if let Some(r) = &t.recorder {
            let gaps: u64 = r.gaps.values().sum();
            println!(
                "{}: recorded {} states, {} commands, {} references, {} events to {} ({} kB, {} missing)",
                t.id,
                r.messages.get("/state").unwrap_or(&0),
                r.messages.get("/command").unwrap_or(&0),
                r.messages.get("/reference").unwrap_or(&0),
                r.messages.get("/events").unwrap_or(&0),
                r.path,
                r.bytes / 1000,
                gaps
            );
        }
    }
    let pids: Vec<String> = s
        .processes
        .iter()
        .map(|p| format!("{}/{} {}", p.trainer, p.role, p.pid))
        .collect();
    println!("processes: {}", pids.join(", "));
    for p in &s.problems {
        println!("WENT WRONG: {p}");
    }
}
