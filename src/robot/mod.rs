//! The arm: a serial 6-DOF robot loaded from URDF (urdf-rs), compiled into a chain of fixed
//! transforms and joint rotations for allocation-free forward kinematics and Jacobians, with
//! the joint limits, the tool (TCP) and the collision shapes of every link.
//!
//! Loading validates once and says why a file is not supported: xacro (expand it first),
//! mimic joints, prismatic / planar / floating joints, branching trees, and anything but six
//! movable joints. Continuous joints are revolute joints without position limits.
//!
//! Frames: the base frame is the URDF root link's; link `L`'s frame is the frame of the joint
//! whose child it is (URDF convention). The TCP is the frame of the tool link (the chain's tip
//! unless the side file names another link of the chain). Units: metres, radians (URDF's).
//!
//! A side file next to the URDF (same stem, `.toml`) may give what URDF cannot carry:
//! `[acceleration_limits]` per joint (rad/s²) and `[tool]` with `link` and `radius` (m).
//!
//! `k` (urdf-rs + k, as the rest of the ecosystem) is used to cross-check the compiled chain in
//! the tests; armplan's own chain is what the planners call (k mutates through locks and
//! allocates).

pub mod arm;
pub mod collision;
pub mod ik;
pub mod timing;
pub mod trajectory;

use std::path::Path;

use nalgebra::{Isometry3, Matrix6, Point3, Translation3, Unit, UnitQuaternion, Vector3};

/// Number of movable joints armplan plans for.
pub const DOF: usize = 6;

/// Frames (base plus one per joint, fixed ones included) the allocation-free kinematics hold
/// on the stack; longer chains are refused when loading.
pub const MAX_FRAMES: usize = 32;

/// Why a robot could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    #[error("{file}: cannot read: {source}")]
    Read {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: not a valid URDF: {message}")]
    Parse { file: String, message: String },
    #[error("{file}: not supported: {reason}")]
    Unsupported { file: String, reason: String },
    #[error("{file}: `{field}`: {reason}")]
    Invalid {
        file: String,
        field: String,
        reason: String,
    },
}

/// One movable joint of the chain.
#[derive(Debug, Clone, PartialEq)]
pub struct JointInfo {
    pub name: String,
    pub lower_rad: f64,
    pub upper_rad: f64,
    pub velocity_rad_s: f64,
    /// From the side file; `None` when not given.
    pub acceleration_rad_s2: Option<f64>,
}

impl JointInfo {
    pub fn contains(&self, q: f64) -> bool {
        q >= self.lower_rad && q <= self.upper_rad
    }

    pub fn clamp(&self, q: f64) -> f64 {
        q.clamp(self.lower_rad, self.upper_rad)
    }
}

/// A collision primitive in its link's frame (URDF cylinders are treated as capsules: the
/// segment between the end-cap centres, swept by the radius).
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    Capsule {
        a: Point3<f64>,
        b: Point3<f64>,
        radius_m: f64,
    },
    Sphere {
        center: Point3<f64>,
        radius_m: f64,
    },
}

/// A link: its name, the chain segment whose frame it has, and its collision shapes.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkInfo {
    pub name: String,
    /// Index into the chain's segments of the frame this link has (0: the base frame).
    pub frame: usize,
    pub shapes: Vec<Shape>,
}

/// One step of the chain: a fixed transform, then a rotation about `axis` by joint `joint`
/// (none for a fixed joint).
#[derive(Debug, Clone, PartialEq)]
struct Segment {
    origin: Isometry3<f64>,
    axis: Option<(Unit<Vector3<f64>>, usize)>,
}

/// One step of [`Robot::chain`]: the fixed transform, then the joint's axis and index.
pub type ChainStep = (Isometry3<f64>, Option<(Vector3<f64>, usize)>);

/// A loaded, validated robot.
#[derive(Debug, Clone, PartialEq)]
pub struct Robot {
    pub name: String,
    pub joints: Vec<JointInfo>,
    pub links: Vec<LinkInfo>,
    /// Index into `links` of the TCP link.
    pub tcp_link: usize,
    /// Tool radius (m), the agent radius of the arm scenes.
    pub tool_radius_m: f64,
    /// The whole-arm clearance every trajectory point must keep from every obstacle (m; side
    /// file `[collision] safety_margin`, default 0). Scenarios and requests may override it.
    pub safety_margin_m: f64,
    /// For each joint, an upper bound on the distance from its axis to any point of the
    /// collision shapes it moves (m; [`Robot::sweep_radii`]).
    pub sweep_radius_m: [f64; DOF],
    /// The shoulder (J2's frame) to wrist centre (J5's frame) distance's largest value over
    /// the joint limits (m), sampled at load: how far the wrist centre can get from the
    /// shoulder ([`arm::reach`]).
    pub wrist_reach_m: f64,
    /// Frames 1..: one per segment (frame 0 is the base).
    segments: Vec<Segment>,
    /// The segment whose frame is the TCP.
    tcp_frame: usize,
}

