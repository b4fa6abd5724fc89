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
use wpg_common::seq::{TickAction, tick_action};
use wpg_lateral::{PreviewController, compose};
use wpg_model::RobotModel;
use wpg_node::{Health, NodeArgs, Pub, StackArgs, Stage};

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

struct LateralStage {
    controller: PreviewController,
    /// Last tick processed and its output.
    last: Option<u64>,
    out: Option<CartesianRef>,
}

impl Stage for LateralStage {
    type Input = LateralInput;
    type Output = CartesianRef;

    fn handle(&mut self, msg: LateralInput, health: &mut Health) -> Option<&CartesianRef> {
        let tick = msg.header.tick;
        health.observe(&msg.header);
        match tick_action(self.last, tick) {
            TickAction::Skip => return None,
            TickAction::Resend => return self.out.as_ref(),
            TickAction::Process => {}
        }
        let cart_table = match self.controller.update(&msg.window) {
            Ok(l) => l,
            Err(e) => {
                health.set_degraded(Some(format!("tick {tick}: {e}; holding the last reference")));
                return None;
            }
        };
        let out = self
            .out
            .get_or_insert_with(|| CartesianRef::empty(msg.header.clone(), msg.sagittal.clone()));
        compose(&msg, &cart_table.pattern, &cart_table.compensation, out);
        self.last = Some(tick);
        health.set_degraded(None);
        Some(out)
    }
}

async fn run(args: Args) -> Result<()> {
    let stack = args.stack.load()?;
    let robot = stack.robot.name.clone();
    let geometry = RobotModel::load(&stack.robot, &stack.robot_path)?.gait_geometry();
    let home_com = [geometry.home_com[0], geometry.home_com[1]];
    let mut controller =
        PreviewController::new(&stack.lateral, stack.gait.dt, geometry.h_com(), home_com)?;
    let session = args.node.open().await?;
    let previous = wpg_node::last_value::<CartesianRef>(
        &session,
        &keys::REFERENCE.key(&robot),
        Duration::from_millis(300),
    )
    .await?;
    if let Some(r) = &previous {
        let state = |c: &wpg_common::msgs::CartTableState| {
            [0, 1].map(|a| [c.com[a], c.com_vel[a], c.com_acc[a]])
        };
        controller.set_state(state(&r.cart_table), state(&r.compensation))?;
        eprintln!(
            "[lateral] resuming after tick {} from the last published reference",
            r.header.tick
        );
    }
    eprintln!(
        "[lateral] {robot}: h_com {:.4} m, N = {}, |λ|max = {:.4}",
        geometry.h_com(),
        stack.lateral.horizon,
        controller.model().spectral_radius()
    );
    let output = Pub::<CartesianRef>::declare(&session, keys::REFERENCE.key(&robot)).await?;
    let health = Health::new(&session, &robot, Service::Lateral, stack.gait.dt).await?;
    let _token = wpg_node::announce(&session, &robot, Service::Lateral).await?;
    let stage =
        LateralStage { controller, last: previous.as_ref().map(|r| r.header.tick), out: previous };
    wpg_node::serve(&session, keys::PREVIEW.key(&robot), output, health, stage).await?;
    session.close().await.map_err(|e| anyhow!("closing the session: {e}"))?;
    Ok(())
}

#[tokio::main(flavor = "multi_thread", worker_threads = 1)]
async fn main() -> ExitCode {
    wpg_node::exit_code(Service::Lateral, run(Args::parse()).await)
}
