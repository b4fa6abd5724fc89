//! The runtime of a pipeline process: it hosts any set of stages ([`wpg_common::stage`]) on
//! one Zenoh session and does for each what a stage does not: publication of its output on
//! its key (every output of every stage appears on the network, co-located or not), the
//! in-process hand-over to the next stage when that one runs here too, the subscription to its
//! input otherwise, liveliness, health reports, tick-continuity accounting, the last outputs
//! kept for re-sent ticks, resuming from the router's last-value cache, command intake; and,
//! in the process of the first stage, the tick scheduler ([`crate::scheduler`]) with its clock.
//!
//! The per-tick path of co-located stages runs on one thread, synchronously: the scheduler
//! issues tick k, the footstep stage runs, its output is encoded and put, the sync stage runs
//! on the same value, and so on to the IK, whose output closes tick k. No decode, no hop.
//!
//! The order is an invariant of resuming, not a detail: a stage's output and snapshot are in
//! the router's cache before the next stage runs, so when tick k's answer leaves, every stage
//! upstream can resume at k. Putting the joints first and the intermediate values on the way
//! back up (tried, for latency) lets a process killed in between restart its upstream stage
//! one tick behind a scheduler or simulator that already moved on: a lost tick
//! (`killed_body_process_is_restarted_and_the_walk_resumes_exactly` catches it).

use std::collections::{HashMap, VecDeque};
use std::future::Future;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Result, anyhow};
use wpg_common::keys::{self, Service};
use wpg_common::msgs::{Command, CommandAck, Header, RobotInfo, Snapshot, Stamped, Tick};
use wpg_common::stage::{COMMAND_QUEUE, Stage, StageIo};
use wpg_common::wire::{self, Message};
use zenoh::Session;
use zenoh::liveliness::LivelinessToken;
use zenoh::sample::{Sample, SampleKind};

use crate::scheduler::{Decision, Scheduler};
use crate::tick_gate::{REBASE_AFTER, TickGate, Verdict};
use crate::{Health, PeerWatch, Pub, Sub, now_ns};

/// Where an in-process chain hands a message on: the next stage here, which returns the tick
/// the end of the chain produced an output for (the closing stage's answer), if any.
pub trait Sink<M>: Send {
    fn accept(&mut self, input: &M) -> Result<Option<u64>>;
}

impl<M, T: Sink<M> + ?Sized> Sink<M> for Box<T> {
    fn accept(&mut self, input: &M) -> Result<Option<u64>> {
        (**self).accept(input)
    }
}

/// Commands received and not yet taken by a tick, bounded.
struct Inbox {
    queue: VecDeque<Command>,
    dropped: u64,
    /// Payloads that did not decode: counted, never queued ([`StageIo::malformed`]).
    malformed: Option<(u64, String)>,
}

/// The runtime part of one stage.
pub struct Runner<S: Stage> {
    stage: S,
    /// The last outputs, oldest first (answers to re-sent ticks), at most `depth`.
    ring: VecDeque<S::Output>,
    depth: usize,
    /// The buffer the next output is written into.
    spare: S::Output,
    /// The last tick processed and which input ticks are taken ([`TickGate`]).
    gate: TickGate,
    /// The last output (and snapshot) in the router's cache, not yet judged: a stage fed by
    /// another resumes from it only once the pipeline's first tick shows it is of this run
    /// ([`Runner::judge_cache`]).
    cached: Option<(S::Output, Option<Snapshot>)>,
    /// Whether the stage resumed from the cache with its state (not a fresh start).
    resumed: bool,
    /// Why this stage started afresh although the pipeline had run before it (its cached
    /// state refused): reported as degraded for as long as it runs, since the walk it had is
    /// lost, whatever its ticks say.
    afresh: Option<String>,
    output: Pub<S::Output>,
    acks: Option<Pub<CommandAck>>,
    inbox: Option<Arc<Mutex<Inbox>>>,
    /// Operators holding the walk (the deadman's leases), with the deadman on.
    leases: Option<Leases>,
    /// The process is shutting down: as if nobody held the walk ([`Runner::release`]).
    released: bool,
    snapshot: Option<(Pub<Snapshot>, Snapshot)>,
    io: StageIo,
    health: Health,
    next: Option<Box<dyn Sink<S::Output>>>,
    _subscriptions: Vec<zenoh::pubsub::Subscriber<()>>,
    _queryable: Option<zenoh::query::Queryable<()>>,
    _token: Option<LivelinessToken>,
}

