//! The services as separate OS processes on loopback (issue: Zenoh microservices), each test
//! with its own router port so they never meet. The binaries come from the workspace build
//! (`cargo build --workspace --all-targets`, as tests/run does).

use std::time::Duration;

use wpg_common::keys;
use wpg_common::msgs::{AckOutcome, Command, CommandAck, CommandKind};
use wpg_common::wire;
use wpg_tests::{
    Proc, bin, free_endpoint, offline, same_files, same_scene, scratch, service_pid,
    session_when_up, walk_recorded,
};

const STARTUP: Duration = Duration::from_secs(90);

/// The shipped deployments of the pipeline on one host (deploy/): all stages in one process,
/// gait | body, a process per stage.
const DEPLOYMENTS: [&str; 3] =
    ["deploy/compose.toml", "deploy/compose.split.toml", "deploy/compose.per-stage.toml"];

/// paper_fig10 through the stages deployed by `compose` on an external lockstep clock, the
/// commands sent as teleop commands by the launcher's driver, recorded from what the pipeline
/// publishes: the files of the offline run, byte for byte, and its recording the same 3D
/// scene, message for message.
fn network_equals_offline(compose: &str) {
    let name = std::path::Path::new(compose).file_stem().unwrap().to_string_lossy().into_owned();
    let dir = scratch(&format!("equal-{name}"));
    let endpoint = free_endpoint();
    let scenario = "config/scenarios/paper_fig10.toml";
    let net = dir.join("net");
    let mut up = walk_recorded(compose, scenario, &net, &endpoint);
    let status = up.wait(Duration::from_secs(240));
    let log = up.output();
    assert!(status.success(), "{log}");
    assert!(log.contains("32 steps landed, 0 references and 0 joint messages lost"), "{log}");
    let off = dir.join("off");
    offline(scenario, &off);
    same_files(&off, &net);
    same_scene(&off.join("walk.mcap"), &net.join("walk.mcap"));
    // Every process stopped cleanly.
    let c = wpg::compose::Compose::load(&wpg_tests::root().join(compose)).unwrap();
    for p in c.processes.iter().filter(|p| p.enabled(&[])) {
        assert!(
            log.contains(&format!("{} │ stopped (exit status: 0)", p.name)),
            "{}:\n{log}",
            p.name
        );
    }
}

#[test]
fn networked_run_in_one_process_equals_the_offline_run_bit_for_bit() {
    network_equals_offline(DEPLOYMENTS[0]);
}

#[test]
fn networked_run_in_two_processes_equals_the_offline_run_bit_for_bit() {
    network_equals_offline(DEPLOYMENTS[1]);
}

#[test]
fn networked_run_in_a_process_per_stage_equals_the_offline_run_bit_for_bit() {
    network_equals_offline(DEPLOYMENTS[2]);
}

#[test]
fn networked_run_at_1khz_equals_the_offline_run() {
    // N = 2000 preview samples, 1 ms ticks, lockstep: the same files and scene as `wpg sim`.
    let dir = scratch("1khz");
    let endpoint = free_endpoint();
    let scenario = "config/scenarios/walk_1khz.toml";
    let net = dir.join("net");
    let mut up = walk_recorded(DEPLOYMENTS[0], scenario, &net, &endpoint);
    assert!(up.wait(Duration::from_secs(300)).success(), "{}", up.output());
    assert!(
        up.output().contains("10 steps landed, 0 references and 0 joint messages lost"),
        "{}",
        up.output()
    );
    let off = dir.join("off");
    offline(scenario, &off);
    same_files(&off, &net);
    same_scene(&off.join("walk.mcap"), &net.join("walk.mcap"));
}

