//! Issue 13's deadline benchmark: how far past their `time_budget_ms` hard requests are
//! answered. A real server (in process, on an ephemeral port, the default configuration with
//! two planning slots) gets requests with 256 spheres (a third of them moving) around the §5
//! arm scene, for four planners and budgets of 5, 20 and 100 ms, from two clients at once;
//! the latency is measured at the client from sending the request to reading the whole answer
//! (200 or TIMED_OUT or any other). Prints, per budget, the overrun distribution (p50, p90,
//! p99, max, in ms past the budget) and how many runs overran by more than max(10 %, 5 ms).
//!
//! `cargo bench --bench deadline` (about a minute; `ARMPLAN_DEADLINE_RUNS` runs per budget and
//! planner, default 20).

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{Value, json};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

use armplan::serve::{AppState, ServeConfig};

/// Points along the arm's chain (mm) at the IK configurations of the start and the goal (tool
/// down), 10 per link: no sphere is placed near them, so the requests are valid.
fn arm_points(start: [f64; 3], goal: [f64; 3]) -> Vec<[f64; 3]> {
    use armplan::robot::Robot;
    use nalgebra::{Isometry3, Translation3};
    let robot = Robot::bundled().expect("bundled robot");
    let home = robot.home();
    let down = robot.tcp_pose(&home).rotation;
    let mut out = Vec::new();
    for p in [start, goal] {
        let target = Isometry3::from_parts(
            Translation3::new(p[0] * 1e-3, p[1] * 1e-3, p[2] * 1e-3),
            down,
        );
        let q = robot
            .solve_ik(&target, &home, &Default::default())
            .map_or(home, |s| s.q);
        let mut frames = vec![Isometry3::identity(); robot.frame_count()];
        robot.frames(&q, &mut frames);
        for w in frames.windows(2) {
            let (a, b) = (w[0].translation.vector, w[1].translation.vector);
            for k in 0..=10 {
                let x = a + (b - a) * (k as f64 / 10.0);
                out.push([x.x * 1e3, x.y * 1e3, x.z * 1e3]);
            }
        }
    }
    out
}

/// A request with 256 spheres of 8–20 mm scattered over the arm's workspace (at least 180 mm
/// from the arm at the start and the goal), a third of them shuttling at 20–200 mm/s.
fn hard_request(planner: &str, budget_ms: u64, seed: u64, arm: &[[f64; 3]]) -> Value {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (start, goal) = ([110.0, -155.0, 230.0], [405.0, 185.0, 325.0]);
    let far = |c: &[f64; 3], p: &[f64; 3], r: f64| {
        (0..3).map(|k| (c[k] - p[k]).powi(2)).sum::<f64>().sqrt() > r + 180.0
    };
    let mut obstacles = Vec::new();
    while obstacles.len() < 256 {
        let c = [
            rng.random_range(-600.0..600.0),
            rng.random_range(-600.0..600.0),
            rng.random_range(50.0..900.0),
        ];
        let r: f64 = rng.random_range(8.0..20.0);
        if !arm.iter().all(|p| far(&c, p, r)) {
            continue;
        }
        let mut o = json!({"center_mm": c, "radius_mm": r});
        if obstacles.len() % 3 == 0 {
            let to = [c[0] + rng.random_range(-200.0..200.0), c[1], c[2]];
            o["motion"] = json!({"kind": "shuttle", "to_mm": to, "speed_mm_s": rng.random_range(20.0..200.0)});
        }
        obstacles.push(o);
    }
    json!({
        "start": {"tcp_mm": start}, "goal_mm": goal, "planner": planner,
        "obstacles": obstacles, "time_budget_ms": budget_ms, "seed": seed
    })
}

/// Sends `body` on a fresh connection; the status and the problem's code (`OK` for a 200).
async fn post(addr: SocketAddr, body: &str) -> String {
    let Ok(mut stream) = tokio::net::TcpStream::connect(addr).await else {
        return "no connection".into();
    };
    let request = format!(
        "POST /v1/plans HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    if stream.write_all(request.as_bytes()).await.is_err() {
        return "write failed".into();
    }
    let mut out = Vec::new();
    let _ = stream.read_to_end(&mut out).await;
    let text = String::from_utf8_lossy(&out);
    let status = text.get(9..12).unwrap_or("???").to_owned();
    let field = |name: &str| {
        text.split_once(&format!("\"{name}\":\""))
            .map(|(_, rest)| rest.split('"').next().unwrap_or("").to_owned())
    };
    match (field("code"), field("stage")) {
        (Some(code), Some(stage)) => format!("{status} {code} ({stage})"),
        (Some(code), None) => format!("{status} {code}"),
        _ => status,
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    let runs: u64 = std::env::var("ARMPLAN_DEADLINE_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("runtime");
    runtime.block_on(async {
        let state = Arc::new(
            AppState::new(
                ServeConfig {
                    concurrency: 2,
                    ..ServeConfig::default()
                },
                Vec::new(),
            )
            .expect("state"),
        );
        let (tx, rx) = tokio::sync::oneshot::channel();
        tokio::spawn(armplan::serve::serve(
            "127.0.0.1:0".parse().expect("addr"),
            state,
            move |addr| {
                let _ = tx.send(addr);
            },
        ));
        let addr = rx.await.expect("bound");
        let arm = arm_points([110.0, -155.0, 230.0], [405.0, 185.0, 325.0]);
        println!("deadline overruns of hard requests (256 spheres, a third moving), {runs} runs per planner and budget, 2 clients:");
        for budget_ms in [5u64, 20, 100] {
            let mut overruns = Vec::new();
            let mut statuses = std::collections::BTreeMap::new();
            let mut worst = Vec::new();
            for planner in ["sds-fcdwa", "sds", "fcdwa", "rrt-star"] {
                let before = overruns.len();
                let bodies: Vec<String> = (0..runs)
                    .map(|seed| hard_request(planner, budget_ms, seed, &arm).to_string())
                    .collect();
                for pair in bodies.chunks(2) {
                    let tasks: Vec<_> = pair
                        .iter()
                        .map(|b| {
                            let b = b.clone();
                            tokio::spawn(async move {
                                let started = Instant::now();
                                let status = post(addr, &b).await;
                                (status, started.elapsed())
                            })
                        })
                        .collect();
                    for t in tasks {
                        if let Ok((status, took)) = t.await {
                            *statuses.entry(status).or_insert(0) += 1;
                            overruns.push(took.as_secs_f64() * 1e3 - budget_ms as f64);
                        }
                    }
                }
                let most = overruns[before..].iter().copied().fold(f64::NEG_INFINITY, f64::max);
                worst.push(format!("{planner} {most:+.1}"));
            }
            overruns.sort_by(f64::total_cmp);
            let allowed = (0.1 * budget_ms as f64).max(5.0);
            let over = overruns.iter().filter(|o| **o > allowed).count();
            println!(
                "budget {budget_ms:>3} ms: overrun p50 {:+.1} ms, p90 {:+.1} ms, p99 {:+.1} ms, max {:+.1} ms; {over}/{} over max(10 %, 5 ms) = {allowed:.0} ms; statuses {statuses:?}",
                percentile(&overruns, 0.5),
                percentile(&overruns, 0.9),
                percentile(&overruns, 0.99),
                overruns.last().copied().unwrap_or(0.0),
                overruns.len(),
            );
            println!("    worst by planner (ms): {}", worst.join(", "));
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    });
}
