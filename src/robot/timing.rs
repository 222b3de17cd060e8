//! Time parameterisation of a joint path within the joint velocity and acceleration limits,
//! starting and ending at rest — as fast as the limits allow along the path (the target for
//! static, SDS-only plans).
//!
//! The path is the polyline through the joint samples, parameterised by its cumulative joint-space
//! length `s`. At each sample the path tangent `q′` and curvature `q″` are finite differences;
//! with `b = ṡ²` the limits read `|q′ⱼ| √b ≤ vⱼ` and `|q′ⱼ s̈ + q″ⱼ b| ≤ aⱼ`, and `s̈` between two
//! samples is `(b₊ − b)/(2 Δs)`. The classic forward–backward pass (as in TOPP by numerical
//! integration) then finds the largest admissible `b` at every sample: forward, the most each
//! step may accelerate; backward, the most it may need to brake. Times follow from
//! `Δt = 2 Δs / (√b + √b₊)`. The finite-difference velocities and accelerations of the result
//! ([`limit_ratios`]) are then brought within the limits exactly by a uniform stretch (a few
//! per cent on curved paths, none on straight ones).
//!
//! Allocation: one vector per pass, proportional to the samples. No iteration cap is needed:
//! each pass is one sweep.

use nalgebra::Point3;
use serde::Serialize;

use super::Joints;

/// A timed joint trajectory: positions, velocities and accelerations per point (in chain
/// order), the TCP position and the whole-arm clearance at each point's time.
#[derive(Debug, Clone, PartialEq)]
pub struct JointTrajectory {
    pub joint_names: Vec<String>,
    pub t_s: Vec<f64>,
    pub positions_rad: Vec<Joints>,
    pub velocities_rad_s: Vec<Joints>,
    pub accelerations_rad_s2: Vec<Joints>,
    pub tcp_m: Vec<Point3<f64>>,
    /// Whole-arm clearance (m) at each point; infinite when nothing is in reach.
    pub clearance_m: Vec<f64>,
}

/// One point of the JSON form (`points` of the report).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrajectoryPoint {
    pub t_s: f64,
    pub positions_rad: Joints,
    pub velocities_rad_s: Joints,
    pub accelerations_rad_s2: Joints,
}

impl JointTrajectory {
    /// The largest total travel `Σ |Δq|` of a wrist joint (the last three) along the
    /// trajectory (rad).
    pub fn wrist_travel_rad(&self) -> f64 {
        let dof = self.positions_rad.first().map_or(0, |q| q.len());
        (dof.saturating_sub(3)..dof)
            .map(|j| {
                self.positions_rad
                    .windows(2)
                    .map(|w| (w[1][j] - w[0][j]).abs())
                    .sum::<f64>()
            })
            .fold(0.0, f64::max)
    }

    /// Velocities and accelerations from the samples: the velocity at a point is the mean of
    /// the adjacent segment velocities (0 at both ends: at rest), the acceleration the change of
    /// velocity over the time between the neighbouring points.
    pub fn from_samples(
        joint_names: Vec<String>,
        q: &[Joints],
        t: &[f64],
        tcp_m: Vec<Point3<f64>>,
        clearance_m: Vec<f64>,
    ) -> Self {
        let n = q.len();
        let dof = q.first().map_or(0, |q| q.len());
        let segment = |k: usize| -> Joints {
            let dt = t[k + 1] - t[k];
            if dt > 0.0 {
                Joints::from_fn(dof, |j| (q[k + 1][j] - q[k][j]) / dt)
            } else {
                Joints::zeros(dof)
            }
        };
        let velocities: Vec<Joints> = (0..n)
            .map(|k| {
                if k == 0 || k + 1 >= n {
                    Joints::zeros(dof)
                } else {
                    let (a, b) = (segment(k - 1), segment(k));
                    Joints::from_fn(dof, |j| 0.5 * (a[j] + b[j]))
                }
            })
            .collect();
        let accelerations = (0..n)
            .map(|k| {
                let (lo, hi) = (k.saturating_sub(1), (k + 1).min(n.saturating_sub(1)));
                let dt = t[hi] - t[lo];
                if dt > 0.0 {
                    Joints::from_fn(dof, |j| (velocities[hi][j] - velocities[lo][j]) / dt)
                } else {
                    Joints::zeros(dof)
                }
            })
            .collect();
        Self {
            joint_names,
            t_s: t.to_vec(),
            positions_rad: q.to_vec(),
            velocities_rad_s: velocities,
            accelerations_rad_s2: accelerations,
            tcp_m,
            clearance_m,
        }
    }

