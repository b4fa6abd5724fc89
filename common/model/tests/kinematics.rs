//! Forward kinematics, Jacobians and CoM against independent computations.

use nalgebra::{Isometry3, Matrix3xX, Matrix6xX, Translation3, UnitQuaternion, Vector3};
use wpg_model::resources::urdf_file;
use wpg_model::test_support::{
    Rng, biped, fixture, load_robot, random_posture, robot_config_path, shipped_robot,
};
use wpg_model::{KinematicsData, RobotModel, log_so3};

/// Models to test: the fixture biped and both shipped robots.
fn models() -> Vec<(String, RobotModel)> {
    let mut v = vec![("biped".to_owned(), biped().1)];
    for name in ["humanoid28", "strider31"] {
        v.push((name.to_owned(), shipped_robot(name).1));
    }
    v
}

fn random_base(rng: &mut Rng) -> Isometry3<f64> {
    let axis = Vector3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0));
    Isometry3::from_parts(
        Translation3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(0.0, 1.5)),
        UnitQuaternion::from_scaled_axis(axis * rng.range(0.1, 2.5)),
    )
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
    let h = 1e-6;
    for (name, model) in models() {
        let mut rng = Rng::new(7);
        let mut data = KinematicsData::new(&model);
        let mut plus = KinematicsData::new(&model);
        let mut minus = KinematicsData::new(&model);
        let mut j6 = Matrix6xX::zeros(model.nv());
        let mut j3 = Matrix3xX::zeros(model.nv());
        let frames: Vec<_> = model.frame_names().map(|n| model.frame_id(n).unwrap()).collect();
        for _ in 0..3 {
            let base = random_base(&mut rng);
            let q = random_posture(&model, &mut rng);
            data.update(&model, &base, &q);
            data.com_jacobian(&model, &mut j3);
            let mut worst: f64 = 0.0;
            for i in 0..model.nv() {
                let (bp, qp) = displaced(&base, &q, i, h);
                let (bm, qm) = displaced(&base, &q, i, -h);
                plus.update(&model, &bp, &qp);
                minus.update(&model, &bm, &qm);
                let fd_com = (plus.com() - minus.com()) / (2.0 * h);
                worst = worst.max((fd_com - j3.column(i)).amax());
                for &f in &frames {
                    data.frame_jacobian(&model, f, &mut j6);
                    let (tp, tm) = (plus.t_world_frame(&model, f), minus.t_world_frame(&model, f));
                    let fd_lin = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
                    let fd_ang = log_so3(&(tp.rotation * tm.rotation.inverse())) / (2.0 * h);
                    let col = j6.column(i);
                    let err_lin = (fd_lin - col.fixed_rows::<3>(0)).amax();
                    let err_ang = (fd_ang - col.fixed_rows::<3>(3)).amax();
                    worst = worst.max(err_lin).max(err_ang);
                }
            }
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
