//! `armplan run`, `check`, `scenarios` and `robot`: plan scenarios, check their `[expect]`
//! tables, list the bundled ones, describe a robot file.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result};

use armplan::export::json::Report;
use armplan::plan::{PlanContext, PlannerKind};
use armplan::scenario::runner::{self, Run};
use armplan::scenario::{BUNDLED, Scenario};

use super::{EXIT_FAILED, RobotArgs};

/// `armplan run`'s arguments.
#[derive(clap::Args)]
pub struct RunArgs {
    /// Scenario file, or the name of a bundled scenario (see `armplan scenarios`).
    #[arg(required_unless_present = "planning_scene")]
    scenario: Option<String>,
    /// A MoveIt `PlanningScene` (YAML or JSON, as MotionBenchMaker's `sceneN.yaml`) to plan
    /// in, with `--motion-plan-request` and `--robot` instead of a scenario.
    #[arg(long, value_name = "PATH", requires_all = ["motion_plan_request", "robot"], conflicts_with = "scenario")]
    planning_scene: Option<PathBuf>,
    /// A MoveIt `MotionPlanRequest` (YAML or JSON, as MotionBenchMaker's `requestN.yaml`).
    #[arg(long, value_name = "PATH", requires = "planning_scene")]
    motion_plan_request: Option<PathBuf>,
    /// The robot's URDF for `--planning-scene` (its side file, `--srdf` and `--package-path`
    /// as for `armplan robot`).
    #[arg(long, value_name = "URDF", requires = "planning_scene")]
    robot: Option<PathBuf>,
    /// Planner name (default: the scenario's `planner`).
    #[arg(long)]
    planner: Option<String>,
    /// Seed for planners that sample.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write the JSON report to PATH, or to standard output with `-`.
    #[arg(long, value_name = "PATH|-")]
    json: Option<String>,
    /// Wall-clock budget for planning, in milliseconds.
    #[arg(long, value_name = "MS")]
    time_budget_ms: Option<u64>,
    /// Arm scenarios: write the joint trajectory as CSV to PATH.
    #[arg(long, value_name = "PATH")]
    csv: Option<PathBuf>,
    /// Arm scenarios: resample the joint trajectory uniformly at this period (s, e.g. 0.008
    /// for a 125 Hz controller) from the same interpolation, for the CSV and the JSON.
    #[arg(long, value_name = "S")]
    sample_period: Option<f64>,
    /// Write SVG plots into DIR: weights.svg (Fig. 6), speed.svg (Fig. 10),
    /// clearance.svg, energy.svg (Fig. 8), path.svg (three projections).
    #[arg(long, value_name = "DIR")]
    plot: Option<PathBuf>,
    #[command(flatten)]
    robots: RobotArgs,
}

