//! New robots (issue 13, items 4-5): `wpg robot init` on every URDF the project ships
//! (humanoid28, strider31) or installs (Talos of `example-robot-data`), its config's paper walk
//! through the IK; `wpg robot check` naming a wrong frame; the shipped Talos config walked
//! through the IK. Talos comes from the package search path (`WPG_PACKAGE_PATH`, which
//! tests/run points at its test environment's `example-robot-data`): without it the Talos
//! tests say so and pass, unless `WPG_REQUIRE_LIVE=1`, which makes them fail.

use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::Isometry3;
use wpg::robot::swap_robot;
use wpg::robot_check::check;
use wpg::robot_init::{InitOptions, ankles_midpoint, propose, urdf_and_key};
use wpg::sim::{ScenarioRun, simulate};
use wpg_common::config::{Frame, RobotConfig, Scenario, load};
use wpg_model::resources::{SearchPath, resolve};
use wpg_model::{KinematicsData, RobotModel};

mod common;
use common::root;
use wpg_model::test_support::{installed, talos_uri};

/// The paper walk with the robot config at `robot`, through the IK.
fn paper_walk(robot: &Path) -> (Scenario, ScenarioRun) {
    let mut s = Scenario::load(&root().join("config/scenarios/paper_fig10.toml")).unwrap();
    swap_robot(&mut s, robot).unwrap_or_else(|e| panic!("{e:#}"));
    let run = simulate(&s, true).unwrap_or_else(|e| panic!("{}: {e:#}", robot.display()));
    (s, run)
}

/// Worst feet position \[m\], orientation \[rad\] and CoM \[m\] errors, after checking every joint
/// against its position and velocity limits at every tick.
fn worst_errors(model: &RobotModel, run: &ScenarioRun) -> [f64; 3] {
    let (lo, hi, vmax) = (model.position_lower(), model.position_upper(), model.velocity_limit());
    let mut worst = [0.0f64; 3];
    for j in &run.joints {
        let e = &j.errors;
        worst =
            [worst[0].max(e.feet_position), worst[1].max(e.feet_orientation), worst[2].max(e.com)];
        for (k, (&q, &v)) in j.q.iter().zip(&j.q_vel).enumerate() {
            let name = &model.joint_names()[k];
            assert!(lo[k] <= q && q <= hi[k], "tick {}: {name} = {q}", j.header.tick);
            assert!(v.abs() <= vmax[k], "tick {}: {name} at {v} rad/s", j.header.tick);
        }
    }
    worst
}

/// `init` on `urdf` (a path or URI), written next to a scratch config: it loads as written,
/// stands the CoM over the ankles at the height it chose, and its paper walk through the IK
/// tracks the feet within 1e-6 m / 1e-6 rad at every tick within the joint limits. Returns the
/// config's path.
fn init_and_walk(urdf: &str, label: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("robot-init");
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join(format!("{label}.toml"));
    let started = Instant::now();
    let (path, key) = urdf_and_key(urdf, Some(&out)).unwrap_or_else(|e| panic!("{e:#}"));
    let proposal =
        propose(&path, &key, &InitOptions::default()).unwrap_or_else(|e| panic!("{label}: {e:#}"));
    let text = proposal.to_toml();
    let took = started.elapsed();
    std::fs::write(&out, &text).unwrap();
    let config: RobotConfig = load(&out).unwrap_or_else(|e| panic!("{label}: {e}\n{text}"));
    assert_eq!(config, proposal.config, "{label}: the printed config is not the proposal");
    for line in text.lines() {
        assert!(line.chars().count() <= 100, "{label}: line too long: {line}");
    }

    let model = RobotModel::load(&config, &out).unwrap_or_else(|e| panic!("{label}: {e}"));
    let g = model.gait_geometry();
    let mid = ankles_midpoint(&g);
    assert!((g.h_com() - proposal.com_height).abs() < 1e-6, "{label}: h_com {}", g.h_com());
    assert!(
        (g.home_com[0] - mid[0]).hypot(g.home_com[1] - mid[1]) < 1e-6,
        "{label}: CoM {:?} not over the ankles {mid:?}",
        g.home_com
    );
    let knees = &proposal.legs.map(|l| model.home()[model.joint_index(&l.pitch[1]).unwrap()]);
    assert!(knees.iter().all(|k| k.abs() > 0.3), "{label}: knees {knees:?} barely bent");

    let (_, run) = paper_walk(&out);
    assert_eq!(run.landings.len(), 32, "{label}");
    let worst = worst_errors(&model, &run);
    assert!(worst[0] < 1e-6 && worst[1] < 1e-6, "{label}: feet {worst:?}");
    println!(
        "{label}: init {:.3} s; {} joints, {:.2} kg, sole {} x {} m, CoM {:.4} m above the soles; \
         paper walk: feet {:.1e} m / {:.1e} rad, CoM {:.1e} m",
        took.as_secs_f64(),
        model.nq(),
        model.mass(),
        config.sole.length_m,
        config.sole.width_m,
        g.h_com(),
        worst[0],
        worst[1],
        worst[2]
    );
    out
}

