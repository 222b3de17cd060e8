//! The one request boundary: a plan request as clients write it (JSON over HTTP, the body
//! of a session's creation, the random arm suite's draws), in millimetres with units in the
//! field names, and its one validation into the SI [`Request`] every planner takes (with the [`Attempt`] a plan is made with). Every
//! field is checked in the request's own terms and an error carries the field's typed path
//! ([`FieldPath`]), which HTTP reports as the JSON pointer (`/obstacles/0/radius_mm`); the
//! parameter tables (`params`) are the scenario files' tables, named `/params/<table>/<key>`.

use std::sync::Arc;

use nalgebra::Point3;
use serde::Deserialize;
use serde::de::DeserializeOwned;
use serde_json::{Map, Value, json};
use utoipa::openapi::RefOr;
use utoipa::openapi::schema::{Object, Schema, SchemaType, Type};
use utoipa::{PartialSchema, ToSchema};

use crate::plan::PlannerKind;
use crate::robot::arm::ArmOptions;
use crate::robot::{Joints, Robot};
pub use crate::scenario::Request;
pub use crate::validate::read;
use crate::validate::{FieldError, FieldPath};

mod validate;

pub use self::validate::*;

/// How one plan of a [`Request`] is made: the seed of the sampling planners and the wall-clock
/// budget (ms).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attempt {
    pub seed: u64,
    pub time_budget_ms: u64,
}

/// The problem a plan request and a session's creation both pose: the robot, the ends, the
/// obstacles, the planner and how the arm is checked. It is a part of [`PlanRequest`] and of
/// [`SessionRequest`] (its fields sit at the top level of their bodies, beside theirs).
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ProblemSpec {
    /// Robot id (`GET /v1/robots`); default the bundled arm.
    #[serde(default)]
    pub robot: Option<String>,
    pub start: StartSpec,
    /// TCP goal in the robot's base frame (or `goal`: exactly one of the two).
    #[serde(default)]
    pub goal_mm: Option<[f64; 3]>,
    /// The goal as a configuration (`{"joints_rad": [...]}`: planned by `rrt-connect` by
    /// default; a TCP planner plans the tool to its pose and ends at its joints) or a pose
    /// (`{"pose": {"position_mm", "quaternion_xyzw"}}`: `goal_mm` with that tool orientation —
    /// kept along the path from a `tcp_mm` start, turned to from a `joints_rad` start's,
    /// [`crate::robot::orientation`]).
    #[serde(default)]
    pub goal: Option<GoalSpec>,
    /// `"keep"` (default: the start's tool orientation — the home orientation, pointing down,
    /// for a `tcp_mm` start) or `{"quaternion_xyzw": [x, y, z, w]}` in the base frame.
    #[serde(default)]
    pub orientation: Option<OrientationSpec>,
    #[serde(default)]
    pub obstacles: Vec<ObstacleSpec>,
    /// Any planner name of the CLI (a session's: `sds-fcdwa`, `fcdwa` or `dwa`); default
    /// `sds-fcdwa`.
    #[serde(default)]
    pub planner: Option<String>,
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
}

/// How one plan of `POST /v1/plans` is made, beside its problem.
#[derive(Debug, Clone, Default, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PlanSpec {
    /// Seed of the sampling planners; default 0.
    #[serde(default)]
    pub seed: Option<u64>,
    /// Wall-clock budget; default and maximum are the server's (`GET /healthz` shows them).
    #[serde(default)]
    pub time_budget_ms: Option<u64>,
    /// Resample the joint trajectory uniformly at this period (s; e.g. 0.008 for a 125 Hz
    /// controller), from the same interpolation, plus the final point: 0.0001 … 10, and at
    /// most 1,000,000 points.
    #[serde(default)]
    pub sample_period_s: Option<f64>,
}

