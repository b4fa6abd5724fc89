//! `wpg status` (which services are alive, their tick rates, continuity and latency) and
//! `wpg echo KEYEXPR` (decoded messages as JSON lines, like `ros2 topic echo`).

use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Result, anyhow};
use wpg_common::keys::{self, Service};
use wpg_common::msgs::{GaitState, ServiceStatus, WalkState};
use wpg_common::wire;

/// A tick rate below this share of the clock's configured rate is shown as SLOW.
pub const SLOW_SHARE: f64 = 0.9;
/// A walk under way with no new tick for this long is shown as FROZEN \[s\].
pub const FROZEN_AFTER: Duration = Duration::from_secs(1);

/// What `wpg status` gathered for one robot.
#[derive(Debug, Default)]
pub struct RobotStatus {
    pub alive: BTreeSet<Service>,
    pub reports: BTreeMap<String, ServiceStatus>,
    /// The newest gait state's tick and walking state, of the router's cache's last one and
    /// those published while listening.
    pub gait: Option<(u64, WalkState)>,
    /// How long no gait state of a new tick had come when the gathering ended \[s\]: since
    /// the last one newer than every one before (the cache's included), or since listening
    /// began.
    pub since_new_tick: Duration,
}

impl RobotStatus {
    /// A walk is under way and no new tick came for [`FROZEN_AFTER`] or more.
    pub fn frozen(&self) -> bool {
        let walking = self.gait.is_some_and(|(_, state)| state != WalkState::Idle);
        walking && self.since_new_tick >= FROZEN_AFTER
    }
}

/// A gait state seen: its robot, tick and walking state.
type Gait = (String, u64, WalkState);

/// The newest tick and walking state per robot, and when a new tick last came (`None`: no
/// tick newer than the cache's came while listening): from the cache's last gait states
/// (`cached`), then those that came while listening, in the order they came (`live`). A
/// tick counts as new when it is newer than every one before it, so a re-sent tick does not.
fn newest_gaits(
    cached: impl IntoIterator<Item = Gait>,
    live: impl IntoIterator<Item = (Gait, Instant)>,
) -> BTreeMap<String, ((u64, WalkState), Option<Instant>)> {
    let mut seen: BTreeMap<String, ((u64, WalkState), Option<Instant>)> = BTreeMap::new();
    let all =
        cached.into_iter().map(|g| (g, None)).chain(live.into_iter().map(|(g, at)| (g, Some(at))));
    for ((robot, tick, state), at) in all {
        match seen.get_mut(&robot) {
            Some((newest, _)) if tick <= newest.0 => {}
            Some(entry) => *entry = ((tick, state), at),
            None => {
                seen.insert(robot, ((tick, state), at));
            }
        }
    }
    seen
}

fn gait_of(g: GaitState) -> Gait {
    (g.header.robot, g.header.tick, g.sagittal.state)
}

/// Listen for `window` and gather liveliness, health reports and the walking state, per
/// robot.
pub async fn gather(
    session: &zenoh::Session,
    robot: Option<&str>,
    window: Duration,
) -> Result<BTreeMap<String, RobotStatus>> {
    let pattern = robot.unwrap_or("*");
    let status_sub = session
        .declare_subscriber(format!("{}/{pattern}/*/status", keys::ROOT))
        .await
        .map_err(|e| anyhow!("subscribing to status: {e}"))?;
    // Gait states as they come (their arrival times), then the cache's last one: the tick
    // the walk had before listening began.
    let gait_key = keys::GAIT_STATE.key(pattern);
    let live: Arc<Mutex<Vec<(Gait, Instant)>>> = Arc::default();
    let l2 = live.clone();
    let gait_sub = session
        .declare_subscriber(gait_key.clone())
        .callback(move |sample| {
            if let Ok(g) = wire::decode::<GaitState>(&sample.payload().to_bytes()) {
                l2.lock().unwrap_or_else(|p| p.into_inner()).push((gait_of(g), Instant::now()));
            }
        })
        .await
        .map_err(|e| anyhow!("subscribing to {gait_key}: {e}"))?;
    let listening = Instant::now();
    let replies = session
        .get(gait_key.clone())
        .timeout(Duration::from_millis(500))
        .await
        .map_err(|e| anyhow!("querying the last value of {gait_key}: {e}"))?;
    let mut out: BTreeMap<String, RobotStatus> = BTreeMap::new();
    let alive = wpg_node::alive_keys(
        session,
        &format!("{}/{pattern}/alive/*", keys::ROOT),
        Duration::from_millis(500),
    )
    .await?;
    for key in &alive {
        if let (Some(robot), Some(service)) =
            (key.split('/').nth(1), keys::service_of_alive_key(key))
        {
            out.entry(robot.to_owned()).or_default().alive.insert(service);
        }
    }
    let deadline = tokio::time::Instant::now() + window;
    while let Ok(Ok(sample)) = tokio::time::timeout_at(deadline, status_sub.recv_async()).await {
        if let Ok(s) = wire::decode::<ServiceStatus>(&sample.payload().to_bytes()) {
            out.entry(s.header.robot.clone()).or_default().reports.insert(s.service.clone(), s);
        }
    }
    // The cache's answer (its query times out after 500 ms: in by now, unless the window
    // was shorter).
    let mut cached = Vec::new();
    while let Ok(Some(reply)) = replies.try_recv() {
        if let Ok(Ok(g)) =
            reply.result().map(|s| wire::decode::<GaitState>(&s.payload().to_bytes()))
        {
            cached.push(gait_of(g));
        }
    }
    drop(gait_sub);
    let end = Instant::now();
    let live = std::mem::take(&mut *live.lock().unwrap_or_else(|p| p.into_inner()));
    for (robot, (gait, new_at)) in newest_gaits(cached, live) {
        let st = out.entry(robot).or_default();
        st.gait = Some(gait);
        st.since_new_tick = end.duration_since(new_at.unwrap_or(listening));
    }
    Ok(out)
}

