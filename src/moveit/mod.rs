//! MoveIt's planning messages: a `PlanningScene` and a `MotionPlanRequest` (the ROS messages
//! as JSON, with their own field names, or as the YAML files MotionBenchMaker ships) read into
//! the one armplan [`Request`], and its plan written back as a `MotionPlanResponse`.
//!
//! **What is read** (everything else a message may hold is refused by name, never dropped):
//!
//! - `world.collision_objects`: each primitive at `pose ∘ primitive_pose` (a missing `pose` is
//!   the identity, as in messages from before ROS Noetic); `box` (full sizes `[x, y, z]`),
//!   `sphere` (`[radius]`), `cylinder` (`[height, radius]`, along its own z) and `cone`
//!   (`[height, radius]`, checked as the cylinder that holds it — conservative, and said in the
//!   plan's warnings). The type may be MoveIt's name or its number (`BOX = 1`, `SPHERE = 2`,
//!   `CYLINDER = 3`, `CONE = 4`). Points and quaternions as arrays (`[x, y, z, w]`) or as ROS
//!   objects (`{x, y, z, w}`); lengths in metres. Mesh and plane shapes, octomaps, attached
//!   objects and operations other than `ADD` are refused with the reason. An object's
//!   `header.frame_id` must be the planning frame (empty, the robot's root link, or a frame the
//!   scene's `fixed_frame_transforms` make the identity of it).
//! - `allowed_collision_matrix`: pairs of the robot's links it allows are not checked for
//!   self-collision (on top of the robot's own matrix, its SRDF's `disable_collisions`).
//!   A pair of a link and a world object it allows is still checked (conservative) and said
//!   in the warnings; names that are neither links nor objects are ignored, as MoveIt does.
//! - `start_state.joint_state` (then the scene's `robot_state` for joints it does not give):
//!   joints that are not in the robot's planning chain (gripper fingers, fixed joints) are
//!   ignored; each chain joint needs a position.
//! - `goal_constraints`: one `Constraints`, either `joint_constraints` (one per chain joint
//!   at most; a chain joint without one keeps its start position — ours: MoveIt would leave
//!   it free, and the start's value is the nearest goal that satisfies the others) or a
//!   `position_constraints` + `orientation_constraints` pair on the TCP link (a pose goal:
//!   the region's first primitive pose is the position, the orientation is the quaternion).
//!   Tolerances are not widened: armplan ends exactly at the goal.
//! - `allowed_planning_time` (s; 0 is the service's default; more than the service's maximum
//!   is capped at it, with a warning), `max_velocity_scaling_factor` and
//!   `max_acceleration_scaling_factor` (0 is "the default", 1, as MoveIt reads it), `group_name`
//!   (empty, or a planning group of the robot's SRDF whose chain is the robot's), `planner_id`
//!   (an armplan planner name is used; MoveIt's own names, such as OMPL's, plan with the
//!   default for the goal: `rrt-connect` for joints).
//!   `workspace_parameters` bound a mobile base in MoveIt and are not used;
//!   `num_planning_attempts` neither (armplan's plans are deterministic for a seed).
//!
//! **No floor.** A MoveIt scene's world is its objects: the arm is not kept above z = 0
//! (armplan's own requests keep it there) and the TCP may go anywhere the arm reaches.
//!
//! **Error codes** ([`error_code`]) are MoveIt's `MoveItErrorCodes` values: 1 on success.

use std::sync::Arc;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde_json::{Value, json};

use crate::plan::{Code, PlannerKind};
use crate::request::{
    GoalSpec, Limits, ObstacleSpec, PoseSpec, ProblemSpec, Request, StartSpec, WorkspaceSpec,
};
use crate::robot::{Joints, Robot};
use crate::validate::FieldError;

pub mod reader;
pub mod response;

use self::reader::{Owned, error};

/// MoveIt's `moveit_msgs/MoveItErrorCodes` values armplan answers with.
pub mod codes {
    pub const SUCCESS: i32 = 1;
    pub const FAILURE: i32 = 99999;
    pub const PLANNING_FAILED: i32 = -1;
    pub const TIMED_OUT: i32 = -6;
    pub const PREEMPTED: i32 = -7;
    pub const START_STATE_IN_COLLISION: i32 = -10;
    pub const GOAL_IN_COLLISION: i32 = -12;
    pub const INVALID_GROUP_NAME: i32 = -15;
    pub const INVALID_GOAL_CONSTRAINTS: i32 = -16;
    pub const INVALID_ROBOT_STATE: i32 = -17;
    pub const INVALID_LINK_NAME: i32 = -18;
    pub const INVALID_OBJECT_NAME: i32 = -19;
    pub const FRAME_TRANSFORM_FAILURE: i32 = -21;
    pub const GOAL_STATE_INVALID: i32 = -27;
    pub const NO_IK_SOLUTION: i32 = -31;
}

/// The MoveIt error code of an armplan failure code.
pub fn error_code(code: Code) -> i32 {
    match code {
        Code::InvalidRequest => codes::FAILURE,
        Code::StartInCollision => codes::START_STATE_IN_COLLISION,
        Code::GoalInCollision => codes::GOAL_IN_COLLISION,
        Code::GoalUnreachable => codes::GOAL_STATE_INVALID,
        Code::NoIkSolution => codes::NO_IK_SOLUTION,
        Code::PlanningFailed => codes::PLANNING_FAILED,
        Code::TimedOut => codes::TIMED_OUT,
        Code::Cancelled => codes::PREEMPTED,
    }
}

/// A MoveIt message that cannot be planned: the field (its JSON pointer in the message) and
/// the reason, with the MoveIt error code it answers with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}")]
pub struct MoveItError {
    pub field: FieldError,
    pub moveit_error_code: i32,
}

fn refused(code: i32) -> impl Fn(FieldError) -> MoveItError {
    move |field| MoveItError {
        field,
        moveit_error_code: code,
    }
}

