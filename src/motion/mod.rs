//! The arm-motion pipeline above the point planners (`plan`) and the robot (`robot`): what is
//! tried, in which order, to turn an arm request into a checked joint trajectory.
//!
//! 0. The endpoints are checked once ([`prepare`], by [`arm::check_endpoints`]): the start
//!    configuration, the goal's IK solution and the kept orientation found there are used by
//!    every later stage — of this pipeline, and of an online session, which starts from the
//!    same preparation.
//! 1. The requested planner plans the tool tip (TCP), the plan passes the point gate
//!    ([`crate::plan::metrics::gate`]) and the arm follows by IK with the tool orientation kept
//!    ([`crate::robot::arm::arm_plan`]), re-planned with the links taken into account when a
//!    link hits something (`replan`). The point planners plan for the whole arm behind the
//!    tip ([`body`]); `sds` first tries the tip alone and keeps that plan when the arm follows
//!    it within every check (`tip_first`).
//! 2. When that fails for any reason but an invalid request (an end in collision or out of
//!    reach) or the deadline, the **joint-space fallback** ([`fallback`]) is tried within the
//!    same deadline: RRT-Connect in configuration space ([`joint_space`]), timed within the
//!    joint limits, and checked whole-arm exactly as any plan is. A plan it makes says so
//!    ([`Fallback`]).

pub mod body;
mod error;
pub mod joint_space;
mod replan;

pub use error::MotionError;

use std::sync::Arc;

use nalgebra::Point3;

use crate::geometry::Scene;
use crate::plan::metrics::{self, Metrics};
use crate::plan::{AgentParams, Plan, PlanContext, Planner, PlannerKind, Problem, Stage};
use crate::robot::arm::{self, ArmError, ArmOptions, ArmPlan};
use crate::robot::timing;
use crate::robot::{Joints, Robot};
use body::ArmBody;
use joint_space::{JointSpaceError, JointSpaceParams};

/// A planned arm motion: the TCP plan with its metrics and the checked arm plan.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmMotion {
    pub plan: Plan,
    pub metrics: Metrics,
    pub arm: ArmPlan,
}

/// The arm-motion pipeline (module docs) for `problem` with `robot`, the TCP planned by
/// `planner`, within `ctx`'s deadline. The CLI, the bench and the HTTP service all plan arms
/// through it.
///
/// # Errors
/// The endpoints' failure (`START_IN_COLLISION`, `GOAL_UNREACHABLE`, ...), the deadline, or
/// the requested planner's failure — with the fallback's too when it was tried
/// ([`MotionError::FallbackFailed`]).
pub fn plan_arm(
    problem: &Problem,
    robot: &Arc<Robot>,
    options: &ArmOptions,
    planner: PlannerKind,
    ctx: &mut PlanContext,
) -> Result<ArmMotion, MotionError> {
    ctx.stage = Stage::Ik;
    let Prepared { ends, options } = prepare(problem, robot, options)?;
    ctx.check_at(Stage::Ik)?;
    ctx.stage = Stage::Planning;
    if planner == PlannerKind::RrtConnect {
        // The joint-space planner asked for by name (a joint-space goal's default): the plan
        // the others fall back to, with no fallback of its own.
        let params = JointSpaceParams {
            max_samples: NAMED_MAX_SAMPLES,
            ..JointSpaceParams::default()
        };
        return match fallback_with(robot, &problem.scene, &ends, &options, ctx, &params) {
            Ok((plan, arm)) => {
                let mut metrics =
                    metrics::evaluate(&problem.scene, &plan.path, plan.times_s.as_deref());
                metrics.goal_error_m = plan.path.last().map(|p| (p - problem.goal).norm());
                Ok(ArmMotion { plan, metrics, arm })
            }
            Err(ArmError::Stopped(e)) => Err(e.into()),
            Err(e) => Err(e.into()),
        };
    }
    // The TCP is planned within the arm's reach with the kept orientation.
    let mut tip = problem.clone();
    tip.scene.workspace.ball = arm::reach(
        robot,
        &ends.start_rad,
        &ends.orientation,
        &problem.start,
        &problem.goal,
    );
    let problem = &tip;
    if planner == PlannerKind::Sds
        && let Some(done) = tip_first(problem, robot, &options, ctx)
    {
        return done;
    }
    // The point planners plan for the whole arm behind the TCP ([`body`]).
    let outer = ctx.body.replace(Arc::new(ArmBody::new(
        Arc::clone(robot),
        ends.start_rad,
        ends.orientation,
        options.safety_margin_m,
        problem.scene.clone(),
    )));
    let result = planner
        .planner()
        .plan(problem, ctx)
        .and_then(|plan| metrics::gate(problem, &plan).map(|m| (plan, m)))
        .map_err(MotionError::from)
        .and_then(|done| replan::arm_stage(problem, robot, &options, planner, ctx, done));
    ctx.body = outer;
    match result {
        Err(first) if may_fall_back(&first, &options) => {
            ctx.stage = Stage::Replan;
            match fallback(robot, &problem.scene, &ends, &options, ctx) {
                Ok((plan, mut arm)) => {
                    // The TCP's clearance is to the obstacles' surfaces: the fallback plans the
                    // arm, whose real geometry (the tool's included) the whole-arm check holds
                    // to the safety margin.
                    let mut metrics =
                        metrics::evaluate(&problem.scene, &plan.path, plan.times_s.as_deref());
                    metrics.goal_error_m = plan.path.last().map(|p| (p - problem.goal).norm());
                    arm.fallback = Some(Fallback {
                        planner: FALLBACK_PLANNER,
                        cause: first.to_string(),
                        code: first.code(),
                        reason: first.reason(),
                    });
                    Ok(ArmMotion { plan, metrics, arm })
                }
                Err(ArmError::Stopped(e)) => Err(e.into()),
                Err(e) => Err(MotionError::FallbackFailed {
                    first: Box::new(first),
                    fallback: Box::new(e),
                }),
            }
        }
        result => result,
    }
}

