//! The robot model of the hybrid walking pattern generator: any humanoid URDF as a kinematic
//! tree with a floating base, its forward kinematics, and the centroidal dynamics that say
//! whether a joint motion is feasible on flat ground. Read by the IK (`wpg-wbik`), by the
//! services that need the robot's gait geometry (`wpg-footstep`, `wpg-lateral`) and by the
//! offline tools (`wpg`).
//!
//! - [`RobotModel`]: the URDF as a kinematic tree with a floating base, limits, home posture
//!   and the gait's frames (read-only); [`RobotModel::gait_geometry`] measures
//!   `wpg_common::robot::GaitGeometry` on it. URDFs load as description packages publish
//!   them (a `world` link with a floating joint, continuous and [`Mimic`] joints, meshes
//!   ignored); what the loader did beyond the plain tree is in [`RobotModel::notices`]
//!   ([`Notice`], for binaries to print).
//! - [`KinematicsData`]: forward kinematics, frame and CoM Jacobians (mutable workspace);
//!   [`integrate`], the matching exponential map.
//! - [`CentroidalModel`], [`CentroidalData`]: the bodies' rotational inertias and the
//!   centroidal momentum of a configuration moving with a velocity; [`whole_body_zmp`], the
//!   momentum rate and the whole-body ZMP along a trajectory (what the IK publishes per tick).
//! - [`MomentumJacobian`]: the centroidal angular-momentum matrix A_L (L_G = A_L·v).
//! - [`resources`]: `package://`, `file://` and relative resource URIs (the robot config's
//!   `urdf`, mesh filenames) resolved through a package search path.
//! - [`log_so3`] and the quaternion helpers: rotations on SO(3) and in the wire order.
//!
//! Module order (none uses a later one): `spatial` → `model` (the tree, read from the URDF
//! without kinematics) → `kinematics` → `geometry` (the model at home) and `centroidal` →
//! `momentum`; `loader` ([`RobotModel::load`]) runs `model`, `geometry` and `centroidal`.
//!
//! ```no_run
//! use std::path::Path;
//! use wpg_common::config::{load, RobotConfig};
//! use wpg_model::{RobotModel, ZmpSettings, whole_body_zmp};
//!
//! let path = Path::new("config/robots/humanoid28.toml");
//! let config: RobotConfig = load(path)?;
//! let model = RobotModel::load(&config, path)?;
//! println!("h_com {:.4} m", model.gait_geometry().h_com());
//! # let joints: Vec<wpg_common::msgs::JointState> = unimplemented!();
//! let samples = whole_body_zmp(&model, model.centroidal(), &joints, &ZmpSettings::new(0.01))?;
//! println!("{:?}", samples[0].zmp);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod centroidal;
mod geometry;
mod kinematics;
mod loader;
mod model;
mod momentum;
pub mod resources;
mod spatial;
#[doc(hidden)]
pub mod test_support;

pub use centroidal::{
    BaseAndJoints, CentroidalData, CentroidalError, CentroidalSample, NON_PHYSICAL_TOLERANCE,
    STANDARD_GRAVITY, Stencil, ZmpSettings, whole_body_zmp, zmp_from_momentum_rate,
};
pub use kinematics::{KinematicsData, integrate};
pub use model::{CentroidalModel, FrameId, Mimic, ModelError, Notice, RobotModel, TaskFrames};
pub use momentum::MomentumJacobian;
pub use spatial::{log_so3, quat_from_xyzw, quat_to_xyzw, scale_rotation, urdf_pose};
