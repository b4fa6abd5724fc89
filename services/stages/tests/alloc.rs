//! The all-in-one pipeline's per-tick path allocates nothing of its own: 10⁴ walking ticks of
//! the four co-located stages (real Zenoh sessions, every output published over TCP to a
//! second session that subscribes to all of it), allocations counted on the ticking thread.
//!
//! What remains is Zenoh's: a put copies the encoded bytes into a `ZBytes` of its own and
//! allocates inside the transport. That share is measured by an independent route, putting
//! the same five messages of one tick (gait state, preview window, Cartesian reference,
//! joints, snapshot) on bare publishers; a steady tick must cost exactly that (the median
//! tick). Ticks with more are the rare events, printed and bounded: a landing's log line, a
//! health report, Zenoh's queue when a put finds it busy.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::Path;
use std::time::Duration;

use wpg_common::config::Scenario;
use wpg_common::keys;
use wpg_common::msgs::{
    CartesianRef, Command, CommandKind, GaitState, Header, JointState, LateralInput, Snapshot,
    Tick, WalkState,
};
use wpg_common::wire::Message;
use wpg_node::Pub;
use wpg_node::runtime::{RunnerOptions, Sink};
use wpg_node::zenoh::{self, Session};
use wpg_stages::StageName;

/// Counts the allocations of the threads that switched counting on.
struct Counting;

thread_local! {
    static COUNT: Cell<Option<u64>> = const { Cell::new(None) };
}

