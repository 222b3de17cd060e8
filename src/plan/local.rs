//! The local planners and their simulation run (§3–4): traditional DWA, its Table 1
//! primary-weight variants, FC-DWA (fuzzy weights, §3.3.2) and FC-DWA guided by SDS key nodes
//! (§3.3.3, eq. 17 — armplan's default planner).
//!
//! A run (SPEC §3–5): the agent starts at rest at the start, facing its first target, and takes
//! control steps of `dt` with the moving obstacles moving, until it is within the goal tolerance
//! of the goal. Each executed step is checked exactly against the obstacles over the time it
//! takes ([`crate::geometry::Scene::swept_clearance`]). A run ends in success or in a named
//! failure: collision, stuck (no admissible velocity for `stuck_steps` steps), stalled (at rest
//! for `stall_steps` steps: a local minimum), step cap, or the context's time budget — never in
//! a silent stop.
//!
//! Table 1's primary-weight planners (the paper gives no numbers): the primary term weighs
//! [`PRIMARY_WEIGHT`] and the other three [`SECONDARY_WEIGHT`] each.

use super::dwa::{AgentState, Dwa};
use super::fuzzy::{self, Weights};
use super::guided::Targets;
use super::sds;
use super::{Plan, PlanContext, PlanError, Planner, Problem};
use crate::geometry::Scene;

/// Weight of the primary term in the Table 1 planners.
pub const PRIMARY_WEIGHT: f64 = 0.4;
/// Weight of each other term in the Table 1 planners.
pub const SECONDARY_WEIGHT: f64 = 0.05;

/// How the evaluation weights are set each step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Weighting {
    /// The problem's fixed DWA weights (traditional DWA).
    Fixed,
    /// Given fixed weights (Table 1 variants).
    Given(Weights),
    /// The fuzzy controller of Table 2 (FC-DWA).
    Fuzzy,
}

/// What the local planner heads for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Guidance {
    /// The final goal only.
    Goal,
    /// The SDS key nodes in order, then the goal (eq. 17).
    SdsKeyNodes,
}

/// One control step, as recorded in the plan's trace (the data behind Figs. 6, 10 and 11).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepRecord {
    pub t_s: f64,
    /// The agent's state at `t_s` (position, yaw, pitch, v, r, q).
    pub state: AgentState,
    pub weights: Weights,
    /// Clearance to the nearest obstacle at `t_s` (∞ without obstacles).
    pub clearance_m: f64,
    /// Index of the current target.
    pub target: usize,
    /// Admissible candidates this step (0: the agent braked).
    pub admissible: usize,
}

/// A DWA-family planner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalPlanner {
    pub name: &'static str,
    pub weighting: Weighting,
    pub guidance: Guidance,
}

impl Planner for LocalPlanner {
    fn name(&self) -> &'static str {
        self.name
    }

    fn plan(&self, problem: &Problem, ctx: &mut PlanContext) -> Result<Plan, PlanError> {
        simulate(problem, ctx, self.weighting, self.guidance)
    }
}

/// `problem` with only its static obstacles, and the map back to the original indices.
fn static_only(problem: &Problem) -> (Problem, Vec<usize>) {
    let (index, obstacles): (Vec<usize>, Vec<_>) = problem
        .scene
        .obstacles
        .iter()
        .enumerate()
        .filter(|(_, o)| o.is_static())
        .map(|(j, o)| (j, o.clone()))
        .unzip();
    let mut p = problem.clone();
    p.scene.obstacles = obstacles;
    (p, index)
}

/// The SDS global path over the static obstacles (the moving ones are the local planner's
/// business: where they are at t = 0 says nothing about where they will be).
fn global_path(problem: &Problem, ctx: &mut PlanContext) -> Result<sds::SdsResult, PlanError> {
    let (statics, index) = static_only(problem);
    let remap = |j: usize| index.get(j).copied().unwrap_or(j);
    sds::search(&statics, ctx).map_err(|e| match e {
        PlanError::StartInCollision { obstacle, depth_m } => PlanError::StartInCollision {
            obstacle: remap(obstacle),
            depth_m,
        },
        PlanError::GoalInCollision { obstacle, depth_m } => PlanError::GoalInCollision {
            obstacle: remap(obstacle),
            depth_m,
        },
        PlanError::PathInCollision {
            segment,
            obstacle,
            clearance_m,
            iterations,
        } => PlanError::PathInCollision {
            segment,
            obstacle: remap(obstacle),
            clearance_m,
            iterations,
        },
        other => other,
    })
}

