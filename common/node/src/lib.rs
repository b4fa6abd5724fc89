//! The Zenoh runtime every hybrid-wpg process shares: opening a session from the same
//! endpoint options everywhere, typed publishers/subscribers over the one wire codec,
//! liveliness tokens and peer watching, the last-value cache that lets a restarted service
//! resume, and the periodic health report.
//!
//! The gait and IK algorithms never see this crate: they are stages
//! (`wpg_common::stage::Stage`) that [`runtime`] hosts, with the tick [`scheduler`], in the
//! processes `wpg-stages` runs.

pub mod auth;
pub mod runtime;
pub mod scheduler;
pub mod tick_gate;

use std::collections::BTreeSet;
use std::marker::PhantomData;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, anyhow};
use tokio::sync::watch;
use wpg_common::keys::{self, Service};
use wpg_common::msgs::{Header, ServiceStatus};
use wpg_common::seq::{Continuity, SequenceMonitor};
use wpg_common::wire::{self, Message, WireError};
use zenoh::bytes::Encoding;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::{Sample, SampleKind};
use zenoh::{Session, Wait};

pub use zenoh;

/// Zenoh connection options, the same flags on every binary.
#[derive(Clone, Debug, Default, clap::Args)]
pub struct NodeArgs {
    /// Zenoh configuration file (JSON5); the flags below override it, and so do the settings
    /// the deadman and the access control rely on (client mode, multicast scouting off, the
    /// 2 s link lease), with a log line for each the file sets otherwise.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// User to authenticate as (default: the program's own; see `wpg_node::auth`). The
    /// password is read from the credentials file `wpg up` creates.
    #[arg(long, value_name = "NAME")]
    pub user: Option<String>,
    /// Endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable).
    #[arg(long = "connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Endpoint to listen on (repeatable).
    #[arg(long = "listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
}

/// The link lease every session announces \[ms\] (Zenoh's `transport/link/tx/lease`, default
/// 10 s): a peer that stops answering (network loss, a frozen process) is dropped after it,
/// with its liveliness tokens; a process that exits or crashes is dropped at once. The
/// deadman does not wait for it: a holder's heartbeats stop with it ([`LEASE_BEAT_MS`]).
pub const LINK_LEASE_MS: u64 = 2000;

/// How often a holder of the walk puts its heartbeat \[ms\] ([`hold_walk`]): the footstep
/// service counts a holder only while its last heartbeat is younger than the deadman's
/// timeout (`runtime::DEADMAN_TIMEOUT_MS`, at least two periods).
pub const LEASE_BEAT_MS: u64 = 100;

/// The settings of every session that the deadman and the access control rely on, forced
/// whatever a configuration file says: (key, JSON value, why).
fn forced() -> [(&'static str, String, &'static str); 3] {
    [
        ("mode", "\"client\"".into(), "every session is a client of the router"),
        ("scouting/multicast/enabled", "false".into(), "sessions meet only through the router"),
        (
            "transport/link/tx/lease",
            LINK_LEASE_MS.to_string(),
            "a lost session and its lease on the walk go within the link lease",
        ),
    ]
}

/// Default router endpoint of `wpg up`.
pub const DEFAULT_ROUTER: &str = "tcp/127.0.0.1:7447";

impl NodeArgs {
    /// A client of the router at `endpoint` (the user is [`NodeArgs::open`]'s).
    pub fn client_of(endpoint: &str) -> Self {
        NodeArgs { connect: vec![endpoint.to_owned()], ..Default::default() }
    }

