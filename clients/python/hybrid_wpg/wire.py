"""The hybrid-wpg wire format: typed messages, their decoders, and the encoders a client needs.

Every Zenoh sample carries one message: a 4-byte prefix (schema version, type id; u16
little-endian each) and a bincode 1.x body (fixed-width little-endian integers, u64 lengths
for strings and sequences, u32 enum variant indices). ``common/wire.md`` in the repository is
the layout this module follows; ``common/src/msgs.rs`` holds the Rust types it mirrors, field
for field, with the same names and units.

Conventions: world frame x forward, y left, z up, origin on the ground midway between the soles
at start-up; lengths in metres, times in seconds, angles in radians (positive counter-clockwise
about z), velocities in m/s, accelerations in m/s², quaternions ``(x, y, z, w)``.

Only the standard library is used. Fixed-size arrays and sequences decode to tuples, byte
sequences to ``bytes``; every message and nested type is a frozen dataclass.

Schema 3 (this module, :data:`SCHEMA_VERSION`). Since schema 2, the ZMP reference is 2-D and
piecewise linear in the world frame (:class:`ZmpSegment`), the preview controller's state is
:class:`CartTableState` on both world axes (``CartesianRef.cart_table``), :class:`SagittalState`
carries ``waist_yaw`` and ``waist_yaw_rate`` instead of ``lateral_origin``, and
:class:`SimState` is the measured state of the (simulated) robot. The multibody ZMP compensation
(the whole-body ZMP error the swing leg will cause, predicted; the preview controller's second
stage cancels it) travels as ``ZmpPlan.compensation``, ``PreviewWindow.compensation`` and
``CartesianRef.compensation``. New in schema 3: ``ZmpPlan.footholds``, the planned landings
(:class:`Foothold`) of the steps the plan covers.
"""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass, fields, is_dataclass
from typing import (
    Any, Callable, ClassVar, Dict, List, Optional, Sequence, Tuple, Type, TypeVar, Union, cast,
)

#: Version of the message schemas; a payload with another version is refused.
SCHEMA_VERSION = 3
#: Length of the prefix before the body [bytes].
PREFIX_LEN = 4
#: Largest body a decoder accepts [bytes] (4 MiB, `MAX_PAYLOAD` of common/src/wire.rs).
MAX_PAYLOAD = 1 << 22


# ---------------------------------------------------------------------------------------------
# Errors


class WireError(ValueError):
    """Bytes that are not a valid payload of the hybrid-wpg wire format."""


class TooShortError(WireError):
    """The payload is shorter than the 4-byte prefix."""

    def __init__(self, length: int) -> None:
        self.length = length
        super().__init__(f"payload of {length} bytes is shorter than the {PREFIX_LEN}-byte prefix")


class SchemaVersionError(WireError):
    """The payload was written with another schema version."""

    def __init__(self, found: int) -> None:
        self.found = found
        super().__init__(f"schema version {found} is not the supported version {SCHEMA_VERSION}")


class WrongTypeError(WireError):
    """The payload holds another message type than the one asked for."""

    def __init__(self, expected: str, found: int) -> None:
        self.expected = expected
        self.found = found
        found_name = type_name(found) or "unknown"
        super().__init__(f"message type id {found} ({found_name}) where {expected} was expected")


class UnknownTypeError(WireError):
    """The payload's type id names no message type."""

    def __init__(self, type_id: int) -> None:
        self.type_id = type_id
        super().__init__(f"unknown message type id {type_id}")


class MalformedError(WireError):
    """The body does not decode as its type (base of the specific body errors)."""

    def __init__(self, type_name: str, offset: int, reason: str) -> None:
        self.type_name = type_name
        #: Byte offset in the payload (prefix included) where decoding failed.
        self.offset = offset
        super().__init__(f"{type_name} body is malformed at byte {offset}: {reason}")


class TruncatedError(MalformedError):
    """The body ends before the message does."""

    def __init__(self, type_name: str, offset: int, needed: int, available: int) -> None:
        self.needed = needed
        self.available = available
        super().__init__(
            type_name, offset, f"{needed} more bytes needed, {available} left (body ends early)"
        )


class InvalidUtf8Error(MalformedError):
    """A string field is not valid UTF-8."""

    def __init__(self, type_name: str, offset: int) -> None:
        super().__init__(type_name, offset, "string is not valid UTF-8")


class BadTagError(MalformedError):
    """An enum variant index (or an Option tag) is out of range."""

    def __init__(self, type_name: str, offset: int, enum_name: str, tag: int) -> None:
        self.enum_name = enum_name
        self.tag = tag
        super().__init__(type_name, offset, f"{tag} is not a variant of {enum_name}")


class PayloadTooLargeError(MalformedError):
    """The body is longer than :data:`MAX_PAYLOAD`; the Rust decoder refuses it too."""

    def __init__(self, type_name: str, size: int) -> None:
        self.size = size
        super().__init__(
            type_name, PREFIX_LEN, f"body of {size} bytes is over the {MAX_PAYLOAD}-byte limit"
        )


class TrailingBytesError(WireError):
    """Bytes follow the end of the message."""

    def __init__(self, type_name: str, extra: int) -> None:
        self.type_name = type_name
        self.extra = extra
        super().__init__(f"{type_name} body is followed by {extra} trailing bytes")


# ---------------------------------------------------------------------------------------------
# Shared pieces


@dataclass(frozen=True)
class Header:
    """Stamp carried by every per-tick message."""

    #: Robot name: the ``{robot}`` segment of every key expression.
    robot: str
    #: Generator tick number, 0 at start-up, +1 per tick.
    tick: int
    #: Generator time t = tick · dt [s].
    t: float
    #: Wall-clock time the tick was issued by its clock [ns since the UNIX epoch]; 0 offline.
    origin_ns: int

    @classmethod
    def new(cls, robot: str, tick: int, dt: float, origin_ns: int) -> Header:
        """The stamp of tick ``tick`` of ``robot`` at period ``dt`` [s], issued at ``origin_ns``
        [ns since the UNIX epoch]; t is computed from the integer tick as the Rust side does."""
        return cls(robot, tick, float(tick) * dt, origin_ns)


