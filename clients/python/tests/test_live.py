"""The Python client against the real Rust pipeline over Zenoh: `wpg up --external-clock` on a
private router port, a short walk driven in lockstep from Python, compared with the offline run
of the same script (`wpg sim`). Skipped, with the reason, when the Rust binaries are not built.
"""

from __future__ import annotations

import csv
import math
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, Iterator, List, Optional, Tuple

import pytest

from conftest import BIN_DIR, REPO, client_when_up, free_port, require_binaries
from hybrid_wpg import Client, ClientError, describe_ack, keys
from hybrid_wpg.client import AckTimeoutError, StreamTimeoutError
from hybrid_wpg.gait import landing_of, step_starting_next
from hybrid_wpg.record import (
    FOOTSTEPS_COLUMNS,
    TRAJECTORY_COLUMNS,
    footstep_row,
    joints_columns,
    joints_row,
    trajectory_row,
)
from hybrid_wpg.wire import (
    Accepted,
    CartesianRef,
    CommandAck,
    CommandKind,
    JointState,
    Refused,
    Start,
    Steer,
    Stop,
    WalkState,
)

pytestmark = pytest.mark.live

ROBOT = "humanoid28"

# The script, played the same way here and by `wpg sim`'s script player.
STEER_STEP = 2
STEER_DEG = -20.0
STOP_STEP = 4
#: Idle ticks driven after the walk has come to rest.
IDLE_TICKS = 20
#: Longest a tick may take through the chain [s] (debug builds, 2 cores).
TICK_TIMEOUT_S = 10.0
#: Upper bound on the walk [ticks].
MAX_TICKS = 1500

SCENARIO = f"""\
description = "Python lockstep test: start, steer {STEER_DEG} deg at step {STEER_STEP}, stop at step {STOP_STEP}"
robot = "{REPO / 'config/robots/humanoid28.toml'}"
gait = "{REPO / 'config/gait.toml'}"
lateral = "{REPO / 'config/lateral.toml'}"

[end]
idle_s = {2 * IDLE_TICKS / 100}
max_s = {MAX_TICKS / 100}

[[script]]
at_s = 0.0
start = true

[[script]]
at_step = {STEER_STEP}
steer_deg = {STEER_DEG}

[[script]]
at_step = {STOP_STEP}
stop = true
"""


@dataclass
class Pipeline:
    """A running `wpg up` and a client connected to its router."""

    process: subprocess.Popen
    log: Path
    client: Client

    def log_tail(self, lines: int = 40) -> str:
        return "\n".join(self.log.read_text(errors="replace").splitlines()[-lines:])


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Pipeline]:
    require_binaries()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    log = tmp_path_factory.mktemp("wpg-up") / "wpg-up.log"
    with open(log, "wb") as out:
        process = subprocess.Popen(
            [str(BIN_DIR / "wpg"), "up", "--compose", "deploy/compose.toml", "--external-clock",
             "--router", endpoint],
            cwd=REPO, stdout=out, stderr=subprocess.STDOUT,
        )
    try:
        with client_when_up(process, robot=ROBOT, connect=[endpoint]) as client:
            p = Pipeline(process, log, client)
            try:
                client.wait_alive(keys.PIPELINE, timeout=120.0)
            except ClientError as e:
                pytest.fail(f"the pipeline did not come up: {e}\n{p.log_tail()}")
            yield p
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


def test_services_announce_themselves(pipeline: Pipeline) -> None:
    c = pipeline.client
    assert c.robots_alive() == {ROBOT}
    assert c.services_alive() == set(keys.PIPELINE)
    info = c.robot_info()
    assert info.robot == ROBOT
    assert info.dt == 0.01
    assert len(info.joint_names) == len(set(info.joint_names)) > 0


@dataclass
class Walk:
    """What the lockstep walk received."""

    references: List[CartesianRef] = field(default_factory=list)
    joints: List[JointState] = field(default_factory=list)
    #: (id, tick it was sent before, kind) of every command sent.
    sent: List[Tuple[int, int, CommandKind]] = field(default_factory=list)
    acks: Dict[int, CommandAck] = field(default_factory=dict)
    seconds: float = 0.0


