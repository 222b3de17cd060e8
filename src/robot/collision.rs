//! Whole-arm collision (parry3d): every link's collision shapes (capsules, spheres and convex
//! mesh pieces, see [`super::Shape`]) against every obstacle at a given time, against the floor
//! (z = 0; links rigid with the base, which stands on it, are exempt), and against each other
//! for the link pairs of the self-collision matrix ([`super::self_collision`]).
//!
//! Every shape is a **core** — a point (sphere), a segment (capsule), a convex hull or a
//! cylinder — swept by a radius (a cylinder's and a hull's is zero), and so is every obstacle (a
//! sphere, or the capsule a moving sphere sweeps). The signed distance (negative: penetration
//! depth) of two such shapes is the distance of their cores minus both radii: closed form for
//! points and segments and for a point against a cylinder, parry's GJK/EPA
//! (`contact_support_map_support_map`) where a hull or a cylinder meets anything else — exact
//! for all of them (against a cylinder's curved rim GJK stops within its tolerance above the
//! truth, so its separation is taken from the support planes along its direction: a lower
//! bound, tight to second order, `gjk_below`). A hull
//! answers GJK's support queries by hill climbing on its vertex graph from the best of fourteen
//! extreme seeds along the axes and diagonals (a local maximum of a linear function over a convex polytope's skeleton is
//! the global one), instead of parry's scan over every vertex: the meshes' hulls have hundreds
//! of vertices. Bounding capsules skip exact queries that cannot lower a minimum, and a query
//! that only keeps what is nearer than what it has gives GJK that limit: it stops at the
//! first separating direction that shows the shapes at least that far apart. A link of
//! several pieces is bounded first by their hull (`LinkHull`), and a body of several links
//! (a gripper's base, knuckles and fingers on the flange) by the hull of all of theirs
//! (`BodyBound`), where the caller accepts a lower bound. The floor
//! clearance is the height of a shape's lowest point (exact). The shapes are built once per
//! robot, when it loads ([`ArmShapes::build`]), and only posed per query.

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d_f64::query::details::contact_support_map_support_map;
use parry3d_f64::shape::{Ball, Segment, SupportMap};

use super::{Joints, Robot, Shape};
use crate::geometry::solid::{beyond_or_gap, support_gap};
use crate::geometry::{
    Core as ObstacleCore, Scene, point_segment_distance, segment_segment_distance,
};

/// What a link is nearest to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Nearest {
    Obstacle(usize),
    Floor,
}

/// The smallest clearance found: which link, to what, and how far (m, negative inside).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmClearance {
    pub distance_m: f64,
    pub link: usize,
    pub nearest: Nearest,
}

/// The smallest distance between two links checked for self-collision (m, negative inside).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SelfClearance {
    pub distance_m: f64,
    pub link_a: usize,
    pub link_b: usize,
}

/// A self-clearance worked out at one configuration, which bounds it at every other: two
/// links of one chain close in on each other only by the joints between them, so by no more
/// than the arm's travel bound `Σ_j |Δq_j| R_j` (`Robot::sweep_radius_m`).
#[derive(Debug, Clone, Copy)]
pub struct SelfAnchor {
    q: Joints,
    clearance: Option<SelfClearance>,
}

impl SelfAnchor {
    /// Whether the clearance was worked out at `q` (what [`ArmShapes::self_clearance_near`]
    /// gave there is then exact, not a bound).
    pub fn is_at(&self, q: &Joints) -> bool {
        self.q == *q
    }
}

/// A convex hull with its vertex graph, for hill-climbing support queries (module docs).
#[derive(Debug)]
struct Hull {
    points: Vec<Point3<f64>>,
    /// Neighbours of vertex `i`: `adjacency[offsets[i]..offsets[i + 1]]`.
    offsets: Vec<u32>,
    adjacency: Vec<u32>,
    /// The vertices extreme along ±x, ±y, ±z and the eight diagonals: where climbs start.
    seeds: [u32; 14],
    /// The centre of its box: GJK between two hulls starts along the line of their centres.
    centre: Point3<f64>,
}

/// A link's hull of more vertices than this is queried as a coarser hull, rounded
/// ([`Hull::coarse`]).
const COARSE_VERTICES: usize = 128;

/// The rounding a coarse hull may take (m): it covers its piece to within this.
const COARSE_ROUNDING_M: f64 = 0.000_5;

impl Hull {
    /// The hull of `points` (a convex piece's vertices and triangles) as the whole-arm check
    /// queries it, and the rounding radius (m) to add: a piece of at most [`COARSE_VERTICES`]
    /// vertices is itself (radius 0); a finer one — a sensor's 4,094-vertex cylinder, whose
    /// support queries walk its rim — becomes the hull of a subset of its vertices, grown
    /// until every vertex lies within [`COARSE_ROUNDING_M`] of it, rounded by the farthest
    /// vertex's distance (a subset of twice [`COARSE_VERTICES`] that leaves a vertex more than
    /// four roundings out keeps the exact hull). The rounded hull
    /// contains the piece (every vertex is within the radius of the subset's hull, which is
    /// convex, so their hull is too), so its distances are lower bounds on the piece's, at
    /// most the radius below them.
    fn coarse(points: &[Point3<f64>], triangles: &[[u32; 3]]) -> (Hull, f64) {
        if points.len() <= COARSE_VERTICES {
            return (Hull::new(points, triangles), 0.0);
        }
        use parry3d_f64::query::PointQuery;
        // Start from the support points of 64 directions spread over the sphere.
        let mut chosen = vec![false; points.len()];
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        for k in 0..64 {
            let z = 1.0 - (2.0 * k as f64 + 1.0) / 64.0;
            let r = (1.0 - z * z).sqrt();
            let dir = Vector3::new(
                r * (golden * k as f64).cos(),
                r * (golden * k as f64).sin(),
                z,
            );
            let best = (0..points.len())
                .max_by(|&i, &j| {
                    points[i]
                        .coords
                        .dot(&dir)
                        .total_cmp(&points[j].coords.dot(&dir))
                })
                .unwrap_or(0);
            chosen[best] = true;
        }
        loop {
            let subset: Vec<Point3<f64>> = points
                .iter()
                .zip(&chosen)
                .filter_map(|(p, c)| c.then_some(*p))
                .collect();
            let Some((hp, ht)) = parry3d_f64::transformation::try_convex_hull(&subset).ok() else {
                return (Hull::new(points, triangles), 0.0);
            };
            let Some(solid) =
                parry3d_f64::shape::ConvexPolyhedron::from_convex_mesh(hp.clone(), &ht)
            else {
                return (Hull::new(points, triangles), 0.0);
            };
            let mut outside: Vec<(f64, usize)> = points
                .iter()
                .enumerate()
                .filter(|(i, _)| !chosen[*i])
                .map(|(i, p)| (solid.distance_to_local_point(p, true), i))
                .filter(|(d, _)| *d > 0.0)
                .collect();
            outside.sort_unstable_by(|a, b| b.0.total_cmp(&a.0));
            let worst = outside.first().map_or(0.0, |w| w.0);
            if subset.len() >= 2 * COARSE_VERTICES && worst > 4.0 * COARSE_ROUNDING_M {
                // Not coarsened within a few roundings: the exact hull.
                return (Hull::new(points, triangles), 0.0);
            }
            if worst <= COARSE_ROUNDING_M || subset.len() >= 2 * COARSE_VERTICES {
                // A little over the farthest, for the rounding of the distance itself.
                return (Hull::new(&hp, &ht), worst * (1.0 + 1e-9) + 1e-12);
            }
            for &(_, i) in outside.iter().take(16) {
                chosen[i] = true;
            }
        }
    }

    fn new(points: &[Point3<f64>], triangles: &[[u32; 3]]) -> Hull {
        let n = points.len();
        let mut edges: Vec<(u32, u32)> = Vec::with_capacity(triangles.len() * 6);
        for t in triangles {
            for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
                if (a as usize) < n && (b as usize) < n && a != b {
                    edges.push((a, b));
                    edges.push((b, a));
                }
            }
        }
        edges.sort_unstable();
        edges.dedup();
        let mut offsets = vec![0u32; n + 1];
        for &(a, _) in &edges {
            offsets[a as usize + 1] += 1;
        }
        for i in 0..n {
            offsets[i + 1] += offsets[i];
        }
        let adjacency = edges.iter().map(|e| e.1).collect();
        let extreme = |dir: Vector3<f64>| {
            (0..n)
                .max_by(|&i, &j| {
                    points[i]
                        .coords
                        .dot(&dir)
                        .total_cmp(&points[j].coords.dot(&dir))
                })
                .unwrap_or(0) as u32
        };
        let mut seeds = [0u32; 14];
        let axes = [Vector3::x(), Vector3::y(), Vector3::z()];
        for (k, axis) in axes.iter().enumerate() {
            seeds[2 * k] = extreme(*axis);
            seeds[2 * k + 1] = extreme(-axis);
        }
        for (k, seed) in seeds[6..].iter_mut().enumerate() {
            let sign = |bit: usize| if k & bit != 0 { -1.0 } else { 1.0 };
            *seed = extreme(Vector3::new(sign(1), sign(2), sign(4)));
        }
        let mid = |lo: u32, hi: u32, k: usize| {
            points
                .get(lo as usize)
                .zip(points.get(hi as usize))
                .map_or(0.0, |(a, b)| (a[k] + b[k]) / 2.0)
        };
        let centre = Point3::new(
            mid(seeds[1], seeds[0], 0),
            mid(seeds[3], seeds[2], 1),
            mid(seeds[5], seeds[4], 2),
        );
        Hull {
            points: points.to_vec(),
            offsets,
            adjacency,
            seeds,
            centre,
        }
    }
}

impl SupportMap for Hull {
    fn local_support_point(&self, dir: &Vector3<f64>) -> Point3<f64> {
        let dot = |i: u32| self.points[i as usize].coords.dot(dir);
        let mut best = self.seeds[0];
        let mut best_dot = dot(best);
        for &s in &self.seeds[1..] {
            let d = dot(s);
            if d > best_dot {
                best = s;
                best_dot = d;
            }
        }
        // Each step strictly increases the dot product, so a climb visits every vertex at most
        // once: `points.len()` steps bound it.
        for _ in 0..self.points.len() {
            let (lo, hi) = (
                self.offsets[best as usize] as usize,
                self.offsets[best as usize + 1] as usize,
            );
            let mut next = best;
            for &k in &self.adjacency[lo..hi] {
                let d = dot(k);
                if d > best_dot {
                    best_dot = d;
                    next = k;
                }
            }
            if next == best {
                break;
            }
            best = next;
        }
        self.points[best as usize]
    }
}

/// A cylinder by its caps' centres and its radius, in whatever frame its points are given:
/// a support map for GJK (the cap rim's point farthest along a direction).
#[derive(Debug, Clone, Copy)]
struct Cylinder {
    a: Point3<f64>,
    b: Point3<f64>,
    radius_m: f64,
}

impl Cylinder {
    fn posed(&self, pose: &Isometry3<f64>) -> Cylinder {
        Cylinder {
            a: pose * self.a,
            b: pose * self.b,
            radius_m: self.radius_m,
        }
    }

    /// Signed distance from `p` (exact, closed form): beyond a cap or the side, the distance
    /// to the nearest rim or face point; inside, minus the depth below the nearest face.
    fn distance_to_point(&self, p: &Point3<f64>) -> f64 {
        let axis = self.b - self.a;
        let len = axis.norm();
        let w = p - self.a;
        let (along, radial) = if len > 0.0 {
            let t = w.dot(&axis) / len;
            (t, (w - axis * (t / len)).norm())
        } else {
            (0.0, w.norm())
        };
        let dz = (along - len / 2.0).abs() - len / 2.0;
        let dr = radial - self.radius_m;
        if dz > 0.0 || dr > 0.0 {
            let (z, r) = (dz.max(0.0), dr.max(0.0));
            (z * z + r * r).sqrt()
        } else {
            dz.max(dr)
        }
    }

