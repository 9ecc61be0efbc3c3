//! `tonus serve`: the instructor's station, a web page that runs the room.
//!
//! A process outside every loop's path. One plain thread ([`watch`]) reads
//! the trainers through iceoryx2 (latest values, 100 samples a second); the
//! web side (axum on a small tokio runtime, in this process only) serves
//! the page, a WebSocket of snapshots at 30 frames a second, and the control
//! actions, each run on a blocking thread through the same code as the
//! terminal commands (`tonus swap`, `estop`, `restart`, `protocol`).
//!
//! Control actions need the station's token, sent in the `X-Tonus-Token`
//! header (never a cookie) and compared in constant time; without it the
//! page is read-only. E-stop needs no token: anyone who can see the page may
//! stop a trainer.

mod act;
pub mod classification;
mod estops;
pub mod hosts;
pub mod plot;
mod protocol;
#[cfg(feature = "zenoh")]
pub mod record;
#[cfg(feature = "zenoh")]
pub mod remote;
pub mod top;
mod watch;
pub mod wire;

use anyhow::{Context, bail};
use axum::Router;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Path as UrlPath, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use tonus_plugin::Value;

#[cfg(not(feature = "zenoh"))]
use hosts::Link;
#[cfg(feature = "zenoh")]
use remote::Link;

/// Frames per second of the page's live view.
const FRAME_HZ: f64 = 30.0;

/// How `tonus serve` was asked to run.
#[derive(clap::Args)]
pub struct Options {
    /// Address to listen on; beyond loopback only with --token-file.
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub listen: String,
    /// The token for control actions: read from this file if it exists,
    /// else made and saved there, readable by you only (default: in
    /// $XDG_RUNTIME_DIR or the temporary directory).
    #[arg(long)]
    pub token_file: Option<PathBuf>,
    #[command(flatten)]
    pub zenoh: hosts::ZenohOptions,
}

/// A parameter's value as a person writes it.
pub fn value_text(v: &Value) -> String {
    match v {
        Value::Number(x) => format!("{x}"),
        Value::Text(t) => t.clone(),
    }
}

struct App {
    base: String,
    token: String,
    view: watch::Shared,
    protocol: Arc<protocol::Protocol>,
    /// Other hosts heard over Zenoh.
    hosts: hosts::SharedHosts,
    /// The Zenoh session, when the station takes part.
    link: Link,
    /// The e-stop thread, with its ports kept open.
    estops: estops::Estops,
    /// The device kinds a session file may name (to read one again).
    #[cfg_attr(not(feature = "zenoh"), allow(dead_code))] // the bridge's metadata
    devices: &'static [tonus_device::DeviceKind],
}

type Shared = Arc<App>;

/// The default token file: owner-only, in the user's runtime directory.
fn default_token_file(base: &str) -> PathBuf {
    let dir = std::env::var_os("XDG_RUNTIME_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(std::env::temp_dir);
    dir.join(format!("tonus-serve-{base}.token"))
}

/// Reads the token from `path`, or makes a new one there (mode 0600); (token, made).
fn token(path: &Path) -> anyhow::Result<(String, bool)> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    if path.exists() {
        if let Some(problem) = tonus_device::token_file_problem(path) {
            bail!("{problem}");
        }
        let t = std::fs::read_to_string(path)
            .with_context(|| format!("reading the token file {}", path.display()))?
            .trim()
            .to_string();
        if t.len() < 16 {
            bail!(
                "the token file {} holds no token of 16 characters or more",
                path.display()
            );
        }
        return Ok((t, false));
    }
    let mut bytes = [0u8; 32];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut bytes))
        .context("reading /dev/urandom for a token")?;
    let t = tonus_messages::hex(&bytes);
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
        .with_context(|| format!("creating the token file {}", path.display()))?;
    writeln!(f, "{t}")?;
    Ok((t, true))
}

/// Equal, in time that does not depend on where they differ.
fn same(a: &[u8], b: &[u8]) -> bool {
    let mut diff = (a.len() ^ b.len()) as u8 | u8::from(a.len() != b.len());
    for (i, x) in a.iter().enumerate() {
        diff |= x ^ b.get(i % b.len().max(1)).copied().unwrap_or(0);
    }
    diff == 0
}

