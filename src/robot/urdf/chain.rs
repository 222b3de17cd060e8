//! The chain's joints: each movable joint a planning joint with its limits (or held, by the
//! side file's `[locked_joints]`), each fixed one a fixed transform; then the checks that the
//! chain is one armplan plans for.

use nalgebra::{Unit, UnitQuaternion, Vector3};

use super::origin::pose;
use super::{
    Errors, JointInfo, MAX_DOF, MAX_FRAMES, MIN_DOF, RobotError, Segment, SideFile, movable,
};

/// The chain from the base to the tool link.
pub(super) struct Chain {
    pub(super) segments: Vec<Segment>,
    pub(super) joints: Vec<JointInfo>,
    /// Joints held by the side file, with their positions (rad).
    pub(super) locked: Vec<(String, f64)>,
    /// The chain's links with the frame each moves with (0: the base).
    pub(super) links: Vec<(String, usize)>,
}

/// The chain through `joints` from the link `base` down, the side file's locks and
/// acceleration limits applied.
pub(super) fn build(
    err: &Errors<'_>,
    base: &str,
    joints: &[&urdf_rs::Joint],
    side: &SideFile,
) -> Result<Chain, RobotError> {
    let mut chain = Chain {
        segments: Vec::new(),
        joints: Vec::new(),
        locked: Vec::new(),
        links: vec![(base.to_owned(), 0usize)],
    };
    for joint in joints {
        chain.push(err, joint, side)?;
    }
    Ok(chain)
}

impl Chain {
    /// One joint of the chain: a fixed transform, a held joint, or a planning joint.
    fn push(
        &mut self,
        err: &Errors<'_>,
        joint: &urdf_rs::Joint,
        side: &SideFile,
    ) -> Result<(), RobotError> {
        if joint.mimic.is_some() {
            return Err(err.unsupported(format!("joint `{}` is a mimic joint", joint.name)));
        }
        let origin = pose(&joint.origin);
        let axis = match &joint.joint_type {
            urdf_rs::JointType::Fixed => None,
            urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                let a = Vector3::from(joint.axis.xyz.0);
                let Some(axis) = Unit::try_new(a, 1e-12) else {
                    return Err(err.invalid(
                        format!("joint {}.axis", joint.name),
                        "must not be the zero vector".into(),
                    ));
                };
                let (lower, upper) = limits(err, joint)?;
                if let Some(&at) = side.locked_joints.get(&joint.name) {
                    // Held at `at`: a fixed joint whose origin includes the rotation.
                    if !(at.is_finite() && at >= lower && at <= upper) {
                        return Err(err.side(
                            &format!("locked_joints.{}", joint.name),
                            format!(
                                "must be within the joint's limits {lower} .. {upper}, got {at}"
                            ),
                        ));
                    }
                    let held = origin * UnitQuaternion::from_axis_angle(&axis, at);
                    self.segments.push(Segment::new(held, None));
                    self.links
                        .push((joint.child.link.clone(), self.segments.len()));
                    self.locked.push((joint.name.clone(), at));
                    return Ok(());
                }
                let acceleration = side.acceleration_limits.get(&joint.name).copied();
                if let Some(a) = acceleration
                    && !(a.is_finite() && a > 0.0)
                {
                    return Err(err.side(
                        &format!("acceleration_limits.{}", joint.name),
                        format!("must be > 0, got {a}"),
                    ));
                }
                self.joints.push(JointInfo {
                    name: joint.name.clone(),
                    lower_rad: lower,
                    upper_rad: upper,
                    velocity_rad_s: joint.limit.velocity,
                    acceleration_rad_s2: acceleration,
                });
                Some((axis, self.joints.len() - 1))
            }
            other => {
                return Err(err.unsupported(format!(
                    "joint `{}` is {}; only revolute, continuous and fixed joints are supported",
                    joint.name,
                    format!("{other:?}").to_lowercase()
                )));
            }
        };
        self.segments.push(Segment::new(origin, axis));
        self.links
            .push((joint.child.link.clone(), self.segments.len()));
        Ok(())
    }

    /// Whether `link` is one of the chain's.
    pub(super) fn has(&self, link: &str) -> bool {
        self.links.iter().any(|(l, _)| l == link)
    }

    /// The chain is one armplan plans for: within [`MAX_FRAMES`], [`MIN_DOF`]..=[`MAX_DOF`]
    /// movable joints, no movable joint off it, and every joint the side file names on it.
    pub(super) fn check(
        &self,
        err: &Errors<'_>,
        robot: &urdf_rs::Robot,
        side: &SideFile,
        base: &str,
        tool: &str,
    ) -> Result<(), RobotError> {
        if self.segments.len() >= MAX_FRAMES {
            return Err(err.unsupported(format!(
                "the chain has {} links; at most {} are supported",
                self.segments.len() + 1,
                MAX_FRAMES - 1
            )));
        }
        for name in side.locked_joints.keys() {
            if !self.locked.iter().any(|(l, _)| l == name) {
                return Err(err.side(
                    &format!("locked_joints.{name}"),
                    "no movable joint of the chain has that name".into(),
                ));
            }
        }
        let dof = self.joints.len();
        if !(MIN_DOF..=MAX_DOF).contains(&dof) {
            return Err(err.unsupported(format!(
                "the chain from `{base}` to `{tool}` has {dof} movable joints; armplan plans for {MIN_DOF} or {MAX_DOF}{}",
                if dof > MAX_DOF {
                    format!(
                        " (hold {} of them with the side file's `[locked_joints]`, e.g. `{} = 0.0`)",
                        dof - MAX_DOF,
                        self.joints.get(2).map_or("joint", |j| j.name.as_str())
                    )
                } else {
                    String::new()
                }
            )));
        }
        if let Some(off) = robot
            .joints
            .iter()
            .find(|j| movable(j) && !self.has(&j.child.link))
        {
            return Err(err.unsupported(format!(
                "joint `{}` ({}) is movable but off the chain from `{base}` to `{tool}`: only serial chains (with fixed side branches) are supported",
                off.name,
                format!("{:?}", off.joint_type).to_lowercase(),
            )));
        }
        for name in side.acceleration_limits.keys() {
            if !self.joints.iter().any(|j| &j.name == name) {
                return Err(err.side(
                    &format!("acceleration_limits.{name}"),
                    "no movable joint of the chain has that name".into(),
                ));
            }
        }
        Ok(())
    }
}

/// A revolute joint's position limits (a continuous one's are infinite), and its velocity
/// limit checked.
fn limits(err: &Errors<'_>, joint: &urdf_rs::Joint) -> Result<(f64, f64), RobotError> {
    let continuous = matches!(joint.joint_type, urdf_rs::JointType::Continuous);
    let (lower, upper) = if continuous {
        (f64::NEG_INFINITY, f64::INFINITY)
    } else {
        (joint.limit.lower, joint.limit.upper)
    };
    let ordered = lower.is_finite() && upper.is_finite() && lower <= upper;
    if !(continuous || ordered) {
        return Err(err.invalid(
            format!("joint {}.limit", joint.name),
            format!("needs finite lower <= upper, got {lower} .. {upper}"),
        ));
    }
    if !(joint.limit.velocity.is_finite() && joint.limit.velocity > 0.0) {
        return Err(err.invalid(
            format!("joint {}.limit.velocity", joint.name),
            format!("must be > 0, got {}", joint.limit.velocity),
        ));
    }
    Ok((lower, upper))
}
