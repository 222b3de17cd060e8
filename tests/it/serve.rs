//! The HTTP service: every endpoint and error code over the router (`oneshot`), and a real
//! server on 127.0.0.1:0.

use std::sync::Arc;

use crate::{http_once, real_server};
use armplan::serve::hooks::{Gate, PlanningHooks};
use armplan::serve::{AppState, ServeConfig, router};
use axum::body::Body;
use axum::http::{Request, StatusCode, header};
use serde_json::{Value, json};
use tower::ServiceExt;

fn state(config: ServeConfig) -> Arc<AppState> {
    with_hooks(config, PlanningHooks::default())
}

/// A state whose planning tasks do what `hooks` say first.
fn with_hooks(config: ServeConfig, hooks: PlanningHooks) -> Arc<AppState> {
    let mut state = AppState::new(config, Vec::new()).expect("state");
    state.hooks = hooks;
    Arc::new(state)
}

/// Until `n` planning tasks wait at `gate` (a condition, however long the machine takes).
async fn reached(gate: &Gate, n: usize) {
    while gate.reached() < n {
        tokio::time::sleep(std::time::Duration::from_millis(1)).await;
    }
}

fn app() -> axum::Router {
    router(state(ServeConfig::default()))
}

/// The §5 arm scene as a request.
fn arm_paper_request(planner: &str) -> Value {
    json!({
        "start": {"tcp_mm": [110, -155, 230]},
        "goal_mm": [405, 185, 325],
        "obstacles": [
            {"center_mm": [435, 42, 375], "radius_mm": 30},
            {"center_mm": [475, 175, 350], "radius_mm": 30},
            {"center_mm": [530, -135, 295], "radius_mm": 30,
             "motion": {"kind": "shuttle", "to_mm": [180, -135, 295], "speed_mm_s": 160}}
        ],
        "planner": planner,
        "seed": 7
    })
}

/// The §5 request with the `sds` planner and `patch`'s top-level fields replaced.
fn patched(patch: &Value) -> Value {
    let mut body = arm_paper_request("sds");
    for (k, v) in patch.as_object().expect("patch") {
        body[k] = v.clone();
    }
    body
}

struct Reply {
    status: StatusCode,
    content_type: String,
    request_id: Option<String>,
    retry_after: Option<String>,
    body: Vec<u8>,
}

impl Reply {
    /// A 200; its JSON body.
    fn ok(&self) -> Value {
        assert_eq!(
            self.status,
            StatusCode::OK,
            "{}",
            String::from_utf8_lossy(&self.body)
        );
        self.json()
    }

    fn json(&self) -> Value {
        serde_json::from_slice(&self.body)
            .unwrap_or_else(|e| panic!("JSON body ({e}): {}", String::from_utf8_lossy(&self.body)))
    }

    /// A problem document with `code`; returns it.
    fn problem(&self, status: StatusCode, code: &str) -> Value {
        assert_eq!(
            self.status,
            status,
            "{}",
            String::from_utf8_lossy(&self.body)
        );
        assert_eq!(self.content_type, "application/problem+json");
        let p = self.json();
        assert_eq!(p["code"], code, "{p}");
        assert_eq!(p["status"], status.as_u16());
        assert!(p["detail"].as_str().is_some_and(|d| !d.is_empty()));
        assert_eq!(
            p["request_id"].as_str(),
            self.request_id.as_deref(),
            "the problem carries the request id"
        );
        p
    }
}

async fn send(app: &axum::Router, req: Request<Body>) -> Reply {
    let response = app.clone().oneshot(req).await.expect("infallible");
    let status = response.status();
    let headers = response.headers().clone();
    let body = crate::body_bytes(response).await.to_vec();
    let get = |h: header::HeaderName| {
        headers
            .get(h)
            .and_then(|v| v.to_str().ok())
            .map(str::to_owned)
    };
    Reply {
        status,
        content_type: get(header::CONTENT_TYPE).unwrap_or_default(),
        request_id: headers
            .get("x-request-id")
            .and_then(|v| v.to_str().ok())
            .map(str::to_owned),
        retry_after: get(header::RETRY_AFTER),
        body,
    }
}

fn get(uri: &str) -> Request<Body> {
    Request::get(uri).body(Body::empty()).expect("request")
}

fn post_json(uri: &str, body: &Value) -> Request<Body> {
    Request::post(uri)
        .header(header::CONTENT_TYPE, "application/json")
        .body(Body::from(body.to_string()))
        .expect("request")
}

#[tokio::test]
async fn health_robots_and_scenarios_describe_the_server() {
    let app = app();
    let r = send(&app, get("/healthz")).await;
    assert_eq!(r.status, StatusCode::OK);
    let health = r.json();
    assert_eq!(health["status"], "ok");
    assert!(r.request_id.is_some(), "every response has a request id");
    // The limits a client must respect are all stated.
    let defaults = ServeConfig::default();
    assert_eq!(health["max_connections"], defaults.max_connections);
    assert_eq!(health["max_response_bytes"], defaults.max_response_bytes);
    assert_eq!(health["store_bytes_max"], defaults.store_bytes);
    assert_eq!(health["header_timeout_s"], defaults.header_timeout_s);
    assert_eq!(health["body_timeout_s"], defaults.body_timeout_s);

    let robots = send(&app, get("/v1/robots")).await.json();
    assert_eq!(robots[0]["id"], "melfa-rv4fl");
    assert_eq!(robots[0]["joints"], 6);
    let robot = send(&app, get("/v1/robots/melfa-rv4fl")).await.json();
    assert_eq!(robot["joints"].as_array().expect("joints").len(), 6);
    assert_eq!(robot["joints"][0]["name"], "J1");
    assert!(robot["joints"][2]["upper_rad"].as_f64().expect("limit") > 2.8);
    assert_eq!(robot["tcp_link"], "tool");
    assert_eq!(robot["tool_radius_mm"], 20.0);
    let forearm = robot["links"]
        .as_array()
        .expect("links")
        .iter()
        .find(|l| l["name"] == "forearm")
        .expect("forearm");
    // The URDF's cylinder, flat caps and all.
    assert_eq!(forearm["shapes"][0]["kind"], "cylinder");
    assert!((forearm["shapes"][0]["radius_mm"].as_f64().expect("r") - 70.0).abs() < 1e-9);
    send(&app, get("/v1/robots/nope"))
        .await
        .problem(StatusCode::NOT_FOUND, "NOT_FOUND");

    let scenarios = send(&app, get("/v1/scenarios")).await.json();
    let names: Vec<&str> = scenarios
        .as_array()
        .expect("list")
        .iter()
        .filter_map(|s| s["name"].as_str())
        .collect();
    assert!(names.contains(&"arm-paper") && names.contains(&"paper-dynamic"));
}

#[tokio::test]
async fn a_plan_is_returned_stored_and_served_as_csv_and_is_deterministic() {
    let app = app();
    let body = arm_paper_request("sds");
    let a = send(&app, post_json("/v1/plans", &body)).await;
    let a = a.ok();
    assert_eq!(a["success"], true);
    assert_eq!(a["planner"], "sds");
    assert_eq!(a["seed"], 7);
    let m = &a["metrics"];
    for key in [
        "iterations",
        "path_length_mm",
        "min_clearance_mm",
        "min_arm_clearance_mm",
        "duration_s",
        "plan_time_ms",
    ] {
        assert!(m[key].is_number(), "metrics.{key}: {m}");
    }
    assert!(m["min_arm_clearance_mm"].as_f64().expect("arm") >= 2.0 - 1e-9);
    assert_eq!(a["tcp_path_mm"][0], json!([110.0, -155.0, 230.0]));
    let points = a["joint_trajectory"]["points"].as_array().expect("points");
    assert!(points.len() > 10);
    assert_eq!(a["joint_trajectory"]["joint_names"][5], "J6");

    // The same request again: the same trajectory (a new plan id).
    let b = send(&app, post_json("/v1/plans", &body)).await.json();
    assert_eq!(a["joint_trajectory"], b["joint_trajectory"]);
    assert_eq!(a["tcp_path_mm"], b["tcp_path_mm"]);
    assert_ne!(a["plan_id"], b["plan_id"]);

    // Stored: JSON and CSV.
    let id = a["plan_id"].as_str().expect("id");
    let stored = send(&app, get(&format!("/v1/plans/{id}"))).await;
    assert_eq!(stored.status, StatusCode::OK);
    assert_eq!(stored.json()["joint_trajectory"], a["joint_trajectory"]);
    let csv = send(&app, get(&format!("/v1/plans/{id}/trajectory.csv"))).await;
    assert_eq!(csv.status, StatusCode::OK);
    assert!(csv.content_type.starts_with("text/csv"));
    let text = String::from_utf8(csv.body).expect("utf-8");
    assert!(text.starts_with("t_s,J1_rad,"));
    assert_eq!(text.lines().count(), points.len() + 1);

    // Accept: text/csv on the plan request itself.
    let req = Request::post("/v1/plans")
        .header(header::CONTENT_TYPE, "application/json")
        .header(header::ACCEPT, "text/csv")
        .body(Body::from(body.to_string()))
        .expect("request");
    let direct = send(&app, req).await;
    assert!(direct.content_type.starts_with("text/csv"));
    assert_eq!(String::from_utf8(direct.body).expect("utf-8"), text);

    send(&app, get("/v1/plans/plan-99999999"))
        .await
        .problem(StatusCode::NOT_FOUND, "NOT_FOUND");
}

