//! A bench's scratch directory: removed, with whatever the bench's sessions
//! left in `/dev/shm`, however the bench ends.

use std::path::{Path, PathBuf};

/// `$TMPDIR/tonus-<name>-<pid>`, and the shared-memory prefix of its sessions.
pub struct Scratch {
    path: PathBuf,
    shm_prefix: String,
}

impl Scratch {
    /// Creates the directory; `shm_prefix` names the sessions' namespaces.
    pub fn new(name: &str, shm_prefix: String) -> anyhow::Result<Self> {
        let path = std::env::temp_dir().join(format!("tonus-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&path)?;
        Ok(Self { path, shm_prefix })
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
        // Only namespaces in which nothing lives any more: never a running session's.
        let prefix = &self.shm_prefix;
        tonus_ipc::remove_dead_namespaces(|base| base.starts_with(prefix.as_str()));
    }
}
