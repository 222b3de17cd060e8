//! From a TCP plan to an arm plan: the start configuration (the tool pointing as at the robot's
//! home pose, down for the bundled arm), the joint path (warm-started IK with the joint-jump
//! guard), its timing (static plans, and local planners' among static obstacles: time-optimal
//! within the joint limits, rest to rest; local planners' among moving obstacles keep their
//! timing and must stay within the joint limits) and the
//! whole-arm check of every pose against every obstacle at the time it is reached, with the
//! minimum clearance per link.
//!
//! A link that collides is a failure naming the link, the obstacle and the time
//! ([`ArmError::Collision`]); the arm-motion pipeline ([`crate::motion`]) then re-plans with the
//! links taken into account ([`super::distal`]) or plans in joint space, and fails only if that
//! fails too.

use nalgebra::{Point3, UnitQuaternion};

use super::collision::{ArmClearance, ArmShapes};
use super::ik::{IkError, IkFailure};
use super::spline::Spline;
use super::timing::{self, JointLimits, JointTrajectory};
use super::trajectory::{self, PathError, PathOptions};
use super::{Joints, Robot};
use crate::geometry::Scene;
use crate::plan::{Code, Plan, PlanContext, Reason, Stage};

pub use super::endpoints::{
    Endpoints, REACH_BACKOFF_M, check_endpoints, reach, start_configuration,
};
pub use super::sweep::checked_motion;

/// How an arm plan is made and checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmOptions {
    /// Whole-arm clearance (m) every trajectory point must keep from every obstacle and the
    /// floor; between trajectory points the arm must be contact-free (certified, see
    /// [`arm_plan`]). The re-plan with the distal links inflates the obstacles by it.
    pub safety_margin_m: f64,
    /// The tool orientation at the start, kept along the path unless `goal_orientation` turns
    /// it (base frame); `None`: the orientation at the start joints if given, else the
    /// robot's home orientation (pointing down for the bundled arm).
    pub orientation: Option<UnitQuaternion<f64>>,
    /// The tool orientation at the goal where it may differ from the start's — a pose goal
    /// from start joints, a joint-space goal planned by a TCP planner: the tool turns to it
    /// along the path ([`super::orientation`]); `None`: the start's is kept.
    pub goal_orientation: Option<UnitQuaternion<f64>>,
    /// The arm's start configuration; `None`: solved by IK from the home configuration.
    pub start_joints_rad: Option<Joints>,
    /// The goal as a configuration (a joint-space goal: `rrt-connect` by default, or a TCP
    /// planner that plans the tool to its pose and ends at these joints); `None`: the TCP
    /// goal's IK solution with the goal's orientation.
    pub goal_joints_rad: Option<Joints>,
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
            goal_orientation: None,
            start_joints_rad: None,
            goal_joints_rad: None,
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

/// A checked arm plan.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmPlan {
    pub trajectory: JointTrajectory,
    /// The smallest whole-arm clearance over the trajectory.
    pub min_clearance: ArmClearance,
    /// The smallest clearance of each link at the trajectory points (index: link), a lower
    /// bound: capped at the margin plus [`super::sweep::POINT_CAP_M`], and below it exact
    /// where the link was the nearest at a point or nearer than the links before it (the
    /// others may be bounded by their hulls: [`super::sweep::POINT_CAP_M`]).
    pub per_link: Vec<ArmClearance>,
    /// Whether the TCP plan had to be redone with the distal links taken into account (or
    /// slowed down for the joint limits).
    pub replanned: bool,
    /// Set by the arm-motion pipeline when the requested planner's plan could not be used and
    /// the joint-space fallback made this one.
    pub fallback: Option<Fallback>,
    /// The motion itself: the joint spline through the trajectory's points (what a controller
    /// replays between them).
    pub motion: Spline,
}

/// How an arm plan was made when the requested planner's was not usable: set by the
/// arm-motion pipeline (`crate::motion`, which makes the joint-space fallback) on the plan it
/// returns. It lives with the plan it describes, so that `robot` does not depend on `motion`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Fallback {
    /// The planner that made the plan (`crate::motion::FALLBACK_PLANNER`).
    pub planner: &'static str,
    /// Why the requested planner's plan could not be used, in words (its failure's message).
    pub cause: String,
    /// The same failure's class and finer reason, in the planners' closed vocabulary
    /// (`PLANNING_FAILED` / `ARM_COLLISION`, ...): what a client branches on.
    #[serde(rename = "cause_code")]
    pub code: Code,
    #[serde(rename = "cause_reason")]
    pub reason: Reason,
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
        "the tool's path reaches the goal's pose in another configuration than the goal's joints \
         (joint {joint} {off_rad:.3} rad off, more than the {limit_rad:.3} rad a step may take)"
    )]
    GoalConfiguration {
        joint: String,
        off_rad: f64,
        limit_rad: f64,
    },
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
        q_rad: Box<Joints>,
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
        q_rad: Box<Joints>,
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
            ArmError::Path(PathError::JointJump { .. }) | ArmError::GoalConfiguration { .. } => {
                Reason::JointJump
            }
            ArmError::JointLimits { .. } | ArmError::PositionLimits { .. } => Reason::JointLimits,
            ArmError::Collision { .. } => Reason::ArmCollision,
            ArmError::SelfCollision { .. } => Reason::SelfCollision,
            ArmError::ReplanFailed { first, .. } => first.reason(),
            ArmError::NoJointPath(_) => Reason::NoJointPath,
            ArmError::Stopped(e) | ArmError::Path(PathError::Stopped(e)) => e.reason(),
        }
    }
}