/// For each joint `j`, an upper bound `R_j` on the distance from its axis to any point of the
/// shapes it moves, for every configuration: the lengths of the fixed offsets from the joint's
/// frame to the link's frame, plus the farthest point of the link's shapes in its frame.
///
/// Under a joint-space linear motion from `q_a` to `q_b`, no point of the arm moves farther
/// than `Σ_j |q_b,j − q_a,j| · R_j` (each joint turns the points it carries on arcs of radius
/// at most `R_j`). The continuous whole-arm check uses this bound.
fn sweep_radii(segments: &[Segment], links: &[LinkInfo]) -> [f64; DOF] {
    let mut out = [0.0; DOF];
    for (k, s) in segments.iter().enumerate() {
        let Some((_, j)) = s.axis else { continue };
        // The joint's axis passes through the origin of frame k + 1.
        for link in links.iter().filter(|l| l.frame > k) {
            let offsets: f64 = segments[k + 1..link.frame]
                .iter()
                .map(|s| s.origin.translation.vector.norm())
                .sum();
            let extent = link
                .shapes
                .iter()
                .map(|shape| match shape {
                    Shape::Capsule { a, b, radius_m } => {
                        a.coords.norm().max(b.coords.norm()) + radius_m
                    }
                    Shape::Sphere { center, radius_m } => center.coords.norm() + radius_m,
                })
                .fold(0.0, f64::max);
            out[j] = f64::max(out[j], offsets + extent);
        }
    }
    out
}

/// The bundled arm's home configuration (ROBOT.md): elbow and wrist at 90°, the flange
/// pointing down at (0.335, 0, 0.625).
pub const HOME_RAD: [f64; DOF] = [
    0.0,
    0.0,
    std::f64::consts::FRAC_PI_2,
    0.0,
    std::f64::consts::FRAC_PI_2,
    0.0,
];

/// The bundled robot's URDF and side file, embedded.
pub const BUNDLED_URDF: &str = include_str!("../../robots/melfa-rv4fl.urdf");
pub const BUNDLED_SIDE: &str = include_str!("../../robots/melfa-rv4fl.toml");

#[derive(Debug, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct SideFile {
    #[serde(default)]
    acceleration_limits: std::collections::BTreeMap<String, f64>,
    #[serde(default)]
    tool: Option<SideTool>,
    #[serde(default)]
    collision: Option<SideCollision>,
}

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct SideCollision {
    /// m; see [`Robot::safety_margin_m`].
    safety_margin: Option<f64>,
}

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct SideTool {
    link: Option<String>,
    radius: Option<f64>,
}

impl Robot {
    /// The bundled RV-4FL stand-in.
    pub fn bundled() -> Result<Robot, RobotError> {
        Robot::from_urdf_str("bundled:melfa-rv4fl", BUNDLED_URDF, Some(BUNDLED_SIDE))
    }

    /// Loads `path` and, if present, its side file (same stem, `.toml`).
    pub fn load(path: &Path) -> Result<Robot, RobotError> {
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
        Robot::from_urdf_str(&file, &text, side.as_deref())
    }

