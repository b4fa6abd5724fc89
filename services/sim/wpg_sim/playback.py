"""Open-loop playback of the generator's ``joints.csv`` on the simulated robot.

Input (written by ``wpg sim --ik --out DIR``): ``joints.csv`` with the columns
``tick,t,x,y,z,qx,qy,qz,qw,<one per joint, URDF names>,err_feet,err_com,err_waist,err_torso,
err_posture``. The base pose of tick 0 places the robot (the IK puts the soles on z = 0); the
later base poses are not used. Joint columns are matched to the model by name. Every tick k
servos the joints to ``q_k`` moving on at ``qd_ref = (q_k - q_{k-1}) / period`` (0 at tick 0)
over one tick period (:meth:`Simulator.step`, :class:`JointFollower`), the joint velocity the
networked IK publishes.

Optional reference, ``trajectory.csv`` (same run): its ``step``, ``heading`` [rad] and
``com_x, com_y, com_z`` [m] columns give the step number of a fall and the final CoM and heading
errors; its ``zmp_ref_x, zmp_ref_y`` [m] columns, when present, the measured CoP's distance from
the reference ZMP.

Output, ``sim.csv``, one row per played tick k, the state measured at the *end* of tick k's
period (``t = t_k + period``), SI units, world frame:

    tick, t                      tick number, measurement time [s]
    x, y, z, qx, qy, qz, qw      base (root link) position [m] and orientation quaternion
    vx, vy, vz, wx, wy, wz       base linear [m/s] and angular [rad/s] velocity, world frame
    com_x, com_y, com_z          whole-body CoM [m]
    com_vx, com_vy, com_vz       its velocity [m/s]
    lfoot_x, lfoot_y, lfoot_z    left sole frame origin [m]
    lfoot_yaw                    its heading [rad]
    lfoot_fx, lfoot_fy, lfoot_fz floor force on the left foot [N]
    lfoot_tx, lfoot_ty, lfoot_tz its torque about the left sole frame origin [N·m]
    lfoot_cop_x, lfoot_cop_y     left foot CoP on the floor [m] (empty below the threshold)
    rfoot_...                    the same for the right foot
    cop_x, cop_y                 CoP of all floor contacts (= ZMP) [m] (empty when airborne)
    tilt                         base (root link) tilt from the vertical [rad]
    q_err_max                    largest |q - q_target| over the joints [rad]
    fallen                       0 upright, 1 fallen (sticky)

Verdict: upright to the end or fallen (when, tick, step of the reference, why); the CoM and
heading errors against the reference at the end (or at the fall); the first time the CoM was
more than ``DRIFT_M`` off the reference horizontally; the measured CoP against the reference ZMP;
the smallest margin of the measured CoP (the ZMP on flat ground) inside the support polygon,
the convex hull of the sole rectangles of the feet in contact (those whose CoP is defined), and
how many ticks it was outside; in single support (one foot carrying ``SINGLE_SUPPORT`` of the
load), how often the stance
foot's CoP is on its sole's edge and how far the sole tilts (the foot tipping over an edge:
the reference asks for more ankle torque than the sole can take); the largest base tilt; the worst joint
tracking error, |q - q_target| at the end of tick k's period, q_target = q_k + qd_ref·period the
servo target of that instant.
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

if TYPE_CHECKING:  # no MuJoCo import here: the renderer's GL backend is chosen first
    from .physics import MeasuredState, Simulator

__all__ = ["JointFollower", "JointsFile", "PlaybackError", "Reference", "SIM_CSV_HEADER",
           "Verdict", "play", "polygon_margin", "read_joints", "read_trajectory", "row",
           "support_polygon"]

_FOOT = ("x", "y", "z", "yaw", "fx", "fy", "fz", "tx", "ty", "tz", "cop_x", "cop_y")
#: Columns of sim.csv.
SIM_CSV_HEADER: tuple[str, ...] = (
    "tick", "t", "x", "y", "z", "qx", "qy", "qz", "qw", "vx", "vy", "vz", "wx", "wy", "wz",
    "com_x", "com_y", "com_z", "com_vx", "com_vy", "com_vz",
    *(f"lfoot_{c}" for c in _FOOT), *(f"rfoot_{c}" for c in _FOOT),
    "cop_x", "cop_y", "tilt", "q_err_max", "fallen",
)
_JOINTS_LEAD = ("tick", "t", "x", "y", "z", "qx", "qy", "qz", "qw")


class PlaybackError(Exception):
    """An unreadable or inconsistent input file."""


@dataclass(frozen=True)
class JointsFile:
    """``joints.csv``, joints reordered to the simulator's order."""

    path: Path
    tick: np.ndarray  # (N,) tick numbers
    t: np.ndarray  # (N,) generator time [s]
    base: np.ndarray  # (N, 7) base pose [x, y, z, qx, qy, qz, qw]
    q: np.ndarray  # (N, n) joint positions [rad], Simulator.joint_names order
    period: float  # tick period [s]


