//! Online motion sessions: the arm moved one control period at a time among obstacles seen
//! live — the paper's local planner run as it is meant to run, each step choosing from what is
//! known now (§3.3), with SDS's global path as guidance (eq. 17) recomputed when it no longer
//! serves.
//!
//! A [`Session`] is created with the robot, the start joints, the goal, the static obstacles
//! (and any whose motion is known) and the options ([`SessionOptions`]); the SDS global path
//! over the static obstacles, shaped by the whole arm, is planned then. Each control period
//! the controller calls [`Session::step`] with the time, optionally the measured joints, and
//! the obstacles observed by id; the session answers the command for the end of the period:
//!
//! 1. **Observations** are folded into one constant-velocity track per id ([`track`]); an id
//!    no longer observed is predicted for `forget_after_s`, then dropped.
//! 2. **The window** (FC-DWA, or DWA) chooses the TCP's velocity for the period among the
//!    static obstacles and the tracks predicted along their velocities; the body guard
//!    ([`crate::plan::guard`]) passes over candidates that bring a link into a track over the
//!    prediction horizon. The window's control step is the period (its speed and turn-rate
//!    grids scaled to keep their sample counts).
//! 3. **The arm** follows by IK (warm-started, the tool orientation held); the joint
//!    velocity is the Jacobian's inverse of the TCP's; between two commands each joint follows
//!    the cubic Hermite curve through both ([`segment`]), which must keep the joint velocity,
//!    acceleration and position limits over the whole period — else the TCP's step is
//!    shortened, and if no shortening fits, the arm brakes.
//! 4. **Safety** (ours, in the spirit of speed and separation monitoring, ISO/TS 15066): a
//!    command is executed only when the arm can still stop safely after it. The pose it
//!    reaches and the protective stop from there (every joint decelerating together, the
//!    fastest at its limit, [`segment::braking`]) are checked with the robot's exact geometry
//!    against the static obstacles, the predicted tracks at the times they are reached, the
//!    floor and the robot itself; between checked poses the motion is certified contact-free
//!    by the sum of their clearances against how far the arm and the obstacles can move
//!    (bisected for the arm against itself). The clearance kept is the safety margin — or,
//!    where something has already come closer, no less than now — and from itself at least
//!    [`MIN_SELF_MARGIN_M`]; at rest after the stop the arm must stay contact-free from
//!    everywhere the tracks are predicted to be for the dwell (the window's horizon, at most
//!    [`MAX_DWELL_S`]). A command that fails is replaced by the window's next best candidates,
//!    then by the protective stop; the session says `holding` with the reason, and resumes by
//!    itself once a candidate passes again. When not even stopping is safe (something is
//!    coming at the arm), it **evades** (`Session::evade`). The motions considered: the TCP
//!    reflex along the gradient of the arm's clearance from the predicted obstacles
//!    (`Session::reflex`, the orientation kept); the joint reflex down the gradient of how
//!    crowded every link is (`Session::joint_reflex`: for what the tool cannot pull away —
//!    a forearm, an upper arm, an arm at its reach's edge — the orientation free); the
//!    window's candidates with the most room. Of those whose checked clearance keeps the
//!    margin, the gentlest (least arm speed); else the clearest, if clearer than the stop
//!    (`choose_evasion`) — never one into the arm itself or a static obstacle, which are
//!    certain, unlike a prediction. An arm that has arrived (or stopped) is checked the same
//!    way each step and evades too; an arrived one then goes back to its goal.
//! 5. **Re-planning** (the hybrid): SDS is run again from the arm's TCP when the local planner
//!    makes no progress for `stall_s`, when a key node ahead is inside a tracked obstacle (one
//!    that moves slower than [`FROZEN_SPEED_M_S`] is then planned around as static), or when a
//!    step carries a new goal (the TCP then heads straight for it until the path is made).
//!    Like a joint-space path (6), the re-plan is made between the steps
//!    ([`Session::plan_deferred`]) and adopted by the next step; one for a blocked key node
//!    that finds no path waits [`KEY_NODE_REPLAN_WAIT_S`] before asking again, and none is
//!    asked for while a joint-space path is on.
//! 6. **Joint-space paths**, as offline ([`crate::motion::fallback`]): when the TCP plan cannot
//!    go on — held by the robot itself (IK, a position limit, self-collision), no SDS path, or
//!    no progress after a re-plan — the arm brakes to rest and follows a joint-space path to
//!    the goal planned around everywhere the tracks may be within [`JOINT_PATH_AVOID_S`]
//!    (else around the slow ones where they are), slowed so that no point of the arm moves
//!    faster than [`JOINT_PATH_SPEED_FACTOR`] times the TCP's limit, with the same checks each period; the
//!    tool orientation is then held at the path's ends only (as the offline fallback, and only
//!    when [`ArmOptions::fallback`] allows). A path that is interrupted is planned again from
//!    where the arm comes to rest. The plan (the costly part of a session) is asked for by the
//!    step that finds the arm at rest, which holds, and made between the steps
//!    ([`Session::plan_deferred`]) or else by the next step before it reads its input; that
//!    step follows the path if the arm is still where it was planned from. Either way the
//!    commands are the same. A server's planner thread instead takes the job out
//!    ([`Session::take_plans`], [`Session::plan_elsewhere`]) and hands the result back
//!    ([`Session::adopt_plans`]) without holding the session: its steps never wait for a
//!    plan; they hold (or go on along the old global path) until it is back, which under load
//!    may be some steps later.
//!    A goal found blocked now (the arm there would touch a track) is looked at again every
//!    [`JOINT_RECHECK_S`]; a search that failed waits [`JOINT_REPLAN_WAIT_S`], doubled after
//!    each further failure.
//! 7. After `give_up_s` without progress the session stops (`stopped`, with the reason) until
//!    it is given a new goal.
//!
//! Deterministic: the same creation and the same sequence of steps give the same commands
//! (the tracks are kept in id order; the planners sample with fixed seeds). A re-plan is given
//! [`SessionOptions::replan_budget_ms`] of wall-clock time; one that runs out keeps the path it
//! had, which is the only way wall-clock time can change what a session does.
//!
//! Memory is bounded: a session keeps its last [`MAX_EXECUTED_POINTS`] commands.

pub mod planning;
pub mod report;
pub mod segment;
pub mod simulate;
pub mod track;

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3, Vector6};

use crate::geometry::{Motion, Obstacle, Scene};
use crate::motion::body::ArmBody;
use crate::plan::dwa::{AgentState, Command, Dwa};
use crate::plan::fuzzy::{self, Weights};
use crate::plan::guard::BodyGuard;
use crate::plan::guided::Targets;
use crate::plan::local::{self, Guidance, Weighting};
use crate::plan::params::Aim;
use crate::plan::{AgentParams, PlanError, PlannerKind, Problem, sds};
use crate::robot::arm::{self, ArmOptions};
use crate::robot::collision::SelfClearance;
use crate::robot::ik::IkOptions;
use crate::robot::kinematics::JointRates;
use crate::robot::timing::{JointLimits, JointTrajectory};
use crate::robot::trajectory::largest_step;
use crate::robot::{Joints, Robot};
use crate::validate::FieldError;
use segment::Segment;
use track::{Observation, Tracker};

/// A tracked obstacle slower than this (m/s) is planned around as static by a re-plan.
pub const FROZEN_SPEED_M_S: f64 = 0.05;
/// Progress towards the goal (m) that counts.
pub const PROGRESS_M: f64 = 0.005;
/// A joint-space path is planned around everywhere the tracks are predicted to be for this
/// long (s), if it can be.
pub const JOINT_PATH_AVOID_S: f64 = 0.5;
/// A joint-space path moves no point of the arm faster than this times the TCP's speed
/// limit, by the bound `Σ |q̇ⱼ| rⱼ` (each joint's speed times its sweep radius, as if every
/// joint's contribution were aligned at one point), so the arm's fastest point is slower than
/// that. At 2 the paths were slow enough that a shuttle crossing them came back before they
/// were done: `bench --random-arm 300 --online`, seeds 1–3, went from 647 to 666 arrivals of
/// 697 with 3, with no more contacts (4 gave no more).
pub const JOINT_PATH_SPEED_FACTOR: f64 = 3.0;
/// Least clearance (m) an online session keeps the arm from itself.
pub const MIN_SELF_MARGIN_M: f64 = 0.002;
/// Bisections of the joint motion between two checked poses before the arm is not certified
/// clear of itself.
const SELF_BISECTIONS: u32 = 3;
/// Time between attempts at a joint-space path after one failed (s), doubled after each
/// further failure up to eight times as long.
pub const JOINT_REPLAN_WAIT_S: f64 = 0.5;
/// Time between looks at a goal (or an arm) found blocked now, before a joint-space path is
/// searched for (s).
pub const JOINT_RECHECK_S: f64 = 0.1;
/// After an SDS re-plan for a blocked key node found no path, the wait before a blocked key
/// node asks again (s): the tracks it was blocked by move little in that time, and a search
/// that fails costs up to [`SessionOptions::replan_budget_ms`].
pub const KEY_NODE_REPLAN_WAIT_S: f64 = 0.25;
/// [`SessionOptions::replan_budget_ms`]'s default (ms): what the suite's online figures
/// were measured with, and the server's `--replan-budget-ms` default.
pub const DEFAULT_REPLAN_BUDGET_MS: u64 = 50;
/// Most commands a session keeps (10 minutes at 50 Hz); beyond, the older half is dropped.
pub const MAX_EXECUTED_POINTS: usize = 30_000;
/// Most status changes a session keeps (the older half dropped beyond).
pub const MAX_EVENTS: usize = 1_000;
/// Most obstacles one step may report.
pub const MAX_OBSERVED: usize = 256;
/// The protective stop is checked at poses at most this far apart (m of arm travel).
pub const STOP_SPACING_M: f64 = 0.01;
/// Most checked poses on a protective stop.
const MAX_STOP_POSES: usize = 8;
/// Candidates of the window tried beyond the first before the arm brakes.
const MAX_ALTERNATIVES: usize = 2;
/// Longest time an arm at rest after its protective stop is checked against the predicted
/// obstacles (s).
pub const MAX_DWELL_S: f64 = 0.5;
/// Distance (m) within which a link is pushed away by the joint-space evasion reflex.
pub const EVASION_REACH_M: f64 = 0.08;
/// Shares of the acceleration limits the evasion reflexes try.
const EVASION_SHARES: [f64; 3] = [1.0, 0.5, 0.25];
/// Candidates tried for an evasion when not even stopping is safe.
const MAX_EVASIVE: usize = 8;
/// Shortenings of the TCP's step tried when the joints cannot follow it within their limits.
const SHORTENINGS: [f64; 5] = [1.0, 0.7, 0.5, 0.35, 0.25];

/// The local planners a session can run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OnlinePlanner {
    /// FC-DWA guided by SDS key nodes (eq. 17), re-planned online.
    SdsFcDwa,
    /// FC-DWA towards the goal.
    FcDwa,
    /// Traditional DWA (fixed weights) towards the goal.
    Dwa,
}

impl OnlinePlanner {
    /// The planner of `kind`, when it is one a session can run.
    pub fn from_kind(kind: PlannerKind) -> Option<OnlinePlanner> {
        match kind {
            PlannerKind::SdsFcDwa => Some(OnlinePlanner::SdsFcDwa),
            PlannerKind::FcDwa => Some(OnlinePlanner::FcDwa),
            PlannerKind::Dwa => Some(OnlinePlanner::Dwa),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            OnlinePlanner::SdsFcDwa => "sds-fcdwa",
            OnlinePlanner::FcDwa => "fcdwa",
            OnlinePlanner::Dwa => "dwa",
        }
    }

