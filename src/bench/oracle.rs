//! An independent whole-arm check of a returned motion: parry's own shapes and distance
//! queries (its `ConvexPolyhedron` built from each collision piece's points, its `Cuboid`,
//! `Cylinder`, `Ball` and `Capsule` for the obstacles), none of the planner's closed forms,
//! hill-climbing supports, bounds or caps, sampled along the stated interpolation so that no
//! joint moves more than a given step between samples. What it checks: every collision
//! piece of every link against every obstacle, and the link pairs the robot's self-collision
//! matrix checks (the floor is the planner's own rule and not counted here: MoveIt's scenes
//! have none). It is a measuring instrument for benchmarks (`armplan bench --mbm`), slow on
//! purpose.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::shape::SharedShape;

use crate::geometry::{Core, Scene, SolidKind};
use crate::robot::spline::Spline;
use crate::robot::{Joints, MAX_FRAMES, Robot, Shape};

/// One shape of the check: parry's shape, where it sits in its frame, its bounding radius
/// about that point.
struct Piece {
    shape: SharedShape,
    local: Isometry3<f64>,
    radius_m: f64,
}

impl Piece {
    fn new(shape: SharedShape, local: Isometry3<f64>) -> Self {
        // About the shape's own origin (where `local` puts it), not the sphere's centre.
        let sphere = shape.compute_local_bounding_sphere();
        Self {
            radius_m: sphere.radius() + sphere.center().coords.norm(),
            shape,
            local,
        }
    }
}

/// The oracle for one robot in one static scene.
pub struct Oracle {
    /// Per link: its frame and its pieces.
    links: Vec<(usize, Vec<Piece>)>,
    obstacles: Vec<Piece>,
    pairs: Vec<(usize, usize)>,
}

/// What the oracle found along a motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OracleReport {
    /// The least distance between an obstacle and the arm (m; 0 in contact).
    pub obstacle_m: f64,
    /// The least distance between two checked links (m; 0 in contact).
    pub self_m: f64,
    /// Configurations checked.
    pub samples: usize,
}

impl OracleReport {
    /// Whether any sample was in contact.
    pub fn colliding(&self) -> bool {
        self.obstacle_m <= 0.0 || self.self_m <= 0.0
    }
}

impl Oracle {
    /// The oracle of `robot` among the (static) obstacles of `scene`.
    pub fn new(robot: &Robot, scene: &Scene) -> Self {
        let links = robot
            .links
            .iter()
            .map(|link| {
                let pieces = link
                    .shapes
                    .iter()
                    .filter_map(|s| match s {
                        Shape::Capsule { a, b, radius_m } => Some(Piece::new(
                            SharedShape::capsule(*a, *b, *radius_m),
                            Isometry3::identity(),
                        )),
                        Shape::Cylinder { a, b, radius_m } => {
                            let axis = b - a;
                            // parry's cylinder stands on its local y axis.
                            let turn = UnitQuaternion::rotation_between(&Vector3::y(), &axis)
                                .unwrap_or_else(|| {
                                    UnitQuaternion::from_axis_angle(
                                        &Vector3::x_axis(),
                                        std::f64::consts::PI,
                                    )
                                });
                            let mid = nalgebra::center(a, b);
                            Some(Piece::new(
                                SharedShape::cylinder(axis.norm() / 2.0, *radius_m),
                                Isometry3::from_parts(Translation3::from(mid.coords), turn),
                            ))
                        }
                        Shape::Sphere { center, radius_m } => Some(Piece::new(
                            SharedShape::ball(*radius_m),
                            Isometry3::translation(center.x, center.y, center.z),
                        )),
                        Shape::Convex { piece, .. } => SharedShape::convex_hull(&piece.points)
                            .map(|hull| Piece::new(hull, Isometry3::identity())),
                    })
                    .collect();
                (link.frame, pieces)
            })
            .collect();
        let obstacles = scene
            .obstacles
            .iter()
            .flat_map(|o| {
                let c = o.center_at(0.0);
                let at =
                    |r: UnitQuaternion<f64>| Isometry3::from_parts(Translation3::from(c.coords), r);
                let r = o.radius_m;
                match &o.core {
                    Core::Point => vec![Piece::new(
                        SharedShape::ball(r),
                        at(UnitQuaternion::identity()),
                    )],
                    Core::Segment(axis) => vec![Piece::new(
                        SharedShape::capsule(Point3::origin(), Point3::from(*axis), r),
                        at(UnitQuaternion::identity()),
                    )],
                    // A mesh: parry's hull of each piece's vertices (grown by the radius).
                    Core::Solid(solid) => match &solid.kind {
                        SolidKind::Hulls(hulls) => hulls
                            .pieces
                            .iter()
                            .filter_map(|piece| {
                                let shape = if r > 0.0 {
                                    SharedShape::round_convex_hull(&piece.points, r)
                                } else {
                                    SharedShape::convex_hull(&piece.points)
                                };
                                shape.map(|s| Piece::new(s, at(solid.rotation)))
                            })
                            .collect(),
                        SolidKind::Cuboid { half_m } => vec![Piece::new(
                            if r > 0.0 {
                                SharedShape::round_cuboid(half_m.x, half_m.y, half_m.z, r)
                            } else {
                                SharedShape::cuboid(half_m.x, half_m.y, half_m.z)
                            },
                            at(solid.rotation),
                        )],
                        // parry's cylinders stand along their y axis, ours along z.
                        SolidKind::Cylinder {
                            half_length_m,
                            radius_m,
                        } => vec![Piece::new(
                            if r > 0.0 {
                                SharedShape::round_cylinder(*half_length_m, *radius_m, r)
                            } else {
                                SharedShape::cylinder(*half_length_m, *radius_m)
                            },
                            at(solid.rotation
                                * UnitQuaternion::from_axis_angle(
                                    &Vector3::x_axis(),
                                    std::f64::consts::FRAC_PI_2,
                                )),
                        )],
                    },
                }
            })
            .collect();
        Self {
            links,
            obstacles,
            pairs: robot.self_collision.checked.clone(),
        }
    }

