//! The HTTP API's request and response bodies (JSON; units in the field names) and their one
//! conversion into a validated [`Scenario`]: every field is checked in the request's own terms
//! (millimetres, JSON pointers such as `/obstacles/0/radius_mm`) and converted once to SI; the
//! parameter tables (`params`) are the scenario files' tables, named `/params/<table>/<key>`.
//! The OpenAPI description is generated from these same types.

use std::sync::Arc;

use nalgebra::Point3;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value, json};
use utoipa::ToSchema;

use super::error::ApiError;
use crate::plan::PlannerKind;
use crate::robot::arm::ArmOptions;
use crate::robot::{Joints, Robot};
use crate::scenario::Scenario;
use crate::scenario::runner::Run;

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

/// A plan (200 of `POST /v1/plans`, `POST /v1/scenarios/{name}/plan`, `GET /v1/plans/{id}`).
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct PlanResponse {
    pub plan_id: String,
    pub request_id: String,
    pub scenario: String,
    pub planner: String,
    pub seed: u64,
    pub success: bool,
    pub metrics: PlanMetrics,
    pub tcp_path_mm: Vec<[f64; 3]>,
    /// When each `tcp_path_mm` point is reached (local planners among moving obstacles; among
    /// static ones the arm is timed by its joints and `joint_trajectory` says when).
    pub tcp_times_s: Option<Vec<f64>>,
    /// `sds-fcdwa`: the SDS global path; SDS and `sds-fcdwa`: its key nodes.
    pub global_path_mm: Vec<[f64; 3]>,
    pub key_nodes_mm: Vec<[f64; 3]>,
    /// SDS: the total energy before the first iteration and after each.
    pub energy: Vec<f64>,
    /// Local planners: one entry per control step.
    pub steps: Vec<StepReport>,
    /// Arm plans: whether the TCP plan was redone with the links taken into account.
    pub arm_replanned: Option<bool>,
    /// Set when the joint-space fallback made the plan because the requested planner's could
    /// not be used: then `planner` above is the requested one, this names the one that planned
    /// and why. The tool orientation holds at the start and the goal only.
    pub fallback: Option<FallbackBody>,
    pub joint_trajectory: Option<JointTrajectoryBody>,
    /// What the robot's loading could not check or had to assume (geometry not loaded under
    /// `--allow-missing-geometry`, default acceleration limits): repeated with every plan.
    pub warnings: Vec<String>,
    /// Arm plans: the robot's id (`GET /v1/robots/{id}` has its shapes and chain).
    pub robot: Option<String>,
    /// The obstacles over the plan: each one's centre at every time of `obstacle_times_s`
    /// (the joint trajectory's, else the TCP path's, else t = 0; at most 241 of them, uniform
    /// over the motion when it has more points).
    pub obstacle_times_s: Vec<f64>,
    pub obstacles: Vec<ObstacleTrack>,
    /// The box the TCP stayed in.
    pub workspace_mm: WorkspaceBody,
}

