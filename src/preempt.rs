//! Cooperative preemption points for heavy work on a server.
//!
//! On Linux since 6.13 (`preempt=lazy`) a thread that wakes up does not preempt a thread of
//! the fair class that is running in user space: it waits for the next scheduler tick (4 ms at
//! 250 Hz) or for the running thread's next system call. Measured with `perf sched timehist`
//! under `scripts/attacks.sh`, an async worker with a session step to run waited 4–7 ms
//! behind a blocking-pool thread serialising a state document on its CPU — whatever that
//! thread's niceness, `SCHED_IDLE` included. Heavy work therefore offers its CPU
//! ([`point`]: `sched_yield`, which returns at once when nothing else waits) at least every
//! [`OFFER_EVERY`] of its running time: the deadline checks of the planners
//! ([`crate::plan::PlanContext::check`]), each iteration of inverse kinematics (a session's
//! endpoints took 1–2.5 ms of IK restarts without one), the whole-arm distance, the session
//! step's observations and the writers of large responses call it. Only
//! threads marked heavy ([`mark_heavy`], the server's blocking pool) offer; elsewhere — the
//! command line, the bench, the tests — [`point`] does nothing.

use std::cell::Cell;
use std::time::{Duration, Instant};

/// Longest a heavy thread runs between two offers of its CPU.
pub const OFFER_EVERY: Duration = Duration::from_micros(200);

thread_local! {
    /// When this (heavy) thread last offered its CPU; `None`: not a heavy thread.
    static LAST_OFFER: Cell<Option<Instant>> = const { Cell::new(None) };
}

/// Marks the calling thread as running heavy work: its [`point`]s offer the CPU.
pub fn mark_heavy() {
    LAST_OFFER.with(|last| {
        if last.get().is_none() {
            last.set(Some(Instant::now()));
        }
    });
}

/// Whether the calling thread is marked heavy.
pub fn is_heavy() -> bool {
    LAST_OFFER.with(|last| last.get().is_some())
}

/// A preemption point: on a heavy thread that has run [`OFFER_EVERY`] since its last offer,
/// gives waiting threads the CPU (returns at once when none waits). Returns whether it
/// offered. Cheap enough for every deadline check: a clock read on a heavy thread, a
/// thread-local read elsewhere.
pub fn point() -> bool {
    LAST_OFFER.with(|last| match last.get() {
        Some(at) if at.elapsed() >= OFFER_EVERY => {
            std::thread::yield_now();
            last.set(Some(Instant::now()));
            true
        }
        _ => false,
    })
}

/// A `Vec<u8>` writer that is a preemption point every [`CHECK_EVERY_BYTES`] written (large
/// documents serialised on the blocking pool).
#[derive(Debug, Default)]
pub struct Writer {
    pub out: Vec<u8>,
    next: usize,
}

/// Bytes written between two preemption points of a [`Writer`].
pub const CHECK_EVERY_BYTES: usize = 16 * 1024;

impl std::io::Write for Writer {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.out.extend_from_slice(buf);
        if self.out.len() >= self.next {
            self.next = self.out.len() + CHECK_EVERY_BYTES;
            point();
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_heavy_threads_offer_their_cpu_and_at_most_every_offer_interval() {
        let offered = std::thread::spawn(|| {
            assert!(!is_heavy());
            assert!(!point(), "an ordinary thread never offers");
            mark_heavy();
            assert!(is_heavy());
            assert!(!point(), "not before the interval");
            let started = Instant::now();
            while started.elapsed() < OFFER_EVERY * 2 {}
            let first = point();
            let again = point();
            (first, again)
        })
        .join()
        .expect("thread");
        assert_eq!(offered, (true, false));
    }
}