#[tokio::test]
async fn velocity_and_acceleration_scaling_bound_the_trajectory_and_bad_factors_are_named() {
    let app = app();
    let limits =
        armplan::robot::arm::joint_limits(&armplan::robot::Robot::bundled().expect("loads"));
    for (field, bad) in [("velocity_scaling", 1.5), ("acceleration_scaling", 0.0)] {
        let mut body = patched(&json!({}));
        body[field] = json!(bad);
        let p = send(&app, post_json("/v1/plans", &body))
            .await
            .problem(StatusCode::UNPROCESSABLE_ENTITY, "INVALID_REQUEST");
        assert_eq!(p["pointer"], format!("/{field}"), "{p}");
        assert!(
            p["detail"].as_str().expect("detail").contains("0 < f <= 1"),
            "{p}"
        );
    }
    let duration = |r: &Value| {
        r["joint_trajectory"]["points"]
            .as_array()
            .and_then(|p| p.last())
            .and_then(|p| p["t_s"].as_f64())
            .expect("a duration")
    };
    let full = send(&app, post_json("/v1/plans", &patched(&json!({}))))
        .await
        .ok();
    let body = patched(&json!({"velocity_scaling": 0.5, "acceleration_scaling": 0.5}));
    let r = send(&app, post_json("/v1/plans", &body)).await.ok();
    for p in r["joint_trajectory"]["points"].as_array().expect("points") {
        for (j, v) in p["velocities_rad_s"]
            .as_array()
            .expect("v")
            .iter()
            .enumerate()
        {
            let v = v.as_f64().expect("rad/s");
            assert!(
                v.abs() <= 0.5 * limits.velocity_rad_s[j] * (1.0 + 1e-6),
                "J{j}: {v}"
            );
        }
    }
    assert!(
        duration(&r) > 1.3 * duration(&full),
        "{} vs {}",
        duration(&r),
        duration(&full)
    );
}

#[tokio::test]
async fn the_default_planner_plans_the_moving_sphere_scene_from_joints_too() {
    let app = app();
    let mut body = arm_paper_request("sds-fcdwa");
    body.as_object_mut().expect("object").remove("planner");
    let r = send(&app, post_json("/v1/plans", &body)).await;
    let r = r.ok();
    assert_eq!(r["planner"], "sds-fcdwa", "the default");
    assert!(r["fallback"].is_null(), "the requested planner planned it");
    assert!(!r["steps"].as_array().expect("steps").is_empty());
    // The tool ends at the goal itself (the final approach), at rest.
    assert!(
        r["metrics"]["goal_error_mm"].as_f64().expect("goal error") <= 0.1,
        "{}",
        r["metrics"]
    );
    let points = r["joint_trajectory"]["points"].as_array().expect("points");
    let tcp = &points[points.len() - 1]["tcp_mm"];
    for (k, g) in [405.0, 185.0, 325.0].iter().enumerate() {
        assert!((tcp[k].as_f64().expect("tcp") - g).abs() <= 0.1, "{tcp}");
    }
    // Starting from joint positions: the first point is exactly them.
    let q0 = r["joint_trajectory"]["points"][0]["positions_rad"].clone();
    let from_joints = json!({
        "start": {"joints_rad": q0},
        "goal_mm": [405, 185, 325],
        "obstacles": [{"center_mm": [435, 42, 375], "radius_mm": 30}],
        "planner": "sds"
    });
    let j = send(&app, post_json("/v1/plans", &from_joints)).await.ok();
    assert_eq!(j["joint_trajectory"]["points"][0]["positions_rad"], q0);
}

#[tokio::test]
async fn bundled_scenarios_are_planned_by_name() {
    let app = app();
    let r = send(
        &app,
        Request::post("/v1/scenarios/arm-forearm/plan")
            .body(Body::empty())
            .expect("request"),
    )
    .await;
    let r = r.ok();
    assert_eq!(r["scenario"], "arm-forearm");
    // Its default planner (SDS, the whole arm in its energy) keeps the forearm clear at once.
    assert_eq!(r["arm_replanned"], false);
    assert!(r["fallback"].is_null(), "{r}");
    // A point-agent scene: lengths in mm all the same, no joint trajectory.
    let p = send(
        &app,
        post_json(
            "/v1/scenarios/paper-dynamic/plan",
            &json!({"planner": "sds"}),
        ),
    )
    .await
    .json();
    assert!(p["joint_trajectory"].is_null());
    assert!(p["metrics"]["path_length_mm"].as_f64().expect("length") > 8000.0);
    send(&app, post_json("/v1/scenarios/nope/plan", &json!({})))
        .await
        .problem(StatusCode::NOT_FOUND, "NOT_FOUND");
    let bad = send(
        &app,
        post_json("/v1/scenarios/arm-paper/plan", &json!({"planner": "astar"})),
    )
    .await
    .problem(StatusCode::UNPROCESSABLE_ENTITY, "INVALID_REQUEST");
    assert_eq!(bad["pointer"], "/planner");
}

#[tokio::test]
async fn malformed_and_invalid_requests_name_the_field() {
    let app = app();
    // Malformed JSON.
    let r = send(
        &app,
        Request::post("/v1/plans")
            .header(header::CONTENT_TYPE, "application/json")
            .body(Body::from("{\"start\": "))
            .expect("request"),
    )
    .await;
    r.problem(StatusCode::BAD_REQUEST, "INVALID_REQUEST");
    // Not JSON.
    let r = send(
        &app,
        Request::post("/v1/plans")
            .header(header::CONTENT_TYPE, "text/plain")
            .body(Body::from(arm_paper_request("sds").to_string()))
            .expect("request"),
    )
    .await;
    r.problem(StatusCode::UNSUPPORTED_MEDIA_TYPE, "INVALID_REQUEST");
    // Each bad field: its pointer.
    let cases: Vec<(Value, &str)> = vec![
        (json!({"colour": "red"}), "/colour"),
        (
            json!({"obstacles": [{"center_mm": [0, 0, 0], "radius_mm": -5}]}),
            "/obstacles/0/radius_mm",
        ),
        (
            json!({"obstacles": [{"center_mm": [0, 0], "radius_mm": 5}]}),
            "/obstacles/0/center_mm",
        ),
        (json!({"goal_mm": [405, "far", 325]}), "/goal_mm/1"),
        (
            json!({"start": {"tcp_mm": [1, 2, 3], "joints_rad": [0, 0, 0, 0, 0, 0]}}),
            "/start",
        ),
        (
            json!({"start": {"joints_rad": [0, 0, 9, 0, 0, 0]}}),
            "/start/joints_rad/2",
        ),
        (json!({"planner": "astar"}), "/planner"),
        (json!({"time_budget_ms": 10_000_000}), "/time_budget_ms"),
        (json!({"orientation": "sideways"}), "/orientation"),
        (
            json!({"orientation": {"quaternion_xyzw": [0, 0, 0, 0]}}),
            "/orientation/quaternion_xyzw",
        ),
        (json!({"safety_margin_mm": -1}), "/safety_margin_mm"),
        (
            json!({"obstacles": [{"center_mm": [0, 0, 900], "radius_mm": 5,
                "motion": {"kind": "shuttle", "speed_mm_s": -3, "to_mm": [0, 0, 800]}}]}),
            "/obstacles/0/motion/speed_mm_s",
        ),
        (
            json!({"params": {"dwa": {"alpha": 7}}}),
            "/params/dwa/alpha",
        ),
        (
            json!({"params": {"agent": {"radius": 1}}}),
            "/params/agent/radius",
        ),
        (json!({"goal_mm": [5000, 0, 300]}), "/goal_mm"),
        // Shapes: an unknown one, a missing or bad size, a zero quaternion, a field the shape
        // does not have, a sphere without its radius.
        (
            json!({"obstacles": [{"center_mm": [0, 0, 900], "shape": "cone", "radius_mm": 5}]}),
            "/obstacles/0/shape",
        ),
        (
            json!({"obstacles": [{"center_mm": [0, 0, 900], "shape": "box"}]}),
            "/obstacles/0/size_mm",
        ),
        (
            json!({"obstacles": [{"center_mm": [0, 0, 900], "shape": "box",
                "size_mm": [100, 0, 100]}]}),
            "/obstacles/0/size_mm/1",
        ),
        (
            json!({"obstacles": [{"center_mm": [0, 0, 900], "shape": "cylinder",
                "length_mm": 100, "radius_mm": 10, "quaternion_xyzw": [0, 0, 0, 0]}]}),
            "/obstacles/0/quaternion_xyzw",
        ),
        (
            json!({"obstacles": [{"center_mm": [0, 0, 900], "shape": "box",
                "size_mm": [100, 100, 100], "length_mm": 100}]}),
            "/obstacles/0/length_mm",
        ),
        (
            json!({"obstacles": [{"center_mm": [0, 0, 900]}]}),
            "/obstacles/0/radius_mm",
        ),
    ];
    for (patch, pointer) in cases {
        let r = send(&app, post_json("/v1/plans", &patched(&patch))).await;
        let p = r.problem(StatusCode::UNPROCESSABLE_ENTITY, "INVALID_REQUEST");
        assert_eq!(p["pointer"], pointer, "{patch}: {p}");
    }
    // Non-finite numbers are not JSON; out-of-range ones are refused too.
    for raw in [
        r#"{"start": {"tcp_mm": [NaN, 0, 0]}, "goal_mm": [1, 2, 3]}"#,
        r#"{"start": {"tcp_mm": [1e999, 0, 0]}, "goal_mm": [1, 2, 3]}"#,
    ] {
        let r = send(
            &app,
            Request::post("/v1/plans")
                .header(header::CONTENT_TYPE, "application/json")
                .body(Body::from(raw))
                .expect("request"),
        )
        .await;
        assert!(r.status.is_client_error(), "{raw}: {}", r.status);
        assert_eq!(r.json()["code"], "INVALID_REQUEST");
    }
}