fn count_one() {
    let _ = COUNT.try_with(|c| {
        if let Some(n) = c.get() {
            c.set(Some(n + 1));
        }
    });
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_one();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_one();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations this thread makes while running `f`.
fn allocations<T>(f: impl FnOnce() -> T) -> (T, u64) {
    COUNT.with(|c| c.set(Some(0)));
    let out = f();
    let n = COUNT.with(|c| c.replace(None)).expect("counting");
    (out, n)
}

/// Per-put allocations of `msg` on a bare publisher: the median of 200 puts.
async fn put_cost<M: Message>(session: &Session, key: String, msg: &M) -> u64 {
    let mut publisher = Pub::<M>::declare(session, key).await.unwrap();
    publisher.put(msg).unwrap(); // first put: routes computed
    let mut costs: Vec<u64> =
        (0..200).map(|_| allocations(|| publisher.put(msg).unwrap()).1).collect();
    costs.sort_unstable();
    costs[costs.len() / 2]
}

/// A subscriber that keeps only the newest sample.
type Newest = zenoh::pubsub::Subscriber<zenoh::handlers::RingChannelHandler<zenoh::sample::Sample>>;

async fn newest_of(session: &Session, key: String) -> Newest {
    let ring = zenoh::handlers::RingChannel::new(1);
    session.declare_subscriber(key).with(ring).await.unwrap()
}

/// The newest message `sub` received.
fn newest<M: Message>(sub: &Newest) -> M {
    let sample = sub.try_recv().unwrap().expect("a message was published");
    wpg_common::wire::decode(&sample.payload().to_bytes()).expect("decodes")
}

fn session_config(listen: Option<&str>, connect: Option<&str>) -> zenoh::Config {
    let mut c = zenoh::Config::default();
    c.insert_json5("scouting/multicast/enabled", "false").unwrap();
    let list = |e: Option<&str>| format!("[{}]", e.map(|e| format!("\"{e}\"")).unwrap_or_default());
    c.insert_json5("listen/endpoints", &list(listen)).unwrap();
    c.insert_json5("connect/endpoints", &list(connect)).unwrap();
    c
}

#[test]
fn walking_ticks_of_the_all_in_one_pipeline_allocate_only_in_zenoh() {
    const WARMUP: u64 = 500;
    const TICKS: u64 = 10_000;
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let stack = Scenario::load(&root.join("config/scenarios/hardware_steer10.toml")).unwrap().stack;
    let robot = stack.robot.name.clone();
    let dt = stack.gait.dt;
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build();
    let rt = rt.unwrap();
    let endpoint = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        format!("tcp/127.0.0.1:{}", l.local_addr().unwrap().port())
    };
    let (pipeline, observer) = rt.block_on(async {
        let p = zenoh::open(session_config(Some(&endpoint), None)).await.unwrap();
        let o = zenoh::open(session_config(None, Some(&endpoint))).await.unwrap();
        (p, o)
    });
    let all = [StageName::Footstep, StageName::Sync, StageName::Lateral, StageName::Wbik];
    let options =
        RunnerOptions { depth: 4, resume_timeout: Duration::from_millis(50), ..Default::default() };
    let chain = rt.block_on(wpg_stages::build(&pipeline, &stack, &all, options)).unwrap();
    let mut head = chain.footstep.expect("the footstep stage runs here");
    // The observer subscribes to every output, so each put crosses the TCP link.
    let (gait, preview, reference, joints, snapshot) = rt.block_on(async {
        (
            newest_of(&observer, keys::GAIT_STATE.key(&robot)).await,
            newest_of(&observer, keys::PREVIEW.key(&robot)).await,
            newest_of(&observer, keys::REFERENCE.key(&robot)).await,
            newest_of(&observer, keys::JOINTS.key(&robot)).await,
            newest_of(&observer, keys::SNAPSHOT.key(&robot)).await,
        )
    });
    std::thread::sleep(Duration::from_millis(300));
    // The observer holds the walk (the deadman's lease) and starts it.
    let _lease = rt.block_on(wpg_node::hold_walk(&observer, &robot)).unwrap();
    rt.block_on(async {
        let mut cmd = Pub::<Command>::declare(&observer, keys::COMMAND.key(&robot)).await.unwrap();
        cmd.put(&Command { robot: robot.clone(), id: 1, kind: CommandKind::Start }).unwrap();
    });
    std::thread::sleep(Duration::from_millis(300));

    let mut tick = Tick { header: Header::new(&robot, 0, dt, 0) };
    let mut step = |k: u64, tick: &mut Tick| {
        tick.header.tick = k;
        tick.header.t = k as f64 * dt;
        let answered = head.accept(tick).unwrap();
        assert_eq!(answered, Some(k), "tick {k} closed by the IK in this process");
    };
    for k in 0..WARMUP {
        step(k, &mut tick);
    }
    let mut per_tick = Vec::with_capacity(TICKS as usize);
    for k in WARMUP..WARMUP + TICKS {
        let ((), n) = allocations(|| step(k, &mut tick));
        per_tick.push(n);
    }
    std::thread::sleep(Duration::from_millis(300));
    let state: GaitState = newest(&gait);
    assert_eq!(state.sagittal.state, WalkState::Walking, "walking through the counted ticks");
    assert_eq!(state.header.tick, WARMUP + TICKS - 1);

    // The transport's share, by the independent route: the last tick's five messages put
    // once each on bare publishers of the same session.
    let p: LateralInput = newest(&preview);
    let r: CartesianRef = newest(&reference);
    let j: JointState = newest(&joints);
    let s: Snapshot = newest(&snapshot);
    let bare = rt.block_on(async {
        let key = |t: keys::Topic| format!("{}-bare", t.key(&robot));
        put_cost(&pipeline, key(keys::GAIT_STATE), &state).await
            + put_cost(&pipeline, key(keys::PREVIEW), &p).await
            + put_cost(&pipeline, key(keys::REFERENCE), &r).await
            + put_cost(&pipeline, key(keys::JOINTS), &j).await
            + put_cost(&pipeline, key(keys::SNAPSHOT), &s).await
    });
    let mut sorted = per_tick.clone();
    sorted.sort_unstable();
    let median = sorted[sorted.len() / 2];
    let extra: Vec<(u64, u64)> = per_tick
        .iter()
        .enumerate()
        .filter(|(_, n)| **n > bare)
        .map(|(i, n)| (WARMUP + i as u64, n - bare))
        .collect();
    let most = extra.iter().map(|e| e.1).max().unwrap_or(0);
    eprintln!(
        "{TICKS} ticks: median {median} allocations per tick, the five bare puts {bare}; {} ticks \
         with more, at most {most} more (landing log lines, health reports, Zenoh's queue): \
         {:?}…",
        extra.len(),
        &extra[..extra.len().min(12)]
    );
    // A steady tick allocates exactly what Zenoh's five puts do: every allocation of ours on
    // the tick path would show on every tick, so on the tenth percentile too. (Not the median:
    // on a loaded machine Zenoh's queue adds one on most ticks.)
    let p10 = sorted[sorted.len() / 10];
    assert_eq!(p10, bare, "a steady tick allocates more than Zenoh's five puts (median {median})");
    assert!(sorted[0] >= bare, "fewer allocations than the puts: {}", sorted[0]);
    // Rare ticks: a landing's log line (one in 40 ticks here), the stages' status reports
    // (once per second each, 8 allocations: its strings and message), and +1 inside Zenoh's
    // transmission queue when a put finds it busy (more often on a loaded machine).
    // On a machine loaded by other tests a few ticks see more (the runtime's wake-ups under
    // contention): at most one in a thousand may.
    let over: Vec<&(u64, u64)> = extra.iter().filter(|e| e.1 > 4 * 8 + 8).collect();
    assert!(over.len() <= TICKS as usize / 1000, "ticks allocating over 40 more: {over:?}");
    drop(head);
    drop(chain.fed);
    rt.block_on(async {
        observer.close().await.unwrap();
        pipeline.close().await.unwrap();
    });
}
