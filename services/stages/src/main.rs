//! `wpg-stages`: one process of the pipeline, hosting any of its stages — footstep, sync,
//! lateral, wbik — on one Zenoh session. `--stages footstep,sync,lateral,wbik` is the whole
//! generator in one process; `--stages lateral,wbik` the body half of a split deployment. The
//! compose file decides which stages share a process (`process = "…"`); the algorithms are
//! the libraries', the wiring the runtime's (`wpg_node::runtime`): this file only builds the
//! stages from the configuration and connects them.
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
use wpg_common::msgs::{CartesianRef, GaitState, JointState, LateralInput};
use wpg_footstep::{FootstepStage, GaitModel};
use wpg_lateral::{LateralStage, PreviewController};
use wpg_model::RobotModel;
use wpg_node::runtime::{Driver, Runner, RunnerOptions, Sink, feed};
use wpg_node::scheduler::{Scheduler, SchedulerConfig, Source};
use wpg_node::{Health, NodeArgs, PeerWatch, StackArgs, Sub};
use wpg_sync::SyncStage;
use wpg_wbik::{IkStage, WholeBodyIk};

/// A stage of the pipeline, in data-flow order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, ValueEnum)]
enum StageName {
    Footstep,
    Sync,
    Lateral,
    Wbik,
}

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
    /// At exit, write the chain latency of each tick (issue → answer) [µs], one per line.
    #[arg(long, value_name = "FILE")]
    latency_log: Option<PathBuf>,
}

/// An in-process sink, or `None` when the next stage runs elsewhere.
type Next<M> = Option<Box<dyn Sink<M>>>;

async fn run(args: Args) -> Result<()> {
    let stack = args.stack.load()?;
    let robot = stack.robot.name.clone();
    let dt = stack.gait.dt;
    let has = |s: StageName| args.stages.contains(&s);
    let model = RobotModel::load(&stack.robot, &stack.robot_path)?;
    let geometry = model.gait_geometry();
    let session = args.node.open().await?;
    let options = RunnerOptions { depth: args.in_flight as usize + 1, ..Default::default() };
    // Subscriptions of chain heads whose producer runs elsewhere.
    let mut fed = Vec::new();

    // From the end of the pipeline: each stage gets the next one as its in-process sink.
    let mut wbik: Next<CartesianRef> = None;
    if has(StageName::Wbik) {
        let ik = WholeBodyIk::new(&model, &stack.robot.ik)?;
        eprintln!(
            "[wbik] {robot}: {} joints, {:.2} kg, solver {:?}",
            model.joint_names().len(),
            model.mass(),
            stack.robot.ik.solver
        );
        let stage = IkStage::new(&robot, dt, model.clone(), ik);
        wbik = Some(Box::new(Runner::start(&session, &robot, dt, stage, None, options).await?));
    }
    let mut lateral: Next<LateralInput> = None;
    if has(StageName::Lateral) {
        let home = [geometry.home_com[0], geometry.home_com[1]];
        let controller = PreviewController::new(&stack.lateral, dt, geometry.h_com(), home)?;
        eprintln!(
            "[lateral] {robot}: h_com {:.4} m, N = {}, |λ|max = {:.4}",
            geometry.h_com(),
            stack.lateral.horizon,
            controller.model().spectral_radius()
        );
        let stage = LateralStage::new(&robot, dt, controller);
        let next = wbik.take();
        lateral = Some(Box::new(Runner::start(&session, &robot, dt, stage, next, options).await?));
    } else if let Some(head) = wbik.take() {
        fed.push(
            feed(&session, keys::REFERENCE.key(&robot), Arc::new(Mutex::new(head)), Service::Wbik)
                .await?,
        );
    }
    let mut sync: Next<GaitState> = None;
    if has(StageName::Sync) {
        let stage = SyncStage::new(&robot, dt, stack.lateral.horizon);
        let next = lateral.take();
        sync = Some(Box::new(Runner::start(&session, &robot, dt, stage, next, options).await?));
    } else if let Some(head) = lateral.take() {
        fed.push(
            feed(&session, keys::PREVIEW.key(&robot), Arc::new(Mutex::new(head)), Service::Lateral)
                .await?,
        );
    }
    if !has(StageName::Footstep) {
        if let Some(head) = sync.take() {
            fed.push(
                feed(
                    &session,
                    keys::GAIT_STATE.key(&robot),
                    Arc::new(Mutex::new(head)),
                    Service::Sync,
                )
                .await?,
            );
        }
        eprintln!("[stages] {robot}: {:?} up", args.stages);
        wpg_node::shutdown_signal().await;
        drop(fed);
        return session.close().await.map_err(|e| anyhow!("closing the session: {e}"));
    }

    // The footstep stage and the scheduler.
    let gait = GaitModel::new(stack.gait.clone(), geometry, &stack.lateral)
        .with_multibody(stack.robot.multibody.clone());
    let stage = FootstepStage::new(&robot, gait)?;
    eprintln!(
        "[footstep] {robot}: {:.0} Hz, {:?} clock, a tick closes on {:?}; h = {:.4} m ankle→CoM, h_com = {:.4} m",
        1.0 / dt,
        args.clock,
        args.await_output,
        stage.footstep().model().h_sag,
        stage.footstep().model().h_com
    );
    let next = sync.take();
    let footstep = Runner::start(&session, &robot, dt, stage, next, options).await?;
    let resumed = footstep.last_tick();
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
    let driver = Driver {
        scheduler: Scheduler::new(config, resumed.map_or(0, |t| t + 1), resumed),
        robot: robot.clone(),
        dt,
        head: Arc::new(Mutex::new(footstep)),
        local_answers: local,
        answers,
        clock,
        peers: PeerWatch::start(&session, &robot).await?,
        needed,
        health: Health::new(&session, &robot, Service::Clock, dt).await?,
        log_ticks: if args.latency_log.is_some() { 1_000_000 } else { 0 },
    };
    eprintln!("[stages] {robot}: {:?} up", args.stages);
    let log = driver.run(wpg_node::shutdown_signal()).await?;
    if let Some(path) = &args.latency_log {
        let text: String = log.latencies_us.iter().map(|us| format!("{us:.1}\n")).collect();
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    drop(fed);
    session.close().await.map_err(|e| anyhow!("closing the session: {e}"))?;
    Ok(())
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> ExitCode {
    match run(Args::parse()).await {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("[stages] error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