/// The shipped config of `robot` and the one `init` proposes for its URDF agree on what the
/// URDF fixes: the frames (the ankles in position: init names the foot link) and the sole,
/// which is the generator's sole box.
fn agrees_with_shipped(robot: &str) {
    let urdf = root().join(format!("models/{robot}/{robot}.urdf"));
    let out = init_and_walk(urdf.to_str().unwrap(), robot);
    let shipped_path = root().join(format!("config/robots/{robot}.toml"));
    let shipped: RobotConfig = load(&shipped_path).unwrap();
    let proposed: RobotConfig = load(&out).unwrap();
    let (s, p) = (&shipped.frames, &proposed.frames);
    assert_eq!(
        [&s.left_sole, &s.right_sole, &s.waist, &s.torso],
        [&p.left_sole, &p.right_sole, &p.waist, &p.torso],
        "{robot}"
    );
    assert_eq!(shipped.sole, proposed.sole, "{robot}");
    let ankles = |c: &RobotConfig, path: &Path| {
        let g = RobotModel::load(c, path).unwrap().gait_geometry();
        [g.l_ankle_in_sole, g.r_ankle_in_sole]
    };
    let (a, b) = (ankles(&shipped, &shipped_path), ankles(&proposed, &out));
    for (x, y) in a.iter().flatten().zip(b.iter().flatten()) {
        assert!((x - y).abs() < 1e-9, "{robot}: ankles {a:?} vs {b:?}");
    }
}

#[test]
fn init_on_humanoid28_walks_and_agrees_with_its_shipped_config() {
    agrees_with_shipped("humanoid28");
}

#[test]
fn init_on_strider31_walks_and_agrees_with_its_shipped_config() {
    agrees_with_shipped("strider31");
}

/// [`init_and_walk`] on the Talos URDF `file` of example-robot-data: its URI, the config's
/// path and the config; `None` when the package is not installed (see [`installed`]).
fn init_and_walk_talos(file: &str) -> Option<(String, PathBuf, RobotConfig)> {
    let uri = talos_uri(file);
    if !installed(&uri) {
        return None;
    }
    let out = init_and_walk(&uri, file.trim_end_matches(".urdf"));
    let config = load(&out).unwrap();
    Some((uri, out, config))
}

#[test]
fn init_on_talos_reduced_measures_its_mesh_sole_and_walks() {
    let Some((_, _, c)) = init_and_walk_talos("talos_reduced.urdf") else { return };
    assert_eq!(
        [&c.frames.left_sole, &c.frames.left_ankle, &c.frames.waist, &c.frames.torso]
            .map(|f| f.link.as_str()),
        ["left_sole_link", "leg_left_6_link", "base_link", "torso_2_link"]
    );
    // The foot's collision mesh spans about 0.221 x 0.134 m (its box twin,
    // talos_reduced_box.urdf, has a 0.21 x 0.13 m foot box); the centred rectangle is cut at
    // the toe, 0.1046 m ahead of the sole frame.
    assert!((c.sole.length_m - 0.2091).abs() < 2e-4 && (c.sole.width_m - 0.1344).abs() < 2e-4);
}

