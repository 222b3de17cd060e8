//! HTTP load generator for `armplan serve` (used by `scripts/load.sh`; not part of CI).
//!
//! Keep-alive HTTP/1.1 connections send a weighted mix of requests — valid static (`sds`) and
//! dynamic (`sds-fcdwa`) plans of the §5 arm scene, invalid bodies, malformed JSON, impossible
//! plans — either closed-loop (`--concurrency C`: each connection sends its next request when
//! the last is answered) or open-loop (`--rate R`: requests scheduled at a fixed rate, latency
//! measured from the scheduled time so that a slow server is not hidden). Prints throughput,
//! p50/p99 latency per request kind and the status counts; exits 1 if the server answered any
//! 5xx other than 503 or stopped answering.
//!
//! **Sessions mode** (`--sessions N --hz H`): N online sessions (`POST /v1/sessions`), each
//! stepped at H Hz on its own keep-alive HTTP connection — or its own WebSocket with `--ws` —
//! with the measured joints of its last command and one sphere circling through the arm's
//! workspace as an observed obstacle — each session's at its own phase of the orbit, as in
//! independent cells (`--in-phase`: all at once, so that their re-plans coincide). Latency is measured from each step's scheduled time
//! (which includes the client's own timer lateness, up to a millisecond with tokio's timer) and
//! as the round trip from the send (from the tick instead when the previous reply came after
//! it, so that a slow server is not hidden); the server's own step time (`compute_us`) is
//! reported too.
//!
//! ```sh
//! cargo run --release --example loadgen -- --addr 127.0.0.1:8080 --concurrency 8 --seconds 10
//! cargo run --release --example loadgen -- --addr 127.0.0.1:8080 --rate 150 --seconds 10
//! cargo run --release --example loadgen -- --addr 127.0.0.1:8080 --sessions 100 --hz 50 --ws --seconds 10
//! ```

#[path = "support/http.rs"]
mod http;

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::io::{AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;
use tokio::sync::Mutex;

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Kind {
    Static,
    Dynamic,
    Invalid,
    Malformed,
    Impossible,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Static => "valid sds",
            Kind::Dynamic => "valid sds-fcdwa",
            Kind::Invalid => "invalid",
            Kind::Malformed => "malformed",
            Kind::Impossible => "impossible",
        }
    }

    fn body(self) -> String {
        let scene = |planner: &str, goal: &str, extra: &str| {
            format!(
                r#"{{"start":{{"tcp_mm":[110,-155,230]}},"goal_mm":{goal},"planner":"{planner}","obstacles":[{{"center_mm":[435,42,375],"radius_mm":30}},{{"center_mm":[475,175,350],"radius_mm":30}},{{"center_mm":[530,-135,295],"radius_mm":30,"motion":{{"kind":"shuttle","to_mm":[180,-135,295],"speed_mm_s":160}}}}{extra}]}}"#
            )
        };
        match self {
            Kind::Static => scene("sds", "[405,185,325]", ""),
            Kind::Dynamic => scene("sds-fcdwa", "[405,185,325]", ""),
            Kind::Invalid => scene(
                "sds",
                "[405,185,325]",
                r#",{"center_mm":[0,0,900],"radius_mm":-4}"#,
            ),
            Kind::Malformed => r#"{"start":{"tcp_mm":[110,-155"#.to_owned(),
            // The goal inside a sphere.
            Kind::Impossible => scene(
                "sds",
                "[405,185,325]",
                r#",{"center_mm":[405,185,325],"radius_mm":25}"#,
            ),
        }
    }
}

struct Args {
    addr: SocketAddr,
    concurrency: usize,
    rate: Option<f64>,
    seconds: f64,
    mix: Vec<(Kind, u32)>,
    sessions: Option<usize>,
    hz: f64,
    ws: bool,
    /// Every session sees the same obstacle at the same time (a worst case of correlated
    /// re-planning); default: each cell's obstacle at its own phase.
    in_phase: bool,
}

