//! URDF loading: a published robot description (urdf-rs) and its optional side file, validated
//! once into a [`Robot`].
//!
//! **The chain.** armplan plans for the serial chain from the root link (or the side file's
//! `base_link`) to the tool link (side
//! file `[tool] link`, else the deepest link below the deepest movable joint, reached through
//! fixed joints only; ties go to the link first in the file). Fixed side branches — ROS-
//! Industrial's `base`, `flange` and `tool0`, UR's `ft_frame`, sensor frames, Panda's `*_sc`
//! links — are not part of the chain, but they move rigidly with the chain link they hang
//! from: their collision shapes are posed into that link's frame and checked with it. A
//! movable joint off the chain (a gripper's finger, a second arm) is refused with the reason;
//! so are mimic, prismatic, planar and floating joints on it, and chains of other than six
//! movable joints.
//!
//! **Geometry.** Cylinders are capsules (the segment between the end-cap centres swept by the
//! radius: it contains the cylinder), spheres are spheres, boxes and meshes are convex pieces
//! ([`super::mesh`]: STL, COLLADA, OBJ; `package://`, `file://` and relative URIs). A collision
//! element that cannot be loaded — missing file, unresolved package, unknown format, empty or
//! flat mesh — is a load error naming the link, the file and the reason; with
//! [`LoadOptions::allow_missing_geometry`] it becomes a [`Robot::warnings`] entry instead, which
//! the service shows with the robot and with every plan for it. A link that is a body (it has a
//! `<visual>` or a mass) but no `<collision>` element is reported the same way; a link with
//! none of these is a frame and needs no geometry.
//!
//! `xmlns:xacro` on `<robot>` is harmless (expanded files keep it); files that still contain
//! `<xacro:...>` elements are refused (expand them first).
//!
//! **Side file** (`<stem>.toml` next to the URDF; URDF cannot carry these): `base_link` (the
//! planning base frame, default the root; links above it, fixed to it, stand with it), `home_rad` (the
//! reference configuration: the IK seed of `tcp_mm` starts and the default tool orientation),
//! `[locked_joints]` (chain joints held at a position, rad, within their limits: fixed joints
//! for the planner, so a seven-joint arm such as Franka's Panda plans as six with, say,
//! `panda_joint3 = 0.0`), `[acceleration_limits]` per joint (rad/s²; without one a joint gets
//! [`DEFAULT_ACCELERATION_PER_S`] × its velocity limit, a visible default), `[tool]` `link` and
//! `radius` (m; refused beyond a quarter of the arm's reach), `[collision]` `safety_margin` and
//! `self_margin` (m) and `srdf` (a path relative to the side file: MoveIt's
//! `disable_collisions`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};

use super::mesh::{self, Resolver};
use super::{
    JointInfo, Joints, LinkInfo, MAX_DOF, MAX_FRAMES, MIN_DOF, Robot, RobotError, Segment, Shape,
    TcpLimits, self_collision,
};

/// A joint without an acceleration limit in the side file may accelerate this many times its
/// velocity limit per second (it reaches full speed in one second). Conservative on purpose:
/// vendors rarely publish joint accelerations in URDF, and MoveIt's time parameterisation
/// falls back to a similarly low 1 rad/s².
pub const DEFAULT_ACCELERATION_PER_S: f64 = 1.0;

/// Largest coordinate (m, or rad for rpy) accepted in a joint origin or a mesh after scaling:
/// an arm is metres across, so anything beyond is a unit mistake.
pub const MAX_COORDINATE_M: f64 = 1000.0;

/// How a robot file is loaded.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LoadOptions {
    /// Where `package://` mesh URIs are looked up ([`Resolver`]).
    pub resolver: Resolver,
    /// Turn geometry that cannot be loaded into warnings instead of errors.
    pub allow_missing_geometry: bool,
    /// An SRDF whose `disable_collisions` are the allowed-collision matrix (overrides the side
    /// file's `srdf`).
    pub srdf: Option<PathBuf>,
}

