//! The links the TCP planners can take into account, for the re-plan of a TCP plan whose arm
//! motion collided ([`crate::motion`]).
//!
//! **Distal links.** With the tool orientation kept, the links after the last joint (flange,
//! tool) move rigidly with the TCP, and so does a shape of the link before it that lies on the
//! last joint's axis (the wrist capsule). For the TCP point, a sphere `(c, R)` meets such a
//! shape — the segment `[p + a, p + b]` of radius `r` — exactly when `p` is within `R + r` of the
//! segment `[c − a, c − b]`: each (sphere, distal shape) pair becomes a capsule obstacle moving
//! with the sphere ([`with_distal_links`]), and every point planner then avoids the distal links
//! as it avoids spheres.
//!
//! **Proximal links** (forearm, upper arm) depend on the IK solution: a hit becomes a keep-out
//! sphere for the TCP from the linearised clearance ([`keep_out`]). The whole-arm check still
//! covers every link.

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use super::arm::{ArmError, ArmOptions, start_configuration};
use super::collision::ArmShapes;
use super::ik::IkOptions;
use super::{Joints, Robot};
use crate::geometry::{Core, Obstacle, Scene, Solid};
use crate::plan::Problem;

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
pub fn distal_shapes(
    robot: &Robot,
    start: &Point3<f64>,
    options: &ArmOptions,
) -> Result<Vec<DistalShape>, ArmError> {
    let (q0, _) = start_configuration(robot, start, options)?;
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
            // A convex mesh piece is covered by its bounding capsule (conservative for the
            // planner; the whole-arm check uses the piece itself).
            let (a, b, r) = shape.bounding_capsule();
            let (a, b) = ((pose * a).coords, (pose * b).coords);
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

/// `problem` for the TCP point with the distal links taken into account: every obstacle becomes
/// one capsule obstacle per distal shape (module docs), plus itself inflated by the agent
/// radius; the agent radius becomes 0. Every new obstacle is inflated by the safety margin too.
/// Shapes contained in others (the tip's own sphere inside the tool's capsule) are dropped and
/// collinear touching shapes of one radius (tool and flange) merged first ([`simplify`]):
/// fewer obstacles, the same free space. Every core folds exactly (a point into a segment, a
/// segment into a flat box swept, a solid swept). Returns the
/// problem and, for each new obstacle, the index of the obstacle it came from.
pub fn with_distal_links(
    robot: &Robot,
    problem: &Problem,
    options: &ArmOptions,
) -> Result<(Problem, Vec<usize>), ArmError> {
    let margin = options.safety_margin_m;
    // The tip itself is the degenerate shape of the agent radius.
    let mut shapes = distal_shapes(robot, &problem.start, options)?;
    shapes.push(DistalShape {
        a: Vector3::zeros(),
        b: Vector3::zeros(),
        radius_m: problem.agent.radius_m,
    });
    let shapes = simplify(shapes);
    let mut obstacles = Vec::new();
    let mut origin = Vec::new();
    for (j, o) in problem.scene.obstacles.iter().enumerate() {
        for d in &shapes {
            obstacles.push(folded(o, d, o.radius_m + d.radius_m + margin));
            origin.push(j);
        }
    }
    let mut derived = problem.clone();
    derived.scene.obstacles = obstacles.into();
    derived.agent.radius_m = 0.0;
    Ok((derived, origin))
}

/// Obstacle `o` folded with the distal shape `d` (its segment `tcp + a … tcp + b`) for the
/// TCP, grown to `radius_m`: the TCP at `p` brings `d` within the radius of `o`'s core exactly
/// when `p` is within it of the core `C ⊕ [−a, −b]` — `C` moved by `−a` and swept along
/// `a − b`. A point becomes a segment; a segment a parallelogram (a flat box along it,
/// swept); a box the box swept ([`Solid::swept_by`]). Exact for those; a cylinder folds as
/// its capsule (its axis grown by its radius: over by at most the radius beyond each cap),
/// whose fold's distance to a point has a closed form — a swept cylinder's is GJK's, and the
/// local planner asks it at every predicted point.
fn folded(o: &Obstacle, d: &DistalShape, radius_m: f64) -> Obstacle {
    let sweep = d.a - d.b;
    if let Core::Solid(solid) = &o.core
        && let crate::geometry::SolidKind::Cylinder {
            half_length_m,
            radius_m: r,
        } = solid.kind
        && solid.sweep_m == Vector3::zeros()
    {
        let axis = solid.rotation * Vector3::new(0.0, 0.0, 2.0 * half_length_m);
        let capsule = Obstacle {
            radius_m: o.radius_m,
            motion: o.motion.shifted(&(-axis / 2.0)),
            core: Core::Segment(axis),
        };
        return folded(&capsule, d, radius_m + r);
    }
    let motion = o.motion.shifted(&-d.a);
    match &o.core {
        Core::Point => Obstacle::capsule(radius_m, sweep, motion),
        Core::Segment(axis) if sweep == Vector3::zeros() => {
            Obstacle::capsule(radius_m, *axis, motion)
        }
        Core::Segment(axis) => {
            // The segment as a box of zero width and height about its middle.
            let rotation =
                UnitQuaternion::rotation_between(&Vector3::x(), axis).unwrap_or_else(|| {
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI)
                });
            let flat = Solid::cuboid(Vector3::new(axis.norm(), 0.0, 0.0), rotation);
            Obstacle {
                radius_m,
                motion: motion.shifted(&(axis / 2.0)),
                core: Core::Solid(Arc::new(flat.swept_by(sweep))),
            }
        }
        Core::Solid(solid) => Obstacle {
            radius_m,
            motion,
            core: Core::Solid(Arc::new(solid.swept_by(sweep))),
        },
    }
}

