//! Online sessions (issue: one step server side p50 ≤ 200 µs, p99 ≤ 2 ms): a step of the
//! library session over the first 2 s of `arm-hand-crossing` (the hand hidden, observed each
//! period), and the same steps as `POST /v1/sessions/{id}/step` through the router (JSON in
//! and out; the step runs on the async worker, its plans on the planner thread). Run with `cargo bench --bench session`.

use std::hint::black_box;
use std::sync::Arc;

use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};

use armplan::online::track::Observation;
use armplan::online::{Session, SessionOptions, StepInput};
use armplan::scenario::Scenario;

const STEPS: usize = 100;

fn scene() -> Scenario {
    match Scenario::bundled("arm-hand-crossing") {
        Some(Ok(s)) => s,
        other => panic!("bundled scenario: {other:?}"),
    }
}

/// The steps of the first `STEPS` periods: the hidden obstacles observed where they are.
fn inputs(s: &Scenario) -> Vec<StepInput> {
    (0..STEPS)
        .map(|k| {
            let t = k as f64 * 0.02;
            StepInput {
                t_s: t,
                observed: s
                    .request
                    .hidden
                    .iter()
                    .map(|j| {
                        let o = &s.request.problem.scene.obstacles[*j];
                        Observation {
                            id: format!("obstacle-{j}"),
                            t_s: t,
                            center: o.center_at(t),
                            radius_m: o.radius_m,
                            core: o.core.clone(),
                            velocity_m_s: None,
                        }
                    })
                    .collect(),
                ..StepInput::default()
            }
        })
        .collect()
}

fn session(s: &Scenario) -> Session {
    let robot = Arc::clone(s.request.robot.as_ref().expect("arm"));
    let mut known = s.request.problem.clone();
    known.scene.obstacles = (0..s.request.problem.scene.obstacles.len())
        .filter(|j| !s.request.hidden.contains(j))
        .map(|j| s.request.problem.scene.obstacles[j].clone())
        .collect();
    Session::new(robot, &known, &s.request.arm, SessionOptions::default()).expect("session")
}

fn bench_library(c: &mut Criterion) {
    let s = scene();
    let steps = inputs(&s);
    let mut group = c.benchmark_group("session/step");
    group.throughput(Throughput::Elements(STEPS as u64));
    group.bench_function("arm-hand-crossing/library", |b| {
        b.iter_batched(
            || session(&s),
            |mut session| {
                for input in &steps {
                    black_box(session.step(input).expect("step"));
                }
            },
            BatchSize::PerIteration,
        )
    });
    group.finish();
}

fn bench_http(c: &mut Criterion) {
    use axum::body::Body;
    use axum::http::{Request, header};
    use http_body_util::BodyExt;
    use tower::ServiceExt;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .expect("runtime");
    let state = Arc::new(
        armplan::serve::AppState::new(armplan::serve::ServeConfig::default(), Vec::new())
            .expect("state"),
    );
    let app = armplan::serve::router(state);
    let s = scene();
    let bodies: Vec<String> = inputs(&s)
        .iter()
        .map(|i| {
            serde_json::json!({
                "t_s": i.t_s,
                "obstacles": i.observed.iter().map(|o| serde_json::json!({
                    "id": o.id,
                    "center_mm": [o.center.x * 1e3, o.center.y * 1e3, o.center.z * 1e3],
                    "radius_mm": o.radius_m * 1e3,
                })).collect::<Vec<_>>(),
            })
            .to_string()
        })
        .collect();
    let create = serde_json::json!({
        "start": {"tcp_mm": [380, -250, 260]},
        "goal_mm": [380, 250, 260],
    })
    .to_string();
    let send = |app: &axum::Router, uri: String, body: String| {
        let app = app.clone();
        async move {
            let req = Request::post(uri)
                .header(header::CONTENT_TYPE, "application/json")
                .body(Body::from(body))
                .expect("request");
            let r = app.oneshot(req).await.expect("infallible");
            assert!(r.status().is_success(), "{}", r.status());
            r.into_body().collect().await.expect("body").to_bytes()
        }
    };
    let mut group = c.benchmark_group("session/step");
    group.throughput(Throughput::Elements(STEPS as u64));
    group.bench_function("arm-hand-crossing/http", |b| {
        b.iter_batched(
            || {
                let body = runtime.block_on(send(&app, "/v1/sessions".into(), create.clone()));
                let v: serde_json::Value = serde_json::from_slice(&body).expect("JSON");
                v["session_id"].as_str().expect("id").to_owned()
            },
            |id| {
                runtime.block_on(async {
                    for body in &bodies {
                        black_box(
                            send(&app, format!("/v1/sessions/{id}/step"), body.clone()).await,
                        );
                    }
                    let req = Request::delete(format!("/v1/sessions/{id}"))
                        .body(Body::empty())
                        .expect("request");
                    let _ = app.clone().oneshot(req).await;
                })
            },
            BatchSize::PerIteration,
        )
    });
    group.finish();
}

criterion_group!(benches, bench_library, bench_http);
criterion_main!(benches);
