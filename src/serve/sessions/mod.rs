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

use super::error::ApiError;
use super::{AppState, ProblemPath, RequestId};
use crate::online::planning::{PlanJob, PlansMade};
use crate::online::track::Observation;
use crate::online::{
    CreateError, OnlinePlanner, ReasonCode, Session, SessionOptions, Status, StepError, StepInput,
    StepOutput,
};
use crate::plan::Code;
use crate::robot::Joints;

mod create;
mod state;
mod steps;
mod store;
mod ws;

pub(in crate::serve) use self::create::*;
pub(in crate::serve) use self::state::*;
pub use self::state::{DEFAULT_STATE_POINTS, MAX_STATE_POINTS, StatePage};
pub(in crate::serve) use self::steps::*;
pub use self::store::*;
pub(in crate::serve) use self::ws::*;

pub use crate::request::{SessionRequest, SessionSpec};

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
    /// `sphere` (default), `box`, `cylinder`, `capsule` or `mesh`, as in a plan's obstacles.
    #[serde(default)]
    pub shape: Option<String>,
    /// A sphere's, cylinder's or capsule's radius.
    #[serde(default)]
    pub radius_mm: Option<f64>,
    /// A box's full sizes.
    #[serde(default)]
    pub size_mm: Option<[f64; 3]>,
    /// A cylinder's or capsule's length along its own z.
    #[serde(default)]
    pub length_mm: Option<f64>,
    /// The shape's orientation (identity when absent).
    #[serde(default)]
    pub quaternion_xyzw: Option<[f64; 4]>,
    /// A mesh's vertices (mm, its own frame), as in a plan's obstacles.
    #[serde(default)]
    pub vertices_mm: Option<Vec<[f64; 3]>>,
    /// A mesh's triangles (indices into `vertices_mm`).
    #[serde(default)]
    pub triangles: Option<Vec<[u32; 3]>>,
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
    /// Why the session holds or stopped, or what changed, in words.
    pub reason: Option<String>,
    /// The same reason's class (`OBSTACLE_NEAR`, `POSITION_LIMIT`, `REPLANNED`, ...).
    pub reason_code: Option<ReasonCode>,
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
    pub reason_code: Option<ReasonCode>,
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
