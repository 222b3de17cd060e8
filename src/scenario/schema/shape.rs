//! An obstacle's shape as scenario files and requests give it: `shape` (`sphere`, the default,
//! `box`, `cylinder`, `capsule` or `mesh`), its sizes and its orientation, into an [`Obstacle`].
//!
//! A mesh is a triangle soup in its own frame (posed by the obstacle's centre and quaternion):
//! inline vertices and triangles, or a file the caller has read ([`MeshFields`]). It becomes
//! what a robot's link mesh becomes ([`crate::robot::mesh::process`]): its convex hull, or —
//! a closed mesh its hull over-covers — its convex decomposition, whose union contains it;
//! each piece is checked exactly and is one §1b neuron.

use std::sync::Arc;

use nalgebra::{UnitQuaternion, Vector3};

use crate::geometry::solid::{Hull, Hulls};
use crate::geometry::{Motion, Obstacle, Solid};
use crate::robot::mesh::Processed;
use crate::validate::{self, FieldError};

/// The shape names [`shaped`] takes.
pub const SHAPES: [&str; 5] = ["sphere", "box", "cylinder", "capsule", "mesh"];

/// At most this many triangles in a mesh given inline (a request's body bounds them too).
pub const MAX_MESH_TRIANGLES: usize = 20_000;

/// At most this many vertices in a mesh given inline.
pub const MAX_MESH_VERTICES: usize = 30_000;

/// A mesh obstacle's geometry.
#[derive(Debug, Clone, Copy)]
pub enum MeshFields<'a> {
    /// Vertices in the caller's length unit (in the mesh's frame) and triangles by vertex
    /// index (0-based), at most [`MAX_MESH_VERTICES`] and [`MAX_MESH_TRIANGLES`].
    Inline {
        vertices: &'a [[f64; 3]],
        triangles: &'a [[u32; 3]],
    },
    /// A mesh file already read and made convex pieces (metres, scaled).
    Processed(&'a Processed),
}

/// The shape fields of one obstacle, in the caller's length unit (`k` metres each).
#[derive(Debug, Clone, Copy, Default)]
pub struct ShapeFields<'a> {
    /// `sphere` (default), `box`, `cylinder` or `capsule`.
    pub shape: Option<&'a str>,
    /// A sphere's, cylinder's or capsule's radius.
    pub radius: Option<f64>,
    /// A box's full sizes along its own x, y, z.
    pub size: Option<[f64; 3]>,
    /// A cylinder's length along its own z, or a capsule's segment length (caps excluded).
    pub length: Option<f64>,
    /// The shape's orientation, `[x, y, z, w]` (normalised; identity when absent).
    pub quaternion_xyzw: Option<[f64; 4]>,
    /// A mesh's geometry.
    pub mesh: Option<MeshFields<'a>>,
}

