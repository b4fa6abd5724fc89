//! Time- and phase-parameterised primitives of one step: the sagittal CoM path, the heading
//! blend of a steering step, and the swing-foot primitive. Each answers "what at time t"
//! (or at phase τ) with its derivatives, so velocities are exact, not differenced.

use nalgebra::Vector2;
use wpg_common::geometry::{min_jerk, wrap_angle};
use wpg_common::msgs::FootPose;

/// Position, velocity and acceleration of a planar point \[m, m/s, m/s²\].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Planar {
    pub p: Vector2<f64>,
    pub v: Vector2<f64>,
    pub a: Vector2<f64>,
}

/// Cubic Hermite segment in the ground plane: position and velocity given at both ends.
/// A straight step with v(0), v(D) along the heading and p(D) − p(0) = (v(0) + v(D))·D/2 is a
/// constant-acceleration segment.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CubicHermite2 {
    pub p0: Vector2<f64>,
    pub v0: Vector2<f64>,
    pub p1: Vector2<f64>,
    pub v1: Vector2<f64>,
    /// Duration \[s\], > 0.
    pub duration: f64,
}

impl CubicHermite2 {
    /// State at time `t` ∈ \[0, duration\] \[s\] (clamped).
    pub fn at(&self, t: f64) -> Planar {
        let d = self.duration;
        let s = (t / d).clamp(0.0, 1.0);
        let (s2, s3) = (s * s, s * s * s);
        let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
        let h10 = s3 - 2.0 * s2 + s;
        let h01 = -2.0 * s3 + 3.0 * s2;
        let h11 = s3 - s2;
        let p = self.p0 * h00 + self.v0 * (h10 * d) + self.p1 * h01 + self.v1 * (h11 * d);
        let dh00 = 6.0 * s2 - 6.0 * s;
        let dh10 = 3.0 * s2 - 4.0 * s + 1.0;
        let dh01 = -dh00;
        let dh11 = 3.0 * s2 - 2.0 * s;
        let v = (self.p0 * dh00 + self.p1 * dh01) / d + self.v0 * dh10 + self.v1 * dh11;
        let ddh00 = 12.0 * s - 6.0;
        let ddh10 = 6.0 * s - 4.0;
        let ddh11 = 6.0 * s - 2.0;
        let a = (self.p0 - self.p1) * (ddh00 / (d * d)) + (self.v0 * ddh10 + self.v1 * ddh11) / d;
        Planar { p, v, a }
    }
}

/// Heading of the path frame over a step: ψ(t) = ψ0 + φ·s(t/D), s the minimum-jerk blend,
/// so the heading rate is zero at lift-off and impact (the CoM velocity never rotates
/// abruptly, unlike a heading step at impact).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HeadingBlend {
    /// Heading at the step start \[rad\].
    pub psi0: f64,
    /// Heading change over the step φ \[rad\].
    pub phi: f64,
    /// Duration \[s\].
    pub duration: f64,
}

impl HeadingBlend {
    /// (ψ \[rad\], ψ̇ \[rad/s\], ψ̈ \[rad/s²\]) at time `t` \[s\].
    pub fn at(&self, t: f64) -> (f64, f64, f64) {
        let (s, ds, dds) = min_jerk(t / self.duration);
        let d = self.duration;
        (self.psi0 + self.phi * s, self.phi * ds / d, self.phi * dds / (d * d))
    }
}

/// The waist's share of one turn (not in the paper): its yaw rate ramps up over the double
/// support that starts the turning step, holds through the two single supports, and ramps
/// down over the double support two steps later. The upper body's yaw then accelerates and
/// decelerates while both feet are on the ground, whose friction can react the yaw moment
/// (I_zz·ψ̈: about 45 N·m for 30° on humanoid28), and turns at a constant rate while one foot
/// alone carries the robot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WaistTurn {
    /// D, the step duration \[s\].
    pub step: f64,
    /// Duration of each ramp \[s\], > 0.
    pub ramp: f64,
}

