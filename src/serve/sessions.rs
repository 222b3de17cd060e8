//! Online motion sessions over HTTP and WebSocket ([`crate::online`]).
//!
//! `POST /v1/sessions` creates one (201 with its id, the global path and key nodes);
//! `POST /v1/sessions/{id}/step` — or one text message on `GET /v1/sessions/{id}/ws` — runs a
//! control period; `GET /v1/sessions/{id}` gives its state and executed trajectory,
//! `GET /v1/sessions/{id}/trajectory.csv` the trajectory as CSV, `DELETE` ends it.
//!
//! Limits: at most [`super::ServeConfig::max_sessions`] at once, and as many session
//! WebSockets (`503 OVERLOADED` beyond; an upgraded connection leaves the connection cap);
//! a session not stepped for [`super::ServeConfig::session_idle_s`] is removed (404 after);
//! each re-plan gets [`super::ServeConfig::replan_budget_ms`] (or the request's
//! `replan_budget_ms`), and [`super::ServeConfig::step_deadline_ms`] at most where steps make
//! them (no planner thread); a step's body is
//! as small as a plan request's limit allows. Steps run one at a time per session (a second
//! concurrent step of the same session waits for the first); the plans they ask for are made
//! between them by the planner thread, below the steps' priority (`planner_thread`), so a
//! step is short and runs on the async worker that read it.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::Extension;
use axum::body::Bytes;
use axum::extract::State;
use axum::extract::rejection::BytesRejection;
use axum::extract::ws::rejection::WebSocketUpgradeRejection;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use utoipa::ToSchema;

use super::api::{
    ObstacleSpec, OrientationSpec, ParamOverrides, PlanRequest, StartSpec, WorkspaceSpec,
};
use super::error::ApiError;
use super::{AppState, ProblemPath, RequestId};
use crate::online::planning::{PlanJob, PlansMade};
use crate::online::track::Observation;
use crate::online::{
    CreateError, OnlinePlanner, Session, SessionOptions, Status, StepError, StepInput, StepOutput,
};
use crate::plan::Code;
use crate::robot::Joints;

/// `POST /v1/sessions`: a plan request's fields (obstacles static, or with a known motion in
/// session time) and the session's options.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SessionRequest {
    #[serde(default)]
    pub robot: Option<String>,
    pub start: StartSpec,
    pub goal_mm: [f64; 3],
    #[serde(default)]
    pub orientation: Option<OrientationSpec>,
    #[serde(default)]
    pub obstacles: Vec<ObstacleSpec>,
    /// `sds-fcdwa` (default), `fcdwa` or `dwa`.
    #[serde(default)]
    pub planner: Option<String>,
    #[serde(default)]
    pub safety_margin_mm: Option<f64>,
    /// Whether the session may change to a joint-space path when the TCP plan cannot go on
    /// (the tool orientation is then held at its ends only). Default `true`.
    #[serde(default)]
    pub fallback: Option<bool>,
    #[serde(default)]
    pub velocity_scaling: Option<f64>,
    #[serde(default)]
    pub acceleration_scaling: Option<f64>,
    #[serde(default)]
    pub workspace: Option<WorkspaceSpec>,
    #[serde(default)]
    pub params: Option<ParamOverrides>,
    /// Control period (s): each step commands the state one period ahead. Default 0.02.
    #[serde(default)]
    pub period_s: Option<f64>,
    /// How long an obstacle no longer observed is kept, predicted (s). Default 0.5.
    #[serde(default)]
    pub forget_after_s: Option<f64>,
    /// Largest difference between a step's measured joints and the last command (rad).
    /// Default 0.1.
    #[serde(default)]
    pub max_joint_deviation_rad: Option<f64>,
    /// Time without progress after which the session re-plans (s). Default 1.5.
    #[serde(default)]
    pub stall_s: Option<f64>,
    /// Time without progress after which the session stops (s). Default 20.
    #[serde(default)]
    pub give_up_s: Option<f64>,
    /// Wall-clock budget of each of the session's re-plans (ms; 1 …
    /// [`MAX_REQUEST_REPLAN_BUDGET_MS`]). Default: the server's `--replan-budget-ms` (50). A
    /// robot with mesh geometry checks a pose in about 0.1 ms, ten times the bundled arm's:
    /// its joint-space re-plans find more paths with 200–300 ms.
    #[serde(default)]
    pub replan_budget_ms: Option<u64>,
}

/// The most a session request may ask for as its re-plans' budget (ms): the plans of every
/// session are made one at a time by the planner thread, so one session's budget delays the
/// others' plans.
pub const MAX_REQUEST_REPLAN_BUDGET_MS: u64 = 1_000;

/// 201 to `POST /v1/sessions`.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct SessionCreated {
    pub session_id: String,
    pub robot: String,
    pub planner: &'static str,
    pub joint_names: Vec<String>,
    pub period_s: f64,
    /// The start: session time 0, the joints and the TCP.
    pub t_s: f64,
    pub joints_rad: Vec<f64>,
    pub tcp_mm: [f64; 3],
    pub goal_mm: [f64; 3],
    /// The SDS global path and its key nodes (empty without SDS guidance).
    pub global_path_mm: Vec<[f64; 3]>,
    pub key_nodes_mm: Vec<[f64; 3]>,
    /// What a controller replays between two commands.
    pub interpolation: &'static str,
    pub idle_timeout_s: f64,
    pub step_deadline_ms: u64,
    /// Each re-plan's wall-clock budget (ms).
    pub replan_budget_ms: u64,
}

/// One observed obstacle of a step.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ObservedSpec {
    /// Stable per obstacle across steps (1 … 64 characters).
    pub id: String,
    pub center_mm: [f64; 3],
    pub radius_mm: f64,
    /// Its velocity when the observer knows it; else estimated from the observations.
    #[serde(default)]
    pub velocity_mm_s: Option<[f64; 3]>,
    /// When it was seen (s, session time; default the step's time).
    #[serde(default)]
    pub t_s: Option<f64>,
}

