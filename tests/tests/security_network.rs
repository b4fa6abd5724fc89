//! What an outsider does to the network side of `wpg up` as shipped
//! (each test its own router port): idle connections that never speak (no credentials needed
//! for that) do not lock the operator or a restarted service out, and `wpg status` names a
//! slowed or frozen walk as such.

use std::io::Read;
use std::net::TcpStream;
use std::time::{Duration, Instant};

use wpg_node::auth;
use wpg_tests::{Proc, ROBOT, STARTUP, bin, free_endpoint, hold_walk, service_pid, session};
use zenoh::Wait;

/// The clock's rate (config/gait.toml) \[Hz\].
const RATE_HZ: f64 = 100.0;

fn up(compose: &str, endpoint: &str) -> Proc {
    let up = Proc::spawn(&bin("wpg"), &["up", "--compose", compose, "--router", endpoint]);
    up.wait_for("all services of robot humanoid28 are up", STARTUP);
    up
}

/// `wpg ARGS… --connect ENDPOINT`: its output, once it exited successfully, and how long
/// it took.
fn wpg_ok(args: &[&str], endpoint: &str) -> (String, Duration) {
    let mut full = args.to_vec();
    full.extend(["--connect", endpoint]);
    let started = Instant::now();
    let mut p = Proc::spawn(&bin("wpg"), &full);
    let status = p.wait(Duration::from_secs(60));
    let took = started.elapsed();
    assert!(status.success(), "wpg {args:?} failed after {took:?}:\n{}", p.output());
    (p.output(), took)
}

/// `n` TCP connections to the router at `endpoint` that never send a byte.
fn idle_connections(endpoint: &str, n: usize) -> Vec<TcpStream> {
    let address = endpoint.trim_start_matches("tcp/");
    (0..n)
        .map(|i| TcpStream::connect(address).unwrap_or_else(|e| panic!("connection {i}: {e}")))
        .collect()
}

/// The row of `service` in a `wpg status` table.
fn row<'a>(table: &'a str, service: &str) -> &'a str {
    let found = table.lines().find(|l| l.split_whitespace().next() == Some(service));
    found.unwrap_or_else(|| panic!("no {service} row:\n{table}"))
}

#[test]
fn idle_connections_lock_out_neither_the_operator_nor_a_restarted_service() {
    let endpoint = free_endpoint();
    let up = up("deploy/compose.toml", &endpoint);
    let holder = hold_walk(&endpoint);
    up.wait_for("step 1 landed", Duration::from_secs(30));
    // 200 sockets that connect and never speak (Zenoh's default took 100 of them to refuse
    // every new connection for 10 s: the operator's stop included).
    let mut idle = idle_connections(&endpoint, 200);
    let opened = Instant::now();
    let (out, stop) = wpg_ok(&["teleop", "--stop"], &endpoint);
    assert!(out.contains("stop accepted"), "{out}");
    holder.wait_for("the walk ended at tick", Duration::from_secs(20));
    let (table, status) = wpg_ok(&["status", "--window", "1.2"], &endpoint);
    for service in ["clock", "footstep", "sync", "lateral", "wbik"] {
        assert!(row(&table, service).contains(" yes "), "{table}");
    }
    eprintln!("with 200 idle connections: stop acknowledged in {stop:?}, status in {status:?}");
    // The process start, the session and the acknowledgement, or the status window: seconds
    // on this loaded machine; locked out, the stop failed at once.
    assert!(stop < Duration::from_secs(10) && status < Duration::from_secs(10));
    // The router closes every one of them after its accept timeout (1 s): read sees the end.
    for (i, s) in idle.iter_mut().enumerate() {
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        let n = s.read(&mut [0u8; 64]).unwrap_or_else(|e| panic!("idle connection {i}: {e}"));
        assert_eq!(n, 0, "the router wrote {n} bytes to an idle connection");
    }
    let closed = opened.elapsed();
    eprintln!("the 200 idle connections were all closed by the router {closed:?} after opening");
    let timeout = Duration::from_millis(wpg::launcher::ACCEPT_TIMEOUT_MS);
    assert!(closed >= timeout && closed < timeout + Duration::from_secs(5), "{closed:?}");

    // 200 fresh ones, kept open; then the pipeline dies: the launcher restarts it, and its
    // new session gets in past them.
    let _idle = idle_connections(&endpoint, 200);
    let pid = service_pid(&up, "pipeline").expect("pipeline pid");
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), nix::sys::signal::Signal::SIGKILL)
        .unwrap();
    let killed = Instant::now();
    up.wait_for("pipeline │ restarting", Duration::from_secs(30));
    let deadline = Instant::now() + Duration::from_secs(30);
    while up.output().matches("resuming after tick").count() < 3 {
        assert!(Instant::now() < deadline, "not resumed:\n{}", up.output());
        std::thread::sleep(Duration::from_millis(20));
    }
    let back = killed.elapsed();
    assert_eq!(up.output().matches("pipeline │ restarting").count(), 1, "{}", up.output());
    eprintln!("with 200 idle connections: the killed pipeline was back in {back:?}");
}

