"""MuJoCo checks of the robot models under models/, driven by their robot configs.

Run from the repository root with mujoco, numpy and pytest installed:

    python -m pytest models/check_mujoco.py -s      # -s prints the measured numbers

Each model is loaded from the URDF its config names, given a free joint (MuJoCo welds a URDF
root to the world otherwise) and put in the config's home posture with the lower sole on the
ground plane z = 0.
"""

import tomllib
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Expected:
    config: str  # robot config, relative to the repository root
    revolute: int  # number of revolute joints
    mass: tuple[float, float]  # total mass range [kg]
    com_height: tuple[float, float]  # home CoM height above the soles [m]
    feet_distance: float  # lateral distance of the sole centres at home [m]
    ankle_in_sole: tuple[float, float, float]  # ankle frame origin in the sole frame [m]
    height: float  # top of the head above the soles, standing straight [m]


MODELS = {
    "humanoid28": Expected("config/robots/humanoid28.toml", 28, (64.0, 70.0), (0.87, 0.91),
                           0.2063, (0.0, 0.0, 0.069), 1.70),
    "strider31": Expected("config/robots/strider31.toml", 31, (48.0, 55.0), (0.78, 0.85),
                          0.18, (-0.015, 0.0, 0.06), 1.55),
}

SIDES = ("left", "right")
TOL = 1e-9  # [m], [-]: exact-geometry comparisons
STEPS = 500  # simulation steps of the standing test (default 2 ms each)
HINGE = mujoco.mjtJoint.mjJNT_HINGE  # what a URDF revolute joint becomes
BOX, SPHERE = mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_SPHERE


def config(name: str) -> dict:
    return tomllib.loads((ROOT / MODELS[name].config).read_text())


def spec_of(name: str, floor: bool = False) -> mujoco.MjSpec:
    """The model's MjSpec with a free joint on its root link (and a ground plane)."""
    cfg = config(name)
    urdf = (ROOT / MODELS[name].config).parent / cfg["urdf"]
    spec = mujoco.MjSpec.from_file(str(urdf))
    spec.compiler.fusestatic = False  # keep the massless frames (soles, ankles) as bodies
    spec.worldbody.first_body().add_freejoint()
    if floor:
        spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5, 5, 0.1])
    return spec


def home(model: mujoco.MjModel, cfg: dict, straight: bool = False) -> mujoco.MjData:
    """Data at the home posture (or all joints at 0) with the lower sole at z = 0."""
    data = mujoco.MjData(model)
    data.qpos[3] = 1.0  # identity base orientation
    if not straight:
        for joint, q in cfg["home"].items():
            data.qpos[model.joint(joint).qposadr[0]] = q
    mujoco.mj_kinematics(model, data)
    sole_z = min(data.body(cfg["frames"][f"{s}_sole"]).xpos[2] for s in SIDES)
    data.qpos[2] -= sole_z
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    return data


def frame(data: mujoco.MjData, body: str) -> tuple[np.ndarray, np.ndarray]:
    """World position and rotation matrix of a body frame."""
    b = data.body(body)
    return b.xpos.copy(), b.xmat.reshape(3, 3).copy()


def hinge_chain(model: mujoco.MjModel, body: str) -> list[int]:
    """Hinge joints on the path from `body` up to the root, nearest first."""
    ids, b = [], model.body(body).id
    while b != 0:
        start, n = model.body_jntadr[b], model.body_jntnum[b]
        ids += [j for j in range(start, start + n) if model.jnt_type[j] == HINGE]
        b = model.body_parentid[b]
    return ids


@pytest.mark.parametrize("name", MODELS)
def test_structure(name):
    cfg, exp = config(name), MODELS[name]
    model = spec_of(name).compile()
    hinges = [model.joint(j) for j in range(model.njnt) if model.jnt_type[j] == HINGE]
    assert len(hinges) == exp.revolute
    for f in cfg["frames"].values():
        model.body(f)  # raises KeyError if the frame is missing
    for joint, q in cfg["home"].items():
        lo, hi = model.joint(joint).range
        assert lo <= q <= hi, f"home {joint} = {q} outside [{lo}, {hi}]"
    print(f"\n{name}: {model.nbody - 1} links, {len(hinges)} revolute joints, "
          f"{model.ngeom} collision primitives")


