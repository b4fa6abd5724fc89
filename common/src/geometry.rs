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

impl Polygon {
    /// The x range the polygon covers on the horizontal line at `y` \[m\]; empty (lo > hi)
    /// off the polygon.
    fn x_range_at(&self, y: f64) -> [f64; 2] {
        let n = self.vertices.len();
        let mut range = [f64::INFINITY, f64::NEG_INFINITY];
        for i in 0..n {
            let (a, b) = (self.vertices[i], self.vertices[(i + 1) % n]);
            if y < a.y.min(b.y) || y > a.y.max(b.y) {
                continue;
            }
            let xs = if a.y == b.y {
                [a.x, b.x]
            } else {
                let x = a.x + (y - a.y) / (b.y - a.y) * (b.x - a.x);
                [x, x]
            };
            range = [range[0].min(xs[0]).min(xs[1]), range[1].max(xs[0]).max(xs[1])];
        }
        range
    }

    /// The largest-area rectangle with sides along x and y inside the (convex) polygon, as its
    /// lower and upper corners \[m\]; `None` when the polygon has no area. Its y sides are
    /// searched on a grid of `step` \[m\] over the polygon's y span (ends included): the
    /// rectangle is at most `step` short of the best one in y. On a convex polygon the x range
    /// common to a band of lines y0..y1 is that common to the band's two edges (the left
    /// boundary is convex in y, the right one concave), which makes each band O(1).
    pub fn largest_axis_aligned_rectangle(
        &self,
        step: f64,
    ) -> Option<(Vector2<f64>, Vector2<f64>)> {
        let (lo, hi) = self
            .vertices
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v.y), h.max(v.y)));
        let spans = hi > lo && step > 0.0;
        if self.vertices.len() < 3 || !spans {
            return None;
        }
        let n = ((hi - lo) / step).ceil().max(1.0) as usize + 1;
        let ys: Vec<f64> = (0..n)
            .map(|i| if i + 1 == n { hi } else { lo + (hi - lo) * i as f64 / (n - 1) as f64 })
            .collect();
        let ranges: Vec<[f64; 2]> = ys.iter().map(|&y| self.x_range_at(y)).collect();
        let mut best: Option<(f64, Vector2<f64>, Vector2<f64>)> = None;
        for i in 0..n {
            for j in i + 1..n {
                let x0 = ranges[i][0].max(ranges[j][0]);
                let x1 = ranges[i][1].min(ranges[j][1]);
                let area = (x1 - x0) * (ys[j] - ys[i]);
                if x1 > x0 && best.is_none_or(|(a, _, _)| area > a) {
                    best = Some((area, Vector2::new(x0, ys[i]), Vector2::new(x1, ys[j])));
                }
            }
        }
        best.map(|(_, a, b)| (a, b))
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

    #[test]
    fn largest_axis_aligned_rectangle_in_convex_polygons() {
        let poly = |pts: &[(f64, f64)]| {
            Polygon::hull(&pts.iter().map(|&(x, y)| Vector2::new(x, y)).collect::<Vec<_>>())
        };
        let close =
            |r: Option<(Vector2<f64>, Vector2<f64>)>, lo: (f64, f64), hi: (f64, f64), tol| {
                let (a, b) = r.expect("a rectangle");
                assert!(
                    (a - Vector2::new(lo.0, lo.1)).amax() <= tol
                        && (b - Vector2::new(hi.0, hi.1)).amax() <= tol,
                    "{a:?} {b:?}"
                );
            };
        // A rectangle is its own.
        let sole = poly(&[(-0.1, -0.05), (0.11, -0.05), (0.11, 0.055), (-0.1, 0.055)]);
        close(sole.largest_axis_aligned_rectangle(1e-4), (-0.1, -0.05), (0.11, 0.055), 1e-15);
        // The right triangle of legs 1: the square of side 1/2 in its corner (area 1/4).
        let tri = poly(&[(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)]);
        close(tri.largest_axis_aligned_rectangle(1e-3), (0.0, 0.0), (0.5, 0.5), 1e-3);
        // Four contact points, the heel narrower than the toe (a trapezoid): the full length at
        // the heel's width.
        let feet = poly(&[(-0.05, 0.025), (-0.05, -0.025), (0.12, 0.03), (0.12, -0.03)]);
        close(feet.largest_axis_aligned_rectangle(1e-4), (-0.05, -0.025), (0.12, 0.025), 1e-4);
        // A segment (a lying cylinder's contact line) has no area.
        assert_eq!(poly(&[(0.0, 0.0), (0.2, 0.0)]).largest_axis_aligned_rectangle(1e-3), None);
    }
}
