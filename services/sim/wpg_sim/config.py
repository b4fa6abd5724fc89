"""Settings of the simulated robot, read and validated from the project's TOML files.

Three sources:

- the robot config (``config/robots/<robot>.toml``): ``urdf``, ``package_path``,
  ``[frames]``, ``[sole]``, ``[home]``, ``[joints]`` (shared with the Rust services, which
  validate them too) and ``[servo]``, which only this package reads: default ``kp``
  [N·m/rad], ``kd`` [N·m·s/rad] and ``armature`` [kg·m²] of every joint's position servo, and
  ``[servo.joints.<URDF joint name>]`` overrides with any of the same keys. Torque limits are
  the URDF ``effort`` of each joint. The ``urdf`` key and the URDF's collision mesh filenames
  are resource URIs (``package://PKG/...``, ``file://...`` or paths), resolved by
  :func:`wpg_sim.resources.resolve` through ``package_path`` and the environment's package
  search path exactly as the Rust side resolves them.
- the simulation settings (``config/sim.toml``): timestep, integrator, floor, contacts, fall
  criteria, contact measurement threshold.
- optionally a scenario (``config/scenarios/*.toml``): its ``robot`` path, an optional
  ``sim = "path"`` (relative to the scenario file) and ``[[disturbance]]`` pushes with
  ``at_s`` [s], ``duration_s`` [s], ``force_n`` = [fx, fy, fz] [N, world frame] and ``body``
  (URDF link name, default the root link). The scenario's other keys belong to the Rust
  pipeline, which validates them.

Where no sim file is named, the default is ``sim.toml`` in the parent of the robot config's
directory (``config/robots/humanoid28.toml`` -> ``config/sim.toml``).

The URDF as description packages ship it is taken as MuJoCo's importer reads it: a root link
without mass or geometry joined by a ``floating`` joint (the ``world`` link) is no body, that
joint is the free base; ``<mimic>`` tags of movable joints become MuJoCo equality constraints
(q = multiplier·q_master + offset) and such joints have no servo of their own; the tag of a
fixed joint is ignored (a fixed joint does not move). A root ``world`` link joined by any other
joint (a fixed base) is refused. Link inertias that break the triangle inequality (A + B < C of
the principal moments, which MuJoCo refuses) are balanced by MuJoCo's ``balanceinertia`` and
named in :attr:`RobotInfo.unbalanced_inertia`.

Every invalid value raises :class:`ConfigError`, whose message names the file and the dotted
key, e.g. ``config/robots/humanoid28.toml: servo.joints.LKneeSag.kp: -5 is negative``. Unknown
keys in the sections this package owns (``[servo]``, the sim file, ``[[disturbance]]``) are
errors. Only the URDF's XML is read here (joint names, efforts, position and velocity limits,
links); MuJoCo is not needed.
"""

from __future__ import annotations

import math
import os
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .resources import ResourceError, resolve, search_path

__all__ = [
    "ConfigError",
    "ContactSettings",
    "Disturbance",
    "FallCriteria",
    "Frame",
    "JointLimits",
    "JointServo",
    "RobotInfo",
    "SimConfig",
    "SimSettings",
    "default_sim_path",
    "load",
    "load_robot",
    "load_scenario",
    "load_sim_settings",
]

#: URDF joint types the simulator servos (both become MuJoCo hinges).
HINGE_TYPES = ("revolute", "continuous")
#: MuJoCo integrators by their config name.
INTEGRATORS = ("euler", "rk4", "implicit", "implicitfast")
#: Friction cones by their config name.
CONES = ("pyramidal", "elliptic")


class ConfigError(Exception):
    """An invalid or missing setting: ``<file>: <dotted key>: <what is wrong>``.

    ``key`` is ``-`` when the whole file is concerned (unreadable, not TOML).
    """

    def __init__(self, path: Path | str, key: str, message: str):
        self.path = _show(path)
        self.key = key
        self.message = message
        super().__init__(f"{self.path}: {key}: {message}")


def _show(path: Path | str) -> str:
    """A path as the user typed it, with `..` segments folded (scenario-relative paths)."""
    return os.path.normpath(str(path))


# ---------------------------------------------------------------------------------------------
# Settings


@dataclass(frozen=True)
class JointServo:
    """The position servo of one joint: tau = kp (q_ref - q) + kd (qd_ref - qd), clipped to
    [-effort, effort]."""

    name: str  # URDF joint name
    kp: float  # position gain [N·m/rad]
    kd: float  # gain on the velocity error [N·m·s/rad]
    armature: float  # rotor inertia reflected at the joint [kg·m²]
    effort: float  # torque limit, the URDF `effort` [N·m]


