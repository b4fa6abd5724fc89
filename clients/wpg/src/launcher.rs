//! `wpg up`: a compose-like launcher. Starts a Zenoh router (a session in router mode with
//! the last-value cache), then each service of this host as its own OS process in dependency
//! order, prefixes their logs, restarts crashed services by their policy, and stops
//! everything on Ctrl-C or SIGTERM.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result, anyhow, bail};
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::{Child, Command};
use tokio::sync::watch;
use wpg_common::keys::Service;
use wpg_node::{LastValueCache, PeerWatch};

use crate::acl::TickSource;
use crate::compose::{Compose, Restart};

/// How long a dependency may take to announce itself \[s\] (model loading, the N = 2000 KKT).
const DEPENDENCY_TIMEOUT: Duration = Duration::from_secs(60);
/// Grace period between SIGTERM and SIGKILL when stopping a service.
const STOP_GRACE: Duration = Duration::from_secs(5);

/// How long the router gives a new connection to complete its Zenoh handshake, the
/// authentication included, before it closes it \[ms\] (Zenoh's
/// `transport/unicast/accept_timeout`, default 10 s): how long a socket that never speaks
/// holds a place among the pending connections. A handshake takes two round trips (a few
/// milliseconds on loopback or a LAN).
pub const ACCEPT_TIMEOUT_MS: u64 = 1000;
/// Connections in their handshake at once (Zenoh's `transport/unicast/accept_pending`,
/// default 100): one count for the whole router, over all its endpoints; a connection
/// beyond it is closed as soon as accepted. Every pending connection is a file descriptor:
/// with [`MAX_SESSIONS`] and [`FD_RESERVE`] it must fit in the launcher's file limit.
pub const ACCEPT_PENDING: u64 = 512;
/// Authenticated sessions the router admits at once (Zenoh's
/// `transport/unicast/max_sessions`, default 1000; a deployment has one per process, plus
/// each client).
pub const MAX_SESSIONS: u64 = 256;
/// File descriptors the launcher keeps for itself beside the router's connections: the
/// services' log pipes, Zenoh's own (timers, wakers), the Python environment's setup.
pub const FD_RESERVE: u64 = 128;

/// What to bring up.
#[derive(Clone, Debug)]
pub struct UpOptions {
    pub compose: PathBuf,
    /// Run only this host's share; `None` runs every service here.
    pub host: Option<String>,
    /// Start every service with this scenario's stack instead of the compose file's.
    pub scenario: Option<PathBuf>,
    /// With `scenario`: this robot config instead of the scenario's.
    pub robot: Option<PathBuf>,
    /// Start the footstep service on the external clock.
    pub external_clock: bool,
    /// Replace the compose file's router endpoint (listen and every host's) with this one:
    /// several stacks on one machine, tests.
    pub router: Option<String>,
    /// Profiles to enable: the services with one of them run too.
    pub profiles: Vec<String>,
    /// Arguments added to a service's, by service name (after the launcher's own).
    pub extra_args: BTreeMap<String, Vec<String>>,
    /// Arguments added to every process of pipeline stages (`wpg-stages`).
    pub stage_args: Vec<String>,
}

/// A running set of services.
pub struct Up {
    pub compose: Compose,
    /// The router session when this host runs the router, else a peer session on it.
    pub session: zenoh::Session,
    pub robot: String,
    shutdown: watch::Sender<bool>,
    supervisors: Vec<(crate::compose::Process, tokio::task::JoinHandle<()>)>,
    _cache: Option<LastValueCache>,
}

/// How a service is started.
#[derive(Clone, Debug)]
struct Launch {
    program: PathBuf,
    args: Vec<String>,
    env: BTreeMap<String, String>,
}

/// The program of a service: next to this executable if it is there, else as given.
fn program_path(program: &str) -> PathBuf {
    if program.contains('/') {
        return PathBuf::from(program);
    }
    std::env::current_exe()
        .ok()
        .and_then(|exe| exe.parent().map(|d| d.join(program)))
        .filter(|p| p.exists())
        .unwrap_or_else(|| PathBuf::from(program))
}

fn absolute(p: &Path) -> PathBuf {
    std::fs::canonicalize(p).unwrap_or_else(|_| p.to_owned())
}

