//! Helpers shared by the integration tests and benchmarks of this crate and of `wpg-wbik`:
//! robot loading (the fixtures of `common/model/tests/fixtures`, the shipped robots), a
//! deterministic random generator with random postures and base poses, the Jacobians
//! against central differences, and whether an installed package's robot is there. Not part of the API.

use std::ops::Range;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix3xX, Matrix6xX, Translation3, UnitQuaternion, Vector3};
use wpg_common::config::{RobotConfig, load};

use crate::kinematics::KinematicsData;
use crate::model::RobotModel;
use crate::spatial::log_so3;

/// `common/model/tests/fixtures/<name>`.
pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

/// `config/robots/<name>.toml` of the workspace.
pub fn robot_config_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/robots").join(format!("{name}.toml"))
}

/// `package://` URI of a Talos URDF of the example-robot-data package.
pub fn talos_uri(file: &str) -> String {
    format!("package://example-robot-data/robots/talos_data/robots/{file}")
}

/// Whether the package URI `uri` resolves through the environment's package search path
/// (`WPG_PACKAGE_PATH`, …): if not, a failure under `WPG_REQUIRE_LIVE=1` (as tests/run sets
/// it), else a skip that says why.
pub fn installed(uri: &str) -> bool {
    use crate::resources::{SearchPath, resolve};
    let Err(e) = resolve(uri, Path::new("."), &SearchPath::from_env(Vec::new())) else {
        return true;
    };
    let why = format!(
        "{e} (tests/run installs the robot packages, example-robot-data and moviz, and sets \
         WPG_PACKAGE_PATH)"
    );
    assert!(std::env::var("WPG_REQUIRE_LIVE").as_deref() != Ok("1"), "{why}");
    eprintln!("skipped: {why}");
    false
}

