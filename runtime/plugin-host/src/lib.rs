//! Loading behaviour plugins.
//!
//! ```no_run
//! use tonus_plugin_host::{Library, SearchPath};
//! let plugins = SearchPath::standard();
//! let found = plugins.find("lead-pipe").unwrap();
//! let lib = Library::open(&found, None).unwrap();
//! let values = lib.info().resolve(&[]).unwrap();
//! let mut instance = lib.instantiate(&values).unwrap();
//! let mut out = tonus_plugin::Output::default();
//! let _ = instance.step(&tonus_plugin::Input::default(), &mut out);
//! ```

#![warn(missing_docs)]

use std::ffi::c_void;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use tonus_messages::hex;
use tonus_plugin::{ABI_VERSION, ENTRY_SYMBOL, Input, Output, PluginInfo, VTable, Value};

/// Why a plugin file was refused; always names the file.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadError {
    /// The file.
    pub path: PathBuf,
    /// What is wrong.
    pub reason: String,
}

impl fmt::Display for LoadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "plugin {}: {}", self.path.display(), self.reason)
    }
}

impl std::error::Error for LoadError {}

/// A loaded plugin library with its declaration.
pub struct Library {
    // Field order: the table points into the library, which drops last.
    vtable: *const VTable,
    info: PluginInfo,
    path: PathBuf,
    sha256: Sha256,
    _lib: libloading::Library,
}

// SAFETY: the table is immutable 'static data of the library, which stays
// loaded as long as this value; plugins may be created, stepped and destroyed
// from different threads (the ABI says so).
unsafe impl Send for Library {}
// SAFETY: as above; nothing here is mutated after opening.
unsafe impl Sync for Library {}

static COPIES: AtomicU64 = AtomicU64::new(0);

/// A plugin file's identity: the SHA-256 of its bytes.
pub type Sha256 = [u8; 32];

/// SHA-256 of `bytes`.
pub fn sha256(bytes: &[u8]) -> Sha256 {
    use sha2::Digest;
    sha2::Sha256::digest(bytes).into()
}

/// Copies `source` to a new file `to` through one 64 KiB buffer: the
/// SHA-256 of what was copied, and whether it begins as an ELF file does.
fn copy_hashing(source: &mut std::fs::File, to: &Path) -> Result<(Sha256, bool), String> {
    use sha2::Digest;
    use std::io::{Read, Write};
    let mut out =
        std::fs::File::create(to).map_err(|e| format!("cannot copy to {}: {e}", to.display()))?;
    let mut hash = sha2::Sha256::new();
    let mut buf = vec![0u8; 64 * 1024];
    let (mut head, mut head_len) = ([0u8; 4], 0);
    loop {
        let n = match source.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(format!("cannot read: {e}")),
        };
        let chunk = &buf[..n];
        let take = chunk.len().min(4 - head_len);
        head[head_len..head_len + take].copy_from_slice(&chunk[..take]);
        head_len += take;
        hash.update(chunk);
        out.write_all(chunk)
            .map_err(|e| format!("cannot copy to {}: {e}", to.display()))?;
    }
    out.flush()
        .map_err(|e| format!("cannot copy to {}: {e}", to.display()))?;
    Ok((hash.finalize().into(), head_len == 4 && head == *b"\x7fELF"))
}

/// Parses 64 hex digits (either case) into a digest.
pub fn parse_sha256(text: &str) -> Option<Sha256> {
    let t = text.trim();
    if t.len() != 64 || !t.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    let mut out = [0u8; 32];
    for (i, o) in out.iter_mut().enumerate() {
        *o = u8::from_str_radix(&t[2 * i..2 * i + 2], 16).ok()?;
    }
    Some(out)
}