/// A MoveIt request read into armplan's terms.
#[derive(Debug, Clone)]
pub struct MoveItRequest {
    /// The validated request (its robot carries the scene's allowed collision matrix).
    pub request: Request,
    /// `allowed_planning_time` in ms, capped at the service's maximum; `None` for the default.
    pub budget_ms: Option<u64>,
    /// The planning group named by the request (or the robot's chain).
    pub group_name: String,
    /// What was read conservatively or not used (shown with the plan).
    pub warnings: Vec<String>,
}

/// Fields of `PlanningScene`.
const SCENE_FIELDS: &[&str] = &[
    "name",
    "robot_state",
    "robot_model_name",
    "fixed_frame_transforms",
    "allowed_collision_matrix",
    "link_padding",
    "link_scale",
    "object_colors",
    "world",
    "is_diff",
];
const ROBOT_STATE_FIELDS: &[&str] = &[
    "joint_state",
    "multi_dof_joint_state",
    "attached_collision_objects",
    "is_diff",
];
const JOINT_STATE_FIELDS: &[&str] = &["header", "name", "position", "velocity", "effort"];
const OBJECT_FIELDS: &[&str] = &[
    "header",
    "pose",
    "id",
    "type",
    "primitives",
    "primitive_poses",
    "meshes",
    "mesh_poses",
    "planes",
    "plane_poses",
    "subframe_names",
    "subframe_poses",
    "operation",
];
const REQUEST_FIELDS: &[&str] = &[
    "workspace_parameters",
    "start_state",
    "goal_constraints",
    "path_constraints",
    "trajectory_constraints",
    "reference_trajectories",
    "pipeline_id",
    "planner_id",
    "group_name",
    "num_planning_attempts",
    "allowed_planning_time",
    "max_velocity_scaling_factor",
    "max_acceleration_scaling_factor",
    "cartesian_speed_end_effector_link",
    "cartesian_speed_limited_link",
    "max_cartesian_speed",
];
const CONSTRAINTS_FIELDS: &[&str] = &[
    "name",
    "joint_constraints",
    "position_constraints",
    "orientation_constraints",
    "visibility_constraints",
];

/// Reads `{"planning_scene": ..., "motion_plan_request": ...}` for `robot` within `limits`.
///
/// # Errors
/// The first field that is wrong or not supported, by its pointer, with MoveIt's code.
pub fn read(
    body: &Value,
    robot: &Arc<Robot>,
    limits: &Limits,
) -> Result<MoveItRequest, MoveItError> {
    let top = Owned::new(body, "");
    let invalid = refused(codes::FAILURE);
    top.object(&["planning_scene", "motion_plan_request"])
        .map_err(&invalid)?;
    let scene = top.required("planning_scene").map_err(&invalid)?;
    let request = top.required("motion_plan_request").map_err(&invalid)?;
    read_parts(&scene, &request, robot, limits)
}

