//! `wpg-lateral`: the lateral-plane service. Subscribes to the sync service's preview window,
//! runs one preview-control update per tick (eq. 12), joins the lateral CoM with the
//! sagittal reference and publishes the full Cartesian reference for the whole-body IK.
//!
//! A restarted instance resumes from its last published reference, fetched from the
//! launcher's last-value cache: the cart-table state [y, ẏ, ÿ] travels in every message.

use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Result, anyhow};
use clap::Parser;
use wpg_common::keys::{self, Service};
use wpg_common::msgs::{CartesianRef, LateralInput};
use wpg_lateral::PreviewController;
use wpg_node::{Health, NodeArgs, Pub, StackArgs, Sub};
use wpg_wbik::RobotModel;

#[derive(Parser)]
#[command(
    name = "wpg-lateral",
    version,
    about = "Hybrid WPG lateral plane: ZMP preview control (eq. 8-13)"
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
    let geometry = RobotModel::load(&stack.robot, &stack.robot_path)?.gait_geometry();
    let mut controller =
        PreviewController::new(&stack.lateral, stack.gait.dt, geometry.h_com(), 0.0)?;
    let session = args.node.open().await?;
    let mut last: Option<u64> = None;
    let mut cached: Option<CartesianRef> = wpg_node::last_value::<CartesianRef>(
        &session,
        &keys::REFERENCE.key(&robot),
        Duration::from_millis(300),
    )
    .await?;
    if let Some(r) = &cached {
        controller.set_state([r.lateral.y, r.lateral.y_vel, r.lateral.y_acc])?;
        last = Some(r.header.tick);
        eprintln!(
            "[lateral] resuming after tick {} from the last published reference",
            r.header.tick
        );
    }
    let input = Sub::<LateralInput>::declare(&session, keys::PREVIEW.key(&robot)).await?;
    let mut output = Pub::<CartesianRef>::declare(&session, keys::REFERENCE.key(&robot)).await?;
    let mut health = Health::new(&session, &robot, Service::Lateral, stack.gait.dt).await?;
    let _token = wpg_node::announce(&session, &robot, Service::Lateral).await?;
    eprintln!(
        "[lateral] {robot}: h_com {:.4} m, N = {}, |λ|max = {:.4}",
        geometry.h_com(),
        stack.lateral.horizon,
        controller.model().spectral_radius()
    );
    loop {
        let msg = tokio::select! {
            m = input.recv() => m,
            _ = wpg_node::shutdown_signal() => break,
        };
        let Some(msg) = msg else { break };
        let msg = match msg {
            Ok(m) => m,
            Err(e) => {
                health.set_degraded(Some(format!("undecodable preview input: {e}")));
                continue;
            }
        };
        let tick = msg.header.tick;
        health.observe(&msg.header);
        match last {
            // Already done (the chain is being re-driven after a peer came back): send again.
            Some(l) if tick == l => {
                if let Some(r) = &cached {
                    output.put(r).await?;
                }
                continue;
            }
            Some(l) if tick < l => continue,
            Some(l) if tick > l + 1 => {
                health.set_degraded(Some(format!(
                    "ticks {}..{} never arrived: the lateral state skipped them",
                    l + 1,
                    tick - 1
                )));
            }
            _ => {}
        }
        let lateral = match controller.update(&msg.window) {
            Ok(l) => l,
            Err(e) => {
                health.set_degraded(Some(format!("tick {tick}: {e}; holding the last reference")));
                continue;
            }
        };
        let r = cached
            .get_or_insert_with(|| CartesianRef::empty(msg.header.clone(), msg.sagittal.clone()));
        wpg_sync::compose(&msg, &lateral, r);
        output.put(r).await?;
        health.output(&r.header);
        last = Some(tick);
        if health.seq.lost == 0 && health.degraded().is_some() {
            health.set_degraded(None);
        }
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
            eprintln!("[lateral] error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
