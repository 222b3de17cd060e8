//! `armplan bench`: planners × scenarios × seeds, summarised per planner beside the paper's
//! Tables 1 and 4 (design §8), and the paper's comparative claims checked against our runs.
//!
//! Metrics are computed by the same runner and safety gate as `armplan run`
//! ([`crate::scenario::runner`]). Per group (a scenario, or the whole random suite) and planner:
//! the success rate over all runs, and the median and 90th percentile of iterations, path
//! length and minimum clearance over the successful runs, and of planning time over all runs.
//! Planners that do not sample are deterministic and run once per scenario whatever `--seeds`
//! says (more seeds would repeat the same run).

pub mod mbm;
pub mod online;
pub mod online_suite;
pub mod oracle;
pub mod provenance;
pub mod random;
pub mod random_arm;

use serde::Serialize;

use crate::plan::{PlanContext, PlannerKind};
use crate::scenario::Scenario;
use crate::scenario::runner::{self, Run};

/// One run, reduced to what the tables need (lengths in the scenario's units).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Sample {
    pub scenario: String,
    pub planner: &'static str,
    pub seed: u64,
    pub success: bool,
    pub reason: Option<crate::plan::Reason>,
    pub iterations: Option<usize>,
    pub path_length: Option<f64>,
    pub min_clearance: Option<f64>,
    pub plan_time_ms: f64,
}

impl Sample {
    pub fn of(run: &Run) -> Sample {
        let k = 1.0 / run.units.to_si();
        let done = run.outcome().ok();
        Sample {
            scenario: run.scenario.clone(),
            planner: run.planner.name(),
            seed: run.seed,
            success: done.is_some(),
            reason: run.outcome().err().map(|e| e.reason()),
            iterations: done.map(|d| d.plan.iterations),
            path_length: done.map(|d| d.metrics.path_length_m * k),
            min_clearance: done.map(|d| d.metrics.min_clearance.distance_m * k),
            plan_time_ms: run.plan_time.as_secs_f64() * 1e3,
        }
    }
}

/// Whether the planner samples (its result depends on the seed).
pub fn is_seeded(planner: PlannerKind) -> bool {
    matches!(planner, PlannerKind::Rrt | PlannerKind::RrtStar)
}

/// Every (scenario, planner, seed) to run, in a fixed order.
pub fn jobs(
    scenarios: &[Scenario],
    planners: &[PlannerKind],
    seeds: u64,
) -> Vec<(usize, PlannerKind, u64)> {
    let mut jobs = Vec::new();
    for s in 0..scenarios.len() {
        for &p in planners {
            let n = if is_seeded(p) { seeds.max(1) } else { 1 };
            jobs.extend((0..n).map(|seed| (s, p, seed)));
        }
    }
    jobs
}

/// Runs the jobs on every core; `tick` is called after each (for a progress bar). The result
/// is in job order whatever the scheduling.
pub fn run_all(
    scenarios: &[Scenario],
    jobs: &[(usize, PlannerKind, u64)],
    tick: &(dyn Fn() + Sync),
) -> Vec<Run> {
    use rayon::prelude::*;
    jobs.par_iter()
        .map(|&(s, planner, seed)| {
            let run = runner::run(&scenarios[s], planner, PlanContext::new(seed, None));
            tick();
            run
        })
        .collect()
}

/// Median and 90th percentile (nearest rank) of some values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stat {
    pub median: f64,
    pub p90: f64,
}

impl Stat {
    pub fn of(values: &mut [f64]) -> Option<Stat> {
        if values.is_empty() {
            return None;
        }
        values.sort_by(f64::total_cmp);
        let rank =
            |q: f64| values[((q * values.len() as f64).ceil() as usize).clamp(1, values.len()) - 1];
        Some(Stat {
            median: if values.len() % 2 == 1 {
                values[values.len() / 2]
            } else {
                0.5 * (values[values.len() / 2 - 1] + values[values.len() / 2])
            },
            p90: rank(0.9),
        })
    }
}

/// The paper's figures for one planner (design §8).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PaperFigures {
    pub iterations: Option<f64>,
    pub path_length_m: Option<f64>,
    pub min_clearance_m: Option<f64>,
    pub source: &'static str,
}

/// Which of the paper's tables a group is compared with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PaperTable {
    /// Table 4 (§4.1 static scene; ours stands in: `dense-static`).
    Table4,
    /// Table 1 (§3.3 primary-weight test; ours stands in: `dense-static`).
    Table1,
    /// §4.2 dynamic scene (`paper-dynamic`): only the minimum safety distance is given.
    Dynamic,
}

