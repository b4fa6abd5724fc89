//! Centroidal momentum and whole-body ZMP against closed forms (a rigid body, a translating
//! humanoid), an independent per-link finite-difference route, and frame changes.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};
use wpg_common::config::RobotConfig;
use wpg_common::msgs::Pose;
use wpg_model::resources::urdf_file;
use wpg_model::test_support::{
    Rng, fixture, load_robot, random_base, random_posture, robot_config_path,
};
use wpg_model::{
    CentroidalData, CentroidalError, CentroidalModel, CentroidalSample, KinematicsData, RobotModel,
    STANDARD_GRAVITY, Stencil, ZmpSettings, integrate, log_so3, whole_body_zmp,
    zmp_from_momentum_rate,
};

const G: f64 = STANDARD_GRAVITY;

// ---------------------------------------------------------------------------------------------
// Helpers

/// Config, model and inertias of a robot config file.
fn load(path: &Path) -> (RobotConfig, RobotModel, CentroidalModel) {
    let (config, model) = load_robot(path);
    let centroidal = model.centroidal().clone();
    (config, model, centroidal)
}

fn rigid_body() -> (RobotConfig, RobotModel, CentroidalModel) {
    load(&fixture("rigid_body.toml"))
}

fn humanoid28() -> (RobotConfig, RobotModel, CentroidalModel) {
    load(&robot_config_path("humanoid28"))
}

/// The fixture biped and both shipped robots.
fn all_robots() -> Vec<(String, RobotConfig, RobotModel, CentroidalModel)> {
    let mut v = Vec::new();
    let (c, m, i) = load(&fixture("biped.toml"));
    v.push(("biped".to_owned(), c, m, i));
    for name in ["humanoid28", "strider31"] {
        let (c, m, i) = load(&robot_config_path(name));
        v.push((name.to_owned(), c, m, i));
    }
    v
}

fn pose(t: &Isometry3<f64>) -> Pose {
    let q = t.rotation;
    Pose { position: t.translation.vector.into(), orientation: [q.i, q.j, q.k, q.w] }
}

/// A random generalised velocity: base ±0.5 m/s, ±1 rad/s; joints ±2 rad/s.
fn random_velocity(model: &RobotModel, rng: &mut Rng) -> Vec<f64> {
    (0..model.nv())
        .map(|i| match i {
            0..3 => rng.range(-0.5, 0.5),
            3..6 => rng.range(-1.0, 1.0),
            _ => rng.range(-2.0, 2.0),
        })
        .collect()
}

// ---------------------------------------------------------------------------------------------
// (a) A single rigid body: closed forms

/// The fixture's mass \[kg\], CoM in the body frame \[m\] and inertia about the CoM in the body
/// frame \[kg·m²\], written out from the URDF numbers: R_in = Rz(0.5)·Rx(π/2).
fn rigid_body_truth() -> (f64, Vector3<f64>, Matrix3<f64>) {
    let r_in = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.5)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2);
    let inertia = r_in.matrix()
        * Matrix3::from_diagonal(&Vector3::new(0.9, 0.4, 0.6))
        * r_in.matrix().transpose();
    (12.0, Vector3::new(0.0, 0.0, 0.25), inertia)
}

#[test]
fn rigid_body_momentum_matches_closed_form() {
    let (_, model, centroidal) = rigid_body();
    let (m, d, inertia) = rigid_body_truth();
    assert_eq!(model.nq(), 0);
    assert_eq!(model.mass(), m);
    // The merged inertia is the URDF's, rotated by its rpy (the link z axis is principal).
    let merged = centroidal.body_inertias()[0];
    assert!((merged - inertia).norm() < 1e-15, "{merged} vs {inertia}");
    let z = Vector3::<f64>::z();
    assert!((merged * z - 0.4 * z).norm() < 1e-15);

    let mut data = CentroidalData::new(&model);
    let mut rng = Rng::new(3);
    for _ in 0..20 {
        let base = random_base(&mut rng);
        let v = random_velocity(&model, &mut rng);
        let (v_o, w) = (Vector3::new(v[0], v[1], v[2]), Vector3::new(v[3], v[4], v[5]));
        data.update(&model, &centroidal, &base, &[], &v);
        // P = m (ȯ + ω × R d),  L_G = R I Rᵀ ω.
        let r = base.rotation.to_rotation_matrix();
        let com = base * nalgebra::Point3::from(d);
        let p = m * (v_o + w.cross(&(r * d)));
        let l = r.matrix() * inertia * r.matrix().transpose() * w;
        assert!((data.com() - com.coords).norm() < 1e-15);
        assert!((data.linear_momentum() - p).norm() < 1e-13, "{} vs {p}", data.linear_momentum());
        assert!((data.angular_momentum() - l).norm() < 1e-14, "{} vs {l}", data.angular_momentum());
        assert!((data.com_velocity() - p / m).norm() < 1e-14);
    }
}