fn parse_args() -> Result<Args, String> {
    let mut args = Args {
        addr: "127.0.0.1:8080".parse().map_err(|e| format!("{e}"))?,
        concurrency: 4,
        rate: None,
        seconds: 10.0,
        mix: vec![
            (Kind::Static, 6),
            (Kind::Dynamic, 1),
            (Kind::Invalid, 1),
            (Kind::Malformed, 1),
            (Kind::Impossible, 1),
        ],
        sessions: None,
        hz: 50.0,
        ws: false,
        in_phase: false,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or(format!("{flag} needs a value"));
        match flag.as_str() {
            "--addr" => args.addr = value()?.parse().map_err(|e| format!("--addr: {e}"))?,
            "--concurrency" => {
                args.concurrency = value()?
                    .parse()
                    .map_err(|e| format!("--concurrency: {e}"))?
            }
            "--rate" => args.rate = Some(value()?.parse().map_err(|e| format!("--rate: {e}"))?),
            "--seconds" => {
                args.seconds = value()?.parse().map_err(|e| format!("--seconds: {e}"))?
            }
            "--mix" => {
                args.mix = value()?
                    .split(',')
                    .map(|part| {
                        let (k, w) = part.split_once(':').ok_or("--mix: kind:weight,...")?;
                        let kind = match k {
                            "static" => Kind::Static,
                            "dynamic" => Kind::Dynamic,
                            "invalid" => Kind::Invalid,
                            "malformed" => Kind::Malformed,
                            "impossible" => Kind::Impossible,
                            other => return Err(format!("--mix: unknown kind `{other}`")),
                        };
                        Ok((kind, w.parse().map_err(|e| format!("--mix: {e}"))?))
                    })
                    .collect::<Result<_, String>>()?
            }
            "--sessions" => {
                args.sessions = Some(value()?.parse().map_err(|e| format!("--sessions: {e}"))?)
            }
            "--hz" => args.hz = value()?.parse().map_err(|e| format!("--hz: {e}"))?,
            "--ws" => args.ws = true,
            "--in-phase" => args.in_phase = true,
            other => return Err(format!("unknown flag `{other}`")),
        }
    }
    if args.sessions == Some(0) || !(args.hz > 0.0 && args.hz <= 1000.0) {
        return Err("--sessions must be positive and --hz within 0 … 1000".into());
    }
    if args.concurrency == 0 || args.seconds <= 0.0 || args.mix.iter().all(|(_, w)| *w == 0) {
        return Err("concurrency, seconds and the mix's weights must be positive".into());
    }
    Ok(args)
}

/// One HTTP/1.1 exchange on a keep-alive connection: the status.
async fn exchange(
    conn: &mut BufReader<TcpStream>,
    addr: SocketAddr,
    body: &str,
) -> std::io::Result<u16> {
    exchange_at(conn, addr, "/v1/plans", body)
        .await
        .map(|(s, _)| s)
}

/// One POST of `body` to `path` on a keep-alive connection: the status and the body.
async fn exchange_at(
    conn: &mut BufReader<TcpStream>,
    _addr: SocketAddr,
    path: &str,
    body: &str,
) -> std::io::Result<(u16, Vec<u8>)> {
    http::exchange(conn, "POST", path, Some(body)).await
}

#[derive(Default)]
struct Results {
    /// Per kind: latencies (s) and status counts.
    latency: BTreeMap<Kind, Vec<f64>>,
    status: BTreeMap<(Kind, u16), usize>,
    errors: usize,
}

/// `v` sorted ascending (for [`percentile`]).
fn sorted(v: &[f64]) -> Vec<f64> {
    let mut out = v.to_vec();
    out.sort_by(f64::total_cmp);
    out
}

