//! Hostile bytes against the live services: while a scenario walks through the pipeline with
//! a process per stage (so every stage's input crosses the network), sessions holding each
//! publisher's credentials put mutated messages (`Rng::mutate` of the golden vectors) on the
//! keys the stages, the clock and the command intake consume. Only mutations that do not
//! decode as the key's type are sent: one that decodes is a forgery, whose refusal
//! (`security.rs`: ticks far ahead, teleports, squatted ids) is tested on its own and which
//! every subscriber, the recorder included, would see. The walk must be the offline run's,
//! byte for byte, with no service crashed or restarted.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use wpg_common::keys::{self, Topic};
use wpg_common::msgs::{
    AckOutcome, CartesianRef, Command, CommandAck, GaitState, JointState, LateralInput, Tick,
};
use wpg_common::rng::Rng;
use wpg_common::wire::{self, Message};
use wpg_node::auth;
use wpg_tests::{
    free_endpoint, offline, root, same_files, scratch, session_when_up, walk_recorded,
};
use zenoh::Wait;

const ROBOT: &str = "humanoid28";
/// Mutated messages put in all during the walk, at least.
const AT_LEAST: u64 = 100_000;
/// Each fuzzer's pace: this many messages, then a 1 ms pause (≈ 19 000 a second), so that
/// the fuzz lasts the whole walk rather than drowning its first ticks.
const BURST: u64 = 20;

/// A session as `user` with an id of its own (the services hold theirs).
fn session(endpoint: &str, user: &str, id: u8) -> zenoh::Session {
    session_when_up(endpoint, user, Some(&format!("f022{id:028x}")))
}

/// Put mutations of `golden` that do not decode as `M` on `topic`, blocking on congestion
/// (so every one reaches the router), [`BURST`] at a time, until `done`; returns how many.
fn fuzz<M: Message>(
    s: &zenoh::Session,
    topic: Topic,
    golden: &[&str],
    seed: u64,
    done: &AtomicBool,
) -> u64 {
    let vectors: Vec<Vec<u8>> = golden
        .iter()
        .map(|g| std::fs::read(root().join(format!("common/tests/golden/{g}.bin"))).unwrap())
        .collect();
    let publisher = s
        .declare_publisher(topic.key(ROBOT))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .wait()
        .unwrap();
    let mut rng = Rng::new(seed);
    let mut sent = 0;
    while !done.load(Ordering::Relaxed) {
        let golden = &vectors[rng.below(vectors.len())];
        let bytes = rng.mutate(golden);
        if wire::decode::<M>(&bytes).is_err() {
            publisher.put(bytes).wait().unwrap();
            sent += 1;
            if sent % BURST == 0 {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }
    sent
}

#[test]
fn a_hundred_thousand_mutated_messages_on_live_inputs_change_nothing_of_the_walk() {
    let dir = scratch("fuzz-live");
    let endpoint = free_endpoint();
    let scenario = "config/scenarios/paper_fig10.toml";
    let net = dir.join("net");
    let mut up = walk_recorded("deploy/compose.per-stage.toml", scenario, &net, &endpoint);
    // Sessions first, then the services: the fuzz starts as the walk does.
    let sessions: Vec<zenoh::Session> = (0..6u8)
        .map(|i| {
            let user = match i {
                0 => "svc-footstep",
                1 => "svc-sync",
                2 => "svc-lateral",
                3 => "svc-wbik",
                _ => auth::OPERATOR,
            };
            session(&endpoint, user, i)
        })
        .collect();
    // The acknowledgements of malformed commands, by tick.
    let watcher = session(&endpoint, auth::OBSERVER, 6);
    let refused_at = Arc::new(std::sync::Mutex::new(std::collections::BTreeSet::new()));
    let r2 = refused_at.clone();
    let _acks = watcher
        .declare_subscriber(keys::ACK.key(ROBOT))
        .callback(move |sample| {
            if let Ok(a) = wire::decode::<CommandAck>(&sample.payload().to_bytes())
                && matches!(&a.outcome, AckOutcome::Refused { reason } if reason.contains("malformed")) {
                    r2.lock().unwrap().insert(a.header.tick);
                }
        })
        .wait()
        .unwrap();
    up.wait_for("all services of robot humanoid28 are up", Duration::from_secs(90));
    let done = Arc::new(AtomicBool::new(false));
    let total = Arc::new(AtomicU64::new(0));
    type Fuzzer = fn(&zenoh::Session, Topic, &[&str], u64, &AtomicBool) -> u64;
    let fuzzers: [(Topic, &[&str], Fuzzer); 6] = [
        (keys::GAIT_STATE, &["GaitState"], fuzz::<GaitState>),
        (keys::PREVIEW, &["LateralInput"], fuzz::<LateralInput>),
        (keys::REFERENCE, &["CartesianRef"], fuzz::<CartesianRef>),
        (keys::JOINTS, &["JointState"], fuzz::<JointState>),
        (
            keys::COMMAND,
            &["Command_start", "Command_stop", "Command_steer", "Command_stride"],
            fuzz::<Command>,
        ),
        (keys::CLOCK, &["Tick"], fuzz::<Tick>),
    ];
    let threads: Vec<_> = fuzzers
        .into_iter()
        .zip(sessions)
        .enumerate()
        .map(|(i, ((topic, golden, f), s))| {
            let (done, total) = (done.clone(), total.clone());
            std::thread::spawn(move || {
                let n = f(&s, topic, golden, 0xF022 + i as u64, &done);
                total.fetch_add(n, Ordering::Relaxed);
                (topic.key(ROBOT), n)
            })
        })
        .collect();
    let status = up.wait(Duration::from_secs(300));
    done.store(true, Ordering::Relaxed);
    let per_key: Vec<(String, u64)> = threads.into_iter().map(|t| t.join().unwrap()).collect();
    let log = up.output();
    let total = total.load(Ordering::Relaxed);
    eprintln!("mutated messages put during the walk: {total} ({per_key:?})");
    for l in log.lines().filter(|l| l.contains("refused since") || l.contains("ticks, ")) {
        eprintln!("{l}");
    }
    assert!(status.success(), "{log}");
    assert!(total >= AT_LEAST, "only {total} mutations during the walk: {per_key:?}");
    // Through the whole walk: the footstep refused malformed commands at most of its ticks.
    let ticks_fuzzed = refused_at.lock().unwrap().len();
    eprintln!("malformed commands refused at {ticks_fuzzed} ticks");
    assert!(ticks_fuzzed > 1000, "garbage came at {ticks_fuzzed} ticks only");
    // They arrived, and were refused with a bounded log.
    for (service, topic) in [
        ("sync", keys::GAIT_STATE),
        ("lateral", keys::PREVIEW),
        ("wbik", keys::REFERENCE),
        ("footstep", keys::COMMAND),
    ] {
        let key = topic.key(ROBOT);
        assert!(log.contains(&format!("[{service}] {key}: ")), "{key}:\n{log}");
    }
    // A line per second per key at most, whatever the flood.
    let lines = log.lines().count();
    assert!(lines < 2_000, "the log grew to {lines} lines");
    assert!(!log.contains("restarting"), "{log}");
    assert!(log.contains("32 steps landed, 0 references and 0 joint messages lost"), "{log}");
    // The walk is the offline run's.
    let off = dir.join("off");
    offline(scenario, &off);
    same_files(&off, &net);
}
