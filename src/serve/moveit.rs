//! `POST /v1/moveit/plan?robot=ID`: MoveIt's `PlanningScene` and `MotionPlanRequest` in, a
//! `MotionPlanResponse` (and armplan's own plan) out ([`crate::moveit`]). Read off the async
//! workers like every body, planned through the same admission, deadline and store as
//! `POST /v1/plans`.

use super::*;
use crate::moveit;

/// The query of `POST /v1/moveit/plan`.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct MoveItQuery {
    /// Robot id (`GET /v1/robots`); default the bundled arm.
    robot: Option<String>,
    /// Seed of the sampling planners; default 0.
    seed: Option<u64>,
}

/// Plans a MoveIt request.
#[utoipa::path(
    post,
    path = "/v1/moveit/plan",
    params(
        ("robot" = Option<String>, Query, description = "Robot id (GET /v1/robots); default the bundled arm"),
        ("seed" = Option<u64>, Query, description = "Seed of the sampling planners; default 0"),
    ),
    request_body(content = Object, description = "{\"planning_scene\": moveit_msgs/PlanningScene, \"motion_plan_request\": moveit_msgs/MotionPlanRequest}, as JSON with the messages' own field names"),
    responses(
        (status = 200, description = "{\"motion_plan_response\": moveit_msgs/MotionPlanResponse, \"plan\": PlanResponse, \"warnings\": [...]}; error_code.val is 1"),
        (status = 422, description = "A field of the messages that is wrong or not supported (its pointer), or a plan that failed; `moveit_error_code` is MoveIt's value", body = error::Problem, content_type = "application/problem+json"),
    )
)]
pub(super) async fn plan_moveit(
    State(state): State<Arc<AppState>>,
    Extension(id): Extension<RequestId>,
    Extension(Arrival(arrival)): Extension<Arrival>,
    query: Result<axum::extract::Query<MoveItQuery>, axum::extract::rejection::QueryRejection>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Response {
    let result = async {
        let axum::extract::Query(query) =
            query.map_err(|e| ApiError::invalid("", format!("query: {}", e.body_text())))?;
        let bytes = checked_body(&headers, body, false)?
            .ok_or_else(|| ApiError::invalid("", "a body is required"))?;
        let reading = Arc::clone(&state);
        let robot_name = query.robot.clone();
        let seed = query.seed.unwrap_or(0);
        let (job, robot_id, read) = read_off_worker(&state, reads_inline(&bytes), move || {
            let value = json_tree(&bytes)?;
            let (robot_id, robot) = reading.robot(robot_name.as_deref()).map_err(|mut e| {
                e.problem.pointer = Some("?robot".into());
                e
            })?;
            let limits = reading.limits();
            let read = moveit::read(&value, robot, &limits).map_err(|e| {
                let mut a = ApiError::invalid(&e.field.pointer(), e.field.reason.clone());
                a.problem.moveit_error_code = Some(e.moveit_error_code);
                a
            })?;
            let budget_ms = read.budget_ms.unwrap_or(limits.default_time_budget_ms);
            let job = Job {
                arrival,
                planner: read.request.planner,
                name: "moveit".to_owned(),
                request: read.request.clone(),
                seed,
                budget_ms,
                sample_period_s: None,
            };
            Ok((job, robot_id.to_owned(), read))
        })
        .await?;
        let frame = job
            .request
            .robot
            .as_ref()
            .map_or(String::new(), |r| r.root_link_name().to_owned());
        let (stored, _) = match plan_and_store(&state, &id.0, Some(robot_id), job).await {
            Ok(done) => done,
            Err(mut e) => {
                e.problem.moveit_error_code = Some(match e.problem.code {
                    error::ProblemCode::Plan(code) => moveit::error_code(code),
                    _ => moveit::codes::FAILURE,
                });
                return Err(e);
            }
        };
        // Off the async workers like every serialisation: the response's trajectory in
        // MoveIt's form, then the stored plan's text as it is (not parsed back).
        let text = runtime::spawn_heavy(move || {
            let response = moveit::response::of_trajectory(
                stored.trajectory.as_deref(),
                &frame,
                &read.group_name,
                stored.plan_time_s,
                moveit::codes::SUCCESS,
            );
            let head = format!("{{\"motion_plan_response\":{response},\"plan\":");
            let tail = format!(",\"warnings\":{}}}", serde_json::Value::from(read.warnings));
            let mut text = Vec::with_capacity(head.len() + stored.json.len() + tail.len());
            text.extend_from_slice(head.as_bytes());
            text.extend_from_slice(&stored.json);
            text.extend_from_slice(tail.as_bytes());
            text
        })
        .await
        .map_err(|_| ApiError::internal())?;
        Ok(json_response(&state, Bytes::from(text)))
    }
    .await;
    result.unwrap_or_else(|e: ApiError| e.with_request_id(&id.0).into_response())
}
