"""The guard at the robot: the last check of the joint targets before the servos.

The consumer of the joint targets (the simulator here, a robot's driver on hardware) is the
last line when every stage before it is compromised or wrong: :class:`JointGuard` admits a
target ``q`` [rad] of tick k only if, for every servoed joint,

- it is finite and within the joint's position limits (:class:`wpg_sim.config.JointLimits`,
  the URDF's, replaced by the robot config's ``[joints]``, as the IK obeys them), give or
  take :data:`POSITION_TOLERANCE_RAD`;
- the velocity it asks of the joint since the last admitted target, (q − q_last) / (n · dt)
  over the n ticks between them, is within :data:`VELOCITY_FACTOR` times the joint's
  velocity limit;
- the change of that velocity from the last admitted one, divided by the same n · dt, is
  within :data:`ACCELERATION_MAX_RADPS2` (the last admitted velocity is 0 at the first
  target, which places the robot at rest).

A target that asks more is not followed, whole (no joint of it is clamped: a half-applied
posture is no posture anyone planned), and the reason names the joint and the numbers. The
guard keeps the last admitted target; what the robot does meanwhile is the driver's policy
(the simulator's in :mod:`wpg_sim.service`: it waits for an admissible target of the same
tick, holding its posture). The whole-body IK bounds its own output by the same position
limits and by 1.0 times the velocity limits, so the factor is the margin left to a walk, and
a target 10 ms away that jumps to another posture asks tens of times the velocity limit.
"""

from __future__ import annotations

import math

import numpy as np

from .config import JointLimits

__all__ = ["ACCELERATION_MAX_RADPS2", "JointGuard", "POSITION_TOLERANCE_RAD",
           "VELOCITY_FACTOR"]

#: How far beyond a position limit a target may be [rad]: rounding only (the IK clamps its
#: joints to the limits).
POSITION_TOLERANCE_RAD = 1e-9
#: A target may ask up to this times a joint's velocity limit [-]. The IK's joints move at
#: up to 1.0 times theirs (the turning steps' hip yaw joints reach it on some robots).
VELOCITY_FACTOR = 1.5
#: The largest change of a joint's velocity a target may ask, per second [rad/s²].
ACCELERATION_MAX_RADPS2 = 1000.0


class JointGuard:
    """The position, velocity and acceleration limits of the servoed joints (module doc),
    checked against the last admitted target."""

    def __init__(self, names: tuple[str, ...], limits: dict[str, JointLimits],
                 servoed: np.ndarray, period: float) -> None:
        """`names`: the joints of a target, in its order; `limits`: by name; `servoed`:
        indices into `names` of the joints the guard checks (the servoed ones: a mimic
        joint's target moves nothing); `period`: the tick period [s]."""
        self.names = names
        self.servoed = np.asarray(servoed, dtype=int)
        lim = [limits[names[i]] for i in self.servoed]
        self.lower = np.array([x.lower for x in lim])  # [rad]
        self.upper = np.array([x.upper for x in lim])  # [rad]
        self.velocity = VELOCITY_FACTOR * np.array([x.velocity for x in lim])  # [rad/s]
        self.limit_velocity = np.array([x.velocity for x in lim])  # the limits [rad/s]
        self.period = period
        self.tick: int | None = None  # of the last admitted target
        self.q = np.zeros(len(self.servoed))  # the last admitted target, servoed joints [rad]
        self.v = np.zeros(len(self.servoed))  # the velocity it asked [rad/s]

    def check(self, tick: int, q: np.ndarray) -> str | None:
        """Why the target `q` [rad] (all joints, :attr:`names` order) of `tick` is not to be
        followed, or None if it is within the limits. Does not change the guard
        (:meth:`take` does)."""
        if q.shape != (len(self.names),):
            return f"{q.shape[0] if q.ndim == 1 else q.shape} joints, not {len(self.names)}"
        x = q[self.servoed]
        if not np.all(np.isfinite(x)):
            j = int(np.flatnonzero(~np.isfinite(x))[0])
            return f"{self._name(j)}: {x[j]} rad is not finite"
        below = self.lower - POSITION_TOLERANCE_RAD - x
        above = x - self.upper - POSITION_TOLERANCE_RAD
        over = np.maximum(below, above)
        if np.any(over > 0):
            j = int(np.argmax(over))
            side, bound = ("lower", self.lower[j]) if below[j] > 0 else ("upper", self.upper[j])
            return (f"{self._name(j)}: {x[j]:.4g} rad is beyond its {side} limit {bound:.4g} rad"
                    + self._others(over))
        if self.tick is None:
            return None
        if tick <= self.tick:
            return f"tick {tick} is not after the last admitted one, {self.tick}"
        span = (tick - self.tick) * self.period
        v = (x - self.q) / span
        ratio = np.abs(v) / self.velocity
        if np.any(ratio > 1.0):
            j = int(np.argmax(ratio))
            return (f"{self._name(j)}: needs {abs(v[j]):.4g} rad/s, above {VELOCITY_FACTOR:g} x "
                    f"its {self.limit_velocity[j]:.4g} rad/s limit" + self._others(ratio - 1.0))
        a = np.abs(v - self.v) / span
        if np.any(a > ACCELERATION_MAX_RADPS2):
            j = int(np.argmax(a))
            return (f"{self._name(j)}: needs {a[j]:.4g} rad/s², above the "
                    f"{ACCELERATION_MAX_RADPS2:g} rad/s² bound"
                    + self._others(a - ACCELERATION_MAX_RADPS2))
        return None

    def take(self, tick: int, q: np.ndarray) -> None:
        """The target `q` [rad] of `tick` was admitted (:meth:`check`) and followed."""
        x = q[self.servoed].astype(float)
        if self.tick is not None:
            self.v = (x - self.q) / ((tick - self.tick) * self.period)
        self.tick, self.q = tick, x

    def _name(self, j: int) -> str:
        return self.names[self.servoed[j]]

    @staticmethod
    def _others(excess: np.ndarray) -> str:
        n = int(np.count_nonzero(excess > 0)) - 1
        return f" (and {n} other joint{'s' if n > 1 else ''})" if n > 0 else ""


def margins(guard: JointGuard, ticks: np.ndarray, q: np.ndarray) -> dict[str, tuple]:
    """How close a walk's targets `q` (N, joints) [rad] of `ticks` (N,) come to each of the
    guard's bounds, every target taken: ``{"position": (smallest distance to a position limit
    [rad], joint, tick), "velocity": (largest |velocity| / the joint's velocity limit [-],
    joint, tick), "acceleration": (largest |acceleration| [rad/s²], joint, tick)}``."""
    x = q[:, guard.servoed]
    dist = np.minimum(x - guard.lower, guard.upper - x)
    dt = np.diff(ticks)[:, None] * guard.period
    v = np.vstack([np.zeros((1, x.shape[1])), np.diff(x, axis=0) / dt])
    a = np.vstack([np.zeros((1, x.shape[1])), np.diff(v, axis=0) / dt])
    out = {}
    for what, values, pick in (("position", dist, np.argmin),
                               ("velocity", np.abs(v) / guard.limit_velocity, np.argmax),
                               ("acceleration", np.abs(a), np.argmax)):
        k, j = np.unravel_index(int(pick(values)), values.shape)
        value = float(values[k, j])
        out[what] = (value if math.isfinite(value) else math.inf, guard._name(int(j)),
                     int(ticks[k]))
    return out