@dataclass(frozen=True)
class JointLimits:
    """The limits of one joint as the whole-body IK obeys them (``wpg_model``): the URDF
    ``<limit lower upper velocity>``, replaced key by key by the robot config's
    ``[joints.<URDF joint name>]`` (``lower``, ``upper``, ``velocity``)."""

    lower: float  # lower position limit [rad]; -inf for a continuous joint
    upper: float  # upper position limit [rad]; +inf for a continuous joint
    velocity: float  # velocity limit [rad/s], positive


#: Largest |xyz| component of a frame's offset from its link [m] (as the Rust side).
FRAME_OFFSET_MAX_M = 2.0


@dataclass(frozen=True)
class Frame:
    """A robot-config frame: a URDF link's frame, or a frame fixed to a link at an offset (the
    Rust side's ``wpg_common::config::Frame``). In TOML a link's name, or a table ``{ link =
    "...", xyz = [x, y, z], rpy = [roll, pitch, yaw] }`` (``xyz``, ``rpy`` default to zero): a
    URDF ``<origin>`` in the link frame, R = Rz(yaw) Ry(pitch) Rx(roll)."""

    link: str  # the URDF link the frame is fixed to
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)  # origin in the link frame [m]
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)  # roll, pitch, yaw about the link's
    # fixed x, y, z axes [rad]

    @property
    def is_link(self) -> bool:
        """Whether the frame is its link's own (a zero offset)."""
        return self.xyz == (0.0, 0.0, 0.0) and self.rpy == (0.0, 0.0, 0.0)

    def quat_wxyz(self) -> np.ndarray:
        """The offset's rotation as a unit quaternion [w, x, y, z] (MuJoCo's order)."""
        def half(angle: float, axis: int) -> np.ndarray:
            q = np.zeros(4)
            q[0], q[1 + axis] = math.cos(angle / 2), math.sin(angle / 2)
            return q
        roll, pitch, yaw = self.rpy
        return _qmul(_qmul(half(yaw, 2), half(pitch, 1)), half(roll, 0))


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions [w, x, y, z]."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


@dataclass(frozen=True)
class RobotInfo:
    """What the simulator needs from the robot config and its URDF."""

    path: Path  # the robot config file
    name: str  # robot name
    urdf: Path  # URDF file (the `urdf` URI resolved)
    root_link: str  # the free-floating base: the URDF's root link or its floating joint's child
    links: tuple[str, ...]  # every URDF link name
    joints: tuple[str, ...]  # revolute/continuous joints, URDF element order
    left_sole: Frame  # sole frames: centre of the sole's contact rectangle, z up, x forward
    right_sole: Frame
    sole_length_m: float  # sole contact rectangle, heel to toe [m]
    sole_width_m: float  # sole contact rectangle width [m]
    home: dict[str, float]  # home posture [rad]; joints not listed are at 0; mimic joints at
    # their mimic value
    servos: dict[str, JointServo]  # joint name -> servo, URDF joint order; no mimic joints
    limits: dict[str, JointLimits] = field(default_factory=dict)  # every hinge joint's limits
    search_path: tuple[Path, ...] = ()  # package search path (resources.search_path)
    meshes: dict[str, Path] = field(default_factory=dict)  # collision mesh URI -> its file
    floating_joint: str | None = None  # the URDF's floating joint (the free base), if any
    # mimic joint -> (the joint it follows, multiplier, offset): q = multiplier q_master + offset
    mimic: dict[str, tuple[str, float, float]] = field(default_factory=dict)
    unbalanced_inertia: tuple[str, ...] = ()  # links whose inertia MuJoCo balances


@dataclass(frozen=True)
class ContactSettings:
    """Contact model of every floor and self contact (MuJoCo soft constraints)."""

    condim: int  # 1 frictionless, 3 sliding friction, 4 + torsional, 6 + rolling
    cone: str  # "pyramidal" or "elliptic" friction cone
    timeconst_s: float  # solref[0]: time constant of the contact's spring-damper [s]
    dampratio: float  # solref[1]: its damping ratio [-]
    impratio: float  # ratio of frictional to normal impedance (elliptic cones) [-]
    self_collision: bool  # links collide with each other (MuJoCo skips parent-child pairs)


@dataclass(frozen=True)
class FallCriteria:
    """When the robot counts as fallen (checked at the end of every step() period)."""

    min_base_height_ratio: float  # base above floor < ratio x its height at reset [-]
    max_tilt_deg: float  # base (root link) z axis more than this from vertical [deg]
    non_foot_contact: bool  # any link other than the feet touching the floor


