//! `wpg-footstep`: the sagittal-plane service and the pipeline's tick source. Takes teleop
//! commands, runs one `Footstep::next_tick` per tick and publishes the gait state, the
//! acknowledgements and a snapshot of its state (DESIGN §2).
//!
//! Ticks come from the wall clock at the configured rate (`--clock internal`) or from a
//! simulator on `wpg/{robot}/clock/tick` (`--clock external`, lockstep). Either way a tick is
//! issued only once the end of the chain (by default the joint positions) has answered the
//! previous one, so at most one tick is in flight. When a pipeline service disappears the
//! walk is held (no new tick; every service keeps its last output) and reported; when it is
//! back the last tick is sent again and the walk goes on from where it stopped. A restarted
//! footstep service resumes from its last snapshot in the launcher's last-value cache.

use std::collections::VecDeque;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Result, anyhow};
use clap::{Parser, ValueEnum};
use tokio::time::Instant;
use wpg_common::keys::{self, Service};
use wpg_common::msgs::{
    AckOutcome, CartesianRef, Command, CommandAck, GaitState, Header, JointState, Snapshot, Tick,
};
use wpg_footstep::{Footstep, GaitModel, SNAPSHOT_FORMAT, TickEvents};
use wpg_model::RobotModel;
use wpg_node::{Health, NodeArgs, PeerWatch, Pub, StackArgs, Sub, now_ns};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Clock {
    /// Wall clock at the gait's tick rate.
    Internal,
    /// Ticks published by a simulator on wpg/{robot}/clock/tick.
    External,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum AwaitOutput {
    /// Wait for the IK's joint positions of a tick before issuing the next.
    Joints,
    /// Wait for the Cartesian reference (no IK in the deployment).
    Reference,
    /// Free-running: no flow control (ticks may pile up if the chain is slow).
    None,
}

#[derive(Parser)]
#[command(
    name = "wpg-footstep",
    version,
    about = "Hybrid WPG sagittal plane, walking state machine and tick source"
)]
struct Args {
    #[command(flatten)]
    stack: StackArgs,
    #[command(flatten)]
    node: NodeArgs,
    /// Tick source.
    #[arg(long, value_enum, default_value = "internal")]
    clock: Clock,
    /// Pipeline output that closes a tick (flow control).
    #[arg(long = "await", value_enum, default_value = "joints")]
    await_output: AwaitOutput,
    /// Re-send the unanswered ticks when the chain has not answered for this long [ms].
    #[arg(long, default_value_t = 200)]
    resend_ms: u64,
    /// Ticks that may be in the chain at once (≥ 1). One is lockstep; a few keep the tick
    /// rate when the chain's latency exceeds a tick period (1 kHz on a loaded machine).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=64))]
    in_flight: u64,
}

/// The message that closes a tick.
enum Done {
    Joints(Sub<JointState>),
    Reference(Sub<CartesianRef>),
    None,
}

impl Done {
    /// Tick of a closing message already received, without waiting.
    fn try_next(&self) -> Option<u64> {
        loop {
            let tick = match self {
                Done::Joints(s) => s.try_recv()?.map(|m| m.header.tick),
                Done::Reference(s) => s.try_recv()?.map(|m| m.header.tick),
                Done::None => return None,
            };
            if let Ok(t) = tick {
                return Some(t);
            }
        }
    }

    /// Tick of the next closing message (decode errors are skipped); pending forever for `None`.
    async fn next(&self) -> Option<u64> {
        loop {
            let tick = match self {
                Done::Joints(s) => s.recv().await?.map(|m| m.header.tick),
                Done::Reference(s) => s.recv().await?.map(|m| m.header.tick),
                Done::None => std::future::pending().await,
            };
            if let Ok(t) = tick {
                return Some(t);
            }
        }
    }
}

struct Node {
    robot: String,
    dt: f64,
    fs: Footstep,
    out: GaitState,
    events: TickEvents,
    state_pub: Pub<GaitState>,
    ack_pub: Pub<CommandAck>,
    snapshot_pub: Pub<Snapshot>,
    snapshot: Snapshot,
    commands: Sub<Command>,
    health: Health,
    /// Whether a tick must be answered by the end of the chain (flow control).
    awaits: bool,
    /// Last tick whose gait state went out.
    published: Option<u64>,
    /// Gait states sent but not yet answered by the end of the chain, oldest first.
    unclosed: VecDeque<GaitState>,
}

