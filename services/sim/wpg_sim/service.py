"""``python -m wpg_sim serve``: the simulated robot as a service of the pipeline.

The robot stand-in of docs/design.md §6, on the keys a real robot's driver would use:

- it takes the whole-body IK's joints of every tick (``wpg/{robot}/wbik/joints``), servos
  the MuJoCo model to them for one tick period by the rule of ``python -m wpg_sim play``
  (:class:`wpg_sim.playback.JointFollower`: the first tick's joints also place the robot),
  and publishes the measured state (``wpg/{robot}/sim/state``,
  :class:`hybrid_wpg.wire.SimState`) stamped with that tick;
- with ``--ticks issue`` it is the pipeline's external clock (the tick scheduler, in the
  process of the footstep stage, runs with ``--clock external``, which ``wpg up --sim``
  passes): it publishes tick k + 1 on ``wpg/{robot}/clock/tick`` once the physics of tick k
  is done — lockstep, as fast as the physics allows or, with
  ``--realtime``, not faster than the wall clock; with ``--ticks follow`` another driver
  issues the ticks and waits for the state of each (``wpg up --walk --sim``, which plays a
  scenario's commands between the ticks);
- it announces itself with the liveliness token ``wpg/{robot}/alive/sim`` once it is ready,
  and reports its health about once per second on ``wpg/{robot}/sim/status``
  (:class:`hybrid_wpg.wire.ServiceStatus`, shown by ``wpg status``): physics rate, last tick,
  lost and repeated joint messages, late ticks (real time), tick → measured-state latency, and
  as ``degraded`` a fall or joints that stopped coming;
- it does not resume: a physics state cannot be rebuilt from references, so if the generator
  is mid-walk when it starts (the last gait state in the router's cache is not Idle) it says
  so and exits with status 3;
- with ``--record DIR`` it writes the measured state as ``DIR/sim.csv``, row for row the file
  ``python -m wpg_sim play`` writes for the same joints.
"""

from __future__ import annotations

import csv
import logging
import math
import queue
import signal
import threading
import time
from pathlib import Path
from typing import Optional

import numpy as np
import zenoh

from hybrid_wpg import keys, wire
from hybrid_wpg.client import session_config

from .physics import MeasuredState, Simulator
from .playback import SIM_CSV_HEADER, JointFollower, row

log = logging.getLogger("wpg_sim.service")

#: Exit status when refusing to resume a walk.
EXIT_REFUSED = 3
#: How long to wait for a tick's joints before publishing the tick again [s] (a restarted
#: pipeline service may have missed it; the generator takes every tick once).
RESEND_S = 0.5
#: How long to wait for an answer of the router's last-value cache [s].
QUERY_S = 0.5
#: Joint states queued at most between two physics ticks (the excess is dropped and counted).
QUEUE_LEN = 64
#: Period of the health reports [s].
STATUS_S = 1.0


class Health:
    """The counters of the health report (:class:`hybrid_wpg.wire.ServiceStatus`)."""

    def __init__(self) -> None:
        self.last_tick: Optional[int] = None
        self.lost = self.duplicated = self.reordered = self.late = 0
        self.window_states = 0
        self.latencies_us: list[float] = []
        self.window_start = time.monotonic()
        self.fall: Optional[str] = None

    def joints(self, tick: int) -> bool:
        """Count the joints of ``tick``; whether they are new (not a copy or a late one)."""
        if self.last_tick is not None:
            if tick == self.last_tick:
                self.duplicated += 1
                return False
            if tick < self.last_tick:
                self.reordered += 1
                return False
            self.lost += tick - self.last_tick - 1
        self.last_tick = tick
        return True

    def state(self, origin_ns: int) -> None:
        """Count a published measured state of a tick issued at ``origin_ns``."""
        self.window_states += 1
        if origin_ns:
            self.latencies_us.append((time.time_ns() - origin_ns) / 1e3)

    def report(self, robot: str, dt: float, degraded: Optional[str]) -> wire.ServiceStatus:
        """The report of the window since the last one (which restarts)."""
        now = time.monotonic()
        lat = np.array(self.latencies_us) if self.latencies_us else None
        status = wire.ServiceStatus(
            header=wire.Header(robot=robot, tick=self.last_tick or 0,
                               t=(self.last_tick or 0) * dt, origin_ns=time.time_ns()),
            service="sim", rate_hz=self.window_states / max(now - self.window_start, 1e-9),
            last_tick=self.last_tick or 0, lost=self.lost, duplicated=self.duplicated,
            reordered=self.reordered, late=self.late,
            latency_p50_us=float(np.percentile(lat, 50)) if lat is not None else math.nan,
            latency_p99_us=float(np.percentile(lat, 99)) if lat is not None else math.nan,
            degraded=degraded)
        self.window_states, self.latencies_us, self.window_start = 0, [], now
        return status


