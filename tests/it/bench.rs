//! `armplan bench`: the random suite never yields a colliding success, and the tables carry
//! every planner of Table 4 beside the paper's figures.

use std::process::Command;

use armplan::bench::{self, random::RandomSuite};
use armplan::geometry::point_segment_distance;
use armplan::plan::{PlanContext, PlannerKind};
use armplan::scenario::runner;
use serde_json::Value;

#[test]
fn no_planner_reports_a_colliding_success_on_a_random_suite() {
    let suite = RandomSuite {
        count: 12,
        seed: 3,
        obstacles: 18,
        moving_share: 0.3,
    };
    let mut successes = 0;
    for s in bench::random::generate(&suite) {
        let scene = s.request.problem.agent_scene();
        for planner in PlannerKind::ALL {
            let run = runner::run(&s, planner, PlanContext::new(1, None));
            let Ok(done) = run.outcome() else { continue };
            successes += 1;
            let path = &done.plan.path;
            let mut min = f64::INFINITY;
            match &done.plan.times_s {
                // Static planners: the obstacles where they are at t = 0, exactly.
                None => {
                    for w in path.windows(2) {
                        for o in &scene.obstacles {
                            let c = o.center_at(0.0);
                            min = min.min(point_segment_distance(&c, &w[0], &w[1]) - o.radius_m);
                        }
                    }
                }
                // Dynamic planners: each obstacle where it is when the point is reached,
                // sampled densely along every segment.
                Some(t) => min = crate::sampled_min_clearance(&scene, path, t, 0.0),
            }
            assert!(
                min > 0.0,
                "{} · {planner}: success with clearance {min}",
                s.name
            );
            assert!(
                path.iter().all(|p| scene.workspace.contains(p)),
                "{} · {planner}",
                s.name
            );
        }
    }
    assert!(
        successes > 12 * PlannerKind::ALL.len() / 2,
        "most runs succeed: {successes}"
    );
}

fn armplan(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_armplan"))
        .args(args)
        .current_dir(std::env::temp_dir())
        .output()
        .expect("armplan runs")
}