    /// Parses and validates URDF text (`file` names it in errors) with an optional side file.
    pub fn from_urdf_str(file: &str, urdf: &str, side: Option<&str>) -> Result<Robot, RobotError> {
        let unsupported = |reason: String| RobotError::Unsupported {
            file: file.to_owned(),
            reason,
        };
        if urdf.contains("xmlns:xacro") || urdf.contains("<xacro:") {
            return Err(unsupported(
                "xacro macros must be expanded first (`xacro file.urdf.xacro > file.urdf`)".into(),
            ));
        }
        let robot = urdf_rs::read_from_string(urdf).map_err(|e| RobotError::Parse {
            file: file.to_owned(),
            message: e.to_string(),
        })?;
        let side: SideFile = match side {
            Some(text) => toml::from_str(text).map_err(|e| RobotError::Invalid {
                file: format!("{file} (side file)"),
                field: "side file".into(),
                reason: e.message().to_owned(),
            })?,
            None => SideFile::default(),
        };

        // The chain: from the root link, follow the single child joint of each link.
        let children = |link: &str| -> Vec<&urdf_rs::Joint> {
            robot
                .joints
                .iter()
                .filter(|j| j.parent.link == link)
                .collect()
        };
        let roots: Vec<&urdf_rs::Link> = robot
            .links
            .iter()
            .filter(|l| !robot.joints.iter().any(|j| j.child.link == l.name))
            .collect();
        let [root] = roots.as_slice() else {
            return Err(unsupported(format!(
                "expected one root link, found {}",
                roots.len()
            )));
        };
        let mut segments = Vec::new();
        let mut joints = Vec::new();
        let mut chain_links = vec![(root.name.clone(), 0usize)];
        let mut link = root.name.clone();
        loop {
            let next = children(&link);
            let joint = match next.as_slice() {
                [] => break,
                [j] => *j,
                _ => {
                    return Err(unsupported(format!(
                        "the kinematic tree branches at link `{link}` (joints {}); only serial chains are supported",
                        next.iter()
                            .map(|j| j.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    )));
                }
            };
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
                        return Err(RobotError::Invalid {
                            file: file.to_owned(),
                            field: format!("joint {}.axis", joint.name),
                            reason: "must not be the zero vector".into(),
                        });
                    };
                    let continuous = matches!(joint.joint_type, urdf_rs::JointType::Continuous);
                    let (lower, upper) = if continuous {
                        (f64::NEG_INFINITY, f64::INFINITY)
                    } else {
                        (joint.limit.lower, joint.limit.upper)
                    };
                    let ordered = lower.is_finite() && upper.is_finite() && lower <= upper;
                    if !(continuous || ordered) {
                        return Err(RobotError::Invalid {
                            file: file.to_owned(),
                            field: format!("joint {}.limit", joint.name),
                            reason: format!("needs finite lower <= upper, got {lower} .. {upper}"),
                        });
                    }
                    if !(joint.limit.velocity.is_finite() && joint.limit.velocity > 0.0) {
                        return Err(RobotError::Invalid {
                            file: file.to_owned(),
                            field: format!("joint {}.limit.velocity", joint.name),
                            reason: format!("must be > 0, got {}", joint.limit.velocity),
                        });
                    }
                    let acceleration = side.acceleration_limits.get(&joint.name).copied();
                    if let Some(a) = acceleration
                        && !(a.is_finite() && a > 0.0)
                    {
                        return Err(RobotError::Invalid {
                            file: format!("{file} (side file)"),
                            field: format!("acceleration_limits.{}", joint.name),
                            reason: format!("must be > 0, got {a}"),
                        });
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
            link = joint.child.link.clone();
            chain_links.push((link.clone(), segments.len()));
        }
        if segments.len() >= MAX_FRAMES {
            return Err(unsupported(format!(
                "the chain has {} links; at most {} are supported",
                segments.len() + 1,
                MAX_FRAMES - 1
            )));
        }
        if joints.len() != DOF {
            return Err(unsupported(format!(
                "the chain has {} movable joints; armplan plans for {DOF}",
                joints.len()
            )));
        }
        for name in side.acceleration_limits.keys() {
            if !joints.iter().any(|j| &j.name == name) {
                return Err(RobotError::Invalid {
                    file: format!("{file} (side file)"),
                    field: format!("acceleration_limits.{name}"),
                    reason: "no movable joint has that name".into(),
                });
            }
        }

        let links = chain_links
            .iter()
            .map(|(name, frame)| {
                let shapes = robot
                    .links
                    .iter()
                    .find(|l| &l.name == name)
                    .map(|l| l.collision.iter().filter_map(shape).collect())
                    .unwrap_or_default();
                LinkInfo {
                    name: name.clone(),
                    frame: *frame,
                    shapes,
                }
            })
            .collect::<Vec<_>>();
        let tool = side.tool.unwrap_or(SideTool {
            link: None,
            radius: None,
        });
        let tcp_link =
            match &tool.link {
                Some(name) => links.iter().position(|l| &l.name == name).ok_or_else(|| {
                    RobotError::Invalid {
                        file: format!("{file} (side file)"),
                        field: "tool.link".into(),
                        reason: format!("`{name}` is not a link of the chain"),
                    }
                })?,
                None => links.len() - 1,
            };
        let tool_radius_m = tool.radius.unwrap_or(0.0);
        if !(tool_radius_m.is_finite() && tool_radius_m >= 0.0) {
            return Err(RobotError::Invalid {
                file: format!("{file} (side file)"),
                field: "tool.radius".into(),
                reason: format!("must be 0 or more, got {tool_radius_m}"),
            });
        }
        let safety_margin_m = side.collision.and_then(|c| c.safety_margin).unwrap_or(0.0);
        if !(safety_margin_m.is_finite() && safety_margin_m >= 0.0) {
            return Err(RobotError::Invalid {
                file: format!("{file} (side file)"),
                field: "collision.safety_margin".into(),
                reason: format!("must be 0 or more, got {safety_margin_m}"),
            });
        }
        let sweep_radius_m = sweep_radii(&segments, &links);
        let mut loaded = Robot {
            name: robot.name.clone(),
            tcp_frame: links[tcp_link].frame,
            joints,
            links,
            tcp_link,
            tool_radius_m,
            safety_margin_m,
            sweep_radius_m,
            wrist_reach_m: 0.0,
            segments,
        };
        loaded.wrist_reach_m = loaded.sampled_wrist_reach_m();
        Ok(loaded)
    }

    /// The chain, segment by segment: the fixed transform from the previous frame, then the
    /// joint's unit axis and index (`None` for a fixed joint). Frame `k + 1` is frame `k` times
    /// the transform times the rotation about the axis by that joint's position.
    pub fn chain(&self) -> Vec<ChainStep> {
        self.segments
            .iter()
            .map(|s| (s.origin, s.axis.map(|(a, j)| (a.into_inner(), j))))
            .collect()
    }

    /// The frame whose origin is on joint `j`'s axis (the child frame of its segment).
    pub fn joint_frame(&self, j: usize) -> Option<usize> {
        self.segments
            .iter()
            .position(|s| s.axis.is_some_and(|(_, k)| k == j))
            .map(|k| k + 1)
    }

    /// The world axis of joint `j` for frames from [`Robot::frames`].
    pub fn joint_axis_world(&self, j: usize, frames: &[Isometry3<f64>]) -> Option<Vector3<f64>> {
        let k = self.joint_frame(j)?;
        let (axis, _) = self.segments[k - 1].axis?;
        Some(frames[k].rotation * axis.into_inner())
    }

    /// Largest shoulder–wrist-centre distance over 4096 seeded configurations within the
    /// limits (continuous joints within ±π).
    fn sampled_wrist_reach_m(&self) -> f64 {
        use rand::{Rng, SeedableRng};
        let (Some(shoulder), Some(wrist)) = (self.joint_frame(1), self.joint_frame(4)) else {
            return 0.0;
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let mut frames = [Isometry3::identity(); MAX_FRAMES];
        let n = self.frame_count();
        let mut best: f64 = 0.0;
        for _ in 0..4096 {
            let q: [f64; DOF] = std::array::from_fn(|j| {
                let lo = self.joints[j].lower_rad.max(-std::f64::consts::PI);
                let hi = self.joints[j].upper_rad.min(std::f64::consts::PI);
                if hi > lo {
                    rng.random_range(lo..=hi)
                } else {
                    lo
                }
            });
            self.frames(&q, &mut frames[..n]);
            best = best.max(
                (frames[wrist].translation.vector - frames[shoulder].translation.vector).norm(),
            );
        }
        best
    }

    /// Number of frames (the base and one per segment).
    pub fn frame_count(&self) -> usize {
        self.segments.len() + 1
    }

    /// World (base) pose of every frame at joint positions `q`, into `out` (length
    /// [`Robot::frame_count`]). Allocation-free.
    pub fn frames(&self, q: &[f64; DOF], out: &mut [Isometry3<f64>]) {
        out[0] = Isometry3::identity();
        for (k, s) in self.segments.iter().enumerate() {
            let mut t = out[k] * s.origin;
            if let Some((axis, j)) = s.axis {
                t *= UnitQuaternion::from_axis_angle(&axis, q[j]);
            }
            out[k + 1] = t;
        }
    }

    /// World pose of link `link` (index into `links`).
    pub fn link_pose(&self, q: &[f64; DOF], link: usize) -> Isometry3<f64> {
        let mut frames = [Isometry3::identity(); MAX_FRAMES];
        self.frames(q, &mut frames[..self.frame_count()]);
        frames[self.links[link].frame]
    }

    /// The TCP pose.
    pub fn tcp_pose(&self, q: &[f64; DOF]) -> Isometry3<f64> {
        self.link_pose(q, self.tcp_link)
    }

    /// The TCP pose and the geometric Jacobian at it (rows: linear velocity, then angular;
    /// columns: joints in chain order). Allocation-free.
    pub fn jacobian(&self, q: &[f64; DOF]) -> (Isometry3<f64>, Matrix6<f64>) {
        let mut frames = [Isometry3::identity(); MAX_FRAMES];
        self.frames(q, &mut frames[..self.frame_count()]);
        let tcp = frames[self.tcp_frame];
        let p = tcp.translation.vector;
        let mut jac = Matrix6::zeros();
        for (k, s) in self.segments.iter().enumerate().take(self.tcp_frame) {
            if let Some((axis, j)) = s.axis {
                let frame = frames[k + 1];
                let z = frame.rotation * axis.into_inner();
                let o = frame.translation.vector;
                let v = z.cross(&(p - o));
                jac.fixed_view_mut::<3, 1>(0, j).copy_from(&v);
                jac.fixed_view_mut::<3, 1>(3, j).copy_from(&z);
            }
        }
        (tcp, jac)
    }

    /// The frame index of the last movable joint's child link.
    pub fn last_joint_frame(&self) -> usize {
        self.segments
            .iter()
            .rposition(|s| s.axis.is_some())
            .map_or(0, |k| k + 1)
    }

    /// The last movable joint's axis in the base frame, for frames computed by
    /// [`Robot::frames`].
    pub fn last_joint_axis_world(&self, frames: &[Isometry3<f64>]) -> Vector3<f64> {
        let k = self.last_joint_frame();
        match k.checked_sub(1).and_then(|i| self.segments[i].axis) {
            Some((axis, _)) => frames[k].rotation * axis.into_inner(),
            None => Vector3::z(),
        }
    }

    /// Joint positions clamped into their limits.
    pub fn clamp(&self, q: &[f64; DOF]) -> [f64; DOF] {
        std::array::from_fn(|j| self.joints[j].clamp(q[j]))
    }

    /// Whether every joint position is within its limits.
    pub fn within_limits(&self, q: &[f64; DOF]) -> bool {
        q.iter().zip(&self.joints).all(|(q, j)| j.contains(*q))
    }
}

fn pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, pi, ya),
    )
}