@dataclass(frozen=True)
class Reference:
    """The columns of ``trajectory.csv`` the verdict compares with, indexed by tick."""

    path: Path
    step: dict[int, int]  # tick -> step number
    heading: dict[int, float]  # tick -> heading [rad]
    com: dict[int, np.ndarray]  # tick -> reference CoM [m]
    zmp: dict[int, np.ndarray]  # tick -> reference ZMP, world xy [m] (empty if not in the file)


def _rows(path: Path) -> tuple[list[str], list[list[str]]]:
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except OSError as e:
        raise PlaybackError(f"{path}: cannot read: {e.strerror or e}") from None
    if len(rows) < 2:
        raise PlaybackError(f"{path}: no data rows")
    return rows[0], rows[1:]


def _floats(path: Path, rows: list[list[str]], cols: list[int], header: list[str]) -> np.ndarray:
    try:
        return np.array([[float(r[c]) for c in cols] for r in rows], dtype=float)
    except (ValueError, IndexError):
        for i, r in enumerate(rows):
            for c in cols:
                try:
                    float(r[c])
                except (ValueError, IndexError):
                    what = repr(r[c]) if c < len(r) else "missing"
                    raise PlaybackError(f"{path}: row {i + 2}, column {header[c]}: {what} is "
                                        "not a number") from None
        raise


def read_joints(path: Path | str, joint_names: tuple[str, ...]) -> JointsFile:
    """Read ``joints.csv``; its joint columns must be exactly `joint_names` (any order)."""
    path = Path(path)
    header, rows = _rows(path)
    if tuple(header[:len(_JOINTS_LEAD)]) != _JOINTS_LEAD:
        raise PlaybackError(f"{path}: the header must start with {','.join(_JOINTS_LEAD)}")
    # The IK's error columns (err_feet, err_com, ...) are not joints.
    names = [h for h in header[len(_JOINTS_LEAD):] if not h.startswith("err_")]
    missing = [n for n in joint_names if n not in names]
    extra = [n for n in names if n not in joint_names]
    if missing or extra:
        raise PlaybackError(
            f"{path}: its joint columns do not match the robot model"
            + (f"; missing: {', '.join(missing)}" if missing else "")
            + (f"; not in the model: {', '.join(extra)}" if extra else ""))
    col = {h: i for i, h in enumerate(header)}
    data = _floats(path, rows, [col[h] for h in _JOINTS_LEAD], header)
    q = _floats(path, rows, [col[n] for n in joint_names], header)
    tick, t = data[:, 0], data[:, 1]
    if len(rows) < 2:
        raise PlaybackError(f"{path}: needs at least two ticks")
    if np.any(np.diff(tick) != 1):
        raise PlaybackError(f"{path}: the ticks are not consecutive")
    period = float(t[1] - t[0])
    if not period > 0 or np.abs(np.diff(t) - period).max() > 1e-6:
        raise PlaybackError(f"{path}: the tick times are not evenly spaced")
    return JointsFile(path=path, tick=tick.astype(int), t=t, base=data[:, 2:9], q=q,
                      period=period)


