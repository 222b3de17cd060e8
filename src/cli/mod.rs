//! `armplan`'s subcommands: one module per command, each owning its clap arguments; this
//! module holds what they share (robot loading, exit codes, output formats) and the dispatch.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};

mod bench;
mod run;
mod serve;
mod simulate;

#[derive(Parser)]
#[command(
    name = "armplan",
    version,
    about = "Collision-free, dynamically re-planned motion for 6- and 7-joint arms (SDS + FC-DWA)"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
    /// Plan one scenario and print a summary (and a JSON report with --json).
    Run(run::RunArgs),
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
    Simulate(simulate::SimulateArgs),
    /// List the bundled scenarios.
    Scenarios,
    /// Serve the HTTP motion service (POST /v1/plans, GET /openapi.json, ...).
    Serve(serve::ServeArgs),
    /// Compare planners over scenarios × seeds (the paper's Tables 1 and 4), or over a seeded
    /// random suite.
    Bench(bench::BenchArgs),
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
pub struct RobotArgs {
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

/// The re-plan budget flags' default (ms).
const REPLAN_BUDGET_MS: u64 = armplan::online::DEFAULT_REPLAN_BUDGET_MS;

/// Exit code for input errors (bad file, unknown planner): like clap's usage errors.
pub const EXIT_INPUT: u8 = 2;
/// Exit code when planning failed or an expectation was missed.
const EXIT_FAILED: u8 = 1;

/// Runs one subcommand; `Err` is an input error (exit 2, the message on stderr).
pub fn execute(command: Command) -> Result<ExitCode> {
    match command {
        Command::Serve(args) => serve::serve(args),
        Command::Run(args) => run::run(args),
        Command::Simulate(args) => simulate::simulate(args),
        Command::Scenarios => run::scenarios(),
        Command::Bench(args) => bench::bench(args),
        Command::Robot { path, robots } => run::robot(&path, &robots),
        Command::Check {
            scenarios,
            seed,
            robots,
        } => run::check(&scenarios, seed, &robots),
    }
}