/// Options of a runner.
#[derive(Clone, Copy, Debug)]
pub struct RunnerOptions {
    /// Outputs kept for re-sent ticks (the scheduler's in-flight window).
    pub depth: usize,
    /// How long to wait for the router's last-value cache when resuming.
    pub resume_timeout: Duration,
    /// The deadman of a stage taking commands.
    pub deadman: Deadman,
    /// A holder whose last heartbeat is older no longer holds the walk ([`deadman_timeout`]).
    pub deadman_timeout: Duration,
}

impl Default for RunnerOptions {
    fn default() -> Self {
        RunnerOptions {
            depth: 4,
            resume_timeout: Duration::from_millis(300),
            deadman: Deadman::Stop,
            deadman_timeout: Duration::from_millis(DEADMAN_TIMEOUT_MS),
        }
    }
}

/// What happens when no operator holds the walk (no lease, `keys::lease`, is alive with a
/// heartbeat younger than the deadman's timeout): the compose file's `[safety] deadman`,
/// `wpg-stages --deadman`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Deadman {
    #[default]
    /// The walk stops with its normal stopping steps, and a start is refused.
    Stop,
    /// Nothing: a walk goes on without a holder (a bench, a robot on a gantry).
    Off,
}

impl Deadman {
    pub fn name(self) -> &'static str {
        match self {
            Deadman::Stop => "stop",
            Deadman::Off => "off",
        }
    }
}

impl std::str::FromStr for Deadman {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "stop" => Ok(Deadman::Stop),
            "off" => Ok(Deadman::Off),
            other => Err(format!("deadman {other:?}: use \"stop\" or \"off\"")),
        }
    }
}

/// The deadman's timeout by default \[ms\]: a holder whose last heartbeat is older no longer
/// holds the walk, whatever link lease its session announced (compose `[safety]
/// deadman_timeout_ms`, `wpg-stages --deadman-timeout-ms`).
pub const DEADMAN_TIMEOUT_MS: u64 = 300;

/// The deadman timeouts allowed \[ms\]: at least two heartbeat periods
/// ([`crate::LEASE_BEAT_MS`]: one late heartbeat does not stop a walk), at most the link lease
/// ([`crate::LINK_LEASE_MS`], after which the router drops a lost session of ours anyway).
pub const DEADMAN_TIMEOUTS_MS: std::ops::RangeInclusive<u64> =
    2 * crate::LEASE_BEAT_MS..=crate::LINK_LEASE_MS;

/// The deadman's timeout of `ms` \[ms\], if in [`DEADMAN_TIMEOUTS_MS`]; else why not.
pub fn deadman_timeout(ms: u64) -> std::result::Result<Duration, String> {
    match DEADMAN_TIMEOUTS_MS.contains(&ms) {
        true => Ok(Duration::from_millis(ms)),
        false => Err(format!(
            "deadman timeout {ms} ms: use {} to {} ms (at least two heartbeats of {} ms, at most \
             the link lease)",
            DEADMAN_TIMEOUTS_MS.start(),
            DEADMAN_TIMEOUTS_MS.end(),
            crate::LEASE_BEAT_MS
        )),
    }
}

/// The walk's holders as a stage taking commands sees them: the lease tokens alive
/// (`keys::lease`), and the instant of the last heartbeat under each lease's key, an empty
/// put on the token's own key ([`crate::hold_walk`]). A holder counts while its token is
/// alive and its last heartbeat is younger than the timeout; a token alone counts for
/// nothing (a client without heartbeats does not hold the walk), except the tokens a stage
/// finds in its first timeout (a restarted stage takes the holders it finds as beating, for
/// one timeout: their next heartbeat comes within it). Heartbeats are kept whether or not
/// their token arrived yet (the two travel apart), and forgotten once too old.
struct Leases {
    state: Arc<Mutex<LeaseState>>,
    timeout: Duration,
}

#[derive(Default)]
struct LeaseState {
    /// The tokens alive, with the instant they count from without a heartbeat: `Some` for
    /// those found in the stage's first timeout.
    tokens: HashMap<String, Option<Instant>>,
    /// The last heartbeat under each key.
    beats: HashMap<String, Instant>,
}

