//! The station's e-stops: one thread that keeps a session client, and so
//! every trainer's driver-control port, open between requests. An e-stop
//! from the page or over Zenoh is then a publish, a wake-up and the
//! driver's next cycle; nothing waits behind a swap, which runs elsewhere.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// One request: the trainers, and where each one's answer goes.
type Job = (
    Vec<String>,
    tokio::sync::oneshot::Sender<Vec<Result<tonus_client::Estopped, String>>>,
);

/// The handle the web side keeps.
pub struct Estops {
    jobs: std::sync::Mutex<mpsc::Sender<Job>>,
}

/// How often an idle e-stop thread looks whether its session still runs.
const LOOK_EVERY: Duration = Duration::from_millis(500);

impl Estops {
    /// Starts the thread for the session in namespace `base`; it ends when
    /// `stop` is set (and closes its ports then).
    pub fn start(
        base: String,
        stop: Arc<AtomicBool>,
    ) -> std::io::Result<(Self, std::thread::JoinHandle<()>)> {
        let (tx, rx) = mpsc::channel::<Job>();
        let thread = std::thread::Builder::new()
            .name("station-estop".into())
            .spawn(move || serve(&base, &rx, &stop))?;
        Ok((
            Self {
                jobs: std::sync::Mutex::new(tx),
            },
            thread,
        ))
    }

    /// E-stops `trainers` (all at once), each answered on its own.
    pub async fn estop(
        &self,
        trainers: Vec<String>,
    ) -> Vec<Result<tonus_client::Estopped, String>> {
        let n = trainers.len();
        let (tx, rx) = tokio::sync::oneshot::channel();
        let sent = self
            .jobs
            .lock()
            .map_err(|_| "the e-stop thread's queue is poisoned".to_string())
            .and_then(|q| {
                q.send((trainers, tx))
                    .map_err(|_| "the e-stop thread has ended".to_string())
            });
        match sent {
            Ok(()) => rx
                .await
                .unwrap_or_else(|_| vec![Err("the e-stop thread did not answer".into()); n]),
            Err(e) => vec![Err(e); n],
        }
    }
}

fn serve(base: &str, jobs: &mpsc::Receiver<Job>, stop: &AtomicBool) {
    let mut client: Option<tonus_client::Session> = None;
    let mut looked = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        match jobs.recv_timeout(Duration::from_millis(100)) {
            Ok((trainers, answer)) => {
                if client.is_none() {
                    client = tonus_client::Session::connect(base).ok();
                }
                let ids: Vec<&str> = trainers.iter().map(String::as_str).collect();
                let out = match &mut client {
                    Some(c) => c
                        .estop_all(&ids)
                        .into_iter()
                        .map(|r| r.map_err(|e| format!("{e:#}")))
                        .collect(),
                    None => {
                        vec![Err(format!("no session is running in namespace {base}")); ids.len()]
                    }
                };
                let _ = answer.send(out);
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
        // Twice a second: a session that ended is let go of (its
        // namespaces with it), and one that runs has every trainer's ports
        // open before its first e-stop.
        if looked.elapsed() > LOOK_EVERY {
            looked = Instant::now();
            if !tonus_client::is_running(base) {
                client = None;
            } else if client.is_none() {
                client = tonus_client::Session::connect(base).ok();
            }
            if let Some(c) = &mut client {
                c.open_all();
            }
        }
    }
}
