//! MoveIt's messages: `POST /v1/moveit/plan` (ROS JSON field names, rosbridge's object forms
//! of points and quaternions), `armplan run --planning-scene --motion-plan-request`, and
//! MotionBenchMaker problems end to end with the independent oracle.

use std::process::Command;
use std::sync::Arc;

use armplan::serve::{AppState, ServeConfig, router};
use axum::body::Body;
use axum::http::{Request, StatusCode, header};
use serde_json::{Value, json};
use tower::ServiceExt;

use super::fixture;

fn app() -> axum::Router {
    router(Arc::new(
        AppState::new(ServeConfig::default(), Vec::new()).expect("state"),
    ))
}

async fn post(app: &axum::Router, uri: &str, body: &Value) -> (StatusCode, Value) {
    let request = Request::post(uri)
        .header(header::CONTENT_TYPE, "application/json")
        .body(Body::from(body.to_string()))
        .expect("request");
    let response = app.clone().oneshot(request).await.expect("infallible");
    let status = response.status();
    let bytes = crate::body_bytes(response).await;
    (status, serde_json::from_slice(&bytes).expect("JSON"))
}

const JOINTS: [&str; 6] = ["J1", "J2", "J3", "J4", "J5", "J6"];

/// A scene with a box (MoveIt's number for it, an object pose composed with the primitive's,
/// ROS object forms) and a cylinder, and a joint goal for the bundled arm.
fn body(goal: [f64; 6]) -> Value {
    json!({
        "planning_scene": {
            "name": "cell",
            "is_diff": false,
            "robot_state": {"joint_state": {"name": ["gripper_finger", "J1", "J2", "J3", "J4", "J5", "J6"],
                                              "position": [0.02, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]}},
            "world": {"collision_objects": [
                {"id": "block", "header": {"frame_id": ""},
                 "pose": {"position": {"x": 0.3, "y": 0.0, "z": 0.1}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}},
                 "primitives": [{"type": 1, "dimensions": [0.1, 0.1, 0.1]}],
                 "primitive_poses": [{"position": {"x": 0.0, "y": 0.0, "z": 0.2}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}],
                 "operation": 0},
                {"id": "post",
                 "primitives": [{"type": "cylinder", "dimensions": [0.4, 0.03]}],
                 "primitive_poses": [{"position": [-0.3, 0.3, 0.2], "orientation": [0, 0, 0, 1]}]}
            ]}
        },
        "motion_plan_request": {
            "group_name": "",
            "planner_id": "RRTConnectkConfigDefault",
            "num_planning_attempts": 1,
            "allowed_planning_time": 5.0,
            "max_velocity_scaling_factor": 0.0,
            "max_acceleration_scaling_factor": 0.5,
            "start_state": {"joint_state": {"name": JOINTS, "position": [0, 0, 0, 0, 0, 0]}},
            "goal_constraints": [{"joint_constraints": JOINTS.iter().zip(goal).map(|(n, q)|
                json!({"joint_name": n, "position": q, "tolerance_above": 1e-3, "tolerance_below": 1e-3, "weight": 1.0})
            ).collect::<Vec<_>>()}]
        }
    })
}

