//! Forward kinematics, Jacobians and CoM against independent computations.

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use wpg_common::config::{Frame, RobotConfig};
use wpg_model::resources::urdf_file;
use wpg_model::test_support::{
    Rng, biped, fixture, jacobians_vs_central_differences, load_robot, random_base, random_posture,
    robot_config_path, shipped_robot,
};
use wpg_model::{KinematicsData, RobotModel};

/// Models to test: the fixture biped, the same with frames at offsets from links
/// ([`offset_frames`]) and both shipped robots.
fn models() -> Vec<(String, RobotModel)> {
    let mut v = vec![("biped".to_owned(), biped().1)];
    let (config, path) = offset_frames();
    v.push(("biped, offset frames".to_owned(), RobotModel::load(&config, &path).unwrap()));
    for name in ["humanoid28", "strider31"] {
        v.push((name.to_owned(), shipped_robot(name).1));
    }
    v
}

/// The torso frame's offset from its link in [`offset_frames`]: xyz \[m\], rpy \[rad\].
const TORSO_XYZ: [f64; 3] = [0.05, -0.02, 0.1];
const TORSO_RPY: [f64; 3] = [0.1, -0.2, 0.3];

/// The fixture biped's config with its soles given as the foot links at the offsets of the
/// URDF's `l_sole_frame` / `r_sole_frame` joints (0.06 m down), and its torso turned and moved
/// off its link; the config's path.
fn offset_frames() -> (RobotConfig, std::path::PathBuf) {
    let (mut config, _) = biped();
    let sole = |foot: &str| Frame { link: foot.into(), xyz: [0.0, 0.0, -0.06], rpy: [0.0; 3] };
    config.frames.left_sole = sole("l_foot");
    config.frames.right_sole = sole("r_foot");
    config.frames.torso = Frame { link: "torso".into(), xyz: TORSO_XYZ, rpy: TORSO_RPY };
    (config, fixture("biped.toml"))
}

#[test]
fn offset_frames_are_their_links_moved_by_the_offset() {
    let (config, path) = offset_frames();
    let model = RobotModel::load(&config, &path).unwrap();
    let plain = biped().1;
    let f = model.task_frames();
    let [l_sole, torso] = ["l_sole", "torso"].map(|n| model.frame_id(n).unwrap());
    assert!(f.left_sole != l_sole && f.torso != torso, "offset frames are frames of their own");
    let t_torso_frame = Isometry3::from_parts(
        Vector3::from(TORSO_XYZ).into(),
        UnitQuaternion::from_euler_angles(TORSO_RPY[0], TORSO_RPY[1], TORSO_RPY[2]),
    );
    let mut rng = Rng::new(3);
    let mut data = KinematicsData::new(&model);
    for _ in 0..5 {
        let (base, q) = (random_base(&mut rng), random_posture(&model, &mut rng));
        data.update(&model, &base, &q);
        let sole = data.t_world_frame(&model, f.left_sole);
        let link = data.t_world_frame(&model, l_sole);
        assert!((sole.to_homogeneous() - link.to_homogeneous()).amax() < 1e-12);
        let frame = data.t_world_frame(&model, f.torso);
        let expected = data.t_world_frame(&model, torso) * t_torso_frame;
        assert!((frame.to_homogeneous() - expected.to_homogeneous()).amax() < 1e-12);
    }
    // The gait measures the same robot whichever way its soles are named.
    assert_eq!(model.gait_geometry(), plain.gait_geometry());
    // The frame names the links only; offset frames have no name to look up.
    assert_eq!(model.frame_names().count(), plain.frame_names().count());
}

/// Configuration displaced by h along generalised coordinate i (the Jacobians' convention:
/// world-frame base translation, world-frame base rotation, joint angles).
fn displaced(base: &Isometry3<f64>, q: &[f64], i: usize, h: f64) -> (Isometry3<f64>, Vec<f64>) {
    let mut b = *base;
    let mut q = q.to_vec();
    if i < 3 {
        b.translation.vector[i] += h;
    } else if i < 6 {
        let mut w = Vector3::zeros();
        w[i - 3] = h;
        b.rotation = UnitQuaternion::from_scaled_axis(w) * b.rotation;
    } else {
        q[i - 6] += h;
    }
    (b, q)
}

