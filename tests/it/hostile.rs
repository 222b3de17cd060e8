//! Issue 31: no request takes the service down or stalls other clients. Extreme values in
//! every parameter (a property test), a bounded mutational fuzz of every endpoint through the
//! router, duplicate keys, bounded tracks and state documents, one socket per session, the
//! session memory budget, creations admitted like plans, and the connection cap's fairness
//! towards clients that send their requests promptly.

use std::sync::Arc;
use std::time::Duration;

use armplan::serve::{AppState, ServeConfig, router};
use axum::body::Body;
use axum::http::{Request, StatusCode, header};
use futures_util::{SinkExt, StreamExt};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use serde_json::{Value, json};
use tower::ServiceExt;

fn state(config: ServeConfig) -> Arc<AppState> {
    Arc::new(AppState::new(config, Vec::new()).expect("state"))
}

/// A server whose every plan ends within a few hundred milliseconds, whatever a request asks.
fn quick() -> ServeConfig {
    ServeConfig {
        default_time_budget_ms: 300,
        max_time_budget_ms: 300,
        ..ServeConfig::default()
    }
}

struct Reply {
    status: StatusCode,
    content_type: String,
    retry_after: Option<String>,
    body: Value,
}

async fn call_raw(app: &axum::Router, method: &str, uri: &str, body: Option<Vec<u8>>) -> Reply {
    let mut req = Request::builder().method(method).uri(uri);
    let body = match body {
        Some(b) => {
            req = req.header(header::CONTENT_TYPE, "application/json");
            Body::from(b)
        }
        None => Body::empty(),
    };
    let response = app
        .clone()
        .oneshot(req.body(body).expect("request"))
        .await
        .expect("infallible");
    let status = response.status();
    let headers = response.headers().clone();
    let get = |h| {
        headers
            .get(h)
            .and_then(|v| v.to_str().ok())
            .map(str::to_owned)
    };
    let content_type = get(header::CONTENT_TYPE).unwrap_or_default();
    let retry_after = get(header::RETRY_AFTER);
    drop(headers);
    let bytes = crate::body_bytes(response).await;
    let body = serde_json::from_slice(&bytes)
        .unwrap_or_else(|_| Value::String(String::from_utf8_lossy(&bytes).into_owned()));
    Reply {
        status,
        content_type,
        retry_after,
        body,
    }
}

async fn call(app: &axum::Router, method: &str, uri: &str, body: Option<Value>) -> Reply {
    call_raw(app, method, uri, body.map(|v| v.to_string().into_bytes())).await
}

/// The §5 arm scene as a plan request.
fn arm_paper() -> Value {
    json!({
        "start": {"tcp_mm": [110, -155, 230]},
        "goal_mm": [405, 185, 325],
        "obstacles": [
            {"center_mm": [435, 42, 375], "radius_mm": 30},
            {"center_mm": [530, -135, 295], "radius_mm": 30,
             "motion": {"kind": "shuttle", "to_mm": [180, -135, 295], "speed_mm_s": 160}}
        ],
        "planner": "sds",
        "seed": 7
    })
}

/// A session request: the tool tip across the front of the arm.
fn sweep() -> Value {
    json!({"start": {"tcp_mm": [380, -250, 260]}, "goal_mm": [380, 250, 260]})
}

/// At most the first 300 characters of `v`, for a failure's message.
fn short(v: &Value) -> String {
    v.to_string().chars().take(300).collect()
}

/// Not a server error; an error is a problem document, a 422 with a pointer.
fn assert_answered(r: &Reply, what: &str) {
    assert!(
        r.status.as_u16() < 500 || r.status == StatusCode::SERVICE_UNAVAILABLE,
        "{what}: {} {}",
        r.status,
        r.body
    );
    if !r.status.is_success() {
        assert_eq!(
            r.content_type, "application/problem+json",
            "{what}: {}",
            r.body
        );
        assert!(r.body["code"].is_string(), "{what}: {}", r.body);
        if r.status == StatusCode::UNPROCESSABLE_ENTITY && r.body["code"] == "INVALID_REQUEST" {
            assert!(r.body["pointer"].is_string(), "{what}: {}", r.body);
        }
    }
}

/// Item 1: accelerations that sized the dynamic window's buffers (an abort at 1e15, a panic
/// at 9.2e18) are 422s naming the field, in plans and in sessions.
#[tokio::test]
async fn window_sizing_accelerations_are_refused_by_name() {
    let app = router(state(quick()));
    for (field, value) in [
        ("accel", 1e15),
        ("accel", 9.2e18),
        ("yaw_accel_deg", 1e15),
        ("pitch_accel_deg", 9.2e18),
    ] {
        for uri in ["/v1/plans", "/v1/sessions"] {
            let mut body = if uri == "/v1/plans" {
                arm_paper()
            } else {
                sweep()
            };
            body["params"] = json!({"agent": {field: value}});
            let r = call(&app, "POST", uri, Some(body)).await;
            assert_eq!(
                r.status,
                StatusCode::UNPROCESSABLE_ENTITY,
                "{}",
                short(&r.body)
            );
            let pointer = r.body["pointer"].as_str().expect("pointer");
            assert!(pointer.starts_with("/params/agent/"), "{pointer}");
        }
    }
    // A fine grid over a wide window is refused by its candidate count, not by a field range.
    let mut body = arm_paper();
    body["params"] = json!({"agent": {
        "v_max": 1000, "v_resolution": 1, "accel": 1e5,
        "yaw_rate_max_deg": 90, "pitch_rate_max_deg": 90, "rate_resolution_deg": 1,
        "yaw_accel_deg": 1e5, "pitch_accel_deg": 1e5
    }});
    let r = call(&app, "POST", "/v1/plans", Some(body)).await;
    assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY, "{}", r.body);
    assert!(
        r.body["detail"]
            .as_str()
            .expect("detail")
            .contains("candidates"),
        "{}",
        r.body
    );
}

