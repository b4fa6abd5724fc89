//! `wpg status` (which services are alive, their tick rates, continuity and latency) and
//! `wpg echo KEYEXPR` (decoded messages as JSON lines, like `ros2 topic echo`).

use std::collections::{BTreeMap, BTreeSet};
use std::time::Duration;

use anyhow::{Result, anyhow};
use wpg_common::keys::{self, Service};
use wpg_common::msgs::ServiceStatus;
use wpg_common::wire;

/// What `wpg status` gathered for one robot.
#[derive(Debug, Default)]
pub struct RobotStatus {
    pub alive: BTreeSet<Service>,
    pub reports: BTreeMap<String, ServiceStatus>,
}

/// Listen for `window` and gather liveliness and health reports, per robot.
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
    Ok(out)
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
        // The pipeline always; the simulated robot (or a robot driver) when it is there.
        let sim = (st.alive.contains(&Service::Sim)
            || st.reports.contains_key(Service::Sim.name()))
        .then_some(Service::Sim);
        for service in Service::PIPELINE.into_iter().chain(sim) {
            let alive = if st.alive.contains(&service) { "yes" } else { "NO" };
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
                    r.degraded.as_deref().unwrap_or("ok")
                )),
                // Alive but silent: a process stopped or starved (every service reports
                // about once a second); its session expires after the link lease.
                None if st.alive.contains(&service) => s.push_str(&format!(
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
