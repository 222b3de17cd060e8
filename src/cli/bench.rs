//! `armplan bench`: planners compared over scenarios × seeds (the paper's Tables 1 and 4), or
//! over a seeded random suite; the report written with its provenance.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};

use armplan::plan::PlannerKind;
use armplan::scenario::Scenario;

use super::{REPLAN_BUDGET_MS, RobotArgs};

/// `armplan bench`'s arguments.
#[derive(clap::Args)]
pub struct BenchArgs {
    #[command(flatten)]
    robots: RobotArgs,
    /// Parameter overrides for every scenario (also with --random): a TOML file with the
    /// scenario files' [agent], [sds], [dwa], [apf], [rrt] tables (lengths in its `units`,
    /// default m). Compares a reading or a parameter without code changes.
    #[arg(long, value_name = "FILE.toml")]
    params: Option<PathBuf>,
    /// Planners, comma-separated (default: the six of Table 4).
    #[arg(long, value_delimiter = ',')]
    planners: Vec<String>,
    /// Scenarios (files or bundled names), comma-separated (default: dense-static,
    /// paper-dynamic; ignored with --random).
    #[arg(long, value_delimiter = ',')]
    scenarios: Vec<String>,
    /// Seeds per sampling planner (RRT, RRT*); the others are deterministic and run once.
    #[arg(long, default_value_t = 5)]
    seeds: u64,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Md)]
    format: Format,
    /// Write the output to PATH instead of standard output.
    #[arg(long, value_name = "PATH")]
    out: Option<PathBuf>,
    /// The primary-weight test of Table 1 (dwa-yaw, dwa-obstacle, dwa-speed, dwa-pitch and
    /// fcdwa on dense-static).
    #[arg(long)]
    table1: bool,
    /// Run every planner on N seeded random scenes instead of the named scenarios.
    #[arg(long, value_name = "N")]
    random: Option<usize>,
    /// Seed of the random suite.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Spheres per random scene.
    #[arg(long, default_value_t = 12)]
    density: usize,
    /// Fraction of the random spheres that move (--random), or the probability that one moves
    /// (--random-arm).
    #[arg(long, default_value_t = 0.25)]
    moving_share: f64,
    /// Run the arm planners (default: sds-fcdwa, sds, fcdwa, rrt-star) on N seeded random
    /// requests for the bundled arm and print the arm report: goal errors, the limit and
    /// interpolation checks of the returned trajectories, NO_IK_SOLUTION share, failures.
    #[arg(long, value_name = "N", conflicts_with_all = ["random", "scenarios", "table1"])]
    random_arm: Option<usize>,
    /// With --random-arm: also run every valid moving request online (an `armplan simulate`
    /// session with the moving obstacles hidden) and compare with offline `sds-fcdwa`.
    #[arg(long, requires = "random_arm")]
    online: bool,
    /// Run N seeded online session cases of the kinds sessions are judged on (spheres that
    /// cross the way at up to 800 mm/s, stop in it, or come at the arm at its goal), hidden
    /// from the session and judged against the true obstacles every period; prints contacts,
    /// margin breaches, commands past a limit and arrival time by kind (`--robot` for another
    /// arm, `--seed`, `--noise-mm`, `--latency-ms`).
    #[arg(long, value_name = "N",
          conflicts_with_all = ["random", "random_arm", "scenarios", "table1", "mbm"],
          value_parser = clap::value_parser!(u64).range(1..=10_000))]
    online_suite: Option<u64>,
    /// With --online or --online-suite: observation noise, standard deviation per axis (mm).
    #[arg(long, default_value_t = 0.0, value_name = "MM")]
    noise_mm: f64,
    /// With --online or --online-suite: age of each observation (ms).
    #[arg(long, default_value_t = 0.0, value_name = "MS")]
    latency_ms: f64,
    /// With --online or --online-suite: each re-plan's wall-clock budget (ms; the server's
    /// --replan-budget-ms). It only aborts a re-plan (reported), never changes one.
    #[arg(long, default_value_t = REPLAN_BUDGET_MS, value_name = "MS",
          value_parser = clap::value_parser!(u64).range(1..=5_000))]
    replan_budget_ms: u64,
    /// With --random-arm: the robot the requests are for, a URDF (with its optional
    /// `<stem>.toml` side file; meshes found by --package-path) instead of the bundled arm.
    #[arg(long, value_name = "URDF")]
    robot: Option<PathBuf>,
    /// Run MotionBenchMaker's problems under DIR (one directory per family of
    /// `sceneNNNN.yaml` + `requestNNNN.yaml`, or one family's directory) for `--robot` (with
    /// `--srdf`, `--package-path`), one at a time, each returned motion checked by an
    /// independent oracle; prints VAMP's columns per family.
    #[arg(long, value_name = "DIR", requires = "robot",
          conflicts_with_all = ["random", "random_arm", "scenarios", "table1"])]
    mbm: Option<PathBuf>,
    /// With --mbm: at most N problems per family (the first N in name order).
    #[arg(long, value_name = "N", requires = "mbm")]
    per_family: Option<usize>,
    /// Write bar charts into DIR: path_length.svg, min_clearance.svg, iterations.svg.
    #[arg(long, value_name = "DIR")]
    plot: Option<PathBuf>,
}