class WalkState(enum.Enum):
    """The walking state machine: Idle → Starting → Walking → Stopping → LastStep → Idle."""

    #: Standing on both feet, the CoM at rest midway between them.
    Idle = 0
    #: Weight shift onto the stance foot, then the first (half-stride) step from rest.
    Starting = 1
    #: Steady stepping; stride, heading and feet distance follow the commands.
    Walking = 2
    #: A stop was accepted: the current step ends, then the walk decelerates.
    Stopping = 3
    #: The closing step that brings the feet side by side, the CoM coming to rest.
    LastStep = 4


class Side(enum.Enum):
    """A foot."""

    Left = 0
    Right = 1

    @property
    def letter(self) -> str:
        """``L`` or ``R``."""
        return self.name[0]

    def other(self) -> Side:
        """The other foot."""
        return Side.Right if self is Side.Left else Side.Left


class Support:
    """Which feet carry the robot: :class:`Double` or :class:`Single`."""

    @property
    def letter(self) -> str:
        """``L``, ``R`` (the stance foot) or ``-`` (both) as written in ``trajectory.csv``."""
        return self.side.letter if isinstance(self, Single) else "-"


@dataclass(frozen=True)
class Double(Support):
    """Both feet: the short double support at the start of every step (the ZMP moving from the
    old stance sole to the new one), and standing (Idle, the weight shift before the first
    step)."""


@dataclass(frozen=True)
class Single(Support):
    """One stance foot; the other swings."""

    #: The stance foot.
    side: Side


@dataclass(frozen=True)
class FootPose:
    """Pose of a sole frame on flat ground (roll = pitch = 0)."""

    #: Position, world [m].
    x: float
    y: float
    z: float
    #: Yaw about z [rad].
    yaw: float


@dataclass(frozen=True)
class Pose:
    """A rigid transform."""

    #: Translation [m].
    position: Tuple[float, float, float]
    #: Unit quaternion ``(x, y, z, w)``.
    orientation: Tuple[float, float, float, float]


@dataclass(frozen=True)
class SagittalState:
    """What the sagittal plane (footstep service) decided for one tick."""

    state: WalkState
    #: Number of the step in progress, 1 for the first; 0 before the first step.
    step: int
    support: Support
    #: Phase variable α_sag: tilt of the virtual leg, stance ankle → CoM [rad].
    alpha_sag: float
    #: α_sag at the start of the current step [rad].
    alpha_sag_min: float
    #: α_sag at the planned impact ending the current step [rad].
    alpha_sag_max: float
    #: Ticks elapsed in the current support phase, 1 ..= ``phase_ticks`` (0 while idle).
    phase_tick: int
    #: Length of the current support phase [ticks].
    phase_ticks: int
    #: Heading ψ of the path frame [rad].
    heading: float
    #: dψ/dt [rad/s].
    heading_rate: float
    #: Yaw of the waist reference [rad]: the heading, with each steering step's turn spread
    #: over that step and the next (low upper-body yaw acceleration); it ends on the heading.
    waist_yaw: float
    #: Its rate [rad/s].
    waist_yaw_rate: float
    #: CoM of the sagittal template (the compass walker): on the path midway between the feet,
    #: moving at the commanded speed, world xy [m]. The reference CoM is the preview
    #: controller's (:attr:`CartesianRef.com`), equal to this one along the path in steady
    #: straight walking.
    com_sag: Tuple[float, float]
    #: Its velocity, world xy [m/s].
    com_sag_vel: Tuple[float, float]
    #: Its acceleration, world xy [m/s²]; its component along the heading obeys eq. 19.
    com_sag_acc: Tuple[float, float]
    #: CoM height above the ground plane, held constant [m].
    com_z: float
    lfoot: FootPose
    rfoot: FootPose
    #: Commanded stride [m].
    stride_cmd: float
    #: Commanded feet distance [m].
    feet_distance_cmd: float


@dataclass(frozen=True)
class ZmpSegment:
    """One piece of the ZMP reference, moving linearly in the world's ground plane from
    ``start`` to ``end`` over ``ticks`` samples: sample j ∈ [0, ticks) is
    ``start + (end − start)·(j + 1)/ticks``, so the last one is ``end`` and ``start`` is where
    the piece begins (the previous piece's end, when they join). A constant piece has
    ``start == end``."""

    #: ZMP reference where the piece begins, world xy [m].
    start: Tuple[float, float]
    #: ZMP reference of its last sample, world xy [m].
    end: Tuple[float, float]
    #: Duration [ticks], ≥ 1.
    ticks: int

    @classmethod
    def hold(cls, p: Tuple[float, float], ticks: int) -> ZmpSegment:
        """A piece holding ``p`` [m] for ``ticks`` samples."""
        return cls(start=p, end=p, ticks=ticks)

    def sample(self, j: int) -> Tuple[float, float]:
        """Sample ``j`` ∈ [0, ticks) of the piece, world xy [m] (bit for bit as
        ``ZmpSegment::sample`` computes it)."""
        if not 0 <= j < self.ticks:
            raise IndexError(f"sample {j} of a {self.ticks}-tick piece")
        s = float(j + 1) / float(self.ticks)
        return (self.start[0] + (self.end[0] - self.start[0]) * s,
                self.start[1] + (self.end[1] - self.start[1]) * s)

    def skip(self, skip: int) -> ZmpSegment:
        """The same piece without its first ``skip`` samples (``skip`` < ``ticks``)."""
        if not 0 <= skip < self.ticks:
            raise ValueError(f"cannot skip {skip} samples of a {self.ticks}-tick piece")
        s = float(skip) / float(self.ticks)
        start = (self.start[0] + (self.end[0] - self.start[0]) * s,
                 self.start[1] + (self.end[1] - self.start[1]) * s)
        return ZmpSegment(start=start, end=self.end, ticks=self.ticks - skip)