    fn weighting(self) -> Weighting {
        match self {
            OnlinePlanner::Dwa => Weighting::Fixed,
            _ => Weighting::Fuzzy,
        }
    }

    fn guidance(self) -> Guidance {
        match self {
            OnlinePlanner::SdsFcDwa => Guidance::SdsKeyNodes,
            _ => Guidance::Goal,
        }
    }
}

/// How a session runs (the arm's own options — margin, scaling, orientation — are its
/// [`ArmOptions`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SessionOptions {
    pub planner: OnlinePlanner,
    /// The control period (s): each step commands the state one period ahead. Default 0.02
    /// (50 Hz); 0.001 … 0.1.
    pub period_s: f64,
    /// How long an obstacle no longer observed is kept, predicted (s). Default 0.5.
    pub forget_after_s: f64,
    /// Largest difference between measured joints and the last command (rad) before a step is
    /// refused. Default 0.1.
    pub max_joint_deviation_rad: f64,
    /// Time without progress towards the goal after which the session re-plans (s). Default
    /// 1.5.
    pub stall_s: f64,
    /// Time without progress towards the goal after which the session stops (s). Default 20.
    pub give_up_s: f64,
    /// Wall-clock budget of one re-plan (ms): an SDS re-plan, or each of a joint-space
    /// path's two searches (around where the tracks go, then around the slow ones where they
    /// are). Default 50.
    pub replan_budget_ms: u64,
}

impl Default for SessionOptions {
    fn default() -> Self {
        Self {
            planner: OnlinePlanner::SdsFcDwa,
            period_s: 0.02,
            forget_after_s: 0.5,
            max_joint_deviation_rad: 0.1,
            stall_s: 1.5,
            give_up_s: 20.0,
            replan_budget_ms: DEFAULT_REPLAN_BUDGET_MS,
        }
    }
}

impl SessionOptions {
    /// The steps after which an unobserved track is forgotten whatever the client's clock
    /// says ([`track`] module docs): the control periods `forget_after_s` holds, at least 1.
    pub fn forget_after_steps(&self) -> u64 {
        (self.forget_after_s / self.period_s).ceil().max(1.0) as u64
    }

    /// Checks the options; errors name the field.
    pub fn validate(&self) -> Result<(), FieldError> {
        let within = |field: &str, v: f64, lo: f64, hi: f64, unit: &str| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(FieldError::new(
                    field,
                    format!("must be {lo} … {hi} {unit}, got {v}"),
                ))
            }
        };
        within("period_s", self.period_s, 0.001, 0.1, "s")?;
        within("forget_after_s", self.forget_after_s, 0.0, 10.0, "s")?;
        within(
            "max_joint_deviation_rad",
            self.max_joint_deviation_rad,
            1e-4,
            1.0,
            "rad",
        )?;
        within("stall_s", self.stall_s, 0.1, 60.0, "s")?;
        within("give_up_s", self.give_up_s, self.stall_s, 3600.0, "s")?;
        if !(1..=5_000).contains(&self.replan_budget_ms) {
            return Err(FieldError::new(
                "replan_budget_ms",
                format!("must be 1 … 5000 ms, got {}", self.replan_budget_ms),
            ));
        }
        Ok(())
    }
}

/// What the session is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// Executing the planner's command.
    Moving,
    /// At the goal, at rest.
    Arrived,
    /// The planner's commands were not safe: braking, or at rest, until one is.
    Holding,
    /// Given up (the reason says why): brought to rest; a new goal starts it again.
    Stopped,
}

/// One step's input (SI units).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepInput {
    /// The time of the step (s, session time; later than the last step's).
    pub t_s: f64,
    /// The joints measured now, when the controller reports them.
    pub joints_rad: Option<Joints>,
    /// The obstacles observed (by id).
    pub observed: Vec<Observation>,
    /// A new goal for the TCP.
    pub goal: Option<Point3<f64>>,
}

/// The command for the end of the period, and what the session knows.
#[derive(Debug, Clone, PartialEq)]
pub struct StepOutput {
    /// The command's time: the step's plus the period.
    pub t_s: f64,
    pub positions_rad: Joints,
    pub velocities_rad_s: Joints,
    /// The period's Hermite curve's acceleration at its end ([`segment`]).
    pub accelerations_rad_s2: Joints,
    /// The TCP at the command (m).
    pub tcp_m: Point3<f64>,
    pub status: Status,
    /// Why the session is holding or stopped, or what changed (a re-plan).
    pub reason: Option<String>,
    /// The evaluation weights the window used (eq. 16; the fuzzy controller's for FC-DWA).
    pub weights: Option<Weights>,
    /// The least whole-arm clearance (m) predicted over the checked motion: the period and
    /// the protective stop after it.
    pub clearance_m: f64,
    /// Whether this step adopted a new plan: SDS's global path, or a joint-space path (made
    /// since the step that asked for it, [`Session::plan_deferred`]).
    pub replanned: bool,
    /// Obstacles tracked now.
    pub tracked: usize,
}

/// Why a session could not be created.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CreateError {
    /// An option (the field named).
    #[error("{0}")]
    Invalid(FieldError),
    /// The arm's endpoint checks or the global path.
    #[error(transparent)]
    Motion(crate::motion::MotionError),
}

/// Why a step was refused (the session is unchanged).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StepError {
    #[error("{0}")]
    Invalid(FieldError),
    #[error("t_s = {t_s} s is not after the last step's {last_s} s")]
    InThePast { t_s: f64, last_s: f64 },
    #[error(
        "joints_rad[{joint}] is {deviation_rad:.4} rad from the last command (at most {limit_rad} rad): the arm is not where the session has it"
    )]
    JointsFar {
        joint: usize,
        deviation_rad: f64,
        limit_rad: f64,
    },
}

impl StepError {
    /// The field the error is about (JSON-pointer-like, without the leading slash).
    pub fn field(&self) -> String {
        match self {
            StepError::Invalid(e) => e.field.clone(),
            StepError::InThePast { .. } => "t_s".to_owned(),
            StepError::JointsFar { joint, .. } => format!("joints_rad/{joint}"),
        }
    }
}

/// Counts over a session.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct SessionStats {
    pub steps: usize,
    /// Steps that ended holding.
    pub holding_steps: usize,
    /// Times the session went from moving to holding.
    pub holds: usize,
    pub replans: usize,
}

/// The executed motion: every command, with its status.
#[derive(Debug, Clone, PartialEq)]
pub struct Executed {
    pub trajectory: JointTrajectory,
    pub status: Vec<Status>,
    /// Each change of status: the command's time, the new status and its reason.
    pub events: Vec<(f64, Status, Option<String>)>,
    /// The window's steps (Figs. 6, 10 and 11's data, as a local plan's trace).
    pub trace: Vec<local::StepRecord>,
    /// Commands dropped from the front to bound memory ([`MAX_EXECUTED_POINTS`]).
    pub dropped: usize,
}

/// An online session (module docs).
#[derive(Debug)]
pub struct Session {
    robot: Arc<Robot>,
    options: SessionOptions,
    arm: ArmOptions,
    limits: JointLimits,
    lower: Joints,
    upper: Joints,
    orientation: UnitQuaternion<f64>,
    ik: IkOptions,
    agent: AgentParams,
    problem: Problem,
    /// Obstacles known at creation (true radii): the static ones and those whose motion was
    /// given.
    known: Vec<Obstacle>,
    tracker: Tracker,
    /// This step's scene (true radii): the known obstacles and the tracks.
    scene: Scene,
    /// ... and as the window sees it (agent-inflated).
    agent_scene: Scene,
    /// The known static obstacles alone (true radii).
    fixed: Scene,
    /// Everywhere the scene's obstacles are predicted to be from the end of this period
    /// until [`Session::dwell_s`] after the arm could be at rest: where a stopped arm must
    /// not be.
    dwell: Scene,
    dwa: Dwa,
    guard: BodyGuard,
    targets: Targets,
    global_path: Vec<Point3<f64>>,
    /// Remaining points of the final approach to the goal.
    approach: Vec<Point3<f64>>,
    /// The joint-space path being followed (module docs, 6).
    joint_path: Option<JointPath>,
    /// Whether the session is to change to a joint-space path (once at rest).
    joint_pending: bool,
    /// No joint-space path is planned before this time (after one failed).
    next_joint_plan_s: f64,
    /// Joint-space plans that failed in a row.
    joint_failures: u32,
    /// A joint-space plan asked for at a step (its time and the joints at rest then), to be
    /// made before the next step ([`Session::plan_deferred`]).
    joint_plan_wanted: Option<(f64, Joints)>,
    /// Its result, for the next step to adopt.
    joint_plan_made: Option<(Joints, Result<crate::robot::spline::Spline, NoJointPath>)>,
    /// An SDS re-plan asked for at a step (module docs, 5), to be made before the next step
    /// ([`Session::plan_deferred`]).
    sds_wanted: Option<SdsWanted>,
    /// Its result, for the next step to adopt.
    sds_made: Option<(SdsWanted, Result<sds::SdsResult, PlanError>)>,
    /// No re-plan for a blocked key node before this time (after one found no path).
    next_key_node_replan_s: f64,
    /// Plans handed out ([`Session::take_plans`]) and not yet taken back.
    plans_out: bool,
    /// The goal's generation (one more at each new goal): plans for an older one are dropped.
    plan_epoch: u64,
    /// Steps make no plans themselves ([`Session::plan_elsewhere`]).
    plans_elsewhere: bool,

    state: AgentState,
    q: Joints,
    v: Joints,
    a: Joints,
    t_s: f64,
    last_step_s: Option<f64>,
    status: Status,
    reason: Option<String>,
    best_goal_m: f64,
    /// Last progress towards the goal, or the last re-plan since (s).
    progress_s: f64,
    /// Last progress towards the goal (s).
    progressed_s: f64,
    futile_replans: usize,
    stats: SessionStats,
    executed: Executed,
    /// Scratch for checked poses.
    poses: Vec<(Joints, f64)>,
    /// Where the arm's clearance from itself was last worked out by [`Session::certify`].
    self_anchor: Option<crate::robot::collision::SelfAnchor>,
    /// This step's clearance to keep from the arm itself ([`Session::self_margin_m`]).
    self_keep_m: f64,
    /// Scratch for per-link clearances.
    per_link: Vec<crate::robot::collision::ArmClearance>,
    /// Why the session stopped ([`Status::Stopped`]).
    stop_reason: Option<String>,
}

/// An SDS re-plan asked for: when, why, and whether a joint-space path is to follow if it
/// finds none.
#[derive(Debug, Clone, Copy)]
struct SdsWanted {
    t_s: f64,
    why: &'static str,
    fallback: bool,
}

/// A motion considered for an evasion: its least checked clearance ([`Session::score`]),
/// the period's segment and the TCP's state after it.
#[derive(Debug, Clone)]
struct Evasion {
    clearance_m: f64,
    seg: Segment,
    next: AgentState,
}

