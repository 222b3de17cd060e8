//! The scene model: a workspace box and obstacles (spheres, capsules, boxes, cylinders), static
//! or moving, with exact
//! clearance queries used by every planner and every metric.
//!
//! Everything here is in SI units (metres, seconds). A moving obstacle's centre is a pure
//! function of time ([`Motion::center_at`]), so "the obstacle at the time the point is reached"
//! is a query, not a simulation.
//!
//! Clearance is the signed distance between a point (or the surface of an agent of some radius,
//! see [`Scene::inflated`]) and the nearest obstacle surface: positive outside, negative inside.

pub mod broad;
mod motion;
pub mod solid;

pub use broad::{ObstacleTree, Obstacles};
pub use motion::Motion;
pub use solid::{Solid, SolidKind};

use std::sync::Arc;

use nalgebra::{Point3, Vector3};

/// Axis-aligned workspace box, in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Workspace {
    pub min: Point3<f64>,
    pub max: Point3<f64>,
    /// A ball the agent must also stay in (an arm's TCP: the arm's reach with the kept tool
    /// orientation, which the arm-motion pipeline sets on the problem it plans).
    pub ball: Option<Ball>,
}

/// A ball the agent must stay in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ball {
    pub center: Point3<f64>,
    pub radius_m: f64,
}

impl Workspace {
    /// A box without a ball.
    pub fn new(min: Point3<f64>, max: Point3<f64>) -> Workspace {
        Workspace {
            min,
            max,
            ball: None,
        }
    }

    /// True when `p` is inside the box (or on its boundary) and inside the ball.
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        (0..3).all(|k| p[k] >= self.min[k] && p[k] <= self.max[k])
            && self
                .ball
                .is_none_or(|r| (p - r.center).norm_squared() <= r.radius_m * r.radius_m)
    }

    /// Length of the box's diagonal.
    pub fn diagonal_m(&self) -> f64 {
        (self.max - self.min).norm()
    }
}

/// What an obstacle is grown from: a point (a sphere), a segment from the centre to centre +
/// the axis (a capsule: what a sphere becomes for the TCP of an arm whose tool hangs below its
/// wrist, [`crate::robot::distal`], or a capsule a cell describes), or a convex [`Solid`] about
/// the centre (a box, a cylinder). The core moves with the centre; its orientation stays.
#[derive(Debug, Clone, PartialEq)]
pub enum Core {
    Point,
    Segment(Vector3<f64>),
    Solid(Arc<Solid>),
}

impl Core {
    /// What one query against this core costs, in units of a sphere's, box's or cylinder's:
    /// a mesh's pieces by their vertices (a box piece's 8 are one unit), at least 1 each.
    pub fn query_cost(&self) -> usize {
        match self {
            Core::Solid(s) => match &s.kind {
                SolidKind::Hulls(h) => h.pieces.iter().map(|p| p.points.len().div_ceil(8)).sum(),
                _ => 1,
            },
            _ => 1,
        }
    }
}

/// An obstacle: its [`Core`] about a moving centre, grown by `radius_m` (a sphere's or a
/// capsule's radius; 0 for a box or a cylinder until it is inflated, [`Scene::inflated`]).
/// Distances are exact for every core: closed form for points, segments and unswept solids at
/// a point, GJK otherwise ([`solid`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Obstacle {
    pub radius_m: f64,
    pub motion: Motion,
    pub core: Core,
}

impl Obstacle {
    /// A sphere that never moves.
    pub fn fixed(center: Point3<f64>, radius_m: f64) -> Self {
        Self::sphere(radius_m, Motion::Static { center })
    }

    /// A sphere moving as `motion` says.
    pub fn sphere(radius_m: f64, motion: Motion) -> Self {
        Self {
            radius_m,
            motion,
            core: Core::Point,
        }
    }

    /// A capsule: the segment from the centre to centre + `axis_m`, grown by `radius_m`.
    pub fn capsule(radius_m: f64, axis_m: Vector3<f64>, motion: Motion) -> Self {
        Self {
            radius_m,
            motion,
            core: if axis_m == Vector3::zeros() {
                Core::Point
            } else {
                Core::Segment(axis_m)
            },
        }
    }

    /// A convex solid about the moving centre (not grown).
    pub fn solid(solid: Solid, motion: Motion) -> Self {
        Self {
            radius_m: 0.0,
            motion,
            core: Core::Solid(Arc::new(solid)),
        }
    }

    /// The capsule axis (zero for any other core).
    pub fn axis_m(&self) -> Vector3<f64> {
        match &self.core {
            Core::Segment(axis) => *axis,
            _ => Vector3::zeros(),
        }
    }

    /// The solid, if the core is one.
    pub fn as_solid(&self) -> Option<&Solid> {
        match &self.core {
            Core::Solid(s) => Some(s),
            _ => None,
        }
    }

