//! The arm: a serial robot of 6 or 7 movable joints loaded from URDF ([`urdf`]: urdf-rs, meshes by
//! [`mesh`]), compiled into a chain of fixed transforms and joint rotations for allocation-free
//! forward kinematics and Jacobians, with the joint limits, the tool (TCP), the collision
//! shapes of every link (capsules, spheres and convex mesh pieces) and the self-collision
//! matrix ([`self_collision`]).
//!
//! Frames: the base frame is the URDF root link's; link `L`'s frame is the frame of the joint
//! whose child it is (URDF convention); a fixed side link has the frame of the chain link it
//! hangs from, its shapes posed into it. The TCP is the frame of the tool link. Units: metres,
//! radians (URDF's).
//!
//! `k` (urdf-rs + k, as the rest of the ecosystem) is used to cross-check the compiled chain in
//! the tests; armplan's own chain is what the planners call (k mutates through locks and
//! allocates).

pub mod arm;
pub mod body_sweep;
pub mod collision;
mod describe;
pub mod distal;
pub mod endpoints;
pub mod ik;
mod joints;
pub mod kinematics;
pub mod mesh;
pub mod orientation;
pub mod pair_cells;
pub mod self_collision;
mod shape;
pub mod spline;
pub mod srdf;
pub mod sweep;
pub mod timing;
pub mod trajectory;
pub mod urdf;

use std::path::Path;
use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Unit, Vector3};

pub use describe::describe;
pub use mesh::ConvexPiece;
pub use orientation::ToolOrientation;
pub use shape::Shape;
pub use urdf::LoadOptions;

pub use joints::{Jacobian, Joints, MAX_DOF, MIN_DOF};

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
    /// Collision geometry that cannot be loaded (never skipped silently).
    #[error("{file}: link `{link}`: {}{reason}", mesh.as_ref().map(|m| format!("collision mesh `{m}`: ")).unwrap_or_default())]
    Geometry {
        file: String,
        link: String,
        mesh: Option<String>,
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
    /// From the side file; `None` when not given ([`Robot::acceleration_limit`] has the
    /// default).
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

/// The TCP speed and acceleration the joint limits allow ([`Robot::tcp_limits`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TcpLimits {
    pub speed_m_s: f64,
    pub accel_m_s2: f64,
}

/// A link: its name, the chain segment whose frame it has, and its collision shapes.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkInfo {
    pub name: String,
    /// Index into the chain's segments of the frame this link has (0: the base frame).
    pub frame: usize,
    pub shapes: Vec<Shape>,
    /// For a fixed side link (off the chain): the chain link it hangs from.
    pub attached_to: Option<String>,
}

/// One step of the chain: a fixed transform, then a rotation about `axis` by joint `joint`
/// (none for a fixed joint).
#[derive(Debug, Clone, PartialEq)]
struct Segment {
    origin: Isometry3<f64>,
    axis: Option<(Unit<Vector3<f64>>, usize)>,
    /// `r ⊗ (0, a)` for the origin's rotation `r` and the axis `a` (zero for a fixed joint):
    /// the rotation of origin and joint together at angle `θ` is
    /// `cos(θ/2) r + sin(θ/2) (r ⊗ (0, a))`, one quaternion product fewer per joint
    /// ([`Robot::frames_to`]).
    turned: nalgebra::Quaternion<f64>,
}

impl Segment {
    fn new(origin: Isometry3<f64>, axis: Option<(Unit<Vector3<f64>>, usize)>) -> Self {
        let turned = match axis {
            Some((a, _)) => {
                *origin.rotation.quaternion() * nalgebra::Quaternion::from_imag(a.into_inner())
            }
            None => nalgebra::Quaternion::new(0.0, 0.0, 0.0, 0.0),
        };
        Self {
            origin,
            axis,
            turned,
        }
    }
}