#[test]
fn init_on_talos_box_measures_its_foot_box() {
    let Some((uri, _, c)) = init_and_walk_talos("talos_reduced_box.urdf") else { return };
    let urdf = std::fs::read_to_string(
        resolve(&uri, Path::new("."), &SearchPath::from_env(Vec::new())).unwrap(),
    )
    .unwrap();
    // The box of the left foot as the URDF states it.
    let at = urdf.find("<link name=\"leg_left_6_link\"").unwrap();
    let size = &urdf[at..][urdf[at..].find("<box size=\"").unwrap() + 11..];
    let size: Vec<f64> =
        size[..size.find('"').unwrap()].split_whitespace().map(|v| v.parse().unwrap()).collect();
    assert!(
        (c.sole.length_m - size[0]).abs() < 1e-4 && (c.sole.width_m - size[1]).abs() < 1e-4,
        "sole {:?} vs box {size:?}",
        c.sole
    );
}

#[test]
fn init_on_talos_full_v2_with_mimic_grippers_walks() {
    let Some((_, out, c)) = init_and_walk_talos("talos_full_v2.urdf") else { return };
    let model = RobotModel::load(&c, &out).unwrap();
    // 44 revolute joints, 12 of them gripper joints that mimic another: none in [home].
    assert_eq!((model.nq(), model.mimics().len()), (44, 12));
    for m in model.mimics() {
        let name = &model.joint_names()[m.joint];
        assert!(name.starts_with("gripper_") && !c.home.contains_key(name), "{name}");
    }
}

/// `urdf` without the links `links` and the (fixed) joints whose child they are, cut from its
/// text.
fn without_links(urdf: &str, links: &[&str]) -> String {
    let mut text = urdf.to_owned();
    // The element starting at `at`: up to its `/>` if it closes itself, else its `</tag>`.
    let cut = |text: &mut String, at: usize, tag: &str| {
        let head = at + text[at..].find('>').unwrap();
        let end = if text[..head].ends_with('/') {
            head + 1
        } else {
            let close = format!("</{tag}>");
            at + text[at..].find(&close).unwrap() + close.len()
        };
        text.replace_range(at..end, "");
    };
    for link in links {
        let at = text.find(&format!("<link name=\"{link}\"")).unwrap_or_else(|| panic!("{link}"));
        cut(&mut text, at, "link");
        let child = text.find(&format!("<child link=\"{link}\"")).unwrap();
        let at = text[..child].rfind("<joint ").unwrap();
        assert!(text[at..child].contains("type=\"fixed\""), "{link}: not a fixed joint's child");
        cut(&mut text, at, "joint");
    }
    text
}

/// What [`soleless_init`] measured: how far the proposed sole frames are from the shipped
/// ones, and how far the paper walk through the IK moves the joints from the shipped
/// config's walk.
#[derive(Debug)]
struct Soleless {
    /// The proposed sole frames' origins in the shipped sole frames, left and right \[m\], and
    /// their largest turn from them \[rad\].
    offset: [[f64; 3]; 2],
    angle: f64,
    /// The largest difference of the sole's length and width \[m\].
    sole: f64,
    /// The largest joint difference over the walk \[rad\].
    joints: f64,
}