    /// A sphere that holds the core: its centre's offset from the obstacle's centre and its
    /// radius (the obstacle's own radius not included).
    pub fn core_bound(&self) -> (Vector3<f64>, f64) {
        match &self.core {
            Core::Point => (Vector3::zeros(), 0.0),
            Core::Segment(axis) => (axis / 2.0, axis.norm() / 2.0),
            Core::Solid(s) => s.bounding_sphere(),
        }
    }

    /// A sphere that holds the whole obstacle at time `t_s`: centre and radius.
    pub fn bounding_sphere_at(&self, t_s: f64) -> (Point3<f64>, f64) {
        let (offset, r) = self.core_bound();
        (self.center_at(t_s) + offset, r + self.radius_m)
    }

    /// The radius of the largest ball inside the obstacle (its radius for spheres and
    /// capsules; a solid's inscribed radius plus its growth).
    pub fn inscribed_radius_m(&self) -> f64 {
        match &self.core {
            Core::Solid(s) => s.inscribed_m() + self.radius_m,
            _ => self.radius_m,
        }
    }

    /// Centre at time `t_s` (for a capsule, the end the axis starts from).
    pub fn center_at(&self, t_s: f64) -> Point3<f64> {
        self.motion.center_at(t_s)
    }

    pub fn is_static(&self) -> bool {
        matches!(self.motion, Motion::Static { .. })
    }

    /// The point of the obstacle's core nearest to `p` at time `t_s` (`p` itself inside a
    /// solid).
    pub fn core_point_nearest(&self, p: &Point3<f64>, t_s: f64) -> Point3<f64> {
        let c = self.center_at(t_s);
        match &self.core {
            Core::Point => c,
            Core::Segment(axis) => {
                let s = ((p - c).dot(axis) / axis.norm_squared()).clamp(0.0, 1.0);
                c + axis * s
            }
            Core::Solid(solid) => solid.nearest_point(&c, p),
        }
    }

    /// Signed distance from `p` to the core at time `t_s` (negative inside a solid).
    pub fn core_distance_to_point(&self, p: &Point3<f64>, t_s: f64) -> f64 {
        let c = self.center_at(t_s);
        match &self.core {
            Core::Point => (p - c).norm(),
            Core::Segment(axis) => point_segment_distance(p, &c, &(c + axis)),
            Core::Solid(solid) => solid.distance_to_point(&c, p),
        }
    }

    /// Signed distance from `p` to this obstacle's surface at time `t_s`.
    pub fn clearance_at(&self, p: &Point3<f64>, t_s: f64) -> f64 {
        self.core_distance_to_point(p, t_s) - self.radius_m
    }

    /// Distance from the segment `a`–`b` to the obstacle's core at time `t_s` (signed for a
    /// solid).
    pub fn core_distance_to_segment(&self, a: &Point3<f64>, b: &Point3<f64>, t_s: f64) -> f64 {
        let c = self.center_at(t_s);
        match &self.core {
            Core::Point => point_segment_distance(&c, a, b),
            Core::Segment(axis) => segment_segment_distance(a, b, &c, &(c + axis)),
            Core::Solid(solid) => solid.distance_to_segment(&c, a, b),
        }
    }
}

/// How much farther (m) than the nearest surface found a broad-phase query still looks: an
/// obstacle exactly as near (a duplicate, or a box face at the same distance) is visited, so
/// that the lowest index among equals is reported, as a list reports it.
const TIE_M: f64 = 1e-9;

/// The nearest obstacle surface: signed distance and which obstacle (index into
/// [`Scene::obstacles`]); `obstacle` is `None` (and `distance_m` infinite) in an empty scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clearance {
    pub distance_m: f64,
    pub obstacle: Option<usize>,
}

impl Clearance {
    pub const NONE: Clearance = Clearance {
        distance_m: f64::INFINITY,
        obstacle: None,
    };

    fn keep_min(&mut self, distance_m: f64, obstacle: usize) {
        if distance_m < self.distance_m {
            self.distance_m = distance_m;
            self.obstacle = Some(obstacle);
        }
    }

    /// [`Clearance::keep_min`] for obstacles visited in any order: of equal distances, the
    /// lowest index is kept, as a visit in list order keeps it.
    fn keep_min_any_order(&mut self, distance_m: f64, obstacle: usize) {
        let tie_first =
            distance_m == self.distance_m && self.obstacle.is_some_and(|j| obstacle < j);
        if distance_m < self.distance_m || tie_first {
            self.distance_m = distance_m;
            self.obstacle = Some(obstacle);
        }
    }
}

/// A workspace and its obstacles.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub workspace: Workspace,
    /// The obstacles, with their broad phase ([`Obstacles`]: read like a `Vec`).
    pub obstacles: Obstacles,
}

