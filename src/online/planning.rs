//! The costly plans of a session — an SDS re-plan, a joint-space path — as jobs that own
//! their inputs, so that they can be made anywhere: by the next step
//! ([`super::Session::plan_deferred`]), or by a server's planner thread without holding the
//! session ([`super::Session::take_plans`], [`super::Session::adopt_plans`]) while its steps go
//! on.

use std::sync::Arc;
use std::time::Duration;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};

use super::{JOINT_PATH_SPEED_FACTOR, NoJointPath, SdsWanted};
use crate::geometry::Scene;
use crate::motion::body::ArmBody;
use crate::plan::{PlanContext, PlanError, Problem, local, sds};
use crate::robot::arm::{self, ArmOptions};
use crate::robot::ik::IkOptions;
use crate::robot::spline::Spline;
use crate::robot::{Joints, Robot};

/// The plans one step asked for, with what they need.
pub struct PlanJob {
    /// The session's goal generation when asked: a plan for an older goal is not adopted.
    pub(super) epoch: u64,
    pub(super) sds: Option<(SdsWanted, SdsJob)>,
    pub(super) joint: Option<(Joints, JointJob)>,
}

/// Their results, for the session to adopt ([`super::Session::adopt_plans`]).
pub struct PlansMade {
    pub(super) epoch: u64,
    pub(super) sds: Option<(SdsWanted, Result<sds::SdsResult, PlanError>)>,
    pub(super) joint: Option<(Joints, Result<Spline, NoJointPath>)>,
}

impl PlansMade {
    /// No plan, for the job of `epoch` (one that could not be made): the session asks again.
    pub fn nothing(epoch: u64) -> PlansMade {
        PlansMade {
            epoch,
            sds: None,
            joint: None,
        }
    }
}

impl PlanJob {
    /// The session's goal generation it was asked in.
    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    /// Makes the plans (each within its wall-clock budget).
    pub fn run(self) -> PlansMade {
        PlansMade {
            epoch: self.epoch,
            sds: self.sds.map(|(w, job)| (w, job.run())),
            joint: self.joint.map(|(q, job)| (q, job.run())),
        }
    }
}

/// SDS from the TCP (the problem's start) over the problem's obstacles, for the arm at `q`.
pub(super) struct SdsJob {
    pub(super) problem: Problem,
    pub(super) robot: Arc<Robot>,
    pub(super) q: Joints,
    pub(super) orientation: UnitQuaternion<f64>,
    pub(super) margin_m: f64,
    pub(super) budget_ms: u64,
}

impl SdsJob {
    pub(super) fn run(&self) -> Result<sds::SdsResult, PlanError> {
        let mut ctx = PlanContext::new(0, Some(Duration::from_millis(self.budget_ms)));
        ctx.body = Some(Arc::new(ArmBody::new(
            Arc::clone(&self.robot),
            self.q,
            crate::robot::ToolOrientation::kept(self.orientation),
            self.margin_m,
            self.problem.scene.clone(),
        )));
        local::global_path(&self.problem, &mut ctx)
    }
}

/// A joint-space path from the arm at rest at `q` to `goal` (the offline fallback,
/// [`crate::motion::fallback`]): around `around` (everywhere the obstacles are predicted to be
/// for a while), else around `frozen` (the static ones and the slow tracks where they are).
/// The tool orientation is held at both ends only.
pub(super) struct JointJob {
    pub(super) robot: Arc<Robot>,
    pub(super) around: Scene,
    pub(super) frozen: Scene,
    pub(super) t_s: f64,
    pub(super) q: Joints,
    pub(super) goal: Point3<f64>,
    pub(super) orientation: UnitQuaternion<f64>,
    pub(super) arm: ArmOptions,
    pub(super) budget_ms: u64,
    /// The TCP's speed limit (m/s): the path is slowed to [`JOINT_PATH_SPEED_FACTOR`] times it.
    pub(super) tcp_speed_m_s: f64,
}

impl JointJob {
    pub(super) fn run(&self) -> Result<Spline, NoJointPath> {
        // What does not depend on the scene, worked out once for both searches: the arm's
        // clearance from itself now, and the goal's joints (asked for only by a search that
        // gets that far).
        let own = self
            .robot
            .collision
            .self_clearance(&self.robot, &self.q)
            .map_or(f64::INFINITY, |s| s.distance_m);
        let goal_rad = std::cell::OnceCell::new();
        self.run_in(&self.around, own, &goal_rad)
            .or_else(|first| self.run_in(&self.frozen, own, &goal_rad).map_err(|_| first))
    }

    /// One search in `scene`, the arm `own_m` from itself; `goal_rad` keeps the goal's IK.
    fn run_in(
        &self,
        scene: &Scene,
        own_m: f64,
        goal_rad: &std::cell::OnceCell<Result<Joints, String>>,
    ) -> Result<Spline, NoJointPath> {
        let robot = &self.robot;
        let t = self.t_s;
        // The arm starts where it is, in whatever orientation it has; the goal is reached with
        // the kept one. Where an obstacle has come within the margin, the path keeps what
        // there is now.
        let shapes = &robot.collision;
        let now = shapes.min_clearance(robot, &self.q, scene, t);
        let margin = self.arm.safety_margin_m.min(now / 2.0);
        if now <= 0.0 || own_m <= robot.self_margin_m.max(0.0) {
            return Err(NoJointPath::blocked(
                "the arm is too close to something to plan from here".into(),
            ));
        }
        let goal_rad = goal_rad
            .get_or_init(|| {
                let goal =
                    Isometry3::from_parts(Translation3::from(self.goal.coords), self.orientation);
                robot
                    .solve_ik(&goal, &self.q, &IkOptions::default())
                    .map(|s| s.q)
                    .map_err(|e| e.to_string())
            })
            .clone()
            .map_err(NoJointPath::blocked)?;
        let at_goal = shapes.min_clearance(robot, &goal_rad, scene, t);
        if at_goal < margin {
            return Err(NoJointPath::blocked(format!(
                "the arm at the goal would be {:.1} mm from an obstacle",
                at_goal * 1e3
            )));
        }
        let ends = arm::Endpoints {
            start_rad: self.q,
            goal_rad,
            orientation: crate::robot::ToolOrientation::kept(self.orientation),
        };
        let options = ArmOptions {
            start_joints_rad: Some(self.q),
            orientation: Some(self.orientation),
            safety_margin_m: margin,
            ..self.arm
        };
        let ctx = PlanContext::new(0, Some(Duration::from_millis(self.budget_ms)));
        let (_, plan) =
            crate::motion::fallback(robot, scene, &ends, &options, &ctx).map_err(|e| {
                NoJointPath {
                    why: e.to_string(),
                    searched: true,
                }
            })?;
        // Time-optimal offline, it would move the arm faster than anything the session can
        // react to: no point of the arm faster than [`JOINT_PATH_SPEED_FACTOR`] times the
        // TCP's speed limit (bound by the joints' sweep radii, at the spline's knots and
        // between them at the largest knot speeds).
        let motion = plan.motion;
        let peak_m_s = (0..motion.len())
            .map(|k| {
                let v = motion.at_knot(k).v;
                (0..robot.dof())
                    .map(|j| v[j].abs() * robot.sweep_radius_m[j])
                    .sum::<f64>()
            })
            .fold(0.0, f64::max);
        let cap = JOINT_PATH_SPEED_FACTOR * self.tcp_speed_m_s;
        Ok(if peak_m_s > cap {
            motion.slowed(peak_m_s / cap)
        } else {
            motion
        })
    }
}
