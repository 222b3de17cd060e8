//! From a TCP plan to an arm plan: the start configuration (the tool pointing as at the robot's
//! home pose, down for the bundled arm), the joint path (warm-started IK with the joint-jump
//! guard), its timing (static plans: time-optimal within the joint limits, rest to rest;
//! dynamic plans keep the local planner's timing and must stay within the joint limits) and the
//! whole-arm check of every pose against every obstacle at the time it is reached, with the
//! minimum clearance per link.
//!
//! A link that collides is a failure naming the link, the obstacle and the time
//! ([`ArmError::Collision`]); the arm-motion pipeline ([`crate::motion`]) then re-plans with the
//! links taken into account ([`super::distal`]) or plans in joint space, and fails only if that
//! fails too.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use super::collision::{ArmClearance, ArmShapes, Nearest, PREDICTION_M, SelfClearance};
use super::ik::{IkError, IkFailure, IkOptions};
use super::spline::Spline;
use super::timing::{self, JointLimits, JointTrajectory};
use super::trajectory::{self, PathError, PathOptions};
use super::{DOF, Robot};
use crate::geometry::Scene;
use crate::plan::{Code, Plan, PlanContext, Reason, Stage};

/// How an arm plan is made and checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmOptions {
    /// Whole-arm clearance (m) every trajectory point must keep from every obstacle and the
    /// floor; between trajectory points the arm must be contact-free (certified, see
    /// [`arm_plan`]). The re-plan with the distal links inflates the obstacles by it.
    pub safety_margin_m: f64,
    /// The tool orientation kept along the path (base frame); `None`: the orientation at the
    /// start joints if given, else the robot's home orientation (pointing down for the bundled
    /// arm).
    pub orientation: Option<UnitQuaternion<f64>>,
    /// The arm's start configuration; `None`: solved by IK from the home configuration.
    pub start_joints_rad: Option<[f64; DOF]>,
    /// Whether the joint-space fallback may make the plan when the requested planner's cannot
    /// be used ([`crate::motion::fallback`]); it holds the tool orientation at the start and
    /// the goal only. Default `true`; `false` when the orientation must hold all the way.
    pub fallback: bool,
    /// Fractions (0 < f ≤ 1, MoveIt's convention) of the joint velocity and acceleration
    /// limits the trajectory may use ([`ArmOptions::limits`]); the local planner's TCP speed
    /// and acceleration follow them ([`crate::motion::arm_agent`]). Default 1.
    pub velocity_scaling: f64,
    pub acceleration_scaling: f64,
}

impl Default for ArmOptions {
    fn default() -> Self {
        Self {
            safety_margin_m: 0.0,
            orientation: None,
            start_joints_rad: None,
            fallback: true,
            velocity_scaling: 1.0,
            acceleration_scaling: 1.0,
        }
    }
}

impl ArmOptions {
    /// The joint limits the trajectory is timed and checked by: the robot's
    /// ([`joint_limits`]) times the scaling factors.
    pub fn limits(&self, robot: &Robot) -> JointLimits {
        let l = joint_limits(robot);
        JointLimits {
            velocity_rad_s: l.velocity_rad_s.map(|v| v * self.velocity_scaling),
            acceleration_rad_s2: l.acceleration_rad_s2.map(|a| a * self.acceleration_scaling),
        }
    }
}

/// Bisection depth of the continuous check between two trajectory points (a segment is split
/// into at most 2¹² pieces before the check gives up and reports the bound as a collision).
const SWEEP_DEPTH: u32 = 12;

/// A checked arm plan.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmPlan {
    pub trajectory: JointTrajectory,
    /// The smallest whole-arm clearance over the trajectory.
    pub min_clearance: ArmClearance,
    /// The smallest clearance of each link over the trajectory (index: link).
    pub per_link: Vec<ArmClearance>,
    /// Whether the TCP plan had to be redone with the distal links taken into account (or
    /// slowed down for the joint limits).
    pub replanned: bool,
    /// Set by the arm-motion pipeline when the requested planner's plan could not be used and
    /// the joint-space fallback made this one ([`crate::motion::Fallback`]).
    pub fallback: Option<crate::motion::Fallback>,
    /// The motion itself: the joint spline through the trajectory's points (what a controller
    /// replays between them).
    pub motion: Spline,
}

/// Most points a resampled trajectory may have.
pub const MAX_RESAMPLED_POINTS: usize = 1_000_000;