@pytest.fixture(scope="module")
def walk(pipeline: Pipeline) -> Walk:
    """Start at tick 0, steer at the first tick of step STEER_STEP, stop at the first tick of
    step STOP_STEP; tick k+1 goes out only once the joints of tick k have arrived."""
    c = pipeline.client
    w = Walk()
    with c.stream("reference") as references, c.stream("joints") as joints, c.stream("ack") as acks:
        # Let our subscriptions reach the services before the first tick (as `wpg up --walk`).
        time.sleep(0.5)
        started = time.monotonic()
        idle = 0
        for k in range(MAX_TICKS):
            previous = w.references[-1].sagittal if w.references else None
            starting = step_starting_next(previous) if previous is not None else None
            due: List[CommandKind] = []
            if k == 0:
                due.append(Start())
            if starting == STEER_STEP:
                due.append(Steer(phi=math.radians(STEER_DEG)))
            if starting == STOP_STEP:
                due.append(Stop())
            for kind in due:
                w.sent.append((c.send(kind), k, kind))
            c.tick(k)
            try:
                r = references.next(TICK_TIMEOUT_S)
                j = joints.next(TICK_TIMEOUT_S)
            except StreamTimeoutError as e:
                pytest.fail(f"tick {k}: {e}\n{pipeline.log_tail()}")
            # Lockstep: exactly this tick, once, on both streams.
            assert (r.header.tick, j.header.tick) == (k, k), f"tick {k}: got reference {r.header.tick}, joints {j.header.tick}"
            w.references.append(r)
            w.joints.append(j)
            stopped = any(isinstance(kind, Stop) for _, _, kind in w.sent)
            idle = idle + 1 if stopped and r.sagittal.state is WalkState.Idle else 0
            if idle >= IDLE_TICKS:
                break
        w.seconds = time.monotonic() - started
        while True:
            try:
                a = acks.next(0.5)
            except StreamTimeoutError:
                break
            w.acks[a.id] = a
        # Nothing late or duplicated trails the last tick.
        for stream in (references, joints):
            with pytest.raises(StreamTimeoutError):
                stream.next(0.3)
    return w


def test_lockstep_walk_has_every_tick_once(walk: Walk) -> None:
    n = len(walk.references)
    assert [r.header.tick for r in walk.references] == list(range(n))
    assert [j.header.tick for j in walk.joints] == list(range(n))
    assert n < MAX_TICKS, "the walk never came back to Idle"
    states = {r.sagittal.state for r in walk.references}
    assert states == set(WalkState), f"states seen: {states}"
    assert max(r.sagittal.step for r in walk.references) == STOP_STEP + 1  # the closing step
    for j in walk.joints:
        assert len(j.q) == len(j.q_vel) > 0
        assert all(math.isfinite(v) for v in j.q)
    print(f"{n} lockstep ticks in {walk.seconds:.2f} s ({n / walk.seconds:.0f} ticks/s)")


def test_commands_are_acknowledged_at_their_tick(walk: Walk) -> None:
    assert [type(kind) for _, _, kind in walk.sent] == [Start, Steer, Stop]
    assert sorted(walk.acks) == sorted(i for i, _, _ in walk.sent)
    for command_id, k, kind in walk.sent:
        ack = walk.acks[command_id]
        assert ack.header.tick == k, describe_ack(ack)
        assert ack.requested == kind
        assert isinstance(ack.outcome, Accepted), describe_ack(ack)
    steer_tick = walk.sent[1][1]
    r = walk.references[steer_tick].sagittal
    assert (r.step, r.phase_tick) == (STEER_STEP, 1), "the steer went out at the first tick of its step"


def read_csv(path: Path) -> List[List[str]]:
    with open(path, newline="") as f:
        return list(csv.reader(f))


def typed(row: List[str], columns: Tuple[str, ...]) -> Tuple[object, ...]:
    """A CSV row with the types `record` gives: integers, names and letters, floats."""
    ints = {"tick", "step"}
    texts = {"state", "stance", "side"}
    return tuple(int(v) if c in ints else v if c in texts else float(v) for c, v in zip(columns, row))


@pytest.fixture(scope="module")
def offline(walk: Walk, tmp_path_factory: pytest.TempPathFactory) -> Tuple[Path, str]:
    """`wpg sim --ik` of the same script: its output directory and what it printed."""
    d = tmp_path_factory.mktemp("offline")
    (d / "scenario.toml").write_text(SCENARIO)
    run = subprocess.run(
        [str(BIN_DIR / "wpg"), "sim", "--scenario", str(d / "scenario.toml"), "--out", str(d / "out"),
         "--ik", "--no-plots"],
        cwd=REPO, capture_output=True, text=True, timeout=120,
    )
    assert run.returncode == 0, run.stderr
    return d / "out", run.stdout


