//! Who may move the robot, against `wpg up` as shipped (each test its own router port):
//! authentication at the router, services listening nowhere, the access-control list per
//! key, the deadman, and services that do not outlive their launcher.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use wpg_common::keys;
use wpg_common::msgs::{
    AckOutcome, CartesianRef, Command, CommandAck, CommandKind, GaitState, JointState, Snapshot,
    Stamped, Tick, WalkState,
};
use wpg_common::wire::{self, Message};
use wpg_node::{NodeArgs, auth};
use wpg_tests::{
    Proc, ROBOT, STARTUP, Seen, bin, clock_rates, free_endpoint, hold_walk, listening_ports,
    request, service_pid, session, tick_after, up, watch_ticks,
};
use zenoh::Wait;

/// The tick forged messages carry: far ahead of any real one.
const FORGED_TICK: u64 = 1_000_000_000_000;

/// A session as the service user `user` beside that service, which holds the id derived
/// from the password (`auth::session_id`): the password's holder picks another id.
fn impostor(endpoint: &str, user: &str) -> zenoh::Session {
    let mut config = NodeArgs::client_of(endpoint).config(user).unwrap();
    config.insert_json5("id", "\"a11ce0000000000000000000000000f0\"").unwrap();
    zenoh::open(config).wait().unwrap_or_else(|e| panic!("opening a session as {user}: {e}"))
}

/// A raw session without credentials, or with `user` and a wrong password.
fn open_without_valid_credentials(
    endpoint: &str,
    user: Option<&str>,
) -> zenoh::Result<zenoh::Session> {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"client\"").unwrap();
    c.insert_json5("connect/endpoints", &format!("[\"{endpoint}\"]")).unwrap();
    c.insert_json5("scouting/multicast/enabled", "false").unwrap();
    if let Some(u) = user {
        let json = format!("{{\"user\": \"{u}\", \"password\": \"not-the-password\"}}");
        c.insert_json5("transport/auth/usrpwd", &json).unwrap();
    }
    zenoh::open(c).wait()
}

/// The newest message of type `M` on `key` (waits up to 5 s).
fn newest<M: Message>(s: &zenoh::Session, key: &str) -> M {
    let sub = s.declare_subscriber(key).wait().unwrap();
    let sample = sub.recv_timeout(Duration::from_secs(5)).unwrap().expect("a message");
    wire::decode(&sample.payload().to_bytes()).unwrap()
}

/// What `wpg status` prints, listening 1.2 s.
fn status_table(endpoint: &str) -> String {
    let mut p = Proc::spawn(&bin("wpg"), &["status", "--window", "1.2", "--connect", endpoint]);
    assert!(p.wait(Duration::from_secs(30)).success(), "{}", p.output());
    p.output()
}