#[tokio::test]
async fn a_moveit_request_is_planned_and_answered_as_a_motion_plan_response() {
    let app = app();
    let goal = [1.0, 0.3, 0.2, 0.5, -0.4, 0.8];
    let (status, v) = post(&app, "/v1/moveit/plan?seed=2", &body(goal)).await;
    assert_eq!(status, StatusCode::OK, "{v}");
    let r = &v["motion_plan_response"];
    assert_eq!(r["error_code"]["val"], 1);
    let t = &r["trajectory"]["joint_trajectory"];
    assert_eq!(t["joint_names"], json!(JOINTS));
    let points = t["points"].as_array().expect("points");
    assert!(points.len() >= 2);
    let last: Vec<f64> = points[points.len() - 1]["positions"]
        .as_array()
        .expect("positions")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect();
    for (q, g) in last.iter().zip(goal) {
        assert!((q - g).abs() <= 1e-6, "{last:?} vs {goal:?}");
    }
    // Times strictly increase, as {sec, nanosec}.
    let time = |p: &Value| {
        p["time_from_start"]["sec"].as_f64().expect("sec")
            + p["time_from_start"]["nanosec"].as_f64().expect("nanosec") * 1e-9
    };
    assert!(points.windows(2).all(|w| time(&w[1]) > time(&w[0])));
    assert!(r["planning_time"].as_f64().expect("planning time") > 0.0);
    // armplan's own plan beside it: the objects as placed (pose ∘ primitive pose, in mm).
    let plan = &v["plan"];
    assert_eq!(
        plan["planner"], "rrt-connect",
        "the default for a joint goal"
    );
    let obstacles = plan["obstacles"].as_array().expect("obstacles");
    assert_eq!(obstacles.len(), 2);
    assert_eq!(obstacles[0]["shape"], "box");
    let c = &obstacles[0]["centers_mm"][0];
    assert!((c[0].as_f64().expect("x") - 300.0).abs() < 1e-9);
    assert!((c[2].as_f64().expect("z") - 300.0).abs() < 1e-9, "{c}");
    assert_eq!(obstacles[1]["shape"], "cylinder");
    // An OMPL planner id is not armplan's: planned with the default, and said.
    let warnings = v["warnings"].as_array().expect("warnings");
    assert!(
        warnings.iter().any(|w| w
            .as_str()
            .is_some_and(|w| w.contains("RRTConnectkConfigDefault"))),
        "{warnings:?}"
    );
    // Deterministic: the same request, the same trajectory.
    let (_, again) = post(&app, "/v1/moveit/plan?seed=2", &body(goal)).await;
    assert_eq!(again["motion_plan_response"]["trajectory"], r["trajectory"]);
}

#[tokio::test]
async fn a_scene_mesh_is_placed_by_its_object_and_mesh_poses_and_planned_around() {
    let app = app();
    let goal = [1.0, 0.3, 0.2, 0.5, -0.4, 0.8];
    let mut b = body(goal);
    // A tetrahedron (shape_msgs/Mesh, metres) at the object's pose ∘ its mesh pose.
    b["planning_scene"]["world"]["collision_objects"][1]["meshes"] = json!([{
        "vertices": [{"x": 0, "y": 0, "z": 0}, {"x": 0.1, "y": 0, "z": 0},
                     {"x": 0, "y": 0.1, "z": 0}, {"x": 0, "y": 0, "z": 0.1}],
        "triangles": [{"vertex_indices": [0, 2, 1]}, {"vertex_indices": [0, 1, 3]},
                      {"vertex_indices": [0, 3, 2]}, {"vertex_indices": [1, 2, 3]}]
    }]);
    b["planning_scene"]["world"]["collision_objects"][1]["pose"] =
        json!({"position": {"x": -0.2, "y": -0.3, "z": 0.0}});
    b["planning_scene"]["world"]["collision_objects"][1]["mesh_poses"] =
        json!([{"position": {"x": 0.0, "y": 0.0, "z": 0.5}}]);
    let (status, v) = post(&app, "/v1/moveit/plan?seed=2", &b).await;
    assert_eq!(status, StatusCode::OK, "{v}");
    assert_eq!(v["motion_plan_response"]["error_code"]["val"], 1);
    let obstacles = v["plan"]["obstacles"].as_array().expect("obstacles");
    let mesh = obstacles
        .iter()
        .find(|o| o["shape"] == "mesh")
        .expect("the mesh is an obstacle");
    let c = &mesh["centers_mm"][0];
    assert_eq!(c, &json!([-200.0, -300.0, 500.0]), "{mesh}");
    assert_eq!(mesh["triangles"].as_array().map(Vec::len), Some(4));
    assert!(
        v["plan"]["metrics"]["min_arm_clearance_mm"]
            .as_f64()
            .expect("clearance")
            >= 0.0
    );
}

