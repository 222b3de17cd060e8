//! JSON text read into a tree that refuses duplicate keys. `serde_json::Value` keeps the last
//! of two equal keys (`{"t_s": 0.02, "t_s": 5}` is a step at 5 s), so a client, a proxy and
//! the server could each read a different request from the same bytes; every JSON input of
//! the service is read here instead, and a duplicate is a 422 naming the key by its JSON
//! pointer.

use std::cell::RefCell;
use std::fmt;

use serde::de::{self, DeserializeSeed, Deserializer, MapAccess, SeqAccess, Visitor};
use serde_json::{Map, Value};

/// Why JSON text could not be read.
#[derive(Debug, Clone, PartialEq)]
pub enum ReadError {
    /// Not JSON (serde_json's message, with line and column).
    Syntax(String),
    /// A key given twice in one object: its JSON pointer.
    Duplicate { pointer: String },
}

/// `bytes` as a JSON tree, refusing duplicate keys in any object.
pub fn read_unique(bytes: &[u8]) -> Result<Value, ReadError> {
    let path = RefCell::new(Vec::new());
    let duplicate = RefCell::new(None);
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let value = Unique {
        path: &path,
        duplicate: &duplicate,
    }
    .deserialize(&mut de)
    .and_then(|v| de.end().map(|()| v));
    match (value, duplicate.into_inner()) {
        (_, Some(pointer)) => Err(ReadError::Duplicate { pointer }),
        (Ok(v), None) => Ok(v),
        (Err(e), None) => Err(ReadError::Syntax(e.to_string())),
    }
}

/// `segment` escaped for a JSON pointer (RFC 6901: `~` → `~0`, `/` → `~1`).
pub fn escape(segment: &str) -> String {
    segment.replace('~', "~0").replace('/', "~1")
}

fn pointer(path: &[String], last: &str) -> String {
    let mut p: String = path.iter().map(|s| format!("/{}", escape(s))).collect();
    p.push('/');
    p.push_str(&escape(last));
    p
}

/// The tree's builder: where it is (`path`), and the first duplicate's pointer.
#[derive(Clone, Copy)]
struct Unique<'a> {
    path: &'a RefCell<Vec<String>>,
    duplicate: &'a RefCell<Option<String>>,
}

impl<'de> DeserializeSeed<'de> for Unique<'_> {
    type Value = Value;

    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for Unique<'_> {
    type Value = Value;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("any JSON value")
    }

    fn visit_bool<E>(self, v: bool) -> Result<Value, E> {
        Ok(Value::Bool(v))
    }

    fn visit_i64<E>(self, v: i64) -> Result<Value, E> {
        Ok(Value::from(v))
    }

    fn visit_u64<E>(self, v: u64) -> Result<Value, E> {
        Ok(Value::from(v))
    }

    fn visit_f64<E>(self, v: f64) -> Result<Value, E> {
        Ok(serde_json::Number::from_f64(v).map_or(Value::Null, Value::Number))
    }

    fn visit_str<E>(self, v: &str) -> Result<Value, E> {
        Ok(Value::String(v.to_owned()))
    }

    fn visit_string<E>(self, v: String) -> Result<Value, E> {
        Ok(Value::String(v))
    }

    fn visit_unit<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }

    fn visit_none<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }

    fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
        d.deserialize_any(self)
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Value, A::Error> {
        let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(4096));
        loop {
            self.path.borrow_mut().push(out.len().to_string());
            let next = seq.next_element_seed(self)?;
            self.path.borrow_mut().pop();
            match next {
                Some(v) => out.push(v),
                None => return Ok(Value::Array(out)),
            }
        }
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
        let mut out = Map::new();
        while let Some(key) = map.next_key::<String>()? {
            if out.contains_key(&key) {
                let at = pointer(&self.path.borrow(), &key);
                *self.duplicate.borrow_mut() = Some(at.clone());
                return Err(de::Error::custom(format!("duplicate key at {at}")));
            }
            self.path.borrow_mut().push(key.clone());
            let value = map.next_value_seed(self)?;
            self.path.borrow_mut().pop();
            out.insert(key, value);
        }
        Ok(Value::Object(out))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn duplicate_keys_are_refused_by_their_pointer_and_everything_else_reads_as_serde_json_does() {
        assert_eq!(
            read_unique(br#"{"t_s": 0.02, "t_s": 5}"#),
            Err(ReadError::Duplicate {
                pointer: "/t_s".into()
            })
        );
        assert_eq!(
            read_unique(br#"{"obstacles": [{"id": "a"}, {"id": "b", "a/b": 1, "a/b": 2}]}"#),
            Err(ReadError::Duplicate {
                pointer: "/obstacles/1/a~1b".into()
            })
        );
        let text = br#"{"a": [1, -2, 3.5, 1e308, true, null, "x"], "b": {"c": {}}, "d": 18446744073709551615}"#;
        assert_eq!(
            read_unique(text),
            Ok(serde_json::from_slice::<Value>(text).expect("JSON"))
        );
        assert!(matches!(
            read_unique(b"{\"a\": 1"),
            Err(ReadError::Syntax(_))
        ));
        assert!(matches!(read_unique(b"{} {}"), Err(ReadError::Syntax(_))));
        let deep = "[".repeat(1000) + &"]".repeat(1000);
        assert!(
            matches!(read_unique(deep.as_bytes()), Err(ReadError::Syntax(_))),
            "serde_json's depth limit holds"
        );
    }
}