    /// Signed distance from the segment `q0`–`q1`, never above the truth by more than
    /// rounding: the least of the point distance along it (crossing, the deepest point's
    /// depth, as for a segment in a box, `geometry::solid`). The signed distance to a convex
    /// body is convex, so along a segment it is a convex function of the parameter, whose
    /// least value golden-section search brackets to [`SEGMENT_TOLERANCE_M`]; the bracket's
    /// best less its length (the function is 1-Lipschitz in space) is a lower bound. Exact
    /// inside as outside (GJK would need EPA there, which allocates), allocation-free.
    fn distance_to_segment(&self, q0: &Point3<f64>, q1: &Point3<f64>) -> f64 {
        const INV_PHI: f64 = 0.618_033_988_749_894_8;
        let d = q1 - q0;
        let len = d.norm();
        let f = |s: f64| self.distance_to_point(&(q0 + d * s));
        let ends = f(0.0).min(f(1.0));
        if len <= SEGMENT_TOLERANCE_M {
            return ends - len;
        }
        let (mut lo, mut hi) = (0.0, 1.0);
        let (mut x1, mut x2) = (hi - INV_PHI * (hi - lo), lo + INV_PHI * (hi - lo));
        let (mut f1, mut f2) = (f(x1), f(x2));
        // Each step keeps 0.618 of the bracket: 120 steps reach 1e-25 of it, below any
        // tolerance for a segment shorter than the server's largest coordinate.
        for _ in 0..120 {
            if (hi - lo) * len <= SEGMENT_TOLERANCE_M {
                break;
            }
            if f1 <= f2 {
                hi = x2;
                (x2, f2) = (x1, f1);
                x1 = hi - INV_PHI * (hi - lo);
                f1 = f(x1);
            } else {
                lo = x1;
                (x1, f1) = (x2, f2);
                x2 = lo + INV_PHI * (hi - lo);
                f2 = f(x2);
            }
        }
        ends.min(f1.min(f2) - (hi - lo) * len)
    }
}

/// How closely a cylinder's distance to a segment is bracketed along it (m).
const SEGMENT_TOLERANCE_M: f64 = 1e-10;

impl Cylinder {
    /// A lower bound of the distance to `other` from the caps' planes: how far beyond either
    /// cap's plane (outwards) the whole of `other` lies, either way round (a cylinder's lowest
    /// point along a direction `u` is its lower end's less `r √(1 − (u·v)²)`, `v` its axis).
    /// Where capsules' domes make two cylinders look near end to end, the planes see them apart.
    fn cap_plane_bound(&self, other: &Cylinder) -> f64 {
        let beyond = |a: &Cylinder, b: &Cylinder| -> f64 {
            let axis = a.b - a.a;
            let len = axis.norm();
            if len == 0.0 {
                return f64::NEG_INFINITY;
            }
            let u = axis / len;
            let v = b.b - b.a;
            let lv = v.norm();
            let cos = if lv > 0.0 { u.dot(&v) / lv } else { 1.0 };
            let spread = b.radius_m * (1.0 - cos * cos).max(0.0).sqrt();
            let (pb, qb) = (u.dot(&b.a.coords), u.dot(&b.b.coords));
            let (ta, tb) = (u.dot(&a.a.coords), u.dot(&a.b.coords));
            // Beyond the cap at `b` (along +u), or beyond the one at `a` (along −u).
            let above = pb.min(qb) - spread - tb;
            let below = ta - (pb.max(qb) + spread);
            above.max(below)
        };
        beyond(self, other).max(beyond(other, self))
    }
}

impl SupportMap for Cylinder {
    fn local_support_point(&self, dir: &Vector3<f64>) -> Point3<f64> {
        let axis = self.b - self.a;
        let along = dir.dot(&axis);
        let end = if along >= 0.0 { self.b } else { self.a };
        let len_sq = axis.norm_squared();
        let radial = if len_sq > 0.0 {
            dir - axis * (along / len_sq)
        } else {
            *dir
        };
        let n = radial.norm();
        if n > 1e-12 * dir.norm() {
            end + radial * (self.radius_m / n)
        } else {
            end
        }
    }
}

/// What a shape is around its radius: a point, a segment, a convex hull or a cylinder, in its
/// link frame.
#[derive(Debug, Clone)]
enum Core {
    Point(Point3<f64>),
    Segment(Point3<f64>, Point3<f64>),
    Hull(Arc<Hull>),
    Cylinder(Cylinder),
}

/// A core's support map in its own frame (its radius aside): what GJK needs of a link's
/// piece that stays where it is ([`ArmShapes::swept_pair_lower_m`]).
struct CoreSupport<'a>(&'a Core);

impl SupportMap for CoreSupport<'_> {
    fn local_support_point(&self, dir: &Vector3<f64>) -> Point3<f64> {
        core_support(self.0, dir)
    }
}

fn core_support(core: &Core, dir: &Vector3<f64>) -> Point3<f64> {
    match core {
        Core::Point(p) => *p,
        Core::Segment(a, b) => {
            if a.coords.dot(dir) >= b.coords.dot(dir) {
                *a
            } else {
                *b
            }
        }
        Core::Hull(h) => h.local_support_point(dir),
        Core::Cylinder(c) => c.local_support_point(dir),
    }
}

/// The convex hull of one core at four poses: its support along a direction is the farthest
/// of the four posed supports ([`ArmShapes::swept_pair_lower_m`]).
struct Corners<'a> {
    core: &'a Core,
    poses: &'a [Isometry3<f64>; 4],
}

impl SupportMap for Corners<'_> {
    fn local_support_point(&self, dir: &Vector3<f64>) -> Point3<f64> {
        let mut best = (f64::NEG_INFINITY, Point3::origin());
        for pose in self.poses {
            let p = pose * core_support(self.core, &pose.rotation.inverse_transform_vector(dir));
            let d = p.coords.dot(dir);
            if d > best.0 {
                best = (d, p);
            }
        }
        best.1
    }
}

/// What is certified from a GJK separation is taken this much lower (m): rounding.
const GJK_SLACK_M: f64 = 1e-9;

/// A certified lower bound on the distance between two support-mapped shapes in one frame,
/// when it is below `limit` (else some value at least `limit`); `None` when they meet.
/// GJK stopped at `limit`, then its separating direction's support planes: a lower bound
/// for any direction, where GJK's own distance is within its tolerance above the truth.
fn separation_below<A: SupportMap, B: SupportMap>(a: &A, b: &B, limit: f64) -> Option<f64> {
    use parry3d_f64::query::gjk::{self, CSOPoint, GJKResult, VoronoiSimplex};
    let id = Isometry3::identity();
    let mut simplex = VoronoiSimplex::new();
    simplex.reset(CSOPoint::from_shapes(&id, a, b, &Vector3::x_axis()));
    match gjk::closest_points(&id, a, b, limit.max(0.0), true, &mut simplex) {
        GJKResult::ClosestPoints(p1, p2, normal) => {
            let n = normal.into_inner();
            let dist = (p2 - p1).dot(&n);
            if dist <= 0.0 {
                return None;
            }
            let planes = support_gap(&id, a, b, &n);
            (planes > 0.0).then_some(planes.min(dist))
        }
        GJKResult::NoIntersection(dir) | GJKResult::Proximity(dir) => {
            Some(beyond_or_gap(&id, a, b, &dir, limit)).filter(|&g| g > 0.0)
        }
        GJKResult::Intersection => None,
    }
}

/// A core posed in the world, borrowed for one query.
#[derive(Clone, Copy)]
enum Posed<'a> {
    Point(Point3<f64>),
    Segment(Point3<f64>, Point3<f64>),
    Hull(&'a Hull, Isometry3<f64>),
    Cylinder(Cylinder),
}

/// An obstacle's core at one time, for one query against a link's posed core: signed
/// distance (a solid's by GJK, [`crate::geometry::Solid`]).
/// Where it is below `limit` (m), the exact signed distance; at or above it, a value of at least
/// `limit` (a lower bound): the queries by GJK stop at the first separating direction that
/// shows that much (`f64::INFINITY`, or a limit not above zero: exact). For a caller that
/// keeps only what is nearer than what it has. Below a `floor_m` of at least 0 (the caller's
/// refusal threshold plus the radii), a solid's may be any value below it
/// ([`crate::geometry::Solid::distance_to_above`]: no penetration depth).
fn obstacle_distance_below(
    link: Posed<'_>,
    obstacle: &ObstacleCore,
    c: Point3<f64>,
    limit: f64,
    floor_m: f64,
) -> f64 {
    match obstacle {
        ObstacleCore::Point => core_distance_below(link, Posed::Point(c), limit),
        ObstacleCore::Segment(axis) => {
            core_distance_below(link, Posed::Segment(c, c + axis), limit)
        }
        ObstacleCore::Solid(solid) => match link {
            Posed::Point(p) => solid.distance_to_point(&c, &p),
            Posed::Segment(a, b) => solid.distance_to_segment(&c, &a, &b),
            Posed::Hull(h, pose) => solid.distance_to_above(&c, h, &pose, floor_m, limit),
            Posed::Cylinder(cylinder) => {
                solid.distance_to_above(&c, &cylinder, &Isometry3::identity(), floor_m, limit)
            }
        },
    }
}

/// The distance from `centre` (a link's or a body's bounding sphere) to obstacle `o`'s core
/// centred on `c`, where it is below `reach`; at or above it, at least `reach` (a solid is
/// bounded by its own sphere first). A sphere of radius `r` is skipped when this is at least
/// `r` plus the obstacle's radius plus the best so far.
fn centre_to_obstacle(
    centre: &Point3<f64>,
    o: &crate::geometry::Obstacle,
    c: Point3<f64>,
    reach: f64,
) -> f64 {
    match &o.core {
        ObstacleCore::Point => (centre - c).norm(),
        ObstacleCore::Segment(axis) => point_segment_distance(centre, &c, &(c + axis)),
        ObstacleCore::Solid(solid) => solid.distance_to_point_below(&c, centre, reach),
    }
}

impl Core {
    /// Height of the core's lowest point posed by `frame` (a hull's is its support point
    /// towards −z, found by climbing, not by posing every vertex).
    fn lowest_z(&self, frame: &Isometry3<f64>) -> f64 {
        match self {
            Core::Point(p) => (frame * p).z,
            Core::Segment(a, b) => (frame * a).z.min((frame * b).z),
            Core::Hull(h) => {
                let down = frame.rotation.inverse() * -Vector3::z();
                (frame * h.local_support_point(&down)).z
            }
            Core::Cylinder(c) => {
                super::shape::cylinder_lowest_z(&(frame * c.a), &(frame * c.b), c.radius_m)
            }
        }
    }

    fn posed(&self, frame: &Isometry3<f64>) -> Posed<'_> {
        match self {
            Core::Point(p) => Posed::Point(frame * p),
            Core::Segment(a, b) => Posed::Segment(frame * a, frame * b),
            Core::Hull(h) => Posed::Hull(h, *frame),
            Core::Cylinder(c) => Posed::Cylinder(c.posed(frame)),
        }
    }
}

/// Distance between two posed cores (signed: negative is penetration, for hulls; points and
/// segments have no inside). Allocation-free.
fn core_distance(a: Posed<'_>, b: Posed<'_>) -> f64 {
    let origin = Ball::new(0.0);
    match (a, b) {
        (Posed::Point(p), Posed::Point(q)) => (p - q).norm(),
        (Posed::Point(p), Posed::Segment(q0, q1)) | (Posed::Segment(q0, q1), Posed::Point(p)) => {
            point_segment_distance(&p, &q0, &q1)
        }
        (Posed::Segment(p0, p1), Posed::Segment(q0, q1)) => {
            segment_segment_distance(&p0, &p1, &q0, &q1)
        }
        (Posed::Hull(h, pose), Posed::Point(p)) | (Posed::Point(p), Posed::Hull(h, pose)) => {
            let pos12 = pose.inverse() * Isometry3::translation(p.x, p.y, p.z);
            gjk(&pos12, h, &origin)
        }
        (Posed::Hull(h, pose), Posed::Segment(q0, q1))
        | (Posed::Segment(q0, q1), Posed::Hull(h, pose)) => {
            let inv = pose.inverse();
            let segment = Segment::new(inv * q0, inv * q1);
            gjk(&Isometry3::identity(), h, &segment)
        }
        (Posed::Hull(h1, p1), Posed::Hull(h2, p2)) => gjk(&(p1.inverse() * p2), h1, h2),
        (Posed::Cylinder(c), Posed::Point(p)) | (Posed::Point(p), Posed::Cylinder(c)) => {
            c.distance_to_point(&p)
        }
        (Posed::Cylinder(c), Posed::Segment(q0, q1))
        | (Posed::Segment(q0, q1), Posed::Cylinder(c)) => {
            side_by_side(&c, &q0, &q1, 0.0).unwrap_or_else(|| c.distance_to_segment(&q0, &q1))
        }
        (Posed::Cylinder(c), Posed::Hull(h, pose)) | (Posed::Hull(h, pose), Posed::Cylinder(c)) => {
            gjk_below(&Isometry3::identity(), h, &c.posed(&pose.inverse()))
        }
        (Posed::Cylinder(c1), Posed::Cylinder(c2)) => side_by_side(&c1, &c2.a, &c2.b, c2.radius_m)
            .unwrap_or_else(|| gjk_below(&Isometry3::identity(), &c1, &c2)),
    }
}

