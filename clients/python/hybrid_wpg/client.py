"""A thin client of a running hybrid-wpg pipeline over Zenoh: watch a robot's streams, send it
gait commands and wait for their acknowledgements, query its description, drive it on an
external clock.

The session is opened with the same options as the Rust services (``wpg_node::NodeArgs``):
a client of the launcher's router at ``tcp/127.0.0.1:7447`` unless told otherwise, multicast
scouting off, the 2 s link lease (these three whatever a config file says), authenticated as
the operator from the credentials ``wpg up`` writes (:mod:`.auth`).
"""

from __future__ import annotations

import json
import logging
import math
import queue
import secrets
import threading
import time
from pathlib import Path
from typing import (
    Any, Callable, Dict, Generic, Iterator, Optional, Sequence, Set, Tuple, Type, Union,
)

import zenoh

from . import auth, keys
from .wire import (
    Accepted,
    CartesianRef,
    Clamped,
    Command,
    CommandAck,
    CommandKind,
    FeetDistance,
    GaitState,
    Header,
    JointState,
    LateralInput,
    M,
    Refused,
    RobotInfo,
    ServiceStatus,
    SimState,
    Snapshot,
    Start,
    Steer,
    Stop,
    Stride,
    Tick,
    WireError,
    decode,
    encode_command,
    encode_tick,
    encoding,
)

log = logging.getLogger("hybrid_wpg")

#: Default router endpoint of ``wpg up``.
DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
#: The link lease every session announces [ms], as ``wpg_node::LINK_LEASE_MS``.
LINK_LEASE_MS = 2000
#: How often a holder of the walk puts its heartbeat [ms], as ``wpg_node::LEASE_BEAT_MS``.
LEASE_BEAT_MS = 100
#: The settings safety relies on, forced whatever a config file says (as
#: ``wpg_node::NodeArgs::config``): key → (JSON value, why).
FORCED: Dict[str, Tuple[str, str]] = {
    "mode": (json.dumps("client"), "every session is a client of the router"),
    "scouting/multicast/enabled": ("false", "sessions meet only through the router"),
    "transport/link/tx/lease": (
        json.dumps(LINK_LEASE_MS), "a lost session and its lease on the walk go within the link lease"
    ),
}
#: How long to wait for a command's acknowledgement by default [s]: long enough for the
#: launcher to restart a crashed footstep service, which then takes the re-sent command.
ACK_TIMEOUT_S = 8.0
#: :meth:`Client.request` sends an unacknowledged command again (same id) this often [s].
RESEND_PERIOD_S = 0.25
#: How long a publication waits for its first subscriber (e.g. the footstep service) [s].
MATCH_TIMEOUT_S = 2.0

#: The streams of one robot: name → (key of the robot, message type).
STREAMS: Dict[str, Tuple[Callable[[str], str], type]] = {
    "tick": (keys.CLOCK.key, Tick),
    "command": (keys.COMMAND.key, Command),
    "ack": (keys.ACK.key, CommandAck),
    "gait_state": (keys.GAIT_STATE.key, GaitState),
    "preview": (keys.PREVIEW.key, LateralInput),
    "reference": (keys.REFERENCE.key, CartesianRef),
    "joints": (keys.JOINTS.key, JointState),
    "snapshot": (keys.SNAPSHOT.key, Snapshot),
    "sim_state": (keys.SIM_STATE.key, SimState),
    "status": (keys.status_all, ServiceStatus),
}


class ClientError(Exception):
    """Something the pipeline did not do: no robot, no subscriber, no answer."""


class AckTimeoutError(ClientError, TimeoutError):
    """No acknowledgement of a command arrived in time."""


class StreamTimeoutError(ClientError, TimeoutError):
    """No message arrived on a stream in time."""