/// The obstacle `fields` describe about the centre `motion` moves (lengths times `k` to
/// metres). Errors name the field: an unknown shape, a size not above 0 or not finite, a
/// field the shape does not have, a quaternion of zero length, a mesh with too many vertices
/// or triangles, a vertex not finite or out of range, a triangle naming no vertex, a flat mesh.
pub fn shaped(fields: &ShapeFields, motion: Motion, k: f64) -> Result<Obstacle, FieldError> {
    let shape = fields.shape.unwrap_or("sphere");
    let length = |field: &str, v: Option<f64>| -> Result<f64, FieldError> {
        let v = v.ok_or_else(|| FieldError::new(field, format!("a {shape} needs `{field}`")))?;
        validate::positive(field, v)?;
        validate::in_range(field, v * k, 0.0, validate::MAX_COORDINATE_M)
    };
    let refuse = |field: &str, given: bool| {
        if given {
            Err(FieldError::new(
                field,
                format!("is not a field of a {shape}"),
            ))
        } else {
            Ok(())
        }
    };
    // Any finite components but all zero: the rotation they denote, normalised without
    // overflow.
    let rotation = match fields.quaternion_xyzw {
        None => UnitQuaternion::identity(),
        Some(q) => validate::unit_quaternion("quaternion_xyzw", q)
            .map_err(|e| FieldError::new("quaternion_xyzw", e.reason))?,
    };
    if shape != "mesh" {
        refuse("vertices", fields.mesh.is_some())?;
    }
    match shape {
        "mesh" => {
            refuse("radius", fields.radius.is_some())?;
            refuse("size", fields.size.is_some())?;
            refuse("length", fields.length.is_some())?;
            let mesh = fields.mesh.ok_or_else(|| {
                FieldError::new("vertices", "a mesh needs `vertices` and `triangles`")
            })?;
            let hulls = mesh_hulls(&mesh, k)?;
            Ok(Obstacle::solid(Solid::hulls(hulls, rotation), motion))
        }
        "sphere" => {
            refuse("size", fields.size.is_some())?;
            refuse("length", fields.length.is_some())?;
            Ok(Obstacle::sphere(length("radius", fields.radius)?, motion))
        }
        "box" => {
            refuse("radius", fields.radius.is_some())?;
            refuse("length", fields.length.is_some())?;
            let size = fields
                .size
                .ok_or_else(|| FieldError::new("size", "a box needs `size` (full sizes)"))?;
            let mut full = Vector3::zeros();
            for (i, s) in size.iter().enumerate() {
                full[i] = length(&format!("size[{i}]"), Some(*s))?;
            }
            Ok(Obstacle::solid(Solid::cuboid(full, rotation), motion))
        }
        "cylinder" => {
            refuse("size", fields.size.is_some())?;
            let l = length("length", fields.length)?;
            let r = length("radius", fields.radius)?;
            Ok(Obstacle::solid(Solid::cylinder(l, r, rotation), motion))
        }
        "capsule" => {
            refuse("size", fields.size.is_some())?;
            let l = length("length", fields.length)?;
            let r = length("radius", fields.radius)?;
            // The core runs from the centre's −l/2 to +l/2 along the capsule's own z.
            let axis = rotation * Vector3::new(0.0, 0.0, l);
            Ok(Obstacle::capsule(r, axis, motion.shifted(&(-axis / 2.0))))
        }
        other => Err(FieldError::new(
            "shape",
            format!("unknown shape {other:?}: give one of {}", SHAPES.join(", ")),
        )),
    }
}

/// The inline mesh of a request's or a file's `vertices` and `triangles` (either given makes
/// one; the one missing is empty, and refused as such by [`shaped`]).
pub fn inline_mesh<'a>(
    vertices: Option<&'a [[f64; 3]]>,
    triangles: Option<&'a [[u32; 3]]>,
) -> Option<MeshFields<'a>> {
    (vertices.is_some() || triangles.is_some()).then(|| MeshFields::Inline {
        vertices: vertices.unwrap_or(&[]),
        triangles: triangles.unwrap_or(&[]),
    })
}

/// Inline meshes' pieces kept in memory ([`mesh_hulls`]): at most this many.
pub const MEMO_ENTRIES: usize = 32;

