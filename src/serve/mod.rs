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
pub mod json;
pub mod metrics;
pub mod runtime;
pub mod sessions;
pub mod shape;
pub mod store;
pub mod wire;

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{DefaultBodyLimit, Path, Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::middleware::{self, Next};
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
    /// Test hook: every planning task panics (to exercise the `INTERNAL` path).
    #[doc(hidden)]
    pub panic_in_planning: bool,
    /// Test hook: every planning task holds its worker this long first (a slow plan, to
    /// exercise the queue's share of the deadline).
    #[doc(hidden)]
    pub planning_delay_ms: u64,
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
            panic_in_planning: false,
            planning_delay_ms: 0,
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
        .layer(middleware::from_fn_with_state(state.clone(), request_id))
        .with_state(state)
}

/// Whether a body rejection comes from the body timeout ([`ServeConfig::body_timeout_s`]).
fn timed_out(e: &BytesRejection) -> bool {
    let mut source: Option<&(dyn std::error::Error + 'static)> = Some(e);
    while let Some(err) = source {
        if err.is::<tower_http::timeout::TimeoutError>() {
            return true;
        }
        source = err.source();
    }
    false
}

/// Gives every request an id, logs it with the outcome, and returns it in `x-request-id`.
async fn request_id(State(state): State<Arc<AppState>>, mut req: Request, next: Next) -> Response {
    let id = req
        .headers()
        .get("x-request-id")
        .and_then(|v| v.to_str().ok())
        .filter(|s| !s.is_empty() && s.len() <= 128 && s.is_ascii())
        .map(str::to_owned)
        .unwrap_or_else(|| {
            format!(
                "req-{:08}",
                state.next_request.fetch_add(1, Ordering::Relaxed)
            )
        });
    let method = req.method().clone();
    let uri = req.uri().path().to_owned();
    let started = std::time::Instant::now();
    req.extensions_mut().insert(RequestId(id.clone()));
    req.extensions_mut().insert(Arrival(started));
    let mut response = next.run(req).await;
    let route = route_of(&uri);
    state
        .metrics
        .requests
        .get_or_create(&metrics::RouteStatus {
            route: route.to_owned(),
            status: response.status().as_u16(),
        })
        .inc();
    state
        .metrics
        .request_seconds
        .get_or_create(&metrics::Route {
            route: route.to_owned(),
        })
        .observe(started.elapsed().as_secs_f64());
    tracing::info!(
        request_id = %id,
        %method,
        path = %uri,
        status = response.status().as_u16(),
        ms = started.elapsed().as_secs_f64() * 1e3,
        "request"
    );
    if let Ok(v) = HeaderValue::from_str(&id) {
        response.headers_mut().insert("x-request-id", v);
    }
    response
}

/// The route template of `path` (a metrics label of bounded cardinality).
fn route_of(path: &str) -> &'static str {
    let parts: Vec<&str> = path.trim_end_matches('/').split('/').collect();
    match parts.as_slice() {
        [""] => "/",
        ["", "healthz"] => "/healthz",
        ["", "metrics"] => "/metrics",
        ["", "openapi.json"] => "/openapi.json",
        ["", "viewer.js"] => "/viewer.js",
        ["", "viewer.css"] => "/viewer.css",
        ["", "v1", "plans"] => "/v1/plans",
        ["", "v1", "plans", _] => "/v1/plans/{plan_id}",
        ["", "v1", "plans", _, "trajectory.csv"] => "/v1/plans/{plan_id}/trajectory.csv",
        ["", "v1", "robots"] => "/v1/robots",
        ["", "v1", "robots", _] => "/v1/robots/{id}",
        ["", "v1", "scenarios"] => "/v1/scenarios",
        ["", "v1", "scenarios", _, "plan"] => "/v1/scenarios/{name}/plan",
        ["", "v1", "sessions"] => "/v1/sessions",
        ["", "v1", "sessions", _] => "/v1/sessions/{session_id}",
        ["", "v1", "sessions", _, "step"] => "/v1/sessions/{session_id}/step",
        ["", "v1", "sessions", _, "ws"] => "/v1/sessions/{session_id}/ws",
        ["", "v1", "sessions", _, "trajectory.csv"] => "/v1/sessions/{session_id}/trajectory.csv",
        _ => "unmatched",
    }
}

/// The service's metrics in the Prometheus text format ([`metrics`]).
#[utoipa::path(get, path = "/metrics", responses((status = 200, description = "Prometheus / OpenMetrics text: requests and plans by route, planner and outcome code, latency histograms per stage, queue depth, store bytes, connections", content_type = "text/plain")))]
async fn metrics_text(State(state): State<Arc<AppState>>) -> Response {
    state.metrics.store_bytes.set(state.store.bytes() as i64);
    state.metrics.store_plans.set(state.store.len() as i64);
    (
        [(
            header::CONTENT_TYPE,
            "application/openmetrics-text; version=1.0.0; charset=utf-8",
        )],
        state.metrics.encode(),
    )
        .into_response()
}

/// Adds 1 to a gauge until dropped.
struct GaugeGuard(prometheus_client::metrics::gauge::Gauge);

impl GaugeGuard {
    fn new(g: &prometheus_client::metrics::gauge::Gauge) -> GaugeGuard {
        g.inc();
        GaugeGuard(g.clone())
    }
}

impl Drop for GaugeGuard {
    fn drop(&mut self) {
        self.0.dec();
    }
}

/// 405 as a problem document (with the route's `Allow` header kept by the router).
async fn method_not_allowed(Extension(id): Extension<RequestId>, req: Request) -> ApiError {
    ApiError::new(
        StatusCode::METHOD_NOT_ALLOWED,
        Code::MethodNotAllowed,
        format!("{} is not allowed on {}", req.method(), req.uri().path()),
    )
    .with_request_id(&id.0)
}