@dataclass(frozen=True)
class ZmpPlan:
    """The ZMP reference ahead: the footholds the sagittal plane has planned and predicted, as
    consecutive pieces starting at the first tick of the current support phase. Beyond its
    last piece the reference holds that piece's end."""

    segments: Tuple[ZmpSegment, ...]
    #: The whole-body ZMP error the planned swing-leg motion will cause (whole-body ZMP minus
    #: the cart-table ZMP of the same CoM motion), predicted from the robot's multibody model,
    #: as pieces from the same first tick, 0 beyond; empty when the robot has no such model.
    #: The preview controller's second stage cancels it.
    compensation: Tuple[ZmpSegment, ...]
    #: Where the pieces put the feet: the landing of every step they cover, in order, the
    #: current step's first (its planned swing goal), then the predicted ones; empty while
    #: standing. World frame [m, rad].
    footholds: Tuple[Foothold, ...]


@dataclass(frozen=True)
class Foothold:
    """A planned landing: which foot, and the pose its sole frame will have."""

    side: Side
    pose: FootPose


@dataclass(frozen=True)
class PreviewWindow:
    """A piecewise-linear preview window: Y_ref of eq. 12 on both world axes, sample 0 aligned
    with this tick."""

    #: Consecutive pieces; their lengths sum to exactly ``horizon`` samples.
    segments: Tuple[ZmpSegment, ...]
    #: The predicted whole-body ZMP error over the same samples (``ZmpPlan.compensation``):
    #: pieces summing to ``horizon`` samples, or empty (no compensation).
    compensation: Tuple[ZmpSegment, ...]
    #: N, the preview horizon [samples].
    horizon: int

    def samples(self) -> Tuple[Tuple[float, float], ...]:
        """The window as N samples, world xy [m]."""
        return tuple(seg.sample(j) for seg in self.segments for j in range(seg.ticks))


@dataclass(frozen=True)
class CartTableState:
    """The cart-table (LIPM) state of the preview controller after this tick's update
    (eq. 8, 12), on each horizontal world axis: index 0 is x, 1 is y."""

    #: CoM position [m].
    com: Tuple[float, float]
    #: CoM velocity [m/s].
    com_vel: Tuple[float, float]
    #: CoM acceleration [m/s²].
    com_acc: Tuple[float, float]
    #: ZMP of the cart-table model, C·x (eq. 10) [m].
    zmp: Tuple[float, float]
    #: The reference it tracks, Y_ref[0] [m].
    zmp_ref: Tuple[float, float]
    #: Jerk input u = u_fb + u_ff (eq. 12) [m/s³].
    jerk: Tuple[float, float]
    #: Feedback part K_fb·x [m/s³].
    jerk_fb: Tuple[float, float]
    #: Preview part K_ff·Y_ref [m/s³].
    jerk_ff: Tuple[float, float]


@dataclass(frozen=True)
class FootContact:
    """One foot's contact with the floor, measured."""

    #: Pose of the sole frame.
    sole: Pose
    #: Total force of the floor on the foot [N], world axes.
    force: Tuple[float, float, float]
    #: Total moment of the floor on the foot about the sole frame origin [N·m], world axes.
    torque: Tuple[float, float, float]
    #: The foot's centre of pressure on the ground, world xy [m]; ``None`` when it carries
    #: less than the configured share of the weight.
    cop: Optional[Tuple[float, float]]


@dataclass(frozen=True)
class TaskErrors:
    """Norms of each IK stack level's error after a tick."""

    #: Level 1: both soles, max position error [m].
    feet_position: float
    #: Level 1: both soles, max orientation error [rad].
    feet_orientation: float
    #: Level 2: CoM position error [m].
    com: float
    #: Level 2: waist orientation error [rad].
    waist: float
    #: Level 3: torso roll error [rad].
    torso: float
    #: Level 4: posture error, Euclidean norm over the joints [rad].
    posture: float


class IkStatus:
    """Outcome of one IK tick: :class:`Ok`, :class:`Degraded` or :class:`Holding`."""


@dataclass(frozen=True)
class Ok(IkStatus):
    """Every level solved to tolerance."""


@dataclass(frozen=True)
class Degraded(IkStatus):
    """A level could not be met exactly; the reason names the level."""

    reason: str


@dataclass(frozen=True)
class Holding(IkStatus):
    """No valid input this tick: the last safe posture is held."""

    reason: str


class CommandKind:
    """What a command asks for: :class:`Start`, :class:`Stop`, :class:`Steer`,
    :class:`Stride` or :class:`FeetDistance`."""


@dataclass(frozen=True)
class Start(CommandKind):
    """Start walking."""


@dataclass(frozen=True)
class Stop(CommandKind):
    """Stop walking (the current step ends, then a closing step)."""


@dataclass(frozen=True)
class Steer(CommandKind):
    """Incremental heading change for the next step."""

    #: φ [rad], positive = left turn.
    phi: float


@dataclass(frozen=True)
class Stride(CommandKind):
    """Same-foot travel per step in steady walking."""

    #: [m]
    stride: float


@dataclass(frozen=True)
class FeetDistance(CommandKind):
    """Lateral distance between the sole centres."""

    #: [m]
    distance: float


class AckOutcome:
    """Outcome of a command: :class:`Accepted`, :class:`Clamped` or :class:`Refused`."""


@dataclass(frozen=True)
class Accepted(AckOutcome):
    """Taken as requested."""

    note: str


@dataclass(frozen=True)
class Clamped(AckOutcome):
    """Taken after clamping its value to ``applied`` (same unit as requested)."""

    applied: float
    reason: str


@dataclass(frozen=True)
class Refused(AckOutcome):
    """Not taken; the walk goes on unchanged."""

    reason: str


