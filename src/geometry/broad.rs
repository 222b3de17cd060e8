//! The broad phase: which obstacles a query needs to look at.
//!
//! A whole-arm check asks, link by link, for the nearest obstacle within some reach. Over a
//! list that is one bounding test per obstacle per link — for a cell described by hundreds of
//! boxes (a scanned fixture, a shelf of bins), hundreds of tests per link for the handful of
//! obstacles that matter. [`ObstacleTree`] is a bounding-volume hierarchy of axis-aligned
//! boxes over the **static** obstacles (each box holds the obstacle's bounding sphere); a
//! query descends only into boxes nearer than its reach, nearer child first, and the reach
//! shrinks as nearer obstacles are found. Moving obstacles are few and move: they are listed
//! and visited on every query.
//!
//! [`Obstacles`] is the scene's obstacle list with its tree: built on the first query that
//! can use it (from [`TREE_MIN_OBSTACLES`] obstacles on; below that a list is as fast), kept
//! while the list is only read, and dropped by any mutable access — a stale tree cannot be
//! queried.

use std::ops::{Deref, DerefMut};
use std::sync::{Arc, OnceLock};

use nalgebra::Point3;

use super::Obstacle;

/// From this many obstacles on, queries go through the tree.
pub const TREE_MIN_OBSTACLES: usize = 24;

/// Obstacles per leaf at most.
const LEAF_SIZE: usize = 4;

/// Traversal stack depth. The build splits at the median, so a tree of `n` obstacles is at
/// most `log2(n / LEAF_SIZE) + 2` levels deep (16 for 100,000), and a depth-first traversal
/// holds at most one pending sibling per level.
const STACK: usize = 64;

/// A scene's obstacles and, lazily, their broad phase (module docs). Reads go through
/// `Deref` to the list; any `DerefMut` drops the tree.
#[derive(Default)]
pub struct Obstacles {
    list: Vec<Obstacle>,
    tree: OnceLock<Option<Arc<ObstacleTree>>>,
}

impl Obstacles {
    /// The broad phase over these obstacles, built on first use; `None` below
    /// [`TREE_MIN_OBSTACLES`] (a list is as fast).
    pub fn tree(&self) -> Option<&ObstacleTree> {
        self.tree
            .get_or_init(|| {
                (self.list.len() >= TREE_MIN_OBSTACLES)
                    .then(|| Arc::new(ObstacleTree::new(&self.list)))
            })
            .as_deref()
    }
}

impl Deref for Obstacles {
    type Target = Vec<Obstacle>;
    fn deref(&self) -> &Vec<Obstacle> {
        &self.list
    }
}

impl DerefMut for Obstacles {
    fn deref_mut(&mut self) -> &mut Vec<Obstacle> {
        self.tree = OnceLock::new();
        &mut self.list
    }
}

impl Clone for Obstacles {
    fn clone(&self) -> Self {
        Self {
            list: self.list.clone(),
            tree: self.tree.clone(),
        }
    }
}

impl PartialEq for Obstacles {
    fn eq(&self, other: &Self) -> bool {
        self.list == other.list
    }
}

impl std::fmt::Debug for Obstacles {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.list.fmt(f)
    }
}

impl From<Vec<Obstacle>> for Obstacles {
    fn from(list: Vec<Obstacle>) -> Self {
        Self {
            list,
            tree: OnceLock::new(),
        }
    }
}

impl FromIterator<Obstacle> for Obstacles {
    fn from_iter<I: IntoIterator<Item = Obstacle>>(iter: I) -> Self {
        Vec::from_iter(iter).into()
    }
}

impl IntoIterator for Obstacles {
    type Item = Obstacle;
    type IntoIter = std::vec::IntoIter<Obstacle>;
    fn into_iter(self) -> Self::IntoIter {
        self.list.into_iter()
    }
}

impl<'a> IntoIterator for &'a Obstacles {
    type Item = &'a Obstacle;
    type IntoIter = std::slice::Iter<'a, Obstacle>;
    fn into_iter(self) -> Self::IntoIter {
        self.list.iter()
    }
}

/// An axis-aligned box (m).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Aabb {
    min: [f64; 3],
    max: [f64; 3],
}

impl Aabb {
    const EMPTY: Aabb = Aabb {
        min: [f64::INFINITY; 3],
        max: [f64::NEG_INFINITY; 3],
    };

