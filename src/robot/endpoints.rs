//! The ends of an arm request, checked once before any planning: the start configuration and
//! the tool orientation kept along the motion, the goal's IK solution nearest it, the whole arm
//! at both (obstacles, floor, self), and the ball the TCP must stay in for the arm to follow
//! with that orientation ([`reach`]).

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use super::arm::{ArmError, ArmOptions};
use super::collision::{ArmClearance, ArmShapes, Nearest};
use super::ik::IkOptions;
use super::orientation::ToolOrientation;
use super::sweep::{self_clear, self_collision};
use super::{Joints, Robot};
use crate::geometry::Scene;

/// The start configuration and kept tool orientation for a TCP starting at `start`
/// ([`ArmOptions`]).
pub fn start_configuration(
    robot: &Robot,
    start: &Point3<f64>,
    options: &ArmOptions,
) -> Result<(Joints, UnitQuaternion<f64>), ArmError> {
    let home = robot.home();
    if let Some(q) = options.start_joints_rad {
        let pose = robot.tcp_pose(&q);
        let orientation = options.orientation.unwrap_or(pose.rotation);
        let off_m = (pose.translation.vector - start.coords).norm();
        let turned_rad = (pose.rotation.inverse() * orientation).angle();
        // Within twice the IK's own tolerances: joints solved for the start (the pipeline
        // passes its own on) match, a different pose does not.
        let ik = IkOptions::default();
        if off_m > 2.0 * ik.tolerance_m || turned_rad > 2.0 * ik.tolerance_rad {
            return Err(ArmError::StartMismatch {
                position_m: off_m,
                orientation_rad: turned_rad,
            });
        }
        return Ok((q, orientation));
    }
    let orientation = options
        .orientation
        .unwrap_or(robot.tcp_pose(&home).rotation);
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

/// The tool's orientation along a motion from `start` to `goal` (TCP positions) that starts
/// at `start_orientation` ([`start_configuration`]): turned to `options.goal_orientation`
/// where one is given, else kept.
pub fn tool_orientation(
    start_orientation: UnitQuaternion<f64>,
    options: &ArmOptions,
    start: &Point3<f64>,
    goal: &Point3<f64>,
) -> ToolOrientation {
    match options.goal_orientation {
        Some(g) => ToolOrientation::turning(start_orientation, g, *start, *goal),
        None => ToolOrientation::kept(start_orientation),
    }
}

/// How far inside the wrist's full stretch the TCP is kept (m): the last centimetres are an
/// elbow singularity where the IK converges slowly and joint speeds blow up.
pub const REACH_BACKOFF_M: f64 = 0.01;

/// The ball the TCP must stay in for the arm (at `q0` at the start) to reach it with the tool
/// at `orientation`, or `None` when the robot's geometry does not make it one.
///
/// With the tool orientation fixed, the wrist centre (the last-but-one joint's frame origin —
/// J5's of six, J6's of seven — on the last axis for a spherical wrist) is rigid with the TCP: `w = p + o`. It cannot get farther than
/// [`Robot::wrist_reach_m`] from the shoulder `s` (J2's frame origin), which J1 does not move
/// when it lies on J1's axis. So `|p − (s − o)| ≤ wrist_reach − REACH_BACKOFF_M` — widened to
/// contain `start` and `goal` if they are (reachably) in the back-off band. The local planners
/// and the baselines keep every point they predict or sample in the workspace, so with this
/// ball they no longer drive the TCP to where the arm is stretched out or cannot follow.
///
/// A turning tool ([`ToolOrientation`]) turns the wrist offset `o` about one fixed axis, so
/// the centres `s − o(f)` lie on a circular arc: the ball is centred at the middle `m` of
/// [`REACH_TURN_SAMPLES`] centres along it and shrunk by the farthest centre from `m` (plus
/// how far the arc strays between samples, `|o|·θ/(2N)`): every point of it is then within
/// reach at every orientation of the turn.
pub fn reach(
    robot: &Robot,
    q0: &Joints,
    orientation: &ToolOrientation,
    start: &Point3<f64>,
    goal: &Point3<f64>,
) -> Option<crate::geometry::Ball> {
    let mut frames = [Isometry3::identity(); super::MAX_FRAMES];
    let n = robot.frame_count().min(frames.len());
    robot.frames(q0, &mut frames[..n]);
    let (shoulder_frame, wrist_frame, base_frame) = (
        robot.joint_frame(1)?,
        robot.joint_frame(robot.dof() - 2)?,
        robot.joint_frame(0)?,
    );
    let on_axis = |p: &Vector3<f64>, frame: usize, axis: Vector3<f64>| {
        (p - frames[frame].translation.vector).cross(&axis).norm() < 1e-9
    };
    let shoulder = frames[shoulder_frame].translation.vector;
    let wrist = frames[wrist_frame].translation.vector;
    let last = robot.last_joint_frame();
    if !on_axis(
        &shoulder,
        base_frame,
        robot.joint_axis_world(0, &frames[..n])?,
    ) || !on_axis(&wrist, last, robot.last_joint_axis_world(&frames[..n]))
        || robot.wrist_reach_m <= REACH_BACKOFF_M
    {
        return None;
    }
    let tcp = frames[robot.links[robot.tcp_link].frame].translation.vector;
    let offset = wrist - tcp;
    let (center, spread_m) = if orientation.turns() {
        // The offset at the start's orientation, turned with the tool.
        let at_start = frames[robot.links[robot.tcp_link].frame].rotation;
        let center_at = |k: usize| {
            let o = orientation.at_fraction(k as f64 / REACH_TURN_SAMPLES as f64);
            shoulder - (o * at_start.inverse()) * offset
        };
        let mid = (center_at(0) + center_at(REACH_TURN_SAMPLES)) / 2.0;
        let farthest = (0..=REACH_TURN_SAMPLES)
            .map(|k| (center_at(k) - mid).norm())
            .fold(0.0, f64::max);
        let between = offset.norm() * orientation.turn_rad() / (2.0 * REACH_TURN_SAMPLES as f64);
        (Point3::from(mid), farthest + between)
    } else {
        (Point3::from(shoulder - offset), 0.0)
    };
    let inner_m = robot.wrist_reach_m - REACH_BACKOFF_M - spread_m;
    if inner_m <= 0.0 {
        return None;
    }
    let radius_m = inner_m
        .max((start - center).norm() + 1e-9)
        .max((goal - center).norm() + 1e-9);
    Some(crate::geometry::Ball { center, radius_m })
}

/// Centres sampled along a turning tool's arc of wrist centres ([`reach`]).
pub const REACH_TURN_SAMPLES: usize = 64;

/// The arm at the checked start and goal ([`check_endpoints`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Endpoints {
    pub start_rad: Joints,
    /// The goal's IK solution nearest the start configuration (a joint-space goal's own
    /// configuration).
    pub goal_rad: Joints,
    /// The tool's orientation along the motion: the start's, kept or turned to the goal's.
    pub orientation: ToolOrientation,
}