/// The clock's configured rate \[Hz\], from a report's header (its time is its tick number
/// times the period); `None` before the first tick.
fn configured_rate(r: &ServiceStatus) -> Option<f64> {
    (r.header.tick > 0 && r.header.t > 0.0).then(|| r.header.tick as f64 / r.header.t)
}

/// The health column of a pipeline row (`ticked`: of the clock or a stage, whose rate is
/// the clock's) or of another service: FROZEN, SLOW, then why it is degraded, or ok.
fn health(r: &ServiceStatus, st: &RobotStatus, ticked: bool) -> String {
    let mut verdict = Vec::new();
    if ticked && st.frozen() {
        verdict.push(format!(
            "FROZEN: walking, no new tick for {:.1} s",
            st.since_new_tick.as_secs_f64()
        ));
    } else if let Some(rate) = configured_rate(r).filter(|_| ticked)
        && r.rate_hz < SLOW_SHARE * rate
    {
        verdict.push(format!(
            "SLOW: {:.1} Hz, below {:.0} % of the clock's {rate:.0} Hz",
            r.rate_hz,
            SLOW_SHARE * 100.0
        ));
    }
    verdict.extend(r.degraded.clone());
    if verdict.is_empty() { "ok".to_owned() } else { verdict.join("; ") }
}

/// The table `wpg status` prints.
pub fn format_status(all: &BTreeMap<String, RobotStatus>) -> String {
    if all.is_empty() {
        return "no hybrid-wpg service is alive on this network (start one with `wpg up`)\n".into();
    }
    let mut s = String::new();
    for (robot, st) in all {
        s.push_str(&format!("robot {robot}\n"));
        s.push_str(&format!(
            "  {:<9} {:<6} {:>8} {:>9} {:>6} {:>6} {:>6} {:>6} {:>9} {:>9}  {}\n",
            "service",
            "alive",
            "rate Hz",
            "last tick",
            "lost",
            "dup",
            "reord",
            "late",
            "p50 µs",
            "p99 µs",
            "health"
        ));
        // The clock (the tick scheduler, in the footstep's process, alive with it), the
        // pipeline always; the simulated robot (or a robot driver) when it is there.
        let sim = (st.alive.contains(&Service::Sim)
            || st.reports.contains_key(Service::Sim.name()))
        .then_some(Service::Sim);
        let ticked = [Service::Clock].into_iter().chain(Service::PIPELINE).map(|s| (s, true));
        for (service, ticked) in ticked.chain(sim.map(|s| (s, false))) {
            let token = if service == Service::Clock { Service::Footstep } else { service };
            let is_alive = st.alive.contains(&token);
            let alive = if is_alive { "yes" } else { "NO" };
            match st.reports.get(service.name()) {
                Some(r) => s.push_str(&format!(
                    "  {:<9} {:<6} {:>8.1} {:>9} {:>6} {:>6} {:>6} {:>6} {:>9.0} {:>9.0}  {}\n",
                    service.name(),
                    alive,
                    r.rate_hz,
                    r.last_tick,
                    r.lost,
                    r.duplicated,
                    r.reordered,
                    r.late,
                    r.latency_p50_us,
                    r.latency_p99_us,
                    health(r, st, ticked)
                )),
                // Alive but silent: a process stopped or starved (every service reports
                // about once a second); its session expires after the link lease.
                None if is_alive => s.push_str(&format!(
                    "  {:<9} {:<6} {:>8}  STALLED: alive but no health report in the window\n",
                    service.name(),
                    alive,
                    "-"
                )),
                None => s.push_str(&format!(
                    "  {:<9} {:<6} {:>8}  (no health report)\n",
                    service.name(),
                    alive,
                    "-"
                )),
            }
        }
    }
    s
}

