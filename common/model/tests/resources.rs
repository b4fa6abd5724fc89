//! Resource URIs: `package://` through each layout of the search path, `file://`, relative
//! paths, and errors that list every directory searched.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

use wpg_common::config::{RobotConfig, load};
use wpg_model::RobotModel;
use wpg_model::resources::{ResourceError, SearchPath, resolve, urdf_file};
use wpg_model::test_support::robot_config_path;

/// A fresh directory under the test's target tmpdir.
fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("resources").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn touch(path: &Path) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, b"solid x\nendsolid x\n").unwrap();
}

/// An environment with only `vars` set.
fn env(vars: &[(&'static str, OsString)]) -> impl Fn(&str) -> Option<OsString> + use<> {
    let vars = vars.to_vec();
    move |name| vars.iter().find(|(k, _)| *k == name).map(|(_, v)| v.clone())
}

fn joined(dirs: &[&Path]) -> OsString {
    std::env::join_paths(dirs).unwrap()
}

#[test]
fn package_uri_is_found_in_each_layout_of_the_search_path() {
    let root = scratch("layouts");
    let uri = "package://pkg_a/meshes/foot.stl";
    let empty = root.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    // WPG_PACKAGE_PATH and ROS_PACKAGE_PATH: D/PKG/rest, D the second entry.
    for var in ["WPG_PACKAGE_PATH", "ROS_PACKAGE_PATH"] {
        let d = root.join(var);
        touch(&d.join("pkg_a/meshes/foot.stl"));
        let search = SearchPath::from_vars(vec![], env(&[(var, joined(&[&empty, &d]))]));
        assert_eq!(search.dirs(), [empty.clone(), d.clone()]);
        assert_eq!(resolve(uri, &root, &search).unwrap(), d.join("pkg_a/meshes/foot.stl"));
    }
    // AMENT_PREFIX_PATH: P/share/PKG/rest.
    let prefix = root.join("install");
    touch(&prefix.join("share/pkg_a/meshes/foot.stl"));
    let search =
        SearchPath::from_vars(vec![], env(&[("AMENT_PREFIX_PATH", joined(&[&empty, &prefix]))]));
    assert_eq!(resolve(uri, &root, &search).unwrap(), prefix.join("share/pkg_a/meshes/foot.stl"));
    // Order: the config's directories, WPG_, ROS_, then AMENT_; the first holding the file wins.
    let config_dir = root.join("config_pkgs");
    touch(&config_dir.join("pkg_a/meshes/foot.stl"));
    let all = env(&[
        ("WPG_PACKAGE_PATH", joined(&[&root.join("WPG_PACKAGE_PATH")])),
        ("ROS_PACKAGE_PATH", joined(&[&root.join("ROS_PACKAGE_PATH")])),
        ("AMENT_PREFIX_PATH", joined(&[&prefix])),
    ]);
    let search = SearchPath::from_vars(vec![config_dir.clone()], &all);
    assert_eq!(
        search.dirs(),
        [
            config_dir.clone(),
            root.join("WPG_PACKAGE_PATH"),
            root.join("ROS_PACKAGE_PATH"),
            prefix.join("share")
        ]
    );
    assert_eq!(resolve(uri, &root, &search).unwrap(), config_dir.join("pkg_a/meshes/foot.stl"));
    // A package directory without the file does not stop the search.
    let search = SearchPath::from_vars(vec![config_dir.join("pkg_a")], &all);
    assert_eq!(
        resolve(uri, &root, &search).unwrap(),
        root.join("WPG_PACKAGE_PATH/pkg_a/meshes/foot.stl")
    );
}

#[test]
fn package_not_found_lists_every_directory_searched() {
    let root = scratch("not_found");
    let (a, b, p) = (root.join("a"), root.join("b"), root.join("prefix"));
    touch(&a.join("other_pkg/meshes/foot.stl"));
    let search = SearchPath::from_vars(
        vec![a.clone()],
        env(&[("ROS_PACKAGE_PATH", joined(&[&b])), ("AMENT_PREFIX_PATH", joined(&[&p]))]),
    );
    let uri = "package://pkg_a/meshes/foot.stl";
    let err = resolve(uri, &root, &search).unwrap_err();
    let searched = vec![a.join("pkg_a"), b.join("pkg_a"), p.join("share/pkg_a")];
    assert_eq!(
        err,
        ResourceError::PackageNotFound {
            uri: uri.into(),
            package: "pkg_a".into(),
            searched: searched.clone()
        }
    );
    let message = err.to_string();
    assert!(message.starts_with("`package://pkg_a/meshes/foot.stl`: package `pkg_a`"), "{message}");
    for d in &searched {
        assert!(message.contains(&d.display().to_string()), "{message} lacks {}", d.display());
    }
    let err = resolve(uri, &root, &SearchPath::default()).unwrap_err();
    assert!(err.to_string().contains("none (the search path is empty)"), "{err}");
}

#[test]
fn relative_and_file_uris_and_bad_ones() {
    let root = scratch("relative");
    touch(&root.join("meshes/hand.stl"));
    let search = SearchPath::default();
    assert_eq!(resolve("meshes/hand.stl", &root, &search).unwrap(), root.join("meshes/hand.stl"));
    let abs = root.join("meshes/hand.stl");
    let file_uri = format!("file://{}", abs.display());
    assert_eq!(resolve(&file_uri, Path::new("/nonexistent"), &search).unwrap(), abs);
    assert_eq!(resolve(&abs.display().to_string(), Path::new("/x"), &search).unwrap(), abs);
    let err = resolve("meshes/foot.stl", &root, &search).unwrap_err();
    assert_eq!(
        err,
        ResourceError::FileNotFound {
            uri: "meshes/foot.stl".into(),
            path: root.join("meshes/foot.stl")
        }
    );
    for (uri, reason) in [
        ("http://example.com/a.stl", "unsupported scheme `http://`"),
        ("package://", "no package name"),
        ("package://pkg_a", "no file after the package name"),
        ("file://", "no path after"),
        ("", "empty filename"),
    ] {
        let err = resolve(uri, &root, &search).unwrap_err();
        assert!(
            matches!(&err, ResourceError::BadUri { uri: u, reason: r } if u == uri && r.contains(reason)),
            "{uri}: {err}"
        );
    }
}

/// The robot config's `urdf` as a `package://` URI, found through its `package_path`
/// (relative to the config file), loads the same model as the plain path.
#[test]
fn robot_config_urdf_as_a_package_uri() {
    let shipped = robot_config_path("humanoid28");
    let mut config: RobotConfig = load(&shipped).unwrap();
    let original = RobotModel::load(&config, &shipped).unwrap();
    let root = scratch("config_uri");
    let urdf = std::fs::read_to_string(urdf_file(&config, &shipped).unwrap()).unwrap();
    std::fs::create_dir_all(root.join("pkgs/humanoid28/urdf")).unwrap();
    std::fs::write(root.join("pkgs/humanoid28/urdf/humanoid28.urdf"), urdf).unwrap();
    config.urdf = "package://humanoid28/urdf/humanoid28.urdf".into();
    config.package_path = vec!["pkgs".into()];
    let config_path = root.join("robot.toml");
    assert_eq!(
        urdf_file(&config, &config_path).unwrap(),
        root.join("pkgs/humanoid28/urdf/humanoid28.urdf")
    );
    let model = RobotModel::load(&config, &config_path).unwrap();
    assert_eq!(model.joint_names(), original.joint_names());
    assert_eq!(model.gait_geometry(), original.gait_geometry());
    // Without the package path the error names the key, the URI and the directory searched.
    config.package_path = vec!["elsewhere".into()];
    let err = RobotModel::load(&config, &config_path).unwrap_err().to_string();
    assert!(
        err.starts_with("robot config `urdf`: `package://humanoid28/urdf/humanoid28.urdf`"),
        "{err}"
    );
    assert!(err.contains(&root.join("elsewhere/humanoid28").display().to_string()), "{err}");
}

/// Every shipped robot config's URDF resolves and loads.
#[test]
fn every_shipped_robot_loads() {
    let dir = robot_config_path("humanoid28").parent().unwrap().to_owned();
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let config: RobotConfig = load(&path).unwrap_or_else(|e| panic!("{e}"));
            RobotModel::load(&config, &path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            n += 1;
        }
    }
    assert!(n >= 2);
}
