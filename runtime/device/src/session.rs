//! Loading profiles and sessions through the devices that own their sections.

use crate::{DeviceKind, Profile};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use tonus_config::{
    ConfigError, ConfigErrors, Key, ProfileHeader, SessionFile, Source, TrainerEntry,
};

/// The behaviour a trainer starts with: a name and its parameters.
#[derive(Debug, Clone)]
pub struct BehaviourSpec {
    /// Plugin (or built-in) name.
    pub name: String,
    /// Every other key of `[trainer.behaviour]`.
    pub params: toml::Table,
}

/// One trainer of a loaded session.
pub struct Trainer {
    /// Position in the session's `[[trainer]]` list.
    pub index: usize,
    /// Unique id on the host.
    pub id: String,
    /// The profile's file.
    pub profile_source: Source,
    /// The validated profile.
    pub profile: Box<dyn Profile>,
    /// The starting behaviour.
    pub behaviour: BehaviourSpec,
    /// How long the operator's movements last.
    pub natural_duration_s: f64,
    /// Plugin folders the session and the profile declare, resolved against
    /// their files (the search path adds them to the standard directories).
    pub plugin_dirs: Vec<std::path::PathBuf>,
}

impl Trainer {
    /// Where `[trainer.operator]` of this trainer sits in the session file.
    pub fn operator_path(&self) -> Vec<Key> {
        vec!["trainer".into(), self.index.into(), "operator".into()]
    }

    /// Where `[trainer.backend]` of this trainer sits in the session file.
    pub fn backend_path(&self) -> Vec<Key> {
        vec!["trainer".into(), self.index.into(), "backend".into()]
    }

    /// Where `[trainer.controller]` of this trainer sits in the session file.
    pub fn controller_path(&self) -> Vec<Key> {
        vec!["trainer".into(), self.index.into(), "controller".into()]
    }
}

/// A validated session.
pub struct Session {
    /// The session file.
    pub source: Source,
    /// Its common sections.
    pub file: SessionFile,
    /// Its trainers, in order.
    pub trainers: Vec<Trainer>,
}

impl Session {
    /// How long the session runs: `session.duration_s`, else the longest operator.
    pub fn duration_s(&self) -> f64 {
        match self.file.session.duration_s {
            Some(d) => d.get(),
            None => self
                .trainers
                .iter()
                .map(|t| t.natural_duration_s)
                .fold(0.0, f64::max),
        }
    }

    /// The trainer with `id`.
    pub fn trainer(&self, id: &str) -> Option<&Trainer> {
        self.trainers.iter().find(|t| t.id == id)
    }

    /// Every trainer's recording for `template` (`tonus run --record`, else
    /// the session's `record`, relative to the session file), with
    /// `{trainer}`, `{session}` and `{time}` replaced ([`recording_file`]);
    /// `stamp` is the run's start (`{time}`). Empty when nothing is recorded.
    pub fn recordings(&self, template: Option<&Path>, stamp: &str) -> Vec<(String, PathBuf)> {
        let template = template.map(Path::to_path_buf).or_else(|| {
            self.file
                .session
                .record
                .as_ref()
                .map(|r| self.source.resolve(r))
        });
        let Some(template) = template else {
            return Vec::new();
        };
        self.trainers
            .iter()
            .map(|t| {
                let name = &self.file.session.name;
                let n = self.trainers.len();
                (
                    t.id.clone(),
                    recording_file(&template, name, &t.id, n, stamp),
                )
            })
            .collect()
    }

    /// The files of this run a recording never replaces: the session file
    /// and every trainer's profile.
    pub fn own_files(&self) -> Vec<PathBuf> {
        std::iter::once(self.source.path().to_path_buf())
            .chain(
                self.trainers
                    .iter()
                    .map(|t| t.profile_source.path().to_path_buf()),
            )
            .collect()
    }

