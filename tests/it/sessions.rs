//! Online sessions over HTTP (`oneshot` on the router) and WebSocket (a real server).

use std::sync::Arc;

use armplan::serve::{AppState, ServeConfig, router};
use axum::body::Body;
use axum::http::{Request, StatusCode, header};
use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use tower::ServiceExt;

fn state(config: ServeConfig) -> Arc<AppState> {
    Arc::new(AppState::new(config, Vec::new()).expect("state"))
}

/// Until the planner thread has answered every plan the steps asked for (a condition,
/// however long the machine takes).
async fn settled(state: &AppState) {
    while state.sessions.plans_unanswered() > 0 {
        tokio::time::sleep(std::time::Duration::from_millis(1)).await;
    }
}

async fn call(
    app: &axum::Router,
    method: &str,
    uri: &str,
    body: Option<Value>,
) -> (StatusCode, String, Value) {
    let mut req = Request::builder().method(method).uri(uri);
    let body = match body {
        Some(v) => {
            req = req.header(header::CONTENT_TYPE, "application/json");
            Body::from(v.to_string())
        }
        None => Body::empty(),
    };
    let response = app
        .clone()
        .oneshot(req.body(body).expect("request"))
        .await
        .expect("infallible");
    let status = response.status();
    let content_type = response
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or_default()
        .to_owned();
    let bytes = crate::body_bytes(response).await;
    let value = serde_json::from_slice(&bytes)
        .unwrap_or_else(|_| Value::String(String::from_utf8_lossy(&bytes).into_owned()));
    (status, content_type, value)
}

/// The tool tip across the front of the arm, the tool down.
fn sweep() -> Value {
    json!({
        "start": {"tcp_mm": [380, -250, 260]},
        "goal_mm": [380, 250, 260]
    })
}

#[tokio::test]
async fn a_session_is_created_stepped_to_the_goal_described_and_ended() {
    let app = router(state(ServeConfig::default()));
    let (status, _, created) = call(&app, "POST", "/v1/sessions", Some(sweep())).await;
    assert_eq!(status, StatusCode::CREATED, "{created}");
    let id = created["session_id"].as_str().expect("id").to_owned();
    assert_eq!(created["joint_names"].as_array().map(Vec::len), Some(6));
    assert!(
        !created["global_path_mm"]
            .as_array()
            .expect("path")
            .is_empty()
    );
    assert!(
        !created["key_nodes_mm"]
            .as_array()
            .expect("nodes")
            .is_empty()
    );
    let period = created["period_s"].as_f64().expect("period");
    let mut joints = created["joints_rad"].clone();
    let mut last = Value::Null;
    let mut t = 0.0;
    let mut seen_hold = false;
    for k in 0..1500 {
        // A box in the middle of the sweep for the first second, reported by id.
        let obstacles = if k < 50 {
            json!([{"id": "box", "center_mm": [380, 0, 330], "radius_mm": 40, "velocity_mm_s": [0, 0, 0]}])
        } else {
            json!([])
        };
        let (status, _, step) = call(
            &app,
            "POST",
            &format!("/v1/sessions/{id}/step"),
            Some(json!({"t_s": t, "joints_rad": joints, "obstacles": obstacles})),
        )
        .await;
        assert_eq!(status, StatusCode::OK, "{step}");
        assert!((step["t_s"].as_f64().expect("t") - (t + period)).abs() < 1e-12);
        seen_hold |= step["status"] == "holding";
        // A reason always comes with its class, and a hold always with a reason.
        assert_eq!(
            step["reason"].is_null(),
            step["reason_code"].is_null(),
            "{step}"
        );
        if step["status"] == "holding" {
            assert!(step["reason_code"].is_string(), "{step}");
        }
        joints = step["joints_rad"].clone();
        t += period;
        let done = step["status"] == "arrived"
            && step["velocities_rad_s"]
                .as_array()
                .expect("v")
                .iter()
                .all(|v| v.as_f64() == Some(0.0));
        last = step;
        if done {
            break;
        }
    }
    assert_eq!(last["status"], "arrived", "{last}");
    let tcp = last["tcp_mm"].as_array().expect("tcp");
    for (k, goal) in [380.0, 250.0, 260.0].iter().enumerate() {
        assert!((tcp[k].as_f64().expect("mm") - goal).abs() < 0.1, "{tcp:?}");
    }
    let _ = seen_hold;
    let (status, _, state) = call(&app, "GET", &format!("/v1/sessions/{id}"), None).await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(state["status"], "arrived");
    let points = state["trajectory"].as_array().expect("trajectory");
    assert_eq!(
        points.len(),
        state["steps"].as_u64().expect("steps") as usize + 1
    );
    let (status, content_type, csv) = call(
        &app,
        "GET",
        &format!("/v1/sessions/{id}/trajectory.csv"),
        None,
    )
    .await;
    assert_eq!(status, StatusCode::OK);
    assert!(content_type.starts_with("text/csv"), "{content_type}");
    assert_eq!(
        csv.as_str().expect("text").lines().count(),
        points.len() + 1
    );
    let (status, _, _) = call(&app, "DELETE", &format!("/v1/sessions/{id}"), None).await;
    assert_eq!(status, StatusCode::NO_CONTENT);
    let (status, _, p) = call(&app, "GET", &format!("/v1/sessions/{id}"), None).await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    assert_eq!(p["code"], "NOT_FOUND");
}