/// [`core_distance`] where it is below `below`, else `below` or more (a lower bound): two
/// hulls farther apart than that are told so by GJK's first separating direction that shows
/// it, without converging on their exact distance.
fn core_distance_below(a: Posed<'_>, b: Posed<'_>, below: f64) -> f64 {
    if !(below > 0.0 && below < PREDICTION_M) {
        return core_distance(a, b);
    }
    /// GJK from direction `dir` (the line from `h`'s centre towards the other's), stopped
    /// at `below`; intersecting, EPA's depth, or just below 0 where EPA finds none (never
    /// "apart").
    fn within<B: SupportMap>(
        pos12: &Isometry3<f64>,
        h: &Hull,
        other: &B,
        below: f64,
        dir: Vector3<f64>,
    ) -> f64 {
        use parry3d_f64::query::epa::EPA;
        use parry3d_f64::query::gjk::{self, CSOPoint, GJKResult, VoronoiSimplex};
        let dir = nalgebra::Unit::try_new(dir, 1e-12).unwrap_or_else(Vector3::x_axis);
        let mut simplex = VoronoiSimplex::new();
        simplex.reset(CSOPoint::from_shapes(pos12, h, other, &dir));
        match gjk::closest_points(pos12, h, other, below, true, &mut simplex) {
            GJKResult::ClosestPoints(p1, p2, n) => (p2 - p1).dot(&n),
            GJKResult::NoIntersection(dir) | GJKResult::Proximity(dir) => {
                beyond_or_gap(pos12, h, other, &dir, below)
            }
            GJKResult::Intersection => EPA::new()
                .closest_points(pos12, h, other, &simplex)
                .map_or(-f64::MIN_POSITIVE, |(p1, p2, n)| {
                    (p2 - p1).dot(&n).min(-f64::MIN_POSITIVE)
                }),
        }
    }
    let origin = Ball::new(0.0);
    match (a, b) {
        (Posed::Hull(h1, p1), Posed::Hull(h2, p2)) => {
            let pos12 = p1.inverse() * p2;
            within(&pos12, h1, h2, below, pos12 * h2.centre - h1.centre)
        }
        (Posed::Hull(h, pose), Posed::Point(p)) | (Posed::Point(p), Posed::Hull(h, pose)) => {
            let pos12 = pose.inverse() * Isometry3::translation(p.x, p.y, p.z);
            within(&pos12, h, &origin, below, pos12.translation.vector)
        }
        (Posed::Hull(h, pose), Posed::Segment(q0, q1))
        | (Posed::Segment(q0, q1), Posed::Hull(h, pose)) => {
            let inv = pose.inverse();
            within(
                &Isometry3::identity(),
                h,
                &Segment::new(inv * q0, inv * q1),
                below,
                Vector3::x(),
            )
        }
        _ => core_distance(a, b),
    }
}

/// The distance from cylinder `c` to a cylinder of axis `q0`–`q1` and radius `radius_m` (0: a
/// segment) when they are apart side by side — the axes' closest points strictly inside both,
/// so that the separation is perpendicular to both axes and the two nearest points, one radius
/// out along it from each axis, lie on both lateral surfaces: the capsules' distance, which
/// bounds the cylinders' from below, is reached. `None` otherwise (an end or a cap nearest,
/// or touching).
fn side_by_side(c: &Cylinder, q0: &Point3<f64>, q1: &Point3<f64>, radius_m: f64) -> Option<f64> {
    let (s, t, d) = crate::geometry::segment_segment_closest(&c.a, &c.b, q0, q1);
    let gap = d - c.radius_m - radius_m;
    let inside = |x: f64| x > 0.0 && x < 1.0;
    (gap > 0.0 && inside(s) && inside(t)).then_some(gap)
}

/// [`gjk`] where either shape is curved: apart, the separation of the support planes normal
/// to GJK's direction (never above the truth, tight to second order in the direction's error;
/// GJK's own distance stops within its tolerance above it on a cylinder's rim).
fn gjk_below<A: SupportMap + ?Sized, B: SupportMap + ?Sized>(
    pos12: &Isometry3<f64>,
    a: &A,
    b: &B,
) -> f64 {
    match contact_support_map_support_map(pos12, a, b, PREDICTION_M) {
        None => PREDICTION_M,
        Some(c) if c.dist > 0.0 => {
            let n = c.normal1.into_inner();
            let nearest_b = b.support_point(pos12, &-n);
            let farthest_a = a.local_support_point(&n);
            (n.dot(&nearest_b.coords) - n.dot(&farthest_a.coords)).min(c.dist)
        }
        Some(c) => c.dist,
    }
}

fn gjk<A: SupportMap + ?Sized, B: SupportMap + ?Sized>(
    pos12: &Isometry3<f64>,
    a: &A,
    b: &B,
) -> f64 {
    contact_support_map_support_map(pos12, a, b, PREDICTION_M).map_or(PREDICTION_M, |c| c.dist)
}

/// One posable shape: its link, the link's frame, its core and radius, and the primitive.
#[derive(Debug, Clone)]
struct Posable {
    link: usize,
    frame: usize,
    core: Core,
    radius_m: f64,
    primitive: Shape,
    /// A capsule containing the shape (segment in the link frame, radius): distances between
    /// bounding capsules are lower bounds that skip exact queries which cannot lower a minimum.
    bound_a: Point3<f64>,
    bound_b: Point3<f64>,
    bound_radius_m: f64,
    /// Whether the bound is cheaper than the shape (a hull, or a cylinder against anything
    /// but a point), so worth testing first.
    bounded: bool,
}

/// The convex hull of a link's convex pieces, in the link's frame, rounded by `radius_m` so
/// that it contains every piece as the checks model it (a coarsened piece's rounding
/// included): its distance from anything is a lower bound on every piece's.
#[derive(Debug, Clone)]
struct LinkHull {
    hull: Arc<Hull>,
    radius_m: f64,
}

impl LinkHull {
    /// The hull of `shapes` (one link's, or one body's), `None` unless they are several and
    /// every one is a convex piece (a single piece is its own hull: it would be queried twice).
    fn of<'s>(shapes: impl IntoIterator<Item = &'s Posable>) -> Option<LinkHull> {
        let mut points = Vec::new();
        let mut rounding = 0.0f64;
        let mut count = 0;
        for s in shapes {
            count += 1;
            let Shape::Convex { piece, .. } = &s.primitive else {
                return None;
            };
            points.extend_from_slice(&piece.points);
            rounding = rounding.max(s.radius_m);
        }
        if count < 2 {
            return None;
        }
        let (hp, ht) = parry3d_f64::transformation::try_convex_hull(&points).ok()?;
        let (hull, radius_m) = Hull::coarse(&hp, &ht);
        Some(LinkHull {
            hull: Arc::new(hull),
            radius_m: radius_m + rounding,
        })
    }
}

/// The links of one frame — one rigid body — when several of them have shapes (a gripper's
/// base, knuckles, fingers and tips, all fixed to the flange): a sphere holding them all and
/// the hull of all their convex pieces (`LinkHull`). One query of the hull bounds every
/// link of the body from below, where a query link by link costs a sphere test, a hull and
/// pieces for each ([`ArmShapes::body_clearance_posed`]).
#[derive(Debug, Clone)]
struct BodyBound {
    frame: usize,
    /// Centre (in the frame) and radius of a sphere holding every link's sphere.
    centre: Point3<f64>,
    radius_m: f64,
    hull: LinkHull,
}

/// A body's hull answers for its links only this far (m) beyond where they must be exact:
/// nearer, a hull's lower bound (a gripper's hull spans the gap between its fingers) would
/// leave too little to certify the motion near a contact, a grasp's.
const BODY_BAND_M: f64 = 0.01;

/// What one body's bound gave in one whole-arm query ([`ArmShapes::body_clearance_posed`]).
#[derive(Debug, Clone, Copy, PartialEq)]
enum BodyAnswer {
    /// Not asked yet.
    Unknown,
    /// Every link of the body is at least this clear (a lower bound, at least the query's
    /// `exact_below_m`), nearest this.
    Clear(f64, Nearest),
    /// Something is nearer than `exact_below_m` to the hull: the links answer one by one.
    Near,
}

/// One whole-arm query link by link: the arm posed by `frames`, the scene at `t_s`, the cap
/// every link's clearance starts at, and what each body's bound gave (by frame).
struct BodyQuery<'a> {
    frames: &'a [Isometry3<f64>],
    scene: &'a Scene,
    t_s: f64,
    cap_m: f64,
    /// Below this (m), a link's clearance need not be exact, only below it: the caller
    /// refuses the pose (`f64::NEG_INFINITY`: exact everywhere).
    refuse_below_m: f64,
    answers: [BodyAnswer; super::MAX_FRAMES],
}

impl<'a> BodyQuery<'a> {
    fn new(frames: &'a [Isometry3<f64>], scene: &'a Scene, t_s: f64, cap_m: f64) -> Self {
        Self {
            frames,
            scene,
            t_s,
            cap_m,
            refuse_below_m: f64::NEG_INFINITY,
            answers: [BodyAnswer::Unknown; super::MAX_FRAMES],
        }
    }
}

/// One link's query against the obstacles: its shapes, its frame's pose, its bounding sphere
/// posed, its hull (of several pieces) and where its clearance must be exact.
struct LinkQuery<'a> {
    range: &'a std::ops::Range<usize>,
    frame: &'a Isometry3<f64>,
    centre: Point3<f64>,
    sphere_radius: f64,
    hull: Option<&'a LinkHull>,
    exact_below_m: f64,
    /// [`BodyQuery`]'s: below it, not exact.
    refuse_below_m: f64,
}

/// The arm's collision shapes, built once per robot.
#[derive(Debug, Clone, Default)]
pub struct ArmShapes {
    shapes: Vec<Posable>,
    /// For each link, the range of its shapes in `shapes`.
    by_link: Vec<std::ops::Range<usize>>,
    /// For each link, a sphere in its frame holding all its shapes (centre, radius; a zero
    /// sphere for a link without shapes): one test skips every shape of the link.
    link_spheres: Vec<(Point3<f64>, f64)>,
    /// For each link made only of convex pieces, the hull of all of them and its rounding
    /// (every piece's checked shape lies within that radius of the hull): one query bounds
    /// every piece of the link from below — a gripper finger's thirteen pieces, a decomposed
    /// forearm's five (`LinkHull`).
    link_hulls: Vec<Option<LinkHull>>,
    /// The bodies of several links with shapes (`BodyBound`), and each link's body among them.
    bodies: Vec<BodyBound>,
    body_of_link: Vec<Option<usize>>,
    /// Frames at or below this index keep their height: exempt from the floor check
    /// ([`Robot::floor_level_frame`]).
    floor_level_frame: usize,
}

impl PartialEq for ArmShapes {
    fn eq(&self, other: &Self) -> bool {
        self.by_link == other.by_link
            && self.floor_level_frame == other.floor_level_frame
            && self.shapes.len() == other.shapes.len()
            && self
                .shapes
                .iter()
                .zip(&other.shapes)
                .all(|(a, b)| a.link == b.link && a.frame == b.frame && a.primitive == b.primitive)
    }
}

/// Self-clearances at or above this (m) may be reported as a lower bound instead of exactly
/// ([`ArmShapes::self_clearance`]).
pub const SELF_EXACT_M: f64 = 0.02;

/// Reach of the signed-distance queries (m): beyond it, a distance is reported as this.
pub const PREDICTION_M: f64 = 1e3;

impl ArmShapes {
    /// The robot's shapes, as built when it loaded (a cheap clone: the shapes are shared).
    pub fn new(robot: &Robot) -> Self {
        (*robot.collision).clone()
    }

    /// These shapes with no floor: no link is kept above z = 0 (a MoveIt planning scene has
    /// no implicit floor; its objects are the world).
    pub fn without_floor(&self) -> Self {
        Self {
            floor_level_frame: usize::MAX,
            ..self.clone()
        }
    }

