//! The compose file of `wpg up` (`deploy/*.toml`): which services to run, with which
//! arguments, environment, dependencies and restart policy, on which host, joined through
//! which router endpoint, and which of the pipeline's stages share a process.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde::Deserialize;
use wpg_common::config::{ConfigError, load};
use wpg_common::keys::Service;

/// The program that runs the pipeline's stages (`wpg-stages --stages …`).
pub const STAGES_PROGRAM: &str = "wpg-stages";

/// Whether a service of this name is a stage of the pipeline (run by [`STAGES_PROGRAM`]).
pub fn is_stage(name: &str) -> bool {
    Service::PIPELINE.iter().any(|s| s.name() == name)
}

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
    /// What guards the walk.
    #[serde(default)]
    pub safety: Safety,
    pub services: BTreeMap<String, ServiceConfig>,
}

/// `[safety]` of a compose file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Safety {
    /// When no operator holds the walk (teleop, the Python client, a scenario driver each
    /// hold a lease while they run): "stop" (default) stops it with its normal stopping steps
    /// within one step and refuses starts; "off" lets it go on (a bench, a robot on a gantry).
    #[serde(default)]
    pub deadman: wpg_node::runtime::Deadman,
    /// The deadman's timeout \[ms\] (default 300, 200 to 2000): a holder whose last
    /// heartbeat (every 100 ms) is older no longer holds the walk, whatever link lease its
    /// session announced.
    #[serde(default = "default_deadman_timeout_ms")]
    pub deadman_timeout_ms: u64,
}

fn default_deadman_timeout_ms() -> u64 {
    wpg_node::runtime::DEADMAN_TIMEOUT_MS
}

impl Default for Safety {
    fn default() -> Self {
        Safety { deadman: Default::default(), deadman_timeout_ms: default_deadman_timeout_ms() }
    }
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
    /// Program: a file next to the `wpg` executable, a name on PATH, or a path. Not for the
    /// pipeline's stages (footstep, sync, lateral, wbik), which `wpg-stages` runs.
    #[serde(default)]
    pub program: Option<String>,
    /// Or a Python module, run as `python -m MODULE` in the compose file's `[python]`
    /// environment.
    #[serde(default)]
    pub python: Option<String>,
    /// Stages only: the process it runs in; stages naming the same process share it (one
    /// Zenoh session, messages handed over in the process). Default: a process of its own,
    /// named after the stage.
    #[serde(default)]
    pub process: Option<String>,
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

/// One OS process the launcher runs: a program with one service, or `wpg-stages` with the
/// stages that share it.
#[derive(Clone, Debug, PartialEq)]
pub struct Process {
    pub name: String,
    /// Its services; stages in data-flow order.
    pub services: Vec<String>,
    pub host: String,
    pub restart: Restart,
    pub profiles: Vec<String>,
    /// Services of other processes that must be alive before it starts.
    pub depends_on: Vec<String>,
    /// Arguments before the launcher's (its services' `args`, in order).
    pub args: Vec<String>,
    pub env: BTreeMap<String, String>,
}

impl Process {
    /// Whether it runs the pipeline's stages.
    pub fn runs_stages(&self) -> bool {
        self.services.iter().all(|s| is_stage(s))
    }