    /// Why any of this run's recordings may not be written (see
    /// [`recording_target_problem`]), as (trainer, problem).
    pub fn recording_problems(
        &self,
        template: Option<&Path>,
        overwrite: bool,
        stamp: &str,
    ) -> Vec<(String, String)> {
        let own = self.own_files();
        let mut seen = BTreeSet::new();
        let mut problems = Vec::new();
        for (id, path) in self.recordings(template, stamp) {
            if !seen.insert(path.clone()) {
                problems.push((
                    id,
                    format!(
                        "{} is the recording of another trainer too; put {{trainer}} in the name",
                        path.display()
                    ),
                ));
                continue;
            }
            if let Some(p) = recording_path_problem(&path)
                .or_else(|| recording_target_problem(&path, overwrite, &own))
            {
                problems.push((id, p));
            }
        }
        problems
    }
}

/// The first bytes of every MCAP file.
pub const MCAP_MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// A trainer's recording for `template`: `{trainer}` becomes its id,
/// `{session}` the session's name and `{time}` `stamp` (the run's start,
/// `20261218-225445`); with several trainers and no `{trainer}`, `-<id>`
/// goes before the extension (`run.mcap` → `run-left.mcap`).
pub fn recording_file(
    template: &Path,
    session: &str,
    id: &str,
    trainers: usize,
    stamp: &str,
) -> PathBuf {
    let text = template.to_string_lossy();
    let named = text.contains("{trainer}");
    let text = text
        .replace("{trainer}", id)
        .replace("{session}", session)
        .replace("{time}", stamp);
    let path = PathBuf::from(text);
    if named || trainers <= 1 {
        return path;
    }
    let stem = path
        .file_stem()
        .map_or_else(|| "recording".into(), |s| s.to_string_lossy().into_owned());
    let name = match path.extension() {
        Some(ext) => format!("{stem}-{id}.{}", ext.to_string_lossy()),
        None => format!("{stem}-{id}"),
    };
    path.with_file_name(name)
}

/// Why a recording may not be written over what is at `path`: it is one of
/// `own` (the run's session or a profile: never); it is not a regular file,
/// or not an MCAP recording (never: a recording replaces only a
/// recording); it is a recording and `overwrite` was not asked.
pub fn recording_target_problem(path: &Path, overwrite: bool, own: &[PathBuf]) -> Option<String> {
    let meta = match std::fs::symlink_metadata(path) {
        Ok(m) => m,
        Err(_) => return None,
    };
    let canonical = std::fs::canonicalize(path).ok();
    if own.iter().any(|f| {
        std::fs::canonicalize(f)
            .ok()
            .is_some_and(|f| Some(&f) == canonical.as_ref())
    }) {
        return Some(format!(
            "{} is a file of this run (its session or a profile); a recording never replaces it",
            path.display()
        ));
    }
    if !meta.file_type().is_file() {
        return Some(format!(
            "{} exists and is not a regular file; a recording never replaces it",
            path.display()
        ));
    }
    if !is_mcap(path) {
        return Some(format!(
            "{} exists and is not an MCAP recording; a recording never replaces it (choose another name)",
            path.display()
        ));
    }
    (!overwrite).then(|| {
        format!(
            "{} exists; to replace it give --overwrite (or record_overwrite = true under [session]), \
             or put {{time}} in the name (for example \"{{session}}-{{trainer}}-{{time}}.mcap\")",
            path.display()
        )
    })
}

/// Whether `path` starts as an MCAP file does.
pub fn is_mcap(path: &Path) -> bool {
    use std::io::Read;
    let mut head = [0u8; 8];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut head))
        .is_ok_and(|()| &head == MCAP_MAGIC)
}

/// What a checked file turned out to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileKind {
    /// A robot profile (`[device]`).
    Profile,
    /// A session (`[session]`, `[[trainer]]`).
    Session,
}

/// Reads and validates a profile.
pub fn load_profile(
    source: &Source,
    kinds: &[DeviceKind],
) -> Result<Box<dyn Profile>, ConfigError> {
    let header: ProfileHeader = source.deserialize()?;
    let kind_name = header.device.kind.as_str();
    let Some(kind) = kinds.iter().find(|k| k.name == kind_name) else {
        let known: Vec<&str> = kinds.iter().map(|k| k.name).collect();
        return Err(source.error_at(
            &["device".into(), "kind".into()],
            format!(
                "no device crate named {kind_name:?}; known: {}",
                known.join(", ")
            ),
        ));
    };
    header.device.check(source)?;
    let profile = (kind.load)(source)?;
    check_joint_limits(source, &profile.limits())?;
    Ok(profile)
}

