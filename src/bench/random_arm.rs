//! Random arm requests nobody tuned for, and the independent checks of what a controller would
//! receive (issue 12's report; `armplan bench --random-arm N`).
//!
//! Scene `i` of suite seed `s` is drawn from `ChaCha8Rng` seeded with `s` and `i`, on the
//! bundled arm (or the robot of `armplan bench --random-arm N --robot URDF`), as HTTP plan requests turned into scenarios by the service's own conversion (so
//! with the defaults a user gets: planner, agent, margin, kept tool orientation):
//! start and goal uniform in a shell around the base (horizontal radius 0.3–0.75 of the reach,
//! azimuth within ±100° of +x, height 0.15–0.7 of the reach), at least a quarter of the reach
//! apart, both reachable with the tool pointing down (IK from home); 1–6 spheres of radius
//! 20–70 mm placed near the straight segment (a point at 20–80 % of it, offset sideways by up to
//! the radius plus 60 mm), at least their radius plus 40 mm from start and goal at t = 0; with
//! probability `moving_share` a sphere shuttles 100–250 mm in a random direction at
//! 20–200 mm/s.
//!
//! [`check`] judges a returned plan from its reported trajectory alone: the TCP by forward
//! kinematics at the last point against the goal, the kept orientation, and the limits on the
//! stated interpolation (README "The trajectory a controller replays": each interval the cubic
//! Hermite of its end points' positions and velocities) on a fine resampling, together with how
//! far the reported accelerations are from that interpolation's.

use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::plan::{Code, Reason};
use crate::request::{Limits, PlanRequest};
use crate::robot::ik::IkOptions;
use crate::robot::timing::JointTrajectory;
use crate::robot::{Joints, Robot, arm};
use crate::scenario::Scenario;
use std::sync::Arc;

/// Options of the random arm suite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RandomArmSuite {
    pub count: usize,
    pub seed: u64,
    /// Probability that a sphere moves. Default 0.5.
    pub moving_share: f64,
}

impl Default for RandomArmSuite {
    fn default() -> Self {
        Self {
            count: 100,
            seed: 1,
            moving_share: 0.5,
        }
    }
}

/// The scenes of the suite, in order.
///
/// # Errors
/// When the bundled robot does not load.
pub fn generate(suite: &RandomArmSuite) -> Result<Vec<Scenario>, crate::robot::RobotError> {
    let robot = Arc::new(Robot::bundled()?);
    Ok(generate_for(suite, &robot))
}

/// The scenes of the suite for `robot` (any serial arm armplan loads: the requests are drawn
/// from its own reach and home tool orientation), in order.
pub fn generate_for(suite: &RandomArmSuite, robot: &Arc<Robot>) -> Vec<Scenario> {
    (0..suite.count).map(|i| scene(suite, robot, i)).collect()
}

/// Request `i` of the suite for `robot`, as the service turns it into a scenario (its defaults:
/// planner `sds-fcdwa`, the tool orientation kept, the robot's margin); draws are repeated until
/// one is a valid request.
pub fn scene(suite: &RandomArmSuite, robot: &Arc<Robot>, i: usize) -> Scenario {
    let mut rng =
        ChaCha8Rng::seed_from_u64(suite.seed ^ (i as u64).wrapping_mul(0xD1B5_4A32_D192_ED03));
    loop {
        let Some((start, goal)) = draw_ends(&mut rng, robot) else {
            continue;
        };
        let mut obstacles = Vec::new();
        let count = rng.random_range(1..=6);
        for _ in 0..count * 20 {
            if obstacles.len() == count {
                break;
            }
            let r: f64 = rng.random_range(20.0..70.0);
            let along = start + (goal - start) * rng.random_range(0.2..0.8);
            let offset = random_unit(&mut rng) * rng.random_range(0.0..r + 60.0);
            let c = along + offset;
            if (c - start).norm() < r + 40.0 || (c - goal).norm() < r + 40.0 || c.z < r {
                continue;
            }
            let mut o = serde_json::json!({"center_mm": mm(&c), "radius_mm": round(r)});
            if rng.random_bool(suite.moving_share.clamp(0.0, 1.0)) {
                let to = c + random_unit(&mut rng) * rng.random_range(100.0..250.0);
                o["motion"] = serde_json::json!({
                    "kind": "shuttle",
                    "to_mm": mm(&to),
                    "speed_mm_s": round(rng.random_range(20.0..200.0)),
                });
            }
            obstacles.push(o);
        }
        if let Some(request) = validated(robot, &start, &goal, obstacles) {
            let obstacles = &request.problem.scene.obstacles;
            let moving = obstacles.iter().filter(|o| !o.is_static()).count();
            return Scenario {
                name: format!("random-arm-{}-{i}", suite.seed),
                description: format!(
                    "random arm suite seed {}, request {i}: {} spheres, {moving} moving",
                    suite.seed,
                    obstacles.len()
                ),
                expectations: Vec::new(),
                source: format!("random-arm:{}:{i}", suite.seed),
                request,
            };
        }
    }
}