@dataclass(frozen=True)
class SimSettings:
    """The simulation file (``config/sim.toml``)."""

    path: Path
    timestep_s: float  # physics step [s]
    integrator: str  # one of INTEGRATORS
    gravity_mps2: float  # magnitude of gravity, along -z [m/s²]
    solver_iterations: int  # constraint solver iterations per step [count]
    floor_friction: tuple[float, float, float]  # sliding [-], torsional [m], rolling [m]
    contact: ContactSettings
    fall: FallCriteria
    cop_min_force_ratio: float  # a foot's CoP is defined above this x body weight [-]


@dataclass(frozen=True)
class Disturbance:
    """A push: ``force_n`` [N, world frame] at the centre of mass of ``body`` for
    at_s <= t < at_s + duration_s."""

    at_s: float  # start [s, simulation time; 0 = reset]
    duration_s: float  # length [s]
    force_n: tuple[float, float, float]  # world-frame force [N]
    body: str  # URDF link name

    def active(self, t: float) -> bool:
        return self.at_s <= t < self.at_s + self.duration_s


@dataclass(frozen=True)
class SimConfig:
    """Everything a :class:`wpg_sim.physics.Simulator` is built from."""

    robot: RobotInfo
    sim: SimSettings
    disturbances: tuple[Disturbance, ...] = field(default_factory=tuple)
    scenario: Path | None = None  # the scenario file, when loaded from one


# ---------------------------------------------------------------------------------------------
# Typed access to a TOML table with dotted-key errors


_MISSING = object()


