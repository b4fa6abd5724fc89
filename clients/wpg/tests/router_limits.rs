//! The connection limits `wpg up` gives its router, against Zenoh's defaults, on a router in
//! this process: sockets that connect and never speak lock every new session out with the
//! defaults, not with the limits.

use std::io::Read;
use std::net::TcpStream;
use std::time::{Duration, Instant};

use zenoh::Wait;

/// More sockets than Zenoh's default 100 connections in their handshake at once.
const IDLE: usize = 150;

/// A router on a free loopback port (with `limits`, the launcher's); its endpoint.
fn router(limits: bool) -> (zenoh::Session, String) {
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"router\"").unwrap();
    c.insert_json5("listen/endpoints", &format!("[\"{endpoint}\"]")).unwrap();
    c.insert_json5("scouting/multicast/enabled", "false").unwrap();
    if limits {
        for (key, value) in wpg::launcher::connection_limits(512) {
            c.insert_json5(key, &value.to_string()).unwrap();
        }
    }
    (zenoh::open(c).wait().unwrap(), endpoint)
}

/// `IDLE` sockets that never speak, then a client session: whether it opened, and when.
fn past_idle_sockets(
    endpoint: &str,
) -> (Vec<TcpStream>, Instant, zenoh::Result<zenoh::Session>, Duration) {
    let address = endpoint.trim_start_matches("tcp/");
    let opened = Instant::now();
    let idle = (0..IDLE).map(|_| TcpStream::connect(address).unwrap()).collect();
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"client\"").unwrap();
    c.insert_json5("connect/endpoints", &format!("[\"{endpoint}\"]")).unwrap();
    c.insert_json5("scouting/multicast/enabled", "false").unwrap();
    let started = Instant::now();
    let session = zenoh::open(c).wait();
    (idle, opened, session, started.elapsed())
}

#[test]
fn idle_sockets_lock_sessions_out_with_zenohs_defaults_not_with_the_launchers_limits() {
    let (_router, endpoint) = router(false);
    let (_idle, _, session, took) = past_idle_sockets(&endpoint);
    eprintln!(
        "Zenoh's defaults, {IDLE} idle sockets: the session {:?} after {took:?}",
        session.is_ok()
    );
    assert!(session.is_err(), "a session got in past {IDLE} idle sockets with the defaults");

    let (_router, endpoint) = router(true);
    let (mut idle, opened, session, took) = past_idle_sockets(&endpoint);
    eprintln!(
        "the launcher's limits, {IDLE} idle sockets: the session {:?} after {took:?}",
        session.is_ok()
    );
    assert!(session.is_ok() && took < Duration::from_secs(5), "{took:?}");
    // Each closed by the router once its accept timeout (1 s) is over.
    for (i, s) in idle.iter_mut().enumerate() {
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        assert_eq!(s.read(&mut [0u8; 64]).unwrap(), 0, "idle socket {i}");
    }
    let closed = opened.elapsed();
    eprintln!("all closed {closed:?} after opening");
    let timeout = Duration::from_millis(wpg::launcher::ACCEPT_TIMEOUT_MS);
    assert!(closed >= timeout && closed < timeout + Duration::from_secs(4), "{closed:?}");
    session.unwrap().close().wait().unwrap();
}
