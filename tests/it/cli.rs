//! The `armplan` binary end to end: exit codes, messages, the JSON report.

use armplan::robot::Joints;
use std::process::{Command, Output};

use serde_json::Value;

use crate::fixture;

fn armplan(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_armplan"))
        .args(args)
        .current_dir(std::env::temp_dir())
        .output()
        .expect("armplan runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn run_prints_a_summary_and_a_json_report_on_stdout() {
    let o = armplan(&["run", "paper-dynamic", "--planner", "sds", "--json", "-"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let summary = stderr(&o);
    for line in [
        "sds",
        "success",
        "iterations",
        "path length",
        "min clearance",
        "planning time",
    ] {
        assert!(summary.contains(line), "summary lacks {line}: {summary}");
    }
    let report: Value = serde_json::from_str(&stdout(&o)).expect("stdout is the JSON report");
    assert_eq!(report["scenario"], "paper-dynamic");
    assert_eq!(report["planner"], "sds");
    assert_eq!(report["success"], true);
    assert_eq!(report["units"], "m");
    assert_eq!(report["obstacles_frozen_at_t0"], true);
    let iterations = report["iterations"].as_u64().expect("iterations");
    let energy = report["energy"].as_array().expect("energy");
    assert_eq!(energy.len() as u64, iterations + 1);
    let path = report["path"].as_array().expect("path");
    assert_eq!(path[0], serde_json::json!([1.0, 1.0, 1.0]));
    assert_eq!(path[path.len() - 1], serde_json::json!([6.0, 6.0, 6.0]));
    assert!(report["path_length"].as_f64().expect("length") > 8.66);
    assert!(report["min_clearance"].as_f64().expect("clearance") > 0.0);
    assert!(
        report["plan_time_ms"].as_f64().is_some_and(f64::is_finite),
        "{report}"
    );
    assert!(
        !report["key_nodes"]
            .as_array()
            .expect("key nodes")
            .is_empty()
    );
}

#[test]
fn the_default_planner_reports_its_steps_weights_and_guidance() {
    let o = armplan(&["run", "paper-dynamic", "--json", "-"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: Value = serde_json::from_str(&stdout(&o)).expect("JSON");
    assert_eq!(r["planner"], "sds-fcdwa");
    assert_eq!(r["obstacles_frozen_at_t0"], false);
    let steps = r["steps"].as_array().expect("steps");
    assert_eq!(
        steps.len() as u64,
        r["iterations"].as_u64().expect("iterations")
    );
    for key in [
        "t_s",
        "position",
        "yaw_rad",
        "pitch_rad",
        "v",
        "r_rad_s",
        "q_rad_s",
        "alpha",
        "beta",
        "gamma",
        "mu",
        "clearance",
        "target",
    ] {
        assert!(!steps[0][key].is_null(), "step field {key}");
    }
    let duration = r["duration_s"].as_f64().expect("duration");
    let last_t = steps[steps.len() - 1]["t_s"].as_f64().expect("t");
    // The control steps end where the goal tolerance is entered; the final approach to the
    // goal itself, at rest, follows (it is in the path and its times, not in the steps).
    let times = r["times_s"].as_array().expect("times");
    assert_eq!(times.len(), r["path"].as_array().expect("path").len());
    let end = times.last().and_then(|t| t.as_f64()).expect("end");
    assert!(
        duration > last_t && (duration - end).abs() < 1e-9,
        "{duration} vs {last_t}, {end}"
    );
    assert!(
        r["goal_error"].as_f64().expect("goal error") < 1e-9,
        "{}",
        r["goal_error"]
    );
    assert!(r["global_path"].as_array().expect("global path").len() > 2);
    assert!(r["global_iterations"].as_u64().expect("SDS iterations") > 0);
    assert!(r["min_clearance"].as_f64().expect("clearance") > 0.0);
}

#[test]
fn a_failed_local_run_reports_its_reason_and_what_it_executed() {
    // FC-DWA on the wrist scene, allowed too few control steps to get round its sphere, and
    // no joint-space fallback (the orientation must hold all the way).
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = dir.path().join("short.toml");
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenarios/arm-wrist.toml"
    ))
    .expect("bundled scene");
    std::fs::write(
        &scene,
        format!("{text}\n[dwa]\nmax_steps = 150\n\n[arm]\nfallback = false\n"),
    )
    .expect("written");
    let path = scene.to_str().expect("utf-8 path");
    let o = armplan(&["run", path, "--planner", "fcdwa", "--json", "-"]);
    assert_eq!(o.status.code(), Some(1));
    let r: Value = serde_json::from_str(&stdout(&o)).expect("JSON");
    assert_eq!(r["success"], false);
    assert_eq!(r["failure"]["code"], "PLANNING_FAILED");
    assert_eq!(r["failure"]["reason"], "STEP_CAP");
    assert!(
        r["path"].as_array().expect("path").len() > 100,
        "the executed path is kept"
    );
    assert!(r["path_length"].is_null(), "no metrics for a failure");
}

#[test]
fn run_writes_the_json_report_and_the_joint_csv_of_an_arm_scene() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("arm.json");
    let csv = dir.path().join("arm.csv");
    let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/arm-paper.toml");
    let o = armplan(&[
        "run",
        scenario,
        "--json",
        out.to_str().expect("utf-8 path"),
        "--csv",
        csv.to_str().expect("utf-8 path"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("arm clearance"), "{}", stdout(&o));
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(&out).expect("report written"))
            .expect("JSON");
    assert_eq!(
        report["planner"], "sds-fcdwa",
        "the scene's default planner"
    );
    assert_eq!(report["units"], "mm");
    assert_eq!(report["path"][0], serde_json::json!([110.0, -155.0, 230.0]));
    assert!(report["path_length"].as_f64().expect("length") > 400.0);
    assert_eq!(
        report["arm_replanned"], false,
        "the first plan keeps the tool clear"
    );
    let jt = &report["joint_trajectory"];
    assert_eq!(
        jt["joint_names"],
        serde_json::json!(["J1", "J2", "J3", "J4", "J5", "J6"])
    );
    let points = jt["points"].as_array().expect("points");
    assert!(points.len() > 10);
    for key in [
        "t_s",
        "positions_rad",
        "velocities_rad_s",
        "accelerations_rad_s2",
    ] {
        assert!(!points[0][key].is_null(), "{key}");
    }
    // The CSV: the documented header, one row per point.
    let text = std::fs::read_to_string(&csv).expect("CSV written");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    assert_eq!(header[0], "t_s");
    assert_eq!(header[1], "J1_rad");
    assert_eq!(header[7], "J1_rad_s");
    assert_eq!(&header[13..17], ["x_mm", "y_mm", "z_mm", "clearance_mm"]);
    assert_eq!(header[17], "J1_rad_s2");
    assert_eq!(header.len(), 23);
    let robot = armplan::robot::Robot::bundled().expect("robot");
    let rows: Vec<Vec<f64>> = lines
        .map(|l| {
            l.split(',')
                .map(|x| x.parse::<f64>().expect("number"))
                .collect()
        })
        .collect();
    assert_eq!(rows.len(), points.len());
    let scene = armplan::scenario::Scenario::load(std::path::Path::new(scenario))
        .expect("scenario")
        .request
        .problem
        .scene;
    let margin_m = robot.safety_margin_m;
    assert!(margin_m > 0.0, "the bundled robot keeps a margin");
    for row in &rows {
        let q = Joints::from_fn(6, |j| row[1 + j]);
        for (j, joint) in robot.joints.iter().enumerate() {
            assert!(joint.contains(q[j]), "{} out of limits", joint.name);
            assert!(
                row[7 + j].abs() <= joint.velocity_rad_s * (1.0 + 1e-9),
                "{} too fast",
                joint.name
            );
        }
        // Independent whole-arm check at the row's time (k + the URDF's geometry).
        let (clearance, link) = crate::independent_arm_clearance(&q, &scene, row[0]);
        assert!(
            clearance >= margin_m - 1e-9,
            "t = {}: {link} at {clearance} m",
            row[0]
        );
        assert!((row[16] * 1e-3 - clearance).abs() < 1e-6, "CSV clearance");
    }
    for w in rows.windows(2) {
        assert!(w[1][0] > w[0][0], "time increases");
        for j in 0..6 {
            assert!(
                (w[1][1 + j] - w[0][1 + j]).abs() <= 0.1 + 1e-12,
                "J{} jumps at t = {}",
                j + 1,
                w[1][0]
            );
        }
    }
    assert!((rows[0][13] - 110.0).abs() < 1e-6 && (rows[0][14] + 155.0).abs() < 1e-6);
    // Issue 12's guarantees, from the CSV alone. At rest at both ends, and the last row's TCP
    // (by FK of its joints, not only the reported column) at the goal within 0.1 mm.
    let (first, last) = (&rows[0], &rows[rows.len() - 1]);
    assert!(
        first[7..13]
            .iter()
            .chain(&last[7..13])
            .all(|v| v.abs() < 1e-9)
    );
    let goal_mm = [405.0, 185.0, 325.0];
    let q_end = Joints::from_fn(6, |j| last[1 + j]);
    let tcp_end = robot.tcp_pose(&q_end).translation.vector * 1e3;
    let off_mm = (0..3)
        .map(|k| (tcp_end[k] - goal_mm[k]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(off_mm <= 0.1, "ends {off_mm} mm from the goal");
    // ... with the start's (kept) orientation.
    let q_start = Joints::from_fn(6, |j| first[1 + j]);
    let turned =
        (robot.tcp_pose(&q_start).rotation.inverse() * robot.tcp_pose(&q_end).rotation).angle();
    assert!(turned < 1e-4, "orientation kept: {turned} rad");
    // Each interval is the cubic Hermite of its rows' positions and velocities; its end
    // accelerations are the rows' `_rad_s2` (so the motion is C2 and the columns agree), and
    // velocity and acceleration stay within the limits everywhere on it.
    let limits = armplan::robot::arm::joint_limits(&robot);
    for w in rows.windows(2) {
        let h = w[1][0] - w[0][0];
        for (j, joint) in robot.joints.iter().enumerate() {
            let (v_max, a_max) = (limits.velocity_rad_s[j], limits.acceleration_rad_s2[j]);
            let (q0, q1, v0, v1) = (w[0][1 + j], w[1][1 + j], w[0][7 + j], w[1][7 + j]);
            let d = (q1 - q0) / h;
            let a0 = (6.0 * d - 4.0 * v0 - 2.0 * v1) / h;
            let a1 = (-6.0 * d + 2.0 * v0 + 4.0 * v1) / h;
            let scale = a_max.max(1.0);
            assert!(
                (a0 - w[0][17 + j]).abs() <= 1e-5 * scale
                    && (a1 - w[1][17 + j]).abs() <= 1e-5 * scale,
                "{} at t = {}: Hermite accelerations {a0} {a1}, reported {} {}",
                joint.name,
                w[0][0],
                w[0][17 + j],
                w[1][17 + j]
            );
            for f in 0..=16 {
                let s = h * f as f64 / 16.0;
                let v = v0 + a0 * s + (a1 - a0) / h * s * s / 2.0;
                let a = a0 + (a1 - a0) / h * s;
                assert!(v.abs() <= v_max * (1.0 + 1e-6), "{} too fast", joint.name);
                assert!(
                    a.abs() <= a_max * (1.0 + 1e-6),
                    "{} accelerates too hard",
                    joint.name
                );
            }
        }
    }
}

#[test]
fn an_arm_collision_is_a_named_failure_and_csv_needs_a_robot() {
    // The forearm overlaps a sphere at the start pose: no re-plan can fix that.
    let scene = crate::fixture("forearm-at-start.toml");
    let o = armplan(&["run", scene.to_str().expect("utf-8"), "--json", "-"]);
    assert_eq!(o.status.code(), Some(1));
    let r: Value = serde_json::from_str(&stdout(&o)).expect("JSON");
    assert_eq!(r["failure"]["reason"], "ARM_COLLISION");
    let message = r["failure"]["message"].as_str().expect("message");
    assert!(
        message.contains("link forearm") && message.contains("obstacle 0"),
        "{message}"
    );
    assert!(message.contains("t = 0.00 s"), "{message}");
    let o = armplan(&["run", "paper-dynamic", "--csv", "/tmp/never.csv"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("--csv needs an arm scenario"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn a_goal_inside_an_obstacle_fails_with_its_own_code() {
    let file = fixture("goal-in-obstacle.toml");
    let o = armplan(&["run", file.to_str().expect("utf-8"), "--json", "-"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let report: Value = serde_json::from_str(&stdout(&o)).expect("JSON");
    assert_eq!(report["success"], false);
    assert_eq!(report["failure"]["code"], "GOAL_IN_COLLISION");
    assert!(report["path"].as_array().expect("path").is_empty());
    let file = fixture("start-in-obstacle.toml");
    let o = armplan(&["run", file.to_str().expect("utf-8"), "--json", "-"]);
    assert_eq!(o.status.code(), Some(1));
    let report: Value = serde_json::from_str(&stdout(&o)).expect("JSON");
    assert_eq!(report["failure"]["code"], "START_IN_COLLISION");
}

#[test]
fn input_errors_exit_2_with_a_clear_message_and_no_panic() {
    let file = concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.toml");
    let cases: [(&[&str], &str); 6] = [
        (
            &["run", "paper-dynamic", "--planner", "astar"],
            "unknown planner `astar`",
        ),
        (
            &["run", "/no/such/dir/scene.toml"],
            "/no/such/dir/scene.toml: cannot read",
        ),
        (
            &["run", "no-such-scene"],
            "no scenario file or bundled scenario named `no-such-scene`",
        ),
        (&["check", "no-such-scene"], "no-such-scene"),
        (
            &["run", "crossing", "--plot", file],
            "cannot create the plot directory",
        ),
        (
            &[
                "serve",
                "--addr",
                "127.0.0.1:0",
                "--robot",
                "/no/such/arm.urdf",
            ],
            "/no/such/arm.urdf",
        ),
    ];
    for (args, needle) in cases {
        let o = armplan(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        let err = stderr(&o);
        assert!(err.contains(needle), "{args:?}: `{needle}` not in {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}

#[test]
fn an_invalid_scenario_file_names_the_file_and_the_field() {
    let dir = tempfile::tempdir().expect("temp dir");
    let bad = dir.path().join("bad.toml");
    let text = std::fs::read_to_string(fixture("goal-in-obstacle.toml"))
        .expect("fixture")
        .replace("radius = 1", "radius = -1");
    std::fs::write(&bad, text).expect("write");
    let o = armplan(&["run", bad.to_str().expect("utf-8")]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(err.contains("bad.toml"), "{err}");
    assert!(err.contains("obstacles[0].radius"), "{err}");
    assert!(err.contains("greater than 0"), "{err}");
}

#[test]
fn scenarios_lists_the_bundled_scenes() {
    let o = armplan(&["scenarios"]);
    assert!(o.status.success());
    let out = stdout(&o);
    for name in ["paper-dynamic", "dense-static", "arm-paper"] {
        assert!(out.contains(name), "{out}");
    }
}

#[test]
fn check_passes_the_bundled_scenarios_and_fails_on_a_miss() {
    let o = armplan(&["check"]);
    assert!(o.status.success(), "{}{}", stdout(&o), stderr(&o));
    assert!(stdout(&o).contains("0 failed"), "{}", stdout(&o));
    let wrong = fixture("wrong-expectation.toml");
    let goal = fixture("goal-in-obstacle.toml");
    let o = armplan(&[
        "check",
        goal.to_str().expect("utf-8"),
        wrong.to_str().expect("utf-8"),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stdout(&o));
    let out = stdout(&o);
    assert!(
        out.contains("PASS goal-in-obstacle"),
        "expected failure is a pass: {out}"
    );
    assert!(out.contains("FAIL wrong-expectation"), "{out}");
    assert!(out.contains("path_length_le"), "{out}");
}

#[test]
fn serve_listens_answers_and_shuts_down_gracefully_on_sigterm() {
    use std::io::{Read, Write};

    let (mut child, addr, mut log) = crate::spawn_server();
    let mut stream = std::net::TcpStream::connect(&addr).expect("connect");
    stream
        .write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
        .expect("write");
    let mut reply = String::new();
    stream.read_to_string(&mut reply).expect("read");
    assert!(reply.starts_with("HTTP/1.1 200"), "{reply}");
    assert!(reply.contains("\"status\":\"ok\""));
    let pid = i32::try_from(child.id()).expect("pid");
    // SAFETY: sending a signal to our own child process.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
    let status = child.wait().expect("exits");
    assert!(status.success(), "{status:?}");
    let mut rest = String::new();
    log.read_to_string(&mut rest).expect("log");
    assert!(rest.contains("shutting down"), "{rest}");
    assert!(
        !rest.contains('\u{1b}'),
        "no terminal colours in a piped log"
    );
}

/// The data lines of a plotters SVG (polylines drawn 2 px wide with more than the legend
/// swatch's 2 points: stroke colour and point count) and every text in it.
fn svg_series(path: &std::path::Path) -> (Vec<(String, usize)>, Vec<String>) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let doc = roxmltree::Document::parse(&text).expect("well-formed SVG");
    let lines = doc
        .descendants()
        .filter(|n| n.has_tag_name("polyline") && n.attribute("stroke-width") == Some("2"))
        .map(|n| {
            let points = n
                .attribute("points")
                .unwrap_or("")
                .split_whitespace()
                .count();
            (n.attribute("stroke").unwrap_or("").to_owned(), points)
        })
        .filter(|(_, points)| *points > 2)
        .collect();
    let texts = doc
        .descendants()
        .filter(|n| n.has_tag_name("text"))
        .filter_map(|n| n.text())
        .map(|t| t.trim().to_owned())
        .collect();
    (lines, texts)
}

#[test]
fn run_and_bench_write_svg_plots_with_their_series() {
    let dir = tempfile::tempdir().expect("temp dir");
    let o = armplan(&[
        "run",
        "arm-paper",
        "--plot",
        dir.path().to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // Fig. 6: four weight series over the whole run.
    let (lines, texts) = svg_series(&dir.path().join("weights.svg"));
    assert_eq!(lines.len(), 4, "{lines:?}");
    assert!(lines.iter().all(|(_, n)| *n > 50));
    for label in [
        "alpha (yaw heading)",
        "beta (pitch heading)",
        "gamma (obstacle)",
        "mu (speed)",
    ] {
        assert!(texts.iter().any(|t| t == label), "{label} in the legend");
    }
    // Fig. 10 and the clearance: the TCP's speed; TCP and whole-arm clearance.
    let (lines, _) = svg_series(&dir.path().join("speed.svg"));
    assert_eq!(lines.len(), 1);
    let (lines, texts) = svg_series(&dir.path().join("clearance.svg"));
    assert_eq!(lines.len(), 2, "{lines:?}");
    assert!(texts.iter().any(|t| t == "whole arm (every link)"));
    // Fig. 8: the global SDS energy, one point per iteration and the start.
    let (lines, _) = svg_series(&dir.path().join("energy.svg"));
    assert_eq!(lines.len(), 1);
    assert!(lines[0].1 >= 3);
    // Three projections, each with the global path and the executed path.
    let (lines, texts) = svg_series(&dir.path().join("path.svg"));
    for name in ["xy", "xz", "yz"] {
        assert!(texts.iter().any(|t| t == name), "{name} panel");
    }
    assert_eq!(
        lines.len(),
        6,
        "global + executed path in 3 panels: {lines:?}"
    );
    assert!(texts.iter().any(|t| t == "key nodes"));

    // A static planner has no weights: the file says so instead of plotting nothing silently.
    let o = armplan(&[
        "run",
        "dense-static",
        "--planner",
        "sds",
        "--plot",
        dir.path().to_str().expect("utf-8"),
    ]);
    assert!(o.status.success());
    let (lines, texts) = svg_series(&dir.path().join("weights.svg"));
    assert!(lines.is_empty());
    assert!(texts.iter().any(|t| t.ends_with("no data")), "{texts:?}");

    // Bench: one bar per planner and scenario, the planners in the legend.
    let o = armplan(&[
        "bench",
        "--planners",
        "sds,rrt",
        "--scenarios",
        "arm-paper,arm-wrist",
        "--seeds",
        "1",
        "--plot",
        dir.path().to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for name in ["path_length.svg", "min_clearance.svg", "iterations.svg"] {
        let text = std::fs::read_to_string(dir.path().join(name)).expect("written");
        let doc = roxmltree::Document::parse(&text).expect("SVG");
        let bars = doc
            .descendants()
            .filter(|n| {
                n.has_tag_name("rect")
                    && n.attribute("fill")
                        .is_some_and(|f| f == "#1F77B4" || f == "#FF7F0E")
            })
            .count();
        // 2 planners × 2 scenarios, plus the 2 legend swatches.
        assert_eq!(bars, 6, "{name}");
        let texts: Vec<&str> = doc
            .descendants()
            .filter_map(|n| n.text())
            .map(str::trim)
            .collect();
        assert!(
            texts.contains(&"arm-wrist") && texts.contains(&"rrt"),
            "{name}"
        );
    }
}

#[test]
fn a_robot_with_unloadable_meshes_is_refused_by_serve_and_described_by_robot() {
    let dir = tempfile::tempdir().expect("tmp");
    let urdf = dir.path().join("ur5e.urdf");
    std::fs::copy(crate::fixture("ur5e/ur5e.urdf"), &urdf).expect("copy");
    let urdf = urdf.display().to_string();
    // `serve` does not start with geometry it cannot check.
    let o = armplan(&["serve", "--addr", "127.0.0.1:0", "--robot", &urdf]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("link `base_link_inertia`"), "{err}");
    assert!(err.contains("package `ur_description` not found"), "{err}");
    // With the package path, `armplan robot` describes it: meshes, side frames, pairs.
    let packages = crate::fixture("ur5e/packages").display().to_string();
    let fixture = crate::fixture("ur5e/ur5e.urdf").display().to_string();
    let o = armplan(&["robot", &fixture, "--package-path", &packages]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("TCP link `tool0`"), "{out}");
    assert!(
        out.contains("base                     frame  0 (fixed to `base_link`)"),
        "{out}"
    );
    assert!(
        out.contains("checked  shoulder_link – wrist_2_link"),
        "{out}"
    );
    assert!(out.contains("warning: no acceleration limit"), "{out}");
    // Allowed with a warning.
    let o = armplan(&["robot", &urdf, "--allow-missing-geometry"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("NOT checked"), "{}", stdout(&o));
}

#[test]
fn bench_takes_parameter_overrides_and_names_a_bad_one() {
    let dir = tempfile::tempdir().expect("tmp");
    let run = |params: &str| {
        let file = dir.path().join("p.toml");
        std::fs::write(&file, params).expect("write");
        let file = file.display().to_string();
        armplan(&[
            "bench",
            "--random",
            "3",
            "--seed",
            "2",
            "--planners",
            "fcdwa",
            "--format",
            "json",
            "--params",
            &file,
        ])
    };
    let path = run("[dwa]\ndist_mode = \"path\"\n");
    let rollout = run("[dwa]\ndist_mode = \"rollout\"\n");
    assert!(
        path.status.success() && rollout.status.success(),
        "{}",
        stderr(&path)
    );
    // The reading changes the runs: the lengths and clearances differ.
    let figures = |o: &Output| {
        let v: serde_json::Value = serde_json::from_str(&stdout(o)).expect("json");
        let row = &v["rows"][0];
        (row["path_length"].clone(), row["min_clearance"].clone())
    };
    assert_ne!(figures(&path), figures(&rollout));
    // An override that makes a parameter invalid is an input error naming it.
    let bad = run("[dwa]\nds = -1\n");
    assert_eq!(bad.status.code(), Some(2), "{}", stderr(&bad));
    assert!(stderr(&bad).contains("dwa.ds"), "{}", stderr(&bad));
    let unknown = run("[dwa]\nnope = 1\n");
    assert_eq!(unknown.status.code(), Some(2));
    assert!(stderr(&unknown).contains("nope"), "{}", stderr(&unknown));
}

/// `serve --log-format json`: one JSON object per log line, the request log with its fields;
/// `/metrics` over the real server counts the request.
#[test]
fn serve_logs_json_lines_and_exposes_metrics() {
    use std::io::{BufRead, Read, Write};

    let (mut child, addr, mut log) = crate::spawn_server_with(&["--log-format", "json"]);
    let get = |path: &str| {
        let mut stream = std::net::TcpStream::connect(&addr).expect("connect");
        stream
            .write_all(
                format!("GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n").as_bytes(),
            )
            .expect("write");
        let mut reply = String::new();
        stream.read_to_string(&mut reply).expect("read");
        reply
    };
    assert!(get("/healthz").starts_with("HTTP/1.1 200"));
    let metrics = get("/metrics");
    assert!(metrics.starts_with("HTTP/1.1 200"), "{metrics}");
    assert!(
        metrics.contains(r#"armplan_http_requests_total{route="/healthz",status="200"} 1"#),
        "{metrics}"
    );
    assert!(metrics.contains("armplan_connections_open"), "{metrics}");
    let pid = i32::try_from(child.id()).expect("pid");
    // SAFETY: sending a signal to our own child process.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
    assert!(child.wait().expect("exits").success());
    let mut lines = Vec::new();
    let mut line = String::new();
    while matches!(log.read_line(&mut line), Ok(n) if n > 0) {
        lines.push(std::mem::take(&mut line));
    }
    let records: Vec<Value> = lines
        .iter()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}")))
        .collect();
    let request = records
        .iter()
        .find(|r| r["path"] == "/healthz")
        .expect("the request is logged");
    assert_eq!(request["status"], 200);
    assert!(
        request["request_id"]
            .as_str()
            .is_some_and(|s| s.starts_with("req-"))
    );
}

/// Issue 13, item 4: the amplifying request (a small body, 256 slowly moving spheres and a
/// fine `sample_period_s`: megabytes of answer) driven repeatedly at a real server with a small
/// `--store-bytes` leaves its resident memory flat.
#[test]
fn the_servers_memory_stays_bounded_under_the_amplifying_request() {
    use rand::{Rng, SeedableRng};
    use std::io::{Read, Write};

    let (mut child, addr, _log) = crate::spawn_server_with(&["--store-bytes", "4194304"]);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let obstacles: Vec<Value> = (0..256)
        .map(|_| {
            let c = [
                rng.random_range(-600.0..-380.0),
                rng.random_range(-500.0..500.0),
                rng.random_range(100.0..800.0),
            ];
            serde_json::json!({"center_mm": c, "radius_mm": 10, "motion":
                {"kind": "shuttle", "to_mm": [c[0], c[1], c[2] + 50.0], "speed_mm_s": 5}})
        })
        .collect();
    let body = serde_json::json!({
        "start": {"tcp_mm": [110, -155, 230]}, "goal_mm": [405, 185, 325],
        "obstacles": obstacles, "time_budget_ms": 30000, "sample_period_s": 0.002,
        "velocity_scaling": 0.18
    })
    .to_string();
    let rss_mib = || {
        let status = std::fs::read_to_string(format!("/proc/{}/status", child.id()))
            .expect("the server's /proc status");
        status
            .lines()
            .find_map(|l| l.strip_prefix("VmRSS:"))
            .and_then(|v| v.split_whitespace().next()?.parse::<f64>().ok())
            .expect("VmRSS")
            / 1024.0
    };
    let mut answer_bytes = 0;
    let mut after = Vec::new();
    for k in 0..12 {
        let mut stream = std::net::TcpStream::connect(&addr).expect("connect");
        write!(
            stream,
            "POST /v1/plans HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
            body.len()
        )
        .expect("write");
        let mut reply = Vec::new();
        stream.read_to_end(&mut reply).expect("read");
        assert!(reply.starts_with(b"HTTP/1.1 200"), "request {k}");
        answer_bytes = reply.len();
        after.push(rss_mib());
    }
    let _ = child.kill();
    let _ = child.wait();
    assert!(
        answer_bytes > 3 << 20,
        "an amplifying answer: {answer_bytes} bytes"
    );
    // Twelve answers of several MB each would be ~50 MB more if kept; the store keeps 4 MiB.
    let growth = after[11] - after[3];
    assert!(
        growth < 32.0,
        "RSS grew {growth:.0} MiB between the 4th and the 12th request: {after:?}"
    );
}

#[test]
fn simulate_runs_an_online_session_in_closed_loop_and_refuses_what_it_cannot_run() {
    let dir = tempfile::tempdir().expect("tempdir");
    let csv = dir.path().join("sim.csv");
    let o = armplan(&[
        "simulate",
        "arm-stops-in-way",
        "--noise-mm",
        "2",
        "--latency-ms",
        "20",
        "--json",
        "-",
        "--csv",
        csv.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_str(&stdout(&o)).expect("JSON report");
    assert_eq!(report["success"], true, "{report}");
    assert_eq!(report["ending"], "arrived");
    assert_eq!(report["observed_obstacles"], 1);
    assert!(report["min_clearance_mm"].as_f64().expect("mm") > 0.0);
    assert!(stderr(&o).contains("ARRIVED"), "{}", stderr(&o));
    let rows = std::fs::read_to_string(&csv).expect("CSV written");
    assert_eq!(
        rows.lines().count(),
        report["steps"].as_u64().expect("steps") as usize + 2,
        "a header, the start and one row per command"
    );
    // A point-agent scene has no arm to move; a planner a session cannot run is named.
    let o = armplan(&["simulate", "paper-dynamic"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("has no robot"), "{}", stderr(&o));
    let o = armplan(&["simulate", "arm-wrist", "--planner", "rrt-star"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--planner"), "{}", stderr(&o));
    let o = armplan(&["simulate", "arm-wrist", "--noise-mm", "NaN"]);
    assert_eq!(o.status.code(), Some(2));
    for ms in ["0", "5001", "fast"] {
        let o = armplan(&["simulate", "arm-wrist", "--replan-budget-ms", ms]);
        assert_eq!(o.status.code(), Some(2), "{ms}");
        assert!(stderr(&o).contains("--replan-budget-ms"), "{}", stderr(&o));
    }
}
