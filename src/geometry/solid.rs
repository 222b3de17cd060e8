//! Solids an obstacle's core can be: boxes and cylinders (a real cell's tables, shelves, posts
//! and bins) and meshes as convex pieces ([`Hulls`]: a mesh's hull or its decomposition, as the
//! robot's links are made, [`crate::robot::mesh`]), oriented, and optionally swept along a
//! segment.
//!
//! An obstacle is a *core* grown by a radius ([`super::Obstacle`]): a sphere is a point grown
//! by its radius, a capsule a segment grown by its radius, a box a [`Solid`] grown by zero. The
//! model is closed under inflation (an agent's radius or a safety margin grows the radius: the
//! exact Minkowski sum, a box with rounded edges) and under the distal links' fold
//! ([`crate::robot::distal`]: the core swept along a segment, [`Solid::sweep_m`]). Every
//! distance here is the core's, signed (negative inside); the obstacle subtracts its radius.
//!
//! Distances to a point are closed-form for an unswept box or cylinder; distances to a
//! segment, and to a point for a swept solid, are GJK's (parry's support-map queries, EPA for
//! the depth inside); a separation is returned as the certified lower bound of the support
//! planes along GJK's direction, never above the truth. A mesh's distance is the least over its
//! convex pieces, each exact (its faces' planes inside, GJK outside); a piece whose bounding
//! sphere is already farther than the nearest piece so far is not queried.

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use parry3d_f64::query::details::contact_support_map_support_map;
use parry3d_f64::shape::{Ball, Segment, SupportMap};

/// Beyond this distance (m) a GJK query is not refined: nothing in a cell is farther apart.
const FAR_M: f64 = 1e6;

/// A solid's shape in its own frame: a box or a cylinder centred on its origin, or a mesh's
/// convex pieces in the mesh's own coordinates (about the origin its pose places).
#[derive(Debug, Clone, PartialEq)]
pub enum SolidKind {
    /// A box with half its full sizes along its own x, y, z (each > 0).
    Cuboid { half_m: Vector3<f64> },
    /// A cylinder along its own z: half its length and its radius (each > 0).
    Cylinder { half_length_m: f64, radius_m: f64 },
    /// A mesh as the union of convex pieces (shared: a scene's copies do not copy the pieces).
    Hulls(Arc<Hulls>),
}

/// At most this many vertices in one convex piece of a mesh obstacle (a hull's support point
/// is a scan over them).
pub const MAX_HULL_VERTICES: usize = 4096;

/// At most this many convex pieces in one mesh obstacle.
pub const MAX_HULL_PIECES: usize = 64;

/// One convex piece of a mesh, in the mesh's frame (m): its vertices, its outward triangles
/// (for drawing), its faces' planes `n·x ≤ d` (unit `n`), and the balls that hold it and that
/// it holds.
#[derive(Debug, Clone, PartialEq)]
pub struct Hull {
    pub points: Vec<Point3<f64>>,
    pub triangles: Vec<[u32; 3]>,
    planes: Vec<(Vector3<f64>, f64)>,
    /// Each triangle's plane (`n·x ≤ d`, outward; a zero `n` for a degenerate triangle).
    facets: Vec<(Vector3<f64>, f64)>,
    /// The centre of its bounding box and the largest distance of a vertex from it.
    bound: (Point3<f64>, f64),
    /// The radius of a ball about the vertices' mean that lies inside the piece.
    inscribed_m: f64,
    /// When the piece is a box (8 vertices, 3 pairs of opposite faces at right angles — a
    /// voxel decomposition's pieces often are, and a cell's meshed tables and shelves): its
    /// axes and centre in the mesh's frame and its half sizes, for the closed forms.
    cuboid: Option<(Isometry3<f64>, Vector3<f64>)>,
}

impl Hull {
    /// The convex piece of these hull vertices and triangles (a convex hull's, oriented
    /// either way). Refused (with the reason) with fewer than 4 vertices, more than
    /// [`MAX_HULL_VERTICES`], a vertex that is not finite, a triangle naming a vertex that
    /// does not exist, or no volume.
    pub fn new(points: Vec<Point3<f64>>, triangles: Vec<[u32; 3]>) -> Result<Hull, String> {
        if points.len() < 4 || points.len() > MAX_HULL_VERTICES {
            return Err(format!(
                "a convex piece has {} vertices; it needs 4 to {MAX_HULL_VERTICES}",
                points.len()
            ));
        }
        if !points
            .iter()
            .all(|p| p.coords.iter().all(|c| c.is_finite()))
        {
            return Err("a vertex is not finite".into());
        }
        if triangles
            .iter()
            .flatten()
            .any(|&i| i as usize >= points.len())
        {
            return Err("a triangle names a vertex that does not exist".into());
        }
        let mean = Point3::from(
            points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / points.len() as f64,
        );
        let mut planes: Vec<(Vector3<f64>, f64)> = Vec::with_capacity(triangles.len());
        let mut facets = Vec::with_capacity(triangles.len());
        for t in &triangles {
            let [a, b, c] = t.map(|i| points[i as usize]);
            let Some(n) = (b - a).cross(&(c - a)).try_normalize(1e-15) else {
                facets.push((Vector3::zeros(), 0.0));
                continue;
            };
            // Outward: the mean is inside, on the plane's inner side.
            let n = if n.dot(&(mean - a)) > 0.0 { -n } else { n };
            let d = n.dot(&a.coords);
            facets.push((n, d));
            if !planes
                .iter()
                .any(|(m, e)| (m - n).norm() < 1e-9 && (e - d).abs() < 1e-9)
            {
                planes.push((n, d));
            }
        }
        let inscribed_m = planes
            .iter()
            .map(|(n, d)| d - n.dot(&mean.coords))
            .fold(f64::INFINITY, f64::min);
        if planes.len() < 4 || inscribed_m.is_nan() || inscribed_m <= 0.0 {
            return Err("a convex piece has no volume (it is flat)".into());
        }
        let bound = super::bounding_ball(&points);
        let cuboid = as_cuboid(&points, &planes);
        Ok(Hull {
            points,
            triangles,
            planes,
            facets,
            bound,
            inscribed_m,
            cuboid,
        })
    }

    /// The box the piece is, if it is one: its frame in the mesh's and its half sizes.
    pub fn cuboid(&self) -> Option<&(Isometry3<f64>, Vector3<f64>)> {
        self.cuboid.as_ref()
    }

    /// The faces' planes `n·x ≤ d` (outward unit normals), in the mesh's frame.
    pub fn planes(&self) -> &[(Vector3<f64>, f64)] {
        &self.planes
    }

    /// The piece with every coordinate times `k` (> 0).
    fn scaled(&self, k: f64) -> Hull {
        Hull {
            points: self.points.iter().map(|p| p * k).collect(),
            triangles: self.triangles.clone(),
            planes: self.planes.iter().map(|(n, d)| (*n, d * k)).collect(),
            facets: self.facets.iter().map(|(n, d)| (*n, d * k)).collect(),
            bound: (self.bound.0 * k, self.bound.1 * k),
            inscribed_m: self.inscribed_m * k,
            cuboid: self.cuboid.map(|(frame, half)| {
                (
                    Isometry3::from_parts((frame.translation.vector * k).into(), frame.rotation),
                    half * k,
                )
            }),
        }
    }

    /// Signed distance from the local point `p` to the piece where it is inside or touching
    /// (the deepest face plane's, ≤ 0), else `None`.
    fn depth(&self, p: &Vector3<f64>) -> Option<f64> {
        let m = self
            .planes
            .iter()
            .map(|(n, d)| n.dot(p) - d)
            .fold(f64::NEG_INFINITY, f64::max);
        (m <= 0.0).then_some(m)
    }

    /// A lower bound of the distance from the local segment `a`–`b` to the piece: the larger
    /// of its bounding ball's and the best separating face plane's.
    fn segment_lower(&self, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
        let ball = super::point_segment_distance(&self.bound.0, a, b) - self.bound.1;
        let plane = self
            .planes
            .iter()
            .map(|(n, d)| (n.dot(&a.coords) - d).min(n.dot(&b.coords) - d))
            .fold(f64::NEG_INFINITY, f64::max);
        ball.max(plane)
    }

