//! URDF origins: checked finite, and as rigid transforms.

use nalgebra::{Isometry3, Translation3, UnitQuaternion};

use super::MAX_COORDINATE_M;

/// Whether a URDF origin is finite and within [`MAX_COORDINATE_M`].
pub(super) fn finite_pose(p: &urdf_rs::Pose) -> bool {
    p.xyz
        .iter()
        .chain(p.rpy.iter())
        .all(|v| v.is_finite() && v.abs() <= MAX_COORDINATE_M)
}

pub(super) fn pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, pi, ya),
    )
}
