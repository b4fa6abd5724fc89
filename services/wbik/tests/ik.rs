//! Behaviour of the strict-priority stack: hierarchy, limits, singularities, bad input.

mod common;

use common::{Stepping, home_reference};
use nalgebra::UnitQuaternion;
use wpg_common::config::{IkConfig, IkSolver, JointOverride, RobotConfig};
use wpg_common::msgs::{CartesianRef, IkStatus, TaskErrors};
use wpg_model::RobotModel;
use wpg_model::test_support::{Rng, random_posture, robot_config_path, shipped_robot};
use wpg_wbik::{IkResult, TASK_TOLERANCE, WholeBodyIk};

const DT: f64 = 0.01;

fn solvers() -> Vec<IkSolver> {
    let mut v = vec![IkSolver::Nullspace, IkSolver::Clarabel];
    if cfg!(feature = "osqp") {
        v.push(IkSolver::Osqp);
    }
    v
}

/// Agreement expected between runs of one solver \[m or rad\]: the tick's task tolerance (the
/// lower levels act in the higher ones' nullspace to first order; the passes of a tick remove
/// the second-order part down to it), plus the QP solvers' own tolerances.
fn tolerance(solver: IkSolver) -> f64 {
    match solver {
        IkSolver::Nullspace => TASK_TOLERANCE,
        IkSolver::Clarabel => 2.0 * TASK_TOLERANCE,
        IkSolver::Osqp => 1e-5,
    }
}

fn humanoid28_with(edit: impl FnOnce(&mut RobotConfig)) -> (RobotConfig, RobotModel) {
    let path = robot_config_path("humanoid28");
    let mut config: RobotConfig = wpg_common::config::load(&path).unwrap();
    edit(&mut config);
    let model = RobotModel::load(&config, &path).unwrap();
    (config, model)
}

fn waist_quat(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let q = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
    [q.i, q.j, q.k, q.w]
}

fn run(
    model: &RobotModel,
    ik: &IkConfig,
    posture: Option<&[f64]>,
    reference: &dyn Fn(usize) -> CartesianRef,
    ticks: usize,
) -> Vec<IkResult> {
    let mut solver = WholeBodyIk::new(model, ik).unwrap();
    if let Some(p) = posture {
        solver.set_posture_target(model, p).unwrap();
    }
    (0..ticks).map(|t| solver.solve(model, &reference(t), DT).clone()).collect()
}

fn higher_levels(e: &TaskErrors) -> [f64; 4] {
    [e.feet_position, e.feet_orientation, e.com, e.waist]
}

/// Runs the same reference with the lower levels idle (λ₃ = λ₄ = 0, no yaw-momentum row),
/// with a far posture target at λ₄ = 1, and with a torso task about another heading at λ₃ = 1.
/// Returns the idle run and the largest tick-by-tick differences of the level-1 errors and of
/// the level-2 errors between the runs.
fn check_hierarchy(
    reference: &dyn Fn(usize) -> CartesianRef,
    solver: IkSolver,
    ticks: usize,
) -> (Vec<IkResult>, [f64; 2]) {
    let (config, model) = shipped_robot("humanoid28");
    let idle = IkConfig {
        solver,
        gain_torso: 0.0,
        gain_posture: 0.0,
        yaw_momentum: false,
        ..config.ik.clone()
    };
    let far_posture = IkConfig { gain_posture: 1.0, ..idle.clone() };
    let torso = IkConfig { gain_torso: 1.0, ..idle.clone() };
    let far = random_posture(&model, &mut Rng::new(3));
    let base = run(&model, &idle, None, reference, ticks);
    let with_posture = run(&model, &far_posture, Some(&far), reference, ticks);
    let turned = |t: usize| {
        let mut r = reference(t);
        r.sagittal.heading = 0.7;
        r
    };
    let with_torso = run(&model, &torso, None, &turned, ticks);
    let mut worst = [0.0f64; 2];
    for t in 0..ticks {
        let a = higher_levels(&base[t].errors);
        for other in [&with_posture[t], &with_torso[t]] {
            let b = higher_levels(&other.errors);
            for k in 0..4 {
                worst[k / 2] = worst[k / 2].max((a[k] - b[k]).abs());
            }
        }
    }
    // The lower tasks did act: the far posture moved the joints, the torso task the torso.
    let moved = base[ticks - 1]
        .q
        .iter()
        .zip(&with_posture[ticks - 1].q)
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    // (OSQP's posture QP can hit its iteration limit in the saturated one-tick case: level 4
    // is then skipped, which the hierarchy allows.)
    let degenerate_qp = solver == IkSolver::Osqp && ticks == 1;
    assert!(moved > 0.05 || degenerate_qp, "{solver:?}: the posture task moved nothing ({moved})");
    assert!(
        with_posture[ticks - 1].errors.posture < base[ticks - 1].errors.posture.max(1e-9) + 10.0
    );
    let rolled = with_torso[ticks - 1]
        .q
        .iter()
        .zip(&base[ticks - 1].q)
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    assert!(rolled > 1e-5 || degenerate_qp, "{solver:?}: the torso task moved nothing ({rolled})");
    (base, worst)
}

