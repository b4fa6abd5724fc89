"""hybrid_wpg.record's columns against the Rust writer, clients/wpg/src/record.rs."""

from __future__ import annotations

import re
from dataclasses import replace
from typing import Tuple

from conftest import GOLDEN, REPO
from hybrid_wpg import record, wire
from hybrid_wpg.gait import landing_of, step_starting_next

RECORD_RS = (REPO / "clients" / "wpg" / "src" / "record.rs").read_text()


def rust_const(name: str) -> Tuple[str, ...]:
    m = re.search(rf'pub const {name}: &str = "([^"]*)";', RECORD_RS)
    assert m is not None, f"record.rs has no {name}"
    return tuple(m.group(1).split(","))


def test_columns_match_the_rust_writer() -> None:
    assert record.TRAJECTORY_COLUMNS == rust_const("TRAJECTORY_HEADER")
    assert record.FOOTSTEPS_COLUMNS == rust_const("FOOTSTEPS_HEADER")
    assert record.JOINTS_ERROR_COLUMNS == rust_const("JOINTS_ERROR_COLUMNS")
    joints_format = re.search(r'format!\("tick,t,x,y,z,qx,qy,qz,qw,\{\},\{JOINTS_ERROR_COLUMNS\}"', RECORD_RS)
    assert joints_format is not None
    assert record.joints_columns(["a", "b"]) == ("tick", "t", "x", "y", "z", "qx", "qy", "qz", "qw",
                                                 "a", "b", *record.JOINTS_ERROR_COLUMNS)


def test_rows_of_the_golden_messages() -> None:
    r = wire.decode_cartesian_ref((GOLDEN / "CartesianRef.bin").read_bytes())
    row = record.trajectory_row(r)
    assert len(row) == len(record.TRAJECTORY_COLUMNS)
    named = dict(zip(record.TRAJECTORY_COLUMNS, row))
    assert (named["tick"], named["state"], named["step"], named["stance"]) == (46, "Walking", 7, "R")
    # The CoM columns are the reference's (the pattern plus the multibody compensation); the
    # acceleration and ZMP columns are the first preview stage's, as record.rs writes them.
    assert (named["com_x"], named["com_y"], named["rfoot_yaw"]) == (1.204, -0.241, -0.52)
    assert (named["com_x"], named["com_y"], named["com_z"]) == r.com
    assert (named["com_ax"], named["com_ay"]) == r.cart_table.com_acc == (0.05, 0.2)
    assert (named["zmp_ref_x"], named["zmp_ref_y"]) == r.cart_table.zmp_ref == (1.19, -0.27)
    assert (named["zmp_x"], named["zmp_y"]) == r.cart_table.zmp == (1.195, -0.26)
    assert (named["comp_x"], named["comp_y"]) == r.compensation.com[:2]
    j = wire.decode_joint_state((GOLDEN / "JointState.bin").read_bytes())
    row = record.joints_row(j)
    assert len(row) == len(record.joints_columns(["q"] * len(j.q)))
    assert row[:2] == (47, 0.47000000000000003) and row[9:13] == (0.1, -0.35, 0.7, -0.35)
    assert row[13] == 2e-7  # the larger of the feet position and orientation errors


def test_gait_helpers_on_the_golden_state() -> None:
    s = wire.decode_gait_state((GOLDEN / "GaitState.bin").read_bytes()).sagittal
    # Tick 12 of a 40-tick phase: neither a step start nor an impact.
    assert step_starting_next(s) is None and landing_of(44, s) is None
    last = replace(s, phase_tick=40)
    assert step_starting_next(last) == 8
    assert step_starting_next(replace(last, state=wire.WalkState.LastStep)) is None
    assert step_starting_next(replace(last, state=wire.WalkState.Starting, support=wire.Double())) == 1
    landing = landing_of(44, last)
    assert landing is not None
    assert (landing.step, landing.side, landing.pose) == (7, wire.Side.Left, s.lfoot)
    assert record.footstep_row(landing, 0.01) == (7, 44, 0.44, "L", 1.3, -0.15, -0.4)
