//! How far a body of the arm (the links on one frame) can move along a joint-space segment,
//! bounded from the poses at its ends: the joint-space planner's and the timed check's
//! travel bounds, tightened by where the body actually is.
//!
//! Under the straight joint-space segment from `q_a` to `q_b` (joint travels `T_j = |Δq_j|`),
//! a point `p` of body `f` moves at a rate of at most `Σ_j T_j · ρ_j`, with `ρ_j` the point's
//! distance from joint `j`'s axis anywhere on the segment. [`Robot::link_sweep_m`] bounds that
//! distance over every configuration (`R_f,j`: the fixed offsets from the joint to the body
//! plus the body's extent), which for the shoulder joints is the arm's whole reach, folded or
//! not. Here it is also bounded at the segment's ends: at `q_a` the body lies within its links'
//! spheres, so `ρ_j(q_a) ≤ r_f,j(q_a) = max_l (dist(c_l, axis_j) + r_l)`; along the segment
//! only the joints after `j` move the body relative to `j`'s axis, each by at most its own
//! travel bound, so everywhere on the segment
//!
//! `ρ_j ≤ min(R_f,j, r_f,j(q_a) + S_j, r_f,j(q_b) + S_j)`, `S_j = Σ_{k>j} R_f,k · T_k`,
//!
//! and the body moves at most `D_f = Σ_j T_j · ρ_j` ([`BodySweep::travel_m`]) — never more than
//! the configuration-free bound `Σ_j T_j R_f,j`. A folded arm's gripper, half a metre from the
//! base's axis where the configuration-free bound says a metre and a half, is certified along
//! segments up to three times as long.
//!
//! The same bound holds for a self pair's distance where a joint moves one link of the pair
//! and not the other: the moved link's distance from the axis bounds the rate
//! ([`Robot::pair_sweep_m`]), and its body's `ρ_j` bounds that distance.
//!
//! Allocation-free after [`BodySweep::new`].

use nalgebra::{Isometry3, Point3, Vector3};

use super::{Joints, MAX_DOF, MAX_FRAMES, Robot};

/// A frame, its links' bounding spheres and the largest of their configuration-free bounds.
type FrameLinks = (usize, Vec<(Point3<f64>, f64)>, Joints);

/// A body: the links with shapes on one frame.
#[derive(Debug, Clone, PartialEq)]
struct Body {
    frame: usize,
    /// A sphere holding all its links' bounding spheres, in the frame (centre, radius): one
    /// distance per joint and pose (the links' own spheres, ten on a Robotiq gripper's
    /// frame, cost more than they saved).
    sphere: (Point3<f64>, f64),
    /// The configuration-free bound `R_f,j` ([`Robot::link_sweep_m`], the largest of its links').
    sweep: Joints,
}

/// The bodies of a robot and where its joints' axes are, for the pose-dependent travel bounds
/// of the module docs. Built once per robot, at load ([`Robot::body_sweep`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BodySweep {
    bodies: Vec<Body>,
    /// Each link's body: its frame's (`None` for a frame without shapes).
    link_body: Vec<Option<usize>>,
    /// For each joint, the frame whose origin its axis passes through and the axis in it.
    axes: Vec<(usize, Vector3<f64>)>,
    dof: usize,
}

impl BodySweep {
    /// The bodies of `robot` with shapes, on frames below [`MAX_FRAMES`], in frame order.
    pub fn new(robot: &Robot) -> Self {
        // Each frame's links' spheres and the largest of their configuration-free bounds.
        let mut frames: Vec<FrameLinks> = Vec::new();
        for (l, link) in robot.links.iter().enumerate() {
            if link.shapes.is_empty() || link.frame >= MAX_FRAMES {
                continue;
            }
            let Some(sphere) = robot.collision.link_sphere(l) else {
                continue;
            };
            let r = &robot.link_sweep_m[l];
            match frames.iter_mut().find(|(f, _, _)| *f == link.frame) {
                Some((_, spheres, sweep)) => {
                    spheres.push(sphere);
                    for j in 0..sweep.len() {
                        sweep[j] = sweep[j].max(r[j]);
                    }
                }
                None => frames.push((link.frame, vec![sphere], *r)),
            }
        }
        frames.sort_by_key(|(f, _, _)| *f);
        let bodies: Vec<Body> = frames
            .into_iter()
            .map(|(frame, spheres, sweep)| {
                let centre = spheres
                    .iter()
                    .fold(Vector3::zeros(), |s, (c, _)| s + c.coords)
                    / spheres.len() as f64;
                let centre = Point3::from(centre);
                let radius = spheres
                    .iter()
                    .map(|(c, r)| (c - centre).norm() + r)
                    .fold(0.0, f64::max);
                Body {
                    frame,
                    sphere: (centre, radius),
                    sweep,
                }
            })
            .collect();
        let mut axes = vec![(usize::MAX, Vector3::z()); robot.dof()];
        let chain = vec![Isometry3::identity(); robot.frame_count()];
        for (frame, axis, j) in robot.joint_axes(&chain) {
            if let Some(a) = axes.get_mut(j) {
                *a = (frame, axis);
            }
        }
        let body_of_frame =
            |frame: usize| bodies.binary_search_by_key(&frame, |b: &Body| b.frame).ok();
        let link_body = robot
            .links
            .iter()
            .map(|link| body_of_frame(link.frame))
            .collect();
        Self {
            bodies,
            link_body,
            axes,
            dof: robot.dof(),
        }
    }