/// The first `n` joints after tick `after` (tick, origin stamp \[ns\]), once they have come
/// (30 s at most: a frozen clock never gets there).
fn joints_after(seen: &Mutex<Seen>, after: u64, n: usize) -> Vec<(u64, u64)> {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let joints: Vec<(u64, u64)> =
            seen.lock().unwrap().joints.range(after + 1..).map(|(&t, &o)| (t, o)).take(n).collect();
        if joints.len() == n {
            return joints;
        }
        assert!(Instant::now() < deadline, "{} joints after tick {after} in 30 s", joints.len());
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn only_authenticated_users_connect_and_each_puts_only_its_own_keys() {
    let endpoint = free_endpoint();
    let mut up = up(&endpoint);

    // No credentials, or a wrong password: refused when the session opens.
    assert!(open_without_valid_credentials(&endpoint, None).is_err(), "no credentials got in");
    assert!(
        open_without_valid_credentials(&endpoint, Some(auth::OPERATOR)).is_err(),
        "a wrong password got in"
    );
    // Nothing but the router listens: the pipeline process is a client of it.
    let pipeline = service_pid(&up, "pipeline").expect("pipeline pid");
    assert_eq!(listening_ports(pipeline), Vec::<u16>::new(), "the pipeline listens");
    let router_port: u16 = endpoint.rsplit(':').next().unwrap().parse().unwrap();
    assert_eq!(listening_ports(up.child.id() as i32), vec![router_port]);

    let watcher = session(&endpoint, auth::OBSERVER);
    let (_watch, seen) = watch_ticks(&watcher);
    let acks = watcher.declare_subscriber(keys::ACK.key(ROBOT)).wait().unwrap();

    // Forgeries by an observer and by the simulator's user (a real user of this compose
    // file, whose keys are the sim's): real messages with the tick set far ahead, a sole
    // lifted 0.25 m, a start command and a forged acknowledgement.
    let real_ref: CartesianRef = newest(&watcher, &keys::REFERENCE.key(ROBOT));
    let real_joints: JointState = newest(&watcher, &keys::JOINTS.key(ROBOT));
    let real_gait: GaitState = newest(&watcher, &keys::GAIT_STATE.key(ROBOT));
    for user in [auth::OBSERVER.to_owned(), auth::service_user("sim")] {
        let forger = session(&endpoint, &user);
        std::thread::sleep(Duration::from_millis(300));
        let mut r = real_ref.clone();
        r.header.tick = FORGED_TICK;
        r.t_world_lsole.position[2] += 0.25;
        let mut j = real_joints.clone();
        j.header.tick = FORGED_TICK;
        let mut g = real_gait.clone();
        g.header.tick = FORGED_TICK;
        let mut t = Tick { header: real_gait.header.clone() };
        t.header.tick = FORGED_TICK;
        let start = Command { robot: ROBOT.into(), id: 77, kind: CommandKind::Start };
        let ack = CommandAck {
            header: real_gait.header.clone(),
            id: 78,
            requested: Some(CommandKind::Stop),
            outcome: AckOutcome::Accepted { note: "forged".into() },
            effective_step: 1,
        };
        for _ in 0..20 {
            forger.put(keys::REFERENCE.key(ROBOT), wire::encode(&r)).wait().unwrap();
            forger.put(keys::JOINTS.key(ROBOT), wire::encode(&j)).wait().unwrap();
            forger.put(keys::GAIT_STATE.key(ROBOT), wire::encode(&g)).wait().unwrap();
            forger.put(keys::CLOCK.key(ROBOT), wire::encode(&t)).wait().unwrap();
            forger.put(keys::COMMAND.key(ROBOT), wire::encode(&start)).wait().unwrap();
            forger.put(keys::ACK.key(ROBOT), wire::encode(&ack)).wait().unwrap();
            std::thread::sleep(Duration::from_millis(20));
        }
        forger.close().wait().unwrap();
    }
    std::thread::sleep(Duration::from_millis(500));
    // Nobody received any forgery, the start was never taken (no acknowledgement: the
    // footstep service never saw it), the robot stands and the clock goes on at its rate.
    let seen_ticks = seen.lock().unwrap().ticks.clone();
    assert!(seen_ticks.iter().all(|&t| t < FORGED_TICK), "a forged message got through");
    let before = seen.lock().unwrap().newest_joints();
    if let Ok(Some(sample)) = acks.try_recv() {
        let a: CommandAck = wire::decode(&sample.payload().to_bytes()).unwrap();
        panic!("an acknowledgement after forged commands only: {a:?}");
    }
    let state: GaitState = newest(&watcher, &keys::GAIT_STATE.key(ROBOT));
    assert_eq!(state.sagittal.state, WalkState::Idle);
    let (average, typical) = clock_rates(&joints_after(&seen, before, 100));
    eprintln!("after the forgeries: {typical:.1} Hz, {average:.1} Hz on average");
    assert!(
        average <= 120.0 && (80.0..=120.0).contains(&typical),
        "the clock ran at {typical:.1} Hz ({average:.1} Hz on average) after the forgeries"
    );

    // The operator's command is taken; without a lease on the walk (the deadman), its
    // start is refused with the reason.
    let operator = session(&endpoint, auth::OPERATOR);
    let start = Command { robot: ROBOT.into(), id: 79, kind: CommandKind::Start };
    let a = request(&operator, &acks, &start);
    assert!(
        matches!(&a.outcome, AckOutcome::Refused { reason } if reason.contains("deadman")),
        "{a:?}"
    );
    operator.close().wait().unwrap();
    watcher.close().wait().unwrap();
    assert!(up.terminate(Duration::from_secs(30)).success(), "{}", up.output());
}

#[test]
fn the_walk_stops_when_its_operator_is_killed_and_services_do_not_outlive_the_launcher() {
    let endpoint = free_endpoint();
    let up = up(&endpoint);
    let watcher = session(&endpoint, auth::OBSERVER);
    let (_watch, seen) = watch_ticks(&watcher);
    let holder = hold_walk(&endpoint);
    // Walk three steps, then SIGKILL the operator's teleop.
    up.wait_for("step 3 landed", Duration::from_secs(30));
    let killed_ns = wpg_node::now_ns();
    let pid = nix::unistd::Pid::from_raw(holder.child.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGKILL).unwrap();
    // The deadman stops the walk, which comes to rest.
    let released = up.wait_for("no operator holds the walk any more (deadman)", STARTUP);
    let deadline = Instant::now() + STARTUP;
    let rest = loop {
        let rest = seen.lock().unwrap().gait.iter().find_map(|(&tick, &(origin, state))| {
            (origin > killed_ns && state == WalkState::Idle).then_some(tick)
        });
        if let Some(rest) = rest {
            break rest;
        }
        assert!(Instant::now() < deadline, "still walking long after the kill:\n{}", up.output());
        std::thread::sleep(Duration::from_millis(50));
    };
    // Within one step (0.4 s of ticks) of the kill the footstep service is stopping: counted
    // in the ticks the clock issued, from the one it had issued when the signal was sent.
    let seen = seen.lock().unwrap();
    let killed = seen.tick_at(killed_ns);
    let stopping = seen
        .gait
        .range(killed..rest)
        .find(|(_, (_, state))| matches!(state, WalkState::Stopping | WalkState::LastStep))
        .map(|(&tick, _)| tick)
        .expect("the walk went through its stopping steps");
    eprintln!("killed operator at tick {killed}: stopping at tick {stopping}, at rest at {rest}");
    let released = tick_after(&released, "] tick ");
    assert!(killed < released && released <= stopping, "released at tick {released}");
    assert!(stopping - killed <= 40, "stopping {} ticks after the kill", stopping - killed);
    drop(seen);
    watcher.close().wait().unwrap();

    // The launcher SIGKILLed: its services get SIGTERM and exit; no orphan runs on.
    let pipeline = service_pid(&up, "pipeline").expect("pipeline pid");
    let pid = nix::unistd::Pid::from_raw(up.child.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGKILL).unwrap();
    // (An orphan runs on for good: 30 s tells it from a shutdown slowed by a loaded machine.)
    let deadline = Instant::now() + Duration::from_secs(30);
    while std::path::Path::new(&format!("/proc/{pipeline}")).exists() {
        // A zombie until its parent (init here) reaps it: gone as far as running goes.
        let stat = std::fs::read_to_string(format!("/proc/{pipeline}/stat")).unwrap_or_default();
        if stat.split_whitespace().nth(2) == Some("Z") {
            break;
        }
        assert!(Instant::now() < deadline, "the pipeline outlived its launcher by 30 s");
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn a_tick_stamped_ahead_by_an_authorised_peer_is_refused_and_the_walk_goes_on() {
    // gait | body: the body process takes the sync stage's preview from the network. The gait
    // process's own user (allowed on that key) publishes one 1.5 s of ticks ahead (within the
    // 2 s a stage took before it followed the clock, after which the pipeline froze for
    // good), then one 10¹² ticks ahead.
    let endpoint = free_endpoint();
    let mut up = Proc::spawn(
        &bin("wpg"),
        &["up", "--compose", "deploy/compose.split.toml", "--router", &endpoint],
    );
    up.wait_for("all services of robot humanoid28 are up", STARTUP);
    let watcher = session(&endpoint, auth::OBSERVER);
    let (_watch, seen) = watch_ticks(&watcher);
    let forger = impostor(&endpoint, &auth::service_user("gait"));
    for ahead in [150, FORGED_TICK] {
        let real: wpg_common::msgs::LateralInput = newest(&watcher, &keys::PREVIEW.key(ROBOT));
        let mut forged = real.clone();
        forged.header.tick = if ahead == FORGED_TICK { ahead } else { real.header.tick + ahead };
        let refused = format!("input tick {} is ahead of any the clock", forged.header.tick);
        // Put until the body process has seen it (a put before the new session's routes are
        // known is lost).
        let deadline = Instant::now() + Duration::from_secs(30);
        while !up.output().contains(&refused) {
            assert!(Instant::now() < deadline, "the forged tick never arrived:\n{}", up.output());
            forger.put(keys::PREVIEW.key(ROBOT), wire::encode(&forged)).wait().unwrap();
            std::thread::sleep(Duration::from_millis(250));
        }
        let before = seen.lock().unwrap().newest_joints();
        let (average, typical) = clock_rates(&joints_after(&seen, before, 100));
        eprintln!(
            "after a preview {} ticks ahead: {typical:.1} Hz, {average:.1} Hz on average",
            forged.header.tick - real.header.tick
        );
        assert!(
            average <= 120.0 && (80.0..=120.0).contains(&typical),
            "the joints came at {typical:.1} Hz ({average:.1} Hz on average) after the forgery"
        );
    }
    assert!(seen.lock().unwrap().ticks.iter().all(|&t| t < FORGED_TICK), "a stage took it");
    forger.close().wait().unwrap();
    watcher.close().wait().unwrap();
    assert!(up.terminate(Duration::from_secs(30)).success(), "{}", up.output());
}

#[test]
fn a_teleport_stamped_a_few_ticks_ahead_is_refused_by_the_ik_and_the_joints_do_not_jump() {
    // One process per stage: the IK takes the lateral stage's reference from the network. The
    // lateral process's user puts the newest reference with the left sole 0.25 m up, stamped
    // three ticks ahead: "0.25 m in 30 ms" passed the 6 m/s bound when it divided by the
    // stamps; by the IK's own clock it is 0.25 m in about two ticks.
    let endpoint = free_endpoint();
    let up = Proc::spawn(
        &bin("wpg"),
        &["up", "--compose", "deploy/compose.per-stage.toml", "--router", &endpoint],
    );
    up.wait_for("all services of robot humanoid28 are up", STARTUP);
    let _holder = hold_walk(&endpoint);
    up.wait_for("step 2 landed", Duration::from_secs(30));
    let watcher = session(&endpoint, auth::OBSERVER);
    let joints = watcher.declare_subscriber(keys::JOINTS.key(ROBOT)).wait().unwrap();
    let forger = impostor(&endpoint, &auth::service_user("lateral"));
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut forged_ticks = Vec::new();
    while !up.output().contains("left sole moves 0.2") {
        assert!(Instant::now() < deadline, "the forged reference never arrived:\n{}", up.output());
        let mut forged: CartesianRef = newest(&watcher, &keys::REFERENCE.key(ROBOT));
        forged.header.tick += 3;
        forged.t_world_lsole.position[2] += 0.25;
        forged_ticks.push(forged.header.tick);
        forger.put(keys::REFERENCE.key(ROBOT), wire::encode(&forged)).wait().unwrap();
        std::thread::sleep(Duration::from_millis(250));
    }
    let refusal = up.wait_for("left sole moves 0.2", Duration::ZERO);
    eprintln!("{refusal}");
    // The joints of the 300 ticks from the forgery on: every tick's, none moved by more
    // than the walk moves them (under 0.05 rad a tick: the shipped gaits' fastest joint
    // turns at under 3 rad/s), and the clock at its rate.
    let mut q: BTreeMap<u64, (u64, Vec<f64>)> = BTreeMap::new();
    while q.len() < 300 {
        let s = joints.recv_timeout(Duration::from_secs(5)).unwrap().expect("joints");
        let j: JointState = wire::decode(&s.payload().to_bytes()).unwrap();
        q.insert(j.header.tick, (j.header.origin_ns, j.q));
    }
    let steps = q.iter().zip(q.iter().skip(1)).map(|((t0, (_, a)), (t1, (_, b)))| {
        let most = a.iter().zip(b).map(|(x, y)| (y - x).abs()).fold(0.0, f64::max);
        most / (t1 - t0) as f64
    });
    let jump = steps.fold(0.0, f64::max);
    let ticks: Vec<(u64, u64)> = q.iter().map(|(&t, (o, _))| (t, *o)).collect();
    let (average, typical) = clock_rates(&ticks);
    eprintln!(
        "forged ticks {forged_ticks:?}: largest joint step {jump:.4} rad a tick, \
               {typical:.1} Hz, {average:.1} Hz on average"
    );
    assert!(jump < 0.05, "a joint moved {jump:.3} rad in a tick");
    assert!(
        average <= 120.0 && (80.0..=120.0).contains(&typical),
        "the joints came at {typical:.1} Hz ({average:.1} Hz on average) after the forgery"
    );
    forger.close().wait().unwrap();
    watcher.close().wait().unwrap();
}

#[test]
fn a_launcher_stopped_mid_walk_stops_the_walk_before_its_services_exit() {
    let endpoint = free_endpoint();
    let mut up = up(&endpoint);
    let _holder = hold_walk(&endpoint);
    up.wait_for("step 2 landed", Duration::from_secs(30));
    // Ctrl-C / SIGTERM to `wpg up` mid-walk: the walk goes through its stopping steps (the
    // internal clock keeps ticking), then the process exits; the holder sees the walk end.
    assert!(up.terminate(Duration::from_secs(30)).success(), "{}", up.output());
    let log = up.output();
    let asked = log.find("asked to exit mid-walk: stopping the walk first").expect(&log);
    let standing = log.find("standing: exiting").expect(&log);
    assert!(asked < standing, "{log}");
    assert!(log[asked..].contains("no operator holds the walk any more"), "{log}");
    assert!(log.contains("pipeline │ stopped (exit status: 0)"), "{log}");
}

#[test]
fn on_tls_endpoints_only_peers_with_a_certificate_of_the_local_ca_connect() {
    let endpoint = free_endpoint().replace("tcp/", "tls/");
    let mut up = up(&endpoint);
    // A wpg client finds the certificates by itself: mutual TLS, then user/password.
    let watcher = session(&endpoint, auth::OBSERVER);
    let state: GaitState = newest(&watcher, &keys::GAIT_STATE.key(ROBOT));
    assert_eq!(state.sagittal.state, WalkState::Idle);
    watcher.close().wait().unwrap();
    // Trusting the router's CA: with this machine's certificate admitted; with none, or one
    // that CA did not sign, refused even with the right password.
    let files = auth::tls_files().unwrap();
    let dir = wpg_tests::scratch("tls-foreign");
    let key = rcgen::KeyPair::generate().unwrap();
    let foreign =
        rcgen::CertificateParams::new(vec!["localhost".to_owned()]).unwrap().self_signed(&key);
    std::fs::write(dir.join("foreign.pem"), foreign.unwrap().pem()).unwrap();
    std::fs::write(dir.join("foreign.key"), key.serialize_pem()).unwrap();
    let cases = [
        (Some((files.cert.clone(), files.key.clone())), true),
        (None, false),
        (Some((dir.join("foreign.pem"), dir.join("foreign.key"))), false),
    ];
    for (client_cert, admitted) in cases {
        let mut c = NodeArgs::client_of(&endpoint).config(auth::OPERATOR).unwrap();
        let mut tls = serde_json::json!({
            "root_ca_certificate": files.ca,
            "enable_mtls": true,
            "connect_certificate": null,
            "connect_private_key": null,
        });
        if let Some((cert, key)) = &client_cert {
            tls["connect_certificate"] = serde_json::json!(cert);
            tls["connect_private_key"] = serde_json::json!(key);
        }
        c.insert_json5("transport/link/tls", &tls.to_string()).unwrap();
        let opened = zenoh::open(c).wait();
        assert_eq!(opened.is_ok(), admitted, "client certificate {client_cert:?}");
        if let Ok(s) = opened {
            s.close().wait().unwrap();
        }
    }
    assert!(up.terminate(Duration::from_secs(30)).success(), "{}", up.output());
}

#[test]
fn a_stopped_pipeline_is_reported_stalled_and_recovers_without_a_burst() {
    let endpoint = free_endpoint();
    let up = up(&endpoint);
    let status = || status_table(&endpoint);
    let pipeline = nix::unistd::Pid::from_raw(service_pid(&up, "pipeline").expect("pid"));
    // `wpg status`'s table, gathered from a session opened before the stop: its liveliness
    // query then goes out at once, within the link lease that keeps the stopped process's
    // session (and its services) alive; a `wpg status` started after the stop may ask only
    // once that has expired on a loaded machine.
    let watcher = session(&endpoint, auth::OBSERVER);
    nix::sys::signal::kill(pipeline, nix::sys::signal::Signal::SIGSTOP).unwrap();
    let stopped = Instant::now();
    let gather = wpg::introspect::gather(&watcher, Some(ROBOT), Duration::from_millis(1200));
    let all = tokio::runtime::Runtime::new().unwrap().block_on(gather).unwrap();
    let table = wpg::introspect::format_status(&all);
    for service in ["footstep", "sync", "lateral", "wbik"] {
        let row = table.lines().find(|l| l.trim_start().starts_with(service)).expect(&table);
        assert!(row.contains("STALLED"), "{:?} after the stop:\n{table}", stopped.elapsed());
    }
    watcher.close().wait().unwrap();
    nix::sys::signal::kill(pipeline, nix::sys::signal::Signal::SIGCONT).unwrap();
    // Back: its session reconnects to the router, its reports come again, and its clock
    // issues ticks at the gait's rate, not the ones it missed at once.
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let table = status();
        let healthy = ["footstep", "sync", "lateral", "wbik"].iter().all(|s| {
            table.lines().any(|l| {
                let cols: Vec<&str> = l.split_whitespace().collect();
                cols.first() == Some(s)
                    && cols.get(1) == Some(&"yes")
                    && cols
                        .get(2)
                        .and_then(|r| r.parse::<f64>().ok())
                        .is_some_and(|r| (80.0..=120.0).contains(&r))
            })
        });
        // No catching up: no rate above the gait's in any report after the pause.
        for l in table.lines() {
            let cols: Vec<&str> = l.split_whitespace().collect();
            if let Some(rate) = cols.get(2).and_then(|r| r.parse::<f64>().ok()) {
                assert!(rate <= 120.0, "a burst after SIGCONT:\n{table}");
            }
        }
        if healthy {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "not healthy 30 s after SIGCONT:\n{table}\n{}",
            up.output()
        );
    }
}

#[test]
fn a_command_flood_is_bounded_and_the_walk_still_starts_and_stops() {
    let endpoint = free_endpoint();
    let up = up(&endpoint);
    let watcher = session(&endpoint, auth::OBSERVER);
    let (_watch, seen) = watch_ticks(&watcher);
    let before = joints_after(&seen, 0, 1)[0].0;
    // Valid commands as fast as an operator's session puts them: 10 000, and on until more
    // than the queue's 256 have come within one tick (the pace of the puts and of the ticks
    // is the machine's): the excess is dropped, and said so.
    const DROPPED: &str = "command(s) dropped: more than 256 arrived within one tick";
    let flooder = session(&endpoint, auth::OPERATOR);
    let started = Instant::now();
    let mut sent = 0u64;
    while sent < 10_000 || !up.output().contains(DROPPED) {
        assert!(sent < 500_000, "no drop reported after {sent} commands:\n{}", up.output());
        for id in sent..sent + 1000 {
            let kind = CommandKind::Steer { phi: 0.1 };
            let c = Command { robot: ROBOT.into(), id: 1_000_000 + id, kind };
            flooder.put(keys::COMMAND.key(ROBOT), wire::encode(&c)).wait().unwrap();
        }
        sent += 1000;
    }
    let flood = started.elapsed();
    // The clock keeps its rate through it and for a second after: no freeze, no catch-up
    // burst.
    let through = (seen.lock().unwrap().newest_joints() - before) as usize;
    let (average, typical) = clock_rates(&joints_after(&seen, before, through + 100));
    assert!(
        average <= 120.0 && (80.0..=120.0).contains(&typical),
        "{typical:.1} Hz ({average:.1} Hz on average) through a flood of {flood:?}"
    );
    flooder.close().wait().unwrap();
    watcher.close().wait().unwrap();
    // Whatever the queue dropped (reported), an operator still starts and stops the walk.
    let holder = hold_walk(&endpoint);
    let mut stop = Proc::spawn(&bin("wpg"), &["teleop", "--stop", "--connect", &endpoint]);
    assert!(stop.wait(Duration::from_secs(30)).success(), "{}", stop.output());
    assert!(stop.output().contains("stop accepted"), "{}", stop.output());
    holder.wait_for("the walk ended at tick", Duration::from_secs(20));
    eprintln!("{sent} commands put in {flood:?}; {typical:.1} Hz, {average:.1} Hz on average");
    eprintln!("{}", up.wait_for(DROPPED, Duration::ZERO));
}

#[test]
fn an_observer_that_stops_reading_does_not_slow_the_walk() {
    let endpoint = free_endpoint();
    let up = up(&endpoint);
    // An authenticated observer whose session stops reading at its first sample (a callback
    // that never returns blocks its receive task), with a tiny socket buffer so the router's
    // queue toward it fills within a second instead of tens of seconds. It also watches
    // liveliness, so the router owes it declarations too (the walk's lease below).
    let mut stuck_config =
        NodeArgs::client_of(&format!("{endpoint}#so_rcvbuf=4096")).config(auth::OBSERVER).unwrap();
    stuck_config.insert_json5("transport/link/rx/buffer_size", "4096").unwrap();
    let stuck = zenoh::open(stuck_config).wait().unwrap();
    let entered = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let (_never_tx, never) = std::sync::mpsc::channel::<()>();
    let never = Arc::new(Mutex::new(never));
    let (e2, n2) = (entered.clone(), never.clone());
    let _data = stuck
        .declare_subscriber(format!("{}/{ROBOT}/**", keys::ROOT))
        .callback(move |_| {
            e2.store(true, std::sync::atomic::Ordering::SeqCst);
            let _ = n2.lock().unwrap().recv();
        })
        .wait()
        .unwrap();
    let _tokens = stuck
        .liveliness()
        .declare_subscriber(format!("{}/**", keys::ROOT))
        .callback(move |_| {
            let _ = never.lock().unwrap().recv();
        })
        .wait()
        .unwrap();
    // A healthy observer times the clock's ticks at arrival.
    let watcher = session(&endpoint, auth::OBSERVER);
    let arrivals = Arc::new(Mutex::new(Vec::<(Instant, u64)>::new()));
    let a2 = arrivals.clone();
    let _clock = watcher
        .declare_subscriber(keys::GAIT_STATE.key(ROBOT))
        .callback(move |s| {
            if let Ok(g) = wire::decode::<GaitState>(&s.payload().to_bytes()) {
                a2.lock().unwrap().push((Instant::now(), g.header().tick));
            }
        })
        .wait()
        .unwrap();
    let holder = hold_walk(&endpoint);
    assert!(entered.load(std::sync::atomic::Ordering::SeqCst), "the observer never got stuck");
    let window = Duration::from_secs(12);
    std::thread::sleep(window);
    let seen = arrivals.lock().unwrap().clone();
    let gaps: Vec<Duration> = seen.windows(2).map(|w| w[1].0 - w[0].0).collect();
    let longest = gaps.iter().max().copied().unwrap_or_default();
    let ((t0, k0), (t1, k1)) = (seen[0], seen[seen.len() - 1]);
    let (span, elapsed) = (k1 - k0, t1 - t0);
    eprintln!(
        "stuck observer: {} gait states in {elapsed:?} (ticks {span}), longest gap {longest:?}",
        seen.len()
    );
    // 100 Hz throughout, none held back for long. A router blocking toward the stuck session
    // would hold the walk for its wait_before_close, 5 s (`wpg::acl::congestion`), again and
    // again; a loaded machine holds it for a few hundred milliseconds at times (two tests
    // running side by side have both seen the same 0.35 s stall), the ticks missed meanwhile
    // not caught up with.
    let rate = span as f64 / elapsed.as_secs_f64();
    assert!(rate >= 75.0, "ticks {span} in {elapsed:?}: {rate:.1} Hz");
    assert!(longest < Duration::from_secs(1), "a {longest:?} gap in the walk");
    let log = up.output();
    assert!(!log.contains("degraded"), "{log}");
    assert!(!holder.output().contains("ended"), "{}", holder.output());
    drop(holder);
}

/// A walk whose router cache was poisoned: mid-walk the cache's last message on `key` is
/// replaced by the newest one after `poison` (and one tick on), published under the
/// pipeline's own user while the pipeline is stopped; then the pipeline dies and the launcher
/// restarts it, resuming from that cache.
fn poisoned_restart<M: Message>(endpoint: &str, key: &str, poison: impl FnOnce(&mut M)) -> Restart {
    let up = up(endpoint);
    let watcher = session(endpoint, auth::OBSERVER);
    let (watch, seen) = watch_ticks(&watcher);
    let holder = hold_walk(endpoint);
    up.wait_for("step 2 landed", Duration::from_secs(30));
    let mut poisoned: M = newest(&watcher, key);
    let pid = nix::unistd::Pid::from_raw(service_pid(&up, "pipeline").expect("pid"));
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGSTOP).unwrap();
    poison(&mut poisoned);
    let forger = impostor(endpoint, &auth::service_user("pipeline"));
    put_until_cached(&forger, key, &wire::encode(&poisoned));
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGKILL).unwrap();
    Restart { up, _holder: holder, watcher, _watch: watch, seen }
}