/// Every parameter field a request may set, by table, with the planner that reads it.
const PARAM_FIELDS: &[(&str, &str, &str)] = &[
    ("agent", "goal_tolerance", "sds-fcdwa"),
    ("agent", "v_min", "sds-fcdwa"),
    ("agent", "v_max", "sds-fcdwa"),
    ("agent", "accel", "sds-fcdwa"),
    ("agent", "yaw_rate_max_deg", "sds-fcdwa"),
    ("agent", "yaw_accel_deg", "sds-fcdwa"),
    ("agent", "pitch_rate_max_deg", "sds-fcdwa"),
    ("agent", "pitch_accel_deg", "sds-fcdwa"),
    ("agent", "v_resolution", "sds-fcdwa"),
    ("agent", "rate_resolution_deg", "sds-fcdwa"),
    ("agent", "predict_time", "sds-fcdwa"),
    ("agent", "dt", "sds-fcdwa"),
    ("sds", "segments", "sds"),
    ("sds", "step0", "sds"),
    ("sds", "step_min", "sds"),
    ("sds", "temperature", "sds"),
    ("sds", "zeta", "sds"),
    ("sds", "eta", "sds"),
    ("sds", "max_iterations", "sds"),
    ("sds", "safety_margin", "sds"),
    ("sds", "key_node_spacing", "sds-fcdwa"),
    ("sds", "escape_stages", "sds"),
    ("sds", "escape_eta_factor", "sds"),
    ("dwa", "alpha", "dwa"),
    ("dwa", "dist_cap", "dwa"),
    ("dwa", "d_sense", "fcdwa"),
    ("dwa", "dist_length", "dwa"),
    ("dwa", "ds", "dwa"),
    ("dwa", "subgoal_tolerance", "sds-fcdwa"),
    ("dwa", "max_steps", "dwa"),
    ("dwa", "stuck_steps", "dwa"),
    ("dwa", "stall_steps", "dwa"),
    ("dwa", "pitch_limit_deg", "dwa"),
    ("apf", "step", "apf"),
    ("apf", "k_att", "apf"),
    ("apf", "k_rep", "apf"),
    ("apf", "influence", "apf"),
    ("apf", "stall_window", "apf"),
    ("apf", "max_steps", "apf"),
    ("rrt", "step", "rrt"),
    ("rrt", "goal_bias", "rrt"),
    ("rrt", "max_samples", "rrt"),
    ("rrt", "rewire_max", "rrt-star"),
    ("rrt", "refine", "rrt-star"),
];

