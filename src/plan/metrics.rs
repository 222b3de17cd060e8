//! The metrics every planner is judged by (design §6), computed the same way for all of them.
//!
//! - **Path length**: length of the polyline.
//! - **Minimum clearance**: the smallest distance between the agent's surface and any obstacle
//!   surface over the whole path, each obstacle at the time that point is reached. It is exact
//!   rather than sampled: a timed path is checked segment by segment with
//!   [`Scene::swept_clearance`]; a static plan (no times) against the obstacles at t = 0.

use nalgebra::Point3;

use super::{Plan, PlanError, Problem};
use crate::geometry::{Clearance, Scene};

/// Metrics of one path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Metrics {
    pub path_length_m: f64,
    /// Minimum clearance (negative: the path collides) and the obstacle it is to.
    pub min_clearance: Clearance,
    /// Distance from the path's last point to the goal (m; `None` until the runner sets it).
    pub goal_error_m: Option<f64>,
}

/// Length of the polyline.
pub fn path_length(path: &[Point3<f64>]) -> f64 {
    path.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

/// Exact minimum clearance of `path` in `scene` (pass the agent-inflated scene for surface to
/// surface distances). With `times_s`, point `i` is reached at `times_s[i]`; without, every
/// obstacle is taken at t = 0. A single-point path is checked as a point.
pub fn min_clearance(scene: &Scene, path: &[Point3<f64>], times_s: Option<&[f64]>) -> Clearance {
    let mut best = Clearance::NONE;
    let mut keep = |c: Clearance| {
        if c.distance_m < best.distance_m {
            best = c;
        }
    };
    match path {
        [] => {}
        [p] => keep(scene.clearance_at(p, times_s.and_then(|t| t.first().copied()).unwrap_or(0.0))),
        _ => {
            for (i, w) in path.windows(2).enumerate() {
                keep(match times_s {
                    Some(t) => scene.swept_clearance(&w[0], t[i], &w[1], t[i + 1]),
                    None => scene.segment_clearance(&w[0], &w[1], 0.0),
                });
            }
        }
    }
    best
}

/// Both metrics at once.
pub fn evaluate(scene: &Scene, path: &[Point3<f64>], times_s: Option<&[f64]>) -> Metrics {
    Metrics {
        path_length_m: path_length(path),
        min_clearance: min_clearance(scene, path, times_s),
        goal_error_m: None,
    }
}

/// The planner-independent safety gate of a TCP plan for `problem`: its exact minimum
/// clearance (agent-inflated obstacles, each at the time the point is reached) must be
/// positive — else [`PlanError::Unsafe`], never a success — and it must end within the goal
/// tolerance — else [`PlanError::GoalNotReached`]. Returns its metrics.
///
/// # Errors
/// As above.
pub fn gate(problem: &Problem, plan: &Plan) -> Result<Metrics, PlanError> {
    let scene = problem.agent_scene();
    let mut metrics = evaluate(&scene, &plan.path, plan.times_s.as_deref());
    metrics.goal_error_m = plan.path.last().map(|p| (p - problem.goal).norm());
    let c = metrics.min_clearance;
    let ends_at_goal = plan
        .path
        .last()
        .is_some_and(|p| (p - problem.goal).norm() <= problem.agent.goal_tolerance_m);
    if c.distance_m.is_nan() || c.distance_m <= 0.0 {
        return Err(PlanError::Unsafe {
            obstacle: c.obstacle.unwrap_or(0),
            clearance_m: c.distance_m,
        });
    }
    if !ends_at_goal {
        return Err(PlanError::GoalNotReached);
    }
    Ok(metrics)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Motion, Obstacle, Workspace};
    use nalgebra::Vector3;

    #[test]
    fn timed_paths_see_obstacles_where_they_are_when_reached() {
        let scene = Scene {
            workspace: Workspace::new(Point3::origin(), Point3::new(10.0, 10.0, 10.0)),
            obstacles: vec![Obstacle::sphere(
                0.5,
                Motion::ConstantVelocity {
                    start: Point3::new(5.0, 0.0, 5.0),
                    velocity_m_s: Vector3::new(0.0, 1.0, 0.0),
                },
            )]
            .into(),
        };
        let path = [Point3::new(0.0, 5.0, 5.0), Point3::new(10.0, 5.0, 5.0)];
        assert!((path_length(&path) - 10.0).abs() < 1e-12);
        // At t = 0 the obstacle is 5 m away from the line.
        let frozen = min_clearance(&scene, &path, None);
        assert!((frozen.distance_m - 4.5).abs() < 1e-12);
        // Crossing x = 5 at t = 5 s, exactly when the obstacle arrives.
        let timed = min_clearance(&scene, &path, Some(&[0.0, 10.0]));
        assert!((timed.distance_m + 0.5).abs() < 1e-12, "{timed:?}");
    }
}