/// The swivel steps a seven-joint arm's goal pose may take along its self-motion to find a
/// clear elbow ([`check_endpoints`]): 0.1 rad each, up to 15 each way.
const GOAL_SWIVEL_STEP_RAD: f64 = 0.1;
const GOAL_SWIVEL_STEPS: usize = 15;

/// Before any planning: the arm at the start keeps the safety margin from every obstacle (at
/// t = 0) and the floor — else [`ArmError::Collision`] at t = 0 (`START_IN_COLLISION`) — and is
/// free of self-collision, as at the goal ([`ArmError::SelfCollision`]); the
/// goal can be reached with the goal's tool orientation (IK with restarts from the start
/// configuration) — else [`ArmError::Goal`]; and the arm there keeps the margin from the static
/// obstacles — else [`ArmError::GoalCollision`] (`GOAL_IN_COLLISION`). The goal pose checked is
/// the IK solution nearest the start configuration, the branch a warm-started path follows; for
/// a seven-joint arm whose elbow there collides, the nearest clear pose on its self-motion.
pub fn check_endpoints(
    robot: &Robot,
    scene: &Scene,
    start: &Point3<f64>,
    goal: &Point3<f64>,
    options: &ArmOptions,
) -> Result<Endpoints, ArmError> {
    let (q0, at_start) = start_configuration(robot, start, options)?;
    let orientation = tool_orientation(at_start, options, start, goal);
    let shapes = ArmShapes::new(robot);
    let mut scratch = ArmShapes::scratch(robot);
    let name = |c: &ArmClearance| match c.nearest {
        Nearest::Obstacle(j) => format!("obstacle {j}"),
        Nearest::Floor => "the floor".to_owned(),
    };
    let at_start = shapes.clearances(robot, &q0, scene, 0.0, &mut scratch);
    if !(at_start.distance_m >= options.safety_margin_m && at_start.distance_m > 0.0) {
        return Err(ArmError::Collision {
            link: robot.links[at_start.link].name.clone(),
            nearest: name(&at_start),
            t_s: 0.0,
            clearance_m: at_start.distance_m,
            margin_m: options.safety_margin_m,
            link_index: at_start.link,
            obstacle: match at_start.nearest {
                Nearest::Obstacle(j) => Some(j),
                Nearest::Floor => None,
            },
            q_rad: Box::new(q0),
        });
    }
    if let Some(s) = shapes.self_clearance(robot, &q0)
        && !self_clear(robot, &s)
    {
        return Err(self_collision(robot, &s, &q0, 0.0, false));
    }
    // Only the static obstacles: a moving one may pass the goal pose before or after.
    let fixed = scene.static_only();
    let qg = match options.goal_joints_rad {
        // A joint-space goal is the configuration itself (its TCP is `goal`).
        Some(qg) => qg,
        None => goal_configuration(
            robot,
            &shapes,
            &fixed,
            goal,
            orientation.goal(),
            &q0,
            options,
        )?,
    };
    if let Some(s) = shapes.self_clearance(robot, &qg)
        && !self_clear(robot, &s)
    {
        return Err(self_collision(robot, &s, &qg, 0.0, true));
    }
    let at_goal = shapes.clearances(robot, &qg, &fixed, 0.0, &mut scratch);
    if !(at_goal.distance_m >= options.safety_margin_m && at_goal.distance_m > 0.0) {
        // Index into the full scene's obstacles.
        let nearest = match at_goal.nearest {
            Nearest::Obstacle(j) => {
                let full = scene
                    .obstacles
                    .iter()
                    .enumerate()
                    .filter(|(_, o)| o.is_static());
                full.map(|(i, _)| i)
                    .nth(j)
                    .map_or_else(|| "an obstacle".to_owned(), |i| format!("obstacle {i}"))
            }
            Nearest::Floor => "the floor".to_owned(),
        };
        return Err(ArmError::GoalCollision {
            link: robot.links[at_goal.link].name.clone(),
            nearest,
            clearance_m: at_goal.distance_m,
            margin_m: options.safety_margin_m,
        });
    }
    Ok(Endpoints {
        start_rad: q0,
        goal_rad: qg,
        orientation,
    })
}

