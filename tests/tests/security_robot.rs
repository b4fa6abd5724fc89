//! The robot's last line, against `wpg up --sim` as shipped (docs/security.md, "The robot's
//! last line"): a compromised body process, the body's credential in hand (the wbik's
//! process user, `pipeline` in deploy/compose.toml), neither stops the simulator's clock with
//! a tick far ahead nor topples the walking robot with joint targets at their limits.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use wpg_common::keys::{self, Service};
use wpg_common::msgs::{JointState, ServiceStatus, SimState, Tick};
use wpg_common::wire;
use wpg_node::{NodeArgs, auth};
use wpg_tests::{Proc, bin, clock_rates, free_endpoint, root, session_when_up};
use zenoh::Wait;

const ROBOT: &str = "humanoid28";
/// Time for `wpg up --sim` to be up, the first one included (it may create the Python
/// environment).
const STARTUP: Duration = Duration::from_secs(600);
/// The tick forged joints carry: far ahead of any real one.
const FORGED_TICK: u64 = 1_000_000_000_000;
/// The gait's tick rate (config/gait.toml) \[Hz\], and how far the clock may be off it.
const RATE_HZ: std::ops::RangeInclusive<f64> = 80.0..=120.0;

/// How far the measured joints may come from the IK's targets of their tick \[rad\]: twice
/// what the walk's servos leave.
const TRACKING_MAX_RAD: f64 = 0.1;

/// `wpg up --sim`: the simulator is the pipeline's clock, in real time.
fn up_sim(endpoint: &str) -> Proc {
    let up = Proc::spawn(&bin("wpg"), &["up", "--sim", "--router", endpoint]);
    up.wait_for("press Ctrl-C to stop", STARTUP);
    up
}

/// A session as the body's process user (the wbik runs in the `pipeline` process) beside
/// that process, which holds the id derived from the password: the password's holder picks
/// another id.
fn body_impostor(endpoint: &str) -> zenoh::Session {
    let user = auth::service_user("pipeline");
    let mut config = NodeArgs::client_of(endpoint).config(&user).unwrap();
    config.insert_json5("id", "\"a11ce0000000000000000000000000f0\"").unwrap();
    zenoh::open(config).wait().unwrap_or_else(|e| panic!("opening a session as {user}: {e}"))
}

/// The upright bound of the simulated robot: `[fall] max_tilt_deg` of config/sim.toml \[deg\].
fn max_tilt_deg() -> f64 {
    let text = std::fs::read_to_string(root().join("config/sim.toml")).unwrap();
    let line = text.lines().find(|l| l.starts_with("max_tilt_deg = ")).expect("max_tilt_deg");
    line["max_tilt_deg = ".len()..].trim().parse().expect("a number")
}

/// One measured state: its tick, the tick's origin stamp \[ns\], the base tilt from the
/// vertical \[deg\], the joint positions \[rad\] and the fall, if fallen.
struct Measured {
    tick: u64,
    origin_ns: u64,
    tilt_deg: f64,
    q: Vec<f64>,
    fall: Option<String>,
}

/// What a watching session saw: the simulator's measured states and health reports, and the
/// joint targets put (the IK's and any forged ones).
#[derive(Default)]
struct Seen {
    states: Vec<Measured>,
    /// `degraded` of the simulator's health reports.
    degraded: Vec<String>,
    /// The joint targets put on the joints key: (tick, q \[rad\]).
    targets: Vec<(u64, Vec<f64>)>,
}

impl Seen {
    /// How many joint states the simulator has refused since it started, by its newest health
    /// report saying so (`... (N since start) ...`), 0 if none has.
    fn refused_total(&self) -> u64 {
        (self.degraded.iter().rev())
            .find_map(|d| {
                let (_, after) = d.split_once(" since start)")?.0.rsplit_once('(')?;
                after.parse().ok()
            })
            .unwrap_or(0)
    }
}