/// The joint-space fallback's plan: which planner made it and why the requested planner's
/// could not be used.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct FallbackBody {
    /// `rrt-connect`.
    pub planner: String,
    /// The requested planner's failure.
    pub cause: String,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct WorkspaceBody {
    pub min_mm: [f64; 3],
    pub max_mm: [f64; 3],
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct ObstacleTrack {
    pub radius_mm: f64,
    pub moving: bool,
    pub centers_mm: Vec<[f64; 3]>,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct PlanMetrics {
    pub iterations: usize,
    pub path_length_mm: f64,
    /// TCP to the nearest (tool-inflated) obstacle (`null` without obstacles).
    pub min_clearance_mm: Option<f64>,
    /// Whole arm (every link) to the nearest obstacle or the floor.
    pub min_arm_clearance_mm: Option<f64>,
    pub min_arm_clearance_link: Option<String>,
    /// Distance from the plan's last TCP point to `goal_mm` (the local planners finish with a
    /// final approach: ≈ 0).
    pub goal_error_mm: Option<f64>,
    /// Duration of the joint trajectory (arm plans) or of the simulated run.
    pub duration_s: Option<f64>,
    pub plan_time_ms: f64,
}

/// One control step of a local planner: time, speed, the four evaluation weights (α yaw
/// heading, β pitch heading, γ obstacle, μ speed) and the clearance the planner saw — to its
/// own obstacles, which after a re-plan with the links include the tool, flange and wrist
/// (`joint_trajectory.points[].clearance_mm` is the whole arm's).
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct StepReport {
    pub t_s: f64,
    pub v_mm_s: f64,
    pub alpha: f64,
    pub beta: f64,
    pub gamma: f64,
    pub mu: f64,
    pub clearance_mm: Option<f64>,
}

/// The joint trajectory. **Interpolation between points**: per joint, the clamped cubic spline
/// through the points — on each interval the cubic whose position, velocity and acceleration at
/// its start are the point's and whose acceleration changes linearly to the next point's
/// (C²: no velocity or acceleration steps). Times strictly increase; it starts and ends at
/// rest; velocities and accelerations stay within every joint's limits, and positions within
/// the position limits, everywhere on that motion (not only at the points), and the whole-arm
/// check certifies that same motion against the obstacles, the floor and self-collision.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct JointTrajectoryBody {
    pub joint_names: Vec<String>,
    pub points: Vec<TrajectoryPointBody>,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct TrajectoryPointBody {
    pub t_s: f64,
    #[schema(value_type = Vec<f64>)]
    pub positions_rad: Joints,
    #[schema(value_type = Vec<f64>)]
    pub velocities_rad_s: Joints,
    #[schema(value_type = Vec<f64>)]
    pub accelerations_rad_s2: Joints,
    pub tcp_mm: [f64; 3],
    /// Whole arm, every link, to the nearest obstacle or the floor (`null`: nothing in reach).
    pub clearance_mm: Option<f64>,
}

/// `GET /v1/robots`.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct RobotSummary {
    pub id: String,
    pub name: String,
    pub joints: usize,
}

/// `GET /v1/robots/{id}`.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct RobotBody {
    pub id: String,
    pub name: String,
    pub joints: Vec<JointBody>,
    pub tcp_link: String,
    pub tool_radius_mm: f64,
    pub safety_margin_mm: f64,
    pub self_margin_mm: f64,
    /// The reference configuration: IK seed of `tcp_mm` starts, default tool orientation.
    #[schema(value_type = Vec<f64>)]
    pub home_rad: Joints,
    pub links: Vec<LinkBody>,
    pub self_collision: SelfCollisionBody,
    /// What loading could not check or had to assume (also in every plan for this robot).
    pub warnings: Vec<String>,
    /// Chain joints the side file holds at a position (`[locked_joints]`): fixed for planning,
    /// not in `joints` nor in any joint vector.
    pub locked_joints: Vec<LockedJoint>,
    /// The kinematic chain: frame `k + 1` = frame `k` · origin · rotation about `axis` by joint
    /// `joint` (none for a fixed joint); frame 0 is the base.
    pub chain: Vec<ChainSegment>,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct LockedJoint {
    pub name: String,
    pub position_rad: f64,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct ChainSegment {
    pub origin_mm: [f64; 3],
    pub origin_quaternion_xyzw: [f64; 4],
    pub axis: Option<[f64; 3]>,
    pub joint: Option<usize>,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct JointBody {
    pub name: String,
    /// `null` for an unbounded (continuous) joint.
    pub lower_rad: Option<f64>,
    /// `null` for an unbounded (continuous) joint.
    pub upper_rad: Option<f64>,
    pub velocity_rad_s: f64,
    /// The acceleration limit used (rad/s²).
    pub acceleration_rad_s2: f64,
    /// Where it comes from: `side_file`, or `default` (the velocity limit per second).
    pub acceleration_source: String,
}

/// Which link pairs are checked for self-collision, and why the others are not.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct SelfCollisionBody {
    /// `srdf:PATH`, `sampled` or `sampled (cached)`.
    pub source: String,
    pub checked: Vec<[String; 2]>,
    pub allowed: Vec<AllowedPair>,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct AllowedPair {
    pub links: [String; 2],
    /// `same_body`, `adjacent`, `always`, `default`, `never` or `srdf`.
    pub reason: String,
}

/// A link and its collision shapes in the link's frame.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct LinkBody {
    pub name: String,
    /// For a fixed side link: the chain link it hangs from (its shapes are in that frame).
    pub attached_to: Option<String>,
    /// Index of the link's frame in the chain (0: the base).
    pub frame: usize,
    pub shapes: Vec<ShapeBody>,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum ShapeBody {
    Capsule {
        a_mm: [f64; 3],
        b_mm: [f64; 3],
        radius_mm: f64,
    },
    Sphere {
        center_mm: [f64; 3],
        radius_mm: f64,
    },
    /// A convex piece of a mesh or box (the mesh's hull, or a piece of its decomposition): the
    /// geometry the checks use, to draw as triangles.
    Convex {
        vertices_mm: Vec<[f64; 3]>,
        triangles: Vec<[u32; 3]>,
        /// The collision element's mesh URI (`box` for a box).
        source: String,
    },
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

/// The server's limits on requests.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    pub max_obstacles: usize,
    pub default_time_budget_ms: u64,
    pub max_time_budget_ms: u64,
}

impl Limits {
    /// The time budget of a request: its own (1 ..= the maximum) or the default.
    pub fn budget_ms(&self, requested: Option<u64>) -> Result<u64, ApiError> {
        let budget = requested.unwrap_or(self.default_time_budget_ms);
        if budget == 0 || budget > self.max_time_budget_ms {
            return Err(invalid(
                "/time_budget_ms",
                format!("must be 1 ..= {} ms, got {budget}", self.max_time_budget_ms),
            ));
        }
        Ok(budget)
    }
}

/// Fastest obstacle a request may describe (10 m/s: faster than anything an arm could avoid).
pub const MAX_OBSTACLE_SPEED_MM_S: f64 = 10_000.0;

fn invalid(pointer: &str, reason: impl Into<String>) -> ApiError {
    ApiError::invalid(pointer, reason)
}

/// Largest magnitude of a coordinate, length or other number a request gives in an array
/// (mm for positions: 10 km, far beyond any cell, small enough that no square or sum of
/// them overflows).
pub const MAX_COORDINATE_MM: f64 = 1e7;

/// Largest safety margin a request may ask for (mm).
pub const MAX_SAFETY_MARGIN_MM: f64 = 1_000.0;

/// Every number of `v` finite and of magnitude at most [`MAX_COORDINATE_MM`].
fn finite(pointer: &str, v: &[f64]) -> Result<(), ApiError> {
    match v
        .iter()
        .position(|x| !(x.is_finite() && x.abs() <= MAX_COORDINATE_MM))
    {
        Some(i) => Err(invalid(
            &format!("{pointer}/{i}"),
            format!(
                "must be a finite number within ±{MAX_COORDINATE_MM:e}, got {:e}",
                v[i]
            ),
        )),
        None => Ok(()),
    }
}

/// Every number of `v` finite (what is bounded is a norm of them, checked by the caller).
fn finite_only(pointer: &str, v: &[f64]) -> Result<(), ApiError> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(invalid(
            &format!("{pointer}/{i}"),
            "must be a finite number",
        )),
        None => Ok(()),
    }
}

/// A length of the request (mm): finite, above 0 and at most [`MAX_COORDINATE_MM`].
fn length_mm(pointer: &str, v: f64) -> Result<f64, ApiError> {
    if v.is_finite() && v > 0.0 && v <= MAX_COORDINATE_MM {
        Ok(v)
    } else {
        Err(invalid(
            pointer,
            format!(
                "must be a finite number above 0 and at most {MAX_COORDINATE_MM:e} mm, got {v:e}"
            ),
        ))
    }
}

impl ObstacleSpec {
    /// The obstacle in SI, validated in the request's terms (mm, pointers under `at`).
    fn to_obstacle(&self, at: &str) -> Result<crate::geometry::Obstacle, ApiError> {
        use crate::geometry::{Motion, Obstacle};
        use crate::validate;
        finite(&format!("{at}/center_mm"), &self.center_mm)?;
        let center = Point3::from(self.center_mm) * 1e-3;
        length_mm(&format!("{at}/radius_mm"), self.radius_mm)?;
        let speed = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 && v <= MAX_OBSTACLE_SPEED_MM_S {
                Ok(v * 1e-3)
            } else {
                Err(invalid(
                    &format!("{at}/motion/{field}"),
                    format!(
                        "{v} mm/s: give a speed above 0 and at most {MAX_OBSTACLE_SPEED_MM_S} mm/s"
                    ),
                ))
            }
        };
        let motion = match &self.motion {
            None => Motion::Static { center },
            Some(MotionSpec::Velocity { velocity_mm_s }) => {
                let pointer = format!("{at}/motion/velocity_mm_s");
                finite_only(&pointer, velocity_mm_s)?;
                let v = nalgebra::Vector3::from(*velocity_mm_s);
                if v.norm() > MAX_OBSTACLE_SPEED_MM_S {
                    return Err(invalid(
                        &pointer,
                        format!("{} mm/s: at most {MAX_OBSTACLE_SPEED_MM_S} mm/s", v.norm()),
                    ));
                }
                Motion::ConstantVelocity {
                    start: center,
                    velocity_m_s: v * 1e-3,
                }
            }
            Some(MotionSpec::Waypoints { times_s, points_mm }) => {
                for (i, p) in points_mm.iter().enumerate() {
                    finite(&format!("{at}/motion/points_mm/{i}"), p)?;
                }
                let points = points_mm.iter().map(|p| Point3::from(*p) * 1e-3).collect();
                let motion = crate::scenario::waypoints(center, times_s, points).map_err(|e| {
                    let field = e.field.replace('[', "/").replace(']', "");
                    let field = if field == "points" {
                        "points_mm".into()
                    } else {
                        field.replace("times", "times_s")
                    };
                    invalid(&format!("{at}/motion/{field}"), e.reason)
                })?;
                if motion.max_speed_m_s() * 1e3 > MAX_OBSTACLE_SPEED_MM_S {
                    return Err(invalid(
                        &format!("{at}/motion"),
                        format!(
                            "{} mm/s between waypoints: at most {MAX_OBSTACLE_SPEED_MM_S} mm/s",
                            motion.max_speed_m_s() * 1e3
                        ),
                    ));
                }
                motion
            }
            Some(MotionSpec::Shuttle {
                speed_mm_s,
                to_mm,
                axis,
                amplitude_mm,
            }) => {
                let speed_m_s = speed("speed_mm_s", *speed_mm_s)?;
                match (axis, amplitude_mm, to_mm) {
                    (Some(axis), Some(amplitude), None) => {
                        let axis = validate::direction("", *axis)
                            .map_err(|e| invalid(&format!("{at}/motion/axis"), e.reason))?;
                        length_mm(&format!("{at}/motion/amplitude_mm"), *amplitude)?;
                        Motion::shuttle_about(
                            center,
                            axis.into_inner(),
                            amplitude * 1e-3,
                            speed_m_s,
                        )
                    }
                    (None, None, Some(to)) => {
                        let pointer = format!("{at}/motion/to_mm");
                        finite(&pointer, to)?;
                        if *to == self.center_mm {
                            return Err(invalid(&pointer, "must differ from center_mm"));
                        }
                        Motion::Shuttle {
                            from: center,
                            to: Point3::from(*to) * 1e-3,
                            speed_m_s,
                            phase_m: 0.0,
                        }
                    }
                    _ => {
                        return Err(invalid(
                            &format!("{at}/motion"),
                            "a shuttle needs either `axis` and `amplitude_mm`, or `to_mm` (not both)",
                        ));
                    }
                }
            }
        };
        Ok(Obstacle::sphere(self.radius_mm * 1e-3, motion))
    }
}