/// The shipped config `robot` (a file of config/robots) on its URDF (at `urdf`, resolved) with
/// the sole links `soles` and their fixed joints removed: `init` proposes the sole frames, the
/// shipped config with them in place of its sole links passes `robot check` and walks the
/// paper walk through the IK, compared with the shipped config's.
fn soleless_init(robot: &str, urdf: &Path, soles: [&str; 2]) -> Soleless {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("robot-init-soleless");
    std::fs::create_dir_all(&dir).unwrap();
    let text = without_links(&std::fs::read_to_string(urdf).unwrap(), &soles);
    let cut = dir.join(format!("{robot}.urdf"));
    std::fs::write(&cut, &text).unwrap();
    // The mesh files of a package:// URI resolve anywhere; relative ones next to the URDF.
    assert!(!text.contains("filename=\"meshes/") && !text.contains("filename=\"../"));
    let proposal = propose(&cut, &cut, &InitOptions::default()).unwrap_or_else(|e| panic!("{e:#}"));
    assert!(proposal.soles_proposed);

    let shipped_path = root().join(format!("config/robots/{robot}.toml"));
    let shipped: RobotConfig = load(&shipped_path).unwrap();
    let mut config = shipped.clone();
    config.urdf = cut.clone();
    config.frames.left_sole = proposal.config.frames.left_sole.clone();
    config.frames.right_sole = proposal.config.frames.right_sole.clone();
    let path = dir.join(format!("{robot}.toml"));
    std::fs::write(&path, toml::to_string(&config).unwrap()).unwrap();
    let scenario = root().join("config/scenarios/paper_fig10.toml");
    let report = check(&path, &scenario, 0.05).unwrap_or_else(|e| panic!("{e:#}"));
    let shipped_report = check(&shipped_path, &scenario, 0.05).unwrap();
    assert_eq!(report.walk.landings, 32, "{robot}");
    // No more ticks at a limit than the shipped config's walk (Talos' hip yaw velocity).
    assert!(report.walk.not_ok <= shipped_report.walk.not_ok, "{robot}: {:?}", report.walk);

    let (a, b) = (
        RobotModel::load(&shipped, &shipped_path).unwrap(),
        RobotModel::load(&config, &path).unwrap(),
    );
    let at_zero = |m: &RobotModel| {
        let mut data = KinematicsData::new(m);
        data.update(m, &Isometry3::identity(), &vec![0.0; m.nq()]);
        let f = m.task_frames();
        [f.left_sole, f.right_sole].map(|s| data.t_world_frame(m, s))
    };
    let (shipped_soles, proposed_soles) = (at_zero(&a), at_zero(&b));
    let offset =
        [0, 1].map(|i| (shipped_soles[i].inverse() * proposed_soles[i]).translation.vector.into());
    let angle = (0..2)
        .map(|i| shipped_soles[i].rotation.angle_to(&proposed_soles[i].rotation))
        .fold(0.0, f64::max);
    let p = &proposal.config.sole;
    let sole =
        (p.length_m - shipped.sole.length_m).abs().max((p.width_m - shipped.sole.width_m).abs());
    let ((_, walk_a), (_, walk_b)) = (paper_walk(&shipped_path), paper_walk(&path));
    assert_eq!(walk_a.joints.len(), walk_b.joints.len(), "{robot}");
    let joints = walk_a
        .joints
        .iter()
        .zip(&walk_b.joints)
        .flat_map(|(x, y)| x.q.iter().zip(&y.q).map(|(u, v)| (u - v).abs()))
        .fold(0.0, f64::max);
    let measured = Soleless { offset, angle, sole, joints };
    println!(
        "{robot} without its sole links: {measured:?}; {} ticks not Ok ({} shipped)",
        report.walk.not_ok, shipped_report.walk.not_ok
    );
    measured
}

/// The sole links of the models the project writes are the centres of their foot boxes'
/// bottom faces (strider31's ankle 15 mm behind it): the proposal is them, and the walk is
/// the same.
#[test]
fn init_without_sole_links_proposes_the_shipped_models_soles() {
    for (robot, soles) in
        [("humanoid28", ["l_sole", "r_sole"]), ("strider31", ["left_sole_link", "right_sole_link"])]
    {
        let urdf = root().join(format!("models/{robot}/{robot}.urdf"));
        let m = soleless_init(robot, &urdf, soles);
        assert!(m.offset.iter().flatten().all(|d| d.abs() < 1e-9), "{robot}: {m:?}");
        assert!(m.angle < 1e-9 && m.sole < 1e-9, "{robot}: {m:?}");
        assert!(m.joints < 1e-9, "{robot}: {m:?}");
    }
}

/// Talos' sole links are under its ankle axes, which are not above the middle of its feet:
/// the flat bottom of its foot mesh runs from 106 mm behind the sole link to 95 mm ahead
/// (x; ±60 mm across), so the proposal is 5.7 mm behind the sole link, as level and as low
/// (the mesh's bottom is 0.4 mm below the link) and its rectangle 0.2007 × 0.1192 m (the
/// shipped config's, centred on the sole link in the bounding box of the whole foot below the
/// ankle, is 0.2091 × 0.1344 m). The walk through the IK is as good (the same 20 ticks at the
/// hip yaw velocity limit), its joints up to 0.03 rad from the shipped one's: the stance
/// point moved by 5.7 mm and the CoM with it.
#[test]
fn init_without_sole_links_proposes_taloss_soles_on_its_foot_mesh() {
    let uri = talos_uri("talos_reduced.urdf");
    if !installed(&uri) {
        return;
    }
    let urdf = resolve(&uri, Path::new("."), &SearchPath::from_env(Vec::new())).unwrap();
    let m = soleless_init("talos", &urdf, ["left_sole_link", "right_sole_link"]);
    for [dx, dy, dz] in m.offset {
        assert!((dx + 0.0057).abs() < 3e-4 && dy.abs() < 1e-3 && dz.abs() < 1e-3, "{m:?}");
    }
    assert!(m.angle < 1e-9 && m.joints < 0.05, "{m:?}");
}