#[tokio::test]
async fn boxes_and_cylinders_are_planned_around_and_returned_with_their_shapes() {
    // The bundled `arm-cell` as a request: a fixture block, a post and a turned panel.
    let app = app();
    let body = json!({
        "start": {"tcp_mm": [110, -155, 230]},
        "goal_mm": [405, 185, 325],
        "planner": "sds",
        "obstacles": [
            {"center_mm": [290, 10, 120], "shape": "box", "size_mm": [140, 120, 240]},
            {"center_mm": [420, 60, 250], "shape": "cylinder", "length_mm": 500, "radius_mm": 25},
            {"center_mm": [330, -40, 420], "shape": "box", "size_mm": [200, 10, 160],
             "quaternion_xyzw": [0, 0, 0.3826834, 0.9238795]}
        ]
    });
    let v = send(&app, post_json("/v1/plans", &body)).await.ok();
    assert!(
        v["metrics"]["min_arm_clearance_mm"].as_f64().expect("arm") >= 5.0 - 1e-6,
        "{}",
        v["metrics"]
    );
    let shapes: Vec<&str> = v["obstacles"]
        .as_array()
        .expect("obstacles")
        .iter()
        .map(|o| o["shape"].as_str().expect("shape"))
        .collect();
    assert_eq!(shapes, ["box", "cylinder", "box"]);
    assert_eq!(v["obstacles"][0]["size_mm"], json!([140.0, 120.0, 240.0]));
    assert_eq!(
        v["obstacles"][0]["triangles"].as_array().map(Vec::len),
        Some(12)
    );
    // The same cell with the panel moved onto the start pose's upper arm: refused at the start.
    let mut blocked = body.clone();
    blocked["obstacles"][2]["center_mm"] = json!([110, -155, 230]);
    let r = send(&app, post_json("/v1/plans", &blocked)).await;
    let p = r.problem(StatusCode::UNPROCESSABLE_ENTITY, "START_IN_COLLISION");
    assert!(
        p["detail"].as_str().unwrap_or("").contains("obstacle 2"),
        "{p}"
    );
}

/// An L bracket (mm, its own frame: the plate's floor centre) as inline vertices and
/// triangles: a 140 × 120 × 30 plate and a 20 mm upright 300 mm tall at its −x edge.
fn bracket_mesh() -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    for (lo, hi) in [
        ([-70.0, -60.0, 0.0], [70.0, 60.0, 30.0]),
        ([-70.0, -60.0, 0.0], [-50.0, 60.0, 300.0]),
    ] {
        let base = vertices.len() as u32;
        for i in 0..8 {
            let pick = |k: usize, bit: usize| if i & bit != 0 { hi[k] } else { lo[k] };
            vertices.push([pick(0, 1), pick(1, 2), pick(2, 4)]);
        }
        for [a, b, c, d] in [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ] {
            triangles.push([base + a, base + b, base + c]);
            triangles.push([base + a, base + c, base + d]);
        }
    }
    (vertices, triangles)
}

#[tokio::test]
async fn a_mesh_obstacle_is_planned_around_and_returned_as_its_convex_pieces() {
    // The arm-cell with its fixture block replaced by an L bracket given inline.
    let app = app();
    let (vertices, triangles) = bracket_mesh();
    let body = json!({
        "start": {"tcp_mm": [110, -155, 230]},
        "goal_mm": [405, 185, 325],
        "obstacles": [
            {"center_mm": [290, 10, 0], "shape": "mesh", "vertices_mm": vertices,
             "triangles": triangles},
            {"center_mm": [420, 60, 250], "shape": "cylinder", "length_mm": 500, "radius_mm": 25},
            {"center_mm": [330, -40, 420], "shape": "box", "size_mm": [200, 10, 160],
             "quaternion_xyzw": [0, 0, 0.3826834, 0.9238795]}
        ]
    });
    for planner in ["sds", "rrt-star"] {
        let mut b = body.clone();
        b["planner"] = json!(planner);
        let v = send(&app, post_json("/v1/plans", &b)).await.ok();
        assert!(
            v["metrics"]["min_arm_clearance_mm"].as_f64().expect("arm") >= 5.0 - 1e-6,
            "{planner}: {}",
            v["metrics"]
        );
        let mesh = &v["obstacles"][0];
        assert_eq!(mesh["shape"], "mesh");
        // Drawn as the pieces it is checked as: the plate and the upright (each a box).
        assert_eq!(
            mesh["triangles"].as_array().map(Vec::len),
            Some(24),
            "{mesh}"
        );
    }
    // The bracket moved onto the start pose's tool: refused at the start, naming it.
    let mut blocked = body.clone();
    blocked["obstacles"][0]["center_mm"] = json!([110, -155, 100]);
    let r = send(&app, post_json("/v1/plans", &blocked)).await;
    let p = r.problem(StatusCode::UNPROCESSABLE_ENTITY, "START_IN_COLLISION");
    assert!(
        p["detail"].as_str().unwrap_or("").contains("obstacle 0"),
        "{p}"
    );
    // A triangle naming a vertex that does not exist; a flat mesh; rows of 2 numbers.
    for (patch, pointer) in [
        (
            json!({"triangles": [[0, 1, 16]]}),
            "/obstacles/0/triangles/0",
        ),
        (
            json!({"vertices_mm": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]],
                   "triangles": [[0, 1, 2], [1, 3, 2]]}),
            "/obstacles/0/triangles",
        ),
        (
            json!({"vertices_mm": [[0, 0], [1, 0]]}),
            "/obstacles/0/vertices_mm/0",
        ),
        (json!({"radius_mm": 5}), "/obstacles/0/radius_mm"),
    ] {
        let mut bad = body.clone();
        for (k, v) in patch.as_object().expect("patch") {
            bad["obstacles"][0][k] = v.clone();
        }
        let r = send(&app, post_json("/v1/plans", &bad)).await;
        let p = r.problem(StatusCode::UNPROCESSABLE_ENTITY, "INVALID_REQUEST");
        assert_eq!(p["pointer"], pointer, "{patch}: {p}");
    }
}

