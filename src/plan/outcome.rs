//! The outcome codes and reasons, one typed vocabulary shared by the planners, the arm pipeline,
//! the API's problem documents, the CLI's reports and scenario files' `[expect]` tables. They
//! serialise as the stable `SCREAMING_SNAKE_CASE` names (`PLANNING_FAILED`, `STALLED`); a file
//! or request naming an unknown one is refused by serde with the list of known ones.

use std::fmt;

use serde::{Deserialize, Serialize};

/// The stable, machine-readable class of a failed plan or arm request (the HTTP service adds
/// its own classes — overload, unknown resources — in `serve::error::ProblemCode`).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Serialize,
    Deserialize,
    utoipa::ToSchema,
)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum Code {
    InvalidRequest,
    StartInCollision,
    GoalInCollision,
    GoalUnreachable,
    NoIkSolution,
    PlanningFailed,
    TimedOut,
    Cancelled,
}

/// The finer reason of a failed plan (a problem document's `reason`).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Serialize,
    Deserialize,
    utoipa::ToSchema,
)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum Reason {
    StartInCollision,
    GoalInCollision,
    NoCollisionFreePath,
    UnsafePath,
    GoalNotReached,
    Collision,
    Stuck,
    Stalled,
    LocalMinimum,
    SampleCap,
    StepCap,
    GoalApproachBlocked,
    TimedOut,
    Cancelled,
    NoIkSolution,
    StartMismatch,
    JointJump,
    JointLimits,
    ArmCollision,
    SelfCollision,
    NoJointPath,
}

macro_rules! names {
    ($t:ty, $($v:ident => $s:literal),* $(,)?) => {
        impl $t {
            /// The stable name.
            pub fn as_str(self) -> &'static str {
                match self { $(<$t>::$v => $s),* }
            }
            /// Every value, in declaration order.
            pub const ALL: &'static [$t] = &[$(<$t>::$v),*];
        }
        impl fmt::Display for $t {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.as_str())
            }
        }
        impl PartialEq<&str> for $t {
            fn eq(&self, other: &&str) -> bool {
                self.as_str() == *other
            }
        }
    };
}

names!(Code,
    InvalidRequest => "INVALID_REQUEST",
    StartInCollision => "START_IN_COLLISION",
    GoalInCollision => "GOAL_IN_COLLISION",
    GoalUnreachable => "GOAL_UNREACHABLE",
    NoIkSolution => "NO_IK_SOLUTION",
    PlanningFailed => "PLANNING_FAILED",
    TimedOut => "TIMED_OUT",
    Cancelled => "CANCELLED",
);

names!(Reason,
    StartInCollision => "START_IN_COLLISION",
    GoalInCollision => "GOAL_IN_COLLISION",
    NoCollisionFreePath => "NO_COLLISION_FREE_PATH",
    UnsafePath => "UNSAFE_PATH",
    GoalNotReached => "GOAL_NOT_REACHED",
    Collision => "COLLISION",
    Stuck => "STUCK",
    Stalled => "STALLED",
    LocalMinimum => "LOCAL_MINIMUM",
    SampleCap => "SAMPLE_CAP",
    StepCap => "STEP_CAP",
    GoalApproachBlocked => "GOAL_APPROACH_BLOCKED",
    TimedOut => "TIMED_OUT",
    Cancelled => "CANCELLED",
    NoIkSolution => "NO_IK_SOLUTION",
    StartMismatch => "START_MISMATCH",
    JointJump => "JOINT_JUMP",
    JointLimits => "JOINT_LIMITS",
    ArmCollision => "ARM_COLLISION",
    SelfCollision => "SELF_COLLISION",
    NoJointPath => "NO_JOINT_PATH",
);

#[cfg(test)]
mod tests {
    use super::*;

    /// What serde writes for a unit variant.
    fn name<T: Serialize>(v: &T) -> String {
        match serde_json::to_value(v) {
            Ok(serde_json::Value::String(s)) => s,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn the_names_are_what_serde_writes_and_reads() {
        for c in Code::ALL {
            assert_eq!(name(c), c.as_str());
            let back: Code = serde_json::from_value(serde_json::json!(c.as_str())).expect("reads");
            assert_eq!(back, *c);
        }
        for r in Reason::ALL {
            assert_eq!(name(r), r.as_str());
        }
        assert!(serde_json::from_value::<Code>(serde_json::json!("PLANING_FAILED")).is_err());
        assert_eq!(Code::TimedOut.to_string(), "TIMED_OUT");
    }
}