    /// Link `l`'s body: its frame's (`None` for a frame without shapes).
    pub fn body_of_link(&self, l: usize) -> Option<usize> {
        self.link_body.get(l).copied().flatten()
    }

    /// How many bodies.
    pub fn len(&self) -> usize {
        self.bodies.len()
    }

    /// Whether the robot has no body with shapes.
    pub fn is_empty(&self) -> bool {
        self.bodies.is_empty()
    }

    /// Body `i`'s frame.
    pub fn frame(&self, i: usize) -> usize {
        self.bodies[i].frame
    }

    /// Body `i`'s configuration-free bound `R_f,j` ([`Robot::link_sweep_m`]).
    pub fn sweep(&self, i: usize) -> &Joints {
        &self.bodies[i].sweep
    }

    /// Each body's `r_f,j` at the pose of `frames` ([`Robot::frames`]), at most its `R_f,j`
    /// (0 for a joint that does not move it), into `out` (one per body): each joint's axis
    /// and each body's sphere posed once.
    pub fn radii_at(&self, frames: &[Isometry3<f64>], out: &mut [Joints]) {
        let mut axes = [(Vector3::zeros(), Vector3::z()); MAX_DOF];
        for ((k, axis), world) in self.axes.iter().zip(axes.iter_mut()) {
            if let Some(at) = frames.get(*k) {
                *world = (at.translation.vector, at.rotation * axis);
            }
        }
        for (body, r) in self.bodies.iter().zip(out.iter_mut()) {
            *r = body.sweep;
            let Some(pose) = frames.get(body.frame) else {
                continue;
            };
            let (c, radius) = body.sphere;
            let c = (pose * c).coords;
            for (j, &(k, _)) in self.axes.iter().enumerate() {
                if body.sweep[j] > 0.0 && k <= body.frame && k < frames.len() {
                    let (o, u) = axes[j];
                    let v = c - o;
                    r[j] = r[j].min((v - u * v.dot(&u)).norm() + radius);
                }
            }
        }
    }

    /// Body `i`'s index among the bodies of frame `frame`, if it has shapes.
    pub fn body_of_frame(&self, frame: usize) -> Option<usize> {
        self.bodies.binary_search_by_key(&frame, |b| b.frame).ok()
    }

    /// The bound on how far the points of a body move along a joint path whose joints travel
    /// at most `travel` (each joint's total motion: a straight segment's `|Δq_j|`, or a
    /// spline's [`crate::robot::spline::Spline::travel`]), from the body's radii `ra`, `rb` at
    /// the ends ([`BodySweep::radii_at`]) and `sweep`, the configuration-free bounds of the
    /// points concerned (the body's own, [`BodySweep::sweep`], or one of its links',
    /// [`Robot::link_sweep_m`]): `Σ_j T_j ρ_j` of the module docs (m), and each joint's `ρ_j`
    /// into `rate`.
    pub fn travel_m(
        &self,
        sweep: &Joints,
        travel: &Joints,
        ra: &Joints,
        rb: &Joints,
        rate: &mut [f64; MAX_DOF],
    ) -> f64 {
        let (mut after, mut d) = (0.0, 0.0);
        for j in (0..self.dof).rev() {
            rate[j] = sweep[j].min(ra[j].min(rb[j]) + after);
            d += travel[j] * rate[j];
            after += sweep[j] * travel[j];
        }
        d
    }