/// One draw of a request's TCP start and goal (mm) for `robot`: in front of it (within
/// ±100° of its x axis, 0.3–0.75 of its reach out and 0.15–0.7 of it up), at least a quarter
/// of its reach apart, both reachable with the home tool orientation; `None` when this draw is
/// not (draw again).
pub(super) fn draw_ends(rng: &mut ChaCha8Rng, robot: &Robot) -> Option<(Point3<f64>, Point3<f64>)> {
    let home = robot.home();
    let down = robot.tcp_pose(&home).rotation;
    let reach_mm = robot.reach_bound().1 * 1e3;
    let reachable = |p: &Point3<f64>| {
        let pose =
            nalgebra::Isometry3::from_parts(nalgebra::Translation3::from(p.coords * 1e-3), down);
        robot.solve_ik(&pose, &home, &IkOptions::default()).is_ok()
    };
    let pick = |rng: &mut ChaCha8Rng| {
        let rho = rng.random_range(0.3..0.75) * reach_mm;
        let phi = rng.random_range(-100f64..100.0).to_radians();
        let z = rng.random_range(0.15..0.7) * reach_mm;
        Point3::new(rho * phi.cos(), rho * phi.sin(), z)
    };
    let (start, goal) = (pick(rng), pick(rng));
    ((goal - start).norm() >= 0.25 * reach_mm && reachable(&start) && reachable(&goal))
        .then_some((start, goal))
}

/// The HTTP request from `start` to `goal` (mm) among `obstacles` (its JSON form), as the
/// service reads and validates it for `robot` (its defaults; up to 16 obstacles, a minute's
/// budget); `None` when it is not a valid request.
pub(super) fn validated(
    robot: &Arc<Robot>,
    start: &Point3<f64>,
    goal: &Point3<f64>,
    obstacles: Vec<serde_json::Value>,
) -> Option<crate::scenario::Request> {
    let body = serde_json::json!({
        "start": {"tcp_mm": mm(start)},
        "goal_mm": mm(goal),
        "obstacles": obstacles,
    });
    let limits = Limits {
        max_obstacles: 16,
        default_time_budget_ms: 60_000,
        max_time_budget_ms: 60_000,
    };
    let request = PlanRequest::from_value(body).ok()?;
    request.validate(robot, &limits).ok().map(|(r, _)| r)
}

/// A point in mm rounded to 0.1 mm (as a user would write it).
pub(super) fn mm(p: &Point3<f64>) -> [f64; 3] {
    [round(p.x), round(p.y), round(p.z)]
}

pub(super) fn round(v: f64) -> f64 {
    (v * 10.0).round() / 10.0
}

pub(super) fn random_unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let n = v.norm();
        if (0.1..=1.0).contains(&n) {
            return v / n;
        }
    }
}

