//! From a TCP plan to an arm plan: the start configuration (the tool pointing as at the robot's
//! home pose, down for the bundled arm), the joint path (warm-started IK with the joint-jump
//! guard), its timing (static plans: time-optimal within the joint limits, rest to rest;
//! dynamic plans keep the local planner's timing and must stay within the joint limits) and the
//! whole-arm check of every pose against every obstacle at the time it is reached, with the
//! minimum clearance per link.
//!
//! A link that collides is a failure naming the link, the obstacle and the time
//! ([`ArmError::Collision`]); the runner then re-plans with the links taken into account
//! ([`with_distal_links`]) and fails only if that fails too.
//!
//! **Distal links.** With the tool orientation kept, the links after the last joint (flange,
//! tool) move rigidly with the TCP, and so does a shape of the link before it that lies on the
//! last joint's axis (the wrist capsule). For the TCP point, a sphere `(c, R)` meets such a
//! shape — the segment `[p + a, p + b]` of radius `r` — exactly when `p` is within `R + r` of the
//! segment `[c − a, c − b]`: each (sphere, distal shape) pair becomes a capsule obstacle moving
//! with the sphere, and every point planner then avoids the distal links as it avoids spheres.
//! The proximal links (forearm, upper arm) depend on the IK solution; the whole-arm check still
//! covers them.

use nalgebra::{Isometry3, Point3, Translation3, Vector3};

use super::collision::{ArmClearance, ArmShapes, Nearest};
use super::ik::{IkError, IkOptions};
use super::timing::{self, JointLimits, JointTrajectory};
use super::trajectory::{self, PathError, PathOptions};
use super::{DOF, HOME_RAD, Robot};
use crate::geometry::{Obstacle, Scene};
use crate::plan::{Plan, Problem};

/// A checked arm plan.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmPlan {
    pub trajectory: JointTrajectory,
    /// The smallest whole-arm clearance over the trajectory.
    pub min_clearance: ArmClearance,
    /// The smallest clearance of each link over the trajectory (index: link).
    pub per_link: Vec<ArmClearance>,
    /// Whether the TCP plan had to be redone with the distal links taken into account (or
    /// slowed down for the joint limits).
    pub replanned: bool,
}

/// Why a TCP plan did not become an arm plan.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ArmError {
    #[error("no IK solution for the start: {0}")]
    Start(IkError),
    #[error(transparent)]
    Path(#[from] PathError),
    #[error(
        "the timed plan exceeds the joint limits (velocity {velocity_ratio:.2}×, acceleration {acceleration_ratio:.2}× the limit)"
    )]
    JointLimits {
        velocity_ratio: f64,
        acceleration_ratio: f64,
    },
    #[error("link {link} reaches {nearest} at t = {t_s:.2} s (clearance {clearance_m:.4} m)")]
    Collision {
        link: String,
        nearest: String,
        t_s: f64,
        clearance_m: f64,
    },
    #[error("{first}; re-planning with the links taken into account failed too: {replan}")]
    ReplanFailed {
        first: Box<ArmError>,
        replan: String,
    },
}

impl ArmError {
    /// Stable code (as [`crate::plan::PlanError::code`]).
    pub fn code(&self) -> &'static str {
        match self {
            ArmError::Start(_) | ArmError::Path(PathError::NoIkSolution { .. }) => "NO_IK_SOLUTION",
            _ => "PLANNING_FAILED",
        }
    }

    /// Finer reason.
    pub fn reason(&self) -> &'static str {
        match self {
            ArmError::Start(_) => "NO_IK_SOLUTION",
            ArmError::Path(PathError::NoIkSolution { .. }) => "NO_IK_SOLUTION",
            ArmError::Path(PathError::JointJump { .. }) => "JOINT_JUMP",
            ArmError::JointLimits { .. } => "JOINT_LIMITS",
            ArmError::Collision { .. } => "ARM_COLLISION",
            ArmError::ReplanFailed { first, .. } => first.reason(),
        }
    }
}

