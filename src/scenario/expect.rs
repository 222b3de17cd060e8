//! `[expect.<planner>]` tables: what a scenario's run must show, checked by `armplan check`.
//! Lengths are in the scenario file's units.

use serde::Deserialize;

use super::runner::Run;
use crate::validate::{self, FieldError};

/// One planner's expectations; every field is optional and only the given ones are checked.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Expectation {
    /// The run succeeds (or, with `false`, fails).
    pub success: Option<bool>,
    /// The failure code when it fails (`GOAL_IN_COLLISION`, `PLANNING_FAILED`, ...).
    pub failure: Option<crate::plan::Code>,
    /// The finer failure reason (`STEP_CAP`, `COLLISION`, `STUCK`, ...).
    pub reason: Option<crate::plan::Reason>,
    /// Minimum clearance at least this.
    pub min_clearance_ge: Option<f64>,
    /// Path length at most this.
    pub path_length_le: Option<f64>,
    /// Iterations at most this.
    pub iterations_le: Option<usize>,
    /// The SDS energy history never increases.
    pub energy_non_increasing: Option<bool>,
    /// Arm scenarios: the whole-arm clearance (every link, every obstacle, the floor) at least
    /// this.
    pub min_arm_clearance_ge: Option<f64>,
    /// Arm scenarios: whether the TCP plan had to be redone with the links taken into account.
    pub arm_replanned: Option<bool>,
    /// Arm scenarios: the largest total travel of any wrist joint (the last three; degrees)
    /// at least this.
    pub wrist_travel_deg_ge: Option<f64>,
}

/// One expectation the run did not meet.
#[derive(Debug, Clone, PartialEq)]
pub struct Miss {
    pub what: &'static str,
    pub expected: String,
    pub actual: String,
}

impl std::fmt::Display for Miss {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: expected {}, got {}",
            self.what, self.expected, self.actual
        )
    }
}

impl Expectation {
    pub(super) fn validate(&self) -> Result<(), FieldError> {
        if let Some(v) = self.min_clearance_ge {
            validate::finite("min_clearance_ge", v)?;
        }
        if let Some(v) = self.min_arm_clearance_ge {
            validate::finite("min_arm_clearance_ge", v)?;
        }
        if let Some(v) = self.wrist_travel_deg_ge {
            validate::finite("wrist_travel_deg_ge", v)?;
        }
        if let Some(v) = self.path_length_le {
            validate::positive("path_length_le", v)?;
        }
        if self.success == Some(true) && (self.failure.is_some() || self.reason.is_some()) {
            return Err(FieldError::new(
                "failure",
                "failure and reason cannot be given together with success = true",
            ));
        }
        Ok(())
    }

    /// Every expectation `run` misses (empty: all met).
    pub fn check(&self, run: &Run) -> Vec<Miss> {
        let mut misses = Vec::new();
        let mut miss = |what, expected: String, actual: String| {
            misses.push(Miss {
                what,
                expected,
                actual,
            })
        };
        let outcome = run.outcome();
        let success = outcome.is_ok();
        let expected_success = self
            .success
            .unwrap_or(self.failure.is_none() && self.reason.is_none());
        if expected_success != success {
            miss(
                "success",
                expected_success.to_string(),
                match &outcome {
                    Ok(_) => "true".to_owned(),
                    Err(e) => format!("false ({}: {e})", e.code()),
                },
            );
        }
        if let (Some(code), Err(e)) = (&self.failure, &outcome)
            && e.code() != *code
        {
            miss("failure", code.to_string(), format!("{} ({e})", e.code()));
        }
        if let (Some(reason), Err(e)) = (&self.reason, &outcome)
            && e.reason() != *reason
        {
            miss(
                "reason",
                reason.to_string(),
                format!("{} ({e})", e.reason()),
            );
        }
        let Ok(done) = outcome else {
            return misses;
        };
        let k = 1.0 / run.units.to_si();
        if let Some(min) = self.min_clearance_ge {
            let got = done.metrics.min_clearance.distance_m * k;
            if got.is_nan() || got < min {
                miss("min_clearance_ge", min.to_string(), format!("{got:.6}"));
            }
        }
        if let Some(max) = self.path_length_le {
            let got = done.metrics.path_length_m * k;
            if got.is_nan() || got > max {
                miss("path_length_le", max.to_string(), format!("{got:.6}"));
            }
        }
        if let Some(max) = self.iterations_le
            && done.plan.iterations > max
        {
            miss(
                "iterations_le",
                max.to_string(),
                done.plan.iterations.to_string(),
            );
        }
        let arm_wanted = self.min_arm_clearance_ge.is_some()
            || self.arm_replanned.is_some()
            || self.wrist_travel_deg_ge.is_some();
        match &done.arm {
            None if arm_wanted => miss(
                "arm",
                "an arm plan".to_owned(),
                "none (not an arm scenario)".to_owned(),
            ),
            None => {}
            Some(arm) => {
                if let Some(min) = self.min_arm_clearance_ge {
                    let got = arm.min_clearance.distance_m * k;
                    if got.is_nan() || got < min {
                        miss("min_arm_clearance_ge", min.to_string(), format!("{got:.6}"));
                    }
                }
                if let Some(want) = self.arm_replanned
                    && arm.replanned != want
                {
                    miss("arm_replanned", want.to_string(), arm.replanned.to_string());
                }
                if let Some(min) = self.wrist_travel_deg_ge {
                    let got = arm.trajectory.wrist_travel_rad().to_degrees();
                    if got.is_nan() || got < min {
                        miss("wrist_travel_deg_ge", min.to_string(), format!("{got:.3}"));
                    }
                }
            }
        }
        if self.energy_non_increasing == Some(true) {
            let e = &done.plan.energy;
            if e.is_empty() {
                miss(
                    "energy_non_increasing",
                    "an energy history".to_owned(),
                    "none".to_owned(),
                );
            } else if let Some(k) = e.windows(2).position(|w| w[1] > w[0]) {
                miss(
                    "energy_non_increasing",
                    "no increase".to_owned(),
                    format!("{} -> {} at iteration {}", e[k], e[k + 1], k + 1),
                );
            }
        }
        misses
    }
}
