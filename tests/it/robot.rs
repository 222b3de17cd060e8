//! The arm: IK over random reachable poses, warm-started IK along a Cartesian line.

use armplan::robot::Robot;
use armplan::robot::ik::{IkMode, IkOptions};
use nalgebra::{Isometry3, Translation3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use armplan::robot::HOME_RAD as HOME;

#[test]
fn ik_solves_at_least_99_5_percent_of_10000_random_reachable_poses() {
    let r = Robot::bundled().expect("loads");
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let opts = IkOptions::default();
    let n = 10_000;
    let mut solved = 0;
    for k in 0..n {
        let q: [f64; 6] = std::array::from_fn(|j| {
            let (lo, hi) = (r.joints[j].lower_rad, r.joints[j].upper_rad);
            rng.random_range(lo.max(-3.1)..=hi.min(3.1))
        });
        let target = r.tcp_pose(&q);
        match r.solve_ik(&target, &HOME, &IkOptions { seed: k, ..opts }) {
            Ok(s) => {
                let got = r.tcp_pose(&s.q);
                let dp = (got.translation.vector - target.translation.vector).norm();
                let dr = (target.rotation * got.rotation.inverse()).angle();
                assert!(
                    dp <= 1e-5 && dr <= 1e-4,
                    "claimed success with {dp} m, {dr} rad"
                );
                assert!(r.within_limits(&s.q));
                solved += 1;
            }
            Err(e) => eprintln!("pose {k}: {e}"),
        }
    }
    let rate = solved as f64 / n as f64;
    assert!(rate >= 0.995, "success rate {rate}");
}

#[test]
fn warm_started_ik_follows_a_millimetre_line_without_jumps() {
    let r = Robot::bundled().expect("loads");
    let start = r.tcp_pose(&HOME);
    let mut q = HOME;
    let opts = IkOptions {
        restarts: 0,
        ..IkOptions::default()
    };
    for k in 1..=200 {
        let target = Isometry3::from_parts(
            Translation3::from(
                start.translation.vector + nalgebra::Vector3::new(0.0, 0.001, 0.0005) * k as f64,
            ),
            start.rotation,
        );
        let s = r
            .solve_ik(&target, &q, &opts)
            .expect("warm start converges");
        let jump = q
            .iter()
            .zip(&s.q)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(jump < 0.02, "step {k}: a joint moved {jump} rad for 1 mm");
        assert!(s.iterations <= 5, "step {k}: {} iterations", s.iterations);
        q = s.q;
    }
    let opts = IkOptions {
        mode: IkMode::Position,
        ..opts
    };
    assert!(r.solve_ik(&start, &q, &opts).is_ok());
}