/// The convex pieces of a mesh (vertices times `k` to metres for an inline one). An inline
/// mesh's are remembered by content (at most [`MEMO_ENTRIES`], the least recently used
/// dropped first), so a session that observes the same mesh every period makes them once.
fn mesh_hulls(mesh: &MeshFields, k: f64) -> Result<Arc<Hulls>, FieldError> {
    match *mesh {
        MeshFields::Processed(p) => hulls_of(p),
        MeshFields::Inline {
            vertices,
            triangles,
        } => {
            if vertices.len() > MAX_MESH_VERTICES {
                return Err(FieldError::new(
                    "vertices",
                    format!(
                        "has {} vertices; at most {MAX_MESH_VERTICES} are allowed",
                        vertices.len()
                    ),
                ));
            }
            if triangles.is_empty() || triangles.len() > MAX_MESH_TRIANGLES {
                return Err(FieldError::new(
                    "triangles",
                    format!(
                        "has {} triangles; a mesh has 1 to {MAX_MESH_TRIANGLES}",
                        triangles.len()
                    ),
                ));
            }
            let mut points = Vec::with_capacity(vertices.len());
            for (i, v) in vertices.iter().enumerate() {
                let field = format!("vertices[{i}]");
                let p = validate::point(&field, *v)? * k;
                validate::point(&field, p.coords.into())?;
                points.push(p);
            }
            if let Some((i, t)) = triangles
                .iter()
                .enumerate()
                .find(|(_, t)| t.iter().any(|&v| v as usize >= vertices.len()))
            {
                return Err(FieldError::new(
                    format!("triangles[{i}]"),
                    format!(
                        "{t:?} names a vertex that does not exist (there are {})",
                        vertices.len()
                    ),
                ));
            }
            memoized(&points, triangles, || {
                let processed =
                    crate::robot::mesh::process("the mesh", &points, triangles, [1.0; 3])
                        .map_err(|e| FieldError::new("triangles", e.to_string()))?;
                hulls_of(&processed)
            })
        }
    }
}

/// The pieces of a processed mesh.
fn hulls_of(processed: &Processed) -> Result<Arc<Hulls>, FieldError> {
    let hulls = processed
        .pieces
        .iter()
        .map(|p| Hull::new(p.points.clone(), p.triangles.clone()))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|reason| FieldError::new("triangles", reason))?;
    let hulls = Hulls::new(hulls).map_err(|reason| FieldError::new("triangles", reason))?;
    Ok(Arc::new(hulls))
}

/// `build()`'s pieces of the mesh `points`, `triangles` (metres), or the remembered ones of
/// the same content ([`mesh_hulls`]).
fn memoized(
    points: &[nalgebra::Point3<f64>],
    triangles: &[[u32; 3]],
    build: impl FnOnce() -> Result<Arc<Hulls>, FieldError>,
) -> Result<Arc<Hulls>, FieldError> {
    use std::sync::Mutex;
    // (content key, the content itself — a key's collision must not return another mesh —,
    // the pieces).
    type Memo = Vec<(String, Vec<u8>, Arc<Hulls>)>;
    static MEMO: Mutex<Memo> = Mutex::new(Vec::new());
    let mut bytes = Vec::with_capacity(points.len() * 24 + triangles.len() * 12 + 4);
    bytes.extend_from_slice(&crate::robot::mesh::CACHE_VERSION.to_le_bytes());
    for p in points {
        for c in p.coords.iter() {
            bytes.extend_from_slice(&c.to_le_bytes());
        }
    }
    for t in triangles {
        for i in t {
            bytes.extend_from_slice(&i.to_le_bytes());
        }
    }
    let key = crate::robot::mesh::content_key(&bytes);
    let lookup = |memo: &mut Memo| {
        let i = memo.iter().position(|(k, b, _)| *k == key && *b == bytes)?;
        let hit = memo.remove(i);
        let found = hit.2.clone();
        memo.push(hit);
        Some(found)
    };
    if let Some(hit) = lookup(&mut MEMO.lock().unwrap_or_else(|e| e.into_inner())) {
        return Ok(hit);
    }
    // Made outside the lock: another request's mesh is not held up by this one.
    let hulls = build()?;
    let mut memo = MEMO.lock().unwrap_or_else(|e| e.into_inner());
    if memo.len() >= MEMO_ENTRIES {
        memo.remove(0);
    }
    memo.push((key, bytes, hulls.clone()));
    Ok(hulls)
}

