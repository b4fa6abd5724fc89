//! The deadman the robot decides, against `wpg up` as shipped (each test its own router
//! port): a holder of the walk that stops beating loses it within the footstep service's
//! `[safety] deadman_timeout_ms`, whatever link lease its session announced.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use wpg_common::keys;
use wpg_common::msgs::{AckOutcome, Command, CommandKind};
use wpg_node::runtime::DEADMAN_TIMEOUT_MS;
use wpg_node::{LEASE_BEAT_MS, NodeArgs, auth, now_ns};
use wpg_tests::{
    Proc, ROBOT, STARTUP, Seen, bin, free_endpoint, request, root, scratch, session, tick_after,
    up, watch_ticks,
};
use zenoh::Wait;

/// The tick period (config/gait.toml).
const TICK: Duration = Duration::from_millis(10);
/// What the deadman may take beyond its timeout here: a tick (10 ms), the delivery of the
/// last heartbeat, and this machine's scheduling (builds on two shared cores stall a process
/// for up to a few hundred milliseconds).
const SLACK: Duration = Duration::from_millis(300);
/// A Zenoh configuration that sets what safety relies on otherwise: a 60 s link lease, peer
/// mode, multicast scouting.
const GREEDY: &str = "{ mode: \"peer\", scouting: { multicast: { enabled: true } }, \
                      transport: { link: { tx: { lease: 60000 } } } }";
/// What a client given [`GREEDY`] says it did instead.
const OVERRIDDEN: [&str; 3] = [
    "mode = \"peer\" overridden: \"client\"",
    "scouting/multicast/enabled = true overridden: false",
    "transport/link/tx/lease = 60000 overridden: 2000",
];

/// The deadman's timeout of `wpg up` as shipped (`deploy/compose.toml`).
fn timeout() -> Duration {
    Duration::from_millis(DEADMAN_TIMEOUT_MS)
}

/// [`GREEDY`] in a file of the scratch directory `name`.
fn greedy_config(name: &str) -> PathBuf {
    let path = scratch(name).join("zenoh.json5");
    std::fs::write(&path, GREEDY).unwrap();
    path
}

/// How long the walk went on after its holder stopped beating at wall-clock time
/// `stopped_ns`: in the ticks the clock issued from then to the deadman's (whatever the
/// delays of the log and of this test's threads), and by the clock's stamp of that tick.
fn walk_after(up: &Proc, seen: &Mutex<Seen>, stopped_ns: u64) -> (Duration, Duration) {
    let released = up.wait_for("no operator holds the walk any more (deadman)", STARTUP);
    let released = tick_after(&released, "] tick ");
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        {
            let seen = seen.lock().unwrap();
            if let Some(&(origin, _)) = seen.gait.get(&released) {
                let stopped = seen.tick_at(stopped_ns);
                let ticks = released.checked_sub(stopped).expect("released after the stop");
                let by_stamp = Duration::from_nanos(origin.saturating_sub(stopped_ns));
                return (TICK * ticks as u32, by_stamp);
            }
        }
        assert!(Instant::now() < deadline, "no gait state of tick {released}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The walk stopped within the timeout and [`SLACK`] in ticks; and by the clock's stamps
/// not before the timeout less a heartbeat period (the last heartbeat came at most one
/// period before the stop) and a tick: the heartbeats' timeout did it.
fn assert_within_the_timeout(what: &str, (by_ticks, by_stamp): (Duration, Duration)) {
    eprintln!(
        "{what}: the deadman stopped the walk {by_ticks:?} after (in ticks; {by_stamp:?} by the \
         clock's stamp), timeout {:?}",
        timeout()
    );
    assert!(
        by_ticks < timeout() + SLACK,
        "{what}: the walk went on {by_ticks:?}, more than the timeout {:?} + {SLACK:?}",
        timeout()
    );
    let earliest = timeout() - Duration::from_millis(LEASE_BEAT_MS) - TICK;
    assert!(by_stamp >= earliest, "{what}: stopped {by_stamp:?} after, before {earliest:?}");
}

/// SIGSTOP `holder` once the walk it holds is under way (step 2): its process still exists
/// and its socket stays open, but it answers nothing, as on a lost network.
fn freeze(up: &Proc, holder: &Proc) -> (nix::unistd::Pid, u64) {
    up.wait_for("step 2 landed", Duration::from_secs(30));
    let pid = nix::unistd::Pid::from_raw(holder.child.id() as i32);
    let frozen_ns = now_ns();
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGSTOP).unwrap();
    (pid, frozen_ns)
}

#[test]
fn a_frozen_teleop_that_asked_for_a_60_s_link_lease_loses_the_walk_within_the_deadman_timeout() {
    let endpoint = free_endpoint();
    let up = up(&endpoint);
    let config = greedy_config("deadman-teleop");
    let watcher = session(&endpoint, auth::OBSERVER);
    let (_watch, seen) = watch_ticks(&watcher);
    let args = ["teleop", "--start", "--connect", &endpoint, "--zenoh-config"];
    let mut holder = Proc::spawn(&bin("wpg"), &[&args[..], &[config.to_str().unwrap()]].concat());
    holder.wait_for("holding the walk", Duration::from_secs(30));
    for said in OVERRIDDEN {
        assert!(holder.output().contains(said), "no {said:?} in:\n{}", holder.output());
    }
    let (pid, frozen_ns) = freeze(&up, &holder);
    assert_within_the_timeout("a frozen teleop", walk_after(&up, &seen, frozen_ns));
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGKILL).unwrap();
    let _ = holder.wait(Duration::from_secs(5));
}

