//! The interpolation an online session states between two commands: per joint, the **cubic
//! Hermite** curve through both commands' positions and velocities over the control period
//! `T`. With `s = τ / T` and `Δq = q₁ − q₀`:
//!
//! ```text
//! q(τ) = q₀ + v₀ T (s³ − 2s² + s) + Δq (3s² − 2s³) + v₁ T (s³ − s²)
//! ```
//!
//! so the velocity is quadratic and the acceleration linear in time: the limits are checked
//! over the whole period exactly, not at samples ([`Segment::limit_ratios`],
//! [`Segment::position_excess`]). The acceleration a command reports is its segment's at its
//! end. A constant deceleration (the protective stop) is such a curve too: `q₁ = q₀ + (v₀ +
//! v₁) T / 2` makes the cubic term vanish.

use crate::robot::Joints;

/// One control period of the commanded motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    pub q0: Joints,
    pub v0: Joints,
    pub q1: Joints,
    pub v1: Joints,
    pub period_s: f64,
}

impl Segment {
    /// Position, velocity and acceleration of joint `j` at `s = τ / T` ∈ [0, 1].
    pub fn joint_at(&self, j: usize, s: f64) -> (f64, f64, f64) {
        let t = self.period_s;
        let (q0, v0, v1) = (self.q0[j], self.v0[j], self.v1[j]);
        let dq = self.q1[j] - q0;
        let (s2, s3) = (s * s, s * s * s);
        let q = q0 + v0 * t * (s3 - 2.0 * s2 + s) + dq * (3.0 * s2 - 2.0 * s3) + v1 * t * (s3 - s2);
        let v = v0 * (3.0 * s2 - 4.0 * s + 1.0)
            + dq / t * (6.0 * s - 6.0 * s2)
            + v1 * (3.0 * s2 - 2.0 * s);
        let a = (v0 * (6.0 * s - 4.0) + dq / t * (6.0 - 12.0 * s) + v1 * (6.0 * s - 2.0)) / t;
        (q, v, a)
    }

    /// All joints at `s`.
    pub fn at(&self, s: f64) -> (Joints, Joints, Joints) {
        let n = self.q0.len();
        let mut out = (Joints::zeros(n), Joints::zeros(n), Joints::zeros(n));
        for j in 0..n {
            let (q, v, a) = self.joint_at(j, s);
            out.0[j] = q;
            out.1[j] = v;
            out.2[j] = a;
        }
        out
    }

    /// Where joint `j`'s velocity has an extreme inside the period (its acceleration is 0),
    /// if it has one.
    fn velocity_extreme(&self, j: usize) -> Option<f64> {
        let (_, _, a0) = self.joint_at(j, 0.0);
        let (_, _, a1) = self.joint_at(j, 1.0);
        (a0 * a1 < 0.0).then(|| a0 / (a0 - a1))
    }

    /// The largest ratios of |velocity| and |acceleration| to the limits over the period
    /// (exact: module docs).
    pub fn limit_ratios(&self, velocity: &Joints, acceleration: &Joints) -> (f64, f64) {
        let (mut rv, mut ra) = (0.0f64, 0.0f64);
        for j in 0..self.q0.len() {
            let ends = [self.joint_at(j, 0.0), self.joint_at(j, 1.0)];
            for (_, v, a) in ends {
                rv = rv.max(v.abs() / velocity[j]);
                ra = ra.max(a.abs() / acceleration[j]);
            }
            if let Some(s) = self.velocity_extreme(j) {
                rv = rv.max(self.joint_at(j, s).1.abs() / velocity[j]);
            }
        }
        (rv, ra)
    }