/// `tonus serve`: the station of the session under `base`, whose files
/// name the device kinds `devices`.
pub fn run(
    base: &str,
    o: &Options,
    #[cfg_attr(not(feature = "zenoh"), allow(dead_code))] // the bridge's metadata
    devices: &'static [tonus_device::DeviceKind],
) -> anyhow::Result<ExitCode> {
    let addr: SocketAddr = o.listen.parse().with_context(|| {
        format!(
            "--listen {:?}: write an address and port, e.g. 127.0.0.1:8080",
            o.listen
        )
    })?;
    if !addr.ip().is_loopback() && o.token_file.as_ref().is_none_or(|p| !p.exists()) {
        bail!(
            "listening on {addr}, beyond this machine, needs --token-file FILE naming an existing file \
             with the token (readable by its owner only): anyone on the network could otherwise control the trainers"
        );
    }
    o.zenoh.check()?;
    o.zenoh.warn_clear_text();
    let path = o
        .token_file
        .clone()
        .unwrap_or_else(|| default_token_file(base));
    let (token, made) = token(&path)?;
    tonus_ipc::signals::install();
    let view = watch::Shared::default();
    let stop = Arc::new(AtomicBool::new(false));
    let watcher = {
        let (base, view, stop) = (base.to_string(), view.clone(), stop.clone());
        std::thread::Builder::new()
            .name("station-watch".into())
            .spawn(move || watch::run(base, view, stop))?
    };
    let (estops, estop_thread) = estops::Estops::start(base.to_string(), stop.clone())?;
    let app = Arc::new(App {
        estops,
        devices,
        base: base.to_string(),
        token,
        view,
        protocol: Arc::default(),
        hosts: hosts::SharedHosts::default(),
        link: Link::default(),
    });
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let served = runtime.block_on(async {
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .with_context(|| format!("listening on {addr}"))?;
        let local = listener.local_addr()?;
        // Zenoh first: the first line says the station is up, so a
        // supervisor that waits for it knows the bridge is too.
        app.link.open(&o.zenoh).await?;
        println!("tonus serve: http://{local}/ (namespace {base})");
        if made {
            println!(
                "token for control actions (saved in {}, readable by you only): {}",
                path.display(),
                app.token
            );
        } else {
            println!("token for control actions: the one in {}", path.display());
        }
        app.link.take_part(&app, &o.zenoh);
        use std::io::Write;
        let _ = std::io::stdout().flush();
        let served = axum::serve(listener, router(app.clone()))
            .with_graceful_shutdown(async {
                while !tonus_ipc::signals::stop_requested() {
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
            })
            .await
            .context("serving");
        app.link.close().await;
        served
    });
    app.protocol.cancel();
    stop.store(true, Ordering::Relaxed);
    let _ = watcher.join();
    let _ = estop_thread.join();
    runtime.shutdown_timeout(Duration::from_secs(1));
    served?;
    Ok(ExitCode::SUCCESS)
}

fn router(app: Shared) -> Router {
    Router::new()
        .route(
            "/",
            get(|| async {
                page(
                    "text/html; charset=utf-8",
                    include_str!("assets/index.html"),
                )
            }),
        )
        .route(
            "/app.js",
            get(|| async {
                page(
                    "text/javascript; charset=utf-8",
                    include_str!("assets/app.js"),
                )
            }),
        )
        .route(
            "/style.css",
            get(|| async { page("text/css; charset=utf-8", include_str!("assets/style.css")) }),
        )
        .route("/api/state", get(state))
        .route("/api/live", get(live))
        .route("/api/plugins", get(plugins))
        .route("/api/auth", get(auth))
        .route("/api/estop", post(estop_all))
        .route("/api/trainers/{id}/{action}", post(trainer_action))
        .route("/api/protocol", get(protocol_view))
        .route("/api/protocol/start", post(protocol_start))
        .route("/api/protocol/confirm", post(protocol_confirm))
        .route("/api/protocol/answer", post(protocol_answer))
        .route("/api/protocol/cancel", post(protocol_cancel))
        .route("/api/remote/{host}/{id}/{action}", post(remote_action))
        .route("/api/recordings", get(recordings))
        .route("/api/recordings/{n}/file", get(recording_file))
        .route("/api/recordings/{n}/plot.png", get(recording_plot))
        .with_state(app)
}

fn page(kind: &'static str, body: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, kind),
            (header::CACHE_CONTROL, "no-store"),
        ],
        body,
    )
        .into_response()
}

