//! Tonus recordings (MCAP, JSON messages): reading them (what `tonus plot`
//! and the benches that analyse their runs share), and the metadata that
//! says where one came from.

use anyhow::{Context, bail};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A recording read into memory.
pub struct Recording {
    path: PathBuf,
    bytes: Vec<u8>,
    /// Still being written (no closing magic yet): read up to its last
    /// whole record, without the summary it does not have yet.
    live: bool,
}

const MAGIC: &[u8] = b"\x89MCAP0\r\n";

impl Recording {
    /// Reads `path`; refuses a file that is not MCAP.
    pub fn open(path: &Path) -> anyhow::Result<Self> {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        // The MCAP magic (format version 0).
        if !bytes.starts_with(MAGIC) {
            bail!("{} is not an MCAP file", path.display());
        }
        Ok(Self {
            path: path.to_path_buf(),
            live: bytes.len() < 2 * MAGIC.len() || !bytes.ends_with(MAGIC),
            bytes,
        })
    }

    /// The metadata records, by name.
    pub fn metadata(&self) -> anyhow::Result<BTreeMap<String, BTreeMap<String, String>>> {
        let mut out = BTreeMap::new();
        if self.live {
            // No summary yet: the metadata records as they come.
            for record in mcap::read::LinearReader::new(&self.bytes)? {
                match record {
                    Ok(mcap::records::Record::Metadata(m)) => {
                        out.insert(m.name, m.metadata);
                    }
                    Ok(_) => {}
                    Err(_) => break,
                }
            }
            return Ok(out);
        }
        if let Some(summary) = mcap::Summary::read(&self.bytes)? {
            for index in &summary.metadata_indexes {
                if let Ok(meta) = mcap::read::metadata(&self.bytes, index) {
                    out.insert(meta.name, meta.metadata);
                }
            }
        }
        Ok(out)
    }

    /// A message read; in a live file the first record that fails to read
    /// is where writing has got to (None), in a closed one it is damage.
    fn whole<'a>(
        &self,
        message: Result<mcap::Message<'a>, mcap::McapError>,
    ) -> anyhow::Result<Option<mcap::Message<'a>>> {
        match message {
            Ok(m) => Ok(Some(m)),
            Err(_) if self.live => Ok(None),
            Err(e) => {
                Err(e).with_context(|| format!("a damaged record in {}", self.path.display()))
            }
        }
    }

    /// How many chunks the file's summary indexes (0: no summary).
    pub fn chunks(&self) -> anyhow::Result<usize> {
        Ok(mcap::Summary::read(&self.bytes)?.map_or(0, |s| s.chunk_indexes.len()))
    }

    /// Hands every message on one of `topics` to `each` (topic, its JSON
    /// bytes), in file order: for a reader that decodes only the fields it needs.
    pub fn each_raw(
        &self,
        topics: &[&str],
        mut each: impl FnMut(&str, &[u8]),
    ) -> anyhow::Result<()> {
        for message in mcap::MessageStream::new(&self.bytes)? {
            let Some(m) = self.whole(message)? else { break };
            let topic = m.channel.topic.as_str();
            if topics.contains(&topic) {
                each(topic, &m.data);
            }
        }
        Ok(())
    }

    /// Hands every message on one of `topics` to `each` (topic, decoded JSON,
    /// log time in ns), in file order.
    pub fn each(
        &self,
        topics: &[&str],
        mut each: impl FnMut(&str, &serde_json::Value, u64),
    ) -> anyhow::Result<()> {
        for message in mcap::MessageStream::new(&self.bytes)? {
            let Some(m) = self.whole(message)? else { break };
            let topic = m.channel.topic.as_str();
            if !topics.contains(&topic) {
                continue;
            }
            let v: serde_json::Value = serde_json::from_slice(&m.data)
                .with_context(|| format!("a {topic} message that is not JSON"))?;
            each(topic, &v, m.log_time);
        }
        Ok(())
    }
}

/// What a recording says about where it came from: the session, the
/// trainer's profile (name, file, SHA-256 of the text), the clock.
pub fn metadata(
    session: &tonus_device::Session,
    trainer: &tonus_device::Trainer,
    clock: tonus_config::Clock,
) -> Vec<(String, std::collections::BTreeMap<String, String>)> {
    let map = |pairs: &[(&str, String)]| {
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
    vec![
        (
            "session".into(),
            map(&[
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
            map(&[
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
            map(&[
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
    ]
}

/// The metadata a recording of trainer `id` of the running session whose
/// status is `s` carries, as a local recording of it would: the session file
/// is read again (the status names it).
pub fn metadata_of_running(
    s: &tonus_messages::SessionStatus,
    id: &str,
) -> anyhow::Result<Vec<(String, std::collections::BTreeMap<String, String>)>> {
    let file = tonus_messages::read_str(&s.session_file);
    anyhow::ensure!(
        !file.is_empty(),
        "the session's status names no session file (its path is longer than 255 bytes)"
    );
    let session =
        tonus_device::load_session_of(std::path::Path::new(&file), crate::devices::DEVICES, |t| {
            t == id
        })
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