/// The evasion to make (module docs, 4), of `evasions`: of those whose checked clearance
/// keeps `keep` (m, ≥ 0, and contact-free), the gentlest — the least bound on the speed of any
/// point of the arm at the period's end, by the joints' sweep radii `sweep_m`; the clearer of
/// equals — else the clearest, if clearer than the protective stop's `stop_m`. An evasion is
/// as fast as it must be, not as fast as the arm can go.
fn choose_evasion(evasions: &[Evasion], keep: f64, stop_m: f64, sweep_m: &Joints) -> Option<usize> {
    let speed = |e: &Evasion| -> f64 {
        e.seg
            .v1
            .iter()
            .zip(sweep_m.iter())
            .map(|(v, r)| v.abs() * r)
            .sum()
    };
    let passing = (0..evasions.len())
        .filter(|&i| evasions[i].clearance_m > 0.0 && evasions[i].clearance_m >= keep)
        .min_by(|&a, &b| {
            let (ea, eb) = (&evasions[a], &evasions[b]);
            speed(ea)
                .total_cmp(&speed(eb))
                .then(eb.clearance_m.total_cmp(&ea.clearance_m))
        });
    passing.or_else(|| {
        (0..evasions.len())
            .filter(|&i| evasions[i].clearance_m > stop_m)
            .max_by(|&a, &b| evasions[a].clearance_m.total_cmp(&evasions[b].clearance_m))
    })
}

/// Why no joint-space path was made.
#[derive(Debug, Clone, PartialEq)]
struct NoJointPath {
    why: String,
    /// Whether the path was searched for (the costly part) — else the arm or the goal was
    /// found blocked now, which is cheap to look at again soon.
    searched: bool,
}

impl NoJointPath {
    /// Found before any search.
    fn blocked(why: String) -> NoJointPath {
        NoJointPath {
            why,
            searched: false,
        }
    }
}

/// A joint-space path being replayed: its spline (from rest to rest) and when it started.
#[derive(Debug, Clone)]
struct JointPath {
    spline: crate::robot::spline::Spline,
    t0_s: f64,
}

/// A safety check that failed: what, where, when.
#[derive(Debug, Clone, PartialEq)]
struct Hazard {
    what: String,
    clearance_m: f64,
    /// Whether it is the robot's own (its kinematics or itself): waiting does not help.
    own: bool,
}

impl Hazard {
    /// A motion the joints cannot make (IK, limits): no clearance was measured.
    fn kinematic(what: String) -> Hazard {
        Hazard {
            what,
            clearance_m: f64::NEG_INFINITY,
            own: true,
        }
    }

    /// A step beyond the joints' velocity or acceleration limits: a slower one may do, so it
    /// is not the robot's own for re-planning.
    fn limits(what: String) -> Hazard {
        Hazard {
            what,
            clearance_m: f64::NEG_INFINITY,
            own: false,
        }
    }

    fn obstacle(what: String, clearance_m: f64) -> Hazard {
        Hazard {
            what,
            clearance_m,
            own: false,
        }
    }

    /// No clearance was measured: the joints could not make the motion.
    fn is_kinematic(&self) -> bool {
        self.clearance_m == f64::NEG_INFINITY
    }
}

impl Session {
    /// A session for `robot` at `problem`'s start (its TCP; the start joints and the kept
    /// orientation are `arm`'s when given) towards its goal, among its obstacles (static, or
    /// with a known motion in session time).
    ///
    /// # Errors
    /// A field of the options ([`CreateError::Invalid`]), or the arm's endpoint checks (start
    /// in collision, goal out of reach...) and SDS's failure ([`CreateError::Motion`]).
    pub fn new(
        robot: Arc<Robot>,
        problem: &Problem,
        arm: &ArmOptions,
        options: SessionOptions,
    ) -> Result<Session, CreateError> {
        use crate::motion::MotionError;
        options.validate().map_err(CreateError::Invalid)?;
        let ends = arm::check_endpoints(&robot, &problem.scene, &problem.start, &problem.goal, arm)
            .map_err(|e| CreateError::Motion(MotionError::from(e)))?;
        let mut agent = problem.agent;
        let ratio = options.period_s / agent.dt_s;
        agent.dt_s = options.period_s;
        agent.v_resolution_m_s *= ratio;
        agent.rate_resolution_rad_s *= ratio;
        let mut problem = problem.clone();
        problem.agent = agent;
        let limits = arm.limits(&robot);
        let known = problem.scene.obstacles.clone();
        let agent_scene = problem.agent_scene();
        let mut dwa = Dwa::new(agent_scene.clone(), agent, problem.params.dwa);
        dwa.set_goal(problem.goal);
        let body = Arc::new(ArmBody::new(
            Arc::clone(&robot),
            ends.start_rad,
            ends.orientation,
            arm.safety_margin_m,
            problem.scene.clone(),
        ));
        let guard = BodyGuard::watching(body, problem.scene.moving_only());
        let mut session = Session {
            lower: Joints::from_fn(robot.dof(), |j| robot.joints[j].lower_rad),
            upper: Joints::from_fn(robot.dof(), |j| robot.joints[j].upper_rad),
            orientation: ends.orientation,
            ik: IkOptions {
                restarts: 0,
                settle: false,
                diagnose: false,
                max_iterations: 30,
                ..IkOptions::default()
            },
            limits,
            arm: ArmOptions {
                start_joints_rad: Some(ends.start_rad),
                orientation: Some(ends.orientation),
                ..*arm
            },
            options,
            agent,
            known,
            tracker: Tracker::default(),
            scene: problem.scene.clone(),
            dwell: problem.scene.clone(),
            fixed: problem.scene.static_only(),
            agent_scene,
            dwa,
            guard,
            targets: Targets::new(vec![problem.goal], &problem.start),
            global_path: Vec::new(),
            approach: Vec::new(),
            joint_path: None,
            joint_pending: false,
            next_joint_plan_s: 0.0,
            joint_failures: 0,
            joint_plan_wanted: None,
            joint_plan_made: None,
            sds_wanted: None,
            sds_made: None,
            next_key_node_replan_s: 0.0,
            plans_out: false,
            plan_epoch: 0,
            plans_elsewhere: false,
            state: AgentState::at_rest_facing(
                problem.start,
                &problem.goal,
                problem.params.dwa.pitch_limit_rad,
            ),
            q: ends.start_rad,
            v: robot.zeros(),
            a: robot.zeros(),
            t_s: 0.0,
            last_step_s: None,
            status: Status::Moving,
            reason: None,
            best_goal_m: (problem.goal - problem.start).norm(),
            progress_s: 0.0,
            progressed_s: 0.0,
            futile_replans: 0,
            stats: SessionStats::default(),
            executed: Executed {
                trajectory: JointTrajectory {
                    joint_names: robot.joints.iter().map(|j| j.name.clone()).collect(),
                    t_s: Vec::new(),
                    positions_rad: Vec::new(),
                    velocities_rad_s: Vec::new(),
                    accelerations_rad_s2: Vec::new(),
                    tcp_m: Vec::new(),
                    clearance_m: Vec::new(),
                },
                status: Vec::new(),
                events: Vec::new(),
                trace: Vec::new(),
                dropped: 0,
            },
            poses: Vec::with_capacity(MAX_STOP_POSES + 2),
            self_anchor: None,
            self_keep_m: robot.self_margin_m.max(MIN_SELF_MARGIN_M),
            per_link: crate::robot::collision::ArmShapes::scratch(&robot),
            stop_reason: None,
            problem,
            robot,
        };
        if options.planner.guidance() == Guidance::SdsKeyNodes
            && let Err(e) = session
                .sds_job(false)
                .run()
                .map(|g| session.adopt_global_path(g))
        {
            // As offline: no global path in Cartesian space — a joint-space path, if the
            // request allows one (`ArmOptions::fallback`).
            if !session.arm.fallback
                || matches!(
                    e,
                    PlanError::StartInCollision { .. } | PlanError::GoalInCollision { .. }
                )
            {
                return Err(CreateError::Motion(MotionError::from(e)));
            }
            session.joint_pending = true;
        }
        session.state = AgentState::at_rest_facing(
            session.problem.start,
            &session.targets.current(),
            session.problem.params.dwa.pitch_limit_rad,
        );
        let c = session.clearance(&session.q.clone(), 0.0);
        session.record(0.0, session.problem.start, c.unwrap_or(f64::INFINITY));
        Ok(session)
    }

    pub fn robot(&self) -> &Arc<Robot> {
        &self.robot
    }

    pub fn options(&self) -> &SessionOptions {
        &self.options
    }

    pub fn status(&self) -> Status {
        self.status
    }

    pub fn reason(&self) -> Option<&str> {
        self.reason.as_deref()
    }

    pub fn stats(&self) -> SessionStats {
        self.stats
    }

    /// The commanded state now: its time, joints and velocities.
    pub fn commanded(&self) -> (f64, Joints, Joints) {
        (self.t_s, self.q, self.v)
    }

    /// The TCP now (m).
    pub fn tcp(&self) -> Point3<f64> {
        self.state.position
    }

    pub fn goal(&self) -> Point3<f64> {
        self.problem.goal
    }

    /// The SDS global path and its key nodes (empty without SDS guidance).
    pub fn global_path(&self) -> (&[Point3<f64>], &[Point3<f64>]) {
        let nodes = if self.global_path.is_empty() {
            &[][..]
        } else {
            self.targets.points()
        };
        (&self.global_path, nodes)
    }

    /// Every command so far (the first point is the start).
    pub fn executed(&self) -> &Executed {
        &self.executed
    }

    /// What was executed as a TCP plan (path and times by forward kinematics of the
    /// commands, the global path and key nodes, the window's trace), for reports and plots.
    pub fn plan(&self) -> crate::plan::Plan {
        let (global, nodes) = self.global_path();
        crate::plan::Plan {
            path: self.executed.trajectory.tcp_m.clone(),
            times_s: Some(self.executed.trajectory.t_s.clone()),
            iterations: self.stats.steps,
            converged: self.status == Status::Arrived,
            energy: Vec::new(),
            key_nodes: nodes.to_vec(),
            global_path: global.to_vec(),
            global_iterations: 0,
            trace: self.executed.trace.clone(),
        }
    }

    /// The tracks now, by id: centre and velocity (m, m/s) at their last observation, and
    /// their radius grown by their uncertainty now.
    /// Obstacles tracked now (at most [`track::MAX_TRACKS`]).
    pub fn tracked(&self) -> usize {
        self.tracker.len()
    }

    pub fn tracks(&self) -> Vec<(String, Point3<f64>, Vector3<f64>, f64)> {
        self.tracker
            .iter()
            .map(|(id, t)| {
                (
                    id.clone(),
                    t.center_at(self.t_s),
                    t.velocity_m_s,
                    t.obstacle(self.t_s, self.options.period_s).radius_m,
                )
            })
            .collect()
    }

    /// Whether a step asked for a plan to be made before the next step
    /// ([`Session::plan_deferred`]).
    pub fn wants_planning(&self) -> bool {
        self.joint_plan_wanted.is_some() || self.sds_wanted.is_some()
    }

    /// Makes the plans the last step asked for (an SDS re-plan, a joint-space path: the
    /// costly part of a session), if any. A caller that steps the session itself may call it
    /// after a step, so that planning is not in the next step's latency; otherwise the next
    /// step makes them first. Either way the commands are the same (the plans are made from
    /// the state the asking step left). Whether it planned.
    pub fn plan_deferred(&mut self) -> bool {
        match self.take_plans() {
            Some(job) => {
                let made = job.run();
                self.adopt_plans(made);
                true
            }
            None => false,
        }
    }