/// What an independent reader of a returned trajectory finds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ArmCheck {
    /// TCP (by forward kinematics of the last point) to the goal, mm.
    pub goal_error_mm: f64,
    /// Rotation between the requested (or kept) tool orientation and the last point's, rad.
    pub orientation_change_rad: f64,
    /// Largest |velocity| / limit on the interpolated motion (17 samples per interval).
    pub velocity_ratio: f64,
    /// Largest |acceleration| / limit on it.
    pub acceleration_ratio: f64,
    /// Largest amount a joint leaves its position limits on it, rad.
    pub position_excess_rad: f64,
    /// Largest difference between a reported acceleration and the interpolation's, over the
    /// acceleration limit.
    pub acceleration_mismatch: f64,
    /// Whether times strictly increase and the motion starts and ends at rest.
    pub times_and_rest_ok: bool,
    /// Smallest whole-arm clearance (obstacles at each sample's time, and the floor) on the
    /// interpolated motion, 8 samples per interval, mm; `None` without a scene to check.
    pub min_clearance_mm: Option<f64>,
    /// Smallest distance between links that may collide on the same samples, mm (`None`: no
    /// pair is checked, or no scene).
    pub min_self_distance_mm: Option<f64>,
    /// The margins those must keep (mm): the plan's safety margin and the robot's self margin.
    pub margins_mm: (f64, f64),
}

impl ArmCheck {
    /// Every guarantee of issue 12 holds (0.1 mm, 1e-4 rad, limits within 1e-6).
    pub fn passes(&self) -> bool {
        self.goal_error_mm <= 0.1
            && self.orientation_change_rad <= 1e-4
            && self.velocity_ratio <= 1.0 + 1e-6
            && self.acceleration_ratio <= 1.0 + 1e-6
            && self.position_excess_rad <= 1e-9
            && self.acceleration_mismatch <= 1e-5
            && self.times_and_rest_ok
            && self
                .min_clearance_mm
                .is_none_or(|c| c >= self.margins_mm.0 - 1e-6)
            && self
                .min_self_distance_mm
                .is_none_or(|c| c >= self.margins_mm.1 - 1e-6)
    }
}

/// One joint on one interval of the stated interpolation: the cubic Hermite of its end
/// positions and velocities over `h` seconds, with the end accelerations it implies.
struct Hermite {
    q0: f64,
    v0: f64,
    a0: f64,
    a1: f64,
    h: f64,
}

impl Hermite {
    fn new(q0: f64, q1: f64, v0: f64, v1: f64, h: f64) -> Hermite {
        let d = (q1 - q0) / h;
        Hermite {
            q0,
            v0,
            a0: (6.0 * d - 4.0 * v0 - 2.0 * v1) / h,
            a1: (-6.0 * d + 2.0 * v0 + 4.0 * v1) / h,
            h,
        }
    }

    /// Position, velocity and acceleration `s` seconds into the interval.
    fn at(&self, s: f64) -> (f64, f64, f64) {
        let jerk = (self.a1 - self.a0) / self.h;
        (
            self.q0 + self.v0 * s + self.a0 * s * s / 2.0 + jerk * s * s * s / 6.0,
            self.v0 + self.a0 * s + jerk * s * s / 2.0,
            self.a0 + jerk * s,
        )
    }
}

/// What the resampled motion is checked against: the scene (obstacles moving) and the safety
/// margin (m).
pub type Surroundings<'a> = (&'a crate::geometry::Scene, f64);

