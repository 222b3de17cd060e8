//! The whole-arm check of a timed joint path: the joint spline through it within the joint
//! limits, every trajectory point against every obstacle at the time it is reached, the floor
//! and the robot itself, and the motion between two points certified contact-free (`Sweep`).

use nalgebra::Point3;

use super::arm::{ArmError, ArmOptions, ArmPlan};
use super::collision::{ArmClearance, ArmShapes, Nearest, PREDICTION_M, SelfClearance};
use super::spline::Spline;
use super::timing::JointTrajectory;
use super::{Joints, Robot};
use crate::geometry::Scene;
use crate::plan::{PlanContext, Stage};

/// Bisection depth of the continuous check between two trajectory points (a segment is split
/// into at most 2¹² pieces before the check gives up and reports the bound as a collision).
const SWEEP_DEPTH: u32 = 12;

/// The checked arm plan of a joint path `q` at times `t` (TCP positions `tcp`): the joint
/// spline through them, within the joint limits — a `dynamic` plan keeps its times and fails
/// with [`ArmError::JointLimits`] beyond them, a static one is stretched uniformly into them —
/// and the whole-arm check of [`super::arm::arm_plan`] on every point and between them.
///
/// # Errors
/// [`ArmError::JointLimits`], [`ArmError::PositionLimits`], [`ArmError::Collision`],
/// [`ArmError::SelfCollision`], [`ArmError::Stopped`].
#[allow(clippy::too_many_arguments)]
pub fn checked_motion(
    robot: &Robot,
    scene: &Scene,
    q: &[Joints],
    t: &[f64],
    tcp: &[Point3<f64>],
    dynamic: bool,
    options: &ArmOptions,
    ctx: &PlanContext,
) -> Result<ArmPlan, ArmError> {
    let limits = options.limits(robot);
    let q0 = q.first().copied().unwrap_or_else(|| robot.home());
    // Strictly increasing times: a point at its predecessor's time is the same pose again
    // (a zero-length step of the path) and is dropped — never a velocity step.
    let mut q_pts = Vec::with_capacity(q.len());
    let mut t_pts = Vec::with_capacity(q.len());
    let mut tcp_pts = Vec::with_capacity(q.len());
    for ((q, t), p) in q.iter().zip(t).zip(tcp) {
        if t_pts.last().is_some_and(|last: &f64| *t <= *last) {
            continue;
        }
        q_pts.push(*q);
        t_pts.push(*t);
        tcp_pts.push(*p);
    }
    // The interpolation a controller replays (`spline`): its limits hold over the whole motion.
    let mut motion = Spline::through(&q_pts, &t_pts);
    let (velocity_ratio, acceleration_ratio) =
        motion.limit_ratios(&limits.velocity_rad_s, &limits.acceleration_rad_s2);
    if velocity_ratio > 1.0 || acceleration_ratio > 1.0 {
        if dynamic {
            // The local planner's timing is kept: the runner re-plans slower.
            return Err(ArmError::JointLimits {
                velocity_ratio,
                acceleration_ratio,
            });
        }
        // A static plan is stretched uniformly into the limits (a little: the time-optimal
        // timing is within them for its finite differences).
        motion = motion.slowed(velocity_ratio.max(acceleration_ratio.sqrt()) * (1.0 + 1e-9));
    }
    let t_pts = motion.times().to_vec();
    let lower = Joints::from_fn(robot.dof(), |j| robot.joints[j].lower_rad);
    let upper = Joints::from_fn(robot.dof(), |j| robot.joints[j].upper_rad);
    let (excess_rad, joint) = motion.position_excess(&lower, &upper);
    if excess_rad > 1e-9 {
        return Err(ArmError::PositionLimits {
            joint: robot.joints[joint].name.clone(),
            excess_rad,
        });
    }
    let path_q = q_pts;
    let t = t_pts;
    let shapes = ArmShapes::new(robot);
    let mut scratch = ArmShapes::scratch(robot);
    let mut per_link = ArmShapes::scratch(robot);
    let mut clearance = Vec::with_capacity(path_q.len());
    let mut sampled = Vec::with_capacity(path_q.len());
    let mut worst: Option<(ArmClearance, f64, Joints)> = None;
    ctx.check_at(Stage::Timing).map_err(ArmError::Stopped)?;
    for (q, t_s) in path_q.iter().zip(&t) {
        ctx.check_at(Stage::ArmCheck).map_err(ArmError::Stopped)?;
        let c = shapes.clearances(robot, q, scene, *t_s, &mut scratch);
        for (best, now) in per_link.iter_mut().zip(&scratch) {
            if now.distance_m < best.distance_m {
                *best = *now;
            }
        }
        if worst.is_none_or(|(w, _, _)| c.distance_m < w.distance_m) {
            worst = Some((c, *t_s, *q));
        }
        let own = shapes.self_clearance(robot, q);
        if let Some(s) = own
            && !self_clear(robot, &s)
        {
            return Err(self_collision(robot, &s, q, *t_s, false));
        }
        clearance.push(c.distance_m);
        sampled.push((c, own.map_or(PREDICTION_M, |s| s.distance_m)));
    }
    let collision =
        |c: ArmClearance, t_s: f64, q: Joints| collision_error(robot, options, c, t_s, q);
    let (min_clearance, at, at_q) = worst.unwrap_or((scratch[0], 0.0, q0));
    if !(min_clearance.distance_m >= options.safety_margin_m && min_clearance.distance_m > 0.0) {
        return Err(collision(min_clearance, at, at_q));
    }
    // Between trajectory points: certified contact-free (module docs of `Sweep`).
    let sweep = Sweep {
        robot,
        shapes: &shapes,
        scene,
        motion: &motion,
        margin_m: options.safety_margin_m,
        obstacle_speed_m_s: scene.max_speed_m_s(),
    };
    let mut continuous = min_clearance;
    for i in 1..path_q.len() {
        ctx.check_at(Stage::ArmCheck).map_err(ArmError::Stopped)?;
        let pose = |k: usize| Pose {
            q: path_q[k],
            t_s: t[k],
            clearance: sampled[k].0,
            self_m: sampled[k].1,
        };
        sweep
            .certify(
                &pose(i - 1),
                &pose(i),
                SWEEP_DEPTH,
                &mut scratch,
                &mut continuous,
            )
            .map_err(|hit| match hit {
                Hit::Environment(c, t_s, q) => collision(c, t_s, q),
                Hit::SelfPair(s, t_s, q) => self_collision(robot, &s, &q, t_s, false),
            })?;
    }
    Ok(ArmPlan {
        trajectory: JointTrajectory::from_spline(
            robot.joints.iter().map(|j| j.name.clone()).collect(),
            &motion,
            tcp_pts,
            clearance,
        ),
        min_clearance: continuous,
        per_link,
        replanned: false,
        fallback: None,
        motion,
    })
}

