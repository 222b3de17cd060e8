//! Field validation shared by every boundary (scenario files, planner parameters, requests):
//! an invalid value is reported with the path of the field and the reason, never a panic.

use std::fmt;

use nalgebra::Point3;

/// One step of a field's path: a key of a table (an object) or an index into an array.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Segment {
    Key(String),
    Index(usize),
}

/// Where a field is, from the root of what was read (a file, a request body): typed, so that
/// a scenario file's error names it as `obstacles[2].radius` and an HTTP error as the JSON
/// pointer `/obstacles/2/radius` (RFC 6901) from the same path — never by rewriting one
/// string into the other.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FieldPath(Vec<Segment>);

impl FieldPath {
    /// The root (an empty path).
    pub fn root() -> FieldPath {
        FieldPath(Vec::new())
    }

    /// The path of a top-level key.
    pub fn key(key: impl Into<String>) -> FieldPath {
        FieldPath(vec![Segment::Key(key.into())])
    }

    /// This path followed by `key`.
    pub fn and(mut self, key: impl Into<String>) -> FieldPath {
        self.0.push(Segment::Key(key.into()));
        self
    }

    /// This path followed by the index `i`.
    pub fn at(mut self, i: usize) -> FieldPath {
        self.0.push(Segment::Index(i));
        self
    }

    /// A dotted path as scenario files name fields: keys joined by `.`, indices in brackets
    /// (`obstacles[2].radius`); the empty string is the root.
    pub fn parse_dotted(dotted: &str) -> FieldPath {
        let mut out = Vec::new();
        for part in dotted.split('.').filter(|p| !p.is_empty()) {
            let mut rest = part;
            if let Some(open) = rest.find('[') {
                if open > 0 {
                    out.push(Segment::Key(rest[..open].to_owned()));
                }
                rest = &rest[open..];
                while let Some(inner) = rest.strip_prefix('[') {
                    let Some(close) = inner.find(']') else {
                        out.push(Segment::Key(rest.to_owned()));
                        rest = "";
                        break;
                    };
                    match inner[..close].parse::<usize>() {
                        Ok(i) => out.push(Segment::Index(i)),
                        Err(_) => out.push(Segment::Key(inner[..close].to_owned())),
                    }
                    rest = &inner[close + 1..];
                }
                if !rest.is_empty() {
                    out.push(Segment::Key(rest.to_owned()));
                }
            } else {
                out.push(Segment::Key(rest.to_owned()));
            }
        }
        FieldPath(out)
    }

    /// A JSON pointer (RFC 6901) as a path: `/obstacles/2/radius_mm`; segments of digits are
    /// indices. The empty string is the root.
    pub fn parse_pointer(pointer: &str) -> FieldPath {
        FieldPath(
            pointer
                .split('/')
                .skip(1)
                .map(|seg| match seg.parse::<usize>() {
                    Ok(i) if !seg.starts_with('+') => Segment::Index(i),
                    _ => Segment::Key(seg.replace("~1", "/").replace("~0", "~")),
                })
                .collect(),
        )
    }

    /// The path serde reached when it failed (`serde_path_to_error`): its map keys and
    /// sequence indices, from the root. An enum's variant is not a field of the document and
    /// is left out.
    pub fn from_serde(path: &serde_path_to_error::Path) -> FieldPath {
        use serde_path_to_error::Segment as S;
        FieldPath(
            path.iter()
                .filter_map(|s| match s {
                    S::Seq { index } => Some(Segment::Index(*index)),
                    S::Map { key } => Some(Segment::Key(key.clone())),
                    S::Enum { .. } | S::Unknown => None,
                })
                .collect(),
        )
    }

    /// `parent` followed by this path.
    pub fn within(mut self, parent: FieldPath) -> FieldPath {
        let mut p = parent.0;
        p.append(&mut self.0);
        FieldPath(p)
    }

    /// The segments, from the root.
    pub fn segments(&self) -> &[Segment] {
        &self.0
    }

    /// The first key, if the path starts with one.
    pub fn first_key(&self) -> Option<&str> {
        match self.0.first() {
            Some(Segment::Key(k)) => Some(k),
            _ => None,
        }
    }

    /// The path without its first segment.
    pub fn tail(&self) -> FieldPath {
        FieldPath(self.0.iter().skip(1).cloned().collect())
    }

    /// As scenario files name fields: `obstacles[2].radius`.
    pub fn dotted(&self) -> String {
        let mut s = String::new();
        for seg in &self.0 {
            match seg {
                Segment::Key(k) => {
                    if !s.is_empty() {
                        s.push('.');
                    }
                    s.push_str(k);
                }
                Segment::Index(i) => {
                    s.push('[');
                    s.push_str(&i.to_string());
                    s.push(']');
                }
            }
        }
        s
    }

