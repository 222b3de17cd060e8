//! Turning runs into files and documents: the JSON report of `armplan run` and the joint
//! trajectory CSV.

pub mod csv;
pub mod json;