impl Leases {
    /// Watch `robot`'s leases and their heartbeats; the subscribers keep it up to date.
    async fn watch(
        session: &Session,
        robot: &str,
        service: Service,
        timeout: Duration,
    ) -> Result<(Self, [zenoh::pubsub::Subscriber<()>; 2])> {
        let state: Arc<Mutex<LeaseState>> = Arc::default();
        let key = keys::lease_all(robot);
        let started = Instant::now();
        let s2 = state.clone();
        let tokens = session
            .liveliness()
            .declare_subscriber(key.clone())
            .history(true)
            .callback(move |sample: Sample| {
                let mut state = s2.lock().unwrap_or_else(|p| p.into_inner());
                let holder = sample.key_expr().to_string();
                match sample.kind() {
                    SampleKind::Put => {
                        let now = Instant::now();
                        let found = now.saturating_duration_since(started) < timeout;
                        state.tokens.insert(holder, found.then_some(now));
                    }
                    SampleKind::Delete => {
                        state.tokens.remove(&holder);
                    }
                };
            })
            .await
            .map_err(|e| anyhow!("watching the walk's leases {key}: {e}"))?;
        let s3 = state.clone();
        let bad = BadInput::new(service, key.clone());
        let heartbeats = session
            .declare_subscriber(key.clone())
            .callback(move |sample: Sample| {
                let len = sample.payload().len();
                if len != 0 {
                    return bad.report(|| format!("a heartbeat of {len} bytes (they are empty)"));
                }
                let now = Instant::now();
                let mut state = s3.lock().unwrap_or_else(|p| p.into_inner());
                state.beats.retain(|_, &mut last| now.saturating_duration_since(last) < timeout);
                state.beats.insert(sample.key_expr().to_string(), now);
            })
            .await
            .map_err(|e| anyhow!("subscribing to the walk's heartbeats {key}: {e}"))?;
        Ok((Leases { state, timeout }, [tokens, heartbeats]))
    }

    /// How many hold the walk at `now`: tokens alive whose last heartbeat is younger than
    /// the timeout.
    fn holders(&self, now: Instant) -> usize {
        let state = self.state.lock().unwrap_or_else(|p| p.into_inner());
        let young = |t: &Instant| now.saturating_duration_since(*t) < self.timeout;
        state
            .tokens
            .iter()
            .filter(|(key, found)| {
                state.beats.get(*key).is_some_and(young) || found.is_some_and(|f| young(&f))
            })
            .count()
    }
}