def read_trajectory(path: Path | str) -> Reference:
    """Read the reference columns of ``trajectory.csv``."""
    path = Path(path)
    header, rows = _rows(path)
    need = ("tick", "step", "heading", "com_x", "com_y", "com_z")
    col = {h: i for i, h in enumerate(header)}
    missing = [h for h in need if h not in col]
    if missing:
        raise PlaybackError(f"{path}: missing columns {', '.join(missing)}")
    v = _floats(path, rows, [col[h] for h in need], header)
    ticks = v[:, 0].astype(int)
    zmp = {}
    if "zmp_ref_x" in col and "zmp_ref_y" in col:
        z = _floats(path, rows, [col["zmp_ref_x"], col["zmp_ref_y"]], header)
        zmp = {int(k): p for k, p in zip(ticks, z)}
    return Reference(
        path=path,
        step={int(k): int(s) for k, s in zip(ticks, v[:, 1])},
        heading={int(k): float(h) for k, h in zip(ticks, v[:, 2])},
        com={int(k): c for k, c in zip(ticks, v[:, 3:6])},
        zmp=zmp,
    )


@dataclass(frozen=True)
class Verdict:
    """What the playback showed."""

    ticks: int  # ticks played
    complete: bool  # every tick of the file was played (no fall, no end time)
    period: float  # tick period [s]
    end_time: float  # time of the last measurement [s]
    wall_s: float  # wall-clock time of the simulation [s]
    fallen: bool
    fall_reason: str | None
    fall_tick: int | None  # tick whose period ended fallen
    fall_time: float | None  # [s]
    fall_step: int | None  # step number of the reference at the fall tick
    com_error: np.ndarray | None  # (3,) measured minus reference CoM at the end or the fall [m]
    max_com_error: float | None  # largest horizontal CoM error while upright [m]
    drift_threshold: float  # horizontal CoM error that counts as leaving the reference [m]
    drift_time: float | None  # first time the CoM error exceeded it [s]
    drift_tick: int | None
    drift_step: int | None
    zmp_rms: float | None  # RMS distance of the measured CoP from the reference ZMP [m]
    zmp_max: float | None  # its largest value [m], both while upright with a defined CoP
    support_margin: float | None  # smallest margin of the CoP inside the support polygon [m]
    support_margin_tick: int | None  # where (tick)
    support_outside: int  # ticks with the CoP outside the support polygon
    support_ticks: int  # ticks with a CoP and a support polygon, while upright
    edge_fraction: float  # share of single-support ticks with the stance foot's CoP on its edge
    max_stance_tilt: float  # largest tilt of the stance foot's sole in single support [rad]
    heading_error: float | None  # base yaw minus reference heading, same instant [rad], wrapped
    max_tilt: float  # largest base tilt while upright [rad]
    worst_joint_error: float  # largest |q - q_ref| while upright [rad]
    worst_joint: str  # its joint
    worst_joint_time: float  # and when [s]

    def lines(self) -> list[str]:
        """The human-readable verdict."""
        out = []
        if self.fallen:
            step = f", step {self.fall_step}" if self.fall_step is not None else ""
            out.append(f"FELL at t = {self.fall_time:.2f} s (tick {self.fall_tick}{step}): "
                       f"{self.fall_reason}")
        elif self.complete:
            out.append(f"UPRIGHT: walked to the end ({self.ticks} ticks, t = "
                       f"{self.end_time:.2f} s)")
        else:
            out.append(f"UPRIGHT until the requested end ({self.ticks} ticks, t = "
                       f"{self.end_time:.2f} s)")
        if self.com_error is not None:
            e = self.com_error
            when = "at the fall" if self.fallen else "at the end"
            out.append(f"  CoM error vs reference {when}: {np.linalg.norm(e):.4f} m (horizontal "
                       f"{np.linalg.norm(e[:2]):.4f} m, vertical {e[2]:+.4f} m)")
            out.append(f"  heading error {when}: {math.degrees(self.heading_error):+.2f} deg")
            if self.drift_time is not None:
                out.append(f"  CoM first more than {self.drift_threshold:g} m off the reference "
                           f"at t = {self.drift_time:.2f} s (tick {self.drift_tick}, step "
                           f"{self.drift_step})")
            else:
                out.append(f"  CoM within {self.drift_threshold:g} m of the reference while "
                           f"upright (max {self.max_com_error:.4f} m)")
        else:
            out.append("  final CoM and heading errors: no reference (--trajectory)")
        if self.zmp_rms is not None:
            out.append(f"  measured CoP vs reference ZMP: RMS {self.zmp_rms:.4f} m, max "
                       f"{self.zmp_max:.4f} m")
        if self.support_margin is not None:
            out.append(f"  measured CoP (ZMP) in the support polygon of the soles in contact: "
                       f"min margin {1000 * self.support_margin:+.1f} mm (tick "
                       f"{self.support_margin_tick}), outside {self.support_outside} of "
                       f"{self.support_ticks} ticks")
        out.append(f"  single support: the stance foot's CoP on its sole's edge (within "
                   f"{EDGE_M * 1000:g} mm) {100 * self.edge_fraction:.0f} % of the time, the sole "
                   f"tilted up to {math.degrees(self.max_stance_tilt):.2f} deg")
        out.append(f"  max base tilt: {math.degrees(self.max_tilt):.2f} deg")
        out.append(f"  worst joint tracking error: {math.degrees(self.worst_joint_error):.3f} deg "
                   f"({self.worst_joint} at t = {self.worst_joint_time:.2f} s)")
        out.append(f"  simulated {self.end_time:.2f} s in {self.wall_s:.2f} s wall "
                   f"({self.end_time / max(self.wall_s, 1e-9):.1f}x real time)")
        return out


