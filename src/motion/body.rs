//! The arm as the [`Body`] behind the tool tip ([`crate::plan::body`]): what SDS and the
//! dynamic window ask about the links, answered with the robot's kinematics and its real
//! collision geometry.
//!
//! - **Placing** the tip is the damped-least-squares IK with the tool's orientation there
//!   (kept, or turned by the tip's share of the way, [`ToolOrientation::at`]), warm
//!   started from the nearby posture, without restarts (a placement that needs one is a
//!   different branch of the IK, not a neighbour), and refused when a joint would jump more
//!   than [`MAX_PLACE_STEP_RAD`] (the same kind of guard as the conversion of a whole path,
//!   [`crate::robot::trajectory`]).
//! - **Probes** for SDS's energy: every collision shape of a link that moves, as its bounding
//!   capsule (capsules and spheres exactly, mesh pieces by the capsule that bounds them). They
//!   shape the path; safety is the exact check's.
//! - **Clearance** is the exact whole-arm query of the final check
//!   ([`crate::robot::collision::ArmShapes::min_clearance`]: every shape, meshes included,
//!   against every obstacle at the time, and the floor).
//! - **Travel bound** between two postures is `Σ_j |Δq_j| R_j` with the joints' sweep radii
//!   ([`Robot::sweep_radius_m`]): no point of the arm moves farther on the joint-space linear
//!   motion between them.

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Translation3, Vector3, Vector6};

use crate::geometry::Scene;
use crate::plan::body::{Body, MAX_BODY_JOINTS, Posture, Probe, ProbeRates};
use crate::robot::ik::IkOptions;
use crate::robot::kinematics::JointRates;
use crate::robot::trajectory::largest_step;
use crate::robot::{Joints, MAX_FRAMES, Robot, ToolOrientation};

/// Largest joint change (rad) a placement may make from the posture it starts from.
pub const MAX_PLACE_STEP_RAD: f64 = 0.3;

/// How close (m) a placement's TCP comes to the tip it is placed at: a tenth of a millimetre
/// (the arm's own trajectory solves to 1e-5 m; a placement is a planning estimate, and its
/// clearances are read against millimetres of margin).
pub const PLACE_TOLERANCE_M: f64 = 1e-4;

/// How close (rad) a placement's TCP comes to the tool's orientation there.
pub const PLACE_TOLERANCE_RAD: f64 = 1e-4;

/// An arm with its tool held at one orientation (or turned along the way), as the body behind
/// its TCP.
#[derive(Debug, Clone)]
pub struct ArmBody {
    robot: Arc<Robot>,
    orientation: ToolOrientation,
    start: Joints,
    margin_m: f64,
    /// The obstacles the arm must keep clear of (true radii).
    scene: Scene,
    ik: IkOptions,
    /// Probe capsules in their frames: (frame, axis ends, radius).
    probes: Vec<(usize, Point3<f64>, Point3<f64>, f64)>,
}

impl ArmBody {
    /// `robot` starting at `start_rad`, the tool at `orientation`, clearances from the
    /// obstacles of `scene` held to `margin_m`.
    pub fn new(
        robot: Arc<Robot>,
        start_rad: Joints,
        orientation: ToolOrientation,
        margin_m: f64,
        scene: Scene,
    ) -> Self {
        let base = robot.base_rigid_frame();
        let probes: Vec<(usize, Point3<f64>, Point3<f64>, f64)> = robot
            .links
            .iter()
            .filter(|l| l.frame > base)
            .flat_map(|link| {
                link.shapes.iter().map(|shape| {
                    let (a, b, r) = shape.bounding_capsule();
                    (link.frame, a, b, r)
                })
            })
            .collect();
        // A probe inside another of its frame adds nothing (the tool's ball about the TCP is
        // inside the tool cylinder's capsule): left out, the earlier of two equal ones kept.
        let probes = probes
            .iter()
            .enumerate()
            .filter(|&(i, &(f, a, b, r))| {
                !probes.iter().enumerate().any(|(k, &(g, c, d, s))| {
                    k != i
                        && g == f
                        && crate::geometry::capsule_inside((&a, &b, r), (&c, &d, s))
                        && (k < i || !crate::geometry::capsule_inside((&c, &d, s), (&a, &b, r)))
                })
            })
            .map(|(_, p)| *p)
            .collect();
        Self {
            robot,
            orientation,
            start: start_rad,
            margin_m,
            scene,
            ik: IkOptions {
                tolerance_m: PLACE_TOLERANCE_M,
                tolerance_rad: PLACE_TOLERANCE_RAD,
                ..IkOptions::warm_step()
            },
            probes,
        }
    }