class _Table:
    """One TOML table of `path`, under the dotted key `prefix`. Keys read are remembered so
    that `finish()` can reject the others."""

    def __init__(self, path: Path, table: Any, prefix: str = ""):
        self.path = path
        self.prefix = prefix
        if not isinstance(table, dict):
            raise ConfigError(path, prefix or "-", f"expected a table, got {_kind(table)}")
        self.table = table
        self.used: set[str] = set()

    def key(self, k: str) -> str:
        return f"{self.prefix}.{k}" if self.prefix else k

    def error(self, k: str, message: str) -> ConfigError:
        return ConfigError(self.path, self.key(k), message)

    def has(self, k: str) -> bool:
        return k in self.table

    def raw(self, k: str, default: Any = _MISSING) -> Any:
        self.used.add(k)
        if k not in self.table:
            if default is _MISSING:
                raise self.error(k, "missing")
            return default
        return self.table[k]

    def number(self, k: str, default: Any = _MISSING, *, lo: float | None = None,
               hi: float | None = None, positive: bool = False, unit: str = "") -> float:
        """A finite float (TOML integers accepted) within [lo, hi]; `positive` excludes 0."""
        v = self.raw(k, default)
        return _number(self, k, v, lo=lo, hi=hi, positive=positive, unit=unit)

    def integer(self, k: str, default: Any = _MISSING, *, lo: int, hi: int) -> int:
        v = self.raw(k, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(k, f"expected an integer, got {_kind(v)}")
        if not lo <= v <= hi:
            raise self.error(k, f"{v} is outside [{lo}, {hi}]")
        return v

    def boolean(self, k: str, default: Any = _MISSING) -> bool:
        v = self.raw(k, default)
        if not isinstance(v, bool):
            raise self.error(k, f"expected true or false, got {_kind(v)}")
        return v

    def string(self, k: str, default: Any = _MISSING, *, choices: tuple[str, ...] = ()) -> str:
        v = self.raw(k, default)
        if not isinstance(v, str):
            raise self.error(k, f"expected a string, got {_kind(v)}")
        if choices and v not in choices:
            raise self.error(k, f"{v!r} is not one of {', '.join(choices)}")
        return v

    def sub(self, k: str, default: Any = _MISSING) -> "_Table":
        return _Table(self.path, self.raw(k, default), self.key(k))

    def finish(self) -> None:
        """Reject the keys nobody read."""
        unknown = sorted(set(self.table) - self.used)
        if unknown:
            raise self.error(unknown[0], "unknown key")


def _kind(v: Any) -> str:
    if isinstance(v, bool):
        return f"a boolean ({str(v).lower()})"
    if isinstance(v, (int, float)):
        return f"a number ({v})"
    if isinstance(v, str):
        return f"a string ({v!r})"
    if isinstance(v, list):
        return "an array"
    if isinstance(v, dict):
        return "a table"
    return type(v).__name__


def _number(t: _Table, k: str, v: Any, *, lo: float | None = None, hi: float | None = None,
            positive: bool = False, unit: str = "") -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise t.error(k, f"expected a number, got {_kind(v)}")
    v = float(v)
    u = f" {unit}" if unit else ""
    if not math.isfinite(v):
        raise t.error(k, f"{v} is not finite")
    if positive and v <= 0.0:
        raise t.error(k, f"{_fmt(v)}{u} is not positive")
    if lo is not None and v < lo:
        raise t.error(k, f"{_fmt(v)}{u} is negative" if lo == 0.0 else
                      f"{_fmt(v)}{u} is below {_fmt(lo)}{u}")
    if hi is not None and v > hi:
        raise t.error(k, f"{_fmt(v)}{u} is above {_fmt(hi)}{u}")
    return v


def _fmt(v: float) -> str:
    """-5.0 -> "-5", 0.25 -> "0.25"."""
    return str(int(v)) if v.is_integer() and abs(v) < 1e15 else repr(v)


def _read(path: Path) -> dict:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(path, "-", f"cannot read: {e.strerror or e}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(path, "-", f"not valid TOML: {e}") from None


# ---------------------------------------------------------------------------------------------
# URDF


@dataclass(frozen=True)
class _Urdf:
    root_link: str  # the free base (after dropping a `world` link)
    links: tuple[str, ...]
    joints: tuple[str, ...]  # hinge joints in element order
    efforts: dict[str, float]  # servoed (non-mimic) hinges
    limits: dict[str, dict[str, float]]  # hinge -> the <limit> attributes it has, of
    # lower, upper [rad], velocity [rad/s]; continuous joints: velocity only
    continuous: frozenset[str]  # the continuous hinges (no position limits)
    meshes: dict[str, str]  # collision mesh URI -> the dotted key of its first element
    floating_joint: str | None
    mimic: dict[str, tuple[str, float, float]]  # mimic hinge -> (master, multiplier, offset)
    unbalanced_inertia: tuple[str, ...]


def _read_urdf(urdf: Path, robot_path: Path) -> _Urdf:
    """Joint names, efforts, links, collision meshes, free base and mimic joints of the URDF
    (module doc); errors name the robot config's `urdf` key (the file the user can fix) or the
    URDF element."""
    try:
        root = ET.parse(urdf).getroot()
    except OSError as e:
        raise ConfigError(robot_path, "urdf", f"cannot read {_show(urdf)}: {e.strerror or e}") \
            from None
    except ET.ParseError as e:
        raise ConfigError(robot_path, "urdf", f"{_show(urdf)} is not valid XML: {e}") from None
    link_elems = {link.get("name", ""): link for link in root.findall("link")}
    links = tuple(link_elems)
    children, joints, efforts, mimic, limits = set(), [], {}, {}, {}
    # parent link -> [(joint, type, child link)]
    child_joints: dict[str, list[tuple[str, str, str | None]]] = {}
    for j in root.findall("joint"):
        name, kind = j.get("name", ""), j.get("type", "")
        child, parent = j.find("child"), j.find("parent")
        if child is not None:
            children.add(child.get("link"))
        if parent is not None:
            child_joints.setdefault(parent.get("link", ""), []).append(
                (name, kind, None if child is None else child.get("link")))
        if kind in ("fixed", "floating"):
            continue  # a fixed joint's <mimic> is ignored; floating: checked at the root below
        if kind not in HINGE_TYPES:
            raise ConfigError(urdf, f"joint.{name}",
                              f"type {kind!r} is not supported by the simulator "
                              f"({', '.join(HINGE_TYPES)}, fixed, floating at the root)")
        joints.append(name)
        limits[name] = _limit_attributes(urdf, j, name, kind)
        tag = j.find("mimic")
        if tag is not None:
            try:
                mimic[name] = (tag.get("joint", ""), float(tag.get("multiplier", "1")),
                               float(tag.get("offset", "0")))
            except ValueError:
                raise ConfigError(urdf, f"joint.{name}.mimic",
                                  "multiplier and offset must be numbers") from None
            continue  # moved by its equality constraint, no servo: no torque limit needed
        limit = j.find("limit")
        effort = None if limit is None else limit.get("effort")
        try:
            e = float(effort) if effort is not None else math.nan
        except ValueError:
            e = math.nan
        if not (math.isfinite(e) and e > 0.0):
            raise ConfigError(urdf, f"joint.{name}.limit.effort",
                              f"{effort!r}: every servoed joint needs a positive torque limit")
        efforts[name] = e
    for name, (master, _, _) in mimic.items():
        if master not in joints:
            raise ConfigError(urdf, f"joint.{name}.mimic.joint",
                              f"{master!r} is not a revolute or continuous joint of the URDF")
    roots = [link for link in links if link not in children]
    if len(roots) != 1:
        raise ConfigError(urdf, "-", f"expected one root link, found {roots or 'none'}")
    base, floating = roots[0], None
    below = child_joints.get(base, [])
    for parent, js in child_joints.items():
        for name, kind, child in js:
            if kind != "floating":
                continue
            if parent != roots[0]:
                raise ConfigError(urdf, f"joint.{name}",
                                  "a floating joint is the floating base only from the root "
                                  f"link, and its parent `{parent}` is not the root link "
                                  f"`{roots[0]}`")
            if not _massless(link_elems[parent]) or len(below) != 1:
                raise ConfigError(urdf, f"joint.{name}",
                                  "a floating joint is the floating base only from a root "
                                  "link without mass, geometry or other joints, and root link "
                                  f"`{parent}` has " + ("other joints" if _massless(
                                      link_elems[parent]) else "mass or geometry"))
            base, floating = child, name
    if floating is None and base == "world" and below:
        name, kind, _ = below[0]
        raise ConfigError(urdf, f"joint.{name}",
                          f"joint `{name}` ({kind}) attaches the robot to the root link "
                          f"`{base}`, a fixed base: the walking robot needs a free base (make "
                          f"the joint `floating`, or remove `{base}` and the joint)")
    meshes: dict[str, str] = {}
    unbalanced = []
    for lname, elem in link_elems.items():
        for i, col in enumerate(elem.findall("collision")):
            m = col.find("geometry/mesh")
            if m is not None:
                meshes.setdefault(m.get("filename", ""),
                                  f"link.{lname}.collision[{i}].geometry.mesh.filename")
        inertia = elem.find("inertial/inertia")
        if inertia is not None and _breaks_triangle_inequality(inertia):
            unbalanced.append(lname)
    continuous = frozenset(j.get("name", "") for j in root.findall("joint")
                           if j.get("type") == "continuous")
    return _Urdf(base, links, tuple(joints), efforts, limits, continuous, meshes, floating,
                 mimic, tuple(unbalanced))


def _limit_attributes(urdf: Path, joint: ET.Element, name: str,
                      kind: str) -> dict[str, float]:
    """The ``lower``, ``upper`` [rad] and ``velocity`` [rad/s] attributes the ``<limit>`` of
    hinge `joint` has (a continuous joint's position limits are not read: it has none)."""
    limit = joint.find("limit")
    out = {}
    for attr in ("lower", "upper", "velocity") if kind == "revolute" else ("velocity",):
        text = None if limit is None else limit.get(attr)
        if text is None:
            continue
        try:
            v = float(text)
        except ValueError:
            v = math.nan
        if not math.isfinite(v):
            raise ConfigError(urdf, f"joint.{name}.limit.{attr}", f"{text!r} is not a number")
        out[attr] = v
    return out


def _massless(link: ET.Element) -> bool:
    """A link without mass and geometry (the `world` link of description packages)."""
    mass = link.find("inertial/mass")
    try:
        m = 0.0 if mass is None else float(mass.get("value", "0"))
    except ValueError:
        m = math.nan
    return m == 0.0 and link.find("visual") is None and link.find("collision") is None


def _breaks_triangle_inequality(inertia: ET.Element) -> bool:
    """Whether the principal moments of a URDF ``<inertia>`` break A + B >= C (MuJoCo's check,
    which refuses the model unless ``balanceinertia`` is set). Unreadable values are left to
    MuJoCo's parser."""
    try:
        v = {k: float(inertia.get(k, "0")) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")}
    except ValueError:
        return False
    m = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]],
                  [v["ixz"], v["iyz"], v["izz"]]])
    if not np.all(np.isfinite(m)):
        return False
    a, b, c = np.linalg.eigvalsh(m)  # ascending
    return bool(a + b < c)


