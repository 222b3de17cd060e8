//! The plans resource: admission (the concurrency limit and the queue), planning on the
//! blocking pool within the request's deadline, serialisation, the plan store.

use super::*;
use crate::serve::error::{ProblemCode, RequestStage, ServiceCode};

/// Raises the cancel flag when dropped before [`Armed::disarm`]: a client that goes away
/// cancels its plan.
pub(super) struct Armed(pub(super) Arc<AtomicBool>, pub(super) bool);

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
pub(super) struct Job {
    /// When the request arrived (its budget starts there).
    pub(super) arrival: std::time::Instant,
    /// The run's name in reports (`request`, or the bundled scenario's).
    pub(super) name: String,
    pub(super) request: crate::scenario::Request,
    pub(super) planner: PlannerKind,
    pub(super) seed: u64,
    pub(super) budget_ms: u64,
    pub(super) sample_period_s: Option<f64>,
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
        Err(_) => Err(ApiError::timed_out(arrival, RequestStage::Queue)),
    }
}

pub(super) async fn plan_and_store(
    state: &Arc<AppState>,
    request_id: &str,
    robot_id: Option<String>,
    job: Job,
) -> Result<(Arc<StoredPlan>, String), ApiError> {
    let Job {
        arrival,
        name,
        request,
        planner,
        seed,
        budget_ms,
        sample_period_s,
    } = job;
    let permit = match admit(state, arrival, budget_ms).await {
        Ok(permit) => permit,
        Err(e) => {
            if e.problem.code == ProblemCode::Plan(Code::TimedOut) {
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
    let hooks = state.hooks.clone();
    let max_response_bytes = state.config.max_response_bytes;
    let plan_id = state.store.next_id();
    let ids = (plan_id.clone(), request_id.to_owned());
    let task_state = Arc::clone(state);
    // Planning, resampling and serialisation all run here, off the async workers, and all
    // count against the deadline (serialisation through [`deadline::DeadlineWriter`]).
    let task = runtime::spawn_heavy(move || {
        let _permit = permit;
        assert!(!hooks.panic, "injected planning failure");
        if let Some(gate) = &hooks.gate {
            gate.pass();
        }
        let mut ctx = PlanContext::since(seed, arrival, Some(budget));
        ctx.cancel = Some(cancel);
        let mut run = runner::run_request(&name, &request, planner, ctx);
        if let Some(period) = sample_period_s {
            // Refused before the points exist when they could not be sent.
            if let Ok(done) = run.outcome()
                && let Some(arm) = &done.arm
            {
                let times = arm.motion.times();
                let span =
                    times.last().copied().unwrap_or(0.0) - times.first().copied().unwrap_or(0.0);
                let points = (span / period).floor() + 2.0;
                let predicted = points * RESPONSE_BYTES_PER_POINT as f64;
                if predicted > max_response_bytes as f64 {
                    return Err(too_large(predicted as usize, max_response_bytes));
                }
            }
            runner::resample(&mut run, &request, period);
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
            &request,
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
pub(super) fn serialise(
    run: &Run,
    request: &crate::scenario::Request,
    robot_id: Option<&str>,
    (plan_id, request_id): (String, String),
    (arrival, deadline): (std::time::Instant, std::time::Instant),
    max_response_bytes: usize,
) -> Result<StoredPlan, ApiError> {
    let stop = |e: &std::io::Error, done: usize| match deadline::WriteStop::from(e) {
        deadline::WriteStop::Late => ApiError::timed_out(arrival, RequestStage::Serialisation),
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
        &request.problem.scene,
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
        return Err(ApiError::timed_out(arrival, RequestStage::Serialisation));
    }
    Ok(StoredPlan {
        json: Bytes::from(json),
        trajectory,
        plan_time_s: run.plan_time.as_secs_f64(),
    })
}

/// A safe upper estimate of what one trajectory point costs in a response (JSON point and CSV
/// row, 23 numbers each, up to ~20 characters per number).
pub(super) const RESPONSE_BYTES_PER_POINT: usize = 1000;

/// `RESPONSE_TOO_LARGE` (422): a plan of `bytes` over the limit.
pub(super) fn too_large(bytes: usize, limit: usize) -> ApiError {
    let mib = |b: usize| b as f64 / (1 << 20) as f64;
    ApiError::new(
        StatusCode::UNPROCESSABLE_ENTITY,
        ServiceCode::ResponseTooLarge,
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
pub(super) async fn plan_response(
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
pub(super) fn json_response(state: &AppState, json: Bytes) -> Response {
    (
        [(header::CONTENT_TYPE, "application/json")],
        state.bulk.body(json),
    )
        .into_response()
}

/// A CSV body, paced on the bulk lane when large.
pub(super) fn csv_response(state: &AppState, text: Bytes) -> Response {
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
pub(super) async fn create_plan(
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
        let (job, robot_id) = read_off_worker(&state, reads_inline(&bytes), move || {
            let request = read_plan_request(&bytes)?;
            let (robot_id, robot) = reading.robot(request.problem.robot.as_deref())?;
            let (validated, attempt) = request.validate(robot, &reading.limits())?;
            let job = Job {
                arrival,
                planner: validated.planner,
                name: "request".to_owned(),
                request: validated,
                seed: attempt.seed,
                budget_ms: attempt.time_budget_ms,
                sample_period_s: request.plan.sample_period_s,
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
pub(super) async fn stored_plan(
    state: &AppState,
    id: &RequestId,
    plan_id: &str,
    csv: bool,
) -> Response {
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
pub(super) async fn get_plan(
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
pub(super) async fn get_plan_csv(
    State(state): State<Arc<AppState>>,
    Extension(id): Extension<RequestId>,
    ProblemPath(plan_id): ProblemPath<String>,
) -> Response {
    stored_plan(&state, &id, &plan_id, true).await
}
