//! The one request boundary: a plan request as clients write it (JSON over HTTP, the body
//! of a session's creation, the random arm suite's draws), in millimetres with units in the
//! field names, and its one validation into the SI [`ArmRequest`] every planner takes. Every
//! field is checked in the request's own terms and an error carries the field's typed path
//! ([`FieldPath`]), which HTTP reports as the JSON pointer (`/obstacles/0/radius_mm`); the
//! parameter tables (`params`) are the scenario files' tables, named `/params/<table>/<key>`.

use std::sync::Arc;

use nalgebra::Point3;
use serde::Deserialize;
use serde_json::{Map, Value, json};
use utoipa::ToSchema;

use crate::plan::PlannerKind;
use crate::robot::arm::ArmOptions;
use crate::robot::{Joints, Robot};
use crate::scenario::Scenario;
use crate::validate::{FieldError, FieldPath};

mod validate;

pub use self::validate::*;

/// A validated arm request in SI units: the scenario it poses (the robot, the problem, how the
/// arm is checked), the planner, the seed and the time budget.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmRequest {
    pub scenario: Scenario,
    pub planner: PlannerKind,
    pub seed: u64,
    pub time_budget_ms: u64,
}

/// `POST /v1/plans`.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PlanRequest {
    /// Robot id (`GET /v1/robots`); default the bundled arm.
    #[serde(default)]
    pub robot: Option<String>,
    pub start: StartSpec,
    /// TCP goal in the robot's base frame.
    pub goal_mm: [f64; 3],
    /// `"keep"` (default: the start's tool orientation — the home orientation, pointing down,
    /// for a `tcp_mm` start) or `{"quaternion_xyzw": [x, y, z, w]}` in the base frame.
    #[serde(default)]
    pub orientation: Option<OrientationSpec>,
    #[serde(default)]
    pub obstacles: Vec<ObstacleSpec>,
    /// Any planner name of the CLI; default `sds-fcdwa`.
    #[serde(default)]
    pub planner: Option<String>,
    /// Seed of the sampling planners; default 0.
    #[serde(default)]
    pub seed: Option<u64>,
    /// Wall-clock budget; default and maximum are the server's (`GET /healthz` shows them).
    #[serde(default)]
    pub time_budget_ms: Option<u64>,
    /// Whole-arm clearance every trajectory point keeps; default the robot's.
    #[serde(default)]
    pub safety_margin_mm: Option<f64>,
    /// Whether the joint-space fallback (`rrt-connect`) may make the plan when the requested
    /// planner's cannot be used; it holds the tool orientation at the start and the goal only
    /// (the response's `fallback` says when it did). Default `true`; `false` when the
    /// orientation must hold all the way.
    #[serde(default)]
    pub fallback: Option<bool>,
    /// Fractions (0 < f ≤ 1, MoveIt's convention) of the joint velocity and acceleration
    /// limits the trajectory may use; the local planner's TCP speed and acceleration follow
    /// them. Default 1.
    #[serde(default)]
    pub velocity_scaling: Option<f64>,
    #[serde(default)]
    pub acceleration_scaling: Option<f64>,
    /// The box the TCP stays in; default the robot's reach box.
    #[serde(default)]
    pub workspace: Option<WorkspaceSpec>,
    /// Overrides of planner parameters, with the scenario files' names and the millimetre
    /// units: `agent` (Table 3 at arm scale by default), `sds`, `dwa`, `apf`, `rrt`.
    #[serde(default)]
    pub params: Option<ParamOverrides>,
    /// Resample the joint trajectory uniformly at this period (s; e.g. 0.008 for a 125 Hz
    /// controller), from the same interpolation, plus the final point: 0.0001 … 10, and at
    /// most 1,000,000 points.
    #[serde(default)]
    pub sample_period_s: Option<f64>,
}

/// Where the arm starts: exactly one of the two.
#[derive(Debug, Clone, Default, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct StartSpec {
    #[serde(default)]
    pub tcp_mm: Option<[f64; 3]>,
    #[serde(default)]
    #[schema(value_type = Option<Vec<f64>>)]
    pub joints_rad: Option<Joints>,
}

/// `"keep"` or a quaternion.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(untagged)]
pub enum OrientationSpec {
    Keyword(String),
    Quaternion { quaternion_xyzw: [f64; 4] },
}

#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ObstacleSpec {
    pub center_mm: [f64; 3],
    pub radius_mm: f64,
    #[serde(default)]
    pub motion: Option<MotionSpec>,
}

/// Obstacle motion, as in scenario files.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum MotionSpec {
    /// Back and forth: from `center_mm` to `to_mm`, or about `center_mm` along `axis` by
    /// `amplitude_mm`.
    Shuttle {
        speed_mm_s: f64,
        #[serde(default)]
        to_mm: Option<[f64; 3]>,
        #[serde(default)]
        axis: Option<[f64; 3]>,
        #[serde(default)]
        amplitude_mm: Option<f64>,
    },
    /// Constant velocity from `center_mm`.
    Velocity { velocity_mm_s: [f64; 3] },
    /// From `center_mm` at t = 0 straight to each of `points_mm` in turn, arriving at its
    /// time in `times_s`, then held there.
    Waypoints {
        times_s: Vec<f64>,
        points_mm: Vec<[f64; 3]>,
    },
}

#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct WorkspaceSpec {
    pub min_mm: [f64; 3],
    pub max_mm: [f64; 3],
}

/// Parameter tables as in scenario files (mm, degrees as the names say).
#[derive(Debug, Clone, Default, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ParamOverrides {
    #[serde(default)]
    #[schema(value_type = Option<Object>)]
    pub agent: Option<Map<String, Value>>,
    #[serde(default)]
    #[schema(value_type = Option<Object>)]
    pub sds: Option<Map<String, Value>>,
    #[serde(default)]
    #[schema(value_type = Option<Object>)]
    pub dwa: Option<Map<String, Value>>,
    #[serde(default)]
    #[schema(value_type = Option<Object>)]
    pub apf: Option<Map<String, Value>>,
    #[serde(default)]
    #[schema(value_type = Option<Object>)]
    pub rrt: Option<Map<String, Value>>,
}
