"""The paper walk on Talos through the whole-body IK, checked by an independent route: the
joints ``wpg sim --robot config/robots/talos.toml --ik`` writes (free-flyer base pose and 32
joints per tick, joints.csv) through Pinocchio's forward kinematics of
``example_robot_data.load("talos")`` (the same talos_reduced.urdf, Pinocchio's own parser), against
the sole and CoM references of trajectory.csv, and Pinocchio's joint limits.

Needs ``pin`` and ``example-robot-data`` (the test extra of the client) and the Rust binaries:
skipped without them, unless ``WPG_REQUIRE_LIVE`` is set, which makes that a failure."""

import csv
import math
import os
import subprocess
from pathlib import Path
from typing import Dict, List

import pytest

from conftest import BIN_DIR, REPO, require_binaries

#: Largest sole position / orientation error against the reference [m], [rad].
FEET_TOLERANCE = 1e-6
#: Largest CoM error against the reference [m] (the IK's level 2 misses its target by up to
#: 0.035 mm in 20 ticks of the 30 deg turns, where the swing hip yaw is at its velocity limit).
COM_TOLERANCE = 1e-4


def require(module: str):
    """Import ``module`` or skip (fail under ``WPG_REQUIRE_LIVE``)."""
    try:
        return __import__(module)
    except ImportError as e:
        why = f"{module} is not installed ({e}): pip install the client's [test] extra"
        if os.environ.get("WPG_REQUIRE_LIVE"):
            pytest.fail(why)
        pytest.skip(why)


def read_csv(path: Path) -> List[Dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def test_talos_paper_walk_through_the_ik_matches_pinocchio(tmp_path: Path) -> None:
    require_binaries()
    pin = require("pinocchio")
    erd = require("example_robot_data")
    np = require("numpy")
    # The wheel installs the package's files under <site-packages>/cmeel.prefix/share, its
    # module under cmeel.prefix/lib/pythonX.Y/site-packages: the search path for package://.
    share = Path(erd.__file__).resolve().parents[4] / "share"
    assert (share / "example-robot-data" / "robots" / "talos_data").is_dir(), share
    env = dict(os.environ)
    env["WPG_PACKAGE_PATH"] = os.pathsep.join(
        p for p in (str(share), os.environ.get("WPG_PACKAGE_PATH", "")) if p)
    out = tmp_path / "talos"
    subprocess.run(
        [str(BIN_DIR / "wpg"), "sim", "--scenario", "config/scenarios/paper_fig10.toml",
         "--robot", "config/robots/talos.toml", "--ik", "--no-plots", "--out", str(out)],
        cwd=REPO, env=env, check=True, stdout=subprocess.DEVNULL)
    joints = read_csv(out / "joints.csv")
    refs = read_csv(out / "trajectory.csv")
    assert len(joints) == len(refs) > 1000

    robot = erd.load("talos")
    model, data = robot.model, robot.data
    assert abs(pin.computeTotalMass(model) - 90.27) < 0.01
    names = [n for n in model.names[1:] if n != "root_joint"]
    assert len(names) == 32 and all(n in joints[0] for n in names)
    lsole, rsole = model.getFrameId("left_sole_link"), model.getFrameId("right_sole_link")
    lower, upper = model.lowerPositionLimit, model.upperPositionLimit
    vmax = model.velocityLimit
    dt = float(refs[1]["t"]) - float(refs[0]["t"])
    worst = {"feet": 0.0, "tilt": 0.0, "yaw": 0.0, "com": 0.0}
    previous = None
    for row, ref in zip(joints, refs):
        assert row["tick"] == ref["tick"]
        q = np.zeros(model.nq)
        q[:7] = [float(row[k]) for k in ("x", "y", "z", "qx", "qy", "qz", "qw")]
        for n in names:
            q[model.joints[model.getJointId(n)].idx_q] = float(row[n])
        inside = np.all(q[7:] >= lower[7:] - 1e-12) and np.all(q[7:] <= upper[7:] + 1e-12)
        assert inside, row["tick"]
        if previous is not None:
            speed = np.abs(q[7:] - previous[7:]) / dt
            assert np.all(speed <= vmax[6:] * (1 + 1e-9)), row["tick"]
        previous = q
        pin.framesForwardKinematics(model, data, q)
        for side, frame in (("l", lsole), ("r", rsole)):
            m = data.oMf[frame]
            p = [float(ref[f"{side}foot_{c}"]) for c in "xyz"]
            worst["feet"] = max(worst["feet"], float(np.linalg.norm(m.translation - p)))
            # The sole reference is level, turned by the foot's yaw.
            worst["tilt"] = max(worst["tilt"], math.acos(min(1.0, m.rotation[2, 2])))
            yaw = math.atan2(m.rotation[1, 0], m.rotation[0, 0])
            d = (yaw - float(ref[f"{side}foot_yaw"]) + math.pi) % (2 * math.pi) - math.pi
            worst["yaw"] = max(worst["yaw"], abs(d))
        com = pin.centerOfMass(model, data, q)
        c = [float(ref[f"com_{k}"]) for k in "xyz"]
        worst["com"] = max(worst["com"], float(np.linalg.norm(com - c)))
    print(f"Talos paper walk, {len(joints)} ticks, Pinocchio FK against the references: "
          f"soles {worst['feet']:.1e} m, tilt {worst['tilt']:.1e} rad, yaw {worst['yaw']:.1e} "
          f"rad, CoM {worst['com']:.1e} m")
    assert worst["feet"] < FEET_TOLERANCE, worst
    assert worst["tilt"] < FEET_TOLERANCE and worst["yaw"] < FEET_TOLERANCE, worst
    assert worst["com"] < COM_TOLERANCE, worst
