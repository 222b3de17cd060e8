//! Cartesian TCP path → joint path: every waypoint solved in order by the DLS IK, warm-started
//! from the previous solution, the tool keeping one orientation (the start's, by default).
//!
//! The joint-jump guard: where any joint would move more than `max_joint_step_rad` between two
//! consecutive samples, the Cartesian segment is subdivided (halved, up to `max_subdivisions`
//! times) and its pieces solved in order; if that cannot bring every step under the threshold
//! the conversion fails naming the waypoint and the joint ([`PathError::JointJump`]) — a wrist
//! flip is never returned. Subdivided samples get times interpolated linearly. Where the warm
//! start misses, a cold solve with restarts is tried (its solution held to the same guard); a
//! waypoint without any solution fails with the IK's diagnosis ([`super::ik::IkFailure`]: out
//! of reach within the limits, a named joint limit, or the orientation).

use nalgebra::{Isometry3, Point3, Translation3};

use super::ik::{IkError, IkOptions};
use super::orientation::ToolOrientation;
use super::{Joints, Robot};
use crate::plan::{PlanContext, Stage};

/// Settings of the conversion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathOptions {
    pub ik: IkOptions,
    /// Largest change of any joint between consecutive samples (rad). Default 0.1.
    pub max_joint_step_rad: f64,
    /// Halvings allowed per segment. Default 6 (64 pieces).
    pub max_subdivisions: u32,
}

impl Default for PathOptions {
    fn default() -> Self {
        Self {
            ik: IkOptions {
                restarts: 0,
                settle: false,
                diagnose: false,
                ..IkOptions::default()
            },
            max_joint_step_rad: 0.1,
            max_subdivisions: 6,
        }
    }
}

/// Why a path could not be turned into joint positions.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PathError {
    #[error("no IK solution at waypoint {waypoint}: {error}")]
    NoIkSolution { waypoint: usize, error: IkError },
    #[error(
        "joint {joint} would jump {jump_rad:.3} rad before waypoint {waypoint} (limit {limit_rad} rad per step), even after subdividing"
    )]
    JointJump {
        waypoint: usize,
        joint: String,
        jump_rad: f64,
        limit_rad: f64,
    },
    /// The deadline passed or the plan was cancelled.
    #[error(transparent)]
    Stopped(crate::plan::PlanError),
}

/// Joint positions along a path, with the TCP position and time of every sample.
#[derive(Debug, Clone, PartialEq)]
pub struct JointPath {
    pub q: Vec<Joints>,
    pub tcp: Vec<Point3<f64>>,
    pub t_s: Vec<f64>,
    /// For each sample, the index of the input waypoint it reaches or precedes.
    pub waypoint: Vec<usize>,
}

/// Converts `path` (TCP positions, m, base frame; `times_s` when each is reached) with the tool
/// at `orientation` — held, or turned by the fraction of the path's length travelled
/// ([`ToolOrientation::path_fractions`]) — starting from `q0` (which must reach `path[0]`).
///
/// # Errors
/// [`PathError::NoIkSolution`] with the waypoint and the IK's reason, [`PathError::JointJump`]
/// with the waypoint and the joint.
pub fn to_joint_path(
    robot: &Robot,
    path: &[Point3<f64>],
    times_s: &[f64],
    orientation: &ToolOrientation,
    q0: Joints,
    opts: &PathOptions,
) -> Result<JointPath, PathError> {
    to_joint_path_within(
        robot,
        path,
        times_s,
        orientation,
        q0,
        opts,
        &[],
        &PlanContext::default(),
    )
}

