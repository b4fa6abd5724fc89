"""Tests of the simulated robot: config validation, the servo law, standing, pushes, playback of
a real walk from the Rust generator, rendering.

Run from anywhere with the package installed (``pip install -e services/sim pytest``):

    python -m pytest services/sim/tests -q

The playback tests generate their ``joints.csv`` with ``target/debug/wpg sim --ik``; without
that binary they are skipped, unless ``WPG_REQUIRE_LIVE=1``, which makes them fail.
"""

from __future__ import annotations

import csv
import math
import os
import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest

from wpg_sim import config
from wpg_sim.config import ConfigError, Disturbance
from wpg_sim.physics import Simulator
from wpg_sim import playback

from generated_walks import generated, stand

ROOT = Path(__file__).resolve().parents[3]
CONFIG = ROOT / "config"
HUMANOID = CONFIG / "robots" / "humanoid28.toml"
STRIDER = CONFIG / "robots" / "strider31.toml"
SIM_TOML = CONFIG / "sim.toml"
DT = 0.01  # generator tick of the tests [s]


# ---------------------------------------------------------------------------------------------
# Helpers


def robot_copy(tmp_path: Path, extra: str = "", base: Path = HUMANOID,
               drop_servo: bool = False) -> Path:
    """A copy of a shipped robot config in tmp_path (its URDF path made absolute), with
    `extra` appended."""
    text = base.read_text()
    text = re.sub(r'^urdf = "(.*)"$', lambda m: f'urdf = "{(base.parent / m.group(1)).resolve()}"',
                  text, flags=re.M)
    if drop_servo:
        text = text[: text.index("[servo]")]
    path = tmp_path / base.name
    path.write_text(text + "\n" + extra)
    return path


def sim_copy(tmp_path: Path, old: str, new: str) -> Path:
    text = SIM_TOML.read_text()
    assert old in text, old
    path = tmp_path / "sim.toml"
    path.write_text(text.replace(old, new))
    return path


def scenario_copy(tmp_path: Path, extra: str) -> Path:
    """A scenario in tmp_path whose robot is the shipped humanoid28."""
    path = tmp_path / "scenario.toml"
    path.write_text(f'description = "test"\nrobot = "{HUMANOID}"\ngait = "{CONFIG / "gait.toml"}"\n'
                    f'lateral = "{CONFIG / "lateral.toml"}"\nsim = "{SIM_TOML}"\n'
                    f"[end]\nidle_s = 1.0\nmax_s = 10.0\n{extra}")
    return path


def config_error(fn, *args) -> ConfigError:
    with pytest.raises(ConfigError) as e:
        fn(*args)
    return e.value


def in_sole(sim: Simulator, foot, cop: np.ndarray) -> bool:
    """Whether the world point `cop` lies inside the foot's sole rectangle."""
    c, s = math.cos(foot.yaw), math.sin(foot.yaw)
    d = cop - foot.position[:2]
    x, y = c * d[0] + s * d[1], -s * d[0] + c * d[1]
    r = sim.cfg.robot
    return abs(x) <= r.sole_length_m / 2 and abs(y) <= r.sole_width_m / 2


@pytest.fixture(scope="module")
def humanoid() -> Simulator:
    return Simulator(config.load(HUMANOID))


# ---------------------------------------------------------------------------------------------
# Config


@pytest.mark.parametrize("robot", [HUMANOID, STRIDER])
def test_shipped_robot_configs_load(robot):
    cfg = config.load(robot)
    assert cfg.sim.path.resolve() == SIM_TOML
    assert len(cfg.robot.servos) == len(cfg.robot.joints) > 20
    for s in cfg.robot.servos.values():
        assert s.kp == 2.0e4 and s.kd == 400.0 and s.armature == 0.5 and s.effort > 0


def test_shipped_sim_file():
    s = config.load_sim_settings(SIM_TOML)
    assert s.timestep_s == 0.001 and s.integrator == "implicitfast"
    assert s.floor_friction[0] == 1.0
    assert s.fall.min_base_height_ratio == 0.6 and s.fall.max_tilt_deg == 45.0


@pytest.mark.parametrize("scenario", sorted((CONFIG / "scenarios").glob("*.toml")),
                         ids=lambda p: p.stem)
