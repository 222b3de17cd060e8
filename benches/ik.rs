//! DLS IK on the bundled arm: cold solves of random reachable poses (with restarts) and
//! warm-started solves along a 1 mm-step Cartesian line (target ≤ 1 µs per waypoint).
//! Run with `cargo bench --bench ik`; it also prints the success, mean and p99 of 10 000 cold
//! solves from the mid-limits seed (targets ≥ 99.97 %, ≤ 60 µs, ≤ 600 µs).

use std::hint::black_box;
use std::time::Instant;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::{Isometry3, Translation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use armplan::robot::ik::IkOptions;
use armplan::robot::{HOME_RAD, Joints, LoadOptions, Robot};

fn random_targets(r: &Robot, n: usize) -> Vec<Isometry3<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    (0..n)
        .map(|_| {
            let q = Joints::from_fn(r.dof(), |j| {
                let (lo, hi) = (r.joints[j].lower_rad, r.joints[j].upper_rad);
                rng.random_range(lo.max(-3.1)..=hi.min(3.1))
            });
            r.tcp_pose(&q)
        })
        .collect()
}

/// Franka's Panda as published (seven joints, collision meshes), from the test fixtures.
fn panda() -> Robot {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/panda");
    Robot::load_with(
        &dir.join("panda.urdf"),
        &LoadOptions::with_package_paths(vec![dir.join("packages")]),
    )
    .expect("the Panda fixture loads")
}

fn bench_ik(c: &mut Criterion) {
    let r = Robot::bundled().expect("bundled robot");
    bench_robot(c, &r, "");
    peer(&r, &random_targets(&r, 1000));
    bench_robot(c, &panda(), "-panda");
}

/// The 10 000-pose summary and the criterion groups `ik/cold{suffix}`, `ik/warm{suffix}`.
fn bench_robot(c: &mut Criterion, r: &Robot, suffix: &str) {
    let opts = IkOptions::default();

    // The measure: the 10 000 poses solved cold from the mid-limits seed (with the
    // restarts); the mean and p99 of one solve, and the share solved and verified by FK
    // (1e-5 m, 1e-5 rad, within the limits). Criterion gives the median below.
    let targets = random_targets(r, 10_000);
    let mid = Joints::from_fn(r.dof(), |j| {
        let (lo, hi) = (
            r.joints[j].lower_rad.max(-3.1),
            r.joints[j].upper_rad.min(3.1),
        );
        0.5 * (lo + hi)
    });
    let mut times = Vec::with_capacity(targets.len());
    let mut solved = 0;
    let mut failed_reasons = std::collections::BTreeMap::new();
    for t in &targets {
        let start = Instant::now();
        let result = black_box(r.solve_ik(t, &mid, &opts));
        times.push(start.elapsed().as_secs_f64() * 1e6);
        match result {
            Ok(s) => {
                let got = r.tcp_pose(&s.q);
                let dp = (got.translation.vector - t.translation.vector).norm();
                let dr = (got.rotation.inverse() * t.rotation).angle();
                if dp <= 1e-5 && dr <= 1e-5 && r.within_limits(&s.q) {
                    solved += 1;
                }
            }
            Err(e) => *failed_reasons.entry(e.to_string()).or_insert(0) += 1,
        }
    }
    times.sort_by(f64::total_cmp);
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    println!(
        "ik/cold{suffix} ({}, {} joints) from mid-limits over {} random reachable poses: {:.2} % solved and verified; mean {mean:.1} µs, median {:.1} µs, p99 {:.1} µs; failures {failed_reasons:?}",
        r.name,
        r.dof(),
        targets.len(),
        100.0 * solved as f64 / targets.len() as f64,
        times[times.len() / 2],
        times[times.len() * 99 / 100]
    );

    let few = &targets[..100];
    let home = r.home();
    let mut group = c.benchmark_group(format!("ik/cold{suffix}"));
    group.throughput(Throughput::Elements(few.len() as u64));
    group.bench_function("100-random-poses", |b| {
        b.iter(|| {
            for t in few {
                black_box(r.solve_ik(t, &home, &opts).ok());
            }
        })
    });
    group.finish();

    // Warm start along a line in 1 mm steps, orientation kept.
    let start = r.tcp_pose(&home);
    let line: Vec<Isometry3<f64>> = (1..=200)
        .map(|k| {
            Isometry3::from_parts(
                Translation3::from(
                    start.translation.vector + Vector3::new(0.0, 0.001, 0.0005) * k as f64,
                ),
                start.rotation,
            )
        })
        .collect();
    let warm = IkOptions {
        restarts: 0,
        ..opts
    };
    let mut group = c.benchmark_group(format!("ik/warm{suffix}"));
    group.throughput(Throughput::Elements(line.len() as u64));
    group.bench_function("1mm-line-200-waypoints", |b| {
        b.iter(|| {
            let mut q = home;
            for t in &line {
                if let Ok(s) = r.solve_ik(t, &q, &warm) {
                    q = s.q;
                }
            }
            black_box(q)
        })
    });
    group.finish();
}

/// The peer, measured in the same run on the same targets: k's `JacobianIkSolver` (undamped
/// Newton steps) with the same tolerances and iteration cap as ours, both from home without
/// restarts. k's types (nalgebra 0.30) are converted here only.
fn peer(r: &Robot, targets: &[Isometry3<f64>]) {
    use k::InverseKinematicsSolver;
    let urdf = urdf_rs::read_from_string(armplan::robot::BUNDLED_URDF).expect("bundled URDF");
    let chain = k::Chain::<f64>::from(&urdf);
    let arm = k::SerialChain::from_end(chain.find("tcp").expect("tcp joint"));
    let solver = k::JacobianIkSolver::new(1e-5, 1e-4, 1.0, 100);
    let ours = IkOptions {
        restarts: 0,
        ..IkOptions::default()
    };
    let to_k = |t: &Isometry3<f64>| {
        let v = t.translation.vector;
        let q = t.rotation.quaternion();
        k::nalgebra::Isometry3::from_parts(
            k::nalgebra::Translation3::new(v.x, v.y, v.z),
            k::nalgebra::UnitQuaternion::from_quaternion(k::nalgebra::Quaternion::new(
                q.w, q.i, q.j, q.k,
            )),
        )
    };
    let (mut ok_ours, mut ok_k) = (0, 0);
    let start = Instant::now();
    for t in targets {
        ok_ours += r.solve_ik(t, &Joints::from(HOME_RAD), &ours).is_ok() as usize;
    }
    let t_ours = start.elapsed().as_secs_f64();
    let start = Instant::now();
    for t in targets {
        if arm.set_joint_positions(&HOME_RAD).is_ok() {
            ok_k += solver.solve(&arm, &to_k(t)).is_ok() as usize;
        }
    }
    let t_k = start.elapsed().as_secs_f64();
    println!(
        "ik/peer over {} random poses, from home, no restarts: armplan DLS {} solved, {:.1} µs each; k JacobianIkSolver {} solved, {:.1} µs each; time ratio k/armplan {:.2}",
        targets.len(),
        ok_ours,
        t_ours / targets.len() as f64 * 1e6,
        ok_k,
        t_k / targets.len() as f64 * 1e6,
        t_k / t_ours
    );
}

criterion_group!(benches, bench_ik);
criterion_main!(benches);
