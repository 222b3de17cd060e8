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

/// Three finite coordinates.
pub fn point(field: &str, xyz: [f64; 3]) -> Result<Point3<f64>, FieldError> {
    for (k, v) in xyz.iter().enumerate() {
        finite(&format!("{field}[{k}]"), *v)?;
    }
    Ok(Point3::from(xyz))
}

#[cfg(test)]
mod tests {
    use super::*;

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