/// SDS for the tool tip alone, and the arm's motion along it (stage 1 before the body's
/// term): the plan when the arm follows it within every check at once; `None` when it does
/// not (any arm failure, or SDS's), and the pipeline plans again for the whole arm.
///
/// Ours: SDS's body term ([`crate::plan::sds`]: every node's posture solved and the links'
/// probes priced at every candidate move) is what makes the global path go round what the
/// links would hit, and it costs several times the tip's search. Where the tip's own path
/// already takes the whole arm through with the margin — certified by the same whole-arm
/// check every plan gets — that cost buys nothing, so the tip is tried first. The result is
/// deterministic (the same request takes the same branch); a request it does not settle is
/// planned exactly as without it, at the price of the tip's search and the check's way to its
/// first failure.
fn tip_first(
    problem: &Problem,
    robot: &Arc<Robot>,
    options: &ArmOptions,
    ctx: &mut PlanContext,
) -> Option<Result<ArmMotion, MotionError>> {
    use crate::plan::PlanError;
    let outer = ctx.body.take();
    let planned = Planner::plan(&crate::plan::sds::Sds, problem, ctx)
        .and_then(|plan| metrics::gate(problem, &plan).map(|m| (plan, m)));
    ctx.body = outer;
    let (plan, metrics) = match planned {
        Ok(done) => done,
        Err(e @ (PlanError::TimedOut { .. } | PlanError::Cancelled)) => return Some(Err(e.into())),
        Err(_) => return None,
    };
    ctx.stage = Stage::Ik;
    match arm::arm_plan_within(robot, &problem.scene, &plan, options, ctx) {
        Ok(arm) => Some(Ok(ArmMotion {
            plan: replan::as_executed(&problem.scene, plan),
            metrics,
            arm,
        })),
        Err(e @ ArmError::Stopped(_)) => Some(Err(e.into())),
        Err(_) => {
            ctx.stage = Stage::Planning;
            None
        }
    }
}

/// What the pipeline's first stage found: the endpoints, and the options every later stage
/// starts from.
#[derive(Debug, Clone)]
pub struct Prepared {
    pub ends: arm::Endpoints,
    /// The request's options with the start configuration and the kept orientation found.
    pub options: ArmOptions,
}

/// The pipeline's first stage, shared by every arm request and every online session
/// (module docs, 0): the endpoints checked for the whole arm ([`arm::check_endpoints`]).
///
/// # Errors
/// `START_IN_COLLISION`, `GOAL_IN_COLLISION`, `GOAL_UNREACHABLE`, `NO_IK_SOLUTION`, ... with
/// the reason.
pub fn prepare(
    problem: &Problem,
    robot: &Arc<Robot>,
    options: &ArmOptions,
) -> Result<Prepared, MotionError> {
    let ends = arm::check_endpoints(
        robot,
        &problem.scene,
        &problem.start,
        &problem.goal,
        options,
    )?;
    // Every later stage starts from the configuration and orientation found here.
    let options = ArmOptions {
        start_joints_rad: Some(ends.start_rad),
        orientation: Some(ends.orientation.start),
        ..*options
    };
    Ok(Prepared { ends, options })
}

