//! The model at home: the floating-base placement that stands the home posture on the ground
//! ([`RobotModel::t_world_base_home`], checked and set at load) and the gait geometry measured
//! there ([`RobotModel::gait_geometry`]). Both are forward kinematics of the home posture, so
//! they live after [`KinematicsData`], as methods of [`RobotModel`] all the same.

use nalgebra::{Isometry3, Translation3};
use wpg_common::msgs::FootPose;
use wpg_common::robot::GaitGeometry;

use crate::kinematics::KinematicsData;
use crate::model::{FrameId, ModelError, RobotModel};
use crate::spatial::log_so3;

/// Tolerance of the flat-and-level check of the soles at home \[rad\] and \[m\].
const SOLE_LEVEL_TOLERANCE: f64 = 1e-6;

impl RobotModel {
    /// The gait geometry measured on the model at home with the base at
    /// [`RobotModel::t_world_base_home`]: CoM, sole poses, ankles in the sole frames, and the
    /// sole size of `RobotConfig::sole`.
    pub fn gait_geometry(&self) -> GaitGeometry {
        let mut data = KinematicsData::new(self);
        data.update(self, &self.t_world_base_home, self.home());
        let f = self.task_frames();
        let foot = |id: FrameId| {
            let t = data.t_world_frame(self, id);
            let yaw = log_so3(&t.rotation).z;
            let p = t.translation.vector;
            FootPose { x: p.x, y: p.y, z: p.z, yaw }
        };
        let ankle_in_sole = |sole: FrameId, ankle: FrameId| {
            let t_sole_ankle =
                data.t_world_frame(self, sole).inverse() * data.t_world_frame(self, ankle);
            t_sole_ankle.translation.vector.into()
        };
        GaitGeometry {
            home_com: data.com().into(),
            home_lsole: foot(f.left_sole),
            home_rsole: foot(f.right_sole),
            l_ankle_in_sole: ankle_in_sole(f.left_sole, f.left_ankle),
            r_ankle_in_sole: ankle_in_sole(f.right_sole, f.right_ankle),
            sole_length: self.sole_length,
            sole_width: self.sole_width,
        }
    }

    /// The base pose of [`RobotModel::t_world_base_home`], after checking that the soles are
    /// flat and level at home: same orientation, in one plane, the left one on the left.
    pub(crate) fn place_base_at_home(&self) -> Result<Isometry3<f64>, ModelError> {
        let mut data = KinematicsData::new(self);
        data.update(self, &Isometry3::identity(), self.home());
        let t_base_lsole = data.t_world_frame(self, self.task_frames().left_sole);
        let t_base_rsole = data.t_world_frame(self, self.task_frames().right_sole);
        let tilt = log_so3(&(t_base_lsole.rotation.inverse() * t_base_rsole.rotation)).norm();
        if tilt > SOLE_LEVEL_TOLERANCE {
            return Err(ModelError::SolesNotLevel {
                detail: format!("the sole frames differ in orientation by {tilt:.3e} rad"),
            });
        }
        let rot_world_base = t_base_lsole.rotation.inverse();
        let p_l = rot_world_base * t_base_lsole.translation.vector;
        let p_r = rot_world_base * t_base_rsole.translation.vector;
        let step = p_l.z - p_r.z;
        if step.abs() > SOLE_LEVEL_TOLERANCE {
            return Err(ModelError::SolesNotLevel {
                detail: format!("the left sole is {step:.3e} m above the right sole's plane"),
            });
        }
        if p_l.y <= p_r.y {
            return Err(ModelError::SolesNotLevel {
                detail: format!(
                    "the left sole is not left of the right one in the sole frames \
                     (y {:.4} m vs {:.4} m)",
                    p_l.y, p_r.y
                ),
            });
        }
        let mid = 0.5 * (p_l + p_r);
        Ok(Isometry3::from_parts(Translation3::from(-mid), rot_world_base))
    }
}
