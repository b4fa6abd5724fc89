//! The chain latency of the pipeline in each shipped deployment — all four stages in one
//! process (`deploy/compose.toml`), gait | body (`compose.split.toml`), a process per stage
//! (`compose.per-stage.toml`) — at 100 Hz and at 1 kHz, beside a bare Zenoh ping-pong between
//! two processes measured in the same run, so the chain's cost reads as a ratio.
//!
//! Each deployment runs on its own wall clock (the tick scheduler in the footstep stage's
//! process) while the bench walks it (start, then a steering command every 4000 ticks); the
//! scheduler times every tick from issuing it to the IK's joints answering it (in the process
//! when the IK runs there, over the network otherwise) and `wpg up --latency-log` hands the
//! times over at exit. Columns: `lost` ticks whose joints the bench (an outside subscriber)
//! never saw, `late` ticks the scheduler issued over a period after their due time, `>T` ticks
//! whose answer took longer than the period T. The ping is paced at the same rate, between the
//! bench and a child process through a router of the bench's own (the pipeline's lets no
//! foreign key through), while the all-in-one pipeline runs.
//!
//! Two floors are measured in the same run, so the chain's figures read against what this
//! machine allows any code: `compute`, the four stages' own work per tick (the library calls
//! they make, in this process, no transport), and `timer`, how late a thread sleeping to an
//! absolute deadline at the period wakes up (cyclictest's measure; under SCHED_FIFO where
//! permitted). A chain cannot beat compute + timer; a `max` above the period in the `timer`
//! row means no deployment can keep every tick within the period on this machine at that
//! moment.
//!
//! Needs the release binaries: `cargo build --release --bins`, then
//! `cargo bench -p wpg-benches --bench latency` (add `-- --ticks 2000` for a shorter run).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use wpg_benches::quantile;
use wpg_common::keys::{self, Service};
use wpg_common::msgs::{Command as GaitCommand, CommandKind, JointState};
use wpg_node::{NodeArgs, PeerWatch, Pub, Sub};

const PING: &str = "wpg-bench/ping";
const PONG: &str = "wpg-bench/pong";

fn release_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent().and_then(Path::parent).unwrap().to_owned()
}

fn free_endpoint() -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    format!("tcp/127.0.0.1:{}", l.local_addr().unwrap().port())
}

/// A publisher of the ping or the pong, with the QoS of the pipeline's per-tick data
/// (`wpg_node::Pub`): blocking, real-time priority, express.
async fn ping_publisher(
    session: &zenoh::Session,
    key: &'static str,
) -> zenoh::pubsub::Publisher<'static> {
    session
        .declare_publisher(key)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .priority(zenoh::qos::Priority::RealTime)
        .express(true)
        .await
        .unwrap()
}

/// A session of `mode` ("router": listening on `endpoint`, else a client connecting there)
/// without authentication: the bare ping's own router and its two ends, with no access
/// control in the way of what it measures.
async fn plain(mode: &str, endpoint: &str) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    let ends = format!("[\"{endpoint}\"]");
    c.insert_json5("mode", &format!("\"{mode}\"")).unwrap();
    let key = if mode == "router" { "listen/endpoints" } else { "connect/endpoints" };
    c.insert_json5(key, &ends).unwrap();
    c.insert_json5("scouting/multicast/enabled", "false").unwrap();
    zenoh::open(c).await.unwrap()
}

/// The bench's `wpg up`, stopped (SIGTERM, then waited for: it stops its processes, and the
/// scheduler writes its latency log) when dropped, also when a measurement panics, so no
/// pipeline outlives the bench.
struct Launcher(Child);

impl Drop for Launcher {
    fn drop(&mut self) {
        if matches!(self.0.try_wait(), Ok(None)) {
            let pid = nix::unistd::Pid::from_raw(self.0.id() as i32);
            let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
            let _ = self.0.wait();
        }
    }
}

/// The pong side of the ping: echo every sample back (run as a child of this bench).
async fn pong(endpoint: &str) {
    let session = plain("client", endpoint).await;
    let ping = session.declare_subscriber(PING).await.unwrap();
    let back = ping_publisher(&session, PONG).await;
    while let Ok(s) = ping.recv_async().await {
        back.put(s.payload().clone()).await.unwrap();
    }
}

struct Stats {
    p50: f64,
    p99: f64,
    max: f64,
    n: usize,
}

fn stats(mut v: Vec<f64>) -> Stats {
    v.sort_by(f64::total_cmp);
    Stats {
        p50: quantile(&v, 0.5),
        p99: quantile(&v, 0.99),
        max: *v.last().unwrap_or(&f64::NAN),
        n: v.len(),
    }
}

/// What one deployment at one rate gave.
struct Run {
    chain: Stats,
    lost: u64,
    late: u64,
    over_period: u64,
    /// The bare round trip, when measured in this run.
    ping: Option<Stats>,
}