    fn of_sphere(c: &Point3<f64>, r: f64) -> Aabb {
        Aabb {
            min: [c.x - r, c.y - r, c.z - r],
            max: [c.x + r, c.y + r, c.z + r],
        }
    }

    fn union(&self, o: &Aabb) -> Aabb {
        Aabb {
            min: std::array::from_fn(|k| self.min[k].min(o.min[k])),
            max: std::array::from_fn(|k| self.max[k].max(o.max[k])),
        }
    }

    /// Squared distance from `p` to the box (0 inside).
    fn distance_sq(&self, p: &Point3<f64>) -> f64 {
        (0..3)
            .map(|k| {
                let d = (self.min[k] - p[k]).max(p[k] - self.max[k]).max(0.0);
                d * d
            })
            .sum()
    }
}

/// A node: its box, and either two children or a run of `order`.
#[derive(Debug, Clone)]
struct Node {
    aabb: Aabb,
    /// Inner: the children's node indices; leaf: `(start, end)` into `order`.
    span: (u32, u32),
    leaf: bool,
}

/// A bounding-volume hierarchy over a scene's static obstacles (module docs).
#[derive(Debug, Clone)]
pub struct ObstacleTree {
    nodes: Vec<Node>,
    /// Static obstacles' indices in the scene, leaf by leaf.
    order: Vec<u32>,
    /// Moving obstacles' indices, visited by every query.
    moving: Vec<u32>,
}

impl ObstacleTree {
    /// The tree of `obstacles` (their indices are what queries report). An obstacle whose
    /// bounding sphere is not finite is listed with the moving ones (always visited).
    pub fn new(obstacles: &[Obstacle]) -> Self {
        let mut moving = Vec::new();
        let mut items: Vec<(u32, Aabb, [f64; 3])> = Vec::with_capacity(obstacles.len());
        for (j, o) in obstacles.iter().enumerate() {
            let (c, r) = o.bounding_sphere_at(0.0);
            let finite = c.coords.iter().all(|v| v.is_finite()) && r.is_finite();
            if o.is_static() && finite {
                items.push((j as u32, Aabb::of_sphere(&c, r), [c.x, c.y, c.z]));
            } else {
                moving.push(j as u32);
            }
        }
        let mut tree = ObstacleTree {
            nodes: Vec::with_capacity(2 * items.len() / LEAF_SIZE + 1),
            order: Vec::with_capacity(items.len()),
            moving,
        };
        if !items.is_empty() {
            tree.build(&mut items);
        }
        tree
    }

