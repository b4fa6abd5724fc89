//! `wpg-stages`: one process of the pipeline, hosting any of its stages — footstep, sync,
//! lateral, wbik — on one Zenoh session. `--stages footstep,sync,lateral,wbik` is the whole
//! generator in one process; `--stages lateral,wbik` the body half of a split deployment. The
//! compose file decides which stages share a process (`process = "…"`); the algorithms are
//! the libraries', the wiring the runtime's (`wpg_node::runtime`), the chain of stages this
//! package's library's ([`wpg_stages::build`]): this file adds the tick scheduler and the
//! command line.
//!
//! Co-located stages hand each tick's message to each other in the process (and still publish
//! it on its key); a stage whose producer runs elsewhere subscribes to its input key. The
//! process that runs the footstep stage also runs the tick scheduler: the wall clock at the
//! gait's rate (`--clock internal`) or a simulator's ticks on `wpg/{robot}/clock/tick`
//! (`--clock external`), at most `--in-flight` ticks unanswered by the end of the chain.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{Context, Result, anyhow};
use clap::{Parser, ValueEnum};
use wpg_common::keys::{self, Service};
use wpg_common::msgs::{CartesianRef, JointState, WalkState};
use wpg_footstep::FootstepStage;
use wpg_node::runtime::{Deadman, Driver, Runner, RunnerOptions};
use wpg_node::scheduler::{Scheduler, SchedulerConfig, Source};
use wpg_node::{Health, NodeArgs, PeerWatch, StackArgs, Sub};
use wpg_stages::{Chain, StageName};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Clock {
    /// Wall clock at the gait's tick rate.
    Internal,
    /// Ticks published by a simulator or driver on wpg/{robot}/clock/tick.
    External,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum AwaitOutput {
    /// A tick is answered by the IK's joint positions.
    Joints,
    /// By the Cartesian reference (a deployment without the IK).
    Reference,
    /// Free-running: no flow control.
    None,
}

#[derive(Parser)]
#[command(name = "wpg-stages", version, about = "Hybrid WPG: pipeline stages in one process")]
struct Args {
    /// Stages to run in this process, comma-separated (they run in data-flow order).
    #[arg(long, value_enum, value_delimiter = ',', required = true)]
    stages: Vec<StageName>,
    #[command(flatten)]
    stack: StackArgs,
    #[command(flatten)]
    node: NodeArgs,
    /// Tick source (the process with the footstep stage).
    #[arg(long, value_enum, default_value = "internal")]
    clock: Clock,
    /// Pipeline output that answers a tick (flow control).
    #[arg(long = "await", value_enum, default_value = "joints")]
    await_output: AwaitOutput,
    /// Re-send the unanswered ticks when the chain has not answered for this long [ms].
    #[arg(long, default_value_t = 200)]
    resend_ms: u64,
    /// Ticks that may be unanswered at once (≥ 1; 1 is lockstep).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=64))]
    in_flight: u64,
    /// Run this process's threads under SCHED_FIFO at this priority (1-99): what keeps a
    /// 1 kHz chain's tail latency under the period on a loaded machine. Needs CAP_SYS_NICE
    /// (root, or an `rtprio` limit in /etc/security/limits.conf).
    #[arg(long, value_name = "PRIORITY", value_parser = clap::value_parser!(i32).range(1..=99))]
    rt_priority: Option<i32>,
    /// When no operator holds the walk (no lease alive): "stop" it with its stopping steps
    /// and refuse starts, or "off" (a bench).
    #[arg(long, value_name = "stop|off", default_value = "stop")]
    deadman: Deadman,
    /// The deadman's timeout [ms]: a holder whose last heartbeat is older no longer holds the
    /// walk, whatever link lease its session announced (200-2000).
    #[arg(long, value_name = "MS", default_value_t = wpg_node::runtime::DEADMAN_TIMEOUT_MS,
          value_parser = deadman_timeout_ms)]
    deadman_timeout_ms: u64,
    /// At exit, write each tick's chain latency (issue → answer) [µs] as `tick µs` lines,
    /// after a `# late N` line (ticks issued more than a period after their due time).
    #[arg(long, value_name = "FILE")]
    latency_log: Option<PathBuf>,
}

/// `--deadman-timeout-ms`, checked (`runtime::deadman_timeout`).
fn deadman_timeout_ms(s: &str) -> std::result::Result<u64, String> {
    let ms = s.parse::<u64>().map_err(|e| format!("{s:?}: {e}"))?;
    wpg_node::runtime::deadman_timeout(ms).map(|_| ms)
}