/// Unitree's G1 as its maker publishes it (the `moviz` wheel, config/robots/g1.toml), whose
/// legs end at ankle roll links carrying four 5 mm contact spheres, no sole link: `init`
/// proposes the sole frames 35 mm ahead of and 35 mm under the ankle roll link, on the
/// spheres' bottom, and a 0.17 × 0.05 m sole (the heel spheres' width), as the shipped config
/// has them; its paper walk through the IK tracks the feet at every tick, and `check` passes.
#[test]
fn init_on_the_g1_without_sole_links_proposes_its_shipped_config() {
    let path = root().join("config/robots/g1.toml");
    let shipped: RobotConfig = load(&path).unwrap();
    let uri = shipped.urdf.to_str().unwrap().to_owned();
    if !installed(&uri) {
        return;
    }
    let proposed: RobotConfig = load(&init_and_walk(&uri, "g1")).unwrap();
    let sole = |link: &str| Frame { link: link.into(), xyz: [0.035, 0.0, -0.035], rpy: [0.0; 3] };
    assert_eq!(shipped.frames.left_sole, sole("left_ankle_roll_link"));
    assert_eq!(shipped.frames.right_sole, sole("right_ankle_roll_link"));
    assert_eq!((proposed.frames, proposed.sole), (shipped.frames, shipped.sole.clone()));
    assert_eq!((shipped.sole.length_m, shipped.sole.width_m), (0.17, 0.05));
    for (joint, q) in &shipped.home {
        assert!((proposed.home[joint] - q).abs() < 1e-9, "{joint}: {q} shipped");
    }
    let report = check(&path, &root().join("config/scenarios/paper_fig10.toml"), 0.05)
        .unwrap_or_else(|e| panic!("{e:#}"));
    assert_eq!((report.walk.landings, report.walk.not_ok), (32, 0));
    assert!(report.walk.feet_position < 1e-6 && report.walk.com < 1e-6, "{:?}", report.walk);
}

/// The shipped G1 config's `[multibody]` section is a fresh identification on the URDF.
#[test]
fn shipped_g1_multibody_section_is_a_fresh_calibration() {
    let shipped: RobotConfig = load(&root().join("config/robots/g1.toml")).unwrap();
    if installed(shipped.urdf.to_str().unwrap()) {
        common::assert_fresh_calibration("g1");
    }
}

#[test]
fn check_names_a_wrong_frame_and_close_link_names() {
    let path = root().join("config/robots/humanoid28.toml");
    let mut table: toml::Table = std::fs::read_to_string(&path).unwrap().parse().unwrap();
    let urdf = root().join("models/humanoid28/humanoid28.urdf").canonicalize().unwrap();
    table.insert("urdf".into(), urdf.to_str().unwrap().into());
    let frames = table["frames"].as_table_mut().unwrap();
    frames.insert("left_sole".into(), "l_soel".into());
    // A frame at an offset names its link in the table's `link`.
    let torso: toml::Table = "link = \"Torso\"\nxyz = [0.0, 0.0, 0.1]".parse().unwrap();
    frames.insert("torso".into(), torso.into());
    table["home"].as_table_mut().unwrap().insert("LKneeSagg".into(), 0.7.into());
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("robot-check");
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("misnamed.toml");
    std::fs::write(&bad, toml::to_string(&table).unwrap()).unwrap();
    let scenario = root().join("config/scenarios/paper_fig10.toml");
    let err = format!("{:#}", check(&bad, &scenario, 0.05).unwrap_err());
    println!("{err}");
    assert!(err.contains("3 problem(s)"), "{err}");
    let line = |needle: &str| {
        err.lines().find(|l| l.contains(needle)).unwrap_or_else(|| panic!("{err}")).to_owned()
    };
    let sole = line("frames.left_sole = `l_soel`");
    assert!(sole.contains("is not a link of the URDF") && sole.contains("\"l_sole\""), "{sole}");
    assert!(line("frames.torso.link = `Torso`").contains("\"torso\""), "{err}");
    assert!(line("home.LKneeSagg").contains("\"LKneeSag\""), "{err}");

    // The shipped config passes, with its measured geometry.
    let report = check(&path, &scenario, 0.05).unwrap_or_else(|e| panic!("{e:#}"));
    assert_eq!(report.joint_count, 28);
    assert!((report.geometry.h_com() - 0.8858).abs() < 1e-4);
    assert_eq!(report.walk.landings, 32);
    assert_eq!(report.walk.not_ok, 0);
}