/// Extreme and ordinary values of a JSON number.
fn extreme() -> impl Strategy<Value = Value> {
    prop_oneof![
        Just(json!(0)),
        Just(json!(-0.0)),
        Just(json!(5e-324)),
        Just(json!(2.2e-308)),
        Just(json!(1e308)),
        Just(json!(-1e308)),
        Just(json!(u64::MAX)),
        Just(json!(i64::MIN)),
        Just(json!(1e19)),
        Just(json!(-1)),
        Just(json!(1)),
        Just(json!(0.5)),
        (-1e6f64..1e6).prop_map(|x| json!(x)),
        (0u64..100_000).prop_map(|n| json!(n)),
        Just(json!("1")),
        Just(json!(null)),
        Just(json!([1])),
    ]
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime")
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// Item "every number has a stated range": random and extreme values in every params
    /// field of a plan and of a session are a 200 (201) or a 422 with a pointer, never a 5xx.
    #[test]
    fn extreme_parameters_are_answered_never_a_server_error(
        picks in proptest::collection::vec((0..PARAM_FIELDS.len(), extreme()), 1..4),
        session in any::<bool>(),
    ) {
        let rt = runtime();
        let app = router(state(quick()));
        let mut params = json!({});
        let mut planner = "sds";
        for (i, v) in &picks {
            let (table, field, p) = PARAM_FIELDS[*i];
            params[table][field] = v.clone();
            planner = p;
        }
        let (uri, mut body) = if session {
            ("/v1/sessions", sweep())
        } else {
            ("/v1/plans", arm_paper())
        };
        body["params"] = params;
        if !session {
            body["planner"] = json!(planner);
        }
        let r = rt.block_on(call(&app, "POST", uri, Some(body.clone())));
        assert_answered(&r, &body.to_string());
        prop_assert!(
            r.status.is_success() || r.status == StatusCode::UNPROCESSABLE_ENTITY,
            "{} {} for {}", r.status, r.body, body
        );
    }

    /// The same values in a scenario file's tables: parsed, or refused naming the field; a
    /// parsed one plans without a panic within its budget.
    #[test]
    fn extreme_parameters_in_scenario_files_are_refused_by_name_or_planned(
        picks in proptest::collection::vec((0..PARAM_FIELDS.len(), extreme()), 1..4),
    ) {
        let mut tables: std::collections::BTreeMap<&str, Vec<String>> = Default::default();
        let mut planner = "sds";
        for (i, v) in &picks {
            let (table, field, p) = PARAM_FIELDS[*i];
            planner = p;
            let text = match v {
                Value::Null => continue,
                Value::Number(n) if n.as_f64().is_some_and(|x| x.fract() != 0.0 || x.abs() > 9e15) => {
                    format!("{:e}", n.as_f64().unwrap_or(0.0))
                }
                v => v.to_string(),
            };
            tables.entry(table).or_default().push(format!("{field} = {text}"));
        }
        let file = String::from(
            "name = \"p\"\nunits = \"m\"\nplanner = \"PLANNER\"\nstart = [1, 1, 1]\ngoal = [9, 9, 9]\n\
             [workspace]\nmin = [0, 0, 0]\nmax = [10, 10, 10]\n\
             [[obstacles]]\ncenter = [5, 5, 5]\nradius = 1\n",
        );
        let mut file = file.replace("PLANNER", planner);
        for (table, lines) in &tables {
            file.push_str(&format!("[{table}]\n{}\n", lines.join("\n")));
        }
        match armplan::scenario::Scenario::parse("p.toml", &file) {
            Err(e) => {
                let text = e.to_string();
                prop_assert!(!text.is_empty());
            }
            Ok(s) => {
                let ctx = armplan::plan::PlanContext::new(1, Some(Duration::from_millis(200)));
                let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    armplan::scenario::runner::run(&s, s.request.planner, ctx)
                }));
                prop_assert!(run.is_ok(), "planning {file} panicked");
            }
        }
    }
}

/// Every leaf of `v` by its path (object keys and array indices).
fn leaves(v: &Value, path: &mut Vec<Value>, out: &mut Vec<Vec<Value>>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                path.push(json!(k));
                leaves(x, path, out);
                path.pop();
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                path.push(json!(i));
                leaves(x, path, out);
                path.pop();
            }
        }
        _ => out.push(path.clone()),
    }
}

/// One mutation of a valid JSON body that stays JSON: a leaf replaced by an extreme or
/// mistyped value, removed, or its object given an unknown key.
fn mutate_json(rng: &mut rand_chacha::ChaCha8Rng, body: &[u8]) -> Vec<u8> {
    let mut v: Value = serde_json::from_slice(body).expect("a valid body");
    let mut all = Vec::new();
    leaves(&v, &mut Vec::new(), &mut all);
    let values = [
        json!(1e308),
        json!(-1e308),
        json!(5e-324),
        json!(0),
        json!(-0.0),
        json!(u64::MAX),
        json!(i64::MIN),
        json!(-1),
        json!(1e19),
        json!("x"),
        json!(null),
        json!([]),
        json!({}),
        json!(true),
        json!("é".repeat(70)),
        json!(vec![0.5; 300]),
    ];
    for _ in 0..rng.random_range(1..4) {
        let Some(path) = all.get(rng.random_range(0..all.len().max(1))) else {
            break;
        };
        let mut at = &mut v;
        for step in &path[..path.len().saturating_sub(1)] {
            at = match step {
                Value::String(k) => &mut at[k.as_str()],
                Value::Number(i) => &mut at[i.as_u64().unwrap_or(0) as usize],
                _ => at,
            };
        }
        let choice = rng.random_range(0..values.len() + 2);
        match (path.last(), at) {
            (Some(Value::String(k)), Value::Object(m)) if choice == values.len() => {
                m.remove(k);
            }
            (Some(_), Value::Object(m)) if choice == values.len() + 1 => {
                m.insert("unknown_field".into(), json!(1));
            }
            (Some(Value::String(k)), Value::Object(m)) => {
                m.insert(k.clone(), values[choice % values.len()].clone());
            }
            (Some(Value::Number(i)), Value::Array(a)) => {
                let i = i.as_u64().unwrap_or(0) as usize;
                if i < a.len() {
                    a[i] = values[choice % values.len()].clone();
                }
            }
            _ => {}
        }
    }
    v.to_string().into_bytes()
}

