//! The interpolation a controller replays between trajectory points: per joint, the **clamped
//! cubic spline** through the timed samples — C² (positions, velocities and accelerations
//! continuous), zero velocity at both ends. On each interval `[t_k, t_k+1]` of length `h`, with
//! `s = t − t_k` and the knot accelerations `M_k`:
//!
//! ```text
//! q(t) = M_k (h−s)³/(6h) + M_k+1 s³/(6h) + (q_k/h − M_k h/6)(h−s) + (q_k+1/h − M_k+1 h/6) s
//! ```
//!
//! so the acceleration is linear in time on an interval (its extremes are at the knots), the
//! velocity quadratic (extreme at a knot or where the acceleration crosses zero) — which makes
//! the limit checks over the **whole** motion exact, not sampled ([`Spline::limit_ratios`],
//! [`Spline::position_excess`]). The reported positions, velocities and accelerations at the
//! points are the spline's; integrating them with this interpolation reproduces the positions.
//!
//! The knot accelerations solve the tridiagonal clamped-spline system (Thomas algorithm, one
//! pass per joint, no iteration).

use super::Joints;

/// A clamped cubic spline per joint through `(t_k, q_k)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Spline {
    t: Vec<f64>,
    q: Vec<Joints>,
    /// Knot accelerations (rad/s²).
    m: Vec<Joints>,
    /// Joints per knot.
    dof: usize,
}

/// Position, velocity and acceleration at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    pub q: Joints,
    pub v: Joints,
    pub a: Joints,
}

impl Spline {
    /// The spline through `q` at strictly increasing times `t` (same length, at least one
    /// point), at rest at both ends. Times that do not increase are a caller error: the
    /// interval is skipped (treated as one knot).
    pub fn through(q: &[Joints], t: &[f64]) -> Spline {
        let n = q.len().min(t.len());
        let dof = q.first().map_or(0, |q| q.len());
        let mut m = vec![Joints::zeros(dof); n];
        if n >= 2 {
            let h: Vec<f64> = (0..n - 1).map(|k| (t[k + 1] - t[k]).max(1e-12)).collect();
            // Tridiagonal rows: sub[k] M_k-1 + diag[k] M_k + sup[k] M_k+1 = rhs[k].
            let mut diag = vec![0.0; n];
            let mut sup = vec![0.0; n];
            let mut sub = vec![0.0; n];
            diag[0] = 2.0 * h[0];
            sup[0] = h[0];
            for k in 1..n - 1 {
                sub[k] = h[k - 1];
                diag[k] = 2.0 * (h[k - 1] + h[k]);
                sup[k] = h[k];
            }
            sub[n - 1] = h[n - 2];
            diag[n - 1] = 2.0 * h[n - 2];
            for j in 0..dof {
                let slope = |k: usize| (q[k + 1][j] - q[k][j]) / h[k];
                let mut rhs = vec![0.0; n];
                rhs[0] = 6.0 * slope(0);
                for (k, r) in rhs.iter_mut().enumerate().take(n - 1).skip(1) {
                    *r = 6.0 * (slope(k) - slope(k - 1));
                }
                rhs[n - 1] = -6.0 * slope(n - 2);
                // Thomas: forward elimination, back substitution (diagonally dominant).
                let mut c = vec![0.0; n];
                let mut d = vec![0.0; n];
                c[0] = sup[0] / diag[0];
                d[0] = rhs[0] / diag[0];
                for k in 1..n {
                    let den = diag[k] - sub[k] * c[k - 1];
                    c[k] = if k + 1 < n { sup[k] / den } else { 0.0 };
                    d[k] = (rhs[k] - sub[k] * d[k - 1]) / den;
                }
                m[n - 1][j] = d[n - 1];
                for k in (0..n - 1).rev() {
                    m[k][j] = d[k] - c[k] * m[k + 1][j];
                }
            }
        }
        Spline {
            t: t[..n].to_vec(),
            q: q[..n].to_vec(),
            m,
            dof,
        }
    }

    /// Number of knots.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// The knot times.
    pub fn times(&self) -> &[f64] {
        &self.t
    }

    /// The knot positions, exactly the samples the spline was made through.
    pub fn positions(&self) -> &[Joints] {
        &self.q
    }

    /// The state at knot `k` (its position exactly the sample's).
    pub fn at_knot(&self, k: usize) -> State {
        if k + 1 < self.len() {
            State {
                q: self.q[k],
                ..self.on_interval(k, 0.0)
            }
        } else if k > 0 {
            let h = self.t[k] - self.t[k - 1];
            State {
                q: self.q[k],
                ..self.on_interval(k - 1, h)
            }
        } else {
            State {
                q: self.q[0],
                v: Joints::zeros(self.dof),
                a: self.m.first().copied().unwrap_or(Joints::zeros(self.dof)),
            }
        }
    }