pub fn bench(args: BenchArgs) -> Result<ExitCode> {
    use armplan::bench::{self, PaperTable, Sample, random::RandomSuite};
    use std::io::IsTerminal;

    for (flag, v) in [
        ("--noise-mm", args.noise_mm),
        ("--latency-ms", args.latency_ms),
    ] {
        if !(v.is_finite() && (0.0..=1000.0).contains(&v)) {
            anyhow::bail!("{flag}: give 0 … 1000, got {v}");
        }
        if v != 0.0 && !args.online && args.online_suite.is_none() {
            anyhow::bail!("{flag} goes with --online or --online-suite");
        }
    }
    if let Some(dir) = &args.mbm {
        return mbm(&args, dir);
    }
    if let Some(n) = args.online_suite {
        return online_suite(&args, n);
    }
    if args.robot.is_some() && args.random_arm.is_none() {
        anyhow::bail!("--robot goes with --random-arm, --online-suite or --mbm");
    }

    let planners: Vec<PlannerKind> = if !args.planners.is_empty() {
        args.planners
            .iter()
            .map(|p| p.parse::<PlannerKind>())
            .collect::<Result<_, _>>()?
    } else if args.online {
        vec![PlannerKind::SdsFcDwa]
    } else if args.random_arm.is_some() {
        vec![
            PlannerKind::SdsFcDwa,
            PlannerKind::Sds,
            PlannerKind::FcDwa,
            PlannerKind::RrtStar,
        ]
    } else if args.table1 {
        let mut p = PlannerKind::TABLE1.to_vec();
        p.push(PlannerKind::FcDwa);
        p
    } else {
        PlannerKind::TABLE4.to_vec()
    };
    if !(0.0..=1.0).contains(&args.moving_share) {
        anyhow::bail!(
            "--moving-share must be between 0 and 1, got {}",
            args.moving_share
        );
    }
    let random = args.random.map(|count| RandomSuite {
        count,
        seed: args.seed,
        obstacles: args.density,
        moving_share: args.moving_share,
    });
    if let Some(r) = &random {
        if r.count == 0 || r.count > MAX_RANDOM_SCENES {
            anyhow::bail!(
                "--random must be between 1 and {MAX_RANDOM_SCENES}, got {}",
                r.count
            );
        }
        if r.obstacles > 200 {
            anyhow::bail!(
                "--density must be at most 200 spheres per scene, got {}",
                r.obstacles
            );
        }
    }
    let random_arm = args
        .random_arm
        .map(|count| bench::random_arm::RandomArmSuite {
            count,
            seed: args.seed,
            moving_share: args.moving_share,
        });
    if let Some(r) = &random_arm
        && (r.count == 0 || r.count > MAX_RANDOM_SCENES)
    {
        anyhow::bail!(
            "--random-arm must be between 1 and {MAX_RANDOM_SCENES}, got {}",
            r.count
        );
    }
    let scenarios: Vec<Scenario> = match (&random, &random_arm) {
        (Some(suite), _) => bench::random::generate(suite),
        (None, Some(suite)) => match &args.robot {
            Some(path) => {
                let robot = armplan::robot::Robot::load_with(path, &args.robots.options())?;
                for w in &robot.warnings {
                    eprintln!("warning: {}: {w}", path.display());
                }
                bench::random_arm::generate_for(suite, &std::sync::Arc::new(robot))
            }
            None => bench::random_arm::generate(suite)?,
        },
        (None, None) => {
            let names = if !args.scenarios.is_empty() {
                args.scenarios.clone()
            } else if args.table1 {
                vec!["dense-static".to_owned()]
            } else {
                vec!["dense-static".to_owned(), "paper-dynamic".to_owned()]
            };
            names
                .iter()
                .map(|n| Scenario::resolve_with(n, &args.robots.options()))
                .collect::<Result<_, _>>()?
        }
    };
    let scenarios: Vec<Scenario> = match &args.params {
        None => scenarios,
        Some(path) => {
            let file = path.display().to_string();
            let text =
                std::fs::read_to_string(path).with_context(|| format!("{file}: cannot read"))?;
            let overrides = armplan::scenario::Overrides::parse(&file, &text)?;
            scenarios
                .iter()
                .map(|s| {
                    overrides
                        .apply(s)
                        .map_err(|e| anyhow::anyhow!("{file}: `{}`: {}", e.field(), e.reason))
                })
                .collect::<Result<_>>()?
        }
    };
    let jobs = bench::jobs(&scenarios, &planners, args.seeds);
    let bar = indicatif::ProgressBar::new(jobs.len() as u64);
    if std::io::stderr().is_terminal() {
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} runs, {elapsed} ({eta} left)",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
    } else {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let started = std::time::Instant::now();
    let runs = bench::run_all(&scenarios, &jobs, &|| bar.inc(1));
    bar.finish_and_clear();
    let wall = started.elapsed();
    let samples: Vec<Sample> = runs.iter().map(Sample::of).collect();

    let arm_report = random_arm
        .as_ref()
        .map(|_| bench::random_arm::report(&scenarios, &jobs, &runs, &planners));
    let online = if args.online {
        Some(bench::online::compare(
            &scenarios,
            &jobs,
            &runs,
            &sim_options(&args),
        ))
    } else {
        None
    };
    let random_group = random
        .map(|r| format!("random ({} scenes, seed {})", r.count, r.seed))
        .or(random_arm.map(|r| format!("random arm ({} requests, seed {})", r.count, r.seed)));
    let group_of = |name: &str| match &random_group {
        Some(g) => g.clone(),
        None => name.to_owned(),
    };
    let table1 = args.table1;
    let table_of = |group: &str| match group {
        "dense-static" if table1 => Some(PaperTable::Table1),
        "dense-static" => Some(PaperTable::Table4),
        "paper-dynamic" => Some(PaperTable::Dynamic),
        _ => None,
    };
    let rows = bench::summarise(&samples, &planners, &group_of, &table_of);
    if let Some(dir) = &args.plot {
        let files = armplan::export::plot::write_bench_plots(dir, &rows)?;
        eprintln!("plots: {} files in {}", files.len(), dir.display());
    }
    let on_dense_static = scenarios.iter().any(|s| s.name == "dense-static") && random.is_none();
    let claims = match (on_dense_static, table1) {
        (true, false) => bench::claims(&rows, "dense-static"),
        (true, true) => bench::table1_claims(&rows, "dense-static"),
        (false, _) => Vec::new(),
    };
    let unsolved: Vec<&str> = scenarios
        .iter()
        .filter(|s| !samples.iter().any(|x| x.scenario == s.name && x.success))
        .map(|s| s.name.as_str())
        .collect();

    let command = std::iter::once("armplan".to_owned())
        .chain(std::env::args().skip(1))
        .collect::<Vec<_>>()
        .join(" ");
    let provenance = bench::provenance::Provenance::here(command);
    let text = match args.format {
        Format::Csv => bench::csv(&rows),
        Format::Json => {
            serde_json::to_string_pretty(&serde_json::json!({
                "provenance": provenance,
                "planners": planners.iter().map(|p| p.name()).collect::<Vec<_>>(),
                "scenarios": scenarios.iter().map(|s| s.name.as_str()).collect::<Vec<_>>(),
                "seeds": args.seeds,
                "runs": samples.len(),
                "wall_time_s": wall.as_secs_f64(),
                "rows": rows,
                "claims": claims,
                "unsolved_scenarios": unsolved,
                "arm_report": arm_report,
                "online": online,
                "samples": samples,
            }))? + "\n"
        }
        Format::Md => {
            let mut s = format!(
                "# armplan bench\n\n{}\n{} runs ({} scenarios × {} planners, {} seeds for RRT/RRT*) in {:.1} s.\n\
                 Median (p90): iterations, path length and min clearance over successful runs, plan time over all.\n\
                 Paper columns: Table 4 and Table 1 were measured on the paper's own §4.1/§3.3 scene, which it does not give; \
                 `dense-static` is ours in that spirit (design §7), so they are a reference, not a target.\n\n",
                provenance.markdown(),
                samples.len(),
                scenarios.len(),
                planners.len(),
                args.seeds,
                wall.as_secs_f64()
            );
            s += &bench::markdown(&rows);
            if !claims.is_empty() {
                s += &format!(
                    "\n## The paper's claims on dense-static ({}, medians)\n\n",
                    if table1 {
                        "§3.3, Table 1"
                    } else {
                        "§4.1, Table 4"
                    }
                );
                s += &bench::claims_markdown(&claims);
            }
            if let (Some(rows), Some(suite)) = (&arm_report, &random_arm) {
                s += "\n";
                let robot = scenarios
                    .first()
                    .and_then(|s| s.request.robot.as_ref())
                    .map_or("?", |r| r.name.as_str());
                s += &bench::random_arm::markdown(rows, suite, robot);
            }
            if let Some(row) = &online {
                s += &bench::online::markdown(row);
            }
            if random.is_some() || random_arm.is_some() {
                s += &format!(
                    "\n{} of {} scenes were solved by no planner{}\n",
                    unsolved.len(),
                    scenarios.len(),
                    if unsolved.is_empty() {
                        ".".to_owned()
                    } else {
                        format!(": {}", unsolved.join(", "))
                    }
                );
            }
            s
        }
    };
    match &args.out {
        Some(path) => std::fs::write(path, &text)
            .with_context(|| format!("cannot write {}", path.display()))?,
        None => print!("{text}"),
    }
    Ok(ExitCode::SUCCESS)
}