#[tokio::test]
async fn a_pose_goal_from_a_start_state_at_another_orientation_turns_the_tool_there() {
    // MoveIt's everyday request: the robot where it stands, the tool to a pose.
    let app = app();
    let robot = armplan::robot::Robot::bundled().expect("loads");
    let start = [-0.4, 0.3, 1.4, 0.0, 1.2, 0.0];
    let target = robot.tcp_pose(
        &armplan::robot::Joints::from_slice(&[0.9, 0.4, 1.0, 0.6, 0.8, -0.5]).expect("six"),
    );
    let at_start = robot.tcp_pose(&armplan::robot::Joints::from_slice(&start).expect("six"));
    assert!(
        at_start.rotation.angle_to(&target.rotation) > 0.5,
        "a real turn"
    );
    let (p, q) = (target.translation.vector, target.rotation.quaternion());
    let mut b = body([0.0; 6]);
    let request = &mut b["motion_plan_request"];
    request["planner_id"] = json!("");
    request["start_state"]["joint_state"]["position"] = json!(start);
    request["goal_constraints"] = json!([{
        "position_constraints": [{"link_name": robot.links[robot.tcp_link].name,
            "constraint_region": {"primitive_poses": [{"position": {"x": p.x, "y": p.y, "z": p.z}}]}}],
        "orientation_constraints": [{"orientation": {"x": q.i, "y": q.j, "z": q.k, "w": q.w}}]
    }]);
    let (status, v) = post(&app, "/v1/moveit/plan", &b).await;
    assert_eq!(status, StatusCode::OK, "{v}");
    assert_eq!(v["motion_plan_response"]["error_code"]["val"], 1, "{v}");
    assert_ne!(v["plan"]["planner"], "rrt-connect", "a TCP planner's plan");
    assert_eq!(
        v["plan"]["fallback"],
        Value::Null,
        "its own, not the fallback's"
    );
    let points = v["motion_plan_response"]["trajectory"]["joint_trajectory"]["points"]
        .as_array()
        .expect("points");
    let joints = |k: usize| {
        let q: Vec<f64> = points[k]["positions"]
            .as_array()
            .expect("positions")
            .iter()
            .map(|x| x.as_f64().expect("number"))
            .collect();
        armplan::robot::Joints::from_slice(&q).expect("six")
    };
    let first = joints(0);
    assert!(
        (0..6).all(|j| (first[j] - start[j]).abs() < 1e-9),
        "{first:?}"
    );
    let end = robot.tcp_pose(&joints(points.len() - 1));
    assert!((end.translation.vector - p).norm() <= 1e-4, "0.1 mm");
    assert!(end.rotation.angle_to(&target.rotation) <= 1e-4);
}