    /// Distance from the local point `p` outside the piece to it: the nearest point of the
    /// triangles that face `p` (the nearest point of a convex solid from outside lies on a
    /// face seen from there), in closed form.
    fn outside_distance(&self, p: &Point3<f64>) -> f64 {
        let mut best_sq = f64::INFINITY;
        for (t, (n, d)) in self.triangles.iter().zip(&self.facets) {
            if n.dot(&p.coords) - d <= 0.0 && *n != Vector3::zeros() {
                continue;
            }
            let [a, b, c] = t.map(|i| &self.points[i as usize]);
            best_sq = best_sq.min((p - closest_on_triangle(p, a, b, c)).norm_squared());
        }
        best_sq.sqrt()
    }

    fn local_support(&self, d: &Vector3<f64>) -> Vector3<f64> {
        let mut best = self.points[0].coords;
        let mut most = best.dot(d);
        for p in &self.points[1..] {
            let v = p.coords.dot(d);
            if v > most {
                most = v;
                best = p.coords;
            }
        }
        best
    }
}

/// The box a convex piece is, if it is one: 8 vertices and 6 face planes in 3 opposite pairs
/// at right angles (to 1e-9), as its frame in the mesh's (axes along the faces' normals, origin
/// at its centre) and its half sizes.
fn as_cuboid(
    points: &[Point3<f64>],
    planes: &[(Vector3<f64>, f64)],
) -> Option<(Isometry3<f64>, Vector3<f64>)> {
    if points.len() != 8 || planes.len() != 6 {
        return None;
    }
    let mut axes = [(Vector3::zeros(), 0.0, 0.0); 3];
    let mut found = 0;
    for (i, (n, d)) in planes.iter().enumerate() {
        let Some((_, e)) = planes[i + 1..].iter().find(|(m, _)| (m + n).norm() < 1e-9) else {
            continue;
        };
        if found == 3 {
            return None;
        }
        // Along `n`: the piece spans −e … d.
        axes[found] = (*n, *d, *e);
        found += 1;
    }
    if found != 3 {
        return None;
    }
    for (i, j) in [(0, 1), (0, 2), (1, 2)] {
        if axes[i].0.dot(&axes[j].0).abs() > 1e-9 {
            return None;
        }
    }
    let (x, y) = (axes[0].0, axes[1].0);
    let z = x.cross(&y);
    // A right-handed frame: the third axis is ±`axes[2]`, its span flipped with it.
    let (lo_z, hi_z) = if z.dot(&axes[2].0) > 0.0 {
        (-axes[2].2, axes[2].1)
    } else {
        (-axes[2].1, axes[2].2)
    };
    let spans = [
        (-axes[0].2, axes[0].1),
        (-axes[1].2, axes[1].1),
        (lo_z, hi_z),
    ];
    let half = Vector3::new(
        (spans[0].1 - spans[0].0) / 2.0,
        (spans[1].1 - spans[1].0) / 2.0,
        (spans[2].1 - spans[2].0) / 2.0,
    );
    if half.min() <= 0.0 {
        return None;
    }
    let rotation = UnitQuaternion::from_matrix(&nalgebra::Matrix3::from_columns(&[x, y, z]));
    let centre = x * (spans[0].0 + spans[0].1) / 2.0
        + y * (spans[1].0 + spans[1].1) / 2.0
        + z * (spans[2].0 + spans[2].1) / 2.0;
    Some((Isometry3::from_parts(centre.into(), rotation), half))
}

/// A mesh obstacle's convex pieces ([`Hull`]), at least one, at most [`MAX_HULL_PIECES`],
/// and the ball about the mesh's origin that holds them all.
#[derive(Debug, Clone, PartialEq)]
pub struct Hulls {
    pub pieces: Vec<Hull>,
    bound: (Point3<f64>, f64),
}

impl Hulls {
    /// The union of `pieces` (1 … [`MAX_HULL_PIECES`]).
    pub fn new(pieces: Vec<Hull>) -> Result<Hulls, String> {
        if pieces.is_empty() || pieces.len() > MAX_HULL_PIECES {
            return Err(format!(
                "a mesh has {} convex pieces; it needs 1 to {MAX_HULL_PIECES}",
                pieces.len()
            ));
        }
        let bound = super::bounding_ball(pieces.iter().flat_map(|h| &h.points));
        Ok(Hulls { pieces, bound })
    }

    fn scaled(&self, k: f64) -> Hulls {
        Hulls {
            pieces: self.pieces.iter().map(|h| h.scaled(k)).collect(),
            bound: (self.bound.0 * k, self.bound.1 * k),
        }
    }
}

/// A solid: its shape, the orientation of its own axes in the world, and a sweep (the
/// Minkowski sum with the segment from 0 to `sweep_m`, world frame; zero for the solid itself).
/// Built by its constructors only, which also work out its bounding sphere once (every
/// whole-arm query tests it against each link piece near the solid: on MotionBenchMaker's
/// Panda, worked out per test it was 4 % of a plan's instructions).
#[derive(Debug, Clone, PartialEq)]
pub struct Solid {
    pub kind: SolidKind,
    pub rotation: UnitQuaternion<f64>,
    pub sweep_m: Vector3<f64>,
    /// [`Solid::bounding_sphere`], worked out by [`Solid::bounded`].
    bound: (Vector3<f64>, f64),
}

/// `√(x² + y²)`: the lengths here are within the scene's range (kilometres at most, checked
/// where obstacles are read), so the squares cannot overflow, and it costs a few instructions
/// where `f64::hypot`, which guards against that, costs a library call (a cylinder's support
/// point in every GJK step).
fn planar_norm(x: f64, y: f64) -> f64 {
    (x * x + y * y).sqrt()
}

impl Solid {
    /// A box of full sizes `size_m`, oriented by `rotation`.
    pub fn cuboid(size_m: Vector3<f64>, rotation: UnitQuaternion<f64>) -> Self {
        Self::bounded(
            SolidKind::Cuboid {
                half_m: size_m / 2.0,
            },
            rotation,
            Vector3::zeros(),
        )
    }

    /// The solid of `kind`, `rotation` and `sweep_m`, with its bounding sphere worked out.
    fn bounded(kind: SolidKind, rotation: UnitQuaternion<f64>, sweep_m: Vector3<f64>) -> Self {
        let mut solid = Self {
            kind,
            rotation,
            sweep_m,
            bound: (Vector3::zeros(), 0.0),
        };
        let (offset, r) = solid.shape_bound();
        solid.bound = (offset + sweep_m / 2.0, r + sweep_m.norm() / 2.0);
        solid
    }

    /// A cylinder of `length_m` along its own z and `radius_m`, oriented by `rotation`.
    pub fn cylinder(length_m: f64, radius_m: f64, rotation: UnitQuaternion<f64>) -> Self {
        Self::bounded(
            SolidKind::Cylinder {
                half_length_m: length_m / 2.0,
                radius_m,
            },
            rotation,
            Vector3::zeros(),
        )
    }

    /// A mesh's convex pieces (in the mesh's coordinates, shared), oriented by `rotation`.
    pub fn hulls(hulls: Arc<Hulls>, rotation: UnitQuaternion<f64>) -> Self {
        Self::bounded(SolidKind::Hulls(hulls), rotation, Vector3::zeros())
    }

    /// The same solid swept further along `extra_m` (world frame).
    pub fn swept_by(&self, extra_m: Vector3<f64>) -> Self {
        Self::bounded(self.kind.clone(), self.rotation, self.sweep_m + extra_m)
    }

    /// How many convex pieces the solid is (1 but for a mesh).
    pub fn piece_count(&self) -> usize {
        match &self.kind {
            SolidKind::Hulls(h) => h.pieces.len(),
            _ => 1,
        }
    }

    /// Piece `i` of a mesh as a solid of its own (the same orientation and sweep); the solid
    /// itself for a box or a cylinder.
    pub fn piece(&self, i: usize) -> Solid {
        match &self.kind {
            SolidKind::Hulls(h) => Solid::bounded(
                SolidKind::Hulls(Arc::new(Hulls {
                    pieces: vec![h.pieces[i].clone()],
                    bound: h.pieces[i].bound,
                })),
                self.rotation,
                self.sweep_m,
            ),
            _ => self.clone(),
        }
    }

