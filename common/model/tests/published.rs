//! humanoid28 in the layout robot description packages publish (`world` link and floating
//! joint, `package://` and relative meshes, a continuous joint, mimic joints: see
//! `test_support::published_layout`) loads as the same walking robot; mimic joints in the
//! kinematics; what the loader refuses, named.

use std::path::{Path, PathBuf};

use nalgebra::{DVector, Matrix3xX, Matrix6xX};
use wpg_common::config::{RobotConfig, load};
use wpg_model::resources::{SearchPath, resolve, urdf_file};
use wpg_model::test_support::{
    PUBLISHED_CONTINUOUS, PUBLISHED_MIMICS, Rng, jacobians_vs_central_differences,
    published_layout, random_base, random_posture, shipped_robot,
};
use wpg_model::{CentroidalData, KinematicsData, ModelError, MomentumJacobian, Notice, RobotModel};

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("published").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The published layout written under a fresh directory `name`: config path, config, model.
fn published(name: &str) -> (PathBuf, RobotConfig, RobotModel) {
    let path = published_layout(&scratch(name));
    let config: RobotConfig = load(&path).unwrap();
    let model = RobotModel::load(&config, &path).unwrap_or_else(|e| panic!("{e}"));
    (path, config, model)
}

fn index(model: &RobotModel, joint: &str) -> usize {
    model.joint_index(joint).unwrap_or_else(|| panic!("no joint {joint}"))
}

