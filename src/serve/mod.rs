//! `armplan serve`: the HTTP motion service (axum on tokio).
//!
//! Planning is CPU-bound: it runs on tokio's blocking pool behind a concurrency limit
//! (`concurrency` plans at once, `queue` more waiting; beyond that `503 OVERLOADED` with
//! `Retry-After`). Each plan honours its deadline (the request's `time_budget_ms`, capped by the
//! server) and a cancel flag that is raised when the client goes away. Every request gets an id
//! (`x-request-id`, taken from the request when it has one), which appears in the log, in the
//! response headers and in every problem document. Errors are `application/problem+json`
//! ([`error`]).

pub mod api;
pub mod bulk;
pub mod deadline;
pub mod error;
pub mod hooks;
pub mod json;
pub mod metrics;
pub mod runtime;
pub mod sessions;
pub mod shape;
pub mod store;
pub mod wire;

mod catalogue;
mod extract;
mod middleware;
mod moveit;
mod plans;
mod server;

use self::catalogue::*;
use self::extract::*;
pub use self::extract::{INLINE_BODY_BYTES, read_plan_request, read_step_request};
use self::metrics::GaugeGuard;
use self::middleware::*;
use self::plans::*;
pub use self::server::*;

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{DefaultBodyLimit, Path, Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Extension, Json, Router};
use tokio::sync::Semaphore;
use utoipa::OpenApi;

use self::api::{
    Health, Limits, PlanRequest, PlanResponse, RobotBody, RobotSummary, ScenarioPlanRequest,
    ScenarioSummary,
};
use self::error::ApiError;
use self::store::{PlanStore, StoredPlan};
use crate::plan::{Code, PlanContext, PlannerKind};
use crate::robot::Robot;
use crate::scenario::runner::{self, Run};
use crate::scenario::{BUNDLED, Scenario};

/// The id of the bundled robot.
pub const BUNDLED_ROBOT_ID: &str = "melfa-rv4fl";

/// Server settings (`armplan serve` flags).
#[derive(Debug, Clone)]
pub struct ServeConfig {
    pub concurrency: usize,
    pub queue: usize,
    pub max_obstacles: usize,
    pub default_time_budget_ms: u64,
    pub max_time_budget_ms: u64,
    pub max_body_bytes: usize,
    pub store_capacity: usize,
    /// Most bytes of plans the store keeps (their JSON text and joint trajectories, from which
    /// a CSV is written when asked for). Default 256 MiB.
    pub store_bytes: usize,
    /// Largest plan response (its JSON, or its CSV): a plan that would be larger is answered
    /// `RESPONSE_TOO_LARGE` (predicted before resampling for `sample_period_s`). Default 32 MiB.
    pub max_response_bytes: usize,
    /// Most open connections; beyond them a new one gets `503` and is closed. Default 512.
    pub max_connections: usize,
    /// A request head must arrive within this of the connection waiting for one (also the
    /// idle keep-alive timeout), s. Default 10.
    pub header_timeout_s: f64,
    /// A request body must arrive within this, s (`408` after it). Default 30.
    pub body_timeout_s: f64,
    /// On shutdown, how long open connections may finish, s. Default 30.
    pub shutdown_grace_s: f64,
    /// Most online sessions open at once ([`sessions`]). Default 256.
    pub max_sessions: usize,
    /// A session not stepped for this long is removed, s. Default 60.
    pub session_idle_s: f64,
    /// The most memory all sessions may hold, bytes: each session reserves what it may grow
    /// to ([`sessions::session_bytes`]: its executed commands, tracks and events at their
    /// caps) when it is created, and a creation beyond the budget is `503 OVERLOADED`.
    /// Default 4 GiB: the default 256 sessions at their caps (about 14 MiB each).
    pub session_bytes: usize,
    /// Wall-clock budget of a session step's re-plans when the step makes them itself (no
    /// planner thread: it could not be started), ms. Default 20.
    pub step_deadline_ms: u64,
    /// Wall-clock budget of a session's re-plans made by the planner thread, between its
    /// steps ([`crate::online::SessionOptions::replan_budget_ms`]), ms; a session request may
    /// ask for up to [`sessions::MAX_REQUEST_REPLAN_BUDGET_MS`]. Default 50, the library's
    /// (what `bench --random-arm --online` measures).
    pub replan_budget_ms: u64,
    /// Total rate of the bulk lane ([`bulk`]) that large response bodies (stored plans, CSV,
    /// session state) are paced on, MiB/s, in [`bulk::RATE_RANGE_MIB_PER_S`]. Default 128.
    pub bulk_mib_per_s: f64,
}

