//! Whole-body inverse kinematics of the hybrid walking pattern generator (Ruscelli et al.
//! 2021, sec. 6.2, eq. 14): maps the Cartesian reference of a tick (CoM, both soles 6-D, waist
//! orientation) onto the joints of any humanoid URDF, on the robot model of [`wpg_model`]
//! ([`RobotModel`](wpg_model::RobotModel), its kinematics and its centroidal momentum).
//!
//! - [`WholeBodyIk`]: the strict-priority stack feet / CoM + waist / torso roll (with the
//!   optional centroidal yaw momentum) / posture under joint position and velocity limits, one
//!   [`WholeBodyIk::solve`] per tick; [`IkResult`] is what a tick publishes.
//! - [`IkStage`]: the IK as a pipeline stage, which the runtime (`wpg-node`, `wpg-stages`)
//!   wires to the network.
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
//! use wpg_model::RobotModel;
//! use wpg_wbik::WholeBodyIk;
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

mod ik;
mod linalg;
mod nullspace;
mod qp;
mod stack;
mod stage;

pub use ik::{IkError, IkResult, LIMIT_TOLERANCE, TASK_TOLERANCE, WholeBodyIk};
pub use nullspace::RANK_EPS;
pub use stage::{IkStage, MAX_TARGET_SPEED};