    /// The solid with every length times `k` (> 0), about its centre.
    pub fn scaled(&self, k: f64) -> Self {
        Self::bounded(
            match &self.kind {
                SolidKind::Cuboid { half_m } => SolidKind::Cuboid { half_m: half_m * k },
                SolidKind::Hulls(h) => SolidKind::Hulls(Arc::new(h.scaled(k))),
                SolidKind::Cylinder {
                    half_length_m,
                    radius_m,
                } => SolidKind::Cylinder {
                    half_length_m: half_length_m * k,
                    radius_m: radius_m * k,
                },
            },
            self.rotation,
            self.sweep_m * k,
        )
    }

    /// A sphere that holds the unswept shape: its centre's offset from the solid's centre
    /// (world axes) and its radius.
    fn shape_bound(&self) -> (Vector3<f64>, f64) {
        match &self.kind {
            SolidKind::Cuboid { half_m } => (Vector3::zeros(), half_m.norm()),
            SolidKind::Cylinder {
                half_length_m,
                radius_m,
            } => (Vector3::zeros(), planar_norm(*half_length_m, *radius_m)),
            SolidKind::Hulls(h) => (self.rotation * h.bound.0.coords, h.bound.1),
        }
    }

    /// A sphere that holds the solid (sweep included): its centre's offset from the obstacle's
    /// centre and its radius.
    pub fn bounding_sphere(&self) -> (Vector3<f64>, f64) {
        self.bound
    }

    /// The radius of the largest ball inside the unswept shape (the §1b length scale); for a
    /// mesh, the largest of its pieces' inscribed balls about their vertices' means.
    pub fn inscribed_m(&self) -> f64 {
        match &self.kind {
            SolidKind::Hulls(h) => h.pieces.iter().map(|p| p.inscribed_m).fold(0.0, f64::max),
            SolidKind::Cuboid { half_m } => half_m.min(),
            SolidKind::Cylinder {
                half_length_m,
                radius_m,
            } => half_length_m.min(*radius_m),
        }
    }

    /// Signed distance from `p` to the solid centred on `center` (negative inside).
    pub fn distance_to_point(&self, center: &Point3<f64>, p: &Point3<f64>) -> f64 {
        if self.sweep_m != Vector3::zeros() {
            // `p` is within the box swept along `v` exactly where the segment `p … p − v` is
            // within the box: the closed form of a segment.
            if let SolidKind::Cuboid { half_m } = &self.kind {
                let local = self.rotation.inverse_transform_vector(&(p - center));
                let back = self.rotation.inverse_transform_vector(&-self.sweep_m);
                return segment_box_distance(&local, &back, half_m);
            }
            // The same for a mesh: the segment's distance to the unswept pieces.
            if let SolidKind::Hulls(h) = &self.kind {
                return self.hulls_distance_to_segment(h, center, &(p - self.sweep_m), p);
            }
            return self.gjk_distance_below(
                center,
                &Ball::new(0.0),
                &Isometry3::translation(p.x, p.y, p.z),
                f64::INFINITY,
                f64::NEG_INFINITY,
            );
        }
        let local = self.rotation.inverse_transform_vector(&(p - center));
        let (outside, inside) = match &self.kind {
            SolidKind::Hulls(h) => return Self::hulls_distance_to_point(h, &local),
            SolidKind::Cuboid { half_m } => {
                let q = local.abs() - half_m;
                (q.map(|v| v.max(0.0)).norm(), q.max().min(0.0))
            }
            SolidKind::Cylinder {
                half_length_m,
                radius_m,
            } => {
                let dr = planar_norm(local.x, local.y) - radius_m;
                let dz = local.z.abs() - half_length_m;
                (planar_norm(dr.max(0.0), dz.max(0.0)), dr.max(dz).min(0.0))
            }
        };
        if outside > 0.0 { outside } else { inside }
    }

    /// An unswept mesh's signed distance to a point (`local`, in the mesh's frame): the least
    /// over its pieces — the deepest face plane's inside, the nearest facing triangle's
    /// outside, both in closed form — skipping a piece
    /// whose bounding ball is farther than the nearest so far.
    fn hulls_distance_to_point(h: &Hulls, local: &Vector3<f64>) -> f64 {
        let mut best = f64::INFINITY;
        for piece in &h.pieces {
            if (local - piece.bound.0.coords).norm() - piece.bound.1 >= best {
                continue;
            }
            let d = match piece.depth(local) {
                Some(inside) => inside,
                None => piece.outside_distance(&Point3::from(*local)),
            };
            best = best.min(d);
        }
        best
    }

    /// [`Solid::distance_to_point`] where it is below `limit`; otherwise some value of at
    /// least `limit` (the bounding sphere's distance: the exact query is left out where that
    /// is already `limit` or more). For the inner loops that only want a nearer distance.
    pub fn distance_to_point_below(
        &self,
        center: &Point3<f64>,
        p: &Point3<f64>,
        limit: f64,
    ) -> f64 {
        let (offset, bound) = self.bounding_sphere();
        let lower = (p - (center + offset)).norm() - bound;
        if lower >= limit {
            return lower;
        }
        self.distance_to_point(center, p)
    }

    /// The point of the solid centred on `center` nearest to `p` (`p` itself inside).
    pub fn nearest_point(&self, center: &Point3<f64>, p: &Point3<f64>) -> Point3<f64> {
        if self.sweep_m != Vector3::zeros() || matches!(self.kind, SolidKind::Hulls(_)) {
            // GJK's witness point on the nearest piece (no closed form for the sum or a hull).
            let ball = Ball::new(0.0);
            let pos12 = Isometry3::translation(p.x - center.x, p.y - center.y, p.z - center.z);
            let mut nearest = (f64::INFINITY, *p);
            for piece in 0..self.piece_count() {
                let me = Oriented {
                    solid: self,
                    piece,
                    swept: true,
                };
                match contact_support_map_support_map(&pos12, &me, &ball, FAR_M) {
                    Some(c) if c.dist > 0.0 => {
                        if c.dist < nearest.0 {
                            nearest = (c.dist, center + c.point1.coords);
                        }
                    }
                    _ => return *p,
                }
            }
            return nearest.1;
        }
        let local = self.rotation.inverse_transform_vector(&(p - center));
        let clamped = match &self.kind {
            SolidKind::Hulls(_) => unreachable!("answered above"),
            SolidKind::Cuboid { half_m } => Vector3::new(
                local.x.clamp(-half_m.x, half_m.x),
                local.y.clamp(-half_m.y, half_m.y),
                local.z.clamp(-half_m.z, half_m.z),
            ),
            SolidKind::Cylinder {
                half_length_m,
                radius_m,
            } => {
                let r = planar_norm(local.x, local.y);
                let k = if r > *radius_m { radius_m / r } else { 1.0 };
                Vector3::new(
                    local.x * k,
                    local.y * k,
                    local.z.clamp(-half_length_m, *half_length_m),
                )
            }
        };
        center + self.rotation * clamped
    }

