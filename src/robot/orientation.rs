//! The tool's orientation along a TCP motion: held at the start's, or turned from the start's
//! to the goal's (a pose goal whose orientation differs from the start configuration's, or a
//! joint-space goal planned by a TCP planner).
//!
//! Ours (the paper plans a point; an arm's tool has an orientation too): the turn is the
//! shortest rotation from the start's orientation to the goal's, taken at a constant rate
//! about one axis (a slerp). Along a planned path the fraction turned is the fraction of the
//! path's length travelled ([`ToolOrientation::path_fractions`]), so the orientation changes
//! monotonically and in step with the motion, as MoveIt's Cartesian interpolation does. Where
//! a planner has only a position — the body behind the tip that SDS and the dynamic window
//! place at candidate positions ([`crate::motion::body`]) — the fraction is the position's
//! share of the way, `|p − start| / (|p − start| + |goal − p|)` ([`ToolOrientation::at`]):
//! 0 at the start, 1 at the goal, and the arc-length fraction on the straight line between
//! them. Both are planning choices; the arm the trajectory drives is checked as it is posed.

use nalgebra::{Point3, Unit, UnitQuaternion, Vector3};

/// Below this angle (rad) two orientations are the same: the tool is held, not turned (a
/// hundredth of the IK's own orientation tolerance).
pub const SAME_ORIENTATION_RAD: f64 = 1e-7;

/// The tool's orientation along a motion from `start_m` to `goal_m` (TCP positions, m, base
/// frame): `start` there, turning to the goal's about one axis (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToolOrientation {
    /// The orientation at the start.
    pub start: UnitQuaternion<f64>,
    /// The turn to the goal's orientation (axis in the start's tool frame, angle in (0, π]);
    /// `None`: held.
    turn: Option<(Unit<Vector3<f64>>, f64)>,
    start_m: Point3<f64>,
    goal_m: Point3<f64>,
}

impl ToolOrientation {
    /// The tool held at `orientation` all the way.
    pub fn kept(orientation: UnitQuaternion<f64>) -> Self {
        Self {
            start: orientation,
            turn: None,
            start_m: Point3::origin(),
            goal_m: Point3::origin(),
        }
    }

    /// The tool at `start` at the TCP position `start_m`, turned to `goal` by `goal_m`.
    pub fn turning(
        start: UnitQuaternion<f64>,
        goal: UnitQuaternion<f64>,
        start_m: Point3<f64>,
        goal_m: Point3<f64>,
    ) -> Self {
        // The shortest turn: the rotation taking the start to the goal, its angle in [0, π]
        // (`axis_angle` is `None` for no turn; at exactly π either axis sign is a shortest).
        let turn = (start.inverse() * goal)
            .axis_angle()
            .filter(|(_, angle)| *angle > SAME_ORIENTATION_RAD);
        Self {
            start,
            turn,
            start_m,
            goal_m,
        }
    }

    /// Whether the tool turns at all.
    pub fn turns(&self) -> bool {
        self.turn.is_some()
    }

    /// The angle turned from the start's orientation to the goal's (rad, 0 when held).
    pub fn turn_rad(&self) -> f64 {
        self.turn.map_or(0.0, |(_, angle)| angle)
    }

    /// The orientation at the goal.
    pub fn goal(&self) -> UnitQuaternion<f64> {
        self.at_fraction(1.0)
    }

    /// The orientation once `fraction` (clamped to [0, 1]) of the turn is made.
    pub fn at_fraction(&self, fraction: f64) -> UnitQuaternion<f64> {
        match self.turn {
            None => self.start,
            Some((axis, angle)) => {
                // NaN (a degenerate fraction) is the start's.
                let f = if fraction.is_nan() {
                    0.0
                } else {
                    fraction.clamp(0.0, 1.0)
                };
                self.start * UnitQuaternion::from_axis_angle(&axis, angle * f)
            }
        }
    }

    /// The orientation at a TCP position `p` (m): the fraction of the turn is `p`'s share of
    /// the way from the start to the goal (module docs).
    pub fn at(&self, p: &Point3<f64>) -> UnitQuaternion<f64> {
        if self.turn.is_none() {
            return self.start;
        }
        let (from, to) = ((p - self.start_m).norm(), (self.goal_m - p).norm());
        let fraction = if from + to > 0.0 {
            from / (from + to)
        } else {
            // Start and goal at one position: the tool turns in place, the goal's there.
            1.0
        };
        self.at_fraction(fraction)
    }