/// A walk restarted from a poisoned cache: the launcher, the operator holding the walk, an
/// observer's session and what it saw from before the stop on.
struct Restart {
    up: Proc,
    _holder: Proc,
    watcher: zenoh::Session,
    _watch: zenoh::pubsub::Subscriber<()>,
    seen: Arc<Mutex<Seen>>,
}

/// Put `bytes` on `key` as `session` until the router's last-value cache answers with them:
/// a put before the new session's routes are known is lost.
fn put_until_cached(session: &zenoh::Session, key: &str, bytes: &[u8]) {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        session.put(key, bytes.to_vec()).wait().unwrap();
        std::thread::sleep(Duration::from_millis(100));
        let replies = session.get(key).timeout(Duration::from_secs(5)).wait().unwrap();
        let cached = replies
            .recv()
            .ok()
            .and_then(|r| r.result().ok().map(|s| s.payload().to_bytes().into_owned()));
        if cached.as_deref() == Some(bytes) {
            return;
        }
        assert!(Instant::now() < deadline, "the cache of {key} never took the forged message");
    }
}

/// The restarted pipeline stays up and holds: one restart, and no joints published for 3 s
/// from now on. Its log.
fn holds_without_joints(up: &Proc, watcher: &zenoh::Session) -> String {
    let joints = watcher.declare_subscriber(keys::JOINTS.key(ROBOT)).wait().unwrap();
    std::thread::sleep(Duration::from_secs(3));
    let log = up.output();
    assert_eq!(log.matches("pipeline │ restarting").count(), 1, "{log}");
    let mut moved = Vec::new();
    while let Ok(Some(s)) = joints.try_recv() {
        let j: JointState = wire::decode(&s.payload().to_bytes()).unwrap();
        moved.push(j.header.tick);
    }
    assert!(moved.is_empty(), "joints published while holding: ticks {moved:?}\n{log}");
    log
}