impl Scene {
    /// A static scene that contains every place the obstacles occupy during `[t_a_s, t_b_s]`:
    /// a static obstacle as it is; a moving sphere as the capsules its centre sweeps between
    /// consecutive turning points ([`Motion::breakpoints`]: between them it moves on a line,
    /// so the capsules are exact); a moving capsule as the sweep of its bounding sphere
    /// (conservative). At most `max_pieces` capsules per obstacle: a shuttle that turns more
    /// often is covered by its whole track.
    pub fn swept(&self, t_a_s: f64, t_b_s: f64, max_pieces: usize) -> Scene {
        let mut out = Scene {
            workspace: self.workspace,
            obstacles: Vec::with_capacity(self.obstacles.len()).into(),
        };
        self.swept_into(t_a_s, t_b_s, max_pieces, &mut out);
        out
    }

    /// [`Scene::swept`] into `out`, reusing its obstacles' buffer (a session's step makes
    /// one each period: allocation-free once the buffer has grown).
    pub fn swept_into(&self, t_a_s: f64, t_b_s: f64, max_pieces: usize, out: &mut Scene) {
        out.workspace = self.workspace;
        let obstacles = &mut out.obstacles;
        obstacles.clear();
        for o in &self.obstacles {
            if o.is_static() || t_b_s <= t_a_s {
                obstacles.push(Obstacle {
                    radius_m: o.radius_m,
                    motion: Motion::Static {
                        center: o.center_at(t_a_s),
                    },
                    core: o.core.clone(),
                });
                continue;
            }
            // A moving sphere sweeps exact capsules. Any other core: a solid sweeps its own
            // hull along each straight piece (exact: the Minkowski sum with the piece); a
            // capsule sweeps its bounding sphere's (conservative).
            let (offset, radius) = o.core_bound();
            let piece = |a: Point3<f64>, b: Point3<f64>| match &o.core {
                Core::Solid(solid) => Obstacle {
                    radius_m: o.radius_m,
                    motion: Motion::Static { center: a },
                    core: Core::Solid(Arc::new(solid.swept_by(b - a))),
                },
                _ => Obstacle::capsule(
                    o.radius_m + radius,
                    b - a,
                    Motion::Static { center: a + offset },
                ),
            };
            let turns = o.motion.breakpoints(t_a_s, t_b_s);
            if turns.count_remaining() + 1.0 > max_pieces.max(1) as f64
                && let Motion::Shuttle { from, to, .. } = &o.motion
            {
                obstacles.push(piece(*from, *to));
                continue;
            }
            let mut last = o.center_at(t_a_s);
            for t in turns.chain(std::iter::once(t_b_s)) {
                let next = o.center_at(t);
                obstacles.push(piece(last, next));
                last = next;
            }
        }
    }

    /// The same scene with every obstacle radius grown by `extra_m` (the agent's radius plus any
    /// safety margin, design §1): clearance to the inflated scene is the clearance of the agent's
    /// surface.
    pub fn inflated(&self, extra_m: f64) -> Scene {
        Scene {
            workspace: self.workspace,
            obstacles: self
                .obstacles
                .iter()
                .map(|o| Obstacle {
                    radius_m: o.radius_m + extra_m,
                    ..o.clone()
                })
                .collect(),
        }
    }

    /// Whether some obstacle moves.
    pub fn has_moving(&self) -> bool {
        self.obstacles.iter().any(|o| !o.is_static())
    }

    /// The same workspace with the moving obstacles only.
    pub fn moving_only(&self) -> Scene {
        Scene {
            workspace: self.workspace,
            obstacles: self
                .obstacles
                .iter()
                .filter(|o| !o.is_static())
                .cloned()
                .collect(),
        }
    }

    /// The same workspace with the static obstacles only.
    pub fn static_only(&self) -> Scene {
        Scene {
            workspace: self.workspace,
            obstacles: self
                .obstacles
                .iter()
                .filter(|o| o.is_static())
                .cloned()
                .collect(),
        }
    }

    /// The scene frozen at time `t_s`: every obstacle static at its centre at that time.
    pub fn frozen_at(&self, t_s: f64) -> Scene {
        Scene {
            workspace: self.workspace,
            obstacles: self
                .obstacles
                .iter()
                .map(|o| Obstacle {
                    motion: Motion::Static {
                        center: o.center_at(t_s),
                    },
                    ..o.clone()
                })
                .collect(),
        }
    }

    /// Smallest obstacle radius, if there is an obstacle.
    /// The fastest obstacle's largest speed (m/s; 0 without moving ones).
    pub fn max_speed_m_s(&self) -> f64 {
        self.obstacles
            .iter()
            .map(|o| o.motion.max_speed_m_s())
            .fold(0.0, f64::max)
    }

    /// (Inscribed radius for a solid, [`Obstacle::inscribed_radius_m`].)
    pub fn min_radius_m(&self) -> Option<f64> {
        self.obstacles
            .iter()
            .map(Obstacle::inscribed_radius_m)
            .reduce(f64::min)
    }

