#!/usr/bin/env python3
"""Generate strider31.urdf: a smaller 31-joint humanoid (1.55 m, ~49 kg).

Standard library only; run `python3 models/strider31/generate.py` to rewrite the URDF next to
this file. It differs from humanoid28 on purpose, so that the software is shown not to depend
on one model: snake_case names, floating base `base_link` above the hips, legs ordered hip
yaw -> hip roll -> hip pitch -> knee -> ankle pitch -> ankle roll (hip roll and pitch axes
intersect), a 3-joint waist (yaw, pitch, roll), a 2-joint neck, 7-joint arms with a
yaw-pitch-roll wrist, and ankles 0.015 m behind the sole centres (the ankle frame is the foot
link itself, at the ankle axes' intersection).

Frames: x forward, y left, z up; every link frame is parallel to `base_link` in the zero
posture (straight legs, arms hanging). Axes: roll = +x, pitch = +y, yaw = +z on both sides;
the right side's roll and yaw limits are the mirror image of the left's. A positive pitch
turns +z towards +x: the walking posture bends hip pitch negative, knee positive, ankle pitch
negative; elbow flexion is negative; a positive waist or neck pitch leans forward. Heights in
comments are above the sole's bottom face in the zero posture.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from urdf_builder import Box, Cylinder, Limits, Link, Robot, Sphere  # noqa: E402

# ---- Legs [m] -------------------------------------------------------------------------------
FEET_DISTANCE = 0.18  # lateral distance of the sole centres = of the hip joints
SOLE_LENGTH = 0.19  # sole contact box, heel to toe
SOLE_WIDTH = 0.10
SOLE_THICKNESS = 0.02
FOOT_PLATE = (0.14, 0.07, 0.02)  # plate on the sole: length, width, height (top 0.02 under ankle)
ANKLE_HEIGHT = 0.06  # ankle pitch/roll axes (they intersect) above the sole
ANKLE_BACK = 0.015  # ankle axes behind the sole centre
SHANK_LENGTH = 0.32  # knee axis -> ankle axes
THIGH_LENGTH = 0.32  # hip pitch axis -> knee axis (hip pitch at 0.70 m)
HIP_YAW_TO_CROSS = 0.08  # hip yaw bearing -> intersection of the hip roll and pitch axes
BASE_TO_HIP_YAW = 0.05  # base_link origin -> hip yaw bearings (base origin at 0.83 m)

# ---- Trunk and head [m] ---------------------------------------------------------------------
BASE_BOX = (0.16, 0.22, 0.12)  # pelvis box: depth, width, height; bottom on the hip yaw bearings
BASE_TO_WAIST_YAW = 0.09  # base_link origin -> waist yaw bearing (0.92 m)
WAIST_YAW_TO_CROSS = 0.05  # waist yaw bearing -> waist pitch/roll axes, = chest origin (0.97 m)
CHEST_BOX = (0.18, 0.28, 0.30)  # depth, width, height; bottom 0.03 above the chest origin
CHEST_BOTTOM = 0.03
CHEST_TO_NECK_YAW = 0.335  # chest origin -> neck yaw bearing, just above the chest (1.305 m)
NECK_YAW_TO_PITCH = 0.06  # neck yaw bearing -> neck pitch axis (1.365 m)
HEAD_RADIUS = 0.09  # head sphere centred 0.095 above the neck pitch axis: top at 1.55 m
HEAD_ABOVE_NECK_PITCH = 0.095

# ---- Arms [m] -------------------------------------------------------------------------------
SHOULDER_HEIGHT = 0.29  # shoulder pitch axis above the chest origin (1.26 m)
SHOULDER_OUT = 0.19  # shoulder pitch motor centre from the mid-plane
SH_PITCH_TO_ROLL_OUT = 0.025  # shoulder roll axis outboard of the pitch motor centre
SH_ROLL_TO_YAW = 0.06  # shoulder roll axis -> shoulder yaw bearing
UPPER_ARM_LOWER = 0.18  # shoulder yaw bearing -> elbow axis (elbow at 1.02 m)
ELBOW_TO_WRIST_YAW = 0.12  # elbow axis -> wrist yaw bearing
WRIST_YAW_TO_CROSS = 0.08  # wrist yaw bearing -> wrist pitch/roll axes (0.82 m)
HAND_SIZE = (0.08, 0.035, 0.12)  # hand box hanging below the wrist axes

# ---- Masses [kg] (total 49.1) ---------------------------------------------------------------
M_BASE = 6.0
M_HIP_YAW_HOUSING, M_HIP_ROLL_MOTOR = 1.0, 1.5
M_HIP_PITCH_MOTOR, M_THIGH_TUBE = 1.3, 2.3
M_KNEE_MOTOR, M_SHANK_TUBE = 0.8, 1.2
M_ANKLE_CROSS = 0.3
M_SOLE, M_FOOT_PLATE = 0.6, 0.3
M_WAIST_YAW, M_WAIST_PITCH = 0.8, 1.0
M_CHEST, M_NECK, M_HEAD = 11.5, 0.3, 1.8
M_SH_PITCH, M_SH_ROLL, M_UPPER_ARM = 0.9, 0.7, 1.2
M_ELBOW_MOTOR, M_FOREARM_UPPER, M_FOREARM_LOWER = 0.35, 0.35, 0.5
M_WRIST, M_HAND = 0.15, 0.4

# ---- Joint limits: lower, upper [rad], velocity [rad/s], effort [N m]; left side ------------
LIMITS = {
    "hip_yaw": Limits(-0.5, 0.9, 12.0, 80.0),  # + turns the left toes outwards
    "hip_roll": Limits(-0.4, 0.6, 12.0, 120.0),  # + abducts the left leg
    "hip_pitch": Limits(-2.2, 0.9, 12.0, 150.0),  # - swings the leg forward
    "knee": Limits(0.0, 2.5, 12.0, 180.0),  # + bends the knee
    "ankle_pitch": Limits(-0.9, 0.7, 12.0, 100.0),  # - lifts the toes
    "ankle_roll": Limits(-0.35, 0.35, 12.0, 60.0),
    "waist_yaw": Limits(-1.2, 1.2, 6.0, 80.0),
    "waist_pitch": Limits(-0.3, 0.8, 6.0, 120.0),  # + leans forward
    "waist_roll": Limits(-0.4, 0.4, 6.0, 100.0),
    "neck_yaw": Limits(-1.2, 1.2, 6.0, 10.0),
    "neck_pitch": Limits(-0.5, 0.8, 6.0, 10.0),  # + looks down
    "shoulder_pitch": Limits(-2.9, 1.2, 8.0, 60.0),  # - raises the arm forward
    "shoulder_roll": Limits(-0.2, 2.6, 8.0, 60.0),  # + abducts the left arm
    "shoulder_yaw": Limits(-2.6, 2.6, 10.0, 30.0),
    "elbow": Limits(-2.4, 0.0, 10.0, 40.0),  # - flexes the elbow
    "wrist_yaw": Limits(-2.6, 2.6, 12.0, 10.0),
    "wrist_pitch": Limits(-1.2, 1.2, 12.0, 10.0),
    "wrist_roll": Limits(-0.8, 0.8, 12.0, 10.0),
}


def add_limb_joint(robot: Robot, side: str, parent: str, name: str, origin, link: Link,
                   axis: str) -> None:
    """`{side}_{name}_joint`; the right side mirrors the left's roll and yaw limits."""
    lim = LIMITS[name]
    robot.add(parent, f"{side}_{name}_joint", origin, link, axis,
              lim.mirrored() if side == "right" and axis != "y" else lim)


