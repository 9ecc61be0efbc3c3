//! Reading tonus recordings (MCAP, JSON messages): what `tonus plot` and the
//! benches that analyse their runs share.

use anyhow::{Context, bail};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A recording read into memory.
pub struct Recording {
    path: PathBuf,
    bytes: Vec<u8>,
}

impl Recording {
    /// Reads `path`; refuses a file that is not MCAP.
    pub fn open(path: &Path) -> anyhow::Result<Self> {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        // The MCAP magic (format version 0).
        if !bytes.starts_with(b"\x89MCAP0\r\n") {
            bail!("{} is not an MCAP file", path.display());
        }
        Ok(Self {
            path: path.to_path_buf(),
            bytes,
        })
    }

    /// The metadata records, by name.
    pub fn metadata(&self) -> anyhow::Result<BTreeMap<String, BTreeMap<String, String>>> {
        let mut out = BTreeMap::new();
        if let Some(summary) = mcap::Summary::read(&self.bytes)? {
            for index in &summary.metadata_indexes {
                if let Ok(meta) = mcap::read::metadata(&self.bytes, index) {
                    out.insert(meta.name, meta.metadata);
                }
            }
        }
        Ok(out)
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
            let m =
                message.with_context(|| format!("a damaged record in {}", self.path.display()))?;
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
            let m =
                message.with_context(|| format!("a damaged record in {}", self.path.display()))?;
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
