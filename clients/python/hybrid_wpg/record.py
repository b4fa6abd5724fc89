"""Rows of the CSV files that ``wpg sim`` and ``wpg up --record`` write (``trajectory.csv``,
``footsteps.csv``, ``joints.csv``; ``clients/wpg/src/record.rs``), built from received
messages so that a Python recording lines up column for column with an offline run.

Values are returned as Python values (int, float, str); write them with :mod:`csv`.
Floats keep their exact value (``repr`` round-trips), though their text may differ from
Rust's (``1e-07`` against ``0.0000001``).
"""

from __future__ import annotations

from typing import Sequence, Tuple, Union

from .gait import Landing
from .wire import CartesianRef, JointState

Value = Union[int, float, str]

#: Columns of ``trajectory.csv``, one row per tick (SI units, radians, world frame): the
#: reference CoM and its velocity (``CartesianRef.com``: the pattern plus the multibody
#: compensation), then the first preview stage's (``cart_table``) CoM acceleration, ZMP
#: reference and the cart-table ZMP it tracks, both soles, and the second stage's CoM offset
#: (``compensation.com``: the pattern's CoM is ``com - comp``).
TRAJECTORY_COLUMNS: Tuple[str, ...] = (
    "tick", "t", "state", "step", "stance", "alpha_sag", "alpha_sag_min", "alpha_sag_max",
    "alpha_lat", "heading", "com_x", "com_y", "com_z", "com_vx", "com_vy", "com_ax", "com_ay",
    "zmp_ref_x", "zmp_ref_y", "zmp_x", "zmp_y", "lfoot_x", "lfoot_y", "lfoot_z", "lfoot_yaw",
    "rfoot_x", "rfoot_y", "rfoot_z", "rfoot_yaw", "comp_x", "comp_y",
)

#: Columns of ``footsteps.csv``, one row per landing.
FOOTSTEPS_COLUMNS: Tuple[str, ...] = ("step", "tick", "t", "side", "x", "y", "yaw")

#: Columns of ``joints.csv`` after the joint names.
JOINTS_ERROR_COLUMNS: Tuple[str, ...] = ("err_feet", "err_com", "err_waist", "err_torso",
                                         "err_posture")


def trajectory_row(r: CartesianRef) -> Tuple[Value, ...]:
    """The ``trajectory.csv`` row of one reference."""
    s = r.sagittal
    c = r.cart_table
    return (
        r.header.tick, r.header.t, s.state.name, s.step, s.support.letter,
        s.alpha_sag, s.alpha_sag_min, s.alpha_sag_max, r.alpha_lat, s.heading,
        r.com[0], r.com[1], r.com[2], r.com_vel[0], r.com_vel[1],
        c.com_acc[0], c.com_acc[1], c.zmp_ref[0], c.zmp_ref[1], c.zmp[0], c.zmp[1],
        s.lfoot.x, s.lfoot.y, s.lfoot.z, s.lfoot.yaw,
        s.rfoot.x, s.rfoot.y, s.rfoot.z, s.rfoot.yaw,
        r.compensation.com[0], r.compensation.com[1],
    )


def footstep_row(landing: Landing, dt: float) -> Tuple[Value, ...]:
    """The ``footsteps.csv`` row of one landing; ``dt`` is the tick period [s]."""
    p = landing.pose
    return (landing.step, landing.tick, float(landing.tick) * dt, landing.side.letter, p.x, p.y,
            p.yaw)


def joints_columns(joint_names: Sequence[str]) -> Tuple[str, ...]:
    """Columns of ``joints.csv`` for the joints ``joint_names`` (``RobotInfo.joint_names``)."""
    return ("tick", "t", "x", "y", "z", "qx", "qy", "qz", "qw", *joint_names,
            *JOINTS_ERROR_COLUMNS)


def joints_row(j: JointState) -> Tuple[Value, ...]:
    """The ``joints.csv`` row of one IK result: base pose, joint positions [rad], and the task
    errors (``err_feet`` is the larger of the soles' position [m] and orientation [rad] error)."""
    e = j.errors
    return (
        j.header.tick, j.header.t, *j.base.position, *j.base.orientation, *j.q,
        max(e.feet_position, e.feet_orientation), e.com, e.waist, e.torso, e.posture,
    )
