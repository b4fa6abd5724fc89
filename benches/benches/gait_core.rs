//! Per-tick cost of the gait core (footstep + sync + lateral, no IK) in steady walking, at
//! 100 Hz with N = 200 and at 1 kHz with N = 2000 (2 s horizon), side by side with the
//! paper's procedure taken literally: the same chain with a lateral controller that
//! assembles, factors and solves the KKT system of eq. 11 every tick.
//!
//! `cargo bench -p wpg-benches --bench gait_core`

use std::hint::black_box;

use wpg::offline::Pipeline;
use wpg_benches::interleaved_medians;
use wpg_common::config::{Scenario, Stack};
use wpg_common::msgs::{Command, CommandKind, LateralInput};
use wpg_footstep::{Footstep, GaitModel, TickEvents};
use wpg_lateral::{ResolvingController, compose};
use wpg_sync::Synchronizer;

/// The gait core with the re-solving lateral controller.
struct Baseline {
    footstep: Footstep,
    sync: Synchronizer,
    lateral: ResolvingController,
    gait: wpg_common::msgs::GaitState,
    input: LateralInput,
    reference: wpg_common::msgs::CartesianRef,
    events: TickEvents,
}

impl Baseline {
    fn new(stack: &Stack, geometry: wpg_common::robot::GaitGeometry) -> Self {
        let h_com = geometry.h_com();
        let footstep = Footstep::new(
            &stack.robot.name,
            GaitModel::new(stack.gait.clone(), geometry.clone(), &stack.lateral),
        )
        .unwrap();
        let home_com = [geometry.home_com[0], geometry.home_com[1]];
        let lateral =
            ResolvingController::new(&stack.lateral, stack.gait.dt, h_com, home_com).unwrap();
        let sync = Synchronizer::new(stack.lateral.horizon);
        let gait = footstep.empty_state();
        let input = LateralInput::empty(gait.header.clone(), gait.sagittal.clone(), sync.horizon());
        let reference =
            wpg_common::msgs::CartesianRef::empty(gait.header.clone(), gait.sagittal.clone());
        Baseline { footstep, sync, lateral, gait, input, reference, events: TickEvents::default() }
    }

    fn tick(&mut self, cmds: &[Command]) {
        self.footstep.next_tick(cmds, &mut self.gait, &mut self.events);
        self.sync.preview(&self.gait, &mut self.input).unwrap();
        let l = self.lateral.update(&self.input.window).unwrap();
        compose(&self.input, &l, &Default::default(), &mut self.reference);
    }
}

fn stack_at(rate_hz: u32) -> Stack {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut s = Scenario::load(&root.join("config/scenarios/paper_fig10.toml")).unwrap().stack;
    let scale = rate_hz / 100;
    s.gait.dt = 1.0 / f64::from(rate_hz);
    s.gait.step_ticks *= scale;
    s.gait.ds_ticks *= scale;
    s.gait.shift_ticks *= scale;
    s.lateral.horizon *= scale;
    s
}

fn main() {
    // The re-solve baseline is the paper's procedure on one core, like the rest of the chain.
    faer::set_global_parallelism(faer::Par::Seq);
    let start = Command { robot: String::new(), id: 1, kind: CommandKind::Start };
    println!(
        "gait core per tick (footstep + sync + lateral), steady walking, medians over interleaved batches"
    );
    println!(
        "{:>8} {:>6} {:>16} {:>22} {:>10}",
        "rate", "N", "ours [ns/tick]", "KKT re-solve [ns/tick]", "ratio"
    );
    for (rate, batches, per_batch, base_per_batch) in [(100u32, 31, 2000, 4), (1000, 11, 2000, 1)] {
        let stack = stack_at(rate);
        let body = wpg::robot::RobotBody::load(&stack.robot, &stack.robot_path).unwrap();
        let geometry = body.gait_geometry().unwrap();
        let start = Command { robot: stack.robot.name.clone(), ..start.clone() };
        let mut ours = Pipeline::new(
            &stack.robot.name,
            stack.gait.clone(),
            &stack.lateral,
            geometry.clone(),
            stack.robot.multibody.clone(),
        )
        .unwrap();
        let mut base = Baseline::new(&stack, geometry);
        // Into steady walking: start, weight shift and a few steps.
        let warm = u64::from(stack.gait.shift_ticks + 4 * stack.gait.step_ticks);
        ours.tick(std::slice::from_ref(&start)).unwrap();
        base.tick(std::slice::from_ref(&start));
        for _ in 0..warm {
            ours.tick(&[]).unwrap();
            base.tick(&[]);
        }
        let mut a = || {
            black_box(ours.tick(&[]).unwrap());
        };
        let mut b = || {
            base.tick(&[]);
            black_box(&base.reference);
        };
        let m = interleaved_medians(&mut [(&mut a, per_batch), (&mut b, base_per_batch)], batches);
        println!(
            "{:>6}Hz {:>6} {:>16.0} {:>22.0} {:>10.0}",
            rate,
            stack.lateral.horizon,
            m[0],
            m[1],
            m[1] / m[0]
        );
    }
}