/// Whether a self-clearance keeps the robot's self margin (and is contact-free).
pub(super) fn self_clear(robot: &Robot, s: &SelfClearance) -> bool {
    s.distance_m > 0.0 && s.distance_m >= robot.self_margin_m
}

pub(super) fn self_collision(
    robot: &Robot,
    s: &SelfClearance,
    q: &Joints,
    t_s: f64,
    at_goal: bool,
) -> ArmError {
    ArmError::SelfCollision {
        link_a_index: s.link_a,
        link_b_index: s.link_b,
        q_rad: Box::new(*q),
        link_a: robot.links[s.link_a].name.clone(),
        link_b: robot.links[s.link_b].name.clone(),
        t_s,
        distance_m: s.distance_m,
        margin_m: robot.self_margin_m,
        at_goal,
    }
}

fn collision_error(
    robot: &Robot,
    options: &ArmOptions,
    c: ArmClearance,
    t_s: f64,
    q: Joints,
) -> ArmError {
    ArmError::Collision {
        link: robot.links[c.link].name.clone(),
        nearest: match c.nearest {
            Nearest::Obstacle(j) => format!("obstacle {j}"),
            Nearest::Floor => "the floor".to_owned(),
        },
        t_s,
        clearance_m: c.distance_m,
        margin_m: options.safety_margin_m,
        link_index: c.link,
        obstacle: match c.nearest {
            Nearest::Obstacle(j) => Some(j),
            Nearest::Floor => None,
        },
        q_rad: Box::new(q),
    }
}

/// A trajectory point for the continuous check.
struct Pose {
    q: Joints,
    t_s: f64,
    clearance: ArmClearance,
    /// The self-clearance (m; [`PREDICTION_M`] when no pair is checked).
    self_m: f64,
}

/// What the continuous check could not certify.
#[derive(Debug)]
enum Hit {
    Environment(ArmClearance, f64, Joints),
    SelfPair(SelfClearance, f64, Joints),
}

