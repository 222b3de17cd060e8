//! SDS (eqs. 1–6) on the paper's scenes and on random ones, checked by an independent exact
//! segment–sphere test.

use std::time::Duration;

use armplan::geometry::{Obstacle, Scene, Workspace, point_segment_distance};
use armplan::plan::sds;
use armplan::plan::{AgentParams, PlanContext, PlanError, PlannerParams, Problem};
use armplan::scenario::Scenario;
use nalgebra::Point3;
use proptest::prelude::*;

/// Smallest surface distance between the polyline and any sphere (obstacles at t = 0, radii
/// grown by `extra`), computed independently of the planner's own checks.
fn exact_min_clearance(scene: &Scene, path: &[Point3<f64>], extra: f64) -> f64 {
    let mut min = f64::INFINITY;
    for w in path.windows(2) {
        for o in &scene.obstacles {
            let d = point_segment_distance(&o.center_at(0.0), &w[0], &w[1]) - o.radius_m - extra;
            min = min.min(d);
        }
    }
    min
}

fn bundled(name: &str) -> Scenario {
    match Scenario::bundled(name) {
        Some(Ok(s)) => s,
        other => panic!("{name}: {other:?}"),
    }
}

#[test]
fn sds_solves_the_paper_scenes_with_a_non_increasing_energy() {
    for name in ["paper-dynamic", "dense-static", "arm-paper"] {
        let s = bundled(name);
        let p = &s.request.problem;
        let r =
            sds::search(p, &mut PlanContext::default()).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(r.iterations > 0, "{name}: iterations reported");
        assert_eq!(r.energy.len(), r.iterations + 1, "{name}");
        for (k, w) in r.energy.windows(2).enumerate() {
            assert!(
                w[1] <= w[0],
                "{name}: energy rises at iteration {}: {w:?}",
                k + 1
            );
        }
        assert_eq!(r.path.first(), Some(&p.start));
        assert_eq!(r.path.last(), Some(&p.goal));
        let clearance = exact_min_clearance(&p.scene, &r.path, p.agent.radius_m);
        assert!(clearance > 0.0, "{name}: path collides ({clearance})");
        // The straight line does collide in these scenes: SDS did real work.
        let straight = exact_min_clearance(&p.scene, &[p.start, p.goal], p.agent.radius_m);
        if name != "arm-paper" {
            assert!(straight < 0.0, "{name}: the straight line is already clear");
            assert!(
                r.energy.last() < r.energy.first(),
                "{name}: the search lowered the energy"
            );
        }
        let keys = exact_min_clearance(
            &p.scene,
            &std::iter::once(p.start)
                .chain(r.key_nodes.iter().copied())
                .collect::<Vec<_>>(),
            p.agent.radius_m,
        );
        assert!(
            keys >= clearance - 1e-12,
            "{name}: key nodes cut closer ({keys} < {clearance})"
        );
        assert_eq!(r.key_nodes.last(), Some(&p.goal));
    }
}

fn cube_problem(
    obstacles: Vec<Obstacle>,
    start: Point3<f64>,
    goal: Point3<f64>,
    k: f64,
) -> Problem {
    Problem::new(
        Scene {
            workspace: Workspace::new(Point3::origin(), Point3::new(10.0 * k, 10.0 * k, 10.0 * k)),
            obstacles: obstacles.into(),
        },
        start,
        goal,
        AgentParams::default(),
        PlannerParams::default(),
    )
    .expect("valid problem")
}

#[test]
fn metres_and_millimetres_give_the_same_path_scaled() {
    let spheres = [
        ([4.13, 3.71, 4.42], 1.07),
        ([6.32, 6.18, 5.37], 0.83),
        ([2.51, 5.94, 3.36], 0.91),
    ];
    let make = |k: f64| {
        cube_problem(
            spheres
                .iter()
                .map(|(c, r)| Obstacle::fixed(Point3::new(c[0] * k, c[1] * k, c[2] * k), r * k))
                .collect(),
            Point3::new(1.1 * k, 0.9 * k, 1.3 * k),
            Point3::new(8.7 * k, 8.2 * k, 7.9 * k),
            k,
        )
    };
    let m = sds::search(&make(1.0), &mut PlanContext::default()).expect("metres");
    let mm = sds::search(&make(1000.0), &mut PlanContext::default()).expect("millimetres");
    assert_eq!(m.iterations, mm.iterations);
    assert_eq!(m.path.len(), mm.path.len());
    for (a, b) in m.path.iter().zip(&mm.path) {
        assert!((a * 1000.0 - b).norm() < 1e-6, "{a} vs {b}");
    }
    for (a, b) in m.energy.iter().zip(&mm.energy) {
        assert!((a - b).abs() < 1e-9 * a.abs().max(1.0));
    }
}