impl<S: Stage> Runner<S> {
    /// Declare `stage`'s keys for `robot` on `session`, resume it from the last-value cache if
    /// that has its last output, hand its outputs to `next` (the next stage in this process),
    /// and announce it (liveliness token) once ready.
    pub async fn start(
        session: &Session,
        robot: &str,
        dt: f64,
        stage: S,
        next: Option<Box<dyn Sink<S::Output>>>,
        options: RunnerOptions,
    ) -> Result<Self> {
        let service = S::SERVICE;
        // An output a stage here takes at once goes out with the chain's last, express, one.
        let output =
            Pub::<S::Output>::declare_batched(session, S::OUTPUT.key(robot), next.is_some())
                .await?;
        let mut health = Health::new(session, robot, service, dt).await?;
        let spare = stage.empty_output();
        let ring = VecDeque::with_capacity(options.depth + 1);
        // The last output in the cache (and the snapshot, if the stage keeps one), judged
        // once the stage is built: at once by the head, which numbers the ticks; by the others
        // against the pipeline's first tick to reach them.
        let snapshot_key = S::SNAPSHOT.map(|t| t.key(robot));
        let mut cached = None;
        if S::RESUMES {
            let wait = options.resume_timeout;
            let previous =
                crate::last_value::<S::Output>(session, &S::OUTPUT.key(robot), wait).await;
            let previous_snapshot = match &snapshot_key {
                Some(k) => crate::last_value::<Snapshot>(session, k, wait).await,
                None => Ok(None),
            };
            match (previous, previous_snapshot) {
                (Ok(Some(out)), Ok(snap)) => cached = Some((out, snap)),
                (Ok(None), _) => {}
                (Err(e), _) | (_, Err(e)) => {
                    health.set_degraded(Some(format!("not resuming: {e:#}")));
                }
            }
        }
        let snapshot = match (&snapshot_key, stage.snapshot(&mut Vec::new())) {
            (Some(key), Some(format)) => Some((
                Pub::<Snapshot>::declare_batched(session, key.clone(), true).await?,
                Snapshot {
                    header: Header::new(robot, 0, dt, 0),
                    service: service.name().to_owned(),
                    format,
                    state: Vec::with_capacity(4096),
                },
            )),
            _ => None,
        };
        let mut subscriptions = Vec::new();
        let (acks, inbox) = if S::TAKES_COMMANDS {
            let inbox = Arc::new(Mutex::new(Inbox {
                queue: VecDeque::with_capacity(COMMAND_QUEUE),
                dropped: 0,
                malformed: None,
            }));
            let i2 = inbox.clone();
            let key = keys::COMMAND.key(robot);
            // Refused commands are answered every tick (by the stage); the log says so at
            // most once a second.
            let (bad, full) =
                (BadInput::new(service, key.clone()), BadInput::new(service, key.clone()));
            subscriptions.push(
                session
                    .declare_subscriber(key.clone())
                    .callback(move |sample: Sample| {
                        let c = wire::decode::<Command>(&sample.payload().to_bytes());
                        let mut inbox = i2.lock().unwrap_or_else(|p| p.into_inner());
                        match c {
                            Ok(c) if inbox.queue.len() < COMMAND_QUEUE => inbox.queue.push_back(c),
                            Ok(_) => {
                                inbox.dropped += 1;
                                full.report(|| {
                                    format!("command(s) dropped: more than {COMMAND_QUEUE} arrived within one tick")
                                });
                            }
                            Err(e) => {
                                bad.report(|| format!("malformed command: {e}"));
                                inbox.malformed.get_or_insert_with(|| (0, e.to_string())).0 += 1
                            }
                        }
                    })
                    .await
                    .map_err(|e| anyhow!("subscribing to {key}: {e}"))?,
            );
            (Some(Pub::<CommandAck>::declare(session, keys::ACK.key(robot)).await?), Some(inbox))
        } else {
            (None, None)
        };
        // The walk's leases alive now (with history: a restarted stage sees them at once).
        let leases = match S::TAKES_COMMANDS && options.deadman == Deadman::Stop {
            true => {
                let (leases, subs) =
                    Leases::watch(session, robot, service, options.deadman_timeout).await?;
                subscriptions.extend(subs);
                Some(leases)
            }
            false => None,
        };
        let queryable = match stage.info() {
            Some(info) => Some(info_queryable(session, keys::ROBOT_INFO.key(robot), &info).await?),
            None => None,
        };
        let mut runner = Runner {
            stage,
            ring,
            depth: options.depth.max(1),
            spare,
            gate: TickGate::new(options.depth.max(1) as u64, Duration::from_secs_f64(dt)),
            cached,
            resumed: false,
            afresh: None,
            output,
            acks,
            inbox,
            leases,
            released: false,
            snapshot,
            io: StageIo::default(),
            health,
            next,
            _subscriptions: subscriptions,
            _queryable: queryable,
            _token: None,
        };
        if S::INPUT == keys::CLOCK {
            runner.resume_cached(Instant::now(), None);
        }
        runner._token = Some(crate::announce(session, robot, service).await?);
        Ok(runner)
    }

    /// The last tick this stage processed (resumed or run), or, for a head that started
    /// afresh after a refused resume, the last tick the pipeline had published.
    pub fn last_tick(&self) -> Option<u64> {
        self.gate.last()
    }

    /// Whether the stage took back its state from the cache: its last tick's output is
    /// there to answer a re-sent tick.
    pub fn resumed(&self) -> bool {
        self.resumed
    }

    /// The stage.
    pub fn stage(&self) -> &S {
        &self.stage
    }

    /// From the next tick on, a stage taking commands sees nobody holding the walk, whatever
    /// the leases and the deadman setting: how a process shutting down stops a walk with its
    /// normal stopping steps before it exits.
    pub fn release(&mut self) {
        self.released = true;
    }

    /// Take back the stage's state from the cached last output, or refuse it (reported).
    /// With `tick_ahead`, the output's tick is ahead of the pipeline's: the state is taken,
    /// its tick not (the next input is processed as the next tick, and the stages after this
    /// one judge what it gives).
    fn resume_cached(&mut self, now: Instant, tick_ahead: Option<u64>) {
        let Some((out, snapshot)) = self.cached.take() else { return };
        match (self.stage.resume(&out, snapshot.as_ref()), tick_ahead) {
            (Ok(t), None) => {
                eprintln!("[{}] resuming after tick {t} from the router's cache", S::SERVICE);
                self.gate.processed(t, now);
                self.resumed = true;
                if out.header().tick == t {
                    self.ring.push_back(out);
                }
            }
            (Ok(t), Some(tick)) => {
                self.resumed = true;
                self.health.set_degraded(Some(format!(
                    "the cached last output is of tick {t}, ahead of the pipeline's tick \
                     {tick}: resuming its state, not its tick"
                )));
            }
            (Err(e), _) => {
                self.refuse_cache(&out, format!("not resuming from the cache: {e}"), now)
            }
        }
    }

