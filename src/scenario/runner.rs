//! Runs a scenario with a planner and measures the result the same way for every planner.

use std::time::{Duration, Instant};

use super::{Scenario, Units};
use crate::motion;
use crate::plan::metrics::{self, Metrics};
use crate::plan::{Plan, PlanContext, PlanError, PlannerKind, Stage};
use crate::robot::arm::{self, ArmError, ArmPlan};

/// A plan that passed the safety gate, with its metrics (and, for an arm scenario, the arm
/// plan that passed the whole-arm check).
#[derive(Debug, Clone, PartialEq)]
pub struct Done {
    pub plan: Plan,
    pub metrics: Metrics,
    pub arm: Option<ArmPlan>,
}

/// One run of one planner on one scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    pub scenario: String,
    pub planner: PlannerKind,
    pub seed: u64,
    pub units: Units,
    pub result: Result<Done, PlanError>,
    /// On failure, what the planner had done (never counted as a plan).
    pub partial: Option<Box<Plan>>,
    /// The arm of an arm scenario.
    pub robot: Option<std::sync::Arc<crate::robot::Robot>>,
    /// Wall-clock planning time (planner plus safety gate).
    pub plan_time: Duration,
}

impl Run {
    pub fn outcome(&self) -> Result<&Done, &PlanError> {
        self.result.as_ref()
    }

    /// Name of link `link` of the run's robot.
    pub fn robot_link_name(&self, link: usize) -> Option<&str> {
        self.robot
            .as_ref()
            .and_then(|r| r.links.get(link))
            .map(|l| l.name.as_str())
    }
}

/// Plans `scenario` with `planner` in `ctx`, then checks the plan independently of the planner:
/// a path whose exact minimum clearance (agent-inflated obstacles, each at the time the point is
/// reached) is not positive becomes [`PlanError::Unsafe`], never a success. For an arm scenario
/// the TCP plan then becomes a timed joint trajectory checked link by link
/// ([`arm::arm_plan`]); its failure is the run's.
pub fn run(scenario: &Scenario, planner: PlannerKind, mut ctx: PlanContext) -> Run {
    let started = Instant::now();
    let reachable = match &scenario.robot {
        Some(robot) => arm::check_endpoints(
            robot,
            &scenario.problem.scene,
            &scenario.problem.start,
            &scenario.problem.goal,
            &scenario.arm,
        )
        .map_err(|e| PlanError::Arm(Box::new(e))),
        None => Ok(()),
    };
    let result = reachable
        .and_then(|()| ctx.check_at(Stage::Ik))
        .and_then(|()| {
            ctx.stage = Stage::Planning;
            planner.planner().plan(&scenario.problem, &mut ctx)
        })
        .and_then(|plan| gate(scenario, plan))
        .and_then(|done| arm_stage(scenario, planner, &mut ctx, done));
    let result = match (result, &scenario.robot) {
        (Err(e), Some(robot)) if motion::may_fall_back(&e, &scenario.arm) => {
            fall_back(scenario, robot, &mut ctx, e)
        }
        (result, _) => result,
    };
    Run {
        scenario: scenario.name.clone(),
        planner,
        seed: ctx.seed,
        units: scenario.units,
        partial: if result.is_err() {
            ctx.partial.take()
        } else {
            None
        },
        robot: scenario.robot.clone(),
        result,
        plan_time: started.elapsed(),
    }
}

/// The joint-space fallback of an arm scenario after the requested planner failed with
/// `first` ([`motion::fallback`]). Its plan's metrics are measured like any other's, except
/// that the TCP's clearance is to the obstacles' surfaces: the fallback plans the arm, whose
/// real geometry (the tool's included) the whole-arm check holds to the safety margin.
fn fall_back(
    scenario: &Scenario,
    robot: &crate::robot::Robot,
    ctx: &mut PlanContext,
    first: PlanError,
) -> Result<Done, PlanError> {
    ctx.stage = Stage::Replan;
    let (q0, orientation) =
        match arm::start_configuration(robot, &scenario.problem.start, &scenario.arm) {
            Ok(start) => start,
            Err(_) => return Err(first),
        };
    let scene = &scenario.problem.scene;
    match motion::fallback(
        robot,
        scene,
        &q0,
        &scenario.problem.goal,
        &orientation,
        &scenario.arm,
        ctx,
    ) {
        Ok((plan, mut arm)) => {
            let mut metrics = metrics::evaluate(scene, &plan.path, plan.times_s.as_deref());
            metrics.goal_error_m = plan.path.last().map(|p| (p - scenario.problem.goal).norm());
            arm.fallback = Some(motion::Fallback {
                planner: motion::FALLBACK_PLANNER,
                cause: first.to_string(),
            });
            Ok(Done {
                plan,
                metrics,
                arm: Some(arm),
            })
        }
        Err(ArmError::Stopped(e)) => Err(e),
        Err(e) => Err(PlanError::FallbackFailed {
            first: Box::new(first),
            fallback: Box::new(e),
        }),
    }
}