#[test]
fn lower_levels_never_disturb_feet_com_and_waist() {
    let (_, model) = shipped_robot("humanoid28");
    let g = model.gait_geometry();
    let mut reference = home_reference(&g);
    reference.com = [g.home_com[0] + 0.005, g.home_com[1] + 0.01, g.home_com[2] - 0.01];
    reference.waist_orientation = waist_quat(0.0, 0.05, 0.1);
    for solver in solvers() {
        let (base, worst) = check_hierarchy(&|_| reference.clone(), solver, 15);
        println!(
            "{solver:?}: feasible reference, largest level-1 / level-2 differences {:.1e} / {:.1e}",
            worst[0], worst[1]
        );
        for (k, w) in worst.iter().enumerate() {
            assert!(
                *w <= tolerance(solver),
                "{solver:?}: lower levels changed level {} errors by {w:e}",
                k + 1
            );
        }
        // The waist error is not trivially zero: it decays by (1 − λ) per tick.
        assert!(base[5].errors.waist > 1e-2, "{:?}", base[5].errors);
    }
}

#[test]
fn lower_levels_never_disturb_an_unreachable_com() {
    let (_, model) = shipped_robot("humanoid28");
    let g = model.gait_geometry();
    // One tick towards a CoM 2 cm up and 2 cm forward at once: the joint velocity limits make
    // it unreachable within the tick, so level 2 ends in error. (Over many ticks the runs
    // drift to different postures, from which different CoM errors are reachable: the
    // hierarchy is a property of each tick.)
    let mut reference = home_reference(&g);
    reference.com[0] += 0.02;
    reference.com[2] += 0.02;
    for solver in solvers() {
        let (base, worst) = check_hierarchy(&|_| reference.clone(), solver, 1);
        let last = &base.last().unwrap().errors;
        println!(
            "{solver:?}: unreachable CoM {:.4} m off, largest level-1 / level-2 differences {:.1e} / {:.1e}",
            last.com, worst[0], worst[1]
        );
        assert!(last.com > 1e-3, "{solver:?}: the CoM was reachable after all: {last:?}");
        assert!(
            worst[0] <= tolerance(solver),
            "{solver:?}: lower levels changed the feet errors by {:e}",
            worst[0]
        );
        // An unmet level is untouched by the lower ones to first order only: their large steps
        // (here joints at 10 rad/s) change its residual at second order, by a few percent.
        assert!(
            worst[1] <= 0.05 * last.com,
            "{solver:?}: lower levels changed the CoM error by {:e}",
            worst[1]
        );
    }
}

#[test]
fn position_limits_are_constraints_and_reported() {
    // Narrow the left knee to [0, 0.75] (home 0.7) and ask for a 6 cm lower CoM.
    let (config, model) = humanoid28_with(|c| {
        c.joints.insert(
            "LKneeSag".into(),
            JointOverride { lower: None, upper: Some(0.75), velocity: None },
        );
    });
    let knee = model.joint_index("LKneeSag").unwrap();
    let g = model.gait_geometry();
    // Sinking at 0.3 m/s to 6 cm below home.
    let reference = |t: usize| {
        let mut r = home_reference(&g);
        r.com[2] -= (0.003 * t as f64).min(0.06);
        r
    };
    for solver in solvers() {
        let ik = IkConfig { solver, ..config.ik.clone() };
        let mut solver_state = WholeBodyIk::new(&model, &ik).unwrap();
        let mut reported = false;
        for t in 0..60 {
            let r = solver_state.solve(&model, &reference(t), DT);
            for j in 0..model.nq() {
                assert!(
                    r.q[j] >= model.position_lower()[j] && r.q[j] <= model.position_upper()[j],
                    "{solver:?}: joint {j} at {}",
                    r.q[j]
                );
                assert!(r.q_vel[j].abs() <= model.velocity_limit()[j]);
            }
            assert!(r.errors.feet_position < 1e-5, "{solver:?}: feet moved {:?}", r.errors);
            reported |= r.at_position_limit.contains(&(knee as u16));
        }
        let r = solver_state.result();
        assert!(
            r.q[knee] <= 0.75 && r.q[knee] > 0.74,
            "{solver:?}: the knee should be at its bound, is at {}",
            r.q[knee]
        );
        assert!(reported, "{solver:?}: the knee at its limit was not reported");
        match &r.status {
            IkStatus::Degraded { reason } => assert!(reason.starts_with("level 2"), "{reason}"),
            other => panic!("{solver:?}: expected Degraded, got {other:?}"),
        }
    }
}