impl Up {
    /// Start the router (if this host runs it) and this host's services.
    pub async fn start(opts: &UpOptions) -> Result<Up> {
        let mut compose = Compose::load(&opts.compose)?;
        if let Some(endpoint) = &opts.router {
            compose.file.router.listen = vec![endpoint.clone()];
            for h in compose.file.hosts.values_mut() {
                h.router = endpoint.clone();
            }
        }
        if let Some(h) = &opts.host
            && !compose.file.hosts.contains_key(h)
        {
            bail!(
                "{}: no host {h:?} (hosts: {})",
                opts.compose.display(),
                compose.file.hosts.keys().cloned().collect::<Vec<_>>().join(", ")
            );
        }
        let here = |host: &str| opts.host.as_deref().is_none_or(|h| h == host);
        if opts.robot.is_some() && opts.scenario.is_none() {
            bail!("a robot config replaces a scenario's robot: give the scenario too");
        }
        let stack_args: Vec<String> = match &opts.scenario {
            Some(s) => {
                let mut args = vec!["--scenario".into(), absolute(s).display().to_string()];
                if let Some(r) = &opts.robot {
                    args.extend(["--robot".into(), absolute(r).display().to_string()]);
                }
                args
            }
            None => {
                let f = &compose.file.stack;
                vec![
                    "--robot".into(),
                    absolute(&compose.resolve(&f.robot)).display().to_string(),
                    "--gait".into(),
                    absolute(&compose.resolve(&f.gait)).display().to_string(),
                    "--lateral".into(),
                    absolute(&compose.resolve(&f.lateral)).display().to_string(),
                ]
            }
        };
        let stack = match &opts.scenario {
            Some(s) => {
                let mut scenario = wpg_common::config::Scenario::load(s)?;
                if let Some(r) = &opts.robot {
                    scenario.swap_robot(r)?;
                }
                scenario.stack
            }
            None => {
                let f = &compose.file.stack;
                wpg_common::config::Stack::load(
                    &compose.resolve(&f.robot),
                    &compose.resolve(&f.gait),
                    &compose.resolve(&f.lateral),
                )?
            }
        };
        let robot = stack.robot.name.clone();

        let router_here = here(&compose.file.router.host);
        let (session, cache) = if router_here {
            let mut config = zenoh::Config::default();
            let set = |c: &mut zenoh::Config, k: &str, v: String| {
                c.insert_json5(k, &v).map_err(|e| anyhow!("router config {k}: {e}"))
            };
            set(&mut config, "mode", "\"router\"".into())?;
            set(
                &mut config,
                "listen/endpoints",
                serde_json::to_string(&compose.file.router.listen)?,
            )?;
            set(&mut config, "scouting/multicast/enabled", "false".into())?;
            set(&mut config, "transport/link/tx/lease", wpg_node::LINK_LEASE_MS.to_string())?;
            // Sockets that connect and never speak (no credentials needed for that) are
            // dropped after ACCEPT_TIMEOUT_MS, and it takes ACCEPT_PENDING of them at once
            // to make the router refuse a connection.
            for (key, value) in connection_limits(accept_pending()?) {
                set(&mut config, key, value.to_string())?;
            }
            // TLS links (mutual, by the local CA) on tls/ endpoints.
            let endpoints = compose
                .file
                .router
                .listen
                .iter()
                .chain(compose.file.hosts.values().map(|h| &h.router));
            if endpoints.clone().any(|e| wpg_node::auth::is_tls(e)) {
                let names: Vec<&str> = endpoints.filter_map(|e| endpoint_host(e)).collect();
                wpg_node::auth::ensure_tls(&names)?;
                wpg_node::auth::tls(&mut config, true)?;
            }
            // Only the users of the credentials file get in, and each only to its keys.
            let users = wpg_node::auth::ensure_users(&crate::acl::users(&compose))?;
            set(
                &mut config,
                "transport/auth/usrpwd/dictionary_file",
                serde_json::to_string(&users)?,
            )?;
            let sim = compose.processes.iter().any(|p| {
                p.enabled(&opts.profiles) && p.services.iter().any(|s| s == Service::Sim.name())
            });
            let ticks = match (opts.external_clock, sim) {
                (false, _) => TickSource::Internal,
                (true, true) => TickSource::Simulator,
                (true, false) => TickSource::Operator,
            };
            set(
                &mut config,
                "access_control",
                crate::acl::access_control(&compose, &robot, ticks).to_string(),
            )?;
            set(&mut config, "qos/network", crate::acl::congestion(&compose)?.to_string())?;
            // The slack before the router drops toward a slow reader: 16 batches (the most;
            // ≈ 1 MB, over a second of every message at 1 kHz) of the priority per-tick data
            // use, instead of Zenoh's 2.
            set(&mut config, "transport/link/tx/queue/size/real_time", "16".into())?;
            let session = zenoh::open(config)
                .await
                .map_err(|e| router_start_error(&compose.file.router.listen, &e.to_string()))?;
            eprintln!("{:>9} │ listening on {}", "router", compose.file.router.listen.join(", "));
            let cache = LastValueCache::start(&session).await?;
            (session, Some(cache))
        } else {
            let host = opts.host.as_deref().unwrap_or(&compose.file.router.host);
            let endpoint = compose
                .router_for(host)
                .ok_or_else(|| anyhow!("no router endpoint for host {host}"))?;
            // The launcher of another host drives scenarios: the operator.
            let node = wpg_node::NodeArgs::client_of(endpoint);
            (node.open(wpg_node::auth::OPERATOR).await?, None)
        };
        let peers = PeerWatch::start(&session, &robot).await?;
        let (shutdown, _) = watch::channel(false);
        let mut up =
            Up { compose, session, robot, shutdown, supervisors: Vec::new(), _cache: cache };

        for p in &opts.profiles {
            if !up.compose.file.services.values().any(|s| s.profiles.contains(p)) {
                bail!("{}: no service has the profile {p:?}", opts.compose.display());
            }
        }
        let mut python = None;
        for process in up.compose.processes.clone() {
            if !here(&process.host) || !process.enabled(&opts.profiles) {
                continue;
            }
            for dep in &process.depends_on {
                wait_alive(&peers, Service::from_name(dep), dep, DEPENDENCY_TIMEOUT, None).await?;
            }
            let endpoint = up
                .compose
                .router_for(&process.host)
                .unwrap_or(crate::launcher::DEFAULT_ENDPOINT)
                .to_owned();
            let first = &up.compose.file.services[&process.services[0]];
            let mut launch = if process.runs_stages() {
                Launch {
                    program: program_path(crate::compose::STAGES_PROGRAM),
                    args: [
                        vec!["--stages".into(), process.services.join(",")],
                        opts.stage_args.clone(),
                    ]
                    .concat(),
                    env: process.env.clone(),
                }
            } else {
                match (&first.program, &first.python) {
                    (Some(program), _) => Launch {
                        program: program_path(program),
                        args: Vec::new(),
                        env: process.env.clone(),
                    },
                    (None, Some(module)) => {
                        if python.is_none() {
                            let compose = up.compose.clone();
                            python = Some(
                                tokio::task::spawn_blocking(move || {
                                    crate::python_env::ensure(&compose)
                                })
                                .await??,
                            );
                        }
                        let mut env = process.env.clone();
                        // Log lines as they come, not when a pipe buffer fills.
                        env.insert("PYTHONUNBUFFERED".into(), "1".into());
                        Launch {
                            program: python.clone().expect("set above"),
                            args: vec!["-m".into(), module.clone()],
                            env,
                        }
                    }
                    (None, None) => unreachable!("Compose::load checks a service has a program"),
                }
            };
            launch.args.extend(process.args.iter().cloned());
            launch.args.extend(stack_args.iter().cloned());
            launch.args.extend(["--connect".into(), endpoint]);
            launch.args.extend(["--user".into(), wpg_node::auth::service_user(&process.name)]);
            if process.services.iter().any(|s| s == "footstep") {
                let safety = &up.compose.file.safety;
                launch.args.extend(["--deadman".into(), safety.deadman.name().into()]);
                let timeout = safety.deadman_timeout_ms.to_string();
                launch.args.extend(["--deadman-timeout-ms".into(), timeout]);
                if opts.external_clock {
                    launch.args.extend(["--clock".into(), "external".into()]);
                }
            }
            for service in &process.services {
                launch.args.extend(opts.extra_args.get(service).into_iter().flatten().cloned());
            }
            let handle = tokio::spawn(supervise(
                process.name.clone(),
                process.restart,
                launch,
                up.shutdown.subscribe(),
            ));
            up.supervisors.push((process, handle));
        }
        // Everything this host runs must be up before we report ready.
        for (process, handle) in &up.supervisors {
            for name in &process.services {
                let service = Service::from_name(name);
                wait_alive(&peers, service, name, DEPENDENCY_TIMEOUT, Some(handle)).await?;
            }
        }
        Ok(up)
    }