    /// How far the motion goes beyond the position limits over the period (rad, ≤ 0 within
    /// them) and the joint where it does most.
    pub fn position_excess(&self, lower: &Joints, upper: &Joints) -> (f64, usize) {
        let mut worst = (f64::NEG_INFINITY, 0);
        for j in 0..self.q0.len() {
            let t = self.period_s;
            let dq = self.q1[j] - self.q0[j];
            // v(s) = A s² + B s + C.
            let a = -6.0 * dq / t + 3.0 * self.v0[j] + 3.0 * self.v1[j];
            let b = 6.0 * dq / t - 4.0 * self.v0[j] - 2.0 * self.v1[j];
            let c = self.v0[j];
            let mut check = |s: f64| {
                if (0.0..=1.0).contains(&s) {
                    let q = self.joint_at(j, s).0;
                    let e = (q - upper[j]).max(lower[j] - q);
                    if e > worst.0 {
                        worst = (e, j);
                    }
                }
            };
            check(0.0);
            check(1.0);
            if a.abs() > 1e-12 {
                let disc = b * b - 4.0 * a * c;
                if disc >= 0.0 {
                    let r = disc.sqrt();
                    check((-b + r) / (2.0 * a));
                    check((-b - r) / (2.0 * a));
                }
            } else if b.abs() > 1e-12 {
                check(-c / b);
            }
        }
        worst
    }

    /// How far the period and the protective stop after it go beyond the position limits —
    /// never counting what the start is already beyond them (a measured position a little
    /// outside is not made a reason to stay there) — in rad (≤ 0 within them), and the joint
    /// where they do most. A step whose stop could not be made within a joint's range must not
    /// start: the stop is what every later step falls back on.
    ///
    /// The stop is the one [`braking`] executes, period by period ([`stop_position`]); each
    /// joint decelerates to rest without turning back, so its stop ends at its extreme.
    pub fn stop_excess(
        &self,
        lower: &Joints,
        upper: &Joints,
        acceleration: &Joints,
    ) -> (f64, usize) {
        let n = self.q0.len();
        let lower = Joints::from_fn(n, |j| lower[j].min(self.q0[j]));
        let upper = Joints::from_fn(n, |j| upper[j].max(self.q0[j]));
        let mut worst = self.position_excess(&lower, &upper);
        let (end, _) = stop_position(
            &self.q1,
            &self.v1,
            acceleration,
            self.period_s,
            f64::INFINITY,
        );
        for j in 0..n {
            let e = (end[j] - upper[j]).max(lower[j] - end[j]);
            if e > worst.0 {
                worst = (e, j);
            }
        }
        worst
    }

    /// The period from `(q0, v0)` that reaches `v1` at a constant acceleration (each joint
    /// moves by the mean of its two speeds; the Hermite curve reproduces the quadratic).
    pub fn reaching(q0: &Joints, v0: &Joints, v1: Joints, period_s: f64) -> Segment {
        Segment {
            q0: *q0,
            v0: *v0,
            q1: Joints::from_fn(q0.len(), |j| q0[j] + (v0[j] + v1[j]) * period_s / 2.0),
            v1,
            period_s,
        }
    }

    /// An upper bound on each joint's travel over the period (rad): the integral of |v|,
    /// bounded by its samples at the ends and the extreme.
    pub fn travel(&self) -> Joints {
        Joints::from_fn(self.q0.len(), |j| {
            let mut v_max = self
                .joint_at(j, 0.0)
                .1
                .abs()
                .max(self.joint_at(j, 1.0).1.abs());
            if let Some(s) = self.velocity_extreme(j) {
                v_max = v_max.max(self.joint_at(j, s).1.abs());
            }
            v_max * self.period_s
        })
    }
}

/// How long the coordinated stop from joint velocities `v` takes (s): the joint slowest to
/// stop at its acceleration limit sets it ([`braking`]).
pub fn time_to_rest(v: &Joints, acceleration: &Joints) -> f64 {
    (0..v.len())
        .map(|j| v[j].abs() / acceleration[j])
        .fold(0.0, f64::max)
}

/// A stop within this share of a whole number of periods ends with them ([`braking`]).
const REST_TOLERANCE: f64 = 1e-9;