# ---------------------------------------------------------------------------------------------
# Robot config


def load_robot(path: Path | str) -> RobotInfo:
    """Read the robot config `path`, its URDF and its ``[servo]`` section; resolve the URDF's
    and its collision meshes' URIs (:mod:`wpg_sim.resources`)."""
    path = Path(path)
    top = _Table(path, _read(path))
    name = top.string("name")
    package_path = top.raw("package_path", [])
    if not isinstance(package_path, list) or not all(isinstance(d, str) for d in package_path):
        raise top.error("package_path", f"expected an array of directories (strings), got "
                                        f"{_kind(package_path)}")
    search = tuple(search_path([path.parent / d for d in package_path]))
    try:
        urdf = Path(os.path.normpath(resolve(top.string("urdf"), path.parent, search)))
    except ResourceError as e:
        raise top.error("urdf", str(e)) from None
    info = _read_urdf(urdf, path)
    meshes = {}
    for uri, key in info.meshes.items():
        try:
            meshes[uri] = Path(os.path.normpath(resolve(uri, urdf.parent, search)))
        except ResourceError as e:
            raise ConfigError(urdf, key, str(e)) from None
    frames = top.sub("frames")
    sole_frames = {k: _frame(frames, k, info.links, urdf) for k in ("left_sole", "right_sole")}
    sole = top.sub("sole")
    length = sole.number("length_m", lo=0.01, hi=1.0, unit="m")
    width = sole.number("width_m", lo=0.01, hi=1.0, unit="m")
    home_t = top.sub("home", {})
    home = {}
    for joint in home_t.table:
        if joint not in info.joints:
            raise home_t.error(joint, f"unknown joint (not a revolute joint of {_show(urdf)})")
        home[joint] = home_t.number(joint, unit="rad")
    home.update(_mimic_home(home_t, info.mimic, home))
    servos = _servos(top, info, urdf)
    limits = _limits(top, info, urdf)
    return RobotInfo(
        path=path, name=name, urdf=urdf, root_link=info.root_link, links=info.links,
        joints=info.joints, left_sole=sole_frames["left_sole"],
        right_sole=sole_frames["right_sole"], sole_length_m=length,
        sole_width_m=width, home=home, servos=servos, limits=limits, search_path=search,
        meshes=meshes,
        floating_joint=info.floating_joint, mimic=info.mimic,
        unbalanced_inertia=info.unbalanced_inertia)