    /// How many probe capsules cover the moving links.
    pub fn probe_count(&self) -> usize {
        self.probes.len()
    }

    /// The joint positions of a posture.
    pub fn joints(&self, posture: &Posture) -> Joints {
        Joints::from_fn(self.robot.dof(), |j| posture.0[j])
    }

    /// The posture of joint positions `q`.
    pub fn posture(q: &Joints) -> Posture {
        let mut p = [0.0; MAX_BODY_JOINTS];
        p[..q.len()].copy_from_slice(q);
        Posture(p)
    }
}

impl Body for ArmBody {
    fn start(&self) -> Posture {
        Self::posture(&self.start)
    }

    fn place(&self, tip: &Point3<f64>, from: &Posture) -> Option<Posture> {
        let q = self.joints(from);
        let target =
            Isometry3::from_parts(Translation3::from(tip.coords), self.orientation.at(tip));
        let s = self.robot.solve_ik(&target, &q, &self.ik).ok()?;
        (largest_step(&q, &s.q).1 <= MAX_PLACE_STEP_RAD).then(|| Self::posture(&s.q))
    }

    fn tip_rates(&self, posture: &Posture) -> Option<[Posture; 3]> {
        let (_, jac) = self.robot.jacobian(&self.joints(posture));
        let rates = JointRates::new(&jac, self.robot.dof())?;
        let rate = |k: usize| {
            let mut e = Vector6::zeros();
            e[k] = 1.0;
            Self::posture(&rates.solve(&e))
        };
        Some([rate(0), rate(1), rate(2)])
    }

    fn probes(&self, posture: &Posture, out: &mut Vec<Probe>) {
        let mut frames = [Isometry3::identity(); MAX_FRAMES];
        let n = self.robot.frame_count().min(MAX_FRAMES);
        self.robot.frames(&self.joints(posture), &mut frames[..n]);
        out.clear();
        out.extend(
            self.probes
                .iter()
                .map(|(f, a, b, r)| (frames[*f] * a, frames[*f] * b, *r)),
        );
    }

    /// A point `x` of frame `f` moves at `Σ_k q̇_j(k) z_k × (x − o_k)` over the joints `k`
    /// before `f` (axis `z_k` through `o_k`, both in the base frame).
    fn probe_rates(
        &self,
        posture: &Posture,
        rates: &[Posture; 3],
        near: &[bool],
        out: &mut Vec<ProbeRates>,
    ) {
        let mut frames = [Isometry3::identity(); MAX_FRAMES];
        let n = self.robot.frame_count().min(MAX_FRAMES);
        self.robot.frames(&self.joints(posture), &mut frames[..n]);
        out.resize(self.probes.len(), [[Vector3::zeros(); 2]; 3]);
        for ((frame, a, b, _), (rates_out, near)) in
            self.probes.iter().zip(out.iter_mut().zip(near))
        {
            if !*near {
                continue;
            }
            let ends = [frames[*frame] * a, frames[*frame] * b];
            *rates_out = [[Vector3::zeros(); 2]; 3];
            for (k, axis, j) in self.robot.joint_axes(&frames[..=*frame]) {
                let (z, o) = (frames[k] * axis, frames[k].translation.vector);
                for (e, end) in ends.iter().enumerate() {
                    let turn = z.cross(&(end.coords - o));
                    for (m, rate) in rates.iter().enumerate() {
                        rates_out[m][e] += turn * rate.0[j];
                    }
                }
            }
        }
    }

    fn clearance(&self, posture: &Posture, scene: &Scene, t_s: f64) -> f64 {
        self.robot
            .collision
            .min_clearance(&self.robot, &self.joints(posture), scene, t_s)
    }

    fn clearance_capped(&self, posture: &Posture, scene: &Scene, t_s: f64, cap_m: f64) -> f64 {
        self.robot.collision.min_clearance_capped(
            &self.robot,
            &self.joints(posture),
            scene,
            t_s,
            cap_m,
        )
    }

    fn travel_bound_m(&self, a: &Posture, b: &Posture) -> f64 {
        (0..self.robot.dof())
            .map(|j| (b.0[j] - a.0[j]).abs() * self.robot.sweep_radius_m[j])
            .sum()
    }

    fn margin_m(&self) -> f64 {
        self.margin_m
    }

    fn scene(&self) -> &Scene {
        &self.scene
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Obstacle, Scene, Workspace};