# Variants in declaration order: the index is the wire tag.
_SUPPORT_VARIANTS: Tuple[type, ...] = (Double, Single)
_IK_STATUS_VARIANTS: Tuple[type, ...] = (Ok, Degraded, Holding)
_COMMAND_KIND_VARIANTS: Tuple[type, ...] = (Start, Stop, Steer, Stride, FeetDistance)
_ACK_OUTCOME_VARIANTS: Tuple[type, ...] = (Accepted, Clamped, Refused)


# ---------------------------------------------------------------------------------------------
# Messages


@dataclass(frozen=True)
class Tick:
    """A tick of the external clock (simulator → footstep, ``wpg/{r}/clock/tick``)."""

    TYPE_ID: ClassVar[int] = 1
    header: Header


@dataclass(frozen=True)
class Command:
    """A teleop / script command (client → footstep, ``wpg/{r}/footstep/cmd``)."""

    TYPE_ID: ClassVar[int] = 2
    #: Robot the command is meant for; another robot's footstep service refuses it.
    robot: str
    #: Client-chosen identifier echoed in the acknowledgement (u64).
    id: int
    kind: CommandKind


@dataclass(frozen=True)
class CommandAck:
    """What was done with a command (footstep → clients, ``wpg/{r}/footstep/ack``)."""

    TYPE_ID: ClassVar[int] = 3
    #: Stamp of the tick that took the command.
    header: Header
    id: int
    #: The command as received; ``None`` when its bytes did not decode (id is then 0).
    requested: Optional[CommandKind]
    outcome: AckOutcome
    #: Step number the command takes effect on; 0 when refused.
    effective_step: int


@dataclass(frozen=True)
class GaitState:
    """Sagittal state and ZMP plan (footstep → sync, ``wpg/{r}/footstep/state``)."""

    TYPE_ID: ClassVar[int] = 4
    header: Header
    sagittal: SagittalState
    zmp_plan: ZmpPlan
    #: Incremented whenever the footstep plan changes (impact, accepted command).
    plan_version: int


@dataclass(frozen=True)
class LateralInput:
    """Preview window and sagittal reference (sync → lateral, ``wpg/{r}/sync/preview``)."""

    TYPE_ID: ClassVar[int] = 5
    header: Header
    sagittal: SagittalState
    #: Lateral phase α_lat ∈ (0, 1]: progress of the support phase.
    alpha_lat: float
    window: PreviewWindow
    plan_version: int


@dataclass(frozen=True)
class CartesianRef:
    """The whole-body Cartesian reference of one tick (lateral → wbik and users,
    ``wpg/{r}/lateral/reference``)."""

    TYPE_ID: ClassVar[int] = 6
    header: Header
    sagittal: SagittalState
    #: Lateral phase α_lat the preview window slid with this tick.
    alpha_lat: float
    #: The preview controller's cart-table state (first stage): the gait's CoM pattern and
    #: its ZMP, on the soles.
    cart_table: CartTableState
    #: The second stage: the CoM offset that cancels the predicted whole-body ZMP error of the
    #: swing motion (its ``zmp`` tracks minus that error); zero without a multibody model.
    compensation: CartTableState
    #: CoM position, world [m]: the pattern plus the compensation's offset
    #: (``cart_table.com + compensation.com`` in x and y).
    com: Tuple[float, float, float]
    #: CoM velocity, world [m/s]: the two stages' sum in x and y, 0 in z.
    com_vel: Tuple[float, float, float]
    #: Left sole pose in world.
    t_world_lsole: Pose
    #: Right sole pose in world.
    t_world_rsole: Pose
    #: Waist orientation in world, quaternion ``(x, y, z, w)``.
    waist_orientation: Tuple[float, float, float, float]


@dataclass(frozen=True)
class JointState:
    """Result of one whole-body IK tick (wbik → robot and users, ``wpg/{r}/wbik/joints``)."""

    TYPE_ID: ClassVar[int] = 7
    header: Header
    #: Floating-base pose in world.
    base: Pose
    #: Joint positions in the order of ``RobotInfo.joint_names`` [rad].
    q: Tuple[float, ...]
    #: Joint velocities of this tick's solution [rad/s].
    q_vel: Tuple[float, ...]
    errors: TaskErrors
    #: Indices of joints at a position limit.
    at_position_limit: Tuple[int, ...]
    #: Indices of joints at their velocity limit.
    at_velocity_limit: Tuple[int, ...]
    status: IkStatus
    #: Solver iterations this tick.
    solver_iterations: int
    #: Wall time of the solve [µs] (not reproducible between runs).
    solve_time_us: float


@dataclass(frozen=True)
class RobotInfo:
    """Static description of the robot (queryable ``wpg/{r}/wbik/info``)."""

    TYPE_ID: ClassVar[int] = 8
    robot: str
    joint_names: Tuple[str, ...]
    #: Generator tick period [s].
    dt: float


@dataclass(frozen=True)
class ServiceStatus:
    """Health of one service, about once per second (``wpg/{r}/{service}/status``)."""

    TYPE_ID: ClassVar[int] = 9
    header: Header
    service: str
    #: Measured input rate over the last report period [Hz].
    rate_hz: float
    last_tick: int
    #: Tick-continuity counters on this service's input since start-up.
    lost: int
    duplicated: int
    reordered: int
    #: Ticks issued later than one period after their deadline (tick sources only).
    late: int
    #: Latency from the tick's clock publication to this service's output [µs]; NaN until
    #: measured.
    latency_p50_us: float
    latency_p99_us: float
    #: ``None`` when healthy, else why the service is degraded.
    degraded: Optional[str]


@dataclass(frozen=True)
class Snapshot:
    """A service's private state, to resume after a restart (``wpg/{r}/footstep/snapshot``)."""

    TYPE_ID: ClassVar[int] = 10
    header: Header
    service: str
    #: Version of the encoding of ``state``, owned by the service.
    format: int
    state: bytes


