//! Loading a [`RobotModel`]: the URDF's tree with the config's limits, home posture and frames
//! (module `model`), then the base placed at home (module `geometry`, forward kinematics) and
//! the bodies' rotational inertias ([`CentroidalModel::new`], module `centroidal`), each step
//! checking what it reads. Last in the crate's module order since it runs them all.

use std::path::Path;

use wpg_common::config::RobotConfig;

use crate::model::{CentroidalModel, ModelError, Notice, RobotModel};

impl RobotModel {
    /// Read the robot config's URDF (`config.urdf`, a path relative to `config_path` or a
    /// URI, [`crate::resources::urdf_file`]) and build the model: tree, limits with the
    /// config's overrides, home posture, task frames, and the base placement of
    /// [`RobotModel::gait_geometry`]. Validates the config first.
    pub fn load(config: &RobotConfig, config_path: &Path) -> Result<RobotModel, ModelError> {
        config.validate(config_path)?;
        let path = crate::resources::urdf_file(config, config_path)?;
        let urdf = urdf_rs::read_file(&path)
            .map_err(|e| ModelError::Urdf { path: path.clone(), message: e.to_string() })?;
        Self::from_urdf(&urdf, config)
    }

    /// Build the model from a parsed URDF (see [`RobotModel::load`]).
    pub fn from_urdf(
        urdf: &urdf_rs::Robot,
        config: &RobotConfig,
    ) -> Result<RobotModel, ModelError> {
        let mut model = RobotModel::build(urdf, config)?;
        model.t_world_base_home = model.place_base_at_home()?;
        let centroidal =
            CentroidalModel::new(&model, urdf).map_err(|e| ModelError::Inertias(e.to_string()))?;
        if !centroidal.non_physical_links().is_empty() {
            let links = centroidal.non_physical_links().to_vec();
            model.notices.push(Notice::NonPhysicalInertias { links });
        }
        model.centroidal = Some(centroidal);
        Ok(model)
    }
}