    /// Builds the posable shapes of `robot`'s links.
    pub fn build(robot: &Robot) -> Self {
        let mut shapes = Vec::new();
        let mut by_link = Vec::new();
        for (l, link) in robot.links.iter().enumerate() {
            let first = shapes.len();
            for s in &link.shapes {
                let (core, radius_m) = match s {
                    Shape::Capsule { a, b, radius_m } => (Core::Segment(*a, *b), *radius_m),
                    Shape::Cylinder { a, b, radius_m } => (
                        Core::Cylinder(Cylinder {
                            a: *a,
                            b: *b,
                            radius_m: *radius_m,
                        }),
                        0.0,
                    ),
                    Shape::Sphere { center, radius_m } => (Core::Point(*center), *radius_m),
                    Shape::Convex { piece, .. } => {
                        let (hull, radius_m) = Hull::coarse(&piece.points, &piece.triangles);
                        (Core::Hull(Arc::new(hull)), radius_m)
                    }
                };
                let (bound_a, bound_b, bound_radius_m) = s.bounding_capsule();
                // A coarsened hull's rounding may reach past the piece by up to its radius.
                let bound_radius_m = bound_radius_m
                    + match core {
                        Core::Hull(_) => radius_m,
                        _ => 0.0,
                    };
                shapes.push(Posable {
                    link: l,
                    frame: link.frame,
                    core,
                    radius_m,
                    primitive: s.clone(),
                    bound_a,
                    bound_b,
                    bound_radius_m,
                    bounded: matches!(s, Shape::Convex { .. } | Shape::Cylinder { .. }),
                });
            }
            by_link.push(first..shapes.len());
        }
        let link_spheres: Vec<(Point3<f64>, f64)> = by_link
            .iter()
            .map(|range| {
                let pieces = &shapes[range.clone()];
                if pieces.is_empty() {
                    return (Point3::origin(), 0.0);
                }
                let sum = pieces.iter().fold(Vector3::zeros(), |s, p| {
                    s + p.bound_a.coords + p.bound_b.coords
                });
                let centre = Point3::from(sum / (2 * pieces.len()) as f64);
                let radius = pieces
                    .iter()
                    .map(|p| {
                        (p.bound_a - centre).norm().max((p.bound_b - centre).norm())
                            + p.bound_radius_m
                    })
                    .fold(0.0, f64::max);
                (centre, radius)
            })
            .collect();
        let link_hulls = by_link
            .iter()
            .map(|range| LinkHull::of(shapes[range.clone()].iter()))
            .collect();
        let (bodies, body_of_link) = Self::bodies(&shapes, &by_link, &link_spheres);
        Self {
            shapes,
            by_link,
            link_spheres,
            link_hulls,
            bodies,
            body_of_link,
            floor_level_frame: robot.floor_level_frame(),
        }
    }

    /// The bodies of several links with shapes, all of convex pieces (`BodyBound`), and
    /// each link's body.
    fn bodies(
        shapes: &[Posable],
        by_link: &[std::ops::Range<usize>],
        link_spheres: &[(Point3<f64>, f64)],
    ) -> (Vec<BodyBound>, Vec<Option<usize>>) {
        let mut bodies = Vec::new();
        let mut body_of_link = vec![None; by_link.len()];
        let mut frames: Vec<usize> = shapes.iter().map(|s| s.frame).collect();
        frames.sort_unstable();
        frames.dedup();
        for frame in frames {
            let links: Vec<usize> = (0..by_link.len())
                .filter(|&l| {
                    shapes
                        .get(by_link[l].start)
                        .is_some_and(|s| s.frame == frame)
                })
                .collect();
            if links.len() < 2 {
                continue;
            }
            let pieces = links
                .iter()
                .flat_map(|&l| shapes[by_link[l].clone()].iter());
            let Some(hull) = LinkHull::of(pieces) else {
                continue;
            };
            let centre = Point3::from(
                links
                    .iter()
                    .fold(Vector3::zeros(), |s, &l| s + link_spheres[l].0.coords)
                    / links.len() as f64,
            );
            let radius_m = links
                .iter()
                .map(|&l| (link_spheres[l].0 - centre).norm() + link_spheres[l].1)
                .fold(0.0, f64::max);
            for &l in &links {
                body_of_link[l] = Some(bodies.len());
            }
            bodies.push(BodyBound {
                frame,
                centre,
                radius_m,
                hull,
            });
        }
        (bodies, body_of_link)
    }

    /// A lower bound on the clearance of every link of `body` (posed by `frames`) from the
    /// scene's obstacles at `t_s` and the floor, capped at `cap_m`, if it is at least
    /// `exact_below_m`: the body's sphere, then its hull, against each obstacle within reach.
    /// [`BodyAnswer::Near`] as soon as one is nearer than that (below `refuse_below_m`, the
    /// hull's depth in an obstacle is not worked out).
    #[allow(clippy::too_many_arguments)]
    fn body_clearance_posed(
        &self,
        body: &BodyBound,
        frames: &[Isometry3<f64>],
        scene: &Scene,
        t_s: f64,
        cap_m: f64,
        exact_below_m: f64,
        refuse_below_m: f64,
    ) -> BodyAnswer {
        let frame = &frames[body.frame];
        let centre = frame * body.centre;
        let mut best = (cap_m, Nearest::Floor);
        let mut near = false;
        if body.frame > self.floor_level_frame {
            let down = frame.rotation.inverse() * -Vector3::z();
            let z = (frame * body.hull.hull.local_support_point(&down)).z - body.hull.radius_m;
            if z < exact_below_m {
                return BodyAnswer::Near;
            }
            best.0 = best.0.min(z);
        }
        let hull = Posed::Hull(&body.hull.hull, *frame);
        let visit = |j: usize, best: &mut (f64, Nearest), near: &mut bool| {
            let o = &scene.obstacles[j];
            let c = o.center_at(t_s);
            let reach = best.0 + body.radius_m + o.radius_m;
            if centre_to_obstacle(&centre, o, c, reach) >= reach {
                return;
            }
            let limit = best.0 + body.hull.radius_m + o.radius_m;
            let floor = refuse_below_m + body.hull.radius_m + o.radius_m;
            let d = obstacle_distance_below(hull, &o.core, c, limit, floor)
                - body.hull.radius_m
                - o.radius_m;
            if d < exact_below_m {
                *near = true;
            } else if d < best.0 {
                *best = (d, Nearest::Obstacle(j));
            }
        };
        match scene.obstacles.tree() {
            Some(tree) => tree.visit(&centre, best.0 + body.radius_m, |j| {
                if !near {
                    visit(j, &mut best, &mut near);
                }
                if near {
                    f64::NEG_INFINITY
                } else {
                    best.0 + body.radius_m
                }
            }),
            None => {
                for j in 0..scene.obstacles.len() {
                    visit(j, &mut best, &mut near);
                    if near {
                        break;
                    }
                }
            }
        }
        if near {
            BodyAnswer::Near
        } else {
            BodyAnswer::Clear(best.0, best.1)
        }
    }

    /// Link `l`'s clearance in `query` into `entry`, which starts at the query's cap: its
    /// body's bound where that answers (asked once per body and query; not when everything
    /// must be exact, `exact_below_m` infinite), else the link's own query
    /// ([`ArmShapes::link_clearance_posed`]); exact below `exact_below_m`.
    fn link_entry(
        &self,
        query: &mut BodyQuery<'_>,
        l: usize,
        exact_below_m: f64,
        entry: &mut ArmClearance,
    ) {
        let BodyQuery {
            frames,
            scene,
            t_s,
            cap_m,
            refuse_below_m,
            ..
        } = *query;
        *entry = ArmClearance {
            distance_m: cap_m,
            link: l,
            nearest: Nearest::Floor,
        };
        let body = self.body_of_link.get(l).copied().flatten();
        if let (Some(body), true) = (body.map(|b| &self.bodies[b]), exact_below_m.is_finite())
            && let Some(answer) = query.answers.get_mut(body.frame)
        {
            if *answer == BodyAnswer::Unknown {
                let exact_below_m = exact_below_m + BODY_BAND_M;
                *answer = self.body_clearance_posed(
                    body,
                    frames,
                    scene,
                    t_s,
                    cap_m,
                    exact_below_m,
                    refuse_below_m,
                );
            }
            if let BodyAnswer::Clear(d, nearest) = *answer {
                entry.distance_m = d.min(cap_m);
                entry.nearest = nearest;
                return;
            }
        }
        self.link_clearance_posed(l, frames, scene, t_s, entry, exact_below_m, refuse_below_m);
    }

    /// Link `l`'s bounding sphere in its frame (centre, radius): it holds all the link's
    /// shapes. `None` for a link without shapes.
    pub fn link_sphere(&self, l: usize) -> Option<(Point3<f64>, f64)> {
        self.by_link
            .get(l)
            .filter(|r| !r.is_empty())
            .and_then(|_| self.link_spheres.get(l).copied())
    }

    /// A per-link buffer for [`ArmShapes::clearances`].
    pub fn scratch(robot: &Robot) -> Vec<ArmClearance> {
        vec![
            ArmClearance {
                distance_m: PREDICTION_M,
                link: 0,
                nearest: Nearest::Floor,
            };
            robot.links.len()
        ]
    }

    /// Minimum clearance of every link at joint positions `q`, obstacles at time `t_s`, into
    /// `per_link` (one entry per link; links without shapes get `PREDICTION_M`). Returns the
    /// overall minimum. Allocation-free.
    pub fn clearances(
        &self,
        robot: &Robot,
        q: &Joints,
        scene: &Scene,
        t_s: f64,
        per_link: &mut [ArmClearance],
    ) -> ArmClearance {
        self.nearest(robot, q, scene, t_s, per_link, false, PREDICTION_M)
    }

    /// [`ArmShapes::clearances`] capped at `cap_m`: each link's clearance exactly where it is
    /// below `cap_m`, else `cap_m` (a lower bound). Obstacles whose bound keeps a link beyond
    /// the cap are never measured exactly, which is most of them in a cluttered cell: the
    /// joint-space planner's pose checks need no more ([`crate::motion`]). Allocation-free.
    pub fn clearances_capped(
        &self,
        robot: &Robot,
        q: &Joints,
        scene: &Scene,
        cap_m: f64,
        per_link: &mut [ArmClearance],
    ) -> ArmClearance {
        self.nearest(robot, q, scene, 0.0, per_link, false, cap_m)
    }

    /// The smallest clearance of the whole arm at `q` (obstacles at `t_s`, and the floor) —
    /// [`ArmShapes::clearances`]' minimum without the per-link table. Allocation-free.
    pub fn min_clearance(&self, robot: &Robot, q: &Joints, scene: &Scene, t_s: f64) -> f64 {
        self.min_clearance_capped(robot, q, scene, t_s, PREDICTION_M)
    }

    /// [`ArmShapes::min_clearance`], or `cap_m` where it is more: what cannot come nearer than
    /// `cap_m` is skipped by its bounds, so a question "is the arm at least this clear?" costs
    /// only the queries near that answer.
    pub fn min_clearance_capped(
        &self,
        robot: &Robot,
        q: &Joints,
        scene: &Scene,
        t_s: f64,
        cap_m: f64,
    ) -> f64 {
        let mut one = [ArmClearance {
            distance_m: cap_m,
            link: 0,
            nearest: Nearest::Floor,
        }];
        self.nearest(robot, q, scene, t_s, &mut one, true, cap_m)
            .distance_m
    }

    /// [`ArmShapes::clearances`] into `per_link`, or, `single`, into its first entry for
    /// every link (the overall minimum only; the bounding-capsule skip then uses it); what is
    /// beyond `cap_m` reported as `cap_m`.
    #[allow(clippy::too_many_arguments)]
    fn nearest(
        &self,
        robot: &Robot,
        q: &Joints,
        scene: &Scene,
        t_s: f64,
        per_link: &mut [ArmClearance],
        single: bool,
        cap_m: f64,
    ) -> ArmClearance {
        let mut frames = [Isometry3::identity(); super::MAX_FRAMES];
        let n = robot.frame_count().min(frames.len());
        robot.frames(q, &mut frames[..n]);
        self.nearest_posed(&frames[..n], scene, t_s, per_link, single, cap_m)
    }

    /// [`ArmShapes::clearances`] of the arm posed by `frames` ([`Robot::frames`] of the
    /// configuration): for a caller that also needs the frames for something else (the self
    /// check of the same pose), so they are worked out once. Allocation-free.
    pub fn clearances_posed(
        &self,
        frames: &[Isometry3<f64>],
        scene: &Scene,
        t_s: f64,
        per_link: &mut [ArmClearance],
    ) -> ArmClearance {
        self.nearest_posed(frames, scene, t_s, per_link, false, PREDICTION_M)
    }

