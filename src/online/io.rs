//! What a session takes and gives: its options, a step's input and output, its errors,
//! statistics and the executed motion.

use super::*;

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

    pub(super) fn weighting(self) -> Weighting {
        match self {
            OnlinePlanner::Dwa => Weighting::Fixed,
            _ => Weighting::Fuzzy,
        }
    }

    pub(super) fn guidance(self) -> Guidance {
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
    /// How fast a tracked obstacle may move that its estimate has not caught (m/s): until the
    /// arm can have reacted (the next step's look and the stop after it), each track is grown
    /// by what it could cover at this speed (less
    /// its own; or at the fastest it has been seen to move, if faster) — so that a sphere at
    /// rest in the arm's way may set off without reaching the margin before the arm can
    /// react. Default 0.5 (ISO 13855 takes 1.6 m/s for a walking person, 2 m/s for a
    /// hand: a cell with people sets that); 0 … 5.
    pub track_speed_bound_m_s: f64,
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
            track_speed_bound_m_s: DEFAULT_TRACK_SPEED_BOUND_M_S,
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
        // As a request names it (mm/s).
        within(
            "track_speed_bound_mm_s",
            self.track_speed_bound_m_s * 1e3,
            0.0,
            MAX_TRACK_SPEED_BOUND_M_S * 1e3,
            "mm/s",
        )?;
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
    pub reason: ReasonText,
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

impl Default for StepOutput {
    /// An output to step into ([`Session::step_into`]): no command yet.
    fn default() -> Self {
        StepOutput {
            t_s: 0.0,
            positions_rad: Joints::zeros(0),
            velocities_rad_s: Joints::zeros(0),
            accelerations_rad_s2: Joints::zeros(0),
            tcp_m: Point3::origin(),
            status: Status::Moving,
            reason: ReasonText::default(),
            weights: None,
            clearance_m: f64::INFINITY,
            replanned: false,
            tracked: 0,
        }
    }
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
    /// The field the error is about, as a path in the step's input.
    pub fn path(&self) -> crate::validate::FieldPath {
        use crate::validate::FieldPath;
        match self {
            StepError::Invalid(e) => e.path.clone(),
            StepError::InThePast { .. } => FieldPath::key("t_s"),
            StepError::JointsFar { joint, .. } => FieldPath::key("joints_rad").at(*joint),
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

/// The class of a session's reason: a closed vocabulary a client branches on, beside the
/// words (`reason_code` beside `reason` in the HTTP step). It serialises as its stable
/// `SCREAMING_SNAKE_CASE` name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, utoipa::ToSchema)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum ReasonCode {
    /// The window had no candidate at all.
    NoCommand,
    /// No IK solution near the arm for the TCP's next point.
    NoIkSolution,
    /// The IK solution jumps (a singularity or the reach's edge).
    IkJump,
    /// The arm is at a singularity.
    Singular,
    /// The TCP's step, or the joint-space path's, needs more than a velocity or an
    /// acceleration limit.
    JointLimits,
    /// A joint would pass its position limit.
    PositionLimit,
    /// An obstacle is predicted to come within the margin of the arm at rest.
    ObstacleDwell,
    /// A link would come within the margin of an obstacle or the floor.
    ObstacleNear,
    /// A link cannot be certified clear of an obstacle between two checked times.
    ObstacleUncertified,
    /// Two links would come within the self margin.
    SelfNear,
    /// The arm cannot be certified clear of itself between two checked times.
    SelfUncertified,
    /// No joint-space path from here yet.
    NoJointPathYet,
    /// At rest, planning a joint-space path.
    PlanningJointPath,
    /// Braking for a joint-space path.
    BrakingForJointPath,
    /// Following a joint-space path.
    FollowingJointPath,
    /// A new global path was adopted.
    Replanned,
    /// A re-plan ran past its wall-clock budget and was given up (the only way the host's
    /// speed changes what a session does).
    ReplanAborted,
    /// No progress towards the goal for the session's `give_up_s`: stopped.
    NoProgress,
}

/// A session's reason (why it holds or stopped, or what changed): its [`ReasonCode`] and its
/// words, kept in a buffer that is rewritten in place, so that saying it again each step
/// allocates nothing once the buffer has grown to the longest reason.
#[derive(Debug, Default)]
pub struct ReasonText {
    text: String,
    code: Option<ReasonCode>,
}

impl ReasonText {
    /// The reason, if there is one.
    pub fn as_deref(&self) -> Option<&str> {
        self.code.is_some().then_some(self.text.as_str())
    }

    /// The reason's class, if there is one.
    pub fn code(&self) -> Option<ReasonCode> {
        self.code
    }

    /// No reason.
    pub fn clear(&mut self) {
        self.text.clear();
        self.code = None;
    }

    /// The reason `code`, in the words `text`.
    pub fn set(&mut self, code: ReasonCode, text: &str) {
        self.text.clear();
        self.text.push_str(text);
        self.code = Some(code);
    }

    /// The buffer, emptied, to write the words of a reason of class `code` into.
    pub fn write(&mut self, code: ReasonCode) -> &mut String {
        self.text.clear();
        self.code = Some(code);
        &mut self.text
    }

    /// The buffer, kept, to add to the reason's words (its class kept; `code` if it had none).
    pub fn write_more(&mut self, code: ReasonCode) -> &mut String {
        self.code.get_or_insert(code);
        &mut self.text
    }

    /// Whether there is a reason.
    pub fn is_some(&self) -> bool {
        self.code.is_some()
    }
}

impl Clone for ReasonText {
    fn clone(&self) -> Self {
        ReasonText {
            text: self.text.clone(),
            code: self.code,
        }
    }

    /// Reuses this buffer.
    fn clone_from(&mut self, source: &Self) {
        self.text.clone_from(&source.text);
        self.code = source.code;
    }
}

impl PartialEq for ReasonText {
    fn eq(&self, other: &Self) -> bool {
        self.code == other.code && self.as_deref() == other.as_deref()
    }
}

impl serde::Serialize for ReasonText {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.as_deref().serialize(s)
    }
}
