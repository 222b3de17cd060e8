//! Closed-loop simulation of an online session (`armplan simulate`): the world moves as a
//! scenario says, the session only sees what a camera would.
//!
//! Every period the obstacles the session is not told about (`known = false`, or all moving
//! ones with [`SimOptions::hidden`]) are observed where they were `latency` ago, each axis
//! off by Gaussian noise of `noise` (standard deviation), stamped with the time they were
//! seen; static obstacles and moving ones with a known motion are given to the session at
//! creation. The arm is taken to follow each command exactly (the measured joints are the
//! commanded ones). Each period's motion — the cubic Hermite curve the session states — is
//! checked independently of the session's own checks against the **true** obstacles, with
//! the robot's exact geometry, at [`SAMPLES_PER_PERIOD`] times per period, and between them by
//! the sum of the clearances against how far the arm and the obstacles can move: a run with
//! a contact, or one that cannot be certified contact-free, is a collision.
//!
//! A run succeeds when the session arrives; it fails when the session stops, on a collision,
//! or after [`SimOptions::max_duration_s`].

use std::sync::Arc;
use std::time::Instant;

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::segment::Segment;
use super::track::Observation;
use super::{CreateError, Session, SessionOptions, SessionStats, Status, StepInput};
use crate::geometry::Scene;
use crate::plan::Problem;
use crate::robot::Joints;
use crate::robot::Robot;
use crate::robot::arm::ArmOptions;
use crate::robot::timing::JointLimits;

/// Times per period the true clearance is taken.
pub const SAMPLES_PER_PERIOD: usize = 4;

/// How a simulated run goes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimOptions {
    pub session: SessionOptions,
    /// Hide every moving obstacle (not only those with `known = false`).
    pub hidden: bool,
    /// Standard deviation of the observation noise per axis (m).
    pub noise_m: f64,
    /// Age of each observation (s).
    pub latency_s: f64,
    /// Seed of the noise.
    pub seed: u64,
    /// Longest run (s of session time). Default 60.
    pub max_duration_s: f64,
    /// How long the run goes on after the arm arrives (s): an arm at rest at its goal is
    /// guarded like a moving one, and an obstacle that comes at it then is part of the run
    /// (the run still ends by `max_duration_s`). Default 0: the run ends on arrival.
    pub watch_after_arrival_s: f64,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            session: SessionOptions::default(),
            hidden: false,
            noise_m: 0.0,
            latency_s: 0.0,
            seed: 0,
            max_duration_s: 60.0,
            watch_after_arrival_s: 0.0,
        }
    }
}

/// How a simulated run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Ending {
    Arrived,
    Stopped,
    Collision,
    Timeout,
}

/// What a simulated run showed.
#[derive(Debug)]
pub struct SimReport {
    pub ending: Ending,
    /// The session's reason when it stopped, or where the collision was.
    pub reason: Option<String>,
    /// After a contact the base check does not find unavoidable: the least true clearance
    /// (m) the clearest witness evasion keeps ([`witness_clearance`], from the commands
    /// [`WITNESS_LEAD_S`] before the contact) — positive: the contact was avoidable.
    pub witness_m: Option<f64>,
    /// The least true whole-arm clearance (m) over the run, and when.
    pub min_clearance_m: f64,
    pub min_clearance_at_s: f64,
    /// Session time to arrival (or to the end).
    pub duration_s: f64,
    pub stats: SessionStats,
    /// Wall-clock time of each step (µs), as a server answers it: without the plan a step
    /// asks to be made before the next ([`Session::plan_deferred`]), which the simulation
    /// makes between the steps, as the server does.
    pub step_us: Vec<f64>,
    /// Wall-clock time of each of those plans made between steps (µs): SDS re-plans and
    /// joint-space paths.
    pub plan_us: Vec<f64>,
    /// How many obstacles were observed rather than known.
    pub observed: usize,
    /// The session at the end (its executed motion, global path...).
    pub session: Session,
}