#[test]
fn velocity_limits_are_constraints_and_reported() {
    // All joints limited to 0.3 rad/s; a 5 cm sideways CoM step needs more.
    let (config, model) = humanoid28_with(|c| {
        let names: Vec<String> = urdf_rs::read_file(
            wpg_model::resources::urdf_file(c, &robot_config_path("humanoid28")).unwrap(),
        )
        .unwrap()
        .joints
        .iter()
        .filter(|j| j.joint_type == urdf_rs::JointType::Revolute)
        .map(|j| j.name.clone())
        .collect();
        for n in names {
            c.joints.insert(n, JointOverride { lower: None, upper: None, velocity: Some(0.3) });
        }
    });
    let g = model.gait_geometry();
    let mut reference = home_reference(&g);
    reference.com[1] += 0.05;
    for solver in solvers() {
        let ik = IkConfig { solver, ..config.ik.clone() };
        let mut ik_state = WholeBodyIk::new(&model, &ik).unwrap();
        let r = ik_state.solve(&model, &reference, DT);
        assert!(!r.at_velocity_limit.is_empty(), "{solver:?}: no joint at its velocity limit");
        // The reason names the joints that held the CoM back (the first four, then a count).
        let IkStatus::Degraded { reason } = &r.status else {
            panic!("{solver:?}: expected Degraded, got {:?}", r.status)
        };
        let named = r.at_velocity_limit.iter().take(4).map(|&j| &model.joint_names()[j as usize]);
        let mut expected =
            format!("; at a velocity limit: {}", named.cloned().collect::<Vec<_>>().join(" "));
        if r.at_velocity_limit.len() > 4 {
            expected += &format!(" and {} more", r.at_velocity_limit.len() - 4);
        }
        assert!(
            reason.starts_with("level 2") && reason.ends_with(&expected),
            "{solver:?}: {reason}"
        );
        let mut q_prev = r.q.clone();
        for _ in 0..100 {
            let r = ik_state.solve(&model, &reference, DT);
            for (j, ((v, q), q0)) in r.q_vel.iter().zip(&r.q).zip(&q_prev).enumerate() {
                assert!(v.abs() <= 0.3, "{solver:?}: joint {j} at {v} rad/s");
                assert!(
                    (q - q0).abs() <= 0.3 * DT + 1e-15,
                    "{solver:?}: joint {j} stepped too far"
                );
            }
            assert!(r.errors.feet_position < 1e-5, "{solver:?}: feet {:?}", r.errors);
            q_prev.copy_from_slice(&r.q);
        }
        // Slowly, the CoM gets there.
        assert!(ik_state.result().errors.com < 1e-6, "{solver:?}: {:?}", ik_state.result().errors);
    }
}

fn all_finite(r: &IkResult) -> bool {
    r.q.iter()
        .chain(&r.q_vel)
        .chain(&r.base.position)
        .chain(&r.base.orientation)
        .all(|v| v.is_finite())
}