    /// Stop every service (the tick source first) and close the sessions.
    pub async fn stop(self) -> Result<()> {
        let _ = self.shutdown.send(true);
        for (process, handle) in self.supervisors.into_iter().rev() {
            if let Err(e) = handle.await {
                eprintln!("{:>9} │ supervisor failed: {e}", process.name);
            }
        }
        self.session.close().await.map_err(|e| anyhow!("closing the session: {e}"))?;
        Ok(())
    }
}

/// The router's limits on connections, as Zenoh configuration keys and values, with
/// `pending` connections in their handshake at once.
pub fn connection_limits(pending: u64) -> [(&'static str, u64); 3] {
    [
        ("transport/unicast/accept_timeout", ACCEPT_TIMEOUT_MS),
        ("transport/unicast/accept_pending", pending),
        ("transport/unicast/max_sessions", MAX_SESSIONS),
    ]
}

/// The router's limit of pending connections: [`ACCEPT_PENDING`], with the launcher's soft
/// file limit raised (up to the hard one) to hold them, the sessions and [`FD_RESERVE`];
/// where the hard limit is lower, fewer, and said so.
fn accept_pending() -> Result<u64> {
    let mut limit = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: getrlimit and setrlimit only read or write the struct passed.
    if unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) } != 0 {
        bail!("reading the file limit: {}", std::io::Error::last_os_error());
    }
    let wanted = ACCEPT_PENDING + MAX_SESSIONS + FD_RESERVE;
    if limit.rlim_cur < wanted {
        let raised = libc::rlimit { rlim_cur: wanted.min(limit.rlim_max), ..limit };
        // SAFETY: as above.
        if unsafe { libc::setrlimit(libc::RLIMIT_NOFILE, &raised) } == 0 {
            limit = raised;
        }
    }
    let room = limit.rlim_cur.saturating_sub(MAX_SESSIONS + FD_RESERVE);
    if room < ACCEPT_PENDING {
        if room < 16 {
            bail!(
                "the file limit ({} open files, `ulimit -n`) leaves no room for the router's \
                 connections: it needs {wanted}",
                limit.rlim_cur
            );
        }
        eprintln!(
            "{:>9} │ the file limit ({} open files, `ulimit -n`; {wanted} wanted) holds {room} \
             pending connections instead of {ACCEPT_PENDING}",
            "router", limit.rlim_cur
        );
    }
    Ok(room.min(ACCEPT_PENDING))
}

