//! Convex solids an obstacle's core can be: boxes and cylinders (a real cell's tables, shelves,
//! posts and bins), oriented, and optionally swept along a segment.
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
//! planes along GJK's direction, never above the truth.

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use parry3d_f64::query::details::contact_support_map_support_map;
use parry3d_f64::shape::{Ball, Segment, SupportMap};

/// Beyond this distance (m) a GJK query is not refined: nothing in a cell is farther apart.
const FAR_M: f64 = 1e6;

/// A solid's shape in its own frame, centred on its origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SolidKind {
    /// A box with half its full sizes along its own x, y, z (each > 0).
    Cuboid { half_m: Vector3<f64> },
    /// A cylinder along its own z: half its length and its radius (each > 0).
    Cylinder { half_length_m: f64, radius_m: f64 },
}

/// A convex solid: its shape, the orientation of its own axes in the world, and a sweep (the
/// Minkowski sum with the segment from 0 to `sweep_m`, world frame; zero for the solid itself).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solid {
    pub kind: SolidKind,
    pub rotation: UnitQuaternion<f64>,
    pub sweep_m: Vector3<f64>,
}

impl Solid {
    /// A box of full sizes `size_m`, oriented by `rotation`.
    pub fn cuboid(size_m: Vector3<f64>, rotation: UnitQuaternion<f64>) -> Self {
        Self {
            kind: SolidKind::Cuboid {
                half_m: size_m / 2.0,
            },
            rotation,
            sweep_m: Vector3::zeros(),
        }
    }

    /// A cylinder of `length_m` along its own z and `radius_m`, oriented by `rotation`.
    pub fn cylinder(length_m: f64, radius_m: f64, rotation: UnitQuaternion<f64>) -> Self {
        Self {
            kind: SolidKind::Cylinder {
                half_length_m: length_m / 2.0,
                radius_m,
            },
            rotation,
            sweep_m: Vector3::zeros(),
        }
    }

    /// The same solid swept further along `extra_m` (world frame).
    pub fn swept_by(&self, extra_m: Vector3<f64>) -> Self {
        Self {
            sweep_m: self.sweep_m + extra_m,
            ..*self
        }
    }

    /// The solid with every length times `k` (> 0), about its centre.
    pub fn scaled(&self, k: f64) -> Self {
        Self {
            kind: match self.kind {
                SolidKind::Cuboid { half_m } => SolidKind::Cuboid { half_m: half_m * k },
                SolidKind::Cylinder {
                    half_length_m,
                    radius_m,
                } => SolidKind::Cylinder {
                    half_length_m: half_length_m * k,
                    radius_m: radius_m * k,
                },
            },
            rotation: self.rotation,
            sweep_m: self.sweep_m * k,
        }
    }

    /// The radius of the smallest sphere about the solid's centre that holds the unswept shape.
    fn shape_bound_m(&self) -> f64 {
        match self.kind {
            SolidKind::Cuboid { half_m } => half_m.norm(),
            SolidKind::Cylinder {
                half_length_m,
                radius_m,
            } => half_length_m.hypot(radius_m),
        }
    }

    /// A sphere that holds the solid (sweep included): its centre's offset from the obstacle's
    /// centre and its radius.
    pub fn bounding_sphere(&self) -> (Vector3<f64>, f64) {
        (
            self.sweep_m / 2.0,
            self.shape_bound_m() + self.sweep_m.norm() / 2.0,
        )
    }

    /// The radius of the largest ball inside the unswept shape (the §1b length scale).
    pub fn inscribed_m(&self) -> f64 {
        match self.kind {
            SolidKind::Cuboid { half_m } => half_m.min(),
            SolidKind::Cylinder {
                half_length_m,
                radius_m,
            } => half_length_m.min(radius_m),
        }
    }

