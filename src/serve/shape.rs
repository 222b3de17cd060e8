//! The shape of a JSON request body, checked before it is deserialised: objects where the
//! schema says object (serde would also take a positional array for a struct), and fixed-size
//! arrays of exactly their length (serde reports one element too many as a JSON syntax error,
//! "trailing characters", without a pointer). Each error is a 422 `INVALID_REQUEST` with the
//! JSON pointer of the field. `null` stands for an absent optional field and passes.

use serde_json::Value;

use super::error::ApiError;
use crate::robot::MAX_DOF;
use crate::validate::json_kind;

/// `POST /v1/plans`.
pub fn plan_request(body: &Value) -> Result<(), ApiError> {
    object(Some(body), "")?;
    if let Some(start) = present(body, "start") {
        object(Some(start), "/start")?;
        fixed(start.get("tcp_mm"), "/start/tcp_mm", 3)?;
        // Its exact length is the robot's joint count, checked once the robot is known.
        at_most(start.get("joints_rad"), "/start/joints_rad", MAX_DOF)?;
    }
    fixed(body.get("goal_mm"), "/goal_mm", 3)?;
    if let Some(goal) = present(body, "goal") {
        object(Some(goal), "/goal")?;
        at_most(goal.get("joints_rad"), "/goal/joints_rad", MAX_DOF)?;
        if let Some(pose) = present(goal, "pose") {
            object(Some(pose), "/goal/pose")?;
            fixed(pose.get("position_mm"), "/goal/pose/position_mm", 3)?;
            fixed(pose.get("quaternion_xyzw"), "/goal/pose/quaternion_xyzw", 4)?;
        }
    }
    if let Some(o) = present(body, "orientation")
        && !o.is_string()
    {
        object(Some(o), "/orientation")?;
        fixed(o.get("quaternion_xyzw"), "/orientation/quaternion_xyzw", 4)?;
    }
    if let Some(Value::Array(obstacles)) = body.get("obstacles") {
        for (i, o) in obstacles.iter().enumerate() {
            let at = format!("/obstacles/{i}");
            object(Some(o), &at)?;
            fixed(o.get("center_mm"), &format!("{at}/center_mm"), 3)?;
            fixed(o.get("size_mm"), &format!("{at}/size_mm"), 3)?;
            fixed(
                o.get("quaternion_xyzw"),
                &format!("{at}/quaternion_xyzw"),
                4,
            )?;
            mesh(o, &at)?;
            if let Some(m) = present(o, "motion") {
                object(Some(m), &format!("{at}/motion"))?;
                for key in ["to_mm", "axis", "velocity_mm_s"] {
                    fixed(m.get(key), &format!("{at}/motion/{key}"), 3)?;
                }
            }
        }
    }
    if let Some(w) = present(body, "workspace") {
        object(Some(w), "/workspace")?;
        fixed(w.get("min_mm"), "/workspace/min_mm", 3)?;
        fixed(w.get("max_mm"), "/workspace/max_mm", 3)?;
    }
    if let Some(p) = present(body, "params") {
        object(Some(p), "/params")?;
        for table in ["agent", "sds", "dwa", "apf", "rrt"] {
            if let Some(t) = present(p, table) {
                object(Some(t), &format!("/params/{table}"))?;
            }
        }
    }
    Ok(())
}

/// `POST /v1/sessions/{id}/step` and each WebSocket message.
pub fn step_request(body: &Value) -> Result<(), ApiError> {
    object(Some(body), "")?;
    fixed(body.get("goal_mm"), "/goal_mm", 3)?;
    if let Some(Value::Array(obstacles)) = body.get("obstacles") {
        for (i, o) in obstacles.iter().enumerate() {
            let at = format!("/obstacles/{i}");
            object(Some(o), &at)?;
            fixed(o.get("center_mm"), &format!("{at}/center_mm"), 3)?;
            fixed(o.get("velocity_mm_s"), &format!("{at}/velocity_mm_s"), 3)?;
            fixed(o.get("size_mm"), &format!("{at}/size_mm"), 3)?;
            fixed(
                o.get("quaternion_xyzw"),
                &format!("{at}/quaternion_xyzw"),
                4,
            )?;
            mesh(o, &at)?;
        }
    }
    Ok(())
}