/// `POST /v1/sessions/{id}/step`, and each WebSocket message.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct StepRequest {
    /// The step's time (s, session time; later than the last step's).
    pub t_s: f64,
    /// The joints measured now (the robot's length).
    #[serde(default)]
    pub joints_rad: Option<Vec<f64>>,
    #[serde(default, deserialize_with = "objects_only")]
    pub obstacles: Vec<ObservedSpec>,
    /// A new goal for the TCP.
    #[serde(default)]
    pub goal_mm: Option<[f64; 3]>,
}

/// `T` from a JSON object only — not from an array of its fields in order, which a derived
/// `Deserialize` also takes and the step shape ([`super::shape::step_request`]) refuses.
struct ObjectOnly<T>(T);

impl<'de, T: Deserialize<'de>> Deserialize<'de> for ObjectOnly<T> {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Fields<T>(std::marker::PhantomData<T>);
        impl<'de, T: Deserialize<'de>> serde::de::Visitor<'de> for Fields<T> {
            type Value = ObjectOnly<T>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("an object")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                map: A,
            ) -> Result<Self::Value, A::Error> {
                T::deserialize(serde::de::value::MapAccessDeserializer::new(map)).map(ObjectOnly)
            }
        }
        d.deserialize_map(Fields(std::marker::PhantomData))
    }
}

fn objects_only<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<ObservedSpec>, D::Error> {
    Vec::<ObjectOnly<ObservedSpec>>::deserialize(d).map(|v| v.into_iter().map(|o| o.0).collect())
}

/// A step's JSON (a WebSocket message, an HTTP body). Straight into [`StepRequest`] when it
/// is well formed (the shape check's refusals — arrays for objects, wrong lengths — fail
/// there too); otherwise through a JSON tree for the error with its pointer. The tree cost
/// 10 % of the async workers' CPU under `examples/loadgen.rs`.
pub(super) fn step_json(bytes: &[u8]) -> Result<StepRequest, ApiError> {
    match serde_json::from_slice::<ObjectOnly<StepRequest>>(bytes) {
        Ok(ObjectOnly(request)) => Ok(request),
        Err(_) => super::from_json(bytes, step_shape),
    }
}

/// The evaluation weights of eq. 16.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct WeightsBody {
    pub alpha: f64,
    pub beta: f64,
    pub gamma: f64,
    pub mu: f64,
}

/// The command for the end of the period.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct StepResponse {
    /// The command's time: the step's plus the period.
    pub t_s: f64,
    pub joints_rad: Vec<f64>,
    pub velocities_rad_s: Vec<f64>,
    /// The period's Hermite curve's acceleration at its end.
    pub accelerations_rad_s2: Vec<f64>,
    pub tcp_mm: [f64; 3],
    /// `moving`, `arrived`, `holding` or `stopped`.
    #[schema(value_type = String)]
    pub status: Status,
    pub reason: Option<String>,
    pub weights: Option<WeightsBody>,
    /// The least whole-arm clearance predicted over the checked motion (`null`: nothing in
    /// reach).
    pub clearance_mm: Option<f64>,
    /// This step adopted a new plan: the SDS global path, or a joint-space path (made since
    /// the step that asked for it, between the steps).
    pub replanned: bool,
    /// Obstacles tracked now.
    pub tracked: usize,
    /// Server time of the step (µs).
    pub compute_us: f64,
}

/// An obstacle as the session tracks it.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct TrackBody {
    pub id: String,
    pub center_mm: [f64; 3],
    pub velocity_mm_s: [f64; 3],
    /// Grown by the track's uncertainty.
    pub radius_mm: f64,
}

/// One executed command.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct ExecutedPoint {
    pub t_s: f64,
    pub positions_rad: Vec<f64>,
    pub velocities_rad_s: Vec<f64>,
    pub accelerations_rad_s2: Vec<f64>,
    pub tcp_mm: [f64; 3],
    pub clearance_mm: Option<f64>,
    #[schema(value_type = String)]
    pub status: Status,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct EventBody {
    pub t_s: f64,
    #[schema(value_type = String)]
    pub status: Status,
    pub reason: Option<String>,
}

/// `GET /v1/sessions/{id}`.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct SessionState {
    pub session_id: String,
    pub robot: String,
    pub planner: &'static str,
    #[schema(value_type = String)]
    pub status: Status,
    pub reason: Option<String>,
    pub t_s: f64,
    pub tcp_mm: [f64; 3],
    pub goal_mm: [f64; 3],
    pub steps: usize,
    pub holds: usize,
    pub holding_steps: usize,
    pub replans: usize,
    pub tracks: Vec<TrackBody>,
    pub events: Vec<EventBody>,
    pub global_path_mm: Vec<[f64; 3]>,
    pub key_nodes_mm: Vec<[f64; 3]>,
    pub joint_names: Vec<String>,
    /// A page of the executed commands (`?from=K&limit=N`; by default the first
    /// [`DEFAULT_STATE_POINTS`] kept), the start first; the oldest are dropped beyond the
    /// session's cap (`dropped_points`).
    pub trajectory: Vec<ExecutedPoint>,
    pub dropped_points: usize,
    /// The number of the page's first command, counted from the session's start.
    pub trajectory_from: u64,
    /// The `from` of the next page; `null` when this page reaches the last command.
    pub trajectory_next: Option<u64>,
    /// Commands recorded since the start, dropped ones included.
    pub trajectory_total: u64,
}

/// A session and the plans the planner thread made for it, for its next step to adopt
/// (`planner_thread`).
struct Held {
    session: Session,
    made: std::sync::mpsc::Receiver<PlansMade>,
}

