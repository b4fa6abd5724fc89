"""The robot's last line (docs/simulator.md, "The guard at the robot"): the joint guard's law
(position, velocity and acceleration limits, numbers worked out by hand from
models/humanoid28's URDF limits) and the simulator's tick authority (a JointState of a tick
the clock did not issue is refused and the clock goes on)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hybrid_wpg import keys, wire
from wpg_sim import config, guard, service
from wpg_sim.guard import JointGuard
from wpg_sim.physics import Simulator

from generated_walks import ROOT

HUMANOID = ROOT / "config" / "robots" / "humanoid28.toml"
DT = 0.01  # tick period of the tests [s]
ROBOT = "humanoid28"
FORGED_TICK = 10**12


@pytest.fixture(scope="module")
def robot() -> config.RobotInfo:
    return config.load_robot(HUMANOID)


@pytest.fixture(scope="module")
def sim() -> Simulator:
    return Simulator(config.load(HUMANOID))


def home(robot: config.RobotInfo) -> np.ndarray:
    return np.array([robot.home.get(n, 0.0) for n in robot.joints])


def new_guard(robot: config.RobotInfo) -> JointGuard:
    """humanoid28 has no mimic joints: every joint is servoed."""
    return JointGuard(robot.joints, robot.limits, np.arange(len(robot.joints)), DT)


def test_the_limits_are_the_urdfs(robot):
    assert robot.limits["LHipSag"] == config.JointLimits(lower=-2.0, upper=1.0, velocity=8.0)
    assert robot.limits["LShLat"] == config.JointLimits(lower=-0.2, upper=2.8, velocity=8.0)
    assert len(robot.limits) == len(robot.joints) == 28


def test_joints_overrides_replace_the_urdf_limits_key_by_key(tmp_path):
    text = HUMANOID.read_text().replace('urdf = "../../models',
                                        f'urdf = "{ROOT / "models"}')
    path = tmp_path / "h.toml"
    path.write_text(text + "\n[joints.LHipSag]\nupper = 0.5\nvelocity = 4.0\n")
    assert config.load_robot(path).limits["LHipSag"] == config.JointLimits(-2.0, 0.5, 4.0)
    path.write_text(text + "\n[joints.LHipSagg]\nupper = 0.5\n")
    with pytest.raises(config.ConfigError, match="joints.LHipSagg: unknown joint"):
        config.load_robot(path)


def test_all_joints_at_their_upper_limits_from_standing_are_refused(robot):
    """Standing at home, then every joint at its upper limit 10 ms later: the farthest in
    velocity is LShLat, 0.1 -> 2.8 rad, (2.8 - 0.1) / 0.01 s = 270 rad/s against 1.5 x
    8 rad/s = 12 rad/s; every one of the 28 joints asks more than its bound (the nearest,
    RShLat -0.1 -> 0.2 rad, 30 rad/s against 12)."""
    g = new_guard(robot)
    q0 = home(robot)
    assert g.check(0, q0) is None
    g.take(0, q0)
    upper = np.array([robot.limits[n].upper for n in robot.joints])
    why = g.check(1, upper)
    assert why == ("LShLat: needs 270 rad/s, above 1.5 x its 8 rad/s limit "
                   "(and 27 other joints)"), why
    # Refused: nothing changed, the posture held is the one that can be followed.
    assert g.tick == 0 and np.array_equal(g.q, q0)
    assert g.check(1, q0) is None


def test_a_joint_is_brought_to_its_limit_only_within_the_bounds(robot):
    """LHipSag from -0.35 rad at rest: +0.05 rad in a tick (5 rad/s, 500 rad/s²) is
    followed, +0.11 rad (11 rad/s, under 12 rad/s, but 1100 rad/s² from rest) is not; on at
    10 rad/s (500 rad/s²), then 12.5 rad/s is too fast, 11.9 rad/s is not; on at 5 rad/s up
    to its upper limit of 1 rad, and not a nanoradian past it. An attacker holding the body's
    credential can do this: the guard bounds how fast and how far the joints go, not
    whether."""
    g = new_guard(robot)
    j = robot.joints.index("LHipSag")
    q = home(robot)
    g.take(0, q.copy())

    def step(tick: int, dq: float):
        target = g.q.copy()
        target[j] += dq
        return target, g.check(tick, target)

    target, why = step(1, 0.11)
    assert why == "LHipSag: needs 1100 rad/s², above the 1000 rad/s² bound", why
    target, why = step(1, 0.05)
    assert why is None
    g.take(1, target)
    target, why = step(2, 0.10)
    assert why is None
    g.take(2, target)
    target, why = step(3, 0.125)
    assert why == "LHipSag: needs 12.5 rad/s, above 1.5 x its 8 rad/s limit", why
    target, why = step(3, 0.119)
    assert why is None
    g.take(3, target)
    tick = 4
    while g.q[j] + 0.05 <= 1.0:  # on at 5 rad/s (690 rad/s² to slow down to it)
        target, why = step(tick, 0.05)
        assert why is None, (tick, why)
        g.take(tick, target)
        tick += 1
    target, why = step(tick, 1.0 - g.q[j] + 2e-9)
    assert why == "LHipSag: 1 rad is beyond its upper limit 1 rad", why
    target, why = step(tick, 1.0 - g.q[j])
    assert why is None


def test_non_finite_and_out_of_range_first_targets_are_refused(robot):
    g = new_guard(robot)
    q = home(robot)
    q[robot.joints.index("LKneeSag")] = 2.5
    assert g.check(0, q) == "LKneeSag: 2.5 rad is beyond its upper limit 2.4 rad"
    q[robot.joints.index("LKneeSag")] = math.nan
    assert g.check(0, q) == "LKneeSag: nan rad is not finite"


def test_the_steer10_walk_passes_the_guard_untouched(robot, steer10):
    """Every target of `hardware_steer10` through the IK is admitted; how close it comes to
    each bound (docs/simulator.md states the margins of every shipped walk)."""
    from wpg_sim import playback

    joints = playback.read_joints(steer10 / "joints.csv", robot.joints)
    g = new_guard(robot)
    for tick, q in zip(joints.tick, joints.q):
        why = g.check(int(tick), q)
        assert why is None, (int(tick), why)
        g.take(int(tick), q)
    m = guard.margins(g, joints.tick, joints.q)
    assert m["position"][0] >= 0.0 and m["velocity"][0] <= 1.0 + 1e-9, m
    assert m["acceleration"][0] < guard.ACCELERATION_MAX_RADPS2, m


def test_the_guard_command_checks_a_walk_directory(robot, steer10, tmp_path, capsys):
    """`python -m wpg_sim guard DIR` (docs/simulator.md's margins table): exit 0 and the
    margins for the walk as generated; exit 1 naming the tick and the joint once a target of
    it jumps (LHipSag 0.3 rad in a tick, 30 rad/s against 12)."""
    from wpg_sim.__main__ import main

    scenario = str(ROOT / "config" / "scenarios" / "hardware_steer10.toml")
    assert main(["guard", str(steer10), "--scenario", scenario]) == 0
    out = capsys.readouterr().out
    assert "every target admitted; smallest position margin" in out, out
    lines = (steer10 / "joints.csv").read_text().splitlines()
    header = lines[0].split(",")
    col = header.index("LHipSag")
    row = lines[201].split(",")
    row[col] = repr(float(row[col]) + 0.3)
    lines[201] = ",".join(row)
    (tmp_path / "joints.csv").write_text("\n".join(lines) + "\n")
    assert main(["guard", str(tmp_path), "--scenario", scenario]) == 1
    out = capsys.readouterr().out
    assert f"tick {row[0]} refused: LHipSag: needs 3" in out and "above 1.5 x" in out, out


# -- the clock's authority ---------------------------------------------------------------------


def joint_state(tick: int, q: np.ndarray, base: np.ndarray) -> wire.JointState:
    return wire.JointState(
        header=wire.Header(robot=ROBOT, tick=tick, t=tick * DT, origin_ns=0),
        base=wire.Pose(position=tuple(base[:3]), orientation=tuple(base[3:])),
        q=tuple(float(v) for v in q), q_vel=(0.0,) * len(q),
        errors=wire.TaskErrors(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), at_position_limit=(),
        at_velocity_limit=(), status=wire.Ok(), solver_iterations=0, solve_time_us=0.0)


def test_joints_of_a_tick_not_issued_are_refused_before_the_queue(robot):
    q = home(robot)
    base = np.array([0.0, 0.0, 0.9, 0.0, 0.0, 0.0, 1.0])
    clock = service.SimService(None, None, ROBOT, issue=True, realtime=False)
    clock.admit(joint_state(0, q, base))  # before the first tick is issued
    clock.next_tick = 7
    clock.admit(joint_state(FORGED_TICK, q, base))
    assert clock.refused.total == 2 and clock.inbox.empty()
    assert "tick 1000000000000 refused: not the tick this clock issued and waits for (7)" == \
        clock.refused.last
    clock.admit(joint_state(7, q, base))
    clock.admit(joint_state(3, q, base))  # late: counted, not queued
    assert clock.inbox.qsize() == 1 and clock.health.reordered == 1
    assert clock.health.last_tick is None  # nothing became state



class _Sample:
    """What :meth:`SimService.on_tick` uses of a Zenoh sample: ``payload.to_bytes()``."""

    def __init__(self, data: bytes) -> None:
        self.payload, self._data = self, data

    def to_bytes(self) -> bytes:
        return self._data


def tick_sample(tick: int) -> _Sample:
    return _Sample(wire.encode_tick(wire.Tick(header=wire.Header(
        robot=ROBOT, tick=tick, t=tick * DT, origin_ns=0))))


def test_a_follower_holds_joints_that_come_before_their_tick_and_refuses_those_far_ahead(
        robot):
    """With --ticks follow the ticks and the joints come through two subscribers, each
    handled in a thread of its own: joints of tick k may be handled before tick k though
    they came after it. They are held for their tick, up to AHEAD_MAX ticks ahead of the
    newest seen (any before the first tick): a forged tick 10^12 is refused once a tick is
    seen, and never queued."""
    q = home(robot)
    base = np.array([0.0, 0.0, 0.9, 0.0, 0.0, 0.0, 1.0])
    follower = service.SimService(None, None, ROBOT, issue=False, realtime=False)
    follower.admit(joint_state(0, q, base))  # before any tick seen: held
    follower.admit(joint_state(FORGED_TICK, q, base))  # held too, until a tick is seen
    assert follower.refused.total == 0 and follower.inbox.empty()
    follower.on_tick(tick_sample(0))
    assert [j.header.tick for j in list(follower.inbox.queue)] == [0]
    assert follower.refused.total == 1 and follower.refused.last == (
        f"tick {FORGED_TICK} refused: ahead of the newest tick issued on "
        f"{keys.CLOCK.key(ROBOT)} (0)")
    follower.admit(joint_state(2, q, base))  # held for tick 2
    follower.admit(joint_state(service.AHEAD_MAX, q, base))  # held, the farthest
    follower.admit(joint_state(1 + service.AHEAD_MAX, q, base))  # too far: refused at once
    assert follower.refused.total == 2 and follower.inbox.qsize() == 1
    assert follower.refused.last.startswith(f"tick {1 + service.AHEAD_MAX} refused: ahead")
    follower.on_tick(tick_sample(1))
    assert follower.inbox.qsize() == 1
    follower.admit(joint_state(1, q, base))
    follower.on_tick(tick_sample(2))
    assert [j.header.tick for j in list(follower.inbox.queue)] == [0, 1, 2]
    assert [j.header.tick for j in follower.early] == [service.AHEAD_MAX]
    assert follower.refused.total == 2


class _Handle:
    def undeclare(self) -> None:
        pass


class _Publisher:
    def __init__(self, key: str, session: "_Session") -> None:
        self.key, self.session = key, session

    def put(self, payload: bytes) -> None:
        self.session.puts.append((self.key, payload))
        if self.key == keys.CLOCK.key(ROBOT):
            self.session.on_tick(wire.decode_tick(payload).header.tick)


class _Session:
    """What :meth:`SimService.run` uses of a Zenoh session, its puts recorded and its ticks
    answered by `on_tick(tick)`."""

    def __init__(self, on_tick) -> None:
        self.puts: list[tuple[str, bytes]] = []
        self.on_tick = on_tick

    def declare_publisher(self, key: str, **_) -> _Publisher:
        return _Publisher(key, self)

    def declare_subscriber(self, key: str, callback) -> _Handle:
        return _Handle()

    def liveliness(self) -> "_Session":
        return self

    def declare_token(self, key: str) -> _Handle:
        return _Handle()


def test_a_forged_tick_is_refused_and_the_clock_goes_on(sim):
    """The simulator as the clock (--ticks issue) answered at every tick first by forged
    joints (tick 10^12, then, after the first tick, which places the robot, the tick itself
    with every joint at its upper limit), then by the body's real ones (standing at home):
    50 ticks issued and simulated in order, every forgery refused, the robot upright."""
    pose, q0 = sim.home_pose()
    upper = np.array([sim.cfg.robot.limits[n].upper for n in sim.joint_names])
    svc: service.SimService

    def pipeline(tick: int) -> None:
        if tick >= 50:
            svc.stop.set()
            return
        svc.admit(joint_state(FORGED_TICK, q0, pose))
        if tick > 0:
            svc.admit(joint_state(tick, upper, pose))
        svc.admit(joint_state(tick, q0, pose))

    session = _Session(pipeline)
    svc = service.SimService(sim, session, ROBOT, issue=True, realtime=False)
    svc.first_tick = lambda: 0
    svc.robot_info = lambda: wire.RobotInfo(robot=ROBOT, joint_names=sim.joint_names, dt=DT)
    assert svc.run(None) == 0
    states = [wire.decode_sim_state(p) for k, p in session.puts
              if k == keys.SIM_STATE.key(ROBOT)]
    assert [s.header.tick for s in states] == list(range(50))
    assert all(s.fall is None for s in states)
    assert svc.health.last_tick == 49 and svc.health.lost == 0
    assert svc.refused.total == 50 + 49  # every forgery
    assert svc.refused.last == ("tick 49 refused: LShLat: needs 270 rad/s, above 1.5 x its "
                                "8 rad/s limit (and 27 other joints)")
    # Reported in the health report's `degraded` (a report falls due every second: on a
    # loaded machine one may have come during the run).
    reports = [wire.decode_service_status(p).degraded for k, p in session.puts
               if k == keys.status(ROBOT, "sim")] + [svc.refused.report(1.0)]
    assert all(r is not None and r.startswith(f"{keys.JOINTS.key(ROBOT)}: refused ")
               for r in reports), reports
    assert reports[-1].endswith("(99 since start); the last: " + svc.refused.last), reports
