//! `POST /v1/sessions/{id}/step`: one control period, read, run on the async worker that
//! read it (or the blocking pool for large steps), answered.

use super::*;

/// A step request in the session's SI terms, validated where the session does not (the
/// joints' length, the robot's limits on ids).
pub(super) fn to_input(r: &StepRequest, dof: usize) -> Result<StepInput, ApiError> {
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
        .enumerate()
        .map(|(i, o)| {
            let center = Point3::from(o.center_mm) * 1e-3;
            let fields = crate::scenario::ShapeFields {
                shape: o.shape.as_deref(),
                radius: o.radius_mm,
                size: o.size_mm,
                length: o.length_mm,
                quaternion_xyzw: o.quaternion_xyzw,
                mesh: crate::scenario::inline_mesh(
                    o.vertices_mm.as_deref(),
                    o.triangles.as_deref(),
                ),
            };
            // The shape in metres about the centre (its own checks; the session checks the
            // centre, the growth and the rest).
            let shape = crate::request::shaped_mm(
                &fields,
                crate::geometry::Motion::Static { center },
                &format!("/obstacles/{i}"),
            )?;
            Ok(Observation {
                id: o.id.clone(),
                t_s: o.t_s.unwrap_or(r.t_s),
                // A capsule's core starts at one end: its centre is the segment's start.
                center: shape.center_at(0.0),
                radius_m: shape.radius_m,
                core: shape.core,
                velocity_m_s: o.velocity_mm_s.map(|v| Vector3::from(v) * 1e-3),
            })
        })
        .collect::<Result<_, ApiError>>()?;
    Ok(StepInput {
        t_s: r.t_s,
        joints_rad,
        observed,
        goal: r.goal_mm.map(|g| Point3::from(g) * 1e-3),
    })
}

pub(super) fn step_error(e: &StepError) -> ApiError {
    ApiError::invalid(&e.path().pointer(), e.to_string())
}