/// The ZMP from the moment balance, independently of the formula's signs: the reaction F at
/// p = (p_x, p_y, z_g) must have, about the CoM, the horizontal moment L̇_G,xy.
fn assert_moment_balance(
    zmp: Vector2<f64>,
    com: Vector3<f64>,
    p_dot: Vector3<f64>,
    l_dot: Vector3<f64>,
    mass: f64,
    z_ground: f64,
    tol: f64,
) {
    let f = p_dot + Vector3::new(0.0, 0.0, mass * G);
    let tau_g = (Vector3::new(zmp.x, zmp.y, z_ground) - com).cross(&f);
    assert!((tau_g.x - l_dot.x).abs() <= tol, "τ_G,x {} vs L̇_x {}", tau_g.x, l_dot.x);
    assert!((tau_g.y - l_dot.y).abs() <= tol, "τ_G,y {} vs L̇_y {}", tau_g.y, l_dot.y);
}

#[test]
fn zmp_balances_the_moment_and_needs_a_pushing_ground() {
    let mut rng = Rng::new(11);
    for _ in 0..100 {
        let com = Vector3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(0.5, 1.0));
        let p_dot =
            Vector3::new(rng.range(-50.0, 50.0), rng.range(-50.0, 50.0), rng.range(-300.0, 300.0));
        let l_dot =
            Vector3::new(rng.range(-20.0, 20.0), rng.range(-20.0, 20.0), rng.range(-20.0, 20.0));
        let z_g = rng.range(-0.1, 0.1);
        let zmp = zmp_from_momentum_rate(&com, &p_dot, &l_dot, 60.0, z_g, G).unwrap();
        assert_moment_balance(zmp, com, p_dot, l_dot, 60.0, z_g, 1e-11);
    }
    // Falling freely (or pulled up) there is no ZMP.
    let com = Vector3::new(0.0, 0.0, 0.9);
    let free_fall = Vector3::new(0.0, 0.0, -60.0 * G);
    assert_eq!(zmp_from_momentum_rate(&com, &free_fall, &Vector3::zeros(), 60.0, 0.0, G), None);
    // A body pitching forward faster (L̇_y > 0) needs its ZMP behind the CoM.
    let zmp = zmp_from_momentum_rate(&com, &Vector3::zeros(), &Vector3::y(), 60.0, 0.0, G);
    assert!(zmp.unwrap().x < 0.0);
}