/// A new goal halfway, behind a box observed on the way to it for good: the session asks for
/// a new global path, made by the server's planner thread between the steps and adopted by a
/// later step, and arrives at the new goal clear of the box.
#[tokio::test]
async fn a_new_goal_is_replanned_by_the_planner_thread_and_reached() {
    let state = state(ServeConfig::default());
    let app = router(Arc::clone(&state));
    let (status, _, created) = call(&app, "POST", "/v1/sessions", Some(sweep())).await;
    assert_eq!(status, StatusCode::CREATED, "{created}");
    let id = created["session_id"].as_str().expect("id").to_owned();
    let period = created["period_s"].as_f64().expect("period");
    let mut joints = created["joints_rad"].clone();
    let (mut t, mut replans, mut last) = (0.0, 0, Value::Null);
    let goal = [300.0, 250.0, 400.0];
    for k in 0..3000 {
        let obstacles = json!([{"id": "box", "center_mm": [340, 125, 330], "radius_mm": 50}]);
        let mut body = json!({"t_s": t, "joints_rad": joints, "obstacles": obstacles});
        if k == 25 {
            body["goal_mm"] = json!(goal);
        }
        let (status, _, step) =
            call(&app, "POST", &format!("/v1/sessions/{id}/step"), Some(body)).await;
        assert_eq!(status, StatusCode::OK, "{step}");
        replans += usize::from(step["replanned"] == true);
        joints = step["joints_rad"].clone();
        t += period;
        let arrived = step["status"] == "arrived";
        last = step;
        if arrived {
            break;
        }
        // The plans this step asked for made before the next step, however long the
        // machine takes: the step after adopts them.
        settled(&state).await;
    }
    assert_eq!(last["status"], "arrived", "{last}");
    assert!(replans > 0, "a step adopted the planner thread's plan");
    let tcp = last["tcp_mm"].as_array().expect("tcp");
    for (k, goal) in goal.iter().enumerate() {
        assert!((tcp[k].as_f64().expect("mm") - goal).abs() < 0.1, "{tcp:?}");
    }
    let c = last["clearance_mm"].as_f64().unwrap_or(f64::INFINITY);
    assert!(c > 0.0, "{last}");
}

/// The commands of the goal-change session above, stepped as fast as the client can
/// (`settle`: false) or waiting for the planner thread after each step (true).
async fn goal_change_commands(settle: bool) -> Vec<Value> {
    let state = state(ServeConfig::default());
    let app = router(Arc::clone(&state));
    let (_, _, created) = call(&app, "POST", "/v1/sessions", Some(sweep())).await;
    let id = created["session_id"].as_str().expect("id").to_owned();
    let period = created["period_s"].as_f64().expect("period");
    let mut joints = created["joints_rad"].clone();
    let mut commands = Vec::new();
    let mut t = 0.0;
    for k in 0..400 {
        let obstacles = json!([{"id": "box", "center_mm": [340, 125, 330], "radius_mm": 50}]);
        let mut body = json!({"t_s": t, "joints_rad": joints, "obstacles": obstacles});
        if k == 25 {
            body["goal_mm"] = json!([300.0, 250.0, 400.0]);
        }
        let (status, _, step) =
            call(&app, "POST", &format!("/v1/sessions/{id}/step"), Some(body)).await;
        assert_eq!(status, StatusCode::OK, "{step}");
        joints = step["joints_rad"].clone();
        t += period;
        commands.push(json!([
            step["joints_rad"],
            step["status"],
            step["replanned"]
        ]));
        if settle {
            settled(&state).await;
        }
    }
    commands
}

