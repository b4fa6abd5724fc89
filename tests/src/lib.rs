//! Helpers of the end-to-end tests: locating the built binaries, free loopback ports,
//! launcher processes whose output is captured, and CSV comparison.
//!
//! The binaries are the workspace's, in the same target directory as the test executable:
//! `cargo build --workspace --all-targets` (what the test command `tests/run` does) or
//! `cargo build --bins` puts them there.

use std::io::{BufRead, BufReader};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The repository root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").canonicalize().expect("repository root")
}

/// A built binary of the workspace (`wpg`, `wpg-stages`), next to the test executable's
/// `deps/` directory.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable");
    let dir = exe.parent().and_then(Path::parent).expect("target profile directory");
    let p = dir.join(name);
    assert!(
        p.exists(),
        "{} is missing: run `cargo build --workspace --all-targets` first (tests/run does)",
        p.display()
    );
    p
}

/// A TCP endpoint on a free loopback port.
pub fn free_endpoint() -> String {
    let l = TcpListener::bind("127.0.0.1:0").expect("bind");
    let port = l.local_addr().expect("addr").port();
    format!("tcp/127.0.0.1:{port}")
}

/// A session as `user` with the router at `endpoint` (with Zenoh id `id`, if given), once
/// the launcher starting it has written the user's credentials (on a fresh machine, the
/// test's `wpg up` does) and its router listens: tried every 100 ms for up to 90 s.
pub fn session_when_up(endpoint: &str, user: &str, id: Option<&str>) -> zenoh::Session {
    use zenoh::Wait;
    let deadline = Instant::now() + Duration::from_secs(90);
    loop {
        if let Ok(mut config) = wpg_node::NodeArgs::client_of(endpoint).config(user) {
            if let Some(id) = id {
                config.insert_json5("id", &format!("\"{id}\"")).expect("a Zenoh id");
            }
            if let Ok(s) = zenoh::open(config).wait() {
                return s;
            }
        }
        assert!(Instant::now() < deadline, "no router at {endpoint} within 90 s");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// A fresh scratch directory, `<target>/<profile>/e2e/<name>`: kept after a failure for a
/// look, replaced by the next run of the same test (never accumulating in the system's temp).
pub fn scratch(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable");
    let profile = exe.parent().and_then(Path::parent).expect("target profile directory");
    let d = profile.join("e2e").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch dir");
    d
}

/// A process whose stdout and stderr lines are collected.
pub struct Proc {
    pub child: Child,
    pub lines: Arc<Mutex<Vec<String>>>,
    /// Its output streams not yet read to their end.
    open: Arc<std::sync::atomic::AtomicUsize>,
}

impl Proc {
    /// Start `program args…` in the repository root.
    pub fn spawn(program: &Path, args: &[&str]) -> Proc {
        Proc::spawn_env(program, args, &[])
    }

    /// [`Proc::spawn`] with environment variables set (`Some`) or removed (`None`).
    pub fn spawn_env(program: &Path, args: &[&str], env: &[(&str, Option<&Path>)]) -> Proc {
        let mut command = Command::new(program);
        for (name, value) in env {
            match value {
                Some(v) => command.env(name, v),
                None => command.env_remove(name),
            };
        }
        let mut child = command
            .args(args)
            .current_dir(root())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("starting {}: {e}", program.display()));
        let lines = Arc::new(Mutex::new(Vec::new()));
        let open = Arc::new(std::sync::atomic::AtomicUsize::new(2));
        for stream in [
            child.stdout.take().map(|s| Box::new(s) as Box<dyn std::io::Read + Send>),
            child.stderr.take().map(|s| Box::new(s) as Box<dyn std::io::Read + Send>),
        ]
        .into_iter()
        .flatten()
        {
            let (lines, open) = (lines.clone(), open.clone());
            std::thread::spawn(move || {
                for line in BufReader::new(stream).lines().map_while(Result::ok) {
                    lines.lock().unwrap().push(line);
                }
                open.fetch_sub(1, std::sync::atomic::Ordering::SeqCst);
            });
        }
        Proc { child, lines, open }
    }

    /// Wait until a line contains `needle`; panics with the output after `timeout`, or as
    /// soon as the process has exited and its output is read to the end without one.
    pub fn wait_for(&self, needle: &str, timeout: Duration) -> String {
        let deadline = Instant::now() + timeout;
        loop {
            // Whether everything it will ever print is in: checked before the lines are.
            let ended = self.open.load(std::sync::atomic::Ordering::SeqCst) == 0;
            if let Some(l) = self.lines.lock().unwrap().iter().find(|l| l.contains(needle)) {
                return l.clone();
            }
            assert!(
                Instant::now() < deadline && !ended,
                "no line with {needle:?} {}:\n{}",
                if ended {
                    "before its output ended".to_owned()
                } else {
                    format!("within {timeout:?}")
                },
                self.output()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Everything printed so far.
    pub fn output(&self) -> String {
        self.lines.lock().unwrap().join("\n")
    }

    /// Wait for the process to exit by itself.
    pub fn wait(&mut self, timeout: Duration) -> std::process::ExitStatus {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.child.try_wait().expect("try_wait") {
                return s;
            }
            assert!(
                Instant::now() < deadline,
                "did not exit within {timeout:?}:\n{}",
                self.output()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// SIGTERM, then wait.
    pub fn terminate(&mut self, timeout: Duration) -> std::process::ExitStatus {
        let pid = nix::unistd::Pid::from_raw(self.child.id() as i32);
        let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
        self.wait(timeout)
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let pid = nix::unistd::Pid::from_raw(self.child.id() as i32);
            let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
            let deadline = Instant::now() + Duration::from_secs(8);
            while Instant::now() < deadline && matches!(self.child.try_wait(), Ok(None)) {
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The pid a launcher printed for service `name` ("name │ started (pid N)"), the latest one.
pub fn service_pid(p: &Proc, name: &str) -> Option<i32> {
    let needle = format!("{name} │ started (pid ");
    p.lines.lock().unwrap().iter().rev().find_map(|l| {
        let i = l.find(&needle)?;
        l[i + needle.len()..].trim_end_matches(')').parse().ok()
    })
}

/// Compare two CSV files; on a difference, say where.
pub fn assert_same_file(a: &Path, b: &Path) {
    let ta = std::fs::read_to_string(a).unwrap_or_else(|e| panic!("{}: {e}", a.display()));
    let tb = std::fs::read_to_string(b).unwrap_or_else(|e| panic!("{}: {e}", b.display()));
    if ta != tb {
        let (la, lb): (Vec<_>, Vec<_>) = (ta.lines().collect(), tb.lines().collect());
        let first = la.iter().zip(&lb).position(|(x, y)| x != y).unwrap_or(la.len().min(lb.len()));
        panic!(
            "{} and {} differ ({} vs {} lines), first at line {}:\n  {}\n  {}",
            a.display(),
            b.display(),
            la.len(),
            lb.len(),
            first + 1,
            la.get(first).unwrap_or(&"<end>"),
            lb.get(first).unwrap_or(&"<end>")
        );
    }
}

/// TCP ports process `pid` listens on (IPv4 and IPv6), from `/proc`: its socket inodes
/// matched against the kernel's tables of listening sockets.
pub fn listening_ports(pid: i32) -> Vec<u16> {
    let inodes: std::collections::BTreeSet<String> = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .map(|d| {
            d.filter_map(|e| std::fs::read_link(e.ok()?.path()).ok())
                .filter_map(|l| {
                    let l = l.to_string_lossy().into_owned();
                    Some(l.strip_prefix("socket:[")?.strip_suffix(']')?.to_owned())
                })
                .collect()
        })
        .unwrap_or_default();
    let mut ports = Vec::new();
    for table in ["tcp", "tcp6"] {
        let text = std::fs::read_to_string(format!("/proc/{pid}/net/{table}")).unwrap_or_default();
        for line in text.lines().skip(1) {
            let f: Vec<&str> = line.split_whitespace().collect();
            // local_address, state 0A = LISTEN, inode
            if f.len() > 9
                && f[3] == "0A"
                && inodes.contains(f[9])
                && let Some(port) =
                    f[1].rsplit(':').next().and_then(|p| u16::from_str_radix(p, 16).ok())
            {
                ports.push(port);
            }
        }
    }
    ports.sort_unstable();
    ports.dedup();
    ports
}

/// `wpg sim --scenario SCENARIO --ik` into `out`: the offline run, with its recording
/// `walk.mcap` (the name `wpg up --walk --record` gives its own).
pub fn offline(scenario: &str, out: &Path) {
    let mcap = out.join("walk.mcap");
    let mut p = Proc::spawn(
        &bin("wpg"),
        &[
            "sim",
            "--scenario",
            scenario,
            "--ik",
            "--no-plots",
            "--out",
            out.to_str().unwrap(),
            "--mcap",
            mcap.to_str().unwrap(),
        ],
    );
    assert!(p.wait(Duration::from_secs(120)).success(), "{}", p.output());
}

/// The run files of `a` and `b` are the same, byte for byte.
pub fn same_files(a: &Path, b: &Path) {
    for f in ["trajectory.csv", "footsteps.csv", "joints.csv"] {
        assert_same_file(&a.join(f), &b.join(f));
    }
}

/// The 3D scene of recording `path`: every message on the Foxglove topics (link and reference
/// frames, the robot's geometry, the gait scene) as (topic, log time \[ns\], bytes), sorted.
/// The JSON channels are left out: their headers carry each run's wall-clock origin.
pub fn scene_messages(path: &Path) -> Vec<(String, u64, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut scene: Vec<_> = mcap::MessageStream::new(&bytes)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .map(|m| m.unwrap_or_else(|e| panic!("{}: {e}", path.display())))
        .filter(|m| m.channel.topic.starts_with('/'))
        .map(|m| (m.channel.topic.clone(), m.log_time, m.data.into_owned()))
        .collect();
    scene.sort_unstable();
    scene
}

/// The ticks recording `path` holds the pipeline head's output of more than once (the gait
/// state, on its JSON channel), as log times: the ticks the scheduler sent again (an answer
/// over 200 ms late, which a loaded machine makes; the unanswered tick at a resume), whose
/// outputs every stage publishes again, the same bytes.
pub fn resent_ticks(path: &Path) -> std::collections::BTreeSet<u64> {
    use wpg_common::keys::GAIT_STATE;
    let head = format!("/{}/{}", GAIT_STATE.service, GAIT_STATE.name);
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut seen = std::collections::BTreeSet::new();
    let mut again = std::collections::BTreeSet::new();
    for m in mcap::MessageStream::new(&bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    {
        let m = m.unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        if m.channel.topic.ends_with(&head) && !seen.insert(m.log_time) {
            again.insert(m.log_time);
        }
    }
    again
}

/// Recordings `a` (of the offline run) and `b` (of a networked one) show the same scene,
/// message for message: the same messages, and in `b` besides only copies, byte for byte, of
/// the messages of ticks the scheduler sent again ([`resent_ticks`]): how often that happens
/// is the machine's, not the pipeline's.
pub fn same_scene(a: &Path, b: &Path) {
    let (sa, mut sb) = (scene_messages(a), scene_messages(b));
    assert!(sa.windows(2).all(|w| w[0] != w[1]), "{}: a message repeated offline", a.display());
    let resent = resent_ticks(b);
    // Messages of `b` that repeat the one before, at a tick not sent again.
    let stray: Vec<u64> = (sb.windows(2).filter(|w| w[0] == w[1]).map(|w| w[0].1))
        .filter(|ns| !resent.contains(ns))
        .collect();
    assert!(
        stray.is_empty(),
        "{}: messages repeated at log times {stray:?}, where no tick was sent again \
         (sent again: {resent:?})",
        b.display()
    );
    sb.dedup();
    if let Some(i) = (0..sa.len().max(sb.len())).find(|&i| sa.get(i) != sb.get(i)) {
        let show = |m: Option<&(String, u64, Vec<u8>)>| {
            m.map_or("<end>".into(), |(t, ns, d)| format!("{t} at {ns} ns, {} bytes", d.len()))
        };
        panic!(
            "{} and {} differ ({} vs {} scene messages), first at {i}: {} vs {}",
            a.display(),
            b.display(),
            sa.len(),
            sb.len(),
            show(sa.get(i)),
            show(sb.get(i))
        );
    }
    assert!(!sa.is_empty(), "{}: no scene", a.display());
}

/// `wpg up --compose COMPOSE --walk SCENARIO` on the external lockstep clock, recording into
/// `net`.
pub fn walk_recorded(compose: &str, scenario: &str, net: &Path, endpoint: &str) -> Proc {
    let net = net.to_str().unwrap();
    Proc::spawn(
        &bin("wpg"),
        &[
            "up",
            "--compose",
            compose,
            "--walk",
            scenario,
            "--external-clock",
            "--record",
            net,
            "--router",
            endpoint,
        ],
    )
}

/// How long `wpg up` may take to bring its services up on a loaded machine.
pub const STARTUP: Duration = Duration::from_secs(90);
/// The robot of `wpg up` as shipped (`deploy/compose.toml`).
pub const ROBOT: &str = "humanoid28";

/// `wpg up --router ENDPOINT`, once all its services are up.
pub fn up(endpoint: &str) -> Proc {
    let up = Proc::spawn(&bin("wpg"), &["up", "--router", endpoint]);
    up.wait_for("all services of robot humanoid28 are up", STARTUP);
    up
}

/// `wpg teleop --start`: the walk started and held (the deadman's lease) by it.
pub fn hold_walk(endpoint: &str) -> Proc {
    let holder = Proc::spawn(&bin("wpg"), &["teleop", "--start", "--connect", endpoint]);
    holder.wait_for("holding the walk", Duration::from_secs(30));
    holder
}

/// A session as `user` with the router at `endpoint`, which is up.
pub fn session(endpoint: &str, user: &str) -> zenoh::Session {
    use zenoh::Wait;
    wpg_node::NodeArgs::client_of(endpoint)
        .config(user)
        .and_then(|c| zenoh::open(c).wait().map_err(|e| anyhow::anyhow!("{e}")))
        .unwrap_or_else(|e| panic!("opening a session as {user}: {e:#}"))
}

/// What a watching session saw of [`ROBOT`]'s walk.
#[derive(Default)]
pub struct Seen {
    /// Every tick, on any of the keys watched: the forged ones too.
    pub ticks: std::collections::BTreeSet<u64>,
    /// The gait states by tick: when the clock issued the tick (its origin stamp \[ns\]) and
    /// the walking state.
    pub gait: std::collections::BTreeMap<u64, (u64, wpg_common::msgs::WalkState)>,
    /// The joints (the end of the chain) by tick: the tick's origin stamp \[ns\].
    pub joints: std::collections::BTreeMap<u64, u64>,
}

impl Seen {
    /// The tick the clock had issued last at wall-clock time `ns` (when a signal was sent),
    /// by the gait states' origin stamps: the same tick whatever delays their delivery had.
    pub fn tick_at(&self, ns: u64) -> u64 {
        let issued = self.gait.iter().rev().find(|(_, (origin, _))| *origin <= ns);
        issued.map(|(&tick, _)| tick).expect("gait states issued before the signal")
    }

    /// The newest tick of the joints seen.
    pub fn newest_joints(&self) -> u64 {
        *self.joints.keys().next_back().expect("joints seen")
    }
}

/// Every tick seen on `wpg/{ROBOT}/**` by a watching session (the forged ones too), and the
/// gait states and joints with their stamps.
pub fn watch_ticks(s: &zenoh::Session) -> (zenoh::pubsub::Subscriber<()>, Arc<Mutex<Seen>>) {
    use wpg_common::keys;
    use wpg_common::msgs::{CartesianRef, GaitState, JointState, Stamped, Tick};
    use wpg_common::wire;
    use zenoh::Wait;
    let seen = Arc::new(Mutex::new(Seen::default()));
    let s2 = seen.clone();
    let key = format!("{}/{ROBOT}/**", keys::ROOT);
    let sub = s
        .declare_subscriber(key)
        .callback(move |sample| {
            let bytes = sample.payload().to_bytes();
            let key = sample.key_expr().as_str();
            let mut seen = s2.lock().unwrap();
            let tick = if key == keys::REFERENCE.key(ROBOT) {
                wire::decode::<CartesianRef>(&bytes).ok().map(|m| m.header().tick)
            } else if key == keys::JOINTS.key(ROBOT) {
                wire::decode::<JointState>(&bytes).ok().map(|m| {
                    seen.joints.insert(m.header.tick, m.header.origin_ns);
                    m.header.tick
                })
            } else if key == keys::GAIT_STATE.key(ROBOT) {
                wire::decode::<GaitState>(&bytes).ok().map(|m| {
                    seen.gait.insert(m.header.tick, (m.header.origin_ns, m.sagittal.state));
                    m.header.tick
                })
            } else if key == keys::CLOCK.key(ROBOT) {
                wire::decode::<Tick>(&bytes).ok().map(|m| m.header.tick)
            } else {
                None
            };
            if let Some(t) = tick {
                seen.ticks.insert(t);
            }
        })
        .wait()
        .unwrap();
    (sub, seen)
}

/// The rates \[Hz\] the clock issued `ticks` (tick, origin stamp \[ns\]) at, by the stamps it
/// gave them, not by when they arrived here: on average, and typically (the median period),
/// which a stall of a loaded machine leaves alone (a tick issued late restarts the schedule
/// from it, the ticks missed are not caught up with) while a clock frozen or slowed by the
/// walk's inputs moves it. A burst of catching up moves both.
pub fn clock_rates(ticks: &[(u64, u64)]) -> (f64, f64) {
    let ((t0, o0), (t1, o1)) = (ticks[0], ticks[ticks.len() - 1]);
    let average = (t1 - t0) as f64 / ((o1 - o0) as f64 * 1e-9);
    let mut periods: Vec<f64> = ticks
        .windows(2)
        .map(|w| (w[1].1 - w[0].1) as f64 * 1e-9 / (w[1].0 - w[0].0) as f64)
        .collect();
    periods.sort_by(f64::total_cmp);
    (average, 1.0 / periods[periods.len() / 2])
}

/// The tick log line `line` names right after `before` ("... at tick 240 ...").
pub fn tick_after(line: &str, before: &str) -> u64 {
    let after = line.split(before).nth(1).unwrap_or_else(|| panic!("no {before:?} in {line:?}"));
    let digits: String = after.chars().take_while(char::is_ascii_digit).collect();
    digits.parse().unwrap_or_else(|_| panic!("no tick after {before:?} in {line:?}"))
}

/// Put `command` as `session` every 250 ms (a put before the new session's routes are known
/// is lost) until `acks` has its acknowledgement, for up to 30 s.
pub fn request(
    session: &zenoh::Session,
    acks: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    command: &wpg_common::msgs::Command,
) -> wpg_common::msgs::CommandAck {
    use wpg_common::{keys, wire};
    use zenoh::Wait;
    let deadline = Instant::now() + Duration::from_secs(30);
    while Instant::now() < deadline {
        session.put(keys::COMMAND.key(ROBOT), wire::encode(command)).wait().unwrap();
        while let Ok(Some(sample)) = acks.recv_timeout(Duration::from_millis(250)) {
            let a: wpg_common::msgs::CommandAck =
                wire::decode(&sample.payload().to_bytes()).unwrap();
            if a.id == command.id {
                return a;
            }
        }
    }
    panic!("no acknowledgement of {command:?} within 30 s");
}