/// A session and what the server keeps with it.
struct Slot {
    /// Steps, state documents and CSV take it in turn. An async lock: a step waiting for
    /// another step of the same session waits without holding an async worker, and nothing
    /// that holds it on an async worker awaits (steps there run to their end at once; the
    /// longer readers hold it on the blocking pool).
    held: Arc<tokio::sync::Mutex<Held>>,
    /// Steps of this session waiting for `held` or running: at most [`MAX_PENDING_STEPS`].
    pending: std::sync::atomic::AtomicUsize,
    /// Where the planner thread sends the plans it made.
    made_to: std::sync::mpsc::Sender<PlansMade>,
    robot_id: String,
    /// The robot's joint count (what `joints_rad` must have).
    dof: usize,
    last_used: Mutex<Instant>,
    /// Obstacles the session tracked after its last step (which steps run inline).
    tracked: std::sync::atomic::AtomicUsize,
    /// The socket serving this session: the number of the latest upgrade, or [`ENDED`] once
    /// the session is gone. A socket whose number is no longer the latest closes.
    socket: tokio::sync::watch::Sender<u64>,
    /// What the session may hold at most ([`session_bytes`]), reserved against the server's
    /// `--session-bytes` while it lives.
    reserved_bytes: usize,
}

/// [`Slot::socket`] once the session has ended.
const ENDED: u64 = u64::MAX;

/// Steps of one session that may wait for each other; beyond, `503 OVERLOADED`: a client
/// steps its session one period at a time, so more than a few at once is a fault.
pub const MAX_PENDING_STEPS: usize = 4;

