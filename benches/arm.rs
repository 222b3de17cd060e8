//! A whole arm plan (TCP planning + IK + whole-arm collision + timing): `arm-paper` with the
//! static planner, and the re-planning path (a tool hit, re-planned around the distal links).
//! Run with `cargo bench --bench arm`.

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};

use armplan::plan::{PlanContext, PlannerKind};
use armplan::scenario::{Scenario, runner};

fn bench_arm(c: &mut Criterion) {
    let arm_paper = match Scenario::bundled("arm-paper") {
        Some(Ok(s)) => s,
        other => panic!("arm-paper: {other:?}"),
    };
    c.bench_function("arm/arm-paper/sds", |b| {
        b.iter(|| {
            black_box(runner::run(
                &arm_paper,
                PlannerKind::Sds,
                PlanContext::default(),
            ))
        })
    });
    c.bench_function("arm/arm-paper/sds-fcdwa-with-replan", |b| {
        b.iter(|| {
            black_box(runner::run(
                &arm_paper,
                PlannerKind::SdsFcDwa,
                PlanContext::default(),
            ))
        })
    });
    let fixture =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tool-under-sphere.toml");
    let replan = Scenario::load(&fixture).expect("fixture loads");
    c.bench_function("arm/tool-under-sphere/sds-replanned", |b| {
        b.iter(|| {
            black_box(runner::run(
                &replan,
                PlannerKind::Sds,
                PlanContext::default(),
            ))
        })
    });
}

/// Real-robot geometry: the UR5e with its STL meshes (hulls) against the bundled capsules —
/// one whole-arm check per pose (obstacles, floor and self-collision), loading cold (hulls and
/// the self-collision matrix computed) and cached, and the README's UR5e example plan.
fn bench_real_robots(c: &mut Criterion) {
    use armplan::geometry::{Obstacle, Scene, Workspace};
    use armplan::robot::{LoadOptions, Robot};
    use nalgebra::Point3;
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/ur5e");
    let options = LoadOptions::with_package_paths(vec![dir.join("packages")]);
    let urdf = dir.join("ur5e.urdf");
    let ur5e = Robot::load_with(&urdf, &options).expect("UR5e loads");
    let bundled = Robot::bundled().expect("bundled");
    for (name, robot) in [("bundled-capsules", &bundled), ("ur5e-hulls", &ur5e)] {
        let q = robot.home();
        let tcp = robot.tcp_pose(&q).translation.vector;
        // Three spheres near the arm, as in the arm scenes.
        let scene = Scene {
            workspace: Workspace::new(Point3::new(-1.0, -1.0, 0.0), Point3::new(1.0, 1.0, 1.5)),
            obstacles: (0..3)
                .map(|i| {
                    let k = f64::from(i);
                    Obstacle::fixed(
                        Point3::new(tcp.x - 0.1 * k, tcp.y + 0.15, tcp.z + 0.1 * k),
                        0.04,
                    )
                })
                .collect(),
        };
        let shapes = armplan::robot::collision::ArmShapes::new(robot);
        let mut scratch = armplan::robot::collision::ArmShapes::scratch(robot);
        c.bench_function(&format!("arm/pose-check/{name}/obstacles-and-floor"), |b| {
            b.iter(|| shapes.clearances(robot, black_box(&q), &scene, 0.0, &mut scratch))
        });
        c.bench_function(&format!("arm/pose-check/{name}/self"), |b| {
            b.iter(|| shapes.self_clearance(robot, black_box(&q)))
        });
        c.bench_function(&format!("arm/pose-check/{name}"), |b| {
            b.iter(|| {
                let env = shapes.clearances(robot, black_box(&q), &scene, 0.0, &mut scratch);
                let own = shapes.self_clearance(robot, black_box(&q));
                black_box((env, own))
            })
        });
    }
    // A cell of 480 boxes (a shelf of bins): the broad phase's tree against the same cell as
    // 24 scenes of 20 (each below the tree's threshold: a list), the peer in one run.
    let boxes: Vec<Obstacle> = (0..480)
        .map(|i| {
            let k = f64::from(i);
            let centre = Point3::new(
                -0.8 + 0.1 * (k % 16.0),
                0.35 + 0.1 * ((k / 16.0).floor() % 5.0),
                0.1 + 0.1 * (k / 80.0).floor(),
            );
            Obstacle::solid(
                armplan::geometry::Solid::cuboid(
                    nalgebra::Vector3::new(0.08, 0.08, 0.01),
                    nalgebra::UnitQuaternion::identity(),
                ),
                armplan::geometry::Motion::Static { center: centre },
            )
        })
        .collect();
    let workspace = Workspace::new(Point3::new(-1.0, -1.0, 0.0), Point3::new(1.0, 1.0, 1.5));
    let cell = Scene {
        workspace,
        obstacles: boxes.clone().into(),
    };
    let parts: Vec<Scene> = boxes
        .chunks(20)
        .map(|c| Scene {
            workspace,
            obstacles: c.to_vec().into(),
        })
        .collect();
    let shapes = armplan::robot::collision::ArmShapes::new(&bundled);
    let mut scratch = armplan::robot::collision::ArmShapes::scratch(&bundled);
    let q = bundled.home();
    c.bench_function("arm/pose-check/bundled/cell-of-480-boxes/tree", |b| {
        b.iter(|| shapes.clearances(&bundled, black_box(&q), &cell, 0.0, &mut scratch))
    });
    c.bench_function("arm/pose-check/bundled/cell-of-480-boxes/lists", |b| {
        b.iter(|| {
            let mut least = f64::INFINITY;
            for part in &parts {
                let c = shapes.clearances(&bundled, black_box(&q), part, 0.0, &mut scratch);
                least = least.min(c.distance_m);
            }
            black_box(least)
        })
    });
    let mut group = c.benchmark_group("robot/load");
    group.sample_size(10);
    group.bench_function("ur5e-cold", |b| {
        b.iter(|| {
            let cache = tempfile::tempdir().expect("tmp");
            // SAFETY: the benchmark is single-threaded; no other thread reads the environment.
            unsafe { std::env::set_var("ARMPLAN_CACHE_DIR", cache.path()) };
            black_box(Robot::load_with(&urdf, &options).expect("loads"))
        })
    });
    let cache = tempfile::tempdir().expect("tmp");
    // SAFETY: as above.
    unsafe { std::env::set_var("ARMPLAN_CACHE_DIR", cache.path()) };
    let _ = Robot::load_with(&urdf, &options);
    group.bench_function("ur5e-cached", |b| {
        b.iter(|| black_box(Robot::load_with(&urdf, &options).expect("loads")))
    });
    group.finish();
    let example =
        Scenario::load_with(&dir.join("example.toml"), &options).expect("README's UR5e example");
    for planner in [PlannerKind::Sds, PlannerKind::SdsFcDwa] {
        c.bench_function(&format!("arm/ur5e-example/{planner}"), |b| {
            b.iter(|| black_box(runner::run(&example, planner, PlanContext::default())))
        });
    }
}

criterion_group!(benches, bench_arm, bench_real_robots);
criterion_main!(benches);