    fn refuse_cache(&mut self, out: &S::Output, why: String, now: Instant) {
        self.health.set_degraded(Some(why.clone()));
        self.spare = self.stage.empty_output();
        // The head numbers the ticks: it goes on after the cached ones, so the stages that did
        // resume take its fresh output as the next tick (and judge it: the IK refuses a
        // reference that jumps) instead of seeing the pipeline's ticks go back and freeze on
        // them.
        if S::INPUT == keys::CLOCK {
            self.gate.processed(out.header().tick, now);
            self.afresh =
                self.stage.start_after(out).map(|lost| format!("started afresh: {lost} ({why})"));
        }
    }

    /// The cache is a hint, the clock the authority: a stage fed by another takes the tick
    /// of its cached output only when that is not ahead of the pipeline's first tick to reach
    /// it (by more than the ticks a restarted chain re-sends). A later one was forged, or left
    /// by a stage that took a forged tick: resuming after it would make every real tick look
    /// old.
    fn judge_cache(&mut self, tick: u64, now: Instant) {
        let Some((out, _)) = &self.cached else { return };
        let ahead = out.header().tick > tick.saturating_add(self.depth as u64);
        self.resume_cached(now, ahead.then_some(tick));
    }

    fn publish(&mut self, idx: usize) -> Result<()> {
        let out = &self.ring[idx];
        self.output.put(out)?;
        self.health.output(out.header());
        Ok(())
    }

    fn take_commands(&mut self) {
        let Some(inbox) = &self.inbox else { return };
        self.io.holders = match (self.released, &self.leases) {
            (true, _) => Some(0),
            (false, l) => l.as_ref().map(|l| l.holders(Instant::now())),
        };
        self.io.commands.clear();
        let mut inbox = inbox.lock().unwrap_or_else(|p| p.into_inner());
        self.io.commands.extend(inbox.queue.drain(..));
        self.io.malformed = inbox.malformed.take();
        self.io.dropped_commands = std::mem::take(&mut inbox.dropped);
    }

    fn process(&mut self, input: &S::Input, now: Instant) -> Result<Option<usize>> {
        let tick = input.header().tick;
        self.take_commands();
        self.io.clear_outputs();
        self.io.since_last = self.gate.since_last(now).map(|d| d.as_secs_f64());
        if let Err(e) = self.stage.step(input, &mut self.io, &mut self.spare) {
            self.health.set_degraded(Some(format!("tick {tick}: {e}; holding the last output")));
            return Ok(None);
        }
        let degraded = self.io.degraded.take().or_else(|| self.afresh.clone());
        self.health.set_degraded(degraded);
        let fresh = if self.ring.len() >= self.depth {
            let oldest = self.ring.pop_front().expect("depth ≥ 1");
            std::mem::replace(&mut self.spare, oldest)
        } else {
            std::mem::replace(&mut self.spare, self.stage.empty_output())
        };
        self.ring.push_back(fresh);
        self.gate.processed(tick, now);
        let idx = self.ring.len() - 1;
        self.publish(idx)?;
        if let Some(acks) = &mut self.acks {
            for ack in &self.io.acks {
                acks.put(ack)?;
            }
        }
        for line in &self.io.log {
            eprintln!("[{}] {line}", S::SERVICE);
        }
        if let Some((publisher, snapshot)) = &mut self.snapshot {
            snapshot.state.clear();
            if self.stage.snapshot(&mut snapshot.state).is_some() {
                snapshot.header.clone_from(self.ring[idx].header());
                publisher.put(snapshot)?;
            }
        }
        Ok(Some(idx))
    }
}