impl Slot {
    /// Ends the session's socket (the session was removed).
    fn end(&self) {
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
    max: usize,
    /// The most bytes all sessions may hold ([`session_bytes`] of each, summed).
    max_bytes: usize,
    /// Session WebSockets open now (at most `max`).
    sockets: std::sync::atomic::AtomicUsize,
    idle: Duration,
    next: AtomicU64,
    last_sweep: Mutex<Instant>,
    slots: Mutex<HashMap<String, Arc<Slot>>>,
    /// The planner thread's queue: the plans steps asked for ([`Session::take_plans`]).
    planner: std::sync::mpsc::Sender<Errand>,
    /// Errands sent to the planner thread and not yet taken up: at most [`PLANNER_QUEUE`].
    queued: Arc<std::sync::atomic::AtomicUsize>,
    /// Whether the planner thread started (else steps make the plans, [`Session::step`]).
    planner_running: bool,
}

/// Sessions waiting for the planner thread at most; beyond, a session asks again at its next
/// step.
const PLANNER_QUEUE: usize = 64;

/// A session's plans, taken by its step for the planner thread, and where to send them.
struct Errand {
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
fn planner_thread(
    queue: std::sync::mpsc::Receiver<Errand>,
    queued: Arc<std::sync::atomic::AtomicUsize>,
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
    }
}

/// Puts the calling (planner) thread below the steps: a plan waits for the CPU a step needs,
/// not the other way round. On Linux, `SCHED_IDLE` — a waking step preempts it at once, where
/// the lowest niceness (the fallback elsewhere) still lets it finish a time slice first;
/// where both are refused, with a warning.
fn lower_below_steps() {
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
        let planner_running = match std::thread::Builder::new()
            .name("armplan-planner".into())
            .spawn(move || planner_thread(queue, taken_up))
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

    pub fn len(&self) -> usize {
        self.slots.lock().unwrap_or_else(|p| p.into_inner()).len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Removes the sessions idle for longer than the timeout (at most once a second unless
    /// `force`).
    fn sweep(&self, force: bool) {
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

    fn insert(&self, slot: Slot) -> Result<String, ApiError> {
        self.sweep(true);
        let mut slots = self.slots.lock().unwrap_or_else(|p| p.into_inner());
        if slots.len() >= self.max {
            let mut e = ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                Code::Overloaded,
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
                Code::Overloaded,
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
    fn hand_plans(&self, session: &mut Session, back: &std::sync::mpsc::Sender<PlansMade>) {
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
        if let Err(unsent) = self.planner.send(Errand { job, back }) {
            self.queued.fetch_sub(1, Ordering::Relaxed);
            tracing::error!("the planner thread has ended");
            session.adopt_plans(PlansMade::nothing(unsent.0.job.epoch()));
        }
    }

    fn get(&self, id: &str) -> Result<Arc<Slot>, ApiError> {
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

    fn remove(&self, id: &str) -> bool {
        let removed = self
            .slots
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .remove(id);
        removed.inspect(|slot| slot.end()).is_some()
    }
}

fn mm(p: &Point3<f64>) -> [f64; 3] {
    [p.x * 1e3, p.y * 1e3, p.z * 1e3]
}

fn mm_v(v: &Vector3<f64>) -> [f64; 3] {
    [v.x * 1e3, v.y * 1e3, v.z * 1e3]
}

fn finite_mm(x: f64) -> Option<f64> {
    x.is_finite().then_some(x * 1e3)
}

/// The shape of a session request body (`shape::plan_request`'s rules).
fn session_shape(body: &Value) -> Result<(), ApiError> {
    super::shape::plan_request(body)
}

/// The shape of a step body: an object, fixed-length arrays, each obstacle an object.
fn step_shape(body: &Value) -> Result<(), ApiError> {
    super::shape::step_request(body)
}

/// A session's re-plan budget (ms): the request's, else the server's; where steps make the
/// plans themselves (no planner thread), at most the step deadline.
fn replan_budget_ms(state: &AppState, asked: Option<u64>) -> Result<u64, ApiError> {
    if let Some(ms) = asked
        && !(1..=MAX_REQUEST_REPLAN_BUDGET_MS).contains(&ms)
    {
        return Err(ApiError::invalid(
            "/replan_budget_ms",
            format!("must be 1 … {MAX_REQUEST_REPLAN_BUDGET_MS} ms, got {ms}"),
        ));
    }
    let ms = asked.unwrap_or(state.config.replan_budget_ms).max(1);
    Ok(if state.sessions.planner_running {
        ms
    } else {
        ms.min(state.config.step_deadline_ms.max(1))
    })
}

/// `POST /v1/sessions`.
#[utoipa::path(
    post,
    path = "/v1/sessions",
    request_body = SessionRequest,
    responses(
        (status = 201, description = "The session, its global path and key nodes", body = SessionCreated),
        (status = 422, description = "INVALID_REQUEST (with `pointer`), START_IN_COLLISION, GOAL_IN_COLLISION, GOAL_UNREACHABLE, NO_IK_SOLUTION, PLANNING_FAILED", body = super::error::Problem, content_type = "application/problem+json"),
        (status = 503, description = "OVERLOADED: the session limit (with Retry-After)", body = super::error::Problem, content_type = "application/problem+json"),
    )
)]
pub(super) async fn create_session(
    State(state): State<Arc<AppState>>,
    Extension(id): Extension<RequestId>,
    Extension(super::Arrival(arrival)): Extension<super::Arrival>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Response {
    let result = async {
        let bytes = super::checked_body(&headers, body, false)?
            .ok_or_else(|| ApiError::invalid("", "a body is required"))?;
        let reading = Arc::clone(&state);
        let (robot_id, robot, scenario, planner, options) =
            super::read_off_worker(&state, bytes.len(), move || {
                let r: SessionRequest = super::from_json(&bytes, session_shape)?;
            let (robot_id, robot) = reading.robot(r.robot.as_deref())?;
            let (robot_id, robot) = (robot_id.to_owned(), Arc::clone(robot));
            let as_plan = PlanRequest {
                robot: r.robot,
                start: r.start,
                goal_mm: r.goal_mm,
                orientation: r.orientation,
                obstacles: r.obstacles,
                planner: r.planner,
                seed: None,
                time_budget_ms: None,
                safety_margin_mm: r.safety_margin_mm,
                fallback: r.fallback,
                velocity_scaling: r.velocity_scaling,
                acceleration_scaling: r.acceleration_scaling,
                workspace: r.workspace,
                params: r.params,
                sample_period_s: None,
            };
            let (scenario, kind, _, _) = as_plan.to_scenario(&robot_id, &robot, &reading.limits())?;
            let planner = OnlinePlanner::from_kind(kind).ok_or_else(|| {
                ApiError::invalid(
                    "/planner",
                    format!("a session runs sds-fcdwa, fcdwa or dwa, not {}", kind.name()),
                )
            })?;
            let defaults = SessionOptions::default();
            let options = SessionOptions {
                planner,
                period_s: r.period_s.unwrap_or(defaults.period_s),
                forget_after_s: r.forget_after_s.unwrap_or(defaults.forget_after_s),
                max_joint_deviation_rad: r
                    .max_joint_deviation_rad
                    .unwrap_or(defaults.max_joint_deviation_rad),
                stall_s: r.stall_s.unwrap_or(defaults.stall_s),
                give_up_s: r.give_up_s.unwrap_or(defaults.give_up_s),
                replan_budget_ms: replan_budget_ms(&reading, r.replan_budget_ms)?,
            };
            options
                .validate()
                .map_err(|e| ApiError::invalid(&format!("/{}", e.field), e.reason))?;
                Ok((robot_id, robot, scenario, planner, options))
            })
            .await?;
        let known = scenario.problem.scene.obstacles.len();
        let reserved_bytes = session_bytes(known, crate::online::MAX_EXECUTED_POINTS);
        // Admitted like a plan (its global path is one): a place among the planning slots
        // and their queue, or 503 at once; a slot within the default budget, or TIMED_OUT.
        let permit = super::admit(&state, arrival, state.config.default_time_budget_ms).await?;
        let task = super::runtime::spawn_heavy(move || {
            let _permit = permit;
            Session::new(Arc::clone(&robot), &scenario.problem, &scenario.arm, options)
        });
        let session = match task.await {
            Ok(Ok(mut s)) => {
                // Its plans are the planner thread's (`planner_thread`): no step waits for one.
                if state.sessions.planner_running {
                    s.plan_elsewhere();
                }
                s
            }
            Ok(Err(CreateError::Invalid(e))) => {
                return Err(ApiError::invalid(&format!("/{}", e.field), e.reason));
            }
            Ok(Err(CreateError::Motion(e))) => return Err(ApiError::plan_failed(&e)),
            Err(e) => {
                tracing::error!(request_id = %id.0, error = %e, "session task failed");
                return Err(ApiError::internal());
            }
        };
        let (t, q, _) = session.commanded();
        let (global, nodes) = session.global_path();
        let created = SessionCreated {
            session_id: String::new(),
            robot: robot_id.clone(),
            planner: planner.name(),
            joint_names: session.executed().trajectory.joint_names.clone(),
            period_s: options.period_s,
            t_s: t,
            joints_rad: q.to_vec(),
            tcp_mm: mm(&session.tcp()),
            goal_mm: mm(&session.goal()),
            global_path_mm: global.iter().map(mm).collect(),
            key_nodes_mm: nodes.iter().map(mm).collect(),
            interpolation: "per joint, the cubic Hermite curve through consecutive commands' positions and velocities",
            idle_timeout_s: state.sessions.idle.as_secs_f64(),
            step_deadline_ms: state.config.step_deadline_ms,
            replan_budget_ms: options.replan_budget_ms,
        };
        let dof = session.robot().dof();
        let (made_to, made) = std::sync::mpsc::channel();
        let session_id = state.sessions.insert(Slot {
            held: Arc::new(tokio::sync::Mutex::new(Held { session, made })),
            pending: std::sync::atomic::AtomicUsize::new(0),
            made_to,
            robot_id,
            dof,
            last_used: Mutex::new(Instant::now()),
            tracked: std::sync::atomic::AtomicUsize::new(0),
            socket: tokio::sync::watch::Sender::new(0),
            reserved_bytes,
        })?;
        let body = SessionCreated {
            session_id: session_id.clone(),
            ..created
        };
        let mut response = (StatusCode::CREATED, axum::Json(body)).into_response();
        if let Ok(v) = HeaderValue::from_str(&format!("/v1/sessions/{session_id}")) {
            response.headers_mut().insert(header::LOCATION, v);
        }
        Ok::<_, ApiError>(response)
    }
    .await;
    result.unwrap_or_else(|e| e.with_request_id(&id.0).into_response())
}

/// A step request in the session's SI terms, validated where the session does not (the
/// joints' length, the robot's limits on ids).
fn to_input(r: &StepRequest, dof: usize) -> Result<StepInput, ApiError> {
    let joints_rad = match &r.joints_rad {
        None => None,
        Some(q) if q.len() == dof => Joints::from_slice(q),
        Some(q) => {
            return Err(ApiError::invalid(
                "/joints_rad",
                format!(
                    "must have {dof} numbers, one per joint of the session's robot, got {}",
                    q.len()
                ),
            ));
        }
    };
    let observed = r
        .obstacles
        .iter()
        .map(|o| Observation {
            id: o.id.clone(),
            t_s: o.t_s.unwrap_or(r.t_s),
            center: Point3::from(o.center_mm) * 1e-3,
            radius_m: o.radius_mm * 1e-3,
            velocity_m_s: o.velocity_mm_s.map(|v| Vector3::from(v) * 1e-3),
        })
        .collect();
    Ok(StepInput {
        t_s: r.t_s,
        joints_rad,
        observed,
        goal: r.goal_mm.map(|g| Point3::from(g) * 1e-3),
    })
}

fn step_error(e: &StepError) -> ApiError {
    ApiError::invalid(&format!("/{}", e.field()), e.to_string())
}

fn to_response(o: &StepOutput, compute_us: f64) -> StepResponse {
    StepResponse {
        t_s: o.t_s,
        joints_rad: o.positions_rad.to_vec(),
        velocities_rad_s: o.velocities_rad_s.to_vec(),
        accelerations_rad_s2: o.accelerations_rad_s2.to_vec(),
        tcp_mm: mm(&o.tcp_m),
        status: o.status,
        reason: o.reason.clone(),
        weights: o.weights.map(|w| WeightsBody {
            alpha: w.alpha,
            beta: w.beta,
            gamma: w.gamma,
            mu: w.mu,
        }),
        clearance_mm: finite_mm(o.clearance_m),
        replanned: o.replanned,
        tracked: o.tracked,
        compute_us,
    }
}

/// Most obstacles a step may report, and its session track, and still run on the async
/// worker ([`run_step`]): a cell's hands, tools and people; beyond, it runs on the blocking
/// pool.
const INLINE_MAX_OBSERVED: usize = 16;

/// A step of a slot counted in [`Slot::pending`] until dropped.
struct Pending(Arc<Slot>);

impl Pending {
    fn enter(slot: &Arc<Slot>) -> Result<Pending, ApiError> {
        if slot.pending.fetch_add(1, Ordering::AcqRel) >= MAX_PENDING_STEPS {
            slot.pending.fetch_sub(1, Ordering::AcqRel);
            let mut e = ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                Code::Overloaded,
                format!(
                    "{MAX_PENDING_STEPS} steps of this session are already waiting: step it one period at a time"
                ),
            );
            e.retry_after_s = Some(1);
            return Err(e);
        }
        Ok(Pending(Arc::clone(slot)))
    }
}

impl Drop for Pending {
    fn drop(&mut self) {
        self.0.pending.fetch_sub(1, Ordering::AcqRel);
    }
}

/// One step of the session `held` (of `slot`): the plans made for it adopted, the step, the
/// plans it asks for handed on; the serialised response and the step's time (µs).
fn step_held(
    store: &SessionStore,
    slot: &Slot,
    held: &mut Held,
    input: &StepInput,
) -> Result<(Vec<u8>, f64), StepError> {
    let started = Instant::now();
    let Held { session, made } = held;
    for plans in made.try_iter() {
        session.adopt_plans(plans);
    }
    let out = session.step(input);
    store.hand_plans(session, &slot.made_to);
    slot.tracked.store(session.tracked(), Ordering::Relaxed);
    let compute_us = started.elapsed().as_secs_f64() * 1e6;
    out.map(|o| {
        let body = to_response(&o, compute_us);
        (serde_json::to_vec(&body).unwrap_or_default(), compute_us)
    })
}

/// One step of `slot`; the serialised response.
async fn run_step(
    state: &Arc<AppState>,
    slot: Arc<Slot>,
    request: StepRequest,
) -> Result<Vec<u8>, ApiError> {
    let input = to_input(&request, slot.dof)?;
    let _pending = Pending::enter(&slot)?;
    let small = input.observed.len() <= INLINE_MAX_OBSERVED
        && slot.tracked.load(Ordering::Relaxed) <= INLINE_MAX_OBSERVED;
    // With the planner thread, a step never plans (`Session::plan_elsewhere`): it is bounded
    // (IK, the window, the whole-arm check over the horizon; p99 under a millisecond) and runs
    // on the async worker itself — measured with `examples/loadgen.rs` (100 sessions at 50 Hz
    // on two cores), handing it to the blocking pool cost two thread switches per step, 10–20 %
    // more server CPU and a worse p99. Without the thread a step may make a plan (up to the
    // step deadline) and runs off the async workers: on them, such steps made the p99 latency
    // 3–4 times worse. A step with many obstacles (its checks grow with them) runs there too,
    // so that a client cannot hold an async worker with them.
    let done = if state.sessions.planner_running && small {
        let mut held = slot.held.lock().await;
        Ok(step_held(&state.sessions, &slot, &mut held, &input))
    } else {
        let mut held = Arc::clone(&slot.held).lock_owned().await;
        let store = Arc::clone(state);
        super::runtime::spawn_heavy(move || step_held(&store.sessions, &slot, &mut held, &input))
            .await
    };
    match done {
        Ok(Ok((json, us))) => {
            state.metrics.stage("session_step", us * 1e-6);
            Ok(json)
        }
        Ok(Err(e)) => Err(step_error(&e)),
        Err(e) => {
            tracing::error!(error = %e, "session step failed");
            Err(ApiError::internal())
        }
    }
}

/// `POST /v1/sessions/{id}/step`.
#[utoipa::path(
    post,
    path = "/v1/sessions/{session_id}/step",
    request_body = StepRequest,
    params(("session_id" = String, Path)),
    responses(
        (status = 200, description = "The command for the end of the period", body = StepResponse),
        (status = 404, description = "No such session (or it timed out)", body = super::error::Problem, content_type = "application/problem+json"),
        (status = 422, description = "INVALID_REQUEST with `pointer`: a step in the past (/t_s), joints far from the last command (/joints_rad/j), the wrong number of joints, a bad obstacle", body = super::error::Problem, content_type = "application/problem+json"),
    )
)]
pub(super) async fn step_session(
    State(state): State<Arc<AppState>>,
    Extension(id): Extension<RequestId>,
    ProblemPath(session_id): ProblemPath<String>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Response {
    let result = async {
        let slot = state.sessions.get(&session_id)?;
        let bytes = super::checked_body(&headers, body, false)?
            .ok_or_else(|| ApiError::invalid("", "a body is required"))?;
        let request =
            super::read_off_worker(&state, bytes.len(), move || step_json(&bytes)).await?;
        let json = run_step(&state, slot, request).await?;
        Ok::<_, ApiError>(([(header::CONTENT_TYPE, "application/json")], json).into_response())
    }
    .await;
    result.unwrap_or_else(|e| e.with_request_id(&id.0).into_response())
}

/// `GET /v1/sessions/{id}/ws`: each text message a step request, each answer its response or
/// a problem document (with `status`).
#[utoipa::path(
    get,
    path = "/v1/sessions/{session_id}/ws",
    params(("session_id" = String, Path)),
    responses(
        (status = 101, description = "WebSocket: send StepRequest JSON text messages, receive StepResponse JSON (or a problem document)"),
        (status = 404, description = "No such session", body = super::error::Problem, content_type = "application/problem+json"),
    )
)]
pub(super) async fn session_ws(
    State(state): State<Arc<AppState>>,
    Extension(id): Extension<RequestId>,
    ProblemPath(session_id): ProblemPath<String>,
    ws: Result<WebSocketUpgrade, WebSocketUpgradeRejection>,
) -> Response {
    let result = (|| {
        // The session first: an unknown one is 404 whatever the request's headers.
        let slot = state.sessions.get(&session_id)?;
        let ws = ws.map_err(|e| {
            ApiError::new(
                e.status(),
                Code::InvalidRequest,
                format!("not a WebSocket upgrade: {}", e.body_text()),
            )
        })?;
        // An upgraded connection leaves the server's connection cap: the sockets have their
        // own, one per session (a new socket replaces the session's last one).
        let Some(ticket) = SocketTicket::take(&state) else {
            let mut e = ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                Code::Overloaded,
                format!(
                    "{} session sockets are open, the most this server keeps",
                    state.sessions.max
                ),
            );
            e.retry_after_s = Some(1);
            return Err(e);
        };
        let mut ended = slot.socket.subscribe();
        let mut mine = ENDED;
        slot.socket.send_if_modified(|n| {
            if *n == ENDED {
                return false;
            }
            *n += 1;
            mine = *n;
            true
        });
        if mine == ENDED {
            return Err(ApiError::not_found(format!("no session `{session_id}`")));
        }
        ended.mark_unchanged();
        drop(slot);
        let limit = state.config.max_body_bytes;
        // A step is a few hundred bytes: tungstenite's default 128 KiB read buffer is zeroed
        // for every frame read (measured: 6 % of the server's CPU with 100 sessions at 50
        // Hz). Larger messages are read in several chunks.
        Ok(ws
            .max_message_size(limit)
            .max_frame_size(limit)
            .read_buffer_size(WS_READ_BUFFER_BYTES)
            .max_write_buffer_size(WS_MAX_WRITE_BUFFER_BYTES)
            .on_upgrade(move |socket| async move {
                let _ticket = ticket;
                stream_steps(state, session_id, socket, ended, mine).await;
            }))
    })();
    result.unwrap_or_else(|e| e.with_request_id(&id.0).into_response())
}

/// The WebSocket read buffer (bytes): what one read takes from the socket.
const WS_READ_BUFFER_BYTES: usize = 4096;

/// Most bytes of replies a socket may have waiting to be sent; a client that does not read
/// its replies has its socket closed once they reach it (or once one send waits
/// [`WS_SEND_TIMEOUT`]).
const WS_MAX_WRITE_BUFFER_BYTES: usize = 1 << 20;

/// Longest a reply may wait to be written to a session socket.
const WS_SEND_TIMEOUT: Duration = Duration::from_secs(2);

/// One open session socket, counted until dropped (at most one per session the server keeps).
struct SocketTicket(Arc<AppState>);

impl SocketTicket {
    fn take(state: &Arc<AppState>) -> Option<SocketTicket> {
        let open = &state.sessions.sockets;
        let mut now = open.load(Ordering::Relaxed);
        loop {
            if now >= state.sessions.max {
                return None;
            }
            match open.compare_exchange(now, now + 1, Ordering::AcqRel, Ordering::Relaxed) {
                Ok(_) => return Some(SocketTicket(Arc::clone(state))),
                Err(seen) => now = seen,
            }
        }
    }
}

impl Drop for SocketTicket {
    fn drop(&mut self) {
        self.0.sessions.sockets.fetch_sub(1, Ordering::AcqRel);
    }
}

/// Why a session socket closes (its close frame's reason).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Closing {
    /// The session was deleted or timed out.
    Ended,
    /// A newer socket serves the session.
    Replaced,
    /// No step for the session's idle time (pings do not count).
    Idle,
    /// The client closed it, or it broke.
    Peer,
}