def _pose(position: np.ndarray, orientation: np.ndarray) -> wire.Pose:
    return wire.Pose(position=tuple(float(v) for v in position),
                     orientation=tuple(float(v) for v in orientation))


def _xy(v: np.ndarray) -> Optional[tuple[float, float]]:
    return (float(v[0]), float(v[1])) if np.all(np.isfinite(v)) else None


def sim_state(header: wire.Header, s: MeasuredState) -> wire.SimState:
    """The wire message of a measured state."""
    feet = tuple(
        wire.FootContact(sole=_pose(f.position, f.orientation),
                         force=tuple(float(v) for v in f.force),
                         torque=tuple(float(v) for v in f.torque), cop=_xy(f.cop))
        for f in (s.left, s.right))
    twist = np.concatenate([s.base_linear_velocity, s.base_angular_velocity])
    return wire.SimState(
        header=header, base=_pose(s.base_position, s.base_orientation),
        base_twist=tuple(float(v) for v in twist), q=tuple(float(v) for v in s.q),
        q_vel=tuple(float(v) for v in s.qd), torque=tuple(float(v) for v in s.tau),
        com=tuple(float(v) for v in s.com), com_vel=tuple(float(v) for v in s.com_velocity),
        feet=feet, cop=_xy(s.cop), fall=s.fall_reason if s.fallen else None)


class WalkInProgress(Exception):
    """The generator is mid-walk: a physics state cannot be resumed."""