    /// The session configuration these options describe, authenticated as `--user` or else
    /// as `default_user`. The session is a client of the router whatever the configuration
    /// file says: it listens nowhere, and everything it sends passes the router's access
    /// control.
    pub fn config(&self, default_user: &str) -> Result<zenoh::Config> {
        let mut config = match &self.zenoh_config {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| anyhow!("zenoh config {}: {e}", path.display()))?,
            None => zenoh::Config::default(),
        };
        let set = |config: &mut zenoh::Config, key: &str, value: String| {
            config
                .insert_json5(key, &value)
                .map_err(|e| anyhow!("zenoh config {key} = {value}: {e}"))
        };
        if let Some(path) = &self.zenoh_config {
            for line in overridden(&config) {
                eprintln!("zenoh config {}: {line}", path.display());
            }
        }
        for (key, value, _) in forced() {
            set(&mut config, key, value)?;
        }
        let connect = if self.connect.is_empty() && self.zenoh_config.is_none() {
            vec![DEFAULT_ROUTER.to_owned()]
        } else {
            self.connect.clone()
        };
        if !connect.is_empty() {
            set(&mut config, "connect/endpoints", serde_json::to_string(&connect)?)?;
        }
        if !self.listen.is_empty() {
            set(&mut config, "listen/endpoints", serde_json::to_string(&self.listen)?)?;
        }
        if self.connect.iter().chain(&self.listen).any(|e| auth::is_tls(e)) {
            auth::tls(&mut config, false)?;
        }
        auth::authenticate(&mut config, self.user.as_deref().unwrap_or(default_user))?;
        Ok(config)
    }

    /// Open a session with these options (as `--user`, else `default_user`).
    pub async fn open(&self, default_user: &str) -> Result<Session> {
        let config = self.config(default_user)?;
        let user = self.user.as_deref().unwrap_or(default_user);
        zenoh::open(config).await.map_err(|e| anyhow!("opening the zenoh session as {user:?}: {e}"))
    }
}

/// What a configuration file sets otherwise than [`forced`] (and than Zenoh's default, which
/// a file that does not name the setting leaves): one line each, saying what is used instead.
fn overridden(file: &zenoh::Config) -> Vec<String> {
    let default = zenoh::Config::default();
    forced()
        .into_iter()
        .filter_map(|(key, value, why)| {
            let ours: serde_json::Value = serde_json::from_str(&value).ok()?;
            let theirs: serde_json::Value = serde_json::from_str(&file.get_json(key).ok()?).ok()?;
            let unset = default.get_json(key).ok().and_then(|d| serde_json::from_str(&d).ok());
            (theirs != ours && Some(&theirs) != unset.as_ref())
                .then(|| format!("{key} = {theirs} overridden: {value} ({why})"))
        })
        .collect()
}

/// Wall-clock time \[ns since the UNIX epoch\].
pub fn now_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

/// A publisher of one message type, reusing its encode buffer.
pub struct Pub<M: Message> {
    publisher: Publisher<'static>,
    buf: Vec<u8>,
    _m: PhantomData<M>,
}

impl<M: Message> Pub<M> {
    /// Declare a publisher on `key`. Per-tick data uses blocking congestion control (the drop
    /// default loses messages under load) and express delivery (no batching delay).
    pub async fn declare(session: &Session, key: String) -> Result<Self> {
        Self::declare_batched(session, key, false).await
    }

    /// Like [`Pub::declare`]; with `batched`, a message waits in Zenoh's transmission batch
    /// for the next express one (or the batching time limit) instead of waking the transmit
    /// task on its own: how a stage publishes an output that a stage of the same process
    /// already took, so a tick of co-located stages costs one wake-up, not one per stage.
    pub async fn declare_batched(session: &Session, key: String, batched: bool) -> Result<Self> {
        let publisher = session
            .declare_publisher(key.clone())
            .encoding(Encoding::from(wire::encoding::<M>()))
            .congestion_control(CongestionControl::Block)
            .priority(Priority::RealTime)
            .express(!batched)
            .await
            .map_err(|e| anyhow!("declaring a publisher on {key}: {e}"))?;
        Ok(Pub { publisher, buf: Vec::with_capacity(1024), _m: PhantomData })
    }

    /// Encode and send `msg`. Synchronous (zenoh's `wait`): usable from a subscriber callback,
    /// which is where the services do their per-tick work.
    pub fn put(&mut self, msg: &M) -> Result<()> {
        wire::encode_into(msg, &mut self.buf);
        self.publisher
            .put(self.buf.as_slice())
            .wait()
            .map_err(|e| anyhow!("publishing {} on {}: {e}", M::NAME, self.publisher.key_expr()))
    }
}