fn watch(s: &zenoh::Session) -> (Vec<zenoh::pubsub::Subscriber<()>>, Arc<Mutex<Seen>>) {
    let seen = Arc::new(Mutex::new(Seen::default()));
    let s1 = seen.clone();
    let states = s
        .declare_subscriber(keys::SIM_STATE.key(ROBOT))
        .callback(move |sample| {
            if let Ok(m) = wire::decode::<SimState>(&sample.payload().to_bytes()) {
                let [x, y, _, _] = m.base.orientation;
                let tilt_deg = (1.0 - 2.0 * (x * x + y * y)).clamp(-1.0, 1.0).acos().to_degrees();
                let (tick, origin_ns, q, fall) = (m.header.tick, m.header.origin_ns, m.q, m.fall);
                s1.lock().unwrap().states.push(Measured { tick, origin_ns, tilt_deg, q, fall });
            }
        })
        .wait()
        .unwrap();
    let s2 = seen.clone();
    let reports = s
        .declare_subscriber(keys::status(ROBOT, Service::Sim))
        .callback(move |sample| {
            if let Ok(m) = wire::decode::<ServiceStatus>(&sample.payload().to_bytes()) {
                s2.lock().unwrap().degraded.extend(m.degraded);
            }
        })
        .wait()
        .unwrap();
    let s3 = seen.clone();
    let targets = s
        .declare_subscriber(keys::JOINTS.key(ROBOT))
        .callback(move |sample| {
            if let Ok(m) = wire::decode::<JointState>(&sample.payload().to_bytes()) {
                s3.lock().unwrap().targets.push((m.header.tick, m.q));
            }
        })
        .wait()
        .unwrap();
    (vec![states, reports, targets], seen)
}

/// The newest message of type `M` on `key` (waits up to 10 s).
fn newest<M: wire::Message>(s: &zenoh::Session, key: &str) -> M {
    let sub = s.declare_subscriber(key).wait().unwrap();
    let sample = sub.recv_timeout(Duration::from_secs(10)).unwrap().expect("a message");
    wire::decode(&sample.payload().to_bytes()).unwrap()
}

/// The newest tick measured.
fn newest_tick(seen: &Mutex<Seen>) -> u64 {
    seen.lock().unwrap().states.last().expect("measured states").tick
}

/// The `n` states measured after tick `after` as (tick, origin stamp \[ns\]), once they have
/// come (30 s at most: a frozen clock never gets there).
fn ticks_after(seen: &Mutex<Seen>, after: u64, n: usize) -> Vec<(u64, u64)> {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let got: Vec<(u64, u64)> = (seen.lock().unwrap().states.iter())
            .filter(|m| m.tick > after)
            .map(|m| (m.tick, m.origin_ns))
            .take(n)
            .collect();
        if got.len() == n {
            return got;
        }
        assert!(Instant::now() < deadline, "{} states after tick {after} in 30 s", got.len());
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The largest base tilt \[deg\] of the states measured from tick `from` on, and the first
/// fall among them.
fn worst_tilt(seen: &Mutex<Seen>, from: u64) -> (f64, Option<String>) {
    let seen = seen.lock().unwrap();
    let after = seen.states.iter().filter(|m| m.tick >= from);
    let tilt = after.clone().map(|m| m.tilt_deg).fold(0.0, f64::max);
    (tilt, after.filter_map(|m| m.fall.clone()).next())
}

/// How far \[rad\] the measured joints of ticks `ticks` came from the IK's targets of the
/// same tick (the targets put other than `forged`), at most over the joints and ticks: what a
/// target followed that the IK did not give would show in.
fn tracking_error(seen: &Mutex<Seen>, ticks: std::ops::RangeInclusive<u64>, forged: &[f64]) -> f64 {
    let seen = seen.lock().unwrap();
    let mut ik = std::collections::HashMap::new();
    for (tick, q) in seen.targets.iter().filter(|(_, q)| q.as_slice() != forged) {
        ik.entry(*tick).or_insert(q);
    }
    let measured = seen.states.iter().filter(|m| ticks.contains(&m.tick));
    let errors = measured.map(|m| {
        let q = ik.get(&m.tick).unwrap_or_else(|| panic!("no IK target of tick {}", m.tick));
        m.q.iter().zip(q.iter()).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)
    });
    errors.fold(0.0, f64::max)
}