/// The paper's figures for `planner` in `table`, if it reports any.
pub fn paper_figures(table: PaperTable, planner: PlannerKind) -> Option<PaperFigures> {
    use PlannerKind as K;
    let f = |it, len, clr, source| PaperFigures {
        iterations: Some(it),
        path_length_m: Some(len),
        min_clearance_m: clr,
        source,
    };
    match (table, planner) {
        (PaperTable::Table4, K::Dwa) => Some(f(188.0, 12.88, Some(0.210), "Table 4")),
        (PaperTable::Table4, K::FcDwa) => Some(f(162.0, 12.55, Some(0.260), "Table 4")),
        (PaperTable::Table4, K::SdsFcDwa) => Some(f(504.0, 12.41, Some(0.277), "Table 4")),
        (PaperTable::Table4, K::Apf) => Some(f(388.0, 13.50, Some(0.302), "Table 4")),
        (PaperTable::Table4, K::Rrt) => Some(f(429.0, 14.88, Some(0.168), "Table 4")),
        (PaperTable::Table4, K::RrtStar) => Some(f(300.0, 13.25, Some(0.182), "Table 4")),
        (PaperTable::Table4, K::Sds) => Some(PaperFigures {
            iterations: Some(168.0),
            path_length_m: None,
            min_clearance_m: None,
            source: "§4.1",
        }),
        (PaperTable::Table1, K::DwaYaw) => Some(f(219.0, 14.15, None, "Table 1")),
        (PaperTable::Table1, K::DwaObstacle) => Some(f(189.0, 15.46, None, "Table 1")),
        (PaperTable::Table1, K::DwaSpeed) => Some(f(164.0, 15.99, None, "Table 1")),
        (PaperTable::Table1, K::DwaPitch) => Some(f(196.0, 14.34, None, "Table 1")),
        (PaperTable::Table1, K::FcDwa) => Some(f(138.0, 14.11, None, "§3.3.2")),
        (PaperTable::Dynamic, K::SdsFcDwa) => Some(PaperFigures {
            iterations: None,
            path_length_m: None,
            min_clearance_m: Some(0.2),
            source: "§4.2",
        }),
        _ => None,
    }
}

/// One line of the comparison table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    pub group: String,
    pub planner: &'static str,
    pub runs: usize,
    pub successes: usize,
    pub success_rate: f64,
    pub iterations: Option<Stat>,
    pub path_length: Option<Stat>,
    pub min_clearance: Option<Stat>,
    pub plan_time_ms: Option<Stat>,
    /// The failure reasons and how often each occurred.
    pub failures: Vec<(crate::plan::Reason, usize)>,
    pub paper: Option<PaperFigures>,
}

/// Summarises `samples` per (group, planner); `group_of` maps a scenario name to its group,
/// `table_of` a group to the paper table it is compared with. Rows follow the order in which
/// groups and planners first appear.
pub fn summarise(
    samples: &[Sample],
    planners: &[PlannerKind],
    group_of: &dyn Fn(&str) -> String,
    table_of: &dyn Fn(&str) -> Option<PaperTable>,
) -> Vec<Row> {
    let mut groups: Vec<String> = Vec::new();
    for s in samples {
        let g = group_of(&s.scenario);
        if !groups.contains(&g) {
            groups.push(g);
        }
    }
    let mut rows = Vec::new();
    for g in &groups {
        for &planner in planners {
            let mine: Vec<&Sample> = samples
                .iter()
                .filter(|s| s.planner == planner.name() && &group_of(&s.scenario) == g)
                .collect();
            if mine.is_empty() {
                continue;
            }
            let ok: Vec<&&Sample> = mine.iter().filter(|s| s.success).collect();
            let stat = |f: &dyn Fn(&Sample) -> Option<f64>| {
                Stat::of(&mut ok.iter().filter_map(|s| f(s)).collect::<Vec<_>>())
            };
            let mut failures: Vec<(crate::plan::Reason, usize)> = Vec::new();
            for s in &mine {
                if let Some(r) = s.reason {
                    match failures.iter_mut().find(|(k, _)| *k == r) {
                        Some((_, n)) => *n += 1,
                        None => failures.push((r, 1)),
                    }
                }
            }
            rows.push(Row {
                group: g.clone(),
                planner: planner.name(),
                runs: mine.len(),
                successes: ok.len(),
                success_rate: ok.len() as f64 / mine.len() as f64,
                iterations: stat(&|s| s.iterations.map(|i| i as f64)),
                path_length: stat(&|s| s.path_length),
                min_clearance: stat(&|s| s.min_clearance),
                plan_time_ms: Stat::of(
                    &mut mine.iter().map(|s| s.plan_time_ms).collect::<Vec<_>>(),
                ),
                failures,
                paper: table_of(g).and_then(|t| paper_figures(t, planner)),
            });
        }
    }
    rows
}

