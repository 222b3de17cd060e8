//! Fault injection for the service's own tests — not configuration: a server built from its
//! command line has none ([`PlanningHooks::default`]), and a test sets them on the state
//! before serving it ([`super::AppState::hooks`]). A gate instead of a sleep makes "a plan
//! that holds its slot" a fact the test controls, not a race against the wall clock.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};

/// What every planning task does first.
#[derive(Debug, Clone, Default)]
pub struct PlanningHooks {
    /// Panic (to exercise the `INTERNAL` path).
    pub panic: bool,
    /// Wait at this gate, holding the planning slot, until it opens.
    pub gate: Option<Gate>,
}

/// A gate planning tasks wait at until a test opens it.
#[derive(Debug, Clone, Default)]
pub struct Gate(Arc<GateInner>);

#[derive(Debug, Default)]
struct GateInner {
    open: Mutex<bool>,
    opened: Condvar,
    reached: AtomicUsize,
}

impl Gate {
    /// A closed gate.
    pub fn new() -> Gate {
        Gate::default()
    }

    /// Lets every waiting task (and every later one) through.
    pub fn open(&self) {
        let mut open = self.0.open.lock().unwrap_or_else(|p| p.into_inner());
        *open = true;
        self.0.opened.notify_all();
    }

    /// How many tasks have reached the gate.
    pub fn reached(&self) -> usize {
        self.0.reached.load(Ordering::SeqCst)
    }

    /// Waits (on a blocking thread) until the gate opens.
    pub(crate) fn pass(&self) {
        self.0.reached.fetch_add(1, Ordering::SeqCst);
        let mut open = self.0.open.lock().unwrap_or_else(|p| p.into_inner());
        while !*open {
            open = self.0.opened.wait(open).unwrap_or_else(|p| p.into_inner());
        }
    }
}
