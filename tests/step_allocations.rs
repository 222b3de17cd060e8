//! A steady-state session step allocates nothing (issue 32): counted by a global allocator
//! over the steps after warm-up, for a session tracking an obstacle it observes each period
//! (holding for it, evading, then moving on). The one exception is the session's record of
//! the commands it executed, which grows amortised (its buffers double, in
//! log2(steps) of the steps), and a change of status, which the record keeps as an event with
//! its reason; those steps are told apart by the record's capacity and length. A test
//! binary of its own, so that no other test's allocations are counted.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use armplan::online::track::Observation;
use armplan::online::{Session, SessionOptions, StepInput};
use armplan::scenario::Scenario;

/// Counts allocations (and reallocations) while `COUNTING` is set.
struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call is forwarded unchanged to the system allocator; the counters are atomics.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: the caller's contract is the system allocator's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations made by `f`.
fn allocations(f: impl FnOnce()) -> usize {
    ALLOCATIONS.store(0, Ordering::SeqCst);
    COUNTING.store(true, Ordering::SeqCst);
    f();
    COUNTING.store(false, Ordering::SeqCst);
    ALLOCATIONS.load(Ordering::SeqCst)
}

#[test]
fn a_steady_state_step_allocates_nothing() {
    let s = match Scenario::bundled("arm-hand-crossing") {
        Some(Ok(s)) => s,
        other => panic!("bundled scenario: {other:?}"),
    };
    let robot = Arc::clone(s.request.robot.as_ref().expect("an arm scenario"));
    let mut known = s.request.problem.clone();
    known.scene.obstacles = (0..s.request.problem.scene.obstacles.len())
        .filter(|j| !s.request.hidden.contains(j))
        .map(|j| s.request.problem.scene.obstacles[j].clone())
        .collect();
    let mut session =
        Session::new(robot, &known, &s.request.arm, SessionOptions::default()).expect("session");
    let mut input = StepInput::default();
    let mut per_step = Vec::with_capacity(400);
    let mut out = armplan::online::StepOutput::default();
    let capacity = |s: &Session| {
        let e = s.executed();
        (
            e.trajectory.t_s.capacity(),
            e.status.capacity(),
            e.trace.capacity(),
            e.events.capacity(),
            // A change of status is an event (its reason kept in words), not a steady state.
            e.events.len(),
        )
    };
    for k in 0..400 {
        let t = k as f64 * 0.02;
        input.t_s = t;
        // The caller's input is reused: its observations are rewritten in place.
        input
            .observed
            .resize_with(s.request.hidden.len(), || Observation {
                id: String::with_capacity(16),
                t_s: 0.0,
                center: nalgebra::Point3::origin(),
                radius_m: 0.0,
                core: armplan::geometry::Core::Point,
                velocity_m_s: None,
            });
        for (o, j) in input.observed.iter_mut().zip(&s.request.hidden) {
            let obstacle = &s.request.problem.scene.obstacles[*j];
            if o.id.is_empty() {
                o.id.push_str("hand");
            }
            o.t_s = t;
            o.center = obstacle.center_at(t);
            o.radius_m = obstacle.radius_m;
        }
        if session.wants_planning() {
            session.plan_deferred();
        }
        let before = capacity(&session);
        let n = allocations(|| {
            session.step_into(&input, &mut out).expect("step");
        });
        let grew = capacity(&session) != before;
        per_step.push((k, n, grew, out.status));
    }
    // The steps went through what a session does: holding for the hand, then moving on.
    let statuses: std::collections::BTreeSet<String> = per_step
        .iter()
        .map(|(_, _, _, s)| format!("{s:?}"))
        .collect();
    assert!(
        statuses.contains("Holding") && statuses.contains("Moving"),
        "{statuses:?}"
    );
    // After a second of warm-up (the tracks made, the scratch grown to the scene), no step
    // of the next seven allocates but those where the record of commands grew or the status
    // changed.
    let allocating: Vec<_> = per_step[50..]
        .iter()
        .filter(|(_, n, grew, _)| *n > 0 && !grew)
        .collect();
    assert!(
        allocating.is_empty(),
        "steps that allocated: {allocating:?}"
    );
    let growths = per_step[50..]
        .iter()
        .filter(|(_, _, grew, _)| *grew)
        .count();
    assert!(growths <= 8, "the record grows amortised: {growths} steps");
}