/// Checks `trajectory` of `robot` against `goal_m` and the requested tool `orientation` (`None`:
/// kept from the first point), and, with `surroundings`, whole-arm against the obstacles, the
/// floor and itself on a resampling of the interpolated motion ([`ArmCheck`]).
pub fn check(
    robot: &Robot,
    trajectory: &JointTrajectory,
    goal_m: &Point3<f64>,
    orientation: Option<&nalgebra::UnitQuaternion<f64>>,
    surroundings: Option<Surroundings<'_>>,
) -> ArmCheck {
    let (q, v, a, t) = (
        &trajectory.positions_rad,
        &trajectory.velocities_rad_s,
        &trajectory.accelerations_rad_s2,
        &trajectory.t_s,
    );
    let limits = arm::joint_limits(robot);
    let n = q.len();
    let mut out = ArmCheck {
        goal_error_mm: f64::INFINITY,
        orientation_change_rad: f64::INFINITY,
        velocity_ratio: 0.0,
        acceleration_ratio: 0.0,
        position_excess_rad: 0.0,
        acceleration_mismatch: 0.0,
        times_and_rest_ok: false,
        min_clearance_mm: None,
        min_self_distance_mm: None,
        margins_mm: (
            surroundings.map_or(0.0, |(_, m)| m * 1e3),
            robot.self_margin_m * 1e3,
        ),
    };
    if n == 0 || v.len() != n || a.len() != n || t.len() != n {
        return out;
    }
    let (first, last) = (robot.tcp_pose(&q[0]), robot.tcp_pose(&q[n - 1]));
    out.goal_error_mm = (last.translation.vector - goal_m.coords).norm() * 1e3;
    let wanted = orientation.copied().unwrap_or(first.rotation);
    out.orientation_change_rad = (wanted.inverse() * last.rotation).angle();
    out.times_and_rest_ok =
        t.windows(2).all(|w| w[1] > w[0]) && v[0].iter().chain(&v[n - 1]).all(|x| x.abs() < 1e-9);
    for k in 1..n {
        let h = t[k] - t[k - 1];
        if h.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            continue;
        }
        for j in 0..q[k].len() {
            let piece = Hermite::new(q[k - 1][j], q[k][j], v[k - 1][j], v[k][j], h);
            let a_max = limits.acceleration_rad_s2[j];
            let mismatch = (piece.a0 - a[k - 1][j])
                .abs()
                .max((piece.a1 - a[k][j]).abs())
                / a_max.max(1e-9);
            out.acceleration_mismatch = out.acceleration_mismatch.max(mismatch);
            let joint = &robot.joints[j];
            for f in 0..=16 {
                let (pos, vel, acc) = piece.at(h * f as f64 / 16.0);
                out.velocity_ratio = out
                    .velocity_ratio
                    .max(vel.abs() / limits.velocity_rad_s[j].max(1e-9));
                out.acceleration_ratio = out.acceleration_ratio.max(acc.abs() / a_max.max(1e-9));
                let excess = (joint.lower_rad - pos).max(pos - joint.upper_rad).max(0.0);
                out.position_excess_rad = out.position_excess_rad.max(excess);
            }
        }
    }
    if let Some((scene, _)) = surroundings {
        let shapes = crate::robot::collision::ArmShapes::new(robot);
        let mut scratch = crate::robot::collision::ArmShapes::scratch(robot);
        let mut env = f64::INFINITY;
        let mut own: Option<f64> = None;
        let mut look = |qs: &Joints, ts: f64| {
            env = env.min(
                shapes
                    .clearances(robot, qs, scene, ts, &mut scratch)
                    .distance_m,
            );
            if let Some(c) = shapes.self_clearance(robot, qs) {
                own = Some(own.map_or(c.distance_m, |o| o.min(c.distance_m)));
            }
        };
        look(&q[0], t[0]);
        for k in 1..n {
            let h = t[k] - t[k - 1];
            if h.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
                continue;
            }
            for f in 1..=8 {
                let s = h * f as f64 / 8.0;
                let qs = Joints::from_fn(q[k].len(), |j| {
                    Hermite::new(q[k - 1][j], q[k][j], v[k - 1][j], v[k][j], h)
                        .at(s)
                        .0
                });
                look(&qs, t[k - 1] + s);
            }
        }
        out.min_clearance_mm = Some(env * 1e3);
        out.min_self_distance_mm = own.map(|o| o * 1e3);
    }
    out
}

