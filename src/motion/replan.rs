//! The re-plan of a TCP plan whose arm motion fails: the links taken into account by the point
//! planner (the distal links as exact capsule obstacles for the tip, a proximal link's hit as a
//! keep-out sphere), slower for the joint limits, at most [`ARM_REPLANS`] times.

use super::{ArmMotion, MotionError};
use crate::plan::metrics::{self, Metrics};
use crate::plan::{Plan, PlanContext, PlanError, PlannerKind, Problem, Stage};
use crate::robot::Robot;
use crate::robot::arm::{self, ArmError, ArmOptions};
use crate::robot::distal;

/// How much slower a motion must be to bring joint velocities `velocity_ratio` and
/// accelerations `acceleration_ratio` times over their limits within them (with 5 % to spare).
fn slowdown_factor(velocity_ratio: f64, acceleration_ratio: f64) -> f64 {
    velocity_ratio.max(acceleration_ratio.sqrt()).max(1.0) * 1.05
}

/// Re-plans with the links taken into account (distal capsules, keep-out spheres for the
/// proximal links, slower when the joint limits were exceeded) this many times at most.
const ARM_REPLANS: usize = 4;

/// The arm plan of the TCP plan `done` (with its metrics) for `problem`; when a link collides
/// or the joint limits are exceeded, the TCP plan is redone with the distal links as obstacles
/// ([`distal::with_distal_links`]) and, for joint limits, lower speed limits. Fails only if that
/// fails too, with both reasons.
pub(super) fn arm_stage(
    problem: &Problem,
    robot: &Robot,
    options: &ArmOptions,
    planner: PlannerKind,
    ctx: &mut PlanContext,
    done: (Plan, Metrics),
) -> Result<ArmMotion, MotionError> {
    let scene = &problem.scene;
    ctx.stage = Stage::Ik;
    let first = match arm::arm_plan_within(robot, scene, &done.0, options, ctx) {
        Ok(arm) => {
            return Ok(ArmMotion {
                plan: as_executed(scene, done.0),
                metrics: done.1,
                arm,
            });
        }
        // At t = 0 the arm is at its start pose, which no TCP re-plan changes (its code says
        // START_IN_COLLISION).
        Err(e @ (ArmError::Collision { t_s, .. } | ArmError::SelfCollision { t_s, .. }))
            if t_s <= 0.0 =>
        {
            return Err(e.into());
        }
        Err(
            e @ (ArmError::Collision { .. }
            | ArmError::SelfCollision { .. }
            | ArmError::JointLimits { .. }),
        ) => e,
        Err(e @ ArmError::Stopped(_)) => return Err(e.into()),
        Err(e) => return Err(e.into()),
    };
    let failed = |replan: String| {
        MotionError::from(ArmError::ReplanFailed {
            first: Box::new(first.clone()),
            replan,
        })
    };
    let (mut derived, _) =
        distal::with_distal_links(robot, problem, options).map_err(|e| failed(e.to_string()))?;
    let mut last = first.to_string();
    let mut hit = Some(first.clone());
    if let ArmError::JointLimits {
        velocity_ratio,
        acceleration_ratio,
    } = first
    {
        derived.agent = derived
            .agent
            .time_scaled(1.0 / slowdown_factor(velocity_ratio, acceleration_ratio));
    }
    // The first re-plan has the distal links; later ones only run when something changed.
    let mut changed = true;
    for _ in 0..ARM_REPLANS {
        // A proximal link's hit becomes a keep-out sphere for the TCP (the distal links are
        // covered exactly by the capsules of `with_distal_links`). One that would swallow the
        // start or the goal is shrunk to leave them out.
        let needs_keep_out = |e: &ArmError| match e {
            ArmError::Collision { link_index, .. } => !distal::is_distal(robot, *link_index),
            ArmError::SelfCollision { .. } => true,
            _ => false,
        };
        if let Some(e) = hit.take()
            && needs_keep_out(&e)
            && let Some(mut k) = distal::keep_out(robot, scene, &e, options)
        {
            let c = k.center_at(0.0);
            let room = (c - derived.start).norm().min((c - derived.goal).norm()) - 1e-3;
            k.radius_m = k.radius_m.min(room);
            if k.radius_m > 1e-3 {
                derived.scene.obstacles.push(k);
                changed = true;
            }
        }
        if !changed {
            break;
        }
        changed = false;
        ctx.stage = Stage::Replan;
        // The derived problem stands for the arm in the TCP's own terms (capsules and keep-out
        // spheres that are not real obstacles); the body keeps to the real ones (`Body::scene`).
        let plan = planner.planner().plan(&derived, ctx).map_err(|e| match e {
            // Out of time is out of time, whichever plan it happened in.
            PlanError::TimedOut { .. } | PlanError::Cancelled => e.into(),
            e => failed(e.to_string()),
        })?;
        let metrics = metrics::gate(problem, &plan).map_err(|e| failed(e.to_string()))?;
        ctx.stage = Stage::Replan;
        match arm::arm_plan_within(robot, scene, &plan, options, ctx) {
            Ok(mut arm) => {
                arm.replanned = true;
                let plan = as_executed(scene, plan);
                return Ok(ArmMotion { plan, metrics, arm });
            }
            Err(ArmError::JointLimits {
                velocity_ratio,
                acceleration_ratio,
            }) => {
                let k = slowdown_factor(velocity_ratio, acceleration_ratio);
                derived.agent = derived.agent.time_scaled(1.0 / k);
                changed = true;
                last = format!("joint limits exceeded {k:.2}×");
            }
            Err(e @ (ArmError::Collision { .. } | ArmError::SelfCollision { .. })) => {
                last = e.to_string();
                hit = Some(e);
            }
            Err(e @ ArmError::Stopped(_)) => return Err(e.into()),
            Err(e) => return Err(failed(e.to_string())),
        }
    }
    Err(failed(last))
}

/// The TCP plan as the arm executes it: among static obstacles the arm times a local planner's
/// path as fast as the joints allow ([`arm::arm_plan_within`]), so the planner's own times no
/// longer say when the TCP is where; they are dropped from the path (the trace keeps them).
pub(super) fn as_executed(scene: &crate::geometry::Scene, mut plan: Plan) -> Plan {
    if !scene.has_moving() {
        plan.times_s = None;
    }
    plan
}
