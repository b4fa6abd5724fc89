//! The networked pipeline walking the simulated robot (`wpg up --walk S --sim`): MuJoCo
//! physics (services/sim) servoing `models/humanoid28` to the IK's joints, in lockstep with
//! the scenario driver. The first `wpg up --sim` creates the Python environment of
//! `deploy/compose.toml` (`target/venv`); the offline replays use its interpreter.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use wpg::record::Table;
use wpg_tests::{Proc, assert_same_file, bin, free_endpoint, root, scratch, service_pid};

/// Time for a walk, the first one included (it may create the Python environment).
const WALK_TIMEOUT: Duration = Duration::from_secs(600);
/// Horizontal CoM error and heading error at the end that count as following the
/// reference (docs/simulator.md, "How the shipped scenarios walk"): 10 cm, 3°.
const COM_TOLERANCE_M: f64 = 0.10;
const HEADING_TOLERANCE_DEG: f64 = 3.0;

/// The Python interpreter of the launcher's environment.
fn python() -> PathBuf {
    root().join("target/venv/bin/python")
}

/// `wpg up --walk SCENARIO --sim --record DIR [--robot ROBOT]` to its end.
fn walk_in_physics(
    scenario: &str,
    dir: &Path,
    robot: Option<&str>,
) -> (std::process::ExitStatus, String) {
    let endpoint = free_endpoint();
    let mut args =
        vec!["up", "--walk", scenario, "--sim", "--record", dir.to_str().unwrap(), "--router"];
    args.push(&endpoint);
    args.extend(robot.map(|r| ["--robot", r]).iter().flatten());
    let mut up = Proc::spawn(&bin("wpg"), &args);
    let status = up.wait(WALK_TIMEOUT);
    (status, up.output())
}

/// A recorded file.
fn table(path: &Path) -> Table {
    Table::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The last row's value of column `name` in `t`.
fn last(t: &Table, name: &str) -> f64 {
    *t.floats(name).last().unwrap_or_else(|| panic!("{name}: no rows"))
}

/// Horizontal CoM error \[m\] and heading error \[deg\] of the measured state at the end of the
/// walk against the reference of the same tick, read from the recorded files (an independent
/// route from the verdict the launcher prints).
fn final_errors(dir: &Path) -> (f64, f64) {
    let sim = table(&dir.join("sim.csv"));
    let reference = table(&dir.join("trajectory.csv"));
    let tick = *sim.column("tick").last().expect("sim.csv has rows");
    let k =
        reference.column("tick").iter().position(|t| *t == tick).expect("tick in trajectory.csv");
    let at = |c: &str| reference.floats(c)[k];
    let e = (last(&sim, "com_x") - at("com_x")).hypot(last(&sim, "com_y") - at("com_y"));
    let [x, y, z, w] = ["qx", "qy", "qz", "qw"].map(|c| last(&sim, c));
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    let d = yaw - at("heading");
    (e, d.sin().atan2(d.cos()).to_degrees())
}

/// Every measured state upright (the `fallen` column is 0 throughout).
fn never_fell(dir: &Path) -> bool {
    table(&dir.join("sim.csv")).column("fallen").iter().all(|f| *f == "0")
}

/// A scenario walks to its end in physics through the network (with `robot` instead of its
/// own, if given), with the CoM within `com_tolerance` [m] and the heading on the reference;
/// returns the recording directory.
fn walks_upright(name: &str, robot: Option<&str>, com_tolerance: f64) -> PathBuf {
    let dir = scratch(&format!("sim-{name}{}", robot.map_or(String::new(), |_| "-robot".into())));
    let scenario = format!("config/scenarios/{name}.toml");
    let (status, log) = walk_in_physics(&scenario, &dir, robot);
    assert!(status.success(), "{name}: exit {status}:\n{log}");
    assert!(log.contains("UPRIGHT: walked to the end"), "{name}:\n{log}");
    assert!(never_fell(&dir), "{name}: a fallen state in sim.csv");
    let (com, heading) = final_errors(&dir);
    assert!(com < com_tolerance, "{name}: CoM {com:.3} m off the reference at the end");
    assert!(
        heading.abs() < HEADING_TOLERANCE_DEG,
        "{name}: heading {heading:+.2}° off the reference at the end"
    );
    // The verdict the launcher printed says the same as the files.
    let printed = log
        .lines()
        .find_map(|l| l.split("at the end: horizontal ").nth(1))
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse::<f64>().ok())
        .unwrap_or_else(|| panic!("{name}: no CoM error in the verdict:\n{log}"));
    assert!((printed - com).abs() < 1e-4, "{name}: verdict {printed} m, files {com} m");
    dir
}