#[test]
fn the_published_layout_loads_as_the_same_walking_robot() {
    let (path, config, model) = published("loads");
    let (_, original) = shipped_robot("humanoid28");
    assert_eq!(
        model.notices(),
        [
            Notice::WorldLinkDropped {
                link: "world".into(),
                joint: "reference".into(),
                base: "pelvis".into()
            },
            Notice::MeshesNotLoaded { count: 5 },
        ]
    );
    assert_eq!(
        model.notices()[1].to_string(),
        "5 visual/collision meshes not loaded (kinematics only)"
    );
    assert!(model.frame_id("world").is_none() && model.frame_id("pelvis").is_some());
    assert_eq!(model.gait_geometry(), original.gait_geometry());
    assert_eq!(model.mass(), original.mass());
    assert_eq!(model.t_world_base_home(), original.t_world_base_home());
    // Every URDF joint is in q: humanoid28's in its order, the fingers after the left wrist.
    let mut expected: Vec<String> = original.joint_names().to_vec();
    let after = expected.iter().position(|n| n == "LWrj2").unwrap() + 1;
    expected.splice(after..after, ["LFinger1j".to_owned(), "LFinger2j".to_owned()]);
    assert_eq!(model.joint_names(), expected);
    // The continuous joint is unbounded; its velocity limit is the URDF's.
    let c = index(&model, PUBLISHED_CONTINUOUS);
    assert_eq!(
        (model.position_lower()[c], model.position_upper()[c]),
        (f64::NEG_INFINITY, f64::INFINITY)
    );
    assert_eq!(model.velocity_limit()[c], 10.0);
    // Mimics, chains composed: LFinger2j = 2·(−LWrj2 + 0.2) − 0.1 = −2·LWrj2 + 0.3.
    let m: Vec<_> = model
        .mimics()
        .iter()
        .map(|m| {
            (
                model.joint_names()[m.joint].as_str(),
                model.joint_names()[m.master].as_str(),
                m.multiplier,
                m.offset,
            )
        })
        .collect();
    // In the order they are set: depth in the chain, then joint order.
    assert_eq!(m[0], ("LFinger1j", "LWrj2", -1.0, 0.2));
    assert_eq!(m[1], ("RWrj1", "LWrj1", -1.0, 0.0));
    assert_eq!((m[2].0, m[2].1, m[2].2), ("LFinger2j", "LWrj2", -2.0));
    assert!((m[2].3 - 0.3).abs() < 1e-15);
    let tag = model.mimics()[2];
    assert_eq!(
        (tag.tag_master, tag.tag_multiplier, tag.tag_offset),
        (index(&model, "LFinger1j"), 2.0, -0.1)
    );
    // Home of a mimic joint is its mimic value; the rest is humanoid28's.
    for (j, name) in model.joint_names().iter().enumerate() {
        let want = match name.as_str() {
            "LFinger1j" => 0.2,
            "LFinger2j" => 2.0 * 0.2 - 0.1,
            _ => original.home()[index(&original, name)],
        };
        assert_eq!(model.home()[j], want, "{name}");
    }
    // The master's range is what its mimics allow: LFinger1j ∈ [−0.3, 0.6] gives LWrj2 ∈
    // [−0.4, 0.5], LFinger2j ∈ [−1, 1] gives [−0.35, 0.65]; velocity 12 / |−2| = 6 rad/s.
    let w = index(&model, "LWrj2");
    assert!((model.position_lower()[w] + 0.35).abs() < 1e-12, "{}", model.position_lower()[w]);
    assert!((model.position_upper()[w] - 0.5).abs() < 1e-12, "{}", model.position_upper()[w]);
    assert_eq!(model.velocity_limit()[w], 6.0);
    for mimic in model.mimics() {
        let (lo, hi) = (model.position_lower()[mimic.master], model.position_upper()[mimic.master]);
        for q in [lo, hi] {
            let mut posture = model.home().to_vec();
            posture[mimic.master] = q;
            model.apply_mimic(&mut posture);
            let v = posture[mimic.joint];
            let j = mimic.joint;
            assert!(model.position_lower()[j] <= v && v <= model.position_upper()[j], "{j}: {v}");
        }
    }
    let w1 = index(&model, "LWrj1");
    assert_eq!((model.position_lower()[w1], model.position_upper()[w1]), (-1.0, 1.0));

    // Every mesh filename resolves with the resolver a visualiser uses.
    let urdf_path = urdf_file(&config, &path).unwrap();
    let urdf = urdf_rs::read_file(&urdf_path).unwrap();
    let search = SearchPath::for_robot(&config, &path);
    let package = path.parent().unwrap().join("pkgs/humanoid28");
    let mut found = Vec::new();
    for link in &urdf.links {
        let geometry = link
            .visual
            .iter()
            .map(|v| &v.geometry)
            .chain(link.collision.iter().map(|c| &c.geometry));
        for g in geometry {
            if let urdf_rs::Geometry::Mesh { filename, .. } = g {
                let file = resolve(filename, urdf_path.parent().unwrap(), &search).unwrap();
                found.push(file.canonicalize().unwrap());
            }
        }
    }
    let mesh = |m: &str| package.join("meshes").join(m).canonicalize().unwrap();
    assert_eq!(
        found,
        [
            mesh("pelvis.stl"),
            mesh("pelvis.stl"),
            mesh("l_hand.stl"),
            mesh("finger.stl"),
            mesh("finger.stl")
        ]
    );
}

