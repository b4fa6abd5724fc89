//! Rotation helpers on SO(3): the log map, skew matrices, URDF poses.
//!
//! nalgebra's `UnitQuaternion::scaled_axis` goes through `acos` of the scalar part, which loses
//! half of the digits below 1e-7 rad; the IK compares orientations to 1e-9 rad, so the log map
//! here uses `atan2` instead.

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

/// Rotation vector (axis × angle, angle in (−π, π\]) of `r` \[rad\]: the log map of SO(3).
pub fn log_so3(r: &UnitQuaternion<f64>) -> Vector3<f64> {
    let q = r.quaternion();
    // q and −q are the same rotation: take the one with w ≥ 0 so that the angle is ≤ π.
    let (v, w) = if q.w < 0.0 { (-q.vector(), -q.w) } else { (q.vector().into_owned(), q.w) };
    let s = v.norm();
    if s < 1e-12 {
        // angle / sin(angle/2) → 2/w as the angle → 0.
        v * (2.0 / w)
    } else {
        v * (2.0 * s.atan2(w) / s)
    }
}

/// The rotation exp(λ · log(r)): `r` scaled to the fraction `lambda` of its angle.
pub fn scale_rotation(r: &UnitQuaternion<f64>, lambda: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(log_so3(r) * lambda)
}

/// The matrix \[v\]× with \[v\]× w = v × w.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// A URDF `<origin xyz rpy>`: R = Rz(yaw)·Ry(pitch)·Rx(roll), then the translation.
pub fn urdf_pose(pose: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = pose.xyz.0;
    let [roll, pitch, yaw] = pose.rpy.0;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(roll, pitch, yaw),
    )
}

/// Quaternion `[x, y, z, w]` (the wire order of `wpg_common::msgs`).
pub fn quat_to_xyzw(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.i, q.j, q.k, q.w]
}

/// `[x, y, z, w]` to a quaternion, normalised; `None` unless finite with norm within 1e-6 of 1.
pub fn quat_from_xyzw(q: &[f64; 4]) -> Option<UnitQuaternion<f64>> {
    let quat = nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]);
    let n = quat.norm();
    (n.is_finite() && (n - 1.0).abs() <= 1e-6).then(|| UnitQuaternion::new_normalize(quat))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_inverts_exp_at_small_and_large_angles() {
        for &angle in &[0.0, 1e-10, 1e-7, 1e-3, 0.5, 3.0, std::f64::consts::PI - 1e-9] {
            let axis = Vector3::new(0.3, -0.5, 0.8).normalize();
            let r = UnitQuaternion::from_scaled_axis(axis * angle);
            let back = log_so3(&r);
            assert!((back - axis * angle).norm() <= 1e-15 + 1e-13 * angle, "angle {angle}");
        }
    }

    #[test]
    fn rpy_follows_urdf_convention() {
        let pose = urdf_rs::Pose {
            xyz: urdf_rs::Vec3([1.0, 2.0, 3.0]),
            rpy: urdf_rs::Vec3([0.1, 0.2, 0.3]),
        };
        let t = urdf_pose(&pose);
        let expected = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.2)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.1);
        assert!(t.rotation.angle_to(&expected) < 1e-14);
        assert_eq!(t.translation.vector, Vector3::new(1.0, 2.0, 3.0));
    }

    #[test]
    fn quaternions_must_be_unit() {
        assert!(quat_from_xyzw(&[0.0, 0.0, 0.0, 1.0]).is_some());
        assert!(quat_from_xyzw(&[0.0, 0.0, 0.0, 0.5]).is_none());
        assert!(quat_from_xyzw(&[f64::NAN, 0.0, 0.0, 1.0]).is_none());
    }
}