/// [`to_joint_path`] within `ctx`'s deadline and cancel flag (checked at every waypoint;
/// [`PathError::Stopped`] with the stage [`Stage::Ik`]), and with `seeds[i]` (when there is
/// one per waypoint, else none) the IK's start at waypoint `i` instead of the configuration
/// before it: a posture already solved there (SDS's, [`crate::plan::Plan::postures`])
/// converges in an iteration or two. The result is held to the same tolerance and the same
/// joint-jump guard either way.
#[allow(clippy::too_many_arguments)]
pub fn to_joint_path_within(
    robot: &Robot,
    path: &[Point3<f64>],
    times_s: &[f64],
    orientation: &ToolOrientation,
    q0: Joints,
    opts: &PathOptions,
    seeds: &[Joints],
    ctx: &PlanContext,
) -> Result<JointPath, PathError> {
    let seeds = if seeds.len() == path.len() {
        seeds
    } else {
        &[]
    };
    // The fraction of the turn made at each waypoint; none to work out for a held tool.
    let fractions = orientation
        .turns()
        .then(|| ToolOrientation::path_fractions(path));
    let turned = |i: usize| fractions.as_ref().map_or(0.0, |f| f[i]);
    let pose = |p: &Point3<f64>, f: f64| {
        Isometry3::from_parts(Translation3::from(p.coords), orientation.at_fraction(f))
    };
    let mut out = JointPath {
        q: vec![q0],
        tcp: vec![path[0]],
        t_s: vec![times_s.first().copied().unwrap_or(0.0)],
        waypoint: vec![0],
    };
    let mut q = q0;
    for i in 1..path.len() {
        ctx.check_at(Stage::Ik).map_err(PathError::Stopped)?;
        let (a, b) = (path[i - 1], path[i]);
        let (ta, tb) = (times_s[i - 1], times_s[i]);
        let mut pieces = 1u32;
        // The IK failure that started the subdivision, if one did: the root cause to report.
        let mut unsolved: Option<IkError> = None;
        let samples = loop {
            let segment = Segment {
                from: (a, ta),
                to: (b, tb),
                turned: (turned(i - 1), turned(i)),
            };
            // The seed serves the waypoint itself, solved in one piece.
            let seed = seeds.get(i).filter(|_| pieces == 1);
            match solve_pieces(robot, &pose, &segment, q, seed, pieces, opts)? {
                Pieces::Solved(samples) => break samples,
                Pieces::Jump { .. }
                    if pieces >= 1 << opts.max_subdivisions && unsolved.is_some() =>
                {
                    let error = unsolved.take().expect("checked");
                    return Err(PathError::NoIkSolution { waypoint: i, error });
                }
                Pieces::Jump { joint, jump_rad } if pieces >= 1 << opts.max_subdivisions => {
                    return Err(PathError::JointJump {
                        waypoint: i,
                        joint: robot.joints[joint].name.clone(),
                        jump_rad,
                        limit_rad: opts.max_joint_step_rad,
                    });
                }
                Pieces::NoSolution(error) if pieces >= 1 << opts.max_subdivisions => {
                    return Err(PathError::NoIkSolution { waypoint: i, error });
                }
                Pieces::Jump { .. } => pieces *= 2,
                Pieces::NoSolution(error) => {
                    unsolved.get_or_insert(error);
                    pieces *= 2;
                }
            }
        };
        for (qs, p, t) in samples {
            out.q.push(qs);
            out.tcp.push(p);
            out.t_s.push(t);
            out.waypoint.push(i);
            q = qs;
        }
    }
    Ok(out)
}

/// A segment solved in equal pieces, or the first joint step over the threshold.
enum Pieces {
    Solved(Vec<(Joints, Point3<f64>, f64)>),
    Jump {
        joint: usize,
        jump_rad: f64,
    },
    /// The warm-started IK did not converge on a piece (a smaller piece starts closer).
    NoSolution(IkError),
}

/// One Cartesian segment: its end points with their times, and the fractions of the tool's
/// turn made at them.
struct Segment {
    from: (Point3<f64>, f64),
    to: (Point3<f64>, f64),
    turned: (f64, f64),
}

/// Solves `segment` in `pieces` equal steps from `q` (the last from `seed` where one is
/// given), stopping at the first joint step over the threshold.
fn solve_pieces(
    robot: &Robot,
    pose: &dyn Fn(&Point3<f64>, f64) -> Isometry3<f64>,
    segment: &Segment,
    q: Joints,
    seed: Option<&Joints>,
    pieces: u32,
    opts: &PathOptions,
) -> Result<Pieces, PathError> {
    let ((a, ta), (b, tb)) = (segment.from, segment.to);
    let (fa, fb) = segment.turned;
    let mut samples = Vec::with_capacity(pieces as usize);
    let mut qk = q;
    for k in 1..=pieces {
        let f = k as f64 / pieces as f64;
        let p = a + (b - a) * f;
        let target = pose(&p, fa + (fb - fa) * f);
        let start = match seed {
            Some(seed) if k == pieces => seed,
            _ => &qk,
        };
        let s = match robot.solve_ik(&target, start, &opts.ik) {
            Ok(s) => s,
            // The warm start missed: a cold solve with the default restarts, diagnosed when it
            // fails too (so NO_IK_SOLUTION says why); a solution it finds is still held to
            // the joint-jump guard below.
            Err(_) => {
                let cold = IkOptions {
                    restarts: IkOptions::default().restarts.max(opts.ik.restarts),
                    diagnose: true,
                    ..opts.ik
                };
                match robot.solve_ik(&target, &qk, &cold) {
                    Ok(s) => s,
                    Err(error) => return Ok(Pieces::NoSolution(error)),
                }
            }
        };
        let (joint, jump_rad) = largest_step(&qk, &s.q);
        if jump_rad > opts.max_joint_step_rad {
            return Ok(Pieces::Jump { joint, jump_rad });
        }
        samples.push((s.q, p, ta + (tb - ta) * f));
        qk = s.q;
    }
    Ok(Pieces::Solved(samples))
}