    /// The state at time `t` (clamped to the spline's span).
    pub fn at(&self, t: f64) -> State {
        let n = self.len();
        if n < 2 || t <= self.t[0] {
            return self.at_knot(0);
        }
        if t >= self.t[n - 1] {
            return self.at_knot(n - 1);
        }
        match self.t.binary_search_by(|x| x.total_cmp(&t)) {
            Ok(k) => self.at_knot(k),
            Err(k) => self.on_interval(k - 1, t - self.t[k - 1]),
        }
    }

    /// The position at `t`: [`Spline::at`]'s `q` without the velocity and acceleration — the
    /// continuous check's midpoints.
    pub fn position_at(&self, t: f64) -> Joints {
        let n = self.len();
        if n < 2 || t <= self.t[0] {
            return self.at_knot(0).q;
        }
        if t >= self.t[n - 1] {
            return self.at_knot(n - 1).q;
        }
        match self.t.binary_search_by(|x| x.total_cmp(&t)) {
            Ok(k) => self.q[k],
            Err(k) => self.position_on(k - 1, t - self.t[k - 1]),
        }
    }

    /// The positions at `s` into interval `k` (the module docs' `q(t)`).
    fn position_on(&self, k: usize, s: f64) -> Joints {
        let h = (self.t[k + 1] - self.t[k]).max(1e-12);
        let (m0, m1, q0, q1) = (self.m[k], self.m[k + 1], self.q[k], self.q[k + 1]);
        let r = h - s;
        Joints::from_fn(m0.len(), |j| {
            m0[j] * r * r * r / (6.0 * h)
                + m1[j] * s * s * s / (6.0 * h)
                + (q0[j] / h - m0[j] * h / 6.0) * r
                + (q1[j] / h - m1[j] * h / 6.0) * s
        })
    }

    fn on_interval(&self, k: usize, s: f64) -> State {
        let h = (self.t[k + 1] - self.t[k]).max(1e-12);
        let (m0, m1) = (self.m[k], self.m[k + 1]);
        let r = h - s;
        State {
            q: self.position_on(k, s),
            v: Joints::from_fn(m0.len(), |j| self.velocity_on(k, s, j)),
            a: Joints::from_fn(m0.len(), |j| (m0[j] * r + m1[j] * s) / h),
        }
    }

    /// The largest |velocity| of joint `j` on `[ta, tb]` (within one interval `k`): at an end,
    /// or where the acceleration crosses zero.
    fn max_speed_on(&self, k: usize, sa: f64, sb: f64, j: usize) -> f64 {
        let h = (self.t[k + 1] - self.t[k]).max(1e-12);
        let (m0, m1) = (self.m[k][j], self.m[k + 1][j]);
        let mut best = self
            .velocity_on(k, sa, j)
            .abs()
            .max(self.velocity_on(k, sb, j).abs());
        if m0 != m1 {
            let s = h * m0 / (m0 - m1);
            if s > sa && s < sb {
                best = best.max(self.velocity_on(k, s, j).abs());
            }
        }
        best
    }

    /// Joint `j`'s velocity at `s` into interval `k` (what [`Spline::on_interval`] gives for
    /// every joint), alone — the continuous check asks for it millions of times.
    fn velocity_on(&self, k: usize, s: f64, j: usize) -> f64 {
        let h = (self.t[k + 1] - self.t[k]).max(1e-12);
        let (m0, m1, q0, q1) = (
            self.m[k][j],
            self.m[k + 1][j],
            self.q[k][j],
            self.q[k + 1][j],
        );
        let r = h - s;
        -m0 * r * r / (2.0 * h) + m1 * s * s / (2.0 * h) + (q1 - q0) / h - (m1 - m0) * h / 6.0
    }

    /// The largest ratios of |velocity| and |acceleration| to the limits over the whole motion
    /// (exact: module docs). ≤ 1 is within them.
    pub fn limit_ratios(&self, velocity: &Joints, acceleration: &Joints) -> (f64, f64) {
        let mut rv: f64 = 0.0;
        let mut ra: f64 = 0.0;
        for m in &self.m {
            for (x, limit) in m.iter().zip(acceleration) {
                ra = ra.max(x.abs() / limit);
            }
        }
        for k in 0..self.len().saturating_sub(1) {
            let h = self.t[k + 1] - self.t[k];
            for (j, limit) in velocity.iter().enumerate() {
                rv = rv.max(self.max_speed_on(k, 0.0, h, j) / limit);
            }
        }
        (rv, ra)
    }

