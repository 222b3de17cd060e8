//! The JSON report of a simulated online run (`armplan simulate --json`), in millimetres as
//! the HTTP service speaks.

use serde::Serialize;

use super::Status;
use super::simulate::{SimOptions, SimReport};

/// What `armplan simulate --json` writes.
#[derive(Debug, Clone, Serialize)]
pub struct SimJson {
    pub scenario: String,
    pub planner: &'static str,
    pub hidden_all: bool,
    pub observed_obstacles: usize,
    pub noise_mm: f64,
    pub latency_ms: f64,
    pub period_ms: f64,
    pub seed: u64,
    pub ending: super::simulate::Ending,
    pub success: bool,
    /// A contact no motion of the arm could have avoided (module docs of `simulate`).
    pub unavoidable: bool,
    pub reason: Option<String>,
    /// The least true whole-arm clearance over the run and when (`null` if nothing was in
    /// reach).
    pub min_clearance_mm: Option<f64>,
    pub min_clearance_at_s: f64,
    pub duration_s: f64,
    pub steps: usize,
    pub holds: usize,
    pub holding_steps: usize,
    pub replans: usize,
    /// Wall-clock time of one step (µs): median and 99th percentile.
    pub step_us_p50: f64,
    pub step_us_p99: f64,
    /// Plans made between steps (SDS re-plans, joint-space paths,
    /// [`crate::online::Session::plan_deferred`]):
    /// how many, and their wall-clock time (µs), median and 99th percentile (`null` if none).
    pub plans_between_steps: usize,
    pub plan_us_p50: Option<f64>,
    pub plan_us_p99: Option<f64>,
    /// Each change of status: time, status, reason.
    pub events: Vec<Event>,
    /// The SDS global path and its key nodes (mm; empty without SDS guidance).
    pub global_path_mm: Vec<[f64; 3]>,
    pub key_nodes_mm: Vec<[f64; 3]>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Event {
    pub t_s: f64,
    pub status: Status,
    pub reason: Option<String>,
}

fn mm(p: &nalgebra::Point3<f64>) -> [f64; 3] {
    [p.x * 1e3, p.y * 1e3, p.z * 1e3]
}

impl SimJson {
    pub fn new(scenario: &str, options: &SimOptions, report: &SimReport) -> SimJson {
        let (global, nodes) = report.session.global_path();
        SimJson {
            scenario: scenario.to_owned(),
            planner: options.session.planner.name(),
            hidden_all: options.hidden,
            observed_obstacles: report.observed,
            noise_mm: options.noise_m * 1e3,
            latency_ms: options.latency_s * 1e3,
            period_ms: options.session.period_s * 1e3,
            seed: options.seed,
            ending: report.ending,
            success: report.success(),
            unavoidable: report.unavoidable(),
            reason: report.reason.clone(),
            min_clearance_mm: report
                .min_clearance_m
                .is_finite()
                .then_some(report.min_clearance_m * 1e3),
            min_clearance_at_s: report.min_clearance_at_s,
            duration_s: report.duration_s,
            steps: report.stats.steps,
            holds: report.stats.holds,
            holding_steps: report.stats.holding_steps,
            replans: report.stats.replans,
            step_us_p50: report.step_percentile_us(50.0),
            step_us_p99: report.step_percentile_us(99.0),
            plans_between_steps: report.plan_us.len(),
            plan_us_p50: report.plan_percentile_us(50.0),
            plan_us_p99: report.plan_percentile_us(99.0),
            events: report
                .session
                .executed()
                .events
                .iter()
                .map(|(t, s, r)| Event {
                    t_s: *t,
                    status: *s,
                    reason: r.clone(),
                })
                .collect(),
            global_path_mm: global.iter().map(mm).collect(),
            key_nodes_mm: nodes.iter().map(mm).collect(),
        }
    }
}