/// An answer: `ok` and a message, as JSON.
fn answer(code: StatusCode, ok: bool, message: impl Into<String>) -> Response {
    (code, axum::Json(wire::Answer::new(ok, message))).into_response()
}

/// A request that carries the station's token (the `X-Tonus-Token`
/// header), the one check of every control action: a handler that takes it
/// is refused (401) without the token; one whose need depends on the action
/// (an e-stop needs none) takes `Result<Authorized, Refused>`.
struct Authorized;

/// A request without the station's token: a 401 that says where it is.
struct Refused;

impl IntoResponse for Refused {
    fn into_response(self) -> Response {
        answer(
            StatusCode::UNAUTHORIZED,
            false,
            "this action needs the station's token (printed when `tonus serve` started; the X-Tonus-Token header)",
        )
    }
}

impl axum::extract::FromRequestParts<Shared> for Authorized {
    type Rejection = Refused;

    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        app: &Shared,
    ) -> Result<Self, Refused> {
        let given = parts
            .headers
            .get("x-tonus-token")
            .and_then(|v| v.to_str().ok())
            .unwrap_or("");
        if !given.is_empty() && same(given.trim().as_bytes(), app.token.as_bytes()) {
            Ok(Authorized)
        } else {
            Err(Refused)
        }
    }
}

/// Runs `f` on a blocking thread: iceoryx2 and the commands' code are not async.
async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<T, Response> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| answer(StatusCode::INTERNAL_SERVER_ERROR, false, format!("{e}")))
}

fn snapshot(app: &App, after: Option<u64>) -> wire::Frame {
    let Ok(v) = app.view.lock() else {
        return wire::Frame::default();
    };
    let traces = v
        .traces
        .iter()
        .map(|(id, q)| {
            let samples: Vec<[f64; 4]> = q
                .iter()
                .filter(|s| after.is_none_or(|a| s.n > a))
                .map(|s| [s.t_s, s.angle, s.desired, s.measured])
                .collect();
            (id.clone(), samples)
        })
        .collect();
    wire::Frame {
        status: v.status.clone(),
        traces,
        seq: v.seq,
        remote: app.hosts.lock().map(|h| h.view()).unwrap_or_default(),
    }
}

async fn state(State(app): State<Shared>) -> Response {
    axum::Json(snapshot(&app, None)).into_response()
}

async fn live(State(app): State<Shared>, ws: WebSocketUpgrade) -> Response {
    ws.on_upgrade(move |socket| stream(app, socket))
}

/// Snapshots at the frame rate, each with the trace samples since the last.
async fn stream(app: Shared, mut socket: WebSocket) {
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / FRAME_HZ));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut last: Option<u64> = None;
    loop {
        tick.tick().await;
        let frame = snapshot(&app, last);
        if last == Some(frame.seq) {
            continue;
        }
        last = Some(frame.seq);
        let Ok(text) = serde_json::to_string(&frame) else {
            return;
        };
        if socket.send(Message::Text(text.into())).await.is_err() {
            return;
        }
    }
}

async fn auth(_: Authorized) -> Response {
    answer(
        StatusCode::OK,
        true,
        "the token is right: control actions are on",
    )
}