impl LoadOptions {
    /// `package_paths` plus `ROS_PACKAGE_PATH` ([`Resolver::from_env`]).
    pub fn with_package_paths(package_paths: Vec<PathBuf>) -> LoadOptions {
        LoadOptions {
            resolver: Resolver::from_env(package_paths),
            ..LoadOptions::default()
        }
    }
}

#[derive(Debug, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct SideFile {
    /// The link whose frame is the planning base frame (default: the URDF's root).
    #[serde(default)]
    base_link: Option<String>,
    #[serde(default)]
    home_rad: Option<Vec<f64>>,
    #[serde(default)]
    acceleration_limits: BTreeMap<String, f64>,
    /// Chain joints held at a position (rad): fixed joints for the planner.
    #[serde(default)]
    locked_joints: BTreeMap<String, f64>,
    #[serde(default)]
    tool: Option<SideTool>,
    #[serde(default)]
    collision: Option<SideCollision>,
}

#[derive(Debug, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct SideCollision {
    /// m; see [`Robot::safety_margin_m`].
    safety_margin: Option<f64>,
    /// m; see [`Robot::self_margin_m`].
    self_margin: Option<f64>,
    /// An SRDF path relative to the side file.
    srdf: Option<String>,
}

#[derive(Debug, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct SideTool {
    link: Option<String>,
    radius: Option<f64>,
}

/// Loads `path` and, if present, its side file (same stem, `.toml`).
pub fn load(path: &Path, options: &LoadOptions) -> Result<Robot, RobotError> {
    let file = path.display().to_string();
    if path.extension().is_some_and(|e| e == "xacro") {
        return Err(RobotError::Unsupported {
            file,
            reason: "xacro files must be expanded first (`xacro file.urdf.xacro > file.urdf`)"
                .into(),
        });
    }
    let text = std::fs::read_to_string(path).map_err(|source| RobotError::Read {
        file: file.clone(),
        source,
    })?;
    let side_path = path.with_extension("toml");
    let side = match std::fs::read_to_string(&side_path) {
        Ok(s) => Some(s),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(source) => {
            return Err(RobotError::Read {
                file: side_path.display().to_string(),
                source,
            });
        }
    };
    let dir = path.parent().map(|d| {
        if d.as_os_str().is_empty() {
            Path::new(".")
        } else {
            d
        }
    });
    from_str(&file, &text, side.as_deref(), dir, options)
}

/// The parsed tree: links by name, each child's parent joint.
struct Tree<'a> {
    robot: &'a urdf_rs::Robot,
    parent: BTreeMap<&'a str, &'a urdf_rs::Joint>,
}

impl<'a> Tree<'a> {
    fn depth(&self, link: &str) -> usize {
        let mut d = 0;
        let mut at = link;
        while let Some(j) = self.parent.get(at) {
            d += 1;
            at = j.parent.link.as_str();
        }
        d
    }