/// axum's [`Path`] whose rejection (a segment that is not valid UTF-8 once percent-decoded,
/// `%ff`) is a problem document like every other error.
struct ProblemPath<T>(T);

impl<S: Send + Sync, T: serde::de::DeserializeOwned + Send> axum::extract::FromRequestParts<S>
    for ProblemPath<T>
{
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        state: &S,
    ) -> Result<Self, ApiError> {
        match Path::<T>::from_request_parts(parts, state).await {
            Ok(Path(v)) => Ok(ProblemPath(v)),
            Err(e) => {
                let err = ApiError::new(
                    StatusCode::BAD_REQUEST,
                    Code::InvalidRequest,
                    format!("the path is not valid: {}", e.body_text()),
                );
                Err(match parts.extensions.get::<RequestId>() {
                    Some(id) => err.with_request_id(&id.0),
                    None => err,
                })
            }
        }
    }
}

async fn fallback(Extension(id): Extension<RequestId>, req: Request) -> ApiError {
    ApiError::not_found(format!(
        "no route for {} {}",
        req.method(),
        req.uri().path()
    ))
    .with_request_id(&id.0)
}

/// The body of a JSON request: the content type, the size limit and the syntax checked, and
/// deserialised with the JSON pointer of the first bad field.
fn json_body<T: serde::de::DeserializeOwned>(
    headers: &HeaderMap,
    body: Result<Bytes, BytesRejection>,
    optional: bool,
    shape: fn(&serde_json::Value) -> Result<(), ApiError>,
) -> Result<Option<T>, ApiError> {
    json_body_with(headers, body, optional, |bytes| from_json(bytes, shape))
}

/// [`json_body`], the checked bytes read by `read`.
fn json_body_with<T>(
    headers: &HeaderMap,
    body: Result<Bytes, BytesRejection>,
    optional: bool,
    read: impl FnOnce(&[u8]) -> Result<T, ApiError>,
) -> Result<Option<T>, ApiError> {
    match checked_body(headers, body, optional)? {
        Some(bytes) => read(&bytes).map(Some),
        None => Ok(None),
    }
}

/// A JSON request's body once its arrival, size and content type are checked (`None`: an
/// optional body left empty).
fn checked_body(
    headers: &HeaderMap,
    body: Result<Bytes, BytesRejection>,
    optional: bool,
) -> Result<Option<Bytes>, ApiError> {
    let bytes = body.map_err(|e| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::new(
                StatusCode::PAYLOAD_TOO_LARGE,
                Code::InvalidRequest,
                "the body is over the size limit",
            )
        } else if timed_out(&e) {
            ApiError::new(
                StatusCode::REQUEST_TIMEOUT,
                Code::InvalidRequest,
                "the request body did not arrive within the body timeout",
            )
        } else {
            ApiError::new(StatusCode::BAD_REQUEST, Code::InvalidRequest, e.body_text())
        }
    })?;
    if optional && bytes.iter().all(u8::is_ascii_whitespace) {
        return Ok(None);
    }
    let json = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .map(|v| v.trim().eq_ignore_ascii_case("application/json"));
    if json != Some(true) {
        return Err(ApiError::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            Code::InvalidRequest,
            "the body must be JSON (Content-Type: application/json)",
        ));
    }
    Ok(Some(bytes))
}

/// Bodies up to this size are read on the async worker (tens of microseconds); larger ones —
/// up to the body limit, hundreds of obstacles: milliseconds of parsing and validation — on
/// the blocking pool (`read_off_worker`).
pub const INLINE_BODY_BYTES: usize = 16 * 1024;

/// `read()` of a body of `bytes`: at once when it is small ([`INLINE_BODY_BYTES`]), else on
/// the blocking pool within one of the reading slots (as many as planning slots; `503` when
/// none frees within a second), so that no client's large bodies hold an async worker.
async fn read_off_worker<T: Send + 'static>(
    state: &AppState,
    bytes: usize,
    read: impl FnOnce() -> Result<T, ApiError> + Send + 'static,
) -> Result<T, ApiError> {
    if bytes <= INLINE_BODY_BYTES {
        return read();
    }
    let permit = tokio::time::timeout(
        Duration::from_secs(1),
        state.readers.clone().acquire_owned(),
    )
    .await;
    let Ok(Ok(permit)) = permit else {
        return Err(ApiError::overloaded(1));
    };
    runtime::spawn_heavy(move || {
        let _permit = permit;
        read()
    })
    .await
    .map_err(|_| ApiError::internal())?
}

/// JSON text as `T`: the syntax checked and duplicate keys refused ([`json`]), then `shape`
/// on its tree, then deserialised with the JSON pointer of the first bad field (an unknown
/// one included).
fn from_json<T: serde::de::DeserializeOwned>(
    bytes: &[u8],
    shape: fn(&serde_json::Value) -> Result<(), ApiError>,
) -> Result<T, ApiError> {
    let value = json::read_unique(bytes).map_err(|e| match e {
        json::ReadError::Syntax(e) => ApiError::new(
            StatusCode::BAD_REQUEST,
            Code::InvalidRequest,
            format!("malformed JSON: {e}"),
        ),
        json::ReadError::Duplicate { pointer } => {
            ApiError::invalid(&pointer, "is given twice: each key at most once per object")
        }
    })?;
    shape(&value)?;
    serde_path_to_error::deserialize::<_, T>(value).map_err(|e| {
        let path = e.path().to_string();
        let pointer = if path == "." {
            String::new()
        } else {
            format!("/{}", path.replace(['.', '['], "/").replace(']', ""))
        };
        ApiError::invalid(&pointer, e.into_inner().to_string())
    })
}