/// One mutation of a valid JSON body (deterministic in `rng`): half the time one that stays
/// JSON ([`mutate_json`]), else a byte changed, a range dropped or doubled, a number made
/// extreme, a key doubled, or tokens inserted.
fn mutate(rng: &mut rand_chacha::ChaCha8Rng, body: &[u8]) -> Vec<u8> {
    if serde_json::from_slice::<Value>(body).is_ok() && rng.random_bool(0.5) {
        return mutate_json(rng, body);
    }
    let mut out = body.to_vec();
    let tokens: [&[u8]; 12] = [
        b"1e308",
        b"-1e308",
        b"18446744073709551616",
        b"null",
        b"[]",
        b"{}",
        b"\"\"",
        b"-0",
        b"5e-324",
        b"true",
        b"\"\\u0000\"",
        b"9.2e18",
    ];
    for _ in 0..rng.random_range(1..4) {
        let at = rng.random_range(0..=out.len());
        match rng.random_range(0..6) {
            0 if !out.is_empty() => {
                let i = rng.random_range(0..out.len());
                out[i] = rng.random();
            }
            1 if !out.is_empty() => {
                let end = (at + rng.random_range(1..16)).min(out.len());
                out.drain(at.min(end)..end);
            }
            2 => {
                let t = tokens[rng.random_range(0..tokens.len())];
                out.splice(at..at, t.iter().copied());
            }
            3 => {
                // A number replaced by an extreme one.
                let digits: Vec<usize> = (0..out.len())
                    .filter(|&i| out[i].is_ascii_digit())
                    .collect();
                if let Some(&i) = digits.get(rng.random_range(0..digits.len().max(1))) {
                    let mut j = i;
                    while j < out.len() && (out[j].is_ascii_digit() || out[j] == b'.') {
                        j += 1;
                    }
                    let t = tokens[rng.random_range(0..3)];
                    out.splice(i..j, t.iter().copied());
                }
            }
            4 => {
                // A key doubled: `{"k": v` → `{"k": v, "k": v`.
                if let Some(i) = out.iter().position(|&b| b == b'{') {
                    let dup: &[u8] = b"\"seed\": 1, \"seed\": 2, ";
                    out.splice(i + 1..i + 1, dup.iter().copied());
                }
            }
            _ => {
                let end = (at + rng.random_range(1..32)).min(out.len());
                let piece = out[at..end].to_vec();
                out.splice(at..at, piece);
            }
        }
    }
    out
}