/// One of the paper's comparative claims, checked against our rows.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Claim {
    pub claim: String,
    /// The paper's figure (percent); `None` where the paper gives no number to compare.
    pub paper_percent: Option<f64>,
    /// Ours (percent), when both planners succeeded.
    pub ours_percent: Option<f64>,
    /// `supported`, `not supported` or why it cannot be judged.
    pub verdict: String,
}

/// A claim's verdict from its margin (positive: it holds).
fn verdict(pct: f64) -> String {
    if pct > 0.0 {
        "supported"
    } else {
        "not supported"
    }
    .to_owned()
}

/// The §4.1 claims (FC-DWA + SDS vs DWA and FC-DWA, and vs APF, RRT, RRT*) on `group`.
pub fn claims(rows: &[Row], group: &str) -> Vec<Claim> {
    let median = |planner: PlannerKind, f: fn(&Row) -> Option<Stat>| {
        rows.iter()
            .find(|r| r.group == group && r.planner == planner.name())
            .and_then(|r| f(r).map(|s| s.median))
    };
    let length = |p| median(p, |r| r.path_length);
    let clearance = |p| median(p, |r| r.min_clearance);
    let ours = PlannerKind::SdsFcDwa;
    let mut out = Vec::new();
    let mut judge = |claim: String, paper: f64, a: Option<f64>, b: Option<f64>, shorter: bool| {
        let (ours_percent, verdict) = match (a, b) {
            (Some(a), Some(b)) if b != 0.0 => {
                // Shorter: (L_other − L_ours) / L_other; safer: (C_ours − C_other) / C_other.
                let pct = if shorter {
                    (b - a) / b * 100.0
                } else {
                    (a - b) / b.abs() * 100.0
                };
                (Some(pct), verdict(pct))
            }
            (None, _) => (None, "n/a: FC-DWA + SDS did not succeed".to_owned()),
            _ => (None, "n/a: the other planner did not succeed".to_owned()),
        };
        out.push(Claim {
            claim,
            paper_percent: Some(paper),
            ours_percent,
            verdict,
        });
    };
    for (other, name, shorter_by, safer_by) in [
        (PlannerKind::Dwa, "traditional DWA", 3.6, 31.9),
        (PlannerKind::FcDwa, "FC-DWA", 1.1, 6.5),
    ] {
        judge(
            format!("FC-DWA + SDS is shorter than {name}"),
            shorter_by,
            length(ours),
            length(other),
            true,
        );
        judge(
            format!("FC-DWA + SDS keeps more clearance than {name}"),
            safer_by,
            clearance(ours),
            clearance(other),
            false,
        );
    }
    let paper_pct = |a: f64, b: f64, shorter: bool| {
        if shorter {
            (b - a) / b * 100.0
        } else {
            (a - b) / b * 100.0
        }
    };
    for (other, name, l, c) in [
        (PlannerKind::Apf, "APF", 13.50, 0.302),
        (PlannerKind::Rrt, "RRT", 14.88, 0.168),
        (PlannerKind::RrtStar, "RRT*", 13.25, 0.182),
    ] {
        judge(
            format!("FC-DWA + SDS is shorter than {name}"),
            paper_pct(12.41, l, true),
            length(ours),
            length(other),
            true,
        );
        judge(
            format!("FC-DWA + SDS keeps more clearance than {name}"),
            paper_pct(0.277, c, false),
            clearance(ours),
            clearance(other),
            false,
        );
    }
    out
}