    /// The least obstacle and self distances at `q` (m; 0 in contact).
    pub fn at(&self, robot: &Robot, q: &Joints) -> (f64, f64) {
        let mut frames = [Isometry3::identity(); MAX_FRAMES];
        let n = robot.frame_count().min(MAX_FRAMES);
        robot.frames(q, &mut frames[..n]);
        let posed = |frame: usize, p: &Piece| frames[frame] * p.local;
        let distance =
            |pa: &Isometry3<f64>, a: &Piece, pb: &Isometry3<f64>, b: &Piece, best: f64| {
                let gap = (pa.translation.vector - pb.translation.vector).norm()
                    - a.radius_m
                    - b.radius_m;
                if gap >= best {
                    return best;
                }
                parry3d_f64::query::distance(pa, &*a.shape, pb, &*b.shape)
                    .unwrap_or(0.0)
                    .min(best)
            };
        let mut obstacle_m = f64::INFINITY;
        for (frame, pieces) in &self.links {
            for p in pieces {
                let pp = posed(*frame, p);
                for o in &self.obstacles {
                    obstacle_m = distance(&pp, p, &o.local, o, obstacle_m);
                }
            }
        }
        let mut self_m = f64::INFINITY;
        for &(la, lb) in &self.pairs {
            let (fa, a) = &self.links[la];
            let (fb, b) = &self.links[lb];
            for pa in a {
                for pb in b {
                    self_m = distance(&posed(*fa, pa), pa, &posed(*fb, pb), pb, self_m);
                }
            }
        }
        (obstacle_m, self_m)
    }

    /// The check of the motion `spline` at samples between which no joint moves more than
    /// `step_rad` (by the spline's own travel bound), knots included.
    pub fn motion(&self, robot: &Robot, spline: &Spline, step_rad: f64) -> OracleReport {
        let mut report = OracleReport {
            obstacle_m: f64::INFINITY,
            self_m: f64::INFINITY,
            samples: 0,
        };
        let mut check = |q: &Joints| {
            let (o, s) = self.at(robot, q);
            report.obstacle_m = report.obstacle_m.min(o);
            report.self_m = report.self_m.min(s);
            report.samples += 1;
        };
        let t = spline.times();
        for k in 0..t.len() {
            check(&spline.positions()[k]);
            if k + 1 == t.len() {
                break;
            }
            let travel = spline.travel(t[k], t[k + 1]);
            let most = travel.iter().copied().fold(0.0, f64::max);
            let n = ((most / step_rad).ceil() as usize).clamp(1, 100_000);
            for i in 1..n {
                let ti = t[k] + (t[k + 1] - t[k]) * i as f64 / n as f64;
                check(&spline.position_at(ti));
            }
        }
        report
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Motion, Obstacle, Solid, Workspace};

    #[test]
    fn a_box_on_a_link_is_seen_and_a_distant_one_measured() {
        let robot = Robot::bundled().expect("bundled");
        let q = robot.home();
        let mut frames = [Isometry3::identity(); MAX_FRAMES];
        let n = robot.frame_count();
        robot.frames(&q, &mut frames[..n]);
        // A small box at the TCP frame's origin touches the arm; the same box 3 m away does not.
        let tcp = frames[n - 1].translation.vector;
        let scene = |at: Vector3<f64>| Scene {
            workspace: Workspace::new(Point3::new(-5.0, -5.0, -5.0), Point3::new(5.0, 5.0, 5.0)),
            obstacles: vec![Obstacle::solid(
                Solid::cuboid(Vector3::new(0.02, 0.02, 0.02), UnitQuaternion::identity()),
                Motion::Static {
                    center: Point3::from(at),
                },
            )]
            .into(),
        };
        let near = Oracle::new(&robot, &scene(tcp)).at(&robot, &q);
        assert_eq!(near.0, 0.0);
        let far_at = tcp + Vector3::new(0.0, 0.0, 3.0);
        let far = Oracle::new(&robot, &scene(far_at)).at(&robot, &q);
        assert!(far.0 > 1.0 && far.0 < 3.0, "{far:?}");
    }
}