    /// Body `i`'s radii at the midpoint of the segment (joint travels `travel`, radii `ra`,
    /// `rb` at its ends), bounded from the ends without its pose: half the segment from either.
    pub fn midpoint_radii(&self, i: usize, travel: &Joints, ra: &Joints, rb: &Joints) -> Joints {
        let sweep = &self.bodies[i].sweep;
        let mut out = *sweep;
        let mut after = 0.0;
        for j in (0..self.dof).rev() {
            out[j] = sweep[j].min(ra[j].min(rb[j]) + after / 2.0);
            after += sweep[j] * travel[j];
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::super::Shape;
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Points on every link's shapes (in its frame): a capsule's or a cylinder's ends pushed
    /// out by the radius in random directions, a sphere's surface, a convex piece's vertices.
    fn shape_points(robot: &Robot, rng: &mut ChaCha8Rng) -> Vec<(usize, Point3<f64>)> {
        let mut out = Vec::new();
        let unit = |rng: &mut ChaCha8Rng| {
            Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            )
            .normalize()
        };
        for link in &robot.links {
            for s in &link.shapes {
                match s {
                    Shape::Capsule { a, b, radius_m } | Shape::Cylinder { a, b, radius_m } => {
                        for _ in 0..4 {
                            out.push((link.frame, a + unit(rng) * *radius_m));
                            out.push((link.frame, b + unit(rng) * *radius_m));
                        }
                    }
                    Shape::Sphere { center, radius_m } => {
                        for _ in 0..4 {
                            out.push((link.frame, center + unit(rng) * *radius_m));
                        }
                    }
                    Shape::Convex { piece, .. } => {
                        out.extend(piece.points.iter().map(|p| (link.frame, *p)));
                    }
                }
            }
        }
        out
    }

    /// The bundled arm and two vendors' robots as published (meshes; the Panda's seven joints).
    fn robots() -> Vec<Robot> {
        let fixtures = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
        let vendor = |name: &str| {
            let dir = fixtures.join(name);
            Robot::load_with(
                &dir.join(format!("{name}.urdf")),
                &crate::robot::LoadOptions::with_package_paths(vec![dir.join("packages")]),
            )
            .expect("the fixture loads")
        };
        vec![
            Robot::bundled().expect("the bundled arm"),
            vendor("ur5e"),
            vendor("panda"),
        ]
    }

    #[test]
    fn no_point_of_a_body_moves_farther_than_its_pose_bound_which_is_often_far_tighter() {
        for robot in robots() {
            body_bounds_hold(&robot);
        }
    }

    fn body_bounds_hold(robot: &Robot) {
        let bodies = BodySweep::new(robot);
        assert!(bodies.len() >= 6, "{} bodies", bodies.len());
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let points = shape_points(robot, &mut rng);
        let body_of = |f: usize| (0..bodies.len()).find(|&i| bodies.frame(i) == f);
        let mut frames = vec![Isometry3::identity(); robot.frame_count()];
        let zeros = vec![Joints::zeros(robot.dof()); bodies.len()];
        let (mut ra, mut rb) = (zeros.clone(), zeros);
        let (mut tighter, mut trials) = (0, 0);
        let within = |rng: &mut ChaCha8Rng| {
            Joints::from_fn(robot.dof(), |j| {
                let joint = &robot.joints[j];
                rng.random_range(joint.lower_rad.max(-3.0)..=joint.upper_rad.min(3.0))
            })
        };
        for _ in 0..60 {
            let a = within(&mut rng);
            let step = rng.random_range(0.01..0.6);
            let b = Joints::from_fn(robot.dof(), |j| a[j] + step * rng.random_range(-1.0..1.0));
            let travel = a.zip_map(&b, |x, y| (y - x).abs());
            let at = |t: f64| Joints::from_fn(robot.dof(), |j| a[j] + (b[j] - a[j]) * t);
            robot.frames(&a, &mut frames);
            bodies.radii_at(&frames, &mut ra);
            robot.frames(&b, &mut frames);
            bodies.radii_at(&frames, &mut rb);
            // Each point's path length, over a fine sampling of the segment, and how far it
            // is from each joint's axis at the midpoint.
            let steps = 200;
            let mut moved = vec![0.0f64; points.len()];
            let mut last: Vec<Point3<f64>> = Vec::new();
            for s in 0..=steps {
                robot.frames(&at(s as f64 / steps as f64), &mut frames);
                let now: Vec<Point3<f64>> = points.iter().map(|(f, p)| frames[*f] * p).collect();
                for (k, m) in moved.iter_mut().enumerate() {
                    if let Some(l) = last.get(k) {
                        *m += (now[k] - l).norm();
                    }
                }
                last = now;
            }
            robot.frames(&at(0.5), &mut frames);
            let mut rate = [0.0; MAX_DOF];
            for i in 0..bodies.len() {
                let d = bodies.travel_m(bodies.sweep(i), &travel, &ra[i], &rb[i], &mut rate);
                let free = travel.dot(bodies.sweep(i));
                assert!(
                    d <= free + 1e-12,
                    "never looser than the configuration-free bound"
                );
                let mid = bodies.midpoint_radii(i, &travel, &ra[i], &rb[i]);
                for (k, (f, p)) in points.iter().enumerate() {
                    if body_of(*f) != Some(i) {
                        continue;
                    }
                    assert!(
                        moved[k] <= d + 1e-9,
                        "body {i}: a point moved {} > {d}",
                        moved[k]
                    );
                    for (j, &(frame, axis)) in bodies.axes.iter().enumerate() {
                        if frame > *f || bodies.sweep(i)[j] <= 0.0 {
                            continue;
                        }
                        let (o, u) = (
                            frames[frame].translation.vector,
                            frames[frame].rotation * axis,
                        );
                        let v = (frames[*f] * p).coords - o;
                        let rho = (v - u * v.dot(&u)).norm();
                        assert!(
                            rho <= mid[j] + 1e-9,
                            "body {i} joint {j}: {rho} > {}",
                            mid[j]
                        );
                    }
                }
                trials += 1;
                if d < 0.8 * free {
                    tighter += 1;
                }
            }
        }
        assert!(
            tighter * 8 > trials,
            "{}: {tighter} of {trials} bounds 20 % tighter (random poses; MotionBenchMaker's are often folded)",
            robot.name
        );
    }
}
