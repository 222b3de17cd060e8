//! Global guidance (§3.3.3, eq. 17; design §5): the SDS key nodes become the local planner's
//! targets in order. The heading terms of eq. 17 point at the current target
//! (`Gheading_yaw`, `Gheading_pitch`) and `DistGoal` is measured to it.
//!
//! A sub-goal is left for the next one when the agent is within the sub-goal tolerance of it,
//! or when it has passed it (its position projected on the next segment lies beyond the
//! sub-goal). The final goal is reached only within the goal tolerance.

use nalgebra::Point3;

/// The ordered targets of a run and which one is current.
#[derive(Debug, Clone, PartialEq)]
pub struct Targets {
    points: Vec<Point3<f64>>,
    current: usize,
    /// Distance from where the agent was when the current target became current (`d_ref` of
    /// `DistGoal`, design §4).
    reference_m: f64,
}

impl Targets {
    /// Targets `points` (the final goal last; must not be empty) for an agent at `from`.
    pub fn new(points: Vec<Point3<f64>>, from: &Point3<f64>) -> Self {
        let reference_m = points.first().map_or(0.0, |t| (t - from).norm());
        Self {
            points,
            current: 0,
            reference_m,
        }
    }

    pub fn current(&self) -> Point3<f64> {
        self.points[self.current]
    }

    pub fn index(&self) -> usize {
        self.current
    }

    pub fn is_final(&self) -> bool {
        self.current + 1 >= self.points.len()
    }

    pub fn points(&self) -> &[Point3<f64>] {
        &self.points
    }

    /// `DistGoal` (design §4): distance to the current target over `d_ref`, capped at 1.
    pub fn dist_goal(&self, at: &Point3<f64>) -> f64 {
        let d = (self.current() - at).norm();
        if self.reference_m > 0.0 {
            (d / self.reference_m).min(1.0)
        } else {
            0.0
        }
    }

    /// The point `lookahead_m` ahead of `at` along the polyline from `at` through the current
    /// target and the ones after it (the last target when the polyline is shorter): what
    /// [`super::params::Aim::Lookahead`] heads for.
    pub fn ahead(&self, at: &Point3<f64>, lookahead_m: f64) -> Point3<f64> {
        let mut from = *at;
        let mut left = lookahead_m;
        for p in &self.points[self.current..] {
            let d = (p - from).norm();
            if d >= left && d > 0.0 {
                return from + (p - from) * (left / d);
            }
            left -= d;
            from = *p;
        }
        from
    }

    /// Moves on past every sub-goal that `at` has reached (within `tolerance_m`) or passed.
    pub fn advance(&mut self, at: &Point3<f64>, tolerance_m: f64) {
        while !self.is_final() {
            let here = self.points[self.current];
            let next = self.points[self.current + 1];
            let reached = (here - at).norm() <= tolerance_m;
            let passed = (at - here).dot(&(next - here)) > 0.0;
            if !(reached || passed) {
                break;
            }
            self.current += 1;
            self.reference_m = (self.points[self.current] - at).norm();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sub_goals_switch_when_reached_or_passed() {
        let pts = vec![
            Point3::new(2.0, 0.0, 0.0),
            Point3::new(2.0, 2.0, 0.0),
            Point3::new(4.0, 2.0, 0.0),
        ];
        let mut t = Targets::new(pts, &Point3::origin());
        assert_eq!(t.dist_goal(&Point3::origin()), 1.0);
        t.advance(&Point3::new(1.0, 0.0, 0.0), 0.5);
        assert_eq!(t.index(), 0, "neither reached nor passed");
        assert!((t.dist_goal(&Point3::new(1.0, 0.0, 0.0)) - 0.5).abs() < 1e-12);
        t.advance(&Point3::new(1.8, 0.1, 0.0), 0.5);
        assert_eq!(t.index(), 1, "within tolerance");
        t.advance(&Point3::new(2.5, 2.1, 0.0), 0.1);
        assert_eq!(t.index(), 2, "passed: beyond it along the next segment");
        assert!(t.is_final());
        t.advance(&Point3::new(9.0, 9.0, 0.0), 100.0);
        assert_eq!(t.index(), 2, "the final goal is never skipped");
    }

    #[test]
    fn the_point_ahead_follows_the_remaining_targets_and_stops_at_the_last() {
        let pts = vec![
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(1.0, 2.0, 0.0),
            Point3::new(3.0, 2.0, 0.0),
        ];
        let t = Targets::new(pts, &Point3::origin());
        let at = Point3::origin();
        assert!((t.ahead(&at, 0.5) - Point3::new(0.5, 0.0, 0.0)).norm() < 1e-12);
        // Round the first corner: 1 to it, 1.5 up the next leg.
        assert!((t.ahead(&at, 2.5) - Point3::new(1.0, 1.5, 0.0)).norm() < 1e-12);
        assert_eq!(t.ahead(&at, 100.0), Point3::new(3.0, 2.0, 0.0));
        // At a target, on along the next leg.
        assert!(
            (t.ahead(&Point3::new(1.0, 0.0, 0.0), 1.0) - Point3::new(1.0, 1.0, 0.0)).norm() < 1e-12
        );
    }
}