/// The `values` of second `sec` of the run (`second_of` each), sorted.
fn in_second(values: &[f64], second_of: &[usize], sec: usize) -> Vec<f64> {
    let v: Vec<f64> = values
        .iter()
        .zip(second_of)
        .filter(|(_, s)| **s == sec)
        .map(|(x, _)| *x)
        .collect();
    sorted(&v)
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

#[tokio::main(flavor = "current_thread")]
async fn main() {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("loadgen: {e}");
            std::process::exit(2);
        }
    };
    if let Some(n) = args.sessions {
        sessions_mode(&args, n).await;
        return;
    }
    let schedule: Vec<Kind> = args
        .mix
        .iter()
        .flat_map(|(k, w)| std::iter::repeat_n(*k, *w as usize))
        .collect();
    let bodies: Arc<Vec<(Kind, String)>> =
        Arc::new(schedule.iter().map(|k| (*k, k.body())).collect());
    let results = Arc::new(Mutex::new(Results::default()));
    let started = Instant::now();
    let end = started + Duration::from_secs_f64(args.seconds);
    // Open loop: enough connections that a slow answer does not delay the next send much.
    let connections = match args.rate {
        Some(rate) => ((rate * 0.25).ceil() as usize).clamp(4, 256),
        None => args.concurrency,
    };
    let interval = args
        .rate
        .map(|r| Duration::from_secs_f64(connections as f64 / r));
    let mut tasks = Vec::new();
    for c in 0..connections {
        let bodies = bodies.clone();
        let results = results.clone();
        let addr = args.addr;
        tasks.push(tokio::spawn(async move {
            let mut conn = match TcpStream::connect(addr).await {
                Ok(s) => BufReader::new(s),
                Err(_) => {
                    results.lock().await.errors += 1;
                    return;
                }
            };
            // A per-connection xorshift picks from the weighted schedule, so every connection
            // sends the whole mix.
            let mut rng = 0x9E37_79B9_7F4A_7C15u64 ^ ((c as u64 + 1) << 17);
            let mut next = started
                + interval.map_or(Duration::ZERO, |i| i.mul_f64(c as f64 / connections as f64));
            loop {
                if interval.is_some() {
                    tokio::time::sleep_until(next.into()).await;
                }
                let now = Instant::now();
                if now >= end {
                    break;
                }
                let scheduled = if interval.is_some() { next } else { now };
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                let (kind, body) = &bodies[(rng % bodies.len() as u64) as usize];
                let outcome = exchange(&mut conn, addr, body).await;
                let latency = scheduled.elapsed().as_secs_f64();
                let mut r = results.lock().await;
                match outcome {
                    Ok(status) => {
                        r.latency.entry(*kind).or_default().push(latency);
                        *r.status.entry((*kind, status)).or_default() += 1;
                    }
                    Err(_) => {
                        r.errors += 1;
                        drop(r);
                        match TcpStream::connect(addr).await {
                            Ok(s) => conn = BufReader::new(s),
                            Err(_) => return,
                        }
                    }
                }
                if let Some(i) = interval {
                    next += i;
                }
            }
        }));
    }
    for t in tasks {
        let _ = t.await;
    }
    let elapsed = started.elapsed().as_secs_f64();
    let r = results.lock().await;
    let total: usize = r.status.values().sum();
    let mode = match args.rate {
        Some(rate) => format!("open loop at {rate} req/s"),
        None => format!("closed loop, {} connections", args.concurrency),
    };
    println!(
        "{mode}: {total} answers in {elapsed:.1} s = {:.1} req/s; transport errors {}",
        total as f64 / elapsed,
        r.errors
    );
    let mut all: Vec<f64> = r.latency.values().flatten().copied().collect();
    all.sort_by(f64::total_cmp);
    println!(
        "  {:<16} {:>7} {:>9} {:>9} {:>9}   statuses",
        "kind", "n", "per s", "p50 ms", "p99 ms"
    );
    for (kind, lat) in &r.latency {
        let mut lat = lat.clone();
        lat.sort_by(f64::total_cmp);
        let statuses: Vec<String> = r
            .status
            .iter()
            .filter(|((k, _), _)| k == kind)
            .map(|((_, s), n)| format!("{s}×{n}"))
            .collect();
        println!(
            "  {:<16} {:>7} {:>9.1} {:>9.2} {:>9.2}   {}",
            kind.name(),
            lat.len(),
            lat.len() as f64 / elapsed,
            percentile(&lat, 0.5) * 1e3,
            percentile(&lat, 0.99) * 1e3,
            statuses.join(" ")
        );
    }
    println!(
        "  {:<16} {:>7} {:>9.1} {:>9.2} {:>9.2}",
        "all",
        all.len(),
        all.len() as f64 / elapsed,
        percentile(&all, 0.5) * 1e3,
        percentile(&all, 0.99) * 1e3
    );
    let bad: usize = r
        .status
        .iter()
        .filter(|((_, s), _)| *s >= 500 && *s != 503)
        .map(|(_, n)| n)
        .sum();
    if bad > 0 || total == 0 {
        println!("FAIL: {bad} answers were 5xx other than 503 (or nothing answered)");
        std::process::exit(1);
    }
}

