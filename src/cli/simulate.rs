//! `armplan simulate`: an online session against an arm scenario in closed loop.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};

use armplan::plan::PlannerKind;
use armplan::scenario::Scenario;

use super::{EXIT_FAILED, REPLAN_BUDGET_MS, RobotArgs};

/// `armplan simulate`'s arguments.
#[derive(clap::Args)]
pub struct SimulateArgs {
    /// Arm scenario file, or the name of a bundled one.
    scenario: String,
    /// Hide every moving obstacle from the session (not only `known = false` ones).
    #[arg(long)]
    hidden: bool,
    /// Observation noise, standard deviation per axis (mm).
    #[arg(long, default_value_t = 0.0, value_name = "MM")]
    noise_mm: f64,
    /// Age of each observation (ms).
    #[arg(long, default_value_t = 0.0, value_name = "MS")]
    latency_ms: f64,
    /// Control period (ms).
    #[arg(long, default_value_t = 20.0, value_name = "MS")]
    period_ms: f64,
    /// Each re-plan's wall-clock budget (ms; the server's --replan-budget-ms).
    #[arg(long, default_value_t = REPLAN_BUDGET_MS, value_name = "MS",
          value_parser = clap::value_parser!(u64).range(1..=5_000))]
    replan_budget_ms: u64,
    /// Local planner: sds-fcdwa (default), fcdwa or dwa.
    #[arg(long)]
    planner: Option<String>,
    /// Seed of the noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Longest run (s).
    #[arg(long, default_value_t = 60.0, value_name = "S")]
    max_duration: f64,
    /// Write the JSON report to PATH, or to standard output with `-`.
    #[arg(long, value_name = "PATH|-")]
    json: Option<String>,
    /// Write the executed joint trajectory (one row per command) as CSV to PATH.
    #[arg(long, value_name = "PATH")]
    csv: Option<PathBuf>,
    /// Write SVG plots into DIR (as `run`).
    #[arg(long, value_name = "DIR")]
    plot: Option<PathBuf>,
    #[command(flatten)]
    robots: RobotArgs,
}

pub fn simulate(a: SimulateArgs) -> Result<ExitCode> {
    use armplan::online::simulate::{self, SimOptions};
    use armplan::online::{OnlinePlanner, SessionOptions};
    let scenario = Scenario::resolve_with(&a.scenario, &a.robots.options())?;
    let Some(robot) = scenario.request.robot.clone() else {
        anyhow::bail!(
            "`{}` has no robot: an online session moves an arm (give an arm scenario, with `robot = ...`)",
            scenario.name
        );
    };
    for (flag, v, hi) in [
        ("--noise-mm", a.noise_mm, 100.0),
        ("--latency-ms", a.latency_ms, 1000.0),
        ("--max-duration", a.max_duration, 3600.0),
    ] {
        if !(v.is_finite() && (0.0..=hi).contains(&v)) {
            anyhow::bail!("{flag}: give 0 … {hi}, got {v}");
        }
    }
    let planner = match &a.planner {
        None => OnlinePlanner::SdsFcDwa,
        Some(name) => {
            let kind = name.parse::<PlannerKind>()?;
            OnlinePlanner::from_kind(kind).ok_or_else(|| {
                anyhow::anyhow!(
                    "--planner: an online session runs sds-fcdwa, fcdwa or dwa, not {name}"
                )
            })?
        }
    };
    let options = SimOptions {
        session: SessionOptions {
            planner,
            period_s: a.period_ms * 1e-3,
            replan_budget_ms: a.replan_budget_ms,
            ..SessionOptions::default()
        },
        hidden: a.hidden,
        noise_m: a.noise_mm * 1e-3,
        latency_s: a.latency_ms * 1e-3,
        seed: a.seed,
        max_duration_s: a.max_duration,
        ..SimOptions::default()
    };
    options
        .session
        .validate()
        .map_err(|e| anyhow::anyhow!("--period-ms: {}", e.reason))?;
    let report = simulate::run(
        &robot,
        &scenario.request.problem,
        &scenario.request.hidden,
        &scenario.request.arm,
        &options,
    )
    .map_err(|e| anyhow::anyhow!("{}: the session cannot start: {e}", scenario.name))?;
    let summary = format!(
        "{} · online {} · {} observed{}{}{}\n{}: {:.2} s, least whole-arm clearance {}, {} holds ({} steps), {} re-plans, step {:.0} µs median / {:.0} µs p99{}{}\n",
        scenario.name,
        planner.name(),
        report.observed,
        if a.hidden { " (--hidden)" } else { "" },
        if a.noise_mm > 0.0 {
            format!(", noise {} mm", a.noise_mm)
        } else {
            String::new()
        },
        if a.latency_ms > 0.0 {
            format!(", latency {} ms", a.latency_ms)
        } else {
            String::new()
        },
        if report.success() {
            "ARRIVED"
        } else {
            "FAILED"
        },
        report.duration_s,
        if report.min_clearance_m.is_finite() {
            format!(
                "{:.1} mm at {:.2} s",
                report.min_clearance_m * 1e3,
                report.min_clearance_at_s
            )
        } else {
            "∞".to_owned()
        },
        report.stats.holds,
        report.stats.holding_steps,
        report.stats.replans,
        report.step_percentile_us(50.0),
        report.step_percentile_us(99.0),
        match (
            report.plan_percentile_us(50.0),
            report.plan_percentile_us(99.0)
        ) {
            (Some(p50), Some(p99)) => format!(
                ", {} plans between steps (SDS re-plans, joint-space paths: {p50:.0} µs median / {p99:.0} µs p99)",
                report.plan_us.len()
            ),
            _ => String::new(),
        },
        report
            .reason
            .as_deref()
            .map_or(String::new(), |r| format!("\n  {r}")),
    );
    let to_stdout = a.json.as_deref() == Some("-");
    if to_stdout {
        eprint!("{summary}");
    } else {
        print!("{summary}");
    }
    if let Some(target) = &a.json {
        let json = armplan::online::report::SimJson::new(&scenario.name, &options, &report);
        let text = serde_json::to_string_pretty(&json)?;
        if to_stdout {
            println!("{text}");
        } else {
            std::fs::write(target, text).with_context(|| format!("cannot write {target}"))?;
        }
    }
    if let Some(path) = &a.csv {
        let mut file = std::io::BufWriter::new(
            std::fs::File::create(path)
                .with_context(|| format!("cannot create {}", path.display()))?,
        );
        armplan::export::csv::write(&report.session.executed().trajectory, &mut file)
            .and_then(|()| file.flush())
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if let Some(dir) = &a.plot {
        let plan = report.session.plan();
        let plot = armplan::export::plot::RunPlot {
            title: format!("{} · online {}", scenario.name, planner.name()),
            plan: &plan,
            trajectory: Some(&report.session.executed().trajectory),
            scene: &scenario.request.problem.scene,
            units: scenario.request.units,
        };
        let files = armplan::export::plot::write_run_plots(dir, &plot)?;
        eprintln!("plots: {} files in {}", files.len(), dir.display());
    }
    Ok(if report.success() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(EXIT_FAILED)
    })
}