/// The fixture body translates with constant acceleration and spins about its principal axis
/// u (through its base origin and CoM) by θ(t) = ω0 t + α t²/2. Closed form, t = k dt:
/// c = o(t) + 0.25 u, P = m (v0 + a t), Ṗ = m a, L_G = 0.4 θ̇ u, L̇_G = 0.4 α u. Every
/// difference rule is exact on this motion (quadratic in t), so the trajectory route must
/// return the closed form to rounding: positions |x| ≲ 1 m differenced twice over
/// 2 dt = 0.02 s lose ~1e-16·1 m·12 kg/(0.02 s)² ≈ 3e-12 N in Ṗ (measured ≈ 1e-11); 1e-9
/// leaves room, and a wrong sign or a missing term is ≥ 1e-2.
#[test]
fn rigid_body_trajectory_matches_closed_form() {
    let (_, model, centroidal) = rigid_body();
    let (m, _, _) = rigid_body_truth();
    let r0 = UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -0.4, 0.2));
    let u = r0 * Vector3::z();
    let (omega0, alpha) = (1.3, -0.7);
    let o0 = Vector3::new(0.1, -0.2, 0.5);
    let v0 = Vector3::new(0.3, 0.1, -0.05);
    let a = Vector3::new(0.8, -0.5, 0.6);
    let dt = 0.01;
    let n = 50;
    let samples: Vec<(Pose, Vec<f64>)> = (0..n)
        .map(|k| {
            let t = k as f64 * dt;
            let theta = omega0 * t + 0.5 * alpha * t * t;
            let base = Isometry3::from_parts(
                Translation3::from(o0 + v0 * t + 0.5 * a * t * t),
                UnitQuaternion::from_scaled_axis(u * theta) * r0,
            );
            (pose(&base), Vec::new())
        })
        .collect();
    let z_g = 0.05;
    let settings = ZmpSettings { dt, z_ground: z_g, gravity: G };
    let out = whole_body_zmp(&model, &centroidal, &samples, &settings).unwrap();
    assert_eq!(out.len(), n);
    let mut worst: f64 = 0.0;
    for (k, s) in out.iter().enumerate() {
        let t = k as f64 * dt;
        let com = o0 + v0 * t + 0.5 * a * t * t + 0.25 * u;
        let p = m * (v0 + a * t);
        let p_dot = m * a;
        let l = 0.4 * (omega0 + alpha * t) * u;
        let l_dot = 0.4 * alpha * u;
        let f_z = p_dot.z + m * G;
        let zmp = Vector2::new(
            com.x - (com.z - z_g) * p_dot.x / f_z - l_dot.y / f_z,
            com.y - (com.z - z_g) * p_dot.y / f_z + l_dot.x / f_z,
        );
        let got = s.zmp.unwrap();
        for (what, e) in [
            ("com", (s.com - com).norm()),
            ("P", (s.linear_momentum - p).norm()),
            ("L_G", (s.angular_momentum - l).norm()),
            ("Ṗ", (s.linear_momentum_rate - p_dot).norm()),
            ("L̇_G", (s.angular_momentum_rate - l_dot).norm()),
            ("F_z", (s.normal_force - f_z).abs()),
            ("zmp", (got - zmp).norm()),
        ] {
            assert!(e < 1e-9, "sample {k}: {what} off by {e:e}");
            worst = worst.max(e);
        }
        assert_moment_balance(
            got,
            s.com,
            s.linear_momentum_rate,
            s.angular_momentum_rate,
            m,
            z_g,
            1e-9,
        );
        let expected = if (2..n - 2).contains(&k) { Stencil::Central } else { Stencil::Boundary };
        assert_eq!(s.stencil, expected);
    }
    println!("rigid body trajectory: worst error {worst:.2e}");
}

// ---------------------------------------------------------------------------------------------
// (b) humanoid28

/// A robot standing still in any posture has no momentum: its ZMP is its CoM's projection,
/// bit for bit (every difference is exactly 0).
#[test]
fn static_posture_zmp_is_com_projection() {
    let (_, model, centroidal) = humanoid28();
    let mut rng = Rng::new(5);
    let mut kin = KinematicsData::new(&model);
    for (base, q) in [
        (model.t_world_base_home(), model.home().to_vec()),
        (random_base(&mut rng), random_posture(&model, &mut rng)),
    ] {
        let samples = vec![(base, q.clone()); 7];
        let out = whole_body_zmp(&model, &centroidal, &samples, &ZmpSettings::new(0.01)).unwrap();
        kin.update(&model, &base, &q);
        let com = kin.com();
        for s in &out {
            assert_eq!(s.com, com);
            assert_eq!(s.linear_momentum, Vector3::zeros());
            assert_eq!(s.angular_momentum, Vector3::zeros());
            assert_eq!(s.zmp, Some(Vector2::new(com.x, com.y)));
            assert_eq!(s.cart_table_zmp, Vector2::new(com.x, com.y));
            assert_eq!(s.normal_force, model.mass() * G);
        }
    }
}