/// Print every message on `key_expr` as a JSON line `{"key": ..., "type": ..., "value": ...}`
/// (or `{"key": ..., "error": ...}` for bytes that do not decode); stop after `count`.
pub async fn echo(session: &zenoh::Session, key_expr: &str, count: Option<u64>) -> Result<()> {
    let sub = session
        .declare_subscriber(key_expr.to_owned())
        .await
        .map_err(|e| anyhow!("subscribing to {key_expr}: {e}"))?;
    let mut n = 0u64;
    let shutdown = wpg_node::shutdown_signal();
    tokio::pin!(shutdown);
    while count.is_none_or(|c| n < c) {
        let sample = tokio::select! {
            s = sub.recv_async() => s.map_err(|e| anyhow!("{e}"))?,
            _ = &mut shutdown => break,
        };
        let key = sample.key_expr().as_str().to_owned();
        let line = match wire::decode_any(&sample.payload().to_bytes()) {
            Ok(msg) => {
                let mut v = serde_json::to_value(&msg)?;
                v.as_object_mut().map(|o| o.insert("key".into(), key.into()));
                v.to_string()
            }
            Err(e) => serde_json::json!({ "key": key, "error": e.to_string() }).to_string(),
        };
        writeln!(crate::stdout::Out, "{line}")?;
        n += 1;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use wpg_common::msgs::Header;

    /// The report of `service` at `rate_hz`, on tick 5000 of a clock of period `dt`.
    fn report(service: Service, rate_hz: f64, dt: f64, degraded: Option<&str>) -> ServiceStatus {
        ServiceStatus {
            header: Header::new("r", 5000, dt, 0),
            service: service.name().to_owned(),
            rate_hz,
            last_tick: 5000,
            lost: 0,
            duplicated: 0,
            reordered: 0,
            late: 0,
            latency_p50_us: 100.0,
            latency_p99_us: 200.0,
            degraded: degraded.map(str::to_owned),
        }
    }

    /// Every pipeline service and the simulator alive, all at `rate_hz`.
    fn robot(
        rate_hz: f64,
        dt: f64,
        gait: Option<(u64, WalkState)>,
        quiet: Duration,
    ) -> RobotStatus {
        let services = [Service::Clock, Service::Sim].into_iter().chain(Service::PIPELINE);
        RobotStatus {
            alive: Service::PIPELINE.into_iter().chain([Service::Sim]).collect(),
            reports: services
                .map(|s| (s.name().to_owned(), report(s, rate_hz, dt, None)))
                .collect(),
            gait,
            since_new_tick: quiet,
        }
    }

    /// The health column of `service`'s row.
    fn health_of(st: RobotStatus, service: Service) -> String {
        let table = format_status(&BTreeMap::from([("r".to_owned(), st)]));
        let row = table.lines().find(|l| l.split_whitespace().next() == Some(service.name()));
        let row = row.unwrap_or_else(|| panic!("no {service:?} row:\n{table}"));
        row.split("  ").filter(|c| !c.is_empty()).last().unwrap().trim().to_owned()
    }

    const WALKING: Option<(u64, WalkState)> = Some((5000, WalkState::Walking));

    #[test]
    fn slow_is_below_90_percent_of_the_configured_rate() {
        let quiet = Duration::from_millis(10);
        // 100 Hz configured (dt 10 ms): 90.0 Hz is ok, 89.9 Hz is slow.
        assert_eq!(health_of(robot(90.0, 0.01, WALKING, quiet), Service::Clock), "ok");
        assert_eq!(
            health_of(robot(89.9, 0.01, WALKING, quiet), Service::Clock),
            "SLOW: 89.9 Hz, below 90 % of the clock's 100 Hz"
        );
        // 1 kHz configured: 950 Hz is ok, 899 Hz is slow.
        assert_eq!(health_of(robot(950.0, 0.001, None, quiet), Service::Wbik), "ok");
        assert_eq!(
            health_of(robot(899.0, 0.001, None, quiet), Service::Lateral),
            "SLOW: 899.0 Hz, below 90 % of the clock's 1000 Hz"
        );
        // The simulator's rate is its own, not the clock's.
        assert_eq!(health_of(robot(10.0, 0.01, None, quiet), Service::Sim), "ok");
        // Before the first tick there is no configured rate to compare with.
        let mut st = robot(0.0, 0.01, None, quiet);
        st.reports.get_mut("clock").unwrap().header = Header::new("r", 0, 0.01, 0);
        assert_eq!(health_of(st, Service::Clock), "ok");
    }

    #[test]
    fn frozen_is_a_walk_with_no_new_tick_for_a_second() {
        let second = Duration::from_secs(1);
        let just_under = Duration::from_millis(990);
        assert_eq!(
            health_of(robot(0.0, 0.01, WALKING, Duration::from_millis(1234)), Service::Sync),
            "FROZEN: walking, no new tick for 1.2 s"
        );
        assert!(robot(0.0, 0.01, WALKING, second).frozen());
        assert!(!robot(0.0, 0.01, WALKING, just_under).frozen());
        // Not frozen yet: SLOW at 0 Hz instead.
        assert_eq!(
            health_of(robot(0.0, 0.01, WALKING, just_under), Service::Footstep),
            "SLOW: 0.0 Hz, below 90 % of the clock's 100 Hz"
        );
        // Standing still is no frozen walk; every walking state but Idle is.
        let idle = Some((5000, WalkState::Idle));
        assert!(!robot(0.0, 0.01, idle, Duration::from_secs(60)).frozen());
        assert!(!robot(0.0, 0.01, None, Duration::from_secs(60)).frozen());
        for state in [WalkState::Starting, WalkState::Stopping] {
            assert!(robot(0.0, 0.01, Some((5000, state)), second).frozen(), "{state:?}");
        }
        // The simulator's row does not say so; a degraded reason follows.
        let mut st = robot(0.0, 0.01, WALKING, Duration::from_secs(3));
        assert_eq!(
            health_of(robot(0.0, 0.01, WALKING, Duration::from_secs(3)), Service::Sim),
            "ok"
        );
        st.reports.get_mut("wbik").unwrap().degraded = Some("peer lost".into());
        assert_eq!(
            health_of(st, Service::Wbik),
            "FROZEN: walking, no new tick for 3.0 s; peer lost"
        );
    }

    #[test]
    fn the_clock_is_alive_with_the_footstep_service() {
        let mut st = robot(100.0, 0.01, None, Duration::ZERO);
        st.reports.remove("clock");
        let table = format_status(&BTreeMap::from([("r".to_owned(), st)]));
        assert!(table.contains("  clock     yes           -  STALLED"), "{table}");
        let mut st = robot(100.0, 0.01, None, Duration::ZERO);
        st.alive.remove(&Service::Footstep);
        let table = format_status(&BTreeMap::from([("r".to_owned(), st)]));
        let clock = table.lines().find(|l| l.trim_start().starts_with("clock")).unwrap();
        assert!(clock.contains(" NO "), "{table}");
    }

    #[test]
    fn a_new_tick_is_newer_than_every_one_before_the_cache_s_included() {
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let g = |tick: u64| ("r".to_owned(), tick, WalkState::Walking);
        // A held walk: the cache has tick 500, its re-sends are no new tick.
        let seen = newest_gaits([g(500)], [(g(500), at(0)), (g(500), at(200))]);
        assert_eq!(seen["r"], ((500, WalkState::Walking), None));
        // A walk going on: the newest tick and when it came; an older one late is not new.
        let seen = newest_gaits([g(500)], [(g(501), at(10)), (g(502), at(20)), (g(501), at(30))]);
        assert_eq!(seen["r"], ((502, WalkState::Walking), Some(at(20))));
        // No cache: the first one that came is new.
        let seen = newest_gaits([], [(g(7), at(5)), (g(7), at(205))]);
        assert_eq!(seen["r"], ((7, WalkState::Walking), Some(at(5))));
        // The walking state is the newest tick's.
        let stopped = ("r".to_owned(), 503, WalkState::Idle);
        let seen = newest_gaits([g(500)], [(stopped, at(40)), (g(501), at(50))]);
        assert_eq!(seen["r"], ((503, WalkState::Idle), Some(at(40))));
    }
}
