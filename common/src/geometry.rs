//! Planar geometry on the ground plane (world x forward, y left, yaw counter-clockwise).

use nalgebra::{UnitQuaternion, Vector2};

use crate::msgs::{FootPose, SagittalState, Support};

/// Unit vector along heading `psi` \[rad\]: the path frame's x axis.
pub fn tangent(psi: f64) -> Vector2<f64> {
    Vector2::new(psi.cos(), psi.sin())
}

/// Left normal of heading `psi` \[rad\]: the path frame's y axis (the lateral direction).
pub fn left_normal(psi: f64) -> Vector2<f64> {
    Vector2::new(-psi.sin(), psi.cos())
}

/// Rotate `v` by `angle` \[rad\] counter-clockwise.
pub fn rotate(v: Vector2<f64>, angle: f64) -> Vector2<f64> {
    let (s, c) = angle.sin_cos();
    Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

/// Express world vector `v` in the frame of heading `psi`: (along, left).
pub fn to_heading_frame(v: Vector2<f64>, psi: f64) -> Vector2<f64> {
    rotate(v, -psi)
}

/// Wrap an angle to (−π, π\] \[rad\].
pub fn wrap_angle(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI { w - std::f64::consts::TAU } else { w }
}

/// Quaternion `[x, y, z, w]` of a rotation by `yaw` \[rad\] about z.
pub fn yaw_quaternion(yaw: f64) -> [f64; 4] {
    let (s, c) = (0.5 * yaw).sin_cos();
    [0.0, 0.0, s, c]
}

/// Quaternion `[x, y, z, w]` of `q`.
pub fn quat_xyzw(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.i, q.j, q.k, q.w]
}

/// A convex polygon on the ground, vertices counter-clockwise, world xy \[m\].
#[derive(Clone, Debug, PartialEq)]
pub struct Polygon {
    pub vertices: Vec<Vector2<f64>>,
}

impl Polygon {
    /// Signed margin of `p` \[m\]: inside, its distance to the nearest edge (> 0); outside, minus
    /// its largest distance beyond an edge's line (< 0; the Euclidean distance to the polygon
    /// wherever the nearest boundary point is on an edge, less than it near a corner).
    pub fn margin(&self, p: Vector2<f64>) -> f64 {
        let n = self.vertices.len();
        (0..n)
            .map(|i| {
                let (a, b) = (self.vertices[i], self.vertices[(i + 1) % n]);
                let e = b - a;
                // Left of a counter-clockwise edge is inside.
                (e.x * (p.y - a.y) - e.y * (p.x - a.x)) / e.norm()
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// The convex hull of `points` (Andrew's monotone chain), counter-clockwise.
    pub fn hull(points: &[Vector2<f64>]) -> Polygon {
        let mut pts = points.to_vec();
        pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
        pts.dedup();
        if pts.len() < 3 {
            return Polygon { vertices: pts };
        }
        let cross = |o: Vector2<f64>, a: Vector2<f64>, b: Vector2<f64>| {
            (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
        };
        let mut lower: Vec<Vector2<f64>> = Vec::new();
        for &p in &pts {
            while lower.len() >= 2
                && cross(lower[lower.len() - 2], lower[lower.len() - 1], p) <= 0.0
            {
                lower.pop();
            }
            lower.push(p);
        }
        let mut upper: Vec<Vector2<f64>> = Vec::new();
        for &p in pts.iter().rev() {
            while upper.len() >= 2
                && cross(upper[upper.len() - 2], upper[upper.len() - 1], p) <= 0.0
            {
                upper.pop();
            }
            upper.push(p);
        }
        lower.pop();
        upper.pop();
        lower.extend(upper);
        Polygon { vertices: lower }
    }
}

/// The sole's contact rectangle of length `length` and width `width` \[m\] at `pose`, corners
/// counter-clockwise from the rear right, world xy \[m\].
pub fn sole_corners(pose: &FootPose, length: f64, width: f64) -> [Vector2<f64>; 4] {
    let c = Vector2::new(pose.x, pose.y);
    let (hl, hw) = (0.5 * length, 0.5 * width);
    [(-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw)]
        .map(|(x, y)| c + rotate(Vector2::new(x, y), pose.yaw))
}

/// The support polygon of a tick with soles of `length` × `width` \[m\]: the stance sole in
/// single support, the convex hull of both soles in double support, world xy \[m\].
pub fn support_polygon(s: &SagittalState, length: f64, width: f64) -> Polygon {
    match s.support {
        Support::Single(side) => {
            let pose = match side {
                crate::msgs::Side::Left => s.lfoot,
                crate::msgs::Side::Right => s.rfoot,
            };
            Polygon { vertices: sole_corners(&pose, length, width).to_vec() }
        }
        Support::Double => {
            let mut pts = sole_corners(&s.lfoot, length, width).to_vec();
            pts.extend(sole_corners(&s.rfoot, length, width));
            Polygon::hull(&pts)
        }
    }
}

/// Minimum-jerk blend s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ and its first two derivatives in τ; zero
/// velocity and acceleration at τ = 0 and τ = 1. τ is clamped to \[0, 1\].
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