def test_shipped_scenarios_load(scenario):
    cfg = config.load_scenario(scenario)
    assert cfg.sim.path.resolve() == SIM_TOML
    for d in cfg.disturbances:
        assert d.body in cfg.robot.links


def test_default_sim_path_is_next_to_the_robot_dir():
    assert config.default_sim_path(HUMANOID).resolve() == SIM_TOML


def test_negative_gain_names_the_key(tmp_path):
    path = robot_copy(tmp_path, "[servo.joints.LKneeSag]\nkp = -5\n")
    e = config_error(config.load_robot, path)
    assert str(e).startswith(f"{path}: servo.joints.LKneeSag.kp: -5")
    assert "negative" in str(e)


def test_non_finite_gain(tmp_path):
    e = config_error(config.load_robot, robot_copy(tmp_path, "[servo.joints.RAnkLat]\nkd = nan\n"))
    assert e.key == "servo.joints.RAnkLat.kd" and "not finite" in e.message


def test_negative_default_armature(tmp_path):
    path = robot_copy(tmp_path, drop_servo=True,
                      extra="[servo]\nkp = 1.0e4\nkd = 100.0\narmature = -0.1\n")
    assert config_error(config.load_robot, path).key == "servo.armature"


def test_unknown_joint_in_overrides(tmp_path):
    e = config_error(config.load_robot, robot_copy(tmp_path, "[servo.joints.LKnee]\nkp = 10\n"))
    assert e.key == "servo.joints.LKnee" and "unknown joint" in e.message
    assert "LKneeSag" in e.message  # lists the real names


def test_unknown_keys_are_errors(tmp_path):
    e = config_error(config.load_robot, robot_copy(tmp_path, "[servo.joints.LKneeSag]\nki = 1\n"))
    assert e.key == "servo.joints.LKneeSag.ki" and e.message == "unknown key"
    path = robot_copy(tmp_path, drop_servo=True,
                      extra="[servo]\nkp = 1.0\nkd = 1.0\narmature = 0.1\ndamping = 2\n")
    assert config_error(config.load_robot, path).key == "servo.damping"
    e = config_error(config.load_sim_settings, sim_copy(tmp_path, "[fall]\n", "[fall]\nfoo = 1\n"))
    assert e.key == "fall.foo" and e.message == "unknown key"
    e = config_error(config.load_sim_settings, sim_copy(tmp_path, "[measure]", "[measures]"))
    assert e.key in ("measure", "measures")


def test_wrong_types(tmp_path):
    knee = "[servo.joints.LKneeSag]\n"
    e = config_error(config.load_robot, robot_copy(tmp_path, knee + 'kp = "hi"\n'))
    assert e.key == "servo.joints.LKneeSag.kp" and "expected a number" in e.message
    e = config_error(config.load_robot, robot_copy(tmp_path, knee + "kp = true\n"))
    assert "expected a number" in e.message
    e = config_error(config.load_sim_settings,
                     sim_copy(tmp_path, "self_collision = true", "self_collision = 1"))
    assert e.key == "contact.self_collision" and "true or false" in e.message


def test_missing_servo_section(tmp_path):
    e = config_error(config.load_robot, robot_copy(tmp_path, drop_servo=True))
    assert e.key == "servo" and "missing" in e.message


def test_bad_sim_values(tmp_path):
    e = config_error(config.load_sim_settings,
                     sim_copy(tmp_path, 'integrator = "implicitfast"', 'integrator = "rk5"'))
    assert e.key == "physics.integrator" and "rk5" in e.message
    e = config_error(config.load_sim_settings,
                     sim_copy(tmp_path, "timestep_s = 0.001", "timestep_s = -0.001"))
    assert e.key == "physics.timestep_s"
    e = config_error(config.load_sim_settings,
                     sim_copy(tmp_path, "timeconst_s = 0.02", "timeconst_s = 0.001"))
    assert e.key == "contact.timeconst_s" and "2 physics timesteps" in e.message


