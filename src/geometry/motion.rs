//! How an obstacle's centre moves: a pure function of time.

use std::sync::Arc;

use nalgebra::{Point3, Vector3};

/// Motion of an obstacle's centre. Every variant is piecewise linear in time, which is what
/// makes [`super::Scene::swept_clearance`] exact.
#[derive(Debug, Clone, PartialEq)]
pub enum Motion {
    /// Never moves.
    Static { center: Point3<f64> },
    /// Back and forth along the segment `from`–`to` at a constant speed (a triangle wave), the
    /// motion of the paper's moving obstacles (§4.2, §5). `phase_m` is the distance already
    /// travelled at t = 0, measured from `from` towards `to` and back: with `phase_m = 0` the
    /// centre is at `from` at t = 0 and heading to `to`; with `phase_m = |to − from|` it is at
    /// `to` and heading back.
    Shuttle {
        from: Point3<f64>,
        to: Point3<f64>,
        speed_m_s: f64,
        phase_m: f64,
    },
    /// Straight line at constant velocity, through `start` at t = 0.
    ConstantVelocity {
        start: Point3<f64>,
        velocity_m_s: Vector3<f64>,
    },
    /// Through timed waypoints, straight between them: at `points[0]` until `times_s[0]`, at
    /// the last point after the last time (strictly increasing times, as many as points, at
    /// least one) — something that comes, stops in the way for a while and goes.
    Waypoints {
        times_s: Arc<[f64]>,
        points: Arc<[Point3<f64>]>,
    },
}

impl Motion {
    /// A shuttle centred on `center` that goes `amplitude_m` either way along `axis` (a unit
    /// vector), starting at `center` and heading to `+axis` — the paper's "back and forth
    /// vertically" about a listed centre (design §7).
    pub fn shuttle_about(
        center: Point3<f64>,
        axis: Vector3<f64>,
        amplitude_m: f64,
        speed_m_s: f64,
    ) -> Motion {
        Motion::Shuttle {
            from: center - axis * amplitude_m,
            to: center + axis * amplitude_m,
            speed_m_s,
            phase_m: amplitude_m,
        }
    }

    /// Centre at time `t_s` (any real time, negative included).
    pub fn center_at(&self, t_s: f64) -> Point3<f64> {
        match self {
            Motion::Static { center } => *center,
            Motion::ConstantVelocity {
                start,
                velocity_m_s,
            } => start + velocity_m_s * t_s,
            Motion::Shuttle {
                from,
                to,
                speed_m_s,
                phase_m,
            } => {
                let along = to - from;
                let len = along.norm();
                if len == 0.0 || *speed_m_s == 0.0 {
                    return shuttle_point(from, &along, len, *phase_m);
                }
                shuttle_point(from, &along, len, phase_m + speed_m_s * t_s)
            }
            Motion::Waypoints { times_s, points } => waypoint_at(times_s, points, t_s),
        }
    }

    /// The same motion displaced by `d`.
    pub fn shifted(&self, d: &Vector3<f64>) -> Motion {
        match self {
            Motion::Static { center } => Motion::Static { center: center + d },
            Motion::Shuttle {
                from,
                to,
                speed_m_s,
                phase_m,
            } => Motion::Shuttle {
                from: from + d,
                to: to + d,
                speed_m_s: *speed_m_s,
                phase_m: *phase_m,
            },
            Motion::ConstantVelocity {
                start,
                velocity_m_s,
            } => Motion::ConstantVelocity {
                start: start + d,
                velocity_m_s: *velocity_m_s,
            },
            Motion::Waypoints { times_s, points } => Motion::Waypoints {
                times_s: Arc::clone(times_s),
                points: points.iter().map(|p| p + d).collect(),
            },
        }
    }

