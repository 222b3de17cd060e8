//! The session store: the sessions, their step slots (one step at a time each, a few
//! queued), the memory each reserves, and the planner thread that makes their plans
//! between steps.

use super::*;

/// A session and the plans the planner thread made for it, for its next step to adopt
/// (`planner_thread`).
pub(super) struct Held {
    pub(super) session: Session,
    pub(super) made: std::sync::mpsc::Receiver<PlansMade>,
}

/// A session and what the server keeps with it.
pub(super) struct Slot {
    /// Steps, state documents and CSV take it in turn. An async lock: a step waiting for
    /// another step of the same session waits without holding an async worker, and nothing
    /// that holds it on an async worker awaits (steps there run to their end at once; the
    /// longer readers hold it on the blocking pool).
    pub(super) held: Arc<tokio::sync::Mutex<Held>>,
    /// Steps of this session waiting for `held` or running: at most [`MAX_PENDING_STEPS`].
    pub(super) pending: std::sync::atomic::AtomicUsize,
    /// Where the planner thread sends the plans it made.
    pub(super) made_to: std::sync::mpsc::Sender<PlansMade>,
    pub(super) robot_id: String,
    /// The robot's joint count (what `joints_rad` must have).
    pub(super) dof: usize,
    pub(super) last_used: Mutex<Instant>,
    /// What the session's tracks cost a step's queries after its last step, in spheres'
    /// worth (which steps run inline).
    pub(super) track_cost: std::sync::atomic::AtomicUsize,
    /// Whether the session's last step left a plan to make or to wait for (the next step
    /// adopts it: it then runs off the async workers, [`super::steps::run_step`]).
    pub(super) planning: std::sync::atomic::AtomicBool,
    /// How long a step waits for the planner thread's plans before making them itself (the
    /// session's re-plan budget, ms).
    pub(super) plan_wait_ms: u64,
    /// The socket serving this session: the number of the latest upgrade, or [`ENDED`] once
    /// the session is gone. A socket whose number is no longer the latest closes.
    pub(super) socket: tokio::sync::watch::Sender<u64>,
    /// What the session may hold at most ([`session_bytes`]), reserved against the server's
    /// `--session-bytes` while it lives.
    pub(super) reserved_bytes: usize,
}

/// [`Slot::socket`] once the session has ended.
pub(super) const ENDED: u64 = u64::MAX;

/// Steps of one session that may wait for each other; beyond, `503 OVERLOADED`: a client
/// steps its session one period at a time, so more than a few at once is a fault.
pub const MAX_PENDING_STEPS: usize = 4;

impl Slot {
    /// Ends the session's socket (the session was removed).
    pub(super) fn end(&self) {
        self.socket.send_replace(ENDED);
    }
}

/// The most one session with `known` announced obstacles and `executed_points` recorded
/// commands may hold, bytes: its executed commands and window trace at that cap, its tracks
/// at theirs, its events, and a fixed part for its scenes, plans and evaluator.
pub fn session_bytes(known: usize, executed_points: usize) -> usize {
    let joints = std::mem::size_of::<Joints>();
    let point = 8 + 3 * joints + 24 + 8 + std::mem::size_of::<Status>();
    let trace = std::mem::size_of::<crate::plan::local::StepRecord>();
    let track = 64 + 2 * 64 + std::mem::size_of::<crate::online::track::Track>();
    let obstacle = 4 * std::mem::size_of::<crate::geometry::Obstacle>();
    const FIXED: usize = 2 << 20;
    // A vector grown by pushes holds up to the next power of two.
    FIXED
        + executed_points.next_power_of_two() * (point + trace)
        + crate::online::track::MAX_TRACKS * (track + obstacle)
        + known * obstacle
        + crate::online::MAX_EVENTS * 160
}

/// The live sessions.
pub struct SessionStore {
    pub(super) max: usize,
    /// The most bytes all sessions may hold ([`session_bytes`] of each, summed).
    pub(super) max_bytes: usize,
    /// Session WebSockets open now (at most `max`).
    pub(super) sockets: std::sync::atomic::AtomicUsize,
    pub(super) idle: Duration,
    pub(super) next: AtomicU64,
    pub(super) last_sweep: Mutex<Instant>,
    pub(super) slots: Mutex<HashMap<String, Arc<Slot>>>,
    /// The planner thread's queue: the plans steps asked for ([`Session::take_plans`]).
    pub(super) planner: std::sync::mpsc::Sender<Errand>,
    /// Errands sent to the planner thread and not yet taken up: at most [`PLANNER_QUEUE`].
    pub(super) queued: Arc<std::sync::atomic::AtomicUsize>,
    /// Errands sent to the planner thread and not yet answered (queued or being made).
    pub(super) unanswered: Arc<std::sync::atomic::AtomicUsize>,
    /// Whether the planner thread started (else steps make the plans, [`Session::step`]).
    pub(super) planner_running: bool,
}