/// The vertices of a mesh's convex pieces, for a test's independent distance.
#[cfg(test)]
pub(crate) fn piece_points(o: &Obstacle) -> Vec<Vec<nalgebra::Point3<f64>>> {
    match o.as_solid().map(|s| &s.kind) {
        Some(crate::geometry::SolidKind::Hulls(h)) => {
            h.pieces.iter().map(|p| p.points.clone()).collect()
        }
        _ => Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    fn at() -> Motion {
        Motion::Static {
            center: Point3::new(0.0, 0.0, 1.0),
        }
    }

    #[test]
    fn every_shape_is_built_in_si_and_measured_from_its_centre() {
        let mm = 1e-3;
        let table = ShapeFields {
            shape: Some("box"),
            size: Some([800.0, 600.0, 40.0]),
            ..ShapeFields::default()
        };
        let o = shaped(&table, at(), mm).expect("a box");
        assert!((o.clearance_at(&Point3::new(0.1, 0.1, 1.1), 0.0) - 0.08).abs() < 1e-12);
        let turned = ShapeFields {
            shape: Some("cylinder"),
            length: Some(400.0),
            radius: Some(50.0),
            // Half a turn about x, scaled: the same cylinder (a quaternion is normalised).
            quaternion_xyzw: Some([2.0, 0.0, 0.0, 0.0]),
            ..ShapeFields::default()
        };
        let o = shaped(&turned, at(), mm).expect("a cylinder");
        assert!((o.clearance_at(&Point3::new(0.0, 0.0, 1.3), 0.0) - 0.1).abs() < 1e-12);
        let capsule = ShapeFields {
            shape: Some("capsule"),
            length: Some(400.0),
            radius: Some(50.0),
            ..ShapeFields::default()
        };
        let o = shaped(&capsule, at(), mm).expect("a capsule");
        // Centred: the caps' centres at z 0.8 and 1.2, the surface 0.05 beyond them.
        assert!((o.clearance_at(&Point3::new(0.0, 0.0, 1.35), 0.0) - 0.1).abs() < 1e-12);
        assert!((o.clearance_at(&Point3::new(0.0, 0.0, 0.65), 0.0) - 0.1).abs() < 1e-12);
    }

    /// An L of two boxes (mm), as inline vertices and triangles: 600 mm along x, 600 mm up z.
    fn l_bracket() -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
        let mut vertices = Vec::new();
        let mut triangles = Vec::new();
        for (c, h) in [
            (
                Vector3::new(300.0, 50.0, 50.0),
                Vector3::new(300.0, 50.0, 50.0),
            ),
            (
                Vector3::new(50.0, 50.0, 350.0),
                Vector3::new(50.0, 50.0, 250.0),
            ),
        ] {
            let (p, t) = crate::robot::mesh::box_mesh(c, h);
            let base = vertices.len() as u32;
            vertices.extend(p.iter().map(|p| [p.x, p.y, p.z]));
            triangles.extend(t.iter().map(|t| t.map(|i| base + i)));
        }
        (vertices, triangles)
    }

    #[test]
    fn a_mesh_is_its_convex_pieces_posed_by_the_centre_and_quaternion() {
        let mm = 1e-3;
        // A cube as 8 vertices and 12 triangles is the box of the same size.
        let (p, t) =
            crate::robot::mesh::box_mesh(Vector3::zeros(), Vector3::new(200.0, 100.0, 50.0));
        let vertices: Vec<[f64; 3]> = p.iter().map(|p| [p.x, p.y, p.z]).collect();
        let q = Some([0.2, -0.3, 0.1, 0.9]);
        let cube = ShapeFields {
            shape: Some("mesh"),
            quaternion_xyzw: q,
            mesh: inline_mesh(Some(&vertices), Some(&t)),
            ..ShapeFields::default()
        };
        let boxed = ShapeFields {
            shape: Some("box"),
            size: Some([400.0, 200.0, 100.0]),
            quaternion_xyzw: q,
            ..ShapeFields::default()
        };
        let (m, b) = (
            shaped(&cube, at(), mm).expect("a mesh"),
            shaped(&boxed, at(), mm).expect("a box"),
        );
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(2);
        for _ in 0..200 {
            let p = Point3::new(0.0, 0.0, 1.0)
                + Vector3::from_fn(|_, _| rand::Rng::random_range(&mut rng, -0.4..0.4));
            let (dm, db) = (m.clearance_at(&p, 0.0), b.clearance_at(&p, 0.0));
            assert!((dm - db).abs() < 1e-6, "{p}: mesh {dm} vs box {db}");
            // Segments too, unswept and swept (a box piece is measured in closed form).
            let q = p + Vector3::from_fn(|_, _| rand::Rng::random_range(&mut rng, -0.2..0.2));
            let (dm, db) = (
                m.core_distance_to_segment(&p, &q, 0.0),
                b.core_distance_to_segment(&p, &q, 0.0),
            );
            assert!((dm - db).abs() < 1e-6, "{p}–{q}: mesh {dm} vs box {db}");
            let v = q - p;
            let (sm, sb) = (
                m.as_solid().expect("solid").swept_by(v),
                b.as_solid().expect("solid").swept_by(v),
            );
            let c = m.center_at(0.0);
            let (dm, db) = (sm.distance_to_point(&c, &q), sb.distance_to_point(&c, &q));
            assert!((dm - db).abs() < 1e-6, "swept: mesh {dm} vs box {db}");
        }
        // An L: decomposed (its hull holds twice its volume), so the notch is clear.
        let (vertices, triangles) = l_bracket();
        let l = ShapeFields {
            shape: Some("mesh"),
            mesh: inline_mesh(Some(&vertices), Some(&triangles)),
            ..ShapeFields::default()
        };
        let o = shaped(&l, at(), mm).expect("an L");
        assert!(piece_points(&o).len() >= 2, "decomposed into pieces");
        // The cube is known for the box it is (its closed forms), as are voxel boxes of the L.
        let boxes = |o: &Obstacle| match o.as_solid().map(|s| &s.kind) {
            Some(crate::geometry::SolidKind::Hulls(h)) => {
                h.pieces.iter().filter(|p| p.cuboid().is_some()).count()
            }
            _ => 0,
        };
        assert_eq!(boxes(&m), 1);
        let (frame, half) = m
            .as_solid()
            .and_then(|s| match &s.kind {
                crate::geometry::SolidKind::Hulls(h) => h.pieces[0].cuboid().copied(),
                _ => None,
            })
            .expect("a box");
        let mut sizes = [half.x, half.y, half.z];
        sizes.sort_by(f64::total_cmp);
        assert!((sizes[0] - 0.05).abs() < 1e-12 && (sizes[2] - 0.2).abs() < 1e-12);
        assert!(frame.translation.vector.norm() < 1e-12);
        assert!(boxes(&o) >= 1);
        let notch = Point3::new(0.35, 0.05, 1.35);
        assert!(
            o.clearance_at(&notch, 0.0) > 0.1,
            "{}",
            o.clearance_at(&notch, 0.0)
        );
        // Inside either arm is inside; a piece's hull over-covers its voxels a little (here
        // 16 mm above the horizontal arm, near the corner: a piece holds voxels of both arms).
        assert!(o.clearance_at(&Point3::new(0.5, 0.05, 1.05), 0.0) < 0.0);
        assert!(o.clearance_at(&Point3::new(0.05, 0.05, 1.5), 0.0) < 0.0);
        let above = o.clearance_at(&Point3::new(0.3, 0.05, 1.2), 0.0);
        assert!(above > 0.06 && above <= 0.1 + 1e-9, "{above}");
    }

    #[test]
    fn bad_meshes_are_refused_naming_the_field() {
        let check = |vertices: &[[f64; 3]], triangles: &[[u32; 3]], field: &str| {
            let f = ShapeFields {
                shape: Some("mesh"),
                mesh: inline_mesh(Some(vertices), Some(triangles)),
                ..ShapeFields::default()
            };
            let e = shaped(&f, at(), 1e-3).expect_err("refused");
            assert_eq!(e.path.dotted(), field, "{e}");
            e.reason
        };
        let (v, t) = l_bracket();
        check(&v, &[], "triangles");
        check(&v, &[[0, 1, 99]], "triangles[0]");
        let mut bad = v.clone();
        bad[3][1] = f64::NAN;
        check(&bad, &t, "vertices[3][1]");
        bad[3][1] = 1e308;
        check(&bad, &t, "vertices[3][1]");
        let flat = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [1.0, 1.0, 0.0],
        ];
        let reason = check(&flat, &[[0, 1, 2], [1, 3, 2]], "triangles");
        assert!(reason.contains("flat"), "{reason}");
        let many = vec![[0u32, 1, 2]; MAX_MESH_TRIANGLES + 1];
        check(&v, &many, "triangles");
        let lots = vec![[0.0; 3]; MAX_MESH_VERTICES + 1];
        check(&lots, &t, "vertices");
        // A mesh without its geometry, geometry on another shape, a size on a mesh.
        let e = shaped(
            &ShapeFields {
                shape: Some("mesh"),
                ..ShapeFields::default()
            },
            at(),
            1e-3,
        )
        .expect_err("no geometry");
        assert_eq!(e.path.dotted(), "vertices");
        let e = shaped(
            &ShapeFields {
                radius: Some(10.0),
                mesh: inline_mesh(Some(&v), Some(&t)),
                ..ShapeFields::default()
            },
            at(),
            1e-3,
        )
        .expect_err("a sphere has no vertices");
        assert_eq!(e.path.dotted(), "vertices");
        let e = shaped(
            &ShapeFields {
                shape: Some("mesh"),
                radius: Some(10.0),
                mesh: inline_mesh(Some(&v), Some(&t)),
                ..ShapeFields::default()
            },
            at(),
            1e-3,
        )
        .expect_err("a mesh has no radius");
        assert_eq!(e.path.dotted(), "radius");
    }

    #[test]
    fn bad_shapes_are_refused_naming_the_field() {
        let check = |f: ShapeFields, field: &str| {
            let e = shaped(&f, at(), 1.0).expect_err("refused");
            assert_eq!(e.path.dotted(), field, "{e}");
        };
        check(
            ShapeFields {
                shape: Some("cone"),
                ..ShapeFields::default()
            },
            "shape",
        );
        check(
            ShapeFields {
                shape: Some("box"),
                ..ShapeFields::default()
            },
            "size",
        );
        check(
            ShapeFields {
                shape: Some("box"),
                size: Some([1.0, 0.0, 1.0]),
                ..ShapeFields::default()
            },
            "size[1]",
        );
        check(
            ShapeFields {
                shape: Some("box"),
                size: Some([1.0, f64::NAN, 1.0]),
                ..ShapeFields::default()
            },
            "size[1]",
        );
        check(
            ShapeFields {
                shape: Some("box"),
                size: Some([1.0; 3]),
                radius: Some(1.0),
                ..ShapeFields::default()
            },
            "radius",
        );
        check(
            ShapeFields {
                shape: Some("box"),
                size: Some([1.0; 3]),
                quaternion_xyzw: Some([0.0; 4]),
                ..ShapeFields::default()
            },
            "quaternion_xyzw",
        );
        check(
            ShapeFields {
                shape: Some("cylinder"),
                radius: Some(1.0),
                ..ShapeFields::default()
            },
            "length",
        );
        check(
            ShapeFields {
                radius: Some(1.0),
                size: Some([1.0; 3]),
                ..ShapeFields::default()
            },
            "size",
        );
        check(
            ShapeFields {
                radius: Some(1e308),
                ..ShapeFields::default()
            },
            "radius",
        );
    }
}
