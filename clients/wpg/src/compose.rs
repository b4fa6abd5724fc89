//! The compose file of `wpg up` (`deploy/*.toml`): which services to run, with which
//! arguments, environment, dependencies and restart policy, on which host, joined through
//! which router endpoint.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde::Deserialize;
use wpg_common::config::{ConfigError, load};

/// `deploy/compose.toml`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ComposeFile {
    pub router: RouterConfig,
    /// Hosts by name: how each reaches the router.
    pub hosts: BTreeMap<String, HostConfig>,
    /// Configuration every service gets, paths relative to the compose file; replaced by
    /// `--scenario` when `wpg up --walk SCENARIO` runs.
    pub stack: StackFiles,
    /// The Python environment of the services that are Python modules (`python = ...`).
    #[serde(default)]
    pub python: Option<PythonEnv>,
    pub services: BTreeMap<String, ServiceConfig>,
}

/// A virtual environment the launcher creates on first use and keeps up to date: the
/// packages are installed editable (`pip install -e`), so a checkout's changes take effect
/// without a reinstall; it is rebuilt when the package list or a package's `pyproject.toml`
/// changes.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PythonEnv {
    /// Directory of the virtual environment (relative to the compose file).
    pub venv: PathBuf,
    /// Package directories to install (relative to the compose file), each optionally with
    /// extras: `"../clients/python[plot]"`.
    pub packages: Vec<String>,
}