/// Kill process `process` of deployment `compose` with SIGKILL once the walk is under way,
/// and check that the walk holds, is reported, resumes when the launcher has restarted the
/// process, and still equals the offline run (files and recorded scene).
fn kill_and_resume(compose: &str, process: &str) {
    let dir = scratch(&format!("kill-{process}-{}", compose.len()));
    let endpoint = free_endpoint();
    // 32 steps: after the restart the lockstep walk lasts long enough (seconds, not a few
    // hundred milliseconds) for the teleop's re-sent command to find the restarted stage.
    let scenario = "config/scenarios/straight32.toml";
    let net = dir.join("net");
    let c = wpg::compose::Compose::load(&wpg_tests::root().join(compose)).unwrap();
    let services =
        c.processes.iter().find(|p| p.name == process).expect("process").services.clone();
    let has_footstep = services.iter().any(|s| s == "footstep");
    let up = walk_recorded(compose, scenario, &net, &endpoint);
    // An operator's teleop, connected before the crash: a command it puts while the footstep
    // stage is down is lost on the wire; it re-sends it (same id) until the restarted stage
    // takes it. It asks for the feet distance the walk already has, so the run must still
    // equal the offline one. It connects as the launcher starts, not once the walk is under
    // way: the lockstep walk runs as fast as the machine allows, and might be over by then.
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let (go_tx, go_rx) = std::sync::mpsc::channel::<()>();
    let resent = has_footstep.then(|| {
        let endpoint = endpoint.clone();
        let stack = wpg_common::config::Scenario::load(&wpg_tests::root().join(scenario))
            .expect("scenario")
            .stack;
        let distance = stack.gait.feet_distance_initial;
        std::thread::spawn(move || {
            let session = session_when_up(&endpoint, wpg_node::auth::OPERATOR, None);
            tokio::runtime::Runtime::new().unwrap().block_on(async {
                let mut teleop = wpg::teleop::Teleop::new(&session, "humanoid28").await.unwrap();
                ready_tx.send(()).unwrap();
                go_rx.recv().unwrap();
                let ack = teleop.request(CommandKind::FeetDistance { distance }).await;
                session.close().await.unwrap();
                ack.map(|a| (a, distance))
            })
        })
    });
    if has_footstep {
        ready_rx.recv().unwrap();
    }
    up.wait_for("step 3 landed", STARTUP);
    assert!(!up.output().contains(" steps landed, "), "the walk ended before the kill");
    let pid = service_pid(&up, process).expect("pid");
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), nix::sys::signal::Signal::SIGKILL)
        .unwrap();
    let killed = std::time::Instant::now();
    go_tx.send(()).ok();
    up.wait_for(&format!("{process} │ restarting"), Duration::from_secs(30));
    // The scheduler noticed (liveliness) and holds the walk meanwhile — unless it was killed
    // with the footstep stage: then nobody issues ticks.
    if !has_footstep {
        up.wait_for("holding the walk at tick", Duration::from_secs(30));
        // `wpg status` reports it while it lasts, or the restarted stages' fresh counters.
        let mut status =
            Proc::spawn(&bin("wpg"), &["status", "--connect", &endpoint, "--window", "1.2"]);
        assert!(status.wait(Duration::from_secs(20)).success(), "{}", status.output());
        let table = status.output();
        assert!(table.contains("robot humanoid28") && table.contains(&services[0]), "{table}");
    }
    up.wait_for("resuming after tick", STARTUP);
    eprintln!("{process} killed: resumed {:?} after", killed.elapsed());
    if let Some(resent) = resent {
        let (ack, distance) = resent.join().unwrap().unwrap_or_else(|e| {
            panic!("not acknowledged after the restart: {e:#}\n{}", up.output())
        });
        assert!(
            matches!(ack.outcome, AckOutcome::Accepted { .. })
                && ack.requested == Some(CommandKind::FeetDistance { distance }),
            "{ack:?}"
        );
    }
    let mut up = up;
    assert!(up.wait(Duration::from_secs(120)).success(), "{}", up.output());
    let log = up.output();
    assert!(log.contains("32 steps landed, 0 references and 0 joint messages lost"), "{log}");
    let off = dir.join("off");
    offline(scenario, &off);
    same_files(&off, &net);
    same_scene(&off.join("walk.mcap"), &net.join("walk.mcap"));
}

#[test]
fn killed_lateral_is_restarted_and_the_walk_resumes_exactly() {
    kill_and_resume(DEPLOYMENTS[2], "lateral");
}