    /// The fraction of the turn made at each point of `path` (TCP positions): the share of
    /// the path's length travelled to it — by index where the path has no length (a turn in
    /// place). 0 at the first point, 1 at the last.
    pub fn path_fractions(path: &[Point3<f64>]) -> Vec<f64> {
        let mut out = Vec::with_capacity(path.len());
        let mut travelled = 0.0;
        for (i, p) in path.iter().enumerate() {
            if i > 0 {
                travelled += (p - path[i - 1]).norm();
            }
            out.push(travelled);
        }
        let last = path.len().saturating_sub(1).max(1) as f64;
        if travelled > 0.0 && travelled.is_finite() {
            out.iter_mut().for_each(|s| *s /= travelled);
        } else {
            out.iter_mut()
                .enumerate()
                .for_each(|(i, s)| *s = i as f64 / last);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn q(roll: f64, pitch: f64, yaw: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_euler_angles(roll, pitch, yaw)
    }

    #[test]
    fn a_turn_goes_from_the_start_to_the_goal_at_a_constant_rate_about_one_axis() {
        let (a, b) = (q(0.3, -0.2, 1.0), q(-1.2, 0.4, 2.5));
        let (pa, pb) = (Point3::new(0.1, 0.2, 0.3), Point3::new(0.4, -0.1, 0.5));
        let o = ToolOrientation::turning(a, b, pa, pb);
        assert!(o.turns());
        assert!(o.at_fraction(0.0).angle_to(&a) < 1e-12);
        assert!(o.goal().angle_to(&b) < 1e-12);
        assert!((o.turn_rad() - a.angle_to(&b)).abs() < 1e-12);
        // Equal steps of the fraction are equal turns, and the angles add up: one axis.
        for k in 1..=10 {
            let f = k as f64 / 10.0;
            assert!((o.at_fraction(f).angle_to(&a) - f * o.turn_rad()).abs() < 1e-9);
            assert!((o.at_fraction(f).angle_to(&b) - (1.0 - f) * o.turn_rad()).abs() < 1e-9);
        }
        // Out of range and NaN fractions stay at the ends.
        assert!(o.at_fraction(2.0).angle_to(&b) < 1e-12);
        assert!(o.at_fraction(-1.0).angle_to(&a) < 1e-12);
        assert!(o.at_fraction(f64::NAN).angle_to(&a) < 1e-12);
        // By position: the ends, and the midpoint of the straight line half way.
        assert!(o.at(&pa).angle_to(&a) < 1e-12);
        assert!(o.at(&pb).angle_to(&b) < 1e-12);
        let mid = Point3::from((pa.coords + pb.coords) / 2.0);
        assert!((o.at(&mid).angle_to(&a) - o.turn_rad() / 2.0).abs() < 1e-9);
    }

    #[test]
    fn a_half_turn_and_no_turn_are_well_defined() {
        let a = q(0.0, 0.0, 0.0);
        // Exactly π about z: either way is a shortest turn; it must not panic or stall.
        let b = q(0.0, 0.0, std::f64::consts::PI);
        let o = ToolOrientation::turning(a, b, Point3::origin(), Point3::new(1.0, 0.0, 0.0));
        assert!((o.turn_rad() - std::f64::consts::PI).abs() < 1e-9);
        assert!((o.at_fraction(0.5).angle_to(&a) - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
        assert!(o.goal().angle_to(&b) < 1e-9);
        // The same orientation (or its negated quaternion): held.
        let held = ToolOrientation::turning(
            a,
            UnitQuaternion::new_unchecked(-a.into_inner()),
            Point3::origin(),
            Point3::new(1.0, 0.0, 0.0),
        );
        assert!(!held.turns());
        assert_eq!(held.at(&Point3::new(0.5, 0.0, 0.0)), a);
        // A turn in place: the goal's orientation at the (one) position.
        let c = q(0.5, 0.0, 0.0);
        let in_place = ToolOrientation::turning(a, c, Point3::origin(), Point3::origin());
        assert!(in_place.at(&Point3::origin()).angle_to(&c) < 1e-12);
    }

    #[test]
    fn path_fractions_follow_the_length_travelled() {
        let path = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(1.0, 3.0, 0.0),
        ];
        let f = ToolOrientation::path_fractions(&path);
        assert_eq!(f.len(), 3);
        assert!((f[0]).abs() < 1e-12 && (f[1] - 0.25).abs() < 1e-12 && (f[2] - 1.0).abs() < 1e-12);
        // No length: by index.
        let still = [Point3::origin(); 3];
        assert_eq!(ToolOrientation::path_fractions(&still), vec![0.0, 0.5, 1.0]);
        assert_eq!(ToolOrientation::path_fractions(&still[..1]), vec![0.0]);
        assert!(ToolOrientation::path_fractions(&[]).is_empty());
    }
}
