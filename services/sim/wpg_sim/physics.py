"""The simulated robot: MuJoCo physics of a URDF humanoid with position servos on its joints.

Model: the robot config's URDF loaded through ``mujoco.MjSpec`` (static links kept as bodies,
so the sole frames can be read; a sole frame at an offset from its link, ``{ link, xyz, rpy }``
in ``[frames]``, is a massless body ``<link>.left_sole`` / ``<link>.right_sole`` added on that
link, so the contacts' CoP, the foot poses and the placement at home use the frames the Rust
side uses), its mesh URIs pointed at the files they resolve to
(:mod:`wpg_sim.resources`), a free joint on the root link (or the URDF's own floating joint,
which MuJoCo's importer makes free), a floor plane at z = 0, the URDF's collision shapes (self
collisions as configured; MuJoCo never collides a link with its parent), one servo per revolute
joint with the configured rotor inertia (armature), except mimic joints, which MuJoCo's
importer ties to their master by an equality constraint. Inertias that MuJoCo would refuse are
balanced (:attr:`wpg_sim.config.RobotInfo.unbalanced_inertia`).

Servo: ``tau = clip(kp (q_ref(t) - q) + kd (qd_ref - qd), -effort, effort)`` with ``effort``
the URDF limit. The generator's joints of tick k are the pose at time t_k with the velocity
qd_ref; over the tick's period the target moves on at that velocity, q_ref(t) = q_k +
qd_ref (t - t_k) (a first-order hold, as a robot driver interpolates position + velocity
set-points: holding q_k would lag the reference by up to a tick, about 1 deg of knee at
100 Hz). It is a MuJoCo *general* actuator per joint with an integrator activation: the
activation a starts each tick at ``q_k + (kd/kp) qd_ref`` and integrates the control
``u = qd_ref``, the force is ``kp a - kp q - kd qd`` (fixed gain kp, affine bias), clamped to
±effort. MuJoCo evaluates the law at every physics step from the current q, qd (exact
feed-forward and clipping, no per-step Python), and the ``implicitfast`` integrator treats its
``-kd qd`` term implicitly, which keeps the stiff servos on the light wrist links stable.
(MuJoCo's ``position`` actuator has no velocity feed-forward; computing the torque in Python
each physics step would make the damping explicit and cost a Python round trip per step.)

Conventions, all SI: positions [m], angles [rad], forces [N], torques [N·m], time [s].
Quaternions are ``[x, y, z, w]`` (the project's wire convention; MuJoCo stores ``w`` first).
Vectors are in the world frame (z up, floor at z = 0) unless stated. Joint vectors follow
:attr:`Simulator.joint_names`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from .config import ConfigError, Frame, SimConfig
from .resources import ResourceError, resolve

__all__ = ["FootState", "MeasuredState", "Simulator"]

_INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}
_CONES = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}
_HINGE = mujoco.mjtJoint.mjJNT_HINGE
_NAN2 = np.full(2, np.nan)


def xyzw_from_wxyz(q: np.ndarray) -> np.ndarray:
    return np.array([q[1], q[2], q[3], q[0]])


def wxyz_from_xyzw(q: np.ndarray) -> np.ndarray:
    return np.array([q[3], q[0], q[1], q[2]])


@dataclass(frozen=True)
class FootState:
    """One foot: its sole frame's pose and the floor's total contact wrench on it."""

    position: np.ndarray  # (3,) sole frame origin (centre of the sole's bottom face) [m]
    orientation: np.ndarray  # (4,) sole frame orientation, quaternion [x, y, z, w]
    force: np.ndarray  # (3,) force on the foot, world frame [N]
    torque: np.ndarray  # (3,) torque about the sole frame origin, world frame [N·m]
    cop: np.ndarray  # (2,) centre of pressure, world xy on the floor [m]; NaN when unloaded

    @property
    def normal_force(self) -> float:
        """Vertical force [N]."""
        return float(self.force[2])

    @property
    def yaw(self) -> float:
        """Heading of the sole's x axis in the floor plane [rad]."""
        return _yaw(self.orientation)