#[tokio::test]
async fn a_joint_space_goal_is_planned_by_rrt_connect_and_reached_exactly() {
    let app = app();
    let goal = [1.0, 0.3, 0.2, 0.5, -0.4, 0.8];
    let body = json!({
        "start": {"joints_rad": [0, 0, 0, 0, 0, 0]},
        "goal": {"joints_rad": goal},
        "obstacles": [{"center_mm": [300, 0, 300], "shape": "box", "size_mm": [100, 100, 100]}],
        "seed": 3
    });
    let v = send(&app, post_json("/v1/plans", &body)).await.ok();
    assert_eq!(v["planner"], "rrt-connect", "the default for a joint goal");
    assert_eq!(v["fallback"], Value::Null, "asked for, not fallen back to");
    let points = v["joint_trajectory"]["points"].as_array().expect("points");
    let last: Vec<f64> = points[points.len() - 1]["positions_rad"]
        .as_array()
        .expect("joints")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect();
    for (q, g) in last.iter().zip(goal) {
        assert!((q - g).abs() <= 1e-6, "{last:?} vs {goal:?}");
    }
    assert!(v["metrics"]["min_arm_clearance_mm"].as_f64().expect("arm") >= 5.0 - 1e-6);
    // The same request again: the same plan.
    let again = send(&app, post_json("/v1/plans", &body)).await.json();
    assert_eq!(again["joint_trajectory"], v["joint_trajectory"]);
    // `rrt-connect` by name for a TCP goal: the joint-space planner, ending at the goal's
    // position with the kept orientation.
    let tcp = json!({"start": {"tcp_mm": [110, -155, 230]}, "goal_mm": [405, 185, 325],
        "planner": "rrt-connect"});
    let v = send(&app, post_json("/v1/plans", &tcp)).await.json();
    assert_eq!(v["success"], true, "{v}");
    assert!(
        v["metrics"]["goal_error_mm"].as_f64().expect("error") <= 0.1,
        "{v}"
    );
    // A pose goal: `goal_mm` with that orientation.
    let pose = json!({"start": {"tcp_mm": [110, -155, 230]}, "planner": "sds",
        "goal": {"pose": {"position_mm": [405, 185, 325], "quaternion_xyzw": [1, 0, 0, 0]}}});
    let v = send(&app, post_json("/v1/plans", &pose)).await.json();
    assert_eq!(v["success"], true, "{v}");
    // Refusals, by pointer.
    for (patch, pointer) in [
        (
            json!({"goal": {"joints_rad": [0, 0, 0]}}),
            "/goal/joints_rad",
        ),
        (
            json!({"goal": {"joints_rad": [9, 0, 0, 0, 0, 0]}}),
            "/goal/joints_rad/0",
        ),
        (json!({"goal": {}}), "/goal"),
        (
            json!({"goal": {"pose": {"position_mm": [405, 185, 325],
                "quaternion_xyzw": [0, 0, 0, 0]}}}),
            "/goal/pose/quaternion_xyzw",
        ),
        (
            json!({"goal": {"pose": {"position_mm": [405, 185, 325],
                "quaternion_xyzw": [1, 0, 0, 0]}}, "orientation": "keep"}),
            "/orientation",
        ),
    ] {
        let mut body = json!({"start": {"tcp_mm": [110, -155, 230]}});
        for (k, v) in patch.as_object().expect("patch") {
            body[k] = v.clone();
        }
        let r = send(&app, post_json("/v1/plans", &body)).await;
        let p = r.problem(StatusCode::UNPROCESSABLE_ENTITY, "INVALID_REQUEST");
        assert_eq!(p["pointer"], pointer, "{patch}: {p}");
    }
    // Both goals at once.
    let both = json!({"start": {"tcp_mm": [110, -155, 230]}, "goal_mm": [405, 185, 325],
        "goal": {"joints_rad": [0, 0, 0, 0, 0, 0]}});
    let r = send(&app, post_json("/v1/plans", &both)).await;
    let p = r.problem(StatusCode::UNPROCESSABLE_ENTITY, "INVALID_REQUEST");
    assert_eq!(p["pointer"], "/goal_mm", "{p}");
}

/// The joint positions of every point of a plan's trajectory.
fn trajectory_joints(v: &Value) -> Vec<armplan::robot::Joints> {
    v["joint_trajectory"]["points"]
        .as_array()
        .expect("points")
        .iter()
        .map(|p| {
            let q: Vec<f64> = p["positions_rad"]
                .as_array()
                .expect("joints")
                .iter()
                .map(|x| x.as_f64().expect("number"))
                .collect();
            armplan::robot::Joints::from_slice(&q).expect("six joints")
        })
        .collect()
}

/// The tool turns from `start` to `goal` monotonically along `qs`, by the shortest turn.
fn assert_turns_steadily(
    robot: &armplan::robot::Robot,
    qs: &[armplan::robot::Joints],
    start: &nalgebra::UnitQuaternion<f64>,
    goal: &nalgebra::UnitQuaternion<f64>,
) {
    let turn = start.angle_to(goal);
    let mut last = 0.0;
    for (k, q) in qs.iter().enumerate() {
        let r = robot.tcp_pose(q).rotation;
        let (from, to) = (r.angle_to(start), r.angle_to(goal));
        // On the shortest turn: the angles from both ends add up to it.
        assert!(
            (from + to - turn).abs() < 1e-3,
            "point {k}: {from} + {to} vs {turn}"
        );
        assert!(
            from >= last - 1e-4,
            "point {k} turns back: {from} after {last}"
        );
        last = from;
    }
}

#[tokio::test]
async fn a_tcp_planner_given_a_joint_goal_turns_the_tool_to_its_pose_and_ends_at_its_joints() {
    let app = app();
    let robot = armplan::robot::Robot::bundled().expect("loads");
    let goal = [0.6, 0.5, 1.2, 0.3, 1.0, 0.4];
    let goal_q = armplan::robot::Joints::from_slice(&goal).expect("six");
    let start = [-0.4, 0.3, 1.4, 0.0, 1.2, 0.0];
    let start_q = armplan::robot::Joints::from_slice(&start).expect("six");
    for planner in ["sds", "sds-fcdwa", "apf", "rrt"] {
        let body = json!({
            "start": {"joints_rad": start},
            "goal": {"joints_rad": goal},
            "obstacles": [{"center_mm": [330, 30, 250], "radius_mm": 40}],
            "planner": planner, "seed": 1
        });
        let v = send(&app, post_json("/v1/plans", &body)).await.ok();
        assert_eq!(v["planner"], planner);
        assert_eq!(v["fallback"], Value::Null, "{planner}: its own plan");
        let qs = trajectory_joints(&v);
        let (first, last) = (qs[0], qs[qs.len() - 1]);
        for j in 0..6 {
            assert!((first[j] - start[j]).abs() <= 1e-9, "{planner}: {first:?}");
            assert!(
                (last[j] - goal[j]).abs() <= 1e-6,
                "{planner}: {last:?} vs {goal:?}"
            );
        }
        assert!(v["metrics"]["goal_error_mm"].as_f64().expect("error") <= 0.1);
        assert!(v["metrics"]["min_arm_clearance_mm"].as_f64().expect("arm") >= 5.0 - 1e-6);
        assert_turns_steadily(
            &robot,
            &qs,
            &robot.tcp_pose(&start_q).rotation,
            &robot.tcp_pose(&goal_q).rotation,
        );
    }
}

#[tokio::test]
async fn a_pose_goal_from_start_joints_turns_the_tool_from_theirs_to_the_goals() {
    let app = app();
    let robot = armplan::robot::Robot::bundled().expect("loads");
    let start = [-0.4, 0.3, 1.4, 0.0, 1.2, 0.0];
    let start_q = armplan::robot::Joints::from_slice(&start).expect("six");
    let at_start = robot.tcp_pose(&start_q).rotation;
    // 2.7 rad from the start's orientation.
    let xyzw = [0.9238795, 0.0, 0.0, 0.3826834];
    let goal_r = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        xyzw[3], xyzw[0], xyzw[1], xyzw[2],
    ));
    assert!(at_start.angle_to(&goal_r) > 2.0);
    for planner in ["sds", "sds-fcdwa"] {
        let body = json!({
            "start": {"joints_rad": start},
            "goal": {"pose": {"position_mm": [350, 200, 300], "quaternion_xyzw": xyzw}},
            "obstacles": [{"center_mm": [380, 0, 280], "radius_mm": 40}],
            "planner": planner
        });
        let v = send(&app, post_json("/v1/plans", &body)).await.ok();
        assert_eq!(v["fallback"], Value::Null, "{planner}: its own plan");
        let qs = trajectory_joints(&v);
        let end = robot.tcp_pose(&qs[qs.len() - 1]);
        let off_mm = (end.translation.vector - nalgebra::Vector3::new(0.35, 0.2, 0.3)).norm() * 1e3;
        assert!(off_mm <= 0.1, "{planner}: {off_mm} mm");
        assert!(end.rotation.angle_to(&goal_r) <= 1e-4, "{planner}");
        assert_turns_steadily(&robot, &qs, &at_start, &goal_r);
    }
    // A session holds the tool's orientation: such a goal is refused by its field.
    let session = json!({
        "start": {"joints_rad": start},
        "goal": {"pose": {"position_mm": [350, 200, 300], "quaternion_xyzw": xyzw}}
    });
    let r = send(&app, post_json("/v1/sessions", &session)).await;
    let p = r.problem(StatusCode::UNPROCESSABLE_ENTITY, "INVALID_REQUEST");
    assert_eq!(p["pointer"], "/goal/pose/quaternion_xyzw", "{p}");
}

#[tokio::test]
async fn limits_on_obstacles_and_body_size_are_enforced() {
    let app = router(state(ServeConfig {
        max_obstacles: 3,
        max_body_bytes: 4096,
        ..ServeConfig::default()
    }));
    let mut body = arm_paper_request("sds");
    body["obstacles"] = json!(
        (0..4)
            .map(|i| json!({"center_mm": [0, 0, 800 + 10 * i], "radius_mm": 1}))
            .collect::<Vec<_>>()
    );
    let p = send(&app, post_json("/v1/plans", &body))
        .await
        .problem(StatusCode::UNPROCESSABLE_ENTITY, "INVALID_REQUEST");
    assert_eq!(p["pointer"], "/obstacles");
    body["obstacles"] = json!(
        (0..200)
            .map(|i| json!({"center_mm": [0, 0, 800 + i], "radius_mm": 1}))
            .collect::<Vec<_>>()
    );
    send(&app, post_json("/v1/plans", &body))
        .await
        .problem(StatusCode::PAYLOAD_TOO_LARGE, "INVALID_REQUEST");
}

