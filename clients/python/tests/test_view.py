"""The 3D scene of a live walk, three ways at once on one `wpg up --walk --record` (its own router
port, the wall clock at 100 Hz): `wpg view`'s Foxglove WebSocket server, spoken to with the
Foxglove protocol (`foxglove.sdk.v1`) by a client subscribing to the frame transforms; `wpg
record`, a separate observer that stops by itself when the walk ends; and the launcher's own
walk.mcap beside its CSVs."""

from __future__ import annotations

import csv
import json
import re
import signal
import struct
import subprocess
import time
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import pytest

from conftest import BIN_DIR, REPO, client_when_up, free_port, require_binaries
from hybrid_wpg import Client, keys
from recordings import (
    LINKS,
    LOG_TIME_BASE_NS,
    VISUALS,
    FrameTransforms,
    SceneUpdate,
    check_channels,
    connect,
    make_reader,
)

pytestmark = pytest.mark.live

ROBOT = "humanoid28"
#: The pipeline's tick rate [Hz] (config/gait.toml) and the tolerance on the measured one.
TICK_RATE_HZ = 100.0
RATE_TOLERANCE = 0.15
#: The longest a tick typically takes from its clock through the viewer to its client [s]:
#: live, not queued behind the ticks before it (a viewer that cannot keep up falls behind by
#: a second every two seconds of a walk at half its rate).
LIVE_LAG_S = 0.25
#: How long the WebSocket client measures [s].
MEASURE_S = 2.0
#: The longest a viewer subscribing mid-walk waits for the robot's geometry: the next tick
#: (0.01 s) plus scheduling [s].
LATE_GEOMETRY_S = 1.0

#: Standing for 3 s (time for the viewers to connect), then three steps.
SCENARIO = f"""\
description = "Live scene test: stand 3 s, walk, stop at step 3"
robot = "{REPO / 'config/robots/humanoid28.toml'}"
gait = "{REPO / 'config/gait.toml'}"
lateral = "{REPO / 'config/lateral.toml'}"

[end]
idle_s = 1.0
max_s = 30.0

[[script]]
at_s = 3.0
start = true

[[script]]
at_step = 3
stop = true
"""


def link_transforms(url: str, deadline: float) -> Tuple[List[Tuple[float, int]], float]:
    """(receipt wall-clock time [s], tick) of every link transform message on /tf for MEASURE_S,
    through the Foxglove WebSocket protocol; then, subscribing to the robot's geometry only
    now (mid-walk, long after it was first logged), how long it took to arrive [s]."""
    while True:
        try:
            ws = connect(url, subprotocols=["foxglove.sdk.v1"], open_timeout=2)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
    received: List[Tuple[float, int]] = []
    with ws:
        assert ws.subprotocol == "foxglove.sdk.v1"
        channels: Dict[str, dict] = {}
        while "/tf" not in channels:
            msg = json.loads(ws.recv(timeout=10))
            if msg["op"] == "advertise":
                channels.update({c["topic"]: c for c in msg["channels"]})
        tf, robot = channels["/tf"], channels["/scene/robot"]
        assert (tf["encoding"], tf["schemaName"]) == ("protobuf", "foxglove.FrameTransforms")
        assert robot["schemaName"] == "foxglove.SceneUpdate"
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": tf["id"]}]}))
        end = None
        while end is None or time.monotonic() < end:
            data = ws.recv(timeout=10)
            if isinstance(data, str):
                continue
            # Binary message data: opcode 1, subscription id u32, log time u64 [ns], payload.
            opcode, sub, log_time = struct.unpack_from("<BIQ", data)
            assert (opcode, sub) == (1, 7)
            msg = FrameTransforms.FromString(data[13:])
            if len(msg.transforms) != LINKS:
                continue  # the reference frames, on the same channel
            assert msg.transforms[0].timestamp.ToNanoseconds() == log_time
            received.append((time.time(), round((log_time - LOG_TIME_BASE_NS) / 1e7)))
            end = end or time.monotonic() + MEASURE_S
        asked = time.monotonic()
        ws.send(json.dumps({"op": "subscribe",
                            "subscriptions": [{"id": 8, "channelId": robot["id"]}]}))
        while True:
            data = ws.recv(timeout=10)
            if isinstance(data, str) or struct.unpack_from("<BI", data) != (1, 8):
                continue
            waited = time.monotonic() - asked
            update = SceneUpdate.FromString(data[13:])
            shapes = sum(len(e.cubes) + len(e.cylinders) + len(e.spheres)
                         for e in update.entities)
            assert shapes == VISUALS and all(e.frame_locked for e in update.entities)
            return received, waited


def mcap_link_ticks(path: Path) -> List[int]:
    """The ticks of the link frames in recording `path`, checking every channel's messages
    against its schema and that the robot's geometry (with any mesh bytes) is in it exactly
    once, however long the walk."""
    assert check_channels(path)["/scene/robot"] == 1
    ticks = []
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=["/tf"]):
            if len(FrameTransforms.FromString(message.data).transforms) == LINKS:
                ticks.append(round((message.log_time - LOG_TIME_BASE_NS) / 1e7))
    return ticks