/// The claims of the paper's primary-weight test (§3.3, Table 1, and FC-DWA's §3.3.2 figures)
/// on `group`: every primary-weight planner arrives; speed-primary needs the fewest iterations
/// and makes the longest path, yaw-primary the shortest, obstacle-primary keeps the most
/// clearance (§3.3's text: "higher safety"); FC-DWA needs fewer iterations and makes a shorter
/// path than each of them. A ranking claim's percentage is the margin over the best of the
/// others (positive: the claim holds); the paper's is from Table 1 where it gives the figure.
pub fn table1_claims(rows: &[Row], group: &str) -> Vec<Claim> {
    use PlannerKind as K;
    let fixed = [K::DwaYaw, K::DwaObstacle, K::DwaSpeed, K::DwaPitch];
    let row = |p: K| {
        rows.iter()
            .find(|r| r.group == group && r.planner == p.name())
    };
    let mut out = Vec::new();
    let arrived = fixed
        .iter()
        .filter(|p| row(**p).is_some_and(|r| r.successes == r.runs && r.runs > 0))
        .count();
    out.push(Claim {
        claim: "every primary-weight planner arrives".to_owned(),
        paper_percent: Some(100.0),
        ours_percent: Some(arrived as f64 / fixed.len() as f64 * 100.0),
        verdict: if arrived == fixed.len() {
            "supported"
        } else {
            "not supported"
        }
        .to_owned(),
    });
    type Metric = fn(&Row) -> Option<Stat>;
    type PaperMetric = fn(&PaperFigures) -> Option<f64>;
    let iterations: (Metric, PaperMetric) = (|r| r.iterations, |p| p.iterations);
    let length: (Metric, PaperMetric) = (|r| r.path_length, |p| p.path_length_m);
    let clearance: (Metric, PaperMetric) = (|r| r.min_clearance, |p| p.min_clearance_m);
    // (claim, planner, its rivals, metric, lowest wins)
    type Ranked<'a> = (&'a str, K, &'a [K], (Metric, PaperMetric), bool);
    let ranked: [Ranked; 6] = [
        (
            "speed-primary DWA needs the fewest iterations",
            K::DwaSpeed,
            &fixed,
            iterations,
            true,
        ),
        (
            "speed-primary DWA makes the longest path",
            K::DwaSpeed,
            &fixed,
            length,
            false,
        ),
        (
            "yaw-primary DWA makes the shortest path",
            K::DwaYaw,
            &fixed,
            length,
            true,
        ),
        (
            "obstacle-primary DWA keeps the most clearance",
            K::DwaObstacle,
            &fixed,
            clearance,
            false,
        ),
        (
            "FC-DWA needs fewer iterations than each primary-weight DWA",
            K::FcDwa,
            &fixed,
            iterations,
            true,
        ),
        (
            "FC-DWA makes a shorter path than each primary-weight DWA",
            K::FcDwa,
            &fixed,
            length,
            true,
        ),
    ];
    let margin = |x: f64, best: f64, lowest: bool| {
        if lowest {
            (best - x) / best.abs() * 100.0
        } else {
            (x - best) / best.abs() * 100.0
        }
    };
    for (claim, who, rivals, (ours, paper), lowest) in ranked {
        let pick = |values: Vec<Option<f64>>| -> Option<f64> {
            let v: Option<Vec<f64>> = values.into_iter().collect();
            v.and_then(|v| {
                v.into_iter()
                    .reduce(|a, b| if (a < b) == lowest { a } else { b })
            })
        };
        let others: Vec<K> = rivals.iter().copied().filter(|p| *p != who).collect();
        let mine = row(who).and_then(ours).map(|s| s.median);
        let best = pick(
            others
                .iter()
                .map(|p| row(*p).and_then(ours).map(|s| s.median))
                .collect(),
        );
        let paper_of = |p: K| paper_figures(PaperTable::Table1, p).and_then(|f| paper(&f));
        let paper_best = pick(others.iter().map(|p| paper_of(*p)).collect());
        let paper_percent = paper_of(who)
            .zip(paper_best)
            .map(|(x, b)| margin(x, b, lowest));
        let (ours_percent, verdict) = match (mine, best) {
            (Some(x), Some(b)) if b != 0.0 => {
                let pct = margin(x, b, lowest);
                (Some(pct), verdict(pct))
            }
            _ => (None, "n/a: a planner did not succeed".to_owned()),
        };
        out.push(Claim {
            claim: claim.to_owned(),
            paper_percent,
            ours_percent,
            verdict,
        });
    }
    out
}

fn cell(s: Option<Stat>, digits: usize) -> String {
    match s {
        Some(s) => format!("{:.*} ({:.*})", digits, s.median, digits, s.p90),
        None => "–".to_owned(),
    }
}

fn paper_cell(v: Option<f64>, digits: usize) -> String {
    v.map_or("".to_owned(), |v| format!("{v:.digits$}"))
}