/// The shipped Talos config on the paper walk through the IK: feet within 1e-6 m / rad and
/// the CoM within 0.1 mm at every tick, no joint outside its position limits or above its
/// velocity limit (the Python client's test_talos.py checks the same walk with Pinocchio's
/// forward kinematics).
#[test]
fn shipped_talos_config_walks_the_paper_walk_through_the_ik() {
    if !installed(&talos_uri("talos_reduced.urdf")) {
        return;
    }
    let path = root().join("config/robots/talos.toml");
    let config: RobotConfig = load(&path).unwrap();
    let model = RobotModel::load(&config, &path).unwrap_or_else(|e| panic!("{e}"));
    // example_robot_data.load("talos") in Pinocchio: 90.27 kg, 32 joints besides the free-flyer.
    assert_eq!(model.nq(), 32);
    assert!((model.mass() - 90.272).abs() < 1e-3, "{}", model.mass());
    let (_, run) = paper_walk(&path);
    assert_eq!(run.landings.len(), 32);
    let worst = worst_errors(&model, &run);
    assert!(worst[0] < 1e-6 && worst[1] < 1e-6 && worst[2] < 1e-4, "{worst:?}");
    let degraded = run.joints.iter().filter(|j| j.status != wpg_common::msgs::IkStatus::Ok);
    println!(
        "talos: paper walk over {} ticks: feet {:.1e} m / {:.1e} rad, CoM {:.1e} m; {} ticks \
         not Ok",
        run.joints.len(),
        worst[0],
        worst[1],
        worst[2],
        degraded.count()
    );
}

/// `check` on the shipped Talos config tells the joints the paper walk brings near a position
/// limit (its hip yaw, `leg_left_1_joint`, within 6 mm·rad) from those already at a limit at
/// home that the walk brings no closer (the grippers, open at their limit 0), and prints no
/// negative zero.
#[test]
fn check_on_talos_tells_the_walks_limits_from_the_homes() {
    if !installed(&talos_uri("talos_reduced.urdf")) {
        return;
    }
    let (path, scenario) =
        (root().join("config/robots/talos.toml"), root().join("config/scenarios/paper_fig10.toml"));
    let report = check(&path, &scenario, 0.05).unwrap_or_else(|e| panic!("{e:#}"));
    let near =
        |joint: &str| {
            report.walk.near_limits.iter().find(|n| n.joint == joint).unwrap_or_else(|| {
                panic!("{joint} not near a limit: {:?}", report.walk.near_limits)
            })
        };
    for gripper in ["gripper_left_joint", "gripper_right_joint"] {
        let n = near(gripper);
        assert!(!n.closer_than_home() && n.home_distance == 0.0, "{n:?}");
        assert!(n.travel < 1e-3, "{n:?}");
    }
    let hip = near("leg_left_1_joint");
    assert!(hip.closer_than_home() && hip.distance < 0.01 && hip.home_distance > 0.3, "{hip:?}");
    let text = report.describe(&scenario, 0.05);
    println!("{text}");
    assert!(!text.contains("-0.0000"), "{text}");
    let (_, limits) = text.split_once("joints the walk brings").unwrap_or_else(|| panic!("{text}"));
    let (walk, home) = limits.split_once("at home already").unwrap_or_else(|| panic!("{text}"));
    assert!(walk.contains("leg_left_1_joint") && !walk.contains("gripper"), "{text}");
    assert!(home.contains("gripper_left_joint") && !home.contains("leg_left_1"), "{text}");
}

/// The shipped Talos config's `[multibody]` section is a fresh identification on the URDF as
/// it ships (its slightly non-physical gripper inertias kept as given).
#[test]
fn shipped_talos_multibody_section_is_a_fresh_calibration() {
    if installed(&talos_uri("talos_reduced.urdf")) {
        common::assert_fresh_calibration("talos");
    }
}