@pytest.mark.parametrize("entry, key, words", [
    ('at_s = 1.0\nduration_s = 0.2\nforce_n = [0.0, 10.0]', "disturbance[0].force_n",
     "[fx, fy, fz]"),
    ('at_s = 1.0\nduration_s = 0.2\nforce_n = [0.0, 10.0, "x"]', "disturbance[0].force_n[2]",
     "expected a number"),
    ('at_s = -1.0\nduration_s = 0.2\nforce_n = [0.0, 10.0, 0.0]', "disturbance[0].at_s",
     "negative"),
    ('at_s = 1.0\nduration_s = 0.0\nforce_n = [0.0, 10.0, 0.0]', "disturbance[0].duration_s",
     "not positive"),
    ('at_s = 1.0\nduration_s = 0.2\nforce_n = [0.0, 10.0, 0.0]\nbody = "Pelvis"',
     "disturbance[0].body", "not a link"),
    ('at_s = 1.0\nduration_s = 0.2\nforce = [0.0, 10.0, 0.0]', "disturbance[0].force_n", "missing"),
    ('at_s = 1.0\nduration_s = 0.2\nforce_n = [0.0, 10.0, 0.0]\ntorque_nm = [0.0, 0.0, 1.0]',
     "disturbance[0].torque_nm", "unknown key"),
])
def test_bad_disturbance(tmp_path, entry, key, words):
    path = scenario_copy(tmp_path, f"[[disturbance]]\n{entry}\n")
    e = config_error(config.load_scenario, path)
    assert e.key == key and words in e.message, str(e)
    assert str(e).startswith(f"{path}: {key}: ")


def test_disturbance_defaults_to_the_root_link(tmp_path):
    path = scenario_copy(tmp_path, "[[disturbance]]\nat_s = 1\nduration_s = 0.5\n"
                                   "force_n = [0, 30, 0]\n")
    (d,) = config.load_scenario(path).disturbances
    assert d == Disturbance(at_s=1.0, duration_s=0.5, force_n=(0.0, 30.0, 0.0), body="pelvis")
    assert d.active(1.0) and d.active(1.49) and not d.active(1.5) and not d.active(0.99)


def test_scenario_sim_path_is_relative_to_the_scenario(tmp_path):
    (tmp_path / "physics").mkdir()
    sim_copy(tmp_path, "friction = 1.0", "friction = 0.7").rename(tmp_path / "physics" / "s.toml")
    path = scenario_copy(tmp_path, "").read_text().replace(f'sim = "{SIM_TOML}"',
                                                           'sim = "physics/s.toml"')
    (tmp_path / "scenario.toml").write_text(path)
    assert config.load_scenario(tmp_path / "scenario.toml").sim.floor_friction[0] == 0.7


def test_robot_replaces_the_scenarios_robot(tmp_path, humanoid):
    """`--scenario S --robot R`, as `wpg sim` takes them: R with S's sim file and pushes."""
    other = robot_copy(tmp_path)
    other.write_text(other.read_text().replace('name = "humanoid28"', 'name = "other28"'))
    scenario = scenario_copy(tmp_path, "[[disturbance]]\nat_s = 0.5\nduration_s = 0.1\n"
                                       "force_n = [0, 10, 0]\n")
    cfg = config.load_scenario(scenario, other)
    assert cfg.robot.name == "other28" and cfg.scenario == scenario
    assert cfg.sim.path == SIM_TOML and len(cfg.disturbances) == 1
    # --sim replaces the scenario's sim file, and the default one is not read then.
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    moved = other.rename(elsewhere / other.name)
    scenario.write_text(scenario.read_text().replace(f'sim = "{SIM_TOML}"\n', ""))
    with pytest.raises(ConfigError, match="sim.toml: -: cannot read"):
        config.load_scenario(scenario, moved)
    friction = sim_copy(tmp_path, "friction = 1.0", "friction = 0.7")
    assert config.load_scenario(scenario, moved, friction).sim.floor_friction[0] == 0.7
    other = moved
    p = tmp_path / "j.csv"
    write_joints_csv(p, humanoid, 0.2)
    r = run_cli("play", str(p), "--scenario", str(scenario), "--robot", str(other))
    assert r.returncode == 0, r.stdout + r.stderr
    assert " on other28 (" in r.stdout and "1 disturbance(s)" in r.stdout


# ---------------------------------------------------------------------------------------------
# Physics