#[tokio::test]
async fn bad_moveit_messages_are_refused_by_their_pointer_and_moveit_code() {
    let app = app();
    let goal = [1.0, 0.3, 0.2, 0.5, -0.4, 0.8];
    let refused = |patch: fn(&mut Value)| {
        let mut b = body(goal);
        patch(&mut b);
        b
    };
    let objects = "/planning_scene/world/collision_objects";
    let cases: Vec<(Value, String, i64)> = vec![
        (
            refused(|b| {
                b["planning_scene"]["world"]["collision_objects"][0]["primitives"][0]["type"] =
                    json!("torus")
            }),
            format!("{objects}/0/primitives/0/type"),
            -19,
        ),
        (
            refused(|b| {
                b["planning_scene"]["world"]["collision_objects"][1]["primitives"][0]["dimensions"] =
                    json!([0.4])
            }),
            format!("{objects}/1/primitives/0/dimensions"),
            -19,
        ),
        (
            refused(|b| {
                b["planning_scene"]["world"]["collision_objects"][0]["pose"]["orientation"] =
                    json!({"x": 0, "y": 0, "z": 0, "w": 0})
            }),
            format!("{objects}/0/pose/orientation"),
            -19,
        ),
        (
            refused(|b| {
                b["planning_scene"]["world"]["collision_objects"][0]["primitives"][0]["dimensions"]
                    [2] = json!(-0.1)
            }),
            format!("{objects}/0/primitives/0/dimensions/2"),
            -19,
        ),
        (
            refused(|b| {
                b["motion_plan_request"]["goal_constraints"][0]["joint_constraints"][0]["joint_name"] =
                    json!("elbow")
            }),
            "/motion_plan_request/goal_constraints/0/joint_constraints/0/joint_name".into(),
            -16,
        ),
        (
            refused(|b| {
                b["planning_scene"]["world"]["collision_objects"][0]["meshes"] =
                    json!([{"vertices": [], "triangles": []}])
            }),
            format!("{objects}/0/mesh_poses"),
            -19,
        ),
        (
            refused(|b| {
                let o = &mut b["planning_scene"]["world"]["collision_objects"][0];
                o["meshes"] = json!([{"vertices": [{"x": 0, "y": 0, "z": 0}, {"x": 0.1, "y": 0, "z": 0}],
                                      "triangles": [{"vertex_indices": [0, 1]}]}]);
                o["mesh_poses"] = json!([{}]);
            }),
            format!("{objects}/0/meshes/0/triangles/0/vertex_indices"),
            -19,
        ),
        (
            refused(|b| {
                let o = &mut b["planning_scene"]["world"]["collision_objects"][0];
                o["meshes"] = json!([{"vertices": [{"x": 0, "y": 0, "z": 0}, {"x": 0.1, "y": 0, "z": 0},
                                                   {"x": 0, "y": 0.1, "z": 0}],
                                      "triangles": [{"vertex_indices": [0, 1, 2.5]}]}]);
                o["mesh_poses"] = json!([{}]);
            }),
            format!("{objects}/0/meshes/0/triangles/0/vertex_indices/2"),
            -19,
        ),
        (
            refused(|b| b["motion_plan_request"]["max_velocity_scaling_factor"] = json!(1.5)),
            "/motion_plan_request/max_velocity_scaling_factor".into(),
            99999,
        ),
        (
            refused(|b| b["motion_plan_request"]["goal_contraints"] = json!([])),
            "/motion_plan_request/goal_contraints".into(),
            99999,
        ),
        (
            refused(|b| {
                b["motion_plan_request"]["start_state"]["joint_state"]["name"] = json!(["J1", "J2"])
            }),
            "/motion_plan_request/start_state/joint_state/position".into(),
            -17,
        ),
    ];
    for (b, pointer, code) in cases {
        let (status, p) = post(&app, "/v1/moveit/plan", &b).await;
        assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{pointer}: {p}");
        assert_eq!(p["pointer"], pointer, "{p}");
        assert_eq!(p["moveit_error_code"], code, "{p}");
    }
    // An unknown robot is named by the query.
    let (status, p) = post(&app, "/v1/moveit/plan?robot=nope", &body(goal)).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{p}");
    assert!(p["detail"].as_str().expect("detail").contains("nope"));
    // A start inside an object: the plan's code and MoveIt's START_STATE_IN_COLLISION.
    let mut b = body(goal);
    let home_tcp = {
        let r = armplan::robot::Robot::bundled().expect("bundled");
        r.tcp_pose(&armplan::robot::Joints::zeros(6))
            .translation
            .vector
    };
    b["planning_scene"]["world"]["collision_objects"][0]["pose"] =
        json!({"position": [home_tcp.x, home_tcp.y, home_tcp.z - 0.2]});
    let (status, p) = post(&app, "/v1/moveit/plan", &b).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{p}");
    assert_eq!(p["code"], "START_IN_COLLISION", "{p}");
    assert_eq!(p["moveit_error_code"], -10, "{p}");
}

fn mbm_problem(family: &str) -> (std::path::PathBuf, std::path::PathBuf) {
    mbm_problem_number(family, 1)
}

fn mbm_problem_number(family: &str, n: u32) -> (std::path::PathBuf, std::path::PathBuf) {
    let dir = fixture(&format!("mbm/problems/panda/{family}"));
    (
        dir.join(format!("scene{n:04}.yaml")),
        dir.join(format!("request{n:04}.yaml")),
    )
}

#[test]
fn motion_bench_maker_problems_are_solved_and_every_motion_passes_the_oracle() {
    let robot = Arc::new(
        armplan::robot::Robot::load_with(
            &fixture("mbm/panda/panda.urdf"),
            &armplan::robot::LoadOptions {
                srdf: Some(fixture("mbm/panda/panda.srdf")),
                ..armplan::robot::LoadOptions::with_package_paths(vec![fixture("mbm/panda")])
            },
        )
        .expect("MBM's Panda loads"),
    );
    // The SRDF's group ends the chain at the flange.
    assert_eq!(robot.links[robot.tcp_link].name, "panda_link8");
    // Problem 51 of the box family, with `bench --mbm`'s default seed: its path timed through
    // points 60 mm apart makes a spline that strays into the box (it failed as ARM_COLLISION
    // before the fallback timed it again through points 15 mm apart).
    for (family, n, seed) in [
        ("box_panda", 1, 0),
        ("table_pick_panda", 1, 0),
        ("bookshelf_small_panda", 1, 0),
        ("box_panda", 51, 1),
    ] {
        let (scene, request) = mbm_problem_number(family, n);
        let run = armplan::bench::mbm::run_problem(&robot, family, &scene, &request, None, seed);
        assert!(run.valid && run.solved, "{family} {n}: {:?}", run.failure);
        assert!(
            run.goal_error_rad <= 1e-6,
            "{family} {n}: {}",
            run.goal_error_rad
        );
        let oracle = run.oracle.expect("checked");
        assert!(!oracle.colliding(), "{family} {n}: {oracle:?}");
        assert!(oracle.samples > 100, "{family} {n}: {oracle:?}");
    }
}

