//! Planar geometry on the ground plane (world x forward, y left, yaw counter-clockwise).

use nalgebra::{UnitQuaternion, Vector2};

/// Unit vector along heading `psi` [rad]: the path frame's x axis.
pub fn tangent(psi: f64) -> Vector2<f64> {
    Vector2::new(psi.cos(), psi.sin())
}

/// Left normal of heading `psi` [rad]: the path frame's y axis (the lateral direction).
pub fn left_normal(psi: f64) -> Vector2<f64> {
    Vector2::new(-psi.sin(), psi.cos())
}

/// Rotate `v` by `angle` [rad] counter-clockwise.
pub fn rotate(v: Vector2<f64>, angle: f64) -> Vector2<f64> {
    let (s, c) = angle.sin_cos();
    Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

/// Express world vector `v` in the frame of heading `psi`: (along, left).
pub fn to_heading_frame(v: Vector2<f64>, psi: f64) -> Vector2<f64> {
    rotate(v, -psi)
}

/// Wrap an angle to (−π, π] [rad].
pub fn wrap_angle(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI { w - std::f64::consts::TAU } else { w }
}

/// Quaternion `[x, y, z, w]` of a rotation by `yaw` [rad] about z.
pub fn yaw_quaternion(yaw: f64) -> [f64; 4] {
    let (s, c) = (0.5 * yaw).sin_cos();
    [0.0, 0.0, s, c]
}

/// Quaternion `[x, y, z, w]` of `q`.
pub fn quat_xyzw(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.i, q.j, q.k, q.w]
}

/// Minimum-jerk blend s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ and its first two derivatives in τ; zero
/// velocity and acceleration at τ = 0 and τ = 1. τ is clamped to [0, 1].
pub fn min_jerk(tau: f64) -> (f64, f64, f64) {
    let t = tau.clamp(0.0, 1.0);
    let t2 = t * t;
    let s = t2 * t * (10.0 - 15.0 * t + 6.0 * t2);
    let ds = 30.0 * t2 * (1.0 - t) * (1.0 - t);
    let dds = 60.0 * t * (1.0 - t) * (1.0 - 2.0 * t);
    (s, ds, dds)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_and_rotations() {
        let psi = 0.3;
        assert!((tangent(psi).dot(&left_normal(psi))).abs() < 1e-15);
        let v = Vector2::new(1.0, 2.0);
        let back = rotate(to_heading_frame(v, psi), psi);
        assert!((back - v).norm() < 1e-15);
        assert!((rotate(Vector2::x(), std::f64::consts::FRAC_PI_2) - Vector2::y()).norm() < 1e-15);
    }

    #[test]
    fn wrap_is_half_open() {
        use std::f64::consts::PI;
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5 - 4.0 * PI) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn min_jerk_boundary_conditions_and_derivatives() {
        assert_eq!(min_jerk(0.0), (0.0, 0.0, 0.0));
        let (s1, v1, a1) = min_jerk(1.0);
        assert!((s1 - 1.0).abs() < 1e-15 && v1.abs() < 1e-15 && a1.abs() < 1e-15);
        // derivatives against central differences
        for &t in &[0.2, 0.5, 0.77] {
            let e = 1e-6;
            let (_, ds, dds) = min_jerk(t);
            let fd1 = (min_jerk(t + e).0 - min_jerk(t - e).0) / (2.0 * e);
            let fd2 = (min_jerk(t + e).1 - min_jerk(t - e).1) / (2.0 * e);
            assert!((ds - fd1).abs() < 1e-8 && (dds - fd2).abs() < 1e-7);
        }
    }

    #[test]
    fn yaw_quaternion_matches_nalgebra() {
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.7);
        let a = yaw_quaternion(0.7);
        let b = quat_xyzw(&q);
        for i in 0..4 {
            assert!((a[i] - b[i]).abs() < 1e-15);
        }
    }
}