/// The Python client holding the walk from its first command (a start), its session
/// configured by the file `argv[2]`.
const PYTHON_HOLDER: &str = "\
import logging, sys, time
from hybrid_wpg import Client, describe_ack
logging.basicConfig(format='%(message)s')
with Client(robot='humanoid28', connect=[sys.argv[1]], config_file=sys.argv[2]) as c:
    print(describe_ack(c.start()), flush=True)
    print('holding the walk', flush=True)
    time.sleep(120)
";

#[test]
fn a_frozen_python_client_that_asked_for_a_60_s_link_lease_loses_the_walk_within_the_deadman_timeout()
 {
    // The test environment tests/run makes before the Rust tests.
    let python = root().join("target/test-venv/bin/python");
    assert!(python.exists(), "{} missing: tests/run makes it", python.display());
    let endpoint = free_endpoint();
    let up = up(&endpoint);
    let config = greedy_config("deadman-python");
    let watcher = session(&endpoint, auth::OBSERVER);
    let (_watch, seen) = watch_ticks(&watcher);
    let args = ["-c", PYTHON_HOLDER, &endpoint, config.to_str().unwrap()];
    let mut holder = Proc::spawn(&python, &args);
    holder.wait_for("holding the walk", Duration::from_secs(60));
    assert!(holder.output().contains("start accepted"), "{}", holder.output());
    for said in OVERRIDDEN {
        assert!(holder.output().contains(said), "no {said:?} in:\n{}", holder.output());
    }
    let (pid, frozen_ns) = freeze(&up, &holder);
    assert_within_the_timeout("a frozen Python client", walk_after(&up, &seen, frozen_ns));
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGKILL).unwrap();
    let _ = holder.wait(Duration::from_secs(5));
}

/// Put an empty heartbeat on `key` as `session` every [`LEASE_BEAT_MS`] while `beating`.
fn beat(
    session: &zenoh::Session,
    key: &str,
    beating: &Arc<AtomicBool>,
) -> std::thread::JoinHandle<()> {
    let (session, key, beating) = (session.clone(), key.to_owned(), beating.clone());
    std::thread::spawn(move || {
        while beating.load(Ordering::SeqCst) {
            session.put(&key, Vec::<u8>::new()).wait().unwrap();
            std::thread::sleep(Duration::from_millis(LEASE_BEAT_MS));
        }
    })
}

#[test]
fn a_live_session_with_a_60_s_link_lease_that_stops_beating_loses_the_walk_within_the_timeout() {
    let endpoint = free_endpoint();
    let up = up(&endpoint);
    let watcher = session(&endpoint, auth::OBSERVER);
    let (_watch, seen) = watch_ticks(&watcher);
    // A raw session with the operator's credentials and a 60 s link lease of its own choice
    // (set after `NodeArgs::config`, which would force 2 s): it holds a lease token and beats.
    let mut config = NodeArgs::client_of(&endpoint).config(auth::OPERATOR).unwrap();
    config.insert_json5("transport/link/tx/lease", "60000").unwrap();
    let operator = zenoh::open(config).wait().unwrap();
    let key = keys::lease(ROBOT, &operator.zid().to_string());
    let _token = operator.liveliness().declare_token(&key).wait().unwrap();
    let beating = Arc::new(AtomicBool::new(true));
    let beats = beat(&operator, &key, &beating);
    let acks = operator.declare_subscriber(keys::ACK.key(ROBOT)).wait().unwrap();
    let start = Command { robot: ROBOT.into(), id: 0x5eed_0000_0001, kind: CommandKind::Start };
    let ack = request(&operator, &acks, &start);
    assert!(matches!(ack.outcome, AckOutcome::Accepted { .. }), "{ack:?}");
    // Walking, it stops beating; its session lives on, and so does its token. An observer
    // beats in its place: the router drops that (only the operator may put the key).
    up.wait_for("step 2 landed", Duration::from_secs(30));
    let observer = session(&endpoint, auth::OBSERVER);
    let forging = Arc::new(AtomicBool::new(true));
    let forged = beat(&observer, &key, &forging);
    beating.store(false, Ordering::SeqCst);
    beats.join().unwrap();
    let stopped_ns = now_ns();
    let after = walk_after(&up, &seen, stopped_ns);
    // The token was alive all along: the heartbeats' timeout stopped the walk, not the lease.
    let replies = watcher.liveliness().get(&key).wait().unwrap();
    let reply = replies.recv_timeout(Duration::from_secs(5)).ok().flatten();
    assert!(reply.is_some_and(|r| r.result().is_ok()), "the lease token {key} is gone");
    assert_within_the_timeout("a live session that stopped beating", after);
    forging.store(false, Ordering::SeqCst);
    forged.join().unwrap();
    operator.close().wait().unwrap();
}

#[test]
fn a_lease_token_without_heartbeats_holds_nothing_and_its_start_is_refused() {
    // A client older than the heartbeats: its lease is a liveliness token alone.
    let endpoint = free_endpoint();
    let _up = up(&endpoint);
    let operator = session(&endpoint, auth::OPERATOR);
    let key = keys::lease(ROBOT, &operator.zid().to_string());
    let _token = operator.liveliness().declare_token(&key).wait().unwrap();
    let acks = operator.declare_subscriber(keys::ACK.key(ROBOT)).wait().unwrap();
    // Long after its token arrived (well past the footstep service's first timeout).
    std::thread::sleep(timeout() * 2);
    let start = Command { robot: ROBOT.into(), id: 0x5eed_0000_0002, kind: CommandKind::Start };
    let ack = request(&operator, &acks, &start);
    let AckOutcome::Refused { reason } = &ack.outcome else { panic!("not refused: {ack:?}") };
    assert!(
        reason.contains("no operator holds the walk") && reason.contains("holds nothing"),
        "{reason}"
    );
    operator.close().wait().unwrap();
}