impl ArmPlan {
    /// The trajectory resampled uniformly every `period_s` from the start, plus the final
    /// point, from the same interpolation: positions, velocities and accelerations of the
    /// spline, the TCP by forward kinematics and the whole-arm clearance at each time. The
    /// period is clamped so that there are at most [`MAX_RESAMPLED_POINTS`] points.
    pub fn resampled(&self, robot: &Robot, scene: &Scene, period_s: f64) -> JointTrajectory {
        let times = self.motion.times();
        let (t0, t1) = (
            times.first().copied().unwrap_or(0.0),
            times.last().copied().unwrap_or(0.0),
        );
        let span = t1 - t0;
        let period = period_s.max(span / MAX_RESAMPLED_POINTS as f64).max(1e-9);
        let steps = (span / period).floor() as usize;
        let mut t: Vec<f64> = (0..=steps).map(|k| t0 + k as f64 * period).collect();
        if t.last()
            .is_none_or(|last| t1 - last > 1e-9 * period.max(1.0))
        {
            t.push(t1);
        } else if let Some(last) = t.last_mut() {
            *last = t1;
        }
        let shapes = ArmShapes::new(robot);
        let mut scratch = ArmShapes::scratch(robot);
        let states: Vec<_> = t.iter().map(|ti| self.motion.at(*ti)).collect();
        JointTrajectory {
            joint_names: self.trajectory.joint_names.clone(),
            positions_rad: states.iter().map(|s| s.q).collect(),
            velocities_rad_s: states.iter().map(|s| s.v).collect(),
            accelerations_rad_s2: states.iter().map(|s| s.a).collect(),
            tcp_m: states
                .iter()
                .map(|s| Point3::from(robot.tcp_pose(&s.q).translation.vector))
                .collect(),
            clearance_m: states
                .iter()
                .zip(&t)
                .map(|(s, ti)| {
                    shapes
                        .clearances(robot, &s.q, scene, *ti, &mut scratch)
                        .distance_m
                })
                .collect(),
            t_s: t,
        }
    }
}

/// Why a TCP plan did not become an arm plan.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ArmError {
    #[error("no IK solution for the start: {0}")]
    Start(IkError),
    #[error(
        "the start joints do not reach the start pose ({position_m:.2e} m, {orientation_rad:.2e} rad off)"
    )]
    StartMismatch {
        position_m: f64,
        orientation_rad: f64,
    },
    #[error("no IK solution for the goal: {0}")]
    Goal(IkError),
    #[error(
        "at the goal, link {link} reaches {nearest} (clearance {clearance_m:.4} m, safety margin {margin_m:.4} m)"
    )]
    GoalCollision {
        link: String,
        nearest: String,
        clearance_m: f64,
        margin_m: f64,
    },
    #[error(transparent)]
    Path(#[from] PathError),
    #[error(
        "the timed plan exceeds the joint limits (velocity {velocity_ratio:.2}×, acceleration {acceleration_ratio:.2}× the limit)"
    )]
    JointLimits {
        velocity_ratio: f64,
        acceleration_ratio: f64,
    },
    #[error(
        "link {link} reaches {nearest} at t = {t_s:.2} s (clearance {clearance_m:.4} m, safety margin {margin_m:.4} m)"
    )]
    Collision {
        link: String,
        nearest: String,
        t_s: f64,
        clearance_m: f64,
        margin_m: f64,
        /// Where it happens, for the re-plan: the link's index, the obstacle's (`None`: the
        /// floor) and the joint positions.
        link_index: usize,
        obstacle: Option<usize>,
        q_rad: Box<[f64; DOF]>,
    },
    #[error(
        "joint {joint} would leave its position limits by {excess_rad:.2e} rad between trajectory points"
    )]
    PositionLimits { joint: String, excess_rad: f64 },
    #[error(
        "links {link_a} and {link_b} collide with each other at t = {t_s:.2} s (distance {distance_m:.4} m, self margin {margin_m:.4} m)"
    )]
    SelfCollision {
        link_a: String,
        link_b: String,
        t_s: f64,
        distance_m: f64,
        margin_m: f64,
        /// At the goal pose (checked before planning), not along the motion.
        at_goal: bool,
        /// For the re-plan: the links' indices and the joint positions.
        link_a_index: usize,
        link_b_index: usize,
        q_rad: Box<[f64; DOF]>,
    },
    /// The deadline passed (or the plan was cancelled) during the arm stages.
    #[error(transparent)]
    Stopped(crate::plan::PlanError),
    /// The joint-space fallback found no plan ([`crate::motion::fallback`]).
    #[error("no joint-space plan: {0}")]
    NoJointPath(String),
    #[error("{first}; re-planning with the links taken into account failed too: {replan}")]
    ReplanFailed {
        first: Box<ArmError>,
        replan: String,
    },
}

impl ArmError {
    /// Stable code (as [`crate::plan::PlanError::code`]).
    pub fn code(&self) -> Code {
        match self {
            ArmError::Start(_) | ArmError::Path(PathError::NoIkSolution { .. }) => {
                Code::NoIkSolution
            }
            ArmError::Goal(IkError::Unreachable { .. }) => Code::GoalUnreachable,
            ArmError::Goal(IkError::NotConverged { cause, .. })
                if **cause == IkFailure::PositionOutOfReach =>
            {
                Code::GoalUnreachable
            }
            ArmError::Goal(_) => Code::NoIkSolution,
            ArmError::GoalCollision { .. } => Code::GoalInCollision,
            ArmError::StartMismatch { .. } => Code::InvalidRequest,
            // At t = 0 the arm is at its start pose.
            ArmError::Collision { t_s, .. } if *t_s <= 0.0 => Code::StartInCollision,
            ArmError::SelfCollision { at_goal: true, .. } => Code::GoalInCollision,
            ArmError::SelfCollision { t_s, .. } if *t_s <= 0.0 => Code::StartInCollision,
            ArmError::Stopped(e) => e.code(),
            _ => Code::PlanningFailed,
        }
    }