impl WaistTurn {
    /// Fraction S ∈ \[0, 1\] of the turn done `t` \[s\] after the start of the turning step, and
    /// its rate S' \[1/s\]: S' = ρ·r(t/ramp) over the first ramp (r(x) = 3x² − 2x³), ρ = 1/(2D)
    /// until 2D, ρ·(1 − r) over the second ramp; ∫S' = ρ·2D = 1.
    pub fn at(&self, t: f64) -> (f64, f64) {
        let (d2, r) = (2.0 * self.step, self.ramp);
        let rho = 1.0 / d2;
        let rise = |x: f64| x * x * (3.0 - 2.0 * x);
        let area = |x: f64| x * x * x * (1.0 - 0.5 * x);
        if t <= 0.0 {
            (0.0, 0.0)
        } else if t < r {
            let x = t / r;
            (rho * r * area(x), rho * rise(x))
        } else if t < d2 {
            (rho * (0.5 * r + t - r), rho)
        } else if t < d2 + r {
            let x = (t - d2) / r;
            (rho * (d2 - 0.5 * r + r * (x - area(x))), rho * (1.0 - rise(x)))
        } else {
            (1.0, 0.0)
        }
    }
}

/// Part of the swing, in phase τ, over which the foot turns: it yaws only once clear of the
/// ground (at τ = 0.2 the sole is a quarter of the clearance up), so that a turning foot does
/// not twist against the floor at lift-off and touch-down (in physics that twist makes the
/// stance foot slip in yaw).
pub const SWING_YAW_PHASE: (f64, f64) = (0.2, 0.8);

/// The swing-foot primitive (sec. 3.2): a polynomial in the phase τ ∈ \[0, 1\] with zero
/// velocity and acceleration at lift-off and touch-down.
/// - xy: minimum-jerk blend s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ from start to goal;
/// - yaw: the same blend over [`SWING_YAW_PHASE`] only;
/// - z: z0 + clearance·64 τ³(1 − τ)³, apex `clearance` at τ = ½.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SwingTrajectory {
    pub start: FootPose,
    pub goal: FootPose,
    /// Apex height above the start \[m\].
    pub clearance: f64,
}

impl SwingTrajectory {
    /// Foot pose at phase `tau` (clamped to \[0, 1\]); at τ = 1 the pose is exactly `goal`.
    pub fn at(&self, tau: f64) -> FootPose {
        let tau = tau.clamp(0.0, 1.0);
        if tau >= 1.0 {
            return self.goal;
        }
        let (s, _, _) = min_jerk(tau);
        let bump = 64.0 * (tau * (1.0 - tau)).powi(3);
        let dyaw = wrap_angle(self.goal.yaw - self.start.yaw);
        FootPose {
            x: self.start.x + s * (self.goal.x - self.start.x),
            y: self.start.y + s * (self.goal.y - self.start.y),
            z: self.start.z + s * (self.goal.z - self.start.z) + self.clearance * bump,
            yaw: self.start.yaw + min_jerk(yaw_phase(tau)).0 * dyaw,
        }
    }
}

