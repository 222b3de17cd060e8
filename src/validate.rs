//! Field validation shared by every boundary (scenario files, planner parameters, requests):
//! an invalid value is reported with the path of the field and the reason, never a panic.

use std::fmt;

use nalgebra::Point3;

/// A field that failed validation: `field` is a dotted path (`obstacles[2].radius`), `reason`
/// says what is wrong in words a user can act on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct FieldError {
    pub field: String,
    pub reason: String,
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "`{}`: {}", self.field, self.reason)
    }
}

impl FieldError {
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// The same error under a parent field (`sds` + `temperature` → `sds.temperature`).
    pub fn within(mut self, parent: &str) -> Self {
        self.field = if self.field.is_empty() {
            parent.to_owned()
        } else if self.field.starts_with('[') {
            format!("{parent}{}", self.field)
        } else {
            format!("{parent}.{}", self.field)
        };
        self
    }
}

/// `value` must be a finite number.
pub fn finite(field: &str, value: f64) -> Result<f64, FieldError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(FieldError::new(
            field,
            format!("must be a finite number, got {value}"),
        ))
    }
}

/// `value` must be finite and > 0.
pub fn positive(field: &str, value: f64) -> Result<f64, FieldError> {
    finite(field, value)?;
    if value > 0.0 {
        Ok(value)
    } else {
        Err(FieldError::new(
            field,
            format!("must be greater than 0, got {value}"),
        ))
    }
}

/// `value` must be finite and ≥ 0.
pub fn non_negative(field: &str, value: f64) -> Result<f64, FieldError> {
    finite(field, value)?;
    if value >= 0.0 {
        Ok(value)
    } else {
        Err(FieldError::new(
            field,
            format!("must be 0 or more, got {value}"),
        ))
    }
}

/// `value` must be finite and within `[lo, hi]`.
pub fn in_range(field: &str, value: f64, lo: f64, hi: f64) -> Result<f64, FieldError> {
    finite(field, value)?;
    if (lo..=hi).contains(&value) {
        Ok(value)
    } else {
        Err(FieldError::new(
            field,
            format!("must be between {lo} and {hi}, got {value}"),
        ))
    }
}

/// A count within `[lo, hi]` (guards against huge counts that would hang a planner).
/// A scaling factor of the joint limits: finite, `0 < f ≤ 1` (MoveIt's convention).
pub fn scaling(field: &str, value: f64) -> Result<f64, FieldError> {
    if value.is_finite() && value > 0.0 && value <= 1.0 {
        Ok(value)
    } else {
        Err(FieldError::new(
            field,
            format!("must be a fraction of the joint limits, 0 < f <= 1, got {value}"),
        ))
    }
}

pub fn count_in_range(
    field: &str,
    value: usize,
    lo: usize,
    hi: usize,
) -> Result<usize, FieldError> {
    if (lo..=hi).contains(&value) {
        Ok(value)
    } else {
        Err(FieldError::new(
            field,
            format!("must be between {lo} and {hi}, got {value}"),
        ))
    }
}

/// Largest magnitude of a coordinate (m) anywhere in a problem: far beyond any scene, small
/// enough that no square or sum of them overflows.
pub const MAX_COORDINATE_M: f64 = 1e6;

/// Three finite coordinates within ±[`MAX_COORDINATE_M`].
pub fn point(field: &str, xyz: [f64; 3]) -> Result<Point3<f64>, FieldError> {
    for (k, v) in xyz.iter().enumerate() {
        in_range(
            &format!("{field}[{k}]"),
            *v,
            -MAX_COORDINATE_M,
            MAX_COORDINATE_M,
        )?;
    }
    Ok(Point3::from(xyz))
}

/// A unit direction from three finite numbers, normalised without overflow (scaled by the
/// largest component first, so `[1e200, 1e200, 0]` is the diagonal, not a zero vector).
pub fn direction(
    field: &str,
    xyz: [f64; 3],
) -> Result<nalgebra::Unit<nalgebra::Vector3<f64>>, FieldError> {
    for (k, v) in xyz.iter().enumerate() {
        finite(&format!("{field}[{k}]"), *v)?;
    }
    let v = nalgebra::Vector3::from(xyz);
    let scale = v.amax();
    if scale == 0.0 {
        return Err(FieldError::new(field, "must not be the zero vector"));
    }
    let scaled = v / scale;
    Ok(nalgebra::Unit::new_normalize(scaled))
}

/// A unit quaternion from `[x, y, z, w]`, finite, normalised without overflow (scaled by the
/// largest component first).
pub fn unit_quaternion(
    field: &str,
    xyzw: [f64; 4],
) -> Result<nalgebra::UnitQuaternion<f64>, FieldError> {
    for (k, v) in xyzw.iter().enumerate() {
        finite(&format!("{field}[{k}]"), *v)?;
    }
    let scale = xyzw.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if scale == 0.0 {
        return Err(FieldError::new(field, "must not be the zero quaternion"));
    }
    let [x, y, z, w] = xyzw.map(|v| v / scale);
    Ok(nalgebra::UnitQuaternion::from_quaternion(
        nalgebra::Quaternion::new(w, x, y, z),
    ))
}

/// `text` cut to at most `max` characters for a message, saying how long it was.
pub fn truncated(text: &str, max: usize) -> std::borrow::Cow<'_, str> {
    match text.char_indices().nth(max) {
        None => std::borrow::Cow::Borrowed(text),
        Some((cut, _)) => std::borrow::Cow::Owned(format!(
            "{}… ({} characters)",
            &text[..cut],
            text.chars().count()
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huge_directions_and_quaternions_normalise_without_overflow() {
        let d = direction("axis", [1e200, 1e200, 0.0]).expect("a direction");
        assert!((d.x - 0.5f64.sqrt()).abs() < 1e-12 && (d.y - 0.5f64.sqrt()).abs() < 1e-12);
        assert!(direction("axis", [0.0; 3]).is_err());
        assert!(direction("axis", [f64::INFINITY, 0.0, 0.0]).is_err());
        let q = unit_quaternion("q", [1e200, 1e200, 0.0, 0.0]).expect("a rotation");
        assert!(
            (q.angle() - std::f64::consts::PI).abs() < 1e-9,
            "180° about the xy diagonal"
        );
        assert!(unit_quaternion("q", [0.0; 4]).is_err());
        assert!(
            unit_quaternion("q", [1e-300, 0.0, 0.0, 0.0]).is_ok(),
            "tiny is fine"
        );
        let long = "x".repeat(1000);
        let t = truncated(&long, 40);
        assert!(t.len() < 80 && t.contains("1000 characters"), "{t}");
        assert_eq!(truncated("short", 40), "short");
    }

    #[test]
    fn errors_name_the_field_and_the_reason() {
        let e = positive("radius", -1.0).unwrap_err().within("obstacles[2]");
        assert_eq!(e.field, "obstacles[2].radius");
        assert!(e.reason.contains("greater than 0"), "{e}");
        let e = point("start", [0.0, f64::NAN, 1.0]).unwrap_err();
        assert_eq!(e.field, "start[1]");
        assert!(e.to_string().contains("finite"));
        assert!(count_in_range("segments", 1_000_000, 2, 4096).is_err());
    }
}
