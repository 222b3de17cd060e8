//! The random suite nobody tuned for: seeded scenes in a 10 m cube with radius-1 spheres, a
//! configurable number of them moving, start and goal free and reachable.
//!
//! Scene `i` of suite seed `s` is drawn from `ChaCha8Rng` seeded with `s` and `i`, so any scene
//! can be regenerated alone. Obstacles: centres uniform in [1, 9]³; a moving one shuttles ±2 m
//! about its centre along a random axis (x, y or z) at 1 m/s, as the paper's moving spheres.
//! Start and goal: uniform in [0.5, 9.5]³, at least 0.5 m from every obstacle at t = 0, at least
//! 6 m apart, and connected through the free space of the static obstacles (a 6-connected flood
//! fill on a 0.25 m voxel grid). A scene that cannot be given such a pair after 200 tries gets
//! new obstacles.

use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::geometry::{Motion, Obstacle, Scene, Workspace};
use crate::plan::{AgentParams, PlannerKind, PlannerParams, Problem};
use crate::scenario::{Scenario, Units};

/// Options of the random suite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RandomSuite {
    pub count: usize,
    pub seed: u64,
    /// Obstacles per scene. Default 12.
    pub obstacles: usize,
    /// Fraction of them that move. Default 0.25.
    pub moving_share: f64,
}

impl Default for RandomSuite {
    fn default() -> Self {
        Self {
            count: 20,
            seed: 1,
            obstacles: 12,
            moving_share: 0.25,
        }
    }
}

const SIDE_M: f64 = 10.0;
const RADIUS_M: f64 = 1.0;
const VOXEL_M: f64 = 0.25;

/// The scenes of the suite, in order.
pub fn generate(suite: &RandomSuite) -> Vec<Scenario> {
    (0..suite.count).map(|i| scene(suite, i)).collect()
}

/// Scene `i` of the suite.
pub fn scene(suite: &RandomSuite, i: usize) -> Scenario {
    let mut rng =
        ChaCha8Rng::seed_from_u64(suite.seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let workspace = Workspace::new(Point3::origin(), Point3::new(SIDE_M, SIDE_M, SIDE_M));
    loop {
        let moving = (suite.obstacles as f64 * suite.moving_share).round() as usize;
        let obstacles: Vec<Obstacle> = (0..suite.obstacles)
            .map(|j| {
                let center = Point3::new(
                    rng.random_range(1.0..9.0),
                    rng.random_range(1.0..9.0),
                    rng.random_range(1.0..9.0),
                );
                let motion = if j < moving {
                    let mut axis = Vector3::zeros();
                    axis[rng.random_range(0..3)] = 1.0;
                    Motion::shuttle_about(center, axis, 2.0, 1.0)
                } else {
                    Motion::Static { center }
                };
                Obstacle::sphere(RADIUS_M, motion)
            })
            .collect();
        let scene = Scene {
            workspace,
            obstacles: obstacles.into(),
        };
        let statics = scene.static_only();
        let free = |p: &Point3<f64>| scene.clearance_at(p, 0.0).distance_m >= 0.5;
        for _ in 0..200 {
            let mut pick = || {
                Point3::new(
                    rng.random_range(0.5..9.5),
                    rng.random_range(0.5..9.5),
                    rng.random_range(0.5..9.5),
                )
            };
            let (start, goal) = (pick(), pick());
            if !free(&start) || !free(&goal) || (goal - start).norm() < 6.0 {
                continue;
            }
            if !connected(&statics, &start, &goal) {
                continue;
            }
            let problem = match Problem::new(
                scene.clone(),
                start,
                goal,
                AgentParams::default(),
                PlannerParams::default(),
            ) {
                Ok(p) => p,
                Err(_) => continue,
            };
            return Scenario {
                name: format!("random-{}-{i}", suite.seed),
                description: format!(
                    "random suite seed {}, scene {i}: {} spheres, {moving} moving",
                    suite.seed, suite.obstacles
                ),
                expectations: Vec::new(),
                source: format!("random:{}:{i}", suite.seed),
                request: crate::scenario::Request {
                    units: Units::Metres,
                    problem,
                    planner: PlannerKind::DEFAULT,
                    robot: None,
                    arm: Default::default(),
                    hidden: Vec::new(),
                },
            };
        }
    }
}

/// Whether `a` and `b` are joined through voxels whose centres are outside every sphere.
fn connected(scene: &Scene, a: &Point3<f64>, b: &Point3<f64>) -> bool {
    let n = (SIDE_M / VOXEL_M).round() as usize;
    let cell = |p: &Point3<f64>| {
        let k = |x: f64| ((x / VOXEL_M).floor().max(0.0) as usize).min(n - 1);
        (k(p.x), k(p.y), k(p.z))
    };
    let index = |(x, y, z): (usize, usize, usize)| (x * n + y) * n + z;
    let centre = |(x, y, z): (usize, usize, usize)| {
        Point3::new(
            (x as f64 + 0.5) * VOXEL_M,
            (y as f64 + 0.5) * VOXEL_M,
            (z as f64 + 0.5) * VOXEL_M,
        )
    };
    let open = |c: (usize, usize, usize)| scene.clearance_at(&centre(c), 0.0).distance_m > 0.0;
    let (from, to) = (cell(a), cell(b));
    let mut seen = vec![false; n * n * n];
    let mut queue = std::collections::VecDeque::from([from]);
    seen[index(from)] = true;
    while let Some(c) = queue.pop_front() {
        if c == to {
            return true;
        }
        let (x, y, z) = c;
        let steps = [
            (x.wrapping_sub(1), y, z),
            (x + 1, y, z),
            (x, y.wrapping_sub(1), z),
            (x, y + 1, z),
            (x, y, z.wrapping_sub(1)),
            (x, y, z + 1),
        ];
        for next in steps {
            if next.0 >= n || next.1 >= n || next.2 >= n || seen[index(next)] {
                continue;
            }
            seen[index(next)] = true;
            if open(next) {
                queue.push_back(next);
            }
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scenes_are_seeded_free_and_far_apart() {
        let suite = RandomSuite {
            count: 5,
            ..RandomSuite::default()
        };
        let a = generate(&suite);
        assert_eq!(a, generate(&suite), "same seed, same scenes");
        assert_ne!(
            a[0].request.problem,
            scene(&RandomSuite { seed: 2, ..suite }, 0).request.problem
        );
        for s in &a {
            let p = &s.request.problem;
            assert!((p.goal - p.start).norm() >= 6.0);
            assert!(p.scene.clearance_at(&p.start, 0.0).distance_m >= 0.5);
            assert!(p.scene.clearance_at(&p.goal, 0.0).distance_m >= 0.5);
            assert_eq!(
                p.scene.obstacles.iter().filter(|o| !o.is_static()).count(),
                3
            );
        }
    }

    #[test]
    fn a_walled_off_goal_is_not_connected() {
        let mut obstacles = Vec::new();
        for y in 0..=10 {
            for z in 0..=10 {
                obstacles.push(Obstacle::fixed(Point3::new(5.0, y as f64, z as f64), 0.8));
            }
        }
        let scene = Scene {
            workspace: Workspace::new(Point3::origin(), Point3::new(10.0, 10.0, 10.0)),
            obstacles: obstacles.into(),
        };
        assert!(!connected(
            &scene,
            &Point3::new(1.0, 5.0, 5.0),
            &Point3::new(9.0, 5.0, 5.0)
        ));
        assert!(connected(
            &scene,
            &Point3::new(1.0, 5.0, 5.0),
            &Point3::new(1.0, 9.0, 2.0)
        ));
    }
}
