//! Whole-arm collision (parry3d): every link's collision shapes (capsules, spheres and convex
//! mesh pieces, see [`super::Shape`]) against every obstacle at a given time, against the floor
//! (z = 0; links rigid with the base, which stands on it, are exempt), and against each other
//! for the link pairs of the self-collision matrix ([`super::self_collision`]).
//!
//! Distances are signed (negative: penetration depth) and come from parry's `contact` query
//! (GJK/EPA for the convex pieces) with a prediction distance large enough to cover the
//! workspace, so they are exact for these shapes; the floor clearance is the height of a
//! shape's lowest point (exact, and simpler than a half-space query). The shapes are built once
//! per robot, when it loads ([`ArmShapes::build`]), and only posed per query.

use nalgebra::{Isometry3, Point3};
use parry3d_f64::query;
use parry3d_f64::shape::{Ball, Capsule, ConvexPolyhedron, SharedShape};

use super::{DOF, Robot, Shape};
use crate::geometry::Scene;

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

/// One posable shape: its link, the link's frame, the parry shape and its pose in the frame.
#[derive(Debug, Clone)]
struct Posable {
    link: usize,
    frame: usize,
    shape: SharedShape,
    local: Isometry3<f64>,
    primitive: Shape,
    /// A sphere containing the shape (centre in the link frame, radius): distances between
    /// bounding spheres are lower bounds that skip exact queries which cannot lower a minimum.
    bound_center: Point3<f64>,
    bound_radius_m: f64,
}

/// The arm's collision shapes, built once per robot.
#[derive(Debug, Clone, Default)]
pub struct ArmShapes {
    shapes: Vec<Posable>,
    /// For each link, the range of its shapes in `shapes`.
    by_link: Vec<std::ops::Range<usize>>,
    /// Frames at or below this index stand with the base: exempt from the floor check.
    base_rigid_frame: usize,
}

impl PartialEq for ArmShapes {
    fn eq(&self, other: &Self) -> bool {
        self.by_link == other.by_link
            && self.base_rigid_frame == other.base_rigid_frame
            && self.shapes.len() == other.shapes.len()
            && self
                .shapes
                .iter()
                .zip(&other.shapes)
                .all(|(a, b)| a.link == b.link && a.frame == b.frame && a.primitive == b.primitive)
    }
}

/// Reach of the signed-distance queries (m): beyond it, a distance is reported as this.
pub const PREDICTION_M: f64 = 1e3;

impl ArmShapes {
    /// The robot's shapes, as built when it loaded (a cheap clone: the shapes are shared).
    pub fn new(robot: &Robot) -> Self {
        (*robot.collision).clone()
    }

