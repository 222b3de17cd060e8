//! Planners and what they share: the [`Planner`] contract, the [`PlanContext`] (deadline,
//! cancel flag, seed), the [`Plan`] they return and the [`PlanError`] they fail with.
//!
//! | name | module | paper |
//! | --- | --- | --- |
//! | `sds-fcdwa` (default) | [`local`], [`guided`] | §3.3.3, eq. 17: FC-DWA towards the SDS key nodes |
//! | `fcdwa` | [`local`], [`fuzzy`] | §3.3.2: DWA with the fuzzy weights of Table 2 |
//! | `dwa` | [`local`], [`dwa`] | §3.2, eqs. 7–16: fixed weights (design §3) |
//! | `dwa-yaw`, `dwa-pitch`, `dwa-obstacle`, `dwa-speed` | [`local`] | Table 1: one term primary |
//! | `sds` | [`sds`] | §2, eqs. 1–6 (global, static: obstacles at t = 0) |
//! | `apf` | [`apf`] | Table 4 baseline (static) |
//! | `rrt`, `rrt-star` | [`rrt`] | Table 4 baselines (static, seeded) |

pub mod apf;
pub mod body;
pub mod dwa;
pub mod energy;
pub mod fuzzy;
pub mod guard;
pub mod guided;
pub mod local;
pub mod metrics;
pub mod outcome;
pub mod params;
pub mod problem;
pub mod rrt;
pub mod sds;
pub mod straight;

pub use outcome::{Code, Reason};

use std::fmt;
use std::str::FromStr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use nalgebra::Point3;

pub use problem::{AgentParams, PlannerParams, Problem};

/// A planner: the same problem and context seed give the same plan, byte for byte.
pub trait Planner {
    /// The name users select it by (`armplan run --planner NAME`).
    fn name(&self) -> &'static str;
    /// Plans `problem`. Every loop honours `ctx` (deadline, cancel flag) and its own cap.
    fn plan(&self, problem: &Problem, ctx: &mut PlanContext) -> Result<Plan, PlanError>;
}

/// Run-time limits and inputs that are not part of the problem.
#[derive(Debug, Clone, Default)]
pub struct PlanContext {
    /// Wall-clock deadline; planners return [`PlanError::TimedOut`] after it.
    pub deadline: Option<Instant>,
    /// Set from another thread to stop a plan ([`PlanError::Cancelled`]).
    pub cancel: Option<Arc<AtomicBool>>,
    /// Seed for planners that sample (each builds its own named RNG from it).
    pub seed: u64,
    /// Set by a planner that fails after doing work: what it had when it failed (the
    /// executed path and trace up to a collision, say), for reports and diagnosis. Never a
    /// success.
    pub partial: Option<Box<Plan>>,
    /// What is running now, for [`PlanError::TimedOut`]'s message ([`Stage`]).
    pub stage: Stage,
    /// The body behind the tip (an arm's links), when the agent is more than a point: SDS and
    /// the dynamic window then plan for it too ([`body`]).
    pub body: Option<Arc<dyn body::Body>>,
    started: Option<Instant>,
}

/// The stage of an arm plan that was running when its deadline passed (`TIMED_OUT`'s `stage`;
/// the HTTP service adds its own, the queue and serialisation: `serve::error::RequestStage`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// The TCP planner.
    #[default]
    Planning,
    /// Inverse kinematics along the TCP path.
    Ik,
    /// Timing the joint path within the limits.
    Timing,
    /// The whole-arm check (points and between them).
    ArmCheck,
    /// A TCP re-plan with the links taken into account.
    Replan,
}

impl Stage {
    pub fn name(self) -> &'static str {
        match self {
            Stage::Planning => "planning",
            Stage::Ik => "inverse kinematics",
            Stage::Timing => "timing",
            Stage::ArmCheck => "the whole-arm check",
            Stage::Replan => "re-planning",
        }
    }

    /// The stable name (`queue`, `planning`, `ik`, ...).
    pub fn code(self) -> &'static str {
        match self {
            Stage::Planning => "planning",
            Stage::Ik => "ik",
            Stage::Timing => "timing",
            Stage::ArmCheck => "arm_check",
            Stage::Replan => "replan",
        }
    }
}

impl PlanContext {
    /// A context with a seed and an optional time budget starting now.
    pub fn new(seed: u64, budget: Option<Duration>) -> Self {
        Self::since(seed, Instant::now(), budget)
    }

    /// A context whose budget started at `started` (a request's arrival: the queue wait and
    /// everything after it count).
    pub fn since(seed: u64, started: Instant, budget: Option<Duration>) -> Self {
        Self {
            deadline: budget.map(|b| started + b),
            cancel: None,
            seed,
            partial: None,
            stage: Stage::default(),
            body: None,
            started: Some(started),
        }
    }