/// `armplan run`: plan one scenario, print its summary, write what was asked for.
pub fn run(args: RunArgs) -> Result<ExitCode> {
    let RunArgs {
        scenario,
        planning_scene,
        motion_plan_request,
        robot,
        planner,
        seed,
        json,
        time_budget_ms,
        csv,
        sample_period,
        plot,
        robots,
    } = args;
    if let Some(p) = sample_period {
        armplan::validate::sample_period("", p)
            .map_err(|e| anyhow::anyhow!("--sample-period: {}", e.reason))?;
    }
    let (scenario, moveit) = match (scenario, planning_scene, motion_plan_request, robot) {
        (Some(name), ..) => (Scenario::resolve_with(&name, &robots.options())?, None),
        (None, Some(scene), Some(request), Some(urdf)) => {
            let robot = armplan::robot::Robot::load_with(&urdf, &robots.options())
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            let read = moveit_request(&scene, &request, std::sync::Arc::new(robot))?;
            let scenario = Scenario {
                name: request
                    .file_stem()
                    .map_or("moveit".into(), |s| s.to_string_lossy().into_owned()),
                description: String::new(),
                expectations: Vec::new(),
                source: request.display().to_string(),
                request: read.request.clone(),
            };
            (scenario, Some(read))
        }
        _ => anyhow::bail!(
            "give a scenario, or --planning-scene with --motion-plan-request and --robot"
        ),
    };
    if let Some(m) = &moveit {
        for w in &m.warnings {
            eprintln!("warning: {w}");
        }
    }
    if let Some(r) = &scenario.request.robot {
        for w in &r.warnings {
            eprintln!("warning: robot {}: {w}", r.name);
        }
    }
    if csv.is_some() && scenario.request.robot.is_none() {
        anyhow::bail!(
            "--csv needs an arm scenario (with `robot = ...`); `{}` has no robot",
            scenario.name
        );
    }
    let planner = match planner {
        Some(name) => name.parse::<PlannerKind>()?,
        None => scenario.request.planner,
    };
    let budget = time_budget_ms
        .or(moveit
            .as_ref()
            .map(|m| m.budget_ms.unwrap_or(armplan::moveit::DEFAULT_BUDGET_MS)))
        .map(Duration::from_millis);
    let mut run = runner::run(&scenario, planner, PlanContext::new(seed, budget));
    if let Some(period) = sample_period {
        runner::resample(&mut run, &scenario.request, period);
    }
    let to_stdout = json.as_deref() == Some("-");
    let summary = summary(&run);
    if to_stdout {
        eprint!("{summary}");
    } else {
        print!("{summary}");
    }
    if let Some(target) = json {
        let report = serde_json::to_value(Report::new(&run))?;
        let text = serde_json::to_string_pretty(&match &moveit {
            // MoveIt's response, and armplan's own report beside it.
            Some(m) => serde_json::json!({
                "motion_plan_response": armplan::moveit::response::motion_plan_response(&run, &m.group_name),
                "plan": report,
                "warnings": m.warnings,
            }),
            None => report,
        })?;
        if to_stdout {
            let mut out = std::io::stdout().lock();
            writeln!(out, "{text}")?;
        } else {
            let path = PathBuf::from(&target);
            std::fs::write(&path, text + "\n")
                .with_context(|| format!("cannot write the JSON report to {target}"))?;
        }
    }
    if let (Some(path), Ok(done)) = (&csv, run.outcome())
        && let Some(arm) = &done.arm
    {
        let mut file = std::io::BufWriter::new(
            std::fs::File::create(path)
                .with_context(|| format!("cannot create {}", path.display()))?,
        );
        armplan::export::csv::write(&arm.trajectory, &mut file)
            .and_then(|()| file.flush())
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if let Some(dir) = &plot {
        let nothing = armplan::plan::Plan::default();
        let (plan, trajectory) = match run.outcome() {
            Ok(done) => (&done.plan, done.arm.as_ref().map(|a| &a.trajectory)),
            Err(_) => (run.partial.as_deref().unwrap_or(&nothing), None),
        };
        let plot = armplan::export::plot::RunPlot {
            title: format!("{} · {}", run.scenario, run.planner),
            plan,
            trajectory,
            scene: &scenario.request.problem.scene,
            units: scenario.request.units,
        };
        let files = armplan::export::plot::write_run_plots(dir, &plot)?;
        eprintln!("plots: {} files in {}", files.len(), dir.display());
    }
    Ok(if run.result.is_ok() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(EXIT_FAILED)
    })
}

/// A MotionBenchMaker-style pair of files read for `robot`; an input error naming the file
/// and the field.
pub(super) fn moveit_request(
    scene: &Path,
    request: &Path,
    robot: std::sync::Arc<armplan::robot::Robot>,
) -> Result<armplan::moveit::MoveItRequest> {
    armplan::moveit::read_files(scene, request, &robot, &armplan::moveit::FILE_LIMITS)
        .map_err(|e| anyhow::anyhow!("{e}"))
}