    /// The trajectory a controller replays: the spline's knots with its positions,
    /// velocities and accelerations there ([`super::spline`]), the TCP and the clearance at
    /// each.
    pub fn from_spline(
        joint_names: Vec<String>,
        motion: &super::spline::Spline,
        tcp_m: Vec<Point3<f64>>,
        clearance_m: Vec<f64>,
    ) -> Self {
        let states: Vec<super::spline::State> =
            (0..motion.len()).map(|k| motion.at_knot(k)).collect();
        Self {
            joint_names,
            t_s: motion.times().to_vec(),
            // The samples themselves (the spline passes through them; evaluating it there
            // would only add rounding).
            positions_rad: motion.positions().to_vec(),
            velocities_rad_s: states.iter().map(|s| s.v).collect(),
            accelerations_rad_s2: states.iter().map(|s| s.a).collect(),
            tcp_m,
            clearance_m,
        }
    }

    /// The points in the report's JSON form.
    pub fn points(&self) -> Vec<TrajectoryPoint> {
        (0..self.t_s.len())
            .map(|k| TrajectoryPoint {
                t_s: self.t_s[k],
                positions_rad: self.positions_rad[k],
                velocities_rad_s: self.velocities_rad_s[k],
                accelerations_rad_s2: self.accelerations_rad_s2[k],
            })
            .collect()
    }
}

/// Joint limits for timing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    pub velocity_rad_s: Joints,
    pub acceleration_rad_s2: Joints,
}

/// Why a path could not be timed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TimingError {
    #[error("joint {joint}: limit must be finite and > 0, got {value}")]
    BadLimit { joint: usize, value: f64 },
}