/// Frame, CoM and centroidal-momentum Jacobians of the mimic model against central differences
/// of the forward kinematics moved through the mimic relation: displacing a master moves its
/// mimics, displacing a mimic joint alone is undone by the relation (zero column).
#[test]
fn mimic_jacobians_match_finite_differences_through_the_mimic_relation() {
    let (_, _, model) = published("jacobians");
    let mut rng = Rng::new(5);
    let mut data = KinematicsData::new(&model);
    let mut j6 = Matrix6xX::zeros(model.nv());
    let mut j3 = Matrix3xX::zeros(model.nv());
    let finger = model.frame_id("LFinger2").unwrap();
    for _ in 0..3 {
        let base = random_base(&mut rng);
        let q = random_posture(&model, &mut rng);
        // The joints only: a step of joint i − 6, then the mimic relation.
        let moved = |i: usize, step: f64| {
            let mut q = q.clone();
            q[i - 6] += step;
            model.apply_mimic(&mut q);
            (base, q)
        };
        let worst =
            jacobians_vs_central_differences(&model, (&base, &q), 6..model.nv(), 1e-6, moved);
        assert!(worst < 1e-6, "Jacobians vs finite differences off by {worst:e}");
        // The fold is not vacuous: the wrist roll moves the last finger segment by its own
        // rotation plus −2× that of the chain, and the mimic columns are zero.
        data.update(&model, &base, &q);
        data.com_jacobian(&model, &mut j3);
        data.frame_jacobian(&model, finger, &mut j6);
        let w = 6 + index(&model, "LWrj2");
        assert!(j6.column(w).fixed_rows::<3>(3).norm() > 0.5);
        for m in model.mimics() {
            assert_eq!(j6.column(6 + m.joint).norm(), 0.0);
            assert_eq!(j3.column(6 + m.joint).norm(), 0.0);
        }
    }

    // A_L·v against the angular momentum summed body by body, for velocities that keep the
    // mimic relation (v_mimic = multiplier·v_master), which the body sum reads joint by joint.
    let centroidal = model.centroidal().clone();
    let mut jac = MomentumJacobian::new(&model);
    let mut a = Matrix3xX::zeros(model.nv());
    let mut momentum = CentroidalData::new(&model);
    for _ in 0..5 {
        let base = random_base(&mut rng);
        let q = random_posture(&model, &mut rng);
        let mut v: Vec<f64> = (0..model.nv()).map(|_| rng.range(-1.0, 1.0)).collect();
        for m in model.mimics() {
            v[6 + m.joint] = m.multiplier * v[6 + m.master];
        }
        data.update(&model, &base, &q);
        jac.compute(&model, &centroidal, &data, &mut a);
        momentum.update(&model, &centroidal, &base, &q, &v);
        let l = &a * DVector::from_column_slice(&v);
        let truth = momentum.angular_momentum();
        assert!((l - truth).norm() < 1e-11 * (1.0 + truth.norm()), "{l:?} vs {truth:?}");
        let r = 6 + index(&model, "RWrj1");
        assert_eq!(a.column(r).norm(), 0.0);
    }
}

/// The published layout's URDF text with `edit` applied, loaded with its config.
fn load_edited(name: &str, edit: impl FnOnce(String) -> String) -> Result<RobotModel, ModelError> {
    let path = published_layout(&scratch(name));
    let config: RobotConfig = load(&path).unwrap();
    let text = std::fs::read_to_string(urdf_file(&config, &path).unwrap()).unwrap();
    let edited = edit(text.clone());
    assert_ne!(edited, text, "the edit changed nothing");
    let urdf = urdf_rs::read_from_string(&edited).unwrap();
    RobotModel::from_urdf(&urdf, &config)
}

fn refused(name: &str, edit: impl FnOnce(String) -> String) -> String {
    match load_edited(name, edit) {
        Ok(_) => panic!("{name}: loaded"),
        Err(e) => e.to_string(),
    }
}

const FLOATING: &str = r#"<joint name="reference" type="floating">"#;