impl PythonEnv {
    /// A package entry split into its directory and its extras suffix (`"[plot]"` or `""`).
    pub fn split(package: &str) -> (&str, &str) {
        match package.find('[') {
            Some(i) if package.ends_with(']') => package.split_at(i),
            _ => (package, ""),
        }
    }
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RouterConfig {
    /// Endpoints the router listens on.
    pub listen: Vec<String>,
    /// Host that runs the router.
    pub host: String,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HostConfig {
    /// The router's endpoint as seen from this host.
    pub router: String,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StackFiles {
    pub robot: PathBuf,
    pub gait: PathBuf,
    pub lateral: PathBuf,
}

/// When a service that exited is started again.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Restart {
    /// Never.
    No,
    /// When it exits with an error or is killed.
    OnFailure,
    /// Whenever it exits (until the launcher stops).
    Always,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServiceConfig {
    /// Program: a file next to the `wpg` executable, a name on PATH, or a path.
    #[serde(default)]
    pub program: Option<String>,
    /// Or a Python module, run as `python -m MODULE` in the compose file's `[python]`
    /// environment.
    #[serde(default)]
    pub python: Option<String>,
    /// Arguments before the ones the launcher adds (stack files, router endpoint).
    #[serde(default)]
    pub args: Vec<String>,
    #[serde(default)]
    pub env: BTreeMap<String, String>,
    /// Services that must be alive (liveliness token seen) before this one starts.
    #[serde(default)]
    pub depends_on: Vec<String>,
    pub restart: Restart,
    /// Host that runs it.
    pub host: String,
    /// Profiles that enable it (`wpg up --sim` enables "sim"); without any it always runs.
    #[serde(default)]
    pub profiles: Vec<String>,
}

impl ServiceConfig {
    /// Whether it runs when the `active` profiles are enabled.
    pub fn enabled(&self, active: &[String]) -> bool {
        self.profiles.is_empty() || self.profiles.iter().any(|p| active.contains(p))
    }
}

/// A compose file, checked: hosts exist, dependencies exist and have no cycle.
#[derive(Clone, Debug)]
pub struct Compose {
    pub path: PathBuf,
    pub file: ComposeFile,
    /// Service names in a dependency-respecting start order.
    pub order: Vec<String>,
}

impl Compose {
    pub fn load(path: &Path) -> Result<Compose, ConfigError> {
        let file: ComposeFile = load(path)?;
        let err = |key: String, msg: String| ConfigError::new(path, key, msg);
        if !file.hosts.contains_key(&file.router.host) {
            return Err(err("router.host".into(), format!("unknown host {:?}", file.router.host)));
        }
        if file.router.listen.is_empty() {
            return Err(err("router.listen".into(), "needs at least one endpoint".into()));
        }
        if let Some(py) = &file.python {
            for p in &py.packages {
                let dir = Path::new(PythonEnv::split(p).0);
                let dir = path.parent().unwrap_or(Path::new(".")).join(dir);
                if !dir.join("pyproject.toml").is_file() {
                    return Err(err(
                        "python.packages".into(),
                        format!("{p:?}: no pyproject.toml in {}", dir.display()),
                    ));
                }
            }
        }
        for (name, s) in &file.services {
            match (&s.program, &s.python) {
                (Some(_), None) => {}
                (None, Some(_)) if file.python.is_some() => {}
                (None, Some(_)) => {
                    return Err(err(
                        format!("services.{name}.python"),
                        "a Python service needs the [python] table (venv, packages)".into(),
                    ));
                }
                _ => {
                    return Err(err(
                        format!("services.{name}"),
                        "give exactly one of `program` and `python`".into(),
                    ));
                }
            }
            if !file.hosts.contains_key(&s.host) {
                return Err(err(
                    format!("services.{name}.host"),
                    format!("unknown host {:?}", s.host),
                ));
            }
            for d in &s.depends_on {
                let Some(dep) = file.services.get(d) else {
                    return Err(err(
                        format!("services.{name}.depends_on"),
                        format!("unknown service {d:?}"),
                    ));
                };
                // Whenever this one runs, its dependency must run too.
                let covered = dep.profiles.is_empty()
                    || (!s.profiles.is_empty()
                        && s.profiles.iter().all(|p| dep.profiles.contains(p)));
                if !covered {
                    return Err(err(
                        format!("services.{name}.depends_on"),
                        format!(
                            "{d:?} runs only with the profile(s) {:?}, {name:?} also without",
                            dep.profiles
                        ),
                    ));
                }
            }
        }
        // Kahn's algorithm; ties broken by name for a stable order.
        let mut order = Vec::new();
        let mut done = BTreeSet::new();
        while done.len() < file.services.len() {
            let ready: Vec<&String> = file
                .services
                .iter()
                .filter(|(n, s)| {
                    !done.contains(*n) && s.depends_on.iter().all(|d| done.contains(d))
                })
                .map(|(n, _)| n)
                .collect();
            if ready.is_empty() {
                let left: Vec<_> =
                    file.services.keys().filter(|n| !done.contains(*n)).cloned().collect();
                return Err(err(
                    "services".into(),
                    format!("dependency cycle among {}", left.join(", ")),
                ));
            }
            for n in ready {
                done.insert(n.clone());
                order.push(n.clone());
            }
        }
        Ok(Compose { path: path.to_owned(), file, order })
    }

    /// A path of the compose file, resolved against its directory.
    pub fn resolve(&self, p: &Path) -> PathBuf {
        self.path.parent().unwrap_or(Path::new(".")).join(p)
    }

    /// The router endpoint services on `host` connect to.
    pub fn router_for(&self, host: &str) -> Option<&str> {
        self.file.hosts.get(host).map(|h| h.router.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_compose_files_load_in_dependency_order() {
        for f in ["compose.toml", "compose.multihost.toml"] {
            let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy").join(f);
            let c = Compose::load(&path).unwrap_or_else(|e| panic!("{e}"));
            let pos = |n: &str| c.order.iter().position(|x| x == n).unwrap();
            for (name, s) in &c.file.services {
                for d in &s.depends_on {
                    assert!(pos(d) < pos(name), "{f}: {d} before {name}");
                }
            }
            // The four gait services always, the simulated robot with the "sim" profile.
            let always: Vec<_> =
                c.order.iter().filter(|n| c.file.services[*n].enabled(&[])).collect();
            assert_eq!(
                always,
                ["lateral", "sync", "wbik", "footstep"]
                    .map(String::from)
                    .iter()
                    .collect::<Vec<_>>(),
                "{f}"
            );
            let sim = &c.file.services["sim"];
            assert!(sim.enabled(&["sim".into()]) && !sim.enabled(&[]), "{f}");
            assert!(c.resolve(&c.file.stack.robot).exists(), "{f}: robot file");
        }
    }

    /// `deploy/compose.toml` with `edit` applied, loaded from a temporary directory beside
    /// the original (relative paths keep resolving).
    fn edited(edit: impl Fn(String) -> String) -> Result<Compose, ConfigError> {
        let deploy = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy");
        let text = std::fs::read_to_string(deploy.join("compose.toml")).unwrap();
        let dir =
            deploy.join(format!("test-{}-{:?}", std::process::id(), std::thread::current().id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("compose.toml");
        std::fs::write(&path, edit(text.replace("\"../", "\"../../"))).unwrap();
        let c = Compose::load(&path);
        std::fs::remove_dir_all(&dir).unwrap();
        c
    }

    fn error_of(edit: impl Fn(String) -> String) -> String {
        match edited(edit) {
            Ok(_) => panic!("the edited compose file loaded"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn the_edit_helper_keeps_a_valid_file_valid() {
        let c = edited(|t| t).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(c.order.len(), c.file.services.len());
    }

    #[test]
    fn a_service_is_a_program_or_a_python_module_not_both() {
        let e = error_of(|t| {
            t.replace("python = \"wpg_sim\"", "python = \"wpg_sim\"\nprogram = \"x\"")
        });
        assert!(e.contains("services.sim") && e.contains("exactly one of"), "{e}");
        let e = error_of(|t| t.replace("program = \"wpg-sync\"", ""));
        assert!(e.contains("services.sync") && e.contains("exactly one of"), "{e}");
    }

    #[test]
    fn a_python_service_needs_the_python_table() {
        let e = error_of(|t| {
            let start = t.find("[python]").unwrap();
            let end = start + t[start..].find("\n\n").unwrap();
            format!("{}{}", &t[..start], &t[end..])
        });
        assert!(e.contains("services.sim.python") && e.contains("[python]"), "{e}");
    }

    #[test]
    fn a_missing_python_package_directory_is_named() {
        let e = error_of(|t| t.replace("services/sim\"", "services/nosuch\""));
        assert!(e.contains("python.packages") && e.contains("nosuch"), "{e}");
    }

    #[test]
    fn an_always_on_service_cannot_depend_on_a_profile_service() {
        let e = error_of(|t| {
            t.replace(
                "depends_on = [\"sync\", \"lateral\", \"wbik\"]",
                "depends_on = [\"sync\", \"lateral\", \"wbik\", \"sim\"]",
            )
        });
        assert!(e.contains("services.footstep.depends_on") && e.contains("profile"), "{e}");
    }

    #[test]
    fn package_extras_are_split_from_the_directory() {
        assert_eq!(PythonEnv::split("../clients/python[plot]"), ("../clients/python", "[plot]"));
        assert_eq!(PythonEnv::split("../services/sim"), ("../services/sim", ""));
    }
}