    /// The largest excursion of any joint beyond `[lower, upper]` over the whole motion
    /// (rad; 0 when within), with the joint: positions are extreme at the knots or where the
    /// velocity (a quadratic on each interval) is zero.
    pub fn position_excess(&self, lower: &Joints, upper: &Joints) -> (f64, usize) {
        let mut worst = (0.0, 0);
        let mut consider = |q: &Joints| {
            for j in 0..self.dof {
                let e = (lower[j] - q[j]).max(q[j] - upper[j]);
                if e > worst.0 {
                    worst = (e, j);
                }
            }
        };
        for k in 0..self.len() {
            consider(&self.q[k]);
        }
        for k in 0..self.len().saturating_sub(1) {
            let h = (self.t[k + 1] - self.t[k]).max(1e-12);
            for j in 0..self.dof {
                // v(s) = A s² + B s + C on the interval.
                let (m0, m1, q0, q1) = (
                    self.m[k][j],
                    self.m[k + 1][j],
                    self.q[k][j],
                    self.q[k + 1][j],
                );
                let a = (m1 - m0) / (2.0 * h);
                let b = m0;
                let c = -m0 * h / 2.0 + (q1 - q0) / h - (m1 - m0) * h / 6.0;
                let mut roots = [f64::NAN; 2];
                if a.abs() > 1e-15 {
                    let disc = b * b - 4.0 * a * c;
                    if disc >= 0.0 {
                        let sq = disc.sqrt();
                        roots = [(-b - sq) / (2.0 * a), (-b + sq) / (2.0 * a)];
                    }
                } else if b.abs() > 1e-15 {
                    roots[0] = -c / b;
                }
                for s in roots {
                    if s > 0.0 && s < h {
                        consider(&self.on_interval(k, s).q);
                    }
                }
            }
        }
        worst
    }

    /// An upper bound on how far each joint travels on `[ta, tb]` (rad): the largest speed
    /// there times the duration (for the continuous collision check).
    pub fn travel(&self, ta: f64, tb: f64) -> Joints {
        let n = self.len();
        if n < 2 || tb <= ta {
            return Joints::zeros(self.dof);
        }
        let mut out = Joints::zeros(self.dof);
        let first = match self.t.binary_search_by(|x| x.total_cmp(&ta)) {
            Ok(k) => k.min(n - 2),
            Err(k) => k.saturating_sub(1).min(n - 2),
        };
        for k in first..n - 1 {
            let (lo, hi) = (self.t[k].max(ta), self.t[k + 1].min(tb));
            if hi <= lo {
                if self.t[k] >= tb {
                    break;
                }
                continue;
            }
            for (j, o) in out.iter_mut().enumerate() {
                *o += self.max_speed_on(k, lo - self.t[k], hi - self.t[k], j) * (hi - lo);
            }
        }
        out
    }

    /// The same motion `factor` times slower (times × factor: velocities / factor,
    /// accelerations / factor²).
    pub fn slowed(&self, factor: f64) -> Spline {
        let t0 = self.t.first().copied().unwrap_or(0.0);
        let t: Vec<f64> = self.t.iter().map(|t| t0 + (t - t0) * factor).collect();
        Spline::through(&self.q, &t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn random_samples(rng: &mut rand_chacha::ChaCha8Rng, n: usize) -> (Vec<Joints>, Vec<f64>) {
        let mut t = vec![0.0];
        for _ in 1..n {
            let last = *t.last().expect("t");
            t.push(last + rng.random_range(0.05..0.3));
        }
        let q = (0..n)
            .map(|_| Joints::from_fn(7, |_| rng.random_range(-1.0..1.0)))
            .collect();
        (q, t)
    }

    #[test]
    fn the_position_alone_is_the_whole_states_to_the_bit() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        for _ in 0..50 {
            let (q, t) = random_samples(&mut rng, 8);
            let spline = Spline::through(&q, &t);
            let (t0, t1) = (t[0], t[t.len() - 1]);
            for k in -2..=102 {
                let at = t0 + (t1 - t0) * k as f64 / 100.0;
                let (a, b) = (spline.at(at).q, spline.position_at(at));
                assert!(
                    a.iter()
                        .zip(b.iter())
                        .all(|(x, y)| x.to_bits() == y.to_bits())
                );
            }
            for &at in &t {
                assert_eq!(spline.position_at(at).to_vec(), spline.at(at).q.to_vec());
            }
        }
    }

    #[test]
    fn one_joints_velocity_is_the_whole_states_to_the_bit() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for _ in 0..50 {
            let (q, t) = random_samples(&mut rng, 8);
            let spline = Spline::through(&q, &t);
            for k in 0..t.len() - 1 {
                let h = t[k + 1] - t[k];
                for s in [0.0, 0.25 * h, 0.5 * h, 0.9 * h, h] {
                    let v = spline.on_interval(k, s).v;
                    for (j, vj) in v.iter().enumerate() {
                        assert_eq!(spline.velocity_on(k, s, j).to_bits(), vj.to_bits());
                    }
                }
            }
        }
    }