/// The report's format.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Format {
    Md,
    Csv,
    Json,
}

/// Largest random suite (a guard against typos that would run for hours).
const MAX_RANDOM_SCENES: usize = 100_000;

/// `armplan bench --mbm DIR`: every problem under DIR, one at a time (module docs of
/// `armplan::bench::mbm`).
/// The simulated sessions' options from the arguments (--online, --online-suite).
fn sim_options(args: &BenchArgs) -> armplan::online::simulate::SimOptions {
    let defaults = armplan::online::simulate::SimOptions::default();
    armplan::online::simulate::SimOptions {
        noise_m: args.noise_mm * 1e-3,
        latency_s: args.latency_ms * 1e-3,
        seed: args.seed,
        session: armplan::online::SessionOptions {
            replan_budget_ms: args.replan_budget_ms,
            ..defaults.session
        },
        ..defaults
    }
}

/// `armplan bench --online-suite N`: the cases run and reported by kind; fails (exit code)
/// when a run touched an obstacle it could have avoided or commanded a joint past a limit.
fn online_suite(args: &BenchArgs, n: u64) -> Result<ExitCode> {
    use armplan::bench::online_suite::{self, OnlineSuite};
    let robot = match &args.robot {
        Some(urdf) => armplan::robot::Robot::load_with(urdf, &args.robots.options())
            .map_err(|e| anyhow::anyhow!("{e}"))?,
        None => armplan::robot::Robot::bundled().map_err(|e| anyhow::anyhow!("{e}"))?,
    };
    let robot = std::sync::Arc::new(robot);
    let suite = OnlineSuite {
        count: n as usize,
        seed: args.seed,
    };
    let options = sim_options(args);
    let started = std::time::Instant::now();
    let cases = online_suite::cases(&suite, &robot);
    let rows = online_suite::run(&cases, &options);
    let text = match args.format {
        Format::Json => serde_json::to_string_pretty(&rows)? + "\n",
        _ => format!(
            "# armplan bench --online-suite\n\n{}\n{} cases in {:.1} s.\n\n{}",
            armplan::bench::provenance::Provenance::here(
                std::env::args().collect::<Vec<_>>().join(" ")
            )
            .markdown(),
            cases.len(),
            started.elapsed().as_secs_f64(),
            online_suite::markdown(&rows, &suite, &robot.name, &options)
        ),
    };
    match &args.out {
        Some(path) => std::fs::write(path, &text)
            .with_context(|| format!("cannot write {}", path.display()))?,
        None => print!("{text}"),
    }
    let all = rows.last();
    let failed = all.is_some_and(|r| r.contacts > r.unavoidable_contacts || r.runs_past_limits > 0);
    Ok(if failed {
        ExitCode::from(super::EXIT_FAILED)
    } else {
        ExitCode::SUCCESS
    })
}

