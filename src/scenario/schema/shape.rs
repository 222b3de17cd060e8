//! An obstacle's shape as scenario files and requests give it: `shape` (`sphere`, the default,
//! `box`, `cylinder` or `capsule`), its sizes and its orientation, into an [`Obstacle`].

use nalgebra::{UnitQuaternion, Vector3};

use crate::geometry::{Motion, Obstacle, Solid};
use crate::validate::{self, FieldError};

/// The shape names [`shaped`] takes.
pub const SHAPES: [&str; 4] = ["sphere", "box", "cylinder", "capsule"];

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
}

/// The obstacle `fields` describe about the centre `motion` moves (lengths times `k` to
/// metres). Errors name the field: an unknown shape, a size not above 0 or not finite, a
/// field the shape does not have, a quaternion of zero length.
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
    match shape {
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
