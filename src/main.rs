//! `armplan` command line: glue between clap and the library.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

use armplan::export::json::Report;
use armplan::plan::{PlanContext, PlannerKind};
use armplan::scenario::runner::{self, Run};
use armplan::scenario::{BUNDLED, Scenario};

#[derive(Parser)]
#[command(
    name = "armplan",
    version,
    about = "Collision-free, dynamically re-planned motion for 6- and 7-joint arms (SDS + FC-DWA)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Plan one scenario and print a summary (and a JSON report with --json).
    Run {
        /// Scenario file, or the name of a bundled scenario (see `armplan scenarios`).
        scenario: String,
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
    },
    /// Load a robot file (URDF and its side file) and describe it: chain, joints and limits,
    /// collision geometry per link, self-collision matrix, warnings. Exit 2 if it cannot be
    /// loaded, with the reason.
    Robot {
        /// The URDF.
        path: PathBuf,
        #[command(flatten)]
        robots: RobotArgs,
    },
    /// Run an online session against an arm scenario in closed loop: the obstacles with
    /// `known = false` (all moving ones with --hidden) are only observed each period, with
    /// noise and latency; report success, the least true whole-arm clearance, duration, holds
    /// and re-plans (and JSON, CSV, plots as `run` does).
    Simulate(SimulateArgs),
    /// List the bundled scenarios.
    Scenarios,
    /// Serve the HTTP motion service (POST /v1/plans, GET /openapi.json, ...).
    Serve(ServeArgs),
    /// Compare planners over scenarios × seeds (the paper's Tables 1 and 4), or over a seeded
    /// random suite.
    Bench(BenchArgs),
    /// Run scenarios (default: every bundled one) and check their `[expect]` tables.
    Check {
        /// Scenario files or bundled names.
        scenarios: Vec<String>,
        /// Seed for planners that sample.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[command(flatten)]
        robots: RobotArgs,
    },
}

/// How robot files (`--robot`, a scenario's `robot = "path"`) are loaded.
#[derive(clap::Args, Clone, Default)]
struct RobotArgs {
    /// Where `package://NAME/...` mesh URIs are looked up (DIR/NAME/..., repeatable; then
    /// ROS_PACKAGE_PATH, then the URDF's directory and its parents).
    #[arg(long = "package-path", value_name = "DIR")]
    package_path: Vec<PathBuf>,
    /// Load a robot whose collision geometry cannot all be loaded, with a warning (shown in
    /// GET /v1/robots/{id} and every plan) instead of refusing it. That geometry is NOT checked.
    #[arg(long)]
    allow_missing_geometry: bool,
    /// An SRDF whose `disable_collisions` is the allowed self-collision matrix (default: the
    /// side file's `[collision] srdf`, else computed by sampling).
    #[arg(long, value_name = "PATH")]
    srdf: Option<PathBuf>,
}

impl RobotArgs {
    fn options(&self) -> armplan::robot::LoadOptions {
        armplan::robot::LoadOptions {
            allow_missing_geometry: self.allow_missing_geometry,
            srdf: self.srdf.clone(),
            ..armplan::robot::LoadOptions::with_package_paths(self.package_path.clone())
        }
    }
}