/// A subscriber of one message type; received samples queue in a FIFO.
pub struct Sub<M: Message> {
    subscriber: Subscriber<zenoh::handlers::FifoChannelHandler<Sample>>,
    _m: PhantomData<M>,
}

impl<M: Message> Sub<M> {
    pub async fn declare(session: &Session, key: String) -> Result<Self> {
        let subscriber = session
            .declare_subscriber(key.clone())
            .with(zenoh::handlers::FifoChannel::new(4096))
            .await
            .map_err(|e| anyhow!("declaring a subscriber on {key}: {e}"))?;
        Ok(Sub { subscriber, _m: PhantomData })
    }

    /// Next message; `Err(WireError)` for bytes that do not decode (the caller reports them
    /// and goes on). `None` when the session closed.
    pub async fn recv(&self) -> Option<Result<M, WireError>> {
        let sample = self.subscriber.recv_async().await.ok()?;
        Some(wire::decode::<M>(&sample.payload().to_bytes()))
    }

    /// A message already queued, without waiting.
    pub fn try_recv(&self) -> Option<Result<M, WireError>> {
        let sample = self.subscriber.try_recv().ok()??;
        Some(wire::decode::<M>(&sample.payload().to_bytes()))
    }
}

/// Announce `service` of `robot` with a liveliness token (held until dropped).
pub async fn announce(session: &Session, robot: &str, service: Service) -> Result<LivelinessToken> {
    let key = keys::alive(robot, service);
    session
        .liveliness()
        .declare_token(key.clone())
        .await
        .map_err(|e| anyhow!("declaring liveliness token {key}: {e}"))
}

/// A hold on `robot`'s walk (the deadman's lease), from [`hold_walk`] until dropped: a
/// liveliness token under `keys::lease`, named by the session's id, and a heartbeat on the
/// same key every [`LEASE_BEAT_MS`], put by a thread of its own (whatever the caller's
/// runtime does). The footstep service counts the holder only while both are alive.
pub struct WalkLease {
    /// Dropped to stop the heartbeat thread (it wakes at once).
    stop: Option<std::sync::mpsc::Sender<()>>,
    beat: Option<std::thread::JoinHandle<()>>,
    _token: LivelinessToken,
}

impl Drop for WalkLease {
    fn drop(&mut self) {
        drop(self.stop.take());
        if let Some(beat) = self.beat.take() {
            let _ = beat.join();
        }
    }
}

/// Hold `robot`'s walk until the returned lease is dropped. The footstep service stops the
/// walk when the last holder goes (exit, crash, lost network: the router drops a dead
/// session's tokens) or when its heartbeats stop (a frozen process, whatever link lease its
/// session announced) for longer than the deadman's timeout. The heartbeat is an empty put
/// on the token's own key: the key says who beats, and only the operator may put it.
pub async fn hold_walk(session: &Session, robot: &str) -> Result<WalkLease> {
    let key = keys::lease(robot, &session.zid().to_string());
    let token = session
        .liveliness()
        .declare_token(key.clone())
        .await
        .map_err(|e| anyhow!("declaring the walk's lease {key}: {e}"))?;
    // The commands' lane (`Pub`): a command put after a heartbeat reaches the footstep
    // service after it. Dropped, not blocked, when congested: a late heartbeat is no use.
    let beats = session
        .declare_publisher(key.clone())
        .congestion_control(CongestionControl::Drop)
        .priority(Priority::RealTime)
        .express(true)
        .await
        .map_err(|e| anyhow!("declaring the walk's heartbeat {key}: {e}"))?;
    beats
        .put(zenoh::bytes::ZBytes::new())
        .await
        .map_err(|e| anyhow!("the walk's heartbeat {key}: {e}"))?;
    let (stop, stopped) = std::sync::mpsc::channel::<()>();
    let period = Duration::from_millis(LEASE_BEAT_MS);
    let beat = std::thread::Builder::new()
        .name("walk-lease".into())
        .spawn(move || {
            while let Err(std::sync::mpsc::RecvTimeoutError::Timeout) = stopped.recv_timeout(period)
            {
                // Fails only once the session is closed: nothing to hold any more.
                if let Err(e) = beats.put(zenoh::bytes::ZBytes::new()).wait() {
                    eprintln!("the walk's heartbeat {}: {e}; stopped", beats.key_expr());
                    break;
                }
            }
        })
        .map_err(|e| anyhow!("starting the walk's heartbeat thread: {e}"))?;
    Ok(WalkLease { stop: Some(stop), beat: Some(beat), _token: token })
}