def _frame(frames: _Table, k: str, links: tuple[str, ...], urdf: Path) -> Frame:
    """The frame at key `k` of ``[frames]``: a link's name or a ``{ link, xyz, rpy }`` table."""
    v = frames.raw(k)
    if isinstance(v, str):
        t, link, xyz, rpy = None, v, (0.0,) * 3, (0.0,) * 3
    elif isinstance(v, dict):
        t = frames.sub(k)
        link = t.string("link")

        def vector(key: str, bound: float, unit: str) -> tuple[float, float, float]:
            x = t.raw(key, [0.0, 0.0, 0.0])
            if not isinstance(x, list) or len(x) != 3:
                raise t.error(key, f"expected [x, y, z] in {unit}, got {_kind(x)}")
            return tuple(_number(t, f"{key}[{i}]", c, lo=-bound, hi=bound, unit=unit)
                         for i, c in enumerate(x))  # type: ignore[return-value]
        xyz, rpy = vector("xyz", FRAME_OFFSET_MAX_M, "m"), vector("rpy", 2 * math.pi, "rad")
        t.finish()
    else:
        raise frames.error(k, f"expected a URDF link name or a table {{ link, xyz, rpy }}, got "
                              f"{_kind(v)}")
    if link not in links:
        raise (t.error("link", f"{link!r} is not a link of {_show(urdf)}") if t is not None else
               frames.error(k, f"{link!r} is not a link of {_show(urdf)}"))
    return Frame(link=link, xyz=xyz, rpy=rpy)


#: How far ``home.<joint>`` of a mimic joint may be from its mimic value [rad] (as in Rust).
MIMIC_HOME_TOLERANCE = 1e-9


def _mimic_home(home_t: _Table, mimic: dict[str, tuple[str, float, float]],
                home: dict[str, float]) -> dict[str, float]:
    """The home positions of the mimic joints, multiplier q_master + offset down the chains;
    a mimic joint listed in ``[home]`` must be at that value."""
    out: dict[str, float] = {}

    def value(j: str, depth: int = 0) -> float:
        if j not in mimic:
            return home.get(j, 0.0)
        if depth > len(mimic):
            raise home_t.error(j, "the mimic joints form a cycle")
        master, multiplier, offset = mimic[j]
        return multiplier * value(master, depth + 1) + offset

    for j in mimic:
        out[j] = value(j)
        if j in home and abs(home[j] - out[j]) > MIMIC_HOME_TOLERANCE:
            raise home_t.error(j, f"{_fmt(home[j])} rad is not the mimic value {out[j]!r} rad "
                                  f"of the joint it follows ({mimic[j][0]})")
    return out


