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
//!    window's candidates with the most room; and, when none of those gets out of the way
//!    with the margin to spare, a search: the first three joints accelerated at their limits
//!    in every combination of directions (`Session::searched_escapes`). Of those whose
//!    checked clearance keeps the margin (from the static obstacles and the floor too), the
//!    gentlest (least arm speed); else the one whose escape — its acceleration kept up for
//!    [`ESCAPE_HORIZON_S`], then the stop (`Session::escape_score`) — stays clearest, if
//!    clearer than the stop (`choose_evasion`); never one within the self margin, nor within
//!    [`FIXED_FLOOR_M`] of a static obstacle or the floor, which are certain, unlike a
//!    prediction. An arm that has arrived (or stopped) is checked the same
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
//!    ([`Session::take_plans`]) and hands the result back ([`Session::adopt_plans`]) without
//!    holding the session; the next step waits for it (off the async workers), and where it
//!    is not back in time the step makes the plan itself ([`Session::reclaim_plans`]) — the
//!    same plan, from the same state — so the commands are the same under any load.
//!    A goal found blocked now (the arm there would touch a track) is looked at again every
//!    [`JOINT_RECHECK_S`]; a search that failed waits [`JOINT_REPLAN_WAIT_S`], doubled after
//!    each further failure.
//! 7. After `give_up_s` without progress the session stops (`stopped`, with the reason) until
//!    it is given a new goal.
//!
//! Deterministic: the same creation and the same sequence of steps give the same commands
//! (the tracks are kept in id order; the planners sample with fixed seeds; every plan is
//! adopted by the step after the one that asked, wherever it was made). A re-plan is bounded
//! by its work (SDS's sweeps, the joint-space search's samples) and given
//! [`SessionOptions::replan_budget_ms`] of wall-clock time as an abort: one that runs out is
//! a failed re-plan (said in the step's `reason`) — the only way wall-clock time can change
//! what a session does; the default budget is far above what the work bounds let a re-plan
//! take on this project's host (`bench --random-arm --online`: p99 about 11 ms).
//!
//! Memory is bounded: a session keeps its last [`MAX_EXECUTED_POINTS`] commands.

mod drive;
mod evasion;
mod hazard;
mod io;
pub mod planning;
mod replan;
pub mod report;
mod safety;
pub mod segment;
mod session;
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
use crate::robot::arm::ArmOptions;
use crate::robot::collision::SelfClearance;
use crate::robot::ik::IkOptions;
use crate::robot::kinematics::JointRates;
use crate::robot::timing::{JointLimits, JointTrajectory};
use crate::robot::trajectory::largest_step;
use crate::robot::{Joints, Robot};
use crate::validate::FieldError;
use segment::Segment;
use track::{Observation, Tracker};