def test_live_view_and_recordings_of_one_walk(tmp_path: Path) -> None:
    require_binaries()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    ws_port = free_port()
    scenario = tmp_path / "walk.toml"
    scenario.write_text(SCENARIO)
    log = open(tmp_path / "wpg-up.log", "wb")
    up = subprocess.Popen([str(BIN_DIR / "wpg"), "up", "--walk", str(scenario), "--router",
                           endpoint, "--record", str(tmp_path / "up")],
                          cwd=REPO, stdout=log, stderr=subprocess.STDOUT)
    viewers: List[subprocess.Popen] = []
    #: The clock's stamp of each tick [ns since the epoch], from the joints that close it.
    issued: Dict[int, int] = {}
    c: Optional[Client] = None
    try:
        c = client_when_up(up, robot=ROBOT, connect=[endpoint])
        c.wait_alive(keys.PIPELINE, timeout=120.0)
        clock = c.on_joints(lambda j: issued.__setitem__(j.header.tick, j.header.origin_ns))
        node = ["--connect", endpoint, "--robot", ROBOT]
        view = subprocess.Popen([str(BIN_DIR / "wpg"), "view", "--bind", f"127.0.0.1:{ws_port}",
                                 *node], cwd=REPO, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        record = subprocess.Popen([str(BIN_DIR / "wpg"), "record", "--out",
                                   str(tmp_path / "record.mcap"), *node], cwd=REPO,
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        viewers = [view, record]
        received, geometry_wait = link_transforms(f"ws://127.0.0.1:{ws_port}",
                                                  time.monotonic() + 30)
        clock.close()
        c.close()
        c = None
        print(f"the robot's geometry reached a late subscriber after {geometry_wait:.3f} s")
        assert geometry_wait < LATE_GEOMETRY_S

        # Decodable transforms of every tick, advancing, at the tick rate and live. The rate is
        # the clock's, by its stamps of the ticks received: typically a period apart (a stall
        # of a loaded machine delays one tick and the schedule restarts from it, the ticks
        # missed are not caught up with: the count over the window falls, not the period).
        (t0, k0), (t1, k1) = received[0], received[-1]
        ticks = [k for _, k in received]
        assert all(b > a for a, b in zip(ticks, ticks[1:])), ticks
        assert k1 - k0 <= 1.1 * (len(received) - 1), "ticks missing in the stream"
        stamped = [k for k in ticks if k in issued]
        assert len(stamped) >= 0.9 * len(ticks), (len(stamped), len(ticks))
        periods = sorted((issued[b] - issued[a]) / 1e9 / (b - a)
                         for a, b in zip(stamped, stamped[1:]))
        rate = 1.0 / periods[len(periods) // 2]
        lags = sorted(t - issued[k] / 1e9 for t, k in received if k in issued)
        lag = lags[len(lags) // 2]
        print(f"{len(received)} link transform messages over {t1 - t0:.2f} s, ticks {k0}..{k1}: "
              f"{rate:.1f} Hz by the clock's stamps, {lag * 1e3:.1f} ms from the clock typically")
        assert abs(rate - TICK_RATE_HZ) < RATE_TOLERANCE * TICK_RATE_HZ, (rate, len(received))
        assert lag < LIVE_LAG_S, lags

        view.send_signal(signal.SIGINT)
        out, _ = view.communicate(timeout=30)
        assert view.returncode == 0, out
        # The recorder ends by itself with the walk.
        record_out, _ = record.communicate(timeout=120)
        assert record.returncode == 0, record_out
        assert up.wait(timeout=120) == 0, (tmp_path / "wpg-up.log").read_text()
    finally:
        if c is not None:
            c.close()
        for p in [*viewers, up]:
            if p.poll() is None:
                p.kill()
                p.wait()
        log.close()

    # wpg up's walk.mcap: a link frame per tick of its trajectory.csv.
    with open(tmp_path / "up" / "trajectory.csv") as f:
        csv_ticks = [int(r["tick"]) for r in csv.DictReader(f)]
    up_ticks = mcap_link_ticks(tmp_path / "up" / "walk.mcap")
    assert set(csv_ticks) <= set(up_ticks), sorted(set(csv_ticks) - set(up_ticks))[:10]
    # wpg record's file: the ticks in order through the whole walk (it joined while standing),
    # every one but those it said it lost. (An observer is not a service: the router drops
    # what its session cannot take at once, so that nobody stalls the walk by not reading;
    # on a loaded machine it happens.)
    rec_ticks = mcap_link_ticks(tmp_path / "record.mcap")
    lost = re.search(r"(\d+) joint ticks lost", record_out)
    missing = sorted(set(range(rec_ticks[0], rec_ticks[-1] + 1)) - set(rec_ticks))
    print(f"wpg record: ticks {rec_ticks[0]}..{rec_ticks[-1]}, the walk {csv_ticks[0]}..{csv_ticks[-1]}"
          f", lost {missing}")
    assert all(b > a for a, b in zip(rec_ticks, rec_ticks[1:])), "ticks repeated or out of order"
    assert len(missing) == (int(lost.group(1)) if lost else 0), (missing, record_out)
    assert rec_ticks[0] < csv_ticks[0] + 300 and rec_ticks[-1] >= csv_ticks[-1] - 100