    /// The unswept solid's surface as triangles, for drawing: vertices from its centre (world
    /// axes) and counter-clockwise triangles by index; a cylinder's side as `facets` flat
    /// pieces (3 … 256).
    pub fn surface(&self, facets: usize) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
        let turn = |v: Vector3<f64>| Point3::from(self.rotation * v);
        match &self.kind {
            SolidKind::Hulls(h) => {
                let mut vertices = Vec::new();
                let mut triangles = Vec::new();
                for piece in &h.pieces {
                    let base = vertices.len() as u32;
                    vertices.extend(piece.points.iter().map(|p| turn(p.coords)));
                    triangles.extend(piece.triangles.iter().map(|t| t.map(|i| base + i)));
                }
                (vertices, triangles)
            }
            SolidKind::Cuboid { half_m } => {
                let corner = |i: usize| {
                    let pick = |bit: usize, h: f64| if i & bit != 0 { h } else { -h };
                    turn(Vector3::new(
                        pick(1, half_m.x),
                        pick(2, half_m.y),
                        pick(4, half_m.z),
                    ))
                };
                let vertices = (0..8).map(corner).collect();
                // Two triangles per face (corner bits: x = 1, y = 2, z = 4).
                let faces: [[u32; 4]; 6] = [
                    [0, 2, 3, 1],
                    [4, 5, 7, 6],
                    [0, 1, 5, 4],
                    [2, 6, 7, 3],
                    [0, 4, 6, 2],
                    [1, 3, 7, 5],
                ];
                let triangles = faces
                    .iter()
                    .flat_map(|[a, b, c, d]| [[*a, *b, *c], [*a, *c, *d]])
                    .collect();
                (vertices, triangles)
            }
            SolidKind::Cylinder {
                half_length_m,
                radius_m,
            } => {
                let (half_length_m, radius_m) = (*half_length_m, *radius_m);
                let n = facets.clamp(3, 256);
                let mut vertices = Vec::with_capacity(2 * n + 2);
                for k in 0..n {
                    let th = k as f64 / n as f64 * std::f64::consts::TAU;
                    let (x, y) = (radius_m * th.cos(), radius_m * th.sin());
                    vertices.push(turn(Vector3::new(x, y, -half_length_m)));
                    vertices.push(turn(Vector3::new(x, y, half_length_m)));
                }
                vertices.push(turn(Vector3::new(0.0, 0.0, -half_length_m)));
                vertices.push(turn(Vector3::new(0.0, 0.0, half_length_m)));
                let (bottom, top) = (2 * n as u32, 2 * n as u32 + 1);
                let mut triangles = Vec::with_capacity(4 * n);
                for k in 0..n as u32 {
                    let next = (k + 1) % n as u32;
                    let (b0, t0, b1, t1) = (2 * k, 2 * k + 1, 2 * next, 2 * next + 1);
                    triangles.push([b0, b1, t1]);
                    triangles.push([b0, t1, t0]);
                    triangles.push([bottom, b1, b0]);
                    triangles.push([top, t0, t1]);
                }
                (vertices, triangles)
            }
        }
    }

    /// A cheap lower bound of the distance from the segment `a`–`b` to the solid centred on
    /// `center` (a broad phase before [`Solid::distance_to_segment`]): the largest gap
    /// between the segment's and the solid's extents along the solid's own axes (a slab
    /// test), and for a cylinder its axis's capsule's distance; a swept solid's bounding
    /// sphere's. At most the true distance where that is positive, and 0 or less where they
    /// may touch.
    pub fn segment_distance_lower(
        &self,
        center: &Point3<f64>,
        a: &Point3<f64>,
        b: &Point3<f64>,
    ) -> f64 {
        if self.sweep_m != Vector3::zeros() {
            let (offset, r) = self.bounding_sphere();
            return super::point_segment_distance(&(center + offset), a, b) - r;
        }
        let la = self.rotation.inverse_transform_vector(&(a - center));
        let lb = self.rotation.inverse_transform_vector(&(b - center));
        let slab = |i: usize, h: f64| {
            let (lo, hi) = (la[i].min(lb[i]), la[i].max(lb[i]));
            (lo - h).max(-h - hi)
        };
        match &self.kind {
            // The nearest piece's bound (its ball's or a face plane's).
            SolidKind::Hulls(h) => h
                .pieces
                .iter()
                .map(|piece| piece.segment_lower(&Point3::from(la), &Point3::from(lb)))
                .fold(f64::INFINITY, f64::min),
            SolidKind::Cuboid { half_m } => slab(0, half_m.x)
                .max(slab(1, half_m.y))
                .max(slab(2, half_m.z)),
            SolidKind::Cylinder {
                half_length_m,
                radius_m,
            } => {
                let h = *half_length_m;
                let axis = super::segment_segment_distance(
                    &Point3::from(la),
                    &Point3::from(lb),
                    &Point3::new(0.0, 0.0, -h),
                    &Point3::new(0.0, 0.0, h),
                ) - radius_m;
                slab(2, h).max(axis)
            }
        }
    }

    /// Signed distance from the segment `a`–`b` to the solid centred on `center`.
    pub fn distance_to_segment(
        &self,
        center: &Point3<f64>,
        a: &Point3<f64>,
        b: &Point3<f64>,
    ) -> f64 {
        if a == b {
            return self.distance_to_point(center, a);
        }
        if let (SolidKind::Cuboid { half_m }, true) = (&self.kind, self.sweep_m == Vector3::zeros())
        {
            let la = self.rotation.inverse_transform_vector(&(a - center));
            let lb = self.rotation.inverse_transform_vector(&(b - center));
            return segment_box_distance(&la, &(lb - la), half_m);
        }
        if let (SolidKind::Hulls(h), true) = (&self.kind, self.sweep_m == Vector3::zeros()) {
            return self.hulls_distance_to_segment(h, center, a, b);
        }
        let segment = Segment::new(Point3::from(a - center), Point3::from(b - center));
        self.gjk_distance_below(
            center,
            &segment,
            &Isometry3::translation(center.x, center.y, center.z),
            f64::INFINITY,
            f64::NEG_INFINITY,
        )
    }

    /// Signed distance between this solid (centred on `center`) and `other` posed by `pose`
    /// (world), by GJK and EPA.
    pub fn distance_to<S: SupportMap + ?Sized>(
        &self,
        center: &Point3<f64>,
        other: &S,
        pose: &Isometry3<f64>,
    ) -> f64 {
        self.gjk_distance_below(center, other, pose, f64::INFINITY, f64::NEG_INFINITY)
    }

    /// [`Solid::distance_to`] where it is below `limit` (m, positive); at or above it, a value
    /// of at least `limit` (a lower bound): GJK stops at the first separating direction that
    /// shows the shapes at least that far apart, and a mesh's pieces whose bounds are beyond
    /// it are not queried. For a caller that only keeps what is nearer than what it has.
    pub fn distance_to_below<S: SupportMap + ?Sized>(
        &self,
        center: &Point3<f64>,
        other: &S,
        pose: &Isometry3<f64>,
        limit: f64,
    ) -> f64 {
        self.gjk_distance_below(center, other, pose, limit, f64::NEG_INFINITY)
    }

    /// [`Solid::distance_to_below`] where that is at least `floor_m`; where it is below a
    /// `floor_m` of at least 0, some value below it: a piece found intersecting `other` (or
    /// touching it) gives a value just below 0, and how deep it reaches (EPA, a tenth of the
    /// Panda's pose checks on MotionBenchMaker) is not worked out — a caller that refuses
    /// what is below the floor never needs it.
    pub fn distance_to_above<S: SupportMap + ?Sized>(
        &self,
        center: &Point3<f64>,
        other: &S,
        pose: &Isometry3<f64>,
        floor_m: f64,
        limit: f64,
    ) -> f64 {
        self.gjk_distance_below(center, other, pose, limit, floor_m)
    }

    /// The least over the solid's pieces of [`Solid::piece_gjk`] (swept), exact below `limit`
    /// and at least `limit` at or above it (`f64::INFINITY`, or a limit not above zero:
    /// exact): a mesh's pieces nearest first by a lower bound (each piece's bounding ball
    /// against `other`'s support plane facing it, a separating axis), stopping at the first
    /// whose bound is no nearer than the nearest found.
    fn gjk_distance_below<S: SupportMap + ?Sized>(
        &self,
        center: &Point3<f64>,
        other: &S,
        pose: &Isometry3<f64>,
        limit: f64,
        floor_m: f64,
    ) -> f64 {
        let limit = if limit > 0.0 { limit } else { f64::INFINITY };
        let SolidKind::Hulls(h) = &self.kind else {
            return self.piece_gjk(0, true, center, other, pose, limit, floor_m);
        };
        let from = Point3::from(pose.translation.vector);
        let mut order = [(0.0f64, 0usize); MAX_HULL_PIECES];
        let n = h.pieces.len().min(MAX_HULL_PIECES);
        for (i, piece) in h.pieces.iter().take(n).enumerate() {
            let (c, r) = self.piece_ball(piece, center);
            let lower = match (c - from).try_normalize(1e-12) {
                Some(dir) => dir.dot(&(c - other.support_point(pose, &dir))) - r,
                None => f64::NEG_INFINITY,
            };
            order[i] = (lower, i);
        }
        let order = &mut order[..n];
        order.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        let mut best = limit;
        for &(lower, i) in order.iter() {
            if lower >= best || best < floor_m {
                break;
            }
            best = best.min(self.piece_gjk(i, true, center, other, pose, best, floor_m));
        }
        best
    }

    /// The mesh's pieces' signed distance to the segment `a`–`b`, unswept (a swept mesh's
    /// distance to a point is this of the segment back along the sweep): its pieces nearest
    /// first by
    /// a lower bound — the larger of the bounding ball's and the best face plane's (a plane
    /// with both ends beyond it by `m` keeps the whole segment `m` from the piece) — and
    /// GJK's only where that bound is below the nearest found.
    fn hulls_distance_to_segment(
        &self,
        h: &Hulls,
        center: &Point3<f64>,
        a: &Point3<f64>,
        b: &Point3<f64>,
    ) -> f64 {
        let la = Point3::from(self.rotation.inverse_transform_vector(&(a - center)));
        let lb = Point3::from(self.rotation.inverse_transform_vector(&(b - center)));
        let mut order = [(0.0f64, 0usize); MAX_HULL_PIECES];
        let n = h.pieces.len().min(MAX_HULL_PIECES);
        for (i, piece) in h.pieces.iter().take(n).enumerate() {
            order[i] = (piece.segment_lower(&la, &lb), i);
        }
        let order = &mut order[..n];
        order.sort_unstable_by(|x, y| x.0.total_cmp(&y.0));
        let segment = Segment::new(Point3::from(a - center), Point3::from(b - center));
        let pose = Isometry3::translation(center.x, center.y, center.z);
        let mut best = f64::INFINITY;
        for &(lower, i) in order.iter() {
            if lower >= best {
                break;
            }
            let d = match &h.pieces[i].cuboid {
                // A box: the closed form in its own frame.
                Some((frame, half)) => {
                    let (pa, pb) = (
                        frame.inverse_transform_point(&la),
                        frame.inverse_transform_point(&lb),
                    );
                    segment_box_distance(&pa.coords, &(pb - pa), half)
                }
                None => self.piece_gjk(i, false, center, &segment, &pose, best, f64::NEG_INFINITY),
            };
            best = best.min(d);
        }
        best
    }

    /// A ball (world) that holds `piece` of this solid centred on `center`, sweep included.
    fn piece_ball(&self, piece: &Hull, center: &Point3<f64>) -> (Point3<f64>, f64) {
        (
            center + self.rotation * piece.bound.0.coords + self.sweep_m / 2.0,
            piece.bound.1 + self.sweep_m.norm() / 2.0,
        )
    }

    /// GJK / EPA's signed distance between piece `piece` of this solid (centred on `center`),
    /// swept (`swept`) or as it is unswept, and `other` posed by `pose` (world); apart, the
    /// certified support-plane bound. Exact below `limit`, at least `limit` at or above it
    /// (GJK stops at a separating direction that shows it; `f64::INFINITY` or a limit not
    /// above zero: exact). Intersecting (or touching), EPA's depth — or just below 0 where
    /// `floor_m` is at least 0 (the caller only needs to know that it is below that), or
    /// where EPA finds none (the shapes do intersect: never reported as apart).
    #[allow(clippy::too_many_arguments)]
    fn piece_gjk<S: SupportMap + ?Sized>(
        &self,
        piece: usize,
        swept: bool,
        center: &Point3<f64>,
        other: &S,
        pose: &Isometry3<f64>,
        limit: f64,
        floor_m: f64,
    ) -> f64 {
        use parry3d_f64::query::epa::EPA;
        use parry3d_f64::query::gjk::{self, CSOPoint, GJKResult, VoronoiSimplex};
        // The solid's frame: its centre, world axes (`Oriented` applies the rotation).
        let pos12 = Isometry3::translation(-center.x, -center.y, -center.z) * pose;
        let me = Oriented {
            solid: self,
            piece,
            swept,
        };
        let prediction = if limit > 0.0 && limit < FAR_M {
            limit
        } else {
            FAR_M
        };
        // GJK from the centres' direction (as parry's contact query starts it).
        let dir = nalgebra::Unit::try_new(pos12.translation.vector, 1e-12)
            .unwrap_or_else(Vector3::x_axis);
        let mut simplex = VoronoiSimplex::new();
        simplex.reset(CSOPoint::from_shapes(&pos12, &me, other, &dir));
        match gjk::closest_points(&pos12, &me, other, prediction, true, &mut simplex) {
            // Apart: GJK's distance is within its tolerance above the truth (on a curved
            // support map such as a cylinder's rim, ~1e-5 relative). The support planes
            // normal to its direction are a certified lower bound — exact for any unit
            // direction, and tight to second order in the direction's error.
            GJKResult::ClosestPoints(p1, p2, normal) => {
                let n = normal.into_inner();
                let dist = (p2 - p1).dot(&n);
                if dist <= 0.0 {
                    return dist;
                }
                let nearest_other = other.support_point(&pos12, &-n);
                let farthest_mine = me.local_support_point(&n);
                (n.dot(&nearest_other.coords) - n.dot(&farthest_mine.coords)).min(dist)
            }
            GJKResult::NoIntersection(dir) | GJKResult::Proximity(dir) => {
                beyond_or_gap(&pos12, &me, other, &dir, prediction)
            }
            GJKResult::Intersection if floor_m >= 0.0 => -f64::MIN_POSITIVE,
            GJKResult::Intersection => EPA::new()
                .closest_points(&pos12, &me, other, &simplex)
                .map_or(-f64::MIN_POSITIVE, |(p1, p2, n)| {
                    (p2 - p1).dot(&n).min(-f64::MIN_POSITIVE)
                }),
        }
    }
}