#[tokio::test]
async fn the_same_steps_give_the_same_commands_however_the_planner_thread_keeps_up() {
    // Every plan a step asks for is adopted by the next step: waited for, or made by that
    // step itself when the planner thread has not got to it.
    let waited = goal_change_commands(true).await;
    let raced = goal_change_commands(false).await;
    assert!(waited.iter().any(|c| c[2] == true), "a plan was adopted");
    for (k, (a, b)) in waited.iter().zip(&raced).enumerate() {
        assert_eq!(a, b, "step {k}");
    }
}

#[tokio::test]
async fn bad_sessions_and_steps_are_problems_with_pointers() {
    let app = router(state(ServeConfig::default()));
    let (status, ct, p) = call(
        &app,
        "POST",
        "/v1/sessions/nope/step",
        Some(json!({"t_s": 0})),
    )
    .await;
    assert_eq!(
        (status, ct.as_str()),
        (StatusCode::NOT_FOUND, "application/problem+json")
    );
    assert_eq!(p["code"], "NOT_FOUND");
    let mut bad = sweep();
    bad["planner"] = json!("rrt-star");
    let (status, _, p) = call(&app, "POST", "/v1/sessions", Some(bad)).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(p["pointer"], "/planner");
    let mut bad = sweep();
    bad["period_s"] = json!(5);
    let (_, _, p) = call(&app, "POST", "/v1/sessions", Some(bad)).await;
    assert_eq!(p["pointer"], "/period_s", "{p}");
    for ms in [0, 1001] {
        let mut bad = sweep();
        bad["replan_budget_ms"] = json!(ms);
        let (status, _, p) = call(&app, "POST", "/v1/sessions", Some(bad)).await;
        assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{ms}: {p}");
        assert_eq!(p["pointer"], "/replan_budget_ms", "{p}");
    }
    // The speed bound for tracks: out of range, not finite or the wrong type, refused by name.
    for v in [json!(-1.0), json!(5001.0), json!(1e308), json!("fast")] {
        let mut bad = sweep();
        bad["track_speed_bound_mm_s"] = v.clone();
        let (status, _, p) = call(&app, "POST", "/v1/sessions", Some(bad)).await;
        assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{v}: {p}");
        assert!(
            p["pointer"] == "/track_speed_bound_mm_s"
                || p["detail"].to_string().contains("track_speed_bound_mm_s"),
            "{v}: {p}"
        );
    }
    let mut bounded = sweep();
    bounded["track_speed_bound_mm_s"] = json!(1600.0);
    let (status, _, created) = call(&app, "POST", "/v1/sessions", Some(bounded)).await;
    assert_eq!(status, StatusCode::CREATED, "{created}");
    // The server's default budget, and a request's own.
    let (_, _, created) = call(&app, "POST", "/v1/sessions", Some(sweep())).await;
    assert_eq!(created["replan_budget_ms"], 250, "{created}");
    let mut longer = sweep();
    longer["replan_budget_ms"] = json!(500);
    let (status, _, created) = call(&app, "POST", "/v1/sessions", Some(longer)).await;
    assert_eq!(status, StatusCode::CREATED, "{created}");
    assert_eq!(created["replan_budget_ms"], 500, "{created}");
    let mut backwards = sweep();
    backwards["obstacles"] = json!([{"center_mm": [600, 0, 300], "radius_mm": 30,
        "motion": {"kind": "waypoints", "times_s": [1.0, 0.5], "points_mm": [[500, 0, 300], [400, 0, 300]]}}]);
    let (status, _, p) = call(&app, "POST", "/v1/sessions", Some(backwards)).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(p["pointer"], "/obstacles/0/motion/times_s/1", "{p}");
    let mut inside = sweep();
    inside["obstacles"] = json!([{"center_mm": [380, -250, 260], "radius_mm": 30}]);
    let (status, _, p) = call(&app, "POST", "/v1/sessions", Some(inside)).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(p["code"], "START_IN_COLLISION", "{p}");

    let (_, _, created) = call(&app, "POST", "/v1/sessions", Some(sweep())).await;
    let id = created["session_id"].as_str().expect("id").to_owned();
    let step = |body: Value| {
        let app = app.clone();
        let id = id.clone();
        async move { call(&app, "POST", &format!("/v1/sessions/{id}/step"), Some(body)).await }
    };
    let (status, _, _) = step(json!({"t_s": 0.0})).await;
    assert_eq!(status, StatusCode::OK);
    for (body, pointer) in [
        (json!({"t_s": 0.0}), "/t_s"),
        (json!({"t_s": 0.02, "joints_rad": [0, 0, 0]}), "/joints_rad"),
        (
            json!({"t_s": 0.02, "joints_rad": [3, 3, 3, 3, 3, 3]}),
            "/joints_rad/0",
        ),
        (
            json!({"t_s": 0.02, "obstacles": [{"id": "a", "center_mm": [1, 2], "radius_mm": 5}]}),
            "/obstacles/0/center_mm",
        ),
        (
            json!({"t_s": 0.02, "obstacles": [{"id": "a", "center_mm": [1, 2, 3], "radius_mm": -5}]}),
            "/obstacles/0/radius_mm",
        ),
        (
            json!({"t_s": 0.02, "obstacles": [{"id": "", "center_mm": [1, 2, 3], "radius_mm": 5}]}),
            "/obstacles/0/id",
        ),
        (json!({"t_s": 0.02, "goal_mm": [1, 2]}), "/goal_mm"),
        (json!({"t_s": 0.02, "surprise": 1}), "/surprise"),
        // Observed shapes: as a plan's obstacles are.
        (
            json!({"t_s": 0.02, "obstacles": [{"id": "a", "center_mm": [1, 2, 3], "shape": "box"}]}),
            "/obstacles/0/size_mm",
        ),
        (
            json!({"t_s": 0.02, "obstacles": [{"id": "a", "center_mm": [1, 2, 3], "shape": "disc",
                "radius_mm": 5}]}),
            "/obstacles/0/shape",
        ),
        (
            json!({"t_s": 0.02, "obstacles": [{"id": "a", "center_mm": [1, 2, 3], "shape": "box",
                "size_mm": [20000, 100, 100]}]}),
            "/obstacles/0/shape",
        ),
        // A mesh's rows are 3 numbers; a triangle names existing vertices.
        (
            json!({"t_s": 0.02, "obstacles": [{"id": "m", "center_mm": [1, 2, 3], "shape": "mesh",
                "vertices_mm": [[0, 0, 0], [1, 0]], "triangles": [[0, 1, 2]]}]}),
            "/obstacles/0/vertices_mm/1",
        ),
        (
            json!({"t_s": 0.02, "obstacles": [{"id": "m", "center_mm": [1, 2, 3], "shape": "mesh",
                "vertices_mm": [[0, 0, 0], [100, 0, 0], [0, 100, 0], [0, 0, 100]],
                "triangles": [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 4]]}]}),
            "/obstacles/0/triangles/3",
        ),
        // Positional objects: what a derived reader would take in field order.
        (
            json!({"t_s": 0.02, "obstacles": [["a", [1, 2, 3], 5]]}),
            "/obstacles/0",
        ),
        (json!([0.02]), ""),
    ] {
        let (status, _, p) = step(body.clone()).await;
        assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{body}: {p}");
        assert_eq!(p["code"], "INVALID_REQUEST");
        assert_eq!(p["pointer"], pointer, "{body}: {p}");
    }
    // A box seen at the arm's tool holds it (tracked as the box it is), and the session
    // reports it as a track.
    let (_, _, now) = step(json!({"t_s": 0.02})).await;
    let tcp = now["tcp_mm"].clone();
    let (status, _, out) = step(json!({"t_s": 0.04, "obstacles": [{"id": "crate",
        "center_mm": [tcp[0], tcp[1], tcp[2].as_f64().expect("z") + 60.0], "shape": "box",
        "size_mm": [80, 80, 80], "quaternion_xyzw": [0, 0, 0.38268343, 0.92387953]}]}))
    .await;
    assert_eq!(status, StatusCode::OK, "{out}");
    assert_ne!(out["status"], "moving", "{out}");
    // The same crate seen as a mesh (a tetrahedron about the tool) holds it too.
    let (status, _, out) = step(json!({"t_s": 0.06, "obstacles": [{"id": "crate",
        "center_mm": [tcp[0], tcp[1], tcp[2].as_f64().expect("z") + 60.0], "shape": "mesh",
        "vertices_mm": [[-80, -80, -60], [80, -80, -60], [0, 90, -60], [0, 0, 80]],
        "triangles": [[0, 1, 2], [0, 1, 3], [1, 2, 3], [0, 2, 3]]}]}))
    .await;
    assert_eq!(status, StatusCode::OK, "{out}");
    assert_ne!(out["status"], "moving", "{out}");
    // NaN is not JSON: a malformed body.
    let (status, _, _) = call(
        &app,
        "POST",
        &format!("/v1/sessions/{id}/step"),
        Some(Value::String("{\"t_s\": NaN}".into())),
    )
    .await;
    assert!(status == StatusCode::BAD_REQUEST || status == StatusCode::UNPROCESSABLE_ENTITY);
}