@pytest.mark.parametrize("name", MODELS)
def test_mass(name):
    model = spec_of(name).compile()
    mass = model.body_subtreemass[0]
    lo, hi = MODELS[name].mass
    print(f"\n{name}: total mass {mass:.3f} kg")
    assert lo <= mass <= hi


@pytest.mark.parametrize("name", MODELS)
def test_straight_height(name):
    """Standing straight (all joints 0), the top of the highest geom is the robot's height."""
    cfg = config(name)
    model = spec_of(name).compile()
    data = home(model, cfg, straight=True)
    top = max(data.geom_xpos[g][2] + model.geom_rbound[g]
              for g in range(model.ngeom) if model.geom_type[g] == SPHERE)
    print(f"\n{name}: height standing straight {top:.4f} m")
    assert abs(top - MODELS[name].height) < 1e-6


@pytest.mark.parametrize("name", MODELS)
def test_home_geometry(name):
    cfg, exp = config(name), MODELS[name]
    frames = cfg["frames"]
    model = spec_of(name).compile()
    data = home(model, cfg)
    soles = {s: frame(data, frames[f"{s}_sole"]) for s in SIDES}
    ankles = {s: frame(data, frames[f"{s}_ankle"]) for s in SIDES}
    for s in SIDES:
        pos, rot = soles[s]
        assert np.allclose(rot, np.eye(3), atol=TOL), f"{s} sole not flat and forward: {rot}"
        assert abs(pos[2]) < TOL, f"{s} sole not on the ground: z = {pos[2]}"
        ankle_in_sole = rot.T @ (ankles[s][0] - pos)
        assert np.allclose(ankle_in_sole, exp.ankle_in_sole, atol=TOL), ankle_in_sole
    feet = np.linalg.norm(soles["left"][0][:2] - soles["right"][0][:2])
    assert abs(feet - exp.feet_distance) < TOL
    com = data.subtree_com[0]
    ankle = 0.5 * (ankles["left"][0] + ankles["right"][0])
    print(f"\n{name} at home: CoM {com[2]:.4f} m above the soles, {com[2] - ankle[2]:.4f} m above "
          f"the ankles, {com[0] - ankle[0]:+.4f} m in front of them, y {com[1]:+.4f} m; feet "
          f"{feet:.4f} m apart; ankle {ankle[2]:.4f} m above the soles")
    lo, hi = exp.com_height
    assert lo <= com[2] <= hi
    assert abs(com[1]) < TOL  # left-right symmetric


@pytest.mark.parametrize("name", MODELS)
def test_sole_box_matches_config(name):
    """Each foot's lowest collision box is the config's sole rectangle, centred on the sole
    frame."""
    cfg = config(name)
    model = spec_of(name).compile()
    data = home(model, cfg)
    for s in SIDES:
        sole = model.body(cfg["frames"][f"{s}_sole"])
        foot = sole.parentid[0]
        boxes = [g for g in range(model.ngeom)
                 if model.geom_bodyid[g] == foot and model.geom_type[g] == BOX]
        g = min(boxes, key=lambda g: data.geom_xpos[g][2] - model.geom_size[g][2])
        half = model.geom_size[g]
        centre = data.geom_xpos[g] - data.body(sole.id).xpos
        assert np.allclose(centre, [0.0, 0.0, half[2]], atol=TOL), centre
        assert abs(2 * half[0] - cfg["sole"]["length_m"]) < TOL
        assert abs(2 * half[1] - cfg["sole"]["width_m"]) < TOL


