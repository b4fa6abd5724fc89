"""A robot as description packages ship one: its URDF and meshes found through ``package://``
URIs, a ``world`` link with a floating joint, a mimic joint, collision shapes that overlap where
the robot stands. Built in a temporary directory: a two-legged box robot, its STL written here."""

from __future__ import annotations

import struct
from pathlib import Path

import mujoco
import numpy as np
import pytest

from wpg_sim import config
from wpg_sim.config import ConfigError
from wpg_sim.physics import Simulator

PACKAGE = "tiny_description"
DT = 0.01
#: The mimic joint: finger = MULTIPLIER * l_hip + OFFSET [rad].
MULTIPLIER, OFFSET = -0.5, 0.1


def box_stl(path: Path, size: tuple[float, float, float], centre: tuple[float, float, float]):
    """A binary STL (MuJoCo reads binary STL) of an axis-aligned box [m]."""
    half = np.array(size) / 2
    c = np.array(centre)
    v = [c + half * np.array([sx, sy, sz]) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    tris = [t for a, b, cc, d in quads for t in ((a, b, cc), (a, cc, d))]
    data = bytearray(b"\0" * 80) + struct.pack("<I", len(tris))
    for t in tris:
        p = [v[i] for i in t]
        n = np.cross(p[1] - p[0], p[2] - p[0])
        n = n / np.linalg.norm(n)
        data += struct.pack("<12fH", *n, *p[0], *p[1], *p[2], 0)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(bytes(data))


def inertial(mass: float, i: float) -> str:
    return (f'<inertial><mass value="{mass}"/><inertia ixx="{i}" iyy="{i}" izz="{i}" ixy="0" '
            f'ixz="0" iyz="0"/></inertial>')


def urdf_text(root: str = "floating", mesh: str = f"package://{PACKAGE}/meshes/foot.stl",
              overlap: bool = False) -> str:
    """The robot: `root` "floating" or "fixed" (a `world` link joined by that joint) or "none"
    (the base is the root link); `overlap` gives the finger a box inside the left thigh."""
    world = "" if root == "none" else (
        f'<link name="world"/><joint name="root" type="{root}"><parent link="world"/>'
        '<child link="base"/></joint>')
    legs = ""
    for s, y in (("l", 0.1), ("r", -0.1)):
        legs += f'''
  <joint name="{s}_hip" type="revolute"><parent link="base"/><child link="{s}_leg"/>
    <origin xyz="0 {y} -0.1"/><axis xyz="0 1 0"/>
    <limit effort="200" lower="-1" upper="1" velocity="5"/></joint>
  <link name="{s}_leg">{inertial(2.0, 0.02)}
    <collision><origin xyz="0 0 -0.2"/><geometry><cylinder radius="0.03" length="0.3"/>
    </geometry></collision></link>
  <joint name="{s}_ankle" type="revolute"><parent link="{s}_leg"/><child link="{s}_foot"/>
    <origin xyz="0 0 -0.4"/><axis xyz="0 1 0"/>
    <limit effort="200" lower="-1" upper="1" velocity="5"/></joint>
  <link name="{s}_foot">{inertial(1.0, 0.005)}
    <collision><geometry><mesh filename="{mesh}"/></geometry></collision></link>
  <joint name="{s}_sole_fix" type="fixed"><parent link="{s}_foot"/><child link="{s}_sole"/>
    <origin xyz="0 0 -0.05"/></joint>
  <link name="{s}_sole"/>'''
    finger_geom = ('<collision><origin xyz="-0.15 0.1 -0.25"/><geometry>'
                   '<box size="0.04 0.04 0.04"/></geometry></collision>') if overlap else ""
    return f'''<robot name="tiny">{world}
  <link name="base">{inertial(10.0, 0.1)}
    <collision><geometry><box size="0.3 0.3 0.2"/></geometry></collision></link>{legs}
  <joint name="finger" type="revolute"><parent link="base"/><child link="finger_link"/>
    <origin xyz="0.15 0 0"/><axis xyz="0 0 1"/>
    <limit effort="1" lower="-1" upper="1" velocity="1"/>
    <mimic joint="l_hip" multiplier="{MULTIPLIER}" offset="{OFFSET}"/></joint>
  <link name="finger_link">{inertial(0.1, 0.0001)}{finger_geom}</link>
</robot>
'''


def write_robot(tmp_path: Path, urdf: str | None = None, extra: str = "") -> Path:
    """The package under tmp_path/pkgs, the robot config tmp_path/config/tiny.toml naming it
    through ``package_path``."""
    share = tmp_path / "pkgs" / PACKAGE
    box_stl(share / "meshes" / "foot.stl", (0.2, 0.1, 0.05), (0.0, 0.0, -0.025))
    (share / "urdf").mkdir(parents=True, exist_ok=True)
    (share / "urdf" / "tiny.urdf").write_text(urdf if urdf is not None else urdf_text())
    robot = tmp_path / "config" / "tiny.toml"
    robot.parent.mkdir(exist_ok=True)
    robot.write_text(f'''name = "tiny"
urdf = "package://{PACKAGE}/urdf/tiny.urdf"
package_path = ["../pkgs"]
[frames]
left_sole = "l_sole"
right_sole = "r_sole"
[sole]
length_m = 0.2
width_m = 0.1
[servo]
kp = 2000.0
kd = 40.0
armature = 0.05
{extra}''')
    return robot


def sim_of(robot: Path) -> Simulator:
    return Simulator(config.load(robot, Path(__file__).resolve().parents[3] / "config" /
                                 "sim.toml"))


def test_urdf_and_meshes_through_package_uris(tmp_path):
    r = config.load_robot(write_robot(tmp_path))
    share = tmp_path / "pkgs" / PACKAGE
    assert r.urdf == share / "urdf" / "tiny.urdf"
    assert r.meshes == {f"package://{PACKAGE}/meshes/foot.stl": share / "meshes" / "foot.stl"}
    assert r.search_path[0] == tmp_path / "config" / ".." / "pkgs"
    sim = sim_of(write_robot(tmp_path))
    m = sim.model
    assert m.nmesh == 1 and Path(sim.model.mesh(0).name).stem == "foot"
    # The feet stand on their mesh: the sole frames at the floor after a second at home.
    pose, q = sim.home_pose()
    sim.reset(pose, q)
    for _ in range(100):
        s = sim.step(q, np.zeros_like(q), DT)
    assert not s.fallen, s.fall_reason
    assert abs(s.left.position[2]) < 2e-3 and abs(s.right.position[2]) < 2e-3
    assert abs(s.left.normal_force + s.right.normal_force - sim.weight) < 0.02 * sim.weight


def test_world_link_and_floating_joint_are_the_free_base(tmp_path):
    r = config.load_robot(write_robot(tmp_path))
    assert r.root_link == "base" and r.floating_joint == "root"
    sim = sim_of(write_robot(tmp_path))
    free = [j for j in range(sim.model.njnt) if sim.model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    assert len(free) == 1 and sim.model.joint(free[0]).name == "root"
    assert sim.model.body(sim.model.jnt_bodyid[free[0]]).name == "base"
    # Without the world link the simulator adds the free joint itself.
    sim = sim_of(write_robot(tmp_path, urdf_text(root="none")))
    assert config.load_robot(write_robot(tmp_path, urdf_text(root="none"))).floating_joint is None
    assert [sim.model.joint(j).name for j in range(sim.model.njnt)
            if sim.model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE] == ["base"]


def test_fixed_base_and_misplaced_floating_joints_are_refused(tmp_path):
    robot = write_robot(tmp_path, urdf_text(root="fixed"))
    with pytest.raises(ConfigError) as e:
        config.load_robot(robot)
    assert e.value.key == "joint.root" and "a fixed base" in e.value.message
    heavy_world = urdf_text().replace('<link name="world"/>',
                                      f'<link name="world">{inertial(1.0, 0.1)}</link>')
    with pytest.raises(ConfigError) as e:
        config.load_robot(write_robot(tmp_path, heavy_world))
    assert e.value.key == "joint.root" and "has mass or geometry" in e.value.message


def test_mimic_joint_follows_its_master_through_an_equality_constraint(tmp_path):
    robot = write_robot(tmp_path)
    r = config.load_robot(robot)
    assert r.mimic == {"finger": ("l_hip", MULTIPLIER, OFFSET)}
    assert r.home["finger"] == OFFSET  # its mimic value, l_hip at 0
    assert "finger" in r.joints and "finger" not in r.servos
    sim = sim_of(robot)
    assert sim.model.neq == 1 and sim.model.eq_type[0] == mujoco.mjtEq.mjEQ_JOINT
    assert "finger" not in [sim.model.actuator(a).name for a in range(sim.model.nu)]
    hip, finger = sim.joint_names.index("l_hip"), sim.joint_names.index("finger")
    pose, q = sim.home_pose()
    sim.reset(pose, q)
    target = q.copy()
    for k in range(50):  # swing the left hip 0.2 rad while standing on both feet
        target[hip] = 0.2 * min(1.0, k / 30)
        s = sim.step(target, np.zeros_like(q), DT)
    assert abs(s.q[hip] - 0.2) < 0.02
    assert abs(s.q[finger] - (MULTIPLIER * s.q[hip] + OFFSET)) < 1e-3
    assert s.tau[finger] == 0.0  # no servo


def test_servo_override_or_another_home_of_a_mimic_joint_is_an_error(tmp_path):
    robot = write_robot(tmp_path, extra="[servo.joints.finger]\nkp = 10.0\n")
    with pytest.raises(ConfigError) as e:
        config.load_robot(robot)
    assert e.value.key == "servo.joints.finger" and "mimic joint" in e.value.message
    robot = write_robot(tmp_path)
    robot.write_text(robot.read_text().replace("[servo]", "[home]\nl_hip = 0.4\nfinger = 0.0\n"
                                                          "[servo]"))
    with pytest.raises(ConfigError) as e:
        config.load_robot(robot)
    assert e.value.key == "home.finger" and "0 rad is not the mimic value -0.1" in e.value.message
    robot.write_text(robot.read_text().replace("finger = 0.0", "finger = -0.1000000001"))
    assert config.load_robot(robot).home == {"l_hip": 0.4, "finger": MULTIPLIER * 0.4 + OFFSET}


def test_missing_mesh_names_the_element_the_package_and_the_search_path(tmp_path, monkeypatch):
    monkeypatch.setenv("WPG_PACKAGE_PATH", str(tmp_path / "elsewhere"))
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    robot = write_robot(tmp_path, urdf_text(mesh="package://other_description/foot.stl"))
    with pytest.raises(ConfigError) as e:
        config.load_robot(robot)
    assert e.value.key == "link.l_foot.collision[0].geometry.mesh.filename"
    assert e.value.message.startswith("`package://other_description/foot.stl`: package "
                                      "`other_description` has no such file")
    assert str(tmp_path / "config" / ".." / "pkgs" / "other_description") in e.value.message
    assert str(tmp_path / "elsewhere" / "other_description") in e.value.message


def test_missing_urdf_package_names_the_urdf_key(tmp_path, monkeypatch):
    monkeypatch.delenv("WPG_PACKAGE_PATH", raising=False)
    robot = write_robot(tmp_path)
    robot.write_text(robot.read_text().replace('package_path = ["../pkgs"]', ""))
    with pytest.raises(ConfigError) as e:
        config.load_robot(robot)
    assert e.value.key == "urdf" and f"package `{PACKAGE}` has no such file" in e.value.message
    robot.write_text(robot.read_text().replace('name = "tiny"',
                                               'name = "tiny"\npackage_path = "x"'))
    with pytest.raises(ConfigError) as e:
        config.load_robot(robot)
    assert e.value.key == "package_path" and "array of directories" in e.value.message


def test_shapes_overlapping_at_home_do_not_collide(tmp_path):
    sim = sim_of(write_robot(tmp_path, urdf_text(overlap=True)))
    assert sim.excluded_pairs == (("l_leg", "finger_link"),)
    pose, q = sim.home_pose()
    sim.reset(pose, q)
    for _ in range(50):
        s = sim.step(q, np.zeros_like(q), DT)
    assert not s.fallen and float(np.abs(s.base_linear_velocity).max()) < 0.05
    assert sim_of(write_robot(tmp_path)).excluded_pairs == ()
