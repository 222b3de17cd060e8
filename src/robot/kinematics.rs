//! Forward kinematics of the chain: every frame's pose, the TCP pose and its geometric
//! Jacobian, allocation-free.

use nalgebra::{Cholesky, Isometry3, Matrix6, SMatrix, U6, UnitQuaternion, Vector3, Vector6};

use super::{Jacobian, Joints, MAX_DOF, MAX_FRAMES, Robot};

impl Robot {
    /// Number of frames (the base and one per segment).
    pub fn frame_count(&self) -> usize {
        self.segments.len() + 1
    }

    /// World (base) pose of every frame at joint positions `q`, into `out` (length
    /// [`Robot::frame_count`]). Allocation-free.
    pub fn frames(&self, q: &Joints, out: &mut [Isometry3<f64>]) {
        self.frames_to(q, out);
    }

    /// The first `out.len()` frames of [`Robot::frames`] (at most [`Robot::frame_count`]).
    ///
    /// Each frame is its parent's composed with the segment's origin and then its joint's
    /// rotation; the two rotations are composed as one (`Segment::turned`), which leaves one
    /// quaternion product and one rotated vector per segment.
    pub fn frames_to(&self, q: &Joints, out: &mut [Isometry3<f64>]) {
        out[0] = Isometry3::identity();
        let n = out.len().saturating_sub(1).min(self.segments.len());
        for (k, s) in self.segments.iter().enumerate().take(n) {
            let parent = out[k];
            let local = match s.axis {
                Some((_, j)) => {
                    let (sin, cos) = (0.5 * q[j]).sin_cos();
                    UnitQuaternion::new_unchecked(
                        s.origin.rotation.quaternion() * cos + s.turned * sin,
                    )
                }
                None => s.origin.rotation,
            };
            out[k + 1] = Isometry3::from_parts(
                (parent.translation.vector + parent.rotation * s.origin.translation.vector).into(),
                parent.rotation * local,
            );
        }
    }

    /// World pose of link `link` (index into `links`).
    pub fn link_pose(&self, q: &Joints, link: usize) -> Isometry3<f64> {
        let mut frames = [Isometry3::identity(); MAX_FRAMES];
        self.frames(q, &mut frames[..self.frame_count()]);
        frames[self.links[link].frame]
    }

    /// The TCP pose.
    pub fn tcp_pose(&self, q: &Joints) -> Isometry3<f64> {
        self.link_pose(q, self.tcp_link)
    }

    /// The TCP pose and the geometric Jacobian at it (rows: linear velocity, then angular;
    /// columns: joints in chain order). Allocation-free.
    /// Columns past the joint count are zero ([`Jacobian`]).
    pub fn jacobian(&self, q: &Joints) -> (Isometry3<f64>, Jacobian) {
        let mut frames = [Isometry3::identity(); MAX_FRAMES];
        // Only the frames up to the TCP's matter (side branches come after it or not at all).
        self.frames_to(q, &mut frames[..=self.tcp_frame]);
        let tcp = frames[self.tcp_frame];
        let p = tcp.translation.vector;
        let mut jac = Jacobian::zeros();
        for (k, s) in self.segments.iter().enumerate().take(self.tcp_frame) {
            if let Some((axis, j)) = s.axis {
                let frame = frames[k + 1];
                let z = frame.rotation * axis.into_inner();
                let o = frame.translation.vector;
                let v = z.cross(&(p - o));
                jac.fixed_view_mut::<3, 1>(0, j).copy_from(&v);
                jac.fixed_view_mut::<3, 1>(3, j).copy_from(&z);
            }
        }
        (tcp, jac)
    }

    /// The movable joints that move the last of `frames` (a prefix of [`Robot::frames`]):
    /// for each, the frame its axis turns in (its segment's child frame), the axis in that
    /// frame, and the joint's index.
    pub fn joint_axes<'a>(
        &'a self,
        frames: &[Isometry3<f64>],
    ) -> impl Iterator<Item = (usize, Vector3<f64>, usize)> + 'a {
        let last = frames.len().saturating_sub(1);
        self.segments
            .iter()
            .take(last)
            .enumerate()
            .filter_map(|(k, s)| s.axis.map(|(axis, j)| (k + 1, axis.into_inner(), j)))
    }

    /// The frame index of the last movable joint's child link.
    pub fn last_joint_frame(&self) -> usize {
        self.segments
            .iter()
            .rposition(|s| s.axis.is_some())
            .map_or(0, |k| k + 1)
    }

    /// The last movable joint's axis in the base frame, for frames computed by
    /// [`Robot::frames`].
    pub fn last_joint_axis_world(&self, frames: &[Isometry3<f64>]) -> Vector3<f64> {
        let k = self.last_joint_frame();
        match k.checked_sub(1).and_then(|i| self.segments[i].axis) {
            Some((axis, _)) => frames[k].rotation * axis.into_inner(),
            None => Vector3::z(),
        }
    }
}

/// The joint rates that give a TCP twist (linear, then angular velocity): the least-norm
/// solution `q̇ = Jᵀ (J Jᵀ)⁻¹ ẋ` — for six joints `J⁻¹ ẋ`; for a seventh, the rates with no
/// self-motion, the smallest that make the twist. Built once per configuration, solved per
/// twist; allocation-free.
pub struct JointRates {
    jt: SMatrix<f64, MAX_DOF, 6>,
    jjt: Cholesky<f64, U6>,
    dof: usize,
}

impl JointRates {
    /// `None` at a singularity (`J Jᵀ` not positive definite).
    pub fn new(jac: &Jacobian, dof: usize) -> Option<Self> {
        let jjt: Matrix6<f64> = jac * jac.transpose();
        Some(Self {
            jt: jac.transpose(),
            jjt: jjt.cholesky()?,
            dof,
        })
    }

    /// The rates for `twist`.
    pub fn solve(&self, twist: &Vector6<f64>) -> Joints {
        let qd = self.jt * self.jjt.solve(twist);
        Joints::from_fn(self.dof, |j| qd[j])
    }
}