@pytest.mark.parametrize("name", MODELS)
def test_ankle_frames_on_ankle_axes(name):
    """The ankle frame sits where the last two leg axes (ankle pitch, ankle roll) intersect."""
    cfg = config(name)
    model = spec_of(name).compile()
    data = home(model, cfg)
    for s in SIDES:
        ankle, _ = frame(data, cfg["frames"][f"{s}_ankle"])
        roll, pitch = hinge_chain(model, cfg["frames"][f"{s}_ankle"])[:2]
        for j, axis in ((roll, [1, 0, 0]), (pitch, [0, 1, 0])):
            assert np.allclose(data.xanchor[j], ankle, atol=TOL), model.joint(j).name
            assert np.allclose(np.abs(data.xaxis[j]), axis, atol=TOL), model.joint(j).name


@pytest.mark.parametrize("name", MODELS)
def test_only_soles_touch_at_home(name):
    """No self-collisions at home, and only the two sole boxes touch the ground."""
    cfg = config(name)
    model = spec_of(name, floor=True).compile()
    data = home(model, cfg)
    mujoco.mj_forward(model, data)
    floor = model.geom("floor").id
    feet = {model.body(cfg["frames"][f"{s}_sole"]).parentid[0] for s in SIDES}
    touching = set()
    for c in data.contact[: data.ncon]:
        assert floor in (c.geom1, c.geom2), (model.geom(c.geom1).name, model.geom(c.geom2).name)
        other = c.geom2 if c.geom1 == floor else c.geom1
        touching.add(model.geom_bodyid[other])
    assert touching == feet


@pytest.mark.parametrize("name", MODELS)
def test_standing_simulation(name):
    """500 steps with gravity on the ground, every joint held at home by a position servo
    (stiffness effort / 0.05 rad, critically damped, torque within the URDF effort): the state
    stays finite and the robot stands. The implicit-in-velocity integrator keeps the stiff
    servos on the light wrist links stable (a URDF has no rotor inertia to slow them down)."""
    cfg = config(name)
    spec = spec_of(name, floor=True)
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    model = spec.compile()
    for j in range(model.njnt):
        if model.jnt_type[j] == HINGE:
            joint = model.joint(j)
            act = spec.add_actuator(name=joint.name, target=joint.name,
                                    trntype=mujoco.mjtTrn.mjTRN_JOINT)
            act.set_to_position(kp=model.jnt_actfrcrange[j][1] / 0.05, dampratio=1.0)
    model = spec.compile()
    data = home(model, cfg)
    data.ctrl[:] = [data.qpos[model.jnt_qposadr[model.actuator_trnid[a][0]]]
                    for a in range(model.nu)]
    com0 = data.subtree_com[0].copy()
    for _ in range(STEPS):
        mujoco.mj_step(model, data)
        assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    mujoco.mj_comPos(model, data)
    drift = data.subtree_com[0] - com0
    print(f"\n{name}: servoed at home, after {STEPS} steps ({STEPS * model.opt.timestep:.2f} s) "
          f"the CoM moved {drift[0]:+.4f} {drift[1]:+.4f} {drift[2]:+.4f} m, |qvel| max "
          f"{np.abs(data.qvel).max():.1e}")
    assert np.linalg.norm(drift) < 0.005


@pytest.mark.parametrize("name", MODELS)
def test_passive_collapse(name):
    """500 steps with gravity, no actuators, default integrator: the robot crumples onto the
    ground without exploding (finite state, no runaway velocities)."""
    cfg = config(name)
    model = spec_of(name, floor=True).compile()
    data = home(model, cfg)
    top_speed = 0.0
    for _ in range(STEPS):
        mujoco.mj_step(model, data)
        assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
        top_speed = max(top_speed, np.abs(data.qvel).max())
    mujoco.mj_comPos(model, data)
    print(f"\n{name}: passive, after {STEPS} steps the CoM is {data.subtree_com[0][2]:.3f} m high, "
          f"largest |qvel| on the way {top_speed:.1f}")
    assert top_speed < 100.0
