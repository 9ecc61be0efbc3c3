//! Reading a recording (MCAP, JSON messages) back: what `tonus plot`, the
//! soak and the paper benches that analyse their runs share.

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

/// Whether the file at `path` starts as an MCAP file does.
pub fn is_mcap(path: &std::path::Path) -> bool {
    use std::io::Read;
    let mut head = [0u8; 8];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut head))
        .is_ok_and(|()| head[..] == *MAGIC)
}

impl Recording {
    /// Reads `path`; refuses a file that is not MCAP.
    pub fn open(path: &Path) -> anyhow::Result<Self> {
        // Only a regular file: a device (/dev/zero) or a pipe never ends.
        let meta =
            std::fs::metadata(path).with_context(|| format!("reading {}", path.display()))?;
        if !meta.is_file() {
            bail!(
                "{} is not a regular file; give an MCAP recording",
                path.display()
            );
        }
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

    /// The file ends before its footer: cut short (the recorder stopped
    /// before closing it) or still being written.
    pub fn unfinished(&self) -> bool {
        self.live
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

    /// Refuses a recording in another message format than this tonus
    /// writes ([`crate::FORMAT_VERSION`], in the `format` metadata record):
    /// its fields would read as missing, not as what they are. A live file
    /// whose first records are not written out yet passes.
    pub fn check_format(&self) -> anyhow::Result<()> {
        let want = crate::FORMAT_VERSION.to_string();
        match self
            .metadata()?
            .get("format")
            .and_then(|m| m.get("version"))
        {
            Some(v) if *v == want => Ok(()),
            None if self.live => Ok(()),
            Some(v) => bail!(
                "{} is in tonus recording format {v}; this tonus reads format {want}",
                self.path.display()
            ),
            None => bail!(
                "{} has no format record: it was written by a tonus before format 2 (whose joint fields were named position_rad, whatever the joint) or by another program; this tonus reads format {want}",
                self.path.display()
            ),
        }
    }

    /// How many chunks the file's summary indexes (0: no summary).
    pub fn chunks(&self) -> anyhow::Result<usize> {
        Ok(mcap::Summary::read(&self.bytes)?.map_or(0, |s| s.chunk_indexes.len()))
    }

    /// Hands every message on one of `topics` to `each` (topic, its JSON
    /// bytes), in file order: for a reader that decodes only the fields it
    /// needs. Refuses a file in another format ([`Recording::check_format`]).
    pub fn each_raw(
        &self,
        topics: &[&str],
        mut each: impl FnMut(&str, &[u8]),
    ) -> anyhow::Result<()> {
        self.check_format()?;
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
    /// log time in ns), in file order. Refuses a file in another format
    /// ([`Recording::check_format`]).
    pub fn each(
        &self,
        topics: &[&str],
        mut each: impl FnMut(&str, &serde_json::Value, u64),
    ) -> anyhow::Result<()> {
        self.check_format()?;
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
