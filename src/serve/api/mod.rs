//! The HTTP API's bodies (JSON; units in the field names). A plan request is the library's
//! [`crate::request::PlanRequest`] (re-exported here), validated once into the SI
//! [`crate::request::Request`] (with its [`crate::request::Attempt`]); the responses are converted once from a run. The OpenAPI
//! description is generated from these same types.

use nalgebra::Point3;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::robot::{Joints, Robot};
use crate::scenario::runner::Run;

mod response;
mod robots;

pub use self::response::*;
pub use self::robots::*;
pub use crate::request::{
    Limits, MAX_COORDINATE_MM, MAX_OBSTACLE_SPEED_MM_S, MAX_SAFETY_MARGIN_MM, MotionSpec,
    ObstacleSpec, OrientationSpec, ParamOverrides, PlanRequest, PlanSpec, ProblemSpec,
    SessionRequest, SessionSpec, StartSpec, WorkspaceSpec,
};

/// `POST /v1/scenarios/{name}/plan` (the body is optional).
#[derive(Debug, Clone, Default, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ScenarioPlanRequest {
    #[serde(default)]
    pub planner: Option<String>,
    #[serde(default)]
    pub seed: Option<u64>,
    #[serde(default)]
    pub time_budget_ms: Option<u64>,
}

/// `GET /v1/scenarios`.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct ScenarioSummary {
    pub name: String,
    pub description: String,
    pub units: String,
    pub planner: String,
    pub arm: bool,
}

/// `GET /healthz`.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Health {
    pub status: String,
    pub version: String,
    pub robots: usize,
    pub plans_stored: usize,
    pub max_obstacles: usize,
    pub default_time_budget_ms: u64,
    pub max_time_budget_ms: u64,
    pub max_body_bytes: usize,
    /// Largest plan response (JSON + CSV text).
    pub max_response_bytes: usize,
    /// Bytes of plan text the store keeps at most, and holds now.
    pub store_bytes_max: usize,
    pub store_bytes: usize,
    /// Connections open at most; a request head and body must arrive within these.
    pub max_connections: usize,
    pub header_timeout_s: f64,
    pub body_timeout_s: f64,
}