/// The home posture carried by a horizontal sinusoidal base translation
/// o(t) = o_home + (A_x sin ω_x t, A_y sin ω_y t, 0): every link translates with the base, so
/// L_G = 0 and the whole-body ZMP is the cart-table ZMP c − (c_z/g) c̈.
///
/// Difference rules: the velocity's central difference followed by the rate's is the stencil
/// (x_{k+2} − 2 x_k + x_{k−2}) / (4 dt²), which maps A sin ωt to −A sin ωt · sin²(ω dt)/dt².
/// Interior samples must give that discrete cart-table ZMP to rounding (|c| ≈ 0.9 m,
/// eps·|c|/dt² ≈ 2e-12 m/s², ×c_z/g ≈ 2e-13 m; bound 1e-11 m). Against the continuous c̈ the
/// relative error is 1 − sin²(ω dt)/(ω dt)² ≈ (ω dt)²/3 (≈ 1.3e-3 at 1 Hz and 100 Hz): checked
/// as a bound and for its second order (halving dt divides it by 4). The two samples at each
/// end ([`Stencil::Boundary`]) are first order: their rate error is ≈ 0.75 dt·|c⃛| at most
/// (sample 0; dt·|c⃛|/4 at sample 1), so their ZMP error is bounded by dt·|c⃛|·c_z/g.
/// L_G = Σ m_i (c_i − c) × ȯ is 0 up to the rounding of Σ m_i (c_i − c) (≈ 66 kg·1 m·1e-16)
/// times |ȯ| ≤ 0.2 m/s, and L̇_G that over 2 dt: ≲ 1e-13, bound 1e-12.
#[test]
fn sinusoidal_base_translation_gives_cart_table_zmp() {
    let (_, model, centroidal) = humanoid28();
    let home = model.t_world_base_home();
    let q = model.home().to_vec();
    let (ax, wx) = (0.03, 2.0 * std::f64::consts::PI * 1.0);
    let (ay, wy) = (0.02, 2.0 * std::f64::consts::PI * 0.6);
    let mut kin = KinematicsData::new(&model);
    kin.update(&model, &home, &q);
    let c_home = kin.com();
    let run = |dt: f64| -> (f64, f64, f64) {
        let n = (1.0 / dt).round() as usize + 1;
        let samples: Vec<(Isometry3<f64>, Vec<f64>)> = (0..n)
            .map(|k| {
                let t = k as f64 * dt;
                let shift = Vector3::new(ax * (wx * t).sin(), ay * (wy * t).sin(), 0.0);
                (Translation3::from(shift) * home, q.clone())
            })
            .collect();
        let out = whole_body_zmp(&model, &centroidal, &samples, &ZmpSettings::new(dt)).unwrap();
        let (mut discrete, mut continuous, mut l_max): (f64, f64, f64) = (0.0, 0.0, 0.0);
        let jerk = (ax * wx.powi(3)).hypot(ay * wy.powi(3));
        for (k, s) in out.iter().enumerate() {
            let t = k as f64 * dt;
            let zmp = s.zmp.unwrap();
            l_max = l_max.max(s.angular_momentum.norm()).max(s.angular_momentum_rate.norm());
            let h = s.com.z;
            let acc = Vector2::new(-ax * wx * wx * (wx * t).sin(), -ay * wy * wy * (wy * t).sin());
            let c = Vector2::new(s.com.x, s.com.y);
            if s.stencil == Stencil::Boundary {
                let e = (zmp - (c - h / G * acc)).norm();
                let bound = dt * jerk * h / G;
                println!("dt {dt}: boundary sample {k}: ZMP off by {e:.2e} m (bound {bound:.2e})");
                assert!(e < bound, "boundary sample {k}: {e:e} m");
                continue;
            }
            let factor = |w: f64| ((w * dt).sin() / dt).powi(2);
            let acc_discrete =
                Vector2::new(-ax * (wx * t).sin() * factor(wx), -ay * (wy * t).sin() * factor(wy));
            discrete = discrete.max((zmp - (c - h / G * acc_discrete)).norm());
            discrete = discrete.max((s.cart_table_zmp - (c - h / G * acc_discrete)).norm());
            continuous = continuous.max((zmp - (c - h / G * acc)).norm());
            assert!((s.com.z - c_home.z).abs() < 1e-15);
        }
        assert!(l_max < 1e-12, "L_G or L̇_G up to {l_max:e} in a pure translation");
        (discrete, continuous, l_max)
    };
    let (discrete, continuous, l_max) = run(0.01);
    let (_, continuous_half, _) = run(0.005);
    println!(
        "cart-table: discrete {discrete:.2e} m, continuous {continuous:.2e} m (dt/2: \
         {continuous_half:.2e} m, ratio {:.3}); |L_G|, |L̇_G| ≤ {l_max:.2e}",
        continuous / continuous_half
    );
    assert!(discrete < 1e-11, "discrete cart-table ZMP off by {discrete:e} m");
    // Bound (ω dt)²/3 · (c_z/g) A ω², x dominating.
    let bound = (wx * 0.01_f64).powi(2) / 3.0 * c_home.z / G * ax * wx * wx;
    assert!(continuous < 1.01 * bound, "{continuous:e} vs bound {bound:e}");
    assert!((continuous / continuous_half - 4.0).abs() < 0.05, "not second order");
}

/// The model's link data seen by the independent route: for every URDF link with an
/// `<inertial>`, its frame, mass \[kg\], inertial pose in the link frame and inertia \[kg·m²\]
/// in the inertial frame, read straight from the URDF (no merging into bodies).
struct UrdfLinks(Vec<(wpg_model::FrameId, f64, Isometry3<f64>, Matrix3<f64>)>);

