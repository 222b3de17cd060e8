//! The local planners and their simulation run (§3–4): traditional DWA, its Table 1
//! primary-weight variants, FC-DWA (fuzzy weights, §3.3.2) and FC-DWA guided by SDS key nodes
//! (§3.3.3, eq. 17 — armplan's default planner).
//!
//! A run (design §3–5): the agent starts at rest at the start, facing its first target, and takes
//! control steps of `dt` with the moving obstacles moving, until it is within the goal tolerance
//! of the goal. Each executed step is checked exactly against the obstacles over the time it
//! takes ([`crate::geometry::Scene::swept_clearance`]). A run ends in success or in a named
//! failure: collision, stuck (no admissible velocity for `stuck_steps` steps), stalled (at rest
//! for `stall_steps` steps: a local minimum), step cap, or the context's time budget — never in
//! a silent stop.
//!
//! Table 1's primary-weight planners (the paper gives no numbers): the primary term weighs
//! [`PRIMARY_WEIGHT`] and the other three [`SECONDARY_WEIGHT`] each.

use nalgebra::Point3;

use super::dwa::{AgentState, Aim, Dwa};
use super::fuzzy::{self, Weights};
use super::guard::BodyGuard;
use super::guided::Targets;
use super::problem::AgentParams;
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
    p.scene.obstacles = obstacles.into();
    (p, index)
}

/// The SDS global path over the static obstacles (the moving ones are the local planner's
/// business: where they are at t = 0 says nothing about where they will be).
pub(crate) fn global_path(
    problem: &Problem,
    ctx: &mut PlanContext,
) -> Result<sds::SdsResult, PlanError> {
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
    let lookahead_m = agent.v_max_m_s * agent.predict_time_s;
    let pitch_limit = params.pitch_limit_rad;

    let mut state = AgentState::at_rest_facing(problem.start, &targets.current(), pitch_limit);
    let mut t = 0.0;
    // With a body behind the tip, the window's choices are screened for it (module docs of
    // `guard`).
    let mut guard = ctx.body.clone().and_then(BodyGuard::new);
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
        postures: Vec::new(),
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
            // Within the tolerance: the final approach takes the agent to the goal itself, at
            // rest (`goal_tolerance` only switches to it).
            match final_approach(&state, t, &problem.goal, agent, &scene) {
                Ok(approach) => {
                    for (p, ta) in approach {
                        plan.path.push(p);
                        times.push(ta);
                    }
                }
                Err(e) => return fail(ctx, plan, times, step, e),
            }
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
        let aim = match params.aim {
            Aim::Target => target,
            Aim::Lookahead => targets.ahead(&state.position, lookahead_m),
        };
        let decision = dwa.step(&state, t, &aim, &weights);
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
                match guard.as_mut() {
                    Some(g) => g.screen(&dwa, &state, t, c, agent, pitch_limit),
                    None => c,
                }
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
                dwa.fallback(&state)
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
        // At rest: not moving and not turning (rotating in place is progress, design §3).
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
        if let Some(g) = guard.as_mut() {
            g.follow(&state.position);
        }
        plan.path.push(state.position);
        times.push(t);
    }
    let e = PlanError::StepCap {
        steps: params.max_steps,
    };
    fail(ctx, plan, times, params.max_steps, e)
}

/// Most control steps a final approach may take.
const MAX_APPROACH_STEPS: usize = 100_000;

