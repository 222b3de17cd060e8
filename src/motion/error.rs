//! The one error of an arm request: the point planner's, the arm's, or both when the
//! joint-space fallback failed too. `plan` knows nothing of arms; this is where the two meet.

use crate::plan::{Code, PlanError, Reason};
use crate::robot::arm::ArmError;

/// Why an arm motion (or a point plan run through the same front door) failed.
/// [`MotionError::code`] and [`MotionError::reason`] are stable and machine-readable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MotionError {
    /// The point planner failed (or the deadline passed, or the plan was cancelled).
    #[error(transparent)]
    Plan(PlanError),
    /// The arm could not follow, or an end of the request is invalid for the arm.
    #[error("arm: {0}")]
    Arm(Box<ArmError>),
    /// The requested planner's failure (`first`, whose code and reason this keeps) after
    /// which the joint-space fallback ([`super::fallback`]) failed too.
    #[error("{first}; the joint-space fallback failed too: {fallback}")]
    FallbackFailed {
        first: Box<MotionError>,
        fallback: Box<ArmError>,
    },
}

impl MotionError {
    /// Stable code (MoveIt-style vocabulary), used in reports and HTTP problems.
    pub fn code(&self) -> Code {
        match self {
            MotionError::Plan(e) => e.code(),
            MotionError::Arm(e) => e.code(),
            MotionError::FallbackFailed { first, .. } => first.code(),
        }
    }

    /// Finer, stable name of the reason (`COLLISION`, `STUCK`, `ARM_COLLISION`, ...).
    pub fn reason(&self) -> Reason {
        match self {
            MotionError::Plan(e) => e.reason(),
            MotionError::Arm(e) => e.reason(),
            MotionError::FallbackFailed { first, .. } => first.reason(),
        }
    }

    /// The deadline's or the cancel flag's error, if this is one (an arm stage that was
    /// stopped counts too).
    pub fn stopped(&self) -> Option<&PlanError> {
        match self {
            MotionError::Plan(e @ (PlanError::TimedOut { .. } | PlanError::Cancelled)) => Some(e),
            MotionError::Arm(a) => match &**a {
                ArmError::Stopped(e) => Some(e),
                _ => None,
            },
            _ => None,
        }
    }
}

impl From<PlanError> for MotionError {
    fn from(e: PlanError) -> Self {
        MotionError::Plan(e)
    }
}

impl From<ArmError> for MotionError {
    /// An arm stage stopped by the deadline is the deadline's error.
    fn from(e: ArmError) -> Self {
        match e {
            ArmError::Stopped(p) => MotionError::Plan(p),
            e => MotionError::Arm(Box::new(e)),
        }
    }
}