impl UrdfLinks {
    fn read(config: &RobotConfig, path: &Path, model: &RobotModel) -> Self {
        let urdf = urdf_rs::read_file(urdf_file(config, path).unwrap()).unwrap();
        let links = urdf
            .links
            .iter()
            .map(|l| {
                let i = &l.inertial.inertia;
                let [x, y, z] = l.inertial.origin.xyz.0;
                let [roll, pitch, yaw] = l.inertial.origin.rpy.0;
                let t = Isometry3::from_parts(
                    Translation3::new(x, y, z),
                    UnitQuaternion::from_euler_angles(roll, pitch, yaw),
                );
                let inertia =
                    Matrix3::new(i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz);
                (model.frame_id(&l.name).unwrap(), l.inertial.mass.value, t, inertia)
            })
            .collect();
        UrdfLinks(links)
    }

    /// Per link: CoM \[m\] and inertial-frame rotation in world.
    fn placements(
        &self,
        model: &RobotModel,
        kin: &mut KinematicsData,
        base: &Isometry3<f64>,
        q: &[f64],
    ) -> Vec<Isometry3<f64>> {
        kin.update(model, base, q);
        self.0.iter().map(|(f, _, t, _)| kin.t_world_frame(model, *f) * t).collect()
    }

    /// P and L_G by central differences of every link's placement along the path
    /// s ↦ (base, q) ⊕ s·v (`integrate`), step h \[s\].
    fn momentum_by_differences(
        &self,
        model: &RobotModel,
        base: &Isometry3<f64>,
        q: &[f64],
        v: &[f64],
        h: f64,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let mut kin = KinematicsData::new(model);
        let at = |kin: &mut KinematicsData, s: f64| {
            let (mut b, mut qs) = (*base, q.to_vec());
            let delta: Vec<f64> = v.iter().map(|x| x * s).collect();
            integrate(&mut b, &mut qs, &delta);
            self.placements(model, kin, &b, &qs)
        };
        let now = self.placements(model, &mut kin, base, q);
        let plus = at(&mut kin, h);
        let minus = at(&mut kin, -h);
        let mass: f64 = self.0.iter().map(|l| l.1).sum();
        let com =
            self.0.iter().zip(&now).map(|(l, t)| l.1 * t.translation.vector).sum::<Vector3<f64>>()
                / mass;
        let (mut p, mut l) = (Vector3::zeros(), Vector3::zeros());
        for (i, &(_, m, _, inertia)) in self.0.iter().enumerate() {
            let c_dot = (plus[i].translation.vector - minus[i].translation.vector) / (2.0 * h);
            let w = log_so3(&(plus[i].rotation * minus[i].rotation.inverse())) / (2.0 * h);
            let r = now[i].rotation.to_rotation_matrix();
            p += m * c_dot;
            l += m * (now[i].translation.vector - com).cross(&c_dot)
                + r.matrix() * inertia * r.matrix().transpose() * w;
        }
        (p, l)
    }
}

/// The analytic route (body twists down the tree, inertias merged per body) against central
/// differences of every URDF link's CoM and orientation (no tree recursion, no merging, no
/// model CoM), at random configurations and velocities (|v| up to 2 rad/s per joint).
///
/// Step h = 3e-6 s balances the truncation h²/6·|x⃛| (|x⃛| ≲ 30 m/s³ → ≈ 5e-11 m/s) and the
/// rounding eps·|x|/h (|x| ≲ 2 m → ≈ 1e-10 m/s) of each link velocity; summed over ~70 kg at
/// levers ≲ 1 m that is ≲ 1e-8 kg·m/s and kg·m²/s: the bound is 1e-7·(1 + |·|), against
/// momenta of 1-100.
#[test]
fn momentum_matches_finite_differences_of_links() {
    for (name, config, model, centroidal) in all_robots() {
        let path = if name == "biped" { fixture("biped.toml") } else { robot_config_path(&name) };
        let links = UrdfLinks::read(&config, &path, &model);
        let mut rng = Rng::new(17);
        let mut data = CentroidalData::new(&model);
        let (mut worst_p, mut worst_l): (f64, f64) = (0.0, 0.0);
        for _ in 0..5 {
            let base = random_base(&mut rng);
            let q = random_posture(&model, &mut rng);
            let v = random_velocity(&model, &mut rng);
            data.update(&model, &centroidal, &base, &q, &v);
            let (p, l) = links.momentum_by_differences(&model, &base, &q, &v, 3e-6);
            let ep = (data.linear_momentum() - p).norm() / (1.0 + p.norm());
            let el = (data.angular_momentum() - l).norm() / (1.0 + l.norm());
            assert!(ep < 1e-7, "{name}: P {} vs {p} (relative {ep:e})", data.linear_momentum());
            assert!(el < 1e-7, "{name}: L_G {} vs {l} (relative {el:e})", data.angular_momentum());
            worst_p = worst_p.max(ep);
            worst_l = worst_l.max(el);
        }
        println!("{name}: relative error P {worst_p:.2e}, L_G {worst_l:.2e}");
    }
}