impl Library {
    /// Opens a plugin found on the search path (off the loop's thread: this
    /// reads and copies the file and runs the dynamic loader). With `pin`,
    /// a file whose SHA-256 differs is refused before anything of it runs.
    pub fn open(found: &Found, pin: Option<&Sha256>) -> Result<Arc<Library>, LoadError> {
        let path = found.path();
        let err = |reason: String| LoadError {
            path: path.to_path_buf(),
            reason,
        };
        // Load a private copy: a rebuild that rewrites the file in place would
        // otherwise change code under a running loop. The copy is unlinked as
        // soon as it is mapped. What is hashed and checked is what was
        // copied, through one small buffer: the whole file read into memory
        // (4.5 MB a debug build's plugin) stayed in the heap of a host that
        // had loaded plugins before, its allocator's threshold for giving
        // memory back raised by the first (the soak saw a host grow 4.4 MB).
        let mut source = std::fs::File::open(path).map_err(|e| err(format!("cannot read: {e}")))?;
        let dir = std::env::temp_dir().join(format!("tonus-plugins-{}", std::process::id()));
        std::fs::create_dir_all(&dir)
            .map_err(|e| err(format!("cannot create {}: {e}", dir.display())))?;
        let n = COPIES.fetch_add(1, Ordering::SeqCst);
        let file = path
            .file_name()
            .map(|f| f.to_string_lossy().to_string())
            .unwrap_or_default();
        let copy = dir.join(format!("{n}-{file}"));
        let refused = |reason: String| {
            let _ = std::fs::remove_file(&copy);
            let _ = std::fs::remove_dir(&dir);
            err(reason)
        };
        let (digest, elf) = copy_hashing(&mut source, &copy).map_err(refused)?;
        if !elf {
            return Err(refused("not a shared library (no ELF header)".into()));
        }
        if let Some(pin) = pin
            && *pin != digest
        {
            return Err(refused(format!(
                "its sha256 is {}, but the session pins {}; refused before loading",
                hex(&digest),
                hex(pin)
            )));
        }
        // SAFETY: loading a library runs its initializers; that is the contract of a plugin.
        let lib = unsafe { libloading::Library::new(&copy) };
        let _ = std::fs::remove_file(&copy);
        let _ = std::fs::remove_dir(&dir);
        let lib = lib.map_err(|e| err(format!("not a loadable shared library: {e}")))?;
        // SAFETY: the symbol's type is the ABI's entry point.
        let entry: libloading::Symbol<unsafe extern "C" fn() -> *const VTable> =
            unsafe { lib.get(ENTRY_SYMBOL) }.map_err(|_| {
                err(format!(
                    "missing symbol `{}`: not a tonus plugin (export it with export_behaviour! or from C)",
                    String::from_utf8_lossy(ENTRY_SYMBOL)
                ))
            })?;
        // SAFETY: calling the plugin's entry point, which takes nothing.
        let vtable = unsafe { entry() };
        if vtable.is_null() {
            return Err(err("tonus_plugin_entry returned NULL".into()));
        }
        // SAFETY: non-null; the first two fields are read before trusting the layout.
        let (abi, size) = unsafe { ((*vtable).abi_version, (*vtable).size) };
        if abi != ABI_VERSION {
            return Err(err(format!(
                "ABI version {abi}, but this host speaks version {ABI_VERSION}; rebuild the plugin against this tonus"
            )));
        }
        // A table from before a field was appended is shorter: what it
        // lacks takes its default (an activity: passive).
        if (size as usize) < tonus_plugin::VTABLE_V1_SIZE {
            return Err(err(format!(
                "its table is {size} bytes, the ABI's is at least {}",
                tonus_plugin::VTABLE_V1_SIZE
            )));
        }
        // SAFETY: a version-1 table of the right size from a loaded library.
        let info = unsafe { PluginInfo::from_vtable(&*vtable) };
        info.validate()
            .map_err(|e| err(format!("flawed declaration: {e}")))?;
        Ok(Arc::new(Library {
            vtable,
            info,
            path: path.to_path_buf(),
            sha256: digest,
            _lib: lib,
        }))
    }

    /// The plugin's declaration.
    pub fn info(&self) -> &PluginInfo {
        &self.info
    }