    /// Finer reason.
    pub fn reason(&self) -> Reason {
        match self {
            ArmError::Start(_) | ArmError::Goal(_) => Reason::NoIkSolution,
            ArmError::StartMismatch { .. } => Reason::StartMismatch,
            ArmError::GoalCollision { .. } => Reason::GoalInCollision,
            ArmError::Path(PathError::NoIkSolution { .. }) => Reason::NoIkSolution,
            ArmError::Path(PathError::JointJump { .. }) => Reason::JointJump,
            ArmError::JointLimits { .. } | ArmError::PositionLimits { .. } => Reason::JointLimits,
            ArmError::Collision { .. } => Reason::ArmCollision,
            ArmError::SelfCollision { .. } => Reason::SelfCollision,
            ArmError::ReplanFailed { first, .. } => first.reason(),
            ArmError::NoJointPath(_) => Reason::NoJointPath,
            ArmError::Stopped(e) | ArmError::Path(PathError::Stopped(e)) => e.reason(),
        }
    }
}

/// The start configuration and kept tool orientation for a TCP starting at `start`
/// ([`ArmOptions`]).
pub fn start_configuration(
    robot: &Robot,
    start: &Point3<f64>,
    options: &ArmOptions,
) -> Result<([f64; DOF], UnitQuaternion<f64>), ArmError> {
    let home = robot.home();
    if let Some(q) = options.start_joints_rad {
        let pose = robot.tcp_pose(&q);
        let orientation = options.orientation.unwrap_or(pose.rotation);
        let off_m = (pose.translation.vector - start.coords).norm();
        let turned_rad = (pose.rotation.inverse() * orientation).angle();
        // Within twice the IK's own tolerances: joints solved for the start (the pipeline
        // passes its own on) match, a different pose does not.
        let ik = IkOptions::default();
        if off_m > 2.0 * ik.tolerance_m || turned_rad > 2.0 * ik.tolerance_rad {
            return Err(ArmError::StartMismatch {
                position_m: off_m,
                orientation_rad: turned_rad,
            });
        }
        return Ok((q, orientation));
    }
    let orientation = options
        .orientation
        .unwrap_or(robot.tcp_pose(&home).rotation);
    let q0 = robot
        .solve_ik(
            &Isometry3::from_parts(Translation3::from(start.coords), orientation),
            &home,
            &IkOptions::default(),
        )
        .map_err(ArmError::Start)?
        .q;
    Ok((q0, orientation))
}

/// How far inside the wrist's full stretch the TCP is kept (m): the last centimetres are an
/// elbow singularity where the IK converges slowly and joint speeds blow up.
pub const REACH_BACKOFF_M: f64 = 0.01;

/// The ball the TCP must stay in for the arm (at `q0` at the start) to reach it with the kept
/// orientation, or `None` when the robot's geometry does not make it one.
///
/// With the tool orientation fixed, the wrist centre (J5's frame origin, on J6's axis for a
/// spherical wrist) is rigid with the TCP: `w = p + o`. It cannot get farther than
/// [`Robot::wrist_reach_m`] from the shoulder `s` (J2's frame origin), which J1 does not move
/// when it lies on J1's axis. So `|p − (s − o)| ≤ wrist_reach − REACH_BACKOFF_M` — widened to
/// contain `start` and `goal` if they are (reachably) in the back-off band. The local planners
/// and the baselines keep every point they predict or sample in the workspace, so with this
/// ball they no longer drive the TCP to where the arm is stretched out or cannot follow.
pub fn reach(
    robot: &Robot,
    q0: &[f64; DOF],
    start: &Point3<f64>,
    goal: &Point3<f64>,
) -> Option<crate::geometry::Ball> {
    let mut frames = [Isometry3::identity(); super::MAX_FRAMES];
    let n = robot.frame_count().min(frames.len());
    robot.frames(q0, &mut frames[..n]);
    let (shoulder_frame, wrist_frame, base_frame) = (
        robot.joint_frame(1)?,
        robot.joint_frame(4)?,
        robot.joint_frame(0)?,
    );
    let on_axis = |p: &Vector3<f64>, frame: usize, axis: Vector3<f64>| {
        (p - frames[frame].translation.vector).cross(&axis).norm() < 1e-9
    };
    let shoulder = frames[shoulder_frame].translation.vector;
    let wrist = frames[wrist_frame].translation.vector;
    let last = robot.last_joint_frame();
    if !on_axis(
        &shoulder,
        base_frame,
        robot.joint_axis_world(0, &frames[..n])?,
    ) || !on_axis(&wrist, last, robot.last_joint_axis_world(&frames[..n]))
        || robot.wrist_reach_m <= REACH_BACKOFF_M
    {
        return None;
    }
    let tcp = frames[robot.links[robot.tcp_link].frame].translation.vector;
    let center = Point3::from(shoulder - (wrist - tcp));
    let radius_m = (robot.wrist_reach_m - REACH_BACKOFF_M)
        .max((start - center).norm() + 1e-9)
        .max((goal - center).norm() + 1e-9);
    Some(crate::geometry::Ball { center, radius_m })
}

/// The arm at the checked start and goal ([`check_endpoints`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Endpoints {
    pub start_rad: [f64; DOF],
    /// The goal's IK solution nearest the start configuration.
    pub goal_rad: [f64; DOF],
    /// The tool orientation kept.
    pub orientation: UnitQuaternion<f64>,
}