#[test]
fn com_out_of_reach_above_the_feet_degrades_gracefully() {
    // 0.3 m above home: the legs straighten to their knee limit (0) and stop there.
    let (config, model) = shipped_robot("humanoid28");
    // The same with knees allowed to overstretch: the straight leg is then a true singularity.
    let (_, free_knees) = humanoid28_with(|c| {
        for knee in ["LKneeSag", "RKneeSag"] {
            c.joints.insert(
                knee.into(),
                JointOverride { lower: Some(-1.0), upper: None, velocity: None },
            );
        }
    });
    for (label, model) in [("knee limits", &model), ("overstretching knees", &free_knees)] {
        let g = model.gait_geometry();
        // Rising at 0.5 m/s to 30 cm above home.
        let reference = |t: usize| {
            let mut r = home_reference(&g);
            r.com[2] += (0.005 * t as f64).min(0.3);
            r
        };
        for solver in solvers() {
            let ik = IkConfig { solver, ..config.ik.clone() };
            let mut ik_state = WholeBodyIk::new(model, &ik).unwrap();
            // The nullspace solver holds the feet to 0.1 mm and 0.1 mrad even in the ticks where
            // the legs hit straight (a second-order effect of the CoM task's steps, gone the
            // next tick). The cascaded QPs get degenerate there (many active bounds and equality
            // rows) and Clarabel stops early in some ticks: bounded, not as tight.
            // Through a true singularity (knees free to overstretch, the CoM task pulling the
            // legs back and forth across straight) single ticks miss the feet by up to ~3 mm,
            // corrected the next tick: bounded, never NaN.
            let feet_tolerance = match (solver, label) {
                (IkSolver::Nullspace, "knee limits") => 1e-4,
                (_, "knee limits") => 5e-3,
                _ => 1e-2,
            };
            let blamed = if (solver, label) == (IkSolver::Nullspace, "knee limits") {
                "level 2"
            } else {
                "level "
            };
            let mut level2 = 0;
            let mut worst_feet: f64 = 0.0;
            for tick in 0..150 {
                let r = ik_state.solve(model, &reference(tick), DT);
                assert!(all_finite(r), "{label} {solver:?}: non-finite output at tick {tick}");
                let feet = r.errors.feet_position.max(r.errors.feet_orientation);
                worst_feet = worst_feet.max(feet);
                assert!(
                    feet < feet_tolerance,
                    "{label} {solver:?} tick {tick}: feet {:?}",
                    r.errors
                );
                if tick >= 50 {
                    match &r.status {
                        IkStatus::Degraded { reason } => {
                            level2 += usize::from(reason.starts_with(blamed))
                        }
                        other => panic!(
                            "{label} {solver:?} tick {tick}: expected Degraded, got {other:?}"
                        ),
                    }
                }
            }
            let r = ik_state.result();
            assert!(level2 >= 80, "{label} {solver:?}: only {level2} of 100 ticks blame {blamed}");
            assert!(r.errors.com > 0.05, "{label} {solver:?}: CoM {:?}", r.errors);
            println!(
                "{label} {solver:?}: CoM {:.3} m short, feet at most {worst_feet:.1e}, status {:?}",
                r.errors.com, r.status
            );
        }
    }
}

#[test]
fn bad_input_holds_the_posture() {
    let (config, model) = shipped_robot("humanoid28");
    let traj = Stepping::paper(model.gait_geometry(), DT);
    let mut ik = WholeBodyIk::new(&model, &config.ik).unwrap();
    for tick in 1..=20 {
        ik.solve(&model, &traj.reference(tick), DT);
    }
    let before = ik.result().clone();
    let mut bad = traj.reference(21);
    bad.com[1] = f64::NAN;
    let mut non_unit = traj.reference(21);
    non_unit.t_world_rsole.orientation = [0.0, 0.0, 0.1, 0.9];
    let mut nan_heading = traj.reference(21);
    nan_heading.sagittal.heading = f64::INFINITY;
    for (what, reference, dt) in [
        ("com", &bad, DT),
        ("t_world_rsole", &non_unit, DT),
        ("heading", &nan_heading, DT),
        ("dt", &traj.reference(21), 0.0),
    ] {
        let r = ik.solve(&model, reference, dt);
        match &r.status {
            IkStatus::Holding { reason } => assert!(reason.contains(what), "{what}: {reason}"),
            other => panic!("{what}: expected Holding, got {other:?}"),
        }
        assert_eq!(r.q, before.q, "{what}: posture changed");
        assert_eq!(r.base, before.base);
        assert!(r.q_vel.iter().all(|&v| v == 0.0));
    }
    // A valid reference afterwards is tracked again.
    let r = ik.solve(&model, &traj.reference(21), DT);
    assert_eq!(r.status, IkStatus::Ok);
}

#[test]
fn gains_are_per_tick_whatever_the_number_of_passes() {
    // λ_waist = 0.1: one tick removes 10 % of a waist yaw error, with 1 or 5 passes.
    let (config, model) = shipped_robot("humanoid28");
    let mut reference = home_reference(&model.gait_geometry());
    reference.waist_orientation = waist_quat(0.0, 0.0, 0.2);
    for iterations in [1, 5] {
        let ik = IkConfig { iterations, ..config.ik.clone() };
        let mut state = WholeBodyIk::new(&model, &ik).unwrap();
        let r = state.solve(&model, &reference, DT);
        assert!(
            (r.errors.waist - 0.18).abs() < 1e-6,
            "{iterations} passes: waist error {}",
            r.errors.waist
        );
    }
}