/// The waits (s) after which the fallback plans around where the moving obstacles go next.
pub const LATER_WAITS_S: [f64; 7] = [0.5, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0];

/// How a joint path is timed: (slowdown factor, wait at the start in s).
type Timing = (f64, f64);

/// Where the fallback plans around the moving obstacles: from this time (s), this fraction of
/// the window; `None` in a strategy: around the static obstacles only.
type Window = (f64, f64);

/// How long the fallback may wait at the start before the static-only path, in steps of
/// [`WAIT_STEP_S`]: up to 10 s.
pub const WAIT_STEPS: usize = 40;
pub const WAIT_STEP_S: f64 = 0.25;

/// The timed joint path `q` at times `t` (TCP positions `tcp`) slowed down by `slowdown`, after
/// holding the start configuration for `wait_s` (knots every 0.1 s while it waits, so that the
/// spline through them stays at the start).
fn waited(
    q: &[Joints],
    t: &[f64],
    tcp: &[Point3<f64>],
    slowdown: f64,
    wait_s: f64,
) -> (Vec<Joints>, Vec<f64>, Vec<Point3<f64>>) {
    let holds = if wait_s > 0.0 {
        (wait_s / 0.1).ceil() as usize
    } else {
        0
    };
    let mut qs = Vec::with_capacity(q.len() + holds);
    let mut ts = Vec::with_capacity(q.len() + holds);
    let mut ps = Vec::with_capacity(q.len() + holds);
    if let (Some(q0), Some(p0)) = (q.first(), tcp.first()) {
        for k in 0..holds {
            qs.push(*q0);
            ts.push(wait_s * k as f64 / holds as f64);
            ps.push(*p0);
        }
    }
    qs.extend_from_slice(q);
    ts.extend(t.iter().map(|t| wait_s + t * slowdown));
    ps.extend_from_slice(tcp);
    (qs, ts, ps)
}

/// The name the joint-space fallback goes by in responses and reports.
pub const FALLBACK_PLANNER: &str = "rrt-connect";

pub use crate::robot::arm::Fallback;

/// Longest joint-space steps between the points the fallback's path is timed through, as
/// the arm-travel bound of [`Robot::travel_bound_m`] (m): the joint spline through them stays
/// close to the certified straight segments — the first, and where its spline strays into an
/// obstacle or the arm, the next. Every point costs an exact whole-arm query: on
/// MotionBenchMaker (21 problems per robot), 10 mm made the points' check half the UR5's plan
/// time, 30 mm took the median from 533 to 340 ms (Panda 95 to 68 ms) with the same problems
/// solved, and 100 mm lost one to a spline that strayed into a shelf. At 60 mm (with the
/// hulls' bounds and 0.8 m tree steps) the UR5's check takes 11 instead of 16 ms at the median
/// and the motions are no longer; one Panda spline of 350 strayed into a box, which the 15 mm
/// timing of the same path clears.
const TIMING_STEPS_M: [f64; 2] = [0.06, 0.015];

/// Most capsules one moving obstacle's sweep may take ([`Scene::swept`]).
const SWEEP_PIECES: usize = 32;

