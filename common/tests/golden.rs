//! Golden byte vectors of every message type (`common/tests/golden/<Type>.bin`, with the value
//! as JSON beside it). The Python client's tests decode the same files; a layout change fails
//! here until the vectors are regenerated with `WPG_BLESS=1 cargo test -p wpg-common --test golden`
//! (and the schema version bumped).

use std::path::PathBuf;

use wpg_common::msgs::*;
use wpg_common::wire::{self, Message};

fn header(tick: u64) -> Header {
    Header {
        robot: "humanoid28".into(),
        tick,
        t: tick as f64 * 0.01,
        origin_ns: 1_765_000_000_123_456_789,
    }
}

fn sagittal() -> SagittalState {
    SagittalState {
        state: WalkState::Walking,
        step: 7,
        support: Support::Single(Side::Right),
        alpha_sag: -0.012_5,
        alpha_sag_min: -0.081,
        alpha_sag_max: 0.079_5,
        phase_tick: 12,
        phase_ticks: 40,
        heading: -0.51,
        heading_rate: -1.25,
        waist_yaw: -0.45,
        waist_yaw_rate: -0.6,
        com_sag: [1.234_5, -0.25],
        com_sag_vel: [0.35, -0.02],
        com_sag_acc: [0.1, 0.0],
        com_z: 0.885_8,
        lfoot: FootPose { x: 1.3, y: -0.15, z: 0.031_2, yaw: -0.4 },
        rfoot: FootPose { x: 1.2, y: -0.33, z: 0.0, yaw: -0.52 },
        stride_cmd: 0.28,
        feet_distance_cmd: 0.206_3,
    }
}

fn segs() -> Vec<ZmpSegment> {
    vec![
        ZmpSegment { start: [1.0, -0.05], end: [1.1, 0.103_15], ticks: 8 },
        ZmpSegment { start: [1.1, 0.103_15], end: [1.24, 0.103_15], ticks: 61 },
    ]
}

fn comp() -> Vec<ZmpSegment> {
    vec![
        ZmpSegment::hold([0.0, 0.0], 8),
        ZmpSegment { start: [0.0, 0.0], end: [0.061, -0.004], ticks: 4 },
        ZmpSegment { start: [0.061, -0.004], end: [0.0, 0.0], ticks: 57 },
    ]
}

fn dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden")
}

fn check<M: Message + serde::Serialize + std::fmt::Debug + PartialEq>(msg: M) {
    let bytes = wire::encode(&msg);
    let json = serde_json::to_string_pretty(&msg).unwrap() + "\n";
    let bin_path = dir().join(format!("{}.bin", M::NAME));
    let json_path = dir().join(format!("{}.json", M::NAME));
    if std::env::var_os("WPG_BLESS").is_some() {
        std::fs::write(&bin_path, &bytes).unwrap();
        std::fs::write(&json_path, &json).unwrap();
    }
    let golden = std::fs::read(&bin_path).unwrap_or_else(|e| panic!("{}: {e}", bin_path.display()));
    assert_eq!(
        bytes,
        golden,
        "{} layout changed: regenerate the golden vectors and bump the schema",
        M::NAME
    );
    assert_eq!(std::fs::read_to_string(&json_path).unwrap(), json, "{} JSON", M::NAME);
    assert_eq!(wire::decode::<M>(&golden).unwrap(), msg);
}