fn shape(c: &urdf_rs::Collision) -> Option<Shape> {
    let o = pose(&c.origin);
    match c.geometry {
        urdf_rs::Geometry::Cylinder { radius, length }
        | urdf_rs::Geometry::Capsule { radius, length } => {
            let half = Vector3::new(0.0, 0.0, length / 2.0);
            Some(Shape::Capsule {
                a: o * Point3::from(-half),
                b: o * Point3::from(half),
                radius_m: radius,
            })
        }
        urdf_rs::Geometry::Sphere { radius } => Some(Shape::Sphere {
            center: o * Point3::origin(),
            radius_m: radius,
        }),
        // Boxes and meshes: bounded by a sphere around the box / ignored for meshes (no
        // geometry without loading the mesh file).
        urdf_rs::Geometry::Box { ref size } => {
            let [x, y, z] = size.0;
            Some(Shape::Sphere {
                center: o * Point3::origin(),
                radius_m: 0.5 * (x * x + y * y + z * z).sqrt(),
            })
        }
        urdf_rs::Geometry::Mesh { .. } => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEG: f64 = std::f64::consts::PI / 180.0;

    fn flange(r: &Robot, q: [f64; 6]) -> Isometry3<f64> {
        let i = r
            .links
            .iter()
            .position(|l| l.name == "flange")
            .expect("flange");
        r.link_pose(&q, i)
    }

    #[test]
    fn the_bundled_arm_matches_the_robot_md_check_poses() {
        let r = Robot::bundled().expect("loads");
        assert_eq!(r.joints.len(), 6);
        assert_eq!(r.links[r.tcp_link].name, "tool");
        assert_eq!(r.tool_radius_m, 0.02);
        let zero = flange(&r, [0.0; 6]);
        assert!((zero.translation.vector - Vector3::new(-0.050, 0.0, 1.080)).norm() < 1e-9);
        let home = flange(&r, [0.0, 0.0, 90.0 * DEG, 0.0, 90.0 * DEG, 0.0]);
        assert!((home.translation.vector - Vector3::new(0.335, 0.0, 0.625)).norm() < 1e-9);
        let z = home.rotation * Vector3::z();
        assert!(
            (z - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-9,
            "flange points down"
        );
        let tcp = r.tcp_pose(&[0.0, 0.0, 90.0 * DEG, 0.0, 90.0 * DEG, 0.0]);
        assert!((tcp.translation.vector - Vector3::new(0.335, 0.0, 0.525)).norm() < 1e-9);
        assert_eq!(r.joints[2].lower_rad, 0.0);
        assert_eq!(r.joints[5].acceleration_rad_s2, Some(282.6));
    }

    #[test]
    fn the_compiled_chain_agrees_with_k() {
        let r = Robot::bundled().expect("loads");
        let urdf = urdf_rs::read_from_string(BUNDLED_URDF).expect("parses");
        let chain = k::Chain::<f64>::from(&urdf);
        for q in [
            [0.1, -0.4, 1.2, 0.7, -0.9, 2.0],
            [-2.0, 1.0, 0.3, -3.0, 1.9, -5.0],
            [0.0; 6],
        ] {
            chain.set_joint_positions(&q).expect("within limits");
            chain.update_transforms();
            for link in &r.links {
                let ours = r.link_pose(&q, r.links.iter().position(|l| l == link).expect("link"));
                let theirs = chain
                    .find_link(&link.name)
                    .and_then(|n| n.world_transform())
                    .expect("k has the link");
                let d = (ours.translation.vector
                    - Vector3::new(
                        theirs.translation.x,
                        theirs.translation.y,
                        theirs.translation.z,
                    ))
                .norm();
                assert!(d < 1e-12, "{}: {d}", link.name);
                let (qa, qb) = (ours.rotation, theirs.rotation);
                let dot = (qa.w * qb.w + qa.i * qb.i + qa.j * qb.j + qa.k * qb.k).abs();
                assert!((1.0 - dot) < 1e-12, "{}", link.name);
            }
        }
    }

    #[test]
    fn the_jacobian_matches_finite_differences() {
        let r = Robot::bundled().expect("loads");
        let q = [0.3, -0.2, 1.1, 0.4, 0.8, -0.6];
        let (tcp, jac) = r.jacobian(&q);
        let h = 1e-7;
        for j in 0..6 {
            let mut qp = q;
            qp[j] += h;
            let moved = r.tcp_pose(&qp);
            let v = (moved.translation.vector - tcp.translation.vector) / h;
            let w = (moved.rotation * tcp.rotation.inverse()).scaled_axis() / h;
            assert!(
                (v - jac.fixed_view::<3, 1>(0, j)).norm() < 1e-5,
                "joint {j} linear"
            );
            assert!(
                (w - jac.fixed_view::<3, 1>(3, j)).norm() < 1e-5,
                "joint {j} angular"
            );
        }
    }

    fn long_chain(links: usize) -> String {
        let mut s = String::from("<robot name=\"long\">");
        for i in 0..links {
            s += &format!("<link name=\"l{i}\"/>");
        }
        for i in 1..links {
            s += &format!(
                "<joint name=\"j{i}\" type=\"fixed\"><parent link=\"l{}\"/><child link=\"l{i}\"/></joint>",
                i - 1
            );
        }
        s + "</robot>"
    }

    #[test]
    fn unsupported_urdfs_say_why() {
        let cases = [
            (BUNDLED_URDF.replace("type=\"revolute\"", "type=\"prismatic\""), "prismatic"),
            (
                BUNDLED_URDF.replace(
                    "<robot name=\"melfa-rv4fl\">",
                    "<robot name=\"x\" xmlns:xacro=\"http://www.ros.org/wiki/xacro\">",
                ),
                "xacro",
            ),
            (
                BUNDLED_URDF.replace(
                    "<child link=\"tool\"/>",
                    "<child link=\"tool\"/>\n    <mimic joint=\"J1\"/>",
                ),
                "mimic",
            ),
            (
                BUNDLED_URDF.replace(
                    "</robot>",
                    "  <link name=\"extra\"/>\n  <joint name=\"side\" type=\"fixed\"><parent link=\"wrist\"/><child link=\"extra\"/></joint>\n</robot>",
                ),
                "branches at link `wrist`",
            ),
            ("<robot name=\"x\"><link name=\"a\"/></robot>".to_owned(), "0 movable joints"),
            (long_chain(40), "at most 31"),
            ("not xml at all".to_owned(), "not a valid URDF"),
        ];
        for (text, needle) in cases {
            let e = Robot::from_urdf_str("t.urdf", &text, None).expect_err(needle);
            let msg = e.to_string();
            assert!(msg.starts_with("t.urdf"), "{msg}");
            assert!(msg.contains(needle), "`{needle}` not in {msg}");
        }
    }
}