    /// Nearest obstacle surface to the point `p` at time `t_s` (exact).
    ///
    /// Through the broad phase where the scene has one ([`Obstacles::tree`]: it visits every
    /// obstacle whose box is nearer than the nearest surface found so far); the same answer.
    pub fn clearance_at(&self, p: &Point3<f64>, t_s: f64) -> Clearance {
        let mut best = Clearance::NONE;
        match self.obstacles.tree() {
            Some(tree) => tree.visit(p, f64::INFINITY, |j| {
                best.keep_min_any_order(self.obstacles[j].clearance_at(p, t_s), j);
                best.distance_m + TIE_M
            }),
            None => {
                for (j, o) in self.obstacles.iter().enumerate() {
                    best.keep_min(o.clearance_at(p, t_s), j);
                }
            }
        }
        best
    }

    /// Nearest obstacle surface to the straight segment `a`–`b`, every obstacle frozen at time
    /// `t_s` (exact: point–segment distance to each centre, minus the radius). Through the
    /// broad phase where the scene has one, from the segment's midpoint with half its length
    /// added to the reach; the same answer.
    pub fn segment_clearance(&self, a: &Point3<f64>, b: &Point3<f64>, t_s: f64) -> Clearance {
        self.nearest_to_segment(a, b, |o| o.core_distance_to_segment(a, b, t_s) - o.radius_m)
    }

    /// The obstacle of least `distance` (each obstacle's from the segment `a`–`b`, or from a
    /// motion along it) and that distance: through the broad phase where the scene has one,
    /// from the segment's midpoint with half its length added to the reach (a static
    /// obstacle's distance from anything on the segment is at least its box's from the
    /// midpoint less that), else over the list; the same answer.
    fn nearest_to_segment(
        &self,
        a: &Point3<f64>,
        b: &Point3<f64>,
        distance: impl Fn(&Obstacle) -> f64,
    ) -> Clearance {
        let mut best = Clearance::NONE;
        match self.obstacles.tree() {
            Some(tree) => {
                let middle = nalgebra::center(a, b);
                let half_m = 0.5 * (b - a).norm();
                tree.visit(&middle, f64::INFINITY, |j| {
                    best.keep_min_any_order(distance(&self.obstacles[j]), j);
                    best.distance_m + half_m + TIE_M
                });
            }
            None => {
                for (j, o) in self.obstacles.iter().enumerate() {
                    best.keep_min(distance(o), j);
                }
            }
        }
        best
    }

    /// Nearest approach between a point moving at constant velocity from `a` (at `t_a_s`) to `b`
    /// (at `t_b_s`) and every obstacle moving along its own motion over the same interval.
    ///
    /// Exact: each motion is piecewise linear in time ([`Motion::breakpoints`]), so the relative
    /// motion on each piece is linear and its closest approach is a clamped quadratic minimum.
    /// With `t_a_s == t_b_s` this is [`Scene::segment_clearance`] at that time.
    pub fn swept_clearance(
        &self,
        a: &Point3<f64>,
        t_a_s: f64,
        b: &Point3<f64>,
        t_b_s: f64,
    ) -> Clearance {
        let duration = t_b_s - t_a_s;
        if duration.abs() <= f64::EPSILON * t_a_s.abs().max(1.0) {
            return self.segment_clearance(a, b, t_a_s);
        }
        let velocity = (b - a) / duration;
        // A static obstacle's swept distance is the segment's, pruned by the broad phase as
        // [`Scene::segment_clearance`]'s is; the moving ones are visited every time.
        self.nearest_to_segment(a, b, |o| {
            o.swept_clearance((a, t_a_s), (b, t_b_s), &velocity)
        })
    }
}

impl Obstacle {
    /// The nearest approach (m, to the surface) of a point moving at `velocity` from `a` at
    /// `t_a_s` to `b` at `t_b_s` ([`Scene::swept_clearance`] for this obstacle alone).
    fn swept_clearance(
        &self,
        (a, t_a_s): (&Point3<f64>, f64),
        (b, t_b_s): (&Point3<f64>, f64),
        velocity: &Vector3<f64>,
    ) -> f64 {
        let o = self;
        let breakpoints = o.motion.breakpoints(t_a_s, t_b_s);
        if breakpoints.count_remaining() > MAX_SWEPT_PIECES {
            // The obstacle runs its whole track many times within the interval: the
            // distance between the agent's segment and the track is a lower bound of the
            // true closest approach (conservative, never optimistic).
            if let Motion::Shuttle { from, to, .. } = &o.motion {
                // The core sweeps its track: its distance is bounded below by the
                // track's less the core's bounding radius about its offset centre.
                let (offset, bound) = o.core_bound();
                let d = segment_segment_distance(a, b, &(from + offset), &(to + offset)) - bound;
                return d - o.radius_m;
            }
        }
        let mut t0 = t_a_s;
        let mut d = f64::INFINITY;
        // Pieces between consecutive breakpoints; the last piece ends at t_b_s.
        for t1 in breakpoints.chain(std::iter::once(t_b_s)) {
            if t1 <= t0 {
                continue;
            }
            let p0 = a + velocity * (t0 - t_a_s);
            let p1 = a + velocity * (t1 - t_a_s);
            let rel0 = p0 - o.center_at(t0);
            let rel1 = p1 - o.center_at(t1);
            // In the obstacle's frame the point moves linearly from rel0 to rel1: its
            // closest approach to the core (the centre, the axis segment or the solid,
            // which translates without turning) is exact.
            let (r0, r1) = (Point3::from(rel0), Point3::from(rel1));
            d = d.min(match &o.core {
                Core::Point => closest_approach(&rel0, &rel1),
                Core::Segment(axis) => {
                    segment_segment_distance(&r0, &r1, &Point3::origin(), &Point3::from(*axis))
                }
                Core::Solid(solid) => solid.distance_to_segment(&Point3::origin(), &r0, &r1),
            });
            t0 = t1;
        }
        d - o.radius_m
    }
}