@dataclass(frozen=True)
class SimState:
    """The measured state of the robot at the end of one tick's period, after the joints of
    that tick were applied (simulator or robot driver → users and the gait,
    ``wpg/{r}/sim/state``). World frame; joint arrays in the order of
    ``RobotInfo.joint_names``."""

    TYPE_ID: ClassVar[int] = 11
    #: Stamp of the tick whose joints were applied.
    header: Header
    #: Floating-base pose, measured.
    base: Pose
    #: Base twist: linear velocity of the base origin [m/s], then angular velocity [rad/s],
    #: world axes.
    base_twist: Tuple[float, float, float, float, float, float]
    #: Joint positions [rad].
    q: Tuple[float, ...]
    #: Joint velocities [rad/s].
    q_vel: Tuple[float, ...]
    #: Applied joint torques [N·m].
    torque: Tuple[float, ...]
    #: Whole-body CoM [m].
    com: Tuple[float, float, float]
    #: Its velocity [m/s].
    com_vel: Tuple[float, float, float]
    #: Left, then right foot.
    feet: Tuple[FootContact, FootContact]
    #: Centre of pressure of all floor contacts on the ground, world xy [m]; ``None`` when the
    #: robot is (nearly) unloaded.
    cop: Optional[Tuple[float, float]]
    #: ``None`` while upright; once fallen, why (sticky until the simulation is reset).
    fall: Optional[str]


#: Any message type.
Message = Union[
    Tick,
    Command,
    CommandAck,
    GaitState,
    LateralInput,
    CartesianRef,
    JointState,
    RobotInfo,
    ServiceStatus,
    Snapshot,
    SimState,
]
#: A message type, for functions generic over it.
M = TypeVar("M", bound=Message)


def encoding(message_type: Type[Message]) -> str:
    """Zenoh encoding string of a message type, e.g.
    ``application/octet-stream;wpg.GaitState.v3``."""
    return f"application/octet-stream;wpg.{message_type.__name__}.v{SCHEMA_VERSION}"


# ---------------------------------------------------------------------------------------------
# Decoding

_U8 = struct.Struct("<B")
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_F64 = struct.Struct("<d")
_PREFIX = struct.Struct("<HH")


class _Reader:
    """A cursor over one payload's body; every read checks that the bytes are there."""

    def __init__(self, data: bytes, type_name: str) -> None:
        self._data = data
        self._pos = PREFIX_LEN
        self.type_name = type_name

    def _take(self, n: int) -> int:
        """Reserve the next ``n`` bytes; returns their offset."""
        available = len(self._data) - self._pos
        if n > available:
            raise TruncatedError(self.type_name, self._pos, n, available)
        start = self._pos
        self._pos += n
        return start

    def _unpack(self, fmt: struct.Struct) -> Any:
        return fmt.unpack_from(self._data, self._take(fmt.size))[0]

    def u8(self) -> int:
        return self._unpack(_U8)

    def u16(self) -> int:
        return self._unpack(_U16)

    def u32(self) -> int:
        return self._unpack(_U32)

    def u64(self) -> int:
        return self._unpack(_U64)

    def f64(self) -> float:
        return self._unpack(_F64)

    def f64s(self, n: int) -> Tuple[float, ...]:
        """A fixed-size array ``[f64; n]``."""
        return struct.unpack_from(f"<{n}d", self._data, self._take(8 * n))

    def f64x2(self) -> Tuple[float, float]:
        """``[f64; 2]``."""
        a, b = self.f64s(2)
        return a, b

    def f64x3(self) -> Tuple[float, float, float]:
        """``[f64; 3]``."""
        a, b, c = self.f64s(3)
        return a, b, c

    def f64x4(self) -> Tuple[float, float, float, float]:
        """``[f64; 4]``."""
        a, b, c, d = self.f64s(4)
        return a, b, c, d

    def _length(self, item_size: int) -> int:
        """A u64 length, checked against the bytes left (items of ``item_size`` bytes at least)."""
        offset = self._pos
        n = self.u64()
        available = len(self._data) - self._pos
        if n * item_size > available:
            raise TruncatedError(self.type_name, offset, n * item_size, available)
        return n

    def raw(self) -> bytes:
        """``Vec<u8>``."""
        n = self._length(1)
        start = self._take(n)
        return self._data[start:start + n]

    def string(self) -> str:
        """``String``: u64 byte length, then UTF-8."""
        offset = self._pos
        raw = self.raw()
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            raise InvalidUtf8Error(self.type_name, offset) from None

    def vec(self, read_item: Callable[[_Reader], Any], item_size: int) -> Tuple[Any, ...]:
        """``Vec<T>`` whose items take ``item_size`` bytes at least."""
        return tuple(read_item(self) for _ in range(self._length(item_size)))

    def tag(self, enum_name: str, count: int) -> int:
        """A u32 enum variant index below ``count``."""
        offset = self._pos
        t = self.u32()
        if t >= count:
            raise BadTagError(self.type_name, offset, enum_name, t)
        return t

    def option(self, read_value: Callable[[_Reader], Any]) -> Any:
        """``Option<T>``: u8 tag 0 (None) or 1 (Some), then T."""
        offset = self._pos
        t = self.u8()
        if t > 1:
            raise BadTagError(self.type_name, offset, "Option", t)
        return read_value(self) if t == 1 else None

    def finish(self) -> None:
        """Refuse bytes after the message."""
        extra = len(self._data) - self._pos
        if extra:
            raise TrailingBytesError(self.type_name, extra)


def _header(r: _Reader) -> Header:
    return Header(robot=r.string(), tick=r.u64(), t=r.f64(), origin_ns=r.u64())


def _walk_state(r: _Reader) -> WalkState:
    return WalkState(r.tag("WalkState", len(WalkState)))