#[test]
fn killed_wbik_is_restarted_and_the_walk_resumes_exactly() {
    kill_and_resume(DEPLOYMENTS[2], "wbik");
}

#[test]
fn killed_footstep_resumes_from_its_snapshot() {
    kill_and_resume(DEPLOYMENTS[2], "footstep");
}

#[test]
fn killed_body_process_is_restarted_and_the_walk_resumes_exactly() {
    kill_and_resume(DEPLOYMENTS[1], "body");
}

#[test]
fn killed_gait_process_resumes_from_its_snapshot() {
    kill_and_resume(DEPLOYMENTS[1], "gait");
}

#[test]
fn killed_all_in_one_process_resumes_exactly() {
    kill_and_resume(DEPLOYMENTS[0], "pipeline");
}

#[test]
fn two_hosts_joined_through_the_router() {
    // deploy/compose.multihost.toml: host "gait" runs the router, footstep and sync; host
    // "body" runs lateral and wbik; two launchers, one per host, on loopback.
    let dir = scratch("multihost");
    // Between hosts, TLS with mutual authentication, as the compose file has it.
    let endpoint = free_endpoint().replace("tcp/", "tls/");
    let scenario = "config/scenarios/hardware_steer10.toml";
    let net = dir.join("net");
    let compose = "deploy/compose.multihost.toml";
    let mut gait = Proc::spawn(
        &bin("wpg"),
        &[
            "up",
            "--compose",
            compose,
            "--host",
            "gait",
            "--router",
            &endpoint,
            "--walk",
            scenario,
            "--external-clock",
            "--record",
            net.to_str().unwrap(),
        ],
    );
    gait.wait_for("router │ listening", STARTUP);
    let mut body = Proc::spawn(
        &bin("wpg"),
        &[
            "up",
            "--compose",
            compose,
            "--host",
            "body",
            "--router",
            &endpoint,
            "--scenario",
            scenario,
        ],
    );
    assert!(
        gait.wait(Duration::from_secs(180)).success(),
        "gait:\n{}\nbody:\n{}",
        gait.output(),
        body.output()
    );
    assert!(
        !gait.output().contains("body │ started"),
        "lateral and wbik run on the body host only"
    );
    assert!(body.output().contains("body │ started"), "{}", body.output());
    assert!(!body.output().contains("gait │ started"), "{}", body.output());
    assert!(body.terminate(Duration::from_secs(20)).success(), "{}", body.output());
    // (Shown if a comparison below fails.)
    eprintln!("gait:\n{}\nbody:\n{}", gait.output(), body.output());
    let off = dir.join("off");
    offline(scenario, &off);
    same_files(&off, &net);
    same_scene(&off.join("walk.mcap"), &net.join("walk.mcap"));
}

