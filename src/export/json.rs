//! The JSON report of one run (`armplan run --json`). Lengths are in the scenario's units
//! (`units`), times in milliseconds or seconds as the field names say.

use nalgebra::Point3;
use serde::Serialize;

use crate::scenario::runner::Run;

/// Why a run failed: stable `code`, finer `reason`, and a human message.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Failure {
    pub code: crate::plan::Code,
    pub reason: crate::plan::Reason,
    pub message: String,
}

/// One control step of a local planner (the paper's Figs. 6, 10, 11). Lengths in the report's
/// units, angles in radians.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Step {
    pub t_s: f64,
    pub position: [f64; 3],
    pub yaw_rad: f64,
    pub pitch_rad: f64,
    /// Speed, in report units per second.
    pub v: f64,
    pub r_rad_s: f64,
    pub q_rad_s: f64,
    pub alpha: f64,
    pub beta: f64,
    pub gamma: f64,
    pub mu: f64,
    /// Clearance to the nearest obstacle at `t_s` (`null` without obstacles).
    pub clearance: Option<f64>,
    pub target: usize,
    pub admissible: usize,
}

/// An arm plan's joint trajectory in the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JointTrajectoryReport {
    pub joint_names: Vec<String>,
    pub points: Vec<crate::robot::timing::TrajectoryPoint>,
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
    /// Distance from the path's last point to the goal (file units).
    pub goal_error: Option<f64>,
    pub min_clearance: Option<f64>,
    /// Index (in the scenario's `obstacles`) of the obstacle nearest to the path.
    pub min_clearance_obstacle: Option<usize>,
    pub plan_time_ms: f64,
    /// Simulated duration of a dynamic plan (local planners).
    pub duration_s: Option<f64>,
    /// The path; on a failed local run, what was executed up to the failure.
    pub path: Vec<[f64; 3]>,
    /// When each `path` point is reached (dynamic planners).
    pub times_s: Option<Vec<f64>>,
    pub key_nodes: Vec<[f64; 3]>,
    /// SDS: total energy before the first iteration and after each one (`iterations + 1`
    /// values, the paper's Fig. 8 curve).
    pub energy: Vec<f64>,
    /// `sds-fcdwa`: the SDS global path that guided it, and its SDS iterations.
    pub global_path: Vec<[f64; 3]>,
    pub global_iterations: Option<usize>,
    /// Local planners: one entry per control step.
    pub steps: Vec<Step>,
    /// Arm scenarios: the smallest whole-arm clearance (mm) and the link it is on.
    pub min_arm_clearance_mm: Option<f64>,
    pub min_arm_clearance_link: Option<String>,
    /// Arm scenarios: whether the TCP plan was redone with the links taken into account.
    pub arm_replanned: Option<bool>,
    /// Arm scenarios: set when the joint-space fallback made the plan (the planner and why the
    /// requested planner's plan could not be used).
    pub fallback: Option<crate::motion::Fallback>,
    /// Arm scenarios: the timed joint trajectory.
    pub joint_trajectory: Option<JointTrajectoryReport>,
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
            goal_error: None,
            min_clearance: None,
            min_clearance_obstacle: None,
            plan_time_ms: run.plan_time.as_secs_f64() * 1e3,
            duration_s: None,
            path: Vec::new(),
            times_s: None,
            key_nodes: Vec::new(),
            energy: Vec::new(),
            global_path: Vec::new(),
            global_iterations: None,
            steps: Vec::new(),
            min_arm_clearance_mm: None,
            min_arm_clearance_link: None,
            arm_replanned: None,
            fallback: None,
            joint_trajectory: None,
        };
        let mut report = match &run.result {
            Err(e) => Report {
                failure: Some(Failure {
                    code: e.code(),
                    reason: e.reason(),
                    message: e.to_string(),
                }),
                ..base
            },
            Ok(done) => Report {
                iterations: Some(done.plan.iterations),
                converged: Some(done.plan.converged),
                path_length: Some(done.metrics.path_length_m * k),
                goal_error: done.metrics.goal_error_m.map(|e| e * k),
                min_clearance: Some(done.metrics.min_clearance.distance_m * k),
                min_clearance_obstacle: done.metrics.min_clearance.obstacle,
                ..base
            },
        };
        if let Some(arm) = run.outcome().ok().and_then(|d| d.arm.as_ref()) {
            report.min_arm_clearance_mm = Some(arm.min_clearance.distance_m)
                .filter(|d| *d < crate::robot::collision::PREDICTION_M)
                .map(|d| d * 1e3);
            report.min_arm_clearance_link = run
                .robot_link_name(arm.min_clearance.link)
                .map(str::to_owned);
            report.arm_replanned = Some(arm.replanned);
            report.fallback = arm.fallback.clone();
            report.joint_trajectory = Some(JointTrajectoryReport {
                joint_names: arm.trajectory.joint_names.clone(),
                points: arm.trajectory.points(),
            });
        }
        // A failed local run still shows what it executed (path and steps up to the failure).
        if let Some(plan) = run
            .outcome()
            .ok()
            .map(|d| &d.plan)
            .or(run.partial.as_deref())
        {
            report.path = pts(&plan.path);
            report.times_s = plan.times_s.clone();
            report.duration_s = plan.times_s.as_ref().and_then(|t| t.last().copied());
            report.key_nodes = pts(&plan.key_nodes);
            report.energy = plan.energy.clone();
            report.global_path = pts(&plan.global_path);
            report.global_iterations =
                (!plan.global_path.is_empty()).then_some(plan.global_iterations);
            report.steps = plan
                .trace
                .iter()
                .map(|r| Step {
                    t_s: r.t_s,
                    position: [
                        r.state.position.x * k,
                        r.state.position.y * k,
                        r.state.position.z * k,
                    ],
                    yaw_rad: r.state.yaw_rad,
                    pitch_rad: r.state.pitch_rad,
                    v: r.state.v_m_s * k,
                    r_rad_s: r.state.r_rad_s,
                    q_rad_s: r.state.q_rad_s,
                    alpha: r.weights.alpha,
                    beta: r.weights.beta,
                    gamma: r.weights.gamma,
                    mu: r.weights.mu,
                    clearance: r.clearance_m.is_finite().then_some(r.clearance_m * k),
                    target: r.target,
                    admissible: r.admissible,
                })
                .collect();
        }
        report
    }
}