/// The installed behaviours and what they declare (as `tonus plugins`).
async fn plugins() -> Response {
    let list = blocking(|| {
        let search = tonus_plugin_host::SearchPath::standard();
        tonus_plugin_host::installed(search.dirs())
            .into_iter()
            .filter_map(|(_, path)| {
                let lib =
                    tonus_plugin_host::Library::open(&tonus_plugin_host::given(path), None).ok()?;
                let i = lib.info();
                Some(serde_json::json!({
                    "name": i.name,
                    "version": i.version,
                    "description": i.description,
                    "choices": i.choices.iter().map(|c| serde_json::json!({
                        "key": c.key,
                        "help": c.help,
                        "options": c.options.iter().map(|o| o.name.clone()).collect::<Vec<_>>(),
                        "default": c.options.get(c.default_option).map(|o| o.name.clone()),
                    })).collect::<Vec<_>>(),
                    "params": i.params.iter().map(|p| serde_json::json!({
                        "name": p.name,
                        "unit": p.unit,
                        "min": p.min,
                        "max": p.max,
                        "default": p.default_value,
                        "help": p.help,
                    })).collect::<Vec<_>>(),
                }))
            })
            .collect::<Vec<_>>()
    })
    .await;
    match list {
        Ok(l) => axum::Json(serde_json::json!({ "plugins": l })).into_response(),
        Err(r) => r,
    }
}

/// A control action on one trainer of this host (`estop`, `release`,
/// `restart`, `swap`, `set`; see [`act::Act`]). Every one but an e-stop
/// needs the token.
async fn trainer_action(
    State(app): State<Shared>,
    auth: Result<Authorized, Refused>,
    UrlPath((id, action)): UrlPath<(String, String)>,
    body: Option<axum::Json<serde_json::Value>>,
) -> Response {
    let body = body.map_or_else(
        || Ok(wire::ActionBody::default()),
        |b| wire::ActionBody::from_json(&b.0),
    );
    let act = match body.and_then(|b| act::Act::parse(&action, &b)) {
        Ok(a) => a,
        Err(e) => return answer(StatusCode::BAD_REQUEST, false, format!("{e:#}")),
    };
    if act.needs_token()
        && let Err(r) = auth
    {
        return r.into_response();
    }
    // A swap the behaviour host refused is unprocessable; anything else
    // that did not happen conflicts with the trainer's state.
    let failed = if matches!(act, act::Act::Swap { .. } | act::Act::Set { .. }) {
        StatusCode::UNPROCESSABLE_ENTITY
    } else {
        StatusCode::CONFLICT
    };
    let a = run_act(app, id, act).await;
    let code = if a.ok { StatusCode::OK } else { failed };
    (code, axum::Json(a)).into_response()
}

/// Runs `act` on trainer `id` of this host: the answer, with `ok` and
/// `message` whatever happened. An e-stop goes to the e-stop thread; the
/// rest run on a blocking thread with a client of their own.
async fn run_act(app: Shared, id: String, act: act::Act) -> wire::Answer {
    let refused = |e: String| wire::Answer::new(false, e);
    if act == act::Act::Estop {
        return match app.estops.estop(vec![id.clone()]).await.pop() {
            Some(Ok(e)) => wire::Answer::new(true, e.words(&id)),
            Some(Err(e)) => refused(e),
            None => refused("the e-stop thread gave no answer".into()),
        };
    }
    let active = app
        .view
        .lock()
        .ok()
        .and_then(|v| v.latest.get(&id).and_then(|l| l.active));
    let base = app.base.clone();
    let ran = blocking(move || {
        let mut client = tonus_client::Session::connect(&base)?;
        act.run(&mut client, &id, active.as_ref())
    })
    .await;
    match ran {
        Ok(Ok(v)) => v,
        Ok(Err(e)) => refused(format!("{e:#}")),
        Err(_) => refused("the action's thread failed".into()),
    }
}

/// The id of every trainer in the session's latest status.
fn trainer_ids(app: &App) -> Vec<String> {
    app.view
        .lock()
        .map(|v| {
            v.status
                .trainers
                .iter()
                .map(|t| t.report.id.clone())
                .collect()
        })
        .unwrap_or_default()
}