class JointFollower:
    """The per-tick rule of playback and of the service (module doc): the joints of one tick
    after the other, each servoed for one period as q_k moving at (q_k − q_{k−1}) / period; the
    first one also places the robot (base pose and joints)."""

    def __init__(self, sim: Simulator, period: float) -> None:
        self.sim = sim
        self.period = period
        self.q_prev: np.ndarray | None = None

    def tick(self, base_pose, q: np.ndarray) -> tuple[MeasuredState, np.ndarray]:
        """Apply the joints ``q`` [rad] (simulator order) of the next tick; the measured state
        at the end of the period and |q − q_target| per joint [rad], q_target the servo target
        at that instant. ``base_pose`` [x, y, z, qx, qy, qz, qw] places the robot on the first
        tick only."""
        if self.q_prev is None:
            self.sim.reset(base_pose, q)
            qd = np.zeros_like(q)
        else:
            qd = (q - self.q_prev) / self.period
        self.q_prev = q
        s = self.sim.step(q, qd, self.period)
        return s, np.abs(s.q - (q + qd * self.period))


def row(tick: int, s: MeasuredState, q_err: float) -> list:
    """One ``sim.csv`` row (header :data:`SIM_CSV_HEADER`) for tick ``tick``: the state ``s``
    and the largest joint error ``q_err`` [rad]."""
    def feet(f):
        return [*f.position, f.yaw, *f.force, *f.torque, *f.cop]
    vals = [*s.base_position, *s.base_orientation, *s.base_linear_velocity,
            *s.base_angular_velocity, *s.com, *s.com_velocity, *feet(s.left), *feet(s.right),
            *s.cop, s.tilt, q_err]
    return [tick, repr(round(s.time, 9))] + ["" if math.isnan(v) else repr(float(v))
                                             for v in vals] + [int(s.fallen)]


DRIFT_M = 0.05  # default horizontal CoM error that counts as leaving the reference [m]
EDGE_M = 0.005  # the stance foot's CoP this close to its sole's border: on the edge [m]
SINGLE_SUPPORT = 0.9  # a foot carrying this share of the floor's normal force is the stance foot