/// `python -m wpg_sim play` of a joints.csv (with `robot` instead of the scenario's, if
/// given); its output and exit status.
fn play(
    joints_dir: &Path,
    scenario: &str,
    robot: Option<&str>,
    out: &Path,
) -> (std::process::ExitStatus, String) {
    let mut args = vec!["-m", "wpg_sim", "play", joints_dir.to_str().unwrap(), "--scenario"];
    args.extend([scenario, "--out", out.to_str().unwrap()]);
    args.extend(robot.map(|r| ["--robot", r]).iter().flatten());
    let mut p = Proc::spawn(&python(), &args);
    let status = p.wait(Duration::from_secs(300));
    (status, p.output())
}

/// The networked physics walk and the offline `joints.csv` played in the same physics: the
/// same verdict and the same measured state, bit for bit (the physics is deterministic and
/// both feed it the same f64 joints: `wpg sim --ik` equals the network run byte for byte).
fn network_equals_offline_replay(name: &str, robot: Option<&str>, com_tolerance: f64) {
    let dir = walks_upright(name, robot, com_tolerance);
    let scenario = format!("config/scenarios/{name}.toml");
    let off = dir.join("offline");
    let mut args = vec!["sim", "--scenario", &scenario, "--ik", "--no-plots", "--out"];
    args.push(off.to_str().unwrap());
    args.extend(robot.map(|r| ["--robot", r]).iter().flatten());
    let mut sim = Proc::spawn(&bin("wpg"), &args);
    assert!(sim.wait(Duration::from_secs(300)).success(), "{}", sim.output());
    let (status, out) = play(&off, &scenario, robot, &off.join("sim.csv"));
    assert!(status.success(), "{name}: offline replay fell:\n{out}");
    assert!(out.contains("UPRIGHT: walked to the end"), "{out}");
    assert_same_file(&dir.join("sim.csv"), &off.join("sim.csv"));
}

#[test]
fn hardware_steer10_in_physics_through_the_network_equals_the_offline_replay() {
    network_equals_offline_replay("hardware_steer10", None, COM_TOLERANCE_M);
}

#[test]
fn straight_32_steps_in_physics_through_the_network_equal_the_offline_replay() {
    network_equals_offline_replay("straight32", None, COM_TOLERANCE_M);
}

/// Talos (config/robots/talos.toml: its URDF and meshes from the example-robot-data package,
/// found through WPG_PACKAGE_PATH) swapped into the paper walk: every service and the
/// simulator run it, it walks to the end upright, and the networked physics equals the
/// offline replay bit for bit. Open loop it drifts more than humanoid28 (0.13 m at the end,
/// measured, against 0.08 m), hence a 0.2 m bound.
#[test]
fn talos_walks_the_paper_walk_in_physics_through_the_network() {
    use wpg_model::test_support::{installed, talos_uri};
    if !installed(&talos_uri("talos_reduced.urdf")) {
        return;
    }
    network_equals_offline_replay("paper_fig10", Some("config/robots/talos.toml"), 0.2);
}

/// The scenarios walked upright below; `push_fall` falls on purpose.
const WALKING: [&str; 8] = [
    "paper_fig10",
    "hardware_steer10",
    "straight32",
    "stride_sweep",
    "feet_distance",
    "turn30_every_other",
    "turn30_max_stride",
    "walk_1khz",
];

#[test]
fn every_shipped_scenario_is_walked_in_physics_by_a_test() {
    let mut shipped: Vec<String> = std::fs::read_dir(root().join("config/scenarios"))
        .unwrap()
        .filter_map(|e| {
            let p = e.unwrap().path();
            (p.extension()? == "toml").then(|| p.file_stem().unwrap().to_string_lossy().into())
        })
        .collect();
    shipped.sort();
    let mut tested: Vec<String> =
        WALKING.iter().chain(&["push_fall"]).map(|s| s.to_string()).collect();
    tested.sort();
    assert_eq!(shipped, tested, "a scenario without a physics test (add it to WALKING)");
}

macro_rules! walks_upright {
    ($($test:ident: $name:literal),* $(,)?) => {$(
        #[test]
        fn $test() {
            assert!(WALKING.contains(&$name));
            walks_upright($name, None, COM_TOLERANCE_M);
        }
    )*};
}

walks_upright! {
    paper_fig10_walks_upright_in_physics: "paper_fig10",
    stride_sweep_walks_upright_in_physics: "stride_sweep",
    feet_distance_walks_upright_in_physics: "feet_distance",
    turn30_every_other_walks_upright_in_physics: "turn30_every_other",
    turn30_max_stride_walks_upright_in_physics: "turn30_max_stride",
    walk_1khz_walks_upright_in_physics: "walk_1khz",
}

