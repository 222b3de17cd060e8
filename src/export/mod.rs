//! Turning runs into files and documents: the JSON report of `armplan run`, the joint
//! trajectory CSV and the SVG plots.

pub mod csv;
pub mod json;
pub mod plot;