    /// [`PlanContext::check`] with `stage` as the running stage.
    pub fn check_at(&self, stage: Stage) -> Result<(), PlanError> {
        self.check().map_err(|e| match e {
            PlanError::TimedOut { after_ms, .. } => PlanError::TimedOut { after_ms, stage },
            e => e,
        })
    }

    /// `Err` once the deadline has passed or the cancel flag is set. Also a preemption point
    /// of heavy server work ([`crate::preempt::point`]).
    pub fn check(&self) -> Result<(), PlanError> {
        crate::preempt::point();
        if let Some(flag) = &self.cancel
            && flag.load(Ordering::Relaxed)
        {
            return Err(PlanError::Cancelled);
        }
        if let Some(deadline) = self.deadline {
            let now = Instant::now();
            if now >= deadline {
                let after_ms = self
                    .started
                    .map(|s| now.duration_since(s).as_secs_f64() * 1e3)
                    .unwrap_or(0.0);
                return Err(PlanError::TimedOut {
                    after_ms,
                    stage: self.stage,
                });
            }
        }
        Ok(())
    }
}

/// A successful plan, in SI units.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Plan {
    /// The path from start to goal.
    pub path: Vec<Point3<f64>>,
    /// When each point of `path` is reached; `None` for static planners, whose path is checked
    /// against the obstacles at t = 0.
    pub times_s: Option<Vec<f64>>,
    /// The planner's own iteration count (SDS: sweeps).
    pub iterations: usize,
    /// False when the planner stopped at its iteration cap with a valid path.
    pub converged: bool,
    /// SDS (and `sds-fcdwa`, of its global path): total energy before the first and after
    /// every iteration; empty otherwise.
    pub energy: Vec<f64>,
    /// SDS and `sds-fcdwa`: key nodes (sub-goals for a local planner), the goal last.
    pub key_nodes: Vec<Point3<f64>>,
    /// `sds-fcdwa`: the SDS global path it followed (empty otherwise).
    pub global_path: Vec<Point3<f64>>,
    /// `sds-fcdwa`: the SDS iterations spent on the global path (not in `iterations`).
    pub global_iterations: usize,
    /// Local planners: one record per control step.
    pub trace: Vec<local::StepRecord>,
    /// SDS planning for a body ([`body`]): the body's posture at each point of `path`, solved
    /// as the search placed it (the arm's path IK starts each point from it); empty
    /// otherwise.
    pub postures: Vec<body::Posture>,
}

/// Why a plan failed. [`PlanError::code`] is stable and machine-readable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error("the start is inside obstacle {obstacle} (by {depth_m:.6} m)")]
    StartInCollision { obstacle: usize, depth_m: f64 },
    #[error("the goal is inside obstacle {obstacle} (by {depth_m:.6} m)")]
    GoalInCollision { obstacle: usize, depth_m: f64 },
    #[error(
        "no collision-free path: after {iterations} iterations segment {segment} still reaches \
         obstacle {obstacle} (clearance {clearance_m:.6} m)"
    )]
    PathInCollision {
        segment: usize,
        obstacle: usize,
        clearance_m: f64,
        iterations: usize,
    },
    #[error("the returned path reaches obstacle {obstacle} (clearance {clearance_m:.6} m)")]
    Unsafe { obstacle: usize, clearance_m: f64 },
    #[error("the returned path does not end at the goal")]
    GoalNotReached,
    #[error("collision with obstacle {obstacle} at t = {t_s:.2} s")]
    Collision { t_s: f64, obstacle: usize },
    #[error("stuck: no admissible velocity for {steps} consecutive steps (at t = {t_s:.2} s)")]
    Stuck { t_s: f64, steps: usize },
    #[error("stalled: at rest and not moving since t = {since_s:.2} s (a local minimum)")]
    Stalled { since_s: f64 },
    #[error(
        "local minimum of the potential at ({:.3}, {:.3}, {:.3}) m after {iterations} steps",
        at_m[0], at_m[1], at_m[2]
    )]
    LocalMinimum { at_m: [f64; 3], iterations: usize },
    #[error("no path found within {samples} samples")]
    SampleCap { samples: usize },
    #[error("the goal was not reached within the step cap ({steps} steps)")]
    StepCap { steps: usize },
    #[error("the final approach to the goal is blocked by obstacle {obstacle} at t = {t_s:.2} s")]
    GoalApproachBlocked { t_s: f64, obstacle: usize },
    #[error("timed out after {after_ms:.1} ms, during {}", stage.name())]
    TimedOut { after_ms: f64, stage: Stage },
    #[error("cancelled")]
    Cancelled,
    #[error("`rrt-connect` plans an arm's joints: this problem has no robot")]
    NeedsArm,
}