/// Steps read from `socket` until it closes, the session ends, a newer socket takes over, or
/// no step comes for the session's idle time. Every send has a deadline
/// ([`WS_SEND_TIMEOUT`]): a client that does not read its replies loses its socket.
async fn stream_steps(
    state: Arc<AppState>,
    session_id: String,
    mut socket: WebSocket,
    mut ended: tokio::sync::watch::Receiver<u64>,
    mine: u64,
) {
    let idle = state.sessions.idle;
    let mut quiet_until = tokio::time::Instant::now() + idle;
    let closing = loop {
        let message = tokio::select! {
            m = socket.recv() => match m {
                Some(Ok(m)) => m,
                _ => break Closing::Peer,
            },
            changed = ended.changed() => {
                let now = *ended.borrow_and_update();
                if changed.is_err() || now == ENDED {
                    break Closing::Ended;
                }
                if now != mine {
                    break Closing::Replaced;
                }
                continue;
            }
            () = tokio::time::sleep_until(quiet_until) => break Closing::Idle,
        };
        let text = match message {
            Message::Text(t) => t,
            Message::Close(_) => break Closing::Peer,
            Message::Ping(_) | Message::Pong(_) => continue,
            Message::Binary(_) => {
                let e = ApiError::new(
                    StatusCode::BAD_REQUEST,
                    Code::InvalidRequest,
                    "send steps as JSON text messages",
                );
                if send_problem(&mut socket, e).await.is_err() {
                    break Closing::Peer;
                }
                continue;
            }
        };
        quiet_until = tokio::time::Instant::now() + idle;
        let answer = async {
            let slot = state.sessions.get(&session_id)?;
            let request =
                super::read_off_worker(&state, text.len(), move || step_json(text.as_bytes()))
                    .await?;
            run_step(&state, slot, request).await
        }
        .await;
        let sent = match answer {
            Ok(json) => {
                // serde_json writes UTF-8: taken as it is, not copied.
                let text = String::from_utf8(json)
                    .unwrap_or_else(|e| String::from_utf8_lossy(e.as_bytes()).into_owned());
                send_within(&mut socket, Message::Text(text.into())).await
            }
            Err(e) => {
                let gone = e.status == StatusCode::NOT_FOUND;
                let sent = send_problem(&mut socket, e).await;
                if gone {
                    break Closing::Ended;
                }
                sent
            }
        };
        if sent.is_err() {
            break Closing::Peer;
        }
    };
    let reason = match closing {
        Closing::Peer => return,
        Closing::Ended => "the session has ended",
        Closing::Replaced => "a newer socket serves this session",
        Closing::Idle => "no step for the session's idle time",
    };
    let frame = axum::extract::ws::CloseFrame {
        code: axum::extract::ws::close_code::NORMAL,
        reason: reason.into(),
    };
    let _ = send_within(&mut socket, Message::Close(Some(frame))).await;
}