    /// The plans the last step asked for, as a job that owns its inputs (`None` if none), to
    /// be made without holding the session ([`planning::PlanJob::run`]) and handed back with
    /// [`Session::adopt_plans`]. Until then the session asks for no other plan: a step holds
    /// at rest for a joint-space path, or goes on along the old global path.
    pub fn take_plans(&mut self) -> Option<planning::PlanJob> {
        if self.sds_wanted.is_none() && self.joint_plan_wanted.is_none() {
            return None;
        }
        let sds = self.sds_wanted.take().map(|w| (w, self.sds_job(true)));
        let joint = self
            .joint_plan_wanted
            .take()
            .map(|(t, q)| (q, self.joint_job(t)));
        self.plans_out = true;
        Some(planning::PlanJob {
            epoch: self.plan_epoch,
            sds,
            joint,
        })
    }

    /// Takes back the plans of [`Session::take_plans`], for the next step to adopt; plans
    /// made for a goal the session no longer has are dropped.
    pub fn adopt_plans(&mut self, made: planning::PlansMade) {
        if made.epoch != self.plan_epoch {
            return;
        }
        self.plans_out = false;
        if let Some(sds) = made.sds {
            self.sds_made = Some(sds);
        }
        if let Some(joint) = made.joint {
            self.joint_plan_made = Some(joint);
        }
    }

    /// Lets steps never make a plan themselves: a server whose planner thread makes them
    /// ([`Session::take_plans`]) calls it, so that no step waits for a plan, even with the
    /// planner behind. Steps then go on without a plan until it is adopted — as the library's
    /// steps, when each plan is adopted by the step after the one that asked; later under
    /// load (the arm holds at rest meanwhile for a joint-space path).
    pub fn plan_elsewhere(&mut self) {
        self.plans_elsewhere = true;
    }

    /// One control period (module docs).
    ///
    /// # Errors
    /// A step at or before the last one's time, measured joints far from the last command,
    /// or an invalid field; the session is then unchanged.
    pub fn step(&mut self, input: &StepInput) -> Result<StepOutput, StepError> {
        self.validate(input)?;
        let replans_before = self.stats.replans;
        // A plan the last step asked for and nobody made since: made now, before anything of
        // this step is known, so the commands are the same whether or not it was made between
        // the steps (not where a planner thread makes them, `plan_elsewhere`).
        if !self.plans_elsewhere {
            self.plan_deferred();
        }
        let t = input.t_s;
        self.last_step_s = Some(t);
        self.tracker.begin_step();
        for o in &input.observed {
            self.tracker.observe(o);
            crate::preempt::point();
        }
        self.tracker.forget(
            t,
            self.options.forget_after_s,
            self.options.forget_after_steps(),
        );
        self.rebuild_scene(t);
        let replanned = self.adopt_replan(t);
        if let Some(goal) = input.goal
            && goal != self.problem.goal
        {
            self.problem.goal = goal;
            self.joint_plan_wanted = None;
            self.joint_plan_made = None;
            self.sds_wanted = None;
            self.sds_made = None;
            self.plan_epoch += 1;
            self.plans_out = false;
            self.next_key_node_replan_s = 0.0;
            self.dwa.set_goal(goal);
            self.approach.clear();
            self.best_goal_m = (goal - self.state.position).norm();
            self.progress_s = t;
            self.progressed_s = t;
            self.futile_replans = 0;
            self.status = Status::Moving;
            self.reason = None;
            // Straight for the goal until the path to it is made (before the next step).
            self.targets = Targets::new(vec![goal], &self.state.position);
            self.ask_replan(t, "the goal changed", false);
        }
        self.t_s = t;
        let now_q = input.joints_rad.unwrap_or(self.q);
        let now_c = self
            .robot
            .collision
            .min_clearance(&self.robot, &now_q, &self.scene, t);
        let keep = self.arm.safety_margin_m.min(now_c);
        // Likewise from the arm itself: its margin, or no closer than it is. A lower bound
        // of at least the margin decides as the exact value would.
        let self_margin = self.robot.self_margin_m.max(MIN_SELF_MARGIN_M);
        let own_now = self
            .robot
            .collision
            .self_clearance_near(&self.robot, &now_q, &mut self.self_anchor, self_margin)
            .map_or(f64::INFINITY, |s| s.distance_m);
        self.self_keep_m = self_margin.min(own_now);
        let out = match self.status {
            Status::Arrived | Status::Stopped => self.rest(t, keep),
            Status::Moving | Status::Holding => {
                self.replan_if_needed(t);
                if self.status == Status::Stopped {
                    self.rest(t, keep)
                } else {
                    self.drive(t, keep)
                }
            }
        };
        self.stats.steps += 1;
        if self.status == Status::Holding {
            self.stats.holding_steps += 1;
        }
        Ok(StepOutput {
            replanned: replanned || self.stats.replans > replans_before,
            tracked: self.tracker.len(),
            ..out
        })
    }

    fn validate(&self, input: &StepInput) -> Result<(), StepError> {
        let invalid =
            |field: String, reason: String| StepError::Invalid(FieldError::new(field, reason));
        if !input.t_s.is_finite() {
            return Err(invalid("t_s".into(), "must be a finite number".into()));
        }
        let last = self.last_step_s.unwrap_or(self.t_s - f64::EPSILON);
        if input.t_s <= last {
            return Err(StepError::InThePast {
                t_s: input.t_s,
                last_s: last,
            });
        }
        if input.t_s - last > 3600.0 {
            return Err(invalid(
                "t_s".into(),
                format!(
                    "{} s after the last step: at most an hour",
                    input.t_s - last
                ),
            ));
        }
        if let Some(q) = &input.joints_rad {
            for (j, x) in q.iter().enumerate() {
                if !x.is_finite() {
                    return Err(invalid(
                        format!("joints_rad/{j}"),
                        "must be a finite number".into(),
                    ));
                }
                let d = (x - self.q[j]).abs();
                if d > self.options.max_joint_deviation_rad {
                    return Err(StepError::JointsFar {
                        joint: j,
                        deviation_rad: d,
                        limit_rad: self.options.max_joint_deviation_rad,
                    });
                }
            }
        }
        if input.observed.len() > MAX_OBSERVED {
            return Err(invalid(
                "obstacles".into(),
                format!(
                    "{} obstacles; at most {MAX_OBSERVED} per step",
                    input.observed.len()
                ),
            ));
        }
        for (i, o) in input.observed.iter().enumerate() {
            let at = |f: &str| format!("obstacles/{i}/{f}");
            if o.id.is_empty() || o.id.chars().count() > 64 {
                return Err(invalid(at("id"), "must be 1 … 64 characters".into()));
            }
            if input.observed[..i].iter().any(|p| p.id == o.id) {
                return Err(invalid(
                    at("id"),
                    format!("`{}` is observed twice in one step", o.id),
                ));
            }
            if !o
                .center
                .coords
                .iter()
                .all(|x| x.is_finite() && x.abs() < 1e3)
            {
                return Err(invalid(
                    at("center_mm"),
                    "must be finite and within 1000 km".into(),
                ));
            }
            if !(o.radius_m.is_finite() && o.radius_m > 0.0 && o.radius_m < 10.0) {
                return Err(invalid(
                    at("radius_mm"),
                    format!("must be above 0 and below 10 m, got {} m", o.radius_m),
                ));
            }
            if let Some(v) = o.velocity_m_s
                && !(v.iter().all(|x| x.is_finite()) && v.norm() <= 10.0)
            {
                return Err(invalid(
                    at("velocity_mm_s"),
                    "must be finite and at most 10000 mm/s".into(),
                ));
            }
            if !o.t_s.is_finite() || o.t_s > input.t_s + 1e-9 {
                return Err(invalid(
                    at("t_s"),
                    "an observation cannot be from after the step".into(),
                ));
            }
        }
        if let Some(g) = input.goal {
            if !g.coords.iter().all(|x| x.is_finite()) {
                return Err(invalid("goal_mm".into(), "must be finite".into()));
            }
            if !self.problem.scene.workspace.contains(&g) {
                return Err(invalid(
                    "goal_mm".into(),
                    "is outside the session's workspace".into(),
                ));
            }
        }
        Ok(())
    }

    /// This step's scenes: the known obstacles and the tracks as obstacles from now.
    fn rebuild_scene(&mut self, t: f64) {
        self.scene.obstacles.truncate(0);
        self.scene.obstacles.extend_from_slice(&self.known);
        self.scene.obstacles.extend(
            self.tracker
                .iter()
                .map(|(_, tr)| tr.obstacle(t, self.options.period_s)),
        );
        self.agent_scene.obstacles.clear();
        let r = self.agent.radius_m;
        self.agent_scene
            .obstacles
            .extend(self.scene.obstacles.iter().map(|o| Obstacle {
                radius_m: o.radius_m + r,
                ..o.clone()
            }));
        self.dwa.set_scene(&self.agent_scene);
        let to_rest = (0..self.robot.dof())
            .map(|j| self.v[j].abs() / self.limits.acceleration_rad_s2[j])
            .fold(0.0, f64::max);
        let from = t + self.options.period_s;
        self.dwell = self.scene.swept(
            from,
            from + to_rest + 2.0 * self.options.period_s + self.dwell_s(),
            4,
        );
        self.guard
            .observe(self.scene.obstacles.iter().filter(|o| !o.is_static()));
    }

    /// The whole-arm clearance at `q` at `t` from the scene and the floor (m); `None` when
    /// the robot itself is in the way (self-collision), with the pair.
    fn clearance(&self, q: &Joints, t: f64) -> Option<f64> {
        self.self_hazard(q).is_none().then(|| {
            self.robot
                .collision
                .min_clearance(&self.robot, q, &self.scene, t)
        })
    }

    fn self_hazard(&self, q: &Joints) -> Option<SelfClearance> {
        self.robot
            .collision
            .self_clearance(&self.robot, q)
            .filter(|s| !(s.distance_m > 0.0 && s.distance_m >= self.self_margin_m()))
    }

    /// At rest (arrived or stopped): brake to rest if still moving, then stay — unless
    /// something is coming at the arm: it evades as a holding arm does (`Session::evade`).
    /// An arrived arm then holds until it is clear and goes back to its goal; a stopped one
    /// stays stopped, the evasion in its reason.
    fn rest(&mut self, t: f64, keep: f64) -> StepOutput {
        let (seg, _) = segment::braking(
            &self.q,
            &self.v,
            &self.limits.acceleration_rad_s2,
            self.options.period_s,
        );
        let hazard = match self.check_stop(&seg, t, keep) {
            Ok(c) => {
                if self.status == Status::Stopped {
                    self.reason.clone_from(&self.stop_reason);
                }
                return self.execute(seg, t, c, None);
            }
            // The robot's own (its kinematics, itself): moving does not help.
            Err(h) if h.own => return self.execute(seg, t, h.clearance_m, None),
            Err(h) => h,
        };
        if self.status == Status::Arrived {
            self.status = Status::Holding;
            self.stats.holds += 1;
            self.reason = Some(hazard.what);
            // Back to the goal from wherever the evasion ends, on fresh clocks.
            self.best_goal_m = f64::INFINITY;
            self.progress_s = t;
            self.progressed_s = t;
            self.futile_replans = 0;
        } else {
            self.reason = Some(format!(
                "{}; stopped: {}",
                hazard.what,
                self.stop_reason.as_deref().unwrap_or("")
            ));
        }
        let stop_c = self.score(&seg, t);
        let out = self.evade(t, keep, seg, stop_c, None);
        self.follow_joints();
        out
    }