    /// The file it was opened from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// SHA-256 of the file as it was loaded.
    pub fn sha256(&self) -> &Sha256 {
        &self.sha256
    }

    /// Creates an instance from resolved values (see [`PluginInfo::resolve`]).
    pub fn instantiate(self: &Arc<Self>, values: &[f64]) -> Result<Instance, String> {
        let mut message = [0u8; 256];
        // SAFETY: the table is valid while `self` lives; the buffer is writable.
        let ptr = unsafe {
            ((*self.vtable).create)(
                values.as_ptr(),
                values.len(),
                message.as_mut_ptr() as *mut std::ffi::c_char,
                message.len(),
            )
        };
        if ptr.is_null() {
            let end = message
                .iter()
                .position(|&b| b == 0)
                .unwrap_or(message.len());
            let text = String::from_utf8_lossy(&message[..end]).to_string();
            return Err(format!(
                "plugin {} refused its parameters: {}",
                self.path.display(),
                if text.is_empty() {
                    "no reason given".into()
                } else {
                    text
                }
            ));
        }
        Ok(Instance {
            lib: Arc::clone(self),
            ptr,
        })
    }
}

/// A live behaviour instance; destroyed (by its plugin) on drop.
pub struct Instance {
    lib: Arc<Library>,
    ptr: *mut c_void,
}

// SAFETY: the ABI allows create, step and destroy on different threads; an
// instance is used by one thread at a time (it is moved, never shared).
unsafe impl Send for Instance {}

impl Instance {
    /// One step; returns the plugin's code (0 is success). No allocation.
    pub fn step(&mut self, input: &Input, output: &mut Output) -> i32 {
        // SAFETY: `ptr` came from this library's create and is alive.
        unsafe { ((*self.lib.vtable).step)(self.ptr, input, output) }
    }

    /// Back to its initial state.
    pub fn reset(&mut self) {
        // SAFETY: as in `step`.
        unsafe { ((*self.lib.vtable).reset)(self.ptr) }
    }

    /// The library it belongs to.
    pub fn library(&self) -> &Arc<Library> {
        &self.lib
    }
}

impl Drop for Instance {
    fn drop(&mut self) {
        // SAFETY: destroyed once, with the library still loaded (we hold an Arc).
        unsafe { ((*self.lib.vtable).destroy)(self.ptr) }
    }
}

/// Where plugins are looked for, and the only places they load from:
/// `TONUS_PLUGIN_PATH` (colon-separated), the directory of the running
/// executable (where cargo puts the workspace's plugins) and its `plugins/`
/// subdirectory, then the folders a session or profile declares.
#[derive(Debug, Clone)]
pub struct SearchPath {
    dirs: Vec<PathBuf>,
    /// What a relative plugin path is relative to (the session file's folder).
    base: PathBuf,
}

/// A plugin file on the search path: the only thing [`Library::open`] takes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Found(PathBuf);

impl Found {
    /// The file.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl SearchPath {
    /// The standard directories, with relative paths taken from the working directory.
    pub fn standard() -> Self {
        Self {
            dirs: standard_dirs(),
            base: PathBuf::from("."),
        }
    }

    /// The standard directories, then `declared` (already resolved against
    /// the file that declared them); relative plugin paths resolve against `base`.
    pub fn with(declared: &[PathBuf], base: &Path) -> Self {
        let mut dirs = standard_dirs();
        dirs.extend(declared.iter().cloned());
        Self {
            dirs,
            base: base.to_path_buf(),
        }
    }

    /// The directories, in order.
    pub fn dirs(&self) -> &[PathBuf] {
        &self.dirs
    }

    /// Adds a directory at the front (`tonus plugins --path DIR`).
    pub fn prepend(&mut self, dir: PathBuf) {
        self.dirs.insert(0, dir);
    }