/// A plan request's body read as the service reads it (duplicate keys, shape, fields), or
/// its problem document: the entry point of the `plan_request` fuzz target (`fuzz/`).
pub fn read_plan_request(bytes: &[u8]) -> Result<PlanRequest, ApiError> {
    from_json(bytes, shape::plan_request)
}

/// A session step's body (an HTTP body or a WebSocket message) read as the service reads
/// it: the entry point of the `session_step` fuzz target (`fuzz/`).
pub fn read_step_request(bytes: &[u8]) -> Result<sessions::StepRequest, ApiError> {
    sessions::step_json(bytes)
}

/// Whether the client asked for CSV.
fn wants_csv(headers: &HeaderMap) -> bool {
    headers
        .get(header::ACCEPT)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.split(',').any(|t| t.trim().starts_with("text/csv")))
}

/// Raises the cancel flag when dropped before [`Armed::disarm`]: a client that goes away
/// cancels its plan.
struct Armed(Arc<AtomicBool>, bool);

impl Drop for Armed {
    fn drop(&mut self) {
        if self.1 {
            self.0.store(true, Ordering::Relaxed);
        }
    }
}

/// Plans `scenario` off the async workers, within the limits, and stores it.
/// One plan to make: the scenario, the planner and its seed, the budget, and the controller
/// period to resample the trajectory at (if asked).
struct Job {
    /// When the request arrived (its budget starts there).
    arrival: std::time::Instant,
    scenario: Scenario,
    planner: PlannerKind,
    seed: u64,
    budget_ms: u64,
    sample_period_s: Option<f64>,
}

/// A planning slot: a place among the running plans and their queue (an admission ticket)
/// and a worker (a running plan), both held until the work ends.
pub(crate) struct PlanPermit {
    _ticket: tokio::sync::OwnedSemaphorePermit,
    _worker: tokio::sync::OwnedSemaphorePermit,
}

/// A planning slot for work that arrived at `arrival` with `budget_ms`: `503 OVERLOADED` at
/// once when every slot and queue place is taken, `TIMED_OUT` (stage `queue`) when no slot
/// frees within the budget. Plans and session creations (which plan their global path)
/// share these slots, so neither can crowd the other out beyond them.
pub(crate) async fn admit(
    state: &AppState,
    arrival: std::time::Instant,
    budget_ms: u64,
) -> Result<PlanPermit, ApiError> {
    let Ok(ticket) = state.admission.clone().try_acquire_owned() else {
        return Err(ApiError::overloaded(1));
    };
    let deadline = arrival + Duration::from_millis(budget_ms);
    let queued = GaugeGuard::new(&state.metrics.queue_depth);
    let waited = std::time::Instant::now();
    let worker = tokio::time::timeout_at(
        tokio::time::Instant::from_std(deadline),
        state.workers.clone().acquire_owned(),
    )
    .await;
    drop(queued);
    state.metrics.stage("queue", waited.elapsed().as_secs_f64());
    match worker {
        Ok(Ok(worker)) => Ok(PlanPermit {
            _ticket: ticket,
            _worker: worker,
        }),
        Ok(Err(_)) => Err(ApiError::internal()),
        Err(_) => Err(timed_out_at(arrival, crate::plan::Stage::Queue)),
    }
}

/// `TIMED_OUT` at `stage` for work that arrived at `arrival`.
fn timed_out_at(arrival: std::time::Instant, stage: crate::plan::Stage) -> ApiError {
    ApiError::plan_failed(
        &crate::plan::PlanError::TimedOut {
            after_ms: arrival.elapsed().as_secs_f64() * 1e3,
            stage,
        }
        .into(),
    )
}

async fn plan_and_store(
    state: &Arc<AppState>,
    request_id: &str,
    robot_id: Option<String>,
    job: Job,
) -> Result<(Arc<StoredPlan>, String), ApiError> {
    let Job {
        arrival,
        scenario,
        planner,
        seed,
        budget_ms,
        sample_period_s,
    } = job;
    let permit = match admit(state, arrival, budget_ms).await {
        Ok(permit) => permit,
        Err(e) => {
            if e.problem.code == Code::TimedOut {
                state.metrics.plan(planner.name(), "TIMED_OUT");
            }
            return Err(e);
        }
    };
    let budget = Duration::from_millis(budget_ms);
    let deadline = arrival + budget;
    let running = GaugeGuard::new(&state.metrics.plans_running);
    let planning = std::time::Instant::now();
    let cancel = Arc::new(AtomicBool::new(false));
    let mut armed = Armed(cancel.clone(), true);
    let panic_in_planning = state.config.panic_in_planning;
    let planning_delay_ms = state.config.planning_delay_ms;
    let max_response_bytes = state.config.max_response_bytes;
    let plan_id = state.store.next_id();
    let ids = (plan_id.clone(), request_id.to_owned());
    let task_state = Arc::clone(state);
    // Planning, resampling and serialisation all run here, off the async workers, and all
    // count against the deadline (serialisation through [`deadline::DeadlineWriter`]).
    let task = runtime::spawn_heavy(move || {
        let _permit = permit;
        assert!(!panic_in_planning, "injected planning failure");
        std::thread::sleep(Duration::from_millis(planning_delay_ms));
        let mut ctx = PlanContext::since(seed, arrival, Some(budget));
        ctx.cancel = Some(cancel);
        let mut run = runner::run(&scenario, planner, ctx);
        if let (Some(period), Ok(done), Some(robot)) = (
            sample_period_s,
            run.result.as_mut(),
            scenario.robot.as_ref(),
        ) && let Some(arm) = done.arm.as_mut()
        {
            // Refused before the points exist when they could not be sent.
            let times = arm.motion.times();
            let span = times.last().copied().unwrap_or(0.0) - times.first().copied().unwrap_or(0.0);
            let points = (span / period).floor() + 2.0;
            let predicted = points * RESPONSE_BYTES_PER_POINT as f64;
            if predicted > max_response_bytes as f64 {
                return Err(too_large(predicted as usize, max_response_bytes));
            }
            arm.trajectory = arm.resampled(robot, &scenario.problem.scene, period);
        }
        task_state
            .metrics
            .stage("plan", planning.elapsed().as_secs_f64());
        task_state.metrics.plan(
            planner.name(),
            run.outcome().err().map_or("OK", |e| e.code().as_str()),
        );
        let serialising = std::time::Instant::now();
        let stored = serialise(
            &run,
            &scenario,
            robot_id.as_deref(),
            ids,
            (arrival, deadline),
            max_response_bytes,
        )?;
        task_state
            .metrics
            .stage("serialisation", serialising.elapsed().as_secs_f64());
        Ok(stored)
    });
    let stored = match task.await {
        Ok(done) => done.inspect_err(|e| {
            tracing::info!(request_id, code = %e.problem.code, detail = %e.problem.detail, "plan failed");
        })?,
        Err(e) => {
            tracing::error!(request_id, error = %e, "planning task failed");
            return Err(ApiError::internal());
        }
    };
    armed.1 = false;
    drop(running);
    let stored = state.store.insert(plan_id.clone(), stored);
    state.metrics.store_bytes.set(state.store.bytes() as i64);
    state.metrics.store_plans.set(state.store.len() as i64);
    Ok((stored, plan_id))
}

