//! The paper scenario through the whole-body IK on humanoid28 in the layout robot description
//! packages publish (`wpg_model::test_support::published_layout`: `world` link and floating
//! joint, `package://` meshes, a continuous joint, mimic joints): the same references as the
//! shipped humanoid28, the feet tracked as closely, the mimic relations exact at every tick,
//! every joint inside its limits.

use std::path::Path;

use wpg::sim::{ScenarioRun, simulate};
use wpg_common::config::{RobotConfig, Scenario, load};
use wpg_model::RobotModel;
use wpg_model::test_support::{PUBLISHED_CONTINUOUS, PUBLISHED_MIMICS, published_layout};

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

fn walk(robot_path: &Path) -> (ScenarioRun, RobotModel) {
    let mut s = Scenario::load(&root().join("config/scenarios/paper_fig10.toml")).unwrap();
    let robot: RobotConfig = load(robot_path).unwrap();
    let model = RobotModel::load(&robot, robot_path).unwrap_or_else(|e| panic!("{e}"));
    s.stack.robot = robot;
    s.stack.robot_path = robot_path.to_owned();
    (simulate(&s, true).unwrap_or_else(|e| panic!("{e:#}")), model)
}

/// Largest feet position error over the run \[m\].
fn worst_feet(run: &ScenarioRun) -> f64 {
    run.joints.iter().map(|j| j.errors.feet_position).fold(0.0, f64::max)
}

#[test]
fn the_published_layout_walks_the_paper_scenario_like_humanoid28() {
    let (original, _) = walk(&root().join("config/robots/humanoid28.toml"));
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("published-layout-walk");
    let _ = std::fs::remove_dir_all(&dir);
    let (run, model) = walk(&published_layout(&dir));
    assert_eq!(run.geometry, original.geometry);
    assert_eq!(run.references, original.references, "the gait does not see the layout");
    assert_eq!(run.landings.len(), 32);
    let (feet, feet_original) = (worst_feet(&run), worst_feet(&original));
    println!("feet position error: published layout {feet:e} m, humanoid28 {feet_original:e} m");
    assert!(feet_original < 1e-6 && feet < 1e-6, "{feet:e} m, humanoid28 {feet_original:e} m");

    let names = model.joint_names();
    assert_eq!(run.joint_names, names, "the joint state carries every URDF joint");
    let index = |n: &str| model.joint_index(n).unwrap();
    let mimics: Vec<_> = PUBLISHED_MIMICS
        .iter()
        .map(|&(joint, master, k, o)| (index(joint), index(master), k, o))
        .collect();
    let c = index(PUBLISHED_CONTINUOUS);
    assert_eq!(model.position_lower()[c], f64::NEG_INFINITY);
    assert_eq!(model.position_upper()[c], f64::INFINITY);
    let (lo, hi, vmax) = (model.position_lower(), model.position_upper(), model.velocity_limit());
    for j in &run.joints {
        let tick = j.header.tick;
        // The URDF's relations, tag by tag: q_joint = k·q_master + o, bit for bit.
        for &(joint, master, k, o) in &mimics {
            assert_eq!(j.q[joint], k * j.q[master] + o, "tick {tick}: {}", names[joint]);
        }
        for (k, (&q, &v)) in j.q.iter().zip(&j.q_vel).enumerate() {
            assert!(lo[k] <= q && q <= hi[k], "tick {tick}: {} = {q}", names[k]);
            assert!(v.abs() <= vmax[k], "tick {tick}: {} at {v}", names[k]);
        }
    }
    // The mirrored wrist pair moved (the relation above is not met by standing still).
    let travel = |n: &str| {
        let q: Vec<f64> = run.joints.iter().map(|j| j.q[index(n)]).collect();
        q.iter().cloned().fold(f64::MIN, f64::max) - q.iter().cloned().fold(f64::MAX, f64::min)
    };
    println!(
        "travel over the walk: LWrj1 {:e} rad, LWrj2 {:e} rad",
        travel("LWrj1"),
        travel("LWrj2")
    );
    assert!(travel("LWrj1") > 1e-4, "LWrj1 travelled {:e} rad", travel("LWrj1"));
}
