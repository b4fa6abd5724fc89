//! The paper scenario through the whole-body IK on both robot models (issue: whole-body IK):
//! feet within 0.1 mm / 0.1 mrad and CoM within 1 mm at every tick, no joint ever outside its
//! position limits or above its velocity limit. The second model differs in structure (31
//! joints, other names, hip yaw first) and only its robot config changes.

use std::path::Path;

use wpg::robot::RobotBody;
use wpg::sim::simulate;
use wpg_common::config::{RobotConfig, Scenario, load};
use wpg_common::msgs::{IkStatus, WalkState};

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

fn check(robot_file: &str) {
    let mut s = Scenario::load(&root().join("config/scenarios/paper_fig10.toml")).unwrap();
    let robot_path = root().join("config/robots").join(robot_file);
    let robot: RobotConfig = load(&robot_path).unwrap();
    s.stack.robot = robot;
    s.stack.robot_path = robot_path;
    let run = simulate(&s, true).unwrap_or_else(|e| panic!("{e:#}"));
    assert_eq!(run.landings.len(), 32, "{robot_file}");
    assert_eq!(run.final_state(), WalkState::Idle);
    let body = RobotBody::load(&s.stack.robot, &s.stack.robot_path).unwrap();
    let m = &body.model;
    let (lo, hi, vmax) = (m.position_lower(), m.position_upper(), m.velocity_limit());
    let mut worst = [0.0f64; 3];
    for j in &run.joints {
        let e = &j.errors;
        assert!(
            matches!(j.status, IkStatus::Ok),
            "{robot_file} tick {}: {:?}",
            j.header.tick,
            j.status
        );
        assert!(
            e.feet_position < 1e-4 && e.feet_orientation < 1e-4 && e.com < 1e-3,
            "{robot_file} tick {}: {e:?}",
            j.header.tick
        );
        worst =
            [worst[0].max(e.feet_position), worst[1].max(e.feet_orientation), worst[2].max(e.com)];
        for (k, (&q, &v)) in j.q.iter().zip(&j.q_vel).enumerate() {
            assert!(
                lo[k] <= q && q <= hi[k],
                "{robot_file} tick {}: {} = {q} outside [{}, {}]",
                j.header.tick,
                m.joint_names()[k],
                lo[k],
                hi[k]
            );
            assert!(
                v.abs() <= vmax[k],
                "{robot_file} tick {}: {} at {v} rad/s > {}",
                j.header.tick,
                m.joint_names()[k],
                vmax[k]
            );
        }
    }
    println!(
        "{robot_file}: {} joints, worst feet {:.1e} m / {:.1e} rad, CoM {:.1e} m over {} ticks",
        lo.len(),
        worst[0],
        worst[1],
        worst[2],
        run.joints.len()
    );
}

#[test]
fn paper_fig10_through_the_ik_on_humanoid28() {
    check("humanoid28.toml");
}

#[test]
fn paper_fig10_through_the_ik_on_strider31() {
    check("strider31.toml");
}