def test_model_matches_the_urdf(humanoid):
    sim = humanoid
    assert sim.joint_names == sim.cfg.robot.joints  # URDF order is depth-first here
    assert abs(sim.total_mass - 65.9) < 1e-6
    m = sim.model
    for i, name in enumerate(sim.joint_names):
        j = m.joint(name)
        assert m.dof_armature[j.dofadr[0]] == 0.5
        assert sim.effort[i] == sim.cfg.robot.servos[name].effort
    left, right = (sorted(m.body(b).name for b in g) for g in sim.foot_bodies)
    assert left == ["LFoot", "l_ankle", "l_sole"] and right == ["RFoot", "r_ankle", "r_sole"]


def test_reset_places_the_robot_in_xyzw(humanoid):
    sim = humanoid
    pose, q = sim.home_pose()
    yaw = 0.7
    pose[3:] = [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]  # [x, y, z, w]
    pose[:2] = [1.0, -2.0]
    s = sim.reset(pose, q)
    assert np.allclose(s.base_orientation, pose[3:], atol=1e-12)
    assert np.allclose(s.base_position, pose[:3], atol=1e-12)
    assert abs(s.base_yaw - yaw) < 1e-12 and abs(s.left.yaw - yaw) < 1e-9
    assert abs(s.left.position[2]) < 1e-12 and abs(s.right.position[2]) < 1e-12
    assert np.allclose(s.q, q) and s.time == 0.0 and not s.fallen


def test_servo_law_after_one_step(humanoid):
    """tau = clip(kp (q_ref(t) - q) + kd (qd_ref - qd), +-effort) at the measured state, with
    the target moving on at qd_ref: q_ref(t) = q_ref + qd_ref (t - t_k + h/2), h the physics
    step (each step's force uses the target at the step's midpoint)."""
    sim = humanoid
    pose, q0 = sim.home_pose()
    sim.reset(pose, q0)
    rng = np.random.default_rng(7)
    n = len(q0)
    q_ref = q0 + rng.uniform(-0.002, 0.002, n)
    q_ref[:3] += 0.05  # far enough to saturate the left hip joints (1000 N·m > 250 N·m)
    qd_ref = rng.uniform(-0.05, 0.05, n)
    h = sim.model.opt.timestep
    s = sim.step(q_ref, qd_ref, h)
    kp = np.array([sim.cfg.robot.servos[j].kp for j in sim.joint_names])
    kd = np.array([sim.cfg.robot.servos[j].kd for j in sim.joint_names])
    effort = np.array([sim.cfg.robot.servos[j].effort for j in sim.joint_names])
    target = q_ref + qd_ref * (h + h / 2)
    raw = kp * (target - s.q) + kd * (qd_ref - s.qd)
    expected = np.clip(raw, -effort, effort)
    assert np.allclose(s.tau, expected, rtol=1e-12, atol=1e-9)
    saturated = np.abs(raw) > effort
    assert saturated[:3].all() and not saturated.all()
    assert np.all(np.abs(s.tau) <= effort + 1e-12)
    # The velocity feed-forward is part of the law (not MuJoCo's position actuator).
    assert not np.allclose(expected[~saturated], (kp * (target - s.q) - kd * s.qd)[~saturated])
    # ... and so is the moving target (holding q_ref would give other torques).
    held = np.clip(kp * (q_ref - s.q) + kd * (qd_ref - s.qd), -effort, effort)
    assert not np.allclose(held[~saturated], expected[~saturated], rtol=1e-9, atol=1e-6)
    # MuJoCo applies exactly these torques to the joints.
    dofs = [sim.model.joint(j).dofadr[0] for j in sim.joint_names]
    assert np.allclose(sim.data.qfrc_actuator[dofs], s.tau, rtol=1e-12, atol=1e-9)


def test_step_duration_must_be_whole_physics_steps(humanoid):
    pose, q = humanoid.home_pose()
    humanoid.reset(pose, q)
    with pytest.raises(ValueError):
        humanoid.step(q, np.zeros_like(q), 0.0105)
    with pytest.raises(ValueError):
        humanoid.step(q[:-1], np.zeros(len(q) - 1), DT)