impl PlanRequest {
    /// The validated scenario, the planner, the seed and the time budget of this request for
    /// `robot` (id `robot_id`).
    pub fn to_scenario(
        &self,
        robot_id: &str,
        robot: &Arc<Robot>,
        limits: &Limits,
    ) -> Result<(Scenario, PlannerKind, u64, u64), ApiError> {
        if self.obstacles.len() > limits.max_obstacles {
            return Err(invalid(
                "/obstacles",
                format!(
                    "{} obstacles; at most {} are accepted",
                    self.obstacles.len(),
                    limits.max_obstacles
                ),
            ));
        }
        let budget = limits.budget_ms(self.time_budget_ms)?;
        if let Some(p) = self.sample_period_s
            && !(p.is_finite() && (1e-4..=10.0).contains(&p))
        {
            return Err(invalid(
                "/sample_period_s",
                format!("{p} s is not a controller period: give 0.0001 … 10 s"),
            ));
        }
        let planner = match &self.planner {
            None => PlannerKind::DEFAULT,
            Some(name) => name
                .parse()
                .map_err(|e: crate::plan::UnknownPlanner| invalid("/planner", e.to_string()))?,
        };
        let (start_mm, start_joints) = match (&self.start.tcp_mm, &self.start.joints_rad) {
            (Some(p), None) => {
                finite("/start/tcp_mm", p)?;
                (*p, None)
            }
            (None, Some(q)) => {
                if q.len() != robot.dof() {
                    return Err(invalid(
                        "/start/joints_rad",
                        format!(
                            "must have {} numbers, one per joint of robot `{}`, got {}",
                            robot.dof(),
                            robot.name,
                            q.len()
                        ),
                    ));
                }
                finite("/start/joints_rad", q)?;
                for (j, joint) in robot.joints.iter().enumerate() {
                    if !joint.contains(q[j]) {
                        return Err(invalid(
                            &format!("/start/joints_rad/{j}"),
                            format!(
                                "{} = {} rad is outside its limits {} ..= {} rad",
                                joint.name, q[j], joint.lower_rad, joint.upper_rad
                            ),
                        ));
                    }
                }
                let p = robot.tcp_pose(q).translation.vector * 1e3;
                ([p.x, p.y, p.z], Some(*q))
            }
            _ => {
                return Err(invalid(
                    "/start",
                    "give exactly one of `tcp_mm` and `joints_rad`",
                ));
            }
        };
        finite("/goal_mm", &self.goal_mm)?;
        let orientation = match &self.orientation {
            None => None,
            Some(OrientationSpec::Keyword(k)) if k == "keep" => None,
            Some(OrientationSpec::Keyword(k)) => {
                return Err(invalid(
                    "/orientation",
                    format!(
                        "`{k}` is not an orientation: use \"keep\" or {{\"quaternion_xyzw\": [x, y, z, w]}}"
                    ),
                ));
            }
            Some(OrientationSpec::Quaternion { quaternion_xyzw: q }) => {
                // Any finite components: the rotation they denote, normalised without overflow.
                finite_only("/orientation/quaternion_xyzw", q)?;
                Some(
                    crate::validate::unit_quaternion("", *q)
                        .map_err(|e| invalid("/orientation/quaternion_xyzw", e.reason))?,
                )
            }
        };
        let scaling = |field: &str, v: Option<f64>| match v {
            None => Ok(1.0),
            Some(f) => {
                crate::validate::scaling("", f).map_err(|e| invalid(&format!("/{field}"), e.reason))
            }
        };
        let velocity_scaling = scaling("velocity_scaling", self.velocity_scaling)?;
        let acceleration_scaling = scaling("acceleration_scaling", self.acceleration_scaling)?;
        let margin_m = match self.safety_margin_mm {
            None => robot.safety_margin_m,
            Some(v) if v.is_finite() && (0.0..=MAX_SAFETY_MARGIN_MM).contains(&v) => v * 1e-3,
            Some(v) => {
                return Err(invalid(
                    "/safety_margin_mm",
                    format!("must be 0 … {MAX_SAFETY_MARGIN_MM} mm, got {v}"),
                ));
            }
        };
        let (min, max) = match &self.workspace {
            Some(w) => {
                finite("/workspace/min_mm", &w.min_mm)?;
                finite("/workspace/max_mm", &w.max_mm)?;
                for k in 0..3 {
                    if w.min_mm[k] >= w.max_mm[k] {
                        return Err(invalid(
                            &format!("/workspace/max_mm/{k}"),
                            format!(
                                "must be greater than min_mm[{k}] ({} mm <= {} mm)",
                                w.max_mm[k], w.min_mm[k]
                            ),
                        ));
                    }
                }
                (w.min_mm, w.max_mm)
            }
            None => reach_box_mm(robot),
        };
        let obstacles = self
            .obstacles
            .iter()
            .enumerate()
            .map(|(i, o)| o.to_obstacle(&format!("/obstacles/{i}")))
            .collect::<Result<Vec<_>, _>>()?;
        // The arm's agent (design §7: the TCP speed and acceleration the joint limits allow,
        // scaled; `motion::arm_agent`), the request's `params` over it, in mm.
        let base_agent = crate::motion::arm_agent(robot, velocity_scaling, acceleration_scaling);
        let mut agent = json!({});
        let params = self.params.clone().unwrap_or_default();
        if let Some(overrides) = &params.agent {
            if overrides.contains_key("radius") {
                return Err(invalid(
                    "/params/agent/radius",
                    "is the robot's tool radius and cannot be overridden",
                ));
            }
            for (k, v) in overrides {
                agent[k] = v.clone();
            }
        }
        let mut tables = json!({"units": "mm", "agent": agent});
        for (key, table) in [
            ("sds", &params.sds),
            ("dwa", &params.dwa),
            ("apf", &params.apf),
            ("rrt", &params.rrt),
        ] {
            if let Some(t) = table {
                tables[key] = Value::Object(t.clone());
            }
        }
        let params_pointer = |field: &str| format!("/params/{}", field.replace('.', "/"));
        let (agent, planner_params) = crate::scenario::Overrides::from_json(tables)
            .map_err(|e| invalid(&params_pointer(&e.field), e.reason))?
            .over(&base_agent, &crate::plan::PlannerParams::arm());
        let mm_to_m = |p: [f64; 3]| Point3::from(p) * 1e-3;
        let scene = crate::geometry::Scene {
            workspace: crate::geometry::Workspace::new(mm_to_m(min), mm_to_m(max)),
            obstacles,
        };
        let start_pointer = if start_joints.is_some() {
            "/start/joints_rad"
        } else {
            "/start/tcp_mm"
        };
        // Everything the request says was checked above in its own terms; what the problem's
        // own validation still finds is named here: the endpoints and the parameter tables.
        let problem = crate::plan::Problem::new(
            scene,
            mm_to_m(start_mm),
            mm_to_m(self.goal_mm),
            agent,
            planner_params,
        )
        .map_err(|e| {
            let pointer = match e.field.split(['.', '[']).next().unwrap_or("") {
                "start" => start_pointer.to_owned(),
                "goal" => "/goal_mm".to_owned(),
                "agent" | "sds" | "dwa" | "apf" | "rrt" => params_pointer(&e.field),
                _ => format!("/{}", e.field.replace(['.', '['], "/").replace(']', "")),
            };
            invalid(&pointer, e.reason)
        })?;
        let scenario = Scenario {
            name: "request".to_owned(),
            description: format!("a plan request for {robot_id}"),
            units: crate::scenario::Units::Millimetres,
            problem,
            planner,
            expectations: Vec::new(),
            source: format!("request for {robot_id}"),
            robot: Some(robot.clone()),
            hidden: Vec::new(),
            arm: ArmOptions {
                safety_margin_m: margin_m,
                orientation,
                start_joints_rad: start_joints,
                fallback: self.fallback.unwrap_or(true),
                velocity_scaling,
                acceleration_scaling,
            },
        };
        Ok((scenario, planner, self.seed.unwrap_or(0), budget))
    }
}