#[tokio::test]
async fn impossible_plans_have_their_own_codes() {
    let app = app();
    // The TCP starts inside a sphere.
    let body = patched(&json!({"obstacles": [{"center_mm": [110, -155, 240], "radius_mm": 30}]}));
    send(&app, post_json("/v1/plans", &body))
        .await
        .problem(StatusCode::UNPROCESSABLE_ENTITY, "START_IN_COLLISION");
    // The forearm starts inside a sphere the TCP is far from.
    let body = json!({
        "start": {"tcp_mm": [380, 0, 150]}, "goal_mm": [380, 200, 150], "planner": "sds",
        "obstacles": [{"center_mm": [330, 0, 480], "radius_mm": 40}]
    });
    let p = send(&app, post_json("/v1/plans", &body))
        .await
        .problem(StatusCode::UNPROCESSABLE_ENTITY, "START_IN_COLLISION");
    assert!(
        p["detail"].as_str().expect("detail").contains("forearm"),
        "{p}"
    );
    // ... and the same sphere where the forearm would be at the goal.
    let body = json!({
        "start": {"tcp_mm": [380, 200, 150]}, "goal_mm": [380, 0, 150], "planner": "sds",
        "obstacles": [{"center_mm": [330, 0, 480], "radius_mm": 40}]
    });
    let p = send(&app, post_json("/v1/plans", &body))
        .await
        .problem(StatusCode::UNPROCESSABLE_ENTITY, "GOAL_IN_COLLISION");
    assert!(
        p["detail"].as_str().expect("detail").contains("forearm"),
        "{p}"
    );
    // The goal inside a sphere.
    let body = patched(&json!({"obstacles": [{"center_mm": [405, 185, 325], "radius_mm": 30}]}));
    send(&app, post_json("/v1/plans", &body))
        .await
        .problem(StatusCode::UNPROCESSABLE_ENTITY, "GOAL_IN_COLLISION");
    // A tool orientation the arm cannot take at the start (pointing straight up).
    let body = json!({
        "start": {"tcp_mm": [300, 0, 400]}, "goal_mm": [300, 100, 400], "planner": "sds",
        "orientation": {"quaternion_xyzw": [0, 0, 0, 1]}
    });
    let p = send(&app, post_json("/v1/plans", &body))
        .await
        .problem(StatusCode::UNPROCESSABLE_ENTITY, "NO_IK_SOLUTION");
    assert_eq!(p["reason"], "NO_IK_SOLUTION");
    let detail = p["detail"].as_str().expect("detail");
    assert!(detail.contains("start"), "{p}");
    // ... and says why: a joint limit or the orientation, not just "did not converge".
    assert!(
        detail.contains("outside its limits") || detail.contains("requested orientation"),
        "{p}"
    );
    // Pointing down given as a quaternion (180° about x) is the default orientation's plan.
    let mut down = arm_paper_request("sds");
    down["orientation"] = json!({"quaternion_xyzw": [1, 0, 0, 0]});
    let given = send(&app, post_json("/v1/plans", &down)).await.ok();
    let kept = send(&app, post_json("/v1/plans", &arm_paper_request("sds")))
        .await
        .ok();
    assert_eq!(given["tcp_path_mm"], kept["tcp_path_mm"]);
    // Out of the arm's reach (inside the default workspace box).
    let body = patched(&json!({"goal_mm": [1000, 0, 300]}));
    send(&app, post_json("/v1/plans", &body))
        .await
        .problem(StatusCode::UNPROCESSABLE_ENTITY, "GOAL_UNREACHABLE");
    // FC-DWA round the sphere of the wrist scene, allowed too few control steps, without the
    // joint-space fallback.
    let mut body = json!({
        "start": {"tcp_mm": [400, -100, 250]}, "goal_mm": [-100, 400, 250], "planner": "fcdwa",
        "obstacles": [{"center_mm": [150, 150, 250], "radius_mm": 40}],
        "params": {"dwa": {"max_steps": 150}},
        "fallback": false,
        "time_budget_ms": 20000
    });
    let p = send(&app, post_json("/v1/plans", &body))
        .await
        .problem(StatusCode::UNPROCESSABLE_ENTITY, "PLANNING_FAILED");
    assert_eq!(p["reason"], "STEP_CAP");
    // With it (the default), the arm gets there in joint space, and the response says so.
    body["fallback"] = json!(true);
    let r = send(&app, post_json("/v1/plans", &body)).await.ok();
    assert_eq!(r["planner"], "fcdwa", "the requested planner");
    assert_eq!(r["fallback"]["planner"], "rrt-connect", "{}", r["fallback"]);
    let cause = r["fallback"]["cause"].as_str().expect("cause");
    assert!(cause.contains("step cap"), "{cause}");
    // The same failure's code and reason as the problem document without the fallback.
    assert_eq!(r["fallback"]["cause_code"], p["code"]);
    assert_eq!(r["fallback"]["cause_reason"], p["reason"]);
    let points = r["joint_trajectory"]["points"].as_array().expect("points");
    let last = points.last().expect("a point");
    let tcp = last["tcp_mm"].as_array().expect("tcp");
    for (k, want) in [-100.0, 400.0, 250.0].iter().enumerate() {
        let got = tcp[k].as_f64().expect("mm");
        assert!((got - want).abs() < 0.1, "{tcp:?}");
    }
    assert!(
        r["metrics"]["min_arm_clearance_mm"]
            .as_f64()
            .expect("clearance")
            >= 5.0
    );
    // A budget too small for the default planner.
    let mut body = arm_paper_request("sds-fcdwa");
    body["time_budget_ms"] = json!(1);
    let p = send(&app, post_json("/v1/plans", &body))
        .await
        .problem(StatusCode::UNPROCESSABLE_ENTITY, "TIMED_OUT");
    // ... naming the stage that was running.
    let stage = p["stage"].as_str().expect("a stage");
    assert!(
        [
            "queue",
            "planning",
            "ik",
            "timing",
            "arm_check",
            "replan",
            "serialisation"
        ]
        .contains(&stage),
        "{p}"
    );
    assert!(
        p["detail"].as_str().expect("detail").contains("during"),
        "{p}"
    );
    // Unknown routes.
    send(&app, get("/v2/everything"))
        .await
        .problem(StatusCode::NOT_FOUND, "NOT_FOUND");
}

/// Issue 13, item 3: the budget starts when the request arrives; a plan that waits in the
/// queue behind a slow one times out there (stage `queue`) instead of being answered late.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_time_budget_counts_the_queue_wait() {
    // The first plan holds the only slot at a closed gate until the second has its answer.
    let gate = Gate::new();
    let app = router(with_hooks(
        ServeConfig {
            concurrency: 1,
            queue: 4,
            ..ServeConfig::default()
        },
        PlanningHooks {
            gate: Some(gate.clone()),
            ..PlanningHooks::default()
        },
    ));
    let mut slow = arm_paper_request("sds");
    slow["time_budget_ms"] = json!(30_000);
    let mut quick = arm_paper_request("sds");
    quick["time_budget_ms"] = json!(300);
    let first = tokio::spawn({
        let app = app.clone();
        async move { send(&app, post_json("/v1/plans", &slow)).await }
    });
    reached(&gate, 1).await;
    let second = send(&app, post_json("/v1/plans", &quick)).await;
    // Answered at its deadline, while the slow plan still held the slot.
    assert_eq!(gate.reached(), 1, "the quick plan never got a slot");
    let p = second.problem(StatusCode::UNPROCESSABLE_ENTITY, "TIMED_OUT");
    assert_eq!(p["stage"], "queue", "{p}");
    gate.open();
    assert_eq!(first.await.expect("slow plan").status, StatusCode::OK);
}

#[tokio::test]
async fn beyond_the_concurrency_limit_and_queue_requests_are_refused_with_503() {
    let app = router(state(ServeConfig {
        concurrency: 1,
        queue: 0,
        ..ServeConfig::default()
    }));
    let body = arm_paper_request("sds-fcdwa");
    let first = send(&app, post_json("/v1/plans", &body));
    let second = send(&app, post_json("/v1/plans", &body));
    let (first, second) = tokio::join!(first, second);
    assert_eq!(first.status, StatusCode::OK);
    second.problem(StatusCode::SERVICE_UNAVAILABLE, "OVERLOADED");
    assert_eq!(second.retry_after.as_deref(), Some("1"));
    // Once the first is done, there is room again.
    let again = send(&app, post_json("/v1/plans", &arm_paper_request("sds"))).await;
    assert_eq!(again.status, StatusCode::OK);
}