def session_config(
    connect: Optional[Sequence[str]] = None,
    mode: Optional[str] = None,
    config_file: Optional[Union[str, Path]] = None,
    listen: Sequence[str] = (),
    user: Optional[str] = None,
) -> zenoh.Config:
    """The session configuration ``wpg_node::NodeArgs::config`` builds from the same options:
    the config file (or zenoh's defaults), then the settings of :data:`FORCED` (client mode,
    multicast scouting off, the link lease; a config file's other values are logged as
    overridden); ``connect`` (default :data:`DEFAULT_ROUTER` when there is no config file);
    ``listen``; authenticated as ``user`` (its password from :func:`.auth.password`) unless
    ``user`` is ``None`` (a router without authentication). ``mode`` may only be ``None`` or
    ``"client"``: a session in another mode would bypass the router's access control."""
    if mode not in (None, "client"):
        raise ValueError(f"mode {mode!r}: every session is a client of the router (mode \"client\")")
    config = zenoh.Config.from_file(config_file) if config_file is not None else zenoh.Config()
    if config_file is not None:
        default = zenoh.Config()
        for key, (value, why) in FORCED.items():
            theirs = json.loads(config.get_json(key))
            if theirs != json.loads(value) and theirs != json.loads(default.get_json(key)):
                log.warning("zenoh config %s: %s = %s overridden: %s (%s)", config_file, key,
                            json.dumps(theirs), value, why)
    for key, (value, _) in FORCED.items():
        config.insert_json5(key, value)
    endpoints = list(connect) if connect is not None else []
    if not endpoints and config_file is None:
        endpoints = [DEFAULT_ROUTER]
    if endpoints:
        config.insert_json5("connect/endpoints", json.dumps(endpoints))
    if listen:
        config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if any(e.startswith("tls/") for e in [*endpoints, *listen]):
        # TLS with mutual authentication by the local CA, as wpg_node::auth::tls.
        ca, cert, key = auth.tls_files()
        config.insert_json5("transport/link/tls", json.dumps({
            "root_ca_certificate": str(ca), "connect_certificate": str(cert),
            "connect_private_key": str(key), "enable_mtls": True,
        }))
    if user is not None:
        secret = auth.password(user)
        sid = auth.session_id(user, secret)
        if sid is not None:
            config.insert_json5("id", json.dumps(sid))
        config.insert_json5("transport/auth/usrpwd", json.dumps({"user": user, "password": secret}))
    return config


def _decoding(message_type: Type[M], callback: Callable[[M], Any]) -> Callable[[zenoh.Sample], None]:
    """A sample callback that decodes ``message_type`` and hands it to ``callback``; bytes that
    do not decode are logged and skipped, as the Rust services do."""

    def on_sample(sample: zenoh.Sample) -> None:
        try:
            msg = decode(sample.payload.to_bytes(), message_type)
        except WireError as e:
            log.warning("skipping a sample on %s: %s", sample.key_expr, e)
            return
        try:
            callback(msg)
        except Exception:  # a user callback must not silently stop the stream
            log.exception("callback on %s failed", sample.key_expr)

    return on_sample


class Subscription:
    """A callback subscription to one stream; :meth:`close` ends it."""

    def __init__(self, subscriber: zenoh.Subscriber[None]) -> None:
        self._subscriber = subscriber

    def close(self) -> None:
        """Stop receiving."""
        self._subscriber.undeclare()


class Stream(Generic[M]):
    """The messages of one stream as an iterator; every message received since the stream was
    opened is kept in arrival order. :meth:`close` (or leaving a ``with`` block) ends it."""

    def __init__(self, session: zenoh.Session, key: str, message_type: Type[M],
                 timeout: Optional[float]) -> None:
        self._queue: queue.SimpleQueue[M] = queue.SimpleQueue()
        self._timeout = timeout
        self._key = key
        self._subscriber = session.declare_subscriber(key, _decoding(message_type, self._queue.put))

    def __iter__(self) -> Iterator[M]:
        return self

    def __next__(self) -> M:
        return self.next(self._timeout)

    def next(self, timeout: Optional[float]) -> M:
        """The next message, waiting at most ``timeout`` [s] (``None``: for ever); raises
        :class:`StreamTimeoutError`."""
        try:
            return self._queue.get(timeout=timeout)
        except queue.Empty:
            raise StreamTimeoutError(f"no message on {self._key} within {timeout} s") from None

    def close(self) -> None:
        """Stop receiving."""
        self._subscriber.undeclare()

    def __enter__(self) -> Stream[M]:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def describe_ack(ack: CommandAck) -> str:
    """One line describing an acknowledgement, as ``wpg teleop`` prints it."""
    kind = ack.requested
    if kind is None:
        what = "malformed command"
    elif isinstance(kind, Steer):
        what = f"steer {math.degrees(kind.phi):+.1f}°"
    elif isinstance(kind, Stride):
        what = f"stride {kind.stride:.3f} m"
    elif isinstance(kind, FeetDistance):
        what = f"feet distance {kind.distance:.3f} m"
    else:
        what = type(kind).__name__.lower()
    o = ack.outcome
    if isinstance(o, Accepted):
        outcome = f"accepted ({o.note})"
    elif isinstance(o, Clamped):
        outcome = f"clamped to {o.applied:.4f}: {o.reason}"
    elif isinstance(o, Refused):
        outcome = f"REFUSED: {o.reason}"
    else:
        raise TypeError(f"{o!r} is not an AckOutcome variant")
    at = f", from step {ack.effective_step}" if ack.effective_step > 0 else ""
    return f"tick {ack.header.tick}: {what} {outcome}{at}"