    /// Moving or holding: the window's command if it is safe, else the protective stop.
    fn drive(&mut self, t: f64, keep: f64) -> StepOutput {
        if self.joint_path.is_some() || self.joint_pending {
            return self.drive_joint(t, keep);
        }
        let period = self.options.period_s;
        let pitch_limit = self.problem.params.dwa.pitch_limit_rad;
        let goal = self.problem.goal;
        let at_goal = (self.state.position - goal).norm() <= self.agent.goal_tolerance_m;
        if at_goal && self.approach.is_empty() {
            if let Ok(points) = local::final_approach(
                &self.state,
                0.0,
                &goal,
                &self.agent,
                &self.agent_scene.frozen_at(t),
            ) {
                self.approach = points.into_iter().map(|(p, _)| p).rev().collect();
            }
            if self.approach.is_empty() && self.v.iter().all(|x| *x == 0.0) {
                self.status = Status::Arrived;
                self.reason = None;
                return self.rest(t, keep);
            }
        }
        let mut weights = None;
        let mut hazard: Option<Hazard> = None;
        if let Some(&next_point) = self.approach.last() {
            // The final approach: to the goal, at rest (`local::final_approach`).
            let after = self
                .approach
                .get(self.approach.len().wrapping_sub(2))
                .copied();
            let velocity = after.map_or(Vector3::zeros(), |p| {
                (p - self.state.position) / (2.0 * period)
            });
            match self.propose(&next_point, &velocity, t, keep) {
                Ok((seg, c)) => {
                    self.approach.pop();
                    let mut s = self.state;
                    s.position = next_point;
                    s.v_m_s = velocity.norm();
                    self.state = s;
                    if self.approach.is_empty() {
                        self.status = Status::Arrived;
                        self.reason = None;
                    } else {
                        self.status = Status::Moving;
                    }
                    return self.execute(seg, t, c, None);
                }
                Err(h) => {
                    self.approach.clear();
                    hazard = Some(h);
                }
            }
        } else {
            self.targets
                .advance(&self.state.position, self.subgoal_tolerance());
            let target = self.targets.current();
            let w = match self.options.planner.weighting() {
                Weighting::Fixed => self.problem.params.dwa.weights,
                _ => {
                    let clearance = self
                        .agent_scene
                        .clearance_at(&self.state.position, t)
                        .distance_m;
                    let d_sense = self
                        .problem
                        .params
                        .dwa
                        .d_sense_m
                        .unwrap_or(self.dwa.dist_cap_m());
                    fuzzy::weights(
                        self.targets.dist_goal(&self.state.position),
                        clearance / d_sense,
                    )
                }
            };
            weights = Some(w);
            let aim = match self.problem.params.dwa.aim {
                Aim::Target => target,
                Aim::Lookahead => self.targets.ahead(
                    &self.state.position,
                    self.agent.v_max_m_s * self.agent.predict_time_s,
                ),
            };
            let decision = self.dwa.step(&self.state, t, &aim, &w);
            self.executed.trace.push(local::StepRecord {
                t_s: t,
                state: self.state,
                weights: w,
                clearance_m: self
                    .agent_scene
                    .clearance_at(&self.state.position, t)
                    .distance_m,
                target: self.targets.index(),
                admissible: decision.admissible,
            });
            let tip = self.state.position;
            self.guard.placed(&tip, ArmBody::posture(&self.q));
            let first = match decision.command {
                Some(c) => {
                    self.guard
                        .screen(&self.dwa, &self.state, t, c, &self.agent, pitch_limit)
                }
                None => self.dwa.fallback(&self.state),
            };
            let mut tried: [usize; MAX_ALTERNATIVES] = [usize::MAX; MAX_ALTERNATIVES];
            let mut command = Some(first);
            let mut n = 0;
            while let Some(c) = command {
                match self.try_command(c, t, keep) {
                    Ok((seg, c_min, next)) => {
                        self.state = next;
                        self.status = Status::Moving;
                        self.reason = None;
                        self.note_progress(t);
                        return self.execute(seg, t, c_min, weights);
                    }
                    Err(h) => {
                        hazard.get_or_insert(h);
                    }
                }
                // The window's next best, not yet tried.
                if n >= MAX_ALTERNATIVES {
                    break;
                }
                let candidates = self.dwa.candidates();
                command = self
                    .dwa
                    .best_excluding(&tried[..n])
                    .filter(|i| candidates[*i].command != c)
                    .map(|i| {
                        tried[n] = i;
                        candidates[i].command
                    })
                    .or_else(|| {
                        // The best was `c` itself: skip it.
                        tried[n] = self.dwa.best_excluding(&tried[..n]).unwrap_or(usize::MAX);
                        self.dwa
                            .best_excluding(&tried[..=n])
                            .map(|i| candidates[i].command)
                    });
                n += 1;
            }
        }
        self.hold(t, keep, hazard, weights)
    }

    /// Nothing the planner prefers is safe (`hazard` says why): the protective stop if it is
    /// safe, else the clearest evasion (module docs, 4).
    fn hold(
        &mut self,
        t: f64,
        keep: f64,
        hazard: Option<Hazard>,
        weights: Option<Weights>,
    ) -> StepOutput {
        let period = self.options.period_s;
        let (stop, _) =
            segment::braking(&self.q, &self.v, &self.limits.acceleration_rad_s2, period);
        let stopped = self.check_stop(&stop, t, keep);
        if self.status != Status::Holding {
            self.stats.holds += 1;
        }
        self.status = Status::Holding;
        // Held by the robot itself (its reach, limits or links) while following the TCP
        // plan: the window does not see those, and waiting will not help — a joint-space path
        // (module docs, 6).
        if hazard.as_ref().is_some_and(|h| h.own) && self.joint_path.is_none() && self.arm.fallback
        {
            self.joint_pending = true;
        }
        self.reason = hazard.map(|h| h.what);
        let stop_c = match stopped {
            Ok(c) => {
                let out = self.execute(stop, t, c, weights);
                self.follow_joints();
                return out;
            }
            // Its least clearance over the whole check, to compare the evasions with.
            Err(_) => self.score(&stop, t),
        };
        self.evade(t, keep, stop, stop_c, weights)
    }

    /// Not even the protective stop `stop` (its least checked clearance `stop_c`) is safe:
    /// evade — the reflexes away from where the obstacles are predicted to be (of the TCP,
    /// of the joints), or, with `weights` (the window ran this step), one of the window's
    /// candidates with the most room (its `dist` term); the gentlest that passes the check,
    /// else the clearest, if clearer than the stop; else the stop.
    fn evade(
        &mut self,
        t: f64,
        keep: f64,
        stop: Segment,
        stop_c: f64,
        weights: Option<Weights>,
    ) -> StepOutput {
        let mut evasions = Vec::with_capacity(2 * EVASION_SHARES.len() + MAX_EVASIVE);
        self.reflex(t, &mut evasions);
        self.joint_reflex(t, &mut evasions);
        let candidates = if weights.is_some() {
            self.evasive_candidates()
        } else {
            Vec::new()
        };
        for c in candidates {
            let (next, velocity) = self.advance(c);
            let Ok(seg) = self.follow(&next.position, &velocity) else {
                continue;
            };
            let clearance_m = self.score(&seg, t);
            evasions.push(Evasion {
                clearance_m,
                seg,
                next,
            });
        }
        let chosen = choose_evasion(&evasions, keep.max(0.0), stop_c, &self.robot.sweep_radius_m);
        match chosen.map(|i| evasions.swap_remove(i)) {
            Some(Evasion {
                clearance_m,
                seg,
                next,
            }) => {
                self.state = next;
                self.reason = Some(format!(
                    "evading: {}",
                    self.reason.as_deref().unwrap_or("no safe command")
                ));
                self.execute(seg, t, clearance_m, weights)
            }
            None => {
                let out = self.execute(stop, t, stop_c, weights);
                self.follow_joints();
                out
            }
        }
    }

    /// The evasion reflex: the TCP accelerated (at the arm's TCP acceleration, or half or a
    /// quarter of it) along the gradient of the arm's clearance from everywhere the obstacles
    /// are predicted to be over the dwell ([`Session::dwell_s`]) — finite differences of the
    /// exact clearance along the Jacobian inverse's columns. Those that the joints can
    /// follow, with their least checked clearance, into `out`.
    fn reflex(&mut self, t: f64, out: &mut Vec<Evasion>) {
        const STEP_M: f64 = 0.005;
        let (_, jac) = self.robot.jacobian(&self.q);
        let Some(rates) = JointRates::new(&jac, self.robot.dof()) else {
            return;
        };
        // The clearance from where the obstacles may be, and from the arm itself.
        let objective = |q: &Joints| {
            let own = self
                .robot
                .collision
                .self_clearance(&self.robot, q)
                .map_or(f64::INFINITY, |s| s.distance_m);
            self.robot
                .collision
                .min_clearance(&self.robot, q, &self.dwell, t)
                .min(own)
        };
        let c0 = objective(&self.q);
        let mut gradient = Vector3::zeros();
        for k in 0..3 {
            let mut e = Vector6::zeros();
            e[k] = STEP_M;
            let dq = rates.solve(&e);
            let q = self.q.zip_map(&dq, |q, d| q + d);
            gradient[k] = (objective(&q) - c0) / STEP_M;
        }
        let Some(direction) = gradient.try_normalize(1e-9) else {
            return;
        };
        let period = self.options.period_s;
        let v_now = self.state.velocity();
        let tcp = self.robot.tcp_limits;
        let speed_max = tcp.speed_m_s * self.arm.velocity_scaling;
        let accel_max = tcp.accel_m_s2 * self.arm.acceleration_scaling;
        for share in EVASION_SHARES {
            let mut v_next = v_now + direction * (accel_max * share * period);
            if v_next.norm() > speed_max {
                v_next *= speed_max / v_next.norm();
            }
            let p_next = self.state.position + (v_now + v_next) * (period / 2.0);
            let Ok(seg) = self.follow(&p_next, &v_next) else {
                continue;
            };
            let clearance_m = self.score(&seg, t);
            let limit = self.problem.params.dwa.pitch_limit_rad;
            let next = self.state.moving_along(p_next, &v_next, limit);
            out.push(Evasion {
                clearance_m,
                seg,
                next,
            });
        }
    }