def test_network_run_equals_offline_run(walk: Walk, offline: Tuple[Path, str]) -> None:
    out, _ = offline
    rows = read_csv(out / "trajectory.csv")
    assert tuple(rows[0]) == TRAJECTORY_COLUMNS
    expected = [typed(row, TRAJECTORY_COLUMNS) for row in rows[1:]]
    assert len(expected) >= len(walk.references), "the offline run ended before the network run"
    for r, want in zip(walk.references, expected):
        got = trajectory_row(r)
        diff = [(c, g, w) for c, g, w in zip(TRAJECTORY_COLUMNS, got, want) if g != w]
        assert not diff, f"tick {r.header.tick}: (column, network, offline) {diff}"
    # The offline run is idle over the extra ticks it ran.
    assert all(row[2] == "Idle" for row in expected[len(walk.references):])


def test_joints_equal_offline_ik(pipeline: Pipeline, walk: Walk, offline: Tuple[Path, str]) -> None:
    out, _ = offline
    rows = read_csv(out / "joints.csv")
    columns = joints_columns(pipeline.client.robot_info().joint_names)
    assert tuple(rows[0]) == columns
    assert len(rows) - 1 >= len(walk.joints), "the offline run ended before the network run"
    for j, row in zip(walk.joints, rows[1:]):
        want = (int(row[0]), *map(float, row[1:]))
        got = joints_row(j)
        diff = [(c, g, w) for c, g, w in zip(columns, got, want) if g != w]
        assert not diff, f"tick {j.header.tick}: (column, network, offline) {diff[:5]}"


def test_landings_equal_offline_footsteps(walk: Walk, offline: Tuple[Path, str]) -> None:
    out, _ = offline
    rows = read_csv(out / "footsteps.csv")
    assert tuple(rows[0]) == FOOTSTEPS_COLUMNS
    landings = [landing_of(r.header.tick, r.sagittal) for r in walk.references]
    got = [footstep_row(l, 0.01) for l in landings if l is not None]
    assert got == [typed(row, FOOTSTEPS_COLUMNS) for row in rows[1:]]
    assert len(got) == STOP_STEP + 1


def test_acks_equal_offline_acks(walk: Walk, offline: Tuple[Path, str]) -> None:
    _, printed = offline
    offline_acks = [line.strip() for line in printed.splitlines() if line.startswith("  tick ")]
    assert [describe_ack(walk.acks[i]) for i, _, _ in walk.sent] == offline_acks


def test_an_ack_waits_for_the_next_tick(pipeline: Pipeline, walk: Walk) -> None:
    # On the external clock a command is taken only when a tick runs.
    c = pipeline.client
    command_id = c.send(Stop())
    with pytest.raises(AckTimeoutError):
        c.wait_ack(command_id, timeout=0.5)
    k = len(walk.references)
    c.tick(k)
    ack = c.wait_ack(command_id, timeout=TICK_TIMEOUT_S)
    assert ack.header.tick == k and ack.requested == Stop()
    assert isinstance(ack.outcome, (Accepted, Refused)), describe_ack(ack)


def test_launcher_stops_cleanly_on_sigterm(pipeline: Pipeline) -> None:
    pipeline.client.close()
    pipeline.process.send_signal(signal.SIGTERM)
    try:
        code = pipeline.process.wait(timeout=30)
    except subprocess.TimeoutExpired:
        pytest.fail(f"wpg up still running 30 s after SIGTERM:\n{pipeline.log_tail()}")
    log = pipeline.log.read_text(errors="replace")
    assert code == 0, pipeline.log_tail()
    # Every process the launcher started (the stages share processes by the compose file)
    # stopped with status 0.
    started = {line.split()[0] for line in log.splitlines()
               if line.split()[1:3] == ["│", "started"]}
    assert started, pipeline.log_tail()
    for process in started:
        assert any(line.split() == [process, "│", "stopped", "(exit", "status:", "0)"]
                   for line in log.splitlines()), f"{process} did not stop cleanly:\n{pipeline.log_tail()}"
    assert "killing" not in log