    /// Finds behaviour `name`: a plugin name looked up on the directories,
    /// or a path to a library (contains '/' or ends in `.so`, relative to
    /// the session file), which must lie in one of the directories. Nothing
    /// is opened; a file elsewhere is refused before any of its code can run.
    pub fn find(&self, name: &str) -> Result<Found, String> {
        if name.contains('/') || name.ends_with(".so") {
            return self.check_path(name);
        }
        let file = library_file_name(name);
        for d in &self.dirs {
            let p = d.join(&file);
            if p.is_file() {
                return Ok(Found(std::fs::canonicalize(&p).unwrap_or(p)));
            }
        }
        let known: Vec<String> = installed(&self.dirs).into_iter().map(|(n, _)| n).collect();
        Err(format!(
            "no plugin named {name:?} (looked for {file} in {}); installed: {}",
            self.describe(),
            if known.is_empty() {
                "none (build them: cargo build --workspace)".into()
            } else {
                known.join(", ")
            }
        ))
    }

    fn check_path(&self, name: &str) -> Result<Found, String> {
        let p = self.base.join(name);
        let meta = std::fs::metadata(&p)
            .map_err(|_| format!("plugin file {} does not exist", p.display()))?;
        if !meta.is_file() {
            return Err(format!("plugin file {} is not a regular file", p.display()));
        }
        let real =
            std::fs::canonicalize(&p).map_err(|e| format!("plugin file {}: {e}", p.display()))?;
        let parent = real.parent().map(Path::to_path_buf).unwrap_or_default();
        let allowed = self
            .dirs
            .iter()
            .filter_map(|d| std::fs::canonicalize(d).ok())
            .any(|d| d == parent);
        if !allowed {
            return Err(format!(
                "plugin file {} is not on the plugin search path ({}); plugins load only from there: \
                 add its folder to `plugin_dirs` in [session] or TONUS_PLUGIN_PATH",
                p.display(),
                self.describe()
            ));
        }
        Ok(Found(real))
    }

    fn describe(&self) -> String {
        self.dirs
            .iter()
            .map(|d| d.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// `TONUS_PLUGIN_PATH`, then the executable's directory and its `plugins/`,
/// and for an installed `bin/tonus` the package's `lib/tonus/plugins`
/// (`/usr/lib/tonus/plugins` for `/usr/bin/tonus`).
fn standard_dirs() -> Vec<PathBuf> {
    let mut dirs: Vec<PathBuf> = std::env::var_os("TONUS_PLUGIN_PATH")
        .map(|v| {
            std::env::split_paths(&v)
                .filter(|p| !p.as_os_str().is_empty())
                .collect()
        })
        .unwrap_or_default();
    if let Ok(exe) = std::env::current_exe()
        && let Some(dir) = exe.parent()
    {
        // Test binaries live in target/<profile>/deps; the plugins one level up.
        if dir.ends_with("deps")
            && let Some(up) = dir.parent()
        {
            dirs.push(up.to_path_buf());
        }
        dirs.push(dir.to_path_buf());
        dirs.push(dir.join("plugins"));
        if dir.ends_with("bin")
            && let Some(prefix) = dir.parent()
        {
            dirs.push(prefix.join("lib/tonus/plugins"));
        }
    }
    dirs
}

/// The file name a plugin crate named `tonus-plugin-<name>` builds to.
pub fn library_file_name(name: &str) -> String {
    format!("libtonus_plugin_{}.so", name.replace('-', "_"))
}

/// A library in a directory the user named on the command line
/// (`tonus plugins --path DIR`): that is their choice of where to load from.
pub fn given(path: PathBuf) -> Found {
    Found(path)
}

/// Every shared library in `dir` (for `tonus plugins --path DIR`).
pub fn libraries_in(dir: &Path) -> Vec<PathBuf> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|d| {
            d.flatten()
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|x| x == "so"))
                .collect()
        })
        .unwrap_or_default();
    out.sort();
    out
}