/// The rows as a Markdown table (median (p90); the paper's figures in their own columns).
pub fn markdown(rows: &[Row]) -> String {
    let mut s = String::from(
        "| group | planner | success | iterations | path length | min clearance | plan time ms | paper it | paper length | paper clearance | failures |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    for r in rows {
        let p = r.paper;
        let failures = r
            .failures
            .iter()
            .map(|(k, n)| format!("{k} × {n}"))
            .collect::<Vec<_>>()
            .join(", ");
        s += &format!(
            "| {} | {} | {}/{} ({:.0} %) | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r.group,
            r.planner,
            r.successes,
            r.runs,
            r.success_rate * 100.0,
            cell(r.iterations, 0),
            cell(r.path_length, 2),
            cell(r.min_clearance, 3),
            cell(r.plan_time_ms, 2),
            paper_cell(p.and_then(|p| p.iterations), 0),
            paper_cell(p.and_then(|p| p.path_length_m), 2),
            paper_cell(p.and_then(|p| p.min_clearance_m), 3),
            failures
        );
    }
    s
}

/// The claims as a Markdown table.
pub fn claims_markdown(claims: &[Claim]) -> String {
    let mut s = String::from("| claim | paper | ours | verdict |\n| --- | --- | --- | --- |\n");
    for c in claims {
        s += &format!(
            "| {} | {} | {} | {} |\n",
            c.claim,
            c.paper_percent
                .map_or("–".to_owned(), |p| format!("{p:+.1} %")),
            c.ours_percent
                .map_or("–".to_owned(), |p| format!("{p:+.1} %")),
            c.verdict
        );
    }
    s
}

/// The rows as CSV (one line per row, medians and p90s in their own columns).
pub fn csv(rows: &[Row]) -> String {
    let mut s = String::from(
        "group,planner,runs,successes,success_rate,iterations_median,iterations_p90,path_length_median,path_length_p90,min_clearance_median,min_clearance_p90,plan_time_ms_median,plan_time_ms_p90,paper_iterations,paper_path_length,paper_min_clearance\n",
    );
    let num = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v}"));
    for r in rows {
        let m = |s: Option<Stat>| (num(s.map(|s| s.median)), num(s.map(|s| s.p90)));
        let (im, ip) = m(r.iterations);
        let (lm, lp) = m(r.path_length);
        let (cm, cp) = m(r.min_clearance);
        let (tm, tp) = m(r.plan_time_ms);
        s += &format!(
            "{},{},{},{},{},{im},{ip},{lm},{lp},{cm},{cp},{tm},{tp},{},{},{}\n",
            r.group,
            r.planner,
            r.runs,
            r.successes,
            r.success_rate,
            num(r.paper.and_then(|p| p.iterations)),
            num(r.paper.and_then(|p| p.path_length_m)),
            num(r.paper.and_then(|p| p.min_clearance_m)),
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_use_the_median_and_the_nearest_rank_p90() {
        let s = Stat::of(&mut [5.0, 1.0, 3.0, 2.0, 4.0]).expect("values");
        assert_eq!((s.median, s.p90), (3.0, 5.0));
        let s = Stat::of(&mut (1..=10).map(f64::from).collect::<Vec<_>>()).expect("values");
        assert_eq!((s.median, s.p90), (5.5, 9.0));
        assert!(Stat::of(&mut []).is_none());
    }

    #[test]
    fn claims_compare_medians_and_say_when_they_cannot() {
        let row = |planner: PlannerKind, length: Option<f64>, clearance: Option<f64>| Row {
            group: "g".into(),
            planner: planner.name(),
            runs: 1,
            successes: length.is_some() as usize,
            success_rate: 1.0,
            iterations: None,
            path_length: length.map(|m| Stat { median: m, p90: m }),
            min_clearance: clearance.map(|m| Stat { median: m, p90: m }),
            plan_time_ms: None,
            failures: vec![],
            paper: None,
        };
        let rows = vec![
            row(PlannerKind::SdsFcDwa, Some(10.0), Some(0.3)),
            row(PlannerKind::Dwa, Some(12.5), Some(0.2)),
            row(PlannerKind::FcDwa, None, None),
        ];
        let c = claims(&rows, "g");
        assert_eq!(c[0].ours_percent, Some(20.0));
        assert_eq!(c[0].verdict, "supported");
        assert!((c[1].ours_percent.expect("pct") - 50.0).abs() < 1e-9);
        assert!(c[2].verdict.starts_with("n/a"));
    }
}
