//! `tonus can`: look at a CAN bus (`dump`, `probe`), put a frame on it
//! (`send`), and play a trainer's drive on a virtual bus (`sim-drive`: the
//! elbow trainer's C620, or the elbow pendulum's EPOS2).

use anyhow::{Context, bail};
use std::collections::BTreeMap;
use std::io::Write;
use std::process::ExitCode;
use tonus_can::{Bus, BusSpec, Frame, c620};
use tonus_config::Source;
use tonus_elbow_trainer::backend::BackendSection;
use tonus_elbow_trainer::examiner::Operator;
use tonus_elbow_trainer::profile::ElbowProfile;
use tonus_elbow_trainer::sim_drive::{Injection, SimDrive};
use tonus_ipc::clock::monotonic_ns;
use tonus_ipc::signals;

fn open(namespace: &str, bus: &str) -> anyhow::Result<Box<dyn Bus>> {
    let spec = BusSpec::parse(bus).map_err(|e| anyhow::anyhow!("--bus: {e}"))?;
    Ok(spec.open(namespace)?)
}

/// `tonus can dump`: every frame, decoded where tonus knows it. The bus is
/// read at the lowest real-time priority where the host allows it (above
/// every normal process, below every loop) and printed from another
/// thread, so neither a busy host nor a slow reader of the output makes it
/// overrun its receive queue; the frames it lost anyway are told at the end.
pub fn dump(
    namespace: &str,
    bus: &str,
    seconds: Option<f64>,
    count: Option<u64>,
) -> anyhow::Result<ExitCode> {
    signals::install();
    let mut bus = open(namespace, bus)?;
    let start = monotonic_ns();
    let end = seconds.map(|s| start + (s * 1e9) as u64);
    let (frames, printed) = std::sync::mpsc::channel::<Frame>();
    let printer = std::thread::spawn(move || print_frames(start, printed));
    let raised = tonus_realtime::raise_thread(1);
    eprintln!("listening on {} (Ctrl-C to stop)", bus.name());
    let mut n = 0u64;
    while !signals::stop_requested() && count.is_none_or(|c| n < c) {
        let now = monotonic_ns();
        if end.is_some_and(|e| now >= e) {
            break;
        }
        if let Some(f) = bus.recv(end.unwrap_or(u64::MAX).min(now + 100_000_000))? {
            n += 1;
            if frames.send(f).is_err() {
                break;
            }
        }
    }
    drop((raised, frames));
    let printed = printer
        .join()
        .map_err(|_| anyhow::anyhow!("the dump's printer panicked"))?;
    printed?;
    if let Some(lost) = bus.lost().filter(|&l| l > 0) {
        eprintln!(
            "lost {lost} frames: its receive queue overran (the host did not let it read in time)"
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Prints the dump's frames as they come, times from the first, flushed
/// whenever none waits.
fn print_frames(start: u64, frames: std::sync::mpsc::Receiver<Frame>) -> std::io::Result<()> {
    let mut origin = None;
    // CANopen's PDOs are decoded by the mapping the master's SDO writes set.
    let mut canopen = tonus_canopen::cia301::Dumper::default();
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    loop {
        let f = match frames.try_recv() {
            Ok(f) => f,
            Err(_) => {
                out.flush()?;
                match frames.recv() {
                    Ok(f) => f,
                    Err(_) => return out.flush(),
                }
            }
        };
        let t0 = *origin.get_or_insert(f.timestamp_ns.min(start));
        let t_ms = f.timestamp_ns.saturating_sub(t0) as f64 * 1e-6;
        let known = canopen
            .describe(&f)
            .filter(|d| !d.contains("mapping not seen"));
        match known
            .or_else(|| c620::describe(&f))
            .or_else(|| canopen.describe(&f))
        {
            Some(d) => writeln!(out, "{t_ms:10.3}  {f:<24} {d}")?,
            None => writeln!(out, "{t_ms:10.3}  {f}")?,
        }
    }
}

/// `tonus can probe`: the C620s that send feedback within `seconds`, and
/// the CANopen nodes that answer an SDO, with their identity and heartbeat.
pub fn probe(namespace: &str, bus: &str, seconds: f64) -> anyhow::Result<ExitCode> {
    let mut bus = open(namespace, bus)?;
    let end = monotonic_ns() + (seconds * 1e9) as u64;
    let mut drives: BTreeMap<u8, (u64, c620::Feedback)> = BTreeMap::new();
    let mut others: BTreeMap<u32, u64> = BTreeMap::new();
    let mut heartbeats: BTreeMap<u8, (u64, tonus_canopen::cia301::NmtState)> = BTreeMap::new();
    while let Some(f) = bus.recv(end)? {
        if let Some((node, state)) = tonus_canopen::cia301::heartbeat_of(&f) {
            let e = heartbeats.entry(node).or_insert((0, state));
            *e = (e.0 + 1, state);
            continue;
        }
        match c620::Feedback::decode(&f) {
            Some(fb) => {
                let e = drives.entry(fb.drive).or_insert((0, fb));
                *e = (e.0 + 1, fb);
            }
            None => *others.entry(f.id).or_insert(0) += 1,
        }
    }
    // CANopen nodes: every node id asked for its device type by SDO; those
    // that answer, for their identity (0x1018).
    let mut nodes = Vec::new();
    for node in 1..=127u8 {
        let ask = |bus: &mut dyn Bus, index, sub| {
            tonus_canopen::master::sdo_read(
                bus,
                node,
                index,
                sub,
                tonus_canopen::DataType::Unsigned32,
                20_000_000,
            )
        };
        let Ok(Some(device_type)) = ask(bus.as_mut(), 0x1000, 0) else {
            continue;
        };
        let mut identity = Vec::new();
        for (sub, what) in [
            (1, "vendor"),
            (2, "product"),
            (3, "revision"),
            (4, "serial"),
        ] {
            if let Ok(Some(tonus_canopen::Value::Unsigned32(v))) = ask(bus.as_mut(), 0x1018, sub) {
                identity.push(format!("{what} {v:#010x}"));
            }
        }
        let heard = heartbeats
            .get(&node)
            .map_or("no heartbeat".to_string(), |(n, s)| {
                format!("heartbeat {s:?}, {:.0}/s", *n as f64 / seconds)
            });
        let ty = match device_type {
            tonus_canopen::Value::Unsigned32(v) => v,
            _ => 0,
        };
        nodes.push(node);
        println!(
            "CANopen node {node}: device type {ty:#010x} (profile {}), {}, {heard}",
            ty & 0xFFFF,
            identity.join(", ")
        );
    }
    if drives.is_empty() && nodes.is_empty() {
        println!(
            "no C620 drive answers on {} within {seconds} s (a drive streams its feedback at 1 kHz; \
             a lockstep simulated C620 answers only set-points), and no CANopen node answers an SDO \
             read of its device type (0x1000)",
            bus.name()
        );
    }
    for (id, (n, fb)) in &drives {
        println!(
            "C620 drive {id} (feedback {:#x}): {:.0} frames/s, angle {}, {} rpm, {:+.3} A, {} degC",
            c620::feedback_id(*id),
            *n as f64 / seconds,
            fb.angle,
            fb.speed_rpm,
            c620::amps_from_raw(fb.current),
            fb.temperature_c
        );
    }
    for (id, n) in &others {
        let f = Frame {
            id: *id,
            ..Frame::default()
        };
        println!(
            "other frames {}: {:.0}/s",
            f.to_string().trim_end_matches('#'),
            *n as f64 / seconds
        );
    }
    Ok(if drives.is_empty() && nodes.is_empty() {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}

/// `tonus can send`: one frame in `cansend`'s notation.
pub fn send(namespace: &str, bus: &str, frame: &str) -> anyhow::Result<ExitCode> {
    let frame = Frame::parse(frame).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut bus = open(namespace, bus)?;
    bus.send(&frame)?;
    Ok(ExitCode::SUCCESS)
}

/// What `tonus can sim-drive` plays.
#[derive(clap::Args)]
pub struct SimDriveArgs {
    /// The drive: c620 (the elbow trainer's) or epos2 (the elbow
    /// pendulum's); default: the session's backend, or the profile's device.
    #[arg(long, value_parser = ["c620", "epos2"])]
    pub kind: Option<String>,
    /// `sim:NAME` (default: the profile's or the session's bus).
    #[arg(long)]
    pub bus: Option<String>,
    /// The device's profile (its default operator moves the arm).
    #[arg(long, conflicts_with = "session")]
    pub profile: Option<std::path::PathBuf>,
    /// A session: play this trainer's drive, with its operator and backend.
    #[arg(long, requires = "trainer")]
    pub session: Option<std::path::PathBuf>,
    /// See --session.
    #[arg(long, requires = "session")]
    pub trainer: Option<String>,
    /// The drive's id: a C620's 1-8, a CANopen node's 1-127 (default: the
    /// profile's or the session's).
    #[arg(long, alias = "node")]
    pub drive_id: Option<u8>,
    /// Answer each set-point at once, one period per set-point.
    #[arg(long)]
    pub lockstep: bool,
    /// Real-time scheduling of the drive's loop (it stands for the
    /// drive's own microcontroller): auto, on or off.
    #[arg(long, value_name = "MODE", value_parser = crate::cli::parse_realtime, default_value = "auto")]
    pub realtime: tonus_config::RealtimeMode,
    /// A fault at a time of the plant: a C620's silent@S, bus-off@S,
    /// overheat@S; an EPOS2's emcy@S, heartbeat-lost@S, bus-off@S, silent@S.
    #[arg(long, value_name = "KIND@S")]
    pub inject: Vec<String>,
    /// Stop after this many seconds of the plant.
    #[arg(long, value_parser = crate::cli::seconds)]
    pub duration: Option<f64>,
}

/// `tonus can sim-drive`: the drive of `--kind`, or of the session's
/// backend, or of the profile's device.
pub fn sim_drive(namespace: &str, a: &SimDriveArgs) -> anyhow::Result<ExitCode> {
    let profile_kind = |src: &Source| {
        src.deserialize_at::<String>(&["device".into(), "kind".into()])
            .ok()
            .flatten()
    };
    let kind = match (&a.kind, a.session.as_deref(), a.profile.as_deref()) {
        (Some(k), _, _) => k.clone(),
        (None, Some(path), _) => {
            let session = tonus_device::load_session(path, crate::devices::DEVICES)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            let id = a.trainer.as_deref().unwrap_or_default();
            let t = session
                .trainers
                .iter()
                .find(|t| t.id == id)
                .with_context(|| format!("{} has no trainer {id}", path.display()))?;
            match profile_kind(&t.profile_source).as_deref() {
                Some("elbow-pendulum") => "epos2".into(),
                _ => "c620".into(),
            }
        }
        (None, None, Some(path)) => {
            let src = Source::read(path).map_err(|e| anyhow::anyhow!("{e}"))?;
            match profile_kind(&src).as_deref() {
                Some("elbow-pendulum") => "epos2".into(),
                _ => "c620".into(),
            }
        }
        _ => "c620".into(),
    };
    if kind == "epos2" {
        return sim_epos2(namespace, a);
    }
    sim_motor(namespace, a)
}

/// The C620, its M3508 and the elbow trainer's plant on a bus.
fn sim_motor(namespace: &str, a: &SimDriveArgs) -> anyhow::Result<ExitCode> {
    signals::install();
    let (profile, operator, cfg, rate_hz) = match (a.session.as_deref(), a.trainer.as_deref()) {
        (Some(path), Some(id)) => {
            let session = tonus_device::load_session(path, crate::devices::DEVICES)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            let Some(t) = session.trainers.iter().find(|t| t.id == id) else {
                bail!("{} has no trainer {id}", path.display());
            };
            let profile =
                ElbowProfile::load(&t.profile_source).map_err(|e| anyhow::anyhow!("{e}"))?;
            let rom = (
                profile.joint.rom_min_deg.get(),
                profile.joint.rom_max_deg.get(),
            );
            let operator = Operator::load(&session.source, &t.operator_path(), rom)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            let cfg = BackendSection::for_simulated_drive(
                &profile,
                &session.source,
                &t.backend_path(),
                a.bus.as_deref(),
                a.drive_id,
            )?;
            let rate = profile.device.rate_hz.get();
            (profile, operator, cfg, rate)
        }
        (None, None) => {
            let path = a
                .profile
                .as_deref()
                .context("give --profile FILE, or --session FILE --trainer ID")?;
            let src = Source::read(path).map_err(|e| anyhow::anyhow!("{e}"))?;
            let profile = ElbowProfile::load(&src).map_err(|e| anyhow::anyhow!("{e}"))?;
            let rom = (
                profile.joint.rom_min_deg.get(),
                profile.joint.rom_max_deg.get(),
            );
            let empty = Source::from_text("(none)", "");
            let at = [tonus_config::Key::from("operator")];
            let operator = Operator::load(&empty, &at, rom).map_err(|e| anyhow::anyhow!("{e}"))?;
            let cfg = BackendSection::for_simulated_drive(
                &profile,
                &empty,
                &[],
                a.bus.as_deref(),
                a.drive_id,
            )?;
            let rate = profile.device.rate_hz.get();
            (profile, operator, cfg, rate)
        }
        _ => bail!("--session and --trainer go together"),
    };
    let mut bus = cfg.bus.open(namespace)?;
    let name = bus.name().to_string();
    let duration = a.duration.unwrap_or(f64::INFINITY).max(0.0);
    let mut drive = SimDrive::new(&profile, operator, cfg.clone());
    for i in &a.inject {
        let (what, at) = Injection::parse(i).map_err(|e| anyhow::anyhow!("--inject {e}"))?;
        drive.inject(what, at);
    }
    // A drive's microcontroller is never preempted by the host: the
    // simulated one runs above every loop of the session. Ready only once
    // it is there: locking its memory takes tens of ms, in which a drive
    // that had said ready answered nothing, and a driver that started on
    // the word latched "no feedback" after 5 ms.
    let rt = tonus_realtime::enter(
        a.realtime,
        a.lockstep,
        tonus_roles::priority::SIMULATED_DRIVE,
    )
    .map_err(|d| anyhow::anyhow!("sim-drive: {d}"))?;
    // The supervisor waits for this line.
    println!("ready: C620 drive {} on {name}", cfg.drive_id);
    std::io::Write::flush(&mut std::io::stdout())?;
    eprintln!(
        "sim-drive: C620 drive {} on {name}, {}",
        cfg.drive_id,
        if a.lockstep {
            "lockstep"
        } else {
            "real time at the profile's rate"
        }
    );
    eprintln!("sim-drive: real time: {}", rt.line());
    drive.run(
        bus.as_mut(),
        1.0 / rate_hz,
        a.lockstep,
        duration,
        signals::stop_requested,
    )?;
    eprintln!(
        "sim-drive: {} set-points, {} periods of the plant",
        drive.setpoints, drive.steps
    );
    Ok(ExitCode::SUCCESS)
}

/// The EPOS2, its RE 40 and the elbow pendulum's plant on a bus.
fn sim_epos2(namespace: &str, a: &SimDriveArgs) -> anyhow::Result<ExitCode> {
    use tonus_elbow_pendulum::participant::Participant;
    use tonus_elbow_pendulum::profile::PendulumProfile;
    use tonus_elbow_pendulum::sim_drive::{Injection, SimEpos2};
    signals::install();
    let err = |e: tonus_config::ConfigError| anyhow::anyhow!("{e}");
    // Without a session: the participant of every default.
    let default = Source::from_text(
        "(default participant)",
        "[operator]\nkind = \"participant\"\nduration_s = 60.0\n",
    );
    let (profile, src, at_operator, at_backend): (
        _,
        _,
        Vec<tonus_config::Key>,
        Vec<tonus_config::Key>,
    ) = match (a.session.as_deref(), &a.trainer) {
        (Some(path), Some(id)) => {
            let session = tonus_device::load_session(path, crate::devices::DEVICES)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            let t = session
                .trainers
                .iter()
                .find(|t| &t.id == id)
                .with_context(|| format!("{} has no trainer {id}", path.display()))?;
            let profile = PendulumProfile::load(&t.profile_source).map_err(err)?;
            let (o, b) = (t.operator_path(), t.backend_path());
            (profile, session.source, o, b)
        }
        (None, None) => {
            let path = a
                .profile
                .as_deref()
                .context("give --profile FILE, or --session FILE --trainer ID")?;
            let src = Source::read(path).map_err(err)?;
            let profile = PendulumProfile::load(&src).map_err(err)?;
            (
                profile,
                default,
                vec!["operator".into()],
                vec!["backend".into()],
            )
        }
        _ => bail!("--session and --trainer go together"),
    };
    let period = profile.device.period_s();
    let person = Participant::load(&src, &at_operator, period).map_err(err)?;
    let cfg = tonus_elbow_pendulum::backend::BackendSection::for_simulated_drive(
        &profile,
        &src,
        &at_backend,
        a.bus.as_deref(),
        a.drive_id,
    )?;
    let mut bus = cfg.bus.open(namespace)?;
    let name = bus.name().to_string();
    let aux = cfg.drive.aux_encoder.map_or(0x2020, |x| x.0);
    let mut drive = SimEpos2::new(&profile, person, cfg.drive.node, aux)
        .map_err(|e| anyhow::anyhow!("sim-drive: {e}"))?;
    for i in &a.inject {
        let (what, at) = Injection::parse(i).map_err(|e| anyhow::anyhow!("--inject {e}"))?;
        drive.inject(what, at);
    }
    // Ready once at its real-time setting (see `sim_motor`).
    let rt = tonus_realtime::enter(
        a.realtime,
        a.lockstep,
        tonus_roles::priority::SIMULATED_DRIVE,
    )
    .map_err(|d| anyhow::anyhow!("sim-drive: {d}"))?;
    println!("ready: EPOS2 node {} on {name}", cfg.drive.node);
    std::io::Write::flush(&mut std::io::stdout())?;
    eprintln!(
        "sim-drive: EPOS2 node {} on {name}, real time: {}",
        cfg.drive.node,
        rt.line()
    );
    drive.run(
        bus.as_mut(),
        period,
        a.lockstep,
        a.duration.unwrap_or(f64::INFINITY).max(0.0),
        signals::stop_requested,
    )?;
    eprintln!(
        "sim-drive: {} SYNCs, {} periods of the plant",
        drive.syncs, drive.steps
    );
    Ok(ExitCode::SUCCESS)
}