#[test]
fn a_poisoned_cached_joint_state_makes_the_restarted_ik_hold_not_jump_nor_crash_loop() {
    // The poison: a knee beyond its limit.
    let endpoint = free_endpoint();
    let r = poisoned_restart(&endpoint, &keys::JOINTS.key(ROBOT), |j: &mut JointState| {
        j.header.tick += 1;
        j.q[3] = 7.0;
    });
    r.up.wait_for("[wbik] degraded: not resuming from the cache", STARTUP);
    r.up.wait_for("from the posture the IK starts from", Duration::from_secs(30));
    holds_without_joints(&r.up, &r.watcher);
    let table = status_table(&endpoint);
    let wbik = table.lines().find(|l| l.trim_start().starts_with("wbik")).expect(&table);
    assert!(wbik.contains("yes"), "the IK is not alive:\n{table}");
}

#[test]
fn a_corrupt_cached_snapshot_makes_the_restarted_generator_start_afresh_and_the_ik_hold() {
    // The poison: the walking-state snapshot truncated (what a bug or a compromised stage
    // could leave).
    let endpoint = free_endpoint();
    let r = poisoned_restart(&endpoint, &keys::SNAPSHOT.key(ROBOT), |s: &mut Snapshot| {
        s.header.tick += 1;
        s.state.truncate(s.state.len() / 2);
    });
    let up = &r.up;
    up.wait_for("[footstep] degraded: not resuming from the cache", STARTUP);
    // The generator starts afresh, standing at its home pose, numbering its ticks after the
    // cached ones: after the last gait state the pipeline published before it was stopped
    // (however many ticks it made between the snapshot taken above and the stop). The IK,
    // resumed mid-walk from its own cache, refuses a reference that jumps there and holds the
    // joints.
    const AFRESH: &str = "started afresh: the walk under way at tick ";
    let last = tick_after(&up.wait_for(AFRESH, Duration::from_secs(30)), AFRESH);
    up.wait_for(&format!("reference of tick {}", last + 1), Duration::from_secs(30));
    let refused = up.wait_for("m/s): refused", Duration::from_secs(30));
    let since = Instant::now();
    let log = holds_without_joints(up, &r.watcher);
    let walking: Vec<u64> = (r.seen.lock().unwrap().gait.iter())
        .filter(|(_, (_, state))| *state != WalkState::Idle)
        .map(|(&tick, _)| tick)
        .collect();
    assert_eq!(walking.last(), Some(&last), "the walk the pipeline published before the stop");
    assert!(!log.contains("input tick 0:"), "the pipeline's ticks went back:\n{log}");
    // The stalled chain's re-sends (every 200 ms) log a line a second, not one each: over the
    // seconds since the first refusal was seen, and a second or two it may have come before.
    let refusals = log.matches("m/s): refused").count();
    let most = since.elapsed().as_secs() + 3;
    assert!(refusals as u64 <= most, "{refusals} refusals logged in about {most} s:\n{log}");
    eprintln!("{refusals} refusals logged, the first: {refused}");
    // Both say so for as long as it lasts.
    let table = status_table(&endpoint);
    for (service, why) in [("footstep", "started afresh"), ("wbik", "refused")] {
        let row = table.lines().find(|l| l.trim_start().starts_with(service)).expect(&table);
        assert!(row.contains("yes"), "{service} is not alive:\n{table}");
        assert!(table.contains(why), "{service} does not say {why:?}:\n{table}");
    }
}

