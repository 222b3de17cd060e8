//! Online against offline on the random arm suite (`armplan bench --random-arm N --online`).
//!
//! For every valid request with a moving obstacle (the offline `sds-fcdwa` run did not end in
//! an invalid-request code), a closed-loop online session ([`crate::online::simulate`]) with
//! every moving obstacle hidden — observed each period, with the given noise and latency —
//! against the offline plan that knew their motion. A request one of whose obstacles runs into
//! the robot's base or shoulder within the run's time limit
//! ([`crate::online::simulate::runs_into_the_base`]: a contact whatever the arm does) is left
//! out of both columns before anything runs, and counted: no planner serves it safely, and the
//! offline check covers only its own motion's duration, so it never sees it.

use rayon::prelude::*;
use serde::Serialize;

use super::Run;
use crate::online::simulate::{self, Ending, SimOptions, percentile};
use crate::plan::PlannerKind;
use crate::scenario::Scenario;

/// The comparison's figures.
#[derive(Debug, Clone, Serialize)]
pub struct OnlineRow {
    pub valid_moving: usize,
    /// Of those not left out, planned offline (motion known).
    pub offline_planned: usize,
    /// Arrived online (motion hidden), with no contact.
    pub online_arrived: usize,
    pub collisions: usize,
    /// Valid moving requests left out of both columns: an obstacle runs into the base (module
    /// docs). The other counts are of the rest.
    pub into_the_base: usize,
    pub stopped: usize,
    pub timeouts: usize,
    /// Sessions that could not start.
    pub not_started: usize,
    /// The least true whole-arm clearance over the arrived runs (mm).
    pub min_clearance_mm: Option<f64>,
    /// Step times over every step of every run (µs).
    pub step_us_p50: f64,
    pub step_us_p99: f64,
    /// The plans made between steps over every run (SDS re-plans, joint-space paths): how
    /// many, and their times (µs).
    pub plans_between_steps: usize,
    pub plan_us_p50: f64,
    pub plan_us_p99: f64,
    /// Median duration of the arrived runs (s) and median holds per run.
    pub duration_median_s: Option<f64>,
    pub holds_median: Option<f64>,
    pub noise_mm: f64,
    pub latency_ms: f64,
    /// Runs with a command past a joint's position limit, and the largest excess (rad).
    pub runs_past_limits: usize,
    pub max_limit_excess_rad: f64,
}

