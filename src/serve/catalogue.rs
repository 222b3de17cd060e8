//! What the service offers: robots, bundled scenarios (and planning one), health, the
//! embedded viewer and the OpenAPI document.

use super::*;

/// The robots this server plans for.
#[utoipa::path(get, path = "/v1/robots", responses((status = 200, body = [RobotSummary])))]
pub(super) async fn list_robots(State(state): State<Arc<AppState>>) -> Json<Vec<RobotSummary>> {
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
pub(super) async fn get_robot(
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
pub(super) async fn list_scenarios(
    State(state): State<Arc<AppState>>,
) -> Json<Vec<ScenarioSummary>> {
    Json(
        state
            .scenarios
            .iter()
            .map(|s| ScenarioSummary {
                name: s.name.clone(),
                description: s.description.clone(),
                units: s.request.units.symbol().to_owned(),
                planner: s.request.planner.name().to_owned(),
                arm: s.request.robot.is_some(),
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
pub(super) async fn plan_scenario(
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
            None => scenario.request.planner,
            Some(p) => p.parse().map_err(|e: crate::plan::UnknownPlanner| {
                ApiError::invalid("/planner", e.to_string())
            })?,
        };
        let budget = state.limits().budget_ms(request.time_budget_ms)?;
        let seed = request.seed.unwrap_or(0);
        // Bundled arm scenarios use the bundled arm.
        let robot_id = scenario
            .request
            .robot
            .as_ref()
            .map(|_| BUNDLED_ROBOT_ID.to_owned());
        let job = Job {
            arrival,
            name: scenario.name.clone(),
            request: scenario.request.clone(),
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
pub(super) async fn healthz(State(state): State<Arc<AppState>>) -> Json<Health> {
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
pub(super) const VIEWER_HTML: &str = include_str!("static/index.html");
pub(super) const VIEWER_JS: &str = include_str!("static/viewer.js");
pub(super) const VIEWER_CSS: &str = include_str!("static/viewer.css");

pub(super) async fn viewer_page() -> Response {
    (
        [(header::CONTENT_TYPE, "text/html; charset=utf-8")],
        VIEWER_HTML,
    )
        .into_response()
}

pub(super) async fn viewer_js() -> Response {
    (
        [(header::CONTENT_TYPE, "text/javascript; charset=utf-8")],
        VIEWER_JS,
    )
        .into_response()
}

pub(super) async fn viewer_css() -> Response {
    (
        [(header::CONTENT_TYPE, "text/css; charset=utf-8")],
        VIEWER_CSS,
    )
        .into_response()
}

pub(super) async fn openapi() -> Json<utoipa::openapi::OpenApi> {
    Json(ApiDoc::openapi())
}