impl SimReport {
    /// How far any executed command went past a joint's position limit (rad; 0 when none
    /// did), and the joint.
    pub fn limit_excess_rad(&self) -> (f64, usize) {
        let robot = self.session.robot();
        let mut worst = (0.0, 0);
        for q in &self.session.executed().trajectory.positions_rad {
            for (j, joint) in robot.joints.iter().enumerate() {
                let e = (q[j] - joint.upper_rad).max(joint.lower_rad - q[j]);
                if e > worst.0 {
                    worst = (e, j);
                }
            }
        }
        worst
    }

    pub fn success(&self) -> bool {
        self.ending == Ending::Arrived
    }

    /// Whether the run ended in a contact that a witness evasion avoids ([`witness_clearance`]).
    pub fn avoidable(&self) -> bool {
        self.ending == Ending::Collision && self.witness_m.is_some_and(|w| w > 0.0)
    }

    /// Whether the run ended in a contact that no motion of the arm could have avoided (an
    /// obstacle running into the base or a link that only turns about the vertical).
    pub fn unavoidable(&self) -> bool {
        self.ending == Ending::Collision
            && self
                .reason
                .as_deref()
                .is_some_and(|r| r.contains("(unavoidable"))
    }

    /// A percentile (0–100) of the times of the plans made between steps (µs); `None` if
    /// none was.
    pub fn plan_percentile_us(&self, p: f64) -> Option<f64> {
        (!self.plan_us.is_empty()).then(|| percentile(&self.plan_us, p))
    }

    /// A percentile (0–100) of the step times (µs).
    pub fn step_percentile_us(&self, p: f64) -> f64 {
        percentile(&self.step_us, p)
    }
}

/// The `p`-th percentile of `xs` (nearest rank; NaN when empty).
pub fn percentile(xs: &[f64], p: f64) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let rank = ((p / 100.0) * v.len() as f64).ceil() as usize;
    v[rank.clamp(1, v.len()) - 1]
}

