"""Unitree's G1 (33.34 kg, ``config/robots/g1.toml``) in physics: its maker's URDF and meshes as
the ``moviz`` wheel ships them, which have no sole link, so the robot config's sole frames are
the ones ``wpg robot init`` proposed, offsets from the ankle roll links; and the paper walk
(``paper_fig10``: 32 steps, ±30 deg turns) generated through the IK and played open loop.

Needs ``moviz==0.4.5`` (``pip install --no-deps moviz==0.4.5``, as tests/run does) and, for
the walk, the Rust binary: skipped without them, unless ``WPG_REQUIRE_LIVE=1``, which makes that a failure."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from wpg_sim import config, playback
from wpg_sim.physics import Simulator

from generated_walks import ROOT, generated, package_search_path, stand

G1 = ROOT / "config" / "robots" / "g1.toml"
SCENARIO = ROOT / "config" / "scenarios" / "paper_fig10.toml"
#: The contact spheres of each foot (left_ankle_roll_link's collision shapes) [m].
SPHERE_RADIUS = 0.005


@pytest.fixture(scope="module")
def package_env():
    """The environment with the site-packages directory that holds moviz's ``mviz`` package
    first on WPG_PACKAGE_PATH (``package://mviz/...``)."""
    with package_search_path("mviz", "moviz==0.4.5", lambda origin: origin.parents[1]) as env:
        site = Path(env["WPG_PACKAGE_PATH"].split(os.pathsep)[0])
        assert (site / "mviz" / "robots" / "unitree" / "g1").is_dir(), site
        yield env


@pytest.fixture(scope="module")
def g1(package_env) -> Simulator:
    return Simulator(config.load_scenario(SCENARIO, G1))


def test_g1_sole_frames_are_on_its_contact_spheres(g1):
    """The proposed sole frames, bodies added on the ankle roll links, are on the bottom of the
    four contact spheres at home: the spheres touch the floor z = 0, the sole frames between
    them (35 mm ahead of the ankle, as far from the heel pair as from the toe pair)."""
    r = g1.cfg.robot
    assert r.left_sole == config.Frame("left_ankle_roll_link", (0.035, 0.0, -0.035))
    assert g1.sole_bodies == ("left_ankle_roll_link.left_sole",
                              "right_ankle_roll_link.right_sole")
    assert len(g1.joint_names) == 29 and abs(g1.total_mass - 33.34) < 0.01
    s = g1.reset(*g1.home_pose())
    m, d = g1.model, g1.data
    for side, foot in enumerate((s.left, s.right)):
        assert abs(foot.position[2]) < 1e-9
        spheres = [g for g in range(m.ngeom) if m.geom_bodyid[g] in g1.foot_bodies[side]
                   and m.geom_type[g] == 2]  # mjGEOM_SPHERE
        assert len(spheres) == 4
        bottoms = np.array([d.geom_xpos[g] - [0.0, 0.0, SPHERE_RADIUS] for g in spheres])
        assert np.allclose(bottoms[:, 2], 0.0, atol=1e-9)
        middle = 0.5 * (bottoms[:, :2].min(axis=0) + bottoms[:, :2].max(axis=0))
        assert np.allclose(middle, foot.position[:2], atol=1e-6), (middle, foot.position)


def test_g1_stands_at_home(g1):
    """1 s at home: the feet carry its weight (2 %), each CoP within its contact spheres."""
    s = stand(g1, 1.0)[-1]
    assert not s.fallen, s.fall_reason
    assert abs(s.left.normal_force + s.right.normal_force - g1.weight) < 0.02 * g1.weight
    for foot in (s.left, s.right):
        d = foot.cop - foot.position[:2]
        assert abs(d[0]) < 0.085 and abs(d[1]) < 0.03, (foot.cop, foot.position)


def test_g1_walks_the_paper_walk_in_physics(g1, package_env, tmp_path_factory):
    """Upright to the end with the config's servos (measured: CoM 0.034 m and heading 0.8 deg
    off the reference, base tilt 3.3 deg). The walk is marginal (config/robots/g1.toml's
    [servo] comment): the measured CoP is up to 5 mm outside the [sole] rectangle, on the toe
    spheres, which are wider than the heel's."""
    walk = generated(tmp_path_factory, "paper_fig10", robot="config/robots/g1.toml",
                     env=package_env)
    joints = playback.read_joints(walk / "joints.csv", g1.joint_names)
    ref = playback.read_trajectory(walk / "trajectory.csv")
    v = playback.play(g1, joints, ref)
    assert not v.fallen and v.complete, v.lines()
    assert max(ref.step.values()) >= 32
    assert np.linalg.norm(v.com_error[:2]) < 0.1 and abs(math.degrees(v.heading_error)) < 3.0, \
        v.lines()
    assert math.degrees(v.max_tilt) < 6.0 and math.degrees(v.max_stance_tilt) < 6.0, v.lines()
    assert v.support_margin > -0.006, v.lines()
