use super::*;
use crate::scenario::ScenarioError;

const BASE: &str = r#"
name = "t"
units = "mm"
start = [100, 100, 100]
goal = [900, 900, 900]
[workspace]
min = [0, 0, 0]
max = [1000, 1000, 1000]
[[obstacles]]
center = [500, 500, 500]
radius = 50
"#;

fn parse(text: &str) -> Result<Scenario, ScenarioError> {
    Scenario::parse("t.toml", text)
}

fn invalid_field(text: &str) -> (String, String) {
    match parse(text) {
        Err(ScenarioError::Invalid { file, error }) => {
            assert_eq!(file, "t.toml");
            (error.field(), error.reason)
        }
        other => panic!("expected a validation error, got {other:?}"),
    }
}

#[test]
fn millimetres_become_metres() {
    let s = parse(BASE).expect("valid");
    assert_eq!(s.request.units, Units::Millimetres);
    assert!((s.request.problem.start.x - 0.1).abs() < 1e-15);
    assert!((s.request.problem.scene.obstacles[0].radius_m - 0.05).abs() < 1e-15);
    assert_eq!(s.request.planner, PlannerKind::SdsFcDwa);
}

#[test]
fn bad_values_name_the_field_and_the_reason() {
    let (f, r) = invalid_field(&BASE.replace("radius = 50", "radius = -5"));
    assert_eq!(f, "obstacles[0].radius");
    assert!(r.contains("greater than 0"), "{r}");
    let (f, r) = invalid_field(&BASE.replace("goal = [900, 900, 900]", "goal = [900, 900, 1900]"));
    assert_eq!(f, "goal");
    assert!(r.contains("outside the workspace"), "{r}");
    let (f, _) = invalid_field(&BASE.replace("max = [1000, 1000, 1000]", "max = [1000, 0, 1000]"));
    assert_eq!(f, "workspace.max[1]");
    let (f, r) = invalid_field(&format!("{BASE}\n[sds]\nsegments = 100000000\n"));
    assert_eq!(f, "sds.segments");
    assert!(r.contains("between"), "{r}");
    let (f, _) = invalid_field(&format!("{BASE}\n[agent]\ndt = 0\n"));
    assert_eq!(f, "agent.dt");
    let (f, r) = invalid_field(&format!("{BASE}\n[expect.astar]\nsuccess = true\n"));
    assert_eq!(f, "expect.astar");
    assert!(r.contains("unknown planner"), "{r}");
    let (f, _) = invalid_field(&BASE.replace(
        "radius = 50",
        "radius = 50\nmotion = { kind = \"shuttle\", speed = 10, to = [500, 500, 500] }",
    ));
    assert_eq!(f, "obstacles[0].motion.to");
    let (f, _) = invalid_field(&BASE.replace(
        "radius = 50",
        "radius = 50\nmotion = { kind = \"shuttle\", speed = 10 }",
    ));
    assert_eq!(f, "obstacles[0].motion.kind");
}

#[test]
fn a_workspace_error_quotes_the_files_units() {
    let text = BASE.replace("max = [1000, 1000, 1000]", "max = [1000, -5, 1000]");
    let (field, reason) = invalid_field(&text);
    assert_eq!(field, "workspace.max[1]");
    assert!(reason.contains("-5 mm <= 0 mm"), "{reason}");
}

#[test]
fn expect_tables_take_the_typed_codes_and_refuse_unknown_ones() {
    let ok = parse(&format!(
        "{BASE}[expect.sds]\nsuccess = false\nfailure = \"PLANNING_FAILED\"\nreason = \"STALLED\"\n"
    ))
    .expect("known codes");
    let e = &ok.expectations[0].1;
    assert_eq!(e.failure, Some(crate::plan::Code::PlanningFailed));
    assert_eq!(e.reason, Some(crate::plan::Reason::Stalled));
    match parse(&format!(
        "{BASE}[expect.sds]\nfailure = \"PLANING_FAILED\"\n"
    )) {
        Err(ScenarioError::Parse { message, .. }) => {
            assert!(
                message.contains("PLANNING_FAILED"),
                "lists the known codes: {message}"
            )
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
}

#[test]
fn malformed_files_name_the_problem() {
    for (text, needle) in [
        (
            BASE.replace("radius = 50", "radius = 50\ncolour = \"red\""),
            "colour",
        ),
        (
            BASE.replace("units = \"mm\"", "units = \"furlong\""),
            "furlong",
        ),
        (
            BASE.replace("start = [100, 100, 100]", "start = [100, 100]"),
            "start",
        ),
        ("name = ".to_owned(), "line 1"),
        (BASE.replace("radius = 50", "radius = nan"), "finite"),
    ] {
        match parse(&text) {
            Err(e @ (ScenarioError::Parse { .. } | ScenarioError::Invalid { .. })) => {
                let msg = e.to_string();
                assert!(msg.starts_with("t.toml: "), "{msg}");
                assert!(msg.contains(needle), "`{needle}` not in: {msg}");
            }
            other => panic!("expected an error for {text}, got {other:?}"),
        }
    }
}

#[test]
fn shuttles_read_both_ways() {
    let about = parse(&BASE.replace(
            "radius = 50",
            "radius = 50\nmotion = { kind = \"shuttle\", axis = [0, 0, 2], amplitude = 100, speed = 50 }",
        ))
        .expect("valid");
    let m = &about.request.problem.scene.obstacles[0].motion;
    assert!((m.center_at(2.0).z - 0.6).abs() < 1e-12, "up 100 mm in 2 s");
    let to = parse(&BASE.replace(
        "radius = 50",
        "radius = 50\nmotion = { kind = \"shuttle\", to = [300, 500, 500], speed = 100 }",
    ))
    .expect("valid");
    let m = &to.request.problem.scene.obstacles[0].motion;
    assert!((m.center_at(2.0).x - 0.3).abs() < 1e-12);
    assert!((m.center_at(4.0).x - 0.5).abs() < 1e-12);
}