/// A step body at session time `t`: the joints of the last command, a sphere circling in front
/// of the arm, `phase` (rad) into its orbit. Written directly (no JSON tree): the load
/// generator shares the machine with the server and should take as little of it as it can.
fn step_body(t: f64, phase: f64, joints: &[f64]) -> String {
    let (s, c) = (t * 1.5 + phase).sin_cos();
    let joints: Vec<String> = joints.iter().map(|q| format!("{q:?}")).collect();
    format!(
        r#"{{"t_s":{t:?},"joints_rad":[{}],"obstacles":[{{"id":"orbit","center_mm":[{:?},{:?},450.0],"radius_mm":40.0}}]}}"#,
        joints.join(","),
        450.0 + 150.0 * c,
        300.0 * s
    )
}

/// What the load generator reads of a step's answer (a step response or a problem document;
/// the rest is skipped unparsed).
#[derive(serde::Deserialize)]
struct StepReply {
    /// A step's status (a string), or a problem document's HTTP status (a number).
    #[serde(default)]
    status: Option<serde_json::Value>,
    #[serde(default)]
    compute_us: Option<f64>,
    #[serde(default)]
    replanned: bool,
    #[serde(default)]
    joints_rad: Option<Vec<f64>>,
}

#[derive(Default)]
struct SessionResults {
    /// Steps scheduled in the first second (the sessions' creation still running) apart.
    warmup_latency_s: Vec<f64>,
    latency_s: Vec<f64>,
    /// From the step's send, or from its scheduled tick when the previous reply came after
    /// it (a late server delays the next step; a late client timer is not the server's).
    round_trip_s: Vec<f64>,
    /// Each round trip's second of the run (from the start), to show where the tail is.
    round_trip_second: Vec<usize>,
    /// Server step times by second of the run, as the round trips.
    compute_second: Vec<usize>,
    /// When each session's creation answered, in seconds from the steps' start (negative: before).
    created_at_s: Vec<f64>,
    /// Steps that re-planned (`replanned`), and their server step times.
    replan_us: Vec<f64>,
    compute_us: Vec<f64>,
    status: BTreeMap<u16, usize>,
    session_status: BTreeMap<String, usize>,
    errors: usize,
    late: usize,
}

/// `--sessions N --hz H [--ws]` (module docs).
/// The machine's CPU time so far (jiffies, all CPUs, from Linux's `/proc/stat`): in all, and
/// stolen by the hypervisor (time the virtual CPUs were ready but the host ran something
/// else). `None` elsewhere.
fn cpu_jiffies() -> Option<(u64, u64)> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let fields: Vec<u64> = stat
        .lines()
        .next()?
        .split_whitespace()
        .skip(1)
        .filter_map(|x| x.parse().ok())
        .collect();
    Some((fields.iter().take(8).sum(), *fields.get(7)?))
}