/// Before any planning: the arm at the start keeps the safety margin from every obstacle (at
/// t = 0) and the floor — else [`ArmError::Collision`] at t = 0 (`START_IN_COLLISION`) — and is
/// free of self-collision, as at the goal ([`ArmError::SelfCollision`]); the
/// goal can be reached with the kept tool orientation (IK with restarts from the start
/// configuration) — else [`ArmError::Goal`]; and the arm there keeps the margin from the static
/// obstacles — else [`ArmError::GoalCollision`] (`GOAL_IN_COLLISION`). The goal pose checked is
/// the IK solution nearest the start configuration, the branch a warm-started path follows.
pub fn check_endpoints(
    robot: &Robot,
    scene: &Scene,
    start: &Point3<f64>,
    goal: &Point3<f64>,
    options: &ArmOptions,
) -> Result<Endpoints, ArmError> {
    let (q0, orientation) = start_configuration(robot, start, options)?;
    let shapes = ArmShapes::new(robot);
    let mut scratch = ArmShapes::scratch(robot);
    let name = |c: &ArmClearance| match c.nearest {
        Nearest::Obstacle(j) => format!("obstacle {j}"),
        Nearest::Floor => "the floor".to_owned(),
    };
    let at_start = shapes.clearances(robot, &q0, scene, 0.0, &mut scratch);
    if !(at_start.distance_m >= options.safety_margin_m && at_start.distance_m > 0.0) {
        return Err(ArmError::Collision {
            link: robot.links[at_start.link].name.clone(),
            nearest: name(&at_start),
            t_s: 0.0,
            clearance_m: at_start.distance_m,
            margin_m: options.safety_margin_m,
            link_index: at_start.link,
            obstacle: match at_start.nearest {
                Nearest::Obstacle(j) => Some(j),
                Nearest::Floor => None,
            },
            q_rad: Box::new(q0),
        });
    }
    if let Some(s) = shapes.self_clearance(robot, &q0)
        && !self_clear(robot, &s)
    {
        return Err(self_collision(robot, &s, &q0, 0.0, false));
    }
    let qg = robot
        .solve_ik(
            &Isometry3::from_parts(Translation3::from(goal.coords), orientation),
            &q0,
            &IkOptions::default(),
        )
        .map_err(ArmError::Goal)?
        .q;
    if let Some(s) = shapes.self_clearance(robot, &qg)
        && !self_clear(robot, &s)
    {
        return Err(self_collision(robot, &s, &qg, 0.0, true));
    }
    // Only the static obstacles: a moving one may pass the goal pose before or after.
    let fixed = scene.static_only();
    let at_goal = shapes.clearances(robot, &qg, &fixed, 0.0, &mut scratch);
    if !(at_goal.distance_m >= options.safety_margin_m && at_goal.distance_m > 0.0) {
        // Index into the full scene's obstacles.
        let nearest = match at_goal.nearest {
            Nearest::Obstacle(j) => {
                let full = scene
                    .obstacles
                    .iter()
                    .enumerate()
                    .filter(|(_, o)| o.is_static());
                full.map(|(i, _)| i)
                    .nth(j)
                    .map_or_else(|| "an obstacle".to_owned(), |i| format!("obstacle {i}"))
            }
            Nearest::Floor => "the floor".to_owned(),
        };
        return Err(ArmError::GoalCollision {
            link: robot.links[at_goal.link].name.clone(),
            nearest,
            clearance_m: at_goal.distance_m,
            margin_m: options.safety_margin_m,
        });
    }
    Ok(Endpoints {
        start_rad: q0,
        goal_rad: qg,
        orientation,
    })
}

/// The robot's joint limits for timing (velocity from the URDF, acceleration from the side
/// file, else the visible default of [`Robot::acceleration_limit`]).
pub fn joint_limits(robot: &Robot) -> JointLimits {
    JointLimits {
        velocity_rad_s: std::array::from_fn(|j| robot.joints[j].velocity_rad_s),
        acceleration_rad_s2: std::array::from_fn(|j| robot.acceleration_limit(j).0),
    }
}

/// Turns `plan` (TCP positions in the base frame, SI) into a checked arm plan. `scene` has the
/// obstacles' true radii (the links have their own shapes).
///
/// Every trajectory point keeps `options.safety_margin_m` from every obstacle (at the time the
/// point is reached) and the floor, and the motion between two points — joint-space linear,
/// obstacles moving — is certified contact-free by [`Sweep::certify`]; the first violation is
/// an [`ArmError::Collision`].
///
/// # Errors
/// [`ArmError`], naming the waypoint, joint, link, obstacle or time.
pub fn arm_plan(
    robot: &Robot,
    scene: &Scene,
    plan: &Plan,
    options: &ArmOptions,
) -> Result<ArmPlan, ArmError> {
    arm_plan_within(robot, scene, plan, options, &PlanContext::default())
}

