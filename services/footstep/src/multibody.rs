//! Whole-body ZMP compensation of the swing leg: the second preview stage of Kajita et al.
//! (2003), with a linear model of the multibody effect identified on the robot.
//!
//! The IK holds the whole-body CoM on the cart-table reference, but the swing leg accelerating
//! below the CoM, and the body moving against it to hold the CoM, add an angular-momentum
//! rate L̇_G: the whole-body ZMP differs from the cart-table ZMP by e = (−L̇_G,y, L̇_G,x)/(m g)
//! (module doc of `wpg_model::centroidal`), about ±0.1 m fore-aft in a 0.28 m stride on
//! humanoid28. The error follows the swing foot's motion, which the plan knows ahead: in the
//! stance sole's frame (x along the sole, y left, z up), with a the swing foot's acceleration,
//! Δ its offset from the template CoM and σ = +1 for the left swing foot, −1 for the right,
//!
//! ```text
//! φ = [a_x, a_y, a_z, σ a_x, σ a_y, σ a_z, Δ_x a_z, Δ_y a_z],     e ≈ W φ   (2 × 8)
//! ```
//!
//! (a point mass at the foot gives the a_x, a_y and Δ·a_z terms; the knee moving forward as
//! the foot lifts gives the pure a_z term, the side sign the mirror symmetry). W is fitted on
//! the robot's whole-body motion by `wpg robot calibrate` and kept in its config's
//! `[multibody]` section. The plan carries the predicted e; the preview controller's second
//! stage moves the CoM so that its cart-table ZMP shifts by −e, which puts the whole-body ZMP
//! of the IK's motion on the first stage's reference.

use nalgebra::{Vector2, Vector3};
use wpg_common::config::MultibodyConfig;
use wpg_common::geometry::rotate;
use wpg_common::msgs::{FootPose, Side};

/// Number of swing features.
pub const SWING_FEATURES: usize = 8;

/// The swing features φ (module doc) of a swing foot with acceleration `acc` \[m/s²\] and
/// horizontal offset from the template CoM `offset` \[m\], both in the stance sole's frame.
pub fn swing_features(
    acc: Vector3<f64>,
    offset: Vector2<f64>,
    swing: Side,
) -> [f64; SWING_FEATURES] {
    let s = swing.sign();
    [acc.x, acc.y, acc.z, s * acc.x, s * acc.y, s * acc.z, offset.x * acc.z, offset.y * acc.z]
}

/// The features of a swing foot at three consecutive ticks `prev`, `now`, `next` (period
/// `dt` \[s\]; acceleration by the central second difference), with the template CoM at `com`
/// \[m\], seen from the stance sole at yaw `stance_yaw` \[rad\].
pub fn features_at(
    prev: &FootPose,
    now: &FootPose,
    next: &FootPose,
    com: Vector2<f64>,
    stance_yaw: f64,
    dt: f64,
    swing: Side,
) -> [f64; SWING_FEATURES] {
    let p = |f: &FootPose| Vector3::new(f.x, f.y, f.z);
    let acc_world = (p(next) - 2.0 * p(now) + p(prev)) / (dt * dt);
    let acc_xy = rotate(acc_world.xy(), -stance_yaw);
    let offset = rotate(Vector2::new(now.x, now.y) - com, -stance_yaw);
    swing_features(Vector3::new(acc_xy.x, acc_xy.y, acc_world.z), offset, swing)
}

/// The predicted whole-body ZMP error e = W φ, stance sole frame \[m\].
pub fn zmp_error(w: &MultibodyConfig, phi: &[f64; SWING_FEATURES]) -> Vector2<f64> {
    let dot = |row: &[f64; SWING_FEATURES]| row.iter().zip(phi).map(|(a, b)| a * b).sum::<f64>();
    Vector2::new(dot(&w.zmp_error_x), dot(&w.zmp_error_y))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn features_are_taken_in_the_stance_frame() {
        // Stance sole turned a quarter left: world +y is its forward axis.
        let yaw = std::f64::consts::FRAC_PI_2;
        let f = |x: f64, y: f64, z: f64| FootPose { x, y, z, yaw: 0.0 };
        // Swing foot accelerating along world +y at 2 m/s², upward at 1 m/s², dt = 0.1 s.
        let (a, b, c) = (f(0.3, 0.0, 0.0), f(0.3, 0.01, 0.005), f(0.3, 0.04, 0.02));
        let phi = features_at(&a, &b, &c, Vector2::new(0.2, 0.0), yaw, 0.1, Side::Right);
        assert!(
            (phi[0] - 2.0).abs() < 1e-12 && phi[1].abs() < 1e-12 && (phi[2] - 1.0).abs() < 1e-12
        );
        assert_eq!(phi[3], -phi[0]);
        assert_eq!(phi[5], -phi[2]);
        // Offset (0.1, 0.01) world → (0.01, −0.1) along / left of the stance sole.
        assert!((phi[6] - 0.01).abs() < 1e-12 && (phi[7] + 0.1).abs() < 1e-12);
        let w = MultibodyConfig {
            zmp_error_x: [1.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0],
            zmp_error_y: [0.0; 8],
        };
        assert!((zmp_error(&w, &phi).x - 2.5).abs() < 1e-12);
    }
}