def _side(r: _Reader) -> Side:
    return Side(r.tag("Side", len(Side)))


def _support(r: _Reader) -> Support:
    if r.tag("Support", len(_SUPPORT_VARIANTS)) == 0:
        return Double()
    return Single(_side(r))


def _foot_pose(r: _Reader) -> FootPose:
    x, y, z, yaw = r.f64x4()
    return FootPose(x=x, y=y, z=z, yaw=yaw)


def _pose(r: _Reader) -> Pose:
    return Pose(position=r.f64x3(), orientation=r.f64x4())


def _sagittal(r: _Reader) -> SagittalState:
    return SagittalState(
        state=_walk_state(r),
        step=r.u32(),
        support=_support(r),
        alpha_sag=r.f64(),
        alpha_sag_min=r.f64(),
        alpha_sag_max=r.f64(),
        phase_tick=r.u32(),
        phase_ticks=r.u32(),
        heading=r.f64(),
        heading_rate=r.f64(),
        waist_yaw=r.f64(),
        waist_yaw_rate=r.f64(),
        com_sag=r.f64x2(),
        com_sag_vel=r.f64x2(),
        com_sag_acc=r.f64x2(),
        com_z=r.f64(),
        lfoot=_foot_pose(r),
        rfoot=_foot_pose(r),
        stride_cmd=r.f64(),
        feet_distance_cmd=r.f64(),
    )


def _zmp_segment(r: _Reader) -> ZmpSegment:
    return ZmpSegment(start=r.f64x2(), end=r.f64x2(), ticks=r.u32())


#: Bytes of one ZmpSegment: start 16, end 16, ticks 4.
_ZMP_SEGMENT_SIZE = 36


#: Bytes of one Foothold: side 4, pose 32.
_FOOTHOLD_SIZE = 36


def _foothold(r: _Reader) -> Foothold:
    return Foothold(side=_side(r), pose=_foot_pose(r))


def _zmp_plan(r: _Reader) -> ZmpPlan:
    return ZmpPlan(segments=r.vec(_zmp_segment, _ZMP_SEGMENT_SIZE),
                   compensation=r.vec(_zmp_segment, _ZMP_SEGMENT_SIZE),
                   footholds=r.vec(_foothold, _FOOTHOLD_SIZE))


def _preview_window(r: _Reader) -> PreviewWindow:
    return PreviewWindow(segments=r.vec(_zmp_segment, _ZMP_SEGMENT_SIZE),
                         compensation=r.vec(_zmp_segment, _ZMP_SEGMENT_SIZE), horizon=r.u32())


def _cart_table_state(r: _Reader) -> CartTableState:
    return CartTableState(*(r.f64x2() for _ in range(8)))


def _foot_contact(r: _Reader) -> FootContact:
    return FootContact(sole=_pose(r), force=r.f64x3(), torque=r.f64x3(),
                       cop=r.option(_Reader.f64x2))


def _task_errors(r: _Reader) -> TaskErrors:
    return TaskErrors(*r.f64s(6))


def _ik_status(r: _Reader) -> IkStatus:
    tag = r.tag("IkStatus", len(_IK_STATUS_VARIANTS))
    if tag == 0:
        return Ok()
    if tag == 1:
        return Degraded(reason=r.string())
    return Holding(reason=r.string())


def _command_kind(r: _Reader) -> CommandKind:
    tag = r.tag("CommandKind", len(_COMMAND_KIND_VARIANTS))
    if tag == 0:
        return Start()
    if tag == 1:
        return Stop()
    if tag == 2:
        return Steer(phi=r.f64())
    if tag == 3:
        return Stride(stride=r.f64())
    return FeetDistance(distance=r.f64())


def _ack_outcome(r: _Reader) -> AckOutcome:
    tag = r.tag("AckOutcome", len(_ACK_OUTCOME_VARIANTS))
    if tag == 0:
        return Accepted(note=r.string())
    if tag == 1:
        return Clamped(applied=r.f64(), reason=r.string())
    return Refused(reason=r.string())


def _tick(r: _Reader) -> Tick:
    return Tick(header=_header(r))


def _command(r: _Reader) -> Command:
    return Command(robot=r.string(), id=r.u64(), kind=_command_kind(r))


def _command_ack(r: _Reader) -> CommandAck:
    return CommandAck(
        header=_header(r),
        id=r.u64(),
        requested=r.option(_command_kind),
        outcome=_ack_outcome(r),
        effective_step=r.u32(),
    )


def _gait_state(r: _Reader) -> GaitState:
    return GaitState(
        header=_header(r), sagittal=_sagittal(r), zmp_plan=_zmp_plan(r), plan_version=r.u64()
    )


def _lateral_input(r: _Reader) -> LateralInput:
    return LateralInput(
        header=_header(r),
        sagittal=_sagittal(r),
        alpha_lat=r.f64(),
        window=_preview_window(r),
        plan_version=r.u64(),
    )


def _cartesian_ref(r: _Reader) -> CartesianRef:
    return CartesianRef(
        header=_header(r),
        sagittal=_sagittal(r),
        alpha_lat=r.f64(),
        cart_table=_cart_table_state(r),
        compensation=_cart_table_state(r),
        com=r.f64x3(),
        com_vel=r.f64x3(),
        t_world_lsole=_pose(r),
        t_world_rsole=_pose(r),
        waist_orientation=r.f64x4(),
    )


def _joint_state(r: _Reader) -> JointState:
    return JointState(
        header=_header(r),
        base=_pose(r),
        q=r.vec(_Reader.f64, 8),
        q_vel=r.vec(_Reader.f64, 8),
        errors=_task_errors(r),
        at_position_limit=r.vec(_Reader.u16, 2),
        at_velocity_limit=r.vec(_Reader.u16, 2),
        status=_ik_status(r),
        solver_iterations=r.u32(),
        solve_time_us=r.f64(),
    )


