//! The IK on humanoid28 in the layout robot description packages publish
//! (`wpg_model::test_support::published_layout`): a continuous joint has no position bound,
//! mimic joints follow their masters exactly with every solver, postures must keep the mimic
//! relations.

mod common;

use std::path::Path;

use common::{Stepping, home_reference};
use wpg_common::config::{IkConfig, IkSolver, RobotConfig, load};
use wpg_common::msgs::IkStatus;
use wpg_model::RobotModel;
use wpg_model::test_support::{PUBLISHED_CONTINUOUS, PUBLISHED_MIMICS, published_layout};
use wpg_wbik::{IkError, WholeBodyIk};

const DT: f64 = 0.01;

fn published(name: &str) -> (RobotConfig, RobotModel) {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("published-ik").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    let path = published_layout(&dir);
    let config: RobotConfig = load(&path).unwrap();
    let model = RobotModel::load(&config, &path).unwrap_or_else(|e| panic!("{e}"));
    (config, model)
}

/// The continuous joint's posture target at 4 rad, past humanoid28's ±2.5 rad and past π:
/// the IK takes it there at its velocity limit, with infinite position bounds in its box and
/// in the projection, while the feet and the CoM hold.
#[test]
fn a_continuous_joint_has_no_position_bound_in_the_ik() {
    let (config, model) = published("continuous");
    let c = model.joint_index(PUBLISHED_CONTINUOUS).unwrap();
    let reference = home_reference(&model.gait_geometry());
    for solver in [IkSolver::Nullspace, IkSolver::Clarabel] {
        let ik = IkConfig { solver, gain_posture: 1.0, yaw_momentum: false, ..config.ik.clone() };
        let mut s = WholeBodyIk::new(&model, &ik).unwrap();
        let mut target = model.home().to_vec();
        target[c] = 4.0;
        s.set_posture_target(&model, &target).unwrap();
        let step = model.velocity_limit()[c] * DT;
        let mut previous = s.q()[c];
        for tick in 0..100 {
            let r = s.solve(&model, &reference, DT);
            assert!(r.status == IkStatus::Ok, "{solver:?} tick {tick}: {:?}", r.status);
            assert!(r.errors.feet_position < 1e-6 && r.errors.com < 1e-6, "{:?}", r.errors);
            let q = r.q[c];
            assert!((q - previous).abs() <= step + 1e-12, "{solver:?} tick {tick}: {q}");
            previous = q;
        }
        // Posture is the lowest level: it gets what the CoM task leaves (≈2e-5 rad short).
        assert!((previous - 4.0).abs() < 1e-3, "{solver:?}: {PUBLISHED_CONTINUOUS} at {previous}");
        assert!(!s.result().at_position_limit.contains(&(c as u16)));
    }
}

/// A stepping trajectory with every solver: the mimic relations hold bit for bit after every
/// tick and the feet track as on humanoid28.
#[test]
fn mimic_joints_follow_their_masters_with_every_solver() {
    let (config, model) = published("mimic_solvers");
    let index = |n: &str| model.joint_index(n).unwrap();
    let mimics: Vec<_> =
        PUBLISHED_MIMICS.iter().map(|&(j, m, k, o)| (index(j), index(m), k, o)).collect();
    let traj = Stepping::paper(model.gait_geometry(), DT);
    for solver in [IkSolver::Nullspace, IkSolver::Clarabel] {
        let mut s = WholeBodyIk::new(&model, &IkConfig { solver, ..config.ik.clone() }).unwrap();
        let mut worst: f64 = 0.0;
        for tick in 1..=160 {
            let r = s.solve(&model, &traj.reference(tick), DT);
            worst = worst.max(r.errors.feet_position);
            for &(j, m, k, o) in &mimics {
                assert_eq!(r.q[j], k * r.q[m] + o, "{solver:?} tick {tick}");
            }
            for j in 0..model.nq() {
                let (lo, hi) = (model.position_lower()[j], model.position_upper()[j]);
                assert!(lo <= r.q[j] && r.q[j] <= hi, "{solver:?} tick {tick}: joint {j}");
            }
        }
        assert!(worst < 1e-4, "{solver:?}: feet off by {worst:e} m");
    }
}

#[test]
fn postures_must_keep_the_mimic_relations() {
    let (config, model) = published("mimic_postures");
    let mut s = WholeBodyIk::new(&model, &config.ik).unwrap();
    let finger = model.joint_index("LFinger1j").unwrap();
    let mut q = model.home().to_vec();
    q[finger] = 0.25;
    let err = s.set_posture_target(&model, &q).unwrap_err();
    assert!(
        matches!(&err, IkError::PostureBreaksMimic { joint, master, value, expected }
            if joint == "LFinger1j" && master == "LWrj2" && *value == 0.25 && *expected == 0.2),
        "{err}"
    );
    assert_eq!(
        err.to_string(),
        "the posture puts mimic joint `LFinger1j` at 0.25, not at its mimic value 0.2 (from `LWrj2`)"
    );
    let base = s.result().base;
    assert!(s.set_state(&model, &q, &base).is_err());
    // Within rounding of the relation: accepted, and the joint set exactly.
    q[finger] = 0.2 + 1e-12;
    s.set_state(&model, &q, &base).unwrap();
    assert_eq!(s.q()[finger], 0.2);
}