/// Sends `message` within [`WS_SEND_TIMEOUT`].
async fn send_within(socket: &mut WebSocket, message: Message) -> Result<(), axum::Error> {
    match tokio::time::timeout(WS_SEND_TIMEOUT, socket.send(message)).await {
        Ok(sent) => sent,
        Err(_) => Err(axum::Error::new("the client does not read its replies")),
    }
}

async fn send_problem(socket: &mut WebSocket, e: ApiError) -> Result<(), axum::Error> {
    let text = serde_json::to_string(&e.problem).unwrap_or_default();
    send_within(socket, Message::Text(text.into())).await
}

/// `GET /v1/sessions/{id}`'s query: a page of the executed commands.
#[derive(Debug, Clone, Copy, Default, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct StatePage {
    /// The first command to list, counted from the session's start (the start is 0),
    /// dropped ones included; default 0 (from the oldest kept).
    pub from: Option<u64>,
    /// Most commands to list: 1 … 10000; default 2000.
    pub limit: Option<u64>,
}

/// Commands a state document lists by default.
pub const DEFAULT_STATE_POINTS: usize = 2_000;
/// Most commands one state document lists (about 2.6 MB of JSON for six joints).
pub const MAX_STATE_POINTS: usize = 10_000;

/// The page of a state request's query (`from=K&limit=N`: unsigned integers, each at most
/// once, nothing else): its first command and length, or the 422 naming the parameter
/// (`/from`, `/limit`).
fn state_page(query: Option<&str>) -> Result<(u64, usize), ApiError> {
    let mut page = StatePage::default();
    for pair in query.unwrap_or("").split('&').filter(|p| !p.is_empty()) {
        let (key, value) = pair.split_once('=').unwrap_or((pair, ""));
        let key = crate::validate::truncated(key, 40);
        let pointer = format!("/{key}");
        let slot = match &*key {
            "from" => &mut page.from,
            "limit" => &mut page.limit,
            _ => {
                return Err(ApiError::invalid(
                    &pointer,
                    "is not a parameter of a state request (known: from, limit)",
                ));
            }
        };
        let n: u64 = value.parse().map_err(|_| {
            ApiError::invalid(
                &pointer,
                format!(
                    "must be an unsigned integer, got `{}`",
                    crate::validate::truncated(value, 40)
                ),
            )
        })?;
        if slot.replace(n).is_some() {
            return Err(ApiError::invalid(&pointer, "is given twice"));
        }
    }
    let limit = match page.limit {
        None => DEFAULT_STATE_POINTS,
        Some(n) if (1..=MAX_STATE_POINTS as u64).contains(&n) => n as usize,
        Some(n) => {
            return Err(ApiError::invalid(
                "/limit",
                format!("must be 1 … {MAX_STATE_POINTS} commands, got {n}"),
            ));
        }
    };
    Ok((page.from.unwrap_or(0), limit))
}

