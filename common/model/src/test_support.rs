//! Helpers shared by the integration tests and benchmarks of this crate and of `wpg-wbik`:
//! robot loading (the fixtures of `common/model/tests/fixtures`, the shipped robots) and a
//! deterministic random generator with random postures. Not part of the API.

use std::path::{Path, PathBuf};

use wpg_common::config::{RobotConfig, load};

use crate::model::RobotModel;

/// `common/model/tests/fixtures/<name>`.
pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

/// `config/robots/<name>.toml` of the workspace.
pub fn robot_config_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/robots").join(format!("{name}.toml"))
}

/// Load a robot config and its model, panicking with the error's message.
pub fn load_robot(path: &Path) -> (RobotConfig, RobotModel) {
    let config: RobotConfig = load(path).unwrap_or_else(|e| panic!("{e}"));
    let model =
        RobotModel::load(&config, path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    (config, model)
}

/// The test biped of `tests/fixtures/biped.toml`.
pub fn biped() -> (RobotConfig, RobotModel) {
    load_robot(&fixture("biped.toml"))
}

/// A shipped robot (`humanoid28`, `strider31`).
pub fn shipped_robot(name: &str) -> (RobotConfig, RobotModel) {
    load_robot(&robot_config_path(name))
}

pub use wpg_common::rng::Rng;

/// A random posture strictly inside the joint limits (margin 5 % of the range; continuous
/// joints in ±π).
pub fn random_posture(model: &RobotModel, rng: &mut Rng) -> Vec<f64> {
    (0..model.nq())
        .map(|j| {
            let lo = model.position_lower()[j].max(-std::f64::consts::PI);
            let hi = model.position_upper()[j].min(std::f64::consts::PI);
            let m = 0.05 * (hi - lo);
            rng.range(lo + m, hi - m)
        })
        .collect()
}