def _robot_info(r: _Reader) -> RobotInfo:
    return RobotInfo(robot=r.string(), joint_names=r.vec(_Reader.string, 8), dt=r.f64())


def _service_status(r: _Reader) -> ServiceStatus:
    return ServiceStatus(
        header=_header(r),
        service=r.string(),
        rate_hz=r.f64(),
        last_tick=r.u64(),
        lost=r.u64(),
        duplicated=r.u64(),
        reordered=r.u64(),
        late=r.u64(),
        latency_p50_us=r.f64(),
        latency_p99_us=r.f64(),
        degraded=r.option(_Reader.string),
    )


def _snapshot(r: _Reader) -> Snapshot:
    return Snapshot(header=_header(r), service=r.string(), format=r.u32(), state=r.raw())


def _sim_state(r: _Reader) -> SimState:
    header = _header(r)
    base = _pose(r)
    a, b, c, d, e, f = r.f64s(6)
    return SimState(
        header=header,
        base=base,
        base_twist=(a, b, c, d, e, f),
        q=r.vec(_Reader.f64, 8),
        q_vel=r.vec(_Reader.f64, 8),
        torque=r.vec(_Reader.f64, 8),
        com=r.f64x3(),
        com_vel=r.f64x3(),
        feet=(_foot_contact(r), _foot_contact(r)),
        cop=r.option(_Reader.f64x2),
        fall=r.option(_Reader.string),
    )


_READERS: List[Tuple[Type[Message], Callable[[_Reader], Message]]] = [
    (Tick, _tick),
    (Command, _command),
    (CommandAck, _command_ack),
    (GaitState, _gait_state),
    (LateralInput, _lateral_input),
    (CartesianRef, _cartesian_ref),
    (JointState, _joint_state),
    (RobotInfo, _robot_info),
    (ServiceStatus, _service_status),
    (Snapshot, _snapshot),
    (SimState, _sim_state),
]
#: Body reader of each message type, by type id.
_BODIES: Dict[int, Tuple[Type[Message], Callable[[_Reader], Message]]] = {
    cls.TYPE_ID: (cls, read) for cls, read in _READERS
}

#: Every message type, by type id.
MESSAGE_TYPES: Dict[int, Type[Message]] = {type_id: cls for type_id, (cls, _) in _BODIES.items()}


def type_name(type_id: int) -> Optional[str]:
    """Name of the message type with id ``type_id``, ``None`` if there is none."""
    cls = MESSAGE_TYPES.get(type_id)
    return cls.__name__ if cls is not None else None


def _prefix(data: bytes) -> int:
    """Check the prefix; returns the type id."""
    if len(data) < PREFIX_LEN:
        raise TooShortError(len(data))
    version, type_id = _PREFIX.unpack_from(data, 0)
    if version != SCHEMA_VERSION:
        raise SchemaVersionError(version)
    return int(type_id)


def _body(data: bytes, type_id: int) -> Message:
    cls, read = _BODIES[type_id]
    if len(data) - PREFIX_LEN > MAX_PAYLOAD:
        raise PayloadTooLargeError(cls.__name__, len(data) - PREFIX_LEN)
    r = _Reader(data, cls.__name__)
    msg = read(r)
    r.finish()
    return msg


def decode(data: bytes, message_type: Type[M]) -> M:
    """Decode a payload that must hold a ``message_type``; raises a :class:`WireError`."""
    data = bytes(data)
    type_id = _prefix(data)
    if type_id != message_type.TYPE_ID:
        raise WrongTypeError(message_type.__name__, type_id)
    return cast(M, _body(data, type_id))


def decode_any(data: bytes) -> Message:
    """Decode a payload of any message type, chosen by its type id."""
    data = bytes(data)
    type_id = _prefix(data)
    if type_id not in _BODIES:
        raise UnknownTypeError(type_id)
    return _body(data, type_id)


def decode_tick(data: bytes) -> Tick:
    """Decode a :class:`Tick` payload."""
    return decode(data, Tick)


def decode_command(data: bytes) -> Command:
    """Decode a :class:`Command` payload."""
    return decode(data, Command)


def decode_command_ack(data: bytes) -> CommandAck:
    """Decode a :class:`CommandAck` payload."""
    return decode(data, CommandAck)


def decode_gait_state(data: bytes) -> GaitState:
    """Decode a :class:`GaitState` payload."""
    return decode(data, GaitState)


def decode_lateral_input(data: bytes) -> LateralInput:
    """Decode a :class:`LateralInput` payload."""
    return decode(data, LateralInput)


def decode_cartesian_ref(data: bytes) -> CartesianRef:
    """Decode a :class:`CartesianRef` payload."""
    return decode(data, CartesianRef)


def decode_joint_state(data: bytes) -> JointState:
    """Decode a :class:`JointState` payload."""
    return decode(data, JointState)


def decode_robot_info(data: bytes) -> RobotInfo:
    """Decode a :class:`RobotInfo` payload."""
    return decode(data, RobotInfo)


def decode_service_status(data: bytes) -> ServiceStatus:
    """Decode a :class:`ServiceStatus` payload."""
    return decode(data, ServiceStatus)


def decode_snapshot(data: bytes) -> Snapshot:
    """Decode a :class:`Snapshot` payload."""
    return decode(data, Snapshot)


def decode_sim_state(data: bytes) -> SimState:
    """Decode a :class:`SimState` payload."""
    return decode(data, SimState)


# ---------------------------------------------------------------------------------------------
# Encoding (what a client publishes: commands, external clock ticks, the simulator's state)


