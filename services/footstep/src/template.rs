//! The sagittal template: the compass walker and its virtual constraint (sec. 3, eq. 2-5,
//! 15-16), and how our phase variable α_sag relates the CoM to the stance ankle.

use nalgebra::Vector2;
use wpg_common::geometry::tangent;

/// Output of the virtual constraint z = θ2 − π + 2θ1 (eq. 2) \[rad\]; zero on the constraint.
pub fn vc_output(theta1: f64, theta2: f64) -> f64 {
    theta2 - std::f64::consts::PI + 2.0 * theta1
}

/// Swing-leg angle θ2 that zeroes eq. 2 for the stance tilt θ1 \[rad\].
pub fn vc_swing_angle(theta1: f64) -> f64 {
    std::f64::consts::PI - 2.0 * theta1
}

/// CoM displacement over the stance ankle c = h·tan θ1 (eq. 3) \[m\].
/// `h`: ankle → CoM height \[m\]; `theta1`: tilt of the virtual leg \[rad\].
pub fn com_displacement(h: f64, theta1: f64) -> f64 {
    h * theta1.tan()
}

/// Step displacement of the compass walker s = h·tan θ1 + h·tan(π − θ1 − θ2) (eq. 4) \[m\].
pub fn compass_step(h: f64, theta1: f64, theta2: f64) -> f64 {
    h * theta1.tan() + h * (std::f64::consts::PI - theta1 - theta2).tan()
}

/// Step displacement on the constraint s = 2h·tan θ1 (eq. 5) \[m\].
pub fn step_length(h: f64, theta1: f64) -> f64 {
    2.0 * h * theta1.tan()
}

/// Phase α_sag \[rad\] of a CoM that is `x` ahead of the stance ankle along the heading \[m\],
/// h the ankle → CoM height \[m\]:  α = ½·atan(2x / h).
///
/// This is eq. 15's tilt written in the form that makes eq. 3 and 5 hold over a whole step
/// the way the paper's numbers (0.08 rad ↔ 0.28 m) and the authors' code use them: a CoM
/// moving from α_min to α_max advances h·tan(α_max − α_min) when the step is symmetric
/// (α_min = −α_max), and the swing foot travels twice that (the stride). Unlike the code's
/// h·tan(α − α_min), it depends only on where the CoM is, so α_min = −α_max(previous) comes
/// out of the geometry instead of being imposed. It differs from atan(x/h) by about |α|³
/// (0.5 mrad at 0.08 rad).
pub fn alpha_of_offset(x: f64, h: f64) -> f64 {
    0.5 * (2.0 * x / h).atan()
}

/// Inverse of [`alpha_of_offset`]: CoM offset ahead of the stance ankle x = (h/2)·tan 2α \[m\].
pub fn offset_of_alpha(alpha: f64, h: f64) -> f64 {
    0.5 * h * (2.0 * alpha).tan()
}

/// α_sag^max of steady straight walking with stride `stride` (same-foot travel) \[m\]:
/// stride = 2h·tan(α_max − α_min) with α_min = −α_max, so α_max = ½·atan(stride / 2h).
pub fn alpha_max_of_stride(stride: f64, h: f64) -> f64 {
    0.5 * (stride / (2.0 * h)).atan()
}

/// Stride of steady straight walking at α_sag^max = `alpha_max` \[m\] (inverse of the above).
pub fn stride_of_alpha_max(alpha_max: f64, h: f64) -> f64 {
    2.0 * h * (2.0 * alpha_max).tan()
}

/// Sensed tilt of the virtual leg (eq. 15-16): the stance ankle `ankle` \[m\] seen from the CoM
/// point `com` \[m\] in the CoM frame of heading `heading` \[rad\] (eq. 16 rotates this frame by φ
/// at a steering step; pass the rotated heading). Returns α_sag \[rad\], positive when the CoM
/// is ahead of the ankle.
pub fn sensed_tilt(com: Vector2<f64>, ankle: Vector2<f64>, heading: f64, h: f64) -> f64 {
    alpha_of_offset((com - ankle).dot(&tangent(heading)), h)
}

#[cfg(test)]
mod tests {
    use super::*;

    const H: f64 = 0.8675;

    #[test]
    fn eq2_to_eq5_by_hand() {
        // eq. 3: h tan θ1 with θ1 = 0.08: 0.8675 · 0.0801710 = 0.0695484
        assert!((com_displacement(H, 0.08) - 0.069_548_4).abs() < 1e-7);
        // eq. 2 on the constraint gives z = 0 and θ2 = π − 2θ1.
        let theta2 = vc_swing_angle(0.08);
        assert!(vc_output(0.08, theta2).abs() < 1e-15);
        assert!((theta2 - (std::f64::consts::PI - 0.16)).abs() < 1e-15);
        // eq. 4 with eq. 2 substituted is eq. 5: 2 · 0.8675 · tan 0.08 = 0.1390969
        assert!((compass_step(H, 0.08, theta2) - step_length(H, 0.08)).abs() < 1e-12);
        assert!((step_length(H, 0.08) - 0.139_096_9).abs() < 1e-7);
    }

    #[test]
    fn paper_pairing_of_tilt_and_stride() {
        // docs/design.md §3: α_max = 0.08 rad, h = 0.8675 m → stride 2h·tan 0.16 = 0.279993 m.
        assert!((stride_of_alpha_max(0.08, H) - 0.279_993).abs() < 1e-6);
        assert!((alpha_max_of_stride(0.28, H) - 0.08).abs() < 1e-4);
        // docs/reference-code.md §12: stride 0.1 → 0.5 m is α_max 0.0288 → 0.1403 rad.
        assert!((alpha_max_of_stride(0.1, H) - 0.0288).abs() < 1e-4);
        assert!((alpha_max_of_stride(0.5, H) - 0.1403).abs() < 1e-4);
        for a in [-0.1, -0.03, 0.0, 0.05, 0.1] {
            assert!((alpha_of_offset(offset_of_alpha(a, H), H) - a).abs() < 1e-15);
            // close to the plain tilt atan(x / h) of eq. 15: the difference is ≈ |α|³
            let plain = (offset_of_alpha(a, H) / H).atan();
            assert!((a - plain).abs() <= 1.1 * a.abs().powi(3) + 1e-15, "{a}: {plain}");
        }
    }

    #[test]
    fn eq15_16_sensed_tilt_in_rotated_frame() {
        // CoM 0.07 m behind the ankle along x: α = −½ atan(0.14 / h).
        let com = Vector2::new(-0.07, 0.0);
        let ankle = Vector2::new(0.0, 0.1);
        let a = sensed_tilt(com, ankle, 0.0, H);
        assert!((a + 0.5 * (0.14 / H).atan()).abs() < 1e-15);
        // eq. 16: rotating the frame by φ = −30° projects the ankle on the new x axis:
        // x' = (com − ankle)·(cos φ, sin φ) = −0.07·0.866 + 0.1·0.5 = −0.010622
        let phi = (-30f64).to_radians();
        let x = -0.07 * phi.cos() + (-0.1) * phi.sin();
        assert!((sensed_tilt(com, ankle, phi, H) - alpha_of_offset(x, H)).abs() < 1e-15);
        assert!((x + 0.010_622).abs() < 1e-6);
    }
}