/// `POST /v1/plans`: a problem and how its plan is made, side by side in one object (its
/// schema is the two parts' fields in one object, `merged_schema`).
#[derive(Debug, Clone)]
pub struct PlanRequest {
    pub problem: ProblemSpec,
    pub plan: PlanSpec,
}

/// `POST /v1/sessions`: a problem (obstacles static, or with a known motion in session
/// time) and the session's options, side by side in one object.
#[derive(Debug, Clone)]
pub struct SessionRequest {
    pub problem: ProblemSpec,
    pub session: SessionSpec,
}

/// The schema of a body made of the parts `A` and `B` side by side: one object with both
/// parts' properties and required fields, as clients write it.
fn merged_schema<A: PartialSchema, B: PartialSchema>(description: &str) -> RefOr<Schema> {
    let mut merged = Object::new();
    for part in [A::schema(), B::schema()] {
        if let RefOr::T(Schema::Object(o)) = part {
            merged.properties.extend(o.properties);
            merged.required.extend(o.required);
            // Both parts deny unknown fields; so does the whole.
            merged.additional_properties = o.additional_properties;
        }
    }
    merged.schema_type = SchemaType::Type(Type::Object);
    merged.description = Some(description.to_owned());
    RefOr::T(Schema::Object(merged))
}

impl PartialSchema for PlanRequest {
    fn schema() -> RefOr<Schema> {
        merged_schema::<ProblemSpec, PlanSpec>(
            "`POST /v1/plans`: a problem and how its plan is made",
        )
    }
}

impl ToSchema for PlanRequest {
    fn schemas(schemas: &mut Vec<(String, RefOr<Schema>)>) {
        <ProblemSpec as ToSchema>::schemas(schemas);
        <PlanSpec as ToSchema>::schemas(schemas);
    }
}

impl PartialSchema for SessionRequest {
    fn schema() -> RefOr<Schema> {
        merged_schema::<ProblemSpec, SessionSpec>(
            "`POST /v1/sessions`: a problem and the session's options",
        )
    }
}

impl ToSchema for SessionRequest {
    fn schemas(schemas: &mut Vec<(String, RefOr<Schema>)>) {
        <ProblemSpec as ToSchema>::schemas(schemas);
        <SessionSpec as ToSchema>::schemas(schemas);
    }
}

/// A session's own options, beside its problem (defaults: [`crate::online::SessionOptions`]).
#[derive(Debug, Clone, Default, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SessionSpec {
    /// Control period (s): each step commands the state one period ahead. Default 0.02.
    #[serde(default)]
    pub period_s: Option<f64>,
    /// How long an obstacle no longer observed is kept, predicted (s). Default 0.5.
    #[serde(default)]
    pub forget_after_s: Option<f64>,
    /// Largest difference between a step's measured joints and the last command (rad).
    /// Default 0.1.
    #[serde(default)]
    pub max_joint_deviation_rad: Option<f64>,
    /// Time without progress after which the session re-plans (s). Default 1.5.
    #[serde(default)]
    pub stall_s: Option<f64>,
    /// Time without progress after which the session stops (s). Default 20.
    #[serde(default)]
    pub give_up_s: Option<f64>,
    /// Wall-clock budget of each of the session's re-plans (ms; 1 … the server's
    /// `MAX_REQUEST_REPLAN_BUDGET_MS`, 1,000). Default: the server's `--replan-budget-ms`
    /// (50). A robot with mesh geometry checks a pose in about 0.1 ms, ten times the bundled
    /// arm's: its joint-space re-plans find more paths with 200–300 ms.
    #[serde(default)]
    pub replan_budget_ms: Option<u64>,
    /// How fast a tracked obstacle may move that its estimate has not caught (mm/s; 0 …
    /// 5000): each track is grown by what it could cover at this speed until the next step
    /// (a sphere at rest in the way may set off at once). Default 500.
    #[serde(default)]
    pub track_speed_bound_mm_s: Option<f64>,
}