/// One standard normal sample (Box–Muller).
fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Runs a session on `problem` (the true world) with `robot` (module docs); `hidden` lists
/// the obstacles (indices) that are only observed.
///
/// # Errors
/// The session could not be created (an option, the endpoints, the global path).
pub fn run(
    robot: &Arc<Robot>,
    problem: &Problem,
    hidden: &[usize],
    arm: &ArmOptions,
    options: &SimOptions,
) -> Result<SimReport, CreateError> {
    let truth = problem.scene.clone();
    let observed: Vec<usize> = (0..truth.obstacles.len())
        .filter(|j| {
            let o = &truth.obstacles[*j];
            !o.is_static() && (options.hidden || hidden.contains(j))
        })
        .collect();
    let mut known = problem.clone();
    known.scene.obstacles = (0..truth.obstacles.len())
        .filter(|j| !observed.contains(j))
        .map(|j| truth.obstacles[j].clone())
        .collect();
    let mut session = Session::new(Arc::clone(robot), &known, arm, options.session)?;
    let period = options.session.period_s;
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let obstacle_speed = truth.max_speed_m_s();
    let (mut min_c, mut min_at) = (f64::INFINITY, 0.0);
    let mut step_us = Vec::new();
    let mut plan_us = Vec::new();
    let mut ending = Ending::Timeout;
    let mut reason = None;
    let steps = (options.max_duration_s / period).ceil() as usize;
    let names: Vec<String> = observed.iter().map(|j| format!("obstacle-{j}")).collect();
    // When the arm first came to rest at its goal, while the run watches on.
    let mut arrived_at: Option<f64> = None;
    // The commands of the last WITNESS_LEAD_S, for the witness evasions of a contact.
    let lead_steps = (WITNESS_LEAD_S / period).ceil() as usize + 1;
    let mut history: std::collections::VecDeque<(f64, Joints, Joints)> =
        std::collections::VecDeque::with_capacity(lead_steps + 1);
    let mut witness_m = None;
    for k in 0..steps {
        let t = k as f64 * period;
        if arrived_at.is_some_and(|a| t >= a + options.watch_after_arrival_s) {
            break;
        }
        let seen_at = (t - options.latency_s).max(0.0);
        let observations = observed
            .iter()
            .zip(&names)
            .map(|(j, id)| {
                let o = &truth.obstacles[*j];
                let noise = if options.noise_m > 0.0 {
                    Vector3::new(gaussian(&mut rng), gaussian(&mut rng), gaussian(&mut rng))
                        * options.noise_m
                } else {
                    Vector3::zeros()
                };
                Observation {
                    id: id.clone(),
                    t_s: seen_at,
                    center: o.center_at(seen_at) + noise,
                    radius_m: o.radius_m,
                    core: o.core.clone(),
                    velocity_m_s: None,
                }
            })
            .collect();
        let (_, q0, v0) = session.commanded();
        if history.len() == lead_steps {
            history.pop_front();
        }
        history.push_back((t, q0, v0));
        let input = StepInput {
            t_s: t,
            joints_rad: Some(q0),
            observed: observations,
            goal: None,
        };
        let started = Instant::now();
        let out = match session.step(&input) {
            Ok(out) => out,
            Err(e) => {
                ending = Ending::Stopped;
                reason = Some(format!("step refused: {e}"));
                break;
            }
        };
        step_us.push(started.elapsed().as_secs_f64() * 1e6);
        let planning = Instant::now();
        if session.plan_deferred() {
            plan_us.push(planning.elapsed().as_secs_f64() * 1e6);
        }
        let seg = Segment {
            q0,
            v0,
            q1: out.positions_rad,
            v1: out.velocities_rad_s,
            period_s: period,
        };
        match true_clearance(robot, &truth, &seg, t, obstacle_speed) {
            Ok((c, at)) => {
                if c < min_c {
                    (min_c, min_at) = (c, at);
                }
            }
            Err((c, at, what)) => {
                (min_c, min_at) = (c.min(min_c), at);
                ending = Ending::Collision;
                if !what.contains("(unavoidable")
                    && let Some((t0, q, v)) = history.front()
                {
                    let start = WitnessStart {
                        q: *q,
                        v: *v,
                        t_s: *t0,
                    };
                    witness_m = Some(witness_clearance(
                        robot,
                        &truth,
                        &session.limits,
                        &start,
                        at + WITNESS_AFTER_S,
                        period,
                    ));
                }
                reason = Some(what);
                break;
            }
        }
        match out.status {
            Status::Arrived if out.velocities_rad_s.iter().all(|v| *v == 0.0) => {
                ending = Ending::Arrived;
                if options.watch_after_arrival_s <= 0.0 {
                    break;
                }
                arrived_at.get_or_insert(t + period);
            }
            // Once arrived, the watch goes on whatever the session says (a later stop is the
            // arm at rest, still checked).
            _ if arrived_at.is_some() => {}
            Status::Stopped => {
                ending = Ending::Stopped;
                reason = out.reason.as_deref().map(str::to_owned);
                break;
            }
            _ => {}
        }
    }
    // The time to arrival, not to the end of the watch.
    let duration_s = arrived_at.unwrap_or_else(|| session.commanded().0);
    Ok(SimReport {
        ending,
        reason,
        witness_m,
        min_clearance_m: min_c,
        min_clearance_at_s: min_at,
        duration_s,
        stats: session.stats(),
        step_us,
        plan_us,
        observed: observed.len(),
        session,
    })
}