#[test]
fn a_push_far_too_large_is_detected_as_a_fall_and_exits_non_zero() {
    let dir = scratch("sim-push");
    let (status, log) = walk_in_physics("config/scenarios/push_fall.toml", &dir, None);
    assert_eq!(status.code(), Some(2), "exit status 2 for a fall:\n{log}");
    let fell = log.lines().find(|l| l.starts_with("FELL at t = ")).unwrap_or_else(|| {
        panic!("no fall in the verdict:\n{log}");
    });
    // The push starts at 2.0 s: the fall comes after it, within the walk.
    let t: f64 = fell["FELL at t = ".len()..].split(' ').next().unwrap().parse().unwrap();
    assert!((2.0..6.0).contains(&t), "{fell}");
    let fallen = table(&dir.join("sim.csv")).column("fallen").last().map(|f| f.to_string());
    assert_eq!(fallen.as_deref(), Some("1"), "sim.csv ends fallen");
}

#[test]
fn a_killed_simulator_is_reported_and_a_restarted_one_refuses_to_resume() {
    // `wpg up --sim`: the simulator clocks the pipeline in real time; steer it with teleop.
    let endpoint = free_endpoint();
    let mut up = Proc::spawn(&bin("wpg"), &["up", "--sim", "--router", &endpoint]);
    up.wait_for("press Ctrl-C to stop", WALK_TIMEOUT);
    // The teleop holds the walk (the deadman's lease) while it runs.
    let start = Proc::spawn(&bin("wpg"), &["teleop", "--start", "--connect", &endpoint]);
    start.wait_for("holding the walk", Duration::from_secs(30));
    // It shows in `wpg status`, alive and well, ticking at the gait's 100 Hz: in a report
    // period of its own, measured by itself. (On a loaded machine a report may miss the
    // window, or one period fall short or run over as the real-time clock catches up with a
    // stall, so the table is asked for again until it shows that, for 30 s.)
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let mut status = Proc::spawn(&bin("wpg"), &["status", "--connect", &endpoint]);
        assert!(status.wait(Duration::from_secs(30)).success());
        let table = status.output();
        let row = table.lines().find(|l| l.trim_start().starts_with("sim ")).unwrap_or_else(|| {
            panic!("no sim row:\n{table}");
        });
        let cols: HashMap<usize, &str> = row.split_whitespace().enumerate().collect();
        let rate: f64 = cols[&2].parse().unwrap_or(f64::NAN);
        if cols[&1] == "yes" && (90.0..110.0).contains(&rate) && row.ends_with("ok") {
            break;
        }
        assert!(Instant::now() < deadline, "not alive and well at 100 Hz for 30 s: {row}");
    }

    // Killed mid-walk (walking, past its starting steps): the launcher says so and does not
    // restart it.
    up.wait_for("step 2 landed", Duration::from_secs(60));
    let pid = service_pid(&up, "sim").expect("sim pid");
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), nix::sys::signal::Signal::SIGKILL)
        .unwrap();
    up.wait_for("sim │ exited: signal: 9", Duration::from_secs(30));

    // A new simulator would start a fresh physics under a walking reference: it reads the
    // generator's last state from the router's cache and refuses.
    let mut again = Proc::spawn(
        &python(),
        &[
            "-m",
            "wpg_sim",
            "serve",
            "--connect",
            &endpoint,
            "--robot",
            "config/robots/humanoid28.toml",
        ],
    );
    let code = again.wait(Duration::from_secs(60)).code();
    let out = again.output();
    assert_eq!(code, Some(3), "{out}");
    assert!(
        out.contains("refusing to start") && out.contains("mid-walk (Walking at tick"),
        "{out}"
    );
    assert!(up.terminate(Duration::from_secs(30)).success(), "{}", up.output());
    assert!(!up.output().contains("sim │ restarting"), "{}", up.output());
}

#[test]
fn a_simulator_killed_during_a_scenario_stops_the_walk_with_the_reason() {
    let endpoint = free_endpoint();
    let mut up = Proc::spawn(
        &bin("wpg"),
        &["up", "--walk", "config/scenarios/paper_fig10.toml", "--sim", "--router", &endpoint],
    );
    up.wait_for("step 3 landed", WALK_TIMEOUT);
    let pid = service_pid(&up, "sim").expect("sim pid");
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), nix::sys::signal::Signal::SIGKILL)
        .unwrap();
    let status = up.wait(Duration::from_secs(60));
    let log = up.output();
    assert!(!status.success(), "{log}");
    assert!(log.contains("the simulated robot left"), "{log}");
}