@pytest.mark.parametrize("robot", [HUMANOID, STRIDER], ids=lambda p: p.stem)
def test_standing_at_home(robot):
    """2 s at home: upright, CoM drift < 5 mm, the feet carry m g (2 %), each CoP in its sole."""
    sim = Simulator(config.load(robot))
    states = stand(sim, 2.0)
    s0, s = states[0], states[-1]
    assert not s.fallen, s.fall_reason
    drift = np.linalg.norm(s.com - s0.com)
    assert drift < 0.005, drift
    for st in states[50:]:  # after the first 0.5 s of settling
        fz = st.left.normal_force + st.right.normal_force
        assert abs(fz - sim.weight) < 0.02 * sim.weight, (st.time, fz, sim.weight)
        for foot in (st.left, st.right):
            assert in_sole(sim, foot, foot.cop), (st.time, foot.cop, foot.position)
        # The overall CoP lies between the feet.
        r = sim.cfg.robot
        assert st.right.position[1] - r.sole_width_m / 2 < st.cop[1] < \
            st.left.position[1] + r.sole_width_m / 2
        assert abs(st.cop[0] - st.left.position[0]) < r.sole_length_m / 2
    # Left-right symmetric model: each foot carries half.
    assert abs(s.left.normal_force - s.right.normal_force) < 0.02 * sim.weight
    # The foot torque about the sole origin agrees with its CoP: no torque about the CoP.
    f = s.left
    r = np.array([f.cop[0], f.cop[1], 0.0]) - f.position
    assert np.allclose((f.torque - np.cross(r, f.force))[:2], 0.0, atol=1e-6)


def offset_soles(tmp_path: Path, left: str, right: str) -> Path:
    """humanoid28 with its `[frames]` sole entries replaced by `left` and `right`."""
    path = robot_copy(tmp_path)
    text = path.read_text()
    for old, new in (('left_sole = "l_sole"', f"left_sole = {left}"),
                     ('right_sole = "r_sole"', f"right_sole = {right}")):
        assert old in text
        text = text.replace(old, new)
    path.write_text(text)
    return path


def test_sole_frames_at_an_offset_from_the_feet_are_the_sole_links(tmp_path):
    """humanoid28 with its soles given as the foot links 0.069 m down (where its URDF's sole
    links are): the same placement at home, foot poses, wrenches and CoPs while standing."""
    path = offset_soles(tmp_path, '{ link = "LFoot", xyz = [0, 0, -0.069] }',
                        '{ link = "RFoot", xyz = [0.0, 0.0, -0.069], rpy = [0, 0, 0] }')
    cfg = config.load(path, SIM_TOML)
    assert cfg.robot.left_sole == config.Frame("LFoot", (0.0, 0.0, -0.069))
    offset, links = Simulator(cfg), Simulator(config.load(HUMANOID))
    assert offset.sole_bodies == ("LFoot.left_sole", "RFoot.right_sole")
    assert links.sole_bodies == ("l_sole", "r_sole")
    assert np.allclose(offset.home_pose()[0], links.home_pose()[0], atol=1e-12)
    for a, b in zip(stand(offset, 0.5), stand(links, 0.5)):
        for fa, fb in ((a.left, b.left), (a.right, b.right)):
            assert np.allclose(fa.position, fb.position, atol=1e-9)
            assert np.allclose(fa.orientation, fb.orientation, atol=1e-9)
            assert np.allclose(fa.force, fb.force, atol=1e-6)
            assert np.allclose(fa.cop, fb.cop, atol=1e-9)