def add_leg(robot: Robot, side: str) -> None:
    s = 1.0 if side == "left" else -1.0
    hip_yaw = Link(f"{side}_hip_yaw_link", [
        Box((0.08, 0.07, 0.04), (0.0, 0.0, 0.02), M_HIP_YAW_HOUSING),  # yaw motor, on the bearing
    ])
    add_limb_joint(robot, side, "base_link", "hip_yaw", (0.0, s * FEET_DISTANCE / 2,
                   -BASE_TO_HIP_YAW), hip_yaw, "z")
    hip_roll = Link(f"{side}_hip_roll_link", [
        Cylinder(0.045, 0.10, "x", (0.0, 0.0, 0.0), M_HIP_ROLL_MOTOR),  # on the roll axis
    ])
    add_limb_joint(robot, side, hip_yaw.name, "hip_roll", (0.0, 0.0, -HIP_YAW_TO_CROSS),
                   hip_roll, "x")
    thigh = Link(f"{side}_hip_pitch_link", [
        Cylinder(0.05, 0.09, "y", (0.0, 0.0, 0.0), M_HIP_PITCH_MOTOR),  # on the pitch axis
        Cylinder(0.05, 0.21, "z", (0.0, 0.0, -0.165), M_THIGH_TUBE),  # 0.06-0.27 below it
    ])
    add_limb_joint(robot, side, hip_roll.name, "hip_pitch", (0.0, 0.0, 0.0), thigh, "y")
    shank = Link(f"{side}_knee_link", [
        Cylinder(0.045, 0.08, "y", (0.0, 0.0, 0.0), M_KNEE_MOTOR),  # on the knee axis
        Cylinder(0.04, 0.23, "z", (0.0, 0.0, -0.165), M_SHANK_TUBE),  # down to 0.04 above ankle
    ])
    add_limb_joint(robot, side, thigh.name, "knee", (0.0, 0.0, -THIGH_LENGTH), shank, "y")
    ankle_cross = Link(f"{side}_ankle_pitch_link", [
        Cylinder(0.025, 0.06, "y", (0.0, 0.0, 0.0), M_ANKLE_CROSS),  # ankle cross on the axes
    ])
    add_limb_joint(robot, side, shank.name, "ankle_pitch", (0.0, 0.0, -SHANK_LENGTH),
                   ankle_cross, "y")
    foot = Link(f"{side}_ankle_roll_link", [
        # the sole: the only shape touching the ground, centred 0.015 in front of the ankle
        Box((SOLE_LENGTH, SOLE_WIDTH, SOLE_THICKNESS),
            (ANKLE_BACK, 0.0, -ANKLE_HEIGHT + SOLE_THICKNESS / 2), M_SOLE),
        # foot plate on the sole, carrying the ankle bearings
        Box(FOOT_PLATE, (ANKLE_BACK, 0.0, -ANKLE_HEIGHT + SOLE_THICKNESS + FOOT_PLATE[2] / 2),
            M_FOOT_PLATE),
    ])
    add_limb_joint(robot, side, ankle_cross.name, "ankle_roll", (0.0, 0.0, 0.0), foot, "x")
    robot.add(foot.name, f"{side}_sole_joint", (ANKLE_BACK, 0.0, -ANKLE_HEIGHT),
              Link(f"{side}_sole_link"))