/// The set of `robot`'s services currently alive, kept up to date from liveliness tokens.
pub struct PeerWatch {
    rx: watch::Receiver<BTreeSet<Service>>,
    _subscriber: Subscriber<()>,
}

impl PeerWatch {
    pub async fn start(session: &Session, robot: &str) -> Result<Self> {
        let (tx, rx) = watch::channel(BTreeSet::new());
        let tx = Arc::new(tx);
        let key = keys::alive_all(robot);
        let tx2 = tx.clone();
        let subscriber = session
            .liveliness()
            .declare_subscriber(key.clone())
            .history(true)
            .callback(move |sample: Sample| {
                if let Some(service) = keys::service_of_alive_key(sample.key_expr().as_str()) {
                    tx2.send_modify(|set| {
                        match sample.kind() {
                            SampleKind::Put => set.insert(service),
                            SampleKind::Delete => set.remove(&service),
                        };
                    });
                }
            })
            .await
            .map_err(|e| anyhow!("watching liveliness {key}: {e}"))?;
        Ok(PeerWatch { rx, _subscriber: subscriber })
    }

    /// Services alive now.
    pub fn alive(&self) -> BTreeSet<Service> {
        self.rx.borrow().clone()
    }

    /// Which of `needed` are missing.
    pub fn missing(&self, needed: &[Service]) -> Vec<Service> {
        let alive = self.rx.borrow();
        needed.iter().copied().filter(|s| !alive.contains(s)).collect()
    }

    /// Wait until the alive set changes.
    pub async fn changed(&mut self) {
        let _ = self.rx.changed().await;
    }
}

/// The keys of the liveliness tokens matching `key_expr`, kept up to date (history
/// included) while the subscriber lives.
pub async fn watch_tokens(
    session: &Session,
    key_expr: &str,
) -> Result<(Subscriber<()>, Arc<Mutex<BTreeSet<String>>>)> {
    let found = Arc::new(Mutex::new(BTreeSet::new()));
    let f2 = found.clone();
    let subscriber = session
        .liveliness()
        .declare_subscriber(key_expr.to_owned())
        .history(true)
        .callback(move |sample: Sample| {
            let mut set = f2.lock().unwrap_or_else(|p| p.into_inner());
            match sample.kind() {
                SampleKind::Put => set.insert(sample.key_expr().to_string()),
                SampleKind::Delete => set.remove(sample.key_expr().as_str()),
            };
        })
        .await
        .map_err(|e| anyhow!("watching liveliness {key_expr}: {e}"))?;
    Ok((subscriber, found))
}

/// Keys of the liveliness tokens matching `key_expr` alive now: a liveliness subscriber with
/// history, listened to for `window` (a liveliness `get` right after opening a session can
/// answer before the session has learned the network's declarations).
pub async fn alive_keys(
    session: &Session,
    key_expr: &str,
    window: Duration,
) -> Result<BTreeSet<String>> {
    let (subscriber, found) = watch_tokens(session, key_expr).await?;
    tokio::time::sleep(window).await;
    drop(subscriber);
    let set = found.lock().unwrap_or_else(|p| p.into_inner()).clone();
    Ok(set)
}

/// The last message published on a key, fetched from the launcher's last-value cache (or
/// any queryable answering on that key). `None` when nobody answers within `timeout`.
pub async fn last_value<M: Message>(
    session: &Session,
    key: &str,
    timeout: Duration,
) -> Result<Option<M>> {
    let replies = session
        .get(key)
        .timeout(timeout)
        .await
        .map_err(|e| anyhow!("querying the last value of {key}: {e}"))?;
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            let msg = wire::decode::<M>(&sample.payload().to_bytes())
                .with_context(|| format!("last value of {key}"))?;
            return Ok(Some(msg));
        }
    }
    Ok(None)
}