/// The stable-toolchain fuzz (item "a fuzz harness"): mutations of valid bodies of every
/// endpoint, a fixed number of cases through the router, none a 5xx, every error a problem
/// document. `fuzz/` holds the cargo-fuzz targets for a longer run with nightly.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mutated_bodies_of_every_endpoint_get_answers_never_server_errors() {
    let app = router(state(quick()));
    let created = call(&app, "POST", "/v1/sessions", Some(sweep())).await;
    assert_eq!(created.status, StatusCode::CREATED, "{}", created.body);
    let id = created.body["session_id"].as_str().expect("id").to_owned();
    let step_uri = format!("/v1/sessions/{id}/step");
    let joints = created.body["joints_rad"].clone();
    let mut t = 0.0;
    let plan = arm_paper().to_string().into_bytes();
    let session = sweep().to_string().into_bytes();
    let scenario = json!({"planner": "sds", "seed": 3, "time_budget_ms": 200})
        .to_string()
        .into_bytes();
    // `ARMPLAN_FUZZ_CASES` runs a longer campaign (`ARMPLAN_FUZZ_SEED` another one).
    let cases: usize = std::env::var("ARMPLAN_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(240);
    let seed: u64 = std::env::var("ARMPLAN_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(31);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut statuses = std::collections::BTreeMap::new();
    for case in 0..cases {
        let (uri, body) = match case % 4 {
            0 => ("/v1/plans".to_owned(), mutate(&mut rng, &plan)),
            1 => ("/v1/sessions".to_owned(), mutate(&mut rng, &session)),
            2 => {
                t += 0.02;
                let step = json!({"t_s": t, "joints_rad": joints, "obstacles": [
                    {"id": "a", "center_mm": [380, 0, 330], "radius_mm": 40}
                ]})
                .to_string()
                .into_bytes();
                (step_uri.clone(), mutate(&mut rng, &step))
            }
            _ => (
                "/v1/scenarios/arm-paper/plan".to_owned(),
                mutate(&mut rng, &scenario),
            ),
        };
        let r = call_raw(&app, "POST", &uri, Some(body.clone())).await;
        assert_answered(&r, &format!("{uri} {}", String::from_utf8_lossy(&body)));
        *statuses.entry(r.status.as_u16()).or_insert(0usize) += 1;
    }
    // The mutations reach past the JSON reader: some are planned, some refused by field.
    eprintln!("statuses of {cases} mutated requests: {statuses:?}");
    assert!(statuses.get(&200).is_some_and(|n| *n > 0), "{statuses:?}");
    assert!(statuses.get(&422).is_some_and(|n| *n > 0), "{statuses:?}");
    assert!(statuses.get(&400).is_some_and(|n| *n > 0), "{statuses:?}");
    // Paths and queries too.
    for uri in [
        format!("/v1/sessions/{id}?limit=0"),
        format!("/v1/sessions/{id}?limit=99999999999999999999"),
        format!("/v1/sessions/{id}?from=1&from=2"),
        format!("/v1/sessions/{id}?x"),
        "/v1/sessions/%ff".to_owned(),
        "/v1/plans/plan-99999999".to_owned(),
        "/v1/plans/%00/trajectory.csv".to_owned(),
    ] {
        let r = call(&app, "GET", &uri, None).await;
        assert_answered(&r, &uri);
        assert!(r.status.is_client_error(), "{uri}: {}", r.status);
    }
}

/// Item 8: a key given twice is refused by its pointer, in every JSON input.
#[tokio::test]
async fn duplicate_keys_are_refused_by_their_pointer() {
    let app = router(state(quick()));
    let created = call(&app, "POST", "/v1/sessions", Some(sweep())).await;
    let id = created.body["session_id"].as_str().expect("id").to_owned();
    for (uri, text, pointer) in [
        (
            format!("/v1/sessions/{id}/step"),
            r#"{"t_s": 0.02, "t_s": 5}"#.to_owned(),
            "/t_s",
        ),
        (
            format!("/v1/sessions/{id}/step"),
            r#"{"t_s": 0.02, "obstacles": [{"id": "a", "id": "b", "center_mm": [0, 0, 900], "radius_mm": 5}]}"#
                .to_owned(),
            "/obstacles/0/id",
        ),
        (
            "/v1/plans".to_owned(),
            arm_paper().to_string().replacen('{', r#"{"seed": 1, "#, 1),
            "/seed",
        ),
        (
            "/v1/sessions".to_owned(),
            r#"{"start": {"tcp_mm": [380, -250, 260]}, "goal_mm": [380, 250, 260], "params": {"agent": {"v_max": 100, "v_max": 200}}}"#
                .to_owned(),
            "/params/agent/v_max",
        ),
        (
            "/v1/scenarios/arm-paper/plan".to_owned(),
            r#"{"seed": 1, "seed": 2}"#.to_owned(),
            "/seed",
        ),
    ] {
        let r = call_raw(&app, "POST", &uri, Some(text.clone().into_bytes())).await;
        assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY, "{text}: {}", r.body);
        assert_eq!(r.body["pointer"], pointer, "{}", r.body);
    }
}

/// Item 8: coordinates are bounded before a motion is built from them (a shuttle from 1e308
/// to −1e308 was answered with a pointer that is no request field), ids by characters.
#[tokio::test]
async fn huge_coordinates_and_long_ids_are_named_as_the_request_names_them() {
    let app = router(state(quick()));
    let mut body = arm_paper();
    body["obstacles"] = json!([{"center_mm": [1e308, 0, 0], "radius_mm": 30,
        "motion": {"kind": "shuttle", "to_mm": [-1e308, 0, 0], "speed_mm_s": 100}}]);
    let r = call(&app, "POST", "/v1/plans", Some(body)).await;
    assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY, "{}", r.body);
    assert_eq!(r.body["pointer"], "/obstacles/0/center_mm/0", "{}", r.body);
    let mut body = arm_paper();
    body["obstacles"] = json!([{"center_mm": [400, 0, 300], "radius_mm": 30,
        "motion": {"kind": "shuttle", "to_mm": [-1e300, 0, 0], "speed_mm_s": 100}}]);
    let r = call(&app, "POST", "/v1/plans", Some(body)).await;
    assert_eq!(
        r.body["pointer"], "/obstacles/0/motion/to_mm/0",
        "{}",
        r.body
    );
    let mut body = arm_paper();
    body["safety_margin_mm"] = json!(1e308);
    let r = call(&app, "POST", "/v1/plans", Some(body)).await;
    assert_eq!(r.body["pointer"], "/safety_margin_mm", "{}", r.body);
    let created = call(&app, "POST", "/v1/sessions", Some(sweep())).await;
    let id = created.body["session_id"].as_str().expect("id").to_owned();
    // 64 characters of two bytes each is an id; 65 is not.
    for (n, t, ok) in [(64, 0.02, true), (65, 0.04, false)] {
        let step = json!({"t_s": t, "obstacles": [
            {"id": "é".repeat(n), "center_mm": [0, 0, 1500], "radius_mm": 5}
        ]});
        let r = call(&app, "POST", &format!("/v1/sessions/{id}/step"), Some(step)).await;
        assert_eq!(r.status.is_success(), ok, "{n}: {}", r.body);
        if !ok {
            assert_eq!(r.body["pointer"], "/obstacles/0/id", "{}", r.body);
        }
    }
}

/// Item 3: fresh ids on steps a microsecond apart leave at most the tracker's cap, and the
/// tracks are forgotten after the steps their forget time holds whatever the client's clock.
#[tokio::test]
async fn tracks_stay_bounded_on_a_fast_client_clock() {
    let app = router(state(quick()));
    let created = call(&app, "POST", "/v1/sessions", Some(sweep())).await;
    let id = created.body["session_id"].as_str().expect("id").to_owned();
    let uri = format!("/v1/sessions/{id}/step");
    let mut most = 0;
    for k in 0..40 {
        let obstacles: Vec<Value> = (0..256)
            .map(|i| {
                json!({"id": format!("{k}-{i}"), "center_mm": [-600 + i, 600, 1200], "radius_mm": 5})
            })
            .collect();
        let step = json!({"t_s": 1e-6 * (k + 1) as f64, "obstacles": obstacles});
        let r = call(&app, "POST", &uri, Some(step)).await;
        assert_eq!(r.status, StatusCode::OK, "{}", r.body);
        most = most.max(r.body["tracked"].as_u64().expect("tracked"));
    }
    assert_eq!(most, armplan::online::track::MAX_TRACKS as u64);
    // 0.5 s at 20 ms is 25 periods: after 26 more steps without them, none is left.
    let mut last = Value::Null;
    for k in 0..26 {
        let step = json!({"t_s": 1e-4 + 1e-6 * k as f64});
        last = call(&app, "POST", &uri, Some(step)).await.body;
    }
    assert_eq!(last["tracked"], 0, "{last}");
}