async fn run(args: Args) -> Result<()> {
    let stack = args.stack.load()?;
    let robot = stack.robot.name.clone();
    let dt = stack.gait.dt;
    let has = |s: StageName| args.stages.contains(&s);
    // `wpg up` names the user of each process (`--user svc-<process>`); by hand, the
    // all-in-one process's.
    let session = args.node.open(&wpg_node::auth::service_user("pipeline")).await?;
    let options = RunnerOptions {
        depth: args.in_flight as usize + 1,
        deadman: args.deadman,
        deadman_timeout: Duration::from_millis(args.deadman_timeout_ms),
        ..Default::default()
    };
    let Chain { footstep, fed } =
        wpg_stages::build(&session, &stack, &args.stages, options).await?;
    let Some(footstep) = footstep else {
        eprintln!("[stages] {robot}: {:?} up", args.stages);
        wpg_node::shutdown_signal().await;
        drop(fed);
        return session.close().await.map_err(|e| anyhow!("closing the session: {e}"));
    };
    // The tick scheduler.
    eprintln!(
        "[clock] {robot}: {:?} clock, a tick closes on {:?}, at most {} in flight",
        args.clock, args.await_output, args.in_flight
    );
    let last = footstep.last_tick();
    // A resumed head re-sends its last tick first (the chain answers it from its outputs);
    // one that started afresh after the cached ticks goes on with the next.
    let unanswered = last.filter(|_| footstep.resumed());
    // The chain answers in this process when every stage down to the answering one runs here.
    let (answer_stage, needed) = match args.await_output {
        AwaitOutput::Joints => {
            (Some(StageName::Wbik), vec![Service::Sync, Service::Lateral, Service::Wbik])
        }
        AwaitOutput::Reference => (Some(StageName::Lateral), vec![Service::Sync, Service::Lateral]),
        AwaitOutput::None => (None, vec![]),
    };
    let local = answer_stage.is_some_and(|last| {
        [StageName::Sync, StageName::Lateral, StageName::Wbik]
            .iter()
            .filter(|s| **s <= last)
            .all(|s| has(*s))
    });
    let answers: Option<Box<dyn wpg_node::runtime::AnswerSource>> = match (answer_stage, local) {
        (Some(StageName::Wbik), false) => {
            Some(Box::new(Sub::<JointState>::declare(&session, keys::JOINTS.key(&robot)).await?))
        }
        (Some(_), false) => Some(Box::new(
            Sub::<CartesianRef>::declare(&session, keys::REFERENCE.key(&robot)).await?,
        )),
        _ => None,
    };
    let config = SchedulerConfig {
        source: match args.clock {
            Clock::Internal => Source::Internal,
            Clock::External => Source::External,
        },
        period: Duration::from_secs_f64(dt),
        in_flight: answer_stage.map(|_| args.in_flight),
        resend_after: Duration::from_millis(args.resend_ms),
    };
    let clock = match args.clock {
        Clock::External => Some(Sub::declare(&session, keys::CLOCK.key(&robot)).await?),
        Clock::Internal => None,
    };
    let head = Arc::new(Mutex::new(footstep));
    let driver = Driver {
        scheduler: Scheduler::new(config, last.map_or(0, |t| t + 1), unanswered),
        robot: robot.clone(),
        dt,
        head: head.clone(),
        local_answers: local,
        answers,
        clock,
        peers: PeerWatch::start(&session, &robot).await?,
        needed,
        health: Health::new(&session, &robot, Service::Clock, dt).await?,
        log_ticks: if args.latency_log.is_some() { 1_000_000 } else { 0 },
    };
    eprintln!("[stages] {robot}: {:?} up", args.stages);
    let log = driver.run(stop_then_exit(head)).await?;
    if let Some(path) = &args.latency_log {
        let mut text = format!("# late {}\n", log.late);
        text.extend(log.ticks.iter().map(|(k, us)| format!("{k} {us:.1}\n")));
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    drop(fed);
    session.close().await.map_err(|e| anyhow!("closing the session: {e}"))?;
    Ok(())
}

/// How long a process asked to exit mid-walk keeps ticking for the walk's stopping steps
/// (below the launcher's 5 s grace before SIGKILL).
const STOP_BEFORE_EXIT: Duration = Duration::from_secs(4);
/// No tick for this long while stopping before exit: the clock is gone.
const NO_TICKS_TO_STOP_ON: Duration = Duration::from_millis(500);

/// Resolves when the process may exit: after SIGTERM or Ctrl-C (the launcher stopping, or
/// dying: its services get SIGTERM), once a walk in progress has gone through its normal
/// stopping steps, as if its last operator had let go (the ticks keep coming meanwhile), or
/// at once when no tick comes to stop on ([`NO_TICKS_TO_STOP_ON`], [`STOP_BEFORE_EXIT`]).
async fn stop_then_exit(head: Arc<Mutex<Runner<FootstepStage>>>) {
    wpg_node::shutdown_signal().await;
    let walking = || {
        let h = head.lock().unwrap_or_else(|p| p.into_inner());
        h.stage().footstep().state() != WalkState::Idle
    };
    if !walking() {
        return;
    }
    head.lock().unwrap_or_else(|p| p.into_inner()).release();
    eprintln!("[footstep] asked to exit mid-walk: stopping the walk first");
    let deadline = tokio::time::Instant::now() + STOP_BEFORE_EXIT;
    let last_tick = || head.lock().unwrap_or_else(|p| p.into_inner()).last_tick();
    let (mut tick, mut ticked) = (last_tick(), tokio::time::Instant::now());
    while walking() {
        let now = tokio::time::Instant::now();
        if last_tick() != tick {
            (tick, ticked) = (last_tick(), now);
        }
        // An external clock that stopped too (the simulator shutting down) gives nothing to
        // stop on: do not wait for it.
        if now > deadline || now - ticked > NO_TICKS_TO_STOP_ON {
            eprintln!("[footstep] exiting mid-walk at tick {tick:?}: no ticks to stop on");
            return;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    eprintln!("[footstep] standing: exiting");
}

/// Put the calling thread (and the threads it creates later) under SCHED_FIFO.
fn real_time(priority: i32) -> Result<()> {
    let param = libc::sched_param { sched_priority: priority };
    // SAFETY: `param` is a valid sched_param for the duration of the call.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
        let e = std::io::Error::last_os_error();
        return Err(anyhow!(
            "--rt-priority {priority}: SCHED_FIFO refused ({e}); it needs CAP_SYS_NICE (root, or \
             an rtprio limit in /etc/security/limits.conf)"
        ));
    }
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    // Before the runtime starts its threads, so they inherit the policy.
    let result = args.rt_priority.map_or(Ok(()), real_time).and_then(|()| {
        tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .context("starting the async runtime")?
            .block_on(run(args))
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("[stages] error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
