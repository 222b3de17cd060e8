#![doc = include_str!("../README.md")]
#![forbid(unsafe_code)]

pub mod bench;
pub mod export;
pub mod geometry;
pub mod motion;
pub mod online;
pub mod plan;
pub mod preempt;
pub mod robot;
pub mod scenario;
pub mod serve;
pub mod validate;