/// Runs the comparison over `scenarios`, whose offline runs are `runs` for `jobs`
/// (`super::jobs` order; the `sds-fcdwa` ones are used).
pub fn compare(
    scenarios: &[Scenario],
    jobs: &[(usize, PlannerKind, u64)],
    runs: &[Run],
    options: &SimOptions,
) -> OnlineRow {
    let invalid = [
        crate::plan::Code::StartInCollision,
        crate::plan::Code::GoalInCollision,
        crate::plan::Code::GoalUnreachable,
    ];
    let cases: Vec<(usize, bool)> = jobs
        .iter()
        .zip(runs)
        .filter(|((s, p, _), _)| {
            *p == PlannerKind::SdsFcDwa && scenarios[*s].request.problem.scene.has_moving()
        })
        .filter_map(|((s, _, _), run)| match run.outcome() {
            Err(e) if invalid.contains(&e.code()) => None,
            outcome => Some((*s, outcome.is_ok())),
        })
        .collect();
    let sims: Vec<_> = cases
        .par_iter()
        .map(|(s, offline)| {
            let scenario = &scenarios[*s];
            let Some(robot) = scenario.request.robot.as_ref() else {
                return (*offline, Sim::NotStarted);
            };
            let truth = &scenario.request.problem.scene;
            if simulate::runs_into_the_base(robot, truth, options.max_duration_s).is_some() {
                return (*offline, Sim::IntoTheBase);
            }
            let o = SimOptions {
                hidden: true,
                ..*options
            };
            match simulate::run(
                robot,
                &scenario.request.problem,
                &scenario.request.hidden,
                &scenario.request.arm,
                &o,
            ) {
                Ok(r) => (*offline, Sim::Ran(Box::new(r))),
                Err(_) => (*offline, Sim::NotStarted),
            }
        })
        .collect();
    let mut row = OnlineRow {
        valid_moving: cases.len(),
        offline_planned: 0,
        online_arrived: 0,
        collisions: 0,
        into_the_base: 0,
        stopped: 0,
        timeouts: 0,
        not_started: 0,
        min_clearance_mm: None,
        step_us_p50: f64::NAN,
        step_us_p99: f64::NAN,
        plans_between_steps: 0,
        plan_us_p50: f64::NAN,
        plan_us_p99: f64::NAN,
        duration_median_s: None,
        holds_median: None,
        runs_past_limits: 0,
        max_limit_excess_rad: 0.0,
        noise_mm: options.noise_m * 1e3,
        latency_ms: options.latency_s * 1e3,
    };
    let mut steps = Vec::new();
    let mut plans = Vec::new();
    let mut durations = Vec::new();
    let mut holds = Vec::new();
    for (offline, sim) in &sims {
        let r = match sim {
            Sim::IntoTheBase => {
                row.into_the_base += 1;
                continue;
            }
            Sim::NotStarted => {
                row.not_started += 1;
                row.offline_planned += usize::from(*offline);
                continue;
            }
            Sim::Ran(r) => r,
        };
        row.offline_planned += usize::from(*offline);
        let (excess, _) = r.limit_excess_rad();
        if excess > 0.0 {
            row.runs_past_limits += 1;
            row.max_limit_excess_rad = row.max_limit_excess_rad.max(excess);
        }
        steps.extend_from_slice(&r.step_us);
        plans.extend_from_slice(&r.plan_us);
        match r.ending {
            Ending::Arrived => {
                row.online_arrived += 1;
                durations.push(r.duration_s);
                holds.push(r.stats.holds as f64);
                let c = r.min_clearance_m * 1e3;
                row.min_clearance_mm = Some(row.min_clearance_mm.map_or(c, |m: f64| m.min(c)));
            }
            Ending::Collision => row.collisions += 1,
            Ending::Stopped => row.stopped += 1,
            Ending::Timeout => row.timeouts += 1,
        }
    }
    row.step_us_p50 = percentile(&steps, 50.0);
    row.step_us_p99 = percentile(&steps, 99.0);
    row.plans_between_steps = plans.len();
    row.plan_us_p50 = percentile(&plans, 50.0);
    row.plan_us_p99 = percentile(&plans, 99.0);
    row.duration_median_s = (!durations.is_empty()).then(|| percentile(&durations, 50.0));
    row.holds_median = (!holds.is_empty()).then(|| percentile(&holds, 50.0));
    row
}

/// What became of one request online.
enum Sim {
    /// Left out: an obstacle runs into the base (module docs).
    IntoTheBase,
    /// The session could not be created.
    NotStarted,
    Ran(Box<simulate::SimReport>),
}

/// The comparison as a Markdown section.
pub fn markdown(row: &OnlineRow) -> String {
    let pct = |a: usize, b: usize| {
        if b == 0 {
            "—".to_owned()
        } else {
            format!("{a}/{b} ({:.0} %)", 100.0 * a as f64 / b as f64)
        }
    };
    let served = row.valid_moving - row.into_the_base;
    format!(
        "\n## Online (moving obstacles hidden; noise {} mm, latency {} ms) against offline (motion known)\n\n\
         {} valid moving requests; {} left out of both columns because an obstacle runs into the robot's base \
         or shoulder (a contact whatever the arm does).\n\n\
         | | offline `sds-fcdwa` | online `sds-fcdwa` |\n| --- | --- | --- |\n\
         | arrived, of {} | {} | {} |\n\n\
         Online: {} collisions, {} stopped, {} timed out, {} not started; {} runs with a command past a \
         position limit (at most {:.4} rad); least true whole-arm clearance of the \
         arrived runs {}; duration median {}; holds per run median {}; step {:.0} µs median, {:.0} µs p99; \
         {} plans made between steps as the server does (SDS re-plans, joint-space paths), {:.0} µs median, {:.0} µs p99 \
         (one request at a time: `RAYON_NUM_THREADS=1`).\n",
        row.noise_mm,
        row.latency_ms,
        row.valid_moving,
        row.into_the_base,
        served,
        pct(row.offline_planned, served),
        pct(row.online_arrived, served),
        row.collisions,
        row.stopped,
        row.timeouts,
        row.not_started,
        row.runs_past_limits,
        row.max_limit_excess_rad,
        row.min_clearance_mm
            .map_or("—".to_owned(), |c| format!("{c:.1} mm")),
        row.duration_median_s
            .map_or("—".to_owned(), |d| format!("{d:.2} s")),
        row.holds_median
            .map_or("—".to_owned(), |h| format!("{h:.0}")),
        row.step_us_p50,
        row.step_us_p99,
        row.plans_between_steps,
        row.plan_us_p50,
        row.plan_us_p99,
    )
}