/// Most keys the last-value cache keeps (a robot has about 20): a flood of new keys fills no
/// memory.
pub const CACHE_KEYS: usize = 4096;

/// Prefix of the keys the last-value cache answers for.
pub fn cache_selector() -> String {
    format!("{}/**", keys::ROOT)
}

/// Keeps the last sample of every `wpg/**` key and answers queries with it, like a latched
/// topic: a restarted service asks it for its own last output to resume where it stopped.
/// The launcher's router process runs one.
pub struct LastValueCache {
    _subscriber: Subscriber<()>,
    _queryable: zenoh::query::Queryable<()>,
}

impl LastValueCache {
    pub async fn start(session: &Session) -> Result<Self> {
        type Store = Arc<Mutex<std::collections::HashMap<String, (Vec<u8>, Encoding)>>>;
        let store: Store = Arc::default();
        let s2 = store.clone();
        let full = std::sync::atomic::AtomicBool::new(false);
        let subscriber = session
            .declare_subscriber(cache_selector())
            .callback(move |sample: Sample| {
                let mut map = s2.lock().unwrap_or_else(|p| p.into_inner());
                let key = sample.key_expr().as_str();
                if map.len() >= CACHE_KEYS && !map.contains_key(key) {
                    if !full.swap(true, std::sync::atomic::Ordering::Relaxed) {
                        eprintln!("[cache] {CACHE_KEYS} keys cached: not caching {key} or more");
                    }
                    return;
                }
                map.insert(
                    key.to_owned(),
                    (sample.payload().to_bytes().into_owned(), sample.encoding().clone()),
                );
            })
            .await
            .map_err(|e| anyhow!("cache subscriber: {e}"))?;
        let s3 = store.clone();
        let queryable = session
            .declare_queryable(cache_selector())
            .callback(move |query| {
                let wanted = query.key_expr().clone();
                let hits: Vec<(String, Vec<u8>, Encoding)> = {
                    let map = s3.lock().unwrap_or_else(|p| p.into_inner());
                    map.iter()
                        .filter(|(k, _)| {
                            zenoh::key_expr::KeyExpr::try_from(k.as_str())
                                .is_ok_and(|k| wanted.intersects(&k))
                        })
                        .map(|(k, (v, e))| (k.clone(), v.clone(), e.clone()))
                        .collect()
                };
                tokio::spawn(async move {
                    for (k, v, e) in hits {
                        let _ = query.reply(k, v).encoding(e).await;
                    }
                });
            })
            .await
            .map_err(|e| anyhow!("cache queryable: {e}"))?;
        Ok(LastValueCache { _subscriber: subscriber, _queryable: queryable })
    }
}

/// Tick continuity and latency bookkeeping of one service, published about once per second
/// as a `ServiceStatus`.
pub struct Health {
    robot: String,
    service: Service,
    dt: f64,
    pub seq: SequenceMonitor,
    /// Ticks issued later than one period after their deadline.
    pub late: u64,
    latencies_us: Vec<f64>,
    period_start: Instant,
    /// New ticks (in order or after a gap) since `period_start`: re-sent and older ticks do
    /// not count, so a chain that only re-sends its unanswered ticks reports 0 Hz.
    period_ticks: u64,
    degraded: Option<String>,
    /// The log of input discontinuities and of degraded reasons, each held to a line a
    /// second for a run of the same message.
    input_log: LogLimit,
    degraded_log: LogLimit,
    publisher: Pub<ServiceStatus>,
}

/// How often one source of repeating log lines prints at most (a line, then the count of
/// those held back).
pub const LOG_PERIOD: Duration = Duration::from_secs(1);

/// One source of repeating log lines held to a line per [`LOG_PERIOD`].
#[derive(Debug, Default)]
pub struct Throttle {
    /// When the last line was printed.
    last: Option<Instant>,
    /// Lines held back since.
    held: u64,
}

impl Throttle {
    /// One more line at `now`: `Some(n)` when it is due, `n` the lines held back since the
    /// last one printed; `None` when it is held back.
    pub fn due(&mut self, now: Instant) -> Option<u64> {
        if self.last.is_some_and(|t| now.duration_since(t) < LOG_PERIOD) {
            self.held += 1;
            return None;
        }
        self.last = Some(now);
        Some(std::mem::take(&mut self.held))
    }
}