/// Why the router did not start on `listen`, with what to do when its port is taken (a
/// second `wpg up` on the same machine, or another Zenoh router).
fn router_start_error(listen: &[String], error: &str) -> anyhow::Error {
    if error.contains("Address already in use") {
        anyhow!(
            "the router's endpoint {} is in use: another `wpg up` or Zenoh router is running on \
             this machine. Stop it (Ctrl-C where it runs; `wpg status` shows a running \
             pipeline), or start this one on another port: `wpg up … --router \
             tcp/127.0.0.1:7557` (clients then take `--connect tcp/127.0.0.1:7557`).\n({error})",
            listen.join(", ")
        )
    } else {
        anyhow!("starting the router on {listen:?}: {error}")
    }
}

/// The host of an endpoint (`tls/192.168.1.10:7447` → `192.168.1.10`; `[::1]` → `::1`),
/// for the router's certificate; `None` for a wildcard address.
fn endpoint_host(endpoint: &str) -> Option<&str> {
    let (_, address) = endpoint.split_once('/')?;
    let (host, _) = address.rsplit_once(':')?;
    let host = host.trim_start_matches('[').trim_end_matches(']');
    (!host.is_empty() && host != "0.0.0.0" && host != "::").then_some(host)
}

/// Default endpoint when a host has none.
pub const DEFAULT_ENDPOINT: &str = wpg_node::DEFAULT_ROUTER;

