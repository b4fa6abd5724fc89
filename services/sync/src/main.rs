//! `wpg-sync`: the synchronisation service. Subscribes to the footstep service's gait state,
//! publishes the lateral preview window with the sagittal reference (DESIGN §2). Stateless:
//! a restarted instance just goes on, and a tick sent again is recomputed to the same window.

use std::process::ExitCode;

use anyhow::{Result, anyhow};
use clap::Parser;
use wpg_common::keys::{self, Service};
use wpg_common::msgs::{GaitState, LateralInput};
use wpg_common::seq::Continuity;
use wpg_node::{Health, NodeArgs, Pub, StackArgs, Stage};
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

struct SyncStage {
    sync: Sync,
    out: Option<LateralInput>,
}

impl Stage for SyncStage {
    type Input = GaitState;
    type Output = LateralInput;

    fn handle(&mut self, gait: GaitState, health: &mut Health) -> Option<&LateralInput> {
        if health.observe(&gait.header) == Continuity::Reordered {
            return None;
        }
        let horizon = self.sync.horizon();
        let out = self.out.get_or_insert_with(|| {
            LateralInput::empty(gait.header.clone(), gait.sagittal.clone(), horizon)
        });
        match self.sync.preview(&gait, out) {
            Ok(()) => {
                health.set_degraded(None);
                Some(out)
            }
            Err(e) => {
                health.set_degraded(Some(format!(
                    "gait state of tick {} refused: {e}",
                    gait.header.tick
                )));
                None
            }
        }
    }
}

async fn run(args: Args) -> Result<()> {
    let stack = args.stack.load()?;
    let robot = stack.robot.name.clone();
    let horizon = stack.lateral.horizon;
    let session = args.node.open().await?;
    let output = Pub::<LateralInput>::declare(&session, keys::PREVIEW.key(&robot)).await?;
    let health = Health::new(&session, &robot, Service::Sync, stack.gait.dt).await?;
    let _token = wpg_node::announce(&session, &robot, Service::Sync).await?;
    eprintln!("[sync] {robot}: N = {horizon}, waiting for {}", keys::GAIT_STATE.key(&robot));
    let stage = SyncStage { sync: Sync::new(horizon), out: None };
    wpg_node::serve(&session, keys::GAIT_STATE.key(&robot), output, health, stage).await?;
    session.close().await.map_err(|e| anyhow!("closing the session: {e}"))?;
    Ok(())
}

#[tokio::main(flavor = "multi_thread", worker_threads = 1)]
async fn main() -> ExitCode {
    wpg_node::exit_code(Service::Sync, run(Args::parse()).await)
}