fn gate(scenario: &Scenario, plan: Plan) -> Result<Done, PlanError> {
    let scene = scenario.problem.agent_scene();
    let mut metrics = metrics::evaluate(&scene, &plan.path, plan.times_s.as_deref());
    metrics.goal_error_m = plan.path.last().map(|p| (p - scenario.problem.goal).norm());
    let c = metrics.min_clearance;
    let ends_at_goal = plan.path.last().is_some_and(|p| {
        (p - scenario.problem.goal).norm() <= scenario.problem.agent.goal_tolerance_m
    });
    if c.distance_m.is_nan() || c.distance_m <= 0.0 {
        return Err(PlanError::Unsafe {
            obstacle: c.obstacle.unwrap_or(0),
            clearance_m: c.distance_m,
        });
    }
    if !ends_at_goal {
        return Err(PlanError::GoalNotReached);
    }
    Ok(Done {
        plan,
        metrics,
        arm: None,
    })
}

/// How much slower a motion must be to bring joint velocities `velocity_ratio` and
/// accelerations `acceleration_ratio` times over their limits within them (with 5 % to spare).
fn slowdown_factor(velocity_ratio: f64, acceleration_ratio: f64) -> f64 {
    velocity_ratio.max(acceleration_ratio.sqrt()).max(1.0) * 1.05
}

/// Re-plans with the links taken into account (distal capsules, keep-out spheres for the
/// proximal links, slower when the joint limits were exceeded) this many times at most.
const ARM_REPLANS: usize = 4;

/// For an arm scenario: the arm plan of `done`'s TCP plan; when a link collides or the joint
/// limits are exceeded, the TCP plan is redone with the distal links as obstacles
/// ([`arm::with_distal_links`]) and, for joint limits, lower speed limits. Fails only if that
/// fails too, with both reasons.
fn arm_stage(
    scenario: &Scenario,
    planner: PlannerKind,
    ctx: &mut PlanContext,
    done: Done,
) -> Result<Done, PlanError> {
    let Some(robot) = &scenario.robot else {
        return Ok(done);
    };
    let scene = &scenario.problem.scene;
    ctx.stage = Stage::Ik;
    let first = match arm::arm_plan_within(robot, scene, &done.plan, &scenario.arm, ctx) {
        Ok(a) => {
            return Ok(Done {
                arm: Some(a),
                ..done
            });
        }
        // At t = 0 the arm is at its start pose, which no TCP re-plan changes (its code says
        // START_IN_COLLISION).
        Err(e @ (ArmError::Collision { t_s, .. } | ArmError::SelfCollision { t_s, .. }))
            if t_s <= 0.0 =>
        {
            return Err(PlanError::Arm(Box::new(e)));
        }
        Err(
            e @ (ArmError::Collision { .. }
            | ArmError::SelfCollision { .. }
            | ArmError::JointLimits { .. }),
        ) => e,
        Err(ArmError::Stopped(e)) => return Err(e),
        Err(e) => return Err(PlanError::Arm(Box::new(e))),
    };
    let failed = |replan: String| {
        PlanError::Arm(Box::new(ArmError::ReplanFailed {
            first: Box::new(first.clone()),
            replan,
        }))
    };
    let (mut derived, _) = arm::with_distal_links(robot, &scenario.problem, &scenario.arm)
        .map_err(|e| failed(e.to_string()))?;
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
            ArmError::Collision { link_index, .. } => !arm::is_distal(robot, *link_index),
            ArmError::SelfCollision { .. } => true,
            _ => false,
        };
        if let Some(e) = hit.take()
            && needs_keep_out(&e)
            && let Some(mut k) =
                arm::keep_out(robot, scene, &e, &scenario.problem.start, &scenario.arm)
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
        let plan = planner.planner().plan(&derived, ctx).map_err(|e| match e {
            // Out of time is out of time, whichever plan it happened in.
            PlanError::TimedOut { .. } | PlanError::Cancelled => e,
            e => failed(e.to_string()),
        })?;
        let checked = gate(scenario, plan).map_err(|e| failed(e.to_string()))?;
        ctx.stage = Stage::Replan;
        match arm::arm_plan_within(robot, scene, &checked.plan, &scenario.arm, ctx) {
            Ok(mut a) => {
                a.replanned = true;
                return Ok(Done {
                    arm: Some(a),
                    ..checked
                });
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
            Err(ArmError::Stopped(e)) => return Err(e),
            Err(e) => return Err(failed(e.to_string())),
        }
    }
    Err(failed(last))
}