    /// Appends the subtree of `items`, returning its node index (median split along the
    /// longest side of the centres' box).
    fn build(&mut self, items: &mut [(u32, Aabb, [f64; 3])]) -> u32 {
        let aabb = items.iter().fold(Aabb::EMPTY, |b, (_, a, _)| b.union(a));
        let at = self.nodes.len() as u32;
        if items.len() <= LEAF_SIZE {
            let start = self.order.len() as u32;
            self.order.extend(items.iter().map(|(j, _, _)| *j));
            self.nodes.push(Node {
                aabb,
                span: (start, self.order.len() as u32),
                leaf: true,
            });
            return at;
        }
        let (lo, hi) = items.iter().fold(
            ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]),
            |(lo, hi), (_, _, c)| {
                (
                    std::array::from_fn(|k| lo[k].min(c[k])),
                    std::array::from_fn(|k| hi[k].max(c[k])),
                )
            },
        );
        let axis = (0..3)
            .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])))
            .unwrap_or(0);
        let mid = items.len() / 2;
        // Ties broken by index: the tree is a function of the scene alone.
        items.select_nth_unstable_by(mid, |a, b| {
            a.2[axis].total_cmp(&b.2[axis]).then(a.0.cmp(&b.0))
        });
        self.nodes.push(Node {
            aabb,
            span: (0, 0),
            leaf: false,
        });
        let (left, right) = items.split_at_mut(mid);
        let l = self.build(left);
        let r = self.build(right);
        self.nodes[at as usize].span = (l, r);
        at
    }

    /// Calls `visit(j)` for every obstacle `j` that may lie within `reach_m` of `p`: every
    /// moving one, then the static ones whose boxes are within reach, nearer boxes first.
    /// `visit` returns the reach from then on (a caller that found something nearer narrows
    /// it); obstacles beyond the current reach are not visited. Allocation-free.
    pub fn visit(&self, p: &Point3<f64>, mut reach_m: f64, mut visit: impl FnMut(usize) -> f64) {
        for &j in &self.moving {
            reach_m = visit(j as usize);
        }
        if self.nodes.is_empty() {
            return;
        }
        let within = |n: &Node, reach: f64| {
            let d2 = n.aabb.distance_sq(p);
            (reach > 0.0 && d2 < reach * reach) || d2 == 0.0
        };
        // The root first, tested as every node is when it is taken off the stack.
        let mut stack = [0u32; STACK];
        let mut top = 1;
        while top > 0 {
            top -= 1;
            let node = &self.nodes[stack[top] as usize];
            if !within(node, reach_m) {
                continue;
            }
            if node.leaf {
                for &j in &self.order[node.span.0 as usize..node.span.1 as usize] {
                    reach_m = visit(j as usize);
                }
                continue;
            }
            let (a, b) = (node.span.0 as usize, node.span.1 as usize);
            let (da, db) = (
                self.nodes[a].aabb.distance_sq(p),
                self.nodes[b].aabb.distance_sq(p),
            );
            // The farther child below the nearer on the stack: the nearer is searched first.
            let (near, far) = if da <= db { (a, b) } else { (b, a) };
            for child in [far, near] {
                if top < STACK && within(&self.nodes[child], reach_m) {
                    stack[top] = child as u32;
                    top += 1;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Motion;
    use nalgebra::Vector3;
    use rand::{Rng, SeedableRng};

    fn scattered(n: usize, seed: u64) -> Vec<Obstacle> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|k| {
                let c = Point3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(0.0..1.5),
                );
                let r = rng.random_range(0.005..0.05);
                match k % 7 {
                    // A few moving ones among them.
                    0 => Obstacle::sphere(
                        r,
                        Motion::ConstantVelocity {
                            start: c,
                            velocity_m_s: Vector3::new(0.1, 0.0, 0.0),
                        },
                    ),
                    1 => Obstacle::capsule(
                        r,
                        Vector3::new(0.1, 0.05, 0.0),
                        Motion::Static { center: c },
                    ),
                    _ => Obstacle::fixed(c, r),
                }
            })
            .collect()
    }

    /// The nearest obstacle to `p` by bounding sphere, over the list and over the tree.
    fn nearest(
        obstacles: &[Obstacle],
        tree: Option<&ObstacleTree>,
        p: &Point3<f64>,
    ) -> (f64, usize, usize) {
        let mut best = (f64::INFINITY, usize::MAX);
        let mut visited = 0;
        let consider = |j: usize, best: &mut (f64, usize)| {
            let (c, r) = obstacles[j].bounding_sphere_at(0.0);
            let d = (c - p).norm() - r;
            if d < best.0 || (d == best.0 && j < best.1) {
                *best = (d, j);
            }
        };
        match tree {
            Some(t) => t.visit(p, f64::INFINITY, |j| {
                visited += 1;
                consider(j, &mut best);
                best.0.max(0.0) + 1e-12
            }),
            None => {
                for j in 0..obstacles.len() {
                    visited += 1;
                    consider(j, &mut best);
                }
            }
        }
        (best.0, best.1, visited)
    }

    #[test]
    fn the_tree_finds_what_the_list_finds_visiting_a_few() {
        let obstacles = scattered(2_000, 3);
        let tree = ObstacleTree::new(&obstacles);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut visited_total = 0;
        for _ in 0..200 {
            let p = Point3::new(
                rng.random_range(-1.2..1.2),
                rng.random_range(-1.2..1.2),
                rng.random_range(-0.2..1.7),
            );
            let (d_list, j_list, _) = nearest(&obstacles, None, &p);
            let (d_tree, j_tree, visited) = nearest(&obstacles, Some(&tree), &p);
            assert_eq!((d_list, j_list), (d_tree, j_tree), "at {p:?}");
            visited_total += visited;
        }
        // Every moving obstacle (a seventh) and a few leaves, not the whole list.
        let moving = obstacles.iter().filter(|o| !o.is_static()).count();
        assert!(
            visited_total < 200 * (moving + 200),
            "{} visited per query",
            visited_total / 200
        );
    }

    /// The scene's point, segment and swept clearances (what the tip planners ask) through the
    /// tree are the list's: the same distance and, among equals (a duplicated obstacle), the
    /// same lowest index.
    #[test]
    fn a_scene_answers_points_segments_and_sweeps_through_its_tree_as_its_list_does() {
        use crate::geometry::{Clearance, Scene, Solid, Workspace};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        let mut obstacles = scattered(600, 12);
        for _ in 0..60 {
            let c = Point3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(0.0..1.5),
            );
            let half = Vector3::new(0.03, 0.08, 0.01);
            let turn =
                nalgebra::UnitQuaternion::from_euler_angles(0.3, rng.random_range(0.0..3.0), 0.0);
            obstacles.push(Obstacle::solid(
                Solid::cuboid(half, turn),
                Motion::Static { center: c },
            ));
        }
        let twin = obstacles.len();
        obstacles.push(obstacles[5].clone());
        let scene = Scene {
            workspace: Workspace::new(Point3::new(-2.0, -2.0, -1.0), Point3::new(2.0, 2.0, 3.0)),
            obstacles: obstacles.clone().into(),
        };
        assert!(scene.obstacles.tree().is_some());
        let listed = |d: &dyn Fn(&Obstacle) -> f64| {
            let mut best = Clearance::NONE;
            for (j, o) in obstacles.iter().enumerate() {
                let dj = d(o);
                if dj < best.distance_m {
                    best = Clearance {
                        distance_m: dj,
                        obstacle: Some(j),
                    };
                }
            }
            best
        };
        let point = |rng: &mut rand_chacha::ChaCha8Rng| {
            Point3::new(
                rng.random_range(-1.2..1.2),
                rng.random_range(-1.2..1.2),
                rng.random_range(-0.2..1.7),
            )
        };
        let mut near_twin = 0;
        for k in 0..400 {
            let t = rng.random_range(0.0..2.0);
            let p = if k % 10 == 0 {
                // Next to obstacle 5 and its twin.
                obstacles[5].center_at(t) + Vector3::new(0.0, 0.0, 0.06)
            } else {
                point(&mut rng)
            };
            let got = scene.clearance_at(&p, t);
            assert_eq!(got, listed(&|o| o.clearance_at(&p, t)), "at {p:?}");
            near_twin += usize::from(got.obstacle == Some(5));
            assert_ne!(got.obstacle, Some(twin));
            let q = p + (point(&mut rng) - p) * if k % 2 == 0 { 0.05 } else { 1.0 };
            let got = scene.segment_clearance(&p, &q, t);
            let want = listed(&|o| o.core_distance_to_segment(&p, &q, t) - o.radius_m);
            assert_eq!(got, want, "{p:?} to {q:?}");
            // The same segment run over 0.1 s, the moving obstacles moving meanwhile.
            let got = scene.swept_clearance(&p, t, &q, t + 0.1);
            let velocity = (q - p) / ((t + 0.1) - t);
            let want = listed(&|o| o.swept_clearance((&p, t), (&q, t + 0.1), &velocity));
            assert_eq!(got, want, "{p:?} to {q:?} over 0.1 s");
        }
        assert!(near_twin > 0, "the duplicate's tie was met");
    }

    #[test]
    fn a_mutated_list_drops_its_tree_and_small_lists_have_none() {
        let mut obstacles: Obstacles = scattered(100, 4).into();
        assert!(obstacles.tree().is_some());
        let far = Point3::new(5.0, 5.0, 5.0);
        obstacles.push(Obstacle::fixed(far, 0.1));
        // The new obstacle is found: the tree was rebuilt with it.
        let (_, j, _) = nearest(&obstacles, obstacles.tree(), &Point3::new(5.0, 5.0, 5.2));
        assert_eq!(j, 100);
        obstacles[100] = Obstacle::fixed(Point3::new(-5.0, -5.0, 5.0), 0.1);
        let (_, j, _) = nearest(&obstacles, obstacles.tree(), &Point3::new(-5.0, -5.0, 5.2));
        assert_eq!(j, 100);
        let few: Obstacles = scattered(TREE_MIN_OBSTACLES - 1, 5).into();
        assert!(few.tree().is_none());
    }

    #[test]
    fn a_query_within_no_reach_visits_only_the_moving() {
        let obstacles = scattered(500, 6);
        let tree = ObstacleTree::new(&obstacles);
        let mut seen = Vec::new();
        tree.visit(&Point3::new(20.0, 0.0, 0.0), 0.5, |j| {
            seen.push(j);
            0.5
        });
        assert!(seen.iter().all(|&j| !obstacles[j].is_static()), "{seen:?}");
        assert_eq!(
            seen.len(),
            obstacles.iter().filter(|o| !o.is_static()).count()
        );
    }
}