/// Two parts side by side in one JSON object, each its own struct that denies unknown fields
/// (serde's `flatten` cannot deny them): each key goes to the part that names it; a key
/// neither names is an error at its path listing both parts' fields.
fn read_parts<A, B>(value: Value) -> Result<(A, B), FieldError>
where
    A: DeserializeOwned,
    B: DeserializeOwned,
{
    let Value::Object(map) = value else {
        return Err(FieldError::new(FieldPath::root(), "must be a JSON object"));
    };
    let (a_fields, b_fields) = (
        serde_aux::serde_introspection::serde_introspect::<A>(),
        serde_aux::serde_introspection::serde_introspect::<B>(),
    );
    let (mut a, mut b) = (Map::new(), Map::new());
    for (key, v) in map {
        if b_fields.contains(&key.as_str()) {
            b.insert(key, v);
        } else if a_fields.contains(&key.as_str()) {
            a.insert(key, v);
        } else {
            let known: Vec<String> = a_fields
                .iter()
                .chain(b_fields)
                .map(|f| format!("`{f}`"))
                .collect();
            return Err(FieldError::new(
                FieldPath::key(key.clone()),
                format!(
                    "unknown field `{key}`, expected one of {}",
                    known.join(", ")
                ),
            ));
        }
    }
    Ok((read(Value::Object(a))?, read(Value::Object(b))?))
}

impl PlanRequest {
    /// A plan request from its JSON body ([`read`]'s errors).
    ///
    /// # Errors
    /// The first field that is unknown or does not fit.
    pub fn from_value(value: Value) -> Result<PlanRequest, FieldError> {
        let (problem, plan) = read_parts(value)?;
        Ok(PlanRequest { problem, plan })
    }
}

impl SessionRequest {
    /// A session request from its JSON body ([`read`]'s errors).
    ///
    /// # Errors
    /// The first field that is unknown or does not fit.
    pub fn from_value(value: Value) -> Result<SessionRequest, FieldError> {
        let (problem, session) = read_parts(value)?;
        Ok(SessionRequest { problem, session })
    }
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

/// A goal other than a TCP position: exactly one of the two.
#[derive(Debug, Clone, Default, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct GoalSpec {
    /// One angle per joint of the robot, within its limits.
    #[serde(default)]
    #[schema(value_type = Option<Vec<f64>>)]
    pub joints_rad: Option<Joints>,
    #[serde(default)]
    pub pose: Option<PoseSpec>,
}

/// A TCP pose in the robot's base frame.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PoseSpec {
    pub position_mm: [f64; 3],
    pub quaternion_xyzw: [f64; 4],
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
    /// `sphere` (default), `box`, `cylinder`, `capsule` or `mesh`.
    #[serde(default)]
    pub shape: Option<String>,
    /// A sphere's, cylinder's or capsule's radius.
    #[serde(default)]
    pub radius_mm: Option<f64>,
    /// A box's full sizes along its own x, y, z.
    #[serde(default)]
    pub size_mm: Option<[f64; 3]>,
    /// A cylinder's length (or a capsule's between its cap centres) along its own z.
    #[serde(default)]
    pub length_mm: Option<f64>,
    /// The shape's orientation (identity when absent).
    #[serde(default)]
    pub quaternion_xyzw: Option<[f64; 4]>,
    /// A mesh's vertices in its own frame (mm; at most 30,000), posed by `center_mm` and
    /// `quaternion_xyzw`.
    #[serde(default)]
    pub vertices_mm: Option<Vec<[f64; 3]>>,
    /// A mesh's triangles as indices into `vertices_mm` (at most 20,000).
    #[serde(default)]
    pub triangles: Option<Vec<[u32; 3]>>,
    #[serde(default)]
    pub motion: Option<MotionSpec>,
}

