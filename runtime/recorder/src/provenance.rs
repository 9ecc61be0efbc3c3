//! The metadata that says where a recording came from (read back with
//! [`tonus_recorder::reader::Recording`]).

use anyhow::Context;

/// What a recording says about where it came from: the session, the
/// trainer's profile (name, file, SHA-256 of the text), the clock.
pub fn metadata(
    session: &tonus_device::Session,
    trainer: &tonus_device::Trainer,
    clock: tonus_config::Clock,
) -> Vec<(String, std::collections::BTreeMap<String, String>)> {
    let map_of = |pairs: &[(&str, String)]| {
        pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.clone()))
            .collect::<std::collections::BTreeMap<_, _>>()
    };
    let hash = |text: &str| tonus_messages::hex(&tonus_plugin_host::sha256(text.as_bytes()));
    let absolute = |p: &std::path::Path| {
        std::fs::canonicalize(p)
            .unwrap_or_else(|_| p.to_path_buf())
            .display()
            .to_string()
    };
    let device = trainer.profile.device();
    let limits = trainer.profile.limits();
    let list = |items: Vec<String>| items.join(",");
    // What `tonus replay` needs to step the behaviour as the host did.
    let map = tonus_device::joint_map(&trainer.behaviour, &limits).unwrap_or_default();
    let behaviour_dt_s = device.behaviour_decimation() as f64 * device.period_s();
    let replay = map_of(&[
        ("period_ns", device.period_ns().to_string()),
        (
            "behaviour_decimation",
            device.behaviour_decimation().to_string(),
        ),
        ("behaviour_dt_s", behaviour_dt_s.to_string()),
        (
            "behaviour_joints",
            list(map.iter().map(|d| d.to_string()).collect()),
        ),
        (
            "effort_max",
            list(limits.iter().map(|j| j.effort_max.to_string()).collect()),
        ),
        ("shadow_steps", tonus_roles::SHADOW_STEPS.to_string()),
        (
            "fade_steps",
            tonus_device::fade_steps(
                session.file.session.crossfade_ms.get() * 1e-3,
                behaviour_dt_s,
            )
            .to_string(),
        ),
        (
            "plugin_dirs",
            trainer
                .plugin_dirs
                .iter()
                .map(|p| absolute(p))
                .collect::<Vec<_>>()
                .join("\n"),
        ),
    ]);
    vec![
        (
            "session".into(),
            map_of(&[
                ("name", session.file.session.name.clone()),
                ("file", absolute(session.source.path())),
                ("file_sha256", hash(session.source.text())),
                (
                    "clock",
                    match clock {
                        tonus_config::Clock::Realtime => "realtime".into(),
                        tonus_config::Clock::Lockstep => "lockstep".into(),
                    },
                ),
                ("tonus_version", env!("CARGO_PKG_VERSION").into()),
            ]),
        ),
        (
            "trainer".into(),
            map_of(&[
                ("id", trainer.id.clone()),
                ("behaviour", trainer.behaviour.name.clone()),
                ("rate_hz", device.rate_hz.get().to_string()),
                (
                    "behaviour_rate_hz",
                    device.behaviour_rate_hz.get().to_string(),
                ),
            ]),
        ),
        (
            "profile".into(),
            map_of(&[
                ("kind", device.kind.clone()),
                ("description", device.description.clone()),
                ("file", absolute(trainer.profile_source.path())),
                ("file_sha256", hash(trainer.profile_source.text())),
                (
                    "joints",
                    limits
                        .iter()
                        .map(|j| j.name.clone())
                        .collect::<Vec<_>>()
                        .join(","),
                ),
                (
                    "joint_kinds",
                    limits
                        .iter()
                        .map(|j| match j.kind {
                            tonus_device::JointKind::Revolute => "revolute",
                            tonus_device::JointKind::Prismatic => "prismatic",
                        })
                        .collect::<Vec<_>>()
                        .join(","),
                ),
            ]),
        ),
        ("replay".into(), replay),
    ]
}

/// The metadata a recording of trainer `id` of the running session whose
/// status is `s` carries, as a local recording of it would: the session file
/// is read again (the status names it), its devices of the kinds `devices`.
pub fn metadata_of_running(
    s: &tonus_messages::SessionStatus,
    id: &str,
    devices: &[tonus_device::DeviceKind],
) -> anyhow::Result<Vec<(String, std::collections::BTreeMap<String, String>)>> {
    let file = tonus_messages::read_str(&s.session_file);
    anyhow::ensure!(
        !file.is_empty(),
        "the session's status names no session file (its path is longer than 255 bytes)"
    );
    let session = tonus_device::load_session_of(std::path::Path::new(&file), devices, |t| t == id)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let trainer = session
        .trainer(id)
        .with_context(|| format!("no trainer {id:?} in {file}"))?;
    let clock = if s.lockstep == 1 {
        tonus_config::Clock::Lockstep
    } else {
        tonus_config::Clock::Realtime
    };
    Ok(metadata(&session, trainer, clock))
}