    /// Largest speed of the centre (m/s): used to cull obstacles that cannot come near within
    /// a time horizon.
    pub fn max_speed_m_s(&self) -> f64 {
        match self {
            Motion::Static { .. } => 0.0,
            Motion::Shuttle { speed_m_s, .. } => speed_m_s.abs(),
            Motion::ConstantVelocity { velocity_m_s, .. } => velocity_m_s.norm(),
            Motion::Waypoints { times_s, points } => times_s
                .windows(2)
                .zip(points.windows(2))
                .map(|(t, p)| (p[1] - p[0]).norm() / (t[1] - t[0]))
                .fold(0.0, f64::max),
        }
    }

    /// Times strictly inside `(t_a_s, t_b_s)` at which the motion changes direction, in
    /// increasing order. Between consecutive breakpoints the centre moves linearly.
    pub fn breakpoints(&self, t_a_s: f64, t_b_s: f64) -> Breakpoints {
        match self {
            Motion::Shuttle {
                from,
                to,
                speed_m_s,
                phase_m,
            } if *speed_m_s > 0.0 && (to - from).norm() > 0.0 && t_b_s > t_a_s => {
                let len = (to - from).norm();
                // Turning points are where the distance travelled is a multiple of len.
                let first = ((phase_m + speed_m_s * t_a_s) / len).floor() + 1.0;
                Breakpoints {
                    next_k: first,
                    len_m: len,
                    phase_m: *phase_m,
                    speed_m_s: *speed_m_s,
                    end_s: t_b_s,
                    list: None,
                }
            }
            Motion::Waypoints { times_s, .. } if t_b_s > t_a_s => Breakpoints {
                list: Some((
                    Arc::clone(times_s),
                    times_s.partition_point(|t| *t <= t_a_s),
                )),
                end_s: t_b_s,
                ..Breakpoints::EMPTY
            },
            _ => Breakpoints::EMPTY,
        }
    }
}

/// The centre of a [`Motion::Waypoints`] at `t_s`.
fn waypoint_at(times_s: &[f64], points: &[Point3<f64>], t_s: f64) -> Point3<f64> {
    let k = times_s.partition_point(|t| *t <= t_s);
    match (k, points.get(k)) {
        (0, _) => points.first().copied().unwrap_or_else(Point3::origin),
        (_, None) => points.last().copied().unwrap_or_else(Point3::origin),
        (k, Some(next)) => {
            let (t0, t1) = (times_s[k - 1], times_s[k]);
            let s = (t_s - t0) / (t1 - t0);
            points[k - 1] + (next - points[k - 1]) * s
        }
    }
}

/// Iterator over the turning times of a [`Motion::Shuttle`] or the waypoint times of a
/// [`Motion::Waypoints`] within an interval.
#[derive(Debug, Clone)]
pub struct Breakpoints {
    next_k: f64,
    len_m: f64,
    phase_m: f64,
    speed_m_s: f64,
    end_s: f64,
    /// Waypoint times and the index of the next one.
    list: Option<(Arc<[f64]>, usize)>,
}

impl Breakpoints {
    const EMPTY: Breakpoints = Breakpoints {
        next_k: 0.0,
        len_m: 1.0,
        phase_m: 0.0,
        speed_m_s: 1.0,
        end_s: f64::NEG_INFINITY,
        list: None,
    };

    /// Number of turning times left, without walking them.
    pub fn count_remaining(&self) -> f64 {
        if let Some((times, next)) = &self.list {
            return times[(*next).min(times.len())..]
                .iter()
                .take_while(|t| **t < self.end_s)
                .count() as f64;
        }
        let last = ((self.phase_m + self.speed_m_s * self.end_s) / self.len_m).ceil() - 1.0;
        (last - self.next_k + 1.0).max(0.0)
    }
}

impl Iterator for Breakpoints {
    type Item = f64;

    fn next(&mut self) -> Option<f64> {
        if let Some((times, next)) = &mut self.list {
            let t = times.get(*next).copied().filter(|t| *t < self.end_s)?;
            *next += 1;
            return Some(t);
        }
        let t = (self.next_k * self.len_m - self.phase_m) / self.speed_m_s;
        if t < self.end_s {
            self.next_k += 1.0;
            Some(t)
        } else {
            None
        }
    }
}

