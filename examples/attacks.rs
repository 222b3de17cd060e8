//! Issue 31's control-loop benchmark (used by `scripts/attacks.sh`; not part of CI): four
//! online sessions stepping at 50 Hz over WebSocket, measured alone and while one attack runs
//! beside them, from a second process.
//!
//! ```sh
//! attacks measure --addr A --seconds S      # the four control loops: round trip p50/p99, late steps
//! attacks attack KIND --addr A --seconds S  # one attack; prints `ready` once it is under way
//! ```
//!
//! Attacks (each what the issue found stalling the control loops, or worse):
//! - `state`: two clients fetching a 30,000-command session's state document, over and over;
//! - `csv`: the same with its `trajectory.csv`;
//! - `tracks`: two sessions stepped as fast as possible, 256 fresh obstacle ids a step, steps
//!   a microsecond apart on the client's clock;
//! - `same-session`: two clients stepping one session at once, as fast as possible;
//! - `big-plan`: two clients fetching a ~17 MB stored plan;
//! - `creations`: 32 clients creating (and deleting) sessions with 256 spheres;
//! - `slow-clients`: 1,100 connections that send half a request head, reconnecting as they are
//!   dropped; a probe also asks `/healthz` ten times a second and reports how many answers
//!   came, and how fast.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

#[path = "support/http.rs"]
mod http;

use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use tokio::io::{AsyncWriteExt, BufReader};
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::Message;

use http::exchange;