/// The stored form of a finished run — its JSON response and, for an arm plan, its CSV — or
/// the error to answer: the plan's failure, `TIMED_OUT` at stage `serialisation` once the
/// deadline passes while writing, `RESPONSE_TOO_LARGE` beyond the response limit.
fn serialise(
    run: &Run,
    scenario: &Scenario,
    robot_id: Option<&str>,
    (plan_id, request_id): (String, String),
    (arrival, deadline): (std::time::Instant, std::time::Instant),
    max_response_bytes: usize,
) -> Result<StoredPlan, ApiError> {
    let stop = |e: &std::io::Error, done: usize| match deadline::WriteStop::from(e) {
        deadline::WriteStop::Late => timed_out_at(arrival, crate::plan::Stage::Serialisation),
        deadline::WriteStop::TooLarge => {
            too_large(done.max(max_response_bytes + 1), max_response_bytes)
        }
        deadline::WriteStop::Failed => {
            tracing::error!(request_id = %request_id, error = %e, "serialising a plan");
            ApiError::internal()
        }
    };
    let Some(response) = PlanResponse::from_run(
        run,
        &scenario.problem.scene,
        robot_id,
        plan_id,
        request_id.clone(),
    ) else {
        let mut e = run
            .outcome()
            .err()
            .map(ApiError::plan_failed)
            .unwrap_or_else(ApiError::internal);
        if let Some(r) = &run.robot {
            e.problem.warnings = r.warnings.clone();
        }
        return Err(e);
    };
    let mut json = deadline::DeadlineWriter::new(deadline, max_response_bytes);
    serde_json::to_writer(&mut json, &response).map_err(|e| {
        let io = std::io::Error::from(e);
        stop(&io, max_response_bytes)
    })?;
    let json = json.into_inner();
    // The CSV is written when it is asked for ([`plan_response`]), from this copy.
    let trajectory = run
        .outcome()
        .ok()
        .and_then(|d| d.arm.as_ref())
        .map(|arm| Arc::new(arm.trajectory.clone()));
    // An answer past the deadline is a TIMED_OUT, not a late 200.
    if std::time::Instant::now() > deadline {
        return Err(timed_out_at(arrival, crate::plan::Stage::Serialisation));
    }
    Ok(StoredPlan {
        json: Bytes::from(json),
        trajectory,
    })
}

/// A safe upper estimate of what one trajectory point costs in a response (JSON point and CSV
/// row, 23 numbers each, up to ~20 characters per number).
const RESPONSE_BYTES_PER_POINT: usize = 1000;

/// `RESPONSE_TOO_LARGE` (422): a plan of `bytes` over the limit.
fn too_large(bytes: usize, limit: usize) -> ApiError {
    let mib = |b: usize| b as f64 / (1 << 20) as f64;
    ApiError::new(
        StatusCode::UNPROCESSABLE_ENTITY,
        Code::ResponseTooLarge,
        format!(
            "the plan would take {:.1} MiB, over the server's response limit of {:.1} MiB: ask for a longer sample_period_s (or fewer points)",
            mib(bytes),
            mib(limit)
        ),
    )
}

/// The stored plan as JSON, or as CSV: written from its trajectory on the blocking pool (a
/// long trajectory's CSV is megabytes of formatted numbers), within the server's response
/// limit.
async fn plan_response(
    state: &AppState,
    stored: &StoredPlan,
    csv: bool,
    plan_id: &str,
) -> Result<Response, ApiError> {
    if !csv {
        return Ok(json_response(state, stored.json.clone()));
    }
    let Some(trajectory) = stored.trajectory.clone() else {
        return Err(ApiError::new(
            StatusCode::NOT_ACCEPTABLE,
            Code::InvalidRequest,
            format!("plan {plan_id} has no joint trajectory (not an arm plan): no CSV"),
        ));
    };
    let limit = state.config.max_response_bytes;
    let text = runtime::spawn_heavy(move || {
        let mut out = crate::preempt::Writer::default();
        crate::export::csv::write(&trajectory, &mut out).map(|()| out.out)
    })
    .await;
    match text {
        Ok(Ok(text)) if text.len() <= limit => Ok(csv_response(state, Bytes::from(text))),
        Ok(Ok(text)) => Err(too_large(text.len(), limit)),
        _ => Err(ApiError::internal()),
    }
}