// ---------------------------------------------------------------------------------------------
// (c) Frame changes

/// A joint motion of humanoid28: every joint oscillates about home (0.15 rad, 0.7-1.9 Hz),
/// base fixed at home. Returns the samples at dt = 0.01 s over 1 s.
fn joint_motion(model: &RobotModel) -> Vec<(Isometry3<f64>, Vec<f64>)> {
    let mut rng = Rng::new(23);
    let waves: Vec<(f64, f64)> =
        (0..model.nq()).map(|_| (rng.range(0.7, 1.9), rng.range(0.0, 6.0))).collect();
    (0..101)
        .map(|k| {
            let t = k as f64 * 0.01;
            let q = model
                .home()
                .iter()
                .zip(&waves)
                .map(|(h, (f, ph))| h + 0.15 * (2.0 * std::f64::consts::PI * f * t + ph).sin())
                .collect();
            (model.t_world_base_home(), q)
        })
        .collect()
}

/// Galilean invariance: adding a constant velocity u to the base adds m u to P and changes
/// neither L_G (Σ m_i (c_i − c) × u = 0) nor any rate; the ZMP moves with the CoM (u horizontal). Both at one
/// configuration (analytic route) and along a trajectory (difference route; positions drift
/// to ≤ 1 m, so rounding grows to ~1e-16·1 m/(2 dt)² per rate: bounds 1e-9).
#[test]
fn momentum_is_galilean_invariant() {
    let (_, model, centroidal) = humanoid28();
    let m = model.mass();
    let mut rng = Rng::new(29);
    let (mut a, mut b) = (CentroidalData::new(&model), CentroidalData::new(&model));
    for _ in 0..10 {
        let base = random_base(&mut rng);
        let q = random_posture(&model, &mut rng);
        let v = random_velocity(&model, &mut rng);
        let u = Vector3::new(rng.range(-2.0, 2.0), rng.range(-2.0, 2.0), rng.range(-2.0, 2.0));
        let mut v_moved = v.clone();
        for i in 0..3 {
            v_moved[i] += u[i];
        }
        a.update(&model, &centroidal, &base, &q, &v);
        b.update(&model, &centroidal, &base, &q, &v_moved);
        assert!((b.linear_momentum() - a.linear_momentum() - m * u).norm() < 1e-12);
        assert!((b.angular_momentum() - a.angular_momentum()).norm() < 1e-12);
    }

    // Horizontal drift only: the ground does not move, so a vertical one changes the CoM's
    // height above it and with it the ZMP.
    let samples = joint_motion(&model);
    let u = Vector3::new(0.8, -0.3, 0.0);
    let moved: Vec<_> = samples
        .iter()
        .enumerate()
        .map(|(k, (base, q))| (Translation3::from(u * (k as f64 * 0.01)) * base, q.clone()))
        .collect();
    let settings = ZmpSettings::new(0.01);
    let still = whole_body_zmp(&model, &centroidal, &samples, &settings).unwrap();
    let drifting = whole_body_zmp(&model, &centroidal, &moved, &settings).unwrap();
    let mut worst: f64 = 0.0;
    for (s, d) in still.iter().zip(&drifting) {
        let offset = |x: &CentroidalSample| x.zmp.unwrap() - Vector2::new(x.com.x, x.com.y);
        for e in [
            (d.angular_momentum - s.angular_momentum).norm(),
            (d.linear_momentum - s.linear_momentum - m * u).norm(),
            (d.linear_momentum_rate - s.linear_momentum_rate).norm(),
            (d.angular_momentum_rate - s.angular_momentum_rate).norm(),
            (offset(d) - offset(s)).norm(),
        ] {
            worst = worst.max(e);
        }
    }
    println!("Galilean trajectory: worst difference {worst:.2e}");
    assert!(worst < 1e-9, "{worst:e}");
    // The joint motion is not trivial: its L_G and whole-body ZMP offsets are large.
    let l_max = still.iter().map(|s| s.angular_momentum.norm()).fold(0.0, f64::max);
    let off_max =
        still.iter().map(|s| (s.zmp.unwrap() - s.cart_table_zmp).norm()).fold(0.0, f64::max);
    assert!(l_max > 1.0 && off_max > 0.01, "L_G {l_max}, ZMP − cart-table {off_max}");
}

