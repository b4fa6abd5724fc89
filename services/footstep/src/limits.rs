//! Dynamic and geometric limits of the gait (appendix eq. 17-20, sec. 7).

/// Largest sagittal CoM acceleration that keeps the ZMP on the sole when the CoM is over its
/// centre, ẍ < g·l / (2·h_com) (eq. 19) \[m/s²\]. `gravity` \[m/s²\], `sole_length` l \[m\],
/// `h_com` sole → CoM height \[m\].
pub fn eq19_max_accel(gravity: f64, sole_length: f64, h_com: f64) -> f64 {
    gravity * sole_length / (2.0 * h_com)
}

/// Natural frequency of the LIPM ω = √(g / h_com) \[1/s\].
pub fn lipm_omega(gravity: f64, h_com: f64) -> f64 {
    (gravity / h_com).sqrt()
}

/// Instantaneous capture point y_cp = y + ẏ/ω (eq. 20) \[m\]: where the ZMP must be put for the
/// LIPM to come to rest over it. `y` \[m\], `y_vel` \[m/s\], `omega` \[1/s\]. The same formula
/// holds along x.
pub fn capture_point(y: f64, y_vel: f64, omega: f64) -> f64 {
    y + y_vel / omega
}

/// Geometric steering limit towards the swing side, atan(step / d) \[rad\] (sec. 7 and the
/// authors' code): beyond it the rotated swing goal falls behind the stance foot.
/// `step`: sagittal distance of the straight swing goal ahead of the stance foot \[m\];
/// `feet_distance`: d \[m\].
pub fn steer_geometric_limit(step: f64, feet_distance: f64) -> f64 {
    step.max(0.0).atan2(feet_distance)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq19_coman_value() {
        // docs/reference-code.md §12: l = 0.2105, h = 0.8675, g = 9.81 → 1.190 m/s².
        assert!((eq19_max_accel(9.81, 0.2105, 0.8675) - 1.1902).abs() < 1e-4);
        // eq. 18 at the bound: the ZMP x − (h/g)·ẍ sits exactly on the heel, l/2 behind.
        let a = eq19_max_accel(9.81, 0.2105, 0.9);
        assert!((0.0 - 0.9 / 9.81 * a + 0.2105 / 2.0).abs() < 1e-15);
    }

    #[test]
    fn eq20_capture_point() {
        // ω = √(9.8 / 0.887) = 3.3239; y_cp = 0.02 + 0.1 / 3.3239 = 0.050085
        let w = lipm_omega(9.8, 0.887);
        assert!((w - 3.3239).abs() < 1e-4);
        assert!((capture_point(0.02, 0.1, w) - 0.050_085).abs() < 1e-6);
        // A LIPM released at its capture point with that velocity has zero divergent component.
        assert_eq!(capture_point(0.0, 0.0, w), 0.0);
    }

    #[test]
    fn steering_geometry() {
        // docs/reference-code.md §7: 34.2° for s = 0.14, d = 0.206; 29.2° for s = 0.115 (29.1° with
        // d = 0.2063).
        assert!((steer_geometric_limit(0.14, 0.206).to_degrees() - 34.2).abs() < 0.05);
        assert!((steer_geometric_limit(0.115, 0.206).to_degrees() - 29.2).abs() < 0.1);
        assert_eq!(steer_geometric_limit(-0.1, 0.2), 0.0);
    }
}