async fn sessions_mode(args: &Args, n: usize) {
    let cpu_before = cpu_jiffies();
    let results = Arc::new(Mutex::new(SessionResults::default()));
    let period = Duration::from_secs_f64(1.0 / args.hz);
    let mut tasks = Vec::new();
    let started = Instant::now() + Duration::from_millis(200 + 3 * n as u64);
    let end = started + Duration::from_secs_f64(args.seconds);
    for i in 0..n {
        let results = results.clone();
        let (addr, ws) = (args.addr, args.ws);
        // Independent cells: each session's obstacle at its own point of the orbit.
        let phase = if args.in_phase {
            0.0
        } else {
            std::f64::consts::TAU * i as f64 / n as f64
        };
        tasks.push(tokio::spawn(async move {
            let Ok(stream) = TcpStream::connect(addr).await else {
                results.lock().await.errors += 1;
                return;
            };
            // As a controller's socket: small messages go out at once (no Nagle delay).
            let _ = stream.set_nodelay(true);
            let mut conn = BufReader::new(stream);
            let create = serde_json::json!({
                "start": {"tcp_mm": [380, -250, 220 + (i % 10) * 10]},
                "goal_mm": [380, 250, 220 + (i % 10) * 10],
            })
            .to_string();
            let created = match exchange_at(&mut conn, addr, "/v1/sessions", &create).await {
                Ok((201, body)) => serde_json::from_slice::<serde_json::Value>(&body).ok(),
                _ => None,
            };
            let Some(created) = created else {
                results.lock().await.errors += 1;
                return;
            };
            {
                let now = Instant::now();
                let at = if now >= started {
                    (now - started).as_secs_f64()
                } else {
                    -(started - now).as_secs_f64()
                };
                results.lock().await.created_at_s.push(at);
            }
            let id = created["session_id"].as_str().unwrap_or_default().to_owned();
            let mut joints: Vec<f64> = created["joints_rad"]
                .as_array()
                .map(|a| a.iter().filter_map(|x| x.as_f64()).collect())
                .unwrap_or_default();
            // Spread the sessions' phases over one period.
            let mut next = started + period.mul_f64(i as f64 / n as f64);
            let mut socket = if ws {
                match tokio_tungstenite::client_async(
                    format!("ws://{addr}/v1/sessions/{id}/ws"),
                    conn.into_inner(),
                )
                .await
                {
                    Ok((s, _)) => Some(s),
                    Err(_) => {
                        results.lock().await.errors += 1;
                        return;
                    }
                }
            } else {
                None
            };
            let mut http = if ws {
                None
            } else {
                match TcpStream::connect(addr).await {
                    Ok(s) => {
                        let _ = s.set_nodelay(true);
                        Some(BufReader::new(s))
                    }
                    Err(_) => None,
                }
            };
            let mut k = 0u64;
            let mut last_status = String::new();
            let mut last_reply = Instant::now();
            loop {
                tokio::time::sleep_until(next.into()).await;
                if Instant::now() >= end {
                    break;
                }
                let sent = if last_reply > next { next } else { Instant::now() };
                let t = k as f64 / (1.0 / period.as_secs_f64());
                let body = step_body(t, phase, &joints);
                let answer: Option<(u16, Vec<u8>)> = match (&mut socket, &mut http) {
                    (Some(s), _) => {
                        use futures_util::{SinkExt, StreamExt};
                        use tokio_tungstenite::tungstenite::Message;
                        if s.send(Message::Text(body.into())).await.is_err() {
                            None
                        } else {
                            match s.next().await {
                                Some(Ok(m)) => Some((200, m.into_data().to_vec())),
                                _ => None,
                            }
                        }
                    }
                    (None, Some(c)) => exchange_at(c, addr, &format!("/v1/sessions/{id}/step"), &body)
                        .await
                        .ok(),
                    (None, None) => None,
                };
                last_reply = Instant::now();
                let latency = next.elapsed().as_secs_f64();
                let round_trip = sent.elapsed().as_secs_f64();
                let warming = next < started + Duration::from_secs(1);
                let mut r = results.lock().await;
                match answer {
                    Some((status, bytes)) => {
                        let v = serde_json::from_slice::<StepReply>(&bytes).ok();
                        let (code, step_status) = match v.as_ref().and_then(|v| v.status.as_ref()) {
                            Some(serde_json::Value::Number(n)) => {
                                (n.as_u64().map_or(status, |s| s as u16), None)
                            }
                            Some(serde_json::Value::String(s)) => (status, Some(s.clone())),
                            _ => (status, None),
                        };
                        *r.status.entry(code).or_default() += 1;
                        if warming {
                            r.warmup_latency_s.push(latency);
                        } else {
                            r.latency_s.push(latency);
                            r.round_trip_s.push(round_trip);
                            r.round_trip_second
                                .push(next.saturating_duration_since(started).as_secs() as usize);
                            if let Some(us) = v.as_ref().and_then(|v| v.compute_us) {
                                r.compute_us.push(us);
                                r.compute_second.push(
                                    next.saturating_duration_since(started).as_secs() as usize,
                                );
                                if v.as_ref().is_some_and(|v| v.replanned) {
                                    r.replan_us.push(us);
                                }
                            }
                        }
                        if latency > period.as_secs_f64() {
                            r.late += 1;
                        }
                        if let Some(q) = v.and_then(|v| v.joints_rad) {
                            joints = q;
                        }
                        if let Some(s) = step_status {
                            last_status = s;
                        }
                    }
                    None => {
                        r.errors += 1;
                        break;
                    }
                }
                drop(r);
                k += 1;
                next += period;
                // Behind by more than a period: skip, as a controller's next tick would.
                while next + period < Instant::now() {
                    next += period;
                    k += 1;
                }
            }
            *results
                .lock()
                .await
                .session_status
                .entry(last_status)
                .or_default() += 1;
            // Ended, not left to time out.
            if let Ok(mut s) = TcpStream::connect(addr).await {
                let _ = s
                    .write_all(
                        format!(
                            "DELETE /v1/sessions/{id} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
                        )
                        .as_bytes(),
                    )
                    .await;
                let mut sink = Vec::new();
                let _ = s.read_to_end(&mut sink).await;
            }
        }));
    }
    for t in tasks {
        let _ = t.await;
    }
    let r = results.lock().await;
    let lat = sorted(&r.latency_s);
    let us = sorted(&r.compute_us);
    println!(
        "{n} sessions at {} Hz over {} for {} s: {} steps ({:.0}/s), {} later than a period, transport errors {}",
        args.hz,
        if args.ws {
            "WebSocket"
        } else {
            "keep-alive HTTP"
        },
        args.seconds,
        lat.len() + r.warmup_latency_s.len(),
        (lat.len() + r.warmup_latency_s.len()) as f64 / args.seconds,
        r.late,
        r.errors
    );
    let warm = sorted(&r.warmup_latency_s);
    println!(
        "  after the first second: step latency p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms; server step p50 {:.0} µs, p99 {:.0} µs, p99.9 {:.0} µs, max {:.0} µs",
        percentile(&lat, 0.5) * 1e3,
        percentile(&lat, 0.99) * 1e3,
        lat.last().copied().unwrap_or(f64::NAN) * 1e3,
        percentile(&us, 0.5),
        percentile(&us, 0.99),
        percentile(&us, 0.999),
        us.last().copied().unwrap_or(f64::NAN)
    );
    let replans = sorted(&r.replan_us);
    println!(
        "  re-planning steps: {} ({:.2} % of steps), server step p50 {:.0} µs, p99 {:.0} µs, {:.2} s of step time in all",
        replans.len(),
        100.0 * replans.len() as f64 / us.len().max(1) as f64,
        percentile(&replans, 0.5),
        percentile(&replans, 0.99),
        replans.iter().sum::<f64>() * 1e-6
    );
    let rtt = sorted(&r.round_trip_s);
    println!(
        "  round trip (from the send, or from the tick when the previous reply was late): p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms",
        percentile(&rtt, 0.5) * 1e3,
        percentile(&rtt, 0.99) * 1e3,
        rtt.last().copied().unwrap_or(f64::NAN) * 1e3
    );
    let seconds = r.round_trip_second.iter().max().map_or(0, |m| m + 1);
    // The first second is the sessions' creation (apart above).
    let by_second: Vec<String> = (1..seconds)
        .map(|sec| {
            let v = in_second(&r.round_trip_s, &r.round_trip_second, sec);
            format!("{:.1}", percentile(&v, 0.99) * 1e3)
        })
        .collect();
    let by_second_us: Vec<String> = (1..seconds)
        .map(|sec| {
            let v = in_second(&r.compute_us, &r.compute_second, sec);
            let mean = v.iter().sum::<f64>() / v.len().max(1) as f64;
            format!(
                "{mean:.0}/{:.0}/{:.0}",
                percentile(&v, 0.99),
                v.last().copied().unwrap_or(0.0)
            )
        })
        .collect();
    println!(
        "  server step mean/p99/max by second (µs, from second 1): {}; sessions created by {:.3} s",
        by_second_us.join(" "),
        r.created_at_s
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max)
    );
    println!(
        "  round trip p99 by second of the run (ms, from second 1): {}",
        by_second.join(" ")
    );
    println!(
        "  first second ({} steps, the sessions being created): p50 {:.3} ms, p99 {:.3} ms",
        warm.len(),
        percentile(&warm, 0.5) * 1e3,
        percentile(&warm, 0.99) * 1e3
    );
    println!(
        "  statuses {:?}; sessions ended {:?}",
        r.status, r.session_status
    );
    // A virtual machine's host may take CPU time away from it: latency measured then is not
    // the server's alone.
    if let (Some((all0, stolen0)), Some((all1, stolen1))) = (cpu_before, cpu_jiffies()) {
        let all = all1.saturating_sub(all0).max(1);
        println!(
            "  CPU time stolen by the host during the run: {:.1} %",
            100.0 * stolen1.saturating_sub(stolen0) as f64 / all as f64
        );
    }
    let bad: usize = r
        .status
        .iter()
        .filter(|(s, _)| **s >= 500)
        .map(|(_, n)| n)
        .sum();
    if bad > 0 || lat.is_empty() || r.errors > 0 {
        println!("FAIL: {bad} 5xx answers, {} transport errors", r.errors);
        std::process::exit(1);
    }
}