/// Turning the whole trajectory about the world z axis by ψ turns P, L_G, their rates and the
/// ZMP by ψ (world frame quantities, no hidden axis).
#[test]
fn momentum_turns_with_the_world() {
    let (_, model, centroidal) = humanoid28();
    let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.7);
    let samples = joint_motion(&model);
    let turned: Vec<_> = samples
        .iter()
        .map(|(base, q)| (Isometry3::from_parts(Translation3::identity(), turn) * base, q.clone()))
        .collect();
    let settings = ZmpSettings::new(0.01);
    let a = whole_body_zmp(&model, &centroidal, &samples, &settings).unwrap();
    let b = whole_body_zmp(&model, &centroidal, &turned, &settings).unwrap();
    let r2 = |p: Vector2<f64>| {
        let v = turn * Vector3::new(p.x, p.y, 0.0);
        Vector2::new(v.x, v.y)
    };
    for (s, t) in a.iter().zip(&b) {
        assert!((turn * s.angular_momentum - t.angular_momentum).norm() < 1e-11);
        assert!((turn * s.linear_momentum_rate - t.linear_momentum_rate).norm() < 1e-9);
        assert!((turn * s.angular_momentum_rate - t.angular_momentum_rate).norm() < 1e-9);
        assert!((r2(s.zmp.unwrap()) - t.zmp.unwrap()).norm() < 1e-12);
    }
}

// ---------------------------------------------------------------------------------------------
// Model checks, errors, allocations

/// The shipped models' inertias are physical (the load checks it) and merge into positive
/// definite body inertias, masses and CoMs as the model has them.
#[test]
fn shipped_inertias_are_physical() {
    for (name, _, model, centroidal) in all_robots() {
        for (b, inertia) in centroidal.body_inertias().iter().enumerate() {
            let lowest = inertia.symmetric_eigenvalues().min();
            assert!(lowest > 0.0, "{name}: body {b} inertia has principal moment {lowest:e}");
            assert_eq!(*inertia, inertia.transpose(), "{name}: body {b}");
        }
        assert_eq!(centroidal.body_inertias().len(), model.nq() + 1);
    }
}

#[test]
fn bad_inertias_and_trajectories_are_refused() {
    let path = fixture("rigid_body.toml");
    let (config, model) = load_robot(&path);
    let urdf = urdf_rs::read_file(urdf_file(&config, &path).unwrap()).unwrap();
    let mut bad = urdf.clone();
    bad.links[0].inertial.inertia.iyy = 2.0; // 0.9 + 0.6 < 2
    let err = CentroidalModel::new(&model, &bad).unwrap_err();
    assert!(matches!(err, CentroidalError::BadInertia { ref link, .. } if link == "body"), "{err}");
    bad = urdf.clone();
    bad.links[0].inertial.inertia.ixx = -0.9;
    assert!(matches!(CentroidalModel::new(&model, &bad), Err(CentroidalError::BadInertia { .. })));
    bad = urdf.clone();
    bad.links[0].inertial.mass.value = 13.0;
    assert!(matches!(
        CentroidalModel::new(&model, &bad),
        Err(CentroidalError::ModelMismatch { .. })
    ));
    let other = urdf_rs::read_file(fixture("biped.urdf")).unwrap();
    assert!(CentroidalModel::new(&model, &other).is_err());
    // Slightly non-physical (as CAD exports ship): kept and listed. The fixture's moments
    // are (ixx, iyy, izz) with iyy the largest after this edit: break by 1 % of the trace.
    bad = urdf.clone();
    let i = &mut bad.links[0].inertial.inertia;
    let (ixx, izz) = (i.ixx, i.izz);
    i.iyy = (ixx + izz) * 1.03;
    let trace = ixx + izz + i.iyy;
    assert!((i.iyy - (ixx + izz)) / trace < 0.05, "the edit breaks it by less than 5 %");
    let kept = CentroidalModel::new(&model, &bad).unwrap();
    assert_eq!(kept.non_physical_links(), ["body"]);
    assert!(CentroidalModel::new(&model, &urdf).unwrap().non_physical_links().is_empty());

    let centroidal = CentroidalModel::new(&model, &urdf).unwrap();
    let base = model.t_world_base_home();
    let ok = vec![(base, Vec::new()); 3];
    let settings = ZmpSettings::new(0.01);
    let run = |s: &[(Pose, Vec<f64>)], st: &ZmpSettings| whole_body_zmp(&model, &centroidal, s, st);
    let poses: Vec<(Pose, Vec<f64>)> = ok.iter().map(|(b, q)| (pose(b), q.clone())).collect();
    assert!(run(&poses, &settings).is_ok());
    assert!(matches!(
        run(&poses[..2], &settings),
        Err(CentroidalError::TooFewSamples { count: 2 })
    ));
    let mut wrong = poses.clone();
    wrong[1].1 = vec![0.0];
    assert!(matches!(run(&wrong, &settings), Err(CentroidalError::JointCount { sample: 1, .. })));
    let mut wrong = poses.clone();
    wrong[2].0.orientation = [0.0, 0.0, 0.0, 0.5];
    assert!(matches!(run(&wrong, &settings), Err(CentroidalError::BadBasePose { sample: 2 })));
    for st in [
        ZmpSettings { dt: 0.0, ..settings },
        ZmpSettings { gravity: f64::NAN, ..settings },
        ZmpSettings { z_ground: f64::INFINITY, ..settings },
    ] {
        assert!(matches!(run(&poses, &st), Err(CentroidalError::Settings(_))));
    }
}

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