/// The protective stop's next period from `(q, v)`: every joint decelerates at the same rate
/// relative to its speed, the largest at its acceleration limit, so the arm keeps to its path
/// in joint space and all joints come to rest together (the stop of shortest duration that
/// keeps the path). Returns the segment and the time to rest from its start.
pub fn braking(q: &Joints, v: &Joints, acceleration: &Joints, period_s: f64) -> (Segment, f64) {
    let to_rest_s = time_to_rest(v, acceleration);
    // Within rounding of one period counts as one (so that the stop ends when
    // [`stop_position`] says, not a period of a rounding's speed later).
    let keep = if to_rest_s > period_s * (1.0 + REST_TOLERANCE) {
        1.0 - period_s / to_rest_s
    } else {
        0.0
    };
    let v1: Joints = Joints::from_fn(v.len(), |j| v[j] * keep);
    // Constant deceleration over the period (to rest at its end when that is sooner than
    // the limits need: `|v| / T ≤ |v| / τ ≤ a`), a quadratic the Hermite curve reproduces.
    let q1 = Joints::from_fn(q.len(), |j| q[j] + (v[j] + v1[j]) * period_s / 2.0);
    (
        Segment {
            q0: *q,
            v0: *v,
            q1,
            v1,
            period_s,
        },
        to_rest_s,
    )
}