/// The joint-space fallback from the start configuration `q_start` to the TCP `goal` with the
/// tool at `orientation`: RRT-Connect ([`joint_space::rrt_connect`]), the path timed
/// time-optimally within the (scaled) joint limits and checked whole-arm against the obstacles
/// at the times they are reached ([`arm::checked_motion`]) — the check every plan gets, so
/// what it returns is safe whichever way it was found. With moving obstacles, first planned
/// around everywhere they go during a window (1.5 times the straight joint-space move's
/// time-optimal duration plus 0.2 s, [`Scene::swept`]), then half and a quarter of it (what
/// they sweep later may have blocked the start, which the arm leaves early); if that finds
/// nothing safe, around the static obstacles only, the path then tried at its fastest and 1.6
/// and 2.5 times slower (the moving obstacles are elsewhere at other times) and after waiting
/// at the start ([`WAIT_STEPS`] × [`WAIT_STEP_S`]); last, around where they go during half the
/// window after a wait ([`LATER_WAITS_S`]).
///
/// Between the checked endpoints `ends` ([`arm::check_endpoints`]: the start configuration
/// and the goal's IK solution with the tool at the kept orientation). Returns the point plan
/// of the TCP (the trajectory's TCP positions and times) and the arm plan.
///
/// # Errors
/// [`ArmError::Stopped`] at the deadline; otherwise an [`ArmError`] naming why no
/// joint-space plan was found: what the first motion that reached the exact check ran into,
/// else why no path was found.
pub fn fallback(
    robot: &Robot,
    scene: &Scene,
    ends: &arm::Endpoints,
    options: &ArmOptions,
    ctx: &PlanContext,
) -> Result<(Plan, ArmPlan), ArmError> {
    fallback_with(
        robot,
        scene,
        ends,
        options,
        ctx,
        &JointSpaceParams::default(),
    )
}

/// Most samples of `rrt-connect` asked for by name (a joint-space goal's planner, every MoveIt
/// request's): four times the fallback's. It is then the request's only planner, and a
/// cluttered cell's narrow passages need the samples (MotionBenchMaker's Panda `cage`
/// problems: 4 of 10 solved within 4,000, 8 of 10 within 16,000); the deadline still bounds
/// the search, and a search cut by it fails whatever it had found.
pub const NAMED_MAX_SAMPLES: usize = 16_000;

/// [`fallback`] with the joint-space planner's parameters `params`.
///
/// # Errors
/// As [`fallback`].
pub fn fallback_with(
    robot: &Robot,
    scene: &Scene,
    ends: &arm::Endpoints,
    options: &ArmOptions,
    ctx: &PlanContext,
    params: &JointSpaceParams,
) -> Result<(Plan, ArmPlan), ArmError> {
    ctx.check_at(Stage::Ik).map_err(ArmError::Stopped)?;
    let (q_start, q_goal) = (&ends.start_rad, ends.goal_rad);
    let limits = options.limits(robot);
    let duration = |q: &[Joints]| {
        timing::time_optimal(q, &limits)
            .ok()
            .and_then(|t| t.last().copied())
            .unwrap_or(0.0)
    };
    let window_s = 1.5 * duration(&densified(robot, &[*q_start, q_goal], TIMING_STEPS_M[0])) + 0.2;
    let params = *params;
    let moving = scene.has_moving();
    // (window, timings): around where the moving obstacles go during the window
    // and shorter ones; `None`: around the static ones only, the path then timed at its
    // fastest and slower. Each planning scene is built only when its turn comes, and every
    // candidate motion gets the exact check.
    //
    // The static-only path is also tried after waiting at the start: a shuttling obstacle that
    // crosses its way now has passed a moment later (the wait is checked like the motion).
    let waits: Vec<Timing> = [(1.0, 0.0), (1.6, 0.0), (2.5, 0.0)]
        .into_iter()
        .chain((1..=WAIT_STEPS).map(|k| (1.0, k as f64 * WAIT_STEP_S)))
        .collect();
    //
    // Last, around where the moving obstacles go during half the window after a wait at the
    // start (the wait and the motion timed from it): they may be out of the way later.
    let later: Vec<[Timing; 1]> = LATER_WAITS_S.iter().map(|&d| [(1.0, d)]).collect();
    let mut strategies: Vec<(Option<Window>, &[Timing])> = if moving {
        vec![
            (Some((0.0, 1.0)), &[(1.0, 0.0)]),
            (Some((0.0, 0.5)), &[(1.0, 0.0)]),
            (Some((0.0, 0.25)), &[(1.0, 0.0)]),
            (None, &waits),
        ]
    } else {
        vec![(Some((0.0, 1.0)), &[(1.0, 0.0)])]
    };
    if moving {
        strategies.extend(later.iter().map(|t| (Some((t[0].1, 0.5)), t.as_slice())));
    }
    let mut last = ArmError::NoJointPath("no strategy".to_owned());
    // What the first motion that reached the exact check ran into: the most telling failure
    // (later strategies wait or plan around less; their failures say less about the request).
    let mut first_checked: Option<ArmError> = None;
    for (window, slowdowns) in strategies {
        let planning_scene = match window {
            _ if !moving => std::borrow::Cow::Borrowed(scene),
            Some((from, f)) => {
                std::borrow::Cow::Owned(scene.swept(from, from + f * window_s, SWEEP_PIECES))
            }
            None => std::borrow::Cow::Owned(scene.static_only()),
        };
        let path = match joint_space::rrt_connect(
            robot,
            &planning_scene,
            q_start,
            &q_goal,
            options.safety_margin_m,
            &params,
            ctx,
        ) {
            Ok(path) => path,
            Err(JointSpaceError::Stopped(p)) => return Err(ArmError::Stopped(p)),
            Err(e) => {
                last = ArmError::NoJointPath(e.to_string());
                continue;
            }
        };
        // Timed through points `TIMING_STEPS_M[0]` apart; where the spline through them strays
        // into an obstacle or the arm itself, again through points closer together (the
        // spline then keeps closer to the certified segments).
        for &step_m in &TIMING_STEPS_M {
            ctx.check_at(Stage::Timing).map_err(ArmError::Stopped)?;
            let q = densified(robot, &path, step_m);
            let t = timing::time_optimal(&q, &limits)
                .map_err(|e| ArmError::NoJointPath(format!("timing failed: {e}")))?;
            let tcp: Vec<Point3<f64>> = q
                .iter()
                .map(|q| Point3::from(robot.tcp_pose(q).translation.vector))
                .collect();
            let mut strayed = false;
            for &(slowdown, wait_s) in slowdowns {
                let (q, t_slow, tcp) = waited(&q, &t, &tcp, slowdown, wait_s);
                match arm::checked_motion(robot, scene, &q, &t_slow, &tcp, false, options, ctx) {
                    Ok(a) => {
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
                            postures: Vec::new(),
                        };
                        return Ok((plan, a));
                    }
                    Err(e @ ArmError::Stopped(_)) => return Err(e),
                    Err(e) => {
                        strayed |= matches!(
                            e,
                            ArmError::Collision { .. } | ArmError::SelfCollision { .. }
                        );
                        first_checked.get_or_insert(e);
                    }
                }
            }
            if !strayed {
                break;
            }
        }
    }
    Err(first_checked.unwrap_or(last))
}

