//! `wpg-wbik`: the whole-body IK service. Subscribes to the Cartesian reference, solves the
//! strict-priority stack of eq. 14 every tick and publishes joint positions and the floating
//! base pose (plus each level's error and the active limits) for the robot, a simulator or
//! Python. Answers queries for the joint names on `wpg/{robot}/wbik/info`.
//!
//! A restarted instance resumes from its last published joint state, fetched from the
//! launcher's last-value cache; without one it starts at the home posture.

use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Result, anyhow};
use clap::Parser;
use wpg_common::keys::{self, Service};
use wpg_common::msgs::{CartesianRef, IkStatus, JointState, RobotInfo};
use wpg_common::seq::{TickAction, tick_action};
use wpg_common::wire;
use wpg_model::RobotModel;
use wpg_node::{Health, NodeArgs, Pub, StackArgs, Stage};
use wpg_wbik::WholeBodyIk;

#[derive(Parser)]
#[command(
    name = "wpg-wbik",
    version,
    about = "Hybrid WPG whole-body IK: strict-priority stack with joint limits (eq. 14)"
)]
struct Args {
    #[command(flatten)]
    stack: StackArgs,
    #[command(flatten)]
    node: NodeArgs,
}

struct IkStage {
    model: RobotModel,
    ik: WholeBodyIk,
    dt: f64,
    /// Last tick processed and its output.
    last: Option<u64>,
    out: Option<JointState>,
}

impl Stage for IkStage {
    type Input = CartesianRef;
    type Output = JointState;

    fn handle(&mut self, reference: CartesianRef, health: &mut Health) -> Option<&JointState> {
        health.observe(&reference.header);
        match tick_action(self.last, reference.header.tick) {
            TickAction::Skip => return None,
            TickAction::Resend => return self.out.as_ref(),
            TickAction::Process => {}
        }
        let joints = self
            .ik
            .solve(&self.model, &reference, self.dt)
            .to_joint_state(reference.header.clone());
        match &joints.status {
            IkStatus::Ok => health.set_degraded(None),
            IkStatus::Degraded { reason } | IkStatus::Holding { reason } => {
                health.set_degraded(Some(reason.clone()))
            }
        }
        self.last = Some(reference.header.tick);
        Some(self.out.insert(joints))
    }
}

async fn run(args: Args) -> Result<()> {
    let stack = args.stack.load()?;
    let robot = stack.robot.name.clone();
    let dt = stack.gait.dt;
    let model = RobotModel::load(&stack.robot, &stack.robot_path)?;
    let mut ik = WholeBodyIk::new(&model, &stack.robot.ik)?;
    let session = args.node.open().await?;
    let previous = wpg_node::last_value::<JointState>(
        &session,
        &keys::JOINTS.key(&robot),
        Duration::from_millis(300),
    )
    .await?;
    if let Some(j) = &previous {
        ik.set_state(&model, &j.q, &j.base)?;
        eprintln!(
            "[wbik] resuming after tick {} from the last published joint state",
            j.header.tick
        );
    }
    let info = wire::encode(&RobotInfo {
        robot: robot.clone(),
        joint_names: model.joint_names().to_vec(),
        dt,
    });
    let _info = session
        .declare_queryable(keys::ROBOT_INFO.key(&robot))
        .callback(move |query| {
            let (bytes, key) = (info.clone(), query.key_expr().clone().into_owned());
            tokio::spawn(async move {
                let _ = query.reply(key, bytes).encoding(wire::encoding::<RobotInfo>()).await;
            });
        })
        .await
        .map_err(|e| anyhow!("declaring the robot info queryable: {e}"))?;
    eprintln!(
        "[wbik] {robot}: {} joints, {:.2} kg, solver {:?}",
        model.joint_names().len(),
        model.mass(),
        stack.robot.ik.solver
    );
    let output = Pub::<JointState>::declare(&session, keys::JOINTS.key(&robot)).await?;
    let health = Health::new(&session, &robot, Service::Wbik, dt).await?;
    let _token = wpg_node::announce(&session, &robot, Service::Wbik).await?;
    let stage =
        IkStage { model, ik, dt, last: previous.as_ref().map(|j| j.header.tick), out: previous };
    wpg_node::serve(&session, keys::REFERENCE.key(&robot), output, health, stage).await?;
    session.close().await.map_err(|e| anyhow!("closing the session: {e}"))?;
    Ok(())
}

#[tokio::main(flavor = "multi_thread", worker_threads = 1)]
async fn main() -> ExitCode {
    wpg_node::exit_code(Service::Wbik, run(Args::parse()).await)
}
