//! The JSON report of one run (`armplan run --json`). Lengths are in the scenario's units
//! (`units`), times in milliseconds or seconds as the field names say.

use nalgebra::Point3;
use serde::Serialize;

use crate::scenario::runner::Run;

/// Why a run failed: stable `code` plus a human message.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Failure {
    pub code: &'static str,
    pub message: String,
}

/// The report. `None` fields are written as `null`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub scenario: String,
    pub planner: &'static str,
    pub seed: u64,
    pub success: bool,
    pub failure: Option<Failure>,
    pub units: &'static str,
    /// Static planners plan against the obstacles at t = 0.
    pub obstacles_frozen_at_t0: bool,
    pub iterations: Option<usize>,
    pub converged: Option<bool>,
    pub path_length: Option<f64>,
    pub min_clearance: Option<f64>,
    /// Index (in the scenario's `obstacles`) of the obstacle nearest to the path.
    pub min_clearance_obstacle: Option<usize>,
    pub plan_time_ms: f64,
    pub path: Vec<[f64; 3]>,
    /// When each `path` point is reached (dynamic planners).
    pub times_s: Option<Vec<f64>>,
    pub key_nodes: Vec<[f64; 3]>,
    /// SDS: total energy before the first iteration and after each one (`iterations + 1`
    /// values, the paper's Fig. 8 curve).
    pub energy: Vec<f64>,
}

impl Report {
    pub fn new(run: &Run) -> Report {
        let k = 1.0 / run.units.to_si();
        let pts = |ps: &[Point3<f64>]| -> Vec<[f64; 3]> {
            ps.iter().map(|p| [p.x * k, p.y * k, p.z * k]).collect()
        };
        let base = Report {
            scenario: run.scenario.clone(),
            planner: run.planner.name(),
            seed: run.seed,
            success: run.result.is_ok(),
            failure: None,
            units: run.units.symbol(),
            obstacles_frozen_at_t0: run.planner.is_static(),
            iterations: None,
            converged: None,
            path_length: None,
            min_clearance: None,
            min_clearance_obstacle: None,
            plan_time_ms: run.plan_time.as_secs_f64() * 1e3,
            path: Vec::new(),
            times_s: None,
            key_nodes: Vec::new(),
            energy: Vec::new(),
        };
        match &run.result {
            Err(e) => Report {
                failure: Some(Failure {
                    code: e.code(),
                    message: e.to_string(),
                }),
                ..base
            },
            Ok(done) => Report {
                iterations: Some(done.plan.iterations),
                converged: Some(done.plan.converged),
                path_length: Some(done.metrics.path_length_m * k),
                min_clearance: Some(done.metrics.min_clearance.distance_m * k),
                min_clearance_obstacle: done.metrics.min_clearance.obstacle,
                path: pts(&done.plan.path),
                times_s: done.plan.times_s.clone(),
                key_nodes: pts(&done.plan.key_nodes),
                energy: done.plan.energy.clone(),
                ..base
            },
        }
    }
}
