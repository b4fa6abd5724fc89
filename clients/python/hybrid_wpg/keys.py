"""Every Zenoh key expression of hybrid-wpg, as ``common/src/keys.rs`` builds them.

Layout: ``wpg/{robot}/{service}/{topic}``. The test suite parses ``keys.rs`` and checks every
constant and function here against it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Optional, Tuple

#: Root segment of every key.
ROOT = "wpg"

#: The four gait services, in data-flow order (the ``{service}`` segment).
PIPELINE: Tuple[str, ...] = ("footstep", "sync", "lateral", "wbik")
#: Every ``{service}`` segment: the pipeline, the external tick source and the simulated robot
#: (or a real robot's driver), in the order of ``Service`` in keys.rs.
SERVICES: Tuple[str, ...] = PIPELINE + ("clock", "sim")

_ROBOT_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")


class BadRobotName(ValueError):
    """A robot name that cannot be a key segment."""

    def __init__(self, name: str) -> None:
        self.name = name
        super().__init__(
            f"robot name {name!r} is not a valid key segment: use 1-64 characters from "
            "[A-Za-z0-9_-]"
        )


def check_robot(robot: str) -> str:
    """Return ``robot`` if it can be used as the ``{robot}`` segment, else raise
    :class:`BadRobotName`."""
    if not _ROBOT_NAME.fullmatch(robot):
        raise BadRobotName(robot)
    return robot


@dataclass(frozen=True)
class Topic:
    """One topic: the service that publishes it, its last segment and its message type."""

    service: str
    name: str
    #: Name of the message type (a class of :mod:`hybrid_wpg.wire`).
    message: str

    def key(self, robot: str) -> str:
        """The key expression of this topic for ``robot``."""
        return f"{ROOT}/{robot}/{self.service}/{self.name}"


#: External ticks (simulator → footstep); ``Tick``.
CLOCK = Topic("clock", "tick", "Tick")
#: Gait commands (teleop, scripts → footstep); ``Command``.
COMMAND = Topic("footstep", "cmd", "Command")
#: Command acknowledgements (footstep → clients); ``CommandAck``.
ACK = Topic("footstep", "ack", "CommandAck")
#: Sagittal state and ZMP plan (footstep → sync); ``GaitState``.
GAIT_STATE = Topic("footstep", "state", "GaitState")
#: Preview window and sagittal reference (sync → lateral); ``LateralInput``.
PREVIEW = Topic("sync", "preview", "LateralInput")
#: Full Cartesian reference (lateral → wbik, users); ``CartesianRef``.
REFERENCE = Topic("lateral", "reference", "CartesianRef")
#: Joint positions and base pose (wbik → robot, simulator, users); ``JointState``.
JOINTS = Topic("wbik", "joints", "JointState")
#: Joint names and tick period (wbik, queryable); ``RobotInfo``.
ROBOT_INFO = Topic("wbik", "info", "RobotInfo")
#: Footstep generator state after each tick, to resume after a restart; ``Snapshot``.
SNAPSHOT = Topic("footstep", "snapshot", "Snapshot")
#: Measured state of the robot after each tick's joints were applied (simulator or robot
#: driver → gait, users); ``SimState``.
SIM_STATE = Topic("sim", "state", "SimState")

#: Every data topic (the per-service ``status`` topics and liveliness tokens come on top).
ALL_TOPICS: Tuple[Topic, ...] = (
    CLOCK, COMMAND, ACK, GAIT_STATE, PREVIEW, REFERENCE, JOINTS, ROBOT_INFO, SNAPSHOT, SIM_STATE
)


def status(robot: str, service: str) -> str:
    """Health report of ``service`` (about 1 Hz); ``ServiceStatus``."""
    return f"{ROOT}/{robot}/{service}/status"


def status_all(robot: str) -> str:
    """Every service's status key of ``robot``."""
    return f"{ROOT}/{robot}/*/status"


def alive(robot: str, service: str) -> str:
    """Liveliness token announcing that ``service`` runs for ``robot`` (``robot`` may be ``*``)."""
    return f"{ROOT}/{robot}/alive/{service}"


def alive_all(robot: str) -> str:
    """All liveliness tokens of ``robot``."""
    return f"{ROOT}/{robot}/alive/*"


def lease(robot: str, holder: str) -> str:
    """Liveliness token of an operator holding ``robot``'s walk (the deadman's lease), and the
    key of its heartbeat (an empty put every 100 ms)."""
    return f"{ROOT}/{robot}/lease/{holder}"


def lease_all(robot: str) -> str:
    """All walk leases of ``robot``."""
    return f"{ROOT}/{robot}/lease/*"


def service_of_alive_key(key: str) -> Optional[str]:
    """The service named by a liveliness key, if it is one of ours."""
    parts = key.split("/")
    if len(parts) == 4 and parts[0] == ROOT and parts[2] == "alive" and parts[3] in SERVICES:
        return parts[3]
    return None


def robot_of_key(key: str) -> Optional[str]:
    """The ``{robot}`` segment of one of our keys."""
    parts = key.split("/")
    if len(parts) >= 3 and parts[0] == ROOT:
        return parts[1]
    return None