#[test]
fn solvers_agree_on_the_whole_solution() {
    // The lexicographic optimum is unique here (no limit active), so all solvers must find
    // the same posture, lower levels included.
    let (config, model) = shipped_robot("humanoid28");
    let traj = Stepping::paper(model.gait_geometry(), DT);
    let mut reference_q: Option<Vec<f64>> = None;
    for solver in solvers() {
        let mut ik = WholeBodyIk::new(&model, &IkConfig { solver, ..config.ik.clone() }).unwrap();
        for tick in 1..=60 {
            ik.solve(&model, &traj.reference(tick), DT);
        }
        match &reference_q {
            None => reference_q = Some(ik.q().to_vec()),
            Some(q0) => {
                let diff = q0.iter().zip(ik.q()).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
                println!("{solver:?} vs Nullspace: largest joint difference {diff:e} rad");
                assert!(diff < 1e3 * tolerance(solver), "{solver:?}: differs by {diff:e} rad");
            }
        }
    }
}

#[test]
fn yaw_momentum_task_takes_the_legs_yaw_momentum_off_the_stance_foot() {
    // Synthetic straight walking (common::Stepping): without the level-3 yaw-momentum row the
    // swing leg's yaw momentum about the CoM swings back and forth every step, and its rate is
    // a yaw moment the stance foot must react; with it the free joints (torso yaw, arms) hold
    // L_z at the rigid value, zero here (the waist does not turn), while levels 1-2 track as
    // before. L_z is measured on the IK's motion by the independent route (CentroidalData on
    // finite-difference velocities).
    let (config, model) = shipped_robot("humanoid28");
    let stepping = Stepping::paper(model.gait_geometry(), DT);
    let ticks = 4 * stepping.step_ticks as usize;
    let reference = |t: usize| stepping.reference(t as u64);
    let lz = |ik: &IkConfig| -> (Vec<f64>, f64) {
        let out = run(&model, ik, None, &reference, ticks);
        let mut data = wpg_model::CentroidalData::new(&model);
        let pose = |r: &IkResult| {
            let p = &r.base;
            let [x, y, z, w] = p.orientation;
            nalgebra::Isometry3::from_parts(
                nalgebra::Vector3::from(p.position).into(),
                nalgebra::UnitQuaternion::new_normalize(nalgebra::Quaternion::new(w, x, y, z)),
            )
        };
        let mut series = Vec::new();
        let mut worst_feet: f64 = 0.0;
        for t in 1..ticks {
            let (a, b) = (&out[t - 1], &out[t]);
            let (pa, pb) = (pose(a), pose(b));
            let mut v = vec![0.0; model.nv()];
            let lin = (pb.translation.vector - pa.translation.vector) / DT;
            let ang = wpg_model::log_so3(&(pb.rotation * pa.rotation.inverse())) / DT;
            v[..3].copy_from_slice(lin.as_slice());
            v[3..6].copy_from_slice(ang.as_slice());
            for j in 0..model.nq() {
                v[6 + j] = (b.q[j] - a.q[j]) / DT;
            }
            data.update(&model, model.centroidal(), &pb, &b.q, &v);
            series.push(data.angular_momentum().z);
            worst_feet = worst_feet.max(b.errors.feet_position).max(b.errors.com);
        }
        (series, worst_feet)
    };
    let with = IkConfig { yaw_momentum: true, ..config.ik.clone() };
    let without = IkConfig { yaw_momentum: false, ..config.ik.clone() };
    let ((l_with, e_with), (l_without, e_without)) = (lz(&with), lz(&without));
    // Steady steps only (from the second step): the yaw moment the stance foot reacts.
    let rate = |l: &[f64]| -> f64 {
        l.windows(2)
            .skip(stepping.step_ticks as usize)
            .map(|w| (w[1] - w[0]).abs() / DT)
            .fold(0.0, f64::max)
    };
    let peak =
        |l: &[f64]| l.iter().skip(stepping.step_ticks as usize).fold(0.0f64, |m, v| m.max(v.abs()));
    println!(
        "yaw momentum: peak |L_z| {:.3} → {:.3} kg·m²/s, peak |dL_z/dt| {:.1} → {:.1} N·m",
        peak(&l_without),
        peak(&l_with),
        rate(&l_without),
        rate(&l_with)
    );
    assert!(peak(&l_without) > 0.3, "the legs' swing does carry yaw momentum");
    assert!(peak(&l_with) < 0.25 * peak(&l_without));
    assert!(rate(&l_with) < 0.25 * rate(&l_without));
    // The higher levels are met as before.
    assert!(e_with < 1e-5 && e_without < 1e-5, "{e_with:e} {e_without:e}");
}