/// Most times at which moving obstacles' centres are reported (`obstacle_times_s`): one
/// response stays small whatever the number of trajectory points and obstacles (256 moving
/// spheres over a 1000-point trajectory were 15 MB), and a viewer interpolating linearly
/// between 241 samples of a motion is exact to well under a millimetre for the speeds the API
/// accepts over the usual seconds-long plans. The motions themselves are exact in the request.
pub const MAX_TRACK_SAMPLES: usize = 241;

/// The times of `obstacle_times_s`: the motion's own when there are few enough, else
/// [`MAX_TRACK_SAMPLES`] uniform ones over the same span (first and last included).
fn track_times(motion: &[f64]) -> Vec<f64> {
    if motion.len() <= MAX_TRACK_SAMPLES {
        return motion.to_vec();
    }
    let (t0, t1) = (motion[0], motion[motion.len() - 1]);
    let n = MAX_TRACK_SAMPLES - 1;
    (0..=n)
        .map(|k| t0 + (t1 - t0) * k as f64 / n as f64)
        .collect()
}

/// The default workspace: the robot's reach about its base, above the floor (mm).
fn reach_box_mm(robot: &Robot) -> ([f64; 3], [f64; 3]) {
    let reach_mm = robot.sweep_radius_m[0] * 1e3;
    ([-reach_mm, -reach_mm, 0.0], [reach_mm, reach_mm, reach_mm])
}

