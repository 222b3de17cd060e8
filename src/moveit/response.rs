//! A plan written as MoveIt's `MotionPlanResponse`: the joint trajectory with MoveIt's field
//! names (`positions`, `velocities`, `accelerations`, `time_from_start: {sec, nanosec}`), the
//! planning time (s) and the `MoveItErrorCodes` value.

use serde_json::{Value, json};

use super::{codes, error_code};
use crate::robot::timing::JointTrajectory;
use crate::scenario::runner::Run;

/// `{sec, nanosec}` of a time from the start (s, ≥ 0), rounded to the nanosecond.
pub fn duration(t_s: f64) -> Value {
    let ns = (t_s.max(0.0) * 1e9).round();
    let sec = (ns / 1e9).floor();
    json!({"sec": sec as i64, "nanosec": (ns - sec * 1e9) as u32})
}

/// The MoveIt error code of a run: 1 when it planned.
pub fn run_code(run: &Run) -> i32 {
    match run.outcome() {
        Ok(_) => codes::SUCCESS,
        Err(e) => error_code(e.code()),
    }
}

/// The `motion_plan_response` of a run for the planning group `group_name`: on success the
/// whole trajectory, on failure an empty one with the failure's code.
pub fn motion_plan_response(run: &Run, group_name: &str) -> Value {
    let frame = run
        .robot
        .as_ref()
        .map_or(String::new(), |r| r.root_link_name().to_owned());
    let trajectory = run
        .outcome()
        .ok()
        .and_then(|d| d.arm.as_ref())
        .map(|a| &a.trajectory);
    of_trajectory(
        trajectory,
        &frame,
        group_name,
        run.plan_time.as_secs_f64(),
        run_code(run),
    )
}

/// A `motion_plan_response` from its parts: the trajectory (none on failure), the planning
/// frame, the group, the planning time (s) and the error code.
pub fn of_trajectory(
    trajectory: Option<&JointTrajectory>,
    frame: &str,
    group_name: &str,
    planning_time_s: f64,
    code: i32,
) -> Value {
    let (start, joint_trajectory) = match trajectory {
        Some(t) => {
            let points: Vec<Value> = (0..t.t_s.len())
                .map(|k| {
                    json!({
                        "positions": &t.positions_rad[k],
                        "velocities": &t.velocities_rad_s[k],
                        "accelerations": &t.accelerations_rad_s2[k],
                        "effort": [],
                        "time_from_start": duration(t.t_s[k]),
                    })
                })
                .collect();
            (
                json!({"joint_state": {"name": t.joint_names, "position": t.positions_rad.first()}}),
                json!({"header": {"frame_id": frame}, "joint_names": t.joint_names, "points": points}),
            )
        }
        None => (
            json!({}),
            json!({"header": {"frame_id": frame}, "joint_names": [], "points": []}),
        ),
    };
    json!({
        "trajectory_start": start,
        "group_name": group_name,
        "trajectory": {"joint_trajectory": joint_trajectory},
        "planning_time": planning_time_s,
        "error_code": {"val": code},
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_split_into_seconds_and_nanoseconds() {
        assert_eq!(duration(1.25), json!({"sec": 1, "nanosec": 250_000_000}));
        assert_eq!(duration(0.0), json!({"sec": 0, "nanosec": 0}));
        // Rounded to the nanosecond, never 1e9 nanoseconds.
        assert_eq!(duration(2.999_999_999_7), json!({"sec": 3, "nanosec": 0}));
        assert_eq!(duration(-1.0), json!({"sec": 0, "nanosec": 0}));
    }
}