/// Holds repeating log messages to one line per [`LOG_PERIOD`] each: a stalled chain
/// re-sends its ticks every few hundred milliseconds, and each re-send would otherwise log a
/// line per stage, burying the first, telling one. Messages that differ other than in their
/// numbers are apart: a new one is printed at once.
#[derive(Default)]
struct LogLimit {
    /// The last few messages printed, without their digits, each with its throttle.
    recent: Vec<(String, Throttle)>,
}

impl LogLimit {
    /// Messages remembered.
    const KINDS: usize = 8;

    /// Print `line` on stderr unless one like it was printed less than a period ago.
    fn print(&mut self, line: &str) {
        if let Some(l) = self.admit(line, Instant::now()) {
            eprintln!("{l}");
        }
    }

    /// The line to print for `line` at `now`, if any (with the count of the ones like it
    /// held back since the last one printed).
    fn admit(&mut self, line: &str, now: Instant) -> Option<String> {
        let shape: String = line.chars().filter(|c| !c.is_ascii_digit()).collect();
        let i = match self.recent.iter().position(|(s, _)| *s == shape) {
            Some(i) => i,
            None => {
                if self.recent.len() == Self::KINDS {
                    self.recent.remove(0);
                }
                self.recent.push((shape, Throttle::default()));
                self.recent.len() - 1
            }
        };
        self.recent[i].1.due(now).map(|held| match held {
            0 => line.to_owned(),
            n => format!("{line} ({n} more like it held back)"),
        })
    }
}

impl Health {
    pub async fn new(session: &Session, robot: &str, service: Service, dt: f64) -> Result<Self> {
        Ok(Health {
            robot: robot.to_owned(),
            service,
            dt,
            seq: SequenceMonitor::default(),
            late: 0,
            latencies_us: Vec::with_capacity(2048),
            period_start: Instant::now(),
            period_ticks: 0,
            degraded: None,
            input_log: LogLimit::default(),
            degraded_log: LogLimit::default(),
            publisher: Pub::declare(session, keys::status(robot, service)).await?,
        })
    }

    /// Record an input tick; returns its continuity and logs a gap, duplicate or reordering.
    /// Only a new tick counts toward the reported rate.
    pub fn observe(&mut self, header: &Header) -> Continuity {
        let c = self.seq.observe(header.tick);
        match c {
            Continuity::InOrder => {}
            other => self
                .input_log
                .print(&format!("[{}] input tick {}: {other:?}", self.service, header.tick)),
        }
        if matches!(c, Continuity::InOrder | Continuity::Gap { .. }) {
            self.period_ticks += 1;
        }
        c
    }

    /// Record the latency of this tick's output, measured from the tick's origin stamp.
    pub fn output(&mut self, header: &Header) {
        if header.origin_ns != 0 {
            self.latency(now_ns().saturating_sub(header.origin_ns) as f64 / 1e3);
        }
    }

    /// Record one latency \[µs\] (kept up to the buffer's capacity per report period).
    pub fn latency(&mut self, us: f64) {
        if self.latencies_us.len() < self.latencies_us.capacity() {
            self.latencies_us.push(us);
        }
    }

    /// Set or clear the degraded reason (logged when it changes, a run of reasons that
    /// differ only in their numbers at most once a second).
    pub fn set_degraded(&mut self, reason: Option<String>) {
        if reason != self.degraded {
            match &reason {
                Some(r) => self.degraded_log.print(&format!("[{}] degraded: {r}", self.service)),
                None => {
                    eprintln!("[{}] healthy again", self.service);
                    self.degraded_log = LogLimit::default();
                }
            }
            self.degraded = reason;
        }
    }

    pub fn degraded(&self) -> Option<&str> {
        self.degraded.as_deref()
    }

