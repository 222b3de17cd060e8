//! `GET /v1/sessions/{id}` (the state, paged), its trajectory CSV, and `DELETE`.

use super::*;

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
pub(super) fn state_page(query: Option<&str>) -> Result<(u64, usize), ApiError> {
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
        (status = 404, description = "No such session", body = crate::serve::error::Problem, content_type = "application/problem+json"),
        (status = 422, description = "A bad page (`from`, `limit`)", body = crate::serve::error::Problem, content_type = "application/problem+json"),
    )
)]
pub(in crate::serve) async fn get_session(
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
        let json = crate::serve::runtime::spawn_heavy(move || {
            let page = Page { from, limit };
            let body = describe(&session_id, &slot.robot_id, &held.session, page);
            drop(held);
            let mut out = crate::preempt::Writer::default();
            serde_json::to_writer(&mut out, &body).map(|()| out.out)
        })
        .await;
        match json {
            Ok(Ok(json)) => Ok(crate::serve::json_response(&state, Bytes::from(json))),
            _ => Err(ApiError::internal()),
        }
    }
    .await;
    result.unwrap_or_else(|e: ApiError| e.with_request_id(&id.0).into_response())
}

/// Which executed commands a state document lists.
#[derive(Debug, Clone, Copy)]
pub(super) struct Page {
    from: u64,
    limit: usize,
}

pub(super) fn describe(session_id: &str, robot_id: &str, s: &Session, page: Page) -> SessionState {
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
        reason_code: s.reason_code(),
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
        (status = 404, description = "No such session", body = crate::serve::error::Problem, content_type = "application/problem+json"),
    )
)]
pub(in crate::serve) async fn get_session_csv(
    State(state): State<Arc<AppState>>,
    Extension(id): Extension<RequestId>,
    ProblemPath(session_id): ProblemPath<String>,
) -> Response {
    let result = async {
        let slot = state.sessions.get(&session_id)?;
        let held = Arc::clone(&slot.held).lock_owned().await;
        // Written off the async workers, under the session (its own steps wait meanwhile).
        let csv = crate::serve::runtime::spawn_heavy(move || {
            let mut out = crate::preempt::Writer::default();
            crate::export::csv::write(&held.session.executed().trajectory, &mut out)
                .map(|()| out.out)
        })
        .await;
        match csv {
            Ok(Ok(out)) => Ok(crate::serve::csv_response(&state, Bytes::from(out))),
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
        (status = 404, description = "No such session", body = crate::serve::error::Problem, content_type = "application/problem+json"),
    )
)]
pub(in crate::serve) async fn delete_session(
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