pub use super::joints::largest_step;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::HOME_RAD;

    #[test]
    fn a_straight_line_becomes_small_joint_steps() {
        let r = Robot::bundled().expect("loads");
        let start = r.tcp_pose(&Joints::from(HOME_RAD));
        let a = Point3::from(start.translation.vector);
        let b = a + nalgebra::Vector3::new(0.0, 0.25, -0.1);
        let jp = to_joint_path(
            &r,
            &[a, b],
            &[0.0, 2.0],
            &ToolOrientation::kept(start.rotation),
            Joints::from(HOME_RAD),
            &PathOptions::default(),
        )
        .expect("converts");
        assert!(jp.q.len() > 2, "the 27 cm segment was subdivided");
        for w in jp.q.windows(2) {
            assert!(largest_step(&w[0], &w[1]).1 <= 0.1);
        }
        for (q, p) in jp.q.iter().zip(&jp.tcp) {
            assert!((r.tcp_pose(q).translation.vector - p.coords).norm() < 1e-5);
        }
        assert!(jp.t_s.windows(2).all(|t| t[1] > t[0]));
        assert_eq!(jp.t_s.last(), Some(&2.0));
    }

    /// A path of 10 mm steps solved once, then again with its own solutions as seeds: the
    /// same configurations (to the IK's tolerance); with seeds from another IK branch (the
    /// elbow flipped), every waypoint is still reached within the tolerance and no step jumps —
    /// a bad seed is held to the same guard.
    #[test]
    fn seeds_start_the_ik_but_the_tolerance_and_the_jump_guard_still_hold() {
        let r = Robot::bundled().expect("loads");
        let home = Joints::from(HOME_RAD);
        let start = r.tcp_pose(&home);
        let a = Point3::from(start.translation.vector);
        let path: Vec<Point3<f64>> = (0..=10)
            .map(|k| a + nalgebra::Vector3::new(0.0, 0.01 * k as f64, -0.004 * k as f64))
            .collect();
        let times = vec![0.0; path.len()];
        let opts = PathOptions::default();
        let ctx = PlanContext::default();
        let solve = |seeds: &[Joints]| {
            to_joint_path_within(
                &r,
                &path,
                &times,
                &ToolOrientation::kept(start.rotation),
                home,
                &opts,
                seeds,
                &ctx,
            )
        };
        let plain = solve(&[]).expect("solves");
        assert_eq!(plain.q.len(), path.len(), "no subdivision");
        let seeded = solve(&plain.q).expect("solves");
        for (x, y) in plain.q.iter().zip(&seeded.q) {
            assert!(largest_step(x, y).1 < 1e-4);
        }
        let flipped: Vec<Joints> = plain
            .q
            .iter()
            .map(|q| q.map_indexed(|j, v| if j == 2 { -v } else { v }))
            .collect();
        if let Ok(jp) = solve(&flipped) {
            for w in jp.q.windows(2) {
                assert!(largest_step(&w[0], &w[1]).1 <= opts.max_joint_step_rad);
            }
            for (q, p) in jp.q.iter().zip(&jp.tcp) {
                assert!((r.tcp_pose(q).translation.vector - p.coords).norm() < 1e-5);
            }
        }
        // Seeds that do not match the waypoints one to one are not used.
        let few = solve(&flipped[..3]).expect("solves");
        assert_eq!(few, plain);
    }

    #[test]
    fn an_unreachable_waypoint_is_named() {
        let r = Robot::bundled().expect("loads");
        let start = r.tcp_pose(&Joints::from(HOME_RAD));
        let a = Point3::from(start.translation.vector);
        let e = to_joint_path(
            &r,
            &[a, Point3::new(2.0, 0.0, 0.5)],
            &[0.0, 1.0],
            &ToolOrientation::kept(start.rotation),
            Joints::from(HOME_RAD),
            &PathOptions::default(),
        );
        assert!(
            matches!(e, Err(PathError::NoIkSolution { waypoint: 1, .. })),
            "{e:?}"
        );
    }
}