/// Reads a `PlanningScene` and a `MotionPlanRequest` (each with its own pointer prefix) for
/// `robot` within `limits` ([`read`]).
///
/// # Errors
/// As [`read`].
pub fn read_parts(
    scene: &Owned<'_>,
    request: &Owned<'_>,
    robot: &Arc<Robot>,
    limits: &Limits,
) -> Result<MoveItRequest, MoveItError> {
    let invalid = refused(codes::FAILURE);
    let mut warnings = Vec::new();
    scene.object(SCENE_FIELDS).map_err(&invalid)?;
    request.object(REQUEST_FIELDS).map_err(&invalid)?;
    let frames = planning_frames(scene, robot).map_err(refused(codes::FRAME_TRANSFORM_FAILURE))?;
    check_padding(scene).map_err(&invalid)?;
    // The world.
    let mut obstacles = Vec::new();
    let mut origins = Vec::new();
    let mut object_ids = Vec::new();
    if let Some(world) = scene.get("world") {
        world
            .object(&["collision_objects", "octomap"])
            .map_err(&invalid)?;
        if let Some(octomap) = world.get("octomap")
            && octomap_has_data(octomap.value)
        {
            return Err(invalid(error(
                &octomap.pointer,
                "octomaps are not supported: give the cell as collision objects",
            )));
        }
        if let Some(objects) = world.get("collision_objects") {
            for o in objects.array().map_err(&invalid)? {
                let id = collision_object(&o, &frames, &mut obstacles, &mut origins, &mut warnings)
                    .map_err(refused(codes::INVALID_OBJECT_NAME))?;
                object_ids.push(id);
            }
        }
    }
    // The robot as the scene has it: the pairs its allowed collision matrix allows are not
    // self-checked, and no floor (MoveIt's world is the scene's objects; a robot may reach
    // below its base).
    let robot = {
        let mut r = (**robot).clone();
        if let Some(acm) = scene.get("allowed_collision_matrix") {
            r.self_collision =
                scene_matrix(robot, &acm, &object_ids, &mut warnings).map_err(&invalid)?;
        }
        r.collision = Arc::new(r.collision.without_floor());
        Arc::new(r)
    };
    let (origin_mm, reach_mm) = crate::request::reach_about_first_joint_mm(&robot);
    // The robot's state in the scene, then the request's start.
    let mut start: Vec<Option<f64>> = vec![None; robot.dof()];
    let mut start_pointers: Vec<String> = vec![String::new(); robot.dof()];
    if let Some(state) = scene.get("robot_state") {
        joint_state(&state, &robot, &mut start, &mut start_pointers)
            .map_err(refused(codes::INVALID_ROBOT_STATE))?;
    }
    let start_state = request.get("start_state");
    if let Some(state) = &start_state {
        joint_state(state, &robot, &mut start, &mut start_pointers)
            .map_err(refused(codes::INVALID_ROBOT_STATE))?;
    }
    let mut q0 = Joints::zeros(robot.dof());
    for (j, q) in start.iter().enumerate() {
        match q {
            Some(v) => q0[j] = *v,
            None => {
                let at = start_state
                    .as_ref()
                    .map_or("/motion_plan_request/start_state".to_owned(), |s| {
                        format!("{}/joint_state/name", s.pointer)
                    });
                return Err(refused(codes::INVALID_ROBOT_STATE)(error(
                    &at,
                    format!(
                        "gives no position for `{}`, a joint of the planning chain",
                        robot.joints[j].name
                    ),
                )));
            }
        }
    }
    // Constraints MoveIt would keep along the path: not supported, so refused.
    for key in ["path_constraints", "trajectory_constraints"] {
        if let Some(c) = request.get(key)
            && has_constraints(c.value)
        {
            return Err(refused(codes::INVALID_GOAL_CONSTRAINTS)(error(
                &c.pointer,
                "constraints along the path are not supported: armplan turns the tool \
                     from the start's orientation to a pose goal's along the path, and keeps \
                     no other",
            )));
        }
    }
    let group_name = group(request, &robot).map_err(refused(codes::INVALID_GROUP_NAME))?;
    let goal = goal(request, &robot, &q0).map_err(refused(codes::INVALID_GOAL_CONSTRAINTS))?;
    let planner = match request.get("planner_id") {
        Some(p) => {
            let name = p.string().map_err(&invalid)?;
            match name.parse::<PlannerKind>() {
                Ok(_) => Some(name.to_owned()),
                Err(_) if name.is_empty() => None,
                Err(_) => {
                    warnings.push(format!(
                        "planner_id `{name}` is not an armplan planner: planned with the default \
                         for the goal"
                    ));
                    None
                }
            }
        }
        None => None,
    };
    let scaling = |key: &str| -> Result<Option<f64>, MoveItError> {
        match request.get(key) {
            None => Ok(None),
            Some(v) => {
                let f = v.number().map_err(refused(codes::FAILURE))?;
                if f == 0.0 {
                    Ok(None)
                } else if f > 0.0 && f <= 1.0 {
                    Ok(Some(f))
                } else {
                    Err(refused(codes::FAILURE)(error(
                        &v.pointer,
                        format!("must be 0 (the default) or within (0, 1], got {f}"),
                    )))
                }
            }
        }
    };
    let velocity_scaling = scaling("max_velocity_scaling_factor")?;
    let acceleration_scaling = scaling("max_acceleration_scaling_factor")?;
    let budget_ms = match request.get("allowed_planning_time") {
        None => None,
        Some(t) => {
            let s = t.number().map_err(&invalid)?;
            if s < 0.0 {
                return Err(invalid(error(
                    &t.pointer,
                    format!("must be 0 (the default) or more seconds, got {s}"),
                )));
            }
            let ms = (s * 1e3).ceil();
            if s == 0.0 {
                None
            } else if ms > limits.max_time_budget_ms as f64 {
                warnings.push(format!(
                    "allowed_planning_time {s} s is beyond the service's maximum: planned within {} ms",
                    limits.max_time_budget_ms
                ));
                Some(limits.max_time_budget_ms)
            } else {
                Some((ms as u64).max(1))
            }
        }
    };
    let (goal_mm, goal_spec) = match goal {
        Goal::Joints(q) => (
            None,
            Some(GoalSpec {
                joints_rad: Some(q),
                pose: None,
            }),
        ),
        Goal::Pose(pose) => (
            None,
            Some(GoalSpec {
                joints_rad: None,
                pose: Some(pose),
            }),
        ),
    };
    let spec = ProblemSpec {
        robot: None,
        start: StartSpec {
            tcp_mm: None,
            joints_rad: Some(q0),
        },
        goal_mm,
        goal: goal_spec,
        orientation: None,
        obstacles,
        planner,
        safety_margin_mm: None,
        fallback: None,
        velocity_scaling,
        acceleration_scaling,
        // The TCP anywhere the arm reaches, below its base too.
        workspace: Some(WorkspaceSpec {
            min_mm: origin_mm.map(|c| c - reach_mm),
            max_mm: origin_mm.map(|c| c + reach_mm),
        }),
        params: None,
    };
    let validated = spec.validate(&robot, limits).map_err(|e| {
        // Named where the MoveIt message has it.
        let pointer = e.pointer();
        let mut parts = pointer.trim_start_matches('/').splitn(3, '/');
        let (head, index) = (parts.next().unwrap_or(""), parts.next());
        let code = match head {
            "obstacles" => codes::INVALID_OBJECT_NAME,
            "start" => codes::START_STATE_IN_COLLISION,
            "goal" => codes::GOAL_STATE_INVALID,
            _ => codes::FAILURE,
        };
        let at = match (head, index.and_then(|i| i.parse::<usize>().ok())) {
            ("obstacles", Some(i)) => origins.get(i).cloned(),
            ("obstacles", None) => Some("/planning_scene/world/collision_objects".to_owned()),
            ("start", _) => match index
                .and_then(|_| parts.next())
                .and_then(|j| j.parse::<usize>().ok())
            {
                Some(j) => start_pointers.get(j).cloned(),
                None => start_state.as_ref().map(|s| s.pointer.clone()),
            },
            ("goal", _) => Some(format!("{}/goal_constraints/0", request.pointer)),
            _ => None,
        };
        MoveItError {
            field: match at {
                Some(p) => error(&p, e.reason),
                None => e,
            },
            moveit_error_code: code,
        }
    })?;
    Ok(MoveItRequest {
        request: validated,
        budget_ms,
        group_name,
        warnings,
    })
}

/// The frames a scene's objects may be given in: the planning frame (the robot's root), `""`,
/// and those the scene's `fixed_frame_transforms` make the identity of it.
fn planning_frames(scene: &Owned<'_>, robot: &Robot) -> Result<Vec<String>, FieldError> {
    let mut frames = vec![String::new(), robot.root_link_name().to_owned()];
    let Some(list) = scene.get("fixed_frame_transforms") else {
        return Ok(frames);
    };
    for t in list.array()? {
        t.object(&["header", "child_frame_id", "transform"])?;
        let child = t.required("child_frame_id")?.string()?;
        if let Some(h) = t.get("header") {
            let parent = header_frame(&h)?;
            if !frames.iter().any(|f| f == parent) {
                return Err(error(
                    &format!("{}/header/frame_id", t.pointer),
                    format!(
                        "`{parent}` is not the planning frame `{}`",
                        robot.root_link_name()
                    ),
                ));
            }
        }
        if let Some(tf) = t.get("transform")
            && !is_identity(&tf)?
        {
            return Err(error(
                &tf.pointer,
                format!(
                    "frame `{child}` is not the planning frame: armplan takes every object \
                         in the robot's root frame `{}`",
                    robot.root_link_name()
                ),
            ));
        }
        frames.push(child.to_owned());
    }
    Ok(frames)
}