#[test]
fn an_exhausted_time_budget_is_a_timeout_not_a_path() {
    let s = bundled("dense-static");
    let mut ctx = PlanContext::new(0, Some(Duration::ZERO));
    assert!(matches!(
        sds::search(&s.request.problem, &mut ctx),
        Err(PlanError::TimedOut { .. })
    ));
}

#[test]
fn moving_obstacles_are_taken_where_they_are_at_t0() {
    // A sphere that sits on the straight line only later (it moves onto it) is not in the way
    // of the static plan at t = 0; one that leaves later is.
    use armplan::geometry::Motion;
    use nalgebra::Vector3;
    let arriving = Obstacle::sphere(
        1.0,
        Motion::ConstantVelocity {
            start: Point3::new(5.0, 8.0, 5.0),
            velocity_m_s: Vector3::new(0.0, -1.0, 0.0),
        },
    );
    let p = cube_problem(
        vec![arriving],
        Point3::new(1.0, 5.0, 5.0),
        Point3::new(9.0, 5.0, 5.0),
        1.0,
    );
    let r = sds::search(&p, &mut PlanContext::default()).expect("plans");
    assert!(
        (armplan::plan::metrics::path_length(&r.path) - 8.0).abs() < 1e-9,
        "straight"
    );
}

prop_compose! {
    fn random_scene()(
        spheres in prop::collection::vec(
            ((0.5f64..9.5, 0.5f64..9.5, 0.5f64..9.5), 0.3f64..1.5),
            0..25,
        ),
        start in (0.0f64..10.0, 0.0f64..10.0, 0.0f64..10.0),
        goal in (0.0f64..10.0, 0.0f64..10.0, 0.0f64..10.0),
    ) -> Problem {
        cube_problem(
            spheres
                .into_iter()
                .map(|((x, y, z), r)| Obstacle::fixed(Point3::new(x, y, z), r))
                .collect(),
            Point3::new(start.0, start.1, start.2),
            Point3::new(goal.0, goal.1, goal.2),
            1.0,
        )
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// SDS returns a collision-free path or an error — never a colliding success — and the
    /// same input gives the same path.
    #[test]
    fn sds_never_returns_a_colliding_path(problem in random_scene()) {
        let first = sds::search(&problem, &mut PlanContext::default());
        let again = sds::search(&problem, &mut PlanContext::default());
        prop_assert_eq!(&first, &again);
        match first {
            Ok(r) => {
                prop_assert_eq!(r.path.first(), Some(&problem.start));
                prop_assert_eq!(r.path.last(), Some(&problem.goal));
                let c = exact_min_clearance(&problem.scene, &r.path, 0.0);
                prop_assert!(c > 0.0, "colliding success: clearance {}", c);
                prop_assert!(r.energy.windows(2).all(|w| w[1] <= w[0]));
                prop_assert!(r.path.iter().all(|p| problem.scene.workspace.contains(p)));
            }
            Err(PlanError::StartInCollision { obstacle, .. }) => {
                let o = &problem.scene.obstacles[obstacle];
                prop_assert!((problem.start - o.center_at(0.0)).norm() <= o.radius_m);
            }
            Err(PlanError::GoalInCollision { obstacle, .. }) => {
                let o = &problem.scene.obstacles[obstacle];
                prop_assert!((problem.goal - o.center_at(0.0)).norm() <= o.radius_m);
            }
            Err(PlanError::PathInCollision { clearance_m, .. }) => prop_assert!(clearance_m <= 0.0),
            Err(e) => prop_assert!(false, "unexpected error {}", e),
        }
    }
}