/// One planner's line of the arm report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReportRow {
    pub planner: &'static str,
    /// Runs whose request is valid (neither endpoint in collision nor out of reach).
    pub valid_static: usize,
    pub valid_moving: usize,
    pub planned_static: usize,
    pub planned_moving: usize,
    /// Runs answered NO_IK_SOLUTION, over the valid ones.
    pub no_ik: usize,
    /// Plans the joint-space fallback made ([`crate::motion::fallback`]).
    pub by_fallback: usize,
    /// Failure reasons of the valid runs, most frequent first.
    pub reasons: Vec<(Reason, usize)>,
    /// Over the plans: median and largest goal error (mm).
    pub goal_error_median_mm: Option<f64>,
    pub goal_error_max_mm: Option<f64>,
    /// Plans that pass every check of [`ArmCheck::passes`].
    pub checks_passed: usize,
    /// Largest velocity and acceleration ratios, position excess and acceleration mismatch
    /// over the plans.
    pub velocity_ratio_max: f64,
    pub acceleration_ratio_max: f64,
    pub position_excess_max_rad: f64,
    pub acceleration_mismatch_max: f64,
    /// Smallest certified whole-arm clearance over the plans (mm).
    pub min_arm_clearance_mm: Option<f64>,
    /// Smallest whole-arm clearance found by the check's own resampling (mm): at least the
    /// certified bound, never below the margin.
    pub min_resampled_clearance_mm: Option<f64>,
    /// Median and 90th percentile of the plan time over all runs (ms).
    pub plan_time_median_ms: f64,
    pub plan_time_p90_ms: f64,
    /// Median duration of the returned motions (s): how long the arm takes to get there.
    pub motion_median_s: Option<f64>,
}

/// Codes that mean the request itself cannot be satisfied (not counted as valid).
const INVALID_CODES: [Code; 3] = [
    Code::StartInCollision,
    Code::GoalInCollision,
    Code::GoalUnreachable,
];

/// The report over `runs` of `scenarios` (runs in [`super::jobs`] order for `jobs`).
pub fn report(
    scenarios: &[Scenario],
    jobs: &[(usize, crate::plan::PlannerKind, u64)],
    runs: &[super::Run],
    planners: &[crate::plan::PlannerKind],
) -> Vec<ReportRow> {
    planners
        .iter()
        .map(|&planner| {
            let mut row = ReportRow {
                planner: planner.name(),
                valid_static: 0,
                valid_moving: 0,
                planned_static: 0,
                planned_moving: 0,
                no_ik: 0,
                by_fallback: 0,
                reasons: Vec::new(),
                goal_error_median_mm: None,
                goal_error_max_mm: None,
                checks_passed: 0,
                velocity_ratio_max: 0.0,
                acceleration_ratio_max: 0.0,
                position_excess_max_rad: 0.0,
                acceleration_mismatch_max: 0.0,
                min_arm_clearance_mm: None,
                min_resampled_clearance_mm: None,
                plan_time_median_ms: 0.0,
                plan_time_p90_ms: 0.0,
                motion_median_s: None,
            };
            let mut reasons = std::collections::BTreeMap::new();
            let mut goal_errors = Vec::new();
            let mut times = Vec::new();
            let mut durations = Vec::new();
            for ((s, p, _), run) in jobs.iter().zip(runs) {
                if *p != planner {
                    continue;
                }
                let scenario = &scenarios[*s];
                times.push(run.plan_time.as_secs_f64() * 1e3);
                let moving = scenario.request.problem.scene.has_moving();
                let (valid, planned) = if moving {
                    (&mut row.valid_moving, &mut row.planned_moving)
                } else {
                    (&mut row.valid_static, &mut row.planned_static)
                };
                match run.outcome() {
                    Err(e) if INVALID_CODES.contains(&e.code()) => {}
                    Err(e) => {
                        *valid += 1;
                        if e.reason() == Reason::NoIkSolution {
                            row.no_ik += 1;
                        }
                        *reasons.entry(e.reason()).or_insert(0) += 1;
                    }
                    Ok(done) => {
                        *valid += 1;
                        *planned += 1;
                        let (Some(arm), Some(robot)) = (&done.arm, &run.robot) else {
                            continue;
                        };
                        row.by_fallback += arm.fallback.is_some() as usize;
                        durations.extend(arm.trajectory.t_s.last().copied());
                        let c = check(
                            robot,
                            &arm.trajectory,
                            &scenario.request.problem.goal,
                            scenario.request.arm.orientation.as_ref(),
                            Some((
                                &scenario.request.problem.scene,
                                scenario.request.arm.safety_margin_m,
                            )),
                        );
                        if let Some(m) = c.min_clearance_mm {
                            row.min_resampled_clearance_mm =
                                Some(row.min_resampled_clearance_mm.map_or(m, |r: f64| r.min(m)));
                        }
                        goal_errors.push(c.goal_error_mm);
                        row.checks_passed += c.passes() as usize;
                        row.velocity_ratio_max = row.velocity_ratio_max.max(c.velocity_ratio);
                        row.acceleration_ratio_max =
                            row.acceleration_ratio_max.max(c.acceleration_ratio);
                        row.position_excess_max_rad =
                            row.position_excess_max_rad.max(c.position_excess_rad);
                        row.acceleration_mismatch_max =
                            row.acceleration_mismatch_max.max(c.acceleration_mismatch);
                        let clearance = arm.min_clearance.distance_m * 1e3;
                        row.min_arm_clearance_mm = Some(
                            row.min_arm_clearance_mm
                                .map_or(clearance, |m: f64| m.min(clearance)),
                        );
                    }
                }
            }
            goal_errors.sort_by(f64::total_cmp);
            times.sort_by(f64::total_cmp);
            durations.sort_by(f64::total_cmp);
            row.motion_median_s = durations.get(durations.len() / 2).copied();
            row.goal_error_median_mm = goal_errors.get(goal_errors.len() / 2).copied();
            row.goal_error_max_mm = goal_errors.last().copied();
            row.plan_time_median_ms = times.get(times.len() / 2).copied().unwrap_or(0.0);
            row.plan_time_p90_ms = times
                .get((times.len() * 9 / 10).min(times.len().saturating_sub(1)))
                .copied()
                .unwrap_or(0.0);
            let mut reasons: Vec<_> = reasons.into_iter().collect();
            reasons.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
            row.reasons = reasons;
            row
        })
        .collect()
}

