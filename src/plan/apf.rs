//! Artificial potential field (Khatib), the baseline `apf` of Table 4 (design §6).
//!
//! The agent descends `U = U_att + U_rep` in fixed steps along `−∇U`:
//!
//! - attractive, conic (its gradient has unit length, so it does not vanish near the goal nor
//!   explode far from it): `U_att = k_att |p − G|`;
//! - repulsive, per obstacle within the influence distance `ρ0` of its (agent-inflated)
//!   surface: `U_rep = ½ k_rep (1/ρ − 1/ρ0)²`, `ρ` the clearance.
//!
//! Lengths are measured in the smallest inflated radius `ℓ` (as SDS), so the defaults work in
//! metres and millimetres. A step never exceeds half the current clearance (a fixed step would
//! otherwise jump into a sphere it is about to feel), and every step is checked exactly.
//! **Local minima** are failures: when the distance to the goal has not improved by a step's
//! length within `stall_window` steps, the run stops with [`PlanError::LocalMinimum`].
//! Iterations are steps. APF is a static planner: obstacles are frozen at t = 0.

use super::{Plan, PlanContext, PlanError, Planner, Problem};

pub use super::params::ApfParams;

/// The APF planner (`apf`).
#[derive(Debug, Clone, Copy, Default)]
pub struct Apf;

impl Planner for Apf {
    fn name(&self) -> &'static str {
        "apf"
    }

    fn plan(&self, problem: &Problem, ctx: &mut PlanContext) -> Result<Plan, PlanError> {
        let params = &problem.params.apf;
        let scene = problem.agent_scene().frozen_at(0.0);
        super::sds::check_endpoints(problem, &scene, 0.0)?;
        let ell = scene
            .min_radius_m()
            .unwrap_or((problem.goal - problem.start).norm())
            .max(f64::MIN_POSITIVE);
        let step = params.step * ell;
        let rho0 = params.influence * ell;
        let goal = problem.goal;
        let tolerance = problem.agent.goal_tolerance_m;

        let mut p = problem.start;
        let mut path = vec![p];
        let mut best = (p - goal).norm();
        let mut since_progress = 0;
        for k in 0..params.max_steps {
            if (p - goal).norm() <= tolerance {
                if p != goal && scene.segment_clearance(&p, &goal, 0.0).distance_m > 0.0 {
                    path.push(goal);
                }
                return Ok(Plan {
                    path,
                    iterations: k,
                    converged: true,
                    ..Plan::default()
                });
            }
            if k % 64 == 0 {
                ctx.check()?;
            }
            // −∇U: unit pull to the goal plus the repulsion of every sphere within ρ0.
            let to_goal = goal - p;
            let mut force = to_goal / to_goal.norm() * params.k_att;
            let mut clearance = f64::INFINITY;
            for o in &scene.obstacles {
                let away = p - o.core_point_nearest(&p, 0.0);
                let dist = away.norm();
                let rho = dist - o.radius_m;
                clearance = clearance.min(rho);
                if rho < rho0 && rho > 0.0 && dist > 0.0 {
                    // Measured in ℓ so the gains are scale-free.
                    let (r, r0) = (rho / ell, rho0 / ell);
                    let magnitude = params.k_rep * (1.0 / r - 1.0 / r0) / (r * r);
                    force += away / dist * magnitude;
                }
            }
            let norm = force.norm();
            if norm.is_nan() || norm <= 1e-12 {
                return Err(PlanError::local_minimum(&p, k));
            }
            let length = step.min(0.5 * clearance).min(to_goal.norm());
            let next = p + force * (length / norm);
            let c = scene.segment_clearance(&p, &next, 0.0);
            if c.distance_m <= 0.0 || !scene.workspace.contains(&next) {
                return Err(PlanError::local_minimum(&p, k));
            }
            p = next;
            path.push(p);
            let d = (p - goal).norm();
            if d < best - step {
                best = d;
                since_progress = 0;
            } else {
                since_progress += 1;
                if since_progress >= params.stall_window {
                    return Err(PlanError::local_minimum(&p, k + 1));
                }
            }
        }
        Err(PlanError::StepCap {
            steps: params.max_steps,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Obstacle;
    use crate::plan::metrics;
    use nalgebra::Point3;

    fn problem(obstacles: Vec<Obstacle>, start: [f64; 3], goal: [f64; 3]) -> Problem {
        Problem::in_paper_cube(obstacles, Point3::from(start), Point3::from(goal)).expect("valid")
    }

    #[test]
    fn free_space_is_a_straight_descent() {
        let p = problem(vec![], [1.0, 1.0, 1.0], [7.0, 1.0, 1.0]);
        let plan = Apf.plan(&p, &mut PlanContext::default()).expect("plans");
        assert!((metrics::path_length(&plan.path) - 6.0).abs() < 1e-9);
        assert_eq!(plan.path.last(), Some(&p.goal));
    }

    #[test]
    fn an_offset_sphere_is_skirted() {
        let p = problem(
            vec![Obstacle::fixed(Point3::new(5.0, 5.3, 5.0), 1.0)],
            [1.0, 5.0, 5.0],
            [9.0, 5.0, 5.0],
        );
        let plan = Apf.plan(&p, &mut PlanContext::default()).expect("plans");
        let c = metrics::min_clearance(&p.scene, &plan.path, None);
        assert!(c.distance_m > 0.0, "{c:?}");
        assert!(metrics::path_length(&plan.path) > 8.0);
    }

    #[test]
    fn a_sphere_dead_ahead_is_a_local_minimum() {
        // Attraction and repulsion are collinear: the classic APF trap.
        let p = problem(
            vec![Obstacle::fixed(Point3::new(5.0, 5.0, 5.0), 1.0)],
            [1.0, 5.0, 5.0],
            [9.0, 5.0, 5.0],
        );
        let e = Apf.plan(&p, &mut PlanContext::default());
        assert!(matches!(e, Err(PlanError::LocalMinimum { .. })), "{e:?}");
    }
}
