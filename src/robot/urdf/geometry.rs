//! The links' collision geometry: URDF `<collision>` elements into shapes posed in the
//! frame of the chain link each moves with (module docs, "Geometry").

use std::path::Path;
use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Vector3};

use super::chain::Chain;
use super::mesh::{self, Resolver};
use super::origin::{finite_pose, pose};
use super::tree::{Base, Tree};
use super::{Errors, LinkInfo, LoadOptions, MAX_COORDINATE_M, RobotError, Shape};

/// Every link with its collision shapes: the chain's, then the fixed side links posed into
/// the chain link they hang from (a link above or beside a side-file base into the base's
/// frame). Geometry that cannot be loaded is an error, or a warning in `warnings` with
/// [`LoadOptions::allow_missing_geometry`].
pub(super) fn links(
    err: &Errors<'_>,
    tree: &Tree<'_>,
    chain: &Chain,
    base: &Base<'_>,
    dir: Option<&Path>,
    options: &LoadOptions,
    warnings: &mut Vec<String>,
) -> Result<Vec<LinkInfo>, RobotError> {
    let robot = tree.robot;
    let mut links = Vec::new();
    for (name, frame) in &chain.links {
        let Some(link) = robot.links.iter().find(|l| &l.name == name) else {
            continue;
        };
        let shapes = link_shapes(err, link, &Isometry3::identity(), dir, options, warnings)?;
        links.push(LinkInfo {
            name: name.clone(),
            frame: *frame,
            shapes,
            attached_to: None,
        });
    }
    for link in &robot.links {
        if chain.has(&link.name) {
            continue;
        }
        // Up through fixed joints (guaranteed: no movable joint is off the chain) to the chain.
        // A link above or beside a side-file base reaches the root instead: it is posed into
        // the base frame, rigid with the base.
        let mut to_frame = Isometry3::identity();
        let mut at = link.name.as_str();
        while !chain.has(at) {
            let Some(j) = tree.parent.get(at) else { break };
            to_frame = pose(&j.origin) * to_frame;
            at = j.parent.link.as_str();
        }
        let frame = match chain.links.iter().find(|(l, _)| l == at) {
            Some(&(_, frame)) => frame,
            None => {
                to_frame = base.from_root * to_frame;
                at = base.name;
                0
            }
        };
        let shapes = link_shapes(err, link, &to_frame, dir, options, warnings)?;
        links.push(LinkInfo {
            name: link.name.clone(),
            frame,
            shapes,
            attached_to: Some(at.to_owned()),
        });
    }
    Ok(links)
}

/// The collision shapes of one link in the frame `to_frame` maps its frame into. A body (a
/// `<visual>` or a mass) without a `<collision>` element, or an element that cannot be
/// loaded, is an error — or a warning with [`LoadOptions::allow_missing_geometry`].
fn link_shapes(
    err: &Errors<'_>,
    link: &urdf_rs::Link,
    to_frame: &Isometry3<f64>,
    dir: Option<&Path>,
    options: &LoadOptions,
    warnings: &mut Vec<String>,
) -> Result<Vec<Shape>, RobotError> {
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
                file: err.file.to_owned(),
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
                        file: err.file.to_owned(),
                        link: link.name.clone(),
                        mesh,
                        reason,
                    });
                }
            }
        }
    }
    Ok(shapes)
}

/// The shapes of one collision element in the frame `to_frame` maps its link's frame into.
/// Geometry that cannot be used is `Err((mesh URI if a mesh, reason))`.
pub(super) fn collision_shapes(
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
            // The caps' centres, along the element's own z.
            let half = Vector3::new(0.0, 0.0, length / 2.0);
            let (a, b, radius_m) = (o * Point3::from(-half), o * Point3::from(half), *radius);
            vec![match c.geometry {
                urdf_rs::Geometry::Cylinder { .. } => Shape::Cylinder { a, b, radius_m },
                _ => Shape::Capsule { a, b, radius_m },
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