#[test]
fn a_cached_reference_stamped_far_ahead_resumes_the_lateral_stage_on_the_pipelines_ticks() {
    // The poison: the lateral stage's last reference, stamped 10¹² (the restarted stage
    // "resumed after tick 1000000000000" and waited for it: no joints from then on).
    let endpoint = free_endpoint();
    let r = poisoned_restart(&endpoint, &keys::REFERENCE.key(ROBOT), |c: &mut CartesianRef| {
        c.header.tick = FORGED_TICK;
    });
    let line = r.up.wait_for("ahead of the pipeline's tick", STARTUP);
    assert!(line.contains("[lateral]") && line.contains("of tick 1000000000000"), "{line}");
    let resumed = tick_after(&line, "ahead of the pipeline's tick ");
    // The walk goes on from where the pipeline was, at the clock's rate, none of its ticks
    // the forged one, and its steps land.
    let joints = joints_after(&r.seen, resumed, 200);
    let (average, typical) = clock_rates(&joints);
    eprintln!("{line}\nafter the restart: {typical:.1} Hz, {average:.1} Hz on average");
    assert!(
        average <= 120.0 && (80.0..=120.0).contains(&typical),
        "{typical:.1} Hz ({average:.1} Hz on average) after the restart"
    );
    // (The forged reference itself was seen on its key: the chain's own output never is.)
    let newest = r.seen.lock().unwrap().newest_joints();
    assert!(newest < FORGED_TICK, "joints of tick {newest}");
    let log = r.up.output();
    let after_restart = &log[log.find("pipeline │ restarting").expect("restarted")..];
    assert!(after_restart.contains("landed"), "no step landed after the restart:\n{log}");
    assert!(!after_restart.contains("m/s): refused"), "the IK refused the walk:\n{log}");
}