/// A JSON body, paced on the bulk lane when large.
fn json_response(state: &AppState, json: Bytes) -> Response {
    (
        [(header::CONTENT_TYPE, "application/json")],
        state.bulk.body(json),
    )
        .into_response()
}

/// A CSV body, paced on the bulk lane when large.
fn csv_response(state: &AppState, text: Bytes) -> Response {
    (
        [(header::CONTENT_TYPE, "text/csv; charset=utf-8")],
        state.bulk.body(text),
    )
        .into_response()
}

/// Plan a TCP motion for an arm.
#[utoipa::path(
    post,
    path = "/v1/plans",
    request_body = PlanRequest,
    responses(
        (status = 200, description = "The plan (JSON, or the joint CSV with `Accept: text/csv`)", body = PlanResponse),
        (status = 400, description = "Malformed JSON", body = error::Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body over the size limit", body = error::Problem, content_type = "application/problem+json"),
        (status = 415, description = "Not JSON", body = error::Problem, content_type = "application/problem+json"),
        (status = 422, description = "INVALID_REQUEST (with `pointer`), START_IN_COLLISION, GOAL_IN_COLLISION, GOAL_UNREACHABLE, NO_IK_SOLUTION, PLANNING_FAILED (with `reason`), TIMED_OUT", body = error::Problem, content_type = "application/problem+json"),
        (status = 503, description = "OVERLOADED (with Retry-After)", body = error::Problem, content_type = "application/problem+json"),
    )
)]
async fn create_plan(
    State(state): State<Arc<AppState>>,
    Extension(id): Extension<RequestId>,
    Extension(Arrival(arrival)): Extension<Arrival>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Response {
    let result = async {
        let bytes = checked_body(&headers, body, false)?
            .ok_or_else(|| ApiError::invalid("", "a body is required"))?;
        let reading = Arc::clone(&state);
        let (job, robot_id) = read_off_worker(&state, bytes.len(), move || {
            let request: PlanRequest = from_json(&bytes, shape::plan_request)?;
            let (robot_id, robot) = reading.robot(request.robot.as_deref())?;
            let (scenario, planner, seed, budget) =
                request.to_scenario(robot_id, robot, &reading.limits())?;
            let job = Job {
                arrival,
                scenario,
                planner,
                seed,
                budget_ms: budget,
                sample_period_s: request.sample_period_s,
            };
            Ok((job, Some(robot_id.to_owned())))
        })
        .await?;
        let (stored, plan_id) = plan_and_store(&state, &id.0, robot_id, job).await?;
        plan_response(&state, &stored, wants_csv(&headers), &plan_id).await
    }
    .await;
    result.unwrap_or_else(|e| e.with_request_id(&id.0).into_response())
}

/// The stored plan `plan_id` as JSON or CSV, or 404.
async fn stored_plan(state: &AppState, id: &RequestId, plan_id: &str, csv: bool) -> Response {
    let answer = match state.store.get(plan_id) {
        Some(stored) => plan_response(state, &stored, csv, plan_id).await,
        None => Err(ApiError::not_found(format!(
            "no plan `{plan_id}` (unknown, or evicted)"
        ))),
    };
    answer.unwrap_or_else(|e| e.with_request_id(&id.0).into_response())
}

/// A stored plan.
#[utoipa::path(
    get,
    path = "/v1/plans/{plan_id}",
    params(("plan_id" = String, Path, description = "From a plan response")),
    responses(
        (status = 200, body = PlanResponse),
        (status = 404, description = "Unknown or evicted", body = error::Problem, content_type = "application/problem+json"),
    )
)]
async fn get_plan(
    State(state): State<Arc<AppState>>,
    Extension(id): Extension<RequestId>,
    headers: HeaderMap,
    ProblemPath(plan_id): ProblemPath<String>,
) -> Response {
    stored_plan(&state, &id, &plan_id, wants_csv(&headers)).await
}

/// A stored plan's joint trajectory as CSV.
#[utoipa::path(
    get,
    path = "/v1/plans/{plan_id}/trajectory.csv",
    params(("plan_id" = String, Path, description = "From a plan response")),
    responses(
        (status = 200, description = "t_s, <joint>_rad..., <joint>_rad_s..., x_mm, y_mm, z_mm, clearance_mm", content_type = "text/csv"),
        (status = 404, body = error::Problem, content_type = "application/problem+json"),
    )
)]
async fn get_plan_csv(
    State(state): State<Arc<AppState>>,
    Extension(id): Extension<RequestId>,
    ProblemPath(plan_id): ProblemPath<String>,
) -> Response {
    stored_plan(&state, &id, &plan_id, true).await
}

/// The robots this server plans for.
#[utoipa::path(get, path = "/v1/robots", responses((status = 200, body = [RobotSummary])))]
async fn list_robots(State(state): State<Arc<AppState>>) -> Json<Vec<RobotSummary>> {
    Json(
        state
            .robots
            .iter()
            .map(|(id, r)| RobotSummary {
                id: id.clone(),
                name: r.name.clone(),
                joints: r.joints.len(),
            })
            .collect(),
    )
}