    /// The evasion reflex in joint space, for what the TCP cannot move away (a link far from
    /// the tool, an arm at the reach's edge): the joints accelerated (at their limits, or half
    /// or a quarter of them) along the gradient of a penalty on every link within
    /// [`EVASION_REACH_M`] of where the obstacles are predicted to be over the dwell, or of
    /// the arm itself — `Σ (EVASION_REACH_M − c)²`, so that a link is pushed from all that is
    /// near it at once, the nearest most — by finite differences of the exact clearances. The
    /// tool's orientation is free; the TCP plan turns it back afterwards
    /// ([`Session::follow`]). Those within the joint limits, with their least checked
    /// clearance, into `out`.
    fn joint_reflex(&mut self, t: f64, out: &mut Vec<Evasion>) {
        const STEP_RAD: f64 = 0.002;
        let dof = self.robot.dof();
        let mut per_link = std::mem::take(&mut self.per_link);
        let p0 = self.crowding(&self.q, &self.dwell, t, &mut per_link);
        let mut gradient = self.robot.zeros();
        for j in 0..dof {
            let mut q = self.q;
            q[j] += STEP_RAD;
            // Downhill: away from what is near.
            gradient[j] = -(self.crowding(&q, &self.dwell, t, &mut per_link) - p0) / STEP_RAD;
        }
        self.per_link = per_link;
        if p0 == 0.0 {
            return;
        }
        let period = self.options.period_s;
        let accel = self.limits.acceleration_rad_s2;
        let speed = self.limits.velocity_rad_s;
        let (lower, upper) = (self.lower, self.upper);
        for share in EVASION_SHARES {
            let mut direction = gradient;
            // Up to one pass per joint: a joint that would pass a position limit (by the
            // period or the stop after it) keeps out of the evasion.
            for _ in 0..dof {
                let scale = (0..dof)
                    .filter(|&j| direction[j] != 0.0)
                    .map(|j| accel[j] / direction[j].abs())
                    .fold(f64::INFINITY, f64::min);
                if !scale.is_finite() {
                    break;
                }
                let mut v1 =
                    Joints::from_fn(dof, |j| self.v[j] + direction[j] * scale * share * period);
                // Within the joints' speed limits (a slower speed reached within the
                // acceleration limits).
                let over = (0..dof).map(|j| v1[j].abs() / speed[j]).fold(0.0, f64::max);
                if over > 1.0 {
                    v1 = Joints::from_fn(dof, |j| {
                        let reach = accel[j] * period;
                        (v1[j] / over).clamp(self.v[j] - reach, self.v[j] + reach)
                    });
                }
                let seg = Segment {
                    q0: self.q,
                    v0: self.v,
                    q1: Joints::from_fn(dof, |j| self.q[j] + (self.v[j] + v1[j]) * period / 2.0),
                    v1,
                    period_s: period,
                };
                let (end, _) = segment::stop_position(&seg.q1, &seg.v1, &accel, f64::INFINITY);
                let outside = (0..dof)
                    .find(|&j| direction[j] != 0.0 && (end[j] < lower[j] || end[j] > upper[j]));
                if let Some(j) = outside {
                    direction[j] = 0.0;
                    continue;
                }
                let (rv, ra) = seg.limit_ratios(&speed, &accel);
                if rv > 1.0 + 1e-9 || ra > 1.0 + 1e-9 || seg.position_excess(&lower, &upper).0 > 0.0
                {
                    break;
                }
                let clearance_m = self.score(&seg, t);
                let next = self.tcp_state(&seg.q1, &seg.v1);
                out.push(Evasion {
                    clearance_m,
                    seg,
                    next,
                });
                break;
            }
        }
    }

    /// Up to [`MAX_EVASIVE`] admissible candidates of the window's last step, most room
    /// (`dist` term) first.
    fn evasive_candidates(&self) -> Vec<Command> {
        let (terms, scores) = self.dwa.terms();
        let mut order: Vec<usize> = (0..scores.len())
            .filter(|&i| scores[i] > f64::NEG_INFINITY)
            .collect();
        order.sort_by(|&a, &b| terms[b][2].total_cmp(&terms[a][2]).then(a.cmp(&b)));
        let candidates = self.dwa.candidates();
        order
            .into_iter()
            .take(MAX_EVASIVE)
            .map(|i| candidates[i].command)
            .collect()
    }

    /// The joint-space path (module docs, 6): replayed while its motion is safe; interrupted,
    /// the arm brakes, and once at rest a new path is planned from there.
    fn drive_joint(&mut self, t: f64, keep: f64) -> StepOutput {
        let period = self.options.period_s;
        if let Some(path) = &self.joint_path {
            let end = path.spline.times().last().copied().unwrap_or(0.0);
            let tau = (t + period - path.t0_s).min(end);
            let next = path.spline.at(tau);
            let seg = Segment {
                q0: self.q,
                v0: self.v,
                q1: next.q,
                v1: if tau >= end {
                    self.robot.zeros()
                } else {
                    next.v
                },
                period_s: period,
            };
            let (rv, ra) = seg.limit_ratios(
                &self.limits.velocity_rad_s,
                &self.limits.acceleration_rad_s2,
            );
            let checked = if rv > 1.0 + 1e-6 || ra > 1.0 + 1e-6 {
                Err(Hazard::kinematic(format!(
                    "joint limits: the joint-space path needs {:.0} % of a velocity and {:.0} % of an acceleration limit",
                    rv * 100.0,
                    ra * 100.0
                )))
            } else {
                self.check_stop(&seg, t, keep)
            };
            match checked {
                Ok(c) => {
                    self.progress_s = t;
                    self.progressed_s = t;
                    let arrived = tau >= end;
                    self.status = if arrived {
                        Status::Arrived
                    } else {
                        Status::Moving
                    };
                    self.reason = Some("following a joint-space path".into());
                    if arrived {
                        self.joint_path = None;
                        self.reason = None;
                    }
                    let out = self.execute(seg, t, c, None);
                    self.follow_joints();
                    return out;
                }
                Err(h) => {
                    self.joint_path = None;
                    self.joint_pending = true;
                    return self.hold(t, keep, Some(h), None);
                }
            }
        }
        let at_rest = self.v.iter().all(|x| *x == 0.0);
        if at_rest && t >= self.next_joint_plan_s {
            // The plan is made between the steps (module docs, 6): adopted here when it was
            // made from where the arm still is.
            match self.joint_plan_made.take() {
                Some((from, Ok(spline))) if from == self.q => {
                    self.joint_path = Some(JointPath { spline, t0_s: t });
                    self.joint_pending = false;
                    self.joint_failures = 0;
                    self.stats.replans += 1;
                    return self.drive_joint(t, keep);
                }
                Some((from, Err(failed))) if from == self.q => {
                    // Each failed search in a row doubles the wait (planning is the costly
                    // part of a session: a blocked arm must not spend the server on it); a
                    // goal or an arm blocked now is looked at again soon.
                    self.next_joint_plan_s = t + if failed.searched {
                        self.joint_failures += 1;
                        JOINT_REPLAN_WAIT_S * f64::from(1u32 << (self.joint_failures - 1).min(3))
                    } else {
                        JOINT_RECHECK_S
                    };
                    let h = Hazard::kinematic(format!(
                        "no joint-space path from here yet: {}",
                        failed.why
                    ));
                    return self.hold(t, keep, Some(h), None);
                }
                _ => {
                    if !self.plans_out {
                        self.joint_plan_wanted = Some((t, self.q));
                    }
                    let h = Hazard::kinematic("at rest, planning a joint-space path".into());
                    return self.hold(t, keep, Some(h), None);
                }
            }
        }
        let h = Hazard::kinematic("braking for a joint-space path".into());
        self.hold(t, keep, Some(h), None)
    }

    /// The joint-space path to plan from the arm at rest now to the goal (module docs, 6):
    /// around everywhere the obstacles are predicted to be for a while; if that leaves no way,
    /// around the static ones and the slow tracks where they are.
    fn joint_job(&self, t: f64) -> planning::JointJob {
        planning::JointJob {
            robot: Arc::clone(&self.robot),
            around: self.scene.swept(t, t + JOINT_PATH_AVOID_S, 4),
            frozen: Scene {
                workspace: self.scene.workspace,
                obstacles: self.frozen_obstacles(t),
            },
            t_s: t,
            q: self.q,
            goal: self.problem.goal,
            orientation: self.orientation,
            arm: self.arm,
            budget_ms: self.options.replan_budget_ms,
            tcp_speed_m_s: self.agent.v_max_m_s,
        }
    }

    /// The known static obstacles and, where they are now, the tracks slower than
    /// [`FROZEN_SPEED_M_S`].
    fn frozen_obstacles(&self, t: f64) -> Vec<Obstacle> {
        let mut obstacles: Vec<Obstacle> = self
            .known
            .iter()
            .filter(|o| o.is_static())
            .cloned()
            .collect();
        obstacles.extend(
            self.tracker
                .iter()
                .filter(|(_, tr)| tr.velocity_m_s.norm() < FROZEN_SPEED_M_S)
                .map(|(_, tr)| {
                    Obstacle::sphere(
                        tr.obstacle(t, self.options.period_s).radius_m,
                        Motion::Static {
                            center: tr.center_at(t),
                        },
                    )
                }),
        );
        obstacles
    }

    /// The clearance the arm keeps from itself (m): the robot's self margin, and online at
    /// least [`MIN_SELF_MARGIN_M`] — a stop certified to touch nothing by a hair is not one a
    /// controller tracking the commands within its own error can rely on — or, where the arm
    /// is nearer itself than that now, no nearer.
    fn self_margin_m(&self) -> f64 {
        self.self_keep_m
    }

    /// How long an arm at rest after its protective stop must stay clear of the predicted
    /// obstacles (s): the window's prediction horizon (Table 3's, time-scaled for the arm),
    /// at most [`MAX_DWELL_S`] — a constant-velocity prediction says little beyond that, and
    /// the session keeps watching: an obstacle that keeps coming is evaded then.
    fn dwell_s(&self) -> f64 {
        self.agent.predict_time_s.min(MAX_DWELL_S)
    }

    fn subgoal_tolerance(&self) -> f64 {
        self.problem
            .params
            .dwa
            .subgoal_tolerance_m
            .unwrap_or(2.0 * self.agent.goal_tolerance_m)
    }

    /// The TCP's state one period after `c` (eqs. 7–11 for the heading and speed) and its
    /// velocity then. The position moves by the mean of the velocities at both ends — the
    /// constant acceleration the window's speed change stands for — not by the end one as in
    /// the window's own prediction: so the arm's curve through the two commands does not
    /// accelerate one way and then the other within the period.
    fn advance(&self, c: Command) -> (AgentState, Vector3<f64>) {
        let pitch_limit = self.problem.params.dwa.pitch_limit_rad;
        let period = self.options.period_s;
        let mut next = self.state.advance(c, period, pitch_limit);
        let (v0, v1) = (self.state.velocity(), next.velocity());
        next.position = self.state.position + (v0 + v1) * (period / 2.0);
        (next, v1)
    }

    /// The window's command `c` for one period: the TCP's next state, followed by the arm
    /// within its limits (shortened if need be) and checked.
    fn try_command(
        &mut self,
        c: Command,
        t: f64,
        keep: f64,
    ) -> Result<(Segment, f64, AgentState), Hazard> {
        let mut first_err = None;
        for k in SHORTENINGS {
            let cmd = Command {
                v_m_s: c.v_m_s * k,
                ..c
            };
            // The window's admissible speeds start at the current speed's reach: a shortened
            // step slows the TCP by more than the window allows only for the arm's sake.
            let (next, velocity) = self.advance(cmd);
            match self.propose(&next.position, &velocity, t, keep) {
                Ok((seg, c_min)) => return Ok((seg, c_min, next)),
                Err(h) => {
                    let kinematic = h.is_kinematic();
                    first_err.get_or_insert(h);
                    if !kinematic {
                        break;
                    }
                }
            }
        }
        Err(first_err.unwrap_or_else(|| Hazard::kinematic("no command".into())))
    }

    /// The arm's segment to the TCP at `tip` moving at `velocity`, within the joint limits
    /// and checked (module docs, 3–4).
    fn propose(
        &mut self,
        tip: &Point3<f64>,
        velocity: &Vector3<f64>,
        t: f64,
        keep: f64,
    ) -> Result<(Segment, f64), Hazard> {
        let seg = self.follow(tip, velocity)?;
        let c = self.check_stop(&seg, t, keep)?;
        Ok((seg, c))
    }