/// Every trainer of the session, each on its own thread at once.
async fn estop_all(State(app): State<Shared>) -> Response {
    let ids = trainer_ids(&app);
    if ids.is_empty() {
        return answer(StatusCode::CONFLICT, false, "no trainer is running");
    }
    let answers = app.estops.estop(ids.clone()).await;
    let failed: Vec<String> = ids
        .iter()
        .zip(answers)
        .filter_map(|(id, a)| a.err().map(|e| format!("{id}: {e}")))
        .collect();
    if failed.is_empty() {
        answer(
            StatusCode::OK,
            true,
            format!("e-stop: {} trainer(s) turned off", ids.len()),
        )
    } else {
        answer(StatusCode::CONFLICT, false, failed.join("; "))
    }
}

/// A control action on another host's trainer, through its bridge: the
/// token the page sent goes with it (the bridge checks it).
async fn remote_action(
    State(app): State<Shared>,
    auth: Result<Authorized, Refused>,
    headers: HeaderMap,
    UrlPath((host, id, action)): UrlPath<(String, String, String)>,
    body: Option<axum::Json<serde_json::Value>>,
) -> Response {
    let body = match body.map_or_else(
        || Ok(wire::ActionBody::default()),
        |b| wire::ActionBody::from_json(&b.0),
    ) {
        Ok(b) => b,
        Err(e) => return answer(StatusCode::BAD_REQUEST, false, format!("{e:#}")),
    };
    // What the bridge will refuse without the token, the station refuses
    // here (an action it does not know, the bridge names).
    if act::Act::parse(&action, &body)
        .ok()
        .is_none_or(|a| a.needs_token())
        && let Err(r) = auth
    {
        return r.into_response();
    }
    let body = wire::ActionBody {
        token: headers
            .get("x-tonus-token")
            .and_then(|v| v.to_str().ok())
            .map(String::from),
        ..body
    };
    let key = wire::Key::Action {
        host: &host,
        trainer: &id,
        action: &action,
    }
    .to_string();
    let payload = serde_json::to_value(&body).unwrap_or_default();
    let Some(answered) = app.link.query(&key, payload).await else {
        return answer(
            StatusCode::CONFLICT,
            false,
            "this station is connected to no other host (--zenoh-connect)",
        );
    };
    match answered.and_then(|v| Ok(serde_json::from_value::<wire::Answer>(v)?)) {
        Ok(a) => {
            let code = if a.ok {
                StatusCode::OK
            } else {
                StatusCode::CONFLICT
            };
            (code, axum::Json(a)).into_response()
        }
        Err(e) => answer(StatusCode::BAD_GATEWAY, false, format!("{e:#}")),
    }
}

async fn protocol_view(State(app): State<Shared>) -> Response {
    axum::Json(app.protocol.view()).into_response()
}

#[derive(serde::Deserialize)]
struct ProtocolStart {
    trainer: String,
    seed: Option<u64>,
}

async fn protocol_start(
    State(app): State<Shared>,
    _: Authorized,
    axum::Json(body): axum::Json<ProtocolStart>,
) -> Response {
    match app
        .protocol
        .start(app.base.clone(), body.trainer, body.seed)
    {
        Ok(()) => answer(StatusCode::OK, true, "the test started"),
        Err(m) => answer(StatusCode::CONFLICT, false, m),
    }
}

async fn protocol_confirm(State(app): State<Shared>, _: Authorized) -> Response {
    match app.protocol.confirm() {
        Ok(()) => answer(StatusCode::OK, true, "the trial started"),
        Err(m) => answer(StatusCode::CONFLICT, false, m),
    }
}

#[derive(serde::Deserialize)]
struct ProtocolAnswer {
    answer: String,
}

async fn protocol_answer(
    State(app): State<Shared>,
    _: Authorized,
    axum::Json(body): axum::Json<ProtocolAnswer>,
) -> Response {
    match app.protocol.answer(&body.answer) {
        Ok(()) => answer(StatusCode::OK, true, "answer taken"),
        Err(m) => answer(StatusCode::UNPROCESSABLE_ENTITY, false, m),
    }
}

async fn protocol_cancel(State(app): State<Shared>, _: Authorized) -> Response {
    app.protocol.cancel();
    answer(StatusCode::OK, true, "the test is being stopped")
}