#[tokio::test]
async fn the_session_limit_answers_503_and_idle_sessions_are_removed() {
    let app = router(state(ServeConfig {
        max_sessions: 2,
        session_idle_s: 0.3,
        ..ServeConfig::default()
    }));
    for _ in 0..2 {
        let (status, _, _) = call(&app, "POST", "/v1/sessions", Some(sweep())).await;
        assert_eq!(status, StatusCode::CREATED);
    }
    let (status, _, p) = call(&app, "POST", "/v1/sessions", Some(sweep())).await;
    assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE);
    assert_eq!(p["code"], "OVERLOADED");
    tokio::time::sleep(std::time::Duration::from_millis(400)).await;
    let (status, _, created) = call(&app, "POST", "/v1/sessions", Some(sweep())).await;
    assert_eq!(
        status,
        StatusCode::CREATED,
        "the idle ones were removed: {created}"
    );
    let (status, _, _) = call(&app, "GET", "/v1/sessions/session-00000001", None).await;
    assert_eq!(status, StatusCode::NOT_FOUND);
}

/// Sends `message` as a WebSocket text message; the JSON reply.
async fn ws_exchange<S>(ws: &mut tokio_tungstenite::WebSocketStream<S>, message: Value) -> Value
where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin,
{
    use tokio_tungstenite::tungstenite::Message;
    ws.send(Message::Text(message.to_string().into()))
        .await
        .expect("send");
    let reply = ws.next().await.expect("a reply").expect("ok");
    serde_json::from_str(reply.to_text().expect("text")).expect("JSON")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_controller_streams_steps_over_a_websocket() {
    let (tx, rx) = tokio::sync::oneshot::channel();
    tokio::spawn(armplan::serve::serve(
        "127.0.0.1:0".parse().expect("addr"),
        state(ServeConfig::default()),
        move |addr| {
            let _ = tx.send(addr);
        },
    ));
    let addr = rx.await.expect("binds");
    let client = reqwest_free_post(addr, "/v1/sessions", &sweep().to_string()).await;
    let created: Value = serde_json::from_str(&client).unwrap_or_else(|e| panic!("{e}: {client}"));
    let id = created["session_id"].as_str().expect("id").to_owned();
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/v1/sessions/{id}/ws"))
        .await
        .expect("upgrade");
    let mut t = 0.0;
    let mut last = Value::Null;
    for _ in 0..60 {
        last = ws_exchange(&mut ws, json!({"t_s": t})).await;
        assert!(last["joints_rad"].is_array(), "{last}");
        t += 0.02;
    }
    assert_eq!(last["status"], "moving");
    // A bad message gets a problem document on the same socket, which stays open.
    let p = ws_exchange(&mut ws, json!({"t_s": 0.0})).await;
    assert_eq!(p["status"], 422);
    assert_eq!(p["pointer"], "/t_s");
    let ok = ws_exchange(&mut ws, json!({"t_s": t})).await;
    assert!(ok["joints_rad"].is_array(), "{ok}");
    t += 0.02;
    // Messages are read straight into a step where they are well formed; what the step's
    // shape refuses is refused on the socket as over HTTP, with the pointer.
    for (bad, pointer) in [
        (
            json!({"t_s": t, "obstacles": [["hand", [400.0, 0.0, 300.0], 40.0]]}),
            "/obstacles/0",
        ),
        (
            json!({"t_s": t, "obstacles": [{"id": "hand", "center_mm": [400.0, 0.0], "radius_mm": 40.0}]}),
            "/obstacles/0/center_mm",
        ),
        (
            json!({"t_s": t, "goal_mm": [400.0, 0.0, 300.0, 1.0]}),
            "/goal_mm",
        ),
        (json!([t]), ""),
        (
            json!({"t_s": t, "obstacles": [{"id": "hand", "center_mm": [400.0, 0.0, 300.0], "radius_mm": 40.0, "colour": "red"}]}),
            "/obstacles/0/colour",
        ),
    ] {
        let p = ws_exchange(&mut ws, bad.clone()).await;
        assert_eq!(p["status"], 422, "{bad}: {p}");
        assert_eq!(p["pointer"], pointer, "{bad}: {p}");
    }
    let seen = ws_exchange(
        &mut ws,
        json!({"t_s": t, "obstacles": [{"id": "hand", "center_mm": [900.0, 900.0, 900.0], "radius_mm": 40.0, "velocity_mm_s": [0.0, 0.0, 0.0]}]}),
    )
    .await;
    assert!(seen["joints_rad"].is_array(), "{seen}");
    assert_eq!(seen["tracked"], 1, "{seen}");
    // No more sockets than the server keeps sessions: on a server keeping one, a second
    // socket is refused until the first closes.
    let (tx, rx) = tokio::sync::oneshot::channel();
    tokio::spawn(armplan::serve::serve(
        "127.0.0.1:0".parse().expect("addr"),
        state(ServeConfig {
            max_sessions: 1,
            ..ServeConfig::default()
        }),
        move |addr| {
            let _ = tx.send(addr);
        },
    ));
    let small = rx.await.expect("binds");
    let created: Value =
        serde_json::from_str(&reqwest_free_post(small, "/v1/sessions", &sweep().to_string()).await)
            .expect("created");
    let url = format!(
        "ws://{small}/v1/sessions/{}/ws",
        created["session_id"].as_str().expect("id")
    );
    let (first, _) = tokio_tungstenite::connect_async(&url)
        .await
        .expect("the first socket");
    assert!(
        tokio_tungstenite::connect_async(&url).await.is_err(),
        "a second socket is refused"
    );
    drop(first);
    let mut opened = false;
    for _ in 0..50 {
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
        if tokio_tungstenite::connect_async(&url).await.is_ok() {
            opened = true;
            break;
        }
    }
    assert!(opened, "a socket opens again once the first has closed");
    // An unknown session is refused before the upgrade.
    assert!(
        tokio_tungstenite::connect_async(format!("ws://{addr}/v1/sessions/nope/ws"))
            .await
            .is_err()
    );
}

/// One JSON POST on a fresh connection; the body.
async fn reqwest_free_post(addr: std::net::SocketAddr, path: &str, body: &str) -> String {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut stream = tokio::net::TcpStream::connect(addr).await.expect("connect");
    let request = format!(
        "POST {path} HTTP/1.1\r\nhost: x\r\ncontent-type: application/json\r\ncontent-length: {}\r\nconnection: close\r\n\r\n{body}",
        body.len()
    );
    stream.write_all(request.as_bytes()).await.expect("write");
    let mut out = Vec::new();
    let _ = stream.read_to_end(&mut out).await;
    let text = String::from_utf8_lossy(&out).into_owned();
    text.split_once("\r\n\r\n")
        .map(|(_, b)| b.to_owned())
        .unwrap_or_default()
}

/// Franka's Panda (seven joints) served next to the bundled arm.
fn with_panda() -> axum::Router {
    let dir = crate::fixture("panda");
    let options = armplan::robot::LoadOptions::with_package_paths(vec![dir.join("packages")]);
    let panda =
        armplan::robot::Robot::load_with(&dir.join("panda.urdf"), &options).expect("Panda loads");
    router(Arc::new(
        AppState::new(ServeConfig::default(), vec![("panda".to_owned(), panda)]).expect("state"),
    ))
}

/// A 422 at `pointer` saying seven joint values were expected.
fn wants_seven(status: StatusCode, p: &Value, pointer: &str) {
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{p}");
    assert_eq!(p["pointer"], pointer);
    let detail = p["detail"].as_str().expect("detail");
    assert!(detail.contains("must have 7 numbers"), "{p}");
}

#[tokio::test]
async fn a_seven_joint_arm_plans_and_steps_with_seven_joints_and_names_the_expected_length() {
    let app = with_panda();
    let (status, _, robot) = call(&app, "GET", "/v1/robots/panda", None).await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(robot["joints"].as_array().map(Vec::len), Some(7));
    let home = robot["home_rad"].clone();
    assert_eq!(home.as_array().map(Vec::len), Some(7));
    // A plan from the joints: seven per point.
    let plan = json!({
        "robot": "panda",
        "start": {"joints_rad": home},
        "goal_mm": [400, 150, 450],
    });
    let (status, _, done) = call(&app, "POST", "/v1/plans", Some(plan.clone())).await;
    assert_eq!(status, StatusCode::OK, "{done}");
    let points = done["joint_trajectory"]["points"]
        .as_array()
        .expect("points");
    assert!(
        points
            .iter()
            .all(|p| p["positions_rad"].as_array().map(Vec::len) == Some(7))
    );
    assert_eq!(
        done["joint_trajectory"]["joint_names"][2],
        json!("panda_joint3")
    );
    // Six joints for a seven-joint robot: 422 naming the field and the expected length.
    let mut six = plan.clone();
    six["start"]["joints_rad"] = json!([0.0, -0.78, 0.0, -2.35, 0.0, 1.57]);
    let (status, _, p) = call(&app, "POST", "/v1/plans", Some(six)).await;
    wants_seven(status, &p, "/start/joints_rad");
    // Eight is more than any robot armplan plans for: refused before the robot is looked up.
    let mut eight = plan.clone();
    eight["start"]["joints_rad"] = json!(vec![0.0; 8]);
    let (status, _, p) = call(&app, "POST", "/v1/plans", Some(eight)).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{p}");
    assert_eq!(p["pointer"], "/start/joints_rad");
    // A session: seven joints in and out; a step with six is a 422 with the pointer.
    let (status, _, created) = call(&app, "POST", "/v1/sessions", Some(plan)).await;
    assert_eq!(status, StatusCode::CREATED, "{created}");
    assert_eq!(created["joint_names"].as_array().map(Vec::len), Some(7));
    let id = created["session_id"].as_str().expect("id").to_owned();
    let step = format!("/v1/sessions/{id}/step");
    let (status, _, p) = call(
        &app,
        "POST",
        &step,
        Some(json!({"t_s": 0.0, "joints_rad": vec![0.0; 6]})),
    )
    .await;
    wants_seven(status, &p, "/joints_rad");
    let mut joints = created["joints_rad"].clone();
    let mut t = 0.0;
    let mut last = Value::Null;
    for _ in 0..1500 {
        let (status, _, out) = call(
            &app,
            "POST",
            &step,
            Some(json!({"t_s": t, "joints_rad": joints})),
        )
        .await;
        assert_eq!(status, StatusCode::OK, "{out}");
        assert_eq!(out["velocities_rad_s"].as_array().map(Vec::len), Some(7));
        joints = out["joints_rad"].clone();
        t += created["period_s"].as_f64().expect("period");
        let arrived = out["status"] == "arrived";
        last = out;
        if arrived {
            break;
        }
    }
    assert_eq!(last["status"], "arrived", "{last}");
}