class SimService:
    """The simulator wired to the pipeline's keys."""

    def __init__(self, sim: Simulator, session: zenoh.Session, robot: str, issue: bool,
                 realtime: bool) -> None:
        self.sim = sim
        self.session = session
        self.robot = robot
        self.issue = issue
        self.realtime = realtime
        self.stop = threading.Event()
        self.inbox: "queue.Queue[wire.JointState]" = queue.Queue(maxsize=QUEUE_LEN)
        self.dropped = 0

    # -- what the pipeline knows ---------------------------------------------------------------

    def _last_value(self, topic: keys.Topic, decode):
        found = None
        for reply in self.session.get(topic.key(self.robot), timeout=QUERY_S):
            if reply.ok is not None:
                try:
                    found = decode(reply.ok.payload.to_bytes())
                except wire.WireError as e:
                    log.warning("ignoring an undecodable last value of %s: %s",
                                topic.key(self.robot), e)
        return found

    def first_tick(self) -> int:
        """The tick to issue first, after the generator's last one; raises
        :class:`WalkInProgress` if the generator is mid-walk."""
        last = self._last_value(keys.GAIT_STATE, wire.decode_gait_state)
        if last is None:
            return 0
        if last.sagittal.state is not wire.WalkState.Idle:
            raise WalkInProgress(
                f"the generator is mid-walk ({last.sagittal.state.name} at tick "
                f"{last.header.tick}, step {last.sagittal.step}): the simulated robot's physical "
                "state cannot be rebuilt from references, so it does not resume; stop the walk "
                "and start it again")
        return last.header.tick + 1

    def robot_info(self, timeout_s: float = 30.0) -> wire.RobotInfo:
        """The IK's joint names and tick period (it answers on its info key)."""
        deadline = time.monotonic() + timeout_s
        while not self.stop.is_set() and time.monotonic() < deadline:
            info = self._last_value(keys.ROBOT_INFO, wire.decode_robot_info)
            if info is not None:
                return info
        raise RuntimeError(f"no answer on {keys.ROBOT_INFO.key(self.robot)}: is wbik up?")

    # -- per tick ------------------------------------------------------------------------------

    def on_joints(self, sample: zenoh.Sample) -> None:
        try:
            j = wire.decode_joint_state(sample.payload.to_bytes())
        except wire.WireError as e:
            log.warning("skipping undecodable joints: %s", e)
            return
        if j.header.robot != self.robot:
            return
        try:
            self.inbox.put_nowait(j)
        except queue.Full:
            self.dropped += 1

    def run(self, record: Optional[Path]) -> int:
        r = self.robot
        state_pub = self.session.declare_publisher(
            keys.SIM_STATE.key(r), encoding=zenoh.Encoding(wire.encoding(wire.SimState)),
            congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        tick_pub = self.session.declare_publisher(
            keys.CLOCK.key(r), encoding=zenoh.Encoding(wire.encoding(wire.Tick)),
            congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        status_pub = self.session.declare_publisher(
            keys.status(r, "sim"), encoding=zenoh.Encoding(wire.encoding(wire.ServiceStatus)))
        sub = self.session.declare_subscriber(keys.JOINTS.key(r), self.on_joints)
        try:
            next_tick = self.first_tick()
        except WalkInProgress as e:
            log.error("refusing to start: %s", e)
            sub.undeclare()
            return EXIT_REFUSED
        info = self.robot_info()
        dt = float(info.dt)
        names = list(info.joint_names)
        if sorted(names) != sorted(self.sim.joint_names):
            raise RuntimeError(f"the IK's joints {names} are not the simulator's")
        order = np.array([names.index(n) for n in self.sim.joint_names])
        follower = JointFollower(self.sim, dt)
        # Ready: announce it (the launcher and the scenario driver wait for this token).
        token = self.session.liveliness().declare_token(keys.alive(r, "sim"))
        out = writer = None
        if record is not None:
            record.mkdir(parents=True, exist_ok=True)
            out = open(record / "sim.csv", "w", newline="", encoding="utf-8")
            writer = csv.writer(out, lineterminator="\n")
            writer.writerow(SIM_CSV_HEADER)
        log.info("%s: %s the ticks from tick %d (%.0f Hz%s)", r,
                 "issuing" if self.issue else "following", next_tick, 1.0 / dt,
                 ", real time" if self.realtime else "")

        def tick(k: int) -> None:
            header = wire.Header(robot=r, tick=k, t=k * dt, origin_ns=time.time_ns())
            tick_pub.put(wire.encode_tick(wire.Tick(header=header)))

        first_tick, wall0 = next_tick, time.monotonic()
        health = Health()
        last_joints = reported = time.monotonic()

        def report() -> None:
            nonlocal reported
            silent = time.monotonic() - last_joints
            degraded = (f"fallen: {health.fall}" if health.fall is not None else
                        f"no joints for {silent:.1f} s (is the pipeline up?)"
                        if self.issue and silent > 2 * STATUS_S else None)
            status_pub.put(wire.encode_service_status(health.report(r, dt, degraded)))
            reported = time.monotonic()

        if self.issue:
            tick(next_tick)
        sent = time.monotonic()
        try:
            while not self.stop.is_set():
                if time.monotonic() - reported >= STATUS_S:
                    report()
                try:
                    j = self.inbox.get(timeout=0.05)
                except queue.Empty:
                    if self.issue and time.monotonic() - sent > RESEND_S:
                        tick(next_tick)
                        sent = time.monotonic()
                    continue
                if not health.joints(j.header.tick) or (
                        self.issue and j.header.tick != next_tick):
                    continue  # a copy, or not the tick this clock waits for
                last_joints = time.monotonic()
                q = np.asarray(j.q, dtype=float)[order]
                s, err = follower.tick([*j.base.position, *j.base.orientation], q)
                header = wire.Header(robot=r, tick=j.header.tick, t=j.header.t,
                                     origin_ns=j.header.origin_ns)
                state_pub.put(wire.encode_sim_state(sim_state(header, s)))
                health.state(j.header.origin_ns)
                if writer is not None:
                    writer.writerow(row(j.header.tick, s, float(err.max())))
                if s.fallen and health.fall is None:
                    health.fall = s.fall_reason
                    log.error("FELL at tick %d (t = %.2f s): %s", j.header.tick, j.header.t,
                              s.fall_reason)
                    report()
                if self.issue:
                    next_tick = j.header.tick + 1
                    if self.realtime:
                        deadline = wall0 + (next_tick - first_tick) * dt
                        if time.monotonic() > deadline + dt:
                            health.late += 1
                        self.stop.wait(max(0.0, deadline - time.monotonic()))
                    tick(next_tick)
                    sent = time.monotonic()
        finally:
            if out is not None:
                out.close()
            token.undeclare()
            sub.undeclare()
            if self.dropped:
                log.warning("dropped %d joint states (queue of %d full)", self.dropped,
                            QUEUE_LEN)
        return 0


def serve(sim: Simulator, robot: str, connect: list[str], mode: Optional[str],
          zenoh_config: Optional[Path], issue: bool, realtime: bool,
          record: Optional[Path], user: Optional[str] = None) -> int:
    """Run the service until SIGINT or SIGTERM, authenticated as ``user``; returns the exit
    status."""
    logging.basicConfig(level=logging.INFO, format="[sim] %(message)s")
    session = zenoh.open(session_config(connect=connect or None, mode=mode,
                                        config_file=zenoh_config, user=user))
    service = SimService(sim, session, robot, issue, realtime)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: service.stop.set())
    try:
        return service.run(record)
    finally:
        session.close()