/// `GET /v1/sessions/{id}`.
#[utoipa::path(
    get,
    path = "/v1/sessions/{session_id}",
    params(("session_id" = String, Path), StatePage),
    responses(
        (status = 200, description = "The session's state and a page of its executed commands (`trajectory_from`, `trajectory_next`)", body = SessionState),
        (status = 404, description = "No such session", body = super::error::Problem, content_type = "application/problem+json"),
        (status = 422, description = "A bad page (`from`, `limit`)", body = super::error::Problem, content_type = "application/problem+json"),
    )
)]
pub(super) async fn get_session(
    State(state): State<Arc<AppState>>,
    Extension(id): Extension<RequestId>,
    ProblemPath(session_id): ProblemPath<String>,
    axum::extract::RawQuery(query): axum::extract::RawQuery,
) -> Response {
    let result = async {
        let (from, limit) = state_page(query.as_deref())?;
        let slot = state.sessions.get(&session_id)?;
        // Read and written off the async workers (a page is up to a few MB of JSON); the
        // session's own steps wait meanwhile, no other session's.
        let held = Arc::clone(&slot.held).lock_owned().await;
        let json = super::runtime::spawn_heavy(move || {
            let page = Page { from, limit };
            let body = describe(&session_id, &slot.robot_id, &held.session, page);
            drop(held);
            let mut out = crate::preempt::Writer::default();
            serde_json::to_writer(&mut out, &body).map(|()| out.out)
        })
        .await;
        match json {
            Ok(Ok(json)) => Ok(super::json_response(&state, Bytes::from(json))),
            _ => Err(ApiError::internal()),
        }
    }
    .await;
    result.unwrap_or_else(|e: ApiError| e.with_request_id(&id.0).into_response())
}

