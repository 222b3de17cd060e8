//! SDS on the bundled scenes (target: under 1 ms per plan on `paper-dynamic` and
//! `dense-static`). Run with `cargo bench --bench sds`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};

use armplan::plan::PlanContext;
use armplan::plan::sds;
use armplan::scenario::Scenario;

fn bench_sds(c: &mut Criterion) {
    let mut group = c.benchmark_group("sds");
    for name in ["paper-dynamic", "dense-static", "arm-paper"] {
        let scenario = match Scenario::bundled(name) {
            Some(Ok(s)) => s,
            other => panic!("bundled scenario {name}: {other:?}"),
        };
        group.bench_function(name, |b| {
            b.iter(|| {
                let mut ctx = PlanContext::default();
                black_box(sds::search(black_box(&scenario.request.problem), &mut ctx))
            })
        });
    }
    group.finish();
}

fn bench_energy(c: &mut Criterion) {
    let scenario = match Scenario::bundled("dense-static") {
        Some(Ok(s)) => s,
        other => panic!("bundled scenario dense-static: {other:?}"),
    };
    let net = armplan::plan::energy::EnergyNetwork::new(
        scenario
            .request
            .problem
            .scene
            .obstacles
            .iter()
            .map(|o| (o.center_at(0.0), o.radius_m)),
        0.25,
    );
    let p = nalgebra::Point3::new(4.5, 4.9, 4.6);
    c.bench_function("energy/dense-static/one-point", |b| {
        b.iter(|| black_box(&net).energy(black_box(&p)))
    });
}

criterion_group!(benches, bench_sds, bench_energy);
criterion_main!(benches);