/// The paper's agent at the `arm-paper` scene's scale (design §7: Table 3 with its lengths
/// times 0.03 — 60 mm/s, 24 mm/s², 1.5 mm/s resolution, angles and times unchanged), the
/// tool radius as its radius and a 15 mm goal tolerance.
pub fn arm_paper_agent(robot: &Robot) -> AgentParams {
    let table3 = AgentParams::default();
    let scale = 0.03;
    AgentParams {
        radius_m: robot.tool_radius_m,
        goal_tolerance_m: 0.015,
        v_min_m_s: table3.v_min_m_s * scale,
        v_max_m_s: table3.v_max_m_s * scale,
        accel_m_s2: table3.accel_m_s2 * scale,
        v_resolution_m_s: table3.v_resolution_m_s * scale,
        ..table3
    }
}

/// The local planner's limits for an arm (design §7): the `arm-paper` agent
/// ([`arm_paper_agent`]) made `k` times faster — speeds and turn rates × k, accelerations × k²,
/// the control step, the prediction horizon and the grids' spacing in time ÷ k
/// ([`AgentParams::time_scaled`]) — with `k` the largest factor that keeps the TCP within the
/// speed and acceleration the joint limits allow ([`Robot::tcp_limits`]) times the request's
/// `velocity_scaling` and `acceleration_scaling`. So the window keeps its samples (Table 3's
/// 36 candidates), the horizon keeps covering the braking distance by Table 3's ratio (3 s
/// against 2.5 s), and against static obstacles the path is the `arm-paper` agent's, `k`
/// times faster; the turn radius at full speed stays 5.7 obstacle radii of 30 mm. A plan that
/// still exceeds the joint limits somewhere is re-planned slower by the arm check.
pub fn arm_agent(robot: &Robot, velocity_scaling: f64, acceleration_scaling: f64) -> AgentParams {
    let base = arm_paper_agent(robot);
    let limits = robot.tcp_limits;
    let by_speed = velocity_scaling * limits.speed_m_s / base.v_max_m_s;
    let by_accel = (acceleration_scaling * limits.accel_m_s2 / base.accel_m_s2).sqrt();
    let k = by_speed.min(by_accel);
    if k.is_finite() && k > 0.0 {
        base.time_scaled(k)
    } else {
        base
    }
}