/// `shapes` without those contained in another, and with collinear, touching or overlapping
/// shapes of equal radius merged into one — the same union.
///
/// Capsule `A` lies inside capsule `B` when both of `A`'s end points are within
/// `r_B − r_A` of `B`'s segment (the distance to a segment is convex along a segment).
pub fn simplify(mut shapes: Vec<DistalShape>) -> Vec<DistalShape> {
    let inside = |x: &DistalShape, y: &DistalShape| {
        crate::geometry::capsule_inside(
            (&x.a.into(), &x.b.into(), x.radius_m),
            (&y.a.into(), &y.b.into(), y.radius_m),
        )
    };
    loop {
        let mut changed = false;
        'pairs: for i in 0..shapes.len() {
            for j in 0..shapes.len() {
                if i == j {
                    continue;
                }
                if inside(&shapes[i], &shapes[j]) {
                    shapes.remove(i);
                    changed = true;
                    break 'pairs;
                }
                if let Some(m) = merged(&shapes[i], &shapes[j]) {
                    shapes[i] = m;
                    shapes.remove(j);
                    changed = true;
                    break 'pairs;
                }
            }
        }
        if !changed {
            return shapes;
        }
    }
}

/// The one capsule that is the union of `x` and `y`, if there is one: equal radii, segments on
/// one line, touching or overlapping.
fn merged(x: &DistalShape, y: &DistalShape) -> Option<DistalShape> {
    const EPS: f64 = 1e-9;
    if (x.radius_m - y.radius_m).abs() > EPS {
        return None;
    }
    let dir = x.b - x.a;
    let len = dir.norm();
    if len < EPS || (y.b - y.a).cross(&dir).norm() > EPS * len.max(1.0) {
        return None;
    }
    let u = dir / len;
    let on_line = |p: &Vector3<f64>| (p - x.a).cross(&u).norm() <= EPS;
    if !(on_line(&y.a) && on_line(&y.b)) {
        return None;
    }
    let t = |p: &Vector3<f64>| (p - x.a).dot(&u);
    let (ya, yb) = (t(&y.a).min(t(&y.b)), t(&y.a).max(t(&y.b)));
    if ya > len + EPS || yb < -EPS {
        return None;
    }
    let (lo, hi) = (ya.min(0.0), yb.max(len));
    Some(DistalShape {
        a: x.a + u * lo,
        b: x.a + u * hi,
        radius_m: x.radius_m,
    })
}

/// Whether link `link` is one of the distal links (module docs): rigid with the TCP, or the
/// link before the last joint (whose on-axis shapes are).
pub fn is_distal(robot: &Robot, link: usize) -> bool {
    robot
        .links
        .get(link)
        .is_some_and(|l| l.frame + 1 >= robot.last_joint_frame())
}

