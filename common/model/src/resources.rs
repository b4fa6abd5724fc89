//! Resource URIs of a URDF as robot description packages ship them: the robot config's `urdf`
//! key and the mesh filenames of `<visual>` / `<collision>` geometry.
//!
//! - `package://PKG/rest`: `D/PKG/rest` for the first directory D of the search path
//!   ([`SearchPath`]) where that file exists.
//! - `file:///abs/path` (or `file://rel`, taken relative like a plain path): that file.
//! - A plain path: relative to the base directory (the URDF's, or the robot config's for the
//!   config's `urdf` key); absolute paths as they are.
//!
//! Any other scheme (`http://`, …) is refused. The search path is, in order: the robot config's
//! `package_path` (directories that contain packages, relative to the config file),
//! `WPG_PACKAGE_PATH` and `ROS_PACKAGE_PATH` (colon-separated directories that contain
//! packages: `D/PKG/rest`), and `AMENT_PREFIX_PATH` (colon-separated install prefixes:
//! `P/share/PKG/rest`).

use std::ffi::OsString;
use std::path::{Path, PathBuf};

use wpg_common::config::RobotConfig;

/// Environment variable of the search path: directories that contain packages (`D/PKG`).
pub const WPG_PACKAGE_PATH: &str = "WPG_PACKAGE_PATH";
/// ROS 1's package path, read with the same meaning as [`WPG_PACKAGE_PATH`].
pub const ROS_PACKAGE_PATH: &str = "ROS_PACKAGE_PATH";
/// ROS 2's install prefixes: a package is `P/share/PKG`.
pub const AMENT_PREFIX_PATH: &str = "AMENT_PREFIX_PATH";

/// A resource that cannot be resolved, naming the URI and where it was looked for.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ResourceError {
    #[error(
        "`{uri}`: package `{package}` has no such file in any directory of the search path \
         (robot config `package_path`, ${WPG_PACKAGE_PATH}, ${ROS_PACKAGE_PATH}, \
         ${AMENT_PREFIX_PATH}/share); searched: {}",
        show_dirs(searched)
    )]
    PackageNotFound { uri: String, package: String, searched: Vec<PathBuf> },
    #[error("`{uri}`: {} does not exist", path.display())]
    FileNotFound { uri: String, path: PathBuf },
    #[error("`{uri}`: {reason}")]
    BadUri { uri: String, reason: String },
}

fn show_dirs(dirs: &[PathBuf]) -> String {
    if dirs.is_empty() {
        return "none (the search path is empty)".to_owned();
    }
    dirs.iter().map(|d| d.display().to_string()).collect::<Vec<_>>().join(", ")
}

/// The directories a `package://PKG/…` URI is looked up in: each is a directory whose
/// subdirectory `PKG` is the package. In search order.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SearchPath {
    dirs: Vec<PathBuf>,
}

impl SearchPath {
    /// A search path of directories that contain packages, in order.
    pub fn new(dirs: Vec<PathBuf>) -> SearchPath {
        SearchPath { dirs }
    }

    /// `package_dirs` (e.g. [`RobotConfig::package_dirs`]), then the environment's
    /// [`WPG_PACKAGE_PATH`], [`ROS_PACKAGE_PATH`] and [`AMENT_PREFIX_PATH`] (as `P/share`).
    pub fn from_env(package_dirs: Vec<PathBuf>) -> SearchPath {
        Self::from_vars(package_dirs, |name| std::env::var_os(name))
    }

    /// [`SearchPath::from_env`] with the variables read by `var` (a test's environment).
    pub fn from_vars(
        package_dirs: Vec<PathBuf>,
        var: impl Fn(&str) -> Option<OsString>,
    ) -> SearchPath {
        let mut dirs = package_dirs;
        let split = |name: &str| -> Vec<PathBuf> {
            var(name)
                .map(|v| std::env::split_paths(&v).filter(|p| !p.as_os_str().is_empty()).collect())
                .unwrap_or_default()
        };
        dirs.extend(split(WPG_PACKAGE_PATH));
        dirs.extend(split(ROS_PACKAGE_PATH));
        dirs.extend(split(AMENT_PREFIX_PATH).into_iter().map(|p| p.join("share")));
        SearchPath { dirs }
    }

    /// The search path of a robot: its config's `package_path`, then the environment's.
    pub fn for_robot(config: &RobotConfig, config_path: &Path) -> SearchPath {
        Self::from_env(config.package_dirs(config_path))
    }

    /// The directories, in search order.
    pub fn dirs(&self) -> &[PathBuf] {
        &self.dirs
    }
}

/// The file a URDF resource URI names (see the module doc): `uri` is a mesh filename or the
/// robot config's `urdf` key, `base_dir` the directory plain relative paths start from (the
/// URDF's directory for its meshes). The file must exist.
pub fn resolve(uri: &str, base_dir: &Path, search: &SearchPath) -> Result<PathBuf, ResourceError> {
    let bad = |reason: &str| ResourceError::BadUri { uri: uri.to_owned(), reason: reason.into() };
    let existing = |path: PathBuf| {
        if path.is_file() {
            Ok(path)
        } else {
            Err(ResourceError::FileNotFound { uri: uri.to_owned(), path })
        }
    };
    if let Some(rest) = uri.strip_prefix("package://") {
        let (package, file) = rest.split_once('/').unwrap_or((rest, ""));
        if package.is_empty() || package == "." || package == ".." {
            return Err(bad("no package name after `package://`"));
        }
        if file.is_empty() {
            return Err(bad("no file after the package name"));
        }
        let mut searched = Vec::with_capacity(search.dirs.len());
        for dir in &search.dirs {
            let root = dir.join(package);
            let path = root.join(file);
            if path.is_file() {
                return Ok(path);
            }
            searched.push(root);
        }
        return Err(ResourceError::PackageNotFound {
            uri: uri.to_owned(),
            package: package.to_owned(),
            searched,
        });
    }
    if let Some(rest) = uri.strip_prefix("file://") {
        if rest.is_empty() {
            return Err(bad("no path after `file://`"));
        }
        return existing(base_dir.join(rest));
    }
    if let Some((scheme, _)) = uri.split_once("://") {
        return Err(bad(&format!(
            "unsupported scheme `{scheme}://` (package://, file:// or a path)"
        )));
    }
    if uri.is_empty() {
        return Err(bad("empty filename"));
    }
    existing(base_dir.join(uri))
}

/// The URDF file of a robot config: its `urdf` key resolved by [`resolve`] against the config
/// file's directory and the robot's [`SearchPath::for_robot`].
pub fn urdf_file(config: &RobotConfig, config_path: &Path) -> Result<PathBuf, ResourceError> {
    let uri = config.urdf.to_string_lossy();
    resolve(&uri, config_dir(config_path), &SearchPath::for_robot(config, config_path))
}

fn config_dir(config_path: &Path) -> &Path {
    config_path.parent().unwrap_or(Path::new("."))
}
