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
use wpg_common::wire;
use wpg_node::{Health, NodeArgs, Pub, StackArgs, Sub};
use wpg_wbik::{RobotModel, WholeBodyIk};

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

async fn run(args: Args) -> Result<()> {
    let stack = args.stack.load()?;
    let robot = stack.robot.name.clone();
    let dt = stack.gait.dt;
    let model = RobotModel::load(&stack.robot, &stack.robot_path)?;
    let mut ik = WholeBodyIk::new(&model, &stack.robot.ik)?;
    let session = args.node.open().await?;
    let mut last: Option<u64> = None;
    let mut cached: Option<JointState> = wpg_node::last_value::<JointState>(
        &session,
        &keys::JOINTS.key(&robot),
        Duration::from_millis(300),
    )
    .await?;
    if let Some(j) = &cached {
        ik.set_state(&model, &j.q, &j.base)?;
        last = Some(j.header.tick);
        eprintln!(
            "[wbik] resuming after tick {} from the last published joint state",
            j.header.tick
        );
    }
    let info = RobotInfo { robot: robot.clone(), joint_names: model.joint_names().to_vec(), dt };
    let info_bytes = wire::encode(&info);
    let info_key = keys::ROBOT_INFO.key(&robot);
    let _info_queryable = session
        .declare_queryable(info_key.clone())
        .callback(move |query| {
            let bytes = info_bytes.clone();
            let key = query.key_expr().clone().into_owned();
            tokio::spawn(async move {
                let _ = query.reply(key, bytes).encoding(wire::encoding::<RobotInfo>()).await;
            });
        })
        .await
        .map_err(|e| anyhow!("declaring the robot info queryable: {e}"))?;
    let input = Sub::<CartesianRef>::declare(&session, keys::REFERENCE.key(&robot)).await?;
    let mut output = Pub::<JointState>::declare(&session, keys::JOINTS.key(&robot)).await?;
    let mut health = Health::new(&session, &robot, Service::Wbik, dt).await?;
    let _token = wpg_node::announce(&session, &robot, Service::Wbik).await?;
    eprintln!(
        "[wbik] {robot}: {} joints, {:.2} kg, solver {:?}",
        model.joint_names().len(),
        model.mass(),
        stack.robot.ik.solver
    );
    let shutdown = wpg_node::shutdown_signal();
    tokio::pin!(shutdown);
    loop {
        let msg = tokio::select! {
            m = input.recv() => m,
            _ = &mut shutdown => break,
        };
        let Some(msg) = msg else { break };
        let reference = match msg {
            Ok(r) => r,
            Err(e) => {
                health.set_degraded(Some(format!("undecodable reference: {e}")));
                continue;
            }
        };
        let tick = reference.header.tick;
        health.observe(&reference.header);
        match last {
            Some(l) if tick == l => {
                if let Some(j) = &cached {
                    output.put(j).await?;
                }
                continue;
            }
            Some(l) if tick < l => continue,
            _ => {}
        }
        let joints = ik.solve(&model, &reference, dt).to_joint_state(reference.header.clone());
        match &joints.status {
            IkStatus::Ok => {
                if health.degraded().is_some() {
                    health.set_degraded(None);
                }
            }
            IkStatus::Degraded { reason } | IkStatus::Holding { reason } => {
                health.set_degraded(Some(reason.clone()));
            }
        }
        output.put(&joints).await?;
        health.output(&joints.header);
        cached = Some(joints);
        last = Some(tick);
        health.maybe_report().await?;
    }
    session.close().await.map_err(|e| anyhow!("closing the session: {e}"))?;
    Ok(())
}

#[tokio::main(flavor = "multi_thread", worker_threads = 1)]
async fn main() -> ExitCode {
    match run(Args::parse()).await {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("[wbik] error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
