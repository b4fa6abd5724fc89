//! Tracking of a synthetic stepping trajectory (the numbers of docs/design.md §3) on the shipped
//! robots.

mod common;

use common::Stepping;
use wpg_common::config::{IkConfig, IkSolver, RobotConfig};
use wpg_common::msgs::IkStatus;
use wpg_model::RobotModel;
use wpg_model::test_support::{biped, shipped_robot};
use wpg_wbik::WholeBodyIk;

/// Largest errors over a run.
#[derive(Debug, Default)]
struct Worst {
    feet_position: f64,
    feet_orientation: f64,
    com: f64,
    degraded: usize,
}

fn track(model: &RobotModel, ik: &IkConfig, ticks: u64) -> Worst {
    let dt = 0.01;
    let traj = Stepping::paper(model.gait_geometry(), dt);
    let mut solver = WholeBodyIk::new(model, ik).unwrap();
    let mut worst = Worst::default();
    let (lower, upper, vmax) =
        (model.position_lower(), model.position_upper(), model.velocity_limit());
    for tick in 1..=ticks {
        let r = solver.solve(model, &traj.reference(tick), dt);
        let e = &r.errors;
        worst.feet_position = worst.feet_position.max(e.feet_position);
        worst.feet_orientation = worst.feet_orientation.max(e.feet_orientation);
        worst.com = worst.com.max(e.com);
        if r.status != IkStatus::Ok {
            worst.degraded += 1;
        }
        if tick == 1 {
            let msg = r.to_joint_state(wpg_common::msgs::Header::new(model.name(), tick, dt, 0));
            assert_eq!((msg.q.len(), msg.status.clone()), (model.nq(), r.status.clone()));
        }
        for j in 0..model.nq() {
            assert!(lower[j] <= r.q[j] && r.q[j] <= upper[j], "joint {j} outside its limits");
            assert!(r.q_vel[j].abs() <= vmax[j], "joint {j} too fast");
        }
    }
    worst
}

fn assert_tracks(
    name: &str,
    config: &RobotConfig,
    model: &RobotModel,
    solver: IkSolver,
    ticks: u64,
) {
    let ik = IkConfig { solver, ..config.ik.clone() };
    let w = track(model, &ik, ticks);
    println!("{name} {solver:?}: {w:?}");
    assert!(
        w.feet_position < 1e-4,
        "{name} {solver:?}: feet position error {:e} m",
        w.feet_position
    );
    assert!(
        w.feet_orientation < 1e-4,
        "{name} {solver:?}: feet orientation error {:e} rad",
        w.feet_orientation
    );
    assert!(w.com < 1e-3, "{name} {solver:?}: CoM error {:e} m", w.com);
    assert_eq!(w.degraded, 0, "{name} {solver:?}: ticks not Ok");
}

#[test]
fn humanoid28_tracks_the_stepping_trajectory() {
    let (config, model) = shipped_robot("humanoid28");
    assert_tracks("humanoid28", &config, &model, config.ik.solver, 400);
}

#[test]
fn strider31_tracks_the_stepping_trajectory() {
    let (config, model) = shipped_robot("strider31");
    assert_tracks("strider31", &config, &model, config.ik.solver, 400);
}

#[test]
fn every_solver_tracks_on_humanoid28() {
    let (config, model) = shipped_robot("humanoid28");
    assert_tracks("humanoid28", &config, &model, IkSolver::Nullspace, 120);
    assert_tracks("humanoid28", &config, &model, IkSolver::Clarabel, 120);
    #[cfg(feature = "osqp")]
    assert_tracks("humanoid28", &config, &model, IkSolver::Osqp, 120);
}

#[test]
fn the_biped_fixture_tracks_too() {
    let (config, model) = biped();
    assert_tracks("biped", &config, &model, IkSolver::Nullspace, 200);
}