/// Load a robot config and its model, panicking with the error's message.
pub fn load_robot(path: &Path) -> (RobotConfig, RobotModel) {
    let config: RobotConfig = load(path).unwrap_or_else(|e| panic!("{e}"));
    let model =
        RobotModel::load(&config, path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    (config, model)
}

/// The test biped of `tests/fixtures/biped.toml`.
pub fn biped() -> (RobotConfig, RobotModel) {
    load_robot(&fixture("biped.toml"))
}

/// A shipped robot (`humanoid28`, `strider31`).
pub fn shipped_robot(name: &str) -> (RobotConfig, RobotModel) {
    load_robot(&robot_config_path(name))
}

/// The mimic joints [`published_layout`] adds, as (joint, master, multiplier, offset): the
/// right wrist pitch mirrors the left one; a finger on the left hand closes as the left wrist
/// rolls, and a second finger segment follows the first (a chain).
pub const PUBLISHED_MIMICS: [(&str, &str, f64, f64); 3] = [
    ("RWrj1", "LWrj1", -1.0, 0.0),
    ("LFinger1j", "LWrj2", -1.0, 0.2),
    ("LFinger2j", "LFinger1j", 2.0, -0.1),
];

/// The joint [`published_layout`] turns `continuous` (no position limits; the walk does not
/// need it bounded).
pub const PUBLISHED_CONTINUOUS: &str = "LShYaw";

/// humanoid28 as robot description packages commonly publish a humanoid, written under `dir`:
/// `dir/pkgs/humanoid28/urdf/humanoid28.urdf` rooted at a massless `world` link with a
/// `floating` joint to the pelvis, meshes as `package://humanoid28/meshes/…` (the pelvis's
/// visual and collision, the fingers') and one relative (the left hand's, `../meshes/…`),
/// [`PUBLISHED_CONTINUOUS`] continuous, and the mimic joints of [`PUBLISHED_MIMICS`] (the two
/// finger links massless, so mass and CoM are humanoid28's). The robot config
/// `dir/robot.toml` is humanoid28's with `urdf` a `package://` URI found through
/// `package_path = ["pkgs"]`. Returns the config's path.
pub fn published_layout(dir: &Path) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let urdf = std::fs::read_to_string(root.join("models/humanoid28/humanoid28.urdf"))
        .expect("models/humanoid28/humanoid28.urdf");
    let replace_once = |text: &str, old: &str, new: &str| {
        assert_eq!(text.matches(old).count(), 1, "`{old}` is not unique in humanoid28.urdf");
        text.replacen(old, new, 1)
    };
    let mesh = |file: &str| format!(r#"<geometry><mesh filename="{file}"/></geometry>"#);
    let pelvis_box = r#"<geometry><box size="0.18 0.26 0.13"/></geometry>"#;
    assert_eq!(urdf.matches(pelvis_box).count(), 2, "pelvis visual and collision");
    let mut urdf = urdf.replace(pelvis_box, &mesh("package://humanoid28/meshes/pelvis.stl"));
    urdf = replace_once(
        &urdf,
        r#"<geometry><box size="0.09 0.04 0.14"/></geometry><material name="dark"/></visual>
    <collision><origin xyz="0 0 -0.07" rpy="0 0 0"/><geometry><box size="0.09 0.04 0.14"/></geometry></collision>
  </link>
  <link name="RShSagLink">"#,
        &format!(
            r#"{}<material name="dark"/></visual>
  </link>
  <link name="RShSagLink">"#,
            mesh("../meshes/l_hand.stl")
        ),
    );
    urdf = replace_once(
        &urdf,
        r#"  <link name="pelvis">"#,
        "  <link name=\"world\"/>\n  <link name=\"pelvis\">",
    );
    urdf = replace_once(
        &urdf,
        r#"  <joint name="LHipLat" type="revolute">"#,
        r#"  <joint name="reference" type="floating">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="pelvis"/>
  </joint>
  <joint name="LHipLat" type="revolute">"#,
    );
    // The continuous joint: the revolute one without its position limits.
    let revolute = format!(
        r#"<joint name="{PUBLISHED_CONTINUOUS}" type="revolute">
    <parent link="LShLatLink"/>
    <child link="LUpperArm"/>
    <origin xyz="0 0 -0.12" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" velocity="10" effort="60"/>"#
    );
    let continuous = replace_once(
        &replace_once(&revolute, r#"type="revolute""#, r#"type="continuous""#),
        r#"lower="-2.5" upper="2.5" "#,
        "",
    );
    urdf = replace_once(&urdf, &revolute, &continuous);
    let (joint, master, k, o) = PUBLISHED_MIMICS[0];
    urdf = replace_once(
        &urdf,
        &format!(r#"<joint name="{joint}" type="revolute">"#),
        &format!(
            r#"<joint name="{joint}" type="revolute">
    <mimic joint="{master}" multiplier="{k}" offset="{o}"/>"#
        ),
    );
    let finger =
        |link: &str, parent: &str, (joint, master, k, o): (&str, &str, f64, f64), range| {
            let (lower, upper): (f64, f64) = range;
            format!(
                r#"  <link name="{link}">
    <visual><origin xyz="0 0 -0.02" rpy="0 0 0"/>{}</visual>
  </link>
  <joint name="{joint}" type="revolute">
    <parent link="{parent}"/>
    <child link="{link}"/>
    <origin xyz="0.03 0 -0.14" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="{lower}" upper="{upper}" velocity="12" effort="2"/>
    <mimic joint="{master}" multiplier="{k}" offset="{o}"/>
  </joint>
"#,
                mesh("package://humanoid28/meshes/finger.stl")
            )
        };
    let fingers = finger("LFinger1", "LHand", PUBLISHED_MIMICS[1], (-0.3, 0.6))
        + &finger("LFinger2", "LFinger1", PUBLISHED_MIMICS[2], (-1.0, 1.0));
    urdf = replace_once(&urdf, "</robot>", &(fingers + "</robot>"));

    let package = dir.join("pkgs/humanoid28");
    let write = |path: PathBuf, text: &str| {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    };
    write(package.join("urdf/humanoid28.urdf"), &urdf);
    for m in ["pelvis", "l_hand", "finger"] {
        write(package.join(format!("meshes/{m}.stl")), "solid m\nendsolid m\n");
    }
    let config = std::fs::read_to_string(robot_config_path("humanoid28")).unwrap();
    let config = replace_once(
        &config,
        r#"urdf = "../../models/humanoid28/humanoid28.urdf""#,
        r#"urdf = "package://humanoid28/urdf/humanoid28.urdf"
package_path = ["pkgs"]"#,
    );
    let path = dir.join("robot.toml");
    write(path.clone(), &config);
    path
}

pub use wpg_common::rng::Rng;

/// A random posture strictly inside the joint limits (margin 5 % of the range; continuous
/// joints in ±π), mimic joints at their mimic values.
pub fn random_posture(model: &RobotModel, rng: &mut Rng) -> Vec<f64> {
    let mut q = (0..model.nq())
        .map(|j| {
            let lo = model.position_lower()[j].max(-std::f64::consts::PI);
            let hi = model.position_upper()[j].min(std::f64::consts::PI);
            let m = 0.05 * (hi - lo);
            rng.range(lo + m, hi - m)
        })
        .collect::<Vec<f64>>();
    model.apply_mimic(&mut q);
    q
}

/// A random floating-base pose: its origin in \[−1, 1\] × \[−1, 1\] × \[0, 1.5\] m, turned by
/// 0.1-2.5 rad about a random axis.
pub fn random_base(rng: &mut Rng) -> Isometry3<f64> {
    let axis = Vector3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0));
    Isometry3::from_parts(
        Translation3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(0.0, 1.5)),
        UnitQuaternion::from_scaled_axis(axis * rng.range(0.1, 2.5)),
    )
}

