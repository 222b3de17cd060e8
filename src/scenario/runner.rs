//! Runs a scenario with a planner and measures the result the same way for every planner.

use std::time::{Duration, Instant};

use super::{Request, Scenario, Units};
use crate::motion;
use crate::motion::MotionError;
use crate::plan::metrics::{self, Metrics};
use crate::plan::{Plan, PlanContext, PlannerKind};
use crate::robot::arm::ArmPlan;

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
    pub result: Result<Done, MotionError>,
    /// On failure, what the planner had done (never counted as a plan).
    pub partial: Option<Box<Plan>>,
    /// The arm of an arm scenario.
    pub robot: Option<std::sync::Arc<crate::robot::Robot>>,
    /// Wall-clock planning time (planner plus safety gate).
    pub plan_time: Duration,
}

impl Run {
    pub fn outcome(&self) -> Result<&Done, &MotionError> {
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

/// Plans `scenario` with `planner` in `ctx`, then checks the plan independently of the planner
/// ([`metrics::gate`]: a path that is not clear becomes [`crate::plan::PlanError::Unsafe`], never a
/// success). An arm scenario goes through the arm-motion pipeline ([`motion::plan_arm`]): its
/// TCP plan becomes a timed joint trajectory checked link by link, re-planned or planned in
/// joint space when it must be; its failure is the run's.
pub fn run(scenario: &Scenario, planner: PlannerKind, ctx: PlanContext) -> Run {
    run_request(&scenario.name, &scenario.request, planner, ctx)
}

/// As [`run`], for a request that is not a file's (`name` names the run in reports).
pub fn run_request(
    name: &str,
    request: &Request,
    planner: PlannerKind,
    mut ctx: PlanContext,
) -> Run {
    let started = Instant::now();
    let result = match &request.robot {
        Some(robot) => motion::plan_arm(&request.problem, robot, &request.arm, planner, &mut ctx)
            .map(|m| Done {
                plan: m.plan,
                metrics: m.metrics,
                arm: Some(m.arm),
            }),
        None => ctx
            .check()
            .and_then(|()| planner.planner().plan(&request.problem, &mut ctx))
            .and_then(|plan| {
                metrics::gate(&request.problem, &plan).map(|metrics| Done {
                    plan,
                    metrics,
                    arm: None,
                })
            })
            .map_err(MotionError::from),
    };
    Run {
        scenario: name.to_owned(),
        planner,
        seed: ctx.seed,
        units: request.units,
        partial: if result.is_err() {
            ctx.partial.take()
        } else {
            None
        },
        robot: request.robot.clone(),
        result,
        plan_time: started.elapsed(),
    }
}

/// The pipeline's last stage before a response: a run's joint trajectory resampled uniformly
/// at the controller period `period_s` from the same spline (a period checked by
/// [`crate::validate::sample_period`]). A failed run, or one without an arm, is left as it is.
pub fn resample(run: &mut Run, request: &Request, period_s: f64) {
    if let (Ok(done), Some(robot)) = (run.result.as_mut(), request.robot.as_ref())
        && let Some(arm) = done.arm.as_mut()
    {
        arm.trajectory = arm.resampled(robot, &request.problem.scene, period_s);
    }
}