def test_a_turned_sole_frame_is_its_link_turned(tmp_path):
    """rpy is a URDF <origin rpy>: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    roll, pitch, yaw = 0.1, -0.2, 0.3
    path = offset_soles(tmp_path, f'{{ link = "l_sole", rpy = [{roll}, {pitch}, {yaw}] }}',
                        '"r_sole"')
    frame = config.load_robot(path).left_sole
    c, s = np.cos, np.sin
    rz = np.array([[c(yaw), -s(yaw), 0], [s(yaw), c(yaw), 0], [0, 0, 1]])
    ry = np.array([[c(pitch), 0, s(pitch)], [0, 1, 0], [-s(pitch), 0, c(pitch)]])
    rx = np.array([[1, 0, 0], [0, c(roll), -s(roll)], [0, s(roll), c(roll)]])
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, frame.quat_wxyz())
    assert np.allclose(mat.reshape(3, 3), rz @ ry @ rx, atol=1e-12)


@pytest.mark.parametrize("left, key, words", [
    ('{ link = "LFoot", xzy = [0, 0, -0.069] }', "frames.left_sole.xzy", "unknown key"),
    ('{ link = "LFot" }', "frames.left_sole.link", "'LFot' is not a link"),
    ('"l_sol"', "frames.left_sole", "'l_sol' is not a link"),
    ('{ link = "LFoot", xyz = [0, 0, nan] }', "frames.left_sole.xyz[2]", "not finite"),
    ('{ link = "LFoot", xyz = [0, -0.069] }', "frames.left_sole.xyz", "expected [x, y, z]"),
    ('{ link = "LFoot", rpy = [0, 0, 90] }', "frames.left_sole.rpy[2]", "above"),
    ("3", "frames.left_sole", "a URDF link name or a table"),
])
def test_bad_sole_frames_name_the_key(tmp_path, left, key, words):
    e = config_error(config.load_robot, offset_soles(tmp_path, left, '"r_sole"'))
    assert e.key == key and words in e.message, str(e)


def push_config(force: float, body: str = "pelvis", at: float = 0.5) -> config.SimConfig:
    cfg = config.load(HUMANOID)
    return replace(cfg, disturbances=(Disturbance(at_s=at, duration_s=0.2,
                                                  force_n=(0.0, force, 0.0), body=body),))


def test_large_lateral_push_makes_it_fall():
    sim = Simulator(push_config(600.0))
    states = stand(sim, 3.0)
    fallen = [s for s in states if s.fallen]
    assert fallen, "600 N for 0.2 s on the pelvis did not topple the robot"
    first = fallen[0]
    assert 0.5 < first.time < 3.0 and first.fall_reason
    assert states[-1].fallen and states[-1].fall_reason == first.fall_reason  # sticky
    before = [s for s in states if s.time <= 0.5]
    assert not any(s.fallen for s in before)


def test_small_push_does_not():
    sim = Simulator(push_config(30.0))
    states = stand(sim, 3.0)
    assert not any(s.fallen for s in states)
    moved = max(abs(s.com[1] - states[0].com[1]) for s in states)
    assert 1e-4 < moved < 0.02, moved  # it was pushed, and it recovered


def test_push_on_another_link():
    sim = Simulator(push_config(600.0, body="torso"))
    assert any(s.fallen for s in stand(sim, 2.0))


# ---------------------------------------------------------------------------------------------
# Playback and CLI


def write_joints_csv(path: Path, sim: Simulator, seconds: float, wave: float = 0.6,
                     order: list[str] | None = None) -> None:
    """A synthetic joints.csv: standing at home, both arms swinging (shoulder pitch amplitude
    `wave` [rad], 1 Hz); joint columns in `order`."""
    pose, q0 = sim.home_pose()
    names = list(order or sim.joint_names)
    idx = [sim.joint_names.index(n) for n in names]
    sh = [sim.joint_names.index(n) for n in ("LShSag", "RShSag")]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["tick", "t", "x", "y", "z", "qx", "qy", "qz", "qw", *names, "err_feet",
                    "err_com", "err_waist", "err_torso", "err_posture"])
        for k in range(round(seconds / DT) + 1):
            q = q0.copy()
            q[sh] += wave * math.sin(2 * math.pi * k * DT)
            w.writerow([k, k * DT, *pose, *q[idx], 0, 0, 0, 0, 0])


def test_joints_columns_are_mapped_by_name(tmp_path, humanoid):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    write_joints_csv(a, humanoid, 0.5)
    write_joints_csv(b, humanoid, 0.5, order=list(reversed(humanoid.joint_names)))
    ja, jb = (playback.read_joints(p, humanoid.joint_names) for p in (a, b))
    assert np.array_equal(ja.q, jb.q) and ja.period == pytest.approx(DT)
    va = playback.play(humanoid, ja, out=tmp_path / "sa.csv")
    vb = playback.play(humanoid, jb, out=tmp_path / "sb.csv")
    assert (tmp_path / "sa.csv").read_text() == (tmp_path / "sb.csv").read_text()
    assert not va.fallen and va.worst_joint_error == vb.worst_joint_error
    header = (tmp_path / "sa.csv").read_text().splitlines()[0].split(",")
    assert tuple(header) == playback.SIM_CSV_HEADER
    rows = list(csv.DictReader(open(tmp_path / "sa.csv")))
    assert len(rows) == 51 and rows[0]["tick"] == "0" and float(rows[0]["t"]) == DT


def test_reference_comparison(tmp_path, humanoid):
    """A standing reference: CoM where it starts, ZMP under it, heading 0. (The arms swing a
    little: 0.3 rad at 1 Hz would already rock the robot on its heels and toes.)"""
    j = tmp_path / "joints.csv"
    write_joints_csv(j, humanoid, 1.0, wave=0.05)
    s0 = humanoid.reset(*humanoid.home_pose())
    mid = s0.com[:2]
    with open(tmp_path / "trajectory.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["tick", "t", "state", "step", "heading", "com_x", "com_y", "com_z",
                    "zmp_ref_x", "zmp_ref_y"])
        for k in range(101):
            w.writerow([k, k * DT, "Idle", 0, 0.0, *s0.com, *mid])
    ref = playback.read_trajectory(tmp_path / "trajectory.csv")
    v = playback.play(humanoid, playback.read_joints(j, humanoid.joint_names), ref)
    assert not v.fallen and v.complete and v.drift_time is None
    assert np.linalg.norm(v.com_error) < 0.005 and abs(v.heading_error) < math.radians(0.5)
    assert v.zmp_rms < 0.02 and v.zmp_max < 0.04
    assert any("CoP vs reference ZMP" in line for line in v.lines())
    assert v.edge_fraction == 0.0 and v.max_stance_tilt == 0.0  # never in single support
    # Standing on both feet: the CoP well inside the polygon of both soles (its fore-aft
    # margin the smaller: the CoM is 18 mm in front of the ankles).
    assert v.support_outside == 0 and v.support_ticks == 101
    assert 0.03 < v.support_margin <= humanoid.cfg.robot.sole_length_m / 2


def test_support_polygon_and_margin():
    """Two soles 0.2 x 0.1 m, the left one turned 90 deg: their hull and signed distances."""
    from types import SimpleNamespace as Foot

    c = math.sqrt(0.5)
    left = Foot(position=np.array([0.0, 0.2, 0.0]), orientation=np.array([0.0, 0.0, c, c]))
    right = Foot(position=np.array([0.0, -0.1, 0.01]), orientation=np.array([0.0, 0.0, 0.0, 1.0]))
    square = playback.support_polygon([left], 0.2, 0.1)
    assert sorted(map(tuple, np.round(square, 9))) == [(-0.05, 0.1), (-0.05, 0.3), (0.05, 0.1),
                                                       (0.05, 0.3)]
    assert playback.polygon_margin(np.array([0.0, 0.2]), square) == pytest.approx(0.05)
    assert playback.polygon_margin(np.array([0.0, 0.35]), square) == pytest.approx(-0.05)
    assert playback.polygon_margin(np.array([0.08, 0.34]), square) == pytest.approx(-0.05)  # corner
    hull = playback.support_polygon([left, right], 0.2, 0.1)
    assert len(hull) == 6  # the right sole's four corners, the left sole's two far ones
    # Between the feet: inside the hull only.
    assert playback.polygon_margin(np.array([0.0, 0.0]), hull) > 0.0
    assert playback.polygon_margin(np.array([0.09, 0.08]), hull) < 0.0  # beyond the diagonal


def test_joints_csv_with_wrong_joints(tmp_path, humanoid):
    p = tmp_path / "j.csv"
    write_joints_csv(p, humanoid, 0.1)
    p.write_text(p.read_text().replace("LKneeSag", "LKnee"))
    with pytest.raises(playback.PlaybackError, match="missing: LKneeSag; not in the model: LKnee"):
        playback.read_joints(p, humanoid.joint_names)


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "wpg_sim", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)


def test_cli_exit_status_for_usage_errors(tmp_path, humanoid):
    r = run_cli("play", str(tmp_path / "missing.csv"))
    assert r.returncode == 2 and "cannot read" in r.stderr and "Traceback" not in r.stderr
    bad = robot_copy(tmp_path, "[servo.joints.LKneeSag]\nkp = -5\n")
    p = tmp_path / "j.csv"
    write_joints_csv(p, humanoid, 0.1)
    r = run_cli("play", str(p), "--robot", str(bad), "--sim", str(SIM_TOML))
    assert r.returncode == 2 and "servo.joints.LKneeSag.kp: -5" in r.stderr
    assert "Traceback" not in r.stderr
    r = run_cli("play")
    assert r.returncode == 2


def test_cli_play_upright_and_fallen(tmp_path, humanoid):
    p = tmp_path / "j.csv"
    write_joints_csv(p, humanoid, 1.0)
    r = run_cli("play", str(p), "--robot", str(HUMANOID))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "UPRIGHT" in r.stdout and (tmp_path / "sim.csv").exists()
    scenario = scenario_copy(tmp_path, "[[disturbance]]\nat_s = 0.2\nduration_s = 0.2\n"
                                       "force_n = [0, 600, 0]\n")
    p2 = tmp_path / "long.csv"
    write_joints_csv(p2, humanoid, 3.0)
    r = run_cli("play", str(p2), "--scenario", str(scenario), "--out", str(tmp_path / "x.csv"))
    assert r.returncode == 1, r.stdout + r.stderr
    assert "FELL at t = " in r.stdout


# -- live: joints.csv from the Rust generator -----------------------------------------------


def test_hardware_steer10_walks_to_the_end_upright(steer10):
    cfg = config.load_scenario(CONFIG / "scenarios" / "hardware_steer10.toml")
    sim = Simulator(cfg)
    joints = playback.read_joints(steer10 / "joints.csv", sim.joint_names)
    ref = playback.read_trajectory(steer10 / "trajectory.csv")
    v = playback.play(sim, joints, ref, out=steer10 / "sim.csv")
    assert not v.fallen, v.lines()
    assert v.ticks == len(joints.tick)
    assert np.linalg.norm(v.com_error[:2]) < 0.05, v.lines()
    assert abs(math.degrees(v.heading_error)) < 5.0, v.lines()
    assert math.degrees(v.max_tilt) < 5.0 and math.degrees(v.worst_joint_error) < 3.0
    assert v.wall_s < v.end_time  # faster than real time
    rows = list(csv.DictReader(open(steer10 / "sim.csv")))
    assert len(rows) == len(joints.tick) and all(r["fallen"] == "0" for r in rows)


def test_cli_plays_the_walk_directory(steer10):
    r = run_cli("play", str(steer10), "--scenario", "config/scenarios/hardware_steer10.toml")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "UPRIGHT" in r.stdout and "CoM error vs reference at the end" in r.stdout


def test_push_fall_scenario_falls(tmp_path_factory):
    out = generated(tmp_path_factory, "push_fall")
    r = run_cli("play", str(out), "--scenario", "config/scenarios/push_fall.toml")
    assert r.returncode == 1, r.stdout + r.stderr
    assert re.search(r"FELL at t = \d+\.\d+ s \(tick \d+, step \d+\)", r.stdout), r.stdout


# ---------------------------------------------------------------------------------------------
# Rendering


def test_render_short_clip(tmp_path, humanoid):
    from PIL import Image

    p = tmp_path / "j.csv"
    write_joints_csv(p, humanoid, 1.0, wave=1.0)
    gif = tmp_path / "clip.gif"
    r = run_cli("render", str(p), "--robot", str(HUMANOID), "--out", str(gif), "--width", "64",
                "--height", "48", "--fps", "10", "--end", "1.0")
    assert r.returncode == 0, r.stdout + r.stderr
    im = Image.open(gif)
    assert im.size == (64, 48) and im.n_frames == 10
    frames = []
    for i in range(im.n_frames):
        im.seek(i)
        frames.append(np.asarray(im.convert("RGB"), dtype=int))
    diffs = [np.abs(a - b).sum() for a, b in zip(frames, frames[1:])]
    assert all(d > 0 for d in diffs), diffs  # the arms move in every frame