#[test]
fn the_stage_refuses_a_teleported_or_non_finite_reference_and_takes_the_next_real_one() {
    use wpg_common::stage::{Stage, StageIo};
    use wpg_wbik::{IkStage, MAX_TARGET_SPEED};
    let (config, model) = shipped_robot("humanoid28");
    let dt = 0.01;
    let traj = Stepping::paper(model.gait_geometry(), dt);
    let ik = WholeBodyIk::new(&model, &config.ik).unwrap();
    let mut stage = IkStage::new("humanoid28", dt, model, ik);
    let (mut io, mut out) = (StageIo::default(), stage.empty_output());
    for tick in 1..=120 {
        let real = traj.reference(tick);
        if tick == 50 {
            // The left sole 0.25 m up in one tick (25 m/s): the forged reference of issue 11.
            let mut forged = real.clone();
            forged.t_world_lsole.position[2] += 0.25;
            let e = stage.step(&forged, &mut io, &mut out).unwrap_err();
            assert!(e.0.contains("the left sole moves 0.2") && e.0.contains("in 0.010 s"), "{e}");
            assert!(0.25 / dt > MAX_TARGET_SPEED);
        }
        if tick == 60 {
            // A reference stamped 3 ticks ahead, the left sole 0.1 m up: over the 30 ms its
            // stamp claims that is 3.3 m/s, under the bound, but it came right after the last
            // (io.since_last = 0 s), so only one tick of time has passed: 10 m/s, refused.
            let mut forged = traj.reference(tick + 2);
            forged.t_world_lsole.position[2] += 0.1;
            io.since_last = Some(0.0);
            let e = stage.step(&forged, &mut io, &mut out).unwrap_err();
            assert!(e.0.contains("the left sole moves 0.1") && e.0.contains("in 0.010 s"), "{e}");
            assert!(0.1 / (3.0 * dt) < MAX_TARGET_SPEED && 0.1 / dt > MAX_TARGET_SPEED);
            io.since_last = None;
        }
        if tick == 80 {
            let mut forged = real.clone();
            forged.com[0] = f64::NAN;
            let e = stage.step(&forged, &mut io, &mut out).unwrap_err();
            assert!(e.0.contains("not finite"), "{e}");
        }
        // Every real reference is taken, the ones right after a refusal included.
        stage.step(&real, &mut io, &mut out).unwrap_or_else(|e| panic!("tick {tick}: {e}"));
        assert_eq!(out.header.tick, tick);
    }
    // A stage that starts afresh (no state, or its cached state refused) mid-walk: the
    // walk's reference is far from its home posture, so it holds; resumed from the last
    // joint state it takes the next reference.
    let (config, model) = shipped_robot("humanoid28");
    let ik = WholeBodyIk::new(&model, &config.ik).unwrap();
    let mut fresh = IkStage::new("humanoid28", dt, model, ik);
    let mut fresh_out = fresh.empty_output();
    let e = fresh.step(&traj.reference(120), &mut io, &mut fresh_out).unwrap_err();
    assert!(e.0.contains("from the posture the IK starts from"), "{e}");
    // Resumed from a cached posture of all zeros (a forged or corrupted cache: straight
    // legs, the soles 8.6 cm below the walk's) it holds too, and takes the real one after.
    let mut zeros = out.clone();
    zeros.q.iter_mut().for_each(|q| *q = 0.0);
    fresh.resume(&zeros, None).unwrap();
    let e = fresh.step(&traj.reference(121), &mut io, &mut fresh_out).unwrap_err();
    assert!(e.0.contains("from the posture the IK starts from"), "{e}");
    fresh.resume(&out, None).unwrap();
    fresh.step(&traj.reference(121), &mut io, &mut fresh_out).unwrap();
    stage.step(&traj.reference(121), &mut io, &mut out).unwrap();
    (fresh_out.solve_time_us, out.solve_time_us) = (0.0, 0.0); // wall-clock time
    assert_eq!(fresh_out, out, "resumed: the same joints as the uninterrupted stage");
}
