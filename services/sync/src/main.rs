//! `wpg-sync`: the synchronisation service. Subscribes to the footstep service's gait state,
//! publishes the lateral preview window with the sagittal reference (DESIGN §2). Stateless:
//! a restarted instance just goes on.

use std::process::ExitCode;

use anyhow::Result;
use clap::Parser;
use wpg_common::keys::{self, Service};
use wpg_common::msgs::{GaitState, LateralInput};
use wpg_common::seq::Continuity;
use wpg_node::{Health, NodeArgs, Pub, StackArgs, Sub};
use wpg_sync::Sync;

#[derive(Parser)]
#[command(
    name = "wpg-sync",
    version,
    about = "Hybrid WPG synchronisation service: alpha_lat and the ZMP preview window"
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
    let horizon = stack.lateral.horizon;
    let sync = Sync::new(horizon);
    let session = args.node.open().await?;
    let input = Sub::<GaitState>::declare(&session, keys::GAIT_STATE.key(&robot)).await?;
    let mut output = Pub::<LateralInput>::declare(&session, keys::PREVIEW.key(&robot)).await?;
    let mut health = Health::new(&session, &robot, Service::Sync, stack.gait.dt).await?;
    let _token = wpg_node::announce(&session, &robot, Service::Sync).await?;
    eprintln!("[sync] {robot}: N = {horizon}, waiting for {}", keys::GAIT_STATE.key(&robot));
    let mut out: Option<LateralInput> = None;
    loop {
        let msg = tokio::select! {
            m = input.recv() => m,
            _ = wpg_node::shutdown_signal() => break,
        };
        let Some(msg) = msg else { break };
        let gait = match msg {
            Ok(g) => g,
            Err(e) => {
                health.set_degraded(Some(format!("undecodable gait state: {e}")));
                continue;
            }
        };
        if health.observe(&gait.header) == Continuity::Reordered {
            continue;
        }
        let buf = out.get_or_insert_with(|| {
            LateralInput::empty(gait.header.clone(), gait.sagittal.clone(), horizon)
        });
        // Stateless: a repeated tick (the footstep service re-sending after a peer came
        // back) is recomputed to the same window and sent again.
        match sync.preview(&gait, buf) {
            Ok(()) => {
                output.put(buf).await?;
                health.output(&buf.header);
                if health
                    .degraded()
                    .is_some_and(|d| d.starts_with("undecodable") || d.starts_with("tick"))
                {
                    health.set_degraded(None);
                }
            }
            Err(e) => health.set_degraded(Some(format!("tick {}: {e}", gait.header.tick))),
        }
        health.maybe_report().await?;
    }
    session.close().await.map_err(|e| anyhow::anyhow!("closing the session: {e}"))?;
    Ok(())
}

#[tokio::main(flavor = "multi_thread", worker_threads = 1)]
async fn main() -> ExitCode {
    match run(Args::parse()).await {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("[sync] error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
