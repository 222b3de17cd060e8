//! Whole-arm collision (parry3d): every link's collision shapes (capsules and spheres, see
//! [`super::Shape`]) against every sphere obstacle at a given time, and against the floor
//! (z = 0; the base link, which stands on it, is exempt).
//!
//! Distances are signed (negative: penetration depth) and come from parry's `contact` query
//! with a prediction distance large enough to cover the workspace, so they are exact for these
//! primitives; the floor clearance is the height of a shape's lowest point (exact, and simpler
//! than a half-space query). The shapes are built once per robot ([`ArmShapes::new`]) and only posed per query.

use nalgebra::{Isometry3, Point3};
use parry3d_f64::query;
use parry3d_f64::shape::{Ball, Capsule, SharedShape};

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

/// The arm's collision shapes, built once.
#[derive(Debug, Clone)]
pub struct ArmShapes {
    /// (link index, frame index, shape, pose of the shape in the link frame, the primitive).
    shapes: Vec<(usize, usize, SharedShape, Isometry3<f64>, Shape)>,
    /// Links exempt from the floor check (the root link).
    floor_exempt: usize,
}

/// Reach of the signed-distance queries (m): beyond it, a distance is reported as this.
const PREDICTION_M: f64 = 1e3;

impl ArmShapes {
    pub fn new(robot: &Robot) -> Self {
        let mut shapes = Vec::new();
        for (l, link) in robot.links.iter().enumerate() {
            for s in &link.shapes {
                let (shape, pose) = match s {
                    Shape::Capsule { a, b, radius_m } => (
                        SharedShape::new(Capsule::new(*a, *b, *radius_m)),
                        Isometry3::identity(),
                    ),
                    Shape::Sphere { center, radius_m } => (
                        SharedShape::new(Ball::new(*radius_m)),
                        Isometry3::translation(center.x, center.y, center.z),
                    ),
                };
                shapes.push((l, link.frame, shape, pose, s.clone()));
            }
        }
        Self {
            shapes,
            floor_exempt: 0,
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
        for (l, frame, shape, local, primitive) in &self.shapes {
            let pose = frames[*frame] * local;
            let entry = &mut per_link[*l];
            for (j, o) in scene.obstacles.iter().enumerate() {
                let c = o.center_at(t_s);
                let at = Isometry3::translation(c.x, c.y, c.z);
                let d = if o.axis_m == nalgebra::Vector3::zeros() {
                    signed(&pose, shape.as_ref(), &at, &Ball::new(o.radius_m))
                } else {
                    let capsule =
                        Capsule::new(Point3::origin(), Point3::from(o.axis_m), o.radius_m);
                    signed(&pose, shape.as_ref(), &at, &capsule)
                };
                if d < entry.distance_m {
                    entry.distance_m = d;
                    entry.nearest = Nearest::Obstacle(j);
                }
            }
            if *l != self.floor_exempt {
                let d = floor_clearance(&frames[*frame], primitive);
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
}

/// Height of the lowest point of `shape` (posed by its link frame `frame`) above z = 0.
fn floor_clearance(frame: &Isometry3<f64>, shape: &Shape) -> f64 {
    match shape {
        Shape::Capsule { a, b, radius_m } => (frame * a).z.min((frame * b).z) - radius_m,
        Shape::Sphere { center, radius_m } => (frame * center).z - radius_m,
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
        // Unsupported pairs do not occur for capsules, balls and half-spaces; be safe.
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
