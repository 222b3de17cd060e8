//! The collision primitives of a link, in its frame.

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Vector3};

use super::ConvexPiece;

/// A collision primitive in its link's frame: a URDF `<cylinder>` is a cylinder (flat caps; it
/// was read as its capsule, which reaches the radius beyond each cap — 120 mm above the
/// bundled arm's shoulder), a URDF `<capsule>` a capsule, boxes and meshes convex pieces.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// The segment `a`–`b` swept by the radius.
    Capsule {
        a: Point3<f64>,
        b: Point3<f64>,
        radius_m: f64,
    },
    /// The cylinder whose flat caps are centred on `a` and `b`.
    Cylinder {
        a: Point3<f64>,
        b: Point3<f64>,
        radius_m: f64,
    },
    Sphere {
        center: Point3<f64>,
        radius_m: f64,
    },
    /// A convex piece of a box or mesh (its hull, or a piece of its decomposition); `source`
    /// is the mesh URI.
    Convex {
        piece: Arc<ConvexPiece>,
        source: Arc<str>,
    },
}

impl Shape {
    /// The largest distance from `origin` (link frame) of any point of the shape (m).
    pub fn extent_from(&self, origin: &Point3<f64>) -> f64 {
        match self {
            // A cylinder's rim is within its capsule's reach.
            Shape::Capsule { a, b, radius_m } | Shape::Cylinder { a, b, radius_m } => {
                (a - origin).norm().max((b - origin).norm()) + radius_m
            }
            Shape::Sphere { center, radius_m } => (center - origin).norm() + radius_m,
            Shape::Convex { piece, .. } => piece.extent_from(origin),
        }
    }

    /// The largest distance of any point of the shape (link frame) from the line through
    /// `origin` along the unit `direction` (m): exact for spheres, capsules, convex pieces (a
    /// distance from a line is convex, so its largest is at a vertex) and cylinders on that
    /// line; for other cylinders their capsule's, which holds them.
    pub fn extent_from_line(&self, origin: &Point3<f64>, direction: &Vector3<f64>) -> f64 {
        let from_line = |p: &Point3<f64>| {
            let v = p - origin;
            (v - direction * v.dot(direction)).norm()
        };
        match self {
            Shape::Capsule { a, b, radius_m } | Shape::Cylinder { a, b, radius_m } => {
                from_line(a).max(from_line(b)) + radius_m
            }
            Shape::Sphere { center, radius_m } => from_line(center) + radius_m,
            Shape::Convex { piece, .. } => piece.points.iter().map(from_line).fold(0.0, f64::max),
        }
    }

    /// Height above z = 0 of the shape's lowest point, posed by its link frame `frame` (exact
    /// for every kind: a convex piece's lowest point is a vertex).
    pub fn lowest_z(&self, frame: &Isometry3<f64>) -> f64 {
        match self {
            Shape::Capsule { a, b, radius_m } => (frame * a).z.min((frame * b).z) - radius_m,
            Shape::Cylinder { a, b, radius_m } => {
                cylinder_lowest_z(&(frame * a), &(frame * b), *radius_m)
            }
            Shape::Sphere { center, radius_m } => (frame * center).z - radius_m,
            Shape::Convex { piece, .. } => piece
                .points
                .iter()
                .map(|p| (frame * p).z)
                .fold(f64::INFINITY, f64::min),
        }
    }

    /// A capsule (segment `a`–`b`, radius) that contains the shape, in the link frame: the
    /// shape itself for capsules and spheres, a cylinder's own axis and radius; for a convex piece, the segment along the
    /// longest side of its bounding box through its middle, with the largest vertex distance
    /// from that segment as radius.
    pub fn bounding_capsule(&self) -> (Point3<f64>, Point3<f64>, f64) {
        match self {
            Shape::Capsule { a, b, radius_m } | Shape::Cylinder { a, b, radius_m } => {
                (*a, *b, *radius_m)
            }
            Shape::Sphere { center, radius_m } => (*center, *center, *radius_m),
            Shape::Convex { piece, .. } => {
                let (lo, hi) = crate::geometry::bounds(&piece.points);
                let mid = (lo + hi) / 2.0;
                let size = hi - lo;
                let axis = size.imax();
                let mut a = mid;
                let mut b = mid;
                a[axis] = lo[axis];
                b[axis] = hi[axis];
                let (a, b) = (Point3::from(a), Point3::from(b));
                let r = piece
                    .points
                    .iter()
                    .map(|p| crate::geometry::point_segment_distance(p, &a, &b))
                    .fold(0.0, f64::max);
                (a, b, r)
            }
        }
    }

    /// A typical thickness (m): the radius of a capsule, cylinder or sphere, the smallest half-side of a
    /// convex piece's bounding box (for the re-plan's keep-out size, a heuristic).
    pub fn thickness_m(&self) -> f64 {
        match self {
            Shape::Capsule { radius_m, .. }
            | Shape::Cylinder { radius_m, .. }
            | Shape::Sphere { radius_m, .. } => *radius_m,
            Shape::Convex { piece, .. } => {
                let (lo, hi) = crate::geometry::bounds(&piece.points);
                (hi - lo).min() / 2.0
            }
        }
    }
}

/// Height of the lowest point of the cylinder with cap centres `a`, `b` (world) and radius
/// `radius_m`: the lower cap's centre less the radius times the sine of the axis' tilt from
/// the vertical (a cap's rim reaches `r √(1 − u_z²)` below its centre).
pub(crate) fn cylinder_lowest_z(a: &Point3<f64>, b: &Point3<f64>, radius_m: f64) -> f64 {
    let axis = b - a;
    let len = axis.norm();
    let uz = if len > 0.0 { axis.z / len } else { 1.0 };
    a.z.min(b.z) - radius_m * (1.0 - uz * uz).max(0.0).sqrt()
}
