//! How much memory sessions at their caps take, against what each reserves
//! (`armplan::serve::sessions::session_bytes`): N sessions of the bundled arm, each stepped
//! until it holds MAX_EXECUTED_POINTS commands, the resident set measured before and after.
//!
//! `cargo run --release --example session_memory -- [N]` (default 256; minutes).
use std::sync::Arc;

fn rss_bytes() -> usize {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|kb| kb.parse::<usize>().ok())
        .map_or(0, |kb| kb * 1024)
}

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(256);
    let robot = Arc::new(armplan::robot::Robot::bundled().expect("bundled arm"));
    let scenario = armplan::scenario::Scenario::bundled("arm-paper")
        .expect("bundled")
        .expect("valid");
    let before = rss_bytes();
    let mut sessions = Vec::new();
    let points = armplan::online::MAX_EXECUTED_POINTS;
    for i in 0..n {
        let mut s = armplan::online::Session::new(
            Arc::clone(&robot),
            &scenario.request.problem,
            &scenario.request.arm,
            armplan::online::SessionOptions::default(),
        )
        .expect("session");
        for k in 0..points - 1 {
            let input = armplan::online::StepInput {
                t_s: (k + 1) as f64 * 1e-6,
                joints_rad: None,
                observed: Vec::new(),
                goal: None,
            };
            let _ = s.step(&input);
        }
        sessions.push(s);
        if (i + 1) % 32 == 0 {
            eprintln!(
                "{} sessions: {:.0} MiB",
                i + 1,
                (rss_bytes() - before) as f64 / (1 << 20) as f64
            );
        }
    }
    let used = rss_bytes().saturating_sub(before);
    let reserved = n * armplan::serve::sessions::session_bytes(
        scenario.request.problem.scene.obstacles.len(),
        points,
    );
    println!(
        "{n} sessions at {points} commands: resident {:.0} MiB ({:.1} MiB each), reserved {:.0} MiB ({:.1} MiB each); default --session-bytes {:.0} MiB",
        used as f64 / (1 << 20) as f64,
        used as f64 / n as f64 / (1 << 20) as f64,
        reserved as f64 / (1 << 20) as f64,
        reserved as f64 / n as f64 / (1 << 20) as f64,
        armplan::serve::ServeConfig::default().session_bytes as f64 / (1 << 20) as f64
    );
}
