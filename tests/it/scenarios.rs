//! The bundled scenarios: every one runs and meets its `[expect]` tables.

use armplan::plan::PlanContext;
use armplan::scenario::Scenario;
use armplan::scenario::runner;

#[test]
fn every_bundled_scenario_meets_its_expectations() {
    for s in Scenario::all_bundled().expect("bundled scenarios parse") {
        assert!(!s.expectations.is_empty(), "{} has no [expect]", s.name);
        for (planner, expectation) in &s.expectations {
            let run = runner::run(&s, *planner, PlanContext::new(0, None));
            let misses = expectation.check(&run);
            assert!(misses.is_empty(), "{} · {planner}: {misses:?}", s.name);
        }
    }
}

#[test]
fn the_scenario_files_on_disk_are_the_bundled_ones() {
    for (name, text) in armplan::scenario::BUNDLED {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("scenarios")
            .join(format!("{name}.toml"));
        let on_disk = std::fs::read_to_string(&path).expect("scenario file exists");
        assert_eq!(&on_disk, text, "{name}");
        let s = Scenario::load(&path).expect("valid");
        assert_eq!(&s.name, name, "file name and `name` agree");
    }
}

#[test]
fn a_cell_of_meshes_from_a_file_and_inline_is_planned_around_by_every_planner() {
    use armplan::geometry::{Motion, Obstacle, Scene, Solid};
    use armplan::plan::PlannerKind;
    use nalgebra::{Point3, UnitQuaternion, Vector3};
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/mesh-cell.toml");
    let s = Scenario::load(&path).expect("loads, with its OBJ file");
    let scene = &s.request.problem.scene;
    // The L bracket is decomposed (its hull would fill the notch); the panel is one piece.
    let pieces = |j: usize| {
        scene.obstacles[j]
            .as_solid()
            .expect("a solid")
            .piece_count()
    };
    assert!(pieces(0) >= 2, "{} pieces", pieces(0));
    assert_eq!(pieces(2), 1);
    // The same cell as the boxes the meshes are made of: the bracket's plate and upright, the
    // panel — an independent scene every plan must keep its margin from.
    let fixed = |c: [f64; 3]| Motion::Static {
        center: Point3::from(c),
    };
    let turned =
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(0.9238795, 0.0, 0.0, 0.3826834));
    let boxes = Scene {
        workspace: scene.workspace,
        obstacles: vec![
            Obstacle::solid(
                Solid::cuboid(Vector3::new(0.14, 0.12, 0.03), UnitQuaternion::identity()),
                fixed([0.29, 0.01, 0.015]),
            ),
            Obstacle::solid(
                Solid::cuboid(Vector3::new(0.02, 0.12, 0.3), UnitQuaternion::identity()),
                fixed([0.23, 0.01, 0.15]),
            ),
            scene.obstacles[1].clone(),
            Obstacle::solid(
                Solid::cuboid(Vector3::new(0.2, 0.01, 0.16), turned),
                fixed([0.33, -0.04, 0.42]),
            ),
        ]
        .into(),
    };
    let margin = s.request.arm.safety_margin_m;
    for (planner, expectation) in &s.expectations {
        let run = runner::run(&s, *planner, PlanContext::new(0, None));
        let misses = expectation.check(&run);
        assert!(misses.is_empty(), "{planner}: {misses:?}");
        let done = run.outcome().expect("a plan");
        let jt = &done.arm.as_ref().expect("an arm plan").trajectory;
        for (q, t) in jt.positions_rad.iter().zip(&jt.t_s) {
            for (cell, what) in [(scene, "the meshes"), (&boxes, "the boxes")] {
                let (c, link) = crate::independent_arm_clearance(q, cell, *t);
                assert!(
                    c >= margin - 1e-9,
                    "{planner}: {link} at {c} m from {what}, t = {t}"
                );
            }
        }
    }
    assert!(
        s.expectations
            .iter()
            .any(|(p, _)| *p == PlannerKind::SdsFcDwa)
    );
}

#[test]
fn bad_mesh_obstacles_in_a_scenario_file_name_the_field() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let base = std::fs::read_to_string(dir.join("mesh-cell.toml")).expect("fixture");
    for (from, to, field) in [
        (
            "meshes/bracket.obj",
            "meshes/missing.obj",
            "obstacles[0].mesh",
        ),
        (
            "[100, 5, 80],",
            "[100, 5, 80], [1e308, 0, 0],",
            "obstacles[2].vertices[8][0]",
        ),
        ("[1, 7, 5],", "[1, 7, 55],", "obstacles[2].triangles[11]"),
        (
            "center = [290, 10, 0]",
            "center = [290, 10, 0]\nscale = [1, 0, 1]",
            "obstacles[0].scale[1]",
        ),
        (
            "center = [290, 10, 0]",
            "center = [290, 10, 0]\nradius = 4",
            "obstacles[0].radius",
        ),
    ] {
        assert!(base.contains(from), "{from}");
        let text = base.replacen(from, to, 1);
        let file = dir.join("mesh-cell-bad.toml");
        let e = match Scenario::parse_with(
            &file.display().to_string(),
            &text,
            &armplan::robot::LoadOptions::default(),
        ) {
            Err(armplan::scenario::ScenarioError::Invalid { error, .. }) => error,
            other => panic!("{to}: {other:?}"),
        };
        assert_eq!(e.path.dotted(), field, "{e}");
    }
}