/// The least true clearance over one period, or the collision (module docs).
pub(crate) fn true_clearance(
    robot: &Robot,
    truth: &crate::geometry::Scene,
    seg: &Segment,
    t0: f64,
    obstacle_speed: f64,
) -> Result<(f64, f64), (f64, f64, String)> {
    // How far any point of the arm moves per unit of `s` (the joints' largest speeds over
    // the period, by their sweep radii), doubled for two links moving apart or together.
    let travel: f64 = seg
        .travel()
        .iter()
        .zip(&robot.sweep_radius_m)
        .map(|(d, r)| d * r)
        .sum::<f64>()
        * 2.0;
    let checker = TrueCheck {
        robot,
        truth,
        seg,
        t0,
        rate_m: travel + obstacle_speed * seg.period_s,
    };
    let mut least = (f64::INFINITY, t0);
    let mut prev: Option<(f64, f64)> = None;
    for i in 0..=SAMPLES_PER_PERIOD {
        let s = i as f64 / SAMPLES_PER_PERIOD as f64;
        let c = checker.sample(s)?;
        if c < least.0 {
            least = (c, t0 + s * seg.period_s);
        }
        if let Some((sp, cp)) = prev {
            checker.between(sp, cp, s, c, 0, &mut least)?;
        }
        prev = Some((s, c));
    }
    Ok(least)
}

/// How long before a contact the witness evasions start (s): the commands then are where
/// they start from (an independent review of online sessions moved the arm away 0.3–0.5 s
/// from when the obstacle was seen).
pub const WITNESS_LEAD_S: f64 = 0.5;

/// How long the witness evasions keep accelerating before they brake (s).
pub const WITNESS_PUSH_S: [f64; 2] = [0.3, 0.5];

/// How long after the contact's time a witness evasion must keep clear (s).
pub const WITNESS_AFTER_S: f64 = 0.5;

/// Where witness evasions start: the arm's commanded state at a time.
#[derive(Debug, Clone, Copy)]
pub struct WitnessStart {
    pub q: Joints,
    pub v: Joints,
    pub t_s: f64,
}

/// The least true clearance (m) of the clearest witness evasion from `start` until
/// `until_s`: the first three joints accelerated at their limits in every combination of
/// directions (each `+`, `−` or braking; 27, one of them the plain stop) for each of
/// [`WITNESS_PUSH_S`], the other joints braking, then every joint braking to rest and staying
/// there — each joint within its velocity and acceleration limits, and braking in time for its
/// position limits. Every period is checked against the true obstacles as a run's are
/// (the module docs); one that leaves the position limits or whose end is into the robot
/// itself does not count (−∞). Independent of the session's own evasions: the judge of
/// whether a contact was avoidable (`SimReport::avoidable`).
pub fn witness_clearance(
    robot: &Robot,
    truth: &Scene,
    limits: &JointLimits,
    start: &WitnessStart,
    until_s: f64,
    period_s: f64,
) -> f64 {
    let dof = start.q.len();
    let pushed = dof.min(3);
    let obstacle_speed = truth.max_speed_m_s();
    let mut best = f64::NEG_INFINITY;
    // Bounded: 2 × 27 candidates × the periods to `until_s` (a second or so).
    let periods = ((until_s - start.t_s) / period_s).ceil().clamp(0.0, 1e4) as usize;
    for push_s in WITNESS_PUSH_S {
        for combo in 0..3usize.pow(pushed as u32) {
            let mut signs = [0.0; 3];
            let mut c = combo;
            for s in signs.iter_mut().take(pushed) {
                *s = [0.0, 1.0, -1.0][c % 3];
                c /= 3;
            }
            let (mut q, mut v) = (start.q, start.v);
            let mut least = f64::INFINITY;
            for k in 0..periods {
                let t = start.t_s + k as f64 * period_s;
                let pushing = t - start.t_s < push_s;
                let v1 = Joints::from_fn(dof, |j| {
                    let (a, vmax) = (limits.acceleration_rad_s2[j], limits.velocity_rad_s[j]);
                    let brake = v[j] - v[j].signum() * (a * period_s).min(v[j].abs());
                    let sign = match signs.get(j) {
                        Some(s) if pushing => *s,
                        _ => 0.0,
                    };
                    if sign == 0.0 {
                        return brake;
                    }
                    let faster = (v[j] + sign * a * period_s).clamp(-vmax, vmax);
                    // Only while it can still stop within the position limit after.
                    let q1 = q[j] + (v[j] + faster) * period_s / 2.0;
                    let stop = q1 + faster * faster.abs() / (2.0 * a);
                    let joint = &robot.joints[j];
                    if stop < joint.lower_rad || stop > joint.upper_rad {
                        brake
                    } else {
                        faster
                    }
                });
                let seg = Segment::reaching(&q, &v, v1, period_s);
                if !robot.within_limits(&seg.q1)
                    || robot
                        .collision
                        .self_clearance(robot, &seg.q1)
                        .is_some_and(|s| s.distance_m <= 0.0)
                {
                    least = f64::NEG_INFINITY;
                    break;
                }
                match true_clearance(robot, truth, &seg, t, obstacle_speed) {
                    Ok((c, _)) => least = least.min(c),
                    Err((c, _, _)) => {
                        least = least.min(c);
                        break;
                    }
                }
                (q, v) = (seg.q1, v1);
            }
            best = best.max(least);
        }
    }
    best
}

