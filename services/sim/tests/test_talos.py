"""Talos (PAL Robotics, 90.27 kg, ``config/robots/talos.toml``) in physics: its URDF and meshes
from the ``example-robot-data`` package through ``package://`` URIs, and the paper walk
(``paper_fig10``: 32 steps, ±30 deg turns) generated through the IK and played open loop.

Needs ``example-robot-data==4.3.0`` (its module locates the package's files) and, for the walk,
the Rust binary: skipped without them, unless ``WPG_REQUIRE_LIVE=1``, which makes that a
failure. The walk takes about 2 s on an idle core (0.5 s to generate it, 1.5 s to simulate its
14.6 s), a few times that on a loaded machine."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from wpg_sim import config, playback
from wpg_sim.physics import Simulator

from generated_walks import ROOT, generated, package_search_path, stand

TALOS = ROOT / "config" / "robots" / "talos.toml"
SCENARIO = ROOT / "config" / "scenarios" / "paper_fig10.toml"


@pytest.fixture(scope="module")
def package_env():
    """The environment with the example-robot-data wheel's package root first on
    WPG_PACKAGE_PATH (the wheel installs its files under <site-packages>/cmeel.prefix/share,
    its module under cmeel.prefix/lib/pythonX.Y/site-packages)."""
    with package_search_path("example_robot_data", "example-robot-data==4.3.0",
                             lambda origin: origin.parents[4] / "share") as env:
        share = Path(env["WPG_PACKAGE_PATH"].split(os.pathsep)[0])
        assert (share / "example-robot-data" / "robots" / "talos_data").is_dir(), share
        yield env


@pytest.fixture(scope="module")
def talos(package_env) -> Simulator:
    return Simulator(config.load_scenario(SCENARIO, TALOS))


def test_talos_loads_from_its_package(talos, package_env):
    r = talos.cfg.robot
    share = Path(package_env["WPG_PACKAGE_PATH"].split(os.pathsep)[0])
    assert r.urdf == share / "example-robot-data/robots/talos_data/robots/talos_reduced.urdf"
    assert r.meshes and all(p.is_file() and p.is_relative_to(share) for p in r.meshes.values())
    assert talos.model.nmesh >= len(r.meshes)
    assert len(talos.joint_names) == len(r.servos) == 32 and r.floating_joint is None
    assert abs(talos.total_mass - 90.27) < 0.01
    assert r.servos["leg_left_4_joint"].effort == 300.0 and r.servos["leg_left_4_joint"].kp == 2e4
    assert r.servos["arm_left_2_joint"].armature == 0.05  # the [servo.joints] overrides
    assert set(r.unbalanced_inertia) == {"gripper_left_motor_single_link",
                                         "gripper_right_motor_single_link"}


def test_talos_stands_at_home(talos):
    s = stand(talos, 1.0)[-1]
    q = talos.home_pose()[1]
    assert not s.fallen, s.fall_reason
    load = s.left.normal_force + s.right.normal_force
    assert abs(load - talos.weight) < 0.02 * talos.weight
    assert abs(s.left.normal_force - s.right.normal_force) < 0.1 * talos.weight
    assert math.degrees(float(np.abs(s.q - q).max())) < 0.5


def in_sole(foot, cop: np.ndarray, length: float, width: float) -> bool:
    """Whether the world point `cop` lies inside the foot's sole rectangle (its yaw only)."""
    c, s = math.cos(foot.yaw), math.sin(foot.yaw)
    d = cop - foot.position[:2]
    return abs(c * d[0] + s * d[1]) <= length / 2 and abs(-s * d[0] + c * d[1]) <= width / 2


def test_talos_walks_the_paper_walk_in_physics(talos, package_env, tmp_path_factory):
    walk = generated(tmp_path_factory, "paper_fig10", robot="config/robots/talos.toml",
                     env=package_env)
    joints = playback.read_joints(walk / "joints.csv", talos.joint_names)
    ref = playback.read_trajectory(walk / "trajectory.csv")
    r = talos.cfg.robot
    single = outside = 0

    def check(tick, s):
        nonlocal single, outside
        loaded = [f for f in (s.left, s.right) if not math.isnan(f.cop[0])]
        if len(loaded) == 1:  # single support: the CoP inside the stance sole
            single += 1
            outside += not in_sole(loaded[0], s.cop, r.sole_length_m, r.sole_width_m)

    v = playback.play(talos, joints, ref, on_state=check)
    assert not v.fallen and v.complete, v.lines()
    assert max(ref.step.values()) >= 32
    # The measured CoP (the ZMP on flat ground) inside the support polygon of the soles in
    # contact at every tick; in single support, inside the stance sole by a second route.
    assert v.support_ticks == len(joints.tick) and v.support_outside == 0, v.lines()
    assert v.support_margin > 0.0, v.lines()
    assert single > 1000 and outside == 0
    # Open loop: the walk drifts (0.13 m, 0.7 deg measured), the base stays level.
    assert np.linalg.norm(v.com_error[:2]) < 0.3 and abs(math.degrees(v.heading_error)) < 5.0, \
        v.lines()
    assert math.degrees(v.max_tilt) < 5.0, v.lines()
    # The stance sole stays nearly flat (2.2 deg measured: MuJoCo touches the collision mesh's
    # convex hull, whose bottom is not flat within 2 mm, at three vertices, and the foot rocks
    # between them).
    assert math.degrees(v.max_stance_tilt) < 3.0, v.lines()
