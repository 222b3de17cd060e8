//! Integration tests, one binary grouped by topic.

mod bench;
mod cli;
mod dwa;
mod robot;
mod scenarios;
mod sds;

use std::path::PathBuf;

use armplan::geometry::Scene;
use nalgebra::Point3;

/// Path of a file under `tests/fixtures/`.
pub fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// Smallest surface distance between a timed polyline and the (agent-inflated) obstacles,
/// sampled densely in time — independent of the library's exact swept check.
pub fn sampled_min_clearance(
    scene: &Scene,
    path: &[Point3<f64>],
    times: &[f64],
    extra: f64,
) -> f64 {
    let mut min = f64::INFINITY;
    for i in 1..path.len() {
        for k in 0..=20 {
            let s = k as f64 / 20.0;
            let p = path[i - 1] + (path[i] - path[i - 1]) * s;
            let t = times[i - 1] + (times[i] - times[i - 1]) * s;
            for o in &scene.obstacles {
                min = min.min((p - o.center_at(t)).norm() - o.radius_m - extra);
            }
        }
    }
    min
}