/// Runs the local planner in closed loop.
///
/// # Errors
/// [`PlanError::StartInCollision`] (at t = 0), [`PlanError::GoalInCollision`] (inside a static
/// obstacle), the SDS errors for guided runs, [`PlanError::Collision`], [`PlanError::Stuck`],
/// [`PlanError::Stalled`], [`PlanError::StepCap`], [`PlanError::TimedOut`],
/// [`PlanError::Cancelled`].
pub fn simulate(
    problem: &Problem,
    ctx: &mut PlanContext,
    weighting: Weighting,
    guidance: Guidance,
) -> Result<Plan, PlanError> {
    let agent = &problem.agent;
    let params = &problem.params.dwa;
    let scene: Scene = problem.agent_scene();
    sds::check_endpoints(problem, &scene, 0.0).or_else(|e| match e {
        // A goal inside a moving obstacle at t = 0 is fine: it will have moved on.
        PlanError::GoalInCollision { obstacle, .. } if !scene.obstacles[obstacle].is_static() => {
            Ok(())
        }
        e => Err(e),
    })?;

    let (targets, global, key_nodes, sds_iterations, global_energy) = match guidance {
        Guidance::Goal => (vec![problem.goal], Vec::new(), Vec::new(), 0, Vec::new()),
        Guidance::SdsKeyNodes => {
            let g = global_path(problem, ctx)?;
            (
                g.key_nodes.clone(),
                g.path,
                g.key_nodes,
                g.iterations,
                g.energy,
            )
        }
    };
    let mut targets = Targets::new(targets, &problem.start);
    let subgoal_tolerance = params
        .subgoal_tolerance_m
        .unwrap_or(2.0 * agent.goal_tolerance_m);
    let mut dwa = Dwa::new(scene.clone(), *agent, *params);
    dwa.set_goal(problem.goal);
    let d_sense = params.d_sense_m.unwrap_or(dwa.dist_cap_m());
    let pitch_limit = params.pitch_limit_rad;

    let mut state = AgentState::at_rest_facing(problem.start, &targets.current(), pitch_limit);
    let mut t = 0.0;
    let mut plan = Plan {
        path: vec![problem.start],
        times_s: Some(vec![0.0]),
        iterations: 0,
        converged: true,
        energy: global_energy,
        key_nodes,
        global_path: global,
        global_iterations: sds_iterations,
        trace: Vec::new(),
    };
    let mut times = vec![0.0];
    let mut braked_for = 0;
    let mut resting_for = 0;
    let fail = |ctx: &mut PlanContext, mut plan: Plan, times: Vec<f64>, step: usize, e| {
        plan.times_s = Some(times);
        plan.iterations = step;
        plan.converged = false;
        ctx.partial = Some(Box::new(plan));
        Err(e)
    };
    for step in 0..params.max_steps {
        if (state.position - problem.goal).norm() <= agent.goal_tolerance_m {
            plan.times_s = Some(times);
            plan.iterations = step;
            return Ok(plan);
        }
        if let Err(e) = ctx.check() {
            return fail(ctx, plan, times, step, e);
        }
        targets.advance(&state.position, subgoal_tolerance);
        let target = targets.current();
        let clearance = scene.clearance_at(&state.position, t).distance_m;
        let weights = match weighting {
            Weighting::Fixed => params.weights,
            Weighting::Given(w) => w,
            Weighting::Fuzzy => {
                fuzzy::weights(targets.dist_goal(&state.position), clearance / d_sense)
            }
        };
        let decision = dwa.step(&state, t, &target, &weights);
        plan.trace.push(StepRecord {
            t_s: t,
            state,
            weights,
            clearance_m: clearance,
            target: targets.index(),
            admissible: decision.admissible,
        });
        let command = match decision.command {
            Some(c) => {
                braked_for = 0;
                c
            }
            None => {
                braked_for += 1;
                if braked_for >= params.stuck_steps {
                    let e = PlanError::Stuck {
                        t_s: t,
                        steps: braked_for,
                    };
                    return fail(ctx, plan, times, step, e);
                }
                dwa.brake(&state)
            }
        };
        let next = state.advance(command, agent.dt_s, pitch_limit);
        let t_next = (step + 1) as f64 * agent.dt_s;
        let swept = scene.swept_clearance(&state.position, t, &next.position, t_next);
        if swept.distance_m <= 0.0 {
            let e = PlanError::Collision {
                t_s: t_next,
                obstacle: swept.obstacle.unwrap_or(0),
            };
            return fail(ctx, plan, times, step, e);
        }
        // At rest: not moving and not turning (rotating in place is progress, SPEC §3).
        let at_rest = next.v_m_s == 0.0
            && next.position == state.position
            && next.yaw_rad == state.yaw_rad
            && next.pitch_rad == state.pitch_rad;
        resting_for = if at_rest { resting_for + 1 } else { 0 };
        if resting_for >= params.stall_steps {
            let e = PlanError::Stalled {
                since_s: t_next - resting_for as f64 * agent.dt_s,
            };
            return fail(ctx, plan, times, step, e);
        }
        state = next;
        t = t_next;
        plan.path.push(state.position);
        times.push(t);
    }
    let e = PlanError::StepCap {
        steps: params.max_steps,
    };
    fail(ctx, plan, times, params.max_steps, e)
}