/// The robot's joint limits for timing (velocity from the URDF, acceleration from the side
/// file, else the visible default of [`Robot::acceleration_limit`]).
pub fn joint_limits(robot: &Robot) -> JointLimits {
    JointLimits {
        velocity_rad_s: Joints::from_fn(robot.dof(), |j| robot.joints[j].velocity_rad_s),
        acceleration_rad_s2: Joints::from_fn(robot.dof(), |j| robot.acceleration_limit(j).0),
    }
}

/// A joint-space goal reached by a TCP plan: the path's last configuration — the IK's, at the
/// goal's pose within its tolerance — becomes the goal's own joints exactly, when it is the
/// same configuration (no joint more than the path's joint-step guard `max_step_rad` away);
/// the whole-arm check then certifies the motion into it like any other.
///
/// # Errors
/// [`ArmError::GoalConfiguration`] when the IK reached the goal's pose on another branch (an
/// elbow or wrist flipped): the TCP plan cannot end there.
fn end_at_goal_joints(
    robot: &Robot,
    path: &mut trajectory::JointPath,
    goal_rad: &Joints,
    max_step_rad: f64,
) -> Result<(), ArmError> {
    let (Some(last), Some(tcp)) = (path.q.last_mut(), path.tcp.last_mut()) else {
        return Ok(());
    };
    let (joint, off_rad) = trajectory::largest_step(last, goal_rad);
    if off_rad > max_step_rad {
        return Err(ArmError::GoalConfiguration {
            joint: robot.joints[joint].name.clone(),
            off_rad,
            limit_rad: max_step_rad,
        });
    }
    *last = *goal_rad;
    *tcp = Point3::from(robot.tcp_pose(goal_rad).translation.vector);
    Ok(())
}

/// Turns `plan` (TCP positions in the base frame, SI) into a checked arm plan. `scene` has the
/// obstacles' true radii (the links have their own shapes).
///
/// Every trajectory point keeps `options.safety_margin_m` from every obstacle (at the time the
/// point is reached) and the floor, and the motion between two points — joint-space linear,
/// obstacles moving — is certified contact-free ([`super::sweep`]); the first violation is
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
    let goal = plan.path.last().copied().unwrap_or_default();
    let (q0, at_start) = start_configuration(robot, &start, options)?;
    let orientation = super::endpoints::tool_orientation(at_start, options, &start, &goal);
    let limits = options.limits(robot);
    // A local planner's timing matters only where something moves: among static obstacles its
    // path is timed as fast as the joints allow, like a static plan's (ours: the dynamic
    // window's own speed profile slows down near obstacles and sub-goals for the TCP's sake).
    let dynamic = plan.times_s.is_some() && scene.has_moving();
    // SDS's postures at its nodes, where it planned for the arm: the IK's seeds.
    let seeds: Vec<Joints> = plan
        .postures
        .iter()
        .filter_map(|p| Joints::from_slice(&p.0[..robot.dof().min(p.0.len())]))
        .collect();
    let zeros = vec![0.0; plan.path.len()];
    let times = plan.times_s.as_deref().filter(|_| dynamic);
    let path_options = PathOptions::default();
    let mut path = trajectory::to_joint_path_within(
        robot,
        &plan.path,
        times.unwrap_or(&zeros),
        &orientation,
        q0,
        &path_options,
        &seeds,
        ctx,
    )
    .map_err(stopped)?;
    if let Some(goal_rad) = options.goal_joints_rad {
        end_at_goal_joints(robot, &mut path, &goal_rad, path_options.max_joint_step_rad)?;
    }
    let t = if dynamic {
        path.t_s.clone()
    } else {
        ctx.check_at(Stage::Timing).map_err(ArmError::Stopped)?;
        // Limits are validated when the robot loads, so timing cannot fail here.
        timing::time_optimal(&path.q, &limits).unwrap_or(zeros)
    };
    checked_motion(robot, scene, &path.q, &t, &path.tcp, dynamic, options, ctx)
}