#[derive(clap::Args)]
struct ServeArgs {
    #[command(flatten)]
    robots: RobotArgs,
    /// Address to listen on (port 0: any free port).
    #[arg(long, default_value = "127.0.0.1:8080")]
    addr: std::net::SocketAddr,
    /// More robots to serve (URDF, with its optional `<stem>.toml` side file); the id is the
    /// file stem. The bundled arm is always there (`melfa-rv4fl`).
    #[arg(long, value_name = "PATH")]
    robot: Vec<PathBuf>,
    /// Plans running at once (default: the number of cores).
    #[arg(long)]
    concurrency: Option<usize>,
    /// Plans waiting for a slot before requests are refused with 503.
    #[arg(long, default_value_t = 64)]
    queue: usize,
    /// Most obstacles in one request.
    #[arg(long, default_value_t = 256)]
    max_obstacles: usize,
    /// Default and largest time budget of a plan (ms).
    #[arg(long, default_value_t = 2000)]
    default_time_budget_ms: u64,
    #[arg(long, default_value_t = 30_000)]
    max_time_budget_ms: u64,
    /// Largest request body (bytes).
    #[arg(long, default_value_t = 262_144)]
    max_body_bytes: usize,
    /// Plans kept for GET /v1/plans/{id}.
    #[arg(long, default_value_t = 256)]
    store: usize,
    /// Most bytes of plans (JSON text and joint trajectories) kept for GET /v1/plans/{id} (the
    /// oldest evicted).
    #[arg(long, default_value_t = 256 << 20)]
    store_bytes: usize,
    /// Largest plan response in bytes (JSON + CSV); a larger plan is answered RESPONSE_TOO_LARGE.
    #[arg(long, default_value_t = 32 << 20)]
    max_response_bytes: usize,
    /// Log format on stderr: human-readable text, or one JSON object per line.
    #[arg(long, value_enum, default_value_t = LogFormat::Text)]
    log_format: LogFormat,
    /// Most open connections; a new one beyond them is answered 503 and closed.
    #[arg(long, default_value_t = 512, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    max_connections: u32,
    /// Seconds a request head may take to arrive (also the idle keep-alive timeout).
    #[arg(long, default_value_t = 10.0, value_parser = positive_seconds)]
    header_timeout_s: f64,
    /// Seconds a request body may take to arrive (408 after it).
    #[arg(long, default_value_t = 30.0, value_parser = positive_seconds)]
    body_timeout_s: f64,
    /// Most online sessions open at once (503 beyond).
    #[arg(long, default_value_t = 256, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    max_sessions: u32,
    /// Seconds a session may go without a step before it is removed.
    #[arg(long, default_value_t = 60.0, value_parser = positive_seconds)]
    session_idle_s: f64,
    /// Most bytes all online sessions may hold: each reserves what it may grow to when it is
    /// created (503 beyond). Default: 256 sessions of the bundled arm at their caps.
    #[arg(long, default_value_t = armplan::serve::ServeConfig::default().session_bytes, value_parser = clap::value_parser!(usize))]
    session_bytes: usize,
    /// Total rate at which large response bodies (stored plans, CSV, session state) are sent,
    /// shared by every client downloading one, MiB/s (1 to 1048576).
    #[arg(long, default_value_t = 128.0, value_parser = bulk_rate)]
    bulk_mib_per_s: f64,
    /// Wall-clock budget of a session step's re-plans when steps make them (no planner
    /// thread) (ms).
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u64).range(1..=5_000))]
    step_deadline_ms: u64,
    /// Wall-clock budget of a session's re-plans made between its steps by the planner thread
    /// (ms; a session request's `replan_budget_ms` overrides it, up to 1000).
    #[arg(long, default_value_t = REPLAN_BUDGET_MS, value_parser = clap::value_parser!(u64).range(1..=5_000))]
    replan_budget_ms: u64,
    /// Leave the async workers free to move between CPUs. By default, when the server may
    /// run on as many CPUs as it has workers, each is kept on its own: steps run on them,
    /// and two stacked on one CPU queue steps behind each other
    /// (`armplan::serve::runtime`).
    #[arg(long)]
    no_pin_workers: bool,
}

/// The re-plan budget flags' default (ms).
const REPLAN_BUDGET_MS: u64 = armplan::online::DEFAULT_REPLAN_BUDGET_MS;

/// A timeout in seconds: finite, above 0 and at most a day.
fn positive_seconds(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .parse()
        .map_err(|e| format!("`{s}` is not a number: {e}"))?;
    if v.is_finite() && v > 0.0 && v <= 86_400.0 {
        Ok(v)
    } else {
        Err(format!("{v} s: give a time above 0 and at most 86400 s"))
    }
}

/// The bulk lane's rate in MiB/s: within [`armplan::serve::bulk::RATE_RANGE_MIB_PER_S`].
fn bulk_rate(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .parse()
        .map_err(|e| format!("`{s}` is not a number: {e}"))?;
    let range = armplan::serve::bulk::RATE_RANGE_MIB_PER_S;
    if range.contains(&v) {
        Ok(v)
    } else {
        Err(format!(
            "{v} MiB/s: give a rate from {} to {} MiB/s",
            range.start(),
            range.end()
        ))
    }
}