/// Whether a contact of link `link` at `q` at `t_s` happens whatever the arm does: the link
/// turns only about vertical axes (the base, a shoulder that only J1 moves,
/// [`Robot::floor_level_frame`]) and touches the obstacle at every angle of those joints.
fn unavoidable(
    robot: &Robot,
    q: &crate::robot::Joints,
    truth: &crate::geometry::Scene,
    t_s: f64,
    link: usize,
) -> bool {
    if robot.links[link].frame > robot.floor_level_frame() {
        return false;
    }
    let mut per_link = crate::robot::collision::ArmShapes::scratch(robot);
    (0..36).all(|k| {
        let mut turned = *q;
        // Every joint before the link's frame turns about the vertical; the first is enough
        // to sweep the link round (the others add to it).
        turned[0] = -std::f64::consts::PI + k as f64 * std::f64::consts::TAU / 36.0;
        robot
            .collision
            .clearances(robot, &turned, truth, t_s, &mut per_link);
        per_link[link].distance_m <= 0.0
    })
}

/// A moving obstacle that runs into the robot where no arm motion can move out of its way.
#[derive(Debug, Clone, PartialEq)]
pub struct BaseContact {
    /// Index into the scene's obstacles.
    pub obstacle: usize,
    /// When it first touches (s).
    pub t_s: f64,
    /// The link it touches.
    pub link: String,
}

/// Least time step of [`runs_into_the_base`]'s walk along an obstacle's motion (as the
/// distance the obstacle covers, m): where it is already touching the fixed links' pose.
const BASE_WALK_MIN_STEP_M: f64 = 1e-3;

/// The first moving obstacle of `truth` that, at some time in `[0, until_s]`, touches a link
/// that only turns about the vertical (the base, a shoulder only J1 moves:
/// [`Robot::floor_level_frame`]) at every angle of J1 — so a contact whatever the arm does, a
/// request no planner can serve safely. Decided from the obstacles' motion alone, before any
/// run: the random arm suite's online comparison leaves such requests out, like a start in
/// collision, for offline and online alike.
///
/// Walks each obstacle's motion in steps of its clearance from those links at one J1 angle
/// over its top speed (it cannot touch sooner), at least 1 mm of its
/// travel; where it touches there, tries every J1 angle (`unavoidable`).
pub fn runs_into_the_base(robot: &Robot, truth: &Scene, until_s: f64) -> Option<BaseContact> {
    let fixed: Vec<usize> = (0..robot.links.len())
        .filter(|l| robot.links[*l].frame <= robot.floor_level_frame())
        .collect();
    let q = robot.home();
    let mut per_link = crate::robot::collision::ArmShapes::scratch(robot);
    for (j, o) in truth.obstacles.iter().enumerate() {
        let speed = o.motion.max_speed_m_s();
        if o.is_static() || speed.is_nan() || speed <= 0.0 {
            continue;
        }
        let one = Scene {
            workspace: truth.workspace,
            obstacles: vec![o.clone()].into(),
        };
        let mut t = 0.0;
        while t <= until_s {
            robot
                .collision
                .clearances(robot, &q, &one, t, &mut per_link);
            let c = fixed
                .iter()
                .map(|l| per_link[*l].distance_m)
                .fold(f64::INFINITY, f64::min);
            if c <= 0.0 {
                let touched = fixed.iter().find(|l| {
                    per_link[**l].distance_m <= 0.0 && unavoidable(robot, &q, &one, t, **l)
                });
                if let Some(l) = touched {
                    return Some(BaseContact {
                        obstacle: j,
                        t_s: t,
                        link: robot.links[*l].name.clone(),
                    });
                }
            }
            t += c.max(BASE_WALK_MIN_STEP_M) / speed;
        }
    }
    None
}