/// One robot: joints, limits, TCP, collision shapes.
#[utoipa::path(
    get,
    path = "/v1/robots/{id}",
    params(("id" = String, Path, description = "Robot id")),
    responses(
        (status = 200, body = RobotBody),
        (status = 404, body = error::Problem, content_type = "application/problem+json"),
    )
)]
async fn get_robot(
    State(state): State<Arc<AppState>>,
    Extension(rid): Extension<RequestId>,
    ProblemPath(id): ProblemPath<String>,
) -> Response {
    match state.robots.get(&id) {
        Some(r) => Json(RobotBody::new(&id, r)).into_response(),
        None => ApiError::not_found(format!("no robot `{id}`"))
            .with_request_id(&rid.0)
            .into_response(),
    }
}

/// The bundled scenarios.
#[utoipa::path(get, path = "/v1/scenarios", responses((status = 200, body = [ScenarioSummary])))]
async fn list_scenarios(State(state): State<Arc<AppState>>) -> Json<Vec<ScenarioSummary>> {
    Json(
        state
            .scenarios
            .iter()
            .map(|s| ScenarioSummary {
                name: s.name.clone(),
                description: s.description.clone(),
                units: s.units.symbol().to_owned(),
                planner: s.planner.name().to_owned(),
                arm: s.robot.is_some(),
            })
            .collect(),
    )
}

