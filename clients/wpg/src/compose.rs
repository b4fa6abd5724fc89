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
    pub services: BTreeMap<String, ServiceConfig>,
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
    pub program: String,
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
        for (name, s) in &file.services {
            if !file.hosts.contains_key(&s.host) {
                return Err(err(
                    format!("services.{name}.host"),
                    format!("unknown host {:?}", s.host),
                ));
            }
            for d in &s.depends_on {
                if !file.services.contains_key(d) {
                    return Err(err(
                        format!("services.{name}.depends_on"),
                        format!("unknown service {d:?}"),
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
            assert_eq!(c.order.len(), 4);
            assert!(c.resolve(&c.file.stack.robot).exists(), "{f}: robot file");
        }
    }
}