/// Point on the shuttle after travelling `travelled_m` (folded into one period of `2 len`).
fn shuttle_point(
    from: &Point3<f64>,
    along: &Vector3<f64>,
    len: f64,
    travelled_m: f64,
) -> Point3<f64> {
    if len == 0.0 {
        return *from;
    }
    // Fold into one period with floor rather than `rem_euclid` (fmod is several times slower
    // and this runs for every obstacle at every predicted time).
    let period = 2.0 * len;
    let d = (travelled_m - (travelled_m / period).floor() * period).clamp(0.0, period);
    let s = if d <= len { d } else { 2.0 * len - d };
    from + along * (s / len)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn waypoints_hold_at_their_ends_move_straight_between_and_turn_at_each() {
        let m = Motion::Waypoints {
            times_s: Arc::from([1.0, 2.0, 4.0]),
            points: Arc::from([
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 0.0),
            ]),
        };
        assert_eq!(m.center_at(-5.0), Point3::new(0.0, 0.0, 0.0));
        assert_eq!(m.center_at(1.5), Point3::new(0.5, 0.0, 0.0));
        assert_eq!(m.center_at(3.0), Point3::new(1.0, 0.0, 0.0));
        assert_eq!(m.center_at(9.0), Point3::new(1.0, 0.0, 0.0));
        assert_eq!(m.max_speed_m_s(), 1.0);
        let turns: Vec<f64> = m.breakpoints(0.5, 3.0).collect();
        assert_eq!(turns, vec![1.0, 2.0]);
        assert_eq!(m.breakpoints(0.5, 3.0).count_remaining(), 2.0);
        assert_eq!(m.breakpoints(2.0, 5.0).collect::<Vec<_>>(), vec![4.0]);
    }

    fn vertical() -> Motion {
        Motion::shuttle_about(
            Point3::new(2.0, 4.0, 3.0),
            Vector3::new(0.0, 0.0, 1.0),
            2.0,
            1.0,
        )
    }

    #[test]
    fn shuttle_about_starts_at_the_centre_heading_along_the_axis() {
        let m = vertical();
        let z = |t: f64| m.center_at(t).z;
        assert!((z(0.0) - 3.0).abs() < 1e-12);
        assert!((z(1.0) - 4.0).abs() < 1e-12);
        assert!((z(2.0) - 5.0).abs() < 1e-12, "turns at the top");
        assert!((z(4.0) - 3.0).abs() < 1e-12);
        assert!((z(6.0) - 1.0).abs() < 1e-12, "turns at the bottom");
        assert!((z(8.0) - 3.0).abs() < 1e-12, "period is 8 s");
        assert!((z(-1.0) - 2.0).abs() < 1e-12, "defined before t = 0");
    }

    #[test]
    fn breakpoints_are_the_turning_times() {
        let m = vertical();
        let b: Vec<f64> = m.breakpoints(0.0, 11.0).collect();
        assert_eq!(b.len(), 3);
        for (got, want) in b.iter().zip([2.0, 6.0, 10.0]) {
            assert!((got - want).abs() < 1e-12, "{b:?}");
        }
        assert_eq!(m.breakpoints(0.0, 11.0).count_remaining(), 3.0);
        assert_eq!(m.breakpoints(2.5, 5.5).count(), 0);
        let fixed = Motion::Static {
            center: Point3::origin(),
        };
        assert_eq!(fixed.breakpoints(0.0, 100.0).count(), 0);
    }

    #[test]
    fn constant_velocity_is_linear() {
        let m = Motion::ConstantVelocity {
            start: Point3::new(1.0, 2.0, 3.0),
            velocity_m_s: Vector3::new(0.5, 0.0, -1.0),
        };
        assert_eq!(m.center_at(2.0), Point3::new(2.0, 2.0, 1.0));
        assert_eq!(m.max_speed_m_s(), Vector3::new(0.5, 0.0, -1.0).norm());
    }
}