/// Walk `scenario`'s stack in deployment `compose` for `ticks` ticks after a warm-up, on the
/// pipeline's own clock, its processes under SCHED_FIFO with `rt_priority`; with `ping`, then
/// pace as many pings while it still runs.
async fn measure(
    compose: &str,
    scenario: &str,
    ticks: u64,
    ping: bool,
    rt_priority: Option<u8>,
) -> Run {
    const WARMUP: u64 = 500;
    let endpoint = free_endpoint();
    let dir = release_dir();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let wpg = dir.join("wpg");
    assert!(wpg.exists(), "{} missing: run `cargo build --release --bins` first", wpg.display());
    let log = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("wpg-latency.txt");
    let _ = std::fs::remove_file(&log);
    let up = Launcher(
        Command::new(&wpg)
            .args(["up", "--compose", compose, "--router", &endpoint, "--scenario", scenario])
            .arg("--latency-log")
            .arg(&log)
            .args(rt_priority.map(|p| format!("--rt-priority={p}")))
            .current_dir(&root)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let ping_endpoint = free_endpoint();
    let ping_router = match ping {
        true => Some(plain("router", &ping_endpoint).await),
        false => None,
    };
    let mut pong_child = ping.then(|| {
        Command::new(std::env::current_exe().unwrap())
            .env("WPG_BENCH_PONG", &ping_endpoint)
            .stdout(Stdio::null())
            .spawn()
            .unwrap()
    });

    let stack = wpg_common::config::Scenario::load(&root.join(scenario)).unwrap().stack;
    let robot = stack.robot.name.clone();
    let dt = stack.gait.dt;
    let deadline = Instant::now() + Duration::from_secs(120);
    // A client session opens once the launcher's router listens.
    let node = NodeArgs::client_of(&endpoint);
    let session = loop {
        match node.open(wpg_node::auth::OPERATOR).await {
            Ok(s) => break s,
            Err(_) if Instant::now() < deadline => {
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            Err(e) => panic!("{compose}: {e:#}"),
        }
    };
    let peers = PeerWatch::start(&session, &robot).await.unwrap();
    while !peers.missing(&Service::PIPELINE).is_empty() {
        assert!(Instant::now() < deadline, "pipeline did not come up");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let joints = Sub::<JointState>::declare(&session, keys::JOINTS.key(&robot)).await.unwrap();
    let mut cmd_pub =
        Pub::<GaitCommand>::declare(&session, keys::COMMAND.key(&robot)).await.unwrap();
    // The bench holds the walk (the deadman's lease) while it measures.
    let _lease = wpg_node::hold_walk(&session, &robot).await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    // Walk: start, and steer now and then, until the warm-up and `ticks` more have passed.
    let (mut first, mut last, mut lost, mut id) = (None::<u64>, None::<u64>, 0u64, 0u64);
    let mut command = |kind, id: &mut u64| {
        *id += 1;
        cmd_pub.put(&GaitCommand { robot: robot.clone(), id: *id, kind }).unwrap();
    };
    command(CommandKind::Start, &mut id);
    let k0 = loop {
        let j = match tokio::time::timeout(Duration::from_secs(5), joints.recv()).await {
            Ok(Some(Ok(j))) => j,
            Ok(_) => continue,
            Err(_) => panic!("{compose}: no joints within 5 s"),
        };
        let k = j.header.tick;
        let k0 = *first.get_or_insert(k);
        if let Some(l) = last.filter(|&l| k > l + 1) {
            lost += k - l - 1;
        }
        last = Some(last.map_or(k, |l| l.max(k)));
        if (k - k0) % 4000 == 2000 {
            command(CommandKind::Steer { phi: 0.1 }, &mut id);
        }
        if k - k0 >= WARMUP + ticks {
            break k0;
        }
    };
    // A subscriber nobody reads would fill its queue and, per-tick data being sent with
    // blocking congestion control, stall the pipeline: undeclare it before the ping.
    drop(joints);
    let ping = match ping {
        true => Some(ping_pong(&plain("client", &ping_endpoint).await, dt, ticks).await),
        false => None,
    };
    if let Err(e) = session.close().await {
        eprintln!("closing the bench's session: {e}");
    }
    // Stop the launcher: it stops its processes, the scheduler's writes its log.
    drop(up);
    if let Some(c) = pong_child.as_mut() {
        let _ = c.kill();
        let _ = c.wait();
    }
    drop(ping_router);
    let text = std::fs::read_to_string(&log).unwrap_or_else(|e| panic!("{}: {e}", log.display()));
    let _ = std::fs::remove_file(&log);
    let late = text
        .lines()
        .find_map(|l| l.strip_prefix("# late "))
        .and_then(|n| n.parse().ok())
        .expect("the log's late count");
    // The ticks the bench walked, after the warm-up.
    let walked = k0 + WARMUP..k0 + WARMUP + ticks;
    let chain: Vec<f64> = text
        .lines()
        .filter_map(|l| l.split_once(' '))
        .filter_map(|(k, us)| Some((k.parse::<u64>().ok()?, us.parse::<f64>().ok()?)))
        .filter(|(k, _)| walked.contains(k))
        .map(|(_, us)| us)
        .collect();
    assert_eq!(chain.len() as u64, ticks, "{compose}: ticks {walked:?} not all logged");
    let over_period = chain.iter().filter(|&&us| us > dt * 1e6).count() as u64;
    Run { chain: stats(chain), lost, late, over_period, ping }
}

/// `ticks` round trips to the pong child paced at period `dt` \[s\]; their times \[µs\].
async fn ping_pong(session: &zenoh::Session, dt: f64, ticks: u64) -> Stats {
    let ping_pub = ping_publisher(session, PING).await;
    let pong_sub = session.declare_subscriber(PONG).await.unwrap();
    // The ping reaches its pong before measuring.
    loop {
        ping_pub.put(vec![0u8; 16]).await.unwrap();
        if tokio::time::timeout(Duration::from_millis(200), pong_sub.recv_async()).await.is_ok() {
            break;
        }
    }
    while pong_sub.try_recv().ok().flatten().is_some() {}
    let period = Duration::from_secs_f64(dt);
    let mut times = Vec::with_capacity(ticks as usize);
    let start = tokio::time::Instant::now();
    for k in 0..ticks {
        tokio::time::sleep_until(start + period * k as u32).await;
        let t = Instant::now();
        ping_pub.put(vec![0u8; 16]).await.unwrap();
        let _ = pong_sub.recv_async().await;
        times.push(t.elapsed().as_secs_f64() * 1e6);
    }
    stats(times)
}

/// The chain's own work without transport: per tick, the library calls of the four stages
/// (`wpg::offline::Pipeline`, then the IK), timed in this process while walking `scenario`
/// as the deployments walk it (start, a steering command every 4000 ticks), on a thread under
/// SCHED_FIFO at `rt_priority` where given, like the pipeline's processes in the FIFO rows \[µs\].
fn compute_floor(scenario: &'static str, ticks: u64, rt_priority: Option<u8>) -> Stats {
    std::thread::spawn(move || {
        set_fifo(rt_priority);
        compute_times(scenario, ticks)
    })
    .join()
    .map(stats)
    .unwrap()
}

/// Put the calling thread under SCHED_FIFO at `rt_priority`, if given; whether it is now
/// (the table says whether FIFO is permitted here).
fn set_fifo(rt_priority: Option<u8>) -> bool {
    rt_priority.is_some_and(|p| {
        let param = libc::sched_param { sched_priority: i32::from(p) };
        // SAFETY: `param` is valid for the call; the policy applies to this thread only.
        unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 }
    })
}

/// Per-tick times of [`compute_floor`] \[µs\].
fn compute_times(scenario: &str, ticks: u64) -> Vec<f64> {
    const WARMUP: u64 = 500;
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let stack = wpg_common::config::Scenario::load(&root.join(scenario)).unwrap().stack;
    let body = wpg::robot::RobotBody::load(&stack.robot, &stack.robot_path).unwrap();
    let robot = stack.robot.name.clone();
    let mut pipeline = wpg::offline::Pipeline::new(
        &robot,
        stack.gait.clone(),
        &stack.lateral,
        body.gait_geometry().unwrap(),
        stack.robot.multibody.clone(),
    )
    .unwrap();
    let mut ik = wpg::robot::Ik::new(&body, &stack.robot, stack.gait.dt).unwrap();
    let mut times = Vec::with_capacity(ticks as usize);
    let mut commands = vec![GaitCommand { robot: robot.clone(), id: 1, kind: CommandKind::Start }];
    for k in 0..WARMUP + ticks {
        if k % 4000 == 2000 {
            let id = k + 2;
            commands.push(GaitCommand {
                robot: robot.clone(),
                id,
                kind: CommandKind::Steer { phi: 0.1 },
            });
        }
        let t = Instant::now();
        let reference = pipeline.tick(&commands).unwrap();
        let joints = ik.solve(&body, reference);
        let us = t.elapsed().as_secs_f64() * 1e6;
        std::hint::black_box(joints);
        commands.clear();
        if k >= WARMUP {
            times.push(us);
        }
    }
    times
}

/// How late a thread sleeping to absolute deadlines `dt` \[s\] apart wakes up, over `ticks`
/// periods, under SCHED_FIFO at `rt_priority` where given (cyclictest's measure) \[µs\].
fn timer_floor(dt: f64, ticks: u64, rt_priority: Option<u8>) -> Stats {
    std::thread::spawn(move || {
        set_fifo(rt_priority);
        let period = Duration::from_secs_f64(dt);
        let start = Instant::now() + period;
        (0..ticks)
            .map(|k| {
                let due = start + period * k as u32;
                // std's sleep is a relative nanosleep: recompute the rest each time, so a
                // late wake-up shows in this period and does not shift the next deadlines.
                let left = due.saturating_duration_since(Instant::now());
                std::thread::sleep(left);
                Instant::now().saturating_duration_since(due).as_secs_f64() * 1e6
            })
            .collect::<Vec<f64>>()
    })
    .join()
    .map(stats)
    .unwrap()
}

/// The shipped deployments, by compose file.
const DEPLOYMENTS: [(&str, &str); 3] = [
    ("all-in-one", "deploy/compose.toml"),
    ("gait | body", "deploy/compose.split.toml"),
    ("per stage", "deploy/compose.per-stage.toml"),
];

/// Whether this machine lets a process take SCHED_FIFO (probed on a throw-away thread).
fn fifo_permitted() -> bool {
    std::thread::spawn(|| set_fifo(Some(1))).join().unwrap_or(false)
}

/// The priority the pipeline's processes get in the SCHED_FIFO rows.
const RT_PRIORITY: u8 = 20;

fn main() {
    let runtime = tokio::runtime::Runtime::new().unwrap();
    if let Ok(endpoint) = std::env::var("WPG_BENCH_PONG") {
        runtime.block_on(pong(&endpoint));
        return;
    }
    let args: Vec<String> = std::env::args().collect();
    let ticks: u64 = args
        .iter()
        .position(|a| a == "--ticks")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok())
        .unwrap_or(10_000);
    println!(
        "chain latency, tick issued → joints [µs], per deployment (loopback, a router), beside a bare ping round trip; {ticks} ticks each"
    );
    println!(
        "{:>7} {:<12} {:<5} | {:>8} {:>8} {:>8} | {:>5} {:>5} {:>5} | {:>10}",
        "rate", "deployment", "sched", "p50", "p99", "max", "lost", "late", ">T", "p50/ping"
    );
    let fifo = fifo_permitted();
    if !fifo {
        println!("SCHED_FIFO is not permitted here (no CAP_SYS_NICE): default scheduling only");
    }
    // Every deployment with `wpg up --rt-priority`, and the all-in-one one without it too.
    let mut runs: Vec<(&str, &str, Option<u8>)> = Vec::new();
    if fifo {
        runs.extend(DEPLOYMENTS.iter().map(|&(n, c)| (n, c, Some(RT_PRIORITY))));
    }
    runs.extend(DEPLOYMENTS.iter().take(if fifo { 1 } else { 3 }).map(|&(n, c)| (n, c, None)));
    for (rate, scenario) in
        [(100, "config/scenarios/hardware_steer10.toml"), (1000, "config/scenarios/walk_1khz.toml")]
    {
        let mut ping: Option<Stats> = None;
        for (i, &(name, compose, priority)) in runs.iter().enumerate() {
            let r = runtime.block_on(measure(compose, scenario, ticks, i == 0, priority));
            if let Some(p) = r.ping {
                ping = Some(p);
            }
            let bare = ping.as_ref().map_or(f64::NAN, |p| p.p50);
            let sched = if priority.is_some() { "FIFO" } else { "other" };
            println!(
                "{:>5}Hz {:<12} {:<5} | {:>8.0} {:>8.0} {:>8.0} | {:>5} {:>5} {:>5} | {:>10.2}",
                rate,
                name,
                sched,
                r.chain.p50,
                r.chain.p99,
                r.chain.max,
                r.lost,
                r.late,
                r.over_period,
                r.chain.p50 / bare
            );
            assert_eq!(r.chain.n as u64, ticks);
        }
        let floor = |name: &str, sched: &str, s: &Stats| {
            println!(
                "{:>5}Hz {:<12} {:<5} | {:>8.0} {:>8.0} {:>8.0} |",
                rate, name, sched, s.p50, s.p99, s.max
            );
        };
        if let Some(p) = ping {
            floor("bare ping", "other", &p);
        }
        let (sched, priority) = if fifo { ("FIFO", Some(RT_PRIORITY)) } else { ("other", None) };
        floor("compute", sched, &compute_floor(scenario, ticks, priority));
        // The timer floor at 1 kHz only, where the period is tight (at 100 Hz it would add
        // 100 s per row for a floor ten times below the period).
        if rate == 1000 {
            if fifo {
                floor("timer", "FIFO", &timer_floor(1e-3, ticks, Some(RT_PRIORITY)));
            }
            floor("timer", "other", &timer_floor(1e-3, ticks, None));
        }
    }
}