impl PlanError {
    pub fn local_minimum(at: &Point3<f64>, iterations: usize) -> PlanError {
        PlanError::LocalMinimum {
            at_m: [at.x, at.y, at.z],
            iterations,
        }
    }

    /// Stable code (MoveIt-style vocabulary), used in reports and HTTP problems.
    pub fn code(&self) -> Code {
        match self {
            PlanError::StartInCollision { .. } => Code::StartInCollision,
            PlanError::GoalInCollision { .. } => Code::GoalInCollision,
            PlanError::PathInCollision { .. }
            | PlanError::Unsafe { .. }
            | PlanError::GoalNotReached
            | PlanError::Collision { .. }
            | PlanError::Stuck { .. }
            | PlanError::Stalled { .. }
            | PlanError::LocalMinimum { .. }
            | PlanError::SampleCap { .. }
            | PlanError::StepCap { .. }
            | PlanError::GoalApproachBlocked { .. } => Code::PlanningFailed,
            PlanError::TimedOut { .. } => Code::TimedOut,
            PlanError::Cancelled => Code::Cancelled,
            PlanError::NeedsArm => Code::InvalidRequest,
        }
    }

    /// Finer, stable name of the reason (`COLLISION`, `STUCK`, `STEP_CAP`, ...).
    pub fn reason(&self) -> Reason {
        match self {
            PlanError::StartInCollision { .. } => Reason::StartInCollision,
            PlanError::GoalInCollision { .. } => Reason::GoalInCollision,
            PlanError::PathInCollision { .. } => Reason::NoCollisionFreePath,
            PlanError::Unsafe { .. } => Reason::UnsafePath,
            PlanError::GoalNotReached => Reason::GoalNotReached,
            PlanError::Collision { .. } => Reason::Collision,
            PlanError::Stuck { .. } => Reason::Stuck,
            PlanError::Stalled { .. } => Reason::Stalled,
            PlanError::LocalMinimum { .. } => Reason::LocalMinimum,
            PlanError::SampleCap { .. } => Reason::SampleCap,
            PlanError::StepCap { .. } => Reason::StepCap,
            PlanError::GoalApproachBlocked { .. } => Reason::GoalApproachBlocked,
            PlanError::TimedOut { .. } => Reason::TimedOut,
            PlanError::Cancelled => Reason::Cancelled,
            PlanError::NeedsArm => Reason::NoJointPath,
        }
    }
}

/// Every planner armplan knows, by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum PlannerKind {
    SdsFcDwa,
    FcDwa,
    Dwa,
    DwaYaw,
    DwaPitch,
    DwaObstacle,
    DwaSpeed,
    Sds,
    Apf,
    Rrt,
    RrtStar,
    /// RRT-Connect in the arm's joint space (`motion::joint_space`): the arm pipeline's own
    /// planner — the default for a joint-space goal, and the fallback of the others. Not a
    /// point planner: not in [`PlannerKind::ALL`].
    RrtConnect,
}

/// Stands for `rrt-connect` where a point planner is asked for: it plans joints, and a point
/// problem has none ([`PlanError::NeedsArm`]).
struct JointSpace;

impl Planner for JointSpace {
    fn name(&self) -> &'static str {
        "rrt-connect"
    }

    fn plan(&self, _: &Problem, _: &mut PlanContext) -> Result<Plan, PlanError> {
        Err(PlanError::NeedsArm)
    }
}

impl PlannerKind {
    /// Every planner a request or a file may name: [`PlannerKind::ALL`] and `rrt-connect`.
    pub const NAMED: [PlannerKind; 12] = {
        let mut named = [PlannerKind::RrtConnect; 12];
        let mut i = 0;
        while i < PlannerKind::ALL.len() {
            named[i] = PlannerKind::ALL[i];
            i += 1;
        }
        named
    };

    pub const ALL: [PlannerKind; 11] = [
        PlannerKind::SdsFcDwa,
        PlannerKind::FcDwa,
        PlannerKind::Dwa,
        PlannerKind::DwaYaw,
        PlannerKind::DwaPitch,
        PlannerKind::DwaObstacle,
        PlannerKind::DwaSpeed,
        PlannerKind::Sds,
        PlannerKind::Apf,
        PlannerKind::Rrt,
        PlannerKind::RrtStar,
    ];

    /// The six planners of the paper's Table 4, in its order.
    pub const TABLE4: [PlannerKind; 6] = [
        PlannerKind::Dwa,
        PlannerKind::FcDwa,
        PlannerKind::SdsFcDwa,
        PlannerKind::Apf,
        PlannerKind::Rrt,
        PlannerKind::RrtStar,
    ];