    /// The arm's segment to the TCP at `tip` moving at `velocity` (IK warm-started from the
    /// arm now, the joint velocity by the Jacobian's inverse), if the joints can make it
    /// within their limits (module docs, 3).
    fn follow(&self, tip: &Point3<f64>, velocity: &Vector3<f64>) -> Result<Segment, Hazard> {
        // The kept orientation; off the TCP plan (a joint-space path, which holds it only at
        // its ends), the tool's orientation now.
        let orientation = if self.joint_path.is_some() || self.joint_pending {
            self.robot.tcp_pose(&self.q).rotation
        } else {
            self.orientation
        };
        let target = Isometry3::from_parts(Translation3::from(tip.coords), orientation);
        let q1 = self
            .robot
            .solve_ik(&target, &self.q, &self.ik)
            .map_err(|_| {
                Hazard::kinematic(format!(
                    "joint motion: no IK solution near the arm for the TCP at ({:.0}, {:.0}, {:.0}) mm",
                    tip.x * 1e3,
                    tip.y * 1e3,
                    tip.z * 1e3
                ))
            })?
            .q;
        if largest_step(&self.q, &q1).1 > crate::motion::body::MAX_PLACE_STEP_RAD {
            return Err(Hazard::kinematic(
                "joint motion: the IK solution jumps (a singularity or the reach's edge)".into(),
            ));
        }
        let (_, jac) = self.robot.jacobian(&q1);
        let twist = Vector6::new(velocity.x, velocity.y, velocity.z, 0.0, 0.0, 0.0);
        let v1 = JointRates::new(&jac, self.robot.dof())
            .ok_or_else(|| Hazard::kinematic("joint motion: the arm is at a singularity".into()))?
            .solve(&twist);
        let seg = Segment {
            q0: self.q,
            v0: self.v,
            q1,
            v1,
            period_s: self.options.period_s,
        };
        let (rv, ra) = seg.limit_ratios(
            &self.limits.velocity_rad_s,
            &self.limits.acceleration_rad_s2,
        );
        if rv > 1.0 + 1e-9 || ra > 1.0 + 1e-9 {
            return Err(Hazard::limits(format!(
                "joint limits: the TCP's step needs {:.0} % of a velocity and {:.0} % of an acceleration limit",
                rv * 100.0,
                ra * 100.0
            )));
        }
        let (excess, j) = seg.position_excess(&self.lower, &self.upper);
        if excess > 0.0 {
            return Err(Hazard::kinematic(format!(
                "joint limits: {} would pass its limit by {excess:.4} rad",
                self.robot.joints[j].name
            )));
        }
        Ok(seg)
    }

    /// How clear the checked motion of `seg` stays, for comparing evasions: the least
    /// clearance (m) over the poses of [`Session::check_stop`] (a self-collision counts as
    /// its pair's distance) and at rest against the dwell, without stopping at the first
    /// that fails.
    fn score(&mut self, seg: &Segment, t: f64) -> f64 {
        let mut poses = std::mem::take(&mut self.poses);
        self.stop_poses(seg, t, &mut poses);
        let margin = self.self_margin_m();
        let mut least = f64::INFINITY;
        // The arm's clearance from itself at the last pose (m), and whether it is exact.
        let mut own_prev: Option<(f64, bool)> = None;
        for (k, (q, tq)) in poses.iter().enumerate() {
            // A static obstacle, or the floor, is certain: never an evasion.
            let c = if k == 0 {
                f64::INFINITY
            } else {
                let fixed = self
                    .robot
                    .collision
                    .min_clearance(&self.robot, q, &self.fixed, *tq);
                if fixed <= 0.0 {
                    least = f64::NEG_INFINITY;
                    break;
                }
                self.robot
                    .collision
                    .min_clearance(&self.robot, q, &self.scene, *tq)
            };
            // So is the arm into itself. Its clearance may be a lower bound wherever that is
            // above the margin and the least clearance so far (it then changes neither the
            // score nor the test below); otherwise it is exact.
            let floor = margin + if k == 0 { 0.0 } else { least.min(c).max(0.0) } + 1e-9;
            let anchored = self.robot.collision.self_clearance_near(
                &self.robot,
                q,
                &mut self.self_anchor,
                floor,
            );
            let exact_here = self.self_anchor.as_ref().is_some_and(|a| a.is_at(q));
            let own = anchored.map_or(f64::INFINITY, |s| s.distance_m);
            let clear_from_prev = own_prev.is_none_or(|prev| {
                self.self_clear_between_bounds(&poses[k - 1].0, prev, q, (own, exact_here))
            });
            if own <= margin || !clear_from_prev {
                least = f64::NEG_INFINITY;
                break;
            }
            own_prev = Some((own, exact_here));
            if k > 0 {
                least = least.min(c).min(own - margin);
            }
        }
        let rest = poses.last().map_or(seg.q1, |p| p.0);
        least = least.min(
            self.robot
                .collision
                .min_clearance(&self.robot, &rest, &self.dwell, t),
        );
        self.poses = poses;
        least
    }

    /// How crowded the arm at `q` is by `scene` at `t` and by itself: `Σ (EVASION_REACH_M −
    /// c)²` over every link's clearance `c` within [`EVASION_REACH_M`], and the arm's from
    /// itself (m²). `per_link` is scratch.
    fn crowding(
        &self,
        q: &Joints,
        scene: &Scene,
        t: f64,
        per_link: &mut [crate::robot::collision::ArmClearance],
    ) -> f64 {
        self.robot
            .collision
            .clearances(&self.robot, q, scene, t, per_link);
        let own = self
            .robot
            .collision
            .self_clearance(&self.robot, q)
            .map_or(f64::INFINITY, |s| s.distance_m);
        per_link
            .iter()
            .map(|c| c.distance_m)
            .chain(std::iter::once(own))
            .map(|c| (EVASION_REACH_M - c).max(0.0).powi(2))
            .sum()
    }

    /// Whether the arm stays clear of itself between `a` and `b` (self distances `da`, `db`):
    /// their sum exceeds the travel bound, or, bisecting the joint motion up to `depth` times,
    /// each half's does.
    fn self_clear_between(&self, a: &Joints, da: f64, b: &Joints, db: f64, depth: u32) -> bool {
        let travel = self.robot.travel_bound_m(a, b);
        if da + db > travel {
            return true;
        }
        if depth == 0 {
            return false;
        }
        let mid: Joints = Joints::from_fn(a.len(), |j| (a[j] + b[j]) / 2.0);
        let dm = self
            .robot
            .collision
            .self_clearance(&self.robot, &mid)
            .map_or(f64::INFINITY, |s| s.distance_m);
        dm > 0.0
            && self.self_clear_between(a, da, &mid, dm, depth - 1)
            && self.self_clear_between(&mid, dm, b, db, depth - 1)
    }

    /// [`Session::self_clear_between`] on clearances that may be lower bounds (each with
    /// whether it is exact): the test only passes more easily with larger clearances, so one
    /// the bounds fail is tried again with the exact values.
    fn self_clear_between_bounds(
        &self,
        a: &Joints,
        (da, a_exact): (f64, bool),
        b: &Joints,
        (db, b_exact): (f64, bool),
    ) -> bool {
        let exact = |q: &Joints, d: f64, is_exact: bool| {
            if is_exact {
                d
            } else {
                self.robot
                    .collision
                    .self_clearance(&self.robot, q)
                    .map_or(f64::INFINITY, |s| s.distance_m)
            }
        };
        self.self_clear_between(a, da, b, db, SELF_BISECTIONS)
            || (!(a_exact && b_exact)
                && self.self_clear_between(
                    a,
                    exact(a, da, a_exact),
                    b,
                    exact(b, db, b_exact),
                    SELF_BISECTIONS,
                ))
    }

    /// The poses [`Session::check_stop`] checks: now, the end of the period, and the
    /// protective stop from there at most [`STOP_SPACING_M`] of arm travel apart.
    fn stop_poses(&self, seg: &Segment, t: f64, poses: &mut Vec<(Joints, f64)>) {
        let period = seg.period_s;
        let accel = self.limits.acceleration_rad_s2;
        poses.clear();
        poses.push((seg.q0, t));
        poses.push((seg.q1, t + period));
        let (end, to_rest) = segment::stop_position(&seg.q1, &seg.v1, &accel, f64::INFINITY);
        let stop_travel = self.robot.travel_bound_m(&end, &seg.q1);
        let n = ((stop_travel / STOP_SPACING_M).ceil() as usize).clamp(1, MAX_STOP_POSES);
        if to_rest > 0.0 {
            for k in 1..=n {
                let tau = to_rest * k as f64 / n as f64;
                let (q, _) = segment::stop_position(&seg.q1, &seg.v1, &accel, tau);
                poses.push((q, t + period + tau));
            }
        }
    }

    /// Checks the period's segment and the protective stop after it (module docs, 4); the
    /// least clearance, or what fails.
    fn check_stop(&mut self, seg: &Segment, t: f64, keep: f64) -> Result<f64, Hazard> {
        let mut poses = std::mem::take(&mut self.poses);
        self.stop_poses(seg, t, &mut poses);
        let result = self.certify(&poses, seg, keep).and_then(|least| {
            // At rest after the stop, for the dwell time: against everywhere the obstacles
            // are predicted to be.
            let rest = poses.last().map_or(seg.q1, |p| p.0);
            // Contact-free suffices there: the margin is kept by the poses the arm will
            // pass, the dwell is a prediction of where the obstacles may go.
            let c = self.robot.collision.min_clearance(&self.robot, &rest, &self.dwell, t);
            if c <= keep.min(0.0) {
                Err(Hazard::obstacle(
                    format!(
                        "an obstacle is predicted to come within {:.1} mm of the arm within {:.2} s of it stopping",
                        c * 1e3,
                        self.dwell_s()
                    ),
                    c,
                ))
            } else {
                Ok(least.min(c))
            }
        });
        self.poses = poses;
        result
    }