    /// Signed distance from `p` to the solid centred on `center` (negative inside).
    pub fn distance_to_point(&self, center: &Point3<f64>, p: &Point3<f64>) -> f64 {
        if self.sweep_m != Vector3::zeros() {
            // `p` is within the box swept along `v` exactly where the segment `p … p − v` is
            // within the box: the closed form of a segment.
            if let SolidKind::Cuboid { half_m } = self.kind {
                let local = self.rotation.inverse_transform_vector(&(p - center));
                let back = self.rotation.inverse_transform_vector(&-self.sweep_m);
                return segment_box_distance(&local, &back, &half_m);
            }
            return self.gjk_distance(
                center,
                &Ball::new(0.0),
                &Isometry3::translation(p.x, p.y, p.z),
            );
        }
        let local = self.rotation.inverse_transform_vector(&(p - center));
        let (outside, inside) = match self.kind {
            SolidKind::Cuboid { half_m } => {
                let q = local.abs() - half_m;
                (q.map(|v| v.max(0.0)).norm(), q.max().min(0.0))
            }
            SolidKind::Cylinder {
                half_length_m,
                radius_m,
            } => {
                let dr = local.x.hypot(local.y) - radius_m;
                let dz = local.z.abs() - half_length_m;
                (dr.max(0.0).hypot(dz.max(0.0)), dr.max(dz).min(0.0))
            }
        };
        if outside > 0.0 { outside } else { inside }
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
        if self.sweep_m != Vector3::zeros() {
            // GJK's witness point on the solid (no closed form for the sum).
            let ball = Ball::new(0.0);
            let pos12 = Isometry3::translation(p.x - center.x, p.y - center.y, p.z - center.z);
            return match contact_support_map_support_map(&pos12, &Oriented(self), &ball, FAR_M) {
                Some(c) if c.dist > 0.0 => center + c.point1.coords,
                _ => *p,
            };
        }
        let local = self.rotation.inverse_transform_vector(&(p - center));
        let clamped = match self.kind {
            SolidKind::Cuboid { half_m } => Vector3::new(
                local.x.clamp(-half_m.x, half_m.x),
                local.y.clamp(-half_m.y, half_m.y),
                local.z.clamp(-half_m.z, half_m.z),
            ),
            SolidKind::Cylinder {
                half_length_m,
                radius_m,
            } => {
                let r = local.x.hypot(local.y);
                let k = if r > radius_m { radius_m / r } else { 1.0 };
                Vector3::new(
                    local.x * k,
                    local.y * k,
                    local.z.clamp(-half_length_m, half_length_m),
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
        match self.kind {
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
        match self.kind {
            SolidKind::Cuboid { half_m } => slab(0, half_m.x)
                .max(slab(1, half_m.y))
                .max(slab(2, half_m.z)),
            SolidKind::Cylinder {
                half_length_m,
                radius_m,
            } => {
                let h = half_length_m;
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
        if let (SolidKind::Cuboid { half_m }, true) = (self.kind, self.sweep_m == Vector3::zeros())
        {
            let la = self.rotation.inverse_transform_vector(&(a - center));
            let lb = self.rotation.inverse_transform_vector(&(b - center));
            return segment_box_distance(&la, &(lb - la), &half_m);
        }
        let segment = Segment::new(Point3::from(a - center), Point3::from(b - center));
        self.gjk_distance(
            center,
            &segment,
            &Isometry3::translation(center.x, center.y, center.z),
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
        self.gjk_distance(center, other, pose)
    }

    fn gjk_distance<S: SupportMap + ?Sized>(
        &self,
        center: &Point3<f64>,
        other: &S,
        pose: &Isometry3<f64>,
    ) -> f64 {
        // The solid's frame: its centre, world axes (`Oriented` applies the rotation).
        let pos12 = Isometry3::translation(-center.x, -center.y, -center.z) * pose;
        let me = Oriented(self);
        match contact_support_map_support_map(&pos12, &me, other, FAR_M) {
            None => FAR_M,
            // Apart: GJK's distance is within its tolerance above the truth (on a curved
            // support map such as a cylinder's rim, ~1e-5 relative). The support planes
            // normal to its direction are a certified lower bound — exact for any unit
            // direction, and tight to second order in the direction's error.
            Some(c) if c.dist > 0.0 => {
                let n = c.normal1.into_inner();
                let nearest_other = other.support_point(&pos12, &-n);
                let farthest_mine = me.local_support_point(&n);
                (n.dot(&nearest_other.coords) - n.dot(&farthest_mine.coords)).min(c.dist)
            }
            Some(c) => c.dist,
        }
    }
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

/// The solid as a support map about its centre, in world axes (rotation and sweep applied).
struct Oriented<'a>(&'a Solid);

impl SupportMap for Oriented<'_> {
    fn local_support_point(&self, dir: &Vector3<f64>) -> Point3<f64> {
        let s = self.0;
        let d = s.rotation.inverse_transform_vector(dir);
        let local = match s.kind {
            SolidKind::Cuboid { half_m } => Vector3::new(
                half_m.x.copysign(d.x),
                half_m.y.copysign(d.y),
                half_m.z.copysign(d.z),
            ),
            SolidKind::Cylinder {
                half_length_m,
                radius_m,
            } => {
                let r = d.x.hypot(d.y);
                let (x, y) = if r > 0.0 {
                    (d.x / r * radius_m, d.y / r * radius_m)
                } else {
                    (0.0, 0.0)
                };
                Vector3::new(x, y, half_length_m.copysign(d.z))
            }
        };
        let p = s.rotation * local;
        Point3::from(if s.sweep_m.dot(dir) > 0.0 {
            p + s.sweep_m
        } else {
            p
        })
    }
}

#[cfg(test)]
mod tests {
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
                let r = local.x.hypot(local.y);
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
                let gjk = s.gjk_distance(&c, &seg, &Isometry3::translation(c.x, c.y, c.z));
                assert!((closed - gjk).abs() < 1e-9, "{closed} vs GJK {gjk}");
            }
            // The sampled minimum is within the sampling step of the exact one, never below.
            assert!(
                closed <= sampled + 1e-12 && sampled - closed < 2e-4,
                "{closed} vs {sampled}"
            );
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