    #[test]
    fn the_spline_passes_through_the_samples_at_rest_at_both_ends_and_is_c2() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for n in [2, 3, 7, 40] {
            let (q, t) = random_samples(&mut rng, n);
            let s = Spline::through(&q, &t);
            for (k, qk) in q.iter().enumerate() {
                let st = s.at_knot(k);
                assert!(st.q.iter().zip(qk).all(|(a, b)| (a - b).abs() < 1e-9));
            }
            assert!(s.at_knot(0).v.iter().all(|v| v.abs() < 1e-9));
            assert!(s.at_knot(n - 1).v.iter().all(|v| v.abs() < 1e-9));
            // Continuity of velocity and acceleration across every inner knot.
            for tk in &t[1..n - 1] {
                let (before, after) = (s.at(tk - 1e-9), s.at(tk + 1e-9));
                for j in 0..7 {
                    assert!((before.v[j] - after.v[j]).abs() < 1e-5);
                    assert!((before.a[j] - after.a[j]).abs() < 1e-3);
                }
            }
        }
    }

    #[test]
    fn integrating_the_reported_states_reproduces_the_positions() {
        // The reported (q, v, a) at the points, integrated with this interpolation (a cubic
        // whose acceleration is linear between points), give the next point exactly.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let (q, t) = random_samples(&mut rng, 25);
        let s = Spline::through(&q, &t);
        for k in 0..q.len() - 1 {
            let (a, b) = (s.at_knot(k), s.at_knot(k + 1));
            let h = t[k + 1] - t[k];
            for j in 0..7 {
                let jerk = (b.a[j] - a.a[j]) / h;
                let q1 = a.q[j] + a.v[j] * h + a.a[j] * h * h / 2.0 + jerk * h * h * h / 6.0;
                let v1 = a.v[j] + a.a[j] * h + jerk * h * h / 2.0;
                assert!((q1 - b.q[j]).abs() < 1e-9, "position {k} {j}");
                assert!((v1 - b.v[j]).abs() < 1e-8, "velocity {k} {j}");
            }
        }
    }

    #[test]
    fn the_limit_ratios_are_the_maxima_of_a_fine_resampling() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let (q, t) = random_samples(&mut rng, 12);
        let s = Spline::through(&q, &t);
        let ones = Joints::splat(7, 1.0);
        let (rv, ra) = s.limit_ratios(&ones, &ones);
        let end = *t.last().expect("t");
        let (mut fv, mut fa) = (0.0f64, 0.0f64);
        for i in 0..=20_000 {
            let st = s.at(end * i as f64 / 20_000.0);
            for j in 0..7 {
                fv = fv.max(st.v[j].abs());
                fa = fa.max(st.a[j].abs());
            }
        }
        assert!(fv <= rv + 1e-9 && rv - fv < 1e-3 * rv.max(1.0), "{fv} {rv}");
        assert!(fa <= ra + 1e-9 && ra - fa < 1e-3 * ra.max(1.0), "{fa} {ra}");
        // Twice as slow: half the speed, a quarter of the acceleration.
        let (rv2, ra2) = s.slowed(2.0).limit_ratios(&ones, &ones);
        assert!((rv2 - rv / 2.0).abs() < 1e-9 && (ra2 - ra / 4.0).abs() < 1e-9);
        // The travel bound covers the real excursion.
        let bound = s.travel(t[2], t[5]);
        let (qa, qb) = (s.at(t[2]).q, s.at(t[5]).q);
        for j in 0..7 {
            assert!((qb[j] - qa[j]).abs() <= bound[j] + 1e-12);
        }
        // Position limits: the extremes between the samples are found.
        let lo = Joints::splat(7, -1.0);
        let hi = Joints::splat(7, 1.0);
        let (excess, _) = s.position_excess(&lo, &hi);
        let mut fine: f64 = 0.0;
        for i in 0..=20_000 {
            let st = s.at(end * i as f64 / 20_000.0);
            for j in 0..7 {
                fine = fine.max(st.q[j] - 1.0).max(-1.0 - st.q[j]);
            }
        }
        assert!((excess - fine.max(0.0)).abs() < 1e-6, "{excess} {fine}");
    }
}