/// The continuous whole-arm check between trajectory points, on the motion a controller
/// replays (the joint spline, [`Spline`]).
///
/// Between two times `t_a` and `t_b`, joint `j` travels at most `T_j` (the spline's largest
/// speed there times the duration, [`Spline::travel`]), so no point of the arm moves farther
/// than `D_arm = Σ_j T_j · R_j` ([`Robot::sweep_radius_m`]) and no obstacle farther than
/// `D_obs = v_max · Δt`; the clearance anywhere between is at least
/// `max(c_a − s·D, c_b − (1 − s)·D)` with `D = D_arm + D_obs`, whose minimum over `s` is
/// `(c_a + c_b − D) / 2`. Two links move at most `2·D_arm` relative to each other, so the
/// self-clearance is bounded the same way with `D = 2·D_arm`. A piece is certified when its
/// obstacle bound keeps the **safety margin** (the margin holds on the whole motion, not only at
/// the points) and its self bound is positive; otherwise it is split at its midpoint (real
/// queries at the spline's pose there) and both halves are certified, to [`SWEEP_DEPTH`]
/// levels. A piece that cannot be certified is reported as a collision with its bound —
/// conservative, never silently accepted. The smallest certified bound is a lower bound on the
/// clearance over the whole motion (what `min_arm_clearance` reports).
struct Sweep<'a> {
    robot: &'a Robot,
    shapes: &'a ArmShapes,
    scene: &'a Scene,
    motion: &'a Spline,
    margin_m: f64,
    obstacle_speed_m_s: f64,
}

impl Sweep<'_> {
    fn certify(
        &self,
        a: &Pose,
        b: &Pose,
        depth: u32,
        scratch: &mut [ArmClearance],
        lowest: &mut ArmClearance,
    ) -> Result<(), Hit> {
        let travel = self.motion.travel(a.t_s, b.t_s);
        let arm_m: f64 = (0..self.robot.dof())
            .map(|j| travel[j] * self.robot.sweep_radius_m[j])
            .sum();
        let reach = arm_m + self.obstacle_speed_m_s * (b.t_s - a.t_s).abs();
        let bound = 0.5 * (a.clearance.distance_m + b.clearance.distance_m - reach);
        let self_bound = 0.5 * (a.self_m + b.self_m - 2.0 * arm_m);
        let nearer = if a.clearance.distance_m <= b.clearance.distance_m {
            a
        } else {
            b
        };
        if bound >= self.margin_m && bound > 0.0 && self_bound > 0.0 {
            if bound < lowest.distance_m {
                *lowest = ArmClearance {
                    distance_m: bound,
                    ..nearer.clearance
                };
            }
            return Ok(());
        }
        let t_mid = 0.5 * (a.t_s + b.t_s);
        let q = self.motion.at(t_mid).q;
        if depth == 0 {
            if !(bound >= self.margin_m && bound > 0.0) {
                return Err(Hit::Environment(
                    ArmClearance {
                        distance_m: bound,
                        ..nearer.clearance
                    },
                    t_mid,
                    nearer.q,
                ));
            }
            let s = self
                .shapes
                .self_clearance(self.robot, &q)
                .unwrap_or(SelfClearance {
                    distance_m: self_bound,
                    link_a: 0,
                    link_b: 0,
                });
            return Err(Hit::SelfPair(
                SelfClearance {
                    distance_m: self_bound,
                    ..s
                },
                t_mid,
                q,
            ));
        }
        let clearance = self
            .shapes
            .clearances(self.robot, &q, self.scene, t_mid, scratch);
        if !(clearance.distance_m >= self.margin_m && clearance.distance_m > 0.0) {
            return Err(Hit::Environment(clearance, t_mid, q));
        }
        let own = self.shapes.self_clearance(self.robot, &q);
        if let Some(s) = own
            && s.distance_m <= 0.0
        {
            return Err(Hit::SelfPair(s, t_mid, q));
        }
        let mid = Pose {
            q,
            t_s: t_mid,
            clearance,
            self_m: own.map_or(PREDICTION_M, |s| s.distance_m),
        };
        self.certify(a, &mid, depth - 1, scratch, lowest)?;
        self.certify(&mid, b, depth - 1, scratch, lowest)
    }
}

#[cfg(test)]
mod tests {
    use super::super::collision::tests::scene;
    use super::*;
    use crate::geometry::Obstacle;
    use nalgebra::{Isometry3, Vector3};
    use rand::{Rng, SeedableRng};