/// [`arm_plan`] within `ctx`'s deadline and cancel flag, checked at every waypoint of the IK,
/// after the timing and at every point and interval of the whole-arm check
/// ([`ArmError::Stopped`] naming the stage).
///
/// # Errors
/// As [`arm_plan`], and [`ArmError::Stopped`].
pub fn arm_plan_within(
    robot: &Robot,
    scene: &Scene,
    plan: &Plan,
    options: &ArmOptions,
    ctx: &PlanContext,
) -> Result<ArmPlan, ArmError> {
    let stopped = |e: PathError| match e {
        PathError::Stopped(p) => ArmError::Stopped(p),
        e => ArmError::Path(e),
    };
    ctx.check_at(Stage::Ik).map_err(ArmError::Stopped)?;
    let start = plan.path.first().copied().unwrap_or_default();
    let (q0, orientation) = start_configuration(robot, &start, options)?;
    let limits = options.limits(robot);
    let dynamic = plan.times_s.is_some();
    let (path, t) = match &plan.times_s {
        Some(times) => {
            let jp = trajectory::to_joint_path_within(
                robot,
                &plan.path,
                times,
                &orientation,
                q0,
                &PathOptions::default(),
                ctx,
            )
            .map_err(stopped)?;
            let t = jp.t_s.clone();
            (jp, t)
        }
        None => {
            let zeros = vec![0.0; plan.path.len()];
            let jp = trajectory::to_joint_path_within(
                robot,
                &plan.path,
                &zeros,
                &orientation,
                q0,
                &PathOptions::default(),
                ctx,
            )
            .map_err(stopped)?;
            ctx.check_at(Stage::Timing).map_err(ArmError::Stopped)?;
            // Limits are validated when the robot loads, so timing cannot fail here.
            let t = timing::time_optimal(&jp.q, &limits).unwrap_or(zeros);
            (jp, t)
        }
    };
    checked_motion(robot, scene, &path.q, &t, &path.tcp, dynamic, options, ctx)
}

/// The checked arm plan of a joint path `q` at times `t` (TCP positions `tcp`): the joint
/// spline through them, within the joint limits — a `dynamic` plan keeps its times and fails
/// with [`ArmError::JointLimits`] beyond them, a static one is stretched uniformly into them —
/// and the whole-arm check of [`arm_plan`] on every point and between them.
///
/// # Errors
/// [`ArmError::JointLimits`], [`ArmError::PositionLimits`], [`ArmError::Collision`],
/// [`ArmError::SelfCollision`], [`ArmError::Stopped`].
#[allow(clippy::too_many_arguments)]
pub fn checked_motion(
    robot: &Robot,
    scene: &Scene,
    q: &[[f64; DOF]],
    t: &[f64],
    tcp: &[Point3<f64>],
    dynamic: bool,
    options: &ArmOptions,
    ctx: &PlanContext,
) -> Result<ArmPlan, ArmError> {
    let limits = options.limits(robot);
    let q0 = q.first().copied().unwrap_or_else(|| robot.home());
    // Strictly increasing times: a point at its predecessor's time is the same pose again
    // (a zero-length step of the path) and is dropped — never a velocity step.
    let mut q_pts = Vec::with_capacity(q.len());
    let mut t_pts = Vec::with_capacity(q.len());
    let mut tcp_pts = Vec::with_capacity(q.len());
    for ((q, t), p) in q.iter().zip(t).zip(tcp) {
        if t_pts.last().is_some_and(|last: &f64| *t <= *last) {
            continue;
        }
        q_pts.push(*q);
        t_pts.push(*t);
        tcp_pts.push(*p);
    }
    // The interpolation a controller replays (`spline`): its limits hold over the whole motion.
    let mut motion = Spline::through(&q_pts, &t_pts);
    let (velocity_ratio, acceleration_ratio) =
        motion.limit_ratios(&limits.velocity_rad_s, &limits.acceleration_rad_s2);
    if velocity_ratio > 1.0 || acceleration_ratio > 1.0 {
        if dynamic {
            // The local planner's timing is kept: the runner re-plans slower.
            return Err(ArmError::JointLimits {
                velocity_ratio,
                acceleration_ratio,
            });
        }
        // A static plan is stretched uniformly into the limits (a little: the time-optimal
        // timing is within them for its finite differences).
        motion = motion.slowed(velocity_ratio.max(acceleration_ratio.sqrt()) * (1.0 + 1e-9));
    }
    let t_pts = motion.times().to_vec();
    let lower = std::array::from_fn(|j| robot.joints[j].lower_rad);
    let upper = std::array::from_fn(|j| robot.joints[j].upper_rad);
    let (excess_rad, joint) = motion.position_excess(&lower, &upper);
    if excess_rad > 1e-9 {
        return Err(ArmError::PositionLimits {
            joint: robot.joints[joint].name.clone(),
            excess_rad,
        });
    }
    let path_q = q_pts;
    let t = t_pts;
    let shapes = ArmShapes::new(robot);
    let mut scratch = ArmShapes::scratch(robot);
    let mut per_link = ArmShapes::scratch(robot);
    let mut clearance = Vec::with_capacity(path_q.len());
    let mut sampled = Vec::with_capacity(path_q.len());
    let mut worst: Option<(ArmClearance, f64, [f64; DOF])> = None;
    ctx.check_at(Stage::Timing).map_err(ArmError::Stopped)?;
    for (q, t_s) in path_q.iter().zip(&t) {
        ctx.check_at(Stage::ArmCheck).map_err(ArmError::Stopped)?;
        let c = shapes.clearances(robot, q, scene, *t_s, &mut scratch);
        for (best, now) in per_link.iter_mut().zip(&scratch) {
            if now.distance_m < best.distance_m {
                *best = *now;
            }
        }
        if worst.is_none_or(|(w, _, _)| c.distance_m < w.distance_m) {
            worst = Some((c, *t_s, *q));
        }
        let own = shapes.self_clearance(robot, q);
        if let Some(s) = own
            && !self_clear(robot, &s)
        {
            return Err(self_collision(robot, &s, q, *t_s, false));
        }
        clearance.push(c.distance_m);
        sampled.push((c, own.map_or(PREDICTION_M, |s| s.distance_m)));
    }
    let collision =
        |c: ArmClearance, t_s: f64, q: [f64; DOF]| collision_error(robot, options, c, t_s, q);
    let (min_clearance, at, at_q) = worst.unwrap_or((scratch[0], 0.0, q0));
    if !(min_clearance.distance_m >= options.safety_margin_m && min_clearance.distance_m > 0.0) {
        return Err(collision(min_clearance, at, at_q));
    }
    // Between trajectory points: certified contact-free (module docs of `Sweep`).
    let sweep = Sweep {
        robot,
        shapes: &shapes,
        scene,
        motion: &motion,
        margin_m: options.safety_margin_m,
        obstacle_speed_m_s: scene
            .obstacles
            .iter()
            .map(|o| o.motion.max_speed_m_s())
            .fold(0.0, f64::max),
    };
    let mut continuous = min_clearance;
    for i in 1..path_q.len() {
        ctx.check_at(Stage::ArmCheck).map_err(ArmError::Stopped)?;
        let pose = |k: usize| Pose {
            q: path_q[k],
            t_s: t[k],
            clearance: sampled[k].0,
            self_m: sampled[k].1,
        };
        sweep
            .certify(
                &pose(i - 1),
                &pose(i),
                SWEEP_DEPTH,
                &mut scratch,
                &mut continuous,
            )
            .map_err(|hit| match hit {
                Hit::Environment(c, t_s, q) => collision(c, t_s, q),
                Hit::SelfPair(s, t_s, q) => self_collision(robot, &s, &q, t_s, false),
            })?;
    }
    Ok(ArmPlan {
        trajectory: JointTrajectory::from_spline(
            robot.joints.iter().map(|j| j.name.clone()).collect(),
            &motion,
            tcp_pts,
            clearance,
        ),
        min_clearance: continuous,
        per_link,
        replanned: false,
        fallback: None,
        motion,
    })
}