    /// As a JSON pointer (RFC 6901: `~` written `~0`, `/` written `~1`): `/obstacles/2/radius`.
    pub fn pointer(&self) -> String {
        let mut s = String::new();
        for seg in &self.0 {
            s.push('/');
            match seg {
                Segment::Key(k) => s.push_str(&k.replace('~', "~0").replace('/', "~1")),
                Segment::Index(i) => s.push_str(&i.to_string()),
            }
        }
        s
    }
}

impl From<&str> for FieldPath {
    /// A dotted path ([`FieldPath::parse_dotted`]).
    fn from(dotted: &str) -> FieldPath {
        FieldPath::parse_dotted(dotted)
    }
}

impl From<String> for FieldPath {
    fn from(dotted: String) -> FieldPath {
        FieldPath::parse_dotted(&dotted)
    }
}

/// What a JSON value is, as an error message says it (`a number`, `an object`, ...).
pub fn json_kind(v: &serde_json::Value) -> &'static str {
    use serde_json::Value;
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// A field that failed validation: where it is ([`FieldPath`]) and, in words a user can act
/// on, what is wrong with it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct FieldError {
    pub path: FieldPath,
    pub reason: String,
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "`{}`: {}", self.path.dotted(), self.reason)
    }
}

impl FieldError {
    pub fn new(path: impl Into<FieldPath>, reason: impl Into<String>) -> Self {
        Self {
            path: path.into(),
            reason: reason.into(),
        }
    }

    /// The same error under a parent field (`sds` + `temperature` → `sds.temperature`).
    pub fn within(mut self, parent: impl Into<FieldPath>) -> Self {
        self.path = self.path.within(parent.into());
        self
    }

    /// The field as scenario files name it (`obstacles[2].radius`).
    pub fn field(&self) -> String {
        self.path.dotted()
    }

    /// The field as a JSON pointer (`/obstacles/2/radius`).
    pub fn pointer(&self) -> String {
        self.path.pointer()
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

/// Controller periods a trajectory may be resampled at (s): 0.1 ms (a 10 kHz servo loop) to
/// 10 s.
pub const SAMPLE_PERIOD_RANGE_S: std::ops::RangeInclusive<f64> = 1e-4..=10.0;

/// A controller period to resample a trajectory at, within [`SAMPLE_PERIOD_RANGE_S`].
pub fn sample_period(field: impl Into<FieldPath>, period_s: f64) -> Result<f64, FieldError> {
    if period_s.is_finite() && SAMPLE_PERIOD_RANGE_S.contains(&period_s) {
        Ok(period_s)
    } else {
        Err(FieldError::new(
            field,
            format!("{period_s} s is not a controller period: give 0.0001 … 10 s"),
        ))
    }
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

/// A value deserialised as `T`; an error names the field by its typed path (unknown fields
/// included, where `T` denies them).
///
/// # Errors
/// The first field that does not fit `T`.
pub fn read<T: serde::de::DeserializeOwned>(value: serde_json::Value) -> Result<T, FieldError> {
    serde_path_to_error::deserialize(value)
        .map_err(|e| FieldError::new(FieldPath::from_serde(e.path()), e.into_inner().to_string()))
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
        assert_eq!(e.field(), "obstacles[2].radius");
        assert_eq!(e.pointer(), "/obstacles/2/radius");
        assert!(e.reason.contains("greater than 0"), "{e}");
        let e = point("start", [0.0, f64::NAN, 1.0]).unwrap_err();
        assert_eq!(e.field(), "start[1]");
        assert_eq!(e.pointer(), "/start/1");
        assert!(e.to_string().contains("finite"));
        assert!(count_in_range("segments", 1_000_000, 2, 4096).is_err());
    }

    #[test]
    fn a_path_reads_dotted_and_writes_both_ways() {
        let p = FieldPath::parse_dotted("obstacles[12].motion.points[0][2]");
        assert_eq!(p.dotted(), "obstacles[12].motion.points[0][2]");
        assert_eq!(p.pointer(), "/obstacles/12/motion/points/0/2");
        assert_eq!(FieldPath::parse_dotted("").pointer(), "");
        let built = FieldPath::key("params").and("sds").and("a/b~c").at(3);
        assert_eq!(built.pointer(), "/params/sds/a~1b~0c/3");
        let e = FieldError::new("temperature", "x")
            .within("sds")
            .within("params");
        assert_eq!(e.pointer(), "/params/sds/temperature");
        assert_eq!(e.path.first_key(), Some("params"));
        assert_eq!(e.path.tail().pointer(), "/sds/temperature");
        let back = FieldPath::parse_pointer("/params/sds/a~1b~0c/3");
        assert_eq!(back, built);
    }
}