impl Node {
    /// Run the next tick with the commands queued so far and publish its outputs.
    async fn tick(&mut self, origin_ns: u64) -> Result<()> {
        let mut cmds = Vec::new();
        let mut malformed = Vec::new();
        while let Some(c) = self.commands.try_recv() {
            match c {
                Ok(c) => cmds.push(c),
                Err(e) => malformed.push(e),
            }
        }
        self.fs.next_tick(&cmds, &mut self.out, &mut self.events);
        self.out.header.origin_ns = origin_ns;
        let tick = self.out.header.tick;
        self.state_pub.put(&self.out)?;
        self.health.output(&self.out.header);
        for ack in &self.events.acks {
            eprintln!(
                "[footstep] tick {tick} command {} {:?}: {:?}",
                ack.id, ack.requested, ack.outcome
            );
            self.ack_pub.put(ack)?;
        }
        for e in malformed {
            let ack = CommandAck {
                header: Header::new(&self.robot, tick, self.dt, origin_ns),
                id: 0,
                requested: None,
                outcome: AckOutcome::Refused { reason: format!("malformed command: {e}") },
                effective_step: 0,
            };
            eprintln!("[footstep] tick {tick}: malformed command refused: {e}");
            self.ack_pub.put(&ack)?;
        }
        if let Some(l) = self.events.landing {
            eprintln!("[footstep] step {} landed ({:?}) at tick {}", l.step, l.side, l.tick);
        }
        self.snapshot.header.clone_from(&self.out.header);
        self.fs.snapshot(&mut self.snapshot.state);
        self.snapshot_pub.put(&self.snapshot)?;
        self.published = Some(tick);
        if self.awaits {
            self.unclosed.push_back(self.out.clone());
        }
        Ok(())
    }

    /// The chain answered tick `t`: it and every earlier tick are closed.
    fn closed(&mut self, t: u64) {
        while self.unclosed.front().is_some_and(|g| g.header.tick <= t) {
            self.unclosed.pop_front();
        }
    }

    /// The chain has not answered for `waited`: report it and send the unanswered ticks again.
    fn resend_unanswered(&mut self, waited: Duration) -> Result<()> {
        self.health.set_degraded(Some(format!(
            "ticks {}..={} not answered after {} ms: sent again",
            self.unclosed.front().map_or(0, |g| g.header.tick),
            self.published.unwrap_or(0),
            waited.as_millis()
        )));
        self.resend()
    }

    /// Send the unanswered ticks again, in order (a restarted peer picks the chain up from
    /// them; the others answer what they already did from their last output).
    fn resend(&mut self) -> Result<()> {
        for g in &self.unclosed {
            self.state_pub.put(g)?;
        }
        Ok(())
    }
}