/// Sessions waiting for the planner thread at most; beyond, a session asks again at its next
/// step.
pub(super) const PLANNER_QUEUE: usize = 64;

/// A session's plans, taken by its step for the planner thread, and where to send them.
pub(super) struct Errand {
    job: PlanJob,
    back: std::sync::mpsc::Sender<PlansMade>,
}

/// The planner thread: one at a time, the plans steps took from their sessions
/// ([`Session::take_plans`]), sent back for the session's next step to adopt
/// ([`Session::adopt_plans`]). A plan (up to the step deadline) is thus neither in a step's
/// latency nor on more than one core while steps wait; the session's steps go on meanwhile
/// (holding, for a joint-space path). It never holds a session: running below the steps'
/// priority, a lock it held when a step preempted it would keep that step — and the async
/// worker running it — waiting until a core fell idle (a priority inversion). It ends when the
/// store is dropped.
pub(super) fn planner_thread(
    queue: std::sync::mpsc::Receiver<Errand>,
    queued: Arc<std::sync::atomic::AtomicUsize>,
    unanswered: Arc<std::sync::atomic::AtomicUsize>,
) {
    lower_below_steps();
    while let Ok(Errand { job, back }) = queue.recv() {
        queued.fetch_sub(1, Ordering::Relaxed);
        // A plan that panics (a bug) loses that plan, not the thread: the session is given
        // nothing back and asks again.
        let epoch = job.epoch();
        let made = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| job.run()))
            .unwrap_or_else(|_| {
                tracing::error!("a session's plan panicked");
                PlansMade::nothing(epoch)
            });
        // A session ended meanwhile has no one to take them.
        let _ = back.send(made);
        unanswered.fetch_sub(1, Ordering::AcqRel);
    }
}

/// Puts the calling (planner) thread below the steps: a plan waits for the CPU a step needs,
/// not the other way round. On Linux, `SCHED_IDLE` — a waking step preempts it at once, where
/// the lowest niceness (the fallback elsewhere) still lets it finish a time slice first;
/// where both are refused, with a warning.
pub(super) fn lower_below_steps() {
    use thread_priority::{ThreadPriority, set_current_thread_priority};
    #[cfg(target_os = "linux")]
    {
        use thread_priority::{
            NormalThreadSchedulePolicy, ThreadSchedulePolicy, set_thread_priority_and_policy,
            thread_native_id,
        };
        let idle = ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Idle);
        if set_thread_priority_and_policy(thread_native_id(), ThreadPriority::Min, idle).is_ok() {
            return;
        }
    }
    if let Err(e) = set_current_thread_priority(ThreadPriority::Min) {
        tracing::warn!("the planner thread keeps its priority: {e:?}");
    }
}

impl SessionStore {
    pub fn new(max: usize, idle_s: f64, max_bytes: usize) -> SessionStore {
        let (planner, queue) = std::sync::mpsc::channel();
        let queued = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let taken_up = Arc::clone(&queued);
        let unanswered = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let answered = Arc::clone(&unanswered);
        let planner_running = match std::thread::Builder::new()
            .name("armplan-planner".into())
            .spawn(move || planner_thread(queue, taken_up, answered))
        {
            Ok(_) => true,
            Err(e) => {
                // Without the thread every plan is made by the step after the one asking.
                tracing::warn!("no planner thread: {e}");
                false
            }
        };
        SessionStore {
            planner,
            queued,
            unanswered,
            planner_running,
            max: max.max(1),
            max_bytes,
            sockets: std::sync::atomic::AtomicUsize::new(0),
            idle: Duration::from_secs_f64(idle_s.max(0.001)),
            next: AtomicU64::new(1),
            last_sweep: Mutex::new(Instant::now()),
            slots: Mutex::new(HashMap::new()),
        }
    }