/// The gap (m) between shape `a` and shape `b` (placed by `pos12`) along `n` or along `-n`,
/// the larger: the distance between their support planes normal to it, a lower bound on
/// their distance for any direction (not above 0 where it separates nothing).
pub(crate) fn support_gap<A: SupportMap + ?Sized, B: SupportMap + ?Sized>(
    pos12: &Isometry3<f64>,
    a: &A,
    b: &B,
    n: &Vector3<f64>,
) -> f64 {
    let along = |n: Vector3<f64>| {
        n.dot(&b.support_point(pos12, &-n).coords) - n.dot(&a.local_support_point(&n).coords)
    };
    along(*n).max(along(-*n))
}

/// What GJK's "farther than `limit`" answer (direction `dir`) certifies. Stopped at the
/// limit, its direction's support planes were found that far apart: `limit`. But parry's GJK
/// gives the same answer, along the x axis, when it gives up after 100 iterations: then the
/// direction is checked ([`support_gap`]) — at least `limit` apart, or only the gap, or, where
/// it separates nothing, just below 0, as if the shapes met (refused, never passed as apart).
pub(crate) fn beyond_or_gap<A: SupportMap + ?Sized, B: SupportMap + ?Sized>(
    pos12: &Isometry3<f64>,
    a: &A,
    b: &B,
    dir: &nalgebra::Unit<Vector3<f64>>,
    limit: f64,
) -> f64 {
    if *dir != Vector3::x_axis() {
        return limit;
    }
    let gap = support_gap(pos12, a, b, dir);
    if gap >= limit {
        limit
    } else if gap > 0.0 {
        gap
    } else {
        -f64::MIN_POSITIVE
    }
}

/// The point of the triangle `a b c` nearest to `p` (Ericson, *Real-Time Collision
/// Detection*, 5.1.5: by the Voronoi regions of its vertices, edges and face).
fn closest_on_triangle(
    p: &Point3<f64>,
    a: &Point3<f64>,
    b: &Point3<f64>,
    c: &Point3<f64>,
) -> Point3<f64> {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = va + vb + vc;
    if denom <= 0.0 {
        // Degenerate (zero area): its nearest edge end.
        return [a, b, c]
            .into_iter()
            .min_by(|x, y| (p - *x).norm_squared().total_cmp(&(p - *y).norm_squared()))
            .copied()
            .unwrap_or(*a);
    }
    a + ab * (vb / denom) + ac * (vc / denom)
}