async fn run(args: Args) -> Result<()> {
    let stack = args.stack.load()?;
    let robot = stack.robot.name.clone();
    let dt = stack.gait.dt;
    let geometry = RobotModel::load(&stack.robot, &stack.robot_path)?.gait_geometry();
    let model = GaitModel::new(stack.gait.clone(), geometry, &stack.lateral)
        .with_multibody(stack.robot.multibody.clone());
    let session = args.node.open().await?;

    // Resume from the last snapshot if the cache has one of this robot and model.
    let snapshot_key = keys::SNAPSHOT.key(&robot);
    let previous =
        wpg_node::last_value::<Snapshot>(&session, &snapshot_key, Duration::from_millis(300))
            .await?;
    let (fs, resumed) = match previous {
        Some(s) if s.format == SNAPSHOT_FORMAT => match Footstep::restore(&s.state, &robot, &model)
        {
            Ok(fs) => {
                eprintln!("[footstep] resuming after tick {} from the last snapshot", fs.tick());
                let t = fs.tick();
                (fs, Some(t))
            }
            Err(e) => {
                eprintln!("[footstep] not resuming: {e}; starting fresh");
                (Footstep::new(&robot, model)?, None)
            }
        },
        _ => (Footstep::new(&robot, model)?, None),
    };
    let mut out = fs.empty_state();
    let mut unclosed = VecDeque::new();
    if resumed.is_some() {
        if let Some(g) = wpg_node::last_value::<GaitState>(
            &session,
            &keys::GAIT_STATE.key(&robot),
            Duration::from_millis(300),
        )
        .await?
        {
            // The chain may not have answered it before the restart: it is sent again.
            unclosed.push_back(g.clone());
            out = g;
        }
    }
    let commands = Sub::<Command>::declare(&session, keys::COMMAND.key(&robot)).await?;
    let clock = match args.clock {
        Clock::External => Some(Sub::<Tick>::declare(&session, keys::CLOCK.key(&robot)).await?),
        Clock::Internal => None,
    };
    let done = match args.await_output {
        AwaitOutput::Joints => {
            Done::Joints(Sub::declare(&session, keys::JOINTS.key(&robot)).await?)
        }
        AwaitOutput::Reference => {
            Done::Reference(Sub::declare(&session, keys::REFERENCE.key(&robot)).await?)
        }
        AwaitOutput::None => Done::None,
    };
    let needed: Vec<Service> = match args.await_output {
        AwaitOutput::Joints => vec![Service::Sync, Service::Lateral, Service::Wbik],
        AwaitOutput::Reference => vec![Service::Sync, Service::Lateral],
        AwaitOutput::None => vec![],
    };
    let mut peers = PeerWatch::start(&session, &robot).await?;
    let mut node = Node {
        robot: robot.clone(),
        dt,
        snapshot: Snapshot {
            header: Header::new(&robot, 0, dt, 0),
            service: Service::Footstep.name().to_owned(),
            format: SNAPSHOT_FORMAT,
            state: Vec::with_capacity(4096),
        },
        fs,
        out,
        events: TickEvents::default(),
        state_pub: Pub::declare(&session, keys::GAIT_STATE.key(&robot)).await?,
        ack_pub: Pub::declare(&session, keys::ACK.key(&robot)).await?,
        snapshot_pub: Pub::declare(&session, snapshot_key).await?,
        commands,
        health: Health::new(&session, &robot, Service::Footstep, dt).await?,
        published: resumed,
        awaits: !matches!(done, Done::None),
        unclosed,
    };
    let _token = wpg_node::announce(&session, &robot, Service::Footstep).await?;
    eprintln!(
        "[footstep] {robot}: {:.0} Hz, {:?} clock, a tick closes on {:?}; h = {:.4} m ankle→CoM, h_com = {:.4} m",
        1.0 / dt,
        args.clock,
        args.await_output,
        node.fs.model().h_sag,
        node.fs.model().h_com
    );

    let resend = Duration::from_millis(args.resend_ms);
    let in_flight = args.in_flight;
    let period = Duration::from_secs_f64(dt);
    let mut schedule: Option<(Instant, u64)> = None;
    // Newest external clock tick not yet run: (tick, origin stamp).
    let mut pending_clock: Option<(u64, u64)> = None;
    let shutdown = wpg_node::shutdown_signal();
    tokio::pin!(shutdown);
    'ticks: loop {
        // 1. The chain must have closed the last tick, and every needed peer must be there.
        loop {
            let missing = peers.missing(&needed);
            if !missing.is_empty() {
                let names: Vec<_> = missing.iter().map(|s| s.name()).collect();
                node.health.set_degraded(Some(format!(
                    "holding the walk at tick {}: {} not alive",
                    node.published.map_or("-".into(), |t| t.to_string()),
                    names.join(", ")
                )));
                schedule = None;
                tokio::select! {
                    _ = peers.changed() => {},
                    _ = tokio::time::sleep(Duration::from_secs(1)) => {},
                    _ = &mut shutdown => break 'ticks,
                }
                node.health.maybe_report()?;
                if peers.missing(&needed).is_empty() {
                    node.resend()?;
                }
                continue;
            }
            // Answers that already arrived.
            while let Some(t) = done.try_next() {
                node.closed(t);
            }
            if (node.unclosed.len() as u64) < in_flight {
                break;
            }
            tokio::select! {
                t = done.next() => {
                    if let Some(t) = t {
                        node.closed(t);
                    }
                }
                _ = tokio::time::sleep(resend) => {
                    node.resend_unanswered(resend)?;
                    schedule = None;
                }
                _ = peers.changed() => {},
                _ = &mut shutdown => break 'ticks,
            }
        }
        if node.health.degraded().is_some() {
            node.health.set_degraded(None);
        }
        let next = node.published.map_or(0, |t| t + 1);

        // 2. When to issue it.
        let origin_ns = match &clock {
            None => {
                let (start, first) = *schedule.get_or_insert((Instant::now(), next));
                let deadline = start + period * (next - first) as u32;
                let now = Instant::now();
                if now > deadline + period {
                    node.health.late += 1;
                }
                tokio::select! {
                    _ = tokio::time::sleep_until(deadline) => {},
                    _ = &mut shutdown => break 'ticks,
                }
                now_ns()
            }
            Some(clock) => loop {
                if let Some((t, origin)) = pending_clock {
                    if t >= next {
                        if t == next {
                            pending_clock = None;
                        } else {
                            eprintln!(
                                "[footstep] clock is at tick {t}, generator at {next}: catching up"
                            );
                        }
                        break origin;
                    }
                }
                let unanswered = !node.unclosed.is_empty();
                tokio::select! {
                    t = clock.recv() => match t {
                        None => break 'ticks,
                        Some(Err(e)) => {
                            node.health.set_degraded(Some(format!("undecodable clock tick: {e}")))
                        }
                        Some(Ok(t)) => {
                            node.health.observe(&t.header);
                            pending_clock = Some((t.header.tick, t.header.origin_ns));
                        }
                    },
                    t = done.next() => {
                        if let Some(t) = t {
                            node.closed(t);
                        }
                    }
                    // The clock may be waiting for an answer a lost peer never gave.
                    _ = tokio::time::sleep(resend), if unanswered => node.resend_unanswered(resend)?,
                    _ = peers.changed() => {
                        if !peers.missing(&needed).is_empty() {
                            continue 'ticks;
                        }
                    }
                    _ = &mut shutdown => break 'ticks,
                }
            },
        };
        if clock.is_none() {
            node.health.observe(&Header::new(&robot, next, dt, 0));
        }
        node.tick(origin_ns).await?;
        node.health.maybe_report()?;
    }
    drop(node);
    session.close().await.map_err(|e| anyhow!("closing the session: {e}"))?;
    Ok(())
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> ExitCode {
    wpg_node::exit_code(Service::Footstep, run(Args::parse()).await)
}
