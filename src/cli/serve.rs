//! `armplan serve`: the HTTP motion service's flags, logging and runtime.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};

use super::{REPLAN_BUDGET_MS, RobotArgs};

/// `armplan serve`'s arguments.
#[derive(clap::Args)]
pub struct ServeArgs {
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

pub fn serve(args: ServeArgs) -> Result<ExitCode> {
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

/// How the log lines on stderr are written.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum LogFormat {
    Text,
    Json,
}