/// Whether a ROS `Transform` (`translation`, `rotation`; either absent is the identity's) is
/// the identity, to a nanometre and a nanoradian.
fn is_identity(t: &Owned<'_>) -> Result<bool, FieldError> {
    t.object(&["translation", "rotation"])?;
    let p = match t.get("translation") {
        Some(p) => p.components(["x", "y", "z"])?,
        None => [0.0; 3],
    };
    let q = match t.get("rotation") {
        Some(q) => q.components(["x", "y", "z", "w"])?,
        None => [0.0, 0.0, 0.0, 1.0],
    };
    let rotation = crate::validate::unit_quaternion("", q)
        .map_err(|e| error(&format!("{}/rotation", t.pointer), e.reason))?;
    Ok(p.iter().all(|v| v.abs() <= 1e-9) && rotation.angle() <= 1e-9)
}

fn header_frame<'a>(h: &Owned<'a>) -> Result<&'a str, FieldError> {
    h.object(&["seq", "stamp", "frame_id"])?;
    match h.get("frame_id") {
        Some(f) => f.string(),
        None => Ok(""),
    }
}

/// Link padding and scaling other than none are refused (armplan's margin is
/// `safety_margin`, the same for every link).
fn check_padding(scene: &Owned<'_>) -> Result<(), FieldError> {
    for (key, field, neutral) in [
        ("link_padding", "padding", 0.0),
        ("link_scale", "scale", 1.0),
    ] {
        let Some(list) = scene.get(key) else { continue };
        for entry in list.array()? {
            entry.object(&["link_name", field])?;
            if let Some(v) = entry.get(field)
                && v.number()? != neutral
            {
                return Err(error(
                    &v.pointer,
                    "per-link padding and scale are not supported: the whole arm keeps one \
                         safety margin",
                ));
            }
        }
    }
    Ok(())
}

fn octomap_has_data(v: &Value) -> bool {
    v.pointer("/octomap/data")
        .and_then(Value::as_array)
        .is_some_and(|d| !d.is_empty())
}

/// Whether a `Constraints` value constrains anything.
fn has_constraints(v: &Value) -> bool {
    let nonempty = |c: &Value| {
        [
            "joint_constraints",
            "position_constraints",
            "orientation_constraints",
            "visibility_constraints",
        ]
        .iter()
        .any(|k| {
            c.get(k)
                .and_then(Value::as_array)
                .is_some_and(|a| !a.is_empty())
        })
    };
    match v {
        Value::Array(items) => items.iter().any(nonempty),
        other => nonempty(other),
    }
}

/// A ROS `Pose` (`position`, `orientation`; either absent is the identity's).
fn pose(p: &Owned<'_>) -> Result<Isometry3<f64>, FieldError> {
    p.object(&["position", "orientation"])?;
    let t = match p.get("position") {
        Some(v) => v.components(["x", "y", "z"])?,
        None => [0.0; 3],
    };
    for (k, v) in t.iter().enumerate() {
        if v.abs() > 1e4 {
            return Err(error(
                &format!("{}/position/{k}", p.pointer),
                format!("{v} m is beyond any cell (at most 10 km)"),
            ));
        }
    }
    let r = match p.get("orientation") {
        Some(o) => {
            let q = o.components(["x", "y", "z", "w"])?;
            crate::validate::unit_quaternion("", q).map_err(|e| error(&o.pointer, e.reason))?
        }
        None => UnitQuaternion::identity(),
    };
    Ok(Isometry3::from_parts(
        Translation3::from(Vector3::from(t)),
        r,
    ))
}

/// One collision object's primitives as obstacles (pointers of each in `origins`); its id.
fn collision_object(
    o: &Owned<'_>,
    frames: &[String],
    obstacles: &mut Vec<ObstacleSpec>,
    origins: &mut Vec<String>,
    warnings: &mut Vec<String>,
) -> Result<String, FieldError> {
    o.object(OBJECT_FIELDS)?;
    let id = match o.get("id") {
        Some(v) => v.string()?.to_owned(),
        None => String::new(),
    };
    if let Some(h) = o.get("header") {
        let frame = header_frame(&h)?;
        if !frames.iter().any(|f| f == frame) {
            return Err(error(
                &format!("{}/frame_id", h.pointer),
                format!(
                    "`{frame}` is not the planning frame; give objects in `{}`",
                    frames.get(1).map_or("", String::as_str)
                ),
            ));
        }
    }
    if let Some(op) = o.get("operation") {
        let add = match op.value {
            Value::Number(n) => n.as_i64() == Some(0),
            Value::String(s) => s.eq_ignore_ascii_case("add"),
            _ => false,
        };
        if !add {
            return Err(error(
                &op.pointer,
                "only ADD (0) is supported: a full planning scene lists the objects it has",
            ));
        }
    }
    if let Some(list) = o.get("planes")
        && !list.array()?.is_empty()
    {
        return Err(error(
            &list.pointer,
            "planes are not supported in a MoveIt scene: an infinite plane is no obstacle a \
             plan can go around; give the surface as a thin box",
        ));
    }
    let object_pose = match o.get("pose") {
        Some(p) => pose(&p)?,
        None => Isometry3::identity(),
    };
    for (m, placed) in placed_shapes(o, "meshes", "mesh_poses", &object_pose)? {
        obstacles.push(mesh(&m, &placed)?);
        origins.push(m.pointer.clone());
    }
    for (p, placed) in placed_shapes(o, "primitives", "primitive_poses", &object_pose)? {
        obstacles.push(primitive(&p, &placed, &id, warnings)?);
        origins.push(p.pointer.clone());
    }
    Ok(id)
}