    fn bundled() -> ArmBody {
        let robot = Arc::new(Robot::bundled().expect("bundled arm"));
        let home = robot.home();
        let orientation = robot.tcp_pose(&home).rotation;
        let scene = Scene {
            workspace: Workspace::new(Point3::new(-2.0, -2.0, 0.0), Point3::new(2.0, 2.0, 2.0)),
            obstacles: Vec::new().into(),
        };
        ArmBody::new(
            robot,
            home,
            ToolOrientation::kept(orientation),
            0.005,
            scene,
        )
    }

    #[test]
    fn placing_the_tip_nearby_reaches_it_and_a_far_jump_is_refused() {
        let body = bundled();
        let start = body.start();
        let tcp = body.robot.tcp_pose(&body.joints(&start)).translation.vector;
        let near = Point3::from(tcp + nalgebra::Vector3::new(0.01, -0.01, 0.005));
        let placed = body.place(&near, &start).expect("1.5 cm away");
        let reached = body
            .robot
            .tcp_pose(&body.joints(&placed))
            .translation
            .vector;
        assert!((reached - near.coords).norm() < 1e-4);
        // Behind the base: reachable only by swinging the whole arm round, not from here.
        let behind = Point3::new(-tcp.x, -tcp.y, tcp.z);
        assert!(body.place(&behind, &start).is_none());
    }

    #[test]
    fn probe_rates_are_the_probes_derivatives_along_the_tip_rates() {
        let body = bundled();
        let mut q = body.robot.home();
        q[1] += 0.3;
        q[2] -= 0.4;
        q[4] += 0.5;
        let posture = ArmBody::posture(&q);
        let rates = body.tip_rates(&posture).expect("away from singularities");
        let mut at = Vec::new();
        body.probes(&posture, &mut at);
        let near: Vec<bool> = (0..at.len()).map(|i| i % 2 == 0).collect();
        let mut v = Vec::new();
        body.probe_rates(&posture, &rates, &near, &mut v);
        assert_eq!(v.len(), at.len());
        let h = 1e-6;
        let mut moved = Vec::new();
        let mut checked = 0;
        for (k, rate) in rates.iter().enumerate() {
            let mut p = posture;
            for (x, r) in p.0.iter_mut().zip(rate.0) {
                *x += r * h;
            }
            body.probes(&p, &mut moved);
            for (i, ((a0, b0, _), (a1, b1, _))) in at.iter().zip(&moved).enumerate() {
                if !near[i] {
                    continue;
                }
                let (da, db) = ((a1 - a0) / h, (b1 - b0) / h);
                assert!(
                    (da - v[i][k][0]).norm() < 1e-4,
                    "probe {i} axis {k}: {da} vs {}",
                    v[i][k][0]
                );
                assert!(
                    (db - v[i][k][1]).norm() < 1e-4,
                    "probe {i} axis {k}: {db} vs {}",
                    v[i][k][1]
                );
                checked += 1;
            }
        }
        assert!(checked >= 3);
    }

    #[test]
    fn probes_follow_the_links_and_the_clearance_sees_an_obstacle_by_the_forearm() {
        let body = bundled();
        let start = body.start();
        let mut probes = Vec::new();
        body.probes(&start, &mut probes);
        assert_eq!(probes.len(), body.probe_count());
        assert!(!probes.is_empty());
        // A sphere put on a probe (not at the tip) touches the arm there.
        let (c, _, r) = probes[probes.len() / 3];
        let scene = |center: Point3<f64>| Scene {
            workspace: Workspace::new(Point3::new(-2.0, -2.0, -2.0), Point3::new(2.0, 2.0, 2.0)),
            obstacles: vec![Obstacle::fixed(center, 0.02)].into(),
        };
        assert!(body.clearance(&start, &scene(c), 0.0) < -r);
        // Far from everything, what is nearest is the floor.
        let far = body.clearance(&start, &scene(Point3::new(1.9, 1.9, 1.9)), 0.0);
        let mut floor_only = scene(Point3::origin());
        floor_only.obstacles.clear();
        assert!(
            far > 0.0 && far == body.clearance(&start, &floor_only, 0.0),
            "{far}"
        );
        // No probe moves farther than the travel bound between two postures.
        let tcp = body.robot.tcp_pose(&body.joints(&start)).translation.vector;
        let moved = body
            .place(
                &Point3::from(tcp + nalgebra::Vector3::new(-0.03, 0.04, -0.02)),
                &start,
            )
            .expect("5 cm away");
        let mut after = Vec::new();
        body.probes(&moved, &mut after);
        let bound = body.travel_bound_m(&start, &moved);
        let largest = probes
            .iter()
            .zip(&after)
            .map(|(a, b)| (a.0 - b.0).norm().max((a.1 - b.1).norm()))
            .fold(0.0, f64::max);
        assert!(largest > 0.01 && largest <= bound, "{largest} vs {bound}");
    }
}