/// One step of [`Robot::chain`]: the fixed transform, then the joint's axis and index.
pub type ChainStep = (Isometry3<f64>, Option<(Vector3<f64>, usize)>);

/// A loaded, validated robot.
#[derive(Debug, Clone, PartialEq)]
pub struct Robot {
    pub name: String,
    pub joints: Vec<JointInfo>,
    /// The chain's links in chain order, then the fixed side links.
    pub links: Vec<LinkInfo>,
    /// Index into `links` of the TCP link.
    pub tcp_link: usize,
    /// Tool radius (m), the agent radius of the arm scenes.
    pub tool_radius_m: f64,
    /// The whole-arm clearance every trajectory point must keep from every obstacle (m; side
    /// file `[collision] safety_margin`, default 0). Scenarios and requests may override it.
    pub safety_margin_m: f64,
    /// The clearance two links checked for self-collision must keep (m; side file
    /// `[collision] self_margin`, default 0: contact-free).
    pub self_margin_m: f64,
    /// The reference configuration (side file `home_rad`, default all zeros).
    pub home_rad: Joints,
    /// Where a redundant (seven-joint) arm's IK steers its self-motion: the side file's
    /// `home_rad` if given, else the middle of each joint's range.
    pub preferred_rad: Joints,
    /// For each joint, an upper bound on the distance from its axis to any point of the
    /// collision shapes it moves (m; `sweep_radii`).
    pub sweep_radius_m: Joints,
    /// [`Robot::sweep_radius_m`] link by link (`link_sweep_radii`): link `l` moves at most
    /// `Σ_j |Δq_j| · R_l,j`, two links relative to each other only by the joints between them
    /// ([`Robot::pair_sweep_m`]).
    pub link_sweep_m: Vec<Joints>,
    /// Link by link, for each joint beyond the link, a bound on the distance from its axis to
    /// any of the link's points (`link_reach_beyond`): the other half of a pair's weights.
    pub link_reach_m: Vec<Joints>,
    /// The shoulder (J2's frame) to wrist centre (J5's frame) distance's largest value over
    /// the joint limits (m), sampled at load: how far the wrist centre can get from the
    /// shoulder ([`arm::reach`]).
    pub wrist_reach_m: f64,
    /// The shoulder and the reach beyond which nothing is reachable ([`Robot::reach_bound`]),
    /// worked out at load: every IK solve tests it first.
    reach: (nalgebra::Vector3<f64>, f64),
    /// The TCP speed (m/s) and acceleration (m/s²) the joint limits allow in every direction
    /// with the tool orientation held, conservatively over the joint space
    /// ([`Robot::sampled_tcp_limits`]): what the arm's local planner is timed by.
    pub tcp_limits: TcpLimits,
    /// What loading accepted but could not check or had to assume (geometry not loaded with
    /// `--allow-missing-geometry`, default limits): shown with the robot and every plan.
    pub warnings: Vec<String>,
    /// Chain joints the side file holds at a position (name, rad): fixed for the planner, so a
    /// seven-joint arm plans as six (`[locked_joints]`).
    pub locked_joints: Vec<(String, f64)>,
    /// Which link pairs are checked for self-collision.
    pub self_collision: self_collision::Matrix,
    /// The SRDF's chain groups ([`srdf`]; none without an SRDF).
    pub planning_groups: Vec<srdf::PlanningGroup>,
    /// The collision shapes ready to pose (built once at load).
    pub collision: Arc<collision::ArmShapes>,
    /// The bodies (the links with shapes on one frame) and the joints' axes, for the
    /// pose-dependent travel bounds of the continuous checks (built once at load, after
    /// `collision`).
    pub body_sweep: Arc<body_sweep::BodySweep>,
    /// The self pairs two joints apart, bounded by cells of those joints' angles
    /// ([`pair_cells`]), worked out as the checks ask.
    pub pair_cells: Arc<pair_cells::PairCells>,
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
fn sweep_radii(segments: &[Segment], links: &[LinkInfo], dof: usize) -> Joints {
    let mut out = Joints::zeros(dof);
    for (k, s) in segments.iter().enumerate() {
        let Some((_, j)) = s.axis else { continue };
        // The joint's axis passes through the origin of frame k + 1.
        for link in links.iter().filter(|l| l.frame > k) {
            out[j] = f64::max(out[j], radius_about(segments, k, link));
        }
    }
    out
}

/// The bound on the distance from the axis of segment `k`'s joint (through the origin of
/// frame `k + 1`) to any point of `link`'s shapes: the fixed offsets from that frame to the
/// link's, plus the farthest point of its shapes in its frame.
fn radius_about(segments: &[Segment], k: usize, link: &LinkInfo) -> f64 {
    let offsets: f64 = segments[k + 1..link.frame]
        .iter()
        .map(|s| s.origin.translation.vector.norm())
        .sum();
    let extent = link
        .shapes
        .iter()
        .map(|shape| shape.extent_from(&Point3::origin()))
        .fold(0.0, f64::max);
    offsets + extent
}

/// [`sweep_radii`] link by link: entry `l` holds, for each joint, the bound on the distance
/// from its axis to any point of link `l`'s shapes (0 for a joint that does not move the link,
/// and for a link without shapes).
fn link_sweep_radii(segments: &[Segment], links: &[LinkInfo], dof: usize) -> Vec<Joints> {
    let mut out = vec![Joints::zeros(dof); links.len()];
    for (k, s) in segments.iter().enumerate() {
        let Some((_, j)) = s.axis else { continue };
        // The joint's axis passes through the origin of frame k + 1.
        for (l, link) in links.iter().enumerate().filter(|(_, l)| l.frame > k) {
            if !link.shapes.is_empty() {
                out[l][j] = radius_about(segments, k, link);
            }
        }
    }
    out
}

/// Angles of the first joint past a link at which the second's axis is placed to measure the
/// link's reach from it ([`link_reach_beyond`]).
const REACH_ANGLES: usize = 360;

/// For each link, each joint *beyond* it (one that does not move it) and for every
/// configuration, an upper bound on the distance from the joint's axis to any point of the
/// link's shapes (0 for the joints that move the link, and for a link without shapes): the
/// first joint past the link (and the fixed joints before it) has its axis fixed in the
/// link's frame, so that distance is measured exactly; the second's axis turns with the first
/// only, so it is measured at [`REACH_ANGLES`] angles of the first, the largest plus what the
/// angles in between can add; each later one's axis passes through its frame's origin, no
/// farther from the first's than the fixed offsets in between (the second's too, where that
/// is less). On MotionBenchMaker's UR5, the base's reach from the shoulder's lift axis, which
/// meets the base's axis, is its distance from that axis, not from a point on it.
///
/// Turning joint `j` changes the distance between a link before it and one after it at a
/// rate of at most `|q̇_j|` times the distance from the axis of *either* link's nearest
/// point (the two links' witness points close in along their normal, and the normal
/// component of their relative velocity is the same seen from either link), so a pair's
/// weight for `j` is the smaller of the two links' ([`Robot::pair_sweep_m`]): the base, a
/// cylinder about the first joint's axis, is its radius from that axis, not the tool's reach.
fn link_reach_beyond(segments: &[Segment], links: &[LinkInfo], dof: usize) -> Vec<Joints> {
    let mut out = vec![Joints::zeros(dof); links.len()];
    for (l, link) in links.iter().enumerate() {
        if link.shapes.is_empty() {
            continue;
        }
        let extent_from_line = |o: &Point3<f64>, d: &Vector3<f64>| {
            link.shapes
                .iter()
                .map(|s| s.extent_from_line(o, d))
                .fold(0.0, f64::max)
        };
        // The link's frame to frame `k`, while no joint lies between them.
        let mut fixed = Some(Isometry3::identity());
        // Past the first joint: its axis' point (link frame), the link's extent from it and
        // the fixed offsets since.
        let mut beyond = (0.0, 0.0);
        // The first joint's frame at angle 0 (link frame), its axis and the link's extent
        // from it, and the fixed segments since, until the second joint.
        let mut first: Option<(Isometry3<f64>, Unit<Vector3<f64>>, f64)> = None;
        let mut since = Isometry3::identity();
        for s in segments.iter().skip(link.frame) {
            match fixed {
                Some(t) => {
                    if let Some((axis, j)) = s.axis {
                        let o = t * Point3::from(s.origin.translation.vector);
                        let d = t.rotation * (s.origin.rotation * axis.into_inner());
                        out[l][j] = extent_from_line(&o, &d);
                        let extent = link
                            .shapes
                            .iter()
                            .map(|shape| shape.extent_from(&o))
                            .fold(0.0, f64::max);
                        beyond = (extent, 0.0);
                        first = Some((t * s.origin, axis, out[l][j]));
                        fixed = None;
                    } else {
                        fixed = Some(t * s.origin);
                    }
                }
                None => {
                    beyond.1 += s.origin.translation.vector.norm();
                    match (s.axis, first.take()) {
                        (Some((axis, j)), Some((frame, first_axis, radius_m))) => {
                            // The second joint: its axis turns with the first about the
                            // first's, so its distance from the link is measured at every
                            // angle of the first (`REACH_ANGLES` of them) — the distance moves
                            // by at most the link's radius about the first axis times the
                            // angle, so half a step's worth bounds it in between.
                            let line = since * s.origin;
                            let (o, d) = (
                                Point3::from(line.translation.vector),
                                line.rotation * axis.into_inner(),
                            );
                            let step = std::f64::consts::TAU / REACH_ANGLES as f64;
                            let sampled = (0..REACH_ANGLES)
                                .map(|i| {
                                    let turned = frame
                                        * nalgebra::UnitQuaternion::from_axis_angle(
                                            &first_axis,
                                            i as f64 * step,
                                        );
                                    extent_from_line(&(turned * o), &(turned * d))
                                })
                                .fold(0.0, f64::max);
                            out[l][j] = (beyond.0 + beyond.1).min(sampled + radius_m * step / 2.0);
                        }
                        (Some((_, j)), None) => out[l][j] = beyond.0 + beyond.1,
                        (None, first_joint) => {
                            since *= s.origin;
                            first = first_joint;
                        }
                    }
                }
            }
        }
    }
    out
}

/// The bundled arm's home configuration (robots/README.md): elbow and wrist at 90°, the flange
/// pointing down at (0.335, 0, 0.625).
pub const HOME_RAD: [f64; 6] = [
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
pub const BUNDLED_SRDF: &str = include_str!("../../robots/melfa-rv4fl.srdf");

impl Robot {
    /// The bundled RV-4FL stand-in (built once per process, then cloned).
    pub fn bundled() -> Result<Robot, RobotError> {
        static BUNDLED: std::sync::OnceLock<Result<Robot, String>> = std::sync::OnceLock::new();
        BUNDLED
            .get_or_init(|| {
                urdf::from_str_embedded(
                    "bundled:melfa-rv4fl",
                    BUNDLED_URDF,
                    Some(BUNDLED_SIDE),
                    None,
                    &LoadOptions::default(),
                    Some(BUNDLED_SRDF),
                )
                .map_err(|e| e.to_string())
            })
            .clone()
            .map_err(|reason| RobotError::Unsupported {
                file: "bundled:melfa-rv4fl".into(),
                reason,
            })
    }

    /// Loads `path` and, if present, its side file (same stem, `.toml`), with the default
    /// [`LoadOptions`] (`ROS_PACKAGE_PATH` and the URDF's directories for meshes).
    pub fn load(path: &Path) -> Result<Robot, RobotError> {
        urdf::load(path, &LoadOptions::with_package_paths(Vec::new()))
    }

    /// Loads `path` with `options` ([`urdf`]).
    pub fn load_with(path: &Path, options: &LoadOptions) -> Result<Robot, RobotError> {
        urdf::load(path, options)
    }

    /// Parses and validates URDF text (`file` names it in errors) with an optional side file;
    /// mesh paths resolve as for a file in the current directory.
    pub fn from_urdf_str(file: &str, urdf: &str, side: Option<&str>) -> Result<Robot, RobotError> {
        urdf::from_str(file, urdf, side, None, &LoadOptions::default())
    }

    /// [`Robot::from_urdf_str`] whose side file's `[collision] srdf` is given as text (an
    /// embedded description has no directory to read it from).
    pub fn from_urdf_str_with_srdf(
        file: &str,
        urdf: &str,
        side: Option<&str>,
        srdf: &str,
    ) -> Result<Robot, RobotError> {
        urdf::from_str_embedded(file, urdf, side, None, &LoadOptions::default(), Some(srdf))
    }

    /// What loading derives from the chain and the shapes: the sweep radii, the wrist reach
    /// and the posable collision shapes.
    fn finish(&mut self) {
        self.sweep_radius_m = sweep_radii(&self.segments, &self.links, self.dof());
        self.link_sweep_m = link_sweep_radii(&self.segments, &self.links, self.dof());
        self.link_reach_m = link_reach_beyond(&self.segments, &self.links, self.dof());
        self.wrist_reach_m = self.sampled_wrist_reach_m();
        self.reach = self.shoulder_and_reach();
        self.tcp_limits = self.sampled_tcp_limits();
        self.collision = std::sync::Arc::new(collision::ArmShapes::build(self));
        self.body_sweep = Arc::new(body_sweep::BodySweep::new(self));
        self.pair_cells = Arc::new(pair_cells::PairCells::new(self));
    }

    /// The arm-travel bound `D = Σ_j R_j |Δq_j|` between configurations `a` and `b` (m, with
    /// [`Robot::sweep_radius_m`]): under the joint-space line between them no point of the arm
    /// moves farther, and no two of its links close in on each other by more.
    pub fn travel_bound_m(&self, a: &Joints, b: &Joints) -> f64 {
        // Zipped slices, not indices: no bounds check per joint (the trees' nearest-node scan
        // calls this once per node and extension).
        self.sweep_radius_m
            .iter()
            .zip(a.iter().zip(b.iter()))
            .map(|(r, (x, y))| r * (x - y).abs())
            .sum()
    }

    /// For links `la` and `lb`, each joint's weight in the bound on how much their distance
    /// can change (m/rad): a joint that moves both turns them together (a serial chain: both
    /// hang beyond it) and changes nothing between them; one that moves only one of them
    /// changes their distance at most at its rate times the distance from its axis of either
    /// link — the smaller of the moved link's radius about it ([`Robot::link_sweep_m`]) and
    /// the other link's reach from it ([`Robot::link_reach_m`], `link_reach_beyond`). So the
    /// base's first joint, which carries the whole arm, never changes a distance between two
    /// links it carries, and changes one between the base and a link by the base's radius.
    pub fn pair_sweep_m(&self, la: usize, lb: usize) -> Joints {
        let (fa, fb) = (self.links[la].frame, self.links[lb].frame);
        let mut out = Joints::zeros(self.dof());
        for (k, s) in self.segments.iter().enumerate() {
            let Some((_, j)) = s.axis else { continue };
            match (fa > k, fb > k) {
                (true, false) => out[j] = self.link_sweep_m[la][j].min(self.link_reach_m[lb][j]),
                (false, true) => out[j] = self.link_sweep_m[lb][j].min(self.link_reach_m[la][j]),
                _ => {}
            }
        }
        out
    }

    /// The home configuration within the limits: the IK seed for TCP starts and the pose whose
    /// tool orientation is the default.
    pub fn home(&self) -> Joints {
        self.clamp(&self.home_rad)
    }

    /// The planning frame: the name of the base link (frame 0), in which every position of a
    /// request is given.
    pub fn root_link_name(&self) -> &str {
        self.links
            .iter()
            .find(|l| l.frame == 0)
            .map_or("", |l| l.name.as_str())
    }

    /// Whether `group`'s chain is the one this robot plans: its base stands with the base
    /// and its tip is moved by every joint of the chain (the TCP link, or a link fixed to
    /// the last joint's link or beyond it).
    pub fn plans_group(&self, group: &srdf::PlanningGroup) -> bool {
        let frame = |name: &str| self.links.iter().find(|l| l.name == name).map(|l| l.frame);
        let last_joint_frame = self
            .segments
            .iter()
            .rposition(|s| s.axis.is_some())
            .map_or(0, |k| k + 1);
        matches!(frame(&group.base_link), Some(f) if f <= self.base_rigid_frame())
            && matches!(frame(&group.tip_link), Some(f) if f >= last_joint_frame)
    }

    /// The largest frame index rigid with the base (no movable joint before it): links with
    /// such frames stand with the base and are exempt from the floor check.
    pub fn base_rigid_frame(&self) -> usize {
        self.segments
            .iter()
            .position(|s| s.axis.is_some())
            .unwrap_or(self.segments.len())
    }

    /// The largest frame index whose links keep their height whatever the joints do: every
    /// movable joint before it turns about the vertical (its axis, in the base frame, along z —
    /// turns about z keep it so). Links with such frames are exempt from the floor check, like
    /// the base: where they are low (Franka's `panda_link1` reaches down over its base), that
    /// is the mounting, and no motion brings them nearer the floor.
    pub fn floor_level_frame(&self) -> usize {
        let mut rotation = nalgebra::UnitQuaternion::identity();
        for (i, s) in self.segments.iter().enumerate() {
            rotation *= s.origin.rotation;
            if let Some((axis, _)) = &s.axis {
                let world = rotation * axis.into_inner();
                if world.x.hypot(world.y) > 1e-9 * world.norm() {
                    return i;
                }
            }
        }
        self.segments.len()
    }

    /// Number of movable joints before frame `frame`: links with equal counts are one rigid
    /// body.
    pub fn body_of_frame(&self, frame: usize) -> usize {
        self.segments[..frame.min(self.segments.len())]
            .iter()
            .filter(|s| s.axis.is_some())
            .count()
    }

    /// Joint `j`'s acceleration limit (rad/s²) and whether it is the default
    /// ([`urdf::DEFAULT_ACCELERATION_PER_S`]).
    pub fn acceleration_limit(&self, j: usize) -> (f64, bool) {
        let joint = &self.joints[j];
        match joint.acceleration_rad_s2 {
            Some(a) => (a, false),
            None => (
                joint.velocity_rad_s * urdf::DEFAULT_ACCELERATION_PER_S,
                true,
            ),
        }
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
        use rand::SeedableRng;
        let (Some(shoulder), Some(wrist)) = (self.joint_frame(1), self.joint_frame(self.dof() - 2))
        else {
            return 0.0;
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let mut frames = [Isometry3::identity(); MAX_FRAMES];
        let n = self.frame_count();
        let mut best: f64 = 0.0;
        for _ in 0..4096 {
            let q = self.random_configuration(&mut rng);
            self.frames(&q, &mut frames[..n]);
            best = best.max(
                (frames[wrist].translation.vector - frames[shoulder].translation.vector).norm(),
            );
        }
        best
    }

    /// The TCP limits of [`Robot::tcp_limits`]. At 1024 seeded configurations uniform within
    /// the joint limits, the largest TCP speed along each of ±x, ±y, ±z with the orientation
    /// held that keeps every joint velocity within its limit — `min_j ω_j / |(J⁺ [d; 0])_j|`
    /// over the six directions `d` — and likewise for the acceleration with the joint
    /// acceleration limits (the velocity-product term `J̇ q̇` left out: it vanishes at rest).
    /// The limit is half the median over the configurations: a planning assumption, not a
    /// guarantee — near-singular configurations, where the bound tends to zero, do not set it,
    /// and the arm check holds the joint limits on every timed motion (a local plan that
    /// exceeds them is re-planned slower). For the bundled arm: 0.34 m/s and 7.6 m/s².
    pub fn sampled_tcp_limits(&self) -> TcpLimits {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut speeds = Vec::with_capacity(1024);
        let mut accels = Vec::with_capacity(1024);
        for _ in 0..1024 {
            let q = self.random_configuration(&mut rng);
            if let Some(l) = self.tcp_limits_at(&q) {
                speeds.push(l.speed_m_s);
                accels.push(l.accel_m_s2);
            }
        }
        let half_median = |mut x: Vec<f64>| {
            x.sort_by(f64::total_cmp);
            0.5 * x.get(x.len() / 2).copied().unwrap_or(0.0)
        };
        TcpLimits {
            speed_m_s: half_median(speeds),
            accel_m_s2: half_median(accels),
        }
    }

    /// The TCP speed and acceleration along each of ±x, ±y, ±z with the orientation held that
    /// keep every joint within its velocity and acceleration limits at `q` (the least over the
    /// three axes: `min_j ω_j / |(J⁺ [d; 0])_j|`, with `J⁺` the least-norm inverse of
    /// [`kinematics::JointRates`]); `None` at a singularity.
    pub fn tcp_limits_at(&self, q: &Joints) -> Option<TcpLimits> {
        let (_, jac) = self.jacobian(q);
        let rates = kinematics::JointRates::new(&jac, self.dof())?;
        let (mut v, mut a) = (f64::INFINITY, f64::INFINITY);
        for axis in 0..3 {
            let mut twist = nalgebra::Vector6::zeros();
            twist[axis] = 1.0;
            let qd = rates.solve(&twist);
            for (j, joint) in self.joints.iter().enumerate() {
                let rate = qd[j].abs();
                if rate > 0.0 {
                    v = v.min(joint.velocity_rad_s / rate);
                    a = a.min(self.acceleration_limit(j).0 / rate);
                }
            }
        }
        (v.is_finite() && a.is_finite()).then_some(TcpLimits {
            speed_m_s: v,
            accel_m_s2: a,
        })
    }

    /// A configuration uniform within the joint limits, continuous joints and wider ranges
    /// within ±π (which covers every pose).
    pub fn random_configuration(&self, rng: &mut impl rand::Rng) -> Joints {
        Joints::from_fn(self.dof(), |j| {
            let lo = self.joints[j].lower_rad.max(-std::f64::consts::PI);
            let hi = self.joints[j].upper_rad.min(std::f64::consts::PI);
            if hi > lo {
                rng.random_range(lo..=hi)
            } else {
                lo
            }
        })
    }

    /// Joint positions clamped into their limits.
    pub fn clamp(&self, q: &Joints) -> Joints {
        Joints::from_fn(self.dof(), |j| self.joints[j].clamp(q[j]))
    }

    /// Whether every joint position is within its limits.
    pub fn within_limits(&self, q: &Joints) -> bool {
        q.len() == self.dof() && q.iter().zip(&self.joints).all(|(q, j)| j.contains(*q))
    }

    /// The number of movable (planned) joints: [`MIN_DOF`] to [`MAX_DOF`].
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// One value per joint, all zero.
    pub fn zeros(&self) -> Joints {
        Joints::zeros(self.dof())
    }
}

#[cfg(test)]
mod tests;