impl Default for ServeConfig {
    fn default() -> Self {
        Self {
            concurrency: std::thread::available_parallelism().map_or(2, |n| n.get()),
            queue: 64,
            max_obstacles: 256,
            default_time_budget_ms: 2_000,
            max_time_budget_ms: 30_000,
            max_body_bytes: 256 * 1024,
            store_capacity: 256,
            store_bytes: 256 << 20,
            max_response_bytes: 32 << 20,
            max_connections: 512,
            header_timeout_s: 10.0,
            body_timeout_s: 30.0,
            shutdown_grace_s: 30.0,
            max_sessions: 256,
            session_idle_s: 60.0,
            session_bytes: 4 << 30,
            bulk_mib_per_s: 128.0,
            step_deadline_ms: 20,
            replan_budget_ms: crate::online::DEFAULT_REPLAN_BUDGET_MS,
        }
    }
}

/// Shared by every request.
pub struct AppState {
    pub robots: BTreeMap<String, Arc<Robot>>,
    pub scenarios: Vec<Scenario>,
    pub store: PlanStore,
    pub sessions: sessions::SessionStore,
    pub config: ServeConfig,
    pub metrics: metrics::Metrics,
    /// The timeline large response bodies are paced on.
    pub bulk: Arc<bulk::BulkLane>,
    /// Fault injection for tests ([`hooks`]); none by default.
    pub hooks: hooks::PlanningHooks,
    admission: Arc<Semaphore>,
    workers: Arc<Semaphore>,
    /// Large request bodies being read off the async workers ([`read_off_worker`]).
    readers: Arc<Semaphore>,
    next_request: AtomicU64,
}

impl AppState {
    /// State with the bundled robot and scenarios plus `extra` robots (id → robot).
    pub fn new(
        config: ServeConfig,
        extra: Vec<(String, Robot)>,
    ) -> Result<AppState, Box<dyn std::error::Error + Send + Sync>> {
        let mut robots = BTreeMap::new();
        robots.insert(BUNDLED_ROBOT_ID.to_owned(), Arc::new(Robot::bundled()?));
        for (id, robot) in extra {
            if robots.contains_key(&id) {
                return Err(format!("two robots have the id `{id}`").into());
            }
            robots.insert(id, Arc::new(robot));
        }
        let scenarios = Scenario::all_bundled()?;
        let concurrency = config.concurrency.max(1);
        Ok(AppState {
            robots,
            scenarios,
            store: PlanStore::new(config.store_capacity, config.store_bytes),
            sessions: sessions::SessionStore::new(
                config.max_sessions,
                config.session_idle_s,
                config.session_bytes,
            ),
            bulk: bulk::BulkLane::new(config.bulk_mib_per_s),
            admission: Arc::new(Semaphore::new(concurrency + config.queue)),
            workers: Arc::new(Semaphore::new(concurrency)),
            readers: Arc::new(Semaphore::new(concurrency)),
            next_request: AtomicU64::new(1),
            metrics: metrics::Metrics::default(),
            hooks: hooks::PlanningHooks::default(),
            config,
        })
    }