pub(super) fn to_response(o: &StepOutput, compute_us: f64) -> StepResponse {
    StepResponse {
        t_s: o.t_s,
        joints_rad: o.positions_rad.to_vec(),
        velocities_rad_s: o.velocities_rad_s.to_vec(),
        accelerations_rad_s2: o.accelerations_rad_s2.to_vec(),
        tcp_mm: mm(&o.tcp_m),
        status: o.status,
        reason: o.reason.as_deref().map(str::to_owned),
        reason_code: o.reason.code(),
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
/// pool. Counted in spheres' worth of queries ([`crate::geometry::Core::query_cost`]): a mesh
/// of two box pieces is 2.
pub(super) const INLINE_MAX_OBSERVED: usize = 16;

/// A step of a slot counted in [`Slot::pending`] until dropped.
pub(super) struct Pending(Arc<Slot>);

impl Pending {
    fn enter(slot: &Arc<Slot>) -> Result<Pending, ApiError> {
        if slot.pending.fetch_add(1, Ordering::AcqRel) >= MAX_PENDING_STEPS {
            slot.pending.fetch_sub(1, Ordering::AcqRel);
            let mut e = ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                crate::serve::error::ServiceCode::Overloaded,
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
pub(super) fn step_held(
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
    // Plans the planner thread took and has not handed back: waited for (this step runs off
    // the async workers, `run_step`), up to the re-plan budget; not back by then, the step
    // makes them itself (`Session::step`: the same plans from the same state). Either way
    // this step adopts them, as a step of the library's sessions does.
    let wait_until = started + Duration::from_millis(slot.plan_wait_ms);
    while session.plans_taken() {
        let left = wait_until.saturating_duration_since(Instant::now());
        match made.recv_timeout(left) {
            Ok(plans) => session.adopt_plans(plans),
            Err(_) => break,
        }
    }
    let out = session.step(input);
    store.hand_plans(session, &slot.made_to);
    slot.track_cost
        .store(session.tracked_cost(), Ordering::Relaxed);
    slot.planning.store(
        session.wants_planning() || session.plans_taken(),
        Ordering::Relaxed,
    );
    let compute_us = started.elapsed().as_secs_f64() * 1e6;
    out.map(|o| {
        let body = to_response(&o, compute_us);
        (serde_json::to_vec(&body).unwrap_or_default(), compute_us)
    })
}

/// One step of `slot`; the serialised response.
pub(super) async fn run_step(
    state: &Arc<AppState>,
    slot: Arc<Slot>,
    request: StepRequest,
) -> Result<Vec<u8>, ApiError> {
    // A mesh is made convex pieces as it is read (hull, decomposition: milliseconds the first
    // time a session sees it): off the async workers.
    let meshes = request
        .obstacles
        .iter()
        .any(|o| o.vertices_mm.is_some() || o.triangles.is_some());
    let input = if meshes {
        let dof = slot.dof;
        crate::serve::runtime::spawn_heavy(move || to_input(&request, dof))
            .await
            .map_err(|e| {
                tracing::error!(error = %e, "reading a step failed");
                ApiError::internal()
            })??
    } else {
        to_input(&request, slot.dof)?
    };
    let _pending = Pending::enter(&slot)?;
    // What the step's queries cost, in spheres' worth (a mesh by its pieces' vertices).
    let observed: usize = input.observed.iter().map(|o| o.core.query_cost()).sum();
    let small = observed <= INLINE_MAX_OBSERVED
        && slot.track_cost.load(Ordering::Relaxed) <= INLINE_MAX_OBSERVED
        && !slot.planning.load(Ordering::Relaxed);
    // With the planner thread, a step that adopts no plan is bounded (IK, the window, the
    // whole-arm check over the horizon; p99 under a millisecond) and runs on the async worker
    // itself — measured with `examples/loadgen.rs` (100 sessions at 50 Hz
    // on two cores), handing it to the blocking pool cost two thread switches per step, 10–20 %
    // more server CPU and a worse p99. Without the thread a step may make a plan (up to the
    // step deadline) and runs off the async workers: on them, such steps made the p99 latency
    // 3–4 times worse. A step with many obstacles (its checks grow with them) runs there too,
    // so that a client cannot hold an async worker with them, and so does a step after one
    // that asked for a plan: it adopts that plan, waiting for the planner thread or making it
    // itself (`step_held`), so that the commands do not depend on when the thread got to it.
    let done = if state.sessions.planner_running && small {
        let mut held = slot.held.lock().await;
        Ok(step_held(&state.sessions, &slot, &mut held, &input))
    } else {
        let mut held = Arc::clone(&slot.held).lock_owned().await;
        let store = Arc::clone(state);
        crate::serve::runtime::spawn_heavy(move || {
            step_held(&store.sessions, &slot, &mut held, &input)
        })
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
        (status = 404, description = "No such session (or it timed out)", body = crate::serve::error::Problem, content_type = "application/problem+json"),
        (status = 422, description = "INVALID_REQUEST with `pointer`: a step in the past (/t_s), joints far from the last command (/joints_rad/j), the wrong number of joints, a bad obstacle", body = crate::serve::error::Problem, content_type = "application/problem+json"),
    )
)]
pub(in crate::serve) async fn step_session(
    State(state): State<Arc<AppState>>,
    Extension(id): Extension<RequestId>,
    ProblemPath(session_id): ProblemPath<String>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Response {
    let result = async {
        let slot = state.sessions.get(&session_id)?;
        let bytes = crate::serve::checked_body(&headers, body, false)?
            .ok_or_else(|| ApiError::invalid("", "a body is required"))?;
        let request =
            crate::serve::read_off_worker(&state, crate::serve::reads_inline(&bytes), move || {
                step_json(&bytes)
            })
            .await?;
        let json = run_step(&state, slot, request).await?;
        Ok::<_, ApiError>(([(header::CONTENT_TYPE, "application/json")], json).into_response())
    }
    .await;
    result.unwrap_or_else(|e| e.with_request_id(&id.0).into_response())
}