/// The session's recordings: each trainer's MCAP, and the results saved beside them.
fn recording_list(app: &App) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = app
        .view
        .lock()
        .map(|v| {
            v.status
                .trainers
                .iter()
                .map(|t| t.report.recording.clone())
                .collect::<Vec<_>>()
        })
        .unwrap_or_default()
        .into_iter()
        .filter(|r| !r.is_empty())
        .map(PathBuf::from)
        .collect();
    let results: Vec<PathBuf> = files
        .iter()
        .map(|f| f.with_extension("classification.json"))
        .filter(|f| f.exists())
        .collect();
    files.extend(results);
    files
}

async fn recordings(State(app): State<Shared>) -> Response {
    let list: Vec<serde_json::Value> = recording_list(&app)
        .iter()
        .enumerate()
        .map(|(n, f)| {
            let mcap = f.extension().is_some_and(|e| e == "mcap");
            serde_json::json!({
                "n": n,
                "path": f.display().to_string(),
                "name": f.file_name().map(|s| s.to_string_lossy().into_owned()),
                "bytes": std::fs::metadata(f).map(|m| m.len()).ok(),
                "kind": if mcap { "mcap" } else { "result" },
                "file": format!("/api/recordings/{n}/file"),
                "plot": mcap.then(|| format!("/api/recordings/{n}/plot.png")),
            })
        })
        .collect();
    axum::Json(serde_json::json!({ "recordings": list })).into_response()
}

fn nth_recording(app: &App, n: usize) -> Result<PathBuf, Response> {
    recording_list(app)
        .get(n)
        .cloned()
        .ok_or_else(|| answer(StatusCode::NOT_FOUND, false, format!("no recording {n}")))
}

async fn recording_file(State(app): State<Shared>, UrlPath(n): UrlPath<usize>) -> Response {
    let path = match nth_recording(&app, n) {
        Ok(p) => p,
        Err(r) => return r,
    };
    match tokio::fs::read(&path).await {
        Ok(bytes) => {
            let name = path
                .file_name()
                .map_or_else(|| "recording".into(), |s| s.to_string_lossy().into_owned());
            (
                [
                    (header::CONTENT_TYPE, "application/octet-stream".to_string()),
                    (
                        header::CONTENT_DISPOSITION,
                        format!("attachment; filename=\"{name}\""),
                    ),
                ],
                bytes,
            )
                .into_response()
        }
        Err(e) => answer(
            StatusCode::NOT_FOUND,
            false,
            format!("{}: {e}", path.display()),
        ),
    }
}

/// The plot `tonus plot` makes of a recording.
async fn recording_plot(State(app): State<Shared>, UrlPath(n): UrlPath<usize>) -> Response {
    let path = match nth_recording(&app, n) {
        Ok(p) => p,
        Err(r) => return r,
    };
    let made = blocking(move || -> anyhow::Result<Vec<u8>> {
        let traces = crate::plot::read(&path, None)?;
        let out =
            std::env::temp_dir().join(format!("tonus-station-plot-{}-{n}.png", std::process::id()));
        let title = path
            .file_name()
            .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
        crate::plot::draw(&traces, &title, &out)?;
        let bytes = std::fs::read(&out)?;
        let _ = std::fs::remove_file(&out);
        Ok(bytes)
    })
    .await;
    match made {
        Ok(Ok(png)) => ([(header::CONTENT_TYPE, "image/png")], png).into_response(),
        Ok(Err(e)) => answer(StatusCode::CONFLICT, false, format!("{e:#}")),
        Err(r) => r,
    }
}

#[cfg(test)]
mod tests {
    use super::same;

    #[test]
    fn tokens_compare_equal_only_when_equal() {
        assert!(same(b"abcdef0123456789", b"abcdef0123456789"));
        assert!(!same(b"abcdef0123456789", b"abcdef0123456788"));
        assert!(!same(b"abcdef012345678", b"abcdef0123456789"));
        assert!(!same(b"", b"abcdef0123456789"));
        assert!(!same(b"abcdef0123456789x", b"abcdef0123456789"));
    }
}