#[test]
fn frame_and_com_jacobians_match_central_differences() {
    for (name, model) in models() {
        let mut rng = Rng::new(7);
        for _ in 0..3 {
            let base = random_base(&mut rng);
            let q = random_posture(&model, &mut rng);
            let worst = jacobians_vs_central_differences(
                &model,
                (&base, &q),
                0..model.nv(),
                1e-6,
                |i, h| displaced(&base, &q, i, h),
            );
            assert!(worst < 1e-6, "{name}: Jacobian vs finite differences off by {worst:e}");
        }
    }
}

#[test]
fn com_equals_mass_weighted_link_coms_from_the_urdf() {
    for path in
        [fixture("biped.toml"), robot_config_path("humanoid28"), robot_config_path("strider31")]
    {
        let (config, model) = load_robot(&path);
        let name = &config.name;
        let urdf = urdf_rs::read_file(urdf_file(&config, &path).unwrap()).unwrap();
        let mut rng = Rng::new(11);
        let mut data = KinematicsData::new(&model);
        let base = random_base(&mut rng);
        let q = random_posture(&model, &mut rng);
        data.update(&model, &base, &q);
        let (mut mass, mut moment) = (0.0, Vector3::zeros());
        for link in &urdf.links {
            let t = data.t_world_frame(&model, model.frame_id(&link.name).unwrap());
            let c = t * nalgebra::Point3::from(link.inertial.origin.xyz.0);
            mass += link.inertial.mass.value;
            moment += link.inertial.mass.value * c.coords;
        }
        assert!((model.mass() - mass).abs() < 1e-12, "{name}: mass {} vs {mass}", model.mass());
        let err = (data.com() - moment / mass).norm();
        assert!(err < 1e-12, "{name}: CoM off by {err:e} m");
    }
}

#[test]
fn gait_geometry_puts_the_soles_on_the_ground_around_the_origin() {
    for (name, model) in models() {
        let g = model.gait_geometry();
        for f in [&g.home_lsole, &g.home_rsole] {
            assert!(f.z.abs() < 1e-12 && f.yaw.abs() < 1e-12, "{name}: sole {f:?}");
            assert!(f.x.abs() < 1e-9, "{name}: soles side by side at home, got {f:?}");
        }
        assert!((g.home_lsole.y + g.home_rsole.y).abs() < 1e-12, "{name}: soles not centred");
        assert!(g.home_lsole.y > 0.0, "{name}: left sole on the left");
        assert!(g.h_com() > 0.3 && g.h_sag() < g.h_com(), "{name}: heights {g:?}");
        for a in [g.l_ankle_in_sole, g.r_ankle_in_sole] {
            assert!(a[2] > 0.0, "{name}: ankle {a:?} below its sole");
        }
        assert!((g.l_ankle_in_sole[0] - g.r_ankle_in_sole[0]).abs() < 1e-12, "{name}: feet differ");
    }
}

#[test]
fn humanoid28_geometry_matches_the_model_authors_measurements() {
    // config/robots/humanoid28.toml: CoM 0.8858 m above the soles, 0.8168 m above the ankles
    // and 0.0178 m in front of them, feet 0.2063 m apart (MuJoCo and Pinocchio).
    let (config, model) = shipped_robot("humanoid28");
    let g = model.gait_geometry();
    assert!((g.h_com() - 0.8858).abs() < 5e-4, "h_com {}", g.h_com());
    assert!((g.h_sag() - 0.8168).abs() < 5e-4, "h_sag {}", g.h_sag());
    assert!((g.home_com[0] - 0.0178).abs() < 5e-4, "CoM x {}", g.home_com[0]);
    assert!((g.home_feet_distance() - 0.2063).abs() < 1e-9);
    assert_eq!(g.sole_length, config.sole.length_m);
    assert_eq!(model.nq(), 28);
}
