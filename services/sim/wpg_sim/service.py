"""``python -m wpg_sim serve``: the simulated robot as a service of the pipeline.

The robot stand-in of docs/design.md §6, on the keys a real robot's driver would use:

- it takes the whole-body IK's joints of every tick (``wpg/{robot}/wbik/joints``), servos
  the MuJoCo model to them for one tick period by the rule of ``python -m wpg_sim play``
  (:class:`wpg_sim.playback.JointFollower`: the first tick's joints also place the robot),
  and publishes the measured state (``wpg/{robot}/sim/state``,
  :class:`hybrid_wpg.wire.SimState`) stamped with that tick;
- it is the authority on the ticks it takes: with ``--ticks issue`` only the joints of the
  tick it issued and waits for, with ``--ticks follow`` only those of a tick up to the newest
  it has seen issued on the clock key; joints of any other tick are refused before they are
  queued, so a forged tick far ahead never becomes its last tick (which would make every
  real tick after it look late and stop the clock for good). Copies and late joints of a
  tick already taken are counted as such. With ``follow``, joints handled before their tick
  (they come after it, the IK computes them from it, but the two subscribers' callbacks run
  in threads of their own) are held for it, up to :data:`AHEAD_MAX` ticks ahead of the
  newest seen;
- it guards the robot (:class:`wpg_sim.guard.JointGuard`): a target beyond a joint's
  position limits, or asking more than its velocity or acceleration bound, is refused and
  not followed; the tick stays open, so the IK's own target of the same tick, coming after a
  forged one, is still taken, and meanwhile the simulated robot holds its posture (its
  physics waits for the tick, as when joints stop coming);
- every refusal is counted and logged, the first at once and then at most one line a second
  with the count held back, and reported as ``degraded`` in the health report of the second
  it happened in;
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
  as ``degraded`` a fall, joints that stopped coming or refused input;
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

from .guard import JointGuard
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
#: With ``--ticks follow``: how far ahead of the newest tick seen issued joints are held for
#: their tick rather than refused [ticks] (:meth:`SimService.hold`).
AHEAD_MAX = 64
#: Period of the health reports [s].
STATUS_S = 1.0
#: Repeating log lines (refused input) are held to one per this period [s], as on the Rust
#: side (``wpg_node::LOG_PERIOD``).
LOG_PERIOD_S = 1.0


class Refusals:
    """The input refused on one key (joint states: undecodable, of a tick this clock did not
    issue, a target beyond the guard's limits), thread-safe: counted for the health report,
    logged like the Rust services' bad input (``wpg_node::BadInput``): the first at once,
    then at most one line per :data:`LOG_PERIOD_S` with how many came and the last
    reason."""

    def __init__(self, key: str) -> None:
        self.key = key
        self.total = 0  # since start-up
        self.window = 0  # since the last health report
        self.last: Optional[str] = None  # the last reason
        self._held = 0  # refusals not logged since the last line
        self._logged: Optional[float] = None  # when the last line was logged [s, monotonic]
        self._lock = threading.Lock()

    def refuse(self, reason: str) -> None:
        with self._lock:
            self.total += 1
            self.window += 1
            self.last = reason
            now = time.monotonic()
            if self._logged is not None and now - self._logged < LOG_PERIOD_S:
                self._held += 1
                return
            held, self._held, self._logged = self._held, 0, now
        if held:
            log.warning("%s: %d bad inputs refused since the last report; the last: %s",
                        self.key, held + 1, reason)
        else:
            log.warning("%s: %s", self.key, reason)

    def report(self, period_s: float) -> Optional[str]:
        """Why the service is degraded by refusals in the window just ended (which
        restarts), or None; ``period_s`` [s] is the window's length."""
        with self._lock:
            n, self.window = self.window, 0
            if not n:
                return None
            return (f"{self.key}: refused {n} in the last {period_s:.1f} s ({self.total} "
                    f"since start); the last: {self.last}")


class Health:
    """The counters of the health report (:class:`hybrid_wpg.wire.ServiceStatus`)."""

    def __init__(self) -> None:
        self.last_tick: Optional[int] = None
        self.lost = self.duplicated = self.reordered = self.late = 0
        self.window_states = 0
        self.latencies_us: list[float] = []
        self.window_start = time.monotonic()
        self.fall: Optional[str] = None
        self._lock = threading.Lock()

    def stale(self, tick: int) -> None:
        """Count joints of a tick already taken (a copy) or older (late); thread-safe."""
        with self._lock:
            if tick == self.last_tick:
                self.duplicated += 1
            else:
                self.reordered += 1

    def take(self, tick: int) -> None:
        """Count the joints of ``tick``, taken: the ticks skipped since the last are lost."""
        if self.last_tick is not None:
            self.lost += tick - self.last_tick - 1
        self.last_tick = tick

    def state(self, origin_ns: int) -> None:
        """Count a published measured state of a tick issued at ``origin_ns``."""
        self.window_states += 1
        if origin_ns:
            self.latencies_us.append((time.time_ns() - origin_ns) / 1e3)

    def window_s(self) -> float:
        """The length of the report window so far [s]."""
        return time.monotonic() - self.window_start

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
        self.health = Health()
        self.refused = Refusals(keys.JOINTS.key(robot))
        self.bad_ticks = Refusals(keys.CLOCK.key(robot))
        #: With ``issue``: the tick issued and waited for (None before the first).
        self.next_tick: Optional[int] = None
        #: Without: the newest tick seen issued on the clock key (None before the first).
        self.issued: Optional[int] = None
        #: Without: joints come before their tick was seen on the clock key, held for it
        #: (at most :data:`QUEUE_LEN`; guarded by ``_follow_lock``).
        self.early: list[wire.JointState] = []
        self._follow_lock = threading.Lock()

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

    def not_issued(self, tick: int) -> Optional[str]:
        """Why joints of ``tick`` are refused by the clock's authority, or None: with
        ``issue`` only the tick this clock issued and waits for (or an older one, a copy
        counted as such), else only ticks up to the newest seen issued on the clock key. A
        tick ahead would become the last tick and make every real one after it look late."""
        if self.issue:
            if self.next_tick is None or tick > self.next_tick:
                return (f"not the tick this clock issued and waits for "
                        f"({self.next_tick if self.next_tick is not None else 'none yet'})")
        elif self.issued is None or tick > self.issued:
            return (f"ahead of the newest tick issued on {keys.CLOCK.key(self.robot)} "
                    f"({self.issued if self.issued is not None else 'none yet'})")
        return None

    def hold(self, j: wire.JointState) -> bool:
        """With ``follow``: whether the joints ``j``, of a tick not seen issued yet, are held
        for it (:meth:`on_tick` queues or refuses them). The ticks and the joints come through
        two subscribers, whose callbacks run in threads of their own, so the joints of tick k
        may be handled before tick k is, though they came after it; they are held if their
        tick is at most :data:`AHEAD_MAX` ticks after the newest seen (any before the first),
        while fewer than :data:`QUEUE_LEN` are held."""
        with self._follow_lock:
            tick = j.header.tick
            if self.issued is not None and tick <= self.issued:
                return False  # its tick came meanwhile: admitted as any other
            if (self.issued is None or tick <= self.issued + AHEAD_MAX) and \
                    len(self.early) < QUEUE_LEN:
                self.early.append(j)
                return True
        return False

    def stale(self, tick: int) -> bool:
        """Whether joints of ``tick`` come after the tick's were taken (a copy, or late)."""
        last = self.health.last_tick
        return (last is not None and tick <= last) or (
            self.issue and self.next_tick is not None and tick < self.next_tick)

    def on_joints(self, sample: zenoh.Sample) -> None:
        try:
            j = wire.decode_joint_state(sample.payload.to_bytes())
        except wire.WireError as e:
            self.refused.refuse(f"undecodable: {e}")
            return
        self.admit(j)

    def admit(self, j: wire.JointState) -> None:
        """Queue the joints ``j`` for the physics if their tick is the clock's
        (:meth:`not_issued`) and not taken yet; refuse or count them otherwise."""
        if j.header.robot != self.robot:
            self.refused.refuse(f"tick {j.header.tick} refused: for robot "
                                f"{j.header.robot[:64]!r}, not {self.robot!r}")
            return
        why = self.not_issued(j.header.tick)
        if why is not None and not self.issue and self.hold(j):
            return
        if why is not None and self.not_issued(j.header.tick) is not None:
            self.refused.refuse(f"tick {j.header.tick} refused: {why}")
            return
        if self.stale(j.header.tick):
            self.health.stale(j.header.tick)
            return
        try:
            self.inbox.put_nowait(j)
        except queue.Full:
            self.dropped += 1

    def on_tick(self, sample: zenoh.Sample) -> None:
        """A tick another driver issued (``--ticks follow``)."""
        try:
            t = wire.decode_tick(sample.payload.to_bytes())
        except wire.WireError as e:
            self.bad_ticks.refuse(f"undecodable: {e}")
            return
        if t.header.robot != self.robot:
            return
        with self._follow_lock:
            self.issued = max(t.header.tick, self.issued or 0)
            due = [j for j in self.early if j.header.tick <= self.issued]
            ahead = [j for j in self.early if j.header.tick > self.issued + AHEAD_MAX]
            self.early = [j for j in self.early
                          if self.issued < j.header.tick <= self.issued + AHEAD_MAX]
        for j in sorted(due, key=lambda j: j.header.tick):
            self.admit(j)
        for j in ahead:
            self.refused.refuse(f"tick {j.header.tick} refused: "
                                f"{self.not_issued(j.header.tick)}")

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
        subs = [self.session.declare_subscriber(keys.JOINTS.key(r), self.on_joints)]
        if not self.issue:
            subs.append(self.session.declare_subscriber(keys.CLOCK.key(r), self.on_tick))
        try:
            first_tick = self.first_tick()
        except WalkInProgress as e:
            log.error("refusing to start: %s", e)
            for sub in subs:
                sub.undeclare()
            return EXIT_REFUSED
        info = self.robot_info()
        dt = float(info.dt)
        names = list(info.joint_names)
        if sorted(names) != sorted(self.sim.joint_names):
            raise RuntimeError(f"the IK's joints {names} are not the simulator's")
        order = np.array([names.index(n) for n in self.sim.joint_names])
        follower = JointFollower(self.sim, dt)
        guard = JointGuard(self.sim.joint_names, self.sim.cfg.robot.limits, self.sim.servoed,
                           dt)
        # Ready: announce it (the launcher and the scenario driver wait for this token).
        token = self.session.liveliness().declare_token(keys.alive(r, "sim"))
        out = writer = None
        if record is not None:
            record.mkdir(parents=True, exist_ok=True)
            out = open(record / "sim.csv", "w", newline="", encoding="utf-8")
            writer = csv.writer(out, lineterminator="\n")
            writer.writerow(SIM_CSV_HEADER)
        log.info("%s: %s the ticks from tick %d (%.0f Hz%s)", r,
                 "issuing" if self.issue else "following", first_tick, 1.0 / dt,
                 ", real time" if self.realtime else "")

        def tick(k: int) -> None:
            self.next_tick = k
            header = wire.Header(robot=r, tick=k, t=k * dt, origin_ns=time.time_ns())
            tick_pub.put(wire.encode_tick(wire.Tick(header=header)))

        wall0 = time.monotonic()
        health = self.health
        last_joints = reported = time.monotonic()

        def report() -> None:
            nonlocal reported
            silent = time.monotonic() - last_joints
            window = health.window_s()
            reasons = [f"fallen: {health.fall}" if health.fall is not None else
                       f"no joints for {silent:.1f} s (is the pipeline up?)"
                       if self.issue and silent > 2 * STATUS_S else None,
                       self.refused.report(window), self.bad_ticks.report(window)]
            degraded = "; ".join(x for x in reasons if x is not None) or None
            status_pub.put(wire.encode_service_status(health.report(r, dt, degraded)))
            reported = time.monotonic()

        if self.issue:
            tick(first_tick)
        sent = time.monotonic()
        try:
            while not self.stop.is_set():
                if time.monotonic() - reported >= STATUS_S:
                    report()
                try:
                    j = self.inbox.get(timeout=0.05)
                except queue.Empty:
                    if self.issue and time.monotonic() - sent > RESEND_S:
                        tick(self.next_tick)
                        sent = time.monotonic()
                    continue
                k = j.header.tick
                if self.stale(k):  # a second copy queued before the first was taken
                    health.stale(k)
                    continue
                if len(j.q) != len(order):
                    self.refused.refuse(f"tick {k} refused: {len(j.q)} joints, not the IK's "
                                        f"{len(order)}")
                    continue
                q = np.asarray(j.q, dtype=float)[order]
                why = guard.check(k, q)
                if why is None:
                    try:
                        s, err = follower.tick([*j.base.position, *j.base.orientation], q)
                    except ValueError as e:  # the first tick's base pose: not a placement
                        why = str(e)
                if why is not None:
                    # Not followed; the tick stays open to an admissible target.
                    self.refused.refuse(f"tick {k} refused: {why}")
                    continue
                guard.take(k, q)
                health.take(k)
                last_joints = time.monotonic()
                header = wire.Header(robot=r, tick=k, t=j.header.t,
                                     origin_ns=j.header.origin_ns)
                state_pub.put(wire.encode_sim_state(sim_state(header, s)))
                health.state(j.header.origin_ns)
                if writer is not None:
                    writer.writerow(row(k, s, float(err.max())))
                if s.fallen and health.fall is None:
                    health.fall = s.fall_reason
                    log.error("FELL at tick %d (t = %.2f s): %s", k, j.header.t,
                              s.fall_reason)
                    report()
                if self.issue:
                    if self.realtime:
                        deadline = wall0 + (k + 1 - first_tick) * dt
                        if time.monotonic() > deadline + dt:
                            health.late += 1
                        self.stop.wait(max(0.0, deadline - time.monotonic()))
                    tick(k + 1)
                    sent = time.monotonic()
        finally:
            if out is not None:
                out.close()
            token.undeclare()
            for sub in subs:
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