/// The largest difference between the Jacobians at (`base`, `q`) — the CoM's and every
/// link's and task frame's, linear and angular rows — and central differences with step `h` of the forward
/// kinematics, over the generalised coordinates `columns`. `displaced(i, h)` is the
/// configuration moved by `h` along coordinate i in the Jacobians' convention (world-frame
/// base translation, world-frame base rotation, then the joints) \[m or rad per unit\].
pub fn jacobians_vs_central_differences(
    model: &RobotModel,
    (base, q): (&Isometry3<f64>, &[f64]),
    columns: Range<usize>,
    h: f64,
    displaced: impl Fn(usize, f64) -> (Isometry3<f64>, Vec<f64>),
) -> f64 {
    let mut data = KinematicsData::new(model);
    data.update(model, base, q);
    let mut j3 = Matrix3xX::zeros(model.nv());
    data.com_jacobian(model, &mut j3);
    let links = model.frame_names().map(|n| model.frame_id(n).unwrap());
    let frames: Vec<_> = links.chain(model.task_frames().all()).collect();
    let j6: Vec<Matrix6xX<f64>> = frames
        .iter()
        .map(|&f| {
            let mut j = Matrix6xX::zeros(model.nv());
            data.frame_jacobian(model, f, &mut j);
            j
        })
        .collect();
    let (mut plus, mut minus) = (KinematicsData::new(model), KinematicsData::new(model));
    let mut worst: f64 = 0.0;
    for i in columns {
        let (bp, qp) = displaced(i, h);
        let (bm, qm) = displaced(i, -h);
        plus.update(model, &bp, &qp);
        minus.update(model, &bm, &qm);
        worst = worst.max(((plus.com() - minus.com()) / (2.0 * h) - j3.column(i)).amax());
        for (&f, j) in frames.iter().zip(&j6) {
            let (tp, tm) = (plus.t_world_frame(model, f), minus.t_world_frame(model, f));
            let lin = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
            let ang = log_so3(&(tp.rotation * tm.rotation.inverse())) / (2.0 * h);
            let col = j.column(i);
            worst = worst
                .max((lin - col.fixed_rows::<3>(0)).amax())
                .max((ang - col.fixed_rows::<3>(3)).amax());
        }
    }
    worst
}