#[test]
fn golden_vectors_of_every_message() {
    check(Tick { header: header(42) });
    check(Command { robot: "humanoid28".into(), id: 7, kind: CommandKind::Steer { phi: -0.5 } });
    check(CommandAck {
        header: header(43),
        id: 7,
        requested: Some(CommandKind::Stride { stride: 0.9 }),
        outcome: AckOutcome::Clamped { applied: 0.5, reason: "stride range [0, 0.5] m".into() },
        effective_step: 8,
    });
    check(GaitState {
        header: header(44),
        sagittal: sagittal(),
        zmp_plan: ZmpPlan {
            segments: segs(),
            compensation: comp(),
            footholds: vec![
                Foothold {
                    side: Side::Left,
                    pose: FootPose { x: 1.5, y: -0.2, z: 0.0, yaw: -0.5 },
                },
                Foothold {
                    side: Side::Right,
                    pose: FootPose { x: 1.7, y: -0.45, z: 0.0, yaw: -0.625 },
                },
            ],
        },
        plan_version: 12,
    });
    check(LateralInput {
        header: header(45),
        sagittal: sagittal(),
        alpha_lat: 0.3,
        window: PreviewWindow { segments: segs(), compensation: comp(), horizon: 69 },
        plan_version: 12,
    });
    check(CartesianRef {
        header: header(46),
        sagittal: sagittal(),
        alpha_lat: 0.3,
        cart_table: CartTableState {
            com: [1.2, -0.24],
            com_vel: [0.34, -0.07],
            com_acc: [0.05, 0.2],
            zmp: [1.195, -0.26],
            zmp_ref: [1.19, -0.27],
            jerk: [0.5, 3.5],
            jerk_fb: [-0.5, -1.0],
            jerk_ff: [1.0, 4.5],
        },
        compensation: CartTableState {
            com: [0.004, -0.001],
            com_vel: [-0.03, 0.002],
            com_acc: [0.6, -0.05],
            zmp: [-0.05, 0.003],
            zmp_ref: [-0.052, 0.004],
            jerk: [-12.0, 1.5],
            jerk_fb: [2.0, -0.5],
            jerk_ff: [-14.0, 2.0],
        },
        com: [1.204, -0.241, 0.885_8],
        com_vel: [0.34, -0.07, 0.0],
        t_world_lsole: Pose {
            position: [1.3, -0.15, 0.031_2],
            orientation: [0.0, 0.0, -0.198_669_330_795_061_2, 0.980_066_577_841_241_6],
        },
        t_world_rsole: Pose::default(),
        waist_orientation: [0.0, 0.0, -0.258_819_045_102_520_7, 0.965_925_826_289_068_3],
    });
    check(JointState {
        header: header(47),
        base: Pose { position: [1.2, -0.24, 0.95], orientation: [0.0, 0.01, 0.0, 0.999_95] },
        q: vec![0.1, -0.35, 0.7, -0.35],
        q_vel: vec![0.0, 1.5, -2.0, 0.25],
        errors: TaskErrors {
            feet_position: 1e-7,
            feet_orientation: 2e-7,
            com: 3e-5,
            waist: 1e-3,
            torso: 2e-3,
            posture: 0.5,
        },
        at_position_limit: vec![3],
        at_velocity_limit: vec![],
        status: IkStatus::Degraded { reason: "level 2 (CoM + waist): residual 3e-5 m".into() },
        solver_iterations: 9,
        solve_time_us: 42.5,
    });
    check(RobotInfo {
        robot: "humanoid28".into(),
        joint_names: vec!["LHipLat".into(), "LHipSag".into()],
        dt: 0.01,
    });
    check(ServiceStatus {
        header: header(48),
        service: "lateral".into(),
        rate_hz: 100.0,
        last_tick: 48,
        lost: 1,
        duplicated: 0,
        reordered: 2,
        late: 0,
        latency_p50_us: 210.5,
        latency_p99_us: 480.0,
        degraded: Some("waiting for sync".into()),
    });
    let foot = |y: f64, fz: f64, cop: Option<[f64; 2]>| FootContact {
        sole: Pose { position: [1.3, y, 0.0005], orientation: [0.0, 0.001, -0.2, 0.979_795_4] },
        force: [3.5, -12.0, fz],
        torque: [1.5, -2.25, 0.75],
        cop,
    };
    check(SimState {
        header: header(50),
        base: Pose { position: [1.21, -0.23, 0.948], orientation: [0.002, 0.011, -0.2, 0.979_7] },
        base_twist: [0.33, -0.06, 0.01, 0.05, -0.02, -0.4],
        q: vec![0.1, -0.351, 0.702],
        q_vel: vec![0.0, 1.49, -2.01],
        torque: vec![12.5, -80.25, 150.0],
        com: [1.201, -0.241, 0.884],
        com_vel: [0.34, -0.07, 0.002],
        feet: [foot(-0.15, 640.0, Some([1.31, -0.152])), foot(-0.33, 2.0, None)],
        cop: Some([1.31, -0.152]),
        fall: Some("base tilted 46.0 deg (limit 45 deg)".into()),
    });
    check(Snapshot {
        header: header(49),
        service: "footstep".into(),
        format: 1,
        state: vec![1, 2, 3, 255],
    });
}

#[test]
fn every_command_kind_has_a_golden_vector() {
    for (name, kind) in [
        ("start", CommandKind::Start),
        ("stop", CommandKind::Stop),
        ("steer", CommandKind::Steer { phi: 0.174_532_925_199_432_95 }),
        ("stride", CommandKind::Stride { stride: 0.23 }),
        ("feet_distance", CommandKind::FeetDistance { distance: 0.25 }),
    ] {
        let msg = Command { robot: "humanoid28".into(), id: 1000, kind };
        let bytes = wire::encode(&msg);
        let path = dir().join(format!("Command_{name}.bin"));
        if std::env::var_os("WPG_BLESS").is_some() {
            std::fs::write(&path, &bytes).unwrap();
        }
        assert_eq!(std::fs::read(&path).unwrap(), bytes, "{name}");
    }
}