/// The start configuration and kept tool orientation for a TCP starting at `start`.
fn start_configuration(
    robot: &Robot,
    start: &Point3<f64>,
) -> Result<([f64; DOF], nalgebra::UnitQuaternion<f64>), ArmError> {
    let home = robot.clamp(&HOME_RAD);
    let orientation = robot.tcp_pose(&home).rotation;
    let q0 = robot
        .solve_ik(
            &Isometry3::from_parts(Translation3::from(start.coords), orientation),
            &home,
            &IkOptions::default(),
        )
        .map_err(ArmError::Start)?
        .q;
    Ok((q0, orientation))
}

/// A shape that moves rigidly with the TCP: the segment `a`–`b` (offsets from the TCP in the
/// base frame) swept by `radius_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DistalShape {
    pub a: Vector3<f64>,
    pub b: Vector3<f64>,
    pub radius_m: f64,
}

/// The shapes that move rigidly with the TCP (module docs), at the start configuration for
/// `start`.
pub fn distal_shapes(robot: &Robot, start: &Point3<f64>) -> Result<Vec<DistalShape>, ArmError> {
    let (q0, _) = start_configuration(robot, start)?;
    let mut frames = [Isometry3::identity(); super::MAX_FRAMES];
    let n = robot.frame_count().min(frames.len());
    robot.frames(&q0, &mut frames[..n]);
    let tcp = frames[robot.links[robot.tcp_link].frame].translation.vector;
    // The frame of the last joint's child: links from there on are rigid with the TCP.
    let last_joint_frame = robot.last_joint_frame();
    let axis_origin = frames[last_joint_frame].translation.vector;
    let axis = robot.last_joint_axis_world(&frames[..n]);
    let on_axis = |p: &Vector3<f64>| (p - axis_origin).cross(&axis).norm() < 1e-9;
    let mut out = Vec::new();
    for link in &robot.links {
        let rigid = link.frame >= last_joint_frame;
        let parent_of_last = link.frame + 1 == last_joint_frame;
        for shape in &link.shapes {
            let pose = frames[link.frame];
            let (a, b, r) = match shape {
                super::Shape::Capsule { a, b, radius_m } => {
                    ((pose * a).coords, (pose * b).coords, *radius_m)
                }
                super::Shape::Sphere { center, radius_m } => {
                    let c = (pose * center).coords;
                    (c, c, *radius_m)
                }
            };
            if rigid || (parent_of_last && on_axis(&a) && on_axis(&b)) {
                out.push(DistalShape {
                    a: a - tcp,
                    b: b - tcp,
                    radius_m: r,
                });
            }
        }
    }
    Ok(out)
}

/// `problem` for the TCP point with the distal links taken into account: every sphere becomes
/// one capsule obstacle per distal shape (module docs), plus itself inflated by the agent
/// radius; the agent radius becomes 0. Returns the problem and, for each new obstacle, the
/// index of the sphere it came from.
pub fn with_distal_links(
    robot: &Robot,
    problem: &Problem,
) -> Result<(Problem, Vec<usize>), ArmError> {
    let distal = distal_shapes(robot, &problem.start)?;
    let mut obstacles = Vec::new();
    let mut origin = Vec::new();
    for (j, o) in problem.scene.obstacles.iter().enumerate() {
        obstacles.push(Obstacle {
            radius_m: o.radius_m + problem.agent.radius_m,
            ..o.clone()
        });
        origin.push(j);
        for d in &distal {
            obstacles.push(Obstacle {
                radius_m: o.radius_m + d.radius_m,
                motion: o.motion.shifted(&-d.a),
                axis_m: o.axis_m + d.a - d.b,
            });
            origin.push(j);
        }
    }
    let mut derived = problem.clone();
    derived.scene.obstacles = obstacles;
    derived.agent.radius_m = 0.0;
    Ok((derived, origin))
}