#[test]
fn the_command_line_plans_motion_bench_maker_files_and_names_a_bad_field() {
    let (scene, request) = mbm_problem("table_pick_panda");
    let run = |scene: &std::path::Path| {
        Command::new(env!("CARGO_BIN_EXE_armplan"))
            .arg("run")
            .arg("--planning-scene")
            .arg(scene)
            .arg("--motion-plan-request")
            .arg(&request)
            .arg("--robot")
            .arg(fixture("mbm/panda/panda.urdf"))
            .arg("--srdf")
            .arg(fixture("mbm/panda/panda.srdf"))
            .arg("--package-path")
            .arg(fixture("mbm/panda"))
            .args(["--json", "-"])
            .output()
            .expect("runs")
    };
    let out = run(&scene);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(v["motion_plan_response"]["error_code"]["val"], 1);
    assert_eq!(v["plan"]["planner"], "rrt-connect");
    // A scene with a bad primitive: exit 2, the file and the field named.
    let text =
        std::fs::read_to_string(&scene)
            .expect("scene")
            .replacen("type: box", "type: torus", 1);
    let dir = tempfile::tempdir().expect("dir");
    let bad = dir.path().join("scene0001.yaml");
    std::fs::write(&bad, text).expect("write");
    let out = run(&bad);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("scene0001.yaml") && err.contains("/type") && err.contains("torus"),
        "{err}"
    );
}

#[tokio::test]
async fn hostile_numbers_and_counts_are_refused_or_bounded_never_followed() {
    let app = app();
    let goal = [1.0, 0.3, 0.2, 0.5, -0.4, 0.8];
    // A dimension of 1e308 m: refused by name.
    let mut b = body(goal);
    b["planning_scene"]["world"]["collision_objects"][0]["primitives"][0]["dimensions"][0] =
        json!(1e308);
    let (status, p) = post(&app, "/v1/moveit/plan", &b).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{p}");
    assert_eq!(
        p["pointer"],
        "/planning_scene/world/collision_objects/0/primitives/0/dimensions/0"
    );
    // A position of 1e308 m: refused by name.
    let mut b = body(goal);
    b["planning_scene"]["world"]["collision_objects"][1]["primitive_poses"][0]["position"] =
        json!([1e308, 0, 0]);
    let (status, p) = post(&app, "/v1/moveit/plan", &b).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{p}");
    assert_eq!(
        p["pointer"],
        "/planning_scene/world/collision_objects/1/primitive_poses/0/position/0"
    );
    // 1e308 s to plan: the service's own maximum, said in the warnings.
    let mut b = body(goal);
    b["motion_plan_request"]["allowed_planning_time"] = json!(1e308);
    let (status, v) = post(&app, "/v1/moveit/plan", &b).await;
    assert_eq!(status, StatusCode::OK, "{v}");
    assert!(
        v["warnings"].as_array().expect("warnings").iter().any(|w| w
            .as_str()
            .is_some_and(|w| w.contains("allowed_planning_time"))),
        "{v}"
    );
    // More objects than the server takes, and an allowed collision matrix of 20,000 names:
    // refused before anything is built from them.
    let mut b = body(goal);
    let object = b["planning_scene"]["world"]["collision_objects"][1].clone();
    let too_many = ServeConfig::default().max_obstacles + 1;
    b["planning_scene"]["world"]["collision_objects"] = json!(vec![object; too_many]);
    let (status, p) = post(&app, "/v1/moveit/plan", &b).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{p}");
    assert_eq!(
        p["pointer"], "/planning_scene/world/collision_objects",
        "{p}"
    );
    let mut b = body(goal);
    b["planning_scene"]["allowed_collision_matrix"] =
        json!({"entry_names": vec!["x"; 20_000], "entry_values": []});
    let (status, p) = post(&app, "/v1/moveit/plan", &b).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{p}");
    assert_eq!(
        p["pointer"], "/planning_scene/allowed_collision_matrix/entry_names",
        "{p}"
    );
}