/// Signed distance from the segment `a + s·d` (`s` in 0 … 1) to the box of half extents `h`
/// about the origin, in the box's frame — exact, in closed form.
///
/// Outside, the squared distance `Σ_i max(0, |a_i + s d_i| − h_i)²` is piecewise quadratic in
/// `s` between the (at most six) parameters where the segment crosses a face plane: each
/// piece's minimum is a quadratic's. Touching or inside, the signed distance
/// `max_i (|a_i + s d_i| − h_i)` is the maximum of six lines, whose least value over
/// `0 … 1` is at an end or where two of them cross.
fn segment_box_distance(a: &Vector3<f64>, d: &Vector3<f64>, h: &Vector3<f64>) -> f64 {
    let mut cuts = [0.0f64; 8];
    let mut n = 0;
    cuts[n] = 0.0;
    n += 1;
    for i in 0..3 {
        if d[i] != 0.0 {
            for plane in [-h[i], h[i]] {
                let s = (plane - a[i]) / d[i];
                if s > 0.0 && s < 1.0 {
                    cuts[n] = s;
                    n += 1;
                }
            }
        }
    }
    cuts[n] = 1.0;
    n += 1;
    let cuts = &mut cuts[..n];
    cuts.sort_by(f64::total_cmp);
    let excess_sq = |s: f64| -> f64 {
        (0..3)
            .map(|i| ((a[i] + s * d[i]).abs() - h[i]).max(0.0).powi(2))
            .sum()
    };
    let mut best = f64::INFINITY;
    for w in cuts.windows(2) {
        let (s0, s1) = (w[0], w[1]);
        let mid = 0.5 * (s0 + s1);
        // On this piece each axis is either within its slab or beyond one face: the excess
        // is `σ (a_i + s d_i) − h_i`, linear.
        let (mut num, mut den) = (0.0, 0.0);
        for i in 0..3 {
            let x = a[i] + mid * d[i];
            if x.abs() > h[i] {
                let sigma = x.signum();
                let (alpha, beta) = (sigma * a[i] - h[i], sigma * d[i]);
                num += alpha * beta;
                den += beta * beta;
            }
        }
        let s = if den > 0.0 {
            (-num / den).clamp(s0, s1)
        } else {
            s0
        };
        best = best.min(excess_sq(s)).min(excess_sq(s0)).min(excess_sq(s1));
    }
    // (Below 1e-10 m, rounding: decided by the depth below.)
    if best > 1e-20 {
        return best.sqrt();
    }
    // Touching or inside: the least of the convex `max_i (±(a_i + s d_i) − h_i)`.
    let line = |k: usize, s: f64| {
        let i = k / 2;
        let sign = if k.is_multiple_of(2) { 1.0 } else { -1.0 };
        sign * (a[i] + s * d[i]) - h[i]
    };
    let inside = |s: f64| (0..6).map(|k| line(k, s)).fold(f64::NEG_INFINITY, f64::max);
    let mut least = inside(0.0).min(inside(1.0));
    for j in 0..6 {
        for k in j + 1..6 {
            let (sj, sk) = (line(j, 1.0) - line(j, 0.0), line(k, 1.0) - line(k, 0.0));
            if sj != sk {
                let s = (line(k, 0.0) - line(j, 0.0)) / (sj - sk);
                if (0.0..=1.0).contains(&s) {
                    least = least.min(inside(s));
                }
            }
        }
    }
    least.min(0.0)
}

/// One convex piece of the solid (the solid itself but for a mesh) as a support map about
/// the solid's centre, in world axes (rotation and sweep applied).
struct Oriented<'a> {
    solid: &'a Solid,
    piece: usize,
    /// Whether the solid's sweep is applied (else the piece as it is, unswept).
    swept: bool,
}

impl SupportMap for Oriented<'_> {
    fn local_support_point(&self, dir: &Vector3<f64>) -> Point3<f64> {
        let s = self.solid;
        let d = s.rotation.inverse_transform_vector(dir);
        let local = match &s.kind {
            SolidKind::Hulls(h) => h.pieces[self.piece].local_support(&d),
            SolidKind::Cuboid { half_m } => Vector3::new(
                half_m.x.copysign(d.x),
                half_m.y.copysign(d.y),
                half_m.z.copysign(d.z),
            ),
            SolidKind::Cylinder {
                half_length_m,
                radius_m,
            } => {
                let r = planar_norm(d.x, d.y);
                let (x, y) = if r > 0.0 {
                    (d.x / r * radius_m, d.y / r * radius_m)
                } else {
                    (0.0, 0.0)
                };
                let half_length_m = *half_length_m;
                Vector3::new(x, y, half_length_m.copysign(d.z))
            }
        };
        let p = s.rotation * local;
        Point3::from(if self.swept && s.sweep_m.dot(dir) > 0.0 {
            p + s.sweep_m
        } else {
            p
        })
    }
}

#[cfg(test)]
mod tests {

    /// GJK's "farther than the limit" is taken at its word unless it came along the x axis
    /// (parry's answer when it gives up): then the support planes decide — at least the
    /// limit, the gap they show, or, where they separate nothing, just below 0.
    #[test]
    fn gjks_give_up_answer_is_checked_never_passed_as_apart() {
        let ball = Ball::new(0.5);
        let apart = Isometry3::translation(3.0, 0.0, 0.0); // 2 m gap along x
        let x = Vector3::x_axis();
        let y = Vector3::y_axis();
        assert_eq!(beyond_or_gap(&apart, &ball, &ball, &y, 0.1), 0.1);
        assert_eq!(beyond_or_gap(&apart, &ball, &ball, &x, 0.1), 0.1);
        let gap = beyond_or_gap(&apart, &ball, &ball, &x, 5.0);
        assert!((gap - 2.0).abs() < 1e-9, "{gap}");
        let touching = Isometry3::translation(0.5, 0.0, 0.0);
        assert!(beyond_or_gap(&touching, &ball, &ball, &x, 0.1) < 0.0);
        // Apart along y only: the x axis separates nothing.
        let beside = Isometry3::translation(0.0, 3.0, 0.0);
        assert!(beyond_or_gap(&beside, &ball, &ball, &x, 0.1) < 0.0);
        assert_eq!(beyond_or_gap(&beside, &ball, &ball, &y, 0.1), 0.1);
    }
    use super::*;
    use rand::{Rng, SeedableRng};

    fn tilted() -> UnitQuaternion<f64> {
        UnitQuaternion::from_euler_angles(0.3, -0.7, 1.1)
    }

    /// An independent signed distance: the solid sampled densely on its surface (outside) or
    /// the least distance to its faces (inside), in the solid's own frame.
    fn sampled_distance(s: &Solid, c: &Point3<f64>, p: &Point3<f64>) -> f64 {
        let local = s.rotation.inverse_transform_vector(&(p - c));
        let n = 120;
        let mut best = f64::INFINITY;
        let mut inside = true;
        let mut depth = f64::INFINITY;
        match s.kind {
            SolidKind::Cuboid { half_m } => {
                for k in 0..3 {
                    let v = local[k].abs() - half_m[k];
                    inside &= v < 0.0;
                    depth = depth.min(-v);
                }
                for i in 0..=n {
                    for j in 0..=n {
                        let (u, v) = (
                            i as f64 / n as f64 * 2.0 - 1.0,
                            j as f64 / n as f64 * 2.0 - 1.0,
                        );
                        for axis in 0..3 {
                            for sign in [-1.0, 1.0] {
                                let mut q = Vector3::zeros();
                                q[axis] = sign * half_m[axis];
                                q[(axis + 1) % 3] = u * half_m[(axis + 1) % 3];
                                q[(axis + 2) % 3] = v * half_m[(axis + 2) % 3];
                                best = best.min((local - q).norm());
                            }
                        }
                    }
                }
            }
            SolidKind::Cylinder {
                half_length_m,
                radius_m,
            } => {
                let r = planar_norm(local.x, local.y);
                inside = r < radius_m && local.z.abs() < half_length_m;
                depth = (radius_m - r).min(half_length_m - local.z.abs());
                for i in 0..=n {
                    let th = i as f64 / n as f64 * std::f64::consts::TAU;
                    for j in 0..=n {
                        let f = j as f64 / n as f64;
                        let z = -half_length_m + 2.0 * half_length_m * f;
                        let side = Vector3::new(radius_m * th.cos(), radius_m * th.sin(), z);
                        best = best.min((local - side).norm());
                        for zc in [-half_length_m, half_length_m] {
                            let cap =
                                Vector3::new(f * radius_m * th.cos(), f * radius_m * th.sin(), zc);
                            best = best.min((local - cap).norm());
                        }
                    }
                }
            }
            SolidKind::Hulls(_) => unreachable!("meshes are checked against parry's"),
        }
        if inside { -depth } else { best }
    }

