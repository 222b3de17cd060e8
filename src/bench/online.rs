//! Online against offline on the random arm suite (`armplan bench --random-arm N --online`).
//!
//! For every valid request with a moving obstacle (the offline `sds-fcdwa` run did not end in
//! an invalid-request code), a closed-loop online session ([`crate::online::simulate`]) with
//! every moving obstacle hidden — observed each period, with the given noise and latency —
//! against the offline plan that knew their motion. A run that ends in a contact no motion of
//! the arm could have avoided (an obstacle running into the base or a link that only turns
//! about the vertical, [`crate::online::simulate::SimReport::unavoidable`]) is counted apart:
//! the offline check covers only its own motion's duration, so it never sees those.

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
    /// Of those, planned offline (motion known).
    pub offline_planned: usize,
    /// Arrived online (motion hidden), with no contact.
    pub online_arrived: usize,
    pub collisions: usize,
    /// Of the collisions, unavoidable ones (module docs).
    pub unavoidable: usize,
    /// Offline planned, of the requests without an unavoidable contact online.
    pub offline_planned_avoidable: usize,
    pub stopped: usize,
    pub timeouts: usize,
    /// Sessions that could not start.
    pub not_started: usize,
    /// The least true whole-arm clearance over the arrived runs (mm).
    pub min_clearance_mm: Option<f64>,
    /// Step times over every step of every run (µs).
    pub step_us_p50: f64,
    pub step_us_p99: f64,
    /// Median duration of the arrived runs (s) and median holds per run.
    pub duration_median_s: Option<f64>,
    pub holds_median: Option<f64>,
    pub noise_mm: f64,
    pub latency_ms: f64,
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
            *p == PlannerKind::SdsFcDwa && scenarios[*s].problem.scene.has_moving()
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
            let result = scenario.robot.as_ref().and_then(|robot| {
                let o = SimOptions {
                    hidden: true,
                    ..*options
                };
                simulate::run(
                    robot,
                    &scenario.problem,
                    &scenario.hidden,
                    &scenario.arm,
                    &o,
                )
                .ok()
            });
            (*offline, result)
        })
        .collect();
    let mut row = OnlineRow {
        valid_moving: cases.len(),
        offline_planned: cases.iter().filter(|c| c.1).count(),
        online_arrived: 0,
        collisions: 0,
        unavoidable: 0,
        offline_planned_avoidable: 0,
        stopped: 0,
        timeouts: 0,
        not_started: 0,
        min_clearance_mm: None,
        step_us_p50: f64::NAN,
        step_us_p99: f64::NAN,
        duration_median_s: None,
        holds_median: None,
        noise_mm: options.noise_m * 1e3,
        latency_ms: options.latency_s * 1e3,
    };
    let mut steps = Vec::new();
    let mut durations = Vec::new();
    let mut holds = Vec::new();
    for (offline, sim) in &sims {
        let Some(r) = sim else {
            row.not_started += 1;
            row.offline_planned_avoidable += usize::from(*offline);
            continue;
        };
        steps.extend_from_slice(&r.step_us);
        if r.unavoidable() {
            row.unavoidable += 1;
        } else {
            row.offline_planned_avoidable += usize::from(*offline);
        }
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
    row.duration_median_s = (!durations.is_empty()).then(|| percentile(&durations, 50.0));
    row.holds_median = (!holds.is_empty()).then(|| percentile(&holds, 50.0));
    row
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
    let avoidable = row.valid_moving - row.unavoidable;
    format!(
        "\n## Online (moving obstacles hidden; noise {} mm, latency {} ms) against offline (motion known)\n\n\
         | | offline `sds-fcdwa` | online `sds-fcdwa` |\n| --- | --- | --- |\n\
         | valid moving requests | {} | {} |\n\
         | without an unavoidable contact | {} | {} |\n\n\
         Online: {} collisions ({} unavoidable: an obstacle into a link no joint motion moves away), \
         {} stopped, {} timed out, {} not started; least true whole-arm clearance of the arrived runs {}; \
         duration median {}; holds per run median {}; step {:.0} µs median, {:.0} µs p99 (one request at a time: `RAYON_NUM_THREADS=1`).\n",
        row.noise_mm,
        row.latency_ms,
        pct(row.offline_planned, row.valid_moving),
        pct(row.online_arrived, row.valid_moving),
        pct(row.offline_planned_avoidable, avoidable),
        pct(row.online_arrived, avoidable),
        row.collisions,
        row.unavoidable,
        row.stopped,
        row.timeouts,
        row.not_started,
        row.min_clearance_mm
            .map_or("—".to_owned(), |c| format!("{c:.1} mm")),
        row.duration_median_s
            .map_or("—".to_owned(), |d| format!("{d:.2} s")),
        row.holds_median
            .map_or("—".to_owned(), |h| format!("{h:.0}")),
        row.step_us_p50,
        row.step_us_p99,
    )
}