    /// Builds the posable shapes of `robot`'s links.
    pub fn build(robot: &Robot) -> Self {
        let mut shapes = Vec::new();
        let mut by_link = Vec::new();
        for (l, link) in robot.links.iter().enumerate() {
            let first = shapes.len();
            for s in &link.shapes {
                let (shape, local) = match s {
                    Shape::Capsule { a, b, radius_m } => (
                        SharedShape::new(Capsule::new(*a, *b, *radius_m)),
                        Isometry3::identity(),
                    ),
                    Shape::Sphere { center, radius_m } => (
                        SharedShape::new(Ball::new(*radius_m)),
                        Isometry3::translation(center.x, center.y, center.z),
                    ),
                    Shape::Convex { piece, .. } => {
                        // Built from a hull at load: `from_convex_mesh` only fails on
                        // degenerate input, where the hull is recomputed (and a flat piece,
                        // refused by the mesh module, cannot occur).
                        let convex = ConvexPolyhedron::from_convex_mesh(
                            piece.points.clone(),
                            &piece.triangles,
                        )
                        .or_else(|| ConvexPolyhedron::from_convex_hull(&piece.points));
                        match convex {
                            Some(c) => (SharedShape::new(c), Isometry3::identity()),
                            None => {
                                // Degenerate beyond repair: its bounding capsule (contains it).
                                let (a, b, r) = s.bounding_capsule();
                                (
                                    SharedShape::new(Capsule::new(a, b, r)),
                                    Isometry3::identity(),
                                )
                            }
                        }
                    }
                };
                let (a, b, r) = s.bounding_capsule();
                let bound_center = nalgebra::center(&a, &b);
                shapes.push(Posable {
                    link: l,
                    frame: link.frame,
                    shape,
                    local,
                    primitive: s.clone(),
                    bound_center,
                    bound_radius_m: (b - a).norm() / 2.0 + r,
                });
            }
            by_link.push(first..shapes.len());
        }
        Self {
            shapes,
            by_link,
            base_rigid_frame: robot.base_rigid_frame(),
        }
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
        q: &[f64; DOF],
        scene: &Scene,
        t_s: f64,
        per_link: &mut [ArmClearance],
    ) -> ArmClearance {
        let mut frames = [Isometry3::identity(); super::MAX_FRAMES];
        let n = robot.frame_count().min(frames.len());
        robot.frames(q, &mut frames[..n]);
        for (l, c) in per_link.iter_mut().enumerate() {
            *c = ArmClearance {
                distance_m: PREDICTION_M,
                link: l,
                nearest: Nearest::Floor,
            };
        }
        for s in &self.shapes {
            let pose = frames[s.frame] * s.local;
            let entry = &mut per_link[s.link];
            let bound_at = frames[s.frame] * s.bound_center;
            for (j, o) in scene.obstacles.iter().enumerate() {
                let c = o.center_at(t_s);
                // A lower bound from the bounding sphere: skip what cannot be nearer.
                let lower = crate::geometry::point_segment_distance(&bound_at, &c, &(c + o.axis_m))
                    - s.bound_radius_m
                    - o.radius_m;
                if lower >= entry.distance_m {
                    continue;
                }
                let at = Isometry3::translation(c.x, c.y, c.z);
                let d = if o.axis_m == nalgebra::Vector3::zeros() {
                    signed(&pose, s.shape.as_ref(), &at, &Ball::new(o.radius_m))
                } else {
                    let capsule =
                        Capsule::new(Point3::origin(), Point3::from(o.axis_m), o.radius_m);
                    signed(&pose, s.shape.as_ref(), &at, &capsule)
                };
                if d < entry.distance_m {
                    entry.distance_m = d;
                    entry.nearest = Nearest::Obstacle(j);
                }
            }
            if s.frame > self.base_rigid_frame {
                let d = s.primitive.lowest_z(&frames[s.frame]);
                if d < entry.distance_m {
                    entry.distance_m = d;
                    entry.nearest = Nearest::Floor;
                }
            }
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

    /// The smallest distance between the link pairs `robot.self_collision` checks, at joint
    /// positions `q` (`None` when no pair is checked). Allocation-free.
    pub fn self_clearance(&self, robot: &Robot, q: &[f64; DOF]) -> Option<SelfClearance> {
        let mut frames = [Isometry3::identity(); super::MAX_FRAMES];
        let n = robot.frame_count().min(frames.len());
        robot.frames(q, &mut frames[..n]);
        let mut best: Option<SelfClearance> = None;
        for &(la, lb) in &robot.self_collision.checked {
            let cutoff = best.map_or(PREDICTION_M, |b| b.distance_m);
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
        let mut best = PREDICTION_M;
        for a in &self.shapes[ra.clone()] {
            let ca = frames[a.frame] * a.bound_center;
            for b in &self.shapes[rb.clone()] {
                let cb = frames[b.frame] * b.bound_center;
                let lower = (ca - cb).norm() - a.bound_radius_m - b.bound_radius_m;
                if lower >= best.min(cutoff) {
                    best = best.min(lower.max(cutoff));
                    continue;
                }
                let pa = frames[a.frame] * a.local;
                let pb = frames[b.frame] * b.local;
                best = best.min(signed(&pa, a.shape.as_ref(), &pb, b.shape.as_ref()));
            }
        }
        best
    }
}

/// Signed distance between two posed shapes. Allocation-free.
fn signed(
    a: &Isometry3<f64>,
    sa: &dyn parry3d_f64::shape::Shape,
    b: &Isometry3<f64>,
    sb: &dyn parry3d_f64::shape::Shape,
) -> f64 {
    match query::contact(a, sa, b, sb, PREDICTION_M) {
        Ok(Some(c)) => c.dist,
        Ok(None) => PREDICTION_M,
        // Unsupported pairs do not occur for these convex shapes; be safe.
        Err(_) => f64::NEG_INFINITY,
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::geometry::{Obstacle, Workspace};

    /// A scene around the bundled arm (also for the arm module's tests).
    pub(crate) fn scene(obstacles: Vec<Obstacle>) -> Scene {
        Scene {
            workspace: Workspace::new(Point3::new(-1.0, -1.0, 0.0), Point3::new(1.0, 1.0, 1.5)),
            obstacles,
        }
    }

    #[test]
    fn a_sphere_touching_the_forearm_is_seen_by_the_forearm() {
        let r = Robot::bundled().expect("loads");
        let shapes = ArmShapes::new(&r);
        let mut per_link = ArmShapes::scratch(&r);
        // Arm straight up: the forearm capsule's axis is the line x = −0.05, z 0.72 … 0.995.
        let q = [0.0; 6];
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

    #[test]
    fn the_floor_counts_for_every_link_but_the_base() {
        let r = Robot::bundled().expect("loads");
        let shapes = ArmShapes::new(&r);
        let mut per_link = ArmShapes::scratch(&r);
        let c = shapes.clearances(&r, &[0.0; 6], &scene(vec![]), 0.0, &mut per_link);
        // Straight up, the lowest checked shape is the shoulder capsule (z 0.20 − r 0.12).
        assert!((c.distance_m - 0.08).abs() < 1e-9, "{c:?}");
        assert_eq!(c.nearest, Nearest::Floor);
        // Folded down (J2 = 120°, J3 = 0): the tool goes below the floor.
        let c = shapes.clearances(
            &r,
            &[0.0, 2.0944, 0.0, 0.0, 0.0, 0.0],
            &scene(vec![]),
            0.0,
            &mut per_link,
        );
        assert!(c.distance_m < 0.0, "{c:?}");
    }
}