/// Whether a self-clearance keeps the robot's self margin (and is contact-free).
fn self_clear(robot: &Robot, s: &SelfClearance) -> bool {
    s.distance_m > 0.0 && s.distance_m >= robot.self_margin_m
}

fn self_collision(
    robot: &Robot,
    s: &SelfClearance,
    q: &[f64; DOF],
    t_s: f64,
    at_goal: bool,
) -> ArmError {
    ArmError::SelfCollision {
        link_a_index: s.link_a,
        link_b_index: s.link_b,
        q_rad: Box::new(*q),
        link_a: robot.links[s.link_a].name.clone(),
        link_b: robot.links[s.link_b].name.clone(),
        t_s,
        distance_m: s.distance_m,
        margin_m: robot.self_margin_m,
        at_goal,
    }
}

fn collision_error(
    robot: &Robot,
    options: &ArmOptions,
    c: ArmClearance,
    t_s: f64,
    q: [f64; DOF],
) -> ArmError {
    ArmError::Collision {
        link: robot.links[c.link].name.clone(),
        nearest: match c.nearest {
            Nearest::Obstacle(j) => format!("obstacle {j}"),
            Nearest::Floor => "the floor".to_owned(),
        },
        t_s,
        clearance_m: c.distance_m,
        margin_m: options.safety_margin_m,
        link_index: c.link,
        obstacle: match c.nearest {
            Nearest::Obstacle(j) => Some(j),
            Nearest::Floor => None,
        },
        q_rad: Box::new(q),
    }
}

/// A trajectory point for the continuous check.
struct Pose {
    q: [f64; DOF],
    t_s: f64,
    clearance: ArmClearance,
    /// The self-clearance (m; [`PREDICTION_M`] when no pair is checked).
    self_m: f64,
}

/// What the continuous check could not certify.
#[derive(Debug)]
enum Hit {
    Environment(ArmClearance, f64, [f64; DOF]),
    SelfPair(SelfClearance, f64, [f64; DOF]),
}