    /// Whether it runs when the `active` profiles are enabled.
    pub fn enabled(&self, active: &[String]) -> bool {
        self.profiles.is_empty() || self.profiles.iter().any(|p| active.contains(p))
    }
}

/// A compose file, checked: hosts exist, dependencies exist and have no cycle, the stages
/// sharing a process agree on where and how it runs.
#[derive(Clone, Debug)]
pub struct Compose {
    pub path: PathBuf,
    pub file: ComposeFile,
    /// Its processes in a dependency-respecting start order.
    pub processes: Vec<Process>,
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
        if let Err(e) = wpg_node::runtime::deadman_timeout(file.safety.deadman_timeout_ms) {
            return Err(err("safety.deadman_timeout_ms".into(), e));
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
            let stage = is_stage(name);
            match (&s.program, &s.python) {
                (None, None) if stage => {}
                _ if stage => {
                    return Err(err(
                        format!("services.{name}"),
                        format!(
                            "{name} is a stage of the pipeline, run by {STAGES_PROGRAM}: no `program` or `python`"
                        ),
                    ));
                }
                _ if s.process.is_some() => {
                    return Err(err(
                        format!("services.{name}.process"),
                        "only the pipeline's stages (footstep, sync, lateral, wbik) share processes".into(),
                    ));
                }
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
        let processes = processes(&file).map_err(|(key, msg)| err(key, msg))?;
        Ok(Compose { path: path.to_owned(), file, processes })
    }

    /// The process that runs service `name`.
    pub fn process_of(&self, name: &str) -> Option<&Process> {
        self.processes.iter().find(|p| p.services.iter().any(|s| s == name))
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

/// The services grouped into processes, checked, in a start order that respects the
/// dependencies between processes (Kahn's algorithm, ties broken by name). Errors: (key,
/// message).
fn processes(file: &ComposeFile) -> Result<Vec<Process>, (String, String)> {
    let mut by_name: BTreeMap<String, Process> = BTreeMap::new();
    // Stages in data-flow order, then the other services.
    let stages =
        Service::PIPELINE.iter().map(|s| s.name()).filter(|n| file.services.contains_key(*n));
    let others = file.services.keys().map(String::as_str).filter(|n| !is_stage(n));
    for name in stages.chain(others) {
        let s = &file.services[name];
        let process = s.process.clone().unwrap_or_else(|| name.to_owned());
        match by_name.get_mut(&process) {
            None => {
                by_name.insert(
                    process.clone(),
                    Process {
                        name: process.clone(),
                        services: vec![name.to_owned()],
                        host: s.host.clone(),
                        restart: s.restart,
                        profiles: s.profiles.clone(),
                        depends_on: Vec::new(),
                        args: s.args.clone(),
                        env: s.env.clone(),
                    },
                );
            }
            Some(p) => {
                let key = format!("services.{name}");
                let first = &p.services[0];
                if !is_stage(name) {
                    return Err((
                        key,
                        format!("its name is that of the stages' process {process:?}"),
                    ));
                }
                if p.host != s.host || p.restart != s.restart || p.profiles != s.profiles {
                    return Err((
                        key,
                        format!(
                            "shares process {process:?} with {first}: host, restart and profiles must be the same"
                        ),
                    ));
                }
                for (k, v) in &s.env {
                    if p.env.get(k).is_some_and(|old| old != v) {
                        return Err((
                            format!("{key}.env.{k}"),
                            format!("{first} sets it otherwise in process {process:?}"),
                        ));
                    }
                    p.env.insert(k.clone(), v.clone());
                }
                p.services.push(name.to_owned());
                p.args.extend(s.args.iter().cloned());
            }
        }
    }
    // Dependencies across processes.
    for p in by_name.values_mut() {
        let mut deps: Vec<String> = p
            .services
            .iter()
            .flat_map(|s| file.services[s].depends_on.iter().cloned())
            .filter(|d| !p.services.contains(d))
            .collect();
        deps.sort();
        deps.dedup();
        p.depends_on = deps;
    }
    let owner = |service: &str| {
        by_name.values().find(|p| p.services.iter().any(|s| s == service)).map(|p| p.name.clone())
    };
    let mut order: Vec<Process> = Vec::new();
    let mut done = BTreeSet::new();
    while done.len() < by_name.len() {
        let ready: Vec<String> = by_name
            .values()
            .filter(|p| {
                !done.contains(&p.name)
                    && p.depends_on.iter().all(|d| owner(d).is_some_and(|o| done.contains(&o)))
            })
            .map(|p| p.name.clone())
            .collect();
        if ready.is_empty() {
            let left: Vec<_> = by_name.keys().filter(|n| !done.contains(*n)).cloned().collect();
            return Err((
                "services".into(),
                format!("dependency cycle among the processes {}", left.join(", ")),
            ));
        }
        for n in ready {
            done.insert(n.clone());
            order.push(by_name[&n].clone());
        }
    }
    Ok(order)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A process: its name and its services.
    type Grouping = (&'static str, &'static [&'static str]);

    /// Each shipped file's processes in start order, without the profiles'.
    const SHIPPED: [(&str, &[Grouping]); 4] = [
        ("compose.toml", &[("pipeline", &["footstep", "sync", "lateral", "wbik"])]),
        ("compose.split.toml", &[("body", &["lateral", "wbik"]), ("gait", &["footstep", "sync"])]),
        (
            "compose.per-stage.toml",
            &[
                ("lateral", &["lateral"]),
                ("sync", &["sync"]),
                ("wbik", &["wbik"]),
                ("footstep", &["footstep"]),
            ],
        ),
        (
            "compose.multihost.toml",
            &[("body", &["lateral", "wbik"]), ("gait", &["footstep", "sync"])],
        ),
    ];

    #[test]
    fn shipped_compose_files_group_the_stages_into_processes_in_dependency_order() {
        for (f, expected) in SHIPPED {
            let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy").join(f);
            let c = Compose::load(&path).unwrap_or_else(|e| panic!("{e}"));
            let always: Vec<(&str, Vec<&str>)> = c
                .processes
                .iter()
                .filter(|p| p.enabled(&[]))
                .map(|p| (p.name.as_str(), p.services.iter().map(String::as_str).collect()))
                .collect();
            let expected: Vec<(&str, Vec<&str>)> =
                expected.iter().map(|(n, s)| (*n, s.to_vec())).collect();
            assert_eq!(always, expected, "{f}");
            let pos = |service: &str| {
                c.processes.iter().position(|p| p.services.iter().any(|s| s == service)).unwrap()
            };
            for p in &c.processes {
                for d in &p.depends_on {
                    assert!(pos(d) < pos(&p.services[0]), "{f}: {d} before {}", p.name);
                }
            }
            // The simulated robot runs with the "sim" profile only, after the IK.
            let sim = c.process_of("sim").unwrap();
            assert!(sim.enabled(&["sim".into()]) && !sim.enabled(&[]) && !sim.runs_stages(), "{f}");
            assert!(pos("wbik") < pos("sim"), "{f}");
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
        assert_eq!(c.processes.len(), 2);
    }

    #[test]
    fn a_service_is_a_program_or_a_python_module_not_both() {
        let e = error_of(|t| {
            t.replace("python = \"wpg_sim\"", "python = \"wpg_sim\"\nprogram = \"x\"")
        });
        assert!(e.contains("services.sim") && e.contains("exactly one of"), "{e}");
        let e = error_of(|t| t.replace("python = \"wpg_sim\"", ""));
        assert!(e.contains("services.sim") && e.contains("exactly one of"), "{e}");
    }

    #[test]
    fn a_stage_has_no_program_and_only_stages_share_processes() {
        let e = error_of(|t| t.replace("[services.sync]\n", "[services.sync]\nprogram = \"x\"\n"));
        assert!(e.contains("services.sync") && e.contains("stage of the pipeline"), "{e}");
        let e = error_of(|t| {
            t.replace("python = \"wpg_sim\"", "python = \"wpg_sim\"\nprocess = \"pipeline\"")
        });
        assert!(
            e.contains("services.sim.process") && e.contains("only the pipeline's stages"),
            "{e}"
        );
    }

    #[test]
    fn stages_sharing_a_process_agree_on_host_and_restart() {
        let e = error_of(|t| t.replacen("restart = \"on-failure\"", "restart = \"always\"", 1));
        assert!(e.contains("shares process \"pipeline\"") && e.contains("host, restart"), "{e}");
    }

    #[test]
    fn a_dependency_cycle_between_processes_is_refused() {
        // wbik alone, waiting for the process of footstep, which waits for wbik.
        let e = error_of(|t| {
            t.replacen("process = \"pipeline\"\n", "process = \"ik\"\ndepends_on = [\"sync\"]\n", 1)
        });
        assert!(e.contains("dependency cycle among the processes"), "{e}");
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
    fn the_deadman_timeout_is_checked_with_its_unit() {
        assert_eq!(edited(|t| t).unwrap().file.safety.deadman_timeout_ms, 300);
        let set = |ms: &str| {
            let line = format!("deadman_timeout_ms = {ms}");
            move |t: String| t.replace("deadman_timeout_ms = 300", &line)
        };
        assert_eq!(edited(set("500")).unwrap().file.safety.deadman_timeout_ms, 500);
        for bad in ["0", "60000"] {
            let e = error_of(set(bad));
            assert!(e.contains("safety.deadman_timeout_ms") && e.contains("200 to 2000 ms"), "{e}");
        }
    }

    #[test]
    fn package_extras_are_split_from_the_directory() {
        assert_eq!(PythonEnv::split("../clients/python[plot]"), ("../clients/python", "[plot]"));
        assert_eq!(PythonEnv::split("../services/sim"), ("../services/sim", ""));
    }
}
