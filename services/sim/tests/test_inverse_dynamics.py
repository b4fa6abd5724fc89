"""The whole-body ZMP of ``zmp.csv`` (``common/model/src/centroidal.rs``: centroidal momentum
rate of the IK's motion) against MuJoCo's inverse dynamics of the same recorded motion.

The route here shares nothing with the Rust code but the recorded ``joints.csv``: MuJoCo's own
model of the URDF (its mass matrix, bias forces, body inertias), ``mj_inverse`` for the
generalised force the motion needs with no contact, whose free-joint part is the wrench the
ground must supply; the ZMP is where that wrench has no horizontal moment.

Both differentiate the same samples with the same central stencil (velocity
(q_{k+1} − q_{k−1}) / 2dt, then acceleration from velocities alike: the stencil of
``whole_body_zmp``), so what is left between them is how each turns velocities into a momentum
rate — Rust differentiates the momentum J(q)·q̇ across samples, MuJoCo evaluates M(q)·q̈ + b(q, q̇)
at one sample — a difference of O(dt²) in the kinematics' curvature. Measured on
``hardware_steer10`` (10 ms ticks): median 0.02 mm, largest 0.7 mm, at the landings where the
swing foot's velocity turns fastest. Tolerance: median 0.1 mm, every tick within 2 mm.
"""

from __future__ import annotations

import csv
from pathlib import Path

import mujoco
import numpy as np

from wpg_sim import config
from wpg_sim.physics import Simulator

ROOT = Path(__file__).resolve().parents[3]
SCENARIO = ROOT / "config" / "scenarios" / "hardware_steer10.toml"
MEDIAN_TOLERANCE_M = 1e-4
MAX_TOLERANCE_M = 2e-3


def inverse_dynamics_zmp(walk: Path) -> tuple[np.ndarray, np.ndarray]:
    """(ticks, ZMP [m]) of ``walk/joints.csv`` by MuJoCo's inverse dynamics, interior ticks
    with the ground pushing."""
    sim = Simulator(config.load_scenario(SCENARIO))
    m, d = sim.model, sim.data
    with open(walk / "joints.csv", newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    n = len(rows)
    dt = float(rows[1]["t"]) - float(rows[0]["t"])
    free = next(j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE)
    q = np.zeros((n, m.nq))
    for i, r in enumerate(rows):
        q[i, 0:3] = [float(r[c]) for c in ("x", "y", "z")]
        q[i, 3:7] = [float(r[c]) for c in ("qw", "qx", "qy", "qz")]  # MuJoCo: w first
        for name in sim.joint_names:
            q[i, m.joint(name).qposadr[0]] = float(r[name])
    v = np.zeros((n, m.nv))
    for i in range(1, n - 1):
        mujoco.mj_differentiatePos(m, v[i], 2 * dt, q[i - 1], q[i + 1])
    ticks, zmp = [], []
    for i in range(2, n - 2):
        d.qpos[:] = q[i]
        d.qvel[:] = v[i]
        d.qacc[:] = (v[i + 1] - v[i - 1]) / (2 * dt)
        mujoco.mj_inverse(m, d)
        # The free joint's generalised force: world-frame force, body-frame moment about the
        # base origin. The ground supplies it (no contact in the model's inverse dynamics).
        force = d.qfrc_inverse[0:3].copy()
        body = m.jnt_bodyid[free]
        moment = np.cross(d.xpos[body], force) + d.xmat[body].reshape(3, 3) @ d.qfrc_inverse[3:6]
        if force[2] > 0:
            ticks.append(int(rows[i]["tick"]))
            zmp.append((-moment[1] / force[2], moment[0] / force[2]))
    return np.array(ticks), np.array(zmp)


def test_whole_body_zmp_agrees_with_mujoco_inverse_dynamics(steer10):
    ticks, ours_mj = inverse_dynamics_zmp(steer10)
    with open(steer10 / "zmp.csv", newline="", encoding="utf-8") as f:
        by_tick = {int(r["tick"]): r for r in csv.DictReader(f)}
    rust = np.array([(float(by_tick[k]["wb_zmp_x"]), float(by_tick[k]["wb_zmp_y"]))
                     for k in ticks])
    err = np.linalg.norm(ours_mj - rust, axis=1)
    assert len(err) > 500
    assert np.median(err) < MEDIAN_TOLERANCE_M, f"median {np.median(err) * 1e3:.3f} mm"
    worst = int(np.argmax(err))
    assert err[worst] < MAX_TOLERANCE_M, (
        f"tick {ticks[worst]}: {err[worst] * 1e3:.2f} mm (ours {rust[worst]}, MuJoCo "
        f"{ours_mj[worst]})")
    # Not a comparison of two constants: the whole-body ZMP leaves the cart-table one by
    # centimetres in this walk (the swing leg), and both routes see that.
    cart = np.array([(float(by_tick[k]["cart_zmp_x"]), float(by_tick[k]["cart_zmp_y"]))
                     for k in ticks])
    assert np.abs(ours_mj - cart).max() > 0.01