    /// The four primary-weight planners of Table 1, in its order.
    pub const TABLE1: [PlannerKind; 4] = [
        PlannerKind::DwaYaw,
        PlannerKind::DwaObstacle,
        PlannerKind::DwaSpeed,
        PlannerKind::DwaPitch,
    ];

    /// The default planner.
    pub const DEFAULT: PlannerKind = PlannerKind::SdsFcDwa;

    pub fn name(self) -> &'static str {
        self.planner().name()
    }

    /// The planner behind the name.
    pub fn planner(self) -> &'static dyn Planner {
        use local::{
            Guidance, LocalPlanner, PRIMARY_WEIGHT as P, SECONDARY_WEIGHT as S, Weighting,
        };
        const fn primary(name: &'static str, w: [f64; 4]) -> LocalPlanner {
            LocalPlanner {
                name,
                weighting: Weighting::Given(fuzzy::Weights {
                    alpha: w[0],
                    beta: w[1],
                    gamma: w[2],
                    mu: w[3],
                }),
                guidance: Guidance::Goal,
            }
        }
        static SDS_FCDWA: LocalPlanner = LocalPlanner {
            name: "sds-fcdwa",
            weighting: Weighting::Fuzzy,
            guidance: Guidance::SdsKeyNodes,
        };
        static FCDWA: LocalPlanner = LocalPlanner {
            name: "fcdwa",
            weighting: Weighting::Fuzzy,
            guidance: Guidance::Goal,
        };
        static DWA: LocalPlanner = LocalPlanner {
            name: "dwa",
            weighting: Weighting::Fixed,
            guidance: Guidance::Goal,
        };
        static DWA_YAW: LocalPlanner = primary("dwa-yaw", [P, S, S, S]);
        static DWA_PITCH: LocalPlanner = primary("dwa-pitch", [S, P, S, S]);
        static DWA_OBSTACLE: LocalPlanner = primary("dwa-obstacle", [S, S, P, S]);
        static DWA_SPEED: LocalPlanner = primary("dwa-speed", [S, S, S, P]);
        match self {
            PlannerKind::SdsFcDwa => &SDS_FCDWA,
            PlannerKind::FcDwa => &FCDWA,
            PlannerKind::Dwa => &DWA,
            PlannerKind::DwaYaw => &DWA_YAW,
            PlannerKind::DwaPitch => &DWA_PITCH,
            PlannerKind::DwaObstacle => &DWA_OBSTACLE,
            PlannerKind::DwaSpeed => &DWA_SPEED,
            PlannerKind::Sds => &sds::Sds,
            PlannerKind::Apf => &apf::Apf,
            PlannerKind::Rrt => &rrt::Rrt { star: false },
            PlannerKind::RrtStar => &rrt::Rrt { star: true },
            PlannerKind::RrtConnect => &JointSpace,
        }
    }

    /// Static planners plan against the obstacles at t = 0 (reports say so).
    pub fn is_static(self) -> bool {
        matches!(
            self,
            PlannerKind::Sds | PlannerKind::Apf | PlannerKind::Rrt | PlannerKind::RrtStar
        )
    }
}

impl fmt::Display for PlannerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An unknown planner name, with the list of known ones.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("unknown planner `{name}`; known planners: {known}")]
pub struct UnknownPlanner {
    pub name: String,
    pub known: String,
}

impl FromStr for PlannerKind {
    type Err = UnknownPlanner;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        PlannerKind::NAMED
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| UnknownPlanner {
                // An input echoed in a message is cut (a 200 KB name stays a short message).
                name: crate::validate::truncated(s, 64).into_owned(),
                known: PlannerKind::NAMED
                    .iter()
                    .map(|k| k.name())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planner_names_round_trip_and_unknown_names_list_the_known() {
        for k in PlannerKind::NAMED {
            assert_eq!(k.name().parse::<PlannerKind>(), Ok(k));
        }
        let e = "astar".parse::<PlannerKind>().unwrap_err();
        assert!(e.to_string().contains("astar") && e.to_string().contains("sds"));
    }

    #[test]
    fn an_expired_deadline_and_a_cancel_flag_stop_a_plan() {
        let ctx = PlanContext::new(0, Some(Duration::ZERO));
        assert!(matches!(ctx.check(), Err(PlanError::TimedOut { .. })));
        let mut ctx = PlanContext::new(0, None);
        let flag = Arc::new(AtomicBool::new(false));
        ctx.cancel = Some(flag.clone());
        assert!(ctx.check().is_ok());
        flag.store(true, Ordering::Relaxed);
        assert_eq!(ctx.check(), Err(PlanError::Cancelled));
    }
}