    #[test]
    fn no_shape_point_moves_farther_than_the_sweep_bound() {
        let r = Robot::bundled().expect("loads");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut frames_a = [Isometry3::identity(); super::super::MAX_FRAMES];
        let mut frames_b = frames_a;
        let n = r.frame_count();
        for _ in 0..2000 {
            let qa = Joints::from_fn(r.dof(), |_| rng.random_range(-2.0..2.0));
            let qb: Joints = Joints::from_fn(qa.len(), |j| qa[j] + rng.random_range(-0.2..0.2));
            r.frames(&qa, &mut frames_a[..n]);
            r.frames(&qb, &mut frames_b[..n]);
            let bound = r.travel_bound_m(&qa, &qb);
            for link in &r.links {
                for shape in &link.shapes {
                    // The shape's far points: out along the radius in every axis direction,
                    // or a convex piece's vertices.
                    let far: Vec<Point3<f64>> = match shape {
                        super::super::Shape::Capsule { b: p, radius_m, .. }
                        | super::super::Shape::Sphere {
                            center: p,
                            radius_m,
                        } => [Vector3::x(), Vector3::y(), Vector3::z()]
                            .iter()
                            .map(|d| p + d * *radius_m)
                            .collect(),
                        super::super::Shape::Convex { piece, .. } => piece.points.clone(),
                    };
                    for local in far {
                        let moved =
                            (frames_b[link.frame] * local - frames_a[link.frame] * local).norm();
                        assert!(moved <= bound + 1e-12, "{}: {moved} > {bound}", link.name);
                    }
                }
            }
        }
    }

    #[test]
    fn a_collision_between_two_clear_samples_is_caught() {
        let r = Robot::bundled().expect("loads");
        let shapes = ArmShapes::new(&r);
        let mut scratch = ArmShapes::scratch(&r);
        // Home: the forearm reaches out along +x. Turning J1 from −30° to +30° sweeps it through
        // a sphere at azimuth 0 that neither end pose touches.
        let a_q = Joints::from([
            -std::f64::consts::FRAC_PI_6,
            0.0,
            std::f64::consts::FRAC_PI_2,
            0.0,
            std::f64::consts::FRAC_PI_2,
            0.0,
        ]);
        let b_q = Joints::from([
            std::f64::consts::FRAC_PI_6,
            0.0,
            std::f64::consts::FRAC_PI_2,
            0.0,
            std::f64::consts::FRAC_PI_2,
            0.0,
        ]);
        let s = scene(vec![Obstacle::fixed(Point3::new(0.2, 0.0, 0.66), 0.03)]);
        let pose = |q: Joints, t_s: f64, scratch: &mut [ArmClearance]| Pose {
            q,
            t_s,
            clearance: shapes.clearances(&r, &q, &s, t_s, scratch),
            self_m: PREDICTION_M,
        };
        let a = pose(a_q, 0.0, &mut scratch);
        let b = pose(b_q, 1.0, &mut scratch);
        assert!(a.clearance.distance_m > 0.0 && b.clearance.distance_m > 0.0);
        let mid_q: Joints = Joints::from_fn(a_q.len(), |j| 0.5 * (a_q[j] + b_q[j]));
        assert!(pose(mid_q, 0.5, &mut scratch).clearance.distance_m < 0.0);
        // The replayed motion between the two poses (its midpoint is their mean).
        let motion = Spline::through(&[a_q, b_q], &[0.0, 1.0]);
        let sweep = Sweep {
            robot: &r,
            shapes: &shapes,
            scene: &s,
            motion: &motion,
            margin_m: 0.0,
            obstacle_speed_m_s: 0.0,
        };
        let mut lowest = a.clearance;
        let hit = sweep.certify(&a, &b, SWEEP_DEPTH, &mut scratch, &mut lowest);
        assert!(
            matches!(hit, Err(Hit::Environment(c, _, _)) if c.distance_m <= 0.0),
            "{hit:?}"
        );
        // Without the sphere the same sweep is certified.
        let free = scene(vec![]);
        let sweep = Sweep {
            scene: &free,
            ..sweep
        };
        let a = Pose {
            clearance: shapes.clearances(&r, &a_q, &free, 0.0, &mut scratch),
            ..a
        };
        let b = Pose {
            clearance: shapes.clearances(&r, &b_q, &free, 1.0, &mut scratch),
            ..b
        };
        let mut lowest = a.clearance;
        assert!(
            sweep
                .certify(&a, &b, SWEEP_DEPTH, &mut scratch, &mut lowest)
                .is_ok()
        );
        // The certified lower bound is below both end clearances and positive.
        assert!(lowest.distance_m > 0.0 && lowest.distance_m <= a.clearance.distance_m);
    }
}