def _sole_axes(foot) -> tuple[np.ndarray, np.ndarray]:
    """The sole frame's x and y axes in world (rotation matrix columns of its quaternion)."""
    x, y, z, w = foot.orientation
    ax = np.array([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)])
    ay = np.array([2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)])
    return ax, ay


def _margin(foot, length: float, width: float) -> float:
    """Distance of the foot's CoP inside its sole rectangle [m] (negative outside)."""
    ax, ay = _sole_axes(foot)
    d = np.array([foot.cop[0], foot.cop[1], 0.0]) - foot.position
    return min(length / 2 - abs(float(d @ ax)), width / 2 - abs(float(d @ ay)))


def support_polygon(feet, length: float, width: float) -> np.ndarray:
    """Convex hull, counter-clockwise (k, 2) [m], of the floor projections of the sole
    rectangles (`length` x `width` [m], centred on the sole frames) of `feet`."""
    corners = []
    for foot in feet:
        ax, ay = _sole_axes(foot)
        for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
            corners.append((foot.position + sx * length / 2 * ax + sy * width / 2 * ay)[:2])
    pts = sorted(map(tuple, corners))
    if len(pts) < 3:
        return np.array(pts)

    def half(points):
        out: list[tuple[float, float]] = []
        for p in points:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (p[1] - out[-2][1]) -
                                     (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(reversed(pts))  # Andrew's monotone chain
    return np.array(lower[:-1] + upper[:-1])


def polygon_margin(point: np.ndarray, polygon: np.ndarray) -> float:
    """Signed distance [m] of `point` (2,) inside the convex counter-clockwise `polygon`
    (k, 2): the distance to its border, negative outside."""
    a, b = polygon, np.roll(polygon, -1, axis=0)
    edge = b - a
    length = np.hypot(edge[:, 0], edge[:, 1])
    rel = point - a
    inward = (edge[:, 0] * rel[:, 1] - edge[:, 1] * rel[:, 0]) / length
    if np.all(inward >= 0):
        return float(inward.min())
    t = np.clip(np.einsum("ij,ij->i", rel, edge) / length ** 2, 0.0, 1.0)
    return -float(np.hypot(*(rel - t[:, None] * edge).T).min())


def play(sim: Simulator, joints: JointsFile, reference: Reference | None = None,
         out: Path | str | None = None, after_fall_s: float = 0.0,
         start_s: float | None = None, end_s: float | None = None,
         on_state: Callable[[int, MeasuredState], None] | None = None,
         drift_m: float = DRIFT_M) -> Verdict:
    """Play `joints` open loop from a reset at its first tick; write ``sim.csv`` to `out`.

    Stops `after_fall_s` [s] after a fall (0: at the fall) or at the end of the file, or at
    generator time `end_s`. The ticks before `start_s` are simulated but not written or passed
    to `on_state(tick, state)`, which is called after every later tick.
    """
    f = None
    writer = None
    if out is not None:
        f = open(out, "w", newline="", encoding="utf-8")
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(SIM_CSV_HEADER)
    try:
        return _play(sim, joints, reference, writer, after_fall_s, start_s, end_s, on_state,
                     drift_m)
    finally:
        if f is not None:
            f.close()


def _play(sim, joints, reference, writer, after_fall_s, start_s, end_s, on_state,
          drift_m) -> Verdict:
    names = sim.joint_names
    dt = joints.period
    follower = JointFollower(sim, dt)
    t0 = joints.t[0]
    wall = time.perf_counter()
    fall_tick = fall_time = None
    stop_after = None
    max_tilt = worst = 0.0
    worst_joint, worst_time = names[0], 0.0
    ticks = 0
    s = None
    max_com = 0.0
    drift_tick = drift_time = None
    at_fall = None
    zmp_err: list[float] = []
    single = on_edge = 0
    stance_tilt = 0.0
    support_min = support_tick = None
    outside = support_ticks = 0
    length, width = sim.cfg.robot.sole_length_m, sim.cfg.robot.sole_width_m
    for k in range(len(joints.tick)):
        tick, q_ref = int(joints.tick[k]), joints.q[k]
        if end_s is not None and joints.t[k] >= end_s - 1e-9:
            break
        s, err = follower.tick(joints.base[k], q_ref)
        ticks += 1
        j = int(np.argmax(err))
        if not s.fallen:
            if err[j] > worst:
                worst, worst_joint, worst_time = float(err[j]), names[j], t0 + s.time
            max_tilt = max(max_tilt, s.tilt)
            total = s.left.normal_force + s.right.normal_force
            loaded = [f for f in (s.left, s.right) if not math.isnan(f.cop[0])]
            if loaded and not math.isnan(s.cop[0]):
                m = polygon_margin(s.cop, support_polygon(loaded, length, width))
                support_ticks += 1
                outside += m < 0
                if support_min is None or m < support_min:
                    support_min, support_tick = m, tick
            for f in (s.left, s.right):
                if total > 0 and f.normal_force >= SINGLE_SUPPORT * total:
                    single += 1
                    on_edge += _margin(f, length, width) < EDGE_M
                    x, y = f.orientation[0], f.orientation[1]
                    stance_tilt = max(stance_tilt, math.acos(min(1.0, 1 - 2 * (x * x + y * y))))
            if reference is not None and tick in reference.com:
                e = float(np.hypot(*(s.com[:2] - reference.com[tick][:2])))
                max_com = max(max_com, e)
                if e > drift_m and drift_tick is None:
                    drift_tick, drift_time = tick, t0 + s.time
                if tick in reference.zmp and not math.isnan(s.cop[0]):
                    zmp_err.append(float(np.hypot(*(s.cop - reference.zmp[tick]))))
        elif fall_tick is None:
            fall_tick, fall_time, at_fall = tick, t0 + s.time, s
            stop_after = s.time + after_fall_s
        if start_s is None or joints.t[k] >= start_s - 1e-9:
            if writer is not None:
                writer.writerow(row(tick, s, float(err[j])))
            if on_state is not None:
                on_state(tick, s)
        if stop_after is not None and s.time >= stop_after - 1e-9:
            break
    wall = time.perf_counter() - wall
    if s is None:
        raise PlaybackError(f"{joints.path}: no tick to play before {end_s} s")
    com_error = heading_error = None
    fall_step = None
    # Errors at the end of the walk, or at the fall.
    last, at = (int(joints.tick[ticks - 1]), s) if fall_tick is None else (fall_tick, at_fall)
    if reference is not None:
        if fall_tick is not None:
            fall_step = reference.step.get(fall_tick)
        if last in reference.com:
            com_error = at.com - reference.com[last]
            d = at.base_yaw - reference.heading[last]
            heading_error = math.atan2(math.sin(d), math.cos(d))
    return Verdict(
        ticks=ticks, complete=ticks == len(joints.tick), period=dt, end_time=t0 + s.time,
        wall_s=wall, fallen=s.fallen,
        fall_reason=s.fall_reason, fall_tick=fall_tick, fall_time=fall_time,
        fall_step=fall_step, com_error=com_error, heading_error=heading_error,
        max_com_error=max_com if reference is not None else None, drift_threshold=drift_m,
        drift_time=drift_time, drift_tick=drift_tick,
        drift_step=reference.step.get(drift_tick) if reference and drift_tick is not None
        else None,
        zmp_rms=float(np.sqrt(np.mean(np.square(zmp_err)))) if zmp_err else None,
        zmp_max=max(zmp_err) if zmp_err else None,
        support_margin=support_min, support_margin_tick=support_tick,
        support_outside=outside, support_ticks=support_ticks,
        edge_fraction=on_edge / max(single, 1), max_stance_tilt=stance_tilt,
        max_tilt=max_tilt, worst_joint_error=worst, worst_joint=worst_joint,
        worst_joint_time=worst_time)