/// For a link hit that the distal capsules do not cover (a proximal link: forearm, elbow,
/// upper arm — their pose depends on the IK solution, not only on the TCP), a **keep-out
/// sphere for the TCP** that the next plan avoids, or `None` when `hit` is not a collision
/// with an obstacle or its clearance cannot be differentiated there.
///
/// The link's clearance to the obstacle, `f(p)`, as a function of the TCP position `p` (IK
/// warm-started from the colliding pose, the tool at its orientation there), is linearised at
/// the colliding TCP point `p₀` by central differences (`h` = 2 mm): the TCP must move
/// `ρ = (m − f(p₀)) / |∇f|` along `∇f` to clear by the margin `m` (at least 10 mm more than
/// the safety margin). The keep-out sphere has the obstacle's size seen through that gain,
/// `R = (r_obstacle + r_link) / |∇f|`, and its surface at `p₀ + ρ·∇f/|∇f|`; it moves with the
/// obstacle (its motion shifted). Repeated for each remaining hit, the re-plans converge on a
/// TCP path whose whole arm is clear — or the runner gives up and names the hit.
pub fn keep_out(
    robot: &Robot,
    scene: &Scene,
    hit: &ArmError,
    options: &ArmOptions,
) -> Option<Obstacle> {
    let shapes = ArmShapes::new(robot);
    let thickness = |link: usize| {
        robot.links[link]
            .shapes
            .iter()
            .map(super::Shape::thickness_m)
            .fold(0.0, f64::max)
    };
    match hit {
        ArmError::Collision {
            link_index,
            obstacle: Some(j),
            q_rad,
            t_s,
            ..
        } => {
            let obstacle = scene.obstacles.get(*j)?;
            let one = Scene {
                workspace: scene.workspace,
                obstacles: vec![obstacle.clone()].into(),
            };
            let mut scratch = ArmShapes::scratch(robot);
            // The tool as it is at the hit (the kept orientation, or where a turn has got to).
            let orientation = robot.tcp_pose(q_rad).rotation;
            let (center, radius) = linearised_keep_out(
                robot,
                &orientation,
                q_rad,
                |q| {
                    shapes.clearances(robot, q, &one, *t_s, &mut scratch);
                    scratch[*link_index].distance_m
                },
                options.safety_margin_m + 0.01,
                obstacle.inscribed_radius_m() + thickness(*link_index),
            )?;
            let now = obstacle.center_at(*t_s);
            Some(Obstacle::sphere(
                radius,
                obstacle.motion.shifted(&(center - now)),
            ))
        }
        // Two links too close: the same construction on their distance, a static keep-out
        // (self-collision does not depend on time).
        ArmError::SelfCollision {
            link_a_index,
            link_b_index,
            q_rad,
            at_goal: false,
            ..
        } => {
            let mut frames = [Isometry3::identity(); super::MAX_FRAMES];
            let n = robot.frame_count();
            // The tool as it is at the hit (the kept orientation, or where a turn has got to).
            let orientation = robot.tcp_pose(q_rad).rotation;
            let (center, radius) = linearised_keep_out(
                robot,
                &orientation,
                q_rad,
                |q| {
                    robot.frames(q, &mut frames[..n]);
                    shapes.pair_distance(&frames[..n], *link_a_index, *link_b_index)
                },
                robot.self_margin_m + 0.01,
                thickness(*link_a_index) + thickness(*link_b_index),
            )?;
            Some(Obstacle::fixed(center, radius))
        }
        _ => None,
    }
}

/// The keep-out sphere (centre, radius) for the TCP from a clearance `f(q)` that is too small
/// at `q_rad` ([`keep_out`]): `f` as a function of the TCP position (IK warm-started from
/// `q_rad`, the tool at `orientation`) linearised by central differences (h = 2 mm); the
/// surface `(wanted − f₀)/|∇f|` along `∇f` from the TCP, the radius `size / |∇f|`. `None` when
/// the IK fails nearby or `f` does not change with the TCP.
fn linearised_keep_out(
    robot: &Robot,
    orientation: &UnitQuaternion<f64>,
    q_rad: &Joints,
    mut clearance: impl FnMut(&Joints) -> f64,
    wanted_m: f64,
    size_m: f64,
) -> Option<(Point3<f64>, f64)> {
    let ik = IkOptions {
        restarts: 0,
        settle: false,
        ..IkOptions::default()
    };
    let mut f = |p: Point3<f64>| -> Option<f64> {
        let pose = Isometry3::from_parts(Translation3::from(p.coords), *orientation);
        let q = robot.solve_ik(&pose, q_rad, &ik).ok()?.q;
        Some(clearance(&q))
    };
    let p0 = Point3::from(robot.tcp_pose(q_rad).translation.vector);
    let f0 = f(p0)?;
    const H: f64 = 2e-3;
    let mut grad = Vector3::zeros();
    for axis in 0..3 {
        let mut d = Vector3::zeros();
        d[axis] = H;
        grad[axis] = (f(p0 + d)? - f(p0 - d)?) / (2.0 * H);
    }
    let gain = grad.norm();
    if !(gain.is_finite() && gain > 1e-3) {
        return None;
    }
    let rho = (wanted_m - f0).max(0.0) / gain;
    let radius = size_m / gain;
    Some((p0 + grad / gain * (rho - radius), radius))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn contained_shapes_are_dropped_and_collinear_ones_merged() {
        let z = |a: f64, b: f64, r: f64| DistalShape {
            a: Vector3::new(0.0, 0.0, a),
            b: Vector3::new(0.0, 0.0, b),
            radius_m: r,
        };
        // Tip sphere (inside the tool), tool, flange (touching the tool, same radius), wrist.
        let out = simplify(vec![
            z(0.0, 0.0, 0.02),
            z(0.0, 0.1, 0.02),
            z(0.1, 0.107, 0.02),
            z(0.125, 0.205, 0.05),
        ]);
        assert_eq!(out.len(), 2, "{out:?}");
        assert!(out.contains(&z(0.0, 0.107, 0.02)), "{out:?}");
        assert!(out.contains(&z(0.125, 0.205, 0.05)));
        // Parallel but off the line, or of another radius: kept apart.
        let apart = simplify(vec![
            z(0.0, 0.1, 0.02),
            DistalShape {
                a: Vector3::new(0.05, 0.0, 0.1),
                b: Vector3::new(0.05, 0.0, 0.2),
                radius_m: 0.02,
            },
            z(0.1, 0.2, 0.03),
        ]);
        assert_eq!(apart.len(), 3, "{apart:?}");
    }
}