def _limits(top: _Table, info: _Urdf, urdf: Path) -> dict[str, JointLimits]:
    """Every hinge joint's limits: the URDF's, replaced key by key by ``[joints.<name>]``
    (the Rust side's ``RobotConfig::joints``, which it validates too); a revolute joint
    needs both position limits and every joint a positive velocity limit, from one or the
    other."""
    overrides = top.sub("joints", {})
    for joint in overrides.table:
        if joint not in info.limits:
            raise overrides.error(joint, f"unknown joint (not a revolute joint of {_show(urdf)})")
    out = {}
    for joint, urdf_limits in info.limits.items():
        values = dict(urdf_limits)
        if overrides.has(joint):
            t = overrides.sub(joint)
            unit = {"lower": "rad", "upper": "rad", "velocity": "rad/s"}
            values.update({k: t.number(k, unit=u) for k, u in unit.items() if t.has(k)})
            t.finish()
        continuous = joint in info.continuous
        for k in ("velocity",) if continuous else ("lower", "upper", "velocity"):
            if k not in values:
                raise ConfigError(urdf, f"joint.{joint}.limit.{k}",
                                  f"missing (needed by the simulator's guard, as by the IK; "
                                  f"or set joints.{joint}.{k} in {_show(top.path)})")
        lower = values.get("lower", -math.inf)
        upper = values.get("upper", math.inf)
        velocity = values["velocity"]
        if not lower <= upper:
            raise ConfigError(urdf, f"joint.{joint}.limit",
                              f"lower {_fmt(lower)} rad is above upper {_fmt(upper)} rad")
        if not velocity > 0.0:
            raise ConfigError(urdf, f"joint.{joint}.limit.velocity",
                              f"{_fmt(velocity)} rad/s is not positive")
        out[joint] = JointLimits(lower=lower, upper=upper, velocity=velocity)
    return out


_SERVO_KEYS = {
    # key: unit -- every key is finite and >= 0, kp > 0 (a position servo needs stiffness).
    "kp": "N·m/rad",
    "kd": "N·m·s/rad",
    "armature": "kg·m²",
}


def _servo_number(t: "_Table", k: str, unit: str) -> float:
    return t.number(k, lo=0.0, positive=(k == "kp"), unit=unit)


def _servos(top: _Table, info: _Urdf, urdf: Path) -> dict[str, JointServo]:
    if not top.has("servo"):
        raise top.error("servo", "missing: the simulator needs the joints' servo gains "
                                 "(kp [N·m/rad], kd [N·m·s/rad], armature [kg·m²])")
    servo = top.sub("servo")
    default = {k: _servo_number(servo, k, u) for k, u in _SERVO_KEYS.items()}
    overrides = servo.sub("joints", {})
    per_joint: dict[str, dict[str, float]] = {}
    for joint in overrides.table:
        if joint in info.mimic:
            raise overrides.error(joint, f"a mimic joint of {info.mimic[joint][0]!r}: moved by "
                                         "its equality constraint, it has no servo")
        if joint not in info.efforts:
            raise overrides.error(
                joint, f"unknown joint (the servoed joints of {_show(urdf)} are "
                       f"{', '.join(info.efforts)})")
        t = overrides.sub(joint)
        per_joint[joint] = {k: _servo_number(t, k, u) for k, u in _SERVO_KEYS.items() if t.has(k)}
        t.finish()
    overrides.finish()
    servo.finish()
    return {
        j: JointServo(name=j, effort=e, **{**default, **per_joint.get(j, {})})
        for j, e in info.efforts.items()
    }


# ---------------------------------------------------------------------------------------------
# Sim file


def default_sim_path(robot_path: Path | str) -> Path:
    """``sim.toml`` in the parent of the robot config's directory."""
    return Path(os.path.normpath(Path(robot_path).parent / ".." / "sim.toml"))