    #[test]
    fn point_distances_match_a_dense_sampling_of_the_surface() {
        let c = Point3::new(0.4, -0.2, 0.3);
        let solids = [
            Solid::cuboid(Vector3::new(0.3, 0.1, 0.05), tilted()),
            Solid::cylinder(0.25, 0.06, tilted()),
        ];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for s in &solids {
            for _ in 0..60 {
                let p = c + Vector3::from_fn(|_, _| rng.random_range(-0.3..0.3));
                let exact = s.distance_to_point(&c, &p);
                let sampled = sampled_distance(s, &c, &p);
                // The sampling's grid is 2.5 mm at most: it overestimates by less than that.
                assert!(
                    exact <= sampled + 1e-9 && sampled - exact < 3e-3,
                    "{s:?} at {p}: {exact} vs sampled {sampled}"
                );
                if exact > 0.0 {
                    let q = s.nearest_point(&c, &p);
                    assert!(((p - q).norm() - exact).abs() < 1e-9);
                    assert!(s.distance_to_point(&c, &q).abs() < 1e-9);
                }
            }
        }
    }

    #[test]
    fn segment_distances_are_the_least_over_the_segment_and_signed_inside() {
        let c = Point3::new(0.0, 0.0, 0.5);
        let solids = [
            Solid::cuboid(Vector3::new(0.4, 0.2, 0.1), tilted()),
            Solid::cylinder(0.3, 0.08, tilted()),
        ];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for s in &solids {
            for _ in 0..60 {
                let a = c + Vector3::from_fn(|_, _| rng.random_range(-0.5..0.5));
                let b = c + Vector3::from_fn(|_, _| rng.random_range(-0.5..0.5));
                let d = s.distance_to_segment(&c, &a, &b);
                // (GJK's certified bound may sit a nanometre under a tight lower bound.)
                assert!(s.segment_distance_lower(&c, &a, &b) <= d.max(0.0) + 1e-8);
                let sampled = (0..=2000)
                    .map(|k| s.distance_to_point(&c, &(a + (b - a) * (k as f64 / 2000.0))))
                    .fold(f64::INFINITY, f64::min);
                if sampled > 0.0 {
                    assert!(
                        d <= sampled + 1e-9 && sampled - d < 1e-3,
                        "{d} vs {sampled}"
                    );
                } else {
                    assert!(d <= 1e-9, "a segment through the solid is at {d}");
                }
            }
        }
    }

    #[test]
    fn the_closed_form_segment_box_distance_is_gjks_outside_and_the_deepest_point_inside() {
        let c = Point3::new(0.2, 0.1, 0.4);
        let s = Solid::cuboid(Vector3::new(0.3, 0.2, 0.1), tilted());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for _ in 0..400 {
            let a = c + Vector3::from_fn(|_, _| rng.random_range(-0.4..0.4));
            let b = c + Vector3::from_fn(|_, _| rng.random_range(-0.4..0.4));
            let closed = s.distance_to_segment(&c, &a, &b);
            let sampled = (0..=4000)
                .map(|k| s.distance_to_point(&c, &(a + (b - a) * (k as f64 / 4000.0))))
                .fold(f64::INFINITY, f64::min);
            if closed > 0.0 {
                let seg = Segment::new(Point3::from(a - c), Point3::from(b - c));
                let gjk = s.gjk_distance_below(
                    &c,
                    &seg,
                    &Isometry3::translation(c.x, c.y, c.z),
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                );
                assert!((closed - gjk).abs() < 1e-9, "{closed} vs GJK {gjk}");
            }
            // The sampled minimum is within the sampling step of the exact one, never below.
            assert!(
                closed <= sampled + 1e-12 && sampled - closed < 2e-4,
                "{closed} vs {sampled}"
            );
        }
    }

    /// Two convex pieces of random points (an L of two blocks' worth), as a mesh solid.
    fn two_hulls() -> Solid {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        let mut piece = |lo: Vector3<f64>, hi: Vector3<f64>| {
            let points: Vec<Point3<f64>> = (0..40)
                .map(|_| Point3::from(Vector3::from_fn(|i, _| rng.random_range(lo[i]..hi[i]))))
                .collect();
            let (p, t) = parry3d_f64::transformation::convex_hull(&points);
            Hull::new(p, t).expect("a hull")
        };
        let a = piece(Vector3::new(0.0, 0.0, 0.0), Vector3::new(0.4, 0.1, 0.1));
        let b = piece(Vector3::new(0.0, 0.0, 0.0), Vector3::new(0.1, 0.1, 0.3));
        Solid::hulls(
            Arc::new(Hulls::new(vec![a, b]).expect("two pieces")),
            tilted(),
        )
    }

    #[test]
    fn mesh_distances_are_the_nearest_pieces_as_parry_measures_them() {
        use parry3d_f64::query::distance;
        use parry3d_f64::shape::ConvexPolyhedron;
        let s = two_hulls();
        let c = Point3::new(0.2, -0.1, 0.4);
        let SolidKind::Hulls(h) = &s.kind else {
            unreachable!()
        };
        let pose = Isometry3::from_parts(c.coords.into(), s.rotation);
        let parry: Vec<ConvexPolyhedron> = h
            .pieces
            .iter()
            .map(|p| ConvexPolyhedron::from_convex_hull(&p.points).expect("parry's hull"))
            .collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let (mut inside, mut outside) = (0, 0);
        for k in 0..300 {
            // Every other point among the pieces (in the mesh's frame), many of them inside.
            let a = if k % 2 == 0 {
                c + Vector3::from_fn(|_, _| rng.random_range(-0.5..0.5))
            } else {
                let hi = [0.4, 0.1, 0.3];
                c + s.rotation * Vector3::from_fn(|i, _| rng.random_range(0.0..hi[i]))
            };
            let b = a + Vector3::from_fn(|_, _| rng.random_range(-0.2..0.2));
            let ball = Ball::new(0.0);
            let at = |p: &Point3<f64>| Isometry3::translation(p.x, p.y, p.z);
            let want_point = parry
                .iter()
                .map(|h| distance(&pose, h, &at(&a), &ball).expect("supported"))
                .fold(f64::INFINITY, f64::min);
            let got = s.distance_to_point(&c, &a);
            if want_point > 0.0 {
                outside += 1;
                assert!(
                    got <= want_point + 1e-9 && want_point - got < 1e-6,
                    "point {a}: {got} vs parry {want_point}"
                );
                let q = s.nearest_point(&c, &a);
                assert!(((a - q).norm() - want_point).abs() < 1e-6);
            } else {
                inside += 1;
                assert!(got <= 0.0, "a point inside is at {got}");
            }
            let seg = Segment::new(a, b);
            let want = parry
                .iter()
                .map(|h| distance(&pose, h, &Isometry3::identity(), &seg).expect("supported"))
                .fold(f64::INFINITY, f64::min);
            let got = s.distance_to_segment(&c, &a, &b);
            assert!(s.segment_distance_lower(&c, &a, &b) <= got.max(0.0) + 1e-8);
            if want > 0.0 {
                assert!(
                    got <= want + 1e-9 && want - got < 1e-6,
                    "{got} vs parry {want}"
                );
            } else {
                assert!(got <= 1e-9, "a segment through the mesh is at {got}");
            }
        }
        assert!(
            inside > 20 && outside > 100,
            "{inside} inside, {outside} outside"
        );
        // The bounding sphere holds every vertex; the inscribed ball is inside a piece.
        let (offset, r) = s.bounding_sphere();
        for p in h.pieces.iter().flat_map(|p| &p.points) {
            assert!((s.rotation * p.coords - offset).norm() <= r + 1e-12);
        }
        assert!(s.inscribed_m() > 0.0 && s.inscribed_m() < 0.06);
        // Swept, it is the union of its copies along the sweep.
        let swept = s.swept_by(Vector3::new(0.15, -0.1, 0.05));
        for _ in 0..60 {
            let p = c + Vector3::from_fn(|_, _| rng.random_range(-0.5..0.5));
            let copies = (0..=400)
                .map(|k| s.distance_to_point(&(c + swept.sweep_m * (k as f64 / 400.0)), &p))
                .fold(f64::INFINITY, f64::min);
            let d = swept.distance_to_point(&c, &p);
            if copies > 1e-3 {
                assert!(d <= copies + 1e-9 && copies - d < 2e-3, "{d} vs {copies}");
            } else {
                assert!(d < 2e-3, "{d} vs {copies}");
            }
        }
        // A piece of its own is the same shape: its distance is never below the union's.
        let one = s.piece(1);
        assert_eq!(s.piece_count(), 2);
        assert_eq!(one.piece_count(), 1);
        let far = c + Vector3::new(0.3, 0.3, 0.3);
        assert!(one.distance_to_point(&c, &far) >= s.distance_to_point(&c, &far));
    }