/// The shapes of list `shapes` of collision object `o`, each with its pose of list `poses`
/// placed by the object's pose (one pose per shape, else refused naming `poses`).
fn placed_shapes<'a>(
    o: &Owned<'a>,
    shapes: &str,
    poses: &str,
    object_pose: &Isometry3<f64>,
) -> Result<Vec<(Owned<'a>, Isometry3<f64>)>, FieldError> {
    let items = o.entries(shapes)?;
    let at = o.entries(poses)?;
    if at.len() != items.len() {
        return Err(error(
            &format!("{}/{poses}", o.pointer),
            format!(
                "has {} poses for {} {shapes}: give one pose per entry of `{shapes}`",
                at.len(),
                items.len()
            ),
        ));
    }
    items
        .into_iter()
        .zip(&at)
        .map(|(item, p)| Ok((item, object_pose * pose(p)?)))
        .collect()
}

/// A `shape_msgs/Mesh` (`vertices` as points in metres, `triangles` as `vertex_indices`)
/// placed at `placed` (m) as an armplan mesh obstacle (mm); the counts are bounded as a
/// request's inline mesh ([`crate::scenario::schema::shape`]'s limits), the indices checked
/// when the obstacle is built.
fn mesh(m: &Owned<'_>, placed: &Isometry3<f64>) -> Result<ObstacleSpec, FieldError> {
    use crate::scenario::{MAX_MESH_TRIANGLES, MAX_MESH_VERTICES};
    m.object(&["triangles", "vertices"])?;
    let list = |key: &str, cap: usize| -> Result<&[Value], FieldError> {
        let node = m.required(key)?;
        let Value::Array(items) = node.value else {
            return Err(error(&node.pointer, "must be an array"));
        };
        if items.len() > cap {
            return Err(error(
                &node.pointer,
                format!("has {} entries; at most {cap} are accepted", items.len()),
            ));
        }
        Ok(items)
    };
    let mut vertices_mm = Vec::new();
    for (i, v) in list("vertices", MAX_MESH_VERTICES)?.iter().enumerate() {
        let p = Owned::new(v, format!("{}/vertices/{i}", m.pointer)).components(["x", "y", "z"])?;
        vertices_mm.push(p.map(|c| c * 1e3));
    }
    let mut triangles = Vec::new();
    for (i, t) in list("triangles", MAX_MESH_TRIANGLES)?.iter().enumerate() {
        let t = Owned::new(t, format!("{}/triangles/{i}", m.pointer));
        t.object(&["vertex_indices"])?;
        let idx = t.required("vertex_indices")?;
        let n = idx.numbers()?;
        let mut tri = [0u32; 3];
        if n.len() != 3 {
            return Err(error(
                &idx.pointer,
                format!("a triangle has 3 vertex indices, got {}", n.len()),
            ));
        }
        for (k, v) in n.iter().enumerate() {
            if !(v.fract() == 0.0 && *v >= 0.0 && *v < f64::from(u32::MAX)) {
                return Err(error(
                    &format!("{}/{k}", idx.pointer),
                    format!("must be a vertex index (a whole number from 0), got {v}"),
                ));
            }
            tri[k] = *v as u32;
        }
        triangles.push(tri);
    }
    let c = placed.translation.vector * 1e3;
    let q = placed.rotation.quaternion();
    Ok(ObstacleSpec {
        center_mm: [c.x, c.y, c.z],
        shape: Some("mesh".into()),
        radius_mm: None,
        size_mm: None,
        length_mm: None,
        quaternion_xyzw: Some([q.i, q.j, q.k, q.w]),
        vertices_mm: Some(vertices_mm),
        triangles: Some(triangles),
        motion: None,
    })
}

/// A `SolidPrimitive` placed at `placed` (m) as an armplan obstacle (mm).
fn primitive(
    p: &Owned<'_>,
    placed: &Isometry3<f64>,
    id: &str,
    warnings: &mut Vec<String>,
) -> Result<ObstacleSpec, FieldError> {
    p.object(&["type", "dimensions"])?;
    let ty = p.required("type")?;
    let kind = match ty.value {
        Value::String(s) => s.to_ascii_lowercase(),
        Value::Number(n) => match n.as_u64() {
            Some(1) => "box".into(),
            Some(2) => "sphere".into(),
            Some(3) => "cylinder".into(),
            Some(4) => "cone".into(),
            Some(5) => "prism".into(),
            _ => format!("{n}"),
        },
        _ => String::new(),
    };
    let dims_node = p.required("dimensions")?;
    let dims = dims_node.numbers()?;
    let expected = match kind.as_str() {
        "box" => 3,
        "sphere" => 1,
        "cylinder" | "cone" => 2,
        _ => {
            return Err(error(
                &ty.pointer,
                format!(
                    "`{}` is not a primitive armplan reads: box (1), sphere (2), cylinder (3) or \
                     cone (4)",
                    ty.value
                ),
            ));
        }
    };
    if dims.len() != expected {
        return Err(error(
            &dims_node.pointer,
            format!("a {kind} has {expected} dimensions, got {}", dims.len()),
        ));
    }
    for (k, d) in dims.iter().enumerate() {
        if !(*d > 0.0 && *d <= 1e4) {
            return Err(error(
                &format!("{}/{k}", dims_node.pointer),
                format!("must be above 0 and at most 10 km, got {d} m"),
            ));
        }
    }
    let c = placed.translation.vector * 1e3;
    let q = placed.rotation.quaternion();
    let mut spec = ObstacleSpec {
        center_mm: [c.x, c.y, c.z],
        shape: Some(kind.clone()),
        radius_mm: None,
        size_mm: None,
        length_mm: None,
        quaternion_xyzw: Some([q.i, q.j, q.k, q.w]),
        vertices_mm: None,
        triangles: None,
        motion: None,
    };
    match kind.as_str() {
        "box" => spec.size_mm = Some([dims[0] * 1e3, dims[1] * 1e3, dims[2] * 1e3]),
        "sphere" => {
            spec.radius_mm = Some(dims[0] * 1e3);
            spec.quaternion_xyzw = None;
        }
        _ => {
            if kind == "cone" {
                warnings.push(format!(
                    "object `{id}`: a cone is checked as the cylinder that holds it"
                ));
                spec.shape = Some("cylinder".into());
            }
            spec.length_mm = Some(dims[0] * 1e3);
            spec.radius_mm = Some(dims[1] * 1e3);
        }
    }
    Ok(spec)
}

