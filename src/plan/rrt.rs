//! RRT and RRT*, the sampling baselines `rrt` and `rrt-star` of Table 4 (design §6).
//!
//! Both grow a tree from the start by sampling the workspace uniformly (the goal itself with
//! probability `goal_bias`), steering from the nearest node by at most `step`, and keeping the
//! new edge only if it passes the exact segment–sphere check (agent-inflated obstacles, frozen at
//! t = 0: these are static planners). The goal is attached once a node within `step` of it
//! sees it.
//!
//! - **RRT** stops at the first connection.
//! - **RRT\*** chooses each new node's parent among its neighbours within
//!   `r = min(γ (ln n / n)^(1/3), rewire_max)` for the cheapest path, rewires the neighbours
//!   through it when that is cheaper (propagating the new costs down the tree), and after the
//!   first connection keeps sampling for `refine` times as many samples again, returning the
//!   cheapest goal connection. `γ = 2 (1 + 1/3)^(1/3) (V / (4π/3))^(1/3)` with `V` the workspace
//!   volume (Karaman & Frazzoli's bound for 3D).
//!
//! Iterations are samples. Sampling uses `ChaCha8Rng` seeded from [`PlanContext::seed`]: the
//! same seed gives the same path, byte for byte. Lengths are multiples of the smallest inflated
//! radius `ℓ`, like the other planners. Nearest neighbours are found by a linear scan (the trees
//! here have at most a few thousand nodes).

use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{Plan, PlanContext, PlanError, Planner, Problem};
use crate::geometry::Scene;

pub use super::params::RrtParams;

/// RRT (`rrt`) or RRT* (`rrt-star`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rrt {
    pub star: bool,
}

#[derive(Debug, Clone, Copy)]
struct Node {
    p: Point3<f64>,
    parent: usize,
    cost: f64,
}

/// Samples between two looks at the deadline.
const SAMPLES_PER_CHECK: usize = 16;

impl Planner for Rrt {
    fn name(&self) -> &'static str {
        if self.star { "rrt-star" } else { "rrt" }
    }

    fn plan(&self, problem: &Problem, ctx: &mut PlanContext) -> Result<Plan, PlanError> {
        let params = &problem.params.rrt;
        let scene = problem.agent_scene().frozen_at(0.0);
        super::sds::check_endpoints(problem, &scene, 0.0)?;
        let (start, goal) = (problem.start, problem.goal);
        let ell = scene
            .min_radius_m()
            .unwrap_or((goal - start).norm())
            .max(f64::MIN_POSITIVE);
        let step = params.step * ell;
        let w = &scene.workspace;
        let volume: f64 = (0..3).map(|k| w.max[k] - w.min[k]).product();
        let gamma =
            2.0 * (4.0f64 / 3.0).cbrt() * (volume / (4.0 * std::f64::consts::PI / 3.0)).cbrt();
        let clear =
            |a: &Point3<f64>, b: &Point3<f64>| scene.segment_clearance(a, b, 0.0).distance_m > 0.0;

        if clear(&start, &goal) {
            return Ok(straight(start, goal));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(ctx.seed);
        let mut nodes = vec![Node {
            p: start,
            parent: 0,
            cost: 0.0,
        }];
        let mut children: Vec<Vec<usize>> = vec![Vec::new()];
        let mut near = Vec::new();
        let mut stack = Vec::new();
        // Cheapest connection to the goal: (total cost, node).
        let mut best: Option<(f64, usize)> = None;
        let mut budget = params.max_samples;
        let mut samples = 0;
        while samples < budget {
            // RRT*'s rewiring checks a segment per neighbour against every obstacle: with
            // hundreds of them, 256 samples took milliseconds past a deadline.
            if samples.is_multiple_of(SAMPLES_PER_CHECK) {
                ctx.check()?;
            }
            samples += 1;
            let target = if rng.random::<f64>() < params.goal_bias {
                goal
            } else {
                Point3::new(
                    rng.random_range(w.min.x..=w.max.x),
                    rng.random_range(w.min.y..=w.max.y),
                    rng.random_range(w.min.z..=w.max.z),
                )
            };
            let nearest = nearest(&nodes, &target);
            let from = nodes[nearest].p;
            let d = (target - from).norm();
            if d == 0.0 {
                continue;
            }
            let x = if d <= step {
                target
            } else {
                from + (target - from) * (step / d)
            };
            if !clear(&from, &x) {
                continue;
            }
            let mut parent = nearest;
            let mut cost = nodes[nearest].cost + (x - from).norm();
            if self.star {
                let n = nodes.len() as f64 + 1.0;
                let radius = (gamma * (n.ln() / n).cbrt())
                    .min(params.rewire_max * ell)
                    .max(step);
                near.clear();
                near.extend(
                    nodes
                        .iter()
                        .enumerate()
                        .filter(|(_, node)| (node.p - x).norm() <= radius)
                        .map(|(i, _)| i),
                );
                for &i in &near {
                    let c = nodes[i].cost + (x - nodes[i].p).norm();
                    if c < cost && i != nearest && clear(&nodes[i].p, &x) {
                        parent = i;
                        cost = c;
                    }
                }
            }
            let new = nodes.len();
            nodes.push(Node { p: x, parent, cost });
            children.push(Vec::new());
            children[parent].push(new);
            if self.star {
                for &i in &near {
                    let c = cost + (nodes[i].p - x).norm();
                    if i != parent && c + 1e-12 < nodes[i].cost && clear(&x, &nodes[i].p) {
                        let old = nodes[i].parent;
                        children[old].retain(|&k| k != i);
                        children[new].push(i);
                        nodes[i].parent = new;
                        // Propagate the saving down the subtree.
                        let delta = nodes[i].cost - c;
                        stack.clear();
                        stack.push(i);
                        while let Some(k) = stack.pop() {
                            nodes[k].cost -= delta;
                            stack.extend_from_slice(&children[k]);
                        }
                    }
                }
            }
            if (goal - x).norm() <= step && clear(&x, &goal) {
                let first = best.is_none();
                let total = cost + (goal - x).norm();
                if best.is_none_or(|(b, _)| total < b) {
                    best = Some((total, new));
                }
                if !self.star {
                    break;
                }
                if first {
                    let extra = (samples as f64 * params.refine).ceil() as usize;
                    budget = budget.min(samples.saturating_add(extra));
                }
            }
            if self.star
                && let Some((b, k)) = best
            {
                // Costs of already-connected nodes can only fall: refresh the best.
                let refreshed = nodes[k].cost + (goal - nodes[k].p).norm();
                if refreshed < b {
                    best = Some((refreshed, k));
                }
            }
        }
        let Some((_, last)) = best else {
            return Err(PlanError::SampleCap { samples });
        };
        if self.star {
            // Any node near the goal may have become the cheapest after late rewiring.
            for (i, node) in nodes.iter().enumerate() {
                let total = node.cost + (goal - node.p).norm();
                if (goal - node.p).norm() <= step
                    && best.is_some_and(|(b, _)| total < b)
                    && clear(&node.p, &goal)
                {
                    best = Some((total, i));
                }
            }
        }
        let last = best.map_or(last, |(_, k)| k);
        let mut path = vec![goal];
        let mut k = last;
        loop {
            path.push(nodes[k].p);
            if k == 0 {
                break;
            }
            k = nodes[k].parent;
        }
        path.reverse();
        Ok(Plan {
            path,
            iterations: samples,
            converged: true,
            ..Plan::default()
        })
    }
}