#[derive(clap::Args)]
struct BenchArgs {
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
    /// With --online: observation noise, standard deviation per axis (mm).
    #[arg(long, default_value_t = 0.0, value_name = "MM", requires = "online")]
    noise_mm: f64,
    /// With --online: age of each observation (ms).
    #[arg(long, default_value_t = 0.0, value_name = "MS", requires = "online")]
    latency_ms: f64,
    /// With --online: each re-plan's wall-clock budget (ms; the server's --replan-budget-ms).
    #[arg(long, default_value_t = REPLAN_BUDGET_MS, value_name = "MS", requires = "online",
          value_parser = clap::value_parser!(u64).range(1..=5_000))]
    replan_budget_ms: u64,
    /// With --random-arm: the robot the requests are for, a URDF (with its optional
    /// `<stem>.toml` side file; meshes found by --package-path) instead of the bundled arm.
    #[arg(long, value_name = "URDF", requires = "random_arm")]
    robot: Option<PathBuf>,
    /// Write bar charts into DIR: path_length.svg, min_clearance.svg, iterations.svg.
    #[arg(long, value_name = "DIR")]
    plot: Option<PathBuf>,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum LogFormat {
    Text,
    Json,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Format {
    Md,
    Csv,
    Json,
}

/// Largest random suite (a guard against typos that would run for hours).
const MAX_RANDOM_SCENES: usize = 100_000;

/// Exit code for input errors (bad file, unknown planner): like clap's usage errors.
const EXIT_INPUT: u8 = 2;
/// Exit code when planning failed or an expectation was missed.
const EXIT_FAILED: u8 = 1;

fn main() -> ExitCode {
    let cli = Cli::parse();
    match execute(cli.command) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("armplan: error: {e:#}");
            ExitCode::from(EXIT_INPUT)
        }
    }
}

fn serve(args: ServeArgs) -> Result<ExitCode> {
    use armplan::serve::{AppState, ServeConfig};
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let logs = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    match args.log_format {
        LogFormat::Text => logs
            .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
            .init(),
        // One JSON object per line: the request log's fields (request_id, method, path,
        // status, ms) as keys.
        LogFormat::Json => logs.json().flatten_event(true).init(),
    }
    let mut extra = Vec::new();
    let options = args.robots.options();
    for path in &args.robot {
        let robot = armplan::robot::Robot::load_with(path, &options)?;
        for w in &robot.warnings {
            tracing::warn!(robot = %path.display(), "{w}");
        }
        let id = path
            .file_stem()
            .and_then(|s| s.to_str())
            .context("a robot path needs a file name")?
            .to_owned();
        extra.push((id, robot));
    }
    let defaults = ServeConfig::default();
    let config = ServeConfig {
        concurrency: args.concurrency.unwrap_or(defaults.concurrency).max(1),
        queue: args.queue,
        max_obstacles: args.max_obstacles,
        default_time_budget_ms: args.default_time_budget_ms.min(args.max_time_budget_ms),
        max_time_budget_ms: args.max_time_budget_ms,
        max_body_bytes: args.max_body_bytes,
        store_capacity: args.store,
        store_bytes: args.store_bytes,
        max_response_bytes: args.max_response_bytes,
        max_connections: args.max_connections as usize,
        header_timeout_s: args.header_timeout_s,
        body_timeout_s: args.body_timeout_s,
        max_sessions: args.max_sessions as usize,
        session_idle_s: args.session_idle_s,
        session_bytes: args.session_bytes,
        bulk_mib_per_s: args.bulk_mib_per_s,
        step_deadline_ms: args.step_deadline_ms,
        replan_budget_ms: args.replan_budget_ms,
        ..defaults
    };
    let state = std::sync::Arc::new(AppState::new(config, extra).map_err(|e| anyhow::anyhow!(e))?);
    let robots: Vec<String> = state.robots.keys().cloned().collect();
    use armplan::serve::runtime::Pinning;
    let (runtime, placement) = armplan::serve::runtime::build(if args.no_pin_workers {
        Pinning::Off
    } else {
        Pinning::Auto
    })?;
    runtime.block_on(armplan::serve::serve(args.addr, state, |addr| {
        match &placement.unpinned {
            None => tracing::info!(workers = placement.workers, cpus = ?placement.cpus, "async workers kept one per CPU"),
            Some(why) => tracing::info!(workers = placement.workers, "async workers not kept on CPUs: {why}"),
        }
        tracing::info!(%addr, robots = %robots.join(","), "armplan listening: open http://{addr}/healthz or http://{addr}/openapi.json");
    }))?;
    Ok(ExitCode::SUCCESS)
}