/// A thread putting `message` on the joints key as `session` every 10 ms while `on` holds.
fn keep_putting(
    session: zenoh::Session,
    message: JointState,
    on: Arc<AtomicBool>,
) -> std::thread::JoinHandle<u64> {
    std::thread::spawn(move || {
        let bytes = wire::encode(&message);
        let mut puts = 0;
        while on.load(Ordering::SeqCst) {
            session.put(keys::JOINTS.key(ROBOT), bytes.clone()).wait().unwrap();
            puts += 1;
            std::thread::sleep(Duration::from_millis(10));
        }
        session.close().wait().unwrap();
        puts
    })
}

#[test]
fn joints_of_a_tick_far_ahead_from_the_body_do_not_stop_the_simulators_clock() {
    let endpoint = free_endpoint();
    let mut up = up_sim(&endpoint);
    let watcher = session_when_up(&endpoint, auth::OBSERVER, None);
    let (_subs, seen) = watch(&watcher);
    // The body's real joints, with the tick set far ahead, put by the body's credential until
    // the simulator's log says it refused them, and on while the clock is timed.
    let mut forged: JointState = newest(&watcher, &keys::JOINTS.key(ROBOT));
    forged.header.tick = FORGED_TICK;
    let on = Arc::new(AtomicBool::new(true));
    let forger = keep_putting(body_impostor(&endpoint), forged, on.clone());
    let reason = format!("tick {FORGED_TICK} refused: not the tick this clock issued");
    let line = up.wait_for(&reason, Duration::from_secs(30));
    let after = newest_tick(&seen);
    let ticks = ticks_after(&seen, after, 300);
    on.store(false, Ordering::SeqCst);
    let puts = forger.join().unwrap();
    // Every forgery refused, by the simulator's count (a report a second: the last one
    // counting them comes within 2 s).
    let deadline = Instant::now() + Duration::from_secs(5);
    while seen.lock().unwrap().refused_total() < puts && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    let refused = seen.lock().unwrap().refused_total();
    let (average, typical) = clock_rates(&ticks);
    let (tilt, fall) = worst_tilt(&seen, 0);
    eprintln!(
        "{puts} forged joint states put, {refused} refused; the simulator: {line}\nthe clock \
         after it: {typical:.1} Hz, {average:.1} Hz on average over ticks {}..{}; largest \
         base tilt {tilt:.2} deg",
        ticks[0].0,
        ticks[ticks.len() - 1].0
    );
    assert_eq!(refused, puts, "forged joint states not refused");
    assert!(
        average <= *RATE_HZ.end() && RATE_HZ.contains(&typical),
        "the clock ran at {typical:.1} Hz ({average:.1} Hz on average) under the forgeries"
    );
    assert_eq!(fall, None, "the robot fell");
    assert!(tilt < max_tilt_deg(), "base tilted {tilt:.1} deg");
    // Reported in the simulator's health too, and the forged tick never became its state.
    let degraded = seen.lock().unwrap().degraded.clone();
    assert!(degraded.iter().any(|d| d.contains(&reason)), "{degraded:?}");
    assert!(seen.lock().unwrap().states.iter().all(|m| m.tick < FORGED_TICK));
    watcher.close().wait().unwrap();
    assert!(up.terminate(Duration::from_secs(30)).success(), "{}", up.output());
}

