//! The dynamic window: one control step on `paper-dynamic` (target under 20 µs), one among
//! 1000 random obstacles (target under 200 µs: culling), and a whole `sds-fcdwa` run of
//! `paper-dynamic` (target under 20 ms). Run with `cargo bench --bench dwa`.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use armplan::geometry::{Obstacle, Scene, Workspace};
use armplan::plan::dwa::{AgentState, Dwa};
use armplan::plan::fuzzy;
use armplan::plan::{AgentParams, PlanContext, PlannerKind};
use armplan::scenario::Scenario;

fn bundled(name: &str) -> Scenario {
    match Scenario::bundled(name) {
        Some(Ok(s)) => s,
        other => panic!("bundled scenario {name}: {other:?}"),
    }
}

fn cruising(at: Point3<f64>, towards: &Point3<f64>) -> AgentState {
    AgentState {
        v_m_s: 1.0,
        ..AgentState::at_rest_facing(at, towards, 80f64.to_radians())
    }
}

fn bench_step(c: &mut Criterion) {
    let s = bundled("paper-dynamic");
    let p = &s.request.problem;
    let mut dwa = Dwa::new(p.agent_scene(), p.agent, p.params.dwa);
    let state = cruising(Point3::new(2.5, 2.0, 2.0), &p.goal);
    let w = fuzzy::weights(0.8, 0.5);
    c.bench_function("dwa/step/paper-dynamic/one-state", |b| {
        b.iter(|| black_box(dwa.step(black_box(&state), 3.0, &p.goal, &w)))
    });

    // Every state of an actual sds-fcdwa run, replayed: the mean cost of a control step.
    let run = PlannerKind::SdsFcDwa
        .planner()
        .plan(p, &mut PlanContext::default())
        .expect("paper-dynamic plans");
    let targets = run.key_nodes.clone();
    let replay: Vec<_> = run
        .trace
        .iter()
        .map(|r| (r.state, r.t_s, targets[r.target], r.weights))
        .collect();
    let mut group = c.benchmark_group("dwa/step/paper-dynamic");
    group.throughput(Throughput::Elements(replay.len() as u64));
    group.bench_function("replayed-run", |b| {
        b.iter(|| {
            for (state, t, target, w) in &replay {
                black_box(dwa.step(state, *t, target, w));
            }
        })
    });
    group.finish();

    // 1000 radius-1 spheres in a 100 m cube, the agent in the middle.
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let centre = Point3::new(50.0, 50.0, 50.0);
    let obstacles: Vec<Obstacle> = std::iter::repeat_with(|| {
        Point3::new(
            rng.random_range(0.0..100.0),
            rng.random_range(0.0..100.0),
            rng.random_range(0.0..100.0),
        )
    })
    .filter(|c| (c - centre).norm() > 3.0)
    .take(1000)
    .map(|c| Obstacle::fixed(c, 1.0))
    .collect();
    let scene = Scene {
        workspace: Workspace::new(Point3::origin(), Point3::new(100.0, 100.0, 100.0)),
        obstacles: obstacles.into(),
    };
    let mut dwa = Dwa::new(scene, AgentParams::default(), p.params.dwa);
    let goal = Point3::new(90.0, 90.0, 90.0);
    let state = cruising(centre, &goal);
    c.bench_function("dwa/step/1000-obstacles", |b| {
        b.iter(|| black_box(dwa.step(black_box(&state), 0.0, &goal, &w)))
    });
}

fn bench_run(c: &mut Criterion) {
    let s = bundled("paper-dynamic");
    let planner = PlannerKind::SdsFcDwa.planner();
    c.bench_function("run/sds-fcdwa/paper-dynamic", |b| {
        b.iter(|| {
            black_box(planner.plan(black_box(&s.request.problem), &mut PlanContext::default()))
        })
    });
}

criterion_group!(benches, bench_step, bench_run);
criterion_main!(benches);