/// `path` with points inserted so that no step moves the arm more than `step_m`.
fn densified(robot: &Robot, path: &[Joints], step_m: f64) -> Vec<Joints> {
    let mut out = Vec::with_capacity(path.len());
    for pair in path.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        let pieces = (robot.travel_bound_m(&a, &b) / step_m).ceil().max(1.0) as usize;
        for k in 0..pieces {
            let s = k as f64 / pieces as f64;
            out.push(Joints::from_fn(a.len(), |j| a[j] + (b[j] - a[j]) * s));
        }
    }
    out.extend(path.last().copied());
    out
}

/// Whether the joint-space fallback may be tried after `e` with `options`: when they allow it
/// ([`ArmOptions::fallback`]), and not for an invalid request (an end in collision, out of
/// reach, no IK for an end, mismatched start joints) nor when out of time.
pub fn may_fall_back(e: &MotionError, options: &ArmOptions) -> bool {
    use crate::plan::Code;
    options.fallback
        && matches!(e.code(), Code::PlanningFailed | Code::NoIkSolution)
        && !matches!(
            e,
            MotionError::Arm(a) if matches!(**a, ArmError::Start(_) | ArmError::Goal(_))
        )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_waited_path_holds_the_start_then_runs_shifted_and_slowed() {
        let q = [
            Joints::zeros(6),
            Joints::splat(6, 0.1),
            Joints::splat(6, 0.3),
        ];
        let t = [0.0, 0.5, 1.0];
        let tcp = [
            Point3::origin(),
            Point3::new(0.1, 0.0, 0.0),
            Point3::new(0.2, 0.0, 0.0),
        ];
        let (qs, ts, ps) = waited(&q, &t, &tcp, 2.0, 0.75);
        assert_eq!(qs.len(), ts.len());
        assert_eq!(qs.len(), ps.len());
        assert!(ts.windows(2).all(|w| w[1] > w[0]), "times increase: {ts:?}");
        let start = ts.iter().position(|&x| x >= 0.75).expect("the motion");
        assert!(start >= 8, "knots while waiting: {start}");
        assert!(qs[..=start].iter().all(|x| *x == q[0]), "held at the start");
        assert!((ts.last().copied().expect("end") - (0.75 + 2.0)).abs() < 1e-12);
        assert_eq!(qs.last(), q.last());
        // No wait, no slowdown: the path itself.
        let (qs, ts, _) = waited(&q, &t, &tcp, 1.0, 0.0);
        assert_eq!((qs.as_slice(), ts.as_slice()), (&q[..], &t[..]));
    }

    #[test]
    fn the_arm_agent_is_the_paper_agent_made_faster_within_the_tcp_limits() {
        let r = Robot::bundled().expect("loads");
        let paper = arm_paper_agent(&r);
        let agent = arm_agent(&r, 1.0, 1.0);
        let k = agent.v_max_m_s / paper.v_max_m_s;
        assert!(
            k > 1.0,
            "a real arm is faster than the paper's proportions: {k}"
        );
        assert!(agent.v_max_m_s <= r.tcp_limits.speed_m_s * (1.0 + 1e-12));
        assert!(agent.accel_m_s2 <= r.tcp_limits.accel_m_s2 * (1.0 + 1e-12));
        // Time scaled: accelerations by k², the step and the horizon by 1/k, the same window.
        assert!((agent.accel_m_s2 / paper.accel_m_s2 - k * k).abs() < 1e-9);
        assert!((agent.dt_s * k - paper.dt_s).abs() < 1e-12);
        assert!((agent.predict_time_s * k - paper.predict_time_s).abs() < 1e-12);
        assert!(
            (agent.v_resolution_m_s / agent.accel_m_s2 / agent.dt_s
                - paper.v_resolution_m_s / paper.accel_m_s2 / paper.dt_s)
                .abs()
                < 1e-12
        );
        assert!(agent.validate().is_ok());
        // Scaled down by the request's factors.
        let half = arm_agent(&r, 0.5, 0.25);
        assert!((half.v_max_m_s - 0.5 * agent.v_max_m_s).abs() < 1e-9 * agent.v_max_m_s);
        assert!((agent.time_scaled(1.0 / k).v_max_m_s - paper.v_max_m_s).abs() < 1e-12);
    }
}