async fn connect(addr: SocketAddr) -> BufReader<TcpStream> {
    loop {
        if let Ok(s) = TcpStream::connect(addr).await {
            let _ = s.set_nodelay(true);
            return BufReader::new(s);
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// A session across the front of the arm at height `z` mm; its id and start joints.
async fn create(conn: &mut BufReader<TcpStream>, z: f64, extra: Value) -> (String, Vec<f64>) {
    let mut body = json!({"start": {"tcp_mm": [380, -250, z]}, "goal_mm": [380, 250, z]});
    if let (Value::Object(b), Value::Object(e)) = (&mut body, extra) {
        b.extend(e);
    }
    loop {
        match exchange(conn, "POST", "/v1/sessions", Some(&body.to_string())).await {
            Ok((201, text)) => {
                let v: Value = serde_json::from_slice(&text).unwrap_or_default();
                let id = v["session_id"].as_str().unwrap_or_default().to_owned();
                let q = v["joints_rad"]
                    .as_array()
                    .map(|a| a.iter().filter_map(Value::as_f64).collect())
                    .unwrap_or_default();
                return (id, q);
            }
            Ok((503, _)) => tokio::time::sleep(Duration::from_millis(100)).await,
            other => panic!("creating a session: {other:?}"),
        }
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[(((sorted.len() - 1) as f64) * p).round() as usize]
}

/// The four control loops: each session stepped at 50 Hz over its WebSocket with the joints of
/// its last command and one sphere passing the arm; the round trip of every step from its send.
async fn measure(addr: SocketAddr, seconds: f64) {
    let period = Duration::from_millis(20);
    let start = Instant::now() + Duration::from_millis(500);
    let end = start + Duration::from_secs_f64(seconds);
    let mut tasks = Vec::new();
    for i in 0..4 {
        tasks.push(tokio::spawn(async move {
            let mut conn = connect(addr).await;
            let (id, mut joints) = create(&mut conn, 220.0 + 20.0 * i as f64, json!({})).await;
            let (mut ws, _) = tokio_tungstenite::client_async(
                format!("ws://{addr}/v1/sessions/{id}/ws"),
                conn.into_inner(),
            )
            .await
            .expect("upgrade");
            let mut rtts = Vec::new();
            let mut next = start + period.mul_f64(i as f64 / 4.0);
            let mut k = 0u64;
            while next < end {
                tokio::time::sleep_until(next.into()).await;
                let t = k as f64 * 0.02;
                let x = 600.0 - 200.0 * ((t * 0.7 + i as f64).sin());
                let body = json!({"t_s": t, "joints_rad": joints, "obstacles": [
                    {"id": "ball", "center_mm": [x, 0, 700], "radius_mm": 40}
                ]});
                let sent = Instant::now();
                if ws
                    .send(Message::Text(body.to_string().into()))
                    .await
                    .is_err()
                {
                    break;
                }
                let Some(Ok(reply)) = ws.next().await else {
                    break;
                };
                rtts.push(sent.elapsed().as_secs_f64() * 1e3);
                let v: Value = serde_json::from_slice(&reply.into_data()).unwrap_or_default();
                if let Some(q) = v["joints_rad"].as_array() {
                    joints = q.iter().filter_map(Value::as_f64).collect();
                }
                k += 1;
                next += period;
                // A step that came back after the next tick: the next one goes at once.
                let now = Instant::now();
                if next < now {
                    next = now;
                }
            }
            rtts
        }));
    }
    let mut all = Vec::new();
    for t in tasks {
        all.extend(t.await.unwrap_or_default());
    }
    all.sort_by(f64::total_cmp);
    let late = all.iter().filter(|r| **r > 20.0).count();
    println!(
        "control loops: {} steps, round trip p50 {:.2} ms, p99 {:.2} ms, max {:.1} ms, {late} late (> 20 ms)",
        all.len(),
        percentile(&all, 0.5),
        percentile(&all, 0.99),
        all.last().copied().unwrap_or(f64::NAN)
    );
}

/// A session with `n` commands recorded (steps a microsecond apart); its id.
async fn long_session(addr: SocketAddr, n: usize) -> String {
    let mut conn = connect(addr).await;
    let (id, _) = create(&mut conn, 260.0, json!({})).await;
    let path = format!("/v1/sessions/{id}/step");
    for k in 0..n {
        let body = json!({"t_s": (k + 1) as f64 * 1e-6}).to_string();
        let _ = exchange(&mut conn, "POST", &path, Some(&body)).await;
    }
    id
}

/// `clients` connections GETting `path` over and over.
fn getters(addr: SocketAddr, path: String, clients: usize, done: Arc<AtomicU64>) {
    for _ in 0..clients {
        let (path, done) = (path.clone(), Arc::clone(&done));
        tokio::spawn(async move {
            let mut conn = connect(addr).await;
            loop {
                match exchange(&mut conn, "GET", &path, None).await {
                    Ok(_) => {
                        done.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(_) => conn = connect(addr).await,
                }
            }
        });
    }
}

async fn attack(addr: SocketAddr, kind: &str, seconds: f64) {
    let done = Arc::new(AtomicU64::new(0));
    match kind {
        "state" | "csv" => {
            let id = long_session(addr, 30_000).await;
            let path = if kind == "state" {
                format!("/v1/sessions/{id}?limit=10000")
            } else {
                format!("/v1/sessions/{id}/trajectory.csv")
            };
            getters(addr, path, 2, Arc::clone(&done));
        }
        "big-plan" => {
            let mut conn = connect(addr).await;
            let body = json!({
                "start": {"tcp_mm": [110, -155, 230]}, "goal_mm": [405, 185, 325],
                "planner": "sds-fcdwa", "sample_period_s": 0.00016,
                "obstacles": [{"center_mm": [530, -135, 295], "radius_mm": 30,
                    "motion": {"kind": "shuttle", "to_mm": [180, -135, 295], "speed_mm_s": 160}}]
            });
            let (status, text) = exchange(&mut conn, "POST", "/v1/plans", Some(&body.to_string()))
                .await
                .expect("plan");
            let v: Value = serde_json::from_slice(&text).unwrap_or_default();
            assert_eq!(
                status,
                200,
                "{}",
                String::from_utf8_lossy(&text[..text.len().min(300)])
            );
            eprintln!("stored plan of {:.1} MB", text.len() as f64 / 1e6);
            let id = v["plan_id"].as_str().unwrap_or_default().to_owned();
            getters(addr, format!("/v1/plans/{id}"), 2, Arc::clone(&done));
        }
        "tracks" => {
            for c in 0..2 {
                let done = Arc::clone(&done);
                tokio::spawn(async move {
                    let mut conn = connect(addr).await;
                    let (id, _) = create(&mut conn, 300.0 + 10.0 * c as f64, json!({})).await;
                    let path = format!("/v1/sessions/{id}/step");
                    for k in 0u64.. {
                        let obstacles: Vec<Value> = (0..256)
                            .map(|i| json!({"id": format!("{k}-{i}"), "center_mm": [-600 + i, 600, 1000], "radius_mm": 5}))
                            .collect();
                        let body = json!({"t_s": (k + 1) as f64 * 1e-6, "obstacles": obstacles});
                        if exchange(&mut conn, "POST", &path, Some(&body.to_string()))
                            .await
                            .is_err()
                        {
                            conn = connect(addr).await;
                        }
                        done.fetch_add(1, Ordering::Relaxed);
                    }
                });
            }
        }
        "same-session" => {
            let mut conn = connect(addr).await;
            let (id, _) = create(&mut conn, 300.0, json!({})).await;
            let clock = Arc::new(AtomicU64::new(1));
            for _ in 0..2 {
                let (id, clock, done) = (id.clone(), Arc::clone(&clock), Arc::clone(&done));
                tokio::spawn(async move {
                    let mut conn = connect(addr).await;
                    let path = format!("/v1/sessions/{id}/step");
                    loop {
                        let k = clock.fetch_add(1, Ordering::Relaxed);
                        let body = json!({"t_s": k as f64 * 1e-6}).to_string();
                        if exchange(&mut conn, "POST", &path, Some(&body))
                            .await
                            .is_err()
                        {
                            conn = connect(addr).await;
                        }
                        done.fetch_add(1, Ordering::Relaxed);
                    }
                });
            }
        }
        "creations" => {
            let spheres: Vec<Value> = (0..256)
                .map(|i| {
                    let a = i as f64 * 0.37;
                    json!({"center_mm": [900.0 * a.cos(), 900.0 * a.sin(), 100 + (i % 9) * 100], "radius_mm": 20})
                })
                .collect();
            for c in 0..32 {
                let (done, spheres) = (Arc::clone(&done), spheres.clone());
                tokio::spawn(async move {
                    let mut conn = connect(addr).await;
                    let body = json!({"start": {"tcp_mm": [380, -250, 200 + c]}, "goal_mm": [380, 250, 200 + c], "obstacles": spheres}).to_string();
                    loop {
                        match exchange(&mut conn, "POST", "/v1/sessions", Some(&body)).await {
                            Ok((201, text)) => {
                                let v: Value = serde_json::from_slice(&text).unwrap_or_default();
                                let id = v["session_id"].as_str().unwrap_or_default();
                                let _ = exchange(
                                    &mut conn,
                                    "DELETE",
                                    &format!("/v1/sessions/{id}"),
                                    None,
                                )
                                .await;
                            }
                            Ok(_) => {}
                            Err(_) => conn = connect(addr).await,
                        }
                        done.fetch_add(1, Ordering::Relaxed);
                    }
                });
            }
        }
        "slow-clients" => {
            for _ in 0..11 {
                let done = Arc::clone(&done);
                tokio::spawn(async move {
                    let mut held = std::collections::VecDeque::new();
                    loop {
                        if let Ok(mut s) = TcpStream::connect(addr).await {
                            let _ = s.write_all(b"GET /healthz HTTP/1.1\r\nHo").await;
                            held.push_back(s);
                            done.fetch_add(1, Ordering::Relaxed);
                        }
                        // 100 each held at most: the oldest, likely dropped by the server, goes.
                        if held.len() > 100 {
                            held.pop_front();
                        }
                        tokio::time::sleep(Duration::from_millis(1)).await;
                    }
                });
            }
            // The probe: /healthz ten times a second on a fresh connection each.
            tokio::spawn(async move {
                let (mut ok, mut refused, mut failed) = (0, 0, 0);
                let mut took = Vec::new();
                let end = Instant::now() + Duration::from_secs_f64((seconds - 3.0).max(1.0));
                tokio::time::sleep(Duration::from_millis(500)).await;
                while Instant::now() < end {
                    let started = Instant::now();
                    let answer = tokio::time::timeout(Duration::from_secs(2), async {
                        let mut conn = BufReader::new(TcpStream::connect(addr).await?);
                        exchange(&mut conn, "GET", "/healthz", None).await
                    })
                    .await;
                    took.push(started.elapsed().as_secs_f64() * 1e3);
                    match answer {
                        Ok(Ok((200, _))) => ok += 1,
                        Ok(Ok((503, _))) => refused += 1,
                        _ => failed += 1,
                    }
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
                took.sort_by(f64::total_cmp);
                println!(
                    "healthz probe: {ok} × 200, {refused} × 503, {failed} unanswered in 2 s; p50 {:.1} ms, p99 {:.1} ms",
                    percentile(&took, 0.5),
                    percentile(&took, 0.99)
                );
            });
        }
        other => {
            eprintln!("unknown attack `{other}`");
            std::process::exit(2);
        }
    }
    println!("ready");
    let started = Instant::now();
    tokio::time::sleep(Duration::from_secs_f64(seconds)).await;
    println!(
        "attack {kind}: {} requests in {:.1} s",
        done.load(Ordering::Relaxed),
        started.elapsed().as_secs_f64()
    );
    std::process::exit(0);
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let flag = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let addr: SocketAddr = flag("--addr")
        .unwrap_or_else(|| "127.0.0.1:8080".into())
        .parse()
        .expect("--addr");
    let seconds: f64 = flag("--seconds")
        .map(|s| s.parse().expect("--seconds"))
        .unwrap_or(10.0);
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    match args.first().map(String::as_str) {
        Some("measure") => runtime.block_on(measure(addr, seconds)),
        Some("attack") => {
            let kind = args.get(1).cloned().unwrap_or_default();
            runtime.block_on(attack(addr, &kind, seconds));
        }
        _ => {
            eprintln!("usage: attacks measure|attack KIND --addr A --seconds S");
            std::process::exit(2);
        }
    }
}