class Client:
    """A Zenoh session on a hybrid-wpg network, talking to one robot.

    ``robot``: the robot to talk to; ``None`` picks the only robot whose footstep service is
    alive. ``connect``: endpoints to connect to (default :data:`DEFAULT_ROUTER` unless
    ``config_file`` is given). ``mode``: ``None`` or ``"client"``, the only mode (see
    :func:`session_config`). ``config_file``: a zenoh JSON5 config that the other options
    override, and so do client mode, multicast scouting off and the 2 s link lease.
    ``listen``: endpoints to listen on. ``user``: who to authenticate as: ``"operator"`` (may
    command), ``"observer"`` (read-only: its commands are dropped by the router), or ``None``
    for a router without authentication.

    The first command makes the client hold the walk (the deadman's lease, with a heartbeat
    every :data:`LEASE_BEAT_MS` from a thread of its own) until it closes: with ``wpg up``'s
    default ``[safety] deadman = "stop"``, the walk stops with its normal stopping steps when
    the last holder closes, exits, loses the network or stops beating (frozen) for longer than
    the footstep service's ``deadman_timeout_ms`` (300 ms by default).
    """

    def __init__(
        self,
        robot: Optional[str] = None,
        connect: Optional[Sequence[str]] = None,
        mode: Optional[str] = None,
        config_file: Optional[Union[str, Path]] = None,
        listen: Sequence[str] = (),
        user: Optional[str] = auth.OPERATOR,
    ) -> None:
        self.session = zenoh.open(session_config(connect, mode, config_file, listen, user))
        try:
            self.robot = keys.check_robot(robot) if robot is not None else self._only_robot()
            # Ids of the commands sent and not yet acknowledged; acknowledgements received.
            self._pending: Set[int] = set()
            self._acks: Dict[int, CommandAck] = {}
            self._acks_changed = threading.Condition()
            self._ack_subscriber = self.session.declare_subscriber(
                keys.ACK.key(self.robot), _decoding(CommandAck, self._on_ack)
            )
            self._command_pub = self._publisher(keys.COMMAND.key(self.robot), Command)
            self._tick_pub: Optional[zenoh.Publisher] = None
            self._lease: Optional[zenoh.LivelinessToken] = None
            # Set to stop the heartbeat thread of the lease.
            self._unhold = threading.Event()
            self._beat: Optional[threading.Thread] = None
            self._info: Optional[RobotInfo] = None
        except BaseException:
            self.session.close()
            raise

    def close(self) -> None:
        """Close the session (every subscription and stream with it, and the hold on the
        walk)."""
        self._unhold.set()
        if self._beat is not None:
            self._beat.join()
        self.session.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # -- who is there -------------------------------------------------------------------------

    def _tokens(self, key: str, window: float) -> Set[str]:
        """Keys of the liveliness tokens matching ``key``, gathered for ``window`` [s].

        A liveliness subscriber with history rather than a liveliness ``get``: right after
        ``zenoh.open`` a ``get`` ends at once with no reply until the session has learnt the
        network's declarations, whereas the subscriber's history is answered by the router.
        """
        present: Set[str] = set()
        lock = threading.Lock()

        def on_token(sample: zenoh.Sample) -> None:
            with lock:
                if sample.kind == zenoh.SampleKind.PUT:
                    present.add(str(sample.key_expr))
                else:
                    present.discard(str(sample.key_expr))

        subscriber = self.session.liveliness().declare_subscriber(key, on_token, history=True)
        time.sleep(window)
        subscriber.undeclare()
        with lock:
            return set(present)

    def robots_alive(self, window: float = 0.3) -> Set[str]:
        """Robots whose footstep service is alive (liveliness tokens ``wpg/*/alive/footstep``),
        gathered for ``window`` [s]."""
        found = {keys.robot_of_key(k) for k in self._tokens(keys.alive("*", "footstep"), window)}
        return {r for r in found if r is not None}

    def services_alive(self, robot: Optional[str] = None, window: float = 0.3) -> Set[str]:
        """Services of ``robot`` (default: this client's) whose liveliness token is present,
        gathered for ``window`` [s]."""
        key = keys.alive_all(robot if robot is not None else self.robot)
        found = {keys.service_of_alive_key(k) for k in self._tokens(key, window)}
        return {s for s in found if s is not None}

    def wait_alive(self, services: Sequence[str] = keys.PIPELINE, timeout: float = 30.0) -> None:
        """Wait until every one of ``services`` of this robot is alive; raises
        :class:`ClientError` after ``timeout`` [s] naming the missing ones."""
        alive: Set[str] = set()
        changed = threading.Condition()

        def on_token(sample: zenoh.Sample) -> None:
            service = keys.service_of_alive_key(str(sample.key_expr))
            if service is None:
                return
            with changed:
                if sample.kind == zenoh.SampleKind.PUT:
                    alive.add(service)
                else:
                    alive.discard(service)
                changed.notify_all()

        subscriber = self.session.liveliness().declare_subscriber(
            keys.alive_all(self.robot), on_token, history=True
        )
        try:
            with changed:
                if not changed.wait_for(lambda: alive.issuperset(services), timeout):
                    missing = sorted(set(services) - alive)
                    raise ClientError(
                        f"{', '.join(missing)} of robot {self.robot} not alive after {timeout} s"
                    )
        finally:
            subscriber.undeclare()

    def _only_robot(self) -> str:
        alive = sorted(self.robots_alive())
        if not alive:
            raise ClientError("no footstep service is alive on this network; start one with `wpg up`")
        if len(alive) > 1:
            raise ClientError(f"several robots are walking ({', '.join(alive)}); choose one with robot=")
        return alive[0]

    # -- streams ------------------------------------------------------------------------------

    def _key(self, stream: str) -> Tuple[str, type]:
        if stream not in STREAMS:
            raise ValueError(f"unknown stream {stream!r}; one of {', '.join(STREAMS)}")
        key_of, message_type = STREAMS[stream]
        return key_of(self.robot), message_type

    def subscribe(self, stream: str, callback: Callable[[Any], Any]) -> Subscription:
        """Call ``callback`` with every message of ``stream`` (a name of :data:`STREAMS`), on
        a Zenoh callback thread, in arrival order."""
        key, message_type = self._key(stream)
        return Subscription(self.session.declare_subscriber(key, _decoding(message_type, callback)))

    def stream(self, stream: str, timeout: Optional[float] = None) -> Stream[Any]:
        """The messages of ``stream`` as an iterator that raises :class:`StreamTimeoutError`
        when none arrives within ``timeout`` [s] (``None``: wait for ever)."""
        key, message_type = self._key(stream)
        return Stream(self.session, key, message_type, timeout)

    def on_reference(self, callback: Callable[[CartesianRef], Any]) -> Subscription:
        """Every whole-body Cartesian reference (lateral service, once per tick)."""
        return self.subscribe("reference", callback)

    def on_joints(self, callback: Callable[[JointState], Any]) -> Subscription:
        """Every IK result: base pose and joint positions (wbik service, once per tick)."""
        return self.subscribe("joints", callback)

    def on_gait_state(self, callback: Callable[[GaitState], Any]) -> Subscription:
        """Every sagittal state and ZMP plan (footstep service, once per tick)."""
        return self.subscribe("gait_state", callback)

    def on_sim_state(self, callback: Callable[[SimState], Any]) -> Subscription:
        """Every measured state of the robot: base, joints, CoM, foot contacts, CoP, fall
        (simulator or robot driver, once per tick after that tick's joints were applied)."""
        return self.subscribe("sim_state", callback)

    def on_ack(self, callback: Callable[[CommandAck], Any]) -> Subscription:
        """Every command acknowledgement, whoever sent the command."""
        return self.subscribe("ack", callback)

    def on_status(self, callback: Callable[[ServiceStatus], Any]) -> Subscription:
        """Every service's health report (about 1 Hz each)."""
        return self.subscribe("status", callback)

    # -- commands -----------------------------------------------------------------------------

    def _publisher(self, key: str, message_type: type) -> zenoh.Publisher:
        # The Rust services' QoS (wpg_node::Pub): commands and ticks share the real-time
        # lane, so a command put before a tick reaches the footstep service before it.
        return self.session.declare_publisher(
            key,
            encoding=zenoh.Encoding(encoding(message_type)),
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.REAL_TIME,
            express=True,
        )

    @staticmethod
    def _wait_matching(publisher: zenoh.Publisher, timeout: float) -> None:
        """Wait until a subscriber is known for ``publisher``: a put before that is lost."""
        deadline = time.monotonic() + timeout
        # The 1.10.2 stub says `matching_status` is a bool; it is a MatchingStatus object.
        while not publisher.matching_status.matching:  # type: ignore[attr-defined]
            if time.monotonic() > deadline:
                raise ClientError(
                    f"nobody subscribes to {publisher.key_expr} after {timeout} s; is `wpg up` running?"
                )
            time.sleep(0.005)

    def _on_ack(self, ack: CommandAck) -> None:
        with self._acks_changed:
            if ack.id in self._pending:
                self._pending.discard(ack.id)
                self._acks[ack.id] = ack
                self._acks_changed.notify_all()

    def hold(self) -> None:
        """Hold the walk (the deadman's lease) until :meth:`close`; the first command does.

        As ``wpg_node::hold_walk``: a liveliness token under :func:`.keys.lease`, named by the
        session's id, and an empty put on the same key every :data:`LEASE_BEAT_MS`, from a
        thread of its own; the footstep service counts the holder while both are alive."""
        if self._lease is None:
            key = keys.lease(self.robot, str(self.session.zid()))
            self._lease = self.session.liveliness().declare_token(key)
            # The commands' lane: a command put after a heartbeat reaches the footstep service
            # after it. Dropped, not blocked, when congested: a late heartbeat is no use.
            beats = self.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.REAL_TIME, express=True,
            )
            beats.put(b"")
            self._beat = threading.Thread(target=self._heartbeat, args=(beats,),
                                          name="walk-lease", daemon=True)
            self._beat.start()

    def _heartbeat(self, beats: zenoh.Publisher) -> None:
        """Put the lease's heartbeat every :data:`LEASE_BEAT_MS` until :meth:`close`."""
        while not self._unhold.wait(LEASE_BEAT_MS / 1000):
            try:
                beats.put(b"")
            except zenoh.ZError as e:  # the session closed under it: nothing to hold
                log.warning("the walk's heartbeat %s: %s; stopped", beats.key_expr, e)
                return

    def _new_command(self, kind: CommandKind) -> Tuple[int, bytes]:
        """A fresh id for ``kind``, awaited from now on, and the encoded command."""
        self.hold()
        with self._acks_changed:
            # Unguessable, never a script's (tag 0): as `CommandIds::interactive`.
            command_id = secrets.randbits(64)
            if command_id >> 32 == 0:
                command_id |= 1 << 32
            self._pending.add(command_id)
        return command_id, encode_command(Command(robot=self.robot, id=command_id, kind=kind))

    def send(self, kind: CommandKind) -> int:
        """Send a command once, without waiting; returns its id (see :meth:`wait_ack`)."""
        self._wait_matching(self._command_pub, MATCH_TIMEOUT_S)
        command_id, payload = self._new_command(kind)
        self._command_pub.put(payload)
        return command_id

    def wait_ack(self, command_id: int, timeout: float = ACK_TIMEOUT_S) -> CommandAck:
        """The acknowledgement of command ``command_id`` (an id :meth:`send` returned), waiting
        at most ``timeout`` [s]; raises :class:`AckTimeoutError`."""
        with self._acks_changed:
            if not self._acks_changed.wait_for(lambda: command_id in self._acks, timeout):
                raise AckTimeoutError(
                    f"no acknowledgement of command {command_id} within {timeout} s "
                    "(is the walk held? is the external clock ticking?)"
                )
            return self._acks.pop(command_id)

    def request(self, kind: CommandKind, timeout: float = ACK_TIMEOUT_S) -> CommandAck:
        """Send a command and return its acknowledgement, sending it again (same id) every
        :data:`RESEND_PERIOD_S` until one arrives: a command put while no footstep service
        listens (one being restarted) is otherwise lost. The footstep service takes an id once
        and answers every copy with the first answer."""
        self._wait_matching(self._command_pub, MATCH_TIMEOUT_S)
        command_id, payload = self._new_command(kind)
        deadline = time.monotonic() + timeout
        while True:
            self._command_pub.put(payload)
            wait = min(RESEND_PERIOD_S, deadline - time.monotonic())
            try:
                return self.wait_ack(command_id, max(wait, 0.0))
            except AckTimeoutError:
                if time.monotonic() >= deadline:
                    raise AckTimeoutError(
                        f"no acknowledgement of command {command_id} within {timeout} s "
                        "(is the walk held? is the external clock ticking?)"
                    ) from None

    def start(self, timeout: float = ACK_TIMEOUT_S) -> CommandAck:
        """Start walking."""
        return self.request(Start(), timeout)

    def stop(self, timeout: float = ACK_TIMEOUT_S) -> CommandAck:
        """Stop walking: the current step ends, then the closing step."""
        return self.request(Stop(), timeout)

    def steer(self, deg: float, timeout: float = ACK_TIMEOUT_S) -> CommandAck:
        """Change the heading of the next step by ``deg`` [deg], positive = left."""
        return self.request(Steer(phi=math.radians(deg)), timeout)

    def stride(self, m: float, timeout: float = ACK_TIMEOUT_S) -> CommandAck:
        """Set the stride, the same foot's travel per step [m]."""
        return self.request(Stride(stride=m), timeout)

    def feet_distance(self, m: float, timeout: float = ACK_TIMEOUT_S) -> CommandAck:
        """Set the lateral distance between the sole centres [m]."""
        return self.request(FeetDistance(distance=m), timeout)

    # -- description and clock ----------------------------------------------------------------

    def robot_info(self, timeout: float = 2.0) -> RobotInfo:
        """The robot's joint names and tick period, asked from the wbik service's queryable
        (again until ``timeout`` [s]: a query ends at once while the session does not know
        the queryable yet)."""
        key = keys.ROBOT_INFO.key(self.robot)
        deadline = time.monotonic() + timeout
        while True:
            remaining = deadline - time.monotonic()
            for reply in self.session.get(key, timeout=max(remaining, 0.01)):
                if reply.ok is not None:
                    self._info = decode(reply.ok.payload.to_bytes(), RobotInfo)
                    return self._info
            if time.monotonic() > deadline:
                raise ClientError(f"no answer on {key} within {timeout} s; is the wbik service running?")
            time.sleep(0.02)

    @property
    def dt(self) -> float:
        """The generator tick period [s] (from :meth:`robot_info`, asked once)."""
        if self._info is None:
            self.robot_info()
        assert self._info is not None
        return self._info.dt

    def tick(self, k: int) -> None:
        """Publish external clock tick ``k`` (for a footstep service started on the external
        clock, ``wpg up --external-clock``), stamped with the wall clock."""
        if self._tick_pub is None:
            self._tick_pub = self._publisher(keys.CLOCK.key(self.robot), Tick)
        self._wait_matching(self._tick_pub, MATCH_TIMEOUT_S)
        header = Header.new(self.robot, k, self.dt, time.time_ns())
        self._tick_pub.put(encode_tick(Tick(header=header)))
