//! URDF loading: a published robot description (urdf-rs) and its optional side file, validated
//! once into a [`Robot`].
//!
//! **The chain.** armplan plans for the serial chain from the root link (or the side file's
//! `base_link`) to the tool link (side
//! file `[tool] link`, else the tip of the SRDF's first `<chain>` planning group —
//! [`super::srdf`] — else the deepest link below the deepest movable joint, reached through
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

use super::mesh::{self, Resolver};
use super::{
    JointInfo, Joints, LinkInfo, MAX_DOF, MAX_FRAMES, MIN_DOF, Robot, RobotError, Segment, Shape,
    TcpLimits, self_collision,
};

mod chain;
mod geometry;
mod origin;
mod side;
mod tree;

use self::tree::Tree;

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

#[derive(Debug, Clone, Default, serde::Deserialize)]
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

#[derive(Debug, Clone, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct SideCollision {
    /// m; see [`Robot::safety_margin_m`].
    safety_margin: Option<f64>,
    /// m; see [`Robot::self_margin_m`].
    self_margin: Option<f64>,
    /// An SRDF path relative to the side file.
    srdf: Option<String>,
}

#[derive(Debug, Clone, Default, serde::Deserialize)]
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

/// How a load error names the file: the URDF's own problems and the side file's.
struct Errors<'a> {
    file: &'a str,
}

impl Errors<'_> {
    /// A construct armplan does not plan for.
    fn unsupported(&self, reason: String) -> RobotError {
        RobotError::Unsupported {
            file: self.file.to_owned(),
            reason,
        }
    }

    /// A URDF field with a value that cannot be right.
    fn invalid(&self, field: String, reason: String) -> RobotError {
        RobotError::Invalid {
            file: self.file.to_owned(),
            field,
            reason,
        }
    }

    /// A side-file field with a value that cannot be right.
    fn side(&self, field: &str, reason: String) -> RobotError {
        RobotError::Invalid {
            file: format!("{} (side file)", self.file),
            field: field.to_owned(),
            reason,
        }
    }
}

/// [`from_str`], with the text of the side file's `srdf` given (an embedded robot has no
/// directory to read it from). One stage per part of the description: the tree, the tool
/// and the base, the chain's joints, the links' geometry, the side file's limits, margins
/// and reference poses, the self-collision matrix (the private modules `tree`, `chain`,
/// `geometry` and `side`).
pub fn from_str_embedded(
    file: &str,
    urdf: &str,
    side_text: Option<&str>,
    dir: Option<&Path>,
    options: &LoadOptions,
    embedded_srdf: Option<&str>,
) -> Result<Robot, RobotError> {
    let err = Errors { file };
    if urdf.contains("<xacro:") {
        return Err(err.unsupported(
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
            toml::from_str(text).map_err(|e| err.side("side file", e.message().to_owned()))?
        }
        None => SideFile::default(),
    };
    let (tree, root) = Tree::build(&err, &robot)?;
    let tool_side = side.tool.clone().unwrap_or_default();
    let collision = side.collision.clone().unwrap_or_default();
    let srdf_text = side::srdf_text(options, collision.srdf.as_deref(), dir, embedded_srdf)?;
    let planning_groups = match &srdf_text {
        Some((name, text)) => {
            super::srdf::chain_groups(text).map_err(|reason| RobotError::Invalid {
                file: name.clone(),
                field: "group".into(),
                reason,
            })?
        }
        None => Vec::new(),
    };
    // The tool link: the side file's, else the first SRDF chain group's tip.
    let srdf_tip = planning_groups
        .iter()
        .map(|g| g.tip_link.as_str())
        .find(|tip| robot.links.iter().any(|l| l.name == *tip));
    let tool_name = tree.tool_link(&err, root, tool_side.link.as_deref().or(srdf_tip))?;
    let base = tree.base(&err, root, side.base_link.as_deref(), tool_name)?;
    let chain = chain::build(&err, base.name, &base.joints, &side)?;
    chain.check(&err, &robot, &side, base.name, tool_name)?;
    let mut warnings = Vec::new();
    let links = geometry::links(&err, &tree, &chain, &base, dir, options, &mut warnings)?;
    let tcp_link = links
        .iter()
        .position(|l| l.name == tool_name)
        .unwrap_or(links.len().saturating_sub(1));
    let (joints, segments, locked) = (chain.joints, chain.segments, chain.locked);
    if let Some(w) = side::defaulted_accelerations(&joints) {
        warnings.push(w);
    }
    let reach_m: f64 = segments
        .iter()
        .map(|s| s.origin.translation.vector.norm())
        .sum();
    let tool_radius_m = side::tool_radius(&err, tool_side.radius, reach_m)?;
    // The declared tool radius is a ball about the TCP, part of the tool link's geometry: the
    // point planners plan the TCP as that ball, and every check holds the arm's real shapes
    // and it to the margin (a tool cylinder ending at the TCP has a flat end; the ball is what
    // the side file says reaches beyond it).
    let mut links = links;
    if tool_radius_m > 0.0
        && let Some(tool) = links.get_mut(tcp_link)
    {
        tool.shapes.push(Shape::Sphere {
            center: nalgebra::Point3::origin(),
            radius_m: tool_radius_m,
        });
    }
    let safety_margin_m = side::margin(
        &err,
        "collision.safety_margin",
        collision.safety_margin,
        reach_m,
    )?;
    let self_margin_m = side::margin(
        &err,
        "collision.self_margin",
        collision.self_margin,
        reach_m,
    )?;
    let (home_rad, preferred_rad) = side::home(&err, side.home_rad.as_deref(), &joints)?;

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
        link_reach_m: Vec::new(),
        wrist_reach_m: 0.0,
        reach: (nalgebra::Vector3::zeros(), 0.0),
        tcp_limits: TcpLimits::default(),
        warnings,
        locked_joints: locked,
        self_collision: self_collision::Matrix::default(),
        planning_groups,
        collision: Arc::default(),
        body_sweep: Arc::default(),
        pair_cells: Arc::default(),
        segments,
    };
    loaded.finish();
    loaded.self_collision = side::self_collision_matrix(&mut loaded, srdf_text)?;
    Ok(loaded)
}

fn movable(j: &urdf_rs::Joint) -> bool {
    !matches!(j.joint_type, urdf_rs::JointType::Fixed)
}