@dataclass(frozen=True)
class MeasuredState:
    """The robot's state at one instant, as a robot driver would publish it."""

    time: float  # simulation time since reset [s]
    base_position: np.ndarray  # (3,) root link origin [m]
    base_orientation: np.ndarray  # (4,) root link orientation, quaternion [x, y, z, w]
    base_linear_velocity: np.ndarray  # (3,) velocity of the root link origin [m/s]
    base_angular_velocity: np.ndarray  # (3,) angular velocity of the root link, world [rad/s]
    q: np.ndarray  # (n,) joint positions [rad]
    qd: np.ndarray  # (n,) joint velocities [rad/s]
    tau: np.ndarray  # (n,) servo torques at this instant, after clipping [N·m]; 0: mimic joints
    com: np.ndarray  # (3,) whole-body centre of mass [m]
    com_velocity: np.ndarray  # (3,) its velocity [m/s]
    left: FootState  # left sole pose and the floor's wrench on the left foot
    right: FootState  # the same for the right foot
    cop: np.ndarray  # (2,) CoP (= ZMP on flat ground) of all floor contacts, xy [m]; or NaN
    tilt: float  # angle of the base (root link) z axis from the vertical [rad]
    fallen: bool  # sticky fall flag (see config/sim.toml [fall])
    fall_reason: str | None  # why it fell, once fallen

    @property
    def base_yaw(self) -> float:
        """Heading of the root link's x axis in the floor plane [rad]."""
        return _yaw(self.base_orientation)


