//! The loader's typed errors name the element at fault.

use std::path::PathBuf;

use wpg_common::config::{Frame, JointOverride, RobotConfig, load};
use wpg_model::resources::ResourceError;
use wpg_model::test_support::fixture;
use wpg_model::{ModelError, RobotModel};

fn biped_config() -> (RobotConfig, PathBuf) {
    let path = fixture("biped.toml");
    (load(&path).unwrap(), path)
}

fn load_with(edit: impl FnOnce(&mut RobotConfig)) -> Result<RobotModel, ModelError> {
    let (mut config, path) = biped_config();
    edit(&mut config);
    RobotModel::load(&config, &path)
}

#[test]
fn the_fixture_loads_with_merged_frames() {
    let model = load_with(|_| {}).unwrap();
    assert_eq!(model.nq(), 18);
    assert_eq!(model.nv(), 24);
    // Links behind fixed joints are frames of their parent body, still found by name.
    for link in ["l_sole", "r_ankle", "head", "l_hand"] {
        assert!(model.frame_id(link).is_some(), "{link}");
    }
    assert_eq!(model.joint_names()[0], "l_hip_yaw");
    assert!(!model.joint_names().iter().any(|n| n == "neck"), "fixed joints are not DoFs");
    assert!((model.mass() - 48.4).abs() < 1e-12);
}

#[test]
fn missing_frame_is_named() {
    let err = load_with(|c| c.frames.torso = Frame::link("chest")).unwrap_err();
    assert!(
        matches!(&err, ModelError::MissingFrame { role: "torso", name } if name == "chest"),
        "{err}"
    );
    assert_eq!(err.to_string(), "frame `frames.torso` = `chest` is not a link of the URDF");
    let err = load_with(|c| {
        c.frames.left_sole = Frame { link: "l_toe".into(), xyz: [0.0, 0.0, -0.05], rpy: [0.0; 3] }
    })
    .unwrap_err();
    assert!(
        matches!(&err, ModelError::MissingFrame { role: "left_sole", name } if name == "l_toe"),
        "{err}"
    );
}

#[test]
fn joint_without_limits_is_named() {
    let err = load_with(|c| c.urdf = "no_limits.urdf".into()).unwrap_err();
    assert!(
        matches!(&err, ModelError::NoPositionLimits { joint, .. } if joint == "elbow"),
        "{err}"
    );
    assert!(err.to_string().contains("`elbow`"));
}

#[test]
fn joint_without_velocity_limit_is_named() {
    let err = load_with(|c| c.urdf = "no_velocity.urdf".into()).unwrap_err();
    assert!(matches!(&err, ModelError::NoVelocityLimit { joint, .. } if joint == "elbow"), "{err}");
}

#[test]
fn an_override_supplies_missing_limits() {
    // no_limits.urdf with the elbow's limits given in the config: the loader then stops at
    // the next problem, the frames this tiny arm does not have.
    let err = load_with(|c| {
        c.urdf = "no_limits.urdf".into();
        c.home.clear();
        c.joints.insert(
            "elbow".into(),
            JointOverride { lower: Some(-1.0), upper: Some(1.0), velocity: Some(3.0) },
        );
    })
    .unwrap_err();
    assert!(matches!(err, ModelError::MissingFrame { .. }), "{err}");
}

#[test]
fn disconnected_tree_names_the_roots() {
    let err = load_with(|c| c.urdf = "disconnected.urdf".into()).unwrap_err();
    match &err {
        ModelError::SeveralRoots { roots } => assert_eq!(roots, &["base", "stray"]),
        other => panic!("wrong error: {other}"),
    }
}

#[test]
fn unknown_joints_in_home_or_overrides_are_named() {
    let err = load_with(|c| {
        c.home.insert("l_knee_typo".into(), 0.3);
    })
    .unwrap_err();
    assert!(
        matches!(&err, ModelError::UnknownJoint { section: "home", joint } if joint == "l_knee_typo"),
        "{err}"
    );
    let err = load_with(|c| {
        c.joints
            .insert("neck".into(), JointOverride { lower: None, upper: None, velocity: Some(1.0) });
    })
    .unwrap_err();
    assert!(
        matches!(&err, ModelError::UnknownJoint { section: "joints", joint } if joint == "neck"),
        "{err}"
    );
}

#[test]
fn home_outside_limits_is_named() {
    let err = load_with(|c| {
        c.home.insert("r_knee".into(), 2.5);
    })
    .unwrap_err();
    assert!(
        matches!(&err, ModelError::HomeOutsideLimits { joint, value, .. } if joint == "r_knee" && *value == 2.5),
        "{err}"
    );
    // An override that narrows the range below the home value is caught too.
    let err = load_with(|c| {
        c.joints.insert(
            "l_knee".into(),
            JointOverride { lower: None, upper: Some(0.5), velocity: None },
        );
    })
    .unwrap_err();
    assert!(
        matches!(&err, ModelError::HomeOutsideLimits { joint, .. } if joint == "l_knee"),
        "{err}"
    );
}

#[test]
fn soles_must_be_flat_and_level_at_home() {
    // A tilted ankle: the soles differ in orientation.
    let err = load_with(|c| {
        c.home.insert("l_ankle_roll".into(), 0.05);
    })
    .unwrap_err();
    assert!(matches!(err, ModelError::SolesNotLevel { .. }), "{err}");
    // One knee bent more: the soles are parallel but at different heights.
    let err = load_with(|c| {
        c.home.insert("l_hip_pitch".into(), -0.45);
        c.home.insert("l_knee".into(), 0.9);
        c.home.insert("l_ankle_pitch".into(), -0.45);
    })
    .unwrap_err();
    assert!(err.to_string().contains("above the right sole's plane"), "{err}");
}

#[test]
fn unreadable_urdf_names_the_file() {
    let err = load_with(|c| c.urdf = "missing.urdf".into()).unwrap_err();
    assert!(
        matches!(&err, ModelError::Resource(ResourceError::FileNotFound { path, .. })
            if path.ends_with("missing.urdf")),
        "{err}"
    );
    assert!(err.to_string().starts_with("robot config `urdf`: `missing.urdf`: "), "{err}");
    // A file that exists but is no URDF.
    let err = load_with(|c| c.urdf = "biped.toml".into()).unwrap_err();
    assert!(matches!(&err, ModelError::Urdf { path, .. } if path.ends_with("biped.toml")), "{err}");
}