impl<S: Stage> Sink<S::Input> for Runner<S> {
    fn accept(&mut self, input: &S::Input) -> Result<Option<u64>> {
        let tick = input.header().tick;
        let now = Instant::now();
        if self.cached.is_some() {
            self.judge_cache(tick, now);
        }
        let verdict = match self.gate.judge(tick, now) {
            // The head's ticks come from this process's scheduler (it steps whatever their
            // number).
            Verdict::Ahead { .. } if S::INPUT == keys::CLOCK => Verdict::Process,
            v => v,
        };
        if let Verdict::Ahead { last, allowed } = verdict {
            self.health.set_degraded(Some(format!(
                "input tick {tick} is ahead of any the clock can have issued (tick {allowed}, \
                 {} after the last one processed, {last}): refused, holding the last output",
                allowed - last
            )));
            return Ok(None);
        }
        self.health.observe(input.header());
        let idx = match verdict {
            Verdict::Answer => match self.ring.iter().rposition(|o| o.header().tick == tick) {
                // A re-sent tick: its output again (the same bytes), never processed twice.
                Some(i) => {
                    self.gate.answered();
                    self.publish(i)?;
                    Some(i)
                }
                // (The head's ticks are its own scheduler's: never ahead of it.)
                None => match self.gate.unanswered(now).filter(|_| S::INPUT != keys::CLOCK) {
                    Some(ahead) => {
                        self.health.set_degraded(Some(format!(
                            "the last tick processed ({ahead}) is ahead of the pipeline's \
                             (tick {tick}), which it could not answer for {REBASE_AFTER:?}: \
                             taking the pipeline's ticks again"
                        )));
                        self.process(input, now)?
                    }
                    None => None,
                },
            },
            _ => self.process(input, now)?,
        };
        if let Err(e) = self.health.maybe_report() {
            eprintln!("[{}] health report: {e:#}", S::SERVICE);
        }
        let Some(idx) = idx else { return Ok(None) };
        match &mut self.next {
            Some(next) => next.accept(&self.ring[idx]),
            None => Ok(Some(self.ring[idx].header().tick)),
        }
    }
}

/// The robot info queryable: a fixed answer.
async fn info_queryable(
    session: &Session,
    key: String,
    info: &RobotInfo,
) -> Result<zenoh::query::Queryable<()>> {
    let bytes = wire::encode(info);
    session
        .declare_queryable(key.clone())
        .callback(move |query| {
            let (bytes, key) = (bytes.clone(), query.key_expr().clone().into_owned());
            tokio::spawn(async move {
                let _ = query.reply(key, bytes).encoding(wire::encoding::<RobotInfo>()).await;
            });
        })
        .await
        .map_err(|e| anyhow!("declaring the queryable {key}: {e}"))
}

/// The head of an in-process chain whose producer runs elsewhere: its input key's samples,
/// decoded, handed to it on the receiving thread. Undecodable and refused samples are
/// reported by the head's service, at most once a second ([`BadInput`]).
pub async fn feed<M: Message + Send + 'static>(
    session: &Session,
    key: String,
    head: Arc<Mutex<dyn Sink<M>>>,
    service: Service,
) -> Result<zenoh::pubsub::Subscriber<()>> {
    let bad = BadInput::new(service, key.clone());
    session
        .declare_subscriber(key.clone())
        .callback(move |sample: Sample| match wire::decode::<M>(&sample.payload().to_bytes()) {
            Ok(m) => {
                let mut head = head.lock().unwrap_or_else(|p| p.into_inner());
                if let Err(e) = head.accept(&m) {
                    bad.report(|| format!("{e:#}"));
                }
            }
            Err(e) => bad.report(|| format!("undecodable input: {e}")),
        })
        .await
        .map_err(|e| anyhow!("subscribing to {key}: {e}"))
}

/// The log of bad input on one key (undecodable bytes, a refused tick, a dropped command):
/// the first at once, then at most one line per [`crate::LOG_PERIOD`] with how many came and
/// the last reason, so a peer flooding garbage cannot flood the log (nor spend the receiving
/// thread on it).
pub struct BadInput {
    service: Service,
    key: String,
    throttle: Mutex<crate::Throttle>,
}

impl BadInput {
    pub fn new(service: Service, key: String) -> Self {
        BadInput { service, key, throttle: Mutex::default() }
    }

    /// One more bad sample; `reason` is formatted only when a line is due.
    pub fn report(&self, reason: impl FnOnce() -> String) {
        let held = self.throttle.lock().unwrap_or_else(|p| p.into_inner()).due(Instant::now());
        let (service, key) = (self.service, &self.key);
        match held {
            None => {}
            Some(0) => eprintln!("[{service}] {key}: {}", reason()),
            Some(n) => eprintln!(
                "[{service}] {key}: {} bad inputs refused since the last report; the last: {}",
                n + 1,
                reason()
            ),
        }
    }
}