fn execute(command: Command) -> Result<ExitCode> {
    match command {
        Command::Serve(args) => serve(args),
        Command::Run {
            scenario,
            planner,
            seed,
            json,
            time_budget_ms,
            csv,
            sample_period,
            plot,
            robots,
        } => {
            if let Some(p) = sample_period
                && !(p.is_finite() && (1e-4..=10.0).contains(&p))
            {
                anyhow::bail!(
                    "--sample-period: {p} s is not a controller period: give 0.0001 … 10 s"
                );
            }
            let scenario = Scenario::resolve_with(&scenario, &robots.options())?;
            if let Some(r) = &scenario.robot {
                for w in &r.warnings {
                    eprintln!("warning: robot {}: {w}", r.name);
                }
            }
            if csv.is_some() && scenario.robot.is_none() {
                anyhow::bail!(
                    "--csv needs an arm scenario (with `robot = ...`); `{}` has no robot",
                    scenario.name
                );
            }
            let planner = match planner {
                Some(name) => name.parse::<PlannerKind>()?,
                None => scenario.planner,
            };
            let budget = time_budget_ms.map(Duration::from_millis);
            let mut run = runner::run(&scenario, planner, PlanContext::new(seed, budget));
            if let (Some(period), Ok(done), Some(robot)) =
                (sample_period, run.result.as_mut(), scenario.robot.as_ref())
                && let Some(arm) = done.arm.as_mut()
            {
                arm.trajectory = arm.resampled(robot, &scenario.problem.scene, period);
            }
            let to_stdout = json.as_deref() == Some("-");
            let summary = summary(&run);
            if to_stdout {
                eprint!("{summary}");
            } else {
                print!("{summary}");
            }
            if let Some(target) = json {
                let text = serde_json::to_string_pretty(&Report::new(&run))?;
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
                    scene: &scenario.problem.scene,
                    units: scenario.units,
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
        Command::Simulate(args) => simulate_command(args),
        Command::Scenarios => {
            for (name, _) in BUNDLED {
                let s = Scenario::resolve(name)?;
                println!("{name:<20} {:<3} {}", s.units.symbol(), s.description);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Bench(args) => bench(args),
        Command::Robot { path, robots } => {
            let started = std::time::Instant::now();
            let robot = armplan::robot::Robot::load_with(&path, &robots.options())?;
            print!("{}", armplan::robot::describe(&robot, started.elapsed()));
            Ok(ExitCode::SUCCESS)
        }
        Command::Check {
            scenarios,
            seed,
            robots,
        } => {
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
    }
}

fn bench(args: BenchArgs) -> Result<ExitCode> {
    use armplan::bench::{self, PaperTable, Sample, random::RandomSuite};
    use std::io::IsTerminal;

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
                        .map_err(|e| anyhow::anyhow!("{file}: `{}`: {}", e.field, e.reason))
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
        for (flag, v) in [
            ("--noise-mm", args.noise_mm),
            ("--latency-ms", args.latency_ms),
        ] {
            if !(v.is_finite() && (0.0..=1000.0).contains(&v)) {
                anyhow::bail!("{flag}: give 0 … 1000, got {v}");
            }
        }
        let defaults = armplan::online::simulate::SimOptions::default();
        let options = armplan::online::simulate::SimOptions {
            noise_m: args.noise_mm * 1e-3,
            latency_s: args.latency_ms * 1e-3,
            seed: args.seed,
            session: armplan::online::SessionOptions {
                replan_budget_ms: args.replan_budget_ms,
                ..defaults.session
            },
            ..defaults
        };
        Some(bench::online::compare(&scenarios, &jobs, &runs, &options))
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

    let text = match args.format {
        Format::Csv => bench::csv(&rows),
        Format::Json => {
            serde_json::to_string_pretty(&serde_json::json!({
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
                "# armplan bench\n\n{} runs ({} scenarios × {} planners, {} seeds for RRT/RRT*) in {:.1} s.\n\
                 Median (p90): iterations, path length and min clearance over successful runs, plan time over all.\n\
                 Paper columns: Table 4 and Table 1 were measured on the paper's own §4.1/§3.3 scene, which it does not give; \
                 `dense-static` is ours in that spirit (design §7), so they are a reference, not a target.\n\n",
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
                    .and_then(|s| s.robot.as_ref())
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

/// `armplan simulate`'s arguments.
#[derive(clap::Args)]
struct SimulateArgs {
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

fn simulate_command(a: SimulateArgs) -> Result<ExitCode> {
    use armplan::online::simulate::{self, SimOptions};
    use armplan::online::{OnlinePlanner, SessionOptions};
    let scenario = Scenario::resolve_with(&a.scenario, &a.robots.options())?;
    let Some(robot) = scenario.robot.clone() else {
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
    };
    options
        .session
        .validate()
        .map_err(|e| anyhow::anyhow!("--period-ms: {}", e.reason))?;
    let report = simulate::run(
        &robot,
        &scenario.problem,
        &scenario.hidden,
        &scenario.arm,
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
            scene: &scenario.problem.scene,
            units: scenario.units,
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