#[test]
fn status_says_slow_when_the_clock_is_slowed_and_frozen_when_the_walk_is() {
    // A process per stage: the footstep's runs the clock.
    let endpoint = free_endpoint();
    let up = up("deploy/compose.per-stage.toml", &endpoint);
    let _holder = hold_walk(&endpoint);
    up.wait_for("step 1 landed", Duration::from_secs(30));
    // The table from a session opened beforehand (its queries go out at once).
    let watcher = session(&endpoint, auth::OBSERVER);
    let rt = tokio::runtime::Runtime::new().unwrap();
    let table = |window: Duration| {
        let all = rt.block_on(wpg::introspect::gather(&watcher, Some(ROBOT), window)).unwrap();
        wpg::introspect::format_status(&all)
    };
    // Healthy first (asked again while a loaded machine holds the clock below 90 Hz).
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let t = table(Duration::from_millis(1200));
        if row(&t, "clock").ends_with(" ok") {
            break;
        }
        assert!(Instant::now() < deadline, "the clock not healthy for 30 s:\n{t}");
    }
    let pid = |process: &str| nix::unistd::Pid::from_raw(service_pid(&up, process).expect("pid"));
    let (footstep, wbik) = (pid("footstep"), pid("wbik"));
    use nix::sys::signal::{Signal, kill};

    // The clock's process stopped 40 ms of every 100 (SIGSTOP, SIGCONT) for 4 s: it issues
    // its ticks late, the ones missed are not caught up with: the rate drops.
    let cycling = std::thread::spawn(move || {
        let until = Instant::now() + Duration::from_secs(4);
        while Instant::now() < until {
            kill(footstep, Signal::SIGSTOP).unwrap();
            std::thread::sleep(Duration::from_millis(40));
            kill(footstep, Signal::SIGCONT).unwrap();
            std::thread::sleep(Duration::from_millis(60));
        }
    });
    std::thread::sleep(Duration::from_millis(1500));
    let slow = table(Duration::from_millis(1200));
    cycling.join().unwrap();
    eprintln!("stopped 40 ms of every 100:\n{slow}");
    let clock = row(&slow, "clock");
    let rate: f64 = clock.split_whitespace().nth(2).unwrap().parse().unwrap();
    assert!(clock.contains("SLOW: ") && rate < 0.9 * RATE_HZ, "{slow}");
    assert!(!slow.contains("FROZEN"), "{slow}");

    // The IK's process stopped mid-walk: the clock's ticks go unanswered, it holds the walk
    // and sends them again every 200 ms, reporting meanwhile; asked within the link lease
    // (2 s), before the stopped process's session expires.
    std::thread::sleep(Duration::from_secs(2));
    kill(wbik, Signal::SIGSTOP).unwrap();
    let frozen = table(Duration::from_millis(1200));
    kill(wbik, Signal::SIGCONT).unwrap();
    eprintln!("the IK stopped:\n{frozen}");
    for service in ["clock", "footstep", "sync", "lateral"] {
        assert!(row(&frozen, service).contains("FROZEN: walking, no new tick for "), "{frozen}");
    }
    assert!(row(&frozen, "wbik").contains("STALLED"), "{frozen}");
    watcher.close().wait().unwrap();
}