#[test]
fn teleop_status_echo_and_bad_commands() {
    let endpoint = free_endpoint();
    let mut up = Proc::spawn(&bin("wpg"), &["up", "--router", &endpoint]);
    up.wait_for("all services of robot humanoid28 are up", STARTUP);
    let wpg = |args: &[&str]| {
        let mut full = args.to_vec();
        full.extend(["--connect", &endpoint]);
        let mut p = Proc::spawn(&bin("wpg"), &full);
        let status = p.wait(Duration::from_secs(30));
        (status, p.output())
    };
    // `--start` holds the walk (the deadman's lease) until the walk ends.
    let mut holder = Proc::spawn(&bin("wpg"), &["teleop", "--start", "--connect", &endpoint]);
    holder.wait_for("start accepted", Duration::from_secs(30));
    holder.wait_for("holding the walk", Duration::from_secs(5));
    let (s, out) = wpg(&["teleop", "--steer", "50"]);
    assert!(s.success() && out.contains("clamped to 0.5236"), "{out}");
    let (s, out) = wpg(&["teleop", "--stride", "0.35"]);
    assert!(s.success() && out.contains("stride 0.350 m accepted"), "{out}");
    let (s, out) = wpg(&["teleop", "--robot", "nobody", "--start"]);
    assert!(
        !s.success() && out.contains("no footstep service is alive for robot \"nobody\""),
        "{out}"
    );
    let (s, out) = wpg(&["teleop", "--start"]);
    assert_eq!(s.code(), Some(1), "{out}");
    assert!(out.contains("REFUSED: already Walking"), "{out}");
    let (s, out) = wpg(&["status"]);
    assert!(s.success(), "{out}");
    for service in ["footstep", "sync", "lateral", "wbik"] {
        let line = out
            .lines()
            .find(|l| l.trim_start().starts_with(service))
            .unwrap_or_else(|| panic!("{out}"));
        assert!(line.contains(" yes "), "{line}");
    }

    // Malformed bytes and a NaN command from a raw Zenoh session: refused with a reason, the
    // walk goes on.
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let session =
            wpg_node::NodeArgs::client_of(&endpoint).open(wpg_node::auth::OPERATOR).await.unwrap();
        let acks = session.declare_subscriber(keys::ACK.key("humanoid28")).await.unwrap();
        let key = keys::COMMAND.key("humanoid28");
        let nan = Command {
            robot: "humanoid28".into(),
            id: 4242,
            kind: CommandKind::Steer { phi: f64::NAN },
        };
        // Both put again every 250 ms until both are answered: a put before the new
        // session's routes are known is lost (the footstep service answers a copy of the
        // command with its first answer).
        let mut seen = (false, false);
        let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
        while seen != (true, true) {
            assert!(tokio::time::Instant::now() < deadline, "answers seen: {seen:?}");
            session.put(&key, vec![1u8, 0, 2, 0, 9, 9]).await.unwrap();
            session.put(&key, wire::encode(&nan)).await.unwrap();
            let resend = tokio::time::Instant::now() + Duration::from_millis(250);
            while let Ok(sample) = tokio::time::timeout_at(resend, acks.recv_async()).await {
                let ack: CommandAck = wire::decode(&sample.unwrap().payload().to_bytes()).unwrap();
                match (&ack.requested, &ack.outcome) {
                    (None, AckOutcome::Refused { reason })
                        if reason.contains("malformed command") =>
                    {
                        seen.0 = true
                    }
                    (Some(CommandKind::Steer { .. }), AckOutcome::Refused { reason })
                        if ack.id == 4242 && reason.contains("not finite") =>
                    {
                        seen.1 = true
                    }
                    _ => {}
                }
            }
        }
        session.close().await.unwrap();
    });
    // `wpg echo` prints decoded messages as JSON lines.
    let (s, out) = wpg(&["echo", "wpg/humanoid28/footstep/state", "--count", "2"]);
    assert!(s.success(), "{out}");
    let lines: Vec<_> = out.lines().filter(|l| l.starts_with('{')).collect();
    assert_eq!(lines.len(), 2, "{out}");
    assert!(
        lines[0].contains(r#""type":"GaitState""#) && lines[0].contains(r#""state":"Walking""#),
        "{}",
        lines[0]
    );
    // Into a pipe whose reader has gone (`wpg echo … | head`): a clean exit, no panic.
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let echo = std::process::Command::new(bin("wpg"))
        .args(["echo", "wpg/humanoid28/footstep/state", "--connect", &endpoint])
        .stdout(writer)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&echo.stderr);
    assert!(echo.status.success() && !stderr.contains("panicked"), "{}: {stderr}", echo.status);
    // Stop, then a clean shutdown on SIGTERM.
    let (s, out) = wpg(&["teleop", "--stop"]);
    assert!(s.success() && out.contains("stop accepted"), "{out}");
    // The holder sees the walk end and exits.
    assert!(holder.wait(Duration::from_secs(20)).success(), "{}", holder.output());
    assert!(holder.output().contains("the walk ended at tick"), "{}", holder.output());
    assert!(up.terminate(Duration::from_secs(30)).success(), "{}", up.output());
    let log = up.output();
    let c = wpg::compose::Compose::load(&wpg_tests::root().join(DEPLOYMENTS[0])).unwrap();
    for process in c.processes.iter().filter(|p| p.profiles.is_empty()) {
        let name = &process.name;
        assert!(log.contains(&format!("{name} │ stopped (exit status: 0)")), "{log}");
    }
}
