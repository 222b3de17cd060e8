use super::*;
use crate::geometry::Obstacle;
use crate::plan::body::testing::Rod;

fn problem(obstacles: Vec<Obstacle>, start: [f64; 3], goal: [f64; 3]) -> Problem {
    Problem::in_paper_cube(obstacles, Point3::from(start), Point3::from(goal)).expect("valid")
}

#[test]
fn the_bodys_energy_lifts_the_path_off_an_obstacle_only_the_body_would_hit() {
    // A sphere 1 below the straight line: the tip clears it, the rod hanging from it not.
    let p = problem(
        vec![Obstacle::fixed(Point3::new(5.0, 5.2, 4.0), 0.5)],
        [1.0, 5.0, 5.0],
        [9.0, 5.0, 5.0],
    );
    let rod = Rod::new(p.scene.clone(), Point3::new(1.0, 5.0, 5.0));
    let rod_clearance = |path: &[Point3<f64>]| {
        path.iter()
            .map(|tip| rod.clearance(&rod.place(tip, &rod.start()).expect("rod"), &p.scene, 0.0))
            .fold(f64::INFINITY, f64::min)
    };
    let point = search(&p, &mut PlanContext::default()).expect("the tip's path");
    assert!(
        rod_clearance(&point.path) < 0.0,
        "the rod hits without its term"
    );
    let mut ctx = PlanContext {
        body: Some(std::sync::Arc::new(rod.clone())),
        ..PlanContext::default()
    };
    let with_rod = search(&p, &mut ctx).expect("the rod's path");
    assert!(rod_clearance(&with_rod.path) > 0.0, "the rod clears");
    assert!(with_rod.path.iter().all(|n| n.z >= 5.0 - 1e-9));
}

#[test]
fn free_space_keeps_the_straight_line() {
    let p = problem(vec![], [1.0, 1.0, 1.0], [8.0, 2.0, 5.0]);
    let r = search(&p, &mut PlanContext::default()).expect("plans");
    let straight = (p.goal - p.start).norm();
    let length: f64 = r.path.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    assert!((length - straight).abs() < 1e-9);
    assert_eq!(r.key_nodes, vec![p.goal], "one shortcut covers free space");
}

#[test]
fn one_sphere_on_the_line_is_avoided() {
    let p = problem(
        vec![Obstacle::fixed(Point3::new(5.0, 5.0, 5.0), 1.0)],
        [1.0, 5.0, 5.0],
        [9.0, 5.0, 5.0],
    );
    let r = search(&p, &mut PlanContext::default()).expect("plans");
    let min = segment_clearances(&p.scene, &r.path)
        .iter()
        .map(|c| c.distance_m)
        .fold(f64::INFINITY, f64::min);
    assert!(min > 0.0, "clearance {min}");
    assert!(r.converged);
    assert!(r.energy.windows(2).all(|e| e[1] <= e[0]));
    assert!(r.key_nodes.len() >= 2, "the detour needs a corner");
}

#[test]
fn endpoints_inside_obstacles_are_their_own_errors() {
    let o = || vec![Obstacle::fixed(Point3::new(5.0, 5.0, 5.0), 1.0)];
    let e = search(
        &problem(o(), [5.2, 5.0, 5.0], [9.0, 9.0, 9.0]),
        &mut PlanContext::default(),
    );
    assert!(
        matches!(e, Err(PlanError::StartInCollision { obstacle: 0, .. })),
        "{e:?}"
    );
    let e = search(
        &problem(o(), [1.0, 1.0, 1.0], [5.0, 5.5, 5.0]),
        &mut PlanContext::default(),
    );
    assert!(
        matches!(e, Err(PlanError::GoalInCollision { obstacle: 0, .. })),
        "{e:?}"
    );
}

#[test]
fn an_enclosed_goal_is_an_error_not_a_success() {
    // Goal in the middle of a tight shell of spheres: no path exists.
    let mut shell = Vec::new();
    for dx in [-1.0, 0.0, 1.0] {
        for dy in [-1.0, 0.0, 1.0] {
            for dz in [-1.0, 0.0, 1.0] {
                if (dx, dy, dz) != (0.0, 0.0, 0.0) {
                    shell.push(Obstacle::fixed(
                        Point3::new(5.0 + dx, 5.0 + dy, 5.0 + dz),
                        0.8,
                    ));
                }
            }
        }
    }
    let e = search(
        &problem(shell, [1.0, 1.0, 1.0], [5.0, 5.0, 5.0]),
        &mut PlanContext::default(),
    );
    assert!(matches!(e, Err(PlanError::PathInCollision { .. })), "{e:?}");
}

#[test]
fn the_iteration_cap_is_enforced() {
    let mut p = problem(
        vec![Obstacle::fixed(Point3::new(5.0, 5.0, 5.0), 1.0)],
        [1.0, 5.0, 5.0],
        [9.0, 5.0, 5.0],
    );
    p.params.sds.max_iterations = 3;
    match search(&p, &mut PlanContext::default()) {
        Ok(r) => {
            assert_eq!(r.iterations, 3);
            assert!(!r.converged);
        }
        Err(PlanError::PathInCollision { iterations, .. }) => assert_eq!(iterations, 3),
        Err(e) => panic!("{e:?}"),
    }
}
