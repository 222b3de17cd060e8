//! The arm-motion pipeline above the point planners (`plan`) and the robot (`robot`): what is
//! tried, in which order, to turn an arm request into a checked joint trajectory.
//!
//! 1. The requested planner plans the tool tip (TCP) and the arm follows by IK with the tool
//!    orientation kept ([`crate::robot::arm::arm_plan`]), re-planned with the links taken into
//!    account when a link hits something ([`crate::scenario::runner`]).
//! 2. When that fails for any reason but an invalid request (an end in collision or out of
//!    reach) or the deadline, the **joint-space fallback** ([`fallback`]) is tried within the
//!    same deadline: RRT-Connect in configuration space ([`joint_space`]), timed within the
//!    joint limits, and checked whole-arm exactly as any plan is. A plan it makes says so
//!    ([`Fallback`]).

pub mod joint_space;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};

use crate::geometry::Scene;
use crate::plan::{Plan, PlanContext, PlanError, Stage};
use crate::robot::arm::{self, ArmError, ArmOptions, ArmPlan};
use crate::robot::ik::IkOptions;
use crate::robot::timing;
use crate::robot::{DOF, Robot};
use joint_space::{JointSpaceError, JointSpaceParams};

/// The name the joint-space fallback goes by in responses and reports.
pub const FALLBACK_PLANNER: &str = "rrt-connect";

/// How a plan was made when the requested planner's was not usable.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Fallback {
    /// The planner that made the plan ([`FALLBACK_PLANNER`]).
    pub planner: &'static str,
    /// Why the requested planner's plan could not be used (its failure's message).
    pub cause: String,
}

/// Longest joint-space step between the points the fallback's path is timed through, as the
/// arm-travel bound of [`joint_space::travel_m`] (m): the joint spline through them stays
/// close to the certified straight segments.
const TIMING_STEP_M: f64 = 0.01;

/// How many times the fallback re-plans with a longer time window when its motion outlasts the
/// window its moving obstacles were swept over.
const WINDOW_ROUNDS: usize = 3;

/// Most capsules one moving obstacle's sweep may take ([`Scene::swept`]).
const SWEEP_PIECES: usize = 32;

/// The joint-space fallback from the start configuration `q_start` to the TCP `goal` with the
/// tool at `orientation`: RRT-Connect against the scene with its moving obstacles swept over a
/// time window (first: three times the straight joint-space move's time-optimal duration, plus
/// a second), the path timed time-optimally within the joint limits and checked whole-arm
/// against the obstacles at the times they are reached ([`arm::checked_motion`]). When the
/// motion outlasts the window, the window grows to 1.5 times the motion's duration and the
/// plan is redone (at most [`WINDOW_ROUNDS`] times).
///
/// Returns the point plan of the TCP (the trajectory's TCP positions and times) and the arm
/// plan.
///
/// # Errors
/// [`ArmError::Goal`] when the goal pose has no IK solution; [`ArmError::Stopped`] at the
/// deadline; otherwise an [`ArmError`] naming why no joint-space plan was found.
pub fn fallback(
    robot: &Robot,
    scene: &Scene,
    q_start: &[f64; DOF],
    goal: &Point3<f64>,
    orientation: &UnitQuaternion<f64>,
    options: &ArmOptions,
    ctx: &PlanContext,
) -> Result<(Plan, ArmPlan), ArmError> {
    ctx.check_at(Stage::Ik).map_err(ArmError::Stopped)?;
    let goal_pose = Isometry3::from_parts(Translation3::from(goal.coords), *orientation);
    let q_goal = robot
        .solve_ik(&goal_pose, q_start, &IkOptions::default())
        .map_err(ArmError::Goal)?
        .q;
    let limits = arm::joint_limits(robot);
    let duration = |q: &[[f64; DOF]]| {
        timing::time_optimal(q, &limits)
            .ok()
            .and_then(|t| t.last().copied())
            .unwrap_or(0.0)
    };
    let moving = scene.obstacles.iter().any(|o| !o.is_static());
    let mut window_s = 1.5 * duration(&densified(robot, &[*q_start, q_goal])) + 0.2;
    let params = JointSpaceParams::default();
    let mut last = None;
    for _ in 0..WINDOW_ROUNDS {
        let planning_scene = scene.swept(0.0, window_s, SWEEP_PIECES);
        let path = joint_space::rrt_connect(
            robot,
            &planning_scene,
            q_start,
            &q_goal,
            options.safety_margin_m,
            &params,
            ctx,
        )
        .map_err(|e| match e {
            JointSpaceError::Stopped(p) => ArmError::Stopped(p),
            e => ArmError::NoJointPath(e.to_string()),
        })?;
        ctx.check_at(Stage::Timing).map_err(ArmError::Stopped)?;
        let q = densified(robot, &path);
        let t = timing::time_optimal(&q, &limits)
            .map_err(|e| ArmError::NoJointPath(format!("timing failed: {e}")))?;
        let tcp: Vec<Point3<f64>> = q
            .iter()
            .map(|q| Point3::from(robot.tcp_pose(q).translation.vector))
            .collect();
        let checked = arm::checked_motion(robot, scene, &q, &t, &tcp, false, options, ctx);
        let outlasts = |a: &ArmPlan| a.motion.times().last().copied().unwrap_or(0.0) > window_s;
        match checked {
            Ok(a) if !(moving && outlasts(&a)) => {
                let plan = Plan {
                    path: a.trajectory.tcp_m.clone(),
                    times_s: Some(a.trajectory.t_s.clone()),
                    iterations: path.len(),
                    converged: true,
                    energy: Vec::new(),
                    key_nodes: Vec::new(),
                    global_path: Vec::new(),
                    global_iterations: 0,
                    trace: Vec::new(),
                };
                return Ok((plan, a));
            }
            Ok(a) => {
                window_s = 1.5 * a.motion.times().last().copied().unwrap_or(window_s);
                last = Some(ArmError::NoJointPath(format!(
                    "the motion outlasts the {window_s:.2} s window its moving obstacles were swept over"
                )));
            }
            Err(e) => return Err(e),
        }
    }
    Err(last.unwrap_or_else(|| ArmError::NoJointPath("no window".to_owned())))
}

/// `path` with points inserted so that no step moves the arm more than [`TIMING_STEP_M`].
fn densified(robot: &Robot, path: &[[f64; DOF]]) -> Vec<[f64; DOF]> {
    let mut out = Vec::with_capacity(path.len());
    for pair in path.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        let pieces = (joint_space::travel_m(robot, &a, &b) / TIMING_STEP_M)
            .ceil()
            .max(1.0) as usize;
        for k in 0..pieces {
            let s = k as f64 / pieces as f64;
            out.push(std::array::from_fn(|j| a[j] + (b[j] - a[j]) * s));
        }
    }
    out.extend(path.last().copied());
    out
}

/// Whether the joint-space fallback may be tried after `e` with `options`: when they allow it
/// ([`ArmOptions::fallback`]), and not for an invalid request (an end in collision, out of
/// reach, no IK for an end, mismatched start joints) nor when out of time.
pub fn may_fall_back(e: &PlanError, options: &ArmOptions) -> bool {
    use crate::plan::Code;
    options.fallback
        && matches!(e.code(), Code::PlanningFailed | Code::NoIkSolution)
        && !matches!(
            e,
            PlanError::Arm(a) if matches!(**a, ArmError::Start(_) | ArmError::Goal(_))
        )
}