/// Above this many direction changes of one obstacle within one swept interval,
/// [`Scene::swept_clearance`] switches to its conservative bound (keeps a query's cost bounded
/// for absurd speeds).
const MAX_SWEPT_PIECES: f64 = 64.0;

/// Distance between the segments `p0`–`p1` and `q0`–`q1` (closest points clamped to both).
pub fn segment_segment_distance(
    p0: &Point3<f64>,
    p1: &Point3<f64>,
    q0: &Point3<f64>,
    q1: &Point3<f64>,
) -> f64 {
    segment_segment_closest(p0, p1, q0, q1).2
}

/// The closest points of the segments `p0`–`p1` and `q0`–`q1` as parameters `(s, t)` along
/// each (0 … 1), and their distance. Both strictly between 0 and 1 only at the stationary
/// point of the squared distance: the separation is then perpendicular to both segments (a
/// degenerate or parallel pair reports an end).
pub fn segment_segment_closest(
    p0: &Point3<f64>,
    p1: &Point3<f64>,
    q0: &Point3<f64>,
    q1: &Point3<f64>,
) -> (f64, f64, f64) {
    let d1 = p1 - p0;
    let d2 = q1 - q0;
    let r = p0 - q0;
    let a = d1.norm_squared();
    let e = d2.norm_squared();
    let f = d2.dot(&r);
    if a == 0.0 {
        return (0.0, 0.0, point_segment_distance(p0, q0, q1));
    }
    if e == 0.0 {
        return (0.0, 0.0, point_segment_distance(q0, p0, p1));
    }
    let c = d1.dot(&r);
    let b = d1.dot(&d2);
    let denom = a * e - b * b;
    let mut s = if denom > 0.0 {
        ((b * f - c * e) / denom).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mut t = (b * s + f) / e;
    if t < 0.0 {
        t = 0.0;
        s = (-c / a).clamp(0.0, 1.0);
    } else if t > 1.0 {
        t = 1.0;
        s = ((b - c) / a).clamp(0.0, 1.0);
    }
    (s, t, ((p0 + d1 * s) - (q0 + d2 * t)).norm())
}

/// Whether the capsule `inner` (segment ends, radius) lies inside the capsule `outer` (to
/// `1e-9` m): both of its ends within `r_outer − r_inner` of `outer`'s segment (the distance to
/// a segment is convex along a segment, so the whole of `inner`'s segment is).
pub fn capsule_inside(
    inner: (&Point3<f64>, &Point3<f64>, f64),
    outer: (&Point3<f64>, &Point3<f64>, f64),
) -> bool {
    let room = outer.2 - inner.2 + 1e-9;
    room >= 0.0
        && point_segment_distance(inner.0, outer.0, outer.1) <= room
        && point_segment_distance(inner.1, outer.0, outer.1) <= room
}

/// Distance from `p` to the segment `a`–`b`.
/// The axis-aligned box of `points`: its least and greatest corners (infinite, inside out,
/// for none).
pub fn bounds<'a>(
    points: impl IntoIterator<Item = &'a Point3<f64>>,
) -> (Vector3<f64>, Vector3<f64>) {
    points.into_iter().fold(
        (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        ),
        |(lo, hi), p| (lo.inf(&p.coords), hi.sup(&p.coords)),
    )
}

/// A ball that holds `points`: the centre of their box and the largest distance from it.
pub fn bounding_ball<'a, I>(points: I) -> (Point3<f64>, f64)
where
    I: IntoIterator<Item = &'a Point3<f64>> + Clone,
{
    let (lo, hi) = bounds(points.clone());
    let centre = Point3::from((lo + hi) / 2.0);
    let radius = points
        .into_iter()
        .map(|p| (p - centre).norm())
        .fold(0.0, f64::max);
    (centre, radius)
}