    /// The joints from the root down to `link`.
    fn path_to(&self, link: &'a str) -> Vec<&'a urdf_rs::Joint> {
        let mut out = Vec::new();
        let mut at = link;
        while let Some(j) = self.parent.get(at) {
            out.push(*j);
            at = j.parent.link.as_str();
        }
        out.reverse();
        out
    }

    /// The deepest link below `link` through fixed joints only (itself if none); ties go to
    /// a pure frame (no geometry, no mass: `tool0`, `flange`, Panda's `link8`) over a link
    /// carrying shapes (Panda's `*_sc`), then to the first in the file.
    fn deepest_fixed_descendant(&self, link: &'a str) -> &'a str {
        let is_frame = |name: &str| {
            self.robot.links.iter().any(|l| {
                l.name == name
                    && l.collision.is_empty()
                    && l.visual.is_empty()
                    && l.inertial.mass.value <= 0.0
            })
        };
        let mut best = (0usize, is_frame(link), link);
        for l in &self.robot.links {
            let mut at = l.name.as_str();
            let mut d = 0;
            let reaches = loop {
                if at == link {
                    break true;
                }
                match self.parent.get(at) {
                    Some(j) if matches!(j.joint_type, urdf_rs::JointType::Fixed) => {
                        d += 1;
                        at = j.parent.link.as_str();
                    }
                    _ => break false,
                }
            };
            let candidate = (d, is_frame(&l.name));
            if reaches && candidate > (best.0, best.1) {
                best = (d, candidate.1, l.name.as_str());
            }
        }
        best.2
    }
}

fn movable(j: &urdf_rs::Joint) -> bool {
    !matches!(j.joint_type, urdf_rs::JointType::Fixed)
}

/// Parses and validates URDF text (`file` names it in errors) with an optional side file;
/// relative mesh paths and the side file's `srdf` are relative to `dir`.
pub fn from_str(
    file: &str,
    urdf: &str,
    side_text: Option<&str>,
    dir: Option<&Path>,
    options: &LoadOptions,
) -> Result<Robot, RobotError> {
    from_str_embedded(file, urdf, side_text, dir, options, None)
}

/// [`from_str`], with the text of the side file's `srdf` given (an embedded robot has no
/// directory to read it from).
pub fn from_str_embedded(
    file: &str,
    urdf: &str,
    side_text: Option<&str>,
    dir: Option<&Path>,
    options: &LoadOptions,
    embedded_srdf: Option<&str>,
) -> Result<Robot, RobotError> {
    let unsupported = |reason: String| RobotError::Unsupported {
        file: file.to_owned(),
        reason,
    };
    let invalid = |field: String, reason: String| RobotError::Invalid {
        file: file.to_owned(),
        field,
        reason,
    };
    let side_invalid = |field: &str, reason: String| RobotError::Invalid {
        file: format!("{file} (side file)"),
        field: field.to_owned(),
        reason,
    };
    if urdf.contains("<xacro:") {
        return Err(unsupported(
            "the file contains xacro elements: expand it first (`xacro file.urdf.xacro > file.urdf`)"
                .into(),
        ));
    }
    let robot = urdf_rs::read_from_string(urdf).map_err(|e| RobotError::Parse {
        file: file.to_owned(),
        message: e.to_string(),
    })?;
    let side: SideFile = match side_text {
        Some(text) => {
            toml::from_str(text).map_err(|e| side_invalid("side file", e.message().to_owned()))?
        }
        None => SideFile::default(),
    };

    // The tree.
    let mut parent = BTreeMap::new();
    for j in &robot.joints {
        for (role, name) in [("parent", &j.parent.link), ("child", &j.child.link)] {
            if !robot.links.iter().any(|l| &l.name == name) {
                return Err(invalid(
                    format!("joint {}.{role}", j.name),
                    format!("no link is named `{name}`"),
                ));
            }
        }
        if !finite_pose(&j.origin) {
            return Err(invalid(
                format!("joint {}.origin", j.name),
                format!("xyz and rpy must be finite and within ±{MAX_COORDINATE_M}"),
            ));
        }
        if parent.insert(j.child.link.as_str(), j).is_some() {
            return Err(unsupported(format!(
                "link `{}` is the child of two joints",
                j.child.link
            )));
        }
    }
    let tree = Tree {
        robot: &robot,
        parent,
    };
    let roots: Vec<&urdf_rs::Link> = robot
        .links
        .iter()
        .filter(|l| !tree.parent.contains_key(l.name.as_str()))
        .collect();
    let [root] = roots.as_slice() else {
        return Err(unsupported(format!(
            "expected one root link, found {} ({})",
            roots.len(),
            roots
                .iter()
                .map(|l| l.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    };
    // A cycle would leave no root or loop forever in `depth`; one root and one parent per link
    // make it a tree only if every link reaches the root.
    for l in &robot.links {
        let mut at = l.name.as_str();
        for _ in 0..=robot.links.len() {
            match tree.parent.get(at) {
                Some(j) => at = j.parent.link.as_str(),
                None => break,
            }
        }
        if at != root.name {
            return Err(unsupported(format!("link `{}` is on a cycle", l.name)));
        }
    }

    // The tool link and the chain to it.
    let tool_side = side.tool.unwrap_or_default();
    let tool_name: &str = match &tool_side.link {
        Some(name) => {
            if !robot.links.iter().any(|l| &l.name == name) {
                return Err(side_invalid(
                    "tool.link",
                    format!("`{name}` is not a link of the robot"),
                ));
            }
            name.as_str()
        }
        None => {
            let deepest = robot
                .joints
                .iter()
                .filter(|j| movable(j))
                // Ties: the first in the file (`max_by_key` keeps the last maximum).
                .rev()
                .max_by_key(|j| tree.depth(&j.child.link));
            match deepest {
                Some(j) => tree.deepest_fixed_descendant(&j.child.link),
                None => root.name.as_str(),
            }
        }
    };
    let mut chain_joints = tree.path_to(tool_name);
    // The base: the root, or the side file's `base_link` on the way to the tool, reached from
    // the root through fixed joints only (a `world` link, a mounting plate).
    let mut base_from_root = Isometry3::identity();
    let base_name: &str = match &side.base_link {
        None => root.name.as_str(),
        Some(name) => {
            let at = if name == &root.name {
                Some(0)
            } else {
                chain_joints
                    .iter()
                    .position(|j| &j.child.link == name)
                    .map(|k| k + 1)
            };
            let Some(k) = at else {
                return Err(side_invalid(
                    "base_link",
                    format!(
                        "`{name}` is not a link between the root `{}` and the tool link `{tool_name}`",
                        root.name
                    ),
                ));
            };
            if let Some(j) = chain_joints[..k].iter().find(|j| movable(j)) {
                return Err(side_invalid(
                    "base_link",
                    format!(
                        "joint `{}` between the root and `{name}` is movable: the base must be fixed to the root",
                        j.name
                    ),
                ));
            }
            let root_from_base = chain_joints[..k]
                .iter()
                .fold(Isometry3::identity(), |t, j| t * pose(&j.origin));
            base_from_root = root_from_base.inverse();
            chain_joints.drain(..k);
            name.as_str()
        }
    };

    let mut segments = Vec::new();
    let mut joints = Vec::new();
    let mut locked = Vec::new();
    let mut chain_links = vec![(base_name.to_owned(), 0usize)];
    for joint in &chain_joints {
        if joint.mimic.is_some() {
            return Err(unsupported(format!(
                "joint `{}` is a mimic joint",
                joint.name
            )));
        }
        let origin = pose(&joint.origin);
        let axis = match &joint.joint_type {
            urdf_rs::JointType::Fixed => None,
            urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                let a = Vector3::from(joint.axis.xyz.0);
                let Some(axis) = Unit::try_new(a, 1e-12) else {
                    return Err(invalid(
                        format!("joint {}.axis", joint.name),
                        "must not be the zero vector".into(),
                    ));
                };
                let continuous = matches!(joint.joint_type, urdf_rs::JointType::Continuous);
                let (lower, upper) = if continuous {
                    (f64::NEG_INFINITY, f64::INFINITY)
                } else {
                    (joint.limit.lower, joint.limit.upper)
                };
                let ordered = lower.is_finite() && upper.is_finite() && lower <= upper;
                if !(continuous || ordered) {
                    return Err(invalid(
                        format!("joint {}.limit", joint.name),
                        format!("needs finite lower <= upper, got {lower} .. {upper}"),
                    ));
                }
                if !(joint.limit.velocity.is_finite() && joint.limit.velocity > 0.0) {
                    return Err(invalid(
                        format!("joint {}.limit.velocity", joint.name),
                        format!("must be > 0, got {}", joint.limit.velocity),
                    ));
                }
                if let Some(&at) = side.locked_joints.get(&joint.name) {
                    // Held at `at`: a fixed joint whose origin includes the rotation.
                    if !(at.is_finite() && at >= lower && at <= upper) {
                        return Err(side_invalid(
                            &format!("locked_joints.{}", joint.name),
                            format!(
                                "must be within the joint's limits {lower} .. {upper}, got {at}"
                            ),
                        ));
                    }
                    let held = origin * UnitQuaternion::from_axis_angle(&axis, at);
                    segments.push(Segment {
                        origin: held,
                        axis: None,
                    });
                    chain_links.push((joint.child.link.clone(), segments.len()));
                    locked.push((joint.name.clone(), at));
                    continue;
                }
                let acceleration = side.acceleration_limits.get(&joint.name).copied();
                if let Some(a) = acceleration
                    && !(a.is_finite() && a > 0.0)
                {
                    return Err(side_invalid(
                        &format!("acceleration_limits.{}", joint.name),
                        format!("must be > 0, got {a}"),
                    ));
                }
                joints.push(JointInfo {
                    name: joint.name.clone(),
                    lower_rad: lower,
                    upper_rad: upper,
                    velocity_rad_s: joint.limit.velocity,
                    acceleration_rad_s2: acceleration,
                });
                Some((axis, joints.len() - 1))
            }
            other => {
                return Err(unsupported(format!(
                    "joint `{}` is {}; only revolute, continuous and fixed joints are supported",
                    joint.name,
                    format!("{other:?}").to_lowercase()
                )));
            }
        };
        segments.push(Segment { origin, axis });
        chain_links.push((joint.child.link.clone(), segments.len()));
    }
    if segments.len() >= MAX_FRAMES {
        return Err(unsupported(format!(
            "the chain has {} links; at most {} are supported",
            segments.len() + 1,
            MAX_FRAMES - 1
        )));
    }
    for name in side.locked_joints.keys() {
        if !locked.iter().any(|(l, _)| l == name) {
            return Err(side_invalid(
                &format!("locked_joints.{name}"),
                "no movable joint of the chain has that name".into(),
            ));
        }
    }
    if !(MIN_DOF..=MAX_DOF).contains(&joints.len()) {
        return Err(unsupported(format!(
            "the chain from `{base_name}` to `{tool_name}` has {} movable joints; armplan plans for {MIN_DOF} or {MAX_DOF}{}",
            joints.len(),
            if joints.len() > MAX_DOF {
                format!(
                    " (hold {} of them with the side file's `[locked_joints]`, e.g. `{} = 0.0`)",
                    joints.len() - MAX_DOF,
                    joints.get(2).map_or("joint", |j| j.name.as_str())
                )
            } else {
                String::new()
            }
        )));
    }
    let on_chain = |name: &str| chain_links.iter().any(|(l, _)| l == name);
    if let Some(off) = robot
        .joints
        .iter()
        .find(|j| movable(j) && !on_chain(&j.child.link))
    {
        return Err(unsupported(format!(
            "joint `{}` ({}) is movable but off the chain from `{base_name}` to `{tool_name}`: only serial chains (with fixed side branches) are supported",
            off.name,
            format!("{:?}", off.joint_type).to_lowercase(),
        )));
    }
    for name in side.acceleration_limits.keys() {
        if !joints.iter().any(|j| &j.name == name) {
            return Err(side_invalid(
                &format!("acceleration_limits.{name}"),
                "no movable joint of the chain has that name".into(),
            ));
        }
    }

    // Links: the chain's, then the fixed side links posed into the chain link they hang from.
    let mut warnings = Vec::new();
    let mut links = Vec::new();
    let mut geometry = |link: &urdf_rs::Link,
                        to_frame: &Isometry3<f64>|
     -> Result<Vec<Shape>, RobotError> {
        let mut shapes = Vec::new();
        let body = !link.visual.is_empty() || link.inertial.mass.value > 0.0;
        if link.collision.is_empty() && body {
            let reason = format!(
                "link `{}` has {} but no <collision> element: it would be unchecked",
                link.name,
                if link.visual.is_empty() {
                    "a mass"
                } else {
                    "a <visual>"
                }
            );
            if options.allow_missing_geometry {
                warnings.push(reason);
            } else {
                return Err(RobotError::Geometry {
                    file: file.to_owned(),
                    link: link.name.clone(),
                    mesh: None,
                    reason: reason + " (--allow-missing-geometry accepts it with a warning)",
                });
            }
        }
        for c in &link.collision {
            match collision_shapes(c, to_frame, dir, &options.resolver) {
                Ok(s) => shapes.extend(s),
                Err((mesh, reason)) => {
                    if options.allow_missing_geometry {
                        let what = mesh.as_ref().map_or("a collision element".to_owned(), |m| {
                            format!("collision mesh `{m}`")
                        });
                        warnings.push(format!(
                            "link `{}`: {what} not loaded ({reason}): that geometry is NOT checked",
                            link.name
                        ));
                    } else {
                        return Err(RobotError::Geometry {
                            file: file.to_owned(),
                            link: link.name.clone(),
                            mesh,
                            reason,
                        });
                    }
                }
            }
        }
        Ok(shapes)
    };
    let find = |name: &str| robot.links.iter().find(|l| l.name == name);
    for (name, frame) in &chain_links {
        let Some(link) = find(name) else { continue };
        let shapes = geometry(link, &Isometry3::identity())?;
        links.push(LinkInfo {
            name: name.clone(),
            frame: *frame,
            shapes,
            attached_to: None,
        });
    }
    for link in &robot.links {
        if on_chain(&link.name) {
            continue;
        }
        // Up through fixed joints (guaranteed: no movable joint is off the chain) to the chain.
        // A link above or beside a side-file base reaches the root instead: it is posed into
        // the base frame, rigid with the base.
        let mut to_frame = Isometry3::identity();
        let mut at = link.name.as_str();
        while !on_chain(at) {
            let Some(j) = tree.parent.get(at) else { break };
            to_frame = pose(&j.origin) * to_frame;
            at = j.parent.link.as_str();
        }
        let frame = match chain_links.iter().find(|(l, _)| l == at) {
            Some(&(_, frame)) => frame,
            None => {
                to_frame = base_from_root * to_frame;
                at = base_name;
                0
            }
        };
        let shapes = geometry(link, &to_frame)?;
        links.push(LinkInfo {
            name: link.name.clone(),
            frame,
            shapes,
            attached_to: Some(at.to_owned()),
        });
    }
    let tcp_link = links
        .iter()
        .position(|l| l.name == tool_name)
        .unwrap_or(links.len().saturating_sub(1));

    // Limits and margins.
    let defaulted: Vec<String> = joints
        .iter()
        .filter(|j| j.acceleration_rad_s2.is_none())
        .map(|j| {
            format!(
                "{} {:.3}",
                j.name,
                j.velocity_rad_s * DEFAULT_ACCELERATION_PER_S
            )
        })
        .collect();
    if !defaulted.is_empty() {
        warnings.push(format!(
            "no acceleration limit in the side file ([acceleration_limits]) for {}: using the default, {DEFAULT_ACCELERATION_PER_S} × the velocity limit per second (rad/s²: {})",
            if defaulted.len() == joints.len() { "any joint".to_owned() } else { format!("{} joints", defaulted.len()) },
            defaulted.join(", ")
        ));
    }
    let reach_m: f64 = segments
        .iter()
        .map(|s| s.origin.translation.vector.norm())
        .sum();
    let tool_radius_m = tool_side.radius.unwrap_or(0.0);
    if !(tool_radius_m.is_finite() && tool_radius_m >= 0.0) {
        return Err(side_invalid(
            "tool.radius",
            format!("must be 0 or more, got {tool_radius_m}"),
        ));
    }
    if tool_radius_m > 0.25 * reach_m {
        return Err(side_invalid(
            "tool.radius",
            format!(
                "{tool_radius_m} m is more than a quarter of the arm's reach ({reach_m:.3} m): lengths are in metres"
            ),
        ));
    }
    let collision = side.collision.unwrap_or_default();
    let margin = |field: &str, v: Option<f64>| -> Result<f64, RobotError> {
        let v = v.unwrap_or(0.0);
        if v.is_finite() && v >= 0.0 && v <= 0.25 * reach_m {
            Ok(v)
        } else {
            Err(side_invalid(
                field,
                format!("must be 0 m or more and at most a quarter of the reach, got {v}"),
            ))
        }
    };
    let safety_margin_m = margin("collision.safety_margin", collision.safety_margin)?;
    let self_margin_m = margin("collision.self_margin", collision.self_margin)?;
    let home_rad: Joints = match &side.home_rad {
        None => Joints::zeros(joints.len()),
        Some(v) => {
            let Some(home) = Joints::from_slice(v).filter(|h| h.len() == joints.len()) else {
                return Err(side_invalid(
                    "home_rad",
                    format!("needs {} joint positions, got {}", joints.len(), v.len()),
                ));
            };
            if let Some((j, q)) = home
                .iter()
                .enumerate()
                .find(|(j, q)| !(q.is_finite() && joints[*j].contains(**q)))
            {
                return Err(side_invalid(
                    &format!("home_rad[{j}]"),
                    format!(
                        "{q} rad is outside joint `{}`'s limits {} .. {}",
                        joints[j].name, joints[j].lower_rad, joints[j].upper_rad
                    ),
                ));
            }
            home
        }
    };
    let preferred_rad = match &side.home_rad {
        Some(_) => home_rad,
        None => Joints::from_fn(joints.len(), |j| {
            let (lo, hi) = (joints[j].lower_rad, joints[j].upper_rad);
            if lo.is_finite() && hi.is_finite() {
                0.5 * (lo + hi)
            } else {
                0.0
            }
        }),
    };
    let srdf = match (&options.srdf, &collision.srdf) {
        (Some(p), _) => Some(p.clone()),
        (None, Some(rel)) => Some(dir.unwrap_or(Path::new(".")).join(rel)),
        (None, None) => None,
    };
    let srdf_text = match (&srdf, embedded_srdf) {
        (Some(p), Some(text)) if options.srdf.is_none() => {
            Some((p.display().to_string(), text.to_owned()))
        }
        (None, _) => None,
        (Some(p), _) => Some((
            p.display().to_string(),
            std::fs::read_to_string(p).map_err(|source| RobotError::Read {
                file: p.display().to_string(),
                source,
            })?,
        )),
    };

    let mut loaded = Robot {
        name: robot.name.clone(),
        tcp_frame: links[tcp_link].frame,
        joints,
        links,
        tcp_link,
        tool_radius_m,
        safety_margin_m,
        self_margin_m,
        home_rad,
        preferred_rad,
        sweep_radius_m: Joints::zeros(0),
        link_sweep_m: Vec::new(),
        wrist_reach_m: 0.0,
        reach: (nalgebra::Vector3::zeros(), 0.0),
        tcp_limits: TcpLimits::default(),
        warnings,
        locked_joints: locked,
        self_collision: self_collision::Matrix::default(),
        collision: Arc::default(),
        segments,
    };
    loaded.finish();
    let matrix = match &srdf_text {
        Some((name, text)) => {
            let (m, unknown) =
                self_collision::Matrix::from_srdf(&loaded, text).map_err(|reason| {
                    RobotError::Invalid {
                        file: name.clone(),
                        field: "disable_collisions".into(),
                        reason,
                    }
                })?;
            let mut m = m;
            m.source = self_collision::Source::Srdf(name.clone());
            for l in unknown {
                loaded.warnings.push(format!(
                    "{name}: disable_collisions names `{l}`, not a link of the robot"
                ));
            }
            m
        }
        None => self_collision::Matrix::sampled(&loaded),
    };
    loaded.self_collision = matrix;
    Ok(loaded)
}

/// Whether a URDF origin is finite and within [`MAX_COORDINATE_M`].
fn finite_pose(p: &urdf_rs::Pose) -> bool {
    p.xyz
        .iter()
        .chain(p.rpy.iter())
        .all(|v| v.is_finite() && v.abs() <= MAX_COORDINATE_M)
}

pub(super) fn pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, pi, ya),
    )
}

/// The shapes of one collision element in the frame `to_frame` maps its link's frame into.
/// Geometry that cannot be used is `Err((mesh URI if a mesh, reason))`.
fn collision_shapes(
    c: &urdf_rs::Collision,
    to_frame: &Isometry3<f64>,
    dir: Option<&Path>,
    resolver: &Resolver,
) -> Result<Vec<Shape>, (Option<String>, String)> {
    if !finite_pose(&c.origin) {
        return Err((
            None,
            format!("the collision origin must be finite and within ±{MAX_COORDINATE_M}"),
        ));
    }
    let size_ok = |v: f64| v.is_finite() && v > 0.0 && v <= MAX_COORDINATE_M;
    let sizes: Vec<f64> = match &c.geometry {
        urdf_rs::Geometry::Cylinder { radius, length }
        | urdf_rs::Geometry::Capsule { radius, length } => vec![*radius, *length],
        urdf_rs::Geometry::Sphere { radius } => vec![*radius],
        urdf_rs::Geometry::Box { size } => size.0.to_vec(),
        urdf_rs::Geometry::Mesh { .. } => vec![],
    };
    if !sizes.iter().all(|v| size_ok(*v)) {
        return Err((
            None,
            format!(
                "collision sizes {sizes:?} must be finite, positive and at most {MAX_COORDINATE_M} m"
            ),
        ));
    }
    let o = to_frame * pose(&c.origin);
    Ok(match &c.geometry {
        urdf_rs::Geometry::Cylinder { radius, length }
        | urdf_rs::Geometry::Capsule { radius, length } => {
            let half = Vector3::new(0.0, 0.0, length / 2.0);
            vec![Shape::Capsule {
                a: o * Point3::from(-half),
                b: o * Point3::from(half),
                radius_m: *radius,
            }]
        }
        urdf_rs::Geometry::Sphere { radius } => vec![Shape::Sphere {
            center: o * Point3::origin(),
            radius_m: *radius,
        }],
        urdf_rs::Geometry::Box { size } => {
            let [x, y, z] = size.0;
            let (points, triangles) = mesh::box_mesh(Vector3::zeros(), Vector3::new(x, y, z) / 2.0);
            let processed = mesh::process("box", &points, &triangles, [1.0; 3])
                .map_err(|e| (None, e.to_string()))?;
            convex(&processed.pieces, &o, "box")
        }
        urdf_rs::Geometry::Mesh { filename, scale } => {
            let scale = scale.map_or([1.0; 3], |s| s.0);
            if !scale
                .iter()
                .all(|s| s.is_finite() && *s != 0.0 && s.abs() <= MAX_COORDINATE_M)
            {
                return Err((
                    Some(filename.clone()),
                    format!(
                        "scale {scale:?} must be finite, non-zero and at most {MAX_COORDINATE_M}"
                    ),
                ));
            }
            let path = resolver
                .resolve(filename, dir)
                .map_err(|reason| (Some(filename.clone()), reason))?;
            let processed =
                mesh::load(&path, scale).map_err(|e| (Some(filename.clone()), e.to_string()))?;
            convex(&processed.pieces, &o, filename)
        }
    })
}

fn convex(pieces: &[mesh::ConvexPiece], origin: &Isometry3<f64>, source: &str) -> Vec<Shape> {
    let source: Arc<str> = Arc::from(source);
    mesh::posed(pieces, origin)
        .into_iter()
        .map(|piece| Shape::Convex {
            piece: Arc::new(piece),
            source: source.clone(),
        })
        .collect()
}