/// Installed plugins on `dirs`: (name, path), by their file names.
pub fn installed(dirs: &[PathBuf]) -> Vec<(String, PathBuf)> {
    let mut out: Vec<(String, PathBuf)> = Vec::new();
    for d in dirs {
        let Ok(entries) = std::fs::read_dir(d) else {
            continue;
        };
        let mut here: Vec<(String, PathBuf)> = entries
            .flatten()
            .filter_map(|e| {
                let file = e.file_name().to_string_lossy().to_string();
                let name = file.strip_prefix("libtonus_plugin_")?.strip_suffix(".so")?;
                Some((name.replace('_', "-"), e.path()))
            })
            .collect();
        here.sort();
        for (n, p) in here {
            if !out.iter().any(|(m, _)| m == &n) {
                out.push((n, p));
            }
        }
    }
    out
}

/// A session's `[trainer.behaviour]` entries (without `name` and the host's
/// own keys) as parameter entries; a value of the wrong type is refused with
/// its key.
pub fn entries_from_toml(table: &toml::Table) -> Result<Vec<(String, Value)>, (String, String)> {
    let mut out = Vec::new();
    for (k, v) in table {
        let value = match v {
            toml::Value::Float(f) => Value::Number(*f),
            toml::Value::Integer(i) => Value::Number(*i as f64),
            toml::Value::String(s) => Value::Text(s.clone()),
            other => {
                return Err((
                    k.clone(),
                    format!("`{k}` must be a number or a word, not {}", other.type_str()),
                ));
            }
        };
        out.push((k.clone(), value));
    }
    Ok(out)
}

/// `KEY=VALUE` words from a command line as parameter entries.
pub fn entries_from_args(args: &[String]) -> Result<Vec<(String, Value)>, String> {
    args.iter()
        .map(|a| {
            let (k, v) = a
                .split_once('=')
                .ok_or_else(|| format!("`{a}` is not KEY=VALUE"))?;
            let v = v.trim().trim_matches('"');
            // Words that parse as floats ("nan", "inf") stay words.
            let value = match v.parse::<f64>() {
                Ok(n) if n.is_finite() && !v.ends_with('+') => Value::Number(n),
                _ => Value::Text(v.to_string()),
            };
            Ok((k.trim().to_string(), value))
        })
        .collect()
}

/// Resolution errors as one message.
pub fn explain(errors: &[tonus_plugin::ParamError]) -> String {
    errors
        .iter()
        .map(|e| e.to_string())
        .collect::<Vec<_>>()
        .join("; ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn command_line_entries() {
        let e = entries_from_args(&[
            "mas=1+".into(),
            "catch_angle_deg=95".into(),
            "mode=nan".into(),
        ])
        .unwrap();
        assert_eq!(e[2], ("mode".into(), Value::Text("nan".into())));
        assert_eq!(e[0], ("mas".into(), Value::Text("1+".into())));
        assert_eq!(e[1], ("catch_angle_deg".into(), Value::Number(95.0)));
        assert!(entries_from_args(&["oops".into()]).is_err());
    }

    #[test]
    fn sha256_is_fips_180() {
        // FIPS 180-2 appendix B.1 and the empty message.
        assert_eq!(
            hex(&sha256(b"abc")),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        assert_eq!(
            hex(&sha256(b"")),
            "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"
        );
        let d = sha256(b"abc");
        assert_eq!(parse_sha256(&hex(&d).to_uppercase()), Some(d));
        assert_eq!(parse_sha256("abc"), None);
    }

    #[test]
    fn refuses_files_that_are_not_libraries() {
        let dir = std::env::temp_dir().join(format!("tonus-ph-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("notes.so");
        std::fs::write(&p, "hello").unwrap();
        let e = Library::open(&given(p), None).err().unwrap();
        assert!(
            e.to_string().contains("notes.so") && e.reason.contains("not a shared library"),
            "{e}"
        );
        let e = Library::open(&given(dir.join("missing.so")), None)
            .err()
            .unwrap();
        assert!(e.reason.contains("cannot read"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