/// The per-tick chain latency the scheduler measured: from issuing a tick to the end of the
/// chain answering it \[µs\], for the benchmark.
#[derive(Clone, Debug, Default)]
pub struct LatencyLog {
    /// (tick, its latency \[µs\]) in the order answered.
    pub ticks: Vec<(u64, f64)>,
    /// Ticks issued more than a period after their due time.
    pub late: u64,
}

/// How long before a due tick the scheduler stops relying on Tokio's 1 ms timer.
const PRECISE_SLEEP: Duration = Duration::from_millis(2);

/// Ticks answered by the end of a chain that runs in another process.
pub trait AnswerSource: Send + Sync {
    /// The tick of the next answer (`None` when the session closed).
    fn next(&self) -> Pin<Box<dyn Future<Output = Option<u64>> + Send + '_>>;
}

impl<M: Message + Stamped + Send + Sync + 'static> AnswerSource for Sub<M> {
    fn next(&self) -> Pin<Box<dyn Future<Output = Option<u64>> + Send + '_>> {
        Box::pin(async move {
            loop {
                if let Ok(m) = self.recv().await? {
                    return Some(m.header().tick);
                }
            }
        })
    }
}

/// The tick scheduler of the process that runs the first stage: it issues the ticks to
/// `head` (the footstep stage) by [`Scheduler`]'s rules and learns the chain's answers from
/// `head`'s return (the end of the chain runs here) or from `answers` (it runs elsewhere).
/// It reports its own health as the `clock` service: ticks issued per second, late ticks,
/// the latency from issuing a tick to its answer, and why it holds.
pub struct Driver {
    pub scheduler: Scheduler,
    pub robot: String,
    pub dt: f64,
    pub head: Arc<Mutex<dyn Sink<Tick>>>,
    /// Whether the stage that answers a tick runs in this process, at the end of `head`'s
    /// chain (its return is the answer).
    pub local_answers: bool,
    /// Answers of the end of the chain when it runs in another process.
    pub answers: Option<Box<dyn AnswerSource>>,
    /// External clock ticks.
    pub clock: Option<Sub<Tick>>,
    pub peers: PeerWatch,
    /// The stages that must be alive for ticks to flow.
    pub needed: Vec<Service>,
    pub health: Health,
    /// Record the chain latency of up to this many ticks.
    pub log_ticks: usize,
}

/// What the driver keeps between ticks.
struct Flight {
    tick: Tick,
    /// Ticks issued and their instants, for the latency.
    issued: VecDeque<(u64, Instant)>,
    log: LatencyLog,
}

impl Driver {
    /// Issue ticks until `shutdown` resolves; the latencies measured.
    pub async fn run(mut self, shutdown: impl Future<Output = ()>) -> Result<LatencyLog> {
        tokio::pin!(shutdown);
        let mut f = Flight {
            tick: Tick { header: Header::new(&self.robot, 0, self.dt, 0) },
            issued: VecDeque::with_capacity(64),
            log: LatencyLog { ticks: Vec::with_capacity(self.log_ticks), late: 0 },
        };
        let bad_clock = BadInput::new(Service::Clock, keys::CLOCK.key(&self.robot));
        self.peers_changed(&mut f)?;
        loop {
            let now = Instant::now();
            match self.scheduler.poll(now) {
                Decision::Issue { tick, origin_ns } => {
                    f.tick.header.tick = tick;
                    f.tick.header.origin_ns = origin_ns.unwrap_or_else(now_ns);
                    self.health.observe(&f.tick.header);
                    f.issued.push_back((tick, now));
                    self.send(tick, &mut f)?;
                }
                Decision::Resend { first, last } => {
                    for k in first..=last {
                        self.send(k, &mut f)?;
                    }
                }
                Decision::Wait { until } => {
                    // Tokio's timer wheel has a resolution of 1 ms: the last stretch before a
                    // due tick is slept on the thread (nanosleep, tens of µs late), when no
                    // answer from another process can arrive meanwhile.
                    let quiet = self.clock.is_none()
                        && (self.local_answers || self.scheduler.unanswered().next().is_none());
                    let precise = until.filter(|_| quiet);
                    let until = match precise {
                        Some(u) => Some(u.checked_sub(PRECISE_SLEEP).unwrap_or(u)),
                        None => until,
                    };
                    let sleep = async {
                        match until {
                            Some(u) => tokio::time::sleep_until(u.into()).await,
                            None => std::future::pending().await,
                        }
                    };
                    let answer = async {
                        match &self.answers {
                            Some(a) => a.next().await,
                            None => std::future::pending().await,
                        }
                    };
                    let clock = async {
                        match &self.clock {
                            Some(c) => c.recv().await,
                            None => std::future::pending().await,
                        }
                    };
                    tokio::select! {
                        _ = sleep => if let Some(u) = precise {
                            let left = u.saturating_duration_since(Instant::now());
                            tokio::task::block_in_place(|| std::thread::sleep(left));
                        },
                        a = answer => match a {
                            Some(t) => self.answered(t, &mut f),
                            None => break,
                        },
                        c = clock => match c {
                            Some(Ok(t)) => self.scheduler.clock(t.header.tick, t.header.origin_ns),
                            Some(Err(e)) => bad_clock.report(|| format!("undecodable tick: {e}")),
                            None => break,
                        },
                        _ = self.peers.changed() => self.peers_changed(&mut f)?,
                        _ = &mut shutdown => break,
                    }
                }
            }
            self.health.late = self.scheduler.late;
            // Copied only when it changes: no allocation per tick while it stays the same.
            if self.scheduler.degraded() != self.health.degraded() {
                self.health.set_degraded(self.scheduler.degraded().map(str::to_owned));
            }
            self.health.maybe_report()?;
        }
        f.log.late = self.scheduler.late;
        Ok(f.log)
    }

