//! Per-tick whole-body IK time on the synthetic stepping trajectory (0.35 m/s, 0.28 m stride,
//! ±2 cm sway, 5 cm clearance, 100 Hz), all four levels of eq. 14 with joint position and
//! velocity limits, every solver side by side. Run: `cargo bench -p wpg-wbik --bench ik`
//! (add `--features osqp` where osqp-sys builds).

#[path = "../tests/common/mod.rs"]
mod common;

use std::time::{Duration, Instant};

use common::Stepping;
use wpg_common::config::{IkConfig, IkSolver};
use wpg_common::msgs::IkStatus;
use wpg_model::RobotModel;
use wpg_model::test_support::shipped_robot;
use wpg_wbik::WholeBodyIk;

const TICKS: u64 = 2400;
const WARMUP: u64 = 40;
const DT: f64 = 0.01;

struct Row {
    robot: String,
    solver: IkSolver,
    median: Duration,
    p99: Duration,
    max: Duration,
    passes: f64,
    feet: f64,
    com: f64,
    degraded: usize,
}

fn measure(robot: &str, model: &RobotModel, ik: &IkConfig) -> Row {
    let traj = Stepping::paper(model.gait_geometry(), DT);
    let references: Vec<_> = (1..=TICKS + WARMUP).map(|t| traj.reference(t)).collect();
    let mut solver = WholeBodyIk::new(model, ik).expect("IK set-up");
    let mut times = Vec::with_capacity(TICKS as usize);
    let (mut passes, mut feet, mut com, mut degraded) = (0u64, 0.0f64, 0.0f64, 0);
    for (i, reference) in references.iter().enumerate() {
        let start = Instant::now();
        let r = solver.solve(model, reference, DT);
        let elapsed = start.elapsed();
        if i as u64 >= WARMUP {
            times.push(elapsed);
            passes += u64::from(r.passes);
            feet = feet.max(r.errors.feet_position);
            com = com.max(r.errors.com);
            degraded += usize::from(r.status != IkStatus::Ok);
        }
    }
    times.sort();
    let at = |q: f64| times[((times.len() - 1) as f64 * q).round() as usize];
    Row {
        robot: robot.to_owned(),
        solver: ik.solver,
        median: at(0.5),
        p99: at(0.99),
        max: *times.last().unwrap_or(&Duration::ZERO),
        passes: passes as f64 / times.len() as f64,
        feet,
        com,
        degraded,
    }
}

fn main() {
    let mut solvers = vec![IkSolver::Nullspace, IkSolver::Clarabel];
    if cfg!(feature = "osqp") {
        solvers.push(IkSolver::Osqp);
    }
    let mut rows = Vec::new();
    let (config, model) = shipped_robot("humanoid28");
    for &solver in &solvers {
        rows.push(measure("humanoid28", &model, &IkConfig { solver, ..config.ik.clone() }));
    }
    let (config, model) = shipped_robot("strider31");
    rows.push(measure("strider31", &model, &config.ik));

    println!();
    println!(
        "whole-body IK per tick, {TICKS} ticks of stepping at 100 Hz (after {WARMUP} warm-up ticks)"
    );
    println!(
        "{:<11} {:<10} {:>11} {:>11} {:>11} {:>7} {:>12} {:>12} {:>9}",
        "robot",
        "solver",
        "median [µs]",
        "p99 [µs]",
        "max [µs]",
        "passes",
        "feet err [m]",
        "CoM err [m]",
        "degraded"
    );
    for r in &rows {
        println!(
            "{:<11} {:<10} {:>11.1} {:>11.1} {:>11.1} {:>7.2} {:>12.1e} {:>12.1e} {:>9}",
            r.robot,
            format!("{:?}", r.solver).to_lowercase(),
            r.median.as_secs_f64() * 1e6,
            r.p99.as_secs_f64() * 1e6,
            r.max.as_secs_f64() * 1e6,
            r.passes,
            r.feet,
            r.com,
            r.degraded
        );
    }
    println!(
        "anchor: OpenSoT 4-level stack on the 29+6-DoF COMAN, one QP pass: ~250-300 µs per solve"
    );
    println!("target: median < 100 µs");
}