fn mbm(args: &BenchArgs, dir: &std::path::Path) -> Result<ExitCode> {
    use armplan::bench::mbm;
    let urdf = args.robot.as_ref().context("--mbm needs --robot")?;
    let planner = match args.planners.as_slice() {
        [] => None,
        [one] => Some(one.parse::<PlannerKind>()?),
        _ => anyhow::bail!("--mbm runs one planner (--planners P)"),
    };
    let robot = std::sync::Arc::new(
        armplan::robot::Robot::load_with(urdf, &args.robots.options())
            .map_err(|e| anyhow::anyhow!("{e}"))?,
    );
    let mut problems = mbm::problems(dir).map_err(|e| anyhow::anyhow!(e))?;
    if let Some(n) = args.per_family {
        let mut kept: Vec<(String, std::path::PathBuf, std::path::PathBuf)> = Vec::new();
        for p in problems {
            if kept.iter().filter(|k| k.0 == p.0).count() < n {
                kept.push(p);
            }
        }
        problems = kept;
    }
    let started = std::time::Instant::now();
    let mut runs = Vec::with_capacity(problems.len());
    for (family, scene, request) in &problems {
        let run = mbm::run_problem(&robot, family, scene, request, planner, args.seed);
        if run.oracle.is_some_and(|o| o.colliding()) {
            eprintln!(
                "COLLIDING SUCCESS: {family}/{} (oracle: obstacles {:.2} mm, self {:.2} mm)",
                run.name,
                run.oracle.map_or(0.0, |o| o.obstacle_m * 1e3),
                run.oracle.map_or(0.0, |o| o.self_m * 1e3)
            );
        }
        runs.push(run);
    }
    let mut text = format!(
        "# armplan bench --mbm\n\n{}\nRobot `{}` · {} problems in {:.1} s, one at a time. Plan time: planning and simplification (one figure). Every returned motion checked by the independent oracle every {} rad of joint motion.\n\n",
        armplan::bench::provenance::Provenance::here(
            std::env::args().collect::<Vec<_>>().join(" ")
        )
        .markdown(),
        robot.name,
        runs.len(),
        started.elapsed().as_secs_f64(),
        mbm::ORACLE_STEP_RAD
    );
    text.push_str(&mbm::report(&runs));
    match &args.out {
        Some(path) => std::fs::write(path, &text)
            .with_context(|| format!("cannot write {}", path.display()))?,
        None => print!("{text}"),
    }
    let colliding = runs.iter().any(|r| r.oracle.is_some_and(|o| o.colliding()));
    Ok(if colliding {
        ExitCode::from(super::EXIT_FAILED)
    } else {
        ExitCode::SUCCESS
    })
}