#[tokio::test]
async fn request_ids_are_echoed_and_the_openapi_document_covers_every_endpoint() {
    let app = app();
    let r = send(
        &app,
        Request::get("/v1/robots/nope")
            .header("x-request-id", "cell-7-42")
            .body(Body::empty())
            .expect("request"),
    )
    .await;
    assert_eq!(r.request_id.as_deref(), Some("cell-7-42"));
    r.problem(StatusCode::NOT_FOUND, "NOT_FOUND");

    let doc = send(&app, get("/openapi.json")).await.json();
    assert!(doc["openapi"].as_str().expect("version").starts_with("3."));
    for path in [
        "/v1/plans",
        "/v1/plans/{plan_id}",
        "/v1/plans/{plan_id}/trajectory.csv",
        "/v1/robots",
        "/v1/robots/{id}",
        "/v1/scenarios",
        "/v1/scenarios/{name}/plan",
        "/v1/sessions",
        "/v1/sessions/{session_id}",
        "/v1/sessions/{session_id}/step",
        "/v1/sessions/{session_id}/ws",
        "/v1/sessions/{session_id}/trajectory.csv",
        "/healthz",
        "/metrics",
    ] {
        assert!(doc["paths"][path].is_object(), "{path} documented");
    }
    let schemas = &doc["components"]["schemas"];
    for name in ["PlanRequest", "PlanResponse", "Problem", "RobotBody"] {
        assert!(schemas[name].is_object(), "{name} in the components");
    }
    assert!(
        schemas["PlanRequest"]["properties"]["goal_mm"].is_object(),
        "generated from the handler's own type"
    );
}

/// A real server on an ephemeral port, spoken to over TCP: plan the §5 arm scene and read the
/// CSV back.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_real_server_plans_the_arm_scene_and_serves_its_csv() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};

    let state = state(ServeConfig::default());
    let (tx, rx) = tokio::sync::oneshot::channel();
    let server = tokio::spawn(armplan::serve::serve(
        "127.0.0.1:0".parse().expect("addr"),
        state,
        move |addr| {
            let _ = tx.send(addr);
        },
    ));
    let addr = rx.await.expect("the server binds");
    let http = |request: String| async move {
        let mut stream = tokio::net::TcpStream::connect(addr).await.expect("connect");
        stream.write_all(request.as_bytes()).await.expect("write");
        let mut out = Vec::new();
        stream.read_to_end(&mut out).await.expect("read");
        let text = String::from_utf8(out).expect("utf-8");
        let (head, body) = text.split_once("\r\n\r\n").expect("a response");
        (head.to_owned(), body.to_owned())
    };
    let body = arm_paper_request("sds-fcdwa").to_string();
    let (head, json) = http(format!(
        "POST /v1/plans HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    ))
    .await;
    assert!(head.starts_with("HTTP/1.1 200"), "{head}");
    let plan: Value = serde_json::from_str(&json).expect("JSON");
    let id = plan["plan_id"].as_str().expect("id").to_owned();
    let (head, csv) = http(format!(
        "GET /v1/plans/{id}/trajectory.csv HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n"
    ))
    .await;
    assert!(head.starts_with("HTTP/1.1 200"), "{head}");
    let rows: Vec<Vec<f64>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().expect("number")).collect())
        .collect();
    let points = plan["joint_trajectory"]["points"]
        .as_array()
        .expect("points");
    assert_eq!(rows.len(), points.len());
    for (row, point) in rows.iter().zip(points) {
        assert_eq!(row[0], point["t_s"].as_f64().expect("t"));
        assert_eq!(row[1], point["positions_rad"][0].as_f64().expect("J1"));
    }
    server.abort();
}

#[tokio::test]
async fn a_failure_inside_the_server_is_a_500_without_details_and_the_server_carries_on() {
    let app = router(with_hooks(
        ServeConfig::default(),
        PlanningHooks {
            panic: true,
            ..PlanningHooks::default()
        },
    ));
    let p = send(&app, post_json("/v1/plans", &arm_paper_request("sds")))
        .await
        .problem(StatusCode::INTERNAL_SERVER_ERROR, "INTERNAL");
    let detail = p["detail"].as_str().expect("detail");
    assert!(
        !detail.contains("injected"),
        "details stay in the log: {detail}"
    );
    assert!(detail.contains("request id"), "{detail}");
    // The planning slot was released: the server still answers, and plans fail the same way.
    let r = send(&app, get("/healthz")).await;
    assert_eq!(r.status, StatusCode::OK);
    send(&app, post_json("/v1/plans", &arm_paper_request("sds")))
        .await
        .problem(StatusCode::INTERNAL_SERVER_ERROR, "INTERNAL");
}

#[tokio::test]
async fn a_mesh_robot_is_described_with_its_geometry_and_plans_with_its_warnings() {
    let dir = crate::fixture("ur5e");
    let options = armplan::robot::LoadOptions::with_package_paths(vec![dir.join("packages")]);
    let ur5e =
        armplan::robot::Robot::load_with(&dir.join("ur5e.urdf"), &options).expect("UR5e loads");
    let app = router(Arc::new(
        AppState::new(ServeConfig::default(), vec![("ur5e".to_owned(), ur5e)]).expect("state"),
    ));
    let robot = send(&app, get("/v1/robots/ur5e")).await.json();
    let links = robot["links"].as_array().expect("links");
    let forearm = links
        .iter()
        .find(|l| l["name"] == "forearm_link")
        .expect("forearm");
    let shape = &forearm["shapes"][0];
    assert_eq!(shape["kind"], "convex");
    assert!(shape["vertices_mm"].as_array().expect("vertices").len() > 100);
    assert!(shape["triangles"].as_array().expect("triangles").len() > 100);
    assert_eq!(
        shape["source"],
        "package://ur_description/meshes/ur5e/collision/forearm.stl"
    );
    let base = links
        .iter()
        .find(|l| l["name"] == "base")
        .expect("side frame");
    assert_eq!(base["attached_to"], "base_link");
    assert_eq!(robot["joints"][0]["acceleration_source"], "default");
    assert!(
        robot["warnings"][0]
            .as_str()
            .expect("warning")
            .contains("acceleration")
    );
    let checked = robot["self_collision"]["checked"]
        .as_array()
        .expect("pairs");
    assert!(
        checked.contains(&json!(["shoulder_link", "wrist_2_link"])),
        "{checked:?}"
    );
    // The README's UR5e example as a request: planned, every link clear, the warnings repeated.
    let body = json!({
        "robot": "ur5e",
        "start": {"tcp_mm": [440, -150, 280]},
        "goal_mm": [440, 350, 280],
        "obstacles": [{"center_mm": [440, 100, 300], "radius_mm": 50}],
        "planner": "sds"
    });
    let plan = send(&app, post_json("/v1/plans", &body)).await.ok();
    assert_eq!(plan["success"], true);
    assert!(
        plan["metrics"]["min_arm_clearance_mm"]
            .as_f64()
            .expect("clearance")
            >= 5.0
    );
    assert_eq!(plan["warnings"], robot["warnings"]);
    assert_eq!(
        plan["joint_trajectory"]["joint_names"][0],
        "shoulder_pan_joint"
    );
    // A failed plan for it carries them too.
    let mut failing = body.clone();
    failing["obstacles"] = json!([{"center_mm": [440, 350, 280], "radius_mm": 30}]);
    let r = send(&app, post_json("/v1/plans", &failing)).await;
    let problem = r.problem(StatusCode::UNPROCESSABLE_ENTITY, "GOAL_IN_COLLISION");
    assert_eq!(problem["warnings"], robot["warnings"]);
}

#[tokio::test]
async fn a_plan_resampled_at_the_controller_period_is_the_same_motion() {
    let app = app();
    let mut body = patched(&json!({}));
    let coarse = send(&app, post_json("/v1/plans", &body)).await.ok();
    body["sample_period_s"] = json!(0.008);
    let fine = send(&app, post_json("/v1/plans", &body)).await.ok();
    let pts = |r: &Value| {
        r["joint_trajectory"]["points"]
            .as_array()
            .expect("points")
            .clone()
    };
    let (c, f) = (pts(&coarse), pts(&fine));
    let t = |p: &Value| p["t_s"].as_f64().expect("t");
    assert!(f.len() > c.len());
    // Uniform at 8 ms, then the final point; the same start and end, at rest.
    for w in f.windows(2).take(f.len() - 2) {
        assert!((t(&w[1]) - t(&w[0]) - 0.008).abs() < 1e-9);
    }
    assert_eq!(t(&f[f.len() - 1]), t(&c[c.len() - 1]));
    assert_eq!(f[0]["positions_rad"], c[0]["positions_rad"]);
    let last = &f[f.len() - 1]["velocities_rad_s"];
    assert!(
        last.as_array()
            .expect("v")
            .iter()
            .all(|v| v.as_f64().expect("v").abs() < 1e-9)
    );
    // The coarse points lie on the resampled motion: the fine samples around each coarse time
    // bracket it (positions continuous, within a step's travel).
    for p in &c {
        let k = f
            .iter()
            .position(|x| t(x) >= t(p) - 1e-12)
            .expect("covered");
        for j in 0..6 {
            let (a, b) = (
                p["positions_rad"][j].as_f64().expect("q"),
                f[k]["positions_rad"][j].as_f64().expect("q"),
            );
            assert!((a - b).abs() < 0.05, "joint {j} at {}: {a} vs {b}", t(p));
        }
    }
    // A period that is no controller's is refused with its pointer.
    body["sample_period_s"] = json!(0.0);
    let problem = send(&app, post_json("/v1/plans", &body))
        .await
        .problem(StatusCode::UNPROCESSABLE_ENTITY, "INVALID_REQUEST");
    assert_eq!(problem["pointer"], "/sample_period_s");
}