    /// The robot a request names (`/robot`; default the bundled arm), or the 422 naming the
    /// known ones.
    fn robot<'a>(&'a self, id: Option<&'a str>) -> Result<(&'a str, &'a Arc<Robot>), ApiError> {
        let id = id.unwrap_or(BUNDLED_ROBOT_ID);
        self.robots.get(id).map(|r| (id, r)).ok_or_else(|| {
            ApiError::invalid(
                "/robot",
                format!(
                    "no robot `{id}` (known: {})",
                    self.robots.keys().cloned().collect::<Vec<_>>().join(", ")
                ),
            )
        })
    }

    fn limits(&self) -> Limits {
        Limits {
            max_obstacles: self.config.max_obstacles,
            default_time_budget_ms: self.config.default_time_budget_ms,
            max_time_budget_ms: self.config.max_time_budget_ms,
        }
    }
}

/// The request's id (middleware `request_id`).
#[derive(Debug, Clone)]
pub struct RequestId(pub String);

/// When the request's head arrived (middleware `request_id`): its time budget starts here,
/// so queue wait, planning, the arm stages and serialisation all count.
#[derive(Debug, Clone, Copy)]
pub struct Arrival(pub std::time::Instant);

#[derive(OpenApi)]
#[openapi(
    info(
        title = "armplan",
        description = "Collision-free, dynamically re-planned motion for 6- and 7-joint arms (SDS + FC-DWA). Lengths in mm, angles in rad, times in s unless a field name says otherwise. Errors are application/problem+json."
    ),
    paths(
        create_plan,
        moveit::plan_moveit,
        get_plan,
        get_plan_csv,
        list_robots,
        get_robot,
        list_scenarios,
        plan_scenario,
        sessions::create_session,
        sessions::step_session,
        sessions::session_ws,
        sessions::get_session,
        sessions::get_session_csv,
        sessions::delete_session,
        metrics_text,
        healthz
    ),
    components(schemas(
        PlanRequest,
        PlanResponse,
        ScenarioPlanRequest,
        RobotSummary,
        RobotBody,
        ScenarioSummary,
        Health,
        sessions::SessionRequest,
        sessions::SessionCreated,
        sessions::StepRequest,
        sessions::StepResponse,
        sessions::SessionState,
        error::Problem
    ))
)]
pub struct ApiDoc;

/// The router over `state` (every endpoint, the limits, the request ids).
pub fn router(state: Arc<AppState>) -> Router {
    let limit = state.config.max_body_bytes;
    let body_timeout_s = state.config.body_timeout_s;
    Router::new()
        .route("/v1/plans", post(create_plan))
        .route("/v1/moveit/plan", post(moveit::plan_moveit))
        .route("/v1/plans/{plan_id}", get(get_plan))
        .route("/v1/plans/{plan_id}/trajectory.csv", get(get_plan_csv))
        .route("/v1/robots", get(list_robots))
        .route("/v1/robots/{id}", get(get_robot))
        .route("/v1/scenarios", get(list_scenarios))
        .route("/v1/scenarios/{name}/plan", post(plan_scenario))
        .route("/v1/sessions", post(sessions::create_session))
        .route(
            "/v1/sessions/{session_id}",
            get(sessions::get_session).delete(sessions::delete_session),
        )
        .route(
            "/v1/sessions/{session_id}/step",
            post(sessions::step_session),
        )
        .route("/v1/sessions/{session_id}/ws", get(sessions::session_ws))
        .route(
            "/v1/sessions/{session_id}/trajectory.csv",
            get(sessions::get_session_csv),
        )
        .route("/healthz", get(healthz))
        .route("/openapi.json", get(openapi))
        .route("/metrics", get(metrics_text))
        .route("/", get(viewer_page))
        .route("/viewer.js", get(viewer_js))
        .route("/viewer.css", get(viewer_css))
        .fallback(fallback)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(limit))
        .layer(tower_http::timeout::RequestBodyTimeoutLayer::new(
            Duration::from_secs_f64(body_timeout_s),
        ))
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            request_id,
        ))
        .with_state(state)
}