fn mm(p: &Point3<f64>, k: f64) -> [f64; 3] {
    [p.x * k, p.y * k, p.z * k]
}

impl PlanResponse {
    /// The response for a successful `run` (`None` for a failed one).
    pub fn from_run(
        run: &Run,
        scene: &crate::geometry::Scene,
        robot_id: Option<&str>,
        plan_id: String,
        request_id: String,
    ) -> Option<PlanResponse> {
        let done = run.outcome().ok()?;
        let motion_times: &[f64] = match (&done.arm, &done.plan.times_s) {
            (Some(a), _) => &a.trajectory.t_s,
            (None, Some(t)) => t,
            (None, None) => &[0.0],
        };
        let times = track_times(motion_times);
        let obstacles = scene
            .obstacles
            .iter()
            .map(|o| ObstacleTrack {
                radius_mm: o.radius_m * 1e3,
                moving: !o.is_static(),
                centers_mm: if o.is_static() {
                    vec![mm(&o.center_at(0.0), 1e3)]
                } else {
                    // To the micrometre: half the text of full precision, far below what a
                    // viewer shows.
                    let um = |v: f64| (v * 1e3).round() / 1e3;
                    times
                        .iter()
                        .map(|t| mm(&o.center_at(*t), 1e3).map(um))
                        .collect()
                },
            })
            .collect();
        // Everything in the API is in millimetres, whatever the scenario's units.
        let si_mm = 1e3;
        let plan = &done.plan;
        let arm = done.arm.as_ref();
        Some(PlanResponse {
            plan_id,
            request_id,
            scenario: run.scenario.clone(),
            planner: run.planner.name().to_owned(),
            seed: run.seed,
            success: true,
            metrics: PlanMetrics {
                iterations: plan.iterations,
                path_length_mm: done.metrics.path_length_m * si_mm,
                goal_error_mm: done.metrics.goal_error_m.map(|e| e * si_mm),
                min_clearance_mm: Some(done.metrics.min_clearance.distance_m * si_mm)
                    .filter(|c| c.is_finite()),
                // Nothing within the query reach (no obstacle, no floor-checked link) is not a
                // number: `null`.
                min_arm_clearance_mm: arm
                    .map(|a| a.min_clearance.distance_m)
                    .filter(|d| *d < crate::robot::collision::PREDICTION_M)
                    .map(|d| d * si_mm),
                min_arm_clearance_link: arm
                    .and_then(|a| run.robot_link_name(a.min_clearance.link))
                    .map(str::to_owned),
                duration_s: arm
                    .and_then(|a| a.trajectory.t_s.last().copied())
                    .or_else(|| plan.times_s.as_ref().and_then(|t| t.last().copied())),
                plan_time_ms: run.plan_time.as_secs_f64() * 1e3,
            },
            tcp_path_mm: plan.path.iter().map(|p| mm(p, si_mm)).collect(),
            tcp_times_s: plan.times_s.clone(),
            global_path_mm: plan.global_path.iter().map(|p| mm(p, si_mm)).collect(),
            key_nodes_mm: plan.key_nodes.iter().map(|p| mm(p, si_mm)).collect(),
            energy: plan.energy.clone(),
            steps: plan
                .trace
                .iter()
                .map(|s| StepReport {
                    t_s: s.t_s,
                    v_mm_s: s.state.v_m_s * si_mm,
                    alpha: s.weights.alpha,
                    beta: s.weights.beta,
                    gamma: s.weights.gamma,
                    mu: s.weights.mu,
                    clearance_mm: s.clearance_m.is_finite().then_some(s.clearance_m * si_mm),
                })
                .collect(),
            arm_replanned: arm.map(|a| a.replanned),
            fallback: arm.and_then(|a| a.fallback.as_ref()).map(|f| FallbackBody {
                planner: f.planner.to_owned(),
                cause: f.cause.clone(),
            }),
            joint_trajectory: arm.map(|a| {
                let t = &a.trajectory;
                JointTrajectoryBody {
                    joint_names: t.joint_names.clone(),
                    points: (0..t.t_s.len())
                        .map(|i| TrajectoryPointBody {
                            t_s: t.t_s[i],
                            positions_rad: t.positions_rad[i],
                            velocities_rad_s: t.velocities_rad_s[i],
                            accelerations_rad_s2: t.accelerations_rad_s2[i],
                            tcp_mm: mm(&t.tcp_m[i], si_mm),
                            clearance_mm: t
                                .clearance_m
                                .get(i)
                                .filter(|c| {
                                    c.is_finite() && **c < crate::robot::collision::PREDICTION_M
                                })
                                .map(|c| c * si_mm),
                        })
                        .collect(),
                }
            }),
            robot: arm.and(robot_id).map(str::to_owned),
            warnings: run
                .robot
                .as_ref()
                .map(|r| r.warnings.clone())
                .unwrap_or_default(),
            obstacle_times_s: times,
            obstacles,
            workspace_mm: WorkspaceBody {
                min_mm: mm(&scene.workspace.min, 1e3),
                max_mm: mm(&scene.workspace.max, 1e3),
            },
        })
    }
}