/// The independent check of one period against the true world.
struct TrueCheck<'a> {
    robot: &'a Robot,
    truth: &'a crate::geometry::Scene,
    seg: &'a Segment,
    t0: f64,
    /// Bound on how far the arm and an obstacle close in per unit of `s` (m).
    rate_m: f64,
}

/// Bisections of a sample interval before it is reported as not certified.
const TRUE_CHECK_DEPTH: u32 = 8;

impl TrueCheck<'_> {
    /// The least of the environment and self clearances at `s`, or the contact.
    fn sample(&self, s: f64) -> Result<f64, (f64, f64, String)> {
        let (robot, shapes) = (self.robot, &self.robot.collision);
        let t = self.t0 + s * self.seg.period_s;
        let (q, _, _) = self.seg.at(s);
        let c = shapes.min_clearance(robot, &q, self.truth, t);
        let own = shapes
            .self_clearance(robot, &q)
            .map_or(f64::INFINITY, |s| s.distance_m);
        if c <= 0.0 || own <= 0.0 {
            let what = if own <= 0.0 {
                "the robot itself".to_owned()
            } else {
                let mut per_link = crate::robot::collision::ArmShapes::scratch(robot);
                let n = shapes.clearances(robot, &q, self.truth, t, &mut per_link);
                let with = match n.nearest {
                    crate::robot::collision::Nearest::Floor => "the floor".to_owned(),
                    crate::robot::collision::Nearest::Obstacle(j) => format!("obstacle {j}"),
                };
                let fixed = unavoidable(robot, &q, self.truth, t, n.link);
                format!(
                    "{} with {with}{}",
                    robot.links[n.link].name,
                    if fixed {
                        " (unavoidable: no joint motion moves that link out of the way)"
                    } else {
                        ""
                    }
                )
            };
            return Err((c.min(own), t, format!("contact at t = {t:.3} s: {what}")));
        }
        Ok(c.min(own))
    }

    /// Certifies `(sa, sb)` contact-free from the clearances at its ends, bisecting where
    /// their sum does not exceed how far things can close in.
    fn between(
        &self,
        sa: f64,
        ca: f64,
        sb: f64,
        cb: f64,
        depth: u32,
        least: &mut (f64, f64),
    ) -> Result<(), (f64, f64, String)> {
        let bound = self.rate_m * (sb - sa);
        if ca + cb > bound {
            return Ok(());
        }
        let t = self.t0 + sb * self.seg.period_s;
        if depth >= TRUE_CHECK_DEPTH {
            return Err((
                (ca + cb - bound) / 2.0,
                t,
                format!("not certified contact-free just before t = {t:.4} s"),
            ));
        }
        let sm = (sa + sb) / 2.0;
        let cm = self.sample(sm)?;
        if cm < least.0 {
            *least = (cm, self.t0 + sm * self.seg.period_s);
        }
        self.between(sa, ca, sm, cm, depth + 1, least)?;
        self.between(sm, cm, sb, cb, depth + 1, least)
    }
}