/// Whether the server closes `stream` within `within` (reads EOF or a reset), collecting what
/// it sent.
async fn closed_within(
    stream: &mut tokio::net::TcpStream,
    within: std::time::Duration,
) -> Option<String> {
    use tokio::io::AsyncReadExt;
    let mut out = Vec::new();
    match tokio::time::timeout(within, stream.read_to_end(&mut out)).await {
        Ok(_) => Some(String::from_utf8_lossy(&out).into_owned()),
        Err(_) => None,
    }
}

/// Whether the server still holds `stream` open: what it sent is drained, and no end came.
fn still_open(stream: &tokio::net::TcpStream) -> bool {
    let mut buf = [0u8; 4096];
    loop {
        match stream.try_read(&mut buf) {
            Ok(0) => return false,
            Ok(_) => continue,
            Err(e) => return e.kind() == std::io::ErrorKind::WouldBlock,
        }
    }
}

/// Slow clients at `addr`: 4 idle connections, 3 with half a request head, 3 with half a
/// body.
async fn slow_clients(addr: std::net::SocketAddr) -> [Vec<tokio::net::TcpStream>; 3] {
    use tokio::io::AsyncWriteExt;
    let connect = || async move { tokio::net::TcpStream::connect(addr).await.expect("connect") };
    let mut idle = Vec::new();
    for _ in 0..4 {
        idle.push(connect().await);
    }
    let mut trickled = Vec::new();
    for _ in 0..3 {
        let mut s = connect().await;
        s.write_all(b"GET /healthz HTTP/1.1\r\nHo")
            .await
            .expect("write");
        trickled.push(s);
    }
    let mut half_body = Vec::new();
    for _ in 0..3 {
        let mut s = connect().await;
        s.write_all(
            b"POST /v1/plans HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: 400\r\n\r\n{\"goal",
        )
        .await
        .expect("write");
        half_body.push(s);
    }
    [idle, trickled, half_body]
}

/// Issue 13, item 1: `/healthz` and plans are answered while 10 of 12 connections are held by
/// slow clients — while all of them are still open, so not by waiting for any to time out.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slow_clients_do_not_hold_up_the_others() {
    // Timeouts far beyond the test: every slow client is still held when the answers come.
    let addr = real_server(ServeConfig {
        max_connections: 12,
        header_timeout_s: 600.0,
        body_timeout_s: 600.0,
        ..ServeConfig::default()
    })
    .await;
    let slow = slow_clients(addr).await;
    let (status, _) = http_once(
        addr,
        "GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n",
    )
    .await;
    assert!(status.starts_with("HTTP/1.1 200"), "{status}");
    let body = arm_paper_request("sds").to_string();
    let (status, _) = http_once(
        addr,
        &format!(
            "POST /v1/plans HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
            body.len()
        ),
    )
    .await;
    assert!(status.starts_with("HTTP/1.1 200"), "{status}");
    assert!(
        slow.iter().flatten().all(still_open),
        "answered while every slow client was held"
    );
}

/// Issue 13, item 1: idle, trickled-header and half-sent-body connections are closed after the
/// header and body timeouts; beyond the connection cap a new connection gets a 503 problem
/// document while the held ones are still open.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slow_clients_are_timed_out_and_the_connection_cap_answers_503() {
    use std::time::Duration;
    use tokio::io::AsyncWriteExt;
    let addr = real_server(ServeConfig {
        max_connections: 12,
        header_timeout_s: 0.5,
        body_timeout_s: 0.5,
        ..ServeConfig::default()
    })
    .await;
    let [mut idle, mut trickled, mut half_body] = slow_clients(addr).await;
    // One byte more does not restart the head's timeout.
    for s in &mut trickled {
        s.write_all(b"s").await.expect("write");
    }
    for s in &mut idle {
        assert!(
            closed_within(s, Duration::from_secs(3)).await.is_some(),
            "idle closed"
        );
    }
    for s in &mut trickled {
        assert!(
            closed_within(s, Duration::from_secs(3)).await.is_some(),
            "trickled closed"
        );
    }
    for s in &mut half_body {
        let reply = closed_within(s, Duration::from_secs(3))
            .await
            .expect("half body answered");
        assert!(reply.starts_with("HTTP/1.1 408"), "{reply}");
        assert!(reply.contains("application/problem+json"), "{reply}");
    }
    // The cap: 12 idle connections, the 13th is refused quickly with a problem document. On a
    // server of its own whose header timeout (2 s) outlasts opening the 12 on a loaded machine:
    // with 0.5 s the first held ones could time out, and free their slots, before the 13th.
    let addr = real_server(ServeConfig {
        max_connections: 12,
        header_timeout_s: 2.0,
        body_timeout_s: 2.0,
        ..ServeConfig::default()
    })
    .await;
    let connect = || async move { tokio::net::TcpStream::connect(addr).await.expect("connect") };
    // Held by clients that sent a request and keep the connection alive: a connection still
    // waiting for its first head would make room instead (issue 31; `hostile.rs`).
    let mut held = Vec::new();
    for _ in 0..12 {
        let mut s = connect().await;
        s.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
            .await
            .expect("write");
        held.push(s);
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (status, body) = http_once(addr, "GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n").await;
    assert!(status.starts_with("HTTP/1.1 503"), "{status}");
    // Refused while every held connection still was: not by waiting for a slot to free.
    assert!(
        held.iter().all(still_open),
        "the 503 came before any held one ended"
    );
    let problem: Value = serde_json::from_str(&body).expect("problem JSON");
    assert_eq!(problem["code"], "OVERLOADED");
    // Once the held connections time out, the server takes new ones again.
    for s in &mut held {
        assert!(closed_within(s, Duration::from_secs(5)).await.is_some());
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    let (status, _) = http_once(
        addr,
        "GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n",
    )
    .await;
    assert!(status.starts_with("HTTP/1.1 200"), "{status}");
}

/// 256 slowly moving spheres away from the arm (the amplifying request of issue 13: a small
/// request whose answer is large), with `sample_period_s` when given.
fn amplifying_request(spheres: usize, sample_period_s: Option<f64>) -> Value {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let obstacles: Vec<Value> = (0..spheres)
        .map(|_| {
            let c = [
                rng.random_range(-600.0..-380.0),
                rng.random_range(-500.0..500.0),
                rng.random_range(100.0..800.0),
            ];
            json!({"center_mm": c, "radius_mm": 10,
                   "motion": {"kind": "shuttle", "to_mm": [c[0], c[1], c[2] + 50.0], "speed_mm_s": 5}})
        })
        .collect();
    // Slowed to about the paper's arm speed (60 mm/s): a long motion, many samples.
    let mut body = json!({
        "start": {"tcp_mm": [110, -155, 230]}, "goal_mm": [405, 185, 325],
        "obstacles": obstacles, "time_budget_ms": 30000, "velocity_scaling": 0.18
    });
    if let Some(p) = sample_period_s {
        body["sample_period_s"] = json!(p);
    }
    body
}

/// Issue 13, item 4: the plan store is bounded in bytes as well as count, one response is
/// bounded (predicted before resampling when it can be), and the obstacle tracks of a response
/// do not grow with the trajectory.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_store_and_each_response_are_bounded_in_bytes() {
    let store_bytes = 6 << 20;
    let state = state(ServeConfig {
        store_bytes,
        max_response_bytes: 8 << 20,
        ..ServeConfig::default()
    });
    let app = router(state.clone());
    let body = amplifying_request(64, Some(0.004));
    let mut sizes = Vec::new();
    for _ in 0..5 {
        let plan = send(&app, post_json("/v1/plans", &body)).await.ok();
        let tracks = plan["obstacle_times_s"].as_array().expect("times").len();
        assert!(tracks <= 241, "{tracks} obstacle samples");
        assert!(
            plan["joint_trajectory"]["points"]
                .as_array()
                .expect("points")
                .len()
                > 241
        );
        sizes.push(serde_json::to_vec(&plan).expect("json").len());
        assert!(
            state.store.bytes() <= store_bytes,
            "{} bytes kept",
            state.store.bytes()
        );
    }
    assert!(
        sizes[0] > 512 << 10,
        "an amplifying answer: {} bytes",
        sizes[0]
    );
    assert!(
        (1..5).contains(&state.store.len()),
        "the oldest were evicted by bytes: {} kept",
        state.store.len()
    );
    // A period that would make a trajectory larger than the limit is refused before it exists.
    let r = send(
        &app,
        post_json("/v1/plans", &amplifying_request(4, Some(1e-4))),
    )
    .await;
    let p = r.problem(StatusCode::UNPROCESSABLE_ENTITY, "RESPONSE_TOO_LARGE");
    assert!(
        p["detail"]
            .as_str()
            .expect("detail")
            .contains("sample_period_s"),
        "{p}"
    );
    // And a plan over a small limit is refused after serialisation (not kept).
    let small = router(self::state(ServeConfig {
        max_response_bytes: 64 << 10,
        ..ServeConfig::default()
    }));
    send(
        &small,
        post_json("/v1/plans", &amplifying_request(64, Some(0.002))),
    )
    .await
    .problem(StatusCode::UNPROCESSABLE_ENTITY, "RESPONSE_TOO_LARGE");
}