impl RobotBody {
    pub fn new(id: &str, robot: &Robot) -> RobotBody {
        let mm = |p: &Point3<f64>| [p.x * 1e3, p.y * 1e3, p.z * 1e3];
        RobotBody {
            id: id.to_owned(),
            name: robot.name.clone(),
            joints: robot
                .joints
                .iter()
                .enumerate()
                .map(|(i, j)| {
                    let (a, default) = robot.acceleration_limit(i);
                    JointBody {
                        name: j.name.clone(),
                        lower_rad: j.lower_rad.is_finite().then_some(j.lower_rad),
                        upper_rad: j.upper_rad.is_finite().then_some(j.upper_rad),
                        velocity_rad_s: j.velocity_rad_s,
                        acceleration_rad_s2: a,
                        acceleration_source: if default { "default" } else { "side_file" }.into(),
                    }
                })
                .collect(),
            tcp_link: robot.links[robot.tcp_link].name.clone(),
            tool_radius_mm: robot.tool_radius_m * 1e3,
            safety_margin_mm: robot.safety_margin_m * 1e3,
            self_margin_mm: robot.self_margin_m * 1e3,
            home_rad: robot.home_rad,
            self_collision: {
                let name = |l: usize| robot.links[l].name.clone();
                let m = &robot.self_collision;
                SelfCollisionBody {
                    source: match &m.source {
                        crate::robot::self_collision::Source::Srdf(p) => format!("srdf:{p}"),
                        crate::robot::self_collision::Source::Sampled { cached: true, .. } => {
                            "sampled (cached)".into()
                        }
                        _ => "sampled".into(),
                    },
                    checked: m.checked.iter().map(|&(a, b)| [name(a), name(b)]).collect(),
                    allowed: m
                        .allowed
                        .iter()
                        .map(|&(a, b, why)| AllowedPair {
                            links: [name(a), name(b)],
                            reason: serde_json::to_value(why)
                                .ok()
                                .and_then(|v| v.as_str().map(str::to_owned))
                                .unwrap_or_default(),
                        })
                        .collect(),
                }
            },
            warnings: robot.warnings.clone(),
            locked_joints: robot
                .locked_joints
                .iter()
                .map(|(name, at)| LockedJoint {
                    name: name.clone(),
                    position_rad: *at,
                })
                .collect(),
            links: robot
                .links
                .iter()
                .map(|l| LinkBody {
                    name: l.name.clone(),
                    attached_to: l.attached_to.clone(),
                    frame: l.frame,
                    shapes: l
                        .shapes
                        .iter()
                        .map(|s| match s {
                            crate::robot::Shape::Capsule { a, b, radius_m } => ShapeBody::Capsule {
                                a_mm: mm(a),
                                b_mm: mm(b),
                                radius_mm: radius_m * 1e3,
                            },
                            crate::robot::Shape::Sphere { center, radius_m } => ShapeBody::Sphere {
                                center_mm: mm(center),
                                radius_mm: radius_m * 1e3,
                            },
                            crate::robot::Shape::Convex { piece, source } => ShapeBody::Convex {
                                vertices_mm: piece.points.iter().map(mm).collect(),
                                triangles: piece.triangles.clone(),
                                source: source.to_string(),
                            },
                        })
                        .collect(),
                })
                .collect(),
            chain: robot
                .chain()
                .into_iter()
                .map(|(origin, axis)| {
                    let t = origin.translation.vector * 1e3;
                    let q = origin.rotation.coords;
                    ChainSegment {
                        origin_mm: [t.x, t.y, t.z],
                        origin_quaternion_xyzw: [q.x, q.y, q.z, q.w],
                        axis: axis.map(|(a, _)| [a.x, a.y, a.z]),
                        joint: axis.map(|(_, j)| j),
                    }
                })
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every field is validated in the request's own terms: the pointer and the reason come
    /// straight from the check, no mapping back from a scenario file's names.
    #[test]
    fn invalid_fields_are_named_by_their_request_pointer() {
        let robot = Arc::new(Robot::bundled().expect("bundled"));
        let limits = Limits {
            max_obstacles: 16,
            default_time_budget_ms: 1000,
            max_time_budget_ms: 1000,
        };
        let base = json!({"start": {"tcp_mm": [110, -155, 230]}, "goal_mm": [405, 185, 325]});
        let pointer_of = |patch: Value| {
            let mut body = base.clone();
            for (k, v) in patch.as_object().expect("patch") {
                body[k] = v.clone();
            }
            let request: PlanRequest = serde_json::from_value(body).expect("shape");
            match request.to_scenario("melfa-rv4fl", &robot, &limits) {
                Ok(_) => panic!("accepted"),
                Err(e) => (
                    e.problem.pointer.clone().unwrap_or_default(),
                    e.problem.detail.clone(),
                ),
            }
        };
        let sphere = |extra: Value| {
            let mut o = json!({"center_mm": [0, 0, 500], "radius_mm": 10});
            for (k, v) in extra.as_object().expect("extra") {
                o[k] = v.clone();
            }
            json!({"obstacles": [{"center_mm": [0, 0, 900], "radius_mm": 5}, o]})
        };
        assert_eq!(
            pointer_of(sphere(json!({"radius_mm": -3}))).0,
            "/obstacles/1/radius_mm"
        );
        let (p, detail) = pointer_of(sphere(
            json!({"motion": {"kind": "shuttle", "to_mm": [0, 0, 600], "speed_mm_s": 0}}),
        ));
        assert_eq!(p, "/obstacles/1/motion/speed_mm_s");
        assert!(detail.contains("mm/s"), "{detail}");
        assert_eq!(
            pointer_of(sphere(
                json!({"motion": {"kind": "shuttle", "axis": [0, 0, 0], "amplitude_mm": 5, "speed_mm_s": 9}})
            ))
            .0,
            "/obstacles/1/motion/axis"
        );
        assert_eq!(
            pointer_of(json!({"workspace": {"min_mm": [0, 0, 0], "max_mm": [500, 500, 500]}})).0,
            "/start/tcp_mm",
            "the start is outside the given workspace"
        );
        assert_eq!(pointer_of(json!({"goal_mm": [405, 185, -5]})).0, "/goal_mm");
        assert_eq!(
            pointer_of(json!({"params": {"dwa": {"nope": 1}}})).0,
            "/params/dwa/nope"
        );
        assert_eq!(
            pointer_of(json!({"params": {"agent": {"v_max": -5}}})).0,
            "/params/agent/v_max"
        );
    }
}
