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
    about = "Collision-free, dynamically re-planned motion for 6-DOF arms (SDS + FC-DWA)"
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
    },
    /// List the bundled scenarios.
    Scenarios,
    /// Run scenarios (default: every bundled one) and check their `[expect]` tables.
    Check {
        /// Scenario files or bundled names.
        scenarios: Vec<String>,
        /// Seed for planners that sample.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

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

fn execute(command: Command) -> Result<ExitCode> {
    match command {
        Command::Run {
            scenario,
            planner,
            seed,
            json,
            time_budget_ms,
        } => {
            let scenario = Scenario::resolve(&scenario)?;
            let planner = match planner {
                Some(name) => name.parse::<PlannerKind>()?,
                None => scenario.planner,
            };
            let budget = time_budget_ms.map(Duration::from_millis);
            let run = runner::run(&scenario, planner, PlanContext::new(seed, budget));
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
            Ok(if run.result.is_ok() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(EXIT_FAILED)
            })
        }
        Command::Scenarios => {
            for (name, _) in BUNDLED {
                let s = Scenario::resolve(name)?;
                println!("{name:<20} {:<3} {}", s.units.symbol(), s.description);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Check { scenarios, seed } => {
            let scenarios = if scenarios.is_empty() {
                Scenario::all_bundled()?
            } else {
                scenarios
                    .iter()
                    .map(|s| Scenario::resolve(s))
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