    /// [`ArmShapes::clearances_posed`] capped at `cap_m`, except that the least clearance
    /// returned is exact; the per-link entries are lower bounds, exact below the least found
    /// before them (a link at or above it is not the least, so its hull's distance, or its
    /// body's, may stand for it: `LinkHull`, `BodyBound`). When every link is beyond the
    /// cap, the least is found by a second query that skips whatever cannot be nearer than
    /// the nearest found so far. For a check that certifies with the per-link bounds and
    /// reports the least clearance: far obstacles are not measured link by link.
    pub fn clearances_posed_capped(
        &self,
        frames: &[Isometry3<f64>],
        scene: &Scene,
        t_s: f64,
        per_link: &mut [ArmClearance],
        cap_m: f64,
    ) -> ArmClearance {
        crate::preempt::point();
        let mut least = ArmClearance {
            distance_m: cap_m,
            link: 0,
            nearest: Nearest::Floor,
        };
        let mut posed = BodyQuery::new(frames, scene, t_s, cap_m);
        for (l, entry) in per_link.iter_mut().enumerate().take(self.by_link.len()) {
            // Exact below the least so far: a link at or above it is not the least.
            let exact_below_m = least.distance_m;
            self.link_entry(&mut posed, l, exact_below_m, entry);
            if entry.distance_m < least.distance_m {
                least = *entry;
            }
        }
        if least.distance_m < cap_m {
            return least;
        }
        let mut best = ArmClearance {
            distance_m: PREDICTION_M,
            link: 0,
            nearest: Nearest::Floor,
        };
        for l in 0..self.by_link.len() {
            let mut entry = ArmClearance {
                distance_m: best.distance_m,
                link: l,
                nearest: Nearest::Floor,
            };
            let exact = f64::INFINITY;
            self.link_clearance_posed(l, frames, scene, t_s, &mut entry, exact, f64::NEG_INFINITY);
            if entry.distance_m < best.distance_m {
                best = entry;
            }
        }
        best
    }

    /// [`ArmShapes::clearances_posed`] for the links `query` marks only (the others' entries
    /// are left as they are), each capped at `cap_m`: the least of those, `None` when none is
    /// marked. Each is exact below `exact_below_m` and a lower bound at or above it (a link's
    /// pieces bounded by their hull: [`ArmShapes::clearances_capped_unless`]); below
    /// `refuse_below_m`, only below it (the caller refuses the pose: how deep a link reaches
    /// into an obstacle is not worked out).
    #[allow(clippy::too_many_arguments)]
    pub fn clearances_posed_of(
        &self,
        frames: &[Isometry3<f64>],
        scene: &Scene,
        t_s: f64,
        per_link: &mut [ArmClearance],
        query: &[bool],
        cap_m: f64,
        exact_below_m: f64,
        refuse_below_m: f64,
    ) -> Option<ArmClearance> {
        crate::preempt::point();
        let mut least: Option<ArmClearance> = None;
        let mut posed = BodyQuery::new(frames, scene, t_s, cap_m);
        posed.refuse_below_m = refuse_below_m;
        for (l, (entry, _)) in per_link
            .iter_mut()
            .zip(query)
            .enumerate()
            .filter(|(_, (_, q))| **q)
        {
            self.link_entry(&mut posed, l, exact_below_m, entry);
            if least.is_none_or(|c| entry.distance_m < c.distance_m) {
                least = Some(*entry);
            }
        }
        least
    }

    /// [`ArmShapes::clearances_capped`] of the arm posed by `frames`, or, as soon as one link
    /// is found nearer than `refuse_below_m`, `Err` with that link: a pose that will be refused
    /// costs only the queries up to its first offending link. The links are taken from
    /// `first` on (cyclically): the link that refused the last pose is the likeliest to refuse
    /// the next. `per_link` holds every link's capped clearance when the result is `Ok`:
    /// exact below `exact_below_m` (at least `refuse_below_m`, so that the refusal is exact),
    /// and at or above it a lower bound — a link of several convex pieces is then bounded by
    /// the hull of all of them, one query instead of one per piece (a check that only
    /// certifies with the clearances needs no more).
    #[allow(clippy::too_many_arguments)]
    pub fn clearances_capped_unless(
        &self,
        frames: &[Isometry3<f64>],
        scene: &Scene,
        cap_m: f64,
        refuse_below_m: f64,
        exact_below_m: f64,
        first: usize,
        per_link: &mut [ArmClearance],
    ) -> Result<ArmClearance, usize> {
        crate::preempt::point();
        let exact_below_m = exact_below_m.max(refuse_below_m);
        let n = self.by_link.len().min(per_link.len());
        let mut least = ArmClearance {
            distance_m: cap_m,
            link: 0,
            nearest: Nearest::Floor,
        };
        let mut posed = BodyQuery::new(frames, scene, 0.0, cap_m);
        posed.refuse_below_m = refuse_below_m;
        for k in 0..n {
            let l = (first + k) % n;
            let entry = &mut per_link[l];
            self.link_entry(&mut posed, l, exact_below_m, entry);
            if entry.distance_m < refuse_below_m {
                return Err(l);
            }
            if entry.distance_m < least.distance_m {
                least = *entry;
            }
        }
        Ok(least)
    }

    /// [`ArmShapes::nearest`] of the arm posed by `frames`: every entry starts at `cap_m`.
    fn nearest_posed(
        &self,
        frames: &[Isometry3<f64>],
        scene: &Scene,
        t_s: f64,
        per_link: &mut [ArmClearance],
        single: bool,
        cap_m: f64,
    ) -> ArmClearance {
        // Every whole-arm check is a preemption point of heavy server work (a thread-local
        // read elsewhere; `crate::preempt`).
        crate::preempt::point();
        for (l, c) in per_link.iter_mut().enumerate() {
            *c = ArmClearance {
                distance_m: cap_m,
                link: l,
                nearest: Nearest::Floor,
            };
        }
        // Link by link: the link's bounding sphere first, then its shapes, for each obstacle
        // (a gripper's finger is fifteen convex pieces, and most obstacles are nowhere near it).
        for l in 0..self.by_link.len() {
            let entry = &mut per_link[if single { 0 } else { l }];
            let exact = f64::INFINITY;
            self.link_clearance_posed(l, frames, scene, t_s, entry, exact, f64::NEG_INFINITY);
        }
        per_link
            .iter()
            .copied()
            .min_by(|a, b| a.distance_m.total_cmp(&b.distance_m))
            .unwrap_or(ArmClearance {
                distance_m: PREDICTION_M,
                link: 0,
                nearest: Nearest::Floor,
            })
    }

    /// Link `l`'s clearance (posed by `frames`) from the scene's obstacles and the floor at
    /// `t_s`, lowered into `entry` where nearer (`entry` starts at the cap the caller sets):
    /// the link's bounding sphere first, then the hull of its pieces, then its shapes, for each
    /// obstacle (a gripper's finger is thirteen convex pieces, and most obstacles are nowhere
    /// near it). Exact where below `exact_below_m`; at or above it, the entry may be the
    /// link hull's distance, a lower bound (`f64::INFINITY`: exact everywhere below the cap);
    /// below `refuse_below_m` (where the caller refuses the pose), only below it
    /// (`f64::NEG_INFINITY`: exact however deep).
    #[allow(clippy::too_many_arguments)]
    fn link_clearance_posed(
        &self,
        l: usize,
        frames: &[Isometry3<f64>],
        scene: &Scene,
        t_s: f64,
        entry: &mut ArmClearance,
        exact_below_m: f64,
        refuse_below_m: f64,
    ) {
        let range = &self.by_link[l];
        let Some(first) = self.shapes.get(range.start) else {
            return;
        };
        let frame = &frames[first.frame];
        let (sphere_centre, sphere_radius) = self.link_spheres[l];
        let link = LinkQuery {
            range,
            frame,
            centre: frame * sphere_centre,
            sphere_radius,
            hull: self.link_hulls.get(l).and_then(Option::as_ref),
            exact_below_m,
            refuse_below_m,
        };
        // The broad phase where the scene has one (many obstacles), else the list; the
        // tree visits a superset of what the list's first test keeps, so the result is the
        // list's (on an exact tie of two obstacles, the one reported may differ).
        match scene.obstacles.tree() {
            Some(tree) => tree.visit(&link.centre, entry.distance_m + sphere_radius, |j| {
                let o = &scene.obstacles[j];
                self.link_obstacle(&link, j, o, t_s, entry);
                entry.distance_m + sphere_radius
            }),
            None => {
                for (j, o) in scene.obstacles.iter().enumerate() {
                    self.link_obstacle(&link, j, o, t_s, entry);
                }
            }
        }
        if first.frame > self.floor_level_frame {
            for s in &self.shapes[range.clone()] {
                let d = s.core.lowest_z(frame) - s.radius_m;
                if d < entry.distance_m {
                    entry.distance_m = d;
                    entry.nearest = Nearest::Floor;
                }
            }
        }
    }

    /// The clearance of `link`'s shapes from obstacle `j` (`o`) at `t_s`, lowered into `entry`
    /// where nearer: the link's sphere first, then the hull of its pieces (which may answer
    /// at or above `link.exact_below_m`), then each shape's bounding capsule, then the exact
    /// query.
    #[inline]
    fn link_obstacle(
        &self,
        link: &LinkQuery<'_>,
        j: usize,
        o: &crate::geometry::Obstacle,
        t_s: f64,
        entry: &mut ArmClearance,
    ) {
        let LinkQuery {
            range,
            frame,
            centre,
            sphere_radius,
            ..
        } = *link;
        let c = o.center_at(t_s);
        let reach = entry.distance_m + sphere_radius + o.radius_m;
        if centre_to_obstacle(&centre, o, c, reach) >= reach {
            return;
        }
        if let Some(h) = link.hull {
            let limit = entry.distance_m + h.radius_m + o.radius_m;
            let hull = Posed::Hull(&h.hull, *frame);
            let floor = link.refuse_below_m + h.radius_m + o.radius_m;
            let d =
                obstacle_distance_below(hull, &o.core, c, limit, floor) - h.radius_m - o.radius_m;
            if d >= entry.distance_m {
                return;
            }
            if d >= link.exact_below_m {
                entry.distance_m = d;
                entry.nearest = Nearest::Obstacle(j);
                return;
            }
        }
        for s in &self.shapes[range.clone()] {
            let posed = s.core.posed(frame);
            // The bounding capsule (hulls and cylinders: for a capsule or a sphere it
            // is the exact query) and the obstacle's core — a solid's bounding sphere, then
            // the slab test along its axes (a table's thin top is far from most links
            // that its sphere holds): skip what cannot be nearer.
            // A sphere's distance to a cylinder is as cheap as to its capsule.
            let point_to_cylinder =
                matches!((&s.core, &o.core), (Core::Cylinder(_), ObstacleCore::Point));
            if s.bounded && !point_to_cylinder {
                let (bound_a, bound_b) = (frame * s.bound_a, frame * s.bound_b);
                let lower = match &o.core {
                    ObstacleCore::Point => point_segment_distance(&c, &bound_a, &bound_b),
                    ObstacleCore::Segment(axis) => {
                        segment_segment_distance(&bound_a, &bound_b, &c, &(c + axis))
                    }
                    ObstacleCore::Solid(solid) => {
                        let (offset, r) = solid.bounding_sphere();
                        let sphere = point_segment_distance(&(c + offset), &bound_a, &bound_b) - r;
                        if sphere - s.bound_radius_m - o.radius_m >= entry.distance_m {
                            sphere
                        } else {
                            sphere.max(solid.segment_distance_lower(&c, &bound_a, &bound_b))
                        }
                    }
                };
                if lower - s.bound_radius_m - o.radius_m >= entry.distance_m {
                    continue;
                }
            }
            let limit = entry.distance_m + s.radius_m + o.radius_m;
            let floor = link.refuse_below_m + s.radius_m + o.radius_m;
            let d =
                obstacle_distance_below(posed, &o.core, c, limit, floor) - s.radius_m - o.radius_m;
            if d < entry.distance_m {
                entry.distance_m = d;
                entry.nearest = Nearest::Obstacle(j);
            }
        }
    }

    /// The smallest distance between the link pairs `robot.self_collision` checks, at joint
    /// positions `q` (`None` when no pair is checked): exact below [`SELF_EXACT_M`], else a
    /// lower bound of at least that (from bounding capsules; the continuous check only needs a
    /// lower bound). Allocation-free.
    pub fn self_clearance(&self, robot: &Robot, q: &Joints) -> Option<SelfClearance> {
        let mut frames = [Isometry3::identity(); super::MAX_FRAMES];
        let n = robot.frame_count().min(frames.len());
        robot.frames(q, &mut frames[..n]);
        let mut best: Option<SelfClearance> = None;
        for &(la, lb) in &robot.self_collision.checked {
            let cutoff = best.map_or(SELF_EXACT_M, |b| b.distance_m.min(SELF_EXACT_M));
            let d = self.pair_distance_below(&frames[..n], la, lb, cutoff);
            if best.is_none_or(|b| d < b.distance_m) {
                best = Some(SelfClearance {
                    distance_m: d,
                    link_a: la,
                    link_b: lb,
                });
            }
        }
        best
    }