#[test]
fn the_bench_table_has_all_six_planners_beside_the_paper() {
    let o = armplan(&["bench", "--seeds", "2", "--format", "json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: Value = serde_json::from_slice(&o.stdout).expect("JSON");
    let commit = r["provenance"]["commit"].as_str().unwrap_or_default();
    assert!(
        !commit.is_empty(),
        "the commit measured: {}",
        r["provenance"]
    );
    assert!(
        r["provenance"]["date_utc"]
            .as_str()
            .is_some_and(|d| d.ends_with(" UTC"))
    );
    let rows = r["rows"].as_array().expect("rows");
    for group in ["dense-static", "paper-dynamic"] {
        let planners: Vec<&str> = rows
            .iter()
            .filter(|row| row["group"] == group)
            .map(|row| row["planner"].as_str().expect("name"))
            .collect();
        assert_eq!(
            planners,
            ["dwa", "fcdwa", "sds-fcdwa", "apf", "rrt", "rrt-star"],
            "{group}"
        );
    }
    let ours = rows
        .iter()
        .find(|row| row["group"] == "dense-static" && row["planner"] == "sds-fcdwa")
        .expect("row");
    assert_eq!(ours["paper"]["path_length_m"], 12.41);
    assert_eq!(ours["success_rate"], 1.0);
    assert!(!r["claims"].as_array().expect("claims").is_empty());
    // RRT runs once per seed, the deterministic planners once.
    let rrt = rows
        .iter()
        .find(|row| row["planner"] == "rrt")
        .expect("rrt");
    assert_eq!(rrt["runs"], 2);
    assert_eq!(ours["runs"], 1);
}

#[test]
fn bench_writes_csv_and_markdown_and_rejects_bad_options() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("t.csv");
    let o = armplan(&[
        "bench",
        "--table1",
        "--format",
        "csv",
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(o.stdout.is_empty(), "the table goes to the file");
    let text = std::fs::read_to_string(&out).expect("written");
    let lines: Vec<&str> = text.lines().collect();
    assert!(lines[0].starts_with("group,planner,runs,successes,success_rate"));
    assert_eq!(
        lines.len(),
        1 + 5,
        "Table 1's four planners and FC-DWA: {text}"
    );
    assert!(
        text.contains("dwa-yaw") && text.contains(",219,14.15,"),
        "{text}"
    );

    let o = armplan(&[
        "bench",
        "--random",
        "3",
        "--seed",
        "5",
        "--planners",
        "sds-fcdwa,rrt",
    ]);
    assert!(o.status.success());
    let md = String::from_utf8_lossy(&o.stdout);
    assert!(
        md.contains("| random (3 scenes, seed 5) | sds-fcdwa |"),
        "{md}"
    );
    assert!(md.contains("solved by no planner"), "{md}");
    // Every Markdown report is headed by its provenance: the date, the commit and the host.
    let head = md.lines().nth(2).unwrap_or_default();
    assert!(
        head.starts_with("Measured 2")
            && head.contains(" UTC at commit `")
            && head.contains(" CPUs"),
        "{md}"
    );
    assert!(
        md.contains("Command: `armplan bench --random 3 --seed 5 --planners sds-fcdwa,rrt`"),
        "{md}"
    );

    for (args, needle) in [
        (&["bench", "--planners", "astar"][..], "unknown planner"),
        (&["bench", "--random", "0"][..], "--random"),
        (
            &["bench", "--random", "2", "--moving-share", "2"][..],
            "--moving-share",
        ),
        (&["bench", "--format", "xml"][..], "xml"),
    ] {
        let o = armplan(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(
            String::from_utf8_lossy(&o.stderr).contains(needle),
            "{args:?}"
        );
    }
}

/// `bench --random-arm`: random requests for the bundled arm, every returned trajectory
/// independently checked (goal within 0.1 mm, the stated interpolation, the limits on it).
#[test]
fn the_random_arm_report_checks_every_returned_trajectory() {
    let o = armplan(&[
        "bench",
        "--random-arm",
        "8",
        "--seeds",
        "1",
        "--planners",
        "sds,sds-fcdwa",
        "--format",
        "json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    let rows = v["arm_report"].as_array().expect("an arm report");
    assert_eq!(rows.len(), 2);
    let mut plans = 0;
    for r in rows {
        let planned =
            r["planned_static"].as_u64().expect("n") + r["planned_moving"].as_u64().expect("n");
        let valid = r["valid_static"].as_u64().expect("n") + r["valid_moving"].as_u64().expect("n");
        assert!(planned <= valid && valid <= 8, "{r}");
        assert_eq!(
            r["checks_passed"].as_u64(),
            Some(planned),
            "every plan passes: {r}"
        );
        if planned > 0 {
            assert!(
                r["goal_error_max_mm"].as_f64().expect("error") <= 0.1,
                "{r}"
            );
            assert!(r["velocity_ratio_max"].as_f64().expect("ratio") <= 1.0 + 1e-6);
            assert!(r["acceleration_ratio_max"].as_f64().expect("ratio") <= 1.0 + 1e-6);
        }
        plans += planned;
    }
    assert!(plans > 0, "some random requests are planned");
    // Out-of-range counts are refused with the flag named.
    let o = armplan(&["bench", "--random-arm", "0"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--random-arm"));
}

/// `bench --random-arm --robot URDF`: the suite drawn for a vendor's robot (UR5e with its
/// meshes), every returned trajectory checked the same way; `--robot` without the suite and a
/// missing file are refused.
#[test]
fn the_random_arm_suite_runs_on_a_vendors_robot() {
    let urdf = crate::fixture("ur5e/ur5e.urdf").display().to_string();
    let packages = crate::fixture("ur5e/packages").display().to_string();
    let args = [
        "bench",
        "--random-arm",
        "4",
        "--seeds",
        "1",
        "--planners",
        "sds",
        "--robot",
        urdf.as_str(),
        "--package-path",
        packages.as_str(),
    ];
    let o = armplan(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = String::from_utf8_lossy(&o.stdout);
    assert!(md.contains("requests for ur5e_robot"), "{md}");
    let o = armplan(&[&args[..], &["--format", "json"]].concat());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    let r = &v["arm_report"][0];
    let planned =
        r["planned_static"].as_u64().expect("n") + r["planned_moving"].as_u64().expect("n");
    assert!(planned > 0, "{r}");
    assert_eq!(r["checks_passed"].as_u64(), Some(planned), "{r}");
    let o = armplan(&["bench", "--robot", urdf.as_str()]);
    assert!(!o.status.success(), "--robot needs --random-arm");
    let o = armplan(&["bench", "--random-arm", "2", "--robot", "/nonexistent.urdf"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("nonexistent"));
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig { cases: 8, ..proptest::prelude::ProptestConfig::default() })]

    /// A small seeded random arm suite: every request either plans a trajectory that passes the
    /// independent check (goal, rest, interpolation, limits, whole-arm clearance on a
    /// resampling) or fails with a named code; the same request gives the same result.
    #[test]
    fn random_arm_requests_plan_safely_or_fail_by_name(seed in 0u64..1_000_000, i in 0usize..50) {
        use armplan::bench::random_arm::{self, RandomArmSuite};
        let suite = RandomArmSuite { count: i + 1, seed, moving_share: 0.25 };
        let robot = std::sync::Arc::new(armplan::robot::Robot::bundled().expect("bundled"));
        let s = random_arm::scene(&suite, &robot, i);
        let run = runner::run(&s, PlannerKind::Sds, PlanContext::new(0, None));
        let again = runner::run(&s, PlannerKind::Sds, PlanContext::new(0, None));
        match (run.outcome(), again.outcome()) {
            (Ok(done), Ok(same)) => {
                let arm = done.arm.as_ref().expect("an arm plan");
                proptest::prop_assert_eq!(&arm.trajectory.positions_rad, &same.arm.as_ref().expect("arm").trajectory.positions_rad);
                let c = random_arm::check(
                    &robot,
                    &arm.trajectory,
                    &s.request.problem.goal,
                    s.request.arm.orientation.as_ref(),
                    Some((&s.request.problem.scene, s.request.arm.safety_margin_m)),
                );
                proptest::prop_assert!(c.passes(), "{c:?}");
            }
            (Err(e), Err(f)) => {
                proptest::prop_assert_eq!(e.code(), f.code());
                proptest::prop_assert!(!e.to_string().is_empty());
            }
            _ => proptest::prop_assert!(false, "the same request gave two outcomes"),
        }
    }
}

#[test]
fn the_primary_weight_test_judges_table_1s_claims() {
    let o = armplan(&["bench", "--table1", "--format", "json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    let claims = r["claims"].as_array().expect("claims");
    assert_eq!(claims.len(), 7, "{claims:?}");
    for c in claims {
        let verdict = c["verdict"].as_str().expect("verdict");
        let ours = c["ours_percent"]
            .as_f64()
            .expect("every planner arrived: a figure");
        assert_eq!(verdict == "supported", ours > 0.0, "{c}");
    }
    // With `dist` along the path (design §3) every primary-weight planner arrives, as Table 1 says.
    assert_eq!(claims[0]["claim"], "every primary-weight planner arrives");
    assert_eq!(claims[0]["verdict"], "supported");
}

#[test]
fn the_online_suite_reports_each_kind_and_fails_on_a_contact_or_a_limit() {
    let out = armplan(&[
        "bench",
        "--online-suite",
        "6",
        "--seed",
        "4",
        "--format",
        "json",
    ]);
    let rows: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stderr)));
    let rows = rows.as_array().expect("rows");
    let kinds: Vec<&str> = rows
        .iter()
        .map(|r| r["kind"].as_str().expect("kind"))
        .collect();
    assert_eq!(kinds, ["crossing", "stop in the way", "at the goal", "all"]);
    let all = &rows[3];
    assert_eq!(all["cases"], 6);
    let n = |k: &str| all[k].as_u64().expect(k);
    // The exit code says whether any run touched what it could have avoided or passed a limit.
    let failed = n("contacts") > n("unavoidable_contacts") || n("runs_past_limits") > 0;
    assert_eq!(out.status.success(), !failed, "{all}");
    // The noise and latency belong to the online modes only, and are bounded.
    let bad = armplan(&["bench", "--noise-mm", "2"]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--online or --online-suite"));
    let bad = armplan(&["bench", "--online-suite", "3", "--latency-ms", "1e9"]);
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--latency-ms"));
    let bad = armplan(&["bench", "--online-suite", "0"]);
    assert!(!bad.status.success());
}
