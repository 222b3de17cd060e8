//! Middleware and fallbacks: the request id and the request log, the route label of the
//! metrics, 404 and 405 as problem documents.

use super::*;

/// Whether a body rejection comes from the body timeout ([`ServeConfig::body_timeout_s`]).
pub(super) fn timed_out(e: &BytesRejection) -> bool {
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
pub(super) async fn request_id(
    State(state): State<Arc<AppState>>,
    mut req: Request,
    next: Next,
) -> Response {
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
pub(super) fn route_of(path: &str) -> &'static str {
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
pub(super) async fn metrics_text(State(state): State<Arc<AppState>>) -> Response {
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

/// 405 as a problem document (with the route's `Allow` header kept by the router).
pub(super) async fn method_not_allowed(
    Extension(id): Extension<RequestId>,
    req: Request,
) -> ApiError {
    ApiError::new(
        StatusCode::METHOD_NOT_ALLOWED,
        crate::serve::error::ServiceCode::MethodNotAllowed,
        format!("{} is not allowed on {}", req.method(), req.uri().path()),
    )
    .with_request_id(&id.0)
}