    /// [`ArmShapes::self_clearance`] at `q`, or, where `anchor`'s clearance less the arm's
    /// travel bound from it to `q` is still at least `floor`, that lower bound (same pair).
    /// Otherwise it works it out and anchors there. `floor` is the least a caller may be
    /// given as a bound: above [`SELF_EXACT_M`] and above what it must keep, a bound decides
    /// as the exact value would (a step's poses are millimetres apart, and most of the arm
    /// is far from itself: most poses cost no query).
    pub fn self_clearance_near(
        &self,
        robot: &Robot,
        q: &Joints,
        anchor: &mut Option<SelfAnchor>,
        floor: f64,
    ) -> Option<SelfClearance> {
        if let Some(a) = anchor.as_ref().filter(|a| a.q.len() == q.len()) {
            let Some(c) = a.clearance else {
                // No pair is checked: none ever is.
                return None;
            };
            let bound = c.distance_m - robot.travel_bound_m(&a.q, q);
            if bound >= floor.max(SELF_EXACT_M) {
                return Some(SelfClearance {
                    distance_m: bound,
                    ..c
                });
            }
        }
        let clearance = self.self_clearance(robot, q);
        *anchor = Some(SelfAnchor { q: *q, clearance });
        clearance
    }

    /// A lower bound (m, at most `cap_m`; `-∞` where the hulls meet) on the distance between
    /// links `la` and `lb` over
    /// a set of relative poses of `lb` in `la`'s frame: every pose whose placement of each
    /// of `lb`'s pieces lies within `slack(c, r)` of the hull of that piece at the four
    /// `poses` (`c`, `r`: the piece's bounding sphere in `lb`'s frame). Each piece pair's
    /// bounding spheres first, then GJK between `la`'s piece and the hull of `lb`'s four
    /// ([`super::pair_cells`]).
    pub(crate) fn swept_pair_lower_m(
        &self,
        la: usize,
        lb: usize,
        poses: &[Isometry3<f64>; 4],
        slack: impl Fn(&Point3<f64>, f64) -> f64,
        cap_m: f64,
    ) -> f64 {
        let (Some(ra), Some(rb)) = (self.by_link.get(la), self.by_link.get(lb)) else {
            return cap_m;
        };
        let (Some(pa), Some(pb)) = (self.shapes.get(ra.clone()), self.shapes.get(rb.clone()))
        else {
            return cap_m;
        };
        let sphere = |s: &Posable| {
            (
                nalgebra::center(&s.bound_a, &s.bound_b),
                0.5 * (s.bound_b - s.bound_a).norm() + s.bound_radius_m,
            )
        };
        let mut best = cap_m;
        for b in pb {
            let (cb, rb) = sphere(b);
            let slack_m = slack(&cb, rb);
            let placed = poses.map(|p| p * cb);
            let mean =
                Point3::from(placed.iter().fold(Vector3::zeros(), |s, c| s + c.coords) / 4.0);
            let spread = placed.iter().map(|c| (c - mean).norm()).fold(0.0, f64::max);
            let corners = Corners {
                core: &b.core,
                poses,
            };
            for a in pa {
                let (ca, r_a) = sphere(a);
                if (ca - mean).norm() - r_a - rb - spread - slack_m >= best {
                    continue;
                }
                let widen = a.radius_m + b.radius_m + slack_m + GJK_SLACK_M;
                let Some(d) = separation_below(&CoreSupport(&a.core), &corners, best + widen)
                else {
                    // The hulls meet: no bound (the depth of the motion's overlap is unknown).
                    return f64::NEG_INFINITY;
                };
                best = best.min(d - widen);
            }
        }
        best
    }

    /// The signed distance between links `la` and `lb` posed by `frames`.
    pub fn pair_distance(&self, frames: &[Isometry3<f64>], la: usize, lb: usize) -> f64 {
        self.pair_distance_below(frames, la, lb, PREDICTION_M)
    }