/// τ mapped onto [`SWING_YAW_PHASE`]: 0 before it, 1 after.
fn yaw_phase(tau: f64) -> f64 {
    let (a, b) = SWING_YAW_PHASE;
    ((tau - a) / (b - a)).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hermite_hits_its_boundary_conditions() {
        let h = CubicHermite2 {
            p0: Vector2::new(0.1, -0.2),
            v0: Vector2::new(0.35, 0.0),
            p1: Vector2::new(0.3, -0.25),
            v1: Vector2::new(0.2, -0.1),
            duration: 0.4,
        };
        let a = h.at(0.0);
        let b = h.at(0.4);
        assert!((a.p - h.p0).norm() < 1e-15 && (a.v - h.v0).norm() < 1e-14);
        assert_eq!(b.p, h.p1);
        assert!((b.v - h.v1).norm() < 1e-14);
        // derivatives against central differences
        for &t in &[0.05, 0.2, 0.37] {
            let e = 1e-6;
            let fd_v = (h.at(t + e).p - h.at(t - e).p) / (2.0 * e);
            let fd_a = (h.at(t + e).v - h.at(t - e).v) / (2.0 * e);
            assert!((fd_v - h.at(t).v).norm() < 1e-8);
            assert!((fd_a - h.at(t).a).norm() < 1e-6);
        }
    }

    #[test]
    fn straight_hermite_is_constant_acceleration() {
        let (v0, v1, d) = (0.2, 0.35, 0.4);
        let h = CubicHermite2 {
            p0: Vector2::zeros(),
            v0: Vector2::new(v0, 0.0),
            p1: Vector2::new((v0 + v1) * d / 2.0, 0.0),
            v1: Vector2::new(v1, 0.0),
            duration: d,
        };
        for i in 0..=10 {
            let s = h.at(d * i as f64 / 10.0);
            assert!((s.a.x - (v1 - v0) / d).abs() < 1e-12 && s.a.y == 0.0);
        }
    }

    #[test]
    fn swing_apex_and_end_conditions() {
        let sw = SwingTrajectory {
            start: FootPose { x: -0.14, y: -0.1, z: 0.0, yaw: 0.0 },
            goal: FootPose { x: 0.14, y: -0.1, z: 0.0, yaw: 0.3 },
            clearance: 0.05,
        };
        assert!((sw.at(0.5).z - 0.05).abs() < 1e-15);
        assert!((sw.at(0.5).x - 0.0).abs() < 1e-15);
        assert_eq!(sw.at(1.0), sw.goal);
        assert_eq!(sw.at(0.0), sw.start);
        // zero velocity and acceleration in τ at both ends (z and x), by differences
        let e = 1e-4;
        for tau in [0.0, 1.0 - 2.0 * e] {
            let (z0, z1, z2) = (sw.at(tau).z, sw.at(tau + e).z, sw.at(tau + 2.0 * e).z);
            assert!(((z1 - z0) / e).abs() < 1e-6, "dz/dτ at {tau}");
            assert!(((z2 - 2.0 * z1 + z0) / (e * e)).abs() < 5e-2, "d²z/dτ² at {tau}");
            let (x0, x1) = (sw.at(tau).x, sw.at(tau + e).x);
            assert!(((x1 - x0) / e).abs() < 1e-6);
        }
        // The foot turns only in mid-swing, fully.
        assert_eq!(sw.at(0.15).yaw, sw.start.yaw);
        assert!((sw.at(0.5).yaw - 0.15).abs() < 1e-15);
        assert!((sw.at(0.85).yaw - 0.3).abs() < 1e-15);
    }

    #[test]
    fn waist_turn_ramps_in_double_support_and_completes() {
        let w = WaistTurn { step: 0.4, ramp: 0.08 };
        assert_eq!(w.at(0.0), (0.0, 0.0));
        assert_eq!(w.at(2.0), (1.0, 0.0));
        // Constant rate 1/(2D) in the single supports, continuous everywhere.
        assert!((w.at(0.3).1 - 1.25).abs() < 1e-15 && (w.at(0.7).1 - 1.25).abs() < 1e-15);
        let e = 1e-9;
        for t in [0.08, 0.8, 0.88] {
            let (a, b) = (w.at(t - e), w.at(t + e));
            assert!((a.0 - b.0).abs() < 1e-8 && (a.1 - b.1).abs() < 1e-6, "{t}");
        }
        // S' is the derivative of S (central differences), and S ends at 1.
        for t in [0.01, 0.05, 0.2, 0.81, 0.85] {
            let fd = (w.at(t + 1e-6).0 - w.at(t - 1e-6).0) / 2e-6;
            assert!((fd - w.at(t).1).abs() < 1e-6, "{t}: {fd}");
        }
        assert!((w.at(0.88).0 - 1.0).abs() < 1e-15);
    }

    #[test]
    fn heading_blend_rates_vanish_at_the_ends() {
        let hb = HeadingBlend { psi0: 0.2, phi: -0.5, duration: 0.4 };
        let (p0, r0, a0) = hb.at(0.0);
        let (p1, r1, a1) = hb.at(0.4);
        assert_eq!((p0, r0, a0), (0.2, 0.0, 0.0));
        assert!((p1 + 0.3).abs() < 1e-15 && r1.abs() < 1e-15 && a1.abs() < 1e-12);
        // peak rate 15/8 · φ / D at mid-step
        assert!((hb.at(0.2).1 + 15.0 / 8.0 * 0.5 / 0.4).abs() < 1e-12);
    }
}