def _yaw(q: np.ndarray) -> float:
    """Heading of the x axis of the frame with orientation q = [x, y, z, w] [rad]."""
    x, y, z, w = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class Simulator:
    """MuJoCo simulation of the configured robot on a flat floor.

    >>> sim = Simulator(cfg)
    >>> sim.reset(base_pose, q0)          # place the robot; soles on z = 0
    >>> s = sim.step(q_ref, qd_ref, 0.01) # hold the targets for one 10 ms tick
    """

    def __init__(self, cfg: SimConfig):
        self.cfg = cfg
        robot, settings = cfg.robot, cfg.sim
        spec = mujoco.MjSpec.from_file(str(robot.urdf))
        spec.compiler.fusestatic = False  # keep the massless frames (soles, ankles) as bodies
        spec.compiler.discardvisual = False  # True would also drop the floor's material
        # Inertias MuJoCo would refuse (A + B < C), listed in the config: balanced.
        spec.compiler.balanceinertia = bool(robot.unbalanced_inertia)
        spec.modelname = robot.name
        self._resolve_meshes(spec)
        #: The bodies of the sole frames: a sole link's own, or a massless body added on its
        #: link at the configured offset.
        self.sole_bodies = (self._sole_body(spec, "left_sole", robot.left_sole),
                            self._sole_body(spec, "right_sole", robot.right_sole))
        root = spec.worldbody.first_body()
        if root is None or root.name != robot.root_link:
            raise ConfigError(robot.path, "urdf", f"MuJoCo did not load {robot.root_link!r} as "
                                                  "the root body")
        if robot.floating_joint is None:
            root.add_freejoint(name="base")
        elif [j.type for j in root.joints] != [mujoco.mjtJoint.mjJNT_FREE]:
            raise ConfigError(robot.urdf, f"joint.{robot.floating_joint}",
                              "MuJoCo did not load the floating joint as the free base")
        opt = spec.option
        opt.timestep = settings.timestep_s
        opt.integrator = _INTEGRATORS[settings.integrator]
        opt.gravity = [0.0, 0.0, -settings.gravity_mps2]
        opt.iterations = settings.solver_iterations
        opt.cone = _CONES[settings.contact.cone]
        opt.impratio = settings.contact.impratio
        c = settings.contact
        solref = [c.timeconst_s, c.dampratio]
        for g in spec.geoms:
            g.condim = c.condim
            g.solref = solref
            if not c.self_collision:
                g.contype, g.conaffinity = 2, 1  # collide with the floor (type 1), not each other
        floor = spec.worldbody.add_geom(
            name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 0.05],
            friction=list(settings.floor_friction), condim=c.condim, solref=solref,
            priority=1, contype=1, conaffinity=3, material="floor")
        del floor
        _add_look(spec)
        self._add_servos(spec)
        self.model = self._compile(spec)
        if c.self_collision:
            #: Link pairs whose collision shapes (MuJoCo collides a mesh's convex hull)
            #: overlap in the home posture, their contacts excluded: a robot's own hulls that
            #: interpenetrate where it stands are no collision. (name, name), in model order.
            self.excluded_pairs = self._overlapping_at_home()
            for a, b in self.excluded_pairs:
                spec.add_exclude(bodyname1=a, bodyname2=b)
            if self.excluded_pairs:
                self.model = self._compile(spec)
        else:
            self.excluded_pairs = ()
        self.data = mujoco.MjData(self.model)
        self._index()
        self._pushes = [(d, self.model.body(d.body).id) for d in cfg.disturbances]
        self._nsteps = 0  # physics steps since reset
        self._fallen: str | None = None
        self._base_height0 = float("nan")
        self.reset(*self.home_pose())

    # -- model building ------------------------------------------------------------------------

    def _compile(self, spec: mujoco.MjSpec) -> mujoco.MjModel:
        try:
            return spec.compile()
        except ValueError as e:
            raise ConfigError(self.cfg.robot.urdf, "-", f"MuJoCo cannot compile the model: "
                                                        f"{e}") from None

    def _overlapping_at_home(self) -> tuple[tuple[str, str], ...]:
        """Pairs of robot bodies in contact with each other in the home posture (floor
        contacts aside)."""
        m = self.model
        d = mujoco.MjData(m)
        d.qpos[3] = 1.0  # free joint first: identity orientation
        home = self.cfg.robot.home
        for j in range(m.njnt):
            if m.jnt_type[j] == _HINGE:
                d.qpos[m.jnt_qposadr[j]] = home.get(m.joint(j).name, 0.0)
        mujoco.mj_forward(m, d)
        floor = m.geom("floor").id
        pairs = set()
        for i in range(d.ncon):
            g1, g2 = int(d.contact.geom1[i]), int(d.contact.geom2[i])
            if floor not in (g1, g2):
                pairs.add(tuple(sorted((int(m.geom_bodyid[g1]), int(m.geom_bodyid[g2])))))
        return tuple((m.body(a).name, m.body(b).name) for a, b in sorted(pairs))

    def _sole_body(self, spec: mujoco.MjSpec, key: str, frame: Frame) -> str:
        """The name of the body whose frame is the sole frame `frame` (``frames.<key>``)."""
        if frame.is_link:
            return frame.link
        name = f"{frame.link}.{key}"
        if spec.body(name) is not None:
            raise ConfigError(self.cfg.robot.path, f"frames.{key}",
                              f"the URDF has a link {name!r}, the name of the frame's body")
        spec.body(frame.link).add_body(name=name, pos=list(frame.xyz),
                                       quat=list(frame.quat_wxyz()))
        return name

    def _resolve_meshes(self, spec: mujoco.MjSpec) -> None:
        """Point MuJoCo's meshes at the files their URIs name (MuJoCo's importer reads
        ``package://`` as a relative path): those the config resolved, any other (a visual
        mesh a URDF's ``<mujoco>`` extension keeps) by the same rules here."""
        robot = self.cfg.robot
        for mesh in spec.meshes:
            path = robot.meshes.get(mesh.file)
            if path is None:
                try:
                    path = resolve(mesh.file, robot.urdf.parent, robot.search_path)
                except ResourceError as e:
                    raise ConfigError(robot.urdf, f"mesh.{mesh.name}", str(e)) from None
            mesh.file = str(path)

    def _add_servos(self, spec: mujoco.MjSpec) -> None:
        by_name = {j.name: j for j in spec.joints}
        for name, s in self.cfg.robot.servos.items():
            joint = by_name[name]
            joint.armature = s.armature
            gain = np.zeros(10)
            gain[0] = s.kp
            bias = np.zeros(10)
            bias[1], bias[2] = -s.kp, -s.kd
            spec.add_actuator(
                name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT,
                dyntype=mujoco.mjtDyn.mjDYN_INTEGRATOR,
                actlimited=mujoco.mjtLimited.mjLIMITED_FALSE,
                gaintype=mujoco.mjtGain.mjGAIN_FIXED, gainprm=gain,
                biastype=mujoco.mjtBias.mjBIAS_AFFINE, biasprm=bias,
                ctrllimited=mujoco.mjtLimited.mjLIMITED_FALSE,
                forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE,
                forcerange=[-s.effort, s.effort])

    def _index(self) -> None:
        m, robot = self.model, self.cfg.robot
        hinges = [j for j in range(m.njnt) if m.jnt_type[j] == _HINGE]
        #: URDF revolute joint names in the model's order (depth-first from the root, children
        #: in URDF element order: the generator's order too). Map CSV columns by name.
        self.joint_names: tuple[str, ...] = tuple(m.joint(j).name for j in hinges)
        if set(self.joint_names) != set(robot.joints):
            raise ConfigError(robot.urdf, "-", "MuJoCo's hinge joints differ from the URDF's "
                                               "revolute joints")
        self._qadr = np.array([m.jnt_qposadr[j] for j in hinges])
        self._vadr = np.array([m.jnt_dofadr[j] for j in hinges])
        act_of = {m.actuator(a).name: a for a in range(m.nu)}
        #: Indices into joint_names of the servoed joints (all but mimic joints, which their
        #: equality constraints move).
        self.servoed = np.array([i for i, n in enumerate(self.joint_names) if n in act_of],
                                dtype=int)
        self._act = np.array([act_of[self.joint_names[i]] for i in self.servoed], dtype=int)
        self._actadr = np.array([m.actuator_actadr[a] for a in self._act], dtype=int)
        # Servo gains [N·m/rad, N·m·s/rad] and torque limits [N·m] in joint_names order; 0 for
        # the mimic joints.
        servos = [robot.servos.get(n) for n in self.joint_names]
        self.kp = np.array([s.kp if s else 0.0 for s in servos])
        self.kd = np.array([s.kd if s else 0.0 for s in servos])
        self.effort = np.array([s.effort if s else 0.0 for s in servos])
        self._root = m.body(robot.root_link).id
        self._soles = tuple(m.body(b).id for b in self.sole_bodies)
        self._floor = m.geom("floor").id
        # Feet: the body carrying each sole frame rigidly (up through joint-less bodies to the
        # first body with a joint) and every joint-less body under it.
        self._foot_of_geom = np.full(m.ngeom, -1, dtype=int)
        self.foot_bodies: tuple[frozenset[int], frozenset[int]] = tuple(
            self._rigid_group(s) for s in self._soles)  # type: ignore[assignment]
        for side, group in enumerate(self.foot_bodies):
            for g in range(m.ngeom):
                if m.geom_bodyid[g] in group:
                    self._foot_of_geom[g] = side
        self.total_mass = float(m.body_subtreemass[self._root])
        self.weight = self.total_mass * self.cfg.sim.gravity_mps2
        self._f6 = np.zeros(6)

    def _rigid_group(self, body: int) -> frozenset[int]:
        m = self.model
        while m.body_jntnum[body] == 0 and m.body_parentid[body] != 0:
            body = m.body_parentid[body]
        group = {body}
        changed = True
        while changed:
            changed = False
            for b in range(1, m.nbody):
                if b not in group and m.body_parentid[b] in group and m.body_jntnum[b] == 0:
                    group.add(b)
                    changed = True
        return frozenset(group)

    def notices(self) -> list[str]:
        """How the model departs from the URDF as written, one line each (for the user)."""
        out = []
        robot = self.cfg.robot
        if robot.unbalanced_inertia:
            out.append("inertia breaking A + B >= C balanced by MuJoCo (balanceinertia): "
                       + ", ".join(robot.unbalanced_inertia))
        if self.excluded_pairs:
            out.append("no contact between link pairs whose collision shapes overlap at home: "
                       + ", ".join(f"{a}/{b}" for a, b in self.excluded_pairs))
        if robot.mimic:
            out.append("mimic joints held by equality constraints, no servo: " + ", ".join(
                f"{j} = {mul:g}·{master} + {off:g}" for j, (master, mul, off) in
                robot.mimic.items()))
        return out

    # -- state ---------------------------------------------------------------------------------

    @property
    def time(self) -> float:
        """Simulation time since reset [s] (counted in whole physics steps)."""
        return self._nsteps * self.model.opt.timestep

    @property
    def fallen(self) -> str | None:
        """The fall's reason, or None while upright."""
        return self._fallen

    def home_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The robot config's home posture standing on the floor: ``(base_pose, q)`` with
        ``base_pose = [x, y, z, qx, qy, qz, qw]`` (identity orientation, the lower sole at
        z = 0) and ``q`` in :attr:`joint_names` order."""
        home = self.cfg.robot.home
        q = np.array([home.get(n, 0.0) for n in self.joint_names])
        m, d = self.model, mujoco.MjData(self.model)
        d.qpos[3] = 1.0
        d.qpos[self._qadr] = q
        mujoco.mj_kinematics(m, d)
        z = -min(d.xpos[s][2] for s in self._soles)
        return np.array([0.0, 0.0, z, 0.0, 0.0, 0.0, 1.0]), q

    def reset(self, base_pose: np.ndarray, q: np.ndarray) -> MeasuredState:
        """Place the robot at rest: ``base_pose = [x, y, z, qx, qy, qz, qw]`` of the root link
        [m, quaternion], ``q`` [rad] in :attr:`joint_names` order. Time restarts at 0, the
        servos hold ``q``, the fall flag clears. Returns the state at t = 0."""
        base_pose = np.asarray(base_pose, dtype=float)
        q = np.asarray(q, dtype=float)
        if base_pose.shape != (7,) or q.shape != (len(self.joint_names),):
            raise ValueError(f"reset needs a 7-vector base pose and {len(self.joint_names)} "
                             f"joint positions, got {base_pose.shape} and {q.shape}")
        quat = base_pose[3:]
        norm = np.linalg.norm(quat)
        if not (np.all(np.isfinite(base_pose)) and np.all(np.isfinite(q)) and norm > 0.5):
            raise ValueError("reset: non-finite pose or a quaternion far from unit length")
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:3] = base_pose[:3]
        d.qpos[3:7] = wxyz_from_xyzw(quat / norm)
        d.qpos[self._qadr] = q
        self._nsteps = 0
        self._fallen = None
        self._set_targets(q, np.zeros_like(q))
        mujoco.mj_forward(m, d)
        self._base_height0 = float(d.xpos[self._root][2] - min(d.xpos[s][2] for s in self._soles))
        return self._measure()

    def _set_targets(self, q_ref: np.ndarray, qd_ref: np.ndarray) -> None:
        """Servo targets from now on: ``q_ref`` [rad] moving at ``qd_ref`` [rad/s]. The
        activation is set half a physics step ahead, so each step's force uses the target at
        the step's midpoint."""
        half = 0.5 * self.model.opt.timestep
        i = self.servoed
        self.data.act[self._actadr] = q_ref[i] + (half + self.kd[i] / self.kp[i]) * qd_ref[i]
        self.data.ctrl[self._act] = qd_ref[i]

    def step(self, q_ref: np.ndarray, qd_ref: np.ndarray, duration_s: float) -> MeasuredState:
        """Servo the joints towards ``q_ref`` [rad] moving at ``qd_ref`` [rad/s] (in
        :attr:`joint_names` order, the pose and velocity of one generator tick) for
        ``duration_s`` [s], a whole number of physics steps (the tick period), applying the
        disturbances active at each physics step. Returns the state at the end of the
        period."""
        n = len(self.joint_names)
        q_ref = np.asarray(q_ref, dtype=float)
        qd_ref = np.asarray(qd_ref, dtype=float)
        if q_ref.shape != (n,) or qd_ref.shape != (n,):
            raise ValueError(f"step needs {n} joint targets, got {q_ref.shape}, {qd_ref.shape}")
        if not (np.all(np.isfinite(q_ref)) and np.all(np.isfinite(qd_ref))):
            raise ValueError("step: non-finite joint targets")
        dt = self.model.opt.timestep
        steps = round(duration_s / dt)
        if steps < 1 or abs(steps * dt - duration_s) > 1e-9 * max(1.0, duration_s):
            raise ValueError(f"step: {duration_s} s is not a whole number of {dt} s physics "
                             "steps")
        m, d = self.model, self.data
        self._set_targets(q_ref, qd_ref)
        if not self._pushes:
            mujoco.mj_step(m, d, nstep=steps)
            self._nsteps += steps
        else:
            for _ in range(steps):
                t = self.time
                d.xfrc_applied[:] = 0.0
                for push, body in self._pushes:
                    if push.active(t):
                        d.xfrc_applied[body, :3] += push.force_n
                mujoco.mj_step(m, d)
                self._nsteps += 1
            d.xfrc_applied[:] = 0.0
        mujoco.mj_forward(m, d)  # kinematics, contacts and servo torques of the final state
        return self._measure()

    # -- measurement ---------------------------------------------------------------------------

    def _measure(self) -> MeasuredState:
        m, d = self.model, self.data
        mujoco.mj_subtreeVel(m, d)
        root = self._root
        rot = d.xmat[root].reshape(3, 3)
        # Free joint velocity: linear of the body origin in world, angular in the body frame.
        vel = d.qvel[:6]
        left, right, cop, other_geom, other_fz = self._contacts()
        tilt = math.acos(max(-1.0, min(1.0, float(rot[2, 2]))))
        state = MeasuredState(
            time=self.time,
            base_position=d.xpos[root].copy(),
            base_orientation=xyzw_from_wxyz(d.xquat[root]),
            base_linear_velocity=vel[:3].copy(),
            base_angular_velocity=rot @ vel[3:6],
            q=d.qpos[self._qadr].copy(),
            qd=d.qvel[self._vadr].copy(),
            tau=self._servo_torques(),
            com=d.subtree_com[root].copy(),
            com_velocity=d.subtree_linvel[root].copy(),
            left=left,
            right=right,
            cop=cop,
            tilt=tilt,
            fallen=False,
            fall_reason=None,
        )
        if self._fallen is None:
            self._fallen = self._fall_reason(state, other_geom, other_fz)
        if self._fallen is not None:
            state = _replace_fall(state, self._fallen)
        return state

    def _servo_torques(self) -> np.ndarray:
        tau = np.zeros(len(self.joint_names))
        tau[self.servoed] = self.data.actuator_force[self._act]
        return tau

    def _contacts(self) -> tuple[FootState, FootState, np.ndarray, int, float]:
        """Per-foot floor wrenches, the overall CoP, and the first other link's geom touching
        the floor (-1 if none) with the floor's normal force on such links [N]."""
        m, d = self.model, self.data
        origins = d.xpos[list(self._soles)]
        force = np.zeros((3, 3))  # rows: left foot, right foot, any other link
        torque = np.zeros((3, 3))  # about the sole origins (feet) / the world origin (total)
        n = d.ncon
        other_geom = -1
        if n:
            con = d.contact
            g1, g2 = con.geom1[:n], con.geom2[:n]
            on1, on2 = g1 == self._floor, g2 == self._floor
            idx = np.flatnonzero(on1 | on2)  # floor contacts (the others are self contacts)
            if idx.size:
                f6 = self._f6
                local = np.empty((idx.size, 6))
                for k, i in enumerate(idx):
                    mujoco.mj_contactForce(m, d, int(i), f6)  # geom1 on geom2, contact frame
                    local[k] = f6
                frames = con.frame[idx].reshape(-1, 3, 3)  # rows: normal (geom1 -> 2), tangents
                sign = np.where(on1[idx], 1.0, -1.0)[:, None]  # force on the non-floor geom
                fw = sign * np.einsum("nji,nj->ni", frames, local[:, :3])
                tw = sign * np.einsum("nji,nj->ni", frames, local[:, 3:])
                other = np.where(on1[idx], g2[idx], g1[idx])
                side = self._foot_of_geom[other]
                rows = np.where(side >= 0, side, 2)
                lever = con.pos[idx] - np.where((side >= 0)[:, None], origins[rows % 2], 0.0)
                moment = _cross(lever, fw) + tw  # about the sole origins, or world (others)
                np.add.at(force, rows, fw)
                np.add.at(torque, rows, moment)
                if np.any(side < 0):
                    other_geom = int(other[side < 0][0])
        total_f = force.sum(axis=0)
        # Total moment about the world origin: each foot's moment moved from its sole origin.
        total_m = torque.sum(axis=0) + _cross(origins, force[:2]).sum(axis=0)
        threshold = self.cfg.sim.cop_min_force_ratio * self.weight
        feet = []
        for s in (0, 1):
            f, t, o = force[s], torque[s], origins[s]
            feet.append(FootState(position=o.copy(),
                                  orientation=xyzw_from_wxyz(d.xquat[self._soles[s]]),
                                  force=f, torque=t, cop=_cop(f, t, o, threshold)))
        cop = _cop(total_f, total_m, np.zeros(3), threshold)
        return feet[0], feet[1], cop, other_geom, float(force[2, 2])

    def _fall_reason(self, s: MeasuredState, other_geom: int, other_fz: float) -> str | None:
        fall = self.cfg.sim.fall
        m, d = self.model, self.data
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))) or \
                d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0:
            return "the simulation diverged (non-finite or huge accelerations)"
        h = float(s.base_position[2])
        if h < fall.min_base_height_ratio * self._base_height0:
            return (f"base {h:.3f} m above the floor, below {fall.min_base_height_ratio:.0%} of "
                    f"its {self._base_height0:.3f} m at reset")
        if math.degrees(s.tilt) > fall.max_tilt_deg:
            return f"base tilted {math.degrees(s.tilt):.1f} deg (limit {fall.max_tilt_deg:g} deg)"
        if fall.non_foot_contact and other_geom >= 0:
            body = m.body(m.geom_bodyid[other_geom]).name
            return f"{body} touches the floor ({other_fz:.0f} N on links other than the feet)"
        return None


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (n, 3) arrays (numpy's np.cross is slow on small arrays)."""
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
                     a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


def _cop(f: np.ndarray, t: np.ndarray, origin: np.ndarray, threshold: float) -> np.ndarray:
    """Centre of pressure on the floor z = 0 of the wrench (f, t about `origin`), or NaN when
    the normal force is below `threshold` [N]."""
    fz = f[2]
    if not fz > threshold:
        return _NAN2.copy()
    rz = origin[2]  # origin height above the floor
    rx = (t[1] + rz * f[0]) / fz
    ry = (rz * f[1] - t[0]) / fz
    return np.array([origin[0] - rx, origin[1] - ry])


def _replace_fall(s: MeasuredState, reason: str) -> MeasuredState:
    from dataclasses import replace
    return replace(s, fallen=True, fall_reason=reason)


def _add_look(spec: mujoco.MjSpec) -> None:
    """Checker floor, light and sky for the renderer (no effect on the physics)."""
    spec.add_texture(name="checker", type=mujoco.mjtTexture.mjTEXTURE_2D,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=512, height=512,
                     rgb1=[0.82, 0.84, 0.86], rgb2=[0.55, 0.58, 0.62])
    # No reflectance: reflections and shadows are what costs in software rendering.
    mat = spec.add_material(name="floor", texrepeat=[1.0, 1.0], texuniform=True)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "checker"
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, width=64, height=64,
                     rgb1=[0.85, 0.9, 0.96], rgb2=[0.55, 0.62, 0.72])
    spec.worldbody.add_light(name="sun", pos=[0.0, 0.0, 5.0], dir=[0.2, 0.3, -1.0],
                             diffuse=[0.6, 0.6, 0.6], castshadow=True)
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.45, 0.45, 0.45]