/// Item 8: the state document is paged: bounded by default, `from` / `limit` walk it, bad
/// pages are 422s naming the parameter.
#[tokio::test]
async fn the_state_document_is_paged() {
    let app = router(state(quick()));
    let created = call(&app, "POST", "/v1/sessions", Some(sweep())).await;
    let id = created.body["session_id"].as_str().expect("id").to_owned();
    let mut t = 0.0;
    for _ in 0..30 {
        t += 0.02;
        let r = call(
            &app,
            "POST",
            &format!("/v1/sessions/{id}/step"),
            Some(json!({"t_s": t})),
        )
        .await;
        assert_eq!(r.status, StatusCode::OK, "{}", r.body);
    }
    let all = call(&app, "GET", &format!("/v1/sessions/{id}"), None)
        .await
        .body;
    assert_eq!(all["trajectory_total"], 31);
    assert_eq!(all["trajectory"].as_array().map(Vec::len), Some(31));
    assert!(all["trajectory_next"].is_null());
    let mut from = 0;
    let mut seen = Vec::new();
    loop {
        let page = call(
            &app,
            "GET",
            &format!("/v1/sessions/{id}?from={from}&limit=7"),
            None,
        )
        .await
        .body;
        assert_eq!(page["trajectory_from"], from);
        seen.extend(
            page["trajectory"]
                .as_array()
                .expect("points")
                .iter()
                .cloned(),
        );
        match page["trajectory_next"].as_u64() {
            Some(next) => from = next,
            None => break,
        }
    }
    assert_eq!(&seen, all["trajectory"].as_array().expect("points"));
    for (query, pointer) in [
        ("limit=0", "/limit"),
        ("limit=10001", "/limit"),
        ("from=-1", "/from"),
        ("page=2", "/page"),
        ("limit=5&limit=6", "/limit"),
    ] {
        let r = call(&app, "GET", &format!("/v1/sessions/{id}?{query}"), None).await;
        assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY, "{query}");
        assert_eq!(r.body["pointer"], pointer, "{query}: {}", r.body);
    }
}