use hazard::{Hazard, What};
pub use io::*;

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
/// Least clearance (m) an online session keeps the arm from the obstacles and the floor,
/// whatever the request's safety margin (a vendor robot's default is 0): the tracks are
/// estimates, and with no margin at all every millimetre the estimate or the certification
/// is off by is a contact (the UR5e in the online suite, seed 3: contacts of 0.1–1.4 mm).
pub const MIN_SAFETY_MARGIN_M: f64 = 0.002;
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
/// [`SessionOptions::replan_budget_ms`]'s default (ms), and the server's `--replan-budget-ms`
/// default: an abort, far above what a re-plan's work bounds let it take (module docs), so
/// that a loaded host does not change a session's commands; at 50 ms, one of the random arm
/// suite's 1,564 online re-plans ran out (`bench --random-arm 300 --seed 1 --online`: 1,530
/// re-plans made against 1,564 with 5,000 ms).
pub const DEFAULT_REPLAN_BUDGET_MS: u64 = 250;
/// A session's default speed bound for tracks (m/s, [`SessionOptions::track_speed_bound_m_s`]).
///
/// Ours, measured with `bench --online-suite 300` (seeds 2, 3, 4): without it, a sphere seen
/// at rest from the start was grown by nothing, so the arm waited 5 mm from it — and was
/// touched when it set off (1 run of 900); at 0.5 m/s (as at 1 m/s), no contact in the 900
/// runs, arrival 96 / 95 / 93 %; `bench --random-arm 100 --seed 1 --online` arrives 44 of 48
/// at 0.5 m/s as without, 41 at 1 m/s (more holds beside tracks at rest).
pub const DEFAULT_TRACK_SPEED_BOUND_M_S: f64 = 0.5;
/// Largest speed bound for tracks a session takes (m/s).
pub const MAX_TRACK_SPEED_BOUND_M_S: f64 = 5.0;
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
/// How long an escape is followed when evasions are compared (s): the acceleration it
/// starts with kept up this long, then the protective stop (`Session::escape_score`).
pub const ESCAPE_HORIZON_S: f64 = 0.3;
/// The escape's poses are scored every this many periods (and at its last one).
const ESCAPE_STRIDE: usize = 2;
/// The joints whose directions the escape search combines (the arm's first three place the
/// wrist; the others brake): every sign combination of them, `3^n − 1` escapes.
const ESCAPE_JOINTS: usize = 3;
/// Halvings of the way between two scored poses of an escape, to tell the arm's distance from
/// itself without querying a pose that may be into itself (`Session::escape_self`).
const ESCAPE_SELF_SPLITS: u32 = 4;
/// Shortenings of the TCP's step tried when the joints cannot follow it within their limits.
const SHORTENINGS: [f64; 5] = [1.0, 0.7, 0.5, 0.35, 0.25];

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
    /// The scene as escapes are scored in it (`Session::escape_score`): the tracks grown
    /// only until the next look, not by the stop after it — an escape does not stop then,
    /// it is scored again.
    escape_scene: Scene,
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
    /// What the handed-out plans were asked for, to ask again if they are not handed back
    /// before the next step ([`Session::reclaim_plans`]).
    plans_taken: Option<TakenPlans>,
    /// The plans' generation (one more at each new goal, and at each reclaim): plans of an
    /// older one are dropped.
    plan_epoch: u64,

    state: AgentState,
    q: Joints,
    v: Joints,
    a: Joints,
    t_s: f64,
    last_step_s: Option<f64>,
    status: Status,
    reason: ReasonText,
    /// Whether this step's reason is news from the plans it adopted (`REPLANNED`,
    /// `REPLAN_ABORTED`): an ordinary step then keeps it rather than clearing it
    /// ([`Session::moving_on`]).
    planning_news: bool,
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
    stop_reason: ReasonText,
    /// Why the last joint-space search found no path (for [`What::NoJointPathYet`]).
    joint_failure_why: String,
    /// Scratch for composing a reason from another.
    reason_scratch: String,
    /// Scratch of an evasion: the motions considered, the window's candidates, their order.
    evasion_scratch: Vec<Evasion>,
    command_scratch: Vec<Command>,
    order_scratch: Vec<usize>,
}

/// What handed-out plans were asked for: the SDS re-plan and the joint-space path (when, from
/// where).
type TakenPlans = (Option<SdsWanted>, Option<(f64, Joints)>);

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
    /// Whether it keeps the margin from the static obstacles and the floor.
    keeps_fixed: bool,
    /// The least clearance of the escape it begins, kept up over the escape horizon
    /// ([`Session::escape_score`]; −∞ where that goes into what is certain).
    escape_m: f64,
    seg: Segment,
    next: AgentState,
}

/// What the escapes of one step start from ([`Session::escape_start`]).
#[derive(Debug, Clone, Copy, PartialEq)]
struct EscapeStart {
    /// The nearest (m) an escape may come to a static obstacle or the floor.
    floor_fixed_m: f64,
    /// The arm's distance from itself now (m).
    own_m: f64,
}

/// An evasion's score ([`Session::score`]).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Scored {
    /// The least clearance over its checked motion (m; −∞ where it may not be made).
    clearance_m: f64,
    /// Whether every pose keeps the margin from the static obstacles and the floor (or, where
    /// the arm is nearer now, no less than now).
    keeps_fixed: bool,
}

/// The nearest (m) an evasion comes to a static obstacle or the floor when nothing that keeps
/// the margin from them is clearer (`Session::score`; nearer only where the arm is nearer
/// already, and then no nearer than it is).
pub const FIXED_FLOOR_M: f64 = 0.001;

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

#[cfg(test)]
mod tests;