/// `robot`'s self-collision matrix with the pairs of its links that the scene's allowed
/// collision matrix `acm` allows left out.
fn scene_matrix(
    robot: &Robot,
    acm: &Owned<'_>,
    objects: &[String],
    warnings: &mut Vec<String>,
) -> Result<crate::robot::self_collision::Matrix, FieldError> {
    acm.object(&[
        "entry_names",
        "entry_values",
        "default_entry_names",
        "default_entry_values",
    ])?;
    let names = acm.entry_strings("entry_names")?;
    let rows = acm.entries("entry_values")?;
    if rows.len() != names.len() {
        return Err(error(
            &format!("{}/entry_values", acm.pointer),
            format!("has {} rows for {} entry names", rows.len(), names.len()),
        ));
    }
    let link = |name: &str| robot.links.iter().position(|l| l.name == name);
    let mut allowed = Vec::new();
    let mut object_pairs = Vec::new();
    for (i, row) in rows.iter().enumerate() {
        // A ROS `AllowedCollisionEntry` is `{enabled: [...]}`; MotionBenchMaker writes the list.
        let values = match row.value {
            Value::Object(_) => {
                row.object(&["enabled"])?;
                row.required("enabled")?
            }
            _ => row.clone(),
        };
        let flags = values.array()?;
        if flags.len() != names.len() {
            return Err(error(
                &values.pointer,
                format!(
                    "has {} entries for {} entry names",
                    flags.len(),
                    names.len()
                ),
            ));
        }
        for (j, f) in flags.iter().enumerate() {
            let Some(on) = f.value.as_bool() else {
                return Err(error(&f.pointer, "must be true or false"));
            };
            if !on || j <= i {
                continue;
            }
            match (link(names[i]), link(names[j])) {
                (Some(a), Some(b)) => allowed.push((a.min(b), a.max(b))),
                (Some(_), None) | (None, Some(_)) => {
                    let other = if link(names[i]).is_some() {
                        names[j]
                    } else {
                        names[i]
                    };
                    if objects.iter().any(|o| o == other) {
                        object_pairs.push(format!("{}–{}", names[i], names[j]));
                    }
                }
                (None, None) => {}
            }
        }
    }
    // Defaults: a link allowed with everything.
    if let (Some(n), Some(v)) = (
        acm.get("default_entry_names"),
        acm.get("default_entry_values"),
    ) {
        let n = n.strings()?;
        let flags = v.array()?;
        if flags.len() != n.len() {
            return Err(error(
                &v.pointer,
                format!("has {} entries for {} names", flags.len(), n.len()),
            ));
        }
        for (name, f) in n.iter().zip(&flags) {
            let Some(on) = f.value.as_bool() else {
                return Err(error(&f.pointer, "must be true or false"));
            };
            if let (true, Some(a)) = (on, link(name)) {
                for b in 0..robot.links.len() {
                    if b != a {
                        allowed.push((a.min(b), a.max(b)));
                    }
                }
            }
        }
    }
    if !object_pairs.is_empty() {
        warnings.push(format!(
            "allowed_collision_matrix allows {} link–object pairs ({}{}): armplan still keeps \
             every link clear of every object",
            object_pairs.len(),
            object_pairs[..object_pairs.len().min(3)].join(", "),
            if object_pairs.len() > 3 { ", ..." } else { "" }
        ));
    }
    Ok(robot.self_collision.allowing(&allowed))
}

/// Reads a `RobotState`'s joint positions of the chain into `q` (other joints ignored).
fn joint_state(
    state: &Owned<'_>,
    robot: &Robot,
    q: &mut [Option<f64>],
    pointers: &mut [String],
) -> Result<(), FieldError> {
    state.object(ROBOT_STATE_FIELDS)?;
    if let Some(a) = state.get("attached_collision_objects")
        && !a.array()?.is_empty()
    {
        return Err(error(
            &a.pointer,
            "attached objects are not supported: add the tool to the robot's URDF",
        ));
    }
    // A multi-DOF joint (SRDF's `virtual_joint` between the world and the robot) is accepted
    // at the identity: the robot's root is the planning frame.
    if let Some(m) = state.get("multi_dof_joint_state") {
        m.object(&["header", "joint_names", "transforms", "twist", "wrench"])?;
        if let Some(ts) = m.get("transforms") {
            for t in ts.array()? {
                if !is_identity(&t)? {
                    return Err(error(
                        &t.pointer,
                        "a multi-DOF joint away from the identity is not supported: the robot's \
                         root is the planning frame",
                    ));
                }
            }
        }
    }
    let Some(js) = state.get("joint_state") else {
        return Ok(());
    };
    js.object(JOINT_STATE_FIELDS)?;
    let names = js.entry_strings("name")?;
    let positions = js.entries("position")?;
    if positions.len() != names.len() {
        return Err(error(
            &format!("{}/position", js.pointer),
            format!(
                "has {} positions for {} names",
                positions.len(),
                names.len()
            ),
        ));
    }
    for (name, p) in names.iter().zip(&positions) {
        if let Some(j) = robot.joints.iter().position(|joint| joint.name == *name) {
            q[j] = Some(p.number()?);
            pointers[j] = p.pointer.clone();
        }
    }
    Ok(())
}