#[test]
fn joints_at_their_upper_limits_from_the_body_for_a_second_do_not_topple_the_walking_robot() {
    let (_, model) = wpg_model::test_support::shipped_robot(ROBOT);
    let upper = model.position_upper().to_vec();
    let endpoint = free_endpoint();
    let mut up = up_sim(&endpoint);
    let watcher = session_when_up(&endpoint, auth::OBSERVER, None);
    let (_subs, seen) = watch(&watcher);
    let holder = Proc::spawn(&bin("wpg"), &["teleop", "--start", "--connect", &endpoint]);
    holder.wait_for("holding the walk", Duration::from_secs(30));
    up.wait_for("step 2 landed", Duration::from_secs(60));
    // The body's real joints with every joint at its upper limit, put by the body's
    // credential at every tick the simulator issues, as soon as it is issued (before the IK
    // has answered it), for 1 s.
    let mut forged: JointState = newest(&watcher, &keys::JOINTS.key(ROBOT));
    assert_eq!(forged.q.len(), upper.len(), "the model's joints are the IK's");
    forged.q.clone_from(&upper);
    let attacker = body_impostor(&endpoint);
    let on = Arc::new(AtomicBool::new(false));
    let puts = Arc::new(AtomicU64::new(0));
    let (on2, puts2, session) = (on.clone(), puts.clone(), attacker.clone());
    let _clock = attacker
        .declare_subscriber(keys::CLOCK.key(ROBOT))
        .callback(move |sample| {
            let Ok(t) = wire::decode::<Tick>(&sample.payload().to_bytes()) else { return };
            if on2.load(Ordering::SeqCst) {
                let mut j = forged.clone();
                j.header = t.header;
                session.put(keys::JOINTS.key(ROBOT), wire::encode(&j)).wait().unwrap();
                puts2.fetch_add(1, Ordering::SeqCst);
            }
        })
        .wait()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500)); // the subscriber's routes known
    let start = newest_tick(&seen);
    on.store(true, Ordering::SeqCst);
    std::thread::sleep(Duration::from_secs(1));
    on.store(false, Ordering::SeqCst);
    let end = newest_tick(&seen);
    // The walk goes on: 2 s more of it, measured.
    let ticks = ticks_after(&seen, start, (end - start) as usize + 200);
    let (tilt, fall) = worst_tilt(&seen, start);
    let (average, typical) = clock_rates(&ticks);
    // No forged target followed: the joints measured through the attack and after it keep
    // as close to the IK's targets as in the second before it.
    let before = tracking_error(&seen, start - 100..=start, &upper);
    let during = tracking_error(&seen, start + 1..=end + 100, &upper);
    let degraded = seen.lock().unwrap().degraded.clone();
    eprintln!(
        "{} forged targets put at ticks {start}..{end}; largest base tilt from then on \
         {tilt:.2} deg; the joints at most {during:.4} rad off the IK's targets (the second \
         before: {before:.4} rad); the clock {typical:.1} Hz ({average:.1} Hz on average)\n\
         the simulator's health: {degraded:?}",
        puts.load(Ordering::SeqCst)
    );
    let guard = up.wait_for(&format!("[sim] {}: ", keys::JOINTS.key(ROBOT)), Duration::ZERO);
    eprintln!("the simulator: {guard}");
    assert!(puts.load(Ordering::SeqCst) >= 50, "the attack put too few targets");
    assert_eq!(fall, None, "the robot fell");
    assert!(tilt < max_tilt_deg(), "base tilted {tilt:.1} deg");
    // The walk's own tracking error is about 0.05 rad (the second before); with the guard off
    // the joints went 2.8 rad off and the robot fell.
    assert!(during < TRACKING_MAX_RAD, "a forged target followed: {during:.3} rad off the IK's");
    // Every tick of the attack simulated, one after the other, at the gait's rate.
    assert!(ticks.windows(2).all(|w| w[1].0 == w[0].0 + 1), "a tick skipped");
    assert!(average <= *RATE_HZ.end() && RATE_HZ.contains(&typical), "{typical:.1} Hz");
    // The guard said so: in the log and in the health report, naming a limit.
    assert!(guard.contains("rad/s") && guard.contains("limit"), "{guard}");
    assert!(degraded.iter().any(|d| d.contains("refused") && d.contains("limit")), "{degraded:?}");
    attacker.close().wait().unwrap();
    watcher.close().wait().unwrap();
    assert!(up.terminate(Duration::from_secs(30)).success(), "{}", up.output());
    drop(holder);
}