    /// [`ArmShapes::pair_distance`] where it is below `cutoff`; otherwise some value of at
    /// least `cutoff` (shape pairs whose bounding spheres are `cutoff` or more apart are not
    /// queried exactly).
    pub fn pair_distance_below(
        &self,
        frames: &[Isometry3<f64>],
        la: usize,
        lb: usize,
        cutoff: f64,
    ) -> f64 {
        let (Some(ra), Some(rb)) = (self.by_link.get(la), self.by_link.get(lb)) else {
            return PREDICTION_M;
        };
        let (Some(first_a), Some(first_b)) = (self.shapes.get(ra.start), self.shapes.get(rb.start))
        else {
            return PREDICTION_M;
        };
        // Links of several pieces (a gripper's finger, a decomposed forearm): the links'
        // bounding spheres, then each piece against the other link's sphere, bound every pair
        // of pieces at once — most are nowhere near each other. (A pair of few shapes keeps
        // the pieces' tighter capsule bounds: the self anchors live on them.)
        let many = ra.len() * rb.len() >= 4;
        let (centre_b, radius_b) = {
            let (c, r) = self.link_spheres[lb];
            (frames[first_b.frame] * c, r)
        };
        if many {
            let (c, r) = self.link_spheres[la];
            let lower = (frames[first_a.frame] * c - centre_b).norm() - r - radius_b;
            if lower >= cutoff {
                return lower.min(PREDICTION_M);
            }
        }
        let mut best = PREDICTION_M;
        for a in &self.shapes[ra.clone()] {
            let (a0, a1) = (frames[a.frame] * a.bound_a, frames[a.frame] * a.bound_b);
            if many {
                let lower =
                    point_segment_distance(&centre_b, &a0, &a1) - a.bound_radius_m - radius_b;
                if lower >= best.min(cutoff) {
                    best = best.min(lower.max(cutoff));
                    continue;
                }
            }
            let a_posed = a.core.posed(&frames[a.frame]);
            for b in &self.shapes[rb.clone()] {
                if a.bounded || b.bounded {
                    let (b0, b1) = (frames[b.frame] * b.bound_a, frames[b.frame] * b.bound_b);
                    let mut lower = segment_segment_distance(&a0, &a1, &b0, &b1)
                        - a.bound_radius_m
                        - b.bound_radius_m;
                    // Two cylinders end to end: their caps' planes bound them apart where the
                    // capsules' domes do not.
                    if let (Core::Cylinder(ca), Core::Cylinder(cb)) = (&a.core, &b.core)
                        && lower < best.min(cutoff)
                    {
                        let pa = ca.posed(&frames[a.frame]);
                        lower = lower.max(pa.cap_plane_bound(&cb.posed(&frames[b.frame])));
                    }
                    if lower >= best.min(cutoff) {
                        best = best.min(lower.max(cutoff));
                        continue;
                    }
                }
                // Only what could lower the least (or come under the cutoff) is worked out
                // exactly.
                let radii = a.radius_m + b.radius_m;
                let d = core_distance_below(
                    a_posed,
                    b.core.posed(&frames[b.frame]),
                    best.min(cutoff) + radii,
                ) - radii;
                best = best.min(d);
            }
        }
        best
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::geometry::{Obstacle, Workspace};
    use nalgebra::Vector3;

    /// A scene around the bundled arm (also for the arm module's tests).
    pub(crate) fn scene(obstacles: Vec<Obstacle>) -> Scene {
        Scene {
            workspace: Workspace::new(Point3::new(-1.0, -1.0, 0.0), Point3::new(1.0, 1.0, 1.5)),
            obstacles: obstacles.into(),
        }
    }

    /// A point drawn uniformly in the box `lo`–`hi`.
    fn point_in(rng: &mut rand_chacha::ChaCha8Rng, lo: [f64; 3], hi: [f64; 3]) -> Point3<f64> {
        use rand::Rng;
        Point3::new(
            rng.random_range(lo[0]..hi[0]),
            rng.random_range(lo[1]..hi[1]),
            rng.random_range(lo[2]..hi[2]),
        )
    }

    /// `count` spheres of 20–80 mm drawn around the bundled arm.
    fn random_spheres(rng: &mut rand_chacha::ChaCha8Rng, count: usize) -> Scene {
        use rand::Rng;
        scene(
            (0..count)
                .map(|_| {
                    let c = point_in(rng, [-0.6, -0.6, 0.05], [0.6, 0.6, 0.9]);
                    Obstacle::fixed(c, rng.random_range(0.02..0.08))
                })
                .collect(),
        )
    }

    #[test]
    fn a_cell_of_hundreds_of_shapes_is_checked_through_its_tree_as_each_alone_would_be() {
        use crate::geometry::{Motion, Solid};
        use rand::{Rng, SeedableRng};
        let r = Robot::bundled().expect("loads");
        let shapes = ArmShapes::new(&r);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        // Boxes, cylinders, spheres and capsules all over the arm's space, one of them moving.
        let obstacles: Vec<Obstacle> = (0..300)
            .map(|k| {
                let c = point_in(&mut rng, [-0.9, -0.9, 0.05], [0.9, 0.9, 1.2]);
                match k % 4 {
                    0 => Obstacle::solid(
                        Solid::cuboid(
                            nalgebra::Vector3::new(0.04, 0.06, 0.02),
                            nalgebra::UnitQuaternion::identity(),
                        ),
                        Motion::Static { center: c },
                    ),
                    1 => Obstacle::fixed(c, rng.random_range(0.005..0.03)),
                    2 => Obstacle::capsule(
                        0.01,
                        nalgebra::Vector3::new(0.0, 0.05, 0.02),
                        Motion::Static { center: c },
                    ),
                    _ if k == 3 => Obstacle::sphere(
                        0.02,
                        Motion::ConstantVelocity {
                            start: c,
                            velocity_m_s: nalgebra::Vector3::new(0.0, 0.1, 0.0),
                        },
                    ),
                    _ => Obstacle::fixed(c, 0.01),
                }
            })
            .collect();
        let all = scene(obstacles.clone());
        assert!(all.obstacles.tree().is_some(), "a tree from this many");
        let mut per_link = ArmShapes::scratch(&r);
        let mut alone = ArmShapes::scratch(&r);
        for _ in 0..40 {
            let q = Joints::from_fn(r.dof(), |j| {
                rng.random_range(r.joints[j].lower_rad..r.joints[j].upper_rad)
            });
            let t_s = rng.random_range(0.0..2.0);
            let got = shapes.clearances(&r, &q, &all, t_s, &mut per_link);
            // Each obstacle in a scene of its own (a list), the least per link.
            let mut want = vec![f64::INFINITY; per_link.len()];
            for o in &obstacles {
                shapes.clearances(&r, &q, &scene(vec![o.clone()]), t_s, &mut alone);
                for (w, a) in want.iter_mut().zip(&alone) {
                    *w = w.min(a.distance_m);
                }
            }
            for (l, (g, w)) in per_link.iter().zip(&want).enumerate() {
                assert!(
                    (g.distance_m - w).abs() < 1e-12,
                    "link {l}: {} vs {w}",
                    g.distance_m
                );
            }
            let least = want.iter().copied().fold(f64::INFINITY, f64::min);
            assert!((got.distance_m - least).abs() < 1e-12);
        }
    }

    /// A capped clearance is the exact one where that is below the cap and the cap above it,
    /// for caps around the answer (the question SDS's key nodes ask: "at least this clear?").
    #[test]
    fn a_capped_clearance_is_the_clearance_or_the_cap() {
        use rand::{Rng, SeedableRng};
        let r = Robot::bundled().expect("loads");
        let shapes = ArmShapes::new(&r);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let cell = random_spheres(&mut rng, 12);
        let (mut below, mut above) = (0, 0);
        for _ in 0..200 {
            let q = Joints::from_fn(r.dof(), |j| {
                rng.random_range(r.joints[j].lower_rad..r.joints[j].upper_rad)
            });
            let exact = shapes.min_clearance(&r, &q, &cell, 0.0);
            for cap in [exact - 0.01, exact - 1e-6, exact + 1e-6, exact + 0.05] {
                let got = shapes.min_clearance_capped(&r, &q, &cell, 0.0, cap);
                assert!(
                    (got - exact.min(cap)).abs() < 1e-12,
                    "cap {cap}: {got} vs {exact}"
                );
                if cap < exact {
                    below += 1;
                } else {
                    above += 1;
                }
            }
        }
        assert!(below > 0 && above > 0);
    }

    #[test]
    fn capped_link_tables_are_exact_below_the_cap_and_an_early_refusal_names_a_link_below() {
        use rand::{Rng, SeedableRng};
        let r = Robot::bundled().expect("loads");
        let shapes = ArmShapes::new(&r);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let cell = random_spheres(&mut rng, 4);
        let n = r.frame_count();
        let mut frames = vec![Isometry3::identity(); n];
        let (mut exact, mut capped) = (ArmShapes::scratch(&r), ArmShapes::scratch(&r));
        let (mut refused, mut kept, mut all_beyond) = (0, 0, 0);
        for _ in 0..300 {
            let q = Joints::from_fn(r.dof(), |j| {
                rng.random_range(r.joints[j].lower_rad..r.joints[j].upper_rad)
            });
            r.frames(&q, &mut frames);
            let least = shapes.clearances_posed(&frames, &cell, 0.0, &mut exact);
            let cap = least.distance_m.max(0.01) * rng.random_range(0.5..1.5);
            // The table: each link exact below the cap, the cap above; the least exact.
            let got = shapes.clearances_posed_capped(&frames, &cell, 0.0, &mut capped, cap);
            assert!((got.distance_m - least.distance_m).abs() < 1e-12);
            assert_eq!(got.link, least.link);
            if least.distance_m >= cap {
                all_beyond += 1;
            }
            for (c, e) in capped.iter().zip(&exact) {
                assert!((c.distance_m - e.distance_m.min(cap)).abs() < 1e-12);
            }
            // The early refusal: `Err` exactly when some link is below the threshold, and
            // then with a link that is; `Ok` with the capped table otherwise.
            let threshold = rng.random_range(-0.05..0.05);
            let first = rng.random_range(0..r.links.len());
            match shapes.clearances_capped_unless(
                &frames,
                &cell,
                cap,
                threshold,
                f64::INFINITY,
                first,
                &mut capped,
            ) {
                Err(l) => {
                    refused += 1;
                    assert!(exact[l].distance_m.min(cap) < threshold, "link {l}");
                }
                Ok(c) => {
                    kept += 1;
                    assert!(least.distance_m.min(cap) >= threshold);
                    assert!((c.distance_m - least.distance_m.min(cap)).abs() < 1e-12);
                    for (c, e) in capped.iter().zip(&exact) {
                        assert!((c.distance_m - e.distance_m.min(cap)).abs() < 1e-12);
                    }
                }
            }
        }
        assert!(
            refused > 0 && kept > 0 && all_beyond > 0,
            "{refused} {kept} {all_beyond}"
        );
    }

    /// On two vendors' robots (links of several convex pieces): a link's hull is a lower
    /// bound on every one of its pieces, so a table whose links may be answered by their hulls
    /// at or above `exact_below_m` is the exact table below it and a lower bound of at least it
    /// above — and the hulls do answer some links (the test would pass vacuously otherwise).
    #[test]
    fn link_and_body_hulls_bound_their_pieces_and_answer_only_at_or_above_the_exact_band() {
        use crate::geometry::{Motion, Solid};
        use rand::{Rng, SeedableRng};
        let fixtures = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        let (mut by_hull, mut exact_below, mut checked) = (0, 0, 0);
        let (mut several, mut by_body, mut near_body) = (0, 0, 0);
        // A two-joint arm whose links are a non-convex bracket (decomposed into pieces).
        let bracket = fixtures.join("meshes/bracket.obj");
        let link = |name: &str, z: f64| {
            format!(
                r#"<link name="{name}"><collision><origin xyz="0 0 {z}"/><geometry>
                <mesh filename="{}"/></geometry></collision></link>"#,
                bracket.display()
            )
        };
        let joint = |name: &str, parent: &str, child: &str, z: f64, axis: &str| {
            format!(
                r#"<joint name="{name}" type="revolute"><parent link="{parent}"/>
                <child link="{child}"/><origin xyz="0 0 {z}"/><axis xyz="{axis}"/>
                <limit lower="-3" upper="3" velocity="1" effort="1"/></joint>"#
            )
        };
        let mut urdf = String::from(r#"<robot name="brackets"><link name="base"/>"#);
        let mut parent = "base".to_owned();
        for (k, axis) in ["0 0 1", "0 1 0", "0 1 0", "0 0 1", "0 1 0", "0 0 1"]
            .iter()
            .enumerate()
        {
            let child = format!("l{k}");
            urdf += &link(&child, 0.0);
            urdf += &joint(&format!("j{k}"), &parent, &child, 0.32, axis);
            parent = child;
        }
        urdf += "</robot>";
        let brackets = Robot::from_urdf_str("brackets.urdf", &urdf, None).expect("loads");
        let vendor = |name: &str, urdf: &str, packages: &str| {
            Robot::load_with(
                &fixtures.join(name).join(urdf),
                &crate::robot::LoadOptions::with_package_paths(vec![fixtures.join(packages)]),
            )
            .expect("the fixture loads")
        };
        for (name, r) in [
            ("brackets", brackets),
            ("ur5e", vendor("ur5e", "ur5e.urdf", "ur5e/packages")),
            ("mbm/panda", vendor("mbm/panda", "panda.urdf", "mbm/panda")),
        ] {
            let shapes = ArmShapes::new(&r);
            several += shapes.link_hulls.iter().flatten().count();
            let n = r.frame_count();
            let mut frames = vec![Isometry3::identity(); n];
            let (mut exact, mut bounded) = (ArmShapes::scratch(&r), ArmShapes::scratch(&r));
            let mut capped = ArmShapes::scratch(&r);
            for _ in 0..150 {
                let q = Joints::from_fn(r.dof(), |j| {
                    let joint = &r.joints[j];
                    rng.random_range(joint.lower_rad.max(-3.0)..joint.upper_rad.min(3.0))
                });
                r.frames(&q, &mut frames);
                // Boxes and spheres around the arm's links, some within centimetres of them.
                let obstacles: Vec<Obstacle> = (0..6)
                    .map(|k| {
                        let link = rng.random_range(0..r.links.len());
                        let at = Point3::from(r.link_pose(&q, link).translation.vector);
                        let c = at + Vector3::from_fn(|_, _| rng.random_range(-0.15..0.15));
                        if k % 2 == 0 {
                            Obstacle::solid(
                                Solid::cuboid(
                                    Vector3::new(0.03, 0.05, 0.02),
                                    nalgebra::UnitQuaternion::identity(),
                                ),
                                Motion::Static { center: c },
                            )
                        } else {
                            Obstacle::fixed(c, 0.02)
                        }
                    })
                    .collect();
                let cell = scene(obstacles);
                let cap = 0.08;
                let band = rng.random_range(0.0..0.04);
                let all = shapes.clearances_capped_unless(
                    &frames,
                    &cell,
                    cap,
                    -1.0,
                    f64::INFINITY,
                    0,
                    &mut exact,
                );
                let some = shapes.clearances_capped_unless(
                    &frames,
                    &cell,
                    cap,
                    -1.0,
                    band,
                    0,
                    &mut bounded,
                );
                let (Ok(_), Ok(_)) = (all, some) else {
                    panic!("nothing is refused below −1 m");
                };
                // A trajectory point's query: the least exact, every link's a lower bound.
                let least = shapes.clearances_posed_capped(&frames, &cell, 0.0, &mut capped, cap);
                let exact_least = exact.iter().map(|e| e.distance_m).fold(cap, f64::min);
                if exact_least < cap {
                    assert!(
                        (least.distance_m - exact_least).abs() < 1e-9,
                        "{name}: least {} for {exact_least}",
                        least.distance_m
                    );
                }
                for (l, (c, e)) in capped.iter().zip(&exact).enumerate() {
                    assert!(c.distance_m <= e.distance_m + 1e-9, "{name} link {l}");
                }
                // A body of several links: its hull's answer bounds every one of them and is
                // given only at or above what it is asked to keep exact.
                for body in &shapes.bodies {
                    let links: Vec<usize> = (0..r.links.len())
                        .filter(|&l| shapes.body_of_link[l].is_some())
                        .filter(|&l| shapes.shapes[shapes.by_link[l].start].frame == body.frame)
                        .collect();
                    assert!(links.len() >= 2, "{name}: a body of one link");
                    match shapes.body_clearance_posed(
                        body,
                        &frames,
                        &cell,
                        0.0,
                        cap,
                        band,
                        f64::NEG_INFINITY,
                    ) {
                        BodyAnswer::Clear(d, _) => {
                            by_body += 1;
                            assert!(d >= band, "{name}: body bound {d} below the band {band}");
                            for &l in &links {
                                assert!(
                                    d <= exact[l].distance_m + 1e-9,
                                    "{name} link {l}: body bound {d} above {}",
                                    exact[l].distance_m
                                );
                            }
                        }
                        BodyAnswer::Near => near_body += 1,
                        BodyAnswer::Unknown => panic!("an answer is asked for"),
                    }
                }
                for (l, (e, b)) in exact.iter().zip(&bounded).enumerate() {
                    checked += 1;
                    assert!(
                        b.distance_m <= e.distance_m + 1e-9,
                        "{name} link {l}: {} above the exact {}",
                        b.distance_m,
                        e.distance_m
                    );
                    if (b.distance_m - e.distance_m).abs() > 1e-9 {
                        by_hull += 1;
                        assert!(
                            b.distance_m >= band,
                            "{name} link {l}: a bound {} below the band {band}",
                            b.distance_m
                        );
                    } else if e.distance_m < band {
                        exact_below += 1;
                    }
                }
            }
        }
        assert!(several > 0, "some link is several pieces");
        assert!(
            by_body > 0 && near_body > 0,
            "bodies: {by_body} answered, {near_body} near"
        );
        assert!(
            by_hull > 0 && exact_below > 0,
            "{by_hull} by hulls, {exact_below} exact below the band of {checked}"
        );
    }

    #[test]
    fn a_sphere_touching_the_forearm_is_seen_by_the_forearm() {
        let r = Robot::bundled().expect("loads");
        let shapes = ArmShapes::new(&r);
        let mut per_link = ArmShapes::scratch(&r);
        // Arm straight up: the forearm capsule's axis is the line x = −0.05, z 0.72 … 0.995.
        let q = Joints::zeros(6);
        let forearm = r
            .links
            .iter()
            .position(|l| l.name == "forearm")
            .expect("forearm");
        let s = scene(vec![Obstacle::fixed(Point3::new(0.1, 0.0, 0.85), 0.05)]);
        let c = shapes.clearances(&r, &q, &s, 0.0, &mut per_link);
        // Distance from the axis 0.15, minus capsule radius 0.07 and sphere radius 0.05.
        assert_eq!(c.link, forearm);
        assert_eq!(c.nearest, Nearest::Obstacle(0));
        assert!((c.distance_m - 0.03).abs() < 1e-9, "{c:?}");
        // Inside: negative.
        let s = scene(vec![Obstacle::fixed(Point3::new(0.0, 0.0, 0.85), 0.05)]);
        let c = shapes.clearances(&r, &q, &s, 0.0, &mut per_link);
        assert!(c.distance_m < 0.0, "{c:?}");
    }

    /// parry's own signed distance (its generic contact query) between two posed shapes.
    fn reference(
        a: &Isometry3<f64>,
        sa: &dyn parry3d_f64::shape::Shape,
        b: &Isometry3<f64>,
        sb: &dyn parry3d_f64::shape::Shape,
    ) -> f64 {
        parry3d_f64::query::contact(a, sa, b, sb, PREDICTION_M)
            .expect("supported")
            .map_or(PREDICTION_M, |c| c.dist)
    }

    #[test]
    fn hull_distances_match_parrys_generic_queries() {
        use parry3d_f64::shape::{Capsule, ConvexPolyhedron};
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        // A hull of many vertices (points on a squashed sphere), as meshes give.
        let cloud: Vec<Point3<f64>> = (0..400)
            .map(|_| {
                let v = Vector3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                )
                .normalize();
                Point3::new(0.2 * v.x, 0.05 * v.y, 0.08 * v.z)
            })
            .collect();
        let (points, triangles) =
            parry3d_f64::transformation::try_convex_hull(&cloud).expect("hull");
        let ours = Hull::new(&points, &triangles);
        let mut far = 0;
        let theirs =
            ConvexPolyhedron::from_convex_mesh(points.clone(), &triangles).expect("convex");
        let random_pose = |rng: &mut rand_chacha::ChaCha8Rng| {
            Isometry3::new(
                Vector3::new(
                    rng.random_range(-0.3..0.3),
                    rng.random_range(-0.3..0.3),
                    rng.random_range(-0.3..0.3),
                ),
                Vector3::new(
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                ),
            )
        };
        for _ in 0..300 {
            let pa = random_pose(&mut rng);
            let pb = random_pose(&mut rng);
            let c = Point3::from(pb.translation.vector);
            let r = rng.random_range(0.01..0.1);
            // Hull against a sphere (inside included).
            let d = core_distance(Posed::Hull(&ours, pa), Posed::Point(c)) - r;
            let want = reference(
                &pa,
                &theirs,
                &Isometry3::translation(c.x, c.y, c.z),
                &Ball::new(r),
            );
            assert!((d - want).abs() < 1e-6, "sphere {d} vs {want}");
            // Against a capsule.
            let (a, b) = (c, c + Vector3::new(0.1, -0.05, 0.2));
            let d = core_distance(Posed::Hull(&ours, pa), Posed::Segment(a, b)) - r;
            let want = reference(&pa, &theirs, &Isometry3::identity(), &Capsule::new(a, b, r));
            // GJK stops within its tolerance; parry sweeps the capsule as a curved support map.
            assert!((d - want).abs() < 5e-5, "capsule {d} vs {want}");
            // Against another posed hull.
            let d = core_distance(Posed::Hull(&ours, pa), Posed::Hull(&ours, pb));
            let want = reference(&pa, &theirs, &pb, &theirs);
            assert!((d - want).abs() < 5e-5, "hull {d} vs {want}");
            // Below a bound: exact under it, a lower bound of at least it over it.
            let below = rng.random_range(0.0..0.3);
            let cut = core_distance_below(Posed::Hull(&ours, pa), Posed::Hull(&ours, pb), below);
            if d < below - 1e-6 {
                assert!((cut - d).abs() < 1e-9, "below {below}: {cut} vs {d}");
            } else if d > below + 1e-6 {
                assert!(
                    cut >= below - 1e-9 && cut <= d + 1e-9,
                    "{below}: {cut} vs {d}"
                );
                far += 1;
            }
        }
        assert!(far > 0, "some pairs are beyond the bound");
    }

    #[test]
    fn cylinder_distances_match_parrys_and_never_exceed_them() {
        use parry3d_f64::shape::{Capsule, ConvexPolyhedron, Cylinder as ParryCylinder};
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let v = |rng: &mut rand_chacha::ChaCha8Rng, s: f64| {
            Vector3::new(
                rng.random_range(-s..s),
                rng.random_range(-s..s),
                rng.random_range(-s..s),
            )
        };
        // parry's cylinder stands on its y axis, centred: posed onto our caps.
        let theirs = |c: &Cylinder| {
            let axis = c.b - c.a;
            let turn = nalgebra::UnitQuaternion::rotation_between(&Vector3::y(), &axis)
                .expect("not opposite");
            (
                Isometry3::from_parts(nalgebra::center(&c.a, &c.b).coords.into(), turn),
                ParryCylinder::new(axis.norm() / 2.0, c.radius_m),
            )
        };
        let cube = crate::robot::mesh::box_mesh(Vector3::zeros(), Vector3::new(0.04, 0.03, 0.05));
        let hull = Hull::new(&cube.0, &cube.1);
        let parry_hull = ConvexPolyhedron::from_convex_mesh(cube.0.clone(), &cube.1).expect("hull");
        for _ in 0..400 {
            let a = Point3::from(v(&mut rng, 0.2));
            let cyl = Cylinder {
                a,
                b: a + v(&mut rng, 0.2),
                radius_m: rng.random_range(0.01..0.12),
            };
            let (pose, parry_cyl) = theirs(&cyl);
            // A point, outside or inside: exact.
            let p = Point3::from(v(&mut rng, 0.3));
            let d = core_distance(Posed::Cylinder(cyl), Posed::Point(p));
            let want = reference(
                &pose,
                &parry_cyl,
                &Isometry3::translation(p.x, p.y, p.z),
                &Ball::new(0.0),
            );
            assert!((d - want).abs() < 1e-6, "point {d} vs {want}");
            // A segment (a capsule of radius r), another cylinder, a hull: within GJK's
            // tolerance, and never above the truth where apart.
            let (q0, q1) = (
                Point3::from(v(&mut rng, 0.3)),
                Point3::from(v(&mut rng, 0.3)),
            );
            let r = rng.random_range(0.0..0.05);
            let d = core_distance(Posed::Cylinder(cyl), Posed::Segment(q0, q1)) - r;
            let want = reference(
                &pose,
                &parry_cyl,
                &Isometry3::identity(),
                &Capsule::new(q0, q1, r.max(1e-9)),
            );
            // Apart: the distance (GJK's is within its tolerance above the truth; ours never
            // is). Crossing: ours is the deepest point's depth, as a segment's in a box
            // (`geometry::solid`), which EPA's depth — how far to move it out — bounds.
            if want > 0.0 {
                assert!((d - want).abs() < 1e-4, "segment {d} vs {want}");
                assert!(d <= want + 1e-12, "segment above the truth: {d} vs {want}");
            } else {
                assert!(d <= 1e-9 && d >= want - 1e-9, "crossing {d} vs {want}");
            }
            let b = Point3::from(v(&mut rng, 0.2));
            let other = Cylinder {
                a: b,
                b: b + v(&mut rng, 0.2),
                radius_m: rng.random_range(0.01..0.1),
            };
            let (other_pose, other_parry) = theirs(&other);
            let d = core_distance(Posed::Cylinder(cyl), Posed::Cylinder(other));
            let want = reference(&pose, &parry_cyl, &other_pose, &other_parry);
            assert!((d - want).abs() < 1e-4, "cylinders {d} vs {want}");
            // The caps' planes bound the distance from below (they skip GJK on it).
            let bound = cyl.cap_plane_bound(&other);
            assert!(
                bound <= want.max(0.0) + 1e-9,
                "cap planes {bound} vs {want}"
            );
            // End to end along one axis, `gap` apart: the bound is the gap.
            let u = (cyl.b - cyl.a).normalize();
            let gap = rng.random_range(0.001..0.1);
            let after = Cylinder {
                a: cyl.b + u * gap,
                b: cyl.b + u * (gap + 0.1),
                radius_m: rng.random_range(0.01..0.2),
            };
            // (√(1 − cos²) amplifies rounding near parallel: the bound errs low, by ~r·1e-8.)
            let end_to_end = cyl.cap_plane_bound(&after);
            assert!(
                end_to_end <= gap + 1e-12 && end_to_end > gap - 1e-6,
                "{end_to_end} vs {gap}"
            );
            let hull_pose = Isometry3::new(v(&mut rng, 0.2), v(&mut rng, 3.0));
            let d = core_distance(Posed::Hull(&hull, hull_pose), Posed::Cylinder(cyl));
            let want = reference(&hull_pose, &parry_hull, &pose, &parry_cyl);
            assert!((d - want).abs() < 1e-4, "hull {d} vs {want}");
            // The lowest point: parry's support point towards −z.
            let core = Core::Cylinder(cyl);
            let lowest = core.lowest_z(&Isometry3::identity());
            let want = parry_cyl.support_point(&pose, &-Vector3::z()).z;
            assert!((lowest - want).abs() < 1e-9, "lowest {lowest} vs {want}");
        }
    }

    #[test]
    fn the_bundled_shoulder_is_a_flat_topped_cylinder() {
        let r = Robot::bundled().expect("loads");
        let shapes = ArmShapes::new(&r);
        let mut per_link = ArmShapes::scratch(&r);
        let shoulder = r
            .links
            .iter()
            .position(|l| l.name == "shoulder")
            .expect("shoulder");
        let Some(Shape::Cylinder { a, b, radius_m }) = r.links[shoulder].shapes.first() else {
            panic!("the URDF's cylinder: {:?}", r.links[shoulder].shapes);
        };
        // A small sphere 30 mm above the middle of its flat top: 30 mm clear (as a capsule
        // it was inside, the cap's dome reaching the radius, 120 mm, above the top).
        let mut frames = [Isometry3::identity(); super::super::MAX_FRAMES];
        let q = Joints::zeros(6);
        r.frames(&q, &mut frames[..r.frame_count()]);
        let frame = frames[r.links[shoulder].frame];
        let (top, bottom) = if (frame * a).z > (frame * b).z {
            (a, b)
        } else {
            (b, a)
        };
        let up = (frame * top - frame * bottom).normalize();
        let above = frame * top + up * 0.04;
        let s = scene(vec![Obstacle::fixed(above, 0.01)]);
        let c = shapes.clearances(&r, &q, &s, 0.0, &mut per_link);
        assert!(c.distance_m <= 0.03 + 1e-9, "{c:?}");
        assert!(
            (per_link[shoulder].distance_m - 0.03).abs() < 1e-9,
            "{:?}",
            per_link[shoulder]
        );
        // Beside the rim, level with the top: the distance to the rim edge.
        let across = if up.cross(&Vector3::x()).norm() > 0.5 {
            up.cross(&Vector3::x()).normalize()
        } else {
            up.cross(&Vector3::y()).normalize()
        };
        let side = frame * top + across * (radius_m + 0.05);
        let s = scene(vec![Obstacle::fixed(side, 0.01)]);
        shapes.clearances(&r, &q, &s, 0.0, &mut per_link);
        assert!(
            (per_link[shoulder].distance_m - 0.04).abs() < 1e-9,
            "{:?}",
            per_link[shoulder]
        );
    }

    #[test]
    fn the_floor_counts_for_every_link_that_can_move_down() {
        let r = Robot::bundled().expect("loads");
        // J1 turns about the vertical: the shoulder keeps its height (frame 1); J2 does not.
        assert_eq!(r.floor_level_frame(), 1);
        let shapes = ArmShapes::new(&r);
        let mut per_link = ArmShapes::scratch(&r);
        let c = shapes.clearances(&r, &Joints::zeros(6), &scene(vec![]), 0.0, &mut per_link);
        // Straight up, the lowest shape is the shoulder capsule (z 0.20 − r 0.12), which no
        // motion lowers: the floor is measured to the links above it.
        assert!(c.distance_m > 0.08 + 1e-3, "{c:?}");
        assert_eq!(c.nearest, Nearest::Floor);
        // Folded down (J2 = 120°, J3 = 0): the tool goes below the floor.
        let c = shapes.clearances(
            &r,
            &Joints::from([0.0, 2.0944, 0.0, 0.0, 0.0, 0.0]),
            &scene(vec![]),
            0.0,
            &mut per_link,
        );
        assert!(c.distance_m < 0.0, "{c:?}");
    }

    #[test]
    fn an_anchored_self_clearance_is_a_lower_bound_that_saves_most_queries() {
        use rand::{Rng, SeedableRng};
        let r = Robot::bundled().expect("loads");
        let shapes = ArmShapes::new(&r);
        // The true self-distance: every checked pair, exactly.
        let exact = |q: &Joints| {
            let mut frames = [Isometry3::identity(); super::super::MAX_FRAMES];
            let n = r.frame_count();
            r.frames(q, &mut frames[..n]);
            r.self_collision
                .checked
                .iter()
                .map(|&(a, b)| shapes.pair_distance(&frames[..n], a, b))
                .fold(f64::INFINITY, f64::min)
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut anchor = None;
        let mut q = r.home();
        let (mut queried, mut close) = (0, 0);
        let steps = 600;
        for k in 0..steps {
            // A walk of a few milliradians a step, and, every 150 steps, the elbow folding in
            // towards the upper arm and back.
            for j in 0..r.dof() {
                let step = match (j, k % 150) {
                    (2, 0..60) => 0.03,
                    (2, 60..120) => -0.03,
                    _ => 0.0,
                };
                q[j] = (q[j] + step + rng.random_range(-0.004..0.004))
                    .clamp(r.joints[j].lower_rad, r.joints[j].upper_rad);
            }
            let near = shapes
                .self_clearance_near(&r, &q, &mut anchor, 0.0)
                .expect("the bundled arm checks pairs")
                .distance_m;
            let truth = exact(&q);
            assert!(near <= truth + 1e-9, "step {k}: {near} > {truth}");
            // It anchors where it works the clearance out (the walk never returns to a pose).
            if anchor.is_some_and(|a: SelfAnchor| a.q == q) {
                queried += 1;
            }
            if near < SELF_EXACT_M {
                close += 1;
                // Below where a bound may be given: exact.
                let direct = shapes.self_clearance(&r, &q).expect("pairs").distance_m;
                assert_eq!(near, direct, "step {k}");
            }
        }
        assert!(close > 0, "the walk comes near the arm itself");
        assert!(queried < steps / 2, "{queried} of {steps} poses queried");
    }
}