    /// Plans handed to the planner thread and not yet sent back (queued or being made): 0
    /// once every plan the steps asked for so far is ready for their sessions' next steps —
    /// what a test waits for instead of a time.
    pub fn plans_unanswered(&self) -> usize {
        self.unanswered.load(Ordering::Acquire)
    }

    pub fn len(&self) -> usize {
        self.slots.lock().unwrap_or_else(|p| p.into_inner()).len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Removes the sessions idle for longer than the timeout (at most once a second unless
    /// `force`).
    pub(super) fn sweep(&self, force: bool) {
        {
            let mut last = self.last_sweep.lock().unwrap_or_else(|p| p.into_inner());
            if !force && last.elapsed() < Duration::from_secs(1).min(self.idle) {
                return;
            }
            *last = Instant::now();
        }
        let idle = self.idle;
        self.slots
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .retain(|_, slot| {
                let live = slot
                    .last_used
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .elapsed()
                    <= idle;
                if !live {
                    slot.end();
                }
                live
            });
    }

    pub(super) fn insert(&self, slot: Slot) -> Result<String, ApiError> {
        self.sweep(true);
        let mut slots = self.slots.lock().unwrap_or_else(|p| p.into_inner());
        if slots.len() >= self.max {
            let mut e = ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                crate::serve::error::ServiceCode::Overloaded,
                format!(
                    "{} sessions are open, the most this server keeps; end one (DELETE) or retry when one has timed out",
                    self.max
                ),
            );
            e.retry_after_s = Some(self.idle.as_secs().max(1));
            return Err(e);
        }
        let reserved: usize = slots.values().map(|s| s.reserved_bytes).sum();
        if reserved + slot.reserved_bytes > self.max_bytes {
            let mib = |b: usize| b as f64 / (1 << 20) as f64;
            let mut e = ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                crate::serve::error::ServiceCode::Overloaded,
                format!(
                    "the open sessions may hold {:.0} MiB and this one {:.1} MiB more, over the server's session memory of {:.0} MiB (--session-bytes); end one (DELETE) or retry when one has timed out",
                    mib(reserved),
                    mib(slot.reserved_bytes),
                    mib(self.max_bytes)
                ),
            );
            e.retry_after_s = Some(self.idle.as_secs().max(1));
            return Err(e);
        }
        let id = format!("session-{:08}", self.next.fetch_add(1, Ordering::Relaxed));
        slots.insert(id.clone(), Arc::new(slot));
        Ok(id)
    }

    /// Hands the plans `session`'s last step asked for to the planner thread, which sends
    /// what it made to `back` (`planner_thread`). With the queue full, nothing: the session
    /// asks again at its next step. Without the thread, nothing either: the steps make them.
    pub(super) fn hand_plans(
        &self,
        session: &mut Session,
        back: &std::sync::mpsc::Sender<PlansMade>,
    ) {
        if !(self.planner_running && session.wants_planning()) {
            return;
        }
        // A place in the queue first, so that a job is taken only when it can be sent.
        if self.queued.fetch_add(1, Ordering::Relaxed) >= PLANNER_QUEUE {
            self.queued.fetch_sub(1, Ordering::Relaxed);
            return;
        }
        let Some(job) = session.take_plans() else {
            self.queued.fetch_sub(1, Ordering::Relaxed);
            return;
        };
        let back = back.clone();
        self.unanswered.fetch_add(1, Ordering::AcqRel);
        if let Err(unsent) = self.planner.send(Errand { job, back }) {
            self.queued.fetch_sub(1, Ordering::Relaxed);
            self.unanswered.fetch_sub(1, Ordering::AcqRel);
            tracing::error!("the planner thread has ended");
            session.adopt_plans(PlansMade::nothing(unsent.0.job.epoch()));
        }
    }

    pub(super) fn get(&self, id: &str) -> Result<Arc<Slot>, ApiError> {
        self.sweep(false);
        let slot = self
            .slots
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get(id)
            .cloned()
            .ok_or_else(|| {
                ApiError::not_found(format!(
                    "no session `{id}` (never created, ended, or idle for more than {} s)",
                    self.idle.as_secs_f64()
                ))
            })?;
        *slot.last_used.lock().unwrap_or_else(|p| p.into_inner()) = Instant::now();
        Ok(slot)
    }

    pub(super) fn remove(&self, id: &str) -> bool {
        let removed = self
            .slots
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .remove(id);
        removed.inspect(|slot| slot.end()).is_some()
    }
}