/// `armplan scenarios`: the bundled scenarios, one per line.
pub fn scenarios() -> Result<ExitCode> {
    for (name, _) in BUNDLED {
        let s = Scenario::resolve(name)?;
        println!(
            "{name:<20} {:<3} {}",
            s.request.units.symbol(),
            s.description
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `armplan robot`: load a robot file and describe what armplan will check.
pub fn robot(path: &Path, robots: &RobotArgs) -> Result<ExitCode> {
    let started = std::time::Instant::now();
    let robot = armplan::robot::Robot::load_with(path, &robots.options())?;
    print!("{}", armplan::robot::describe(&robot, started.elapsed()));
    Ok(ExitCode::SUCCESS)
}

/// `armplan check`: run scenarios (default: every bundled one) against their `[expect]` tables.
pub fn check(scenarios: &[String], seed: u64, robots: &RobotArgs) -> Result<ExitCode> {
    let scenarios = if scenarios.is_empty() {
        Scenario::all_bundled()?
    } else {
        scenarios
            .iter()
            .map(|s| Scenario::resolve_with(s, &robots.options()))
            .collect::<Result<Vec<_>, _>>()?
    };
    let mut failed = 0;
    let mut checked = 0;
    for s in &scenarios {
        if s.expectations.is_empty() {
            println!("SKIP {} (no [expect] table)", s.name);
        }
        for (planner, expectation) in &s.expectations {
            let run = runner::run(s, *planner, PlanContext::new(seed, None));
            let misses = expectation.check(&run);
            checked += 1;
            let head = format!("{} · {}", s.name, planner);
            if misses.is_empty() {
                println!("PASS {head}: {}", one_line(&run));
            } else {
                failed += 1;
                println!("FAIL {head}: {}", one_line(&run));
                for m in misses {
                    println!("     {m}");
                }
            }
        }
    }
    println!("{} checked, {} failed", checked, failed);
    Ok(if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(EXIT_FAILED)
    })
}

fn summary(run: &Run) -> String {
    let u = run.units.symbol();
    let k = 1.0 / run.units.to_si();
    let mut s = format!("{} · {}: ", run.scenario, run.planner);
    match &run.result {
        Err(e) => s += &format!("FAILED ({}): {e}\n", e.code()),
        Ok(done) => {
            s += "success\n";
            let m = &done.metrics;
            s += &format!(
                "  iterations      {}{}\n",
                done.plan.iterations,
                if done.plan.converged {
                    ""
                } else {
                    " (iteration cap)"
                }
            );
            s += &format!("  path length     {:.3} {u}\n", m.path_length_m * k);
            if let Some(arm) = &done.arm {
                s += &format!(
                    "  arm clearance   {:.1} mm ({}), {} trajectory points over {:.2} s\n",
                    arm.min_clearance.distance_m * 1e3,
                    run.robot_link_name(arm.min_clearance.link).unwrap_or("?"),
                    arm.trajectory.t_s.len(),
                    arm.trajectory.t_s.last().copied().unwrap_or(0.0)
                );
            }
            match m.min_clearance.obstacle {
                Some(j) => {
                    s += &format!(
                        "  min clearance   {:.3} {u} (obstacle {j})\n",
                        m.min_clearance.distance_m * k
                    )
                }
                None => s += "  min clearance   no obstacles\n",
            }
        }
    }
    s += &format!(
        "  planning time   {:.3} ms\n",
        run.plan_time.as_secs_f64() * 1e3
    );
    if run.planner.is_static() {
        s += "  obstacles       frozen at t = 0 (static planner)\n";
    }
    s
}

fn one_line(run: &Run) -> String {
    let k = 1.0 / run.units.to_si();
    match &run.result {
        Err(e) => format!("failed ({}): {e}", e.code()),
        Ok(done) => format!(
            "success, {} iterations, length {:.3} {u}, min clearance {:.3} {u}",
            done.plan.iterations,
            done.metrics.path_length_m * k,
            done.metrics.min_clearance.distance_m * k,
            u = run.units.symbol()
        ),
    }
}