def add_arm(robot: Robot, side: str) -> None:
    s = 1.0 if side == "left" else -1.0
    sh_pitch = Link(f"{side}_shoulder_pitch_link", [
        Cylinder(0.045, 0.07, "y", (0.0, 0.0, 0.0), M_SH_PITCH),  # motor on the pitch axis
    ])
    add_limb_joint(robot, side, "chest_link", "shoulder_pitch",
                   (0.0, s * SHOULDER_OUT, SHOULDER_HEIGHT), sh_pitch, "y")
    sh_roll = Link(f"{side}_shoulder_roll_link", [
        Cylinder(0.04, 0.08, "x", (0.0, 0.0, 0.0), M_SH_ROLL),  # motor on the roll axis
    ])
    add_limb_joint(robot, side, sh_pitch.name, "shoulder_roll",
                   (0.0, s * SH_PITCH_TO_ROLL_OUT, 0.0), sh_roll, "x")
    upper_arm = Link(f"{side}_shoulder_yaw_link", [
        Cylinder(0.04, 0.15, "z", (0.0, 0.0, -0.075), M_UPPER_ARM),  # yaw bearing downwards
    ])
    add_limb_joint(robot, side, sh_roll.name, "shoulder_yaw", (0.0, 0.0, -SH_ROLL_TO_YAW),
                   upper_arm, "z")
    elbow = Link(f"{side}_elbow_link", [
        Cylinder(0.035, 0.07, "y", (0.0, 0.0, 0.0), M_ELBOW_MOTOR),  # on the elbow axis
        Cylinder(0.035, 0.07, "z", (0.0, 0.0, -0.085), M_FOREARM_UPPER),  # 0.05-0.12 below it
    ])
    add_limb_joint(robot, side, upper_arm.name, "elbow", (0.0, 0.0, -UPPER_ARM_LOWER), elbow,
                   "y")
    forearm = Link(f"{side}_wrist_yaw_link", [
        Cylinder(0.03, 0.06, "z", (0.0, 0.0, -0.03), M_FOREARM_LOWER),  # yaw bearing downwards
    ])
    add_limb_joint(robot, side, elbow.name, "wrist_yaw", (0.0, 0.0, -ELBOW_TO_WRIST_YAW),
                   forearm, "z")
    wrist = Link(f"{side}_wrist_pitch_link", [
        Cylinder(0.02, 0.05, "y", (0.0, 0.0, 0.0), M_WRIST),  # on the wrist pitch axis
    ])
    add_limb_joint(robot, side, forearm.name, "wrist_pitch", (0.0, 0.0, -WRIST_YAW_TO_CROSS),
                   wrist, "y")
    hand = Link(f"{side}_wrist_roll_link", [
        Box(HAND_SIZE, (0.0, 0.0, -HAND_SIZE[2] / 2), M_HAND),
    ], material="dark")
    add_limb_joint(robot, side, wrist.name, "wrist_roll", (0.0, 0.0, 0.0), hand, "x")


