//! The pipeline's stages wired into one process: [`build`] starts the stages named (in
//! data-flow order, each handing its output to the next one here), subscribes a chain head
//! whose producer runs elsewhere to its input key, and returns the footstep stage's runner,
//! when it runs here, for the tick scheduler. The `wpg-stages` binary adds the scheduler and
//! the command line; the allocation test drives the same chain tick by tick.

use std::sync::{Arc, Mutex};

use anyhow::Result;
use clap::ValueEnum;
use wpg_common::config::Stack;
use wpg_common::keys::{self, Service};
use wpg_common::msgs::{CartesianRef, GaitState, LateralInput};
use wpg_footstep::{FootstepStage, GaitModel};
use wpg_lateral::{LateralStage, PreviewController};
use wpg_model::RobotModel;
use wpg_node::runtime::{Runner, RunnerOptions, Sink, feed};
use wpg_node::zenoh::Session;
use wpg_node::zenoh::pubsub::Subscriber;
use wpg_sync::SyncStage;
use wpg_wbik::{IkStage, WholeBodyIk};

/// A stage of the pipeline, in data-flow order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, ValueEnum)]
pub enum StageName {
    Footstep,
    Sync,
    Lateral,
    Wbik,
}

/// The stages of one process, started.
pub struct Chain {
    /// The head of the chain when the footstep stage runs here (ticks go in there).
    pub footstep: Option<Runner<FootstepStage>>,
    /// Subscriptions feeding a chain head whose producer runs in another process.
    pub fed: Vec<Subscriber<()>>,
}

/// An in-process sink, or `None` when the next stage runs elsewhere.
type Next<M> = Option<Box<dyn Sink<M>>>;

/// Start `stages` of `stack` on `session`.
pub async fn build(
    session: &Session,
    stack: &Stack,
    stages: &[StageName],
    options: RunnerOptions,
) -> Result<Chain> {
    let robot = stack.robot.name.clone();
    let dt = stack.gait.dt;
    let has = |s: StageName| stages.contains(&s);
    let model = RobotModel::load(&stack.robot, &stack.robot_path)?;
    for notice in model.notices() {
        eprintln!("[stages] {}: {notice}", stack.robot.name);
    }
    let geometry = model.gait_geometry();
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
        wbik = Some(Box::new(Runner::start(session, &robot, dt, stage, None, options).await?));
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
        lateral = Some(Box::new(Runner::start(session, &robot, dt, stage, next, options).await?));
    } else if let Some(head) = wbik.take() {
        let head = Arc::new(Mutex::new(head));
        fed.push(feed(session, keys::REFERENCE.key(&robot), head, Service::Wbik).await?);
    }
    let mut sync: Next<GaitState> = None;
    if has(StageName::Sync) {
        let stage = SyncStage::new(&robot, dt, stack.lateral.horizon);
        let next = lateral.take();
        sync = Some(Box::new(Runner::start(session, &robot, dt, stage, next, options).await?));
    } else if let Some(head) = lateral.take() {
        let head = Arc::new(Mutex::new(head));
        fed.push(feed(session, keys::PREVIEW.key(&robot), head, Service::Lateral).await?);
    }
    if !has(StageName::Footstep) {
        if let Some(head) = sync.take() {
            let head = Arc::new(Mutex::new(head));
            fed.push(feed(session, keys::GAIT_STATE.key(&robot), head, Service::Sync).await?);
        }
        return Ok(Chain { footstep: None, fed });
    }
    let gait = GaitModel::new(stack.gait.clone(), geometry, &stack.lateral)
        .with_multibody(stack.robot.multibody.clone());
    let stage = FootstepStage::new(&robot, gait)?;
    eprintln!(
        "[footstep] {robot}: {:.0} Hz; h = {:.4} m ankle→CoM, h_com = {:.4} m",
        1.0 / dt,
        stage.footstep().model().h_sag,
        stage.footstep().model().h_com
    );
    let next = sync.take();
    let footstep = Runner::start(session, &robot, dt, stage, next, options).await?;
    Ok(Chain { footstep: Some(footstep), fed })
}