/// The report as a Markdown section.
pub fn markdown(rows: &[ReportRow], suite: &RandomArmSuite, robot: &str) -> String {
    use std::fmt::Write;
    let mut out = format!(
        "## Random arm requests ({} requests for {robot}, seed {}, moving share {})\n\n\
         Valid requests only (neither endpoint in collision nor out of reach). Checks: the last \
         point's TCP by FK within 0.1 mm of the goal with the requested orientation, at rest at \
         both ends, times increasing, and on the stated interpolation (17 samples per interval) \
         velocity, acceleration and position limits and reported accelerations equal to it, and \
         whole-arm clearance (obstacles at each time, floor, self) on 8 samples per interval.\n\n\
         | planner | static | moving | by the fallback | NO_IK | goal error median / max (mm) | checks passed | max v / a ratio | min arm clearance certified / resampled (mm) | plan time median / p90 (ms) | motion median (s) | failures |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
        suite.count, suite.seed, suite.moving_share
    );
    let pct = |a: usize, b: usize| {
        if b == 0 {
            "–".to_owned()
        } else {
            format!("{a}/{b} ({:.0} %)", 100.0 * a as f64 / b as f64)
        }
    };
    for r in rows {
        let plans = r.planned_static + r.planned_moving;
        let opt =
            |v: Option<f64>, digits: usize| v.map_or("–".to_owned(), |v| format!("{v:.digits$}"));
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} / {} | {}/{plans} | {:.3} / {:.3} | {} / {} | {:.1} / {:.1} | {} | {} |",
            r.planner,
            pct(r.planned_static, r.valid_static),
            pct(r.planned_moving, r.valid_moving),
            pct(r.by_fallback, plans),
            pct(r.no_ik, r.valid_static + r.valid_moving),
            opt(r.goal_error_median_mm, 4),
            opt(r.goal_error_max_mm, 4),
            r.checks_passed,
            r.velocity_ratio_max,
            r.acceleration_ratio_max,
            opt(r.min_arm_clearance_mm, 2),
            opt(r.min_resampled_clearance_mm, 2),
            r.plan_time_median_ms,
            r.plan_time_p90_ms,
            opt(r.motion_median_s, 2),
            r.reasons
                .iter()
                .map(|(k, n)| format!("{k} {n}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_suite_is_seeded_and_its_endpoints_are_reachable_with_the_tool_down() {
        let suite = RandomArmSuite {
            count: 6,
            seed: 7,
            moving_share: 0.5,
        };
        let a = generate(&suite).expect("bundled");
        let b = generate(&suite).expect("bundled");
        assert_eq!(a.len(), 6);
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x.request.problem.start, y.request.problem.start);
            assert_eq!(
                x.request.problem.scene.obstacles.len(),
                y.request.problem.scene.obstacles.len()
            );
            assert!(x.request.robot.is_some(), "an arm scene");
            assert!((1..=6).contains(&x.request.problem.scene.obstacles.len()));
        }
        assert_ne!(a[0].request.problem.start, a[1].request.problem.start);
    }

    #[test]
    fn the_check_finds_a_short_arrival_and_a_velocity_step() {
        let robot = Robot::bundled().expect("bundled");
        let q0 = robot.home();
        let mut q1 = q0;
        q1[0] += 0.2;
        let goal = Point3::from(robot.tcp_pose(&q1).translation.vector);
        // A rest-to-rest cubic: h = 1 s, a(0) = 6 d, a(1) = −6 d.
        let d = 0.2;
        let mut traj = JointTrajectory::from_samples(
            robot.joints.iter().map(|j| j.name.clone()).collect(),
            &[q0, q1],
            &[0.0, 1.0],
            vec![goal; 2],
            vec![f64::INFINITY; 2],
        );
        traj.velocities_rad_s = vec![Joints::zeros(6); 2];
        let mut a0 = Joints::zeros(6);
        a0[0] = 6.0 * d;
        let mut a1 = Joints::zeros(6);
        a1[0] = -6.0 * d;
        traj.accelerations_rad_s2 = vec![a0, a1];
        let turned = robot.tcp_pose(&q1).rotation;
        let ok = check(&robot, &traj, &goal, Some(&turned), None);
        assert!(ok.passes(), "{ok:?}");
        // Whole-arm on the resampled motion: a sphere far away is fine, one where the tool
        // passes mid-way (between the two points) is found.
        let scene_with = |center: Point3<f64>| crate::geometry::Scene {
            workspace: crate::geometry::Workspace::new(
                Point3::new(-2.0, -2.0, 0.0),
                Point3::new(2.0, 2.0, 2.0),
            ),
            obstacles: vec![crate::geometry::Obstacle::sphere(
                0.02,
                crate::geometry::Motion::Static { center },
            )]
            .into(),
        };
        let far = scene_with(Point3::new(-1.5, -1.5, 1.5));
        let clear = check(&robot, &traj, &goal, Some(&turned), Some((&far, 0.005)));
        assert!(
            clear.passes() && clear.min_clearance_mm.is_some_and(|c| c > 50.0),
            "{clear:?}"
        );
        let mid: Joints = Joints::from_fn(q0.len(), |j| 0.5 * (q0[j] + q1[j]));
        let on_the_way = scene_with(Point3::from(robot.tcp_pose(&mid).translation.vector));
        let hit = check(
            &robot,
            &traj,
            &goal,
            Some(&turned),
            Some((&on_the_way, 0.005)),
        );
        assert!(
            !hit.passes() && hit.min_clearance_mm.is_some_and(|c| c < 0.0),
            "{hit:?}"
        );
        assert!((ok.velocity_ratio - 1.5 * d / robot.joints[0].velocity_rad_s).abs() < 1e-9);
        // 1 mm short of the goal.
        let short = check(
            &robot,
            &traj,
            &(goal + Vector3::new(0.001, 0.0, 0.0)),
            Some(&turned),
            None,
        );
        assert!(!short.passes() && (short.goal_error_mm - 1.0).abs() < 1e-6);
        // A reported acceleration that is not the interpolation's.
        traj.accelerations_rad_s2[0][0] = 0.0;
        assert!(!check(&robot, &traj, &goal, Some(&turned), None).passes());
        // The kept orientation was not kept (J1 turned the tool).
        traj.accelerations_rad_s2[0][0] = 6.0 * d;
        assert!(check(&robot, &traj, &goal, None, None).orientation_change_rad > 0.19);
        // Not at rest at the end.
        traj.velocities_rad_s[1][0] = 0.1;
        assert!(!check(&robot, &traj, &goal, Some(&turned), None).times_and_rest_ok);
    }
}