#[test]
fn unsupported_bases_and_joints_are_refused_by_name() {
    let err =
        refused("fixed_root", |t| t.replace(FLOATING, r#"<joint name="reference" type="fixed">"#));
    assert!(
        err.starts_with(
            "joint `reference` (fixed) attaches the robot to the root link `world`, a fixed base"
        ),
        "{err}"
    );
    assert!(err.contains("needs a free base"), "{err}");
    let err = refused("planar_root", |t| {
        t.replace(FLOATING, r#"<joint name="reference" type="planar">"#)
    });
    assert!(
        err.starts_with("joint `reference` (planar) attaches the robot to the root link `world`"),
        "{err}"
    );
    // A revolute joint of the tree made a `kind` joint.
    let retyped = |joint: &str, kind: &str| {
        refused(&format!("{joint}_{kind}"), |t| {
            t.replace(
                &format!(r#"<joint name="{joint}" type="revolute">"#),
                &format!(r#"<joint name="{joint}" type="{kind}">"#),
            )
        })
    };
    for (joint, kind, start) in [
        ("WaistYaw", "planar", "joint `WaistYaw` has unsupported type `planar`: a planar joint"),
        (
            "LElbj",
            "floating",
            "joint `LElbj` has unsupported type `floating`: a floating joint is supported only as \
             the floating base",
        ),
        ("LElbj", "spherical", "joint `LElbj` has unsupported type `spherical`"),
    ] {
        let err = retyped(joint, kind);
        assert!(err.starts_with(start), "{err}");
    }
    // A floating joint from a root link that is a body (it has mass).
    let err = refused("massive_world", |t| {
        t.replace(
            r#"<link name="world"/>"#,
            r#"<link name="world"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>"#,
        )
    });
    assert!(err.starts_with("joint `reference` has unsupported type `floating`"), "{err}");
    assert!(err.contains("root link `world` has mass or geometry"), "{err}");
}

#[test]
fn bad_mimics_are_refused_naming_both_joints() {
    let mimic = r#"<mimic joint="LWrj2" multiplier="-1" offset="0.2"/>"#;
    let err = refused("mimic_missing", |t| {
        t.replace(mimic, r#"<mimic joint="LThumb" multiplier="-1"/>"#)
    });
    assert_eq!(err, "joint `LFinger1j` mimics `LThumb`: the URDF has no such joint");
    let err = refused("mimic_fixed", |t| t.replace(mimic, r#"<mimic joint="l_sole_joint"/>"#));
    assert_eq!(
        err,
        "joint `LFinger1j` mimics `l_sole_joint`: `l_sole_joint` is a fixed joint, which has no position"
    );
    // LFinger1j → LFinger2j → LFinger1j.
    let err = refused("mimic_loop", |t| t.replace(mimic, r#"<mimic joint="LFinger2j"/>"#));
    assert!(
        err.starts_with("joint `LFinger2j` mimics `LFinger1j`: the mimic chain is a loop"),
        "{err}"
    );
    let err =
        refused("mimic_nan", |t| t.replace(mimic, r#"<mimic joint="LWrj2" multiplier="nan"/>"#));
    assert!(err.starts_with("joint `LFinger1j` mimics `LWrj2`: multiplier NaN"), "{err}");
    // Limits that leave the master nothing: LFinger1j ∈ [−0.3, 0.6] needs LWrj2 ∈ [0.9, 1.8] at
    // offset 1.5, outside its [−0.8, 0.8]; at offset 1.4 the one point 0.8 (no range either).
    let err = refused("mimic_no_range", |t| {
        t.replace(mimic, r#"<mimic joint="LWrj2" multiplier="-1" offset="1.5"/>"#)
    });
    assert_eq!(
        err,
        "joint `LFinger1j` mimics `LWrj2`: its limits [-0.3, 0.6] leave `LWrj2` no range \
         within [-0.8, 0.8]"
    );
    let err = refused("mimic_one_point", |t| {
        t.replace(mimic, r#"<mimic joint="LWrj2" multiplier="-1" offset="1.4"/>"#)
    });
    assert!(
        err.starts_with(
            "joint `LFinger1j` mimics `LWrj2`: its limits [-0.3, 0.6] leave `LWrj2` no range"
        ),
        "{err}"
    );
    // A fixed joint's tag is ignored, with a notice (reduced models weld a gripper and keep
    // its fingers' tags).
    let model = load_edited("mimic_fixed_joint", |t| {
        t.replace(
            r#"<joint name="l_sole_joint" type="fixed">"#,
            r#"<joint name="l_sole_joint" type="fixed"><mimic joint="LAnkLat"/>"#,
        )
    })
    .unwrap();
    assert_eq!(model.mimics().len(), PUBLISHED_MIMICS.len());
    assert_eq!(
        model.notices().last().unwrap().to_string(),
        "<mimic> of 1 fixed joints ignored (a fixed joint does not move): l_sole_joint"
    );
}

#[test]
fn a_home_that_contradicts_a_mimic_is_refused() {
    let path = published_layout(&scratch("mimic_home"));
    let mut config: RobotConfig = load(&path).unwrap();
    config.home.insert("LFinger1j".into(), 0.0);
    let err = RobotModel::load(&config, &path).unwrap_err().to_string();
    assert!(
        err.starts_with(
            "joint `LFinger1j` mimics `LWrj2`: `home.LFinger1j` = 0 contradicts its mimic value 0.2"
        ),
        "{err}"
    );
    // Its mimic value is accepted.
    config.home.insert("LFinger1j".into(), 0.2);
    RobotModel::load(&config, &path).unwrap();
}

#[test]
fn every_urdf_joint_of_the_published_mimics_is_present() {
    // PUBLISHED_MIMICS is what the layout wrote: each mimic joint reads its master's tag.
    let (path, config, _) = published("tags");
    let urdf = urdf_rs::read_file(urdf_file(&config, &path).unwrap()).unwrap();
    for (joint, master, k, o) in PUBLISHED_MIMICS {
        let tag =
            urdf.joints.iter().find(|j| j.name == joint).and_then(|j| j.mimic.clone()).unwrap();
        assert_eq!((tag.joint.as_str(), tag.multiplier, tag.offset), (master, Some(k), Some(o)));
    }
}

/// A value that breaks things more often than a uniform draw does.
fn nasty(rng: &mut Rng) -> f64 {
    [0.0, -1.0, 1.0, 2.5, -0.2, 1e-300, f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e9]
        [rng.below(10)]
}

/// Thousands of random edits of the published layout (joint types, mimic tags, limits, axes,
/// reparented joints, removed links): the loader answers every one with a model or an error,
/// never a panic, and an accepted model keeps its mimics within their limits at home.
#[test]
fn no_urdf_edit_makes_the_loader_panic() {
    let path = published_layout(&scratch("fuzz"));
    let config: RobotConfig = load(&path).unwrap();
    let original = urdf_rs::read_file(urdf_file(&config, &path).unwrap()).unwrap();
    let types = [
        urdf_rs::JointType::Revolute,
        urdf_rs::JointType::Continuous,
        urdf_rs::JointType::Prismatic,
        urdf_rs::JointType::Fixed,
        urdf_rs::JointType::Floating,
        urdf_rs::JointType::Planar,
        urdf_rs::JointType::Spherical,
    ];
    let mut rng = Rng::new(13);
    let (mut loaded, mut refused) = (0, 0);
    for _ in 0..2000 {
        let mut urdf = original.clone();
        for _ in 0..1 + rng.below(3) {
            let nj = urdf.joints.len();
            let j = rng.below(nj);
            let other = urdf.joints[rng.below(nj)].name.clone();
            let joint = &mut urdf.joints[j];
            match rng.below(8) {
                0 => joint.joint_type = types[rng.below(types.len())].clone(),
                1 => {
                    joint.mimic = Some(urdf_rs::Mimic {
                        joint: if rng.below(4) == 0 { "nowhere".into() } else { other },
                        multiplier: Some(nasty(&mut rng)),
                        offset: Some(nasty(&mut rng)),
                    })
                }
                2 => joint.limit.lower = nasty(&mut rng),
                3 => joint.limit.upper = nasty(&mut rng),
                4 => joint.limit.velocity = nasty(&mut rng),
                5 => joint.axis.xyz.0 = [nasty(&mut rng), 0.0, 0.0],
                6 => {
                    let link = urdf.links[rng.below(urdf.links.len())].name.clone();
                    joint.parent.link = link;
                }
                _ => {
                    let l = rng.below(urdf.links.len());
                    urdf.links.remove(l);
                }
            }
        }
        let result = std::panic::catch_unwind(|| RobotModel::from_urdf(&urdf, &config));
        match result {
            Err(_) => panic!("the loader panicked on {urdf:?}"),
            Ok(Err(e)) => {
                assert!(!e.to_string().is_empty());
                refused += 1;
            }
            Ok(Ok(model)) => {
                for m in model.mimics() {
                    let (j, h) = (m.joint, model.home()[m.joint]);
                    assert!(model.position_lower()[j] <= h && h <= model.position_upper()[j]);
                }
                loaded += 1;
            }
        }
    }
    println!("{loaded} edits loaded, {refused} refused");
    assert!(loaded > 100 && refused > 100, "{loaded} loaded, {refused} refused");
}