/// Plan a bundled scenario (body optional: planner, seed, time budget).
#[utoipa::path(
    post,
    path = "/v1/scenarios/{name}/plan",
    params(("name" = String, Path, description = "A name from GET /v1/scenarios")),
    request_body(content = Option<ScenarioPlanRequest>, description = "Optional"),
    responses(
        (status = 200, body = PlanResponse),
        (status = 404, body = error::Problem, content_type = "application/problem+json"),
        (status = 422, body = error::Problem, content_type = "application/problem+json"),
        (status = 503, body = error::Problem, content_type = "application/problem+json"),
    )
)]
async fn plan_scenario(
    State(state): State<Arc<AppState>>,
    Extension(id): Extension<RequestId>,
    Extension(Arrival(arrival)): Extension<Arrival>,
    ProblemPath(name): ProblemPath<String>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Response {
    let result = async {
        let scenario = state
            .scenarios
            .iter()
            .find(|s| s.name == name)
            .cloned()
            .ok_or_else(|| {
                ApiError::not_found(format!(
                    "no bundled scenario `{name}` (known: {})",
                    BUNDLED
                        .iter()
                        .map(|(n, _)| *n)
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
            })?;
        let request: ScenarioPlanRequest =
            json_body(&headers, body, true, shape::scenario_request)?.unwrap_or_default();
        let planner = match &request.planner {
            None => scenario.planner,
            Some(p) => p.parse().map_err(|e: crate::plan::UnknownPlanner| {
                ApiError::invalid("/planner", e.to_string())
            })?,
        };
        let budget = state.limits().budget_ms(request.time_budget_ms)?;
        let seed = request.seed.unwrap_or(0);
        // Bundled arm scenarios use the bundled arm.
        let robot_id = scenario.robot.as_ref().map(|_| BUNDLED_ROBOT_ID.to_owned());
        let job = Job {
            arrival,
            scenario,
            planner,
            seed,
            budget_ms: budget,
            sample_period_s: None,
        };
        let (stored, plan_id) = plan_and_store(&state, &id.0, robot_id, job).await?;
        plan_response(&state, &stored, wants_csv(&headers), &plan_id).await
    }
    .await;
    result.unwrap_or_else(|e| e.with_request_id(&id.0).into_response())
}

/// Liveness and the server's limits.
#[utoipa::path(get, path = "/healthz", responses((status = 200, body = Health)))]
async fn healthz(State(state): State<Arc<AppState>>) -> Json<Health> {
    Json(Health {
        status: "ok".to_owned(),
        version: env!("CARGO_PKG_VERSION").to_owned(),
        robots: state.robots.len(),
        plans_stored: state.store.len(),
        max_obstacles: state.config.max_obstacles,
        default_time_budget_ms: state.config.default_time_budget_ms,
        max_time_budget_ms: state.config.max_time_budget_ms,
        max_body_bytes: state.config.max_body_bytes,
        max_response_bytes: state.config.max_response_bytes,
        store_bytes_max: state.config.store_bytes,
        store_bytes: state.store.bytes(),
        max_connections: state.config.max_connections,
        header_timeout_s: state.config.header_timeout_s,
        body_timeout_s: state.config.body_timeout_s,
    })
}

/// The viewer (issue 7): static files embedded in the binary, no CDN.
const VIEWER_HTML: &str = include_str!("static/index.html");
const VIEWER_JS: &str = include_str!("static/viewer.js");
const VIEWER_CSS: &str = include_str!("static/viewer.css");

async fn viewer_page() -> Response {
    (
        [(header::CONTENT_TYPE, "text/html; charset=utf-8")],
        VIEWER_HTML,
    )
        .into_response()
}

async fn viewer_js() -> Response {
    (
        [(header::CONTENT_TYPE, "text/javascript; charset=utf-8")],
        VIEWER_JS,
    )
        .into_response()
}

async fn viewer_css() -> Response {
    (
        [(header::CONTENT_TYPE, "text/css; charset=utf-8")],
        VIEWER_CSS,
    )
        .into_response()
}

async fn openapi() -> Json<utoipa::openapi::OpenApi> {
    Json(ApiDoc::openapi())
}

/// Serves `state` on `addr` until SIGINT or SIGTERM; in-flight requests finish first (their
/// plans are bounded by their deadlines; connections still open after
/// [`ServeConfig::shutdown_grace_s`] are dropped). Calls `ready` with the bound address.
///
/// Connections (HTTP/1.1, hyper) are bounded: at most [`ServeConfig::max_connections`] at once
/// (beyond it a new connection gets an immediate `503 OVERLOADED` problem document and is
/// closed); a request head must arrive within [`ServeConfig::header_timeout_s`] of the
/// connection waiting for one — which also closes an idle keep-alive connection after that
/// long — and a body within [`ServeConfig::body_timeout_s`] (`408`); hyper's own replies to
/// unparseable requests (`400`, `431`, ...) are problem documents too ([`wire`]). An accept error (e.g. out
/// of file descriptors) is logged and retried after a short pause instead of spinning.
pub async fn serve(
    addr: SocketAddr,
    state: Arc<AppState>,
    ready: impl FnOnce(SocketAddr),
) -> std::io::Result<()> {
    use hyper_util::rt::{TokioIo, TokioTimer};
    let listener = tokio::net::TcpListener::bind(addr).await?;
    let bound = listener.local_addr()?;
    // The signal handlers are in place before anyone is told where to connect: a SIGTERM
    // right after the first answer is a graceful shutdown, never the default kill.
    let signals = Signals::register();
    ready(bound);
    let config = state.config.clone();
    let metrics_state = state.clone();
    let app = router(state);
    let connections = Arc::new(Semaphore::new(config.max_connections.max(1)));
    let heads = HeadWaiters::default();
    let mut refusals = RefusalLog::default();
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let mut shutdown = std::pin::pin!(signals.shutdown());
    loop {
        let (stream, peer) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(pair) => pair,
                Err(e) => {
                    tracing::warn!("accept error: {e}; retrying in 50 ms");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            _ = &mut shutdown => break,
        };
        // Small request–response messages (a session step is one WebSocket frame each way):
        // Nagle's algorithm would hold a reply back until the previous segment's ACK.
        if let Err(e) = stream.set_nodelay(true) {
            tracing::debug!(%peer, "TCP_NODELAY not set: {e}");
        }
        // A bounded send buffer: writing a large body (a stored plan of megabytes) copies at
        // most this much into the kernel per write before the connection yields its async
        // worker to the others (the kernel's autotuned buffer took up to 4 MB a write, a
        // millisecond of copying with session steps waiting).
        if let Err(e) = socket2::SockRef::from(&stream).set_send_buffer_size(SEND_BUFFER_BYTES) {
            tracing::debug!(%peer, "SO_SNDBUF not set: {e}");
        }
        // At the cap, the connection that has waited longest without sending a whole request
        // head makes room (`heads`): a slow client cannot hold the slots of prompt ones.
        let permit = match connections.clone().try_acquire_owned() {
            Ok(permit) => Some(permit),
            Err(_) if heads.evict_oldest() => {
                refusals.evicted();
                tokio::time::timeout(EVICTION_WAIT, connections.clone().acquire_owned())
                    .await
                    .ok()
                    .and_then(Result::ok)
            }
            Err(_) => None,
        };
        let Some(permit) = permit else {
            metrics_state.metrics.connections_refused.inc();
            refusals.refused(config.max_connections);
            tokio::spawn(refuse_connection(stream));
            continue;
        };
        let (head, evicted) = heads.waiting();
        let service =
            hyper_util::service::TowerToHyperService::new(tower::ServiceExt::map_request(
                app.clone(),
                move |req: axum::http::Request<hyper::body::Incoming>| {
                    head.arrived();
                    req
                },
            ));
        let mut builder = hyper::server::conn::http1::Builder::new();
        builder
            .timer(TokioTimer::new())
            .header_read_timeout(Duration::from_secs_f64(config.header_timeout_s))
            .max_header_size(MAX_HEADER_BYTES)
            .keep_alive(true);
        // With upgrades: a session's WebSocket (`sessions`).
        let connection = builder
            .serve_connection(TokioIo::new(wire::ProblemIo::new(stream)), service)
            .with_upgrades();
        let open = GaugeGuard::new(&metrics_state.metrics.connections_open);
        let mut stop = stop_rx.clone();
        tokio::spawn(async move {
            let _open = open;
            let mut connection = std::pin::pin!(connection);
            let done = tokio::select! {
                done = connection.as_mut() => done,
                // Made room for a newer connection before sending a whole head: dropped.
                () = evicted => Ok(()),
                // Shutdown: the request in flight finishes, then the connection closes (a
                // WebSocket is dropped).
                _ = async { let _ = stop.wait_for(|s| *s).await; } => {
                    connection.as_mut().graceful_shutdown();
                    connection.await
                }
            };
            if let Err(e) = done {
                tracing::debug!(%peer, "connection closed: {e}");
            }
            drop(permit);
        });
    }
    drop(listener);
    let _ = stop_tx.send(true);
    // Every connection's permit back: all closed.
    let all = u32::try_from(config.max_connections.max(1)).unwrap_or(u32::MAX);
    if tokio::time::timeout(
        Duration::from_secs_f64(config.shutdown_grace_s),
        connections.acquire_many(all),
    )
    .await
    .is_err()
    {
        tracing::warn!(
            "shutdown: connections still open after {} s are dropped",
            config.shutdown_grace_s
        );
    }
    Ok(())
}

/// The send buffer of every connection (bytes): 256 KiB, 256 MB/s at a millisecond's round
/// trip (a cell's network), while one write copies at most that much.
pub const SEND_BUFFER_BYTES: usize = 256 * 1024;

/// How long a connection admitted by evicting another waits for the evicted one's slot.
const EVICTION_WAIT: Duration = Duration::from_millis(100);

/// The open connections that have not yet sent a whole request head, oldest first, each with
/// the means to drop it. At the connection cap the oldest of them is dropped to make room
/// for a new connection ([`serve`]): a client that sends its request promptly is served
/// while slow clients hold the other connections, and a slow client's connection lives only
/// until the next ones push it out.
#[derive(Clone, Default)]
struct HeadWaiters {
    inner: Arc<Mutex<HeadWaitersInner>>,
}

#[derive(Default)]
struct HeadWaitersInner {
    next: u64,
    waiting: BTreeMap<u64, tokio::sync::oneshot::Sender<()>>,
}

/// One connection's place among the [`HeadWaiters`], left when its first head arrives.
#[derive(Clone)]
struct HeadWaiting {
    id: u64,
    arrived: Arc<AtomicBool>,
    waiters: HeadWaiters,
}

impl HeadWaiting {
    /// A request head arrived: the connection is no longer evictable.
    fn arrived(&self) {
        if !self.arrived.swap(true, Ordering::AcqRel) {
            self.waiters.lock().waiting.remove(&self.id);
        }
    }
}

impl HeadWaiters {
    fn lock(&self) -> std::sync::MutexGuard<'_, HeadWaitersInner> {
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// A new connection's place, and the future that resolves if it is evicted.
    fn waiting(&self) -> (HeadWaiting, impl std::future::Future<Output = ()> + use<>) {
        let (tx, rx) = tokio::sync::oneshot::channel();
        let id = {
            let mut inner = self.lock();
            inner.next += 1;
            let id = inner.next;
            inner.waiting.insert(id, tx);
            id
        };
        let place = HeadWaiting {
            id,
            arrived: Arc::new(AtomicBool::new(false)),
            waiters: self.clone(),
        };
        // Resolves only when told to go (a dropped sender — the head arrived — never does).
        let evicted = async move {
            if rx.await.is_err() {
                std::future::pending::<()>().await;
            }
        };
        (place, evicted)
    }

    /// Drops the connection that has waited longest for its first head; false if none waits.
    fn evict_oldest(&self) -> bool {
        let oldest = self.lock().waiting.pop_first();
        oldest.is_some_and(|(_, tx)| tx.send(()).is_ok())
    }
}

/// Connection refusals and evictions, logged as a summary at most every
/// [`REFUSAL_LOG_EVERY`] (a flood of refusals must not become a flood of log lines).
struct RefusalLog {
    refused: u64,
    evicted: u64,
    since: std::time::Instant,
}

/// How often [`RefusalLog`] writes its summary, at most.
const REFUSAL_LOG_EVERY: Duration = Duration::from_secs(10);

impl Default for RefusalLog {
    fn default() -> Self {
        Self {
            refused: 0,
            evicted: 0,
            since: std::time::Instant::now(),
        }
    }
}

impl RefusalLog {
    fn refused(&mut self, max: usize) {
        self.refused += 1;
        self.maybe_log(max);
    }

    fn evicted(&mut self) {
        self.evicted += 1;
        self.maybe_log(0);
    }

    fn maybe_log(&mut self, max: usize) {
        let elapsed = self.since.elapsed();
        if elapsed < REFUSAL_LOG_EVERY && self.refused + self.evicted > 1 {
            return;
        }
        tracing::warn!(
            refused = self.refused,
            evicted_before_their_head = self.evicted,
            seconds = elapsed.as_secs_f64(),
            max,
            "connections at the connection cap"
        );
        self.refused = 0;
        self.evicted = 0;
        self.since = std::time::Instant::now();
    }
}

/// Largest request head (request line and headers): beyond it hyper answers `431`, made a
/// problem document by [`wire::ProblemIo`].
pub const MAX_HEADER_BYTES: usize = 64 * 1024;

/// The answer to a connection over the cap: a short `503 OVERLOADED` problem document, written
/// within a second, then the connection is closed.
async fn refuse_connection(mut stream: tokio::net::TcpStream) {
    use tokio::io::AsyncWriteExt;
    let body = serde_json::json!({
        "type": "about:blank",
        "title": "Service Unavailable",
        "status": 503,
        "code": "OVERLOADED",
        "detail": "the server is at its connection cap; retry shortly",
    })
    .to_string();
    let response = format!(
        "HTTP/1.1 503 Service Unavailable\r\ncontent-type: application/problem+json\r\nretry-after: 1\r\nconnection: close\r\ncontent-length: {}\r\n\r\n{body}",
        body.len()
    );
    let _ = tokio::time::timeout(Duration::from_secs(1), async {
        let _ = stream.write_all(response.as_bytes()).await;
        let _ = stream.shutdown().await;
    })
    .await;
}

/// SIGINT and SIGTERM, registered at once (tokio's `ctrl_c()` registers only when first
/// polled, which a busy accept loop may not do before a signal arrives).
struct Signals {
    #[cfg(unix)]
    interrupt: Option<tokio::signal::unix::Signal>,
    #[cfg(unix)]
    terminate: Option<tokio::signal::unix::Signal>,
}

impl Signals {
    fn register() -> Self {
        #[cfg(unix)]
        {
            use tokio::signal::unix::{SignalKind, signal};
            Self {
                interrupt: signal(SignalKind::interrupt()).ok(),
                terminate: signal(SignalKind::terminate()).ok(),
            }
        }
        #[cfg(not(unix))]
        Self {}
    }

    /// Resolves at the first of them.
    async fn shutdown(self) {
        #[cfg(unix)]
        {
            let wait = |s: Option<tokio::signal::unix::Signal>| async move {
                match s {
                    Some(mut s) => {
                        s.recv().await;
                    }
                    None => std::future::pending::<()>().await,
                }
            };
            tokio::select! {
                () = wait(self.interrupt) => {},
                () = wait(self.terminate) => {},
            }
        }
        #[cfg(not(unix))]
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
        tracing::info!("shutting down: finishing in-flight requests");
    }
}
