//! Runs a scenario with a planner and measures the result the same way for every planner.

use std::time::{Duration, Instant};

use super::{Scenario, Units};
use crate::plan::metrics::{self, Metrics};
use crate::plan::{Plan, PlanContext, PlanError, PlannerKind};
use crate::robot::arm::{self, ArmPlan};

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
    let result = planner
        .planner()
        .plan(&scenario.problem, &mut ctx)
        .and_then(|plan| gate(scenario, plan));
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

fn gate(scenario: &Scenario, plan: Plan) -> Result<Done, PlanError> {
    let scene = scenario.problem.agent_scene();
    let metrics = metrics::evaluate(&scene, &plan.path, plan.times_s.as_deref());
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
    let arm = match &scenario.robot {
        Some(robot) => {
            Some(arm::arm_plan(robot, &scenario.problem.scene, &plan).map_err(PlanError::Arm)?)
        }
        None => None,
    };
    Ok(Done { plan, metrics, arm })
}