class _Writer:
    """Accumulates a payload: prefix, then body fields in declaration order."""

    def __init__(self, type_id: int) -> None:
        self._parts: List[bytes] = [_PREFIX.pack(SCHEMA_VERSION, type_id)]

    def _int(self, fmt: struct.Struct, bits: int, value: int, field: str) -> None:
        if not 0 <= value < 1 << bits:
            raise ValueError(f"{field} = {value} is outside the u{bits} range")
        self._parts.append(fmt.pack(value))

    def u32(self, value: int, field: str) -> None:
        self._int(_U32, 32, value, field)

    def u64(self, value: int, field: str) -> None:
        self._int(_U64, 64, value, field)

    def f64(self, value: float) -> None:
        self._parts.append(_F64.pack(value))

    def f64s(self, values: Sequence[float], n: int, field: str) -> None:
        """A fixed-size array ``[f64; n]``: exactly ``n`` values, no length."""
        if len(values) != n:
            raise ValueError(f"{field} has {len(values)} values where [f64; {n}] needs {n}")
        self._parts.append(struct.pack(f"<{n}d", *values))

    def f64_vec(self, values: Sequence[float]) -> None:
        """``Vec<f64>``: u64 count, then the values."""
        self._parts.append(_U64.pack(len(values)))
        self._parts.append(struct.pack(f"<{len(values)}d", *values))

    def option(self, value: Any, write_value: Callable[[Any], None]) -> None:
        """``Option<T>``: u8 tag 0 (None) or 1 (Some), then T."""
        if value is None:
            self._parts.append(_U8.pack(0))
        else:
            self._parts.append(_U8.pack(1))
            write_value(value)

    def string(self, value: str) -> None:
        raw = value.encode("utf-8")
        self._parts.append(_U64.pack(len(raw)))
        self._parts.append(raw)

    def header(self, h: Header) -> None:
        self.string(h.robot)
        self.u64(h.tick, "header.tick")
        self.f64(h.t)
        self.u64(h.origin_ns, "header.origin_ns")

    def pose(self, p: Pose, field: str) -> None:
        self.f64s(p.position, 3, f"{field}.position")
        self.f64s(p.orientation, 4, f"{field}.orientation")

    def foot_contact(self, c: FootContact, field: str) -> None:
        self.pose(c.sole, f"{field}.sole")
        self.f64s(c.force, 3, f"{field}.force")
        self.f64s(c.torque, 3, f"{field}.torque")
        self.option(c.cop, lambda cop: self.f64s(cop, 2, f"{field}.cop"))

    def command_kind(self, kind: CommandKind) -> None:
        if type(kind) not in _COMMAND_KIND_VARIANTS:
            raise TypeError(f"{kind!r} is not a CommandKind variant")
        self.u32(_COMMAND_KIND_VARIANTS.index(type(kind)), "kind")
        if isinstance(kind, Steer):
            self.f64(kind.phi)
        elif isinstance(kind, Stride):
            self.f64(kind.stride)
        elif isinstance(kind, FeetDistance):
            self.f64(kind.distance)

    def payload(self) -> bytes:
        return b"".join(self._parts)


def encode_command(command: Command) -> bytes:
    """The payload of ``command``, as ``wpg_common::wire::encode`` writes it."""
    w = _Writer(Command.TYPE_ID)
    w.string(command.robot)
    w.u64(command.id, "id")
    w.command_kind(command.kind)
    return w.payload()


def encode_tick(tick: Tick) -> bytes:
    """The payload of ``tick``, as ``wpg_common::wire::encode`` writes it."""
    w = _Writer(Tick.TYPE_ID)
    w.header(tick.header)
    return w.payload()


def encode_sim_state(state: SimState) -> bytes:
    """The payload of ``state``, as ``wpg_common::wire::encode`` writes it. Arrays may be any
    sequences of floats (numpy arrays too); a fixed-size one of the wrong length raises
    :class:`ValueError` naming the field."""
    w = _Writer(SimState.TYPE_ID)
    w.header(state.header)
    w.pose(state.base, "base")
    w.f64s(state.base_twist, 6, "base_twist")
    w.f64_vec(state.q)
    w.f64_vec(state.q_vel)
    w.f64_vec(state.torque)
    w.f64s(state.com, 3, "com")
    w.f64s(state.com_vel, 3, "com_vel")
    if len(state.feet) != 2:
        raise ValueError(f"feet has {len(state.feet)} contacts where [FootContact; 2] needs 2")
    w.foot_contact(state.feet[0], "feet[0]")
    w.foot_contact(state.feet[1], "feet[1]")
    w.option(state.cop, lambda cop: w.f64s(cop, 2, "cop"))
    w.option(state.fall, w.string)
    return w.payload()


def encode_service_status(status: ServiceStatus) -> bytes:
    """The payload of ``status``, as ``wpg_common::wire::encode`` writes it (a Python service's
    health report, shown by ``wpg status``)."""
    w = _Writer(ServiceStatus.TYPE_ID)
    w.header(status.header)
    w.string(status.service)
    w.f64(status.rate_hz)
    for name in ("last_tick", "lost", "duplicated", "reordered", "late"):
        w.u64(getattr(status, name), name)
    w.f64(status.latency_p50_us)
    w.f64(status.latency_p99_us)
    w.option(status.degraded, w.string)
    return w.payload()


# ---------------------------------------------------------------------------------------------
# JSON view

_ENUM_BASES = (Support, IkStatus, CommandKind, AckOutcome)


def to_json(value: Any) -> Any:
    """The value as ``serde_json`` represents the Rust value: structs as objects in field
    order, unit variants as their name, data variants as ``{name: fields}`` (``Single`` as
    ``{"Single": side}``), sequences and byte strings as lists, ``None`` and non-finite floats
    as ``null``."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, enum.Enum):
        return value.name
    if isinstance(value, Single):
        return {"Single": value.side.name}
    if is_dataclass(value) and not isinstance(value, type):
        body = {f.name: to_json(getattr(value, f.name)) for f in fields(value)}
        if isinstance(value, _ENUM_BASES):
            return {type(value).__name__: body} if body else type(value).__name__
        return body
    if isinstance(value, (tuple, list)):
        return [to_json(v) for v in value]
    if isinstance(value, bytes):
        return list(value)
    return value