/// The fastest a revolute joint of a person can be made to move, rad/s
/// (about 2900 °/s: beyond the fastest elbow extension measured, about
/// 2500 °/s in a baseball pitch). A speed limit above it never trips.
pub const MAX_REVOLUTE_SPEED_RAD_S: f64 = 50.0;
/// The same for a prismatic joint, m/s.
pub const MAX_PRISMATIC_SPEED_M_S: f64 = 5.0;
/// The farthest a revolute joint's range of motion may reach either side
/// of zero: one turn.
pub const MAX_REVOLUTE_POSITION_RAD: f64 = core::f64::consts::TAU;
/// The same for a prismatic joint: a metre either side.
pub const MAX_PRISMATIC_POSITION_M: f64 = 1.0;

/// Every device's limits bind: a speed limit no joint of a person reaches,
/// or a range of motion past a turn (a metre), protects nobody. The
/// effort limits are the device crate's: only it knows its actuator.
fn check_joint_limits(source: &Source, limits: &[crate::JointLimits]) -> Result<(), ConfigError> {
    // The key as the profile writes it: `[joint]` or the j-th `[[joint]]`,
    // in whichever unit it chose.
    let key_of = |j: usize, names: &[&str]| -> Vec<Key> {
        let tables: [Vec<Key>; 2] = [vec!["joint".into()], vec!["joint".into(), j.into()]];
        for t in &tables {
            for n in names {
                let mut k = t.clone();
                k.push((*n).into());
                if source.has(&k) {
                    return k;
                }
            }
        }
        vec!["joint".into()]
    };
    // A value in the unit its key is written in.
    let written = |key: &[Key], si: f64| -> (String, f64) {
        let deg = matches!(key.last(), Some(Key::Name(n)) if n.contains("_deg"));
        if deg {
            ("°".into(), si.to_degrees())
        } else {
            (String::new(), si)
        }
    };
    for (j, l) in limits.iter().enumerate() {
        let (speed, position, si_speed, si_position, reach) = match l.kind {
            crate::JointKind::Revolute => (
                MAX_REVOLUTE_SPEED_RAD_S,
                MAX_REVOLUTE_POSITION_RAD,
                "rad/s",
                "rad",
                "one turn",
            ),
            crate::JointKind::Prismatic => (
                MAX_PRISMATIC_SPEED_M_S,
                MAX_PRISMATIC_POSITION_M,
                "m/s",
                "m",
                "a metre",
            ),
        };
        if !(0.0..=speed).contains(&l.velocity_max) {
            let key = key_of(
                j,
                &[
                    "velocity_limit_rad_s",
                    "velocity_limit_deg_s",
                    "velocity_limit_m_s",
                ],
            );
            let (unit, value) = written(&key, l.velocity_max);
            let (_, bound) = written(&key, speed);
            let unit = if unit.is_empty() {
                si_speed.to_string()
            } else {
                "°/s".into()
            };
            return Err(source.error_at(
                &key,
                format!(
                    "joint {}: a speed limit of {} {unit} never trips: no joint of a person \
                     moves faster than {} {unit}; at most that",
                    l.name,
                    tonus_config::sig6(value),
                    tonus_config::sig6(bound)
                ),
            ));
        }
        for (si, names) in [
            (l.position_min, ["rom_min_rad", "rom_min_deg", "rom_min_m"]),
            (l.position_max, ["rom_max_rad", "rom_max_deg", "rom_max_m"]),
        ] {
            if !(-position..=position).contains(&si) {
                let key = key_of(j, &names);
                let (unit, value) = written(&key, si);
                let (_, bound) = written(&key, position);
                let unit = if unit.is_empty() {
                    si_position.to_string()
                } else {
                    unit
                };
                return Err(source.error_at(
                    &key,
                    format!(
                        "joint {}: {} {unit} is beyond what a mechanism reaches; a range of \
                         motion lies within ±{} {unit} ({reach})",
                        l.name,
                        tonus_config::sig6(value),
                        tonus_config::sig6(bound),
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// The id that names a session's own namespace; no trainer may take it.
pub const RESERVED_ID: &str = "host";

fn valid_id(id: &str) -> bool {
    !id.is_empty()
        && id.len() <= 32
        && id
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-')
        && !id.starts_with('-')
}

/// Reads and validates a session and every profile it names.
pub fn load_session(path: &Path, kinds: &[DeviceKind]) -> Result<Session, ConfigErrors> {
    load_session_of(path, kinds, |_| true)
}

/// The `[session]` table's checks that need the whole file: groups,
/// recording, step budget, station and Zenoh.
fn check_session_section(source: &Source, file: &SessionFile, errors: &mut Vec<ConfigError>) {
    if let Some(size) = file.session.group_size {
        let at = ["session".into(), "group_size".into()];
        if !(1..=tonus_config::MAX_GROUP_SIZE).contains(&size) {
            errors.push(source.error_at(
                &at,
                format!(
                    "group_size must be 1 to {} trainers (got {size})",
                    tonus_config::MAX_GROUP_SIZE
                ),
            ));
        } else if file.session.isolation(file.trainer.len()) == tonus_config::Isolation::Trainer {
            errors.push(source.error_at(
                &at,
                "group_size applies only with isolation = \"group\" (each trainer runs alone with \"trainer\")",
            ));
        }
    }
    if let Some(record) = &file.session.record {
        check_record(source, record, errors);
    }
    let budget = file.session.step_budget_us.get();
    if budget > MAX_STEP_BUDGET_US {
        errors.push(source.error_at(
            &["session".into(), "step_budget_us".into()],
            format!(
                "{budget} µs is longer than the host waits for a step that hangs; at most {MAX_STEP_BUDGET_US} µs"
            ),
        ));
    }
    if let Some(serve) = &file.session.serve {
        check_serve(
            source,
            serve,
            file.session.serve_token_file.as_deref(),
            errors,
        );
    } else {
        let s = &file.session;
        for (key, given) in [
            ("serve_token_file", s.serve_token_file.is_some()),
            ("zenoh_listen", !s.zenoh_listen.is_empty()),
            ("zenoh_connect", !s.zenoh_connect.is_empty()),
            ("zenoh_config", s.zenoh_config.is_some()),
            ("zenoh_host", s.zenoh_host.is_some()),
            ("zenoh_rate_hz", s.zenoh_rate_hz.is_some()),
        ] {
            if given {
                errors.push(source.error_at(
                    &["session".into(), key.into()],
                    "is for the station; set `serve` too (for example serve = \"127.0.0.1:8080\")",
                ));
            }
        }
    }
    check_zenoh(source, &file.session, errors);
}

/// Trainer `entry` (the session's `index`th) with its profile, operator,
/// controller and backend read and checked; its plugin folders after the
/// session's (`session_dirs`; a folder that is not one goes to `errors`).
fn trainer_of(
    source: &Source,
    index: usize,
    entry: &TrainerEntry,
    kinds: &[DeviceKind],
    session_dirs: &[PathBuf],
    errors: &mut Vec<ConfigError>,
) -> Result<Trainer, ConfigError> {
    let at = |k: &str| -> Vec<Key> { vec!["trainer".into(), index.into(), k.into()] };
    let behaviour = match entry.behaviour.get("name") {
        Some(toml::Value::String(name)) => {
            let mut params = entry.behaviour.clone();
            params.remove("name");
            BehaviourSpec {
                name: name.clone(),
                params,
            }
        }
        _ => {
            return Err(source.error_at(
                &at("behaviour"),
                "[trainer.behaviour] needs `name = \"...\"` (a plugin, or \"safe\")",
            ));
        }
    };
    let profile_path = source.resolve(&entry.profile);
    let profile_source = match Source::read(&profile_path) {
        Ok(s) => s,
        Err(e) => {
            return Err(source.error_at(
                &at("profile"),
                format!("profile {}: {}", profile_path.display(), e.message),
            ));
        }
    };
    if let Ok(t) = profile_source.deserialize::<toml::Table>()
        && (t.contains_key("session") || t.contains_key("trainer"))
        && !t.contains_key("device")
    {
        return Err(source.error_at(
            &at("profile"),
            format!(
                "{} is a session file, not a profile: name a robot's profile (a file with [device], such as profiles/elbow-trainer.toml)",
                profile_path.display()
            ),
        ));
    }
    let profile = load_profile(&profile_source, kinds)?;
    let natural_duration_s = profile
        .simulate(source, &at("operator"))?
        .natural_duration_s;
    profile.controller(source, &at("controller"))?;
    profile.backend(source, &at("backend"))?;
    let mut plugin_dirs = session_dirs.to_vec();
    plugin_dirs.extend(declared_dirs(
        &profile_source,
        "device",
        &profile.device().plugin_dirs,
        errors,
    ));
    Ok(Trainer {
        index,
        id: entry.id.clone(),
        profile_source,
        profile,
        behaviour,
        natural_duration_s,
        plugin_dirs,
    })
}

/// Reads a session and validates the trainers `serve` selects by id (a role
/// process loads only what it serves: no profile, simulation or controller
/// of another trainer is built). The others are left out of `trainers`.
pub fn load_session_of(
    path: &Path,
    kinds: &[DeviceKind],
    serve: impl Fn(&str) -> bool,
) -> Result<Session, ConfigErrors> {
    let source = Source::read(path)?;
    let table: toml::Table = source.deserialize()?;
    if table.get("trainer").is_some_and(|v| !v.is_array()) {
        return Err(ConfigErrors::from(source.error_at(
            &["trainer".into()],
            "`trainer` must be a list of tables: write [[trainer]] (two brackets), one per trainer, not [trainer]",
        )));
    }
    let file: SessionFile = source.deserialize()?;
    let mut errors = Vec::new();
    if file.trainer.is_empty() {
        errors.push(source.error_at(
            &["session".into()],
            "a session needs at least one [[trainer]]",
        ));
    }
    if file.trainer.len() > tonus_messages::MAX_TRAINERS {
        errors.push(source.error_at(
            &["trainer".into(), tonus_messages::MAX_TRAINERS.into()],
            format!(
                "a session runs at most {} trainers; this one lists {} (split it into sessions with their own --namespace)",
                tonus_messages::MAX_TRAINERS,
                file.trainer.len()
            ),
        ));
        // Before any profile is read: a session this large is refused as it is.
        return Err(ConfigErrors(errors));
    }
    check_session_section(&source, &file, &mut errors);
    let session_dirs = declared_dirs(&source, "session", &file.session.plugin_dirs, &mut errors);
    let mut seen = BTreeSet::new();
    let mut trainers = Vec::new();
    for (index, entry) in file.trainer.iter().enumerate() {
        let at = |k: &str| -> Vec<Key> { vec!["trainer".into(), index.into(), k.into()] };
        if !valid_id(&entry.id) {
            errors.push(source.error_at(
                &at("id"),
                format!(
                    "trainer id {:?} must be 1-32 lowercase letters, digits or '-' (for example \"elbow-1\")",
                    entry.id
                ),
            ));
            continue;
        }
        if entry.id == RESERVED_ID {
            errors.push(source.error_at(
                &at("id"),
                format!(
                    "trainer id {RESERVED_ID:?} is reserved for the session's own namespace; choose another (for example \"{RESERVED_ID}-1\")"
                ),
            ));
            continue;
        }
        if !seen.insert(entry.id.clone()) {
            errors.push(source.error_at(
                &at("id"),
                format!(
                    "trainer id {:?} is used twice; ids must be unique",
                    entry.id
                ),
            ));
            continue;
        }
        if !serve(&entry.id) {
            continue;
        }
        match trainer_of(&source, index, entry, kinds, &session_dirs, &mut errors) {
            Ok(t) => trainers.push(t),
            Err(e) => errors.push(e),
        }
    }
    check_buses(&source, &trainers, &mut errors);
    if !errors.is_empty() {
        return Err(ConfigErrors(errors));
    }
    Ok(Session {
        source,
        file,
        trainers,
    })
}

/// The buses the trainers' backends share: their load and their frames
/// ([`crate::bus::check`]), each problem placed at a trainer's backend.
fn check_buses(source: &Source, trainers: &[Trainer], errors: &mut Vec<ConfigError>) {
    let backends: Vec<(&Trainer, crate::Backend)> = trainers
        .iter()
        .filter_map(|t| Some((t, t.profile.backend(source, &t.backend_path()).ok()?)))
        .collect();
    let uses: Vec<crate::bus::BusUse<'_>> = backends
        .iter()
        .map(|(t, backend)| crate::bus::BusUse {
            trainer: &t.id,
            rate_hz: t.profile.device().rate_hz.get(),
            backend,
        })
        .collect();
    for (i, why) in crate::bus::check(&uses) {
        let index = backends[i].0.index;
        errors.push(source.error_at(&["trainer".into(), index.into(), "backend".into()], why));
    }
}

/// `[table] plugin_dirs` of `source`, resolved against it; a folder that
/// does not exist is an error at its entry.
fn declared_dirs(
    source: &Source,
    table: &str,
    written: &[String],
    errors: &mut Vec<ConfigError>,
) -> Vec<std::path::PathBuf> {
    let mut dirs = Vec::new();
    for (i, d) in written.iter().enumerate() {
        let dir = source.resolve(d);
        if !dir.is_dir() {
            errors.push(source.error_at(
                &[table.into(), "plugin_dirs".into(), i.into()],
                format!("plugin folder {} does not exist", dir.display()),
            ));
        }
        dirs.push(dir);
    }
    dirs
}

/// `[session] serve`: an address and port; beyond loopback only with a
/// token file that exists.
fn check_serve(
    source: &Source,
    serve: &str,
    token_file: Option<&str>,
    errors: &mut Vec<ConfigError>,
) {
    let at = ["session".into(), "serve".into()];
    match serve.parse::<std::net::SocketAddr>() {
        Err(_) => errors.push(source.error_at(
            &at,
            format!("{serve:?} is no address and port; write for example \"127.0.0.1:8080\""),
        )),
        Ok(addr) if !addr.ip().is_loopback() => match token_file {
            None => errors.push(source.error_at(
                &at,
                format!(
                    "{addr} is beyond this machine: set serve_token_file to a file with the station's token \
                     (readable by its owner only), or listen on 127.0.0.1"
                ),
            )),
            Some(f) if !source.resolve(f).exists() => errors.push(source.error_at(
                &["session".into(), "serve_token_file".into()],
                format!("{} does not exist", source.resolve(f).display()),
            )),
            Some(_) => {}
        },
        Ok(_) => {}
    }
    // The station refuses a token file others can read: so does `check`.
    if let Some(problem) = token_file.and_then(|f| token_file_problem(&source.resolve(f))) {
        errors.push(source.error_at(&["session".into(), "serve_token_file".into()], problem));
    }
}

/// Why `e` is no Zenoh endpoint the station can listen on or connect to
/// (`tcp/HOST:PORT` or `tls/HOST:PORT`, HOST an IP address, `[IPv6]` or a
/// host name), if it is not. `check` and `tonus serve` apply it alike.
pub fn zenoh_endpoint_problem(e: &str) -> Option<String> {
    let ok = e.split_once('/').is_some_and(|(proto, addr)| {
        matches!(proto, "tcp" | "tls")
            && addr.rsplit_once(':').is_some_and(|(h, p)| {
                p.parse::<u16>().is_ok()
                    && (h.parse::<std::net::IpAddr>().is_ok()
                        || h.strip_prefix('[')
                            .and_then(|h| h.strip_suffix(']'))
                            .is_some_and(|h| h.parse::<std::net::Ipv6Addr>().is_ok())
                        || host_name_ok(h))
            })
    });
    (!ok).then(|| {
        format!(
            "{e:?} is no Zenoh endpoint; write PROTOCOL/HOST:PORT over tcp or tls, \
             for example \"tcp/0.0.0.0:7447\" or \"tls/bench-3.lab:7447\""
        )
    })
}

/// A DNS host name: labels of letters, digits and '-', joined by '.'.
fn host_name_ok(h: &str) -> bool {
    h.len() <= 253
        && h.split('.').all(|label| {
            !label.is_empty()
                && label.len() <= 63
                && !label.starts_with('-')
                && label.chars().all(|c| c.is_ascii_alphanumeric() || c == '-')
        })
}

/// Why `h` cannot name this host under `tonus/` (a key-expression chunk of
/// letters, digits, '-', '_' and '.', not only dots), if it cannot.
pub fn zenoh_host_problem(h: &str) -> Option<String> {
    let ok = !h.is_empty()
        && h.len() <= 253
        && h.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
        && !h.chars().all(|c| c == '.');
    (!ok).then(|| {
        format!(
            "{:?}: a host name holds letters, digits, '-', '_' and '.' (not only dots), at most 253 of them",
            shorten(h)
        )
    })
}

/// Why the station cannot take its token from `path`, if it exists and it
/// cannot: not a regular file, another user's, or readable by others. A
/// file that does not exist is not a problem (the station writes it).
pub fn token_file_problem(path: &Path) -> Option<String> {
    use std::os::unix::fs::MetadataExt;
    let meta = std::fs::metadata(path).ok()?;
    if !meta.is_file() {
        return Some(format!(
            "{} is not a file; name a file that holds the token (or none yet: the station writes one)",
            path.display()
        ));
    }
    // SAFETY: geteuid has no preconditions.
    let me = unsafe { libc::geteuid() };
    if meta.uid() != me {
        return Some(format!(
            "the token file {} belongs to another user; use your own",
            path.display()
        ));
    }
    if meta.mode() & 0o077 != 0 {
        return Some(format!(
            "the token file {} can be read by others (mode {:o}); chmod 600 it",
            path.display(),
            meta.mode() & 0o777
        ));
    }
    None
}

/// At most 60 characters of a user's text, for a message.
fn shorten(text: &str) -> String {
    if text.chars().count() <= 60 {
        text.to_string()
    } else {
        format!("{}…", text.chars().take(60).collect::<String>())
    }
}

/// `[session] zenoh_*`: endpoints `PROTOCOL/HOST:PORT` over TCP or TLS, a
/// configuration file that exists, a host name a key expression can hold,
/// a rate the bridge can keep.
fn check_zenoh(source: &Source, s: &tonus_config::SessionSection, errors: &mut Vec<ConfigError>) {
    for (key, list) in [
        ("zenoh_listen", &s.zenoh_listen),
        ("zenoh_connect", &s.zenoh_connect),
    ] {
        for (i, e) in list.iter().enumerate() {
            if let Some(problem) = zenoh_endpoint_problem(e) {
                errors.push(source.error_at(&["session".into(), key.into(), i.into()], problem));
            }
        }
    }
    if let Some(f) = &s.zenoh_config
        && !source.resolve(f).is_file()
    {
        errors.push(source.error_at(
            &["session".into(), "zenoh_config".into()],
            format!("{} does not exist", source.resolve(f).display()),
        ));
    }
    if let Some(problem) = s.zenoh_host.as_deref().and_then(zenoh_host_problem) {
        errors.push(source.error_at(&["session".into(), "zenoh_host".into()], problem));
    }
    if let Some(r) = s.zenoh_rate_hz
        && !(1.0..=1000.0).contains(&r.get())
    {
        errors.push(source.error_at(
            &["session".into(), "zenoh_rate_hz".into()],
            format!(
                "{} Hz: the bridge publishes from 1 to 1000 states a second (the loop's rate)",
                r.get()
            ),
        ));
    }
}

/// The longest `step_budget_us`: 100 ms (a step that has not returned
/// after 150 ms is a hang; a budget beyond that binds nothing).
pub const MAX_STEP_BUDGET_US: f64 = 100_000.0;

/// `[session] record`: a file name in a folder that exists.
fn check_record(source: &Source, record: &str, errors: &mut Vec<ConfigError>) {
    let path = if record.trim().is_empty() {
        std::path::PathBuf::new()
    } else {
        source.resolve(record)
    };
    if let Some(problem) = recording_path_problem(&path) {
        errors.push(source.error_at(&["session".into(), "record".into()], problem));
    }
}

/// Why `path` cannot be written as a recording, if it cannot: it names no
/// file, it is a folder, or the folder it is in does not exist (the session's
/// `record` and `tonus run --record` are checked alike, before anything starts).
pub fn recording_path_problem(path: &Path) -> Option<String> {
    let text = path.to_string_lossy();
    if text.trim().is_empty() {
        return Some("names no file; give an MCAP file (for example \"run.mcap\")".into());
    }
    if text.ends_with('/') || path.is_dir() {
        return Some(format!(
            "{} is a folder; name a file in it (for example \"run.mcap\")",
            path.display()
        ));
    }
    let folder = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    (!folder.is_dir()).then(|| format!("the folder {} does not exist", folder.display()))
}

/// Validates a profile or a session, whichever `path` holds.
pub fn check_file(path: &Path, kinds: &[DeviceKind]) -> Result<FileKind, ConfigErrors> {
    let source = Source::read(path)?;
    let table: toml::Table = source.deserialize()?;
    if table.contains_key("session") || table.contains_key("trainer") {
        load_session(path, kinds).map(|_| FileKind::Session)
    } else if table.contains_key("device") {
        load_profile(&source, kinds)
            .map(|_| FileKind::Profile)
            .map_err(ConfigErrors::from)
    } else {
        Err(ConfigErrors::from(source.error_at(
            &[],
            "neither a profile (no [device] table) nor a session (no [session] table)",
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_recording_is_named_for_its_session_trainer_and_time() {
        let f = |t: &str, n| recording_file(Path::new(t), "lab", "left", n, "20261218-225445");
        assert_eq!(f("run.mcap", 1), Path::new("run.mcap"));
        assert_eq!(f("d/run.mcap", 2), Path::new("d/run-left.mcap"));
        assert_eq!(f("d/run", 2), Path::new("d/run-left"));
        assert_eq!(
            f("{session}-{trainer}-{time}.mcap", 2),
            Path::new("lab-left-20261218-225445.mcap")
        );
        // {session} and {time} alone still tell trainers apart.
        assert_eq!(f("{session}.mcap", 2), Path::new("lab-left.mcap"));
    }

    #[test]
    fn only_an_earlier_recording_may_be_replaced_and_only_when_asked() {
        let dir = std::env::temp_dir().join(format!("tonus-rectarget-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let new = dir.join("new.mcap");
        let old = dir.join("old.mcap");
        std::fs::write(&old, b"\x89MCAP0\r\n...").unwrap();
        let text = dir.join("notes.txt");
        std::fs::write(&text, "keep").unwrap();
        let own = dir.join("session.toml");
        std::fs::write(&own, "[session]").unwrap();
        let owns = [own.clone()];
        assert_eq!(recording_target_problem(&new, false, &owns), None);
        assert!(
            recording_target_problem(&old, false, &owns)
                .unwrap()
                .contains("--overwrite")
        );
        assert_eq!(recording_target_problem(&old, true, &owns), None);
        for (path, says) in [
            (&text, "not an MCAP recording"),
            (&own, "a file of this run"),
            (&dir, "not a regular file"),
        ] {
            for overwrite in [false, true] {
                let p = recording_target_problem(path, overwrite, &owns).unwrap();
                assert!(p.contains(says), "{}: {p}", path.display());
            }
        }
        // The same file by another name is still the run's.
        let again = dir.join(".").join("session.toml");
        assert!(recording_target_problem(&again, true, &owns).is_some());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
