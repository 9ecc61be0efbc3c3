//! A bounded channel between the host's loop and its control thread that
//! its receiver can look at for nothing: a count of the values in flight,
//! read before the channel. Both directions are rare (a behaviour offered, a
//! swap's event), and each side looks every pass: in a group of 64 the
//! control thread's receives from the loop were a fifth of its work, the
//! loop's from the control thread one per trainer and cycle. Mailboxes may
//! share their count ([`shared`]): the loop then looks once per group-cycle
//! whether any of its trainers was offered a behaviour.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, SyncSender};

/// A mailbox of `capacity` values with a count of its own.
pub fn mailbox<T>(capacity: usize) -> (Sender<T>, Receiver<T>) {
    shared(capacity, &Arc::new(AtomicU64::new(0)))
}

/// A mailbox of `capacity` values counted in `in_flight`, with every other
/// mailbox that shares it.
pub fn shared<T>(capacity: usize, in_flight: &Arc<AtomicU64>) -> (Sender<T>, Receiver<T>) {
    let (tx, rx) = mpsc::sync_channel(capacity);
    (
        Sender {
            tx,
            in_flight: Arc::clone(in_flight),
        },
        Receiver {
            rx,
            in_flight: Arc::clone(in_flight),
        },
    )
}

/// The sending side.
pub struct Sender<T> {
    tx: SyncSender<T>,
    /// Values in the mailboxes of this count, or about to be: counted up
    /// before a value goes in, down after it came out (or did not go in),
    /// so never below what a receiver can find.
    in_flight: Arc<AtomicU64>,
}

impl<T> Sender<T> {
    /// Sends `value`, or gives it back when the mailbox is full (or its
    /// receiver gone). Never blocks.
    pub fn send(&self, value: T) -> Result<(), T> {
        self.in_flight.fetch_add(1, Ordering::AcqRel);
        self.tx.try_send(value).map_err(|e| {
            self.in_flight.fetch_sub(1, Ordering::AcqRel);
            match e {
                mpsc::TrySendError::Full(v) | mpsc::TrySendError::Disconnected(v) => v,
            }
        })
    }
}

/// The receiving side.
pub struct Receiver<T> {
    rx: mpsc::Receiver<T>,
    in_flight: Arc<AtomicU64>,
}

impl<T> Receiver<T> {
    /// Something is in flight in a mailbox of this count (this one's or
    /// another's that shares it).
    pub fn anything_sent(&self) -> bool {
        self.in_flight.load(Ordering::Acquire) != 0
    }

    /// The oldest value sent, if any; looks at the channel only when the
    /// count says something is in flight.
    pub fn try_recv(&mut self) -> Option<T> {
        if !self.anything_sent() {
            return None;
        }
        let value = self.rx.try_recv().ok()?;
        self.in_flight.fetch_sub(1, Ordering::AcqRel);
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
        assert!(!rx.anything_sent());
    }

    #[test]
    fn mailboxes_sharing_a_count_each_receive_their_own() {
        let count = Arc::new(AtomicU64::new(0));
        let (tx_a, mut rx_a) = shared::<u32>(2, &count);
        let (tx_b, mut rx_b) = shared::<u32>(2, &count);
        assert!(!rx_a.anything_sent());
        assert_eq!(tx_b.send(7), Ok(()));
        assert!(rx_a.anything_sent());
        assert_eq!(rx_a.try_recv(), None);
        assert_eq!(rx_b.try_recv(), Some(7));
        assert!(!rx_a.anything_sent());
        assert_eq!(tx_a.send(1), Ok(()));
        assert_eq!(rx_a.try_recv(), Some(1));
        assert_eq!(count.load(Ordering::Acquire), 0);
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