/// A mesh obstacle's `vertices_mm` and `triangles`: at most their caps of rows
/// ([`crate::scenario::MAX_MESH_VERTICES`], [`crate::scenario::MAX_MESH_TRIANGLES`]), each of
/// exactly 3 numbers.
fn mesh(o: &Value, at: &str) -> Result<(), ApiError> {
    use crate::scenario::{MAX_MESH_TRIANGLES, MAX_MESH_VERTICES};
    for (key, cap) in [
        ("vertices_mm", MAX_MESH_VERTICES),
        ("triangles", MAX_MESH_TRIANGLES),
    ] {
        if let Some(Value::Array(rows)) = o.get(key) {
            if rows.len() > cap {
                return Err(ApiError::invalid(
                    &format!("{at}/{key}"),
                    format!("has {} rows; a mesh has at most {cap}", rows.len()),
                ));
            }
            for (i, row) in rows.iter().enumerate() {
                fixed(Some(row), &format!("{at}/{key}/{i}"), 3)?;
            }
        }
    }
    Ok(())
}

/// `POST /v1/scenarios/{name}/plan` (an object when given).
pub fn scenario_request(body: &Value) -> Result<(), ApiError> {
    object(Some(body), "")
}

/// `value[key]` unless absent or `null`.
fn present<'a>(value: &'a Value, key: &str) -> Option<&'a Value> {
    value.get(key).filter(|v| !v.is_null())
}

fn object(v: Option<&Value>, pointer: &str) -> Result<(), ApiError> {
    match v {
        Some(Value::Object(_)) | None => Ok(()),
        Some(other) => Err(ApiError::invalid(
            pointer,
            format!("must be an object, got {}", json_kind(other)),
        )),
    }
}

fn fixed(v: Option<&Value>, pointer: &str, n: usize) -> Result<(), ApiError> {
    match v {
        Some(Value::Array(a)) if a.len() != n => Err(ApiError::invalid(
            pointer,
            format!("must have exactly {n} numbers, got {}", a.len()),
        )),
        _ => Ok(()),
    }
}

/// An array of at most `n` numbers (one per joint of the largest robot armplan plans for).
fn at_most(v: Option<&Value>, pointer: &str, n: usize) -> Result<(), ApiError> {
    match v {
        Some(Value::Array(a)) if a.len() > n => Err(ApiError::invalid(
            pointer,
            format!(
                "must have one number per joint (at most {n}), got {}",
                a.len()
            ),
        )),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn pointer_of(body: Value) -> Option<String> {
        plan_request(&body).err().and_then(|e| e.problem.pointer)
    }

    #[test]
    fn wrong_lengths_and_arrays_for_objects_are_named_by_pointer() {
        let ok = json!({"start": {"tcp_mm": [1, 2, 3]}, "goal_mm": [1, 2, 3],
                        "obstacles": [{"center_mm": [0, 0, 0], "radius_mm": 1}]});
        assert!(plan_request(&ok).is_ok());
        assert_eq!(
            pointer_of(json!({"start": {"tcp_mm": [1, 2, 3]}, "goal_mm": [1, 2, 3, 4]})),
            Some("/goal_mm".into())
        );
        assert_eq!(
            pointer_of(json!({"start": {"joints_rad": [0, 0, 0, 0, 0, 0, 0, 0]}})),
            Some("/start/joints_rad".into())
        );
        assert_eq!(
            pointer_of(
                json!({"obstacles": [{"center_mm": [0, 0, 0], "radius_mm": 1}, {"center_mm": [0, 0, 0, 0]}]})
            ),
            Some("/obstacles/1/center_mm".into())
        );
        assert_eq!(
            pointer_of(json!([null, {"tcp_mm": [1, 2, 3]}, [405, 185, 325]])),
            Some("".into())
        );
        assert_eq!(
            pointer_of(json!({"start": [[1, 2, 3], null]})),
            Some("/start".into())
        );
        assert_eq!(
            pointer_of(json!({"obstacles": [[[0, 0, 0], 5]]})),
            Some("/obstacles/0".into())
        );
        assert_eq!(
            pointer_of(json!({"workspace": {"min_mm": [0, 0], "max_mm": [1, 1, 1]}})),
            Some("/workspace/min_mm".into())
        );
        assert_eq!(
            pointer_of(json!({"params": {"dwa": [1, 2]}})),
            Some("/params/dwa".into())
        );
        // null is an absent optional field.
        assert!(plan_request(&json!({"workspace": null, "orientation": null})).is_ok());
        assert!(plan_request(&json!({"orientation": "keep"})).is_ok());
        assert!(scenario_request(&json!(["sds"])).is_err());
    }
}
