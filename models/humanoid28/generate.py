#!/usr/bin/env python3
"""Generate humanoid28.urdf: a 28-joint humanoid of the COMAN+ class (1.7 m, ~66 kg).

Standard library only; run `python3 models/humanoid28/generate.py` to rewrite the URDF next
to this file. Joint split as COMAN+: legs 2x6 (HipLat, HipSag, HipYaw, KneeSag, AnkSag,
AnkLat from pelvis to foot), waist 2 (WaistLat, WaistYaw), arms 2x7 (ShSag, ShLat, ShYaw,
Elbj, ForearmPlate, Wrj1, Wrj2). The floating base is the `pelvis` link.

Frames: x forward, y left, z up; every link frame is parallel to the pelvis frame in the zero
posture (straight legs, arms hanging). Axes: roll = +x, pitch = +y, yaw = +z on both sides;
the right side's roll and yaw limits are the mirror image of the left's. A positive pitch
turns +z towards +x, so with a hanging leg or arm it swings the limb backwards: the walking
posture bends hip pitch negative, knee positive, ankle pitch negative (elbow flexion is
negative). Heights in comments are above the sole's bottom face in the zero posture.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from urdf_builder import Box, Cylinder, Limits, Link, Robot, Sphere  # noqa: E402

# ---- Legs [m] -------------------------------------------------------------------------------
FEET_DISTANCE = 0.2063  # lateral distance of the sole centres = of the hip joints
SOLE_LENGTH = 0.2105  # sole contact box, heel to toe
SOLE_WIDTH = 0.11
SOLE_THICKNESS = 0.025
FOOT_PLATE = (0.16, 0.08, 0.03)  # plate on the sole: length, width, height (top 0.014 under ankle)
ANKLE_HEIGHT = 0.069  # ankle pitch/roll axes (they intersect) above the sole, over its centre
SHANK_LENGTH = 0.371  # knee axis -> ankle axes
THIGH_LOWER = 0.25  # hip yaw bearing -> knee axis
HIP_PITCH_TO_YAW = 0.12  # hip pitch axis -> hip yaw bearing, down the thigh
HIP_ROLL_TO_PITCH = 0.06  # hip roll axis -> hip pitch axis
# Hip pitch axis 0.069 + 0.371 + 0.25 + 0.12 = 0.81 m above the sole; the pelvis origin sits
# on the hip roll axes, 0.87 m above the sole.

# ---- Trunk [m] ------------------------------------------------------------------------------
PELVIS_BOX = (0.18, 0.26, 0.13)  # pelvis: depth, width, height
PELVIS_BOX_BOTTOM = 0.02  # pelvis box bottom above the hip roll axes, clear of the hip motors
PELVIS_TO_WAIST = 0.17  # pelvis origin -> waist roll axis (1.04 m)
WAIST_ROLL_TO_YAW = 0.05  # waist roll axis -> waist yaw bearing = torso origin (1.09 m)
TORSO_BOX = (0.22, 0.32, 0.34)  # chest: depth, width, height
TORSO_BOX_BOTTOM = 0.01  # chest box bottom above the waist yaw bearing (1.10 m)
TORSO_BOX_BACK = 0.015  # chest box centre behind the waist axis (battery in the back)
NECK_LENGTH, NECK_RADIUS = 0.05, 0.04
HEAD_RADIUS = 0.105  # head sphere on the neck: top of the head at 1.70 m

# ---- Arms [m] -------------------------------------------------------------------------------
SHOULDER_HEIGHT = 0.31  # shoulder pitch axis above the torso origin (1.40 m)
SHOULDER_OUT = 0.22  # shoulder pitch motor centre from the mid-plane
SH_PITCH_TO_ROLL_OUT = 0.03  # shoulder roll axis outboard of the pitch motor centre
SH_ROLL_TO_YAW = 0.12  # shoulder roll axis -> shoulder yaw bearing, down the upper arm
UPPER_ARM_LOWER = 0.16  # shoulder yaw bearing -> elbow axis (elbow at 1.12 m)
ELBOW_TO_PLATE = 0.08  # elbow axis -> forearm yaw bearing
FOREARM_LENGTH = 0.14  # forearm yaw bearing -> first wrist axis (0.90 m)
WRIST_1_TO_2 = 0.04  # first -> second wrist axis
HAND_SIZE = (0.09, 0.04, 0.14)  # hand box hanging below the second wrist axis

# ---- Masses [kg] (total 65.9) ---------------------------------------------------------------
M_PELVIS = 8.0
M_HIP_ROLL_HOUSING = 2.0
M_HIP_PITCH_MOTOR, M_HIP_YAW_HOUSING = 1.4, 0.8
M_THIGH, M_KNEE_MOTOR = 3.5, 0.9
M_ANKLE_ACTUATORS, M_SHANK_TUBE = 1.6, 0.9  # ankle motors sit high on the shank
M_ANKLE_CROSS = 0.5
M_SOLE, M_FOOT_PLATE = 0.9, 0.4
M_WAIST_ROLL = 1.5
M_CHEST, M_NECK, M_HEAD = 14.0, 0.5, 2.5
M_SH_PITCH, M_SH_ROLL, M_UPPER_ARM, M_ELBOW = 1.2, 1.0, 1.8, 1.0
M_FOREARM, M_WRIST, M_HAND = 1.0, 0.3, 0.5

# ---- Joint limits: lower, upper [rad], velocity [rad/s], effort [N m]; left side ------------
LIMITS = {
    "HipLat": Limits(-0.35, 0.8, 8.0, 250.0),  # + abducts the left leg
    "HipSag": Limits(-2.0, 1.0, 8.0, 300.0),  # - swings the leg forward
    "HipYaw": Limits(-0.6, 0.8, 10.0, 150.0),  # + turns the left toes outwards
    "KneeSag": Limits(0.0, 2.4, 10.0, 300.0),  # + bends the knee
    "AnkSag": Limits(-1.0, 0.8, 10.0, 200.0),  # - lifts the toes
    "AnkLat": Limits(-0.4, 0.4, 10.0, 120.0),
    "WaistLat": Limits(-0.5, 0.5, 6.0, 150.0),
    "WaistYaw": Limits(-1.5, 1.5, 6.0, 100.0),
    "ShSag": Limits(-3.0, 1.2, 8.0, 120.0),  # - raises the arm forward
    "ShLat": Limits(-0.2, 2.8, 8.0, 120.0),  # + abducts the left arm
    "ShYaw": Limits(-2.5, 2.5, 10.0, 60.0),
    "Elbj": Limits(-2.4, 0.0, 10.0, 80.0),  # - flexes the elbow
    "ForearmPlate": Limits(-2.5, 2.5, 12.0, 30.0),
    "Wrj1": Limits(-1.0, 1.0, 12.0, 20.0),  # wrist pitch
    "Wrj2": Limits(-0.8, 0.8, 12.0, 20.0),  # wrist roll
}


def limits(joint: str, side: str, axis: str) -> Limits:
    lim = LIMITS[joint]
    return lim.mirrored() if side == "R" and axis != "y" else lim


def add_leg(robot: Robot, side: str) -> None:
    s = 1.0 if side == "L" else -1.0
    lower = side.lower()

    def joint(parent: str, name: str, origin, link: Link, axis: str) -> None:
        robot.add(parent, side + name, origin, link, axis, limits(name, side, axis))

    hip_roll = Link(f"{side}HipLatLink", [
        # hip roll motor housing around the roll axis, reaching down over the pitch motor
        Box((0.14, 0.08, 0.10), (0.0, 0.0, -0.03), M_HIP_ROLL_HOUSING),
    ])
    joint("pelvis", "HipLat", (0.0, s * FEET_DISTANCE / 2, 0.0), hip_roll, "x")
    hip_pitch = Link(f"{side}HipSagLink", [
        Cylinder(0.055, 0.10, "y", (0.0, 0.0, 0.0), M_HIP_PITCH_MOTOR),  # on the pitch axis
        # hip yaw motor, 0.07 tall, sitting on the yaw bearing
        Box((0.09, 0.09, 0.07), (0.0, 0.0, -HIP_PITCH_TO_YAW + 0.035), M_HIP_YAW_HOUSING),
    ])
    joint(hip_roll.name, "HipSag", (0.0, 0.0, -HIP_ROLL_TO_PITCH), hip_pitch, "y")
    thigh = Link(f"{side}Thigh", [
        Cylinder(0.06, 0.20, "z", (0.0, 0.0, -0.10), M_THIGH),  # thigh below the yaw bearing
        Cylinder(0.05, 0.10, "y", (0.0, 0.0, -THIGH_LOWER), M_KNEE_MOTOR),  # on the knee axis
    ])
    joint(hip_pitch.name, "HipYaw", (0.0, 0.0, -HIP_PITCH_TO_YAW), thigh, "z")
    shank = Link(f"{side}Shank", [
        Cylinder(0.055, 0.12, "z", (0.0, 0.0, -0.12), M_ANKLE_ACTUATORS),  # 0.06-0.18 below knee
        Cylinder(0.04, 0.17, "z", (0.0, 0.0, -0.265), M_SHANK_TUBE),  # down to 0.021 above ankle
    ])
    joint(thigh.name, "KneeSag", (0.0, 0.0, -THIGH_LOWER), shank, "y")
    ankle_cross = Link(f"{side}AnkSagLink", [
        Cylinder(0.03, 0.07, "y", (0.0, 0.0, 0.0), M_ANKLE_CROSS),  # ankle cross on the axes
    ])
    joint(shank.name, "AnkSag", (0.0, 0.0, -SHANK_LENGTH), ankle_cross, "y")
    foot = Link(f"{side}Foot", [
        # the sole: the only shape touching the ground, its bottom face 0.069 below the ankle
        Box((SOLE_LENGTH, SOLE_WIDTH, SOLE_THICKNESS),
            (0.0, 0.0, -ANKLE_HEIGHT + SOLE_THICKNESS / 2), M_SOLE),
        # foot plate on the sole, carrying the ankle bearings
        Box(FOOT_PLATE, (0.0, 0.0, -ANKLE_HEIGHT + SOLE_THICKNESS + FOOT_PLATE[2] / 2),
            M_FOOT_PLATE),
    ])
    joint(ankle_cross.name, "AnkLat", (0.0, 0.0, 0.0), foot, "x")
    robot.add(foot.name, f"{lower}_ankle_joint", (0.0, 0.0, 0.0), Link(f"{lower}_ankle"))
    robot.add(foot.name, f"{lower}_sole_joint", (0.0, 0.0, -ANKLE_HEIGHT), Link(f"{lower}_sole"))


def add_arm(robot: Robot, side: str) -> None:
    s = 1.0 if side == "L" else -1.0

    def joint(parent: str, name: str, origin, link: Link, axis: str) -> None:
        robot.add(parent, side + name, origin, link, axis, limits(name, side, axis))

    sh_pitch = Link(f"{side}ShSagLink", [
        Cylinder(0.05, 0.08, "y", (0.0, 0.0, 0.0), M_SH_PITCH),  # motor on the pitch axis
    ])
    joint("torso", "ShSag", (0.0, s * SHOULDER_OUT, SHOULDER_HEIGHT), sh_pitch, "y")
    sh_roll = Link(f"{side}ShLatLink", [
        Box((0.08, 0.08, 0.10), (0.0, 0.0, -0.06), M_SH_ROLL),  # roll joint down to yaw bearing
    ])
    joint(sh_pitch.name, "ShLat", (0.0, s * SH_PITCH_TO_ROLL_OUT, 0.0), sh_roll, "x")
    upper_arm = Link(f"{side}UpperArm", [
        Cylinder(0.045, 0.13, "z", (0.0, 0.0, -0.065), M_UPPER_ARM),  # yaw bearing downwards
    ])
    joint(sh_roll.name, "ShYaw", (0.0, 0.0, -SH_ROLL_TO_YAW), upper_arm, "z")
    elbow = Link(f"{side}ElbowLink", [
        Cylinder(0.045, 0.08, "y", (0.0, 0.0, 0.0), M_ELBOW),  # motor on the elbow axis
    ])
    joint(upper_arm.name, "Elbj", (0.0, 0.0, -UPPER_ARM_LOWER), elbow, "y")
    forearm = Link(f"{side}Forearm", [
        Cylinder(0.04, 0.12, "z", (0.0, 0.0, -0.06), M_FOREARM),  # yaw bearing downwards
    ])
    joint(elbow.name, "ForearmPlate", (0.0, 0.0, -ELBOW_TO_PLATE), forearm, "z")
    wrist = Link(f"{side}WristLink", [
        Cylinder(0.03, 0.06, "y", (0.0, 0.0, 0.0), M_WRIST),  # on the first wrist axis
    ])
    joint(forearm.name, "Wrj1", (0.0, 0.0, -FOREARM_LENGTH), wrist, "y")
    hand = Link(f"{side}Hand", [
        Box(HAND_SIZE, (0.0, 0.0, -HAND_SIZE[2] / 2), M_HAND),
    ], material="dark")
    joint(wrist.name, "Wrj2", (0.0, 0.0, -WRIST_1_TO_2), hand, "x")


def build() -> Robot:
    robot = Robot("humanoid28")
    robot.links.append(Link("pelvis", [Box(PELVIS_BOX, (0.0, 0.0, PELVIS_BOX_BOTTOM +
                                                         PELVIS_BOX[2] / 2), M_PELVIS)]))
    for side in "LR":
        add_leg(robot, side)
    # waist roll motor on its axis
    waist = Link("WaistLatLink", [Cylinder(0.05, 0.12, "x", (0.0, 0.0, 0.0), M_WAIST_ROLL)])
    robot.add("pelvis", "WaistLat", (0.0, 0.0, PELVIS_TO_WAIST), waist, "x", LIMITS["WaistLat"])
    neck_bottom = TORSO_BOX_BOTTOM + TORSO_BOX[2]
    torso = Link("torso", [
        Box(TORSO_BOX, (-TORSO_BOX_BACK, 0.0, TORSO_BOX_BOTTOM + TORSO_BOX[2] / 2), M_CHEST),
        Cylinder(NECK_RADIUS, NECK_LENGTH, "z", (0.0, 0.0, neck_bottom + NECK_LENGTH / 2), M_NECK),
        Sphere(HEAD_RADIUS, (0.0, 0.0, neck_bottom + NECK_LENGTH + HEAD_RADIUS), M_HEAD),
    ])
    robot.add(waist.name, "WaistYaw", (0.0, 0.0, WAIST_ROLL_TO_YAW), torso, "z",
              LIMITS["WaistYaw"])
    for side in "LR":
        add_arm(robot, side)
    return robot


MATERIALS = {"grey": (0.7, 0.7, 0.72, 1.0), "dark": (0.25, 0.25, 0.28, 1.0)}

if __name__ == "__main__":
    out = Path(__file__).resolve().parent / "humanoid28.urdf"
    robot = build()
    out.write_text(robot.urdf("models/humanoid28/generate.py", MATERIALS))
    mass = sum(link.mass for link in robot.links)
    print(f"wrote {out}: {len(robot.links)} links, "
          f"{sum(j.axis is not None for j in robot.joints)} revolute joints, {mass:.2f} kg")