/// Item 6: sessions reserve what they may hold against the server's session memory, and a
/// creation beyond it — or beyond the planning slots — is a 503 with Retry-After.
#[tokio::test]
async fn session_creations_are_admitted_by_memory_and_planning_slots() {
    let one = armplan::serve::sessions::session_bytes(0, armplan::online::MAX_EXECUTED_POINTS);
    let app = router(state(ServeConfig {
        session_bytes: one + one / 2,
        ..quick()
    }));
    let r = call(&app, "POST", "/v1/sessions", Some(sweep())).await;
    assert_eq!(r.status, StatusCode::CREATED, "{}", r.body);
    let r = call(&app, "POST", "/v1/sessions", Some(sweep())).await;
    assert_eq!(r.status, StatusCode::SERVICE_UNAVAILABLE, "{}", r.body);
    assert_eq!(r.body["code"], "OVERLOADED");
    assert!(r.retry_after.is_some());
    assert!(
        r.body["detail"]
            .as_str()
            .expect("detail")
            .contains("--session-bytes")
    );
    // One planning slot, no queue, held by a plan at a closed gate: a creation is refused
    // while the gate is closed (it does not wait for the slot: a wait would never end here).
    let gate = armplan::serve::hooks::Gate::new();
    let mut held = AppState::new(
        ServeConfig {
            concurrency: 1,
            queue: 0,
            default_time_budget_ms: 30_000,
            ..ServeConfig::default()
        },
        Vec::new(),
    )
    .expect("state");
    held.hooks.gate = Some(gate.clone());
    let app = router(Arc::new(held));
    let slow = {
        let app = app.clone();
        tokio::spawn(async move { call(&app, "POST", "/v1/plans", Some(arm_paper())).await })
    };
    while gate.reached() < 1 {
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
    let r = call(&app, "POST", "/v1/sessions", Some(sweep())).await;
    assert_eq!(r.status, StatusCode::SERVICE_UNAVAILABLE, "{}", r.body);
    assert_eq!(gate.reached(), 1, "the creation did not plan");
    gate.open();
    assert_eq!(slow.await.expect("slow plan").status, StatusCode::OK);
}

async fn ws_connect(
    addr: std::net::SocketAddr,
    id: &str,
) -> tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>> {
    let (socket, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/v1/sessions/{id}/ws"))
        .await
        .expect("upgrade");
    socket
}

/// The reason of the close frame `socket` gets within a few seconds.
async fn closed_because(
    socket: &mut tokio_tungstenite::WebSocketStream<
        tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>,
    >,
) -> String {
    use tokio_tungstenite::tungstenite::Message;
    let wait = async {
        while let Some(m) = socket.next().await {
            match m {
                Ok(Message::Close(frame)) => {
                    return frame.map(|f| f.reason.to_string()).unwrap_or_default();
                }
                Ok(_) => continue,
                Err(e) => return format!("error: {e}"),
            }
        }
        "ended without a close frame".to_owned()
    };
    tokio::time::timeout(Duration::from_secs(5), wait)
        .await
        .expect("closed within 5 s")
}

/// Item 4: one socket per session — a newer one replaces it, the session's end closes it —
/// and upgrade errors are problem documents with their status.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_has_one_socket_closed_when_it_ends() {
    use tokio_tungstenite::tungstenite::Message;
    let addr = crate::real_server(quick()).await;
    let client = post_once(addr, "/v1/sessions", &sweep()).await;
    let id = client["session_id"].as_str().expect("id").to_owned();
    let mut first = ws_connect(addr, &id).await;
    first
        .send(Message::Text(json!({"t_s": 0.02}).to_string().into()))
        .await
        .expect("send");
    let reply = first.next().await.expect("a reply").expect("ok");
    assert!(reply.to_text().expect("text").contains("\"status\""));
    let mut second = ws_connect(addr, &id).await;
    assert!(closed_because(&mut first).await.contains("newer socket"));
    // The newer one serves the session, until the session is deleted.
    second
        .send(Message::Text(json!({"t_s": 0.04}).to_string().into()))
        .await
        .expect("send");
    let reply = second.next().await.expect("a reply").expect("ok");
    assert!(
        reply.to_text().expect("text").contains("\"status\""),
        "{reply:?}"
    );
    let (status, _) = crate::http_once(
        addr,
        &format!("DELETE /v1/sessions/{id} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n"),
    )
    .await;
    assert!(status.starts_with("HTTP/1.1 204"), "{status}");
    assert!(closed_because(&mut second).await.contains("ended"));
    // Without the upgrade's headers: a problem document with the upgrade's status; an
    // unknown session: 404 whatever the headers.
    let created = post_once(addr, "/v1/sessions", &sweep()).await;
    let id = created["session_id"].as_str().expect("id").to_owned();
    let (status, body) = crate::http_once(
        addr,
        &format!("GET /v1/sessions/{id}/ws HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n"),
    )
    .await;
    assert!(status.starts_with("HTTP/1.1 4"), "{status}");
    let p: Value = serde_json::from_str(&body).expect("a problem document");
    assert_eq!(p["code"], "INVALID_REQUEST", "{p}");
    let (status, body) = crate::http_once(
        addr,
        "GET /v1/sessions/nope/ws HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n",
    )
    .await;
    assert!(status.starts_with("HTTP/1.1 404"), "{status}");
    let p: Value = serde_json::from_str(&body).expect("a problem document");
    assert_eq!(p["code"], "NOT_FOUND", "{p}");
}

async fn post_once(addr: std::net::SocketAddr, uri: &str, body: &Value) -> Value {
    let body = body.to_string();
    let (status, text) = crate::http_once(
        addr,
        &format!(
            "POST {uri} HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
            body.len()
        ),
    )
    .await;
    assert!(status.starts_with("HTTP/1.1 2"), "{status}: {text}");
    serde_json::from_str(&text).expect("JSON")
}

/// Item 7: at the connection cap, a connection that has not sent a whole head makes room for
/// a new one, so prompt clients are served while slow clients keep reconnecting.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn prompt_clients_are_served_beside_reconnecting_slow_clients() {
    use tokio::io::AsyncWriteExt;
    let addr = crate::real_server(ServeConfig {
        max_connections: 16,
        header_timeout_s: 30.0,
        ..quick()
    })
    .await;
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    // Four attackers, each opening a connection every 2 ms, sending half a head and never
    // closing it: more than the cap, all the time.
    let mut attackers = Vec::new();
    for _ in 0..4 {
        let stop = Arc::clone(&stop);
        attackers.push(tokio::spawn(async move {
            let mut held = Vec::new();
            while !stop.load(std::sync::atomic::Ordering::Relaxed) && held.len() < 2000 {
                if let Ok(mut s) = tokio::net::TcpStream::connect(addr).await {
                    let _ = s.write_all(b"GET /healthz HTTP/1.1\r\nHo").await;
                    held.push(s);
                }
                tokio::time::sleep(Duration::from_millis(2)).await;
            }
        }));
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut served = 0;
    for _ in 0..40 {
        let (status, _) = crate::http_once(
            addr,
            "GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n",
        )
        .await;
        served += usize::from(status.starts_with("HTTP/1.1 200"));
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    for a in attackers {
        let _ = a.await;
    }
    assert!(
        served >= 36,
        "{served} of 40 probes served beside the slow clients"
    );
}

/// Item 4: pings do not keep a session's socket: without a step for the session's idle time
/// it is closed, and its slot freed for the next upgrade.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_socket_kept_alive_by_pings_alone_is_closed_after_the_idle_time() {
    use tokio_tungstenite::tungstenite::Message;
    let addr = crate::real_server(ServeConfig {
        session_idle_s: 0.6,
        max_sessions: 1,
        ..quick()
    })
    .await;
    let created = post_once(addr, "/v1/sessions", &sweep()).await;
    let id = created["session_id"].as_str().expect("id").to_owned();
    let mut socket = ws_connect(addr, &id).await;
    let pinging = async {
        loop {
            if socket.send(Message::Ping(vec![1].into())).await.is_err() {
                return;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    };
    let _ = tokio::time::timeout(Duration::from_millis(300), pinging).await;
    // Closed for being idle (the pings do not count as use), however long that took.
    let reason = closed_because(&mut socket).await;
    assert!(
        reason.contains("idle") || reason.contains("ended"),
        "{reason}"
    );
    // The one slot is free: a new session and its socket are served.
    tokio::time::sleep(Duration::from_millis(700)).await;
    let created = post_once(addr, "/v1/sessions", &sweep()).await;
    let id = created["session_id"].as_str().expect("id").to_owned();
    let mut socket = ws_connect(addr, &id).await;
    socket
        .send(Message::Text(json!({"t_s": 0.02}).to_string().into()))
        .await
        .expect("send");
    let reply = socket.next().await.expect("a reply").expect("ok");
    assert!(reply.to_text().expect("text").contains("\"status\""));
}

/// Mutations of the bundled scenario files and of the bundled URDF: parsed, or an error
/// naming what is wrong — never a panic (the stable toolchain's share of `fuzz/`).
#[test]
fn mutated_scenario_files_and_urdfs_are_refused_or_read_never_a_panic() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(34);
    for (name, text) in armplan::scenario::BUNDLED {
        for _ in 0..40 {
            let bytes = mutate(&mut rng, text.as_bytes());
            let Ok(mutated) = std::str::from_utf8(&bytes) else {
                continue;
            };
            let parsed = std::panic::catch_unwind(|| {
                armplan::scenario::Scenario::parse(&format!("{name}.toml"), mutated).map(|_| ())
            });
            let Ok(result) = parsed else {
                panic!("parsing a mutation of {name} panicked:\n{mutated}");
            };
            if let Err(e) = result {
                assert!(!e.to_string().is_empty());
            }
        }
    }
    for _ in 0..60 {
        let bytes = mutate(&mut rng, armplan::robot::BUNDLED_URDF.as_bytes());
        let Ok(mutated) = std::str::from_utf8(&bytes) else {
            continue;
        };
        let loaded = std::panic::catch_unwind(|| {
            armplan::robot::Robot::from_urdf_str("mutated.urdf", mutated, None).map(|_| ())
        });
        assert!(loaded.is_ok(), "loading a mutated URDF panicked");
    }
}

/// Large bodies go out on the bulk lane: whole, with their `Content-Length`, and two
/// concurrent downloads together no faster than the lane's rate (so that clients downloading
/// megabytes cannot take the CPU from the control loops).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn large_bodies_are_paced_on_the_bulk_lane_and_arrive_whole() {
    let addr = crate::real_server(ServeConfig {
        bulk_mib_per_s: 8.0,
        ..quick()
    })
    .await;
    let mut body = arm_paper();
    body["sample_period_s"] = json!(0.001);
    body["velocity_scaling"] = json!(0.1);
    let plan = post_once(addr, "/v1/plans", &body).await;
    let plan_id = plan["plan_id"].as_str().expect("plan_id").to_owned();
    let get = |addr, plan_id: String| async move {
        use tokio::io::{AsyncReadExt, AsyncWriteExt};
        let mut stream = tokio::net::TcpStream::connect(addr).await.expect("connect");
        let request =
            format!("GET /v1/plans/{plan_id} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n");
        stream.write_all(request.as_bytes()).await.expect("write");
        let mut out = Vec::new();
        stream.read_to_end(&mut out).await.expect("read");
        String::from_utf8(out).expect("UTF-8")
    };
    let started = std::time::Instant::now();
    let (a, b) = tokio::join!(get(addr, plan_id.clone()), get(addr, plan_id));
    let took_s = started.elapsed().as_secs_f64();
    let mut total = 0;
    for reply in [a, b] {
        let (head, text) = reply.split_once("\r\n\r\n").expect("a head");
        assert!(head.starts_with("HTTP/1.1 200"), "{head}");
        let length: usize = head
            .lines()
            .find_map(|l| l.strip_prefix("content-length: "))
            .and_then(|v| v.parse().ok())
            .expect("a Content-Length, not chunked encoding");
        assert_eq!(text.len(), length);
        let got: Value = serde_json::from_str(text).expect("the whole JSON");
        assert_eq!(got["plan_id"], plan["plan_id"]);
        assert_eq!(got["trajectory"], plan["trajectory"]);
        total += length;
    }
    // Beyond the lane's banked burst, the bytes go at its rate (and a lane this slow is
    // seconds behind what loopback would do unpaced).
    let paid = total.saturating_sub(armplan::serve::bulk::BURST_BYTES) as f64;
    assert!(total > 3 << 20, "a large plan: {total} bytes");
    assert!(
        took_s >= 0.9 * paid / (8.0 * 1048576.0),
        "{total} bytes in {took_s:.2} s"
    );
}