    /// Every pose after the first keeps `keep`, and between consecutive poses the arm is
    /// contact-free: `c_a + c_b` exceeds how far any point of the arm and of an obstacle can
    /// move between them.
    ///
    /// The arm's clearance from itself may be a lower bound from the last pose where it was
    /// worked out ([`crate::robot::collision::ArmShapes::self_clearance_near`], at least
    /// [`crate::robot::collision::SELF_EXACT_M`] and the self margin), and is worked out
    /// exactly wherever a bound would not decide.
    fn certify(
        &mut self,
        poses: &[(Joints, f64)],
        seg: &Segment,
        keep: f64,
    ) -> Result<f64, Hazard> {
        let obstacle_speed = self.scene.max_speed_m_s();
        let seg_travel = seg.travel();
        let mut least = f64::INFINITY;
        let mut prev: Option<(f64, (f64, bool))> = None;
        let self_margin = self.self_margin_m();
        for (k, (q, tq)) in poses.iter().enumerate() {
            let own = self.robot.collision.self_clearance_near(
                &self.robot,
                q,
                &mut self.self_anchor,
                self_margin,
            );
            if let Some(s) = own.filter(|s| !(s.distance_m > 0.0 && s.distance_m >= self_margin)) {
                return Err(Hazard {
                    what: format!(
                        "self-collision: {} and {} would come within {:.1} mm",
                        self.robot.links[s.link_a].name,
                        self.robot.links[s.link_b].name,
                        s.distance_m * 1e3
                    ),
                    clearance_m: s.distance_m,
                    own: true,
                });
            }
            let own_m = own.map_or(f64::INFINITY, |s| s.distance_m);
            let own_exact = self.self_anchor.as_ref().is_some_and(|a| a.is_at(q));
            // The fast minimum; the names only for a failure.
            let c = self
                .robot
                .collision
                .min_clearance(&self.robot, q, &self.scene, *tq);
            if k > 0 {
                least = least.min(c);
                if c < keep {
                    let (_, link, nearest) = self.nearest(q, *tq);
                    return Err(Hazard::obstacle(
                        format!(
                            "{} would come within {:.1} mm of {} at t = {:.2} s (keeps {:.1} mm)",
                            link,
                            c * 1e3,
                            nearest,
                            tq,
                            keep.max(0.0) * 1e3
                        ),
                        c,
                    ));
                }
            }
            if let Some((cp, own_p)) = prev {
                let (q_prev, t_prev) = poses[k - 1];
                let travel: f64 = if k == 1 {
                    (0..self.robot.dof())
                        .map(|j| seg_travel[j] * self.robot.sweep_radius_m[j])
                        .sum()
                } else {
                    self.robot.travel_bound_m(q, &q_prev)
                };
                let bound = travel + obstacle_speed * (tq - t_prev);
                if cp + c <= bound {
                    let (_, link, nearest) = self.nearest(q, *tq);
                    return Err(Hazard::obstacle(
                        format!(
                            "{link} cannot be certified clear of {nearest} between t = {t_prev:.2} and {tq:.2} s"
                        ),
                        (cp + c - bound) / 2.0,
                    ));
                }
                // Two links of one chain close in on each other only by the joints between
                // them: by no more than the arm's travel bound.
                if !self.self_clear_between_bounds(&q_prev, own_p, q, (own_m, own_exact)) {
                    return Err(Hazard {
                        what: format!(
                            "self-collision: the arm cannot be certified clear of itself between t = {t_prev:.2} and {tq:.2} s"
                        ),
                        clearance_m: (own_p.0 + own_m - travel) / 2.0,
                        own: true,
                    });
                }
            }
            prev = Some((c, (own_m, own_exact)));
        }
        Ok(least)
    }

    /// The whole-arm clearance at `q` at `t`, the nearest link's name and what it is near.
    fn nearest(&self, q: &Joints, t: f64) -> (f64, String, String) {
        let mut per_link = crate::robot::collision::ArmShapes::scratch(&self.robot);
        let c = self
            .robot
            .collision
            .clearances(&self.robot, q, &self.scene, t, &mut per_link);
        let link = self.robot.links[c.link].name.clone();
        let nearest = match c.nearest {
            crate::robot::collision::Nearest::Floor => "the floor".to_owned(),
            crate::robot::collision::Nearest::Obstacle(j) => self.obstacle_name(j),
        };
        (c.distance_m, link, nearest)
    }

    fn obstacle_name(&self, j: usize) -> String {
        if j < self.known.len() {
            format!("obstacle {j}")
        } else {
            self.tracker
                .iter()
                .nth(j - self.known.len())
                .map_or_else(|| format!("obstacle {j}"), |(id, _)| format!("`{id}`"))
        }
    }

    /// Commits `seg` as the command.
    fn execute(
        &mut self,
        seg: Segment,
        t: f64,
        clearance_m: f64,
        weights: Option<Weights>,
    ) -> StepOutput {
        let (_, _, a1) = seg.at(1.0);
        self.q = seg.q1;
        self.v = seg.v1;
        self.a = a1;
        self.t_s = t + seg.period_s;
        let tcp = Point3::from(self.robot.tcp_pose(&self.q).translation.vector);
        self.record(self.t_s, tcp, clearance_m);
        StepOutput {
            t_s: self.t_s,
            positions_rad: self.q,
            velocities_rad_s: self.v,
            accelerations_rad_s2: self.a,
            tcp_m: tcp,
            status: self.status,
            reason: self.reason.clone(),
            weights,
            clearance_m,
            replanned: false,
            tracked: 0,
        }
    }

    fn record(&mut self, t: f64, tcp: Point3<f64>, clearance_m: f64) {
        // Bounded memory: beyond [`MAX_EXECUTED_POINTS`] the older half is dropped.
        if self.executed.status.len() >= MAX_EXECUTED_POINTS {
            let n = MAX_EXECUTED_POINTS / 2;
            let tr = &mut self.executed.trajectory;
            tr.t_s.drain(..n);
            tr.positions_rad.drain(..n);
            tr.velocities_rad_s.drain(..n);
            tr.accelerations_rad_s2.drain(..n);
            tr.tcp_m.drain(..n);
            tr.clearance_m.drain(..n);
            self.executed.status.drain(..n);
            self.executed.dropped += n;
        }
        if self.executed.trace.len() >= MAX_EXECUTED_POINTS {
            self.executed.trace.drain(..MAX_EXECUTED_POINTS / 2);
        }
        if self.executed.events.len() >= MAX_EVENTS {
            self.executed.events.drain(..MAX_EVENTS / 2);
        }
        let tr = &mut self.executed.trajectory;
        tr.t_s.push(t);
        tr.positions_rad.push(self.q);
        tr.velocities_rad_s.push(self.v);
        tr.accelerations_rad_s2.push(self.a);
        tr.tcp_m.push(tcp);
        tr.clearance_m.push(clearance_m);
        self.executed.status.push(self.status);
        let changed = self
            .executed
            .events
            .last()
            .is_none_or(|(_, s, _)| *s != self.status);
        if changed {
            self.executed
                .events
                .push((t, self.status, self.reason.clone()));
        }
    }

    /// After a protective stop's period: the TCP's state follows the joints.
    fn follow_joints(&mut self) {
        self.state = self.tcp_state(&self.q, &self.v);
    }

    /// The TCP's state with the arm at `q` moving at `v`.
    fn tcp_state(&self, q: &Joints, v: &Joints) -> AgentState {
        let pose = self.robot.tcp_pose(q);
        let (_, jac) = self.robot.jacobian(q);
        let qd = nalgebra::SVector::<f64, { crate::robot::MAX_DOF }>::from_column_slice(v.padded());
        let twist = jac * qd;
        let lin = Vector3::new(twist[0], twist[1], twist[2]);
        let limit = self.problem.params.dwa.pitch_limit_rad;
        self.state
            .moving_along(Point3::from(pose.translation.vector), &lin, limit)
    }

    fn note_progress(&mut self, t: f64) {
        let d = (self.state.position - self.problem.goal).norm();
        if d < self.best_goal_m - PROGRESS_M {
            self.best_goal_m = d;
            self.progress_s = t;
            self.progressed_s = t;
            self.futile_replans = 0;
        }
    }

    /// Asks for a re-plan when the local planner stalls or a key node ahead is blocked
    /// (module docs, 5), or stops after `give_up_s` without progress.
    fn replan_if_needed(&mut self, t: f64) {
        let d = (self.state.position - self.problem.goal).norm();
        if d < self.best_goal_m - PROGRESS_M {
            self.best_goal_m = d;
            self.progress_s = t;
            self.progressed_s = t;
            self.futile_replans = 0;
        }
        if t - self.progressed_s >= self.options.give_up_s {
            self.status = Status::Stopped;
            self.reason = Some(format!(
                "no progress towards the goal for {:.1} s ({} re-plans)",
                self.options.give_up_s, self.futile_replans
            ));
            self.stop_reason.clone_from(&self.reason);
            return;
        }
        if t - self.progress_s >= self.options.stall_s {
            self.progress_s = t;
            self.futile_replans += 1;
            // First SDS again from here (a joint-space path if it finds none); then, as
            // offline, a joint-space path.
            if self.futile_replans == 1 && self.ask_replan(t, "no progress", true) {
                return;
            }
            self.fall_back_to_joints();
            return;
        }
        // Not while a joint-space path is on (key nodes are not followed then), nor soon
        // after a re-plan found no way round.
        if self.options.planner.guidance() != Guidance::SdsKeyNodes
            || self.global_path.is_empty()
            || self.joint_path.is_some()
            || self.joint_pending
            || t < self.next_key_node_replan_s
        {
            return;
        }
        let margin = self.agent.radius_m + self.arm.safety_margin_m;
        // Only by a track a re-plan plans around (a slow one, frozen where it is): around a
        // fast one it would find the same path, blocked again at the next step — the window
        // steers round those.
        let blocked = self.targets.points()[self.targets.index()..]
            .iter()
            .take(3)
            .any(|p| {
                self.tracker.iter().any(|(_, tr)| {
                    tr.velocity_m_s.norm() < FROZEN_SPEED_M_S
                        && (tr.center_at(t) - p).norm() < tr.radius_m + margin
                })
            });
        if blocked {
            self.ask_replan(t, "a key node ahead is blocked", false);
        }
    }

    /// Asks for SDS again from the TCP, made before the next step ([`Session::plan_deferred`])
    /// and adopted by it ([`Session::adopt_replan`]); `fallback`: if it finds no path, a
    /// joint-space path. Whether the planner re-plans at all (SDS guidance).
    fn ask_replan(&mut self, t: f64, why: &'static str, fallback: bool) -> bool {
        if self.options.planner.guidance() != Guidance::SdsKeyNodes {
            return false;
        }
        if self.plans_out {
            // One plan at a time: this one is asked again if it is still wanted then.
            return true;
        }
        self.sds_wanted = Some(SdsWanted {
            t_s: t,
            why,
            fallback,
        });
        true
    }

    /// Adopts the SDS re-plan the last step asked for, if one was made: its key nodes become
    /// the targets; one that found no path keeps the old path and, if asked, turns to a
    /// joint-space path, or waits [`KEY_NODE_REPLAN_WAIT_S`] before a blocked key node asks
    /// again. Whether it re-planned.
    fn adopt_replan(&mut self, t: f64) -> bool {
        let Some((wanted, made)) = self.sds_made.take() else {
            return false;
        };
        match made {
            Ok(g) => {
                self.adopt_global_path(g);
                self.stats.replans += 1;
                self.reason = Some(format!(
                    "re-planned at t = {:.2} s: {}",
                    wanted.t_s, wanted.why
                ));
                true
            }
            Err(_) => {
                if wanted.fallback {
                    self.fall_back_to_joints();
                } else {
                    self.next_key_node_replan_s = t + KEY_NODE_REPLAN_WAIT_S;
                }
                false
            }
        }
    }

    /// A joint-space path to the goal instead of the TCP plan, if the request allows it.
    fn fall_back_to_joints(&mut self) {
        if self.arm.fallback {
            self.joint_pending = true;
            self.joint_path = None;
        }
    }

    /// The SDS result's key nodes as the targets from the TCP now, and its path.
    fn adopt_global_path(&mut self, g: sds::SdsResult) {
        self.targets = Targets::new(g.key_nodes, &self.state.position);
        self.global_path = g.path;
    }

    /// SDS from the TCP now, over the known static obstacles and, `from_now`, the slow tracks
    /// frozen where they are.
    fn sds_job(&self, from_now: bool) -> planning::SdsJob {
        let t = self.t_s;
        let mut problem = self.problem.clone();
        problem.start = self.state.position;
        problem.scene.obstacles = if from_now {
            self.frozen_obstacles(t)
        } else {
            self.known
                .iter()
                .filter(|o| o.is_static())
                .cloned()
                .collect()
        };
        planning::SdsJob {
            problem,
            robot: Arc::clone(&self.robot),
            q: self.q,
            orientation: self.orientation,
            margin_m: self.arm.safety_margin_m,
            budget_ms: self.options.replan_budget_ms,
        }
    }
}

#[cfg(test)]
mod tests;
