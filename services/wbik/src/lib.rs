//! Whole-body inverse kinematics of the hybrid walking pattern generator (Ruscelli et al.
//! 2021, sec. 6.2, eq. 14): maps the Cartesian reference of a tick (CoM, both soles 6-D, waist
//! orientation) onto the joints of any humanoid URDF.
//!
//! - [`RobotModel`]: the URDF as a kinematic tree with a floating base, limits, home posture
//!   and the gait's frames (read-only); [`RobotModel::gait_geometry`] measures
//!   `wpg_common::robot::GaitGeometry` on it.
//! - [`KinematicsData`]: forward kinematics, frame and CoM Jacobians (mutable workspace).
//! - [`WholeBodyIk`]: the strict-priority stack feet / CoM + waist / torso roll / posture under
//!   joint position and velocity limits, one [`WholeBodyIk::solve`] per tick.
//!
//! Solvers (`IkConfig::solver`): `nullspace` (default: exact nested nullspaces with joint
//! saturation, allocation-free), `clarabel` (interior-point QP per level) and `osqp` (ADMM QP
//! per level, behind the `osqp` cargo feature: osqp-sys 1.0 fetches qdldl from GitHub during
//! its CMake build, so it builds only where that source is available, e.g. with
//! `CMAKE_TOOLCHAIN_FILE` pointing at a file that sets `FETCHCONTENT_SOURCE_DIR_QDLDL`).
//!
//! ```no_run
//! use std::path::Path;
//! use wpg_common::config::{load, RobotConfig};
//! use wpg_wbik::{RobotModel, WholeBodyIk};
//!
//! let path = Path::new("config/robots/humanoid28.toml");
//! let config: RobotConfig = load(path)?;
//! let model = RobotModel::load(&config, path)?;
//! let mut ik = WholeBodyIk::new(&model, &config.ik)?;
//! # let reference: wpg_common::msgs::CartesianRef = unimplemented!();
//! let result = ik.solve(&model, &reference, 0.01);
//! println!("{:?} {:?}", result.status, result.errors);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod centroidal;
mod ik;
mod kinematics;
mod linalg;
mod model;
mod momentum;
mod nullspace;
mod qp;
mod spatial;
mod stack;

pub use centroidal::{
    BaseAndJoints, CentroidalData, CentroidalError, CentroidalModel, CentroidalSample,
    STANDARD_GRAVITY, Stencil, ZmpSettings, whole_body_zmp, zmp_from_momentum_rate,
};
pub use ik::{IkError, IkResult, LIMIT_TOLERANCE, TASK_TOLERANCE, WholeBodyIk};
pub use kinematics::{KinematicsData, integrate};
pub use model::{FrameId, ModelError, RobotModel, TaskFrames};
pub use momentum::MomentumJacobian;
pub use nullspace::RANK_EPS;
pub use spatial::log_so3;