/// The protective stop from `(q, v)` as [`braking`] executes it, period by period: every
/// joint at the deceleration `v / τ` (`τ` the time to rest at the limits) for the whole
/// periods while more than a period remains, then the last, `τ_r ≤ T` short of rest, spread
/// over a whole period `T` (its deceleration `v_r / T`, gentler). The positions at `τ_s` into
/// the stop, and the stop's duration (a whole number of periods; 0 at rest).
///
/// Ours: the stop used to be checked as if made at the limits to its end, `v τ / 2` long —
/// but a last period that brakes gently goes up to twice as far as that when the stop takes
/// less than a period (`v T / 2`): an evasion's checked stop ended 2.2 mm from the arm itself,
/// the executed one 0.6 mm (online suite seed 2, case 19), past the 2 mm self margin.
pub fn stop_position(
    q: &Joints,
    v: &Joints,
    acceleration: &Joints,
    period_s: f64,
    tau_s: f64,
) -> (Joints, f64) {
    let to_rest_s = time_to_rest(v, acceleration);
    if to_rest_s <= 0.0 || period_s.is_nan() || period_s <= 0.0 {
        return (*q, 0.0);
    }
    // The whole periods before the last: [`braking`] keeps `1 − T / τ` of the speed while
    // `τ > T`, which leaves `τ − T` to rest.
    let before = ((to_rest_s / period_s * (1.0 - REST_TOLERANCE)).ceil() - 1.0).max(0.0);
    let last_from_s = (before * period_s).min(to_rest_s);
    let last_to_rest_s = to_rest_s - last_from_s;
    let duration_s = last_from_s + period_s;
    let tau = tau_s.clamp(0.0, duration_s);
    let early = tau.min(last_from_s);
    let late = (tau - last_from_s).max(0.0);
    let q_at = Joints::from_fn(q.len(), |j| {
        let mut x = q[j] + v[j] * early - v[j] * early * early / (2.0 * to_rest_s);
        if late > 0.0 {
            let v_last = v[j] * last_to_rest_s / to_rest_s;
            x += v_last * late - v_last * late * late / (2.0 * period_s);
        }
        x
    });
    (q_at, duration_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seg(q1: f64, v0: f64, v1: f64) -> Segment {
        Segment {
            q0: Joints::splat(6, 0.0),
            v0: Joints::splat(6, v0),
            q1: Joints::splat(6, q1),
            v1: Joints::splat(6, v1),
            period_s: 0.02,
        }
    }

    #[test]
    fn the_curve_meets_both_commands_and_its_derivatives_are_consistent() {
        let s = seg(0.01, 0.3, 0.7);
        let (q, v, _) = s.at(0.0);
        assert_eq!((q[0], v[0]), (0.0, 0.3));
        let (q, v, _) = s.at(1.0);
        assert!((q[0] - 0.01).abs() < 1e-15 && (v[0] - 0.7).abs() < 1e-12);
        // Velocity is the derivative of position, acceleration of velocity (central differences).
        let h = 1e-6;
        for x in [0.1, 0.5, 0.9] {
            let (qa, va, _) = s.joint_at(0, x - h);
            let (qb, vb, _) = s.joint_at(0, x + h);
            let (_, v, a) = s.joint_at(0, x);
            assert!(((qb - qa) / (2.0 * h * 0.02) - v).abs() < 1e-6);
            assert!(((vb - va) / (2.0 * h * 0.02) - a).abs() < 1e-3);
        }
    }

    #[test]
    fn limits_are_checked_over_the_whole_period() {
        // Positions that ask for a velocity bump in the middle of the period.
        let s = seg(0.02, 0.0, 0.0);
        let (rv, ra) = s.limit_ratios(&Joints::splat(6, 1.0), &Joints::splat(6, 1.0));
        // Peak velocity 1.5 Δq / T = 1.5 rad/s at mid-period; acceleration 6 Δq / T² at the ends.
        assert!((rv - 1.5).abs() < 1e-9, "{rv}");
        assert!((ra - 300.0).abs() < 1e-6, "{ra}");
        // An overshoot past the limit inside the period is seen though both ends are within.
        let s = seg(0.0, 1.0, 1.0);
        let (excess, _) = s.position_excess(&Joints::splat(6, -1.0), &Joints::splat(6, 0.001));
        assert!(excess > 0.0, "{excess}");
    }

    #[test]
    fn braking_decelerates_within_the_limit_and_comes_to_rest() {
        let (q, mut v) = (
            Joints::splat(6, 0.0),
            Joints::from([2.0, -1.0, 0.5, 0.0, 0.0, 0.0]),
        );
        let accel = Joints::splat(6, 10.0);
        let mut q_now = q;
        let mut periods = 0;
        while v.iter().any(|x| *x != 0.0) {
            let (s, _) = braking(&q_now, &v, &accel, 0.02);
            let (_, ra) = s.limit_ratios(&Joints::splat(6, 100.0), &accel);
            assert!(ra <= 1.0 + 1e-9, "{ra}");
            q_now = s.q1;
            v = s.v1;
            periods += 1;
            assert!(periods < 100);
        }
        // 0.2 s to rest at 10 rad/s² from 2 rad/s: 0.2 rad for the fastest joint.
        assert!((10..=11).contains(&periods), "{periods}");
        assert!((q_now[0] - 0.2).abs() < 1e-9 && (q_now[1] + 0.1).abs() < 1e-9);
        let (end, duration) = stop_position(
            &q,
            &Joints::from([2.0, -1.0, 0.5, 0.0, 0.0, 0.0]),
            &accel,
            0.02,
            1.0,
        );
        assert!(
            (duration - periods as f64 * 0.02).abs() < 1e-9 && (end[0] - q_now[0]).abs() < 1e-9,
            "{duration} s, {periods} periods"
        );
    }

    /// The stop checked is the stop executed: at the end of every period of [`braking`]'s
    /// stop, `stop_position` gives its positions, and its duration is the executed one —
    /// whether the stop takes many periods or less than one (whose last period brakes
    /// gently, up to twice as far as a stop at the limits would go).
    #[test]
    fn the_checked_stop_is_the_executed_braking_period_by_period() {
        let accel = Joints::from([10.0, 20.0, 5.0, 40.0, 10.0, 10.0]);
        let period = 0.02;
        for speed in [0.01, 0.05, 0.1, 0.2, 0.21, 0.5, 1.3, 3.0] {
            let v0 = Joints::from([speed, -0.5 * speed, 0.2 * speed, speed, 0.0, -speed]);
            let q0 = Joints::from([0.1, -0.2, 0.3, 0.0, 0.5, -0.6]);
            let (mut q, mut v) = (q0, v0);
            let mut k = 0;
            while v.iter().any(|x| *x != 0.0) && k < 1000 {
                let (s, _) = braking(&q, &v, &accel, period);
                (q, v) = (s.q1, s.v1);
                k += 1;
                let (checked, _) = stop_position(&q0, &v0, &accel, period, k as f64 * period);
                for j in 0..6 {
                    assert!(
                        (checked[j] - q[j]).abs() < 1e-9,
                        "{speed} rad/s, period {k}, joint {j}: {} vs {}",
                        checked[j],
                        q[j]
                    );
                }
            }
            let (end, duration) = stop_position(&q0, &v0, &accel, period, f64::INFINITY);
            assert!(
                (duration - k as f64 * period).abs() < 1e-9,
                "{speed}: {duration} s vs {k} periods"
            );
            assert!((0..6).all(|j| (end[j] - q[j]).abs() < 1e-9));
        }
        // Half a period to rest at the limit: the executed stop goes v T / 2, twice v τ / 2.
        let v0 = Joints::from([0.1, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let (end, _) = stop_position(&Joints::zeros(6), &v0, &Joints::splat(6, 10.0), 0.02, 1.0);
        assert!((end[0] - 0.1 * 0.02 / 2.0).abs() < 1e-12, "{}", end[0]);
    }

    /// A period within the limits whose stop is not: refused by its stop; a start already past
    /// a limit is not held against a motion that comes back.
    #[test]
    fn the_stop_after_a_period_counts_against_the_position_limits() {
        let accel = Joints::splat(6, 10.0);
        let (lo, hi) = (Joints::splat(6, -1.0), Joints::splat(6, 0.05));
        // 0 → 0.03 rad at 2 rad/s: within 0.05, but the stop needs 2² / (2·10) = 0.2 rad more
        // (ten whole periods at the limit, as executed).
        let s = seg(0.03, 1.0, 2.0);
        assert!(s.position_excess(&lo, &hi).0 <= 0.0);
        let (excess, _) = s.stop_excess(&lo, &hi, &accel);
        assert!((excess - (0.03 + 0.2 - 0.05)).abs() < 1e-9, "{excess}");
        // Slow enough to stop in time: within.
        let slow = seg(0.002, 0.1, 0.1);
        assert!(slow.stop_excess(&lo, &hi, &accel).0 <= 0.0);
        // Starting 0.01 rad past the upper limit and moving back down: within.
        let back = Segment {
            q0: Joints::splat(6, 0.06),
            v0: Joints::splat(6, -0.1),
            q1: Joints::splat(6, 0.058),
            v1: Joints::splat(6, -0.1),
            period_s: 0.02,
        };
        assert!(back.stop_excess(&lo, &hi, &accel).0 <= 0.0);
    }

    /// The bound of `stop_excess` covers the stop as `braking` executes it, period by period,
    /// whether it takes many periods or less than one.
    #[test]
    fn the_stop_bound_covers_the_executed_braking() {
        let accel = Joints::splat(6, 10.0);
        for v in [0.01, 0.05, 0.1, 0.15, 0.2, 0.5, 1.3, 3.0] {
            let (mut q, mut vel) = (Joints::splat(6, 0.0), Joints::splat(6, v));
            let bound = Segment {
                q0: q,
                v0: vel,
                q1: q,
                v1: vel,
                period_s: 0.02,
            };
            // Limits exactly at the bound: the executed stop never goes past them.
            let to_rest = v / 10.0;
            let hi = Joints::splat(6, v * (to_rest + 0.02) / 2.0);
            assert!(bound.stop_excess(&Joints::splat(6, -1.0), &hi, &accel).0 <= 1e-12);
            for _ in 0..1000 {
                let (step, _) = braking(&q, &vel, &accel, 0.02);
                assert!(
                    step.position_excess(&Joints::splat(6, -1.0), &hi).0 <= 1e-12,
                    "v {v}"
                );
                (q, vel) = (step.q1, step.v1);
                if vel[0] == 0.0 {
                    break;
                }
            }
            assert_eq!(vel[0], 0.0, "at rest");
        }
    }
}