/// The continuous whole-arm check between trajectory points, on the motion a controller
/// replays (the joint spline, [`Spline`]).
///
/// Between two times `t_a` and `t_b`, joint `j` travels at most `T_j` (the spline's largest
/// speed there times the duration, [`Spline::travel`]), so no point of the arm moves farther
/// than `D_arm = Σ_j T_j · R_j` ([`Robot::sweep_radius_m`]) and no obstacle farther than
/// `D_obs = v_max · Δt`; the clearance anywhere between is at least
/// `max(c_a − s·D, c_b − (1 − s)·D)` with `D = D_arm + D_obs`, whose minimum over `s` is
/// `(c_a + c_b − D) / 2`. Two links move at most `2·D_arm` relative to each other, so the
/// self-clearance is bounded the same way with `D = 2·D_arm`. A piece is certified when its
/// obstacle bound keeps the **safety margin** (the margin holds on the whole motion, not only at
/// the points) and its self bound is positive; otherwise it is split at its midpoint (real
/// queries at the spline's pose there) and both halves are certified, to [`SWEEP_DEPTH`]
/// levels. A piece that cannot be certified is reported as a collision with its bound —
/// conservative, never silently accepted. The smallest certified bound is a lower bound on the
/// clearance over the whole motion (what `min_arm_clearance` reports).
struct Sweep<'a> {
    robot: &'a Robot,
    shapes: &'a ArmShapes,
    scene: &'a Scene,
    motion: &'a Spline,
    margin_m: f64,
    obstacle_speed_m_s: f64,
}

impl Sweep<'_> {
    fn certify(
        &self,
        a: &Pose,
        b: &Pose,
        depth: u32,
        scratch: &mut [ArmClearance],
        lowest: &mut ArmClearance,
    ) -> Result<(), Hit> {
        let travel = self.motion.travel(a.t_s, b.t_s);
        let arm_m: f64 = (0..DOF)
            .map(|j| travel[j] * self.robot.sweep_radius_m[j])
            .sum();
        let reach = arm_m + self.obstacle_speed_m_s * (b.t_s - a.t_s).abs();
        let bound = 0.5 * (a.clearance.distance_m + b.clearance.distance_m - reach);
        let self_bound = 0.5 * (a.self_m + b.self_m - 2.0 * arm_m);
        let nearer = if a.clearance.distance_m <= b.clearance.distance_m {
            a
        } else {
            b
        };
        if bound >= self.margin_m && bound > 0.0 && self_bound > 0.0 {
            if bound < lowest.distance_m {
                *lowest = ArmClearance {
                    distance_m: bound,
                    ..nearer.clearance
                };
            }
            return Ok(());
        }
        let t_mid = 0.5 * (a.t_s + b.t_s);
        let q = self.motion.at(t_mid).q;
        if depth == 0 {
            if !(bound >= self.margin_m && bound > 0.0) {
                return Err(Hit::Environment(
                    ArmClearance {
                        distance_m: bound,
                        ..nearer.clearance
                    },
                    t_mid,
                    nearer.q,
                ));
            }
            let s = self
                .shapes
                .self_clearance(self.robot, &q)
                .unwrap_or(SelfClearance {
                    distance_m: self_bound,
                    link_a: 0,
                    link_b: 0,
                });
            return Err(Hit::SelfPair(
                SelfClearance {
                    distance_m: self_bound,
                    ..s
                },
                t_mid,
                q,
            ));
        }
        let clearance = self
            .shapes
            .clearances(self.robot, &q, self.scene, t_mid, scratch);
        if !(clearance.distance_m >= self.margin_m && clearance.distance_m > 0.0) {
            return Err(Hit::Environment(clearance, t_mid, q));
        }
        let own = self.shapes.self_clearance(self.robot, &q);
        if let Some(s) = own
            && s.distance_m <= 0.0
        {
            return Err(Hit::SelfPair(s, t_mid, q));
        }
        let mid = Pose {
            q,
            t_s: t_mid,
            clearance,
            self_m: own.map_or(PREDICTION_M, |s| s.distance_m),
        };
        self.certify(a, &mid, depth - 1, scratch, lowest)?;
        self.certify(&mid, b, depth - 1, scratch, lowest)
    }
}

#[cfg(test)]
mod tests {
    use super::super::collision::tests::scene;
    use super::*;
    use crate::geometry::Obstacle;
    use rand::{Rng, SeedableRng};

    #[test]
    fn no_shape_point_moves_farther_than_the_sweep_bound() {
        let r = Robot::bundled().expect("loads");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut frames_a = [Isometry3::identity(); super::super::MAX_FRAMES];
        let mut frames_b = frames_a;
        let n = r.frame_count();
        for _ in 0..2000 {
            let qa: [f64; DOF] = std::array::from_fn(|_| rng.random_range(-2.0..2.0));
            let qb: [f64; DOF] = std::array::from_fn(|j| qa[j] + rng.random_range(-0.2..0.2));
            r.frames(&qa, &mut frames_a[..n]);
            r.frames(&qb, &mut frames_b[..n]);
            let bound: f64 = (0..DOF)
                .map(|j| (qb[j] - qa[j]).abs() * r.sweep_radius_m[j])
                .sum();
            for link in &r.links {
                for shape in &link.shapes {
                    // The shape's far points: out along the radius in every axis direction,
                    // or a convex piece's vertices.
                    let far: Vec<Point3<f64>> = match shape {
                        super::super::Shape::Capsule { b: p, radius_m, .. }
                        | super::super::Shape::Sphere {
                            center: p,
                            radius_m,
                        } => [Vector3::x(), Vector3::y(), Vector3::z()]
                            .iter()
                            .map(|d| p + d * *radius_m)
                            .collect(),
                        super::super::Shape::Convex { piece, .. } => piece.points.clone(),
                    };
                    for local in far {
                        let moved =
                            (frames_b[link.frame] * local - frames_a[link.frame] * local).norm();
                        assert!(moved <= bound + 1e-12, "{}: {moved} > {bound}", link.name);
                    }
                }
            }
        }
    }