/// The request's planning group: empty (the robot's chain) or a group of its SRDF whose
/// chain ends on the robot's TCP body.
fn group(request: &Owned<'_>, robot: &Robot) -> Result<String, FieldError> {
    let Some(g) = request.get("group_name") else {
        return Ok(String::new());
    };
    let name = g.string()?;
    if name.is_empty() {
        return Ok(String::new());
    }
    if robot.planning_groups.is_empty() {
        return Ok(name.to_owned());
    }
    match robot.planning_groups.iter().find(|p| p.name == name) {
        Some(p) if robot.plans_group(p) => Ok(name.to_owned()),
        Some(p) => Err(error(
            &g.pointer,
            format!(
                "group `{name}` is the chain `{}` → `{}`; this robot plans the chain to `{}`",
                p.base_link, p.tip_link, robot.links[robot.tcp_link].name
            ),
        )),
        None => Err(error(
            &g.pointer,
            format!(
                "`{name}` is not a planning group of the robot's SRDF: {}",
                robot
                    .planning_groups
                    .iter()
                    .map(|p| p.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        )),
    }
}

enum Goal {
    Joints(Joints),
    Pose(PoseSpec),
}

/// The request's one goal.
fn goal(request: &Owned<'_>, robot: &Robot, start: &Joints) -> Result<Goal, FieldError> {
    let list = request.required("goal_constraints")?;
    let goals = list.array()?;
    let c = match goals.as_slice() {
        [one] => one,
        [] => return Err(error(&list.pointer, "gives no goal: give one Constraints")),
        _ => {
            return Err(error(
                &list.pointer,
                format!(
                    "gives {} alternative goals: armplan plans to one (send one request per goal)",
                    goals.len()
                ),
            ));
        }
    };
    c.object(CONSTRAINTS_FIELDS)?;
    let listed = |key: &str| -> Result<Vec<Owned<'_>>, FieldError> {
        match c.get(key) {
            Some(v) => v.array(),
            None => Ok(Vec::new()),
        }
    };
    let joints = listed("joint_constraints")?;
    let positions = listed("position_constraints")?;
    let orientations = listed("orientation_constraints")?;
    if !listed("visibility_constraints")?.is_empty() {
        return Err(error(
            &format!("{}/visibility_constraints", c.pointer),
            "visibility constraints are not supported",
        ));
    }
    match (
        joints.is_empty(),
        positions.is_empty(),
        orientations.is_empty(),
    ) {
        (false, true, true) => {
            let mut q = *start;
            let mut seen = vec![false; robot.dof()];
            for jc in &joints {
                jc.object(&[
                    "joint_name",
                    "position",
                    "tolerance_above",
                    "tolerance_below",
                    "weight",
                ])?;
                let name_node = jc.required("joint_name")?;
                let name = name_node.string()?;
                let Some(j) = robot.joints.iter().position(|joint| joint.name == name) else {
                    return Err(error(
                        &name_node.pointer,
                        format!(
                            "`{name}` is not a joint of the planning chain of `{}`: {}",
                            robot.name,
                            robot
                                .joints
                                .iter()
                                .map(|j| j.name.as_str())
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    ));
                };
                if seen[j] {
                    return Err(error(
                        &name_node.pointer,
                        format!("`{name}` is constrained twice"),
                    ));
                }
                seen[j] = true;
                q[j] = jc.required("position")?.number()?;
            }
            Ok(Goal::Joints(q))
        }
        (true, false, false) if positions.len() == 1 && orientations.len() == 1 => {
            let tcp = &robot.links[robot.tcp_link].name;
            let p = &positions[0];
            p.object(&[
                "header",
                "link_name",
                "target_point_offset",
                "constraint_region",
                "weight",
            ])?;
            tcp_link(p, tcp)?;
            if let Some(off) = p.get("target_point_offset")
                && off.components(["x", "y", "z"])?.iter().any(|v| *v != 0.0)
            {
                return Err(error(
                    &off.pointer,
                    "an offset from the TCP is not supported: set the TCP in the robot's side file",
                ));
            }
            let region = p.required("constraint_region")?;
            region.object(&["primitives", "primitive_poses", "meshes", "mesh_poses"])?;
            let poses = region.required("primitive_poses")?;
            let first = poses
                .array()?
                .into_iter()
                .next()
                .ok_or_else(|| error(&poses.pointer, "gives no pose for the goal position"))?;
            let at = pose(&first)?.translation.vector * 1e3;
            let o = &orientations[0];
            o.object(&[
                "header",
                "orientation",
                "link_name",
                "absolute_x_axis_tolerance",
                "absolute_y_axis_tolerance",
                "absolute_z_axis_tolerance",
                "parameterization",
                "weight",
            ])?;
            tcp_link(o, tcp)?;
            let q = o
                .required("orientation")?
                .components(["x", "y", "z", "w"])?;
            Ok(Goal::Pose(PoseSpec {
                position_mm: [at.x, at.y, at.z],
                quaternion_xyzw: q,
            }))
        }
        _ => Err(error(
            &c.pointer,
            "give joint_constraints, or one position_constraints with one \
             orientation_constraints (a pose goal)",
        )),
    }
}

/// A constraint's `link_name` must be the TCP link (or absent).
fn tcp_link(c: &Owned<'_>, tcp: &str) -> Result<(), FieldError> {
    if let Some(l) = c.get("link_name") {
        let name = l.string()?;
        if !name.is_empty() && name != tcp {
            return Err(error(
                &l.pointer,
                format!("`{name}` is not the robot's TCP link `{tcp}`"),
            ));
        }
    }
    Ok(())
}

/// A JSON value from a YAML text (MotionBenchMaker's files); the error names the line.
///
/// # Errors
/// The text is not YAML, or has values JSON cannot hold.
pub fn yaml_to_json(text: &str) -> Result<Value, String> {
    serde_norway::from_str::<Value>(text).map_err(|e| e.to_string())
}

/// The body of [`read`] from the two YAML files' values.
pub fn body(planning_scene: Value, motion_plan_request: Value) -> Value {
    json!({"planning_scene": planning_scene, "motion_plan_request": motion_plan_request})
}

/// A MoveIt file pair that cannot be planned: the message names the file and the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct FileError {
    pub message: String,
    /// MoveIt's code for it (`FAILURE` when a file cannot be read).
    pub moveit_error_code: i32,
}

/// A YAML (or JSON: YAML holds it) file's value.
///
/// # Errors
/// The file cannot be read or is not YAML; the message names it.
pub fn read_file(path: &std::path::Path) -> Result<Value, FileError> {
    let failed = |message: String| FileError {
        message,
        moveit_error_code: codes::FAILURE,
    };
    let text = std::fs::read_to_string(path)
        .map_err(|e| failed(format!("{}: cannot read: {e}", path.display())))?;
    yaml_to_json(&text).map_err(|e| failed(format!("{}: {e}", path.display())))
}

/// [`read_parts`] of a `PlanningScene` file and a `MotionPlanRequest` file (MotionBenchMaker's
/// `sceneN.yaml` and `requestN.yaml`); an error names the file and the field in it.
///
/// # Errors
/// As [`read_file`] and [`read_parts`].
pub fn read_files(
    scene: &std::path::Path,
    request: &std::path::Path,
    robot: &Arc<Robot>,
    limits: &Limits,
) -> Result<MoveItRequest, FileError> {
    let (s, r) = (read_file(scene)?, read_file(request)?);
    read_parts(
        &Owned::new(&s, "/planning_scene"),
        &Owned::new(&r, "/motion_plan_request"),
        robot,
        limits,
    )
    .map_err(|e| {
        let pointer = e.field.pointer();
        let (file, inner) = match pointer.strip_prefix("/planning_scene") {
            Some(rest) => (scene, rest),
            None => (
                request,
                pointer
                    .strip_prefix("/motion_plan_request")
                    .unwrap_or(&pointer),
            ),
        };
        FileError {
            message: format!(
                "{}: `{}`: {} (MoveIt error code {})",
                file.display(),
                if inner.is_empty() { "/" } else { inner },
                e.field.reason,
                e.moveit_error_code
            ),
            moveit_error_code: e.moveit_error_code,
        }
    })
}

/// `allowed_planning_time` 0 or absent on the command line: MoveIt's own default, 5 s.
pub const DEFAULT_BUDGET_MS: u64 = 5_000;

/// The limits of a MoveIt request read from files (the command line, `armplan bench --mbm`):
/// objects up to the reader's cap, budgets up to ten minutes.
pub const FILE_LIMITS: Limits = Limits {
    max_obstacles: reader::MAX_ENTRIES,
    default_time_budget_ms: DEFAULT_BUDGET_MS,
    max_time_budget_ms: 600_000,
};

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> Limits {
        Limits {
            max_obstacles: 100,
            default_time_budget_ms: 1000,
            max_time_budget_ms: 2000,
        }
    }

    fn request(goal: Value) -> Value {
        json!({
            "start_state": {"joint_state": {"name": ["J1", "J2", "J3", "J4", "J5", "J6"],
                                              "position": [0, 0, 0, 0, 0, 0]}},
            "goal_constraints": [goal],
            "allowed_planning_time": 60.0
        })
    }

    #[test]
    fn the_matrix_cones_pose_goals_and_the_budget_are_read_as_moveit_means_them() {
        let robot = Arc::new(Robot::bundled().expect("bundled"));
        let (a, b) = robot.self_collision.checked[0];
        let names = [
            robot.links[a].name.clone(),
            robot.links[b].name.clone(),
            "cup".into(),
        ];
        let scene = json!({
            "allowed_collision_matrix": {
                "entry_names": names,
                "entry_values": [[false, true, true], [true, false, false], [true, false, false]]
            },
            "world": {"collision_objects": [{"id": "cup",
                "primitives": [{"type": 4, "dimensions": [0.1, 0.05]}],
                "primitive_poses": [{"position": [0.5, 0.5, 0.5]}]}]}
        });
        let tcp = robot.tcp_pose(&Joints::from_fn(6, |j| [0.3, 0.2, 0.1, 0.0, 0.4, 0.0][j]));
        let (p, q) = (tcp.translation.vector, tcp.rotation.quaternion());
        let goal = json!({
            "position_constraints": [{"link_name": robot.links[robot.tcp_link].name,
                "constraint_region": {"primitive_poses": [{"position": [p.x, p.y, p.z]}]}}],
            "orientation_constraints": [{"orientation": [q.i, q.j, q.k, q.w]}]
        });
        let body = json!({"planning_scene": scene, "motion_plan_request": request(goal)});
        let read = read(&body, &robot, &limits()).expect("reads");
        let matrix = &read.request.robot.as_ref().expect("robot").self_collision;
        assert!(
            !matrix.checked.contains(&(a, b)),
            "the scene allows the pair"
        );
        assert_eq!(matrix.checked.len() + 1, robot.self_collision.checked.len());
        // The link–object allowance is said, not applied; the cone is its cylinder.
        assert!(
            read.warnings.iter().any(|w| w.contains("link–object")),
            "{:?}",
            read.warnings
        );
        assert!(
            read.warnings.iter().any(|w| w.contains("cone")),
            "{:?}",
            read.warnings
        );
        assert_eq!(read.request.problem.scene.obstacles.len(), 1);
        // A pose goal: the position and the orientation, planned by the TCP planners' default.
        assert!((read.request.problem.goal.coords - p).norm() < 1e-9);
        let kept = read
            .request
            .arm
            .goal_orientation
            .expect("the goal's orientation");
        assert!(kept.angle_to(&tcp.rotation) < 1e-9);
        assert!(read.request.arm.goal_joints_rad.is_none());
        // 60 s asked, 2 s allowed: capped and said.
        assert_eq!(read.budget_ms, Some(2000));
        assert!(
            read.warnings
                .iter()
                .any(|w| w.contains("allowed_planning_time"))
        );
        // Two goals are refused by name.
        let mut two = body.clone();
        two["motion_plan_request"]["goal_constraints"] = json!([{}, {}]);
        let e = super::read(&two, &robot, &limits()).expect_err("two goals");
        assert_eq!(e.field.pointer(), "/motion_plan_request/goal_constraints");
    }
}