/// Counts this thread's allocations (tests run in parallel threads).
struct Counting;

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn update_allocates_nothing() {
    let (_, model, centroidal) = humanoid28();
    let mut rng = Rng::new(31);
    let configs: Vec<_> = (0..20)
        .map(|_| {
            (
                random_base(&mut rng),
                random_posture(&model, &mut rng),
                random_velocity(&model, &mut rng),
            )
        })
        .collect();
    let mut data = CentroidalData::new(&model);
    let before = ALLOCATIONS.with(|c| c.get());
    let mut sum = 0.0;
    for (base, q, v) in &configs {
        data.update(&model, &centroidal, base, q, v);
        sum += data.angular_momentum().norm();
    }
    let allocations = ALLOCATIONS.with(|c| c.get()) - before;
    assert!(sum > 0.0);
    assert_eq!(allocations, 0, "{allocations} allocations in 20 updates");
}

#[test]
fn momentum_matrix_maps_velocities_to_the_angular_momentum() {
    // A_L·v (subtree sums, wpg_model::MomentumJacobian) against L_G summed body by body from
    // the velocities (CentroidalData), random configurations and velocities of every robot;
    // and the yaw inertia against the definition.
    let mut rng = Rng::new(11);
    for (name, _, model, centroidal) in all_robots() {
        let mut jac = wpg_model::MomentumJacobian::new(&model);
        let mut a = nalgebra::Matrix3xX::zeros(model.nv());
        let mut data = CentroidalData::new(&model);
        let mut kin = KinematicsData::new(&model);
        for _ in 0..20 {
            let base = random_base(&mut rng);
            let q = random_posture(&model, &mut rng);
            let v = random_velocity(&model, &mut rng);
            kin.update(&model, &base, &q);
            jac.compute(&model, &centroidal, &kin, &mut a);
            data.update(&model, &centroidal, &base, &q, &v);
            let l = &a * nalgebra::DVector::from_column_slice(&v);
            let truth = data.angular_momentum();
            let scale = 1.0 + truth.norm();
            assert!((l - truth).norm() < 1e-11 * scale, "{name}: {l:?} vs {truth:?}");
            // The base's linear velocity carries no angular momentum about the CoM.
            assert!(a.columns(0, 3).norm() < 1e-12, "{name}");
            // Yaw inertia: the angular momentum of a unit yaw rate of the rigid robot about
            // the vertical through its CoM, Σ J_zz + m ((x − c_x)² + (y − c_y)²).
            let c = kin.com();
            let mut rigid = vec![0.0; model.nv()];
            rigid[5] = 1.0;
            // Rotating about the base origin adds a CoM translation, which carries no L_G.
            let lz = (&a * nalgebra::DVector::from_column_slice(&rigid))[2];
            assert!((jac.yaw_inertia(&kin) - lz).abs() < 1e-11 * (1.0 + lz.abs()), "{name}");
            assert!(c.iter().all(|x| x.is_finite()));
        }
    }
}
