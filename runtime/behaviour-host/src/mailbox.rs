//! A bounded channel between the host's loop and its control thread that
//! its receiver can look at for nothing: a count of what was sent, read
//! before the channel. Both directions are rare (a behaviour offered, a
//! swap's event), and each side looks every pass: in a group of 64 the
//! control thread's receives from the loop were a fifth of its work, the
//! loop's from the control thread one per trainer and cycle.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, SyncSender};

/// A mailbox of `capacity` values: its sending and its receiving side.
pub fn mailbox<T>(capacity: usize) -> (Sender<T>, Receiver<T>) {
    let (tx, rx) = mpsc::sync_channel(capacity);
    let sent = Arc::new(AtomicU64::new(0));
    (
        Sender {
            tx,
            sent: Arc::clone(&sent),
        },
        Receiver { rx, sent, taken: 0 },
    )
}

/// The sending side.
pub struct Sender<T> {
    tx: SyncSender<T>,
    /// Values in the channel and counted: each counted after it went in.
    sent: Arc<AtomicU64>,
}

impl<T> Sender<T> {
    /// Sends `value`, or gives it back when the mailbox is full (or its
    /// receiver gone). Never blocks.
    pub fn send(&self, value: T) -> Result<(), T> {
        match self.tx.try_send(value) {
            Ok(()) => {
                self.sent.fetch_add(1, Ordering::Release);
                Ok(())
            }
            Err(mpsc::TrySendError::Full(v) | mpsc::TrySendError::Disconnected(v)) => Err(v),
        }
    }
}

/// The receiving side.
pub struct Receiver<T> {
    rx: mpsc::Receiver<T>,
    sent: Arc<AtomicU64>,
    /// Values received: never more than were counted as sent, since a value
    /// is counted only once it is in the channel, and the channel hands out
    /// the oldest first.
    taken: u64,
}

impl<T> Receiver<T> {
    /// The oldest value sent and counted, if any; looks at the channel only
    /// when the count says one is there.
    pub fn try_recv(&mut self) -> Option<T> {
        if self.sent.load(Ordering::Acquire) == self.taken {
            return None;
        }
        let value = self.rx.try_recv().ok()?;
        self.taken += 1;
        Some(value)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn what_is_sent_is_received_in_order_and_a_full_mailbox_gives_it_back() {
        let (tx, mut rx) = mailbox::<u32>(2);
        assert_eq!(rx.try_recv(), None);
        assert_eq!(tx.send(1), Ok(()));
        assert_eq!(tx.send(2), Ok(()));
        assert_eq!(tx.send(3), Err(3));
        assert_eq!(rx.try_recv(), Some(1));
        assert_eq!(tx.send(4), Ok(()));
        assert_eq!(rx.try_recv(), Some(2));
        assert_eq!(rx.try_recv(), Some(4));
        assert_eq!(rx.try_recv(), None);
    }

    #[test]
    fn every_value_of_another_thread_arrives() {
        let (tx, mut rx) = mailbox::<u64>(4);
        let sender = std::thread::spawn(move || {
            for i in 0..10_000u64 {
                let mut v = i;
                while let Err(back) = tx.send(v) {
                    v = back;
                    std::thread::yield_now();
                }
            }
        });
        let mut next = 0;
        while next < 10_000 {
            if let Some(v) = rx.try_recv() {
                assert_eq!(v, next);
                next += 1;
            }
        }
        sender.join().unwrap();
        assert_eq!(rx.try_recv(), None);
    }
}