pub fn point_segment_distance(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    let ab = b - a;
    let len_sq = ab.norm_squared();
    if len_sq == 0.0 {
        return (p - a).norm();
    }
    let s = ((p - a).dot(&ab) / len_sq).clamp(0.0, 1.0);
    (p - (a + ab * s)).norm()
}

/// Minimum norm of `rel0 + s (rel1 − rel0)` for `s ∈ [0, 1]`: the closest approach of a
/// relative position that changes linearly in time.
fn closest_approach(rel0: &Vector3<f64>, rel1: &Vector3<f64>) -> f64 {
    let d = rel1 - rel0;
    let len_sq = d.norm_squared();
    if len_sq == 0.0 {
        return rel0.norm();
    }
    let s = (-rel0.dot(&d) / len_sq).clamp(0.0, 1.0);
    (rel0 + d * s).norm()
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_swept_scene_contains_every_position_the_obstacles_take() {
        let scene = Scene {
            workspace: Workspace::new(
                Point3::new(-10.0, -10.0, -10.0),
                Point3::new(10.0, 10.0, 10.0),
            ),
            obstacles: vec![
                Obstacle::fixed(Point3::new(1.0, 0.0, 0.0), 0.5),
                Obstacle::sphere(
                    0.2,
                    Motion::shuttle_about(Point3::origin(), Vector3::z(), 1.0, 0.7),
                ),
                Obstacle::sphere(
                    0.3,
                    Motion::ConstantVelocity {
                        start: Point3::new(0.0, 2.0, 0.0),
                        velocity_m_s: Vector3::new(0.4, 0.0, 0.0),
                    },
                ),
            ]
            .into(),
        };
        let swept = scene.swept(0.0, 5.0, 16);
        assert!(swept.obstacles.iter().all(Obstacle::is_static));
        for k in 0..=500 {
            let t = k as f64 * 0.01;
            for o in &scene.obstacles {
                // The centre at t is inside the swept scene by at least the radius.
                let c = o.center_at(t);
                let inside = swept
                    .obstacles
                    .iter()
                    .map(|s| s.clearance_at(&c, 0.0))
                    .fold(f64::INFINITY, f64::min);
                assert!(inside <= -o.radius_m + 1e-9, "t {t}: {inside}");
            }
        }
        // ... and no more than that: a point beyond the shuttle's track is outside.
        assert!(
            swept
                .clearance_at(&Point3::new(0.0, 0.0, 1.5), 0.0)
                .distance_m
                > 0.0
        );
    }

    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn scene(obstacles: Vec<Obstacle>) -> Scene {
        Scene {
            workspace: Workspace::new(Point3::origin(), Point3::new(10.0, 10.0, 10.0)),
            obstacles: obstacles.into(),
        }
    }

    #[test]
    fn point_clearance_is_signed_distance_to_the_nearest_surface() {
        let s = scene(vec![
            Obstacle::fixed(Point3::new(5.0, 5.0, 5.0), 1.0),
            Obstacle::fixed(Point3::new(8.0, 5.0, 5.0), 0.5),
        ]);
        let c = s.clearance_at(&Point3::new(7.0, 5.0, 5.0), 0.0);
        assert_eq!(c.obstacle, Some(1));
        assert!((c.distance_m - 0.5).abs() < 1e-12);
        let inside = s.clearance_at(&Point3::new(5.0, 5.0, 5.5), 0.0);
        assert_eq!(inside.obstacle, Some(0));
        assert!((inside.distance_m + 0.5).abs() < 1e-12);
        assert_eq!(
            scene(vec![]).clearance_at(&Point3::origin(), 0.0),
            Clearance::NONE
        );
    }

    #[test]
    fn segment_clearance_sees_a_sphere_between_clear_endpoints() {
        let s = scene(vec![Obstacle::fixed(Point3::new(5.0, 5.0, 5.0), 1.0)]);
        let a = Point3::new(2.0, 5.0, 5.5);
        let b = Point3::new(8.0, 5.0, 5.5);
        assert!(s.clearance_at(&a, 0.0).distance_m > 0.0);
        assert!(s.clearance_at(&b, 0.0).distance_m > 0.0);
        let c = s.segment_clearance(&a, &b, 0.0);
        assert!((c.distance_m + 0.5).abs() < 1e-12, "{c:?}");
    }

    #[test]
    fn swept_clearance_catches_a_crossing_that_endpoint_checks_miss() {
        // An obstacle moving along +y crosses the agent's x-line at t = 1 s, exactly when the
        // agent passes x = 5; at t = 0 and t = 2 both are far apart.
        let mover = Obstacle::sphere(
            0.5,
            Motion::ConstantVelocity {
                start: Point3::new(5.0, 3.0, 5.0),
                velocity_m_s: Vector3::new(0.0, 2.0, 0.0),
            },
        );
        let s = scene(vec![mover]);
        let a = Point3::new(3.0, 5.0, 5.0);
        let b = Point3::new(7.0, 5.0, 5.0);
        assert!(s.clearance_at(&a, 0.0).distance_m > 1.0);
        assert!(s.clearance_at(&b, 2.0).distance_m > 1.0);
        let c = s.swept_clearance(&a, 0.0, &b, 2.0);
        assert!((c.distance_m + 0.5).abs() < 1e-12, "{c:?}");
        // The same path a second later misses it.
        let late = s.swept_clearance(&a, 1.0, &b, 3.0);
        assert!(late.distance_m > 0.0, "{late:?}");
    }

    #[test]
    fn swept_clearance_splits_a_shuttle_at_its_turning_point() {
        // Shuttle between y = 0 and y = 4 at 2 m/s: at y = 4 at t = 2 s, back at y = 2 at t = 3 s.
        let shuttle = Obstacle::sphere(
            0.25,
            Motion::Shuttle {
                from: Point3::new(5.0, 0.0, 5.0),
                to: Point3::new(5.0, 4.0, 5.0),
                speed_m_s: 2.0,
                phase_m: 0.0,
            },
        );
        let s = scene(vec![shuttle]);
        // A point resting at (5, 4.5, 5) from t = 1 to t = 3: the sphere touches 0.5 away at t = 2.
        let p = Point3::new(5.0, 4.5, 5.0);
        let c = s.swept_clearance(&p, 1.0, &p, 3.0);
        assert!((c.distance_m - 0.25).abs() < 1e-12, "{c:?}");
        // Endpoint-only checks would see 1.5 and 2.5 m to the centre.
        assert!(s.clearance_at(&p, 1.0).distance_m > 1.0);
        assert!(s.clearance_at(&p, 3.0).distance_m > 1.0);
    }

    #[test]
    fn segment_segment_distance_matches_known_cases() {
        let o = Point3::origin();
        let x = Point3::new(2.0, 0.0, 0.0);
        // Skew lines one unit apart in z.
        let d = segment_segment_distance(
            &o,
            &x,
            &Point3::new(1.0, -1.0, 1.0),
            &Point3::new(1.0, 1.0, 1.0),
        );
        assert!((d - 1.0).abs() < 1e-12);
        // Parallel, overlapping.
        let d = segment_segment_distance(
            &o,
            &x,
            &Point3::new(1.0, 0.5, 0.0),
            &Point3::new(3.0, 0.5, 0.0),
        );
        assert!((d - 0.5).abs() < 1e-12);
        // Endpoint to endpoint.
        let d = segment_segment_distance(
            &o,
            &x,
            &Point3::new(3.0, 0.0, 0.0),
            &Point3::new(4.0, 0.0, 0.0),
        );
        assert!((d - 1.0).abs() < 1e-12);
    }

    #[test]
    fn swept_clearance_of_an_absurdly_fast_shuttle_is_conservative() {
        let fast = Obstacle::sphere(
            0.1,
            Motion::Shuttle {
                from: Point3::new(5.0, 0.0, 5.0),
                to: Point3::new(5.0, 10.0, 5.0),
                speed_m_s: 1e9,
                phase_m: 0.0,
            },
        );
        let s = scene(vec![fast]);
        let c = s.swept_clearance(
            &Point3::new(4.0, 5.0, 5.0),
            0.0,
            &Point3::new(4.0, 6.0, 5.0),
            1.0,
        );
        assert!((c.distance_m - 0.9).abs() < 1e-12, "{c:?}");
    }

    #[test]
    fn capsule_obstacles_measure_to_their_axis() {
        let capsule = Obstacle::capsule(
            0.5,
            Vector3::new(0.0, 0.0, -2.0),
            Motion::Static {
                center: Point3::new(5.0, 5.0, 5.0),
            },
        );
        let s = scene(vec![capsule]);
        // Beside the middle of the axis (z 3 … 5).
        let c = s.clearance_at(&Point3::new(6.0, 5.0, 4.0), 0.0);
        assert!((c.distance_m - 0.5).abs() < 1e-12);
        // Below the lower end.
        let c = s.clearance_at(&Point3::new(5.0, 5.0, 1.0), 0.0);
        assert!((c.distance_m - 1.5).abs() < 1e-12);
        // A segment passing under the centre but through the axis.
        let c = s.segment_clearance(
            &Point3::new(3.0, 5.0, 4.0),
            &Point3::new(7.0, 5.0, 4.0),
            0.0,
        );
        assert!((c.distance_m + 0.5).abs() < 1e-12, "{c:?}");
        // Swept: a point resting beside the axis.
        let p = Point3::new(5.8, 5.0, 3.5);
        let c = s.swept_clearance(&p, 0.0, &p, 1.0);
        assert!((c.distance_m - 0.3).abs() < 1e-12, "{c:?}");
        assert_eq!(
            s.frozen_at(1.0).obstacles[0].axis_m(),
            Vector3::new(0.0, 0.0, -2.0)
        );
    }

    #[test]
    fn a_box_and_a_cylinder_are_measured_exactly_and_inflate_with_rounded_edges() {
        let table = Obstacle::solid(
            Solid::cuboid(
                Vector3::new(2.0, 1.0, 0.1),
                nalgebra::UnitQuaternion::identity(),
            ),
            Motion::Static {
                center: Point3::new(5.0, 5.0, 1.0),
            },
        );
        let post = Obstacle::solid(
            Solid::cylinder(
                2.0,
                0.2,
                nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), FRAC_PI_2),
            ),
            Motion::Static {
                center: Point3::new(2.0, 5.0, 3.0),
            },
        );
        let s = scene(vec![table, post]);
        // Above the table top (z 0.95 … 1.05), inside it, beyond its corner edge.
        let c = s.clearance_at(&Point3::new(5.5, 5.2, 1.55), 0.0);
        assert!(
            (c.distance_m - 0.5).abs() < 1e-12 && c.obstacle == Some(0),
            "{c:?}"
        );
        let c = s.clearance_at(&Point3::new(5.5, 5.2, 1.02), 0.0);
        assert!((c.distance_m + 0.03).abs() < 1e-12, "{c:?}");
        let corner = Point3::new(6.0 + 0.3, 5.5 + 0.4, 1.0);
        assert!((s.clearance_at(&corner, 0.0).distance_m - 0.5).abs() < 1e-12);
        // The cylinder lies along y (its z turned about x): beside its side, beyond its cap.
        let c = s.clearance_at(&Point3::new(2.0, 5.5, 3.5), 0.0);
        assert!(
            (c.distance_m - 0.3).abs() < 1e-12 && c.obstacle == Some(1),
            "{c:?}"
        );
        let c = s.clearance_at(&Point3::new(2.0, 6.5, 3.0), 0.0);
        assert!((c.distance_m - 0.5).abs() < 1e-12, "{c:?}");
        // Inflated by 0.1: 0.1 less everywhere outside, corners rounded (not a bigger box).
        let grown = s.inflated(0.1);
        assert!((grown.clearance_at(&corner, 0.0).distance_m - 0.4).abs() < 1e-12);
        // A segment over the table top, under it and through it.
        let over = s.segment_clearance(
            &Point3::new(4.0, 5.0, 1.25),
            &Point3::new(6.0, 5.0, 1.25),
            0.0,
        );
        assert!((over.distance_m - 0.2).abs() < 2e-6, "{over:?}");
        let through = s.segment_clearance(
            &Point3::new(5.0, 5.0, 0.5),
            &Point3::new(5.0, 5.0, 1.5),
            0.0,
        );
        assert!(through.distance_m < 0.0, "{through:?}");
        // Smallest inscribed radius: the table's half thickness.
        assert!((s.min_radius_m().expect("two") - 0.05).abs() < 1e-12);
    }

    #[test]
    fn a_moving_box_is_swept_exactly_and_met_by_a_resting_point() {
        let cart = Obstacle::solid(
            Solid::cuboid(
                Vector3::new(0.4, 0.4, 0.4),
                nalgebra::UnitQuaternion::identity(),
            ),
            Motion::ConstantVelocity {
                start: Point3::new(0.0, 5.0, 5.0),
                velocity_m_s: Vector3::new(1.0, 0.0, 0.0),
            },
        );
        let s = scene(vec![cart]);
        let p = Point3::new(5.0, 5.5, 5.0);
        // At t = 5 the box's face is 0.3 from the point; before and after it is far.
        let c = s.swept_clearance(&p, 0.0, &p, 10.0);
        assert!((c.distance_m - 0.3).abs() < 2e-6, "{c:?}");
        assert!(s.clearance_at(&p, 0.0).distance_m > 4.0);
        // The swept scene holds the box wherever it is in the interval.
        let swept = s.swept(0.0, 10.0, 8);
        for t in [0.0, 2.5, 5.0, 10.0] {
            let inside = s.obstacles[0].center_at(t);
            assert!(swept.clearance_at(&inside, 0.0).distance_m < 0.0, "t = {t}");
        }
        assert!((swept.clearance_at(&p, 0.0).distance_m - 0.3).abs() < 2e-6);
    }

    #[test]
    fn inflating_shrinks_clearance_by_the_same_amount() {
        let s = scene(vec![Obstacle::fixed(Point3::new(5.0, 5.0, 5.0), 1.0)]);
        let p = Point3::new(7.0, 5.0, 5.0);
        let grown = s.inflated(0.25);
        assert!(
            (s.clearance_at(&p, 0.0).distance_m - grown.clearance_at(&p, 0.0).distance_m - 0.25)
                .abs()
                < 1e-12
        );
    }
}