impl ObstacleSpec {
    /// The shape fields (lengths in mm) of this obstacle.
    pub fn shape_fields(&self) -> crate::scenario::ShapeFields<'_> {
        crate::scenario::ShapeFields {
            shape: self.shape.as_deref(),
            radius: self.radius_mm,
            size: self.size_mm,
            length: self.length_mm,
            quaternion_xyzw: self.quaternion_xyzw,
            mesh: crate::scenario::inline_mesh(
                self.vertices_mm.as_deref(),
                self.triangles.as_deref(),
            ),
        }
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> Value {
        json!({"start": {"tcp_mm": [110, -155, 230]}, "goal_mm": [405, 185, 325]})
    }

    fn with(mut body: Value, key: &str, v: Value) -> Value {
        body[key] = v;
        body
    }

    /// Each key goes to the part that names it: a plan's and a session's bodies share the
    /// problem's fields, and each refuses the other's own.
    #[test]
    fn the_problem_is_shared_and_each_body_refuses_the_others_fields() {
        let plan = PlanRequest::from_value(with(base(), "seed", json!(7))).expect("plan");
        assert_eq!(plan.plan.seed, Some(7));
        assert_eq!(plan.problem.goal_mm, Some([405.0, 185.0, 325.0]));
        let session =
            SessionRequest::from_value(with(base(), "period_s", json!(0.01))).expect("session");
        assert_eq!(session.session.period_s, Some(0.01));
        assert_eq!(session.problem.start.tcp_mm, Some([110.0, -155.0, 230.0]));

        let e = SessionRequest::from_value(with(base(), "sample_period_s", json!(0.008)))
            .expect_err("a plan's own field");
        assert_eq!(e.pointer(), "/sample_period_s");
        assert!(
            e.reason.contains("`period_s`") && e.reason.contains("`goal_mm`"),
            "{}",
            e.reason
        );
        let e = PlanRequest::from_value(with(base(), "stall_s", json!(1)))
            .expect_err("a session's own field");
        assert_eq!(e.pointer(), "/stall_s");
        assert!(e.reason.contains("`seed`"), "{}", e.reason);
        let e = PlanRequest::from_value(json!([1, 2])).expect_err("not an object");
        assert_eq!(e.pointer(), "");
    }

    /// A field of the wrong type deep in either part is named by its typed path, as a JSON
    /// pointer, and so is an unknown field of a nested object.
    #[test]
    fn type_errors_name_their_nested_field() {
        let obstacles = json!([{"center_mm": [0, 0, 500], "radius_mm": 5},
                               {"center_mm": [0, 0, 500], "radius_mm": "big"}]);
        let e = PlanRequest::from_value(with(base(), "obstacles", obstacles)).expect_err("type");
        assert_eq!(e.pointer(), "/obstacles/1/radius_mm");
        let e = SessionRequest::from_value(with(base(), "start", json!({"tcp": [0, 0, 0]})))
            .expect_err("unknown nested");
        assert_eq!(e.pointer(), "/start/tcp");
        let e = SessionRequest::from_value(with(base(), "give_up_s", json!("soon")))
            .expect_err("session part");
        assert_eq!(e.pointer(), "/give_up_s");
        let e =
            PlanRequest::from_value(with(base(), "goal_mm", json!([1, 2, "x"]))).expect_err("x");
        assert_eq!(e.pointer(), "/goal_mm/2");
    }

    /// The schema of a two-part body is one object with both parts' fields, closed to others.
    #[test]
    fn a_two_part_body_has_one_flat_schema() {
        let RefOr::T(Schema::Object(o)) = <SessionRequest as PartialSchema>::schema() else {
            panic!("an object schema");
        };
        for key in [
            "goal_mm",
            "goal",
            "obstacles",
            "period_s",
            "replan_budget_ms",
        ] {
            assert!(o.properties.contains_key(key), "{key}");
        }
        assert!(!o.properties.contains_key("seed"));
        // The goal is `goal_mm` or `goal`: neither is required by itself.
        assert_eq!(o.required, ["start"]);
        assert!(o.additional_properties.is_some());
    }
}
