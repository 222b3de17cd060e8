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

criterion_group!(benches, bench_arm);
criterion_main!(benches);