    /// Hand tick `k` to the head of the chain (issued or re-sent).
    fn send(&mut self, k: u64, f: &mut Flight) -> Result<()> {
        f.tick.header.tick = k;
        f.tick.header.t = k as f64 * self.dt;
        let answered = self.head.lock().unwrap_or_else(|p| p.into_inner()).accept(&f.tick)?;
        if let Some(t) = answered.filter(|_| self.local_answers) {
            self.answered(t, f);
        }
        Ok(())
    }

    fn peers_changed(&mut self, f: &mut Flight) -> Result<()> {
        let missing: Vec<&str> =
            self.peers.missing(&self.needed).iter().map(|s| s.name()).collect();
        if let Some(Decision::Resend { first, last }) =
            self.scheduler.peers(&missing, Instant::now())
        {
            for k in first..=last {
                self.send(k, f)?;
            }
        }
        Ok(())
    }

    fn answered(&mut self, t: u64, f: &mut Flight) {
        let now = Instant::now();
        self.scheduler.answered(t, now);
        while let Some(&(k, at)) = f.issued.front() {
            if k > t {
                break;
            }
            f.issued.pop_front();
            if k == t {
                let us = now.duration_since(at).as_secs_f64() * 1e6;
                self.health.latency(us);
                if f.log.ticks.len() < self.log_ticks {
                    f.log.ticks.push((k, us));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_holder_counts_while_its_token_lives_and_its_last_heartbeat_is_young() {
        let t0 = Instant::now();
        let ms = Duration::from_millis;
        let key = |k: &str| k.to_owned();
        let state = LeaseState {
            // c: found at start-up (no heartbeat yet); d: a token that never beat.
            tokens: HashMap::from([
                (key("a"), None),
                (key("b"), None),
                (key("c"), Some(t0 + ms(100))),
                (key("d"), None),
            ]),
            // e: a heartbeat without a token.
            beats: HashMap::from([(key("a"), t0), (key("b"), t0 + ms(250)), (key("e"), t0)]),
        };
        let leases = Leases { state: Arc::new(Mutex::new(state)), timeout: ms(300) };
        assert_eq!(leases.holders(t0 + ms(299)), 3, "a, b and c");
        assert_eq!(leases.holders(t0 + ms(300)), 2, "a beat 300 ms ago is too old");
        assert_eq!(leases.holders(t0 + ms(400)), 1, "c's grace is over");
        assert_eq!(leases.holders(t0 + ms(550)), 0);
    }

    #[test]
    fn the_deadman_timeout_is_checked() {
        assert_eq!(deadman_timeout(DEADMAN_TIMEOUT_MS), Ok(Duration::from_millis(300)));
        assert!(deadman_timeout(200).is_ok() && deadman_timeout(2000).is_ok());
        for bad in [0, 199, 2001, 60_000] {
            let e = deadman_timeout(bad).unwrap_err();
            assert!(e.contains("use 200 to 2000 ms"), "{e}");
        }
    }
}
