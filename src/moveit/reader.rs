//! A reader over a MoveIt message held as JSON (or YAML read as JSON): every value is taken
//! with its JSON pointer, so that a wrong field is named where the client wrote it
//! (`/planning_scene/world/collision_objects/3/primitives/0/dimensions`). ROS messages have
//! many fields armplan does not use; each message names the ones it accepts, and any other key
//! is refused (a misspelt field is never silently ignored).

use serde_json::{Map, Value};

use crate::validate::{FieldError, FieldPath, json_kind};

/// Most entries an array of a MoveIt message may have (objects, primitives, joints, ACM
/// rows): far beyond any cell, small enough that nothing sized by it is large.
pub const MAX_ENTRIES: usize = 10_000;

/// A field error at `pointer`.
pub fn error(pointer: &str, reason: impl Into<String>) -> FieldError {
    FieldError::new(FieldPath::parse_pointer(pointer), reason)
}

/// A node and the pointer string it owns (children borrow from it).
#[derive(Debug, Clone)]
pub struct Owned<'a> {
    pub value: &'a Value,
    pub pointer: String,
}

impl<'a> Owned<'a> {
    pub fn new(value: &'a Value, pointer: impl Into<String>) -> Self {
        Self {
            value,
            pointer: pointer.into(),
        }
    }

    /// The object's members, refusing a key not in `known` (the message's fields).
    pub fn object(&self, known: &[&str]) -> Result<&'a Map<String, Value>, FieldError> {
        let Value::Object(map) = self.value else {
            return Err(error(
                &self.pointer,
                format!("must be an object, got {}", json_kind(self.value)),
            ));
        };
        if let Some(k) = map.keys().find(|k| !known.contains(&k.as_str())) {
            return Err(error(
                &format!("{}/{}", self.pointer, escape(k)),
                format!(
                    "is not a field of this message; its fields are {}",
                    known.join(", ")
                ),
            ));
        }
        Ok(map)
    }

    /// Member `key` of an object (already checked by [`Owned::object`]), if present and not
    /// null.
    pub fn get(&self, key: &str) -> Option<Owned<'a>> {
        match self.value.get(key) {
            None | Some(Value::Null) => None,
            Some(v) => Some(Owned::new(v, format!("{}/{}", self.pointer, escape(key)))),
        }
    }

    /// Member `key`, required.
    pub fn required(&self, key: &str) -> Result<Owned<'a>, FieldError> {
        self.get(key)
            .ok_or_else(|| error(&format!("{}/{}", self.pointer, escape(key)), "is required"))
    }

    /// The elements of an array (at most [`MAX_ENTRIES`]).
    pub fn array(&self) -> Result<Vec<Owned<'a>>, FieldError> {
        let Value::Array(items) = self.value else {
            return Err(error(
                &self.pointer,
                format!("must be an array, got {}", json_kind(self.value)),
            ));
        };
        if items.len() > MAX_ENTRIES {
            return Err(error(
                &self.pointer,
                format!(
                    "{} entries; at most {MAX_ENTRIES} are accepted",
                    items.len()
                ),
            ));
        }
        Ok(items
            .iter()
            .enumerate()
            .map(|(i, v)| Owned::new(v, format!("{}/{i}", self.pointer)))
            .collect())
    }

    /// A finite number.
    pub fn number(&self) -> Result<f64, FieldError> {
        match self.value.as_f64() {
            Some(v) if v.is_finite() => Ok(v),
            _ => Err(error(
                &self.pointer,
                format!("must be a finite number, got {}", short(self.value)),
            )),
        }
    }

    /// A string.
    pub fn string(&self) -> Result<&'a str, FieldError> {
        self.value.as_str().ok_or_else(|| {
            error(
                &self.pointer,
                format!("must be a string, got {}", json_kind(self.value)),
            )
        })
    }

    /// An array of finite numbers.
    pub fn numbers(&self) -> Result<Vec<f64>, FieldError> {
        self.array()?.iter().map(Owned::number).collect()
    }

    /// An array of strings.
    pub fn strings(&self) -> Result<Vec<&'a str>, FieldError> {
        self.array()?.iter().map(Owned::string).collect()
    }

    /// Field `key`'s entries ([`Owned::array`]); none when it is absent (ROS messages leave
    /// empty arrays out).
    pub fn entries(&self, key: &str) -> Result<Vec<Owned<'a>>, FieldError> {
        self.get(key).map_or(Ok(Vec::new()), |v| v.array())
    }

    /// Field `key`'s strings ([`Owned::strings`]); none when it is absent.
    pub fn entry_strings(&self, key: &str) -> Result<Vec<&'a str>, FieldError> {
        self.get(key).map_or(Ok(Vec::new()), |v| v.strings())
    }

    /// `N` numbers, given either as an array or as an object with the keys `names` (a ROS
    /// `Point`'s `x, y, z`, a `Quaternion`'s `x, y, z, w`: rosbridge's JSON writes objects,
    /// MotionBenchMaker's YAML arrays).
    pub fn components<const N: usize>(&self, names: [&str; N]) -> Result<[f64; N], FieldError> {
        let mut out = [0.0; N];
        match self.value {
            Value::Array(items) => {
                if items.len() != N {
                    return Err(error(
                        &self.pointer,
                        format!(
                            "must have {N} numbers ({}), got {}",
                            names.join(", "),
                            items.len()
                        ),
                    ));
                }
                for (k, o) in self.array()?.iter().enumerate() {
                    out[k] = o.number()?;
                }
            }
            Value::Object(_) => {
                self.object(&names)?;
                for (k, name) in names.iter().enumerate() {
                    out[k] = self.required(name)?.number()?;
                }
            }
            other => {
                return Err(error(
                    &self.pointer,
                    format!(
                        "must be [{}] or an object with those keys, got {}",
                        names.join(", "),
                        json_kind(other)
                    ),
                ));
            }
        }
        Ok(out)
    }
}

/// A JSON pointer segment (`~` and `/` escaped).
fn escape(key: &str) -> String {
    key.replace('~', "~0").replace('/', "~1")
}

/// A value shortened for an error message.
fn short(v: &Value) -> String {
    crate::validate::truncated(&v.to_string(), 40).into_owned()
}

#[cfg(test)]
mod tests {
    use serde_json::json;

    use super::*;

    #[test]
    fn fields_are_named_by_pointer_and_unknown_keys_refused() {
        let v = json!({"a": {"b": [1, "x"]}, "p": {"x": 1, "y": 2, "z": 3}});
        let r = Owned::new(&v, "/m");
        r.object(&["a", "p"]).expect("known");
        let e = r.object(&["a"]).expect_err("p is unknown");
        assert_eq!(e.pointer(), "/m/p");
        let b = r.required("a").and_then(|a| a.required("b")).expect("b");
        let e = b.numbers().expect_err("a string");
        assert_eq!(e.pointer(), "/m/a/b/1");
        assert_eq!(
            r.required("p")
                .expect("p")
                .components(["x", "y", "z"])
                .expect("xyz"),
            [1.0, 2.0, 3.0]
        );
        let e = b.components(["x", "y", "z"]).expect_err("two entries");
        assert!(e.reason.contains("3 numbers"), "{}", e.reason);
        assert_eq!(r.required("q").expect_err("absent").pointer(), "/m/q");
    }
}
