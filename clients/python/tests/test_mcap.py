"""The MCAP recording of the paper walk (`wpg sim --ik --mcap`), read with the official `mcap`
reader and decoded with the Foxglove protobuf schemas: a frame per link per tick, the reference
frames equal to trajectory.csv, the links' sole frames (the IK's forward kinematics) equal to
them within the IK's tracking error, and every message of every channel decodable by its schema.
"""

from __future__ import annotations

import csv
import subprocess
from pathlib import Path
from typing import Any, Dict, List

import pytest

from conftest import BIN_DIR, REPO, require_binaries
from recordings import (
    LINKS,
    LOG_TIME_BASE_NS,
    FrameTransforms,
    SceneUpdate,
    check_channels,
    read_all,
)

#: Tick period of paper_fig10 [s].
DT = 0.01


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The paper walk's offline run with the IK, its CSVs and paper_fig10.mcap."""
    require_binaries()
    out = tmp_path_factory.mktemp("fig10")
    subprocess.run([str(BIN_DIR / "wpg"), "sim", "--scenario", "config/scenarios/paper_fig10.toml",
                    "--ik", "--no-plots", "--out", str(out), "--mcap", str(out / "paper_fig10.mcap")],
                   cwd=REPO, check=True, stdout=subprocess.DEVNULL)
    return out


def rows(path: Path) -> List[Dict[str, str]]:
    with open(path) as f:
        return list(csv.DictReader(f))


def tick_of(log_time: int) -> int:
    ticks = (log_time - LOG_TIME_BASE_NS) / (DT * 1e9)
    assert abs(ticks - round(ticks)) < 1e-6, log_time
    return round(ticks)


def test_every_channel_has_a_schema_and_every_message_decodes(run: Path) -> None:
    counts = check_channels(run / "paper_fig10.mcap")
    assert {"/tf", "/scene/robot", "/scene/gait", "wpg/humanoid28/footstep/state",
            "wpg/humanoid28/sync/preview", "wpg/humanoid28/lateral/reference",
            "wpg/humanoid28/wbik/joints", "wpg/humanoid28/footstep/ack"} <= set(counts), counts
    # The robot's geometry once (it would carry any mesh bytes), a link frame per tick.
    ticks = len(rows(run / "trajectory.csv"))
    assert counts["/scene/robot"] == 1 and counts["wpg/humanoid28/wbik/joints"] == ticks


def test_frames_follow_the_reference_and_the_ik(run: Path) -> None:
    trajectory = rows(run / "trajectory.csv")
    joints = rows(run / "joints.csv")
    links: Dict[int, Dict[str, Any]] = {}
    references: Dict[int, Dict[str, Any]] = {}
    robot_links = set()
    for schema, channel, message in read_all(run / "paper_fig10.mcap"):
        if channel.topic == "/tf":
            tf = FrameTransforms.FromString(message.data)
            tick = tick_of(message.log_time)
            frames = {t.child_frame_id: t for t in tf.transforms}
            assert all(t.parent_frame_id == "world" for t in tf.transforms)
            assert all(t.timestamp.ToNanoseconds() == message.log_time for t in tf.transforms)
            target = references if "reference/com" in frames else links
            assert tick not in target, f"two transform messages of tick {tick}"
            target[tick] = frames
        elif channel.topic == "/scene/robot":
            robot_links |= {e.frame_id for e in SceneUpdate.FromString(message.data).entities}
    # A frame for every link at every tick.
    assert sorted(links) == [int(r["tick"]) for r in trajectory] == sorted(references)
    assert all(len(f) == LINKS for f in links.values())
    # The visuals hang on those links.
    assert robot_links and robot_links <= set(next(iter(links.values())))
    for row, jrow in list(zip(trajectory, joints))[::37]:
        tick = int(row["tick"])
        ref, fk = references[tick], links[tick]
        # The reference frames carry the reference exactly (1e-6 m).
        for frame, prefix in [("reference/com", "com"), ("reference/l_sole", "lfoot"),
                              ("reference/r_sole", "rfoot")]:
            p = ref[frame].translation
            want = [float(row[f"{prefix}_{a}"]) for a in "xyz"]
            assert max(abs(p.x - want[0]), abs(p.y - want[1]), abs(p.z - want[2])) < 1e-6, \
                (tick, frame, p, want)
        # The soles of the IK's joints, through the forward kinematics: within the IK's
        # sole position error of that tick (joints.csv err_feet, plus rounding).
        err_feet = float(jrow["err_feet"])
        assert err_feet < 5e-3, (tick, err_feet)
        for link, frame in [("l_sole", "reference/l_sole"), ("r_sole", "reference/r_sole")]:
            a, b = fk[link].translation, ref[frame].translation
            d = ((a.x - b.x) ** 2 + (a.y - b.y) ** 2 + (a.z - b.z) ** 2) ** 0.5
            assert d <= err_feet + 1e-9, (tick, link, d, err_feet)


def test_the_gait_scene_shows_the_walk(run: Path) -> None:
    footsteps = rows(run / "footsteps.csv")
    last: Dict[str, Any] = {}
    for _, channel, message in read_all(run / "paper_fig10.mcap"):
        if channel.topic == "/scene/gait":
            for e in SceneUpdate.FromString(message.data).entities:
                last[e.id] = e
    assert {"footprints/landed", "support_polygon", "com", "zmp_ref", "zmp", "zmp_plan",
            "footprints/planned"} <= set(last)
    # Every landing leaves a footprint (4 edges, 2 points each), plus the two initial ones.
    points = last["footprints/landed"].lines[0].points
    assert len(points) == 8 * (len(footsteps) + 2), (len(points), len(footsteps))
    # The last footprints are the last landings: a footprint's centre is its corners' mean.
    corners = [points[i] for i in range(len(points) - 8, len(points), 2)]
    cx = sum(p.x for p in corners) / 4
    cy = sum(p.y for p in corners) / 4
    assert abs(cx - float(footsteps[-1]["x"])) < 1e-9 and abs(cy - float(footsteps[-1]["y"])) < 1e-9


def test_the_planned_footprints_are_where_the_feet_land(run: Path) -> None:
    # At every tick of a step, the first planned footprint is that step's landing
    # (footsteps.csv: the first landing at or after this tick, a step's last tick being its
    # impact), centre within 1e-9 m.
    landings = [(int(r["tick"]), float(r["x"]), float(r["y"])) for r in rows(run / "footsteps.csv")]
    checked = 0
    for _, channel, message in read_all(run / "paper_fig10.mcap"):
        if channel.topic != "/scene/gait":
            continue
        for e in SceneUpdate.FromString(message.data).entities:
            if e.id != "footprints/planned" or not e.lines[0].points:
                continue
            tick = tick_of(message.log_time)
            ahead = [(k, x, y) for (k, x, y) in landings if k >= tick]
            corners = [e.lines[0].points[i] for i in range(0, 8, 2)]
            cx, cy = sum(p.x for p in corners) / 4, sum(p.y for p in corners) / 4
            assert ahead and abs(cx - ahead[0][1]) < 1e-9 and abs(cy - ahead[0][2]) < 1e-9, (tick, ahead[0])
            checked += 1
    assert checked > 1000, checked
