//! Joint-space values of a 6- or 7-joint arm, allocation-free: [`Joints`] holds up to
//! [`MAX_DOF`] values inline with the robot's joint count, and dereferences to a slice of
//! exactly that many — so `q.len()`, `q.iter()` and `q[j]` see the robot's joints only, and an
//! index past them panics instead of reading a padding value.
//!
//! Why not `[f64; N]` with a const generic: every planner, the session and the service would
//! carry `N`, and a loaded robot's count is only known at run time. Why not `Vec<f64>`: the
//! hot loops (IK iterations, the window's candidates, the continuous checks) copy joint
//! vectors by the million and must not allocate. Seven inline values cost a 6-joint arm one
//! unused slot (64 bytes instead of 48 per vector).

use std::fmt;
use std::ops::{Deref, DerefMut};

use nalgebra::SMatrix;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// The most movable joints armplan plans for.
pub const MAX_DOF: usize = 7;
/// The fewest: a TCP pose has six degrees of freedom.
pub const MIN_DOF: usize = 6;

/// The TCP's geometric Jacobian: rows are linear then angular velocity, one column per joint
/// in chain order; columns past the robot's joint count are zero (so `J Jᵀ` and the damped
/// least-squares step are the same for a 6-joint arm as with a 6×6 matrix).
pub type Jacobian = SMatrix<f64, 6, MAX_DOF>;

/// Joint positions, velocities or accelerations (rad, rad/s, rad/s²: the name of the variable
/// says which), one per movable joint in chain order.
#[derive(Clone, Copy)]
pub struct Joints {
    values: [f64; MAX_DOF],
    len: u8,
}

impl Joints {
    /// `n` zeros. Panics if `n > MAX_DOF` (a robot never has more; loading refuses them).
    pub fn zeros(n: usize) -> Self {
        Self::splat(n, 0.0)
    }

    /// `n` copies of `v`.
    pub fn splat(n: usize, v: f64) -> Self {
        assert!(n <= MAX_DOF, "{n} joints; at most {MAX_DOF}");
        let mut values = [0.0; MAX_DOF];
        values[..n].fill(v);
        Self {
            values,
            len: n as u8,
        }
    }

    /// `f(0), …, f(n − 1)`.
    pub fn from_fn(n: usize, mut f: impl FnMut(usize) -> f64) -> Self {
        let mut q = Self::zeros(n);
        for (j, v) in q.iter_mut().enumerate() {
            *v = f(j);
        }
        q
    }

    /// The values of `s`, or `None` when it has more than [`MAX_DOF`].
    pub fn from_slice(s: &[f64]) -> Option<Self> {
        (s.len() <= MAX_DOF).then(|| Self::from_fn(s.len(), |j| s[j]))
    }

    /// `f` applied to each value.
    pub fn map(&self, mut f: impl FnMut(f64) -> f64) -> Self {
        Self::from_fn(self.len(), |j| f(self[j]))
    }

    /// `f(j, self[j])` for each joint.
    pub fn map_indexed(&self, mut f: impl FnMut(usize, f64) -> f64) -> Self {
        Self::from_fn(self.len(), |j| f(j, self[j]))
    }

    /// `f(self[j], other[j])` for each joint (`other` must have as many).
    pub fn zip_map(&self, other: &Joints, mut f: impl FnMut(f64, f64) -> f64) -> Self {
        debug_assert_eq!(self.len(), other.len());
        Self::from_fn(self.len(), |j| f(self[j], other[j]))
    }

    /// All [`MAX_DOF`] slots, zeros past the joint count (for the fixed-size matrix algebra).
    pub fn padded(&self) -> &[f64; MAX_DOF] {
        &self.values
    }

    /// `Σ_j self_j · other_j`: with joint travels and lever arms (m/rad), how far the motion
    /// moves a point ([`crate::robot::Robot::link_sweep_m`]) or changes a pair's distance
    /// ([`crate::robot::Robot::pair_sweep_m`]).
    pub fn dot(&self, other: &Joints) -> f64 {
        self.iter().zip(other.iter()).map(|(a, b)| a * b).sum()
    }

    /// The largest absolute value (0 for none).
    pub fn max_abs(&self) -> f64 {
        self.iter().fold(0.0, |m, v| m.max(v.abs()))
    }
}

/// The joint that changes most between `a` and `b`, and by how much.
pub fn largest_step(a: &Joints, b: &Joints) -> (usize, f64) {
    (0..a.len())
        .map(|j| (j, (a[j] - b[j]).abs()))
        .fold((0, 0.0), |m, x| if x.1 > m.1 { x } else { m })
}

impl Deref for Joints {
    type Target = [f64];
    fn deref(&self) -> &[f64] {
        &self.values[..self.len as usize]
    }
}

impl DerefMut for Joints {
    fn deref_mut(&mut self) -> &mut [f64] {
        &mut self.values[..self.len as usize]
    }
}

impl<const N: usize> From<[f64; N]> for Joints {
    /// Panics if `N > MAX_DOF`.
    fn from(a: [f64; N]) -> Self {
        Self::from_fn(N, |j| a[j])
    }
}

impl<'a> IntoIterator for &'a Joints {
    type Item = &'a f64;
    type IntoIter = std::slice::Iter<'a, f64>;
    fn into_iter(self) -> Self::IntoIter {
        self.iter()
    }
}

impl PartialEq for Joints {
    fn eq(&self, other: &Self) -> bool {
        **self == **other
    }
}

impl fmt::Debug for Joints {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

impl Serialize for Joints {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        (**self).serialize(s)
    }
}

impl<'de> Deserialize<'de> for Joints {
    /// A JSON array of at most [`MAX_DOF`] numbers; whether it has the robot's count is the
    /// caller's check (it knows the robot and the field's pointer).
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = Vec::<f64>::deserialize(d)?;
        Joints::from_slice(&v).ok_or_else(|| {
            serde::de::Error::custom(format!(
                "{} joint values; armplan plans for at most {MAX_DOF} joints",
                v.len()
            ))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joints_see_only_the_robots_count() {
        let q = Joints::from([0.1, 0.2, 0.3, 0.4, 0.5, 0.6]);
        assert_eq!(q.len(), 6);
        assert_eq!(q.padded()[6], 0.0);
        assert_eq!(q.iter().sum::<f64>(), 2.1);
        let r = q.zip_map(&q.map(|v| -v), |a, b| a + b);
        assert_eq!(r, Joints::zeros(6));
        assert_ne!(Joints::zeros(6), Joints::zeros(7));
        assert!(std::panic::catch_unwind(|| q[6]).is_err());
        assert!(Joints::from_slice(&[0.0; 8]).is_none());
        let json = serde_json::to_string(&Joints::splat(7, 1.0)).expect("serialises");
        assert_eq!(json, "[1.0,1.0,1.0,1.0,1.0,1.0,1.0]");
        let back: Joints = serde_json::from_str(&json).expect("parses");
        assert_eq!(back.len(), 7);
        let err = serde_json::from_str::<Joints>("[1,2,3,4,5,6,7,8]").expect_err("too many");
        assert!(err.to_string().contains("at most 7"), "{err}");
    }
}