#[test]
fn a_cached_all_zero_posture_makes_the_restarted_ik_hold_not_jump() {
    // The poison: every joint at 0 rad, within every limit (the joints jumped 0.70 rad).
    let endpoint = free_endpoint();
    let r = poisoned_restart(&endpoint, &keys::JOINTS.key(ROBOT), |j: &mut JointState| {
        j.header.tick += 1;
        j.q.iter_mut().for_each(|q| *q = 0.0);
    });
    let refused = r.up.wait_for("from the posture the IK starts from", STARTUP);
    eprintln!("{refused}");
    holds_without_joints(&r.up, &r.watcher);
}

#[test]
fn a_scenario_driver_s_ids_cannot_be_squatted_by_another_operator() {
    // The squat: an operator puts commands under ids 1..=64, 64 every 100 ms, from before
    // the scenario's first command to its end (a stride of NaN: refused, changing nothing,
    // but taking the id). A driver numbering its commands 1, 2, … had its Start, Steer and
    // Stop refused "already taken by another command" (72 steps walked instead of 10). The
    // pipeline on its own clock (100 Hz from start-up): at most 64 commands a tick, under the
    // queue's 256, so that none of the driver's is dropped.
    const SCENARIO: &str = "config/scenarios/hardware_steer10.toml";
    let endpoint = free_endpoint();
    let mut up = Proc::spawn(&bin("wpg"), &["up", "--walk", SCENARIO, "--router", &endpoint]);
    up.wait_for("router │ listening", STARTUP);
    let squatter = session(&endpoint, auth::OPERATOR);
    // The squatter's own answers: every id it put was taken, and refused as not finite.
    let acks = squatter.declare_subscriber(keys::ACK.key(ROBOT)).wait().unwrap();
    let done = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let squat = std::thread::spawn({
        let done = done.clone();
        move || {
            let mut puts = 0u64;
            while !done.load(std::sync::atomic::Ordering::Relaxed) {
                for id in 1..=64 {
                    let kind = CommandKind::Stride { stride: f64::NAN };
                    let c = Command { robot: ROBOT.into(), id, kind };
                    squatter.put(keys::COMMAND.key(ROBOT), wire::encode(&c)).wait().unwrap();
                }
                puts += 64;
                std::thread::sleep(Duration::from_millis(100));
            }
            puts
        }
    });
    let ok = up.wait(Duration::from_secs(180)).success();
    done.store(true, std::sync::atomic::Ordering::Relaxed);
    let puts = squat.join().unwrap();
    let log = up.output();
    assert!(ok, "{log}");
    let mut squatted = BTreeSet::new();
    while let Ok(Some(s)) = acks.try_recv() {
        let ack: CommandAck = wire::decode(&s.payload().to_bytes()).unwrap();
        if let AckOutcome::Refused { reason } = &ack.outcome
            && ack.id <= 64
            && reason.contains("stride NaN is not finite")
        {
            squatted.insert(ack.id);
        }
    }
    let summary = log.lines().find(|l| l.contains(" steps landed")).expect("a summary");
    eprintln!("{puts} squatting commands put, ids {squatted:?} taken by them; {summary}");
    assert_eq!(squatted.len(), 64, "the squat did not take every id: {squatted:?}\n{log}");
    assert!(!log.contains("already taken") && !log.contains("dropped"), "{log}");
    // Every command of the script taken: the scenario's 10 steps, steered at step 3.
    assert!(summary.contains(", 10 steps landed,"), "{log}");
}