/// Times (s, from 0) at which each sample of `q` is reached, as fast as `limits` allow, at
/// rest at both ends. Repeated samples get the same time.
///
/// # Errors
/// [`TimingError::BadLimit`] for a non-positive or non-finite limit.
pub fn time_optimal(q: &[Joints], limits: &JointLimits) -> Result<Vec<f64>, TimingError> {
    let dof = limits.velocity_rad_s.len();
    for j in 0..dof {
        for value in [limits.velocity_rad_s[j], limits.acceleration_rad_s2[j]] {
            if !(value.is_finite() && value > 0.0) {
                return Err(TimingError::BadLimit { joint: j, value });
            }
        }
    }
    let n = q.len();
    if n < 2 {
        return Ok(vec![0.0; n]);
    }
    // Arc length between samples (Euclidean in joint space).
    let ds: Vec<f64> = q
        .windows(2)
        .map(|w| {
            (0..dof)
                .map(|j| (w[1][j] - w[0][j]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .collect();
    // Tangent and curvature at each sample (one-sided at the ends).
    let tangent = |k: usize| -> Joints {
        let (a, b) = (k.saturating_sub(1), (k + 1).min(n - 1));
        let len: f64 = ds[a.min(n - 2)..b.min(n - 1)]
            .iter()
            .sum::<f64>()
            .max(f64::MIN_POSITIVE);
        Joints::from_fn(dof, |j| (q[b][j] - q[a][j]) / len)
    };
    let curvature = |k: usize| -> Joints {
        if k == 0 || k == n - 1 || ds[k - 1] == 0.0 || ds[k] == 0.0 {
            return Joints::zeros(dof);
        }
        let (h0, h1) = (ds[k - 1], ds[k]);
        Joints::from_fn(dof, |j| {
            2.0 * ((q[k + 1][j] - q[k][j]) / h1 - (q[k][j] - q[k - 1][j]) / h0) / (h0 + h1)
        })
    };
    let tangents: Vec<Joints> = (0..n).map(tangent).collect();
    let curvatures: Vec<Joints> = (0..n).map(curvature).collect();

    // The velocity limit curve: b ≤ (vⱼ / |dⱼ|)² for the directions d of both adjacent
    // segments (so that the speed on every segment, the mean of its end speeds, keeps every
    // joint within its limit) and, from |q″ⱼ b| ≤ aⱼ, b ≤ aⱼ / |q″ⱼ|.
    let direction = |i: usize, j: usize| {
        if ds[i] > 0.0 {
            ((q[i + 1][j] - q[i][j]) / ds[i]).abs()
        } else {
            0.0
        }
    };
    let mut b: Vec<f64> = (0..n)
        .map(|k| {
            let mut m = f64::INFINITY;
            for j in 0..dof {
                let mut t = tangents[k][j].abs();
                if k > 0 {
                    t = t.max(direction(k - 1, j));
                }
                if k < n - 1 {
                    t = t.max(direction(k, j));
                }
                let c = curvatures[k][j].abs();
                if t > 0.0 {
                    m = m.min((limits.velocity_rad_s[j] / t).powi(2));
                }
                if c > 0.0 {
                    m = m.min(limits.acceleration_rad_s2[j] / c);
                }
            }
            m
        })
        .collect();
    b[0] = 0.0;
    b[n - 1] = 0.0;
    // Largest |s̈| at sample k for the given b (sign: +1 accelerate, −1 brake).
    let accel = |k: usize, bk: f64, sign: f64| -> f64 {
        let mut m = f64::INFINITY;
        for j in 0..dof {
            let (t, c) = (tangents[k][j], curvatures[k][j]);
            if t.abs() < 1e-12 {
                continue;
            }
            // |t s̈ + c b| ≤ a  ⇒  s̈ within [(-a − c b)/t, (a − c b)/t] (ordered by sign of t).
            let a = limits.acceleration_rad_s2[j];
            let (lo, hi) = {
                let x = (-a - c * bk) / t;
                let y = (a - c * bk) / t;
                (x.min(y), x.max(y))
            };
            m = m.min(if sign > 0.0 { hi } else { -lo });
        }
        m.max(0.0)
    };
    for k in 0..n - 1 {
        let limit = b[k] + 2.0 * ds[k] * accel(k, b[k], 1.0);
        if b[k + 1] > limit {
            b[k + 1] = limit;
        }
    }
    for k in (1..n).rev() {
        let limit = b[k] + 2.0 * ds[k - 1] * accel(k, b[k], -1.0);
        if b[k - 1] > limit {
            b[k - 1] = limit;
        }
    }
    let mut t = vec![0.0; n];
    for k in 1..n {
        let v = b[k - 1].max(0.0).sqrt() + b[k].max(0.0).sqrt();
        t[k] = t[k - 1]
            + if ds[k - 1] == 0.0 {
                0.0
            } else {
                2.0 * ds[k - 1] / v.max(1e-300)
            };
    }
    // The model's tangents and curvatures are estimates: stretch uniformly by exactly what
    // brings the finite-difference velocities and accelerations (what a controller replaying
    // the samples sees) within the limits. Scaling time by k divides velocities by k and
    // accelerations by k².
    let (rv, ra) = limit_ratios(q, &t, limits);
    let k = rv.max(ra.sqrt()).max(1.0);
    if k > 1.0 {
        for x in &mut t {
            *x *= k * (1.0 + 1e-12);
        }
    }
    Ok(t)
}

/// Finite-difference joint velocities (per segment) and accelerations (per interior sample,
/// from the neighbouring segment velocities; the first and last from rest) of the timed samples
/// `q` at times `t`. Samples sharing a time are skipped.
pub fn finite_differences(q: &[Joints], t: &[f64]) -> (Vec<Joints>, Vec<Joints>) {
    let dof = q.first().map_or(0, |q| q.len());
    let mut v = Vec::with_capacity(q.len());
    let mut mid = Vec::with_capacity(q.len());
    for (w, tt) in q.windows(2).zip(t.windows(2)) {
        let dt = tt[1] - tt[0];
        if dt <= 0.0 {
            continue;
        }
        v.push(Joints::from_fn(dof, |j| (w[1][j] - w[0][j]) / dt));
        mid.push(0.5 * (tt[0] + tt[1]));
    }
    let mut a = Vec::with_capacity(v.len() + 1);
    let zero = Joints::zeros(dof);
    let t_end = t.last().copied().unwrap_or(0.0);
    for k in 0..=v.len() {
        let (v0, t0) = if k == 0 {
            (&zero, t.first().copied().unwrap_or(0.0))
        } else {
            (&v[k - 1], mid[k - 1])
        };
        let (v1, t1) = if k == v.len() {
            (&zero, t_end)
        } else {
            (&v[k], mid[k])
        };
        let dt = t1 - t0;
        a.push(if dt > 0.0 {
            Joints::from_fn(dof, |j| (v1[j] - v0[j]) / dt)
        } else {
            Joints::zeros(dof)
        });
    }
    (v, a)
}

/// The largest ratio of finite-difference joint velocity and acceleration to the limits
/// (≤ 1 means within them).
pub fn limit_ratios(q: &[Joints], t: &[f64], limits: &JointLimits) -> (f64, f64) {
    let (v, a) = finite_differences(q, t);
    let ratio = |xs: &[Joints], l: &Joints| {
        xs.iter()
            .flat_map(|x| x.iter().zip(l.iter()).map(|(x, l)| x.abs() / l))
            .fold(0.0, f64::max)
    };
    (
        ratio(&v, &limits.velocity_rad_s),
        ratio(&a, &limits.acceleration_rad_s2),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> JointLimits {
        JointLimits {
            velocity_rad_s: Joints::from([1.0, 2.0, 1.0, 3.0, 3.0, 4.0]),
            acceleration_rad_s2: Joints::from([2.0, 4.0, 2.0, 6.0, 6.0, 8.0]),
        }
    }

    #[test]
    fn a_straight_joint_move_is_a_bang_bang_profile_within_the_limits() {
        // J1 moves 2 rad in 200 samples: with v 1 rad/s and a 2 rad/s², the optimum is
        // 0.5 s accelerating, 1.5 s cruising, 0.5 s braking = 2.5 s.
        let q: Vec<Joints> = (0..=200)
            .map(|k| {
                let mut x = Joints::zeros(6);
                x[0] = 2.0 * k as f64 / 200.0;
                x
            })
            .collect();
        let t = time_optimal(&q, &limits()).expect("times");
        let total = t[t.len() - 1];
        assert!((total - 2.5).abs() < 0.02, "{total}");
        let (v, a) = limit_ratios(&q, &t, &limits());
        assert!(v <= 1.0 + 1e-9 && a <= 1.0 + 1e-9, "{v} {a}");
        assert!(v > 0.99, "reaches the velocity limit");
    }

    #[test]
    fn a_curved_path_respects_every_joint() {
        let q: Vec<Joints> = (0..=300)
            .map(|k| {
                let s = k as f64 / 300.0 * std::f64::consts::PI;
                Joints::from([
                    s.sin(),
                    0.5 * s,
                    (2.0 * s).cos() - 1.0,
                    0.2 * s,
                    -0.3 * s.sin(),
                    s,
                ])
            })
            .collect();
        let t = time_optimal(&q, &limits()).expect("times");
        assert!(t.windows(2).all(|w| w[1] > w[0]));
        let (v, a) = limit_ratios(&q, &t, &limits());
        assert!(v <= 1.0 + 1e-9, "velocity {v}");
        assert!(a <= 1.0 + 1e-9, "acceleration {a}");
        assert!(v > 0.9 || a > 0.9, "some limit is active: {v} {a}");
        assert!(
            time_optimal(
                &q,
                &JointLimits {
                    velocity_rad_s: Joints::zeros(6),
                    ..limits()
                }
            )
            .is_err()
        );
    }
}