/// Which executed commands a state document lists.
#[derive(Debug, Clone, Copy)]
struct Page {
    from: u64,
    limit: usize,
}

fn describe(session_id: &str, robot_id: &str, s: &Session, page: Page) -> SessionState {
    let ex = s.executed();
    let tr = &ex.trajectory;
    let (global, nodes) = s.global_path();
    let stats = s.stats();
    let kept = tr.t_s.len();
    let dropped = ex.dropped as u64;
    let total = dropped + kept as u64;
    let first = page.from.clamp(dropped, total);
    let start = (first - dropped) as usize;
    let end = start.saturating_add(page.limit).min(kept);
    SessionState {
        session_id: session_id.to_owned(),
        robot: robot_id.to_owned(),
        planner: s.options().planner.name(),
        status: s.status(),
        reason: s.reason().map(str::to_owned),
        t_s: s.commanded().0,
        tcp_mm: mm(&s.tcp()),
        goal_mm: mm(&s.goal()),
        steps: stats.steps,
        holds: stats.holds,
        holding_steps: stats.holding_steps,
        replans: stats.replans,
        tracks: s
            .tracks()
            .into_iter()
            .map(|(id, c, v, r)| TrackBody {
                id,
                center_mm: mm(&c),
                velocity_mm_s: mm_v(&v),
                radius_mm: r * 1e3,
            })
            .collect(),
        events: ex
            .events
            .iter()
            .map(|(t, st, r)| EventBody {
                t_s: *t,
                status: *st,
                reason: r.clone(),
            })
            .collect(),
        global_path_mm: global.iter().map(mm).collect(),
        key_nodes_mm: nodes.iter().map(mm).collect(),
        joint_names: tr.joint_names.clone(),
        trajectory: (start..end)
            .inspect(|_| {
                crate::preempt::point();
            })
            .map(|k| ExecutedPoint {
                t_s: tr.t_s[k],
                positions_rad: tr.positions_rad[k].to_vec(),
                velocities_rad_s: tr.velocities_rad_s[k].to_vec(),
                accelerations_rad_s2: tr.accelerations_rad_s2[k].to_vec(),
                tcp_mm: mm(&tr.tcp_m[k]),
                clearance_mm: finite_mm(tr.clearance_m[k]),
                status: ex.status[k],
            })
            .collect(),
        dropped_points: ex.dropped,
        trajectory_from: dropped + start as u64,
        trajectory_next: (end < kept).then_some(dropped + end as u64),
        trajectory_total: total,
    }
}

/// `GET /v1/sessions/{id}/trajectory.csv`.
#[utoipa::path(
    get,
    path = "/v1/sessions/{session_id}/trajectory.csv",
    params(("session_id" = String, Path)),
    responses(
        (status = 200, description = "The executed commands as CSV (the plan CSV's columns)", content_type = "text/csv"),
        (status = 404, description = "No such session", body = super::error::Problem, content_type = "application/problem+json"),
    )
)]
pub(super) async fn get_session_csv(
    State(state): State<Arc<AppState>>,
    Extension(id): Extension<RequestId>,
    ProblemPath(session_id): ProblemPath<String>,
) -> Response {
    let result = async {
        let slot = state.sessions.get(&session_id)?;
        let held = Arc::clone(&slot.held).lock_owned().await;
        // Written off the async workers, under the session (its own steps wait meanwhile).
        let csv = super::runtime::spawn_heavy(move || {
            let mut out = crate::preempt::Writer::default();
            crate::export::csv::write(&held.session.executed().trajectory, &mut out)
                .map(|()| out.out)
        })
        .await;
        match csv {
            Ok(Ok(out)) => Ok(super::csv_response(&state, Bytes::from(out))),
            _ => Err(ApiError::internal()),
        }
    }
    .await;
    result.unwrap_or_else(|e: ApiError| e.with_request_id(&id.0).into_response())
}

/// `DELETE /v1/sessions/{id}`.
#[utoipa::path(
    delete,
    path = "/v1/sessions/{session_id}",
    params(("session_id" = String, Path)),
    responses(
        (status = 204, description = "Ended"),
        (status = 404, description = "No such session", body = super::error::Problem, content_type = "application/problem+json"),
    )
)]
pub(super) async fn delete_session(
    State(state): State<Arc<AppState>>,
    Extension(id): Extension<RequestId>,
    ProblemPath(session_id): ProblemPath<String>,
) -> Response {
    if state.sessions.remove(&session_id) {
        StatusCode::NO_CONTENT.into_response()
    } else {
        ApiError::not_found(format!("no session `{session_id}`"))
            .with_request_id(&id.0)
            .into_response()
    }
}