def load_sim_settings(path: Path | str) -> SimSettings:
    """Read and validate the simulation file `path` (layout: ``config/sim.toml``)."""
    path = Path(path)
    top = _Table(path, _read(path))

    physics = top.sub("physics")
    timestep = physics.number("timestep_s", positive=True, hi=0.01, unit="s")
    integrator = physics.string("integrator", choices=INTEGRATORS)
    gravity = physics.number("gravity_mps2", lo=0.0, hi=100.0, unit="m/s²")
    iterations = physics.integer("solver_iterations", lo=1, hi=10_000)
    physics.finish()

    floor = top.sub("floor")
    friction = (floor.number("friction", positive=True, hi=10.0),
                floor.number("torsional_friction_m", lo=0.0, hi=1.0, unit="m"),
                floor.number("rolling_friction_m", lo=0.0, hi=1.0, unit="m"))
    floor.finish()

    c = top.sub("contact")
    condim = c.integer("condim", lo=1, hi=6)
    if condim not in (1, 3, 4, 6):
        raise c.error("condim", f"{condim} is not one of 1, 3, 4, 6")
    contact = ContactSettings(
        condim=condim,
        cone=c.string("cone", choices=CONES),
        timeconst_s=c.number("timeconst_s", positive=True, hi=1.0, unit="s"),
        dampratio=c.number("dampratio", positive=True, hi=10.0),
        impratio=c.number("impratio", lo=1.0, hi=1000.0),
        self_collision=c.boolean("self_collision"),
    )
    if contact.timeconst_s < 2.0 * timestep:
        # MuJoCo silently clamps solref[0] to 2 timesteps: say so rather than run another value.
        raise c.error("timeconst_s", f"{_fmt(contact.timeconst_s)} s is below 2 physics "
                                     f"timesteps ({_fmt(2.0 * timestep)} s)")
    c.finish()

    f = top.sub("fall")
    fall = FallCriteria(
        min_base_height_ratio=f.number("min_base_height_ratio", lo=0.0, hi=1.0),
        max_tilt_deg=f.number("max_tilt_deg", positive=True, hi=180.0, unit="deg"),
        non_foot_contact=f.boolean("non_foot_contact"),
    )
    f.finish()

    m = top.sub("measure")
    cop_ratio = m.number("cop_min_force_ratio", lo=0.0, hi=1.0)
    m.finish()
    top.finish()
    return SimSettings(path=path, timestep_s=timestep, integrator=integrator,
                       gravity_mps2=gravity, solver_iterations=iterations,
                       floor_friction=friction, contact=contact, fall=fall,
                       cop_min_force_ratio=cop_ratio)


# ---------------------------------------------------------------------------------------------
# Disturbances, scenario, whole config


def _disturbances(path: Path, entries: Any, robot: RobotInfo) -> tuple[Disturbance, ...]:
    if not isinstance(entries, list):
        raise ConfigError(path, "disturbance",
                          f"expected an array of tables ([[disturbance]]), got {_kind(entries)}")
    out = []
    for i, entry in enumerate(entries):
        t = _Table(path, entry, f"disturbance[{i}]")
        at = t.number("at_s", lo=0.0, unit="s")
        duration = t.number("duration_s", positive=True, unit="s")
        force = t.raw("force_n")
        if not isinstance(force, list) or len(force) != 3:
            raise t.error("force_n", f"expected [fx, fy, fz] in N, got {_kind(force)}"
                          + (f" of {len(force)}" if isinstance(force, list) else ""))
        fxyz = tuple(_number(t, f"force_n[{k}]", v, unit="N") for k, v in enumerate(force))
        body = t.string("body", robot.root_link)
        if body not in robot.links:
            raise t.error("body", f"{body!r} is not a link of {_show(robot.urdf)}")
        t.finish()
        out.append(Disturbance(at_s=at, duration_s=duration, force_n=fxyz, body=body))
    return tuple(out)


def load(robot: Path | str, sim: Path | str | None = None,
         disturbances: tuple[Disturbance, ...] = ()) -> SimConfig:
    """The config of the robot file `robot` with the sim file `sim` (default:
    :func:`default_sim_path`) and the given disturbances."""
    info = load_robot(robot)
    settings = load_sim_settings(sim if sim is not None else default_sim_path(robot))
    for i, d in enumerate(disturbances):
        if d.body not in info.links:
            raise ConfigError("<disturbances>", f"disturbance[{i}].body",
                              f"{d.body!r} is not a link of {_show(info.urdf)}")
    return SimConfig(robot=info, sim=settings, disturbances=tuple(disturbances))


def load_scenario(path: Path | str, robot: Path | str | None = None,
                  sim: Path | str | None = None) -> SimConfig:
    """The config of a scenario file: its ``robot`` (or `robot`, a robot config that replaces
    it, as ``wpg sim --scenario S --robot R`` does), its ``sim`` (relative to the scenario;
    default :func:`default_sim_path` of the robot; `sim` replaces both) and its
    ``[[disturbance]]`` entries. The scenario's other keys are the Rust pipeline's and are not
    checked here."""
    path = Path(path)
    top = _Table(path, _read(path))
    robot_path = Path(os.path.normpath(path.parent / top.string("robot")))
    if robot is not None:
        robot_path = Path(robot)
    sim_key = top.string("sim", None) if top.has("sim") else None
    sim_path = (Path(sim) if sim is not None else
                Path(os.path.normpath(path.parent / sim_key)) if sim_key is not None
                else default_sim_path(robot_path))
    info = load_robot(robot_path)
    settings = load_sim_settings(sim_path)
    pushes = _disturbances(path, top.raw("disturbance", []), info)
    return SimConfig(robot=info, sim=settings, disturbances=pushes, scenario=path)