/// The goal configuration of a TCP goal: its IK solution with the goal's `orientation` nearest
/// the start `q0`; for a redundant arm whose elbow there is not clear of the static obstacles
/// `fixed` (or of itself), the nearest clear swivel along its self-motion.
fn goal_configuration(
    robot: &Robot,
    shapes: &ArmShapes,
    fixed: &Scene,
    goal: &Point3<f64>,
    orientation: UnitQuaternion<f64>,
    q0: &Joints,
    options: &ArmOptions,
) -> Result<Joints, ArmError> {
    let goal_pose = Isometry3::from_parts(Translation3::from(goal.coords), orientation);
    let qg = robot
        .solve_ik(&goal_pose, q0, &IkOptions::default())
        .map_err(ArmError::Goal)?
        .q;
    let mut scratch = ArmShapes::scratch(robot);
    let mut clear_at = |q: &Joints| {
        let c = shapes.clearances(robot, q, fixed, 0.0, &mut scratch);
        c.distance_m >= options.safety_margin_m
            && c.distance_m > 0.0
            && shapes
                .self_clearance(robot, q)
                .is_none_or(|s| self_clear(robot, &s))
    };
    if clear_at(&qg) {
        return Ok(qg);
    }
    Ok(robot
        .self_motion(
            &goal_pose,
            &qg,
            GOAL_SWIVEL_STEP_RAD,
            GOAL_SWIVEL_STEPS,
            &IkOptions::default(),
        )
        .into_iter()
        .find(|q| clear_at(q))
        .unwrap_or(qg))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_turning_tools_reach_ball_is_within_reach_at_every_orientation_of_the_turn() {
        let r = Robot::bundled().expect("loads");
        let start = Point3::new(0.3, -0.15, 0.25);
        let goal = Point3::new(0.35, 0.2, 0.3);
        let (q0, down) = start_configuration(&r, &start, &ArmOptions::default()).expect("start");
        let turned = down * UnitQuaternion::from_euler_angles(0.9, -0.6, 1.3);
        let turn = ToolOrientation::turning(down, turned, start, goal);
        let ball = reach(&r, &q0, &turn, &start, &goal).expect("a spherical wrist");
        let held = reach(&r, &q0, &ToolOrientation::kept(down), &start, &goal).expect("held");
        assert!(ball.radius_m < held.radius_m, "a turn narrows the ball");
        // The wrist centre (rigid with the tool) of a TCP on the ball's surface, at every
        // orientation of the turn, is within the wrist's reach of the shoulder.
        let mut frames = [Isometry3::identity(); crate::robot::MAX_FRAMES];
        let n = r.frame_count();
        r.frames(&q0, &mut frames[..n]);
        let shoulder = frames[r.joint_frame(1).expect("J2")].translation.vector;
        let wrist = frames[r.joint_frame(r.dof() - 2).expect("J5")]
            .translation
            .vector;
        let tcp = r.tcp_pose(&q0);
        let offset_tool = tcp.rotation.inverse() * (wrist - tcp.translation.vector);
        // The farthest TCP of the ball from `s − o·offset` is its centre's distance plus the
        // radius.
        let farthest = (0..=1000)
            .map(|k| {
                let o = turn.at_fraction(k as f64 / 1000.0);
                (ball.center.coords + o * offset_tool - shoulder).norm() + ball.radius_m
            })
            .fold(0.0, f64::max);
        assert!(
            farthest <= r.wrist_reach_m - REACH_BACKOFF_M + 1e-9,
            "{farthest}"
        );
        // And it is not needlessly small: some orientation and direction come close.
        assert!(
            farthest > r.wrist_reach_m - REACH_BACKOFF_M - 0.005,
            "{farthest}"
        );
    }

    #[test]
    fn the_reach_ball_keeps_the_tcp_where_the_arm_can_follow() {
        let r = Robot::bundled().expect("loads");
        // robots/README.md: shoulder to wrist centre at most a2 + sqrt(a3² + d4²).
        let full = 0.31 + (0.05f64 * 0.05 + 0.335 * 0.335).sqrt();
        assert!((r.wrist_reach_m - full).abs() < 1e-4, "{}", r.wrist_reach_m);
        let start = Point3::new(0.11, -0.155, 0.23);
        let goal = Point3::new(0.405, 0.185, 0.325);
        let (q0, _) = start_configuration(&r, &start, &ArmOptions::default()).expect("reachable");
        let (_, down) = start_configuration(&r, &start, &ArmOptions::default()).expect("start");
        let held = ToolOrientation::kept(down);
        let ball = reach(&r, &q0, &held, &start, &goal).expect("a spherical wrist");
        assert!((ball.radius_m - (full - REACH_BACKOFF_M)).abs() < 1e-4);
        // The tool points down: the wrist centre is 185 mm above the TCP, so the ball's centre
        // is 185 mm below the shoulder.
        assert!((ball.center - Point3::new(0.0, 0.0, 0.35 - 0.185)).norm() < 1e-9);
        let (q0, down) = start_configuration(&r, &start, &ArmOptions::default()).expect("start");
        for dir in [
            Vector3::x(),
            Vector3::y(),
            Vector3::new(1.0, 1.0, 0.5).normalize(),
        ] {
            let inside = ball.center + dir * (ball.radius_m - 1e-3);
            let pose = Isometry3::from_parts(Translation3::from(inside.coords), down);
            assert!(
                r.solve_ik(&pose, &q0, &IkOptions::default()).is_ok(),
                "{inside:?}"
            );
            let beyond = ball.center + dir * (full + 1e-3);
            let pose = Isometry3::from_parts(Translation3::from(beyond.coords), down);
            assert!(
                r.solve_ik(&pose, &q0, &IkOptions::default()).is_err(),
                "{beyond:?}"
            );
        }
    }
}
