//! What the gait needs to know about the robot's body, measured on its model.

use serde::{Deserialize, Serialize};

use crate::msgs::FootPose;

/// Robot geometry used by the gait planes, measured by forward kinematics of the robot
/// model in its home posture (never typed in as constants).
///
/// The gait world frame has its origin on the ground midway between the two soles at home,
/// x forward, z up.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GaitGeometry {
    /// Whole-body CoM at home, gait world frame \[m\].
    pub home_com: [f64; 3],
    /// Left sole frame at home.
    pub home_lsole: FootPose,
    /// Right sole frame at home.
    pub home_rsole: FootPose,
    /// Left ankle in the left sole frame \[m\].
    pub l_ankle_in_sole: [f64; 3],
    /// Right ankle in the right sole frame \[m\].
    pub r_ankle_in_sole: [f64; 3],
    /// Sole length l, heel to toe (eq. 19) \[m\].
    pub sole_length: f64,
    /// Sole width \[m\].
    pub sole_width: f64,
}

impl GaitGeometry {
    /// h_com: sole → CoM height, the LIPM height of the lateral plane (eq. 6, 10) \[m\].
    pub fn h_com(&self) -> f64 {
        self.home_com[2] - 0.5 * (self.home_lsole.z + self.home_rsole.z)
    }

    /// h: ankle → CoM height, the virtual-leg height of the sagittal plane (eq. 3-5) \[m\].
    pub fn h_sag(&self) -> f64 {
        self.h_com() - 0.5 * (self.l_ankle_in_sole[2] + self.r_ankle_in_sole[2])
    }

    /// Lateral distance between the sole centres at home \[m\].
    pub fn home_feet_distance(&self) -> f64 {
        let dx = self.home_lsole.x - self.home_rsole.x;
        let dy = self.home_lsole.y - self.home_rsole.y;
        dx.hypot(dy)
    }

    /// A COMAN+-like geometry with the given heights, for tests and examples that do not
    /// load a model: soles 0.2105 × 0.11 m, 0.2063 m apart, ankle 0.069 m above the sole,
    /// CoM over the ankles at `h_com` \[m\].
    pub fn coman_like(h_com: f64) -> Self {
        let foot = |y: f64| FootPose { x: 0.0, y, z: 0.0, yaw: 0.0 };
        GaitGeometry {
            home_com: [0.0, 0.0, h_com],
            home_lsole: foot(0.2063 / 2.0),
            home_rsole: foot(-0.2063 / 2.0),
            l_ankle_in_sole: [0.0, 0.0, 0.069],
            r_ankle_in_sole: [0.0, 0.0, 0.069],
            sole_length: 0.2105,
            sole_width: 0.11,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heights_are_named_apart() {
        let g = GaitGeometry::coman_like(0.9365);
        assert!((g.h_com() - 0.9365).abs() < 1e-12);
        assert!((g.h_sag() - 0.8675).abs() < 1e-12);
        assert!((g.home_feet_distance() - 0.2063).abs() < 1e-12);
    }
}
