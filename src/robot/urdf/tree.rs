//! The link tree of a URDF: one root, one parent per link, no cycle; the tool link and
//! the planning base on the way to it.

use std::collections::BTreeMap;

use nalgebra::Isometry3;

use super::origin::{finite_pose, pose};
use super::{Errors, MAX_COORDINATE_M, RobotError, movable};

/// The parsed tree: links by name, each child's parent joint.
pub(super) struct Tree<'a> {
    pub(super) robot: &'a urdf_rs::Robot,
    pub(super) parent: BTreeMap<&'a str, &'a urdf_rs::Joint>,
}

impl<'a> Tree<'a> {
    pub(super) fn depth(&self, link: &str) -> usize {
        let mut d = 0;
        let mut at = link;
        while let Some(j) = self.parent.get(at) {
            d += 1;
            at = j.parent.link.as_str();
        }
        d
    }

    /// The joints from the root down to `link`.
    pub(super) fn path_to(&self, link: &'a str) -> Vec<&'a urdf_rs::Joint> {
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
    pub(super) fn deepest_fixed_descendant(&self, link: &'a str) -> &'a str {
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

    /// The tree of `robot`: every joint's links exist, its origin is finite, each link has one
    /// parent, and there is one root that every link reaches.
    pub(super) fn build(
        err: &Errors<'_>,
        robot: &'a urdf_rs::Robot,
    ) -> Result<(Tree<'a>, &'a urdf_rs::Link), RobotError> {
        let mut parent = BTreeMap::new();
        for j in &robot.joints {
            for (role, name) in [("parent", &j.parent.link), ("child", &j.child.link)] {
                if !robot.links.iter().any(|l| &l.name == name) {
                    return Err(err.invalid(
                        format!("joint {}.{role}", j.name),
                        format!("no link is named `{name}`"),
                    ));
                }
            }
            if !finite_pose(&j.origin) {
                return Err(err.invalid(
                    format!("joint {}.origin", j.name),
                    format!("xyz and rpy must be finite and within ±{MAX_COORDINATE_M}"),
                ));
            }
            if parent.insert(j.child.link.as_str(), j).is_some() {
                return Err(err.unsupported(format!(
                    "link `{}` is the child of two joints",
                    j.child.link
                )));
            }
        }
        let tree = Tree { robot, parent };
        let roots: Vec<&urdf_rs::Link> = robot
            .links
            .iter()
            .filter(|l| !tree.parent.contains_key(l.name.as_str()))
            .collect();
        let [root] = roots.as_slice() else {
            return Err(err.unsupported(format!(
                "expected one root link, found {} ({})",
                roots.len(),
                roots
                    .iter()
                    .map(|l| l.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        };
        // A cycle would leave no root or loop forever in `depth`; one root and one parent per
        // link make it a tree only if every link reaches the root.
        for l in &robot.links {
            let mut at = l.name.as_str();
            for _ in 0..=robot.links.len() {
                match tree.parent.get(at) {
                    Some(j) => at = j.parent.link.as_str(),
                    None => break,
                }
            }
            if at != root.name {
                return Err(err.unsupported(format!("link `{}` is on a cycle", l.name)));
            }
        }
        Ok((tree, root))
    }

    /// The tool link: the side file's `[tool] link`, else the deepest link below the deepest
    /// movable joint through fixed joints (the root for a robot without one).
    pub(super) fn tool_link(
        &self,
        err: &Errors<'_>,
        root: &'a urdf_rs::Link,
        side_link: Option<&'a str>,
    ) -> Result<&'a str, RobotError> {
        if let Some(name) = side_link {
            if !self.robot.links.iter().any(|l| l.name == name) {
                return Err(err.side("tool.link", format!("`{name}` is not a link of the robot")));
            }
            return Ok(name);
        }
        let deepest = self
            .robot
            .joints
            .iter()
            .filter(|j| movable(j))
            // Ties: the first in the file (`max_by_key` keeps the last maximum).
            .rev()
            .max_by_key(|j| self.depth(&j.child.link));
        Ok(match deepest {
            Some(j) => self.deepest_fixed_descendant(&j.child.link),
            None => root.name.as_str(),
        })
    }

    /// The base and the joints from it to `tool`: the root, or the side file's `base_link` on
    /// the way to the tool, reached from the root through fixed joints only (a `world` link,
    /// a mounting plate).
    pub(super) fn base(
        &self,
        err: &Errors<'_>,
        root: &'a urdf_rs::Link,
        side_base: Option<&'a str>,
        tool: &'a str,
    ) -> Result<Base<'a>, RobotError> {
        let mut joints = self.path_to(tool);
        let Some(name) = side_base else {
            return Ok(Base {
                name: root.name.as_str(),
                from_root: Isometry3::identity(),
                joints,
            });
        };
        let at = if name == root.name {
            Some(0)
        } else {
            joints
                .iter()
                .position(|j| j.child.link == name)
                .map(|k| k + 1)
        };
        let Some(k) = at else {
            return Err(err.side(
                "base_link",
                format!(
                    "`{name}` is not a link between the root `{}` and the tool link `{tool}`",
                    root.name
                ),
            ));
        };
        if let Some(j) = joints[..k].iter().find(|j| movable(j)) {
            return Err(err.side(
                "base_link",
                format!(
                    "joint `{}` between the root and `{name}` is movable: the base must be fixed to the root",
                    j.name
                ),
            ));
        }
        let root_from_base = joints[..k]
            .iter()
            .fold(Isometry3::identity(), |t, j| t * pose(&j.origin));
        joints.drain(..k);
        Ok(Base {
            name,
            from_root: root_from_base.inverse(),
            joints,
        })
    }
}

/// The planning base: its link, the transform from the root's frame into its frame, and the
/// joints from it to the tool link.
pub(super) struct Base<'a> {
    pub(super) name: &'a str,
    pub(super) from_root: Isometry3<f64>,
    pub(super) joints: Vec<&'a urdf_rs::Joint>,
}