/// Wait for `service`'s liveliness token; with its `supervisor`, fail as soon as that gave up
/// (the service exited for good before announcing itself).
async fn wait_alive(
    peers: &PeerWatch,
    service: Option<Service>,
    name: &str,
    timeout: Duration,
    supervisor: Option<&tokio::task::JoinHandle<()>>,
) -> Result<()> {
    let Some(service) = service else {
        // Not one of the pipeline services: there is no token to wait for.
        return Ok(());
    };
    let deadline = tokio::time::Instant::now() + timeout;
    while !peers.alive().contains(&service) {
        if supervisor.is_some_and(|h| h.is_finished()) {
            bail!("{name} exited before announcing itself (its log above says why)");
        }
        if tokio::time::Instant::now() > deadline {
            bail!("{name} did not announce itself within {} s", timeout.as_secs());
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    Ok(())
}

/// Copy a child's output lines to our stderr, prefixed with its name.
fn prefix_lines(name: Arc<str>, out: impl tokio::io::AsyncRead + Unpin + Send + 'static) {
    tokio::spawn(async move {
        let mut lines = BufReader::new(out).lines();
        while let Ok(Some(line)) = lines.next_line().await {
            eprintln!("{name:>9} │ {line}");
        }
    });
}

fn spawn(name: &str, launch: &Launch) -> Result<Child> {
    let mut cmd = Command::new(&launch.program);
    cmd.args(&launch.args)
        .envs(&launch.env)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .kill_on_drop(true);
    // If the launcher dies (even by SIGKILL) its services get SIGTERM and shut down, instead
    // of running on as orphans nobody can stop. The signal follows the thread that forked:
    // a Tokio worker, which lives as long as the launcher.
    let launcher = std::process::id();
    // SAFETY: between fork and exec only async-signal-safe calls (prctl, getppid, _exit).
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The launcher died before the prctl: do not start at all.
            if libc::getppid() as u32 != launcher {
                libc::_exit(1);
            }
            Ok(())
        });
    }
    let mut child = cmd.spawn().with_context(|| {
        format!(
            "starting {name}: {} (build the services with `cargo build --release --bins`)",
            launch.program.display()
        )
    })?;
    let label: Arc<str> = Arc::from(name);
    if let Some(o) = child.stdout.take() {
        prefix_lines(label.clone(), o);
    }
    if let Some(e) = child.stderr.take() {
        prefix_lines(label, e);
    }
    Ok(child)
}

/// SIGTERM, then SIGKILL after the grace period.
async fn terminate(name: &str, child: &mut Child) {
    if let Some(pid) = child.id() {
        let _ = nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(pid as i32),
            nix::sys::signal::Signal::SIGTERM,
        );
        match tokio::time::timeout(STOP_GRACE, child.wait()).await {
            Ok(Ok(status)) => eprintln!("{name:>9} │ stopped ({status})"),
            _ => {
                eprintln!("{name:>9} │ did not stop within {} s: killing", STOP_GRACE.as_secs());
                let _ = child.kill().await;
            }
        }
    }
}

/// Run one service until shutdown, restarting it by its policy.
async fn supervise(
    name: String,
    restart: Restart,
    launch: Launch,
    mut shutdown: watch::Receiver<bool>,
) {
    let mut backoff = Duration::from_millis(250);
    loop {
        let mut child = match spawn(&name, &launch) {
            Ok(c) => c,
            Err(e) => {
                eprintln!("{name:>9} │ {e:#}");
                return;
            }
        };
        eprintln!("{name:>9} │ started (pid {})", child.id().unwrap_or(0));
        let started = tokio::time::Instant::now();
        let status = tokio::select! {
            s = child.wait() => s,
            _ = shutdown.changed() => {
                terminate(&name, &mut child).await;
                return;
            }
        };
        let failed = !status.as_ref().is_ok_and(|s| s.success());
        eprintln!(
            "{name:>9} │ exited: {}",
            status.map_or_else(|e| e.to_string(), |s| s.to_string())
        );
        let again = match restart {
            Restart::No => false,
            Restart::OnFailure => failed,
            Restart::Always => true,
        };
        if !again || *shutdown.borrow() {
            return;
        }
        if started.elapsed() > Duration::from_secs(10) {
            backoff = Duration::from_millis(250);
        }
        eprintln!("{name:>9} │ restarting in {} ms ({:?} policy)", backoff.as_millis(), restart);
        tokio::select! {
            _ = tokio::time::sleep(backoff) => {},
            _ = shutdown.changed() => return,
        }
        backoff = (backoff * 2).min(Duration::from_secs(5));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_connection_limits_are_zenoh_keys_and_replace_its_defaults() {
        let mut config = zenoh::Config::default();
        let defaults = ["10000", "100", "1000"];
        for ((key, value), default) in connection_limits(300).into_iter().zip(defaults) {
            assert_eq!(config.get_json(key).unwrap(), default, "{key}");
            config.insert_json5(key, &value.to_string()).unwrap();
            assert_eq!(config.get_json(key).unwrap(), value.to_string(), "{key}");
        }
        assert_eq!(config.get_json("transport/unicast/accept_pending").unwrap(), "300");
        // A misspelt key is an error, not ignored.
        let e = config.insert_json5("transport/unicast/accept_pendings", "300").unwrap_err();
        eprintln!("{e}");
        assert!(config.get_json("transport/unicast/accept_pendings").is_err());
    }
}