/// Issue 13, items 5–7: huge components normalise safely, fixed arrays have exact lengths and
/// objects are objects (with pointers), every error the server produces is a problem document,
/// long inputs are cut in messages, and messages speak millimetres.
#[tokio::test]
async fn hostile_shapes_and_values_get_pointed_problem_documents() {
    let app = app();
    // A quaternion of huge components is the rotation it denotes, not "keep".
    let mut huge = arm_paper_request("sds");
    huge["orientation"] = json!({"quaternion_xyzw": [1e200, 0, 0, 1e-100]});
    let mut plain = arm_paper_request("sds");
    plain["orientation"] = json!({"quaternion_xyzw": [1, 0, 0, 0]});
    let (a, b) = (
        send(&app, post_json("/v1/plans", &huge)).await.ok(),
        send(&app, post_json("/v1/plans", &plain)).await.ok(),
    );
    assert_eq!(a["joint_trajectory"], b["joint_trajectory"]);
    // A shuttle axis of huge components moves the obstacle.
    let mut body = arm_paper_request("sds");
    body["obstacles"] = json!([{"center_mm": [-400, 0, 500], "radius_mm": 20,
        "motion": {"kind": "shuttle", "axis": [1e200, 1e200, 0], "amplitude_mm": 50, "speed_mm_s": 100}}]);
    let plan = send(&app, post_json("/v1/plans", &body)).await.ok();
    let track = &plan["obstacles"][0];
    assert_eq!(track["moving"], true);
    let centers = track["centers_mm"].as_array().expect("centres");
    assert_ne!(centers.first(), centers.last(), "it moves: {track}");
    // One element too many, or an array where an object belongs: 422 with the pointer.
    for (patch, pointer) in [
        (json!({"goal_mm": [405, 185, 325, 1]}), "/goal_mm"),
        (
            json!({"start": {"tcp_mm": [110, -155, 230, 0]}}),
            "/start/tcp_mm",
        ),
        (
            json!({"start": {"joints_rad": [0, 0, 1, 0, 1, 0, 0]}}),
            "/start/joints_rad",
        ),
        (
            json!({"obstacles": [{"center_mm": [1, 2, 3, 4], "radius_mm": 5}]}),
            "/obstacles/0/center_mm",
        ),
        (
            json!({"workspace": {"min_mm": [-500, -500, 0, 0], "max_mm": [500, 500, 900]}}),
            "/workspace/min_mm",
        ),
        (json!({"start": [[110, -155, 230], null]}), "/start"),
        (json!({"obstacles": [[[1, 2, 3], 5]]}), "/obstacles/0"),
    ] {
        let p = send(&app, post_json("/v1/plans", &patched(&patch)))
            .await
            .problem(StatusCode::UNPROCESSABLE_ENTITY, "INVALID_REQUEST");
        assert_eq!(p["pointer"], pointer, "{p}");
    }
    let positional = json!([null, {"tcp_mm": [110, -155, 230]}, [405, 185, 325]]);
    let p = send(&app, post_json("/v1/plans", &positional))
        .await
        .problem(StatusCode::UNPROCESSABLE_ENTITY, "INVALID_REQUEST");
    assert_eq!(p["pointer"], "", "{p}");
    // A velocity motion's error points at its velocity; a workspace message speaks mm.
    let body = patched(
        &json!({"obstacles": [{"center_mm": [-400, 0, 500], "radius_mm": 20,
        "motion": {"kind": "velocity", "velocity_mm_s": [1e12, 0, 0]}}]}),
    );
    let p = send(&app, post_json("/v1/plans", &body))
        .await
        .problem(StatusCode::UNPROCESSABLE_ENTITY, "INVALID_REQUEST");
    assert_eq!(p["pointer"], "/obstacles/0/motion/velocity_mm_s", "{p}");
    let body =
        patched(&json!({"workspace": {"min_mm": [-650, -650, 0], "max_mm": [650, -650, 900]}}));
    let p = send(&app, post_json("/v1/plans", &body))
        .await
        .problem(StatusCode::UNPROCESSABLE_ENTITY, "INVALID_REQUEST");
    assert_eq!(p["pointer"], "/workspace/max_mm/1", "{p}");
    assert!(
        p["detail"].as_str().expect("detail").contains("-650 mm"),
        "{p}"
    );
    // A 200 KB planner name is not echoed whole.
    let body = patched(&json!({"planner": "x".repeat(200_000)}));
    let p = send(&app, post_json("/v1/plans", &body))
        .await
        .problem(StatusCode::UNPROCESSABLE_ENTITY, "INVALID_REQUEST");
    assert!(p["detail"].as_str().expect("detail").len() < 3000, "cut");
    // 405 and an undecodable path segment are problem documents too.
    let r = send(
        &app,
        Request::put("/v1/plans")
            .body(Body::empty())
            .expect("request"),
    )
    .await;
    r.problem(StatusCode::METHOD_NOT_ALLOWED, "METHOD_NOT_ALLOWED");
    send(&app, get("/v1/robots/%ff"))
        .await
        .problem(StatusCode::BAD_REQUEST, "INVALID_REQUEST");
}

/// `GET /metrics`: requests by route and status, plans by planner and outcome code, the stage
/// histograms and the store's bytes, in the Prometheus text format.
#[tokio::test]
async fn metrics_count_requests_plans_and_stages() {
    let app = app();
    send(&app, post_json("/v1/plans", &arm_paper_request("sds")))
        .await
        .ok();
    send(&app, get("/v1/plans/nope")).await;
    let r = send(&app, get("/metrics")).await;
    assert_eq!(r.status, StatusCode::OK);
    assert!(
        r.content_type.starts_with("application/openmetrics-text"),
        "{}",
        r.content_type
    );
    let text = String::from_utf8(r.body.to_vec()).expect("utf-8");
    for needle in [
        r#"armplan_http_requests_total{route="/v1/plans",status="200"} 1"#,
        r#"armplan_http_requests_total{route="/v1/plans/{plan_id}",status="404"} 1"#,
        r#"armplan_plans_total{planner="sds",code="OK"} 1"#,
        r#"armplan_stage_duration_seconds_count{stage="queue"} 1"#,
        r#"armplan_stage_duration_seconds_count{stage="plan"} 1"#,
        r#"armplan_stage_duration_seconds_count{stage="serialisation"} 1"#,
        "armplan_queue_depth 0",
        "armplan_plans_running 0",
        "armplan_store_plans 1",
    ] {
        assert!(text.contains(needle), "{needle} missing in\n{text}");
    }
    let bytes: f64 = text
        .lines()
        .find_map(|l| l.strip_prefix("armplan_store_bytes "))
        .and_then(|v| v.parse().ok())
        .expect("store bytes");
    assert!(bytes > 1000.0);
}

/// Issue 13, item 7: the HTTP layer's own replies to requests it cannot parse (a garbage
/// request line, headers over the limit) are problem documents like every other error.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_http_layers_own_errors_are_problem_documents() {
    let addr = real_server(ServeConfig::default()).await;
    let raw = |request: Vec<u8>| async move {
        use tokio::io::{AsyncReadExt, AsyncWriteExt};
        let mut stream = tokio::net::TcpStream::connect(addr).await.expect("connect");
        let _ = stream.write_all(&request).await;
        let mut out = Vec::new();
        let _ = stream.read_to_end(&mut out).await;
        String::from_utf8_lossy(&out).into_owned()
    };
    let garbage = raw(b"GARBAGE\x01 / HTTP/1.1\r\n\r\n".to_vec()).await;
    let huge = raw(format!(
        "GET /healthz HTTP/1.1\r\nHost: x\r\nX-Big: {}\r\n\r\n",
        "a".repeat(100_000)
    )
    .into_bytes())
    .await;
    for (reply, status) in [(&garbage, "400"), (&huge, "431")] {
        assert!(reply.starts_with(&format!("HTTP/1.1 {status}")), "{reply}");
        assert!(reply.contains("application/problem+json"), "{reply}");
        let body = reply.split("\r\n\r\n").nth(1).expect("a body");
        let p: Value = serde_json::from_str(body).expect("problem JSON");
        assert_eq!(p["code"], "INVALID_REQUEST");
        assert_eq!(p["status"].to_string(), status);
    }
}