def build() -> Robot:
    robot = Robot("strider31")
    robot.links.append(Link("base_link", [
        Box(BASE_BOX, (0.0, 0.0, -BASE_TO_HIP_YAW + BASE_BOX[2] / 2), M_BASE),
    ]))
    for side in ("left", "right"):
        add_leg(robot, side)
    # waist yaw motor on its bearing, then the waist pitch motor on the pitch/roll cross
    waist_yaw = Link("waist_yaw_link", [Cylinder(0.05, 0.04, "z", (0.0, 0.0, 0.0), M_WAIST_YAW)])
    robot.add("base_link", "waist_yaw_joint", (0.0, 0.0, BASE_TO_WAIST_YAW), waist_yaw, "z",
              LIMITS["waist_yaw"])
    waist_pitch = Link("waist_pitch_link", [
        Cylinder(0.04, 0.10, "y", (0.0, 0.0, 0.0), M_WAIST_PITCH),
    ])
    robot.add(waist_yaw.name, "waist_pitch_joint", (0.0, 0.0, WAIST_YAW_TO_CROSS), waist_pitch,
              "y", LIMITS["waist_pitch"])
    chest = Link("chest_link", [
        Box(CHEST_BOX, (0.0, 0.0, CHEST_BOTTOM + CHEST_BOX[2] / 2), M_CHEST),
    ])
    robot.add(waist_pitch.name, "waist_roll_joint", (0.0, 0.0, 0.0), chest, "x",
              LIMITS["waist_roll"])
    # neck from the yaw bearing up; the head sphere pitches about the neck pitch axis
    neck = Link("neck_yaw_link", [Cylinder(0.03, 0.05, "z", (0.0, 0.0, 0.025), M_NECK)])
    robot.add(chest.name, "neck_yaw_joint", (0.0, 0.0, CHEST_TO_NECK_YAW), neck, "z",
              LIMITS["neck_yaw"])
    head = Link("head_link", [
        Sphere(HEAD_RADIUS, (0.0, 0.0, HEAD_ABOVE_NECK_PITCH), M_HEAD),
    ], material="dark")
    robot.add(neck.name, "neck_pitch_joint", (0.0, 0.0, NECK_YAW_TO_PITCH), head, "y",
              LIMITS["neck_pitch"])
    for side in ("left", "right"):
        add_arm(robot, side)
    return robot


MATERIALS = {"grey": (0.62, 0.66, 0.72, 1.0), "dark": (0.2, 0.22, 0.25, 1.0)}

if __name__ == "__main__":
    out = Path(__file__).resolve().parent / "strider31.urdf"
    robot = build()
    out.write_text(robot.urdf("models/strider31/generate.py", MATERIALS))
    mass = sum(link.mass for link in robot.links)
    print(f"wrote {out}: {len(robot.links)} links, "
          f"{sum(j.axis is not None for j in robot.joints)} revolute joints, {mass:.2f} kg")