    /// Publish the report if a second has passed since the last one.
    pub fn maybe_report(&mut self) -> Result<()> {
        let elapsed = self.period_start.elapsed();
        if elapsed < Duration::from_secs(1) {
            return Ok(());
        }
        let mut lat = std::mem::take(&mut self.latencies_us);
        lat.sort_by(f64::total_cmp);
        let pct = |p: f64| {
            if lat.is_empty() {
                f64::NAN
            } else {
                lat[((lat.len() - 1) as f64 * p).round() as usize]
            }
        };
        let last_tick = self.seq.last().unwrap_or(0);
        let status = ServiceStatus {
            header: Header::new(&self.robot, last_tick, self.dt, now_ns()),
            service: self.service.name().to_owned(),
            rate_hz: self.period_ticks as f64 / elapsed.as_secs_f64(),
            last_tick,
            lost: self.seq.lost,
            duplicated: self.seq.duplicated,
            reordered: self.seq.reordered,
            late: self.late,
            latency_p50_us: pct(0.5),
            latency_p99_us: pct(0.99),
            degraded: self.degraded.clone(),
        };
        lat.clear();
        self.latencies_us = lat;
        self.period_start = Instant::now();
        self.period_ticks = 0;
        self.publisher.put(&status)
    }
}

/// Wait for Ctrl-C or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term =
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(s) => s,
                Err(_) => {
                    let _ = ctrl_c.await;
                    return;
                }
            };
        tokio::select! {
            _ = ctrl_c => {},
            _ = term.recv() => {},
        }
    }
    #[cfg(not(unix))]
    {
        let _ = ctrl_c.await;
    }
}

/// The robot config a service runs with when given none.
pub const DEFAULT_ROBOT: &str = "config/robots/humanoid28.toml";

/// Which configuration a service runs with: a scenario (its robot, gait and lateral files and
/// overrides), or the three files directly.
#[derive(Clone, Debug, clap::Args)]
pub struct StackArgs {
    /// Scenario file whose robot, gait and lateral settings to use.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["gait", "lateral"])]
    pub scenario: Option<PathBuf>,
    /// Robot config (config/robots/*.toml; default config/robots/humanoid28.toml); with
    /// --scenario, replaces the scenario's robot.
    #[arg(long, value_name = "FILE")]
    pub robot: Option<PathBuf>,
    /// Gait config.
    #[arg(long, value_name = "FILE", default_value = "config/gait.toml")]
    pub gait: PathBuf,
    /// Lateral preview-control config.
    #[arg(long, value_name = "FILE", default_value = "config/lateral.toml")]
    pub lateral: PathBuf,
}

impl StackArgs {
    pub fn load(&self) -> Result<wpg_common::config::Stack> {
        use wpg_common::config::{Scenario, Stack};
        match (&self.scenario, &self.robot) {
            (Some(path), robot) => {
                let mut scenario = Scenario::load(path)?;
                if let Some(robot) = robot {
                    scenario.swap_robot(robot)?;
                }
                Ok(scenario.stack)
            }
            (None, robot) => {
                let robot = robot.as_deref().unwrap_or(Path::new(DEFAULT_ROBOT));
                Ok(Stack::load(robot, &self.gait, &self.lateral)?)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_repeating_log_line_is_held_to_one_a_second_and_a_new_one_goes_at_once() {
        let mut log = LogLimit::default();
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        // A stalled chain's re-sends: two kinds interleaved, other tick numbers each time.
        let mut printed = Vec::new();
        for (i, ms) in [0, 200, 400, 600, 800].into_iter().enumerate() {
            for line in [
                format!("[wbik] input tick {}: Reordered", 237 + i),
                format!("[wbik] input tick {}: Duplicate", 239 + i),
            ] {
                printed.extend(log.admit(&line, at(ms)));
            }
        }
        assert_eq!(
            printed,
            ["[wbik] input tick 237: Reordered", "[wbik] input tick 239: Duplicate"]
        );
        // A second on, each again, with the count held back.
        assert_eq!(
            log.admit("[wbik] input tick 250: Reordered", at(1000)).as_deref(),
            Some("[wbik] input tick 250: Reordered (4 more like it held back)")
        );
        // Another message is printed at once.
        assert!(log.admit("[wbik] degraded: a peer was lost", at(1001)).is_some());
    }
}
