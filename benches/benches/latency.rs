//! Tick → joint-positions latency through the whole chain (footstep → sync → lateral → wbik,
//! four processes, a router) over loopback at 100 Hz and at 1 kHz, beside a bare Zenoh
//! ping-pong between two processes measured in the same run, so the chain's cost reads as a
//! ratio. The bench drives the external clock itself: tick k is published at its deadline
//! t0 + k·T (never before the joints of tick k−1 arrived) and timed until its joints arrive;
//! then, with the pipeline still up, as many pings are paced at the same rate. Columns: `lost`
//! ticks without joints, `late` ticks issued over a period after their deadline (the one
//! before was slow), `>T` ticks whose joints took longer than the period T.
//!
//! Needs the release binaries: `cargo build --release --bins`, then
//! `cargo bench -p wpg-benches --bench latency` (add `-- --ticks 2000` for a shorter run).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use wpg_benches::quantile;
use wpg_common::keys::{self, Service};
use wpg_common::msgs::{Command as GaitCommand, CommandKind, Header, JointState, Tick};
use wpg_node::{NodeArgs, PeerWatch, Pub, Sub, now_ns};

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

/// The pong side of the ping: echo every sample back (run as a child of this bench).
async fn pong(endpoint: &str) {
    let session = NodeArgs::peer_of(endpoint).open().await.unwrap();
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

struct Run {
    chain: Stats,
    ping: Stats,
    lost: u64,
    /// Ticks issued more than one period after their deadline (the previous one was slow).
    late: u64,
    /// Ticks whose joints took longer than the tick period.
    over_period: u64,
    /// Each service's last health report: (service, p50, p99 latency from the tick's origin
    /// to its output [µs]).
    hops: Vec<(String, f64, f64)>,
}

async fn measure(scenario: &str, ticks: u64) -> Run {
    let endpoint = free_endpoint();
    let dir = release_dir();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let wpg = dir.join("wpg");
    assert!(wpg.exists(), "{} missing: run `cargo build --release --bins` first", wpg.display());
    let mut up: Child = Command::new(&wpg)
        .args(["up", "--external-clock", "--router", &endpoint, "--scenario", scenario])
        .current_dir(&root)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut pong_child = Command::new(std::env::current_exe().unwrap())
        .env("WPG_BENCH_PONG", &endpoint)
        .stdout(Stdio::null())
        .spawn()
        .unwrap();

    let stack = wpg_common::config::Scenario::load(&root.join(scenario)).unwrap().stack;
    let robot = stack.robot.name.clone();
    let dt = stack.gait.dt;
    let session = NodeArgs::peer_of(&endpoint).open().await.unwrap();
    let peers = PeerWatch::start(&session, &robot).await.unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    while !peers.missing(&Service::PIPELINE).is_empty() {
        assert!(Instant::now() < deadline, "pipeline did not come up");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let joints = Sub::<JointState>::declare(&session, keys::JOINTS.key(&robot)).await.unwrap();
    let mut tick_pub = Pub::<Tick>::declare(&session, keys::CLOCK.key(&robot)).await.unwrap();
    let mut cmd_pub =
        Pub::<GaitCommand>::declare(&session, keys::COMMAND.key(&robot)).await.unwrap();
    let ping_pub = ping_publisher(&session, PING).await;
    let pong_sub = session.declare_subscriber(PONG).await.unwrap();
    let status =
        Sub::<wpg_common::msgs::ServiceStatus>::declare(&session, keys::status_all(&robot))
            .await
            .unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    // The ping reaches its pong before measuring.
    loop {
        ping_pub.put(vec![0u8; 16]).await.unwrap();
        if tokio::time::timeout(Duration::from_millis(200), pong_sub.recv_async()).await.is_ok() {
            break;
        }
    }

    let peers_now: Vec<_> = session.info().peers_zid().await.collect();
    let routers_now: Vec<_> = session.info().routers_zid().await.collect();
    eprintln!(
        "driver session: {} peers and {} routers connected directly",
        peers_now.len(),
        routers_now.len()
    );
    let period = Duration::from_secs_f64(dt);
    let (mut chain, mut ping) =
        (Vec::with_capacity(ticks as usize), Vec::with_capacity(ticks as usize));
    let (mut lost, mut late) = (0u64, 0u64);
    // The chain first, paced at the gait's rate…
    let start = tokio::time::Instant::now();
    for k in 0..ticks {
        let due = start + period * k as u32;
        if tokio::time::Instant::now() > due + period {
            late += 1;
        }
        tokio::time::sleep_until(due).await;
        if k == 0 || k % 4000 == 2000 {
            let kind = if k == 0 { CommandKind::Start } else { CommandKind::Steer { phi: 0.1 } };
            cmd_pub.put(&GaitCommand { robot: robot.clone(), id: k + 1, kind }).unwrap();
        }
        let sent = Instant::now();
        tick_pub.put(&Tick { header: Header::new(&robot, k, dt, now_ns()) }).unwrap();
        loop {
            match tokio::time::timeout(Duration::from_secs(5), joints.recv()).await {
                Ok(Some(Ok(j))) if j.header.tick == k => break,
                Ok(Some(Ok(j))) if j.header.tick > k => {
                    lost += 1;
                    break;
                }
                Ok(_) => continue,
                Err(_) => panic!("tick {k}: no joints within 5 s"),
            }
        }
        chain.push(sent.elapsed().as_secs_f64() * 1e6);
    }
    // …then the bare round trip at the same rate, with the pipeline still up (and idle).
    let start = tokio::time::Instant::now();
    for k in 0..ticks {
        tokio::time::sleep_until(start + period * k as u32).await;
        let t = Instant::now();
        ping_pub.put(vec![0u8; 16]).await.unwrap();
        let _ = pong_sub.recv_async().await;
        ping.push(t.elapsed().as_secs_f64() * 1e6);
    }
    let over_period = chain.iter().filter(|&&us| us > dt * 1e6).count() as u64;
    let mut hops = std::collections::BTreeMap::new();
    while let Some(Ok(st)) = status.try_recv() {
        hops.insert(st.service.clone(), (st.latency_p50_us, st.latency_p99_us));
    }
    let order = ["footstep", "sync", "lateral", "wbik"];
    let hops =
        order.iter().filter_map(|s| hops.get(*s).map(|&(a, b)| (s.to_string(), a, b))).collect();
    session.close().await.unwrap();
    // SIGTERM the launcher: it stops its services.
    let _ = nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(up.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    );
    let _ = up.wait();
    let _ = pong_child.kill();
    let _ = pong_child.wait();
    Run { chain: stats(chain), ping: stats(ping), lost, late, over_period, hops }
}

fn main() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    if let Ok(endpoint) = std::env::var("WPG_BENCH_PONG") {
        rt.block_on(pong(&endpoint));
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
        "tick → joints latency through the chain (4 services + router, loopback), beside a bare ping round trip; {ticks} ticks each"
    );
    println!(
        "{:>7} {:>6} | {:>9} {:>9} {:>9} | {:>9} {:>9} {:>9} | {:>11} {:>5} {:>5} {:>6}",
        "rate",
        "N",
        "chain p50",
        "p99",
        "max",
        "ping p50",
        "p99",
        "max",
        "chain/ping",
        "lost",
        "late",
        ">T"
    );
    for (rate, scenario) in
        [(100, "config/scenarios/hardware_steer10.toml"), (1000, "config/scenarios/walk_1khz.toml")]
    {
        let r = rt.block_on(measure(scenario, ticks));
        let n = if rate == 100 { 200 } else { 2000 };
        println!(
            "{:>5}Hz {:>6} | {:>7.0}µs {:>7.0}µs {:>7.0}µs | {:>7.0}µs {:>7.0}µs {:>7.0}µs | {:>11.2} {:>5} {:>5} {:>6}",
            rate,
            n,
            r.chain.p50,
            r.chain.p99,
            r.chain.max,
            r.ping.p50,
            r.ping.p99,
            r.ping.max,
            r.chain.p50 / r.ping.p50,
            r.lost,
            r.late,
            r.over_period
        );
        let hops: Vec<String> =
            r.hops.iter().map(|(s, a, b)| format!("{s} {a:.0}/{b:.0}")).collect();
        println!(
            "         per service, latency from the tick to its output p50/p99 [µs]: {}",
            hops.join(", ")
        );
        assert_eq!(r.chain.n as u64, ticks);
    }
}
