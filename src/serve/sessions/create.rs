//! `POST /v1/sessions`: a session created from a plan request's fields, admitted like a
//! plan.

use super::*;

pub(super) fn mm(p: &Point3<f64>) -> [f64; 3] {
    [p.x * 1e3, p.y * 1e3, p.z * 1e3]
}

pub(super) fn mm_v(v: &Vector3<f64>) -> [f64; 3] {
    [v.x * 1e3, v.y * 1e3, v.z * 1e3]
}

pub(super) fn finite_mm(x: f64) -> Option<f64> {
    x.is_finite().then_some(x * 1e3)
}

/// The shape of a session request body (`shape::plan_request`'s rules).
pub(super) fn session_shape(body: &Value) -> Result<(), ApiError> {
    crate::serve::shape::plan_request(body)
}

/// The shape of a step body: an object, fixed-length arrays, each obstacle an object.
pub(super) fn step_shape(body: &Value) -> Result<(), ApiError> {
    crate::serve::shape::step_request(body)
}

/// A session's re-plan budget (ms): the request's, else the server's; where steps make the
/// plans themselves (no planner thread), at most the step deadline.
pub(super) fn replan_budget_ms(state: &AppState, asked: Option<u64>) -> Result<u64, ApiError> {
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
        (status = 422, description = "INVALID_REQUEST (with `pointer`), START_IN_COLLISION, GOAL_IN_COLLISION, GOAL_UNREACHABLE, NO_IK_SOLUTION, PLANNING_FAILED", body = crate::serve::error::Problem, content_type = "application/problem+json"),
        (status = 503, description = "OVERLOADED: the session limit (with Retry-After)", body = crate::serve::error::Problem, content_type = "application/problem+json"),
    )
)]
pub(in crate::serve) async fn create_session(
    State(state): State<Arc<AppState>>,
    Extension(id): Extension<RequestId>,
    Extension(crate::serve::Arrival(arrival)): Extension<crate::serve::Arrival>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Response {
    let result = async {
        let bytes = crate::serve::checked_body(&headers, body, false)?
            .ok_or_else(|| ApiError::invalid("", "a body is required"))?;
        let reading = Arc::clone(&state);
        let (robot_id, robot, request, planner, options) =
            crate::serve::read_off_worker(&state, crate::serve::reads_inline(&bytes), move || {
                let r: SessionRequest = crate::serve::from_json_with(
                    &bytes,
                    session_shape,
                    SessionRequest::from_value,
                )?;
            let (robot_id, robot) = reading.robot(r.problem.robot.as_deref())?;
            let (robot_id, robot) = (robot_id.to_owned(), Arc::clone(robot));
            let request = r.problem.validate(&robot, &reading.limits())?;
            if request.arm.goal_joints_rad.is_some() {
                return Err(ApiError::invalid(
                    "/goal/joints_rad",
                    "a session steers the tool tip: its goal is `goal_mm` or a `goal.pose`",
                ));
            }
            let kind = request.planner;
            let planner = OnlinePlanner::from_kind(kind).ok_or_else(|| {
                ApiError::invalid(
                    "/planner",
                    format!("a session runs sds-fcdwa, fcdwa or dwa, not {}", kind.name()),
                )
            })?;
            let defaults = SessionOptions::default();
            let options = SessionOptions {
                planner,
                period_s: r.session.period_s.unwrap_or(defaults.period_s),
                forget_after_s: r.session.forget_after_s.unwrap_or(defaults.forget_after_s),
                max_joint_deviation_rad: r
                    .session
                    .max_joint_deviation_rad
                    .unwrap_or(defaults.max_joint_deviation_rad),
                stall_s: r.session.stall_s.unwrap_or(defaults.stall_s),
                give_up_s: r.session.give_up_s.unwrap_or(defaults.give_up_s),
                replan_budget_ms: replan_budget_ms(&reading, r.session.replan_budget_ms)?,
                track_speed_bound_m_s: r
                    .session
                    .track_speed_bound_mm_s
                    .map_or(defaults.track_speed_bound_m_s, |v| v / 1e3),
            };
            options
                .validate()
                .map_err(ApiError::from)?;
                Ok((robot_id, robot, request, planner, options))
            })
            .await?;
        let known = request.problem.scene.obstacles.len();
        let reserved_bytes = session_bytes(known, crate::online::MAX_EXECUTED_POINTS);
        // Admitted like a plan (its global path is one): a place among the planning slots
        // and their queue, or 503 at once; a slot within the default budget, or TIMED_OUT.
        let permit = crate::serve::admit(&state, arrival, state.config.default_time_budget_ms).await?;
        let task = crate::serve::runtime::spawn_heavy(move || {
            let _permit = permit;
            Session::new(Arc::clone(&robot), &request.problem, &request.arm, options)
        });
        let session = match task.await {
            Ok(Ok(s)) => s,
            Ok(Err(CreateError::Invalid(e))) => {
                return Err(ApiError::from(e));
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
            track_cost: std::sync::atomic::AtomicUsize::new(0),
            planning: std::sync::atomic::AtomicBool::new(false),
            plan_wait_ms: options.replan_budget_ms,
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