/// The final approach from `state` (at time `t0`, within the goal tolerance) to `goal`, at rest:
/// a cubic Hermite curve from the position and velocity now to the goal at zero velocity over
/// the shortest duration `T` (a whole number of control steps) whose acceleration — linear in
/// time on a cubic, so largest at an end — stays within `accel` and whose speed stays within
/// `v_max` at every control step. Returned as the points after `state`, one per control step,
/// the last exactly `goal`; each step is checked exactly against the obstacles over the time
/// it takes (as every executed step is), else [`PlanError::GoalApproachBlocked`]; where no
/// duration within [`MAX_APPROACH_STEPS`] keeps the limits, [`PlanError::StepCap`].
///
/// The curve leaves the dynamic window's heading model (it is a short Cartesian blend inside
/// the goal tolerance); the arm pipeline checks its joint limits like the rest of the motion.
pub(crate) fn final_approach(
    state: &AgentState,
    t0: f64,
    goal: &Point3<f64>,
    agent: &AgentParams,
    scene: &Scene,
) -> Result<Vec<(Point3<f64>, f64)>, PlanError> {
    let dt = agent.dt_s;
    let p0 = state.position;
    let v0 = state.velocity();
    let delta = goal - p0;
    if delta.norm() == 0.0 && state.v_m_s == 0.0 {
        return Ok(Vec::new());
    }
    // p(s) = h00 p0 + h10 T v0 + h01 goal, s = τ / T.
    let at = |s: f64, big_t: f64| {
        let (s2, s3) = (s * s, s * s * s);
        p0 + v0 * (big_t * (s3 - 2.0 * s2 + s)) + delta * (3.0 * s2 - 2.0 * s3)
    };
    let speed = |s: f64, big_t: f64| {
        ((v0 * (big_t * (3.0 * s * s - 4.0 * s + 1.0))) + delta * (6.0 * s - 6.0 * s * s)).norm()
            / big_t
    };
    let feasible = |steps: usize| {
        let big_t = steps as f64 * dt;
        let a_start = (delta * 6.0 - v0 * (4.0 * big_t)).norm() / (big_t * big_t);
        let a_end = (-delta * 6.0 + v0 * (2.0 * big_t)).norm() / (big_t * big_t);
        let tol = 1e-9 * agent.accel_m_s2.max(agent.v_max_m_s);
        a_start <= agent.accel_m_s2 + tol
            && a_end <= agent.accel_m_s2 + tol
            && (1..steps).all(|k| speed(k as f64 / steps as f64, big_t) <= agent.v_max_m_s + tol)
    };
    // None within the cap: no approach, rather than one that breaks the limits. A TCP
    // already faster than `v_max` (online, after an evasion; never from the window) is the
    // window's to brake first: its approach would be one that breaks them at once.
    let too_fast = v0.norm() > agent.v_max_m_s * (1.0 + 1e-9);
    let steps = if too_fast {
        None
    } else {
        (1..=MAX_APPROACH_STEPS).find(|&k| feasible(k))
    }
    .ok_or(PlanError::StepCap {
        steps: MAX_APPROACH_STEPS,
    })?;
    let big_t = steps as f64 * dt;
    let mut out = Vec::with_capacity(steps);
    let (mut prev, mut t_prev) = (p0, t0);
    for k in 1..=steps {
        let p = if k == steps {
            *goal
        } else {
            at(k as f64 / steps as f64, big_t)
        };
        let t = t0 + k as f64 * dt;
        let swept = scene.swept_clearance(&prev, t_prev, &p, t);
        if swept.distance_m <= 0.0 {
            return Err(PlanError::GoalApproachBlocked {
                t_s: t,
                obstacle: swept.obstacle.unwrap_or(0),
            });
        }
        out.push((p, t));
        (prev, t_prev) = (p, t);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Obstacle, Workspace};

    fn scene(obstacles: Vec<Obstacle>) -> Scene {
        Scene {
            workspace: Workspace::new(Point3::origin(), Point3::new(10.0, 10.0, 10.0)),
            obstacles: obstacles.into(),
        }
    }

    fn moving_at(p: [f64; 3], v: f64) -> AgentState {
        AgentState {
            position: Point3::from(p),
            yaw_rad: 0.0,
            pitch_rad: 0.0,
            v_m_s: v,
            r_rad_s: 0.0,
            q_rad_s: 0.0,
        }
    }

    #[test]
    fn the_final_approach_ends_at_the_goal_at_rest_within_the_limits() {
        let agent = AgentParams::default();
        // 0.4 m short of the goal, at 1 m/s, heading 90° off (along x, the goal along y).
        let state = moving_at([5.0, 5.0, 5.0], 1.0);
        let goal = Point3::new(5.0, 5.4, 5.0);
        let out = final_approach(&state, 3.0, &goal, &agent, &scene(vec![])).expect("free");
        let (last, t_last) = *out.last().expect("points");
        assert_eq!(last, goal);
        assert!((t_last - (3.0 + out.len() as f64 * agent.dt_s)).abs() < 1e-9);
        // Second differences of the samples stay within the acceleration limit (a cubic's
        // acceleration is linear: largest at the ends), and the speed within v_max.
        let mut points = vec![state.position];
        points.extend(out.iter().map(|(p, _)| *p));
        let dt = agent.dt_s;
        for w in points.windows(2) {
            assert!((w[1] - w[0]).norm() / dt <= agent.v_max_m_s + 1e-9);
        }
        for w in points.windows(3) {
            let a = (w[2].coords - w[1].coords * 2.0 + w[0].coords).norm() / (dt * dt);
            assert!(a <= agent.accel_m_s2 * 1.05 + 1e-9, "{a}");
        }
    }

    #[test]
    fn aiming_ahead_arrives_sooner_than_closing_in_on_the_goal_from_the_predictions_end() {
        let run = |aim: Aim| {
            let mut p = Problem::in_paper_cube(
                vec![],
                Point3::new(1.0, 1.0, 5.0),
                Point3::new(6.0, 2.0, 5.0),
            )
            .expect("valid");
            p.params.dwa.aim = aim;
            let plan = simulate(
                &p,
                &mut PlanContext::default(),
                Weighting::Fuzzy,
                Guidance::Goal,
            )
            .expect("arrives");
            assert_eq!(plan.path.last(), Some(&p.goal));
            *plan.times_s.expect("timed").last().expect("times")
        };
        let (target, ahead) = (run(Aim::Target), run(Aim::Lookahead));
        // Table 3's 3 s horizon: from the predictions' end the goal is closed in on with that
        // time constant; aiming ahead, the agent brakes into it.
        assert!(ahead < 0.8 * target, "{ahead} s against {target} s");
    }

    #[test]
    fn a_blocked_final_approach_is_its_own_failure() {
        let agent = AgentParams::default();
        let state = moving_at([5.0, 5.0, 5.0], 0.0);
        let goal = Point3::new(5.4, 5.0, 5.0);
        let wall = scene(vec![Obstacle::fixed(Point3::new(5.2, 5.0, 5.0), 0.05)]);
        let e = final_approach(&state, 0.0, &goal, &agent, &wall).expect_err("blocked");
        assert!(
            matches!(e, PlanError::GoalApproachBlocked { obstacle: 0, .. }),
            "{e}"
        );
        assert_eq!(e.reason(), "GOAL_APPROACH_BLOCKED");
    }

    #[test]
    fn no_final_approach_breaks_the_limits() {
        let agent = AgentParams::default();
        let goal = Point3::new(5.01, 5.0, 5.0);
        let clear = scene(vec![]);
        // Within the limits: an approach, every step within the speed limit.
        let ok = moving_at([5.0, 5.0, 5.0], agent.v_max_m_s);
        let points = final_approach(&ok, 0.0, &goal, &agent, &clear).expect("feasible");
        assert_eq!(points.last().map(|p| p.0), Some(goal));
        // Faster than the TCP may go (an arm that just evaded): none, not a 100 000-step
        // curve that starts above the speed limit.
        let fast = moving_at([5.0, 5.0, 5.0], 3.0 * agent.v_max_m_s);
        let e = final_approach(&fast, 0.0, &goal, &agent, &clear).expect_err("infeasible");
        assert!(matches!(e, PlanError::StepCap { .. }), "{e}");
    }
}
