//! Turning runs into files and documents: the JSON report of `armplan run`.

pub mod json;
