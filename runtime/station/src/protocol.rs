//! The classification test run from the page: the same test as
//! `tonus protocol classification` (order, swaps, result, where it is
//! saved), with the investigator's confirmation and the trainee's answers
//! coming from the browser.

use crate::classification::{Investigator, Judgement, parse_judgement};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

/// Where a test stands, as the page shows it.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ProtocolView {
    /// `idle`, `swapping`, `confirm` (the trial is on the trainer; the
    /// investigator starts it), `answer` (the trainee's judgement is
    /// wanted), `done`, `failed`.
    pub phase: String,
    /// The trainer under test.
    pub trainer: String,
    /// The order's seed.
    pub seed: u64,
    /// The current trial, from 1.
    pub trial: usize,
    /// Trials in all.
    pub total: usize,
    /// The condition on the trainer (the investigator's view; the trainee
    /// does not see this page).
    pub condition: String,
    /// Answers so far: (trial, condition, answer).
    pub answers: Vec<(usize, String, String)>,
    /// The result at the end (as `tonus protocol classification --json`).
    pub result: Option<serde_json::Value>,
    /// Where the result was saved.
    pub saved_to: Option<String>,
    /// Why the test stopped, when it failed.
    pub error: Option<String>,
}

/// What the browser has sent and the test thread waits for.
#[derive(Default)]
struct Inbox {
    confirmed: bool,
    answer: Option<Judgement>,
    cancelled: bool,
}

/// One test at a time, shared by the handlers and the test's thread.
#[derive(Default)]
pub struct Protocol {
    view: Mutex<ProtocolView>,
    inbox: Mutex<Inbox>,
    wake: Condvar,
}

impl Protocol {
    /// The current view.
    pub fn view(&self) -> ProtocolView {
        self.view.lock().map(|v| v.clone()).unwrap_or_default()
    }

    fn set(&self, f: impl FnOnce(&mut ProtocolView)) {
        if let Ok(mut v) = self.view.lock() {
            f(&mut v);
        }
    }

    /// Starts a test on `trainer` in a thread of its own; refused while one runs.
    pub fn start(
        self: &Arc<Self>,
        base: String,
        trainer: String,
        seed: Option<u64>,
    ) -> Result<(), String> {
        {
            let mut v = self
                .view
                .lock()
                .map_err(|_| "the protocol state is poisoned")?;
            if matches!(v.phase.as_str(), "swapping" | "confirm" | "answer") {
                return Err(format!("a test is running on trainer {}", v.trainer));
            }
            let seed = seed.unwrap_or_else(crate::classification::clock_seed);
            *v = ProtocolView {
                phase: "swapping".into(),
                trainer: trainer.clone(),
                seed,
                total: crate::classification::order(seed).len(),
                ..ProtocolView::default()
            };
        }
        if let Ok(mut i) = self.inbox.lock() {
            *i = Inbox::default();
        }
        let me = Arc::clone(self);
        let seed = self.view().seed;
        std::thread::spawn(move || {
            let mut investigator = Web(Arc::clone(&me));
            match crate::classification::run_test(
                &base,
                &trainer,
                Some(seed),
                None,
                &mut investigator,
            ) {
                Ok((result, saved)) => me.set(|v| {
                    v.phase = "done".into();
                    v.result = Some(result);
                    v.saved_to = Some(saved.display().to_string());
                }),
                Err(e) => me.set(|v| {
                    v.phase = "failed".into();
                    v.error = Some(format!("{e:#}"));
                }),
            }
        });
        Ok(())
    }

    /// The investigator starts the trial on the trainer.
    pub fn confirm(&self) -> Result<(), String> {
        if self.view().phase != "confirm" {
            return Err("no trial is waiting to start".into());
        }
        let mut i = self
            .inbox
            .lock()
            .map_err(|_| "the protocol state is poisoned")?;
        i.confirmed = true;
        self.wake.notify_all();
        Ok(())
    }

    /// The trainee's judgement, in the words `tonus protocol` takes; a
    /// judgement it would refuse is refused with its message.
    pub fn answer(&self, text: &str) -> Result<(), String> {
        if self.view().phase != "answer" {
            return Err("no trial is waiting for an answer".into());
        }
        let j = parse_judgement(text)?;
        let mut i = self
            .inbox
            .lock()
            .map_err(|_| "the protocol state is poisoned")?;
        i.answer = Some(j);
        self.set(|v| {
            let (trial, condition) = (v.trial, v.condition.clone());
            v.answers.push((trial, condition, text.trim().to_string()));
        });
        self.wake.notify_all();
        Ok(())
    }

    /// Stops a running test (the trainer gets its behaviour back).
    pub fn cancel(&self) {
        if let Ok(mut i) = self.inbox.lock() {
            i.cancelled = true;
        }
        self.wake.notify_all();
    }

    /// Waits until `ready` holds of the inbox (and takes what it wants).
    fn wait<T>(&self, mut ready: impl FnMut(&mut Inbox) -> Option<T>) -> anyhow::Result<T> {
        let mut i = self
            .inbox
            .lock()
            .map_err(|_| anyhow::anyhow!("the protocol state is poisoned"))?;
        loop {
            if i.cancelled {
                anyhow::bail!("the test was cancelled from the station");
            }
            if let Some(t) = ready(&mut i) {
                return Ok(t);
            }
            i = self
                .wake
                .wait_timeout(i, Duration::from_millis(200))
                .map_err(|_| anyhow::anyhow!("the protocol state is poisoned"))?
                .0;
        }
    }
}

/// The browser as the test's investigator.
struct Web(Arc<Protocol>);

impl Investigator for Web {
    fn start(&mut self, trial: usize, total: usize, label: &str) -> anyhow::Result<()> {
        self.0.set(|v| {
            v.phase = "confirm".into();
            v.trial = trial;
            v.total = total;
            v.condition = label.to_string();
        });
        self.0
            .wait(|i| std::mem::take(&mut i.confirmed).then_some(()))?;
        self.0.set(|v| v.phase = "answer".into());
        Ok(())
    }

    fn judgement(&mut self, _trial: usize) -> anyhow::Result<Judgement> {
        let j = self.0.wait(|i| i.answer.take())?;
        self.0.set(|v| v.phase = "swapping".into());
        Ok(j)
    }
}