    #[test]
    fn a_collision_between_two_clear_samples_is_caught() {
        let r = Robot::bundled().expect("loads");
        let shapes = ArmShapes::new(&r);
        let mut scratch = ArmShapes::scratch(&r);
        // Home: the forearm reaches out along +x. Turning J1 from −30° to +30° sweeps it through
        // a sphere at azimuth 0 that neither end pose touches.
        let a_q = [
            -std::f64::consts::FRAC_PI_6,
            0.0,
            std::f64::consts::FRAC_PI_2,
            0.0,
            std::f64::consts::FRAC_PI_2,
            0.0,
        ];
        let b_q = [
            std::f64::consts::FRAC_PI_6,
            0.0,
            std::f64::consts::FRAC_PI_2,
            0.0,
            std::f64::consts::FRAC_PI_2,
            0.0,
        ];
        let s = scene(vec![Obstacle::fixed(Point3::new(0.2, 0.0, 0.66), 0.03)]);
        let pose = |q: [f64; DOF], t_s: f64, scratch: &mut [ArmClearance]| Pose {
            q,
            t_s,
            clearance: shapes.clearances(&r, &q, &s, t_s, scratch),
            self_m: PREDICTION_M,
        };
        let a = pose(a_q, 0.0, &mut scratch);
        let b = pose(b_q, 1.0, &mut scratch);
        assert!(a.clearance.distance_m > 0.0 && b.clearance.distance_m > 0.0);
        let mid_q: [f64; DOF] = std::array::from_fn(|j| 0.5 * (a_q[j] + b_q[j]));
        assert!(pose(mid_q, 0.5, &mut scratch).clearance.distance_m < 0.0);
        // The replayed motion between the two poses (its midpoint is their mean).
        let motion = Spline::through(&[a_q, b_q], &[0.0, 1.0]);
        let sweep = Sweep {
            robot: &r,
            shapes: &shapes,
            scene: &s,
            motion: &motion,
            margin_m: 0.0,
            obstacle_speed_m_s: 0.0,
        };
        let mut lowest = a.clearance;
        let hit = sweep.certify(&a, &b, SWEEP_DEPTH, &mut scratch, &mut lowest);
        assert!(
            matches!(hit, Err(Hit::Environment(c, _, _)) if c.distance_m <= 0.0),
            "{hit:?}"
        );
        // Without the sphere the same sweep is certified.
        let free = scene(vec![]);
        let sweep = Sweep {
            scene: &free,
            ..sweep
        };
        let a = Pose {
            clearance: shapes.clearances(&r, &a_q, &free, 0.0, &mut scratch),
            ..a
        };
        let b = Pose {
            clearance: shapes.clearances(&r, &b_q, &free, 1.0, &mut scratch),
            ..b
        };
        let mut lowest = a.clearance;
        assert!(
            sweep
                .certify(&a, &b, SWEEP_DEPTH, &mut scratch, &mut lowest)
                .is_ok()
        );
        // The certified lower bound is below both end clearances and positive.
        assert!(lowest.distance_m > 0.0 && lowest.distance_m <= a.clearance.distance_m);
    }

    #[test]
    fn the_reach_ball_keeps_the_tcp_where_the_arm_can_follow() {
        let r = Robot::bundled().expect("loads");
        // ROBOT.md: shoulder to wrist centre at most a2 + sqrt(a3² + d4²).
        let full = 0.31 + (0.05f64 * 0.05 + 0.335 * 0.335).sqrt();
        assert!((r.wrist_reach_m - full).abs() < 1e-4, "{}", r.wrist_reach_m);
        let start = Point3::new(0.11, -0.155, 0.23);
        let goal = Point3::new(0.405, 0.185, 0.325);
        let (q0, _) = start_configuration(&r, &start, &ArmOptions::default()).expect("reachable");
        let ball = reach(&r, &q0, &start, &goal).expect("a spherical wrist");
        assert!((ball.radius_m - (full - REACH_BACKOFF_M)).abs() < 1e-4);
        // The tool points down: the wrist centre is 185 mm above the TCP, so the ball's centre
        // is 185 mm below the shoulder.
        assert!((ball.center - Point3::new(0.0, 0.0, 0.35 - 0.185)).norm() < 1e-9);
        let (q0, down) = start_configuration(&r, &start, &ArmOptions::default()).expect("start");
        for dir in [
            Vector3::x(),
            Vector3::y(),
            Vector3::new(1.0, 1.0, 0.5).normalize(),
        ] {
            let inside = ball.center + dir * (ball.radius_m - 1e-3);
            let pose = Isometry3::from_parts(Translation3::from(inside.coords), down);
            assert!(
                r.solve_ik(&pose, &q0, &IkOptions::default()).is_ok(),
                "{inside:?}"
            );
            let beyond = ball.center + dir * (full + 1e-3);
            let pose = Isometry3::from_parts(Translation3::from(beyond.coords), down);
            assert!(
                r.solve_ik(&pose, &q0, &IkOptions::default()).is_err(),
                "{beyond:?}"
            );
        }
    }
}