    #[test]
    fn a_distance_is_exact_under_its_limit_a_bound_above_it_and_below_its_floor_only_below() {
        use parry3d_f64::shape::Cuboid;
        let solids = [
            two_hulls(),
            Solid::cuboid(
                Vector3::new(0.3, 0.1, 0.2),
                UnitQuaternion::from_euler_angles(0.3, -0.2, 0.7),
            ),
            Solid::cylinder(0.4, 0.06, UnitQuaternion::from_euler_angles(1.0, 0.2, 0.0)),
        ];
        let other = Cuboid::new(Vector3::new(0.05, 0.02, 0.08));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        let (mut under, mut over, mut early, mut inside) = (0, 0, 0, 0);
        for s in &solids {
            let c = Point3::new(0.2, -0.1, 0.4);
            for _ in 0..300 {
                let at = c + Vector3::from_fn(|_, _| rng.random_range(-0.6..0.6));
                let pose = Isometry3::from_parts(
                    at.coords.into(),
                    UnitQuaternion::from_euler_angles(
                        rng.random_range(-3.0..3.0),
                        rng.random_range(-1.5..1.5),
                        rng.random_range(-3.0..3.0),
                    ),
                );
                let exact = s.distance_to(&c, &other, &pose);
                let limit = rng.random_range(0.001..0.4);
                let got = s.distance_to_below(&c, &other, &pose, limit);
                if exact < limit {
                    under += 1;
                    assert!(
                        (got - exact).abs() < 1e-9,
                        "{got} for {exact} under {limit}"
                    );
                } else {
                    over += 1;
                    assert!(
                        got >= limit - 1e-12 && got <= exact + 1e-9,
                        "{got} for {exact} at or over {limit}"
                    );
                    // Stopped short of the exact distance (what the limit saves).
                    early += usize::from(got < exact - 1e-6);
                }
                // No limit (or one not above zero): exact.
                assert_eq!(s.distance_to_below(&c, &other, &pose, f64::INFINITY), exact);
                assert_eq!(s.distance_to_below(&c, &other, &pose, -0.1), exact);
                // With a floor: the same at or above it; below it, only below it (where the
                // shapes intersect, no depth worked out).
                let floor = rng.random_range(0.0..0.05);
                let above = s.distance_to_above(&c, &other, &pose, floor, limit);
                if exact >= floor + 1e-9 {
                    assert_eq!(above, got, "{above} for {exact} above the floor {floor}");
                } else {
                    // Some piece's distance (or its bound at the limit), or just below 0 for
                    // one that intersects: never below the solid's, nor below the limit.
                    assert!(
                        above < floor && above >= exact.min(limit) - 1e-9,
                        "{above} for {exact} below the floor {floor}"
                    );
                    inside += usize::from(exact < 0.0);
                }
                // No floor: exact below the limit, depth included.
                let unfloored = s.distance_to_above(&c, &other, &pose, f64::NEG_INFINITY, limit);
                assert_eq!(unfloored, got);
            }
        }
        assert!(
            under > 100 && over > 100 && early > over / 2 && inside >= 10,
            "{under} under, {over} over ({early} stopped early), {inside} intersecting"
        );
    }

    #[test]
    fn bad_hulls_are_refused_with_the_reason() {
        let flat = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
            Point3::new(1.0, 1.0, 0.0),
        ];
        let e = Hull::new(flat, vec![[0, 1, 2], [1, 3, 2]]).expect_err("flat");
        assert!(e.contains("no volume"), "{e}");
        let e = Hull::new(vec![Point3::origin(); 3], vec![[0, 1, 2]]).expect_err("too few");
        assert!(e.contains("4 to"), "{e}");
        let mut nan = vec![Point3::origin(); 4];
        nan[2].x = f64::NAN;
        assert!(Hull::new(nan, vec![[0, 1, 2]]).is_err());
        let cube =
            |i: u32| Point3::new(f64::from(i & 1), f64::from((i >> 1) & 1), f64::from(i >> 2));
        let e = Hull::new((0..8).map(cube).collect(), vec![[0, 1, 9]]).expect_err("index");
        assert!(e.contains("does not exist"), "{e}");
        assert!(Hulls::new(Vec::new()).is_err());
    }

    #[test]
    fn every_solid_lies_in_the_bounding_sphere_its_constructor_worked_out() {
        let c = Point3::new(0.1, 0.2, 0.3);
        let mesh = two_hulls();
        let solids = [
            Solid::cuboid(Vector3::new(0.1, 0.2, 0.3), tilted()),
            Solid::cylinder(0.4, 0.05, tilted()),
            mesh.clone(),
            mesh.piece(1),
            mesh.scaled(2.5),
            Solid::cylinder(0.4, 0.05, tilted()).swept_by(Vector3::new(0.3, 0.0, -0.2)),
            Solid::cuboid(Vector3::new(0.1, 0.2, 0.3), tilted())
                .swept_by(Vector3::new(0.2, -0.1, 0.05))
                .scaled(0.5),
        ];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for (k, solid) in solids.iter().enumerate() {
            let (offset, r) = solid.bounding_sphere();
            for _ in 0..400 {
                let p = c + Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0));
                let d = solid.distance_to_point(&c, &p);
                let sphere = (p - (c + offset)).norm() - r;
                assert!(
                    sphere <= d + 1e-9,
                    "solid {k}: the sphere cuts it ({sphere} > {d})"
                );
                // The solid's nearest point to `p` is inside the sphere too.
                let q = solid.nearest_point(&c, &p);
                assert!((q - (c + offset)).norm() <= r + 1e-9, "solid {k}");
            }
        }
    }

    #[test]
    fn a_swept_solid_is_the_union_of_its_copies_along_the_sweep() {
        let c = Point3::new(0.1, 0.2, 0.3);
        let s = Solid::cuboid(Vector3::new(0.1, 0.2, 0.3), tilted());
        let swept = s.swept_by(Vector3::new(0.2, -0.1, 0.05));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..40 {
            let p = c + Vector3::from_fn(|_, _| rng.random_range(-0.6..0.6));
            let copies = (0..=400)
                .map(|k| s.distance_to_point(&(c + swept.sweep_m * (k as f64 / 400.0)), &p))
                .fold(f64::INFINITY, f64::min);
            let d = swept.distance_to_point(&c, &p);
            if copies > 1e-3 {
                assert!(d <= copies + 1e-9 && copies - d < 2e-3, "{d} vs {copies}");
            }
            let (offset, r) = swept.bounding_sphere();
            assert!(
                (p - (c + offset)).norm() - r <= d + 1e-9,
                "the bound is below"
            );
        }
    }
}