/// The robot's joint limits for timing (velocity from the URDF, acceleration from the side
/// file; a joint without one is given ten times its velocity limit per second, and says so in
/// the docs of the robot's README).
pub fn joint_limits(robot: &Robot) -> JointLimits {
    JointLimits {
        velocity_rad_s: std::array::from_fn(|j| robot.joints[j].velocity_rad_s),
        acceleration_rad_s2: std::array::from_fn(|j| {
            robot.joints[j]
                .acceleration_rad_s2
                .unwrap_or(10.0 * robot.joints[j].velocity_rad_s)
        }),
    }
}

/// Turns `plan` (TCP positions in the base frame, SI) into a checked arm plan. `scene` has the
/// obstacles' true radii (the links have their own shapes).
///
/// # Errors
/// [`ArmError`], naming the waypoint, joint, link, obstacle or time.
pub fn arm_plan(robot: &Robot, scene: &Scene, plan: &Plan) -> Result<ArmPlan, ArmError> {
    let start = plan.path.first().copied().unwrap_or_default();
    let (q0, orientation) = start_configuration(robot, &start)?;
    let limits = joint_limits(robot);
    let (path, t) = match &plan.times_s {
        Some(times) => {
            let jp = trajectory::to_joint_path(
                robot,
                &plan.path,
                times,
                &orientation,
                q0,
                &PathOptions::default(),
            )?;
            let (velocity_ratio, acceleration_ratio) =
                timing::limit_ratios(&jp.q, &jp.t_s, &limits);
            if velocity_ratio > 1.0 || acceleration_ratio > 1.0 {
                return Err(ArmError::JointLimits {
                    velocity_ratio,
                    acceleration_ratio,
                });
            }
            let t = jp.t_s.clone();
            (jp, t)
        }
        None => {
            let zeros = vec![0.0; plan.path.len()];
            let jp = trajectory::to_joint_path(
                robot,
                &plan.path,
                &zeros,
                &orientation,
                q0,
                &PathOptions::default(),
            )?;
            // Limits are validated when the robot loads, so timing cannot fail here.
            let t = timing::time_optimal(&jp.q, &limits).unwrap_or(zeros);
            (jp, t)
        }
    };
    let shapes = ArmShapes::new(robot);
    let mut scratch = ArmShapes::scratch(robot);
    let mut per_link = ArmShapes::scratch(robot);
    let mut clearance = Vec::with_capacity(path.q.len());
    let mut worst: Option<(ArmClearance, f64)> = None;
    for (q, t_s) in path.q.iter().zip(&t) {
        let c = shapes.clearances(robot, q, scene, *t_s, &mut scratch);
        for (best, now) in per_link.iter_mut().zip(&scratch) {
            if now.distance_m < best.distance_m {
                *best = *now;
            }
        }
        if worst.is_none_or(|(w, _)| c.distance_m < w.distance_m) {
            worst = Some((c, *t_s));
        }
        clearance.push(c.distance_m);
    }
    let (min_clearance, at) = worst.unwrap_or((scratch[0], 0.0));
    if min_clearance.distance_m <= 0.0 {
        return Err(ArmError::Collision {
            link: robot.links[min_clearance.link].name.clone(),
            nearest: match min_clearance.nearest {
                Nearest::Obstacle(j) => format!("obstacle {j}"),
                Nearest::Floor => "the floor".to_owned(),
            },
            t_s: at,
            clearance_m: min_clearance.distance_m,
        });
    }
    let q: Vec<[f64; DOF]> = path.q;
    Ok(ArmPlan {
        trajectory: JointTrajectory::from_samples(
            robot.joints.iter().map(|j| j.name.clone()).collect(),
            &q,
            &t,
            path.tcp,
            clearance,
        ),
        min_clearance,
        per_link,
        replanned: false,
    })
}