fn straight(start: Point3<f64>, goal: Point3<f64>) -> Plan {
    Plan {
        path: vec![start, goal],
        iterations: 0,
        converged: true,
        ..Plan::default()
    }
}

fn nearest(nodes: &[Node], target: &Point3<f64>) -> usize {
    let mut best = (f64::INFINITY, 0);
    for (i, n) in nodes.iter().enumerate() {
        let d = (n.p - target).norm_squared();
        if d < best.0 {
            best = (d, i);
        }
    }
    best.1
}

/// Used by tests: every edge of `path` passes the exact check.
pub fn path_is_clear(scene: &Scene, path: &[Point3<f64>]) -> bool {
    path.windows(2)
        .all(|w| scene.segment_clearance(&w[0], &w[1], 0.0).distance_m > 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Obstacle;
    use crate::plan::metrics;

    /// A wall of touching spheres across x = 5 with one gap at (5, 7, 5).
    fn wall_with_a_gap() -> Problem {
        let mut obstacles = Vec::new();
        for y in 0..=10 {
            for z in 0..=10 {
                let (y, z) = (y as f64, z as f64);
                if (y - 7.0).abs() < 1.5 && (z - 5.0).abs() < 1.5 {
                    continue;
                }
                obstacles.push(Obstacle::fixed(Point3::new(5.0, y, z), 0.75));
            }
        }
        Problem::in_paper_cube(
            obstacles,
            Point3::new(1.0, 2.0, 5.0),
            Point3::new(9.0, 2.0, 5.0),
        )
        .expect("valid")
    }

    #[test]
    fn rrt_and_rrt_star_find_the_gap_in_a_wall() {
        let p = wall_with_a_gap();
        let scene = p.agent_scene();
        for star in [false, true] {
            let plan = Rrt { star }
                .plan(&p, &mut PlanContext::new(7, None))
                .expect("plans");
            assert!(path_is_clear(&scene, &plan.path), "star = {star}");
            assert_eq!(plan.path.first(), Some(&p.start));
            assert_eq!(plan.path.last(), Some(&p.goal));
            // The only way through is the gap around y = 7, z = 5.
            let crossing = plan
                .path
                .windows(2)
                .find(|w| (w[0].x - 5.0) * (w[1].x - 5.0) <= 0.0)
                .expect("crosses the wall");
            assert!((crossing[0].y + crossing[1].y) / 2.0 > 5.0, "{crossing:?}");
        }
    }

    #[test]
    fn rrt_star_is_shorter_than_rrt_and_seeds_reproduce() {
        let p = wall_with_a_gap();
        let run = |star, seed| {
            Rrt { star }
                .plan(&p, &mut PlanContext::new(seed, None))
                .expect("plans")
        };
        let mut shorter = 0;
        for seed in 0..5 {
            let a = run(false, seed);
            let b = run(true, seed);
            if metrics::path_length(&b.path) < metrics::path_length(&a.path) {
                shorter += 1;
            }
            assert_eq!(a, run(false, seed), "same seed, same path");
        }
        assert!(shorter >= 4, "RRT* shorter in {shorter} of 5");
        assert_ne!(
            run(false, 1).path,
            run(false, 2).path,
            "different seeds differ"
        );
    }

    #[test]
    fn a_sealed_goal_exhausts_the_samples() {
        let mut p = wall_with_a_gap();
        for y in 6..=8 {
            for z in 4..=6 {
                p.scene
                    .obstacles
                    .push(Obstacle::fixed(Point3::new(5.0, y as f64, z as f64), 0.75));
            }
        }
        p.params.rrt.max_samples = 2000;
        let e = Rrt { star: false }.plan(&p, &mut PlanContext::new(0, None));
        assert!(
            matches!(e, Err(PlanError::SampleCap { samples: 2000 })),
            "{e:?}"
        );
    }
}
